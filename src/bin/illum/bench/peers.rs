//! `illum bench --peers`: illum and the libraries a user would pick instead, shading
//! the same inputs in one run.
//!
//! illum writes each scene's inputs as raw f32 arrays and a flat scene JSON
//! (`bench/peers/peers.py` describes the layout), starts one peer process
//! (`bench/peers/worker.py`) and asks it, line by line, to shade. The repeats
//! interleave illum's backends and the peers case by case. Every image, illum's and
//! the peers', is held against the f64 reference within its per-pixel bound on a
//! sample of pixels before any time is reported: a peer whose image is wrong is
//! reported as wrong, not timed.

use std::io::{BufRead, BufReader, Write};
use std::path::{Path, PathBuf};
use std::process::{Child, ChildStdin, ChildStdout, Command, Stdio};

use anyhow::{bail, Context, Result};
use glam::DVec3;
use serde::Serialize;

use illum::compare;
use illum::cpu::reference;
use illum::gpu::Gpu;
use illum::scene::{Emitter, Falloff, Light, Rgb, Scene, SpecularModel};
use illum::Backend as _;
use illum::{FastCpu, GBuffer, Image, Plan, PlanOptions};

use crate::common;

/// Pixels of each image held against the reference (evenly spaced, background
/// pixels included).
const CHECKED_PIXELS: usize = 20_000;

// Its own group id (see `many_lights::Args`).
#[derive(clap::Args)]
#[group(id = "peers")]
pub struct Args {
    /// Run the peer benchmark instead of the matrix: the peers to run beside illum,
    /// comma-separated (wgpu, taichi, numpy), or `none` for illum alone on the peer
    /// scenes. `tools/run peers` installs the peers and runs this.
    #[arg(long, value_delimiter = ',', value_name = "PEERS")]
    peers: Option<Vec<String>>,
    /// The peer scenes, comma-separated (phong-256, blinn-256, phong-256-background,
    /// phong-16, phong-1), or `all`.
    #[arg(long, default_value = "all", value_delimiter = ',')]
    peer_scenes: Vec<String>,
    /// The peer scenes' image size.
    #[arg(long, default_value = "1920x1080", value_parser = common::parse_size)]
    peer_size: (u32, u32),
    /// The Python that runs the peers (the virtual environment `tools/run peers`
    /// makes).
    #[arg(long, default_value = "target/peers-venv/bin/python")]
    peer_python: PathBuf,
    /// The peers' side of the protocol.
    #[arg(long, default_value = "bench/peers/worker.py")]
    peer_worker: PathBuf,
    /// Where the inputs and the peers' images are written.
    #[arg(long, default_value = "target/peers-run")]
    peer_dir: PathBuf,
}

impl Args {
    /// Whether the peer benchmark was asked for.
    pub fn requested(&self) -> bool {
        self.peers.is_some()
    }
}

/// One scene of the peer benchmark.
#[derive(Clone, Copy, Debug)]
struct PeerScene {
    name: &'static str,
    lights: usize,
    blinn: bool,
    /// The demo's G-buffer as it is (36% background); otherwise a back wall fills
    /// every pixel the demo leaves empty.
    background: bool,
}

const SCENES: [PeerScene; 5] = [
    PeerScene {
        name: "phong-256",
        lights: 256,
        blinn: false,
        background: false,
    },
    PeerScene {
        name: "blinn-256",
        lights: 256,
        blinn: true,
        background: false,
    },
    PeerScene {
        name: "phong-256-background",
        lights: 256,
        blinn: false,
        background: true,
    },
    PeerScene {
        name: "phong-16",
        lights: 16,
        blinn: false,
        background: false,
    },
    PeerScene {
        name: "phong-1",
        lights: 1,
        blinn: false,
        background: false,
    },
];

