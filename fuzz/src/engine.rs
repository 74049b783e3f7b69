//! The fuzzing loop: a seeded mutation engine running a target in process, with
//! `catch_unwind` around every execution and a watchdog thread for hangs and memory.
//!
//! Written by hand because no crate does this on the stable toolchain without an external
//! instrumenting compiler (cargo-fuzz needs nightly, cargo-afl needs AFL++ built from
//! source); README ("Fuzzing") says why this is the choice. What it does:
//!
//! - **Inputs**: every seed once, then mutants of the corpus: bit flips, interesting bytes,
//!   deleted, duplicated and inserted ranges, dictionary tokens (keys and values of the
//!   schema), numbers replaced by extreme ones (`1e308`, `5e-324`, `nan`, `2^63`, ...),
//!   splices of two corpus entries, truncation. 1, 2, 4 or 8 mutations per input.
//! - **Feedback** (there is no coverage instrumentation): a target returns a signature of
//!   what happened (the error's field and message with the numbers taken out); an input
//!   with a signature not seen before joins the corpus, so the loop keeps the inputs that
//!   reached a new diagnostic.
//! - **Findings**: a panic (caught; the loop goes on), an execution longer than the
//!   target's time limit (the watchdog writes the input and ends the process with exit
//!   code 70: a hung thread cannot be stopped), the process' resident memory above the
//!   limit (written, exit 71). Each finding's input goes to the findings folder, named by
//!   its hash, for `qforge-fuzz replay`.
//! - **Deterministic**: the same seed, count and corpus give the same inputs, so a run's
//!   execution `i` can be replayed.

use std::collections::HashSet;
use std::panic::{self, AssertUnwindSafe};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

/// xorshift64* : small, fast and fixed (the inputs of a seed must not change with a crate
/// update).
#[derive(Debug, Clone)]
pub struct Rng(u64);

impl Rng {
    /// A generator from a seed (any value; 0 is mapped to a fixed non-zero state).
    pub fn new(seed: u64) -> Rng {
        Rng(seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) | 1)
    }

    /// The next 64 random bits.
    pub fn next_u64(&mut self) -> u64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        self.0.wrapping_mul(0x2545_F491_4F6C_DD1D)
    }

    /// Uniform in `0..n` (`n > 0`).
    pub fn below(&mut self, n: usize) -> usize {
        (self.next_u64() % n.max(1) as u64) as usize
    }

    /// `count` random bytes.
    pub fn bytes(&mut self, count: usize) -> Vec<u8> {
        (0..count).map(|_| self.next_u64() as u8).collect()
    }
}

/// What one execution did, as the target reports it: `Ok` with a short signature of the
/// outcome (feedback for the corpus), or a finding message (a wrong error kind: an internal
/// error from a reader, a model/compiled mismatch), which is recorded like a panic.
pub type ExecResult = Result<String, String>;

/// A fuzz target.
pub struct Target {
    /// Name on the command line.
    pub name: &'static str,
    /// One line: what it reads and what it checks.
    pub about: &'static str,
    /// The seed corpus, from the repository root (and `../shared` beside it).
    pub seeds: fn(&Path) -> Vec<Vec<u8>>,
    /// Dictionary tokens for the mutator.
    pub dictionary: fn(&Path) -> Vec<Vec<u8>>,
    /// Runs one input.
    pub exec: fn(&[u8]) -> ExecResult,
    /// Longest a single execution may take before it counts as a hang.
    pub timeout: Duration,
}

/// A run's settings.
#[derive(Debug, Clone)]
pub struct Config {
    /// Executions (seeds included).
    pub execs: u64,
    /// Seed of the mutation engine.
    pub seed: u64,
    /// The repository root (seeds are read from it).
    pub root: PathBuf,
    /// Where findings are written (`None`: not written).
    pub findings: Option<PathBuf>,
    /// Overrides the target's time limit per execution.
    pub timeout: Option<Duration>,
    /// Resident memory limit of the process, bytes.
    pub memory_limit: u64,
    /// Progress lines on stderr.
    pub verbose: bool,
}

impl Config {
    /// `execs` executions with seed 1, findings not written, 2 GiB memory limit.
    pub fn new(root: &Path, execs: u64) -> Config {
        Config {
            execs,
            seed: 1,
            root: root.to_path_buf(),
            findings: None,
            timeout: None,
            memory_limit: 2 << 30,
            verbose: false,
        }
    }
}

