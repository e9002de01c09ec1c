//! Leaving out what a scene does not need: each omission happens, and changes nothing
//! but the time (bit for bit where the arithmetic is the same).

mod common;

use common::random::{self, Rng, SceneChoice};
use common::{assert_same_bits, assert_within, backends, gpu};
use illum::compare;
use illum::cpu::reference;
use illum::plan::SpecularVariant;
use illum::scene::{Emitter, Falloff, Light, Rgb, Scene};
use illum::shader::LightLoop;
use illum::{Backend, Error, FastCpu, GBuffer, Plan, PlanMismatch, PlanOptions, SumScheme};

fn base(rng: &mut Rng) -> (Scene, GBuffer) {
    let scene = random::scene(rng, SceneChoice::default());
    let g = random::gbuffer(rng, 23, 17);
    (scene, g)
}

fn without_positions(g: &GBuffer) -> GBuffer {
    GBuffer::new(
        g.width(),
        g.height(),
        g.normals().to_vec(),
        None,
        g.albedo().map(|a| a.to_vec()),
    )
    .unwrap()
}

fn without_albedo(g: &GBuffer) -> GBuffer {
    GBuffer::new(
        g.width(),
        g.height(),
        g.normals().to_vec(),
        g.positions().map(|p| p.to_vec()),
        None,
    )
    .unwrap()
}

/// Shades planned and --full; asserts bit-identical images and returns the plan.
/// On every backend.
fn planned_equals_full(scene: &Scene, planned_g: &GBuffer, full_g: &GBuffer, what: &str) -> Plan {
    let gpu = gpu();
    let plan = common::plan(scene, planned_g);
    let full = Plan::for_gbuffer(scene, full_g, PlanOptions::new().full(true)).unwrap();
    assert!(full.left_out().is_empty());
    for backend in backends(&gpu) {
        let what = format!("{:?}: {what}", backend.kind());
        let a = backend.shade(scene, planned_g, &plan).unwrap().image;
        let b = backend.shade(scene, full_g, &full).unwrap().image;
        assert_eq!(a.pixels, b.pixels, "{what}: planned and --full differ");
        assert_within(
            &compare::compare(&a, &reference::shade(scene, full_g)),
            &what,
        );
    }
    plan
}

#[test]
fn no_specular_term_when_ks_is_zero() {
    let mut rng = Rng::new(1);
    let (mut scene, g) = base(&mut rng);
    scene.material.ks = Rgb::ZERO;
    let plan = planned_equals_full(&scene, &g, &g, "ks = 0");
    assert_eq!(plan.variant().specular, SpecularVariant::None);
    assert!(plan.left_out().contains(&"specular".to_string()));
}

#[test]
fn no_specular_term_when_no_light_has_a_specular_part() {
    let mut rng = Rng::new(2);
    let (mut scene, g) = base(&mut rng);
    for l in &mut scene.lights {
        l.emitter_mut().specular = Some(Rgb::ZERO);
    }
    let plan = planned_equals_full(&scene, &g, &g, "Is = 0");
    assert_eq!(plan.variant().specular, SpecularVariant::None);
}

#[test]
fn no_ambient_or_emission_when_zero() {
    let mut rng = Rng::new(3);
    let (mut scene, g) = base(&mut rng);
    scene.ambient = Rgb::ZERO;
    scene.material.emission = Rgb::ZERO;
    for l in &mut scene.lights {
        l.emitter_mut().ambient = Rgb::ZERO;
    }
    let plan = planned_equals_full(&scene, &g, &g, "no ambient");
    assert!(
        !plan.variant().ambient && !plan.variant().emission,
        "{}",
        plan.variant()
    );
    for name in ["ambient", "emission"] {
        assert!(
            plan.left_out().contains(&name.to_string()),
            "{:?}",
            plan.left_out()
        );
    }
}

