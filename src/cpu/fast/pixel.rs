//! One block of pixels, as the shader holds one pixel: `Pixel` and `load_pixel`,
//! the running `Sums` (`LightSum` with `accumulate`, `flush_block`, `total`),
//! `start_sums`, `enter_block` and `finish`, each named after its twin in
//! `shaders/shade.wgsl` and doing the same arithmetic, lane by lane.

// Lane loops index several arrays by the same lane: that is the shape LLVM
// vectorises, and iterators over one of them would hide it.
#![allow(clippy::needless_range_loop)]

use super::math::{dot, safe_normalize, splat, Power};
use super::{lanes, position_lanes, surface_lanes, Inputs, Lanes, L, V};
use crate::cpu::combine::{self, split, times, NONE};
use crate::gbuffer::layer_bits;
use crate::mutants::{self, Mutant};
use crate::plan::{AmbientSource, SpecularVariant, SumScheme, VariantKey, SUM_BLOCK};

/// What the light loop needs of a block's pixels.
pub(super) struct Pixel {
    pub n: [V; 3],
    pub p: [V; 3],
    pub e: [V; 3],
    /// Phong's eye reflection is the same for every light: hoisted.
    pub r_eye: [V; 3],
    pub f: V,
    /// How s^f is taken at each lane: by repeated squaring where the lane's exponent
    /// is a small integer ([`super::math::integer_power_v`]), else exp2(f·log2 s).
    pub power: Power,
    /// Which lanes are surface pixels (the others shade to exactly 0).
    pub surface: [bool; L],
    /// The same as a mask of 1 or 0 per lane: the light loop's tests over surface
    /// lanes or-reduce it, which vectorises (reading the bools there, per light, came
    /// out as sixteen byte loads and mask shifts).
    pub surface_bits: [u32; L],
}

/// The shader's `is_surface` and `load_pixel` for the pixels `at`; `None` when none
/// of them is a surface.
#[inline(always)]
pub(super) fn load_pixel(inp: &Inputs, at: &Lanes) -> Option<Pixel> {
    let key = inp.plan.variant();
    let raw_normal = lanes(inp, inp.normals, at);
    // Background (and padding) lanes have zero normals and shade to exactly 0.
    let mut surface = [false; L];
    for l in 0..L {
        let [x, y, z] = [raw_normal[0][l], raw_normal[1][l], raw_normal[2][l]];
        let m = x.abs().max(y.abs()).max(z.abs());
        surface[l] = l < at.count && m >= f32::MIN_POSITIVE && m.is_finite();
    }
    if !surface.iter().any(|&s| s) {
        return None;
    }
    let n = if mutants::on(Mutant::UnnormalisedNormal) {
        raw_normal
    } else {
        safe_normalize(raw_normal, [splat(0.0), splat(0.0), splat(1.0)])
    };
    let p = if key.positions {
        position_lanes(inp, at)
    } else {
        [[0.0; L]; 3]
    };
    // E = eye − P, both relative to the anchor (−P exactly where the eye is it).
    let eye = inp.params.eye();
    let mut to_eye = [[0.0; L]; 3];
    for k in 0..3 {
        for l in 0..L {
            to_eye[k][l] = eye[k] - p[k][l];
        }
    }
    let e = safe_normalize(to_eye, n);
    let e_dot_n = dot(e, n);
    let mut r_eye = [[0.0; L]; 3];
    for k in 0..3 {
        for l in 0..L {
            r_eye[k][l] = if mutants::on(Mutant::WrongReflection) {
                2.0 * e_dot_n[l] * n[k][l] + e[k][l]
            } else {
                2.0 * e_dot_n[l] * n[k][l] - e[k][l]
            };
        }
    }
    let f = if key.material & layer_bits::SHININESS != 0 && !inp.shininess.is_empty() {
        let [v] = surface_lanes(inp, at, |i| [inp.shininess[i]]);
        v
    } else if key.material & layer_bits::SHININESS != 0 {
        [0.0; L]
    } else {
        splat(inp.params.shininess)
    };
    Some(Pixel {
        n,
        p,
        e,
        r_eye,
        power: Power::of_block(&f, &surface),
        f,
        surface,
        surface_bits: surface.map(u32::from),
    })
}

