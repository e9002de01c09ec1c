//! The renderer's G-buffer pass: a real graphics pipeline (WGSL vertex and fragment
//! shaders through naga) that rasterises the demo's spheres and plane into a D32 depth
//! attachment, an RGBA16F normal attachment and an RGBA8 sRGB albedo attachment,
//! which illum reads directly as sampled images (positions reconstructed from the
//! depth): the render pass leaves them in `SHADER_READ_ONLY_OPTIMAL`, and its
//! dependency into `EXTERNAL` makes the attachment writes visible to compute reads.

use glam::{DMat4, DVec3};
use illum::ash::vk;

use illum::gpu::engine::ImageFormat;

use super::images::DeviceImage;
use super::{App, HostBuffer};

const SHADER: &str = r#"
struct Push { view_proj: mat4x4<f32>, eye: vec4<f32> }
var<immediate> push: Push;

struct VsOut {
    @builtin(position) clip: vec4<f32>,
    @location(0) rel: vec3<f32>,
    @location(1) normal: vec3<f32>,
    @location(2) albedo: vec4<f32>,
}

@vertex
fn vs(@location(0) pos: vec3<f32>, @location(1) normal: vec3<f32>, @location(2) albedo: vec4<f32>) -> VsOut {
    var out: VsOut;
    out.clip = push.view_proj * vec4<f32>(pos, 1.0);
    out.rel = pos;
    out.normal = normal;
    out.albedo = albedo;
    return out;
}

struct FsOut {
    @location(0) normal: vec4<f32>,
    @location(1) albedo: vec4<f32>,
}

@fragment
fn fs(v: VsOut) -> FsOut {
    var a = v.albedo.xyz;
    if (v.albedo.w > 0.5) {
        // The demo's checkered floor, in world units.
        let w = v.rel + push.eye.xyz;
        let even = ((i32(floor(w.x)) + i32(floor(w.z))) & 1) == 0;
        a = select(vec3<f32>(0.35, 0.33, 0.3), vec3<f32>(0.75, 0.72, 0.65), even);
    }
    var out: FsOut;
    out.normal = NORMAL_ENCODING;
    out.albedo = vec4<f32>(a, 1.0);
    return out;
}
"#;

/// Vertex: camera-relative position, normal, albedo (w = 1: the checkered floor).
#[repr(C)]
#[derive(Clone, Copy, bytemuck::Pod, bytemuck::Zeroable)]
struct Vertex {
    pos: [f32; 3],
    normal: [f32; 3],
    albedo: [f32; 4],
}

/// The demo's spheres and floor as triangles, relative to `eye`.
fn mesh(eye: DVec3) -> Vec<Vertex> {
    let spheres = [
        (DVec3::new(-1.4, 0.7, 0.0), 0.7, [0.85, 0.2, 0.2]),
        (DVec3::new(0.3, 1.0, -0.8), 1.0, [0.9, 0.9, 0.9]),
        (DVec3::new(1.6, 0.5, 0.6), 0.5, [0.2, 0.6, 0.25]),
    ];
    let mut out = Vec::new();
    let (slices, stacks) = (64, 32);
    for (c, r, a) in spheres {
        let at = |i: u32, j: u32| {
            let (phi, theta) = (
                i as f64 / slices as f64 * std::f64::consts::TAU,
                j as f64 / stacks as f64 * std::f64::consts::PI,
            );
            let n = DVec3::new(
                theta.sin() * phi.cos(),
                theta.cos(),
                theta.sin() * phi.sin(),
            );
            Vertex {
                pos: (c + r * n - eye).as_vec3().to_array(),
                normal: n.as_vec3().to_array(),
                albedo: [a[0], a[1], a[2], 0.0],
            }
        };
        for i in 0..slices {
            for j in 0..stacks {
                let q = [at(i, j), at(i + 1, j), at(i + 1, j + 1), at(i, j + 1)];
                out.extend([q[0], q[1], q[2], q[0], q[2], q[3]]);
            }
        }
    }
    let floor = |x: f64, z: f64| Vertex {
        pos: (DVec3::new(x, 0.0, z) - eye).as_vec3().to_array(),
        normal: [0.0, 1.0, 0.0],
        albedo: [0.0, 0.0, 0.0, 1.0],
    };
    let s = 40.0;
    let q = [floor(-s, -s), floor(s, -s), floor(s, s), floor(-s, s)];
    out.extend([q[0], q[1], q[2], q[0], q[2], q[3]]);
    out
}

