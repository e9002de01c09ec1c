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
pub struct Opening {
    gpu: Option<std::thread::JoinHandle<illum::Result<Gpu>>>,
    backend: BackendArg,
}

impl Opening {
    pub fn start(backend: BackendArg, device: &str) -> Opening {
        let gpu = (backend == BackendArg::Gpu).then(|| {
            let device = device.to_string();
            std::thread::spawn(move || {
                Gpu::new(GpuOptions {
                    device,
                    ..Default::default()
                })
            })
        });
        Opening { gpu, backend }
    }

    /// The opened backend.
    pub fn finish(mut self) -> Result<Box<dyn Backend>> {
        Ok(match self.backend {
            BackendArg::Gpu => Box::new(join(self.gpu.take())?),
            BackendArg::Cpu => Box::new(FastCpu),
            BackendArg::Reference => Box::new(ReferenceCpu),
        })
    }
}

fn join(handle: Option<std::thread::JoinHandle<illum::Result<Gpu>>>) -> Result<Gpu> {
    let handle = handle.context("the GPU was not being opened")?;
    match handle.join() {
        Ok(gpu) => Ok(gpu?),
        Err(panic) => std::panic::resume_unwind(panic),
    }
}

impl Drop for Opening {
    fn drop(&mut self) {
        if let Some(handle) = self.gpu.take() {
            // Dropping the device here, before the process exits, is the point.
            let _ = handle.join();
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

/// Prints `text` to standard output and flushes it, so that a full disk or a closed
/// pipe is an error the command reports (exit 2) before it commits its files, not a
/// panic.
pub fn out(text: &str) -> Result<()> {
    use std::io::Write;
    let mut stdout = std::io::stdout().lock();
    stdout
        .write_all(text.as_bytes())
        .and_then(|()| stdout.flush())
        .context("writing standard output")
}
