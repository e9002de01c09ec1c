//! The record path on a renderer's own device (lavapipe in CI): illum wrapped around the
//! test's ash instance and device, recording into the test's command buffers with
//! frames in flight, under validation with synchronisation validation on. Any message
//! fails the test.

mod engine_common;
#[path = "../examples/renderer/mod.rs"]
mod renderer;

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;

use engine_common::{assert_quiet, eye_relative, upload};
use illum::ash::vk;
use illum::cpu::reference;
use illum::gpu::engine::{Destroy, Engine, EngineOptions, GpuInputs};
use illum::gpu::{Gpu, GpuOptions, LightLoop, Validation};
use illum::kernel::layout::PIXEL_STRIDE;
use illum::kernel::pack;
use illum::scene::Light;
use illum::{compare, Backend, GBuffer, Plan, PlanOptions, Scene};
use renderer::{App, HostBuffer};

const SLOTS: usize = 3;

fn moved(scene: &Scene, frame: usize) -> Scene {
    let mut s = scene.clone();
    if let Some(Light::Point { position, .. }) = s.lights.get_mut(1) {
        position[0] += 0.25 * frame as f64;
    }
    s
}

#[test]
fn frames_in_flight_match_the_host_path_bit_for_bit() {
    // The engine runs the loop; the host path writes it out for the demo's 3 lights.
    let (scene, g) = illum::demo::default_scene(97, 61);
    let options = EngineOptions::new().frames_in_flight(SLOTS);
    let each = |l| l == LightLoop::Each;
    assert_eq!(frames_in_flight(&scene, &g, options, each), 1);
}

#[test]
fn written_out_loops_in_the_callers_command_buffer_match_the_host_path() {
    let (scene, g) = illum::demo::default_scene(97, 61);
    let options = EngineOptions::new()
        .frames_in_flight(SLOTS)
        .unrolled_loops(true);
    let written_out = |l| l == LightLoop::Unrolled(scene.lights.len() as u32);
    assert_eq!(frames_in_flight(&scene, &g, options, written_out), 1);
}

/// 700 lights are two light chunks: two dispatches with illum's barrier between them,
/// in the caller's command buffer, under synchronisation validation.
#[test]
fn light_chunks_in_the_callers_command_buffer_match_the_host_path() {
    let (mut scene, g) = illum::demo::default_scene(64, 40);
    let template = scene.lights[1].clone();
    for k in 0..697 {
        let mut l = template.clone();
        if let Light::Point { position, .. } = &mut l {
            let a = k as f64 * 2.399_963;
            *position = [3.0 * a.cos(), 0.5 + (k % 7) as f64 * 0.3, 3.0 * a.sin()];
        }
        l.emitter_mut().intensity = 0.01;
        scene.lights.push(l);
    }
    let options = EngineOptions::new()
        .frames_in_flight(SLOTS)
        .unrolled_loops(true);
    // Two chunks: never written out (a chunk of fewer lights is not the scene's count).
    let not_written_out = |l| !matches!(l, LightLoop::Unrolled(_));
    assert_eq!(frames_in_flight(&scene, &g, options, not_written_out), 2);
}

