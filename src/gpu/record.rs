//! The one record path: what a plan's evaluation records into a command buffer, from a
//! frame slot's reused resources. The host path ([`super::Gpu`]) records through it
//! into its own command buffer and submits; the engine ([`super::engine::Engine`])
//! records into the caller's and submits nothing.

use std::sync::Arc;

use super::gpu_cull::{self, CullSlot, GpuCull};
use super::passes::{self, ChannelImages, Channels, Inputs, Span, Target};
use super::pipelines::Pipelines;
use crate::cull::TileLists;
use crate::error::Result;
use crate::kernel::layout::{PackedLight, PackedParams, LIGHT_STRIDE};
use crate::kernel::pack;
use crate::plan::{Plan, VariantKey, SUM_BLOCK};
use crate::scene::Scene;
use crate::shader::{InputLayout, LightLoop};
use crate::vk::{self, Buffer, BufferHandle, ComputePipeline, DescriptorSets, MemoryUse};

/// Limits lowered below the device's (tests use them to exercise splitting).
#[derive(Clone, Copy, Debug, Default)]
pub(super) struct Forced {
    pub max_pixels_per_pass: Option<u64>,
    pub max_lights_per_chunk: Option<u64>,
}

/// The decode uniform (`Decode` in the shader's inputs section): the reconstruction
/// matrix, then the 8-bit unorm and sRGB tables, 256 `f32` each.
#[repr(C)]
#[derive(Clone, Copy, bytemuck::Pod, bytemuck::Zeroable)]
pub(super) struct PackedDecode {
    pub view: [[f32; 4]; 4],
    pub unorm8: [f32; 256],
    pub srgb8: [f32; 256],
}

impl PackedDecode {
    /// The tables, and `view` (columns) for reconstruction from depth.
    pub(super) fn new(view: [[f32; 4]; 4]) -> PackedDecode {
        PackedDecode {
            view,
            unorm8: std::array::from_fn(|k| super::formats::unorm8(k as u8)),
            srgb8: std::array::from_fn(|k| super::formats::srgb8(k as u8)),
        }
    }
}

/// What one frame slot keeps between frames: its light buffer, decode uniform and
/// descriptor sets. They grow only when a frame needs more than any before, so a warm
/// slot makes no device-memory allocation and no descriptor pool.
pub(super) struct FrameSlot {
    lights: Option<Buffer>,
    /// The [`PackedLights::id`] whose lights `lights` holds.
    packed: Option<u64>,
    decode: Option<Buffer>,
    sets: DescriptorSets,
    /// The tile boxes and lists of GPU culling, and their passes' descriptor sets.
    pub(super) cull: CullSlot,
    /// Whether anything was recorded with the slot.
    used: bool,
}

impl FrameSlot {
    pub(super) fn new(device: &Arc<vk::Device>) -> FrameSlot {
        FrameSlot {
            lights: None,
            packed: None,
            decode: None,
            sets: DescriptorSets::new(device),
            cull: CullSlot::new(device),
            used: false,
        }
    }

    /// Allocates what `work` needs, when the slot was never recorded (so no work can
    /// use it): a frame loop then allocates nothing from its first frame on.
    pub(super) fn warm_if_fresh(&mut self, device: &Arc<vk::Device>, work: &Work) -> Result<()> {
        if self.used {
            return Ok(());
        }
        let needed = work.lights.len() as u64 * LIGHT_STRIDE;
        if needed > 0 && self.lights.as_ref().is_none_or(|b| b.size() < needed) {
            self.lights = Some(Buffer::new(
                device,
                light_capacity(needed),
                MemoryUse::Upload,
            )?);
            self.packed = None;
        }
        if work.layout.reads_decode() && self.decode.is_none() {
            self.decode = Some(decode_buffer(device)?);
        }
        self.cull.warm(device, work)?;
        let passes = work.pixel_spans.len() * work.light_spans.len();
        self.sets.reserve(&work.pipeline, passes)
    }
}

fn decode_buffer(device: &Arc<vk::Device>) -> Result<Buffer> {
    Buffer::new(
        device,
        std::mem::size_of::<PackedDecode>() as u64,
        MemoryUse::Upload,
    )
}

/// A light buffer's size for `needed` bytes: room for as many again, up to 16 MiB
/// more (131072 lights), so that a scene that gains a light now and then does not
/// reallocate every time. (Twice as many made a million lights' 128 MB buffer
/// 256 MB, which lavapipe, whose device memory is the host's, holds resident.)
fn light_capacity(needed: u64) -> u64 {
    (needed + needed.min(16 << 20)).max(LIGHT_STRIDE * 16)
}

