//! Every backend vs the f64 reference: the GPU on lavapipe (or whatever
//! `ILLUM_TEST_DEVICE` names) under the validation layer, and the fast CPU backend,
//! through the one tolerance helper and production's plan.

mod common;

use common::random::{self, Rng, SceneChoice};
use common::{assert_every_backend_within, assert_within, backends, gpu, gpu_with, shade};
use illum::compare;
use illum::cpu::reference;
use illum::gpu::GpuOptions;
use illum::scene::{AmbientModel, SpecularModel};
use illum::{Backend, Plan, PlanOptions};

const SPECULAR_MODELS: [SpecularModel; 3] = [
    SpecularModel::Phong,
    SpecularModel::PhongLight,
    SpecularModel::Blinn,
];

#[test]
fn every_option_combination_agrees_with_the_reference_and_the_formula() {
    let gpu = gpu();
    let mut seed = 1;
    for specular in SPECULAR_MODELS {
        for ambient in [AmbientModel::Diffuse, AmbientModel::Opengl] {
            for diffuse_light_color in [false, true] {
                seed += 1;
                let mut rng = Rng::new(seed);
                let scene = random::scene(
                    &mut rng,
                    SceneChoice {
                        specular: Some(specular),
                        ambient: Some(ambient),
                        diffuse_light_color: Some(diffuse_light_color),
                        ..Default::default()
                    },
                );
                let g = random::gbuffer(&mut rng, 37, 23);
                let r = reference::shade(&scene, &g);
                let formula = common::formula::shade(&scene, &g);
                for b in backends(&gpu) {
                    let image = shade(b, &scene, &g);
                    let what = format!(
                        "{:?}: {specular:?}/{ambient:?}/tint {diffuse_light_color}",
                        b.kind()
                    );
                    assert_within(&compare::compare(&image, &r), &what);
                    // The contract: agree with an independent f64 formula to 1e-4.
                    let d = common::formula::max_abs_diff(&image.pixels, &formula);
                    assert!(d <= 1e-4, "{what}: backend vs formula max abs {d:e}");
                }
                let rf: Vec<[f32; 3]> = r.value.iter().map(|v| v.map(|c| c as f32)).collect();
                let d = common::formula::max_abs_diff(&rf, &formula);
                assert!(d <= 1e-6, "reference vs formula max abs {d:e}");
            }
        }
    }
}

#[test]
fn seeded_random_scenes_agree_with_the_reference() {
    let gpu = gpu();
    for seed in 100..112 {
        let mut rng = Rng::new(seed);
        let scene = random::scene(&mut rng, SceneChoice::default());
        let g = random::gbuffer(&mut rng, 29, 31);
        assert_every_backend_within(&gpu, &scene, &g, &format!("seed {seed}"));
    }
}

#[test]
fn sizes_that_are_not_multiples_of_the_workgroup() {
    let gpu = gpu();
    let mut rng = Rng::new(7);
    let scene = random::scene(&mut rng, SceneChoice::default());
    for (w, h) in [(1, 1), (7, 3), (65, 1), (1, 129), (63, 2)] {
        let g = random::gbuffer(&mut rng, w, h);
        assert_every_backend_within(&gpu, &scene, &g, &format!("{w}x{h}"));
    }
}

#[test]
fn split_passes_and_light_chunks_match_one_dispatch() {
    let split = gpu_with(GpuOptions {
        max_pixels_per_pass: Some(100),
        max_lights_per_chunk: Some(3),
        ..Default::default()
    });
    let whole = gpu();
    let mut rng = Rng::new(11);
    let scene = random::scene(
        &mut rng,
        SceneChoice {
            lights: Some(10),
            ..Default::default()
        },
    );
    let g = random::gbuffer(&mut rng, 41, 17);
    let plan = common::plan(&scene, &g);
    let run = split.shade(&scene, &g, &plan).unwrap();
    let expected = (41 * 17usize).div_ceil(100) * plan.lights().len().div_ceil(3);
    assert!(
        plan.lights().len() > 6,
        "the test needs several light chunks"
    );
    assert_eq!(run.dispatches, expected, "pixel passes × light chunks");
    let r = reference::shade(&scene, &g);
    assert_within(&compare::compare(&run.image, &r), "split");
    let one = whole.shade(&scene, &g, &plan).unwrap();
    assert_eq!(one.dispatches, 1);
    assert_within(&compare::compare(&one.image, &r), "one dispatch");
}

#[test]
fn background_and_invalid_pixels_shade_to_exactly_zero() {
    let gpu = gpu();
    let mut rng = Rng::new(3);
    let scene = random::scene(&mut rng, SceneChoice::default());
    let mut normals = vec![[0.0, 0.0, 1.0f32]; 8];
    let mut positions = vec![[0.0, 0.0, 0.0f32]; 8];
    normals[0] = [0.0; 3];
    normals[1] = [f32::NAN, 0.0, 1.0];
    normals[2] = [f32::INFINITY, 0.0, 0.0];
    normals[3] = [1e-40, 0.0, 0.0]; // subnormal: vanishing
    positions[4] = [f32::NAN, 0.0, 0.0];
    positions[5] = [0.0, f32::NEG_INFINITY, 0.0];
    let albedo = vec![[0.5f32; 3]; 8];
    let g = illum::GBuffer::new(4, 2, normals, Some(positions), Some(albedo)).unwrap();
    let d = g.diagnostics();
    assert_eq!((d.background_pixels, d.invalid_pixels), (1, 5));
    for b in backends(&gpu) {
        let image = shade(b, &scene, &g);
        for (i, px) in image.pixels.iter().enumerate().take(6) {
            assert_eq!(*px, [0.0; 3], "{:?}: pixel {i}", b.kind());
        }
        assert!(image.pixels.iter().flatten().all(|c| c.is_finite()));
        assert_within(
            &compare::compare(&image, &reference::shade(&scene, &g)),
            &format!("{:?}: degenerate pixels", b.kind()),
        );
    }
}

