//! When the final combination can skip its overflow-safe form.
//!
//! The shader (and the fast CPU backend) form C = ke + ((K_amb·s_a)·c_obj)·A +
//! ((kd·s_d)·c_obj)·D + (ks·s_s)·S, with the light sums A, D, S in units of the
//! prescale s (`kernel::pack::Prescale`). The overflow-safe form (mantissa and
//! exponent, `cpu::combine`) gives the same numbers whenever no product or partial
//! sum of this overflows; this module proves that from the scene and the G-buffer's
//! surface maxima, or answers that it cannot.
//!
//! The proof holds for any subset of the scene's lights, so that every plan of one
//! scene and G-buffer (planned, `--full`, culled or not) makes the same choice and
//! their images stay comparable bit for bit:
//! - a plan's prescale is 2^round(log2 m) for the largest weight m of its lights
//!   (1 when m is 0), so it is at most max(2·m_all, 1) for the largest weight m_all
//!   of all lights, and at least m/2;
//! - a light sum in prescale units is then at most 2·Σ w_i over all lights, where
//!   w_i bounds the light's falloff (1 without; 1/d_min² for glTF, 1/denominator at
//!   d_min for OpenGL, d_min the attenuation's distance floor), N·L ≤ 1 and the
//!   specular power ≤ 1 (its cosine is clamped at 1).
//!
//! Every bound must stay below f32::MAX / 16, which leaves room for the roundings.

use crate::gbuffer::SurfaceMaxima;
use crate::scene::{
    Attenuation, Light, Rgb, Scene, MIN_ATTENUATION_DENOMINATOR, MIN_LIGHT_DISTANCE,
};

fn max_abs(c: Rgb) -> f64 {
    c.0.iter().fold(0.0f64, |m, v| m.max(v.abs()))
}

/// An upper bound on a light's falloff weight att·spot (spot ≤ 1).
fn falloff_bound(light: &Light) -> f64 {
    let Light::Point { falloff, .. } = light else {
        return 1.0;
    };
    let d = MIN_LIGHT_DISTANCE;
    match falloff.attenuation {
        Attenuation::None => 1.0,
        Attenuation::OpenGl {
            constant,
            linear,
            quadratic,
        } => 1.0 / (constant + linear * d + quadratic * d * d).max(MIN_ATTENUATION_DENOMINATOR),
        Attenuation::Gltf { .. } => 1.0 / (d * d),
    }
}

/// Whether some product or sum of the final combination may overflow f32 (then the
/// overflow-safe form is needed).
pub(super) fn possible(scene: &Scene, maxima: &SurfaceMaxima) -> bool {
    let m = &scene.material;
    // The largest diffuse and specular weights; for the ambient prescale, which also
    // covers the sum a + Σ a_i of the lights without falloff, that whole sum.
    let (mut weight_d, mut weight_s, mut weight_a) = (0.0f64, 0.0f64, max_abs(scene.ambient));
    let mut sum_w = 0.0f64;
    for light in &scene.lights {
        let (d, s) = scene.light_weights(light);
        weight_d = weight_d.max(max_abs(d));
        weight_s = weight_s.max(max_abs(s));
        weight_a += max_abs(light.emitter().ambient);
        sum_w += falloff_bound(light);
    }
    // A light sum in prescale units, and the ambient sum (its constant part too).
    let light_sum = 2.0 * sum_w;
    let ambient_sum = 2.0 * (1.0 + sum_w);
    let c_obj = maxima.albedo.max(1.0);
    let kd = max_abs(m.kd).max(maxima.kd);
    let ks = max_abs(m.ks).max(maxima.ks);
    let k_amb = max_abs(m.kd)
        .max(max_abs(m.ka))
        .max(maxima.kd)
        .max(maxima.ka);
    let ke = max_abs(m.emission).max(maxima.emission);
    // A prescale is at most 2·m for its largest weight m, and 1 when m is 0.
    let scaled = |k: f64, weight: f64| k * (2.0 * weight).max(1.0);
    let (kd_s, ks_s, ka_s) = (
        scaled(kd, weight_d),
        scaled(ks, weight_s),
        scaled(k_amb, weight_a),
    );
    let diffuse = kd_s * c_obj * light_sum;
    let specular = ks_s * light_sum;
    let ambient = ka_s * c_obj * ambient_sum;
    let bounds = [
        kd_s,
        ks_s,
        ka_s,
        kd_s * c_obj,
        ka_s * c_obj,
        light_sum,
        ambient_sum,
        diffuse,
        specular,
        ambient,
        ke + diffuse + specular + ambient,
    ];
    let limit = f64::from(f32::MAX) / 16.0;
    !bounds.iter().all(|b| b.is_finite() && *b < limit)
}
