//! The definition the GPU is held to: the model in f64, written as the formula reads.
//!
//! ```text
//! C = ke + K_amb ⊙ c_obj ⊙ (a + Σ_i a_i)
//!       + kd ⊙ c_obj ⊙ Σ_i δ_i (N·L_i) Id_i ⊙ d_i
//!       + ks ⊙ Σ_i δ_i s_i^f Is_i ⊙ c_i,          δ_i = [N·L_i > 0], 0^0 = 1
//! ```
//!
//! It evaluates the whole scene, never a [`crate::plan::Plan`]: comparing a planned
//! backend with it is what shows that leaving work out changed nothing. Alongside each
//! value it computes the error an f32 evaluator may make there ([`crate::tolerance`]).

use glam::DVec3;

use crate::gbuffer::{GBuffer, PixelClass};
use crate::scene::{
    Attenuation, Falloff, Light, Rgb, Scene, SpecularModel, Spot, MIN_ATTENUATION_DENOMINATOR,
    MIN_LIGHT_DISTANCE,
};
use crate::tolerance::{self as tol, U};

/// Reference radiance with its per-channel error bound for an f32 evaluator.
#[derive(Clone, Debug)]
pub struct Reference {
    pub width: u32,
    pub height: u32,
    pub value: Vec<[f64; 3]>,
    pub bound: Vec<[f64; 3]>,
}

impl Reference {
    /// The values rounded to f32: the image an f32 backend should approach.
    pub fn to_image(&self) -> crate::Image {
        crate::Image {
            width: self.width,
            height: self.height,
            pixels: self.value.iter().map(|v| v.map(|c| c as f32)).collect(),
        }
    }
}

fn v3(c: [f32; 3]) -> DVec3 {
    DVec3::new(c[0] as f64, c[1] as f64, c[2] as f64)
}

fn rgb(c: Rgb) -> DVec3 {
    DVec3::from_array(c.0)
}

/// normalize(v), or `fallback` when v is shorter than the smallest normal f32
/// (the shader's convention for a pixel at a light or at the eye).
fn unit_or(v: DVec3, fallback: DVec3) -> DVec3 {
    if v.abs().max_element() < f32::MIN_POSITIVE as f64 {
        fallback
    } else {
        v / v.length()
    }
}

/// att · spot · [d ≤ range] at distance `d` from the light, with `cd` = −L·ŝ.
pub fn falloff_weight(f: &Falloff, d: f64, cd: f64) -> f64 {
    if f.is_none() {
        return 1.0;
    }
    let d = d.max(MIN_LIGHT_DISTANCE);
    if f.range.is_some_and(|r| d > r) {
        return 0.0;
    }
    let att = match f.attenuation {
        Attenuation::None => 1.0,
        Attenuation::OpenGl {
            constant,
            linear,
            quadratic,
        } => 1.0 / (constant + linear * d + quadratic * d * d).max(MIN_ATTENUATION_DENOMINATOR),
        Attenuation::Gltf { range: None } => 1.0 / (d * d),
        Attenuation::Gltf { range: Some(r) } => (1.0 - (d / r).powi(4)).clamp(0.0, 1.0) / (d * d),
    };
    let spot = match f.spot {
        None => 1.0,
        Some(Spot::OpenGl {
            cutoff_deg,
            exponent,
            ..
        }) => {
            if cutoff_deg == 180.0 {
                1.0
            } else if cd < cutoff_deg.to_radians().cos() {
                0.0
            } else if exponent == 0.0 {
                1.0
            } else {
                // The exact cosine is at most 1; a rounded one above it must not
                // turn a huge exponent into +Inf (in the value or in the bound's
                // spread at cd + its error).
                cd.clamp(0.0, 1.0).powf(exponent)
            }
        }
        Some(spot @ Spot::Gltf { .. }) => {
            let (scale, offset) = spot.gltf_terms().unwrap_or((0.0, 0.0));
            let t = (cd * scale + offset).clamp(0.0, 1.0);
            t * t
        }
    };
    att * spot
}

fn spot_direction(f: &Falloff) -> Option<DVec3> {
    match f.spot {
        Some(Spot::OpenGl { direction, .. }) | Some(Spot::Gltf { direction, .. }) => {
            Some(DVec3::from_array(direction).normalize())
        }
        None => None,
    }
}

