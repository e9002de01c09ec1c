//! Temporary names for atomic writes, the process-wide registry of live temporary
//! files, and the removal of ones a killed run left behind.
//!
//! A temporary name is `.<prefix>~<hash>.<pid>.<n>.illum-tmp`: at most 24 bytes of the
//! output's name (for people reading a directory listing), a 64-bit FNV-1a hash of the
//! whole name (so the name stays short for a 255-byte output name and still says which
//! output it belongs to), the writing process's id, and a per-process counter (so two
//! writes to one name from one process never share a file).
//!
//! The registry is a fixed array of slots, each a state and a NUL-terminated path in
//! static memory, so that [`remove_all`] touches only atomics and `unlink(2)`, both
//! async-signal-safe: a SIGINT/SIGTERM handler may call it. No allocation, no lock.

use std::cell::UnsafeCell;
use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, AtomicU64, AtomicU8, Ordering::SeqCst};
use std::sync::Mutex;

const SUFFIX: &str = ".illum-tmp";
const PREFIX_BYTES: usize = 24;
const SLOTS: usize = 64;
const PATH_BYTES: usize = 4096;

const FREE: u8 = 0;
/// Being filled in by its owner; the sweep skips it (the file does not exist yet: a
/// slot is filled before its file is created, and freed after it was renamed or
/// removed).
const BUSY: u8 = 1;
const LIVE: u8 = 2;
/// Being unlinked by [`remove_all`].
const SWEEPING: u8 = 3;

struct Slot {
    state: AtomicU8,
    path: UnsafeCell<[u8; PATH_BYTES]>,
}

// SAFETY: `path` is written only by the thread that moved `state` from FREE to BUSY,
// and read only by the thread that moved it from LIVE to SWEEPING; the SeqCst state
// transitions order those accesses.
unsafe impl Sync for Slot {}

static REGISTRY: [Slot; SLOTS] = [const {
    Slot {
        state: AtomicU8::new(FREE),
        path: UnsafeCell::new([0; PATH_BYTES]),
    }
}; SLOTS];

/// Set once [`remove_all`] ran: the process is going down, no new temporary file.
static CLOSED: AtomicBool = AtomicBool::new(false);
static COUNTER: AtomicU64 = AtomicU64::new(0);

/// A registered temporary file. Dropping it takes it off the registry; the owner
/// renames or removes the file first.
pub(crate) struct Registration(Option<usize>);

impl Drop for Registration {
    fn drop(&mut self) {
        if let Some(i) = self.0 {
            let slot = &REGISTRY[i];
            // If the sweep holds the slot it sets it FREE itself when done.
            let _ = slot.state.compare_exchange(LIVE, FREE, SeqCst, SeqCst);
        }
    }
}

/// Puts `path` on the registry before its file is created. `None` when the process is
/// shutting down (the caller must not create the file). A path that does not fit a
/// slot, or a full registry, gives a registration that the sweep cannot see: the next
/// run's stale-file removal still catches that file.
pub(crate) fn register(path: &Path) -> Option<Registration> {
    if CLOSED.load(SeqCst) {
        return None;
    }
    let absolute = std::path::absolute(path).unwrap_or_else(|_| path.to_path_buf());
    let bytes = absolute.as_os_str().as_encoded_bytes();
    if bytes.len() >= PATH_BYTES || bytes.contains(&0) {
        return Some(Registration(None));
    }
    for (i, slot) in REGISTRY.iter().enumerate() {
        if slot
            .state
            .compare_exchange(FREE, BUSY, SeqCst, SeqCst)
            .is_err()
        {
            continue;
        }
        // SAFETY: this thread moved the slot FREE → BUSY, so it alone touches `path`.
        let buffer = unsafe { &mut *slot.path.get() };
        buffer[..bytes.len()].copy_from_slice(bytes);
        buffer[bytes.len()] = 0;
        slot.state.store(LIVE, SeqCst);
        let registration = Registration(Some(i));
        // A sweep that started before the store above may have missed this slot.
        if CLOSED.load(SeqCst) {
            return None;
        }
        return Some(registration);
    }
    Some(Registration(None))
}

