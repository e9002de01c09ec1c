//! GPU vs the f64 reference on lavapipe (or whatever `ILLUM_TEST_DEVICE` names),
//! under the validation layer, through the one tolerance helper.

mod common;

use common::random::{self, Rng, SceneChoice};
use common::{assert_within, gpu, gpu_shade, gpu_vs_reference, gpu_with};
use illum::compare;
use illum::cpu::reference;
use illum::gpu::GpuOptions;
use illum::scene::{AmbientModel, SpecularModel};
use illum::Plan;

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
                let image = gpu_shade(&gpu, &scene, &g);
                let what = format!("{specular:?}/{ambient:?}/tint {diffuse_light_color}");
                let c = compare::compare(&image, &reference::shade(&scene, &g));
                assert_within(&c, &what);
                // The contract: agree with an independent f64 formula to 1e-4.
                let formula = common::formula::shade(&scene, &g);
                let d = common::formula::max_abs_diff(&image.pixels, &formula);
                assert!(d <= 1e-4, "{what}: GPU vs formula max abs {d:e}");
                let r = reference::shade(&scene, &g);
                let rf: Vec<[f32; 3]> = r.value.iter().map(|v| v.map(|c| c as f32)).collect();
                let d = common::formula::max_abs_diff(&rf, &formula);
                assert!(d <= 1e-6, "{what}: reference vs formula max abs {d:e}");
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
        assert_within(&gpu_vs_reference(&gpu, &scene, &g), &format!("seed {seed}"));
    }
}

#[test]
fn sizes_that_are_not_multiples_of_the_workgroup() {
    let gpu = gpu();
    let mut rng = Rng::new(7);
    let scene = random::scene(&mut rng, SceneChoice::default());
    for (w, h) in [(1, 1), (7, 3), (65, 1), (1, 129), (63, 2)] {
        let g = random::gbuffer(&mut rng, w, h);
        assert_within(&gpu_vs_reference(&gpu, &scene, &g), &format!("{w}x{h}"));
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
    let plan = Plan::new(&scene, false);
    let run = split.shade(&scene, &g, &plan).unwrap();
    let expected = (41 * 17usize).div_ceil(100) * plan.lights.len().div_ceil(3);
    assert!(plan.lights.len() > 6, "the test needs several light chunks");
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
    let image = gpu_shade(&gpu, &scene, &g);
    for (i, px) in image.pixels.iter().enumerate().take(6) {
        assert_eq!(*px, [0.0; 3], "pixel {i}");
    }
    assert!(image.pixels.iter().flatten().all(|c| c.is_finite()));
    assert_within(
        &compare::compare(&image, &reference::shade(&scene, &g)),
        "degenerate pixels",
    );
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
    let c = gpu_vs_reference(&gpu, &scene, &g);
    assert_within(&c, "700 lights");
    // Dropping the last light must be visible at this tolerance.
    let mut fewer = scene.clone();
    fewer.lights.pop();
    let dropped = compare::compare(&gpu_shade(&gpu, &fewer, &g), &reference::shade(&scene, &g));
    assert!(
        !dropped.within_tolerance(),
        "a dropped light went unnoticed"
    );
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
                    k.compensated,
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
