//! One light's terms at a block of pixels: the shader's `add_light`, and the same
//! arithmetic fused into one vectorisable pass for variants without falloff
//! (`add_light_without_falloff`), and the shader's `falloff`.

// Lane loops index several arrays by the same lane: that is the shape LLVM
// vectorises, and iterators over one of them would hide it.
#![allow(clippy::needless_range_loop)]

use super::math::{
    dot, integer_power_v, neg, normalize_lane, safe_length, safe_normalize, specular_power,
    specular_power_v, splat,
};
use super::pixel::{Pixel, Sums};
use super::{L, V};
use crate::kernel::layout::PackedLight;
use crate::mutants::{self, Mutant};
use crate::plan::{SpecularVariant, SumScheme, VariantKey};

/// The shader's `add_light` for a variant with falloff: one light's weight, δ mask,
/// diffuse and specular terms at every lane, added to `sums`.
///
/// A light that weighs exactly 0 at every surface lane adds exact zeros to every sum,
/// which leaves each sum as it is (the rule culling rests on): skipped, first on the
/// squared distance alone ([`beyond_range`], before L is normalised and the
/// attenuation divided), then on the weight.
#[inline(always)]
pub(super) fn add_light(key: &VariantKey, px: &Pixel, light: &PackedLight, sums: &mut Sums) {
    let lp = light.position;
    // Point lights: position − P; directional lights: the stored direction.
    let mut to_light = [[0.0; L]; 3];
    for k in 0..3 {
        for l in 0..L {
            to_light[k][l] = lp[k] - px.p[k][l] * lp[3];
        }
    }
    if beyond_range(light, to_light, &px.surface) {
        return;
    }
    let ldir = safe_normalize(to_light, at_light_fallback(px.n));
    let w = falloff(light, to_light, ldir);
    let mut weighs = false;
    for l in 0..L {
        weighs |= px.surface[l] & (w[l] != 0.0);
    }
    if !weighs {
        return;
    }
    if key.light_ambient {
        for k in 0..3 {
            for l in 0..L {
                sums.ambient[k][l] += w[l] * light.ambient[k];
            }
        }
    }
    let n_dot_l = dot(px.n, ldir);
    // The δ mask as a factor (1 or 0): w (finite, see `falloff`) times it is w or an
    // exact zero, which adds to a sum as the shader's selected +0 does
    // ([`lit_cosine`]). Reading the colours once, outside the lane loops, and
    // multiplying rather than selecting, keeps each loop straight-line vector code (a
    // colour read inside a lane's `if lit` was a masked gather per channel).
    let mut lit_w = [0.0; L];
    let mut any_lit = false;
    for l in 0..L {
        let f = lit_factor(n_dot_l[l]);
        lit_w[l] = w[l] * f;
        any_lit |= f != 0.0;
    }
    if !any_lit {
        return;
    }
    let (dif, spec) = (light.diffuse, light.specular);
    if key.diffuse {
        for k in 0..3 {
            for l in 0..L {
                sums.diffuse
                    .accumulate(k, l, (lit_w[l] * n_dot_l[l]) * dif[k], key.sums);
            }
        }
    }
    if key.specular != SpecularVariant::None {
        let s = specular_cosine(key.specular, px, ldir, n_dot_l);
        let power = match px.integer_power {
            Some(p) => integer_power_v(s, p),
            None => specular_power_v(s, px.f),
        };
        for k in 0..3 {
            for l in 0..L {
                sums.specular
                    .accumulate(k, l, (lit_w[l] * power[l]) * spec[k], key.sums);
            }
        }
    }
}

/// Whether a light with a finite range lies beyond it at every surface lane, told
/// from the squared distance d² (the sum [`safe_length`] takes the root of) without
/// a root: d² > (r·(1 + 2^-19))², the square formed in f32, is d > r by a margin of
/// more than the roundings. Proof: the threshold, two products each within u of their
/// exact values, is at least r²(1 + 2^-19)²(1 − u)² > r²(1 + 2^-18.1); so
/// sqrt(d²) > r(1 + 2^-19.1) and its rounding, within u below, is above r. The
/// max with the least distance only raises d. Where d² is outside [1e-30, 1e30]
/// `safe_length` takes the scaled form, within a few u of the exact |v|, which d²
/// (within 3u of |v|², or +∞ only when |v|² ≥ f32::MAX(1 − 3u)) bounds the same way
/// with room: above 1e30 the threshold is below d² only for r below 1e15, far below
/// |v|; below 1e-30, r < 1e-15 < the least distance. Then `falloff`'s weight is 0 at
/// every lane it tests, so the light would be skipped there anyway: this only skips it
/// sooner. An infinite or NaN range never skips (the comparison is false).
#[inline(always)]
fn beyond_range(light: &PackedLight, to_light: [V; 3], surface: &[bool; L]) -> bool {
    let r = light.attenuation[3] * (1.0 + RANGE_MARGIN);
    let threshold = r * r;
    let mut within = false;
    for l in 0..L {
        let (x, y, z) = (to_light[0][l], to_light[1][l], to_light[2][l]);
        let d2 = x * x + y * y + z * z;
        within |= surface[l] & !(d2 > threshold);
    }
    !within
}

