//! Errors by cause: what a caller (a farm worker) can tell apart without reading
//! messages, and the typed limit errors with their numbers.

mod common;

use ash::vk::Result as VkResult;
use illum::error::{Limit, Mismatch};
use illum::gpu::{Gpu, GpuOptions, Validation};
use illum::{demo, Backend, Error};

fn vulkan(result: VkResult) -> Error {
    Error::Vulkan {
        call: "vkWaitForFences",
        result,
    }
}

#[test]
fn a_device_name_that_matches_nothing_is_a_no_device_error() {
    let e = Gpu::new(GpuOptions {
        device: "no device is called this".into(),
        validation: Validation::Required,
        ..Default::default()
    })
    .unwrap_err();
    assert!(
        matches!(&e, Error::DeviceNotFound { wanted, .. } if wanted == "no device is called this"),
        "{e}"
    );
    assert!(e.is_no_device() && !e.is_transient(), "{e}");
}

#[test]
fn a_lost_device_and_exhausted_memory_are_transient() {
    for result in [
        VkResult::ERROR_DEVICE_LOST,
        VkResult::ERROR_OUT_OF_DEVICE_MEMORY,
        VkResult::ERROR_OUT_OF_HOST_MEMORY,
    ] {
        let e = vulkan(result);
        assert!(e.is_transient() && !e.is_no_device(), "{e}");
    }
    for result in [
        VkResult::ERROR_INITIALIZATION_FAILED,
        VkResult::ERROR_FEATURE_NOT_PRESENT,
        VkResult::ERROR_UNKNOWN,
    ] {
        assert!(!vulkan(result).is_transient(), "{result}");
    }
}

#[test]
fn no_loader_no_device_and_an_old_loader_are_no_device_errors() {
    let no_device = [
        Error::LoaderMissing {
            reason: "not found".into(),
        },
        Error::LoaderTooOld {
            found: ash::vk::API_VERSION_1_0,
            needed: ash::vk::API_VERSION_1_1,
        },
        Error::NoDevice,
        Error::DeviceNotFound {
            wanted: "7".into(),
            found: "none".into(),
        },
    ];
    for e in &no_device {
        assert!(e.is_no_device() && !e.is_transient(), "{e}");
    }
    let neither = [
        Error::ValidationLayerMissing,
        Error::NoMemoryType { bytes: 64 },
        Error::PipelineInterface(Mismatch::NotSpirv),
    ];
    for e in &neither {
        assert!(!e.is_no_device() && !e.is_transient(), "{e}");
    }
}

#[test]
fn limit_errors_carry_the_limit_and_both_numbers() {
    let e = Error::DeviceLimit {
        limit: Limit::MaxStorageBufferRange,
        needed: 1 << 28,
        available: 1 << 27,
        pass: Some(2),
        binding: Some(4),
    };
    assert_eq!(
        e.to_string(),
        "pass 2, binding 4: device limit maxStorageBufferRange: 268435456 needed, \
         the device allows 134217728"
    );
    let e = Error::DeviceLimit {
        limit: Limit::MaxPushConstantsSize,
        needed: 256,
        available: 128,
        pass: None,
        binding: None,
    };
    assert_eq!(
        e.to_string(),
        "device limit maxPushConstantsSize: 256 needed, the device allows 128"
    );
    let e = Error::Misaligned {
        pass: 0,
        binding: 1,
        offset: 8,
        alignment: 16,
        limit: Limit::MinStorageBufferOffsetAlignment,
    };
    assert_eq!(
        e.to_string(),
        "pass 0, binding 1: offset 8 is not a multiple of minStorageBufferOffsetAlignment = 16"
    );
    let e = Error::LoaderTooOld {
        found: ash::vk::API_VERSION_1_0,
        needed: ash::vk::API_VERSION_1_1,
    };
    assert_eq!(
        e.to_string(),
        "the Vulkan loader supports only Vulkan 1.0.0; illum needs Vulkan 1.1.0"
    );
}

/// The evaluator plans its dispatches within the device's limits, so no typed limit
/// error comes out of a public call, even with the pass and chunk limits forced down
/// to nothing: they are rounded up to the smallest aligned split (one light, and the
/// fewest pixels that keep every channel's offset aligned: 4 where offsets align to 16
/// bytes, as on lavapipe, since shininess has 4 bytes a pixel).
#[test]
fn limits_forced_to_zero_split_to_the_smallest_passes_without_a_limit_error() {
    let gpu = common::gpu_with(GpuOptions {
        max_pixels_per_pass: Some(0),
        max_lights_per_chunk: Some(0),
        ..Default::default()
    });
    let (scene, gbuffer) = demo::default_scene(7, 5);
    let run = gpu
        .shade(&scene, &gbuffer, &common::plan(&scene, &gbuffer))
        .unwrap_or_else(|e| panic!("{e} ({e:?})"));
    let smallest = (7 * 5usize).div_ceil(4) * run.lights;
    assert!(run.dispatches >= smallest, "{} dispatches", run.dispatches);
    common::assert_within(
        &illum::compare::compare(&run.image, &illum::cpu::reference::shade(&scene, &gbuffer)),
        "forced single-pixel passes",
    );
}
