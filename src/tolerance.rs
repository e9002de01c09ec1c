//! How far an f32 evaluator that follows Vulkan's precision rules may be from the f64
//! reference: one place, used by every GPU-vs-reference and CPU-vs-reference check.
//!
//! The bound is computed per pixel and channel, alongside the reference value, by a
//! first-order forward error analysis of the model as `shaders/shade.wgsl` evaluates
//! it. u = 2^-24 is f32's unit roundoff. The rules used (Vulkan spec, "Precision and
//! Operation of SPIR-V Instructions"):
//!
//! | operation              | Vulkan's bound                         | used here as |
//! |------------------------|----------------------------------------|--------------|
//! | `+ − ×`                | correctly rounded                      | u relative   |
//! | `/`                    | 2.5 ULP (divisor in [2^-126, 2^126])  | 5u relative  |
//! | `inverseSqrt`          | 2 ULP                                  | 4u relative  |
//! | `dot`, `normalize`     | inherited from the above               | see below    |
//! | `log2`                 | 3 ULP outside [0.5, 2]; 2^-21 absolute inside | as stated |
//! | `exp2`                 | 3 + 2·\|x\| ULP                        | (3+2\|x\|)·2u |
//! | `pow(x, y)`            | inherited from exp2(y·log2 x)          | composed below |
//!
//! A ULP is taken as 2u of the value (its worst case). Denormals may be flushed, so
//! every result carries an absolute floor of [`FLUSH_FLOOR`] per operation that can
//! produce one.
//!
//! Composition (each line a bound on the absolute error of a unit vector or a
//! dot product of unit vectors, ε for a vector):
//! - `safe_normalize` of a vector known to relative error ρ: ε = ρ + [`NORMALIZE_ERR`]
//!   (dot 5u, inverseSqrt 4u → 2u in the length, one multiply u: 7.5u; the scaling by a
//!   power of two that comes first is exact. 14u leaves room for an implementation that
//!   scales by a division instead, 5u more).
//! - Positions, point lights and the eye are uploaded relative to an anchor a near the
//!   surfaces (`kernel::pack::anchor`: the centre of the surface positions' bounds),
//!   subtracted in f64 and rounded once; every length below is of an anchor-relative
//!   vector (|l| for |l − a|, |p| for |p − a|, |e| for |e − a|).
//! - N from an f32 normal: ε_N = 14u.
//! - L of a point light: L_v = l − p with l and p rounded on upload and one rounded
//!   subtraction: ρ = u·(2(|l| + |p|)/|L_v| + 1) ([`point_light_vector`]); this is
//!   where large coordinates cost accuracy, and why they are made relative to an
//!   anchor near the surfaces: relative to the eye, |l| and |p| would grow with the
//!   viewer's distance and L_v lose what the diffuse term needs (at an eye 1e5 away
//!   from unit-sized geometry, 1.4 % of the image).
//! - E from E_v = e − p the same way ([`eye_vector`]): ρ_E = u·(2(|e| + |p|)/|E_v| + 1),
//!   which stays near 3u however far the eye is (|e| ≈ |E_v| ≫ |p|): E needs only
//!   direction accuracy, and `safe_normalize`'s power-of-two prescale keeps it finite
//!   up to the largest coordinates. Where the anchor is the eye (the record path),
//!   E_v = 0 − p is −p exactly: ρ_E = u, ε_E = 15u.
//! - Positions reconstructed from depth (the record path's `D32_SFLOAT` input) are
//!   known to |δp| ≤ [`depth_reconstruction`] + u·|p| instead of u·|p|: E and L_v then
//!   take ρ_E = |δp|/|p| and ρ = (2u·|l| + u·|p| + |δp|)/|L_v| + u
//!   ([`point_light_vector_with`]); the reference is
//!   `cpu::reference::shade_with_position_error`. The term grows with depth as the
//!   projection's w row cancels: for a standard perspective (depth 0 at the near plane
//!   n, 1 at the far plane f) |q_w| falls as 1/z while its terms stay of order 1/n,
//!   so |δp|/|p| grows as z/n: 4.8e-4 (about 2·γ(5)·z/n) at z/n = 800 in `tests/engine.rs`.
//!   With reversed-Z (depth 1 at the near plane) the w row adds terms of one sign, so
//!   it stays of order γ(5) at every depth (derived, not measured here).
//! - A dot of unit vectors a·b with errors ε_a, ε_b: ε_a + ε_b + 4u.
//! - The mask δ = [N·L > 0] is *ambiguous* when |N·L| is within its error: the light's
//!   whole contribution may then be counted or not, so it enters the bound whole.
//! - s^f for a specular cosine s known to ±δs: the spread of the exact power over
//!   [s − δs, s + δs], plus pow's own error ln2·(f·E_log2 + |y|·u) + (3 + 2|y|)·2u
//!   relative, y = f·log2 s. E_log2 = 2^-21 for s in [0.5, 2] makes high shininess
//!   expensive: Vulkan allows a relative error of about 3.3e-7·f there. An integer f
//!   in 1..=512 taken by repeated squaring (the fast CPU backend pixel by pixel, the
//!   GPU by the variant's `INTEGER_SHININESS`) is within γ(f − 1) of s^f, inside that
//!   allowance, and flushed to 0 below [`integer_power_floor`] (the proof at
//!   `integer_power_v` in `src/cpu/fast/math.rs`).
//! - Sums over n lights in f32, in any order and in chunks: γ(n)·Σ|terms|, with
//!   γ(n) = n·u/(1 − n·u) (Higham, Accuracy and Stability, §3.1). Blocked sums (a
//!   plain sum per block of 8 lights, `plan::SUM_BLOCK`, the blocks added plainly)
//!   are one such order.
//!   Culled lights are exact zeros and change no partial sum.
//! - Compensated blocks (`SumScheme::CompensatedBlocks`) are within the same γ(n)·A,
//!   A = Σ|x_i|, S = Σx_i, blocks of b = 8 lights. With n ≤ b there is one block and
//!   every flush before the end adds +0: the result is the block's plain sum, within
//!   γ(n − 1)·A. With n > b, K ≤ n/b + 1 blocks of A_j:
//!   1. each block's plain sum B̂_j = B_j + β_j, |β_j| ≤ γ(b − 1)·A_j, so
//!      |ΣB̂_j − S| ≤ γ(b − 1)·A;
//!   2. each flush t_j = fl(t_{j−1} + B̂_j), e_j = (big − t_j) + small is Fast2Sum
//!      (|big| ≥ |small|, no overflow): t_{j−1} + B̂_j = t_j + e_j exactly,
//!      |e_j| ≤ u·|t_j| ≤ u·(1 + γ(b − 1 + K))·A; a zero block gives t_j = t_{j−1},
//!      e_j = 0, also exact;
//!   3. the correction c = fl(Σe_j), a plain sum of K terms: within
//!      γ(K)·Σ|e_j| ≤ γ(K)·K·u·(1 + γ(b − 1 + K))·A;
//!   4. the result fl(t_K + c): one rounding, u·|t_K + c| ≤ u·(1 + γ(b + K))·A.
//!
//!   In all: (γ(b − 1) + u + K²u² + O(u²))·A ≈ (b + K²u)·u·A, against
//!   γ(n)·A ≥ (n + n²u)·u·A: the margin (n − b)·u ≥ u exceeds K²u² for every
//!   n < 1/u. Blocked sums reach about (b − 1 + K)·u·A, plain ones (n − 1)·u·A.
//! - Coefficients and light weights are combined in f64 on the host and rounded once:
//!   u each; every final product and sum: u each.
//! - A coefficient k below the smallest normal f32 (kd, ks, K_amb, ke from the scene or
//!   a layer, and c_obj) is known only to its own magnitude, [`subnormal_coefficient`]:
//!   rounded to f32 it is a multiple of 2^-149 within 2^-150 of k, which is below |k|
//!   unless k rounds to 0 (an error of |k|), and a device may flush a subnormal operand
//!   to 0 (an error of |k| again). The u relative above says nothing there (kd = 1e-45
//!   becomes 2^-149, 40 % off). Its product with the rest of its term, of magnitude M
//!   (the light sum's magnitude plus its error), is off by up to |k|·M, whatever the
//!   host's prescale makes of kd·scale: the scale is an exact power of two and the
//!   weights are divided by it.
//!
//! **Overflow semantics.** Every backend's result is in the class of the f64
//! reference rounded to f32, never NaN from finite accepted inputs:
//! - where the reference ± its bound is within f32's range, a finite value within the
//!   bound; where all of it is beyond ±[`F32_OVERFLOW`], the infinity of its sign;
//!   where it straddles that threshold, either ([`within`]);
//! - a term whose mask or weight is zero contributes exactly zero, whatever the other
//!   factors are (an infinite or overflowing one included);
//! - no intermediate overflows unless the result does: the final products and sums
//!   (emission, ambient, diffuse, specular; coefficients times the host's prescale)
//!   are formed as mantissa and exponent and scaled back once
//!   (`src/cpu/combine.rs`, the `Term` functions of `shaders/shade.wgsl`); in f32's
//!   normal range that rounds exactly as the plain products and sums, so the bound
//!   above holds unchanged;
//! - a computed cosine above 1 is taken as 1 before the power (the exact one is at
//!   most 1; with a huge exponent it would become +Inf);
//! - exponents (a shininess, from the scene or a layer, and an OpenGL spot's exponent)
//!   are f32 numbers: `Scene::validate` refuses one that is not finite, negative, or
//!   beyond f32::MAX, naming its key (`material.shininess`, `lights[i].spot.exponent`),
//!   and a layer's non-finite or negative shininess makes its pixel invalid. Beyond
//!   f32::MAX it would round to +Inf, and pow(1, +Inf) = exp2(∞·0) is NaN;
//! - a cosine of exactly 1 (or a computed one above it) raised to any f32 exponent is
//!   exactly 1 on every backend (`specular_power`: the shader, `src/cpu/fast/math.rs`,
//!   the integer path, which multiplies ones): pow's exp2(f·log2 1) may be off by
//!   f·E_log2 there, which for f near f32::MAX is +Inf on a conforming device. The
//!   bound's [`power`] still allows pow's error at the top of the cosine's interval,
//!   for a computed cosine just below 1; where that makes a bound enormous (f ≈ 1e38)
//!   it stays a number: [`power`] never forms ∞·0, and `falloff_weight` clamps the
//!   spot cosine at 1 before its power, in the value and in the spread;
//! - a bound that is not a finite number (the analysis gives up) is counted apart,
//!   `Comparison::channels_without_bound`, neither within it nor over it.
//!
//! Outside the promise: light weights that themselves overflow f32 after the
//! host's prescale, for example an OpenGL attenuation of 1/(kc + kl·d + kq·d²) with
//! all three tiny (the reference then overflows too and the classes are compared as
//! above).

