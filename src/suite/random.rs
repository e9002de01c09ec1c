//! Seeded random scenes and G-buffers that exercise every option: the suite's cases
//! and the tests draw from the same generators, so a seed means one scene everywhere.

use super::Built;
use crate::scene::{
    AmbientModel, Attenuation, Emitter, Falloff, Light, Material, Rgb, Scene, SpecularModel, Spot,
};
use crate::GBuffer;

/// SplitMix64: small, seedable, good enough for test inputs.
pub struct Rng(u64);

impl Rng {
    pub fn new(seed: u64) -> Rng {
        Rng(seed ^ 0x9E37_79B9_7F4A_7C15)
    }
    pub fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }
    /// Uniform in [0, 1).
    pub fn unit(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 / (1u64 << 53) as f64
    }
    pub fn range(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * self.unit()
    }
    pub fn chance(&mut self, p: f64) -> bool {
        self.unit() < p
    }
    pub fn below(&mut self, n: usize) -> usize {
        (self.next_u64() % n as u64) as usize
    }
    pub fn rgb(&mut self, lo: f64, hi: f64) -> Rgb {
        if self.chance(0.3) {
            Rgb::grey(self.range(lo, hi))
        } else {
            Rgb([self.range(lo, hi), self.range(lo, hi), self.range(lo, hi)])
        }
    }
    pub fn direction(&mut self) -> [f64; 3] {
        loop {
            let v = [
                self.range(-1.0, 1.0),
                self.range(-1.0, 1.0),
                self.range(-1.0, 1.0),
            ];
            let l2: f64 = v.iter().map(|c| c * c).sum();
            if l2 > 0.01 && l2 <= 1.0 {
                let l = l2.sqrt();
                return v.map(|c| c / l);
            }
        }
    }
}

/// Options a random scene is drawn with; `None` means "random".
#[derive(Clone, Copy, Default)]
pub struct SceneChoice {
    pub specular: Option<SpecularModel>,
    pub ambient: Option<AmbientModel>,
    pub diffuse_light_color: Option<bool>,
    pub lights: Option<usize>,
    /// Give point lights random attenuation, spot cones and ranges.
    pub falloff: bool,
}

/// A random attenuation / spot / range, each of every model.
pub fn falloff(rng: &mut Rng, position: [f64; 3]) -> Falloff {
    let attenuation = match rng.below(3) {
        0 => Attenuation::None,
        1 => Attenuation::OpenGl {
            constant: rng.range(0.5, 1.5),
            linear: rng.range(0.0, 0.5),
            quadratic: rng.range(0.0, 0.3),
        },
        _ => Attenuation::Gltf {
            range: rng.chance(0.6).then(|| rng.range(2.0, 8.0)),
        },
    };
    // Spots aim roughly at the G-buffer's box around the origin.
    let aim = [
        -position[0] + rng.range(-1.0, 1.0),
        -position[1] + rng.range(-1.0, 1.0),
        -position[2] + rng.range(-0.5, 0.5),
    ];
    let spot = match rng.below(3) {
        0 => None,
        1 => Some(Spot::OpenGl {
            direction: aim,
            cutoff_deg: if rng.chance(0.2) {
                180.0
            } else {
                rng.range(10.0, 90.0)
            },
            exponent: if rng.chance(0.2) {
                0.0
            } else {
                rng.range(0.5, 20.0)
            },
        }),
        _ => {
            let inner = rng.range(0.0, 30.0);
            Some(Spot::Gltf {
                direction: aim,
                inner_deg: inner,
                outer_deg: rng.range(inner + 1.0, 70.0),
            })
        }
    };
    Falloff {
        attenuation,
        spot,
        range: rng.chance(0.3).then(|| rng.range(2.0, 8.0)),
    }
}

/// A scene with values ≲ 1 (so the 1e-4 absolute check is meaningful).
pub fn scene(rng: &mut Rng, choice: SceneChoice) -> Scene {
    let specular_model = choice.specular.unwrap_or(
        [
            SpecularModel::Phong,
            SpecularModel::PhongLight,
            SpecularModel::Blinn,
        ][rng.below(3)],
    );
    let ambient_model = choice
        .ambient
        .unwrap_or([AmbientModel::Diffuse, AmbientModel::Opengl][rng.below(2)]);
    let n = choice.lights.unwrap_or(1 + rng.below(6));
    let lights = (0..n)
        .map(|_| {
            let emitter = Emitter {
                color: rng.rgb(0.2, 1.0),
                intensity: rng.range(0.05, 0.3),
                diffuse: rng.chance(0.4).then(|| rng.rgb(0.0, 0.3)),
                specular: rng.chance(0.4).then(|| rng.rgb(0.0, 0.3)),
                ambient: if rng.chance(0.5) {
                    rng.rgb(0.0, 0.05)
                } else {
                    Rgb::ZERO
                },
            };
            if rng.chance(0.5) {
                let position = [
                    rng.range(-3.0, 3.0),
                    rng.range(-3.0, 3.0),
                    rng.range(1.0, 4.0),
                ];
                let falloff = if choice.falloff {
                    falloff(rng, position)
                } else {
                    Falloff::default()
                };
                Light::Point {
                    position,
                    emitter,
                    falloff,
                }
            } else {
                Light::Directional {
                    direction: rng.direction(),
                    emitter,
                }
            }
        })
        .collect();
    Scene {
        eye: [
            rng.range(-1.0, 1.0),
            rng.range(-1.0, 1.0),
            rng.range(3.0, 6.0),
        ],
        ambient: rng.rgb(0.0, 0.1),
        ambient_model,
        specular_model,
        diffuse_light_color: choice.diffuse_light_color.unwrap_or(rng.chance(0.5)),
        material: Material {
            kd: rng.rgb(0.2, 0.9),
            ks: rng.rgb(0.0, 0.6),
            ka: rng.rgb(0.0, 0.5),
            emission: if rng.chance(0.4) {
                rng.rgb(0.0, 0.1)
            } else {
                Rgb::ZERO
            },
            shininess: [0.0, 1.0, 7.5, 32.0, 100.0][rng.below(5)],
        },
        lights,
    }
}

/// A G-buffer of surfaces in a box in front of the eye, with some background,
/// invalid and non-unit-normal pixels.
pub fn gbuffer(rng: &mut Rng, width: u32, height: u32) -> GBuffer {
    let count = (width * height) as usize;
    let mut normals = Vec::with_capacity(count);
    let mut positions = Vec::with_capacity(count);
    let mut albedo = Vec::with_capacity(count);
    for _ in 0..count {
        let d = rng.direction();
        // Surfaces mostly face the viewer (+z), like a real G-buffer.
        let mut n = [d[0], d[1], d[2].abs() + 0.2];
        if rng.chance(0.1) {
            let s = rng.range(0.5, 2.0);
            n = n.map(|c| c * s); // non-unit, normalised before use
        }
        let mut normal = n.map(|c| c as f32);
        if rng.chance(0.05) {
            normal = [0.0; 3]; // background
        } else if rng.chance(0.02) {
            normal = [f32::NAN, 0.0, 1.0]; // invalid
        }
        normals.push(normal);
        positions.push([
            rng.range(-2.0, 2.0) as f32,
            rng.range(-2.0, 2.0) as f32,
            rng.range(-1.0, 0.5) as f32,
        ]);
        albedo.push([
            rng.range(0.0, 1.0) as f32,
            rng.range(0.0, 1.0) as f32,
            rng.range(0.0, 1.0) as f32,
        ]);
    }
    GBuffer::new(width, height, normals, Some(positions), Some(albedo)).built()
}
