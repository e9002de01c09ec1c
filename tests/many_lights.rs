//! Many ranged lights: the hierarchical light assignment lists exactly what testing
//! every light against every cluster lists, and culled images stay bit-identical to
//! `--full` at 100,000 lights on every backend.

mod common;

use common::random::Rng;
use common::{assert_within, backends, gpu};
use illum::compare;
use illum::cpu::reference;
use illum::cull;
use illum::scene::{Attenuation, Emitter, Falloff, Light, Rgb, Scene, Spot};
use illum::{GBuffer, Plan, PlanOptions};

/// `count` small lights over the demo's floor and spheres, of every ranged kind:
/// glTF and OpenGL falloffs, glTF and OpenGL spots, some with an ambient part; and
/// `unranged` lights that reach everything (directional, or without a range).
fn lights(rng: &mut Rng, count: usize, unranged: usize) -> Vec<Light> {
    let mut out: Vec<Light> = (0..count)
        .map(|k| {
            let position = [
                rng.range(-4.0, 4.0),
                rng.range(0.02, 1.8),
                rng.range(-8.0, 4.0),
            ];
            let range = rng.range(0.2, 0.6);
            let attenuation = if k % 3 == 1 {
                Attenuation::OpenGl {
                    constant: 1.0,
                    linear: rng.range(0.0, 1.0),
                    quadratic: rng.range(0.0, 4.0),
                }
            } else {
                Attenuation::Gltf { range: Some(range) }
            };
            let down = [rng.range(-0.5, 0.5), -1.0, rng.range(-0.5, 0.5)];
            let spot = match k % 5 {
                3 => Some(Spot::OpenGl {
                    direction: down,
                    cutoff_deg: rng.range(20.0, 80.0),
                    exponent: rng.range(0.0, 8.0),
                }),
                4 => Some(Spot::Gltf {
                    direction: down,
                    inner_deg: 10.0,
                    outer_deg: rng.range(15.0, 60.0),
                }),
                _ => None,
            };
            Light::Point {
                position,
                emitter: Emitter {
                    color: rng.rgb(0.3, 1.0),
                    intensity: rng.range(0.05, 0.3),
                    ambient: if k % 7 == 0 {
                        Rgb::grey(0.01)
                    } else {
                        Rgb::ZERO
                    },
                    ..Default::default()
                },
                falloff: Falloff {
                    attenuation,
                    spot,
                    // glTF's window alone, or a range as well.
                    range: (k % 3 != 0 || k % 2 == 0).then_some(range),
                },
            }
        })
        .collect();
    for k in 0..unranged {
        out.push(if k % 2 == 0 {
            Light::Directional {
                direction: [rng.range(-0.5, 0.5), -1.0, rng.range(-0.5, 0.5)],
                emitter: Emitter {
                    intensity: 0.2,
                    ..Default::default()
                },
            }
        } else {
            Light::Point {
                position: [rng.range(-3.0, 3.0), 2.5, rng.range(-3.0, 3.0)],
                emitter: Emitter {
                    intensity: 0.2,
                    ..Default::default()
                },
                falloff: Falloff {
                    attenuation: Attenuation::Gltf { range: None },
                    ..Default::default()
                },
            }
        });
    }
    out
}

fn scene(
    width: u32,
    height: u32,
    rng: &mut Rng,
    count: usize,
    unranged: usize,
) -> (Scene, GBuffer) {
    let (mut scene, g) = illum::demo::default_scene(width, height);
    scene.lights = lights(rng, count, unranged);
    (scene, g)
}

