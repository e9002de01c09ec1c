//! One light's terms at a block of pixels: the shader's `add_light`, and the same
//! arithmetic fused into one vectorisable pass for variants without falloff
//! (`add_light_without_falloff`) and, with falloff, for lights without a spot
//! (`add_light_unspotted`, which a unit test holds to the pass-by-pass form bit for
//! bit), and the shader's `falloff`.

// Lane loops index several arrays by the same lane: that is the shape LLVM
// vectorises, and iterators over one of them would hide it.
#![allow(clippy::needless_range_loop)]

use super::math::{
    dot, neg, normalize_lane, power_v, safe_length, safe_normalize, specular_power, splat, Power,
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
/// attenuation divided), then on the weight. A light without a spot, in a block where
/// every lane's d² lies in `safe_length`'s plain range, goes through one fused pass
/// ([`add_light_unspotted`]); any other through [`add_light_passes`]. The same
/// numbers either way.
#[inline(always)]
pub(super) fn add_light(key: &VariantKey, px: &Pixel, light: &PackedLight, sums: &mut Sums) {
    let d2 = squared_lengths(px, &light.position);
    if beyond_range(light, &d2, &px.surface_bits) {
        return;
    }
    match light.models {
        [m @ (1 | 2), 0, ..] if plain_lengths(&d2) => add_light_unspotted(key, m, px, light, sums),
        _ => add_light_passes(key, px, light, sums),
    }
}

/// [`add_light`] pass by pass: L, the shader's `falloff`, the δ mask, then each term.
#[inline(always)]
fn add_light_passes(key: &VariantKey, px: &Pixel, light: &PackedLight, sums: &mut Sums) {
    let lp = light.position;
    // Point lights: position − P; directional lights: the stored direction.
    let mut to_light = [[0.0; L]; 3];
    for k in 0..3 {
        for l in 0..L {
            to_light[k][l] = lp[k] - px.p[k][l] * lp[3];
        }
    }
    let ldir = safe_normalize(to_light, at_light_fallback(px.n));
    let w = falloff(light, to_light, ldir);
    let mut weighs = 0;
    for l in 0..L {
        weighs |= px.surface_bits[l] & (w[l] != 0.0) as u32;
    }
    if weighs == 0 {
        return;
    }
    add_light_ambient(key, light, &w, sums);
    let n_dot_l = dot(px.n, ldir);
    // The δ mask as a factor (1 or 0): w (finite, see `falloff`) times it is w or an
    // exact zero, which adds to a sum as the shader's selected +0 does
    // ([`lit_cosine`]). Reading the colours once, outside the lane loops, and
    // multiplying rather than selecting, keeps each loop straight-line vector code (a
    // colour read inside a lane's `if lit` was a masked gather per channel).
    let mut lit_w = [0.0; L];
    let mut any_lit = 0;
    for l in 0..L {
        let f = lit_factor(n_dot_l[l]);
        lit_w[l] = w[l] * f;
        any_lit |= (f != 0.0) as u32;
    }
    if any_lit == 0 {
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
        let power = power_v(s, &px.f, &px.power);
        for k in 0..3 {
            for l in 0..L {
                sums.specular
                    .accumulate(k, l, (lit_w[l] * power[l]) * spec[k], key.sums);
            }
        }
    }
}

/// The light's ambient part, w times its colour at every lane (when the variant has
/// one).
#[inline(always)]
fn add_light_ambient(key: &VariantKey, light: &PackedLight, w: &V, sums: &mut Sums) {
    if key.light_ambient {
        for k in 0..3 {
            for l in 0..L {
                sums.ambient[k][l] += w[l] * light.ambient[k];
            }
        }
    }
}

/// [`add_light`] for a light without a spot and with attenuation model `att` (1:
/// OpenGL's, 2: glTF's) where d = √d² at every lane: through the fused pass that fits
/// the variant's specular model, sum scheme and the model.
#[inline(always)]
fn add_light_unspotted(
    key: &VariantKey,
    att: u32,
    px: &Pixel,
    light: &PackedLight,
    sums: &mut Sums,
) {
    use SpecularVariant as S;
    use SumScheme as U;
    macro_rules! pass {
        ($spec:literal, $sums:literal) => {
            if att == 1 {
                unspotted_pass::<$spec, $sums, 1>(key, px, light, sums)
            } else {
                unspotted_pass::<$spec, $sums, 2>(key, px, light, sums)
            }
        };
    }
    match (key.specular, key.sums) {
        (S::None, U::Plain) => pass!(0, 0),
        (S::None, U::Compensated) => pass!(0, 1),
        (S::None, U::Blocked | U::CompensatedBlocks) => pass!(0, 2),
        (S::Phong, U::Plain) => pass!(1, 0),
        (S::Phong, U::Compensated) => pass!(1, 1),
        (S::Phong, U::Blocked | U::CompensatedBlocks) => pass!(1, 2),
        (S::PhongLight, U::Plain) => pass!(2, 0),
        (S::PhongLight, U::Compensated) => pass!(2, 1),
        (S::PhongLight, U::Blocked | U::CompensatedBlocks) => pass!(2, 2),
        (S::Blinn, U::Plain) => pass!(3, 0),
        (S::Blinn, U::Compensated) => pass!(3, 1),
        (S::Blinn, U::Blocked | U::CompensatedBlocks) => pass!(3, 2),
    }
}

/// [`add_light_passes`]' arithmetic, lane by lane in one loop that LLVM vectorises
/// whole (the passes come out split into narrower pieces and shuffles), for `SPEC`
/// and `SUMS` as in [`fused_pass`] and attenuation model `ATT`: L by
/// `normalize_lane`, d = √d² (`safe_length` where d² is in its plain range), `falloff`
/// with a spot factor of 1 (att · 1 = att exactly), N·L and the specular cosine as
/// [`fused_pass`] forms them; then the terms, in the same order per sum.
#[inline(always)]
fn unspotted_pass<const SPEC: u32, const SUMS: u8, const ATT: u32>(
    key: &VariantKey,
    px: &Pixel,
    light: &PackedLight,
    sums: &mut Sums,
) {
    let (lp, a) = (light.position, light.attenuation);
    let mut w = [0.0; L];
    let mut lit_w = [0.0; L];
    let mut n_dot_l = [0.0; L];
    let mut cosine = [0.0; L];
    let (mut weighs, mut any_lit) = (0, 0);
    for l in 0..L {
        let t = [
            lp[0] - px.p[0][l] * lp[3],
            lp[1] - px.p[1][l] * lp[3],
            lp[2] - px.p[2][l] * lp[3],
        ];
        let n = [px.n[0][l], px.n[1][l], px.n[2][l]];
        let ldir = normalize_lane(t, at_light_fallback_lane(n));
        let d = (t[0] * t[0] + t[1] * t[1] + t[2] * t[2])
            .sqrt()
            .max(MIN_LIGHT_DISTANCE);
        let att = if ATT == 1 {
            1.0 / (a[0] + a[1] * d + a[2] * (d * d)).max(f32::MIN_POSITIVE)
        } else {
            let q = d * a[0];
            let q2 = q * q;
            (1.0 - q2 * q2).clamp(0.0, 1.0) / (d * d)
        };
        let wl = if d > a[3] { 0.0 } else { att };
        let c = n[0] * ldir[0] + n[1] * ldir[1] + n[2] * ldir[2];
        let f = lit_factor(c);
        weighs |= px.surface_bits[l] & (wl != 0.0) as u32;
        any_lit |= (f != 0.0) as u32;
        w[l] = wl;
        lit_w[l] = wl * f;
        n_dot_l[l] = c;
        cosine[l] = lane_cosine::<SPEC>(px, l, ldir, c);
    }
    if weighs == 0 {
        return;
    }
    add_light_ambient(key, light, &w, sums);
    if any_lit == 0 {
        return;
    }
    let (dif, spec) = (light.diffuse, light.specular);
    if key.diffuse {
        for l in 0..L {
            for k in 0..3 {
                sums.diffuse
                    .accumulate(k, l, (lit_w[l] * n_dot_l[l]) * dif[k], scheme(SUMS));
            }
        }
    }
    if SPEC != 0 {
        let power = power_v(cosine, &px.f, &px.power);
        for l in 0..L {
            for k in 0..3 {
                sums.specular
                    .accumulate(k, l, (lit_w[l] * power[l]) * spec[k], scheme(SUMS));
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
fn beyond_range(light: &PackedLight, d2: &V, surface_bits: &[u32; L]) -> bool {
    let r = light.attenuation[3] * (1.0 + RANGE_MARGIN);
    let threshold = r * r;
    let mut within = 0;
    for l in 0..L {
        // 1 where d² is not above the threshold, NaN included.
        within |= surface_bits[l] & ((d2[l] > threshold) as u32 ^ 1);
    }
    within == 0
}

/// d², to_light · to_light, at every lane for the light at `lp` (to_light as
/// [`add_light_passes`] forms it, summed as [`safe_length`] sums it).
#[inline(always)]
fn squared_lengths(px: &Pixel, lp: &[f32; 4]) -> V {
    let mut d2 = [0.0; L];
    for l in 0..L {
        let t = [
            lp[0] - px.p[0][l] * lp[3],
            lp[1] - px.p[1][l] * lp[3],
            lp[2] - px.p[2][l] * lp[3],
        ];
        d2[l] = t[0] * t[0] + t[1] * t[1] + t[2] * t[2];
    }
    d2
}

/// Whether every lane's d² is in [1e-30, 1e30], where `safe_length` is √d².
#[inline(always)]
fn plain_lengths(d2: &V) -> bool {
    let mut odd = 0;
    for l in 0..L {
        odd |= !((d2[l] >= 1e-30) & (d2[l] <= 1e30)) as u32;
    }
    odd == 0
}

/// The least distance `falloff` takes (the shader's MIN_LIGHT_DISTANCE).
const MIN_LIGHT_DISTANCE: f32 = 1e-6;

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
    if SPEC == 0 || px.power == Power::General {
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
    }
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
    let power = power_v(cosine, &px.f, &px.power);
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
    (n_dot_l, lane_cosine::<SPEC>(px, l, [lx, ly, lz], n_dot_l))
}

/// The specular cosine of variant `SPEC` (0 without specular) at lane `l`, for the
/// unit vector L `ldir` with N·L `n_dot_l`: [`specular_cosine`]'s arithmetic on one
/// lane.
#[inline(always)]
fn lane_cosine<const SPEC: u32>(px: &Pixel, l: usize, ldir: [f32; 3], n_dot_l: f32) -> f32 {
    let (nx, ny, nz) = (px.n[0][l], px.n[1][l], px.n[2][l]);
    let [lx, ly, lz] = ldir;
    let (ex, ey, ez) = (px.e[0][l], px.e[1][l], px.e[2][l]);
    match SPEC {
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
    }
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
        d[l] = d[l].max(MIN_LIGHT_DISTANCE);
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

#[cfg(test)]
mod tests {
    use super::super::pixel::LightSum;
    use super::*;
    use crate::plan::AmbientSource;

    /// A glTF point light of range `r` at the origin (the bench's kind: attenuation
    /// model 2 with 1/r, the range in `attenuation[3]`).
    fn ranged(r: f32) -> PackedLight {
        PackedLight {
            position: [0.0, 0.0, 0.0, 1.0],
            attenuation: [1.0 / r, 0.0, 0.0, r],
            models: [2, 0, 0, 0],
            ..Default::default()
        }
    }

    /// A block of surface pixels with normals `n` whose to_light vectors, for a light
    /// at the origin, are `to_light` (positions −to_light, exactly).
    fn block(n: [V; 3], to_light: [V; 3]) -> Pixel {
        Pixel {
            n,
            p: to_light.map(neg),
            e: n.map(neg),
            r_eye: [n[1], n[2], n[0]],
            f: [12.5; L],
            power: Power::General,
            surface: [true; L],
            surface_bits: [1; L],
        }
    }

    /// `to_light` with lane `l` at distance `d[l]` along a direction of three unequal
    /// components (so that d² has roundings).
    fn at_distances(d: V) -> [V; 3] {
        let u = [0.48f32, -0.6, 0.64];
        let mut v = [[0.0; L]; 3];
        for k in 0..3 {
            for l in 0..L {
                v[k][l] = u[k] * d[l];
            }
        }
        v
    }

    fn d2_of(light: &PackedLight, to_light: [V; 3]) -> V {
        squared_lengths(&block(to_light, to_light), &light.position)
    }

    /// Every skip `beyond_range` makes is one `falloff` confirms (weight 0 at every
    /// lane), from just inside the range to past the margin; and past the margin it
    /// does skip, so that the early test is not idle.
    #[test]
    fn beyond_range_skips_only_where_falloff_is_zero() {
        let surface = [1; L];
        for r in [0.4f32, 1e-3, 3.0, 250.0, 7e10] {
            let light = ranged(r);
            let mut skipped = 0;
            for step in -64i32..=256 {
                // Sixteen neighbouring distances about r·(1 + step·2^-22).
                let base = r * (1.0 + step as f32 * (1.0 / (1u32 << 22) as f32));
                let mut d = [0.0; L];
                for l in 0..L {
                    d[l] = f32::from_bits(base.to_bits() + l as u32);
                }
                let to_light = at_distances(d);
                if beyond_range(&light, &d2_of(&light, to_light), &surface) {
                    skipped += 1;
                    let ldir = safe_normalize(to_light, to_light);
                    let w = falloff(&light, to_light, ldir);
                    assert!(w.iter().all(|&w| w == 0.0), "r = {r}, step {step}: {w:?}");
                } else {
                    assert!(step < 12, "r = {r}: not skipped {step}·2^-22 beyond");
                }
            }
            assert!(skipped > 200, "r = {r}: {skipped} skips");
            // Within the range, and at it, never.
            for d in [r, r * 0.5] {
                let to_light = at_distances([d; L]);
                assert!(!beyond_range(&light, &d2_of(&light, to_light), &surface));
            }
        }
    }

    /// One surface lane within range keeps the light; lanes that are not surfaces
    /// do not; a light without a finite range is never skipped.
    #[test]
    fn beyond_range_looks_at_surface_lanes_only() {
        let light = ranged(1.0);
        let mut d = [2.0f32; L];
        d[5] = 0.5;
        let d2 = d2_of(&light, at_distances(d));
        let mut surface = [1; L];
        assert!(!beyond_range(&light, &d2, &surface));
        surface[5] = 0;
        assert!(beyond_range(&light, &d2, &surface));
        let far = d2_of(&light, at_distances([1e30; L]));
        assert!(beyond_range(&light, &far, &[1; L]));
        for r in [f32::MAX, f32::INFINITY, f32::NAN] {
            let mut light = ranged(1.0);
            light.attenuation[3] = r;
            assert!(!beyond_range(&light, &far, &[1; L]), "range {r}");
        }
    }

    fn zero_sums() -> Sums {
        let sum = || LightSum {
            sum: [[0.0; L]; 3],
            comp: [[0.0; L]; 3],
            block: [[0.0; L]; 3],
        };
        Sums {
            ambient: [[0.0; L]; 3],
            diffuse: sum(),
            specular: sum(),
            open_block: 0,
        }
    }

    fn bits(s: &Sums) -> Vec<u32> {
        let mut out = Vec::new();
        for v in [
            &s.ambient,
            &s.diffuse.sum,
            &s.diffuse.comp,
            &s.diffuse.block,
        ]
        .into_iter()
        .chain([&s.specular.sum, &s.specular.comp, &s.specular.block])
        {
            out.extend(v.iter().flatten().map(|x| x.to_bits()));
        }
        out
    }

    /// `add_light` (the early range test, the fused pass for lights without a spot in
    /// blocks of plain lengths, the passes otherwise) leaves every sum with the bits
    /// `add_light_passes` alone leaves, for every specular model and sum scheme, the
    /// integer and the exp2 power, each attenuation model with and without a range
    /// and a spot, over distances from below the least one to beyond f32's squares;
    /// and the fused pass is taken, and left, often enough to count.
    #[test]
    fn add_light_is_its_passes_bit_for_bit() {
        let mut next = uniform(0x2545_F491_4F6C_DD1D);
        let lights = [
            ([0, 0], [0.0, 0.0, 0.0, f32::INFINITY]),
            ([0, 0], [0.0, 0.0, 0.0, 2.0]),
            ([1, 0], [1.0, 0.1, 1e-31, f32::INFINITY]),
            ([1, 0], [0.5, 0.0, 2.0, 3.0]),
            ([2, 0], [2.5, 0.0, 0.0, 0.4]),
            ([2, 0], [1e-16, 0.0, 0.0, 1e16]),
            ([2, 1], [2.5, 0.0, 0.0, 0.4]),
            ([1, 2], [1.0, 0.0, 1.0, 5.0]),
        ];
        let schemes = [
            SumScheme::Plain,
            SumScheme::Compensated,
            SumScheme::CompensatedBlocks,
        ];
        let models = [
            SpecularVariant::None,
            SpecularVariant::Phong,
            SpecularVariant::PhongLight,
            SpecularVariant::Blinn,
        ];
        let (mut fused, mut other) = (0, 0);
        for (i, (m, attenuation)) in lights.into_iter().enumerate() {
            let light = PackedLight {
                position: [0.0, 0.0, 0.0, 1.0],
                diffuse: [0.7, 0.2, 1.5, 0.0],
                specular: [0.3, 0.9, 0.05, 0.0],
                ambient: [0.01, 0.02, 0.03, 0.0],
                attenuation,
                spot_direction: [0.0, -1.0, 0.0, 0.0],
                spot: [0.5, 0.5, 0.0, 0.0],
                models: [m[0], m[1], 0, 0],
            };
            for b in 0..240 {
                let mut to_light = [[0.0; L]; 3];
                let mut n = [[0.0; L]; 3];
                // Most blocks within one decade of distances (10^-20 .. 10^19), a
                // quarter across all of them.
                let decade = (b * 7 % 39) as f32;
                for l in 0..L {
                    let e = if b % 4 == 0 { next() * 39.0 } else { decade };
                    let d = 10f32.powf(e - 20.0 + next());
                    for k in 0..3 {
                        to_light[k][l] = (next() - 0.5) * d;
                        n[k][l] = next() - 0.5;
                    }
                }
                let mut px = block(safe_normalize(n, n), to_light);
                with_exponents(&mut px, b);
                px.surface_bits[b % L] = 0;
                px.surface[b % L] = false;
                let key = VariantKey {
                    specular: models[(b + i) % 4],
                    diffuse: b % 5 != 0,
                    ambient: true,
                    emission: false,
                    positions: true,
                    sums: schemes[b % 3],
                    falloff: true,
                    light_ambient: b % 3 != 1,
                    falloff_models: crate::plan::falloff_bits::ALL,
                    material: 0,
                    ambient_source: AmbientSource::Constant,
                    culled: true,
                    safe_combine: false,
                    integer_shininess: 0,
                };
                let (mut got, mut want) = (zero_sums(), zero_sums());
                // Twice, so that the second light's terms meet sums that are not 0.
                for _ in 0..2 {
                    add_light(&key, &px, &light, &mut got);
                    add_light_passes(&key, &px, &light, &mut want);
                }
                assert_eq!(bits(&got), bits(&want), "light {i}, block {b}");
                let d2 = squared_lengths(&px, &light.position);
                if m[1] == 0 && m[0] != 0 && plain_lengths(&d2) {
                    fused += 1;
                } else {
                    other += 1;
                }
                assert_eq!(
                    plain_lengths(&d2),
                    d2.iter().all(|d| (1e-30..=1e30).contains(d))
                );
            }
        }
        assert!(fused > 200 && other > 800, "{fused} fused, {other} other");
    }

    /// Numbers in [0, 1) from xorshift64 seeded with `seed` (the same sequence on every
    /// machine).
    fn uniform(seed: u64) -> impl FnMut() -> f32 {
        let mut state = seed;
        move || {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            (state >> 40) as f32 / (1u64 << 24) as f32
        }
    }

    /// Block `b`'s exponents, by `b % 4`: the shared integer 40, the non-integer 12.5
    /// everywhere, or 40 and 12.5 (or 40 and 7) lane by lane, so that each of
    /// [`Power`]'s paths is taken.
    fn with_exponents(px: &mut Pixel, b: usize) {
        let kind = b % 4;
        px.f = match kind {
            0 => [40.0; L],
            1 => [12.5; L],
            2 => std::array::from_fn(|l| if l % 3 == 0 { 12.5 } else { 40.0 }),
            _ => std::array::from_fn(|l| if l % 2 == 0 { 7.0 } else { 40.0 }),
        };
        px.power = Power::of_block(&px.f, &[true; L]);
        let want = [kind == 0, kind == 1, kind >= 2];
        let got = [
            matches!(px.power, Power::Shared(_)),
            px.power == Power::General,
            matches!(px.power, Power::PerLane(_)),
        ];
        assert_eq!(got, want, "block {b}: {:?}", px.power);
    }

    /// The fused pass of variants without falloff adds the same bits as the passes do,
    /// for point and directional lights, whichever path each lane's power takes.
    #[test]
    fn the_pass_without_falloff_is_the_passes_bit_for_bit() {
        let mut next = uniform(0x9E37_79B9_7F4A_7C15);
        let schemes = [
            SumScheme::Plain,
            SumScheme::Compensated,
            SumScheme::CompensatedBlocks,
        ];
        let models = [
            SpecularVariant::None,
            SpecularVariant::Phong,
            SpecularVariant::PhongLight,
            SpecularVariant::Blinn,
        ];
        for position in [[0.0, 0.0, 0.0, 1.0], [0.3, 0.8, -0.52, 0.0]] {
            let light = PackedLight {
                position,
                diffuse: [0.7, 0.2, 1.5, 0.0],
                specular: [0.3, 0.9, 0.05, 0.0],
                attenuation: [0.0, 0.0, 0.0, f32::INFINITY],
                ..Default::default()
            };
            for b in 0..192 {
                let mut to_light = [[0.0; L]; 3];
                let mut n = [[0.0; L]; 3];
                for l in 0..L {
                    let d = 10f32.powf((b % 9) as f32 - 4.0 + next());
                    for k in 0..3 {
                        to_light[k][l] = (next() - 0.5) * d;
                        n[k][l] = next() - 0.5;
                    }
                }
                let mut px = block(safe_normalize(n, n), to_light);
                with_exponents(&mut px, b);
                px.surface_bits[b % L] = 0;
                px.surface[b % L] = false;
                let key = VariantKey {
                    specular: models[b / 4 % 4],
                    diffuse: b % 5 != 0,
                    ambient: true,
                    emission: false,
                    positions: true,
                    sums: schemes[b % 3],
                    falloff: false,
                    light_ambient: false,
                    falloff_models: 0,
                    material: 0,
                    ambient_source: AmbientSource::Constant,
                    culled: false,
                    safe_combine: false,
                    integer_shininess: 0,
                };
                let (mut got, mut want) = (zero_sums(), zero_sums());
                for _ in 0..2 {
                    add_light_fused(&key, &px, &light, &mut got);
                    add_light_passes(&key, &px, &light, &mut want);
                }
                assert_eq!(bits(&got), bits(&want), "light at {position:?}, block {b}");
            }
        }
    }
}
