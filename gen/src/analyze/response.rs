//! Frequency-response budget: `[[budget.response]]` limits (pass-band ripple, stop-band
//! attenuation, deviation from the float response) on the quantized filter, as constraints
//! of the word-length optimizer.
//!
//! Each limit is resolved to one path (input -> output) and gets its own frequency grid: a
//! uniform part over the band ([`BAND_POINTS`], edges included) plus, around every float pole
//! of radius `r` whose angle is near the band, points spaced `(1 - r) / POLE_STEPS_PER_WIDTH`
//! over `± POLE_SPAN (1 - r)`: a resonance of half-width `1 - r` is sampled finely however
//! narrow the band or the resonance.
//!
//! - **Inner model** (the optimizer's descent): the first-order coefficient sensitivity of the
//!   response, `H_q(w) ~ H(w) + sum_c S_c(w) d_c` with `S_c = G_e(sum(c))(w) W(operand(c))(w)`
//!   (the transfer from the coefficient's sum to the output times the transfer from the input
//!   to the coefficient's operand), on the grid; one coefficient move updates it in O(grid).
//!   The quantization may use `margin` of the slack the float filter leaves to the limit.
//! - **Exact check** (before a design is accepted): the response of the quantized coefficients
//!   (the quantized datapath's own state space, no linearization) on the grid, the extrema
//!   refined by golden-section search between grid neighbours, against the limit itself.
//!
//! Magnitudes are compared squared (no logarithm in the inner loop).

use crate::analyze::wordlength::Requirements;
use crate::error::{Diagnostic, Error, Result};
use crate::math::lti::StateSpace;
use crate::realize::float_datapath::{FloatDatapath, NodeSystem};
use crate::spec::ResponseKind;
use nalgebra::{Complex, DMatrix};
use qforge_model::{Operand, Target};
use serde::Serialize;
use std::f64::consts::PI;

type C = Complex<f64>;

/// Uniform grid points over each band, edges included.
pub const BAND_POINTS: usize = 1024;
/// Grid points per pole half-width `1 - r` near a pole.
pub const POLE_STEPS_PER_WIDTH: f64 = 8.0;
/// Half-widths on each side of a pole's angle that get the fine grid.
pub const POLE_SPAN: f64 = 16.0;
/// Uniform points of the whole-range grid for the float peak gain.
pub const PEAK_POINTS: usize = 4096;
/// Grid extrema refined by golden-section search in the exact check.
pub const REFINED_EXTREMA: usize = 8;

/// A limit resolved to one path, with its grid, float response and sensitivities.
#[derive(Debug, Clone)]
pub struct PathLimit {
    /// Index of the entry in `budget.response`.
    pub index: usize,
    /// Input of the path.
    pub input: usize,
    /// Output of the path.
    pub output: usize,
    /// What is limited.
    pub kind: ResponseKind,
    /// Band, Hz.
    pub band_hz: (f64, f64),
    /// Band, rad/sample.
    band: (f64, f64),
    /// Peak float magnitude of the path over all frequencies (attenuation reference).
    pub reference_gain: f64,
    /// The float filter's value of the metric (dB), exact (refined).
    pub float_db: f64,
    /// The float filter's value of the metric on the grid.
    float_grid_db: f64,
    /// Grid, rad/sample.
    grid: Vec<f64>,
    /// Float response on the grid.
    hf: Vec<C>,
    /// Per variable coefficient, its sensitivity on the grid.
    sens: Vec<Vec<C>>,
}

impl PathLimit {
    /// Grid size.
    pub fn grid_points(&self) -> usize {
        self.grid.len()
    }
}

/// Every limit of a spec on one float datapath.
#[derive(Debug, Clone)]
pub struct ResponseModel {
    /// One per (entry, path).
    pub limits: Vec<PathLimit>,
    fs: f64,
    /// The float datapath's input-output system (the deviation reference).
    float: StateSpace,
}

/// The value of a limit's metric, dB, from the extrema of the squared magnitude (ripple,
/// attenuation) or of the squared magnitude ratio to the float response (deviation).
fn metric_db(kind: ResponseKind, max_sq: f64, min_sq: f64, reference_gain: f64) -> f64 {
    match kind {
        ResponseKind::Ripple(_) => 10.0 * (max_sq / min_sq).log10(),
        ResponseKind::Attenuation(_) => 20.0 * reference_gain.log10() - 10.0 * max_sq.log10(),
        ResponseKind::Deviation(_) => (10.0 * max_sq.log10()).max(-10.0 * min_sq.log10()),
    }
}

