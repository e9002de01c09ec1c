//! Scoped threads the system may refuse. Under `ulimit -v` or `ulimit -u` a thread
//! cannot start (its stack is not mapped), and `std::thread::Scope::spawn` panics.
//! Every parallel loop of the library splits work that is just as right done on one
//! thread, so a thread that cannot start is not an error: its work runs on the
//! calling thread, later and slower, with the same result.

use std::sync::{Arc, Mutex};
use std::thread::{Scope, ScopedJoinHandle};

/// Work started by [`spawn`]: on its own thread, or already done on the caller's.
#[must_use = "join the task: a thread that panicked before it took its work leaves the \
              work to the join"]
pub(crate) enum Task<'scope, T, F> {
    /// The thread and the work it takes when it starts (still there if it never did).
    Running(ScopedJoinHandle<'scope, Option<T>>, Arc<Mutex<Option<F>>>),
    Done(T),
}

impl<T, F: FnOnce() -> T> Task<'_, T, F> {
    /// The work's result. A panic in the work is a bug and goes on as that panic. A
    /// thread that panicked before it took its work did not start it (Rust's runtime
    /// panics in a new thread whose signal stack it cannot map, which a `ulimit -v`
    /// near the process's size causes), and the work runs here.
    pub(crate) fn join(self) -> T {
        match self {
            Task::Done(value) => value,
            Task::Running(handle, slot) => match handle.join() {
                Ok(Some(value)) => value,
                // The caller takes the work only where the thread did not start.
                Ok(None) => unreachable!("a started thread found its work taken"),
                Err(panic) => match take(&slot) {
                    Some(work) => work(),
                    None => std::panic::resume_unwind(panic),
                },
            },
        }
    }
}

/// Joins every task of `tasks`, for work whose results are written in place.
pub(crate) fn join_all<'scope, T, F: FnOnce() -> T>(
    tasks: impl IntoIterator<Item = Task<'scope, T, F>>,
) {
    for task in tasks {
        task.join();
    }
}

fn take<F>(slot: &Mutex<Option<F>>) -> Option<F> {
    slot.lock().unwrap_or_else(|p| p.into_inner()).take()
}

/// Runs `work` on a new thread of `scope`, or here and now when the system refuses
/// one. Join it with [`Task::join`] or [`join_all`] before the scope ends: the scope's
/// own join would turn a thread that failed at its start into a panic.
pub(crate) fn spawn<'scope, 'env, T, F>(
    scope: &'scope Scope<'scope, 'env>,
    work: F,
) -> Task<'scope, T, F>
where
    T: Send + 'scope,
    F: FnOnce() -> T + Send + 'scope,
{
    // Shared so that the work survives a refused start: the closure given to the
    // thread is dropped then, and with it only its handle on the work.
    let slot = Arc::new(Mutex::new(Some(work)));
    let theirs = Arc::clone(&slot);
    let started =
        std::thread::Builder::new().spawn_scoped(scope, move || take(&theirs).map(|work| work()));
    match started {
        Ok(handle) => Task::Running(handle, slot),
        Err(_) => match take(&slot) {
            Some(work) => Task::Done(work()),
            None => unreachable!("a thread that did not start took its work"),
        },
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