/// One term's running light sum over the lights, by the variant's scheme.
pub(super) struct LightSum {
    pub sum: [V; 3],
    /// Neumaier's compensation: the rounding errors of the additions (compensated).
    pub comp: [V; 3],
    /// The current block's partial sum (blocked).
    pub block: [V; 3],
}

impl LightSum {
    #[inline(always)]
    fn new() -> LightSum {
        LightSum {
            sum: [[0.0; L]; 3],
            comp: [[0.0; L]; 3],
            block: [[0.0; L]; 3],
        }
    }

    /// Adds one light's term `x` to channel `k` of lane `l` (the shader's
    /// `accumulate`).
    #[inline(always)]
    pub fn accumulate(&mut self, k: usize, l: usize, x: f32, sums: SumScheme) {
        match sums {
            SumScheme::Compensated => {
                // Neumaier; Rust never reassociates or contracts f32 arithmetic.
                let s = self.sum[k][l];
                let t = s + x;
                let (big, small) = if s.abs() >= x.abs() { (s, x) } else { (x, s) };
                self.comp[k][l] += (big - t) + small;
                self.sum[k][l] = t;
            }
            SumScheme::Blocked | SumScheme::CompensatedBlocks => self.block[k][l] += x,
            SumScheme::Plain => self.sum[k][l] += x,
        }
    }

    /// Adds the block's partial sum into the total: plainly, or by Neumaier's step
    /// (compensated blocks), where a zero block changes nothing, not even after the
    /// sum has overflowed (culled lists skip such blocks).
    #[inline(always)]
    fn flush_block(&mut self, sums: SumScheme) {
        for k in 0..3 {
            for l in 0..L {
                let (s, b) = (self.sum[k][l], self.block[k][l]);
                if sums == SumScheme::CompensatedBlocks {
                    let (t, e) = neumaier_block(s, b);
                    self.comp[k][l] += e;
                    self.sum[k][l] = t;
                } else {
                    self.sum[k][l] = s + b;
                }
                self.block[k][l] = 0.0;
            }
        }
    }

    /// The finished sum: (sum + block) + comp, or with compensated blocks the open
    /// block flushed by the same step as the others, then sum + comp.
    #[inline(always)]
    fn total(&self, sums: SumScheme) -> [V; 3] {
        let mut t = [[0.0; L]; 3];
        for k in 0..3 {
            for l in 0..L {
                let (s, b, c) = (self.sum[k][l], self.block[k][l], self.comp[k][l]);
                t[k][l] = if sums == SumScheme::CompensatedBlocks {
                    let (f, e) = neumaier_block(s, b);
                    f + (c + e)
                } else {
                    (s + b) + c
                };
            }
        }
        t
    }
}

/// One Neumaier step adding block sum `b` to the total `s`: the rounded sum and its
/// rounding error (the shader's `flush_block` with COMPENSATED_BLOCKS). A zero block
/// gives (s, 0), also when `s` is infinite, where the step would give NaN.
#[inline(always)]
fn neumaier_block(s: f32, b: f32) -> (f32, f32) {
    let t = s + b;
    let (big, small) = if s.abs() >= b.abs() { (s, b) } else { (b, s) };
    (t, if b == 0.0 { 0.0 } else { (big - t) + small })
}

/// The running light sums of a block's pixels.
pub(super) struct Sums {
    pub ambient: [V; 3],
    pub diffuse: LightSum,
    pub specular: LightSum,
    /// The block of the scene's light index that the partial sums hold (blocked).
    pub open_block: usize,
}

/// The shader's `start_sums` (the CPU shades every light in one pass, so the
/// constant ambient light is always in).
#[inline(always)]
pub(super) fn start_sums(inp: &Inputs) -> Sums {
    let a = inp.params.ambient;
    Sums {
        ambient: [splat(a[0]), splat(a[1]), splat(a[2])],
        diffuse: LightSum::new(),
        specular: LightSum::new(),
        open_block: 0,
    }
}

/// Before the light whose index in the scene is `index` (blocked): ends the open
/// block when `index` lies in a later one. Blocks are fixed runs of the scene's light
/// index, not of list positions, so a plan that leaves lights out and a culled list
/// make the same partial sums as the whole list: a light left out adds an exact zero
/// to a sum that is never −0, and a skipped block's partial sum is +0, whose flush
/// leaves the total as it was.
#[inline(always)]
pub(super) fn enter_block(key: &VariantKey, index: usize, sums: &mut Sums) {
    let block = index / SUM_BLOCK as usize;
    if key.blocked() && block != sums.open_block {
        sums.diffuse.flush_block(key.sums);
        sums.specular.flush_block(key.sums);
        sums.open_block = block;
    }
}

