//! The GPU backend: a safe evaluator over the private Vulkan layer.
//!
//! One [`Gpu`] owns an instance, a device and a cache of pipelines keyed by
//! [`VariantKey`]; [`Gpu::shade`] uploads what the [`Plan`] needs, runs the passes and
//! reads the radiance back.

pub mod layout;
mod passes;
pub(crate) mod upload;

use std::collections::HashMap;
use std::sync::{Arc, Mutex};
use std::time::Instant;

use serde::Serialize;

use crate::error::Result;
use crate::gbuffer::{GBuffer, Image};
use crate::plan::{Plan, VariantKey};
use crate::scene::Scene;
pub use crate::shader::LightLoop;
use crate::vk::{self, Buffer, BufferRange, ComputePipeline, MemoryUse, Pass};
use layout::{GpuParams, BINDING_KINDS, LIGHT_STRIDE, PIXEL_FLOATS, PIXEL_STRIDE, SCALAR_STRIDE};

pub use crate::vk::assign;
pub use crate::vk::{list_devices, DeviceInfo, DeviceType, Validation};

/// How to open the GPU backend.
#[derive(Clone, Debug)]
pub struct GpuOptions {
    /// `auto` (a real GPU if any, else lavapipe), `lavapipe`, an index from
    /// `illum devices`, or a substring of a device name.
    pub device: String,
    pub validation: Validation,
    /// Lower the pixels of one pass below the device's limit (tests use this to
    /// exercise the splitting on any device).
    pub max_pixels_per_pass: Option<u64>,
    /// Lower the lights of one chunk below the device's limit.
    pub max_lights_per_chunk: Option<u64>,
    /// WGSL to use instead of `shaders/shade.wgsl`, with the same interface. Only for
    /// testing that conformance catches a wrong shader (mutation tests).
    pub shader_source: Option<String>,
    /// Read lights in subgroup-broadcast groups where the device and the variant
    /// allow ([`crate::shader::LightLoop`]); off: one light at a time everywhere.
    pub light_groups: bool,
}

impl Default for GpuOptions {
    fn default() -> Self {
        GpuOptions {
            device: "auto".into(),
            validation: Validation::Auto,
            max_pixels_per_pass: None,
            max_lights_per_chunk: None,
            shader_source: None,
            light_groups: true,
        }
    }
}

/// Wall-clock time of each stage, in milliseconds.
#[derive(Clone, Debug, Default, Serialize)]
pub struct Timings {
    pub upload: f64,
    /// Shader compilation and pipeline creation (0 when the variant was cached).
    pub compile: f64,
    pub compute: f64,
    pub readback: f64,
    pub total: f64,
}

/// The result of one GPU evaluation.
#[derive(Clone, Debug)]
pub struct GpuRun {
    pub image: Image,
    pub timings: Timings,
    /// Dispatches submitted (pixel passes × light chunks).
    pub dispatches: usize,
    /// The variant that ran (the plan's, less culling when the device could not
    /// take it).
    pub variant: VariantKey,
    /// How the shader read the lights.
    pub light_loop: LightLoop,
    /// Lights uploaded.
    pub lights: usize,
    /// Pixel-light pairs scheduled: pixels × lights, or the tile lists' surface
    /// pixel × listed light pairs when culled.
    pub pixel_lights: u64,
}

/// The GPU evaluator.
pub struct Gpu {
    device: Arc<vk::Device>,
    pipelines: Mutex<HashMap<(VariantKey, LightLoop), Arc<ComputePipeline>>>,
    options: GpuOptions,
}

fn ms(since: Instant) -> f64 {
    since.elapsed().as_secs_f64() * 1e3
}

impl Gpu {
    /// Opens the device `options.device` names.
    pub fn new(options: GpuOptions) -> Result<Gpu> {
        let instance = vk::Instance::new(options.validation)?;
        let device = vk::Device::new(instance, &options.device)?;
        Ok(Gpu {
            device,
            pipelines: Mutex::new(HashMap::new()),
            options,
        })
    }

    /// The device in use.
    pub fn info(&self) -> &DeviceInfo {
        self.device.info()
    }

    /// Whether the validation layer is on for this evaluator.
    pub fn validation_enabled(&self) -> bool {
        self.device.instance().validation_enabled()
    }

