//! Stiff and extreme inputs: each has a documented behaviour, GPU and reference agree
//! within the derived bound, and nothing turns finite input into NaN or infinity.

mod common;

use common::mutants::Breaks;
use common::random::{self, Rng, SceneChoice};
use common::{assert_same_bits, assert_within, gpu, gpu_with, vs_reference};
use illum::compare;
use illum::cpu::reference;
use illum::gpu::GpuOptions;
use illum::scene::{Emitter, Light, Rgb, Scene, SpecularModel};
use illum::{Backend, GBuffer, Plan, PlanOptions, SumScheme};

use illum::suite::many::eight_decades as many_lights;
use illum::suite::stiff::{plain_scene as scene, point, row as flat};

fn all_finite(image: &illum::Image) -> bool {
    image.pixels.iter().flatten().all(|c| c.is_finite())
}

#[test]
fn shininess_zero_makes_every_lit_highlight_one() {
    // 0^0 = 1: a lit pixel whose specular cosine clamps to 0 still gets Is.
    let gpu = gpu();
    for b in common::backends(&gpu) {
        let _on = common::on(b);
        for model in [
            SpecularModel::Phong,
            SpecularModel::PhongLight,
            SpecularModel::Blinn,
        ] {
            let s = scene(vec![point([5.0, 0.0, 0.1], 1.0)], 0.0, model);
            let g = flat(
                vec![[0.0, 0.0, 1.0]; 2],
                vec![[0.0, 0.0, 0.0], [0.1, 0.0, 0.0]],
            );
            let image = common::shade(b, &s, &g);
            let r = reference::shade(&s, &g);
            assert_within(&compare::compare(&image, &r), &format!("{model:?}"));
            // N·L > 0 (the light is barely above the surface), so ks·Is·1 = 0.4 is in there.
            assert!(r.value[0][0] >= 0.4 && image.pixels[0][0] >= 0.4 - 1e-6);
        }
    }
}

#[test]
fn huge_and_non_integer_shininess() {
    let gpu = gpu();
    for b in common::backends(&gpu) {
        let _on = common::on(b);
        for f in [0.5, 2.5, 33.3, 1e4, 1e6] {
            for model in [
                SpecularModel::Phong,
                SpecularModel::PhongLight,
                SpecularModel::Blinn,
            ] {
                let mut rng = Rng::new(f as u64 + 17);
                let mut s = random::scene(
                    &mut rng,
                    SceneChoice {
                        specular: Some(model),
                        ..Default::default()
                    },
                );
                s.material.shininess = f;
                let g = random::gbuffer(&mut rng, 24, 24);
                let image = common::shade(b, &s, &g);
                assert!(all_finite(&image), "f = {f}");
                let c = compare::compare(&image, &reference::shade(&s, &g));
                assert_within(&c, &format!("f = {f}, {model:?}"));
            }
        }
    }
}

#[test]
fn grazing_light_switches_the_mask_without_surprises() {
    // N·L from −1e-3 to +1e-3 through 0: within the bound (which admits either side of
    // the mask only where |N·L| is within its own error), finite, and monotone in the
    // diffuse term apart from the mask.
    let gpu = gpu();
    for b in common::backends(&gpu) {
        let _on = common::on(b);
        let n = 201;
        let normals: Vec<[f32; 3]> = (0..n)
            .map(|i| {
                let t = (i as f32 - 100.0) * 1e-5;
                [t, 0.0, 1.0]
            })
            .collect();
        let s = Scene {
            lights: vec![Light::Directional {
                direction: [-1.0, 0.0, 0.0],
                emitter: Emitter::default(),
            }],
            ..scene(vec![], 8.0, SpecularModel::Blinn)
        };
        let g = flat(normals, vec![[0.0; 3]; n]);
        let image = common::shade(b, &s, &g);
        assert!(all_finite(&image));
        assert_within(
            &compare::compare(&image, &reference::shade(&s, &g)),
            "grazing",
        );
        let diffuse: Vec<f32> = image.pixels.iter().map(|p| p[0]).collect();
        assert!(diffuse[..100].iter().all(|&d| d <= 1e-6), "unlit side");
        assert!(
            diffuse.windows(2).skip(101).all(|w| w[1] + 1e-7 >= w[0]),
            "monotone"
        );
    }
}