/// The demo's G-buffer with a back wall (the plane z = −8, facing the eye) wherever
/// it is nearer than what the demo hit or the demo hit nothing: no background pixel.
fn walled_gbuffer(g: &GBuffer, eye: [f64; 3]) -> Result<GBuffer> {
    let (width, height) = (g.width(), g.height());
    let eye = DVec3::from_array(eye);
    // The demo's camera (`illum::demo`): looking at (0, 0.7, 0), 50° vertical field.
    let forward = (DVec3::new(0.0, 0.7, 0.0) - eye).normalize();
    let right = forward.cross(DVec3::Y).normalize();
    let up = right.cross(forward);
    let aspect = width as f64 / height as f64;
    let half_h = 25f64.to_radians().tan();
    let wall_z = -8.0;
    let mut normals = g.normals().to_vec();
    let mut positions = g.positions().context("the demo has positions")?.to_vec();
    let mut albedo = g.albedo().context("the demo has albedo")?.to_vec();
    for y in 0..height {
        for x in 0..width {
            let u = ((x as f64 + 0.5) / width as f64 * 2.0 - 1.0) * half_h * aspect;
            let v = (1.0 - (y as f64 + 0.5) / height as f64 * 2.0) * half_h;
            let dir = (forward + u * right + v * up).normalize();
            let t = (wall_z - eye.z) / dir.z;
            let i = (y * width + x) as usize;
            let hit = DVec3::from_array(positions[i].map(f64::from));
            let empty = normals[i] == [0.0; 3];
            if t > 0.0 && (empty || t < (hit - eye).length()) {
                let p = eye + t * dir;
                let stripe = (p.x.floor() as i64).rem_euclid(2) == 0;
                normals[i] = [0.0, 0.0, 1.0];
                positions[i] = p.as_vec3().to_array();
                albedo[i] = if stripe {
                    [0.55, 0.6, 0.7]
                } else {
                    [0.7, 0.65, 0.55]
                };
            }
        }
    }
    Ok(
        GBuffer::new(width, height, normals, Some(positions), Some(albedo))?
            .with_origin("walled demo G-buffer"),
    )
}

/// `lights` seeded lights, every other one directional; Phong or Blinn, f = 32, the
/// demo's material and ambient.
fn scene_for(s: PeerScene, width: u32, height: u32) -> Result<(Scene, GBuffer)> {
    let (mut scene, demo) = illum::demo::default_scene(width, height);
    let mut state = 0x9E37_79B9_7F4A_7C15u64 ^ s.lights as u64;
    let mut next = move || {
        state ^= state << 13;
        state ^= state >> 7;
        state ^= state << 17;
        (state >> 11) as f64 / (1u64 << 53) as f64
    };
    scene.lights = (0..s.lights)
        .map(|k| {
            let emitter = Emitter {
                color: Rgb([0.4 + 0.6 * next(), 0.4 + 0.6 * next(), 0.4 + 0.6 * next()]),
                intensity: 1.2 / s.lights as f64,
                ..Default::default()
            };
            if k % 2 == 1 {
                Light::Directional {
                    direction: [next() - 0.5, -1.0, next() - 0.8],
                    emitter,
                }
            } else {
                Light::Point {
                    position: [next() * 8.0 - 4.0, 1.0 + next() * 3.0, next() * 6.0 - 2.0],
                    emitter,
                    falloff: Falloff::default(),
                }
            }
        })
        .collect();
    scene.material.shininess = 32.0;
    if s.blinn {
        scene.specular_model = SpecularModel::Blinn;
    }
    let g = if s.background {
        demo
    } else {
        walled_gbuffer(&demo, scene.eye)?
    };
    Ok((scene, g))
}

/// The flat scene the peers read (`bench/peers/peers.py`, `Case`).
#[derive(Serialize)]
struct PeerSceneFile {
    width: u32,
    height: u32,
    eye: [f32; 3],
    /// a + Σ a_i, multiplied by kd and the albedo (the "diffuse" ambient model).
    ambient: [f32; 3],
    kd: [f32; 3],
    ks: [f32; 3],
    emission: [f32; 3],
    shininess: f32,
    specular: &'static str,
    lights: Vec<PeerLight>,
}

#[derive(Serialize)]
struct PeerLight {
    point: bool,
    /// A point light's position, or a directional light's unit vector towards it.
    vector: [f32; 3],
    /// Id ⊙ d and Is ⊙ c.
    diffuse: [f32; 3],
    specular: [f32; 3],
}

fn f32s(v: [f64; 3]) -> [f32; 3] {
    v.map(|x| x as f32)
}

