//! Error and range analysis of a quantized datapath (FloPoCo FixIIR style, on the node
//! system of [`crate::realize::float_datapath`]).
//!
//! Everything here is realization-agnostic: a [`FloatDatapath`] gives the linear system
//! `x+ = A x + B u + Be e`, `z = Cn x + Dn u + Den e` where `e_j` is the error injected by
//! the quantization of sum `j`. From it:
//!
//! - **scaling**: `bound_j = sum_i L1(u_i -> z_j) max|u_i| + sum_k L1(e_k -> z_j) max|e_k|`
//!   on the quantized-coefficient system; the node's MSB holds `[-bound_j, bound_j]`;
//! - **roundoff**: quantizing sum `k` drops `s_k` bits (LSB `q_k`): variance
//!   `q^2/12 (1 - 2^-2s)`, mean `+q 2^-(s+1)` (nearest, round half up) or
//!   `-(q/2)(1 - 2^-s)` (floor); its output effect is `var H2^2(e_k -> y)` and
//!   `mean DC(e_k -> y)`;
//! - **coefficient error**: the difference system (float minus quantized datapath, in the
//!   same state coordinates, so nothing cancels) gives H2 (times the uniform input std),
//!   DC gain (times the input mean) and L1 (times the input max);
//! - **guaranteed bound**: `sum_k L1(e_k -> y) max|e_k| + sum_i L1(diff_i) max|u_i|`;
//! - **poles** of the quantized `A`, **deadband** (zero-input limit-cycle amplitude bound
//!   `sum_k L1(e_k -> y) max|e_k|`) and **drift** (roundoff bias at constant input).
//!
//! [`StructureGains`] holds what does not change with word lengths (computed once on the
//! float structure, including a first-order coefficient-sensitivity Gram matrix), for the
//! optimizer's inner loop; [`analyze`] is the exact analysis of one chosen quantization.

// `Error` carries a `Diagnostic` by value (as in `spec`); boxing it is the lead's call.

use crate::error::{Diagnostic, Error, Result};
use crate::math::linalg;
use crate::math::lti::{StateSpace, SumsNeeded, IMPULSE_TAIL_REL};
use crate::realize::float_datapath::FloatDatapath;
use crate::spec::{Budget, OutputSpec, OverflowPolicy, PortSpec, Spec, Target};
use nalgebra::{Complex, DMatrix};
use qforge_model::{Format, Operand, Rounding};
use serde::Serialize;

/// What the optimizer needs from a spec: the boundary, the budget and the target.
#[derive(Debug, Clone, PartialEq)]
pub struct Requirements {
    /// Filter name (the design's name).
    pub name: String,
    /// The spec file, for diagnostics (may be empty).
    pub source_file: String,
    /// Sample rate, Hz (documentation).
    pub sample_rate_hz: f64,
    /// Input ports with their exact formats.
    pub inputs: Vec<PortSpec>,
    /// Output ports; a `None` format is chosen by the optimizer.
    pub outputs: Vec<OutputSpec>,
    /// The error budget.
    pub budget: Budget,
    /// Multiplier size and rounding.
    pub target: Target,
}

impl From<&Spec> for Requirements {
    fn from(s: &Spec) -> Self {
        Requirements {
            name: s.name.clone(),
            source_file: s.source.file.display().to_string(),
            sample_rate_hz: s.sample_rate_hz,
            inputs: s.inputs.clone(),
            outputs: s.outputs.clone(),
            budget: s.budget.clone(),
            target: s.target.clone(),
        }
    }
}

/// A quantized coefficient `raw * 2^-frac`, canonical: `raw` odd (no trailing zero bits)
/// and `word` the fewest signed bits holding it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize)]
pub struct QCoef {
    /// Raw code (odd).
    pub raw: i64,
    /// Fraction bits.
    pub frac: i32,
    /// Signed word length holding `raw`.
    pub word: u32,
}

impl QCoef {
    /// The exact value.
    pub fn value(&self) -> f64 {
        self.raw as f64 * 2f64.powi(-self.frac)
    }

    /// `±2^k`: a shift (and negation), no multiplier.
    pub fn is_trivial(&self) -> bool {
        self.raw == 1 || self.raw == -1
    }

    /// Exactly one: a term without coefficient.
    pub fn is_one(&self) -> bool {
        self.raw == 1 && self.frac == 0
    }

    /// Its format `s<word>.<frac>`.
    pub fn format(&self) -> Format {
        Format::s(self.word, self.frac)
    }
}

/// Signed bits for a non-negative magnitude bound `floor(v)` (`v >= 0`): `1 + bitlen`.
fn signed_bits_for(v: f64) -> Option<u32> {
    if !v.is_finite() {
        return None;
    }
    let r = v.floor();
    if r < 1.0 {
        return Some(1);
    }
    if r >= 2f64.powi(126) {
        return None;
    }
    let r = r as u128;
    Some(1 + (128 - r.leading_zeros()))
}

/// Quantizes `c` to `w` signed bits with the largest `f` such that `floor(c 2^f + 1/2)`
/// fits (round half up), then strips trailing zero bits. `None` when it rounds to zero or
/// `c` is zero or not finite.
pub fn quantize_coefficient(c: f64, w: u32) -> Option<QCoef> {
    if c == 0.0 || !c.is_finite() || w == 0 || w > 64 {
        return None;
    }
    let e = c.abs().log2().floor() as i32;
    let hi = 2f64.powi(w as i32 - 1);
    let mut f = w as i32 - e + 1;
    for _ in 0..8 {
        let x = c * 2f64.powi(f);
        let r = if x.abs() >= 4.5e15 {
            x
        } else {
            (x + 0.5).floor()
        };
        if r >= -hi && r <= hi - 1.0 {
            if r == 0.0 {
                return None;
            }
            let mut raw = r as i64;
            let mut frac = f;
            let tz = raw.trailing_zeros();
            raw >>= tz;
            frac -= tz as i32;
            let word = if raw >= 0 {
                65 - raw.leading_zeros()
            } else {
                65 - (!raw).leading_zeros()
            };
            return Some(QCoef { raw, frac, word });
        }
        f -= 1;
    }
    None
}

/// Statistics of an input with i.i.d. uniform raw codes over its whole format.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct InputStats {
    /// Mean (e.g. `-2^-16` for `s16.15`).
    pub mean: f64,
    /// Variance.
    pub var: f64,
    /// Largest magnitude.
    pub max_abs: f64,
}

impl InputStats {
    /// Of uniform raw codes over `f`.
    pub fn of(f: Format) -> InputStats {
        let n = (f.max_raw() - f.min_raw() + 1) as f64;
        let mean = (f.max_raw() + f.min_raw()) as f64 / 2.0 * f.lsb();
        InputStats {
            mean,
            var: (n * n - 1.0) / 12.0 * f.lsb() * f.lsb(),
            max_abs: f.max_abs(),
        }
    }
}

/// The error one quantization injects.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct RoundingError {
    /// Bits dropped (`acc_frac - frac`; no error when `<= 0`).
    pub dropped: i32,
    /// Variance `q^2/12 (1 - 2^-2s)`.
    pub var: f64,
    /// Mean.
    pub mean: f64,
    /// Largest magnitude (`q/2` nearest, `q (1 - 2^-s)` floor).
    pub max_abs: f64,
}

