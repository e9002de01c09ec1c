//! Reliability: atomic outputs and their temporary files, bounded reads of hostile
//! headers, overflow at f32's limits, and the command line's behaviour on failure.
//! `docs/reliability.md` lists which test holds which promise.

// The tests' own helper threads (load, pipe readers) may panic when they cannot
// start: that fails the test, as it should.
#![allow(clippy::disallowed_methods)]

mod common;
#[path = "reliability/errors.rs"]
mod errors;
#[path = "reliability/numerics.rs"]
mod numerics;
#[path = "reliability/outputs.rs"]
mod outputs;
#[path = "reliability/reading.rs"]
mod reading;

use std::path::{Path, PathBuf};
use std::process::Command;

use illum::gbuffer::MaterialLayers;
use illum::{compare, cpu, io, GBuffer, Plan, PlanOptions, Scene};

fn tempdir(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("illum-rel-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

fn files(dir: &Path) -> Vec<String> {
    let mut v: Vec<String> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    v.sort();
    v
}

fn temporaries(dir: &Path) -> Vec<String> {
    files(dir)
        .into_iter()
        .filter(|f| f.contains("illum-tmp"))
        .collect()
}

/// Runs the test named `test` of this binary in a child process with `ILLUM_REL_CHILD`
/// set to `arg`: for what must not happen in the test process itself (a sweep of the
/// registry closes it for good; a kill ends it).
fn child(test: &str, arg: &str) -> Command {
    let mut c = Command::new(std::env::current_exe().unwrap());
    c.args(["--exact", test, "--nocapture", "--test-threads=1"])
        .env("ILLUM_REL_CHILD", arg);
    c
}

fn child_arg() -> Option<String> {
    std::env::var("ILLUM_REL_CHILD").ok()
}

#[test]
fn a_254_character_output_name_is_written() {
    let dir = tempdir("long-name");
    let name = format!("{}.txt", "n".repeat(250));
    assert_eq!(name.len(), 254);
    let path = dir.join(&name);
    io::write_atomically(&path, |tmp| {
        std::fs::write(tmp, "ok").map_err(|source| illum::Error::Io {
            path: tmp.into(),
            source,
        })
    })
    .expect("a legal 254-character name");
    assert_eq!(std::fs::read_to_string(&path).unwrap(), "ok");
    assert_eq!(files(&dir), vec![name]);
}

/// Child side of the next test: starts a write and never finishes it.
#[test]
fn hold_a_temporary_file_open() {
    let Some(target) = child_arg() else { return };
    let _ = io::write_atomically(Path::new(&target), |tmp| {
        std::fs::write(tmp, "partial").unwrap();
        println!("holding");
        std::thread::sleep(std::time::Duration::from_secs(60));
        Ok(())
    });
}

#[test]
fn a_killed_writer_s_temporary_file_is_removed_by_the_next_write_of_that_name() {
    let dir = tempdir("killed");
    let target = dir.join("frame.exr");
    let mut writer = child("hold_a_temporary_file_open", target.to_str().unwrap())
        .stdout(std::process::Stdio::null())
        .spawn()
        .unwrap();
    let deadline = std::time::Instant::now() + std::time::Duration::from_secs(30);
    while temporaries(&dir).is_empty() {
        assert!(std::time::Instant::now() < deadline, "no temporary file");
        std::thread::sleep(std::time::Duration::from_millis(5));
    }
    // A second live writer of the same name: its file must survive the cleanup.
    let other = tempdir("killed-live");
    let mut live = child(
        "hold_a_temporary_file_open",
        other.join("frame.exr").to_str().unwrap(),
    )
    .stdout(std::process::Stdio::null())
    .spawn()
    .unwrap();
    while temporaries(&other).is_empty() {
        assert!(std::time::Instant::now() < deadline, "no temporary file");
        std::thread::sleep(std::time::Duration::from_millis(5));
    }
    // Moved beside the killed one: same name, a live owner.
    let live_file = temporaries(&other).remove(0);
    std::fs::rename(other.join(&live_file), dir.join(&live_file)).unwrap();

    writer.kill().unwrap();
    writer.wait().unwrap();
    let left = temporaries(&dir);
    assert_eq!(left.len(), 2, "{left:?}");

    io::write_atomically(&target, |tmp| {
        std::fs::write(tmp, "whole").map_err(|source| illum::Error::Io {
            path: tmp.into(),
            source,
        })
    })
    .unwrap();
    let _ = live.kill();
    let _ = live.wait();
    assert_eq!(std::fs::read_to_string(&target).unwrap(), "whole");
    assert_eq!(
        temporaries(&dir),
        vec![live_file],
        "the killed run's file must go, the live one's stay"
    );
}

/// Child side of the next test: inside a write, sweeps the registry the way a signal
/// handler does, and reports what it saw.
#[test]
fn sweep_inside_a_write() {
    let Some(target) = child_arg() else { return };
    let target = PathBuf::from(target);
    let mut outputs = io::Outputs::new();
    outputs.text(&target.with_extension("a"), "first").unwrap();
    let result = outputs.write(&target, |tmp| {
        std::fs::write(tmp, "partial").unwrap();
        io::remove_temporaries();
        println!("after sweep: temporary exists = {}", tmp.exists());
        Ok(())
    });
    println!("write: {}", result.is_ok());
    println!("commit: {}", outputs.commit().is_ok());
    println!(
        "next write: {}",
        io::write_atomically(&target, |_| Ok(())).is_ok()
    );
}

#[test]
fn remove_temporaries_removes_every_live_temporary_file() {
    let dir = tempdir("sweep");
    let out = child("sweep_inside_a_write", dir.join("o.txt").to_str().unwrap())
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "{stdout}");
    assert!(
        stdout.contains("after sweep: temporary exists = false"),
        "{stdout}"
    );
    assert!(stdout.contains("commit: false"), "{stdout}");
    assert!(stdout.contains("next write: false"), "{stdout}");
    assert_eq!(files(&dir), Vec::<String>::new());
}

#[test]
fn outputs_are_all_or_nothing() {
    let dir = tempdir("all-or-nothing");
    let (a, b) = (dir.join("a.txt"), dir.join("b.txt"));
    std::fs::write(&a, "old a").unwrap();
    std::fs::write(&b, "old b").unwrap();
    {
        let mut outputs = io::Outputs::new();
        outputs.text(&a, "new a").unwrap();
        let failed = outputs.write(&b, |_| {
            Err(illum::Error::Io {
                path: "b.txt".into(),
                source: std::io::Error::other("disk on fire"),
            })
        });
        assert!(failed.is_err());
        // Dropped without a commit.
    }
    assert_eq!(std::fs::read_to_string(&a).unwrap(), "old a");
    assert_eq!(std::fs::read_to_string(&b).unwrap(), "old b");
    assert_eq!(files(&dir), vec!["a.txt", "b.txt"]);
    let mut outputs = io::Outputs::new();
    outputs.text(&a, "new a").unwrap();
    outputs.text(&b, "new b").unwrap();
    assert_eq!(std::fs::read_to_string(&a).unwrap(), "old a");
    outputs.commit().unwrap();
    assert_eq!(std::fs::read_to_string(&a).unwrap(), "new a");
    assert_eq!(std::fs::read_to_string(&b).unwrap(), "new b");
    assert_eq!(files(&dir), vec!["a.txt", "b.txt"]);
}

// ---- The command line on failure ----

fn illum() -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_illum"));
    c.env("ILLUM_VALIDATION", "1");
    c
}