/// Shades moving-light frames of `scene` over three frame slots on the test's own
/// device with an engine of `options`, whose loop must be one `expected` accepts,
/// checks the last
/// against `Gpu::shade` (bit for bit) and the reference, and returns the dispatches of
/// a frame.
fn frames_in_flight(
    scene: &Scene,
    g: &GBuffer,
    options: EngineOptions,
    expected: impl Fn(LightLoop) -> bool,
) -> usize {
    let (scene, g) = (scene.clone(), g);
    let app = App::new();
    assert!(app.sync_validation, "VK_EXT_validation_features is missing");
    let dropped = Arc::new(AtomicBool::new(false));
    let flag = dropped.clone();
    // SAFETY: the handles are the app's, created with `requirements()`; the engine is
    // dropped (after every fence was waited for) before the app destroys its device.
    let engine = unsafe {
        Engine::from_raw(
            app.handles(),
            options,
            Some(Box::new(move || flag.store(true, Ordering::SeqCst))),
        )
    }
    .unwrap();
    let inputs = upload(&app, &scene, g);
    let bytes = g.pixel_count() as u64 * PIXEL_STRIDE;
    let outputs: Vec<HostBuffer> = (0..SLOTS)
        .map(|_| app.host_buffer(bytes, vk::BufferUsageFlags::STORAGE_BUFFER))
        .collect();
    let sync: Vec<_> = (0..SLOTS).map(|_| app.frame_sync()).collect();
    let frames = 3 * SLOTS;
    let first = Plan::for_description(&scene, g.description(), PlanOptions::new()).unwrap();
    // Warms every slot, so that no frame allocates, the first included.
    engine.prepare(&scene, &first).unwrap();
    let mut warm = 0;
    let mut last = None;
    let mut dispatches = 0;
    for f in 0..frames {
        let slot = f % SLOTS;
        let s = moved(&scene, f);
        let plan = Plan::for_description(&s, g.description(), PlanOptions::new()).unwrap();
        assert!(engine.prepare(&s, &plan).is_ok());
        app.begin(&sync[slot]);
        let gpu_inputs = inputs.gpu_inputs(&outputs[slot]);
        // SAFETY: the command buffer is recording; the slot's fence was waited for in
        // `begin`; the buffers live until the end of the test, after the last wait.
        let recorded =
            unsafe { engine.record(slot, sync[slot].cb, &s, &plan, &gpu_inputs) }.unwrap();
        dispatches = recorded.recorded.dispatches;
        assert_eq!(recorded.recorded.barriers, dispatches - 1);
        assert!(expected(recorded.light_loop), "{:?}", recorded.light_loop);
        app.output_to_host(sync[slot].cb);
        app.submit(&sync[slot]);
        if f == 0 {
            warm = engine.device_allocations();
        }
        last = Some((s, plan, slot));
    }
    for s in sync {
        app.destroy_sync(s);
    }
    assert_eq!(
        engine.device_allocations(),
        warm,
        "warm frame slots allocated device memory"
    );
    let (s, plan, slot) = last.unwrap();
    let got: Vec<[f32; 3]> = outputs[slot]
        .floats()
        .chunks_exact(4)
        .take(g.pixel_count())
        .map(|c| [c[0], c[1], c[2]])
        .collect();

    let gpu = Gpu::new(GpuOptions {
        validation: Validation::Required,
        ..Default::default()
    })
    .unwrap();
    let host = gpu.shade(&s, g, &plan).unwrap();
    assert!(gpu.take_validation_messages().is_empty());
    assert_eq!(host.dispatches, dispatches);
    assert!(
        host.image.pixels == got,
        "the recorded frame differs from Gpu::shade"
    );
    let check = compare::compare(&host.image, &reference::shade(&s, g));
    assert!(check.within_tolerance(), "{check:?}");

    drop(engine);
    assert!(
        dropped.load(Ordering::SeqCst),
        "the drop callback did not run"
    );
    for b in outputs.into_iter().chain(inputs.into_buffers()) {
        app.destroy_buffer(b);
    }
    assert_quiet(&app);
    dispatches
}

#[test]
fn a_wrong_queue_family_is_refused_and_nothing_is_taken() {
    let app = App::new();
    let mut handles = app.handles();
    handles.queue_family_index = 1000;
    // SAFETY: illum must refuse the handles before it uses the queue.
    let err = unsafe {
        Engine::from_raw(
            handles,
            EngineOptions::new().destroy(Destroy::DeviceAndInstance),
            None,
        )
    }
    .err()
    .expect("an invalid queue family is refused");
    assert!(
        matches!(err, illum::Error::DeviceUnsupported { .. }),
        "{err}"
    );
    // The app still owns (and destroys, in Drop) its device and instance.
    assert_quiet(&app);
}

#[test]
fn missing_and_short_inputs_are_typed_errors() {
    let app = App::new();
    let (scene, g) = illum::demo::default_scene(16, 8);
    // SAFETY: as in the first test.
    let engine = unsafe { Engine::from_raw(app.handles(), EngineOptions::new(), None) }.unwrap();
    let plan = Plan::for_description(&scene, g.description(), PlanOptions::new()).unwrap();
    let small = app.host_buffer(64, vk::BufferUsageFlags::STORAGE_BUFFER);
    let sync = app.frame_sync();
    app.begin(&sync);
    let inputs = GpuInputs::new(small.gpu(), small.gpu());
    // SAFETY: the command buffer is recording; nothing is recorded on error.
    let err = unsafe { engine.record(0, sync.cb, &scene, &plan, &inputs) }.unwrap_err();
    assert!(
        matches!(
            err,
            illum::Error::GpuInput {
                input: "normals",
                ..
            }
        ),
        "{err}"
    );
    // SAFETY: as above.
    let err = unsafe { engine.record(SLOTS * 9, sync.cb, &scene, &plan, &inputs) }.unwrap_err();
    assert!(matches!(err, illum::Error::FrameSlot { .. }), "{err}");
    let full = Plan::for_gbuffer(&scene, &g, PlanOptions::new()).unwrap();
    if full.depends_on_content() {
        // SAFETY: as above.
        let err = unsafe { engine.record(0, sync.cb, &scene, &full, &inputs) }.unwrap_err();
        assert!(matches!(err, illum::Error::PlanMismatch(_)), "{err}");
    }
    app.submit(&sync);
    app.destroy_sync(sync);
    drop(engine);
    app.destroy_buffer(small);
    assert_quiet(&app);
}