/// Whether a metric value meets a limit.
fn meets(kind: ResponseKind, v: f64) -> bool {
    match kind {
        ResponseKind::Ripple(l) | ResponseKind::Deviation(l) => v <= l,
        ResponseKind::Attenuation(l) => v >= l,
    }
}

/// The inner model's allowance: the float value moved by `margin` of its slack to the limit.
fn allowed(l: &PathLimit, margin: f64) -> f64 {
    match l.kind {
        ResponseKind::Ripple(x) => l.float_grid_db + margin * (x - l.float_db),
        ResponseKind::Attenuation(x) => l.float_grid_db - margin * (l.float_db - x),
        ResponseKind::Deviation(x) => margin * x,
    }
}

/// The fraction of its slack a predicted value uses (0: the float value).
fn used(l: &PathLimit, v: f64) -> f64 {
    match l.kind {
        ResponseKind::Ripple(x) => (v - l.float_grid_db) / (x - l.float_db),
        ResponseKind::Attenuation(x) => (l.float_grid_db - v) / (l.float_db - x),
        ResponseKind::Deviation(x) => v / x,
    }
    .max(0.0)
}

/// `(zI - A)^-1 [B | Be]` at `w`, with the node system's output rows: the transfer from the
/// inputs and noise sources to every state.
fn state_transfer(sys: &NodeSystem, w: f64) -> Option<DMatrix<C>> {
    let n = sys.a.nrows();
    let (m, ns) = (sys.b.ncols(), sys.be.ncols());
    if n == 0 {
        return Some(DMatrix::zeros(0, m + ns));
    }
    let z = C::new(w.cos(), w.sin());
    let mut zi = sys.a.map(|v| C::new(-v, 0.0));
    for d in 0..n {
        zi[(d, d)] += z;
    }
    let mut rhs = DMatrix::<C>::zeros(n, m + ns);
    for r in 0..n {
        for k in 0..m {
            rhs[(r, k)] = C::new(sys.b[(r, k)], 0.0);
        }
        for k in 0..ns {
            rhs[(r, m + k)] = C::new(sys.be[(r, k)], 0.0);
        }
    }
    zi.lu().solve(&rhs)
}

/// The response of one path and its sensitivities to `ops` (per variable: its sum and the
/// operand it multiplies) at `w`.
fn path_point(
    sys: &NodeSystem,
    sig_sum: &[usize],
    ops: &[(usize, Operand)],
    i: usize,
    o: usize,
    w: f64,
) -> Option<(C, Vec<C>)> {
    let x = state_transfer(sys, w)?;
    let (n, m) = (sys.a.nrows(), sys.b.ncols());
    let row = |j: usize, col: usize, d: f64| -> C {
        let mut acc = C::new(d, 0.0);
        for r in 0..n {
            acc += x[(r, col)] * sys.cn[(j, r)];
        }
        acc
    };
    let jo = sys.output_sum[o];
    let h = row(jo, i, sys.dn[(jo, i)]);
    let s = ops
        .iter()
        .map(|&(s, op)| {
            let ge = row(jo, m + s, sys.den[(jo, s)]);
            let wv = match op {
                Operand::Input(a) => C::new(if a == i { 1.0 } else { 0.0 }, 0.0),
                Operand::State(a) => x[(a, i)],
                Operand::Signal(a) => {
                    let j = sig_sum[a];
                    row(j, i, sys.dn[(j, i)])
                }
            };
            ge * wv
        })
        .collect();
    Some((h, s))
}

/// For `dp`: the sum writing each signal, and per variable coefficient `(sum, term)` its sum
/// and the operand it multiplies (what [`path_point`] needs).
fn operands(dp: &FloatDatapath, vars: &[(usize, usize)]) -> (Vec<usize>, Vec<(usize, Operand)>) {
    let sig_sum = (0..dp.signal_names.len())
        .map(|k| {
            dp.sums
                .iter()
                .position(|s| s.target == Target::Signal(k))
                .unwrap_or(0)
        })
        .collect();
    let ops = vars
        .iter()
        .map(|&(s, t)| (s, dp.sums[s].terms[t].operand))
        .collect();
    (sig_sum, ops)
}

