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
