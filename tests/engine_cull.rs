//! Tiled culling on the GPU for the record path (lavapipe, validation with
//! synchronisation validation on; any message fails the test): ranged point and spot
//! lights with glTF and OpenGL falloffs, some behind the surfaces, over buffer inputs,
//! image inputs and positions reconstructed from depth. The culled image is the
//! unculled one bit for bit, and the lists do cull (the GPU's own pair counts).

mod common;
mod engine_common;
#[path = "../examples/renderer/mod.rs"]
mod renderer;

use common::assert_same_bits;
use engine_common::{assert_quiet, eye_relative, upload};
use illum::ash::vk;
use illum::gpu::engine::{
    reconstruction_matrix, DepthInput, Engine, EngineOptions, GpuInputs, ImageFormat, PairCounts,
    RecordedFrame,
};
use illum::kernel::layout::PIXEL_STRIDE;
use illum::scene::{Attenuation, Emitter, Falloff, Light, Rgb, Spot};
use illum::{GBuffer, Plan, PlanOptions, Scene, SumScheme};
use renderer::images::DeviceImage;
use renderer::{App, HostBuffer};

/// `count` small ranged lights near surface pixels of `g` (every third behind its
/// surface), cycling through glTF and OpenGL attenuation, with and without a range, a
/// glTF window alone, and both kinds of spot.
fn ranged_lights(g: &GBuffer, count: usize) -> Vec<Light> {
    let positions = g.positions().unwrap();
    let surface: Vec<usize> = (0..g.pixel_count())
        .filter(|&i| g.normals()[i] != [0.0; 3])
        .collect();
    (0..count)
        .map(|k| {
            let i = surface[(k * 7919 + 13) % surface.len()];
            let p = glam::DVec3::from_array(positions[i].map(f64::from));
            let n = glam::DVec3::from_array(g.normals()[i].map(f64::from)).normalize();
            let side = if k % 3 == 2 { -0.15 } else { 0.15 };
            let position = (p + side * n).to_array();
            let spot_direction = (-n).to_array();
            let (attenuation, spot, range) = match k % 5 {
                0 => (Attenuation::Gltf { range: Some(0.5) }, None, None),
                1 => (
                    Attenuation::OpenGl {
                        constant: 1.0,
                        linear: 0.5,
                        quadratic: 2.0,
                    },
                    None,
                    Some(0.4),
                ),
                2 => (
                    Attenuation::Gltf { range: Some(0.6) },
                    Some(Spot::Gltf {
                        direction: spot_direction,
                        inner_deg: 20.0,
                        outer_deg: 50.0,
                    }),
                    Some(0.45),
                ),
                3 => (
                    Attenuation::OpenGl {
                        constant: 0.5,
                        linear: 0.0,
                        quadratic: 1.0,
                    },
                    Some(Spot::OpenGl {
                        direction: spot_direction,
                        cutoff_deg: 60.0,
                        exponent: 4.0,
                    }),
                    Some(0.5),
                ),
                _ => (Attenuation::Gltf { range: None }, None, Some(0.35)),
            };
            Light::Point {
                position,
                emitter: Emitter {
                    color: Rgb([1.0, 0.8 + 0.05 * (k % 4) as f64, 0.6]),
                    intensity: 0.05,
                    ..Default::default()
                },
                falloff: Falloff {
                    attenuation,
                    spot,
                    range,
                },
            }
        })
        .collect()
}

/// What one recorded frame gave.
struct Frame {
    pixels: Vec<[f32; 3]>,
    recorded: RecordedFrame,
    counts: Option<PairCounts>,
}

