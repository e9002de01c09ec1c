//! The contract's formula, written again from the README, independently of
//! `illum::cpu::reference`: what both backends are checked against to 1e-4. The
//! falloffs are written from their own texts: OpenGL 2.1 §2.14.1 for attenuation and
//! spot cones, and KHR_lights_punctual for glTF's range window and smooth cone (its
//! reference code: `lightAngleScale = 1 / max(0.001, cos(inner) − cos(outer))`,
//! `lightAngleOffset = −cos(outer) · lightAngleScale`, `t = saturate(cd · scale +
//! offset)`, weight t²).

use illum::scene::{AmbientModel, Attenuation, Falloff, Light, Scene, SpecularModel, Spot};
use illum::GBuffer;

type V = [f64; 3];

fn dot(a: V, b: V) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}
fn sub(a: V, b: V) -> V {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}
fn add(a: V, b: V) -> V {
    [a[0] + b[0], a[1] + b[1], a[2] + b[2]]
}
fn scale(a: V, s: f64) -> V {
    a.map(|c| c * s)
}
fn mul(a: V, b: V) -> V {
    [a[0] * b[0], a[1] * b[1], a[2] * b[2]]
}
fn unit(a: V, fallback: V) -> V {
    let l = dot(a, a).sqrt();
    if a.iter().all(|c| c.abs() < f32::MIN_POSITIVE as f64) {
        fallback
    } else {
        scale(a, 1.0 / l)
    }
}

/// att · spot · [d ≤ range] of a point light at `light_pos` seen from `p`.
fn falloff_weight(f: &Falloff, light_pos: V, p: V) -> f64 {
    let to_surface = sub(p, light_pos);
    let d = dot(to_surface, to_surface).sqrt();
    if f.range.is_some_and(|r| d > r) {
        return 0.0;
    }
    // illum clamps the distance at 1e-6 so a pixel at the light stays finite.
    let dc = d.max(1e-6);
    let att = match f.attenuation {
        Attenuation::None => 1.0,
        Attenuation::OpenGl {
            constant,
            linear,
            quadratic,
        } => 1.0 / (constant + linear * dc + quadratic * dc * dc),
        Attenuation::Gltf { range } => {
            let window = range.map_or(1.0, |r| (1.0 - (dc / r).powi(4)).clamp(0.0, 1.0));
            window / (dc * dc)
        }
    };
    let dir_to_surface = unit(to_surface, [0.0; 3]);
    let spot = match f.spot {
        None => 1.0,
        Some(Spot::OpenGl {
            direction,
            cutoff_deg,
            exponent,
        }) => {
            if cutoff_deg == 180.0 {
                1.0
            } else {
                let cd = dot(unit(direction, [0.0; 3]), dir_to_surface);
                if cd < cutoff_deg.to_radians().cos() {
                    0.0
                } else if exponent == 0.0 {
                    1.0
                } else {
                    cd.max(0.0).powf(exponent)
                }
            }
        }
        Some(Spot::Gltf {
            direction,
            inner_deg,
            outer_deg,
        }) => {
            let cos_outer = outer_deg.to_radians().cos();
            let light_angle_scale = 1.0 / (inner_deg.to_radians().cos() - cos_outer).max(0.001);
            let light_angle_offset = -cos_outer * light_angle_scale;
            let cd = dot(unit(direction, [0.0; 3]), dir_to_surface);
            let t = (cd * light_angle_scale + light_angle_offset).clamp(0.0, 1.0);
            t * t
        }
    };
    att * spot
}

/// C for every pixel; background and invalid pixels (zero or non-finite normal,
/// non-finite position) are 0.
pub fn shade(scene: &Scene, g: &GBuffer) -> Vec<V> {
    let m = &scene.material;
    (0..g.pixel_count())
        .map(|i| {
            let nf = g.normals()[i];
            let pf = g.positions().map(|p| p[i]).unwrap_or([0.0; 3]);
            if nf.iter().all(|&c| c == 0.0) || !nf.iter().chain(pf.iter()).all(|c| c.is_finite()) {
                return [0.0; 3];
            }
            let n = unit(nf.map(|c| c as f64), [0.0; 3]);
            let p = pf.map(|c| c as f64);
            let c_obj = g
                .albedo()
                .map(|a| a[i].map(|c| c as f64))
                .unwrap_or([1.0; 3]);
            let e = unit(sub(scene.eye, p), n);
            let k_amb = match scene.ambient_model {
                AmbientModel::Diffuse => m.kd.0,
                AmbientModel::Opengl => m.ka.0,
            };
            let mut a_total = scene.ambient.0;
            let mut diffuse = [0.0; 3];
            let mut specular = [0.0; 3];
            for light in &scene.lights {
                let em = light.emitter();
                let w = match light {
                    Light::Point {
                        position, falloff, ..
                    } => falloff_weight(falloff, *position, p),
                    Light::Directional { .. } => 1.0,
                };
                a_total = add(a_total, scale(em.ambient.0, w));
                let l = match light {
                    Light::Point { position, .. } => unit(sub(*position, p), n),
                    Light::Directional { direction, .. } => scale(unit(*direction, [0.0; 3]), -1.0),
                };
                let ndl = dot(n, l);
                if ndl <= 0.0 {
                    continue;
                }
                let id = em.diffuse.map(|c| c.0).unwrap_or([em.intensity; 3]);
                let is = em.specular.map(|c| c.0).unwrap_or([em.intensity; 3]);
                let d_i = if scene.diffuse_light_color {
                    em.color.0
                } else {
                    [1.0; 3]
                };
                diffuse = add(diffuse, scale(mul(id, d_i), w * ndl));
                let s = match scene.specular_model {
                    SpecularModel::Phong => {
                        let r = sub(scale(n, 2.0 * dot(e, n)), e);
                        dot(r, l)
                    }
                    SpecularModel::PhongLight => {
                        let r = sub(scale(n, 2.0 * ndl), l);
                        dot(r, e)
                    }
                    SpecularModel::Blinn => dot(n, unit(add(e, l), n)),
                }
                .max(0.0);
                let pow = if m.shininess == 0.0 {
                    1.0
                } else {
                    s.powf(m.shininess)
                };
                specular = add(specular, scale(mul(is, em.color.0), w * pow));
            }
            add(
                add(m.emission.0, mul(mul(k_amb, c_obj), a_total)),
                add(mul(mul(m.kd.0, c_obj), diffuse), mul(m.ks.0, specular)),
            )
        })
        .collect()
}

/// max |image − formula| / max(1, |formula|) over all channels: falloffs make
/// values range over decades.
pub fn max_rel_diff(image: &[[f32; 3]], formula: &[V]) -> f64 {
    image
        .iter()
        .zip(formula)
        .flat_map(|(a, b)| (0..3).map(move |k| (a[k] as f64 - b[k]).abs() / b[k].abs().max(1.0)))
        .fold(0.0, f64::max)
}

/// max |image − formula| over all channels.
pub fn max_abs_diff(image: &[[f32; 3]], formula: &[V]) -> f64 {
    image
        .iter()
        .zip(formula)
        .flat_map(|(a, b)| (0..3).map(move |k| (a[k] as f64 - b[k]).abs()))
        .fold(0.0, f64::max)
}
