//! illum as the lighting pass of a renderer: on the renderer's own Vulkan device,
//! recording into the renderer's command buffer, reading the renderer's buffers or
//! images and writing its buffer or storage image.
//!
//! # The handshake
//! 1. Create the device with what [`requirements`] lists (Vulkan 1.1, a queue family
//!    with compute, no extension, no feature).
//! 2. Wrap it: [`Engine::from_raw`] with the [`RawHandles`], and [`Destroy::Nothing`]
//!    (the default) unless illum should destroy the device (and the instance). illum
//!    destroys only what it created; the drop callback runs when it is done, which is
//!    when the renderer may destroy its device.
//! 3. Before the first frame: [`Engine::prepare`] (with images,
//!    [`Engine::prepare_inputs`]) compiles the variants a scene needs;
//!    [`EngineOptions::pipeline_cache`] seeds, and [`Engine::pipeline_cache_data`]
//!    saves, the pipeline cache between runs.
//! 4. Per frame: [`Engine::record`] into the frame's command buffer, with a frame slot
//!    whose last submission the renderer has waited for.
//!
//! # The contract of [`Engine::record`]
//! - Each input is a storage buffer in the shader's layout, one `vec4<f32>` (16 bytes)
//!   per pixel, row-major from row 0, width × height pixels from offset 0, or an image
//!   ([`GpuImage`]) of the plan's size in one of the formats [`ImageFormat`] lists for
//!   it, read as a sampled image with `textureLoad` (no sampler): normals in world
//!   space (xyz; (0, 0, 0) marks background; RGB10A2 holds 0.5·n + 0.5, alpha 0 for
//!   background), positions relative to the eye (xyz = P − eye, subtracted where the
//!   renderer has the precision: camera-relative rendering keeps it near the viewer) or
//!   a `D32_SFLOAT` depth image with the inverse view-projection ([`DepthInput`]),
//!   albedo and material layers (rgb), shininess (one `f32` per pixel in a buffer; x
//!   of an image). Only what the plan reads must be given, and only that is bound.
//! - Every format is read so that the shader's values are bit for bit the host's
//!   decoding ([`super::formats`]), so a reference computed from the decoded values
//!   holds the GPU to the same bound as f32 inputs; depth adds the reconstruction's
//!   term ([`crate::tolerance::depth_reconstruction`]).
//! - The output is a storage buffer of one `vec4<f32>` per pixel (rgb radiance; w is
//!   written 0) or an RGBA32F / RGBA16F storage image.
//! - **Before**: the renderer's writes of the inputs must be made visible to
//!   `COMPUTE_SHADER` / `SHADER_READ`, images in the layout their [`GpuImage`] names
//!   (`SHADER_READ_ONLY_OPTIMAL` for [`GpuImage::sampled`], `GENERAL` for
//!   [`GpuImage::storage`]), and earlier accesses of the output must be complete
//!   before `COMPUTE_SHADER` / `SHADER_WRITE` (a barrier with those as its
//!   destination; for a buffer written by a transfer, `TRANSFER` / `TRANSFER_WRITE` as
//!   its source; for attachments, a render pass dependency into `EXTERNAL`).
//! - **Recorded**: the pipeline bind, and per dispatch a descriptor-set bind, push
//!   constants and the dispatch; between dispatches, a barrier `COMPUTE_SHADER` /
//!   `SHADER_WRITE` → `COMPUTE_SHADER` / `SHADER_READ | SHADER_WRITE` (light chunks add
//!   to what the one before wrote). No barrier before the first or after the last.
//!   The compute pipeline binding and push constants of the command buffer are
//!   overwritten; rebind yours after.
//! - **Recorded, when the GPU culls** (ranged lights; `src/gpu/gpu_cull.rs`): first the
//!   tile-bounds dispatch (reads the inputs, writes the slot's tile boxes), a barrier
//!   `COMPUTE_SHADER` / `SHADER_WRITE` → `COMPUTE_SHADER` / `SHADER_READ` (the
//!   assignment reads the boxes), the assignment dispatch (writes the slot's tile
//!   lists and pair counts), a barrier `COMPUTE_SHADER` / `SHADER_WRITE` →
//!   `COMPUTE_SHADER | HOST` / `SHADER_READ | HOST_READ` (the shading reads the lists;
//!   [`Engine::pair_counts`] reads the counts after your fence), then the one shading
//!   dispatch. The inputs are read by the first dispatch and the output written by the
//!   last, so the barriers asked for before and after are the same.
//! - **After**: the output was written at `COMPUTE_SHADER` / `SHADER_WRITE`; wait on
//!   that (source of the renderer's next barrier) before reading it.
//! - The light buffer, decode uniform, tile boxes, lists and counts, and descriptor
//!   sets of the frame slot are rewritten by `record`:
//!   the renderer must have waited for the slot's last submission (its fence), and
//!   must not resubmit a command buffer recorded with the slot once it recorded the
//!   slot again.
//! - Tiled culling runs on the GPU: the host cannot compute tile bounds from
//!   GPU-resident data, so three passes before the shading bound each 16×16 tile's
//!   positions and list its lights (`src/gpu/gpu_cull.rs`), for frames with ranged
//!   lights in one pixel pass (others shade every light). The image is, bit for bit,
//!   the one that sums every light in one run: the host path's, culled or `--full`,
//!   and the unculled frame's up to one light chunk (512 lights; past that an unculled
//!   frame sums per chunk, so it can differ in the last bits, within the bound);
//!   [`EngineOptions::gpu_culling`] turns it off.

