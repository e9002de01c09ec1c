//! Recording and submitting a sequence of compute dispatches, then waiting for them.

use ash::vk;

use super::device::Device;
use super::pass::Pass;
use super::pipeline::ComputePipeline;
use super::record::{Barrier, DescriptorSets};
use crate::error::{Error, Result};

/// Runs `passes` in order with `pipeline` and waits for them to finish.
///
/// Returns only once the submission has ended or can no longer run, on every path,
/// errors and panics included (see [`Submission`]): the caller may drop the buffers and
/// the pipeline as soon as this returns, and may read results once it returned `Ok`.
/// The one-shot form, with descriptor sets of its own, for work that has no frame
/// slot (the vk tests; the evaluator records through `gpu::record`).
#[cfg_attr(not(test), allow(dead_code))]
pub fn run(pipeline: &ComputePipeline, passes: &[Pass]) -> Result<()> {
    if passes.is_empty() {
        return Ok(());
    }
    // Declared before the submission so that it is dropped after it: after the wait,
    // or never once a failed settle leaked the device's objects.
    let mut sets = DescriptorSets::new(&pipeline.device);
    submit_and_wait(&pipeline.device, |cb| {
        // SAFETY: `cb` is a fresh primary command buffer of the pipeline's device in
        // the recording state, from its compute family; the sets are new; the buffers
        // are borrowed for the whole of `run`, which ends only after the work did.
        unsafe { super::record::record(cb, pipeline, passes, &mut sets) }.map(|_| ())
    })
}

/// Begins a command buffer of `device`'s queue family, lets `record_into` record into
/// it, makes shader writes visible to the host, submits and waits. The same promise as
/// [`run`]: returns only once the work ended or can no longer run.
pub fn submit_and_wait(
    device: &Device,
    record_into: impl FnOnce(vk::CommandBuffer) -> Result<()>,
) -> Result<()> {
    let mut submission = Submission::new(device);
    let cb = submission.begin()?;
    record_into(cb)?;
    submission.end(cb)?;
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
/// a panic in between), after [`Device::settle`] (which, when it fails, also stops the
/// descriptor sets of the submission from being destroyed).
struct Submission<'d> {
    device: &'d Device,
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
        // its fence signalled, or the queue settled above); the command buffer goes
        // with its pool; destroying a null handle is a no-op.
        unsafe {
            d.destroy_fence(self.fence, None);
            d.destroy_command_pool(self.command_pool, None);
        }
    }
}

impl<'d> Submission<'d> {
    fn new(device: &'d Device) -> Self {
        Submission {
            device,
            command_pool: vk::CommandPool::null(),
            fence: vk::Fence::null(),
            in_flight: false,
        }
    }

    /// A command buffer of the device's queue family, begun for one submission.
    fn begin(&mut self) -> Result<vk::CommandBuffer> {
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
        Ok(cb)
    }

    /// Ends `cb` (from [`Submission::begin`]) after the barrier the host's reads need.
    fn end(&mut self, cb: vk::CommandBuffer) -> Result<()> {
        let d = &self.device.raw;
        Barrier::BeforeHostReads.record(d, cb);
        // SAFETY: `cb` is recording, with no unfinished render pass or query.
        unsafe { d.end_command_buffer(cb) }.map_err(Error::vk("vkEndCommandBuffer"))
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
            // synchronisation; what `cb` uses outlives the work: the pools are `self`'s,
            // and the sets, the pipeline and the buffers are borrowed for the whole of
            // `run` / `submit_and_wait`, which end only after the work did
            // (`Submission`'s Drop).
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