impl RoundingError {
    /// Quantizing a value with `acc_frac` fraction bits to `frac`.
    pub fn new(acc_frac: i32, frac: i32, rounding: Rounding) -> RoundingError {
        let s = acc_frac - frac;
        if s <= 0 {
            return RoundingError {
                dropped: s,
                var: 0.0,
                mean: 0.0,
                max_abs: 0.0,
            };
        }
        let q = 2f64.powi(-frac);
        let t = 2f64.powi(-s);
        let var = q * q / 12.0 * (1.0 - t * t);
        let (mean, max_abs) = match rounding {
            Rounding::Nearest => (q * t / 2.0, q / 2.0),
            Rounding::Floor => (-(q / 2.0) * (1.0 - t), q * (1.0 - t)),
        };
        RoundingError {
            dropped: s,
            var,
            mean,
            max_abs,
        }
    }
}

/// One sum's quantization: its coefficients and the LSB (and maybe word) of its target.
#[derive(Debug, Clone, PartialEq, Eq, Hash)]
pub struct QSum {
    /// Per term of the float sum: the quantized coefficient, `None` when it is dropped
    /// (quantized to zero).
    pub coefs: Vec<Option<QCoef>>,
    /// Fraction bits of the target.
    pub frac: i32,
    /// A word fixed by the spec (a given output format); `None`: from the scaling.
    pub fixed_word: Option<u32>,
}

/// Fraction bits of every operand slot `[inputs | states | signals]` given the sums' fracs.
pub(crate) fn operand_frac(
    dp: &FloatDatapath,
    inputs: &[Format],
    fracs: &[i32],
    op: Operand,
) -> i32 {
    match op {
        Operand::Input(i) => inputs[i].frac,
        Operand::State(i) => fracs[writer(dp, qforge_model::Target::State(i))],
        Operand::Signal(i) => fracs[writer(dp, qforge_model::Target::Signal(i))],
    }
}

/// Index of the sum writing a target.
pub(crate) fn writer(dp: &FloatDatapath, t: qforge_model::Target) -> usize {
    dp.sums
        .iter()
        .position(|s| s.target == t)
        .expect("validated datapath writes every state and signal")
}

/// Accumulator fraction bits of each sum: the finest term (its exact value), or the
/// target's when it has no term.
pub fn acc_fracs(dp: &FloatDatapath, inputs: &[Format], q: &[QSum]) -> Vec<i32> {
    let fracs: Vec<i32> = q.iter().map(|s| s.frac).collect();
    dp.sums
        .iter()
        .zip(q)
        .map(|(s, qs)| {
            let mut best: Option<i32> = None;
            for (t, c) in s.terms.iter().zip(&qs.coefs) {
                if let Some(c) = c {
                    let cf = if c.is_one() { 0 } else { c.frac };
                    let f = cf + operand_frac(dp, inputs, &fracs, t.operand);
                    best = Some(best.map_or(f, |b: i32| b.max(f)));
                }
            }
            best.unwrap_or(qs.frac)
        })
        .collect()
}

/// The float datapath with the quantized coefficient values (dropped terms as zero).
pub fn quantized_datapath(dp: &FloatDatapath, q: &[QSum]) -> FloatDatapath {
    dp.map_coefficients(|si, ti, _| q[si].coefs[ti].map_or(0.0, |c| c.value()))
}

/// Word length that holds `[-bound, bound]` at `frac` fraction bits.
pub fn word_for(bound: f64, frac: i32) -> Option<u32> {
    signed_bits_for(bound * 2f64.powi(frac))
}

/// Impulse-response sums of every path: `(sum h^2, sum |h|, converged)`, each the sum plus
/// its rigorous tail bound ([`StateSpace::impulse_sums`], no sample cap); `converged` is
/// false (and the sums `D` only) when the response does not decay.
pub fn impulse_sums(s: &StateSpace) -> (DMatrix<f64>, DMatrix<f64>, bool) {
    match s.impulse_sums(SumsNeeded::L1, IMPULSE_TAIL_REL) {
        Ok(r) => (r.energy(), r.l1(), true),
        Err(_) => (s.d.map(|v| v * v), s.d.abs(), false),
    }
}

/// Maps a linear-algebra failure to an impossible-design error.
pub(crate) fn lin_err(what: &str) -> impl Fn(linalg::LinalgError) -> Error + '_ {
    move |e| Error::Impossible {
        constraint: what.to_string(),
        needed: e.to_string(),
    }
}

/// Per-output result of an analysis.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct OutputAnalysis {
    /// Output name.
    pub name: String,
    /// Predicted RMS of bit-true minus float (uniform full-range inputs, bias included).
    pub predicted_rms: f64,
    /// Predicted mean of bit-true minus float.
    pub predicted_mean: f64,
    /// RMS of the roundoff part alone (zero mean part).
    pub roundoff_rms: f64,
    /// RMS of the coefficient-quantization part alone (its variance).
    pub coefficient_rms: f64,
    /// Guaranteed bound on |bit-true - float| for every input sequence in range.
    pub bound_max: f64,
    /// Zero-input limit-cycle / deadband amplitude bound.
    pub deadband: f64,
    /// Roundoff bias at constant input (mean of the roundoff part).
    pub drift: f64,
    /// DC gain error (float minus quantized coefficients), per input.
    pub dc_gain_error: Vec<f64>,
    /// Bound on the steady-state error for any constant input in range, when the quantized
    /// filter settles to a fixed point: `sum_k |DC(e_k -> y)| max|e_k| + sum_i |DC gain
    /// error_i| max|u_i|` (`budget.output_error_dc` is checked against it).
    pub dc_bound: f64,
    /// `Some(why)` when the white-noise roundoff model behind `predicted_rms` cannot be
    /// trusted for this output ([`correlated_rounding`]): a quantizer whose rounding is
    /// barely dithered by the fresh input of each sample feeds a path that amplifies slow
    /// errors, so its errors are correlated with the slowly moving state, not white.
    /// Rely on the bit-true measurement there.
    pub prediction_unreliable: Option<String>,
}

impl OutputAnalysis {
    /// The predicted steady-state error for the constant input `u` (one value per input):
    /// the roundoff bias plus the coefficients' DC gain error times `u`.
    pub fn predicted_dc(&self, u: &[f64]) -> f64 {
        // The DC gain error is float minus quantized; the error is quantized minus float.
        self.drift
            - self
                .dc_gain_error
                .iter()
                .zip(u)
                .map(|(g, x)| g * x)
                .sum::<f64>()
    }
}

/// Per-node (per-sum) result of an analysis.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct NodeAnalysis {
    /// What the sum writes (`x0`, `output y`, ...).
    pub name: String,
    /// Magnitude bound of the quantized value its MSB holds (L1 worst case, or L2 under
    /// `saturate_internal`).
    pub bound: f64,
    /// The L1 (never-overflow) bound.
    pub l1_bound: f64,
    /// Whether the sum saturates: L2-scaled (`saturate_internal`), or an output whose
    /// given format cannot hold its worst case (`saturate`).
    pub saturates: bool,
    /// The standard deviations of its L2 scaling, when the format is from it.
    pub l2_sigma: Option<f64>,
    /// Chosen format.
    pub format: Format,
    /// Accumulator fraction bits.
    pub acc_frac: i32,
    /// Its quantization error.
    pub error: RoundingError,
    /// Noise gain H2(e -> output) per output.
    pub noise_gain: Vec<f64>,
}

/// The analysis of one quantization.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Analysis {
    /// Per output.
    pub outputs: Vec<OutputAnalysis>,
    /// Per sum, in datapath order.
    pub nodes: Vec<NodeAnalysis>,
    /// Largest pole radius of the quantized `A`.
    pub quantized_max_radius: f64,
    /// Largest pole radius of the float `A`.
    pub float_max_radius: f64,
}

