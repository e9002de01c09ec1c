//! Recording passes into a command buffer: the one place illum's dispatches, push
//! constants, binds and barriers are recorded, whether into its own command buffer
//! (`dispatch.rs`, which then submits and waits) or into a caller's ([`record`], which
//! submits nothing).

use std::sync::Arc;

use ash::vk;

use super::device::Device;
use super::pass::{Binding, Checked, Pass};
use super::pipeline::{BindingKind, ComputePipeline};
use crate::error::{Error, Result};

/// The memory dependencies illum records. Host writes need none: the buffers are
/// coherent and written before vkQueueSubmit, whose implicit host-write ordering makes
/// them visible to the submitted work.
#[derive(Clone, Copy)]
pub enum Barrier {
    /// Light chunks after the first read and add to the radiance range an earlier pass
    /// wrote, so each pass waits for the shader writes of the ones before.
    BetweenPasses,
    /// The host reads the radiance through the mapping after the fence; the fence
    /// makes only writes that were made available to the host visible to it.
    BeforeHostReads,
    /// The GPU's light assignment reads the tile boxes the bounds pass wrote.
    TileBoxes,
    /// The shading reads the tile lists the assignment wrote, and the host reads its
    /// pair counts through the mapping after the caller's fence.
    TileLists,
}

impl Barrier {
    pub(super) fn record(self, d: &ash::Device, cb: vk::CommandBuffer) {
        let (dst_stage, dst_access) = match self {
            Barrier::BetweenPasses => (
                vk::PipelineStageFlags::COMPUTE_SHADER,
                vk::AccessFlags::SHADER_READ | vk::AccessFlags::SHADER_WRITE,
            ),
            Barrier::BeforeHostReads => (vk::PipelineStageFlags::HOST, vk::AccessFlags::HOST_READ),
            Barrier::TileBoxes => (
                vk::PipelineStageFlags::COMPUTE_SHADER,
                vk::AccessFlags::SHADER_READ,
            ),
            Barrier::TileLists => (
                vk::PipelineStageFlags::COMPUTE_SHADER | vk::PipelineStageFlags::HOST,
                vk::AccessFlags::SHADER_READ | vk::AccessFlags::HOST_READ,
            ),
        };
        let barrier = vk::MemoryBarrier::default()
            .src_access_mask(vk::AccessFlags::SHADER_WRITE)
            .dst_access_mask(dst_access);
        // SAFETY: the callers pass a command buffer in the recording state, and a
        // global memory barrier names no object.
        unsafe {
            d.cmd_pipeline_barrier(
                cb,
                vk::PipelineStageFlags::COMPUTE_SHADER,
                dst_stage,
                vk::DependencyFlags::empty(),
                &[barrier],
                &[],
                &[],
            )
        };
    }
}

/// What recording an evaluation put into the command buffer.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Recorded {
    pub dispatches: usize,
    /// Barriers between illum's own passes (never one before the first or after the
    /// last: those are the caller's, see the contract in `gpu::engine`).
    pub barriers: usize,
}

/// Descriptor sets for one frame slot: a pool and the sets allocated from it, kept
/// and rewritten frame after frame. The pool grows (is replaced) only when a frame
/// needs more passes than any before, so a warm slot allocates nothing.
pub struct DescriptorSets {
    device: Arc<Device>,
    pool: vk::DescriptorPool,
    sets: Vec<vk::DescriptorSet>,
    kinds: Vec<BindingKind>,
}

impl DescriptorSets {
    pub fn new(device: &Arc<Device>) -> DescriptorSets {
        DescriptorSets {
            device: device.clone(),
            pool: vk::DescriptorPool::null(),
            sets: Vec::new(),
            kinds: Vec::new(),
        }
    }

