//! `illum shade`: one G-buffer in, one image out, with stats and a class mask.

use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Instant;

use anyhow::Result;
use serde::Serialize;

use illum::{io, BackendKind, Diagnostics, Plan, PlanOptions, Run, Scene, Timings};

use crate::common::{self, BackendArg, DeviceArg, Inputs, Opening};
use crate::guard;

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
    if let Some(mask) = &a.mask {
        io::png_name(mask)?;
    }
    guard::claims(
        &a.inputs,
        &[
            ("--out", Some(&a.out)),
            ("--mask", a.mask.as_ref()),
            ("--stats", a.stats.as_ref()),
        ],
    )?;
    // Device creation overlaps reading the inputs; joined on every path (`Opening`).
    let opening = Opening::start(a.backend, &a.device.device);
    let (scene, gbuffer) = common::load(&a.inputs, a.full)?;
    let read_ms = since(start);
    let mut outputs = io::Outputs::new();
    if let Some(path) = &a.mask {
        common::stage_mask(&mut outputs, path, &gbuffer)?;
    }
    let t = Instant::now();
    let plan = Plan::for_gbuffer(&scene, &gbuffer, PlanOptions::new().full(a.full))?;
    let plan_ms = since(t);
    let t = Instant::now();
    let backend = opening.finish()?;
    let mut run = common::shade(backend.as_ref(), &scene, &gbuffer, &plan)?;
    let shade_ms = since(t);
    let t = Instant::now();
    outputs.image(&a.out, &run.image)?;
    let write_ms = since(t);
    run.timings.total = since(start);
    run.timings.plan = plan_ms;
    let diagnostics = gbuffer.diagnostics();
    if let Some(path) = &a.stats {
        outputs.text(path, &stats_json(&run, &scene, &plan, &diagnostics)?)?;
    }
    let tm = &run.timings;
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
        run.lights,
        run.device,
        tm.total,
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
    backend: BackendKind,
    device: &'a str,
    width: u32,
    height: u32,
    lights: usize,
    lights_evaluated: usize,
    timings_ms: &'a Timings,
    pixel_lights: PixelLights,
    gbuffer: Diagnostics,
    plan: PlanStats<'a>,
}

/// The light loop's work: every pixel with every light of the scene, and the pairs
/// the backend evaluated (fewer where the plan left lights out or culled them).
#[derive(Serialize)]
struct PixelLights {
    total: u64,
    evaluated: u64,
}

#[derive(Serialize)]
struct PlanStats<'a> {
    variant: String,
    full: bool,
    left_out: &'a [String],
}

/// What ran, as the run records it (a backend may run another variant than the
/// plan's, e.g. the GPU without tiled culling that does not fit its limits).
fn stats_json(run: &Run, scene: &Scene, plan: &Plan, diagnostics: &Diagnostics) -> Result<String> {
    let stats = Stats {
        backend: run.backend,
        device: &run.device,
        width: run.image.width,
        height: run.image.height,
        lights: scene.lights.len(),
        lights_evaluated: run.lights,
        timings_ms: &run.timings,
        pixel_lights: PixelLights {
            total: run.image.width as u64 * run.image.height as u64 * scene.lights.len() as u64,
            evaluated: run.pixel_lights,
        },
        gbuffer: diagnostics.clone(),
        plan: PlanStats {
            variant: common::variant_name(run),
            full: plan.is_full(),
            left_out: plan.left_out(),
        },
    };
    Ok(serde_json::to_string_pretty(&stats)?)
}
