//! The fast CPU backend against the f64 reference, through the same tolerance
//! helper and on the same kinds of input as the GPU.

mod common;

use common::assert_within;
use common::random::{self, Rng, SceneChoice};
use illum::compare;
use illum::cpu::{fast, reference};
use illum::gbuffer::MaterialLayers;
use illum::scene::{AmbientModel, Emitter, Light, Rgb, SpecularModel};
use illum::{Backend, GBuffer, Image, Plan, PlanOptions, Scene, SumScheme};

fn cpu(scene: &Scene, g: &GBuffer) -> Image {
    fast::shade(scene, g, &common::plan(scene, g))
        .expect("CPU shade")
        .image
}

/// Shades on the CPU, asserts the image within the bound, and returns both.
fn check(scene: &Scene, g: &GBuffer, what: &str) -> (compare::Comparison, Image) {
    let image = cpu(scene, g);
    let c = compare::compare(&image, &reference::shade(scene, g));
    assert_within(&c, what);
    (c, image)
}

#[test]
fn every_option_combination() {
    let mut seed = 900;
    for specular in [
        SpecularModel::Phong,
        SpecularModel::PhongLight,
        SpecularModel::Blinn,
    ] {
        for ambient in [AmbientModel::Diffuse, AmbientModel::Opengl] {
            for tint in [false, true] {
                for falloff in [false, true] {
                    seed += 1;
                    let mut rng = Rng::new(seed);
                    let scene = random::scene(
                        &mut rng,
                        SceneChoice {
                            specular: Some(specular),
                            ambient: Some(ambient),
                            diffuse_light_color: Some(tint),
                            falloff,
                            lights: None,
                        },
                    );
                    let g = random::gbuffer(&mut rng, 37, 23);
                    let (_, image) = check(
                        &scene,
                        &g,
                        &format!("{specular:?}/{ambient:?}/{tint}/{falloff}"),
                    );
                    if !falloff {
                        let formula = common::formula::shade(&scene, &g);
                        let d = common::formula::max_abs_diff(&image.pixels, &formula);
                        assert!(d <= 1e-4, "CPU vs formula max abs {d:e}");
                    }
                }
            }
        }
    }
}

#[test]
fn extreme_inputs() {
    let mut rng = Rng::new(77);
    let base = random::scene(&mut rng, SceneChoice::default());
    let g = random::gbuffer(&mut rng, 24, 16);
    for f in [0.0, 0.5, 33.3, 1e4, 1e6] {
        let mut s = base.clone();
        s.material.shininess = f;
        check(&s, &g, &format!("shininess {f}"));
    }
    for scale in [1e-30f32, 1e-20, 1e20, 1e30] {
        let scaled = GBuffer::new(
            24,
            16,
            g.normals().iter().map(|n| n.map(|c| c * scale)).collect(),
            g.positions().map(|p| p.to_vec()),
            g.albedo().map(|a| a.to_vec()),
        )
        .unwrap();
        check(&base, &scaled, &format!("normals × {scale}"));
    }
    for intensity in [1e-30, 3e37] {
        let mut s = base.clone();
        for l in &mut s.lights {
            let e = l.emitter_mut();
            e.intensity = intensity;
            e.diffuse = None;
            e.specular = None;
        }
        let (_, image) = check(&s, &g, &format!("intensity {intensity:e}"));
        assert!(image.pixels.iter().flatten().all(|c| c.is_finite()));
    }
}

#[test]
fn ten_thousand_lights_stay_within_2e_6() {
    let mut rng = Rng::new(10_001);
    let mut scene = random::scene(&mut rng, SceneChoice::default());
    scene.lights = (0..10_000)
        .map(|_| Light::Directional {
            direction: [rng.range(-0.5, 0.5), rng.range(-0.5, 0.5), -1.0],
            emitter: Emitter {
                color: rng.rgb(0.2, 1.0),
                intensity: 10f64.powf(rng.range(-8.0, 0.0)),
                ..Default::default()
            },
        })
        .collect();
    let g = random::gbuffer(&mut rng, 16, 8);
    let (c, _) = check(&scene, &g, "10,000 lights");
    assert!(c.max_rel_err <= 2e-6, "{:e}", c.max_rel_err);
    let r = reference::shade(&scene, &g);
    let mut errors = Vec::new();
    for sums in [
        SumScheme::Plain,
        SumScheme::Blocked,
        SumScheme::CompensatedBlocks,
    ] {
        let plan = Plan::for_gbuffer(&scene, &g, PlanOptions::new().sums(sums)).unwrap();
        let e = compare::compare(&fast::shade(&scene, &g, &plan).unwrap().image, &r);
        assert_within(&e, "alternative sums");
        errors.push(e.max_rel_err);
    }
    eprintln!(
        "CPU, 10,000 lights: max rel err compensated {:.3e}, blocked (32) {:.3e}, \
         compensated blocks {:.3e}, plain {:.3e}",
        c.max_rel_err, errors[1], errors[2], errors[0]
    );
    // The blocks' compensation is real: without it the scheme is plain blocked sums.
    assert!(errors[2] * 2.0 < errors[1], "{errors:?}");
}