/// f32's unit roundoff, 2^-24.
pub const U: f64 = 5.960_464_477_539_063e-8;
/// Error of `safe_normalize` on an exactly known vector (see the module docs).
pub const NORMALIZE_ERR: f64 = 14.0 * U;
/// log2's absolute error bound on [0.5, 2].
pub const LOG2_ABS_ERR: f64 = 4.768_371_582_031_25e-7; // 2^-21
/// Results below the smallest normal f32 may be flushed to zero.
pub const FLUSH_FLOOR: f64 = 1.175_494_350_822_287_5e-38;

/// The cosine T below which s^n by repeated squaring is flushed to 0 (both backends'
/// integer powers; the proof at `integer_power_v` in `src/cpu/fast/math.rs`): T with
/// T^n = 2^-126·(1 + 2.5·n·u), rounded to the nearest f32 (relative error at most u,
/// so T^n is within 2^-126·(1 + [1.5, 3.5]·n·u)); f64's own error here is about 1e-14
/// relative, far inside that window.
pub fn integer_power_floor(n: u32) -> f32 {
    let target = FLUSH_FLOOR * (1.0 + 2.5 * n as f64 * U);
    target.powf(1.0 / n as f64) as f32
}

/// Absolute error of a coefficient `k` as an f32 evaluator holds it, beyond the u
/// relative of its rounding: |k| below the smallest normal f32 (rounded to a subnormal
/// or to 0, or flushed; see the module docs), else 0.
pub fn subnormal_coefficient(k: f64) -> f64 {
    if k.abs() < FLUSH_FLOOR {
        k.abs()
    } else {
        0.0
    }
}