use std::sync::{Arc, Mutex};

use super::gpu_cull::{self, CullPipelines};
use super::passes::{ChannelImages, Channels, Target};
use super::pipelines::Pipelines;
use super::record::{self, Forced, FrameSlot, Sources};
use crate::error::{Error, PlanMismatch, Result};
use crate::kernel::layout::{LIGHT_STRIDE, PIXEL_STRIDE, SCALAR_STRIDE};
use crate::plan::Plan;
use crate::scene::Scene;
use crate::shader::{LightLoop, Source};
use crate::vk::{self, Buffer, BufferHandle, ExternalBuffer, ExternalImage, MemoryUse};

pub use super::gpu_cull::PairCounts;
pub use crate::shader::{ImageFormat, InputLayout};

pub use crate::vk::{requirements, Destroy, RawHandles, Recorded, Requirements};

/// How to set up an [`Engine`].
#[derive(Clone, Debug)]
#[non_exhaustive]
pub struct EngineOptions {
    /// Frame slots: each has its own light buffer and descriptor sets.
    pub frames_in_flight: usize,
    /// Read lights in subgroup-broadcast groups where the device and variant allow.
    pub light_groups: bool,
    /// Write the one-at-a-time loop out for a chunk of 1 to
    /// [`crate::shader::UNROLLED_UP_TO`] lights without culling
    /// ([`LightLoop::Unrolled`], the loop's image bit for bit, about twice as fast on
    /// lavapipe). Off by default: each light count is a pipeline of its own, so a
    /// renderer whose light count changes from frame to frame would compile one per
    /// count it meets ([`Engine::prepare`] compiles the count it is given).
    pub unrolled_loops: bool,
    /// Bytes from an earlier [`Engine::pipeline_cache_data`] (empty: a cold cache).
    pub pipeline_cache: Vec<u8>,
    /// Which of the handles illum destroys.
    pub destroy: Destroy,
    /// Lower the pixels of one pass below the device's limit (tests use this to
    /// exercise the splitting on any device).
    pub max_pixels_per_pass: Option<u64>,
    /// Lower the lights of one chunk below the device's limit.
    pub max_lights_per_chunk: Option<u64>,
    /// Cull ranged lights by 16×16 tile on the GPU before the shading (the image is
    /// the host path's bit for bit, and the unculled frame's up to 512 lights; see the
    /// module doc and `src/gpu/gpu_cull.rs`).
    pub gpu_culling: bool,
    /// Lower the entries of one tile's own light list (tests use this to make lists
    /// overflow).
    pub max_lights_per_tile: Option<u32>,
}

impl Default for EngineOptions {
    fn default() -> Self {
        EngineOptions {
            frames_in_flight: 2,
            light_groups: true,
            unrolled_loops: false,
            pipeline_cache: Vec::new(),
            destroy: Destroy::Nothing,
            max_pixels_per_pass: None,
            max_lights_per_chunk: None,
            gpu_culling: true,
            max_lights_per_tile: None,
        }
    }
}

