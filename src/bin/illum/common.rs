//! What several commands share: the input arguments, loading, the backend choice,
//! and small atomic writes.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use clap::ValueEnum;

use illum::gpu::{Gpu, GpuOptions};
use illum::{io, Backend, FastCpu, GBuffer, Plan, ReferenceCpu, Run, Scene};

/// Which backend shades.
#[derive(Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum BackendArg {
    /// Vulkan compute shader (f32).
    Gpu,
    /// The fast CPU backend (f32, SIMD, every core).
    Cpu,
    /// The f64 reference, the definition the others are held to.
    Reference,
}

#[derive(clap::Args)]
pub struct Inputs {
    /// The G-buffer: an OpenEXR file with Normal, Position and DiffCol channels.
    #[arg(long, value_name = "FRAME.exr")]
    pub gbuffer: PathBuf,
    /// The scene: eye, material and lights as JSON (see the README).
    #[arg(long, value_name = "SCENE.json")]
    pub scene: PathBuf,
    /// The view layer to read when the EXR holds several (e.g. ViewLayer).
    #[arg(long)]
    pub layer: Option<String>,
    /// Add the KHR_lights_punctual lights of a glTF file (.gltf or .glb) to the
    /// scene's lights.
    #[arg(long, value_name = "FILE.gltf|FILE.glb")]
    pub lights: Option<PathBuf>,
    /// The most memory the G-buffer's header may claim for its decoded samples, in
    /// MiB (width x height x every channel's sample size); checked before reading.
    #[arg(long, value_name = "MIB", default_value_t = illum::io::exr::ReadOptions::DEFAULT_MAX_BYTES >> 20)]
    pub max_gbuffer_mib: u64,
}

#[derive(clap::Args)]
pub struct DeviceArg {
    /// Vulkan device: auto (the GPU a scheduler assigned through CUDA_VISIBLE_DEVICES,
    /// ROCR_VISIBLE_DEVICES or SLURM_JOB_GPUS; else a real GPU if any, else lavapipe),
    /// lavapipe, an index from `illum devices`, uuid:UUID, pci:DOMAIN:BUS:DEV.FN, or
    /// part of a device name.
    #[arg(long, default_value = "auto", value_name = "D", env = "ILLUM_DEVICE")]
    pub device: String,
}

/// `WIDTHxHEIGHT`, each side 1..=16384 (a clap value parser).
pub fn parse_size(s: &str) -> Result<(u32, u32)> {
    let (w, h) = s
        .split_once(['x', 'X'])
        .context("must be WIDTHxHEIGHT, e.g. 960x540")?;
    let w: u32 = w.trim().parse().context("bad width")?;
    let h: u32 = h.trim().parse().context("bad height")?;
    anyhow::ensure!(
        (1..=16384).contains(&w) && (1..=16384).contains(&h),
        "each side must be 1..=16384"
    );
    Ok((w, h))
}

/// The scene file, with the lights of `lights` (glTF) added and validated.
pub fn load_scene(path: &Path, lights: Option<&Path>) -> Result<Scene> {
    let mut scene = Scene::from_file(path)?;
    if let Some(path) = lights {
        scene.lights.extend(io::gltf::read_lights(path)?);
        scene
            .validate()
            .with_context(|| format!("lights from {}", path.display()))?;
    }
    Ok(scene)
}

/// The scene, then the G-buffer, refused from its header alone when it lacks a pass
/// the scene's plan (`--full` when `full`) reads.
pub fn load(inputs: &Inputs, full: bool) -> Result<(Scene, GBuffer)> {
    let scene = load_scene(&inputs.scene, inputs.lights.as_deref())?;
    let options = io::exr::ReadOptions {
        max_bytes: inputs.max_gbuffer_mib.saturating_mul(1 << 20),
    };
    let plan = illum::PlanOptions::new().full(full);
    let required = |origin: &str, h: &_| Plan::check_header(&scene, plan, origin, h);
    let gbuffer = io::exr::read_gbuffer_for(
        &inputs.gbuffer,
        inputs.layer.as_deref(),
        &options,
        &required,
    )?;
    Ok((scene, gbuffer))
}

/// Stages the pixel-class mask of `g` as a PNG at `path`.
pub fn stage_mask(outputs: &mut io::Outputs, path: &Path, g: &GBuffer) -> Result<()> {
    outputs.rgb8(path, g.width(), g.height(), &g.class_mask())?;
    Ok(())
}

pub fn write_text(path: &Path, text: &str) -> Result<()> {
    io::write_atomically(path, |tmp| {
        std::fs::write(tmp, text).map_err(|source| illum::Error::Io {
            path: path.into(),
            source,
        })
    })?;
    Ok(())
}

/// A backend being opened. The GPU's device is created on another thread while the
/// inputs are read; the thread is always joined, also when the command fails before
/// it needs the device, because a process that exits while a thread is inside
/// `vkCreateDevice` runs the driver's destructors under it (and crashes).
///
/// When no thread can be started (`ulimit -v`, `ulimit -u`), the device is opened on
/// this thread in [`Opening::finish`] instead: later, never a panic.
pub struct Opening {
    gpu: Option<Device>,
    backend: BackendArg,
    device: String,
}

/// The device thread, and whether it began its work: Rust's runtime panics in a new
/// thread whose signal stack it cannot map (a `ulimit -v` near the process's size),
/// before the work starts; such a device is opened on the caller's thread instead.
struct Device {
    thread: std::thread::JoinHandle<illum::Result<Gpu>>,
    began: std::sync::Arc<std::sync::atomic::AtomicBool>,
}

