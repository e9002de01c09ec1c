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
//! are filled by ([`pack::surface_value`], eye-relative positions) and shades the
//! same packed, prescaled lights ([`crate::kernel`]). It mirrors `shaders/shade.wgsl`
//! function by function, with the same names: `load_pixel`, `start_sums`,
//! `add_light` (and its fused forms: for variants without falloff, and for lights
//! without a spot), `accumulate`,
//! `enter_block`, `finish` (`pixel.rs`, `light.rs`), and `safe_normalize`,
//! `safe_length`, `specular_power`, `falloff` (`math.rs`, `light.rs`). `pow` is
//! exp2(f·log2 s) with polynomial log2 and exp2 accurate to a few ULP, or, at a
//! pixel whose exponent is an integer up to 512, repeated squaring
//! (`integer_power_v`, more accurate and cheaper; one chain for a block that shares
//! the exponent); both inside the bound of [`crate::tolerance`]. Each pixel's path is
//! its own exponent's, whatever shares its block: culled blocks group other pixels.

// Lane loops index several arrays by the same lane: that is the shape LLVM
// vectorises, and iterators over one of them would hide it.
#![allow(clippy::needless_range_loop)]

use std::time::Instant;

use glam::DVec3;
use multiversion::multiversion;

mod light;
mod math;
mod pixel;

use crate::backend::{Backend, BackendKind, FastCpu, Run, Timings};
use crate::cull::{TileLists, DEPTH_CLUSTERS, TILE};
use crate::error::Result;
use crate::gbuffer::{layer_bits, GBuffer, Image, PixelClass};
use crate::kernel::layout::{PackedLight, PackedParams};
use crate::kernel::pack;
use crate::mutants::{self, Mutant};
use crate::plan::Plan;
use crate::scene::Scene;

/// Lanes per block: a tile row; 512-bit vectors on AVX-512, two 256-bit ones on AVX2.
const L: usize = 16;
type V = [f32; L];