impl EngineOptions {
    pub fn new() -> EngineOptions {
        EngineOptions::default()
    }
    pub fn frames_in_flight(self, frames_in_flight: usize) -> EngineOptions {
        EngineOptions {
            frames_in_flight,
            ..self
        }
    }
    pub fn pipeline_cache(self, pipeline_cache: Vec<u8>) -> EngineOptions {
        EngineOptions {
            pipeline_cache,
            ..self
        }
    }
    pub fn destroy(self, destroy: Destroy) -> EngineOptions {
        EngineOptions { destroy, ..self }
    }
    /// Splits every frame into passes of at most `pixels` pixels and chunks of at most
    /// `lights` lights (where the device allows more).
    pub fn split(self, pixels: Option<u64>, lights: Option<u64>) -> EngineOptions {
        EngineOptions {
            max_pixels_per_pass: pixels,
            max_lights_per_chunk: lights,
            ..self
        }
    }
    pub fn light_groups(self, light_groups: bool) -> EngineOptions {
        EngineOptions {
            light_groups,
            ..self
        }
    }
    /// Whether to write the one-at-a-time loop out for few lights (off by default; see
    /// [`EngineOptions::unrolled_loops`]).
    pub fn unrolled_loops(self, unrolled_loops: bool) -> EngineOptions {
        EngineOptions {
            unrolled_loops,
            ..self
        }
    }
    /// Whether to cull ranged lights by depth cluster of each tile on the GPU (on by
    /// default).
    pub fn gpu_culling(self, gpu_culling: bool) -> EngineOptions {
        EngineOptions {
            gpu_culling,
            ..self
        }
    }
    /// At most `lights` entries per tile, on average, in the pool the GPU's group and
    /// cluster lists share (as many again for each tile of a group); a group whose list
    /// does not fit what is left gets every light, and a tile whose clusters' lists do
    /// not, its group's list.
    pub fn max_lights_per_tile(self, lights: u32) -> EngineOptions {
        EngineOptions {
            max_lights_per_tile: Some(lights),
            ..self
        }
    }
}

/// A caller's buffer: the handle and its size in bytes.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct GpuBuffer {
    pub buffer: ash::vk::Buffer,
    pub size: u64,
}

/// A caller's image view: a 2D view of one mip level and one layer, its format, the
/// image's size in pixels, and the layout the image is in while the recorded work
/// runs.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct GpuImage {
    pub view: ash::vk::ImageView,
    pub format: ImageFormat,
    pub width: u32,
    pub height: u32,
    pub layout: ash::vk::ImageLayout,
    /// How the shader binds it. The output is always a storage image.
    pub access: ImageAccess,
}

/// How an input image is bound.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum ImageAccess {
    /// A sampled image read with `textureLoad`: every format, `SAMPLED` usage.
    #[default]
    Sampled,
    /// A storage image: RGBA32F, RGBA16F and R32F only, `STORAGE` usage, `GENERAL`.
    /// Each counts against `maxPerStageDescriptorStorageImages` (4 on some devices).
    Storage,
}

impl GpuImage {
    /// An input, read as a sampled image: `SAMPLED` usage, in
    /// `SHADER_READ_ONLY_OPTIMAL` (change `layout` for another read-only layout
    /// Vulkan allows for sampled images, such as `GENERAL` or, for depth,
    /// `DEPTH_STENCIL_READ_ONLY_OPTIMAL`).
    pub fn sampled(
        view: ash::vk::ImageView,
        format: ImageFormat,
        width: u32,
        height: u32,
    ) -> GpuImage {
        GpuImage {
            view,
            format,
            width,
            height,
            layout: ash::vk::ImageLayout::SHADER_READ_ONLY_OPTIMAL,
            access: ImageAccess::Sampled,
        }
    }

    /// The output, or an input read as a storage image: `STORAGE` usage, in `GENERAL`.
    pub fn storage(
        view: ash::vk::ImageView,
        format: ImageFormat,
        width: u32,
        height: u32,
    ) -> GpuImage {
        GpuImage {
            layout: ash::vk::ImageLayout::GENERAL,
            access: ImageAccess::Storage,
            ..GpuImage::sampled(view, format, width, height)
        }
    }
}

/// One per-pixel channel: a storage buffer in the shader's layout or an image.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum GpuInput {
    Buffer(GpuBuffer),
    Image(GpuImage),
}

impl From<GpuBuffer> for GpuInput {
    fn from(b: GpuBuffer) -> GpuInput {
        GpuInput::Buffer(b)
    }
}

impl From<GpuImage> for GpuInput {
    fn from(i: GpuImage) -> GpuInput {
        GpuInput::Image(i)
    }
}

/// How the shader reads an input image.
fn source_of(i: &GpuImage) -> Source {
    match i.access {
        ImageAccess::Sampled => Source::Image(i.format),
        ImageAccess::Storage => Source::StorageImage(i.format),
    }
}

/// Positions reconstructed from a `D32_SFLOAT` depth image: the depth the renderer's
/// rasteriser stored, its inverse view-projection and its eye, both in f64 (the
/// matrix column-major, as `glam::DMat4::to_cols_array_2d` gives it). The host folds
/// the eye and the pixel-to-NDC mapping into one matrix in f64 before rounding it to
/// f32 ([`reconstruction_matrix`]), so the shader computes P − eye directly.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct DepthInput {
    pub depth: GpuImage,
    /// World from clip space (Vulkan's: x, y in [−1, 1] left to right and top to
    /// bottom, depth in [0, 1]).
    pub inverse_view_projection: [[f64; 4]; 4],
    pub eye: [f64; 3],
}

