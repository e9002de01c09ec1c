//! The GPU backend: a safe evaluator over the private Vulkan layer.
//!
//! One [`Gpu`] owns an instance, a device and an [`Engine`] on it (its pipelines keyed
//! by [`VariantKey`] and one frame slot); [`Gpu::shade`], one chunk of pixels at a
//! time, uploads what the [`Plan`] needs, records the passes through the engine's
//! record path into its own command buffer, submits, waits and reads the radiance
//! back. A renderer uses the
//! [`Engine`] directly on its own device ([`engine`]).

// The engine's entry points are `unsafe`: they pass a renderer's promises about its
// own handles on to `crate::vk`. Each block says which promise it relies on.
#![deny(clippy::undocumented_unsafe_blocks)]

pub(crate) mod bindings;
pub mod engine;
pub mod formats;
mod gpu_cull;
mod passes;
mod pipelines;
mod record;
pub(crate) mod tile_unions;
mod uploads;

use std::time::Instant;

use crate::backend::{Backend, BackendKind, Run};
use crate::cull::TileLists;
use crate::error::Result;
use crate::gbuffer::{GBuffer, Image};
use crate::kernel::layout::{PIXEL_FLOATS, PIXEL_STRIDE};
use crate::plan::{Plan, VariantKey};
use crate::scene::Scene;
use crate::shader::InputLayout;
pub use crate::shader::LightLoop;
use crate::vk::{self, Buffer};
pub use engine::{Engine, EngineOptions, GpuBuffer, GpuInputs, RecordedFrame};
use passes::Span;
use tile_unions::HostLists;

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
    /// The pixels [`Gpu::shade`] fills, shades and reads back at a time, in place of its
    /// default (65,536 per light). Tests lower it to exercise the chunking on small
    /// G-buffers; `illum bench --pixels-per-chunk` raises it to measure fewer, larger
    /// submissions against their memory.
    pub max_pixels_per_chunk: Option<u64>,
    /// WGSL to use instead of `shaders/shade.wgsl`, with the same interface. Only for
    /// testing that conformance catches a wrong shader (mutation tests).
    pub shader_source: Option<String>,
    /// Which branches of a variant go to the driver: those its constants leave live
    /// (the default), or all, for tests that hold the two to the same bits.
    pub branches: crate::shader::Branches,
    /// Read lights in subgroup-broadcast groups where the device and the variant
    /// allow ([`crate::shader::LightLoop`]); off: one light at a time everywhere.
    pub light_groups: bool,
    /// Write the one-at-a-time loop out for a chunk of up to
    /// [`crate::shader::UNROLLED_UP_TO`] lights ([`crate::shader::LightLoop::Unrolled`],
    /// the same image bit for bit); off: the loop as it is (tests use this to run it).
    pub unrolled_loops: bool,
    /// Read the per-pixel channels as storage texel buffers on a CPU device that
    /// allows them ([`crate::shader::InputLayout::texel_buffers`]: the same buffers,
    /// the same image bit for bit). lavapipe gathers texels for all lanes at once but
    /// loops over the lanes for a storage buffer (BENCHMARKS.md, *Texel buffers*); a
    /// GPU's vector loads need no such help, and the texel path is unmeasured there,
    /// so GPUs keep storage buffers. Off: storage buffers everywhere.
    pub texel_buffers: bool,
}

impl Default for GpuOptions {
    fn default() -> Self {
        GpuOptions {
            device: "auto".into(),
            validation: Validation::Auto,
            max_pixels_per_pass: None,
            max_lights_per_chunk: None,
            max_pixels_per_chunk: None,
            shader_source: None,
            branches: crate::shader::Branches::Live,
            light_groups: true,
            unrolled_loops: true,
            texel_buffers: true,
        }
    }
}

pub use crate::backend::Timings;

