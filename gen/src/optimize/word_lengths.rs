//! Word-length optimization: every coefficient width and every node (state, signal,
//! output) LSB, under the budget, minimizing a lexicographic hardware cost.
//!
//! 1. **Uniform baseline**: one word length `W` for every coefficient and every free node
//!    (MSBs from the L1 scaling), the smallest `W` that meets the budget; an open output
//!    format is then coarsened as far as the budget allows.
//! 2. **Greedy descent** (marginal analysis) from the baseline: each round evaluates every
//!    one-bit move (a coefficient or a node LSB), the moves to the DSP operand boundaries
//!    (18 / 25 bits on an 18x25 DSP) and dropping a coefficient to zero, with the inner-loop
//!    model of [`StructureGains`] (no simulation, no Lyapunov solve: float-structure noise
//!    gains, a first-order coefficient-sensitivity Gram matrix, and L1 gains with a
//!    first-order additive margin for coefficient changes); it accepts the feasible move with
//!    the largest cost decrease per unit of normalized error increase (poles checked on the
//!    accepted move).
//! 3. **Exact check**: [`analyze`] on the final quantization (quantized-coefficient L1
//!    scaling, H2 noise gains by Lyapunov, the exact difference system); when it misses the
//!    budget, the descent is redone with a tighter inner margin.
//!
//! **Margin.** The predicted RMS is held below `margin x output_error_rms` (0.8 by
//! default), room for the measurement to differ from the prediction. When no word length
//! meets that margin, the margin is not a reason to give up: the optimizer finds the
//! *floor* (the predicted RMS at the widest words: port rounding plus what the structure
//! adds, [`rms_floor`]) and designs halfway between the floor and `margin_limit`; only a
//! floor at or above `margin_limit` (the budget itself) is impossible, and the message
//! names the dominant term (e.g. the output rounding). The flow's verification then
//! tightens toward the floor when a measurement misses.
//!
//! Everything is serial with stable orderings: the same input gives a byte-identical
//! design.

// `Error` carries a `Diagnostic` by value (as in `spec`); boxing it is the lead's call.

use crate::analyze::wordlength::{
    analyze, l2_bound, l2_sigma, quantize_coefficient, quantized_datapath, target_name, word_for,
    Analysis, InputStats, QCoef, QSum, Requirements, RoundingError, StructureGains,
};
use crate::cost::{Cost, CostModel};
use crate::error::{Error, Result};
use crate::math::linalg;
use crate::math::lti::StateSpace;
use crate::optimize::lower::lower;
use crate::realize::float_datapath::FloatDatapath;
use crate::spec::OverflowPolicy;
use qforge_model::{Design, Format, Operand, Target};
use serde::Serialize;

/// Optimizer settings.
#[derive(Debug, Clone, PartialEq)]
pub struct Options {
    /// Predicted RMS must stay below `margin * output_error_rms` (default 0.8); lower it to
    /// tighten and retry when a measurement misses the budget.
    pub margin: f64,
    /// The loosest margin the optimizer may move to when `margin` cannot be met (default
    /// 1: the budget itself): it then designs halfway between the RMS floor and this.
    pub margin_limit: f64,
    /// Longest word for coefficients and nodes (default 64).
    pub max_word: u32,
    /// Run the greedy descent after the baseline (default true).
    pub greedy: bool,
}

impl Default for Options {
    fn default() -> Self {
        Options {
            margin: 0.8,
            margin_limit: 1.0,
            max_word: 64,
            greedy: true,
        }
    }
}

/// The uniform-word-length baseline.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Baseline {
    /// The word length of every coefficient and free node.
    pub word_length: u32,
    /// Its cost.
    pub cost: Cost,
    /// Its exact analysis.
    pub analysis: Analysis,
    /// The lowered baseline (to cost it under the architecture finally chosen).
    #[serde(skip)]
    pub design: Design,
}

/// The optimizer's result.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Solution {
    /// The quantized datapath.
    #[serde(skip)]
    pub design: Design,
    /// Its exact analysis.
    pub analysis: Analysis,
    /// Its cost.
    pub cost: Cost,
    /// The uniform baseline it started from.
    pub baseline: Baseline,
    /// Accepted greedy moves.
    pub moves: usize,
    /// Inner margin used in the end (`<= margin`).
    pub margin_used: f64,
    /// The margin the exact analysis was held to: `Options::margin`, or a looser one
    /// between the RMS floor and `Options::margin_limit` when that could not be met.
    pub margin: f64,
    /// The RMS floor (worst output's predicted RMS at the widest words over its budget),
    /// when it was computed (only when `Options::margin` could not be met).
    pub rms_floor: Option<f64>,
    /// `[[budget.response]]` limits on the final design: float, predicted and measured.
    pub response: Vec<crate::analyze::response::ResponseResult>,
}

/// What limits the RMS error at the widest words (see [`rms_floor`]).
#[derive(Debug, Clone, PartialEq)]
pub struct RmsFloor {
    /// The worst output's predicted RMS over its budget.
    pub ratio: f64,
    /// That output.
    pub output: String,
    /// Its predicted RMS.
    pub rms: f64,
    /// The uniform word length it was found at.
    pub word_length: u32,
    /// The largest of its parts: `(what, RMS)`, e.g. the output rounding.
    pub dominant: (String, f64),
    /// Whether the spec gives that output's format (else the optimizer chose it, at most
    /// 64 bits).
    pub format_given: bool,
}

impl RmsFloor {
    fn of(an: &Analysis, dp: &FloatDatapath, req: &Requirements, w: u32) -> Option<RmsFloor> {
        let budget = req.budget.output_error_rms;
        let (o, out) = an
            .outputs
            .iter()
            .enumerate()
            .max_by(|a, b| a.1.predicted_rms.total_cmp(&b.1.predicted_rms))?;
        let j = dp.sums.iter().position(|s| s.target == Target::Output(o))?;
        let node = &an.nodes[j];
        let own = (node.error.var * node.noise_gain[o].powi(2)).sqrt();
        let others = (out.roundoff_rms.powi(2) - own * own).max(0.0).sqrt();
        let parts = [
            (
                format!("rounding to the output format {}", node.format),
                own,
            ),
            (
                format!("roundoff of the internal nodes at {w}-bit words"),
                others,
            ),
            (
                format!("coefficient quantization at {w}-bit coefficients"),
                out.coefficient_rms,
            ),
            (
                "the mean error (bias)".to_string(),
                out.predicted_mean.abs(),
            ),
        ];
        let dominant = parts
            .iter()
            .max_by(|a, b| a.1.total_cmp(&b.1))
            .cloned()
            .expect("four parts");
        Some(RmsFloor {
            ratio: out.predicted_rms / budget,
            output: out.name.clone(),
            rms: out.predicted_rms,
            word_length: w,
            dominant,
            format_given: req.outputs.get(o).is_some_and(|x| x.format.is_some()),
        })
    }

