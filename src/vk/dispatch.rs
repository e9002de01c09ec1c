//! Recording and submitting a sequence of compute dispatches, then waiting for them.

use ash::vk;

use super::device::Device;
use super::pass::{Checked, Pass};
use super::pipeline::{BindingKind, ComputePipeline};
use crate::error::{Error, Result};

/// Runs `passes` in order with `pipeline` and waits for them to finish.
///
/// Returns only once the submission has ended or can no longer run, on every path,
/// errors and panics included (see [`Submission`]): the caller may drop the buffers and
/// the pipeline as soon as this returns, and may read results once it returned `Ok`.
pub fn run(pipeline: &ComputePipeline, passes: &[Pass]) -> Result<()> {
    if passes.is_empty() {
        return Ok(());
    }
    let checked = Checked::new(pipeline, passes)?;
    let mut submission = Submission::new(&pipeline.device);
    let sets = submission.descriptor_sets(&checked)?;
    let cb = submission.record(&checked, &sets)?;
    submission.submit_and_wait(cb)
}

#[cfg(test)]
thread_local! {
    /// Makes this thread's next fence wait fail with this result, without waiting, so
    /// a test can check that the error path waits before it destroys.
    pub(super) static FAIL_FENCE_WAIT: std::cell::Cell<Option<vk::Result>> =
        const { std::cell::Cell::new(None) };
}

/// The objects that live for one submission, destroyed when it is dropped: after the
/// fence signalled, or, when the work may still run (a failed fence wait or submit, or
/// a panic in between), after [`Device::settle`].
struct Submission<'d> {
    device: &'d Device,
    descriptor_pool: vk::DescriptorPool,
    command_pool: vk::CommandPool,
    fence: vk::Fence,
    /// From just before vkQueueSubmit until the fence wait succeeded.
    in_flight: bool,
}

impl Drop for Submission<'_> {
    fn drop(&mut self) {
        if self.in_flight && !self.device.settle() {
            return;
        }
        let d = &self.device.raw;
        // SAFETY: no work that uses these objects can run any more (never submitted,
        // its fence signalled, or the queue settled above); the descriptor sets and the
        // command buffer go with their pools; destroying a null handle is a no-op.
        unsafe {
            d.destroy_fence(self.fence, None);
            d.destroy_command_pool(self.command_pool, None);
            d.destroy_descriptor_pool(self.descriptor_pool, None);
        }
    }
}

/// The two memory dependencies a submission records. Host writes need none: the
/// buffers are coherent and written before vkQueueSubmit, whose implicit host-write
/// ordering makes them visible to the submitted work.
#[derive(Clone, Copy)]
enum Barrier {
    /// Light chunks after the first read and add to the radiance range an earlier pass
    /// wrote, so each pass waits for the shader writes of the ones before.
    BetweenPasses,
    /// The host reads the radiance through the mapping after the fence; the fence
    /// makes only writes that were made available to the host visible to it.
    BeforeHostReads,
}

