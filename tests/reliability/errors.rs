//! Errors that keep their promise: one line on stderr, exit 2, whatever the names in
//! the input hold (escaped and capped), whatever the shader, standard output or the
//! machine's limits; never a panic, an abort or a runaway allocation.

use std::os::unix::process::{CommandExt, ExitStatusExt};

use super::*;

/// Exit 2 with one line, and no raw control character on stderr at all.
fn assert_escaped_error(o: &std::process::Output, what: &str) {
    assert_clean_error(o, what);
    let raw = o.stderr[..o.stderr.len() - 1]
        .iter()
        .any(|&b| b < 0x20 || b == 0x7f);
    assert!(!raw, "{what}: raw control bytes on stderr: {:?}", stderr(o));
}

fn shade_cpu(gbuffer: &Path, scene: &Path, out: &Path) -> std::process::Output {
    cpu_shade(gbuffer, scene)
        .arg("--out")
        .arg(out)
        .output()
        .unwrap()
}

/// An EXR with these float channels, 2×2.
fn exr_with_channels(path: &Path, names: &[&str]) {
    use exr::prelude::*;
    let mut list: SmallVec<[AnyChannel<FlatSamples>; 4]> = SmallVec::new();
    for name in names {
        list.push(AnyChannel::new(*name, FlatSamples::F32(vec![0.5; 4])));
    }
    Image::from_channels((2, 2), AnyChannels::sort(list))
        .write()
        .to_file(path)
        .unwrap();
}

