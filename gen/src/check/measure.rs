//! Verification of a quantized design against its float reference.
//!
//! Stimuli are raw input codes (row-major `samples x inputs`), generated deterministically
//! (a fixed-seed xoshiro256** seeded by splitmix64, identical on every machine):
//!
//! - [`uniform_noise`]: i.i.d. uniform codes over each input's full range, independent
//!   across inputs: the stimulus of `budget.output_error_rms` (SCHEMA.md);
//! - [`chirp`]: a linear sweep DC to Nyquist at 0.9 full scale, a different phase per input;
//! - [`sine`]: a 0.9 full-scale sinusoid at the frequency of the reference's peak gain,
//!   each input phased so that its paths to the output of the largest gain add up;
//! - [`step`]: zeros, then every input at its largest code, then at its smallest;
//! - [`constant`] (`dc`): every input at half full scale until the response has settled,
//!   then [`DC_WINDOW`] more samples whose mean error is the DC error (drift);
//! - [`worst_case`] / [`all_worst_cases`]: per output and state register, the sequence that
//!   drives the node to its L1 (worst-case peak) bound, and its negation.
//!
//! [`measure`] runs the bit-true [`Simulator`] and the float reference
//! ([`StateSpace::simulate`] on the exact real values of the same codes) and reports the
//! error per output; [`verify`] runs the whole suite into a [`VerificationReport`], whose
//! [`VerificationReport::check`] lists budget violations. [`write_vectors`] writes test
//! vectors (inputs and the bit-true model's outputs) for HDL simulators.
//!
//! The noise run gives the RMS of the budget's definition; every run contributes to the
//! maximum error and to the overflow count, and has its own RMS. Where an output saturates
//! (its sum clamps), its error is measured against the float reference clipped to the
//! output format: saturating is what the hardware is asked to do there, and clipping is
//! 1-Lipschitz, so the analytic bound still holds.

use crate::error::{Error, Result};
use crate::math::lti::StateSpace;
use crate::realize::float_datapath::NodeSystem;
use crate::spec::{Budget, OverflowPolicy};
use crate::util::csvio;
use qforge_model::{Design, Format, Simulator};
use serde::Serialize;
use std::path::{Path, PathBuf};

/// Default seed of the noise stimulus (the bytes of `"qforge"`).
pub const DEFAULT_SEED: u64 = 0x7166_6f72_6765;
/// Default length of the noise run that measures the RMS error (2^16 samples).
pub const DEFAULT_NOISE_SAMPLES: usize = 1 << 16;
/// Zero-code samples appended after a worst-case sequence, so that its peak (at the last
/// sample of the sequence) lies inside the vector and a pipelined HDL sees it.
pub const WORST_CASE_PAD: usize = 16;
/// Impulse-response samples below this fraction of the node's peak count as zero when the
/// worst-case length is chosen.
pub const WORST_CASE_REL_TOL: f64 = 1e-17;
/// Amplitude of the chirp, as a fraction of full scale.
pub const CHIRP_AMPLITUDE: f64 = 0.9;
/// Amplitude of the sine, as a fraction of full scale.
pub const SINE_AMPLITUDE: f64 = 0.9;
/// Level of the constant (`dc`) stimulus, as a fraction of full scale.
pub const DC_LEVEL: f64 = 0.5;
/// Samples after settling over which the `dc` stimulus' mean error is taken.
pub const DC_WINDOW: usize = 4096;
/// Frequencies (DC to Nyquist) searched for the sine's peak-gain frequency.
pub const SINE_GRID: usize = 4096;

// ---------------------------------------------------------------------------------------
// PRNG

/// A small deterministic PRNG: xoshiro256** seeded through splitmix64.
#[derive(Debug, Clone)]
pub struct Rng {
    s: [u64; 4],
}

fn splitmix64(state: &mut u64) -> u64 {
    *state = state.wrapping_add(0x9e37_79b9_7f4a_7c15);
    let mut z = *state;
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    z ^ (z >> 31)
}

impl Rng {
    /// A generator from a seed (any value, zero included).
    pub fn new(seed: u64) -> Rng {
        let mut sm = seed;
        let s = [
            splitmix64(&mut sm),
            splitmix64(&mut sm),
            splitmix64(&mut sm),
            splitmix64(&mut sm),
        ];
        Rng { s }
    }

    /// The next 64 random bits.
    pub fn next_u64(&mut self) -> u64 {
        let result = self.s[1].wrapping_mul(5).rotate_left(7).wrapping_mul(9);
        let t = self.s[1] << 17;
        self.s[2] ^= self.s[0];
        self.s[3] ^= self.s[1];
        self.s[1] ^= self.s[2];
        self.s[0] ^= self.s[3];
        self.s[2] ^= t;
        self.s[3] = self.s[3].rotate_left(45);
        result
    }

    /// A uniform integer in `[lo, hi]` (unbiased: rejection sampling). `lo <= hi`, and the
    /// range holds at most 2^64 values.
    pub fn uniform_i128(&mut self, lo: i128, hi: i128) -> i128 {
        debug_assert!(lo <= hi);
        let span = (hi - lo + 1) as u128;
        if span > u64::MAX as u128 {
            return lo + self.next_u64() as i128;
        }
        let r = span as u64;
        // Accept x <= u64::MAX - (2^64 mod r): a whole number of copies of [0, r).
        let limit = u64::MAX - (u64::MAX - r + 1) % r;
        loop {
            let x = self.next_u64();
            if x <= limit {
                return lo + (x % r) as i128;
            }
        }
    }
}

// ---------------------------------------------------------------------------------------
// Stimuli

/// A named stimulus: raw input codes, row-major `samples x n_inputs`.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Stimulus {
    /// Name (file stem of its test vectors), e.g. `noise`, `worst_out0_neg`.
    pub name: String,
    /// Number of inputs (columns).
    pub n_inputs: usize,
    /// Raw codes, row-major.
    pub codes: Vec<i64>,
}

impl Stimulus {
    /// A stimulus from its codes (`codes.len()` a multiple of `n_inputs`).
    pub fn new(name: impl Into<String>, n_inputs: usize, codes: Vec<i64>) -> Stimulus {
        Stimulus {
            name: name.into(),
            n_inputs,
            codes,
        }
    }

    /// Number of samples (rows).
    pub fn samples(&self) -> usize {
        self.codes.len().checked_div(self.n_inputs).unwrap_or(0)
    }

    /// The first `max_samples` samples (all of them when shorter).
    pub fn truncated(&self, max_samples: usize) -> Stimulus {
        let n = self.samples().min(max_samples);
        Stimulus {
            name: self.name.clone(),
            n_inputs: self.n_inputs,
            codes: self.codes[..n * self.n_inputs].to_vec(),
        }
    }

    /// The last `max_samples` samples (all of them if shorter): for a worst-case sequence,
    /// the part that drives its node to the bound (the extreme is at the end).
    pub fn tail(&self, max_samples: usize) -> Stimulus {
        let n = self.samples().min(max_samples);
        let start = (self.samples() - n) * self.n_inputs;
        Stimulus {
            name: self.name.clone(),
            n_inputs: self.n_inputs,
            codes: self.codes[start..].to_vec(),
        }
    }

    /// The exact real values `code * 2^-frac`, one row per sample.
    pub fn to_real(&self, formats: &[Format]) -> Vec<Vec<f64>> {
        self.codes
            .chunks_exact(self.n_inputs.max(1))
            .map(|row| {
                row.iter()
                    .zip(formats)
                    .map(|(&c, f)| f.to_real(c))
                    .collect()
            })
            .collect()
    }
}

/// `n` samples of i.i.d. uniform raw codes over each input's full range
/// (`min_raw..=max_raw`), independent across inputs; row-major `n x formats.len()`.
pub fn uniform_noise(formats: &[Format], n: usize, seed: u64) -> Vec<i64> {
    let mut rng = Rng::new(seed);
    let mut out = Vec::with_capacity(n * formats.len());
    for _ in 0..n {
        for f in formats {
            out.push(rng.uniform_i128(f.min_raw(), f.max_raw()) as i64);
        }
    }
    out
}

/// The code nearest to `x` times full scale (`x` in `[-1, 1]`): around zero with the
/// largest code as full scale for a signed format, around the middle code for an unsigned
/// one; clamped to the format.
fn code_at(f: &Format, x: f64) -> i64 {
    let (lo, hi) = (f.min_raw() as f64, f.max_raw() as f64);
    let (mid, half) = if f.signed {
        (0.0, hi)
    } else {
        (0.5 * hi, 0.5 * hi)
    };
    let v = (mid + x * half).round().clamp(lo, hi);
    // Clamp again in the integer domain: `hi as f64` may round up for 64-bit words.
    (v as i128).clamp(f.min_raw(), f.max_raw()) as i64
}

/// A linear frequency sweep from DC (sample 0) to Nyquist (sample `n - 1`) at
/// [`CHIRP_AMPLITUDE`] of full scale (around zero, or the middle code of an unsigned
/// format), on every input; input
/// `i` is shifted by the phase `pi i / inputs`. Row-major `n x formats.len()`.
pub fn chirp(formats: &[Format], n: usize) -> Vec<i64> {
    let m = formats.len().max(1) as f64;
    let denom = (n.max(2) - 1) as f64;
    let mut out = Vec::with_capacity(n * formats.len());
    for k in 0..n {
        // Instantaneous frequency k / (2 (n-1)) cycles per sample; phase = its running sum.
        let kf = k as f64;
        let phase = std::f64::consts::PI * kf * kf / (2.0 * denom);
        for (i, f) in formats.iter().enumerate() {
            let p = phase + std::f64::consts::PI * i as f64 / m;
            out.push(code_at(f, CHIRP_AMPLITUDE * p.sin()));
        }
    }
    out
}