/// The camera: the demo's eye looking at (0, 0.7, 0), 50° vertical field of view,
/// Vulkan's clip space (y down, depth 0..1), in coordinates relative to the eye, as
/// the rasteriser uses it (f32).
pub fn view_proj(eye: DVec3, width: u32, height: u32) -> [[f32; 4]; 4] {
    let view = DMat4::look_at_rh(DVec3::ZERO, DVec3::new(0.0, 0.7, 0.0) - eye, DVec3::Y);
    let proj = DMat4::perspective_rh(50f64.to_radians(), width as f64 / height as f64, 0.1, 100.0);
    let flip = DMat4::from_scale(DVec3::new(1.0, -1.0, 1.0));
    (flip * proj * view).as_mat4().to_cols_array_2d()
}

/// The inverse of the matrix the rasteriser used, in f64: clip space to
/// eye-relative positions.
pub fn inverse_view_proj(eye: DVec3, width: u32, height: u32) -> [[f64; 4]; 4] {
    let m = glam::Mat4::from_cols_array_2d(&view_proj(eye, width, height));
    m.as_dmat4().inverse().to_cols_array_2d()
}

/// The G-buffer shader, writing normals as `normal` holds them.
fn spirv(stage: naga::ShaderStage, entry: &str, normal: ImageFormat) -> Vec<u32> {
    use naga::valid::{Capabilities, ValidationFlags, Validator};
    let encoding = if normal == ImageFormat::Rgb10A2Unorm {
        // 0.5·n + 0.5, alpha 1 (the clear's alpha 0 marks background).
        "vec4<f32>(0.5 * normalize(v.normal) + 0.5, 1.0)"
    } else {
        "vec4<f32>(normalize(v.normal), 0.0)"
    };
    let text = SHADER.replace("NORMAL_ENCODING", encoding);
    let module = naga::front::wgsl::parse_str(&text).expect("the G-buffer shader parses");
    let info = Validator::new(ValidationFlags::all(), Capabilities::IMMEDIATES)
        .validate(&module)
        .expect("the G-buffer shader validates");
    let options = naga::back::spv::Options {
        lang_version: (1, 3),
        ..Default::default()
    };
    let pipeline = naga::back::spv::PipelineOptions {
        shader_stage: stage,
        entry_point: entry.into(),
    };
    naga::back::spv::write_vec(&module, &info, &options, Some(&pipeline)).expect("SPIR-V")
}

/// The attachments' formats by default (`--normals`, `--albedo` choose others).
pub const NORMAL: ImageFormat = ImageFormat::Rgba16Float;
pub const ALBEDO: ImageFormat = ImageFormat::Rgba8Srgb;
pub const DEPTH: ImageFormat = ImageFormat::D32Float;
const PUSH_BYTES: u32 = 80;

/// One frame slot's attachments and framebuffer: illum's inputs.
pub struct Frame {
    pub normal: DeviceImage,
    pub albedo: DeviceImage,
    pub depth: DeviceImage,
    framebuffer: vk::Framebuffer,
}

/// The G-buffer pass.
pub struct Raster {
    render_pass: vk::RenderPass,
    layout: vk::PipelineLayout,
    pipeline: vk::Pipeline,
    vertices: HostBuffer,
    vertex_count: u32,
    pub width: u32,
    pub height: u32,
    pub normal_format: ImageFormat,
    pub albedo_format: ImageFormat,
    /// Whether illum reads the colour attachments as storage images (in `GENERAL`)
    /// rather than sampled ones (in `SHADER_READ_ONLY_OPTIMAL`).
    pub storage_inputs: bool,
}

