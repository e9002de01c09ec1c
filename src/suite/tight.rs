//! Cases built to drive an honest f32 evaluator's error close to one term of the
//! bound, so that the worst error/bound ratio of that term is a tightness figure: a
//! term loosened beyond its realised error shows as a ratio that drops, a term
//! tightened below it as a Fail. Each construction says how close it can get.

use super::stiff::plain_scene;
use super::Built;
use super::{Case, Input, Op, Sums, Term};
use crate::scene::{
    Attenuation, Emitter, Falloff, Light, Material, Rgb, Scene, SpecularModel, Spot,
};
use crate::GBuffer;

const FAMILY: &str = "tight";

/// The kinds of light a light sum is tested with.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum LightKind {
    Directional,
    Point,
    /// A point light through the falloff code path (attenuation and a spot cone that
    /// both evaluate to exactly one).
    PointWithFalloff,
}

impl LightKind {
    pub const ALL: [LightKind; 3] = [
        LightKind::Directional,
        LightKind::Point,
        LightKind::PointWithFalloff,
    ];

    pub fn name(self) -> &'static str {
        match self {
            LightKind::Directional => "directional",
            LightKind::Point => "point",
            LightKind::PointWithFalloff => "point-falloff",
        }
    }

    /// A light straight above a pixel at the origin with the eye at (0, 0, 5): for
    /// every kind, L is exactly +z, so N·L = 1 and the term is the light's weight.
    fn light(self, intensity: f64) -> Light {
        let emitter = Emitter {
            intensity,
            ..Default::default()
        };
        match self {
            LightKind::Directional => Light::Directional {
                direction: [0.0, 0.0, -1.0],
                emitter,
            },
            LightKind::Point => Light::Point {
                position: [0.0, 0.0, 2.0],
                emitter,
                falloff: Falloff::default(),
            },
            LightKind::PointWithFalloff => Light::Point {
                position: [0.0, 0.0, 2.0],
                emitter,
                falloff: Falloff {
                    attenuation: Attenuation::OpenGl {
                        constant: 1.0,
                        linear: 0.0,
                        quadratic: 0.0,
                    },
                    spot: Some(Spot::OpenGl {
                        direction: [0.0, 0.0, -1.0],
                        cutoff_deg: 180.0,
                        exponent: 0.0,
                    }),
                    range: None,
                },
            },
        }
    }
}

/// The γ(n) term at its worst: one light of weight 1, then `n − 1` of weight u =
/// 2^-24. Each plain f32 addition 1 + u is a tie that rounds to even, back to 1, so
/// the plain sum loses (n − 1)·u, all of γ(n)·Σ|terms| but for the other terms'
/// share of the bound; a compensated sum loses nothing. Keep `n` within one light
/// chunk (512): each chunk's sum is added to the image on its own.
pub fn sum_ties(kind: LightKind, n: usize) -> (Scene, GBuffer) {
    let mut lights = vec![kind.light(1.0)];
    lights.extend((1..n).map(|_| kind.light(crate::tolerance::U)));
    let scene = Scene {
        material: Material {
            kd: Rgb::ONE,
            ks: Rgb::ZERO,
            ..Default::default()
        },
        ..plain_scene(lights, 1.0, SpecularModel::Phong)
    };
    let g = GBuffer::new(
        4,
        2,
        vec![[0.0, 0.0, 1.0]; 8],
        Some(vec![[0.0; 3]; 8]),
        Some(vec![[1.0; 3]; 8]),
    )
    .built();
    (scene, g)
}

/// The light-vector term at its worst: eye-relative coordinates just above 2^13,
/// where f32's ULP is 2^-10, and the eye placed so that the pixel's and the light's
/// eye-relative heights are both ties that round (to even) in opposite directions. L_v
/// is then one ULP off along N, (|l| + |p|)·u of the 2(|l| + |p|)·u the bound takes
/// (a ULP counts as 2u of the value there): N·L's error is about half its bound.
pub fn light_vector_ties() -> (Scene, GBuffer) {
    far_ties(103, 1.0, 0.0, 1.0)
}