/// `H(e^{jw})[o, i]` of an input-output system.
fn io_point(ss: &StateSpace, i: usize, o: usize, w: f64) -> Option<C> {
    ss.frequency_response(w).map(|h| h[(o, i)])
}

/// The grid of a band `[lo, hi]` (rad/sample) for a system with `poles`.
fn band_grid(lo: f64, hi: f64, poles: &[C], uniform: usize) -> Vec<f64> {
    let mut g: Vec<f64> = (0..uniform)
        .map(|k| lo + (hi - lo) * k as f64 / (uniform - 1) as f64)
        .collect();
    for p in poles.iter().filter(|p| p.im >= 0.0) {
        let d = (1.0 - p.norm()).max(1e-9);
        if d > 0.2 {
            continue;
        }
        let th = p.im.atan2(p.re);
        let step = d / POLE_STEPS_PER_WIDTH;
        let half = (POLE_SPAN * POLE_STEPS_PER_WIDTH) as i64;
        for k in -half..=half {
            let w = th + step * k as f64;
            if w > lo && w < hi {
                g.push(w);
            }
        }
    }
    g.sort_by(f64::total_cmp);
    g.dedup_by(|a, b| (*a - *b).abs() <= 1e-15 * b.abs().max(1e-300));
    g
}

/// The extremes of `f` over a band: the grid values, then the best `REFINED_EXTREMA` local
/// maxima (and minima) refined by golden-section search between their grid neighbours.
/// Returns `(max, argmax, min, argmin)`; `None` values of `f` are skipped.
fn extremes(grid: &[f64], vals: &[f64], f: &dyn Fn(f64) -> Option<f64>) -> (f64, f64, f64, f64) {
    let n = grid.len();
    let refine = |k: usize, sign: f64| -> (f64, f64) {
        let (mut a, mut b) = (grid[k.saturating_sub(1)], grid[(k + 1).min(n - 1)]);
        let g = |w: f64| f(w).map_or(f64::NEG_INFINITY, |v| sign * v);
        let r = (5f64.sqrt() - 1.0) / 2.0;
        let (mut c, mut d) = (b - r * (b - a), a + r * (b - a));
        let (mut fc, mut fd) = (g(c), g(d));
        let mut best = (sign * vals[k], grid[k]);
        for _ in 0..60 {
            if fc > fd {
                b = d;
                d = c;
                fd = fc;
                c = b - r * (b - a);
                fc = g(c);
            } else {
                a = c;
                c = d;
                fc = fd;
                d = a + r * (b - a);
                fd = g(d);
            }
            if (b - a).abs() <= 1e-13 * b.abs().max(1e-6) {
                break;
            }
        }
        for (v, w) in [(fc, c), (fd, d)] {
            if v > best.0 {
                best = (v, w);
            }
        }
        (sign * best.0, best.1)
    };
    let mut out = [(f64::NEG_INFINITY, 0.0), (f64::INFINITY, 0.0)];
    for (slot, sign) in [(0usize, 1.0), (1usize, -1.0)] {
        let mut local: Vec<usize> = (0..n)
            .filter(|&k| {
                let v = sign * vals[k];
                (k == 0 || v >= sign * vals[k - 1]) && (k + 1 == n || v >= sign * vals[k + 1])
            })
            .collect();
        local.sort_by(|&a, &b| (sign * vals[b]).total_cmp(&(sign * vals[a])));
        for &k in local.iter().take(REFINED_EXTREMA) {
            let (v, w) = refine(k, sign);
            let better = if sign > 0.0 {
                v > out[slot].0
            } else {
                v < out[slot].0
            };
            if better {
                out[slot] = (v, w);
            }
        }
    }
    (out[0].0, out[0].1, out[1].0, out[1].1)
}

fn spec_err(req: &Requirements, index: usize, key: &str, msg: String, help: String) -> Error {
    Error::Spec(Box::new(
        Diagnostic::new(
            req.source_file.clone(),
            format!("budget.response[{index}].{key}"),
            msg,
        )
        .with_help(help),
    ))
}