/// The matrix M (column-major) with P − eye = q.xyz / q.w for q = M·(x + 0.5,
/// y + 0.5, depth, 1) at pixel (x, y) of a `width`×`height` image: the inverse
/// view-projection after the pixel-to-NDC mapping, the eye subtracted, in f64.
pub fn reconstruction_matrix(
    inverse_view_projection: &[[f64; 4]; 4],
    eye: [f64; 3],
    width: u32,
    height: u32,
) -> [[f64; 4]; 4] {
    let m = glam::DMat4::from_cols_array_2d(inverse_view_projection);
    let to_ndc = glam::DMat4::from_cols_array_2d(&[
        [2.0 / width as f64, 0.0, 0.0, 0.0],
        [0.0, 2.0 / height as f64, 0.0, 0.0],
        [0.0, 0.0, 1.0, 0.0],
        [-1.0, -1.0, 0.0, 1.0],
    ]);
    // (P - eye) w = P w - eye w: row i less eye_i times the w row.
    let e = glam::DVec3::from_array(eye);
    let minus_eye = glam::DMat4::from_cols_array_2d(&[
        [1.0, 0.0, 0.0, 0.0],
        [0.0, 1.0, 0.0, 0.0],
        [0.0, 0.0, 1.0, 0.0],
        [-e.x, -e.y, -e.z, 1.0],
    ]);
    (minus_eye * m * to_ndc).to_cols_array_2d()
}

/// The caller's buffers and images one frame reads and writes (see the module's
/// contract).
#[derive(Clone, Copy, Debug)]
#[non_exhaustive]
pub struct GpuInputs {
    pub normals: GpuInput,
    pub positions: Option<GpuInput>,
    pub depth: Option<DepthInput>,
    pub albedo: Option<GpuInput>,
    pub kd: Option<GpuInput>,
    pub ks: Option<GpuInput>,
    pub ka: Option<GpuInput>,
    pub emission: Option<GpuInput>,
    pub shininess: Option<GpuInput>,
    pub output: GpuInput,
}

impl GpuInputs {
    /// Normals and the output; add the rest with the builders.
    pub fn new(normals: impl Into<GpuInput>, output: impl Into<GpuInput>) -> GpuInputs {
        GpuInputs {
            normals: normals.into(),
            positions: None,
            depth: None,
            albedo: None,
            kd: None,
            ks: None,
            ka: None,
            emission: None,
            shininess: None,
            output: output.into(),
        }
    }
    /// Positions as P − eye (a buffer, or an RGBA16F/RGBA32F image).
    pub fn positions(self, positions: impl Into<GpuInput>) -> GpuInputs {
        GpuInputs {
            positions: Some(positions.into()),
            depth: None,
            ..self
        }
    }
    /// Positions reconstructed from depth (instead of [`GpuInputs::positions`]).
    pub fn depth(self, depth: DepthInput) -> GpuInputs {
        GpuInputs {
            depth: Some(depth),
            positions: None,
            ..self
        }
    }
    pub fn albedo(self, albedo: impl Into<GpuInput>) -> GpuInputs {
        GpuInputs {
            albedo: Some(albedo.into()),
            ..self
        }
    }
    /// Where the channels `plan` reads come from: the shader variant's input layout.
    pub fn layout(&self, plan: &Plan) -> InputLayout {
        use crate::gbuffer::layer_bits::*;
        let bits = plan.variant().material;
        let source = |given: Option<GpuInput>, needed: bool| match given {
            Some(GpuInput::Image(i)) if needed => source_of(&i),
            _ => Source::Buffer,
        };
        let positions = match self.depth {
            Some(d) => Some(GpuInput::Image(d.depth)),
            None => self.positions,
        };
        InputLayout {
            normals: source(Some(self.normals), true),
            positions: source(positions, plan.reads_positions()),
            albedo: source(self.albedo, plan.reads_albedo()),
            layers: [
                source(self.kd, bits & KD != 0),
                source(self.ks, bits & KS != 0),
                source(self.ka, bits & KA != 0),
                source(self.emission, bits & EMISSION != 0),
                source(self.shininess, bits & SHININESS != 0),
            ],
            output: match self.output {
                GpuInput::Image(i) => Source::Image(i.format),
                GpuInput::Buffer(_) => Source::Buffer,
            },
        }
    }