/// One problem found.
#[derive(Debug, Clone)]
pub struct Finding {
    /// `panic` or `wrong-result`.
    pub kind: &'static str,
    /// The panic message and location, or the target's message.
    pub message: String,
    /// The input.
    pub input: Vec<u8>,
    /// Where it was written.
    pub file: Option<PathBuf>,
}

/// A run's result.
#[derive(Debug, Clone)]
pub struct Summary {
    /// Target name.
    pub target: &'static str,
    /// Executions done.
    pub execs: u64,
    /// Wall time, seconds.
    pub seconds: f64,
    /// Seeds in the initial corpus.
    pub seeds: usize,
    /// Corpus size at the end (seeds plus inputs with a new signature).
    pub corpus: usize,
    /// Distinct outcome signatures seen.
    pub signatures: usize,
    /// Longest single execution, seconds.
    pub slowest: f64,
    /// Executions per outcome class (the signature's first word: `ok`, `designed`, ...),
    /// most frequent first.
    pub classes: Vec<(String, u64)>,
    /// Distinct findings (by message), first input of each.
    pub findings: Vec<Finding>,
}

/// Longest input the mutator makes (bytes).
pub const MAX_INPUT: usize = 1 << 16;
/// Most inputs the feedback adds to the corpus.
pub const MAX_CORPUS: usize = 4096;

const INTERESTING_BYTES: &[u8] = b"\0\xff\x7f\x80\"'[]{}=,.-+e\n\r\t #\\:019";
const INTERESTING_NUMBERS: &[&str] = &[
    "0",
    "-0",
    "-0.0",
    "1",
    "-1",
    "1e308",
    "-1e308",
    "1.7976931348623157e308",
    "1e309",
    "1e-308",
    "5e-324",
    "2.2250738585072014e-308",
    "nan",
    "inf",
    "-inf",
    "+inf",
    "9223372036854775807",
    "9223372036854775808",
    "-9223372036854775808",
    "18446744073709551616",
    "4294967296",
    "2147483648",
    "63",
    "64",
    "65",
    "127",
    "128",
    "129",
    "0.9999999999999999",
    "1.0000000000000002",
    "1e-12",
    "1e12",
    "65536",
    "999999999999999999999999999999",
];

/// One mutant of `corpus` (never empty).
pub fn mutate(rng: &mut Rng, corpus: &[Vec<u8>], dict: &[Vec<u8>]) -> Vec<u8> {
    let mut v = corpus[rng.below(corpus.len())].clone();
    let rounds = 1usize << rng.below(4);
    for _ in 0..rounds {
        mutate_once(rng, &mut v, corpus, dict);
        if v.len() > MAX_INPUT {
            v.truncate(MAX_INPUT);
        }
    }
    v
}

fn mutate_once(rng: &mut Rng, v: &mut Vec<u8>, corpus: &[Vec<u8>], dict: &[Vec<u8>]) {
    let pos = |rng: &mut Rng, v: &Vec<u8>| rng.below(v.len() + 1);
    match rng.below(10) {
        0 if !v.is_empty() => {
            let i = rng.below(v.len());
            v[i] ^= 1 << rng.below(8);
        }
        1 if !v.is_empty() => {
            let i = rng.below(v.len());
            v[i] = INTERESTING_BYTES[rng.below(INTERESTING_BYTES.len())];
        }
        2 if !v.is_empty() => {
            let i = rng.below(v.len());
            let n = (1 + rng.below(16)).min(v.len() - i);
            v.drain(i..i + n);
        }
        3 if !v.is_empty() => {
            let i = rng.below(v.len());
            let n = (1 + rng.below(64)).min(v.len() - i);
            let chunk = v[i..i + n].to_vec();
            let at = pos(rng, v);
            v.splice(at..at, chunk);
        }
        4 if !dict.is_empty() => {
            let tok = &dict[rng.below(dict.len())];
            let at = pos(rng, v);
            v.splice(at..at, tok.iter().copied());
        }
        5 => replace_number(rng, v),
        6 => {
            let other = &corpus[rng.below(corpus.len())];
            let cut = pos(rng, v);
            let from = rng.below(other.len() + 1);
            v.truncate(cut);
            v.extend_from_slice(&other[from..]);
        }
        7 => {
            let at = pos(rng, v);
            let n = 1 + rng.below(8);
            let b = rng.bytes(n);
            v.splice(at..at, b);
        }
        8 if !v.is_empty() => {
            let at = rng.below(v.len());
            v.truncate(at);
        }
        _ => {
            // A dictionary token replaces a word (a key or a value).
            if dict.is_empty() || v.is_empty() {
                return;
            }
            let i = rng.below(v.len());
            let (s, e) = token_around(v, i, |b| b.is_ascii_alphanumeric() || b == b'_');
            let tok = dict[rng.below(dict.len())].clone();
            v.splice(s..e, tok);
        }
    }
}

