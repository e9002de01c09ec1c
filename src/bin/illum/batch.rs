//! `illum batch`: many frames, one scene, one device with cached pipelines; a worker
//! for render farms (frame sequences, shards, resume, exit codes a scheduler can act
//! on, progress a driver can read, the GPU the scheduler assigned).

mod jobs;
mod outcome;
mod pipeline;
mod progress;

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::{bail, Context, Result};
use clap::ValueEnum;

use illum::frames::{self, Pattern};
use illum::gpu::{Gpu, GpuOptions};
use illum::Backend;

use crate::common::{self, BackendArg, DeviceArg};
use crate::interrupt;
use jobs::{Inputs, Job, Task};
use progress::{Mode, Progress, Start};

#[derive(Clone, Copy, PartialEq, Eq, ValueEnum)]
enum Format {
    /// Linear float RGB.
    Exr,
    /// 8-bit sRGB, clamped.
    Png,
}

#[derive(clap::Args)]
#[command(after_help = outcome::HELP)]
pub struct Args {
    /// The scene: eye, material and lights as JSON.
    #[arg(
        long,
        value_name = "SCENE.json",
        required_unless_present = "task_count"
    )]
    scene: Option<PathBuf>,
    /// Add the KHR_lights_punctual lights of a glTF file.
    #[arg(long, value_name = "FILE.gltf|FILE.glb")]
    lights: Option<PathBuf>,
    /// The G-buffer sequence: `#` is one padded digit (f.####.exr), `@` the unpadded
    /// number, or printf's %04d.
    #[arg(
        long,
        value_name = "PATTERN",
        requires = "frames",
        conflicts_with = "files"
    )]
    input: Option<String>,
    /// The frames of --input: 1001-1100, 1-10x2 or 1-10:2 (step), 1,5,10-20, -5-5.
    #[arg(
        long,
        value_name = "SPEC",
        requires = "input",
        allow_hyphen_values = true
    )]
    frames: Option<String>,
    /// Where each frame goes: the tokens of --input, and {stem} for the input's file
    /// name without its extension. Folders are made as needed.
    #[arg(long, value_name = "PATTERN", conflicts_with_all = ["out_dir", "format"])]
    output: Option<String>,
    /// Short for --output DIR/{stem}.FORMAT.
    #[arg(long, value_name = "DIR", required_unless_present_any = ["output", "task_count"])]
    out_dir: Option<PathBuf>,
    /// The format with --out-dir (default exr).
    #[arg(long, value_enum)]
    format: Option<Format>,
    /// Split the frames into chunks of K (a farm task each).
    #[arg(long, value_name = "K")]
    chunk_size: Option<usize>,
    /// Shade chunk I (from 0); `auto` reads ILLUM_TASK_INDEX, else
    /// SLURM_ARRAY_TASK_ID, else JOB_COMPLETION_INDEX (Kubernetes indexed jobs).
    #[arg(long, value_name = "I|auto", requires = "chunk_size")]
    task_index: Option<String>,
    /// Print the number of chunks and exit (for `--array=0-$((n-1))`).
    #[arg(long, requires = "chunk_size")]
    task_count: bool,
    /// Skip frames whose output is a complete image of the input's size (read from
    /// the headers); an empty, cut or wrong-size file there is shaded again.
    #[arg(long)]
    skip_existing: bool,
    /// Progress: a bar on a terminal (auto), lines (human), JSON lines on stdout
    /// (json), OpenJD/Deadline lines on stdout (openjd), or none.
    #[arg(long, value_enum, default_value = "auto")]
    progress: Mode,
    #[arg(long, value_enum, default_value = "gpu")]
    backend: BackendArg,
    #[command(flatten)]
    device: DeviceArg,
    /// The view layer to read when the EXRs hold several.
    #[arg(long)]
    layer: Option<String>,
    /// The most memory a frame's header may claim for its decoded samples, in MiB
    /// (width x height x every channel's sample size); a frame over it is a bad frame.
    #[arg(long, value_name = "MIB", default_value_t = illum::io::exr::ReadOptions::DEFAULT_MAX_BYTES >> 20)]
    max_gbuffer_mib: u64,
    /// Leave nothing out, for comparison.
    #[arg(long)]
    full: bool,
    /// The G-buffer frames (OpenEXR), instead of --input and --frames.
    #[arg(value_name = "FRAME.exr", required_unless_present = "input")]
    files: Vec<PathBuf>,
}

/// What this process shades, before anything is opened.
struct Assigned {
    todo: Vec<Job>,
    existing: Vec<Job>,
    task: Option<Task>,
    frames: String,
}

