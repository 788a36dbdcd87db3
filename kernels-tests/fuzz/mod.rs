//! A small seeded mutation fuzzer for every parser of user files, on stable Rust and without
//! any crate beyond the library's own dependencies.
//!
//! * Each [`Target`] has valid seed inputs generated in code, a mutator (byte, text, JSON,
//!   safetensors-, PNG-, JPEG- and archive-aware; see [`mutate`]) and a `run` function that
//!   feeds one input to a library parser and checks what comes back (see [`Outcome`]).
//! * A case is fully determined by `(target, case seed)`: [`case_input`] picks a seed input and
//!   applies a few mutations drawn from an xorshift generator seeded with the case seed, so any
//!   finding is reproduced from the seed alone.
//! * Cases run on a worker thread under `catch_unwind` with a per-case wall-clock bound: a
//!   panic is a finding (with its message and location), a case still running after
//!   `case_timeout` is a hang. Inputs are bounded in size (`Target::max_len`), and a global
//!   allocator refuses any single allocation above the target's `alloc_limit` on the worker
//!   thread (a "huge allocation" finding; an allocation the caller cannot refuse aborts the
//!   process after printing the target and case seed).
//!
//! The same module is compiled into the `kernels` test binary (bounded runs, `cargo test
//! --release fuzz`) and into `examples/fuzz` (long runs, via `#[path]`), so the library carries
//! no fuzzing code.

#![allow(dead_code)]

pub mod ecfit;
pub mod eval;
pub mod image;
pub mod mutate;
pub mod object;
pub mod readers;
pub mod sample;
pub mod weights;

#[cfg(test)]
mod tests;

use std::alloc::{GlobalAlloc, Layout, System};
use std::any::Any;
use std::cell::{Cell, RefCell};
use std::collections::BTreeMap;
use std::panic::AssertUnwindSafe;
use std::path::{Path, PathBuf};
use std::sync::{mpsc, Arc, Once};
use std::time::{Duration, Instant};

// ------------------------------------------------------------------------------------------
// Random numbers.

/// SplitMix64: spreads seeds (so seeds 1, 2, 3 give unrelated streams).
pub fn splitmix64(x: u64) -> u64 {
    let mut z = x.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// The seed of case `i` of a run with base seed `base`.
pub fn case_seed(base: u64, i: u64) -> u64 {
    splitmix64(base ^ splitmix64(i.wrapping_add(0x51_7CC1_B727_220A)))
}

/// xorshift64* — deterministic, dependency-free.
#[derive(Clone, Debug)]
pub struct Rng(u64);

impl Rng {
    pub fn new(seed: u64) -> Rng {
        Rng(splitmix64(seed) | 1)
    }
    pub fn next_u64(&mut self) -> u64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        self.0.wrapping_mul(0x2545_F491_4F6C_DD1D)
    }
    /// Uniform in `0..n` (0 when `n` is 0).
    pub fn below(&mut self, n: usize) -> usize {
        if n == 0 {
            0
        } else {
            (self.next_u64() % n as u64) as usize
        }
    }
    /// True with probability 1/n.
    pub fn one_in(&mut self, n: usize) -> bool {
        self.below(n) == 0
    }
    pub fn pick<'a, T>(&mut self, xs: &'a [T]) -> &'a T {
        &xs[self.below(xs.len())]
    }
    /// Uniform in `lo..=hi`.
    pub fn range(&mut self, lo: usize, hi: usize) -> usize {
        lo + self.below(hi - lo + 1)
    }
}

// ------------------------------------------------------------------------------------------
// Targets.

/// What one case gave.
#[derive(Clone, Debug, PartialEq)]
pub enum Outcome {
    /// The parser accepted the input (and the target's checks on the result passed).
    Accepted,
    /// The parser refused the input with an error (the normal result for most mutations).
    Rejected(String),
    /// A known problem in code owned elsewhere (reported, not counted as a finding).
    Known(String),
    /// A check of the target failed: an error that does not name the file, a non-finite
    /// result, ... — a finding like a panic.
    Bug(String),
}

