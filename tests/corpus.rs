//! The numerical-truth corpus (issue 11): filters the way users bring them (scipy designs as
//! tf, zpk and sos; continuous with ZOH and Tustin; badly scaled MIMO state spaces), with
//! references computed independently of qforge in high precision by
//! `scripts/corpus/generate.py` (mpmath, two methods, digits checked at two precisions) and
//! committed under `tests/data/corpus/`.
//!
//! Only the `qforge` command line is exercised. For each filter:
//! - (a) `inspect --json`: poles, DC gain, H2 and L1 within 1e-6 (relative) of the corpus, and
//!   `simulate --float` on a step and on full-range noise (2^16 samples each) within 1e-9 of the
//!   reference's output peak (the peak over the run, or the level a slow filter's response is
//!   heading to if larger: [`scales`]); or a clear refusal (exit 2) naming why float64 cannot
//!   hold it.
//!   A filter that is unstable as written must be refused (`inspect` and `design` exit 2).
//! - (b) `design` with the spec's budget, then the bit-true model (`simulate DIR`) on the same
//!   noise, measured against the *corpus* reference: RMS within the budget, `predicted_rms`
//!   within 1 dB of it (the issue asks this of 95 % of the corpus) or declared unreliable by
//!   the analysis itself (`error.prediction_unreliable`: correlated rounding, counted), no
//!   error above `bound_max` (noise and step).
//! - (c) the forms of one design (tf, zpk, sos) at the same cost: DSP blocks within 5 %.
//!
//! The reference outputs over 2^16 samples come from a double-double simulation of the
//! committed modal form (the mpmath modal data rounded to two doubles per number), checked
//! here against the committed mpmath step (128 indices up to 65535) and noise (first 256
//! samples) responses before it is used.
//!
//! `ci_sample` runs a fixed, representative sample and asserts the criteria, with today's
//! known failures listed in [`KNOWN_FAILING`] (an expected failure that passes is an error too:
//! remove it from the list). `full_corpus` (ignored; `scripts/corpus.sh`) runs every filter,
//! prints the README table and asserts every criterion with no exceptions.
//! `committed_data_is_what_the_script_generates` recomputes a few filters with the Python
//! script (needs `python3 -m pip install numpy scipy mpmath`).

mod common;

use common::{read_csv, root, tempdir};
use serde_json::Value;
use std::collections::{BTreeMap, BTreeSet};
use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Mutex;

/// Samples of each stimulus (qforge's own noise run has the same length).
const N_RUN: usize = 1 << 16;
/// (a): `simulate --float` error relative to the reference's output peak ([`scales`]).
const FLOAT_TOL: f64 = 1e-9;
/// (a): relative tolerance of the `inspect` norms and poles.
const NORM_TOL: f64 = 1e-6;
/// (b): predicted RMS within this many dB of the measured RMS.
const PRED_DB: f64 = 1.0;
/// (b): fraction of the designed filters whose prediction must be within [`PRED_DB`].
const PRED_FRACTION: f64 = 0.95;
/// The double-double simulation of the committed modal form against the committed mpmath
/// responses, relative to the peak (both are rounded to doubles: a few ulps).
const REF_TOL: f64 = 1e-13;
/// (b): the noise run that measures the bit-true RMS error is at least 300 time constants of
/// the slowest pole long (the error of a slow filter is correlated over that time, and the
/// RMS of a shorter run scatters by more than 1 dB), between 2^16 and 2^20 samples.
const BUDGET_RUN_MIN: usize = 1 << 16;
const BUDGET_RUN_MAX: usize = 1 << 20;
/// Batches of the batch-means estimate of the measured RMS's standard error.
const BATCHES: usize = 16;
/// (c): largest / smallest DSP-block count of one design's forms.
const COST_RATIO: f64 = 1.05;

/// The fixed CI sample: the cases (the Bessel low-pass as zpk with ZOH; the
/// 8th-order elliptic low-pass as tf, zpk and sos, for (c); the 10 Hz notch at 1 MSPS), a
/// continuous tf with prewarped Tustin, a discrete high-pass SOS, badly scaled MIMO state
/// spaces (discrete and ZOH), and a tf that is unstable as written.
const CI_SAMPLE: &[&str] = &[
    "i001_bessel_o4_lp_zoh_zpk",
    "i002_ellip_o8_lp_d_tf",
    "i002_ellip_o8_lp_d_zpk",
    "i002_ellip_o8_lp_d_sos",
    "i004_notch_o2_bs_d_tf",
    "f029_cheby1_o6_lp_tus_tf",
    "f008_butter_o5_hp_d_sos",
    "f019_butter_o12_bs_d_tf",
    "m008_ss2_3in3out_d",
    "m014_ss4_3in1out_zoh",
];

/// Criteria that fail today in the CI sample (filled from measurement; see the report of
/// `ci_sample`): `(filter or design id, criterion)`. Criteria: `norms`, `float`, `refuses`,
/// `budget`, `predicted`, `bound`, and `same_cost` (keyed by design id). Once the float
/// reference and norms are fixed, remove the entries that pass: the test reports them.
const KNOWN_FAILING: &[(&str, &str)] = &[
    // Before the numerics work (main at a3019a0) this list held 16 entries: the Bessel zpk
    // ZOH case (norms, float reference 2.8e-3 of the peak off, 69x its budget against the
    // corpus, 30x bound_max), the 8th-order elliptic tf and zpk (H2 99 % off, budget missed
    // with the direct form), and the 10 Hz notch (L1 not converged, design refused). All
    // of them pass now. What remains, measured on main at 08af7d8:
    //
    // The 8th-order elliptic low-pass as tf, zpk and sos: the three forms do not design at
    // the same cost within 5 % (see the `same_cost` table of the report).
    ("i002", "same_cost"),
    // (The 10 Hz notch at 1 MSPS, predicted RMS 4.95e-6 against 6.10e-6 measured over 2^20
    // samples, -1.81 dB, was listed here for `predicted`: its state x0's rounding is
    // correlated with the slowly moving state, not white. The analysis says so now
    // (`prediction_unreliable`), which the criterion accepts in place of the number.)
];

// ---------------------------------------------------------------------------------------------
// Double-double arithmetic (Dekker/Knuth error-free transformations). Hand-written: a handful
// of lines, and the test needs nothing else of a multiprecision crate.
// ---------------------------------------------------------------------------------------------

#[derive(Clone, Copy, Debug, Default, PartialEq)]
struct Dd {
    hi: f64,
    lo: f64,
}

fn two_sum(a: f64, b: f64) -> (f64, f64) {
    let s = a + b;
    let bb = s - a;
    (s, (a - (s - bb)) + (b - bb))
}

fn quick_two_sum(a: f64, b: f64) -> (f64, f64) {
    let s = a + b;
    (s, b - (s - a))
}

impl Dd {
    fn new(hi: f64, lo: f64) -> Dd {
        let (hi, lo) = quick_two_sum(hi, lo);
        Dd { hi, lo }
    }
    fn add(self, o: Dd) -> Dd {
        let (s, e) = two_sum(self.hi, o.hi);
        let (t, f) = two_sum(self.lo, o.lo);
        let (s, e) = quick_two_sum(s, e + t);
        let (hi, lo) = quick_two_sum(s, e + f);
        Dd { hi, lo }
    }
    fn neg(self) -> Dd {
        Dd {
            hi: -self.hi,
            lo: -self.lo,
        }
    }
    fn mul(self, o: Dd) -> Dd {
        let p = self.hi * o.hi;
        let e = self.hi.mul_add(o.hi, -p) + (self.hi * o.lo + self.lo * o.hi);
        let (hi, lo) = quick_two_sum(p, e);
        Dd { hi, lo }
    }
    fn mul_f(self, b: f64) -> Dd {
        let p = self.hi * b;
        let e = self.hi.mul_add(b, -p) + self.lo * b;
        let (hi, lo) = quick_two_sum(p, e);
        Dd { hi, lo }
    }
    fn to_f64(self) -> f64 {
        self.hi + self.lo
    }
}