#[test]
fn degenerate_vectors_follow_the_conventions() {
    let gpu = gpu();
    for b in common::backends(&gpu) {
        let _on = common::on(b);
        for model in [
            SpecularModel::Phong,
            SpecularModel::PhongLight,
            SpecularModel::Blinn,
        ] {
            let (s, g) = common::degenerate_scene(model);
            let image = common::shade(b, &s, &g);
            assert!(all_finite(&image), "{model:?}: {:?}", image.pixels);
            let r = reference::shade(&s, &g);
            assert_within(&compare::compare(&image, &r), &format!("{model:?}"));
            common::check_conventions(&image, &r).unwrap_or_else(|e| panic!("{model:?}: {e}"));
            // At the light: L = N, so N·L = 1 and the diffuse part is kd·Id = 0.6.
            assert!(r.value[0][0] >= 0.6, "{model:?}: {:?}", r.value[0]);
            // Blinn's E = −L at pixel 3: H = N, so that light's highlight is ks·Is.
            if model == SpecularModel::Blinn {
                assert!(r.value[3][0] >= 0.4, "{:?}", r.value[3]);
            }
        }
    }
}

#[test]
fn translating_the_scene_far_away_changes_nothing_beyond_the_bound() {
    let gpu = gpu();
    for b in common::backends(&gpu) {
        let _on = common::on(b);
        let mut rng = Rng::new(2024);
        let base = random::scene(&mut rng, SceneChoice::default());
        let g = random::gbuffer(&mut rng, 32, 16);
        // Positions on a grid of the ULP at the offset stay exact in f32 after the move
        // (2^20: ULP 1/8; 2^23: ULP 1), so both scenes hold the same geometry.
        for (offset, grid) in [(2f64.powi(20), 8.0f32), (2f64.powi(23), 1.0)] {
            let snap = |p: [f32; 3]| p.map(|c| (c * grid).round() / grid);
            let near: Vec<[f32; 3]> = g.positions().unwrap().iter().map(|&p| snap(p)).collect();
            let far: Vec<[f32; 3]> = near
                .iter()
                .map(|p| p.map(|c| (c as f64 + offset) as f32))
                .collect();
            for (a, b) in near.iter().zip(&far) {
                for k in 0..3 {
                    assert_eq!(b[k] as f64 - offset, a[k] as f64, "not exact");
                }
            }
            let mk = |pos: Vec<[f32; 3]>| {
                GBuffer::new(
                    32,
                    16,
                    g.normals().to_vec(),
                    Some(pos),
                    g.albedo().map(|a| a.to_vec()),
                )
                .unwrap()
            };
            let (g_near, g_far) = (mk(near.clone()), mk(far));
            let mut moved = base.clone();
            let shift = |p: [f64; 3]| p.map(|c| c + offset);
            moved.eye = shift(moved.eye);
            for l in &mut moved.lights {
                if let Light::Point { position, .. } = l {
                    *position = shift(*position);
                }
            }
            let image_far = common::shade(b, &moved, &g_far);
            // Held to the untranslated reference: the translation must not show.
            let c = compare::compare(&image_far, &reference::shade(&base, &g_near));
            assert_within(&c, &format!("translated by {offset}"));
            assert!(
                c.max_rel_err < 1e-5,
                "rel err {} at offset {offset}",
                c.max_rel_err
            );
        }
    }
}