impl Raster {
    pub fn new(
        app: &App,
        (width, height): (u32, u32),
        eye: DVec3,
        (normal_format, albedo_format): (ImageFormat, ImageFormat),
        storage_inputs: bool,
    ) -> Raster {
        let d = &app.device;
        let render_pass = render_pass(
            d,
            normal_format,
            albedo_format,
            color_layout(storage_inputs),
        );
        let ranges = [vk::PushConstantRange::default()
            .stage_flags(vk::ShaderStageFlags::VERTEX | vk::ShaderStageFlags::FRAGMENT)
            .size(PUSH_BYTES)];
        // SAFETY: valid create info; destroyed in `destroy`.
        let layout = unsafe {
            d.create_pipeline_layout(
                &vk::PipelineLayoutCreateInfo::default().push_constant_ranges(&ranges),
                None,
            )
        }
        .unwrap();
        let pipeline = pipeline(d, render_pass, layout, (width, height), normal_format);
        let mesh = mesh(eye);
        let bytes: &[u8] = bytemuck::cast_slice(&mesh);
        let mut vertices = app.host_buffer(bytes.len() as u64, vk::BufferUsageFlags::VERTEX_BUFFER);
        bytemuck::cast_slice_mut::<f32, u8>(vertices.floats_mut()).copy_from_slice(bytes);
        Raster {
            render_pass,
            layout,
            pipeline,
            vertices,
            vertex_count: mesh.len() as u32,
            width,
            height,
            normal_format,
            albedo_format,
            storage_inputs,
        }
    }

    /// A frame slot's attachments, sampled by illum.
    pub fn frame(&self, app: &App) -> Frame {
        let read = if self.storage_inputs {
            vk::ImageUsageFlags::STORAGE
        } else {
            vk::ImageUsageFlags::SAMPLED
        };
        let color = vk::ImageUsageFlags::COLOR_ATTACHMENT | read;
        let depth = vk::ImageUsageFlags::DEPTH_STENCIL_ATTACHMENT | vk::ImageUsageFlags::SAMPLED;
        let (w, h) = (self.width, self.height);
        let normal = app.device_image(self.normal_format, color, w, h);
        let albedo = app.device_image(self.albedo_format, color, w, h);
        let depth = app.device_image(DEPTH, depth, w, h);
        let views = [normal.view, albedo.view, depth.view];
        let info = vk::FramebufferCreateInfo::default()
            .render_pass(self.render_pass)
            .attachments(&views)
            .width(w)
            .height(h)
            .layers(1);
        // SAFETY: the views are live and match the render pass.
        let framebuffer = unsafe { app.device.create_framebuffer(&info, None) }.unwrap();
        Frame {
            normal,
            albedo,
            depth,
            framebuffer,
        }
    }

    /// Records the G-buffer pass.
    pub fn record(&self, app: &App, cb: vk::CommandBuffer, frame: &Frame, push: &[u8]) {
        let d = &app.device;
        let mut clears = [vk::ClearValue {
            color: vk::ClearColorValue { float32: [0.0; 4] },
        }; 3];
        clears[2] = vk::ClearValue {
            depth_stencil: vk::ClearDepthStencilValue {
                depth: 1.0,
                stencil: 0,
            },
        };
        let begin = vk::RenderPassBeginInfo::default()
            .render_pass(self.render_pass)
            .framebuffer(frame.framebuffer)
            .render_area(vk::Rect2D {
                offset: vk::Offset2D::default(),
                extent: vk::Extent2D {
                    width: self.width,
                    height: self.height,
                },
            })
            .clear_values(&clears);
        // SAFETY: `cb` is recording; every object is live and of this device.
        unsafe {
            d.cmd_begin_render_pass(cb, &begin, vk::SubpassContents::INLINE);
            d.cmd_bind_pipeline(cb, vk::PipelineBindPoint::GRAPHICS, self.pipeline);
            d.cmd_push_constants(
                cb,
                self.layout,
                vk::ShaderStageFlags::VERTEX | vk::ShaderStageFlags::FRAGMENT,
                0,
                push,
            );
            d.cmd_bind_vertex_buffers(cb, 0, &[self.vertices.buffer], &[0]);
            d.cmd_draw(cb, self.vertex_count, 1, 0, 0);
            d.cmd_end_render_pass(cb);
        }
    }

    pub fn destroy_frame(&self, app: &App, frame: Frame) {
        // SAFETY: the caller waited for every use of the frame.
        unsafe { app.device.destroy_framebuffer(frame.framebuffer, None) };
        for image in [frame.normal, frame.albedo, frame.depth] {
            app.destroy_image(image);
        }
    }