fn open_gpu(device: String) -> illum::Result<Gpu> {
    Gpu::new(GpuOptions {
        device,
        ..Default::default()
    })
}

impl Opening {
    pub fn start(backend: BackendArg, device: &str) -> Opening {
        let gpu = (backend == BackendArg::Gpu)
            .then(|| {
                let device = device.to_string();
                let began = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
                let flag = began.clone();
                std::thread::Builder::new()
                    .name("open-device".into())
                    .spawn(move || {
                        flag.store(true, std::sync::atomic::Ordering::SeqCst);
                        open_gpu(device)
                    })
                    .ok()
                    .map(|thread| Device { thread, began })
            })
            .flatten();
        Opening {
            gpu,
            backend,
            device: device.to_string(),
        }
    }

    /// The opened backend.
    pub fn finish(mut self) -> Result<Box<dyn Backend>> {
        Ok(match self.backend {
            BackendArg::Gpu => Box::new(match self.gpu.take() {
                Some(device) => match join(device)? {
                    Some(gpu) => gpu,
                    None => open_gpu(std::mem::take(&mut self.device))?,
                },
                None => open_gpu(std::mem::take(&mut self.device))?,
            }),
            BackendArg::Cpu => Box::new(FastCpu),
            BackendArg::Reference => Box::new(ReferenceCpu),
        })
    }
}

/// The opened device, or `None` when its thread failed before it began.
fn join(device: Device) -> Result<Option<Gpu>> {
    match device.thread.join() {
        Ok(gpu) => Ok(Some(gpu?)),
        Err(_) if !device.began.load(std::sync::atomic::Ordering::SeqCst) => Ok(None),
        Err(panic) => std::panic::resume_unwind(panic),
    }
}

impl Drop for Opening {
    fn drop(&mut self) {
        if let Some(device) = self.gpu.take() {
            // Dropping the device here, before the process exits, is the point.
            let _ = device.thread.join();
        }
    }
}

/// Opens `backend` on this thread.
pub fn open(backend: BackendArg, device: &str) -> Result<Box<dyn Backend>> {
    Opening::start(backend, device).finish()
}

/// Shades with `backend` and prints what its validation layer reported.
pub fn shade(backend: &dyn Backend, scene: &Scene, gbuffer: &GBuffer, plan: &Plan) -> Result<Run> {
    let run = backend.shade(scene, gbuffer, plan);
    for m in backend.take_validation_messages() {
        eprintln!("illum: validation: {m}");
    }
    Ok(run?)
}

/// The variant a run names in reports.
pub fn variant_name(run: &Run) -> String {
    run.variant.map_or_else(
        || "reference (every term and light)".into(),
        |v| v.to_string(),
    )
}

/// Prints `text` to standard output and flushes it, so that a full disk, a closed
/// pipe or a closed descriptor is an error the command reports (exit 2) before it
/// commits its files, not a panic or a report lost without a word.
pub fn out(text: &str) -> Result<()> {
    use std::io::Write;
    check_stdout()?;
    let mut stdout = std::io::stdout().lock();
    stdout
        .write_all(text.as_bytes())
        .and_then(|()| stdout.flush())
        .context("writing standard output")
}

/// Fails when standard output was closed at start (see [`stdout_was_closed`]):
/// [`out`] checks it, and commands that run long before they report check it first.
pub fn check_stdout() -> Result<()> {
    anyhow::ensure!(
        !stdout_was_closed(),
        "writing standard output: it was closed when illum started (`>&-`); \
         redirect it to a file or /dev/null instead"
    );
    Ok(())
}

/// Whether descriptor 1 was closed when the process started. Rust's runtime opens
/// /dev/null over a closed standard descriptor before `main`, after which writes
/// succeed and the report is lost without a word; so this is recorded earlier, by a
/// function the loader runs before the runtime starts (`.init_array`).
pub fn stdout_was_closed() -> bool {
    STDOUT_CLOSED.load(std::sync::atomic::Ordering::Relaxed)
}

static STDOUT_CLOSED: std::sync::atomic::AtomicBool = std::sync::atomic::AtomicBool::new(false);

#[cfg(target_os = "linux")]
#[used]
#[link_section = ".init_array"]
static RECORD_STDOUT: extern "C" fn() = record_stdout;

#[cfg(target_os = "linux")]
extern "C" fn record_stdout() {
    // SAFETY: F_GETFD reads a descriptor's flags; it touches no memory.
    let closed = unsafe { libc::fcntl(1, libc::F_GETFD) } == -1;
    STDOUT_CLOSED.store(closed, std::sync::atomic::Ordering::Relaxed);
}

/// The most bytes of an error line: room for two paths as long as Linux allows and
/// the names in them, each capped by the library (`illum::error::NAME_CAP`).
const LINE_CAP: usize = 16 << 10;

/// An error and its causes as one line, as anyhow's `{:#}` writes them, less a cause
/// its error already ends with (illum's errors quote their cause: `Error::Io` is
/// `path: cause`, which the chain would repeat), and escaped whole: contexts quote
/// paths and names the library never saw.
pub fn error_line(e: &anyhow::Error) -> String {
    let mut line = String::new();
    for cause in e.chain() {
        let text = cause.to_string();
        if line.ends_with(&text) {
            continue;
        }
        if !line.is_empty() {
            line.push_str(": ");
        }
        line.push_str(&text);
    }
    illum::error::escaped_within(&line, LINE_CAP).into_owned()
}
