//! Storage texel buffers: a range of one of illum's buffers read through a buffer view
//! as formatted texels.
//!
//! Why: lavapipe reads an image, a texel buffer included, with one vector gather of
//! every lane's texel, where it reads a storage buffer in a loop over the lanes, one
//! component at a time, each lane's value inserted into the vector through the stack
//! (a store-forwarding stall per lane and component). The host path reads its per-pixel
//! channels this way where the device supports it (BENCHMARKS.md, *Texel buffers*).
//!
//! Who destroys what: a [`super::Buffer`] owns the views made of it and destroys them
//! just before itself, so no view outlives its buffer and a descriptor that names one
//! is valid as long as the buffer is alive, which binding it already requires. A view
//! is made the first time a (format, offset) of the buffer is bound and reused after,
//! so a warm frame creates none; it spans the rest of the buffer (within
//! `maxTexelBufferElements`), so views of one buffer are at most one per format and
//! distinct offset, however many sizes of image are shaded with it.

use std::sync::Mutex;

use ash::vk;

use super::device::Device;
use crate::error::{Error, Result};

/// A texel format a storage texel buffer is read in.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum TexelFormat {
    /// `R32G32B32A32_SFLOAT`: one `vec4<f32>` a texel.
    Rgba32Float,
    /// `R32_SFLOAT`: one `f32` a texel.
    R32Float,
}

impl TexelFormat {
    pub const ALL: [TexelFormat; 2] = [TexelFormat::Rgba32Float, TexelFormat::R32Float];

    /// Bytes a texel.
    pub fn bytes(self) -> u64 {
        match self {
            TexelFormat::Rgba32Float => 16,
            TexelFormat::R32Float => 4,
        }
    }

    pub(super) fn vk(self) -> vk::Format {
        match self {
            TexelFormat::Rgba32Float => vk::Format::R32G32B32A32_SFLOAT,
            TexelFormat::R32Float => vk::Format::R32_SFLOAT,
        }
    }

    /// By the texel size of a channel's buffer: 16 bytes a pixel or 4.
    pub fn for_stride(stride: u64) -> Option<TexelFormat> {
        TexelFormat::ALL.into_iter().find(|f| f.bytes() == stride)
    }
}

/// The views made of one buffer.
#[derive(Default)]
pub(super) struct Views {
    made: Mutex<Vec<(TexelFormat, u64, vk::BufferView)>>,
}

impl Views {
    /// The view of `buffer` (`size` bytes) in `format` from `offset`, made on first use.
    /// The caller checked the offset's alignment and that a texel fits after it.
    pub(super) fn get(
        &self,
        device: &Device,
        buffer: vk::Buffer,
        size: u64,
        format: TexelFormat,
        offset: u64,
    ) -> Result<vk::BufferView> {
        let mut made = self.made.lock().unwrap_or_else(|p| p.into_inner());
        if let Some(&(_, _, view)) = made.iter().find(|v| v.0 == format && v.1 == offset) {
            return Ok(view);
        }
        let texels = ((size - offset) / format.bytes())
            .min(device.limits().max_texel_buffer_elements)
            .max(1);
        let info = vk::BufferViewCreateInfo::default()
            .buffer(buffer)
            .format(format.vk())
            .offset(offset)
            .range(texels * format.bytes());
        // SAFETY: `buffer` is a live buffer of `device` created with the storage
        // texel buffer usage (`Buffer::new`); the offset is aligned and the range a
        // whole number of texels inside it, within maxTexelBufferElements (the
        // caller's check and the line above); the format supports storage texel
        // buffers on this device (`DeviceLimits::storage_texel_buffers`); the view is
        // destroyed by `destroy`, before the buffer.
        let view = unsafe { device.raw.create_buffer_view(&info, None) }
            .map_err(Error::vk("vkCreateBufferView"))?;
        made.push((format, offset, view));
        Ok(view)
    }

    /// Destroys every view. The buffer's own `Drop` calls this just before it destroys
    /// the buffer, under the same promise: no work that uses them can still run.
    pub(super) fn destroy(&mut self, device: &Device) {
        let made = self.made.get_mut().unwrap_or_else(|p| p.into_inner());
        for (_, _, view) in made.drain(..) {
            // SAFETY: no pending work uses the view (the caller's promise); destroying
            // it leaves the buffer untouched.
            unsafe { device.raw.destroy_buffer_view(view, None) };
        }
    }
}
