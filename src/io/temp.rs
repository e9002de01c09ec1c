//! Temporary names for atomic writes, the process-wide registry of live temporary
//! files, and the removal of ones a killed run left behind.
//!
//! A temporary name is `.<prefix>~<hash>.<pid>@<ns>.<n>.illum-tmp`: at most 24 bytes
//! of the output's name (for people reading a directory listing), a 64-bit FNV-1a hash
//! of the whole name (so the name stays short for a 255-byte output name and still
//! says which output it belongs to), the writing process's id and its PID namespace
//! (in hex: a hash of the machine's boot id and the namespace's inode, so that two
//! machines sharing a volume never look like one namespace; 0 when unknown), and a
//! per-process counter (so two writes to one name from one process never share a
//! file).
//!
//! Staleness is decided by a lock the kernel releases: the writer holds
//! `flock(LOCK_EX)` on its temporary file from just after creating it until it was
//! renamed or removed, and dies holding it at worst, which the kernel then drops. The
//! sweep removes a temporary file only when it can take that lock itself without
//! waiting (`LOCK_NB`), so a live writer's file is never taken, whatever PID namespace
//! (container, pod) either side runs in. The instant between the writer's create and
//! its lock is closed by a second condition: the file must also be older than
//! [`STALE_AFTER`] (by its modification time), or name a process of this very PID
//! namespace that is gone. PID liveness alone never decides; names of earlier
//! versions (no namespace, no lock) are still taken only once their pid is gone.
//!
//! The registry is a fixed array of slots, each a state and a NUL-terminated path in
//! static memory, so that [`remove_all`] touches only atomics and `unlink(2)`, both
//! async-signal-safe: a SIGINT/SIGTERM handler may call it. No allocation, no lock.

use std::cell::UnsafeCell;
use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, AtomicU64, AtomicU8, Ordering::SeqCst};
use std::sync::Mutex;
use std::time::Duration;

const SUFFIX: &str = ".illum-tmp";
const PREFIX_BYTES: usize = 24;
const SLOTS: usize = 64;
const PATH_BYTES: usize = 4096;

/// How old an unlocked temporary file of another PID namespace must be before the
/// sweep takes it: far longer than a create and a `flock` take, and short enough that
/// a killed pod's leftovers go with the next run.
pub(crate) const STALE_AFTER: Duration = Duration::from_secs(10);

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
    path.with_file_name(format!(
        "{}.{}@{:x}.{n}{SUFFIX}",
        tag(name),
        std::process::id(),
        pid_namespace()
    ))
}

/// Who wrote a temporary file: its pid, and its PID namespace when the name says
/// (`None` for earlier versions' names; `Some(0)` for a writer that could not tell).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
struct Owner {
    pid: u32,
    namespace: Option<u64>,
}

/// The owner in a temporary name of tag `tag`, or `None` when `file` is not one.
fn owner(file: &str, tag: &str) -> Option<Owner> {
    let rest = file.strip_prefix(tag)?.strip_prefix('.')?;
    let rest = rest.strip_suffix(SUFFIX)?;
    let (who, n) = rest.split_once('.')?;
    n.parse::<u64>().ok()?;
    let (pid, namespace) = match who.split_once('@') {
        Some((pid, ns)) => (pid, Some(u64::from_str_radix(ns, 16).ok()?)),
        None => (who, None),
    };
    Some(Owner {
        pid: pid.parse::<u32>().ok()?,
        namespace,
    })
}

/// This process's PID namespace on this machine since its boot: a hash of the boot id
/// and of what `/proc/self/ns/pid` names (`pid:[4026531836]`, the same on every
/// machine for the initial namespace), or 0 when either cannot be read.
fn pid_namespace() -> u64 {
    static NAMESPACE: std::sync::OnceLock<u64> = std::sync::OnceLock::new();
    *NAMESPACE.get_or_init(|| {
        let boot = std::fs::read("/proc/sys/kernel/random/boot_id");
        let ns = std::fs::read_link("/proc/self/ns/pid");
        match (boot, ns) {
            (Ok(mut boot), Ok(ns)) => {
                boot.extend_from_slice(ns.as_os_str().as_encoded_bytes());
                fnv1a(&boot).max(1)
            }
            _ => 0,
        }
    })
}

/// Takes the writer's lock on a temporary file it just created, for as long as `file`
/// stays open (the kernel drops it when the process dies).
#[cfg(unix)]
pub(crate) fn lock(file: &std::fs::File) -> std::io::Result<()> {
    use std::os::fd::AsRawFd;
    loop {
        // SAFETY: flock on a file descriptor this process owns.
        if unsafe { libc::flock(file.as_raw_fd(), libc::LOCK_EX) } == 0 {
            return Ok(());
        }
        let e = std::io::Error::last_os_error();
        if e.kind() != std::io::ErrorKind::Interrupted {
            return Err(e);
        }
    }
}

#[cfg(not(unix))]
pub(crate) fn lock(_file: &std::fs::File) -> std::io::Result<()> {
    Ok(())
}

