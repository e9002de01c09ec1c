//! `illum bench --many-lights N,…`: culled shading of many small ranged lights.
//!
//! The demo's G-buffer with N glTF point lights of range 0.4 scattered just above its
//! floor. For each count and backend: the plan's time (light assignment included),
//! the compute time, the pairs the backend evaluated against the pairs that can
//! contribute (a surface pixel within the light's range with N·L > 0, counted
//! exactly, in f64, over a grid of the lights), and the culled loop's pairs/s against
//! the dense loop's pixel-lights/s on the same backend in the same run (the same kind
//! of lights, fewer of them, unculled; and the default bench lights, without
//! falloff).

use std::collections::HashMap;
use std::path::PathBuf;
use std::time::Instant;

use anyhow::{Context, Result};
use glam::DVec3;
use serde::Serialize;

use illum::gbuffer::PixelClass;
use illum::gpu::Gpu;
use illum::scene::{Attenuation, Emitter, Falloff, Light, Rgb, Scene};
use illum::{Backend as _, FastCpu, GBuffer, Plan, PlanOptions, Run};

use super::measure::{self, Backend, Variant};
use crate::common;

/// The range of every light of the case.
pub const RANGE: f64 = 0.4;

// Its own group id: clap names a derived group after its struct, and `bench`
// flattens three structs called `Args` (a duplicate id panics in debug builds).
#[derive(clap::Args)]
#[group(id = "many-lights")]
pub struct Args {
    /// Run the many-lights case for these ranged light counts (comma-separated)
    /// instead of the matrix.
    #[arg(long, value_delimiter = ',')]
    pub many_lights: Vec<usize>,
    /// The many-lights case's image size, WIDTHxHEIGHT.
    #[arg(long, default_value = "960x540", value_parser = common::parse_size)]
    pub many_lights_size: (u32, u32),
    /// Lights of the unculled (dense) runs the culled loop is compared with.
    #[arg(long, default_value = "256")]
    pub dense_lights: usize,
    /// Also write each count's scene here as `many-lights-N.json` (to time `illum
    /// shade` on it, with `illum demo --gbuffer` for the G-buffer).
    #[arg(long, value_name = "DIR")]
    pub many_lights_scenes: Option<PathBuf>,
}

/// One count on one backend.
#[derive(Clone, Debug, Serialize)]
pub struct Row {
    pub backend: Backend,
    pub width: u32,
    pub height: u32,
    pub lights: usize,
    /// Medians over the repeats, ms.
    pub plan_ms: f64,
    pub compute_ms: f64,
    /// Upload + compute + readback (the CPU backend: its prepare + compute).
    pub shade_ms: f64,
    /// plan / (plan + shade).
    pub plan_share: f64,
    pub shader_variant: String,
    /// Surface pixels × lights.
    pub pairs_total: u64,
    pub pairs_evaluated: u64,
    pub pairs_contributing: u64,
    pub evaluated_per_contributing: f64,
    /// Evaluated pairs per second of compute.
    pub pairs_per_s: f64,
    /// The dense loop, unculled, `dense_lights` lights of the same kind: surface
    /// pixels × lights per second of compute.
    pub dense_ranged_per_s: f64,
    /// The same with the default bench lights (no falloff).
    pub dense_default_per_s: f64,
    pub culled_over_dense_ranged: f64,
    pub culled_over_dense_default: f64,
}

/// The case's scene: `count` glTF point lights of range [`RANGE`] just above the
/// demo's floor, over the part of it the camera sees.
pub fn scene(width: u32, height: u32, count: usize) -> (Scene, GBuffer) {
    let (mut scene, g) = illum::demo::default_scene(width, height);
    let mut state = 0x9E37_79B9_7F4A_7C15u64 ^ count as u64;
    let mut next = move || {
        state ^= state << 13;
        state ^= state >> 7;
        state ^= state << 17;
        (state >> 11) as f64 / (1u64 << 53) as f64
    };
    scene.lights = (0..count)
        .map(|_| Light::Point {
            position: [
                next() * 12.0 - 6.0,
                0.05 + next() * 0.3,
                next() * 16.0 - 12.0,
            ],
            emitter: Emitter {
                color: Rgb([0.4 + 0.6 * next(), 0.4 + 0.6 * next(), 0.4 + 0.6 * next()]),
                intensity: 0.05,
                ..Default::default()
            },
            falloff: Falloff {
                attenuation: Attenuation::Gltf { range: Some(RANGE) },
                spot: None,
                range: Some(RANGE),
            },
        })
        .collect();
    (scene, g)
}

