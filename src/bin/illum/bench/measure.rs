//! The measurements of `illum bench`. Error against run time: a matrix of sizes, light counts, backends and variants,
//! each timed (medians and spreads of interleaved repeats) and held against the f64
//! reference (on a fixed sample of pixels), plus the machine's own FMA and memory
//! limits so every figure can be read as a fraction of what the machine could do.

use std::time::Instant;

use serde::Serialize;

use illum::compare;
use illum::cpu::reference;
use illum::gpu::{Gpu, LightLoop};
use illum::scene::{Attenuation, Emitter, Falloff, Light, Rgb, Scene, SpecularModel};
use illum::Backend as _;
use illum::Result;
use illum::{FastCpu, GBuffer, Image, Plan, PlanOptions, SumScheme};

/// What one variant changes.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum Variant {
    /// The plan as made (compensated sums from 16 lights: by blocks of 8 where the
    /// plan lists every light, else light by light).
    Default,
    /// Plain f32 light sums.
    PlainSum,
    /// Neumaier sums with NoContraction, whatever the light count.
    Compensated,
    /// Plain partial sums of 8 lights added into the total.
    BlockedSum,
    /// Blocked sums with the block sums added by Neumaier's method.
    CompensatedBlocks,
    /// Blinn's halfway vector instead of Phong's reflection.
    Blinn,
    /// Shininess 32 instead of the demo's 40 (both integers, taken by repeated
    /// squaring: five squarings, and 40 two products more).
    IntegerShininess,
    /// `--full`: nothing left out.
    Full,
    /// ks = 0: the planned run leaves the specular term out.
    DiffuseOnly,
    /// ks = 0 under `--full`.
    DiffuseOnlyFull,
    /// Small-range point lights with tiled culling.
    RangedCulled,
    /// The same lights without culling.
    RangedUnculled,
    /// The default plan, every light read by every invocation (no subgroup light
    /// groups; GPU only, the CPU runs it as `default`).
    EachLight,
}

impl Variant {
    pub fn name(self) -> &'static str {
        match self {
            Variant::Default => "default",
            Variant::PlainSum => "plain-sum",
            Variant::Compensated => "compensated",
            Variant::BlockedSum => "blocked-sum",
            Variant::CompensatedBlocks => "compensated-blocks",
            Variant::Blinn => "blinn",
            Variant::IntegerShininess => "integer-shininess",
            Variant::Full => "full",
            Variant::DiffuseOnly => "diffuse-only",
            Variant::DiffuseOnlyFull => "diffuse-only-full",
            Variant::RangedCulled => "ranged-culled",
            Variant::RangedUnculled => "ranged-unculled",
            Variant::EachLight => "each-light",
        }
    }

    pub fn all() -> [Variant; 13] {
        [
            Variant::Default,
            Variant::PlainSum,
            Variant::Compensated,
            Variant::BlockedSum,
            Variant::CompensatedBlocks,
            Variant::Blinn,
            Variant::IntegerShininess,
            Variant::Full,
            Variant::DiffuseOnly,
            Variant::DiffuseOnlyFull,
            Variant::RangedCulled,
            Variant::RangedUnculled,
            Variant::EachLight,
        ]
    }

    /// Variants of one class shade the same image (they differ only in how), so
    /// only they can be compared for the Pareto front.
    pub fn image_class(self) -> &'static str {
        match self {
            Variant::Default
            | Variant::PlainSum
            | Variant::Compensated
            | Variant::BlockedSum
            | Variant::CompensatedBlocks
            | Variant::EachLight
            | Variant::Full => "base",
            Variant::Blinn => "blinn",
            Variant::IntegerShininess => "shininess-32",
            Variant::DiffuseOnly | Variant::DiffuseOnlyFull => "diffuse",
            Variant::RangedCulled | Variant::RangedUnculled => "ranged",
        }
    }

    pub fn parse(s: &str) -> Option<Variant> {
        Variant::all().into_iter().find(|v| v.name() == s)
    }
}

/// A backend the bench can time.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, clap::ValueEnum)]
#[serde(rename_all = "lowercase")]
pub enum Backend {
    Gpu,
    Cpu,
}

