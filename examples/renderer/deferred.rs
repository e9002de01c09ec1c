//! The deferred renderer's frame loop with illum as its lighting pass: per frame, the
//! G-buffer pass and illum's shading recorded into one command buffer, illum reading
//! the attachments directly (D32 depth, RGBA16F normals, RGBA8 sRGB albedo; positions
//! reconstructed from depth), several frames in flight, a moving light; then the last
//! frame checked against the f64 reference computed from the attachments read back,
//! and both paths timed side by side.

use std::time::Instant;

use glam::DVec3;
use illum::ash::vk;
use illum::cpu::reference;
use illum::gpu::engine::{
    reconstruction_matrix, DepthInput, Engine, EngineOptions, GpuInputs, ImageFormat,
};
use illum::gpu::formats;
use illum::gpu::{Gpu, GpuOptions, Validation};
use illum::scene::Light;
use illum::{compare, Backend, GBuffer, GBufferDesc, Plan, PlanOptions, Scene};
use serde::Serialize;

use super::raster::{self, Raster};
use super::{App, FrameSync, HostBuffer};

pub struct Options {
    pub width: u32,
    pub height: u32,
    /// Lights: the demo's three, then point lights on a ring.
    pub lights: usize,
    pub frames: usize,
    pub frames_in_flight: usize,
    /// Repeats of each timed path.
    pub repeats: usize,
    /// The normal and albedo attachments' formats.
    pub normals: ImageFormat,
    pub albedo: ImageFormat,
    /// Read the normal and albedo attachments as storage images (RGBA16F/32F only).
    pub storage_inputs: bool,
    /// The lights past the demo's three are small ranged lights over the floor (glTF
    /// attenuation, range 0.4) instead of unranged ones on a ring.
    pub ranged: bool,
    /// For light counts beyond the f64 reference's and the unculled loop's reach: time
    /// only the recorded frames (from the attachments and from buffers), and check the
    /// frame recorded from the read-back G-buffer against `Gpu::shade` of the same
    /// G-buffer bit for bit instead of against the reference (both cull, and a culled
    /// image is the unculled one's bits).
    pub many_lights: bool,
    /// Entries of one tile's own light list on the GPU (the engine's default when None).
    pub tile_capacity: Option<u32>,
}

impl Default for Options {
    fn default() -> Self {
        Options {
            width: 640,
            height: 360,
            lights: 3,
            frames: 8,
            frames_in_flight: 2,
            repeats: 7,
            normals: raster::NORMAL,
            albedo: raster::ALBEDO,
            storage_inputs: false,
            ranged: false,
            many_lights: false,
            tile_capacity: None,
        }
    }
}

#[derive(Debug, Serialize)]
pub struct Report {
    pub frames: usize,
    pub frames_in_flight: usize,
    pub width: u32,
    pub height: u32,
    pub lights: usize,
    pub device: String,
    /// What the last frame was checked against: "reference" (within its bound) or,
    /// with `many_lights`, "host path bits" (`matches_host_path` then means the same
    /// bits, and `within_tolerance` is not measured).
    pub checked_against: &'static str,
    pub within_tolerance: bool,
    pub max_rel_err: f64,
    pub max_bound_ratio: f64,
    pub validation_messages: usize,
    pub sync_validation: bool,
    pub allocations_after_warmup: u64,
    pub ms_per_frame_recorded: f64,
    pub ms_per_frame_host_path: f64,
    /// The record path on the same G-buffer from RGBA32F storage buffers (the decoded
    /// attachments, positions as reconstructed in f64), same run: what the image reads
    /// and the reconstruction cost.
    pub ms_per_frame_recorded_buffers: f64,
    /// The record path without its GPU culling, same inputs, same run.
    pub ms_per_frame_recorded_unculled: f64,
    /// Whether the recorded frames culled lights by tile on the GPU.
    pub gpu_culled: bool,
    /// The GPU culling's counts of the last frame: pairs the shading evaluated, and
    /// surface pixels × lights (0 when it did not cull).
    pub pairs_evaluated: u64,
    pub pairs_total: u64,
    /// Tiles and groups of the last frame whose list did not fit and got every light.
    pub overflowed_tiles: u32,
    pub overflowed_groups: u32,
    pub dispatches_per_frame: usize,
    /// Background pixels of the G-buffer (the rest are surface).
    pub background_pixels: u64,
    /// Whether `Gpu::shade` on the G-buffer read back (positions reconstructed from
    /// the same depth in f64) is within the reference's bound as well. Not the same
    /// bits: the record path reconstructs the positions in f32, within the depth term.
    pub matches_host_path: bool,
    /// What illum read, and how.
    pub inputs: String,
    #[serde(skip)]
    pub messages: Vec<String>,
}

