//! The shader's numeric helpers, lane by lane: `safe_normalize`, `safe_length` and
//! `specular_power` with the same names and conventions as in `shaders/shade.wgsl`,
//! written branch-free so that LLVM vectorises the loops that call them.

// Lane loops index several arrays by the same lane: that is the shape LLVM
// vectorises, and iterators over one of them would hide it.
#![allow(clippy::needless_range_loop)]

use super::{L, V};

#[inline(always)]
pub(super) fn splat(v: f32) -> V {
    [v; L]
}

#[inline(always)]
pub(super) fn neg(v: V) -> V {
    let mut o = [0.0; L];
    for l in 0..L {
        o[l] = -v[l];
    }
    o
}

#[inline(always)]
pub(super) fn dot(a: [V; 3], b: [V; 3]) -> V {
    let mut d = [0.0; L];
    for l in 0..L {
        d[l] = a[0][l] * b[0][l] + a[1][l] * b[1][l] + a[2][l] * b[2][l];
    }
    d
}

/// The shader's safe_normalize on one lane: `v` scaled exactly by the power of two
/// 2^-e of its largest component m in [2^e, 2^(e+1)) (bit operations, so neither the
/// squares overflow nor underflow), then normalised; `fallback` when m is below the
/// smallest normal f32 or not finite. Branch-free, so that lane loops vectorise.
#[inline(always)]
pub(super) fn normalize_lane(v: [f32; 3], fallback: [f32; 3]) -> [f32; 3] {
    let m = v[0].abs().max(v[1].abs()).max(v[2].abs());
    // The exponent field of m, capped so that 2^-e stays a normal f32.
    let biased = (m.to_bits() & 0x7f80_0000).min(0x7e80_0000);
    let scale = f32::from_bits(0x7f00_0000 - biased);
    let s = [v[0] * scale, v[1] * scale, v[2] * scale];
    let inv = 1.0 / (s[0] * s[0] + s[1] * s[1] + s[2] * s[2]).sqrt();
    let ok = (f32::MIN_POSITIVE..=f32::MAX).contains(&m);
    [
        if ok { s[0] * inv } else { fallback[0] },
        if ok { s[1] * inv } else { fallback[1] },
        if ok { s[2] * inv } else { fallback[2] },
    ]
}

/// [`normalize_lane`] on every lane.
#[inline(always)]
pub(super) fn safe_normalize(v: [V; 3], fallback: [V; 3]) -> [V; 3] {
    let mut out = [[0.0; L]; 3];
    for l in 0..L {
        let r = normalize_lane(
            [v[0][l], v[1][l], v[2][l]],
            [fallback[0][l], fallback[1][l], fallback[2][l]],
        );
        for k in 0..3 {
            out[k][l] = r[k];
        }
    }
    out
}

/// The shader's `safe_length` on every lane: |v| without overflow or underflow. Both
/// forms are formed and the fitting one selected, so the loop vectorises.
#[inline(always)]
pub(super) fn safe_length(v: [V; 3]) -> V {
    let mut out = [0.0; L];
    for l in 0..L {
        let (x, y, z) = (v[0][l], v[1][l], v[2][l]);
        let d = x * x + y * y + z * z;
        let m = x.abs().max(y.abs()).max(z.abs());
        let (sx, sy, sz) = (x / m, y / m, z / m);
        let scaled = m * (sx * sx + sy * sy + sz * sz).sqrt();
        out[l] = if (1e-30..=1e30).contains(&d) {
            d.sqrt()
        } else if m < f32::MIN_POSITIVE {
            0.0
        } else {
            scaled
        };
    }
    out
}

/// [`specular_power`] on every lane at once.
#[inline(always)]
pub(super) fn specular_power_v(s: V, f: V) -> V {
    let mut out = [0.0; L];
    for l in 0..L {
        out[l] = specular_power(s[l], f[l]);
    }
    out
}