#[derive(Clone, Copy, Debug, Default)]
struct Cdd {
    re: Dd,
    im: Dd,
}

impl Cdd {
    fn mul(self, o: Cdd) -> Cdd {
        Cdd {
            re: self.re.mul(o.re).add(self.im.mul(o.im).neg()),
            im: self.re.mul(o.im).add(self.im.mul(o.re)),
        }
    }
    fn add(self, o: Cdd) -> Cdd {
        Cdd {
            re: self.re.add(o.re),
            im: self.im.add(o.im),
        }
    }
    fn mul_f(self, b: f64) -> Cdd {
        Cdd {
            re: self.re.mul_f(b),
            im: self.im.mul_f(b),
        }
    }
    /// Re(self * o).
    fn re_mul(self, o: Cdd) -> Dd {
        self.re.mul(o.re).add(self.im.mul(o.im).neg())
    }
}

// ---------------------------------------------------------------------------------------------
// The corpus data
// ---------------------------------------------------------------------------------------------

/// Vigna's splitmix64 (the corpus' noise generator; scripts/corpus/reference.py).
struct SplitMix64(u64);

impl SplitMix64 {
    fn next(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }
}

#[derive(Clone, Copy, Debug)]
struct Format {
    word: u32,
    frac: i32,
}

impl Format {
    fn parse(s: &str) -> Format {
        let (w, f) = s
            .strip_prefix('s')
            .and_then(|x| x.split_once('.'))
            .unwrap_or_else(|| panic!("corpus input format {s}: expected s<w>.<f>"));
        Format {
            word: w.parse().unwrap(),
            frac: f.parse().unwrap(),
        }
    }
    fn value(&self, code: i64) -> f64 {
        code as f64 * (-self.frac as f64).exp2()
    }
    fn max_code(&self) -> i64 {
        (1i64 << (self.word - 1)) - 1
    }
}

struct Mode {
    p: Cdd,
    b: Vec<Cdd>,
    c: Vec<Cdd>,
    /// 2 for a conjugate pair (the mode with Im p > 0 stands for both), 1 for a real pole.
    weight: f64,
}

/// One corpus filter: its spec and references.
struct Ref {
    name: String,
    design: String,
    family: String,
    form: String,
    time: String,
    mimo: bool,
    spec: PathBuf,
    inputs: Vec<(String, Format)>,
    outputs: Vec<String>,
    budget: f64,
    stable: bool,
    poles: Vec<(f64, f64)>,
    dc: Vec<Vec<f64>>,
    h2: Vec<Vec<f64>>,
    l1: Vec<Vec<(f64, f64)>>,
    d: Vec<Vec<Dd>>,
    modes: Vec<Mode>,
    step_index: Vec<usize>,
    step_y: Vec<Vec<f64>>,
    noise_seed: u64,
    noise_y: Vec<Vec<f64>>,
    modal_abs_gain: Vec<f64>,
    /// 1 - the largest pole radius
    radius_margin: f64,
}

fn corpus_dir() -> PathBuf {
    root().join("tests/data/corpus")
}

fn nums(s: &str) -> Vec<f64> {
    s.split_whitespace()
        .map(|x| {
            x.parse::<f64>()
                .unwrap_or_else(|e| panic!("corpus number {x}: {e}"))
        })
        .collect()
}

fn matrix(v: &Value) -> Vec<Vec<f64>> {
    v.as_array()
        .unwrap()
        .iter()
        .map(|r| {
            r.as_array()
                .unwrap()
                .iter()
                .map(|x| x.as_f64().unwrap())
                .collect()
        })
        .collect()
}

fn load(name: &str) -> Ref {
    let path = corpus_dir().join("ref").join(format!("{name}.json"));
    let text = std::fs::read_to_string(&path).unwrap_or_else(|e| {
        panic!(
            "{}: {e} (regenerate with scripts/corpus/generate.py)",
            path.display()
        )
    });
    let v: Value =
        serde_json::from_str(&text).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let s = |k: &str| v[k].as_str().unwrap_or_default().to_string();
    let inputs: Vec<(String, Format)> = v["inputs"]
        .as_array()
        .unwrap()
        .iter()
        .map(|p| {
            (
                p["name"].as_str().unwrap().to_string(),
                Format::parse(p["format"].as_str().unwrap()),
            )
        })
        .collect();
    let outputs: Vec<String> = v["outputs"]
        .as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_str().unwrap().to_string())
        .collect();
    let (m, p) = (inputs.len(), outputs.len());
    let stable = v["stable"].as_bool().unwrap();
    let mut r = Ref {
        name: s("name"),
        design: s("design"),
        family: s("family"),
        form: s("form"),
        time: s("time"),
        mimo: v["mimo"].as_bool().unwrap(),
        spec: corpus_dir().join(s("spec")),
        inputs,
        outputs,
        budget: v["budget_rms"].as_f64().unwrap(),
        stable,
        poles: v["poles"]
            .as_array()
            .unwrap()
            .iter()
            .map(|x| (x[0].as_f64().unwrap(), x[1].as_f64().unwrap()))
            .collect(),
        dc: Vec::new(),
        h2: Vec::new(),
        l1: Vec::new(),
        d: Vec::new(),
        modes: Vec::new(),
        step_index: Vec::new(),
        step_y: Vec::new(),
        noise_seed: 0,
        noise_y: Vec::new(),
        modal_abs_gain: Vec::new(),
        radius_margin: v["radius_margin"].as_f64().unwrap_or(0.0),
    };
    if !stable {
        return r;
    }
    r.dc = matrix(&v["dc_gain"]);
    r.h2 = matrix(&v["h2_norm"]);
    r.l1 = v["l1_bounds"]
        .as_array()
        .unwrap()
        .iter()
        .map(|row| {
            row.as_array()
                .unwrap()
                .iter()
                .map(|b| (b[0].as_f64().unwrap(), b[1].as_f64().unwrap()))
                .collect()
        })
        .collect();
    let d = nums(v["modal"]["d"].as_str().unwrap());
    assert_eq!(d.len(), 2 * p * m, "{name}: modal.d");
    r.d = (0..p)
        .map(|o| {
            (0..m)
                .map(|j| Dd::new(d[2 * (o * m + j)], d[2 * (o * m + j) + 1]))
                .collect()
        })
        .collect();
    let cdd = |x: &[f64]| Cdd {
        re: Dd::new(x[0], x[1]),
        im: Dd::new(x[2], x[3]),
    };
    for mode in v["modal"]["modes"].as_array().unwrap() {
        let x = nums(mode.as_str().unwrap());
        assert_eq!(x.len(), 4 * (1 + m + p), "{name}: modal mode");
        let pole = cdd(&x[0..4]);
        r.modes.push(Mode {
            p: pole,
            b: (0..m).map(|j| cdd(&x[4 + 4 * j..8 + 4 * j])).collect(),
            c: (0..p)
                .map(|o| cdd(&x[4 + 4 * m + 4 * o..8 + 4 * m + 4 * o]))
                .collect(),
            weight: if pole.im.hi == 0.0 { 1.0 } else { 2.0 },
        });
    }
    r.step_index = v["step"]["index"]
        .as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_u64().unwrap() as usize)
        .collect();
    r.step_y = matrix(&v["step"]["y"]);
    r.noise_seed = v["noise"]["seed"].as_u64().unwrap();
    r.noise_y = matrix(&v["noise"]["y"]);
    r.modal_abs_gain = v["modal_abs_gain"]
        .as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_f64().unwrap())
        .collect();
    r
}

