//! The fast CPU backend: f32, sixteen pixels (one tile row) at a time in
//! structure-of-arrays lanes, every core, the widest vector instructions the CPU has
//! (picked at run time).
//!
//! Every lane loop is branch-free arithmetic, so that LLVM vectorises it: normalising
//! scales by a power of two found with bit operations (no rarely taken branch), and
//! `exp2` rounds with an added constant (Rust's saturating float-to-int `as` does not
//! vectorise).
//!
//! It follows the same [`Plan`] as the GPU (terms, channels, lights, tile lists) and
//! the same conventions: it reads the G-buffer in place by the rules the GPU's buffers
//! are filled by (`gpu::pack::surface_value`, eye-relative positions) and shades the
//! same prescaled lights, with the shader's formulas. `pow` is exp2(f·log2 s) with polynomial log2 and exp2 accurate
//! to a few ULP, inside the bound of [`crate::tolerance`].

// Lane loops index several arrays by the same lane: that is the shape LLVM
// vectorises, and iterators over one of them would hide it.
#![allow(clippy::needless_range_loop)]

use std::time::Instant;

use glam::DVec3;
use multiversion::multiversion;

use super::combine;
use crate::backend::{Backend, BackendKind, FastCpu, Run, Timings};
use crate::cull::{TileLists, TILE};
use crate::error::Result;
use crate::gbuffer::{layer_bits, GBuffer, Image, PixelClass};
use crate::kernel::layout::{PackedLight, PackedParams};
use crate::kernel::pack;
use crate::mutants::{self, Mutant};
use crate::plan::{AmbientSource, Plan, SpecularVariant};
use crate::scene::Scene;

/// Lanes per block: a tile row; 512-bit vectors on AVX-512, two 256-bit ones on AVX2.
const L: usize = 16;
type V = [f32; L];

/// Everything a block needs. The channels are the G-buffer's own (nothing is copied):
/// a block reads its lanes the way `gpu::upload` fills the GPU's buffers (0 for a
/// pixel that is not a surface or a channel that is absent, positions made
/// eye-relative in f64).
struct Inputs<'a> {
    width: u32,
    height: u32,
    classes: &'a [PixelClass],
    normals: &'a [[f32; 3]],
    /// Empty when the plan does not read positions.
    positions: &'a [[f32; 3]],
    eye: DVec3,
    albedo: &'a [[f32; 3]],
    layers: [&'a [[f32; 3]]; 4],
    shininess: &'a [f32],
    lights: &'a [PackedLight],
    params: PackedParams,
    plan: &'a Plan,
}

/// `data` when `wanted`, else (and when absent) empty.
fn channel(wanted: bool, data: Option<&[[f32; 3]]>) -> &[[f32; 3]] {
    match data {
        Some(d) if wanted => d,
        _ => &[],
    }
}