/// Records `inputs` (writing `out`) with `engine` under a plan made with `options` in
/// two frames of one slot, checks that the second allocated nothing, and returns the
/// second.
fn shade(
    app: &App,
    engine: &Engine,
    (scene, g, options): (&Scene, &GBuffer, PlanOptions),
    inputs: &GpuInputs,
    out: &HostBuffer,
) -> Frame {
    let plan = Plan::for_description(scene, g.description(), options).unwrap();
    engine.prepare_inputs(scene, &plan, inputs).unwrap();
    let sync = app.frame_sync();
    let mut warm = None;
    let mut recorded = None;
    for _ in 0..2 {
        app.begin(&sync);
        // SAFETY: the command buffer is recording; the slot's fence was waited for in
        // `begin`; every buffer and image lives until after the last wait.
        recorded = Some(unsafe { engine.record(0, sync.cb, scene, &plan, inputs) }.unwrap());
        app.output_to_host(sync.cb);
        app.submit(&sync);
        let now = engine.device_allocations();
        assert!(
            warm.is_none_or(|w| w == now),
            "a warm frame slot allocated device memory"
        );
        warm = Some(now);
    }
    app.destroy_sync(sync);
    Frame {
        pixels: out
            .floats()
            .chunks_exact(4)
            .take(g.pixel_count())
            .map(|c| [c[0], c[1], c[2]])
            .collect(),
        recorded: recorded.unwrap(),
        counts: engine.pair_counts(0),
    }
}

/// Shades `inputs` culled and unculled on the app's device, with production's plan
/// and with every sum scheme; asserts the images are the same bits and the culled
/// lists left pairs out, and returns the counts of production's culled frame.
fn culled_matches_unculled(
    app: &App,
    scene: &Scene,
    g: &GBuffer,
    inputs: &dyn Fn(&HostBuffer) -> GpuInputs,
    options: EngineOptions,
) -> PairCounts {
    let production = (scene, g, PlanOptions::new());
    let counts = culled_matches_unculled_with(app, production, inputs, options.clone());
    for sums in SumScheme::ALL {
        let plan = PlanOptions::new().sums(sums);
        let with = culled_matches_unculled_with(app, (scene, g, plan), inputs, options.clone());
        // Which tiles find the pool full depends on the order the device runs them in.
        if counts.overflowed_tiles == 0 {
            assert_eq!(with.evaluated, counts.evaluated, "{sums:?}");
        }
    }
    counts
}

/// [`culled_matches_unculled`] under a plan made with one set of options.
fn culled_matches_unculled_with(
    app: &App,
    (scene, g, plan): (&Scene, &GBuffer, PlanOptions),
    inputs: &dyn Fn(&HostBuffer) -> GpuInputs,
    options: EngineOptions,
) -> PairCounts {
    let bytes = g.pixel_count() as u64 * PIXEL_STRIDE;
    let usage = vk::BufferUsageFlags::STORAGE_BUFFER;
    let (out_culled, out_unculled) = (app.host_buffer(bytes, usage), app.host_buffer(bytes, usage));
    // SAFETY: the handles are the app's, created with `requirements()`; the engines
    // drop (after every fence was waited for) before the app destroys its device.
    let culling = unsafe { Engine::from_raw(app.handles(), options, None) }.unwrap();
    // SAFETY: as above.
    let plain =
        unsafe { Engine::from_raw(app.handles(), EngineOptions::new().gpu_culling(false), None) }
            .unwrap();
    let culled = shade(
        app,
        &culling,
        (scene, g, plan),
        &inputs(&out_culled),
        &out_culled,
    );
    let unculled = shade(
        app,
        &plain,
        (scene, g, plan),
        &inputs(&out_unculled),
        &out_unculled,
    );
    assert!(
        culled.recorded.variant.culled,
        "{}",
        culled.recorded.variant
    );
    assert!(!unculled.recorded.variant.culled);
    assert_eq!(culled.recorded.variant.sums, unculled.recorded.variant.sums);
    if let Some(sums) = plan.sums {
        assert_eq!(culled.recorded.variant.sums, sums);
    }
    assert!(unculled.counts.is_none());
    // Bounds, group assignment, tile assignment, shading, a barrier after each of the
    // first three.
    assert_eq!(culled.recorded.recorded.dispatches, 4);
    assert_eq!(culled.recorded.recorded.barriers, 3);
    assert_same_bits(
        &culled.pixels,
        &unculled.pixels,
        &format!("{}: culled and unculled", culled.recorded.variant),
    );
    let counts = culled.counts.expect("the culled frame's pair counts");
    let surface = g.normals().iter().filter(|n| **n != [0.0; 3]).count() as u64;
    assert_eq!(counts.total, surface * scene.lights.len() as u64);
    assert!(
        counts.evaluated < counts.total,
        "nothing culled: {counts:?}"
    );
    assert!(culled.pixels.iter().flatten().any(|&c| c > 0.0));
    drop((culling, plain));
    app.destroy_buffer(out_culled);
    app.destroy_buffer(out_unculled);
    counts
}