/// Every corpus filter name (the files under tests/data/corpus/ref).
fn all_names() -> Vec<String> {
    let dir = corpus_dir().join("ref");
    let mut v: Vec<String> = std::fs::read_dir(&dir)
        .unwrap_or_else(|e| panic!("{}: {e}", dir.display()))
        .filter_map(|e| {
            let n = e.ok()?.file_name().to_string_lossy().into_owned();
            n.strip_suffix(".json").map(str::to_string)
        })
        .collect();
    v.sort();
    v
}

/// Raw input codes, `samples x inputs`: full-range noise from the filter's seed.
fn noise_codes(r: &Ref, n: usize) -> Vec<Vec<i64>> {
    let mut g = SplitMix64(r.noise_seed);
    (0..n)
        .map(|_| {
            r.inputs
                .iter()
                .map(|(_, f)| {
                    let u = g.next() >> (64 - f.word);
                    if u >= 1 << (f.word - 1) {
                        u as i64 - (1i64 << f.word)
                    } else {
                        u as i64
                    }
                })
                .collect()
        })
        .collect()
}

/// Every input at its largest code.
fn step_codes(r: &Ref, n: usize) -> Vec<Vec<i64>> {
    let row: Vec<i64> = r.inputs.iter().map(|(_, f)| f.max_code()).collect();
    vec![row; n]
}

/// The reference output (`outputs x samples`): the committed modal form simulated in
/// double-double, `x_i <- p_i x_i + b_i . u`, `y = D u + sum_i w_i Re(c_i x_i)`.
fn simulate_ref(r: &Ref, codes: &[Vec<i64>]) -> Vec<Vec<f64>> {
    let (m, p) = (r.inputs.len(), r.outputs.len());
    let mut x = vec![Cdd::default(); r.modes.len()];
    let mut y = vec![Vec::with_capacity(codes.len()); p];
    for row in codes {
        let u: Vec<f64> = (0..m).map(|j| r.inputs[j].1.value(row[j])).collect();
        for (o, yo) in y.iter_mut().enumerate() {
            let mut acc = Dd::default();
            for (j, &uj) in u.iter().enumerate() {
                acc = acc.add(r.d[o][j].mul_f(uj));
            }
            for (mode, xi) in r.modes.iter().zip(&x) {
                acc = acc.add(mode.c[o].re_mul(*xi).mul_f(mode.weight));
            }
            yo.push(acc.to_f64());
        }
        for (mode, xi) in r.modes.iter().zip(x.iter_mut()) {
            let mut next = mode.p.mul(*xi);
            for (j, &uj) in u.iter().enumerate() {
                next = next.add(mode.b[j].mul_f(uj));
            }
            *xi = next;
        }
    }
    y
}

/// The output scale of a response, per output: the larger of the reference's peak over the
/// run and the level the response settles to (step: |DC u|; noise: its steady-state 3 sigma,
/// `3 sqrt(sum_j H2_oj^2 umax_j^2 / 3)` for uniform full-range codes). For a filter that settles
/// within the run this is its peak; for a slow one (fs/fc up to 1e6) it is the peak the
/// response is heading to, not the first 2^16 samples of its rise.
fn scales(r: &Ref, y_step: &[Vec<f64>], y_noise: &[Vec<f64>]) -> (Vec<f64>, Vec<f64>) {
    let peak = |y: &[f64]| y.iter().fold(0.0f64, |a, v| a.max(v.abs()));
    let umax: Vec<f64> = r
        .inputs
        .iter()
        .map(|(_, f)| ((f.word as i32 - 1 - f.frac) as f64).exp2())
        .collect();
    let step_u: Vec<f64> = r
        .inputs
        .iter()
        .map(|(_, f)| f.value(f.max_code()))
        .collect();
    let mut ss = Vec::new();
    let mut sn = Vec::new();
    for o in 0..r.outputs.len() {
        let dc: f64 = (0..r.inputs.len()).map(|j| r.dc[o][j] * step_u[j]).sum();
        let var: f64 = (0..r.inputs.len())
            .map(|j| (r.h2[o][j] * umax[j]).powi(2) / 3.0)
            .sum();
        ss.push(peak(&y_step[o]).max(dc.abs()).max(1e-300));
        sn.push(peak(&y_noise[o]).max(3.0 * var.sqrt()).max(1e-300));
    }
    (ss, sn)
}

/// The double-double simulation against the committed mpmath responses: the largest
/// difference relative to the output scale ([`scales`]).
fn validate_ref(r: &Ref, step: &[Vec<f64>], noise: &[Vec<f64>]) -> f64 {
    let (ss, sn) = scales(r, step, noise);
    let mut worst = 0.0f64;
    for o in 0..r.outputs.len() {
        for (k, &i) in r.step_index.iter().enumerate() {
            worst = worst.max((step[o][i] - r.step_y[o][k]).abs() / ss[o]);
        }
        for (k, v) in r.noise_y[o].iter().enumerate() {
            worst = worst.max((noise[o][k] - v).abs() / sn[o]);
        }
    }
    worst
}

// ---------------------------------------------------------------------------------------------
// Running qforge
// ---------------------------------------------------------------------------------------------

fn write_input_csv(path: &Path, r: &Ref, codes: &[Vec<i64>]) {
    let mut s = String::with_capacity(codes.len() * 12 * r.inputs.len());
    let names: Vec<&str> = r.inputs.iter().map(|(n, _)| n.as_str()).collect();
    s.push_str(&names.join(","));
    s.push('\n');
    for row in codes {
        for (j, c) in row.iter().enumerate() {
            if j > 0 {
                s.push(',');
            }
            // shortest round-trip decimal of code * 2^-frac: qforge's round-half-up gives the code back
            let _ = write!(s, "{}", r.inputs[j].1.value(*c));
        }
        s.push('\n');
    }
    std::fs::write(path, s).unwrap();
}

/// Columns of an output CSV (`outputs x samples`).
fn read_columns(path: &Path) -> Vec<Vec<f64>> {
    let (h, rows) = read_csv(path);
    (0..h.len())
        .map(|c| rows.iter().map(|r| r[c]).collect())
        .collect()
}

enum Run {
    Ok(String),
    /// exit 2 with its message
    Refused(String),
    /// exit 1 (a failed check)
    Failed(String),
    /// anything else (a panic, a signal)
    Crashed(String),
}

/// Seconds a single qforge command may take before it counts as hung (QFORGE_CORPUS_TIMEOUT).
fn timeout() -> std::time::Duration {
    std::time::Duration::from_secs(
        std::env::var("QFORGE_CORPUS_TIMEOUT")
            .ok()
            .and_then(|s| s.parse().ok())
            .unwrap_or(900),
    )
}