fn stderr(o: &std::process::Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

/// A 16×16 G-buffer and scene from `illum demo`, and a G-buffer without `Normal.Z`.
struct Inputs {
    dir: PathBuf,
    gbuffer: PathBuf,
    scene: PathBuf,
    no_normal_z: PathBuf,
}

fn inputs(name: &str) -> Inputs {
    use exr::prelude::*;
    let dir = tempdir(name);
    let (gbuffer, scene) = (dir.join("g.exr"), dir.join("s.json"));
    let o = illum()
        .args(["demo", "--size", "16x16", "--backend", "cpu", "--out"])
        .arg(dir.join("demo.png"))
        .arg("--write-gbuffer")
        .arg(&gbuffer)
        .arg("--write-scene")
        .arg(&scene)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    let no_normal_z = dir.join("no-normal-z.exr");
    let mut list: SmallVec<[AnyChannel<FlatSamples>; 4]> = SmallVec::new();
    for c in ["X", "Y"] {
        list.push(AnyChannel::new(
            format!("Normal.{c}").as_str(),
            FlatSamples::F32(vec![0.5; 4]),
        ));
    }
    Image::from_channels((2, 2), AnyChannels::sort(list))
        .write()
        .to_file(&no_normal_z)
        .unwrap();
    Inputs {
        dir,
        gbuffer,
        scene,
        no_normal_z,
    }
}

/// Exit 2 with one line on stderr, ended by no signal.
fn assert_clean_error(o: &std::process::Output, what: &str) {
    use std::os::unix::process::ExitStatusExt;
    let err = stderr(o);
    assert_eq!(o.status.signal(), None, "{what}: killed by a signal: {err}");
    assert_eq!(o.status.code(), Some(2), "{what}: {err}");
    assert_eq!(err.trim().lines().count(), 1, "{what}: not one line: {err}");
}

/// Busy threads on every core until dropped: the failing-run crash showed only when
/// illum ran at low priority beside busy processes.
struct Load(
    std::sync::Arc<std::sync::atomic::AtomicBool>,
    Vec<std::thread::JoinHandle<()>>,
);

impl Load {
    fn start() -> Load {
        let stop = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
        let n = std::thread::available_parallelism().map_or(2, |n| n.get());
        let threads = (0..n)
            .map(|_| {
                let stop = stop.clone();
                std::thread::spawn(move || {
                    let mut x = 1u64;
                    while !stop.load(std::sync::atomic::Ordering::Relaxed) {
                        for _ in 0..10_000 {
                            x = x.wrapping_mul(6364136223846793005).wrapping_add(1);
                        }
                        std::hint::black_box(x);
                    }
                })
            })
            .collect();
        Load(stop, threads)
    }
}

impl Drop for Load {
    fn drop(&mut self) {
        self.0.store(true, std::sync::atomic::Ordering::Relaxed);
        for t in self.1.drain(..) {
            let _ = t.join();
        }
    }
}

/// A GPU `shade` that fails on its input while the device is still being opened on
/// the other thread, many times in a row at low priority under load: every run must
/// end with exit 2 and one line, never a signal. Before the device thread was joined
/// on every path, runs died in `exit()` (SIGSEGV, SIGABRT): 3 of 300 under this very
/// load (nice 5 beside a busy thread per core), so 300 runs catch it with about 95 %
/// probability. The default of 300 is the issue's; `ILLUM_CRASH_RUNS` changes it.
#[test]
fn a_failing_gpu_run_never_crashes_at_exit() {
    let f = inputs("crash");
    let runs: usize = std::env::var("ILLUM_CRASH_RUNS")
        .ok()
        .and_then(|n| n.parse().ok())
        .unwrap_or(300);
    let _load = Load::start();
    for k in 0..runs {
        let o = Command::new("nice")
            .args(["-n", "5", env!("CARGO_BIN_EXE_illum"), "shade", "--gbuffer"])
            .arg(&f.no_normal_z)
            .arg("--scene")
            .arg(&f.scene)
            .arg("--out")
            .arg(f.dir.join("out.png"))
            .env("ILLUM_VALIDATION", "1")
            .output()
            .unwrap();
        assert_clean_error(&o, &format!("run {k}"));
        assert!(stderr(&o).contains("Normal.Z"), "{}", stderr(&o));
    }
}

#[test]
fn an_unwritable_stdout_is_exit_2_and_leaves_the_outputs_alone() {
    let f = inputs("stdout");
    let out = f.dir.join("out.png");
    std::fs::write(&out, "old").unwrap();
    for backend in ["cpu", "gpu"] {
        let o = illum()
            .args(["shade", "--backend", backend, "--gbuffer"])
            .arg(&f.gbuffer)
            .arg("--scene")
            .arg(&f.scene)
            .arg("--out")
            .arg(&out)
            .stdout(std::fs::File::create("/dev/full").unwrap())
            .output()
            .unwrap();
        assert_clean_error(&o, "shade > /dev/full");
        assert!(stderr(&o).contains("standard output"), "{}", stderr(&o));
        assert_eq!(std::fs::read_to_string(&out).unwrap(), "old");
    }
    for args in [
        &["devices"][..],
        &["demo", "--size", "8x8", "--backend", "cpu"][..],
    ] {
        let o = illum()
            .args(args)
            .current_dir(&f.dir)
            .stdout(std::fs::File::create("/dev/full").unwrap())
            .output()
            .unwrap();
        assert_clean_error(&o, &format!("{args:?} > /dev/full"));
    }
    // A closed pipe: the reader has gone before illum writes.
    let mut child = illum()
        .args(["shade", "--backend", "cpu", "--gbuffer"])
        .arg(&f.gbuffer)
        .arg("--scene")
        .arg(&f.scene)
        .arg("--out")
        .arg(&out)
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    drop(child.stdout.take());
    let o = child.wait_with_output().unwrap();
    assert_clean_error(&o, "shade | (closed)");
    assert_eq!(std::fs::read_to_string(&out).unwrap(), "old");
    assert!(temporaries(&f.dir).is_empty(), "{:?}", files(&f.dir));
}

/// A run that fails touches none of the files it would have written.
#[test]
fn a_failing_run_replaces_none_of_its_outputs() {
    let f = inputs("side-outputs");
    let old = |name: &str| {
        let p = f.dir.join(name);
        std::fs::write(&p, "old").unwrap();
        p
    };
    let (mask, image, stats) = (old("mask.png"), old("image.png"), old("stats.json"));
    let shade = |extra: &[&std::ffi::OsStr]| {
        cpu_shade(&f.gbuffer, &f.scene)
            .args(extra)
            .output()
            .unwrap()
    };
    let unsupported = f.dir.join("image.tiff");
    let o = shade(&[
        "--out".as_ref(),
        unsupported.as_os_str(),
        "--mask".as_ref(),
        mask.as_os_str(),
    ]);
    assert_clean_error(&o, "unsupported --out");
    let no_dir = f.dir.join("no-such-dir").join("stats.json");
    let o = shade(&[
        "--out".as_ref(),
        image.as_os_str(),
        "--mask".as_ref(),
        mask.as_os_str(),
        "--stats".as_ref(),
        no_dir.as_os_str(),
    ]);
    assert_clean_error(&o, "unwritable --stats");
    for p in [&mask, &image, &stats] {
        assert_eq!(
            std::fs::read_to_string(p).unwrap(),
            "old",
            "{}",
            p.display()
        );
    }

    // conform --report: one report file's name is taken by a folder.
    let report = f.dir.join("report");
    std::fs::create_dir_all(report.join("mask.png")).unwrap();
    std::fs::write(report.join("summary.txt"), "old").unwrap();
    let o = illum()
        .args(["conform", "--gbuffer"])
        .arg(&f.gbuffer)
        .arg("--scene")
        .arg(&f.scene)
        .arg("--report")
        .arg(&report)
        .output()
        .unwrap();
    assert_clean_error(&o, "conform --report");
    assert_eq!(files(&report), vec!["mask.png", "summary.txt"]);
    assert_eq!(
        std::fs::read_to_string(report.join("summary.txt")).unwrap(),
        "old"
    );

    // demo: the scene cannot be written; the image stays.
    let o = illum()
        .args(["demo", "--size", "8x8", "--backend", "cpu", "--out"])
        .arg(&image)
        .arg("--write-scene")
        .arg(&no_dir)
        .output()
        .unwrap();
    assert_clean_error(&o, "demo --write-scene");
    assert_eq!(std::fs::read_to_string(&image).unwrap(), "old");
    assert!(temporaries(&f.dir).is_empty(), "{:?}", files(&f.dir));
    assert!(temporaries(&report).is_empty(), "{:?}", files(&report));
}

// ---- Hostile headers ----

/// Tests that time or measure memory run one at a time, never beside the load test.
static SERIAL: std::sync::Mutex<()> = std::sync::Mutex::new(());

fn serial() -> std::sync::MutexGuard<'static, ()> {
    SERIAL.lock().unwrap_or_else(|p| p.into_inner())
}

