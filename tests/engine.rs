//! The record path on a renderer's own device (lavapipe in CI): illum wrapped around the
//! test's ash instance and device, recording into the test's command buffers with
//! frames in flight, under validation with synchronisation validation on. Any message
//! fails the test.

#[path = "../examples/renderer/mod.rs"]
mod renderer;

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;

use illum::ash::vk;
use illum::cpu::reference;
use illum::gpu::engine::{Destroy, Engine, EngineOptions, GpuInputs};
use illum::gpu::{Gpu, GpuOptions, Validation};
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

/// The renderer's G-buffer buffers, written the way its own pass would.
struct Inputs {
    normals: HostBuffer,
    positions: HostBuffer,
    albedo: HostBuffer,
}

fn upload(app: &App, scene: &Scene, g: &GBuffer) -> Inputs {
    let bytes = g.pixel_count() as u64 * PIXEL_STRIDE;
    let usage = vk::BufferUsageFlags::STORAGE_BUFFER;
    let mut i = Inputs {
        normals: app.host_buffer(bytes, usage),
        positions: app.host_buffer(bytes, usage),
        albedo: app.host_buffer(bytes, usage),
    };
    pack::fill_normals(i.normals.floats_mut(), g);
    pack::fill_positions(i.positions.floats_mut(), g, scene.eye);
    pack::fill_rgb(i.albedo.floats_mut(), g, g.albedo());
    i
}

fn assert_quiet(app: &App) {
    let messages = app.take_messages();
    assert!(
        messages.is_empty(),
        "{} validation message(s):\n{}",
        messages.len(),
        messages.join("\n")
    );
}

#[test]
fn frames_in_flight_match_the_host_path_bit_for_bit() {
    let (scene, g) = illum::demo::default_scene(97, 61);
    assert_eq!(frames_in_flight(&scene, &g), 1);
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
    assert_eq!(frames_in_flight(&scene, &g), 2);
}

/// Shades moving-light frames of `scene` over three frame slots on the test's own
/// device, checks the last against `Gpu::shade` (bit for bit) and the reference, and
/// returns the dispatches of a frame.
fn frames_in_flight(scene: &Scene, g: &GBuffer) -> usize {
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
            EngineOptions::new().frames_in_flight(SLOTS),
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
        let gpu_inputs = GpuInputs::new(inputs.normals.gpu(), outputs[slot].gpu())
            .positions(inputs.positions.gpu())
            .albedo(inputs.albedo.gpu());
        // SAFETY: the command buffer is recording; the slot's fence was waited for in
        // `begin`; the buffers live until the end of the test, after the last wait.
        let recorded =
            unsafe { engine.record(slot, sync[slot].cb, &s, &plan, &gpu_inputs) }.unwrap();
        dispatches = recorded.recorded.dispatches;
        assert_eq!(recorded.recorded.barriers, dispatches - 1);
        // The contract's "after": the output was written by the compute shader; the
        // host reads it after the fence.
        app.barrier(
            sync[slot].cb,
            (
                vk::PipelineStageFlags::COMPUTE_SHADER,
                vk::AccessFlags::SHADER_WRITE,
            ),
            (vk::PipelineStageFlags::HOST, vk::AccessFlags::HOST_READ),
        );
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
    for b in outputs
        .into_iter()
        .chain([inputs.normals, inputs.positions, inputs.albedo])
    {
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
    let gpu_inputs = GpuInputs::new(inputs.normals.gpu(), out.gpu())
        .positions(inputs.positions.gpu())
        .albedo(inputs.albedo.gpu());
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
    let gpu_inputs = GpuInputs::new(inputs.normals.gpu(), out.gpu())
        .positions(inputs.positions.gpu())
        .albedo(inputs.albedo.gpu())
        .layer(layer_bits::KD, kd.gpu())
        .layer(layer_bits::SHININESS, shininess.gpu());
    let sync = app.frame_sync();
    app.begin(&sync);
    // Without the shininess layer the plan's input is missing: a typed error.
    let short = GpuInputs::new(inputs.normals.gpu(), out.gpu())
        .positions(inputs.positions.gpu())
        .albedo(inputs.albedo.gpu())
        .layer(layer_bits::KD, kd.gpu());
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
    app.barrier(
        sync.cb,
        (
            vk::PipelineStageFlags::COMPUTE_SHADER,
            vk::AccessFlags::SHADER_WRITE,
        ),
        (vk::PipelineStageFlags::HOST, vk::AccessFlags::HOST_READ),
    );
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