/// Everything about one light that does not depend on the pixel.
struct LightTerms {
    light: Light,
    diffuse: DVec3,
    specular: DVec3,
    ambient: DVec3,
    falloff: Falloff,
    spot_direction: Option<DVec3>,
}

/// Shades every pixel of `gbuffer` in f64. Positions must be present when the scene
/// has point lights or a specular term, albedo when it has a diffuse or ambient term
/// (see [`crate::Plan::check`]).
pub fn shade(scene: &Scene, gbuffer: &GBuffer) -> Reference {
    shade_inner(scene, gbuffer, None)
}

/// As [`shade`], for an evaluator whose eye-relative position at pixel i differs from
/// the G-buffer's by at most `position_error[i]` times its length (instead of the one
/// rounding, u, of an upload): positions reconstructed from depth
/// ([`tol::depth_reconstruction`]), the record path's, whose anchor is the eye.
pub fn shade_with_position_error(
    scene: &Scene,
    gbuffer: &GBuffer,
    position_error: &[f64],
) -> Reference {
    shade_inner(scene, gbuffer, Some(position_error))
}

fn shade_inner(scene: &Scene, gbuffer: &GBuffer, position_error: Option<&[f64]>) -> Reference {
    // What an f32 evaluator's positions are relative to: the host path's anchor, or
    // the eye for positions reconstructed from depth (the record path).
    let anchor = match position_error {
        None => crate::kernel::pack::anchor(scene, gbuffer),
        Some(_) => DVec3::from_array(scene.eye),
    };
    let lights: Vec<LightTerms> = scene
        .lights
        .iter()
        .map(|l| {
            let (diffuse, specular) = scene.light_weights(l);
            let falloff = match l {
                Light::Point { falloff, .. } => *falloff,
                Light::Directional { .. } => Falloff::default(),
            };
            LightTerms {
                light: l.clone(),
                diffuse: rgb(diffuse),
                specular: rgb(specular),
                ambient: rgb(l.emitter().ambient),
                falloff,
                spot_direction: spot_direction(&falloff),
            }
        })
        .collect();
    let count = gbuffer.pixel_count();
    let mut value = vec![[0.0; 3]; count];
    let mut bound = vec![[0.0; 3]; count];
    let threads = std::thread::available_parallelism().map_or(1, |n| n.get());
    let chunk = count.div_ceil(threads).max(1);
    std::thread::scope(|s| {
        let mut tasks = Vec::new();
        for (k, (vs, bs)) in value
            .chunks_mut(chunk)
            .zip(bound.chunks_mut(chunk))
            .enumerate()
        {
            let lights = &lights;
            tasks.push(crate::threads::spawn(s, move || {
                for (j, (v, b)) in vs.iter_mut().zip(bs.iter_mut()).enumerate() {
                    let i = k * chunk + j;
                    if gbuffer.classify(i) == PixelClass::Surface {
                        let rho_p = position_error.and_then(|e| e.get(i).copied());
                        let (c, e) = shade_pixel(scene, lights, gbuffer, i, anchor, rho_p);
                        *v = c.to_array();
                        *b = e.to_array();
                    }
                }
            }));
        }
        crate::threads::join_all(tasks);
    });
    Reference {
        width: gbuffer.width(),
        height: gbuffer.height(),
        value,
        bound,
    }
}

/// Falloff: w and a bound on its error, from the spread of w over the distance's
/// and the cone cosine's error intervals.
fn falloff_with_bound(
    lt: &LightTerms,
    to_light: DVec3,
    l: DVec3,
    rho: f64,
    eps_l: f64,
) -> (f64, f64) {
    if lt.falloff.is_none() {
        return (1.0, 0.0);
    }
    let d = to_light.length();
    let cd = lt.spot_direction.map_or(1.0, |s| s.dot(-l));
    let dd = d * (rho + 4.0 * U);
    let dcd = tol::dot_unit(tol::normalized(U), eps_l);
    let w = falloff_weight(&lt.falloff, d, cd);
    let mut spread = 0.0f64;
    for (a, b) in [(d - dd, cd), (d + dd, cd), (d, cd - dcd), (d, cd + dcd)] {
        spread = spread.max((falloff_weight(&lt.falloff, a, b) - w).abs());
    }
    // pow's own error for an OpenGL spot exponent, and 12 roundings.
    let pow_err = match lt.falloff.spot {
        Some(Spot::OpenGl { exponent, .. }) => tol::power(cd.max(0.0), dcd, exponent),
        _ => 0.0,
    };
    (w, spread + w * (12.0 * U + pow_err))
}