/// Everything a block needs. The channels are the G-buffer's own (nothing is copied):
/// a block reads its lanes the way [`pack`] fills the GPU's buffers (0 for a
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
            s.spawn(|| {
                let mut scratch = Scratch::default();
                loop {
                    let ty = next.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
                    if ty >= tile_rows {
                        break;
                    }
                    let mut rows = chunks[ty].lock().unwrap_or_else(|p| p.into_inner());
                    for tx in 0..tiles_x {
                        shade_tile(&inputs, tiles, tx, ty as u32, &mut rows, &mut scratch);
                    }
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

/// Which pixels a block's lanes hold: `index[l]` for `l < count`.
struct Lanes {
    index: [usize; L],
    count: usize,
}

/// What a shading thread reuses from cluster to cluster.
#[derive(Default)]
struct Scratch {
    /// The cluster's lights, gathered in list order into one contiguous run.
    lights: Vec<PackedLight>,
    /// The cluster's surface pixels (index within the image, within the tile rows).
    pixels: Vec<(usize, usize)>,
}

/// One 16×16 tile: every light, a block of sixteen pixels per row; or, culled, each
/// depth cluster's surface pixels in blocks of sixteen with the cluster's lights
/// gathered once (so the light loop runs over contiguous lights, as unculled).
fn shade_tile(
    inp: &Inputs,
    tiles: Option<&TileLists>,
    tx: u32,
    ty: u32,
    rows: &mut [[f32; 3]],
    scratch: &mut Scratch,
) {
    let x0 = tx * TILE;
    let x1 = (x0 + TILE).min(inp.width);
    let y0 = ty * TILE;
    let y1 = (y0 + TILE).min(inp.height);
    let local = |i: usize| i - (y0 * inp.width) as usize;
    let Some(t) = tiles else {
        for y in y0..y1 {
            let mut x = x0;
            while x < x1 {
                let first = (y * inp.width + x) as usize;
                let mut at = Lanes {
                    index: [first; L],
                    count: ((x1 - x) as usize).min(L),
                };
                for l in 0..at.count {
                    at.index[l] = first + l;
                }
                let block = shade_block(inp, inp.lights, &at);
                rows[local(first)..local(first) + at.count].copy_from_slice(&block[..at.count]);
                x += at.count as u32;
            }
        }
        return;
    };
    let tile = (ty * t.tiles_x + tx) as usize;
    for cluster in tile * DEPTH_CLUSTERS..(tile + 1) * DEPTH_CLUSTERS {
        // A pixel that is not a surface shades to 0, which `rows` already holds.
        scratch.pixels.clear();
        for y in y0..y1 {
            for x in x0..x1 {
                let i = (y * inp.width + x) as usize;
                if t.pixel_cluster[i] as usize == cluster && inp.classes[i] == PixelClass::Surface {
                    scratch.pixels.push((i, local(i)));
                }
            }
        }
        if scratch.pixels.is_empty() {
            continue;
        }
        scratch.lights.clear();
        scratch
            .lights
            .extend(t.list(cluster).iter().map(|&k| inp.lights[k as usize]));
        for chunk in scratch.pixels.chunks(L) {
            let mut at = Lanes {
                index: [chunk[0].0; L],
                count: chunk.len(),
            };
            for (l, &(i, _)) in chunk.iter().enumerate() {
                at.index[l] = i;
            }
            let block = shade_block(inp, &scratch.lights, &at);
            for (l, &(_, o)) in chunk.iter().enumerate() {
                rows[o] = block[l];
            }
        }
    }
}

/// The lanes `at` of a per-pixel channel, by `pack::surface_value`'s rule (0 for a
/// pixel that is not a surface), and 0 past `at.count`.
fn surface_lanes<const C: usize>(
    inp: &Inputs,
    at: &Lanes,
    value: impl Fn(usize) -> [f32; C],
) -> [V; C] {
    let mut v = [[0.0; L]; C];
    for l in 0..at.count {
        let i = at.index[l];
        let x = pack::surface_value(inp.classes, i, || value(i));
        for k in 0..C {
            v[k][l] = x[k];
        }
    }
    v
}

/// The lanes of a normal or RGB channel; an absent channel is 0 (as
/// `pack::fill_rgb` leaves it).
fn lanes(inp: &Inputs, src: &[[f32; 3]], at: &Lanes) -> [V; 3] {
    if src.is_empty() {
        return [[0.0; L]; 3];
    }
    surface_lanes(inp, at, |i| src[i])
}

/// Eye-relative positions, as `pack::fill_positions` writes them.
fn position_lanes(inp: &Inputs, at: &Lanes) -> [V; 3] {
    if inp.positions.is_empty() {
        return [[0.0; L]; 3];
    }
    surface_lanes(inp, at, |i| pack::eye_relative(inp.positions[i], inp.eye))
}

/// Shades the pixels `at` with `lights` (the plan's, or a cluster's gathered): the
/// shader's `main`, one block of lanes at a time.
#[multiversion(targets("x86_64+avx512f+avx512vl+fma", "x86_64+avx2+fma"))]
fn shade_block(inp: &Inputs, lights: &[PackedLight], at: &Lanes) -> [[f32; 3]; L] {
    let key = inp.plan.variant();
    let Some(px) = pixel::load_pixel(inp, at) else {
        return [[0.0; 3]; L];
    };
    let mut sums = pixel::start_sums(inp);
    let lights = if mutants::on(Mutant::DroppedLight) && !lights.is_empty() {
        &lights[..lights.len() - 1]
    } else {
        lights
    };
    for light in lights {
        pixel::enter_block(&key, light.scene_index(), &mut sums);
        if key.falloff {
            light::add_light(&key, &px, light, &mut sums);
        } else {
            light::add_light_fused(&key, &px, light, &mut sums);
        }
    }
    pixel::finish(inp, &px, &sums, at)
}