#[test]
fn tiny_and_huge_normals_normalise_without_underflow_or_overflow() {
    let gpu = gpu();
    for b in common::backends(&gpu) {
        let _on = common::on(b);
        let mut rng = Rng::new(99);
        let s = random::scene(&mut rng, SceneChoice::default());
        let g = random::gbuffer(&mut rng, 20, 10);
        let unit = common::shade(b, &s, &g);
        for scale in [1e-30f32, 1e-20, 1e20, 1e30] {
            let normals = g.normals().iter().map(|n| n.map(|c| c * scale)).collect();
            let scaled = GBuffer::new(
                20,
                10,
                normals,
                g.positions().map(|p| p.to_vec()),
                g.albedo().map(|a| a.to_vec()),
            )
            .unwrap();
            let image = common::shade(b, &s, &scaled);
            assert!(all_finite(&image), "scale {scale}");
            let c = compare::compare(&image, &reference::shade(&s, &scaled));
            assert_within(&c, &format!("normals × {scale}"));
            let drift = compare::compare(&image, &reference::shade(&s, &g));
            assert_within(&drift, &format!("normals × {scale} vs unit normals"));
            assert_eq!(image.pixels.len(), unit.pixels.len());
        }
    }
}

#[test]
fn intensities_near_the_f32_limits() {
    let gpu = gpu();
    for b in common::backends(&gpu) {
        let _on = common::on(b);
        let normals = vec![[0.0f32, 0.0, 1.0]; 4];
        let positions = vec![
            [0.0f32; 3],
            [0.5, 0.0, 0.0],
            [0.0, 0.5, 0.0],
            [-0.5, 0.0, 0.0],
        ];
        let g = flat(normals, positions);
        // Ten lights of 3e38: their sum overflows f32, the result (kd = 1e-3) does not.
        let mut huge = scene(
            (0..10)
                .map(|i| point([i as f64 * 0.1, 0.0, 2.0], 3e38))
                .collect(),
            4.0,
            SpecularModel::Phong,
        );
        huge.material.kd = Rgb::grey(1e-3);
        huge.material.ks = Rgb::grey(1e-3);
        // Subnormal intensities, brought back by kd = ks = 1e30.
        let mut tiny = scene(
            (0..3)
                .map(|i| point([i as f64 * 0.1, 0.0, 2.0], 1e-40))
                .collect(),
            4.0,
            SpecularModel::Phong,
        );
        tiny.material.kd = Rgb::grey(1e30);
        tiny.material.ks = Rgb::grey(1e30);
        for (name, s) in [("huge", huge), ("subnormal", tiny)] {
            let image = common::shade(b, &s, &g);
            assert!(all_finite(&image), "{name}: {:?}", image.pixels);
            let r = reference::shade(&s, &g);
            let c = compare::compare(&image, &r);
            assert_within(&c, name);
            assert!(image.pixels[0][0] > 0.0, "{name}: lost to flushing");
            assert!(c.max_rel_err < 1e-5, "{name}: rel err {}", c.max_rel_err);
        }
    }
}

#[test]
fn ten_thousand_lights_over_eight_decades_stay_within_2e_6() {
    let gpu = gpu();
    let mut rng = Rng::new(10_000);
    let mut s = scene(many_lights(10_000, &mut rng), 8.0, SpecularModel::Blinn);
    s.diffuse_light_color = true;
    let g = random::gbuffer(&mut rng, 16, 8);
    let plan = common::plan(&s, &g);
    assert!(
        plan.variant().compensated(),
        "the plan compensates long light sums"
    );
    let r = reference::shade(&s, &g);
    let with_sums = |b: &dyn Backend, sums| {
        let plan = Plan::for_gbuffer(&s, &g, PlanOptions::new().sums(sums)).unwrap();
        compare::compare(&b.shade(&s, &g, &plan).unwrap().image, &r)
    };
    for backend in common::backends(&gpu) {
        let _on = common::on(backend);
        let c = compare::compare(&backend.shade(&s, &g, &plan).unwrap().image, &r);
        assert_within(&c, "compensated");
        let p = with_sums(backend, SumScheme::Plain);
        let b = with_sums(backend, SumScheme::Blocked);
        let kb = with_sums(backend, SumScheme::CompensatedBlocks);
        assert_within(&b, "blocked");
        assert_within(&kb, "compensated blocks");
        assert_within(&p, "plain");
        eprintln!(
            "10,000 lights, {:?}: max rel err compensated {:.3e}, blocked (32) {:.3e}, \
             compensated blocks {:.3e}, plain {:.3e}",
            backend.kind(),
            c.max_rel_err,
            b.max_rel_err,
            kb.max_rel_err,
            p.max_rel_err
        );
        assert!(c.max_rel_err <= 2e-6, "compensated: {:e}", c.max_rel_err);
        // The compensation is real (not simplified away by the driver).
        assert!(
            c.max_rel_err < p.max_rel_err,
            "{:e} vs {:e}",
            c.max_rel_err,
            p.max_rel_err
        );
    }
}

