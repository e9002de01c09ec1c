//! The light catalogue: attenuation, spots and ranges of every model, the OpenGL 2.1
//! fixed-function profile, glTF lights, and per-pixel material layers.
#![allow(clippy::needless_range_loop)] // per-channel formulas read best indexed

mod common;

use std::path::PathBuf;

use common::random::{self, Rng, SceneChoice};
use common::{assert_every_backend_within, assert_within, gpu};
use illum::compare;
use illum::cpu::reference;
use illum::gbuffer::MaterialLayers;
use illum::scene::{AmbientModel, Attenuation, Emitter, Falloff, Light, Rgb, SpecularModel, Spot};
use illum::{GBuffer, Plan, PlanOptions};

#[test]
fn random_falloff_scenes_agree_with_the_reference() {
    let gpu = gpu();
    for backend in common::backends(&gpu) {
        let _on = common::on(backend);
        for seed in 300..316 {
            let mut rng = Rng::new(seed);
            let count = 2 + rng.below(6);
            let scene = random::scene(
                &mut rng,
                SceneChoice {
                    falloff: true,
                    lights: Some(count),
                    ..Default::default()
                },
            );
            let g = random::gbuffer(&mut rng, 27, 19);
            assert_within(
                &common::vs_reference(backend, &scene, &g),
                &format!("seed {seed}"),
            );
        }
    }
}

use illum::suite::lights::one_light_scene;

#[test]
fn every_attenuation_and_spot_model_agrees_with_the_reference() {
    let gpu = gpu();
    for backend in common::backends(&gpu) {
        let _on = common::on(backend);
        let attenuations = [
            Attenuation::None,
            Attenuation::OpenGl {
                constant: 1.0,
                linear: 0.3,
                quadratic: 0.2,
            },
            Attenuation::OpenGl {
                constant: 0.0,
                linear: 0.0,
                quadratic: 1.0,
            },
            Attenuation::Gltf { range: None },
            Attenuation::Gltf { range: Some(2.5) },
        ];
        let spots = [
            None,
            Some(Spot::OpenGl {
                direction: [0.0, 0.0, -1.0],
                cutoff_deg: 35.0,
                exponent: 4.0,
            }),
            Some(Spot::OpenGl {
                direction: [0.0, 0.0, -1.0],
                cutoff_deg: 90.0,
                exponent: 0.0,
            }),
            Some(Spot::OpenGl {
                direction: [0.0, 0.0, -1.0],
                cutoff_deg: 180.0,
                exponent: 3.0,
            }),
            Some(Spot::Gltf {
                direction: [0.1, 0.0, -1.0],
                inner_deg: 10.0,
                outer_deg: 40.0,
            }),
        ];
        let mut rng = Rng::new(77);
        let g = random::gbuffer(&mut rng, 31, 23);
        for attenuation in attenuations {
            for spot in spots {
                for range in [None, Some(2.2)] {
                    let falloff = Falloff {
                        attenuation,
                        spot,
                        range,
                    };
                    let scene = one_light_scene(falloff, 0.05);
                    let c = common::vs_reference(backend, &scene, &g);
                    assert_within(&c, &format!("{falloff:?}"));
                }
            }
        }
    }
}

