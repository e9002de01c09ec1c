//! Error against run time: a matrix of sizes, light counts, backends and variants,
//! each timed (medians and spreads of interleaved repeats) and held against the f64
//! reference (on a fixed sample of pixels), plus the machine's own FMA and memory
//! limits so every figure can be read as a fraction of what the machine could do.

use std::time::Instant;

use serde::Serialize;

use crate::compare;
use crate::cpu::reference;
use crate::error::Result;
use crate::gbuffer::{GBuffer, Image};
use crate::gpu::Gpu;
use crate::plan::Plan;
use crate::scene::{Attenuation, Emitter, Falloff, Light, Rgb, Scene, SpecularModel};

/// What one variant changes.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum Variant {
    /// The plan as made (compensated sums from 16 lights).
    Default,
    /// Plain f32 light sums.
    PlainSum,
    /// Neumaier sums with NoContraction, whatever the light count.
    Compensated,
    /// Plain partial sums of 32 lights added into the total.
    BlockedSum,
    /// Blinn's halfway vector instead of Phong's reflection.
    Blinn,
    /// Shininess 32 instead of the demo's 40 (the same `pow` code: there is no
    /// separate integer path).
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

    pub fn all() -> [Variant; 12] {
        [
            Variant::Default,
            Variant::PlainSum,
            Variant::Compensated,
            Variant::BlockedSum,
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
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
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
        Variant::BlockedSum => 48.0,
        Variant::RangedCulled | Variant::RangedUnculled => 60.0,
        _ => 47.0,
    }
}

