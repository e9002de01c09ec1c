//! Outputs, round two: no output replaces an input or another output (by file
//! identity), a full disk or a file-size limit never commits a partial file,
//! `--skip-existing` skips only complete images, temporary files survive a second
//! writer in another PID namespace, and a long frame spec costs only its shard.

use std::os::unix::process::ExitStatusExt;
use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};

use super::*;

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

/// Exit 2 in one line naming every part of `names`, and `file` as it was.
fn assert_refused(o: &Output, what: &str, names: &[&str], file: &Path, before: &[u8]) {
    assert_clean_error(o, what);
    let e = stderr(o);
    for n in names {
        assert!(e.contains(n), "{what}: `{n}` not named: {e}");
    }
    assert_eq!(
        std::fs::read(file).unwrap(),
        before,
        "{what}: {} changed",
        file.display()
    );
}

fn shade(i: &Inputs, extra: &[&str]) -> Output {
    cpu_shade(&i.gbuffer, &i.scene)
        .args(extra)
        .output()
        .unwrap()
}

#[test]
fn an_output_that_is_an_input_by_any_name_is_refused() {
    let i = inputs("identity-shade");
    let d = &i.dir;
    let g = std::fs::read(&i.gbuffer).unwrap();
    let scene = std::fs::read(&i.scene).unwrap();
    std::fs::create_dir(d.join("real")).unwrap();
    std::os::unix::fs::symlink(d, d.join("real/up")).unwrap();
    std::fs::hard_link(&i.gbuffer, d.join("hard.exr")).unwrap();
    std::os::unix::fs::symlink(&i.gbuffer, d.join("soft.exr")).unwrap();
    for (what, out) in [
        ("the same name", i.gbuffer.clone()),
        ("through a folder not made yet", d.join("not-yet/../g.exr")),
        ("through a symlinked folder", d.join("real/up/g.exr")),
        ("a hard link", d.join("hard.exr")),
        ("a symbolic link", d.join("soft.exr")),
    ] {
        let o = shade(&i, &["--out", s(&out)]);
        assert_refused(&o, what, &["--out", "--gbuffer"], &i.gbuffer, &g);
    }
    let o = shade(&i, &["--out", s(&d.join("o.png")), "--stats", s(&i.scene)]);
    assert_refused(
        &o,
        "--stats on the scene",
        &["--stats", "--scene"],
        &i.scene,
        &scene,
    );
    // --mask is a PNG; a scene of that name shows the mask is checked too.
    let png_scene = d.join("scene.png");
    std::fs::copy(&i.scene, &png_scene).unwrap();
    let o = illum()
        .args(["shade", "--backend", "cpu", "--gbuffer", s(&i.gbuffer)])
        .args(["--scene", s(&png_scene), "--out", s(&d.join("o.png"))])
        .args(["--mask", s(&d.join("real/up/scene.png"))])
        .output()
        .unwrap();
    assert_refused(
        &o,
        "--mask on the scene",
        &["--mask", "--scene"],
        &png_scene,
        &scene,
    );
    let gltf = d.join("l.gltf");
    let light = r#"{"asset":{"version":"2.0"},"extensionsUsed":["KHR_lights_punctual"],
        "extensions":{"KHR_lights_punctual":{"lights":[{"type":"point","intensity":1}]}},
        "nodes":[{"extensions":{"KHR_lights_punctual":{"light":0}}}],"scenes":[{"nodes":[0]}]}"#;
    std::fs::write(&gltf, light).unwrap();
    let o = shade(
        &i,
        &[
            "--lights",
            s(&gltf),
            "--out",
            s(&d.join("o.png")),
            "--stats",
            s(&gltf),
        ],
    );
    assert_refused(
        &o,
        "--stats on --lights",
        &["--stats", "--lights"],
        &gltf,
        light.as_bytes(),
    );
    assert!(!d.join("o.png").exists() && temporaries(d).is_empty());
}