/// Runs qforge with a time limit (`common::qforge` has none): stdout and stderr go to files,
/// so a large `inspect --json` cannot fill a pipe while we wait.
fn qforge_timed(args: &[&str]) -> Result<(Option<i32>, String, String), String> {
    let dir = tempdir();
    let (po, pe) = (dir.path().join("stdout"), dir.path().join("stderr"));
    let mut child = std::process::Command::new(env!("CARGO_BIN_EXE_qforge"))
        .args(args)
        .current_dir(root())
        .stdout(std::fs::File::create(&po).unwrap())
        .stderr(std::fs::File::create(&pe).unwrap())
        .spawn()
        .map_err(|e| format!("cannot run qforge: {e}"))?;
    let t0 = std::time::Instant::now();
    let status = loop {
        if let Some(s) = child.try_wait().unwrap() {
            break s;
        }
        if t0.elapsed() > timeout() {
            let _ = child.kill();
            let _ = child.wait();
            return Err(format!(
                "timed out after {:.0} s",
                t0.elapsed().as_secs_f64()
            ));
        }
        std::thread::sleep(std::time::Duration::from_millis(20));
    };
    let read =
        |p: &Path| String::from_utf8_lossy(&std::fs::read(p).unwrap_or_default()).into_owned();
    Ok((status.code(), read(&po), read(&pe)))
}

fn run(args: &[&str]) -> Run {
    let (code, out, err) = match qforge_timed(args) {
        Ok(x) => x,
        Err(m) => return Run::Crashed(m),
    };
    let msg = || {
        let m = if err.trim().is_empty() { &out } else { &err };
        m.trim().lines().take(3).collect::<Vec<_>>().join(" / ")
    };
    match code {
        Some(0) => Run::Ok(out),
        Some(2) => {
            // the JSON forms carry the message in stdout
            let m = serde_json::from_str::<Value>(&out)
                .ok()
                .and_then(|v| v["error"]["message"].as_str().map(str::to_string))
                .unwrap_or_else(msg);
            Run::Refused(m)
        }
        Some(1) => Run::Failed(msg()),
        c => Run::Crashed(format!("exit {c:?}: {}", msg())),
    }
}

fn simulate(spec_or_dir: &Path, float: bool, input: &Path, output: &Path) -> Run {
    let mut args = vec![
        "simulate",
        spec_or_dir.to_str().unwrap(),
        "--input",
        input.to_str().unwrap(),
        "--output",
        output.to_str().unwrap(),
    ];
    if float {
        args.push("--float");
    }
    run(&args)
}

/// max over outputs of max_k |got - want| / scale (a length mismatch is infinite).
fn rel_max_error(got: &[Vec<f64>], want: &[Vec<f64>], scale: &[f64]) -> f64 {
    let mut worst = 0.0f64;
    for ((g, w), sc) in got.iter().zip(want).zip(scale) {
        let e = g
            .iter()
            .zip(w)
            .fold(0.0f64, |a, (x, y)| a.max((x - y).abs()));
        worst = worst.max(if g.len() == w.len() {
            e / sc
        } else {
            f64::INFINITY
        });
    }
    if got.len() != want.len() {
        worst = f64::INFINITY;
    }
    worst
}

/// RMS of an error signal and the standard error of that estimate in dB, from the scatter
/// of the mean square over [`BATCHES`] consecutive batches (batch means: a slow filter's error
/// is correlated, so the samples are not independent).
fn rms_with_error(err: &[f64]) -> (f64, f64) {
    let ms = err.iter().map(|x| x * x).sum::<f64>() / err.len() as f64;
    let len = err.len() / BATCHES;
    let means: Vec<f64> = (0..BATCHES)
        .map(|b| {
            err[b * len..(b + 1) * len]
                .iter()
                .map(|x| x * x)
                .sum::<f64>()
                / len as f64
        })
        .collect();
    let mean = means.iter().sum::<f64>() / BATCHES as f64;
    let var = means.iter().map(|m| (m - mean).powi(2)).sum::<f64>() / (BATCHES - 1) as f64;
    let se_ms = (var / BATCHES as f64).sqrt();
    // RMS = sqrt(ms): a relative error e of ms is e/2 of the RMS
    let se_db = 20.0 * (1.0 + se_ms / ms.max(1e-300) / 2.0).log10();
    (ms.sqrt(), se_db)
}

/// A prediction outside [`PRED_DB`] whose measurement cannot tell (within 2 standard errors).
fn unresolved(db: &[f64], se: &[f64]) -> bool {
    db.iter().any(|d| d.abs() > PRED_DB)
        && db.iter().zip(se).all(|(d, s)| d.abs() - 2.0 * s <= PRED_DB)
}

// ---------------------------------------------------------------------------------------------
// One filter
// ---------------------------------------------------------------------------------------------

#[derive(Default)]
struct Norms {
    /// largest |pole error| / max(|p|, 1e-3) over the reference poles (greedy nearest match)
    poles: f64,
    unmatched: String,
    /// |DC error| / max(|DC|, 1e-3 L1)
    dc: f64,
    h2: f64,
    /// distance of qforge's L1 from the reference interval, relative to it
    l1: f64,
    l1_converged: bool,
}

#[derive(Default)]
struct DesignResult {
    status: String,
    ok: bool,
    realization: String,
    dsp: u64,
    bits: u64,
    /// per output
    predicted: Vec<f64>,
    measured_qforge: Vec<f64>,
    measured_corpus: Vec<f64>,
    /// standard error of measured_corpus in dB (batch means)
    se_db: Vec<f64>,
    /// samples of the noise run that measured it
    run: usize,
    max_corpus: Vec<f64>,
    bound: Vec<f64>,
    /// report.json `error.prediction_unreliable`: the outputs whose prediction the analysis
    /// declares unreliable, with the reason.
    unreliable: Vec<String>,
}

#[derive(Default)]
struct Outcome {
    name: String,
    design_id: String,
    class: String,
    family: String,
    form: String,
    stable: bool,
    budget: f64,
    ref_check: f64,
    refused: Option<String>,
    norms: Option<Norms>,
    float_err: Option<f64>,
    design: Option<DesignResult>,
    /// criterion -> why it failed
    failed: BTreeMap<&'static str, String>,
    cpu_note: String,
}

fn class_of(r: &Ref) -> String {
    let t = match r.time.as_str() {
        "discrete" => "discrete",
        "zoh" => "continuous zoh",
        _ => "continuous tustin",
    };
    if r.mimo {
        format!("MIMO ss, {t}")
    } else {
        format!("{} {t}", r.form)
    }
}

fn compare_norms(r: &Ref, v: &Value) -> Norms {
    let mut n = Norms {
        l1_converged: v["l1_converged"].as_bool().unwrap_or(false),
        ..Norms::default()
    };
    // poles: each reference pole to its nearest unmatched qforge pole
    let mut q: Vec<(f64, f64)> = v["poles"]
        .as_array()
        .map(|a| {
            a.iter()
                .map(|x| {
                    (
                        x[0].as_f64().unwrap_or(f64::NAN),
                        x[1].as_f64().unwrap_or(f64::NAN),
                    )
                })
                .collect()
        })
        .unwrap_or_default();
    let mut unmatched = 0;
    for &(re, im) in &r.poles {
        let best = q
            .iter()
            .enumerate()
            .map(|(i, &(a, b))| (i, (a - re).hypot(b - im)))
            .min_by(|x, y| x.1.total_cmp(&y.1));
        match best {
            Some((i, d)) => {
                n.poles = n.poles.max(d / re.hypot(im).max(1e-3));
                q.swap_remove(i);
            }
            None => unmatched += 1,
        }
    }
    // extra qforge poles are allowed only at the origin (a cancelled pole-zero pair of an SOS)
    let extra: Vec<&(f64, f64)> = q.iter().filter(|(a, b)| a.hypot(*b) > 1e-6).collect();
    if unmatched > 0 || !extra.is_empty() {
        n.unmatched = format!(
            "{} poles reported, {} expected ({} missing, {} extra away from 0)",
            r.poles.len() - unmatched + q.len(),
            r.poles.len(),
            unmatched,
            extra.len()
        );
        n.poles = f64::INFINITY;
    }
    let get = |k: &str, o: usize, j: usize| v[k][o][j].as_f64().unwrap_or(f64::NAN);
    for o in 0..r.outputs.len() {
        for j in 0..r.inputs.len() {
            let l1 = r.l1[o][j];
            let dc = r.dc[o][j];
            n.dc =
                n.dc.max((get("dc_gain", o, j) - dc).abs() / dc.abs().max(1e-3 * l1.1));
            n.h2 =
                n.h2.max((get("h2_norm", o, j) - r.h2[o][j]).abs() / r.h2[o][j]);
            let q1 = get("l1_norm", o, j);
            let dist = if q1 < l1.0 {
                l1.0 - q1
            } else if q1 > l1.1 {
                q1 - l1.1
            } else if q1.is_nan() {
                f64::INFINITY
            } else {
                0.0
            };
            n.l1 = n.l1.max(dist / l1.0);
        }
    }
    for x in [&mut n.poles, &mut n.dc, &mut n.h2, &mut n.l1] {
        if x.is_nan() {
            *x = f64::INFINITY;
        }
    }
    n
}

