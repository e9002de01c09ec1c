//! The stiff cases: where the bound is widest or the arithmetic most fragile.
//! Shininess 0, 1e4 and 1e6; grazing light; degenerate vectors; geometry 2^20 and
//! 2^23 from the origin; tiny and huge normals; intensities near f32's limits;
//! results that overflow f32; background, invalid and NaN pixels.

use super::options::{model_name, SPECULAR_MODELS};
use super::random::{self, Rng, SceneChoice};
use super::Built;
use super::{rebuilt, Case, Input, Op, Term};
use crate::scene::{Attenuation, Emitter, Falloff, Light, Material, Rgb, Scene, SpecularModel};
use crate::GBuffer;

const FAMILY: &str = "stiff";

/// A white point light of `intensity` at `position`.
pub fn point(position: [f64; 3], intensity: f64) -> Light {
    Light::Point {
        position,
        emitter: Emitter {
            intensity,
            ..Default::default()
        },
        falloff: Falloff::default(),
    }
}

/// kd 0.6, ks 0.4, the eye at (0, 0, 5).
pub fn plain_scene(lights: Vec<Light>, shininess: f64, model: SpecularModel) -> Scene {
    Scene {
        eye: [0.0, 0.0, 5.0],
        ambient: Rgb::ZERO,
        ambient_model: Default::default(),
        specular_model: model,
        diffuse_light_color: false,
        material: Material {
            kd: Rgb::grey(0.6),
            ks: Rgb::grey(0.4),
            shininess,
            ..Default::default()
        },
        lights,
    }
}

/// A one-row G-buffer of these normals and positions, albedo one.
pub fn row(normals: Vec<[f32; 3]>, positions: Vec<[f32; 3]>) -> GBuffer {
    let n = normals.len();
    GBuffer::new(
        n as u32,
        1,
        normals,
        Some(positions),
        Some(vec![[1.0; 3]; n]),
    )
    .built()
}

/// N·L from −1e-3 to +1e-3 through 0 under one directional light.
pub fn grazing() -> (Scene, GBuffer) {
    let n = 201;
    let normals = (0..n)
        .map(|i| [(i as f32 - 100.0) * 1e-5, 0.0, 1.0])
        .collect();
    let s = Scene {
        lights: vec![Light::Directional {
            direction: [-1.0, 0.0, 0.0],
            emitter: Emitter::default(),
        }],
        ..plain_scene(vec![], 8.0, SpecularModel::Blinn)
    };
    (s, row(normals, vec![[0.0; 3]; n]))
}

/// Pixel 0 on the point light (L = N), pixel 1 at the eye (E = N), pixel 2 lit from
/// behind the eye's side (unlit), pixel 3 beyond the eye with E = −L under a light it
/// faces (Blinn's H = N). Pixels 0, 1 and 3 are conventions ([`Input::conventions`]).
pub fn degenerate(model: SpecularModel) -> (Scene, GBuffer) {
    let light = [0.5, 0.0, 1.0];
    let directional = |z: f64| Light::Directional {
        direction: [0.0, 0.0, z],
        emitter: Emitter::default(),
    };
    let s = plain_scene(
        vec![point(light, 1.0), directional(1.0), directional(-1.0)],
        10.0,
        model,
    );
    let g = row(
        vec![[0.0, 0.0, 1.0]; 4],
        vec![
            light.map(|c| c as f32),
            [0.0, 0.0, 5.0],
            [0.0, 0.0, 0.0],
            [0.0, 0.0, 10.0],
        ],
    );
    (s, g)
}

/// A random scene and G-buffer moved by `offset` along every axis, positions snapped
/// to the ULP `1/grid` at the offset so that the move is exact in f32.
pub fn translated(offset: f64, grid: f32) -> (Scene, GBuffer) {
    let mut rng = Rng::new(2024);
    let mut scene = random::scene(&mut rng, SceneChoice::default());
    let g = random::gbuffer(&mut rng, 32, 16);
    let far = g
        .positions()
        .unwrap_or_default()
        .iter()
        .map(|p| {
            p.map(|c| ((c * grid).round() / grid) as f64 + offset)
                .map(|c| c as f32)
        })
        .collect();
    let shift = |p: [f64; 3]| p.map(|c| c + offset);
    scene.eye = shift(scene.eye);
    for l in &mut scene.lights {
        if let Light::Point { position, .. } = l {
            *position = shift(*position);
        }
    }
    (
        scene,
        rebuilt(&g, Some(far), g.albedo().map(|a| a.to_vec())),
    )
}

/// Four pixels under ten lights of `intensity` each, kd = ks = `k`.
pub fn intensities(intensity: f64, k: f64, lights: usize) -> (Scene, GBuffer) {
    let g = row(
        vec![[0.0, 0.0, 1.0]; 4],
        vec![[0.0; 3], [0.5, 0.0, 0.0], [0.0, 0.5, 0.0], [-0.5, 0.0, 0.0]],
    );
    let mut s = plain_scene(
        (0..lights)
            .map(|i| point([i as f64 * 0.1, 0.0, 2.0], intensity))
            .collect(),
        4.0,
        SpecularModel::Phong,
    );
    s.material.kd = Rgb::grey(k);
    s.material.ks = Rgb::grey(k);
    (s, g)
}