fn token_around(v: &[u8], i: usize, class: impl Fn(u8) -> bool) -> (usize, usize) {
    let mut s = i;
    while s > 0 && class(v[s - 1]) {
        s -= 1;
    }
    let mut e = i;
    while e < v.len() && class(v[e]) {
        e += 1;
    }
    (s, e)
}

/// Replaces the number nearest a random position with an interesting one (or inserts one).
fn replace_number(rng: &mut Rng, v: &mut Vec<u8>) {
    let num = INTERESTING_NUMBERS[rng.below(INTERESTING_NUMBERS.len())].as_bytes();
    if v.is_empty() {
        v.extend_from_slice(num);
        return;
    }
    let start = rng.below(v.len());
    let Some(i) = (start..v.len())
        .chain(0..start)
        .find(|&i| v[i].is_ascii_digit())
    else {
        let at = rng.below(v.len() + 1);
        v.splice(at..at, num.iter().copied());
        return;
    };
    let (s, e) = token_around(v, i, |b| {
        b.is_ascii_digit() || matches!(b, b'.' | b'e' | b'E' | b'+' | b'-' | b'_')
    });
    v.splice(s..e, num.iter().copied());
}

/// Shared between the loop and its watchdog.
struct Watch {
    /// Nanoseconds since `epoch` when the running execution started; 0 when idle.
    started: AtomicU64,
    current: Mutex<Vec<u8>>,
    done: AtomicBool,
    epoch: Instant,
}

fn resident_bytes() -> Option<u64> {
    let s = std::fs::read_to_string("/proc/self/statm").ok()?;
    let pages: u64 = s.split_whitespace().nth(1)?.parse().ok()?;
    Some(pages * 4096)
}

/// A short stable name for an input (FNV-1a, 64 bits).
pub fn hash(bytes: &[u8]) -> String {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for &b in bytes {
        h ^= b as u64;
        h = h.wrapping_mul(0x0100_0000_01b3);
    }
    format!("{h:016x}")
}

fn write_finding(dir: Option<&Path>, target: &str, kind: &str, input: &[u8]) -> Option<PathBuf> {
    let dir = dir?.join(target);
    std::fs::create_dir_all(&dir).ok()?;
    let p = dir.join(format!("{kind}-{}", hash(input)));
    std::fs::write(&p, input).ok()?;
    Some(p)
}

fn watchdog(w: Arc<Watch>, target: &'static str, timeout: Duration, cfg: Config) {
    while !w.done.load(Ordering::Relaxed) {
        std::thread::sleep(Duration::from_millis(20));
        let started = w.started.load(Ordering::Relaxed);
        let running = if started == 0 {
            Duration::ZERO
        } else {
            w.epoch
                .elapsed()
                .saturating_sub(Duration::from_nanos(started))
        };
        let (kind, code, why) = if running > timeout {
            (
                "hang",
                70,
                format!(
                    "one execution has run {:.1} s (limit {:.1} s)",
                    running.as_secs_f64(),
                    timeout.as_secs_f64()
                ),
            )
        } else if resident_bytes().is_some_and(|b| b > cfg.memory_limit) {
            (
                "memory",
                71,
                format!(
                    "resident memory above the limit of {} MiB",
                    cfg.memory_limit >> 20
                ),
            )
        } else {
            continue;
        };
        let input = w
            .current
            .lock()
            .map(|g| g.clone())
            .unwrap_or_else(|p| p.into_inner().clone());
        let file = write_finding(cfg.findings.as_deref(), target, kind, &input);
        eprintln!(
            "qforge-fuzz {target}: {kind}: {why}; input {}{}",
            hash(&input),
            file.map_or(String::new(), |f| format!(" written to {}", f.display()))
        );
        eprintln!("input:\n{}", String::from_utf8_lossy(&input));
        std::process::exit(code);
    }
}

thread_local! {
    static LAST_PANIC: std::cell::RefCell<Option<String>> = const { std::cell::RefCell::new(None) };
}