/// The frequency (radians per sample, in `[0, pi]`) where the float system `ss` has its
/// largest gain, with the phase of each input's path at that frequency: the output `o`
/// with the largest `weight[o] sum_i scale[i] |H_oi|` over [`SINE_GRID`] + 1 frequencies
/// (`scale`: each input's amplitude, `weight`: one over each output's range; empty slices
/// mean ones). `None` when every response is zero.
pub fn peak_gain_frequency(
    ss: &StateSpace,
    scale: &[f64],
    weight: &[f64],
) -> Option<(f64, Vec<f64>)> {
    use nalgebra::Complex;
    let (n, m, p) = (ss.n_states(), ss.n_inputs(), ss.n_outputs());
    let ac = ss.a.map(|v| Complex::new(v, 0.0));
    let bc = ss.b.map(|v| Complex::new(v, 0.0));
    // An FIR (structurally nilpotent A): H(z) = sum_t h[t] z^-t over its n + 1 impulse
    // samples, evaluated directly instead of one n x n solve per frequency.
    let fir = (n > 0 && crate::reference::float_reference::structurally_nilpotent(&ss.a))
        .then(|| ss.impulse_response(n + 1));
    let mut best: Option<(f64, f64, Vec<f64>)> = None;
    for k in 0..=SINE_GRID {
        let w = std::f64::consts::PI * k as f64 / SINE_GRID as f64;
        let z = Complex::new(w.cos(), w.sin());
        let x = if n == 0 || fir.is_some() {
            nalgebra::DMatrix::zeros(0, m)
        } else {
            let mut zi = -ac.clone();
            for d in 0..n {
                zi[(d, d)] += z;
            }
            match zi.lu().solve(&bc) {
                Some(x) => x,
                None => continue,
            }
        };
        for o in 0..p {
            let h: Vec<Complex<f64>> = (0..m)
                .map(|i| {
                    if let Some(imp) = &fir {
                        let mut v = Complex::new(0.0, 0.0);
                        for (t, ht) in imp.iter().enumerate() {
                            v += Complex::from_polar(ht[(o, i)], -w * t as f64);
                        }
                        return v;
                    }
                    let mut v = Complex::new(ss.d[(o, i)], 0.0);
                    for r in 0..x.nrows() {
                        v += x[(r, i)] * ss.c[(o, r)];
                    }
                    v
                })
                .collect();
            let g: f64 = h
                .iter()
                .enumerate()
                .map(|(i, v)| v.norm() * scale.get(i).copied().unwrap_or(1.0))
                .sum::<f64>()
                * weight.get(o).copied().unwrap_or(1.0);
            if g.is_finite() && best.as_ref().is_none_or(|b| g > b.1) {
                best = Some((w, g, h.iter().map(|v| v.arg()).collect()));
            }
        }
    }
    best.filter(|b| b.1 > 0.0).map(|(w, _, ph)| (w, ph))
}

/// `n` samples of a sinusoid `cos(w k - phase[i])` of `w` radians per sample at
/// [`SINE_AMPLITUDE`] of full scale on input `i` (the phases make the paths add up at the
/// output with the largest gain, [`peak_gain_frequency`]; the cosine phase keeps a peak at
/// DC a full-amplitude constant). Row-major `n x formats.len()`.
pub fn sine(formats: &[Format], n: usize, w: f64, phase: &[f64]) -> Vec<i64> {
    let mut out = Vec::with_capacity(n * formats.len());
    for k in 0..n {
        for (i, f) in formats.iter().enumerate() {
            let ph = phase.get(i).copied().unwrap_or(0.0);
            out.push(code_at(f, SINE_AMPLITUDE * (w * k as f64 - ph).cos()));
        }
    }
    out
}

/// `n` samples of every input at [`DC_LEVEL`] of full scale. Row-major.
pub fn constant(formats: &[Format], n: usize) -> Vec<i64> {
    let row: Vec<i64> = formats.iter().map(|f| code_at(f, DC_LEVEL)).collect();
    let mut out = Vec::with_capacity(n * formats.len());
    for _ in 0..n {
        out.extend_from_slice(&row);
    }
    out
}

/// The code zero clamped into the format (zero itself for every signed or unsigned format).
fn zero_code(f: &Format) -> i64 {
    0i128.clamp(f.min_raw(), f.max_raw()) as i64
}

/// Steps on all inputs: code 0 for `lead` samples, then every input at its largest code
/// for `hold` samples, then at its smallest code for `hold` samples.
pub fn step(formats: &[Format], lead: usize, hold: usize) -> Vec<i64> {
    let mut out = Vec::with_capacity((lead + 2 * hold) * formats.len());
    for _ in 0..lead {
        out.extend(formats.iter().map(zero_code));
    }
    for _ in 0..hold {
        out.extend(formats.iter().map(|f| f.max_raw() as i64));
    }
    for _ in 0..hold {
        out.extend(formats.iter().map(|f| f.min_raw() as i64));
    }
    out
}

/// Block length of the early stop of [`worst_case_len`].
const DECAY_BLOCK: usize = 1024;

/// The impulse responses `h[input][k]` of the float node system from every input to node
/// (sum) `node`, `k < len`. With `early_stop`, a path ends after the first whole block of
/// `DECAY_BLOCK` samples below [`WORST_CASE_REL_TOL`] times its peak (so the tail never
/// reaches subnormal numbers, which are slow); the second value tells whether every path
/// ended so.
fn node_impulse(
    ns: &NodeSystem,
    node: usize,
    len: usize,
    early_stop: bool,
) -> (Vec<Vec<f64>>, bool) {
    let n = ns.a.nrows();
    let m = ns.b.ncols();
    // The nonzeros of each row of A (the products add them in column order from zero, as
    // a dense row that skips zeros would): an FIR's delay line has one per row.
    let a: Vec<Vec<(usize, f64)>> = (0..n)
        .map(|r| {
            (0..n)
                .filter(|&k| ns.a[(r, k)] != 0.0)
                .map(|k| (k, ns.a[(r, k)]))
                .collect()
        })
        .collect();
    let c: Vec<f64> = (0..n).map(|j| ns.cn[(node, j)]).collect();
    let mut out = Vec::with_capacity(m);
    let mut xn = vec![0.0; n];
    let mut all_decayed = true;
    for i in 0..m {
        let mut h = Vec::with_capacity(len.min(1 << 16));
        if len > 0 {
            h.push(ns.dn[(node, i)]);
        }
        let mut x: Vec<f64> = (0..n).map(|j| ns.b[(j, i)]).collect();
        let (mut peak, mut block_max) = (h.first().map_or(0.0, |v: &f64| v.abs()), 0.0f64);
        let mut decayed = false;
        for k in 1..len {
            let v: f64 = c.iter().zip(&x).map(|(p, q)| p * q).sum();
            h.push(v);
            peak = peak.max(v.abs());
            block_max = block_max.max(v.abs());
            if early_stop && k % DECAY_BLOCK == 0 {
                if block_max <= WORST_CASE_REL_TOL * peak || !block_max.is_finite() {
                    decayed = true;
                    break;
                }
                block_max = 0.0;
            }
            for (r, v) in xn.iter_mut().enumerate() {
                *v = a[r].iter().map(|&(j, p)| p * x[j]).sum();
            }
            std::mem::swap(&mut x, &mut xn);
            if x.iter().all(|v| *v == 0.0) {
                // The state vanished (an FIR, after at most n samples): every later sample
                // is exactly zero.
                if !early_stop {
                    h.resize(len, 0.0);
                }
                decayed = true;
                break;
            }
        }
        // Ran to `len`: decayed if the last (partial) block is below the tolerance.
        decayed |= len > 1 && block_max <= WORST_CASE_REL_TOL * peak;
        all_decayed &= decayed;
        out.push(h);
    }
    (out, all_decayed)
}

/// The worst-case length of node `node`: one past the last impulse-response sample (over
/// all inputs) above [`WORST_CASE_REL_TOL`] times the node's peak, computing at most
/// `max_len` samples (a path stops early once a whole block of 1024 samples is below the
/// tolerance). Returns the length and whether the response had not decayed within
/// `max_len` (then the worst case is truncated and reaches less than the bound).
pub fn worst_case_len(ns: &NodeSystem, node: usize, max_len: usize) -> (usize, bool) {
    let (h, decayed) = node_impulse(ns, node, max_len, true);
    let peak = h
        .iter()
        .flat_map(|v| v.iter())
        .fold(0.0f64, |p, v| p.max(v.abs()));
    if !peak.is_finite() {
        return (max_len.max(1), true);
    }
    let tol = WORST_CASE_REL_TOL * peak;
    let last = h
        .iter()
        .filter_map(|v| v.iter().rposition(|x| x.abs() > tol))
        .max()
        .unwrap_or(0);
    (last + 1, !decayed)
}

/// The worst-case stimuli of node (sum) `node` of the float node system: with `h_i` its
/// impulse response from input `i` (length `len`), `u_i[k] = sign(h_i[len-1-k])` times
/// full scale (`max_raw` for +, `min_raw` for -, code 0 where `h` is exactly zero), then
/// [`WORST_CASE_PAD`] zero codes. The node reaches its extreme at sample `len - 1`.
/// Returns `(positive, negative)`: the second has every sign inverted.
pub fn worst_case(
    ns: &NodeSystem,
    node: usize,
    formats: &[Format],
    len: usize,
) -> (Vec<i64>, Vec<i64>) {
    let (h, _) = node_impulse(ns, node, len, false);
    let m = formats.len();
    let total = len + WORST_CASE_PAD;
    let mut pos = Vec::with_capacity(total * m);
    let mut neg = Vec::with_capacity(total * m);
    for k in 0..total {
        for (i, f) in formats.iter().enumerate() {
            let v = if k < len { h[i][len - 1 - k] } else { 0.0 };
            let (hi, lo, z) = (f.max_raw() as i64, f.min_raw() as i64, zero_code(f));
            if v > 0.0 {
                pos.push(hi);
                neg.push(lo);
            } else if v < 0.0 {
                pos.push(lo);
                neg.push(hi);
            } else {
                pos.push(z);
                neg.push(z);
            }
        }
    }
    (pos, neg)
}

/// The worst cases of every output (`worst_out<i>`, `worst_out<i>_neg`) and every state
/// register (`worst_x<j>`, `worst_x<j>_neg`), each of the length [`worst_case_len`] finds
/// (at most `max_len`). The second value lists the names whose response did not decay
/// within `max_len` samples (their worst case is truncated).
pub fn all_worst_cases(
    ns: &NodeSystem,
    formats: &[Format],
    max_len: usize,
) -> (Vec<Stimulus>, Vec<String>) {
    let m = formats.len();
    let mut out = Vec::new();
    let mut truncated = Vec::new();
    let nodes = ns
        .output_sum
        .iter()
        .enumerate()
        .map(|(i, &s)| (format!("worst_out{i}"), s))
        .chain(
            ns.state_sum
                .iter()
                .enumerate()
                .map(|(j, &s)| (format!("worst_x{j}"), s)),
        );
    for (name, node) in nodes {
        let (len, trunc) = worst_case_len(ns, node, max_len);
        if trunc {
            truncated.push(name.clone());
        }
        let (p, n) = worst_case(ns, node, formats, len);
        out.push(Stimulus::new(format!("{name}_neg"), m, n));
        out.insert(out.len() - 1, Stimulus::new(name, m, p));
    }
    (out, truncated)
}