#[test]
fn many_lights_are_neither_capped_nor_dropped() {
    let gpu = gpu();
    let mut rng = Rng::new(21);
    let mut scene = random::scene(
        &mut rng,
        SceneChoice {
            lights: Some(700),
            ..Default::default()
        },
    );
    for l in &mut scene.lights {
        let emitter = l.emitter_mut();
        emitter.intensity *= 0.01;
        emitter.diffuse = None;
        emitter.specular = None;
    }
    let g = random::gbuffer(&mut rng, 16, 9);
    assert_every_backend_within(&gpu, &scene, &g, "700 lights");
    // Dropping the last light must be visible at this tolerance.
    let mut fewer = scene.clone();
    fewer.lights.pop();
    for b in backends(&gpu) {
        let dropped = compare::compare(&shade(b, &fewer, &g), &reference::shade(&scene, &g));
        assert!(
            !dropped.within_tolerance(),
            "{:?}: a dropped light went unnoticed",
            b.kind()
        );
    }
}

#[test]
fn shader_variants_build_pipelines_under_validation() {
    // Every variant compiles on the CPU (tests/shader_variants.rs); pipelines for all
    // of them would take minutes on lavapipe, so a spread: every 16th key, which
    // still covers each value of each flag.
    let gpu = gpu();
    let all = illum::VariantKey::all();
    let sample: Vec<_> = all.iter().step_by(16).copied().collect();
    for flag in 0..9 {
        let covered = |v: bool| {
            sample.iter().any(|k| {
                [
                    k.diffuse,
                    k.ambient,
                    k.emission,
                    k.positions,
                    k.compensated(),
                    k.falloff,
                    k.light_ambient,
                    k.material != 0,
                    k.ambient_source != illum::plan::AmbientSource::Constant,
                ][flag]
                    == v
            })
        };
        assert!(covered(true) && covered(false), "flag {flag} not covered");
    }
    for key in sample {
        // One light: the one-at-a-time loop; many: the grouped one where it applies.
        for lights in [1, illum::shader::GROUPED_FROM_LIGHTS] {
            gpu.prepare(key, lights)
                .unwrap_or_else(|e| panic!("variant {key}, {lights} lights: {e}"));
        }
    }
}

/// A scene whose small ranged lights tiled culling pays for.
fn ranged_scene() -> (illum::Scene, illum::GBuffer) {
    let (mut scene, g) = illum::demo::default_scene(96, 64);
    let mut rng = Rng::new(5);
    scene.lights = (0..40)
        .map(|_| illum::scene::Light::Point {
            position: [rng.range(-3.0, 3.0), 0.3, rng.range(-6.0, 0.0)],
            emitter: illum::scene::Emitter::default(),
            falloff: illum::scene::Falloff {
                attenuation: illum::scene::Attenuation::Gltf { range: Some(1.0) },
                range: Some(1.0),
                spot: None,
            },
        })
        .collect();
    (scene, g)
}

#[test]
fn the_run_names_the_variant_that_ran_when_the_gpu_drops_tiling() {
    let (scene, g) = ranged_scene();
    let plan = Plan::for_gbuffer(&scene, &g, PlanOptions::new()).unwrap();
    assert!(plan.variant().culled, "{:?}", plan.left_out());
    // Forced light chunks cannot bind every light at once, so the GPU shades
    // without the tile lists.
    let chunked = gpu_with(GpuOptions {
        max_lights_per_chunk: Some(7),
        ..Default::default()
    });
    let run = chunked.shade(&scene, &g, &plan).unwrap();
    let ran = run.variant.expect("the GPU runs a variant");
    assert!(!ran.culled, "the run must not claim tiles it did not use");
    assert_eq!(
        illum::VariantKey {
            culled: true,
            ..ran
        },
        plan.variant()
    );
    assert_eq!(
        run.pixel_lights,
        g.pixel_count() as u64 * plan.lights().len() as u64
    );
    let tiled = gpu().shade(&scene, &g, &plan).unwrap();
    assert!(tiled.variant.unwrap().culled);
    assert!(tiled.pixel_lights < run.pixel_lights);
    let r = reference::shade(&scene, &g);
    assert_within(&compare::compare(&run.image, &r), "chunked, untiled");
    assert_within(&compare::compare(&tiled.image, &r), "tiled");
    let cpu = illum::FastCpu.shade(&scene, &g, &plan).unwrap();
    assert!(cpu.variant.unwrap().culled);
}