/// γ(n) = n·u / (1 − n·u), the relative error of an n-term float sum.
pub fn gamma(n: usize) -> f64 {
    let nu = n as f64 * U;
    if nu >= 0.5 {
        1.0
    } else {
        nu / (1.0 - nu)
    }
}

/// Caps a vector error: a unit vector's error never exceeds 2.
pub fn cap(e: f64) -> f64 {
    e.min(2.0)
}

/// Error ε of the unit vector from `safe_normalize(v)` where v has relative error `rho`.
pub fn normalized(rho: f64) -> f64 {
    cap(rho + NORMALIZE_ERR)
}

/// Error of a dot product of two unit vectors with errors `ea` and `eb`.
pub fn dot_unit(ea: f64, eb: f64) -> f64 {
    ea + eb + 4.0 * U
}

/// Relative error of L_v = l − p computed in f32 from anchor-relative l and p, both
/// rounded on upload (`l_len`, `p_len`: their lengths; `lv_len`: |l − p|).
pub fn point_light_vector(l_len: f64, p_len: f64, lv_len: f64) -> f64 {
    if lv_len <= 0.0 {
        return 2.0;
    }
    U * (2.0 * (l_len + p_len) / lv_len + 1.0)
}

/// Relative error of E_v = e − p computed in f32 from the anchor-relative eye and
/// position, both rounded on upload (`e_len`, `p_len`: their lengths; `ev_len`:
/// |e − p|): [`point_light_vector`]'s form, or u where the eye is the anchor (e = 0
/// exactly, so the subtraction is exact and only p's rounding counts).
pub fn eye_vector(e_len: f64, p_len: f64, ev_len: f64) -> f64 {
    if e_len == 0.0 {
        return U;
    }
    point_light_vector(e_len, p_len, ev_len)
}