// ---------------------------------------------------------------------------------------
// Measurement

/// The error of one output over one run, in output units (bit-true minus float).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct OutputError {
    /// Output port name.
    pub name: String,
    /// RMS of the error (bias included).
    pub rms: f64,
    /// Largest absolute error.
    pub max_abs: f64,
    /// Sample where the largest absolute error occurred.
    pub max_at: usize,
    /// Mean error (bias).
    pub mean: f64,
    /// Largest absolute float reference value (how far the run drove the output).
    pub reference_peak: f64,
    /// The smallest distance of the float reference from the edges of the output format
    /// over the run (negative: the reference left the format's range).
    pub reference_headroom: f64,
    /// Whether the error is against the float reference clipped to the output format (the
    /// output saturates).
    pub clipped_reference: bool,
    /// Mean error over the last [`DC_WINDOW`] samples (the DC error of the `dc` stimulus).
    pub settled_mean: f64,
    /// Overflow (saturation) events of this output's sum.
    pub overflow_events: u64,
}

/// The result of one stimulus.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Measurement {
    /// Samples run.
    pub samples: usize,
    /// Per output, in port order.
    pub outputs: Vec<OutputError>,
    /// All overflow (saturation or wrap) events of the bit-true run.
    pub overflow_events: u64,
    /// Overflow events of the sums that write states and signals (not outputs).
    pub internal_overflow_events: u64,
    /// Overflow events per sum, in design order.
    pub overflow_events_per_sum: Vec<u64>,
}

/// `x > limit`, or `x` is NaN (a NaN measurement is never within a limit).
fn exceeds(x: f64, limit: f64) -> bool {
    x > limit || x.is_nan()
}

/// A broken invariant of the verification: the design, its reference and its stimuli are
/// all built by qforge, so a mismatch between them is a bug, not bad input.
fn internal(msg: String) -> Error {
    Error::Internal(msg)
}

fn check_shapes(design: &Design, reference: &StateSpace, stimulus: &Stimulus) -> Result<()> {
    if reference.n_inputs() != design.inputs.len() || reference.n_outputs() != design.outputs.len()
    {
        return Err(internal(format!(
            "verify: the reference has {} inputs and {} outputs, the design {} and {}",
            reference.n_inputs(),
            reference.n_outputs(),
            design.inputs.len(),
            design.outputs.len()
        )));
    }
    if stimulus.n_inputs != design.inputs.len()
        || !stimulus
            .codes
            .len()
            .is_multiple_of(stimulus.n_inputs.max(1))
    {
        return Err(internal(format!(
            "verify: stimulus `{}` has {} columns, the design {} inputs",
            stimulus.name,
            stimulus.n_inputs,
            design.inputs.len()
        )));
    }
    Ok(())
}

fn model_err(design: &Design, stimulus: &str, e: qforge_model::ModelError) -> Error {
    internal(format!(
        "verify: design `{}`, stimulus `{stimulus}`: {e}",
        design.name
    ))
}

fn measure_with(
    sim: &mut Simulator,
    design: &Design,
    reference: &StateSpace,
    stimulus: &Stimulus,
) -> Result<Measurement> {
    check_shapes(design, reference, stimulus)?;
    sim.reset();
    let out = sim
        .run(&stimulus.codes)
        .map_err(|e| model_err(design, &stimulus.name, e))?;
    let in_fmt: Vec<Format> = design.inputs.iter().map(|p| p.format).collect();
    let y = reference.simulate(&stimulus.to_real(&in_fmt));
    let p = design.outputs.len();
    let n = stimulus.samples();
    let stats = sim.stats();
    let mut outputs = Vec::with_capacity(p);
    for (o, port) in design.outputs.iter().enumerate() {
        let sum_index = design
            .sums
            .iter()
            .position(|s| s.target == qforge_model::Target::Output(o));
        let clipped =
            sum_index.is_some_and(|j| design.sums[j].overflow == qforge_model::Overflow::Saturate);
        let (lo, hi) = (port.format.min_value(), port.format.max_value());
        let (mut sum, mut sq, mut max_abs, mut max_at, mut peak) = (0.0, 0.0, 0.0f64, 0, 0.0f64);
        let (mut headroom, mut tail) = (f64::INFINITY, 0.0);
        let tail_from = n.saturating_sub(DC_WINDOW);
        for k in 0..n {
            let r = y[k][o];
            let r_seen = if clipped { r.clamp(lo, hi) } else { r };
            let e = port.format.to_real(out[k * p + o]) - r_seen;
            sum += e;
            sq += e * e;
            if k >= tail_from {
                tail += e;
            }
            // A NaN error is reported as the maximum.
            if exceeds(e.abs(), max_abs) {
                max_abs = e.abs();
                max_at = k;
            }
            peak = peak.max(r.abs());
            headroom = headroom.min((hi - r).min(r - lo));
        }
        let nf = n.max(1) as f64;
        outputs.push(OutputError {
            name: port.name.clone(),
            rms: (sq / nf).sqrt(),
            max_abs,
            max_at,
            mean: sum / nf,
            reference_peak: peak,
            reference_headroom: headroom,
            clipped_reference: clipped,
            settled_mean: tail / (n - tail_from).max(1) as f64,
            overflow_events: sum_index.map_or(0, |j| stats.overflow_events[j]),
        });
    }
    let internal_overflow_events = design
        .sums
        .iter()
        .zip(&stats.overflow_events)
        .filter(|(s, _)| !matches!(s.target, qforge_model::Target::Output(_)))
        .map(|(_, n)| n)
        .sum();
    Ok(Measurement {
        samples: n,
        outputs,
        overflow_events: stats.total_overflows(),
        internal_overflow_events,
        overflow_events_per_sum: stats.overflow_events.clone(),
    })
}

/// Runs the bit-true model of `design` and the float `reference` on the same raw inputs
/// (the reference gets the exact values `code * 2^-frac`), both from the zero state, and
/// measures the error of every output (`code * 2^-frac` minus float) and the overflow
/// events of the bit-true run.
pub fn measure(
    design: &Design,
    reference: &StateSpace,
    stimulus: &Stimulus,
) -> Result<Measurement> {
    let mut sim = Simulator::new(design).map_err(|e| model_err(design, &stimulus.name, e))?;
    measure_with(&mut sim, design, reference, stimulus)
}

// ---------------------------------------------------------------------------------------
// The suite

/// What [`verify`] runs.
#[derive(Debug, Clone, PartialEq)]
pub struct VerifyOptions {
    /// Samples of the uniform noise run (the RMS measurement); at least 2^16.
    pub noise_samples: usize,
    /// Seed of the noise.
    pub seed: u64,
    /// Samples of the chirp.
    pub chirp_samples: usize,
    /// Samples of the sine.
    pub sine_samples: usize,
    /// Zero samples before the step.
    pub step_lead: usize,
    /// Samples at the largest, then at the smallest code.
    pub step_hold: usize,
    /// Longest worst-case sequence (before padding).
    pub worst_case_max_len: usize,
    /// The analytic bound on |bit-true - float| per output, when one was computed; a
    /// measured error above it is a violation (the bound is wrong; with
    /// `overflow = "saturate_internal"` only on stimuli without an overflow event). It is
    /// also the headroom a reference needs to "fit" its output format.
    pub bound_max: Option<Vec<f64>>,
}

impl Default for VerifyOptions {
    fn default() -> Self {
        VerifyOptions {
            noise_samples: DEFAULT_NOISE_SAMPLES,
            seed: DEFAULT_SEED,
            chirp_samples: 8192,
            sine_samples: 8192,
            step_lead: 8,
            step_hold: 4096,
            worst_case_max_len: 1 << 16,
            bound_max: None,
        }
    }
}

/// Every stimulus of the suite, in order: `noise`, `chirp`, `sine` (then `sine_node` when
/// an internal node saturates), `step`, `dc`, then the worst cases of [`all_worst_cases`].
/// The second value names the truncated worst cases.
/// The sine is at the float node system's peak-gain frequency ([`peak_gain_frequency`];
/// at DC when there is none); the constant input runs until every output's impulse
/// response has decayed ([`worst_case_len`], at most `worst_case_max_len`), then
/// [`DC_WINDOW`] samples more.
pub fn suite(
    design: &Design,
    ns: &NodeSystem,
    options: &VerifyOptions,
) -> (Vec<Stimulus>, Vec<String>) {
    let f: Vec<Format> = design.inputs.iter().map(|p| p.format).collect();
    let m = f.len();
    let scale: Vec<f64> = f.iter().map(|x| x.max_abs()).collect();
    let (w, phase) =
        peak_gain_frequency(&ns.io_system(), &scale, &[]).unwrap_or((0.0, vec![0.0; m]));
    let settle = ns
        .output_sum
        .iter()
        .map(|&o| worst_case_len(ns, o, options.worst_case_max_len).0)
        .max()
        .unwrap_or(0);
    let mut s = vec![
        Stimulus::new(
            "noise",
            m,
            uniform_noise(&f, options.noise_samples, options.seed),
        ),
        Stimulus::new("chirp", m, chirp(&f, options.chirp_samples)),
        Stimulus::new("sine", m, sine(&f, options.sine_samples, w, &phase)),
        Stimulus::new("step", m, step(&f, options.step_lead, options.step_hold)),
        Stimulus::new("dc", m, constant(&f, settle + DC_WINDOW)),
    ];
    // A design whose internal nodes saturate (`saturate_internal`) also gets the sine that
    // drives an internal node closest to its format's range: where it overflows first.
    let weight: Vec<f64> = design
        .sums
        .iter()
        .map(|sum| {
            let internal = !matches!(sum.target, qforge_model::Target::Output(_));
            match design.target_format(sum.target) {
                Some(t) if internal && sum.overflow == qforge_model::Overflow::Saturate => {
                    1.0 / t.max_abs()
                }
                _ => 0.0,
            }
        })
        .collect();
    if weight.iter().any(|&x| x > 0.0) {
        if let Some((w, phase)) = peak_gain_frequency(&ns.node_system(), &scale, &weight) {
            s.insert(
                3,
                Stimulus::new("sine_node", m, sine(&f, options.sine_samples, w, &phase)),
            );
        }
    }
    let (w, truncated) = all_worst_cases(ns, &f, options.worst_case_max_len);
    s.extend(w);
    (s, truncated)
}