#[test]
fn the_pipeline_cache_round_trips() {
    let app = App::new();
    let (scene, g) = illum::demo::default_scene(16, 8);
    let plan = Plan::for_description(&scene, g.description(), PlanOptions::new()).unwrap();
    // SAFETY: as in the first test.
    let engine = unsafe { Engine::from_raw(app.handles(), EngineOptions::new(), None) }.unwrap();
    assert!(
        engine.prepare(&scene, &plan).unwrap(),
        "compiled on first prepare"
    );
    assert!(
        !engine.prepare(&scene, &plan).unwrap(),
        "cached on the second"
    );
    let data = engine.pipeline_cache_data().unwrap();
    assert!(data.len() >= 32, "a cache with a header");
    drop(engine);
    // SAFETY: as above.
    let seeded = unsafe {
        Engine::from_raw(
            app.handles(),
            EngineOptions::new().pipeline_cache(data),
            None,
        )
    }
    .unwrap();
    assert!(seeded.prepare(&scene, &plan).unwrap());
    drop(seeded);
    // Garbage is ignored, not passed on.
    // SAFETY: as above.
    let cold = unsafe {
        Engine::from_raw(
            app.handles(),
            EngineOptions::new().pipeline_cache(b"not a cache".to_vec()),
            None,
        )
    }
    .unwrap();
    drop(cold);
    assert_quiet(&app);
}

/// The harness's own check: an output cleared by a transfer with no barrier before
/// illum's dispatch breaks the contract's "before", and synchronisation validation must
/// report it, so the quiet runs above mean something.
#[test]
fn synchronisation_validation_reports_a_missing_barrier() {
    let app = App::new();
    assert!(app.sync_validation);
    let (scene, g) = illum::demo::default_scene(16, 8);
    let plan = Plan::for_description(&scene, g.description(), PlanOptions::new()).unwrap();
    // SAFETY: as in the first test.
    let engine = unsafe { Engine::from_raw(app.handles(), EngineOptions::new(), None) }.unwrap();
    let inputs = upload(&app, &scene, &g);
    let out = app.host_buffer(
        g.pixel_count() as u64 * PIXEL_STRIDE,
        vk::BufferUsageFlags::STORAGE_BUFFER | vk::BufferUsageFlags::TRANSFER_DST,
    );
    let gpu_inputs = inputs.gpu_inputs(&out);
    let sync = app.frame_sync();
    app.begin(&sync);
    // SAFETY: the buffer is the app's, recording.
    unsafe {
        app.device
            .cmd_fill_buffer(sync.cb, out.buffer, 0, vk::WHOLE_SIZE, 0)
    };
    // SAFETY: recording; the slot is fresh; the buffers outlive the wait below.
    unsafe { engine.record(0, sync.cb, &scene, &plan, &gpu_inputs) }.unwrap();
    app.submit(&sync);
    app.destroy_sync(sync);
    drop(engine);
    for b in [out, inputs.normals, inputs.positions, inputs.albedo] {
        app.destroy_buffer(b);
    }
    let messages = app.take_messages();
    assert!(
        messages
            .iter()
            .any(|m| m.contains("SYNC-HAZARD-READ-AFTER-WRITE")),
        "no hazard reported: {messages:?}"
    );
}

/// The host path is the record path plus reused upload buffers: once warm, shading
/// another frame of the same size allocates no device memory, and gives the same bits.
#[test]
fn the_host_path_reuses_its_buffers() {
    let gpu = Gpu::new(GpuOptions {
        validation: Validation::Required,
        ..Default::default()
    })
    .unwrap();
    let (scene, g) = illum::demo::default_scene(64, 48);
    let plan = Plan::for_gbuffer(&scene, &g, PlanOptions::new()).unwrap();
    let first = gpu.shade(&scene, &g, &plan).unwrap();
    let warm = gpu.device_allocations();
    assert!(warm > 0);
    for f in 1..4 {
        let s = moved(&scene, f);
        let p = Plan::for_gbuffer(&s, &g, PlanOptions::new()).unwrap();
        gpu.shade(&s, &g, &p).unwrap();
    }
    let again = gpu.shade(&scene, &g, &plan).unwrap();
    assert_eq!(gpu.device_allocations(), warm, "a warm host path allocated");
    assert!(first.image.pixels == again.image.pixels);
    let messages = gpu.take_validation_messages();
    assert!(messages.is_empty(), "{}", messages.join("\n"));
}

/// `Destroy::Device` hands a device to illum: it destroys it after its own objects.
/// A device left alive would be reported when the app destroys its instance, so the
/// messages are read after the app is gone.
#[test]
fn a_handed_over_device_is_destroyed_by_illum() {
    let app = App::new();
    let messages = app.messages.clone();
    let priorities = [1.0];
    let queues = [vk::DeviceQueueCreateInfo::default()
        .queue_family_index(app.family)
        .queue_priorities(&priorities)];
    let info = vk::DeviceCreateInfo::default().queue_create_infos(&queues);
    // SAFETY: the app's physical device; the info outlives the call.
    let device = unsafe { app.instance.create_device(app.physical, &info, None) }.unwrap();
    let mut handles = app.handles();
    handles.device = device;
    let (scene, g) = illum::demo::default_scene(16, 8);
    let plan = Plan::for_description(&scene, g.description(), PlanOptions::new()).unwrap();
    let dropped = Arc::new(AtomicBool::new(false));
    let flag = dropped.clone();
    // SAFETY: a device of the app's instance, with queue 0 of `app.family`, handed over:
    // the test never uses or destroys it itself.
    let engine = unsafe {
        Engine::from_raw(
            handles,
            EngineOptions::new().destroy(Destroy::Device),
            Some(Box::new(move || flag.store(true, Ordering::SeqCst))),
        )
    }
    .unwrap();
    engine.prepare(&scene, &plan).unwrap();
    drop(engine);
    assert!(dropped.load(Ordering::SeqCst));
    drop(app);
    let messages = std::mem::take(&mut *messages.lock().unwrap());
    assert!(messages.is_empty(), "{}", messages.join("\n"));
}

