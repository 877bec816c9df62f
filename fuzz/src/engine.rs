//! The fuzzing loop on stable Rust: pick a corpus input, mutate it, run the
//! harness under `catch_unwind`, and watch time and memory.
//!
//! Feedback is the harness's [`Outcome`] (loaded, or which error): an input that
//! reaches an outcome not seen before joins the corpus. That is coarser than edge
//! coverage (AFL++ gives that, see docs/fuzzing.md) but steers the mutator past
//! each check a parser makes in turn.
//!
//! A run longer than the campaign's timeout (1 s) is a hang; one still running at
//! [`ABORT_AFTER`] is reported and the process aborted, since a loop without end
//! cannot be interrupted from inside. Memory is bounded by [`crate::alloc`].

use std::collections::HashSet;
use std::panic::AssertUnwindSafe;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex, OnceLock};
use std::time::{Duration, Instant};

use crate::mutate::{mutate, Rng};
use crate::targets::{Harness, Outcome};

/// A run still going after this long is reported and the process aborted.
pub const ABORT_AFTER: Duration = Duration::from_secs(20);

/// Most inputs the corpus keeps (seeds plus inputs with new outcomes).
const MAX_CORPUS: usize = 4096;

/// One campaign: a harness, a seed, a number of executions.
#[derive(Clone, Debug)]
pub struct Campaign {
    pub harness: &'static Harness,
    pub seed: u64,
    pub executions: u64,
    /// Stop early after this long, if set.
    pub time_limit: Option<Duration>,
    /// A run longer than this is a hang. Default 1 s.
    pub timeout: Duration,
    /// Where findings (and the input of an out-of-memory or endless run) are saved.
    pub out: Option<PathBuf>,
    /// Print progress every this many executions (0: never).
    pub progress_every: u64,
}

impl Campaign {
    pub fn new(harness: &'static Harness, seed: u64, executions: u64) -> Self {
        Self {
            harness,
            seed,
            executions,
            time_limit: None,
            timeout: Duration::from_secs(1),
            out: None,
            progress_every: 0,
        }
    }
}

#[derive(Clone, Debug, PartialEq, Eq)]
pub enum FindingKind {
    Panic { message: String },
    Hang { millis: u128 },
}

/// An input that broke the harness.
#[derive(Clone, Debug)]
pub struct Finding {
    pub kind: FindingKind,
    pub input: Vec<u8>,
    /// Where it was saved, if the campaign saves.
    pub saved: Option<PathBuf>,
}

/// What a campaign did.
#[derive(Clone, Debug)]
pub struct Stats {
    pub harness: &'static str,
    pub executions: u64,
    pub elapsed: Duration,
    pub corpus: usize,
    pub outcomes: Vec<Outcome>,
    pub slowest: Duration,
    /// Most bytes live during one run (over what was live before it).
    pub peak_bytes: usize,
    pub findings: Vec<Finding>,
}

impl Stats {
    pub fn execs_per_second(&self) -> f64 {
        self.executions as f64 / self.elapsed.as_secs_f64().max(1e-9)
    }
}

impl std::fmt::Display for Stats {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "{}: {} executions in {:.1} s ({:.0}/s), corpus {}, {} outcomes, slowest {:.1} ms, peak {:.1} MB, {} findings",
            self.harness,
            self.executions,
            self.elapsed.as_secs_f64(),
            self.execs_per_second(),
            self.corpus,
            self.outcomes.len(),
            self.slowest.as_secs_f64() * 1e3,
            self.peak_bytes as f64 / 1e6,
            self.findings.len()
        )
    }
}

/// The input running now, for the watchdog and the out-of-memory hook.
struct Current {
    input: Mutex<Vec<u8>>,
    /// Nanoseconds since `epoch` when the run started; 0 when idle.
    started: AtomicU64,
    epoch: Instant,
    out: Option<PathBuf>,
    harness: &'static str,
}

static CURRENT: OnceLock<Mutex<Option<Arc<Current>>>> = OnceLock::new();

fn current_slot() -> &'static Mutex<Option<Arc<Current>>> {
    CURRENT.get_or_init(|| Mutex::new(None))
}

/// Save the running input when the process is about to abort.
fn save_current(kind: &str) {
    let Ok(slot) = current_slot().try_lock() else {
        return;
    };
    let Some(current) = slot.as_ref() else {
        return;
    };
    let Ok(input) = current.input.try_lock() else {
        return;
    };
    eprintln!(
        "fuzz: {} input of {} bytes (harness {})",
        kind,
        input.len(),
        current.harness
    );
    if let Some(dir) = &current.out {
        if let Ok(path) = save(dir, kind, &input) {
            eprintln!("fuzz: saved {}", path.display());
        }
    }
}