/// A mutator: one mutation of an input; the seeds are there for splicing.
pub type Mutator = fn(&mut Rng, &[u8], &[Vec<u8>]) -> Vec<u8>;

/// One fuzz target: a parser of user files with its seeds and mutator.
pub struct Target {
    pub name: &'static str,
    pub about: &'static str,
    /// Valid inputs (built in code).
    pub seeds: fn() -> Vec<Vec<u8>>,
    /// One mutation of `input`; `seeds` are there for splicing.
    pub mutate: Mutator,
    /// Runs one input.
    pub run: fn(&mut Ctx, &[u8]) -> Outcome,
    /// Inputs are cut to this many bytes.
    pub max_len: usize,
    /// A single allocation above this many bytes is a finding.
    pub alloc_limit: usize,
    /// Cases of the bounded run in `cargo test`.
    pub test_iterations: u64,
}

/// Every target.
pub fn targets() -> Vec<&'static Target> {
    vec![
        &weights::WEIGHTS,
        &weights::MANO,
        &weights::HOPFORMER_CONFIG,
        &object::OBJ_TEXT,
        &object::OBJ_LOAD,
        &object::DEGREES_OF_SCALE,
        &image::IMAGE,
        &image::MASK,
        &image::BBOX,
        &sample::SAMPLE,
        &sample::FIT_CONFIG,
        &eval::PREDICTION,
        &eval::GROUND_TRUTH,
        &eval::EVAL_PAIR,
        &readers::PICKLE,
        &readers::MANO_PICKLE,
        &readers::PLY,
        &readers::PICO,
        &readers::WILOR_OUTPUT,
        &readers::TORCH_CHECKPOINT,
        &ecfit::ECFIT_FOLDER,
    ]
}

/// The target named `name`.
pub fn target(name: &str) -> Option<&'static Target> {
    targets().into_iter().find(|t| t.name == name)
}

/// Per-worker scratch space: a directory under the system temp dir, removed on drop, and a
/// slot for state a target builds once (templates, ...).
pub struct Ctx {
    dir: PathBuf,
    pub state: Option<Box<dyn Any>>,
}

impl Ctx {
    pub fn new(target: &str) -> Ctx {
        use std::sync::atomic::{AtomicU64, Ordering};
        static N: AtomicU64 = AtomicU64::new(0);
        let nanos = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map_or(0, |d| d.subsec_nanos());
        let dir = std::env::temp_dir().join(format!(
            "hopgpu-fuzz-{}-{target}-{nanos}-{}",
            std::process::id(),
            N.fetch_add(1, Ordering::Relaxed)
        ));
        std::fs::create_dir_all(&dir).expect("creating the fuzz temp dir");
        Ctx { dir, state: None }
    }

    /// The scratch directory.
    pub fn dir(&self) -> &Path {
        &self.dir
    }

    /// Writes `bytes` to `dir/name` (overwriting) and returns the path.
    pub fn file(&self, name: &str, bytes: &[u8]) -> PathBuf {
        let p = self.dir.join(name);
        std::fs::write(&p, bytes).expect("writing a fuzz input");
        p
    }

    /// A fresh, empty `dir/case` holding the files of an archive input.
    pub fn case_dir(&self, files: &[(String, Vec<u8>)]) -> PathBuf {
        let d = self.dir.join("case");
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).expect("creating the fuzz case dir");
        for (name, bytes) in files {
            std::fs::write(d.join(safe_name(name)), bytes).expect("writing a fuzz input");
        }
        d
    }

    /// The target's state, built by `init` on first use.
    pub fn state<T: Any>(&mut self, init: impl FnOnce() -> T) -> &mut T {
        if self.state.as_ref().is_none_or(|s| !s.is::<T>()) {
            self.state = Some(Box::new(init()));
        }
        self.state
            .as_mut()
            .and_then(|s| s.downcast_mut::<T>())
            .expect("state of the type just stored")
    }
}

impl Drop for Ctx {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.dir);
    }
}

