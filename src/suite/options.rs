//! Every option of the model: each specular model × ambient model × diffuse tint,
//! seeded random scenes, odd image sizes, and both light loops.

use super::random::{self, Rng, SceneChoice};
use super::{Case, Covers, Input, Term};
use crate::scene::{AmbientModel, SpecularModel};

const FAMILY: &str = "options";

pub(super) const SPECULAR_MODELS: [SpecularModel; 3] = [
    SpecularModel::Phong,
    SpecularModel::PhongLight,
    SpecularModel::Blinn,
];

pub(super) fn model_name(m: SpecularModel) -> &'static str {
    match m {
        SpecularModel::Phong => "phong",
        SpecularModel::PhongLight => "phong-light",
        SpecularModel::Blinn => "blinn",
    }
}

pub(super) fn cases() -> Vec<Case> {
    let mut out = Vec::new();
    let mut seed = 1;
    for specular in SPECULAR_MODELS {
        for ambient in [AmbientModel::Diffuse, AmbientModel::Opengl] {
            for tint in [false, true] {
                seed += 1;
                let what = format!(
                    "{}/{}/{}",
                    model_name(specular),
                    match ambient {
                        AmbientModel::Diffuse => "ambient-diffuse",
                        AmbientModel::Opengl => "ambient-opengl",
                    },
                    if tint { "tinted" } else { "white" }
                );
                out.push(Case::new(FAMILY, what, Term::Specular, move || {
                    let mut rng = Rng::new(seed);
                    let scene = random::scene(
                        &mut rng,
                        SceneChoice {
                            specular: Some(specular),
                            ambient: Some(ambient),
                            diffuse_light_color: Some(tint),
                            ..Default::default()
                        },
                    );
                    Input::new(scene, random::gbuffer(&mut rng, 37, 23))
                }));
            }
        }
    }
    for seed in [100u64, 101, 102, 103] {
        out.push(Case::new(
            FAMILY,
            format!("random-{seed}"),
            Term::Diffuse,
            move || {
                let mut rng = Rng::new(seed);
                let scene = random::scene(&mut rng, SceneChoice::default());
                Input::new(scene, random::gbuffer(&mut rng, 29, 31))
            },
        ));
    }
    for (w, h) in [(1u32, 1u32), (7, 3), (65, 1), (1, 129)] {
        out.push(Case::new(
            FAMILY,
            format!("size-{w}x{h}"),
            Term::Diffuse,
            move || {
                let mut rng = Rng::new(7);
                let scene = random::scene(&mut rng, SceneChoice::default());
                Input::new(scene, random::gbuffer(&mut rng, w, h))
            },
        ));
    }
    // From 16 lights without falloff, devices that can shuffle subgroups read the
    // lights in groups: a loop of its own that must agree with the reference too.
    out.push(
        Case::new(FAMILY, "grouped-light-loop", Term::Sum, || {
            let mut rng = Rng::new(4242);
            let scene = random::scene(
                &mut rng,
                SceneChoice {
                    lights: Some(crate::shader::GROUPED_FROM_LIGHTS + 4),
                    ..Default::default()
                },
            );
            Input::new(scene, random::gbuffer(&mut rng, 24, 16))
        })
        .covering(Covers::Grouped)
        .relying_on(&super::Op::POWER),
    );
    for c in out.iter_mut() {
        // Random scenes draw shininess from {0, 1, 7.5, 32, 100}: pow is in play.
        for op in super::Op::POWER {
            if !c.relies_on.contains(&op) {
                c.relies_on.push(op);
            }
        }
    }
    out
}
