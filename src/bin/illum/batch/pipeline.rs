//! Three stages on three threads, joined by bounded queues: decode the next EXR, shade
//! the current frame, encode and write the previous one. The device, its pipelines and
//! the scene are made once.
//!
//! Stopping: a signal or a transient device failure stops the reader from taking new
//! frames and the shading stage from starting one; frames already shaded are still
//! written (a few milliseconds each), so nothing that was paid for is lost.

use std::collections::HashSet;
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering::SeqCst};
use std::sync::mpsc::sync_channel;
use std::sync::Mutex;
use std::time::Instant;

use anyhow::Result;

use illum::{io, Backend, GBuffer, Image, Plan, PlanOptions, Scene};

use super::jobs::Job;
use super::outcome::{self, Failure};
use super::progress::Progress;
use crate::interrupt;

fn shade(backend: &dyn Backend, scene: &Scene, g: &GBuffer, full: bool) -> Result<Image> {
    let plan = Plan::for_gbuffer(scene, g, PlanOptions::new().full(full))?;
    Ok(backend.shade(scene, g, &plan)?.image)
}

pub struct Run<'a> {
    pub scene: &'a Scene,
    pub backend: &'a dyn Backend,
    pub jobs: &'a [Job],
    pub progress: &'a Progress,
    pub layer: Option<&'a str>,
    /// The budget each frame's header is checked against.
    pub read: io::exr::ReadOptions,
    pub full: bool,
}

/// Shades every job, or until a signal or a transient failure; returns the worst
/// failure, if any.
pub fn run(r: &Run) -> Option<Failure> {
    // The backend stays on this thread (it need not be Sync); the others get what
    // they use.
    let (jobs, progress, layer, read) = (r.jobs, r.progress, r.layer, &r.read);
    let plan = PlanOptions::new().full(r.full);
    let required = |origin: &str, h: &_| Plan::check_header(r.scene, plan, origin, h);
    let abort = AtomicBool::new(false);
    let stop = || abort.load(SeqCst) || interrupt::requested().is_some();
    let worst = Mutex::new(None::<Failure>);
    let fail = |j: &Job, e: &anyhow::Error, f: Failure| {
        progress.fail(j, &crate::common::error_line(e), f.code());
        let mut w = worst.lock().expect("worst failure");
        *w = (*w).max(Some(f));
        if f.stops_the_run() {
            abort.store(true, SeqCst);
        }
    };
    let settled: Vec<AtomicBool> = jobs.iter().map(|_| AtomicBool::new(false)).collect();
    let read_one = |j: &Job| io::exr::read_gbuffer_for(&j.input, layer, read, &required);
    let write_one = |k: usize, image: &Image, ms: f64, made: &mut HashSet<PathBuf>| {
        let j = &jobs[k];
        match write(j, image, made) {
            Ok(()) => progress.frame(j, ms),
            Err(e) => fail(j, &e, Failure::Output),
        }
        settled[k].store(true, SeqCst);
    };
    // The shading stage: the image to write, or the frame's failure reported.
    let shade_one = |k: usize, gbuffer: illum::Result<GBuffer>| -> Option<(Image, f64)> {
        let j = &jobs[k];
        let outcome = match gbuffer {
            Err(e) => Err((e.into(), Failure::BadInput)),
            Ok(g) => {
                let t = Instant::now();
                match shade(r.backend, r.scene, &g, r.full) {
                    Ok(image) => Ok((image, t.elapsed().as_secs_f64() * 1e3)),
                    Err(e) => {
                        let f = outcome::of_shading(&e);
                        Err((e, f))
                    }
                }
            }
        };
        match outcome {
            Ok(done) => Some(done),
            Err((e, f)) => {
                fail(j, &e, f);
                settled[k].store(true, SeqCst);
                None
            }
        }
    };
    let staged = std::thread::scope(|s| {
        let (read_tx, read_rx) = sync_channel::<(usize, illum::Result<GBuffer>)>(2);
        let (write_tx, write_rx) = sync_channel::<(usize, Image, f64)>(2);
        let reader = Stage::start(s, "read", move || {
            for (k, j) in jobs.iter().enumerate() {
                if stop() || read_tx.send((k, read_one(j))).is_err() {
                    break;
                }
            }
        });
        let writer = Stage::start(s, "write", move || {
            let mut made: HashSet<PathBuf> = HashSet::new();
            for (k, image, ms) in write_rx {
                write_one(k, &image, ms, &mut made);
            }
        });
        if reader.is_some() && writer.is_some() {
            for (k, gbuffer) in read_rx.iter() {
                if stop() {
                    break;
                }
                if let Some((image, ms)) = shade_one(k, gbuffer) {
                    if write_tx.send((k, image, ms)).is_err() {
                        break;
                    }
                }
            }
        }
        drop((read_rx, write_tx));
        // Both joined here, not by the scope, which would panic for a stage that died
        // before it began.
        Stage::finish(reader) && Stage::finish(writer)
    });
    if !staged {
        // A stage had no thread: every frame not yet settled, one stage after another
        // on this thread, slower and with the same files.
        let mut made: HashSet<PathBuf> = HashSet::new();
        for (k, j) in jobs.iter().enumerate() {
            if stop() {
                break;
            }
            if settled[k].load(SeqCst) {
                continue;
            }
            if let Some((image, ms)) = shade_one(k, read_one(j)) {
                write_one(k, &image, ms, &mut made);
            }
        }
    }
    worst.into_inner().expect("worst failure")
}

/// A stage's thread, and whether its work began: Rust's runtime panics in a new
/// thread it cannot give a signal stack (a `ulimit -v` near the process's size)
/// before the work starts, and a thread may not start at all.
struct Stage<'scope> {
    thread: std::thread::ScopedJoinHandle<'scope, ()>,
    began: std::sync::Arc<AtomicBool>,
}

impl<'scope> Stage<'scope> {
    fn start<'env>(
        s: &'scope std::thread::Scope<'scope, 'env>,
        name: &str,
        work: impl FnOnce() + Send + 'scope,
    ) -> Option<Stage<'scope>> {
        let began = std::sync::Arc::new(AtomicBool::new(false));
        let flag = began.clone();
        let thread = std::thread::Builder::new()
            .name(name.into())
            .spawn_scoped(s, move || {
                flag.store(true, SeqCst);
                work();
            })
            .ok()?;
        Some(Stage { thread, began })
    }

    /// Whether the stage ran; a panic inside its work goes on as that panic.
    fn finish(stage: Option<Stage>) -> bool {
        let Some(stage) = stage else { return false };
        match stage.thread.join() {
            Ok(()) => true,
            Err(_) if !stage.began.load(SeqCst) => false,
            Err(panic) => std::panic::resume_unwind(panic),
        }
    }
}

/// Writes one output, making its folder first (once per folder).
fn write(j: &Job, image: &Image, made: &mut HashSet<PathBuf>) -> Result<()> {
    if let Some(dir) = j.output.parent().filter(|d| !d.as_os_str().is_empty()) {
        if !made.contains(dir) {
            std::fs::create_dir_all(dir).map_err(|source| illum::Error::Io {
                path: dir.into(),
                source,
            })?;
            made.insert(dir.to_path_buf());
        }
    }
    io::write_image(&j.output, image)?;
    Ok(())
}