/// One result of a limit on a design: the float, predicted (first-order) and measured
/// (exact response of the quantized coefficients) values of its metric.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ResponseResult {
    /// Index of the entry in `budget.response`.
    pub index: usize,
    /// `ripple_db`, `attenuation_db` or `deviation_db`.
    pub key: String,
    /// Input of the path.
    pub input: String,
    /// Output of the path.
    pub output: String,
    /// Band, Hz.
    pub band_hz: [f64; 2],
    /// The limit, dB.
    pub limit_db: f64,
    /// The float filter's value, dB.
    pub float_db: f64,
    /// The optimizer's first-order prediction for the quantized coefficients, dB.
    pub predicted_db: f64,
    /// The exact response of the quantized coefficients, dB.
    pub measured_db: f64,
    /// Where the measured value is attained (the smallest magnitude of a ripple, the
    /// largest of an attenuation, the largest deviation), Hz.
    pub worst_hz: f64,
    /// The float peak gain the attenuation is measured from, dB.
    pub reference_gain_db: f64,
    /// Whether the measured value meets the limit.
    pub met: bool,
    /// Grid points of the band.
    pub grid_points: usize,
}

impl ResponseModel {
    /// The limits of `req.budget.response` on `dp`'s float structure, with sensitivities to
    /// the coefficients `vars` (`(sum, term)`); `None` when the spec has none. A limit the
    /// float filter itself misses is a spec error at its field.
    pub fn new(
        dp: &FloatDatapath,
        req: &Requirements,
        vars: &[(usize, usize)],
    ) -> Result<Option<ResponseModel>> {
        if req.budget.response.is_empty() {
            return Ok(None);
        }
        let sys = dp.node_system().map_err(Error::Internal)?;
        let io = sys.io_system();
        let poles = io.poles().map_err(crate::analyze::wordlength::lin_err(
            "float poles for the response grid",
        ))?;
        let fs = req.sample_rate_hz;
        let (sig_sum, ops) = operands(dp, vars);
        let mut limits = Vec::new();
        for (index, rl) in req.budget.response.iter().enumerate() {
            let ins: Vec<usize> = rl.input.map_or((0..dp.n_inputs).collect(), |i| vec![i]);
            let outs: Vec<usize> = rl.output.map_or((0..dp.n_outputs).collect(), |o| vec![o]);
            for &o in &outs {
                for &i in &ins {
                    let peak_of = |w: f64| io_point(&io, i, o, w).map(|h| h.norm_sqr());
                    let pg = band_grid(0.0, PI, &poles, PEAK_POINTS);
                    let pv: Vec<f64> = pg.iter().map(|&w| peak_of(w).unwrap_or(0.0)).collect();
                    let reference_gain = extremes(&pg, &pv, &peak_of).0.sqrt();
                    let band = (2.0 * PI * rl.band_hz.0 / fs, 2.0 * PI * rl.band_hz.1 / fs);
                    let grid = band_grid(band.0, band.1, &poles, BAND_POINTS);
                    let mut hf = Vec::with_capacity(grid.len());
                    let mut sens = vec![Vec::with_capacity(grid.len()); vars.len()];
                    for &w in &grid {
                        let (h, s) =
                            path_point(&sys, &sig_sum, &ops, i, o, w).ok_or_else(|| {
                                Error::Impossible {
                                    constraint: format!("budget.response[{index}]"),
                                    needed: format!(
                                        "the float response is singular at {:.6e} Hz",
                                        w * fs / (2.0 * PI)
                                    ),
                                }
                            })?;
                        hf.push(h);
                        for (c, v) in s.into_iter().enumerate() {
                            sens[c].push(v);
                        }
                    }
                    let path = format!(
                        "{} -> {}",
                        req.inputs.get(i).map_or("?", |p| p.name.as_str()),
                        req.outputs.get(o).map_or("?", |p| p.name.as_str())
                    );
                    let peak = hf.iter().map(|h| h.norm_sqr()).fold(0.0, f64::max);
                    if reference_gain == 0.0 || peak == 0.0 && rl.kind.key() != "attenuation_db" {
                        return Err(spec_err(
                            req,
                            index,
                            "band_hz",
                            format!("the float response of {path} is zero on the band"),
                            "a ripple or deviation limit needs a band where the filter passes signal".into(),
                        ));
                    }
                    let mut l = PathLimit {
                        index,
                        input: i,
                        output: o,
                        kind: rl.kind,
                        band_hz: rl.band_hz,
                        band,
                        reference_gain,
                        float_db: 0.0,
                        float_grid_db: 0.0,
                        grid,
                        hf,
                        sens,
                    };
                    if let ResponseKind::Deviation(_) = l.kind {
                        // A zero of the float path on the unit circle inside the band: the
                        // deviation in dB is unbounded next to it whatever the grid.
                        let path_ss = StateSpace {
                            a: io.a.clone(),
                            b: io.b.columns(i, 1).into_owned(),
                            c: io.c.rows(o, 1).into_owned(),
                            d: io.d.view((o, i), (1, 1)).into_owned(),
                        };
                        let on_circle = crate::realize::structures::siso_zeros(&path_ss)
                            .map_or(Vec::new(), |z| z.0)
                            .into_iter()
                            .filter(|z| (z.norm() - 1.0).abs() <= 1e-6)
                            .map(|z| z.im.atan2(z.re).abs())
                            .find(|w| *w >= band.0 && *w <= band.1);
                        if let Some(w) = on_circle {
                            return Err(spec_err(
                                req,
                                index,
                                "deviation_db",
                                format!(
                                    "the float response of {path} has a zero on the unit circle at {:.6e} Hz, inside the band, where a deviation in dB is undefined",
                                    w * fs / (2.0 * PI)
                                ),
                                "limit that stop band with attenuation_db instead, or keep the deviation band off the zero".into(),
                            ));
                        }
                        if let Some(k) = l.hf.iter().position(|h| h.norm_sqr() <= 1e-24 * peak) {
                            return Err(spec_err(
                                req,
                                index,
                                "deviation_db",
                                format!(
                                    "the float response of {path} is (nearly) zero at {:.6e} Hz, where a deviation in dB is undefined",
                                    l.grid[k] * fs / (2.0 * PI)
                                ),
                                "limit a stop band with attenuation_db instead, or move the band off the zero".into(),
                            ));
                        }
                    }
                    let hf_grid = l.hf.clone();
                    l.float_grid_db = l.grid_metric(&hf_grid);
                    l.float_db = l.exact_metric(&io, &io).0;
                    if !meets(l.kind, l.float_db)
                        || (l.kind.key() != "deviation_db" && l.float_db == l.kind.limit_db())
                    {
                        let what = match l.kind {
                            ResponseKind::Ripple(_) => "ripple",
                            ResponseKind::Attenuation(_) => "attenuation",
                            ResponseKind::Deviation(_) => "deviation",
                        };
                        return Err(spec_err(
                            req,
                            index,
                            l.kind.key(),
                            format!(
                                "the float filter itself has {what} {:.4} dB on {path} over [{}, {}] Hz (limit {} dB); quantization cannot be relied on to do better",
                                l.float_db, rl.band_hz.0, rl.band_hz.1, l.kind.limit_db()
                            ),
                            format!(
                                "relax the limit beyond the float filter's {:.4} dB (the slack is what quantization may use), or redesign the float filter",
                                l.float_db
                            ),
                        ));
                    }
                    limits.push(l);
                }
            }
        }
        Ok(Some(ResponseModel {
            limits,
            fs,
            float: io,
        }))
    }