/// One pixel's unit vectors with their error bounds, for one light.
struct Vectors {
    n: DVec3,
    e: DVec3,
    l: DVec3,
    r_eye: DVec3,
    eps_n: f64,
    eps_e: f64,
    eps_l: f64,
    eps_r_eye: f64,
    n_dot_l: f64,
}

/// Error of a reflection R = 2(N·X)N − X computed as `2.0 * dot(X, N) * N - X` from unit
/// vectors N (error `eps_n`) and X (error `eps_x`), both outputs of normalize (length within
/// 14u of 1). With H(v)x = 2(v·x)v − x and X̃ = X + δX, Ñ = N + δN, c̃ = Ñ·X̃ + δc:
/// R̃ − R = H(Ñ)δX + (H(Ñ) − H(N))X + 2δc·Ñ + (the product's and the subtraction's roundings).
/// H(Ñ) is a reflection scaled by 2|Ñ|² − 1 along Ñ, so |H(Ñ)δX| ≤ (1 + 4ε_N + 2ε_N²)·ε_X:
/// X's error is reflected, not doubled. |(H(Ñ) − H(N))X| = 2|(N·X)δN + (δN·X)N + (δN·X)δN|
/// ≤ 4ε_N + 2ε_N², |2δc| ≤ 2γ(3)(1 + 14u)², the product 2u and the subtraction u·|R̃| ≤
/// u·(1 + ε_X + 65u). In all (1 + 4ε_N + u)·ε_X + 4ε_N + 9u plus terms in u² (below
/// 10⁴u², a thousandth of u): ε_N ≤ 14u, and ε_X up to 2 multiplies only 4ε_N + u, which
/// the ε_X·(4ε_N + 2u) term keeps explicitly, since it is far from negligible when X is
/// known only roughly (far geometry).
fn reflection_err(eps_n: f64, eps_x: f64) -> f64 {
    tol::cap(eps_x * (1.0 + 4.0 * eps_n + 2.0 * U) + 4.0 * eps_n + 12.0 * U)
}

/// Error of R̃·Ỹ for a reflection R̃ (error `eps_r`, so of length up to 1 + ε_R: it is not
/// normalized) and a normalize output Ỹ (error `eps_y`, length within 14u of 1):
/// (R̃ − R)·Ỹ + R·(Ỹ − Y) ≤ ε_R(1 + 14u) + ε_Y, and the dot's rounding γ(3)·|R̃||Ỹ| ≤
/// 3u(1 + ε_R)(1 + 14u) + O(u²): ε_R(1 + 18u) + ε_Y + 4u. `tol::dot_unit` takes both lengths
/// as 1 within 14u; the ε_R·17u is its cross term when ε_R is large. Capped at 2 as every
/// vector error is: a reflection of a unit vector about a unit vector is a unit vector.
fn reflection_dot_err(eps_r: f64, eps_y: f64) -> f64 {
    tol::dot_unit(tol::cap(eps_r * (1.0 + 18.0 * U)), eps_y)
}

/// The specular cosine of `model` (before clamping at 0) and a bound on its error.
fn specular_cosine(model: SpecularModel, v: &Vectors) -> (f64, f64) {
    match model {
        SpecularModel::Phong => (v.r_eye.dot(v.l), reflection_dot_err(v.eps_r_eye, v.eps_l)),
        SpecularModel::PhongLight => {
            let r_light = 2.0 * v.n_dot_l * v.n - v.l;
            let eps_r = reflection_err(v.eps_n, v.eps_l);
            (r_light.dot(v.e), reflection_dot_err(eps_r, v.eps_e))
        }
        SpecularModel::Blinn => {
            let hv = v.e + v.l;
            let h = unit_or(hv, v.n);
            let hl = hv.length();
            // Ẽ + L̃ is off E + L by at most ε_E + ε_L plus its rounding, u·|Ẽ + L̃|: a
            // relative ρ ≤ (ε_E + ε_L)(1 + u)/|E + L| + u. The unit vectors of two vectors a
            // relative ρ < 1 apart are at most √2·ρ apart (about ρ for small ρ), and
            // 2(ε_E + ε_L)/|E + L| exceeds √2·ρ since ε_E + ε_L ≥ 28u and |E + L| ≤ 2; for
            // ρ ≥ 1 it is at least 2 − 4u, capped at 2 with normalize's 14u. So the
            // rounding's u needs no term of its own.
            let eps_h = if hl > 0.0 {
                tol::normalized(2.0 * (v.eps_e + v.eps_l) / hl)
            } else {
                2.0
            };
            (v.n.dot(h), tol::dot_unit(v.eps_n, eps_h))
        }
    }
}