/// One stimulus of the report.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct StimulusResult {
    /// Stimulus name.
    pub name: String,
    /// Its measurement.
    #[serde(flatten)]
    pub measurement: Measurement,
}

/// The summary of a verification.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct VerificationSummary {
    /// Output port names.
    pub outputs: Vec<String>,
    /// RMS error per output, from the noise run (the budget's definition).
    pub measured_rms: Vec<f64>,
    /// Mean error per output, from the noise run.
    pub measured_mean: Vec<f64>,
    /// Largest absolute error per output over every stimulus.
    pub measured_max: Vec<f64>,
    /// The stimulus where each output's largest error occurred.
    pub measured_max_stimulus: Vec<String>,
    /// DC error per output: the mean error over the last [`DC_WINDOW`] samples of the `dc`
    /// stimulus (every input constant at [`DC_LEVEL`] of full scale).
    pub dc_error: Vec<f64>,
    /// Overflow (saturation or wrap) events over every run.
    pub saturation_events: u64,
    /// Overflow events per sum over every run.
    pub overflow_events_per_sum: Vec<u64>,
    /// Samples of the noise run.
    pub noise_samples: usize,
    /// Worst cases whose impulse response had not decayed within the length limit.
    pub truncated_worst_cases: Vec<String>,
    /// The analytic bound per output the maximum was checked against, if any.
    pub bound_max: Option<Vec<f64>>,
}

/// Per-stimulus results and a summary; serializes to the report's `verification`.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct VerificationReport {
    /// Every stimulus, in run order.
    pub stimuli: Vec<StimulusResult>,
    /// The summary.
    pub summary: VerificationSummary,
}

/// Runs the whole suite ([`suite`]) on `design` against `reference` (the float
/// input-output system; `ns` the float node system of the same structure, for the worst
/// cases). The noise run measures the RMS; every run the maximum error and overflows.
pub fn verify(
    design: &Design,
    reference: &StateSpace,
    ns: &NodeSystem,
    options: &VerifyOptions,
) -> Result<VerificationReport> {
    if options.noise_samples == 0 {
        return Err(internal("verify: the noise run needs samples".into()));
    }
    let mut sim = Simulator::new(design).map_err(|e| model_err(design, "(compile)", e))?;
    let (stimuli, truncated) = suite(design, ns, options);
    let p = design.outputs.len();
    let mut results = Vec::with_capacity(stimuli.len());
    let mut measured_max = vec![0.0f64; p];
    let mut max_stim = vec![String::new(); p];
    let mut per_sum = vec![0u64; design.sums.len()];
    let mut total = 0;
    for s in &stimuli {
        let m = measure_with(&mut sim, design, reference, s)?;
        for (o, e) in m.outputs.iter().enumerate() {
            if exceeds(e.max_abs, measured_max[o]) {
                measured_max[o] = e.max_abs;
                max_stim[o] = s.name.clone();
            }
        }
        total += m.overflow_events;
        for (a, b) in per_sum.iter_mut().zip(&m.overflow_events_per_sum) {
            *a += b;
        }
        results.push(StimulusResult {
            name: s.name.clone(),
            measurement: m,
        });
    }
    let noise = &results[0].measurement;
    let dc_error = results
        .iter()
        .find(|r| r.name == "dc")
        .map_or(vec![f64::NAN; p], |r| {
            r.measurement
                .outputs
                .iter()
                .map(|e| e.settled_mean)
                .collect()
        });
    let summary = VerificationSummary {
        outputs: design.outputs.iter().map(|o| o.name.clone()).collect(),
        measured_rms: noise.outputs.iter().map(|e| e.rms).collect(),
        measured_mean: noise.outputs.iter().map(|e| e.mean).collect(),
        dc_error,
        measured_max,
        measured_max_stimulus: max_stim,
        saturation_events: total,
        overflow_events_per_sum: per_sum,
        noise_samples: noise.samples,
        truncated_worst_cases: truncated,
        bound_max: options.bound_max.clone(),
    };
    Ok(VerificationReport {
        stimuli: results,
        summary,
    })
}

/// What a budget violation is about (whether a tighter word-length margin can fix it).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum ViolationKind {
    /// An RMS error above its limit (noise or another stimulus).
    Rms,
    /// A maximum error above `output_error_max`.
    Max,
    /// The DC error above `output_error_dc`.
    Dc,
    /// A measured error above the analytic bound: the bound is wrong.
    Bound,
    /// An overflow the policy does not allow.
    Overflow,
}

impl ViolationKind {
    /// Whether narrower error (longer words) can fix it; an overflow or a wrong bound it
    /// cannot.
    pub fn tightening_helps(self) -> bool {
        matches!(
            self,
            ViolationKind::Rms | ViolationKind::Max | ViolationKind::Dc
        )
    }
}

/// One budget violation found in verification.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Violation {
    /// What it is about.
    pub kind: ViolationKind,
    /// The message (output, stimulus, measured value, limit).
    pub message: String,
}

impl VerificationReport {
    /// Whether output `o`'s float reference stays inside the output format on stimulus
    /// `r`, with at least the analytic error bound of headroom (when one is known): then
    /// the bit-true output has no reason to saturate.
    pub fn reference_fits(&self, r: &StimulusResult, o: usize) -> bool {
        let headroom = self
            .summary
            .bound_max
            .as_ref()
            .and_then(|b| b.get(o))
            .copied()
            .unwrap_or(0.0);
        r.measurement.outputs[o].reference_headroom > headroom
    }

    /// The budget violations, one message each (empty when the budget is met), in
    /// [`VerificationReport::violations`] order.
    pub fn check(&self, budget: &Budget) -> Vec<String> {
        self.violations(budget)
            .into_iter()
            .map(|v| v.message)
            .collect()
    }

    /// The budget violations. "Met" means met on every stimulus:
    ///
    /// - the RMS on the noise run within `output_error_rms`, and on the chirp, sine and step
    ///   within their limits ([`Budget::stimulus_rms_limit`]: given, or 3x the RMS budget on
    ///   the chirp and the sine);
    /// - the largest error on every stimulus within `output_error_max` (when given) and
    ///   within the analytic bound (when given; with `saturate_internal` only where nothing
    ///   overflowed);
    /// - the DC error within `output_error_dc` (when given);
    /// - overflow: none at all with `never`; with `saturate` no internal node overflows and
    ///   an output saturates only on a stimulus whose float reference leaves its format;
    ///   with `saturate_internal` no overflow on a stimulus whose every reference fits.
    ///
    /// A NaN measurement is a violation.
    pub fn violations(&self, budget: &Budget) -> Vec<Violation> {
        let mut v = Vec::new();
        for (o, name) in self.summary.outputs.iter().enumerate() {
            self.output_violations(budget, o, name, &mut v);
        }
        self.overflow_violations(budget, &mut v);
        v
    }

    /// The error limits of output `o` (`name`): RMS per stimulus, maximum, analytic bound,
    /// DC error.
    fn output_violations(&self, budget: &Budget, o: usize, name: &str, v: &mut Vec<Violation>) {
        let s = &self.summary;
        let mut push = |kind, message| v.push(Violation { kind, message });
        for r in &self.stimuli {
            let Some((lim, given)) = budget.stimulus_rms_limit(&r.name) else {
                continue;
            };
            let rms = r.measurement.outputs[o].rms;
            if exceeds(rms, lim) {
                let what = if r.name == "noise" {
                    format!(
                        "(uniform noise, {} samples) exceeds budget.output_error_rms = {lim:.3e}",
                        r.measurement.samples
                    )
                } else if given {
                    format!(
                        "on stimulus `{}` exceeds budget.output_error_rms_{} = {lim:.3e}",
                        r.name, r.name
                    )
                } else {
                    format!(
                        "on stimulus `{}` exceeds {} x budget.output_error_rms = {lim:.3e} (the default limit of budget.output_error_rms_{})",
                        r.name,
                        crate::spec::DEFAULT_STIMULUS_RMS_FACTOR,
                        r.name
                    )
                };
                // An error that internal saturation caused is no roundoff: longer
                // words do not fix it.
                let ovf = r.measurement.internal_overflow_events;
                let (kind, cause) = if ovf > 0 {
                    (
                        ViolationKind::Overflow,
                        format!(" ({ovf} internal overflow events on this stimulus)"),
                    )
                } else {
                    (ViolationKind::Rms, String::new())
                };
                push(
                    kind,
                    format!("output `{name}`: measured RMS error {rms:.3e} {what}{cause}"),
                );
            }
        }
        let max = s.measured_max[o];
        if let Some(lim) = budget.output_error_max {
            if exceeds(max, lim) {
                push(ViolationKind::Max, format!(
                    "output `{name}`: measured error {max:.3e} (stimulus `{}`) exceeds budget.output_error_max = {lim:.3e}",
                    s.measured_max_stimulus[o]
                ));
            }
        }
        if let Some(b) = s.bound_max.as_ref().and_then(|b| b.get(o)) {
            for r in &self.stimuli {
                if budget.overflow == OverflowPolicy::SaturateInternal
                    && r.measurement.overflow_events > 0
                {
                    continue;
                }
                let e = r.measurement.outputs[o].max_abs;
                if exceeds(e, *b) {
                    push(ViolationKind::Bound, format!(
                        "output `{name}`: measured error {e:.3e} (stimulus `{}`) exceeds the analytic bound {b:.3e}: the bound is wrong",
                        r.name
                    ));
                    break;
                }
            }
        }
        if let Some(lim) = budget.output_error_dc {
            let dc = s.dc_error.get(o).copied().unwrap_or(f64::NAN);
            if exceeds(dc.abs(), lim) {
                push(ViolationKind::Dc, format!(
                    "output `{name}`: DC error {dc:.3e} (constant input at {DC_LEVEL} of full scale, mean of the last {DC_WINDOW} samples) exceeds budget.output_error_dc = {lim:.3e}"
                ));
            }
        }
    }