    /// The first-order predicted responses for coefficient errors `delta` (one per
    /// variable), per limit on its grid.
    pub fn predict(&self, delta: &[f64]) -> Vec<Vec<C>> {
        self.limits
            .iter()
            .map(|l| {
                let mut h = l.hf.clone();
                for (c, &d) in delta.iter().enumerate() {
                    if d != 0.0 {
                        for (hk, sk) in h.iter_mut().zip(&l.sens[c]) {
                            *hk += sk * d;
                        }
                    }
                }
                h
            })
            .collect()
    }

    /// `base` (predicted responses) updated for coefficient error changes `(var, change)`.
    pub fn update(&self, base: &[Vec<C>], changes: &[(usize, f64)]) -> Vec<Vec<C>> {
        self.limits
            .iter()
            .zip(base)
            .map(|(l, b)| {
                let mut h = b.clone();
                for &(c, d) in changes {
                    if d != 0.0 {
                        for (hk, sk) in h.iter_mut().zip(&l.sens[c]) {
                            *hk += sk * d;
                        }
                    }
                }
                h
            })
            .collect()
    }

    /// The inner-model check of predicted responses: the added (normalized) error metric and
    /// the first limit the prediction misses with `margin` of the slack, as
    /// `(constraint, needed)`.
    pub fn inner(&self, hq: &[Vec<C>], margin: f64) -> (f64, Option<(String, String)>) {
        let mut metric = 0.0;
        let mut fail = None;
        for (l, h) in self.limits.iter().zip(hq) {
            let v = l.grid_metric(h);
            let v = if v.is_nan() { f64::INFINITY } else { v };
            metric += used(l, v);
            let ok = match l.kind {
                ResponseKind::Attenuation(_) => v >= allowed(l, margin),
                _ => v <= allowed(l, margin),
            };
            if !ok && fail.is_none() {
                fail = Some((
                    format!("budget.response[{}].{} = {}", l.index, l.kind.key(), l.kind.limit_db()),
                    format!(
                        "predicted {v:.4} dB over [{}, {}] Hz (inner model, {margin:.3} of the float filter's slack; float {:.4} dB)",
                        l.band_hz.0, l.band_hz.1, l.float_db
                    ),
                ));
            }
        }
        (metric, fail)
    }