pub fn run(a: Args) -> Result<ExitCode> {
    interrupt::graceful();
    crate::fatal::out_of_memory_exits(outcome::TRANSIENT);
    let output = match (&a.output, &a.out_dir) {
        (Some(o), _) => Pattern::parse(o, true)?,
        (None, Some(dir)) => {
            let ext = match a.format.unwrap_or(Format::Exr) {
                Format::Exr => "exr",
                Format::Png => "png",
            };
            Pattern::stem_in(dir, ext)
        }
        (None, None) => Pattern::parse("{stem}.exr", true)?,
    };
    let inputs = match (&a.input, &a.frames) {
        (Some(pattern), Some(frames)) => Inputs::Sequence { pattern, frames },
        _ => Inputs::List(&a.files),
    };
    let all = jobs::All::new(inputs, &output)?;
    if a.task_count {
        let k = a.chunk_size.context("--task-count needs --chunk-size")?;
        anyhow::ensure!(k >= 1, "--chunk-size must be at least 1");
        // The count is the whole answer, so failing to write it is an error (exit 2).
        common::out(&format!("{}\n", frames::chunk_count(all.len(), k)))
            .context("writing the task count")?;
        return Ok(ExitCode::SUCCESS);
    }
    let assigned = assign(&a, &all)?;
    let scene_path = a.scene.as_deref().context("--scene is required")?;
    let scene = common::load_scene(scene_path, a.lights.as_deref())?;
    let (backend, (name, uuid, driver)) = match open(&a) {
        Ok(b) => b,
        Err(e) if outcome::is_device_error(&e) => {
            progress::log(&format!("illum: error: {}", common::error_line(&e)));
            return Ok(ExitCode::from(outcome::NO_DEVICE));
        }
        Err(e) => return Err(e),
    };
    let total = assigned.todo.len() + assigned.existing.len();
    let progress = Progress::new(a.progress, total);
    progress.start(&Start {
        host: hostname(),
        device_name: &name,
        device_uuid: uuid.as_deref(),
        device_driver: &driver,
        assignment: illum::gpu::assign::assignment().map(|x| x.to_string()),
        task: assigned.task.as_ref(),
        frames: assigned.frames.clone(),
        total,
    });
    for j in &assigned.existing {
        progress.skip(j);
    }
    let worst = pipeline::run(&pipeline::Run {
        scene: &scene,
        backend: backend.as_ref(),
        jobs: &assigned.todo,
        progress: &progress,
        layer: a.layer.as_deref(),
        read: illum::io::exr::ReadOptions {
            max_bytes: a.max_gbuffer_mib.saturating_mul(1 << 20),
        },
        full: a.full,
    });
    for m in backend.take_validation_messages() {
        progress::log(&format!("illum: validation: {m}"));
    }
    let signal = interrupt::requested();
    let code = match signal {
        Some(s) => {
            illum::io::remove_temporaries();
            interrupt::exit_code(s)
        }
        None => worst.map_or(0, |w| w.code()),
    };
    let signal_name = signal.map(|s| if s == 2 { "SIGINT" } else { "SIGTERM" });
    progress.end(code, signal_name);
    Ok(ExitCode::from(code))
}

/// The shard, checked (names, collisions, inputs), the skipped frames, and a check
/// that every frame left to shade exists.
fn assign(a: &Args, all: &jobs::All) -> Result<Assigned> {
    let (jobs, task) = match (a.chunk_size, &a.task_index) {
        (Some(k), Some(i)) => {
            let (index, source) = jobs::task_index(i)?;
            let (jobs, task) = jobs::shard(all, k, index, source)?;
            (jobs, Some(task))
        }
        (Some(_), None) => bail!("--chunk-size needs --task-index I|auto (or --task-count)"),
        (None, _) => (all.jobs(0..all.len())?, None),
    };
    for j in &jobs {
        check_extension(j)?;
    }
    let mut scene_files: Vec<(&str, &std::path::Path)> = Vec::new();
    if let Some(p) = &a.scene {
        scene_files.push(("--scene", p));
    }
    if let Some(p) = &a.lights {
        scene_files.push(("--lights", p));
    }
    all.check(&jobs, &scene_files)?;
    let frames = if jobs.iter().all(|j| j.frame.is_some()) && !jobs.is_empty() {
        let numbers: Vec<i64> = jobs.iter().filter_map(|j| j.frame).collect();
        frames::describe(&numbers)
    } else {
        format!("{} file(s)", jobs.len())
    };
    let (todo, existing) = if a.skip_existing {
        jobs::split_existing(jobs)
    } else {
        (jobs, Vec::new())
    };
    jobs::check_inputs(&todo)?;
    Ok(Assigned {
        todo,
        existing,
        task,
        frames,
    })
}

/// The device's name, UUID and driver, for the first log line.
type DeviceLine = (String, Option<String>, String);

fn open(a: &Args) -> Result<(Box<dyn Backend>, DeviceLine)> {
    if a.backend != BackendArg::Gpu {
        let backend = common::open(a.backend, &a.device.device)?;
        let name = backend.device_name();
        return Ok((backend, (name, None, "illum".into())));
    }
    let gpu = Gpu::new(GpuOptions {
        device: a.device.device.clone(),
        ..Default::default()
    })?;
    let i = gpu.info();
    let line = (i.name.clone(), i.uuid.clone(), i.driver.clone());
    Ok((Box::new(gpu), line))
}

fn check_extension(j: &Job) -> Result<()> {
    let ext = j
        .output
        .extension()
        .map(|e| e.to_string_lossy().to_lowercase());
    match ext.as_deref() {
        Some("exr" | "png") => Ok(()),
        _ => bail!(
            "{}: the output must end in .exr (linear float) or .png (sRGB)",
            j.output.display()
        ),
    }
}

/// The machine's name for the first log line, without a call into libc.
fn hostname() -> String {
    std::fs::read_to_string("/proc/sys/kernel/hostname")
        .ok()
        .or_else(|| std::env::var("HOSTNAME").ok())
        .map(|h| h.trim().to_string())
        .filter(|h| !h.is_empty())
        .unwrap_or_else(|| "unknown-host".into())
}
