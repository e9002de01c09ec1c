//! `illum batch` as a render-farm worker: frame sequences, shards, resume, the exit
//! codes a scheduler acts on, machine-readable progress, and SIGTERM. The real
//! scheduler runs in `tools/run farm-test`; these run the same binary directly.

use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};
use std::time::{Duration, Instant};

use serde_json::Value;

const ASSIGNMENT_VARS: [&str; 3] = [
    "CUDA_VISIBLE_DEVICES",
    "ROCR_VISIBLE_DEVICES",
    "SLURM_JOB_GPUS",
];
const TASK_VARS: [&str; 3] = [
    "ILLUM_TASK_INDEX",
    "SLURM_ARRAY_TASK_ID",
    "JOB_COMPLETION_INDEX",
];

/// `illum` with validation required and none of the scheduler variables of the
/// environment the tests themselves run in.
fn command(args: &[&str]) -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_illum"));
    c.args(args).env("ILLUM_VALIDATION", "1");
    for v in ASSIGNMENT_VARS
        .iter()
        .chain(&TASK_VARS)
        .chain(&["ILLUM_DEVICE"])
    {
        c.env_remove(v);
    }
    c
}

fn illum(args: &[&str]) -> Output {
    command(args).output().expect("run illum")
}

fn illum_env(args: &[&str], env: &[(&str, &str)]) -> Output {
    let mut c = command(args);
    for (k, v) in env {
        c.env(k, v);
    }
    c.output().expect("run illum")
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

/// A folder with a scene and G-buffers `f.NNNN.exr` (four-digit padding, printf
/// style for negative frames) for `frames`, each a different size so that outputs
/// differ from frame to frame.
struct Shot {
    dir: PathBuf,
    scene: PathBuf,
}

impl Shot {
    fn new(name: &str, frames: impl IntoIterator<Item = i64>) -> Shot {
        let dir = std::env::temp_dir().join(format!("illum-farm-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(dir.join("in")).unwrap();
        let (scene, _) = illum::demo::default_scene(8, 8);
        let scene_path = dir.join("scene.json");
        std::fs::write(&scene_path, serde_json::to_string(&scene).unwrap()).unwrap();
        let shot = Shot {
            dir,
            scene: scene_path,
        };
        for f in frames {
            let (_, g) = illum::demo::default_scene(16 + (f.rem_euclid(7)) as u32, 9);
            illum::io::exr::write_gbuffer(&shot.input(f), &g, "ViewLayer", false).unwrap();
        }
        shot
    }

    fn input(&self, f: i64) -> PathBuf {
        self.dir.join(format!("in/f.{f:04}.exr"))
    }

    fn pattern(&self) -> String {
        format!("{}/in/f.####.exr", self.dir.display())
    }

    fn out(&self, sub: &str, f: i64) -> PathBuf {
        self.dir.join(format!("{sub}/o.{f:04}.exr"))
    }

    /// `batch --scene S --input PATTERN --frames SPEC --output DIR/o.####.exr`, then `extra`.
    fn batch(&self, frames: &str, sub: &str, extra: &[&str]) -> Output {
        self.batch_env(frames, sub, extra, &[])
    }

    fn batch_env(&self, frames: &str, sub: &str, extra: &[&str], env: &[(&str, &str)]) -> Output {
        let out = format!("{}/{sub}/o.####.exr", self.dir.display());
        let input = self.pattern();
        let frames = format!("--frames={frames}");
        let mut args = vec![
            "batch",
            "--scene",
            s(&self.scene),
            "--input",
            &input,
            &frames,
            "--output",
            &out,
        ];
        args.extend_from_slice(extra);
        illum_env(&args, env)
    }

    fn written(&self, sub: &str) -> Vec<String> {
        let mut v: Vec<String> = match std::fs::read_dir(self.dir.join(sub)) {
            Ok(d) => d
                .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
                .collect(),
            Err(_) => Vec::new(),
        };
        v.sort();
        v
    }
}

impl Drop for Shot {
    fn drop(&mut self) {
        // Kept when the test failed, to look at.
        if !std::thread::panicking() {
            let _ = std::fs::remove_dir_all(&self.dir);
        }
    }
}

fn names(frames: impl IntoIterator<Item = i64>) -> Vec<String> {
    let mut v: Vec<String> = frames
        .into_iter()
        .map(|f| format!("o.{f:04}.exr"))
        .collect();
    v.sort();
    v
}

/// The JSON lines of stdout; every line must be one object with an `event`.
fn events(o: &Output) -> Vec<Value> {
    String::from_utf8_lossy(&o.stdout)
        .lines()
        .map(|l| {
            let v: Value = serde_json::from_str(l).unwrap_or_else(|e| panic!("{e}: `{l}`"));
            assert!(v["event"].is_string(), "no event: {l}");
            v
        })
        .collect()
}

fn of_kind<'a>(events: &'a [Value], kind: &str) -> Vec<&'a Value> {
    events.iter().filter(|e| e["event"] == kind).collect()
}

#[test]
fn sequences_expand_every_token_and_frame_spec() {
    let shot = Shot::new("seq", -2..=12);
    // Negative frames, printf padding: frame -2 is f.-002.exr.
    let o = shot.batch("-2-1", "neg", &["--progress", "none"]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert_eq!(shot.written("neg"), names(-2..=1));
    let o = shot.batch("1-9x4,12", "step", &["--progress", "none"]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert_eq!(shot.written("step"), names([1, 5, 9, 12]));
    let o = shot.batch("2-7:5", "colon", &["--progress", "none"]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert_eq!(shot.written("colon"), names([2, 7]));
    // `@` and %04d name the same files as `####` here; {stem} and made folders.
    let plain = format!("{}/in/f.%04d.exr", shot.dir.display());
    let stem = format!("{}/stem/deep/{{stem}}.png", shot.dir.display());
    let o = illum(&[
        "batch",
        "--scene",
        s(&shot.scene),
        "--input",
        &plain,
        "--frames",
        "3,4",
        "--output",
        &stem,
        "--progress",
        "none",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert_eq!(shot.written("stem/deep"), ["f.0003.png", "f.0004.png"]);
    let unpadded = shot.dir.join("in/f.1234.exr");
    std::fs::copy(shot.input(3), &unpadded).unwrap();
    let at = format!("{}/in/f.@.exr", shot.dir.display());
    let out = format!("{}/at/o.@.exr", shot.dir.display());
    let o = illum(&[
        "batch",
        "--scene",
        s(&shot.scene),
        "--input",
        &at,
        "--frames",
        "1234",
        "--output",
        &out,
        "--progress",
        "none",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert_eq!(shot.written("at"), ["o.1234.exr"]);
    // The same frame shaded through a sequence and as a plain file is the same image.
    let list = shot.dir.join("list");
    let o = illum(&[
        "batch",
        "--scene",
        s(&shot.scene),
        "--out-dir",
        s(&list),
        "--progress",
        "none",
        s(&shot.input(5)),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert_eq!(
        std::fs::read(list.join("f.0005.exr")).unwrap(),
        std::fs::read(shot.out("step", 5)).unwrap()
    );
}

#[test]
fn bad_specs_and_patterns_are_usage_errors_that_name_the_part() {
    let shot = Shot::new("badspec", 1..=2);
    for (spec, part) in [
        ("5-1", "starts after it ends"),
        ("1-3,2", "listed twice"),
        ("1-4x0", "step"),
        ("x", "frame number"),
    ] {
        let o = shot.batch(spec, "out", &[]);
        assert_eq!(o.status.code(), Some(2), "{spec}: {}", stderr(&o));
        assert!(stderr(&o).contains(part), "{spec}: {}", stderr(&o));
        assert_eq!(stderr(&o).lines().count(), 1, "{}", stderr(&o));
    }
    let o = illum(&[
        "batch",
        "--scene",
        s(&shot.scene),
        "--input",
        "f.exr",
        "--frames",
        "1",
        "--out-dir",
        "x",
    ]);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("no frame token"), "{}", stderr(&o));
    let o = shot.batch("1-2", "out", &["--output", "o.txt"]);
    assert_eq!(o.status.code(), Some(2), "clap refuses two --output");
    assert!(shot.written("out").is_empty());
}

#[test]
fn missing_frames_are_named_in_one_error_before_any_work() {
    let shot = Shot::new("missing", [1, 2, 4, 6]);
    let o = shot.batch("1-6", "out", &[]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    let e = stderr(&o);
    assert!(e.contains("2 of 6 input frame(s) missing"), "{e}");
    assert!(
        e.contains("f.0003.exr (frame 3)") && e.contains("f.0005.exr (frame 5)"),
        "{e}"
    );
    assert!(shot.written("out").is_empty(), "no work before the check");
}

#[test]
fn shards_cover_the_sequence_once_and_auto_reads_the_scheduler() {
    let shot = Shot::new("shards", 1..=7);
    let o = shot.batch("1-7", "all", &["--chunk-size", "3", "--task-count"]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert_eq!(String::from_utf8_lossy(&o.stdout).trim(), "3");
    for i in 0..3 {
        let i = i.to_string();
        let o = shot.batch("1-7", "all", &["--chunk-size", "3", "--task-index", &i]);
        assert!(o.status.success(), "{}", stderr(&o));
    }
    assert_eq!(shot.written("all"), names(1..=7));
    // auto: ILLUM_TASK_INDEX before SLURM_ARRAY_TASK_ID before JOB_COMPLETION_INDEX,
    // and the first log line says which it used.
    let auto = [
        "--chunk-size",
        "3",
        "--task-index",
        "auto",
        "--progress",
        "human",
    ];
    for (env, used, frames) in [
        (
            vec![("JOB_COMPLETION_INDEX", "2")],
            "JOB_COMPLETION_INDEX=2",
            vec![7],
        ),
        (
            vec![("JOB_COMPLETION_INDEX", "2"), ("SLURM_ARRAY_TASK_ID", "1")],
            "SLURM_ARRAY_TASK_ID=1",
            vec![4, 5, 6],
        ),
        (
            vec![("SLURM_ARRAY_TASK_ID", "1"), ("ILLUM_TASK_INDEX", "0")],
            "ILLUM_TASK_INDEX=0",
            vec![1, 2, 3],
        ),
    ] {
        let sub = format!("auto-{used}");
        let o = shot.batch_env("1-7", &sub, &auto, &env);
        assert!(o.status.success(), "{}", stderr(&o));
        let first = stderr(&o).lines().next().unwrap_or_default().to_string();
        assert!(first.contains(&format!("({used})")), "{first}");
        assert!(
            first.starts_with("illum ") && first.contains("uuid"),
            "{first}"
        );
        assert_eq!(shot.written(&sub), names(frames));
    }
    let o = shot.batch("1-7", "none", &auto);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("SLURM_ARRAY_TASK_ID"), "{}", stderr(&o));
    let o = shot.batch("1-7", "past", &["--chunk-size", "3", "--task-index", "3"]);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("3 task(s)"), "{}", stderr(&o));
    assert!(shot.written("past").is_empty());
}

#[test]
fn skip_existing_resumes_and_reports_the_skips() {
    let shot = Shot::new("resume", 1..=4);
    let o = shot.batch("1-4", "out", &["--progress", "none"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let before = std::fs::metadata(shot.out("out", 2))
        .unwrap()
        .modified()
        .unwrap();
    std::fs::remove_file(shot.out("out", 3)).unwrap();
    let o = shot.batch("1-4", "out", &["--skip-existing", "--progress", "json"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let ev = events(&o);
    let skipped: Vec<i64> = of_kind(&ev, "skip")
        .iter()
        .map(|e| e["frame"].as_i64().unwrap())
        .collect();
    let shaded: Vec<i64> = of_kind(&ev, "frame")
        .iter()
        .map(|e| e["frame"].as_i64().unwrap())
        .collect();
    assert_eq!((skipped, shaded), (vec![1, 2, 4], vec![3]));
    assert_eq!(
        std::fs::metadata(shot.out("out", 2))
            .unwrap()
            .modified()
            .unwrap(),
        before
    );
    // A skipped frame needs no input.
    std::fs::remove_file(shot.input(1)).unwrap();
    let o = shot.batch("1-4", "out", &["--skip-existing"]);
    assert!(o.status.success(), "{}", stderr(&o));
}

#[test]
fn json_progress_is_one_object_per_line_with_the_contract_s_fields() {
    let shot = Shot::new("json", 1..=3);
    std::fs::write(shot.input(2), b"not an exr").unwrap();
    let o = shot.batch("1-3", "out", &["--progress", "json"]);
    assert_eq!(o.status.code(), Some(65), "{}", stderr(&o));
    let ev = events(&o);
    assert_eq!(ev.first().unwrap()["event"], "start");
    assert_eq!(ev.last().unwrap()["event"], "end");
    let start = &ev[0];
    for key in ["host", "version", "frames", "total"] {
        assert!(!start[key].is_null(), "start lacks {key}: {start}");
    }
    assert_eq!(start["frames"], "1-3");
    assert!(start["device"]["name"].is_string() && start["device"]["uuid"].is_string());
    assert!(start["device"]["driver"].is_string(), "{start}");
    for f in of_kind(&ev, "frame") {
        assert!(f["ms"].as_f64().unwrap() >= 0.0, "{f}");
        assert!(f["input"].is_string() && f["output"].is_string(), "{f}");
    }
    let fail = of_kind(&ev, "fail");
    assert_eq!(fail.len(), 1);
    assert_eq!(fail[0]["frame"], 2);
    assert!(
        fail[0]["error"].as_str().unwrap().contains("f.0002.exr"),
        "{}",
        fail[0]
    );
    let end = ev.last().unwrap();
    assert_eq!(
        (end["done"].as_u64(), end["failed"].as_u64()),
        (Some(2), Some(1))
    );
    assert_eq!(end["exit_code"], 65);
}

#[test]
fn openjd_progress_lines() {
    let shot = Shot::new("openjd", 1..=4);
    let o = shot.batch("1-4", "out", &["--progress", "openjd"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let text = String::from_utf8_lossy(&o.stdout);
    let lines: Vec<&str> = text.lines().collect();
    assert!(lines[0].starts_with("openjd_status: illum "), "{text}");
    let progress: Vec<f64> = lines
        .iter()
        .filter_map(|l| l.strip_prefix("openjd_progress: "))
        .map(|p| p.parse().unwrap())
        .collect();
    assert_eq!(progress, [25.0, 50.0, 75.0, 100.0], "{text}");
    assert!(lines.iter().all(|l| l.starts_with("openjd_")), "{text}");
    std::fs::write(shot.input(3), b"bad").unwrap();
    let o = shot.batch("1-4", "bad", &["--progress", "openjd"]);
    assert_eq!(o.status.code(), Some(65));
    let text = String::from_utf8_lossy(&o.stdout);
    assert!(
        text.lines()
            .any(|l| l.starts_with("openjd_fail: frame 3: ")),
        "{text}"
    );
}

#[test]
fn a_bad_frame_is_65_and_the_others_are_written() {
    let shot = Shot::new("bad65", 1..=4);
    std::fs::write(shot.input(2), b"nope").unwrap();
    let o = shot.batch("1-4", "out", &["--progress", "human"]);
    assert_eq!(o.status.code(), Some(65), "{}", stderr(&o));
    assert!(
        stderr(&o).contains("frame 2: ") && stderr(&o).contains("f.0002.exr"),
        "{}",
        stderr(&o)
    );
    assert_eq!(shot.written("out"), names([1, 3, 4]));
}

#[test]
fn two_inputs_that_would_write_one_output_are_refused_up_front() {
    let shot = Shot::new("dup", [1]);
    for d in ["a", "b"] {
        std::fs::create_dir_all(shot.dir.join(d)).unwrap();
        std::fs::copy(shot.input(1), shot.dir.join(d).join("f0.exr")).unwrap();
    }
    let out = shot.dir.join("out");
    let (a, b) = (shot.dir.join("a/f0.exr"), shot.dir.join("b/f0.exr"));
    let o = illum(&[
        "batch",
        "--scene",
        s(&shot.scene),
        "--out-dir",
        s(&out),
        s(&a),
        s(&b),
    ]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    let e = stderr(&o);
    assert!(
        e.contains("a/f0.exr") && e.contains("b/f0.exr") && e.contains("both write"),
        "{e}"
    );
    assert!(!out.exists(), "nothing written, not even the folder");
    // An output pattern without a frame token makes every frame collide.
    let o = shot.batch("1", "x", &[]);
    assert!(o.status.success());
    let fixed = format!("{}/fixed.exr", shot.dir.display());
    let input = shot.pattern();
    let o = illum(&[
        "batch",
        "--scene",
        s(&shot.scene),
        "--input",
        &input,
        "--frames",
        "1,1",
    ]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    let o = illum(&[
        "batch",
        "--scene",
        s(&shot.scene),
        "--input",
        &input,
        "--frames",
        "0-1",
        "--output",
        &fixed,
    ]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(stderr(&o).contains("both write"), "{}", stderr(&o));
}

#[test]
fn an_assigned_gpu_that_is_not_here_is_69_never_a_fallback() {
    let shot = Shot::new("gpu69", [1]);
    for (var, value) in [
        (
            "CUDA_VISIBLE_DEVICES",
            "GPU-8f0e5a52-0f8c-4c41-9b51-5d6a1e2f3a4b",
        ),
        ("CUDA_VISIBLE_DEVICES", "7"),
        ("ROCR_VISIBLE_DEVICES", "0"),
        ("SLURM_JOB_GPUS", "1"),
    ] {
        let o = shot.batch_env("1", "out", &[], &[(var, value)]);
        assert_eq!(o.status.code(), Some(69), "{var}={value}: {}", stderr(&o));
        assert!(
            stderr(&o).contains(&format!("{var}={value}")),
            "{}",
            stderr(&o)
        );
        assert!(shot.written("out").is_empty());
    }
    for d in [
        "uuid:00000000-0000-0000-0000-000000000000",
        "pci:0000:99:00.0",
    ] {
        let o = shot.batch("1", "out", &["--device", d]);
        assert_eq!(o.status.code(), Some(69), "{d}: {}", stderr(&o));
    }
    let o = shot.batch_env("1", "out", &[], &[("ILLUM_DEVICE", "no-such-device")]);
    assert_eq!(
        o.status.code(),
        Some(69),
        "ILLUM_DEVICE is read: {}",
        stderr(&o)
    );
    // The device's own UUID selects it; an explicit device is not overruled by an
    // assignment, and the first log line names the assignment.
    let json = illum(&["devices", "--json"]);
    let list: Value = serde_json::from_slice(&json.stdout).unwrap();
    let uuid = list[0]["uuid"]
        .as_str()
        .expect("a Vulkan 1.1 device has a UUID");
    let by_uuid = format!("uuid:{uuid}");
    let o = shot.batch_env(
        "1",
        "out",
        &["--device", &by_uuid, "--progress", "human"],
        &[("CUDA_VISIBLE_DEVICES", "3")],
    );
    assert!(o.status.success(), "{}", stderr(&o));
    let first = stderr(&o).lines().next().unwrap_or_default().to_string();
    assert!(
        first.contains(uuid) && first.contains("assigned by CUDA_VISIBLE_DEVICES=3"),
        "{first}"
    );
}

#[test]
fn an_output_that_cannot_be_written_is_74() {
    let shot = Shot::new("io74", 1..=2);
    std::fs::write(shot.dir.join("file"), b"").unwrap();
    let o = shot.batch("1-2", "file/sub", &[]);
    assert_eq!(o.status.code(), Some(74), "{}", stderr(&o));
    // A folder where the output should be: the rename fails, the other frame is written.
    std::fs::create_dir_all(shot.out("out", 1)).unwrap();
    let o = shot.batch("1-2", "out", &["--progress", "json"]);
    assert_eq!(o.status.code(), Some(74), "{}", stderr(&o));
    assert!(shot.out("out", 2).is_file());
    let ev = events(&o);
    assert_eq!(of_kind(&ev, "fail")[0]["exit_code"], 74);
}

/// Starts a batch over `frames` frames, waits for its first written frame, sends
/// `signal` and returns the exit code, the time it took to exit, and the outputs.
fn interrupt(name: &str, signal: &str) -> (Option<i32>, Duration, Vec<String>, Shot) {
    let frames = 400;
    let shot = Shot::new(name, [1]);
    for f in 2..=frames {
        std::fs::copy(shot.input(1), shot.input(f)).unwrap();
    }
    let out = format!("{}/out/o.####.exr", shot.dir.display());
    let input = shot.pattern();
    let spec = format!("1-{frames}");
    let mut child = command(&[
        "batch",
        "--scene",
        s(&shot.scene),
        "--input",
        &input,
        "--frames",
        &spec,
        "--output",
        &out,
        "--progress",
        "json",
    ])
    .stdout(Stdio::piped())
    .stderr(Stdio::null())
    .spawn()
    .unwrap();
    use std::io::BufRead;
    let mut lines = std::io::BufReader::new(child.stdout.take().unwrap()).lines();
    loop {
        let l = lines
            .next()
            .expect("batch ended before its first frame")
            .unwrap();
        if l.contains("\"event\":\"frame\"") {
            break;
        }
    }
    let t = Instant::now();
    let kill = Command::new("kill")
        .args([&format!("-{signal}"), &child.id().to_string()])
        .status()
        .unwrap();
    assert!(kill.success());
    let end: Vec<String> = lines.map_while(|l| l.ok()).collect();
    let status = loop {
        if let Some(s) = child.try_wait().unwrap() {
            break s;
        }
        assert!(
            t.elapsed() < Duration::from_secs(30),
            "still running 30 s after {signal}"
        );
        std::thread::sleep(Duration::from_millis(20));
    };
    let last: Value = serde_json::from_str(end.last().expect("an end event")).unwrap();
    assert_eq!(last["event"], "end");
    assert_eq!(last["interrupted"], signal_name(signal));
    let written = shot.written("out");
    (status.code(), t.elapsed(), written, shot)
}

fn signal_name(signal: &str) -> String {
    format!("SIG{signal}")
}

#[test]
fn sigterm_stops_batch_with_143_and_leaves_no_temporary_file() {
    let (code, took, written, _shot) = interrupt("sigterm", "TERM");
    assert_eq!(code, Some(143));
    assert!(took < Duration::from_secs(30), "{took:?}");
    assert!(written.len() < 400, "it took new frames after SIGTERM");
    assert!(
        written.iter().all(|f| !f.contains("illum-tmp")),
        "{written:?}"
    );
    assert!(written.iter().all(|f| f.starts_with("o.")), "{written:?}");
}

#[test]
fn sigint_stops_batch_with_130() {
    let (code, _, written, _shot) = interrupt("sigint", "INT");
    assert_eq!(code, Some(130));
    assert!(
        written.iter().all(|f| !f.contains("illum-tmp")),
        "{written:?}"
    );
}

#[test]
fn sigterm_stops_shade_with_143_and_leaves_nothing() {
    // 1200×800 with 240 lights shades for more than a second on lavapipe, so the
    // signal lands while the device works.
    let shot = Shot::new("shade-term", []);
    let (mut scene, g) = illum::demo::default_scene(1200, 800);
    let lights = scene.lights.clone();
    scene.lights = lights.iter().cycle().take(240).cloned().collect();
    std::fs::write(&shot.scene, serde_json::to_string(&scene).unwrap()).unwrap();
    let input = shot.dir.join("in/big.exr");
    illum::io::exr::write_gbuffer(&input, &g, "ViewLayer", false).unwrap();
    let out = shot.dir.join("out");
    std::fs::create_dir_all(&out).unwrap();
    let target = out.join("big.exr");
    let mut child = command(&[
        "shade",
        "--gbuffer",
        s(&input),
        "--scene",
        s(&shot.scene),
        "--out",
        s(&target),
    ])
    .stdout(Stdio::null())
    .stderr(Stdio::null())
    .spawn()
    .unwrap();
    std::thread::sleep(Duration::from_millis(400));
    let t = Instant::now();
    assert!(Command::new("kill")
        .args(["-TERM", &child.id().to_string()])
        .status()
        .unwrap()
        .success());
    let status = child.wait().unwrap();
    assert_eq!(
        status.code(),
        Some(143),
        "shade ignored SIGTERM or finished first"
    );
    assert!(t.elapsed() < Duration::from_secs(30));
    assert_eq!(
        shot.written("out"),
        Vec::<String>::new(),
        "no output, no temporary file"
    );
}

#[test]
fn a_frame_over_the_read_budget_is_a_bad_frame_and_the_others_are_written() {
    let shot = Shot::new("budget", 1..=3);
    let (_, big) = illum::demo::default_scene(400, 400);
    illum::io::exr::write_gbuffer(&shot.input(2), &big, "ViewLayer", false).unwrap();
    let o = shot.batch(
        "1-3",
        "out",
        &["--progress", "human", "--max-gbuffer-mib", "1"],
    );
    assert_eq!(o.status.code(), Some(65), "{}", stderr(&o));
    assert!(
        stderr(&o).contains("f.0002.exr") && stderr(&o).contains("budget"),
        "{}",
        stderr(&o)
    );
    assert_eq!(shot.written("out"), names([1, 3]));
}
