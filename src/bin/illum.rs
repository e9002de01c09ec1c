//! The `illum` command line.

use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::Instant;

use anyhow::{Context, Result};
use clap::{Parser, Subcommand, ValueEnum};
use serde::Serialize;

use illum::compare::{self, Comparison};
use illum::cpu::reference;
use illum::gpu::{Gpu, GpuOptions, Timings};
use illum::{io, Diagnostics, GBuffer, Image, Plan, Scene};

#[derive(Parser)]
#[command(
    name = "illum",
    version,
    about = "Shade G-buffers with the classic illumination model on the GPU (Vulkan compute)",
    long_about = "Shade G-buffers with the classic illumination model on the GPU.\n\n\
        A G-buffer (per-pixel world normal, position and albedo, as an OpenEXR file in \
        Blender's multilayer naming) and a scene (eye, material, lights, as JSON) go in; \
        linear radiance comes out as EXR, or an sRGB PNG preview.\n\n\
        Start with `illum demo`, which needs no input files. `illum conform` checks that \
        this machine's Vulkan driver computes the model right.",
    after_help = "Examples:\n  \
        illum demo --out demo.png\n  \
        illum shade --gbuffer frame.exr --scene scene.json --out frame.png --stats stats.json\n  \
        illum conform --gbuffer frame.exr --scene scene.json --report report/\n  \
        illum devices\n\n\
        Exit status: 0 success, 1 conformance outside tolerance, 2 error."
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Clone, Copy, PartialEq, Eq, ValueEnum, Serialize)]
#[serde(rename_all = "lowercase")]
enum Backend {
    /// Vulkan compute shader (f32).
    Gpu,
    /// The fast CPU backend (f32, SIMD, every core).
    Cpu,
    /// The f64 reference, the definition the others are held to.
    Reference,
}

#[derive(clap::Args)]
struct Inputs {
    /// The G-buffer: an OpenEXR file with Normal, Position and DiffCol channels.
    #[arg(long, value_name = "FRAME.exr")]
    gbuffer: PathBuf,
    /// The scene: eye, material and lights as JSON (see the README).
    #[arg(long, value_name = "SCENE.json")]
    scene: PathBuf,
    /// The view layer to read when the EXR holds several (e.g. ViewLayer).
    #[arg(long)]
    layer: Option<String>,
    /// Add the KHR_lights_punctual lights of a glTF file (.gltf or .glb) to the
    /// scene's lights.
    #[arg(long, value_name = "FILE.gltf|FILE.glb")]
    lights: Option<PathBuf>,
}

#[derive(clap::Args)]
struct DeviceArg {
    /// Vulkan device: auto (a real GPU if any, else lavapipe), lavapipe, an index from
    /// `illum devices`, or part of a device name.
    #[arg(long, default_value = "auto", value_name = "D")]
    device: String,
}