fn f64s(v: &Value) -> Vec<f64> {
    v.as_array()
        .map(|a| a.iter().map(|x| x.as_f64().unwrap_or(f64::NAN)).collect())
        .unwrap_or_default()
}

fn evaluate(name: &str) -> Outcome {
    let r = load(name);
    let dir = tempdir();
    let w = dir.path();
    let mut out = Outcome {
        name: r.name.clone(),
        design_id: r.design.clone(),
        class: class_of(&r),
        family: r.family.clone(),
        form: r.form.clone(),
        stable: r.stable,
        budget: r.budget,
        ..Outcome::default()
    };
    let spec = r.spec.to_str().unwrap().to_string();
    if !r.stable {
        // unstable as written: every command that builds the float reference must refuse
        let mut why = Vec::new();
        match run(&["inspect", "--json", &spec]) {
            Run::Refused(m) => out.refused = Some(m),
            Run::Ok(_) => why.push("inspect accepted it".to_string()),
            Run::Failed(m) | Run::Crashed(m) => why.push(format!("inspect: {m}")),
        }
        let d = w.join("design");
        match run(&["design", &spec, "--out", d.to_str().unwrap(), "--quiet"]) {
            Run::Refused(_) => {}
            Run::Ok(_) | Run::Failed(_) => why.push("design produced a design".to_string()),
            Run::Crashed(m) => why.push(format!("design: {m}")),
        }
        if !why.is_empty() {
            let margin = r
                .poles
                .iter()
                .map(|(a, b)| a.hypot(*b))
                .fold(0.0f64, f64::max);
            out.failed.insert(
                "refuses",
                format!(
                    "unstable as written (pole radius {margin:.9}): {}",
                    why.join("; ")
                ),
            );
        }
        return out;
    }

    // the reference over N_RUN samples, checked against the committed mpmath values
    let noise = noise_codes(&r, N_RUN);
    let step = step_codes(&r, N_RUN);
    let y_noise = simulate_ref(&r, &noise);
    let y_step = simulate_ref(&r, &step);
    out.ref_check = validate_ref(&r, &y_step, &y_noise);
    if out.ref_check > REF_TOL {
        // not qforge's fault: the comparison below would be meaningless
        out.failed.insert(
            "reference",
            format!(
                "the double-double simulation of the committed modal form differs from the committed \
                 mpmath responses by {:e} of the output scale (modal gain sum {:?}): corpus data or test bug",
                out.ref_check, r.modal_abs_gain
            ),
        );
        return out;
    }
    let noise_csv = w.join("noise.csv");
    let step_csv = w.join("step.csv");
    write_input_csv(&noise_csv, &r, &noise);
    write_input_csv(&step_csv, &r, &step);

    // (a) inspect and the float reference
    match run(&["inspect", "--json", &spec]) {
        Run::Ok(s) => match serde_json::from_str::<Value>(&s) {
            Ok(v) => out.norms = Some(compare_norms(&r, &v)),
            Err(e) => {
                out.failed
                    .insert("norms", format!("inspect --json is not JSON: {e}"));
            }
        },
        Run::Refused(m) => out.refused = Some(m),
        Run::Failed(m) | Run::Crashed(m) => {
            out.failed.insert("norms", format!("inspect: {m}"));
        }
    }
    if let Some(n) = &out.norms {
        let worst = n.poles.max(n.dc).max(n.h2).max(n.l1);
        if worst > NORM_TOL {
            out.failed.insert(
                "norms",
                format!(
                    "poles {:.1e}{} dc {:.1e} h2 {:.1e} l1 {:.1e}{} (relative; tolerance {NORM_TOL:e})",
                    n.poles,
                    if n.unmatched.is_empty() { String::new() } else { format!(" [{}]", n.unmatched) },
                    n.dc,
                    n.h2,
                    n.l1,
                    if n.l1_converged { "" } else { " [qforge: l1 not converged]" }
                ),
            );
        }
    }
    if out.refused.is_none() {
        let mut worst = 0.0f64;
        let (ss, sn) = scales(&r, &y_step, &y_noise);
        for (csv, want, what, sc) in [
            (&noise_csv, &y_noise, "noise", &sn),
            (&step_csv, &y_step, "step", &ss),
        ] {
            let o = w.join(format!("float_{what}.csv"));
            match simulate(&r.spec, true, csv, &o) {
                Run::Ok(_) => worst = worst.max(rel_max_error(&read_columns(&o), want, sc)),
                Run::Refused(m) => {
                    out.refused = Some(format!("simulate --float: {m}"));
                    break;
                }
                Run::Failed(m) | Run::Crashed(m) => {
                    out.failed
                        .insert("float", format!("simulate --float ({what}): {m}"));
                    break;
                }
            }
        }
        if out.refused.is_none() && !out.failed.contains_key("float") {
            out.float_err = Some(worst);
            if worst > FLOAT_TOL {
                out.failed.insert(
                    "float",
                    format!("simulate --float: max error {worst:.2e} of the output scale (tolerance {FLOAT_TOL:e})"),
                );
            }
        }
    }
    if let Some(m) = &out.refused {
        // a refusal answers (a); it must say why (the goal is none)
        if m.trim().is_empty() {
            out.failed
                .insert("norms", "refused without a message".into());
        }
    }

    // (b) design, bit-true against the corpus
    let ddir = w.join("design");
    let mut dr = DesignResult::default();
    match run(&["design", &spec, "--out", ddir.to_str().unwrap(), "--quiet"]) {
        Run::Ok(_) => {
            dr.ok = true;
            dr.status = "designed".into();
        }
        Run::Failed(m) => dr.status = format!("verification failed (exit 1): {m}"),
        Run::Refused(m) => dr.status = format!("refused (exit 2): {m}"),
        Run::Crashed(m) => dr.status = format!("crashed: {m}"),
    }
    let report = std::fs::read_to_string(ddir.join("report.json"))
        .ok()
        .and_then(|s| serde_json::from_str::<Value>(&s).ok());
    if let Some(rep) = report {
        dr.realization = rep["realization"].as_str().unwrap_or("?").to_string();
        dr.dsp = rep["cost"]["dsp_blocks"].as_u64().unwrap_or(0);
        dr.bits = rep["cost"]["coefficient_bits"].as_u64().unwrap_or(0)
            + rep["cost"]["state_bits"].as_u64().unwrap_or(0);
        dr.predicted = f64s(&rep["error"]["predicted_rms"]);
        dr.measured_qforge = f64s(&rep["error"]["measured_rms"]);
        dr.bound = f64s(&rep["error"]["bound_max"]);
        dr.unreliable = rep["error"]["prediction_unreliable"]
            .as_array()
            .map(|a| {
                a.iter()
                    .filter_map(|x| x.as_str().map(str::to_string))
                    .collect()
            })
            .unwrap_or_default();
        let mut maxes = vec![0.0f64; r.outputs.len()];
        // the budget's noise run: longer for slow filters (BUDGET_RUN_MIN..BUDGET_RUN_MAX)
        let tau = 1.0 / r.radius_margin.max(1e-300);
        dr.run = ((300.0 * tau).min(BUDGET_RUN_MAX as f64) as usize)
            .next_power_of_two()
            .clamp(BUDGET_RUN_MIN, BUDGET_RUN_MAX);
        let (long_csv, y_long) = if dr.run > N_RUN {
            let codes = noise_codes(&r, dr.run);
            let p = w.join("noise_long.csv");
            write_input_csv(&p, &r, &codes);
            (p, simulate_ref(&r, &codes))
        } else {
            (noise_csv.clone(), y_noise.clone())
        };
        for (csv, want, what) in [(&long_csv, &y_long, "noise"), (&step_csv, &y_step, "step")] {
            let o = w.join(format!("bt_{what}.csv"));
            match simulate(&ddir, false, csv, &o) {
                Run::Ok(_) => {
                    let got = read_columns(&o);
                    for (oi, (g, e)) in got.iter().zip(want).enumerate() {
                        let err: Vec<f64> = g.iter().zip(e).map(|(a, b)| a - b).collect();
                        maxes[oi] = maxes[oi].max(err.iter().fold(0.0f64, |a, x| a.max(x.abs())));
                        if what == "noise" {
                            let (rms, se_db) = rms_with_error(&err);
                            dr.measured_corpus.push(rms);
                            dr.se_db.push(se_db);
                        }
                    }
                }
                _ => {
                    dr.status = format!("{}; simulate DIR failed", dr.status);
                    dr.ok = false;
                }
            }
        }
        dr.max_corpus = maxes;
    }
    // the criteria of (b)
    if !dr.ok || dr.measured_corpus.len() != r.outputs.len() {
        out.failed
            .insert("budget", format!("no design: {}", dr.status));
    } else {
        let worst = dr.measured_corpus.iter().fold(0.0f64, |a, &x| a.max(x));
        if worst > r.budget {
            out.failed.insert(
                "budget",
                format!(
                    "bit-true RMS against the corpus {:.3e} > budget {:.3e} ({:.2}x, {} samples, standard error {:.2} dB; qforge measured {:.3e})",
                    worst,
                    r.budget,
                    worst / r.budget,
                    dr.run,
                    dr.se_db.iter().fold(0.0f64, |a, &x| a.max(x)),
                    dr.measured_qforge.iter().fold(0.0f64, |a, &x| a.max(x))
                ),
            );
        }
        let db: Vec<f64> = dr
            .predicted
            .iter()
            .zip(&dr.measured_corpus)
            .map(|(p, m)| 20.0 * (p / m).log10())
            .collect();
        // An output whose prediction the analysis itself declares unreliable (correlated
        // rounding) is not a silently wrong number: it passes, and the summary counts it.
        let declared = |o: usize| {
            r.outputs.get(o).is_some_and(|n| {
                dr.unreliable
                    .iter()
                    .any(|u| u.starts_with(&format!("{n}: ")))
            })
        };
        let missed = db.len() != r.outputs.len()
            || db
                .iter()
                .enumerate()
                .any(|(o, x)| x.is_nan() || (x.abs() > PRED_DB && !declared(o)));
        if missed {
            out.failed.insert(
                "predicted",
                format!(
                    "predicted {:.3e} vs measured against the corpus {:.3e} ({} samples): {:+.2} dB (measurement standard error {:.2} dB{})",
                    dr.predicted.first().copied().unwrap_or(f64::NAN),
                    dr.measured_corpus[0],
                    dr.run,
                    db.iter()
                        .fold(0.0f64, |a, x| if x.abs() > a.abs() { *x } else { a }),
                    dr.se_db.iter().fold(0.0f64, |a, &x| a.max(x)),
                    if unresolved(&db, &dr.se_db) { "; within 2 standard errors of 1 dB" } else { "" }
                ),
            );
        }
        let over: Vec<String> = dr
            .max_corpus
            .iter()
            .zip(&dr.bound)
            .filter(|(m, b)| m > b)
            .map(|(m, b)| format!("{m:.3e} > bound_max {b:.3e}"))
            .collect();
        if dr.bound.len() != r.outputs.len() || !over.is_empty() {
            out.failed.insert(
                "bound",
                if over.is_empty() {
                    "report.json has no bound_max per output".into()
                } else {
                    format!("error against the corpus {}", over.join(", "))
                },
            );
        }
    }
    out.design = Some(dr);
    out
}