#[test]
fn a_nan_pixel_does_not_leak_into_its_neighbours() {
    let gpu = gpu();
    for b in common::backends(&gpu) {
        let _on = common::on(b);
        let mut rng = Rng::new(5);
        let s = random::scene(&mut rng, SceneChoice::default());
        let g = random::gbuffer(&mut rng, 9, 9);
        let mut normals = g.normals().to_vec();
        let mut positions = g.positions().unwrap().to_vec();
        normals[40] = [f32::NAN; 3];
        positions[41] = [f32::INFINITY, 0.0, 0.0];
        let poisoned = GBuffer::new(
            9,
            9,
            normals,
            Some(positions),
            g.albedo().map(|a| a.to_vec()),
        )
        .unwrap();
        let clean = common::shade(b, &s, &g);
        let dirty = common::shade(b, &s, &poisoned);
        for i in 0..81 {
            if i != 40 && i != 41 {
                assert_eq!(clean.pixels[i], dirty.pixels[i], "pixel {i}");
            }
        }
        assert_eq!(dirty.pixels[40], [0.0; 3]);
        assert_eq!(dirty.pixels[41], [0.0; 3]);
    }
}

/// The conformance check must fail a wrong shader. Each mutation edits the real
/// shader source (the edit is asserted to apply) and runs it through the same path.
#[test]
fn conformance_fails_a_wrong_shader() {
    // A scene of 4 lights runs the one-at-a-time light loop written out (and, with
    // `unrolled_loops` off, the loop itself); one of 20 runs the grouped loop (16
    // lights in two groups, 4 one at a time). Each mutant breaks one or more of them.
    let grouped = illum::shader::GROUPED_FROM_LIGHTS + 4;
    let mut rng = Rng::new(4242);
    let scenes: Vec<(usize, Scene)> = [4, grouped]
        .into_iter()
        .map(|lights| {
            let s = random::scene(
                &mut rng,
                SceneChoice {
                    specular: Some(SpecularModel::Phong),
                    lights: Some(lights),
                    falloff: false,
                    ..Default::default()
                },
            );
            (lights, s)
        })
        .collect();
    let g = random::gbuffer(&mut rng, 24, 16);
    // Ranged lights over a spread G-buffer: the plan culls, and the lists run the
    // culled loop (longer than its unrolled step). Rows that do not end at a tile's
    // edge, so that some subgroups span two tiles (each invocation reads its own list)
    // and others mix one tile's clusters (their union).
    let culled_g = illum::suite::culling::spread_gbuffer(&mut rng, 99, 61);
    let mut culled_scene = random::scene(&mut rng, SceneChoice::default());
    culled_scene.lights = illum::suite::culling::small_lights(&mut rng, 300, 0.6);
    // Two ranges, so that a light's falloff fields differ from its neighbours'.
    for light in culled_scene.lights.iter_mut().step_by(2) {
        if let Light::Point { falloff, .. } = light {
            falloff.attenuation = illum::scene::Attenuation::Gltf { range: Some(0.4) };
            falloff.range = Some(0.4);
        }
    }
    let real = gpu();
    let culled_plan = common::plan(&culled_scene, &culled_g);
    assert!(
        culled_plan.variant().culled,
        "the ranged scene is not culled"
    );
    assert_eq!(
        real.light_loop(&culled_plan.variant(), culled_scene.lights.len()),
        illum::shader::LightLoop::GroupedLists
    );
    assert_within(
        &vs_reference(&real, &culled_scene, &culled_g),
        "the real shader, culled",
    );
    for (lights, s) in &scenes {
        let plan = common::plan(s, &g);
        let expected = if *lights >= illum::shader::GROUPED_FROM_LIGHTS {
            illum::shader::LightLoop::Grouped
        } else {
            illum::shader::LightLoop::Unrolled(*lights as u32)
        };
        assert_eq!(
            real.light_loop(&plan.variant(), *lights),
            expected,
            "{lights} lights"
        );
        assert_within(&vs_reference(&real, s, &g), "the real shader");
    }
    for m in &common::mutants::MUTANTS {
        let name = m.name;
        let counts: &[usize] = match m.breaks {
            Breaks::Both => &[4, grouped],
            Breaks::Each | Breaks::Unrolled => &[4],
            Breaks::Grouped => &[grouped],
            Breaks::Culled | Breaks::CulledGrouped | Breaks::FalloffModels => &[],
        };
        let mutant = gpu_with(GpuOptions {
            shader_source: Some(m.source()),
            // The loop over lists each invocation reads alone is `main`'s.
            light_groups: m.breaks != Breaks::Culled,
            // The one-at-a-time loop runs only where it is not written out.
            unrolled_loops: m.breaks != Breaks::Each,
            ..Default::default()
        });
        if matches!(m.breaks, Breaks::Culled | Breaks::CulledGrouped) {
            let c = vs_reference(&mutant, &culled_scene, &culled_g);
            assert!(
                !c.within_tolerance(),
                "{name}: the mutant passed conformance on the culled scene (worst err/bound {})",
                c.max_bound_ratio
            );
        }
        for (lights, s) in scenes.iter().filter(|(l, _)| counts.contains(l)) {
            let c = vs_reference(&mutant, s, &g);
            assert!(
                !c.within_tolerance(),
                "{name}, {lights} lights: the mutant passed conformance (worst err/bound {})",
                c.max_bound_ratio
            );
            assert!(
                c.max_bound_ratio > 10.0,
                "{name}, {lights} lights: only {}",
                c.max_bound_ratio
            );
        }
    }
}

