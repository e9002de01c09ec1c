//! The deferred renderer's frame loop with illum as its lighting pass: per frame, the
//! G-buffer pass and illum's shading recorded into one command buffer, several frames
//! in flight, a moving light; then the last frame checked against the f64 reference
//! computed from the G-buffer it read, and both paths timed side by side.

use std::time::Instant;

use glam::DVec3;
use illum::ash::vk;
use illum::cpu::reference;
use illum::gpu::engine::{Engine, EngineOptions, GpuInputs};
use illum::gpu::{Gpu, GpuOptions, Validation};
use illum::scene::Light;
use illum::{compare, Backend, GBuffer, GBufferDesc, Plan, PlanOptions, Scene};
use serde::Serialize;

use super::raster::{self, Raster};
use super::App;

pub struct Options {
    pub width: u32,
    pub height: u32,
    /// Lights: the demo's three, then point lights on a ring.
    pub lights: usize,
    pub frames: usize,
    pub frames_in_flight: usize,
    /// Repeats of each timed path.
    pub repeats: usize,
}

impl Default for Options {
    fn default() -> Self {
        Options {
            width: 640,
            height: 360,
            lights: 3,
            frames: 8,
            frames_in_flight: 2,
            repeats: 7,
        }
    }
}

#[derive(Debug, Serialize)]
pub struct Report {
    pub frames: usize,
    pub frames_in_flight: usize,
    pub width: u32,
    pub height: u32,
    pub lights: usize,
    pub device: String,
    pub within_tolerance: bool,
    pub max_rel_err: f64,
    pub max_bound_ratio: f64,
    pub validation_messages: usize,
    pub sync_validation: bool,
    pub allocations_after_warmup: u64,
    pub ms_per_frame_recorded: f64,
    pub ms_per_frame_host_path: f64,
    pub dispatches_per_frame: usize,
    /// Background pixels of the G-buffer (the rest are surface).
    pub background_pixels: u64,
    /// Whether `Gpu::shade` on the same G-buffer gave the same bits.
    pub matches_host_path: bool,
    #[serde(skip)]
    pub messages: Vec<String>,
}

impl Report {
    pub fn passed(&self) -> bool {
        self.within_tolerance
            && self.validation_messages == 0
            && self.sync_validation
            && self.matches_host_path
    }
}

/// The demo's scene seen from the origin: the renderer renders camera-relative, so
/// the positions it writes are already the eye-relative ones illum reads, and the
/// G-buffer read back for the reference holds exactly what illum shaded.
fn scene(lights: usize, eye: DVec3) -> Scene {
    let mut s = illum::demo::default_scene(1, 1).0;
    for k in s.lights.len()..lights {
        let a = k as f64 * 2.399_963; // the golden angle: a ring without repeats
        let mut l = s.lights[1].clone();
        if let Light::Point { position, .. } = &mut l {
            *position = [3.0 * a.cos(), 0.4 + (k % 5) as f64 * 0.4, 3.0 * a.sin()];
        }
        l.emitter_mut().intensity = 0.15;
        s.lights.push(l);
    }
    for l in &mut s.lights {
        if let Light::Point { position, .. } = l {
            *position = (DVec3::from_array(*position) - eye).to_array();
        }
    }
    s.eye = [0.0; 3];
    s
}