/// Combines the sums with the material terms, overflow-safe as the shader's
/// `finish` (see [`crate::cpu::combine`]).
#[inline(always)]
pub(super) fn finish(inp: &Inputs, px: &Pixel, sums: &Sums, at: &Lanes) -> [[f32; 3]; L] {
    let key = inp.plan.variant();
    let p = &inp.params;
    let diffuse_sum = sums.diffuse.total(key.sums);
    let specular_sum = sums.specular.total(key.sums);
    let c_obj = if key.diffuse || key.ambient {
        lanes(inp, inp.albedo, at)
    } else {
        [[1.0; L]; 3]
    };
    // Unscaled coefficients: `scale` enters the overflow-safe combination.
    let layer = |bit: u8, idx: usize, fallback: [f32; 4]| -> [V; 3] {
        if key.material & bit != 0 {
            lanes(inp, inp.layers[idx], at)
        } else {
            [splat(fallback[0]), splat(fallback[1]), splat(fallback[2])]
        }
    };
    let kd = layer(layer_bits::KD, 0, p.kd);
    let ks = layer(layer_bits::KS, 1, p.ks);
    let k_amb = match key.ambient_source {
        AmbientSource::Constant => [
            splat(p.k_ambient[0]),
            splat(p.k_ambient[1]),
            splat(p.k_ambient[2]),
        ],
        AmbientSource::KdLayer => layer(layer_bits::KD, 0, p.kd),
        AmbientSource::KaLayer => layer(layer_bits::KA, 2, p.k_ambient),
    };
    let ke = layer(layer_bits::EMISSION, 3, p.emission);
    let scale = [0, 1, 2].map(|k| split(p.scale[k]));
    let mut out = [[0.0f32; 3]; L];
    for l in 0..L {
        if !px.surface[l] {
            continue;
        }
        for k in 0..3 {
            // The plain products and sums first: finite, they are exactly what the
            // overflow-safe combination gives (no intermediate overflowed, and in
            // f32's normal range the two round alike). Only a non-finite one, rare
            // and a predictable branch in this scalar loop, is redone safely.
            let mut c = 0.0f32;
            if key.emission {
                c += ke[k][l];
            }
            if key.ambient {
                c += (k_amb[k][l] * p.scale[2]) * c_obj[k][l] * sums.ambient[k][l];
            }
            if key.diffuse {
                c += (kd[k][l] * p.scale[0]) * c_obj[k][l] * diffuse_sum[k][l];
            }
            if key.specular != SpecularVariant::None {
                c += (ks[k][l] * p.scale[1]) * specular_sum[k][l];
            }
            out[l][k] = if c.is_finite() {
                c
            } else {
                safe_channel(
                    &key,
                    scale,
                    [ke[k][l], k_amb[k][l], c_obj[k][l], sums.ambient[k][l]],
                    [kd[k][l], diffuse_sum[k][l], ks[k][l], specular_sum[k][l]],
                )
            };
        }
    }
    out
}

/// One channel by the overflow-safe combination (`combine`), the shader's `finish`:
/// `a` = emission, K_amb, c_obj, ambient sum; `b` = kd, diffuse sum, ks, specular sum.
#[cold]
fn safe_channel(key: &VariantKey, scale: [combine::Term; 3], a: [f32; 4], b: [f32; 4]) -> f32 {
    let [ke, k_amb, c_obj, amb] = a;
    let [kd, dsum, ks, ssum] = b;
    let before = if key.emission { split(ke) } else { NONE };
    let ambient = if key.ambient {
        times(
            times(times(split(k_amb), scale[2]), split(c_obj)),
            split(amb),
        )
    } else {
        NONE
    };
    let diffuse = if key.diffuse {
        times(times(times(split(kd), scale[0]), split(c_obj)), split(dsum))
    } else {
        NONE
    };
    let specular = if key.specular != SpecularVariant::None {
        times(times(split(ks), scale[1]), split(ssum))
    } else {
        NONE
    };
    combine::sum4(before, ambient, diffuse, specular)
}
