//! The fuzzing harness, on the stable toolchain: an in-process byte and token mutator
//! over the committed seed corpus (`fuzz/corpus/<target>/`), for the targets of
//! `fuzz/targets.rs` (the EXR reader, the scene parser, the glTF reader, and `shade`
//! end to end on the fast CPU backend).
//!
//! `cargo run --release --example fuzz -- SECONDS [TARGET]` (or `tools/run fuzz
//! SECONDS`) shares SECONDS among the targets. Each target runs in a worker process
//! watched by this one, so that every failure is caught and its input kept:
//! - a panic (the worker reports it and stops);
//! - an abort or a signal, including an allocation over the cap: the worker's
//!   allocator refuses any request that would take the live heap over
//!   [`MEMORY_CAP`], which aborts;
//! - a timeout: one input using more than [`INPUT_TIMEOUT`] of CPU time, or
//!   blocking for more than [`INPUT_BLOCKED`] of wall time. CPU time, not wall time,
//!   because a shared machine can stall a worker's file writes or take its core for
//!   seconds, and that is no fault of the input.
//!
//! A failing input is written to `fuzz/crashes/<target>-<hash>`; move it into
//! `fuzz/corpus/<target>/` once fixed, and `tests/fuzz_corpus.rs` replays it from
//! then on. The exit status is 1 when anything failed. `FUZZ_SEED` fixes the seed.

use std::alloc::{GlobalAlloc, Layout, System};
use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering::Relaxed};
use std::time::{Duration, Instant};

#[path = "../fuzz/targets.rs"]
mod targets;

/// The most live heap a worker may hold: four times the EXR budget, the reader's
/// samples plus its f32 copies, with room.
const MEMORY_CAP: usize = 256 << 20;
/// The most CPU time one input may take.
const INPUT_TIMEOUT: Duration = Duration::from_secs(5);
/// The longest one input may take in wall time, for a worker that blocks rather
/// than computes (the targets take no locks and read only their scratch files, so
/// this guards against a stuck machine more than against an input).
const INPUT_BLOCKED: Duration = Duration::from_secs(60);
/// The longest input the mutator makes.
const MAX_INPUT: usize = 64 << 10;

struct Capped;

static LIVE: AtomicUsize = AtomicUsize::new(0);
static CAPPED: AtomicBool = AtomicBool::new(false);

// SAFETY: forwards to the system allocator; only counts, and refuses (null) what
// would go over the cap, which the caller handles as an allocation failure.
unsafe impl GlobalAlloc for Capped {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        let size = layout.size();
        if CAPPED.load(Relaxed) && LIVE.load(Relaxed) + size > MEMORY_CAP {
            return std::ptr::null_mut();
        }
        let p = unsafe { System.alloc(layout) };
        if !p.is_null() {
            LIVE.fetch_add(size, Relaxed);
        }
        p
    }
    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        let size = layout.size();
        if CAPPED.load(Relaxed) && LIVE.load(Relaxed) + size > MEMORY_CAP {
            return std::ptr::null_mut();
        }
        let p = unsafe { System.alloc_zeroed(layout) };
        if !p.is_null() {
            LIVE.fetch_add(size, Relaxed);
        }
        p
    }
    unsafe fn dealloc(&self, p: *mut u8, layout: Layout) {
        unsafe { System.dealloc(p, layout) };
        LIVE.fetch_sub(layout.size(), Relaxed);
    }
    unsafe fn realloc(&self, p: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        let old = layout.size();
        if CAPPED.load(Relaxed)
            && new_size > old
            && LIVE.load(Relaxed) + (new_size - old) > MEMORY_CAP
        {
            return std::ptr::null_mut();
        }
        let q = unsafe { System.realloc(p, layout, new_size) };
        if !q.is_null() {
            LIVE.fetch_add(new_size, Relaxed);
            LIVE.fetch_sub(old, Relaxed);
        }
        q
    }
}

#[global_allocator]
static ALLOCATOR: Capped = Capped;

/// xorshift64*: small, seedable, good enough to pick mutations.
struct Rng(u64);

impl Rng {
    fn next(&mut self) -> u64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        self.0.wrapping_mul(0x2545_f491_4f6c_dd1d)
    }
    fn below(&mut self, n: usize) -> usize {
        if n == 0 {
            0
        } else {
            (self.next() % n as u64) as usize
        }
    }
}

const INTERESTING_U32: [u32; 12] = [
    0,
    1,
    2,
    16,
    255,
    65535,
    65536,
    0x3fff_ffff,
    0x4000_0000,
    0x7fff_ffff,
    0x8000_0000,
    0xffff_ffff,
];

/// Tokens worth inserting: JSON's structure and numbers at f32's and f64's limits,
/// and EXR attribute headers.
const TOKENS: [&[u8]; 24] = [
    b"1e308",
    b"-1e308",
    b"3.4028235e38",
    b"3.5e38",
    b"1e-320",
    b"1.2e-38",
    b"-0",
    b"0",
    b"1e30",
    b"[",
    b"]",
    b"{",
    b"}",
    b",",
    b"\"",
    b"null",
    br#""type": "point", "position": [0, 0, 1]"#,
    br#""spot": {"direction": [0, 0, -1], "cutoff_deg": 30, "exponent": 1e30}"#,
    br#""attenuation": {"constant": 1e-320, "linear": 0, "quadratic": 0}"#,
    br#""children": [0]"#,
    b"dataWindow\0box2i\0",
    b"channels\0chlist\0",
    b"tiles\0tiledesc\0",
    b"chunkCount\0int\0",
];