/// Fuzzing threads running now, and the first panic of another thread meanwhile (a worker
/// thread of the design flow: its panic reaches the fuzzing thread as "a scoped thread
/// panicked").
static ACTIVE: AtomicU64 = AtomicU64::new(0);
static FOREIGN_PANIC: Mutex<Option<String>> = Mutex::new(None);

fn panic_text(info: &panic::PanicHookInfo<'_>) -> String {
    let msg = match (
        info.payload().downcast_ref::<&str>(),
        info.payload().downcast_ref::<String>(),
    ) {
        (Some(s), _) => s.to_string(),
        (_, Some(s)) => s.clone(),
        _ => "panic".to_string(),
    };
    let at = info
        .location()
        .map_or(String::new(), |l| format!(" at {}:{}", l.file(), l.line()));
    format!("{msg}{at}")
}

/// Installs (once) a panic hook that keeps the message of a panic during a fuzzing
/// execution for its finding instead of printing it; other panics print as usual.
fn install_hook() {
    static ONCE: std::sync::Once = std::sync::Once::new();
    ONCE.call_once(|| {
        let default = panic::take_hook();
        panic::set_hook(Box::new(move |info| {
            if LAST_PANIC.with(|l| l.borrow().is_some()) {
                let text = panic_text(info);
                LAST_PANIC.with(|l| *l.borrow_mut() = Some(text));
            } else if ACTIVE.load(Ordering::SeqCst) > 0 {
                if let Ok(mut g) = FOREIGN_PANIC.lock() {
                    g.get_or_insert_with(|| panic_text(info));
                }
            } else {
                default(info);
            }
        }));
    });
}

/// Runs one input of a target: the target's result, or a finding message for a panic.
pub fn run_one(t: &Target, input: &[u8]) -> Result<String, (&'static str, String)> {
    install_hook();
    LAST_PANIC.with(|l| *l.borrow_mut() = Some(String::new()));
    ACTIVE.fetch_add(1, Ordering::SeqCst);
    let r = panic::catch_unwind(AssertUnwindSafe(|| (t.exec)(input)));
    ACTIVE.fetch_sub(1, Ordering::SeqCst);
    let mut msg = LAST_PANIC
        .with(|l| l.borrow_mut().take())
        .unwrap_or_default();
    match r {
        Ok(Ok(sig)) => Ok(sig),
        Ok(Err(m)) => Err(("wrong-result", m)),
        Err(_) => {
            if let Some(f) = FOREIGN_PANIC.lock().ok().and_then(|mut g| g.take()) {
                msg = format!("{f} (in a worker thread; then: {msg})");
            }
            Err(("panic", msg))
        }
    }
}

