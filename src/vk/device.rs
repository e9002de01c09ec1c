//! Device choice and the logical device with its compute queue.

use std::fmt;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex};

use ash::vk;
use serde::Serialize;

use super::instance::{version_string, Instance};
use crate::error::{Error, Result};

/// The kind of a physical device, as Vulkan reports it.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum DeviceType {
    DiscreteGpu,
    IntegratedGpu,
    VirtualGpu,
    Cpu,
    Other,
}

impl DeviceType {
    fn from_vk(t: vk::PhysicalDeviceType) -> DeviceType {
        match t {
            vk::PhysicalDeviceType::DISCRETE_GPU => DeviceType::DiscreteGpu,
            vk::PhysicalDeviceType::INTEGRATED_GPU => DeviceType::IntegratedGpu,
            vk::PhysicalDeviceType::VIRTUAL_GPU => DeviceType::VirtualGpu,
            vk::PhysicalDeviceType::CPU => DeviceType::Cpu,
            _ => DeviceType::Other,
        }
    }

    /// `auto` prefers real GPUs, then anything else, then a CPU device (lavapipe).
    fn preference(self) -> u8 {
        match self {
            DeviceType::DiscreteGpu => 0,
            DeviceType::IntegratedGpu => 1,
            DeviceType::VirtualGpu => 2,
            DeviceType::Other => 3,
            DeviceType::Cpu => 4,
        }
    }
}

impl fmt::Display for DeviceType {
    fn fmt(&self, f: &mut fmt::Formatter) -> fmt::Result {
        f.write_str(match self {
            DeviceType::DiscreteGpu => "discrete GPU",
            DeviceType::IntegratedGpu => "integrated GPU",
            DeviceType::VirtualGpu => "virtual GPU",
            DeviceType::Cpu => "CPU",
            DeviceType::Other => "other",
        })
    }
}

/// What `illum devices` lists.
#[derive(Clone, Debug, Serialize)]
pub struct DeviceInfo {
    pub index: usize,
    pub name: String,
    pub device_type: DeviceType,
    pub driver: String,
    pub api_version: String,
    /// Whether a queue family supports compute (illum can run on it).
    pub compute: bool,
    /// `deviceUUID` (core in Vulkan 1.1), `8-4-4-4-12` hex; for NVIDIA GPUs it is the
    /// UUID `nvidia-smi -L` and `CUDA_VISIBLE_DEVICES=GPU-…` use.
    pub uuid: Option<String>,
    /// The PCI address `dddd:bb:dd.f`, from `VK_EXT_pci_bus_info` where the device
    /// has it.
    pub pci: Option<String>,
}

impl DeviceInfo {
    /// Lavapipe, Mesa's Vulkan on the CPU.
    pub fn is_lavapipe(&self) -> bool {
        self.device_type == DeviceType::Cpu || self.name.contains("llvmpipe")
    }
}

impl fmt::Display for DeviceInfo {
    fn fmt(&self, f: &mut fmt::Formatter) -> fmt::Result {
        write!(
            f,
            "{}: {} ({}, driver {}, Vulkan {}",
            self.index, self.name, self.device_type, self.driver, self.api_version
        )?;
        if let Some(u) = &self.uuid {
            write!(f, ", uuid {u}")?;
        }
        if let Some(p) = &self.pci {
            write!(f, ", pci {p}")?;
        }
        f.write_str(")")
    }
}

/// The storage texel buffers the host path binds: its eight per-pixel channels.
pub const STORAGE_TEXEL_BINDINGS: u32 = 8;