    /// The one message of an impossible RMS budget: the floor and its dominant term.
    pub fn impossible(&self, budget: f64) -> Error {
        let help = match (
            self.dominant.0.starts_with("rounding to the output"),
            self.format_given,
        ) {
            (true, true) => "widen the output format (more fraction bits) or raise the budget",
            (true, false) => {
                "the output format is already the widest qforge builds (64 bits): raise the budget"
            }
            (false, _) => "raise the budget, or give the filter in a better-conditioned form",
        };
        Error::Impossible {
            constraint: format!("budget.output_error_rms = {budget:e}"),
            needed: format!(
                "output {}: {} alone gives an RMS error of {:.3e} of the {budget:.3e} budget, and the best any word length reaches is {:.3e} ({}-bit words); {help}",
                self.output, self.dominant.0, self.dominant.1, self.rms, self.word_length
            ),
        }
    }
}

/// The RMS error an output port's rounding alone gives (the widest datapath before it):
/// `q^2/12` for round-to-nearest, plus the `q/2` mean of floor rounding.
pub fn port_rounding_rms(f: Format, rounding: qforge_model::Rounding) -> f64 {
    let e = RoundingError::new(f.frac.saturating_add(60), f.frac, rounding);
    (e.var + e.mean * e.mean).sqrt()
}

struct Ctx<'a> {
    dp: &'a FloatDatapath,
    req: &'a Requirements,
    g: StructureGains,
    inputs: Vec<Format>,
    st: Vec<InputStats>,
    vars: Vec<(usize, usize)>,
    term_var: Vec<Vec<Option<usize>>>,
    fixed: Vec<Vec<Option<QCoef>>>,
    fixed_word: Vec<Option<u32>>,
    base_u: Vec<f64>,
    /// For each sum, the sum writing each term's operand (None for inputs).
    op_writer: Vec<Vec<Option<usize>>>,
    /// Per variable, its quantized coefficient at each word length 0..=64 (of its tie's
    /// leader for a tied variable): [`Ctx::var_coefficient`] without the rounding work.
    qtab: Vec<Vec<Option<QCoef>>>,
    /// Per node j, the nonzero L1 gains `(k, L1(e_k -> z_j))` of the noise sources.
    noise_l1: Vec<Vec<(usize, f64)>>,
    /// Per node j, `(variable c, L1(e_sum(c) -> z_j))` where that gain is nonzero.
    coef_l1: Vec<Vec<(usize, f64)>>,
    /// The sum writing each state, and each signal.
    state_writer: Vec<usize>,
    signal_writer: Vec<usize>,
    m: usize,
    /// Structural coefficient ties ([`crate::optimize::ties`]) and, per variable, its tie and member.
    ties: Vec<crate::optimize::ties::CoefficientTie>,
    tie_of: Vec<Option<(usize, usize)>>,
    /// The `[[budget.response]]` constraints, when the spec has any.
    resp: Option<crate::analyze::response::ResponseModel>,
    /// Exact analyses already made, by quantization ([`Ctx::analyze_memo`]): the baseline
    /// search, the output coarsening, the descent's final check and the flow's retries ask
    /// for the same points again, and an exact analysis of a filter with poles near z = 1
    /// costs seconds.
    memo: std::sync::Mutex<std::collections::HashMap<Vec<QSum>, Memo>>,
}

/// A memoized [`analyze`] result: the analysis, or the impossible-design error it gave.
#[derive(Clone)]
enum Memo {
    Ok(Box<Analysis>),
    Impossible { constraint: String, needed: String },
}

#[derive(Debug, Clone, PartialEq)]
struct Point {
    cw: Vec<u32>,
    nf: Vec<i32>,
}

struct QuadCache {
    delta: Vec<f64>,
    gd: Vec<Vec<Vec<f64>>>,
    quad: Vec<Vec<f64>>,
    /// Predicted responses of the `[[budget.response]]` limits at the cached point.
    resp: Vec<Vec<nalgebra::Complex<f64>>>,
}

#[derive(Debug, Clone)]
struct Ev {
    qs: Vec<QSum>,
    words: Vec<u32>,
    cost: Cost,
    metric: f64,
    fail: Option<(String, String)>,
    structural: bool,
    /// The inner model's predicted RMS per output.
    rms: Vec<f64>,
}

