//! Long light lists: 700 lights (several uniform chunks), and 10,000 lights with
//! intensities over 8 decades, compensated as planned and in plain f32 sums.

use super::random::{self, Rng, SceneChoice};
use super::stiff::plain_scene;
use super::{Case, Covers, Input, Op, Sums, Term};
use crate::scene::{Emitter, Light, SpecularModel};

const FAMILY: &str = "many";

/// `n` lights, half points and half directional, intensities 10^[-8, 0).
pub fn eight_decades(n: usize, rng: &mut Rng) -> Vec<Light> {
    (0..n)
        .map(|_| {
            let emitter = Emitter {
                color: rng.rgb(0.2, 1.0),
                intensity: 10f64.powf(rng.range(-8.0, 0.0)),
                ..Default::default()
            };
            if rng.chance(0.5) {
                Light::Point {
                    position: [
                        rng.range(-4.0, 4.0),
                        rng.range(-4.0, 4.0),
                        rng.range(1.0, 4.0),
                    ],
                    emitter,
                    falloff: Default::default(),
                }
            } else {
                Light::Directional {
                    direction: [rng.range(-0.5, 0.5), rng.range(-0.5, 0.5), -1.0],
                    emitter,
                }
            }
        })
        .collect()
}

/// The 10,000-light scene of the README's figures, Blinn with shininess 8.
pub fn ten_thousand() -> (crate::Scene, crate::GBuffer) {
    let mut rng = Rng::new(10_000);
    let mut s = plain_scene(eight_decades(10_000, &mut rng), 8.0, SpecularModel::Blinn);
    s.diffuse_light_color = true;
    let g = random::gbuffer(&mut rng, 16, 8);
    (s, g)
}

pub(super) fn cases() -> Vec<Case> {
    vec![
        Case::new(FAMILY, "700-lights", Term::Sum, || {
            let mut rng = Rng::new(21);
            let mut scene = random::scene(
                &mut rng,
                SceneChoice {
                    lights: Some(700),
                    ..Default::default()
                },
            );
            for l in &mut scene.lights {
                let e = l.emitter_mut();
                e.intensity *= 0.01;
                e.diffuse = None;
                e.specular = None;
            }
            Input::new(scene, random::gbuffer(&mut rng, 16, 9))
        })
        .covering(Covers::CompensatedBlocks)
        .relying_on(&Op::POWER),
        Case::new(
            FAMILY,
            "10000-lights-8-decades/compensated",
            Term::Sum,
            || {
                let (s, g) = ten_thousand();
                Input {
                    sums: Sums::Compensated,
                    ..Input::new(s, g)
                }
            },
        )
        .covering(Covers::Compensated)
        .relying_on(&Op::POWER),
        Case::new(
            FAMILY,
            "10000-lights-8-decades/compensated-blocks",
            Term::Sum,
            || {
                let (s, g) = ten_thousand();
                Input::new(s, g)
            },
        )
        .covering(Covers::CompensatedBlocks)
        .relying_on(&Op::POWER),
        Case::new(FAMILY, "10000-lights-8-decades/plain", Term::Sum, || {
            let (s, g) = ten_thousand();
            Input {
                sums: Sums::Plain,
                ..Input::new(s, g)
            }
        })
        .relying_on(&Op::POWER),
    ]
}