/// The k-th accumulation scheme: compensated (the plan's, from 16 lights), blocked,
/// plain, compensated blocks.
fn scheme_options(k: usize) -> PlanOptions {
    match k % 4 {
        1 => PlanOptions::new().sums(SumScheme::Blocked),
        2 => PlanOptions::new().sums(SumScheme::Plain),
        3 => PlanOptions::new().sums(SumScheme::CompensatedBlocks),
        _ => PlanOptions::new(),
    }
}

/// Random scenes for the light-loop comparisons: one of each of `counts` lights without
/// falloff, then one of each with (the falloff fields are read and shuffled too), each
/// on a 37×11 G-buffer drawn after it: (its index, its lights, the scene, the G-buffer).
fn loop_cases(seed: u64, counts: &[usize]) -> Vec<(usize, usize, Scene, GBuffer)> {
    let mut rng = Rng::new(seed);
    let without = counts.iter().map(|&n| (n, false));
    let with = counts.iter().map(|&n| (n, true));
    without
        .chain(with)
        .enumerate()
        .map(|(k, (lights, falloff))| {
            let scene = random::scene(
                &mut rng,
                SceneChoice {
                    lights: Some(lights),
                    falloff,
                    ..Default::default()
                },
            );
            let g = random::gbuffer(&mut rng, 37, 11);
            (k, lights, scene, g)
        })
        .collect()
}

/// Shades `plan` through the loop the device chooses and one light at a time
/// (`LightLoop::Each`), holds the two images to the same bits (`what` names the
/// pair), and returns the first run.
fn against_one_at_a_time(
    gpu: &common::CheckedGpu,
    scene: &Scene,
    g: &GBuffer,
    plan: &Plan,
    what: &str,
) -> illum::Run {
    let chosen = gpu.shade_with(scene, g, plan, true).unwrap();
    let each = gpu.shade_with(scene, g, plan, false).unwrap();
    assert_eq!(each.light_loop, Some(illum::shader::LightLoop::Each));
    assert_same_bits(&chosen.image.pixels, &each.image.pixels, what);
    assert!(gpu.take_validation_messages().is_empty());
    chosen
}

