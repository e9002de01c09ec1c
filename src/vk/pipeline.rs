//! A compute pipeline over one descriptor set of storage and uniform buffers, storage
//! texel buffers and sampled and storage images, plus push constants.

use std::sync::Arc;

use ash::vk;

use super::device::Device;
use crate::error::{Error, Limit, Mismatch, Result};

/// What a binding holds.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum BindingKind {
    Storage,
    /// Read-only data every invocation reads at the same index: drivers serve it from
    /// a constant cache (lavapipe: without its per-lane storage-buffer loop).
    Uniform,
    /// A caller's image the shader reads with `textureLoad`.
    SampledImage,
    /// A caller's image the shader reads and writes with a declared format.
    StorageImage,
    /// A range of one of illum's buffers the shader reads as formatted texels
    /// (`texel.rs`).
    StorageTexelBuffer,
}

impl BindingKind {
    pub const ALL: [BindingKind; 5] = [
        BindingKind::Storage,
        BindingKind::Uniform,
        BindingKind::SampledImage,
        BindingKind::StorageImage,
        BindingKind::StorageTexelBuffer,
    ];

    pub(super) fn descriptor_type(self) -> vk::DescriptorType {
        match self {
            BindingKind::Storage => vk::DescriptorType::STORAGE_BUFFER,
            BindingKind::Uniform => vk::DescriptorType::UNIFORM_BUFFER,
            BindingKind::SampledImage => vk::DescriptorType::SAMPLED_IMAGE,
            BindingKind::StorageImage => vk::DescriptorType::STORAGE_IMAGE,
            BindingKind::StorageTexelBuffer => vk::DescriptorType::STORAGE_TEXEL_BUFFER,
        }
    }

    /// Whether the binding holds an image (else a buffer range).
    pub fn is_image(self) -> bool {
        matches!(self, BindingKind::SampledImage | BindingKind::StorageImage)
    }
}

/// A compute pipeline: one buffer binding per entry of `bindings` at bindings 0..,
/// `push_size` bytes of push constants.
pub struct ComputePipeline {
    pub(super) pipeline: vk::Pipeline,
    pub(super) layout: vk::PipelineLayout,
    pub(super) set_layout: vk::DescriptorSetLayout,
    pub(super) bindings: Vec<BindingKind>,
    pub(super) push_size: u32,
    pub(super) device: Arc<Device>,
}

impl ComputePipeline {
    /// Builds a pipeline from SPIR-V words whose entry point is `entry`.
    pub fn new(
        device: &Arc<Device>,
        spirv: &[u32],
        entry: &std::ffi::CStr,
        bindings: &[BindingKind],
        push_size: u32,
    ) -> Result<ComputePipeline> {
        let max_push = device.limits().max_push_constants_size;
        if push_size > max_push {
            return Err(Error::DeviceLimit {
                limit: Limit::MaxPushConstantsSize,
                needed: push_size.into(),
                available: max_push.into(),
                pass: None,
                binding: None,
            });
        }
        if !push_size.is_multiple_of(4) {
            return Err(Error::PipelineInterface(Mismatch::PushConstantsUnaligned {
                bytes: push_size,
            }));
        }
        if spirv.first() != Some(&0x0723_0203) {
            return Err(Error::PipelineInterface(Mismatch::NotSpirv));
        }
        let raw = &device.raw;
        let binding_info: Vec<_> = bindings
            .iter()
            .enumerate()
            .map(|(b, kind)| {
                vk::DescriptorSetLayoutBinding::default()
                    .binding(b as u32)
                    .descriptor_type(kind.descriptor_type())
                    .descriptor_count(1)
                    .stage_flags(vk::ShaderStageFlags::COMPUTE)
            })
            .collect();
        let set_info = vk::DescriptorSetLayoutCreateInfo::default().bindings(&binding_info);
        // SAFETY: the create info and its bindings outlive the call; `this` (below)
        // destroys the layout on every path.
        let set_layout = unsafe { raw.create_descriptor_set_layout(&set_info, None) }
            .map_err(Error::vk("vkCreateDescriptorSetLayout"))?;
        let mut this = ComputePipeline {
            pipeline: vk::Pipeline::null(),
            layout: vk::PipelineLayout::null(),
            set_layout,
            bindings: bindings.to_vec(),
            push_size,
            device: device.clone(),
        };
        let ranges = [vk::PushConstantRange::default()
            .stage_flags(vk::ShaderStageFlags::COMPUTE)
            .offset(0)
            .size(push_size)];
        let layouts = [set_layout];
        let mut layout_info = vk::PipelineLayoutCreateInfo::default().set_layouts(&layouts);
        if push_size > 0 {
            layout_info = layout_info.push_constant_ranges(&ranges);
        }
        // SAFETY: the create info and its arrays outlive the call; the set layout is
        // live; `this` destroys the pipeline layout on every path.
        this.layout = unsafe { raw.create_pipeline_layout(&layout_info, None) }
            .map_err(Error::vk("vkCreatePipelineLayout"))?;
        let module_info = vk::ShaderModuleCreateInfo::default().code(spirv);
        // SAFETY: the words are naga's SPIR-V output for a module naga validated
        // (`crate::shader`, the only source of modules), checked above to start with the
        // magic number; the validation layer, when on, validates the module again.
        let module = unsafe { raw.create_shader_module(&module_info, None) }
            .map_err(Error::vk("vkCreateShaderModule"))?;
        let stage = vk::PipelineShaderStageCreateInfo::default()
            .stage(vk::ShaderStageFlags::COMPUTE)
            .module(module)
            .name(entry);
        let info = vk::ComputePipelineCreateInfo::default()
            .stage(stage)
            .layout(this.layout);
        // SAFETY: module and layout are live, `entry` names an entry point of the module
        // (or creation fails), and the infos outlive the call; the cache is null or the
        // device's live cache, which Vulkan synchronises internally.
        let created = unsafe { raw.create_compute_pipelines(device.pipeline_cache, &[info], None) };
        // SAFETY: a pipeline, once created, no longer needs its module.
        unsafe { raw.destroy_shader_module(module, None) };
        this.pipeline = created
            .map_err(|(_, result)| Error::Vulkan {
                call: "vkCreateComputePipelines",
                result,
            })?
            .into_iter()
            .next()
            .ok_or(Error::Vulkan {
                call: "vkCreateComputePipelines",
                result: vk::Result::ERROR_UNKNOWN,
            })?;
        Ok(this)
    }
}

impl Drop for ComputePipeline {
    fn drop(&mut self) {
        if !self.device.may_destroy() {
            return;
        }
        // SAFETY: `vk::run` returns only after its submission ended, so no work uses
        // the pipeline; destroying null handles (a failed `new`) is a no-op.
        unsafe {
            self.device.raw.destroy_pipeline(self.pipeline, None);
            self.device.raw.destroy_pipeline_layout(self.layout, None);
            self.device
                .raw
                .destroy_descriptor_set_layout(self.set_layout, None);
        }
    }
}