#[test]
fn hierarchical_lists_equal_exhaustive_lists() {
    for seed in 0..8u64 {
        let mut rng = Rng::new(100 + seed);
        // Tile grids whose tree has one level (one tile, 4×3 tiles), two, and four
        // (1,100 × 20: 69×2 tiles).
        let (w, h) = [(96, 64), (53, 37), (130, 17), (1100, 20)][seed as usize % 4];
        let (w, h) = if seed == 7 { (13, 9) } else { (w, h) };
        let (mut scene, g) = scene(w, h, &mut rng, 400 + 300 * seed as usize, seed as usize % 3);
        if seed >= 4 {
            // A G-buffer whose tiles each cover a patch of space, facing any way.
            let g = illum::suite::culling::spread_gbuffer(&mut rng, w, h);
            scene.eye = [0.3, -0.2, 4.0];
            for ambient_in_play in [false, true] {
                let all: Vec<usize> = (0..scene.lights.len()).collect();
                let fast = cull::build(&scene, &g, &all, ambient_in_play).unwrap();
                let exhaustive = cull::build_exhaustive(&scene, &g, &all, ambient_in_play);
                assert_eq!(fast, exhaustive, "seed {seed}, ambient {ambient_in_play}");
            }
            continue;
        }
        for ambient_in_play in [false, true] {
            // Every other light, so that list entries are not the scene's indices.
            let some: Vec<usize> = (0..scene.lights.len()).step_by(2).collect();
            let fast = cull::build(&scene, &g, &some, ambient_in_play).unwrap();
            let exhaustive = cull::build_exhaustive(&scene, &g, &some, ambient_in_play);
            assert!(fast.pixel_lights < fast.pixel_lights_unculled / 4);
            assert_eq!(fast, exhaustive, "seed {seed}, ambient {ambient_in_play}");
        }
    }
}

#[test]
fn every_pixel_shades_a_cluster_of_its_own_tile() {
    let mut rng = Rng::new(7);
    let (scene, g) = scene(70, 40, &mut rng, 200, 0);
    let all: Vec<usize> = (0..scene.lights.len()).collect();
    let t = cull::build(&scene, &g, &all, false).unwrap();
    assert_eq!(
        t.ranges.len(),
        (t.tiles_x * t.tiles_y) as usize * cull::DEPTH_CLUSTERS
    );
    assert_eq!(t.pixel_cluster.len(), g.pixel_count());
    for (i, &c) in t.pixel_cluster.iter().enumerate() {
        let (x, y) = (i as u32 % g.width(), i as u32 / g.width());
        let tile = (y / cull::TILE * t.tiles_x + x / cull::TILE) as usize;
        assert_eq!(c as usize / cull::DEPTH_CLUSTERS, tile, "pixel {i}");
    }
    for c in 0..t.ranges.len() {
        assert!(
            t.list(c).windows(2).all(|w| w[0] < w[1]),
            "cluster {c}: light order"
        );
    }
}

#[test]
fn culled_images_equal_full_at_100000_lights() {
    let gpu = gpu();
    let mut rng = Rng::new(16);
    let (scene, g) = scene(48, 32, &mut rng, 100_000, 2);
    let plan = common::plan(&scene, &g);
    assert!(plan.variant().culled, "{:?}", plan.left_out());
    let tiles = plan.tiles().unwrap();
    assert!(
        tiles.pixel_lights * 4 < tiles.pixel_lights_unculled,
        "culling kept {} of {} pixel-lights",
        tiles.pixel_lights,
        tiles.pixel_lights_unculled
    );
    let full = Plan::for_gbuffer(&scene, &g, PlanOptions::new().full(true)).unwrap();
    let r = reference::shade(&scene, &g);
    for backend in backends(&gpu).into_iter().rev() {
        let _on = common::on(backend);
        let culled = backend.shade(&scene, &g, &plan).unwrap();
        assert!(culled.variant.unwrap().culled);
        common::assert_pairs_evaluated(&culled, tiles, true, "100,000 lights");
        let unculled = backend.shade(&scene, &g, &full).unwrap();
        assert_within(
            &compare::compare(&culled.image, &r),
            "culled, 100,000 lights",
        );
        assert_within(
            &compare::compare(&unculled.image, &r),
            "full, 100,000 lights",
        );
        let differ = culled.image.pixels.iter().zip(&unculled.image.pixels);
        let first = differ.enumerate().find(|(_, (a, b))| a != b);
        assert!(
            first.is_none(),
            "culled and --full differ first at {first:?}"
        );
        assert_within(
            &compare::compare(&culled.image, &r),
            "culled, 100,000 lights",
        );
    }
}