#[test]
fn falloff_scales_the_lights_ambient_part_too() {
    // A light with only an ambient part: OpenGL's a_cm·a_cli·att·spot.
    let gpu = gpu();
    let falloff = Falloff {
        attenuation: Attenuation::OpenGl {
            constant: 0.0,
            linear: 0.0,
            quadratic: 1.0,
        },
        ..Default::default()
    };
    let mut scene = one_light_scene(falloff, 0.5);
    scene.lights[0].emitter_mut().intensity = 0.0;
    let g = GBuffer::new(
        2,
        1,
        vec![[0.0, 0.0, 1.0], [0.0, 0.0, -1.0]], // the second faces away: δ = 0
        Some(vec![[0.3, -0.2, 1.0], [0.3, -0.2, 0.0]]),
        Some(vec![[1.0; 3]; 2]),
    )
    .unwrap();
    let plan = common::plan(&scene, &g);
    assert!(plan.variant().light_ambient, "{}", plan.variant());
    for backend in common::backends(&gpu) {
        let _on = common::on(backend);
        let image = backend.shade(&scene, &g, &plan).unwrap().image;
        assert_within(
            &compare::compare(&image, &reference::shade(&scene, &g)),
            "ambient",
        );
        // d = 1 and 2: kd·a_i/d² = 0.35 and 0.0875, lit or not.
        assert!(
            (image.pixels[0][0] - 0.35).abs() < 1e-6,
            "{:?}",
            image.pixels
        );
        assert!(
            (image.pixels[1][0] - 0.0875).abs() < 1e-6,
            "{:?}",
            image.pixels
        );
    }
}

#[test]
fn a_light_out_of_range_contributes_nothing() {
    let gpu = gpu();
    for backend in common::backends(&gpu) {
        let _on = common::on(backend);
        let mut rng = Rng::new(12);
        let g = random::gbuffer(&mut rng, 16, 16);
        let near = one_light_scene(Falloff::default(), 0.0);
        let mut with_far = near.clone();
        with_far.lights.push(Light::Point {
            position: [100.0, 0.0, 0.0],
            emitter: Emitter {
                intensity: 50.0,
                ambient: Rgb::grey(1.0),
                ..Default::default()
            },
            falloff: Falloff {
                range: Some(10.0),
                ..Default::default()
            },
        });
        let a = common::shade(backend, &near, &g);
        let b = common::shade(backend, &with_far, &g);
        assert_eq!(
            a.pixels, b.pixels,
            "the out-of-range light changed the image"
        );
    }
}

// --- The OpenGL 2.1 fixed-function profile ---

use illum::suite::opengl::{gl_input, GlState};

/// OpenGL 2.1 §2.14.1, local viewer, one-sided, no clamping, written from the spec:
/// c = e_cm + a_cm a_cs + Σ att_i spot_i [a_cm a_cli + (n ⊙ VP_pli) d_cm d_cli
///     + f_i (n ⊙ ĥ_i)^s_rm s_cm s_cli]. f_i is taken as [n·VP_pli > 0], as GL
/// implementations evaluate it (the LIT instruction); see the README.
fn gl_lighting(gl: &GlState, n: [f64; 3], v: [f64; 3]) -> [f64; 3] {
    let dot = |a: [f64; 3], b: [f64; 3]| a[0] * b[0] + a[1] * b[1] + a[2] * b[2];
    let norm = |a: [f64; 3]| {
        let l = dot(a, a).sqrt();
        a.map(|c| c / l)
    };
    let n = norm(n);
    let vp_e = norm([gl.eye[0] - v[0], gl.eye[1] - v[1], gl.eye[2] - v[2]]);
    let mut c = [0.0; 3];
    for k in 0..3 {
        c[k] = gl.ke[k] + gl.ka[k] * gl.scene_ambient[k];
    }
    for l in &gl.lights {
        let p = l.position;
        let (vp, dist) = if p[3] != 0.0 {
            let q = [p[0] / p[3] - v[0], p[1] / p[3] - v[1], p[2] / p[3] - v[2]];
            let d = dot(q, q).sqrt();
            (q.map(|c| c / d), d)
        } else {
            (norm([p[0], p[1], p[2]]), 0.0)
        };
        let att = if p[3] != 0.0 {
            let [k0, k1, k2] = l.attenuation;
            1.0 / (k0 + k1 * dist + k2 * dist * dist)
        } else {
            1.0
        };
        let spot = if l.spot_cutoff == 180.0 {
            1.0
        } else {
            let s = norm(l.spot_direction);
            let cos_angle = -dot(vp, s);
            if cos_angle >= l.spot_cutoff.to_radians().cos() {
                cos_angle.max(0.0).powf(l.spot_exponent)
            } else {
                0.0
            }
        };
        let ndl = dot(n, vp);
        let h = norm([vp[0] + vp_e[0], vp[1] + vp_e[1], vp[2] + vp_e[2]]);
        let f = if ndl > 0.0 { 1.0 } else { 0.0 };
        let spec = if gl.shininess == 0.0 {
            1.0
        } else {
            dot(n, h).max(0.0).powf(gl.shininess)
        };
        for k in 0..3 {
            c[k] += att
                * spot
                * (gl.ka[k] * l.ambient[k]
                    + ndl.max(0.0) * gl.kd[k] * l.diffuse[k]
                    + f * spec * gl.ks[k] * l.specular[k]);
        }
    }
    c
}

