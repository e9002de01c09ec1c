//! Buffers in host-visible, coherent memory, mapped for their whole life. Every buffer
//! may be bound as a storage or a uniform buffer, or read as a storage texel buffer
//! (its views are its own, `texel.rs`).

use std::sync::Arc;

use ash::vk;

use super::device::Device;
use super::texel::{TexelFormat, Views};
use crate::error::{Error, Result};

/// What the host does with a buffer: picks the memory type.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum MemoryUse {
    /// The host writes, the shader reads: prefer device-local.
    Upload,
    /// The shader writes, the host reads: prefer cached host memory.
    Readback,
}

/// A buffer, persistently mapped.
pub struct Buffer {
    raw: vk::Buffer,
    memory: vk::DeviceMemory,
    mapped: *mut u8,
    size: u64,
    views: Views,
    device: Arc<Device>,
}

// SAFETY: the mapping is plain memory owned by this Buffer; access goes through
// &self/&mut self, so Rust's aliasing rules hold for it like for a Vec.
unsafe impl Send for Buffer {}
// SAFETY: as above; shared references only read.
unsafe impl Sync for Buffer {}

impl super::pass::BufferHandle for Buffer {
    fn raw(&self) -> vk::Buffer {
        self.raw
    }
    fn size(&self) -> u64 {
        Buffer::size(self)
    }
    fn device(&self) -> &Arc<Device> {
        &self.device
    }
    fn texel_readable(&self) -> bool {
        true
    }
    fn texel_view(&self, format: TexelFormat, offset: u64) -> Option<Result<vk::BufferView>> {
        Some(
            self.views
                .get(&self.device, self.raw, self.size, format, offset),
        )
    }
}

impl Buffer {
    /// Creates a buffer of at least `size` bytes (never zero).
    pub fn new(device: &Arc<Device>, size: u64, usage: MemoryUse) -> Result<Buffer> {
        let size = size.max(16);
        let info = vk::BufferCreateInfo::default()
            .size(size)
            .usage(
                vk::BufferUsageFlags::STORAGE_BUFFER
                    | vk::BufferUsageFlags::UNIFORM_BUFFER
                    | vk::BufferUsageFlags::STORAGE_TEXEL_BUFFER,
            )
            .sharing_mode(vk::SharingMode::EXCLUSIVE);
        // SAFETY: valid create info; the buffer is destroyed in Drop or below.
        let raw = unsafe { device.raw.create_buffer(&info, None) }
            .map_err(Error::vk("vkCreateBuffer"))?;
        // SAFETY: `raw` is a live buffer of this device.
        let req = unsafe { device.raw.get_buffer_memory_requirements(raw) };
        let Some(type_index) = memory_type(device, req.memory_type_bits, usage) else {
            // SAFETY: the buffer has no memory bound and was never used.
            unsafe { device.raw.destroy_buffer(raw, None) };
            return Err(Error::NoMemoryType { bytes: size });
        };
        let alloc = vk::MemoryAllocateInfo::default()
            .allocation_size(req.size)
            .memory_type_index(type_index);
        let cleanup_buffer = |e| {
            // SAFETY: the buffer was never used.
            unsafe { device.raw.destroy_buffer(raw, None) };
            e
        };
        // SAFETY: valid allocate info for a memory type the buffer accepts.
        let memory = unsafe { device.raw.allocate_memory(&alloc, None) }
            .map_err(Error::vk("vkAllocateMemory"))
            .map_err(cleanup_buffer)?;
        device
            .allocations
            .fetch_add(1, std::sync::atomic::Ordering::SeqCst);
        let cleanup = |e| {
            // SAFETY: neither object was ever used.
            unsafe {
                device.raw.destroy_buffer(raw, None);
                device.raw.free_memory(memory, None);
            }
            e
        };
        // SAFETY: memory is fresh, large enough (req.size) and of an accepted type.
        unsafe { device.raw.bind_buffer_memory(raw, memory, 0) }
            .map_err(Error::vk("vkBindBufferMemory"))
            .map_err(cleanup)?;
        // SAFETY: the memory type is host-visible; mapped once for the buffer's life.
        let mapped = unsafe {
            device
                .raw
                .map_memory(memory, 0, vk::WHOLE_SIZE, vk::MemoryMapFlags::empty())
        }
        .map_err(Error::vk("vkMapMemory"))
        .map_err(cleanup)? as *mut u8;
        Ok(Buffer {
            raw,
            memory,
            mapped,
            size,
            views: Views::default(),
            device: device.clone(),
        })
    }

    pub fn size(&self) -> u64 {
        self.size
    }

    /// The mapped bytes, for the host to fill. No GPU work may use the buffer now:
    /// [`super::run`] returns only after its submission ended, so none does.
    pub fn bytes_mut(&mut self) -> &mut [u8] {
        // SAFETY: `mapped` points to `size` bytes of mapped, coherent memory owned by
        // this buffer; &mut self makes this the only reference.
        unsafe { std::slice::from_raw_parts_mut(self.mapped, self.size as usize) }
    }

    /// The mapped bytes, for the host to read after a submission completed.
    pub fn bytes(&self) -> &[u8] {
        // SAFETY: as in bytes_mut; shared access only reads.
        unsafe { std::slice::from_raw_parts(self.mapped, self.size as usize) }
    }
}

impl Drop for Buffer {
    fn drop(&mut self) {
        if !self.device.may_destroy() {
            return;
        }
        self.views.destroy(&self.device);
        // SAFETY: `vk::run` returns only after its submission ended, so no work uses
        // the buffer, its views or its memory; freeing mapped memory unmaps it.
        unsafe {
            self.device.raw.destroy_buffer(self.raw, None);
            self.device.raw.free_memory(self.memory, None);
        }
    }
}

fn memory_type(device: &Device, allowed: u32, usage: MemoryUse) -> Option<u32> {
    use vk::MemoryPropertyFlags as F;
    let required = F::HOST_VISIBLE | F::HOST_COHERENT;
    let preferred = match usage {
        MemoryUse::Upload => F::DEVICE_LOCAL,
        MemoryUse::Readback => F::HOST_CACHED,
    };
    let types = &device.memory.memory_types[..device.memory.memory_type_count as usize];
    let fits =
        |i: usize, flags: F| allowed & (1 << i) != 0 && types[i].property_flags.contains(flags);
    (0..types.len())
        .find(|&i| fits(i, required | preferred))
        .or_else(|| (0..types.len()).find(|&i| fits(i, required)))
        .map(|i| i as u32)
}