    /// Takes every validation message reported since the last call.
    pub fn take_validation_messages(&self) -> Vec<String> {
        self.device.instance().canary().drain()
    }

    /// The light loop this evaluator uses for `key` with `lights` lights.
    pub fn light_loop(&self, key: &VariantKey, lights: usize) -> LightLoop {
        let limits = self.device.limits();
        LightLoop::for_variant(
            key,
            lights,
            limits.subgroup_size,
            limits.subgroup_shuffle && self.options.light_groups,
        )
    }

    /// The pipeline of `key` with `light_loop`, compiled on first use (and whether it
    /// was compiled now).
    fn pipeline(
        &self,
        key: VariantKey,
        light_loop: LightLoop,
    ) -> Result<(Arc<ComputePipeline>, bool)> {
        let mut cache = self.pipelines.lock().unwrap_or_else(|p| p.into_inner());
        if let Some(p) = cache.get(&(key, light_loop)) {
            return Ok((p.clone(), false));
        }
        let spirv = match &self.options.shader_source {
            Some(source) => crate::shader::compile_source(source, &key, light_loop)?,
            None => crate::shader::compile_loop(&key, light_loop)?,
        };
        let entry = std::ffi::CString::new(light_loop.entry_point()).expect("no NUL in names");
        let pipeline = Arc::new(ComputePipeline::new(
            &self.device,
            &spirv,
            &entry,
            &BINDING_KINDS,
            std::mem::size_of::<GpuParams>() as u32,
        )?);
        cache.insert((key, light_loop), pipeline.clone());
        Ok((pipeline, true))
    }

    /// Compiles the pipeline for `key` with `lights` lights now rather than on first
    /// use.
    pub fn prepare(&self, key: VariantKey, lights: usize) -> Result<()> {
        self.pipeline(key, self.light_loop(&key, lights))
            .map(|_| ())
    }

    /// Shades `gbuffer` under `scene`, doing what `plan` says.
    pub fn shade(&self, scene: &Scene, gbuffer: &GBuffer, plan: &Plan) -> Result<GpuRun> {
        self.shade_with(scene, gbuffer, plan, true)
    }

