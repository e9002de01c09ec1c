//! Property tests: random scenes and G-buffers pushed to extremes (intensities over
//! 60 decades, shininess up to 1e5, normals of length 1e-20..1e20, geometry up to 1e6
//! from the origin); GPU vs the f64 reference within the derived bound, never NaN.

mod common;

use common::gpu;
use common::random::{self, Rng, SceneChoice};
use illum::compare;
use illum::cpu::reference;
use illum::scene::{Light, SpecularModel};
use illum::{Backend, GBuffer, Plan, PlanOptions};
use proptest::prelude::*;
use proptest::test_runner::{Config, TestRunner};

#[derive(Debug, Clone)]
struct Knobs {
    seed: u64,
    lights: usize,
    log_intensity: f64,
    log_shininess: Option<f64>,
    log_normal_scale: f32,
    log_offset: f64,
    model: usize,
}

fn knobs() -> impl Strategy<Value = Knobs> {
    (
        any::<u64>(),
        1usize..24,
        -30.0f64..30.0,
        prop::option::of(-1.0f64..5.0),
        -20.0f32..20.0,
        0.0f64..6.0,
        0usize..3,
    )
        .prop_map(
            |(seed, lights, log_intensity, log_shininess, log_normal_scale, log_offset, model)| {
                Knobs {
                    seed,
                    lights,
                    log_intensity,
                    log_shininess,
                    log_normal_scale,
                    log_offset,
                    model,
                }
            },
        )
}

#[test]
fn gpu_matches_the_reference_on_extreme_random_inputs() {
    let gpu = gpu();
    let mut runner = TestRunner::new(Config {
        cases: 48,
        failure_persistence: None,
        ..Config::default()
    });
    runner
        .run(&knobs(), |k| {
            let mut rng = Rng::new(k.seed);
            let model = [
                SpecularModel::Phong,
                SpecularModel::PhongLight,
                SpecularModel::Blinn,
            ][k.model];
            let mut scene = random::scene(
                &mut rng,
                SceneChoice {
                    specular: Some(model),
                    lights: Some(k.lights),
                    ..Default::default()
                },
            );
            let scale = 10f64.powf(k.log_intensity);
            for l in &mut scene.lights {
                let e = l.emitter_mut();
                e.intensity *= scale;
                e.diffuse = e.diffuse.map(|d| d.scale(scale));
                e.specular = e.specular.map(|s| s.scale(scale));
            }
            scene.material.shininess = k.log_shininess.map_or(0.0, |l| 10f64.powf(l));
            let offset = 10f64.powf(k.log_offset);
            let shift = |p: [f64; 3]| p.map(|c| c + offset);
            scene.eye = shift(scene.eye);
            for l in &mut scene.lights {
                if let Light::Point { position, .. } = l {
                    *position = shift(*position);
                }
            }
            let g = random::gbuffer(&mut rng, 13, 7);
            let ns = 10f32.powf(k.log_normal_scale);
            let g = GBuffer::new(
                13,
                7,
                g.normals().iter().map(|n| n.map(|c| c * ns)).collect(),
                Some(
                    g.positions()
                        .unwrap()
                        .iter()
                        .map(|p| p.map(|c| (c as f64 + offset) as f32))
                        .collect(),
                ),
                g.albedo().map(|a| a.to_vec()),
            )
            .unwrap();
            let plan = Plan::for_gbuffer(&scene, &g, PlanOptions::new())
                .map_err(|e| TestCaseError::fail(e.to_string()))?;
            let r = reference::shade(&scene, &g);
            let finite_reference = r.value.iter().flatten().all(|v| v.abs() < f32::MAX as f64);
            let cpu = illum::FastCpu;
            let backends: [&dyn Backend; 2] = [&gpu.gpu, &cpu];
            for backend in backends {
                let image = backend
                    .shade(&scene, &g, &plan)
                    .map_err(|e| TestCaseError::fail(e.to_string()))?
                    .image;
                let c = compare::compare(&image, &r);
                if finite_reference {
                    prop_assert!(
                        image.pixels.iter().flatten().all(|c| c.is_finite()),
                        "{:?}: non-finite output from finite input",
                        backend.kind()
                    );
                }
                prop_assert!(
                    c.within_tolerance(),
                    "{:?}: {} over the bound, worst ratio {}, worst {:?}",
                    backend.kind(),
                    c.channels_over_bound,
                    c.max_bound_ratio,
                    c.worst.first()
                );
            }
            let messages = gpu.take_validation_messages();
            prop_assert!(messages.is_empty(), "validation: {messages:?}");
            Ok(())
        })
        .unwrap();
}
