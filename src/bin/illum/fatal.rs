//! The process's last words where Rust's runtime would abort or print a panic over
//! several lines: running out of memory (an allocation that fails aborts, by Rust's
//! rules, with "memory allocation of N bytes failed") and panics, which are bugs.
//!
//! Both end as one line on stderr, like every other error of the command line. Out
//! of memory also removes the run's temporary files (async-signal-safe: the allocator
//! may have failed anywhere, with any lock held) and exits with [`out_of_memory_exits`]'s
//! status: 2, or 75 in `batch`, where it means "retry, elsewhere or later".
//!
//! The one `unsafe` here is the allocator: it forwards every call to the system's
//! allocator unchanged and acts only on a null result.

use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicU8, Ordering::Relaxed};

static OUT_OF_MEMORY_EXIT: AtomicU8 = AtomicU8::new(2);

/// The exit status for running out of memory from now on.
pub fn out_of_memory_exits(code: u8) {
    OUT_OF_MEMORY_EXIT.store(code, Relaxed);
}

/// The system allocator, with an out-of-memory exit instead of an abort.
pub struct Allocator;

// SAFETY: every method forwards its arguments to `System`, whose contract is the
// caller's, and returns what it returned; a null result never returns (the process
// exits).
unsafe impl GlobalAlloc for Allocator {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        // SAFETY: the caller upholds `GlobalAlloc::alloc`'s contract, which is System's.
        let p = unsafe { System.alloc(layout) };
        if p.is_null() {
            out_of_memory(layout.size());
        }
        p
    }

    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        // SAFETY: as for `alloc`.
        let p = unsafe { System.alloc_zeroed(layout) };
        if p.is_null() {
            out_of_memory(layout.size());
        }
        p
    }

    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: `ptr` came from this allocator, that is from System, with `layout`.
        unsafe { System.dealloc(ptr, layout) }
    }

    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        // SAFETY: `ptr` came from System with `layout`; the caller upholds the rest.
        let p = unsafe { System.realloc(ptr, layout, new_size) };
        if p.is_null() {
            out_of_memory(new_size);
        }
        p
    }
}

/// Removes the temporaries, prints one line and exits, allocating nothing.
fn out_of_memory(bytes: usize) -> ! {
    illum::io::remove_temporaries();
    let mut line = [0u8; 160];
    let mut at = 0;
    let mut put = |b: &[u8]| {
        let n = b.len().min(line.len() - at);
        line[at..at + n].copy_from_slice(&b[..n]);
        at += n;
    };
    put(b"illum: error: out of memory: an allocation of ");
    let mut digits = [0u8; 20];
    let mut k = digits.len();
    let mut n = bytes;
    loop {
        k -= 1;
        digits[k] = b'0' + (n % 10) as u8;
        n /= 10;
        if n == 0 {
            break;
        }
    }
    put(&digits[k..]);
    put(b" bytes failed (a memory limit such as ulimit -v, or the machine's memory)\n");
    // SAFETY: write(2) of a buffer on this stack and _exit(2) are async-signal-safe
    // and allocate nothing; nothing runs after _exit.
    unsafe {
        libc::write(2, line.as_ptr().cast(), at);
        libc::_exit(i32::from(OUT_OF_MEMORY_EXIT.load(Relaxed)));
    }
}

/// What Rust's runtime panics with when it cannot map a new thread's signal stack,
/// before the thread's work begins; the library and `common::Opening` run that work
/// on the caller's thread instead, so it is not a failure of the command.
const NO_SIGNAL_STACK: &str = "failed to allocate an alternative stack";

/// Panics as one escaped line (`RUST_BACKTRACE` set: Rust's own report, for
/// whoever debugs); the runtime's recovered [`NO_SIGNAL_STACK`] panic not at all.
pub fn install_panic_hook() {
    let rusts_own = std::env::var_os("RUST_BACKTRACE")
        .is_some()
        .then(std::panic::take_hook);
    std::panic::set_hook(Box::new(move |info| {
        let payload = info.payload();
        let message = payload
            .downcast_ref::<&str>()
            .copied()
            .or_else(|| payload.downcast_ref::<String>().map(String::as_str))
            .unwrap_or("a panic");
        if message.starts_with(NO_SIGNAL_STACK) {
            return;
        }
        if let Some(hook) = &rusts_own {
            return hook(info);
        }
        let at = info
            .location()
            .map_or(String::new(), |l| format!(" at {}:{}", l.file(), l.line()));
        let text = format!("internal error (a bug in illum): {message}{at}");
        use std::io::Write;
        let _ = writeln!(
            std::io::stderr(),
            "illum: error: {}",
            illum::error::escaped_within(&text, illum::error::TEXT_CAP)
        );
    }));
}