#[test]
fn material_layers_and_tiled_culling() {
    culled_with_layers(|i| (i % 11) as f32 * 4.0, "exponents 0, 4, .. 40");
}

/// The CPU takes s^f by repeated squaring where f is a small integer and by exp2
/// elsewhere, lane by lane: culled blocks group a tile's pixels by depth, unculled ones
/// by row, so a pixel's path must not depend on which pixels share its block.
#[test]
fn culling_changes_no_bit_where_integer_exponents_mix_with_others() {
    culled_with_layers(
        |i| if i % 23 == 0 { 40.5 } else { 40.0 },
        "exponent 40, every 23rd pixel 40.5",
    );
}

/// Point lights reaching 0.8 units over a plane, a per-pixel material with
/// `shininess(pixel)`: culled and unculled images the same bits on the CPU, for every
/// sum scheme, and within the bound.
fn culled_with_layers(shininess: impl Fn(usize) -> f32, what: &str) {
    let mut rng = Rng::new(31);
    let mut scene = random::scene(
        &mut rng,
        SceneChoice {
            falloff: true,
            lights: Some(160),
            ..Default::default()
        },
    );
    // Keep only point lights, each reaching 0.8 units: most tiles see few of them,
    // from several blocks of blocked sums' 8 lights.
    scene.lights.retain(|l| matches!(l, Light::Point { .. }));
    for (k, l) in scene.lights.iter_mut().enumerate() {
        if let Light::Point {
            falloff, position, ..
        } = l
        {
            *position = [(k % 7) as f64 - 3.0, (k / 7 % 6) as f64 - 3.0, 0.5];
            falloff.range = Some(0.8);
        }
    }
    let g = random::gbuffer(&mut rng, 64, 48);
    let positions: Vec<[f32; 3]> = (0..64 * 48)
        .map(|i| {
            [
                (i % 64) as f32 / 64.0 * 6.0 - 3.0,
                (i / 64) as f32 / 48.0 * 6.0 - 3.0,
                0.0,
            ]
        })
        .collect();
    let n = g.pixel_count();
    let g = GBuffer::new(
        64,
        48,
        g.normals().to_vec(),
        Some(positions),
        g.albedo().map(|a| a.to_vec()),
    )
    .unwrap()
    .with_materials(MaterialLayers {
        kd: Some((0..n).map(|i| [(i % 3) as f32 * 0.3; 3]).collect()),
        ks: Some(vec![[0.4, 0.3, 0.2]; n]),
        shininess: Some((0..n).map(shininess).collect()),
        ..Default::default()
    })
    .unwrap();
    let reference = reference::shade(&scene, &g);
    for sums in SumScheme::ALL {
        let plan = Plan::for_gbuffer(&scene, &g, PlanOptions::new().sums(sums)).unwrap();
        assert!(plan.variant().culled, "{:?}", plan.left_out());
        if plan.variant().blocked() {
            common::assert_blocks_skipped_and_split(plan.tiles().unwrap());
        }
        let culled = fast::shade(&scene, &g, &plan).unwrap().image;
        let unculled_options = PlanOptions::new().culling(false).sums(sums);
        let unculled_plan = Plan::for_gbuffer(&scene, &g, unculled_options).unwrap();
        let unculled = fast::shade(&scene, &g, &unculled_plan).unwrap().image;
        assert_eq!(
            culled.pixels, unculled.pixels,
            "{what}, {sums:?}: culling changed the CPU result"
        );
        assert_within(
            &compare::compare(&culled, &reference),
            &format!("layers + culling, {what}, {sums:?}"),
        );
    }
}

#[test]
fn background_and_degenerate_pixels() {
    let mut rng = Rng::new(3);
    let scene = random::scene(&mut rng, SceneChoice::default());
    let mut normals = vec![[0.0, 0.0, 1.0f32]; 9];
    normals[0] = [0.0; 3];
    normals[1] = [f32::NAN, 0.0, 1.0];
    let mut positions = vec![[0.1f32, 0.2, 0.0]; 9];
    positions[2] = [f32::INFINITY, 0.0, 0.0];
    positions[3] = scene.eye.map(|c| c as f32);
    let g = GBuffer::new(9, 1, normals, Some(positions), Some(vec![[0.5; 3]; 9])).unwrap();
    let (_, image) = check(&scene, &g, "degenerate");
    assert_eq!(&image.pixels[..3], &[[0.0; 3]; 3]);
    assert!(image.pixels.iter().flatten().all(|c| c.is_finite()));
}

#[test]
fn the_cpu_and_gpu_follow_the_same_plan() {
    let gpu = common::gpu();
    let mut rng = Rng::new(44);
    let mut scene = random::scene(&mut rng, SceneChoice::default());
    scene.material.ks = Rgb::ZERO;
    let g = random::gbuffer(&mut rng, 20, 20);
    let plan = common::plan(&scene, &g);
    assert!(plan.left_out().contains(&"specular".to_string()));
    let a = fast::shade(&scene, &g, &plan).unwrap().image;
    let b = gpu.shade(&scene, &g, &plan).unwrap().image;
    let r = reference::shade(&scene, &g);
    assert_within(&compare::compare(&a, &r), "cpu");
    assert_within(&compare::compare(&b, &r), "gpu");
}
