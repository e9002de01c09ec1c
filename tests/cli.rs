//! The `illum` command line, end to end: EXR in, EXR/PNG out, stats, conformance,
//! and clear errors that leave no output behind.

mod common;

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use common::random::{self, Rng, SceneChoice};
use exr::prelude::*;

fn illum(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_illum"))
        .args(args)
        .env("ILLUM_VALIDATION", "1")
        .output()
        .expect("run illum")
}

fn tempdir(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("illum-cli-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

/// `illum shade --gbuffer G --scene S --out O`, then `extra`.
fn shade(gbuffer: &str, scene: &str, out: &Path, extra: &[&str]) -> Output {
    let mut args = vec![
        "shade",
        "--gbuffer",
        gbuffer,
        "--scene",
        scene,
        "--out",
        s(out),
    ];
    args.extend_from_slice(extra);
    illum(&args)
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

/// A G-buffer as Blender writes it: one part, `ViewLayer.` prefix, other passes
/// beside ours, half floats for some channels and `Diffuse Color` for albedo.
fn write_blender_style(path: &Path, g: &illum::GBuffer, drop: Option<&str>) {
    let mut list: SmallVec<[AnyChannel<FlatSamples>; 4]> = SmallVec::new();
    let n = g.pixel_count();
    let mut add = |name: &str, v: Vec<f32>, half: bool| {
        if drop == Some(name) {
            return;
        }
        let samples = if half {
            FlatSamples::F16(v.iter().map(|&f| f16::from_f32(f)).collect())
        } else {
            FlatSamples::F32(v)
        };
        list.push(AnyChannel::new(name, samples));
    };
    for c in ["R", "G", "B", "A"] {
        add(&format!("ViewLayer.Combined.{c}"), vec![0.5; n], true);
    }
    add("ViewLayer.Depth.Z", vec![3.0; n], false);
    let comp = |data: &[[f32; 3]], k: usize| data.iter().map(|p| p[k]).collect::<Vec<_>>();
    for (k, c) in ["X", "Y", "Z"].iter().enumerate() {
        add(&format!("ViewLayer.Normal.{c}"), comp(g.normals(), k), true);
        add(
            &format!("ViewLayer.Position.{c}"),
            comp(g.positions().unwrap(), k),
            false,
        );
    }
    for (k, c) in ["R", "G", "B"].iter().enumerate() {
        add(
            &format!("ViewLayer.Diffuse Color.{c}"),
            comp(g.albedo().unwrap(), k),
            true,
        );
    }
    Image::from_channels(
        (g.width() as usize, g.height() as usize),
        AnyChannels::sort(list),
    )
    .write()
    .to_file(path)
    .unwrap();
}

fn read_rgb_exr(path: &Path) -> Vec<[f32; 3]> {
    let image = read()
        .no_deep_data()
        .largest_resolution_level()
        .all_channels()
        .first_valid_layer()
        .all_attributes()
        .from_file(path)
        .unwrap();
    let ch = |name: &str| -> Vec<f32> {
        let c = image
            .layer_data
            .channel_data
            .list
            .iter()
            .find(|c| c.name.to_string() == name)
            .unwrap_or_else(|| panic!("no channel {name}"));
        match &c.sample_data {
            FlatSamples::F32(v) => v.clone(),
            other => panic!("channel {name} is not f32: {other:?}"),
        }
    };
    let (r, g, b) = (ch("R"), ch("G"), ch("B"));
    (0..r.len()).map(|i| [r[i], g[i], b[i]]).collect()
}

struct Fixture {
    dir: PathBuf,
    gbuffer: PathBuf,
    scene: PathBuf,
    scene_value: illum::Scene,
}

fn fixture(name: &str, seed: u64) -> Fixture {
    let dir = tempdir(name);
    let mut rng = Rng::new(seed);
    let scene_value = random::scene(&mut rng, SceneChoice::default());
    let g = random::gbuffer(&mut rng, 33, 19);
    let gbuffer = dir.join("frame.exr");
    write_blender_style(&gbuffer, &g, None);
    let scene = dir.join("scene.json");
    std::fs::write(&scene, serde_json::to_string_pretty(&scene_value).unwrap()).unwrap();
    Fixture {
        dir,
        gbuffer,
        scene,
        scene_value,
    }
}

#[test]
fn shade_on_a_blender_style_exr_matches_the_formula_on_every_backend() {
    let f = fixture("backends", 5);
    // What the file holds (half floats quantise the normals and albedo).
    let g = illum::io::exr::read_gbuffer(&f.gbuffer, None).unwrap();
    let formula = common::formula::shade(&f.scene_value, &g);
    for backend in ["gpu", "cpu", "reference"] {
        let out = f.dir.join(format!("{backend}.exr"));
        let stats = f.dir.join(format!("{backend}.json"));
        let o = shade(
            s(&f.gbuffer),
            s(&f.scene),
            &out,
            &["--backend", backend, "--stats", s(&stats)],
        );
        assert!(o.status.success(), "{backend}: {}", stderr(&o));
        assert!(!stderr(&o).contains("validation"), "{}", stderr(&o));
        let pixels = read_rgb_exr(&out);
        let d = common::formula::max_abs_diff(&pixels, &formula);
        assert!(d <= 1e-4, "{backend}: max abs {d:e} against the formula");
        let v: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(&stats).unwrap()).unwrap();
        for key in [
            "backend",
            "device",
            "width",
            "height",
            "lights",
            "timings_ms",
            "gbuffer",
            "plan",
        ] {
            assert!(v.get(key).is_some(), "stats lacks {key}: {v}");
        }
        for key in ["upload", "compute", "readback", "total", "plan"] {
            assert!(v["timings_ms"][key].is_number(), "timings_ms.{key}: {v}");
        }
        let pairs = &v["pixel_lights"];
        let total = (g.width() * g.height()) as u64 * f.scene_value.lights.len() as u64;
        assert_eq!(pairs["total"].as_u64(), Some(total), "{v}");
        let evaluated = pairs["evaluated"].as_u64().unwrap();
        assert!(evaluated > 0 && evaluated <= total, "{v}");
        assert_eq!(v["width"], 33);
        assert_eq!(v["backend"], backend);
        assert!(v["plan"]["left_out"].is_array());
        let d = g.diagnostics();
        assert_eq!(v["gbuffer"]["background_pixels"], d.background_pixels);
        assert_eq!(v["gbuffer"]["invalid_pixels"], d.invalid_pixels);
    }
}

#[test]
fn png_output_is_srgb_and_the_right_size() {
    let f = fixture("png", 6);
    let out = f.dir.join("out.png");
    let o = shade(s(&f.gbuffer), s(&f.scene), &out, &[]);
    assert!(o.status.success(), "{}", stderr(&o));
    let img = image::open(&out).unwrap().to_rgb8();
    assert_eq!(img.dimensions(), (33, 19));
    let mask = f.dir.join("mask.png");
    let o = shade(s(&f.gbuffer), s(&f.scene), &out, &["--mask", s(&mask)]);
    assert!(o.status.success(), "{}", stderr(&o));
    let m = image::open(&mask).unwrap().to_rgb8();
    let g = illum::io::exr::read_gbuffer(&f.gbuffer, None).unwrap();
    let red = m.pixels().filter(|p| p.0 == [230, 30, 30]).count() as u64;
    let black = m.pixels().filter(|p| p.0 == [0, 0, 0]).count() as u64;
    let d = g.diagnostics();
    assert_eq!((black, red), (d.background_pixels, d.invalid_pixels));
    assert_eq!(illum::io::png::srgb8(0.5), 188);
    assert_eq!(illum::io::png::srgb8(2.0), 255);
    assert_eq!(illum::io::png::srgb8(f32::NAN), 0);
}

#[test]
fn conform_passes_and_writes_a_report() {
    let f = fixture("conform", 7);
    let report = f.dir.join("report");
    let o = illum(&[
        "conform",
        "--gbuffer",
        s(&f.gbuffer),
        "--scene",
        s(&f.scene),
        "--report",
        s(&report),
    ]);
    let text = String::from_utf8_lossy(&o.stdout);
    assert!(o.status.success(), "{text}{}", stderr(&o));
    for needle in [
        "max abs error",
        "max rel error",
        "rel L2 error",
        "tolerance",
        "PASS",
    ] {
        assert!(text.contains(needle), "summary lacks {needle}: {text}");
    }
    for file in [
        "summary.txt",
        "report.json",
        "heatmap.png",
        "heatmap.svg",
        "histogram.svg",
        "mask.png",
    ] {
        assert!(report.join(file).is_file(), "no {file}");
    }
    assert!(
        text.contains("worst #1: pixel ("),
        "the summary points at the worst pixels: {text}"
    );
    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(report.join("report.json")).unwrap())
            .unwrap();
    for key in [
        "max_abs_err",
        "max_rel_err",
        "rel_l2_err",
        "max_bound",
        "channels_over_bound",
        "worst",
    ] {
        assert!(json.get(key).is_some(), "report.json lacks {key}");
    }
    let svg = std::fs::read_to_string(report.join("histogram.svg")).unwrap();
    assert!(svg.starts_with("<svg") && svg.contains("bound"));
}

#[test]
fn demo_runs_and_its_files_feed_shade() {
    let dir = tempdir("demo");
    let (png, exr, json) = (dir.join("demo.png"), dir.join("g.exr"), dir.join("s.json"));
    let o = illum(&[
        "demo",
        "--out",
        s(&png),
        "--size",
        "64x36",
        "--write-gbuffer",
        s(&exr),
        "--write-scene",
        s(&json),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(String::from_utf8_lossy(&o.stdout).contains("within the derived tolerance"));
    let out = dir.join("again.exr");
    let o = shade(s(&exr), s(&json), &out, &[]);
    assert!(o.status.success(), "{}", stderr(&o));
}

#[test]
fn devices_lists_at_least_one_device() {
    let o = illum(&["devices"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let text = String::from_utf8_lossy(&o.stdout);
    assert!(text.contains("driver"), "{text}");
}

/// Each bad input: exit non-zero, a one-line message naming the problem, no output.
#[test]
fn bad_input_is_named_and_leaves_no_output() {
    let f = fixture("bad", 8);
    let mut rng = Rng::new(9);
    let g = random::gbuffer(&mut rng, 8, 8);
    let no_normal_z = f.dir.join("no-normal-z.exr");
    write_blender_style(&no_normal_z, &g, Some("ViewLayer.Normal.Z"));
    let no_position = f.dir.join("no-position.exr");
    {
        let mut list: SmallVec<[AnyChannel<FlatSamples>; 4]> = SmallVec::new();
        for c in ["X", "Y", "Z"] {
            list.push(AnyChannel::new(
                format!("Normal.{c}").as_str(),
                FlatSamples::F32(vec![0.5; 4]),
            ));
        }
        Image::from_channels((2, 2), AnyChannels::sort(list))
            .write()
            .to_file(&no_position)
            .unwrap();
    }
    let not_exr = f.dir.join("not.exr");
    std::fs::write(&not_exr, b"definitely not an EXR").unwrap();
    let scene_with = |name: &str, text: &str| {
        let p = f.dir.join(name);
        std::fs::write(&p, text).unwrap();
        p
    };
    let unknown_key = scene_with("unknown.json", r#"{"eye": [0,0,5], "lightz": []}"#);
    let negative = scene_with(
        "negative.json",
        r#"{"eye": [0,0,5], "material": {"shininess": -3}}"#,
    );
    let nan = scene_with("nan.json", r#"{"eye": [0,0,NaN]}"#);
    let point = scene_with(
        "point.json",
        r#"{"eye": [0,0,5], "lights": [{"type": "point", "position": [0,0,2]}]}"#,
    );
    let gb = s(&f.gbuffer).to_string();
    let sc = s(&f.scene).to_string();
    let cases: Vec<(Vec<String>, &str)> = vec![
        (
            vec![f.dir.join("missing.exr").display().to_string(), sc.clone()],
            "missing.exr",
        ),
        (
            vec![s(&no_normal_z).into(), sc.clone()],
            "ViewLayer.Normal.Z",
        ),
        (vec![s(&no_position).into(), s(&point).into()], "Position"),
        (vec![s(&not_exr).into(), sc.clone()], "not.exr"),
        (
            vec![gb.clone(), f.dir.join("missing.json").display().to_string()],
            "missing.json",
        ),
        (vec![gb.clone(), s(&unknown_key).into()], "lightz"),
        (vec![gb.clone(), s(&negative).into()], "material.shininess"),
        (vec![gb.clone(), s(&nan).into()], "nan.json"),
    ];
    for (k, (inputs, needle)) in cases.iter().enumerate() {
        for ext in ["png", "exr"] {
            let out = f.dir.join(format!("out-{k}.{ext}"));
            let o = shade(&inputs[0], &inputs[1], &out, &[]);
            let err = stderr(&o);
            assert_eq!(o.status.code(), Some(2), "case {k}: {err}");
            assert!(err.contains(needle), "case {k}: `{needle}` not in: {err}");
            assert_eq!(
                err.trim().lines().count(),
                1,
                "case {k}: not one line: {err}"
            );
            assert!(!out.exists(), "case {k}: output written despite the error");
        }
    }
    // An unknown output format fails before anything is written.
    let o = shade(&gb, &sc, &f.dir.join("out.tiff"), &[]);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains(".exr"), "{}", stderr(&o));
    // No temporary files are left behind either.
    for entry in std::fs::read_dir(&f.dir).unwrap() {
        let name = entry.unwrap().file_name().to_string_lossy().into_owned();
        assert!(!name.contains("illum-tmp"), "left behind: {name}");
    }
}

#[test]
fn a_failed_run_does_not_replace_an_existing_output() {
    let f = fixture("keep", 10);
    let out = f.dir.join("keep.png");
    std::fs::write(&out, b"previous").unwrap();
    let bad = f.dir.join("bad.json");
    std::fs::write(&bad, "{").unwrap();
    let o = shade(s(&f.gbuffer), s(&bad), &out, &[]);
    assert_eq!(o.status.code(), Some(2));
    assert_eq!(std::fs::read(&out).unwrap(), b"previous");
}

#[test]
fn a_size_mismatch_is_rejected_by_the_library() {
    let e = illum::GBuffer::new(4, 4, vec![[0.0; 3]; 16], Some(vec![[0.0; 3]; 15]), None)
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("size mismatch") && e.contains("positions"),
        "{e}"
    );
}

#[test]
fn blender_glossy_color_is_ks_and_lights_adds_gltf_lights() {
    let f = fixture("gloss", 12);
    let g = illum::io::exr::read_gbuffer(&f.gbuffer, None).unwrap();
    // Rewrite the frame with Blender's glossy colour pass beside the others.
    let path = f.dir.join("glossy.exr");
    {
        let image = read()
            .no_deep_data()
            .largest_resolution_level()
            .all_channels()
            .first_valid_layer()
            .all_attributes()
            .from_file(&f.gbuffer)
            .unwrap();
        let mut list = image.layer_data.channel_data.list.clone();
        for c in ["R", "G", "B"] {
            list.push(AnyChannel::new(
                format!("ViewLayer.GlossCol.{c}").as_str(),
                FlatSamples::F32(vec![0.25; g.pixel_count()]),
            ));
        }
        Image::from_channels(
            (g.width() as usize, g.height() as usize),
            AnyChannels::sort(list),
        )
        .write()
        .to_file(&path)
        .unwrap();
    }
    let layered = illum::io::exr::read_gbuffer(&path, None).unwrap();
    assert_eq!(
        layered.materials().ks.as_ref().map(|k| k[0]),
        Some([0.25; 3]),
        "GlossCol is read as ks"
    );
    let gltf = f.dir.join("lights.gltf");
    std::fs::write(
        &gltf,
        r#"{"asset": {"version": "2.0"},
            "extensions": {"KHR_lights_punctual": {"lights": [{"type": "point", "intensity": 5}]}},
            "nodes": [{"translation": [0, 0, 3], "extensions": {"KHR_lights_punctual": {"light": 0}}}]}"#,
    )
    .unwrap();
    let stats = f.dir.join("stats.json");
    let out = f.dir.join("out.exr");
    let report = f.dir.join("report");
    let o = shade(
        s(&path),
        s(&f.scene),
        &out,
        &["--lights", s(&gltf), "--stats", s(&stats)],
    );
    assert!(o.status.success(), "{}", stderr(&o));
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&stats).unwrap()).unwrap();
    assert_eq!(v["lights"], f.scene_value.lights.len() + 1);
    let o = illum(&[
        "conform",
        "--gbuffer",
        s(&path),
        "--scene",
        s(&f.scene),
        "--lights",
        s(&gltf),
        "--report",
        s(&report),
    ]);
    assert!(
        o.status.success(),
        "{}{}",
        String::from_utf8_lossy(&o.stdout),
        stderr(&o)
    );
    let bad = f.dir.join("bad.gltf");
    std::fs::write(&bad, "{}").unwrap();
    let o = shade(
        s(&path),
        s(&f.scene),
        &f.dir.join("never.exr"),
        &["--lights", s(&bad)],
    );
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("bad.gltf"), "{}", stderr(&o));
    assert!(!f.dir.join("never.exr").exists());
}

#[test]
fn stats_explain_what_was_left_out_and_full_keeps_everything() {
    let f = fixture("leftout", 13);
    let mut scene = f.scene_value.clone();
    scene.material.ks = illum::scene::Rgb::ZERO;
    scene.material.emission = illum::scene::Rgb::ZERO;
    let path = f.dir.join("diffuse.json");
    std::fs::write(&path, serde_json::to_string(&scene).unwrap()).unwrap();
    let read_stats = |full: bool| {
        let stats = f.dir.join(format!("stats-{full}.json"));
        let out = f.dir.join(format!("out-{full}.exr"));
        let mut extra = vec!["--stats", s(&stats)];
        if full {
            extra.push("--full");
        }
        let o = shade(s(&f.gbuffer), s(&path), &out, &extra);
        assert!(o.status.success(), "{}", stderr(&o));
        let v: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(&stats).unwrap()).unwrap();
        (v, read_rgb_exr(&out))
    };
    let (planned, a) = read_stats(false);
    let (full, b) = read_stats(true);
    let left_out: Vec<String> =
        serde_json::from_value(planned["plan"]["left_out"].clone()).unwrap();
    assert!(left_out.contains(&"specular".to_string()), "{left_out:?}");
    assert!(left_out.contains(&"emission".to_string()), "{left_out:?}");
    assert_eq!(full["plan"]["left_out"], serde_json::json!([]));
    assert_eq!(full["plan"]["full"], true);
    assert_eq!(a, b, "planned and --full images differ");
}