/// Removes every registered temporary file, and refuses new ones from then on.
/// Async-signal-safe: atomics and `unlink(2)` only.
pub(crate) fn remove_all() {
    CLOSED.store(true, SeqCst);
    for slot in &REGISTRY {
        if slot
            .state
            .compare_exchange(LIVE, SWEEPING, SeqCst, SeqCst)
            .is_err()
        {
            continue;
        }
        unlink(slot.path.get().cast::<u8>());
        slot.state.store(FREE, SeqCst);
    }
}

#[cfg(unix)]
fn unlink(path: *const u8) {
    // SAFETY: `path` points into a slot this thread holds (SWEEPING), NUL-terminated by
    // `register`.
    unsafe {
        libc::unlink(path.cast::<libc::c_char>());
    }
}

#[cfg(not(unix))]
fn unlink(path: *const u8) {
    // SAFETY: as above; outside Unix there is no signal context to be safe in.
    let bytes = unsafe { std::ffi::CStr::from_ptr(path.cast()) };
    if let Ok(s) = bytes.to_str() {
        let _ = std::fs::remove_file(s);
    }
}

fn fnv1a(bytes: &[u8]) -> u64 {
    bytes.iter().fold(0xcbf2_9ce4_8422_2325, |h, &b| {
        (h ^ u64::from(b)).wrapping_mul(0x0000_0100_0000_01b3)
    })
}

/// `.<prefix>~<hash>`: what every temporary name of one output name starts with.
fn tag(name: &std::ffi::OsStr) -> String {
    let lossy = name.to_string_lossy();
    let mut end = lossy.len().min(PREFIX_BYTES);
    while !lossy.is_char_boundary(end) {
        end -= 1;
    }
    format!(".{}~{:016x}", &lossy[..end], fnv1a(name.as_encoded_bytes()))
}

/// A fresh temporary name for `path` (which has a file name), in the same folder so
/// the rename is atomic.
pub(crate) fn fresh_name(path: &Path, name: &std::ffi::OsStr) -> PathBuf {
    let n = COUNTER.fetch_add(1, SeqCst);
    path.with_file_name(format!("{}.{}.{n}{SUFFIX}", tag(name), std::process::id()))
}

/// The pid in a temporary name of tag `tag`, or `None` when `file` is not one.
fn owner(file: &str, tag: &str) -> Option<u32> {
    let rest = file.strip_prefix(tag)?.strip_prefix('.')?;
    let rest = rest.strip_suffix(SUFFIX)?;
    let (pid, n) = rest.split_once('.')?;
    n.parse::<u64>().ok()?;
    pid.parse::<u32>().ok()
}

#[cfg(unix)]
fn alive(pid: u32) -> bool {
    let Ok(pid) = libc::pid_t::try_from(pid) else {
        return true;
    };
    if pid <= 0 {
        return true;
    }
    // SAFETY: signal 0 checks for existence and permission only; it sends nothing.
    let r = unsafe { libc::kill(pid, 0) };
    r == 0 || std::io::Error::last_os_error().raw_os_error() == Some(libc::EPERM)
}

#[cfg(not(unix))]
fn alive(_pid: u32) -> bool {
    // No portable check: never take another process's file.
    true
}

/// Stale temporary files per folder, by tag; filled by the first write into a folder.
type Scan = HashMap<PathBuf, HashMap<String, Vec<PathBuf>>>;
static SCANNED: Mutex<Option<Scan>> = Mutex::new(None);

/// Removes the temporary files of `path`'s name that no live process owns: those a
/// killed run left behind. A file whose pid is alive is left alone, even if that pid
/// now belongs to another program; a later run removes it once that process is gone.
/// Each folder is listed once per process, so a batch of many frames into one folder
/// does not list it per frame. Earlier versions' `.NAME.illum-tmp-PID` files count too.
pub(crate) fn remove_stale(path: &Path, name: &std::ffi::OsStr) {
    let dir = match path.parent() {
        Some(d) if !d.as_os_str().is_empty() => d.to_path_buf(),
        _ => PathBuf::from("."),
    };
    let dir = std::path::absolute(&dir).unwrap_or(dir);
    let tag = tag(name);
    let stale = {
        let Ok(mut guard) = SCANNED.lock() else {
            return;
        };
        let scans = guard.get_or_insert_with(HashMap::new);
        let by_tag = scans.entry(dir.clone()).or_insert_with(|| scan(&dir));
        by_tag.remove(&tag).unwrap_or_default()
    };
    for file in stale {
        let _ = std::fs::remove_file(file);
    }
}