impl<'a> Ctx<'a> {
    fn new(dp: &'a FloatDatapath, req: &'a Requirements) -> Result<Ctx<'a>> {
        let mut vars = Vec::new();
        let mut term_var = Vec::new();
        let mut fixed = Vec::new();
        for (si, s) in dp.sums.iter().enumerate() {
            let mut tv = Vec::new();
            let mut fx = Vec::new();
            for (ti, t) in s.terms.iter().enumerate() {
                let exact = quantize_coefficient(t.coef, 53);
                match exact {
                    Some(q) if q.is_trivial() && q.value() == t.coef => {
                        tv.push(None);
                        fx.push(Some(q));
                    }
                    None if t.coef == 0.0 => {
                        tv.push(None);
                        fx.push(None);
                    }
                    _ => {
                        tv.push(Some(vars.len()));
                        fx.push(None);
                        vars.push((si, ti));
                    }
                }
            }
            term_var.push(tv);
            fixed.push(fx);
        }
        let g = StructureGains::new(dp, &vars)?;
        let (ties, tie_of) = tie_vars(dp, &term_var, vars.len());
        let resp = crate::analyze::response::ResponseModel::new(dp, req, &vars)?;
        let inputs: Vec<Format> = req.inputs.iter().map(|p| p.format).collect();
        if inputs.len() != dp.n_inputs || req.outputs.len() != dp.n_outputs {
            return Err(Error::Internal(format!(
                "datapath has {} inputs and {} outputs, the requirements {} and {}",
                dp.n_inputs,
                dp.n_outputs,
                inputs.len(),
                req.outputs.len()
            )));
        }
        let st: Vec<InputStats> = inputs.iter().map(|f| InputStats::of(*f)).collect();
        let m = dp.n_inputs;
        let base_u: Vec<f64> = (0..dp.sums.len())
            .map(|j| (0..m).map(|i| g.l1[(j, i)] * st[i].max_abs).sum())
            .collect();
        let fixed_word = dp
            .sums
            .iter()
            .map(|s| match s.target {
                Target::Output(i) => req.outputs[i].format.map(|f| f.word),
                _ => None,
            })
            .collect();
        let wr = |t: Target| dp.sums.iter().position(|s| s.target == t);
        let op_writer = dp
            .sums
            .iter()
            .map(|s| {
                s.terms
                    .iter()
                    .map(|t| match t.operand {
                        Operand::Input(_) => None,
                        Operand::State(i) => wr(Target::State(i)),
                        Operand::Signal(i) => wr(Target::Signal(i)),
                    })
                    .collect()
            })
            .collect();
        for (j, s) in dp.sums.iter().enumerate() {
            if let Target::Output(i) = s.target {
                if let (Some(f), OverflowPolicy::Never) =
                    (req.outputs[i].format, req.budget.overflow)
                {
                    let b: f64 = base_u[j];
                    if word_for(b, f.frac).is_none_or(|w| w > f.word) {
                        return Err(Error::Spec(Box::new(
                            crate::error::Diagnostic::new(
                                req.source_file.clone(),
                                format!("output[{i}].format"),
                                format!(
                                    "format {f} holds [{}, {}] but the worst-case output (overflow = never, L1 scaling) reaches ±{b:.6e}",
                                    f.min_value(),
                                    f.max_value()
                                ),
                            )
                            .with_help(format!(
                                "use at least {} bits at {} fraction bits, omit the format and let the optimizer choose it, or set budget.overflow = \"saturate\" to clamp the output port (internal nodes still never overflow)",
                                word_for(b * (1.0 + 1e-6), f.frac).map_or(">64".into(), |w| w.to_string()),
                                f.frac
                            )),
                        )));
                    }
                }
            }
        }
        let state_writer = (0..dp.n_states())
            .map(|i| crate::analyze::wordlength::writer(dp, Target::State(i)))
            .collect();
        let signal_writer = (0..dp.signal_names.len())
            .map(|i| crate::analyze::wordlength::writer(dp, Target::Signal(i)))
            .collect();
        let ns = dp.sums.len();
        let noise_l1 = (0..ns)
            .map(|j| {
                (0..ns)
                    .map(|k| (k, g.l1[(j, m + k)]))
                    .filter(|&(_, v)| v != 0.0)
                    .collect()
            })
            .collect();
        let coef_l1 = (0..ns)
            .map(|j| {
                vars.iter()
                    .enumerate()
                    .map(|(c, &(s, _))| (c, g.l1[(j, m + s)]))
                    .filter(|&(_, v)| v != 0.0)
                    .collect()
            })
            .collect();
        let mut ctx = Ctx {
            qtab: Vec::new(),
            noise_l1,
            coef_l1,
            state_writer,
            signal_writer,
            dp,
            req,
            g,
            inputs,
            st,
            vars,
            term_var,
            fixed,
            fixed_word,
            base_u,
            op_writer,
            m,
            ties,
            tie_of,
            resp,
            memo: std::sync::Mutex::new(std::collections::HashMap::new()),
        };
        ctx.qtab = (0..ctx.vars.len())
            .map(|v| {
                (0..=64u32)
                    .map(|w| {
                        // Every variable at word w: the leader's word is what counts.
                        let cw = vec![w; ctx.vars.len()];
                        ctx.var_coefficient_at(v, &cw)
                    })
                    .collect()
            })
            .collect();
        if req.budget.keep_unit_circle_zeros {
            // A property of the structure, not of the word lengths: checked at two of them.
            for w in [12, 20] {
                let p = Point {
                    cw: vec![w; ctx.vars.len()],
                    nf: vec![0; dp.sums.len()],
                };
                ctx.unit_circle_check(&ctx.qsums(&p), &format!("with {w}-bit coefficients"))?;
            }
        }
        Ok(ctx)
    }

    /// `budget.keep_unit_circle_zeros`: the quantized zeros stay on the unit circle.
    fn unit_circle_check(&self, qs: &[QSum], when: &str) -> Result<()> {
        if !self.req.budget.keep_unit_circle_zeros {
            return Ok(());
        }
        let f = self.dp.node_system().map_err(Error::Internal)?.io_system();
        let q = quantized_datapath(self.dp, qs)
            .node_system()
            .map_err(Error::Internal)?
            .io_system();
        match crate::optimize::ties::unit_circle(&f, &q) {
            Some(u) if !u.kept => Err(Error::Impossible {
                constraint: "budget.keep_unit_circle_zeros = true".into(),
                needed: format!(
                    "the {} structure does not keep the {} zeros on the unit circle: quantized {when} they move up to {:.2e} off it (structures whose coefficients carry the zeros, such as sos_cascade or the FIR forms, keep them through coefficient ties)",
                    self.dp.realization, u.float_count, u.quantized_max_distance
                ),
            }),
            _ => Ok(()),
        }
    }

    /// The quantized coefficient of variable `v` at coefficient word lengths `cw`: its own
    /// rounding, or, for a tied variable, its group's magnitude rounded at the group
    /// leader's word ([`crate::optimize::ties::member_coefficient`]).
    fn var_coefficient(&self, v: usize, cw: &[u32]) -> Option<QCoef> {
        let word = match self.tie_of[v] {
            Some((g, _)) => {
                let lead = &self.ties[g].members[0];
                cw[self.term_var[lead.sum][lead.term].expect("tie members are variables")]
            }
            None => cw[v],
        };
        match self.qtab.get(v).and_then(|t| t.get(word as usize)) {
            Some(q) => *q,
            None => self.var_coefficient_at(v, cw),
        }
    }

    /// [`Ctx::var_coefficient`] computed (the table `qtab` holds it for words up to 64).
    fn var_coefficient_at(&self, v: usize, cw: &[u32]) -> Option<QCoef> {
        match self.tie_of[v] {
            Some((g, k)) => {
                let tie = &self.ties[g];
                let lead = &tie.members[0];
                let lv = self.term_var[lead.sum][lead.term].expect("tie members are variables");
                quantize_coefficient(tie.magnitude, cw[lv])
                    .map(|q| crate::optimize::ties::member_coefficient(q, &tie.members[k]))
            }
            None => {
                let (s, t) = self.vars[v];
                quantize_coefficient(self.dp.sums[s].terms[t].coef, cw[v])
            }
        }
    }

    /// Whether the descent moves variable `v` itself (not a tie member following its leader).
    fn is_free(&self, v: usize) -> bool {
        self.tie_of[v].is_none_or(|(_, k)| k == 0)
    }

    /// The predicted responses of the response limits at coefficient errors `delta`,
    /// updated from a cached point when there is one.
    fn responses(
        &self,
        delta: &[f64],
        cache: Option<&QuadCache>,
    ) -> Vec<Vec<nalgebra::Complex<f64>>> {
        let Some(rm) = &self.resp else {
            return Vec::new();
        };
        match cache {
            Some(cc) if !cc.resp.is_empty() => {
                let ch: Vec<(usize, f64)> = (0..delta.len())
                    .filter(|&c| delta[c] != cc.delta[c])
                    .map(|c| (c, delta[c] - cc.delta[c]))
                    .collect();
                rm.update(&cc.resp, &ch)
            }
            _ => rm.predict(delta),
        }
    }

    fn given_frac(&self, j: usize) -> Option<i32> {
        match self.dp.sums[j].target {
            Target::Output(i) => self.req.outputs[i].format.map(|f| f.frac),
            _ => None,
        }
    }

    fn qsums(&self, p: &Point) -> Vec<QSum> {
        self.dp
            .sums
            .iter()
            .enumerate()
            .map(|(j, s)| QSum {
                coefs: (0..s.terms.len())
                    .map(|t| match self.term_var[j][t] {
                        Some(v) => self.var_coefficient(v, &p.cw),
                        None => self.fixed[j][t],
                    })
                    .collect(),
                frac: p.nf[j],
                fixed_word: self.fixed_word[j],
            })
            .collect()
    }

    /// [`crate::analyze::wordlength::acc_fracs`] with the operands' writers looked up once ([`Ctx::op_writer`]).
    fn acc_fracs(&self, q: &[QSum]) -> Vec<i32> {
        self.dp
            .sums
            .iter()
            .enumerate()
            .map(|(j, s)| {
                let mut best: Option<i32> = None;
                for (t, (term, c)) in s.terms.iter().zip(&q[j].coefs).enumerate() {
                    if let Some(c) = c {
                        let cf = if c.is_one() { 0 } else { c.frac };
                        let of = match (term.operand, self.op_writer[j][t]) {
                            (Operand::Input(i), _) => self.inputs[i].frac,
                            (_, Some(w)) => q[w].frac,
                            (_, None) => unreachable!("a validated datapath writes every operand"),
                        };
                        let f = cf + of;
                        best = Some(best.map_or(f, |b: i32| b.max(f)));
                    }
                }
                best.unwrap_or(q[j].frac)
            })
            .collect()
    }

    fn eval(&self, p: &Point, margin: f64) -> Ev {
        self.eval_with(p, margin, None)
    }

    /// The Gram quadratic forms `d^T G d` and `G d` at a point, for O(1) updates.
    fn cache(&self, p: &Point) -> QuadCache {
        let qs = self.qsums(p);
        let delta = self.deltas(&qs);
        let (po, m) = (self.g.output_sum.len(), self.m);
        let mut gd = vec![vec![vec![0.0; delta.len()]; m]; po];
        let mut quad = vec![vec![0.0; m]; po];
        for o in 0..po {
            for i in 0..m {
                let gm = &self.g.gram[o][i];
                for (a, g) in gd[o][i].iter_mut().enumerate() {
                    *g = (0..delta.len()).map(|b| gm[(a, b)] * delta[b]).sum();
                }
                quad[o][i] = gd[o][i].iter().zip(&delta).map(|(g, d)| g * d).sum();
            }
        }
        let resp = self.responses(&delta, None);
        QuadCache {
            delta,
            gd,
            quad,
            resp,
        }
    }

    fn deltas(&self, qs: &[QSum]) -> Vec<f64> {
        self.vars
            .iter()
            .map(|&(s, t)| {
                qs[s].coefs[t].map_or(0.0, |c| c.value()) - self.dp.sums[s].terms[t].coef
            })
            .collect()
    }

    fn eval_with(&self, p: &Point, margin: f64, cache: Option<&QuadCache>) -> Ev {
        let (m, ns) = (self.m, self.dp.sums.len());
        let po = self.g.output_sum.len();
        let rounding = self.req.target.rounding;
        let qs = self.qsums(p);
        let accf = self.acc_fracs(&qs);
        let errs: Vec<RoundingError> = (0..ns)
            .map(|j| RoundingError::new(accf[j], p.nf[j], rounding))
            .collect();
        let delta = self.deltas(&qs);
        let changed: Vec<usize> = match cache {
            Some(cc) => (0..delta.len())
                .filter(|&c| delta[c] != cc.delta[c])
                .collect(),
            None => Vec::new(),
        };
        // The inner sums skip the exact zeros of the L1 gains (a term `0 * x` adds nothing):
        // on a delay line most nodes see no noise source and no coefficient error.
        let bn: Vec<f64> = (0..ns)
            .map(|j| {
                self.base_u[j]
                    + self.noise_l1[j]
                        .iter()
                        .map(|&(k, g)| g * errs[k].max_abs)
                        .sum::<f64>()
            })
            .collect();
        let opb: Vec<f64> = self
            .vars
            .iter()
            .map(|&(s, t)| match self.op_writer[s][t] {
                Some(w) => bn[w],
                None => match self.dp.sums[s].terms[t].operand {
                    Operand::Input(i) => self.st[i].max_abs,
                    _ => 0.0,
                },
            })
            .collect();
        let coef_part = |row: usize| -> f64 {
            self.coef_l1[row]
                .iter()
                .map(|&(c, g)| g * delta[c].abs() * opb[c])
                .sum()
        };
        let mut fail: Option<(String, String)> = None;
        let mut structural = false;
        let mut words = vec![0u32; ns];
        let sigma = l2_sigma(&self.req.budget);
        let saturating_outputs = self.req.budget.overflow != OverflowPolicy::Never;
        for j in 0..ns {
            let mut b = (bn[j] + coef_part(j)) * (1.0 + 1e-6);
            // `saturate`: a given output format narrower than the worst case clamps.
            let mut sat = saturating_outputs && matches!(self.dp.sums[j].target, Target::Output(_));
            if let Some(sg) = sigma {
                let hu: Vec<f64> = (0..m).map(|i| self.g.h2_un[(j, i)]).collect();
                let du: Vec<f64> = (0..m).map(|i| self.g.dc_un[(j, i)]).collect();
                let l2 = l2_bound(&hu, &du, &self.st, errs[j].max_abs, sg) * 1.01;
                if l2 < b {
                    b = l2;
                    sat = true;
                }
            }
            let need = word_for(b, p.nf[j]);
            match self.fixed_word[j] {
                Some(w) => {
                    words[j] = w;
                    if !sat && need.is_none_or(|n| n > w) && fail.is_none() {
                        fail = Some((
                            format!("output format of {}", target_name(self.dp, self.req, j)),
                            format!("bound {b:e}"),
                        ));
                        structural = true;
                    }
                }
                None => match need {
                    Some(w) if w <= 64 => words[j] = w,
                    _ => {
                        words[j] = 64;
                        structural = true;
                        if fail.is_none() {
                            fail = Some((
                                format!("word length of {}", target_name(self.dp, self.req, j)),
                                format!(
                                    "bound {b:e} at {} fraction bits needs more than 64 bits",
                                    p.nf[j]
                                ),
                            ));
                        }
                    }
                },
            }
        }
        // Accumulator widths (exact interval, as Design::sum_interval).
        let opfmt = |op: Operand| -> Format {
            match op {
                Operand::Input(i) => self.inputs[i],
                Operand::State(i) => {
                    let w = self.state_writer[i];
                    Format::s(words[w], p.nf[w])
                }
                Operand::Signal(i) => {
                    let w = self.signal_writer[i];
                    Format::s(words[w], p.nf[w])
                }
            }
        };
        let mut cost = Cost {
            dsp_blocks: 0,
            multipliers: 0,
            adder_bits: 0,
            register_bits: 0,
            coefficient_bits: 0,
            state_bits: 0,
        };
        let mult = self.req.target.multiplier;
        let model = CostModel::of(self.req, self.dp);
        let (mut widest_c, mut widest_o) = (0u32, 0u32);
        for (j, s) in self.dp.sums.iter().enumerate() {
            let mut lo: i128 = 0;
            let mut hi: i128 = 0;
            let mut nterms = 0usize;
            let mut bad = false;
            for (t, c) in s.terms.iter().zip(&qs[j].coefs) {
                let Some(c) = c else { continue };
                nterms += 1;
                let of = opfmt(t.operand);
                let (raw, cf) = if c.is_one() {
                    (1i128, 0)
                } else {
                    (c.raw as i128, c.frac)
                };
                if !c.is_trivial() {
                    cost.dsp_blocks += Cost::blocks(c.word, of.word, mult);
                    cost.multipliers += 1;
                    cost.coefficient_bits += c.word as u64;
                }
                widest_c = widest_c.max(if c.is_one() { 2 } else { c.word });
                widest_o = widest_o.max(of.word);
                let sh = accf[j] - cf - of.frac;
                if !(0..120).contains(&sh) {
                    bad = true;
                    break;
                }
                let (p1, p2) = (raw * of.min_raw(), raw * of.max_raw());
                let r = (|| {
                    let mm = 1i128.checked_shl(sh as u32)?;
                    Some((p1.min(p2).checked_mul(mm)?, p1.max(p2).checked_mul(mm)?))
                })();
                match r.and_then(|(a, b)| Some((lo.checked_add(a)?, hi.checked_add(b)?))) {
                    Some((a, b)) => {
                        lo = a;
                        hi = b;
                    }
                    None => {
                        bad = true;
                        break;
                    }
                }
            }
            let s_drop = accf[j] - p.nf[j];
            if !bad && s_drop > 0 && rounding == qforge_model::Rounding::Nearest {
                if s_drop > 120 {
                    bad = true;
                } else {
                    hi = hi.saturating_add(1i128 << (s_drop - 1));
                }
            }
            let w = if bad {
                129
            } else {
                qforge_model::ir::signed_width(lo, hi)
            };
            if w > 128 {
                structural = true;
                if fail.is_none() {
                    fail = Some((
                        format!(
                            "accumulator of sum {j} ({}) in the {} realization",
                            target_name(self.dp, self.req, j),
                            self.dp.realization
                        ),
                        "more than 128 bits: the coefficients span too many octaves for this form; use a better-conditioned realization (modal or balanced)".into(),
                    ));
                }
            }
            cost.adder_bits += w as u64 * nterms.saturating_sub(1) as u64;
            match s.target {
                Target::State(_) => cost.state_bits += words[j] as u64,
                Target::Output(_) => cost.register_bits += words[j] as u64,
                Target::Signal(_) => {}
            }
        }
        cost.register_bits += cost.state_bits;
        if let CostModel::Folded { units } = model {
            cost.dsp_blocks = units as u64 * Cost::blocks(widest_c, widest_o, mult);
        }
        // Errors per output.
        let mut metric = 0.0;
        let mut rms = Vec::with_capacity(po);
        let b = &self.req.budget;
        for o in 0..po {
            let ro: f64 = (0..ns)
                .map(|k| errs[k].var * self.g.h2_eo[(o, k)].powi(2))
                .sum();
            let mut mean: f64 = (0..ns).map(|k| errs[k].mean * self.g.dc_eo[(o, k)]).sum();
            let mut co = 0.0;
            for i in 0..m {
                let gm = &self.g.gram[o][i];
                let qf = match cache {
                    // One coefficient changed from the cached point: O(1) update.
                    Some(cc) if changed.len() <= 1 => match changed.first() {
                        None => cc.quad[o][i],
                        Some(&c) => {
                            let d = delta[c] - cc.delta[c];
                            cc.quad[o][i] + 2.0 * d * cc.gd[o][i][c] + d * d * gm[(c, c)]
                        }
                    },
                    _ => {
                        let mut qf = 0.0;
                        for (a, da) in delta.iter().enumerate() {
                            if *da == 0.0 {
                                continue;
                            }
                            let mut r = 0.0;
                            for (bb, db) in delta.iter().enumerate() {
                                r += gm[(a, bb)] * db;
                            }
                            qf += da * r;
                        }
                        qf
                    }
                };
                co += qf.max(0.0) * self.st[i].var;
                let dcs: f64 = self.g.dc_sens[o][i]
                    .iter()
                    .zip(&delta)
                    .map(|(s, d)| s * d)
                    .sum();
                mean += dcs * self.st[i].mean;
            }
            let mse = ro + co + mean * mean;
            rms.push(mse.sqrt());
            let lim = margin * b.output_error_rms;
            metric += mse / (lim * lim);
            if mse.sqrt() > lim && fail.is_none() {
                fail = Some((
                    format!("budget.output_error_rms = {:e}", b.output_error_rms),
                    format!(
                        "output {}: predicted RMS {:.4e} (inner model, margin {margin})",
                        self.req.outputs[o].name,
                        mse.sqrt()
                    ),
                ));
            }
            if let Some(mx) = b.output_error_max {
                let so = self.g.output_sum[o];
                let bm = self.noise_l1[so]
                    .iter()
                    .map(|&(k, g)| g * errs[k].max_abs)
                    .sum::<f64>()
                    + coef_part(so);
                metric += bm / mx;
                if bm > mx && fail.is_none() {
                    fail = Some((
                        format!("budget.output_error_max = {mx:e}"),
                        format!(
                            "output {}: guaranteed bound {bm:.4e} (inner model)",
                            self.req.outputs[o].name
                        ),
                    ));
                }
            }
            if let Some(dx) = b.output_error_dc {
                // Steady state at a constant input (fixed point): |DC(e_k -> y)| max|e_k|
                // plus the DC gain error at the largest input.
                let bd = (0..ns)
                    .map(|k| self.g.dc_eo[(o, k)].abs() * errs[k].max_abs)
                    .sum::<f64>()
                    + (0..m)
                        .map(|i| {
                            let g: f64 = self.g.dc_sens[o][i]
                                .iter()
                                .zip(&delta)
                                .map(|(s, d)| s * d)
                                .sum();
                            g.abs() * self.st[i].max_abs
                        })
                        .sum::<f64>();
                metric += bd / dx;
                if bd > dx && fail.is_none() {
                    fail = Some((
                        format!("budget.output_error_dc = {dx:e}"),
                        format!(
                            "output {}: DC error bound {bd:.4e} (inner model)",
                            self.req.outputs[o].name
                        ),
                    ));
                }
            }
        }
        self.response_hook(&delta, margin, cache, &mut metric, &mut fail);
        Ev {
            qs,
            words,
            cost,
            metric,
            fail,
            structural,
            rms,
        }
    }

    /// The `[[budget.response]]` constraints in the inner model: the first-order predicted
    /// responses add their used slack to `metric` and the first miss to `fail`.
    fn response_hook(
        &self,
        delta: &[f64],
        margin: f64,
        cache: Option<&QuadCache>,
        metric: &mut f64,
        fail: &mut Option<(String, String)>,
    ) {
        let Some(rm) = &self.resp else { return };
        let (add, miss) = rm.inner(&self.responses(delta, cache), margin);
        *metric += add;
        if fail.is_none() {
            *fail = miss;
        }
    }

    fn radius(&self, qs: &[QSum]) -> f64 {
        let q = quantized_datapath(self.dp, qs);
        q.node_system()
            .ok()
            .and_then(|s| linalg::spectral_radius(&s.a).ok())
            .unwrap_or(f64::INFINITY)
    }

    fn pole_ok(&self, r: f64) -> bool {
        r < 1.0 && self.req.budget.pole_radius_max.is_none_or(|mx| r <= mx)
    }

    /// Fracs that make every free node `w` bits wide.
    fn uniform_point(&self, w: u32, margin: f64) -> Point {
        let ns = self.dp.sums.len();
        let mut p = Point {
            cw: vec![w; self.vars.len()],
            nf: (0..ns)
                .map(|j| {
                    self.given_frac(j).unwrap_or_else(|| {
                        let b = self.base_u[j].max(1e-300);
                        w as i32 - 1 - b.log2().ceil() as i32
                    })
                })
                .collect(),
        };
        for _ in 0..4 {
            let ev = self.eval(&p, margin);
            let mut changed = false;
            for j in 0..ns {
                if self.fixed_word[j].is_none() && ev.words[j] != w {
                    p.nf[j] += w as i32 - ev.words[j] as i32;
                    changed = true;
                }
            }
            if !changed {
                break;
            }
        }
        p
    }

    /// [`analyze`] of a quantization, computed once per quantization (the result is a pure
    /// function of `qs`; other errors than an impossible design are not kept).
    fn analyze_memo(&self, qs: &[QSum]) -> Result<Analysis> {
        let hit = self.memo.lock().expect("no panic").get(qs).cloned();
        let r = match hit {
            Some(Memo::Ok(a)) => return Ok(*a),
            Some(Memo::Impossible { constraint, needed }) => {
                return Err(Error::Impossible { constraint, needed })
            }
            None => analyze(self.dp, self.req, qs),
        };
        let keep = match &r {
            Ok(a) => Some(Memo::Ok(Box::new(a.clone()))),
            Err(Error::Impossible { constraint, needed }) => Some(Memo::Impossible {
                constraint: constraint.clone(),
                needed: needed.clone(),
            }),
            Err(_) => None,
        };
        if let Some(k) = keep {
            self.memo.lock().expect("no panic").insert(qs.to_vec(), k);
        }
        r
    }

    fn exact(&self, p: &Point, margin: f64) -> Result<(Analysis, Vec<QSum>)> {
        let qs = self.qsums(p);
        let an = self.analyze_memo(&qs)?;
        let b = &self.req.budget;
        for o in &an.outputs {
            if o.predicted_rms > margin * b.output_error_rms {
                return Err(Error::Impossible {
                    constraint: format!("budget.output_error_rms = {:e}", b.output_error_rms),
                    needed: format!(
                        "output {}: predicted RMS {:.4e} exceeds {margin} x budget",
                        o.name, o.predicted_rms
                    ),
                });
            }
            if let Some(mx) = b.output_error_max {
                if o.bound_max > mx {
                    return Err(Error::Impossible {
                        constraint: format!("budget.output_error_max = {mx:e}"),
                        needed: format!("output {}: guaranteed bound {:.4e}", o.name, o.bound_max),
                    });
                }
            }
            if let Some(dx) = b.output_error_dc {
                if o.dc_bound > dx {
                    return Err(Error::Impossible {
                        constraint: format!("budget.output_error_dc = {dx:e}"),
                        needed: format!("output {}: DC error bound {:.4e}", o.name, o.dc_bound),
                    });
                }
            }
        }
        if !self.pole_ok(an.quantized_max_radius) {
            return Err(Error::Impossible {
                constraint: format!(
                    "budget.pole_radius_max = {}",
                    b.pole_radius_max.map_or("1".into(), |v| v.to_string())
                ),
                needed: format!("quantized pole radius {}", an.quantized_max_radius),
            });
        }
        if let Some(rm) = &self.resp {
            rm.exact_check(&quantized_datapath(self.dp, &qs))?;
        }
        self.unit_circle_check(&qs, "in this design")?;
        Ok((an, qs))
    }

    fn baseline(&self, margin: f64, max_word: u32) -> Result<(u32, Point, Analysis, Vec<QSum>)> {
        let mut last: Option<(String, String)> = None;
        let mut last_struct: Option<(String, String)> = None;
        for w in 2..=max_word.min(64) {
            let mut p = self.uniform_point(w, margin);
            let ev = self.eval(&p, margin);
            if let Some(f) = ev.fail.clone() {
                if ev.structural {
                    last_struct = Some(f);
                } else {
                    last = Some(f);
                }
                continue;
            }
            let r = self.radius(&ev.qs);
            if !self.pole_ok(r) {
                last = Some((
                    format!(
                        "budget.pole_radius_max = {}",
                        self.req
                            .budget
                            .pole_radius_max
                            .map_or("1".into(), |v| v.to_string())
                    ),
                    format!(
                        "quantized pole radius {r} with {w}-bit coefficients (float {})",
                        self.g.float_radius
                    ),
                ));
                continue;
            }
            match self.exact(&p, margin) {
                Ok(_) => {
                    // An open output: coarsen its LSB while the budget holds. Each error
                    // grows with the output's LSB, so the steps that pass the inner model,
                    // then the exact analysis, are a prefix: the inner model finds its last
                    // step (cheap), the exact analysis is bisected below it (a few exact
                    // analyses instead of one per bit; the same step as one bit at a time).
                    for j in 0..self.dp.sums.len() {
                        if matches!(self.dp.sums[j].target, Target::Output(_))
                            && self.fixed_word[j].is_none()
                        {
                            let step = |k: i32| {
                                let mut t = p.clone();
                                t.nf[j] -= k;
                                t
                            };
                            let mut inner = 0;
                            while inner < 128 && self.eval(&step(inner + 1), margin).fail.is_none()
                            {
                                inner += 1;
                            }
                            let ok = |k: i32| self.exact(&step(k), margin).is_ok();
                            let k = if inner == 0 || ok(inner) {
                                inner
                            } else {
                                // ok(lo), !ok(hi)
                                let (mut lo, mut hi) = (0, inner);
                                while hi - lo > 1 {
                                    let mid = (lo + hi) / 2;
                                    if ok(mid) {
                                        lo = mid;
                                    } else {
                                        hi = mid;
                                    }
                                }
                                lo
                            };
                            let coarsest = step(k);
                            p = coarsest;
                        }
                    }
                    let (an, qs) = self.exact(&p, margin)?;
                    return Ok((w, p, an, qs));
                }
                Err(Error::Impossible { constraint, needed }) => last = Some((constraint, needed)),
                Err(e) => return Err(e),
            }
        }
        let (constraint, needed) = last.or(last_struct).unwrap_or_else(|| {
            (
                "budget".into(),
                "no word length up to 64 bits meets it".into(),
            )
        });
        Err(Error::Impossible {
            constraint,
            needed: format!(
                "{needed}; no uniform word length up to {} bits meets the budget",
                max_word
            ),
        })
    }

    /// The RMS floor: the smallest over uniform word lengths (structurally buildable, poles
    /// inside the limit) of the worst output's predicted RMS over its budget, from the
    /// inner model, then confirmed by the exact analysis at that word length. `None` when no
    /// word length can be built.
    fn rms_floor(&self, max_word: u32) -> Option<RmsFloor> {
        let b = self.req.budget.output_error_rms;
        let mut best: Option<(f64, u32, Point)> = None;
        for w in 2..=max_word.min(64) {
            // Margin 1: only the structural verdict and the predictions are used.
            let p = self.uniform_point(w, 1.0);
            let ev = self.eval(&p, 1.0);
            if ev.structural || !self.pole_ok(self.radius(&ev.qs)) {
                continue;
            }
            let r = ev.rms.iter().fold(0.0f64, |a, &x| a.max(x / b));
            if best.as_ref().is_none_or(|(br, _, _)| r < *br) {
                best = Some((r, w, p));
            }
        }
        let (_, w, p) = best?;
        let an = self.analyze_memo(&self.qsums(&p)).ok()?;
        RmsFloor::of(&an, self.dp, self.req, w)
    }

    /// The response limits on a lowered design: predicted from its coefficient errors by the
    /// inner model, measured on its exact response.
    fn response_results(&self, design: &Design) -> Vec<crate::analyze::response::ResponseResult> {
        let Some(rm) = &self.resp else {
            return Vec::new();
        };
        let qs = qsums_of(self.dp, self.req, design);
        let delta = self.deltas(&qs);
        rm.results(
            self.dp,
            &quantized_datapath(self.dp, &qs),
            &self.vars,
            &delta,
            self.req,
        )
    }

    fn greedy(&self, start: &Point, margin: f64) -> (Point, usize) {
        let mut cur = start.clone();
        let mut ev = self.eval(&cur, margin);
        let (pm, qm) = self.req.target.multiplier;
        let mut moves = 0;
        loop {
            let mut cands: Vec<(f64, usize, Point)> = Vec::new();
            let mut push = |p: Point| {
                let idx = cands.len();
                cands.push((0.0, idx, p));
            };
            for v in 0..self.vars.len() {
                if !self.is_free(v) {
                    continue;
                }
                let (s, t) = self.vars[v];
                let eff = ev.qs[s].coefs[t].map_or(0, |c| c.word);
                if eff == 0 {
                    continue;
                }
                let mut targets = vec![0u32];
                if eff > 2 {
                    targets.push(eff - 1);
                }
                for b in [pm, qm] {
                    if eff > b + 1 {
                        targets.push(b);
                    }
                }
                for w in targets {
                    let mut p = cur.clone();
                    p.cw[v] = w;
                    push(p);
                }
            }
            for j in 0..self.dp.sums.len() {
                if self.given_frac(j).is_some() {
                    continue;
                }
                let w = ev.words[j];
                let mut steps = vec![1i32];
                for b in [pm, qm] {
                    if w > b + 1 {
                        steps.push((w - b) as i32);
                    }
                }
                for d in steps {
                    let mut p = cur.clone();
                    p.nf[j] -= d;
                    push(p);
                }
            }
            let cur_scalar = ev.cost.scalar();
            let cache = self.cache(&cur);
            let mut scored: Vec<(f64, usize, Point, Ev)> = Vec::new();
            for (_, idx, p) in cands {
                let e = self.eval_with(&p, margin, Some(&cache));
                if e.fail.is_some() {
                    continue;
                }
                let dc = cur_scalar - e.cost.scalar();
                if dc <= 0.0 {
                    continue;
                }
                let de = (e.metric - ev.metric).max(1e-9);
                scored.push((dc / de, idx, p, e));
            }
            scored.sort_by(|a, b| b.0.total_cmp(&a.0).then(a.1.cmp(&b.1)));
            let mut accepted = false;
            for (_, _, p, e) in scored {
                let coef_changed = p.cw != cur.cw;
                if coef_changed && !self.pole_ok(self.radius(&e.qs)) {
                    continue;
                }
                cur = p;
                ev = e;
                moves += 1;
                accepted = true;
                break;
            }
            if !accepted {
                break;
            }
        }
        (cur, moves)
    }
}