/// Falloff lights 1e16 away, where d² = 1e32 is beyond the range a plain f32 length
/// keeps accurate, with intensities of 1e32 that bring the weight back to about one.
pub fn far_falloff_lights() -> (Scene, GBuffer) {
    let mut rng = Rng::new(1616);
    let mut scene = random::scene(&mut rng, SceneChoice::default());
    let far = |x: f64, attenuation: Attenuation| Light::Point {
        position: [x, 0.3e16, 1e16],
        emitter: Emitter {
            intensity: 1e32,
            ..Default::default()
        },
        falloff: Falloff {
            attenuation,
            spot: None,
            range: Some(3e16),
        },
    };
    scene.lights = vec![
        far(0.5e16, Attenuation::Gltf { range: Some(4e16) }),
        far(
            -0.5e16,
            Attenuation::OpenGl {
                constant: 0.0,
                linear: 0.0,
                quadratic: 1.0,
            },
        ),
    ];
    (scene, random::gbuffer(&mut rng, 16, 8))
}

/// Background, invalid (NaN, Inf, subnormal normal; NaN and Inf positions) and two
/// surface pixels.
pub fn degenerate_pixels() -> (Scene, GBuffer) {
    let mut rng = Rng::new(3);
    let scene = random::scene(&mut rng, SceneChoice::default());
    let mut normals = vec![[0.0, 0.0, 1.0f32]; 8];
    let mut positions = vec![[0.0, 0.0, 0.0f32]; 8];
    normals[0] = [0.0; 3];
    normals[1] = [f32::NAN, 0.0, 1.0];
    normals[2] = [f32::INFINITY, 0.0, 0.0];
    normals[3] = [1e-40, 0.0, 0.0];
    positions[4] = [f32::NAN, 0.0, 0.0];
    positions[5] = [0.0, f32::NEG_INFINITY, 0.0];
    let g = GBuffer::new(4, 2, normals, Some(positions), Some(vec![[0.5; 3]; 8])).built();
    (scene, g)
}

fn shininess_cases(out: &mut Vec<Case>) {
    for f in [0.0, 1e4, 1e6] {
        for model in SPECULAR_MODELS {
            let what = format!("shininess-{f:e}/{}", model_name(model));
            let term = if f == 0.0 {
                Term::Specular
            } else {
                Term::Power
            };
            out.push(
                Case::new(FAMILY, what, term, move || {
                    let mut rng = Rng::new(f as u64 + 17);
                    let mut s = random::scene(
                        &mut rng,
                        SceneChoice {
                            specular: Some(model),
                            ..Default::default()
                        },
                    );
                    s.material.shininess = f;
                    Input::new(s, random::gbuffer(&mut rng, 24, 24))
                })
                .relying_on(&Op::POWER),
            );
        }
    }
}

pub(super) fn cases() -> Vec<Case> {
    let mut out = Vec::new();
    shininess_cases(&mut out);
    out.push(
        Case::new(FAMILY, "grazing-light", Term::Diffuse, || {
            let (s, g) = grazing();
            Input::new(s, g)
        })
        .relying_on(&Op::POWER),
    );
    for model in SPECULAR_MODELS {
        out.push(
            Case::new(
                FAMILY,
                format!("degenerate-vectors/{}", model_name(model)),
                Term::Specular,
                move || {
                    let (s, g) = degenerate(model);
                    Input {
                        conventions: vec![0, 1, 3],
                        ..Input::new(s, g)
                    }
                },
            )
            .relying_on(&Op::POWER),
        );
    }
    for (what, offset, grid) in [
        ("2^20", 2f64.powi(20), 8.0f32),
        ("2^23", 2f64.powi(23), 1.0),
    ] {
        out.push(
            Case::new(
                FAMILY,
                format!("translated-{what}"),
                Term::LightVector,
                move || {
                    let (s, g) = translated(offset, grid);
                    Input::new(s, g)
                },
            )
            .relying_on(&Op::POWER),
        );
    }
    for scale in [1e-30f32, 1e30] {
        out.push(
            Case::new(
                FAMILY,
                format!("normals-x{scale:e}"),
                Term::Diffuse,
                move || {
                    let mut rng = Rng::new(99);
                    let s = random::scene(&mut rng, SceneChoice::default());
                    let g = random::gbuffer(&mut rng, 20, 10);
                    let normals = g.normals().iter().map(|n| n.map(|c| c * scale)).collect();
                    let scaled = GBuffer::new(
                        20,
                        10,
                        normals,
                        g.positions().map(|p| p.to_vec()),
                        g.albedo().map(|a| a.to_vec()),
                    )
                    .built();
                    Input::new(s, scaled)
                },
            )
            .relying_on(&Op::POWER),
        );
    }
    // (name, intensity of each light, kd = ks, lights, what it relies on beyond pow)
    type Limit = (&'static str, f64, f64, usize, Op);
    let limits: [Limit; 3] = [
        // Their sum overflows f32; the result (kd = 1e-3) does not.
        ("intensity-3e38-x10", 3e38, 1e-3, 10, Op::Mul),
        // Subnormal intensities, brought back by kd = ks = 1e30.
        ("intensity-subnormal", 1e-40, 1e30, 3, Op::Denormals),
        // The exact result is beyond f32's range: only an infinity is right.
        ("result-overflows-f32", 3e38, 1.0, 10, Op::NanInf),
    ];
    for (what, intensity, k, lights, op) in limits {
        out.push(
            Case::new(FAMILY, what, Term::Magnitude, move || {
                let (s, g) = intensities(intensity, k, lights);
                Input::new(s, g)
            })
            .relying_on(&[op])
            .relying_on(&Op::POWER),
        );
    }
    out.push(
        Case::new(FAMILY, "falloff-lights-at-1e16", Term::Magnitude, || {
            let (s, g) = far_falloff_lights();
            Input::new(s, g)
        })
        .relying_on(&Op::POWER),
    );
    out.push(
        Case::new(FAMILY, "background-and-invalid-pixels", Term::Exact, || {
            let (s, g) = degenerate_pixels();
            Input::new(s, g)
        })
        .relying_on(&[Op::NanInf, Op::Denormals])
        .relying_on(&Op::POWER),
    );
    out
}
