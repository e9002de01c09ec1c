//! Work the plan leaves out: lights out of range of the whole G-buffer, and tiled
//! culling by range and by facing. Left-out lights contribute exactly zero, so the
//! planned image must still match the reference, which evaluates every light.

use super::random::{self, Rng, SceneChoice};
use super::Built;
use super::{rebuilt, Case, Covers, Input, Op, Term};
use crate::scene::{Attenuation, Emitter, Falloff, Light, Rgb, Spot};
use crate::GBuffer;

const FAMILY: &str = "culling";

/// `count` point lights of glTF falloff windowed at `range`, spread over the
/// G-buffer's box.
pub fn small_lights(rng: &mut Rng, count: usize, range: f64) -> Vec<Light> {
    (0..count)
        .map(|_| Light::Point {
            position: [
                rng.range(-2.5, 2.5),
                rng.range(-2.5, 2.5),
                rng.range(-1.0, 1.0),
            ],
            emitter: Emitter {
                color: rng.rgb(0.3, 1.0),
                intensity: rng.range(0.05, 0.3),
                ..Default::default()
            },
            falloff: Falloff {
                attenuation: Attenuation::Gltf { range: Some(range) },
                spot: None,
                range: Some(range),
            },
        })
        .collect()
}

/// A random G-buffer whose positions spread over the image, so that each tile covers
/// its own patch of space.
pub fn spread_gbuffer(rng: &mut Rng, w: u32, h: u32) -> GBuffer {
    let g = random::gbuffer(rng, w, h);
    let positions = (0..(w * h) as usize)
        .map(|i| {
            let (x, y) = ((i % w as usize) as f32, (i / w as usize) as f32);
            [
                x / w as f32 * 5.0 - 2.5,
                y / h as f32 * 5.0 - 2.5,
                g.positions().map_or(0.0, |p| p[i][2]) * 0.2,
            ]
        })
        .collect();
    rebuilt(&g, Some(positions), g.albedo().map(|a| a.to_vec()))
}

/// A random scene (seed `seed`) with 300 small point lights of range 0.6 over a
/// `w`×`h` spread G-buffer.
fn small_lights_over_spread(seed: u64, w: u32, h: u32) -> Input {
    let mut rng = Rng::new(seed);
    let mut scene = random::scene(&mut rng, SceneChoice::default());
    scene.lights = small_lights(&mut rng, 300, 0.6);
    Input::new(scene, spread_gbuffer(&mut rng, w, h))
}

pub(super) fn cases() -> Vec<Case> {
    vec![
        Case::new(FAMILY, "lights-out-of-range", Term::Diffuse, || {
            let mut rng = Rng::new(7);
            let mut scene = random::scene(&mut rng, SceneChoice::default());
            let g = random::gbuffer(&mut rng, 24, 16);
            for k in 0..4 {
                scene.lights.push(Light::Point {
                    position: [50.0 + k as f64, 0.0, 0.0],
                    emitter: Emitter {
                        intensity: 50.0,
                        ambient: Rgb::grey(1.0),
                        ..Default::default()
                    },
                    falloff: Falloff {
                        range: Some(5.0),
                        ..Default::default()
                    },
                });
            }
            Input::new(scene, g)
        })
        .covering(Covers::RangeDropped)
        .relying_on(&Op::POWER),
        Case::new(FAMILY, "tiles-by-range-300-lights", Term::Falloff, || {
            small_lights_over_spread(8, 96, 64)
        })
        .covering(Covers::Culled)
        .relying_on(&Op::POWER),
        // Rows that do not end at a tile's edge: subgroups of the GPU's grouped list loop
        // that span two tiles read their own lists, those within one a union of the
        // lists of the clusters they mix (`src/gpu/tile_unions.rs`).
        Case::new(FAMILY, "tiles-by-range-odd-width", Term::Falloff, || {
            small_lights_over_spread(11, 99, 61)
        })
        .covering(Covers::Culled)
        .relying_on(&Op::POWER),
        // Neighbouring lights of a list with different falloff fields: the GPU's grouped
        // list loop hands each light's fields to every invocation (`main_list_grouped`).
        Case::new(
            FAMILY,
            "tiles-by-range-mixed-falloff",
            Term::Falloff,
            || {
                let mut rng = Rng::new(10);
                let mut scene = random::scene(&mut rng, SceneChoice::default());
                scene.lights = small_lights(&mut rng, 300, 0.6);
                for (k, light) in scene.lights.iter_mut().enumerate() {
                    let Light::Point {
                        emitter, falloff, ..
                    } = light
                    else {
                        continue;
                    };
                    let range = [0.4, 0.6, 0.8][k % 3];
                    falloff.range = Some(range);
                    falloff.attenuation = match k % 4 {
                        0 => Attenuation::OpenGl {
                            constant: 1.0,
                            linear: 0.5,
                            quadratic: 4.0,
                        },
                        _ => Attenuation::Gltf { range: Some(range) },
                    };
                    falloff.spot = match k % 5 {
                        0 => Some(Spot::OpenGl {
                            direction: [0.1, 0.0, -1.0],
                            cutoff_deg: 75.0,
                            exponent: 3.0,
                        }),
                        1 => Some(Spot::Gltf {
                            direction: [0.0, 0.2, -1.0],
                            inner_deg: 15.0,
                            outer_deg: 65.0,
                        }),
                        _ => None,
                    };
                    if k % 7 == 0 {
                        emitter.ambient = Rgb([0.02, 0.01, 0.03]);
                    }
                }
                Input::new(scene, spread_gbuffer(&mut rng, 96, 64))
            },
        )
        .covering(Covers::Culled)
        .relying_on(&Op::POWER),
        Case::new(FAMILY, "tiles-by-facing", Term::Diffuse, || {
            let mut rng = Rng::new(9);
            let mut scene = random::scene(&mut rng, SceneChoice::default());
            let (w, h) = (64u32, 32u32);
            // Left half faces +x, right half −x; a light on each side.
            let normals = (0..w * h)
                .map(|i| {
                    if i % w < w / 2 {
                        [1.0, 0.0, 0.1]
                    } else {
                        [-1.0, 0.0, 0.1]
                    }
                })
                .collect();
            let positions = (0..w * h)
                .map(|i| {
                    [
                        (i % w) as f32 / w as f32 - 0.5,
                        (i / w) as f32 / h as f32 - 0.5,
                        0.0,
                    ]
                })
                .collect();
            scene.lights = vec![
                Light::Directional {
                    direction: [-1.0, 0.0, 0.0],
                    emitter: Emitter::default(),
                },
                Light::Directional {
                    direction: [1.0, 0.0, 0.0],
                    emitter: Emitter::default(),
                },
                Light::Point {
                    position: [5.0, 0.0, 0.0],
                    emitter: Emitter::default(),
                    falloff: Falloff::default(),
                },
            ];
            let g = GBuffer::new(
                w,
                h,
                normals,
                Some(positions),
                Some(vec![[0.8; 3]; (w * h) as usize]),
            )
            .built();
            Input::new(scene, g)
        })
        .covering(Covers::Culled)
        .relying_on(&Op::POWER),
    ]
}