#[derive(Subcommand)]
enum Command {
    /// Shade a G-buffer and write the image.
    Shade {
        #[command(flatten)]
        inputs: Inputs,
        /// Output image: .exr (linear float RGB) or .png (8-bit sRGB, clamped).
        #[arg(long, value_name = "OUT.exr|OUT.png")]
        out: PathBuf,
        #[arg(long, value_enum, default_value = "gpu")]
        backend: Backend,
        #[command(flatten)]
        device: DeviceArg,
        /// Write timings, G-buffer counts and the plan as JSON.
        #[arg(long, value_name = "STATS.json")]
        stats: Option<PathBuf>,
        /// Leave nothing out (every term, channel and light), for comparison.
        #[arg(long)]
        full: bool,
        /// Write a PNG of the pixel classes: surface grey, background black, invalid
        /// red, non-unit normals yellow.
        #[arg(long, value_name = "MASK.png")]
        mask: Option<PathBuf>,
    },
    /// Shade many frames with one scene: frames are read, shaded and written in
    /// parallel stages, with progress; a bad frame is reported and skipped.
    Batch {
        /// The scene: eye, material and lights as JSON.
        #[arg(long, value_name = "SCENE.json")]
        scene: PathBuf,
        /// Where the images go, named after each frame.
        #[arg(long, value_name = "DIR")]
        out_dir: PathBuf,
        /// Output format: exr (linear float) or png (sRGB).
        #[arg(long, default_value = "exr")]
        format: String,
        #[arg(long, value_enum, default_value = "gpu")]
        backend: Backend,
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
    },
    /// Compare the GPU with the f64 reference; exit 1 when outside the tolerance.
    Conform {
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
    },
    /// Shade the embedded default scene (no input files needed).
    Demo {
        #[arg(long, default_value = "illum-demo.png", value_name = "FILE")]
        out: PathBuf,
        /// Image size, WIDTHxHEIGHT.
        #[arg(long, default_value = "960x540")]
        size: String,
        #[arg(long, value_enum, default_value = "gpu")]
        backend: Backend,
        #[command(flatten)]
        device: DeviceArg,
        /// Also write the demo's G-buffer (EXR) and scene (JSON), to try `illum shade`.
        #[arg(long, value_name = "FRAME.exr")]
        write_gbuffer: Option<PathBuf>,
        #[arg(long, value_name = "SCENE.json")]
        write_scene: Option<PathBuf>,
    },
    /// Time variants against each other and the f64 reference: error against run time.
    ///
    /// The default matrix (1080p and 4K, 1 to 4,096 lights, every variant, both
    /// backends, 5 repeats) takes hours on lavapipe; BENCHMARKS.md lists the subsets
    /// measured and their commands.
    Bench {
        /// Image sizes, comma-separated WIDTHxHEIGHT.
        #[arg(long, default_value = "1920x1080,3840x2160")]
        sizes: String,
        /// Light counts, comma-separated.
        #[arg(long, default_value = "1,16,256,4096")]
        lights: String,
        /// Variants, comma-separated (default, plain-sum, compensated, blocked-sum,
        /// blinn, integer-shininess, full, diffuse-only, diffuse-only-full,
        /// ranged-culled, ranged-unculled, each-light), or `all`.
        #[arg(long, default_value = "all")]
        variants: String,
        /// Backends, comma-separated: gpu, cpu.
        #[arg(long, default_value = "gpu,cpu")]
        backends: String,
        /// Repeats of each case (interleaved); medians are reported.
        #[arg(long, default_value = "5")]
        repeats: usize,
        #[command(flatten)]
        device: DeviceArg,
        /// Write the rows as JSON.
        #[arg(long, value_name = "FILE.json")]
        json: Option<PathBuf>,
        /// Write the table as Markdown.
        #[arg(long, value_name = "FILE.md")]
        markdown: Option<PathBuf>,
        /// Write the error-against-time plot (SVG).
        #[arg(long, value_name = "FILE.svg")]
        plot: Option<PathBuf>,
    },
    /// List the Vulkan devices with their type and driver.
    Devices {
        /// As JSON.
        #[arg(long)]
        json: bool,
    },
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    match run(cli) {
        Ok(code) => code,
        Err(e) => {
            eprintln!("illum: error: {e:#}");
            ExitCode::from(2)
        }
    }
}