/// The ties of `dp` restricted to its variable coefficients (`term_var`), and per variable
/// its `(tie, member)`. A tie left with fewer than two variable members is dropped.
fn tie_vars(
    dp: &FloatDatapath,
    term_var: &[Vec<Option<usize>>],
    nv: usize,
) -> (
    Vec<crate::optimize::ties::CoefficientTie>,
    Vec<Option<(usize, usize)>>,
) {
    let mut ties = Vec::new();
    let mut tie_of = vec![None; nv];
    for mut t in crate::optimize::ties::detect(dp) {
        t.members.retain(|m| term_var[m.sum][m.term].is_some());
        if t.members.len() < 2 {
            continue;
        }
        // Shifts relative to the (possibly new) first member.
        let s0 = t.members[0].shift;
        if s0 != 0 {
            t.magnitude *= 2f64.powi(s0);
            for m in &mut t.members {
                m.shift -= s0;
            }
        }
        for (k, m) in t.members.iter().enumerate() {
            if let Some(v) = term_var[m.sum][m.term] {
                tie_of[v] = Some((ties.len(), k));
            }
        }
        ties.push(t);
    }
    (ties, tie_of)
}

fn check_reference(dp: &FloatDatapath, reference: &StateSpace) -> Result<()> {
    // The same measure as the structure registry's check (summed impulse-response and DC
    // differences against the reference's scale), over a shorter window.
    let err = crate::realize::structures::equivalence_error(reference, dp, 64)
        .map_err(Error::Internal)?;
    if err > 1e-7 {
        return Err(Error::Internal(format!(
            "the {} datapath does not realize the reference filter (impulse response or DC gain differs by {err:.3e} of its scale)",
            dp.realization
        )));
    }
    Ok(())
}

