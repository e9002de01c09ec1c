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
        // illum's errors already end with their cause; anyhow's chain would repeat it.
        let message = match e.downcast_ref::<illum::Error>() {
            Some(ie) => ie.to_string(),
            None => format!("{e:#}"),
        };
        progress.fail(j, &message, f.code());
        let mut w = worst.lock().expect("worst failure");
        *w = (*w).max(Some(f));
        if f.stops_the_run() {
            abort.store(true, SeqCst);
        }
    };
    std::thread::scope(|s| {
        let (read_tx, read_rx) = sync_channel::<(usize, illum::Result<GBuffer>)>(2);
        let (write_tx, write_rx) = sync_channel::<(usize, Image, f64)>(2);
        s.spawn(move || {
            for (k, j) in jobs.iter().enumerate() {
                if stop() {
                    break;
                }
                if read_tx
                    .send((
                        k,
                        io::exr::read_gbuffer_for(&j.input, layer, read, &required),
                    ))
                    .is_err()
                {
                    break;
                }
            }
        });
        s.spawn(move || {
            let mut made: HashSet<PathBuf> = HashSet::new();
            for (k, image, ms) in write_rx {
                let j = &jobs[k];
                match write(j, &image, &mut made) {
                    Ok(()) => progress.frame(j, ms),
                    Err(e) => fail(j, &e, Failure::Output),
                }
            }
        });
        for (k, gbuffer) in read_rx {
            if stop() {
                break;
            }
            let j = &r.jobs[k];
            let g = match gbuffer {
                Ok(g) => g,
                Err(e) => {
                    fail(j, &e.into(), Failure::BadInput);
                    continue;
                }
            };
            let t = Instant::now();
            match shade(r.backend, r.scene, &g, r.full) {
                Ok(image) => {
                    let ms = t.elapsed().as_secs_f64() * 1e3;
                    if write_tx.send((k, image, ms)).is_err() {
                        break;
                    }
                }
                Err(e) => fail(j, &e, outcome::of_shading(&e)),
            }
        }
        drop(write_tx);
    });
    worst.into_inner().expect("worst failure")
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