fn on_out_of_memory(_size: usize) {
    save_current("oom");
}

/// Save an input under `dir` as `<kind>-<hash>`.
pub fn save(dir: &Path, kind: &str, input: &[u8]) -> std::io::Result<PathBuf> {
    std::fs::create_dir_all(dir)?;
    let path = dir.join(format!("{kind}-{:016x}", fnv1a(input)));
    std::fs::write(&path, input)?;
    Ok(path)
}

fn fnv1a(bytes: &[u8]) -> u64 {
    bytes.iter().fold(0xcbf2_9ce4_8422_2325, |h, &b| {
        (h ^ b as u64).wrapping_mul(0x0100_0000_01b3)
    })
}

thread_local! {
    /// The last panic's message and location, caught by the hook below.
    static LAST_PANIC: std::cell::RefCell<Option<String>> = const { std::cell::RefCell::new(None) };
    /// True while a harness runs: its panics are findings, others are the engine's.
    static IN_HARNESS: std::cell::Cell<bool> = const { std::cell::Cell::new(false) };
}

/// Run one input; `Err` with the panic's message and location if it panicked.
pub fn run_one(harness: &Harness, input: &[u8]) -> Result<Outcome, String> {
    IN_HARNESS.with(|h| h.set(true));
    let result = std::panic::catch_unwind(AssertUnwindSafe(|| (harness.run)(input)));
    IN_HARNESS.with(|h| h.set(false));
    result.map_err(|_| {
        LAST_PANIC
            .with(|p| p.borrow_mut().take())
            .unwrap_or_else(|| "panic without a message".into())
    })
}

/// Route panic messages to [`LAST_PANIC`] instead of stderr while `f` runs.
pub fn with_quiet_panics<T>(f: impl FnOnce() -> T) -> T {
    let previous = std::panic::take_hook();
    std::panic::set_hook(Box::new(|info| {
        let location = info
            .location()
            .map(|l| format!(" at {}:{}", l.file(), l.line()))
            .unwrap_or_default();
        let message = info
            .payload()
            .downcast_ref::<&str>()
            .map(|s| s.to_string())
            .or_else(|| info.payload().downcast_ref::<String>().cloned())
            .unwrap_or_default();
        if IN_HARNESS.with(|h| h.get()) {
            LAST_PANIC.with(|p| *p.borrow_mut() = Some(format!("{message}{location}")));
        } else {
            eprintln!("fuzz: the engine panicked: {message}{location}");
        }
    }));
    let out = f();
    std::panic::set_hook(previous);
    out
}