/// One row of the table.
#[derive(Clone, Debug, Serialize)]
pub struct Row {
    pub variant: String,
    pub backend: Backend,
    pub shader_variant: String,
    pub width: u32,
    pub height: u32,
    pub lights: usize,
    /// Median compute time (data resident), ms.
    pub ms: f64,
    /// Fastest and slowest repeat, ms.
    pub ms_min: f64,
    pub ms_max: f64,
    /// Median upload + compute + readback, ms.
    pub total_ms: f64,
    pub repeats: usize,
    pub pixel_lights_per_s: f64,
    /// Counted flops per scheduled pixel-light × rate / the machine's measured peak.
    pub fraction_of_fma_peak: f64,
    pub max_rel_err: f64,
    pub rel_l2_err: f64,
    /// Pixel-light pairs actually scheduled (less than pixels × lights when culled).
    pub pixel_lights: u64,
    /// Compute dispatches of one repeat (the GPU host path's chunks and passes; 1 on
    /// the CPU backend).
    pub dispatches: usize,
}

/// The machine's limits, measured.
#[derive(Clone, Copy, Debug, Serialize)]
pub struct Machine {
    pub threads: usize,
    /// f32 FMA throughput over all threads, GFLOP/s (an FMA counts 2).
    pub fma_gflops: f64,
    /// Memory copy bandwidth (read + write), GB/s.
    pub memory_gbps: f64,
}

/// Flops counted per pixel-light of the shader's light loop (FMA = 2, a
/// transcendental = 1), from `shaders/shade.wgsl`: light vector 6, normalize 9,
/// N·L 5, diffuse 7, specular cosine 5 (Phong) or 12 (Blinn: a second normalize),
/// pow 3, specular sum 7; compensated sums add 8 per vec3 sum.
pub fn flops_per_pixel_light(variant: Variant) -> f64 {
    match variant {
        Variant::DiffuseOnly | Variant::DiffuseOnlyFull => 27.0,
        Variant::Blinn => 54.0,
        Variant::Compensated => 63.0,
        Variant::BlockedSum | Variant::CompensatedBlocks => 48.0,
        Variant::RangedCulled | Variant::RangedUnculled => 60.0,
        _ => 47.0,
    }
}

/// Measures the machine's f32 FMA rate and memory bandwidth (a second or so).
pub fn measure_machine() -> Machine {
    let threads = std::thread::available_parallelism().map_or(1, |n| n.get());
    let fma = std::thread::scope(|s| {
        // Threads the system refuses (`ulimit -u`) are left out of the rate.
        let handles: Vec<_> = (0..threads)
            .filter_map(|_| std::thread::Builder::new().spawn_scoped(s, fma_rate).ok())
            .collect();
        if handles.is_empty() {
            return fma_rate();
        }
        handles
            .into_iter()
            .map(|h| h.join().unwrap_or(0.0))
            .sum::<f64>()
    });
    Machine {
        threads,
        fma_gflops: fma / 1e9,
        memory_gbps: memory_rate() / 1e9,
    }
}

/// One thread's FMA rate (flops/s), on the widest vectors this CPU runs.
#[multiversion::multiversion(targets("x86_64+avx512f+fma", "x86_64+avx2+fma"))]
fn fma_rate() -> f64 {
    const LANES: usize = 16;
    // Ten independent accumulators hide the FMA latency.
    let mut acc = [[1.0f32; LANES]; 10];
    let (a, b) = ([0.999_999f32; LANES], [1e-7f32; LANES]);
    let iters = 20_000_000 / LANES;
    let start = Instant::now();
    for _ in 0..iters {
        for v in acc.iter_mut() {
            for l in 0..LANES {
                v[l] = v[l].mul_add(a[l], b[l]);
            }
        }
    }
    let secs = start.elapsed().as_secs_f64();
    std::hint::black_box(&acc);
    (iters * 10 * LANES * 2) as f64 / secs
}

fn memory_rate() -> f64 {
    let n = 64 << 20; // 256 MiB of f32
    let src = vec![1.0f32; n];
    let mut dst = vec![0.0f32; n];
    let mut best = 0.0f64;
    for _ in 0..3 {
        let t = Instant::now();
        dst.copy_from_slice(&src);
        let secs = t.elapsed().as_secs_f64();
        std::hint::black_box(&dst);
        best = best.max((2 * n * 4) as f64 / secs);
    }
    best
}

