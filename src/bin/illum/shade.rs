//! `illum shade`: one G-buffer in, one image out, with stats and a class mask.

use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Instant;

use anyhow::Result;
use serde::Serialize;

use illum::gpu::Timings;
use illum::{io, Diagnostics, GBuffer, Plan, Scene};

use crate::common::{self, BackendArg, DeviceArg, Inputs, Shaded};

#[derive(clap::Args)]
pub struct Args {
    #[command(flatten)]
    inputs: Inputs,
    /// Output image: .exr (linear float RGB) or .png (8-bit sRGB, clamped).
    #[arg(long, value_name = "OUT.exr|OUT.png")]
    out: PathBuf,
    #[arg(long, value_enum, default_value = "gpu")]
    backend: BackendArg,
    #[command(flatten)]
    device: DeviceArg,
    /// Write timings, G-buffer counts and the plan as JSON.
    #[arg(long, value_name = "STATS.json")]
    stats: Option<PathBuf>,
    /// Leave nothing out (every term, channel and light), for comparison.
    #[arg(long)]
    full: bool,
    /// Write a PNG of the pixel classes: surface grey, background black, invalid
    /// red, non-unit normals yellow.
    #[arg(long, value_name = "MASK.png")]
    mask: Option<PathBuf>,
}

/// All or nothing: the image, the stats and the mask are staged under temporary names
/// and renamed into place only after the last step (the report on standard output)
/// succeeded; on any error none of them is touched.
pub fn run(a: Args) -> Result<ExitCode> {
    let start = Instant::now();
    let since = |t: Instant| t.elapsed().as_secs_f64() * 1e3;
    io::image_format(&a.out)?;
    // Joined on every path out of this function (see `PendingGpu`).
    let early = (a.backend == BackendArg::Gpu).then(|| common::open_gpu(&a.device.device));
    let (scene, gbuffer) = common::load(&a.inputs)?;
    let read_ms = since(start);
    let mut outputs = io::Outputs::new();
    if let Some(path) = &a.mask {
        common::stage_mask(&mut outputs, path, &gbuffer)?;
    }
    let t = Instant::now();
    let plan = Plan::for_gbuffer(&scene, &gbuffer, a.full);
    let plan_ms = since(t);
    let t = Instant::now();
    let (image, mut shaded) =
        common::shade(&scene, &gbuffer, &plan, a.backend, &a.device.device, early)?;
    let shade_ms = since(t);
    let t = Instant::now();
    outputs.image(&a.out, &image)?;
    let write_ms = since(t);
    shaded.timings.total = since(start);
    let diagnostics = gbuffer.diagnostics();
    if let Some(path) = &a.stats {
        let stats = stats_json(&shaded, &scene, &gbuffer, &plan, &diagnostics)?;
        outputs.text(path, &stats)?;
    }
    let tm = &shaded.timings;
    common::out(&format!(
        "{} {}x{} ({} background, {} invalid, {} non-unit normals), {} lights on {} in {:.1} ms -> {}\n  \
         read {read_ms:.0} ms, plan {plan_ms:.0} ms, shade {shade_ms:.0} ms (upload {:.0}, \
         compile {:.0}, compute {:.0}, readback {:.0}), write {write_ms:.0} ms\n",
        a.inputs.gbuffer.display(),
        gbuffer.width(),
        gbuffer.height(),
        diagnostics.background_pixels,
        diagnostics.invalid_pixels,
        diagnostics.non_unit_normals,
        plan.lights.len(),
        shaded.device,
        shaded.timings.total,
        a.out.display(),
        tm.upload,
        tm.compile,
        tm.compute,
        tm.readback
    ))?;
    outputs.commit()?;
    Ok(ExitCode::SUCCESS)
}

#[derive(Serialize)]
struct Stats<'a> {
    backend: BackendArg,
    device: &'a str,
    width: u32,
    height: u32,
    lights: usize,
    lights_evaluated: usize,
    timings_ms: &'a Timings,
    gbuffer: Diagnostics,
    plan: PlanStats<'a>,
}

#[derive(Serialize)]
struct PlanStats<'a> {
    variant: String,
    full: bool,
    left_out: &'a [String],
}

fn stats_json(
    s: &Shaded,
    scene: &Scene,
    g: &GBuffer,
    plan: &Plan,
    diagnostics: &Diagnostics,
) -> Result<String> {
    let stats = Stats {
        backend: s.backend,
        device: &s.device,
        width: g.width(),
        height: g.height(),
        lights: scene.lights.len(),
        lights_evaluated: plan.lights.len(),
        timings_ms: &s.timings,
        gbuffer: diagnostics.clone(),
        plan: PlanStats {
            variant: plan.variant.to_string(),
            full: plan.full,
            left_out: &plan.left_out,
        },
    };
    Ok(serde_json::to_string_pretty(&stats)?)
}