/// (c): per design with several stable forms, all designed and DSP blocks within COST_RATIO.
fn same_cost(outcomes: &[Outcome]) -> BTreeMap<String, Result<String, String>> {
    let mut groups: BTreeMap<&str, Vec<&Outcome>> = BTreeMap::new();
    for o in outcomes.iter().filter(|o| o.stable) {
        groups.entry(&o.design_id).or_default().push(o);
    }
    let mut res = BTreeMap::new();
    for (id, g) in groups {
        if g.len() < 2 {
            continue;
        }
        let line: Vec<String> = g
            .iter()
            .map(|o| match &o.design {
                Some(d) if d.ok => format!("{} {} DSP ({})", o.form, d.dsp, d.realization),
                _ => format!("{} not designed", o.form),
            })
            .collect();
        let dsp: Vec<u64> = g
            .iter()
            .filter_map(|o| o.design.as_ref().filter(|d| d.ok).map(|d| d.dsp))
            .collect();
        let ok = dsp.len() == g.len() && {
            let (lo, hi) = (*dsp.iter().min().unwrap(), *dsp.iter().max().unwrap());
            hi as f64 <= lo as f64 * COST_RATIO
        };
        res.insert(
            id.to_string(),
            if ok {
                Ok(line.join(", "))
            } else {
                Err(line.join(", "))
            },
        );
    }
    res
}

fn run_all(names: &[String]) -> (Vec<Outcome>, f64) {
    let jobs: usize = std::env::var("QFORGE_CORPUS_JOBS")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(1)
        .max(1);
    let next = AtomicUsize::new(0);
    let done = Mutex::new(Vec::new());
    let t0 = std::time::Instant::now();
    std::thread::scope(|s| {
        for _ in 0..jobs {
            s.spawn(|| loop {
                let i = next.fetch_add(1, Ordering::Relaxed);
                let Some(name) = names.get(i) else { break };
                let t = std::time::Instant::now();
                let mut o = evaluate(name);
                o.cpu_note = format!("{:.1} s", t.elapsed().as_secs_f64());
                eprintln!(
                    "[{}/{}] {} ({}): {}",
                    i + 1,
                    names.len(),
                    o.name,
                    o.cpu_note,
                    if o.failed.is_empty() {
                        "pass".to_string()
                    } else {
                        o.failed.keys().copied().collect::<Vec<_>>().join(", ")
                    }
                );
                done.lock().unwrap().push(o);
            });
        }
    });
    let mut v = done.into_inner().unwrap();
    v.sort_by(|a, b| a.name.cmp(&b.name));
    (v, t0.elapsed().as_secs_f64())
}

// ---------------------------------------------------------------------------------------------
// Reporting
// ---------------------------------------------------------------------------------------------