/// The bench's inputs for one size and light count: the demo's G-buffer and
/// `lights` seeded lights (or small-range ones for the ranged variants).
pub fn scene_for(width: u32, height: u32, lights: usize, variant: Variant) -> (Scene, GBuffer) {
    let (mut scene, g) = illum::demo::default_scene(width, height);
    let mut state = 0x2545_F491_4F6C_DD1Du64 ^ lights as u64;
    let mut next = move || {
        state ^= state << 13;
        state ^= state >> 7;
        state ^= state << 17;
        (state >> 11) as f64 / (1u64 << 53) as f64
    };
    let ranged = matches!(variant, Variant::RangedCulled | Variant::RangedUnculled);
    scene.lights = (0..lights)
        .map(|k| {
            let emitter = Emitter {
                color: Rgb([0.4 + 0.6 * next(), 0.4 + 0.6 * next(), 0.4 + 0.6 * next()]),
                intensity: if ranged { 0.5 } else { 1.2 / lights as f64 },
                ..Default::default()
            };
            if ranged {
                // Small lights scattered just above the floor and around the spheres.
                let r = 0.6;
                Light::Point {
                    position: [
                        next() * 12.0 - 6.0,
                        0.05 + next() * 1.5,
                        next() * 10.0 - 6.0,
                    ],
                    emitter,
                    falloff: Falloff {
                        attenuation: Attenuation::Gltf { range: Some(r) },
                        spot: None,
                        range: Some(r),
                    },
                }
            } else if k % 4 == 3 {
                Light::Directional {
                    direction: [next() - 0.5, -1.0, next() - 0.5],
                    emitter,
                }
            } else {
                Light::Point {
                    position: [next() * 8.0 - 4.0, 1.0 + next() * 3.0, next() * 6.0 - 2.0],
                    emitter,
                    falloff: Falloff::default(),
                }
            }
        })
        .collect();
    match variant {
        Variant::Blinn => scene.specular_model = SpecularModel::Blinn,
        Variant::IntegerShininess => scene.material.shininess = 32.0,
        Variant::DiffuseOnly | Variant::DiffuseOnlyFull => scene.material.ks = Rgb::ZERO,
        _ => {}
    }
    (scene, g)
}

/// The plan a variant runs.
pub fn plan_for(scene: &Scene, g: &GBuffer, variant: Variant) -> Result<Plan> {
    let options = match variant {
        Variant::Full | Variant::DiffuseOnlyFull => PlanOptions::new().full(true),
        Variant::PlainSum => PlanOptions::new().sums(SumScheme::Plain),
        Variant::Compensated => PlanOptions::new().sums(SumScheme::Compensated),
        Variant::BlockedSum => PlanOptions::new().sums(SumScheme::Blocked),
        Variant::CompensatedBlocks => PlanOptions::new().sums(SumScheme::CompensatedBlocks),
        Variant::RangedUnculled => PlanOptions::new().culling(false),
        _ => PlanOptions::new(),
    };
    Plan::for_gbuffer(scene, g, options)
}

/// Evenly spaced pixel indices, at most `n`.
fn sample(count: usize, n: usize) -> Vec<usize> {
    let step = (count / n.max(1)).max(1);
    (0..count).step_by(step).take(n).collect()
}

/// Error of `image` against the reference on a sample of pixels.
pub fn sampled_error(scene: &Scene, g: &GBuffer, image: &Image, n: usize) -> (f64, f64) {
    let idx = sample(g.pixel_count(), n);
    let pick3 = |v: &[[f32; 3]]| idx.iter().map(|&i| v[i]).collect::<Vec<_>>();
    let sub = GBuffer::new(
        idx.len() as u32,
        1,
        pick3(g.normals()),
        g.positions().map(pick3),
        g.albedo().map(pick3),
    )
    .expect("sizes match");
    let r = reference::shade(scene, &sub);
    let got = Image {
        width: idx.len() as u32,
        height: 1,
        pixels: pick3(&image.pixels),
    };
    let c = compare::compare(&got, &r);
    (c.max_rel_err, c.rel_l2_err)
}

fn median(v: &mut [f64]) -> f64 {
    v.sort_by(f64::total_cmp);
    let n = v.len();
    if n == 0 {
        return f64::NAN;
    }
    if n % 2 == 1 {
        v[n / 2]
    } else {
        0.5 * (v[n / 2 - 1] + v[n / 2])
    }
}

/// One case of the matrix.
#[derive(Clone, Copy, Debug)]
pub struct Case {
    pub variant: Variant,
    pub backend: Backend,
    pub width: u32,
    pub height: u32,
    pub lights: usize,
}