/// A file name that stays inside the case directory.
pub fn safe_name(name: &str) -> String {
    let s: String = name
        .chars()
        .take(64)
        .map(|c| {
            if c.is_ascii_alphanumeric() || c == '.' || c == '_' || c == '-' {
                c
            } else {
                '_'
            }
        })
        .collect();
    if s.is_empty() || s.starts_with('.') {
        format!("_{s}")
    } else {
        s
    }
}

// ------------------------------------------------------------------------------------------
// Archives: several named files in one input (a sample directory, a pred/gt pair).

const ARCHIVE_MAGIC: &[u8; 4] = b"HFZA";

/// Packs named files: `HFZA`, u32 count, then per file u16 name length, name, u32 length, data.
pub fn archive(files: &[(String, Vec<u8>)]) -> Vec<u8> {
    let mut out = ARCHIVE_MAGIC.to_vec();
    out.extend((files.len() as u32).to_le_bytes());
    for (name, data) in files {
        out.extend((name.len() as u16).to_le_bytes());
        out.extend(name.as_bytes());
        out.extend((data.len() as u32).to_le_bytes());
        out.extend(data);
    }
    out
}

/// Unpacks [`archive`]; `None` when malformed.
pub fn unarchive(bytes: &[u8]) -> Option<Vec<(String, Vec<u8>)>> {
    let rest = bytes.strip_prefix(ARCHIVE_MAGIC)?;
    let mut at = 0usize;
    let mut take = |n: usize| -> Option<&[u8]> {
        let s = rest.get(at..at.checked_add(n)?)?;
        at += n;
        Some(s)
    };
    let count = u32::from_le_bytes(take(4)?.try_into().ok()?) as usize;
    let mut files = Vec::new();
    for _ in 0..count.min(64) {
        let nl = u16::from_le_bytes(take(2)?.try_into().ok()?) as usize;
        let name = String::from_utf8(take(nl)?.to_vec()).ok()?;
        let dl = u32::from_le_bytes(take(4)?.try_into().ok()?) as usize;
        files.push((name, take(dl)?.to_vec()));
    }
    Some(files)
}

// ------------------------------------------------------------------------------------------
// The worker thread's guards: panic capture and the allocation bound.