/// Per-pixel material layers from the caller's buffers: the same bits as `Gpu::shade`
/// on the same layers.
#[test]
fn material_layers_from_the_callers_buffers_match_the_host_path() {
    use illum::gbuffer::{layer_bits, MaterialLayers};
    let (scene, g) = illum::demo::default_scene(48, 32);
    let n = g.pixel_count();
    let layers = MaterialLayers {
        kd: Some(
            (0..n)
                .map(|i| [0.2 + (i % 7) as f32 * 0.1, 0.5, 0.7])
                .collect(),
        ),
        shininess: Some((0..n).map(|i| 1.0 + (i % 13) as f32 * 9.0).collect()),
        ..Default::default()
    };
    let g = g.with_materials(layers).unwrap();
    let plan = Plan::for_description(&scene, g.description(), PlanOptions::new()).unwrap();
    assert_eq!(
        plan.variant().material,
        layer_bits::KD | layer_bits::SHININESS
    );
    let app = App::new();
    // SAFETY: as in the first test.
    let engine = unsafe { Engine::from_raw(app.handles(), EngineOptions::new(), None) }.unwrap();
    let inputs = upload(&app, &scene, &g);
    let usage = vk::BufferUsageFlags::STORAGE_BUFFER;
    let mut kd = app.host_buffer(n as u64 * PIXEL_STRIDE, usage);
    pack::fill_rgb(kd.floats_mut(), &g, g.materials().kd.as_deref());
    let mut shininess = app.host_buffer(n as u64 * 4, usage);
    pack::fill_scalar(
        shininess.floats_mut(),
        &g,
        g.materials().shininess.as_deref(),
    );
    let out = app.host_buffer(n as u64 * PIXEL_STRIDE, usage);
    let gpu_inputs = inputs
        .gpu_inputs(&out)
        .layer(layer_bits::KD, kd.gpu())
        .layer(layer_bits::SHININESS, shininess.gpu());
    let sync = app.frame_sync();
    app.begin(&sync);
    // Without the shininess layer the plan's input is missing: a typed error.
    let short = inputs.gpu_inputs(&out).layer(layer_bits::KD, kd.gpu());
    // SAFETY: recording; nothing is recorded on error.
    let err = unsafe { engine.record(0, sync.cb, &scene, &plan, &short) }.unwrap_err();
    assert!(
        matches!(
            err,
            illum::Error::GpuInput {
                input: "shininess",
                ..
            }
        ),
        "{err}"
    );
    // SAFETY: recording; the slot is fresh; the buffers outlive the wait below.
    unsafe { engine.record(0, sync.cb, &scene, &plan, &gpu_inputs) }.unwrap();
    app.output_to_host(sync.cb);
    app.submit(&sync);
    app.destroy_sync(sync);
    let got: Vec<[f32; 3]> = out
        .floats()
        .chunks_exact(4)
        .map(|c| [c[0], c[1], c[2]])
        .collect();
    let gpu = Gpu::new(GpuOptions {
        validation: Validation::Required,
        ..Default::default()
    })
    .unwrap();
    let host = gpu.shade(&scene, &g, &plan).unwrap();
    assert!(gpu.take_validation_messages().is_empty());
    assert!(
        host.image.pixels == got,
        "the recorded frame differs from Gpu::shade"
    );
    drop(engine);
    for b in [
        out,
        kd,
        shininess,
        inputs.normals,
        inputs.positions,
        inputs.albedo,
    ] {
        app.destroy_buffer(b);
    }
    assert_quiet(&app);
}

// --- Image inputs and outputs ---

use illum::gpu::engine::{reconstruction_matrix, DepthInput, GpuImage, ImageFormat};
use illum::gpu::formats;
use renderer::images::DeviceImage;