/// The GPU evaluator.
pub struct Gpu {
    engine: Engine,
    /// Held for the whole of one evaluation: its buffers are in use until the
    /// submission ended.
    uploads: std::sync::Mutex<uploads::Uploads>,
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
        let forced = record::Forced {
            max_pixels_per_pass: options.max_pixels_per_pass,
            max_lights_per_chunk: options.max_lights_per_chunk,
        };
        let mut engine = Engine::on_device(
            device,
            1,
            options.light_groups,
            forced,
            options.shader_source.clone(),
            options.branches,
        )?;
        engine.unrolled_loops = options.unrolled_loops;
        let uploads = std::sync::Mutex::new(uploads::Uploads::new(&engine.device)?);
        Ok(Gpu {
            engine,
            uploads,
            options,
        })
    }

    fn device(&self) -> &std::sync::Arc<vk::Device> {
        &self.engine.device
    }

    /// The device in use.
    pub fn info(&self) -> &DeviceInfo {
        self.device().info()
    }

    /// Whether the validation layer is on for this evaluator.
    pub fn validation_enabled(&self) -> bool {
        self.device().instance().validation_enabled()
    }

    /// Takes every validation message reported since the last call.
    pub fn take_validation_messages(&self) -> Vec<String> {
        self.device().instance().canary().drain()
    }

    /// Device-memory allocations this evaluator has made so far.
    pub fn device_allocations(&self) -> u64 {
        self.engine.device_allocations()
    }

    /// The light loop this evaluator uses for `key` with `lights` lights (written out
    /// for few lights unless [`GpuOptions::unrolled_loops`] is off: a host-path
    /// evaluation's light count is its plan's).
    pub fn light_loop(&self, key: &VariantKey, lights: usize) -> LightLoop {
        self.engine.light_loop(key, lights)
    }

    /// Compiles the pipeline for `key` with `lights` lights now rather than on first
    /// use.
    pub fn prepare(&self, key: VariantKey, lights: usize) -> Result<()> {
        self.prepare_loop(key, self.light_loop(&key, lights))
    }

    /// Compiles the pipeline for `key` with `light_loop` now (the loops a plan's work
    /// may choose beyond [`Gpu::light_loop`]'s, or the one [`Gpu::shade_with`] runs
    /// without grouped reads).
    pub fn prepare_loop(&self, key: VariantKey, light_loop: LightLoop) -> Result<()> {
        self.engine
            .pipelines
            .get_for(key, light_loop, self.input_layout())
            .map(|_| ())
    }

    /// How the host path reads its channels: as storage texel buffers on a CPU device
    /// that allows them while [`GpuOptions::texel_buffers`] is on, else as storage
    /// buffers.
    pub fn input_layout(&self) -> InputLayout {
        let cpu = self.info().device_type == vk::DeviceType::Cpu;
        if self.options.texel_buffers && cpu && self.device().limits().storage_texel_buffers {
            InputLayout::texel_buffers()
        } else {
            InputLayout::default()
        }
    }

    /// As [`Backend::shade`]; `light_groups: false` reads one light at a time through
    /// the loop ([`LightLoop::Each`]) even where grouped reads or the written-out loop
    /// are possible (to measure or test them against each other).
    pub fn shade_with(
        &self,
        scene: &Scene,
        gbuffer: &GBuffer,
        plan: &Plan,
        light_groups: bool,
    ) -> Result<Run> {
        plan.check(scene, gbuffer)?;
        let start = Instant::now();
        let mut timings = Timings::default();
        let pixels = gbuffer.pixel_count() as u64;

        let t = Instant::now();
        let mut uploads = self.uploads.lock().unwrap_or_else(|p| p.into_inner());
        let every;
        let light_loop = |key: &VariantKey, lights| {
            if light_groups {
                self.light_loop(key, lights)
            } else {
                LightLoop::Each
            }
        };
        // The longest list the culled loop will take whole.
        let culled = VariantKey {
            culled: true,
            ..plan.variant()
        };
        let longest = light_loop(&culled, plan.lights().len()).longest_list();
        let planned = self.tiles_that_fit(plan, plan.lights().len(), longest);
        let tiles = match planned {
            None if self.sums_in_one_pass(plan, longest) => {
                every =
                    TileLists::every_light(gbuffer.width(), gbuffer.height(), plan.lights().len());
                Some(&every)
            }
            tiles => tiles,
        };
        // Unions only for the plan's own lists, which the grouped list loop reads (the
        // lists of `every` are every light, the same for every cluster).
        let grouped_lists = matches!(
            light_loop(&culled, plan.lights().len()),
            LightLoop::GroupedLists | LightLoop::GroupedLongLists
        );
        let unions = grouped_lists && planned.is_some();
        let subgroup = self.device().limits().subgroup_size;
        let max_indices = self.device().limits().max_storage_buffer_range / 4;
        let lists = tiles.map(|t| {
            let subgroup = unions.then_some(subgroup);
            HostLists::new(t, gbuffer.classes(), subgroup, longest, max_indices)
        });
        if let Some(lists) = &lists {
            uploads.fill_tiles(self.device(), lists)?;
        }
        // The pixel classes every channel's fill reads, computed once on every core,
        // and what the positions are made relative to (once for every chunk).
        gbuffer.classes();
        let anchor = crate::kernel::pack::anchor(scene, gbuffer);
        timings.upload = ms(t);

        let t = Instant::now();
        let layout = self.input_layout();
        let mut work = record::plan_work_for(
            &self.engine.pipelines,
            self.device().limits(),
            scene,
            plan,
            anchor,
            tiles,
            light_loop,
            self.engine.forced,
            layout,
        )?;
        timings.compile = if work.compiled { ms(t) } else { 0.0 };

        let per_chunk = self
            .options
            .max_pixels_per_chunk
            .unwrap_or_else(|| chunk_pixels(work.lights.len()));
        let per_pass = self.engine.forced.max_pixels_per_pass.unwrap_or(u64::MAX);
        let limits = self.device().limits();
        let passes = passes::pixel_passes(
            limits,
            pixels,
            Some(per_pass.min(per_chunk)),
            layout.reads_texel_buffers(),
        );
        let chunks = chunks(passes, per_chunk);
        let capacity = chunks
            .iter()
            .map(|c| c.iter().map(|s| s.count).sum())
            .max()
            .unwrap_or(0);
        let mut image = Vec::with_capacity(gbuffer.pixel_count());
        let mut dispatches = 0;
        let mut union_pairs = 0;
        let mut slot = self.engine.frames[0]
            .lock()
            .unwrap_or_else(|p| p.into_inner());
        for spans in chunks {
            let chunk = Span {
                start: spans[0].start,
                count: spans.iter().map(|s| s.count).sum(),
            };
            let t = Instant::now();
            let clusters = tiles.map(|t| &t.pixel_cluster[..]);
            uploads.fill(
                self.device(),
                anchor,
                gbuffer,
                plan,
                clusters,
                chunk,
                capacity,
            )?;
            timings.upload += ms(t);

            if let (Some(t), Some(lists)) = (tiles, &lists) {
                let classes = gbuffer.classes();
                union_pairs += tile_unions::union_pairs(t, lists, classes, &spans, subgroup);
            }
            let t = Instant::now();
            work.pixel_spans = spans;
            let uploads = &*uploads;
            vk::submit_and_wait(self.device(), |cb| {
                // SAFETY: `cb` is recording, fresh, of this device's compute family; the
                // slot and the uploads are locked for the whole submission, which ends
                // (or is settled) before `submit_and_wait` returns, and so before any
                // buffer here can be filled again, replaced or dropped.
                let recorded = unsafe {
                    record::record_work(
                        &mut slot,
                        cb,
                        &work,
                        uploads.channels(plan, chunk.start),
                        &uploads.radiance,
                        tiles.map(|_| uploads.tiles()),
                        &self.engine.unused,
                    )
                }?;
                dispatches += recorded.dispatches;
                Ok(())
            })?;
            timings.compute += ms(t);

            let t = Instant::now();
            read_radiance(&uploads.radiance, chunk.count as usize, &mut image);
            timings.readback += ms(t);
        }
        drop(slot);
        drop(uploads);
        let image = Image {
            width: gbuffer.width(),
            height: gbuffer.height(),
            pixels: image,
        };
        timings.total = ms(start);
        Ok(Run {
            image,
            backend: BackendKind::Gpu,
            device: self.info().name.clone(),
            variant: Some(work.variant),
            lights: work.lights.len(),
            pixel_lights: tiles.map_or(pixels * work.lights.len() as u64, |t| {
                t.pixel_lights + union_pairs
            }),
            dispatches,
            light_loop: Some(work.light_loop),
            timings,
        })
    }

    /// Whether a `--full` plan with more lights than one light chunk is to run through
    /// the lists' one pass with every light listed: then each pixel sums its lights in
    /// one run, as a culled plan does, and the two images are the same bit for bit
    /// (light chunks would add per-chunk sums in another order).
    fn sums_in_one_pass(&self, plan: &Plan, longest: u64) -> bool {
        let lights = plan.lights().len() as u64;
        let fits = |bytes: u64| bytes <= self.device().limits().max_storage_buffer_range;
        plan.is_full()
            && self.options.max_lights_per_chunk.is_none()
            && passes::light_chunks(self.device().limits(), lights, None).len() > 1
            && fits(lights * crate::kernel::layout::LIGHT_STRIDE)
            && fits(lights * 4)
            && lights <= longest
    }

    /// The plan's tile lists, when the variant is culled and they fit (each no longer
    /// than `longest`, what the culled loop takes whole). Tiled culling
    /// binds every light at once; when the lists or the lights do not fit one binding
    /// (or light chunks are forced), shade without it: culling only ever saves time.
    fn tiles_that_fit<'p>(
        &self,
        plan: &'p Plan,
        lights: usize,
        longest: u64,
    ) -> Option<&'p TileLists> {
        let fits = |bytes: u64| bytes <= self.device().limits().max_storage_buffer_range;
        plan.tiles().filter(|t| {
            plan.variant().culled
                && self.options.max_lights_per_chunk.is_none()
                && fits(lights as u64 * crate::kernel::layout::LIGHT_STRIDE)
                && fits(t.indices.len() as u64 * 4)
                && fits(tile_unions::entries(t) as u64 * 8)
                && tile_unions::entries(t) <= uploads::MAX_ENTRIES
                && t.ranges.iter().all(|r| r[1] as u64 <= longest)
        })
    }
}