fn run(cli: Cli) -> Result<ExitCode> {
    match cli.command {
        Command::Shade {
            inputs,
            out,
            backend,
            device,
            stats,
            full,
            mask,
        } => {
            let start = Instant::now();
            let since = |t: Instant| t.elapsed().as_secs_f64() * 1e3;
            // Device creation overlaps reading the inputs.
            let early = (backend == Backend::Gpu).then(|| open_gpu(&device.device));
            let (scene, gbuffer) = load(&inputs)?;
            let read_ms = since(start);
            if let Some(path) = &mask {
                write_mask(path, &gbuffer)?;
            }
            let t = Instant::now();
            let plan = Plan::for_gbuffer(&scene, &gbuffer, full);
            let plan_ms = since(t);
            let t = Instant::now();
            let (image, mut shaded) =
                shade(&scene, &gbuffer, &plan, backend, &device.device, early)?;
            let shade_ms = since(t);
            let t = Instant::now();
            io::write_image(&out, &image)?;
            let write_ms = since(t);
            shaded.timings.total = since(start);
            let diagnostics = gbuffer.diagnostics();
            if let Some(path) = stats {
                write_stats(&path, &shaded, &scene, &gbuffer, &plan, &diagnostics)?;
            }
            println!(
                "{} {}x{} ({} background, {} invalid, {} non-unit normals), {} lights on {} in {:.1} ms -> {}",
                inputs.gbuffer.display(),
                gbuffer.width(),
                gbuffer.height(),
                diagnostics.background_pixels,
                diagnostics.invalid_pixels,
                diagnostics.non_unit_normals,
                plan.lights.len(),
                shaded.device,
                shaded.timings.total,
                out.display()
            );
            let tm = &shaded.timings;
            println!(
                "  read {read_ms:.0} ms, plan {plan_ms:.0} ms, shade {shade_ms:.0} ms (upload {:.0}, \
                 compile {:.0}, compute {:.0}, readback {:.0}), write {write_ms:.0} ms",
                tm.upload, tm.compile, tm.compute, tm.readback
            );
            Ok(ExitCode::SUCCESS)
        }
        Command::Conform {
            inputs,
            device,
            report,
            full,
        } => {
            let (scene, gbuffer) = load(&inputs)?;
            conform(
                &scene,
                &gbuffer,
                Plan::for_gbuffer(&scene, &gbuffer, full),
                &device.device,
                report.as_deref(),
            )
        }
        Command::Demo {
            out,
            size,
            backend,
            device,
            write_gbuffer,
            write_scene,
        } => {
            let (w, h) = parse_size(&size)?;
            let (scene, gbuffer) = illum::demo::default_scene(w, h);
            if let Some(p) = &write_gbuffer {
                io::exr::write_gbuffer(p, &gbuffer, "ViewLayer", false)?;
            }
            if let Some(p) = &write_scene {
                write_text(p, &serde_json::to_string_pretty(&scene)?)?;
            }
            let plan = Plan::for_gbuffer(&scene, &gbuffer, false);
            let (image, shaded) = shade(&scene, &gbuffer, &plan, backend, &device.device, None)?;
            io::write_image(&out, &image)?;
            println!(
                "demo: {w}x{h}, {} lights, on {}: {:.1} ms (compute {:.1} ms) -> {}",
                plan.lights.len(),
                shaded.device,
                shaded.timings.total,
                shaded.timings.compute,
                out.display()
            );
            if backend == Backend::Gpu {
                let c = compare::compare(&image, &reference::shade(&scene, &gbuffer));
                println!(
                    "demo: GPU vs f64 reference: max abs {:.2e}, max rel {:.2e}, {}",
                    c.max_abs_err,
                    c.max_rel_err,
                    if c.within_tolerance() {
                        "within the derived tolerance"
                    } else {
                        "OUTSIDE the derived tolerance (run `illum conform`)"
                    }
                );
            }
            Ok(ExitCode::SUCCESS)
        }
        Command::Batch {
            scene,
            out_dir,
            format,
            backend,
            device,
            layer,
            lights,
            full,
            frames,
        } => batch(BatchArgs {
            scene,
            out_dir,
            format,
            backend,
            device: device.device,
            layer,
            lights,
            full,
            frames,
        }),
        Command::Bench {
            sizes,
            lights,
            variants,
            backends,
            repeats,
            device,
            json,
            markdown,
            plot,
        } => bench(
            &sizes,
            &lights,
            &variants,
            &backends,
            repeats,
            &device.device,
            json,
            markdown,
            plot,
        ),
        Command::Devices { json } => {
            let list = illum::gpu::list_devices()?;
            if json {
                println!("{}", serde_json::to_string_pretty(&list)?);
            } else if list.is_empty() {
                println!("no Vulkan devices found (install mesa-vulkan-drivers for lavapipe)");
            } else {
                for d in list {
                    println!("{d}");
                }
            }
            Ok(ExitCode::SUCCESS)
        }
    }
}