/// Human name of a sum's target.
pub(crate) fn target_name(dp: &FloatDatapath, req: &Requirements, j: usize) -> String {
    match dp.sums[j].target {
        qforge_model::Target::Output(i) => req
            .outputs
            .get(i)
            .map_or(format!("output {i}"), |o| format!("output {}", o.name)),
        qforge_model::Target::State(i) => dp.state_names[i].clone(),
        qforge_model::Target::Signal(i) => dp.signal_names[i].clone(),
    }
}

/// Tighter (L2) bound for `overflow = "saturate_internal"`: `sigma` standard deviations of
/// the uniform-input response plus the mean plus the node's own worst-case noise.
pub(crate) fn l2_bound(
    h2_u: &[f64],
    dc_u: &[f64],
    st: &[InputStats],
    noise: f64,
    sigma: f64,
) -> f64 {
    let var: f64 = h2_u.iter().zip(st).map(|(h, s)| h * h * s.var).sum();
    let mean: f64 = dc_u.iter().zip(st).map(|(d, s)| d * s.mean).sum();
    sigma * var.sqrt() + mean.abs() + noise
}

/// The statistical scaling of a budget: `Some(sigma)` exactly for
/// `overflow = "saturate_internal"` (every node L2-scaled and saturating); `None`: every
/// internal node L1-scaled (never overflows).
pub(crate) fn l2_sigma(b: &Budget) -> Option<f64> {
    match b.overflow {
        OverflowPolicy::SaturateInternal => Some(b.overflow_sigma.unwrap_or(4.5)),
        OverflowPolicy::Never | OverflowPolicy::Saturate => None,
    }
}

/// Exact analysis of a quantization (no inner-loop approximations): the quantized
/// datapath's node system gives bounds, formats, noise gains and poles; the difference
/// system against the float datapath gives the coefficient error. `Err` when the quantized
/// system is unstable or a format cannot be built (the caller treats it as infeasible).
pub fn analyze(dp: &FloatDatapath, req: &Requirements, q: &[QSum]) -> Result<Analysis> {
    let inputs: Vec<Format> = req.inputs.iter().map(|p| p.format).collect();
    let st: Vec<InputStats> = inputs.iter().map(|f| InputStats::of(*f)).collect();
    let fsys = dp.node_system().map_err(Error::Internal)?;
    let qdp = quantized_datapath(dp, q);
    let sys = qdp.node_system().map_err(Error::Internal)?;
    let (n, m, ns) = (sys.a.nrows(), sys.b.ncols(), dp.sums.len());
    let p = sys.output_sum.len();
    let float_r = linalg::spectral_radius(&fsys.a).map_err(lin_err("float poles"))?;
    let qr = linalg::spectral_radius(&sys.a).map_err(lin_err("quantized poles"))?;
    if qr >= 1.0 {
        return Err(Error::Impossible {
            constraint: "quantized poles".into(),
            needed: format!("largest quantized pole radius {qr} is not below 1"),
        });
    }
    let accf = acc_fracs(dp, &inputs, q);
    let errs: Vec<RoundingError> = q
        .iter()
        .zip(&accf)
        .map(|(s, &a)| RoundingError::new(a, s.frac, req.target.rounding))
        .collect();
    // Bounds from the quantized system: [u | e] -> every node.
    let mut bcat = DMatrix::zeros(n, m + ns);
    bcat.columns_mut(0, m).copy_from(&sys.b);
    bcat.columns_mut(m, ns).copy_from(&sys.be);
    let mut dcat = DMatrix::zeros(ns, m + ns);
    dcat.columns_mut(0, m).copy_from(&sys.dn);
    dcat.columns_mut(m, ns).copy_from(&sys.den);
    let aug = StateSpace {
        a: sys.a.clone(),
        b: bcat,
        c: sys.cn.clone(),
        d: dcat,
    };
    // One impulse pass gives the nodes' L1 sums and the energies that cross-check the
    // Gramian noise gains below (the same `A`, paths that are columns of `[u | e] -> z`).
    let aug_sums = aug.impulse_sums(SumsNeeded::L1, IMPULSE_TAIL_REL).ok();
    let Some(aug_sums) = aug_sums else {
        return Err(Error::Impossible {
            constraint: "overflow scaling".into(),
            needed: format!(
                "the impulse responses do not decay (pole radius {qr}): no rigorous L1 bound"
            ),
        });
    };
    let l1 = aug_sums.l1();
    let node_rows: Vec<usize> = (0..ns).collect();
    let input_cols: Vec<usize> = (0..m).collect();
    let noise_cols: Vec<usize> = (m..m + ns).collect();
    let sigma = l2_sigma(&req.budget);
    let (node_h2, node_dc) = if sigma.is_some() {
        let ns_sys = sys.node_system();
        let (eh, et) = aug_sums.energy_block(&node_rows, &input_cols);
        (
            Some(
                ns_sys
                    .h2_norm_checked_by(Some((&eh, &et)))
                    .map_err(lin_err("node H2"))?,
            ),
            Some(ns_sys.dc_gain().map_err(lin_err("node DC gain"))?),
        )
    } else {
        (None, None)
    };
    let nto = sys.noise_to_outputs();
    let (eh, et) = aug_sums.energy_block(&sys.output_sum, &noise_cols);
    let h2e = nto
        .h2_norm_checked_by(Some((&eh, &et)))
        .map_err(lin_err("noise gains"))?;
    let dce = nto.dc_gain().map_err(lin_err("noise DC gains"))?;
    // Difference system in shared coordinates: [x_f; xi = x_f - x_q].
    let fio = fsys.io_system();
    let qio = sys.io_system();
    let mut da = DMatrix::zeros(2 * n, 2 * n);
    da.view_mut((0, 0), (n, n)).copy_from(&fio.a);
    da.view_mut((n, 0), (n, n)).copy_from(&(&fio.a - &qio.a));
    da.view_mut((n, n), (n, n)).copy_from(&qio.a);
    let mut db = DMatrix::zeros(2 * n, m);
    db.rows_mut(0, n).copy_from(&fio.b);
    db.rows_mut(n, n).copy_from(&(&fio.b - &qio.b));
    let mut dc = DMatrix::zeros(p, 2 * n);
    dc.columns_mut(0, n).copy_from(&(&fio.c - &qio.c));
    dc.columns_mut(n, n).copy_from(&qio.c);
    let diff = StateSpace {
        a: da,
        b: db,
        c: dc,
        d: &fio.d - &qio.d,
    };
    let (dh2, dl1, dconv) = impulse_sums(&diff);
    if !dconv {
        return Err(Error::Impossible {
            constraint: "coefficient error analysis".into(),
            needed: "the difference system's impulse response did not decay".into(),
        });
    }
    let ddc = diff.dc_gain().map_err(lin_err("difference DC gain"))?;

    let mut nodes = Vec::with_capacity(ns);
    for j in 0..ns {
        let mut b: f64 = (0..m).map(|i| l1[(j, i)] * st[i].max_abs).sum();
        b += (0..ns)
            .map(|k| l1[(j, m + k)] * errs[k].max_abs)
            .sum::<f64>();
        let l1b = b * (1.0 + 1e-9) + 1e-300;
        let mut bound = l1b;
        let mut sat = false;
        let mut l2_scaled = None;
        if let (Some(h), Some(d), Some(sg)) = (&node_h2, &node_dc, sigma) {
            let hu: Vec<f64> = (0..m).map(|i| h[(j, i)]).collect();
            let du: Vec<f64> = (0..m).map(|i| d[(j, i)]).collect();
            let l2 = l2_bound(&hu, &du, &st, errs[j].max_abs, sg);
            if l2 < bound {
                bound = l2;
                sat = true;
                l2_scaled = Some(sg);
            }
        }
        let is_output = matches!(dp.sums[j].target, qforge_model::Target::Output(_));
        let word = match q[j].fixed_word {
            Some(w) => {
                let need = word_for(bound, q[j].frac);
                let too_narrow = need.is_none_or(|nw| nw > w);
                // `saturate`: a given output format narrower than the worst case clamps.
                if too_narrow && is_output && req.budget.overflow != OverflowPolicy::Never {
                    sat = true;
                }
                if too_narrow && !sat {
                    let i = match dp.sums[j].target {
                        qforge_model::Target::Output(i) => i,
                        _ => 0,
                    };
                    let f = Format::s(w, q[j].frac);
                    return Err(Error::Spec(Box::new(
                        Diagnostic::new(
                            req.source_file.clone(),
                            format!("output[{i}].format"),
                            format!(
                                "format {f} holds [{}, {}] but the worst-case output (overflow = never) reaches ±{bound:.6e}",
                                f.min_value(),
                                f.max_value()
                            ),
                        )
                        .with_help(format!(
                            "use at least {} bits at {} fraction bits, omit the format, or set budget.overflow = \"saturate\" to clamp the output port (internal nodes still never overflow)",
                            need.map_or(">64".to_string(), |v| v.to_string()),
                            q[j].frac
                        )),
                    )));
                }
                w
            }
            None => match word_for(bound, q[j].frac) {
                Some(w) if w <= 64 => w,
                other => {
                    return Err(Error::Impossible {
                        constraint: format!("word length of {}", target_name(dp, req, j)),
                        needed: format!(
                            "bound {bound:e} at {} fraction bits needs {} bits (> 64)",
                            q[j].frac,
                            other.map_or(">128".to_string(), |v| v.to_string())
                        ),
                    })
                }
            },
        };
        nodes.push(NodeAnalysis {
            name: target_name(dp, req, j),
            bound,
            l1_bound: l1b,
            saturates: sat,
            l2_sigma: l2_scaled,
            format: Format::s(word, q[j].frac),
            acc_frac: accf[j],
            error: errs[j],
            noise_gain: (0..p).map(|o| h2e[(o, j)]).collect(),
        });
    }
    let split = RoundingSplit::of(&qdp, &sys, &inputs, q);
    let mut outputs = Vec::with_capacity(p);
    for o in 0..p {
        let so = sys.output_sum[o];
        let ro_var: f64 = (0..ns).map(|k| errs[k].var * h2e[(o, k)].powi(2)).sum();
        let drift: f64 = (0..ns).map(|k| errs[k].mean * dce[(o, k)]).sum();
        let co_var: f64 = (0..m).map(|i| dh2[(o, i)] * st[i].var).sum();
        let co_mean: f64 = (0..m).map(|i| ddc[(o, i)] * st[i].mean).sum();
        // The difference system is float minus quantized; the error is quantized minus float.
        let mean = drift - co_mean;
        let mse = ro_var + co_var + mean * mean;
        let deadband: f64 = (0..ns).map(|k| l1[(so, m + k)] * errs[k].max_abs).sum();
        let cb: f64 = (0..m).map(|i| dl1[(o, i)] * st[i].max_abs).sum();
        let dc_bound = (0..ns)
            .map(|k| dce[(o, k)].abs() * errs[k].max_abs)
            .sum::<f64>()
            + (0..m)
                .map(|i| ddc[(o, i)].abs() * st[i].max_abs)
                .sum::<f64>();
        outputs.push(OutputAnalysis {
            name: req
                .outputs
                .get(o)
                .map_or(format!("output{o}"), |x| x.name.clone()),
            predicted_rms: mse.sqrt(),
            predicted_mean: mean,
            roundoff_rms: ro_var.sqrt(),
            coefficient_rms: co_var.sqrt(),
            bound_max: (deadband + cb) * (1.0 + 1e-9),
            deadband,
            drift,
            dc_gain_error: (0..m).map(|i| ddc[(o, i)]).collect(),
            dc_bound: dc_bound * (1.0 + 1e-9),
            prediction_unreliable: correlated_rounding(&CorrelationInputs {
                names: &(0..ns).map(|j| target_name(dp, req, j)).collect::<Vec<_>>(),
                fresh: &split.fresh,
                slow_step: &split.slow_step,
                inputs: &inputs,
                lsb: &q.iter().map(|s| 2f64.powi(-s.frac)).collect::<Vec<_>>(),
                errs: &errs,
                l1: &(0..ns).map(|k| l1[(so, m + k)]).collect::<Vec<_>>(),
                h2: &(0..ns).map(|k| h2e[(o, k)]).collect::<Vec<_>>(),
                predicted_rms: mse.sqrt(),
            }),
        });
    }
    Ok(Analysis {
        outputs,
        nodes,
        quantized_max_radius: qr,
        float_max_radius: float_r,
    })
}