    pub fn destroy(self, app: &App) {
        // SAFETY: the caller waited for every use.
        unsafe {
            app.device.destroy_pipeline(self.pipeline, None);
            app.device.destroy_pipeline_layout(self.layout, None);
            app.device.destroy_render_pass(self.render_pass, None);
        }
        app.destroy_buffer(self.vertices);
    }
}

/// Two colour attachments and a depth attachment, left in the layouts illum reads
/// them in (`color_final` for the colour ones). The dependencies: from the slot's last frame
/// (illum's compute reads of the attachments) into the subpass, and from the subpass
/// to illum's compute reads after it.
/// The layout illum reads the colour attachments in.
pub fn color_layout(storage_inputs: bool) -> vk::ImageLayout {
    if storage_inputs {
        vk::ImageLayout::GENERAL
    } else {
        vk::ImageLayout::SHADER_READ_ONLY_OPTIMAL
    }
}

fn render_pass(
    d: &illum::ash::Device,
    normal: ImageFormat,
    albedo: ImageFormat,
    color_final: vk::ImageLayout,
) -> vk::RenderPass {
    let attachment = |format: ImageFormat, final_layout: vk::ImageLayout| {
        vk::AttachmentDescription::default()
            .format(format.vk())
            .samples(vk::SampleCountFlags::TYPE_1)
            .load_op(vk::AttachmentLoadOp::CLEAR)
            .store_op(vk::AttachmentStoreOp::STORE)
            .stencil_load_op(vk::AttachmentLoadOp::DONT_CARE)
            .stencil_store_op(vk::AttachmentStoreOp::DONT_CARE)
            .initial_layout(vk::ImageLayout::UNDEFINED)
            .final_layout(final_layout)
    };
    let attachments = [
        attachment(normal, color_final),
        attachment(albedo, color_final),
        attachment(DEPTH, vk::ImageLayout::SHADER_READ_ONLY_OPTIMAL),
    ];
    let color_refs = [0, 1].map(|i| vk::AttachmentReference {
        attachment: i,
        layout: vk::ImageLayout::COLOR_ATTACHMENT_OPTIMAL,
    });
    let depth_ref = vk::AttachmentReference {
        attachment: 2,
        layout: vk::ImageLayout::DEPTH_STENCIL_ATTACHMENT_OPTIMAL,
    };
    let subpass = [vk::SubpassDescription::default()
        .pipeline_bind_point(vk::PipelineBindPoint::GRAPHICS)
        .color_attachments(&color_refs)
        .depth_stencil_attachment(&depth_ref)];
    let fragment_tests =
        vk::PipelineStageFlags::EARLY_FRAGMENT_TESTS | vk::PipelineStageFlags::LATE_FRAGMENT_TESTS;
    let writes = vk::AccessFlags::COLOR_ATTACHMENT_WRITE
        | vk::AccessFlags::DEPTH_STENCIL_ATTACHMENT_READ
        | vk::AccessFlags::DEPTH_STENCIL_ATTACHMENT_WRITE;
    let dependencies = [
        vk::SubpassDependency::default()
            .src_subpass(vk::SUBPASS_EXTERNAL)
            .dst_subpass(0)
            .src_stage_mask(vk::PipelineStageFlags::COMPUTE_SHADER)
            .src_access_mask(vk::AccessFlags::empty())
            .dst_stage_mask(vk::PipelineStageFlags::COLOR_ATTACHMENT_OUTPUT | fragment_tests)
            .dst_access_mask(writes),
        vk::SubpassDependency::default()
            .src_subpass(0)
            .dst_subpass(vk::SUBPASS_EXTERNAL)
            .src_stage_mask(vk::PipelineStageFlags::COLOR_ATTACHMENT_OUTPUT | fragment_tests)
            .src_access_mask(
                vk::AccessFlags::COLOR_ATTACHMENT_WRITE
                    | vk::AccessFlags::DEPTH_STENCIL_ATTACHMENT_WRITE,
            )
            .dst_stage_mask(vk::PipelineStageFlags::COMPUTE_SHADER)
            .dst_access_mask(vk::AccessFlags::SHADER_READ),
    ];
    let info = vk::RenderPassCreateInfo::default()
        .attachments(&attachments)
        .subpasses(&subpass)
        .dependencies(&dependencies);
    // SAFETY: valid create info; destroyed in `Raster::destroy`.
    unsafe { d.create_render_pass(&info, None) }.unwrap()
}