/// A hand-made EXR header: `channels` (name, pixel type), a data window, a
/// compression; then `tail` bytes standing in for the offset table and chunks.
struct Header {
    channels: Vec<(String, i32)>,
    window: [i32; 4],
    compression: u8,
    version: u32,
    tiles: Option<(u32, u32)>,
    extra: Vec<(String, String, Vec<u8>)>,
    /// A second part's header follows (multi-part files).
    second_part: bool,
    tail: usize,
}

impl Header {
    fn new(width: i64, height: i64) -> Header {
        Header {
            channels: ["X", "Y", "Z"]
                .iter()
                .map(|c| (format!("Normal.{c}"), 1))
                .collect(),
            window: [0, 0, (width - 1) as i32, (height - 1) as i32],
            compression: 3,
            version: 2,
            tiles: None,
            extra: Vec::new(),
            second_part: false,
            tail: 512,
        }
    }

    fn bytes(&self) -> Vec<u8> {
        let mut b = Vec::new();
        b.extend_from_slice(&20000630u32.to_le_bytes());
        b.extend_from_slice(&self.version.to_le_bytes());
        let mut attr = |name: &str, kind: &str, value: &[u8]| {
            b.extend_from_slice(name.as_bytes());
            b.push(0);
            b.extend_from_slice(kind.as_bytes());
            b.push(0);
            b.extend_from_slice(&(value.len() as u32).to_le_bytes());
            b.extend_from_slice(value);
        };
        let mut chlist = Vec::new();
        for (name, kind) in &self.channels {
            chlist.extend_from_slice(name.as_bytes());
            chlist.push(0);
            chlist.extend_from_slice(&kind.to_le_bytes());
            chlist.extend_from_slice(&[0, 0, 0, 0]);
            chlist.extend_from_slice(&1i32.to_le_bytes());
            chlist.extend_from_slice(&1i32.to_le_bytes());
        }
        chlist.push(0);
        attr("channels", "chlist", &chlist);
        attr("compression", "compression", &[self.compression]);
        let window: Vec<u8> = self.window.iter().flat_map(|v| v.to_le_bytes()).collect();
        attr("dataWindow", "box2i", &window);
        attr("displayWindow", "box2i", &window);
        attr("lineOrder", "lineOrder", &[0]);
        attr("pixelAspectRatio", "float", &1f32.to_le_bytes());
        attr("screenWindowCenter", "v2f", &[0; 8]);
        attr("screenWindowWidth", "float", &1f32.to_le_bytes());
        if let Some((x, y)) = self.tiles {
            let mut t = x.to_le_bytes().to_vec();
            t.extend_from_slice(&y.to_le_bytes());
            t.push(0);
            attr("tiles", "tiledesc", &t);
        }
        for (name, kind, value) in &self.extra {
            attr(name, kind, value);
        }
        b.push(0);
        if self.second_part {
            b.extend_from_slice(b"channels\0");
        }
        b.resize(b.len() + self.tail, 0);
        b
    }
}