/// The limits illum plans its passes by.
#[derive(Clone, Copy, Debug)]
pub struct DeviceLimits {
    pub max_workgroup_count_x: u32,
    pub max_storage_buffer_range: u64,
    pub min_storage_buffer_offset_alignment: u64,
    pub max_uniform_buffer_range: u64,
    pub min_uniform_buffer_offset_alignment: u64,
    pub max_push_constants_size: u32,
    /// Invocations per subgroup (0 before Vulkan 1.1).
    pub subgroup_size: u32,
    /// Compute shaders may use subgroupAll and subgroupShuffle (basic, vote and
    /// shuffle operations).
    pub subgroup_shuffle: bool,
    pub max_texel_buffer_elements: u64,
    pub min_texel_buffer_offset_alignment: u64,
    /// Both [`super::TexelFormat`]s may be read as storage texel buffers (Vulkan
    /// requires that of every device; checked all the same), and a compute shader may
    /// bind [`STORAGE_TEXEL_BINDINGS`] of them (they count as storage images, of which
    /// Vulkan promises only 4).
    pub storage_texel_buffers: bool,
}

pub(super) struct Candidate {
    pub(super) physical: vk::PhysicalDevice,
    pub(super) info: DeviceInfo,
    pub(super) limits: DeviceLimits,
    pub(super) compute_family: Option<u32>,
}

pub(super) fn candidates(instance: &Instance) -> Result<Vec<Candidate>> {
    // SAFETY: plain queries on a live instance; the returned handles are owned by it.
    let physicals = unsafe { instance.raw.enumerate_physical_devices() }
        .map_err(Error::vk("vkEnumeratePhysicalDevices"))?;
    let mut out = Vec::new();
    for (index, physical) in physicals.into_iter().enumerate() {
        // SAFETY: `physical` was just enumerated from this instance.
        let props = unsafe { instance.raw.get_physical_device_properties(physical) };
        let name = props
            .device_name_as_c_str()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_else(|_| "(unnamed)".into());
        let mut driver = format!("version {:#x}", props.driver_version);
        if props.api_version >= vk::API_VERSION_1_2 && instance.api_version >= vk::API_VERSION_1_2 {
            let mut driver_props = vk::PhysicalDeviceDriverProperties::default();
            let mut props2 = vk::PhysicalDeviceProperties2::default().push_next(&mut driver_props);
            // SAFETY: both device and instance support Vulkan 1.2, where the driver
            // properties struct is core; the chain lives for the call.
            unsafe {
                instance
                    .raw
                    .get_physical_device_properties2(physical, &mut props2)
            };
            let text = |r: std::result::Result<&std::ffi::CStr, _>| {
                r.map(|s: &std::ffi::CStr| s.to_string_lossy().into_owned())
                    .unwrap_or_default()
            };
            let d_name = text(driver_props.driver_name_as_c_str());
            let d_info = text(driver_props.driver_info_as_c_str());
            driver = if d_info.is_empty() {
                d_name
            } else {
                format!("{d_name} {d_info}")
            };
        }
        let extended = extended_properties(instance, physical, props.api_version);
        // SAFETY: as above.
        let families = unsafe {
            instance
                .raw
                .get_physical_device_queue_family_properties(physical)
        };
        let compute_family = families
            .iter()
            .position(|f| f.queue_flags.contains(vk::QueueFlags::COMPUTE))
            .map(|i| i as u32);
        let l = &props.limits;
        out.push(Candidate {
            physical,
            info: DeviceInfo {
                index,
                name,
                device_type: DeviceType::from_vk(props.device_type),
                driver,
                api_version: version_string(props.api_version),
                compute: compute_family.is_some(),
                uuid: extended.uuid,
                pci: extended.pci,
            },
            limits: DeviceLimits {
                max_workgroup_count_x: l.max_compute_work_group_count[0],
                max_storage_buffer_range: l.max_storage_buffer_range as u64,
                min_storage_buffer_offset_alignment: l.min_storage_buffer_offset_alignment.max(1),
                max_uniform_buffer_range: l.max_uniform_buffer_range as u64,
                min_uniform_buffer_offset_alignment: l.min_uniform_buffer_offset_alignment.max(1),
                max_push_constants_size: l.max_push_constants_size,
                subgroup_size: extended.subgroup_size,
                subgroup_shuffle: extended.subgroup_shuffle,
                max_texel_buffer_elements: l.max_texel_buffer_elements as u64,
                min_texel_buffer_offset_alignment: l.min_texel_buffer_offset_alignment.max(1),
                storage_texel_buffers: l.max_per_stage_descriptor_storage_images
                    >= STORAGE_TEXEL_BINDINGS
                    && l.max_descriptor_set_storage_images >= STORAGE_TEXEL_BINDINGS
                    && super::texel::TexelFormat::ALL.into_iter().all(|f| {
                        // SAFETY: a plain query on a device just enumerated from this
                        // instance.
                        let props = unsafe {
                            instance
                                .raw
                                .get_physical_device_format_properties(physical, f.vk())
                        };
                        props
                            .buffer_features
                            .contains(vk::FormatFeatureFlags::STORAGE_TEXEL_BUFFER)
                    }),
            },
            compute_family,
        });
    }
    Ok(out)
}