    /// The per-pixel material layer `bit` (one of [`crate::gbuffer::layer_bits`]);
    /// in a buffer, shininess is one `f32` per pixel, the others a `vec4<f32>`.
    pub fn layer(mut self, bit: u8, input: impl Into<GpuInput>) -> GpuInputs {
        use crate::gbuffer::layer_bits::*;
        let slot = match bit {
            KD => &mut self.kd,
            KS => &mut self.ks,
            KA => &mut self.ka,
            EMISSION => &mut self.emission,
            SHININESS => &mut self.shininess,
            _ => return self,
        };
        *slot = Some(input.into());
        self
    }
}

/// What one [`Engine::record`] recorded.
#[derive(Clone, Copy, Debug)]
#[non_exhaustive]
pub struct RecordedFrame {
    pub recorded: Recorded,
    /// The variant that runs (`culled` when the GPU culled the lights by cluster).
    pub variant: crate::VariantKey,
    pub light_loop: LightLoop,
    pub lights: usize,
}

/// illum's lighting pass on one device: pipelines, frame slots, and a stand-in buffer
/// for the bindings a variant does not read.
pub struct Engine {
    pub(super) device: Arc<vk::Device>,
    pub(super) pipelines: Pipelines,
    pub(super) frames: Vec<Mutex<FrameSlot>>,
    pub(super) unused: Buffer,
    pub(super) light_groups: bool,
    pub(super) unrolled_loops: bool,
    pub(super) forced: Forced,
    culling: CullPipelines,
    gpu_culling: bool,
    max_lights_per_tile: Option<u32>,
}

impl Engine {
    /// The engine on the caller's device.
    ///
    /// # Safety
    /// - Every handle in `handles` is live and they belong together (the physical
    ///   device is the instance's, the device was created from it with the queue
    ///   `queue_index` of family `queue_family_index`, whose flags include compute).
    /// - The device was created with what [`requirements`] lists.
    /// - Who destroys what: illum destroys what it created on the device when the
    ///   engine drops, then, as `options.destroy` says, the device (and the instance),
    ///   and last runs `on_drop`. With [`Destroy::Nothing`] the caller destroys its
    ///   device only after `on_drop` ran (or the engine was dropped); otherwise it
    ///   never destroys what it handed over. On an error nothing was handed over.
    /// - The work recorded by [`Engine::record`] completed before the engine drops.
    /// - While the engine drops, no other thread uses the queue.
    pub unsafe fn from_raw(
        handles: RawHandles,
        options: EngineOptions,
        on_drop: Option<Box<dyn FnOnce() + Send>>,
    ) -> Result<Engine> {
        // SAFETY: the caller's promises, as `device_from_raw` lists them.
        let device = unsafe {
            vk::device_from_raw(handles, options.destroy, &options.pipeline_cache, on_drop)
        }?;
        let engine = Engine::on_device(
            device,
            options.frames_in_flight,
            options.light_groups,
            Forced {
                max_pixels_per_pass: options.max_pixels_per_pass,
                max_lights_per_chunk: options.max_lights_per_chunk,
            },
            None,
            crate::shader::Branches::Live,
        )?;
        Ok(Engine {
            gpu_culling: options.gpu_culling,
            max_lights_per_tile: options.max_lights_per_tile,
            unrolled_loops: options.unrolled_loops,
            ..engine
        })
    }

    pub(super) fn on_device(
        device: Arc<vk::Device>,
        frames_in_flight: usize,
        light_groups: bool,
        forced: Forced,
        shader_source: Option<String>,
        branches: crate::shader::Branches,
    ) -> Result<Engine> {
        Ok(Engine {
            unused: Buffer::new(&device, LIGHT_STRIDE, MemoryUse::Upload)?,
            pipelines: Pipelines::new(&device, shader_source, branches),
            frames: (0..frames_in_flight.max(1))
                .map(|_| Mutex::new(FrameSlot::new(&device)))
                .collect(),
            light_groups,
            unrolled_loops: false,
            forced,
            culling: CullPipelines::new(&device),
            gpu_culling: true,
            max_lights_per_tile: None,
            device,
        })
    }

    /// The device in use.
    pub fn info(&self) -> &vk::DeviceInfo {
        self.device.info()
    }

    /// Frame slots.
    pub fn frames_in_flight(&self) -> usize {
        self.frames.len()
    }

    /// Device-memory allocations illum has made on the device so far.
    pub fn device_allocations(&self) -> u64 {
        self.device.allocations()
    }

    /// The pipeline cache's bytes, to pass to the next run.
    pub fn pipeline_cache_data(&self) -> Result<Vec<u8>> {
        self.device.pipeline_cache_data()
    }