/// One channel as an image of `format` holds it, and the values the shader reads
/// from it (the host's decoding, `illum::gpu::formats`).
fn encode(format: ImageFormat, values: &[[f32; 3]], normal: bool) -> (Vec<u8>, Vec<[f32; 3]>) {
    let mut bytes = Vec::new();
    let mut decoded = Vec::new();
    for v in values {
        match format {
            ImageFormat::Rgba32Float => {
                bytes.extend(bytemuck::bytes_of(&[v[0], v[1], v[2], 0.0]));
                decoded.push(*v);
            }
            ImageFormat::Rgba16Float => {
                let h = [v[0], v[1], v[2], 0.0].map(formats::f32_to_f16);
                bytes.extend(bytemuck::bytes_of(&h));
                decoded.push([0, 1, 2].map(|c| formats::f16_to_f32(h[c])));
            }
            ImageFormat::Rgb10A2Unorm => {
                assert!(normal);
                let t = formats::pack_rgb10a2_normal(*v);
                bytes.extend(t.to_le_bytes());
                decoded.push(formats::rgb10a2_normal(t));
            }
            ImageFormat::Rgba8Unorm => {
                let k = v.map(|c| (c.clamp(0.0, 1.0) * 255.0).round() as u8);
                bytes.extend([k[0], k[1], k[2], 255]);
                decoded.push(k.map(formats::unorm8));
            }
            ImageFormat::Rgba8Srgb => {
                let k = v.map(|c| {
                    let c = c.clamp(0.0, 1.0) as f64;
                    let e = if c <= 0.003_130_8 {
                        12.92 * c
                    } else {
                        1.055 * c.powf(1.0 / 2.4) - 0.055
                    };
                    (e * 255.0).round() as u8
                });
                bytes.extend([k[0], k[1], k[2], 255]);
                decoded.push(k.map(formats::srgb8));
            }
            ImageFormat::R32Float => {
                bytes.extend(v[0].to_le_bytes());
                decoded.push([v[0], 0.0, 0.0]);
            }
            other => panic!("no encoding for {other:?}"),
        }
    }
    (bytes, decoded)
}

/// A sampled image holding `bytes`, its copy recorded into `cb`.
fn image_with(
    app: &App,
    cb: vk::CommandBuffer,
    format: ImageFormat,
    bytes: &[u8],
    (w, h): (u32, u32),
    staging: &mut Vec<HostBuffer>,
) -> DeviceImage {
    let image = app.device_image(format, vk::ImageUsageFlags::SAMPLED, w, h);
    let mut buffer = app.host_buffer(bytes.len() as u64, vk::BufferUsageFlags::TRANSFER_SRC);
    bytemuck::cast_slice_mut::<f32, u8>(buffer.floats_mut())[..bytes.len()].copy_from_slice(bytes);
    app.fill_image(
        cb,
        &image,
        &buffer,
        vk::ImageLayout::SHADER_READ_ONLY_OPTIMAL,
    );
    staging.push(buffer);
    image
}

/// Formats of one image case: normals, positions (None: a buffer), albedo, the kd
/// layer and the shininess layer (None: no layer), the output (None: a buffer), and
/// whether the frame is split into pixel passes and light chunks.
struct Case {
    split: bool,
    normals: ImageFormat,
    positions: Option<ImageFormat>,
    albedo: ImageFormat,
    kd: Option<ImageFormat>,
    shininess: Option<ImageFormat>,
    output: Option<ImageFormat>,
}

/// The f16 a storage-image write may give for `v`: rounded either way (Vulkan leaves
/// the rounding of a conversion to a narrower float to the implementation).
fn f16_within_one_step(got: f32, v: f32) -> bool {
    let h = formats::f32_to_f16(v);
    let neighbours = [h.wrapping_sub(1), h, h.wrapping_add(1)].map(formats::f16_to_f32);
    neighbours.iter().any(|&n| n.to_bits() == got.to_bits()) || (got.is_nan() && v.is_nan())
}

