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

pub fn load(inputs: &Inputs) -> Result<(Scene, GBuffer)> {
    let scene = load_scene(&inputs.scene, inputs.lights.as_deref())?;
    let gbuffer = io::exr::read_gbuffer(&inputs.gbuffer, inputs.layer.as_deref())?;
    Ok((scene, gbuffer))
}

pub fn write_mask(path: &Path, g: &GBuffer) -> Result<()> {
    io::png::write_rgb8(path, g.width(), g.height(), &g.class_mask())?;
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

/// Opens the GPU backend on another thread.
pub fn open_gpu(device: &str) -> std::thread::JoinHandle<illum::Result<Gpu>> {
    let device = device.to_string();
    std::thread::spawn(move || {
        Gpu::new(GpuOptions {
            device,
            ..Default::default()
        })
    })
}

/// Shades with `backend`; `early`: the GPU backend, already being opened.
pub fn shade(
    scene: &Scene,
    gbuffer: &GBuffer,
    plan: &Plan,
    backend: BackendArg,
    device: &str,
    early: Option<std::thread::JoinHandle<illum::Result<Gpu>>>,
) -> Result<(Image, Shaded)> {
    match backend {
        BackendArg::Gpu => {
            let gpu = early
                .unwrap_or_else(|| open_gpu(device))
                .join()
                .unwrap_or_else(|p| std::panic::resume_unwind(p))?;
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