/// `illum shade --backend cpu` of `gbuffer` with `scene`, to be given its outputs.
fn cpu_shade(gbuffer: &Path, scene: &Path) -> Command {
    let mut c = illum();
    c.args(["shade", "--backend", "cpu", "--gbuffer"])
        .arg(gbuffer)
        .arg("--scene")
        .arg(scene);
    c
}

/// Runs `illum shade` on `gbuffer` and measures it (see [`measured`]).
fn measured_shade(gbuffer: &Path, scene: &Path, out: &Path) -> (std::process::Output, f64, u64) {
    measured(cpu_shade(gbuffer, scene).arg("--out").arg(out))
}

/// Runs `c` and measures it: (output, wall seconds, peak RSS in bytes).
///
/// Through a trampoline, this test binary started afresh, which runs `c` and reports
/// its `wait4` figures: Linux carries a process's resident high-water mark across
/// `exec`, so a child forked straight from this process (which holds lavapipe and
/// every other test's memory, 200 MiB and more) would report at least this
/// process's size. The trampoline is a few MiB.
fn measured(c: &mut Command) -> (std::process::Output, f64, u64) {
    use std::os::unix::process::ExitStatusExt;
    static RUN: std::sync::atomic::AtomicUsize = std::sync::atomic::AtomicUsize::new(0);
    let n = RUN.fetch_add(1, std::sync::atomic::Ordering::SeqCst);
    let dir = tempdir(&format!("measured-{n}"));
    let spec = serde_json::json!({
        "program": c.get_program().to_string_lossy(),
        "args": c.get_args().map(|a| a.to_string_lossy().into_owned()).collect::<Vec<_>>(),
        "env": c.get_envs().map(|(k, v)| (k.to_string_lossy().into_owned(),
            v.map(|v| v.to_string_lossy().into_owned()))).collect::<Vec<_>>(),
        "dir": c.get_current_dir().map(|d| d.to_string_lossy().into_owned()),
        "out": dir.to_string_lossy(),
    });
    std::fs::write(dir.join("spec.json"), spec.to_string()).unwrap();
    let o = child(
        "measure_through_a_trampoline",
        &dir.join("spec.json").to_string_lossy(),
    )
    .stdout(std::process::Stdio::null())
    .output()
    .unwrap();
    assert!(o.status.success(), "the trampoline failed: {}", stderr(&o));
    let report = std::fs::read_to_string(dir.join("report")).unwrap();
    let [status, seconds, rss]: [&str; 3] = report
        .split_whitespace()
        .collect::<Vec<_>>()
        .try_into()
        .unwrap();
    let output = std::process::Output {
        status: std::process::ExitStatus::from_raw(status.parse().unwrap()),
        stdout: std::fs::read(dir.join("stdout")).unwrap(),
        stderr: std::fs::read(dir.join("stderr")).unwrap(),
    };
    let measured = (output, seconds.parse().unwrap(), rss.parse().unwrap());
    let _ = std::fs::remove_dir_all(&dir);
    measured
}

