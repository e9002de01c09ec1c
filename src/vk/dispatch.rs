//! Recording and submitting a sequence of compute dispatches, then waiting for them.

use std::sync::Arc;

use ash::vk;

use super::buffer::Buffer;
use super::device::Device;
use super::pipeline::{BindingKind, ComputePipeline};
use crate::error::{Error, Result};

/// A byte range of a buffer bound to one binding.
#[derive(Clone, Copy)]
pub struct BufferRange<'a> {
    pub buffer: &'a Buffer,
    pub offset: u64,
    pub range: u64,
}

impl<'a> BufferRange<'a> {
    /// The whole buffer.
    pub fn whole(buffer: &'a Buffer) -> BufferRange<'a> {
        BufferRange {
            buffer,
            offset: 0,
            range: buffer.size(),
        }
    }
}

/// One dispatch: its bindings (binding i = `bindings[i]`), push constants and
/// workgroup count along x.
pub struct Pass<'a> {
    pub bindings: Vec<BufferRange<'a>>,
    pub push: Vec<u8>,
    pub groups: u32,
}

impl Pass<'_> {
    /// Checks, in safe code, everything the unchecked core relies on.
    fn validate(&self, pipeline: &ComputePipeline, k: usize) -> Result<()> {
        let device = &pipeline.device;
        let limits = device.limits();
        let fail = |m: String| Err(Error::DeviceLimit(format!("pass {k}: {m}")));
        if self.bindings.len() != pipeline.bindings.len() {
            return fail(format!(
                "{} bindings for a pipeline with {}",
                self.bindings.len(),
                pipeline.bindings.len()
            ));
        }
        if self.push.len() != pipeline.push_size as usize {
            return fail(format!(
                "{} bytes of push constants for a pipeline with {}",
                self.push.len(),
                pipeline.push_size
            ));
        }
        if self.groups == 0 || self.groups > limits.max_workgroup_count_x {
            return fail(format!(
                "{} workgroups; the device allows 1..={}",
                self.groups, limits.max_workgroup_count_x
            ));
        }
        for (b, (r, kind)) in self.bindings.iter().zip(&pipeline.bindings).enumerate() {
            if !Arc::ptr_eq(r.buffer.device(), device) {
                return fail(format!("binding {b}: buffer belongs to another device"));
            }
            let (alignment, max_range) = match kind {
                BindingKind::Storage => (
                    limits.min_storage_buffer_offset_alignment,
                    limits.max_storage_buffer_range,
                ),
                BindingKind::Uniform => (
                    limits.min_uniform_buffer_offset_alignment,
                    limits.max_uniform_buffer_range,
                ),
            };
            if r.offset % alignment != 0 {
                return fail(format!(
                    "binding {b}: offset {} is not a multiple of {alignment}",
                    r.offset
                ));
            }
            if r.range == 0
                || r.range > max_range
                || r.offset
                    .checked_add(r.range)
                    .is_none_or(|end| end > r.buffer.size())
            {
                return fail(format!(
                    "binding {b}: range {}+{} outside a {}-byte buffer (or over the device's {})",
                    r.offset,
                    r.range,
                    r.buffer.size(),
                    max_range
                ));
            }
        }
        Ok(())
    }
}

/// Objects that live for one submission.
struct Transient<'d> {
    device: &'d Device,
    descriptor_pool: vk::DescriptorPool,
    command_pool: vk::CommandPool,
    fence: vk::Fence,
}

impl Drop for Transient<'_> {
    fn drop(&mut self) {
        // SAFETY: the fence was waited on (or nothing was submitted), so the GPU no
        // longer uses these; destroying null handles is a no-op.
        unsafe {
            let d = &self.device.raw;
            d.destroy_fence(self.fence, None);
            d.destroy_command_pool(self.command_pool, None);
            d.destroy_descriptor_pool(self.descriptor_pool, None);
        }
    }
}

/// Runs `passes` in order with `pipeline` and waits for them to finish.
pub fn run(pipeline: &ComputePipeline, passes: &[Pass]) -> Result<()> {
    if passes.is_empty() {
        return Ok(());
    }
    for (k, p) in passes.iter().enumerate() {
        p.validate(pipeline, k)?;
    }
    // SAFETY: every pass was validated against the pipeline and the device limits.
    unsafe { run_unchecked(pipeline, passes) }
}