impl Report {
    pub fn passed(&self) -> bool {
        (self.within_tolerance || self.checked_against == "host path bits")
            && self.validation_messages == 0
            && self.sync_validation
            && self.matches_host_path
    }
}

/// The demo's scene seen from the origin: the renderer renders camera-relative, so
/// its depth reconstructs eye-relative positions (the eye handed to illum is the
/// origin).
fn scene(lights: usize, eye: DVec3, ranged: bool) -> Scene {
    let mut s = illum::demo::default_scene(1, 1).0;
    if ranged {
        for k in s.lights.len()..lights {
            // Two coprime strides of a lattice over the floor in view.
            let (a, b) = (
                (k as f64 * 0.618_034).fract(),
                (k as f64 * 0.754_878).fract(),
            );
            s.lights.push(Light::Point {
                position: [-5.0 + 10.0 * a, 0.1, -6.0 + 10.0 * b],
                emitter: illum::scene::Emitter {
                    color: illum::scene::Rgb([1.0, 0.8, 0.6]),
                    intensity: 0.2,
                    ..Default::default()
                },
                falloff: illum::scene::Falloff {
                    attenuation: illum::scene::Attenuation::Gltf { range: Some(0.4) },
                    ..Default::default()
                },
            });
        }
    }
    for k in s.lights.len()..lights {
        let a = k as f64 * 2.399_963; // the golden angle: a ring without repeats
        let mut l = s.lights[1].clone();
        if let Light::Point { position, .. } = &mut l {
            *position = [3.0 * a.cos(), 0.4 + (k % 5) as f64 * 0.4, 3.0 * a.sin()];
        }
        l.emitter_mut().intensity = 0.15;
        s.lights.push(l);
    }
    for l in &mut s.lights {
        if let Light::Point { position, .. } = l {
            *position = (DVec3::from_array(*position) - eye).to_array();
        }
    }
    s.eye = [0.0; 3];
    s
}

fn at_frame(base: &Scene, f: usize) -> Scene {
    let mut s = base.clone();
    if let Some(Light::Point { position, .. }) = s.lights.get_mut(1) {
        position[0] += 1.5 * (f as f64 * 0.7).sin();
    }
    s
}

/// The median, NaN for no values (a path not timed).
fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v.get(v.len() / 2).copied().unwrap_or(f64::NAN)
}

/// The renderer's per-slot objects around one engine.
struct Frames<'a> {
    app: &'a App,
    engine: Engine,
    /// The same engine without GPU culling, for the timing beside it.
    unculled: Engine,
    raster: Raster,
    slots: Vec<raster::Frame>,
    outputs: Vec<HostBuffer>,
    sync: Vec<FrameSync>,
    push: Vec<u8>,
    /// Clip space to eye-relative positions, in f64.
    inverse_view_proj: [[f64; 4]; 4],
}