fn with_lights(scene: &Scene, g: &GBuffer, count: usize) -> Scene {
    let mut s = scene.clone();
    s.lights.extend(ranged_lights(g, count));
    s
}

#[test]
fn buffer_inputs_culled_on_the_gpu_are_bit_identical_and_cull() {
    let app = App::new();
    assert!(app.sync_validation, "VK_EXT_validation_features is missing");
    let (scene, g) = eye_relative(83, 50);
    let scene = with_lights(&scene, &g, 300);
    let b = upload(&app, &scene, &g);
    let inputs = |out: &HostBuffer| b.gpu_inputs(out);
    let counts = culled_matches_unculled(&app, &scene, &g, &inputs, EngineOptions::new());
    assert_eq!(counts.overflowed_tiles, 0, "{counts:?}");
    assert_eq!(counts.overflowed_groups, 0, "{counts:?}");
    eprintln!("buffers: {counts:?}");
    // Lists that overflow their region get every light: still the same image.
    let small = culled_matches_unculled(
        &app,
        &scene,
        &g,
        &inputs,
        EngineOptions::new().max_lights_per_tile(4),
    );
    assert_eq!(small.capacity, 4);
    assert!(small.overflowed_tiles > 0, "{small:?}");
    assert!(small.evaluated > counts.evaluated, "{small:?} {counts:?}");
    eprintln!("overflowing lists: {small:?}");
    for x in b.into_buffers() {
        app.destroy_buffer(x);
    }
    assert_quiet(&app);
}

/// Many small lights over an image of several groups of tiles: each group's list is a
/// small part of the lights, and the tiles' lists are taken from it. The groups' lists
/// take their regions from the pool first: at 1 entry a tile (537 of 17 x 9 tiles and
/// their 3 x 2 groups), they still fit while tiles overflow; over 9 x 9 tiles (2 x 2
/// groups, 337 entries) they do not all fit, and the groups that find the pool full
/// test every light, as with one level (at least one: their lists together are longer
/// than the pool; not all four: each is at most the 300 lights, which the empty pool
/// takes). Every time the same image.
#[test]
fn group_lists_of_many_small_lights_are_bit_identical_and_cull() {
    let app = App::new();
    assert!(app.sync_validation, "VK_EXT_validation_features is missing");
    let counts = |w: u32, h: u32, options: EngineOptions| {
        let (scene, g) = eye_relative(w, h);
        let scene = with_lights(&scene, &g, 300);
        let b = upload(&app, &scene, &g);
        let inputs = |out: &HostBuffer| b.gpu_inputs(out);
        let capacity = options.max_lights_per_tile;
        let counts =
            culled_matches_unculled_with(&app, (&scene, &g, PlanOptions::new()), &inputs, options);
        eprintln!("{w}x{h}, capacity {capacity:?}: {counts:?}");
        for x in b.into_buffers() {
            app.destroy_buffer(x);
        }
        counts
    };
    let roomy = counts(260, 140, EngineOptions::new());
    let tiles_full = counts(260, 140, EngineOptions::new().max_lights_per_tile(1));
    let groups_full = counts(144, 144, EngineOptions::new().max_lights_per_tile(1));
    assert_eq!(roomy.overflowed_groups, 0, "{roomy:?}");
    assert!(roomy.evaluated * 10 < roomy.total, "{roomy:?}");
    assert_eq!(tiles_full.capacity, 1);
    assert_eq!(tiles_full.overflowed_groups, 0, "{tiles_full:?}");
    assert!(tiles_full.overflowed_tiles > 0, "{tiles_full:?}");
    assert!(
        tiles_full.evaluated > roomy.evaluated,
        "{tiles_full:?} {roomy:?}"
    );
    assert!(
        (1..4).contains(&groups_full.overflowed_groups),
        "{groups_full:?}"
    );
    assert_quiet(&app);
}