fn parse_size(s: &str) -> Result<(u32, u32)> {
    let (w, h) = s
        .split_once(['x', 'X'])
        .context("--size must be WIDTHxHEIGHT, e.g. 960x540")?;
    let w: u32 = w.trim().parse().context("--size: bad width")?;
    let h: u32 = h.trim().parse().context("--size: bad height")?;
    anyhow::ensure!(
        (1..=16384).contains(&w) && (1..=16384).contains(&h),
        "--size: each side must be 1..=16384"
    );
    Ok((w, h))
}

fn load(inputs: &Inputs) -> Result<(Scene, GBuffer)> {
    let mut scene = Scene::from_file(&inputs.scene)?;
    if let Some(path) = &inputs.lights {
        scene.lights.extend(io::gltf::read_lights(path)?);
        scene
            .validate()
            .with_context(|| format!("lights from {}", path.display()))?;
    }
    let gbuffer = io::exr::read_gbuffer(&inputs.gbuffer, inputs.layer.as_deref())?;
    Ok((scene, gbuffer))
}

struct Shaded {
    backend: Backend,
    device: String,
    timings: Timings,
}

/// Opens the GPU backend on another thread.
fn open_gpu(device: &str) -> std::thread::JoinHandle<illum::Result<Gpu>> {
    let device = device.to_string();
    std::thread::spawn(move || {
        Gpu::new(GpuOptions {
            device,
            ..Default::default()
        })
    })
}