impl Barrier {
    fn record(self, d: &ash::Device, cb: vk::CommandBuffer) {
        let (dst_stage, dst_access) = match self {
            Barrier::BetweenPasses => (
                vk::PipelineStageFlags::COMPUTE_SHADER,
                vk::AccessFlags::SHADER_READ | vk::AccessFlags::SHADER_WRITE,
            ),
            Barrier::BeforeHostReads => (vk::PipelineStageFlags::HOST, vk::AccessFlags::HOST_READ),
        };
        let barrier = vk::MemoryBarrier::default()
            .src_access_mask(vk::AccessFlags::SHADER_WRITE)
            .dst_access_mask(dst_access);
        // SAFETY: `cb` is recording (between begin and end in `Submission::record`),
        // and a global memory barrier names no object.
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

impl<'d> Submission<'d> {
    fn new(device: &'d Device) -> Self {
        Submission {
            device,
            descriptor_pool: vk::DescriptorPool::null(),
            command_pool: vk::CommandPool::null(),
            fence: vk::Fence::null(),
            in_flight: false,
        }
    }

    /// One descriptor set per pass, written with the pass's ranges.
    fn descriptor_sets(&mut self, c: &Checked) -> Result<Vec<vk::DescriptorSet>> {
        let d = &self.device.raw;
        let sets_needed = c.passes.len() as u32;
        let count = |kind| c.pipeline.bindings.iter().filter(|&&k| k == kind).count() as u32;
        let pool_sizes: Vec<vk::DescriptorPoolSize> = [BindingKind::Storage, BindingKind::Uniform]
            .into_iter()
            .filter(|&kind| count(kind) > 0)
            .map(|kind| vk::DescriptorPoolSize {
                ty: kind.descriptor_type(),
                descriptor_count: sets_needed * count(kind),
            })
            .collect();
        let pool_info = vk::DescriptorPoolCreateInfo::default()
            .max_sets(sets_needed)
            .pool_sizes(&pool_sizes);
        // SAFETY: the create info and its array outlive the call; the pool is owned by
        // `self`, which destroys it.
        self.descriptor_pool = unsafe { d.create_descriptor_pool(&pool_info, None) }
            .map_err(Error::vk("vkCreateDescriptorPool"))?;
        let layouts = vec![c.pipeline.set_layout; c.passes.len()];
        let alloc = vk::DescriptorSetAllocateInfo::default()
            .descriptor_pool(self.descriptor_pool)
            .set_layouts(&layouts);
        // SAFETY: the pool was sized above for one set of this layout per pass; the
        // layout is the pipeline's, of the same device.
        let sets = unsafe { d.allocate_descriptor_sets(&alloc) }
            .map_err(Error::vk("vkAllocateDescriptorSets"))?;
        let infos: Vec<Vec<vk::DescriptorBufferInfo>> = c
            .passes
            .iter()
            .map(|p| {
                p.bindings
                    .iter()
                    .map(|r| vk::DescriptorBufferInfo {
                        buffer: r.buffer.raw(),
                        offset: r.offset,
                        range: r.range,
                    })
                    .collect()
            })
            .collect();
        let writes: Vec<vk::WriteDescriptorSet> = sets
            .iter()
            .zip(&infos)
            .flat_map(|(&set, pass_infos)| {
                pass_infos.iter().zip(&c.pipeline.bindings).enumerate().map(
                    move |(b, (info, kind))| {
                        vk::WriteDescriptorSet::default()
                            .dst_set(set)
                            .dst_binding(b as u32)
                            .descriptor_type(kind.descriptor_type())
                            .buffer_info(std::slice::from_ref(info))
                    },
                )
            })
            .collect();
        // SAFETY: every range is an in-bounds, aligned range of a live buffer of this
        // device, within its range limit, with the binding's descriptor type (`Checked`);
        // the sets were just allocated and no command buffer uses them yet.
        unsafe { d.update_descriptor_sets(&writes, &[]) };
        Ok(sets)
    }

    /// Records every pass, in order, into one command buffer.
    fn record(&mut self, c: &Checked, sets: &[vk::DescriptorSet]) -> Result<vk::CommandBuffer> {
        let d = &self.device.raw;
        let pool_info = vk::CommandPoolCreateInfo::default()
            .flags(vk::CommandPoolCreateFlags::TRANSIENT)
            .queue_family_index(self.device.queue_family);
        // SAFETY: the create info outlives the call; the family is the device's queue
        // family; the pool is owned by `self`, which destroys it.
        self.command_pool = unsafe { d.create_command_pool(&pool_info, None) }
            .map_err(Error::vk("vkCreateCommandPool"))?;
        let cb_info = vk::CommandBufferAllocateInfo::default()
            .command_pool(self.command_pool)
            .level(vk::CommandBufferLevel::PRIMARY)
            .command_buffer_count(1);
        // SAFETY: the pool was just created and is used by this thread only.
        let cb = unsafe { d.allocate_command_buffers(&cb_info) }
            .map_err(Error::vk("vkAllocateCommandBuffers"))?[0];
        let begin = vk::CommandBufferBeginInfo::default()
            .flags(vk::CommandBufferUsageFlags::ONE_TIME_SUBMIT);
        // SAFETY: `cb` is freshly allocated (initial state).
        unsafe { d.begin_command_buffer(cb, &begin) }.map_err(Error::vk("vkBeginCommandBuffer"))?;
        // SAFETY: `cb` is recording; the pipeline is a live compute pipeline of this
        // device.
        unsafe { d.cmd_bind_pipeline(cb, vk::PipelineBindPoint::COMPUTE, c.pipeline.pipeline) };
        for (k, (pass, &set)) in c.passes.iter().zip(sets).enumerate() {
            if k > 0 {
                Barrier::BetweenPasses.record(d, cb);
            }
            // SAFETY: `cb` is recording; `set` was allocated with the pipeline's set
            // layout and fully written, and set 0 is that layout in the pipeline layout.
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
        Barrier::BeforeHostReads.record(d, cb);
        // SAFETY: `cb` is recording, with no unfinished render pass or query.
        unsafe { d.end_command_buffer(cb) }.map_err(Error::vk("vkEndCommandBuffer"))?;
        Ok(cb)
    }

    /// Submits `cb` and waits for its fence.
    fn submit_and_wait(&mut self, cb: vk::CommandBuffer) -> Result<()> {
        let d = &self.device.raw;
        // SAFETY: the create info outlives the call; the fence is owned by `self`, which
        // destroys it.
        self.fence = unsafe { d.create_fence(&vk::FenceCreateInfo::default(), None) }
            .map_err(Error::vk("vkCreateFence"))?;
        let cbs = [cb];
        let submit = vk::SubmitInfo::default().command_buffers(&cbs);
        {
            let queue = self.device.queue.lock().unwrap_or_else(|p| p.into_inner());
            // Set before the call: a failed submit may still have started work.
            self.in_flight = true;
            // SAFETY: `cb` is fully recorded; the queue lock is its external
            // synchronisation; what `cb` uses outlives the work: the sets and the pools
            // are `self`'s, and the pipeline and the buffers are borrowed for the whole
            // of `run`, which ends only after the work did (`Submission`'s Drop).
            unsafe { d.queue_submit(*queue, &[submit], self.fence) }
                .map_err(Error::vk("vkQueueSubmit"))?;
        }
        #[cfg(test)]
        if let Some(result) = FAIL_FENCE_WAIT.take() {
            return Err(Error::vk("vkWaitForFences")(result));
        }
        // SAFETY: the fence is this device's, unsignalled, and was just submitted.
        unsafe { d.wait_for_fences(&[self.fence], true, u64::MAX) }
            .map_err(Error::vk("vkWaitForFences"))?;
        self.in_flight = false;
        Ok(())
    }
}