fn peer_scene_file(scene: &Scene, g: &GBuffer) -> Result<PeerSceneFile> {
    if scene.ambient_material() != scene.material.kd || scene.lights.iter().any(|l| l.has_falloff())
    {
        bail!("the peers shade the diffuse ambient model without falloff only");
    }
    let lights = scene
        .lights
        .iter()
        .map(|l| {
            let (diffuse, specular) = scene.light_weights(l);
            let (point, vector) = match l {
                Light::Point { position, .. } => (true, *position),
                Light::Directional { direction, .. } => (
                    false,
                    (-DVec3::from_array(*direction).normalize()).to_array(),
                ),
            };
            PeerLight {
                point,
                vector: f32s(vector),
                diffuse: f32s(diffuse.0),
                specular: f32s(specular.0),
            }
        })
        .collect();
    Ok(PeerSceneFile {
        width: g.width(),
        height: g.height(),
        eye: f32s(scene.eye),
        ambient: f32s(scene.constant_ambient_light().0),
        kd: f32s(scene.material.kd.0),
        ks: f32s(scene.material.ks.0),
        emission: f32s(scene.material.emission.0),
        shininess: scene.material.shininess as f32,
        specular: match scene.specular_model {
            SpecularModel::Phong => "phong",
            SpecularModel::Blinn => "blinn",
            other => bail!("the peers do not shade the {other:?} specular model"),
        },
        lights,
    })
}

fn write_f32s(path: &Path, data: &[[f32; 3]]) -> Result<()> {
    let bytes: Vec<u8> = data
        .iter()
        .flatten()
        .flat_map(|x| x.to_le_bytes())
        .collect();
    std::fs::write(path, bytes).with_context(|| format!("writing {}", path.display()))
}

fn read_image(path: &Path, width: u32, height: u32) -> Result<Image> {
    let bytes = std::fs::read(path).with_context(|| format!("reading {}", path.display()))?;
    let pixels = (width * height) as usize;
    if bytes.len() != pixels * 12 {
        bail!(
            "{}: {} bytes, expected {} (3 f32 per pixel)",
            path.display(),
            bytes.len(),
            pixels * 12
        );
    }
    let f = |b: &[u8]| f32::from_le_bytes([b[0], b[1], b[2], b[3]]);
    Ok(Image {
        width,
        height,
        pixels: bytes
            .chunks_exact(12)
            .map(|p| [f(&p[0..4]), f(&p[4..8]), f(&p[8..12])])
            .collect(),
    })
}

/// An image held against the f64 reference on the sample.
#[derive(Clone, Debug, Serialize)]
pub struct Check {
    pub pixels_checked: usize,
    pub max_rel_err: f64,
    pub rel_l2_err: f64,
    /// Channels outside the reference's per-pixel bound, or not in its class (NaN,
    /// infinity): any makes the image wrong.
    pub channels_over_bound: u64,
    pub class_mismatches: u64,
}

impl Check {
    fn right(&self) -> bool {
        self.channels_over_bound == 0 && self.class_mismatches == 0
    }
}

/// The reference on the sample, computed once per scene.
struct Sampled {
    indices: Vec<usize>,
    reference: reference::Reference,
}

fn sample_reference(scene: &Scene, g: &GBuffer) -> Result<Sampled> {
    let step = (g.pixel_count() / CHECKED_PIXELS).max(1);
    let indices: Vec<usize> = (0..g.pixel_count())
        .step_by(step)
        .take(CHECKED_PIXELS)
        .collect();
    let pick = |v: &[[f32; 3]]| indices.iter().map(|&i| v[i]).collect::<Vec<_>>();
    let sub = GBuffer::new(
        indices.len() as u32,
        1,
        pick(g.normals()),
        g.positions().map(pick),
        g.albedo().map(pick),
    )?;
    let reference = reference::shade(scene, &sub);
    Ok(Sampled { indices, reference })
}