#[test]
fn the_opengl_profile_reproduces_the_gl_2_1_lighting_equation() {
    let gpu = gpu();
    for backend in common::backends(&gpu) {
        let _on = common::on(backend);
        for seed in 0..6 {
            // The README's mapping of a random GL state; GL has no albedo: c_obj = 1.
            let (gl, scene, g) = gl_input(seed, 24, 18);
            scene.validate().unwrap();
            let image = common::shade(backend, &scene, &g);
            let r = reference::shade(&scene, &g);
            assert_within(&compare::compare(&image, &r), &format!("GL seed {seed}"));
            let mut worst = 0.0f64;
            for i in 0..g.pixel_count() {
                if g.classify(i) != illum::gbuffer::PixelClass::Surface {
                    continue;
                }
                let n = g.normals()[i].map(|c| c as f64);
                let v = g.positions().unwrap()[i].map(|c| c as f64);
                let want = gl_lighting(&gl, n, v);
                for k in 0..3 {
                    worst = worst.max((image.pixels[i][k] as f64 - want[k]).abs());
                    assert!(
                        (r.value[i][k] - want[k]).abs() <= 1e-9,
                        "reference vs GL at pixel {i}: {} vs {}",
                        r.value[i][k],
                        want[k]
                    );
                }
            }
            assert!(
                worst <= 1e-4,
                "GL seed {seed}: GPU vs GL 2.1 max abs {worst:e}"
            );
        }
    }
}

// --- glTF lights ---

fn temp(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("illum-lights-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir.join(name)
}

const GLTF: &str = r#"{
  "asset": {"version": "2.0"},
  "extensionsUsed": ["KHR_lights_punctual"],
  "extensions": {"KHR_lights_punctual": {"lights": [
    {"type": "directional", "name": "sun", "color": [1.0, 0.9, 0.8], "intensity": 3.0},
    {"type": "point", "name": "bulb", "intensity": 20.0, "range": 12.0},
    {"type": "spot", "name": "torch", "color": [0.5, 0.5, 1.0], "intensity": 40.0,
     "spot": {"innerConeAngle": 0.2, "outerConeAngle": 0.6}}
  ]}},
  "scene": 0,
  "scenes": [{"nodes": [0, 1]}],
  "nodes": [
    {"name": "sun", "rotation": [-0.7071068, 0.0, 0.0, 0.7071068],
     "extensions": {"KHR_lights_punctual": {"light": 0}}},
    {"name": "rig", "translation": [0.0, 1.0, 0.0], "children": [2, 3]},
    {"name": "bulb", "translation": [1.0, 2.0, 3.0],
     "extensions": {"KHR_lights_punctual": {"light": 1}}},
    {"name": "torch", "matrix": [1,0,0,0, 0,1,0,0, 0,0,1,0, 0,0,4,1],
     "extensions": {"KHR_lights_punctual": {"light": 2}}}
  ]
}"#;