    /// The exact check of a quantized datapath: every limit against its value on the
    /// quantized coefficients' own response (refined extrema). `Err` names the first miss.
    pub fn exact_check(&self, qdp: &FloatDatapath) -> Result<()> {
        let q = qdp.node_system().map_err(Error::Internal)?.io_system();
        for l in &self.limits {
            let (v, at) = l.exact_metric(&q, &self.float);
            if !meets(l.kind, v) || v.is_nan() {
                return Err(Error::Impossible {
                    constraint: format!(
                        "budget.response[{}].{} = {}",
                        l.index,
                        l.kind.key(),
                        l.kind.limit_db()
                    ),
                    needed: format!(
                        "exact response of the quantized coefficients: {v:.4} dB over [{}, {}] Hz (worst at {:.6e} Hz; float {:.4} dB)",
                        l.band_hz.0,
                        l.band_hz.1,
                        at * self.fs / (2.0 * PI),
                        l.float_db
                    ),
                });
            }
        }
        Ok(())
    }

    /// The results of a design: float, predicted (first-order, from the coefficient errors
    /// `delta`, refined on the prediction) and measured (exact) values of every limit.
    pub fn results(
        &self,
        dp: &FloatDatapath,
        qdp: &FloatDatapath,
        vars: &[(usize, usize)],
        delta: &[f64],
        req: &Requirements,
    ) -> Vec<ResponseResult> {
        let (Ok(sys), Ok(qsys)) = (dp.node_system(), qdp.node_system()) else {
            return Vec::new();
        };
        let fio = sys.io_system();
        let q = qsys.io_system();
        let (sig_sum, ops) = operands(dp, vars);
        let hq = self.predict(delta);
        self.limits
            .iter()
            .zip(&hq)
            .map(|(l, h)| {
                let pred_at = |w: f64| -> Option<C> {
                    let (h, s) = path_point(&sys, &sig_sum, &ops, l.input, l.output, w)?;
                    Some(h + s.iter().zip(delta).map(|(s, d)| s * *d).sum::<C>())
                };
                let predicted = l.refined_metric(h, &pred_at, &fio);
                let (measured, at) = l.exact_metric(&q, &fio);
                ResponseResult {
                    index: l.index,
                    key: l.kind.key().into(),
                    input: req
                        .inputs
                        .get(l.input)
                        .map_or("?".into(), |p| p.name.clone()),
                    output: req
                        .outputs
                        .get(l.output)
                        .map_or("?".into(), |p| p.name.clone()),
                    band_hz: [l.band_hz.0, l.band_hz.1],
                    limit_db: l.kind.limit_db(),
                    float_db: l.float_db,
                    predicted_db: predicted.0,
                    measured_db: measured,
                    worst_hz: at * self.fs / (2.0 * PI),
                    reference_gain_db: 20.0 * l.reference_gain.log10(),
                    met: meets(l.kind, measured),
                    grid_points: l.grid.len(),
                }
            })
            .collect()
    }
}