/// Each input format, read from the caller's images by the record path, gives the
/// bits `Gpu::shade` gives on the values the host decodes them to (so the derived
/// bound holds for them as for f32 inputs), and an RGBA32F output image the same bits
/// as a buffer; an RGBA16F output is those values rounded to f16.
#[test]
fn every_image_format_shades_the_values_the_host_decodes() {
    use illum::gbuffer::{layer_bits, MaterialLayers};
    use ImageFormat::*;
    let (w, h) = (61, 37);
    let (scene, base) = eye_relative(w, h);
    let n = base.pixel_count();
    let kd_values: Vec<[f32; 3]> = (0..n)
        .map(|i| {
            [
                0.2 + (i % 7) as f32 * 0.1,
                0.5,
                0.05 + (i % 11) as f32 * 0.08,
            ]
        })
        .collect();
    let shininess_values: Vec<[f32; 3]> = (0..n)
        .map(|i| [1.0 + (i % 13) as f32 * 9.0, 0.0, 0.0])
        .collect();
    let cases = [
        Case {
            split: false,
            normals: Rgba32Float,
            positions: Some(Rgba32Float),
            albedo: Rgba32Float,
            kd: None,
            shininess: Some(R32Float),
            output: Some(Rgba32Float),
        },
        Case {
            split: false,
            normals: Rgba16Float,
            positions: Some(Rgba16Float),
            albedo: Rgba16Float,
            kd: Some(Rgba16Float),
            shininess: Some(Rgba16Float),
            output: Some(Rgba16Float),
        },
        Case {
            split: false,
            normals: Rgb10A2Unorm,
            positions: None,
            albedo: Rgba8Unorm,
            kd: Some(Rgba8Srgb),
            shininess: None,
            output: None,
        },
        Case {
            split: false,
            normals: Rgb10A2Unorm,
            positions: Some(Rgba32Float),
            albedo: Rgba8Srgb,
            kd: Some(Rgba8Unorm),
            shininess: None,
            output: Some(Rgba32Float),
        },
    ];
    // Both again in passes of 640 pixels (so later passes start mid-row) and chunks of
    // 2 lights (so later chunks read back what earlier ones wrote to the image).
    let cases = cases.into_iter().chain([
        Case {
            split: true,
            normals: Rgba16Float,
            positions: Some(Rgba32Float),
            albedo: Rgba8Srgb,
            kd: Some(Rgba8Unorm),
            shininess: Some(R32Float),
            output: Some(Rgba32Float),
        },
        Case {
            split: true,
            normals: Rgb10A2Unorm,
            positions: Some(Rgba16Float),
            albedo: Rgba16Float,
            kd: None,
            shininess: None,
            output: None,
        },
    ]);
    let split = (Some(640), Some(2));
    let app = App::new();
    // SAFETY: as in the first test.
    let whole = unsafe { Engine::from_raw(app.handles(), EngineOptions::new(), None) }.unwrap();
    // SAFETY: as above.
    let in_parts = unsafe {
        Engine::from_raw(
            app.handles(),
            EngineOptions::new().split(split.0, split.1),
            None,
        )
    }
    .unwrap();
    let gpu_whole = Gpu::new(GpuOptions {
        validation: Validation::Required,
        ..Default::default()
    })
    .unwrap();
    let gpu_in_parts = Gpu::new(GpuOptions {
        validation: Validation::Required,
        max_pixels_per_pass: split.0,
        max_lights_per_chunk: split.1,
        ..Default::default()
    })
    .unwrap();
    for case in cases {
        let (engine, gpu) = if case.split {
            (&in_parts, &gpu_in_parts)
        } else {
            (&whole, &gpu_whole)
        };
        let label = format!(
            "normals {:?}, positions {:?}, albedo {:?}, kd {:?}, shininess {:?}, output {:?}, split {}",
            case.normals, case.positions, case.albedo, case.kd, case.shininess, case.output, case.split
        );
        let sync = app.frame_sync();
        app.begin(&sync);
        let mut staging = Vec::new();
        let mut images = Vec::new();
        let (nb, normals) = encode(case.normals, base.normals(), true);
        images.push(image_with(
            &app,
            sync.cb,
            case.normals,
            &nb,
            (w, h),
            &mut staging,
        ));
        let (ab, albedo) = encode(case.albedo, base.albedo().unwrap(), false);
        images.push(image_with(
            &app,
            sync.cb,
            case.albedo,
            &ab,
            (w, h),
            &mut staging,
        ));
        let positions = match case.positions {
            Some(f) => {
                let (pb, p) = encode(f, base.positions().unwrap(), false);
                images.push(image_with(&app, sync.cb, f, &pb, (w, h), &mut staging));
                p
            }
            None => base.positions().unwrap().to_vec(),
        };
        let mut g = GBuffer::new(w, h, normals, Some(positions), Some(albedo)).unwrap();
        let mut layers = MaterialLayers::default();
        if let Some(f) = case.kd {
            let (kb, kd) = encode(f, &kd_values, false);
            images.push(image_with(&app, sync.cb, f, &kb, (w, h), &mut staging));
            layers.kd = Some(kd);
        }
        if let Some(f) = case.shininess {
            let (sb, f_values) = encode(f, &shininess_values, false);
            images.push(image_with(&app, sync.cb, f, &sb, (w, h), &mut staging));
            layers.shininess = Some(f_values.iter().map(|v| v[0]).collect());
        }
        if case.kd.is_some() || case.shininess.is_some() {
            g = g.with_materials(layers).unwrap();
        }
        let plan = Plan::for_description(&scene, g.description(), PlanOptions::new()).unwrap();
        let buffers = upload(&app, &scene, &g);
        let output_image = case.output.map(|f| {
            let image = app.device_image(f, vk::ImageUsageFlags::STORAGE, w, h);
            app.transition(
                sync.cb,
                &image,
                (
                    vk::ImageLayout::UNDEFINED,
                    vk::PipelineStageFlags::TOP_OF_PIPE,
                    vk::AccessFlags::empty(),
                ),
                (
                    vk::ImageLayout::GENERAL,
                    vk::PipelineStageFlags::COMPUTE_SHADER,
                    vk::AccessFlags::SHADER_WRITE,
                ),
            );
            image
        });
        let out_buffer = app.host_buffer(
            n as u64 * PIXEL_STRIDE,
            vk::BufferUsageFlags::STORAGE_BUFFER | vk::BufferUsageFlags::TRANSFER_DST,
        );
        let output: illum::gpu::engine::GpuInput = match &output_image {
            Some(i) => i.storage().into(),
            None => out_buffer.gpu().into(),
        };
        let mut inputs = GpuInputs::new(images[0].sampled(), output).albedo(images[1].sampled());
        let mut next = 2;
        inputs = match case.positions {
            Some(_) => {
                next += 1;
                inputs.positions(images[2].sampled())
            }
            None => inputs.positions(buffers.positions.gpu()),
        };
        if case.kd.is_some() {
            inputs = inputs.layer(layer_bits::KD, images[next].sampled());
            next += 1;
        }
        if case.shininess.is_some() {
            inputs = inputs.layer(layer_bits::SHININESS, images[next].sampled());
        }
        assert!(engine.prepare_inputs(&scene, &plan, &inputs).unwrap());
        // SAFETY: recording; the slot's last submission was waited for; every buffer
        // and image lives until after the fence below, in the layouts it names.
        let recorded = unsafe { engine.record(0, sync.cb, &scene, &plan, &inputs) }.unwrap();
        assert_eq!(recorded.recorded.dispatches > 1, case.split, "{label}");
        match &output_image {
            Some(i) => app.read_image(sync.cb, i, &out_buffer),
            None => app.output_to_host(sync.cb),
        }
        app.submit(&sync);
        app.destroy_sync(sync);
        let got: Vec<[f32; 3]> = match case.output {
            Some(Rgba16Float) => bytemuck::cast_slice::<f32, u16>(out_buffer.floats())
                .chunks_exact(4)
                .take(n)
                .map(|c| [0, 1, 2].map(|k| formats::f16_to_f32(c[k])))
                .collect(),
            _ => out_buffer
                .floats()
                .chunks_exact(4)
                .take(n)
                .map(|c| [c[0], c[1], c[2]])
                .collect(),
        };
        let host = gpu.shade(&scene, &g, &plan).unwrap();
        if case.output == Some(Rgba16Float) {
            for (i, (a, b)) in got.iter().zip(&host.image.pixels).enumerate() {
                for c in 0..3 {
                    assert!(
                        f16_within_one_step(a[c], b[c]),
                        "{label}: pixel {i}: {a:?} vs {b:?}"
                    );
                }
            }
        } else {
            assert!(
                host.image.pixels == got,
                "{label}: differs from Gpu::shade on the decoded values"
            );
            let check = compare::compare(&host.image, &reference::shade(&scene, &g));
            assert!(check.within_tolerance(), "{label}: {check:?}");
        }
        for i in images.into_iter().chain(output_image) {
            app.destroy_image(i);
        }
        for b in staging
            .into_iter()
            .chain([out_buffer, buffers.normals, buffers.albedo])
        {
            app.destroy_buffer(b);
        }
        app.destroy_buffer(buffers.positions);
        assert!(gpu.take_validation_messages().is_empty());
        assert_quiet(&app);
    }
    drop(whole);
    drop(in_parts);
    assert_quiet(&app);
}