fn glb(json: &str) -> Vec<u8> {
    let mut j = json.as_bytes().to_vec();
    while !j.len().is_multiple_of(4) {
        j.push(b' ');
    }
    let mut out = Vec::new();
    out.extend_from_slice(b"glTF");
    out.extend_from_slice(&2u32.to_le_bytes());
    out.extend_from_slice(&((12 + 8 + j.len()) as u32).to_le_bytes());
    out.extend_from_slice(&(j.len() as u32).to_le_bytes());
    out.extend_from_slice(&0x4E4F_534Au32.to_le_bytes());
    out.extend_from_slice(&j);
    out
}

fn close(a: [f64; 3], b: [f64; 3]) -> bool {
    (0..3).all(|k| (a[k] - b[k]).abs() < 1e-6)
}

#[test]
fn gltf_lights_are_read_with_their_node_transforms() {
    let gltf = temp("three.gltf");
    std::fs::write(&gltf, GLTF).unwrap();
    let glb_path = temp("three.glb");
    std::fs::write(&glb_path, glb(GLTF)).unwrap();
    for path in [&gltf, &glb_path] {
        let mut lights = illum::io::gltf::read_lights(path).unwrap();
        assert_eq!(lights.len(), 3, "{}", path.display());
        lights.sort_by_key(|l| match l {
            Light::Directional { .. } => 0,
            Light::Point { falloff, .. } if falloff.spot.is_none() => 1,
            _ => 2,
        });
        // The sun: rotated -90° about x, so local −Z points down (−Y).
        match &lights[0] {
            Light::Directional { direction, emitter } => {
                assert!(close(*direction, [0.0, -1.0, 0.0]), "{direction:?}");
                assert_eq!(emitter.intensity, 3.0);
                assert_eq!(emitter.color.0, [1.0, 0.9, 0.8]);
            }
            other => panic!("{other:?}"),
        }
        // The bulb: parent translation + its own.
        match &lights[1] {
            Light::Point {
                position, falloff, ..
            } => {
                assert!(close(*position, [1.0, 3.0, 3.0]), "{position:?}");
                assert_eq!(falloff.attenuation, Attenuation::Gltf { range: Some(12.0) });
                assert_eq!(falloff.range, Some(12.0));
            }
            other => panic!("{other:?}"),
        }
        // The torch: a matrix node under the rig, shining down −Z.
        match &lights[2] {
            Light::Point {
                position, falloff, ..
            } => {
                assert!(close(*position, [0.0, 1.0, 4.0]), "{position:?}");
                match falloff.spot {
                    Some(Spot::Gltf {
                        direction,
                        inner_deg,
                        outer_deg,
                    }) => {
                        assert!(close(direction, [0.0, 0.0, -1.0]));
                        assert!((inner_deg - 0.2f64.to_degrees()).abs() < 1e-9);
                        assert!((outer_deg - 0.6f64.to_degrees()).abs() < 1e-9);
                    }
                    other => panic!("{other:?}"),
                }
            }
            other => panic!("{other:?}"),
        }
    }
    // And shaded, GPU against the reference.
    let mut rng = Rng::new(8);
    let mut scene = random::scene(&mut rng, SceneChoice::default());
    scene.lights = illum::io::gltf::read_lights(&gltf).unwrap();
    scene.validate().unwrap();
    let g = random::gbuffer(&mut rng, 20, 20);
    assert_every_backend_within(&gpu(), &scene, &g, "glTF lights");
}

