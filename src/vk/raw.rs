//! A caller's Vulkan objects: a device (and its instance) illum did not create, what
//! illum needs of one, and the caller's buffers it binds.
//!
//! Who destroys what is decided once, by [`Ownership`]: by default illum destroys only
//! the objects it created on the caller's device (pipelines, its pipeline cache,
//! buffers, descriptor pools), and never the caller's `VkDevice` or `VkInstance`. The
//! wrappers keep their `Arc` chain (pipelines and buffers hold the [`Device`], the
//! device the [`Instance`]), so illum's objects are always gone before the device
//! wrapper is, and the drop callback, when given, runs last: that is when the caller
//! may destroy its device.

use std::ffi::CStr;
use std::sync::{Arc, Mutex};

use ash::vk;

use super::device::{candidates, Device};
use super::instance::Instance;
use crate::error::{Error, Result};

/// Which of the caller's handles illum destroys, and what runs when it is done.
pub struct Ownership {
    destroy_device: bool,
    on_drop: Mutex<Option<Box<dyn FnOnce() + Send>>>,
}

impl Ownership {
    /// illum created the device itself.
    pub(super) fn default_owned() -> Ownership {
        Ownership {
            destroy_device: true,
            on_drop: Mutex::new(None),
        }
    }

    pub(super) fn destroys_device(&self) -> bool {
        self.destroy_device
    }

    /// Runs the drop callback, once.
    pub(super) fn run_drop_callback(&self) {
        let callback = self
            .on_drop
            .lock()
            .unwrap_or_else(|p| p.into_inner())
            .take();
        if let Some(f) = callback {
            f();
        }
    }
}

/// Which of the caller's handles illum destroys when it is done.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum Destroy {
    /// Neither: the caller destroys its device and instance, after illum's drop
    /// callback ran (or after it dropped every illum object of the device).
    #[default]
    Nothing,
    /// The `VkDevice`; the caller keeps the instance.
    Device,
    /// The `VkDevice`, then the `VkInstance`.
    DeviceAndInstance,
}

/// The caller's handles.
pub struct RawHandles {
    /// The loader the instance was created with.
    pub entry: ash::Entry,
    pub instance: ash::Instance,
    /// The Vulkan version the instance was created with (`VkApplicationInfo::apiVersion`).
    pub instance_api_version: u32,
    pub physical_device: vk::PhysicalDevice,
    pub device: ash::Device,
    /// A family with compute, and the index of a queue created in it.
    pub queue_family_index: u32,
    pub queue_index: u32,
}

/// What illum needs of a device, for a renderer that creates its own.
#[derive(Clone, Debug)]
#[non_exhaustive]
pub struct Requirements {
    /// The lowest Vulkan version of the instance and the device (SPIR-V 1.3).
    pub api_version: u32,
    /// The queue family illum records for must have these.
    pub queue_flags: vk::QueueFlags,
    /// Device extensions to enable: none.
    pub device_extensions: Vec<&'static CStr>,
    /// `VkPhysicalDeviceFeatures` to enable: none (illum uses no optional feature).
    pub features: vk::PhysicalDeviceFeatures,
    /// Limits the shader's one descriptor set needs.
    pub max_per_stage_descriptor_storage_buffers: u32,
    pub max_per_stage_descriptor_uniform_buffers: u32,
    /// Image inputs and the output image (the record path's image layouts).
    pub max_per_stage_descriptor_sampled_images: u32,
    pub max_per_stage_descriptor_storage_images: u32,
    pub max_bound_descriptor_sets: u32,
    /// Bytes of push constants (the shader's `Params`).
    pub max_push_constants_size: u32,
}

/// What illum needs of a device. Optional: subgroups of at least 8 invocations with
/// basic, vote and shuffle operations in compute shaders make many-light variants read
/// lights in groups (`shader::LightLoop`), with bit-identical images.
pub fn requirements() -> Requirements {
    // The most of each kind any input layout binds: every channel an image (sampled),
    // the output an image, and the decode uniform.
    let bindings = crate::shader::InputLayout::most_images().binding_kinds();
    let buffers = crate::gpu::bindings::BINDING_KINDS;
    let count = |k| bindings.iter().filter(|&&b| b == k).count() as u32;
    let buffer_count = |k| buffers.iter().filter(|&&b| b == k).count() as u32;
    Requirements {
        api_version: vk::API_VERSION_1_1,
        queue_flags: vk::QueueFlags::COMPUTE,
        device_extensions: Vec::new(),
        features: vk::PhysicalDeviceFeatures::default(),
        max_per_stage_descriptor_storage_buffers: buffer_count(super::BindingKind::Storage),
        max_per_stage_descriptor_uniform_buffers: count(super::BindingKind::Uniform),
        max_per_stage_descriptor_sampled_images: count(super::BindingKind::SampledImage),
        max_per_stage_descriptor_storage_images: count(super::BindingKind::StorageImage),
        max_bound_descriptor_sets: 1,
        max_push_constants_size: std::mem::size_of::<crate::kernel::layout::PackedParams>() as u32,
    }
}

fn unsupported(requirement: String) -> Error {
    Error::DeviceUnsupported { requirement }
}