/// Harmonics of the rounding sawtooth summed by [`conditional_mean_bound`].
const SAWTOOTH_HARMONICS: usize = 256;

/// How far the mean of one rounding error can move with the part of the sum that is not
/// fresh (the state part, which changes slowly in a heavily oversampled filter), when the
/// fresh part of each sample is `fresh[i] * u_i` with `u_i` uniform over the codes of
/// `inputs[i]`: rounding `t` to the LSB `q` errs by the sawtooth
/// `sum_k (-1)^k q/(pi k) sin(2 pi k t / q)`; averaged over the fresh part each harmonic is
/// multiplied by the fresh part's characteristic function at `2 pi k / q`, so the conditional
/// mean is at most `q/pi sum_k |phi(k)|/k` (the first [`SAWTOOTH_HARMONICS`] harmonics,
/// capped at `max_abs`). A fresh part spread over many LSBs gives almost 0 (the white model
/// holds); one spread over about an LSB or less gives a few percent of `q` and more.
pub fn conditional_mean_bound(fresh: &[f64], inputs: &[Format], q: f64, max_abs: f64) -> f64 {
    let mut sum = 0.0;
    for k in 1..=SAWTOOTH_HARMONICS {
        let mut phi = 1.0f64;
        for (&g, f) in fresh.iter().zip(inputs) {
            if g == 0.0 {
                continue;
            }
            // uniform over N codes of LSB L: |sin(N th/2) / (N sin(th/2))|, th = 2 pi k g L / q
            let n = (f.max_raw() - f.min_raw() + 1) as f64;
            let th = std::f64::consts::TAU * k as f64 * g * f.lsb() / q;
            let den = n * (th / 2.0).sin();
            phi *= if den.abs() < 1e-300 {
                1.0
            } else {
                ((n * th / 2.0).sin() / den).abs().min(1.0)
            };
        }
        sum += phi / k as f64;
    }
    (q / std::f64::consts::PI * sum).min(max_abs)
}

/// Samples of the float simulation that measures how far the slow part of each sum moves
/// per sample ([`RoundingSplit`]).
const SLOW_STEP_SAMPLES: usize = 4096;

/// The value each sum rounds, split into what rounding can see: terms that are exact
/// multiples of the sum's LSB (a coefficient of one on a state of the same LSB, ...) drop
/// out; the rest is a fresh part (this sample's inputs, `fresh[j][i] u_i`) and a slow part
/// (the states, through signals too). `slow_step[j]` is the standard deviation of the slow
/// part's change from one sample to the next as the rounding sees it (each operand code
/// counted by its distance from a whole LSB of the sum), in LSBs, from a float simulation
/// of the quantized datapath on uniform full-range inputs ([`SLOW_STEP_SAMPLES`], the
/// second half; a slow filter has not reached its steady state by then, so the figure errs
/// low, towards declaring a prediction unreliable).
struct RoundingSplit {
    fresh: Vec<Vec<f64>>,
    slow_step: Vec<f64>,
}

