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

pub mod assign;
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
pub use pipeline::{BindingKind, ComputePipeline};

#[cfg(test)]
mod tests {
    use super::*;

    fn device() -> std::sync::Arc<Device> {
        let instance = Instance::new(Validation::Required)
            .unwrap_or_else(|e| panic!("{e}\ndevices: {}", crate::gpu::describe_devices()));
        let wanted = std::env::var("ILLUM_TEST_DEVICE").unwrap_or_else(|_| "auto".into());
        Device::new(instance, &wanted)
            .unwrap_or_else(|e| panic!("{e}\ndevices: {}", crate::gpu::describe_devices()))
    }

    #[test]
    fn the_canary_catches_a_deliberate_misuse() {
        let device = device();
        assert!(device.instance().validation_enabled());
        assert!(device.instance().canary().drain().is_empty());
        device.misuse_for_canary_test();
        let messages = device.instance().canary().drain();
        assert!(
            messages
                .iter()
                .any(|m| m.contains("VUID-VkBufferCreateInfo-usage")),
            "the validation layer did not report the misuse: {messages:?}"
        );
    }

    #[test]
    fn checked_entry_points_reject_bad_passes_before_any_vulkan_call() {
        let device = device();
        let spirv = crate::shader::compile(&crate::plan::VariantKey::all()[0]).unwrap();
        let kinds = &crate::gpu::layout::BINDING_KINDS;
        const B: usize = crate::gpu::layout::BINDING_KINDS.len();
        const P: usize = std::mem::size_of::<crate::gpu::layout::GpuParams>();
        let pipeline = ComputePipeline::new(&device, &spirv, c"main", kinds, P as u32).unwrap();
        let buffer = Buffer::new(&device, 64, MemoryUse::Upload).unwrap();
        fn pass(bindings: Vec<BufferRange<'_>>, push: usize, groups: u32) -> Pass<'_> {
            Pass {
                bindings,
                push: vec![0; push],
                groups,
            }
        }
        let whole = BufferRange::whole(&buffer);
        let uniform_limit = device.limits().max_uniform_buffer_range;
        let big = Buffer::new(&device, uniform_limit + 64, MemoryUse::Upload).unwrap();
        let uniform = kinds
            .iter()
            .position(|&k| k == BindingKind::Uniform)
            .unwrap();
        let mut over_uniform_range = vec![whole; B];
        over_uniform_range[uniform] = BufferRange {
            buffer: &big,
            offset: 0,
            range: uniform_limit + 64,
        };
        let cases = [
            pass(vec![whole; B - 1], P, 1),
            pass(vec![whole; B], P - 4, 1),
            pass(vec![whole; B], P, 0),
            pass(vec![whole; B], P, u32::MAX),
            pass(
                vec![
                    BufferRange {
                        buffer: &buffer,
                        offset: 16,
                        range: 64,
                    };
                    B
                ],
                P,
                1,
            ),
            pass(
                vec![
                    BufferRange {
                        buffer: &buffer,
                        offset: 3,
                        range: 16,
                    };
                    B
                ],
                P,
                1,
            ),
            pass(over_uniform_range, P, 1),
        ];
        for (k, p) in cases.iter().enumerate() {
            let e = run(&pipeline, std::slice::from_ref(p));
            assert!(
                matches!(e, Err(crate::Error::DeviceLimit(_))),
                "case {k} was not rejected"
            );
        }
        drop(pipeline);
        assert!(device.instance().canary().drain().is_empty());
    }
}