/// A 64×48 G-buffer whose every 16×16 tile holds two surfaces, columns alternating
/// between a near wall (1 from the eye) and a far one (8 from it), facing the eye, and
/// small glTF-ranged lights (range 0.3) just in front of the far wall only: a tile's
/// 2D box spans both walls, so it keeps every light of its far pixels for its near ones
/// too, while its depth clusters keep the walls apart.
fn two_walls() -> (Scene, GBuffer) {
    let (width, height) = (64u32, 48u32);
    let (mut scene, _) = illum::demo::default_scene(width, height);
    scene.eye = [0.0; 3];
    let mut normals = Vec::new();
    let mut positions = Vec::new();
    for y in 0..height {
        for x in 0..width {
            let depth = if x % 2 == 0 { 1.0 } else { 8.0 };
            let (u, v) = (
                x as f32 / width as f32 - 0.5,
                y as f32 / height as f32 - 0.5,
            );
            positions.push([u * depth, v * depth, -depth]);
            normals.push([0.0, 0.0, 1.0]);
        }
    }
    let albedo = vec![[0.8, 0.7, 0.6]; (width * height) as usize];
    let g = GBuffer::new(
        width,
        height,
        normals,
        Some(positions.clone()),
        Some(albedo),
    )
    .unwrap();
    scene.lights.retain(|l| !matches!(l, Light::Point { .. }));
    for k in 0..200usize {
        let p = positions[(k * 7919 + 13) % positions.len()];
        let p = if p[2] > -2.0 {
            // A near pixel: the far wall's point behind it.
            [p[0] * 8.0, p[1] * 8.0, -8.0]
        } else {
            p
        };
        scene.lights.push(Light::Point {
            position: [p[0] as f64, p[1] as f64, p[2] as f64 + 0.1],
            emitter: Emitter {
                color: Rgb([1.0, 0.9, 0.8]),
                intensity: 0.05,
                ..Default::default()
            },
            falloff: Falloff {
                attenuation: Attenuation::Gltf { range: Some(0.3) },
                spot: None,
                range: None,
            },
        });
    }
    (scene, g)
}

/// Σ over 16×16 tiles of surface pixels × lights whose range reaches the tile's box
/// (exact, without the GPU's margins): what lists per 2D tile would evaluate.
fn pairs_per_2d_tile(scene: &Scene, g: &GBuffer) -> u64 {
    let positions = g.positions().unwrap();
    let (w, h) = (g.width() as usize, g.height() as usize);
    let mut pairs = 0;
    for ty in (0..h).step_by(16) {
        for tx in (0..w).step_by(16) {
            let (mut lo, mut hi) = (glam::DVec3::splat(f64::MAX), glam::DVec3::splat(f64::MIN));
            let mut surface = 0u64;
            for y in ty..(ty + 16).min(h) {
                for x in tx..(tx + 16).min(w) {
                    let i = y * w + x;
                    if g.normals()[i] != [0.0; 3] {
                        let p = glam::DVec3::from_array(positions[i].map(f64::from));
                        lo = lo.min(p);
                        hi = hi.max(p);
                        surface += 1;
                    }
                }
            }
            let reaching = scene
                .lights
                .iter()
                .filter(|l| match l {
                    Light::Point {
                        position,
                        falloff:
                            Falloff {
                                attenuation: Attenuation::Gltf { range: Some(r) },
                                ..
                            },
                        ..
                    } => {
                        let p = glam::DVec3::from_array(*position);
                        let gap = (lo - p).max(p - hi).max(glam::DVec3::ZERO);
                        gap.length() <= *r
                    }
                    _ => true,
                })
                .count() as u64;
            pairs += surface * reaching;
        }
    }
    pairs
}

