//! `illum conform`: the GPU against the f64 reference on one G-buffer and scene.

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::Result;

use illum::compare;
use illum::cpu::reference;
use illum::{Plan, PlanOptions};

use crate::common::{self, BackendArg, DeviceArg, Inputs};
use crate::report;

#[derive(clap::Args)]
pub struct Args {
    #[command(flatten)]
    inputs: Inputs,
    #[command(flatten)]
    device: DeviceArg,
    /// Write summary.txt, report.json, heatmap.png (+ heatmap.svg with its legend),
    /// histogram.svg and mask.png (pixel classes) here.
    #[arg(long, value_name = "DIR")]
    report: Option<PathBuf>,
    /// Leave nothing out (every term, channel and light), for comparison.
    #[arg(long)]
    full: bool,
}

pub fn run(a: Args) -> Result<ExitCode> {
    let (scene, gbuffer) = common::load(&a.inputs)?;
    let plan = Plan::for_gbuffer(&scene, &gbuffer, PlanOptions::new().full(a.full))?;
    let gpu = common::open(BackendArg::Gpu, &a.device.device)?;
    let run = common::shade(gpu.as_ref(), &scene, &gbuffer, &plan)?;
    let c = compare::compare(&run.image, &reference::shade(&scene, &gbuffer));
    let summary = report::summary_text(&c, &run, &gbuffer);
    // All or nothing: the report's files are renamed into place only once all of
    // them are written and the summary is out.
    match &a.report {
        Some(dir) => {
            let outputs = report::stage(dir, &c, &summary, &gbuffer)?;
            common::out(&format!("{summary}report written to {}\n", dir.display()))?;
            outputs.commit()?;
        }
        None => common::out(&summary)?,
    }
    Ok(if c.within_tolerance() {
        ExitCode::SUCCESS
    } else {
        ExitCode::from(1)
    })
}
