//! The final combination of a pixel's terms, safe from overflow: the CPU twin of the
//! `Term` functions of `shaders/shade.wgsl`, operation for operation (see the
//! overflow semantics in [`crate::tolerance`]).
//!
//! A factor or term is m·2^e, m an f32 below 4 in magnitude (or 0), e an integer.
//! Products multiply the m's and add the e's; a sum scales every m to the largest e;
//! only the result is scaled back, by exact powers of two. No product or partial sum
//! overflows unless the result does (then it is ±Inf), and a zero factor makes its
//! term exactly 0 whatever the others are. In f32's normal range this rounds exactly
//! as the plain products and sums do.

/// m·2^e.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) struct Term {
    m: f32,
    e: i32,
}

/// The zero term.
pub(crate) const NONE: Term = Term { m: 0.0, e: 0 };

/// 2^k, exactly, for k in [-126, 126].
fn pow2(k: i32) -> f32 {
    f32::from_bits(((k + 127) as u32) << 23)
}

/// x = m·2^e with e in [-126, 126], |m| < 4.
pub(crate) fn split(x: f32) -> Term {
    let field = ((x.to_bits() >> 23) & 0xff) as i32;
    let e = field.clamp(1, 253) - 127;
    Term { m: x * pow2(-e), e }
}

/// a·b, exactly 0 when either is 0.
pub(crate) fn times(a: Term, b: Term) -> Term {
    let zero = a.m == 0.0 || b.m == 0.0;
    Term {
        m: if zero { 0.0 } else { a.m * b.m },
        e: a.e + b.e,
    }
}

fn top_exponent(t: Term) -> i32 {
    if t.m == 0.0 {
        -100_000
    } else {
        t.e
    }
}

fn in_units(t: Term, top: i32) -> f32 {
    let d = t.e - top;
    let scaled = t.m * pow2(d.clamp(-126, 126));
    if d < -126 {
        0.0
    } else {
        scaled
    }
}

/// ((a + b) + c) + d as an f32 (±Inf when it overflows).
pub(crate) fn sum4(a: Term, b: Term, c: Term, d: Term) -> f32 {
    let top = top_exponent(a)
        .max(top_exponent(b))
        .max(top_exponent(c).max(top_exponent(d)));
    let mut r = ((in_units(a, top) + in_units(b, top)) + in_units(c, top)) + in_units(d, top);
    let mut rest = top;
    for _ in 0..5 {
        let step = rest.clamp(-126, 126);
        r *= pow2(step);
        rest -= step;
    }
    r
}

#[cfg(test)]
mod tests {
    use super::*;

    fn product(f: &[f32]) -> f32 {
        let t = f.iter().fold(split(1.0), |t, &x| times(t, split(x)));
        sum4(t, NONE, NONE, NONE)
    }

    #[test]
    fn products_overflow_only_when_the_result_does() {
        let max = f32::MAX;
        assert_eq!(
            product(&[max, max, 1e-38]),
            (max as f64 * max as f64 * 1e-38f32 as f64) as f32
        );
        assert_eq!(product(&[max, 2.0]), f32::INFINITY);
        assert_eq!(product(&[-max, 2.0]), f32::NEG_INFINITY);
        assert_eq!(product(&[max, max, 0.0]), 0.0);
        assert_eq!(product(&[f32::INFINITY, 0.0]), 0.0);
        assert_eq!(
            product(&[1e-30, 1e-30, 1e30, 1e30]),
            (1e-30f32 as f64 * 1e-30f32 as f64 * 1e30f32 as f64 * 1e30f32 as f64) as f32
        );
    }

    #[test]
    fn normal_range_arithmetic_is_unchanged() {
        let v = [0.3f32, 1.7, 2.5e-3, 4.0e5];
        assert_eq!(product(&v[..3]), (v[0] * v[1]) * v[2]);
        let t = |x: f32| split(x);
        let plain = ((v[0] + v[1] * v[2]) + v[3]) + 1.0;
        let safe = sum4(t(v[0]), times(t(v[1]), t(v[2])), t(v[3]), t(1.0));
        assert_eq!(safe, plain);
    }

    #[test]
    fn sums_keep_the_sign_and_never_make_nan() {
        let max = f32::MAX;
        let s = |a: f32, b: f32| sum4(split(a), split(b), NONE, NONE);
        assert_eq!(s(max, max), f32::INFINITY);
        assert_eq!(s(max, -max), 0.0);
        assert_eq!(s(-max, -max), f32::NEG_INFINITY);
        assert_eq!(s(0.0, 0.0), 0.0);
        assert_eq!(s(1e-45, 0.0), 1e-45);
    }
}