/// # Safety
/// Every pass must have passed [`Pass::validate`] for `pipeline`.
unsafe fn run_unchecked(pipeline: &ComputePipeline, passes: &[Pass]) -> Result<()> {
    let device: &Device = &pipeline.device;
    let d = &device.raw;
    let mut t = Transient {
        device,
        descriptor_pool: vk::DescriptorPool::null(),
        command_pool: vk::CommandPool::null(),
        fence: vk::Fence::null(),
    };
    let sets_needed = passes.len() as u32;
    let count = |kind| pipeline.bindings.iter().filter(|&&k| k == kind).count() as u32;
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
    // SAFETY (this whole function): all handles come from `device`; the create infos
    // outlive their calls; `t` destroys the transient objects after the fence wait.
    t.descriptor_pool = unsafe { d.create_descriptor_pool(&pool_info, None) }
        .map_err(Error::vk("vkCreateDescriptorPool"))?;
    let layouts = vec![pipeline.set_layout; passes.len()];
    let alloc = vk::DescriptorSetAllocateInfo::default()
        .descriptor_pool(t.descriptor_pool)
        .set_layouts(&layouts);
    let sets = unsafe { d.allocate_descriptor_sets(&alloc) }
        .map_err(Error::vk("vkAllocateDescriptorSets"))?;
    let infos: Vec<Vec<vk::DescriptorBufferInfo>> = passes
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
    let writes: Vec<vk::WriteDescriptorSet> =
        sets.iter()
            .zip(&infos)
            .flat_map(|(&set, pass_infos)| {
                pass_infos.iter().zip(&pipeline.bindings).enumerate().map(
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
    unsafe { d.update_descriptor_sets(&writes, &[]) };

    let cmd_pool_info = vk::CommandPoolCreateInfo::default()
        .flags(vk::CommandPoolCreateFlags::TRANSIENT)
        .queue_family_index(device.queue_family);
    t.command_pool = unsafe { d.create_command_pool(&cmd_pool_info, None) }
        .map_err(Error::vk("vkCreateCommandPool"))?;
    let cb_info = vk::CommandBufferAllocateInfo::default()
        .command_pool(t.command_pool)
        .level(vk::CommandBufferLevel::PRIMARY)
        .command_buffer_count(1);
    let cb = unsafe { d.allocate_command_buffers(&cb_info) }
        .map_err(Error::vk("vkAllocateCommandBuffers"))?[0];
    let begin =
        vk::CommandBufferBeginInfo::default().flags(vk::CommandBufferUsageFlags::ONE_TIME_SUBMIT);
    unsafe { d.begin_command_buffer(cb, &begin) }.map_err(Error::vk("vkBeginCommandBuffer"))?;
    unsafe { d.cmd_bind_pipeline(cb, vk::PipelineBindPoint::COMPUTE, pipeline.pipeline) };
    for (k, (pass, &set)) in passes.iter().zip(&sets).enumerate() {
        if k > 0 {
            // Later passes may read and add to what an earlier one wrote (light chunks
            // accumulate into the same radiance range): make those writes visible.
            let barrier = vk::MemoryBarrier::default()
                .src_access_mask(vk::AccessFlags::SHADER_WRITE)
                .dst_access_mask(vk::AccessFlags::SHADER_READ | vk::AccessFlags::SHADER_WRITE);
            unsafe {
                d.cmd_pipeline_barrier(
                    cb,
                    vk::PipelineStageFlags::COMPUTE_SHADER,
                    vk::PipelineStageFlags::COMPUTE_SHADER,
                    vk::DependencyFlags::empty(),
                    &[barrier],
                    &[],
                    &[],
                )
            };
        }
        unsafe {
            d.cmd_bind_descriptor_sets(
                cb,
                vk::PipelineBindPoint::COMPUTE,
                pipeline.layout,
                0,
                &[set],
                &[],
            );
            if !pass.push.is_empty() {
                d.cmd_push_constants(
                    cb,
                    pipeline.layout,
                    vk::ShaderStageFlags::COMPUTE,
                    0,
                    &pass.push,
                );
            }
            d.cmd_dispatch(cb, pass.groups, 1, 1);
        }
    }
    // The host reads the results through the mapping after the fence: make the shader
    // writes available to host reads.
    let to_host = vk::MemoryBarrier::default()
        .src_access_mask(vk::AccessFlags::SHADER_WRITE)
        .dst_access_mask(vk::AccessFlags::HOST_READ);
    unsafe {
        d.cmd_pipeline_barrier(
            cb,
            vk::PipelineStageFlags::COMPUTE_SHADER,
            vk::PipelineStageFlags::HOST,
            vk::DependencyFlags::empty(),
            &[to_host],
            &[],
            &[],
        );
        d.end_command_buffer(cb)
    }
    .map_err(Error::vk("vkEndCommandBuffer"))?;

    t.fence = unsafe { d.create_fence(&vk::FenceCreateInfo::default(), None) }
        .map_err(Error::vk("vkCreateFence"))?;
    let cbs = [cb];
    // Host writes to coherent mapped memory made before vkQueueSubmit are visible to
    // the submitted work (the submission's implicit host-write dependency).
    let submit = vk::SubmitInfo::default().command_buffers(&cbs);
    {
        let queue = device.queue.lock().unwrap_or_else(|p| p.into_inner());
        unsafe { d.queue_submit(*queue, &[submit], t.fence) }
            .map_err(Error::vk("vkQueueSubmit"))?;
    }
    unsafe { d.wait_for_fences(&[t.fence], true, u64::MAX) }
        .map_err(Error::vk("vkWaitForFences"))?;
    Ok(())
}

impl Device {
    /// Test hook for the canary: creates a buffer with no usage flags, which the
    /// validation layer must report (VUID-VkBufferCreateInfo-usage-requiredbitmask).
    #[cfg(test)]
    pub(crate) fn misuse_for_canary_test(&self) {
        let info = vk::BufferCreateInfo::default()
            .size(64)
            .usage(vk::BufferUsageFlags::empty())
            .sharing_mode(vk::SharingMode::EXCLUSIVE);
        // SAFETY: deliberately invalid usage flags; drivers accept the call (the
        // usage is only a hint for them) and the buffer is destroyed at once.
        unsafe {
            if let Ok(b) = self.raw.create_buffer(&info, None) {
                self.raw.destroy_buffer(b, None);
            }
        }
    }
}