/// The trampoline side of [`measured`]: runs the command its spec names, with its
/// output in files, and writes the raw wait status, wall seconds and peak RSS.
#[test]
#[allow(
    clippy::zombie_processes,
    reason = "reaped by wait4, which also reports its resource use"
)]
fn measure_through_a_trampoline() {
    let Some(spec) = child_arg() else { return };
    let spec: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(spec).unwrap()).unwrap();
    let text = |v: &serde_json::Value| v.as_str().unwrap().to_string();
    let out = PathBuf::from(text(&spec["out"]));
    let mut c = Command::new(text(&spec["program"]));
    c.args(spec["args"].as_array().unwrap().iter().map(text));
    for kv in spec["env"].as_array().unwrap() {
        match kv[1].as_str() {
            Some(v) => c.env(text(&kv[0]), v),
            None => c.env_remove(text(&kv[0])),
        };
    }
    if let Some(d) = spec["dir"].as_str() {
        c.current_dir(d);
    }
    c.env_remove("ILLUM_REL_CHILD")
        .stdin(std::process::Stdio::null())
        .stdout(std::fs::File::create(out.join("stdout")).unwrap())
        .stderr(std::fs::File::create(out.join("stderr")).unwrap());
    let start = std::time::Instant::now();
    let child = c.spawn().unwrap();
    let mut status = 0;
    // SAFETY: plain wait4 on our own child, with valid out-pointers.
    let mut usage: libc::rusage = unsafe { std::mem::zeroed() };
    let pid = unsafe { libc::wait4(child.id() as i32, &mut status, 0, &mut usage) };
    assert_eq!(pid, child.id() as i32);
    let seconds = start.elapsed().as_secs_f64();
    let rss = usage.ru_maxrss as u64 * 1024;
    std::fs::write(out.join("report"), format!("{status} {seconds} {rss}")).unwrap();
}