#[test]
fn batch_shades_many_frames_and_reports_the_bad_one() {
    let f = fixture("batch", 14);
    let mut frames = Vec::new();
    for k in 0..3 {
        let mut rng = Rng::new(100 + k);
        let g = random::gbuffer(&mut rng, 21, 9);
        let p = f.dir.join(format!("frame_{k:04}.exr"));
        write_blender_style(&p, &g, None);
        frames.push(p);
    }
    let out = f.dir.join("out");
    let mut args = vec![
        "batch",
        "--scene",
        s(&f.scene),
        "--out-dir",
        s(&out),
        "--format",
        "png",
    ];
    args.extend(frames.iter().map(|p| s(p)));
    let o = illum(&args);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(stderr(&o).contains("[3/3]"), "progress: {}", stderr(&o));
    for k in 0..3 {
        assert!(out.join(format!("frame_{k:04}.png")).is_file());
    }
    // One unreadable frame: reported by name, the others still written, exit 65.
    let bad = f.dir.join("frame_bad.exr");
    std::fs::write(&bad, b"nope").unwrap();
    let out2 = f.dir.join("out2");
    let o = illum(&[
        "batch",
        "--scene",
        s(&f.scene),
        "--out-dir",
        s(&out2),
        s(&frames[0]),
        s(&bad),
        s(&frames[1]),
    ]);
    assert_eq!(o.status.code(), Some(65), "{}", stderr(&o));
    assert!(stderr(&o).contains("frame_bad.exr"), "{}", stderr(&o));
    assert!(out2.join("frame_0000.exr").is_file() && out2.join("frame_0001.exr").is_file());
    assert!(!out2.join("frame_bad.exr").exists());
}