impl PathLimit {
    /// The squared quantity whose extrema make the metric: `|H|^2`, or `|H / H_f|^2` for a
    /// deviation.
    fn quantity(&self, h: C, hf: C) -> f64 {
        match self.kind {
            ResponseKind::Deviation(_) => h.norm_sqr() / hf.norm_sqr(),
            _ => h.norm_sqr(),
        }
    }

    /// The metric of a response on the grid (no refinement).
    fn grid_metric(&self, h: &[C]) -> f64 {
        let (mut mx, mut mn) = (0.0f64, f64::INFINITY);
        for (k, &v) in h.iter().enumerate() {
            let x = self.quantity(v, self.hf[k]);
            mx = mx.max(x);
            mn = mn.min(x);
        }
        metric_db(self.kind, mx, mn, self.reference_gain)
    }

    /// The metric of the response `at(w)` (grid values `h`), extrema refined; with the
    /// frequency (rad/sample) where the binding extreme is attained.
    fn refined_metric(
        &self,
        h: &[C],
        at: &dyn Fn(f64) -> Option<C>,
        float: &StateSpace,
    ) -> (f64, f64) {
        let vals: Vec<f64> = h
            .iter()
            .zip(&self.hf)
            .map(|(&v, &f)| self.quantity(v, f))
            .collect();
        let f = |w: f64| -> Option<f64> {
            let v = at(w)?;
            let hf = match self.kind {
                ResponseKind::Deviation(_) => io_point(float, self.input, self.output, w)?,
                _ => C::new(1.0, 0.0),
            };
            Some(self.quantity(v, hf))
        };
        let (mx, wmx, mn, wmn) = extremes(&self.grid, &vals, &f);
        let v = metric_db(self.kind, mx, mn, self.reference_gain);
        let at = match self.kind {
            ResponseKind::Ripple(_) => wmn,
            ResponseKind::Attenuation(_) => wmx,
            ResponseKind::Deviation(_) => {
                if 10.0 * mx.log10() >= -10.0 * mn.log10() {
                    wmx
                } else {
                    wmn
                }
            }
        };
        (v, at.clamp(self.band.0, self.band.1))
    }

