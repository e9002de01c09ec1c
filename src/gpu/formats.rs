//! The host's decoding of the texel formats illum reads a caller's images in
//! ([`crate::shader::ImageFormat`]), by the conversion rules of the Vulkan
//! specification ("Fixed-Point Data Conversions", "16-Bit Floating-Point Numbers") and
//! the sRGB EOTF of the Khronos Data Format specification. The shader reads every
//! format so that its values are bit for bit these, so a reference computed from
//! these values holds the GPU to the same derived bound as f32 inputs.

/// An 8-bit unorm channel: k / 255, correctly rounded to f32.
pub fn unorm8(k: u8) -> f32 {
    (k as f64 / 255.0) as f32
}

/// An 8-bit sRGB channel: the EOTF of k / 255 in f64, rounded to f32.
pub fn srgb8(k: u8) -> f32 {
    let c = k as f64 / 255.0;
    let linear = if c <= 0.04045 {
        c / 12.92
    } else {
        ((c + 0.055) / 1.055).powf(2.4)
    };
    linear as f32
}

/// An `A2B10G10R10_UNORM_PACK32` texel holding 0.5·n + 0.5 (alpha 0: background) as
/// the normal the shader reads: the integer vector 2k − 1023, which points where
/// 2·(k / 1023) − 1 does; (0, 0, 0) for background.
pub fn rgb10a2_normal(texel: u32) -> [f32; 3] {
    if texel >> 30 == 0 {
        return [0.0; 3];
    }
    [0, 10, 20].map(|shift| (2 * ((texel >> shift) & 1023) as i32 - 1023) as f32)
}

/// Packs a unit normal as 0.5·n + 0.5 into `A2B10G10R10_UNORM_PACK32`, alpha 3
/// (a zero normal: alpha 0), rounding each channel to the nearest code.
pub fn pack_rgb10a2_normal(n: [f32; 3]) -> u32 {
    if n == [0.0; 3] {
        return 0;
    }
    let code = |c: f32| (((c as f64 * 0.5 + 0.5).clamp(0.0, 1.0) * 1023.0).round()) as u32;
    code(n[0]) | code(n[1]) << 10 | code(n[2]) << 20 | 3 << 30
}

/// An IEEE binary16 value as f32 (exact: every f16 is an f32).
pub fn f16_to_f32(h: u16) -> f32 {
    let sign = ((h >> 15) as u32) << 31;
    let exponent = ((h >> 10) & 0x1f) as u32;
    let mantissa = (h & 0x3ff) as u32;
    let bits = match (exponent, mantissa) {
        (0, 0) => sign,
        (0, m) => {
            // Subnormal: m · 2^-24, exact in f32.
            let v = m as f32 * f32::from_bits(0x3380_0000);
            return if sign != 0 { -v } else { v };
        }
        (31, m) => sign | 0x7f80_0000 | (m << 13),
        (e, m) => sign | ((e + 112) << 23) | (m << 13),
    };
    f32::from_bits(bits)
}

/// f32 to binary16, rounded to nearest, ties to even (what a renderer's
/// attachment holds after its shader wrote `x`; overflow gives infinity).
pub fn f32_to_f16(x: f32) -> u16 {
    let bits = x.to_bits();
    let sign = ((bits >> 16) & 0x8000) as u16;
    let a = x.abs();
    if a.is_nan() {
        return sign | 0x7e00;
    }
    // 65520 and above round to infinity.
    if a >= 65520.0 {
        return sign | 0x7c00;
    }
    // Below 2^-14 the spacing is 2^-24: round a / 2^-24 to an integer (exact scaling).
    if a < f32::from_bits(0x3880_0000) {
        let m = (a as f64 * 16_777_216.0).round_ties_even() as u16;
        return sign | m;
    }
    let e = ((a.to_bits() >> 23) as i32) - 127;
    let mantissa = a.to_bits() & 0x7f_ffff;
    // Keep 10 of the 23 mantissa bits, rounding the 13 dropped ones to even.
    let kept = mantissa >> 13;
    let dropped = mantissa & 0x1fff;
    let mut h = (((e + 15) as u32) << 10) | kept;
    if dropped > 0x1000 || (dropped == 0x1000 && kept & 1 == 1) {
        h += 1;
    }
    sign | h as u16
}

#[cfg(test)]
mod tests {
    use super::*;

    /// k / 255 correctly rounded: |f·255 − k| ≤ 255·ulp(f)/2, all exact in f64.
    #[test]
    fn unorm8_is_correctly_rounded() {
        for k in 0..=255u8 {
            let f = unorm8(k);
            let ulp = if f == 0.0 {
                0.0
            } else {
                (f32::from_bits(f.to_bits() + 1) - f) as f64
            };
            assert!(
                (f as f64 * 255.0 - k as f64).abs() <= 255.0 * ulp / 2.0,
                "{k}"
            );
        }
    }

    #[test]
    fn srgb8_is_the_eotf() {
        assert_eq!(srgb8(0), 0.0);
        assert_eq!(srgb8(255), 1.0);
        assert!((srgb8(188) - 0.5029).abs() < 1e-4);
        assert!((1..=255u8).all(|k| srgb8(k) > srgb8(k - 1)));
    }

    #[test]
    fn f16_round_trips() {
        for h in 0..=u16::MAX {
            let x = f16_to_f32(h);
            if x.is_nan() {
                continue;
            }
            assert_eq!(f32_to_f16(x), h, "{h:#x}");
        }
        assert_eq!(f32_to_f16(1.0 + f32::EPSILON), 0x3c00);
        assert_eq!(f32_to_f16(1.0 + 1.0 / 2048.0), 0x3c00, "a tie goes to even");
        assert_eq!(f32_to_f16(1.0 + 3.0 / 2048.0), 0x3c02, "a tie goes to even");
    }

    #[test]
    fn rgb10a2_normals_point_where_the_unorm_value_does() {
        let t = pack_rgb10a2_normal([0.0, 0.6, -0.8]);
        let n = rgb10a2_normal(t);
        let len = n.iter().map(|c| (*c as f64).powi(2)).sum::<f64>().sqrt();
        assert!((n[1] as f64 / len - 0.6).abs() < 2e-3);
        assert!((n[2] as f64 / len + 0.8).abs() < 2e-3);
        assert_eq!(rgb10a2_normal(pack_rgb10a2_normal([0.0; 3])), [0.0; 3]);
    }
}
