//! Reliability: atomic outputs and their temporary files, bounded reads of hostile
//! headers, overflow at f32's limits, and the command line's behaviour on failure.
//! `docs/reliability.md` lists which test holds which promise.

use std::path::{Path, PathBuf};
use std::process::Command;

use illum::io;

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
            .args([
                "-n",
                "19",
                env!("CARGO_BIN_EXE_illum"),
                "shade",
                "--gbuffer",
            ])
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
        illum()
            .args(["shade", "--backend", "cpu", "--gbuffer"])
            .arg(&f.gbuffer)
            .arg("--scene")
            .arg(&f.scene)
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