/// Tiles across a depth discontinuity: the depth clusters' lists leave out, for the
/// near wall's pixels, the lights of the far wall that a 2D tile's list keeps. The
/// image is the unculled one bit for bit, for every sum scheme.
#[test]
fn depth_clusters_keep_a_near_surface_apart_from_a_far_one() {
    let app = App::new();
    assert!(app.sync_validation, "VK_EXT_validation_features is missing");
    let (scene, g) = two_walls();
    let b = upload(&app, &scene, &g);
    let inputs = |out: &HostBuffer| b.gpu_inputs(out);
    let counts = culled_matches_unculled(&app, &scene, &g, &inputs, EngineOptions::new());
    let per_2d_tile = pairs_per_2d_tile(&scene, &g);
    eprintln!("two walls: {counts:?}, per 2D tile {per_2d_tile}");
    assert_eq!(counts.overflowed_tiles, 0, "{counts:?}");
    // Half of each tile's pixels are near, and no light reaches them.
    assert!(
        counts.evaluated * 10 <= per_2d_tile * 6,
        "{counts:?} against {per_2d_tile} per 2D tile"
    );
    for x in b.into_buffers() {
        app.destroy_buffer(x);
    }
    assert_quiet(&app);
}

/// A sampled image of `format` holding `values` (f32 or f16 channels).
fn image_of(
    app: &App,
    cb: vk::CommandBuffer,
    format: ImageFormat,
    values: &[[f32; 3]],
    (w, h): (u32, u32),
    staging: &mut Vec<HostBuffer>,
) -> DeviceImage {
    let mut bytes: Vec<u8> = Vec::new();
    for v in values {
        match format {
            ImageFormat::Rgba32Float => bytes.extend(bytemuck::bytes_of(&[v[0], v[1], v[2], 0.0])),
            ImageFormat::Rgba16Float => {
                let h = [v[0], v[1], v[2], 0.0].map(illum::gpu::formats::f32_to_f16);
                bytes.extend(bytemuck::bytes_of(&h));
            }
            ImageFormat::D32Float => bytes.extend(v[0].to_le_bytes()),
            other => panic!("no encoding for {other:?}"),
        }
    }
    let image = app.device_image(format, vk::ImageUsageFlags::SAMPLED, w, h);
    let mut buffer = app.host_buffer(bytes.len() as u64, vk::BufferUsageFlags::TRANSFER_SRC);
    bytemuck::cast_slice_mut::<f32, u8>(buffer.floats_mut())[..bytes.len()].copy_from_slice(&bytes);
    app.fill_image(
        cb,
        &image,
        &buffer,
        vk::ImageLayout::SHADER_READ_ONLY_OPTIMAL,
    );
    staging.push(buffer);
    image
}

#[test]
fn image_inputs_culled_on_the_gpu_are_bit_identical_and_cull() {
    let app = App::new();
    let (w, h) = (70, 45);
    let (scene, g) = eye_relative(w, h);
    let scene = with_lights(&scene, &g, 200);
    let sync = app.frame_sync();
    app.begin(&sync);
    let mut staging = Vec::new();
    let normals = image_of(
        &app,
        sync.cb,
        ImageFormat::Rgba16Float,
        g.normals(),
        (w, h),
        &mut staging,
    );
    let positions = image_of(
        &app,
        sync.cb,
        ImageFormat::Rgba32Float,
        g.positions().unwrap(),
        (w, h),
        &mut staging,
    );
    let albedo = image_of(
        &app,
        sync.cb,
        ImageFormat::Rgba16Float,
        g.albedo().unwrap(),
        (w, h),
        &mut staging,
    );
    app.submit(&sync);
    app.destroy_sync(sync);
    let inputs = |out: &HostBuffer| {
        GpuInputs::new(normals.sampled(), out.gpu())
            .positions(positions.sampled())
            .albedo(albedo.sampled())
    };
    let counts = culled_matches_unculled(&app, &scene, &g, &inputs, EngineOptions::new());
    eprintln!("images: {counts:?}");
    for i in [normals, positions, albedo] {
        app.destroy_image(i);
    }
    for b in staging {
        app.destroy_buffer(b);
    }
    assert_quiet(&app);
}

