//! The renderer's side of the handshake, as a renderer would write it with ash: its own
//! instance under the validation layer (synchronisation validation on), a messenger
//! that collects every message, a device created with what illum asks for, and the
//! buffers, command buffers and fences of a frame loop. Shared by
//! `examples/deferred.rs` and `tests/engine.rs`.
#![allow(dead_code)]

pub mod deferred;
pub mod images;
pub mod raster;

use std::ffi::{c_void, CStr};
use std::sync::{Arc, Mutex};

use illum::ash::{self, vk};
use illum::gpu::engine::{requirements, RawHandles};

const VALIDATION_LAYER: &CStr = c"VK_LAYER_KHRONOS_validation";

/// Every message the layer reported.
pub type Messages = Arc<Mutex<Vec<String>>>;

unsafe extern "system" fn collect(
    severity: vk::DebugUtilsMessageSeverityFlagsEXT,
    _types: vk::DebugUtilsMessageTypeFlagsEXT,
    data: *const vk::DebugUtilsMessengerCallbackDataEXT<'_>,
    user: *mut c_void,
) -> vk::Bool32 {
    // SAFETY: the layer passes valid data for the call; `user` is the `Messages` the
    // app keeps alive until after the messenger is destroyed.
    let (data, messages) = unsafe { (&*data, &*(user as *const Mutex<Vec<String>>)) };
    // SAFETY: null-terminated for the duration of the call.
    let text = unsafe { data.message_as_c_str() }
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_default();
    messages
        .lock()
        .unwrap()
        .push(format!("[{severity:?}] {text}"));
    vk::FALSE
}

/// A host-visible, coherent buffer, mapped.
pub struct HostBuffer {
    pub buffer: vk::Buffer,
    pub memory: vk::DeviceMemory,
    pub mapped: *mut u8,
    pub size: u64,
}

impl HostBuffer {
    pub fn floats_mut(&mut self) -> &mut [f32] {
        // SAFETY: `mapped` is `size` bytes of mapped memory, 4-byte aligned, owned here.
        unsafe { std::slice::from_raw_parts_mut(self.mapped as *mut f32, self.size as usize / 4) }
    }
    pub fn floats(&self) -> &[f32] {
        // SAFETY: as above.
        unsafe { std::slice::from_raw_parts(self.mapped as *const f32, self.size as usize / 4) }
    }
    pub fn gpu(&self) -> illum::gpu::GpuBuffer {
        illum::gpu::GpuBuffer {
            buffer: self.buffer,
            size: self.size,
        }
    }
}

/// The renderer's instance and device.
pub struct App {
    pub entry: ash::Entry,
    pub instance: ash::Instance,
    debug: ash::ext::debug_utils::Instance,
    messenger: vk::DebugUtilsMessengerEXT,
    pub messages: Messages,
    pub physical: vk::PhysicalDevice,
    pub device: ash::Device,
    pub family: u32,
    pub queue: vk::Queue,
    memory: vk::PhysicalDeviceMemoryProperties,
    /// Whether synchronisation validation is on.
    pub sync_validation: bool,
}