/// The bad-header catalogue: each a tiny file whose header claims what it cannot
/// hold. Every one must fail with exit 2 and one line naming the file, in under a
/// second, under 256 MiB resident.
fn hostile_headers() -> Vec<(&'static str, Header, &'static str)> {
    let side = |w: i64, h: i64| Header::new(w, h);
    let one_channel = |w: i64, h: i64| {
        let mut h = Header::new(w, h);
        h.channels.truncate(1);
        h
    };
    let with = |mut h: Header, f: &dyn Fn(&mut Header)| {
        f(&mut h);
        h
    };
    let max = (1i64 << 30) - 2; // the largest side OpenEXR's coordinates allow
    vec![
        ("46341 squared (the issue's)", side(46341, 46341), "budget"),
        (
            "100000 squared (the issue's)",
            side(100_000, 100_000),
            "budget",
        ),
        ("2^30-2 wide, 1 high", one_channel(max, 1), "at least"),
        ("1 wide, 2^30-2 high", one_channel(1, max), "at least"),
        ("2^30-2 squared", side(max, max), "budget"),
        (
            "2^31 wide",
            with(side(1, 1), &|h| h.window = [0, 0, i32::MAX, 0]),
            "limit",
        ),
        (
            "2^31 high",
            with(side(1, 1), &|h| h.window = [0, 0, 0, i32::MAX]),
            "limit",
        ),
        (
            "2^31 squared",
            with(side(1, 1), &|h| {
                h.window = [i32::MIN, i32::MIN, i32::MAX, i32::MAX]
            }),
            "limit",
        ),
        (
            "inverted x, half channels",
            with(side(1, 1), &|h| h.window = [1000, 0, -1000, 10]),
            "inverted",
        ),
        (
            "inverted y, half channels",
            with(side(1, 1), &|h| h.window = [0, 70000, 10, 0]),
            "inverted",
        ),
        (
            "inverted, extreme",
            with(side(1, 1), &|h| {
                h.window = [i32::MAX, i32::MAX, i32::MIN, i32::MIN]
            }),
            "inverted",
        ),
        (
            "8K uncompressed in 1 KiB",
            with(side(7680, 4320), &|h| h.compression = 0),
            "at least",
        ),
        (
            "8K RLE in 1 KiB",
            with(side(7680, 4320), &|h| h.compression = 1),
            "at least",
        ),
        (
            "8K PIZ in 1 KiB",
            with(side(7680, 4320), &|h| h.compression = 4),
            "at least",
        ),
        (
            "8K DWAB in 1 KiB",
            with(side(7680, 4320), &|h| h.compression = 9),
            "at least",
        ),
        (
            "8K of 1000 float channels",
            with(side(7680, 4320), &|h| {
                h.channels = (0..1000).map(|k| (format!("C{k}.X"), 2)).collect();
            }),
            "budget",
        ),
        (
            "tiled 65536 squared in 1-pixel tiles",
            with(side(65536, 65536), &|h| {
                h.version = 2 | 0x200;
                h.tiles = Some((1, 1));
            }),
            "budget",
        ),
        (
            "tiled 4096 squared in 1-pixel tiles",
            with(side(4096, 4096), &|h| {
                h.version = 2 | 0x200;
                h.tiles = Some((1, 1));
            }),
            "at least",
        ),
        (
            "tiles of 0 pixels",
            with(side(64, 64), &|h| {
                h.version = 2 | 0x200;
                h.tiles = Some((0, 0));
            }),
            "tiles",
        ),
        (
            "chunkCount 2^31",
            with(side(16, 16), &|h| {
                h.extra.push((
                    "chunkCount".into(),
                    "int".into(),
                    i32::MAX.to_le_bytes().to_vec(),
                ));
            }),
            "at least",
        ),
        (
            "an attribute claiming 2 GiB",
            with(side(16, 16), &|h| {
                h.extra
                    .push(("comments".into(), "string".into(), Vec::new()));
                h.tail = 0;
            }),
            "header",
        ),
        (
            "unknown compression",
            with(side(16, 16), &|h| h.compression = 200),
            "compression",
        ),
        (
            "unknown pixel type",
            with(side(16, 16), &|h| h.channels[0].1 = 7),
            "pixel type",
        ),
        (
            "deep data",
            with(side(16, 16), &|h| h.version = 2 | 0x800),
            "deep",
        ),
        (
            "two parts",
            with(side(16, 16), &|h| {
                h.version = 2 | 0x1000;
                h.second_part = true;
            }),
            "several parts",
        ),
        (
            "no header end",
            with(side(16, 16), &|h| h.tail = 0),
            "header",
        ),
        (
            // Found by the fuzzer: the check read the second window, the decoder the
            // first, and allocated 8 GiB.
            "a huge data window, then a small second one",
            with(side(65536, 65536), &|h| {
                let small: Vec<u8> = [0i32, 0, 1, 1]
                    .iter()
                    .flat_map(|v| v.to_le_bytes())
                    .collect();
                h.extra.push(("dataWindow".into(), "box2i".into(), small));
            }),
            "twice",
        ),
        (
            // Found by the fuzzer: the decoder allocates whole tiles.
            "a 4x3 image in 2^24 x 64 tiles",
            with(side(4, 3), &|h| {
                h.version = 2 | 0x200;
                h.tiles = Some((1 << 24, 64));
            }),
            "budget",
        ),
        (
            "a chunkCount of another type",
            with(side(16, 16), &|h| {
                h.extra.push((
                    "chunkCount".into(),
                    "float".into(),
                    1f32.to_le_bytes().to_vec(),
                ));
            }),
            "type",
        ),
    ]
}

#[test]
fn hostile_headers_fail_fast_in_little_memory() {
    let _serial = serial();
    let f = inputs("hostile");
    for (k, (what, header, needle)) in hostile_headers().into_iter().enumerate() {
        let path = f.dir.join(format!("hostile-{k}.exr"));
        let mut bytes = header.bytes();
        if what == "an attribute claiming 2 GiB" {
            // The size field of the last attribute: claim 2^31 - 1 bytes.
            let at = bytes.len() - 5;
            bytes[at..at + 4].copy_from_slice(&i32::MAX.to_le_bytes());
        }
        if what == "no header end" {
            bytes.pop();
        }
        std::fs::write(&path, &bytes).unwrap();
        let out = f.dir.join("out.exr");
        let (o, seconds, rss) = measured_shade(&path, &f.scene, &out);
        let err = stderr(&o);
        assert_clean_error(&o, what);
        assert!(err.contains(&format!("hostile-{k}.exr")), "{what}: {err}");
        assert!(err.contains(needle), "{what}: `{needle}` not in {err}");
        assert!(seconds < 1.0, "{what}: {seconds:.2} s");
        assert!(rss < 256 << 20, "{what}: {} MiB resident", rss >> 20);
        assert!(!out.exists());
        // The library refuses it the same way, in-process.
        let t = std::time::Instant::now();
        assert!(io::exr::read_gbuffer(&path, None).is_err(), "{what}");
        assert!(t.elapsed().as_secs_f64() < 1.0, "{what}");
    }
}

#[test]
fn the_budget_names_the_claimed_size_and_can_be_changed() {
    let f = inputs("budget");
    let small = io::exr::ReadOptions { max_bytes: 1000 };
    let e = io::exr::read_gbuffer_with(&f.gbuffer, None, &small)
        .unwrap_err()
        .to_string();
    // 16×16 pixels, 9 float channels, written as one 64×64 tile, which the decoder
    // holds whole: 64·64·9·4 bytes.
    assert!(
        e.contains("in 64x64 tiles claims 147456 bytes") && e.contains("budget of 1000 bytes"),
        "{e}"
    );
    assert!(io::exr::read_gbuffer_with(
        &f.gbuffer,
        None,
        &io::exr::ReadOptions { max_bytes: 147456 }
    )
    .is_ok());
    let o = illum()
        .args([
            "shade",
            "--backend",
            "cpu",
            "--max-gbuffer-mib",
            "0",
            "--gbuffer",
        ])
        .arg(&f.gbuffer)
        .arg("--scene")
        .arg(&f.scene)
        .arg("--out")
        .arg(f.dir.join("o.exr"))
        .output()
        .unwrap();
    assert_clean_error(&o, "--max-gbuffer-mib 0");
    assert!(stderr(&o).contains("budget"), "{}", stderr(&o));
}