fn at_frame(base: &Scene, f: usize) -> Scene {
    let mut s = base.clone();
    if let Some(Light::Point { position, .. }) = s.lights.get_mut(1) {
        position[0] += 1.5 * (f as f64 * 0.7).sin();
    }
    s
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

/// Runs the loop and the checks.
pub fn run(o: &Options) -> Report {
    let app = App::new();
    let eye = DVec3::from_array(illum::demo::default_scene(1, 1).0.eye);
    let base = scene(o.lights, eye);
    let desc = GBufferDesc {
        width: o.width,
        height: o.height,
        layers: 0,
    };
    // SAFETY: the app's handles, its device created with `requirements()`; every
    // frame's fence is waited for before the engine drops, and the engine drops before
    // the app destroys its device.
    let engine = unsafe {
        Engine::from_raw(
            app.handles(),
            EngineOptions::new().frames_in_flight(o.frames_in_flight),
            None,
        )
    }
    .expect("illum on the renderer's device");
    let raster = Raster::new(&app, o.width, o.height, eye);
    let frames: Vec<_> = (0..o.frames_in_flight)
        .map(|_| raster.frame(&app))
        .collect();
    let outputs: Vec<_> = (0..o.frames_in_flight)
        .map(|_| {
            app.host_buffer(
                o.width as u64 * o.height as u64 * 16,
                vk::BufferUsageFlags::STORAGE_BUFFER,
            )
        })
        .collect();
    let sync: Vec<_> = (0..o.frames_in_flight).map(|_| app.frame_sync()).collect();
    let first_plan = Plan::for_description(&base, desc, PlanOptions::new()).expect("valid scene");
    engine.prepare(&base, &first_plan).expect("pipelines ready");

    let mut push = Vec::with_capacity(80);
    push.extend_from_slice(bytemuck::cast_slice(&raster::view_proj(
        eye, o.width, o.height,
    )));
    push.extend_from_slice(bytemuck::cast_slice(&[
        eye.x as f32,
        eye.y as f32,
        eye.z as f32,
        0.0,
    ]));
    let mut warm = None;
    let mut last = None;
    let mut dispatches = 0;
    for f in 0..o.frames {
        let slot = f % o.frames_in_flight;
        let s = at_frame(&base, f);
        let plan = Plan::for_description(&s, desc, PlanOptions::new()).expect("valid scene");
        let cb = sync[slot].cb;
        app.begin(&sync[slot]);
        raster.record(&app, cb, &frames[slot], &push);
        // The contract's "before": the copies' writes visible to the shading, and the
        // last frame's shading of this output finished before it is written again.
        app.barrier(
            cb,
            (
                vk::PipelineStageFlags::TRANSFER | vk::PipelineStageFlags::COMPUTE_SHADER,
                vk::AccessFlags::TRANSFER_WRITE | vk::AccessFlags::SHADER_WRITE,
            ),
            (
                vk::PipelineStageFlags::COMPUTE_SHADER,
                vk::AccessFlags::SHADER_READ | vk::AccessFlags::SHADER_WRITE,
            ),
        );
        let g = &frames[slot].gbuffer;
        let inputs = GpuInputs::new(g[0].gpu(), outputs[slot].gpu())
            .positions(g[1].gpu())
            .albedo(g[2].gpu());
        // SAFETY: `cb` is recording outside the render pass; the slot's fence was
        // waited for in `begin`; every buffer lives until after the last wait.
        let recorded = unsafe { engine.record(slot, cb, &s, &plan, &inputs) }.expect("recorded");
        dispatches = recorded.recorded.dispatches;
        // The contract's "after": the host reads the output and the G-buffer copies.
        app.barrier(
            cb,
            (
                vk::PipelineStageFlags::COMPUTE_SHADER | vk::PipelineStageFlags::TRANSFER,
                vk::AccessFlags::SHADER_WRITE | vk::AccessFlags::TRANSFER_WRITE,
            ),
            (vk::PipelineStageFlags::HOST, vk::AccessFlags::HOST_READ),
        );
        app.submit(&sync[slot]);
        if f == 0 {
            warm = Some(engine.device_allocations());
        }
        last = Some((s, plan, slot));
    }
    let (s, plan, slot) = last.expect("at least one frame");
    let wait = |k: usize| {
        // SAFETY: the slot's fence, of this device.
        unsafe { app.device.wait_for_fences(&[sync[k].fence], true, u64::MAX) }.unwrap()
    };
    (0..o.frames_in_flight).for_each(wait);
    let allocations_after_warmup = engine.device_allocations() - warm.unwrap_or(0);

    let g = read_gbuffer(&frames[slot].gbuffer, o.width, o.height);
    let got = illum::Image {
        width: o.width,
        height: o.height,
        pixels: outputs[slot]
            .floats()
            .chunks_exact(4)
            .map(|c| [c[0], c[1], c[2]])
            .collect(),
    };
    let check = compare::compare(&got, &reference::shade(&s, &g));

    // Timing, side by side on the same G-buffer and scene: the recorded dispatches
    // alone (their own submission, waited for), then the host path.
    let mut recorded_ms = Vec::new();
    for _ in 0..o.repeats {
        let t = Instant::now();
        app.begin(&sync[slot]);
        let gb = &frames[slot].gbuffer;
        let inputs = GpuInputs::new(gb[0].gpu(), outputs[slot].gpu())
            .positions(gb[1].gpu())
            .albedo(gb[2].gpu());
        // SAFETY: as in the loop; the barrier before orders it after the last frame.
        unsafe {
            app.barrier(
                sync[slot].cb,
                (
                    vk::PipelineStageFlags::COMPUTE_SHADER,
                    vk::AccessFlags::SHADER_WRITE,
                ),
                (
                    vk::PipelineStageFlags::COMPUTE_SHADER,
                    vk::AccessFlags::SHADER_WRITE,
                ),
            );
            engine.record(slot, sync[slot].cb, &s, &plan, &inputs)
        }
        .expect("recorded");
        app.submit(&sync[slot]);
        wait(slot);
        recorded_ms.push(t.elapsed().as_secs_f64() * 1e3);
    }
    let (host_ms, host_image) = host_path(&s, &g, &plan, o.repeats);

    for sy in sync {
        app.destroy_sync(sy);
    }
    drop(engine);
    for f in frames {
        raster.destroy_frame(&app, f);
    }
    for b in outputs {
        app.destroy_buffer(b);
    }
    raster.destroy(&app);
    let messages = app.take_messages();
    Report {
        frames: o.frames,
        frames_in_flight: o.frames_in_flight,
        width: o.width,
        height: o.height,
        lights: s.lights.len(),
        device: device_name(&app),
        within_tolerance: check.within_tolerance(),
        max_rel_err: check.max_rel_err,
        max_bound_ratio: check.max_bound_ratio,
        validation_messages: messages.len(),
        sync_validation: app.sync_validation,
        allocations_after_warmup,
        ms_per_frame_recorded: median(recorded_ms),
        ms_per_frame_host_path: host_ms,
        dispatches_per_frame: dispatches,
        background_pixels: g.diagnostics().background_pixels,
        matches_host_path: host_image == got.pixels,
        messages,
    }
}

/// The G-buffer the renderer wrote, read back from illum's input buffers.
fn read_gbuffer(b: &[super::HostBuffer; 3], width: u32, height: u32) -> GBuffer {
    let xyz = |h: &super::HostBuffer| -> Vec<[f32; 3]> {
        h.floats()
            .chunks_exact(4)
            .map(|c| [c[0], c[1], c[2]])
            .collect()
    };
    GBuffer::new(
        width,
        height,
        xyz(&b[0]),
        Some(xyz(&b[1])),
        Some(xyz(&b[2])),
    )
    .expect("sizes match")
}

/// Median ms of `Gpu::shade` on the same G-buffer and scene (its own device, under
/// validation like the recorded path), and its image.
fn host_path(s: &Scene, g: &GBuffer, plan: &Plan, repeats: usize) -> (f64, Vec<[f32; 3]>) {
    let gpu = Gpu::new(GpuOptions {
        validation: Validation::Required,
        ..Default::default()
    })
    .expect("the host path's device");
    let plan = Plan::for_description(s, g.description(), plan.options()).expect("valid");
    let image = gpu.shade(s, g, &plan).expect("warm-up").image.pixels;
    let times = (0..repeats)
        .map(|_| {
            let t = Instant::now();
            gpu.shade(s, g, &plan).expect("host path");
            t.elapsed().as_secs_f64() * 1e3
        })
        .collect();
    assert!(gpu.take_validation_messages().is_empty());
    (median(times), image)
}

fn device_name(app: &App) -> String {
    // SAFETY: plain query on the app's live instance.
    let props = unsafe { app.instance.get_physical_device_properties(app.physical) };
    props
        .device_name_as_c_str()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_default()
}