/// log2 for x in [2^-126, f32::MAX], branch-free: the exponent plus
/// 2·atanh((m−1)/(m+1))/ln 2 for the mantissa m in [√½, √2); about 1 ULP.
#[inline(always)]
fn log2_lane(x: f32) -> f32 {
    let bits = x.to_bits();
    let e = ((bits >> 23) & 0xff) as i32 - 127;
    let m = f32::from_bits((bits & 0x007f_ffff) | 0x3f80_0000);
    let big = m > std::f32::consts::SQRT_2;
    let m = if big { m * 0.5 } else { m };
    let e = if big { e + 1 } else { e };
    let t = (m - 1.0) / (m + 1.0);
    let t2 = t * t;
    let p = 1.0 + t2 * (1.0 / 3.0 + t2 * (0.2 + t2 * (1.0 / 7.0 + t2 * (1.0 / 9.0))));
    e as f32 + (2.0 * std::f32::consts::LOG2_E) * t * p
}

/// 2^y, branch-free: 2^round(y) by the exponent bits times a degree-7 polynomial for
/// 2^r, r in [−½, ½]; about 1 ULP; 0 below −126 (flushed, as drivers may), clamped
/// at 2^127.
#[inline(always)]
fn exp2_lane(y: f32) -> f32 {
    let yc = y.clamp(-126.0, 127.0);
    // Rounding to the nearest integer by adding 1.5·2^23: the sum's low mantissa bits
    // then hold k + 2^22, read without a float-to-int conversion (Rust's saturating
    // `as` does not vectorise).
    const ROUNDER: f32 = 12_582_912.0;
    let shifted = yc + ROUNDER;
    let k = shifted - ROUNDER;
    let k_bits = shifted.to_bits().wrapping_sub(ROUNDER.to_bits());
    let r = (yc - k) * std::f32::consts::LN_2;
    let p = 1.0
        + r * (1.0
            + r * (0.5
                + r * (1.0 / 6.0
                    + r * (1.0 / 24.0
                        + r * (1.0 / 120.0 + r * (1.0 / 720.0 + r * (1.0 / 5040.0)))))));
    let scale = f32::from_bits(k_bits.wrapping_add(127) << 23);
    let v = p * scale;
    if y < -126.0 {
        0.0
    } else {
        v
    }
}

/// s^f with 0^0 = 1 and s ≤ 0 giving 0, as the shader's `specular_power`; without
/// branches, so that it vectorises. Subnormal s is taken as the smallest normal f32
/// (s^f is then below the flush floor for f ≥ 1, as on a device that flushes).
#[inline(always)]
pub(super) fn specular_power(s: f32, f: f32) -> f32 {
    // A cosine is at most 1 (see the shader's `specular_power`).
    let p = exp2_lane(f * log2_lane(s.clamp(f32::MIN_POSITIVE, 1.0)));
    let p = if s <= 0.0 { 0.0 } else { p };
    if f == 0.0 {
        1.0
    } else {
        p
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn log2_and_exp2_are_within_a_few_ulp() {
        let mut worst_log = 0.0f64;
        let mut x = f32::MIN_POSITIVE;
        while x < 1e38 {
            let got = log2_lane(x) as f64;
            let want = (x as f64).log2();
            let ulp = (want.abs().max(1.0) as f32).to_bits();
            let ulp = f32::from_bits(ulp + 1) as f64 - f32::from_bits(ulp) as f64;
            worst_log = worst_log.max((got - want).abs() / ulp);
            x *= 1.013;
        }
        assert!(worst_log <= 4.0, "log2: {worst_log} ULP");
        let mut worst_exp = 0.0f64;
        let mut y = -125.9f32;
        while y < 127.0 {
            let got = exp2_lane(y) as f64;
            let want = 2f64.powf(y as f64);
            worst_exp = worst_exp.max((got - want).abs() / want / f32::EPSILON as f64);
            y += 0.0173;
        }
        assert!(worst_exp <= 4.0, "exp2: {worst_exp} ULP");
        assert_eq!(exp2_lane(-200.0), 0.0);
        assert_eq!(specular_power(0.0, 0.0), 1.0);
        assert_eq!(specular_power(0.0, 3.0), 0.0);
    }
}
