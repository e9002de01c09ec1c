//! The fuzz targets: each takes one input's bytes and must return without a panic,
//! an abort, a runaway allocation or a hang, whatever the bytes. Shared by the
//! harness (`examples/fuzz.rs`) and the corpus replay (`tests/fuzz_corpus.rs`).

use std::path::Path;

use illum::io::exr::ReadOptions;
use illum::{cpu, io, Plan, Scene};

/// The targets, by name.
pub const TARGETS: [&str; 4] = ["exr", "scene", "gltf", "shade"];

/// Decoded samples a fuzzed G-buffer may claim: small, so that the harness's memory
/// cap (see `examples/fuzz.rs`) holds any input the reader accepts.
pub const EXR_BUDGET: u64 = 16 << 20;

/// Separates the G-buffer from the scene in a `shade` input.
pub const SHADE_SEPARATOR: &[u8] = b"\n@@scene@@\n";

/// Runs `target` on `input`, using `scratch` (a folder) for the files the readers
/// need. Panics on a broken promise.
pub fn run(target: &str, input: &[u8], scratch: &Path) {
    match target {
        "exr" => exr(input, scratch),
        "scene" => scene(input),
        "gltf" => gltf(input, scratch),
        "shade" => shade(input, scratch),
        other => panic!("unknown fuzz target {other}"),
    }
}

fn write(scratch: &Path, name: &str, bytes: &[u8]) -> std::path::PathBuf {
    let path = scratch.join(name);
    std::fs::write(&path, bytes).expect("the scratch folder is writable");
    path
}

fn options() -> ReadOptions {
    ReadOptions {
        max_bytes: EXR_BUDGET,
    }
}

fn exr(input: &[u8], scratch: &Path) {
    let path = write(scratch, "input.exr", input);
    if let Ok(g) = io::exr::read_gbuffer_with(&path, None, &options()) {
        let _ = g.diagnostics();
    }
}

fn scene(input: &[u8]) {
    let text = String::from_utf8_lossy(input);
    if let Ok(scene) = Scene::from_json(&text, "fuzz") {
        let desc = illum::GBufferDesc {
            width: 1,
            height: 1,
            layers: 0,
        };
        let _ = Plan::for_description(&scene, desc, illum::PlanOptions::new());
        let _ = serde_json::to_string(&scene);
    }
}

fn gltf(input: &[u8], scratch: &Path) {
    let name = if input.starts_with(b"glTF") {
        "input.glb"
    } else {
        "input.gltf"
    };
    let path = write(scratch, name, input);
    let _ = io::gltf::read_lights(&path);
}

/// A G-buffer and a scene through the fast CPU backend, checked against the f64
/// reference: where the reference is finite everywhere, the image has no NaN.
fn shade(input: &[u8], scratch: &Path) {
    let at = input
        .windows(SHADE_SEPARATOR.len())
        .rposition(|w| w == SHADE_SEPARATOR)
        .unwrap_or(input.len());
    let (exr, rest) = input.split_at(at);
    let json = rest.get(SHADE_SEPARATOR.len()..).unwrap_or_default();
    let path = write(scratch, "shade.exr", exr);
    let Ok(g) = io::exr::read_gbuffer_with(&path, None, &options()) else {
        return;
    };
    let Ok(scene) = Scene::from_json(&String::from_utf8_lossy(json), "fuzz") else {
        return;
    };
    // Small enough that the reference stays quick.
    if g.pixel_count() > 4096 || scene.lights.len() > 64 {
        return;
    }
    let Ok(plan) = Plan::for_gbuffer(&scene, &g, illum::PlanOptions::new()) else {
        return;
    };
    let Ok(run) = cpu::fast::shade(&scene, &g, &plan) else {
        return;
    };
    let reference = cpu::reference::shade(&scene, &g);
    if reference.value.iter().flatten().all(|v| v.is_finite()) {
        assert!(
            run.image.pixels.iter().flatten().all(|c| !c.is_nan()),
            "NaN in the fast CPU backend's image where the reference is finite"
        );
    }
}