#[test]
fn the_written_out_and_the_looped_one_at_a_time_loops_agree_bit_for_bit() {
    // Same lights, same order, same arithmetic: the host path's written-out loop
    // (1 to 15 lights) and the loop it replaces must give one image, for every sum
    // scheme, with falloff, and where the plan leaves ranged lights out (blocked sums
    // then see gaps in the scene's light index).
    let gpu = gpu();
    let (mut written_out, mut with_gaps) = (0, 0);
    for (k, lights, scene, g) in loop_cases(1515, &[1, 2, 5, 8, 9, 15]) {
        let plan = Plan::for_gbuffer(&scene, &g, scheme_options(k)).unwrap();
        let n = plan.lights().len();
        let what = format!(
            "{lights} lights ({n} planned), {}: written out and looped",
            plan.variant()
        );
        let unrolled = against_one_at_a_time(&gpu, &scene, &g, &plan, &what);
        let expected = if plan.variant().culled || n == 0 {
            illum::shader::LightLoop::Each
        } else {
            written_out += 1;
            with_gaps += usize::from(n < lights);
            illum::shader::LightLoop::Unrolled(n as u32)
        };
        assert_eq!(unrolled.light_loop, Some(expected), "{}", plan.variant());
    }
    assert!(written_out >= 10, "{written_out} runs wrote the loop out");
    assert!(with_gaps >= 1, "{with_gaps} runs left lights out");
}

#[test]
fn grouped_and_one_at_a_time_light_loops_agree_bit_for_bit() {
    // Same lights, same order, same arithmetic: the two loops must give one image.
    let gpu = gpu();
    let counts = [16usize, 21, 40, 67];
    let mut groups_as_blocks = 0;
    for (k, lights, scene, g) in loop_cases(77, &counts) {
        let k = k % counts.len();
        let plan = Plan::for_gbuffer(&scene, &g, scheme_options(k)).unwrap();
        assert_eq!(
            gpu.light_loop(&plan.variant(), lights),
            illum::shader::LightLoop::Grouped,
            "lavapipe groups lights"
        );
        let what = format!(
            "{lights} lights, {}: grouped and one at a time",
            plan.variant()
        );
        let grouped = against_one_at_a_time(&gpu, &scene, &g, &plan, &what);
        // Blocked sums over every light of the scene flush a block per group.
        let every_light = plan.lights().iter().enumerate().all(|(at, &l)| at == l);
        let expected = if plan.variant().blocked() && every_light {
            groups_as_blocks += 1;
            illum::shader::LightLoop::GroupedBlocks
        } else {
            illum::shader::LightLoop::Grouped
        };
        assert_eq!(grouped.light_loop, Some(expected), "{}", plan.variant());
    }
    assert!(
        groups_as_blocks >= 2,
        "{groups_as_blocks} runs flushed a block per group"
    );
}

#[test]
fn grouped_and_per_invocation_culled_lists_agree_bit_for_bit() {
    // Where a subgroup's pixels shade one list its lights are read in groups and
    // shuffled, elsewhere each invocation reads its own list: the same lights in the
    // same order with the same arithmetic, so one image, whichever loop a subgroup took.
    use illum::scene::{Attenuation, Falloff, Spot};
    let gpu = gpu();
    let mut rng = Rng::new(91);
    let g = illum::suite::culling::spread_gbuffer(&mut rng, 64, 40);
    for k in 0..4 {
        let mut scene = random::scene(&mut rng, SceneChoice::default());
        scene.lights = illum::suite::culling::small_lights(&mut rng, 203, 0.7);
        // Every falloff field the grouped loop shuffles: OpenGL attenuation, both spot
        // models and the per-light ambient, on a share of the lights.
        for (j, light) in scene.lights.iter_mut().enumerate() {
            let Light::Point {
                emitter, falloff, ..
            } = light
            else {
                continue;
            };
            if j % 3 == 1 {
                *falloff = Falloff {
                    attenuation: Attenuation::OpenGl {
                        constant: 1.0,
                        linear: 0.5,
                        quadratic: 2.0,
                    },
                    spot: Some(Spot::OpenGl {
                        direction: [0.0, 0.0, -1.0],
                        cutoff_deg: 70.0,
                        exponent: 2.0,
                    }),
                    range: Some(0.7),
                };
                emitter.ambient = Rgb([0.01, 0.02, 0.005]);
            } else if j % 3 == 2 {
                falloff.spot = Some(Spot::Gltf {
                    direction: [0.2, 0.1, -1.0],
                    inner_deg: 20.0,
                    outer_deg: 60.0,
                });
            }
        }
        let plan = Plan::for_gbuffer(&scene, &g, scheme_options(k)).unwrap();
        assert!(plan.variant().culled, "{}", plan.variant());
        let grouped = gpu.shade_with(&scene, &g, &plan, true).unwrap();
        let each = gpu.shade_with(&scene, &g, &plan, false).unwrap();
        assert_eq!(
            grouped.light_loop,
            Some(illum::shader::LightLoop::GroupedLists)
        );
        assert_eq!(each.light_loop, Some(illum::shader::LightLoop::Each));
        assert_same_bits(
            &grouped.image.pixels,
            &each.image.pixels,
            &format!("{}: grouped lists and per invocation", plan.variant()),
        );
        assert_within(&vs_reference(&gpu, &scene, &g), "grouped culled lists");
        assert!(gpu.take_validation_messages().is_empty());
    }
}