    /// The overflow policy: no overflow at all (`never`), no internal overflow and outputs
    /// saturating only where the reference leaves the format (`saturate`), no overflow where
    /// every reference fits (`saturate_internal`).
    fn overflow_violations(&self, budget: &Budget, v: &mut Vec<Violation>) {
        let s = &self.summary;
        let mut push = |kind, message| v.push(Violation { kind, message });
        let sums: Vec<String> = s
            .overflow_events_per_sum
            .iter()
            .enumerate()
            .filter(|(_, &n)| n > 0)
            .map(|(i, n)| format!("sum {i}: {n}"))
            .collect();
        let stims = |f: &dyn Fn(&StimulusResult) -> bool| -> Vec<String> {
            self.stimuli
                .iter()
                .filter(|r| f(r))
                .map(|r| format!("{} ({})", r.name, r.measurement.overflow_events))
                .collect()
        };
        match budget.overflow {
            OverflowPolicy::Never if s.saturation_events > 0 => push(
                ViolationKind::Overflow,
                format!(
                    "{} overflow events with budget.overflow = \"never\" ({}; stimuli {})",
                    s.saturation_events,
                    sums.join(", "),
                    stims(&|r| r.measurement.overflow_events > 0).join(", ")
                ),
            ),
            OverflowPolicy::Never => {}
            OverflowPolicy::Saturate => {
                let internal = stims(&|r| r.measurement.internal_overflow_events > 0);
                if !internal.is_empty() {
                    push(ViolationKind::Overflow, format!(
                    "internal nodes overflowed with budget.overflow = \"saturate\" (internal nodes are scaled never to overflow: the scaling is wrong; {}; stimuli {})",
                    sums.join(", "),
                    internal.join(", ")
                ));
                }
                for (o, name) in s.outputs.iter().enumerate() {
                    let bad: Vec<String> = self
                        .stimuli
                        .iter()
                        .filter(|r| {
                            r.measurement.outputs[o].overflow_events > 0
                                && self.reference_fits(r, o)
                        })
                        .map(|r| {
                            format!("{} ({})", r.name, r.measurement.outputs[o].overflow_events)
                        })
                        .collect();
                    if !bad.is_empty() {
                        push(ViolationKind::Overflow, format!(
                        "output `{name}` saturated on stimuli whose float reference stays inside the output format: {}",
                        bad.join(", ")
                    ));
                    }
                }
            }
            OverflowPolicy::SaturateInternal => {
                let p = s.outputs.len();
                let bad = stims(&|r| {
                    r.measurement.overflow_events > 0 && (0..p).all(|o| self.reference_fits(r, o))
                });
                if !bad.is_empty() {
                    push(ViolationKind::Overflow, format!(
                    "the datapath saturated on stimuli whose float reference stays inside the output format ({}; stimuli {}): the statistical scaling (overflow_sigma = {}) is too tight for them; raise overflow_sigma or use overflow = \"saturate\"",
                    sums.join(", "),
                    bad.join(", "),
                    budget.overflow_sigma.unwrap_or(f64::NAN)
                ));
                }
            }
        }
    }
}

// ---------------------------------------------------------------------------------------
// Test vectors