/// The lights of `lights` with only the attenuation and spot models in `models`
/// (`falloff_bits`): the others become no attenuation and no cone.
fn with_models_only(lights: &[Light], models: u8) -> Vec<Light> {
    use illum::plan::falloff_bits::*;
    let mut out = lights.to_vec();
    for light in &mut out {
        if let Light::Point { falloff, .. } = light {
            let keep = match falloff.attenuation {
                Attenuation::None => true,
                Attenuation::OpenGl { .. } => models & OPENGL_ATTENUATION != 0,
                Attenuation::Gltf { .. } => models & GLTF_ATTENUATION != 0,
            };
            if !keep {
                falloff.attenuation = Attenuation::None;
            }
            let keep = match falloff.spot {
                None => true,
                Some(Spot::OpenGl { .. }) => models & OPENGL_SPOT != 0,
                Some(Spot::Gltf { .. }) => models & GLTF_SPOT != 0,
            };
            if !keep {
                falloff.spot = None;
            }
        }
    }
    out
}

/// Leaving out the falloff models no light uses (the shader's FALLOFF_MODELS) changes
/// no bit: for each of the 16 sets of models, culled and unculled plans against
/// `--full`, which evaluates every model, on every backend.
#[test]
fn leaving_out_unused_falloff_models_changes_no_bit() {
    use illum::plan::falloff_bits;
    let gpu = gpu();
    let mut rng = Rng::new(61);
    // At most 512 lights: one chunk of the unculled GPU loop.
    let (mut scene, g) = scene(48, 32, &mut rng, 500, 2);
    let every = scene.lights.clone();
    for models in 0..=falloff_bits::ALL {
        scene.lights = with_models_only(&every, models);
        let full = Plan::for_gbuffer(&scene, &g, PlanOptions::new().full(true)).unwrap();
        assert_eq!(full.variant().falloff_models, falloff_bits::ALL);
        for culling in [true, false] {
            let options = PlanOptions::new().culling(culling);
            let plan = Plan::for_gbuffer(&scene, &g, options).unwrap();
            let what = format!("models {models}, culling {culling}, {}", plan.variant());
            assert_eq!(plan.variant().culled, culling, "{what}");
            assert_eq!(plan.variant().falloff_models, models, "{what}");
            for (bit, name) in falloff_bits::NAMED {
                let listed = plan.left_out().contains(&format!("falloff:{name}"));
                assert_eq!(listed, models & bit == 0, "{what}: {:?}", plan.left_out());
            }
            for backend in backends(&gpu) {
                let _on = common::on(backend);
                let planned = backend.shade(&scene, &g, &plan).unwrap().image;
                let unplanned = backend.shade(&scene, &g, &full).unwrap().image;
                let differ = planned.pixels.iter().zip(&unplanned.pixels);
                let first = differ.enumerate().find(|(_, (a, b))| a != b);
                assert!(
                    first.is_none(),
                    "{what}, {:?}: planned and --full differ first at {first:?}",
                    backend.kind()
                );
            }
        }
    }
}

/// A model only lights out of the G-buffer's reach use is left out with them.
#[test]
fn a_falloff_model_only_out_of_range_lights_use_is_left_out() {
    use illum::plan::falloff_bits;
    let mut rng = Rng::new(62);
    let (mut scene, g) = scene(48, 32, &mut rng, 40, 0);
    scene.lights = with_models_only(&scene.lights, falloff_bits::GLTF_ATTENUATION);
    let far = Light::Point {
        position: [0.0, 500.0, 0.0],
        emitter: Emitter::default(),
        falloff: Falloff {
            attenuation: Attenuation::OpenGl {
                constant: 1.0,
                linear: 0.0,
                quadratic: 1.0,
            },
            spot: Some(Spot::Gltf {
                direction: [0.0, -1.0, 0.0],
                inner_deg: 10.0,
                outer_deg: 20.0,
            }),
            range: Some(1.0),
        },
    };
    scene.lights.push(far);
    let plan = common::plan(&scene, &g);
    assert_eq!(plan.lights().len(), 40, "{:?}", plan.left_out());
    assert_eq!(
        plan.variant().falloff_models,
        falloff_bits::GLTF_ATTENUATION
    );
    for name in ["opengl-attenuation", "gltf-spot", "opengl-spot"] {
        let name = format!("falloff:{name}");
        assert!(
            plan.left_out().contains(&name),
            "{name}: {:?}",
            plan.left_out()
        );
    }
}