fn check(sampled: &Sampled, image: &Image) -> Check {
    let got = Image {
        width: sampled.indices.len() as u32,
        height: 1,
        pixels: sampled.indices.iter().map(|&i| image.pixels[i]).collect(),
    };
    let c = compare::compare(&got, &sampled.reference);
    Check {
        pixels_checked: sampled.indices.len(),
        max_rel_err: c.max_rel_err,
        rel_l2_err: c.rel_l2_err,
        channels_over_bound: c.channels_over_bound,
        class_mismatches: c.class_mismatches,
    }
}

/// The peer process and its two pipes.
struct Worker {
    child: Child,
    stdin: ChildStdin,
    stdout: BufReader<ChildStdout>,
}

#[derive(serde::Deserialize)]
struct Answer {
    ok: bool,
    #[serde(default)]
    ms: f64,
    #[serde(default)]
    setup_ms: f64,
    #[serde(default)]
    error: String,
}

impl Worker {
    fn start(a: &Args) -> Result<Worker> {
        let mut child = Command::new(&a.peer_python)
            .arg(&a.peer_worker)
            .stdin(Stdio::piped())
            .stdout(Stdio::piped())
            .spawn()
            .with_context(|| {
                format!(
                    "starting the peers with {} (tools/run peers makes it)",
                    a.peer_python.display()
                )
            })?;
        let stdin = child.stdin.take().context("the peers' standard input")?;
        let stdout = BufReader::new(child.stdout.take().context("the peers' standard output")?);
        Ok(Worker {
            child,
            stdin,
            stdout,
        })
    }

    fn ask(&mut self, op: &str, case: &Path, peer: &str) -> Result<Answer> {
        let request = serde_json::json!({"op": op, "case": case, "peer": peer});
        writeln!(self.stdin, "{request}").context("writing to the peers")?;
        self.stdin.flush().context("writing to the peers")?;
        let mut line = String::new();
        if self
            .stdout
            .read_line(&mut line)
            .context("reading the peers")?
            == 0
        {
            bail!("the peer process ended during `{op}` of {peer}");
        }
        serde_json::from_str(&line).with_context(|| format!("the peers answered `{line}`"))
    }
}