/// [`light_vector_ties`]'s rounding with the light `height` ULPs above the surface
/// and `across` to the side, under kd and ks with shininess `f`.
fn far_ties(height: u32, across: f64, ks: f64, f: f64) -> (Scene, GBuffer) {
    let ulp = 2f64.powi(-10);
    // The eye straight above the pixels: the light's distance to it, (2^23 + 1/2)
    // ULPs, is a tie that rounds down to even (the light moves up half a ULP); the
    // pixels', (2^23 + height + 1/2) ULPs with `height` odd, rounds up (they move
    // down half a ULP).
    assert!(
        height % 2 == 1,
        "an odd height rounds the pixel the other way"
    );
    let eye_z = 2f64.powi(13) + (height as f64 + 0.5) * ulp;
    let lights = (0..2)
        .map(|k| Light::Point {
            position: [across + k as f64 * 0.25, 0.0, height as f64 * ulp],
            emitter: Emitter {
                intensity: 0.5,
                ..Default::default()
            },
            falloff: Falloff::default(),
        })
        .collect();
    let scene = Scene {
        eye: [0.0, 0.0, eye_z],
        material: Material {
            kd: Rgb::ONE,
            ks: Rgb::grey(ks),
            ..Default::default()
        },
        ..plain_scene(lights, f, SpecularModel::Phong)
    };
    // Pixels along x on exact f32 values: only the heights round. The last one, far
    // above the eye and facing away from every light (so it shades to exactly 0),
    // spreads the positions' bounds about the eye, which is then their anchor
    // (`kernel::pack::anchor`): the coordinates are eye-relative, as the ties need.
    let w = 9u32;
    let mut positions: Vec<[f32; 3]> = (0..w - 1).map(|i| [i as f32 * -0.125, 0.0, 0.0]).collect();
    positions.push([0.0, 0.0, 2.0 * eye_z as f32]);
    let g = GBuffer::new(
        w,
        1,
        vec![[0.0, 0.0, 1.0]; w as usize],
        Some(positions),
        Some(vec![[1.0; 3]; w as usize]),
    )
    .built();
    (scene, g)
}

/// The specular cosine's error from the same rounding: the light higher (L_z about
/// 0.7) so that R_E·L is large enough for s^4 to matter, diffuse off.
pub fn specular_ties() -> (Scene, GBuffer) {
    let (mut scene, g) = far_ties(1023, 0.5, 1.0, 4.0);
    scene.material.kd = Rgb::ZERO;
    (scene, g)
}

/// The reflection vector's term: N = E = +z up to the pixels' offsets and L at
/// R_E·L = 0.9 (close to 1, so every vector's length error reaches the cosine almost
/// in full, but not so close that the cosine's clamp at 1 hides it); specular only,
/// f = 1. Honest rounding is far from this term (each normalize is
/// allowed 14u and makes about 2u); a device that uses its allowance comes close
/// (`tests/suite.rs` runs such a shader).
pub fn reflection() -> (Scene, GBuffer) {
    let w = 8u32;
    let lights = vec![Light::Directional {
        direction: [-(1.0f64 - 0.81).sqrt(), 0.0, -0.9],
        emitter: Emitter::default(),
    }];
    let scene = Scene {
        material: Material {
            kd: Rgb::ZERO,
            ks: Rgb::ONE,
            ..Default::default()
        },
        ..plain_scene(lights, 1.0, SpecularModel::Phong)
    };
    let positions = (0..w).map(|i| [i as f32 * 0.01, 0.0, 0.0]).collect();
    let normals = (0..w).map(|i| [i as f32 * -0.001, 0.0, 1.0]).collect();
    let g = GBuffer::new(
        w,
        1,
        normals,
        Some(positions),
        Some(vec![[1.0; 3]; w as usize]),
    )
    .built();
    (scene, g)
}

/// A spot cone whose exponent makes the cone term dominate the bound, over geometry
/// whose light vectors round as in [`light_vector_ties`].
pub fn spot_ties(gltf: bool) -> (Scene, GBuffer) {
    let (mut scene, g) = light_vector_ties();
    let spot = if gltf {
        Spot::Gltf {
            direction: [-1.0, 0.0, -0.3],
            inner_deg: 1.0,
            outer_deg: 30.0,
        }
    } else {
        Spot::OpenGl {
            direction: [-1.0, 0.0, -0.3],
            cutoff_deg: 60.0,
            exponent: 64.0,
        }
    };
    for l in &mut scene.lights {
        if let Light::Point { falloff, .. } = l {
            falloff.spot = Some(spot);
        }
    }
    (scene, g)
}

pub(super) fn cases() -> Vec<Case> {
    vec![
        Case::new(FAMILY, "sum-ties-plain", Term::Sum, || {
            let (s, g) = sum_ties(LightKind::Directional, 500);
            Input {
                sums: Sums::Plain,
                ..Input::new(s, g)
            }
        }),
        Case::new(FAMILY, "light-vector-ties", Term::LightVector, || {
            let (s, g) = light_vector_ties();
            Input::new(s, g)
        }),
        Case::new(FAMILY, "specular-ties", Term::Specular, || {
            let (s, g) = specular_ties();
            Input::new(s, g)
        })
        .relying_on(&Op::POWER),
        Case::new(FAMILY, "reflection", Term::Specular, || {
            let (s, g) = reflection();
            Input::new(s, g)
        }),
        Case::new(FAMILY, "spot-cone-ties/opengl", Term::Falloff, || {
            let (s, g) = spot_ties(false);
            Input::new(s, g)
        })
        .relying_on(&Op::POWER),
        Case::new(FAMILY, "spot-cone-ties/gltf", Term::Falloff, || {
            let (s, g) = spot_ties(true);
            Input::new(s, g)
        }),
    ]
}