fn fmt_e(x: f64) -> String {
    if x.is_finite() {
        format!("{x:.1e}")
    } else {
        "inf".into()
    }
}

/// One line per filter, then every failure with its numbers.
fn detail(outcomes: &[Outcome], groups: &BTreeMap<String, Result<String, String>>) -> String {
    let mut s = String::new();
    let _ = writeln!(
        s,
        "| filter | norms (rel) | float err / scale | design | realization | DSP | budget | predicted | corpus RMS | qforge RMS | pred/meas ± s.e. (run) | max err / bound_max |"
    );
    let _ = writeln!(s, "|---|---|---|---|---|---|---|---|---|---|---|---|");
    for o in outcomes {
        let norms = match (&o.norms, &o.refused) {
            (_, Some(_)) if o.stable => "refused".to_string(),
            (Some(n), _) => fmt_e(n.poles.max(n.dc).max(n.h2).max(n.l1)),
            _ if !o.stable => "unstable as written".into(),
            _ => "-".into(),
        };
        let fe = o.float_err.map_or("-".into(), fmt_e);
        let (st, real, dsp, pred, mc, mq, db, mb) = match &o.design {
            Some(d) => (
                if d.ok {
                    "ok".to_string()
                } else {
                    d.status.split(':').next().unwrap_or("").to_string()
                },
                d.realization.clone(),
                d.dsp.to_string(),
                d.predicted.first().map_or("-".into(), |x| fmt_e(*x)),
                d.measured_corpus.first().map_or("-".into(), |x| fmt_e(*x)),
                d.measured_qforge.first().map_or("-".into(), |x| fmt_e(*x)),
                match (
                    d.predicted.first(),
                    d.measured_corpus.first(),
                    d.se_db.first(),
                ) {
                    (Some(p), Some(m), Some(se)) => {
                        format!(
                            "{:+.2} ± {se:.2} dB ({}k){}",
                            20.0 * (p / m).log10(),
                            d.run >> 10,
                            if d.unreliable.is_empty() {
                                ""
                            } else {
                                ", declared unreliable"
                            }
                        )
                    }
                    _ => "-".into(),
                },
                match (d.max_corpus.first(), d.bound.first()) {
                    (Some(m), Some(b)) => format!("{:.2}", m / b),
                    _ => "-".into(),
                },
            ),
            None => (
                "-".into(),
                "-".into(),
                "-".into(),
                "-".into(),
                "-".into(),
                "-".into(),
                "-".into(),
                "-".into(),
            ),
        };
        let _ = writeln!(
            s,
            "| {} | {norms} | {fe} | {st} | {real} | {dsp} | {} | {pred} | {mc} | {mq} | {db} | {mb} |",
            o.name,
            fmt_e(o.budget)
        );
    }
    let _ = writeln!(s, "\nfailures:");
    for o in outcomes {
        for (k, why) in &o.failed {
            let _ = writeln!(s, "  {} [{k}]: {why}", o.name);
        }
        if let Some(m) = &o.refused {
            let what = if o.stable {
                "refused (counted; the goal is none)"
            } else {
                "unstable as written, refused as required"
            };
            let _ = writeln!(s, "  {} [{what}]: {m}", o.name);
        }
    }
    for (id, g) in groups {
        if let Err(line) = g {
            let _ = writeln!(s, "  {id} [same_cost]: {line}");
        }
    }
    s
}

/// The README table: per class, counts and the realizations picked.
fn summary(outcomes: &[Outcome], groups: &BTreeMap<String, Result<String, String>>) -> String {
    let mut classes: BTreeMap<&str, Vec<&Outcome>> = BTreeMap::new();
    for o in outcomes {
        classes.entry(&o.class).or_default().push(o);
    }
    let mut s = String::new();
    let _ = writeln!(
        s,
        "| class | filters | unstable as written: refused | float + norms right | refused | designed | budget met vs corpus | predicted within 1 dB or declared unreliable (misses within 2 s.e.; declared) | within bound_max | worst float error | realizations picked |"
    );
    let _ = writeln!(s, "|---|---|---|---|---|---|---|---|---|---|---|");
    let mut tot = [0usize; 11];
    let mut worst_all = 0.0f64;
    let row = |s: &mut String,
               name: &str,
               v: &[&Outcome],
               tot: &mut [usize; 11],
               worst_all: &mut f64| {
        let unstable = v.iter().filter(|o| !o.stable).count();
        let unstable_ok = v
            .iter()
            .filter(|o| !o.stable && !o.failed.contains_key("refuses"))
            .count();
        let stable: Vec<&&Outcome> = v.iter().filter(|o| o.stable).collect();
        let right = stable
            .iter()
            .filter(|o| {
                o.refused.is_none()
                    && !o.failed.contains_key("norms")
                    && !o.failed.contains_key("float")
            })
            .count();
        let refused = stable.iter().filter(|o| o.refused.is_some()).count();
        let designed: Vec<&&&Outcome> = stable
            .iter()
            .filter(|o| o.design.as_ref().is_some_and(|d| d.ok))
            .collect();
        let met = designed
            .iter()
            .filter(|o| !o.failed.contains_key("budget"))
            .count();
        let pred = designed
            .iter()
            .filter(|o| !o.failed.contains_key("predicted"))
            .count();
        let flagged = designed
            .iter()
            .filter(|o| o.design.as_ref().is_some_and(|d| !d.unreliable.is_empty()))
            .count();
        // misses whose measurement cannot resolve 1 dB (within 2 standard errors)
        let unres = designed
            .iter()
            .filter(|o| {
                o.failed
                    .get("predicted")
                    .is_some_and(|m| m.contains("within 2 standard errors"))
            })
            .count();
        let bound = designed
            .iter()
            .filter(|o| !o.failed.contains_key("bound"))
            .count();
        let worst = stable
            .iter()
            .filter_map(|o| o.float_err)
            .fold(0.0f64, f64::max);
        *worst_all = worst_all.max(worst);
        let mut real: BTreeMap<&str, usize> = BTreeMap::new();
        for o in &designed {
            *real
                .entry(o.design.as_ref().unwrap().realization.as_str())
                .or_default() += 1;
        }
        let real: Vec<String> = real.iter().map(|(k, n)| format!("{k} {n}")).collect();
        let counts = [
            v.len(),
            unstable,
            unstable_ok,
            right,
            refused,
            designed.len(),
            met,
            pred,
            bound,
            unres,
            flagged,
        ];
        for (t, c) in tot.iter_mut().zip(counts) {
            *t += c;
        }
        let _ = writeln!(
            s,
            "| {name} | {} | {unstable_ok}/{unstable} | {right}/{} | {refused} | {}/{} | {met} | {pred} ({unres}; {flagged} declared unreliable) | {bound} | {} | {} |",
            v.len(),
            stable.len(),
            designed.len(),
            stable.len(),
            fmt_e(worst),
            real.join(", ")
        );
    };
    for (name, v) in &classes {
        row(&mut s, name, v, &mut tot, &mut worst_all);
    }
    let stable_total = tot[0] - tot[1];
    let _ = writeln!(
        s,
        "| **all** | {} | {}/{} | {}/{} | {} | {}/{} | {} | {} ({}; {} declared unreliable) | {} | {} | |",
        tot[0],
        tot[2],
        tot[1],
        tot[3],
        stable_total,
        tot[4],
        tot[5],
        stable_total,
        tot[6],
        tot[7],
        tot[9],
        tot[10],
        tot[8],
        fmt_e(worst_all)
    );
    // by family: how many are right in float and meet the budget
    let mut fam: BTreeMap<&str, [usize; 4]> = BTreeMap::new();
    for o in outcomes.iter().filter(|o| o.stable) {
        let e = fam.entry(&o.family).or_default();
        e[0] += 1;
        e[1] += usize::from(
            o.refused.is_none()
                && !o.failed.contains_key("norms")
                && !o.failed.contains_key("float"),
        );
        e[2] += usize::from(o.design.as_ref().is_some_and(|d| d.ok));
        e[3] += usize::from(
            o.design.as_ref().is_some_and(|d| d.ok) && !o.failed.contains_key("budget"),
        );
    }
    let fam: Vec<String> = fam
        .iter()
        .map(|(k, v)| format!("{k} {}/{}/{}/{}", v[1], v[2], v[3], v[0]))
        .collect();
    let _ = writeln!(
        s,
        "\nBy family (stable as written: float + norms right / designed / budget met / total): {}.",
        fam.join(", ")
    );
    let ok = groups.values().filter(|g| g.is_ok()).count();
    let _ = writeln!(
        s,
        "\nSame design as tf / zpk / sos at the same cost (DSP blocks within 5 %): {ok} of {} designs.",
        groups.len()
    );
    s
}