fn scan(dir: &Path) -> HashMap<String, Vec<PathBuf>> {
    let mut found: HashMap<String, Vec<PathBuf>> = HashMap::new();
    let Ok(entries) = std::fs::read_dir(dir) else {
        return found;
    };
    let me = std::process::id();
    for entry in entries.flatten() {
        let file = entry.file_name();
        let Some((tag, pid)) = file.to_str().and_then(parse) else {
            continue;
        };
        // This process's own files are live (pid reuse aside, which the counter and
        // the exclusive create survive); another's are stale once it is gone.
        if pid != me && !alive(pid) {
            found.entry(tag).or_default().push(entry.path());
        }
    }
    found
}

/// The tag and pid of a temporary file's name: `.<prefix>~<hash>.<pid>.<n>.illum-tmp`,
/// or `.<name>.illum-tmp-<pid>` as earlier versions named it.
fn parse(file: &str) -> Option<(String, u32)> {
    if let Some(rest) = file.strip_suffix(SUFFIX) {
        // The tag is everything before the last two dots.
        let mut parts = rest.rsplitn(3, '.');
        let (Some(_), Some(_), Some(tag)) = (parts.next(), parts.next(), parts.next()) else {
            return None;
        };
        return owner(file, tag).map(|pid| (tag.to_string(), pid));
    }
    let (head, pid) = file.rsplit_once(".illum-tmp-")?;
    let name = head.strip_prefix('.')?;
    let pid = pid.parse::<u32>().ok()?;
    Some((tag(std::ffi::OsStr::new(name)), pid))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_temporary_name_parses_back_to_its_owner() {
        let name = std::ffi::OsStr::new("frame.0001.exr");
        let tmp = fresh_name(Path::new("out/frame.0001.exr"), name);
        let file = tmp.file_name().unwrap().to_str().unwrap();
        assert_eq!(owner(file, &tag(name)), Some(std::process::id()));
        assert_eq!(
            owner(file, &tag(std::ffi::OsStr::new("frame.0002.exr"))),
            None
        );
    }

    #[test]
    fn a_254_byte_name_gives_a_short_temporary_name() {
        let long = "é".repeat(100) + &"x".repeat(54);
        assert_eq!(long.len(), 254);
        let tmp = fresh_name(Path::new(&long), std::ffi::OsStr::new(&long));
        let len = tmp.file_name().unwrap().len();
        assert!(len < 80, "{len}");
    }

    #[test]
    fn both_name_forms_parse() {
        let name = std::ffi::OsStr::new("a.exr");
        let file = format!("{}.77.3{SUFFIX}", tag(name));
        assert_eq!(parse(&file), Some((tag(name), 77)));
        assert_eq!(parse(".a.exr.illum-tmp-77"), Some((tag(name), 77)));
        assert_eq!(parse("a.exr"), None);
        assert_eq!(parse(".a.exr.illum-tmp-x"), None);
    }

    #[test]
    fn only_files_of_dead_processes_are_stale() {
        let dir = std::env::temp_dir().join(format!("illum-stale-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let name = std::ffi::OsStr::new("out.exr");
        let mut child = std::process::Command::new("true").spawn().unwrap();
        let dead = child.id();
        child.wait().unwrap();
        let mut sleeper = std::process::Command::new("sleep")
            .arg("30")
            .spawn()
            .unwrap();
        let live = sleeper.id();
        let make = |file: String| {
            let p = dir.join(file);
            std::fs::write(&p, b"x").unwrap();
            p
        };
        let stale_new = make(format!("{}.{dead}.0{SUFFIX}", tag(name)));
        let stale_old = make(format!(".out.exr.illum-tmp-{dead}"));
        let live_new = make(format!("{}.{live}.0{SUFFIX}", tag(name)));
        let other = make(format!(
            "{}.{dead}.0{SUFFIX}",
            tag(std::ffi::OsStr::new("b.exr"))
        ));
        remove_stale(&dir.join(name), name);
        let _ = sleeper.kill();
        let _ = sleeper.wait();
        assert!(!stale_new.exists() && !stale_old.exists());
        assert!(
            live_new.exists(),
            "a live process's temporary file was removed"
        );
        assert!(other.exists(), "another name's file was removed");
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