#[test]
fn oversized_and_endless_json_is_refused_before_reading() {
    let f = inputs("json-cap");
    let big = f.dir.join("big.json");
    let file = std::fs::File::create(&big).unwrap();
    file.set_len(io::JSON_CAP + 1).unwrap(); // sparse: no disk used
    let big_scene = f.dir.join("big-scene.json");
    let file = std::fs::File::create(&big_scene).unwrap();
    file.set_len(io::SCENE_JSON_CAP + 1).unwrap();
    for (args, needle) in [
        (vec!["--scene".as_ref(), big_scene.as_os_str()], "cap"),
        (vec!["--scene".as_ref(), "/dev/zero".as_ref()], "cap"),
        (
            vec![
                "--scene".as_ref(),
                f.scene.as_os_str(),
                "--lights".as_ref(),
                big.as_os_str(),
            ],
            "cap",
        ),
        (
            vec![
                "--scene".as_ref(),
                f.scene.as_os_str(),
                "--lights".as_ref(),
                "/dev/zero".as_ref(),
            ],
            "cap",
        ),
    ] {
        let o = illum()
            .args(["shade", "--backend", "cpu", "--gbuffer"])
            .arg(&f.gbuffer)
            .args(&args)
            .arg("--out")
            .arg(f.dir.join("o.exr"))
            .output()
            .unwrap();
        assert_clean_error(&o, &format!("{args:?}"));
        assert!(stderr(&o).contains(needle), "{args:?}: {}", stderr(&o));
    }
    // A .glb whose JSON chunk claims more than the file holds.
    let glb = f.dir.join("lights.glb");
    let mut b = b"glTF".to_vec();
    b.extend_from_slice(&2u32.to_le_bytes());
    b.extend_from_slice(&100u32.to_le_bytes());
    b.extend_from_slice(&(u32::MAX - 7).to_le_bytes());
    b.extend_from_slice(&0x4E4F_534Au32.to_le_bytes());
    b.extend_from_slice(b"{}");
    std::fs::write(&glb, &b).unwrap();
    let e = io::gltf::read_lights(&glb).unwrap_err().to_string();
    assert!(e.contains("cap"), "{e}");
}

// ---- Overflow at f32's limits ----

const MAX: f32 = f32::MAX;

/// Five pixels: lit head-on, lit at a grazing angle, lit from behind, at the light's
/// reflection, and background. Every channel holds `albedo`.
fn limit_gbuffer(albedo: f32) -> GBuffer {
    let normals = vec![
        [0.0, 0.0, 1.0],
        [0.0, 1.0, 0.001],
        [0.0, 0.0, -1.0],
        [0.0, 0.6, 0.8],
        [0.0, 0.0, 0.0],
    ];
    let positions = vec![[0.0, 0.0, 0.0]; 5];
    GBuffer::new(5, 1, normals, Some(positions), Some(vec![[albedo; 3]; 5])).unwrap()
}