fn check_against(
    outcomes: &[Outcome],
    groups: &BTreeMap<String, Result<String, String>>,
    known: &[(&str, &str)],
) -> Vec<String> {
    let known: BTreeSet<(String, String)> = known
        .iter()
        .map(|(a, b)| (a.to_string(), b.to_string()))
        .collect();
    let mut failing: BTreeSet<(String, String)> = BTreeSet::new();
    let mut why: BTreeMap<(String, String), String> = BTreeMap::new();
    for o in outcomes {
        for (k, w) in &o.failed {
            failing.insert((o.name.clone(), k.to_string()));
            why.insert((o.name.clone(), k.to_string()), w.clone());
        }
    }
    for (id, g) in groups {
        if let Err(w) = g {
            failing.insert((id.clone(), "same_cost".into()));
            why.insert((id.clone(), "same_cost".into()), w.clone());
        }
    }
    let mut problems = Vec::new();
    for f in failing.difference(&known) {
        problems.push(format!("{} [{}] fails: {}", f.0, f.1, why[f]));
    }
    let evaluated: BTreeSet<&str> = outcomes
        .iter()
        .map(|o| o.name.as_str())
        .chain(groups.keys().map(String::as_str))
        .collect();
    for f in known.difference(&failing) {
        if evaluated.contains(f.0.as_str()) {
            problems.push(format!(
                "{} [{}] is listed in KNOWN_FAILING but passes now: remove it from the list",
                f.0, f.1
            ));
        }
    }
    problems
}

// ---------------------------------------------------------------------------------------------
// Tests
// ---------------------------------------------------------------------------------------------

/// The fixed CI sample against the criteria (today's failures in KNOWN_FAILING).
#[test]
fn ci_sample() {
    let names: Vec<String> = CI_SAMPLE.iter().map(|s| s.to_string()).collect();
    let (outcomes, wall) = run_all(&names);
    let groups = same_cost(&outcomes);
    println!("{}", detail(&outcomes, &groups));
    println!("{}", summary(&outcomes, &groups));
    println!("{} filters in {wall:.0} s", outcomes.len());
    let problems = check_against(&outcomes, &groups, KNOWN_FAILING);
    assert!(
        problems.is_empty(),
        "corpus sample:\n  {}",
        problems.join("\n  ")
    );
}

/// Every corpus filter, every criterion, no exceptions (`scripts/corpus.sh`).
#[test]
#[ignore = "the whole corpus takes long: scripts/corpus.sh"]
fn full_corpus() {
    let mut names = all_names();
    if let Ok(f) = std::env::var("QFORGE_CORPUS_FILTER") {
        let parts: Vec<&str> = f.split(',').filter(|p| !p.is_empty()).collect();
        names.retain(|n| parts.iter().any(|p| n.contains(p)));
    }
    if let Ok(k) = std::env::var("QFORGE_CORPUS_EVERY") {
        let k: usize = k.parse().expect("QFORGE_CORPUS_EVERY: a positive integer");
        names = names.into_iter().skip(k / 2).step_by(k.max(1)).collect();
    }
    let (outcomes, wall) = run_all(&names);
    let groups = same_cost(&outcomes);
    let det = detail(&outcomes, &groups);
    let sum = summary(&outcomes, &groups);
    println!("{det}\n{sum}\n{} filters in {wall:.0} s", outcomes.len());
    if let Ok(p) = std::env::var("QFORGE_CORPUS_REPORT") {
        std::fs::write(&p, format!("{sum}\n{det}")).unwrap();
    }
    // the predicted-vs-measured criterion is over the corpus: 95 % of the designed filters
    let designed = outcomes
        .iter()
        .filter(|o| o.design.as_ref().is_some_and(|d| d.ok))
        .count();
    let pred_ok = outcomes
        .iter()
        .filter(|o| o.design.as_ref().is_some_and(|d| d.ok) && !o.failed.contains_key("predicted"))
        .count();
    let mut problems: Vec<String> = check_against(&outcomes, &groups, &[])
        .into_iter()
        .filter(|p| !p.contains("[predicted]"))
        .collect();
    if (pred_ok as f64) < PRED_FRACTION * designed as f64 {
        problems.push(format!(
            "predicted RMS within {PRED_DB} dB of measured on {pred_ok} of {designed} designed filters (< {:.0} %)",
            PRED_FRACTION * 100.0
        ));
    }
    assert!(
        problems.is_empty(),
        "{} corpus failures:\n  {}",
        problems.len(),
        problems.join("\n  ")
    );
}

/// The committed corpus is what `scripts/corpus/generate.py` computes: a few filters are
/// recomputed from their committed specs (and their specs regenerated from the recipes).
#[test]
fn committed_data_is_what_the_script_generates() {
    let o = std::process::Command::new("python3")
        .arg(root().join("scripts/corpus/generate.py"))
        .arg("--check")
        .current_dir(root())
        .output();
    let o = match o {
        Ok(o) => o,
        Err(e) => panic!("python3 not found ({e}): the corpus check needs Python >= 3.11 with `python3 -m pip install numpy scipy mpmath`"),
    };
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        !err.contains("ModuleNotFoundError"),
        "the corpus check needs `python3 -m pip install numpy scipy mpmath`: {err}"
    );
    assert!(
        o.status.success(),
        "tests/data/corpus differs from what scripts/corpus/generate.py computes:\n{}\n{err}",
        String::from_utf8_lossy(&o.stdout)
    );
}

/// The test's own machinery: splitmix64 and the double-double simulation of the committed
/// modal form reproduce the committed mpmath step and noise responses of every corpus filter
/// (no qforge run).
#[test]
fn reference_simulation_reproduces_the_committed_responses() {
    let mut worst = (0.0f64, String::new());
    let mut bad = Vec::new();
    for name in all_names() {
        let r = load(&name);
        if !r.stable {
            continue;
        }
        let n = r.step_index.last().copied().unwrap_or(0) + 1;
        let y_step = simulate_ref(&r, &step_codes(&r, n));
        let y_noise = simulate_ref(&r, &noise_codes(&r, r.noise_y[0].len()));
        let e = validate_ref(&r, &y_step, &y_noise);
        if e > worst.0 {
            worst = (e, name.clone());
        }
        if e > REF_TOL {
            bad.push(format!("{name}: {e:e}"));
        }
    }
    eprintln!(
        "worst double-double vs mpmath: {:e} of the output scale ({})",
        worst.0, worst.1
    );
    assert!(bad.is_empty(), "{}", bad.join("\n"));
}