/// Run a campaign to its end (or the first endless run or out-of-memory, which
/// abort the process after saving the input).
pub fn run(campaign: &Campaign) -> Stats {
    crate::alloc::on_limit(on_out_of_memory);
    let harness = campaign.harness;
    let current = Arc::new(Current {
        input: Mutex::new(Vec::with_capacity(crate::mutate::MAX_INPUT * 2)),
        started: AtomicU64::new(0),
        epoch: Instant::now(),
        out: campaign.out.clone(),
        harness: harness.name,
    });
    *current_slot().lock().unwrap_or_else(|e| e.into_inner()) = Some(current.clone());
    let done = Arc::new(AtomicBool::new(false));
    let watchdog = {
        let (current, done) = (current.clone(), done.clone());
        std::thread::spawn(move || watch(&current, &done))
    };

    let mut corpus = crate::seeds::seeds(harness.name);
    if corpus.is_empty() {
        corpus.push(Vec::new());
    }
    let seeds = corpus.len();
    let mut outcomes: HashSet<Outcome> = HashSet::new();
    let mut rng = Rng::new(campaign.seed);
    let mut findings: Vec<Finding> = Vec::new();
    let mut seen_findings: HashSet<String> = HashSet::new();
    let (mut slowest, mut peak_bytes) = (Duration::ZERO, 0usize);
    let start = Instant::now();
    let mut executions = 0u64;
    let mut input = Vec::new();
    let (mut slowest_input, mut heaviest_input) = (Vec::new(), Vec::new());

    with_quiet_panics(|| {
        while executions < campaign.executions {
            if campaign.time_limit.is_some_and(|t| start.elapsed() >= t) {
                break;
            }
            // The seeds run as they are first, then mutants of the corpus.
            input.clear();
            if (executions as usize) < seeds {
                input.extend_from_slice(&corpus[executions as usize]);
            } else {
                let (a, b) = (rng.below(corpus.len()), rng.below(corpus.len()));
                input.extend_from_slice(&corpus[a]);
                let other = &corpus[b];
                mutate(&mut input, other, harness.format, &mut rng);
            }
            {
                let mut slot = current.input.lock().unwrap_or_else(|e| e.into_inner());
                slot.clear();
                slot.extend_from_slice(&input);
            }
            let live_before = crate::alloc::live();
            crate::alloc::reset_peak();
            let t0 = Instant::now();
            current.started.store(
                t0.duration_since(current.epoch).as_nanos() as u64 + 1,
                Ordering::SeqCst,
            );
            let result = run_one(harness, &input);
            let took = t0.elapsed();
            current.started.store(0, Ordering::SeqCst);
            executions += 1;
            if took > slowest {
                slowest = took;
                slowest_input.clone_from(&input);
            }
            let peak = crate::alloc::peak().saturating_sub(live_before);
            if peak > peak_bytes {
                peak_bytes = peak;
                heaviest_input.clone_from(&input);
            }

            let mut finding = |kind: FindingKind, key: String| {
                if seen_findings.insert(key) {
                    let saved = campaign.out.as_ref().and_then(|dir| {
                        let tag = match kind {
                            FindingKind::Panic { .. } => "crash",
                            FindingKind::Hang { .. } => "hang",
                        };
                        save(dir, tag, &input).ok()
                    });
                    eprintln!(
                        "fuzz: {}: {kind:?}{}",
                        harness.name,
                        saved
                            .as_ref()
                            .map(|p| format!(", saved {}", p.display()))
                            .unwrap_or_default()
                    );
                    findings.push(Finding {
                        kind,
                        input: input.clone(),
                        saved,
                    });
                }
            };
            match result {
                Ok(outcome) => {
                    if took > campaign.timeout {
                        finding(
                            FindingKind::Hang {
                                millis: took.as_millis(),
                            },
                            format!("hang {outcome}"),
                        );
                    } else if !outcomes.contains(&outcome) {
                        outcomes.insert(outcome);
                        if corpus.len() < MAX_CORPUS {
                            corpus.push(input.clone());
                        }
                    }
                }
                Err(message) => {
                    // One finding per panic site (the location ends the message).
                    let site = message
                        .rsplit(" at ")
                        .next()
                        .unwrap_or(&message)
                        .to_string();
                    finding(FindingKind::Panic { message }, site);
                }
            }
            if campaign.progress_every > 0 && executions % campaign.progress_every == 0 {
                eprintln!(
                    "fuzz: {}: {executions} executions, {:.0}/s, corpus {}, {} outcomes, {} findings",
                    harness.name,
                    executions as f64 / start.elapsed().as_secs_f64(),
                    corpus.len(),
                    outcomes.len(),
                    findings.len()
                );
            }
        }
    });
    done.store(true, Ordering::SeqCst);
    let _ = watchdog.join();
    // The slowest and the most memory-hungry input, to look at (`fuzz replay`).
    if let Some(dir) = &campaign.out {
        let _ = save(dir, "slowest", &slowest_input);
        let _ = save(dir, "heaviest", &heaviest_input);
    }
    *current_slot().lock().unwrap_or_else(|e| e.into_inner()) = None;
    let mut outcomes: Vec<Outcome> = outcomes.into_iter().collect();
    outcomes.sort();
    Stats {
        harness: harness.name,
        executions,
        elapsed: start.elapsed(),
        corpus: corpus.len(),
        outcomes,
        slowest,
        peak_bytes,
        findings,
    }
}

/// Abort on a run that goes on past [`ABORT_AFTER`], saving its input first.
fn watch(current: &Current, done: &AtomicBool) {
    while !done.load(Ordering::SeqCst) {
        std::thread::sleep(Duration::from_millis(50));
        let started = current.started.load(Ordering::SeqCst);
        if started == 0 {
            continue;
        }
        let now = current.epoch.elapsed().as_nanos() as u64;
        if Duration::from_nanos(now.saturating_sub(started - 1)) > ABORT_AFTER {
            save_current("hang");
            eprintln!(
                "fuzz: {}: a run went on for more than {} s; aborting",
                current.harness,
                ABORT_AFTER.as_secs()
            );
            std::process::abort();
        }
    }
}