#[test]
fn bench_pixels_per_chunk_splits_the_submissions_and_keeps_the_image() {
    let dir = tempdir("bench-chunks");
    let row = |chunk: Option<&str>| {
        let json = dir.join(format!("b{}.json", chunk.unwrap_or("default")));
        let mut args = vec![
            "bench",
            "--sizes",
            "48x32",
            "--lights",
            "1",
            "--variants",
            "default",
            "--backends",
            "gpu",
            "--repeats",
            "1",
            "--json",
            s(&json),
        ];
        if let Some(c) = chunk {
            args.extend(["--pixels-per-chunk", c]);
        }
        let o = illum(&args);
        assert!(o.status.success(), "{}", stderr(&o));
        let v: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
        v["rows"][0].clone()
    };
    let whole = row(None);
    let split = row(Some("512"));
    assert_eq!(whole["dispatches"], 1, "{whole}");
    // 1,536 pixels in chunks of 512.
    assert_eq!(split["dispatches"], 3, "{split}");
    // The same pixels shaded by the same code: the same image, so the same errors.
    for key in ["max_rel_err", "rel_l2_err"] {
        assert_eq!(whole[key], split[key], "{key}: {whole} against {split}");
    }
    let o = illum(&["bench", "--pixels-per-chunk", "0"]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(stderr(&o).contains("--pixels-per-chunk"), "{}", stderr(&o));
}

#[test]
fn bench_writes_the_error_against_time_table_json_and_plot() {
    let dir = tempdir("bench");
    let (json, md, svg) = (dir.join("b.json"), dir.join("b.md"), dir.join("b.svg"));
    let o = illum(&[
        "bench",
        "--sizes",
        "48x32,64x36",
        "--lights",
        "1,20",
        "--variants",
        "default,plain-sum,ranged-culled",
        "--repeats",
        "2",
        "--json",
        s(&json),
        "--markdown",
        s(&md),
        "--plot",
        s(&svg),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    let rows = v["rows"].as_array().unwrap();
    assert_eq!(
        rows.len(),
        2 * 2 * 3 * 2,
        "sizes × lights × variants × backends"
    );
    for r in rows {
        for key in [
            "variant",
            "backend",
            "width",
            "height",
            "lights",
            "ms",
            "pixel_lights_per_s",
            "max_rel_err",
            "rel_l2_err",
        ] {
            assert!(r.get(key).is_some(), "row lacks {key}: {r}");
        }
        assert!(r["max_rel_err"].as_f64().unwrap() < 1e-3, "{r}");
    }
    assert!(v["machine"]["fma_gflops"].as_f64().unwrap() > 0.0);
    let table = std::fs::read_to_string(&md).unwrap();
    assert!(
        table.contains("| variant |") && table.contains("fitted exponent"),
        "{table}"
    );
    assert!(std::fs::read_to_string(&svg).unwrap().contains("<circle"));
}