#[test]
fn positions_are_not_uploaded_for_directional_diffuse_scenes() {
    let mut rng = Rng::new(4);
    let (mut scene, g) = base(&mut rng);
    scene.material.ks = Rgb::ZERO;
    scene
        .lights
        .retain(|l| matches!(l, Light::Directional { .. }));
    scene.lights.push(Light::Directional {
        direction: [0.2, -0.3, -1.0],
        emitter: Emitter::default(),
    });
    // The G-buffer without positions cannot be read for them: the plan must not.
    let plan = planned_equals_full(&scene, &without_positions(&g), &g, "no positions");
    assert!(!plan.reads_positions() && !plan.variant().positions);
    assert!(plan.left_out().contains(&"positions".to_string()));
    let full = Plan::for_gbuffer(&scene, &g, PlanOptions::new().full(true)).unwrap();
    assert!(matches!(
        full.check(&scene, &without_positions(&g)),
        Err(Error::MissingChannel { .. })
    ));
}

#[test]
fn albedo_is_not_uploaded_when_only_specular_is_evaluated() {
    let mut rng = Rng::new(5);
    let (mut scene, g) = base(&mut rng);
    scene.material.kd = Rgb::ZERO;
    scene.ambient = Rgb::ZERO;
    scene.ambient_model = illum::scene::AmbientModel::Diffuse;
    scene.material.ks = Rgb::grey(0.5);
    let plan = planned_equals_full(&scene, &without_albedo(&g), &g, "no albedo");
    assert!(!plan.reads_albedo());
    assert!(plan.left_out().contains(&"albedo".to_string()));
}

#[test]
fn zero_intensity_lights_are_not_evaluated() {
    let mut rng = Rng::new(6);
    let (mut scene, g) = base(&mut rng);
    let n = scene.lights.len();
    for _ in 0..3 {
        scene.lights.push(Light::Directional {
            direction: [0.0, 0.0, -1.0],
            emitter: Emitter {
                intensity: 0.0,
                ..Default::default()
            },
        });
    }
    let plan = planned_equals_full(&scene, &g, &g, "zero lights");
    assert_eq!(plan.lights().len(), n);
    assert!(plan
        .left_out()
        .contains(&"lights:3 zero intensity".to_string()));
    let run = gpu().shade(&scene, &g, &plan).unwrap();
    assert_eq!(run.lights, n, "only the lights that matter are uploaded");
}

/// Zero intensity and no ambient part: the plan leaves the light out.
fn darken(light: &mut Light) {
    let e = light.emitter_mut();
    e.intensity = 0.0;
    e.ambient = Rgb::ZERO;
    e.diffuse = Some(Rgb::ZERO);
    e.specular = Some(Rgb::ZERO);
}

/// On the GPU: planned and --full the same bit for bit, or each within the bound.
#[derive(Clone, Copy, PartialEq)]
enum OnTheGpu {
    SameBits,
    WithinTheBound,
}

/// A random scene of `lights` lights with the `dropped` ones darkened (so the plan
/// leaves them out), with and without falloff: planned and --full images under each of
/// `schemes`, on the CPU bit for bit, on the GPU (grouped and one-at-a-time loops) as
/// `on_gpu` says, and every image within the bound.
fn planned_against_full(lights: usize, dropped: &[usize], schemes: &[SumScheme], on_gpu: OnTheGpu) {
    let gpu = gpu();
    let mut rng = Rng::new(61);
    for falloff in [false, true] {
        let mut scene = random::scene(
            &mut rng,
            SceneChoice {
                lights: Some(lights),
                falloff,
                ..Default::default()
            },
        );
        for &i in dropped {
            darken(&mut scene.lights[i]);
        }
        let g = random::gbuffer(&mut rng, 29, 13);
        let reference = reference::shade(&scene, &g);
        for &sums in schemes {
            let plan = Plan::for_gbuffer(&scene, &g, PlanOptions::new().sums(sums)).unwrap();
            let full =
                Plan::for_gbuffer(&scene, &g, PlanOptions::new().full(true).sums(sums)).unwrap();
            // (With falloff the plan may leave out lights out of range, too.)
            assert!(dropped.iter().all(|i| !plan.lights().contains(i)));
            assert!(
                plan.lights().iter().any(|&i| i > 101),
                "{:?}",
                plan.lights()
            );
            assert_eq!(full.lights().len(), lights);
            let what = format!("falloff {falloff}, {}", plan.variant());
            let cpu = FastCpu.shade(&scene, &g, &plan).unwrap().image;
            let cpu_full = FastCpu.shade(&scene, &g, &full).unwrap().image;
            assert_same_bits(&cpu.pixels, &cpu_full.pixels, &format!("Cpu, {what}"));
            assert_within(&compare::compare(&cpu, &reference), &what);
            for grouped in [true, false] {
                let what = format!("Gpu, grouped {grouped}, {what}");
                let run = gpu.shade_with(&scene, &g, &plan, grouped).unwrap();
                let run_full = gpu.shade_with(&scene, &g, &full, grouped).unwrap();
                match on_gpu {
                    OnTheGpu::SameBits => {
                        if grouped && !falloff {
                            assert_eq!(run.light_loop, Some(LightLoop::Grouped), "{what}");
                        }
                        assert_same_bits(&run.image.pixels, &run_full.image.pixels, &what);
                    }
                    OnTheGpu::WithinTheBound => {
                        assert_within(&compare::compare(&run_full.image, &reference), &what)
                    }
                }
                assert_within(&compare::compare(&run.image, &reference), &what);
            }
            assert!(gpu.take_validation_messages().is_empty());
        }
    }
}