/// The relative margin of [`beyond_range`]'s threshold: 2^-19, eight ULP of 1.
const RANGE_MARGIN: f32 = 1.0 / (1u32 << 19) as f32;

/// The specular cosine of the variant (before clamping at 0).
#[inline(always)]
fn specular_cosine(model: SpecularVariant, px: &Pixel, ldir: [V; 3], n_dot_l: V) -> V {
    match model {
        SpecularVariant::Phong => dot(px.r_eye, ldir),
        SpecularVariant::PhongLight => {
            let mut r_light = [[0.0; L]; 3];
            for k in 0..3 {
                for l in 0..L {
                    r_light[k][l] = 2.0 * n_dot_l[l] * px.n[k][l] - ldir[k][l];
                }
            }
            dot(r_light, px.e)
        }
        _ => {
            let mut hv = [[0.0; L]; 3];
            for k in 0..3 {
                for l in 0..L {
                    hv[k][l] = px.e[k][l] + ldir[k][l];
                }
            }
            dot(px.n, safe_normalize(hv, blinn_fallback(px.n)))
        }
    }
}

/// The sum scheme of a const generic `SUMS` (0 plain, 1 compensated, 2 blocked: a
/// light's term goes into the block, as it does with compensated blocks).
const fn scheme(sums: u8) -> SumScheme {
    match sums {
        1 => SumScheme::Compensated,
        2 => SumScheme::Blocked,
        _ => SumScheme::Plain,
    }
}

/// [`add_light`] for variants without falloff (w = 1, so `w·x` is `x` exactly),
/// fused into one pass over the lanes that LLVM vectorises. `SPEC` is the shader's
/// SPECULAR code and `SUMS` the sum scheme ([`scheme`]), both fixed at compile time
/// so that every inner loop is straight-line. With an integer exponent the power
/// needs a loop of its own (over the exponent's bits), so the pass stops before it
/// and a second pass adds the specular terms: each sum gets the same terms in the
/// same order either way.
#[inline(always)]
fn add_light_without_falloff<const SPEC: u32, const SUMS: u8>(
    diffuse: bool,
    px: &Pixel,
    light: &PackedLight,
    sums: &mut Sums,
) {
    match direction(&light.position) {
        Some(d) => fused_pass::<SPEC, SUMS, true>(diffuse, px, light, d, sums),
        None => fused_pass::<SPEC, SUMS, false>(diffuse, px, light, [0.0; 3], sums),
    }
}

/// A directional light's unit vector L, normalised once for every lane. At a pixel
/// the shader normalises lp − P·w, which for w = 0 and a finite P (every surface
/// pixel's) is lp exactly but for the sign of a zero component: that changes no bit
/// of an image (N·L, R·L, E + L differ at most in the sign of an exact zero, which
/// the δ mask and `specular_power` both take as not lit), so the culled and `--full`
/// images stay bit for bit the same, and so does the bound. `None` for a point light,
/// and for a direction the shader would replace by its fallback N.
#[inline(always)]
fn direction(lp: &[f32; 4]) -> Option<[f32; 3]> {
    let v = [lp[0], lp[1], lp[2]];
    let m = v[0].abs().max(v[1].abs()).max(v[2].abs());
    (lp[3] == 0.0 && (f32::MIN_POSITIVE..=f32::MAX).contains(&m)).then(|| normalize_lane(v, v))
}