fn mutate(rng: &mut Rng, input: &mut Vec<u8>, corpus: &[Vec<u8>]) {
    for _ in 0..1 + rng.below(6) {
        let len = input.len();
        match rng.below(9) {
            0 if len > 0 => {
                let at = rng.below(len);
                input[at] ^= 1 << rng.below(8);
            }
            1 if len > 0 => {
                let at = rng.below(len);
                input[at] = [0, 1, 0x7f, 0x80, 0xff][rng.below(5)];
            }
            2 if len >= 4 => {
                let at = rng.below(len - 3);
                let v = INTERESTING_U32[rng.below(INTERESTING_U32.len())];
                input[at..at + 4].copy_from_slice(&v.to_le_bytes());
            }
            3 if len > 1 => {
                let at = rng.below(len);
                let n = 1 + rng.below((len - at).min(64));
                input.drain(at..at + n.min(len - at));
            }
            4 if len > 0 => {
                let at = rng.below(len);
                let n = 1 + rng.below((len - at).min(256));
                let copy = input[at..at + n].to_vec();
                let to = rng.below(len);
                input.splice(to..to, copy);
            }
            5 if !corpus.is_empty() => {
                let other = &corpus[rng.below(corpus.len())];
                let from = rng.below(other.len());
                let at = rng.below(len + 1);
                input.truncate(at);
                input.extend_from_slice(&other[from..]);
            }
            6 => {
                let token = TOKENS[rng.below(TOKENS.len())];
                let at = rng.below(len + 1);
                input.splice(at..at, token.iter().copied());
            }
            7 if len > 0 => {
                // A number in text: its digits replaced by another number.
                let at = rng.below(len);
                if let Some(start) = (at..len).find(|&i| input[i].is_ascii_digit()) {
                    let end = (start..len)
                        .find(|&i| !matches!(input[i], b'0'..=b'9' | b'.' | b'e' | b'-'))
                        .unwrap_or(len);
                    let token = TOKENS[rng.below(9)];
                    input.splice(start..end, token.iter().copied());
                }
            }
            _ => {
                // Deep nesting.
                let at = rng.below(len + 1);
                let depth = 1 + rng.below(2000);
                let open = if rng.below(2) == 0 { b'[' } else { b'{' };
                input.splice(at..at, std::iter::repeat_n(open, depth));
            }
        }
    }
    input.truncate(MAX_INPUT);
}

fn corpus(target: &str) -> Vec<Vec<u8>> {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("fuzz/corpus")
        .join(target);
    let mut files: Vec<PathBuf> = std::fs::read_dir(&dir)
        .map(|d| d.flatten().map(|e| e.path()).collect())
        .unwrap_or_default();
    files.sort();
    files.iter().filter_map(|f| std::fs::read(f).ok()).collect()
}

/// The worker: mutates and runs inputs until `seconds` pass, writing each input to
/// `current` first so that the supervisor can keep the one that kills it.
fn worker(target: &str, seed: u64, seconds: f64, current: &Path, scratch: &Path) -> ! {
    let seeds = corpus(target);
    let mut rng = Rng(seed | 1);
    let end = Instant::now() + Duration::from_secs_f64(seconds);
    let mut runs = 0u64;
    std::panic::set_hook(Box::new(|_| {}));
    CAPPED.store(true, Relaxed);
    // The seeds themselves first, then mutants.
    let mut k = 0;
    while Instant::now() < end {
        let mut input = seeds
            .get(k % seeds.len().max(1))
            .cloned()
            .unwrap_or_default();
        if k >= seeds.len() {
            mutate(&mut rng, &mut input, &seeds);
        }
        k += 1;
        if std::fs::write(current, &input).is_err() {
            std::process::exit(3);
        }
        let result = std::panic::catch_unwind(|| targets::run(target, &input, scratch));
        runs += 1;
        if let Err(panic) = result {
            let message = panic
                .downcast_ref::<String>()
                .cloned()
                .or_else(|| panic.downcast_ref::<&str>().map(|s| s.to_string()))
                .unwrap_or_default();
            eprintln!("panic: {message}");
            std::process::exit(101);
        }
    }
    println!("{runs}");
    std::process::exit(0);
}