/// Writes test vectors for every stimulus into `dir` (created if missing):
/// `<name>.in.csv` (raw input codes, header the input port names) and `<name>.out.csv`
/// (the bit-true model's raw output codes from the zero state, header the output port
/// names), each truncated to the first `max_samples` samples. Returns the files written.
pub fn write_vectors(
    dir: &Path,
    design: &Design,
    stimuli: &[Stimulus],
    max_samples: usize,
) -> Result<Vec<PathBuf>> {
    std::fs::create_dir_all(dir).map_err(|e| Error::io(dir, e))?;
    let mut sim = Simulator::new(design).map_err(|e| model_err(design, "(compile)", e))?;
    let in_names: Vec<String> = design.inputs.iter().map(|p| p.name.clone()).collect();
    let out_names: Vec<String> = design.outputs.iter().map(|p| p.name.clone()).collect();
    let mut files = Vec::with_capacity(2 * stimuli.len());
    for s in stimuli {
        if s.n_inputs != design.inputs.len() {
            return Err(internal(format!(
                "write_vectors: stimulus `{}` has {} columns, the design {} inputs",
                s.name,
                s.n_inputs,
                design.inputs.len()
            )));
        }
        let t = s.truncated(max_samples);
        sim.reset();
        let out = sim
            .run(&t.codes)
            .map_err(|e| model_err(design, &s.name, e))?;
        let fin = dir.join(format!("{}.in.csv", s.name));
        let fout = dir.join(format!("{}.out.csv", s.name));
        csvio::write_raw(&fin, &in_names, &t.codes)?;
        csvio::write_raw(&fout, &out_names, &out)?;
        files.push(fin);
        files.push(fout);
    }
    Ok(files)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::realize::float_datapath::FloatDatapath;
    use nalgebra::DMatrix;
    use qforge_model::ir::signed_width;
    use qforge_model::{
        Coefficient, Operand, Overflow, Port, Register, Rounding, Sum, Target, Term,
    };

    fn ss1(a: f64, b: f64, c: f64, d: f64) -> StateSpace {
        let m = |v: f64| DMatrix::from_element(1, 1, v);
        StateSpace::new(m(a), m(b), m(c), m(d)).unwrap()
    }

    /// A plain state-space design (outputs `C x + D u`, then states `A x + B u`) with
    /// coefficients rounded to `coef_frac` fraction bits; zero coefficients left out.
    fn ss_design(
        ss: &StateSpace,
        inputs: &[Format],
        states: &[Format],
        outputs: &[Format],
        coef_frac: i32,
    ) -> Design {
        let (n, m, p) = (ss.n_states(), ss.n_inputs(), ss.n_outputs());
        let mut coefficients = Vec::new();
        let mut sums = Vec::new();
        let add_sum = |target: Target, row: Vec<(f64, Operand)>, coefs: &mut Vec<Coefficient>| {
            let mut terms = Vec::new();
            for (v, op) in row {
                if v == 0.0 {
                    continue;
                }
                let raw = (v * 2f64.powi(coef_frac)).round() as i64;
                let w = signed_width(raw as i128, raw as i128).max(2);
                coefs.push(Coefficient {
                    name: format!("c{}", coefs.len()),
                    raw,
                    format: Format::s(w, coef_frac),
                    value: v,
                });
                terms.push(Term {
                    coef: Some(coefs.len() - 1),
                    operand: op,
                });
            }
            (target, terms)
        };
        let mut pending = Vec::new();
        for i in 0..p {
            let row = (0..n)
                .map(|j| (ss.c[(i, j)], Operand::State(j)))
                .chain((0..m).map(|j| (ss.d[(i, j)], Operand::Input(j))))
                .collect();
            pending.push(add_sum(Target::Output(i), row, &mut coefficients));
        }
        for i in 0..n {
            let row = (0..n)
                .map(|j| (ss.a[(i, j)], Operand::State(j)))
                .chain((0..m).map(|j| (ss.b[(i, j)], Operand::Input(j))))
                .collect();
            pending.push(add_sum(Target::State(i), row, &mut coefficients));
        }
        let mut d = Design {
            format_version: qforge_model::FORMAT_VERSION,
            name: "t".into(),
            generator: "test".into(),
            sample_rate_hz: 1.0,
            realization: "state_space".into(),
            inputs: inputs
                .iter()
                .enumerate()
                .map(|(i, &format)| Port {
                    name: format!("in{i}"),
                    format,
                })
                .collect(),
            outputs: outputs
                .iter()
                .enumerate()
                .map(|(i, &format)| Port {
                    name: format!("out{i}"),
                    format,
                })
                .collect(),
            states: states
                .iter()
                .enumerate()
                .map(|(i, &format)| Register {
                    name: format!("x{i}"),
                    format,
                    note: String::new(),
                })
                .collect(),
            signals: vec![],
            coefficients,
            sums: vec![],
            latency: 1,
            clocks_per_sample: 1,
            schedule: None,
        };
        for (target, terms) in pending {
            let tf = d.target_format(target).unwrap().frac;
            let acc_frac = terms
                .iter()
                .map(|t| d.term_frac(t).unwrap())
                .max()
                .unwrap_or(tf);
            let mut s = Sum {
                target,
                terms,
                acc_width: 128,
                acc_frac,
                rounding: Rounding::Nearest,
                overflow: Overflow::Saturate,
                note: String::new(),
            };
            s.acc_width = d.required_acc_width(&s).unwrap();
            sums.push(s);
        }
        d.sums = sums;
        d.validate().unwrap();
        d
    }

    /// The float state space of a design's quantized coefficients (plain state-space designs
    /// of [`ss_design`] only).
    fn quantized_ss(d: &Design) -> StateSpace {
        let (n, m, p) = (d.states.len(), d.inputs.len(), d.outputs.len());
        let mut ss = StateSpace {
            a: DMatrix::zeros(n, n),
            b: DMatrix::zeros(n, m),
            c: DMatrix::zeros(p, n),
            d: DMatrix::zeros(p, m),
        };
        for s in &d.sums {
            for t in &s.terms {
                let v = t.coef.map_or(1.0, |c| d.coefficients[c].quantized_value());
                match (s.target, t.operand) {
                    (Target::State(i), Operand::State(j)) => ss.a[(i, j)] += v,
                    (Target::State(i), Operand::Input(j)) => ss.b[(i, j)] += v,
                    (Target::Output(i), Operand::State(j)) => ss.c[(i, j)] += v,
                    (Target::Output(i), Operand::Input(j)) => ss.d[(i, j)] += v,
                    _ => unreachable!(),
                }
            }
        }
        ss
    }

    fn lowpass(state: Format) -> (Design, StateSpace, NodeSystem) {
        // x <- 0.75 x + 0.5 u, y = x: DC gain and L1 norm 2.
        let ss = ss1(0.75, 0.5, 1.0, 0.0);
        let s16 = Format::s(16, 15);
        let d = ss_design(&ss, &[s16], &[state], &[Format::s(18, 16)], 17);
        let ns = FloatDatapath::from_state_space(&ss, "t")
            .node_system()
            .unwrap();
        (d, ss, ns)
    }

    fn budget(rms: f64, max: Option<f64>, overflow: OverflowPolicy) -> Budget {
        Budget {
            output_error_max: max,
            overflow,
            overflow_sigma: (overflow == OverflowPolicy::SaturateInternal).then_some(4.5),
            ..Budget::rms(rms)
        }
    }

    #[test]
    fn noise_is_uniform_independent_and_deterministic() {
        let f = [Format::s(16, 15), Format::u(3, 0), Format::s(4, 3)];
        let n = 1 << 16;
        let u = uniform_noise(&f, n, DEFAULT_SEED);
        assert_eq!(u.len(), n * 3);
        assert_eq!(u, uniform_noise(&f, n, DEFAULT_SEED));
        assert_ne!(u, uniform_noise(&f, n, DEFAULT_SEED + 1));
        let col =
            |c: usize| -> Vec<f64> { u.iter().skip(c).step_by(3).map(|&v| v as f64).collect() };
        for (c, fmt) in f.iter().enumerate() {
            let v = col(c);
            assert!(
                v.iter().all(|&x| fmt.contains(x as i128)),
                "column {c} in range"
            );
            let mean = v.iter().sum::<f64>() / n as f64;
            let var = v.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / n as f64;
            let span = (fmt.max_raw() - fmt.min_raw() + 1) as f64;
            let (m0, v0) = (
                (fmt.max_raw() + fmt.min_raw()) as f64 / 2.0,
                (span * span - 1.0) / 12.0,
            );
            // 5 standard errors of the mean; variance within 2 %.
            assert!(
                (mean - m0).abs() < 5.0 * (v0 / n as f64).sqrt(),
                "mean {c}: {mean} vs {m0}"
            );
            assert!((var / v0 - 1.0).abs() < 0.02, "variance {c}: {var} vs {v0}");
        }
        // Both extremes of the small formats are hit, every code of u3.0 about equally often.
        for c in [1, 2] {
            let v = col(c);
            assert!(v.contains(&(f[c].min_raw() as f64)) && v.contains(&(f[c].max_raw() as f64)));
        }
        let mut hist = [0usize; 8];
        col(1).iter().for_each(|&x| hist[x as usize] += 1);
        assert!(
            hist.iter()
                .all(|&h| (h as f64 - n as f64 / 8.0).abs() < 5.0 * 90.0),
            "{hist:?}"
        );
        // Independent across inputs and across time: correlations ~ 1/sqrt(n) = 0.004.
        let corr = |a: &[f64], b: &[f64]| {
            let (ma, mb) = (
                a.iter().sum::<f64>() / a.len() as f64,
                b.iter().sum::<f64>() / b.len() as f64,
            );
            let cov: f64 = a.iter().zip(b).map(|(x, y)| (x - ma) * (y - mb)).sum();
            let va: f64 = a.iter().map(|x| (x - ma).powi(2)).sum();
            let vb: f64 = b.iter().map(|y| (y - mb).powi(2)).sum();
            cov / (va * vb).sqrt()
        };
        let (c0, c2) = (col(0), col(2));
        assert!(corr(&c0, &c2).abs() < 0.02);
        assert!(corr(&c0[1..], &c0[..n - 1]).abs() < 0.02);
        // A 64-bit input works (the span is 2^64).
        let w = uniform_noise(&[Format::s(64, 0)], 1000, 1);
        assert!(w.iter().any(|&x| x < 0) && w.iter().any(|&x| x > 0));
    }

    #[test]
    fn chirp_and_step_shapes() {
        let f = [Format::s(16, 15), Format::u(8, 0)];
        let c = chirp(&f, 4096);
        assert_eq!(c.len(), 8192);
        let c0: Vec<i64> = c.iter().step_by(2).copied().collect();
        let peak = c0.iter().map(|x| x.abs()).max().unwrap();
        assert!((peak as f64 / 32767.0 - CHIRP_AMPLITUDE).abs() < 1e-3);
        assert_eq!(c0[0], 0); // sin(0)
        let c1: Vec<i64> = c.iter().skip(1).step_by(2).copied().collect();
        assert!(c1.iter().all(|&x| (0..=255).contains(&x)));
        assert_ne!(c1[0], 127); // input 1 has another phase
                                // Near the end the sweep is at Nyquist: the sign alternates sample to sample.
        let tail = &c0[4000..4090];
        assert!(
            tail.windows(2)
                .filter(|w| w[0].signum() != w[1].signum())
                .count()
                > 80
        );
        let s = step(&f, 3, 5);
        assert_eq!(s.len(), 2 * 13);
        assert_eq!(&s[..6], &[0, 0, 0, 0, 0, 0]);
        assert_eq!(&s[6..8], &[32767, 255]);
        assert_eq!(&s[24..26], &[-32768, 0]);
    }

    /// The node value of `ns` at `sample` for a stimulus, in float.
    /// Also returns the largest and the smallest value over the run.
    fn node_value(
        ns: &NodeSystem,
        node: usize,
        f: &[Format],
        s: &Stimulus,
        sample: usize,
    ) -> (f64, f64, f64) {
        let z = ns.node_system().simulate(&s.to_real(f));
        let hi = z.iter().fold(f64::MIN, |p, r| p.max(r[node]));
        let lo = z.iter().fold(f64::MAX, |p, r| p.min(r[node]));
        (z[sample][node], hi, lo)
    }

    /// The value at the end of the worst case is the extreme of the whole run.
    fn assert_extreme(v: f64, hi: f64, lo: f64) {
        let tol = 1e-12 * v.abs();
        if v > 0.0 {
            assert!(hi <= v + tol, "{hi} > {v}");
        } else {
            assert!(lo >= v - tol, "{lo} < {v}");
        }
    }

    #[test]
    fn worst_case_reaches_the_l1_bound() {
        let f = [Format::s(16, 15)];
        let (fmax, fmin) = (f[0].max_value(), f[0].min_value());
        // Positive impulse response: the bound is L1 * full scale.
        let (_, _, ns) = lowpass(Format::s(18, 16));
        let l1 = ns.node_system().l1_norm();
        let (w, trunc) = all_worst_cases(&ns, &f, 1 << 16);
        assert!(trunc.is_empty());
        let names: Vec<&str> = w.iter().map(|s| s.name.as_str()).collect();
        assert_eq!(
            names,
            ["worst_out0", "worst_out0_neg", "worst_x0", "worst_x0_neg"]
        );
        for (k, (node, name)) in [(ns.output_sum[0], "out0"), (ns.state_sum[0], "x0")]
            .iter()
            .enumerate()
        {
            let bound = l1.norm[(*node, 0)];
            assert!((bound - 2.0).abs() < 1e-12);
            for (s, full) in [(&w[2 * k], fmax), (&w[2 * k + 1], fmin)] {
                let at = s.samples() - WORST_CASE_PAD - 1;
                let (v, hi, lo) = node_value(&ns, *node, &f, s, at);
                let want = bound * full;
                assert!(
                    ((v - want) / want).abs() < 1e-9,
                    "{name} {}: {v} vs {want}",
                    s.name
                );
                assert_extreme(v, hi, lo);
            }
        }
        // Alternating impulse response h[k] = 0.5 (-0.75)^(k-1): signs alternate and the
        // extreme is max * (positive part) - min * (negative part).
        let ss = ss1(-0.75, 0.5, 1.0, 0.0);
        let ns = FloatDatapath::from_state_space(&ss, "t")
            .node_system()
            .unwrap();
        let node = ns.output_sum[0];
        let (len, _) = worst_case_len(&ns, node, 1 << 16);
        let (p, n) = worst_case(&ns, node, &f, len);
        let (pos, neg) = (0.5 / (1.0 - 0.5625), 0.5 * 0.75 / (1.0 - 0.5625));
        let want = [pos * fmax - neg * fmin, pos * fmin - neg * fmax];
        for (codes, want) in [(p, want[0]), (n, want[1])] {
            let s = Stimulus::new("w", 1, codes);
            let (v, hi, lo) = node_value(&ns, node, &f, &s, len - 1);
            assert!(((v - want) / want).abs() < 1e-9, "{v} vs {want}");
            assert_extreme(v, hi, lo);
        }
        // A wrong sign anywhere loses the bound: flip one code of the positive sequence.
        let (mut p, _) = worst_case(&ns, node, &f, len);
        p[len - 2] = -p[len - 2] - 1;
        let (v, _, _) = node_value(&ns, node, &f, &Stimulus::new("w", 1, p), len - 1);
        assert!(v < want[0] * (1.0 - 1e-3));
    }

    #[test]
    fn exact_design_has_zero_error() {
        // Output 0: a pure delay (x <- u, y0 = x); output 1: 0.5 u with one more LSB.
        let ss = StateSpace::new(
            DMatrix::zeros(1, 1),
            DMatrix::from_element(1, 1, 1.0),
            DMatrix::from_row_slice(2, 1, &[1.0, 0.0]),
            DMatrix::from_row_slice(2, 1, &[0.0, 0.5]),
        )
        .unwrap();
        let s16 = Format::s(16, 15);
        let d = ss_design(&ss, &[s16], &[s16], &[s16, Format::s(16, 16)], 4);
        let ns = FloatDatapath::from_state_space(&ss, "t")
            .node_system()
            .unwrap();
        let r = verify(&d, &ss, &ns, &VerifyOptions::default()).unwrap();
        assert_eq!(r.summary.noise_samples, 1 << 16);
        assert_eq!(r.summary.measured_rms, vec![0.0, 0.0]);
        assert_eq!(r.summary.measured_max, vec![0.0, 0.0]);
        assert_eq!(r.summary.saturation_events, 0);
        assert!(r
            .check(&budget(0.0, Some(0.0), OverflowPolicy::Never))
            .is_empty());
        let names: Vec<&str> = r.stimuli.iter().map(|s| s.name.as_str()).collect();
        // The test designs saturate every sum: the sine of the internal node joins.
        assert_eq!(
            &names[..6],
            &["noise", "chirp", "sine", "sine_node", "step", "dc"]
        );
        assert_eq!(names.len(), 6 + 2 * 3);
        assert_eq!(r.summary.dc_error, vec![0.0, 0.0]);
        // The runs did drive the outputs (a zero error is not a zero signal).
        let chirp = &r.stimuli[1].measurement;
        assert!(chirp.outputs[0].reference_peak > 0.85 && chirp.outputs[1].reference_peak > 0.4);
        // A half-LSB output (0.5 u in s16.15) does show the rounding error.
        let d2 = ss_design(&ss, &[s16], &[s16], &[s16, s16], 4);
        let m = measure(
            &d2,
            &ss,
            &Stimulus::new("n", 1, uniform_noise(&[s16], 1 << 16, 3)),
        )
        .unwrap();
        assert_eq!(m.outputs[0].max_abs, 0.0);
        let lsb = s16.lsb();
        assert_eq!(m.outputs[1].max_abs, lsb / 2.0);
        // Half of the codes (odd ones) round up by half an LSB: mean lsb/4, rms lsb/sqrt(8).
        assert!((m.outputs[1].mean / (lsb / 4.0) - 1.0).abs() < 0.02);
        assert!((m.outputs[1].rms / (lsb / 8f64.sqrt()) - 1.0).abs() < 0.02);
    }

    #[test]
    fn rounding_noise_matches_theory_and_check_flags_it() {
        // x <- a x + b u with state LSB q = 2^-16 rounded from 33 fraction bits: white error of
        // variance q^2/12 through 1/(1 - a z^-1): RMS q sqrt(1 / (12 (1 - a^2))).
        let ss = ss1(0.9, 0.1, 1.0, 0.0);
        let s16 = Format::s(16, 15);
        let d = ss_design(&ss, &[s16], &[Format::s(18, 16)], &[Format::s(18, 16)], 17);
        let q_ss = quantized_ss(&d);
        let ns = FloatDatapath::from_state_space(&ss, "t")
            .node_system()
            .unwrap();
        let r = verify(&d, &q_ss, &ns, &VerifyOptions::default()).unwrap();
        let a = q_ss.a[(0, 0)];
        let theory = 2f64.powi(-16) * (1.0 / (12.0 * (1.0 - a * a))).sqrt();
        let rms = r.summary.measured_rms[0];
        assert!((rms / theory - 1.0).abs() < 0.1, "{rms} vs {theory}");
        assert!(r.summary.measured_mean[0].abs() < 0.1 * theory);
        // Error bound: 0.5 q / (1 - a) = 5 q.
        let max = r.summary.measured_max[0];
        assert!(max > rms && max <= 0.5 * 2f64.powi(-16) / (1.0 - a) + 1e-12);
        assert_eq!(r.summary.saturation_events, 0);
        // The low-pass peaks at DC: its "sine" is the constant 0.9 full scale, whose error
        // is the deterministic steady-state rounding, not noise; give it its own limit.
        let with_sine = |mut b: Budget| {
            b.stimulus_rms.sine = Some(max);
            b
        };
        assert!(r
            .check(&with_sine(budget(
                1.1 * theory,
                Some(max),
                OverflowPolicy::Never
            )))
            .is_empty());
        let v = r.check(&with_sine(budget(
            0.5 * theory,
            Some(0.5 * max),
            OverflowPolicy::Never,
        )));
        assert_eq!(v.len(), 2, "{v:?}");
        assert!(v[0].contains("output_error_rms") && v[1].contains("output_error_max"));
        // An analytic bound below the measurement is reported.
        let mut r2 = r.clone();
        r2.summary.bound_max = Some(vec![0.5 * max]);
        assert!(r2.check(&budget(1.0, None, OverflowPolicy::Never))[0].contains("analytic bound"));
        // Against the unquantized float design the error also holds the coefficient error.
        let r3 = verify(&d, &ss, &ns, &VerifyOptions::default()).unwrap();
        assert!(r3.summary.measured_rms[0] >= rms * 0.9);
    }

    #[test]
    fn mis_scaled_state_overflows_on_the_worst_case() {
        // |x| reaches 2 (L1 = 2): s18.16 holds [-2, 2), s17.16 only [-1, 1).
        let (good, ss, ns) = lowpass(Format::s(18, 16));
        let r = verify(&good, &ss, &ns, &VerifyOptions::default()).unwrap();
        assert_eq!(r.summary.saturation_events, 0, "{:?}", r.summary);
        assert!(r
            .check(&budget(1.0, None, OverflowPolicy::Never))
            .is_empty());
        let (bad, _, _) = lowpass(Format::s(17, 16));
        let r = verify(&bad, &ss, &ns, &VerifyOptions::default()).unwrap();
        let by = |n: &str| &r.stimuli.iter().find(|s| s.name == n).unwrap().measurement;
        for n in ["worst_x0", "worst_x0_neg", "worst_out0", "step"] {
            assert!(by(n).overflow_events > 0, "{n}");
        }
        // The state sum (sum 1) overflows, the output sum (sum 0) does not.
        assert_eq!(r.summary.overflow_events_per_sum[0], 0);
        assert!(r.summary.overflow_events_per_sum[1] > 0);
        assert_eq!(
            r.summary.saturation_events,
            r.summary.overflow_events_per_sum[1]
        );
        // Saturation also costs accuracy: the maximum error is of the order of the signal.
        assert!(r.summary.measured_max[0] > 0.5);
        let v = r.check(&budget(1.0, None, OverflowPolicy::Never));
        assert_eq!(v.len(), 1);
        assert!(
            v[0].contains("overflow") && v[0].contains("worst_x0"),
            "{v:?}"
        );
        // `saturate` promises internal nodes that never overflow: the state's overflow is
        // a violation (the output did not saturate).
        let v = r.check(&budget(1.0, None, OverflowPolicy::Saturate));
        assert_eq!(v.len(), 1, "{v:?}");
        assert!(v[0].contains("internal nodes overflowed"), "{v:?}");
        // `saturate_internal` allows it only where the reference leaves the output format:
        // here the reference (at most 2 - 2^-15) fits s18.16 on every stimulus.
        let v = r.check(&budget(1.0, None, OverflowPolicy::SaturateInternal));
        assert_eq!(v.len(), 1, "{v:?}");
        assert!(
            v[0].contains("whose float reference stays inside")
                && v[0].contains("step")
                && v[0].contains("overflow_sigma = 4.5"),
            "{v:?}"
        );
        // Serializes (the report's `verification`).
        let j = serde_json::to_value(&r).unwrap();
        assert!(j["summary"]["measured_rms"].is_array());
        assert!(j["stimuli"][0]["outputs"][0]["rms"].is_number());
    }

    #[test]
    fn met_means_met_on_every_stimulus() {
        // A 1-state low-pass (DC gain 2) with a saturating output too narrow for it:
        // s17.16 holds [-1, 1), the worst case reaches 2.
        let ss = ss1(0.75, 0.5, 1.0, 0.0);
        let s16 = Format::s(16, 15);
        let d = ss_design(&ss, &[s16], &[Format::s(18, 16)], &[Format::s(17, 16)], 17);
        let ns = FloatDatapath::from_state_space(&ss, "t")
            .node_system()
            .unwrap();
        let r = verify(&d, &ss, &ns, &VerifyOptions::default()).unwrap();
        let by = |n: &str| r.stimuli.iter().find(|s| s.name == n).unwrap();
        // The output saturates where its reference leaves [-1, 1): the error is measured
        // against the clipped reference, so it stays at the rounding level.
        let step = by("step");
        assert!(step.measurement.outputs[0].overflow_events > 0);
        assert!(step.measurement.outputs[0].clipped_reference);
        assert!(step.measurement.outputs[0].reference_headroom < 0.0);
        assert!(!r.reference_fits(step, 0));
        assert!(
            r.summary.measured_max[0] < 1e-4,
            "{:?}",
            r.summary.measured_max
        );
        assert_eq!(step.measurement.internal_overflow_events, 0);
        assert!(r
            .check(&budget(1e-3, None, OverflowPolicy::Saturate))
            .is_empty());
        // The same saturation on a stimulus whose reference fits is a violation.
        let mut fake = r.clone();
        let i = fake.stimuli.iter().position(|s| s.name == "step").unwrap();
        fake.stimuli[i].measurement.outputs[0].reference_headroom = 0.5;
        let v = fake.check(&budget(1e-3, None, OverflowPolicy::Saturate));
        assert_eq!(v.len(), 1, "{v:?}");
        assert!(
            v[0].contains("saturated on stimuli whose float reference stays inside")
                && v[0].contains("step ("),
            "{v:?}"
        );
        // Per-stimulus RMS: the default (3 x the budget) on the chirp and the sine, and the
        // spec's keys, each named.
        let chirp = by("chirp").measurement.outputs[0].rms;
        let sine = by("sine").measurement.outputs[0].rms;
        let noise = by("noise").measurement.outputs[0].rms;
        let lim = 1.01 * noise.max(chirp / 3.0).max(sine / 3.0);
        assert!(r
            .check(&budget(lim, None, OverflowPolicy::Saturate))
            .is_empty());
        let mut b = budget(lim, None, OverflowPolicy::Saturate);
        b.stimulus_rms.chirp = Some(0.5 * chirp);
        let v = r.check(&b);
        assert_eq!(v.len(), 1, "{v:?}");
        assert!(
            v[0].contains("on stimulus `chirp` exceeds budget.output_error_rms_chirp"),
            "{v:?}"
        );
        let v = r.check(&budget(0.3 * sine, None, OverflowPolicy::Saturate));
        assert!(
            v.iter().any(|m| m.contains("stimulus `sine`") && m.contains("3 x budget.output_error_rms")),
            "{v:?}"
        );
        // DC error: measured on the constant input once settled.
        let dc = r.summary.dc_error[0];
        let dcm = &by("dc").measurement;
        assert!(dcm.samples > DC_WINDOW);
        assert_eq!(dc, dcm.outputs[0].settled_mean);
        let mut b = budget(1e-3, None, OverflowPolicy::Saturate);
        b.output_error_dc = Some(dc.abs() * 1.01 + 1e-300);
        assert!(r.check(&b).is_empty());
        if dc != 0.0 {
            b.output_error_dc = Some(dc.abs() * 0.5);
            let v = r.check(&b);
            assert!(
                v.len() == 1 && v[0].contains("budget.output_error_dc"),
                "{v:?}"
            );
        }
        // Kinds: a tighter margin helps an RMS miss, not an overflow.
        let k = fake.violations(&budget(1e-3, None, OverflowPolicy::Saturate));
        assert!(!k[0].kind.tightening_helps());
    }

    #[test]
    fn sine_is_at_the_peak_gain_frequency() {
        // A resonator with poles at radius 0.95, angle 1 rad: peak gain near w = 1.
        let (rr, th) = (0.95f64, 1.0f64);
        let ss = StateSpace::new(
            DMatrix::from_row_slice(
                2,
                2,
                &[rr * th.cos(), -rr * th.sin(), rr * th.sin(), rr * th.cos()],
            ),
            DMatrix::from_row_slice(2, 1, &[0.05, 0.0]),
            DMatrix::from_row_slice(1, 2, &[1.0, 0.0]),
            DMatrix::zeros(1, 1),
        )
        .unwrap();
        let (w, ph) = peak_gain_frequency(&ss, &[], &[]).unwrap();
        assert!((w - 1.0).abs() < 0.01, "{w}");
        // Compared with a brute-force evaluation at w +- one grid step.
        let gain = |w: f64| {
            let h = ss.simulate(
                &(0..4000)
                    .map(|k| vec![(w * k as f64).cos()])
                    .collect::<Vec<_>>(),
            );
            h[3000..].iter().fold(0.0f64, |m, y| m.max(y[0].abs()))
        };
        let step = std::f64::consts::PI / SINE_GRID as f64;
        assert!(gain(w) >= gain(w - 3.0 * step) && gain(w) >= gain(w + 3.0 * step));
        // The stimulus: 0.9 full scale at that frequency, in phase with the path.
        let f = [Format::s(16, 15)];
        let c = sine(&f, 64, w, &ph);
        assert_eq!(c[0], (0.9 * 32767.0 * (-ph[0]).cos()).round() as i64);
        assert!(c
            .iter()
            .all(|x| x.abs() <= (0.9f64 * 32767.0).round() as i64));
        // A constant input at half full scale.
        assert_eq!(constant(&f, 3), vec![16384, 16384, 16384]);
    }

    #[test]
    fn vectors_replay_bit_exactly() {
        let ss = StateSpace::new(
            DMatrix::from_row_slice(2, 2, &[0.5, 0.25, -0.125, 0.75]),
            DMatrix::from_row_slice(2, 2, &[0.3, -0.2, 0.1, 0.4]),
            DMatrix::from_row_slice(1, 2, &[1.0, 0.5]),
            DMatrix::from_row_slice(1, 2, &[0.1, 0.0]),
        )
        .unwrap();
        let fi = [Format::s(16, 15), Format::s(12, 11)];
        let st = [Format::s(20, 17), Format::s(20, 17)];
        let d = ss_design(&ss, &fi, &st, &[Format::s(20, 16)], 18);
        let ns = FloatDatapath::from_state_space(&ss, "t")
            .node_system()
            .unwrap();
        let (stimuli, _) = suite(&d, &ns, &VerifyOptions::default());
        let scratch = crate::util::scratch::scratch_dir("verify-test").unwrap();
        let dir = scratch.path().to_path_buf();
        let files = write_vectors(&dir, &d, &stimuli, 4096).unwrap();
        assert_eq!(files.len(), 2 * stimuli.len());
        let cols = |ports: &[Port]| -> Vec<csvio::Column> {
            ports
                .iter()
                .map(|p| csvio::Column {
                    name: p.name.clone(),
                    format: p.format,
                })
                .collect()
        };
        for s in &stimuli {
            let fin = dir.join(format!("{}.in.csv", s.name));
            let fout = dir.join(format!("{}.out.csv", s.name));
            let text = std::fs::read_to_string(&fin).unwrap();
            assert!(text.starts_with("in0,in1\n"));
            assert!(std::fs::read_to_string(&fout)
                .unwrap()
                .starts_with("out0\n"));
            let rows = s.samples().min(4096);
            assert_eq!(text.lines().count(), rows + 1);
            let tin = csvio::read_inputs(&fin, &cols(&d.inputs), true).unwrap();
            let tout = csvio::read_inputs(&fout, &cols(&d.outputs), true).unwrap();
            assert_eq!((tin.samples, tout.samples), (rows, rows));
            assert_eq!(tin.codes, s.codes[..rows * 2]);
            let mut sim = Simulator::new(&d).unwrap();
            assert_eq!(sim.run(&tin.codes).unwrap(), tout.codes, "{}", s.name);
            assert!(tout.codes.iter().any(|&c| c != 0), "{}", s.name);
        }
        assert_eq!(stimuli[0].samples(), 1 << 16); // the noise file was truncated
    }

    #[test]
    fn worst_cases_of_a_mimo_system_reach_their_bounds() {
        // Complex poles and mixed signs: the sign pattern of h is neither constant nor
        // alternating, so a sequence that is not time-reversed misses the bound.
        let ss = StateSpace::new(
            DMatrix::from_row_slice(2, 2, &[0.6, 0.5, -0.5, 0.6]),
            DMatrix::from_row_slice(2, 2, &[1.0, -0.3, 0.2, 0.7]),
            DMatrix::from_row_slice(1, 2, &[0.4, -0.9]),
            DMatrix::from_row_slice(1, 2, &[0.2, -0.1]),
        )
        .unwrap();
        let ns = FloatDatapath::from_state_space(&ss, "t")
            .node_system()
            .unwrap();
        let f = [Format::s(16, 15), Format::s(10, 4)];
        let (w, trunc) = all_worst_cases(&ns, &f, 1 << 16);
        assert!(trunc.is_empty());
        let nodes: Vec<usize> = ns.output_sum.iter().chain(&ns.state_sum).copied().collect();
        assert_eq!(w.len(), 2 * nodes.len());
        let sys = ns.node_system();
        for (k, &node) in nodes.iter().enumerate() {
            let len = w[2 * k].samples() - WORST_CASE_PAD;
            // The bound from lti's impulse response, independently of this module.
            let h = sys.impulse_response(len);
            let (mut hi, mut lo) = (0.0, 0.0);
            for hk in &h {
                for (i, fi) in f.iter().enumerate() {
                    let v = hk[(node, i)];
                    let (a, b) = if v > 0.0 {
                        (v * fi.max_value(), v * fi.min_value())
                    } else {
                        (v * fi.min_value(), v * fi.max_value())
                    };
                    hi += a;
                    lo += b;
                }
            }
            // Between L1 times the largest and L1 times the magnitude of the smallest value.
            let l1 = sys.l1_norm().norm;
            let (b0, b1) = f.iter().enumerate().fold((0.0, 0.0), |(p, q), (i, fi)| {
                (
                    p + l1[(node, i)] * fi.max_value(),
                    q + l1[(node, i)] * fi.max_abs(),
                )
            });
            assert!(
                hi >= b0 * (1.0 - 1e-9) && hi <= b1 * (1.0 + 1e-9),
                "{hi} vs {b0}..{b1}"
            );
            for (s, want) in [(&w[2 * k], hi), (&w[2 * k + 1], lo)] {
                let (v, vhi, vlo) = node_value(&ns, node, &f, s, len - 1);
                assert!(
                    ((v - want) / want).abs() < 1e-9,
                    "{}: {v} vs {want}",
                    s.name
                );
                assert_extreme(v, vhi, vlo);
            }
            // Not time-reversed, the same signs give less.
            let mut fwd = Stimulus::new("fwd", 2, Vec::new());
            for row in w[2 * k].codes[..len * 2].chunks(2).rev() {
                fwd.codes.extend_from_slice(row);
            }
            let (v, _, _) = node_value(&ns, node, &f, &fwd, len - 1);
            assert!(v < hi * (1.0 - 1e-6), "{}", w[2 * k].name);
        }
    }

    #[test]
    fn slow_poles_are_reported_truncated_and_shapes_are_checked() {
        let ss = ss1(0.9999, 1e-4, 1.0, 0.0);
        let ns = FloatDatapath::from_state_space(&ss, "t")
            .node_system()
            .unwrap();
        let f = [Format::s(16, 15)];
        let (w, trunc) = all_worst_cases(&ns, &f, 4096);
        assert_eq!(trunc, ["worst_out0", "worst_x0"]);
        assert_eq!(w[0].samples(), 4096 + WORST_CASE_PAD);
        let (len, t) = worst_case_len(&ns, ns.state_sum[0], 1 << 20);
        assert!(!t && len > 4096, "{len}");
        // A stimulus with the wrong number of columns, a reference of the wrong shape.
        let (d, ss, _) = lowpass(Format::s(18, 16));
        assert!(measure(&d, &ss, &Stimulus::new("two", 2, vec![0; 8])).is_err());
        let ss2 = ss1(0.5, 1.0, 1.0, 0.0);
        let wide =
            StateSpace::new(ss2.a, DMatrix::zeros(1, 2), ss2.c, DMatrix::zeros(1, 2)).unwrap();
        assert!(measure(&d, &wide, &Stimulus::new("n", 1, vec![0; 4])).is_err());
        // An out-of-range code is an error, not a silent clamp.
        assert!(measure(&d, &ss, &Stimulus::new("n", 1, vec![40000])).is_err());
    }

    #[test]
    fn eight_states_verify_quickly() {
        // A stable 8-state, 2-input, 2-output system; states scaled by their L1 norms.
        let n = 8;
        let a = DMatrix::from_fn(n, n, |i, j| {
            if i == j {
                0.6 + 0.04 * i as f64
            } else if j == i + 1 {
                0.2
            } else if i == j + 1 {
                -0.15
            } else {
                0.0
            }
        });
        let b = DMatrix::from_fn(n, 2, |i, j| {
            0.1 * (1.0 + i as f64) * if j == 0 { 1.0 } else { -0.5 }
        });
        let c = DMatrix::from_fn(2, n, |i, j| if (i + j) % 2 == 0 { 0.3 } else { -0.2 });
        let d0 = DMatrix::from_row_slice(2, 2, &[0.05, 0.0, 0.0, 0.02]);
        let ss = StateSpace::new(a, b, c, d0).unwrap();
        assert!(ss.is_stable());
        let ns = FloatDatapath::from_state_space(&ss, "t")
            .node_system()
            .unwrap();
        let l1 = ns.node_system().l1_norm();
        let fi = [Format::s(16, 15), Format::s(16, 15)];
        let fmt_for = |node: usize| {
            let bound = l1.norm[(node, 0)] + l1.norm[(node, 1)];
            let int = bound.log2().ceil() as i32 + 1;
            Format::s(24, 23 - int)
        };
        let st: Vec<Format> = ns.state_sum.iter().map(|&s| fmt_for(s)).collect();
        let out: Vec<Format> = ns.output_sum.iter().map(|&s| fmt_for(s)).collect();
        let d = ss_design(&ss, &fi, &st, &out, 20);
        let t0 = std::time::Instant::now();
        let _ = suite(&d, &ns, &VerifyOptions::default());
        eprintln!("stimuli generated in {:?}", t0.elapsed());
        let t0 = std::time::Instant::now();
        let r = verify(&d, &ss, &ns, &VerifyOptions::default()).unwrap();
        let dt = t0.elapsed().as_secs_f64();
        let samples: usize = r.stimuli.iter().map(|s| s.measurement.samples).sum();
        eprintln!(
            "8 states, {} stimuli, {samples} samples: {dt:.3} s; rms {:?}, max {:?}",
            r.stimuli.len(),
            r.summary.measured_rms,
            r.summary.measured_max
        );
        assert_eq!(r.stimuli.len(), 6 + 2 * 10);
        assert_eq!(r.summary.saturation_events, 0);
        assert!(r.summary.measured_rms.iter().all(|&e| e > 0.0 && e < 1e-4));
        assert!(dt < 1.0, "verification took {dt} s");
    }
}