/// Shades `g` under `scene` as `plan` says.
pub fn shade(scene: &Scene, g: &GBuffer, plan: &Plan) -> Result<Run> {
    plan.check(scene, g)?;
    let t = Instant::now();
    let n = g.pixel_count();
    let key = plan.variant();
    let classes = g.classes();
    let m = g.materials();
    let bits = key.material;
    let prescale = pack::Prescale::of(scene, plan);
    let lights = pack::lights(scene, plan, prescale);
    let params = pack::params(scene, plan, prescale);
    let prepare_ms = t.elapsed().as_secs_f64() * 1e3;

    let inputs = Inputs {
        width: g.width(),
        height: g.height(),
        classes,
        normals: g.normals(),
        positions: channel(plan.reads_positions(), g.positions()),
        eye: DVec3::from_array(scene.eye),
        albedo: channel(plan.reads_albedo(), g.albedo()),
        layers: [
            channel(bits & layer_bits::KD != 0, m.kd.as_deref()),
            channel(bits & layer_bits::KS != 0, m.ks.as_deref()),
            channel(bits & layer_bits::KA != 0, m.ka.as_deref()),
            channel(bits & layer_bits::EMISSION != 0, m.emission.as_deref()),
        ],
        shininess: match m.shininess.as_deref() {
            Some(d) if bits & layer_bits::SHININESS != 0 => d,
            _ => &[],
        },
        lights: &lights,
        params,
        plan,
    };
    let tiles = plan.tiles();
    let t = Instant::now();
    let mut out = vec![[0.0f32; 3]; n];
    let tiles_x = g.width().div_ceil(TILE);
    let tile_rows = g.height().div_ceil(TILE) as usize;
    let threads = std::thread::available_parallelism().map_or(1, |n| n.get());
    // Tile rows are dealt out round-robin by an atomic counter: rows differ in cost.
    let next = std::sync::atomic::AtomicUsize::new(0);
    let row_pixels = (TILE * g.width()) as usize;
    let chunks: Vec<std::sync::Mutex<&mut [[f32; 3]]>> = out
        .chunks_mut(row_pixels)
        .map(std::sync::Mutex::new)
        .collect();
    std::thread::scope(|s| {
        for _ in 0..threads {
            s.spawn(|| loop {
                let ty = next.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
                if ty >= tile_rows {
                    break;
                }
                let mut rows = chunks[ty].lock().unwrap_or_else(|p| p.into_inner());
                for tx in 0..tiles_x {
                    shade_tile(&inputs, tiles, tx, ty as u32, &mut rows);
                }
            });
        }
    });
    drop(chunks);
    let compute_ms = t.elapsed().as_secs_f64() * 1e3;
    let pixel_lights = tiles.map_or(n as u64 * lights.len() as u64, |t| t.pixel_lights);
    Ok(Run {
        image: Image {
            width: g.width(),
            height: g.height(),
            pixels: out,
        },
        backend: BackendKind::Cpu,
        device: FastCpu.device_name(),
        variant: Some(key),
        lights: lights.len(),
        pixel_lights,
        dispatches: 1,
        light_loop: None,
        timings: Timings {
            upload: prepare_ms,
            compute: compute_ms,
            total: prepare_ms + compute_ms,
            ..Default::default()
        },
    })
}

/// One 16×16 tile, a block of sixteen pixels per row.
fn shade_tile(inp: &Inputs, tiles: Option<&TileLists>, tx: u32, ty: u32, rows: &mut [[f32; 3]]) {
    let all: Vec<u32>;
    let list: &[u32] = match tiles {
        Some(t) => {
            let [first, count] = t.ranges[(ty * t.tiles_x + tx) as usize];
            &t.indices[first as usize..(first + count) as usize]
        }
        None => {
            all = (0..inp.lights.len() as u32).collect();
            &all
        }
    };
    let x0 = tx * TILE;
    let x1 = (x0 + TILE).min(inp.width);
    for y in ty * TILE..((ty + 1) * TILE).min(inp.height) {
        let mut x = x0;
        while x < x1 {
            let count = ((x1 - x) as usize).min(L);
            let first = (y * inp.width + x) as usize;
            let block = shade_block(inp, list, first, count);
            let local = ((y - ty * TILE) * inp.width + x) as usize;
            rows[local..local + count].copy_from_slice(&block[..count]);
            x += count as u32;
        }
    }
}

#[inline(always)]
fn splat(v: f32) -> V {
    [v; L]
}

/// `count` lanes of a per-pixel channel from `first`, by `pack::surface_value`'s
/// rule (0 for a pixel that is not a surface), and 0 past `count`.
fn surface_lanes<const C: usize>(
    inp: &Inputs,
    first: usize,
    count: usize,
    value: impl Fn(usize) -> [f32; C],
) -> [V; C] {
    let mut v = [[0.0; L]; C];
    for l in 0..count {
        let x = pack::surface_value(inp.classes, first + l, || value(first + l));
        for k in 0..C {
            v[k][l] = x[k];
        }
    }
    v
}