thread_local! {
    static IN_FUZZ: Cell<bool> = const { Cell::new(false) };
    static LAST_PANIC: RefCell<Option<String>> = const { RefCell::new(None) };
    static ALLOC_LIMIT: Cell<usize> = const { Cell::new(usize::MAX) };
    static HUGE_ALLOC: Cell<usize> = const { Cell::new(0) };
    static CURRENT: Cell<(&'static str, u64)> = const { Cell::new(("", 0)) };
    static ANNOUNCE: Cell<bool> = const { Cell::new(true) };
}

/// Stops the current case from printing its refused allocations (the engine's own tests).
pub fn quiet_refusals() {
    ANNOUNCE.with(|a| a.set(false));
}

/// Installs (once) a panic hook that records panics of fuzz workers instead of printing them,
/// and hands every other thread's panic to the previous hook.
fn install_panic_hook() {
    static ONCE: Once = Once::new();
    ONCE.call_once(|| {
        let previous = std::panic::take_hook();
        std::panic::set_hook(Box::new(move |info| {
            if IN_FUZZ.with(Cell::get) {
                let msg = if let Some(s) = info.payload().downcast_ref::<&str>() {
                    (*s).to_string()
                } else if let Some(s) = info.payload().downcast_ref::<String>() {
                    s.clone()
                } else {
                    "(non-string panic payload)".to_string()
                };
                let at = info
                    .location()
                    .map(|l| format!("{}:{}:{}", l.file(), l.line(), l.column()))
                    .unwrap_or_default();
                LAST_PANIC.with(|p| *p.borrow_mut() = Some(format!("{msg} (at {at})")));
            } else {
                previous(info);
            }
        }));
    });
}

/// The system allocator, refusing single allocations above the fuzz worker's limit.
pub struct GuardAlloc;

fn refuse(size: usize) -> bool {
    let limit = ALLOC_LIMIT.try_with(Cell::get).unwrap_or(usize::MAX);
    if size <= limit {
        return false;
    }
    let _ = HUGE_ALLOC.try_with(|h| h.set(h.get().max(size)));
    if !ANNOUNCE.try_with(Cell::get).unwrap_or(true) {
        return true;
    }
    let (target, seed) = CURRENT.try_with(Cell::get).unwrap_or(("?", 0));
    // Formatted on the stack: the allocator must not allocate large blocks here.
    let mut buf = StackBuf([0; 400], 0);
    let _ = std::fmt::Write::write_fmt(
        &mut buf,
        format_args!(
            "\nfuzz: target `{target}` case seed {seed:#018x} asked for one allocation of \
             {size} bytes (limit {limit}); if the process aborts now, reproduce with \
             `cargo run --release --example fuzz -- --target {target} --reproduce {seed:#x}`\n"
        ),
    );
    let _ = std::io::Write::write_all(&mut std::io::stderr(), &buf.0[..buf.1]);
    true
}

struct StackBuf([u8; 400], usize);

impl std::fmt::Write for StackBuf {
    fn write_str(&mut self, s: &str) -> std::fmt::Result {
        let n = s.len().min(self.0.len() - self.1);
        self.0[self.1..self.1 + n].copy_from_slice(&s.as_bytes()[..n]);
        self.1 += n;
        Ok(())
    }
}

// SAFETY: every call is forwarded to `System` unchanged, or answered with null (allowed: an
// allocation may fail).
unsafe impl GlobalAlloc for GuardAlloc {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        if refuse(layout.size()) {
            return std::ptr::null_mut();
        }
        // SAFETY: the caller's layout is passed on unchanged.
        unsafe { System.alloc(layout) }
    }
    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        if refuse(layout.size()) {
            return std::ptr::null_mut();
        }
        // SAFETY: as above.
        unsafe { System.alloc_zeroed(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: `ptr` came from `System` with this layout.
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        if refuse(new_size) {
            return std::ptr::null_mut();
        }
        // SAFETY: as above.
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GUARD: GuardAlloc = GuardAlloc;

// ------------------------------------------------------------------------------------------
// Running cases.

/// The input of case `seed`: one of the seeds (the seeds themselves for `seed < seeds.len()`
/// when asked), mutated 1–8 times.
pub fn case_input(t: &Target, seeds: &[Vec<u8>], seed: u64) -> Vec<u8> {
    let mut rng = Rng::new(seed);
    let mut cur = rng.pick(seeds).clone();
    let rounds = *rng.pick(&[1, 1, 1, 1, 2, 2, 3, 4, 6, 8]);
    for _ in 0..rounds {
        cur = (t.mutate)(&mut rng, &cur, seeds);
        cur.truncate(t.max_len);
    }
    cur
}

/// What went wrong in a case.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord)]
pub enum FindingKind {
    Panic,
    Hang,
    HugeAllocation,
    Bug,
}

/// A panic, hang, huge allocation or failed check, with what reproduces it.
#[derive(Clone, Debug)]
pub struct Finding {
    pub target: &'static str,
    pub kind: FindingKind,
    /// The case seed (`--reproduce`); 0 for a given input.
    pub seed: u64,
    pub message: String,
    pub input: Vec<u8>,
}

impl std::fmt::Display for Finding {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "{:?} in target `{}`, case seed {:#018x} ({} input bytes): {}\n  reproduce: \
             cargo run --release --example fuzz -- --target {} --reproduce {:#x} --write FILE",
            self.kind,
            self.target,
            self.seed,
            self.input.len(),
            self.message,
            self.target,
            self.seed
        )
    }
}

/// Counts of a run.
#[derive(Clone, Debug, Default)]
pub struct Stats {
    pub iterations: u64,
    pub accepted: u64,
    pub rejected: u64,
    /// Known problems owned elsewhere: message → count.
    pub known: BTreeMap<String, u64>,
    /// Findings, one per distinct message.
    pub findings: Vec<Finding>,
    /// Findings including repeats of a message.
    pub finding_count: u64,
    /// The slowest case: duration and seed.
    pub slowest: (Duration, u64),
    pub elapsed: Duration,
    /// A case hung: the run stopped there.
    pub hung: bool,
}

/// When a run stops.
#[derive(Clone, Debug)]
pub struct Budget {
    pub iterations: Option<u64>,
    pub seconds: Option<f64>,
    /// A case running longer than this is a hang.
    pub case_timeout: Duration,
    /// Also run each seed unmutated first.
    pub seeds_first: bool,
}

/// One job for the worker: a case seed and, for a given input, the input.
struct Job {
    seed: u64,
    input: Option<Vec<u8>>,
}

struct Done {
    seed: u64,
    result: std::result::Result<Outcome, String>,
    huge: usize,
    elapsed: Duration,
    /// The input, sent back only with a finding.
    input: Option<Vec<u8>>,
}

/// Runs one input on the current thread with the guards on (panics and huge allocations are
/// captured); returns the outcome or the panic message, and the largest refused allocation.
pub fn run_guarded(
    t: &'static Target,
    ctx: &mut Ctx,
    seed: u64,
    input: &[u8],
) -> (std::result::Result<Outcome, String>, usize) {
    install_panic_hook();
    IN_FUZZ.with(|f| f.set(true));
    CURRENT.with(|c| c.set((t.name, seed)));
    HUGE_ALLOC.with(|h| h.set(0));
    ANNOUNCE.with(|a| a.set(true));
    ALLOC_LIMIT.with(|l| l.set(t.alloc_limit));
    let r = std::panic::catch_unwind(AssertUnwindSafe(|| (t.run)(ctx, input)));
    ALLOC_LIMIT.with(|l| l.set(usize::MAX));
    IN_FUZZ.with(|f| f.set(false));
    let huge = HUGE_ALLOC.with(Cell::get);
    let r = r.map_err(|_| {
        LAST_PANIC
            .with(|p| p.borrow_mut().take())
            .unwrap_or_else(|| "panic".to_string())
    });
    (r, huge)
}

fn worker(
    t: &'static Target,
    seeds: Arc<Vec<Vec<u8>>>,
    jobs: mpsc::Receiver<Job>,
    done: mpsc::Sender<Done>,
) {
    let mut ctx = Ctx::new(t.name);
    for job in jobs {
        let input = job.input.unwrap_or_else(|| case_input(t, &seeds, job.seed));
        let start = Instant::now();
        let (result, huge) = run_guarded(t, &mut ctx, job.seed, &input);
        let elapsed = start.elapsed();
        let finding = huge > 0
            || !matches!(
                result,
                Ok(Outcome::Accepted | Outcome::Rejected(_) | Outcome::Known(_))
            );
        let msg = Done {
            seed: job.seed,
            result,
            huge,
            elapsed,
            input: finding.then_some(input),
        };
        if done.send(msg).is_err() {
            break;
        }
    }
}

/// Classifies a finished case into `stats`.
fn record(t: &'static Target, stats: &mut Stats, d: Done) {
    stats.iterations += 1;
    if d.elapsed > stats.slowest.0 {
        stats.slowest = (d.elapsed, d.seed);
    }
    let mut add = |kind: FindingKind, message: String, input: &Option<Vec<u8>>| {
        stats.finding_count += 1;
        // One finding per kind and message shape (numbers aside; the location for a panic).
        if !stats
            .findings
            .iter()
            .any(|f| f.kind == kind && same_shape(&f.message, &message))
        {
            stats.findings.push(Finding {
                target: t.name,
                kind,
                seed: d.seed,
                message,
                input: input.clone().unwrap_or_default(),
            });
        }
    };
    if d.huge > 0 {
        add(
            FindingKind::HugeAllocation,
            format!(
                "a single allocation of {} bytes (limit {})",
                d.huge, t.alloc_limit
            ),
            &d.input,
        );
    }
    match d.result {
        Ok(Outcome::Accepted) => stats.accepted += 1,
        Ok(Outcome::Rejected(_)) => stats.rejected += 1,
        Ok(Outcome::Known(k)) => *stats.known.entry(k).or_default() += 1,
        Ok(Outcome::Bug(m)) => add(FindingKind::Bug, m, &d.input),
        Err(p) => add(FindingKind::Panic, p, &d.input),
    }
}

/// Whether two messages differ only in their numbers.
pub fn same_shape(a: &str, b: &str) -> bool {
    let shape = |s: &str| -> String {
        let mut out = String::new();
        let mut in_num = false;
        for c in s.chars() {
            let num = c.is_ascii_digit() || (in_num && (c == '.' || c == 'e' || c == '-'));
            if num && !in_num {
                out.push('#');
            } else if !num {
                out.push(c);
            }
            in_num = num;
        }
        out
    };
    shape(a) == shape(b)
}

/// Runs target `t` from base seed `base` until the budget is spent; `progress` is called
/// about every `every` with the stats so far.
pub fn run(
    t: &'static Target,
    base: u64,
    budget: &Budget,
    every: Duration,
    mut progress: impl FnMut(&Stats),
) -> Stats {
    let seeds = Arc::new((t.seeds)());
    let (job_tx, job_rx) = mpsc::channel::<Job>();
    let (done_tx, done_rx) = mpsc::channel::<Done>();
    let w_seeds = Arc::clone(&seeds);
    let handle = std::thread::Builder::new()
        .name(format!("fuzz-{}", t.name))
        .stack_size(64 << 20)
        .spawn(move || worker(t, w_seeds, job_rx, done_tx))
        .expect("spawning the fuzz worker");
    let start = Instant::now();
    let mut last = Instant::now();
    let mut stats = Stats::default();
    let n_seeds = if budget.seeds_first { seeds.len() } else { 0 };
    let mut i = 0u64;
    loop {
        if budget.iterations.is_some_and(|n| i >= n)
            || budget
                .seconds
                .is_some_and(|s| start.elapsed().as_secs_f64() >= s)
        {
            break;
        }
        let (seed, input) = if (i as usize) < n_seeds {
            (0, Some(seeds[i as usize].clone()))
        } else {
            (case_seed(base, i), None)
        };
        let given = input.clone();
        if job_tx.send(Job { seed, input }).is_err() {
            break;
        }
        match done_rx.recv_timeout(budget.case_timeout) {
            Ok(d) => record(t, &mut stats, d),
            Err(mpsc::RecvTimeoutError::Timeout) => {
                let input = given.unwrap_or_else(|| case_input(t, &seeds, seed));
                stats.finding_count += 1;
                stats.findings.push(Finding {
                    target: t.name,
                    kind: FindingKind::Hang,
                    seed,
                    message: format!(
                        "still running after {:.1} s",
                        budget.case_timeout.as_secs_f64()
                    ),
                    input,
                });
                stats.hung = true;
                stats.iterations += 1;
                break;
            }
            Err(mpsc::RecvTimeoutError::Disconnected) => {
                // The worker died outside a case: a bug of the fuzzer itself.
                panic!("fuzz worker of `{}` died at case seed {seed:#x}", t.name);
            }
        }
        i += 1;
        if last.elapsed() >= every {
            stats.elapsed = start.elapsed();
            progress(&stats);
            last = Instant::now();
        }
    }
    drop(job_tx);
    if !stats.hung {
        let _ = handle.join();
    }
    stats.elapsed = start.elapsed();
    stats
}

/// Runs one given input (a regression file) with the same guards, on a worker thread with a
/// time bound; returns the outcome or the finding.
pub fn run_input(
    t: &'static Target,
    input: &[u8],
    timeout: Duration,
) -> std::result::Result<Outcome, Finding> {
    run_input_as(t, 0, input, timeout)
}

/// [`run_input`], reporting a finding under case seed `seed`.
pub fn run_input_as(
    t: &'static Target,
    seed: u64,
    input: &[u8],
    timeout: Duration,
) -> std::result::Result<Outcome, Finding> {
    let seeds = Arc::new(vec![input.to_vec()]);
    let (job_tx, job_rx) = mpsc::channel::<Job>();
    let (done_tx, done_rx) = mpsc::channel::<Done>();
    let handle = std::thread::Builder::new()
        .stack_size(64 << 20)
        .spawn(move || worker(t, seeds, job_rx, done_tx))
        .expect("spawning the fuzz worker");
    let _ = job_tx.send(Job {
        seed,
        input: Some(input.to_vec()),
    });
    let result = match done_rx.recv_timeout(timeout) {
        Ok(d) => {
            let mut stats = Stats::default();
            let outcome = d.result.clone();
            record(t, &mut stats, d);
            match stats.findings.into_iter().next() {
                Some(mut f) => {
                    f.input = input.to_vec();
                    Err(f)
                }
                None => Ok(outcome.unwrap_or(Outcome::Accepted)),
            }
        }
        Err(_) => {
            return Err(Finding {
                target: t.name,
                kind: FindingKind::Hang,
                seed,
                message: format!("still running after {:.1} s", timeout.as_secs_f64()),
                input: input.to_vec(),
            })
        }
    };
    drop(job_tx);
    let _ = handle.join();
    result
}

/// Shrinks a failing input: removes chunks (halves, quarters, ... single bytes; for
/// archives, within each file) while `still_fails` holds, at most `max_tries` tries.
pub fn minimize(
    input: &[u8],
    max_tries: usize,
    mut still_fails: impl FnMut(&[u8]) -> bool,
) -> Vec<u8> {
    let mut tries = 0usize;
    if let Some(files) = unarchive(input) {
        let mut files = files;
        for k in 0..files.len() {
            let others = files.clone();
            let shrunk = ddmin(
                &files[k].1,
                max_tries / files.len().max(1),
                &mut tries,
                |b| {
                    let mut f = others.clone();
                    f[k].1 = b.to_vec();
                    still_fails(&archive(&f))
                },
            );
            files[k].1 = shrunk;
        }
        return archive(&files);
    }
    ddmin(input, max_tries, &mut tries, still_fails)
}

fn ddmin(
    input: &[u8],
    max_tries: usize,
    tries: &mut usize,
    mut still_fails: impl FnMut(&[u8]) -> bool,
) -> Vec<u8> {
    let mut cur = input.to_vec();
    let mut chunk = cur.len().div_ceil(2).max(1);
    let budget = *tries + max_tries;
    while chunk >= 1 && *tries < budget {
        let mut at = 0;
        let mut changed = false;
        while at < cur.len() && *tries < budget {
            let end = (at + chunk).min(cur.len());
            let mut cand = cur[..at].to_vec();
            cand.extend_from_slice(&cur[end..]);
            *tries += 1;
            if still_fails(&cand) {
                cur = cand;
                changed = true;
            } else {
                at += chunk;
            }
        }
        if !changed {
            if chunk == 1 {
                break;
            }
            chunk /= 2;
        }
    }
    cur
}

// ------------------------------------------------------------------------------------------
// Helpers for targets.

/// `Rejected(e)`, or `Bug` when the message does not contain `name` (errors must name the
/// file or the text at fault).
pub fn rejected_naming(e: &hopgpu::Error, name: &str) -> Outcome {
    let msg = e.to_string();
    if msg.contains(name) {
        Outcome::Rejected(msg)
    } else {
        Outcome::Bug(format!(
            "the error does not name `{name}`: {}",
            first_line(&msg)
        ))
    }
}

/// The first line of a message, cut to 200 characters (stable finding messages).
pub fn first_line(s: &str) -> String {
    let l = s.lines().next().unwrap_or("");
    l.chars().take(200).collect()
}

/// The regression inputs committed under `kernels-tests/fuzz/regressions/`, as (file name,
/// target name, bytes): a file `TARGET--what.bin` belongs to target `TARGET`.
pub fn regressions() -> Vec<(String, &'static Target, Vec<u8>)> {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("kernels-tests/fuzz/regressions");
    let mut out = Vec::new();
    let Ok(entries) = std::fs::read_dir(&dir) else {
        return out;
    };
    let mut names: Vec<PathBuf> = entries.filter_map(|e| e.ok().map(|e| e.path())).collect();
    names.sort();
    for p in names {
        let name = p
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_default();
        let Some((tname, _)) = name.split_once("--") else {
            continue;
        };
        let t = target(tname).unwrap_or_else(|| panic!("regression {name}: no target `{tname}`"));
        let bytes = std::fs::read(&p).expect("reading a regression input");
        out.push((name, t, bytes));
    }
    out
}