    /// The light loop for `key` with `lights` lights on this device.
    pub fn light_loop(&self, key: &crate::VariantKey, lights: usize) -> LightLoop {
        let limits = self.device.limits();
        let light_loop = LightLoop::for_variant(
            key,
            lights,
            limits.subgroup_size,
            limits.subgroup_shuffle && self.light_groups,
        );
        if self.unrolled_loops {
            light_loop.unrolled(key, lights)
        } else {
            light_loop
        }
    }

    /// The passes `plan` records for `scene` on this device (the engine path never
    /// has host tile lists; it culls on the GPU where that applies).
    fn plan_work_for<'a>(
        &self,
        scene: &'a Scene,
        plan: &'a Plan,
        layout: InputLayout,
    ) -> Result<record::Work<'a>> {
        let work = self.unculled_work(scene, plan, layout)?;
        if !self.gpu_culling {
            return Ok(work);
        }
        let desc = plan.gbuffer();
        gpu_cull::culled(
            work,
            &self.pipelines,
            &self.culling,
            |key, lights| self.light_loop(key, lights),
            self.device.limits(),
            (desc.width, desc.height),
            self.max_lights_per_tile,
            self.forced.max_lights_per_chunk.is_some(),
        )
    }

    fn unculled_work<'a>(
        &self,
        scene: &'a Scene,
        plan: &'a Plan,
        layout: InputLayout,
    ) -> Result<record::Work<'a>> {
        // The record path's positions come from depth relative to the eye (or from the
        // caller's buffer, filled by `pack::fill_positions` with the eye): its anchor.
        record::plan_work_for(
            &self.pipelines,
            self.device.limits(),
            scene,
            plan,
            glam::DVec3::from_array(scene.eye),
            None,
            |key, lights| self.light_loop(key, lights),
            self.forced,
            layout,
        )
    }

    /// What the GPU's culling counted in the last frame recorded with slot `frame`, when
    /// that frame culled: pairs evaluated against surface pixels × lights. Read it
    /// once that frame's submission completed (its fence).
    pub fn pair_counts(&self, frame: usize) -> Option<PairCounts> {
        let slot = self.frames.get(frame)?;
        let slot = slot.lock().unwrap_or_else(|p| p.into_inner());
        slot.cull.pair_counts()
    }

    /// Compiles the pipeline `scene` under `plan` records with, so that no frame pays
    /// a compile, and allocates its light buffer and descriptor sets in every frame
    /// slot not yet recorded with, so that no frame allocates either. Returns whether
    /// the pipeline was compiled now.
    pub fn prepare(&self, scene: &Scene, plan: &Plan) -> Result<bool> {
        self.prepare_for(scene, plan, InputLayout::default())
    }

    /// As [`Engine::prepare`], for frames that give inputs of the kinds and formats
    /// of `inputs` (images in place of buffers, depth in place of positions).
    pub fn prepare_inputs(&self, scene: &Scene, plan: &Plan, inputs: &GpuInputs) -> Result<bool> {
        self.prepare_for(scene, plan, inputs.layout(plan))
    }

    fn prepare_for(&self, scene: &Scene, plan: &Plan, layout: InputLayout) -> Result<bool> {
        plan.check_scene(scene)?;
        let work = self.plan_work_for(scene, plan, layout)?;
        for slot in &self.frames {
            let mut slot = slot.lock().unwrap_or_else(|p| p.into_inner());
            slot.warm_if_fresh(&self.device, &work)?;
        }
        Ok(work.compiled)
    }

    /// Records the shading of `scene` under `plan` into `cb`, reading and writing the
    /// caller's buffers and images in `inputs`, with the resources of frame slot
    /// `frame`. Submits nothing. See the module's contract for the layouts and the
    /// barriers before and after.
    ///
    /// # Safety
    /// - `cb` is a primary command buffer of this device in the recording state,
    ///   outside a render pass, from a pool of a queue family with compute.
    /// - Slot `frame`'s last submission has completed, and no command buffer recorded
    ///   with it earlier is submitted again.
    /// - Each buffer in `inputs` is a live buffer of this device with `STORAGE_BUFFER`
    ///   usage, bound to memory, of at least its `size`.
    /// - Each image in `inputs` is a live 2D view of this device, of one mip level and
    ///   one layer, of an image of the stated size and format, bound to memory, with
    ///   `SAMPLED` usage (an input) or `STORAGE` usage (the output), in its stated
    ///   `layout` when the recorded work runs.
    /// - Each stays alive, and no other work writes the inputs or accesses the
    ///   output, until the recorded work completed.
    pub unsafe fn record(
        &self,
        frame: usize,
        cb: ash::vk::CommandBuffer,
        scene: &Scene,
        plan: &Plan,
        inputs: &GpuInputs,
    ) -> Result<RecordedFrame> {
        plan.check_scene(scene)?;
        if plan.depends_on_content() {
            return Err(Error::PlanMismatch(PlanMismatch::Content));
        }
        let slot = self.frames.get(frame).ok_or(Error::FrameSlot {
            slot: frame,
            slots: self.frames.len(),
        })?;
        let desc = plan.gbuffer();
        let bound = Bound::check(&self.device, desc.width, desc.height, plan, inputs)?;
        let work = self.plan_work_for(scene, plan, bound.layout)?;
        fn buffer(c: &Channel) -> Option<&dyn BufferHandle> {
            super::passes::handle(&c.buffer)
        }
        fn image(c: &Channel) -> Option<&ExternalImage> {
            c.image.as_ref()
        }
        let [normals, positions, albedo, kd, ks, ka, emission, shininess] = &bound.channels;
        let channels = Channels {
            normals: buffer(normals).unwrap_or(&self.unused),
            positions: buffer(positions),
            albedo: buffer(albedo),
            kd: buffer(kd),
            ks: buffer(ks),
            ka: buffer(ka),
            emission: buffer(emission),
            shininess: buffer(shininess),
            first_pixel: 0,
        };
        let images = ChannelImages {
            normals: image(normals),
            positions: image(positions),
            albedo: image(albedo),
            kd: image(kd),
            ks: image(ks),
            ka: image(ka),
            emission: image(emission),
            shininess: image(shininess),
            decode: None,
        };
        let radiance = match &bound.output {
            Channel { image: Some(i), .. } => Target::Image(i),
            Channel {
                buffer: Some(b), ..
            } => Target::Buffer(b),
            _ => unreachable_output()?,
        };
        let sources = Sources {
            channels,
            images,
            decode: bound.view,
            radiance,
        };
        let mut slot = slot.lock().unwrap_or_else(|p| p.into_inner());
        // SAFETY: the caller's promises above are `record_sources`'s.
        let recorded =
            unsafe { record::record_sources(&mut slot, cb, &work, sources, None, &self.unused) }?;
        Ok(RecordedFrame {
            recorded,
            variant: work.variant,
            light_loop: work.light_loop,
            lights: work.lights.len(),
        })
    }
}