#[test]
fn falloff_is_left_out_once_the_lights_that_had_it_are_out_of_range() {
    // Unranged lights, and ranged ones (with spots and per-light ambient) placed far
    // from the G-buffer: the plan drops the ranged ones, and with them the falloff
    // code and the per-light ambient sums. The image is --full's bit for bit (there
    // the ranged lights weigh exactly 0), on the CPU and on the GPU, whose unranged
    // lights then run the grouped loop.
    use illum::scene::{Attenuation, Spot};
    let gpu = gpu();
    let mut rng = Rng::new(17);
    let g = random::gbuffer(&mut rng, 31, 17);
    for sums in [SumScheme::Compensated, SumScheme::Blocked, SumScheme::Plain] {
        let mut scene = random::scene(
            &mut rng,
            SceneChoice {
                lights: Some(40),
                falloff: false,
                ..Default::default()
            },
        );
        for k in 0..6 {
            scene.lights.insert(
                3 + 7 * k,
                Light::Point {
                    position: [1e4 + k as f64, -2e4, 3e4],
                    emitter: Emitter {
                        ambient: Rgb([0.2, 0.1, 0.3]),
                        ..Default::default()
                    },
                    falloff: Falloff {
                        attenuation: Attenuation::OpenGl {
                            constant: 1.0,
                            linear: 0.1,
                            quadratic: 0.01,
                        },
                        spot: (k % 2 == 0).then_some(Spot::Gltf {
                            direction: [0.0, 1.0, 0.0],
                            inner_deg: 10.0,
                            outer_deg: 40.0,
                        }),
                        range: Some(5.0),
                    },
                },
            );
        }
        let options = PlanOptions::new().sums(sums);
        let plan = Plan::for_gbuffer(&scene, &g, options).unwrap();
        let full = Plan::for_gbuffer(&scene, &g, options.full(true)).unwrap();
        assert_eq!(plan.lights().len(), 40, "{:?}", plan.left_out());
        assert!(full.variant().falloff && !plan.variant().falloff);
        assert!(
            plan.left_out().iter().any(|w| w == "falloff"),
            "{:?}",
            plan.left_out()
        );
        let what = format!("{} against {}", plan.variant(), full.variant());
        let cpu = FastCpu.shade(&scene, &g, &plan).unwrap().image;
        let cpu_full = FastCpu.shade(&scene, &g, &full).unwrap().image;
        assert_same_bits(&cpu.pixels, &cpu_full.pixels, &format!("Cpu, {what}"));
        let run = gpu.shade(&scene, &g, &plan).unwrap();
        let run_full = gpu.shade(&scene, &g, &full).unwrap();
        assert_eq!(run.light_loop, Some(LightLoop::Grouped), "{what}");
        assert_same_bits(
            &run.image.pixels,
            &run_full.image.pixels,
            &format!("Gpu, {what}"),
        );
        assert_within(
            &compare::compare(&run.image, &reference::shade(&scene, &g)),
            &what,
        );
        assert!(gpu.take_validation_messages().is_empty());
    }
}