/// One pass of [`add_light_without_falloff`]: `DIR` when the light is directional, with
/// its unit vector `dir`.
#[inline(always)]
fn fused_pass<const SPEC: u32, const SUMS: u8, const DIR: bool>(
    diffuse: bool,
    px: &Pixel,
    light: &PackedLight,
    dir: [f32; 3],
    sums: &mut Sums,
) {
    // Read once, outside the lane loop: a read inside a lane's `if lit` is
    // vectorised as a masked gather per channel.
    let (dif, spec) = (light.diffuse, light.specular);
    let Some(p) = px.integer_power.filter(|_| SPEC != 0) else {
        for l in 0..L {
            let (n_dot_l, s) = lane_geometry::<SPEC, DIR>(px, &light.position, dir, l);
            if diffuse {
                add_diffuse_lane::<SUMS>(sums, l, n_dot_l, dif);
            }
            if SPEC != 0 {
                let power = specular_power(s, px.f[l]) * lit_factor(n_dot_l);
                for k in 0..3 {
                    sums.specular
                        .accumulate(k, l, power * spec[k], scheme(SUMS));
                }
            }
        }
        return;
    };
    let mut cosine = [0.0; L];
    let mut lit = [0.0; L];
    for l in 0..L {
        let (n_dot_l, s) = lane_geometry::<SPEC, DIR>(px, &light.position, dir, l);
        if diffuse {
            add_diffuse_lane::<SUMS>(sums, l, n_dot_l, dif);
        }
        cosine[l] = s;
        lit[l] = lit_factor(n_dot_l);
    }
    let power = integer_power_v(cosine, p);
    for l in 0..L {
        let power = power[l] * lit[l];
        for k in 0..3 {
            sums.specular
                .accumulate(k, l, power * spec[k], scheme(SUMS));
        }
    }
}

/// Lane `l`'s diffuse terms, N·L (δ-masked, [`lit_cosine`]) times the light's `dif`,
/// into the sums of scheme `SUMS`: the same in both of [`fused_pass`]'s loops.
#[inline(always)]
fn add_diffuse_lane<const SUMS: u8>(sums: &mut Sums, l: usize, n_dot_l: f32, dif: [f32; 4]) {
    let c = lit_cosine(n_dot_l);
    for k in 0..3 {
        sums.diffuse.accumulate(k, l, c * dif[k], scheme(SUMS));
    }
}

/// N·L and the specular cosine of variant `SPEC` (0 without specular) at lane `l`
/// for the light at `lp` (w = 1: a point, w = 0: a direction), or with `DIR` for the
/// directional light whose unit vector is `dir`.
#[inline(always)]
fn lane_geometry<const SPEC: u32, const DIR: bool>(
    px: &Pixel,
    lp: &[f32; 4],
    dir: [f32; 3],
    l: usize,
) -> (f32, f32) {
    let (nx, ny, nz) = (px.n[0][l], px.n[1][l], px.n[2][l]);
    let [lx, ly, lz] = if DIR {
        dir
    } else {
        let t = [
            lp[0] - px.p[0][l] * lp[3],
            lp[1] - px.p[1][l] * lp[3],
            lp[2] - px.p[2][l] * lp[3],
        ];
        normalize_lane(t, at_light_fallback_lane([nx, ny, nz]))
    };
    let n_dot_l = nx * lx + ny * ly + nz * lz;
    let (ex, ey, ez) = (px.e[0][l], px.e[1][l], px.e[2][l]);
    let s = match SPEC {
        0 => 0.0,
        1 => px.r_eye[0][l] * lx + px.r_eye[1][l] * ly + px.r_eye[2][l] * lz,
        2 => {
            let (rx, ry, rz) = (
                2.0 * n_dot_l * nx - lx,
                2.0 * n_dot_l * ny - ly,
                2.0 * n_dot_l * nz - lz,
            );
            rx * ex + ry * ey + rz * ez
        }
        _ => {
            // H = safe_normalize(E + L, N) (E = −L gives N).
            let fallback = blinn_fallback_lane([nx, ny, nz]);
            let [hx, hy, hz] = normalize_lane([ex + lx, ey + ly, ez + lz], fallback);
            nx * hx + ny * hy + nz * hz
        }
    };
    (n_dot_l, s)
}

/// N·L where the δ mask lets the light in (N·L > 0), else an exact zero: max(N·L, 0).
/// The shader selects +0 there; a max may give −0, and a term of −0 leaves every sum
/// as +0 does (a sum starts at +0 and, rounding to nearest, never becomes −0), so the
/// images are the same bit for bit. The light colours are finite, so the products
/// with them stay zeros. A max and not a select: LLVM splits the sum's step on a
/// selected term into one pass for the lit lanes and one for the others.
#[inline(always)]
fn lit_cosine(n_dot_l: f32) -> f32 {
    if mutants::on(Mutant::NoDeltaMask) {
        n_dot_l
    } else {
        n_dot_l.max(0.0)
    }
}

/// The δ mask as a factor, 1 or 0: the specular power (finite) times it is the power
/// or +0, for the same reason as [`lit_cosine`].
#[inline(always)]
fn lit_factor(n_dot_l: f32) -> f32 {
    (n_dot_l > 0.0 || mutants::on(Mutant::NoDeltaMask)) as u8 as f32
}