/// `Bound::check` always fills the output; kept as an error rather than a panic.
fn unreachable_output<T>() -> Result<T> {
    Err(Error::GpuInput {
        input: "output",
        message: "no buffer or image".into(),
    })
}

/// One channel as it is bound: a caller's buffer or image, or neither (not read).
#[derive(Default)]
struct Channel {
    buffer: Option<ExternalBuffer>,
    image: Option<ExternalImage>,
}

/// The inputs of one `record`, checked against the plan: what is read is given, in a
/// format it may be read in, of the plan's size; what is not read is not bound.
struct Bound {
    /// normals, positions, albedo, kd, ks, ka, emission, shininess.
    channels: [Channel; 8],
    output: Channel,
    layout: InputLayout,
    /// The reconstruction matrix in f32 (columns), with depth.
    view: Option<[[f32; 4]; 4]>,
}

/// What a channel may be read from.
fn formats(name: &str) -> &'static [ImageFormat] {
    use ImageFormat::*;
    match name {
        "normals" => &[Rgba32Float, Rgba16Float, Rgb10A2Unorm],
        "positions" | "output" => &[Rgba32Float, Rgba16Float],
        "depth" => &[D32Float],
        "shininess" => &[R32Float, Rgba32Float, Rgba16Float],
        _ => &[Rgba32Float, Rgba16Float, Rgba8Unorm, Rgba8Srgb],
    }
}

