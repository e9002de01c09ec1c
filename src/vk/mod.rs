//! The private Vulkan layer: the only place illum calls Vulkan, and the only
//! `unsafe` code in the crate.
//!
//! Choices, and why:
//! - **One file per concept**: the instance (`instance.rs`) with its validation canary
//!   (`canary.rs`), device choice and the logical device (`device.rs`), buffers
//!   (`buffer.rs`) and the views that read them as texels (`texel.rs`), a caller's images as a dispatch binds them (`image.rs`), pipelines (`pipeline.rs`), a dispatch and its checks (`pass.rs`),
//!   recording into a command buffer, illum's or a caller's (`record.rs`), submission
//!   and the wait (`dispatch.rs`), a caller's device and buffers (`raw.rs`), and the
//!   pipeline cache (`cache.rs`).
//! - **Checked entry points**: every public function here validates sizes, counts,
//!   offsets and device limits in safe code first (a [`Pass`] becomes a `pass::Checked`
//!   only that way), then makes the FFI calls. Each `unsafe` block is small and has one
//!   `SAFETY:` comment saying why it is sound; clippy holds that
//!   (`undocumented_unsafe_blocks`).
//! - **Who destroys what**: each wrapper destroys what it created, in `Drop`. A
//!   [`Buffer`] or [`ComputePipeline`] holds an `Arc` of the [`Device`] it came from,
//!   the device an `Arc` of the [`Instance`], and the instance the `Entry`; the instance
//!   destroys its debug messenger just before itself. Drop order cannot go wrong. A
//!   caller's device and instance (`raw.rs`) are destroyed only when the caller said
//!   so ([`Destroy`]); by default illum destroys only what it created on them, then
//!   runs the caller's drop callback. The command pool and fence of one submission
//!   belong to a guard in `dispatch.rs` that lives inside [`submit_and_wait`] (and so
//!   [`run`]); descriptor sets to a [`DescriptorSets`], one per [`run`] or per frame
//!   slot.
//! - **Nothing is destroyed under pending work**: [`submit_and_wait`] and [`run`]
//!   return only once their submission ended, on every path. When the fence wait (or the submit) fails, or a
//!   panic unwinds in between, the guard's `Drop` waits for the queue first
//!   (`Device::settle`: `vkQueueWaitIdle`, then `vkDeviceWaitIdle`; a lost device
//!   counts as idle). Should both waits fail, the device is marked unsettled and every
//!   object of it, the device and its instance included, is leaked rather than
//!   destroyed. So a caller's buffers are free to drop, and its results free to read,
//!   once `run` returned; the device waits for idle once more before it is destroyed.
//!   Work recorded into a caller's command buffer ([`record`]) is the caller's to wait
//!   for: its `# Safety` list asks that of the caller.
//! - **Barriers**, each recorded in one place (`record::Barrier`): between passes,
//!   since light chunks add to the radiance an earlier pass wrote; and, on illum's own
//!   submissions only, after the last, making shader writes available to the host,
//!   which reads them through the mapping after the fence. Host writes need none:
//!   coherent memory written before `vkQueueSubmit` is visible to the submitted work.
//!   In a caller's command buffer ([`record`]) the barriers before the first pass and
//!   after the last are the caller's (`gpu::engine` states the contract).
//! - **Host-visible memory only**: buffers live in host-visible, coherent memory,
//!   device-local when the device offers it (lavapipe, integrated GPUs, resizable BAR).
//!   That keeps uploads to one copy with no staging buffer; a discrete GPU without
//!   resizable BAR reads the G-buffer over the bus instead.
//! - **One submission per evaluation** on the host path, waited on with a fence: the
//!   evaluator is synchronous, and the fence is the only CPU–GPU synchronisation. The
//!   record path submits nothing; a frame slot's descriptor sets ([`DescriptorSets`])
//!   are reused once the caller has waited for the slot's last submission.
//! - **Errors by cause**: a limit the work exceeds is [`crate::Error::DeviceLimit`]
//!   (which limit, needed, available), a bad offset [`crate::Error::Misaligned`], a
//!   dispatch that does not fit its pipeline [`crate::Error::PassMismatch`], a failed
//!   call [`crate::Error::Vulkan`] with its `vk::Result`.

#![deny(clippy::undocumented_unsafe_blocks)]

pub mod assign;
mod buffer;
mod cache;
mod canary;
mod device;
mod dispatch;
mod image;
mod instance;
mod pass;
mod pipeline;
mod raw;
mod record;
mod texel;

pub use buffer::{Buffer, MemoryUse};
pub use device::{list_devices, Device, DeviceInfo, DeviceLimits, DeviceType};
#[cfg_attr(not(test), allow(unused_imports))]
pub use dispatch::run;
pub use dispatch::submit_and_wait;
pub use image::ExternalImage;
pub use instance::{version_string, Instance, Validation};
pub use pass::{Binding, BufferHandle, BufferRange, Pass};
pub use pipeline::{BindingKind, ComputePipeline};
pub use raw::{device_from_raw, requirements, Destroy, ExternalBuffer, RawHandles, Requirements};
pub use record::{record, record_barrier, Barrier, DescriptorSets, Recorded};
pub use texel::TexelFormat;

#[cfg(test)]
mod tests;