/// Shades with `backend`; `early`: the GPU backend, already being opened.
fn shade(
    scene: &Scene,
    gbuffer: &GBuffer,
    plan: &Plan,
    backend: Backend,
    device: &str,
    early: Option<std::thread::JoinHandle<illum::Result<Gpu>>>,
) -> Result<(Image, Shaded)> {
    match backend {
        Backend::Gpu => {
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
        Backend::Cpu => {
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
        Backend::Reference => {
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

#[derive(Serialize)]
struct Stats<'a> {
    backend: Backend,
    device: &'a str,
    width: u32,
    height: u32,
    lights: usize,
    lights_evaluated: usize,
    timings_ms: &'a Timings,
    gbuffer: Diagnostics,
    plan: PlanStats<'a>,
}

#[derive(Serialize)]
struct PlanStats<'a> {
    variant: String,
    full: bool,
    left_out: &'a [String],
}

fn write_stats(
    path: &Path,
    s: &Shaded,
    scene: &Scene,
    g: &GBuffer,
    plan: &Plan,
    diagnostics: &Diagnostics,
) -> Result<()> {
    let stats = Stats {
        backend: s.backend,
        device: &s.device,
        width: g.width(),
        height: g.height(),
        lights: scene.lights.len(),
        lights_evaluated: plan.lights.len(),
        timings_ms: &s.timings,
        gbuffer: diagnostics.clone(),
        plan: PlanStats {
            variant: plan.variant.to_string(),
            full: plan.full,
            left_out: &plan.left_out,
        },
    };
    write_text(path, &serde_json::to_string_pretty(&stats)?)
}

fn conform(
    scene: &Scene,
    gbuffer: &GBuffer,
    plan: Plan,
    device: &str,
    report: Option<&Path>,
) -> Result<ExitCode> {
    let (image, shaded) = shade(scene, gbuffer, &plan, Backend::Gpu, device, None)?;
    let reference = reference::shade(scene, gbuffer);
    let c = compare::compare(&image, &reference);
    let summary = summary_text(&c, &shaded.device, gbuffer, &plan);
    print!("{summary}");
    if let Some(dir) = report {
        write_report(dir, &c, &summary, gbuffer)?;
        println!("report written to {}", dir.display());
    }
    Ok(if c.within_tolerance() {
        ExitCode::SUCCESS
    } else {
        ExitCode::from(1)
    })
}

fn summary_text(c: &Comparison, device: &str, g: &GBuffer, plan: &Plan) -> String {
    use std::fmt::Write;
    let d = g.diagnostics();
    let mut s = String::new();
    let _ = writeln!(s, "device:          {device}");
    let _ = writeln!(
        s,
        "image:           {}x{} ({} background, {} invalid, {} non-unit normals)",
        g.width(),
        g.height(),
        d.background_pixels,
        d.invalid_pixels,
        d.non_unit_normals
    );
    let _ = writeln!(s, "variant:         {}", plan.variant);
    let _ = writeln!(s, "max abs error:   {:.3e}", c.max_abs_err);
    let _ = writeln!(s, "max rel error:   {:.3e}", c.max_rel_err);
    let _ = writeln!(s, "rel L2 error:    {:.3e}", c.rel_l2_err);
    let _ = writeln!(
        s,
        "tolerance:       per-channel derived bound (largest {:.3e}); worst error/bound = {:.3}",
        c.max_bound, c.max_bound_ratio
    );
    let _ = writeln!(
        s,
        "result:          {} ({} channels over the bound, {} NaN/Inf class mismatches)",
        if c.within_tolerance() { "PASS" } else { "FAIL" },
        c.channels_over_bound,
        c.class_mismatches
    );
    for (k, w) in c.worst.iter().take(5).enumerate() {
        let i = (w.y * g.width() + w.x) as usize;
        let pos = g.positions().map(|p| p[i]);
        let _ = writeln!(
            s,
            "worst #{}: pixel ({}, {}) channel {}: gpu {:.7e} ref {:.7e} err {:.2e} bound {:.2e}; N {:?} P {:?}",
            k + 1,
            w.x,
            w.y,
            ["R", "G", "B"][w.channel],
            w.computed,
            w.reference,
            w.abs_err,
            w.bound,
            g.normals()[i],
            pos
        );
    }
    s
}

fn write_report(dir: &Path, c: &Comparison, summary: &str, g: &GBuffer) -> Result<()> {
    std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    write_text(&dir.join("summary.txt"), summary)?;
    write_text(&dir.join("report.json"), &serde_json::to_string_pretty(c)?)?;
    let heat = compare::heatmap(c, g.width(), g.height());
    io::png::write_rgb8(&dir.join("heatmap.png"), g.width(), g.height(), &heat)?;
    write_text(
        &dir.join("heatmap.svg"),
        &compare::heatmap_svg(g.width(), g.height(), "heatmap.png"),
    )?;
    write_text(&dir.join("histogram.svg"), &compare::histogram_svg(c))?;
    write_mask(&dir.join("mask.png"), g)?;
    Ok(())
}

fn write_mask(path: &Path, g: &GBuffer) -> Result<()> {
    io::png::write_rgb8(path, g.width(), g.height(), &g.class_mask())?;
    Ok(())
}

fn write_text(path: &Path, text: &str) -> Result<()> {
    io::write_atomically(path, |tmp| {
        std::fs::write(tmp, text).map_err(|source| illum::Error::Io {
            path: path.into(),
            source,
        })
    })?;
    Ok(())
}

#[allow(clippy::too_many_arguments)]
fn bench(
    sizes: &str,
    lights: &str,
    variants: &str,
    backends: &str,
    repeats: usize,
    device: &str,
    json: Option<PathBuf>,
    markdown: Option<PathBuf>,
    plot: Option<PathBuf>,
) -> Result<ExitCode> {
    use illum::bench::{self, Backend as B, Case, Variant};
    let sizes: Vec<(u32, u32)> = sizes.split(',').map(parse_size).collect::<Result<_>>()?;
    let lights: Vec<usize> = lights
        .split(',')
        .map(|l| {
            l.trim()
                .parse()
                .with_context(|| format!("--lights: bad count `{l}`"))
        })
        .collect::<Result<_>>()?;
    let variants: Vec<Variant> = if variants == "all" {
        Variant::all().to_vec()
    } else {
        variants
            .split(',')
            .map(|v| Variant::parse(v.trim()).with_context(|| format!("--variants: unknown `{v}`")))
            .collect::<Result<_>>()?
    };
    let backends: Vec<B> = backends
        .split(',')
        .map(|b| match b.trim() {
            "gpu" => Ok(B::Gpu),
            "cpu" => Ok(B::Cpu),
            other => anyhow::bail!("--backends: unknown `{other}` (gpu, cpu)"),
        })
        .collect::<Result<_>>()?;
    anyhow::ensure!(repeats >= 1, "--repeats must be at least 1");
    let gpu = if backends.contains(&B::Gpu) {
        Some(Gpu::new(GpuOptions {
            device: device.to_string(),
            validation: illum::gpu::Validation::Off,
            ..Default::default()
        })?)
    } else {
        None
    };
    eprintln!("bench: measuring the machine's FMA and memory limits");
    let machine = bench::measure_machine();
    let mut cases = Vec::new();
    for &(width, height) in &sizes {
        for &l in &lights {
            for &variant in &variants {
                for &backend in &backends {
                    cases.push(Case {
                        variant,
                        backend,
                        width,
                        height,
                        lights: l,
                    });
                }
            }
        }
    }
    if let Some(g) = &gpu {
        eprintln!("bench: GPU device {}", g.info());
    }
    let rows = bench::run(&cases, repeats, gpu.as_ref(), &machine, |m| {
        eprintln!("bench: {m}")
    })?;
    let table = bench::markdown(&rows, &machine);
    println!("{table}");
    if let Some(p) = json {
        #[derive(Serialize)]
        struct Out<'a> {
            machine: &'a bench::Machine,
            device: Option<String>,
            rows: &'a [bench::Row],
        }
        let out = Out {
            machine: &machine,
            device: gpu.as_ref().map(|g| g.info().to_string()),
            rows: &rows,
        };
        write_text(&p, &serde_json::to_string_pretty(&out)?)?;
    }
    if let Some(p) = markdown {
        write_text(&p, &table)?;
    }
    if let Some(p) = plot {
        write_text(&p, &bench::plot_svg(&rows))?;
    }
    Ok(ExitCode::SUCCESS)
}

struct BatchArgs {
    scene: PathBuf,
    out_dir: PathBuf,
    format: String,
    backend: Backend,
    device: String,
    layer: Option<String>,
    lights: Option<PathBuf>,
    full: bool,
    frames: Vec<PathBuf>,
}

/// Three stages on three threads, joined by bounded queues: decode the next EXR,
/// shade the current frame, encode and write the previous one. Device, pipelines and
/// the scene are made once.
fn batch(a: BatchArgs) -> Result<ExitCode> {
    use std::sync::mpsc::sync_channel;
    anyhow::ensure!(
        a.format == "exr" || a.format == "png",
        "--format must be exr or png, got `{}`",
        a.format
    );
    let mut scene = Scene::from_file(&a.scene)?;
    if let Some(path) = &a.lights {
        scene.lights.extend(io::gltf::read_lights(path)?);
        scene.validate()?;
    }
    std::fs::create_dir_all(&a.out_dir)
        .with_context(|| format!("creating {}", a.out_dir.display()))?;
    let outputs: Vec<PathBuf> = a
        .frames
        .iter()
        .map(|f| {
            let stem = f
                .file_stem()
                .map_or("frame".into(), |s| s.to_string_lossy().into_owned());
            a.out_dir.join(format!("{stem}.{}", a.format))
        })
        .collect();
    for (f, o) in a.frames.iter().zip(&outputs) {
        anyhow::ensure!(
            f.canonicalize().ok() != o.canonicalize().ok() || !o.exists(),
            "{} would overwrite its own input",
            o.display()
        );
    }
    let gpu = match a.backend {
        Backend::Gpu => Some(Gpu::new(GpuOptions {
            device: a.device.clone(),
            ..Default::default()
        })?),
        _ => None,
    };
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
                let plan = Plan::for_gbuffer(&scene, &g, a.full);
                let t = Instant::now();
                let image = match &gpu {
                    Some(gpu) => gpu.shade(&scene, &g, &plan)?.image,
                    None => match a.backend {
                        Backend::Cpu => illum::cpu::fast::shade(&scene, &g, &plan)?.image,
                        _ => {
                            illum::require_channels(&g, &plan)?;
                            let r = reference::shade(&scene, &g);
                            Image {
                                width: r.width,
                                height: r.height,
                                pixels: r.value.iter().map(|v| v.map(|c| c as f32)).collect(),
                            }
                        }
                    },
                };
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
    if let Some(g) = &gpu {
        for m in g.take_validation_messages() {
            eprintln!("illum: validation: {m}");
        }
    }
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
