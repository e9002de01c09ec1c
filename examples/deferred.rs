//! A deferred renderer with illum as its lighting pass, on the renderer's own ash
//! instance and device: the G-buffer rasterised by a graphics pipeline, illum's
//! shading recorded into the same command buffer, frames in flight, a moving light,
//! under the validation layer with synchronisation validation. The last frame is
//! checked against the f64 reference from the G-buffer it read.
//!
//! `cargo run --release --example deferred [-- --size 1920x1080 --lights 16 --frames 8]`
//! (`--normals rgba16f|rgba32f|rgb10a2`, `--albedo srgb|unorm|rgba16f|rgba32f` choose the
//! attachments' formats; `--storage-inputs` reads the RGBA16F/32F ones as storage
//! images instead of sampled ones; `--ranged` makes the lights past the demo's three
//! small ranged lights over the floor, which the GPU culls by tile; `--tile-capacity N`
//! sets the entries per tile of the GPU's cluster list pool; `--many-lights`, for
//! light counts beyond the f64 reference's reach, times only the recorded frames and
//! checks the last against `Gpu::shade` of the same G-buffer bit for bit)
//! prints one JSON object as its last line, and exits 0 only when the frame is within
//! tolerance and the layer reported nothing.

mod renderer;

use illum::gpu::engine::ImageFormat;
use renderer::deferred::{run, Options};

/// An attachment format by its name, one of `allowed`.
fn format(name: &str, allowed: &[&str]) -> ImageFormat {
    if !allowed.contains(&name) {
        eprintln!("format {name}: one of {allowed:?}");
        std::process::exit(2);
    }
    match name {
        "rgba16f" => ImageFormat::Rgba16Float,
        "rgba32f" => ImageFormat::Rgba32Float,
        "rgb10a2" => ImageFormat::Rgb10A2Unorm,
        "srgb" => ImageFormat::Rgba8Srgb,
        _ => ImageFormat::Rgba8Unorm,
    }
}

fn main() {
    let mut o = Options::default();
    let mut args: Vec<String> = std::env::args().skip(1).collect();
    if let Some(k) = args.iter().position(|a| a == "--storage-inputs") {
        args.remove(k);
        o.storage_inputs = true;
    }
    if let Some(k) = args.iter().position(|a| a == "--many-lights") {
        args.remove(k);
        o.many_lights = true;
    }
    if let Some(k) = args.iter().position(|a| a == "--ranged") {
        args.remove(k);
        o.ranged = true;
    }
    for pair in args.chunks(2) {
        let value = pair.get(1).map(String::as_str).unwrap_or("");
        match pair[0].as_str() {
            "--size" => {
                let (w, h) = value.split_once('x').expect("--size WxH");
                o.width = w.parse().expect("width");
                o.height = h.parse().expect("height");
            }
            "--lights" => o.lights = value.parse().expect("--lights N"),
            "--frames" => o.frames = value.parse().expect("--frames N"),
            "--repeats" => o.repeats = value.parse().expect("--repeats N"),
            "--tile-capacity" => o.tile_capacity = Some(value.parse().expect("--tile-capacity N")),
            "--normals" => o.normals = format(value, &["rgba16f", "rgba32f", "rgb10a2"]),
            "--albedo" => o.albedo = format(value, &["srgb", "unorm", "rgba16f", "rgba32f"]),
            other => {
                eprintln!("unknown argument {other}");
                std::process::exit(2);
            }
        }
    }
    let report = run(&o);
    for m in &report.messages {
        eprintln!("{m}");
    }
    println!("{}", serde_json::to_string(&report).expect("JSON"));
    std::process::exit(if report.passed() { 0 } else { 1 });
}