#[test]
fn two_outputs_of_one_command_on_one_file_are_refused() {
    let i = inputs("identity-outputs");
    let d = &i.dir;
    let out = d.join("o.png");
    std::fs::write(&out, b"old").unwrap();
    for (what, extra, flags) in [
        (
            "--stats = --out",
            vec!["--stats", "o.png"],
            ["--stats", "--out"],
        ),
        (
            "--mask = --out",
            vec!["--mask", "./o.png"],
            ["--mask", "--out"],
        ),
    ] {
        let o = illum()
            .current_dir(d)
            .args(["shade", "--backend", "cpu", "--gbuffer", "g.exr"])
            .args(["--scene", "s.json", "--out", "o.png"])
            .args(&extra)
            .output()
            .unwrap();
        assert_refused(&o, what, &flags, &out, b"old");
    }
    let demo = |extra: &[&str]| {
        illum()
            .current_dir(d)
            .args(["demo", "--size", "8x8", "--backend", "cpu"])
            .args(extra)
            .output()
            .unwrap()
    };
    let o = demo(&["--out", "x.exr", "--write-gbuffer", "sub/../x.exr"]);
    assert_clean_error(&o, "demo --write-gbuffer = --out");
    assert!(stderr(&o).contains("--write-gbuffer") && stderr(&o).contains("--out"));
    let o = demo(&[
        "--out",
        "x.png",
        "--write-gbuffer",
        "y.exr",
        "--write-scene",
        "./y.exr",
    ]);
    assert_clean_error(&o, "demo --write-scene = --write-gbuffer");
    assert!(stderr(&o).contains("--write-scene") && stderr(&o).contains("--write-gbuffer"));
    assert!(!d.join("x.exr").exists() && !d.join("y.exr").exists());
    // conform's report files against its inputs: a scene named like one of them.
    std::fs::create_dir(d.join("report")).unwrap();
    let scene = d.join("report/summary.txt");
    std::fs::copy(&i.scene, &scene).unwrap();
    let before = std::fs::read(&scene).unwrap();
    let o = illum()
        .args([
            "conform",
            "--device",
            "lavapipe",
            "--gbuffer",
            s(&i.gbuffer),
        ])
        .args(["--scene", s(&scene), "--report", s(&d.join("report"))])
        .output()
        .unwrap();
    assert_refused(
        &o,
        "conform --report",
        &["--report", "--scene"],
        &scene,
        &before,
    );
}

/// G-buffers `in/f.NNNN.exr` of `frames`, each of `size`, and a scene, in `dir`.
fn frames(dir: &Path, frames: impl IntoIterator<Item = i64>, size: (u32, u32)) -> PathBuf {
    std::fs::create_dir_all(dir.join("in")).unwrap();
    let (scene, g) = illum::demo::default_scene(size.0, size.1);
    for f in frames {
        io::exr::write_gbuffer(
            &dir.join(format!("in/f.{f:04}.exr")),
            &g,
            "ViewLayer",
            false,
        )
        .unwrap();
    }
    let path = dir.join("scene.json");
    std::fs::write(&path, serde_json::to_string(&scene).unwrap()).unwrap();
    path
}

fn batch(dir: &Path, scene: &Path, frames: &str, extra: &[&str]) -> Command {
    let mut c = illum();
    c.current_dir(dir)
        .args(["batch", "--backend", "cpu", "--scene", s(scene)])
        .args(["--input", "in/f.####.exr", &format!("--frames={frames}")])
        .args(extra);
    c
}