/// Optimizes the word lengths of `dp` (which must realize `reference`; the analysis then
/// measures errors against the float datapath itself, in its own coordinates).
/// [`Optimizer`] keeps the structure's gains and analyses for more runs.
pub fn optimize(
    dp: &FloatDatapath,
    reference: &StateSpace,
    req: &Requirements,
    opts: &Options,
) -> Result<Solution> {
    Optimizer::new(dp, reference, req)?.run(opts)
}

/// A uniform baseline: word length, point, exact analysis and quantization.
type BaselineFound = (u32, Point, Analysis, Vec<QSum>);

/// Uniform baselines by `(margin bits, max_word)`: found, or the impossible error's
/// constraint and help.
type BaselineMemo =
    std::collections::HashMap<(u64, u32), std::result::Result<BaselineFound, (String, String)>>;

/// The word-length optimizer of one structure, reusable across runs with different
/// [`Options`] (the flow's uniform baseline, greedy descent and tighter retries): the
/// structure's gains are computed once, and every exact analysis and uniform baseline is
/// kept, so a later run repeats none of them. Every run gives what [`optimize`] gives.
pub struct Optimizer<'a> {
    ctx: Ctx<'a>,
    /// Uniform baselines by `(margin bits, max_word)`: found, or the impossible error.
    baselines: std::sync::Mutex<BaselineMemo>,
}

