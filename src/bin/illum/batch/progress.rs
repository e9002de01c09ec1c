//! Progress in the form each consumer reads: a bar on a terminal, lines for logs,
//! JSON lines for drivers (Ray, Dask, dataset tools), and OpenJD's `openjd_*` lines
//! for AWS Deadline Cloud (and a Deadline 10 plugin's regex).
//!
//! Human lines and the bar go to stderr; JSON and OpenJD lines go to stdout, each
//! line written whole under stdout's lock so that a reader never sees a torn line.

use std::io::{IsTerminal, Write};
use std::sync::Mutex;
use std::time::Instant;

use clap::ValueEnum;
use indicatif::{ProgressBar, ProgressStyle};
use serde_json::{json, Value};

use super::jobs::{Job, Task};

#[derive(Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum Mode {
    /// A progress bar on a terminal, `human` lines otherwise.
    Auto,
    /// One line per frame on stderr.
    Human,
    /// One JSON object per line on stdout (`event`: start, frame, skip, fail, end).
    Json,
    /// `openjd_progress`, `openjd_status` and `openjd_fail` lines on stdout.
    Openjd,
    /// Errors only.
    None,
}

/// What the first log line says.
pub struct Start<'a> {
    pub host: String,
    pub device_name: &'a str,
    pub device_uuid: Option<&'a str>,
    pub device_driver: &'a str,
    /// A scheduler's GPU assignment, when the environment has one.
    pub assignment: Option<String>,
    pub task: Option<&'a Task>,
    pub frames: String,
    pub total: usize,
}

struct Counts {
    done: usize,
    skipped: usize,
    failed: usize,
}

pub struct Progress {
    mode: Mode,
    bar: Option<ProgressBar>,
    total: usize,
    counts: Mutex<Counts>,
    start: Instant,
}

/// One line on stdout. A closed stdout (a driver that went away) must not stop the
/// frames, so write errors are dropped, here and in [`log`].
/// Human and openjd lines are escaped whole (`illum::error::escaped_within`): they
/// quote file names and errors, which may hold newlines or terminal escapes.
fn line(text: &str) {
    raw_line(&shown(text));
}

fn raw_line(text: &str) {
    let mut out = std::io::stdout().lock();
    let _ = writeln!(out, "{text}");
    let _ = out.flush();
}

/// One JSON line on stdout. serde escapes C0 controls already; DEL, C1 and the
/// Unicode line separators it leaves raw are written as `\u` escapes too, so that the
/// line stays valid JSON and inert on a terminal.
fn json_line(value: &Value) {
    let text = value.to_string();
    let mut out = String::with_capacity(text.len());
    for c in text.chars() {
        if shown(c.encode_utf8(&mut [0; 4])).len() > c.len_utf8() {
            out += &format!("\\u{:04x}", c as u32);
        } else {
            out.push(c);
        }
    }
    raw_line(&out);
}

/// The most bytes of one progress line: room for two long paths and an error.
const LINE_CAP: usize = 16 << 10;

fn shown(text: &str) -> std::borrow::Cow<'_, str> {
    illum::error::escaped_within(text, LINE_CAP)
}

/// One line on stderr, escaped like [`line`].
pub fn log(text: &str) {
    let _ = writeln!(std::io::stderr().lock(), "{}", shown(text));
}

fn job_json(event: &str, j: &Job) -> serde_json::Map<String, Value> {
    let mut m = serde_json::Map::new();
    m.insert("event".into(), json!(event));
    m.insert("index".into(), json!(j.index));
    m.insert("frame".into(), json!(j.frame));
    m.insert("input".into(), json!(j.input.to_string_lossy()));
    m.insert("output".into(), json!(j.output.to_string_lossy()));
    m
}

impl Progress {
    pub fn new(mode: Mode, total: usize) -> Progress {
        let mode = match mode {
            Mode::Auto if std::io::stderr().is_terminal() => Mode::Auto,
            Mode::Auto => Mode::Human,
            m => m,
        };
        let bar = (mode == Mode::Auto).then(|| {
            let bar = ProgressBar::new(total as u64);
            bar.set_style(
                ProgressStyle::with_template("{bar:40} {pos}/{len} frames, {rate}, eta {eta}")
                    .expect("a valid template")
                    .with_key(
                        "rate",
                        |s: &indicatif::ProgressState, w: &mut dyn std::fmt::Write| {
                            let _ = write!(w, "{:.1} frames/s", s.per_sec());
                        },
                    ),
            );
            bar
        });
        Progress {
            mode,
            bar,
            total,
            counts: Mutex::new(Counts {
                done: 0,
                skipped: 0,
                failed: 0,
            }),
            start: Instant::now(),
        }
    }

    fn human(&self, text: &str) {
        match &self.bar {
            Some(bar) => bar.println(shown(text)),
            None => log(text),
        }
    }