#[test]
fn batch_refuses_outputs_that_reach_an_input_of_any_frame() {
    let d = tempdir("identity-batch");
    let scene = frames(&d, 1..=10, (12, 9));
    let inputs: Vec<Vec<u8>> = (1..=10)
        .map(|f| std::fs::read(d.join(format!("in/f.{f:04}.exr"))).unwrap())
        .collect();
    std::os::unix::fs::symlink(d.join("in"), d.join("lit")).unwrap();
    let o = batch(&d, &scene, "1-10", &["--out-dir", "lit"])
        .output()
        .unwrap();
    assert_clean_error(&o, "--out-dir a link to the inputs");
    assert!(
        stderr(&o).contains("frame 1") && stderr(&o).contains("in/f.0001.exr"),
        "{}",
        stderr(&o)
    );
    // A shard of one frame whose output is another shard's input, through the link.
    let o = batch(&d, &scene, "1-10", &["--output", "lit/f.000#.exr"])
        .args(["--chunk-size", "1", "--task-index", "0"])
        .output()
        .unwrap();
    assert_clean_error(&o, "an output that is frame 1's input, in shard 0");
    let o = batch(&d, &scene, "1,10", &["--output", "lit/f.00#0.exr"])
        .args(["--chunk-size", "1", "--task-index", "0"])
        .output()
        .unwrap();
    assert_clean_error(&o, "frame 1's output is frame 10's input, in another shard");
    assert!(stderr(&o).contains("frame 10"), "{}", stderr(&o));
    // A hard link in the output folder to the frame's own input.
    std::fs::create_dir(d.join("out")).unwrap();
    std::fs::hard_link(d.join("in/f.0003.exr"), d.join("out/f.0003.exr")).unwrap();
    let o = batch(&d, &scene, "3", &["--out-dir", "out"])
        .output()
        .unwrap();
    assert_clean_error(&o, "a hard link to the input");
    for f in 1..=10 {
        let now = std::fs::read(d.join(format!("in/f.{f:04}.exr"))).unwrap();
        assert_eq!(now, inputs[f as usize - 1], "input {f} changed");
    }
    // A name longer than the file system allows is a usage error, not a retry.
    let long = format!("out/{}.#.exr", "n".repeat(300));
    let o = batch(&d, &scene, "1-2", &["--output", &long])
        .output()
        .unwrap();
    assert_clean_error(&o, "an overlong output name");
}

#[test]
fn a_mask_under_an_exr_name_is_refused() {
    let i = inputs("mask-exr");
    let o = shade(
        &i,
        &[
            "--out",
            s(&i.dir.join("o.exr")),
            "--mask",
            s(&i.dir.join("m.exr")),
        ],
    );
    assert_clean_error(&o, "--mask m.exr");
    assert!(stderr(&o).contains("m.exr"), "{}", stderr(&o));
    assert!(!i.dir.join("m.exr").exists() && !i.dir.join("o.exr").exists());
}

/// The size of the image at `path`, decoded whole (a PNG by `image`, an EXR by `exr`,
/// neither of them the header check under test), or a panic naming it.
fn decoded_size(path: &Path) -> (u32, u32) {
    if path.extension().is_some_and(|e| e == "exr") {
        let image = exr::prelude::read_first_rgba_layer_from_file(
            path,
            |size, _| size,
            |_, _, _: (f32, f32, f32, f32)| {},
        )
        .unwrap_or_else(|e| panic!("{}: not a whole image: {e}", path.display()));
        let size = image.layer_data.size;
        (size.0 as u32, size.1 as u32)
    } else {
        let image = image::open(path)
            .unwrap_or_else(|e| panic!("{}: not a whole image: {e}", path.display()));
        (image.width(), image.height())
    }
}

/// Runs `script` under `sh` in a private mount namespace with a tmpfs of `kib` KiB at
/// `$T` (removed with the namespace); `$KEEP` is `keep`, a folder outside it.
fn on_small_disk(kib: u32, keep: &Path, script: &str) -> Output {
    let mount = keep.join("mnt");
    std::fs::create_dir_all(&mount).unwrap();
    let o = Command::new("unshare")
        .args(["-m", "--propagation", "private", "sh", "-c"])
        .arg(format!(
            "set -u; mount -t tmpfs -o size={kib}k illum-full \"$T\" || exit 99\n{script}"
        ))
        .env("T", &mount)
        .env("KEEP", keep)
        .env("ILLUM", env!("CARGO_BIN_EXE_illum"))
        .env("ILLUM_VALIDATION", "1")
        .output()
        .unwrap();
    assert_ne!(o.status.code(), Some(99), "no tmpfs: {}", stderr(&o));
    o
}