#[test]
fn blocked_sums_are_the_same_whichever_lights_the_plan_leaves_out() {
    // Blocks are runs of the scene's light index: a light left out in the middle of a
    // block, a whole block left out, and the lights after them shifted in the plan's
    // list must give the --full image bit for bit, with the grouped loop (no falloff)
    // and the one-at-a-time loop (falloff) on the GPU, and on the CPU.
    let dropped: Vec<usize> = [40, 101].into_iter().chain(64..96).collect();
    planned_against_full(
        130,
        &dropped,
        &[SumScheme::Blocked, SumScheme::CompensatedBlocks],
        OnTheGpu::SameBits,
    );
}

#[test]
fn sums_are_the_same_whichever_lights_the_plan_leaves_out_across_light_chunks() {
    // More lights than one of the GPU's light chunks (512) holds, lights left out before
    // and across a chunk's end: on the CPU every sum scheme gives the --full image bit
    // for bit. On the GPU an unculled plan of more than 512 lights adds per-chunk sums,
    // while --full sums in one pass (as culled plans do), so the two differ in the last
    // bits (README, *Plans*): both are held to the bound.
    let dropped: Vec<usize> = [40, 101]
        .into_iter()
        .chain(64..96)
        .chain(500..545)
        .collect();
    planned_against_full(1100, &dropped, &SumScheme::ALL, OnTheGpu::WithinTheBound);
}

use illum::suite::culling::small_lights;

#[test]
fn lights_out_of_range_of_the_whole_gbuffer_are_left_out() {
    let mut rng = Rng::new(7);
    let (mut scene, g) = base(&mut rng);
    for k in 0..4 {
        scene.lights.push(Light::Point {
            position: [50.0 + k as f64, 0.0, 0.0],
            emitter: Emitter::default(),
            falloff: Falloff {
                range: Some(5.0),
                ..Default::default()
            },
        });
    }
    let plan = common::plan(&scene, &g);
    assert!(
        plan.left_out()
            .contains(&"lights:4 out of range".to_string()),
        "{:?}",
        plan.left_out()
    );
    planned_equals_full(&scene, &g, &g, "out of range");
}

#[test]
fn tiled_culling_changes_nothing_but_the_work() {
    let gpu = gpu();
    let mut rng = Rng::new(8);
    let mut scene = random::scene(&mut rng, SceneChoice::default());
    scene.lights = small_lights(&mut rng, 300, 0.6);
    // A larger G-buffer, so that tiles differ.
    let g = random::gbuffer(&mut rng, 96, 64);
    // Spread the positions over the image so each tile covers a patch of space.
    let positions: Vec<[f32; 3]> = (0..96 * 64)
        .map(|i| {
            let (x, y) = ((i % 96) as f32, (i / 96) as f32);
            [
                x / 96.0 * 5.0 - 2.5,
                y / 64.0 * 5.0 - 2.5,
                g.positions().unwrap()[i][2] * 0.2,
            ]
        })
        .collect();
    let g = GBuffer::new(
        96,
        64,
        g.normals().to_vec(),
        Some(positions),
        g.albedo().map(|a| a.to_vec()),
    )
    .unwrap();
    let reference = reference::shade(&scene, &g);
    // The plan's own sums, then every scheme: blocked sums end their blocks at fixed
    // light indices, so a list that skips lights groups the rest as the whole list does.
    for sums in [None].into_iter().chain(SumScheme::ALL.map(Some)) {
        let with = |o: PlanOptions| match sums {
            Some(s) => o.sums(s),
            None => o,
        };
        let plan = Plan::for_gbuffer(&scene, &g, with(PlanOptions::new())).unwrap();
        assert!(plan.variant().culled, "{:?}", plan.left_out());
        let tiles = plan.tiles().unwrap();
        assert!(
            tiles.pixel_lights * 4 < tiles.pixel_lights_unculled,
            "culling kept {} of {} pixel-lights",
            tiles.pixel_lights,
            tiles.pixel_lights_unculled
        );
        if plan.variant().blocked() {
            common::assert_blocks_skipped_and_split(tiles);
        }
        let unculled_plan =
            Plan::for_gbuffer(&scene, &g, with(PlanOptions::new().culling(false))).unwrap();
        assert!(!unculled_plan.variant().culled);
        assert_eq!(unculled_plan.variant().sums, plan.variant().sums);
        for backend in backends(&gpu) {
            let _on = common::on(backend);
            let what = format!("{:?}, {}", backend.kind(), plan.variant());
            let culled = backend.shade(&scene, &g, &plan).unwrap();
            assert!(culled.variant.unwrap().culled, "{what}");
            common::assert_pairs_evaluated(&culled, tiles, false, &what);
            let unculled = backend.shade(&scene, &g, &unculled_plan).unwrap();
            // A culled light contributes exactly zero, and x + 0 = x: bit for bit.
            assert_eq!(culled.image.pixels, unculled.image.pixels, "{what}");
            assert_within(&compare::compare(&culled.image, &reference), &what);
        }
    }
}