/// Pixel `i`'s ke, K_amb, kd, ks and shininess: its layers where the G-buffer has
/// them, the scene's material elsewhere.
fn material_at(scene: &Scene, g: &GBuffer, i: usize) -> ([DVec3; 4], f64) {
    let m = &scene.material;
    let layers = g.materials();
    let layer = |l: &Option<Vec<[f32; 3]>>, scene_value: Rgb| {
        l.as_ref().map_or(rgb(scene_value), |v| v3(v[i]))
    };
    let kd = layer(&layers.kd, m.kd);
    let ks = layer(&layers.ks, m.ks);
    let ke = layer(&layers.emission, m.emission);
    let k_amb = match scene.ambient_model {
        crate::scene::AmbientModel::Diffuse => kd,
        crate::scene::AmbientModel::Opengl => layer(&layers.ka, scene.ambient_material()),
    };
    let f = layers
        .shininess
        .as_ref()
        .map_or(m.shininess, |v| v[i] as f64);
    ([ke, k_amb, kd, ks], f)
}

/// One pixel: (radiance, bound on an f32 evaluator's error), for an evaluator whose
/// positions are relative to `anchor`.
fn shade_pixel(
    scene: &Scene,
    lights: &[LightTerms],
    g: &GBuffer,
    i: usize,
    anchor: DVec3,
    rho_p: Option<f64>,
) -> (DVec3, DVec3) {
    let ([ke, k_amb, kd, ks], f) = material_at(scene, g, i);
    let eye = DVec3::from_array(scene.eye);
    let n = v3(g.normals()[i]).normalize();
    // Without positions only directional lights and no specular term are possible, so
    // E is never used; the normal stands in.
    let p = g.positions().map(|ps| v3(ps[i]));
    let to_eye = p.map_or(n, |p| eye - p);
    let e = unit_or(to_eye, n);
    let p_rel_len = p.map_or(0.0, |p| (p - anchor).length());

    let eps_n = tol::normalized(0.0);
    let eps_e = tol::normalized(match rho_p {
        Some(r) => r,
        None => tol::eye_vector((eye - anchor).length(), p_rel_len, to_eye.length()),
    });
    let r_eye = 2.0 * e.dot(n) * n - e;
    let eps_r_eye = reflection_err(eps_n, eps_e);

    let mut ambient_sum = rgb(scene.ambient);
    let mut ambient_err = DVec3::ZERO;
    let mut diffuse_sum = DVec3::ZERO;
    let mut diffuse_err = DVec3::ZERO;
    let mut diffuse_mag = DVec3::ZERO;
    let mut specular_sum = DVec3::ZERO;
    let mut specular_err = DVec3::ZERO;
    let mut specular_mag = DVec3::ZERO;

    for lt in lights {
        let (to_light, rho) = match &lt.light {
            Light::Point { position, .. } => {
                let lp = DVec3::from_array(*position);
                let pp = p.unwrap_or(eye);
                let lv = lp - pp;
                (
                    lv,
                    match rho_p {
                        None => {
                            tol::point_light_vector((lp - anchor).length(), p_rel_len, lv.length())
                        }
                        Some(r) => tol::point_light_vector_with(
                            (lp - anchor).length(),
                            p_rel_len,
                            lv.length(),
                            r * p_rel_len,
                        ),
                    },
                )
            }
            Light::Directional { direction, .. } => (-DVec3::from_array(*direction), U),
        };
        let l = unit_or(to_light, n);
        let eps_l = tol::normalized(rho);
        let (w, w_err) = falloff_with_bound(lt, to_light, l, rho, eps_l);
        ambient_sum += w * lt.ambient;
        ambient_err += lt.ambient.abs() * (w * 2.0 * U + w_err);
        let n_dot_l = n.dot(l);
        let d_ndl = tol::dot_unit(eps_n, eps_l);
        let lit = n_dot_l > 0.0;
        let ambiguous = n_dot_l.abs() <= d_ndl;

        // Diffuse.
        let dw = lt.diffuse * w;
        let dw_err = lt.diffuse.abs() * w_err;
        if lit {
            diffuse_sum += n_dot_l * dw;
            diffuse_mag += (n_dot_l * dw).abs();
        }
        if ambiguous {
            diffuse_err += (dw.abs() + dw_err) * (n_dot_l.abs() + d_ndl);
        } else if lit {
            diffuse_err += dw.abs() * (d_ndl + n_dot_l * 2.0 * U) + dw_err * (n_dot_l + d_ndl);
        }

        // Specular.
        let v = Vectors {
            n,
            e,
            l,
            r_eye,
            eps_n,
            eps_e,
            eps_l,
            eps_r_eye,
            n_dot_l,
        };
        let (s, ds) = specular_cosine(scene.specular_model, &v);
        let s = s.max(0.0);
        let power = if f == 0.0 {
            1.0
        } else if s <= 0.0 {
            0.0
        } else {
            s.powf(f)
        };
        let power_err = tol::power(s, ds, f);
        let sw = lt.specular * w;
        let sw_err = lt.specular.abs() * w_err;
        if lit {
            specular_sum += power * sw;
            specular_mag += (power * sw).abs();
        }
        if ambiguous {
            let highest = if f == 0.0 {
                1.0
            } else {
                (s + ds).min(1.0 + ds).powf(f)
            };
            specular_err += (sw.abs() + sw_err) * (highest + power_err);
        } else if lit {
            specular_err += sw.abs() * (power_err + power * 2.0 * U) + sw_err * (power + power_err);
        }
    }

    let sums = Sums {
        ambient: ambient_sum,
        ambient_err,
        diffuse: diffuse_sum,
        diffuse_err,
        diffuse_mag,
        specular: specular_sum,
        specular_err,
        specular_mag,
    };
    let c_obj = g.albedo().map_or(DVec3::ONE, |a| v3(a[i]));
    combine(&sums, [ke, k_amb, kd, ks, c_obj], lights.len())
}