/// [`add_light`] for a variant without falloff, through the fused pass that fits
/// its specular model and sum scheme.
#[inline(always)]
pub(super) fn add_light_fused(key: &VariantKey, px: &Pixel, light: &PackedLight, sums: &mut Sums) {
    use SpecularVariant as S;
    use SumScheme as U;
    let d = key.diffuse;
    match (key.specular, key.sums) {
        (S::None, U::Plain) => add_light_without_falloff::<0, 0>(d, px, light, sums),
        (S::None, U::Compensated) => add_light_without_falloff::<0, 1>(d, px, light, sums),
        (S::None, U::Blocked | U::CompensatedBlocks) => {
            add_light_without_falloff::<0, 2>(d, px, light, sums)
        }
        (S::Phong, U::Plain) => add_light_without_falloff::<1, 0>(d, px, light, sums),
        (S::Phong, U::Compensated) => add_light_without_falloff::<1, 1>(d, px, light, sums),
        (S::Phong, U::Blocked | U::CompensatedBlocks) => {
            add_light_without_falloff::<1, 2>(d, px, light, sums)
        }
        (S::PhongLight, U::Plain) => add_light_without_falloff::<2, 0>(d, px, light, sums),
        (S::PhongLight, U::Compensated) => add_light_without_falloff::<2, 1>(d, px, light, sums),
        (S::PhongLight, U::Blocked | U::CompensatedBlocks) => {
            add_light_without_falloff::<2, 2>(d, px, light, sums)
        }
        (S::Blinn, U::Plain) => add_light_without_falloff::<3, 0>(d, px, light, sums),
        (S::Blinn, U::Compensated) => add_light_without_falloff::<3, 1>(d, px, light, sums),
        (S::Blinn, U::Blocked | U::CompensatedBlocks) => {
            add_light_without_falloff::<3, 2>(d, px, light, sums)
        }
    }
}

/// att · spot · [d ≤ range], as the shader's `falloff`. Each factor is formed on
/// every lane and the range selects after (the same numbers as the shader's
/// early return, in passes LLVM vectorises: a light's models are the same at every
/// lane).
#[inline(always)]
pub(super) fn falloff(light: &PackedLight, to_light: [V; 3], ldir: [V; 3]) -> V {
    let [mx, my, ..] = light.models;
    let a = light.attenuation;
    if mx == 0 && my == 0 && a[3] >= f32::MAX {
        return splat(1.0);
    }
    let mut d = safe_length(to_light);
    for l in 0..L {
        d[l] = d[l].max(1e-6);
    }
    let mut att = [1.0; L];
    match mx {
        // As the shader's `falloff`: the weight stays a finite f32.
        1 => {
            for l in 0..L {
                att[l] = 1.0 / (a[0] + a[1] * d[l] + a[2] * (d[l] * d[l])).max(f32::MIN_POSITIVE);
            }
        }
        2 => {
            for l in 0..L {
                let q = d[l] * a[0];
                let q2 = q * q;
                att[l] = (1.0 - q2 * q2).clamp(0.0, 1.0) / (d[l] * d[l]);
            }
        }
        _ => {}
    }
    let mut spot = [1.0; L];
    if my != 0 {
        let s = light.spot_direction;
        let mut cd = [0.0; L];
        for l in 0..L {
            cd[l] = -(s[0] * ldir[0][l] + s[1] * ldir[1][l] + s[2] * ldir[2][l]);
        }
        if my == 1 {
            for l in 0..L {
                let p = specular_power(cd[l].max(0.0), light.spot[1]);
                spot[l] = if cd[l] < light.spot[0] { 0.0 } else { p };
            }
        } else {
            for l in 0..L {
                let t = (cd[l] * light.spot[0] + light.spot[1]).clamp(0.0, 1.0);
                spot[l] = t * t;
            }
        }
    }
    let mut w = [0.0; L];
    for l in 0..L {
        w[l] = if d[l] > a[3] { 0.0 } else { att[l] * spot[l] };
    }
    w
}

/// What L is for a pixel at a point light: N (the shader's convention).
#[inline(always)]
fn at_light_fallback(n: [V; 3]) -> [V; 3] {
    if mutants::on(Mutant::AtLightNoFallback) {
        [neg(n[0]), neg(n[1]), neg(n[2])]
    } else {
        n
    }
}

#[inline(always)]
fn at_light_fallback_lane(n: [f32; 3]) -> [f32; 3] {
    if mutants::on(Mutant::AtLightNoFallback) {
        n.map(|c| -c)
    } else {
        n
    }
}

/// What H is when E = −L under Blinn: N (the shader's convention).
#[inline(always)]
fn blinn_fallback(n: [V; 3]) -> [V; 3] {
    if mutants::on(Mutant::BlinnNoFallback) {
        [[0.0; L]; 3]
    } else {
        n
    }
}

#[inline(always)]
fn blinn_fallback_lane(n: [f32; 3]) -> [f32; 3] {
    if mutants::on(Mutant::BlinnNoFallback) {
        [0.0; 3]
    } else {
        n
    }
}