/// What `vkGetPhysicalDeviceProperties2` adds to the Vulkan 1.0 properties.
struct Extended {
    subgroup_size: u32,
    subgroup_shuffle: bool,
    uuid: Option<String>,
    pci: Option<String>,
}

fn extended_properties(
    instance: &Instance,
    physical: vk::PhysicalDevice,
    api_version: u32,
) -> Extended {
    let mut subgroup = vk::PhysicalDeviceSubgroupProperties::default();
    let mut id = vk::PhysicalDeviceIDProperties::default();
    let mut pci = vk::PhysicalDevicePCIBusInfoPropertiesEXT::default();
    let v1_1 = api_version >= vk::API_VERSION_1_1;
    let has_pci = v1_1 && has_extension(instance, physical, c"VK_EXT_pci_bus_info");
    if v1_1 {
        let mut props2 = vk::PhysicalDeviceProperties2::default()
            .push_next(&mut subgroup)
            .push_next(&mut id);
        if has_pci {
            props2 = props2.push_next(&mut pci);
        }
        // SAFETY: device and instance support Vulkan 1.1, where the subgroup and ID
        // properties are core; PCI is chained only with its extension; the chain
        // lives for the call.
        unsafe {
            instance
                .raw
                .get_physical_device_properties2(physical, &mut props2)
        };
    }
    Extended {
        subgroup_size: subgroup.subgroup_size,
        subgroup_shuffle: subgroup
            .supported_stages
            .contains(vk::ShaderStageFlags::COMPUTE)
            && subgroup.supported_operations.contains(
                vk::SubgroupFeatureFlags::BASIC
                    | vk::SubgroupFeatureFlags::VOTE
                    | vk::SubgroupFeatureFlags::SHUFFLE,
            ),
        uuid: v1_1.then(|| super::assign::format_uuid(&id.device_uuid)),
        pci: has_pci.then(|| {
            super::assign::PciAddress {
                domain: pci.pci_domain,
                bus: pci.pci_bus,
                device: pci.pci_device,
                function: pci.pci_function,
            }
            .to_string()
        }),
    }
}

fn has_extension(instance: &Instance, physical: vk::PhysicalDevice, name: &std::ffi::CStr) -> bool {
    // SAFETY: plain query on a device enumerated from this instance.
    let extensions = unsafe { instance.raw.enumerate_device_extension_properties(physical) };
    extensions.is_ok_and(|list| {
        list.iter()
            .any(|e| e.extension_name_as_c_str().is_ok_and(|n| n == name))
    })
}

/// Lists the devices the loader sees.
pub fn list(instance: &Instance) -> Result<Vec<DeviceInfo>> {
    Ok(candidates(instance)?.into_iter().map(|c| c.info).collect())
}

fn found_list(cands: &[Candidate]) -> String {
    if cands.is_empty() {
        return "none".into();
    }
    cands
        .iter()
        .map(|c| c.info.to_string())
        .collect::<Vec<_>>()
        .join("; ")
}

