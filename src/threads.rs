//! Scoped threads the system may refuse. Under `ulimit -v` or `ulimit -u` a thread
//! cannot start (its stack is not mapped), and `std::thread::Scope::spawn` panics.
//! Every parallel loop of the library splits work that is just as right done on one
//! thread, so a thread that cannot start is not an error: its work runs on the
//! calling thread, later and slower, with the same result.

use std::sync::{Arc, Mutex};
use std::thread::{Scope, ScopedJoinHandle};

/// Work started by [`spawn`]: on its own thread, or already done on the caller's.
pub(crate) enum Task<'scope, T> {
    Running(ScopedJoinHandle<'scope, Option<T>>),
    Done(T),
}

impl<T> Task<'_, T> {
    /// The work's result. A panic in it is a bug and goes on as that panic.
    pub(crate) fn join(self) -> T {
        match self {
            Task::Done(value) => value,
            Task::Running(handle) => match handle.join() {
                Ok(Some(value)) => value,
                // The caller takes the work only where the thread did not start.
                Ok(None) => unreachable!("a started thread found its work taken"),
                Err(panic) => std::panic::resume_unwind(panic),
            },
        }
    }
}

/// Runs `work` on a new thread of `scope`, or here and now when the system refuses
/// one. Join it with [`Task::join`] (or let the scope join it).
pub(crate) fn spawn<'scope, 'env, T, F>(
    scope: &'scope Scope<'scope, 'env>,
    work: F,
) -> Task<'scope, T>
where
    T: Send + 'scope,
    F: FnOnce() -> T + Send + 'scope,
{
    // Shared so that the work survives a refused start: the closure given to the
    // thread is dropped then, and with it only its handle on the work.
    let slot = Arc::new(Mutex::new(Some(work)));
    let theirs = Arc::clone(&slot);
    let started = std::thread::Builder::new().spawn_scoped(scope, move || {
        let work = theirs.lock().unwrap_or_else(|p| p.into_inner()).take();
        work.map(|work| work())
    });
    match started {
        Ok(handle) => Task::Running(handle),
        Err(_) => {
            let work = slot.lock().unwrap_or_else(|p| p.into_inner()).take();
            match work {
                Some(work) => Task::Done(work()),
                None => unreachable!("a thread that did not start took its work"),
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn work_runs_once_on_a_thread_or_here() {
        let data = [1u64, 2, 3, 4];
        let total: u64 = std::thread::scope(|s| {
            let tasks: Vec<_> = data
                .chunks(1)
                .map(|c| spawn(s, move || c.iter().sum::<u64>()))
                .collect();
            tasks.into_iter().map(Task::join).sum()
        });
        assert_eq!(total, 10);
    }
}
