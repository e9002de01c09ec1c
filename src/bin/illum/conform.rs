//! `illum conform`: the GPU against the f64 reference, on one G-buffer and scene, or
//! on the built-in suite (`--suite`, in `conform/suite.rs`).

mod suite;

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::{Context, Result};

use illum::compare;
use illum::cpu::reference;
use illum::{Plan, PlanOptions};

use crate::common::{self, BackendArg, Inputs};
use crate::guard;
use crate::report;

/// The f32 backends the suite can hold to the reference.
#[derive(Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
enum SuiteBackend {
    /// Vulkan compute shader (f32), with the precision probe.
    Gpu,
    /// The fast CPU backend (f32, SIMD, every core).
    Cpu,
}

#[derive(clap::Args)]
pub struct Args {
    /// The G-buffer: an OpenEXR file with Normal, Position and DiffCol channels.
    #[arg(long, value_name = "FRAME.exr", required_unless_present = "suite")]
    gbuffer: Option<PathBuf>,
    /// The scene: eye, material and lights as JSON (see the README).
    #[arg(long, value_name = "SCENE.json", required_unless_present = "suite")]
    scene: Option<PathBuf>,
    /// The view layer to read when the EXR holds several (e.g. ViewLayer).
    #[arg(long, conflicts_with = "suite")]
    layer: Option<String>,
    /// Add the KHR_lights_punctual lights of a glTF file (.gltf or .glb) to the
    /// scene's lights.
    #[arg(long, value_name = "FILE.gltf|FILE.glb", conflicts_with = "suite")]
    lights: Option<PathBuf>,
    /// The most memory the G-buffer's header may claim for its decoded samples, in
    /// MiB (width x height x every channel's sample size); checked before reading.
    #[arg(long, value_name = "MIB", default_value_t = illum::io::exr::ReadOptions::DEFAULT_MAX_BYTES >> 20)]
    max_gbuffer_mib: u64,
    /// Vulkan device: auto (a real GPU if any, else lavapipe), lavapipe, an index from
    /// `illum devices`, or part of a device name; with --suite also `all`.
    #[arg(long, default_value = "auto", value_name = "D")]
    device: String,
    /// Write summary.txt, report.json, heatmap.png (+ heatmap.svg with its legend),
    /// histogram.svg and mask.png (pixel classes) here; with --suite, one folder per
    /// case that did not pass.
    #[arg(long, value_name = "DIR")]
    report: Option<PathBuf>,
    /// Leave nothing out (every term, channel and light), for comparison.
    #[arg(long, conflicts_with = "suite")]
    full: bool,
    /// Run the built-in conformance suite and the precision probe instead of one
    /// G-buffer and scene.
    #[arg(long)]
    suite: bool,
    /// With --suite: write the JSON log here.
    #[arg(long, value_name = "F", requires = "suite")]
    json: Option<PathBuf>,
    /// With --suite: run only the cases whose name contains PATTERN (several patterns
    /// separated by commas).
    #[arg(long, value_name = "PATTERN", requires = "suite")]
    filter: Option<String>,
    /// With --suite: the backend to hold to the reference (the GPU, or the fast CPU
    /// backend).
    #[arg(long, value_enum, default_value = "gpu", requires = "suite")]
    backend: SuiteBackend,
    /// With --suite: shade with this WGSL instead of illum's shader (same interface),
    /// to see that the suite catches a wrong one.
    #[arg(long, value_name = "SHADER.wgsl", requires = "suite")]
    shader: Option<PathBuf>,
}

pub fn run(a: Args) -> Result<ExitCode> {
    // The summary is the point of the run: no stdout, no run.
    common::check_stdout()?;
    if a.suite {
        let shader_input: Vec<(&str, &std::path::Path)> =
            a.shader.iter().map(|p| ("--shader", p.as_path())).collect();
        guard::checked(&shader_input, &[("--json", a.json.as_ref())])?;
        let shader = match &a.shader {
            Some(path) => {
                let text = std::fs::read_to_string(path)
                    .with_context(|| format!("reading {}", path.display()))?;
                // Before any case: one error with its line, not a failure per variant.
                illum::shader::check_source(&text, &path.display().to_string())?;
                Some(text)
            }
            None => None,
        };
        return suite::run(&suite::Options {
            cpu: a.backend == SuiteBackend::Cpu,
            shader,
            device: &a.device,
            report: a.report.as_deref(),
            json: a.json.as_deref(),
            filter: a.filter.as_deref(),
        });
    }
    let inputs = Inputs {
        gbuffer: a.gbuffer.expect("clap requires --gbuffer without --suite"),
        scene: a.scene.expect("clap requires --scene without --suite"),
        layer: a.layer,
        lights: a.lights,
        max_gbuffer_mib: a.max_gbuffer_mib,
    };
    let report_files: Vec<(String, PathBuf)> = a
        .report
        .iter()
        .flat_map(|dir| {
            report::FILES
                .iter()
                .map(|f| (format!("--report {f}"), dir.join(f)))
        })
        .collect();
    let outputs: Vec<(&str, Option<&PathBuf>)> = report_files
        .iter()
        .map(|(what, path)| (what.as_str(), Some(path)))
        .collect();
    guard::claims(&inputs, &outputs)?;
    let (scene, gbuffer) = common::load(&inputs, a.full)?;
    let plan = Plan::for_gbuffer(&scene, &gbuffer, PlanOptions::new().full(a.full))?;
    let gpu = common::open(BackendArg::Gpu, &a.device)?;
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