impl RoundingSplit {
    fn of(
        qdp: &FloatDatapath,
        sys: &crate::realize::float_datapath::NodeSystem,
        inputs: &[Format],
        q: &[QSum],
    ) -> RoundingSplit {
        let (n, m) = (sys.a.nrows(), sys.b.ncols());
        let fracs: Vec<i32> = q.iter().map(|s| s.frac).collect();
        let mut fresh = Vec::with_capacity(qdp.sums.len());
        let mut slow_rows = Vec::with_capacity(qdp.sums.len());
        for (j, sum) in qdp.sums.iter().enumerate() {
            let mut ru = vec![0.0; m];
            let mut rx = vec![0.0; n];
            for (t, term) in sum.terms.iter().enumerate() {
                let Some(c) = q[j].coefs[t] else { continue };
                let of = operand_frac(qdp, inputs, &fracs, term.operand);
                if c.frac + of <= q[j].frac {
                    continue; // an exact multiple of the LSB: invisible to the rounding
                }
                // The operand moves by whole codes of its LSB; the rounding sees each code as
                // `c q_op / q` LSB, i.e. only its distance `g` from an integer (a coefficient
                // near 1 on a state of the same LSB moves the rounded fraction by `(c - 1)`
                // per code, however far the state moves).
                let ratio = term.coef * 2f64.powi(q[j].frac - of);
                let g = (ratio - ratio.round()) * 2f64.powi(of); // LSBs of the sum per unit
                match term.operand {
                    Operand::Input(i) => ru[i] += term.coef,
                    Operand::State(i) => rx[i] += g,
                    Operand::Signal(k) => {
                        let w = writer(qdp, qforge_model::Target::Signal(k));
                        for (i, r) in rx.iter_mut().enumerate() {
                            *r += g * sys.cn[(w, i)];
                        }
                        for (i, r) in ru.iter_mut().enumerate() {
                            *r += term.coef * sys.dn[(w, i)];
                        }
                    }
                }
            }
            fresh.push(ru);
            slow_rows.push(rx);
        }
        // x <- A x + B u on uniform full-range inputs (splitmix64, fixed seed)
        let mut seed: u64 = 0x5eed_0fc0_1012;
        let mut next = || {
            seed = seed.wrapping_add(0x9E37_79B9_7F4A_7C15);
            let mut z = seed;
            z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
            z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
            z ^ (z >> 31)
        };
        let mut x = vec![0.0; n];
        let mut slow_prev: Vec<f64> = vec![0.0; slow_rows.len()];
        let mut acc = vec![(0.0f64, 0.0f64); slow_rows.len()];
        let mut count = 0.0;
        for k in 0..SLOW_STEP_SAMPLES {
            let slow: Vec<f64> = slow_rows
                .iter()
                .map(|r| r.iter().zip(&x).map(|(a, b)| a * b).sum())
                .collect();
            if k > SLOW_STEP_SAMPLES / 2 {
                for (j, (a, b)) in acc.iter_mut().enumerate() {
                    let d = slow[j] - slow_prev[j];
                    *a += d;
                    *b += d * d;
                }
                count += 1.0;
            }
            slow_prev = slow;
            let u: Vec<f64> = inputs
                .iter()
                .map(|f| {
                    let span = (f.max_raw() - f.min_raw() + 1) as u128;
                    let r = ((next() as u128 * span) >> 64) as i128 + f.min_raw();
                    r as f64 * f.lsb()
                })
                .collect();
            let mut nx = vec![0.0; n];
            for (i, v) in nx.iter_mut().enumerate() {
                *v = (0..n).map(|l| sys.a[(i, l)] * x[l]).sum::<f64>()
                    + (0..m).map(|l| sys.b[(i, l)] * u[l]).sum::<f64>();
            }
            x = nx;
        }
        let slow_step = acc
            .iter()
            .map(|(a, b)| (b / count - (a / count).powi(2)).max(0.0).sqrt())
            .collect();
        RoundingSplit { fresh, slow_step }
    }
}

/// What [`correlated_rounding`] needs of one output's analysis (per sum `j`).
pub struct CorrelationInputs<'a> {
    /// Sum names.
    pub names: &'a [String],
    /// Per sum, the gain from every input of the part of its value that changes with this
    /// sample's inputs (terms that are exact multiples of its LSB left out).
    pub fresh: &'a [Vec<f64>],
    /// Per sum, the standard deviation of the per-sample change of the rest (the slowly
    /// moving state part), in its LSBs.
    pub slow_step: &'a [f64],
    /// Input formats.
    pub inputs: &'a [Format],
    /// Per sum, its LSB.
    pub lsb: &'a [f64],
    /// Per sum, its rounding error.
    pub errs: &'a [RoundingError],
    /// Per sum, L1(e_j -> output).
    pub l1: &'a [f64],
    /// Per sum, H2(e_j -> output).
    pub h2: &'a [f64],
    /// The white-noise prediction of the output.
    pub predicted_rms: f64,
}

/// Whether the white-noise roundoff model can be trusted for one output. Each rounding
/// error is modelled as white with variance `q^2/12`; that holds when the fresh input of
/// each sample spreads the value being rounded over many LSBs. When it does not, the
/// error's mean follows the slowly moving state part ([`conditional_mean_bound`]: up to
/// `mu_j`), and a path that amplifies slow errors more than white ones (`L1 > H2` from the
/// error to the output) turns it into an output error of up to
/// `mu_j sqrt(L1_j^2 - H2_j^2)` beyond the white prediction, unless the slow part itself
/// moves by a good fraction of an LSB per sample (`slow_step`: the factor
/// `exp(-2 pi^2 step^2)`, the one-step correlation of the first harmonic). When the sum of those over the
/// sums exceeds the prediction itself, the prediction is unreliable; the reason names the
/// worst sum. (Measured on the corpus' 10 Hz notch at 1 MSPS: the state whose fresh input
/// spans 2.9 LSB has 2.7x the white power at low frequency, and the output error over 2^20
/// samples is 1.8 dB above the white prediction.)
pub fn correlated_rounding(c: &CorrelationInputs) -> Option<String> {
    let mut total = 0.0;
    let mut worst: Option<(usize, f64, f64)> = None;
    for j in 0..c.errs.len() {
        let e = &c.errs[j];
        if e.dropped <= 0 || e.var == 0.0 {
            continue;
        }
        let excess = (c.l1[j].powi(2) - c.h2[j].powi(2)).max(0.0).sqrt();
        if excess == 0.0 {
            continue;
        }
        let mu = conditional_mean_bound(&c.fresh[j], c.inputs, c.lsb[j], e.max_abs);
        // A slow part that moves by a good fraction of an LSB per sample decorrelates the
        // conditional mean from one sample to the next (white again): the first harmonic's
        // correlation over one step, for a Gaussian step of that deviation.
        let step = c.slow_step[j];
        let corr = (-2.0 * std::f64::consts::PI.powi(2) * step * step).exp();
        let part = mu * excess * corr;
        total += part;
        if worst.is_none_or(|(_, p, _)| part > p) {
            worst = Some((j, part, mu));
        }
    }
    let (j, part, mu) = worst?;
    if total <= c.predicted_rms {
        return None;
    }
    let spread: f64 = c.fresh[j]
        .iter()
        .zip(c.inputs)
        .map(|(g, f)| (g * f.max_abs() * 2.0 / c.lsb[j]).abs())
        .sum();
    Some(format!(
        "correlated rounding: the fresh input of each sample spreads {}'s rounding over {spread:.3} LSB \
         and the rest of it moves by {:.3} LSB per sample, so its error's mean follows the slowly moving \
         state (up to {:.2e} LSB); the path to the output \
         amplifies slow errors (L1 {:.3e} against H2 {:.3e}): up to {part:.3e} ({total:.3e} over every sum) \
         beside the white-noise prediction {:.3e}; rely on the bit-true measurement",
        c.names[j],
        c.slow_step[j],
        mu / c.lsb[j],
        c.l1[j],
        c.h2[j],
        c.predicted_rms
    ))
}