    /// The exact metric of an input-output system `q` (float reference `float` for a
    /// deviation), extrema refined.
    fn exact_metric(&self, q: &StateSpace, float: &StateSpace) -> (f64, f64) {
        let h: Vec<C> = self
            .grid
            .iter()
            .map(|&w| io_point(q, self.input, self.output, w).unwrap_or(C::new(f64::NAN, 0.0)))
            .collect();
        self.refined_metric(&h, &|w| io_point(q, self.input, self.output, w), float)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::spec::{Budget, OutputSpec, PortSpec, ResponseLimit};
    use qforge_model::Format;

    fn req(limits: Vec<ResponseLimit>) -> Requirements {
        Requirements {
            name: "t".into(),
            source_file: "t.toml".into(),
            sample_rate_hz: 1000.0,
            inputs: vec![PortSpec {
                name: "u".into(),
                format: Format::s(16, 15),
            }],
            outputs: vec![OutputSpec {
                name: "y".into(),
                format: None,
            }],
            budget: Budget {
                response: limits,
                ..Budget::rms(1e-4)
            },
            target: crate::spec::Target::default(),
        }
    }

    /// A resonant two-state filter (poles 0.95 e^{±j 0.6}).
    fn dp() -> FloatDatapath {
        let (r, th) = (0.95f64, 0.6f64);
        let ss = StateSpace {
            a: DMatrix::from_row_slice(
                2,
                2,
                &[r * th.cos(), r * th.sin(), -r * th.sin(), r * th.cos()],
            ),
            b: DMatrix::from_row_slice(2, 1, &[0.3, 0.1]),
            c: DMatrix::from_row_slice(1, 2, &[0.2, -0.4]),
            d: DMatrix::from_row_slice(1, 1, &[0.05]),
        };
        FloatDatapath::from_state_space(&ss, "given")
    }

    #[test]
    fn first_order_sensitivity_matches_the_exact_response() {
        let dp = dp();
        let vars: Vec<(usize, usize)> = dp
            .sums
            .iter()
            .enumerate()
            .flat_map(|(s, x)| (0..x.terms.len()).map(move |t| (s, t)))
            .collect();
        let r = req(vec![ResponseLimit {
            band_hz: (50.0, 150.0),
            kind: ResponseKind::Ripple(40.0),
            input: None,
            output: None,
        }]);
        let rm = ResponseModel::new(&dp, &r, &vars).unwrap().unwrap();
        let l = &rm.limits[0];
        assert!(
            l.grid_points() > BAND_POINTS,
            "the pole near the band adds points"
        );
        for v in 0..vars.len() {
            let mut ratio = Vec::new();
            for eps in [1e-4, 1e-5] {
                let mut delta = vec![0.0; vars.len()];
                delta[v] = eps;
                let (s, t) = vars[v];
                let pert =
                    dp.map_coefficients(|si, ti, c| if (si, ti) == (s, t) { c + eps } else { c });
                let q = pert.node_system().unwrap().io_system();
                let pred = &rm.predict(&delta)[0];
                let (mut e1, mut e0) = (0.0f64, 0.0f64);
                for (k, &w) in l.grid.iter().enumerate() {
                    let exact = io_point(&q, 0, 0, w).unwrap();
                    e1 = e1.max((pred[k] - exact).norm());
                    e0 = e0.max((l.hf[k] - exact).norm());
                }
                assert!(e0 > 1e-2 * eps, "coefficient {v}: change {e0:e}");
                ratio.push(e1 / e0);
            }
            // First order: the change is O(eps), the model's error O(eps^2), so their ratio
            // falls tenfold with eps (down to rounding for a coefficient entering linearly).
            assert!(ratio[0] < 1e-2, "coefficient {v}: {ratio:?}");
            assert!(
                ratio[1] < (0.15 * ratio[0]).max(1e-9),
                "coefficient {v}: {ratio:?}"
            );
        }
        // The incremental update equals a fresh prediction.
        let mut d = vec![0.0; vars.len()];
        d[0] = 1e-3;
        let base = rm.predict(&d);
        let mut d2 = d.clone();
        d2[3] = -2e-3;
        let up = rm.update(&base, &[(3, -2e-3)]);
        let fresh = rm.predict(&d2);
        for (a, b) in up[0].iter().zip(&fresh[0]) {
            assert!((a - b).norm() < 1e-15);
        }
    }

    #[test]
    fn metrics_and_refinement() {
        let dp = dp();
        let whole = |kind| ResponseLimit {
            band_hz: (0.0, 500.0),
            kind,
            input: None,
            output: None,
        };
        let rm = ResponseModel::new(&dp, &req(vec![whole(ResponseKind::Ripple(100.0))]), &[])
            .unwrap()
            .unwrap();
        let l = &rm.limits[0];
        // Dense reference: the peak and the dip of |H| on 2e6 + 1 points.
        let io = dp.node_system().unwrap().io_system();
        let (mut mx, mut mn) = (0.0f64, f64::INFINITY);
        for k in 0..=2_000_000 {
            let w = PI * k as f64 / 2e6;
            let m = io_point(&io, 0, 0, w).unwrap().norm_sqr();
            mx = mx.max(m);
            mn = mn.min(m);
        }
        let want = 10.0 * (mx / mn).log10();
        assert!((l.float_db - want).abs() < 1e-6, "{} vs {want}", l.float_db);
        assert!((20.0 * l.reference_gain.log10() - 10.0 * mx.log10()).abs() < 1e-6);
        // Over the whole range the float filter is 0 dB below its own peak: any
        // attenuation limit there is the spec's error.
        match ResponseModel::new(&dp, &req(vec![whole(ResponseKind::Attenuation(1e-3))]), &[]) {
            Err(Error::Spec(d)) => {
                assert_eq!(d.field, "budget.response[0].attenuation_db");
                assert!(
                    d.message
                        .contains("the float filter itself has attenuation"),
                    "{d}"
                );
            }
            other => panic!("{other:?}"),
        }
    }
}
