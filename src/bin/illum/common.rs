//! What several commands share: the input arguments, loading, the backend choice,
//! and small atomic writes.

use std::path::{Path, PathBuf};

use std::time::Instant;

use anyhow::{Context, Result};
use clap::ValueEnum;
use serde::Serialize;

use illum::cpu::reference;
use illum::gpu::{Gpu, GpuOptions, Timings};
use illum::{io, GBuffer, Image, Plan, Scene};

/// Which backend shades.
#[derive(Clone, Copy, PartialEq, Eq, ValueEnum, Serialize)]
#[serde(rename_all = "lowercase")]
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
    /// Vulkan device: auto (a real GPU if any, else lavapipe), lavapipe, an index from
    /// `illum devices`, or part of a device name.
    #[arg(long, default_value = "auto", value_name = "D")]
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

pub fn load(inputs: &Inputs) -> Result<(Scene, GBuffer)> {
    let scene = load_scene(&inputs.scene, inputs.lights.as_deref())?;
    let options = io::exr::ReadOptions {
        max_bytes: inputs.max_gbuffer_mib.saturating_mul(1 << 20),
    };
    let gbuffer = io::exr::read_gbuffer_with(&inputs.gbuffer, inputs.layer.as_deref(), &options)?;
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

/// What a command reports about the backend that shaded.
pub struct Shaded {
    pub backend: BackendArg,
    pub device: String,
    pub timings: Timings,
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

/// The GPU backend being opened on another thread, so that device creation overlaps
/// reading the inputs.
///
/// Dropping it joins the thread. That is what keeps an ordinary error (a missing
/// channel, found while the device is still being created) from crashing: returning
/// from `main` runs `exit()`, whose atexit handlers tear down the Vulkan driver and
/// its LLVM while the other thread is still inside `vkCreateDevice`, and the two
/// corrupt each other's state (double frees, SIGSEGV, SIGABRT). Joined here, no
/// thread is inside the driver when `main` returns, on every path, and the `Gpu` it
/// made is dropped in order (device before instance) on this thread.
pub struct PendingGpu(Option<std::thread::JoinHandle<illum::Result<Gpu>>>);

impl PendingGpu {
    /// Waits for the device.
    pub fn wait(mut self) -> illum::Result<Gpu> {
        match self.0.take().map(std::thread::JoinHandle::join) {
            Some(Ok(result)) => result,
            Some(Err(panic)) => std::panic::resume_unwind(panic),
            None => Err(illum::Error::NoDevice),
        }
    }
}

impl Drop for PendingGpu {
    fn drop(&mut self) {
        if let Some(handle) = self.0.take() {
            // The device is not needed: only the join matters (see above).
            let _ = handle.join();
        }
    }
}

/// Starts opening the GPU backend on another thread.
pub fn open_gpu(device: &str) -> PendingGpu {
    let device = device.to_string();
    PendingGpu(Some(std::thread::spawn(move || {
        Gpu::new(GpuOptions {
            device,
            ..Default::default()
        })
    })))
}

/// Shades with `backend`; `early`: the GPU backend, already being opened.
pub fn shade(
    scene: &Scene,
    gbuffer: &GBuffer,
    plan: &Plan,
    backend: BackendArg,
    device: &str,
    early: Option<PendingGpu>,
) -> Result<(Image, Shaded)> {
    match backend {
        BackendArg::Gpu => {
            let gpu = early.unwrap_or_else(|| open_gpu(device)).wait()?;
            let run = gpu.shade(scene, gbuffer, plan)?;
            for m in gpu.take_validation_messages() {
                eprintln!("illum: validation: {m}");
            }
            Ok((
                run.image,
                Shaded {
                    backend,
                    device: gpu.info().name.clone(),
                    timings: run.timings,
                },
            ))
        }
        BackendArg::Cpu => {
            let run = illum::cpu::fast::shade(scene, gbuffer, plan)?;
            Ok((
                run.image,
                Shaded {
                    backend,
                    device: "cpu (f32 SIMD)".into(),
                    timings: Timings {
                        upload: run.prepare_ms,
                        compute: run.compute_ms,
                        total: run.prepare_ms + run.compute_ms,
                        ..Default::default()
                    },
                },
            ))
        }
        BackendArg::Reference => {
            illum::require_channels(gbuffer, plan)?;
            let t = Instant::now();
            let r = reference::shade(scene, gbuffer);
            let compute = t.elapsed().as_secs_f64() * 1e3;
            let image = Image {
                width: r.width,
                height: r.height,
                pixels: r.value.iter().map(|v| v.map(|c| c as f32)).collect(),
            };
            Ok((
                image,
                Shaded {
                    backend,
                    device: "cpu (f64 reference)".into(),
                    timings: Timings {
                        compute,
                        total: compute,
                        ..Default::default()
                    },
                },
            ))
        }
    }
}