/// Checks the physical device against [`requirements`].
fn check(instance: &ash::Instance, physical: vk::PhysicalDevice, family: u32) -> Result<()> {
    let r = requirements();
    // SAFETY: the caller promised `physical` is a device of this live instance.
    let props = unsafe { instance.get_physical_device_properties(physical) };
    if props.api_version < r.api_version {
        return Err(unsupported(format!(
            "Vulkan {} (the device has {})",
            super::version_string(r.api_version),
            super::version_string(props.api_version)
        )));
    }
    let l = &props.limits;
    for (name, needed, has) in [
        (
            "maxPerStageDescriptorStorageBuffers",
            r.max_per_stage_descriptor_storage_buffers,
            l.max_per_stage_descriptor_storage_buffers,
        ),
        (
            "maxPerStageDescriptorUniformBuffers",
            r.max_per_stage_descriptor_uniform_buffers,
            l.max_per_stage_descriptor_uniform_buffers,
        ),
        (
            "maxPerStageDescriptorSampledImages",
            r.max_per_stage_descriptor_sampled_images,
            l.max_per_stage_descriptor_sampled_images,
        ),
        (
            "maxPerStageDescriptorStorageImages",
            r.max_per_stage_descriptor_storage_images,
            l.max_per_stage_descriptor_storage_images,
        ),
        (
            "maxBoundDescriptorSets",
            r.max_bound_descriptor_sets,
            l.max_bound_descriptor_sets,
        ),
        (
            "maxPushConstantsSize",
            r.max_push_constants_size,
            l.max_push_constants_size,
        ),
    ] {
        if has < needed {
            return Err(unsupported(format!(
                "{name} ≥ {needed} (the device has {has})"
            )));
        }
    }
    // SAFETY: as above.
    let families = unsafe { instance.get_physical_device_queue_family_properties(physical) };
    match families.get(family as usize) {
        Some(f) if f.queue_flags.contains(r.queue_flags) => Ok(()),
        _ => Err(unsupported(format!(
            "queue family {family} with compute (the device has {} families)",
            families.len()
        ))),
    }
}

/// Wraps the caller's device. `pipeline_cache` seeds illum's pipeline cache (empty or
/// unrecognised bytes start an empty one); `on_drop` runs once illum has destroyed
/// everything it made on the device (and the device, when `destroy` says so). On an
/// error illum has taken nothing over: the caller still owns every handle.
///
/// # Safety
/// - Every handle in `handles` is live and they belong together: the physical device
///   is the instance's, the device was created from it, with the queue
///   `queue_index` of family `queue_family_index`, and `instance_api_version` is the
///   version the instance was created with.
/// - The device was created with everything [`requirements`] lists.
/// - The handles outlive the returned device wrapper: the caller destroys the device
///   only after `on_drop` ran or the wrapper and every object made from it were dropped,
///   unless `destroy` hands it to illum; then the caller destroys it never.
/// - While illum submits (its host path, or a wrapper's drop), no other thread uses
///   the queue: Vulkan requires external synchronisation of a queue.
pub unsafe fn device_from_raw(
    handles: RawHandles,
    destroy: Destroy,
    pipeline_cache: &[u8],
    on_drop: Option<Box<dyn FnOnce() + Send>>,
) -> Result<Arc<Device>> {
    let RawHandles {
        entry,
        instance,
        instance_api_version,
        physical_device,
        device,
        queue_family_index,
        queue_index,
    } = handles;
    check(&instance, physical_device, queue_family_index)?;
    if instance_api_version < vk::API_VERSION_1_1 {
        return Err(unsupported("an instance created for Vulkan 1.1".into()));
    }
    // Every fallible step comes before illum takes anything over, so that on an error
    // the caller still owns every handle: a wrapper that destroys nothing to look the
    // device up with, then the cache, and only then the wrapper `destroy` asks for.
    let lookup = Instance::borrowed(entry.clone(), instance.clone(), instance_api_version, false);
    let chosen = candidates(&lookup)?
        .into_iter()
        .find(|c| c.physical == physical_device)
        .ok_or_else(|| unsupported("a physical device of the given instance".into()))?;
    drop(lookup);
    let cache = super::cache::create(&device, pipeline_cache)?;
    // SAFETY: the caller promised the queue exists (see # Safety).
    let queue = unsafe { device.get_device_queue(queue_family_index, queue_index) };
    let instance = Instance::borrowed(
        entry,
        instance,
        instance_api_version,
        destroy == Destroy::DeviceAndInstance,
    );
    let ownership = Ownership {
        destroy_device: destroy != Destroy::Nothing,
        on_drop: Mutex::new(on_drop),
    };
    Ok(Device::assemble(
        device,
        queue,
        queue_family_index,
        chosen,
        ownership,
        cache,
        instance,
    ))
}

/// A caller's buffer bound as one of illum's inputs or its output. illum never
/// destroys it, nor maps it.
pub struct ExternalBuffer {
    raw: vk::Buffer,
    size: u64,
    device: Arc<Device>,
}

impl ExternalBuffer {
    /// # Safety
    /// `raw` is a live buffer of `device`, created with `STORAGE_BUFFER` usage, of at
    /// least `size` bytes, bound to memory; it stays alive until the work that binds
    /// it completed.
    pub unsafe fn new(device: &Arc<Device>, raw: vk::Buffer, size: u64) -> ExternalBuffer {
        ExternalBuffer {
            raw,
            size,
            device: device.clone(),
        }
    }
}

impl super::pass::BufferHandle for ExternalBuffer {
    fn raw(&self) -> vk::Buffer {
        self.raw
    }
    fn size(&self) -> u64 {
        self.size
    }
    fn device(&self) -> &Arc<Device> {
        &self.device
    }
}
