//! `illum demo`: the embedded scene, shaded and checked, with no input files.

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::Result;

use illum::compare;
use illum::cpu::reference;
use illum::{io, Plan, PlanOptions};

use crate::common::{self, BackendArg, DeviceArg};
use crate::guard;

#[derive(clap::Args)]
pub struct Args {
    #[arg(long, default_value = "illum-demo.png", value_name = "FILE")]
    out: PathBuf,
    /// Image size, WIDTHxHEIGHT.
    #[arg(long, default_value = "960x540", value_parser = common::parse_size)]
    size: (u32, u32),
    #[arg(long, value_enum, default_value = "gpu")]
    backend: BackendArg,
    #[command(flatten)]
    device: DeviceArg,
    /// Also write the demo's G-buffer (EXR) and scene (JSON), to try `illum shade`.
    #[arg(long, value_name = "FRAME.exr")]
    write_gbuffer: Option<PathBuf>,
    #[arg(long, value_name = "SCENE.json")]
    write_scene: Option<PathBuf>,
    /// The most memory the demo's G-buffer may take, in MiB (width x height x its nine
    /// f32 channels), as `shade` counts a G-buffer file; checked before anything is made.
    #[arg(long, value_name = "MIB", default_value_t = illum::io::exr::ReadOptions::DEFAULT_MAX_BYTES >> 20)]
    max_gbuffer_mib: u64,
}

/// Normal, Position and DiffCol: three f32 channels each.
const GBUFFER_BYTES_PER_PIXEL: u64 = 9 * 4;

/// Refuses a size whose G-buffer is over the budget before it is made: 16384x16384
/// would take 9 GiB for the G-buffer alone and more to shade and check it.
fn check_budget(a: &Args) -> Result<()> {
    let (w, h) = a.size;
    let claimed = u64::from(w) * u64::from(h) * GBUFFER_BYTES_PER_PIXEL;
    let budget = a.max_gbuffer_mib.saturating_mul(1 << 20);
    if claimed > budget {
        return Err(illum::Error::Budget {
            origin: format!("demo --size {w}x{h}"),
            what: "the demo's G-buffer".into(),
            claimed,
            budget,
        }
        .into());
    }
    Ok(())
}

pub fn run(a: Args) -> Result<ExitCode> {
    let (w, h) = a.size;
    io::image_format(&a.out)?;
    guard::checked(
        &[],
        &[
            ("--out", Some(&a.out)),
            ("--write-gbuffer", a.write_gbuffer.as_ref()),
            ("--write-scene", a.write_scene.as_ref()),
        ],
    )?;
    check_budget(&a)?;
    let (scene, gbuffer) = illum::demo::default_scene(w, h);
    // All or nothing: every file is renamed into place only after the last line is out.
    let mut outputs = io::Outputs::new();
    if let Some(p) = &a.write_gbuffer {
        outputs.gbuffer(p, &gbuffer, "ViewLayer", false)?;
    }
    if let Some(p) = &a.write_scene {
        outputs.text(p, &serde_json::to_string_pretty(&scene)?)?;
    }
    let plan = Plan::for_gbuffer(&scene, &gbuffer, PlanOptions::new())?;
    let backend = common::open(a.backend, &a.device.device)?;
    let run = common::shade(backend.as_ref(), &scene, &gbuffer, &plan)?;
    outputs.image(&a.out, &run.image)?;
    let mut text = format!(
        "demo: {w}x{h}, {} lights, on {}: {:.1} ms (compute {:.1} ms) -> {}\n",
        run.lights,
        run.device,
        run.timings.total,
        run.timings.compute,
        a.out.display()
    );
    if a.backend == BackendArg::Gpu {
        let c = compare::compare(&run.image, &reference::shade(&scene, &gbuffer));
        text += &format!(
            "demo: GPU vs f64 reference: max abs {:.2e}, max rel {:.2e}, {}\n",
            c.max_abs_err,
            c.max_rel_err,
            if c.within_tolerance() {
                "within the derived tolerance"
            } else {
                "OUTSIDE the derived tolerance (run `illum conform`)"
            }
        );
    }
    common::out(&text)?;
    outputs.commit()?;
    Ok(ExitCode::SUCCESS)
}
