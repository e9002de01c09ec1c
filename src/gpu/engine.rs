//! illum as the lighting pass of a renderer: on the renderer's own Vulkan device,
//! recording into the renderer's command buffer, reading the renderer's buffers.
//!
//! # The handshake
//! 1. Create the device with what [`requirements`] lists (Vulkan 1.1, a queue family
//!    with compute, no extension, no feature).
//! 2. Wrap it: [`Engine::from_raw`] with the [`RawHandles`], and [`Destroy::Nothing`]
//!    (the default) unless illum should destroy the device (and the instance). illum
//!    destroys only what it created; the drop callback runs when it is done, which is
//!    when the renderer may destroy its device.
//! 3. Before the first frame: [`Engine::prepare`] compiles the variants a scene needs;
//!    [`EngineOptions::pipeline_cache`] seeds, and [`Engine::pipeline_cache_data`]
//!    saves, the pipeline cache between runs.
//! 4. Per frame: [`Engine::record`] into the frame's command buffer, with a frame slot
//!    whose last submission the renderer has waited for.
//!
//! # The contract of [`Engine::record`]
//! - Inputs are storage buffers in the shader's layout, one `vec4<f32>` (16 bytes) per
//!   pixel, row-major from row 0, width × height pixels from offset 0: normals in
//!   world space (xyz; (0, 0, 0) marks background), positions relative to the eye
//!   (xyz = P − eye, subtracted where the renderer has the precision: camera-relative
//!   rendering keeps it near the viewer), albedo and material layers (rgb), shininess
//!   one `f32` per pixel. Only what the plan reads must be given.
//! - The output is a storage buffer of one `vec4<f32>` per pixel (rgb radiance; w is
//!   written 0).
//! - **Before**: the renderer's writes of the inputs must be made visible to
//!   `COMPUTE_SHADER` / `SHADER_READ`, and earlier accesses of the output must be
//!   complete before `COMPUTE_SHADER` / `SHADER_WRITE` (a barrier with those as its
//!   destination; for a buffer written by a transfer, `TRANSFER` / `TRANSFER_WRITE` as
//!   its source).
//! - **Recorded**: the pipeline bind, and per dispatch a descriptor-set bind, push
//!   constants and the dispatch; between dispatches, a barrier `COMPUTE_SHADER` /
//!   `SHADER_WRITE` → `COMPUTE_SHADER` / `SHADER_READ | SHADER_WRITE` (light chunks add
//!   to what the one before wrote). No barrier before the first or after the last.
//!   The compute pipeline binding and push constants of the command buffer are
//!   overwritten; rebind yours after.
//! - **After**: the output was written at `COMPUTE_SHADER` / `SHADER_WRITE`; wait on
//!   that (source of the renderer's next barrier) before reading it.
//! - The light buffer and descriptor sets of the frame slot are rewritten by `record`:
//!   the renderer must have waited for the slot's last submission (its fence), and
//!   must not resubmit a command buffer recorded with the slot once it recorded the
//!   slot again.
//! - Tiled culling needs tile bounds the host cannot compute from GPU-resident data,
//!   so the record path never culls by tile: culled images are bit-identical to
//!   unculled ones, so only time is lost.

use std::sync::{Arc, Mutex};

use super::passes::Channels;
use super::pipelines::Pipelines;
use super::record::{self, Forced, FrameSlot};
use crate::error::{Error, PlanMismatch, Result};
use crate::kernel::layout::{LIGHT_STRIDE, PIXEL_STRIDE, SCALAR_STRIDE};
use crate::plan::Plan;
use crate::scene::Scene;
use crate::shader::LightLoop;
use crate::vk::{self, Buffer, ExternalBuffer, MemoryUse};

pub use crate::vk::{requirements, Destroy, RawHandles, Recorded, Requirements};

/// How to set up an [`Engine`].
#[derive(Clone, Debug)]
#[non_exhaustive]
pub struct EngineOptions {
    /// Frame slots: each has its own light buffer and descriptor sets.
    pub frames_in_flight: usize,
    /// Read lights in subgroup-broadcast groups where the device and variant allow.
    pub light_groups: bool,
    /// Bytes from an earlier [`Engine::pipeline_cache_data`] (empty: a cold cache).
    pub pipeline_cache: Vec<u8>,
    /// Which of the handles illum destroys.
    pub destroy: Destroy,
}