    /// The first line: host, version, device, the assignment and the frames.
    pub fn start(&self, s: &Start) {
        let version = env!("CARGO_PKG_VERSION");
        let task = s
            .task
            .map(|t| format!("task {} of {} ({})", t.index, t.count, t.source));
        match self.mode {
            Mode::Json => json_line(&json!({
                "event": "start",
                "host": s.host,
                "version": version,
                "device": {"name": s.device_name, "uuid": s.device_uuid, "driver": s.device_driver},
                "assignment": s.assignment,
                "task": s.task.map(|t| json!({"index": t.index, "count": t.count, "source": t.source})),
                "frames": s.frames,
                "total": s.total,
            })),
            Mode::None => {}
            _ => {
                let text = format!(
                    "illum {version} on {}: device {} (uuid {}, driver {}){}; {}frames {} ({} in all)",
                    s.host,
                    s.device_name,
                    s.device_uuid.unwrap_or("none"),
                    s.device_driver,
                    s.assignment
                        .as_ref()
                        .map_or(String::new(), |a| format!(", assigned by {a}")),
                    task.map_or(String::new(), |t| format!("{t}: ")),
                    s.frames,
                    s.total
                );
                if self.mode == Mode::Openjd {
                    line(&format!("openjd_status: {text}"));
                } else {
                    self.human(&text);
                }
            }
        }
    }

    /// Counts an event and returns the number of frames accounted for so far.
    fn count(&self, f: impl FnOnce(&mut Counts)) -> usize {
        let mut c = self.counts.lock().expect("progress counts");
        f(&mut c);
        c.done + c.skipped + c.failed
    }

    fn percent(&self, n: usize) -> String {
        format!("{:.1}", 100.0 * n as f64 / self.total.max(1) as f64)
    }

    pub fn skip(&self, j: &Job) {
        let n = self.count(|c| c.skipped += 1);
        match self.mode {
            Mode::Json => {
                let mut m = job_json("skip", j);
                m.insert("reason".into(), json!("output exists"));
                json_line(&Value::Object(m));
            }
            Mode::Openjd => line(&format!("openjd_progress: {}", self.percent(n))),
            Mode::None => {}
            _ => self.tick(&format!(
                "[{n}/{}] {}: skipped, {} exists",
                self.total,
                j.name(),
                j.output.display()
            )),
        }
    }

    pub fn frame(&self, j: &Job, ms: f64) {
        let n = self.count(|c| c.done += 1);
        match self.mode {
            Mode::Json => {
                let mut m = job_json("frame", j);
                m.insert("ms".into(), json!((ms * 1e3).round() / 1e3));
                json_line(&Value::Object(m));
            }
            Mode::Openjd => {
                line(&format!(
                    "openjd_status: {} -> {} ({ms:.1} ms)",
                    j.name(),
                    j.output.display()
                ));
                line(&format!("openjd_progress: {}", self.percent(n)));
            }
            Mode::None => {}
            _ => {
                let elapsed = self.start.elapsed().as_secs_f64();
                let eta = elapsed / n as f64 * (self.total - n) as f64;
                self.tick(&format!(
                    "[{n}/{}] {} -> {} ({ms:.1} ms shading; {elapsed:.1} s elapsed, ~{eta:.0} s left)",
                    self.total,
                    j.name(),
                    j.output.display()
                ));
            }
        }
    }

    pub fn fail(&self, j: &Job, error: &str, code: u8) {
        let n = self.count(|c| c.failed += 1);
        match self.mode {
            Mode::Json => {
                let mut m = job_json("fail", j);
                m.insert("error".into(), json!(error));
                m.insert("exit_code".into(), json!(code));
                json_line(&Value::Object(m));
                // stdout belongs to the driver; the log gets the error too.
                log(&format!("illum: {}: {error}", j.name()));
            }
            Mode::Openjd => {
                line(&format!("openjd_fail: {}: {error}", j.name()));
                line(&format!("openjd_progress: {}", self.percent(n)));
            }
            // Failures are errors: shown even with `none`.
            Mode::None => log(&format!("illum: {}: {error}", j.name())),
            _ => {
                self.human(&format!("[{n}/{}] {}: {error}", self.total, j.name()));
                if let Some(bar) = &self.bar {
                    bar.inc(1);
                }
            }
        }
    }

    fn tick(&self, text: &str) {
        match &self.bar {
            Some(bar) => bar.inc(1),
            None => log(text),
        }
    }

    /// The last line; `interrupted` names the signal that stopped the run.
    pub fn end(&self, code: u8, interrupted: Option<&str>) {
        if let Some(bar) = &self.bar {
            bar.finish_and_clear();
        }
        let c = self.counts.lock().expect("progress counts");
        let secs = self.start.elapsed().as_secs_f64();
        let summary = format!(
            "batch: {} shaded, {} skipped, {} failed of {} frames in {secs:.2} s{}; exit {code}",
            c.done,
            c.skipped,
            c.failed,
            self.total,
            interrupted.map_or(String::new(), |s| format!(", stopped by {s}"))
        );
        match self.mode {
            Mode::Json => json_line(&json!({
                "event": "end",
                "done": c.done,
                "skipped": c.skipped,
                "failed": c.failed,
                "total": self.total,
                "ms": (secs * 1e6).round() / 1e3,
                "interrupted": interrupted,
                "exit_code": code,
            })),
            Mode::Openjd => line(&format!("openjd_status: {summary}")),
            Mode::None => {}
            _ => line(&summary),
        }
    }
}
