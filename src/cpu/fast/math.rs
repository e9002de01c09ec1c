//! The shader's numeric helpers, lane by lane: `safe_normalize`, `safe_length` and
//! `specular_power` with the same names and conventions as in `shaders/shade.wgsl`,
//! written branch-free so that LLVM vectorises the loops that call them.

// Lane loops index several arrays by the same lane: that is the shape LLVM
// vectorises, and iterators over one of them would hide it.
#![allow(clippy::needless_range_loop)]

use multiversion::multiversion;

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

/// The shader's `safe_length` on every lane: |v| without overflow or underflow.
/// sqrt(v·v) on every lane first; only a block where some lane's v·v lies outside
/// [1e-30, 1e30] (rare, so the branch is predictable) forms the scaled length too and
/// selects, lane by lane, as the shader does. The scaled form costs three divisions
/// and a square root per lane: formed on every block, it was most of the culled
/// loop's falloff.
#[inline(always)]
pub(super) fn safe_length(v: [V; 3]) -> V {
    let mut out = [0.0; L];
    let mut plain = true;
    for l in 0..L {
        let (x, y, z) = (v[0][l], v[1][l], v[2][l]);
        let d = x * x + y * y + z * z;
        out[l] = d.sqrt();
        plain &= (1e-30..=1e30).contains(&d);
    }
    if plain {
        out
    } else {
        safe_length_scaled(v)
    }
}

/// [`safe_length`] where some lane needs the scaled form: both forms formed and the
/// fitting one selected, so the loop vectorises.
#[cold]
#[inline(never)]
fn safe_length_scaled(v: [V; 3]) -> V {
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

/// s^f with 0^0 = 1, s ≤ 0 giving 0 and s ≥ 1 giving 1, as the shader's
/// `specular_power`; branch-free, so that it vectorises. Subnormal s is taken as 2^-126
/// (s^f is then below the flush floor for f ≥ 1, as on a device that flushes).
#[inline(always)]
pub(super) fn specular_power(s: f32, f: f32) -> f32 {
    // A cosine is at most 1, and 1^f is exactly 1 (the shader's `specular_power`).
    let p = exp2_lane(f * log2_lane(s.clamp(f32::MIN_POSITIVE, 1.0)));
    let p = if s >= 1.0 { 1.0 } else { p };
    let p = if s <= 0.0 { 0.0 } else { p };
    if f == 0.0 {
        1.0
    } else {
        p
    }
}

/// The largest exponent the integer path takes: nine squarings at most.
pub(super) const MAX_INTEGER_POWER: u32 = crate::plan::MAX_INTEGER_SHININESS;

/// A block's shared integer exponent n and the cosine below which s^n is flushed.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(super) struct IntegerPower {
    n: u32,
    floor: f32,
}

impl IntegerPower {
    /// The integer path for exponent `f`, when f is an integer in
    /// 1..=[`MAX_INTEGER_POWER`].
    pub(super) fn of(f: f32) -> Option<IntegerPower> {
        match crate::plan::integer_shininess(f) {
            0 => None,
            n => Some(IntegerPower {
                n,
                floor: crate::tolerance::integer_power_floor(n),
            }),
        }
    }
}

/// How a block takes s^f: by the path each surface lane's own exponent picks
/// ([`IntegerPower::of`]), so that a pixel's power never depends on which pixels share
/// its block (culled blocks group a tile's pixels by depth, unculled ones by row, and
/// the images must be the same bits). The block-wide forms are the cheap common cases.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(super) enum Power {
    /// Every surface lane's exponent is this one integer.
    Shared(IntegerPower),
    /// Some surface lanes' exponents are integers and the others' are not, or differ.
    PerLane(LanePowers),
    /// No surface lane's exponent is an integer in range: exp2(f·log2 s) everywhere.
    General,
}

/// Each lane's integer exponent (0 where the lane takes the exp2 path) and flush floor.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(super) struct LanePowers {
    n: [u32; L],
    floor: [f32; L],
}