impl App {
    /// An instance under the validation layer with synchronisation validation (unless
    /// `ILLUM_SYNC_VALIDATION=0`), and a
    /// device on the first physical device with a graphics + compute queue (lavapipe
    /// when `ILLUM_TEST_DEVICE=lavapipe` or when it is the only one).
    pub fn new() -> App {
        // SAFETY: loading the system's Vulkan loader.
        let entry = unsafe { ash::Entry::load() }.expect("the Vulkan loader");
        let req = requirements();
        let messages: Messages = Arc::default();
        // SAFETY: plain query.
        let layer_exts =
            unsafe { entry.enumerate_instance_extension_properties(Some(VALIDATION_LAYER)) }
                .expect("the validation layer is installed");
        let has = |name: &CStr| {
            layer_exts
                .iter()
                .any(|e| e.extension_name_as_c_str() == Ok(name))
        };
        // `ILLUM_SYNC_VALIDATION=0` leaves it off, for timings comparable with a
        // `Gpu` under the plain layer; the report then says so and does not pass.
        let wanted = std::env::var("ILLUM_SYNC_VALIDATION").as_deref() != Ok("0");
        let sync_validation = wanted && has(ash::ext::validation_features::NAME);
        let mut extensions = vec![ash::ext::debug_utils::NAME.as_ptr()];
        if sync_validation {
            extensions.push(ash::ext::validation_features::NAME.as_ptr());
        }
        let layers = [VALIDATION_LAYER.as_ptr()];
        let app = vk::ApplicationInfo::default()
            .application_name(c"deferred")
            .api_version(req.api_version.max(vk::API_VERSION_1_1));
        let enables = [vk::ValidationFeatureEnableEXT::SYNCHRONIZATION_VALIDATION];
        let mut features =
            vk::ValidationFeaturesEXT::default().enabled_validation_features(&enables);
        let mut messenger_info = vk::DebugUtilsMessengerCreateInfoEXT::default()
            .message_severity(
                vk::DebugUtilsMessageSeverityFlagsEXT::WARNING
                    | vk::DebugUtilsMessageSeverityFlagsEXT::ERROR,
            )
            .message_type(
                vk::DebugUtilsMessageTypeFlagsEXT::VALIDATION
                    | vk::DebugUtilsMessageTypeFlagsEXT::PERFORMANCE,
            )
            .pfn_user_callback(Some(collect))
            .user_data(Arc::as_ptr(&messages) as *mut c_void);
        let mut info = vk::InstanceCreateInfo::default()
            .application_info(&app)
            .enabled_layer_names(&layers)
            .enabled_extension_names(&extensions)
            .push_next(&mut messenger_info);
        if sync_validation {
            info = info.push_next(&mut features);
        }
        // SAFETY: the create info and its chain outlive the call.
        let instance = unsafe { entry.create_instance(&info, None) }.expect("vkCreateInstance");
        let debug = ash::ext::debug_utils::Instance::new(&entry, &instance);
        // SAFETY: `messages` outlives the messenger (destroyed in Drop first).
        let messenger = unsafe { debug.create_debug_utils_messenger(&messenger_info, None) }
            .expect("messenger");
        let (physical, family) = pick(&instance);
        let priorities = [1.0];
        let queue_info = [vk::DeviceQueueCreateInfo::default()
            .queue_family_index(family)
            .queue_priorities(&priorities)];
        let ext_names: Vec<_> = req.device_extensions.iter().map(|e| e.as_ptr()).collect();
        let device_info = vk::DeviceCreateInfo::default()
            .queue_create_infos(&queue_info)
            .enabled_extension_names(&ext_names)
            .enabled_features(&req.features);
        // SAFETY: the physical device is the instance's; the infos outlive the call.
        let device = unsafe { instance.create_device(physical, &device_info, None) }
            .expect("vkCreateDevice");
        // SAFETY: queue 0 of `family` was created above.
        let queue = unsafe { device.get_device_queue(family, 0) };
        // SAFETY: plain query.
        let memory = unsafe { instance.get_physical_device_memory_properties(physical) };
        App {
            entry,
            instance,
            debug,
            messenger,
            messages,
            physical,
            device,
            family,
            queue,
            memory,
            sync_validation,
        }
    }

    /// The handles illum is given (it destroys none of them).
    pub fn handles(&self) -> RawHandles {
        RawHandles {
            entry: self.entry.clone(),
            instance: self.instance.clone(),
            instance_api_version: vk::API_VERSION_1_1,
            physical_device: self.physical,
            device: self.device.clone(),
            queue_family_index: self.family,
            queue_index: 0,
        }
    }

    pub fn take_messages(&self) -> Vec<String> {
        std::mem::take(&mut *self.messages.lock().unwrap())
    }

