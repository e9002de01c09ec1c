//! Host-side preparation of what the shader reads: classified normals, eye-relative
//! positions (subtracted in f64, so geometry far from the origin keeps its precision
//! near the viewer), albedo, lights and push constants.

use glam::DVec3;

use super::layout::{GpuLight, GpuParams};
use crate::gbuffer::{GBuffer, PixelClass};
use crate::plan::{ambient_coefficient, light_weights, Plan};
use crate::scene::{Light, Rgb, Scene};

fn put(dst: &mut [f32], i: usize, v: [f32; 3]) {
    dst[3 * i..3 * i + 3].copy_from_slice(&v);
}

/// Normals, with every pixel that is not a surface written as (0, 0, 0): the shader's
/// background marker. This is where the host's classification reaches the GPU.
pub fn fill_normals(dst: &mut [f32], g: &GBuffer) {
    for (i, n) in g.normals().iter().enumerate() {
        let v = if g.classify(i) == PixelClass::Surface {
            *n
        } else {
            [0.0; 3]
        };
        put(dst, i, v);
    }
}

/// Positions relative to the eye, subtracted in f64 and rounded once.
pub fn fill_positions(dst: &mut [f32], g: &GBuffer, eye: [f64; 3]) {
    let eye = DVec3::from_array(eye);
    if let Some(ps) = g.positions() {
        for (i, p) in ps.iter().enumerate() {
            let v = if g.classify(i) == PixelClass::Surface {
                let rel = DVec3::new(p[0] as f64, p[1] as f64, p[2] as f64) - eye;
                rel.as_vec3().to_array()
            } else {
                [0.0; 3]
            };
            put(dst, i, v);
        }
    }
}

/// Albedo; non-surface pixels get 0 so no NaN is ever read.
pub fn fill_albedo(dst: &mut [f32], g: &GBuffer) {
    if let Some(a) = g.albedo() {
        for (i, c) in a.iter().enumerate() {
            let v = if g.classify(i) == PixelClass::Surface {
                *c
            } else {
                [0.0; 3]
            };
            put(dst, i, v);
        }
    }
}

fn rgb4(c: Rgb) -> [f32; 4] {
    [c.0[0] as f32, c.0[1] as f32, c.0[2] as f32, 0.0]
}

/// Powers of two the diffuse and specular light weights are divided by (and kd, ks
/// multiplied by) before upload, so the largest weight is about 1. Exact, and it keeps
/// sums of many intensities near f32's limit from overflowing when the result itself
/// is finite, and subnormal intensities from being flushed to zero.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Prescale {
    pub diffuse: f64,
    pub specular: f64,
}

impl Prescale {
    pub fn of(scene: &Scene, plan: &Plan) -> Prescale {
        let (mut d, mut s) = (0.0f64, 0.0f64);
        for &i in &plan.lights {
            let (dw, sw) = light_weights(scene, &scene.lights[i]);
            d = dw.0.iter().fold(d, |m, c| m.max(c.abs()));
            s = sw.0.iter().fold(s, |m, c| m.max(c.abs()));
        }
        let pow2 = |m: f64| {
            if m > 0.0 && m.is_finite() {
                2f64.powi(m.log2().round() as i32)
            } else {
                1.0
            }
        };
        Prescale {
            diffuse: pow2(d),
            specular: pow2(s),
        }
    }
}

/// The plan's lights, weights combined in f64, prescaled and rounded once.
pub fn lights(scene: &Scene, plan: &Plan, scale: Prescale) -> Vec<GpuLight> {
    let eye = DVec3::from_array(scene.eye);
    plan.lights
        .iter()
        .map(|&i| {
            let light = &scene.lights[i];
            let (diffuse, specular) = light_weights(scene, light);
            let position = match light {
                Light::Point { position, .. } => {
                    let rel = (DVec3::from_array(*position) - eye).as_vec3();
                    [rel.x, rel.y, rel.z, 1.0]
                }
                Light::Directional { direction, .. } => {
                    let to_light = (-DVec3::from_array(*direction).normalize()).as_vec3();
                    [to_light.x, to_light.y, to_light.z, 0.0]
                }
            };
            GpuLight {
                position,
                diffuse: rgb4(diffuse.scale(1.0 / scale.diffuse)),
                specular: rgb4(specular.scale(1.0 / scale.specular)),
            }
        })
        .collect()
}

/// Push constants, without the per-pass counts.
pub fn params(scene: &Scene, scale: Prescale) -> GpuParams {
    let m = &scene.material;
    GpuParams {
        ambient: rgb4(ambient_coefficient(scene)),
        kd: rgb4(m.kd.scale(scale.diffuse)),
        ks: rgb4(m.ks.scale(scale.specular)),
        emission: rgb4(m.emission),
        shininess: m.shininess as f32,
        ..Default::default()
    }
}