/// Pairs of a surface pixel and a light with a range that it is within, with N·L > 0:
/// every pair that can add anything, counted exactly over a grid of cells the size of
/// the largest range.
pub fn contributing_pairs(scene: &Scene, g: &GBuffer) -> u64 {
    let lights: Vec<(DVec3, f64)> = scene
        .lights
        .iter()
        .filter_map(|l| match (l, illum::cull::reach(l)) {
            (Light::Point { position, .. }, Some(r)) => Some((DVec3::from_array(*position), r)),
            _ => None,
        })
        .collect();
    let Some(positions) = g.positions() else {
        return 0;
    };
    let cell = lights.iter().map(|l| l.1).fold(0.0, f64::max).max(1e-9);
    let key = |p: DVec3| (p / cell).floor().as_i64vec3().to_array();
    let mut grid: HashMap<[i64; 3], Vec<u32>> = HashMap::new();
    for (k, l) in lights.iter().enumerate() {
        grid.entry(key(l.0)).or_default().push(k as u32);
    }
    let surface: Vec<usize> = (0..g.pixel_count())
        .filter(|&i| g.classify(i) == PixelClass::Surface)
        .collect();
    let threads = std::thread::available_parallelism().map_or(1, |n| n.get());
    let per = surface.len().div_ceil(threads).max(1);
    let (grid, lights) = (&grid, &lights);
    let count_chunk = |chunk: &[usize]| -> u64 {
        let mut count = 0u64;
        for &i in chunk {
            let p = DVec3::from_array(positions[i].map(|c| c as f64));
            let n = DVec3::from_array(g.normals()[i].map(|c| c as f64));
            let [cx, cy, cz] = key(p);
            for dz in -1..=1 {
                for dy in -1..=1 {
                    for dx in -1..=1 {
                        let Some(list) = grid.get(&[cx + dx, cy + dy, cz + dz]) else {
                            continue;
                        };
                        for &k in list {
                            let (lp, r) = lights[k as usize];
                            let v = lp - p;
                            if v.length() <= r && n.dot(v) > 0.0 {
                                count += 1;
                            }
                        }
                    }
                }
            }
        }
        count
    };
    let count_chunk = &count_chunk;
    std::thread::scope(|s| {
        // A chunk whose thread the system refuses (`ulimit -u`) is counted here.
        let handles: Vec<_> = surface
            .chunks(per)
            .map(|chunk| {
                std::thread::Builder::new()
                    .spawn_scoped(s, move || count_chunk(chunk))
                    .map_err(|_| chunk)
            })
            .collect();
        handles
            .into_iter()
            .map(|h| match h {
                Ok(h) => h.join().unwrap_or(0),
                Err(chunk) => count_chunk(chunk),
            })
            .sum()
    })
}

fn surface_pixels(g: &GBuffer) -> u64 {
    (0..g.pixel_count())
        .filter(|&i| g.classify(i) == PixelClass::Surface)
        .count() as u64
}

fn shade(
    backend: Backend,
    gpu: Option<&Gpu>,
    scene: &Scene,
    g: &GBuffer,
    plan: &Plan,
) -> Result<Run> {
    Ok(match backend {
        Backend::Gpu => gpu.context("GPU cases need a GPU")?.shade(scene, g, plan)?,
        Backend::Cpu => FastCpu.shade(scene, g, plan)?,
    })
}

fn shade_ms(backend: Backend, run: &Run) -> f64 {
    let t = &run.timings;
    match backend {
        Backend::Gpu => t.upload + t.compute + t.readback,
        Backend::Cpu => t.upload + t.compute,
    }
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    match v.len() {
        0 => f64::NAN,
        n if n % 2 == 1 => v[n / 2],
        n => 0.5 * (v[n / 2 - 1] + v[n / 2]),
    }
}

/// The dense loop's surface pixel-lights per second of compute, unculled: the median
/// of `repeats` runs.
fn dense_rate(
    backend: Backend,
    gpu: Option<&Gpu>,
    scene: &Scene,
    g: &GBuffer,
    repeats: usize,
) -> Result<f64> {
    let plan = Plan::for_gbuffer(scene, g, PlanOptions::new().culling(false))?;
    if let Some(gpu) = gpu.filter(|_| backend == Backend::Gpu) {
        gpu.prepare(plan.variant(), plan.lights().len())?;
    }
    let mut ms = Vec::new();
    for _ in 0..repeats {
        ms.push(shade(backend, gpu, scene, g, &plan)?.timings.compute);
    }
    Ok((surface_pixels(g) * plan.lights().len() as u64) as f64 / (median(ms) / 1e3))
}