    /// As [`Gpu::shade`]; `light_groups: false` reads one light at a time even where
    /// grouped reads are possible (to measure or test the two against each other).
    pub fn shade_with(
        &self,
        scene: &Scene,
        gbuffer: &GBuffer,
        plan: &Plan,
        light_groups: bool,
    ) -> Result<GpuRun> {
        crate::require_channels(gbuffer, plan)?;
        let start = Instant::now();
        let mut timings = Timings::default();
        let pixels = gbuffer.pixel_count() as u64;
        let channel_bytes = pixels * PIXEL_STRIDE;

        // Upload.
        let t = Instant::now();
        let layers = gbuffer.materials();
        let bits = plan.variant.material;
        use crate::gbuffer::layer_bits::*;
        let upload_buffer = |wanted: bool| -> Result<Option<Buffer>> {
            wanted
                .then(|| Buffer::new(&self.device, channel_bytes, MemoryUse::Upload))
                .transpose()
        };
        let mut normals = Buffer::new(&self.device, channel_bytes, MemoryUse::Upload)?;
        let mut positions = upload_buffer(plan.positions)?;
        let mut albedo = upload_buffer(plan.albedo)?;
        let mut kd_layer = upload_buffer(bits & KD != 0)?;
        let mut ks_layer = upload_buffer(bits & KS != 0)?;
        let mut ka_layer = upload_buffer(bits & KA != 0)?;
        let mut emission_layer = upload_buffer(bits & EMISSION != 0)?;
        let mut shininess_layer = (bits & SHININESS != 0)
            .then(|| Buffer::new(&self.device, pixels * SCALAR_STRIDE, MemoryUse::Upload))
            .transpose()?;
        // Each channel is filled on its own thread (they are independent), after the
        // pixel classes they all read are computed (on every core).
        gbuffer.classes();
        std::thread::scope(|s| {
            s.spawn(|| upload::fill_normals(as_f32(normals.bytes_mut()), gbuffer));
            if let Some(b) = positions.as_mut() {
                s.spawn(|| upload::fill_positions(as_f32(b.bytes_mut()), gbuffer, scene.eye));
            }
            for (b, data) in [
                (albedo.as_mut(), gbuffer.albedo()),
                (kd_layer.as_mut(), layers.kd.as_deref()),
                (ks_layer.as_mut(), layers.ks.as_deref()),
                (ka_layer.as_mut(), layers.ka.as_deref()),
                (emission_layer.as_mut(), layers.emission.as_deref()),
            ] {
                if let Some(b) = b {
                    s.spawn(move || upload::fill_rgb(as_f32(b.bytes_mut()), gbuffer, data));
                }
            }
            if let Some(b) = shininess_layer.as_mut() {
                let data = layers.shininess.as_deref();
                s.spawn(move || upload::fill_scalar(as_f32(b.bytes_mut()), gbuffer, data));
            }
        });
        let prescale = upload::Prescale::of(scene, plan);
        let light_data = upload::lights(scene, plan, prescale);
        let lights = if light_data.is_empty() {
            None
        } else {
            let mut b = Buffer::new(
                &self.device,
                light_data.len() as u64 * LIGHT_STRIDE,
                MemoryUse::Upload,
            )?;
            b.bytes_mut()[..light_data.len() * LIGHT_STRIDE as usize]
                .copy_from_slice(bytemuck::cast_slice(&light_data));
            Some(b)
        };
        // Stands in for every binding the variant does not read.
        let unused = Buffer::new(&self.device, LIGHT_STRIDE, MemoryUse::Upload)?;
        let unused_range = BufferRange::whole(&unused);
        let radiance = Buffer::new(&self.device, channel_bytes, MemoryUse::Readback)?;
        timings.upload = ms(t);

        // Tiled culling binds every light at once; when the lists or the lights do not
        // fit one binding (or light chunks are forced), shade without it: culling
        // only ever saves time.
        let limits = self.device.limits();
        let fits = |bytes: u64| bytes <= limits.max_storage_buffer_range;
        let tiles = plan.tiles.as_ref().filter(|t| {
            plan.variant.culled
                && self.options.max_lights_per_chunk.is_none()
                && fits(light_data.len() as u64 * LIGHT_STRIDE)
                && fits(t.indices.len() as u64 * 4)
                && fits(t.ranges.len() as u64 * 8)
        });
        let variant = VariantKey {
            culled: tiles.is_some(),
            ..plan.variant
        };
        let tile_buffers = match tiles {
            Some(t) => {
                let mut ranges =
                    Buffer::new(&self.device, t.ranges.len() as u64 * 8, MemoryUse::Upload)?;
                ranges.bytes_mut()[..t.ranges.len() * 8]
                    .copy_from_slice(bytemuck::cast_slice(&t.ranges));
                let mut indices =
                    Buffer::new(&self.device, t.indices.len() as u64 * 4, MemoryUse::Upload)?;
                indices.bytes_mut()[..t.indices.len() * 4]
                    .copy_from_slice(bytemuck::cast_slice(&t.indices));
                Some((ranges, indices))
            }
            None => None,
        };

        let t = Instant::now();
        let light_loop = if light_groups {
            self.light_loop(&variant, light_data.len())
        } else {
            LightLoop::Each
        };
        let (pipeline, compiled) = self.pipeline(variant, light_loop)?;
        timings.compile = if compiled { ms(t) } else { 0.0 };

        // Passes.
        let pixel_spans = passes::pixel_passes(limits, pixels, self.options.max_pixels_per_pass);
        let light_spans = if tiles.is_some() {
            vec![passes::Span {
                start: 0,
                count: light_data.len() as u64,
            }]
        } else {
            passes::light_chunks(
                limits,
                light_data.len() as u64,
                self.options.max_lights_per_chunk,
            )
        };
        let base = upload::params(scene, plan, prescale);
        let mut work = Vec::new();
        for &ps in &pixel_spans {
            for (k, &ls) in light_spans.iter().enumerate() {
                let params = GpuParams {
                    pixel_count: ps.count as u32,
                    light_count: ls.count as u32,
                    first_chunk: (k == 0) as u32,
                    pixel_base: ps.start as u32,
                    width: gbuffer.width(),
                    tiles_x: tiles.map_or(0, |t| t.tiles_x),
                    tile_size: crate::cull::TILE,
                    ..base
                };
                // Tiled culling reads every light from the storage binding; otherwise
                // the chunk's lights come from the uniform one.
                let (chunk_range, all_range) = match &lights {
                    Some(b) if tiles.is_some() => (unused_range, BufferRange::whole(b)),
                    Some(b) if ls.count > 0 => (
                        BufferRange {
                            buffer: b,
                            offset: ls.start * LIGHT_STRIDE,
                            range: ls.count * LIGHT_STRIDE,
                        },
                        unused_range,
                    ),
                    _ => (unused_range, unused_range),
                };
                work.push(Pass {
                    bindings: vec![
                        chunk_range,
                        BufferRange {
                            buffer: &normals,
                            offset: ps.start * PIXEL_STRIDE,
                            range: ps.count * PIXEL_STRIDE,
                        },
                        channel(positions.as_ref(), &unused, ps, PIXEL_STRIDE),
                        channel(albedo.as_ref(), &unused, ps, PIXEL_STRIDE),
                        BufferRange {
                            buffer: &radiance,
                            offset: ps.start * PIXEL_STRIDE,
                            range: ps.count * PIXEL_STRIDE,
                        },
                        channel(kd_layer.as_ref(), &unused, ps, PIXEL_STRIDE),
                        channel(ks_layer.as_ref(), &unused, ps, PIXEL_STRIDE),
                        channel(ka_layer.as_ref(), &unused, ps, PIXEL_STRIDE),
                        channel(emission_layer.as_ref(), &unused, ps, PIXEL_STRIDE),
                        channel(shininess_layer.as_ref(), &unused, ps, SCALAR_STRIDE),
                        whole_or_unused(tile_buffers.as_ref().map(|t| &t.0), &unused),
                        whole_or_unused(tile_buffers.as_ref().map(|t| &t.1), &unused),
                        all_range,
                    ],
                    push: bytemuck::bytes_of(&params).to_vec(),
                    groups: ps.count.div_ceil(crate::shader::WORKGROUP_SIZE as u64) as u32,
                });
            }
        }
        let t = Instant::now();
        vk::run(&pipeline, &work)?;
        timings.compute = ms(t);

        let t = Instant::now();
        let floats: &[f32] = bytemuck::cast_slice(&radiance.bytes()[..channel_bytes as usize]);
        let image = Image {
            width: gbuffer.width(),
            height: gbuffer.height(),
            pixels: floats
                .chunks_exact(PIXEL_FLOATS)
                .map(|c| [c[0], c[1], c[2]])
                .collect(),
        };
        timings.readback = ms(t);
        timings.total = ms(start);
        Ok(GpuRun {
            image,
            timings,
            dispatches: work.len(),
            variant,
            light_loop,
            lights: light_data.len(),
            pixel_lights: tiles.map_or(pixels * light_data.len() as u64, |t| t.pixel_lights),
        })
    }
}