/// Positions reconstructed from a D32 depth image and the inverse view-projection, the
/// eye folded into the matrix on the host in f64: within the reference's bound with
/// the derived reconstruction term, the reference reconstructing from the same depth
/// values in f64. The scene sits 1000 units from the origin, where world-space f32
/// positions would have lost the precision eye-relative ones keep.
#[test]
fn positions_from_depth_are_within_the_derived_bound() {
    use glam::{DMat4, DVec3, DVec4};
    use illum::tolerance;
    let (w, h) = (64, 40);
    let (scene, base) = eye_relative(w, h);
    let eye = DVec3::new(1000.0, 1.7, -1000.0);
    let view = DMat4::look_at_rh(eye, eye + DVec3::new(0.3, -0.25, -1.0), DVec3::Y);
    let (near, far) = (0.1, 100.0);
    let proj = DMat4::perspective_rh(50f64.to_radians(), w as f64 / h as f64, near, far);
    let flip = DMat4::from_scale(DVec3::new(1.0, -1.0, 1.0));
    let view_proj = flip * proj * view;
    let inverse = view_proj.inverse().to_cols_array_2d();
    let m = reconstruction_matrix(&inverse, eye.to_array(), w, h);
    let mm = DMat4::from_cols_array_2d(&m);
    // Depth along each pixel's centre ray at a distance from 0.5 to 80 units, stored
    // as f32; the positions and the bound from exactly those values.
    let mut depth = Vec::new();
    let mut positions = Vec::new();
    let mut rho = Vec::new();
    let mut worst_relative: f64 = 0.0;
    for y in 0..h {
        for x in 0..w {
            let centre = (x as f64 + 0.5, y as f64 + 0.5);
            let far_point = mm * DVec4::new(centre.0, centre.1, 1.0, 1.0);
            let dir = (far_point.truncate() / far_point.w).normalize();
            let t = 0.5 + 79.5 * ((x * 7 + y * 13) % 97) as f64 / 96.0;
            let clip = view_proj * (eye + t * dir).extend(1.0);
            let d = (clip.z / clip.w) as f32;
            depth.push(d);
            let v = [centre.0, centre.1, d as f64, 1.0];
            let q = mm * DVec4::from_array(v);
            let p = q.truncate() / q.w;
            positions.push(p.as_vec3().to_array());
            let e = tolerance::depth_reconstruction(&m, v);
            assert!(e.is_finite(), "pixel ({x}, {y})");
            worst_relative = worst_relative.max(e / p.length());
            // The G-buffer holds p rounded to f32: u·|p| more.
            rho.push(e / p.length() + tolerance::U);
        }
    }
    let g = GBuffer::new(
        w,
        h,
        base.normals().to_vec(),
        Some(positions),
        base.albedo().map(<[_]>::to_vec),
    )
    .unwrap();
    let plan = Plan::for_description(&scene, g.description(), PlanOptions::new()).unwrap();
    assert!(plan.reads_positions());
    let app = App::new();
    // SAFETY: as in the first test.
    let engine = unsafe { Engine::from_raw(app.handles(), EngineOptions::new(), None) }.unwrap();
    let buffers = upload(&app, &scene, &g);
    let out = app.host_buffer(
        g.pixel_count() as u64 * PIXEL_STRIDE,
        vk::BufferUsageFlags::STORAGE_BUFFER,
    );
    let sync = app.frame_sync();
    app.begin(&sync);
    let mut staging = Vec::new();
    let depth_image = image_with(
        &app,
        sync.cb,
        ImageFormat::D32Float,
        bytemuck::cast_slice(&depth),
        (w, h),
        &mut staging,
    );
    let inputs = GpuInputs::new(buffers.normals.gpu(), out.gpu())
        .albedo(buffers.albedo.gpu())
        .depth(DepthInput {
            depth: depth_image.sampled(),
            inverse_view_projection: inverse,
            eye: eye.to_array(),
        });
    // A depth image of another size is a typed error naming it.
    let wrong = GpuInputs::new(buffers.normals.gpu(), out.gpu())
        .albedo(buffers.albedo.gpu())
        .depth(DepthInput {
            depth: GpuImage::sampled(depth_image.view, ImageFormat::D32Float, w + 1, h),
            inverse_view_projection: inverse,
            eye: eye.to_array(),
        });
    // SAFETY: recording; nothing is recorded on error.
    let err = unsafe { engine.record(0, sync.cb, &scene, &plan, &wrong) }.unwrap_err();
    assert!(
        matches!(err, illum::Error::GpuInput { input: "depth", .. }),
        "{err}"
    );
    // So is a format a channel is not read in (8-bit normals).
    let wrong = GpuInputs::new(
        GpuImage::sampled(depth_image.view, ImageFormat::Rgba8Unorm, w, h),
        out.gpu(),
    )
    .albedo(buffers.albedo.gpu())
    .depth(inputs.depth.unwrap());
    // SAFETY: recording; nothing is recorded on error.
    let err = unsafe { engine.record(0, sync.cb, &scene, &plan, &wrong) }.unwrap_err();
    assert!(
        matches!(
            err,
            illum::Error::GpuInput {
                input: "normals",
                ..
            }
        ),
        "{err}"
    );
    // And an output image not in GENERAL, where storage images must be.
    let wrong = GpuInputs::new(
        buffers.normals.gpu(),
        GpuImage::sampled(depth_image.view, ImageFormat::Rgba32Float, w, h),
    )
    .albedo(buffers.albedo.gpu())
    .depth(inputs.depth.unwrap());
    // SAFETY: recording; nothing is recorded on error.
    let err = unsafe { engine.record(0, sync.cb, &scene, &plan, &wrong) }.unwrap_err();
    assert!(
        matches!(
            err,
            illum::Error::GpuInput {
                input: "output",
                ..
            }
        ),
        "{err}"
    );
    // SAFETY: recording; the slot is fresh; everything lives until after the fence.
    unsafe { engine.record(0, sync.cb, &scene, &plan, &inputs) }.unwrap();
    app.output_to_host(sync.cb);
    app.submit(&sync);
    app.destroy_sync(sync);
    let image = illum::Image {
        width: w,
        height: h,
        pixels: out
            .floats()
            .chunks_exact(4)
            .map(|c| [c[0], c[1], c[2]])
            .collect(),
    };
    let reference = reference::shade_with_position_error(&scene, &g, &rho);
    let check = compare::compare(&image, &reference);
    assert!(check.within_tolerance(), "{check:?}");
    // The term is of the order the docs give, γ(5)·z/n (z/n up to 800 here).
    assert!(
        worst_relative > 10.0 * tolerance::U && worst_relative < 1e-3,
        "{worst_relative}"
    );
    // How much the term matters: on lavapipe this image is outside the bound without
    // it (ratio above 1), so the check above holds the term to account.
    let plain = compare::compare(&image, &reference::shade(&scene, &g));
    eprintln!(
        "depth: worst relative reconstruction bound {worst_relative:.3e}; bound ratio {:.3} \
         with the term, {:.3} without",
        check.max_bound_ratio, plain.max_bound_ratio
    );
    drop(engine);
    app.destroy_image(depth_image);
    for b in staging
        .into_iter()
        .chain([out, buffers.normals, buffers.positions, buffers.albedo])
    {
        app.destroy_buffer(b);
    }
    assert_quiet(&app);
}