#[test]
fn lights_behind_every_surface_of_a_tile_are_culled() {
    let gpu = gpu();
    let mut rng = Rng::new(9);
    let mut scene = random::scene(&mut rng, SceneChoice::default());
    // Left half of the image faces +x, right half −x; lights on each side.
    let (w, h) = (64u32, 32u32);
    let normals: Vec<[f32; 3]> = (0..w * h)
        .map(|i| {
            if i % w < w / 2 {
                [1.0, 0.0, 0.1]
            } else {
                [-1.0, 0.0, 0.1]
            }
        })
        .collect();
    let positions: Vec<[f32; 3]> = (0..w * h)
        .map(|i| {
            [
                (i % w) as f32 / w as f32 - 0.5,
                (i / w) as f32 / h as f32 - 0.5,
                0.0,
            ]
        })
        .collect();
    let g = GBuffer::new(
        w,
        h,
        normals,
        Some(positions),
        Some(vec![[0.8; 3]; (w * h) as usize]),
    )
    .unwrap();
    scene.lights = vec![
        Light::Directional {
            direction: [-1.0, 0.0, 0.0],
            emitter: Emitter::default(),
        },
        Light::Directional {
            direction: [1.0, 0.0, 0.0],
            emitter: Emitter::default(),
        },
        Light::Point {
            position: [5.0, 0.0, 0.0],
            emitter: Emitter::default(),
            falloff: Falloff::default(),
        },
    ];
    let plan = common::plan(&scene, &g);
    assert!(plan.variant().culled, "{:?}", plan.left_out());
    let tiles = plan.tiles().unwrap();
    assert!(tiles.ranges.iter().all(|r| r[1] < 3), "{:?}", tiles.ranges);
    let full_plan = Plan::for_gbuffer(&scene, &g, PlanOptions::new().full(true)).unwrap();
    for backend in backends(&gpu) {
        let culled = backend.shade(&scene, &g, &plan).unwrap().image;
        let full = backend.shade(&scene, &g, &full_plan).unwrap().image;
        assert_eq!(culled.pixels, full.pixels, "{:?}", backend.kind());
    }
}

/// A plan made for one scene and G-buffer, used with another: a typed error on every
/// backend, never a panic, a wrong image or an out-of-bounds read.
fn assert_mismatch(
    gpu: &common::CheckedGpu,
    plan: &Plan,
    scene: &Scene,
    g: &GBuffer,
    expected: fn(&PlanMismatch) -> bool,
    what: &str,
) {
    let backends: [&dyn Backend; 3] = [&**gpu, &illum::FastCpu, &illum::ReferenceCpu];
    for backend in backends {
        match backend.shade(scene, g, plan) {
            Err(Error::PlanMismatch(m)) if expected(&m) => {}
            Err(e) => panic!("{what}, {:?}: wrong error {e}", backend.kind()),
            Ok(_) => panic!("{what}, {:?}: shaded with a stale plan", backend.kind()),
        }
    }
}