/// Runs `cfg.execs` executions of `t`.
pub fn run(t: &Target, cfg: &Config) -> Summary {
    let mut corpus = (t.seeds)(&cfg.root);
    assert!(
        !corpus.is_empty(),
        "{}: no seeds found under {}",
        t.name,
        cfg.root.display()
    );
    let seeds = corpus.len();
    let dict = (t.dictionary)(&cfg.root);
    let timeout = cfg.timeout.unwrap_or(t.timeout);
    let w = Arc::new(Watch {
        started: AtomicU64::new(0),
        current: Mutex::new(Vec::new()),
        done: AtomicBool::new(false),
        epoch: Instant::now(),
    });
    let dog = {
        let (w, c, name) = (w.clone(), cfg.clone(), t.name);
        std::thread::spawn(move || watchdog(w, name, timeout, c))
    };
    let mut rng = Rng::new(cfg.seed);
    let mut seen: HashSet<String> = HashSet::new();
    let mut classes: std::collections::HashMap<String, u64> = Default::default();
    let mut findings: Vec<Finding> = Vec::new();
    let mut found: HashSet<String> = HashSet::new();
    let t0 = Instant::now();
    let mut slowest = 0f64;
    let mut next_report = 1u64 << 14;
    for i in 0..cfg.execs {
        let input = if (i as usize) < seeds {
            corpus[i as usize].clone()
        } else {
            mutate(&mut rng, &corpus, &dict)
        };
        if let Ok(mut g) = w.current.lock() {
            g.clone_from(&input);
        }
        let s0 = w.epoch.elapsed();
        w.started
            .store(s0.as_nanos().max(1) as u64, Ordering::Relaxed);
        let r = run_one(t, &input);
        w.started.store(0, Ordering::Relaxed);
        slowest = slowest.max((w.epoch.elapsed() - s0).as_secs_f64());
        match r {
            Ok(sig) => {
                let class = if cfg.verbose && std::env::var_os("QFORGE_FUZZ_SIGNATURES").is_some() {
                    sig.chars().take(150).collect()
                } else {
                    sig.split_whitespace().next().unwrap_or("").to_string()
                };
                *classes.entry(class).or_default() += 1;
                if seen.insert(sig) && corpus.len() < MAX_CORPUS && (i as usize) >= seeds {
                    corpus.push(input);
                }
            }
            Err((kind, message)) => {
                if found.insert(message.clone()) {
                    let file = write_finding(cfg.findings.as_deref(), t.name, kind, &input);
                    if cfg.verbose {
                        eprintln!("qforge-fuzz {}: {kind} at execution {i}: {message}", t.name);
                    }
                    findings.push(Finding {
                        kind,
                        message,
                        input,
                        file,
                    });
                }
            }
        }
        if cfg.verbose && i + 1 == next_report {
            next_report *= 2;
            eprintln!(
                "qforge-fuzz {}: {} executions, {:.1} s, corpus {}, {} signatures, {} findings",
                t.name,
                i + 1,
                t0.elapsed().as_secs_f64(),
                corpus.len(),
                seen.len(),
                findings.len()
            );
        }
    }
    let seconds = t0.elapsed().as_secs_f64();
    let mut classes: Vec<(String, u64)> = classes.into_iter().collect();
    classes.sort_by(|a, b| b.1.cmp(&a.1).then(a.0.cmp(&b.0)));
    w.done.store(true, Ordering::Relaxed);
    let _ = dog.join();
    Summary {
        target: t.name,
        execs: cfg.execs,
        seconds,
        seeds,
        corpus: corpus.len(),
        signatures: seen.len(),
        slowest,
        classes,
        findings,
    }
}

/// A signature of an error for the corpus feedback: its text with digits and quoted
/// values taken out (so `filter.a[3]` and `filter.a[4]` are one signature).
pub fn signature(text: &str) -> String {
    let mut s = String::with_capacity(text.len().min(160));
    let mut quoted = false;
    for ch in text.chars().take(400) {
        match ch {
            '`' | '"' => {
                quoted = !quoted;
                s.push('\'');
            }
            _ if quoted => {}
            c if c.is_ascii_digit() => {
                if !s.ends_with('#') {
                    s.push('#');
                }
            }
            c => s.push(c),
        }
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_same_seed_gives_the_same_mutants_and_mutants_differ() {
        let corpus = vec![b"version = 1\nname = \"x\"\n".to_vec()];
        let dict = vec![b"sample_rate_hz".to_vec()];
        let run = |seed| {
            let mut r = Rng::new(seed);
            (0..200)
                .map(|_| mutate(&mut r, &corpus, &dict))
                .collect::<Vec<_>>()
        };
        assert_eq!(run(7), run(7));
        assert_ne!(run(7), run(8));
        let distinct: HashSet<_> = run(7).into_iter().collect();
        assert!(distinct.len() > 150, "{}", distinct.len());
    }

    #[test]
    fn signatures_drop_numbers_and_quoted_values() {
        assert_eq!(
            signature("a.toml:3:5: filter.a[12]: `x` is 2.5"),
            signature("a.toml:9:1: filter.a[1]: `yy` is 7.25")
        );
        assert_ne!(signature("filter.a: bad"), signature("filter.b: bad"));
    }

    #[test]
    fn a_panicking_target_is_a_finding_and_the_loop_goes_on() {
        fn seeds(_: &Path) -> Vec<Vec<u8>> {
            vec![b"ok".to_vec(), b"boom".to_vec()]
        }
        fn exec(b: &[u8]) -> ExecResult {
            if b.starts_with(b"boom") {
                panic!("boom input");
            }
            Ok(String::from_utf8_lossy(b).into_owned())
        }
        let t = Target {
            name: "test",
            about: "",
            seeds,
            dictionary: |_| Vec::new(),
            exec,
            timeout: Duration::from_secs(5),
        };
        let s = run(&t, &Config::new(Path::new("."), 500));
        assert_eq!(s.execs, 500);
        assert_eq!(s.findings.len(), 1, "{:?}", s.findings);
        assert_eq!(s.findings[0].kind, "panic");
        assert!(
            s.findings[0].message.starts_with("boom input at "),
            "{}",
            s.findings[0].message
        );
    }
}