/// Runs one target's worker for `seconds`, watching it. `Ok(runs)` or the failure.
fn supervise(target: &str, seed: u64, seconds: f64, work: &Path) -> Result<u64, String> {
    let current = work.join(format!("{target}.current"));
    let scratch = work.join(target);
    std::fs::create_dir_all(&scratch).map_err(|e| e.to_string())?;
    let _ = std::fs::remove_file(&current);
    let mut child = std::process::Command::new(std::env::current_exe().map_err(|e| e.to_string())?)
        .args(["--worker", target, &seed.to_string(), &seconds.to_string()])
        .arg(&current)
        .arg(&scratch)
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .map_err(|e| e.to_string())?;
    let mut last = (None, Instant::now(), cpu_time(child.id()));
    loop {
        if let Some(status) = child.try_wait().map_err(|e| e.to_string())? {
            let out = child.wait_with_output().map_err(|e| e.to_string())?;
            // The first lines say what happened; a backtrace follows.
            let stderr: String = String::from_utf8_lossy(&out.stderr)
                .lines()
                .take(2)
                .collect::<Vec<_>>()
                .join(" ");
            if status.success() {
                let runs = String::from_utf8_lossy(&out.stdout)
                    .trim()
                    .parse()
                    .unwrap_or(0);
                return Ok(runs);
            }
            let why = if stderr.contains("memory allocation of") {
                format!("allocation over the {} MiB cap: {stderr}", MEMORY_CAP >> 20)
            } else {
                format!("{status}: {stderr}")
            };
            return Err(why);
        }
        let modified = std::fs::metadata(&current).and_then(|m| m.modified()).ok();
        let cpu = cpu_time(child.id());
        if modified != last.0 {
            last = (modified, Instant::now(), cpu);
        } else {
            let wall = last.1.elapsed();
            let why = match cpu.zip(last.2) {
                Some((now, then)) if now.saturating_sub(then) > INPUT_TIMEOUT => Some(format!(
                    "timeout: one input took over {INPUT_TIMEOUT:?} of CPU time"
                )),
                Some(_) if wall > INPUT_BLOCKED => Some(format!(
                    "timeout: one input blocked for over {INPUT_BLOCKED:?}"
                )),
                // Without the worker's CPU time, wall time is all there is.
                None if wall > INPUT_TIMEOUT => {
                    Some(format!("timeout: one input ran over {INPUT_TIMEOUT:?}"))
                }
                _ => None,
            };
            if let Some(why) = why {
                let _ = child.kill();
                let _ = child.wait();
                return Err(why);
            }
        }
        std::thread::sleep(Duration::from_millis(50));
    }
}

/// The CPU time process `pid` has used, where the system says (Linux's
/// `/proc/PID/schedstat`: nanoseconds on a CPU, first field).
fn cpu_time(pid: u32) -> Option<Duration> {
    let stat = std::fs::read_to_string(format!("/proc/{pid}/schedstat")).ok()?;
    let nanos = stat.split_whitespace().next()?.parse().ok()?;
    Some(Duration::from_nanos(nanos))
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    if args.get(1).map(String::as_str) == Some("--worker") && args.len() == 7 {
        let seed = args[3].parse().unwrap_or(1);
        let seconds = args[4].parse().unwrap_or(1.0);
        worker(
            &args[2],
            seed,
            seconds,
            Path::new(&args[5]),
            Path::new(&args[6]),
        );
    }
    let seconds: f64 = match args.get(1).and_then(|s| s.parse().ok()) {
        Some(s) => s,
        None => {
            eprintln!(
                "usage: fuzz SECONDS [TARGET]   (targets: {})",
                targets::TARGETS.join(", ")
            );
            std::process::exit(2);
        }
    };
    let chosen: Vec<&str> = match args.get(2) {
        Some(t) => vec![t.as_str()],
        None => targets::TARGETS.to_vec(),
    };
    let seed = std::env::var("FUZZ_SEED")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or_else(|| {
            std::time::SystemTime::now()
                .duration_since(std::time::UNIX_EPOCH)
                .map_or(1, |d| d.as_nanos() as u64)
        });
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let work = root.join("target/fuzz");
    let crashes = root.join("fuzz/crashes");
    let mut failed = false;
    println!("fuzz: seed {seed}, {seconds} s over {}", chosen.join(", "));
    for target in &chosen {
        let share = seconds / chosen.len() as f64;
        let started = Instant::now();
        // A failure ends a worker; start another until the share is used.
        let mut runs = 0;
        let mut round = 0u64;
        while started.elapsed().as_secs_f64() < share {
            let left = share - started.elapsed().as_secs_f64();
            match supervise(target, seed.wrapping_add(round), left, &work) {
                Ok(n) => runs += n,
                Err(why) => {
                    failed = true;
                    let input =
                        std::fs::read(work.join(format!("{target}.current"))).unwrap_or_default();
                    let hash = input.iter().fold(0xcbf2_9ce4_8422_2325u64, |h, &b| {
                        (h ^ u64::from(b)).wrapping_mul(0x100_0000_01b3)
                    });
                    let _ = std::fs::create_dir_all(&crashes);
                    let path = crashes.join(format!("{target}-{hash:016x}"));
                    let _ = std::fs::write(&path, &input);
                    println!(
                        "fuzz: {target}: FAILED ({why}); input kept as {}",
                        path.display()
                    );
                }
            }
            round += 1;
        }
        println!("fuzz: {target}: {runs} inputs");
    }
    let _ = std::io::stdout().flush();
    std::process::exit(i32::from(failed));
}
