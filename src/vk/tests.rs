use std::sync::Arc;

use super::*;
use crate::error::{Error, Limit, Mismatch};
use crate::gpu::bindings::BINDING_KINDS;
use crate::kernel::layout::PackedParams;

const B: usize = BINDING_KINDS.len();
const P: usize = std::mem::size_of::<PackedParams>();

fn device() -> Arc<Device> {
    let instance = Instance::new(Validation::Required)
        .unwrap_or_else(|e| panic!("{e}\ndevices: {}", crate::gpu::describe_devices()));
    let wanted = std::env::var("ILLUM_TEST_DEVICE").unwrap_or_else(|_| "auto".into());
    Device::new(instance, &wanted)
        .unwrap_or_else(|e| panic!("{e}\ndevices: {}", crate::gpu::describe_devices()))
}

fn pipeline(device: &Arc<Device>) -> ComputePipeline {
    let spirv = crate::shader::compile(&crate::plan::VariantKey::all()[0]).unwrap();
    ComputePipeline::new(device, &spirv, c"main", &BINDING_KINDS, P as u32).unwrap()
}

fn pass(bindings: Vec<BufferRange<'_>>, push: usize, groups: u32) -> Pass<'_> {
    Pass {
        bindings: bindings.into_iter().map(Binding::Buffer).collect(),
        push: vec![0; push],
        groups,
    }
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
    let limits = *device.limits();
    let pipeline = pipeline(&device);
    let buffer = Buffer::new(&device, 64, MemoryUse::Upload).unwrap();
    let whole = BufferRange::whole(&buffer);
    let uniform = BINDING_KINDS
        .iter()
        .position(|&k| k == BindingKind::Uniform)
        .unwrap();
    let big_range = limits.max_uniform_buffer_range + 64;
    let big = Buffer::new(&device, big_range, MemoryUse::Upload).unwrap();
    let mut over_uniform_range = vec![whole; B];
    over_uniform_range[uniform] = BufferRange {
        buffer: &big,
        offset: 0,
        range: big_range,
    };
    let alignment = limits
        .min_uniform_buffer_offset_alignment
        .max(limits.min_storage_buffer_offset_alignment);
    assert!(
        alignment > 1 && alignment < 64,
        "the cases below assume an alignment in 2..64, not {alignment}"
    );
    let at = |offset, range| {
        vec![
            BufferRange {
                buffer: &buffer,
                offset,
                range
            };
            B
        ]
    };
    let other_device = self::device();
    let foreign = Buffer::new(&other_device, 64, MemoryUse::Upload).unwrap();
    let mut with_foreign = vec![whole; B];
    with_foreign[3] = BufferRange::whole(&foreign);
    let cases: Vec<(Vec<Pass>, Error)> = vec![
        (
            vec![pass(vec![whole; B - 1], P, 1)],
            Error::PassMismatch {
                pass: 0,
                binding: None,
                mismatch: Mismatch::BindingCount {
                    given: B - 1,
                    expected: B,
                },
            },
        ),
        (
            vec![pass(vec![whole; B], P, 1), pass(vec![whole; B], P - 4, 1)],
            Error::PassMismatch {
                pass: 1,
                binding: None,
                mismatch: Mismatch::PushConstantBytes {
                    given: P - 4,
                    expected: P,
                },
            },
        ),
        (
            vec![pass(vec![whole; B], P, 0)],
            Error::PassMismatch {
                pass: 0,
                binding: None,
                mismatch: Mismatch::NoWorkgroups,
            },
        ),
        (
            vec![pass(vec![whole; B], P, u32::MAX)],
            Error::DeviceLimit {
                limit: Limit::MaxComputeWorkGroupCountX,
                needed: u32::MAX.into(),
                available: limits.max_workgroup_count_x.into(),
                pass: Some(0),
                binding: None,
            },
        ),
        (
            vec![pass(at(alignment, 64), P, 1)],
            Error::PassMismatch {
                pass: 0,
                binding: Some(0),
                mismatch: Mismatch::OutsideBuffer {
                    offset: alignment,
                    range: 64,
                    size: 64,
                },
            },
        ),
        (
            vec![pass(at(0, 0), P, 1)],
            Error::PassMismatch {
                pass: 0,
                binding: Some(0),
                mismatch: Mismatch::OutsideBuffer {
                    offset: 0,
                    range: 0,
                    size: 64,
                },
            },
        ),
        (
            vec![pass(at(1, 16), P, 1)],
            Error::Misaligned {
                pass: 0,
                binding: 0,
                offset: 1,
                alignment: limits.min_uniform_buffer_offset_alignment,
                limit: Limit::MinUniformBufferOffsetAlignment,
            },
        ),
        (
            vec![pass(over_uniform_range, P, 1)],
            Error::DeviceLimit {
                limit: Limit::MaxUniformBufferRange,
                needed: big_range,
                available: limits.max_uniform_buffer_range,
                pass: Some(0),
                binding: Some(uniform),
            },
        ),
        (
            vec![pass(with_foreign, P, 1)],
            Error::PassMismatch {
                pass: 0,
                binding: Some(3),
                mismatch: Mismatch::ForeignBuffer,
            },
        ),
    ];
    for (k, (passes, expected)) in cases.iter().enumerate() {
        let got = run(&pipeline, passes);
        assert_eq!(
            format!("{got:?}"),
            format!("{:?}", Err::<(), _>(expected)),
            "case {k}"
        );
    }
    drop(pipeline);
    assert!(device.instance().canary().drain().is_empty());
    assert!(other_device.instance().canary().drain().is_empty());
}

#[test]
fn pipelines_with_a_bad_interface_are_rejected_before_any_vulkan_call() {
    let device = device();
    let spirv = crate::shader::compile(&crate::plan::VariantKey::all()[0]).unwrap();
    let max = device.limits().max_push_constants_size;
    let new =
        |spirv: &[u32], push| ComputePipeline::new(&device, spirv, c"main", &BINDING_KINDS, push);
    let too_big = (max + 4).next_multiple_of(4);
    assert_eq!(
        format!("{:?}", new(&spirv, too_big).err()),
        format!(
            "{:?}",
            Some(Error::DeviceLimit {
                limit: Limit::MaxPushConstantsSize,
                needed: too_big.into(),
                available: max.into(),
                pass: None,
                binding: None,
            })
        )
    );
    assert!(matches!(
        new(&spirv, 6),
        Err(Error::PipelineInterface(Mismatch::PushConstantsUnaligned {
            bytes: 6
        }))
    ));
    assert!(matches!(
        new(&[0, 1, 2], P as u32),
        Err(Error::PipelineInterface(Mismatch::NotSpirv))
    ));
    assert!(device.instance().canary().drain().is_empty());
}

/// A fence wait that fails after the submit leaves the work running: the error path must
/// wait for the queue before it destroys the pools, the fence, the buffers and the
/// pipeline, or the validation layer reports objects destroyed while in use.
#[test]
fn a_failed_fence_wait_waits_for_the_queue_before_destroying() {
    let gpu = crate::gpu::Gpu::new(crate::gpu::GpuOptions {
        device: std::env::var("ILLUM_TEST_DEVICE").unwrap_or_else(|_| "auto".into()),
        validation: Validation::Required,
        ..Default::default()
    })
    .unwrap();
    // Enough work that it is still running when the injected failure returns.
    let (mut scene, gbuffer) = crate::demo::default_scene(960, 540);
    let light = scene.lights[0].clone();
    scene.lights = vec![light; 256];
    let options = crate::PlanOptions::new().full(true);
    let plan = crate::Plan::for_gbuffer(&scene, &gbuffer, options).unwrap();
    dispatch::FAIL_FENCE_WAIT.set(Some(ash::vk::Result::ERROR_OUT_OF_DEVICE_MEMORY));
    let err = crate::Backend::shade(&gpu, &scene, &gbuffer, &plan).unwrap_err();
    assert!(
        matches!(
            err,
            Error::Vulkan {
                call: "vkWaitForFences",
                ..
            }
        ) && err.is_transient(),
        "{err}"
    );
    // The device is still usable after the failure, and nothing was destroyed in use.
    crate::Backend::shade(&gpu, &scene, &gbuffer, &plan).unwrap();
    let messages = gpu.take_validation_messages();
    assert!(messages.is_empty(), "{messages:#?}");
}

/// Texel bindings are checked like buffer ones, against their own limits: the kind,
/// the device, the texel offset alignment and whole texels inside the buffer; a good
/// pass runs under the validation layer, twice (the second reusing the views).
#[test]
fn texel_bindings_are_checked_before_any_vulkan_call() {
    use crate::shader::{Branches, InputLayout, LightLoop};
    let device = device();
    assert!(
        device.limits().storage_texel_buffers,
        "the test device reads no texel buffers"
    );
    let layout = InputLayout::texel_buffers();
    let kinds = layout.binding_kinds();
    let key = crate::plan::VariantKey::all()[0];
    let spirv =
        crate::shader::compile_for(&key, LightLoop::Each, &layout, None, Branches::Live).unwrap();
    let pipeline = ComputePipeline::new(&device, &spirv, c"main", &kinds, P as u32).unwrap();
    let buffer = Buffer::new(&device, 64, MemoryUse::Upload).unwrap();
    let other_device = self::device();
    let foreign = Buffer::new(&other_device, 64, MemoryUse::Upload).unwrap();
    let whole = BufferRange::whole(&buffer);
    fn texel(range: BufferRange<'_>, k: usize) -> Binding<'_> {
        let format = if k == 9 {
            TexelFormat::R32Float
        } else {
            TexelFormat::Rgba32Float
        };
        Binding::TexelBuffer(range, format)
    }
    let good: Vec<Binding> = kinds
        .iter()
        .enumerate()
        .map(|(k, kind)| match kind {
            BindingKind::StorageTexelBuffer => texel(whole, k),
            _ => Binding::Buffer(whole),
        })
        .collect();
    let first = kinds
        .iter()
        .position(|&k| k == BindingKind::StorageTexelBuffer)
        .unwrap();
    let storage = kinds
        .iter()
        .position(|&k| k == BindingKind::Storage)
        .unwrap();
    let align = device.limits().min_texel_buffer_offset_alignment;
    assert!(
        align > 1 && align < 48,
        "the cases below assume an alignment in 2..48"
    );
    let at = |offset, range| BufferRange {
        buffer: &buffer,
        offset,
        range,
    };
    let cases: Vec<(Vec<Binding>, Error)> = vec![
        (
            {
                let mut b = good.clone();
                b[first] = Binding::Buffer(whole);
                b
            },
            Error::PassMismatch {
                pass: 0,
                binding: Some(first),
                mismatch: Mismatch::BindingType,
            },
        ),
        (
            {
                let mut b = good.clone();
                b[storage] = texel(whole, storage);
                b
            },
            Error::PassMismatch {
                pass: 0,
                binding: Some(storage),
                mismatch: Mismatch::BindingType,
            },
        ),
        (
            {
                let mut b = good.clone();
                b[first] = texel(at(1, 16), first);
                b
            },
            Error::Misaligned {
                pass: 0,
                binding: first,
                offset: 1,
                alignment: align,
                limit: Limit::MinTexelBufferOffsetAlignment,
            },
        ),
        (
            {
                let mut b = good.clone();
                b[first] = texel(at(0, 20), first);
                b
            },
            Error::PassMismatch {
                pass: 0,
                binding: Some(first),
                mismatch: Mismatch::OutsideBuffer {
                    offset: 0,
                    range: 20,
                    size: 64,
                },
            },
        ),
        (
            {
                let mut b = good.clone();
                b[first] = texel(BufferRange::whole(&foreign), first);
                b
            },
            Error::PassMismatch {
                pass: 0,
                binding: Some(first),
                mismatch: Mismatch::ForeignBuffer,
            },
        ),
    ];
    for (k, (bindings, expected)) in cases.into_iter().enumerate() {
        let passes = [Pass {
            bindings,
            push: vec![0; P],
            groups: 1,
        }];
        let got = run(&pipeline, &passes);
        assert_eq!(
            format!("{got:?}"),
            format!("{:?}", Err::<(), _>(expected)),
            "case {k}"
        );
    }
    for _ in 0..2 {
        let passes = [Pass {
            bindings: good.clone(),
            push: vec![0; P],
            groups: 1,
        }];
        run(&pipeline, &passes).unwrap();
    }
    drop(pipeline);
    assert!(device.instance().canary().drain().is_empty());
    assert!(other_device.instance().canary().drain().is_empty());
}