/// Picks a device: `auto`, `lavapipe`, an index, `uuid:…`, `pci:…`, or a name
/// substring (case-insensitive). `auto` follows a scheduler's assignment
/// ([`super::assign`]) when the environment holds one.
fn choose(mut cands: Vec<Candidate>, wanted: &str) -> Result<Candidate> {
    if cands.is_empty() {
        return Err(Error::NoDevice);
    }
    let not_found = |cands: &[Candidate]| Error::DeviceNotFound {
        wanted: wanted.to_string(),
        found: found_list(cands),
    };
    let usable = |c: &Candidate| c.compute_family.is_some();
    let infos: Vec<DeviceInfo> = cands.iter().map(|c| c.info.clone()).collect();
    let w = wanted.trim().to_lowercase();
    let assigned = super::assign::assignment().filter(|_| w == "auto" || w.is_empty());
    let identity = super::assign::by_identity(&infos, &w);
    let pick = if let Some(a) = assigned {
        match super::assign::resolve(&a, &infos) {
            Ok(i) => Some(i),
            Err(message) => {
                return Err(Error::AssignedDeviceMissing {
                    message,
                    found: found_list(&cands),
                })
            }
        }
    } else if let Some(found) = identity {
        found.ok().filter(|&i| cands.get(i).is_some_and(usable))
    } else {
        match w.as_str() {
            "auto" | "" => cands
                .iter()
                .enumerate()
                .filter(|(_, c)| usable(c))
                .min_by_key(|(_, c)| c.info.device_type.preference())
                .map(|(i, _)| i),
            "lavapipe" | "llvmpipe" | "cpu" => {
                cands.iter().position(|c| usable(c) && c.info.is_lavapipe())
            }
            _ => match w.parse::<usize>() {
                Ok(i) => (i < cands.len() && usable(&cands[i])).then_some(i),
                Err(_) => cands
                    .iter()
                    .position(|c| usable(c) && c.info.name.to_lowercase().contains(&w)),
            },
        }
    };
    match pick {
        Some(i) if i < cands.len() => Ok(cands.swap_remove(i)),
        _ => Err(not_found(&cands)),
    }
}

/// A logical device with one compute queue.
pub struct Device {
    pub(super) raw: ash::Device,
    pub(super) queue: Mutex<vk::Queue>,
    pub(super) queue_family: u32,
    pub(super) memory: vk::PhysicalDeviceMemoryProperties,
    info: DeviceInfo,
    limits: DeviceLimits,
    /// Set for good when submitted work may still run and no wait could end it (see
    /// [`Device::settle`]).
    unsettled: AtomicBool,
    /// Who destroys `raw`, and what runs once illum is done with it (`raw.rs`).
    pub(super) ownership: super::raw::Ownership,
    /// Device-memory allocations illum made on this device, ever (a frame loop can
    /// check that it allocates nothing once warm).
    pub(super) allocations: AtomicU64,
    /// The pipeline cache every pipeline of this device is created with (null: none).
    /// illum's own object, destroyed with the device wrapper (`cache.rs`).
    pub(super) pipeline_cache: vk::PipelineCache,
    instance: Arc<Instance>,
}

impl Device {
    /// Opens the device `wanted` names (see `--device`).
    pub fn new(instance: Arc<Instance>, wanted: &str) -> Result<Arc<Device>> {
        let chosen = choose(candidates(&instance)?, wanted)?;
        // choose() only returns devices with a compute queue.
        let queue_family = chosen.compute_family.ok_or(Error::NoDevice)?;
        let priorities = [1.0f32];
        let queue_info = vk::DeviceQueueCreateInfo::default()
            .queue_family_index(queue_family)
            .queue_priorities(&priorities);
        let create_info =
            vk::DeviceCreateInfo::default().queue_create_infos(std::slice::from_ref(&queue_info));
        // SAFETY: the physical device belongs to this instance; the create info and
        // its arrays outlive the call.
        let raw = unsafe {
            instance
                .raw
                .create_device(chosen.physical, &create_info, None)
        }
        .map_err(Error::vk("vkCreateDevice"))?;
        // SAFETY: queue 0 of the family was requested above.
        let queue = unsafe { raw.get_device_queue(queue_family, 0) };
        Ok(Device::assemble(
            raw,
            queue,
            queue_family,
            chosen,
            super::raw::Ownership::default_owned(),
            vk::PipelineCache::null(),
            instance,
        ))
    }