impl Power {
    /// The paths of a block whose lanes have exponents `f` (lanes that are not surfaces
    /// are never shaded, so they take the exp2 path, which costs nothing extra).
    pub(super) fn of_block(f: &V, surface: &[bool; L]) -> Power {
        let lane = |l: usize| {
            if surface[l] {
                IntegerPower::of(f[l])
            } else {
                None
            }
        };
        let Some(first) = (0..L).find(|&l| surface[l]) else {
            return Power::General;
        };
        if (0..L).all(|l| !surface[l] || f[l] == f[first]) {
            return lane(first).map_or(Power::General, Power::Shared);
        }
        let mut lanes = LanePowers {
            n: [0; L],
            floor: [0.0; L],
        };
        for l in 0..L {
            if let Some(p) = lane(l) {
                lanes.n[l] = p.n;
                lanes.floor[l] = p.floor;
            }
        }
        if lanes.n == [0; L] {
            Power::General
        } else {
            Power::PerLane(lanes)
        }
    }
}

/// s^f at every lane, each by its own path ([`Power`]).
#[inline(always)]
pub(super) fn power_v(s: V, f: &V, power: &Power) -> V {
    match power {
        Power::Shared(p) => integer_power_v(s, *p),
        Power::General => specular_power_v(s, *f),
        Power::PerLane(lanes) => mixed_power_v(s, f, lanes),
    }
}

/// [`power_v`] for a block whose lanes take both paths. Out of line (with its own
/// choice of vector instructions): inlined, it made the light loop of every other
/// block 8% slower.
#[inline(never)]
#[multiversion(targets("x86_64+avx512f+avx512vl+fma", "x86_64+avx2+fma"))]
fn mixed_power_v(s: V, f: &V, lanes: &LanePowers) -> V {
    let general = specular_power_v(s, *f);
    let integer = lane_integer_power_v(s, lanes);
    let mut out = [0.0; L];
    for l in 0..L {
        out[l] = if lanes.n[l] != 0 {
            integer[l]
        } else {
            general[l]
        };
    }
    out
}

/// [`integer_power_v`] with each lane's own exponent, the same bits lane by lane: the
/// same squarings, and the same products in the same order (the first set bit's
/// `acc = base` is `1 · base`, exact). Every lane squares for every bit up to
/// [`MAX_INTEGER_POWER`]'s; a square a lane's exponent still uses is normal (the
/// proof at [`integer_power_v`]), so raising it to at least 2^-126 changes nothing,
/// and the squares past its top bit, which it never multiplies in, stay normal too
/// (no denormal arithmetic). A lane with n = 0 multiplies nothing in: its value is the
/// exp2 path's.
#[inline(always)]
fn lane_integer_power_v(s: V, p: &LanePowers) -> V {
    let mut base = [0.0; L];
    let mut kept = [false; L];
    for l in 0..L {
        let x = s[l].min(1.0);
        kept[l] = x >= p.floor[l];
        base[l] = if kept[l] { x } else { 1.0 };
    }
    let mut acc = [1.0; L];
    for bit in 0..=MAX_INTEGER_POWER.ilog2() {
        for l in 0..L {
            if bit > 0 {
                base[l] = (base[l] * base[l]).max(f32::MIN_POSITIVE);
            }
            if (p.n[l] >> bit) & 1 != 0 {
                acc[l] *= base[l];
            }
        }
    }
    for l in 0..L {
        if !kept[l] {
            acc[l] = 0.0;
        }
    }
    acc
}