/// As [`point_light_vector`] for a position p known to `p_err` (absolute) instead of
/// one rounding: ρ = (2u·|l| + u·|p| + p_err) / |L_v| + u. With p_err = u·|p| it is
/// [`point_light_vector`].
pub fn point_light_vector_with(l_len: f64, p_len: f64, lv_len: f64, p_err: f64) -> f64 {
    if lv_len <= 0.0 {
        return 2.0;
    }
    (2.0 * U * l_len + U * p_len + p_err) / lv_len + U
}

/// Bound on |p̃ − p| (Euclidean) of an eye-relative position reconstructed in f32 from
/// a depth value, exact as stored: p = q.xyz / q.w with q = M·v, v = (x + 0.5,
/// y + 0.5, depth, 1), M the host's f64 matrix ([`crate::gpu::engine::reconstruction_matrix`],
/// column-major) rounded to f32 once. Each component of q is a four-term dot product
/// with one exact term (v.w = 1) over rounded coefficients: γ(5)·s_i, s_i = Σ_j |M_ij·v_j|
/// (γ(4) for the sum, u for the coefficients' rounding; a fused multiply-add only
/// rounds less). The division is Vulkan's 2.5 ULP (5u). With a_i = γ(5)·s_i:
/// e_i = t_i + 5u·(|p_i| + t_i), t_i = (a_i + |p_i|·a_w) / (|q_w| − a_w); the bound is
/// |e|. Infinite where |q_w| ≤ a_w (a pixel at the eye plane).
pub fn depth_reconstruction(m: &[[f64; 4]; 4], v: [f64; 4]) -> f64 {
    let row = |i: usize| -> (f64, f64) {
        let q: f64 = (0..4).map(|j| m[j][i] * v[j]).sum();
        let s: f64 = (0..4).map(|j| (m[j][i] * v[j]).abs()).sum();
        (q, gamma(5) * s)
    };
    let (qw, aw) = row(3);
    if qw.abs() <= aw {
        return f64::INFINITY;
    }
    let mut e2 = 0.0;
    for i in 0..3 {
        let (qi, ai) = row(i);
        let p = (qi / qw).abs();
        let t = (ai + p * aw) / (qw.abs() - aw);
        let e = t + 5.0 * U * (p + t);
        e2 += e * e;
    }
    e2.sqrt()
}

/// Bound on |computed − exact| of `specular_power(s, f)` for s ∈ [0, 1] known to ±`ds`.
/// Every backend takes a computed cosine above 1 as 1, so the power's argument is at
/// most 1 (and a huge f never makes the spread infinite).
pub fn power(s: f64, ds: f64, f: f64) -> f64 {
    if f == 0.0 {
        return 0.0;
    }
    let hi = (s + ds).min(1.0);
    let lo = (s - ds).max(0.0);
    let exact = s.powf(f);
    let spread = (hi.powf(f) - exact).max(exact - lo.powf(f));
    let at = hi.max(f32::MIN_POSITIVE as f64);
    let log2 = at.log2();
    let e_log2 = if (0.5..=2.0).contains(&at) {
        LOG2_ABS_ERR
    } else {
        3.0 * 2.0 * U * log2.abs()
    };
    let y = (f * log2).abs();
    let rel = std::f64::consts::LN_2 * (f * e_log2 + y * U) + (3.0 + 2.0 * y) * 2.0 * U;
    spread + (exact + spread) * rel + FLUSH_FLOOR
}

/// The smallest magnitude that rounds to infinity in f32: f32::MAX plus half its ULP,
/// 2^128 − 2^103.
pub const F32_OVERFLOW: f64 = 340_282_356_779_733_661_637_539_395_458_142_568_448.0;

/// The per-channel check: is `computed` within `bound` of `reference`, by the overflow
/// semantics (see the module docs)? NaN matches only NaN (and no backend makes one
/// from finite inputs). Where the whole interval `reference ± bound` lies beyond
/// f32's range, only the infinity of the reference's sign matches; where all of it
/// lies within, only a finite value within the bound; where the interval straddles
/// the overflow threshold, either.
pub fn within(computed: f32, reference: f64, bound: f64) -> bool {
    let c = computed as f64;
    if reference.is_nan() || c.is_nan() {
        return reference.is_nan() && c.is_nan();
    }
    if reference.is_infinite() {
        return reference == c;
    }
    let may_overflow = reference.abs() + bound >= F32_OVERFLOW;
    let must_overflow = reference.abs() - bound >= F32_OVERFLOW;
    if c.is_infinite() {
        return may_overflow && c.signum() == reference.signum();
    }
    !must_overflow && (c - reference).abs() <= bound
}
