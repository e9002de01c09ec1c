//! The OpenGL 2.1 fixed-function profile: GL lighting state, the README's mapping of
//! it onto a scene, and seeded random GL states. `tests/lights.rs` holds the mapped
//! scenes against an independent implementation of GL's lighting equation.

use super::random::{self, Rng};
use super::{Case, Input, Op, Term};
use crate::scene::{
    AmbientModel, Attenuation, Emitter, Falloff, Light, Material, Rgb, Scene, SpecularModel, Spot,
};
use crate::GBuffer;

/// One GL light as glLightfv sets it.
#[derive(Clone, Debug)]
pub struct GlLight {
    pub position: [f64; 4],
    pub ambient: [f64; 3],
    pub diffuse: [f64; 3],
    pub specular: [f64; 3],
    pub spot_direction: [f64; 3],
    pub spot_exponent: f64,
    pub spot_cutoff: f64,
    pub attenuation: [f64; 3],
}

/// GL's lighting state: light model, material, the eye (local viewer) and lights.
#[derive(Clone, Debug)]
pub struct GlState {
    pub scene_ambient: [f64; 3],
    pub ka: [f64; 3],
    pub kd: [f64; 3],
    pub ks: [f64; 3],
    pub ke: [f64; 3],
    pub shininess: f64,
    pub eye: [f64; 3],
    pub lights: Vec<GlLight>,
}

/// The README's mapping of GL state onto an illum scene.
pub fn gl_to_scene(gl: &GlState) -> Scene {
    let lights = gl
        .lights
        .iter()
        .map(|l| {
            let emitter = Emitter {
                color: Rgb::ONE,
                intensity: 1.0,
                diffuse: Some(Rgb(l.diffuse)),
                specular: Some(Rgb(l.specular)),
                ambient: Rgb(l.ambient),
            };
            let p = l.position;
            if p[3] == 0.0 {
                // illum has no spot cone for lights at infinity (see the README).
                Light::Directional {
                    direction: [-p[0], -p[1], -p[2]],
                    emitter,
                }
            } else {
                Light::Point {
                    position: [p[0] / p[3], p[1] / p[3], p[2] / p[3]],
                    emitter,
                    falloff: Falloff {
                        attenuation: Attenuation::OpenGl {
                            constant: l.attenuation[0],
                            linear: l.attenuation[1],
                            quadratic: l.attenuation[2],
                        },
                        spot: Some(Spot::OpenGl {
                            direction: l.spot_direction,
                            cutoff_deg: l.spot_cutoff,
                            exponent: l.spot_exponent,
                        }),
                        range: None,
                    },
                }
            }
        })
        .collect();
    Scene {
        eye: gl.eye,
        ambient: Rgb(gl.scene_ambient),
        ambient_model: AmbientModel::Opengl,
        specular_model: SpecularModel::Blinn,
        diffuse_light_color: false,
        material: Material {
            kd: Rgb(gl.kd),
            ks: Rgb(gl.ks),
            ka: Rgb(gl.ka),
            emission: Rgb(gl.ke),
            shininess: gl.shininess,
        },
        lights,
    }
}

/// A random GL state with four lights: one directional, three homogeneous points
/// with w = 1, 2 and 0.5, spot cones and attenuation, shininess from {0, 5, 30, 128}.
pub fn random_state(rng: &mut Rng, seed: u64) -> GlState {
    let rgb = |rng: &mut Rng, hi: f64| [rng.range(0.0, hi), rng.range(0.0, hi), rng.range(0.0, hi)];
    let lights = (0..4)
        .map(|k| {
            let w: f64 = match k {
                0 => 0.0,
                1 => 1.0,
                2 => 2.0,
                _ => 0.5,
            };
            let xyz = [
                rng.range(-2.0, 2.0),
                rng.range(-2.0, 2.0),
                rng.range(1.0, 3.0),
            ];
            GlLight {
                position: [
                    xyz[0] * w.max(0.5),
                    xyz[1] * w.max(0.5),
                    xyz[2] * w.max(0.5),
                    w,
                ],
                ambient: rgb(rng, 0.1),
                diffuse: rgb(rng, 0.5),
                specular: rgb(rng, 0.5),
                spot_direction: [-xyz[0] * 0.5, -xyz[1] * 0.5, -xyz[2]],
                spot_exponent: if k == 1 { 0.0 } else { rng.range(0.0, 10.0) },
                spot_cutoff: if k == 3 || w == 0.0 {
                    180.0
                } else {
                    rng.range(20.0, 90.0)
                },
                attenuation: [
                    rng.range(0.5, 1.0),
                    rng.range(0.0, 0.3),
                    rng.range(0.0, 0.2),
                ],
            }
        })
        .collect();
    GlState {
        scene_ambient: rgb(rng, 0.2),
        ka: rgb(rng, 0.5),
        kd: rgb(rng, 0.8),
        ks: rgb(rng, 0.5),
        ke: rgb(rng, 0.05),
        shininess: [0.0, 5.0, 30.0, 128.0][seed as usize % 4],
        eye: [
            rng.range(-1.0, 1.0),
            rng.range(-1.0, 1.0),
            rng.range(3.0, 5.0),
        ],
        lights,
    }
}

/// The scene and G-buffer of GL seed `seed` (albedo one: GL has no albedo texture).
pub fn gl_input(seed: u64, width: u32, height: u32) -> (GlState, Scene, GBuffer) {
    let mut rng = Rng::new(500 + seed);
    let gl = random_state(&mut rng, seed);
    let scene = gl_to_scene(&gl);
    let g = super::with_albedo_one(&random::gbuffer(&mut rng, width, height));
    (gl, scene, g)
}

pub(super) fn cases() -> Vec<Case> {
    (0..4u64)
        .map(|seed| {
            Case::new(
                "opengl",
                format!("gl21-seed-{seed}"),
                Term::Falloff,
                move || {
                    let (_, scene, g) = gl_input(seed, 24, 18);
                    Input::new(scene, g)
                },
            )
            .relying_on(&Op::POWER)
        })
        .collect()
}