/// Measures the machine's f32 FMA rate and memory bandwidth (a second or so).
pub fn measure_machine() -> Machine {
    let threads = std::thread::available_parallelism().map_or(1, |n| n.get());
    let fma = std::thread::scope(|s| {
        let handles: Vec<_> = (0..threads).map(|_| s.spawn(fma_rate)).collect();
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
    let (mut scene, g) = crate::demo::default_scene(width, height);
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
pub fn plan_for(scene: &Scene, g: &GBuffer, variant: Variant) -> Plan {
    let full = matches!(variant, Variant::Full | Variant::DiffuseOnlyFull);
    let mut plan = Plan::for_gbuffer(scene, g, full);
    match variant {
        Variant::PlainSum => plan.variant.compensated = false,
        Variant::Compensated => plan.variant.compensated = true,
        Variant::BlockedSum => {
            plan.variant.compensated = false;
            plan.variant.blocked = true;
        }
        Variant::RangedUnculled => {
            plan.variant.culled = false;
            plan.tiles = None;
        }
        _ => {}
    }
    plan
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
    }
    let mut prepared: Vec<Prepared> = cases
        .iter()
        .map(|c| {
            let (scene, g) = scene_for(c.width, c.height, c.lights, c.variant);
            let plan = plan_for(&scene, &g, c.variant);
            Prepared {
                scene,
                g,
                shader_variant: plan.variant.to_string(),
                plan,
                compute: Vec::new(),
                total: Vec::new(),
                last: None,
                pixel_lights: 0,
            }
        })
        .collect();
    // Warm-up: compile every pipeline once, outside the timings.
    if let Some(gpu) = gpu {
        for (c, p) in cases.iter().zip(&prepared) {
            if c.backend == Backend::Gpu {
                gpu.prepare(p.plan.variant, p.plan.lights.len())?;
            }
        }
    }
    for r in 0..repeats {
        for (k, (c, p)) in cases.iter().zip(prepared.iter_mut()).enumerate() {
            let (image, compute, total, pixel_lights) = match c.backend {
                Backend::Gpu => {
                    let gpu = gpu.expect("GPU cases need a GPU");
                    let groups = c.variant != Variant::EachLight;
                    let run = gpu.shade_with(&p.scene, &p.g, &p.plan, groups)?;
                    let t = run.timings;
                    (
                        run.image,
                        t.compute,
                        t.upload + t.compute + t.readback,
                        run.pixel_lights,
                    )
                }
                Backend::Cpu => {
                    let run = crate::cpu::fast::shade(&p.scene, &p.g, &p.plan)?;
                    (run.image, run.compute_ms, run.compute_ms, run.pixel_lights)
                }
            };
            p.compute.push(compute);
            p.total.push(total);
            p.pixel_lights = pixel_lights;
            p.last = Some(image);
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
        });
    }
    Ok(rows)
}

/// Least-squares slope of log(y) against log(x): how cost grows with work.
pub fn fitted_exponent(points: &[(f64, f64)]) -> f64 {
    let pts: Vec<(f64, f64)> = points
        .iter()
        .filter(|(x, y)| *x > 0.0 && *y > 0.0)
        .map(|(x, y)| (x.ln(), y.ln()))
        .collect();
    let n = pts.len() as f64;
    if n < 2.0 {
        return f64::NAN;
    }
    let (mx, my) = (
        pts.iter().map(|p| p.0).sum::<f64>() / n,
        pts.iter().map(|p| p.1).sum::<f64>() / n,
    );
    let cov: f64 = pts.iter().map(|p| (p.0 - mx) * (p.1 - my)).sum();
    let var: f64 = pts.iter().map(|p| (p.0 - mx).powi(2)).sum();
    cov / var
}

/// Rows on the Pareto front of (time, error): no other row is both faster and more
/// accurate, among rows that shade the same image (size, light count, image class).
pub fn pareto(rows: &[Row]) -> Vec<bool> {
    let class = |r: &Row| Variant::parse(&r.variant).map(Variant::image_class);
    rows.iter()
        .map(|a| {
            !rows.iter().any(|b| {
                b.width == a.width
                    && b.height == a.height
                    && b.lights == a.lights
                    && class(b) == class(a)
                    && b.ms <= a.ms
                    && b.max_rel_err <= a.max_rel_err
                    && (b.ms < a.ms || b.max_rel_err < a.max_rel_err)
            })
        })
        .collect()
}

/// The table as Markdown.
pub fn markdown(rows: &[Row], machine: &Machine) -> String {
    let front = pareto(rows);
    let mut s = format!(
        "Machine: {} threads, f32 FMA peak {:.0} GFLOP/s (measured), memory copy {:.1} GB/s.\n\n\
         | variant | backend | size | lights | ms (median) | spread | total ms | pixel-lights/s | % FMA peak | max rel err | rel L2 err | Pareto |\n\
         |---|---|---|---|---|---|---|---|---|---|---|---|\n",
        machine.threads, machine.fma_gflops, machine.memory_gbps
    );
    for (r, f) in rows.iter().zip(front) {
        s += &format!(
            "| {} | {:?} | {}x{} | {} | {:.1} | {:.1}–{:.1} | {:.1} | {:.0} M | {:.1} | {:.1e} | {:.1e} | {} |\n",
            r.variant,
            r.backend,
            r.width,
            r.height,
            r.lights,
            r.ms,
            r.ms_min,
            r.ms_max,
            r.total_ms,
            r.pixel_lights_per_s / 1e6,
            100.0 * r.fraction_of_fma_peak,
            r.max_rel_err,
            r.rel_l2_err,
            if f { "yes" } else { "" }
        );
    }
    let scaling = scaling_markdown(rows);
    if scaling.lines().count() > 2 {
        s += "\nScaling (time ∝ work^exponent):\n\n";
        s += &scaling;
    }
    s
}

/// How time grows with pixels (same light count) and with lights (same size): the
/// least-squares exponent of each group of two or more rows.
pub fn scaling_markdown(rows: &[Row]) -> String {
    let mut s = String::from(
        "| variant | backend | grows with | held fixed | points | fitted exponent |\n|---|---|---|---|---|---|\n",
    );
    let mut seen = Vec::new();
    for r in rows {
        let by_pixels: Vec<(f64, f64)> = rows
            .iter()
            .filter(|o| o.variant == r.variant && o.backend == r.backend && o.lights == r.lights)
            .map(|o| ((o.width * o.height) as f64, o.ms))
            .collect();
        let key = (r.variant.clone(), r.backend, "pixels", r.lights as u64);
        if by_pixels.len() >= 2 && !seen.contains(&key) {
            s += &format!(
                "| {} | {:?} | pixels | {} lights | {} | {:.2} |\n",
                r.variant,
                r.backend,
                r.lights,
                by_pixels.len(),
                fitted_exponent(&by_pixels)
            );
            seen.push(key);
        }
        let by_lights: Vec<(f64, f64)> = rows
            .iter()
            .filter(|o| {
                o.variant == r.variant
                    && o.backend == r.backend
                    && o.width == r.width
                    && o.height == r.height
            })
            .map(|o| (o.lights as f64, o.ms))
            .collect();
        let key = (
            r.variant.clone(),
            r.backend,
            "lights",
            (r.width * r.height) as u64,
        );
        if by_lights.len() >= 2 && !seen.contains(&key) {
            s += &format!(
                "| {} | {:?} | lights | {}x{} | {} | {:.2} |\n",
                r.variant,
                r.backend,
                r.width,
                r.height,
                by_lights.len(),
                fitted_exponent(&by_lights)
            );
            seen.push(key);
        }
    }
    s
}

/// Error against time, log–log, one SVG; Pareto-front points ringed.
pub fn plot_svg(rows: &[Row]) -> String {
    let (w, h, pad) = (720.0, 480.0, 60.0);
    let pts: Vec<(f64, f64)> = rows
        .iter()
        .map(|r| (r.ms.max(1e-3), r.max_rel_err.max(1e-9)))
        .collect();
    let (x0, x1) = pts.iter().fold((f64::MAX, f64::MIN), |(a, b), p| {
        (a.min(p.0.log10()), b.max(p.0.log10()))
    });
    let (y0, y1) = pts.iter().fold((f64::MAX, f64::MIN), |(a, b), p| {
        (a.min(p.1.log10()), b.max(p.1.log10()))
    });
    let (x0, x1) = (x0.floor(), x1.ceil().max(x0.floor() + 1.0));
    let (y0, y1) = (y0.floor(), y1.ceil().max(y0.floor() + 1.0));
    let sx = |v: f64| pad + (v.log10() - x0) / (x1 - x0) * (w - 2.0 * pad);
    let sy = |v: f64| h - pad - (v.log10() - y0) / (y1 - y0) * (h - 2.0 * pad);
    let mut s = format!(
        "<svg xmlns='http://www.w3.org/2000/svg' width='{w}' height='{h}' font-family='sans-serif' font-size='11'>\n\
         <rect width='100%' height='100%' fill='white'/>\n\
         <text x='{pad}' y='20' font-size='13'>max relative error vs compute time (log–log); ringed: Pareto front per size and light count</text>\n"
    );
    for e in (x0 as i32)..=(x1 as i32) {
        let x = sx(10f64.powi(e));
        s += &format!("<line x1='{x}' y1='{pad}' x2='{x}' y2='{}' stroke='#ddd'/><text x='{x}' y='{}' text-anchor='middle'>1e{e} ms</text>\n", h - pad, h - pad + 16.0);
    }
    for e in (y0 as i32)..=(y1 as i32) {
        let y = sy(10f64.powi(e));
        s += &format!("<line x1='{pad}' y1='{y}' x2='{}' y2='{y}' stroke='#ddd'/><text x='{}' y='{y}' text-anchor='end'>1e{e}</text>\n", w - pad, pad - 4.0);
    }
    let palette = [
        "#1f77b4", "#ff7f0e", "#2ca02c", "#d62728", "#9467bd", "#8c564b", "#e377c2", "#7f7f7f",
        "#bcbd22", "#17becf",
    ];
    let front = pareto(rows);
    for ((r, p), f) in rows.iter().zip(&pts).zip(front) {
        let k = Variant::parse(&r.variant).map_or(0, |v| {
            Variant::all().iter().position(|&x| x == v).unwrap_or(0)
        });
        let colour = palette[k % palette.len()];
        let (x, y) = (sx(p.0), sy(p.1));
        s += &format!(
            "<circle cx='{x}' cy='{y}' r='4' fill='{colour}'><title>{} {:?} {}x{} {} lights: {:.1} ms, {:.1e}</title></circle>\n",
            r.variant, r.backend, r.width, r.height, r.lights, r.ms, r.max_rel_err
        );
        if f {
            s += &format!("<circle cx='{x}' cy='{y}' r='7' fill='none' stroke='black'/>\n");
        }
    }
    for (k, v) in Variant::all().iter().enumerate() {
        let y = pad + 14.0 * k as f64;
        s += &format!(
            "<circle cx='{}' cy='{}' r='4' fill='{}'/><text x='{}' y='{}'>{}</text>\n",
            w - pad - 120.0,
            y - 4.0,
            palette[k % palette.len()],
            w - pad - 110.0,
            y,
            v.name()
        );
    }
    s + "</svg>\n"
}