/// A slot's light buffer, holding `lights` (none when there are no lights), packed
/// straight into it: once per [`Work`], however many of its chunks are recorded.
fn upload_lights<'s>(
    slot: &'s mut Option<Buffer>,
    packed: &mut Option<u64>,
    device: &Arc<vk::Device>,
    lights: &PackedLights,
) -> Result<Option<&'s Buffer>> {
    if lights.is_empty() {
        return Ok(None);
    }
    let needed = lights.len() as u64 * LIGHT_STRIDE;
    let buffer = match slot.take().filter(|b| b.size() >= needed) {
        Some(b) => slot.insert(b),
        None => {
            *packed = None;
            let capacity = light_capacity(needed);
            slot.insert(Buffer::new(device, capacity, MemoryUse::Upload)?)
        }
    };
    if *packed != Some(lights.id) {
        let bytes = &mut buffer.bytes_mut()[..needed as usize];
        lights.write(bytemuck::cast_slice_mut(bytes));
        *packed = Some(lights.id);
    }
    Ok(Some(buffer))
}

/// The plan's lights for the GPU, packed only where it reads them: into a frame
/// slot's light buffer when the work is recorded ([`pack::lights_into`]). Packed on
/// the host first, a million lights were 128 MB beside the scene's own 240 MB and the
/// buffer's copy.
#[derive(Clone, Copy)]
pub(super) struct PackedLights<'a> {
    scene: &'a Scene,
    plan: &'a Plan,
    prescale: pack::Prescale,
    /// What point lights' positions are relative to (see [`pack::anchor`]).
    anchor: glam::DVec3,
    /// Names this packing, so that a slot that holds it already is not written again.
    id: u64,
}

impl PackedLights<'_> {
    pub fn len(&self) -> usize {
        self.plan.lights().len()
    }
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
    /// Each light as it is packed (its run, `models[3]`, left zero).
    pub fn iter(&self) -> impl Iterator<Item = PackedLight> + '_ {
        pack::light_terms(self.scene, self.plan, self.prescale, self.anchor)
    }
    fn write(&self, out: &mut [PackedLight]) {
        pack::lights_into(self.scene, self.plan, self.prescale, self.anchor, out);
    }
}

fn next_packing_id() -> u64 {
    static NEXT: std::sync::atomic::AtomicU64 = std::sync::atomic::AtomicU64::new(1);
    NEXT.fetch_add(1, std::sync::atomic::Ordering::Relaxed)
}

/// One evaluation, decided: the variant that runs, its pipeline, the packed lights
/// and push constants, and how pixels and lights split into dispatches.
pub(super) struct Work<'a> {
    pub variant: VariantKey,
    pub layout: InputLayout,
    pub light_loop: LightLoop,
    pub pipeline: Arc<ComputePipeline>,
    /// Whether the pipeline was compiled for this evaluation.
    pub compiled: bool,
    pub lights: PackedLights<'a>,
    pub base: PackedParams,
    pub pixel_spans: Vec<Span>,
    pub light_spans: Vec<Span>,
    /// Culling on the GPU before the shading (record path only).
    pub gpu_cull: Option<GpuCull>,
}

/// Decides the work of `plan` on a `width`×`height` G-buffer; `tiles` are the plan's
/// tile lists when the variant is culled and they fit; `light_loop` picks the loop for
/// a variant and light count; `layout` says where the channels are read from;
/// `anchor` is what the positions are relative to (the host path's
/// [`pack::anchor`]; the record path's is the eye, since its positions come from depth
/// relative to the eye).
#[allow(clippy::too_many_arguments)]
pub(super) fn plan_work_for<'a>(
    pipelines: &Pipelines,
    limits: &vk::DeviceLimits,
    scene: &'a Scene,
    plan: &'a Plan,
    anchor: glam::DVec3,
    tiles: Option<&TileLists>,
    light_loop: impl Fn(&VariantKey, usize) -> LightLoop,
    forced: Forced,
    layout: InputLayout,
) -> Result<Work<'a>> {
    let desc = plan.gbuffer();
    let pixels = desc.width as u64 * desc.height as u64;
    let prescale = pack::Prescale::of(scene, plan);
    let lights = PackedLights {
        scene,
        plan,
        prescale,
        anchor,
        id: next_packing_id(),
    };
    let variant = VariantKey {
        culled: tiles.is_some(),
        ..plan.variant()
    };
    let texels = layout.reads_texel_buffers();
    let pixel_spans = passes::pixel_passes(limits, pixels, forced.max_pixels_per_pass, texels);
    let light_spans = if tiles.is_some() {
        vec![Span {
            start: 0,
            count: lights.len() as u64,
        }]
    } else {
        passes::light_chunks(limits, lights.len() as u64, forced.max_lights_per_chunk)
    };
    let light_loop = match light_loop(&variant, lights.len()) {
        LightLoop::Grouped if variant.blocked() && groups_are_blocks(plan, &light_spans) => {
            LightLoop::GroupedBlocks
        }
        // Written out for one chunk of exactly its lights (forced chunks split them).
        LightLoop::Unrolled(n) if light_spans.len() != 1 || n as usize != lights.len() => {
            LightLoop::Each
        }
        other => other,
    };
    let (pipeline, compiled) = pipelines.get_for(variant, light_loop, layout)?;
    let base = PackedParams {
        width: desc.width,
        // The host's lists are per depth cluster, and each pixel's cluster travels in
        // its normal's w: tile_size 0 tells the shader's `pixel_cluster` so. (The
        // record path's GPU culling sets its 2D tiles instead.)
        tiles_x: 0,
        tile_size: 0,
        ..pack::params(scene, plan, prescale, anchor)
    };
    Ok(Work {
        variant,
        layout,
        light_loop,
        pipeline,
        compiled,
        lights,
        base,
        pixel_spans,
        light_spans,
        gpu_cull: None,
    })
}