fn code_in(o: &Output, step: &str) -> i32 {
    let out = String::from_utf8_lossy(&o.stdout);
    out.lines()
        .find_map(|l| l.strip_prefix(&format!("{step} ")))
        .unwrap_or_else(|| panic!("no {step} in {out} / {}", stderr(o)))
        .trim()
        .parse()
        .unwrap()
}

/// A full disk mid-batch: exit 74, every file under a real name a whole image, no
/// temporary left; then `--skip-existing` on a disk with room shades exactly the
/// frames that were lost.
fn full_disk_mid_batch(format: &str, kib: u32) {
    let d = tempdir(&format!("full-{format}"));
    let scene = frames(&d, 1..=12, (96, 64));
    let o = on_small_disk(
        kib,
        &d,
        &format!(
            "cd {dir}\n\
             \"$ILLUM\" batch --backend cpu --progress none --scene {scene} --input 'in/f.####.exr' \
             --frames 1-12 --output \"$T/o.####.{format}\"; echo \"first $?\"\n\
             cp -a \"$T\" \"$KEEP/after-full\"\n\
             mount -o remount,size=64m \"$T\"\n\
             \"$ILLUM\" batch --backend cpu --progress json --scene {scene} --input 'in/f.####.exr' \
             --frames 1-12 --output \"$T/o.####.{format}\" --skip-existing > \"$KEEP/resume.json\"; \
             echo \"second $?\"\n\
             cp -a \"$T\" \"$KEEP/after-resume\"",
            dir = s(&d),
            scene = s(&scene),
        ),
    );
    assert_eq!(code_in(&o, "first"), 74, "{format}: {}", stderr(&o));
    let full = d.join("after-full");
    let written = files(&full);
    assert!(temporaries(&full).is_empty(), "{written:?}");
    assert!(
        !written.is_empty() && written.len() < 12,
        "{format}: {written:?}"
    );
    for f in &written {
        decoded_size(&full.join(f));
    }
    assert_eq!(code_in(&o, "second"), 0, "{format}: {}", stderr(&o));
    let resume = std::fs::read_to_string(d.join("resume.json")).unwrap();
    let shaded = resume
        .lines()
        .filter(|l| l.contains(r#""event":"frame""#))
        .count();
    assert_eq!(shaded, 12 - written.len(), "{format}: {resume}");
    let after = d.join("after-resume");
    assert_eq!(files(&after).len(), 12, "{:?}", files(&after));
    for f in files(&after) {
        decoded_size(&after.join(&f));
    }
}

#[test]
fn a_full_disk_mid_batch_commits_no_partial_png_and_resume_finishes() {
    full_disk_mid_batch("png", 48);
}

#[test]
fn a_full_disk_mid_batch_commits_no_partial_exr_and_resume_finishes() {
    full_disk_mid_batch("exr", 240);
}

#[test]
fn shade_on_a_full_disk_is_exit_2_and_commits_nothing() {
    let i = inputs("full-shade");
    let (_, g) = illum::demo::default_scene(96, 64);
    let big = i.dir.join("big.exr");
    io::exr::write_gbuffer(&big, &g, "ViewLayer", false).unwrap();
    // The GPU (lavapipe) and the fast CPU backend: the image each hands over is
    // written the same way, and each run must fail the same way.
    for (backend, out) in [("cpu", "o.png"), ("cpu", "o.exr"), ("gpu", "o.png")] {
        let o = on_small_disk(
            8,
            &i.dir,
            &format!(
                "\"$ILLUM\" shade --backend {backend} --device lavapipe --gbuffer {} \
                 --scene {} --out \"$T/{out}\" --mask \"$T/m.png\"; echo \"shade $?\"; \
                 ls -A \"$T\"",
                s(&big),
                s(&i.scene)
            ),
        );
        assert_eq!(code_in(&o, "shade"), 2, "{backend} {out}: {}", stderr(&o));
        assert!(
            stderr(&o).contains("No space left"),
            "{backend} {out}: {}",
            stderr(&o)
        );
        let listed = String::from_utf8_lossy(&o.stdout);
        assert_eq!(
            listed.lines().count(),
            1,
            "{backend} {out}: files left: {listed}"
        );
    }
}

#[test]
fn skip_existing_shades_again_what_is_not_a_complete_image_of_the_input_s_size() {
    let d = tempdir("skip-complete");
    let scene = frames(&d, 1..=5, (12, 9));
    for ext in ["exr", "png"] {
        let output = format!("out-{ext}/o.####.{ext}");
        let o = batch(&d, &scene, "1-5", &["--output", &output])
            .output()
            .unwrap();
        assert!(o.status.success(), "{}", stderr(&o));
        let out = |f: i64| d.join(format!("out-{ext}/o.{f:04}.{ext}"));
        std::fs::write(out(1), b"").unwrap();
        let whole = std::fs::read(out(2)).unwrap();
        std::fs::write(out(2), &whole[..whole.len() - 5]).unwrap();
        // A complete image of another size.
        let (_, small) = illum::demo::default_scene(5, 4);
        let image = cpu::reference::shade(&illum::demo::default_scene(5, 4).0, &small);
        std::fs::remove_file(out(3)).unwrap();
        io::write_image(&out(3), &image.to_image()).unwrap();
        std::fs::remove_file(out(5)).unwrap();
        std::fs::create_dir(out(5)).unwrap();
        let o = batch(&d, &scene, "1-5", &["--output", &output, "--skip-existing"])
            .args(["--progress", "json"])
            .output()
            .unwrap();
        assert_eq!(o.status.code(), Some(74), "{ext}: {}", stderr(&o));
        let events = String::from_utf8_lossy(&o.stdout);
        let of = |kind: &str| -> Vec<i64> {
            events
                .lines()
                .filter_map(|l| serde_json::from_str::<serde_json::Value>(l).ok())
                .filter(|e| e["event"] == kind)
                .map(|e| e["frame"].as_i64().unwrap())
                .collect()
        };
        assert_eq!(of("skip"), [4], "{ext}: {events}");
        let mut shaded = of("frame");
        shaded.sort();
        assert_eq!(shaded, [1, 2, 3], "{ext}: {events}");
        assert_eq!(of("fail"), [5], "{ext}: {events}");
        for f in 1..=3 {
            assert_eq!(decoded_size(&out(f)), (12, 9), "{ext} frame {f}");
        }
    }
}

/// Child side of the next test: one whole write of `target`, from wherever it runs.
#[test]
fn write_once_in_a_child() {
    let Some(target) = child_arg() else { return };
    io::write_atomically(Path::new(&target), |tmp| {
        std::fs::write(tmp, "second").map_err(|source| illum::Error::Io {
            path: tmp.into(),
            source,
        })
    })
    .unwrap();
    println!("written");
}

#[test]
fn a_writer_in_another_pid_namespace_leaves_a_live_temporary_alone() {
    let dir = tempdir("pidns");
    let target = dir.join("frame.exr");
    let mut first = child("hold_a_temporary_file_open", s(&target))
        .stdout(Stdio::null())
        .spawn()
        .unwrap();
    let deadline = std::time::Instant::now() + std::time::Duration::from_secs(30);
    while temporaries(&dir).is_empty() {
        assert!(std::time::Instant::now() < deadline, "no temporary file");
        std::thread::sleep(std::time::Duration::from_millis(5));
    }
    let live = dir.join(temporaries(&dir).remove(0));
    // Old enough that only its lock can tell it is live.
    let old = std::time::SystemTime::now() - std::time::Duration::from_secs(3600);
    std::fs::File::options()
        .write(true)
        .open(&live)
        .unwrap()
        .set_modified(old)
        .unwrap();
    let exe = std::env::current_exe().unwrap();
    let o = Command::new("unshare")
        .args(["-p", "-f", "--mount-proc"])
        .arg(&exe)
        .args(["--exact", "outputs::write_once_in_a_child", "--nocapture"])
        .args(["--test-threads=1"])
        .env("ILLUM_REL_CHILD", &target)
        .output()
        .unwrap();
    let second_ok = o.status.success() && String::from_utf8_lossy(&o.stdout).contains("written");
    let survived = live.exists();
    let _ = first.kill();
    let _ = first.wait();
    assert!(
        second_ok,
        "{}{}",
        String::from_utf8_lossy(&o.stdout),
        stderr(&o)
    );
    assert_eq!(std::fs::read_to_string(&target).unwrap(), "second");
    assert!(survived, "the live writer's temporary was removed as stale");
    // Once its writer is gone (its lock with it), the next write removes it.
    io::write_atomically(&target, |_| Ok(())).unwrap();
    assert!(temporaries(&dir).is_empty(), "{:?}", temporaries(&dir));
}

/// `illum` with a file-size limit of `bytes`.
fn limited(bytes: u64) -> Command {
    use std::os::unix::process::CommandExt;
    let mut c = illum();
    // SAFETY: setrlimit only, between fork and exec.
    unsafe {
        c.pre_exec(move || {
            let limit = libc::rlimit {
                rlim_cur: bytes,
                rlim_max: bytes,
            };
            if libc::setrlimit(libc::RLIMIT_FSIZE, &limit) != 0 {
                return Err(std::io::Error::last_os_error());
            }
            Ok(())
        });
    }
    c
}

#[test]
fn a_file_size_limit_is_an_error_that_leaves_no_temporary() {
    let d = tempdir("ulimit-f");
    let scene = frames(&d, 1..=2, (128, 128));
    let o = limited(16 << 10)
        .current_dir(&d)
        .args(["shade", "--backend", "cpu", "--gbuffer", "in/f.0001.exr"])
        .args(["--scene", s(&scene), "--out", "o.exr"])
        .output()
        .unwrap();
    assert_eq!(o.status.signal(), None, "killed: {}", stderr(&o));
    assert_clean_error(&o, "shade past ulimit -f");
    assert!(
        !d.join("o.exr").exists() && temporaries(&d).is_empty(),
        "{:?}",
        files(&d)
    );
    let o = limited(16 << 10)
        .current_dir(&d)
        .args([
            "batch",
            "--backend",
            "cpu",
            "--progress",
            "none",
            "--scene",
            s(&scene),
        ])
        .args([
            "--input",
            "in/f.####.exr",
            "--frames",
            "1-2",
            "--out-dir",
            "out",
        ])
        .output()
        .unwrap();
    assert_eq!(o.status.signal(), None, "killed: {}", stderr(&o));
    assert_eq!(o.status.code(), Some(74), "{}", stderr(&o));
    assert!(
        temporaries(&d.join("out")).is_empty(),
        "{:?}",
        files(&d.join("out"))
    );
}

/// `c`'s output and peak RSS (see `measured`).
fn peak_rss(mut c: Command) -> (Output, u64) {
    let (o, _, rss) = measured(&mut c);
    (o, rss)
}

#[test]
fn a_ten_million_frame_spec_costs_only_its_shard() {
    let d = tempdir("ten-million");
    let scene = frames(&d, 9_999_991..=10_000_000, (12, 9));
    // Listing the ten million frames (with their paths) took 3.8 GB.
    const CAP: u64 = 200 << 20;
    let (o, rss) = peak_rss({
        let mut c = batch(&d, &scene, "1-10000000", &["--out-dir", "out"]);
        c.args(["--chunk-size", "10", "--task-count"]);
        c
    });
    assert!(o.status.success(), "{}", stderr(&o));
    assert_eq!(String::from_utf8_lossy(&o.stdout).trim(), "1000000");
    assert!(rss < CAP, "--task-count: {} MiB", rss >> 20);
    let (o, rss) = peak_rss({
        let mut c = batch(&d, &scene, "1-10000000", &["--out-dir", "out"]);
        c.args(["--chunk-size", "10", "--task-index", "999999"]);
        c
    });
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(rss < CAP, "a shard of ten frames: {} MiB", rss >> 20);
    assert_eq!(files(&d.join("out")).len(), 10);
}