/// Runs every case `repeats` times, interleaved (case 1, case 2, …, case 1, …) so
/// that load on the machine hits all cases alike; `progress` hears each run.
pub fn run(
    cases: &[Case],
    repeats: usize,
    gpu: Option<&Gpu>,
    machine: &Machine,
    mut progress: impl FnMut(&str),
) -> Result<Vec<Row>> {
    struct Prepared {
        scene: Scene,
        g: GBuffer,
        plan: Plan,
        compute: Vec<f64>,
        total: Vec<f64>,
        last: Option<Image>,
        shader_variant: String,
        pixel_lights: u64,
        dispatches: usize,
    }
    let mut prepared: Vec<Prepared> = cases
        .iter()
        .map(|c| {
            let (scene, g) = scene_for(c.width, c.height, c.lights, c.variant);
            let plan = plan_for(&scene, &g, c.variant)?;
            Ok(Prepared {
                scene,
                g,
                plan,
                compute: Vec::new(),
                total: Vec::new(),
                last: None,
                shader_variant: String::new(),
                pixel_lights: 0,
                dispatches: 0,
            })
        })
        .collect::<Result<_>>()?;
    // Warm-up: compile every pipeline once, outside the timings.
    if let Some(gpu) = gpu {
        for (c, p) in cases.iter().zip(&prepared) {
            if c.backend == Backend::Gpu {
                let key = p.plan.variant();
                let light_loop = if c.variant == Variant::EachLight {
                    LightLoop::Each
                } else {
                    gpu.light_loop(&key, p.plan.lights().len())
                };
                gpu.prepare_loop(key, light_loop)?;
                // A blocked plan over every light of the scene flushes a block per group
                // (the work's choice, beyond the device's).
                if light_loop == LightLoop::Grouped && key.blocked() {
                    gpu.prepare_loop(key, LightLoop::GroupedBlocks)?;
                }
            }
        }
    }
    for r in 0..repeats {
        for (k, (c, p)) in cases.iter().zip(prepared.iter_mut()).enumerate() {
            let run = match c.backend {
                Backend::Gpu => {
                    let gpu = gpu.expect("GPU cases need a GPU");
                    let groups = c.variant != Variant::EachLight;
                    gpu.shade_with(&p.scene, &p.g, &p.plan, groups)?
                }
                Backend::Cpu => FastCpu.shade(&p.scene, &p.g, &p.plan)?,
            };
            let t = &run.timings;
            let compute = t.compute;
            p.compute.push(compute);
            p.total.push(match c.backend {
                Backend::Gpu => t.upload + t.compute + t.readback,
                Backend::Cpu => t.compute,
            });
            p.pixel_lights = run.pixel_lights;
            p.dispatches = run.dispatches;
            p.shader_variant = run.variant.map(|v| v.to_string()).unwrap_or_default();
            p.last = Some(run.image);
            progress(&format!(
                "repeat {}/{repeats}, case {}/{}: {} {:?} {}x{} {} lights: {compute:.1} ms",
                r + 1,
                k + 1,
                cases.len(),
                c.variant.name(),
                c.backend,
                c.width,
                c.height,
                c.lights
            ));
        }
    }
    let mut rows = Vec::new();
    for (c, mut p) in cases.iter().copied().zip(prepared) {
        let image = p.last.take().expect("at least one repeat");
        let (max_rel_err, rel_l2_err) = sampled_error(&p.scene, &p.g, &image, 2000);
        let ms = median(&mut p.compute);
        let rate = p.pixel_lights as f64 / (ms / 1e3);
        rows.push(Row {
            variant: c.variant.name().into(),
            backend: c.backend,
            shader_variant: p.shader_variant,
            width: c.width,
            height: c.height,
            lights: c.lights,
            ms,
            ms_min: p.compute.first().copied().unwrap_or(f64::NAN),
            ms_max: p.compute.last().copied().unwrap_or(f64::NAN),
            total_ms: median(&mut p.total),
            repeats,
            pixel_lights_per_s: rate,
            fraction_of_fma_peak: rate * flops_per_pixel_light(c.variant)
                / (machine.fma_gflops * 1e9),
            max_rel_err,
            rel_l2_err,
            pixel_lights: p.pixel_lights,
            dispatches: p.dispatches,
        });
    }
    Ok(rows)
}