#[test]
fn a_plan_with_more_lights_than_the_scene_is_an_error() {
    let gpu = gpu();
    let mut rng = Rng::new(20);
    let (mut scene, g) = base(&mut rng);
    scene.lights.extend(small_lights(&mut rng, 3, 10.0));
    let plan = common::plan(&scene, &g);
    let mut fewer = scene.clone();
    fewer.lights.truncate(1);
    assert_mismatch(
        &gpu,
        &plan,
        &fewer,
        &g,
        |m| *m == PlanMismatch::Scene,
        "fewer lights",
    );
}

#[test]
fn ranged_lights_moved_under_a_tiled_plan_are_an_error() {
    let gpu = gpu();
    let mut rng = Rng::new(21);
    let mut scene = random::scene(&mut rng, SceneChoice::default());
    scene.lights = small_lights(&mut rng, 60, 0.6);
    let g = random::gbuffer(&mut rng, 64, 48);
    let plan = common::plan(&scene, &g);
    let mut moved = scene.clone();
    for l in &mut moved.lights {
        if let Light::Point { position, .. } = l {
            position[0] += 1.5;
        }
    }
    assert_mismatch(
        &gpu,
        &plan,
        &moved,
        &g,
        |m| *m == PlanMismatch::Scene,
        "moved lights",
    );
}

#[test]
fn a_plan_for_another_size_or_gbuffer_is_an_error() {
    let gpu = gpu();
    let (scene, small) = illum::demo::default_scene(320, 180);
    let (_, large) = illum::demo::default_scene(640, 360);
    let plan = common::plan(&scene, &small);
    assert_mismatch(
        &gpu,
        &plan,
        &scene,
        &large,
        |m| matches!(m, PlanMismatch::Size { .. }),
        "320x180 plan on 640x360",
    );
    // Same size, other data: a plan whose tiles came from `small`'s positions.
    let mut ranged = scene.clone();
    let mut rng = Rng::new(22);
    ranged.lights = small_lights(&mut rng, 80, 0.3);
    for l in &mut ranged.lights {
        if let Light::Point { position, .. } = l {
            position[1] = 0.1;
        }
    }
    let tiled = common::plan(&ranged, &small);
    assert!(tiled.variant().culled || tiled.lights().len() < ranged.lights.len());
    let (_, other) = illum::demo::default_scene(320, 180);
    assert_mismatch(
        &gpu,
        &tiled,
        &ranged,
        &other,
        |m| *m == PlanMismatch::Content,
        "tiles from another G-buffer",
    );
    // A clone is the same data.
    let run = gpu.shade(&ranged, &small.clone(), &tiled).unwrap();
    assert_eq!(run.image.width, 320);
}

#[test]
fn scenes_built_in_code_are_validated_before_they_shade() {
    let mut rng = Rng::new(23);
    let (scene, g) = base(&mut rng);
    let mut bad = Vec::new();
    let mut s = scene.clone();
    s.lights.push(Light::Point {
        position: [f64::NAN, 0.0, 0.0],
        emitter: Emitter::default(),
        falloff: Falloff::default(),
    });
    bad.push((s, "lights[", "NaN light position"));
    let mut s = scene.clone();
    s.lights.push(Light::Directional {
        direction: [0.0; 3],
        emitter: Emitter::default(),
    });
    bad.push((s, "direction", "zero direction"));
    let mut s = scene.clone();
    s.material.shininess = -1.0;
    bad.push((s, "material.shininess", "negative shininess"));
    let mut s = scene.clone();
    s.lights[0].emitter_mut().intensity = 1e300;
    bad.push((s, "intensity", "intensity 1e300"));
    for (s, key, what) in bad {
        match Plan::for_gbuffer(&s, &g, PlanOptions::new()) {
            Err(Error::Scene { key: k, .. }) => assert!(k.contains(key), "{what}: key {k}"),
            Err(e) => panic!("{what}: wrong error {e}"),
            Ok(_) => panic!("{what}: an invalid scene was planned"),
        }
    }
}