/// The pixels of one chunk the host path shades at a time with one light: 1 MiB per
/// vec4 channel, so the upload buffers and the radiance add a small fraction of the
/// G-buffer to a run's memory, and stay in the caches between the fill, the shading and
/// the readback.
const CHUNK_PIXELS: u64 = 1 << 16;

/// The pixels of one chunk with `lights` lights. The more lights, the more a run's time
/// is the shading rather than its memory traffic, and the more each chunk's own costs
/// (its submission, the lights uploaded again) weigh against what a small chunk saves;
/// so chunks grow with the lights, to one chunk of a whole 4K image from 128 lights.
fn chunk_pixels(lights: usize) -> u64 {
    CHUNK_PIXELS.saturating_mul(lights.max(1) as u64)
}

/// `passes` (in order, none longer than `max` pixels) grouped into runs of at most
/// `max` pixels: the chunks the host path fills, shades and reads back in turn.
fn chunks(passes: Vec<Span>, max: u64) -> Vec<Vec<Span>> {
    let mut out: Vec<Vec<Span>> = Vec::new();
    let mut pixels = 0;
    for pass in passes {
        match out.last_mut() {
            Some(chunk) if pixels + pass.count <= max => {
                pixels += pass.count;
                chunk.push(pass);
            }
            _ => {
                pixels = pass.count;
                out.push(vec![pass]);
            }
        }
    }
    out
}

/// Appends the first `pixels` pixels of `radiance`, which a finished submission wrote,
/// to `image`.
fn read_radiance(radiance: &Buffer, pixels: usize, image: &mut Vec<[f32; 3]>) {
    let bytes = pixels * PIXEL_STRIDE as usize;
    let floats: &[f32] = bytemuck::cast_slice(&radiance.bytes()[..bytes]);
    image.extend(
        floats
            .chunks_exact(PIXEL_FLOATS)
            .map(|c| [c[0], c[1], c[2]]),
    );
}

impl Backend for Gpu {
    fn kind(&self) -> BackendKind {
        BackendKind::Gpu
    }
    fn device_name(&self) -> String {
        self.info().name.clone()
    }
    fn shade(&self, scene: &Scene, gbuffer: &GBuffer, plan: &Plan) -> Result<Run> {
        self.shade_with(scene, gbuffer, plan, true)
    }
    fn take_validation_messages(&self) -> Vec<String> {
        Gpu::take_validation_messages(self)
    }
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