impl Drop for Worker {
    fn drop(&mut self) {
        // The worker keeps nothing worth a clean exit; a failed run must not leave it.
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// What ran on one scene: illum's two backends, then the peers.
#[derive(Clone, Debug, Serialize)]
pub struct Row {
    pub scene: String,
    pub width: u32,
    pub height: u32,
    pub lights: usize,
    pub background_pixels: u64,
    pub shader: String,
    /// Median compute time, data resident, ms (None when the image was wrong or the
    /// shader failed).
    pub ms: Option<f64>,
    pub ms_min: Option<f64>,
    pub ms_max: Option<f64>,
    /// Every repeat's time, in order (repeat r of every shader ran in round r).
    pub times: Vec<f64>,
    pub repeats: usize,
    /// Setting up the peer (compiling, uploading), ms, once.
    pub setup_ms: Option<f64>,
    pub check: Option<Check>,
    /// Why there is no time.
    pub failure: Option<String>,
}

enum Shader {
    IllumGpu,
    IllumCpu,
    Peer(String),
}

impl Shader {
    fn name(&self) -> String {
        match self {
            Shader::IllumGpu => "illum GPU".into(),
            Shader::IllumCpu => "illum CPU".into(),
            Shader::Peer(p) => p.clone(),
        }
    }
}

struct Slot {
    shader: Shader,
    times: Vec<f64>,
    setup_ms: Option<f64>,
    check: Option<Check>,
    failure: Option<String>,
}

struct Prepared {
    spec: PeerScene,
    scene: Scene,
    g: GBuffer,
    plan: Plan,
    dir: PathBuf,
    slots: Vec<Slot>,
}

fn median(mut v: Vec<f64>) -> Option<f64> {
    v.sort_by(f64::total_cmp);
    let n = v.len();
    match n {
        0 => None,
        _ if n % 2 == 1 => Some(v[n / 2]),
        _ => Some(0.5 * (v[n / 2 - 1] + v[n / 2])),
    }
}

fn illum_once(shader: &Shader, p: &Prepared, gpu: Option<&Gpu>) -> Result<(f64, Image)> {
    let run = match shader {
        Shader::IllumGpu => gpu
            .context("the GPU backend")?
            .shade_with(&p.scene, &p.g, &p.plan, true)?,
        _ => FastCpu.shade(&p.scene, &p.g, &p.plan)?,
    };
    Ok((run.timings.compute, run.image))
}

/// Runs the peer benchmark; returns its rows and its Markdown table.
pub fn run(a: &Args, repeats: usize, gpu: Option<&Gpu>) -> Result<(Vec<Row>, String)> {
    let peers: Vec<String> = a
        .peers
        .iter()
        .flatten()
        .map(|p| p.trim().to_string())
        .filter(|p| p != "none")
        .collect();
    if let Some(p) = peers
        .iter()
        .find(|p| !["wgpu", "taichi", "numpy"].contains(&p.as_str()))
    {
        bail!("--peers: unknown `{p}` (wgpu, taichi, numpy or none)");
    }
    let specs: Vec<PeerScene> = if a.peer_scenes.iter().any(|s| s == "all") {
        SCENES.to_vec()
    } else {
        a.peer_scenes
            .iter()
            .map(|n| {
                SCENES
                    .iter()
                    .find(|s| s.name == n.trim())
                    .copied()
                    .with_context(|| format!("--peer-scenes: unknown `{n}`"))
            })
            .collect::<Result<_>>()?
    };
    let (width, height) = a.peer_size;
    let mut worker = if peers.is_empty() {
        None
    } else {
        Some(Worker::start(a)?)
    };
    let mut prepared = Vec::new();
    for spec in specs {
        let (scene, g) = scene_for(spec, width, height)?;
        let plan = Plan::for_gbuffer(&scene, &g, PlanOptions::new())?;
        let dir = a.peer_dir.join(spec.name);
        std::fs::create_dir_all(&dir).with_context(|| format!("creating {}", dir.display()))?;
        let dir = dir.canonicalize()?;
        write_f32s(&dir.join("normals.f32"), g.normals())?;
        write_f32s(
            &dir.join("positions.f32"),
            g.positions().context("positions")?,
        )?;
        write_f32s(&dir.join("albedo.f32"), g.albedo().context("albedo")?)?;
        let file = peer_scene_file(&scene, &g)?;
        std::fs::write(dir.join("scene.json"), serde_json::to_string_pretty(&file)?)?;
        let mut shaders = Vec::new();
        if gpu.is_some() {
            shaders.push(Shader::IllumGpu);
        }
        shaders.push(Shader::IllumCpu);
        shaders.extend(peers.iter().cloned().map(Shader::Peer));
        let slots = shaders
            .into_iter()
            .map(|shader| Slot {
                shader,
                times: Vec::new(),
                setup_ms: None,
                check: None,
                failure: None,
            })
            .collect();
        prepared.push(Prepared {
            spec,
            scene,
            g,
            plan,
            dir,
            slots,
        });
    }
    // Warm-up: every shader compiles and shades each scene once, and its image is
    // checked; only a right image is timed.
    for p in &mut prepared {
        eprintln!(
            "bench: peers: {}: the reference on {CHECKED_PIXELS} pixels",
            p.spec.name
        );
        let sampled = sample_reference(&p.scene, &p.g)?;
        for k in 0..p.slots.len() {
            let image = match &p.slots[k].shader {
                Shader::Peer(name) => {
                    let name = name.clone();
                    let w = worker.as_mut().context("the peer process")?;
                    let answer = w.ask("warm", &p.dir, &name)?;
                    if !answer.ok {
                        p.slots[k].failure = Some(format!("failed: {}", answer.error));
                        continue;
                    }
                    p.slots[k].setup_ms = Some(answer.setup_ms);
                    read_image(&p.dir.join(format!("radiance.{name}.f32")), width, height)?
                }
                shader => {
                    if let (Shader::IllumGpu, Some(gpu)) = (shader, gpu) {
                        gpu.prepare(p.plan.variant(), p.plan.lights().len())?;
                    }
                    illum_once(shader, p, gpu)?.1
                }
            };
            let c = check(&sampled, &image);
            let slot = &mut p.slots[k];
            if !c.right() {
                slot.failure = Some(format!(
                    "wrong: {} channels over the bound, {} of another class, in {} pixels",
                    c.channels_over_bound, c.class_mismatches, c.pixels_checked
                ));
            }
            eprintln!(
                "bench: peers: {}: {} {}",
                p.spec.name,
                slot.shader.name(),
                slot.failure.as_deref().unwrap_or("right")
            );
            slot.check = Some(c);
        }
    }
    for r in 0..repeats {
        for p in &mut prepared {
            for k in 0..p.slots.len() {
                if p.slots[k].failure.is_some() {
                    continue;
                }
                let ms = match &p.slots[k].shader {
                    Shader::Peer(name) => {
                        let w = worker.as_mut().context("the peer process")?;
                        let answer = w.ask("run", &p.dir, name)?;
                        if !answer.ok {
                            p.slots[k].failure = Some(format!("failed: {}", answer.error));
                            continue;
                        }
                        answer.ms
                    }
                    shader => illum_once(shader, p, gpu)?.0,
                };
                eprintln!(
                    "bench: peers: repeat {}/{repeats}: {} {}: {ms:.1} ms",
                    r + 1,
                    p.spec.name,
                    p.slots[k].shader.name()
                );
                p.slots[k].times.push(ms);
            }
        }
    }
    if let Some(w) = worker.as_mut() {
        for p in &prepared {
            w.ask("drop", &p.dir, "")?;
        }
    }
    let mut rows = Vec::new();
    for p in prepared {
        let background = p.g.diagnostics().background_pixels;
        for slot in p.slots {
            let mut sorted = slot.times.clone();
            sorted.sort_by(f64::total_cmp);
            let timed = slot.failure.is_none();
            rows.push(Row {
                scene: p.spec.name.into(),
                width,
                height,
                lights: p.spec.lights,
                background_pixels: background,
                shader: slot.shader.name(),
                ms: timed.then(|| median(slot.times.clone())).flatten(),
                ms_min: timed.then(|| sorted.first().copied()).flatten(),
                ms_max: timed.then(|| sorted.last().copied()).flatten(),
                times: slot.times,
                repeats: sorted.len(),
                setup_ms: slot.setup_ms,
                check: slot.check,
                failure: slot.failure,
            });
        }
    }
    let table = markdown(&rows);
    Ok((rows, table))
}

fn markdown(rows: &[Row]) -> String {
    let mut s = String::from(
        "| scene | lights | background | shader | ms | spread | time / illum GPU | time / illum CPU | max rel err | rel L2 err | check |\n\
         |---|---|---|---|---|---|---|---|---|---|---|\n",
    );
    let fmt_ms = |v: Option<f64>| v.map_or("—".to_string(), |v| format!("{v:.1}"));
    for r in rows {
        let base = |name: &str| rows.iter().find(|o| o.scene == r.scene && o.shader == name);
        // The median of the rounds' ratios: the two ran seconds apart in each round,
        // so load that moves from round to round cancels.
        let ratio = |b: Option<&Row>| match b {
            Some(b) if r.ms.is_some() && b.ms.is_some() => median(
                r.times
                    .iter()
                    .zip(&b.times)
                    .map(|(t, base)| t / base)
                    .collect(),
            )
            .map_or("—".into(), |q| format!("{q:.2}")),
            _ => "—".into(),
        };
        let (max_rel, l2) = r.check.as_ref().map_or(("—".into(), "—".into()), |c| {
            (
                format!("{:.1e}", c.max_rel_err),
                format!("{:.1e}", c.rel_l2_err),
            )
        });
        let spread = match (r.ms_min, r.ms_max) {
            (Some(a), Some(b)) => format!("{a:.0}–{b:.0}"),
            _ => "—".into(),
        };
        s.push_str(&format!(
            "| {} | {} | {:.0}% | {} | {} | {} | {} | {} | {} | {} | {} |\n",
            r.scene,
            r.lights,
            100.0 * r.background_pixels as f64 / (r.width as f64 * r.height as f64),
            r.shader,
            fmt_ms(r.ms),
            spread,
            ratio(base("illum GPU")),
            ratio(base("illum CPU")),
            max_rel,
            l2,
            r.failure.as_deref().unwrap_or("right"),
        ));
    }
    s
}
