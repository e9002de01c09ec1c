//! SIGINT and SIGTERM: a scheduler's cancel or time limit, or Ctrl-C.
//!
//! The handler only wakes a thread (signal-hook's self-pipe), so everything below runs
//! in ordinary thread context. Commands that shade one image stop at once: the
//! temporary files are removed and the process exits 128 + signal. `batch` asks for a
//! graceful stop instead: it takes no new frame and returns on its own, and a watchdog
//! exits for it if the frame in flight takes longer than [`GRACE`] — schedulers send
//! SIGKILL 30 s after SIGTERM (Slurm's `KillWait`, Kubernetes' grace period), and a
//! killed process cannot clean up.

use std::sync::atomic::{AtomicBool, AtomicI32, Ordering::SeqCst};
use std::time::Duration;

use signal_hook::consts::{SIGINT, SIGTERM};
use signal_hook::iterator::Signals;

/// How long a graceful stop may take before the watchdog exits.
pub const GRACE: Duration = Duration::from_secs(10);

static RECEIVED: AtomicI32 = AtomicI32::new(0);
static GRACEFUL: AtomicBool = AtomicBool::new(false);

/// Starts listening. A failure to install (no threads, no pipe) leaves the default
/// disposition, which still ends the process.
///
/// SIGXFSZ (a write past `ulimit -f`) is ignored, so that the write fails with EFBIG
/// instead: an error the command reports and cleans up after (its temporary file
/// removed; exit 74 in `batch`, 2 elsewhere), not a death by signal that leaves the
/// temporary behind.
pub fn install() {
    #[cfg(unix)]
    // SAFETY: setting a signal's disposition to SIG_IGN installs no handler code.
    unsafe {
        libc::signal(libc::SIGXFSZ, libc::SIG_IGN);
    }
    let Ok(mut signals) = Signals::new([SIGINT, SIGTERM]) else {
        return;
    };
    let _ = std::thread::Builder::new()
        .name("signals".into())
        .spawn(move || {
            for signal in signals.forever() {
                let first = RECEIVED.compare_exchange(0, signal, SeqCst, SeqCst).is_ok();
                // A second signal means "now", as a second Ctrl-C does everywhere.
                if !first || !GRACEFUL.load(SeqCst) {
                    stop_now(signal);
                }
                // A watchdog that cannot start (no threads left) leaves the graceful
                // stop without its deadline; the scheduler's SIGKILL is still one.
                let _ = std::thread::Builder::new().spawn(move || {
                    std::thread::sleep(GRACE);
                    use std::io::Write;
                    let _ = writeln!(
                        std::io::stderr(),
                        "illum: the frame in flight did not finish within {} s of the signal; \
                         abandoning it",
                        GRACE.as_secs()
                    );
                    stop_now(signal);
                });
            }
        });
}

/// From now on a signal asks the command to stop by itself (see [`requested`]).
pub fn graceful() {
    GRACEFUL.store(true, SeqCst);
}

/// The signal received, if any.
pub fn requested() -> Option<i32> {
    match RECEIVED.load(SeqCst) {
        0 => None,
        s => Some(s),
    }
}

/// The exit status for `signal`: 130 for SIGINT, 143 for SIGTERM.
pub fn exit_code(signal: i32) -> u8 {
    (128 + signal) as u8
}

fn stop_now(signal: i32) -> ! {
    illum::io::remove_temporaries();
    std::process::exit(exit_code(signal).into());
}