    /// A mapped buffer of `size` bytes.
    pub fn host_buffer(&self, size: u64, usage: vk::BufferUsageFlags) -> HostBuffer {
        let d = &self.device;
        let info = vk::BufferCreateInfo::default().size(size).usage(usage);
        // SAFETY: valid create info.
        let buffer = unsafe { d.create_buffer(&info, None) }.unwrap();
        // SAFETY: live buffer.
        let req = unsafe { d.get_buffer_memory_requirements(buffer) };
        let wanted = vk::MemoryPropertyFlags::HOST_VISIBLE | vk::MemoryPropertyFlags::HOST_COHERENT;
        let type_index = self.memory_type(req.memory_type_bits, wanted);
        let alloc = vk::MemoryAllocateInfo::default()
            .allocation_size(req.size)
            .memory_type_index(type_index);
        // SAFETY: a memory type the buffer accepts.
        let memory = unsafe { d.allocate_memory(&alloc, None) }.unwrap();
        // SAFETY: fresh memory, large enough.
        unsafe { d.bind_buffer_memory(buffer, memory, 0) }.unwrap();
        // SAFETY: host-visible memory, mapped once.
        let mapped = unsafe { d.map_memory(memory, 0, vk::WHOLE_SIZE, vk::MemoryMapFlags::empty()) }
            .unwrap() as *mut u8;
        HostBuffer {
            buffer,
            memory,
            mapped,
            size,
        }
    }

    pub fn memory_type(&self, allowed: u32, flags: vk::MemoryPropertyFlags) -> u32 {
        (0..self.memory.memory_type_count)
            .find(|&i| {
                allowed & (1 << i) != 0
                    && self.memory.memory_types[i as usize]
                        .property_flags
                        .contains(flags)
            })
            .expect("a memory type")
    }

    pub fn destroy_buffer(&self, b: HostBuffer) {
        // SAFETY: the caller waited for every use of the buffer.
        unsafe {
            self.device.destroy_buffer(b.buffer, None);
            self.device.free_memory(b.memory, None);
        }
    }
}

/// The device `ILLUM_TEST_DEVICE` names by substring (default: the first with a
/// graphics + compute queue).
fn pick(instance: &ash::Instance) -> (vk::PhysicalDevice, u32) {
    let wanted = std::env::var("ILLUM_TEST_DEVICE")
        .unwrap_or_default()
        .to_lowercase();
    let wanted = if wanted == "lavapipe" {
        "llvmpipe".to_string()
    } else {
        wanted
    };
    // SAFETY: plain queries on a live instance.
    let physicals = unsafe { instance.enumerate_physical_devices() }.unwrap();
    for p in physicals {
        // SAFETY: as above.
        let props = unsafe { instance.get_physical_device_properties(p) };
        let name = props
            .device_name_as_c_str()
            .map(|s| s.to_string_lossy().to_lowercase())
            .unwrap_or_default();
        if !wanted.is_empty() && wanted != "auto" && !name.contains(&wanted) {
            continue;
        }
        // SAFETY: as above.
        let families = unsafe { instance.get_physical_device_queue_family_properties(p) };
        let flags = vk::QueueFlags::GRAPHICS | vk::QueueFlags::COMPUTE;
        if let Some(f) = families.iter().position(|f| f.queue_flags.contains(flags)) {
            return (p, f as u32);
        }
    }
    panic!("no Vulkan device with a graphics + compute queue matches `{wanted}`")
}

impl Drop for App {
    fn drop(&mut self) {
        // SAFETY: every object of the device was destroyed by its owner (illum's
        // engine was dropped before the app), and no work is pending.
        unsafe {
            let _ = self.device.device_wait_idle();
            self.device.destroy_device(None);
            self.debug
                .destroy_debug_utils_messenger(self.messenger, None);
            self.instance.destroy_instance(None);
        }
    }
}

