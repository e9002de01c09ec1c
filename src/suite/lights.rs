//! Every light and falloff model: each attenuation × each spot cone, with and without
//! a range, falloff on a light's ambient part, and random falloff scenes.

use super::random::{self, Rng, SceneChoice};
use super::Built;
use super::{Case, Input, Op, Term};
use crate::scene::{
    AmbientModel, Attenuation, Emitter, Falloff, Light, Material, Rgb, Scene, SpecularModel, Spot,
};
use crate::GBuffer;

const FAMILY: &str = "lights";

fn attenuations() -> [(&'static str, Attenuation); 5] {
    [
        ("none", Attenuation::None),
        (
            "gl-1-0.3-0.2",
            Attenuation::OpenGl {
                constant: 1.0,
                linear: 0.3,
                quadratic: 0.2,
            },
        ),
        (
            "gl-inverse-square",
            Attenuation::OpenGl {
                constant: 0.0,
                linear: 0.0,
                quadratic: 1.0,
            },
        ),
        ("gltf", Attenuation::Gltf { range: None }),
        ("gltf-range-2.5", Attenuation::Gltf { range: Some(2.5) }),
    ]
}

fn spots() -> [(&'static str, Option<Spot>); 5] {
    [
        ("no-spot", None),
        (
            "gl-spot-35-exp4",
            Some(Spot::OpenGl {
                direction: [0.0, 0.0, -1.0],
                cutoff_deg: 35.0,
                exponent: 4.0,
            }),
        ),
        (
            "gl-spot-90-exp0",
            Some(Spot::OpenGl {
                direction: [0.0, 0.0, -1.0],
                cutoff_deg: 90.0,
                exponent: 0.0,
            }),
        ),
        (
            "gl-spot-180",
            Some(Spot::OpenGl {
                direction: [0.0, 0.0, -1.0],
                cutoff_deg: 180.0,
                exponent: 3.0,
            }),
        ),
        (
            "gltf-spot-10-40",
            Some(Spot::Gltf {
                direction: [0.1, 0.0, -1.0],
                inner_deg: 10.0,
                outer_deg: 40.0,
            }),
        ),
    ]
}

/// One point light over the G-buffer's box, Blinn with shininess 12.
pub fn one_light_scene(falloff: Falloff, ambient: f64) -> Scene {
    Scene {
        eye: [0.0, 0.0, 5.0],
        ambient: Rgb::ZERO,
        ambient_model: AmbientModel::Diffuse,
        specular_model: SpecularModel::Blinn,
        diffuse_light_color: false,
        material: Material {
            kd: Rgb::grey(0.7),
            ks: Rgb::grey(0.3),
            shininess: 12.0,
            ..Default::default()
        },
        lights: vec![Light::Point {
            position: [0.3, -0.2, 2.0],
            emitter: Emitter {
                intensity: 2.0,
                ambient: Rgb::grey(ambient),
                ..Default::default()
            },
            falloff,
        }],
    }
}

pub(super) fn cases() -> Vec<Case> {
    let mut out = Vec::new();
    for (k, (an, attenuation)) in attenuations().into_iter().enumerate() {
        for (j, (sn, spot)) in spots().into_iter().enumerate() {
            // Every other combination also has a hard range.
            let range = ((k + j) % 2 == 1).then_some(2.2);
            let what = format!(
                "{an}/{sn}{}",
                if range.is_some() { "/range-2.2" } else { "" }
            );
            out.push(
                Case::new(FAMILY, what, Term::Falloff, move || {
                    let falloff = Falloff {
                        attenuation,
                        spot,
                        range,
                    };
                    let mut rng = Rng::new(77);
                    Input::new(
                        one_light_scene(falloff, 0.05),
                        random::gbuffer(&mut rng, 31, 23),
                    )
                })
                .relying_on(&Op::POWER),
            );
        }
    }
    out.push(Case::new(
        FAMILY,
        "falloff-on-ambient",
        Term::Falloff,
        || {
            // A light with only an ambient part: OpenGL's a_cm·a_cli·att·spot, lit or not.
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
                vec![[0.0, 0.0, 1.0], [0.0, 0.0, -1.0]],
                Some(vec![[0.3, -0.2, 1.0], [0.3, -0.2, 0.0]]),
                Some(vec![[1.0; 3]; 2]),
            )
            .built();
            Input::new(scene, g)
        },
    ));
    for seed in [300u64, 301, 302, 303] {
        out.push(
            Case::new(
                FAMILY,
                format!("random-falloff-{seed}"),
                Term::Falloff,
                move || {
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
                    Input::new(scene, random::gbuffer(&mut rng, 27, 19))
                },
            )
            .relying_on(&Op::POWER),
        );
    }
    out
}