#[test]
fn names_from_input_files_are_escaped_and_capped_in_errors() {
    let f = inputs("escaped-names");
    let out = f.dir.join("out.png");

    // A scene key with a newline and a terminal escape.
    let scene = f.dir.join("key.json");
    std::fs::write(&scene, r#"{"eye": [0, 0, 5], "bad\nkey\u001b[31m": 1}"#).unwrap();
    let o = shade_cpu(&f.gbuffer, &scene, &out);
    assert_escaped_error(&o, "scene key");
    assert!(stderr(&o).contains(r"bad\nkey\x1b[31m"), "{}", stderr(&o));

    // A 10 MB unknown key: the line stays short and says how long the key was.
    let key = "k".repeat(10 << 20);
    let scene = f.dir.join("long-key.json");
    std::fs::write(&scene, format!(r#"{{"eye": [0, 0, 5], "{key}": 1}}"#)).unwrap();
    let o = shade_cpu(&f.gbuffer, &scene, &out);
    assert_escaped_error(&o, "10 MB key");
    assert!(o.stderr.len() < 4096, "{} bytes on stderr", o.stderr.len());
    assert!(
        stderr(&o).contains(&format!("({} bytes in all)", key.len())),
        "{}",
        stderr(&o)
    );

    // Channel and layer names of an EXR.
    let channel = f.dir.join("channel.exr");
    exr_with_channels(&channel, &["Bad\nChannel\x1b[2J.R"]);
    let o = shade_cpu(&channel, &f.scene, &out);
    assert_escaped_error(&o, "channel name");
    assert!(
        stderr(&o).contains(r"Bad\nChannel\x1b[2J.R"),
        "{}",
        stderr(&o)
    );
    let layers = f.dir.join("layers.exr");
    let mut names = Vec::new();
    for layer in ["View\nLayer\x1b]0;title\x07", "Other"] {
        for c in ["X", "Y", "Z"] {
            names.push(format!("{layer}.Normal.{c}"));
        }
    }
    exr_with_channels(
        &layers,
        &names.iter().map(String::as_str).collect::<Vec<_>>(),
    );
    let o = shade_cpu(&layers, &f.scene, &out);
    assert_escaped_error(&o, "layer name");
    assert!(
        stderr(&o).contains(r"View\nLayer\x1b]0;title\x07"),
        "{}",
        stderr(&o)
    );

    // A file name with a newline, through the library's error and the CLI's context.
    let missing = f.dir.join("no\nsuch\x1b[1m.exr");
    let o = shade_cpu(&missing, &f.scene, &out);
    assert_escaped_error(&o, "file name");
    assert!(
        stderr(&o).contains(r"no\nsuch\x1b[1m.exr"),
        "{}",
        stderr(&o)
    );
    let o = illum()
        .args(["conform", "--suite", "--shader"])
        .arg(&missing)
        .output()
        .unwrap();
    assert_escaped_error(&o, "--shader file name");
    assert!(!out.exists());
}

#[test]
fn ordinary_unicode_in_names_is_shown_as_itself() {
    let f = inputs("unicode-names");
    let scene = f.dir.join("key.json");
    std::fs::write(&scene, r#"{"eye": [0, 0, 5], "Vüé层🌈": 1}"#).unwrap();
    let o = shade_cpu(&f.gbuffer, &scene, &f.dir.join("out.png"));
    assert_escaped_error(&o, "unicode key");
    assert!(stderr(&o).contains("Vüé层🌈"), "{}", stderr(&o));
}

/// A shader with a syntax error on line 20: exit 2 and naga's message with the line,
/// before any case runs (it was exit 1, every case failing, nothing on stderr).
#[test]
fn a_wgsl_syntax_error_in_conform_shader_is_an_error_with_its_line() {
    let dir = tempdir("bad-shader");
    let shader = dir.join("bad.wgsl");
    let mut lines: Vec<String> = include_str!("../../shaders/shade.wgsl")
        .lines()
        .map(str::to_string)
        .collect();
    // The first declaration, so the junk is code, not a comment.
    let at = lines
        .iter()
        .position(|l| l.starts_with("override "))
        .unwrap();
    lines[at] += " @@@ not wgsl";
    std::fs::write(&shader, lines.join("\n")).unwrap();
    let o = illum()
        .args(["conform", "--suite", "--filter", "options/phong/"])
        .arg("--shader")
        .arg(&shader)
        .output()
        .unwrap();
    assert_escaped_error(&o, "bad shader");
    let err = stderr(&o);
    let line = format!("line {}", at + 1);
    assert!(err.contains("bad.wgsl") && err.contains(&line), "{err}");
    assert!(err.contains("parse failed: expected"), "{err}");
    assert!(
        o.stdout.is_empty(),
        "{}",
        String::from_utf8_lossy(&o.stdout)
    );
}

/// `illum ARGS >&-`: descriptor 1 closed in the child.
fn with_stdout_closed(args: &[&std::ffi::OsStr], dir: &Path) -> std::process::Output {
    let mut c = illum();
    c.args(args).current_dir(dir);
    // SAFETY: close(2) is async-signal-safe; the child runs nothing else before exec.
    unsafe {
        c.pre_exec(|| {
            libc::close(1);
            Ok(())
        });
    }
    c.output().unwrap()
}

/// Rust's runtime opens /dev/null over a closed descriptor 1, after which the report
/// vanished with exit 0; it must be exit 2 like `> /dev/full`, with no file committed.
#[test]
fn a_closed_stdout_is_exit_2_for_every_command_that_reports() {
    let f = inputs("closed-stdout");
    let out = f.dir.join("out.png");
    let os = |s: &str| std::ffi::OsString::from(s);
    let p = |p: &Path| p.as_os_str().to_owned();
    let shade = |backend: &str| {
        vec![
            os("shade"),
            os("--backend"),
            os(backend),
            os("--gbuffer"),
            p(&f.gbuffer),
            os("--scene"),
            p(&f.scene),
            os("--out"),
            p(&out),
            os("--stats"),
            p(&f.dir.join("stats.json")),
        ]
    };
    let pattern = f.dir.join("f.####.exr");
    let cases: Vec<Vec<std::ffi::OsString>> = vec![
        shade("cpu"),
        shade("gpu"),
        ["demo", "--size", "8x8", "--backend", "cpu", "--out"]
            .map(os)
            .into_iter()
            .chain([p(&out)])
            .collect(),
        vec![os("devices")],
        vec![
            os("conform"),
            os("--gbuffer"),
            p(&f.gbuffer),
            os("--scene"),
            p(&f.scene),
            os("--report"),
            p(&f.dir.join("report")),
        ],
        vec![
            os("batch"),
            os("--input"),
            p(&pattern),
            os("--frames=1-7"),
            os("--output"),
            p(&f.dir.join("o.####.exr")),
            os("--chunk-size"),
            os("3"),
            os("--task-count"),
        ],
        [
            "bench",
            "--sizes",
            "8x8",
            "--lights",
            "1",
            "--variants",
            "default",
            "--backends",
            "cpu",
            "--repeats",
            "1",
            "--json",
        ]
        .map(os)
        .into_iter()
        .chain([p(&f.dir.join("bench.json"))])
        .collect(),
    ];
    for args in cases {
        let args: Vec<&std::ffi::OsStr> = args.iter().map(|a| a.as_os_str()).collect();
        let o = with_stdout_closed(&args, &f.dir);
        assert_escaped_error(&o, &format!("{args:?} >&-"));
        assert!(stderr(&o).contains("standard output"), "{}", stderr(&o));
    }
    for name in ["out.png", "stats.json", "report", "bench.json"] {
        assert!(!f.dir.join(name).exists(), "{name} was committed");
    }
    assert!(temporaries(&f.dir).is_empty(), "{:?}", files(&f.dir));
    // A stdout redirected to /dev/null is fine.
    let o = illum()
        .args(["demo", "--size", "8x8", "--backend", "cpu", "--out"])
        .arg(&out)
        .stdout(std::process::Stdio::null())
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
}

/// Each was an abort (allocation failure, SIGABRT) after seconds and gigabytes.
#[test]
fn light_counts_and_demo_sizes_over_their_caps_are_refused_before_allocating() {
    let _serial = serial();
    let dir = tempdir("caps");
    let cases: Vec<(Vec<&str>, &str)> = vec![
        (
            vec!["bench", "--lights", "99999999999", "--backends", "cpu"],
            "--lights",
        ),
        (
            vec![
                "bench",
                "--many-lights",
                "1,99999999999",
                "--backends",
                "cpu",
            ],
            "--many-lights",
        ),
        (
            vec!["bench", "--lights", "1", "--dense-lights", "99999999999"],
            "--dense-lights",
        ),
        (
            vec!["demo", "--size", "16384x16384", "--backend", "cpu"],
            "budget",
        ),
        (
            vec!["demo", "--size", "16384x16384", "--backend", "gpu"],
            "budget",
        ),
        (
            vec!["demo", "--size", "64x64", "--max-gbuffer-mib", "0"],
            "budget",
        ),
    ];
    for (args, needle) in cases {
        let (o, seconds, rss) = measured(illum().args(&args).current_dir(&dir));
        assert_eq!(o.status.signal(), None, "{args:?}: {}", stderr(&o));
        assert_escaped_error(&o, &format!("{args:?}"));
        assert!(stderr(&o).contains(needle), "{args:?}: {}", stderr(&o));
        assert!(seconds < 10.0, "{args:?}: {seconds:.1} s");
        assert!(rss < 256 << 20, "{args:?}: {} MiB resident", rss >> 20);
    }
    assert!(files(&dir).is_empty(), "{:?}", files(&dir));
    // The largest demo the default budget allows is 8192x8192 and a bit (the nine f32
    // channels of the G-buffer it writes, as `shade` counts a G-buffer file).
    const { assert!(8192 * 8192 * 36 <= io::exr::ReadOptions::DEFAULT_MAX_BYTES) };
    let o = illum()
        .args(["demo", "--size", "16x16", "--backend", "cpu", "--out"])
        .arg(dir.join("ok.png"))
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
}

/// The caps the reliability page states are the constants, said once, and the README
/// points there instead of repeating the numbers.
#[test]
fn the_documented_json_caps_are_the_constants() {
    let doc = include_str!("../../docs/reliability.md");
    let readme = include_str!("../../README.md");
    for (name, value) in [
        ("io::SCENE_JSON_CAP", io::SCENE_JSON_CAP),
        ("io::JSON_CAP", io::JSON_CAP),
    ] {
        let quoted = format!("(`{name}`");
        let stated: Vec<u64> = doc
            .match_indices(&quoted)
            .map(|(at, _)| {
                let before: Vec<&str> = doc[..at].split_whitespace().rev().take(2).collect();
                let number: u64 = before[1].parse().unwrap_or_else(|_| {
                    panic!("no number before {quoted} in docs/reliability.md: {before:?}")
                });
                match before[0] {
                    "GiB" => number << 30,
                    "MiB" => number << 20,
                    unit => panic!("unit {unit} before {quoted}"),
                }
            })
            .collect();
        assert_eq!(stated, vec![value], "docs/reliability.md on {name}");
        let line = readme
            .lines()
            .find(|l| l.contains(&format!("`{name}`")))
            .unwrap_or_else(|| panic!("the README does not name {name}"));
        assert!(
            !line.contains("MiB") && !line.contains("GiB") && line.contains("reliability.md"),
            "the README states the cap itself: {line}"
        );
    }
}

/// `illum ARGS` with its address space capped at `bytes` (`ulimit -v`), killed after
/// `seconds`: (exit status, stderr), `None` when it had to be killed.
fn under_address_limit(
    args: &[&std::ffi::OsStr],
    bytes: u64,
    seconds: u64,
    validation: bool,
) -> Option<(std::process::ExitStatus, String)> {
    let mut c = Command::new(env!("CARGO_BIN_EXE_illum"));
    c.args(args)
        .env_remove("RUST_BACKTRACE")
        .env("ILLUM_VALIDATION", if validation { "1" } else { "0" })
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::piped());
    // SAFETY: setrlimit is async-signal-safe; the child runs nothing else before exec.
    unsafe {
        c.pre_exec(move || {
            let limit = libc::rlimit {
                rlim_cur: bytes,
                rlim_max: bytes,
            };
            if libc::setrlimit(libc::RLIMIT_AS, &limit) == 0 {
                Ok(())
            } else {
                Err(std::io::Error::last_os_error())
            }
        });
    }
    let mut child = c.spawn().unwrap();
    let mut err_pipe = child.stderr.take().unwrap();
    let reader = std::thread::spawn(move || {
        let mut s = String::new();
        std::io::Read::read_to_string(&mut err_pipe, &mut s).unwrap();
        s
    });
    let deadline = std::time::Instant::now() + std::time::Duration::from_secs(seconds);
    loop {
        if let Some(status) = child.try_wait().unwrap() {
            return Some((status, reader.join().unwrap()));
        }
        if std::time::Instant::now() > deadline {
            let _ = child.kill();
            let _ = child.wait();
            return None;
        }
        std::thread::sleep(std::time::Duration::from_millis(5));
    }
}

/// Under `ulimit -v` a thread cannot start; `std::thread::scope`'s spawn then panicked
/// (exit 101, "failed to spawn thread": on the machine this was written on at a limit
/// of 150 MB for the fast CPU backend). Every address-space limit from too small to
/// start to enough must end in exit 0, or in one `illum: error:` line and exit 2:
/// never a panic (of illum's, or of Rust's runtime when it cannot map a new thread's
/// signal stack: that thread's work then runs on its caller's), never Rust's abort on
/// a failed allocation (`src/bin/illum/fatal.rs` makes it that one line), never a
/// hang. The window where only a thread fails is a few MB wide and moves with the
/// machine, so the limits are swept in 1 MB steps; on the GPU backend lavapipe's own
/// failures (instance, device, its threads) must come back as errors.
///
/// One death is outside any program's reach and is told apart by its message: glibc
/// aborts ("Fatal glibc error: failed to register TLS destructor: out of memory")
/// when a thread's first thread-local destructor finds no memory, inside the C
/// library, before any handler can run. It is counted, and must stay a minority of
/// the limits tried.
///
/// The GPU sweep runs without the validation layer. Under such limits the layer
/// fails to start a thread of its own inside the first `vkQueueSubmit` and throws
/// `std::system_error` out of it (seen with gdb's `catch throw`): a C++ exception
/// through the C interface into Rust, which is undefined behaviour; seen here as the
/// unwinding running `Submission`'s drop without the queue lock's, and the run
/// waiting for that lock for good in `Device::settle`. Without the layer, lavapipe's
/// own failures come back as Vulkan errors.
#[test]
fn a_thread_that_cannot_start_is_never_a_panic() {
    let _serial = serial();
    let f = inputs("no-threads");
    let out = f.dir.join("out.png");
    let args = |backend: &'static str| {
        vec![
            "shade".into(),
            "--backend".into(),
            backend.into(),
            "--gbuffer".into(),
            f.gbuffer.clone().into_os_string(),
            "--scene".into(),
            f.scene.clone().into_os_string(),
            "--out".into(),
            out.clone().into_os_string(),
        ]
    };
    let sweeps: [(&str, std::ops::Range<u64>, u64); 2] =
        [("cpu", 16..320, 1), ("gpu", 16..1024, 8)];
    for (backend, mib, step) in sweeps {
        let args: Vec<std::ffi::OsString> = args(backend);
        let args: Vec<&std::ffi::OsStr> = args.iter().map(|a| a.as_os_str()).collect();
        let what = format!("--backend {backend}");
        let steps = mib.step_by(step as usize);
        sweep_address_limits(&what, &args, steps, &[2], || {}, |_| {});
    }
}

/// Runs `illum ARGS` under each address-space limit of `mib` (MiB), after `before`:
/// it must exit 0 (then `on_success` checks what it wrote), or with one of `error_codes` and one
/// `illum: error:` line; never a panic, a signal or a hang. glibc's own abort when a
/// thread's first thread-local destructor finds no memory, which no handler can
/// reach, is told apart by its message and must stay under a quarter of the limits.
fn sweep_address_limits(
    what: &str,
    args: &[&std::ffi::OsStr],
    mib: impl Iterator<Item = u64>,
    error_codes: &[i32],
    before: impl Fn(),
    on_success: impl Fn(&str),
) {
    let (mut passed, mut tried, mut glibc) = (0, 0, 0);
    for limit in mib {
        tried += 1;
        before();
        let what = format!("{what} under ulimit -v {} KiB", limit << 10);
        let (status, err) = under_address_limit(args, limit << 20, 60, false)
            .unwrap_or_else(|| panic!("{what}: still running after 60 s"));
        assert!(!err.contains("panicked"), "{what}: a panic: {err}");
        if status.signal() == Some(libc::SIGABRT) && err.contains("Fatal glibc error") {
            glibc += 1;
            continue;
        }
        assert_eq!(status.signal(), None, "{what}: killed by a signal: {err}");
        match status.code() {
            Some(0) => {
                passed += 1;
                on_success(&what);
            }
            Some(code) if error_codes.contains(&code) => {
                assert_eq!(err.trim().lines().count(), 1, "{what}: {err}");
                assert!(err.starts_with("illum: error: "), "{what}: {err}");
            }
            code => panic!("{what}: exit {code:?}: {err}"),
        }
    }
    assert!(passed > 0, "{what} never ran: the sweep is too low");
    assert!(
        glibc * 4 < tried,
        "{what}: glibc aborted at {glibc} of {tried} limits"
    );
}

/// `batch` under the same limits: its read and write stages are threads of their
/// own, and a stage that cannot start (or dies before its work begins) leaves its
/// frames to a one-thread pass. Exit 0 means every frame written; out of memory is
/// 75 (retry), one line; never a panic or a frame silently left out.
#[test]
fn batch_without_its_stage_threads_still_writes_every_frame() {
    let _serial = serial();
    let f = inputs("no-threads-batch");
    let frames = f.dir.join("in");
    std::fs::create_dir_all(&frames).unwrap();
    for n in 1..=3 {
        std::fs::copy(&f.gbuffer, frames.join(format!("f.{n}.exr"))).unwrap();
    }
    let lit = f.dir.join("lit");
    let args: Vec<std::ffi::OsString> = vec![
        "batch".into(),
        "--backend".into(),
        "cpu".into(),
        "--progress".into(),
        "none".into(),
        "--scene".into(),
        f.scene.clone().into_os_string(),
        "--input".into(),
        frames.join("f.@.exr").into_os_string(),
        "--frames".into(),
        "1-3".into(),
        "--out-dir".into(),
        lit.clone().into_os_string(),
    ];
    let args: Vec<&std::ffi::OsStr> = args.iter().map(|a| a.as_os_str()).collect();
    let fresh = || {
        let _ = std::fs::remove_dir_all(&lit);
    };
    let every_frame = |what: &str| {
        for n in 1..=3 {
            let out = lit.join(format!("f.{n}.exr"));
            assert!(out.is_file(), "{what}: exit 0 without {}", out.display());
        }
    };
    let limits = (16..320).step_by(2);
    sweep_address_limits("batch", &args, limits, &[2, 75], fresh, every_frame);
}

/// Batch's progress lines quote file names and errors: in every mode a frame whose
/// name holds a newline and a terminal escape is one escaped line (JSON lines stay
/// valid JSON, with serde's escapes).
#[test]
fn batch_progress_lines_escape_the_names_they_quote() {
    let f = inputs("batch-names");
    let frames = f.dir.join("frames");
    std::fs::create_dir_all(&frames).unwrap();
    let bad = frames.join("bad\nna\x1b[31mme\u{9b}.exr");
    std::fs::write(&bad, "not an exr").unwrap();
    for mode in ["human", "openjd", "json", "none"] {
        let o = illum()
            .args(["batch", "--backend", "cpu", "--progress", mode, "--scene"])
            .arg(&f.scene)
            .arg("--out-dir")
            .arg(f.dir.join("lit"))
            .arg(&bad)
            .output()
            .unwrap();
        assert_eq!(o.status.code(), Some(65), "{mode}: {}", stderr(&o));
        for (stream, bytes) in [("stdout", &o.stdout), ("stderr", &o.stderr)] {
            let text = String::from_utf8(bytes.clone()).unwrap();
            let raw = text
                .chars()
                .any(|c| (c.is_control() && c != '\n') || c == '\u{9b}');
            assert!(!raw, "{mode} {stream}: raw control characters: {text:?}");
            for line in text
                .lines()
                .filter(|_| mode == "json" && stream == "stdout")
            {
                serde_json::from_str::<serde_json::Value>(line)
                    .unwrap_or_else(|e| panic!("{mode}: not JSON ({e}): {line}"));
            }
        }
        let all = format!("{}{}", String::from_utf8_lossy(&o.stdout), stderr(&o));
        let shown = if mode == "json" {
            r"bad\nna\u001b[31mme\u009b.exr"
        } else {
            r"bad\nna\x1b[31mme\u{9b}.exr"
        };
        assert!(all.contains(shown), "{mode}: {all}");
    }
}

/// An allocation the system refuses is one line and exit 2 (75 in `batch`), with no
/// file committed and no temporary left: Rust's own answer is an abort ("memory
/// allocation of N bytes failed", SIGABRT). A demo of 8192² fits the G-buffer budget
/// (about 2.4 GB) and not a 512 MB address space.
#[test]
fn an_allocation_the_system_refuses_is_one_line_and_leaves_nothing() {
    let _serial = serial();
    let dir = tempdir("out-of-memory");
    let out = dir.join("demo.png");
    let args: Vec<std::ffi::OsString> = vec![
        "demo".into(),
        "--backend".into(),
        "cpu".into(),
        "--size".into(),
        "8192x8192".into(),
        "--out".into(),
        out.clone().into_os_string(),
    ];
    let args: Vec<&std::ffi::OsStr> = args.iter().map(|a| a.as_os_str()).collect();
    let (status, err) = under_address_limit(&args, 512 << 20, 60, false)
        .unwrap_or_else(|| panic!("still running after 60 s"));
    assert_eq!(status.signal(), None, "killed by a signal: {err}");
    assert_eq!(status.code(), Some(2), "{err}");
    assert_eq!(err.trim().lines().count(), 1, "{err}");
    assert!(err.starts_with("illum: error: out of memory"), "{err}");
    assert!(files(&dir).is_empty(), "{:?}", files(&dir));
}