/// Transfer matrices at one frequency: noise to outputs, inputs to states, inputs to signals.
type FreqResponse = (
    DMatrix<Complex<f64>>,
    DMatrix<Complex<f64>>,
    DMatrix<Complex<f64>>,
);

/// Gains of the float structure that do not change with word lengths, for the
/// optimizer's inner loop (which never simulates and never solves a Lyapunov equation).
#[derive(Debug, Clone)]
pub struct StructureGains {
    /// outputs x sums: H2(e_k -> y_o).
    pub h2_eo: DMatrix<f64>,
    /// outputs x sums: DC(e_k -> y_o).
    pub dc_eo: DMatrix<f64>,
    /// sums x (inputs + sums): L1 of `[u | e] -> z_j`.
    pub l1: DMatrix<f64>,
    /// sums x inputs: H2(u -> z_j) (for L2 scaling).
    pub h2_un: DMatrix<f64>,
    /// sums x inputs: DC(u -> z_j).
    pub dc_un: DMatrix<f64>,
    /// For each output, the sum writing it.
    pub output_sum: Vec<usize>,
    /// Per (output, input), the first-order Gram matrix of the coefficient sensitivities
    /// (vars x vars): the coefficient-error H2^2 is `d^T G d` for coefficient errors `d`.
    pub gram: Vec<Vec<DMatrix<f64>>>,
    /// Per (output, input), the DC sensitivities (one per variable coefficient).
    pub dc_sens: Vec<Vec<Vec<f64>>>,
    /// Largest float pole radius.
    pub float_radius: f64,
    /// Frequency grid size used for the Gram matrices.
    pub grid: usize,
}

impl StructureGains {
    /// Computes the gains of `dp`'s float structure; `vars` lists the `(sum, term)` of every
    /// coefficient whose quantization error the Gram matrices cover.
    pub fn new(dp: &FloatDatapath, vars: &[(usize, usize)]) -> Result<StructureGains> {
        StructureGains::new_with(dp, vars, true)
    }

    /// [`StructureGains::new`]; `time_domain` allows the FIR path of the sensitivities
    /// ([`fir_sensitivities`]), `false` forces the frequency grid (tests compare the two).
    fn new_with(
        dp: &FloatDatapath,
        vars: &[(usize, usize)],
        time_domain: bool,
    ) -> Result<StructureGains> {
        let sys = dp.node_system().map_err(Error::Internal)?;
        let (n, m, ns) = (sys.a.nrows(), sys.b.ncols(), dp.sums.len());
        let p = sys.output_sum.len();
        let float_radius = linalg::spectral_radius(&sys.a).map_err(lin_err("float poles"))?;
        if float_radius >= 1.0 {
            return Err(Error::Impossible {
                constraint: "stability".into(),
                needed: format!("the float filter has a pole of radius {float_radius} (>= 1)"),
            });
        }
        let mut bcat = DMatrix::zeros(n, m + ns);
        bcat.columns_mut(0, m).copy_from(&sys.b);
        bcat.columns_mut(m, ns).copy_from(&sys.be);
        let mut dcat = DMatrix::zeros(ns, m + ns);
        dcat.columns_mut(0, m).copy_from(&sys.dn);
        dcat.columns_mut(m, ns).copy_from(&sys.den);
        // One impulse pass of `[u | e] -> z`: the L1 gains, and the energies that
        // cross-check the Gramian H2 gains (subsets of its paths). When it does not
        // converge, the H2 gains sum on their own, so their errors come first as before.
        let aug_sums = StateSpace {
            a: sys.a.clone(),
            b: bcat,
            c: sys.cn.clone(),
            d: dcat,
        }
        .impulse_sums(SumsNeeded::L1, IMPULSE_TAIL_REL)
        .ok();
        let noise_cols: Vec<usize> = (m..m + ns).collect();
        let node_rows: Vec<usize> = (0..ns).collect();
        let input_cols: Vec<usize> = (0..m).collect();
        let energy =
            |rows: &[usize], cols: &[usize]| aug_sums.as_ref().map(|a| a.energy_block(rows, cols));
        let nto = sys.noise_to_outputs();
        let e = energy(&sys.output_sum, &noise_cols);
        let h2_eo = nto
            .h2_norm_checked_by(e.as_ref().map(|(h, t)| (h, t)))
            .map_err(lin_err("noise gains"))?;
        let dc_eo = nto.dc_gain().map_err(lin_err("noise DC gains"))?;
        let nsys = sys.node_system();
        let e = energy(&node_rows, &input_cols);
        let h2_un = nsys
            .h2_norm_checked_by(e.as_ref().map(|(h, t)| (h, t)))
            .map_err(lin_err("node H2"))?;
        let dc_un = nsys.dc_gain().map_err(lin_err("node DC"))?;
        let l1n = match &aug_sums {
            Some(a) => crate::math::lti::L1Norm {
                norm: a.l1(),
                length_used: a.length,
                converged: true,
                tail_rel: 0.0,
            },
            None => crate::math::lti::L1Norm {
                norm: DMatrix::zeros(0, 0),
                length_used: 1,
                converged: false,
                tail_rel: f64::INFINITY,
            },
        };
        if !l1n.converged {
            return Err(Error::Impossible {
                constraint: "overflow scaling".into(),
                needed: format!(
                    "impulse responses do not decay (pole radius {float_radius}): no rigorous L1 bound"
                ),
            });
        }
        // Frequency grid for the sensitivity Gram matrices.
        let want = (64.0 / (1.0 - float_radius)).min(65536.0);
        let grid = (want as usize).next_power_of_two().clamp(1024, 1 << 16);
        let nv = vars.len();
        let sig_sum: Vec<usize> = (0..dp.signal_names.len())
            .map(|k| writer(dp, qforge_model::Target::Signal(k)))
            .collect();
        let ops: Vec<(usize, Operand)> = vars
            .iter()
            .map(|&(s, t)| (s, dp.sums[s].terms[t].operand))
            .collect();
        let mut gram = vec![vec![DMatrix::<f64>::zeros(nv, nv); m]; p];
        let mut dc_sens = vec![vec![vec![0.0; nv]; m]; p];
        let ac = sys.a.map(|v| Complex::new(v, 0.0));
        let mut rhs = DMatrix::<Complex<f64>>::zeros(n, m + ns);
        for (idx, v) in sys.b.iter().enumerate() {
            rhs[idx] = Complex::new(*v, 0.0);
        }
        for r in 0..n {
            for k in 0..ns {
                rhs[(r, m + k)] = Complex::new(sys.be[(r, k)], 0.0);
            }
        }
        // P_c(w) = Ge(o, sum(c))(w) * W(operand(c), i)(w).
        let eval = |k: usize| -> FreqResponse {
            let w = 2.0 * std::f64::consts::PI * k as f64 / grid as f64;
            let z = Complex::new(w.cos(), w.sin());
            let mut zi = -ac.clone();
            for d in 0..n {
                zi[(d, d)] += z;
            }
            let x = if n == 0 {
                DMatrix::zeros(0, m + ns)
            } else {
                zi.lu()
                    .solve(&rhs)
                    .unwrap_or_else(|| DMatrix::zeros(n, m + ns))
            };
            // Ge: outputs x sums; Wst: n x m; Wsig: signals x m.
            let ge = DMatrix::from_fn(p, ns, |o, kk| {
                let j = sys.output_sum[o];
                let mut acc = Complex::new(sys.den[(j, kk)], 0.0);
                for r in 0..n {
                    acc += x[(r, m + kk)] * sys.cn[(j, r)];
                }
                acc
            });
            let wst = DMatrix::from_fn(n, m, |r, i| x[(r, i)]);
            let wsig = DMatrix::from_fn(sig_sum.len(), m, |kk, i| {
                let j = sig_sum[kk];
                let mut acc = Complex::new(sys.dn[(j, i)], 0.0);
                for r in 0..n {
                    acc += x[(r, i)] * sys.cn[(j, r)];
                }
                acc
            });
            (ge, wst, wsig)
        };
        let pc = |ge: &DMatrix<Complex<f64>>,
                  wst: &DMatrix<Complex<f64>>,
                  wsig: &DMatrix<Complex<f64>>,
                  o: usize,
                  i: usize,
                  c: usize|
         -> Complex<f64> {
            let (s, op) = ops[c];
            let w = match op {
                Operand::Input(a) => Complex::new(if a == i { 1.0 } else { 0.0 }, 0.0),
                Operand::State(a) => wst[(a, i)],
                Operand::Signal(a) => wsig[(a, i)],
            };
            ge[(o, s)] * w
        };
        // A structurally nilpotent `A` (every FIR form) has polynomial transfer functions of
        // degree at most n, so every P_c has at most 2n + 1 impulse-response samples: when
        // they fit the grid the grid sum below is exactly their time-domain inner product
        // (Parseval, no aliasing), computed here without a solve per frequency.
        let nilpotent = crate::reference::float_reference::structurally_nilpotent(&sys.a);
        if nv > 0 && time_domain && nilpotent && 2 * n < grid {
            fir_sensitivities(&sys, &ops, &sig_sum, &mut gram, &mut dc_sens);
        } else if nv > 0 {
            let (ge0, wst0, wsig0) = eval(0);
            for (o, dso) in dc_sens.iter_mut().enumerate() {
                for (i, dsi) in dso.iter_mut().enumerate() {
                    for (c, v) in dsi.iter_mut().enumerate() {
                        *v = pc(&ge0, &wst0, &wsig0, o, i, c).re;
                    }
                }
            }
            let half = grid / 2;
            let blk = 512usize;
            let mut start = 0;
            while start <= half {
                let end = (start + blk).min(half + 1);
                let cols = end - start;
                let mut pr = vec![vec![DMatrix::<f64>::zeros(nv, cols); m]; p];
                let mut pi = pr.clone();
                for (col, k) in (start..end).enumerate() {
                    let wgt = if k == 0 || k == half { 1.0 } else { 2.0 };
                    let sc = (wgt / grid as f64).sqrt();
                    let (ge, wst, wsig) = eval(k);
                    for o in 0..p {
                        for i in 0..m {
                            for c in 0..nv {
                                let v = pc(&ge, &wst, &wsig, o, i, c) * sc;
                                pr[o][i][(c, col)] = v.re;
                                pi[o][i][(c, col)] = v.im;
                            }
                        }
                    }
                }
                for o in 0..p {
                    for i in 0..m {
                        gram[o][i] += &pr[o][i] * pr[o][i].transpose();
                        gram[o][i] += &pi[o][i] * pi[o][i].transpose();
                    }
                }
                start = end;
            }
        }
        Ok(StructureGains {
            h2_eo,
            dc_eo,
            l1: l1n.norm,
            h2_un,
            dc_un,
            output_sum: sys.output_sum.clone(),
            gram,
            dc_sens,
            float_radius,
            grid,
        })
    }
}