fn pipeline(
    d: &illum::ash::Device,
    render_pass: vk::RenderPass,
    layout: vk::PipelineLayout,
    (width, height): (u32, u32),
    normal: ImageFormat,
) -> vk::Pipeline {
    let module = |code: &[u32]| {
        // SAFETY: naga's SPIR-V for a module it validated.
        unsafe { d.create_shader_module(&vk::ShaderModuleCreateInfo::default().code(code), None) }
            .unwrap()
    };
    let (vs, fs) = (
        module(&spirv(naga::ShaderStage::Vertex, "vs", normal)),
        module(&spirv(naga::ShaderStage::Fragment, "fs", normal)),
    );
    let stages = [
        vk::PipelineShaderStageCreateInfo::default()
            .stage(vk::ShaderStageFlags::VERTEX)
            .module(vs)
            .name(c"vs"),
        vk::PipelineShaderStageCreateInfo::default()
            .stage(vk::ShaderStageFlags::FRAGMENT)
            .module(fs)
            .name(c"fs"),
    ];
    let bindings = [vk::VertexInputBindingDescription {
        binding: 0,
        stride: std::mem::size_of::<Vertex>() as u32,
        input_rate: vk::VertexInputRate::VERTEX,
    }];
    let attr = |location, format, offset| vk::VertexInputAttributeDescription {
        location,
        binding: 0,
        format,
        offset,
    };
    let attributes = [
        attr(0, vk::Format::R32G32B32_SFLOAT, 0),
        attr(1, vk::Format::R32G32B32_SFLOAT, 12),
        attr(2, vk::Format::R32G32B32A32_SFLOAT, 24),
    ];
    let vertex_input = vk::PipelineVertexInputStateCreateInfo::default()
        .vertex_binding_descriptions(&bindings)
        .vertex_attribute_descriptions(&attributes);
    let assembly = vk::PipelineInputAssemblyStateCreateInfo::default()
        .topology(vk::PrimitiveTopology::TRIANGLE_LIST);
    let viewports = [vk::Viewport {
        x: 0.0,
        y: 0.0,
        width: width as f32,
        height: height as f32,
        min_depth: 0.0,
        max_depth: 1.0,
    }];
    let scissors = [vk::Rect2D {
        offset: vk::Offset2D::default(),
        extent: vk::Extent2D { width, height },
    }];
    let viewport = vk::PipelineViewportStateCreateInfo::default()
        .viewports(&viewports)
        .scissors(&scissors);
    let raster = vk::PipelineRasterizationStateCreateInfo::default()
        .polygon_mode(vk::PolygonMode::FILL)
        .cull_mode(vk::CullModeFlags::NONE)
        .line_width(1.0);
    let multisample = vk::PipelineMultisampleStateCreateInfo::default()
        .rasterization_samples(vk::SampleCountFlags::TYPE_1);
    let depth = vk::PipelineDepthStencilStateCreateInfo::default()
        .depth_test_enable(true)
        .depth_write_enable(true)
        .depth_compare_op(vk::CompareOp::LESS);
    let blend = [vk::PipelineColorBlendAttachmentState::default()
        .color_write_mask(vk::ColorComponentFlags::RGBA); 2];
    let blend = vk::PipelineColorBlendStateCreateInfo::default().attachments(&blend);
    let info = vk::GraphicsPipelineCreateInfo::default()
        .stages(&stages)
        .vertex_input_state(&vertex_input)
        .input_assembly_state(&assembly)
        .viewport_state(&viewport)
        .rasterization_state(&raster)
        .multisample_state(&multisample)
        .depth_stencil_state(&depth)
        .color_blend_state(&blend)
        .layout(layout)
        .render_pass(render_pass)
        .subpass(0);
    // SAFETY: every state the pipeline needs is given; the modules and layout are live.
    let pipeline = unsafe { d.create_graphics_pipelines(vk::PipelineCache::null(), &[info], None) }
        .map_err(|(_, e)| e)
        .unwrap()[0];
    // SAFETY: the pipeline no longer needs its modules.
    unsafe {
        d.destroy_shader_module(vs, None);
        d.destroy_shader_module(fs, None);
    }
    pipeline
}
