//! The private Vulkan layer: the only place illum calls Vulkan, and the only
//! `unsafe` code in the crate.
//!
//! Choices, and why:
//! - **One file per concept**: the instance with its validation canary, device choice,
//!   buffers, pipelines, and dispatch (command recording and submission).
//! - **Lifetimes by `Arc`**: a [`Buffer`] or [`ComputePipeline`] holds the [`Device`]
//!   it came from, the device holds the [`Instance`], the instance holds the `Entry`
//!   and destroys its debug messenger just before itself. Drop order cannot go wrong.
//! - **Checked entry points**: every public function here validates sizes, counts,
//!   offsets and device limits in safe code first, then makes the FFI calls; the
//!   `unsafe` blocks are small and each says why it is sound.
//! - **Host-visible memory only**: buffers live in host-visible, coherent memory,
//!   device-local when the device offers it (lavapipe, integrated GPUs, resizable BAR).
//!   That keeps uploads to one copy with no staging buffer; a discrete GPU without
//!   resizable BAR reads the G-buffer over the bus instead.
//! - **One submission per evaluation**, waited on with a fence: the evaluator is
//!   synchronous, and the fence is the only CPU–GPU synchronisation.

mod buffer;
mod canary;
mod device;
mod dispatch;
mod instance;
mod pipeline;

pub use buffer::{Buffer, MemoryUse};
pub use device::{list_devices, Device, DeviceInfo, DeviceLimits, DeviceType};
pub use dispatch::{run, BufferRange, Pass};
pub use instance::{Instance, Validation};
pub use pipeline::ComputePipeline;