/// The pass's slice of a per-pixel channel, or the stand-in when it is not uploaded.
fn channel<'a>(
    b: Option<&'a Buffer>,
    unused: &'a Buffer,
    span: passes::Span,
    stride: u64,
) -> BufferRange<'a> {
    match b {
        Some(b) => BufferRange {
            buffer: b,
            offset: span.start * stride,
            range: span.count * stride,
        },
        None => BufferRange::whole(unused),
    }
}

fn whole_or_unused<'a>(b: Option<&'a Buffer>, unused: &'a Buffer) -> BufferRange<'a> {
    BufferRange::whole(b.unwrap_or(unused))
}

/// Views mapped bytes as floats. Vulkan maps memory at least 4-byte aligned
/// (minMemoryMapAlignment ≥ 64), so the cast cannot fail.
fn as_f32(bytes: &mut [u8]) -> &mut [f32] {
    let usable = bytes.len() / 4 * 4;
    bytemuck::cast_slice_mut(&mut bytes[..usable])
}

impl std::fmt::Debug for Gpu {
    fn fmt(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
        write!(f, "Gpu({})", self.info())
    }
}

/// Reports a device error with the devices found, for tests and the CLI.
pub fn describe_devices() -> String {
    match list_devices() {
        Ok(list) if list.is_empty() => "no Vulkan devices found".into(),
        Ok(list) => list
            .iter()
            .map(|d| d.to_string())
            .collect::<Vec<_>>()
            .join("\n"),
        Err(e) => format!("cannot list Vulkan devices: {e}"),
    }
}