#[test]
fn bad_gltf_input_gets_a_clear_error() {
    let cases = [
        ("missing.gltf", None, "missing.gltf"),
        ("broken.gltf", Some("{ not json".to_string()), "broken.gltf"),
        (
            "nolights.gltf",
            Some(r#"{"asset": {"version": "2.0"}}"#.into()),
            "no KHR_lights_punctual",
        ),
        (
            "badtype.gltf",
            Some(GLTF.replace(r#""type": "point""#, r#""type": "area""#)),
            "unknown light type `area`",
        ),
        (
            "badindex.gltf",
            Some(GLTF.replace(r#"{"light": 1}"#, r#"{"light": 9}"#)),
            "uses light 9",
        ),
        (
            "badcone.gltf",
            Some(GLTF.replace(r#""outerConeAngle": 0.6"#, r#""outerConeAngle": 0.1"#)),
            "cone angles",
        ),
        (
            "badtypejson.gltf",
            Some(GLTF.replace(r#""intensity": 3.0"#, r#""intensity": "bright""#)),
            "intensity",
        ),
    ];
    for (name, text, needle) in cases {
        let path = temp(name);
        match &text {
            Some(t) => std::fs::write(&path, t).unwrap(),
            None => {
                let _ = std::fs::remove_file(&path);
            }
        }
        let e = illum::io::gltf::read_lights(&path).unwrap_err().to_string();
        assert!(e.contains(needle), "{name}: `{needle}` not in: {e}");
        assert!(e.contains(name), "{name}: the file is not named: {e}");
    }
    let glb_bad = temp("bad.glb");
    std::fs::write(&glb_bad, b"glTF\x01\x00\x00\x00").unwrap();
    let e = illum::io::gltf::read_lights(&glb_bad)
        .unwrap_err()
        .to_string();
    assert!(e.contains("bad.glb"), "{e}");
}

// --- Per-pixel materials ---

fn with_layers(g: &GBuffer, layers: MaterialLayers) -> GBuffer {
    GBuffer::new(
        g.width(),
        g.height(),
        g.normals().to_vec(),
        g.positions().map(|p| p.to_vec()),
        g.albedo().map(|a| a.to_vec()),
    )
    .unwrap()
    .with_materials(layers)
    .unwrap()
}

#[test]
fn uniform_material_layers_equal_the_scene_material() {
    // A layer that holds the same value everywhere must shade exactly like the scene
    // coefficient of that value.
    let gpu = gpu();
    let mut rng = Rng::new(61);
    for model in [AmbientModel::Diffuse, AmbientModel::Opengl] {
        let mut scene = random::scene(
            &mut rng,
            SceneChoice {
                ambient: Some(model),
                ..Default::default()
            },
        );
        scene.material.shininess = 20.0;
        let g = random::gbuffer(&mut rng, 19, 13);
        let n = g.pixel_count();
        let m = scene.material.clone();
        let f32x3 = |c: Rgb| c.0.map(|v| v as f32);
        let layered = with_layers(
            &g,
            MaterialLayers {
                kd: Some(vec![f32x3(m.kd); n]),
                ks: Some(vec![f32x3(m.ks); n]),
                ka: Some(vec![f32x3(m.ka); n]),
                emission: Some(vec![f32x3(m.emission); n]),
                shininess: Some(vec![20.0; n]),
            },
        );
        // The scene's own coefficients, rounded as the layers are.
        let mut rounded = scene.clone();
        for c in [
            &mut rounded.material.kd,
            &mut rounded.material.ks,
            &mut rounded.material.ka,
            &mut rounded.material.emission,
        ] {
            *c = Rgb(c.0.map(|v| v as f32 as f64));
        }
        let plan = common::plan(&scene, &layered);
        assert_ne!(plan.variant().material, 0, "{}", plan.variant());
        let r = reference::shade(&rounded, &g);
        for backend in common::backends(&gpu) {
            let image = backend.shade(&scene, &layered, &plan).unwrap().image;
            let what = format!("{:?}: {model:?} layers", backend.kind());
            assert_within(&compare::compare(&image, &r), &what);
        }
    }
}

#[test]
fn varying_layers_change_each_pixel_as_documented() {
    let gpu = gpu();
    let mut rng = Rng::new(62);
    let scene = random::scene(
        &mut rng,
        SceneChoice {
            specular: Some(SpecularModel::Phong),
            ..Default::default()
        },
    );
    let g = random::gbuffer(&mut rng, 17, 11);
    let n = g.pixel_count();
    let layered = with_layers(
        &g,
        MaterialLayers {
            ks: Some((0..n).map(|i| [(i % 5) as f32 * 0.2; 3]).collect()),
            shininess: Some((0..n).map(|i| (i % 7) as f32 * 10.0).collect()),
            ..Default::default()
        },
    );
    let plan = common::plan(&scene, &layered);
    let r = reference::shade(&scene, &layered);
    for backend in common::backends(&gpu) {
        let image = backend.shade(&scene, &layered, &plan).unwrap().image;
        let what = format!("{:?}: varying layers", backend.kind());
        assert_within(&compare::compare(&image, &r), &what);
    }
    // Pixel by pixel, the reference with the layers is the scene with that pixel's
    // ks and shininess.
    for i in [0usize, 3, 10, 50, 100] {
        if g.classify(i) != illum::gbuffer::PixelClass::Surface {
            continue;
        }
        let mut s = scene.clone();
        s.material.ks = Rgb::grey(((i % 5) as f32 * 0.2) as f64);
        s.material.shininess = (i % 7) as f64 * 10.0;
        let single = reference::shade(&s, &g);
        for k in 0..3 {
            assert!(
                (single.value[i][k] - r.value[i][k]).abs() < 1e-12,
                "pixel {i}"
            );
        }
    }
}

#[test]
fn absent_layers_cost_nothing_and_unused_ones_are_not_uploaded() {
    let mut rng = Rng::new(63);
    let scene = random::scene(&mut rng, SceneChoice::default());
    let g = random::gbuffer(&mut rng, 4, 4);
    let plain = Plan::for_description(&scene, g.description(), PlanOptions::new()).unwrap();
    let planned = common::plan(&scene, &g);
    // Without the data, the description's plan keeps the overflow-safe combination.
    let planned_variant = illum::VariantKey {
        safe_combine: true,
        integer_shininess: 0,
        ..planned.variant()
    };
    assert_eq!(planned_variant, plain.variant());
    assert_eq!(planned.lights(), plain.lights());
    assert_eq!(plain.variant().material, 0);
    // A ks layer in a scene whose lights have no specular part is left out.
    let mut dull = scene.clone();
    for l in &mut dull.lights {
        l.emitter_mut().specular = Some(Rgb::ZERO);
    }
    let layered = with_layers(
        &g,
        MaterialLayers {
            ks: Some(vec![[0.5; 3]; 16]),
            ..Default::default()
        },
    );
    let plan = common::plan(&dull, &layered);
    assert_eq!(plan.variant().material, 0);
    assert!(
        plan.left_out().contains(&"material:ks".to_string()),
        "{:?}",
        plan.left_out()
    );
}

/// Every attenuation, spot and range model against the oracle written from the
/// OpenGL and KHR_lights_punctual texts (`common::formula`), on every backend and the
/// reference, so that a wrong cone or window shared by all of them still fails.
#[test]
fn falloff_models_agree_with_the_gl_and_khr_texts() {
    let gpu = gpu();
    for seed in 0..24 {
        let mut rng = Rng::new(7000 + seed);
        let scene = random::scene(
            &mut rng,
            SceneChoice {
                falloff: true,
                lights: Some(6),
                ..Default::default()
            },
        );
        let g = random::gbuffer(&mut rng, 21, 13);
        let formula = common::formula::shade(&scene, &g);
        let r = reference::shade(&scene, &g).to_image();
        let d = common::formula::max_rel_diff(&r.pixels, &formula);
        assert!(d <= 1e-6, "seed {seed}: reference vs the texts {d:e}");
        for backend in common::backends(&gpu) {
            let image = common::shade(backend, &scene, &g);
            let d = common::formula::max_rel_diff(&image.pixels, &formula);
            assert!(
                d <= 1e-4,
                "seed {seed}, {:?}: vs the texts {d:e}",
                backend.kind()
            );
        }
    }
}