#[test]
fn the_degenerate_conventions_are_held_in_the_shader_too() {
    // The bound gives up where a direction comes from a zero vector, so these two
    // mutants pass conformance; the conventions' own check must catch them.
    let mutations = [
        (
            "no fallback at a light",
            "let ldir = safe_normalize(to_light, px.n);",
            "let ldir = safe_normalize(to_light, -px.n);",
        ),
        (
            "no Blinn fallback",
            "let h = safe_normalize(px.e + ldir, px.n);",
            "let h = safe_normalize(px.e + ldir, vec3<f32>(0.0));",
        ),
    ];
    let source = illum::shader::SOURCE;
    for (name, from, to) in mutations {
        assert_eq!(
            source.matches(from).count(),
            1,
            "{name}: edit does not apply"
        );
        let mutant = gpu_with(GpuOptions {
            shader_source: Some(source.replace(from, to)),
            ..Default::default()
        });
        let caught = [SpecularModel::Phong, SpecularModel::Blinn]
            .into_iter()
            .any(|model| {
                let (s, g) = common::degenerate_scene(model);
                let image = common::shade(&mutant, &s, &g);
                common::check_conventions(&image, &reference::shade(&s, &g)).is_err()
            });
        assert!(caught, "{name}: the mutant kept the conventions");
    }
}

#[test]
fn the_plain_final_combination_is_the_overflow_safe_one_where_the_plan_proves_it_safe() {
    // Leaving the safe form out is leaving out what the scene does not need: the
    // images are the same, bit for bit, on every backend.
    let gpu = gpu();
    for seed in 0..6 {
        let mut rng = Rng::new(880 + seed);
        let s = random::scene(
            &mut rng,
            SceneChoice {
                falloff: seed % 2 == 0,
                ..Default::default()
            },
        );
        let g = random::gbuffer(&mut rng, 23, 19);
        let plan = common::plan(&s, &g);
        assert!(
            !plan.variant().safe_combine,
            "seed {seed}: {}",
            plan.variant()
        );
        let safe =
            Plan::for_gbuffer(&s, &g, PlanOptions::new().always_overflow_safe(true)).unwrap();
        assert!(safe.variant().safe_combine);
        for b in common::backends(&gpu) {
            let plain = b.shade(&s, &g, &plan).unwrap().image;
            let guarded = b.shade(&s, &g, &safe).unwrap().image;
            assert_eq!(plain.pixels, guarded.pixels, "seed {seed}, {:?}", b.kind());
        }
    }
    // At f32's limits the plan keeps the safe form.
    let mut s = scene(
        vec![point([0.0, 0.0, 1.0], 3e38)],
        8.0,
        SpecularModel::Phong,
    );
    s.material.kd = Rgb::grey(3e38);
    let g = flat(vec![[0.0, 0.0, 1.0]], vec![[0.0; 3]]);
    assert!(common::plan(&s, &g).variant().safe_combine);
}
