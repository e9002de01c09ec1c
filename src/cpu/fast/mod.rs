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
//! `add_light` (and its fused form for variants without falloff), `accumulate`,
//! `end_block`, `finish` ([`pixel`], [`light`]), and `safe_normalize`, `safe_length`,
//! `specular_power`, `falloff` ([`math`], [`light`]). `pow` is exp2(f·log2 s) with
//! polynomial log2 and exp2 accurate to a few ULP, inside the bound of
//! [`crate::tolerance`].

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
use crate::cull::{TileLists, TILE};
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
/// `pack::fill_rgb` leaves it).
fn lanes(inp: &Inputs, src: &[[f32; 3]], first: usize, count: usize) -> [V; 3] {
    if src.is_empty() {
        return [[0.0; L]; 3];
    }
    surface_lanes(inp, first, count, |i| src[i])
}

/// Eye-relative positions, as `pack::fill_positions` writes them.
fn position_lanes(inp: &Inputs, first: usize, count: usize) -> [V; 3] {
    if inp.positions.is_empty() {
        return [[0.0; L]; 3];
    }
    surface_lanes(inp, first, count, |i| {
        pack::eye_relative(inp.positions[i], inp.eye)
    })
}

/// Shades `count` (≤ L) consecutive pixels from `first` with the lights of `list`:
/// the shader's `main`, one block of lanes at a time.
#[multiversion(targets("x86_64+avx512f+avx512vl+fma", "x86_64+avx2+fma"))]
fn shade_block(inp: &Inputs, list: &[u32], first: usize, count: usize) -> [[f32; 3]; L] {
    let key = inp.plan.variant();
    let Some(px) = pixel::load_pixel(inp, first, count) else {
        return [[0.0; 3]; L];
    };
    let mut sums = pixel::start_sums(inp);
    let list = if mutants::on(Mutant::DroppedLight) && !list.is_empty() {
        &list[..list.len() - 1]
    } else {
        list
    };
    for (k, &li) in list.iter().enumerate() {
        let light = &inp.lights[li as usize];
        if key.falloff {
            light::add_light(&key, &px, light, &mut sums);
        } else {
            light::add_light_fused(&key, &px, light, &mut sums);
        }
        pixel::end_block(&key, k + 1, &mut sums);
    }
    pixel::finish(inp, &px, &sums, first, count)
}