    /// Makes room for `n` sets of the pipeline's layout. Sets allocated for another
    /// pipeline of the same binding kinds are reused: their layouts are identically
    /// defined, which is what binding them requires. Growing replaces the pool, so it
    /// must not be in use (a fresh slot, or one whose last submission completed).
    pub fn reserve(&mut self, pipeline: &ComputePipeline, n: usize) -> Result<()> {
        if n <= self.sets.len() && self.kinds == pipeline.bindings {
            return Ok(());
        }
        let device = self.device.clone();
        let d = &device.raw;
        let capacity = n.next_power_of_two().max(4) as u32;
        let count = |kind| pipeline.bindings.iter().filter(|&&k| k == kind).count() as u32;
        let pool_sizes: Vec<vk::DescriptorPoolSize> = BindingKind::ALL
            .into_iter()
            .filter(|&kind| count(kind) > 0)
            .map(|kind| vk::DescriptorPoolSize {
                ty: kind.descriptor_type(),
                descriptor_count: capacity * count(kind),
            })
            .collect();
        let pool_info = vk::DescriptorPoolCreateInfo::default()
            .max_sets(capacity)
            .pool_sizes(&pool_sizes);
        // SAFETY: the create info and its array outlive the call; the pool is owned by
        // `self`, which destroys it.
        let pool = unsafe { d.create_descriptor_pool(&pool_info, None) }
            .map_err(Error::vk("vkCreateDescriptorPool"))?;
        self.release();
        self.pool = pool;
        let layouts = vec![pipeline.set_layout; capacity as usize];
        let alloc = vk::DescriptorSetAllocateInfo::default()
            .descriptor_pool(pool)
            .set_layouts(&layouts);
        // SAFETY: the pool was sized above for `capacity` sets of this layout; the
        // layout is the pipeline's, of the same device.
        self.sets = unsafe { d.allocate_descriptor_sets(&alloc) }
            .map_err(Error::vk("vkAllocateDescriptorSets"))?;
        self.kinds = pipeline.bindings.clone();
        Ok(())
    }

    /// The first `c.passes.len()` sets, written with the passes' ranges.
    fn write(&mut self, c: &Checked) -> Result<&[vk::DescriptorSet]> {
        self.reserve(c.pipeline, c.passes.len())?;
        let sets = &self.sets[..c.passes.len()];
        // Every binding's info, in one array each for buffers and images, so the
        // writes below can point into them.
        let mut buffers = Vec::new();
        let mut images = Vec::new();
        let mut views = Vec::new();
        for p in c.passes {
            for b in &p.bindings {
                match b {
                    Binding::Buffer(r) => buffers.push(vk::DescriptorBufferInfo {
                        buffer: r.buffer.raw(),
                        offset: r.offset,
                        range: r.range,
                    }),
                    // `Checked` made sure the buffer gives views (`texel_readable`).
                    Binding::TexelBuffer(r, format) => {
                        views.push(r.buffer.texel_view(*format, r.offset).ok_or(
                            Error::PassMismatch {
                                pass: 0,
                                binding: None,
                                mismatch: crate::error::Mismatch::BindingType,
                            },
                        )??)
                    }
                    Binding::Image(image) => images.push(vk::DescriptorImageInfo {
                        sampler: vk::Sampler::null(),
                        image_view: image.view(),
                        image_layout: image.layout(),
                    }),
                }
            }
        }
        let (mut next_buffer, mut next_image, mut next_view) = (0, 0, 0);
        let mut writes = Vec::with_capacity(buffers.len() + images.len());
        for (&set, p) in sets.iter().zip(c.passes) {
            for (b, (binding, kind)) in p.bindings.iter().zip(&c.pipeline.bindings).enumerate() {
                let write = vk::WriteDescriptorSet::default()
                    .dst_set(set)
                    .dst_binding(b as u32)
                    .descriptor_type(kind.descriptor_type());
                writes.push(match binding {
                    Binding::Buffer(_) => {
                        next_buffer += 1;
                        write.buffer_info(std::slice::from_ref(&buffers[next_buffer - 1]))
                    }
                    Binding::Image(_) => {
                        next_image += 1;
                        write.image_info(std::slice::from_ref(&images[next_image - 1]))
                    }
                    Binding::TexelBuffer(..) => {
                        next_view += 1;
                        write.texel_buffer_view(std::slice::from_ref(&views[next_view - 1]))
                    }
                });
            }
        }
        // SAFETY: every range is an in-bounds, aligned range of a live buffer of this
        // device, within its range limit, every texel view a live view of such a
        // buffer (owned by it), and every image a live view of this device in the
        // layout it names, each with the binding's descriptor type (`Checked`, and
        // `ExternalImage::new`'s contract);
        // no pending or recorded command buffer uses the sets: a new submission's are
        // fresh, and a frame slot is only written once its last use completed (the
        // caller's promise to `record`).
        unsafe { self.device.raw.update_descriptor_sets(&writes, &[]) };
        Ok(sets)
    }