impl Bound {
    fn check(
        device: &Arc<vk::Device>,
        width: u32,
        height: u32,
        plan: &Plan,
        inputs: &GpuInputs,
    ) -> Result<Bound> {
        use crate::gbuffer::layer_bits::*;
        let pixels = width as u64 * height as u64;
        let bits = plan.variant().material;
        let one = |name: &'static str, given: Option<GpuInput>, needed: bool, stride: u64| {
            if !needed {
                return Ok((Channel::default(), Source::Buffer));
            }
            let Some(given) = given else {
                return Err(Error::GpuInput {
                    input: name,
                    message: "the plan reads it, but no buffer or image was given".into(),
                });
            };
            match given {
                GpuInput::Buffer(b) => Ok((
                    Channel {
                        buffer: Some(required(device, name, b, pixels * stride)?),
                        image: None,
                    },
                    Source::Buffer,
                )),
                GpuInput::Image(i) => {
                    let storage_ok = matches!(
                        i.format,
                        ImageFormat::Rgba32Float | ImageFormat::Rgba16Float | ImageFormat::R32Float
                    );
                    let as_storage = name == "output" || i.access == ImageAccess::Storage;
                    if as_storage && i.layout != ash::vk::ImageLayout::GENERAL {
                        return Err(Error::GpuInput {
                            input: name,
                            message: format!(
                                "a storage image must be in GENERAL, not {:?} (GpuImage::storage)",
                                i.layout
                            ),
                        });
                    }
                    if i.access == ImageAccess::Storage && !storage_ok && name != "output" {
                        return Err(Error::GpuInput {
                            input: name,
                            message: format!("{:?} cannot be read as a storage image", i.format),
                        });
                    }
                    if !formats(name).contains(&i.format) {
                        return Err(Error::GpuInput {
                            input: name,
                            message: format!(
                                "{:?} is not a format it is read in (those are {:?})",
                                i.format,
                                formats(name)
                            ),
                        });
                    }
                    if (i.width, i.height) != (width, height) {
                        return Err(Error::GpuInput {
                            input: name,
                            message: format!(
                                "the image is {}x{}, the plan's G-buffer {width}x{height}",
                                i.width, i.height
                            ),
                        });
                    }
                    // SAFETY: the caller of `Engine::record` promised the view is live,
                    // of this device, of the stated size, format and usage, in `layout`
                    // while the work runs, and alive until it completed.
                    let image = unsafe { ExternalImage::new(device, i.view, i.layout) };
                    Ok((
                        Channel {
                            buffer: None,
                            image: Some(image),
                        },
                        if name == "output" {
                            Source::Image(i.format)
                        } else {
                            source_of(&i)
                        },
                    ))
                }
            }
        };
        let (normals, normals_source) = one("normals", Some(inputs.normals), true, PIXEL_STRIDE)?;
        let reads_positions = plan.reads_positions();
        let (positions, positions_source, view) = match inputs.depth {
            Some(d) if reads_positions => {
                let (c, source) = one("depth", Some(GpuInput::Image(d.depth)), true, 0)?;
                let m = reconstruction_matrix(&d.inverse_view_projection, d.eye, width, height);
                let view = m.map(|col| col.map(|x| x as f32));
                (c, source, Some(view))
            }
            _ => {
                let (c, source) =
                    one("positions", inputs.positions, reads_positions, PIXEL_STRIDE)?;
                (c, source, None)
            }
        };
        let (albedo, albedo_source) =
            one("albedo", inputs.albedo, plan.reads_albedo(), PIXEL_STRIDE)?;
        let (kd, kd_source) = one("kd", inputs.kd, bits & KD != 0, PIXEL_STRIDE)?;
        let (ks, ks_source) = one("ks", inputs.ks, bits & KS != 0, PIXEL_STRIDE)?;
        let (ka, ka_source) = one("ka", inputs.ka, bits & KA != 0, PIXEL_STRIDE)?;
        let (emission, emission_source) = one(
            "emission",
            inputs.emission,
            bits & EMISSION != 0,
            PIXEL_STRIDE,
        )?;
        let (shininess, shininess_source) = one(
            "shininess",
            inputs.shininess,
            bits & SHININESS != 0,
            SCALAR_STRIDE,
        )?;
        let (output, output_source) = one("output", Some(inputs.output), true, PIXEL_STRIDE)?;
        Ok(Bound {
            channels: [normals, positions, albedo, kd, ks, ka, emission, shininess],
            output,
            layout: InputLayout {
                normals: normals_source,
                positions: positions_source,
                albedo: albedo_source,
                layers: [
                    kd_source,
                    ks_source,
                    ka_source,
                    emission_source,
                    shininess_source,
                ],
                output: output_source,
            },
            view,
        })
    }
}

/// The caller's buffer for input `name`, checked: at least `bytes` long.
fn required(
    device: &Arc<vk::Device>,
    name: &'static str,
    b: GpuBuffer,
    bytes: u64,
) -> Result<ExternalBuffer> {
    if b.size < bytes {
        return Err(Error::GpuInput {
            input: name,
            message: format!("{} bytes given, {bytes} needed", b.size),
        });
    }
    // SAFETY: the caller of `Engine::record` promised the buffer is a live storage
    // buffer of this device of at least `size` bytes, alive until the work completed.
    Ok(unsafe { ExternalBuffer::new(device, b.buffer, b.size) })
}