/// Whether another process holds `path`'s lock; an error opening or locking counts as
/// held, so what cannot be checked is left alone. On `false` the lock is this
/// process's until the returned file is dropped.
#[cfg(unix)]
fn try_take(path: &Path) -> Option<std::fs::File> {
    use std::os::fd::AsRawFd;
    // Open for writing (nothing is written): over NFS, flock is a POSIX lock, and an
    // exclusive one needs a descriptor open for writing.
    let file = std::fs::OpenOptions::new().write(true).open(path).ok()?;
    // SAFETY: flock on a file descriptor this process owns.
    let r = unsafe { libc::flock(file.as_raw_fd(), libc::LOCK_EX | libc::LOCK_NB) };
    (r == 0).then_some(file)
}

#[cfg(not(unix))]
fn try_take(_path: &Path) -> Option<std::fs::File> {
    None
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
type Scan = HashMap<PathBuf, HashMap<String, Vec<(PathBuf, Owner)>>>;
static SCANNED: Mutex<Option<Scan>> = Mutex::new(None);

/// Removes the temporary files of `path`'s name that no live writer holds: those a
/// killed run left behind (see the module's text for the rule). Each folder is listed once per process, so a batch of many frames into one folder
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
    for (file, owner) in stale {
        // The lock is held across the unlink, so no writer can take the file between
        // the check and the removal.
        let Some(_held) = try_take(&file) else {
            continue;
        };
        if is_stale(&file, owner) {
            let _ = std::fs::remove_file(&file);
        }
    }
}

/// For an unlocked temporary file: whether its writer is surely gone, not just before
/// its `flock`.
fn is_stale(file: &Path, owner: Owner) -> bool {
    let dead_here = || owner.pid != std::process::id() && !alive(owner.pid);
    match owner.namespace {
        // An earlier version's name: it took no lock, so only its pid can tell.
        None => dead_here(),
        Some(ns) => {
            let old = std::fs::symlink_metadata(file)
                .and_then(|m| m.modified())
                .ok()
                .and_then(|t| t.elapsed().ok())
                .is_some_and(|age| age >= STALE_AFTER);
            old || (ns != 0 && ns == pid_namespace() && dead_here())
        }
    }
}

/// The temporary files in `dir`, by tag: candidates, each decided when its name is
/// next written (see [`remove_stale`]).
fn scan(dir: &Path) -> HashMap<String, Vec<(PathBuf, Owner)>> {
    let mut found: HashMap<String, Vec<(PathBuf, Owner)>> = HashMap::new();
    let Ok(entries) = std::fs::read_dir(dir) else {
        return found;
    };
    for entry in entries.flatten() {
        let file = entry.file_name();
        let Some((tag, owner)) = file.to_str().and_then(parse) else {
            continue;
        };
        found.entry(tag).or_default().push((entry.path(), owner));
    }
    found
}

/// The tag and owner of a temporary file's name:
/// `.<prefix>~<hash>.<pid>@<ns>.<n>.illum-tmp`, `.<prefix>~<hash>.<pid>.<n>.illum-tmp`,
/// or `.<name>.illum-tmp-<pid>` as earlier versions named it.
fn parse(file: &str) -> Option<(String, Owner)> {
    if let Some(rest) = file.strip_suffix(SUFFIX) {
        // The tag is everything before the last two dots.
        let mut parts = rest.rsplitn(3, '.');
        let (Some(_), Some(_), Some(tag)) = (parts.next(), parts.next(), parts.next()) else {
            return None;
        };
        return owner(file, tag).map(|o| (tag.to_string(), o));
    }
    let (head, pid) = file.rsplit_once(".illum-tmp-")?;
    let name = head.strip_prefix('.')?;
    let pid = pid.parse::<u32>().ok()?;
    let owner = Owner {
        pid,
        namespace: None,
    };
    Some((tag(std::ffi::OsStr::new(name)), owner))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_temporary_name_parses_back_to_its_owner() {
        let name = std::ffi::OsStr::new("frame.0001.exr");
        let tmp = fresh_name(Path::new("out/frame.0001.exr"), name);
        let file = tmp.file_name().unwrap().to_str().unwrap();
        assert_eq!(
            owner(file, &tag(name)).map(|o| o.pid),
            Some(std::process::id())
        );
        assert_eq!(
            owner(file, &tag(name)).and_then(|o| o.namespace),
            Some(pid_namespace())
        );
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
        let old = |pid| Owner {
            pid,
            namespace: None,
        };
        assert_eq!(parse(&file), Some((tag(name), old(77))));
        assert_eq!(parse(".a.exr.illum-tmp-77"), Some((tag(name), old(77))));
        let with_ns = format!("{}.77@f00d.3{SUFFIX}", tag(name));
        let owner = Owner {
            pid: 77,
            namespace: Some(0xf00d),
        };
        assert_eq!(parse(&with_ns), Some((tag(name), owner)));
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