/// [`specular_power`] for an integer exponent n (`p`), on every lane: s^n by binary
/// exponentiation (repeated squaring), 0 for s below `p.floor`, s above 1 taken as 1.
///
/// Error, within what [`crate::tolerance::power`] allows pow. With every operand and
/// result a normal f32, each product is correctly rounded, fl(ab) = ab(1 + δ),
/// |δ| ≤ u. The squares b_j = s^(2^j) then carry the factor Π(1 + δ)^w with
/// Σw = 2^j − 1 (by induction: squaring doubles the weights and adds one rounding),
/// and the product of the b_j of n's set bits adds one rounding per factor after the
/// first: Σw = Σ(2^j − 1) + (popcount(n) − 1) = n − 1. So the result is
/// s^n·(1 + θ), |θ| ≤ γ(n − 1) (Higham, Lemma 3.1). The allowance for pow is
/// ln2·(n·E_log2 + |y|·u) + (3 + 2|y|)·2u relative, y = n·log2 s: for s in [½, 1]
/// E_log2 = 2^-21 = 8u, so at least 8·ln2·n·u + 6u ≈ 5.5·n·u + 6u; below ½,
/// |log2 s| > 1 and E_log2 = 6u·|log2 s|, at least (7·ln2 + 4)·n·u + 6u. Both exceed
/// γ(n − 1) ≈ (n − 1)·u for every n here, relative to a value (the reference's
/// exact + spread) at least the computed cosine's own s^n. The spread of the cosine's
/// own error is the bound's other term, the same for every way of taking the power.
///
/// Flush: every intermediate is s^k, k ≤ n, so at least s^n; for s ≥ T (`floor`),
/// s^n ≥ 2^-126·(1 + 1.5·n·u) ≥ 2^-126 / (1 − γ(n − 1)), so every computed
/// intermediate, within γ(n − 1) of its exact value, is normal (by induction along the
/// chain): no denormal arithmetic, and the analysis above holds. For s < T the result is
/// 0, an error of s^n < 2^-126·(1 + 3.5·n·u): the bound's flush floor 2^-126 plus less
/// than 5.5·n·u of it, inside the relative allowance. The exp2 path flushes where
/// n·log2 s < −126, the same place to within a few units of n·u in s^n. A flushed lane
/// squares 1 instead, so that no lane does denormal arithmetic.
#[inline(always)]
pub(super) fn integer_power_v(s: V, p: IntegerPower) -> V {
    let mut base = [0.0; L];
    let mut kept = [false; L];
    for l in 0..L {
        let x = s[l].min(1.0);
        kept[l] = x >= p.floor;
        base[l] = if kept[l] { x } else { 1.0 };
    }
    let mut acc = [1.0; L];
    let mut first = true;
    let mut e = p.n;
    loop {
        if e & 1 != 0 {
            if first {
                acc = base;
                first = false;
            } else {
                for l in 0..L {
                    acc[l] *= base[l];
                }
            }
        }
        e >>= 1;
        if e == 0 {
            break;
        }
        for l in 0..L {
            base[l] *= base[l];
        }
    }
    for l in 0..L {
        if !kept[l] {
            acc[l] = 0.0;
        }
    }
    acc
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

    /// The integer path against f64's powi over s in (0, 1] and every supported n,
    /// within the γ(n − 1) its doc comment proves (the result compared with the f32
    /// input's exact power, so only the chain's roundings count).
    #[test]
    fn integer_power_is_within_gamma_of_n_minus_1() {
        let gamma = crate::tolerance::gamma;
        for n in 1..=MAX_INTEGER_POWER {
            let p = IntegerPower::of(n as f32).unwrap();
            let allowed = gamma(n as usize - 1);
            let mut worst = 0.0f64;
            let mut checked = 0;
            // A geometric sweep from the flush floor to 1, and 1 itself.
            let mut s = p.floor;
            while s <= 1.0 {
                let mut lanes = [0.0f32; L];
                for l in 0..L {
                    lanes[l] = f32::from_bits(s.to_bits() + l as u32).min(1.0);
                }
                let got = integer_power_v(lanes, p);
                for l in 0..L {
                    let want = (lanes[l] as f64).powi(n as i32);
                    let rel = (got[l] as f64 - want).abs() / want;
                    assert!(
                        got[l] >= f32::MIN_POSITIVE,
                        "n = {n}, s = {}: {} is not normal",
                        lanes[l],
                        got[l]
                    );
                    worst = worst.max(rel / allowed.max(f64::MIN_POSITIVE));
                    checked += 1;
                }
                if s == 1.0 {
                    break;
                }
                s = (s * 1.0007).min(1.0);
            }
            assert!(checked > 16, "n = {n}: {checked} values");
            if n == 1 {
                assert_eq!(worst, 0.0, "n = 1 is s itself");
            } else {
                assert!(worst <= 1.0, "n = {n}: {worst} of γ(n − 1)");
            }
        }
    }

    /// Below the floor the integer path gives 0, as the exp2 path does where
    /// n·log2 s < −126; and both agree (0 or not) outside a band of 1e-3 relative in
    /// s^n about 2^-126, for every supported n and normal s.
    #[test]
    fn integer_power_flushes_where_exp2_does() {
        let floor = crate::tolerance::FLUSH_FLOOR;
        for n in 1..=MAX_INTEGER_POWER {
            let p = IntegerPower::of(n as f32).unwrap();
            let below = f32::from_bits(p.floor.to_bits() - 1);
            let at = integer_power_v(
                [
                    p.floor, below, 0.0, -0.5, 1.5, 1.0, 0.5, 0.25, 1e-30, 1e-5, 0.9, 0.99, 0.999,
                    0.1, 0.01, 0.7,
                ],
                p,
            );
            assert!(
                at[0] >= f32::MIN_POSITIVE,
                "n = {n}: {} at the floor",
                at[0]
            );
            assert_eq!(at[1], 0.0, "n = {n}: just below the floor");
            assert_eq!(
                [at[2], at[3], at[4], at[5]],
                [0.0, 0.0, 1.0, 1.0],
                "n = {n}"
            );
            // Normal cosines only: the exp2 path takes a subnormal one as 2^-126.
            let mut s = ((floor.powf(1.0 / n as f64) * 0.5) as f32).max(f32::MIN_POSITIVE);
            while s < 1.0 {
                let exact = (s as f64).powi(n as i32);
                if (exact / floor - 1.0).abs() > 1e-3 {
                    let int = integer_power_v([s; L], p)[0];
                    let exp = specular_power(s, n as f32);
                    assert_eq!(int == 0.0, exact < floor, "n = {n}, s = {s}: {int}");
                    assert_eq!(
                        exp == 0.0,
                        exact < floor,
                        "n = {n}, s = {s}: exp2 path {exp}"
                    );
                }
                s *= 1.0 + 0.37 / n as f32;
            }
        }
    }

    /// `safe_length` takes the plain root where every lane's v·v is in range, and
    /// otherwise the scaled form lane by lane: a block mixing the two kinds gives each
    /// lane its own form's value.
    #[test]
    fn safe_length_scales_only_the_lanes_that_need_it() {
        let mut v = [[0.0f32; L]; 3];
        let want = |x: f32, y: f32, z: f32| {
            ((x as f64).powi(2) + (y as f64).powi(2) + (z as f64).powi(2)).sqrt()
        };
        for l in 0..L {
            let t = 0.1 + l as f32 * 0.37;
            v[0][l] = t;
            v[1][l] = -0.5 * t;
            v[2][l] = 0.3;
        }
        let plain = safe_length(v);
        for l in 0..L {
            let (x, y, z) = (v[0][l], v[1][l], v[2][l]);
            assert_eq!(plain[l], (x * x + y * y + z * z).sqrt(), "lane {l}");
        }
        // Beyond f32's squares, above and below, and a zero vector.
        v[0][3] = 3e20;
        v[1][3] = 4e20;
        v[0][7] = 3e-20;
        v[1][7] = -4e-20;
        v[2][7] = 0.0;
        v[2][3] = 0.0;
        v[0][11] = 0.0;
        v[1][11] = 0.0;
        v[2][11] = 0.0;
        let mixed = safe_length(v);
        for l in 0..L {
            let (x, y, z) = (v[0][l], v[1][l], v[2][l]);
            let exact = want(x, y, z);
            if [3, 7, 11].contains(&l) {
                assert!(
                    (mixed[l] as f64 - exact).abs() <= 4e-7 * exact,
                    "lane {l}: {} for {exact}",
                    mixed[l]
                );
            } else {
                assert_eq!(mixed[l], plain[l], "lane {l}");
            }
        }
        assert_eq!(mixed[11], 0.0);
    }

    #[test]
    fn integer_power_only_for_integers_in_range() {
        assert_eq!(IntegerPower::of(0.0), None);
        assert_eq!(IntegerPower::of(32.5), None);
        assert_eq!(IntegerPower::of(-2.0), None);
        assert_eq!(IntegerPower::of(513.0), None);
        assert_eq!(IntegerPower::of(f32::NAN), None);
        assert_eq!(IntegerPower::of(32.0).map(|p| p.n), Some(32));
        let shared = |p: Power| match p {
            Power::Shared(p) => Some(p.n),
            _ => None,
        };
        let mut surface = [false; L];
        let mut f = [7.0f32; L];
        assert_eq!(Power::of_block(&f, &surface), Power::General);
        surface[3] = true;
        surface[9] = true;
        f[0] = 2.5; // not a surface: not looked at
        assert_eq!(shared(Power::of_block(&f, &surface)), Some(7));
        f[9] = 8.0;
        let Power::PerLane(lanes) = Power::of_block(&f, &surface) else {
            panic!("7 and 8: {:?}", Power::of_block(&f, &surface));
        };
        assert_eq!((lanes.n[3], lanes.n[9], lanes.n[0]), (7, 8, 0));
        f[3] = 7.5;
        f[9] = 8.5;
        assert_eq!(Power::of_block(&f, &surface), Power::General);
        f[9] = 8.0;
        assert!(matches!(Power::of_block(&f, &surface), Power::PerLane(_)));
    }

    /// A block mixing exponents gives every lane the bits it has in a block of its own
    /// exponent alone: the integer chain's for integers in range, exp2's for the rest.
    #[test]
    fn a_lane_takes_its_own_exponents_path_whatever_shares_its_block() {
        let mut rng = 0x9e37_79b9u32;
        let mut next = move || {
            rng ^= rng << 13;
            rng ^= rng >> 17;
            rng ^= rng << 5;
            rng as f32 / u32::MAX as f32
        };
        let surface = [true; L];
        for round in 0..2000 {
            let mut f = [0.0f32; L];
            let mut s = [0.0f32; L];
            for l in 0..L {
                f[l] = match (round + l) % 4 {
                    0 => (1 + (next() * MAX_INTEGER_POWER as f32) as u32).min(MAX_INTEGER_POWER)
                        as f32,
                    1 => 0.5 + (next() * 40.0).floor(),
                    2 => 40.0,
                    _ => [0.0, 600.0, 512.0, 1.0][round % 4],
                };
                // The flush floor itself and the f32 below it for integer lanes.
                let floor = IntegerPower::of(f[l]).map_or(0.5, |p| p.floor);
                let below = f32::from_bits(floor.to_bits() - 1);
                s[l] = [
                    next(),
                    1.0 - next() * 1e-3,
                    next() * 1e-2,
                    1.5,
                    floor,
                    below,
                ][(round / 4 + l) % 6];
            }
            let mixed = power_v(s, &f, &Power::of_block(&f, &surface));
            for l in 0..L {
                let alone = power_v(
                    [s[l]; L],
                    &[f[l]; L],
                    &Power::of_block(&[f[l]; L], &surface),
                );
                assert_eq!(
                    mixed[l].to_bits(),
                    alone[0].to_bits(),
                    "round {round}, lane {l}: s = {}, f = {}",
                    s[l],
                    f[l]
                );
            }
        }
    }
}