impl<'a> Optimizer<'a> {
    /// Checks that `dp` realizes `reference` and computes the structure's gains.
    pub fn new(
        dp: &'a FloatDatapath,
        reference: &StateSpace,
        req: &'a Requirements,
    ) -> Result<Optimizer<'a>> {
        check_reference(dp, reference)?;
        Ok(Optimizer {
            ctx: Ctx::new(dp, req)?,
            baselines: std::sync::Mutex::new(std::collections::HashMap::new()),
        })
    }

    fn baseline(&self, margin: f64, max_word: u32) -> Result<BaselineFound> {
        let key = (margin.to_bits(), max_word);
        if let Some(r) = self.baselines.lock().expect("no panic").get(&key).cloned() {
            return r.map_err(|(constraint, needed)| Error::Impossible { constraint, needed });
        }
        let r = self.ctx.baseline(margin, max_word);
        let keep = match &r {
            Ok(b) => Some(Ok(b.clone())),
            Err(Error::Impossible { constraint, needed }) => {
                Some(Err((constraint.clone(), needed.clone())))
            }
            Err(_) => None,
        };
        if let Some(k) = keep {
            self.baselines.lock().expect("no panic").insert(key, k);
        }
        r
    }

    /// One optimization run (see the module documentation).
    pub fn run(&self, opts: &Options) -> Result<Solution> {
        let ctx = &self.ctx;
        let (dp, req) = (ctx.dp, ctx.req);
        let mult = req.target.multiplier;
        let model = CostModel::of(req, dp);
        let (margin, rms_floor, (w, bp, ban, bqs)) = match self.baseline(opts.margin, opts.max_word)
        {
            Ok(b) => (opts.margin, None, b),
            Err(e @ Error::Impossible { .. }) => {
                // The margin must not make a feasible budget impossible: find the floor and
                // design between it and the limit.
                let Some(floor) = ctx.rms_floor(opts.max_word) else {
                    return Err(e);
                };
                if floor.ratio <= opts.margin {
                    return Err(e); // the RMS margin is not what binds
                }
                if floor.ratio >= opts.margin_limit {
                    return Err(if opts.margin_limit >= 1.0 {
                        floor.impossible(req.budget.output_error_rms)
                    } else {
                        Error::Impossible {
                        constraint: format!(
                            "budget.output_error_rms = {:e}",
                            req.budget.output_error_rms
                        ),
                        needed: format!(
                            "a margin tighter than {:.4} x budget: the predicted RMS cannot go below {:.4} x budget (output {})",
                            opts.margin_limit, floor.ratio, floor.output
                        ),
                    }
                    });
                }
                let m = 0.5 * (floor.ratio + opts.margin_limit);
                (m, Some(floor.ratio), self.baseline(m, opts.max_word)?)
            }
            Err(e) => return Err(e),
        };
        let bdesign = lower(
            dp,
            req,
            &bqs,
            &ban,
            &format!("uniform baseline: {w}-bit words"),
        )?;
        let baseline = Baseline {
            word_length: w,
            cost: Cost::of_design_model(&bdesign, mult, model),
            analysis: ban.clone(),
            design: bdesign.clone(),
        };
        let mut best = (bdesign, ban, 0usize, margin);
        if opts.greedy {
            let mut inner = margin;
            for _ in 0..6 {
                let (p, moves) = ctx.greedy(&bp, inner);
                if let Ok((an, qs)) = ctx.exact(&p, margin) {
                    let d = lower(
                    dp,
                    req,
                    &qs,
                    &an,
                    &format!(
                        "greedy descent from the {w}-bit baseline ({moves} moves, inner margin {inner:.3})"
                    ),
                )?;
                    if Cost::of_design_model(&d, mult, model).key() <= baseline.cost.key() {
                        best = (d, an, moves, inner);
                    }
                    break;
                }
                inner *= 0.85;
            }
        }
        let (design, analysis, moves, margin_used) = best;
        let response = ctx.response_results(&design);
        Ok(Solution {
            response,
            cost: Cost::of_design_model(&design, mult, model),
            design,
            analysis,
            baseline,
            moves,
            margin_used,
            margin,
            rms_floor,
        })
    }
}