/// A pixel's light sums, with bounds on their errors and the sums of magnitudes.
struct Sums {
    ambient: DVec3,
    ambient_err: DVec3,
    diffuse: DVec3,
    diffuse_err: DVec3,
    diffuse_mag: DVec3,
    specular: DVec3,
    specular_err: DVec3,
    specular_mag: DVec3,
}

/// The radiance from the sums and the material (ke, K_amb, kd, ks, c_obj), and the
/// bound on an f32 evaluator's error of it.
fn combine(sums: &Sums, [ke, k_amb, kd, ks, c_obj]: [DVec3; 5], lights: usize) -> (DVec3, DVec3) {
    let ambient = k_amb * sums.ambient;

    let constant = ke + ambient * c_obj;
    let diffuse = kd * c_obj * sums.diffuse;
    let specular = ks * sums.specular;
    let radiance = constant + diffuse + specular;

    let n_terms = lights + 1;
    let sub = |k: DVec3| k.map(tol::subnormal_coefficient);
    // The light sums' magnitudes with their errors: what a coefficient known only to
    // its own magnitude multiplies.
    let ambient_mag = sums.ambient.abs() + sums.ambient_err;
    let diffuse_mag = sums.diffuse_mag + sums.diffuse_err;
    let specular_mag = sums.specular_mag + sums.specular_err;
    let subnormal = sub(ke)
        + sub(k_amb) * (c_obj * ambient_mag).abs()
        + sub(kd) * (c_obj * diffuse_mag).abs()
        + sub(ks) * specular_mag
        + sub(c_obj) * (k_amb.abs() * ambient_mag + kd.abs() * diffuse_mag);
    let err = subnormal
        + ke.abs() * U
        + (ambient * c_obj).abs() * (3.0 * U + tol::gamma(n_terms))
        + (k_amb * c_obj).abs() * sums.ambient_err
        + (kd * c_obj).abs() * (sums.diffuse_err + tol::gamma(n_terms) * sums.diffuse_mag)
        + diffuse.abs() * 3.0 * U
        + ks.abs() * (sums.specular_err + tol::gamma(n_terms) * sums.specular_mag)
        + specular.abs() * 2.0 * U
        + (constant.abs() + diffuse.abs() + specular.abs()) * tol::gamma(4)
        + DVec3::splat(8.0 * tol::FLUSH_FLOOR);
    (radiance, err)
}