#[test]
fn positions_from_depth_culled_on_the_gpu_are_bit_identical_and_cull() {
    use glam::{DMat4, DVec3, DVec4};
    let app = App::new();
    let (w, h) = (64, 48);
    let (scene, base) = eye_relative(w, h);
    let eye = DVec3::new(3.0, 1.7, -2.0);
    let view = DMat4::look_at_rh(eye, eye + DVec3::new(0.2, -0.3, -1.0), DVec3::Y);
    let proj = DMat4::perspective_rh(50f64.to_radians(), w as f64 / h as f64, 0.1, 100.0);
    let view_proj = DMat4::from_scale(DVec3::new(1.0, -1.0, 1.0)) * proj * view;
    let inverse = view_proj.inverse().to_cols_array_2d();
    let mm = DMat4::from_cols_array_2d(&reconstruction_matrix(&inverse, eye.to_array(), w, h));
    // A stepped depth field (planes at a few distances), so tiles hold distinct boxes.
    let mut depth = Vec::new();
    let mut positions = Vec::new();
    for y in 0..h {
        for x in 0..w {
            let centre = (x as f64 + 0.5, y as f64 + 0.5);
            let far_point = mm * DVec4::new(centre.0, centre.1, 1.0, 1.0);
            let dir = (far_point.truncate() / far_point.w).normalize();
            let t = 2.0 + ((x / 10 + y / 12) % 4) as f64 * 1.5;
            let clip = view_proj * (eye + t * dir).extend(1.0);
            let d = (clip.z / clip.w) as f32;
            depth.push([d, 0.0, 0.0]);
            let q = mm * DVec4::new(centre.0, centre.1, d as f64, 1.0);
            positions.push((q.truncate() / q.w).as_vec3().to_array());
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
    let scene = with_lights(&scene, &g, 200);
    let b = upload(&app, &scene, &g);
    let sync = app.frame_sync();
    app.begin(&sync);
    let mut staging = Vec::new();
    let depth_image = image_of(
        &app,
        sync.cb,
        ImageFormat::D32Float,
        &depth,
        (w, h),
        &mut staging,
    );
    app.submit(&sync);
    app.destroy_sync(sync);
    let inputs = |out: &HostBuffer| {
        GpuInputs::new(b.normals.gpu(), out.gpu())
            .albedo(b.albedo.gpu())
            .depth(DepthInput {
                depth: depth_image.sampled(),
                inverse_view_projection: inverse,
                eye: eye.to_array(),
            })
    };
    let counts = culled_matches_unculled(&app, &scene, &g, &inputs, EngineOptions::new());
    eprintln!("depth: {counts:?}");
    app.destroy_image(depth_image);
    for x in staging.into_iter().chain(b.into_buffers()) {
        app.destroy_buffer(x);
    }
    assert_quiet(&app);
}

/// The deferred example with small ranged lights over its floor: its G-buffer pass and
/// illum's culled shading in one command buffer, frames in flight, under
/// synchronisation validation, the last frame within the bound; the GPU's lists cull
/// and a warm slot allocates nothing.
#[test]
fn the_deferred_example_culls_ranged_lights_on_the_gpu() {
    use renderer::deferred::{run, Options};
    let report = run(&Options {
        width: 128,
        height: 72,
        lights: 67,
        frames: 3,
        repeats: 1,
        ranged: true,
        ..Options::default()
    });
    assert!(report.messages.is_empty(), "{}", report.messages.join("\n"));
    assert!(report.passed(), "{report:?}");
    assert!(report.gpu_culled, "{report:?}");
    assert_eq!(report.dispatches_per_frame, 4);
    assert_eq!(report.allocations_after_warmup, 0);
    assert!(report.pairs_evaluated < report.pairs_total, "{report:?}");
}

/// A tile given every light, its group's list overflowing, past 262,140 lights (the
/// most the shading's loop took whole on lavapipe at four lights an iteration, which
/// ends an invocation's loops after 65,535 iterations in all): the recorded frame is
/// `Gpu::shade`'s bits, so no light was dropped.
#[test]
fn a_tile_given_every_one_of_300_000_lights_shades_them_all() {
    use renderer::deferred::{run, Options};
    let report = run(&Options {
        width: 16,
        height: 16,
        lights: 300_003,
        frames: 1,
        repeats: 1,
        ranged: true,
        many_lights: true,
        tile_capacity: Some(2),
        ..Options::default()
    });
    assert!(report.messages.is_empty(), "{}", report.messages.join("\n"));
    assert!(report.gpu_culled, "{report:?}");
    assert_eq!(report.overflowed_groups, 1, "{report:?}");
    assert_eq!(report.pairs_evaluated, report.pairs_total, "{report:?}");
    assert!(report.passed(), "{report:?}");
}