/// Each case: a scene (JSON) and a G-buffer at f32's limits, all finite and accepted.
fn limit_cases() -> Vec<(&'static str, String, GBuffer)> {
    let m = MAX as f64;
    let scene = |material: &str, lights: &str, extra: &str| {
        format!(r#"{{"eye": [0, 0, 5], "material": {material}, "lights": [{lights}]{extra}}}"#)
    };
    let behind = r#"{"type": "directional", "direction": [0, 0, -1]}"#;
    let point = r#"{"type": "point", "position": [0, 3, 4]}"#;
    let layers = |value: f32, shininess: f32| {
        limit_gbuffer(1.0)
            .with_materials(MaterialLayers {
                kd: Some(vec![[value; 3]; 5]),
                ks: Some(vec![[value; 3]; 5]),
                shininess: Some(vec![shininess; 5]),
                ..Default::default()
            })
            .unwrap()
    };
    vec![
        (
            "kd and albedo at f32's limit, a light from behind (the issue's)",
            scene(&format!(r#"{{"kd": {m}, "ks": 0}}"#), behind, ""),
            limit_gbuffer(MAX),
        ),
        (
            "a light colour channel of 1e30 and a ks channel of 1e30 (the issue's)",
            scene(
                r#"{"kd": 1, "ks": [1, 1e30, 1], "shininess": 8}"#,
                r#"{"type": "point", "position": [0, 3, 4], "color": [1e30, 1, 1]}"#,
                r#", "specular_model": "phong""#,
            ),
            limit_gbuffer(1.0),
        ),
        (
            "Kd/Ks layers near f32's limit, shininess 1e30 (the issue's)",
            scene(r#"{"kd": 1, "ks": 1}"#, &format!("{point}, {behind}"), ""),
            layers(3.0e38, 1e30),
        ),
        (
            "Kd/Ks layers at f32's limit, shininess 0",
            scene(
                r#"{"kd": 1, "ks": 1}"#,
                point,
                r#", "specular_model": "blinn""#,
            ),
            layers(MAX, 0.0),
        ),
        (
            "ambient and K_amb at f32's limit, albedo tiny: a finite product",
            scene(
                &format!(r#"{{"kd": {m}, "ks": 0}}"#),
                behind,
                &format!(r#", "ambient": {m}"#),
            ),
            limit_gbuffer(1e-38),
        ),
        (
            "emission -MAX against a diffuse term of +MAX: a finite sum",
            scene(
                &format!(r#"{{"kd": {m}, "ks": 0, "emission": -{m}}}"#),
                r#"{"type": "directional", "direction": [0, 0, -1]}, {"type": "directional", "direction": [0, -0.6, -0.8]}"#,
                "",
            ),
            limit_gbuffer(1.0),
        ),
        (
            "sixty-four lights at f32's limit: the sum overflows, +Inf",
            scene(
                r#"{"kd": 1, "ks": 1, "shininess": 1}"#,
                &vec![
                    format!(r#"{{"type": "point", "position": [0, 3, 4], "intensity": {m}}}"#);
                    64
                ]
                .join(", "),
                "",
            ),
            limit_gbuffer(1.0),
        ),
        (
            "intensity at f32's limit, kd tiny: finite",
            scene(
                r#"{"kd": 1e-38, "ks": 1e-38, "shininess": 1e30}"#,
                &format!(
                    r#"{{"type": "point", "position": [0, 3, 4], "intensity": {m}}}, {behind}"#
                ),
                "",
            ),
            limit_gbuffer(1.0),
        ),
        (
            "OpenGL attenuation with a subnormal constant, a spot, a colour channel of 0",
            scene(
                r#"{"kd": 1, "ks": 1, "shininess": 8}"#,
                r#"{"type": "point", "position": [0, 3, 4], "color": [1, 0, 1], "attenuation": {"constant": 1e-320, "linear": 0, "quadratic": 0}, "spot": {"direction": [0, -0.6, -0.8], "cutoff_deg": 10, "exponent": 2}}"#,
                "",
            ),
            limit_gbuffer(1.0),
        ),
        (
            "ks 0 against specular light at f32's limit",
            scene(
                r#"{"kd": 0, "ks": 0, "shininess": 1e30}"#,
                &format!(r#"{{"type": "point", "position": [0, 3, 4], "intensity": {m}}}"#),
                "",
            ),
            limit_gbuffer(MAX),
        ),
        (
            "a spot and glTF attenuation near the light, everything at 1e30: +Inf",
            scene(
                r#"{"kd": 1e30, "ks": 1e30, "shininess": 8}"#,
                r#"{"type": "point", "position": [0, 0, 1e-3], "intensity": 1e30, "spot": {"direction": [0, 0, -1], "cutoff_deg": 90, "exponent": 2}, "attenuation": {"model": "gltf"}}"#,
                "",
            ),
            limit_gbuffer(1e30),
        ),
    ]
}

/// No NaN from finite accepted inputs on any backend, and every channel in the class
/// of the reference rounded to f32 (finite within the bound, or +-Inf).
#[test]
fn f32_limits_give_no_nan_and_the_reference_s_class_on_every_backend() {
    let gpu = common::gpu();
    for (what, json, g) in limit_cases() {
        let scene = Scene::from_json(&json, what).unwrap_or_else(|e| panic!("{what}: {e}"));
        let reference = cpu::reference::shade(&scene, &g);
        assert!(
            reference.value.iter().flatten().all(|v| !v.is_nan()),
            "{what}: the reference made NaN"
        );
        for full in [false, true] {
            let plan = Plan::for_gbuffer(&scene, &g, PlanOptions::new().full(full)).unwrap();
            for backend in common::backends(&gpu) {
                let image = backend.shade(&scene, &g, &plan).unwrap().image;
                let backend = backend.kind();
                assert!(
                    image.pixels.iter().flatten().all(|c| !c.is_nan()),
                    "{what}, {backend:?}, full {full}: NaN in {:?}",
                    image.pixels
                );
                let c = compare::compare(&image, &reference);
                assert!(
                    c.within_tolerance(),
                    "{what}, {backend:?}, full {full}: {} class mismatches, {} over; got {:?}, \
                     reference {:?} ± {:?}",
                    c.class_mismatches,
                    c.channels_over_bound,
                    image.pixels,
                    reference.value,
                    reference.bound
                );
            }
        }
    }
}

/// The promise checks what it says: an infinity where the reference is finite, or a
/// finite value where the reference overflows, is a mismatch.
#[test]
fn the_overflow_classes_are_told_apart() {
    use illum::tolerance::{within, F32_OVERFLOW};
    assert!(within(f32::INFINITY, 1e60, 1.0));
    assert!(!within(MAX, 1e60, 1.0));
    assert!(!within(f32::INFINITY, 1e30, 1e24));
    assert!(!within(f32::NEG_INFINITY, 1e60, 1.0));
    assert!(within(f32::INFINITY, F32_OVERFLOW, 1e30));
    assert!(within(MAX, MAX as f64, 1e30));
    assert!(!within(f32::NAN, 0.0, 1.0));
    assert_eq!(MAX as f64 + 2f64.powi(103), F32_OVERFLOW);
    assert_eq!((F32_OVERFLOW * (1.0 - 1e-16)) as f32, MAX);
    assert_eq!(F32_OVERFLOW as f32, f32::INFINITY);
}