/// The Gram matrices and DC sensitivities of [`StructureGains::new`] for a structurally
/// nilpotent `A` (an FIR structure), in the time domain: `P_c = Ge(o, sum(c)) W(operand(c), i)`
/// is the convolution of two impulse responses of at most `n + 1` samples each (`A^n = 0`),
/// the Gram matrix their inner products and the DC sensitivity their sums. The same numbers
/// as the frequency grid (Parseval; the caller checks `2n + 1 <= grid`) at `O(n^2)` per
/// coefficient instead of one `n x n` complex solve per grid point.
fn fir_sensitivities(
    sys: &crate::realize::float_datapath::NodeSystem,
    ops: &[(usize, Operand)],
    sig_sum: &[usize],
    gram: &mut [Vec<DMatrix<f64>>],
    dc_sens: &mut [Vec<Vec<f64>>],
) {
    let (n, m, ns) = (sys.a.nrows(), sys.b.ncols(), sys.den.ncols());
    let p = sys.output_sum.len();
    let a_rows: Vec<Vec<(usize, f64)>> = (0..n)
        .map(|r| {
            (0..n)
                .filter(|&k| sys.a[(r, k)] != 0.0)
                .map(|k| (k, sys.a[(r, k)]))
                .collect()
        })
        .collect();
    let row_dot = |j: usize, x: &DMatrix<f64>, col: usize| -> f64 {
        (0..n).map(|r| sys.cn[(j, r)] * x[(r, col)]).sum()
    };
    // ge[o][s][t]: noise e_s -> output o; wst[a][i][t]: input i -> state a; wsig likewise.
    let len = n + 1;
    let mut ge = vec![vec![vec![0.0; len]; ns]; p];
    let mut wst = vec![vec![vec![0.0; len]; m]; n];
    let mut wsig = vec![vec![vec![0.0; len]; m]; sig_sum.len()];
    for (go, &j) in ge.iter_mut().zip(&sys.output_sum) {
        for (s, g) in go.iter_mut().enumerate() {
            g[0] = sys.den[(j, s)];
        }
    }
    for (wk, &j) in wsig.iter_mut().zip(sig_sum) {
        for (i, w) in wk.iter_mut().enumerate() {
            w[0] = sys.dn[(j, i)];
        }
    }
    // x = A^(t-1) [B | Be], t = 1..=n.
    let mut x = DMatrix::zeros(n, m + ns);
    x.columns_mut(0, m).copy_from(&sys.b);
    x.columns_mut(m, ns).copy_from(&sys.be);
    for t in 1..len {
        for (go, &j) in ge.iter_mut().zip(&sys.output_sum) {
            for (s, g) in go.iter_mut().enumerate() {
                g[t] = row_dot(j, &x, m + s);
            }
        }
        for (a, w) in wst.iter_mut().enumerate() {
            for (i, wi) in w.iter_mut().enumerate() {
                wi[t] = x[(a, i)];
            }
        }
        for (wk, &j) in wsig.iter_mut().zip(sig_sum) {
            for (i, w) in wk.iter_mut().enumerate() {
                w[t] = row_dot(j, &x, i);
            }
        }
        let mut next = DMatrix::zeros(n, m + ns);
        for (r, row) in a_rows.iter().enumerate() {
            for col in 0..m + ns {
                next[(r, col)] = row.iter().map(|&(k, v)| v * x[(k, col)]).sum();
            }
        }
        x = next;
    }
    let delta: Vec<f64> = (0..len).map(|t| if t == 0 { 1.0 } else { 0.0 }).collect();
    for o in 0..p {
        for i in 0..m {
            let pc: Vec<Vec<f64>> = ops
                .iter()
                .map(|&(s, op)| {
                    let w: &[f64] = match op {
                        Operand::Input(a) if a == i => &delta,
                        Operand::Input(_) => &[],
                        Operand::State(a) => &wst[a][i],
                        Operand::Signal(a) => &wsig[a][i],
                    };
                    let g = &ge[o][s];
                    let mut c = vec![0.0; 2 * len - 1];
                    for (ta, &va) in g.iter().enumerate() {
                        if va == 0.0 {
                            continue;
                        }
                        for (tb, &vb) in w.iter().enumerate() {
                            c[ta + tb] += va * vb;
                        }
                    }
                    c
                })
                .collect();
            for (c, v) in dc_sens[o][i].iter_mut().enumerate() {
                *v = pc[c].iter().sum();
            }
            let g = &mut gram[o][i];
            for c in 0..pc.len() {
                for d in 0..=c {
                    let v: f64 = pc[c].iter().zip(&pc[d]).map(|(a, b)| a * b).sum();
                    g[(c, d)] = v;
                    g[(d, c)] = v;
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The conditional-mean bound of a rounding: the corpus notch's state x0 (fresh input
    /// `-2.2217e-5 u`, `u` in s16.15, LSB 2^-16: a spread of 2.9 LSB) against its x1
    /// (`-1.447e-3 u`: 190 LSB) and a sum without fresh input (fully correlated).
    #[test]
    fn conditional_mean_follows_the_fresh_spread() {
        let f = [Format::s(16, 15)];
        let q = 2f64.powi(-16);
        let x0 = conditional_mean_bound(&[-2.221653647887654e-5], &f, q, q / 2.0) / q;
        let x1 = conditional_mean_bound(&[-1.4470304562391064e-3], &f, q, q / 2.0) / q;
        let none = conditional_mean_bound(&[0.0], &f, q, q / 2.0) / q;
        // independently: numpy, the same sum (0.02451 and 6.81e-4)
        assert!((x0 - 0.02451).abs() < 2e-4, "{x0}");
        assert!((x1 - 6.81e-4).abs() < 2e-5, "{x1}");
        assert_eq!(none, 0.5);
    }

    /// The notch's state x0 (path L1 440, H2 0.707) makes its white-noise prediction
    /// unreliable; the same rounding into a memoryless path (L1 = H2), with a slow part
    /// that moves by 2 LSB per sample, or dithered over
    /// 35600 LSB by a fresh input, does not.
    #[test]
    fn correlated_rounding_is_declared_where_slow_paths_amplify_it() {
        let f = [Format::s(16, 15)];
        let q = 2f64.powi(-16);
        let e = RoundingError::new(54, 16, Rounding::Nearest);
        let names = vec!["x0".to_string()];
        let check = |fresh: f64, l1: f64, h2: f64, slow: f64| {
            correlated_rounding(&CorrelationInputs {
                names: &names,
                fresh: &[vec![fresh]],
                slow_step: &[slow],
                inputs: &f,
                lsb: &[q],
                errs: &[e],
                l1: &[l1],
                h2: &[h2],
                predicted_rms: 4.95e-6,
            })
        };
        // x0 of the notch: its slow part a01 x1 moves by 0.003 LSB per sample
        let why = check(-2.221653647887654e-5, 440.0, 0.707, 0.003).expect("declared unreliable");
        assert!(
            why.starts_with("correlated rounding") && why.contains("x0"),
            "{why}"
        );
        assert_eq!(check(-2.221653647887654e-5, 0.707, 0.707, 0.003), None);
        assert_eq!(check(0.2718281828, 440.0, 0.707, 0.003), None);
        // the same rounding with a slow part that moves by 2 LSB per sample: white again
        assert_eq!(check(-2.221653647887654e-5, 440.0, 0.707, 2.0), None);
    }

    /// The FIR sensitivities in the time domain equal the frequency grid's, on a
    /// pre-adder (signals) and a transposed (noise through states) FIR datapath.
    #[test]
    fn fir_sensitivities_match_the_frequency_grid() {
        use crate::realize::structures;
        let h = [0.05, -0.2, 0.3, 0.7, 0.3, -0.2, 0.05];
        for dp in [
            structures::fir_symmetric(&h, structures::FirSymmetry::Symmetric),
            structures::fir_transposed(&h),
        ] {
            let vars: Vec<(usize, usize)> = dp
                .sums
                .iter()
                .enumerate()
                .flat_map(|(s, x)| (0..x.terms.len()).map(move |t| (s, t)))
                .filter(|&(s, t)| !structures::is_trivial_coefficient(dp.sums[s].terms[t].coef))
                .collect();
            assert!(vars.len() >= 4, "{}", dp.realization);
            let fast = StructureGains::new_with(&dp, &vars, true).unwrap();
            let grid = StructureGains::new_with(&dp, &vars, false).unwrap();
            let g = &fast.gram[0][0];
            let scale = g.amax();
            assert!(scale > 0.1, "{}", dp.realization);
            let err = (g - &grid.gram[0][0]).amax();
            assert!(
                err < 1e-12 * scale,
                "{}: gram differs by {err:e}",
                dp.realization
            );
            for (a, b) in fast.dc_sens[0][0].iter().zip(&grid.dc_sens[0][0]) {
                assert!((a - b).abs() < 1e-12, "{}: dc {a} vs {b}", dp.realization);
            }
        }
    }

    #[test]
    fn coefficient_quantization_round_half_up() {
        // 0.3 at 8 bits: largest f with round(0.3 2^f) <= 127 is f = 8 (77), 77 odd.
        let q = quantize_coefficient(0.3, 8).unwrap();
        assert_eq!((q.raw, q.frac, q.word), (77, 8, 8));
        // -1 is trivial: s1.0 raw -1.
        let q = quantize_coefficient(-1.0, 18).unwrap();
        assert_eq!((q.raw, q.frac, q.word), (-1, 0, 1));
        assert!(q.is_trivial());
        let q = quantize_coefficient(1.0, 18).unwrap();
        assert!(q.is_one());
        // 0.75 at 10 bits: raw 3, frac 2 after stripping zeros.
        let q = quantize_coefficient(0.75, 10).unwrap();
        assert_eq!((q.raw, q.frac, q.word), (3, 2, 3));
        // a positive value at one bit rounds to zero
        assert!(quantize_coefficient(0.3, 1).is_none());
        // huge and tiny values keep their relative precision
        let q = quantize_coefficient(3e-6, 18).unwrap();
        assert!((q.value() - 3e-6).abs() < 3e-6 * 2f64.powi(-16));
        let q = quantize_coefficient(-1.234e27, 18).unwrap();
        assert!((q.value() + 1.234e27).abs() < 1.234e27 * 2f64.powi(-16));
        // exhaustive check of the round-half-up / largest-f rule on a few values
        for &c in &[0.1, -0.1, 0.999, -0.999, 1.5, -1.5, 123.456, -7.0e-3] {
            for w in 2..20u32 {
                let q = quantize_coefficient(c, w).unwrap();
                assert!(q.word <= w);
                assert!((q.value() - c).abs() <= 2f64.powi(-q.frac) / 2.0 + 1e-300);
            }
        }
    }

    #[test]
    fn rounding_error_moments() {
        let e = RoundingError::new(10, 8, Rounding::Nearest);
        let q = 2f64.powi(-8);
        assert!((e.var - q * q / 12.0 * (1.0 - 1.0 / 16.0)).abs() < 1e-20);
        assert_eq!(e.mean, q / 8.0);
        assert_eq!(e.max_abs, q / 2.0);
        let f = RoundingError::new(10, 8, Rounding::Floor);
        assert_eq!(f.mean, -(q / 2.0) * 0.75);
        assert_eq!(f.max_abs, q * 0.75);
        assert_eq!(RoundingError::new(8, 8, Rounding::Nearest).var, 0.0);
        let s = InputStats::of(Format::s(16, 15));
        assert_eq!(s.mean, -(2f64.powi(-16)));
    }
}
