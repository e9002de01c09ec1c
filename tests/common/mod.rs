//! Shared test helpers: a validated GPU, seeded random scenes, an independent f64
//! implementation of the formula.
#![allow(dead_code)]

pub mod formula;
pub mod random;

use illum::compare::{self, Comparison};
use illum::cpu::reference;
use illum::gpu::{Gpu, GpuOptions, Validation};
use illum::{GBuffer, Image, Plan, Scene};

/// A GPU evaluator under the validation layer. Dropping it fails the test if the
/// layer reported anything (the canary is per instance, so per test).
pub struct CheckedGpu {
    pub gpu: Gpu,
}

impl std::ops::Deref for CheckedGpu {
    type Target = Gpu;
    fn deref(&self) -> &Gpu {
        &self.gpu
    }
}

impl Drop for CheckedGpu {
    fn drop(&mut self) {
        let messages = self.gpu.take_validation_messages();
        if !messages.is_empty() && !std::thread::panicking() {
            panic!(
                "{} validation message(s):\n{}",
                messages.len(),
                messages.join("\n")
            );
        }
    }
}

/// The device tests run on: `ILLUM_TEST_DEVICE`, else `auto`.
pub fn test_device() -> String {
    std::env::var("ILLUM_TEST_DEVICE").unwrap_or_else(|_| "auto".into())
}

/// Opens the test device with validation required. Fails loudly, listing the
/// devices found, when there is none: GPU tests never pass silently.
pub fn gpu_with(mut options: GpuOptions) -> CheckedGpu {
    options.device = test_device();
    options.validation = Validation::Required;
    match Gpu::new(options) {
        Ok(gpu) => {
            assert!(gpu.validation_enabled());
            CheckedGpu { gpu }
        }
        Err(e) => panic!(
            "GPU tests need a Vulkan device with the validation layer \
             (tools/run test installs lavapipe and the layer): {e}\ndevices found:\n{}",
            illum::gpu::describe_devices()
        ),
    }
}

pub fn gpu() -> CheckedGpu {
    gpu_with(GpuOptions::default())
}

/// Shades on the GPU with the scene's own plan.
pub fn gpu_shade(gpu: &Gpu, scene: &Scene, g: &GBuffer) -> Image {
    gpu.shade(scene, g, &Plan::new(scene, false))
        .expect("GPU shade")
        .image
}

/// GPU vs the f64 reference.
pub fn gpu_vs_reference(gpu: &Gpu, scene: &Scene, g: &GBuffer) -> Comparison {
    let image = gpu_shade(gpu, scene, g);
    compare::compare(&image, &reference::shade(scene, g))
}

/// Panics with the worst pixels when `c` is outside the derived tolerance.
pub fn assert_within(c: &Comparison, what: &str) {
    assert!(
        c.within_tolerance(),
        "{what}: {} channels over the bound, {} class mismatches, worst err/bound {:.3}, \
         max abs {:.3e}; worst: {:#?}",
        c.channels_over_bound,
        c.class_mismatches,
        c.max_bound_ratio,
        c.max_abs_err,
        &c.worst[..c.worst.len().min(3)]
    );
}