/// Runs every count on every backend, `repeats` times each.
pub fn run(
    a: &Args,
    backends: &[Backend],
    repeats: usize,
    gpu: Option<&Gpu>,
    mut progress: impl FnMut(&str),
) -> Result<Vec<Row>> {
    let (width, height) = a.many_lights_size;
    let (dense_scene, g) = scene(width, height, a.dense_lights);
    let (default_scene, _) = measure::scene_for(width, height, a.dense_lights, Variant::Default);
    let mut dense = Vec::new();
    for &b in backends {
        let ranged = dense_rate(b, gpu, &dense_scene, &g, repeats)?;
        let default = dense_rate(b, gpu, &default_scene, &g, repeats)?;
        progress(&format!(
            "{b:?} dense, {} lights: ranged {ranged:.3e}/s, default {default:.3e}/s",
            a.dense_lights
        ));
        dense.push((ranged, default));
    }
    let surface = surface_pixels(&g);
    let mut rows = Vec::new();
    for &count in &a.many_lights {
        let (scene, g) = scene(width, height, count);
        if let Some(dir) = &a.many_lights_scenes {
            let path = dir.join(format!("many-lights-{count}.json"));
            common::write_text(&path, &serde_json::to_string(&scene)?)?;
        }
        let t = Instant::now();
        let contributing = contributing_pairs(&scene, &g);
        progress(&format!(
            "{count} lights: {contributing} contributing pairs (counted in {:.0} ms)",
            t.elapsed().as_secs_f64() * 1e3
        ));
        for (&b, &(dense_ranged, dense_default)) in backends.iter().zip(&dense) {
            let (mut plan_ms, mut compute_ms, mut total_ms) = (Vec::new(), Vec::new(), Vec::new());
            let mut last = None;
            for r in 0..repeats {
                let t = Instant::now();
                let plan = Plan::for_gbuffer(&scene, &g, PlanOptions::new())?;
                plan_ms.push(t.elapsed().as_secs_f64() * 1e3);
                if r == 0 {
                    if let Some(gpu) = gpu.filter(|_| b == Backend::Gpu) {
                        gpu.prepare(plan.variant(), plan.lights().len())?;
                    }
                }
                let run = shade(b, gpu, &scene, &g, &plan)?;
                compute_ms.push(run.timings.compute);
                total_ms.push(shade_ms(b, &run));
                progress(&format!(
                    "{count} lights, {b:?}, repeat {}/{repeats}: plan {:.0} ms, compute {:.0} ms",
                    r + 1,
                    plan_ms[r],
                    run.timings.compute
                ));
                last = Some(run);
            }
            let run = last.context("at least one repeat")?;
            let (plan_ms, compute_ms, shade_ms) =
                (median(plan_ms), median(compute_ms), median(total_ms));
            let rate = run.pixel_lights as f64 / (compute_ms / 1e3);
            rows.push(Row {
                backend: b,
                width,
                height,
                lights: count,
                plan_ms,
                compute_ms,
                shade_ms,
                plan_share: plan_ms / (plan_ms + shade_ms),
                shader_variant: run.variant.map(|v| v.to_string()).unwrap_or_default(),
                pairs_total: surface * count as u64,
                pairs_evaluated: run.pixel_lights,
                pairs_contributing: contributing,
                evaluated_per_contributing: run.pixel_lights as f64 / contributing as f64,
                pairs_per_s: rate,
                dense_ranged_per_s: dense_ranged,
                dense_default_per_s: dense_default,
                culled_over_dense_ranged: rate / dense_ranged,
                culled_over_dense_default: rate / dense_default,
            });
        }
    }
    Ok(rows)
}

/// The rows as a Markdown table.
pub fn markdown(rows: &[Row]) -> String {
    let mut s = String::from(
        "| lights | backend | plan ms | compute ms | shade ms | plan share | pairs evaluated | \
         pairs contributing | evaluated / contributing | culled pairs/s | dense ranged \
         pixel-lights/s | ratio | dense default pixel-lights/s | ratio |\n\
         |---|---|---|---|---|---|---|---|---|---|---|---|---|---|\n",
    );
    for r in rows {
        s += &format!(
            "| {} | {:?} | {:.0} | {:.0} | {:.0} | {:.0} % | {:.3e} | {:.3e} | {:.2} | {:.3e} | \
             {:.3e} | {:.2} | {:.3e} | {:.2} |\n",
            r.lights,
            r.backend,
            r.plan_ms,
            r.compute_ms,
            r.shade_ms,
            r.plan_share * 100.0,
            r.pairs_evaluated as f64,
            r.pairs_contributing as f64,
            r.evaluated_per_contributing,
            r.pairs_per_s,
            r.dense_ranged_per_s,
            r.culled_over_dense_ranged,
            r.dense_default_per_s,
            r.culled_over_dense_default,
        );
    }
    s
}

/// Runs the case and reports it: the table on standard output, and as JSON and
/// Markdown where asked.
pub fn report(
    a: &Args,
    backends: &[Backend],
    repeats: usize,
    gpu: Option<&Gpu>,
    json: Option<&std::path::Path>,
    md: Option<&std::path::Path>,
) -> Result<std::process::ExitCode> {
    let rows = run(a, backends, repeats, gpu, |m| eprintln!("bench: {m}"))?;
    let table = markdown(&rows);
    common::out(&format!("{table}\n"))?;
    if let Some(p) = json {
        #[derive(Serialize)]
        struct Out<'a> {
            device: Option<String>,
            rows: &'a [Row],
        }
        let out = Out {
            device: gpu.map(|g| g.info().to_string()),
            rows: &rows,
        };
        common::write_text(p, &serde_json::to_string_pretty(&out)?)?;
    }
    if let Some(p) = md {
        common::write_text(p, &table)?;
    }
    Ok(std::process::ExitCode::SUCCESS)
}