    fn release(&mut self) {
        if self.pool == vk::DescriptorPool::null() || !self.device.may_destroy() {
            return;
        }
        // SAFETY: no work that uses the sets can still run: the submission that used
        // them ended, or the frame slot's caller promised its last use completed; the
        // sets go with the pool.
        unsafe { self.device.raw.destroy_descriptor_pool(self.pool, None) };
        self.pool = vk::DescriptorPool::null();
        self.sets.clear();
    }
}

impl Drop for DescriptorSets {
    fn drop(&mut self) {
        self.release();
    }
}

/// Records `passes` with `pipeline` into `cb`, which the caller began and will end and
/// submit; submits nothing. The sets of `sets` are rewritten.
///
/// # Safety
/// - `cb` is a primary command buffer of `pipeline`'s device in the recording state,
///   outside a render pass, from a pool of a queue family that supports compute.
/// - No command buffer that uses `sets` is pending or will be submitted again: the
///   frame slot's last submission has completed.
/// - Every buffer the passes bind stays alive, and is not written by other work while
///   the recorded commands run, until they completed.
pub unsafe fn record(
    cb: vk::CommandBuffer,
    pipeline: &ComputePipeline,
    passes: &[Pass],
    sets: &mut DescriptorSets,
) -> Result<Recorded> {
    let checked = Checked::new(pipeline, passes)?;
    if !Arc::ptr_eq(&sets.device, &pipeline.device) {
        return Err(Error::PassMismatch {
            pass: 0,
            binding: None,
            mismatch: crate::error::Mismatch::ForeignBuffer,
        });
    }
    let written = sets.write(&checked)?;
    commands(&pipeline.device.raw, cb, &checked, written);
    Ok(Recorded {
        dispatches: passes.len(),
        barriers: passes.len().saturating_sub(1),
    })
}

/// Records `barrier` into `cb`, between two of illum's own passes.
///
/// # Safety
/// `cb` is a command buffer of `device` in the recording state, outside a render pass.
pub unsafe fn record_barrier(device: &Arc<Device>, cb: vk::CommandBuffer, barrier: Barrier) {
    barrier.record(&device.raw, cb);
}

/// Binds, pushes and dispatches every pass, in order, with a barrier between
/// consecutive passes. `cb` is recording (both callers' contract).
pub(super) fn commands(
    d: &ash::Device,
    cb: vk::CommandBuffer,
    c: &Checked,
    sets: &[vk::DescriptorSet],
) {
    // SAFETY: `cb` is recording; the pipeline is a live compute pipeline of this
    // device.
    unsafe { d.cmd_bind_pipeline(cb, vk::PipelineBindPoint::COMPUTE, c.pipeline.pipeline) };
    for (k, (pass, &set)) in c.passes.iter().zip(sets).enumerate() {
        if k > 0 {
            Barrier::BetweenPasses.record(d, cb);
        }
        // SAFETY: `cb` is recording; `set` was allocated with a layout identical to
        // the pipeline's set layout and fully written, and set 0 is that layout in the
        // pipeline layout.
        unsafe {
            d.cmd_bind_descriptor_sets(
                cb,
                vk::PipelineBindPoint::COMPUTE,
                c.pipeline.layout,
                0,
                &[set],
                &[],
            )
        };
        if !pass.push.is_empty() {
            // SAFETY: `cb` is recording; the bytes fill exactly the layout's one
            // push-constant range, at offset 0 (`Checked`).
            unsafe {
                d.cmd_push_constants(
                    cb,
                    c.pipeline.layout,
                    vk::ShaderStageFlags::COMPUTE,
                    0,
                    &pass.push,
                )
            };
        }
        // SAFETY: `cb` is recording with the pipeline and its set bound; the group
        // count is within 1..=maxComputeWorkGroupCount[0] (`Checked`).
        unsafe { d.cmd_dispatch(cb, pass.groups, 1, 1) };
    }
}