/// The quantization ([`QSum`] per sum of `dp`) that `design` was lowered from: coefficient
/// words and node LSBs read back from the IR, so a caller can perturb one of them and
/// re-run [`analyze`] (the sensitivity view of `qforge explore`). `design` must have been
/// lowered from `dp` (same sums, terms in order; dropped terms are missing in the IR).
pub fn qsums_of(dp: &FloatDatapath, req: &Requirements, design: &Design) -> Vec<QSum> {
    dp.sums
        .iter()
        .zip(&design.sums)
        .map(|(fs, ds)| {
            let mut k = 0;
            let coefs = fs
                .terms
                .iter()
                .map(|ft| {
                    let t = ds.terms.get(k).filter(|t| t.operand == ft.operand)?;
                    k += 1;
                    Some(match t.coef {
                        Some(ci) => {
                            let c = &design.coefficients[ci];
                            QCoef {
                                raw: c.raw,
                                frac: c.format.frac,
                                word: c.format.word,
                            }
                        }
                        None => quantize_coefficient(1.0, 53).expect("1 is representable"),
                    })
                })
                .collect();
            let fixed_word = match fs.target {
                Target::Output(i) => req.outputs[i].format.map(|f| f.word),
                _ => None,
            };
            QSum {
                coefs,
                frac: design.target_format(fs.target).map_or(0, |f| f.frac),
                fixed_word,
            }
        })
        .collect()
}
