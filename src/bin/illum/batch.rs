//! `illum batch`: many frames, one scene, one device with cached pipelines.

use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Instant;

use anyhow::{Context, Result};
use clap::ValueEnum;

use illum::{io, GBuffer, Image, Plan, PlanOptions};

use crate::common::{self, BackendArg, DeviceArg};

#[derive(Clone, Copy, PartialEq, Eq, ValueEnum)]
enum Format {
    /// Linear float RGB.
    Exr,
    /// 8-bit sRGB, clamped.
    Png,
}

impl Format {
    fn extension(self) -> &'static str {
        match self {
            Format::Exr => "exr",
            Format::Png => "png",
        }
    }
}

#[derive(clap::Args)]
pub struct Args {
    /// The scene: eye, material and lights as JSON.
    #[arg(long, value_name = "SCENE.json")]
    scene: PathBuf,
    /// Where the images go, named after each frame.
    #[arg(long, value_name = "DIR")]
    out_dir: PathBuf,
    /// Output format.
    #[arg(long, value_enum, default_value = "exr")]
    format: Format,
    #[arg(long, value_enum, default_value = "gpu")]
    backend: BackendArg,
    #[command(flatten)]
    device: DeviceArg,
    /// The view layer to read when the EXRs hold several.
    #[arg(long)]
    layer: Option<String>,
    /// Add the KHR_lights_punctual lights of a glTF file.
    #[arg(long, value_name = "FILE.gltf|FILE.glb")]
    lights: Option<PathBuf>,
    /// Leave nothing out, for comparison.
    #[arg(long)]
    full: bool,
    /// The G-buffer frames (OpenEXR).
    #[arg(required = true, value_name = "FRAME.exr")]
    frames: Vec<PathBuf>,
}

/// Three stages on three threads, joined by bounded queues: decode the next EXR,
/// shade the current frame, encode and write the previous one. Device, pipelines and
/// the scene are made once.
pub fn run(a: Args) -> Result<ExitCode> {
    use std::sync::mpsc::sync_channel;
    let scene = common::load_scene(&a.scene, a.lights.as_deref())?;
    std::fs::create_dir_all(&a.out_dir)
        .with_context(|| format!("creating {}", a.out_dir.display()))?;
    let outputs: Vec<PathBuf> = a
        .frames
        .iter()
        .map(|f| {
            let stem = f
                .file_stem()
                .map_or("frame".into(), |s| s.to_string_lossy().into_owned());
            a.out_dir.join(format!("{stem}.{}", a.format.extension()))
        })
        .collect();
    for (f, o) in a.frames.iter().zip(&outputs) {
        anyhow::ensure!(
            f.canonicalize().ok() != o.canonicalize().ok() || !o.exists(),
            "{} would overwrite its own input",
            o.display()
        );
    }
    let backend = common::open(a.backend, &a.device.device)?;
    let total = a.frames.len();
    let start = Instant::now();
    let mut failed: Vec<String> = Vec::new();
    std::thread::scope(|s| -> Result<()> {
        let (read_tx, read_rx) = sync_channel::<(usize, illum::Result<GBuffer>)>(2);
        let (write_tx, write_rx) = sync_channel::<(usize, Image, f64)>(2);
        let frames = &a.frames;
        let layer = a.layer.clone();
        s.spawn(move || {
            for (k, f) in frames.iter().enumerate() {
                if read_tx
                    .send((k, io::exr::read_gbuffer(f, layer.as_deref())))
                    .is_err()
                {
                    break;
                }
            }
        });
        let outputs = &outputs;
        let writer = s.spawn(move || {
            let mut errors = Vec::new();
            for (k, image, ms) in write_rx {
                match io::write_image(&outputs[k], &image) {
                    Ok(()) => {
                        let done = k + 1;
                        let elapsed = start.elapsed().as_secs_f64();
                        let eta = elapsed / done as f64 * (total - done) as f64;
                        eprintln!(
                            "[{done}/{total}] {} ({ms:.1} ms shading; {elapsed:.1} s elapsed, ~{eta:.0} s left)",
                            outputs[k].display()
                        );
                    }
                    Err(e) => errors.push(format!("{}: {e}", outputs[k].display())),
                }
            }
            errors
        });
        for (k, gbuffer) in read_rx {
            let shaded = gbuffer.map_err(anyhow::Error::from).and_then(|g| {
                let plan = Plan::for_gbuffer(&scene, &g, PlanOptions::new().full(a.full))?;
                let t = Instant::now();
                let image = common::shade(backend.as_ref(), &scene, &g, &plan)?.image;
                Ok((image, t.elapsed().as_secs_f64() * 1e3))
            });
            match shaded {
                Ok((image, ms)) => {
                    if write_tx.send((k, image, ms)).is_err() {
                        break;
                    }
                }
                Err(e) => {
                    eprintln!("[{}/{total}] {}: {e:#}", k + 1, a.frames[k].display());
                    failed.push(format!("{}: {e:#}", a.frames[k].display()));
                }
            }
        }
        drop(write_tx);
        failed.extend(writer.join().expect("writer thread"));
        Ok(())
    })?;
    let secs = start.elapsed().as_secs_f64();
    if failed.is_empty() {
        println!(
            "batch: {total} frames in {secs:.2} s ({:.1} frames/s) -> {}",
            total as f64 / secs,
            a.out_dir.display()
        );
        Ok(ExitCode::SUCCESS)
    } else {
        anyhow::bail!(
            "{} of {total} frames failed (the others were written): {}",
            failed.len(),
            failed.join("; ")
        )
    }
}