impl<'a> Frames<'a> {
    fn new(app: &'a App, o: &Options, eye: DVec3) -> Frames<'a> {
        // SAFETY: the app's handles, its device created with `requirements()`; every
        // frame's fence is waited for before the engine drops (`destroy`), and the
        // engine drops before the app destroys its device.
        // Its light count is the same every frame: one pipeline with the loop written
        // out, as the host path it is compared with has.
        let mut options = EngineOptions::new()
            .frames_in_flight(o.frames_in_flight)
            .unrolled_loops(true);
        if let Some(capacity) = o.tile_capacity {
            options = options.max_lights_per_tile(capacity);
        }
        let engine = unsafe { Engine::from_raw(app.handles(), options, None) }
            .expect("illum on the renderer's device");
        // SAFETY: as above.
        let unculled = unsafe {
            Engine::from_raw(
                app.handles(),
                EngineOptions::new()
                    .frames_in_flight(o.frames_in_flight)
                    .unrolled_loops(true)
                    .gpu_culling(false),
                None,
            )
        }
        .expect("illum on the renderer's device");
        let raster = Raster::new(
            app,
            (o.width, o.height),
            eye,
            (o.normals, o.albedo),
            o.storage_inputs,
        );
        let n = o.frames_in_flight;
        let bytes = o.width as u64 * o.height as u64 * 16;
        let mut push = Vec::with_capacity(80);
        push.extend_from_slice(bytemuck::cast_slice(&raster::view_proj(
            eye, o.width, o.height,
        )));
        let eye4 = [eye.x as f32, eye.y as f32, eye.z as f32, 0.0];
        push.extend_from_slice(bytemuck::cast_slice(&eye4));
        Frames {
            slots: (0..n).map(|_| raster.frame(app)).collect(),
            outputs: (0..n)
                .map(|_| app.host_buffer(bytes, vk::BufferUsageFlags::STORAGE_BUFFER))
                .collect(),
            sync: (0..n).map(|_| app.frame_sync()).collect(),
            app,
            engine,
            unculled,
            inverse_view_proj: raster::inverse_view_proj(eye, o.width, o.height),
            raster,
            push,
        }
    }

    fn inputs(&self, slot: usize) -> GpuInputs {
        let f = &self.slots[slot];
        let read = |i: &super::images::DeviceImage| {
            if self.raster.storage_inputs {
                i.storage()
            } else {
                i.sampled()
            }
        };
        GpuInputs::new(read(&f.normal), self.outputs[slot].gpu())
            .albedo(read(&f.albedo))
            .depth(DepthInput {
                depth: f.depth.sampled(),
                inverse_view_projection: self.inverse_view_proj,
                eye: [0.0; 3],
            })
    }

    /// One frame: the G-buffer pass, then illum, in one command buffer; returns what
    /// illum recorded.
    fn frame(&self, slot: usize, s: &Scene, plan: &Plan) -> illum::gpu::RecordedFrame {
        let (app, cb) = (self.app, self.sync[slot].cb);
        app.begin(&self.sync[slot]);
        self.raster.record(app, cb, &self.slots[slot], &self.push);
        // The contract's "before": the render pass's dependency into EXTERNAL made the
        // attachments visible to compute reads, in SHADER_READ_ONLY_OPTIMAL; the slot's
        // last shading of this output finished before it is written again.
        let write = (
            vk::PipelineStageFlags::COMPUTE_SHADER,
            vk::AccessFlags::SHADER_WRITE,
        );
        app.barrier(cb, write, write);
        // SAFETY: `cb` is recording outside the render pass; the slot's fence was
        // waited for in `begin`; every buffer lives until after the last wait.
        let recorded =
            unsafe { self.engine.record(slot, cb, s, plan, &self.inputs(slot)) }.expect("recorded");
        // The contract's "after": the host reads the output.
        app.barrier(
            cb,
            (
                vk::PipelineStageFlags::COMPUTE_SHADER,
                vk::AccessFlags::SHADER_WRITE,
            ),
            (vk::PipelineStageFlags::HOST, vk::AccessFlags::HOST_READ),
        );
        app.submit(&self.sync[slot]);
        recorded
    }

    /// Ms of illum's recorded dispatches alone, in their own submission, waited for.
    fn time_shading(&self, slot: usize, s: &Scene, plan: &Plan) -> f64 {
        self.time_shading_from(slot, s, plan, &self.inputs(slot))
    }

    /// As [`Frames::time_shading`], reading `inputs`.
    fn time_shading_from(&self, slot: usize, s: &Scene, plan: &Plan, inputs: &GpuInputs) -> f64 {
        self.time_shading_with(&self.engine, slot, s, plan, inputs)
    }

    /// As [`Frames::time_shading_from`], with `engine` (one of the two on the device).
    fn time_shading_with(
        &self,
        engine: &Engine,
        slot: usize,
        s: &Scene,
        plan: &Plan,
        inputs: &GpuInputs,
    ) -> f64 {
        let t = Instant::now();
        let cb = self.sync[slot].cb;
        self.app.begin(&self.sync[slot]);
        // The slot's last write of the output finished before this one.
        let write = (
            vk::PipelineStageFlags::COMPUTE_SHADER,
            vk::AccessFlags::SHADER_WRITE,
        );
        self.app.barrier(cb, write, write);
        // SAFETY: as in `frame`; the other engine's slot `slot` records into the same
        // command buffer, whose fence `begin` waited for, and reads the same inputs.
        unsafe { engine.record(slot, cb, s, plan, inputs) }.expect("recorded");
        self.app.submit(&self.sync[slot]);
        self.wait(slot);
        t.elapsed().as_secs_f64() * 1e3
    }

    fn wait(&self, slot: usize) {
        // SAFETY: the slot's fence, of this device.
        unsafe {
            self.app
                .device
                .wait_for_fences(&[self.sync[slot].fence], true, u64::MAX)
        }
        .unwrap()
    }

    fn output(&self, slot: usize, width: u32, height: u32) -> illum::Image {
        illum::Image {
            width,
            height,
            pixels: self.outputs[slot]
                .floats()
                .chunks_exact(4)
                .map(|c| [c[0], c[1], c[2]])
                .collect(),
        }
    }

    /// The G-buffer slot `slot`'s attachments hold, decoded as illum reads them, with
    /// the positions reconstructed from the depth in f64, and each pixel's position
    /// error of the f32 reconstruction relative to |P − eye|
    /// (`tolerance::depth_reconstruction`, plus u for the G-buffer's f32 rounding).
    fn read_gbuffer(&self, slot: usize, width: u32, height: u32) -> (GBuffer, Vec<f64>) {
        let app = self.app;
        let f = &self.slots[slot];
        let pixels = width as u64 * height as u64;
        let usage = vk::BufferUsageFlags::TRANSFER_DST;
        let (nf, af) = (self.raster.normal_format, self.raster.albedo_format);
        let texels = [nf, af, raster::DEPTH]
            .map(|f| app.host_buffer(pixels * f.texel_bytes() as u64, usage));
        let sync = app.frame_sync();
        app.begin(&sync);
        let color = raster::color_layout(self.raster.storage_inputs);
        let layouts = [color, color, vk::ImageLayout::SHADER_READ_ONLY_OPTIMAL];
        for ((image, buffer), layout) in [&f.normal, &f.albedo, &f.depth]
            .into_iter()
            .zip(&texels)
            .zip(layouts)
        {
            app.read_attachment(sync.cb, image, layout, buffer);
        }
        app.submit(&sync);
        app.destroy_sync(sync);
        let normals = decode(nf, &texels[0]);
        let albedo = decode(af, &texels[1]);
        let m = reconstruction_matrix(&self.inverse_view_proj, [0.0; 3], width, height);
        let mm = glam::DMat4::from_cols_array_2d(&m);
        let mut positions = Vec::new();
        let mut error = Vec::new();
        for (i, &d) in texels[2].floats().iter().enumerate() {
            let (x, y) = (i as u32 % width, i as u32 / width);
            let v = [x as f64 + 0.5, y as f64 + 0.5, d as f64, 1.0];
            let q = mm * glam::DVec4::from_array(v);
            let p = q.truncate() / q.w;
            positions.push(p.as_vec3().to_array());
            let rel = illum::tolerance::depth_reconstruction(&m, v) / p.length();
            error.push(rel + illum::tolerance::U);
        }
        for b in texels {
            app.destroy_buffer(b);
        }
        let g = GBuffer::new(width, height, normals, Some(positions), Some(albedo))
            .expect("sizes match");
        (g, error)
    }

    fn destroy(self) {
        for s in self.sync {
            self.app.destroy_sync(s);
        }
        drop(self.engine);
        drop(self.unculled);
        for f in self.slots {
            self.raster.destroy_frame(self.app, f);
        }
        for b in self.outputs {
            self.app.destroy_buffer(b);
        }
        self.raster.destroy(self.app);
    }
}

/// Runs the loop and the checks.
pub fn run(o: &Options) -> Report {
    let app = App::new();
    let eye = DVec3::from_array(illum::demo::default_scene(1, 1).0.eye);
    let base = scene(o.lights, eye, o.ranged);
    let desc = GBufferDesc {
        width: o.width,
        height: o.height,
        layers: 0,
    };
    let frames = Frames::new(&app, o, eye);
    let first = Plan::for_description(&base, desc, PlanOptions::new()).expect("valid scene");
    frames
        .engine
        .prepare_inputs(&base, &first, &frames.inputs(0))
        .expect("pipelines ready");
    frames
        .unculled
        .prepare_inputs(&base, &first, &frames.inputs(0))
        .expect("pipelines ready");
    let (mut warm, mut last, mut dispatches, mut gpu_culled) = (0, None, 0, false);
    for f in 0..o.frames {
        let slot = f % o.frames_in_flight;
        let s = at_frame(&base, f);
        let plan = Plan::for_description(&s, desc, PlanOptions::new()).expect("valid scene");
        let recorded = frames.frame(slot, &s, &plan);
        dispatches = recorded.recorded.dispatches;
        gpu_culled = recorded.variant.culled;
        if f == 0 {
            warm = frames.engine.device_allocations();
        }
        last = Some((s, plan, slot));
    }
    let (s, plan, slot) = last.expect("at least one frame");
    (0..o.frames_in_flight).for_each(|k| frames.wait(k));
    let allocations_after_warmup = frames.engine.device_allocations() - warm;
    let pairs = frames.engine.pair_counts(slot).unwrap_or_default();
    let (g, position_error) = frames.read_gbuffer(slot, o.width, o.height);
    let got = frames.output(slot, o.width, o.height);
    let check = (!o.many_lights).then(|| {
        compare::compare(
            &got,
            &reference::shade_with_position_error(&s, &g, &position_error),
        )
    });

    // Timing, side by side on the same G-buffer and scene, interleaved so that both
    // paths see the same machine load.
    let host = (!o.many_lights).then(|| HostPath::new(&s, &g, &plan));
    let buffers = Buffers::new(&app, &s, &g);
    let from_buffers = GpuInputs::new(buffers.0[0].gpu(), frames.outputs[slot].gpu())
        .positions(buffers.0[1].gpu())
        .albedo(buffers.0[2].gpu());
    frames
        .engine
        .prepare_inputs(&s, &plan, &from_buffers)
        .expect("pipelines ready");
    let matches_host_path = match &host {
        Some(host) => host.within_tolerance,
        None => {
            frames.time_shading_from(slot, &s, &plan, &from_buffers);
            let (recorded, host) = (
                frames.output(slot, o.width, o.height),
                host_image(&s, &g, &plan),
            );
            let same = same_bits(&recorded, &host);
            if !same {
                report_differences(&recorded, &host, o.width);
            }
            same
        }
    };
    let (mut recorded_ms, mut host_ms, mut buffers_ms) = (Vec::new(), Vec::new(), Vec::new());
    let mut unculled_ms = Vec::new();
    for _ in 0..o.repeats {
        recorded_ms.push(frames.time_shading(slot, &s, &plan));
        if let Some(host) = &host {
            unculled_ms.push(frames.time_shading_with(
                &frames.unculled,
                slot,
                &s,
                &plan,
                &frames.inputs(slot),
            ));
            host_ms.push(host.time());
        }
        buffers_ms.push(frames.time_shading_from(slot, &s, &plan, &from_buffers));
    }
    buffers.destroy(&app);
    frames.destroy();
    let messages = app.take_messages();
    Report {
        frames: o.frames,
        frames_in_flight: o.frames_in_flight,
        width: o.width,
        height: o.height,
        lights: s.lights.len(),
        device: device_name(&app),
        checked_against: if check.is_some() {
            "reference"
        } else {
            "host path bits"
        },
        within_tolerance: check.as_ref().is_some_and(|c| c.within_tolerance()),
        max_rel_err: check.as_ref().map_or(f64::NAN, |c| c.max_rel_err),
        max_bound_ratio: check.as_ref().map_or(f64::NAN, |c| c.max_bound_ratio),
        validation_messages: messages.len(),
        sync_validation: app.sync_validation,
        allocations_after_warmup,
        ms_per_frame_recorded: median(recorded_ms),
        ms_per_frame_host_path: median(host_ms),
        ms_per_frame_recorded_buffers: median(buffers_ms),
        ms_per_frame_recorded_unculled: median(unculled_ms),
        gpu_culled,
        pairs_evaluated: pairs.evaluated,
        pairs_total: pairs.total,
        overflowed_tiles: pairs.overflowed_tiles,
        overflowed_groups: pairs.overflowed_groups,
        dispatches_per_frame: dispatches,
        background_pixels: g.diagnostics().background_pixels,
        matches_host_path,
        inputs: format!(
            "{} images: D32 depth (positions reconstructed), {:?} normals, {:?} albedo",
            if o.storage_inputs {
                "storage (depth: sampled)"
            } else {
                "sampled"
            },
            o.normals,
            o.albedo
        ),
        messages,
    }
}

/// `Gpu::shade`'s image of `s` on `g` (its own device, under the validation layer).
fn host_image(s: &Scene, g: &GBuffer, plan: &Plan) -> illum::Image {
    let gpu = Gpu::new(GpuOptions {
        validation: Validation::Required,
        ..Default::default()
    })
    .expect("the host path's device");
    // With the G-buffer, so that the host culls too (and sums in one pass, as the
    // record path's culled frame does).
    let plan = Plan::for_gbuffer(s, g, plan.options()).expect("valid");
    let image = gpu.shade(s, g, &plan).expect("host path").image;
    let messages = gpu.take_validation_messages();
    assert!(messages.is_empty(), "{}", messages.join("\n"));
    image
}

/// On stderr: how many pixels of the recorded image differ from the host path's, and
/// the first few, for a failed check.
fn report_differences(recorded: &illum::Image, host: &illum::Image, width: u32) {
    let differing: Vec<usize> = (0..recorded.pixels.len().min(host.pixels.len()))
        .filter(|&i| !same_bits_pixel(recorded.pixels[i], host.pixels[i]))
        .collect();
    eprintln!(
        "{} of {} pixels differ from the host path's",
        differing.len(),
        recorded.pixels.len()
    );
    for &i in differing.iter().take(8) {
        eprintln!(
            "  pixel ({}, {}): recorded {:?}, host path {:?}",
            i as u32 % width,
            i as u32 / width,
            recorded.pixels[i],
            host.pixels[i]
        );
    }
}

fn same_bits_pixel(x: [f32; 3], y: [f32; 3]) -> bool {
    (0..3).all(|c| x[c].to_bits() == y[c].to_bits() || (x[c].is_nan() && y[c].is_nan()))
}

/// Whether two images hold the same bits (NaN by class).
fn same_bits(a: &illum::Image, b: &illum::Image) -> bool {
    a.pixels.len() == b.pixels.len()
        && a.pixels
            .iter()
            .zip(&b.pixels)
            .all(|(x, y)| same_bits_pixel(*x, *y))
}

/// Texels of `format` as the rgb values illum reads from them.
fn decode(format: ImageFormat, texels: &HostBuffer) -> Vec<[f32; 3]> {
    let floats = texels.floats();
    let bytes: &[u8] = bytemuck::cast_slice(floats);
    let halves: &[u16] = bytemuck::cast_slice(floats);
    match format {
        ImageFormat::Rgba32Float => floats.chunks_exact(4).map(|c| [c[0], c[1], c[2]]).collect(),
        ImageFormat::Rgba16Float => halves
            .chunks_exact(4)
            .map(|c| [0, 1, 2].map(|k| formats::f16_to_f32(c[k])))
            .collect(),
        ImageFormat::Rgb10A2Unorm => floats
            .iter()
            .map(|t| formats::rgb10a2_normal(t.to_bits()))
            .collect(),
        ImageFormat::Rgba8Unorm => bytes
            .chunks_exact(4)
            .map(|c| [0, 1, 2].map(|k| formats::unorm8(c[k])))
            .collect(),
        ImageFormat::Rgba8Srgb => bytes
            .chunks_exact(4)
            .map(|c| [0, 1, 2].map(|k| formats::srgb8(c[k])))
            .collect(),
        other => panic!("no attachment of {other:?}"),
    }
}

/// The read-back G-buffer in the renderer's storage buffers, in illum's buffer layout.
struct Buffers([HostBuffer; 3]);

impl Buffers {
    fn new(app: &App, s: &Scene, g: &GBuffer) -> Buffers {
        use illum::kernel::pack;
        let bytes = g.pixel_count() as u64 * 16;
        let usage = vk::BufferUsageFlags::STORAGE_BUFFER;
        let mut b = [0, 1, 2].map(|_| app.host_buffer(bytes, usage));
        pack::fill_normals(b[0].floats_mut(), g);
        pack::fill_positions(b[1].floats_mut(), g, s.eye);
        pack::fill_rgb(b[2].floats_mut(), g, g.albedo());
        Buffers(b)
    }