impl Default for EngineOptions {
    fn default() -> Self {
        EngineOptions {
            frames_in_flight: 2,
            light_groups: true,
            pipeline_cache: Vec::new(),
            destroy: Destroy::Nothing,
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
    pub fn light_groups(self, light_groups: bool) -> EngineOptions {
        EngineOptions {
            light_groups,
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

/// The caller's buffers one frame reads and writes (see the module's contract).
#[derive(Clone, Copy, Debug)]
#[non_exhaustive]
pub struct GpuInputs {
    pub normals: GpuBuffer,
    pub positions: Option<GpuBuffer>,
    pub albedo: Option<GpuBuffer>,
    pub kd: Option<GpuBuffer>,
    pub ks: Option<GpuBuffer>,
    pub ka: Option<GpuBuffer>,
    pub emission: Option<GpuBuffer>,
    pub shininess: Option<GpuBuffer>,
    pub output: GpuBuffer,
}

impl GpuInputs {
    /// Normals and the output; add the rest with the builders.
    pub fn new(normals: GpuBuffer, output: GpuBuffer) -> GpuInputs {
        GpuInputs {
            normals,
            positions: None,
            albedo: None,
            kd: None,
            ks: None,
            ka: None,
            emission: None,
            shininess: None,
            output,
        }
    }
    pub fn positions(self, positions: GpuBuffer) -> GpuInputs {
        GpuInputs {
            positions: Some(positions),
            ..self
        }
    }
    pub fn albedo(self, albedo: GpuBuffer) -> GpuInputs {
        GpuInputs {
            albedo: Some(albedo),
            ..self
        }
    }
    /// The per-pixel material layer `bit` (one of [`crate::gbuffer::layer_bits`]);
    /// shininess is one `f32` per pixel, the others a `vec4<f32>`.
    pub fn layer(mut self, bit: u8, buffer: GpuBuffer) -> GpuInputs {
        use crate::gbuffer::layer_bits::*;
        let slot = match bit {
            KD => &mut self.kd,
            KS => &mut self.ks,
            KA => &mut self.ka,
            EMISSION => &mut self.emission,
            SHININESS => &mut self.shininess,
            _ => return self,
        };
        *slot = Some(buffer);
        self
    }
}

/// What one [`Engine::record`] recorded.
#[derive(Clone, Copy, Debug)]
#[non_exhaustive]
pub struct RecordedFrame {
    pub recorded: Recorded,
    /// The variant that runs (never culled by tile on this path).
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
    pub(super) forced: Forced,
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
        Engine::on_device(
            device,
            options.frames_in_flight,
            options.light_groups,
            Forced::default(),
            None,
        )
    }

    pub(super) fn on_device(
        device: Arc<vk::Device>,
        frames_in_flight: usize,
        light_groups: bool,
        forced: Forced,
        shader_source: Option<String>,
    ) -> Result<Engine> {
        Ok(Engine {
            unused: Buffer::new(&device, LIGHT_STRIDE, MemoryUse::Upload)?,
            pipelines: Pipelines::new(&device, shader_source),
            frames: (0..frames_in_flight.max(1))
                .map(|_| Mutex::new(FrameSlot::new(&device)))
                .collect(),
            light_groups,
            forced,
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
        LightLoop::for_variant(
            key,
            lights,
            limits.subgroup_size,
            limits.subgroup_shuffle && self.light_groups,
        )
    }

    /// The passes `plan` records for `scene` on this device (the engine path never
    /// has host tile lists).
    fn plan_work(&self, scene: &Scene, plan: &Plan) -> Result<record::Work> {
        record::plan_work(
            &self.pipelines,
            self.device.limits(),
            scene,
            plan,
            None,
            |key, lights| self.light_loop(key, lights),
            self.forced,
        )
    }

    /// Compiles the pipeline `scene` under `plan` records with, so that no frame pays
    /// a compile, and allocates its light buffer and descriptor sets in every frame
    /// slot not yet recorded with, so that no frame allocates either. Returns whether
    /// the pipeline was compiled now.
    pub fn prepare(&self, scene: &Scene, plan: &Plan) -> Result<bool> {
        plan.check_scene(scene)?;
        let work = self.plan_work(scene, plan)?;
        for slot in &self.frames {
            let mut slot = slot.lock().unwrap_or_else(|p| p.into_inner());
            slot.warm_if_fresh(&self.device, &work)?;
        }
        Ok(work.compiled)
    }

    /// Records the shading of `scene` under `plan` into `cb`, reading and writing the
    /// caller's buffers in `inputs`, with the resources of frame slot `frame`. Submits
    /// nothing. See the module's contract for the barriers before and after.
    ///
    /// # Safety
    /// - `cb` is a primary command buffer of this device in the recording state,
    ///   outside a render pass, from a pool of a queue family with compute.
    /// - Slot `frame`'s last submission has completed, and no command buffer recorded
    ///   with it earlier is submitted again.
    /// - Each buffer in `inputs` is a live buffer of this device with `STORAGE_BUFFER`
    ///   usage, bound to memory, of at least its `size`; each stays alive, and no other
    ///   work writes the inputs or accesses the output, until the recorded work
    ///   completed.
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
        let pixels = desc.width as u64 * desc.height as u64;
        let external = |name, b: Option<GpuBuffer>, needed: bool, stride: u64| {
            wrap(&self.device, name, b, needed, pixels * stride)
        };
        let bits = plan.variant().material;
        use crate::gbuffer::layer_bits::*;
        let normals = required(
            &self.device,
            "normals",
            inputs.normals,
            pixels * PIXEL_STRIDE,
        )?;
        let output = required(&self.device, "output", inputs.output, pixels * PIXEL_STRIDE)?;
        let positions = external(
            "positions",
            inputs.positions,
            plan.reads_positions(),
            PIXEL_STRIDE,
        )?;
        let albedo = external("albedo", inputs.albedo, plan.reads_albedo(), PIXEL_STRIDE)?;
        let kd = external("kd", inputs.kd, bits & KD != 0, PIXEL_STRIDE)?;
        let ks = external("ks", inputs.ks, bits & KS != 0, PIXEL_STRIDE)?;
        let ka = external("ka", inputs.ka, bits & KA != 0, PIXEL_STRIDE)?;
        let emission = external(
            "emission",
            inputs.emission,
            bits & EMISSION != 0,
            PIXEL_STRIDE,
        )?;
        let shininess = external(
            "shininess",
            inputs.shininess,
            bits & SHININESS != 0,
            SCALAR_STRIDE,
        )?;
        let work = self.plan_work(scene, plan)?;
        let as_handle = super::passes::handle;
        let channels = Channels {
            normals: &normals,
            positions: as_handle(&positions),
            albedo: as_handle(&albedo),
            kd: as_handle(&kd),
            ks: as_handle(&ks),
            ka: as_handle(&ka),
            emission: as_handle(&emission),
            shininess: as_handle(&shininess),
        };
        let mut slot = slot.lock().unwrap_or_else(|p| p.into_inner());
        // SAFETY: the caller's promises above are `record_work`'s.
        let recorded = unsafe {
            record::record_work(&mut slot, cb, &work, channels, &output, None, &self.unused)
        }?;
        Ok(RecordedFrame {
            recorded,
            variant: work.variant,
            light_loop: work.light_loop,
            lights: work.lights.len(),
        })
    }
}

/// The caller's buffer for input `name`, checked: present when `needed`, at least
/// `bytes` long. Unneeded buffers are not bound.
fn wrap(
    device: &Arc<vk::Device>,
    name: &'static str,
    buffer: Option<GpuBuffer>,
    needed: bool,
    bytes: u64,
) -> Result<Option<ExternalBuffer>> {
    if !needed {
        return Ok(None);
    }
    let Some(b) = buffer else {
        return Err(Error::GpuInput {
            input: name,
            message: "the plan reads it, but no buffer was given".into(),
        });
    };
    required(device, name, b, bytes).map(Some)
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