    /// The wrapper over a live device and its queue, for `new` and `raw.rs`.
    pub(super) fn assemble(
        raw: ash::Device,
        queue: vk::Queue,
        queue_family: u32,
        chosen: Candidate,
        ownership: super::raw::Ownership,
        pipeline_cache: vk::PipelineCache,
        instance: Arc<Instance>,
    ) -> Arc<Device> {
        // SAFETY: plain query on a physical device of this instance.
        let memory = unsafe {
            instance
                .raw
                .get_physical_device_memory_properties(chosen.physical)
        };
        Arc::new(Device {
            raw,
            queue: Mutex::new(queue),
            queue_family,
            memory,
            info: chosen.info,
            limits: chosen.limits,
            unsettled: AtomicBool::new(false),
            ownership,
            allocations: AtomicU64::new(0),
            pipeline_cache,
            instance,
        })
    }

    /// The one wait for a submission whose fence cannot be trusted (its wait failed, or
    /// the submit itself did): blocks until nothing submitted to the queue can still
    /// run, so that what that work uses may be destroyed. `vkQueueWaitIdle` first,
    /// `vkDeviceWaitIdle` as the last resort. A lost device counts as idle: waits on it
    /// return in finite time and it executes nothing more.
    ///
    /// Returns false when neither wait succeeded. The device is then unsettled for good
    /// and [`Device::may_destroy`] says no from then on: leaking is sound, destroying
    /// under pending work is not.
    pub(super) fn settle(&self) -> bool {
        let idle = |r: ash::prelude::VkResult<()>| {
            matches!(r, Ok(()) | Err(vk::Result::ERROR_DEVICE_LOST))
        };
        let queue = self.queue.lock().unwrap_or_else(|p| p.into_inner());
        // SAFETY: the queue is this device's, and holding its lock is the external
        // synchronisation vkQueueWaitIdle needs.
        let settled = idle(unsafe { self.raw.queue_wait_idle(*queue) }) || {
            // SAFETY: vkDeviceWaitIdle needs every queue of the device externally
            // synchronised; the device has one queue, and its lock is held.
            idle(unsafe { self.raw.device_wait_idle() })
        };
        drop(queue);
        if !settled {
            self.unsettled.store(true, Ordering::SeqCst);
        }
        settled
    }

    /// Whether objects of this device may be destroyed: false once [`Device::settle`]
    /// failed, since the GPU may still use any of them.
    pub(super) fn may_destroy(&self) -> bool {
        !self.unsettled.load(Ordering::SeqCst)
    }

    pub fn info(&self) -> &DeviceInfo {
        &self.info
    }
    pub fn limits(&self) -> &DeviceLimits {
        &self.limits
    }
    pub fn instance(&self) -> &Arc<Instance> {
        &self.instance
    }
    /// Device-memory allocations illum has made on this device so far.
    pub fn allocations(&self) -> u64 {
        self.allocations.load(Ordering::SeqCst)
    }
}

impl Drop for Device {
    fn drop(&mut self) {
        if !self.may_destroy() {
            // Its objects were leaked, so the device and the instance must outlive the
            // process: vkDestroyDevice and vkDestroyInstance need their children gone.
            std::mem::forget(self.instance.clone());
            return;
        }
        super::cache::destroy(self);
        if !self.ownership.destroys_device() {
            self.ownership.run_drop_callback();
            return;
        }
        // Every submission ended before its `vk::run` returned, so this returns at once;
        // it is the gate the specification recommends before vkDestroyDevice. Its
        // result is not needed: a failure here leaves no work of ours pending.
        // SAFETY: `&mut self` means no other thread holds the queue.
        let _ = unsafe { self.raw.device_wait_idle() };
        // SAFETY: every object made from this device holds an Arc<Device>, so none is
        // alive, and no submitted work runs any more (above).
        unsafe { self.raw.destroy_device(None) };
        self.ownership.run_drop_callback();
    }
}

/// Lists devices on a fresh instance without validation.
pub fn list_devices() -> Result<Vec<DeviceInfo>> {
    let instance = Instance::new(super::Validation::Off)?;
    list(&instance)
}