    fn destroy(self, app: &App) {
        for b in self.0 {
            app.destroy_buffer(b);
        }
    }
}

/// `Gpu::shade` on the same G-buffer and scene, on its own device under validation
/// like the recorded path.
struct HostPath<'a> {
    gpu: Gpu,
    scene: &'a Scene,
    g: &'a GBuffer,
    plan: Plan,
    /// Whether its first run was within the reference's bound.
    within_tolerance: bool,
}

impl<'a> HostPath<'a> {
    fn new(scene: &'a Scene, g: &'a GBuffer, plan: &Plan) -> HostPath<'a> {
        let gpu = Gpu::new(GpuOptions {
            validation: Validation::Required,
            ..Default::default()
        })
        .expect("the host path's device");
        let plan = Plan::for_description(scene, g.description(), plan.options()).expect("valid");
        let image = gpu.shade(scene, g, &plan).expect("host path").image;
        let within_tolerance =
            compare::compare(&image, &reference::shade(scene, g)).within_tolerance();
        HostPath {
            gpu,
            scene,
            g,
            plan,
            within_tolerance,
        }
    }

    /// Ms of one `Gpu::shade`.
    fn time(&self) -> f64 {
        let t = Instant::now();
        self.gpu
            .shade(self.scene, self.g, &self.plan)
            .expect("host path");
        t.elapsed().as_secs_f64() * 1e3
    }
}

impl Drop for HostPath<'_> {
    fn drop(&mut self) {
        let messages = self.gpu.take_validation_messages();
        assert!(messages.is_empty(), "{}", messages.join("\n"));
    }
}

fn device_name(app: &App) -> String {
    // SAFETY: plain query on the app's live instance.
    let props = unsafe { app.instance.get_physical_device_properties(app.physical) };
    props
        .device_name_as_c_str()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_default()
}