/// The lanes of a normal or RGB channel; an absent channel is 0 (as
/// `gpu::pack::fill_rgb` leaves it).
fn lanes(inp: &Inputs, src: &[[f32; 3]], first: usize, count: usize) -> [V; 3] {
    if src.is_empty() {
        return [[0.0; L]; 3];
    }
    surface_lanes(inp, first, count, |i| src[i])
}

/// Eye-relative positions, as `gpu::pack::fill_positions` writes them.
fn position_lanes(inp: &Inputs, first: usize, count: usize) -> [V; 3] {
    if inp.positions.is_empty() {
        return [[0.0; L]; 3];
    }
    surface_lanes(inp, first, count, |i| {
        pack::eye_relative(inp.positions[i], inp.eye)
    })
}

/// Shades `count` (≤ L) consecutive pixels from `first`.
#[multiversion(targets("x86_64+avx512f+avx512vl+fma", "x86_64+avx2+fma"))]
fn shade_block(inp: &Inputs, list: &[u32], first: usize, count: usize) -> [[f32; 3]; L] {
    let key = inp.plan.variant();
    let p = &inp.params;
    let mut n = lanes(inp, inp.normals, first, count);
    // Background (and padding) lanes have zero normals and shade to exactly 0.
    let mut surface = [false; L];
    for l in 0..L {
        let m = n[0][l].abs().max(n[1][l].abs()).max(n[2][l].abs());
        surface[l] = l < count && m >= f32::MIN_POSITIVE && m.is_finite();
    }
    if !surface.iter().any(|&s| s) {
        return [[0.0; 3]; L];
    }
    let fallback_n = [[0.0; L], [0.0; L], [1.0; L]];
    if !mutants::on(Mutant::UnnormalisedNormal) {
        n = safe_normalize(n, fallback_n);
    }
    let pos = if key.positions {
        position_lanes(inp, first, count)
    } else {
        [[0.0; L]; 3]
    };
    let e = safe_normalize([neg(pos[0]), neg(pos[1]), neg(pos[2])], n);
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
    let f: V = if key.material & layer_bits::SHININESS != 0 {
        if inp.shininess.is_empty() {
            [0.0; L]
        } else {
            let [v] = surface_lanes(inp, first, count, |i| [inp.shininess[i]]);
            v
        }
    } else {
        splat(p.shininess)
    };

    let mut amb = [
        splat(p.ambient[0]),
        splat(p.ambient[1]),
        splat(p.ambient[2]),
    ];
    let mut dsum = [[0.0f32; L]; 3];
    let mut ssum = [[0.0f32; L]; 3];
    let mut dcomp = [[0.0f32; L]; 3];
    let mut scomp = [[0.0f32; L]; 3];
    // Blocked sums gather SUM_BLOCK lights in (dblock, sblock) before adding them in.
    let mut dblock = [[0.0f32; L]; 3];
    let mut sblock = [[0.0f32; L]; 3];
    let list = if mutants::on(Mutant::DroppedLight) && !list.is_empty() {
        &list[..list.len() - 1]
    } else {
        list
    };
    for (k, &li) in list.iter().enumerate() {
        if key.blocked() && k > 0 && k % crate::plan::SUM_BLOCK as usize == 0 {
            flush(&mut dsum, &mut dblock);
            flush(&mut ssum, &mut sblock);
        }
        let (dtarget, starget) = if key.blocked() {
            (&mut dblock, &mut sblock)
        } else {
            (&mut dsum, &mut ssum)
        };
        let light = &inp.lights[li as usize];
        let lp = light.position;
        // The common case, fused into one vectorisable pass over the lanes: no falloff.
        if !key.falloff {
            let mut st = Lanes {
                n: &n,
                p: &pos,
                e: &e,
                r_eye: &r_eye,
                f: &f,
                dsum: dtarget,
                ssum: starget,
                dcomp: &mut dcomp,
                scomp: &mut scomp,
            };
            let spec = key.specular.shader_code();
            match (spec, key.compensated(), key.diffuse) {
                (0, false, _) => fast_light::<0, false>(&mut st, light, key.diffuse),
                (0, true, _) => fast_light::<0, true>(&mut st, light, key.diffuse),
                (1, false, _) => fast_light::<1, false>(&mut st, light, key.diffuse),
                (1, true, _) => fast_light::<1, true>(&mut st, light, key.diffuse),
                (2, false, _) => fast_light::<2, false>(&mut st, light, key.diffuse),
                (2, true, _) => fast_light::<2, true>(&mut st, light, key.diffuse),
                (_, false, _) => fast_light::<3, false>(&mut st, light, key.diffuse),
                (_, true, _) => fast_light::<3, true>(&mut st, light, key.diffuse),
            }
            continue;
        }
        let mut to_light = [[0.0; L]; 3];
        for k in 0..3 {
            for l in 0..L {
                to_light[k][l] = lp[k] - pos[k][l] * lp[3];
            }
        }
        let ldir = safe_normalize(to_light, at_light_fallback(n));
        let w = if key.falloff {
            let w = falloff(light, to_light, ldir);
            if key.light_ambient {
                for k in 0..3 {
                    for l in 0..L {
                        amb[k][l] += w[l] * light.ambient[k];
                    }
                }
            }
            w
        } else {
            splat(1.0)
        };
        let ndl = dot(n, ldir);
        let mut lit = [false; L];
        for l in 0..L {
            lit[l] = ndl[l] > 0.0 || mutants::on(Mutant::NoDeltaMask);
        }
        if !lit.iter().any(|&b| b) {
            continue;
        }
        if key.diffuse {
            let mut factor = [0.0; L];
            for l in 0..L {
                factor[l] = w[l] * ndl[l];
            }
            let t = masked_terms(&lit, &factor, light.diffuse);
            accumulate(dtarget, &mut dcomp, t, key.compensated());
        }
        if key.specular != SpecularVariant::None {
            let s: V = match key.specular {
                SpecularVariant::Phong => dot(r_eye, ldir),
                SpecularVariant::PhongLight => {
                    let mut r = [[0.0; L]; 3];
                    for k in 0..3 {
                        for l in 0..L {
                            r[k][l] = 2.0 * ndl[l] * n[k][l] - ldir[k][l];
                        }
                    }
                    dot(r, e)
                }
                _ => {
                    let mut hv = [[0.0; L]; 3];
                    for k in 0..3 {
                        for l in 0..L {
                            hv[k][l] = e[k][l] + ldir[k][l];
                        }
                    }
                    dot(n, safe_normalize(hv, blinn_fallback(n)))
                }
            };
            let pw = specular_power_v(s, f);
            let mut factor = [0.0; L];
            for l in 0..L {
                factor[l] = w[l] * pw[l];
            }
            let t = masked_terms(&lit, &factor, light.specular);
            accumulate(starget, &mut scomp, t, key.compensated());
        }
    }
    flush(&mut dsum, &mut dblock);
    flush(&mut ssum, &mut sblock);
    for k in 0..3 {
        for l in 0..L {
            dsum[k][l] += dcomp[k][l];
            ssum[k][l] += scomp[k][l];
        }
    }

    let mut out = [[0.0f32; 3]; L];
    let c_obj = if key.diffuse || key.ambient {
        lanes(inp, inp.albedo, first, count)
    } else {
        [[1.0; L]; 3]
    };
    // Unscaled coefficients: `scale` enters the overflow-safe combination.
    let layer = |bit: u8, idx: usize, fallback: [f32; 4]| -> [V; 3] {
        if key.material & bit != 0 {
            lanes(inp, inp.layers[idx], first, count)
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
    let scale = [0, 1, 2].map(|k| combine::split(p.scale[k]));
    for l in 0..L {
        if !surface[l] {
            continue;
        }
        for k in 0..3 {
            use combine::{split, times, NONE};
            let before = if key.emission { split(ke[k][l]) } else { NONE };
            let ambient = if key.ambient {
                let k_amb = times(split(k_amb[k][l]), scale[2]);
                times(times(k_amb, split(c_obj[k][l])), split(amb[k][l]))
            } else {
                NONE
            };
            let diffuse = if key.diffuse {
                let kd = times(split(kd[k][l]), scale[0]);
                times(times(kd, split(c_obj[k][l])), split(dsum[k][l]))
            } else {
                NONE
            };
            let specular = if key.specular != SpecularVariant::None {
                times(times(split(ks[k][l]), scale[1]), split(ssum[k][l]))
            } else {
                NONE
            };
            out[l][k] = combine::sum4(before, ambient, diffuse, specular);
        }
    }
    out
}

/// The per-pixel state the fused light pass reads and accumulates into.
struct Lanes<'a> {
    n: &'a [V; 3],
    p: &'a [V; 3],
    e: &'a [V; 3],
    r_eye: &'a [V; 3],
    f: &'a V,
    dsum: &'a mut [V; 3],
    ssum: &'a mut [V; 3],
    dcomp: &'a mut [V; 3],
    scomp: &'a mut [V; 3],
}

#[inline(always)]
fn add_to(sum: &mut f32, comp: &mut f32, x: f32, compensated: bool) {
    let s = *sum;
    let t = s + x;
    if compensated {
        let (big, small) = if s.abs() >= x.abs() { (s, x) } else { (x, s) };
        *comp += (big - t) + small;
    }
    *sum = t;
}

/// One light on every lane, the shader's arithmetic, branch-free so that it
/// vectorises. `SPEC` is the shader's SPECULAR code.
#[inline(always)]
fn fast_light<const SPEC: u32, const COMP: bool>(
    st: &mut Lanes,
    light: &PackedLight,
    diffuse: bool,
) {
    let lp = light.position;
    for l in 0..L {
        let (nx, ny, nz) = (st.n[0][l], st.n[1][l], st.n[2][l]);
        let t = [
            lp[0] - st.p[0][l] * lp[3],
            lp[1] - st.p[1][l] * lp[3],
            lp[2] - st.p[2][l] * lp[3],
        ];
        let [fx, fy, fz] = at_light_fallback_lane([nx, ny, nz]);
        let [lx, ly, lz] = normalize_lane(t, [fx, fy, fz]);
        let ndl = nx * lx + ny * ly + nz * lz;
        let lit = ndl > 0.0 || mutants::on(Mutant::NoDeltaMask);
        if diffuse {
            for k in 0..3 {
                let t = if lit { ndl * light.diffuse[k] } else { 0.0 };
                add_to(&mut st.dsum[k][l], &mut st.dcomp[k][l], t, COMP);
            }
        }
        if SPEC != 0 {
            let (ex, ey, ez) = (st.e[0][l], st.e[1][l], st.e[2][l]);
            let s = match SPEC {
                1 => st.r_eye[0][l] * lx + st.r_eye[1][l] * ly + st.r_eye[2][l] * lz,
                2 => {
                    let (rx, ry, rz) = (
                        2.0 * ndl * nx - lx,
                        2.0 * ndl * ny - ly,
                        2.0 * ndl * nz - lz,
                    );
                    rx * ex + ry * ey + rz * ez
                }
                _ => {
                    // As the shader: H = safe_normalize(E + L, N) (E = −L gives N).
                    let fallback = blinn_fallback_lane([nx, ny, nz]);
                    let [hx, hy, hz] = normalize_lane([ex + lx, ey + ly, ez + lz], fallback);
                    nx * hx + ny * hy + nz * hz
                }
            };
            let pw = specular_power(s, st.f[l]);
            for k in 0..3 {
                let t = if lit { pw * light.specular[k] } else { 0.0 };
                add_to(&mut st.ssum[k][l], &mut st.scomp[k][l], t, COMP);
            }
        }
    }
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

#[inline(always)]
fn neg(v: V) -> V {
    let mut o = [0.0; L];
    for l in 0..L {
        o[l] = -v[l];
    }
    o
}

#[inline(always)]
fn dot(a: [V; 3], b: [V; 3]) -> V {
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
fn normalize_lane(v: [f32; 3], fallback: [f32; 3]) -> [f32; 3] {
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
fn safe_normalize(v: [V; 3], fallback: [V; 3]) -> [V; 3] {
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

/// Adds a block's partial sums into the total and empties the block.
#[inline(always)]
fn flush(sum: &mut [V; 3], block: &mut [V; 3]) {
    for k in 0..3 {
        for l in 0..L {
            sum[k][l] += block[k][l];
            block[k][l] = 0.0;
        }
    }
}

/// factor · weight per lane where `lit`, else 0: one light's term.
#[inline(always)]
fn masked_terms(lit: &[bool; L], factor: &V, weight: [f32; 4]) -> [V; 3] {
    let mut t = [[0.0; L]; 3];
    for k in 0..3 {
        for l in 0..L {
            t[k][l] = if lit[l] { factor[l] * weight[k] } else { 0.0 };
        }
    }
    t
}

#[inline(always)]
fn accumulate(sum: &mut [V; 3], comp: &mut [V; 3], x: [V; 3], compensated: bool) {
    for k in 0..3 {
        for l in 0..L {
            let s = sum[k][l];
            let t = s + x[k][l];
            if compensated {
                // Neumaier; Rust never reassociates or contracts f32 arithmetic.
                let (big, small) = if s.abs() >= x[k][l].abs() {
                    (s, x[k][l])
                } else {
                    (x[k][l], s)
                };
                comp[k][l] += (big - t) + small;
            }
            sum[k][l] = t;
        }
    }
}

/// att · spot · [d ≤ range], as the shader's `falloff`.
#[inline(always)]
fn falloff(light: &PackedLight, to_light: [V; 3], ldir: [V; 3]) -> V {
    let [mx, my, ..] = light.models;
    let a = light.attenuation;
    if mx == 0 && my == 0 && a[3] >= f32::MAX {
        return splat(1.0);
    }
    let mut w = [0.0; L];
    for l in 0..L {
        let v = [to_light[0][l], to_light[1][l], to_light[2][l]];
        let d = safe_length(v).max(1e-6);
        if d > a[3] {
            continue;
        }
        let att = match mx {
            // As the shader's `falloff`: the weight stays a finite f32.
            1 => 1.0 / (a[0] + a[1] * d + a[2] * (d * d)).max(f32::MIN_POSITIVE),
            2 => {
                let q = d * a[0];
                let q2 = q * q;
                (1.0 - q2 * q2).clamp(0.0, 1.0) / (d * d)
            }
            _ => 1.0,
        };
        let s = light.spot_direction;
        let cd = -(s[0] * ldir[0][l] + s[1] * ldir[1][l] + s[2] * ldir[2][l]);
        let spot = match my {
            1 => {
                if cd < light.spot[0] {
                    0.0
                } else {
                    specular_power(cd.max(0.0), light.spot[1])
                }
            }
            2 => {
                let t = (cd * light.spot[0] + light.spot[1]).clamp(0.0, 1.0);
                t * t
            }
            _ => 1.0,
        };
        w[l] = att * spot;
    }
    w
}

fn safe_length(v: [f32; 3]) -> f32 {
    let d = v[0] * v[0] + v[1] * v[1] + v[2] * v[2];
    if (1e-30..=1e30).contains(&d) {
        return d.sqrt();
    }
    let m = v[0].abs().max(v[1].abs()).max(v[2].abs());
    if m < f32::MIN_POSITIVE {
        return 0.0;
    }
    let s = [v[0] / m, v[1] / m, v[2] / m];
    m * (s[0] * s[0] + s[1] * s[1] + s[2] * s[2]).sqrt()
}

/// [`specular_power`] on every lane at once.
#[inline(always)]
fn specular_power_v(s: V, f: V) -> V {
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
fn specular_power(s: f32, f: f32) -> f32 {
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