/// One frame slot's command buffer and fence.
pub struct FrameSync {
    pub pool: vk::CommandPool,
    pub cb: vk::CommandBuffer,
    pub fence: vk::Fence,
}

impl App {
    pub fn frame_sync(&self) -> FrameSync {
        let d = &self.device;
        let pool_info = vk::CommandPoolCreateInfo::default()
            .flags(vk::CommandPoolCreateFlags::RESET_COMMAND_BUFFER)
            .queue_family_index(self.family);
        // SAFETY: valid create infos; the objects are destroyed in `destroy_sync`.
        unsafe {
            let pool = d.create_command_pool(&pool_info, None).unwrap();
            let cb = d
                .allocate_command_buffers(
                    &vk::CommandBufferAllocateInfo::default()
                        .command_pool(pool)
                        .command_buffer_count(1),
                )
                .unwrap()[0];
            let fence = d
                .create_fence(
                    &vk::FenceCreateInfo::default().flags(vk::FenceCreateFlags::SIGNALED),
                    None,
                )
                .unwrap();
            FrameSync { pool, cb, fence }
        }
    }

    /// Waits for the slot's last submission, then begins its command buffer again.
    pub fn begin(&self, s: &FrameSync) {
        let d = &self.device;
        // SAFETY: the fence and the command buffer are the slot's; once the fence
        // signalled nothing uses the command buffer.
        unsafe {
            d.wait_for_fences(&[s.fence], true, u64::MAX).unwrap();
            d.reset_fences(&[s.fence]).unwrap();
            d.reset_command_buffer(s.cb, vk::CommandBufferResetFlags::empty())
                .unwrap();
            d.begin_command_buffer(
                s.cb,
                &vk::CommandBufferBeginInfo::default()
                    .flags(vk::CommandBufferUsageFlags::ONE_TIME_SUBMIT),
            )
            .unwrap();
        }
    }

    /// Ends and submits the slot's command buffer, signalling its fence.
    pub fn submit(&self, s: &FrameSync) {
        let d = &self.device;
        let cbs = [s.cb];
        // SAFETY: the command buffer is recording; one thread uses the queue.
        unsafe {
            d.end_command_buffer(s.cb).unwrap();
            d.queue_submit(
                self.queue,
                &[vk::SubmitInfo::default().command_buffers(&cbs)],
                s.fence,
            )
            .unwrap();
        }
    }

    pub fn destroy_sync(&self, s: FrameSync) {
        // SAFETY: the caller waited for the slot's fence.
        unsafe {
            self.device
                .wait_for_fences(&[s.fence], true, u64::MAX)
                .unwrap();
            self.device.destroy_fence(s.fence, None);
            self.device.destroy_command_pool(s.pool, None);
        }
    }

    /// The contract's "after" for an output the host reads: the compute shader wrote
    /// it, and the host reads it after the frame's fence.
    pub fn output_to_host(&self, cb: vk::CommandBuffer) {
        self.barrier(
            cb,
            (
                vk::PipelineStageFlags::COMPUTE_SHADER,
                vk::AccessFlags::SHADER_WRITE,
            ),
            (vk::PipelineStageFlags::HOST, vk::AccessFlags::HOST_READ),
        );
    }

    /// A global barrier from `src` to `dst`.
    pub fn barrier(
        &self,
        cb: vk::CommandBuffer,
        src: (vk::PipelineStageFlags, vk::AccessFlags),
        dst: (vk::PipelineStageFlags, vk::AccessFlags),
    ) {
        let b = vk::MemoryBarrier::default()
            .src_access_mask(src.1)
            .dst_access_mask(dst.1);
        // SAFETY: `cb` is recording.
        unsafe {
            self.device.cmd_pipeline_barrier(
                cb,
                src.0,
                dst.0,
                vk::DependencyFlags::empty(),
                &[b],
                &[],
                &[],
            )
        };
    }
}
