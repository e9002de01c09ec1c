//! `illum bench`: error against run time, over a matrix of cases.

mod many_lights;
mod measure;
mod peers;
mod present;

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::{Context, Result};
use serde::Serialize;

use illum::gpu::{Gpu, GpuOptions};

use crate::common::{self, DeviceArg};
use measure::{Backend, Case, Variant};

#[derive(clap::Args)]
pub struct Args {
    /// Image sizes, comma-separated WIDTHxHEIGHT.
    #[arg(long, default_value = "1920x1080,3840x2160", value_delimiter = ',',
          value_parser = common::parse_size)]
    sizes: Vec<(u32, u32)>,
    /// Light counts, comma-separated.
    #[arg(long, default_value = "1,16,256,4096", value_delimiter = ',')]
    lights: Vec<usize>,
    /// Variants, comma-separated (default, plain-sum, compensated, blocked-sum,
    /// compensated-blocks,
    /// blinn, integer-shininess, full, diffuse-only, diffuse-only-full,
    /// ranged-culled, ranged-unculled, each-light), or `all`.
    #[arg(long, default_value = "all", value_delimiter = ',')]
    variants: Vec<String>,
    /// Backends, comma-separated: gpu, cpu.
    #[arg(long, default_value = "gpu,cpu", value_delimiter = ',', value_enum)]
    backends: Vec<Backend>,
    /// Repeats of each case (interleaved); medians are reported.
    #[arg(long, default_value = "5", value_parser = clap::value_parser!(u32).range(1..))]
    repeats: u32,
    #[command(flatten)]
    device: DeviceArg,
    /// Pixels the GPU backend fills, shades and reads back per submission, in place of
    /// its default (65,536 per light): more pixels, fewer submissions and more memory
    /// (BENCHMARKS.md, *The GPU host path in chunks*).
    #[arg(long, value_name = "PIXELS", value_parser = clap::value_parser!(u64).range(1..))]
    pixels_per_chunk: Option<u64>,
    #[command(flatten)]
    many: many_lights::Args,
    /// Write the rows as JSON.
    #[arg(long, value_name = "FILE.json")]
    json: Option<PathBuf>,
    /// Write the table as Markdown.
    #[arg(long, value_name = "FILE.md")]
    markdown: Option<PathBuf>,
    /// Write the error-against-time plot (SVG).
    #[arg(long, value_name = "FILE.svg")]
    plot: Option<PathBuf>,
    #[command(flatten)]
    peers: peers::Args,
}

fn variants(names: &[String]) -> Result<Vec<Variant>> {
    if names.iter().any(|v| v == "all") {
        return Ok(Variant::all().to_vec());
    }
    names
        .iter()
        .map(|v| Variant::parse(v.trim()).with_context(|| format!("--variants: unknown `{v}`")))
        .collect()
}

/// The most lights one bench case may ask for (`--lights`, `--many-lights`,
/// `--dense-lights`): as many as the largest scene file holds (`io::SCENE_JSON_CAP`,
/// about 256 bytes a light). A case holds its lights a few times over (scene, plan,
/// packed), so a count far past this would fail allocating, which aborts.
pub const MAX_LIGHTS: usize = (illum::io::SCENE_JSON_CAP / 256) as usize;

/// Refuses a light count over [`MAX_LIGHTS`] before anything is measured or allocated.
fn check_light_counts(a: &Args) -> Result<()> {
    let counts = [
        ("--lights", &a.lights[..]),
        ("--many-lights", &a.many.many_lights[..]),
        ("--dense-lights", std::slice::from_ref(&a.many.dense_lights)),
    ];
    for (flag, counts) in counts {
        if let Some(n) = counts.iter().find(|&&n| n > MAX_LIGHTS) {
            anyhow::bail!("{flag}: {n} lights, over the bench's cap of {MAX_LIGHTS}");
        }
    }
    Ok(())
}

pub fn run(a: Args) -> Result<ExitCode> {
    crate::guard::checked(
        &[],
        &[
            ("--json", a.json.as_ref()),
            ("--markdown", a.markdown.as_ref()),
            ("--plot", a.plot.as_ref()),
        ],
    )?;
    check_light_counts(&a)?;
    // The table is the point of a run that may take hours: no stdout, no run.
    common::check_stdout()?;
    let variants = variants(&a.variants)?;
    let repeats = a.repeats as usize;
    let gpu = if a.backends.contains(&Backend::Gpu) {
        Some(Gpu::new(GpuOptions {
            device: a.device.device.clone(),
            validation: illum::gpu::Validation::Off,
            max_pixels_per_chunk: a.pixels_per_chunk,
            ..Default::default()
        })?)
    } else {
        None
    };
    if a.peers.requested() {
        if let Some(g) = &gpu {
            eprintln!("bench: GPU device {}", g.info());
        }
        let (rows, table) = peers::run(&a.peers, repeats, gpu.as_ref())?;
        common::out(&format!("{table}\n"))?;
        if let Some(p) = &a.json {
            common::write_text(p, &serde_json::to_string_pretty(&rows)?)?;
        }
        if let Some(p) = &a.markdown {
            common::write_text(p, &table)?;
        }
        return Ok(ExitCode::SUCCESS);
    }
    if !a.many.many_lights.is_empty() {
        let (json, md) = (a.json.as_deref(), a.markdown.as_deref());
        return many_lights::report(&a.many, &a.backends, repeats, gpu.as_ref(), json, md);
    }
    eprintln!("bench: measuring the machine's FMA and memory limits");
    let machine = measure::measure_machine();
    let mut cases = Vec::new();
    for &(width, height) in &a.sizes {
        for &lights in &a.lights {
            for &variant in &variants {
                for &backend in &a.backends {
                    cases.push(Case {
                        variant,
                        backend,
                        width,
                        height,
                        lights,
                    });
                }
            }
        }
    }
    if let Some(g) = &gpu {
        eprintln!("bench: GPU device {}", g.info());
    }
    let rows = measure::run(&cases, repeats, gpu.as_ref(), &machine, |m| {
        eprintln!("bench: {m}")
    })?;
    let table = present::markdown(&rows, &machine);
    common::out(&format!("{table}\n"))?;
    if let Some(p) = &a.json {
        #[derive(Serialize)]
        struct Out<'a> {
            machine: &'a measure::Machine,
            device: Option<String>,
            rows: &'a [measure::Row],
        }
        let out = Out {
            machine: &machine,
            device: gpu.as_ref().map(|g| g.info().to_string()),
            rows: &rows,
        };
        common::write_text(p, &serde_json::to_string_pretty(&out)?)?;
    }
    if let Some(p) = &a.markdown {
        common::write_text(p, &table)?;
    }
    if let Some(p) = &a.plot {
        common::write_text(p, &present::plot_svg(&rows))?;
    }
    Ok(ExitCode::SUCCESS)
}