/// Whether every chunk's blocks of the scene's light index are its runs of
/// [`SUM_BLOCK`] lights from its start ([`LightLoop::GroupedBlocks`]): the plan lists
/// each light at its own index, and every chunk starts at a multiple of the block.
fn groups_are_blocks(plan: &Plan, chunks: &[Span]) -> bool {
    plan.lights()
        .iter()
        .enumerate()
        .all(|(at, &light)| at == light)
        && chunks.iter().all(|c| c.start % SUM_BLOCK as u64 == 0)
}

/// Records `work` into `cb` with `slot`'s resources.
///
/// # Safety
/// As [`vk::record`]: `cb` is recording, on the device, outside a render pass, from a
/// compute family; `slot`'s last submission completed; every buffer in `channels`,
/// `radiance` and `tiles` stays alive and unwritten by other work until the recorded
/// commands completed.
pub(super) unsafe fn record_work(
    slot: &mut FrameSlot,
    cb: ash::vk::CommandBuffer,
    work: &Work,
    channels: Channels,
    radiance: &dyn BufferHandle,
    tiles: Option<(&dyn BufferHandle, &dyn BufferHandle)>,
    unused: &Buffer,
) -> Result<vk::Recorded> {
    let sources = Sources {
        channels,
        images: ChannelImages::default(),
        decode: None,
        radiance: Target::Buffer(radiance),
    };
    // SAFETY: this function's own contract, passed on.
    unsafe { record_sources(slot, cb, work, sources, tiles, unused) }
}

/// Where one evaluation reads and writes its pixels.
pub(super) struct Sources<'a> {
    pub channels: Channels<'a>,
    pub images: ChannelImages<'a>,
    /// The reconstruction matrix (columns) when `work.layout` reads the decode uniform.
    pub decode: Option<[[f32; 4]; 4]>,
    pub radiance: Target<'a>,
}

/// Records `work` into `cb` with `slot`'s resources, reading and writing `sources`.
///
/// # Safety
/// As [`record_work`], and every image in `sources` stays alive, in the layout it
/// names, and unwritten by other work (the output: unaccessed) until the recorded
/// commands completed.
pub(super) unsafe fn record_sources(
    slot: &mut FrameSlot,
    cb: ash::vk::CommandBuffer,
    work: &Work,
    sources: Sources,
    tiles: Option<(&dyn BufferHandle, &dyn BufferHandle)>,
    unused: &Buffer,
) -> Result<vk::Recorded> {
    let device = BufferHandle::device(unused).clone();
    slot.used = true;
    let FrameSlot {
        lights,
        packed,
        decode,
        sets,
        cull,
        ..
    } = slot;
    let lights = upload_lights(lights, packed, &device, &work.lights)?;
    let Sources {
        channels,
        images,
        decode: view,
        radiance,
    } = sources;
    let mut decode_handle: Option<&dyn BufferHandle> = None;
    if work.layout.reads_decode() {
        let buffer = match decode {
            Some(b) => b,
            None => decode.insert(decode_buffer(&device)?),
        };
        let packed = PackedDecode::new(view.unwrap_or_default());
        let bytes = bytemuck::bytes_of(&packed);
        buffer.bytes_mut()[..bytes.len()].copy_from_slice(bytes);
        decode_handle = Some(&*buffer);
    }
    gpu_cull::prepare(cull, &device, work)?;
    let CullSlot {
        buffers: cull_buffers,
        bounds_sets,
        assign_sets,
    } = cull;
    let gpu_tiles = cull_buffers.tiles(work);
    let inputs = Inputs {
        channels,
        images: ChannelImages {
            decode: decode_handle,
            ..images
        },
        lights: lights.map(|b| b as &dyn BufferHandle),
        tiles: tiles.or(gpu_tiles),
        unused,
        radiance,
        texels: work.layout.reads_texel_buffers(),
    };
    let dispatches = passes::dispatches(&inputs, &work.pixel_spans, &work.light_spans, work.base);
    let culling = match dispatches.first() {
        // SAFETY: this function's own contract, passed on; the culling writes only the
        // slot's own buffers.
        Some(shading) => unsafe {
            gpu_cull::record(
                cull_buffers,
                bounds_sets,
                assign_sets,
                cb,
                work,
                shading,
                unused,
            )
        }?,
        None => vk::Recorded {
            dispatches: 0,
            barriers: 0,
        },
    };
    // SAFETY: this function's own contract, passed on.
    let shading = unsafe { vk::record(cb, &work.pipeline, &dispatches, sets) }?;
    Ok(vk::Recorded {
        dispatches: culling.dispatches + shading.dispatches,
        barriers: culling.barriers + shading.barriers,
    })
}
