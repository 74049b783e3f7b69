//! `qforge explore`: the cost-against-error trade of a spec, over a sweep of RMS budgets.
//!
//! Each budget point is a copy of the spec with `budget.output_error_rms` replaced and
//! `budget.output_error_max` (when the spec has one) scaled by the same factor, so the
//! ratio of the guaranteed maximum to the RMS budget stays the spec's. At each point:
//!
//! - **optimized**: the whole [`flow::design`] (every realization, greedy descent,
//!   bit-true verification with retries);
//! - **uniform**: the cheapest uniform-word-length baseline over every realization (the
//!   first stage of the flow), lowered and measured.
//!
//! Both are measured bit-true with [`measure::measure`] on the same uniform full-range
//! noise (2^16 samples, the default seed). A point that cannot be met is a row with
//! status `infeasible` and the reason, never dropped. Multi-output designs report the
//! worst output (the budget holds per output).
//!
//! Points run in parallel (rayon) and are collected in point order, so the files do not
//! depend on the number of workers. A shard (`K/N`) runs the points `i` with `i % N == K`;
//! [`merge`] joins shard folders into the files of the unsharded run, byte for byte.

use crate::analyze::wordlength::{analyze, quantize_coefficient, Analysis, QSum, Requirements};
use crate::check::measure::{self, Stimulus};
use crate::cost::Cost;
use crate::error::{Error, Result};
use crate::flow;
use crate::optimize::lower::lower;
use crate::optimize::word_lengths::{self, qsums_of};
use crate::realize::float_datapath::FloatDatapath;
use crate::realize::structures;
use crate::reference::float_reference::FloatReference;
use crate::spec::Spec;
use qforge_model::{Design, Format, Target};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};

/// Default number of budget points.
pub const DEFAULT_POINTS: usize = 12;
/// The default sweep spans the spec's budget divided and multiplied by this factor.
pub const DEFAULT_SPAN: f64 = 16.0;

/// `n` log-spaced budgets from `rms / 16` to `rms * 16` (just `rms` when `n == 1`).
pub fn default_budgets(rms: f64, n: usize) -> Vec<f64> {
    match n {
        0 => Vec::new(),
        1 => vec![rms],
        _ => (0..n)
            .map(|i| {
                let t = -1.0 + 2.0 * i as f64 / (n - 1) as f64;
                rms * DEFAULT_SPAN.powf(t)
            })
            .collect(),
    }
}

/// A shard of a sweep: the points `i` with `i % count == index`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct Shard {
    /// `K`, from 0.
    pub index: usize,
    /// `N`, at least 1.
    pub count: usize,
}

/// The environment variables `--shard auto/N` reads the index from, in this order: a
/// Slurm job array (`SLURM_ARRAY_TASK_ID`, minus `SLURM_ARRAY_TASK_MIN` when set, so
/// `--array=1-N` works too), a Kubernetes Indexed Job (`JOB_COMPLETION_INDEX`), and
/// `QFORGE_SHARD_INDEX` for anything else (a GitHub Actions matrix has no index variable of
/// its own: the workflow sets `QFORGE_SHARD_INDEX: ${{ matrix.shard }}`).
pub const SHARD_INDEX_VARS: [&str; 3] = [
    "SLURM_ARRAY_TASK_ID",
    "JOB_COMPLETION_INDEX",
    "QFORGE_SHARD_INDEX",
];

impl Shard {
    /// Parses `K/N` (`0 <= K < N`), or `auto/N` with `K` from the scheduler's environment
    /// ([`SHARD_INDEX_VARS`]).
    pub fn parse(s: &str) -> Result<Shard> {
        Shard::parse_env(s, |k| std::env::var(k).ok())
    }

    /// As [`Shard::parse`], reading the environment through `env`.
    pub fn parse_env(s: &str, env: impl Fn(&str) -> Option<String>) -> Result<Shard> {
        let bad = || {
            Error::Usage(format!(
                "--shard {s}: expected K/N with 0 <= K < N (e.g. 0/3, 1/3, 2/3), or auto/N"
            ))
        };
        let (k, n) = s.split_once('/').ok_or_else(bad)?;
        let count: usize = n.trim().parse().map_err(|_| bad())?;
        let index: usize = if k.trim() == "auto" {
            Shard::index_from_env(s, count, &env)?
        } else {
            k.trim().parse().map_err(|_| bad())?
        };
        if count == 0 || index >= count {
            return Err(bad());
        }
        Ok(Shard { index, count })
    }

    /// The shard index of `auto/N` from the first of [`SHARD_INDEX_VARS`] that is set.
    fn index_from_env(
        s: &str,
        count: usize,
        env: &dyn Fn(&str) -> Option<String>,
    ) -> Result<usize> {
        let Some((var, text)) = SHARD_INDEX_VARS
            .iter()
            .find_map(|v| env(v).map(|t| (*v, t)))
        else {
            return Err(Error::Usage(format!(
                "--shard {s}: none of {} is set; run it as an array job (Slurm --array, a Kubernetes Indexed Job) or set QFORGE_SHARD_INDEX, or give the index (--shard K/N)",
                SHARD_INDEX_VARS.join(", ")
            )));
        };
        let num = |name: &str, t: &str| {
            t.trim().parse::<usize>().map_err(|_| {
                Error::Usage(format!(
                    "--shard {s}: {name}={t:?} is not a shard index (a whole number from 0)"
                ))
            })
        };
        let mut index = num(var, &text)?;
        if var == "SLURM_ARRAY_TASK_ID" {
            if let Some(min) = env("SLURM_ARRAY_TASK_MIN") {
                let min = num("SLURM_ARRAY_TASK_MIN", &min)?;
                index = index.checked_sub(min).ok_or_else(|| {
                    Error::Usage(format!(
                        "--shard {s}: SLURM_ARRAY_TASK_ID {index} is below SLURM_ARRAY_TASK_MIN {min}"
                    ))
                })?;
            }
            if let Some(c) = env("SLURM_ARRAY_TASK_COUNT") {
                if num("SLURM_ARRAY_TASK_COUNT", &c)? != count {
                    return Err(Error::Usage(format!(
                        "--shard {s}: the Slurm array has {c} tasks but the sweep is cut into {count} shards; use --array=0-{} or --shard auto/{c}",
                        count.saturating_sub(1)
                    )));
                }
            }
        }
        if index >= count {
            return Err(Error::Usage(format!(
                "--shard {s}: {var} = {index} is not below N = {count}; give as many array tasks as shards (indices 0..{})",
                count.saturating_sub(1)
            )));
        }
        Ok(index)
    }

    /// Whether point `i` belongs to this shard.
    pub fn contains(&self, i: usize) -> bool {
        i % self.count == self.index
    }
}

/// One row of `pareto.csv`: one design (optimized or uniform) at one budget point.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ParetoRow {
    /// Index of the budget point in the whole sweep.
    pub point: usize,
    /// The RMS budget of this point.
    pub budget_rms: f64,
    /// `optimized` or `uniform`.
    pub kind: String,
    /// `ok` (measured within the budget), `over_budget` (designed, but bit-true
    /// verification misses the budget) or `infeasible` (no design).
    pub status: String,
    /// The chosen realization (empty when infeasible).
    pub realization: String,
    /// The uniform word length (uniform rows).
    pub word_length: Option<u32>,
    /// DSP blocks.
    pub dsp_blocks: Option<u64>,
    /// Non-trivial multipliers.
    pub multipliers: Option<u64>,
    /// Sum of non-trivial coefficient words.
    pub coefficient_bits: Option<u64>,
    /// Sum of state words.
    pub state_bits: Option<u64>,
    /// Adder bits plus register bits (the second component of the cost key).
    pub adder_register_bits: Option<u64>,
    /// Predicted RMS error (worst output).
    pub predicted_rms: Option<f64>,
    /// Measured bit-true RMS error on uniform noise (worst output).
    pub measured_rms: Option<f64>,
    /// Measured maximum error on the same noise (worst output).
    pub measured_max: Option<f64>,
    /// Why the point has no design, or what the verification found (empty when `ok`).
    pub infeasible: String,
}

impl ParetoRow {
    /// The lexicographic cost key of [`Cost::key`], when there is a design.
    pub fn cost_key(&self) -> Option<(u64, u64, u64)> {
        Some((
            self.dsp_blocks?,
            self.adder_register_bits?,
            self.coefficient_bits?,
        ))
    }

    fn empty(point: usize, budget_rms: f64, kind: &str, why: String) -> ParetoRow {
        ParetoRow {
            point,
            budget_rms,
            kind: kind.into(),
            status: "infeasible".into(),
            realization: String::new(),
            word_length: None,
            dsp_blocks: None,
            multipliers: None,
            coefficient_bits: None,
            state_bits: None,
            adder_register_bits: None,
            predicted_rms: None,
            measured_rms: None,
            measured_max: None,
            infeasible: why,
        }
    }
}

/// One row of `sensitivity.csv`: what one bit of one coefficient or node is worth in the
/// optimized design of a point.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SensitivityRow {
    /// Index of the budget point.
    pub point: usize,
    /// Its RMS budget.
    pub budget_rms: f64,
    /// `coefficient`, `state`, `signal` or `output`.
    pub item: String,
    /// Coefficient or register name.
    pub name: String,
    /// Its current format.
    pub format: String,
    /// Predicted RMS of the design as it is (worst output).
    pub predicted_rms: f64,
    /// Predicted RMS when this item loses one LSB (a coefficient one word bit); empty when
    /// that design is not analyzable (e.g. unstable), see `note`.
    pub minus_one_lsb_rms: Option<f64>,
    /// `minus_one_lsb_rms / predicted_rms` in dB: how much that bit matters.
    pub error_increase_db: Option<f64>,
    /// DSP blocks added by one more bit.
    pub plus_one_bit_dsp: Option<i64>,
    /// Adder and register bits added by one more bit.
    pub plus_one_bit_adder_register_bits: Option<i64>,
    /// Coefficient bits added by one more bit.
    pub plus_one_bit_coefficient_bits: Option<i64>,
    /// Why a value is missing (empty otherwise).
    pub note: String,
}

/// Everything a sweep (or a shard of it) produced.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Sweep {
    /// The spec's name.
    pub name: String,
    /// The spec file.
    pub spec_file: String,
    /// The spec's own RMS budget.
    pub spec_budget_rms: f64,
    /// Every budget of the whole sweep (all shards), in point order.
    pub budgets: Vec<f64>,
    /// The shard this folder holds (`None`: every point).
    pub shard: Option<Shard>,
    /// Two rows per point of the shard (optimized, then uniform), in point order.
    #[serde(skip)]
    pub rows: Vec<ParetoRow>,
    /// The sensitivity rows of the optimized designs, in point order.
    #[serde(skip)]
    pub sensitivity: Vec<SensitivityRow>,
}

/// The spec of one budget point: `output_error_rms` replaced, every other error limit
/// (`output_error_max`, `output_error_dc`, the per-stimulus RMS) scaled by the same factor
/// ([`crate::spec::Budget::scaled`]).
pub fn point_spec(spec: &Spec, budget_rms: f64) -> Spec {
    let mut s = spec.clone();
    let k = budget_rms / spec.budget.output_error_rms;
    s.budget = spec.budget.scaled(k);
    s.budget.output_error_rms = budget_rms;
    s
}

fn noise(design: &Design) -> Stimulus {
    let f: Vec<Format> = design.inputs.iter().map(|p| p.format).collect();
    Stimulus::new(
        "noise",
        f.len(),
        measure::uniform_noise(&f, measure::DEFAULT_NOISE_SAMPLES, measure::DEFAULT_SEED),
    )
}

fn worst(v: impl Iterator<Item = f64>) -> f64 {
    v.fold(0.0, f64::max)
}

/// The whole message on one line (a CSV cell).
fn first_line(e: &Error) -> String {
    e.to_string()
        .lines()
        .map(str::trim)
        .filter(|l| !l.is_empty())
        .collect::<Vec<_>>()
        .join("; ")
}

/// Fills the cost and the bit-true measurement of `design` into a row.
fn measured_row(
    point: usize,
    budget: &crate::spec::Budget,
    kind: &str,
    design: &Design,
    cost: &Cost,
    analysis: &Analysis,
    reference: &FloatReference,
) -> ParetoRow {
    let mut r = ParetoRow::empty(point, budget.output_error_rms, kind, String::new());
    r.realization = design.realization.clone();
    r.dsp_blocks = Some(cost.dsp_blocks);
    r.multipliers = Some(cost.multipliers);
    r.coefficient_bits = Some(cost.coefficient_bits);
    r.state_bits = Some(cost.state_bits);
    r.adder_register_bits = Some(cost.adder_bits + cost.register_bits);
    r.predicted_rms = Some(worst(analysis.outputs.iter().map(|o| o.predicted_rms)));
    match measure::measure(design, &reference.ss, &noise(design)) {
        Ok(m) => {
            let rms = worst(m.outputs.iter().map(|o| o.rms));
            let max = worst(m.outputs.iter().map(|o| o.max_abs));
            r.measured_rms = Some(rms);
            r.measured_max = Some(max);
            r.status = if rms <= budget.output_error_rms {
                "ok".into()
            } else {
                r.infeasible = format!(
                    "measured RMS {rms:.4e} above the budget {:.4e}",
                    budget.output_error_rms
                );
                "over_budget".into()
            };
        }
        Err(e) => {
            r.status = "over_budget".into();
            r.infeasible = format!("bit-true measurement failed: {}", first_line(&e));
        }
    }
    r
}

/// The cheapest uniform baseline over the structures `idx` (registry indices) of `cands`:
/// the flow's stage 1 ([`flow::uniform_baseline`]) on each.
fn cheapest_uniform(
    cands: &[structures::Candidate],
    idx: &[usize],
    reference: &FloatReference,
    req: &Requirements,
) -> std::result::Result<(FloatDatapath, word_lengths::Solution), String> {
    let mut best: Option<(FloatDatapath, word_lengths::Solution)> = None;
    let mut why = Vec::new();
    for &i in idx {
        let (Ok(dp), Some(sol)) = (
            &cands[i].datapath,
            flow::uniform_baseline(&cands[i], reference, req),
        ) else {
            continue;
        };
        match sol {
            Ok(sol) => {
                if best
                    .as_ref()
                    .is_none_or(|(_, b)| sol.cost.key() < b.cost.key())
                {
                    best = Some((dp.clone(), sol));
                }
            }
            Err(e) => why.push(format!("{}: {}", cands[i].structure, first_line(&e))),
        }
    }
    best.ok_or_else(|| {
        if why.is_empty() {
            "no realization could be built".into()
        } else {
            why.join("; ")
        }
    })
}

/// The optimized and the uniform row of one budget point, and the optimized design's
/// sensitivity rows.
pub fn run_point(
    spec: &Spec,
    reference: &FloatReference,
    point: usize,
    budget_rms: f64,
) -> (Vec<ParetoRow>, Vec<SensitivityRow>) {
    let s = point_spec(spec, budget_rms);
    let req = Requirements::from(&s);
    let cands = structures::candidates_for(reference, Some(&s.filter.kind));
    let mut sens = Vec::new();
    let outcome = flow::design(&s, reference, &mut |_, _, _| {});
    let (opt, uniform_from) = match &outcome {
        Ok(o) => {
            let mut r = measured_row(
                point,
                &s.budget,
                "optimized",
                &o.solution.design,
                &o.solution.cost,
                &o.solution.analysis,
                reference,
            );
            if !o.violations.is_empty() {
                r.status = "over_budget".into();
                r.infeasible = o.violations.join("; ");
            }
            sens = sensitivity(point, &o.datapath, &req, &o.solution.design);
            // The structures whose uniform baseline met the budget: the cheapest of them
            // is recomputed (the outcome keeps its cost, not its design).
            let mut feas: Vec<(usize, (u64, u64, u64))> = o
                .candidates
                .iter()
                .enumerate()
                .filter_map(|(i, c)| c.uniform_cost.map(|u| (i, u.key())))
                .collect();
            feas.sort_by_key(|(i, k)| (*k, *i));
            (r, feas.first().map(|(i, _)| vec![*i]))
        }
        Err(e) => (
            ParetoRow::empty(point, budget_rms, "optimized", first_line(e)),
            None,
        ),
    };
    let idx = uniform_from.unwrap_or_else(|| (0..cands.len()).collect());
    let uni = match cheapest_uniform(&cands, &idx, reference, &req) {
        Ok((_, sol)) => {
            let mut r = measured_row(
                point,
                &s.budget,
                "uniform",
                &sol.design,
                &sol.baseline.cost,
                &sol.baseline.analysis,
                reference,
            );
            r.word_length = Some(sol.baseline.word_length);
            r
        }
        Err(why) => ParetoRow::empty(point, budget_rms, "uniform", why),
    };
    for r in &mut sens {
        r.budget_rms = budget_rms;
    }
    (vec![opt, uni], sens)
}

fn key_delta(a: &Cost, b: &Cost) -> (i64, i64, i64) {
    let (x, y) = (a.key(), b.key());
    (
        x.0 as i64 - y.0 as i64,
        x.1 as i64 - y.1 as i64,
        x.2 as i64 - y.2 as i64,
    )
}

/// The "which bits matter" table of a design lowered from `dp`: for every non-trivial
/// coefficient and every node whose LSB is free, the predicted RMS with one LSB less and
/// the cost of one bit more (each by an exact [`analyze`] of the perturbed quantization).
pub fn sensitivity(
    point: usize,
    dp: &FloatDatapath,
    req: &Requirements,
    design: &Design,
) -> Vec<SensitivityRow> {
    let qs = qsums_of(dp, req, design);
    let Ok(base) = analyze(dp, req, &qs) else {
        return Vec::new();
    };
    let mult = req.target.multiplier;
    let base_cost = Cost::of_design(design, mult);
    let rms_of = |a: &Analysis| worst(a.outputs.iter().map(|o| o.predicted_rms));
    let base_rms = rms_of(&base);
    let eval = |q: &[QSum]| -> std::result::Result<(f64, Cost), String> {
        let an = analyze(dp, req, q).map_err(|e| first_line(&e))?;
        let d = lower(dp, req, q, &an, "").map_err(|e| first_line(&e))?;
        Ok((rms_of(&an), Cost::of_design(&d, mult)))
    };
    let row = |item: &str,
               name: String,
               format: String,
               minus: Option<Vec<QSum>>,
               plus: Option<Vec<QSum>>| {
        let mut r = SensitivityRow {
            point,
            budget_rms: req.budget.output_error_rms,
            item: item.into(),
            name,
            format,
            predicted_rms: base_rms,
            minus_one_lsb_rms: None,
            error_increase_db: None,
            plus_one_bit_dsp: None,
            plus_one_bit_adder_register_bits: None,
            plus_one_bit_coefficient_bits: None,
            note: String::new(),
        };
        let mut notes = Vec::new();
        match minus.map(|q| eval(&q)) {
            Some(Ok((rms, _))) => {
                r.minus_one_lsb_rms = Some(rms);
                r.error_increase_db = Some(20.0 * (rms / base_rms).log10());
            }
            Some(Err(e)) => notes.push(format!("one LSB less: {e}")),
            None => notes.push("one LSB less: not applicable".into()),
        }
        match plus.map(|q| eval(&q)) {
            Some(Ok((_, c))) => {
                let d = key_delta(&c, &base_cost);
                r.plus_one_bit_dsp = Some(d.0);
                r.plus_one_bit_adder_register_bits = Some(d.1);
                r.plus_one_bit_coefficient_bits = Some(d.2);
            }
            Some(Err(e)) => notes.push(format!("one bit more: {e}")),
            None => notes.push("one bit more: not applicable".into()),
        }
        r.note = notes.join("; ");
        r
    };
    let mut rows = Vec::new();
    let mut ci = 0;
    for (j, s) in dp.sums.iter().enumerate() {
        for (ti, t) in s.terms.iter().enumerate() {
            let Some(c) = qs[j].coefs[ti] else { continue };
            if c.is_one() {
                continue;
            }
            let name = design.coefficients[ci].name.clone();
            ci += 1;
            if c.is_trivial() {
                continue;
            }
            let with = |q1: Option<_>| {
                let mut q = qs.clone();
                q[j].coefs[ti] = q1;
                q
            };
            let minus = (c.word > 2).then(|| with(quantize_coefficient(t.coef, c.word - 1)));
            // One more bit: the next word whose rounding differs (a word can round to the
            // same value, its last bit zero).
            let plus = (c.word + 1..=64)
                .map(|w| quantize_coefficient(t.coef, w))
                .find(|q1| *q1 != Some(c))
                .map(with);
            rows.push(row(
                "coefficient",
                name,
                c.format().to_string(),
                minus,
                plus,
            ));
        }
    }
    for (j, s) in dp.sums.iter().enumerate() {
        let (item, name) = match s.target {
            Target::State(i) => ("state", dp.state_names[i].clone()),
            Target::Signal(i) => ("signal", dp.signal_names[i].clone()),
            Target::Output(i) => ("output", req.outputs[i].name.clone()),
        };
        let fmt = design
            .target_format(s.target)
            .map_or(String::new(), |f| f.to_string());
        if qs[j].fixed_word.is_some() {
            let mut r = row(item, name, fmt, None, None);
            r.note = "format given by the spec".into();
            rows.push(r);
            continue;
        }
        let with = |d: i32| {
            let mut q = qs.clone();
            q[j].frac += d;
            q
        };
        rows.push(row(item, name, fmt, Some(with(-1)), Some(with(1))));
    }
    rows
}

/// Runs the points of `budgets` that belong to `shard` on `jobs` worker threads (0: one
/// per core); `done(finished, total)` is called as points finish (from worker threads).
pub fn explore(
    spec: &Spec,
    reference: &FloatReference,
    budgets: &[f64],
    shard: Option<Shard>,
    jobs: usize,
    done: &(dyn Fn(usize, usize) + Sync),
) -> Result<Sweep> {
    if let Some(b) = budgets.iter().find(|b| !(b.is_finite() && **b > 0.0)) {
        return Err(Error::Usage(format!(
            "--budgets: {b} is not a positive RMS error"
        )));
    }
    let points: Vec<usize> = (0..budgets.len())
        .filter(|i| shard.is_none_or(|s| s.contains(*i)))
        .collect();
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(jobs)
        .build()
        .map_err(|e| Error::Usage(format!("--jobs {jobs}: {e}")))?;
    let finished = AtomicUsize::new(0);
    let total = points.len();
    done(0, total);
    let results: Vec<(Vec<ParetoRow>, Vec<SensitivityRow>)> = pool.install(|| {
        points
            .par_iter()
            .map(|&i| {
                let r = run_point(spec, reference, i, budgets[i]);
                done(finished.fetch_add(1, Ordering::SeqCst) + 1, total);
                r
            })
            .collect()
    });
    let mut rows = Vec::new();
    let mut sensitivity = Vec::new();
    for (r, s) in results {
        rows.extend(r);
        sensitivity.extend(s);
    }
    Ok(Sweep {
        name: spec.name.clone(),
        spec_file: spec.source.file.display().to_string(),
        spec_budget_rms: spec.budget.output_error_rms,
        budgets: budgets.to_vec(),
        shard,
        rows,
        sensitivity,
    })
}

fn csv_bytes<T: Serialize>(rows: &[T], header: &[&str]) -> Result<Vec<u8>> {
    // Serializing a struct writes the header before the first row; an empty table still
    // gets its header.
    let mut w = csv::WriterBuilder::new().from_writer(Vec::new());
    if rows.is_empty() {
        w.write_record(header)
            .map_err(|e| Error::Internal(format!("csv: {e}")))?;
    }
    for r in rows {
        w.serialize(r)
            .map_err(|e| Error::Internal(format!("csv: {e}")))?;
    }
    w.into_inner()
        .map_err(|e| Error::Internal(format!("csv: {e}")))
}

/// Header of `pareto.csv` (used when a shard has no row).
pub const PARETO_HEADER: &[&str] = &[
    "point",
    "budget_rms",
    "kind",
    "status",
    "realization",
    "word_length",
    "dsp_blocks",
    "multipliers",
    "coefficient_bits",
    "state_bits",
    "adder_register_bits",
    "predicted_rms",
    "measured_rms",
    "measured_max",
    "infeasible",
];

/// Header of `sensitivity.csv`.
pub const SENSITIVITY_HEADER: &[&str] = &[
    "point",
    "budget_rms",
    "item",
    "name",
    "format",
    "predicted_rms",
    "minus_one_lsb_rms",
    "error_increase_db",
    "plus_one_bit_dsp",
    "plus_one_bit_adder_register_bits",
    "plus_one_bit_coefficient_bits",
    "note",
];

/// Writes `dir/pareto.csv`, `dir/sensitivity.csv`, `dir/pareto.svg` and `dir/sweep.json`
/// (what `--merge` needs to check the shards belong together).
pub fn write_dir(dir: &Path, sweep: &Sweep) -> Result<()> {
    // Staged and swapped in whole: an interrupted run never leaves half a sweep.
    crate::util::outdir::write_folder(dir, "sweep.json", |tmp| fill_dir(tmp, sweep))
}

fn fill_dir(dir: &Path, sweep: &Sweep) -> Result<()> {
    let w = |name: &str, bytes: &[u8]| crate::util::csvio::write_atomic(&dir.join(name), bytes);
    w("pareto.csv", &csv_bytes(&sweep.rows, PARETO_HEADER)?)?;
    w(
        "sensitivity.csv",
        &csv_bytes(&sweep.sensitivity, SENSITIVITY_HEADER)?,
    )?;
    w("pareto.svg", pareto(sweep).as_bytes())?;
    let mut j = serde_json::to_string_pretty(sweep)
        .map_err(|e| Error::Internal(format!("sweep.json: {e}")))?;
    j.push('\n');
    w("sweep.json", j.as_bytes())
}

/// Reads a folder written by [`write_dir`].
pub fn read_dir(dir: &Path) -> Result<Sweep> {
    let p = dir.join("sweep.json");
    let text = std::fs::read_to_string(&p).map_err(|e| Error::io(&p, e))?;
    let mut s: Sweep = serde_json::from_str(&text).map_err(|e| {
        Error::Usage(format!(
            "{}: not a `qforge explore` folder: {e}",
            p.display()
        ))
    })?;
    s.rows = crate::util::csvio::read_records(&dir.join("pareto.csv"))?;
    s.sensitivity = crate::util::csvio::read_records(&dir.join("sensitivity.csv"))?;
    Ok(s)
}

/// Joins shard folders of one sweep into the unsharded sweep (same rows, same order).
/// Errors name the folder: different specs or budgets, a point missing or given twice.
pub fn merge(dirs: &[PathBuf]) -> Result<Sweep> {
    let mut parts = Vec::new();
    for d in dirs {
        parts.push((d, read_dir(d)?));
    }
    let Some((d0, first)) = parts.first() else {
        return Err(Error::Usage("--merge: give the shard folders".into()));
    };
    let mut owner: Vec<Option<&PathBuf>> = vec![None; first.budgets.len()];
    for (d, p) in &parts {
        if p.name != first.name || p.budgets != first.budgets {
            return Err(Error::Usage(format!(
                "--merge: {} is a sweep of `{}` over {} budgets, {} of `{}` over {}: not shards of one sweep",
                d.display(),
                p.name,
                p.budgets.len(),
                d0.display(),
                first.name,
                first.budgets.len()
            )));
        }
        for r in &p.rows {
            let slot = owner.get_mut(r.point).ok_or_else(|| {
                Error::Usage(format!(
                    "--merge: {}: point {} out of range",
                    d.display(),
                    r.point
                ))
            })?;
            match slot {
                Some(o) if *o != *d => {
                    return Err(Error::Usage(format!(
                        "--merge: point {} is in both {} and {}",
                        r.point,
                        o.display(),
                        d.display()
                    )))
                }
                _ => *slot = Some(d),
            }
        }
    }
    if let Some(i) = owner.iter().position(Option::is_none) {
        return Err(Error::Usage(format!(
            "--merge: point {i} (budget {:e}) is in none of the folders: a shard is missing",
            first.budgets[i]
        )));
    }
    let mut rows: Vec<ParetoRow> = parts.iter().flat_map(|(_, p)| p.rows.clone()).collect();
    let mut sens: Vec<SensitivityRow> = parts
        .iter()
        .flat_map(|(_, p)| p.sensitivity.clone())
        .collect();
    // Stable sorts: within a point the rows keep their order.
    rows.sort_by_key(|r| r.point);
    sens.sort_by_key(|r| r.point);
    Ok(Sweep {
        shard: None,
        rows,
        sensitivity: sens,
        ..first.clone()
    })
}

/// One line of a batch summary.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SummaryRow {
    /// Spec name.
    pub spec: String,
    /// Budget points.
    pub points: usize,
    /// Points whose optimized design met its budget bit-true.
    pub optimized_ok: usize,
    /// Points whose uniform baseline met its budget bit-true.
    pub uniform_ok: usize,
    /// The budget point nearest the spec's own budget.
    pub budget_rms: f64,
    /// DSP blocks of the optimized design there.
    pub dsp_optimized: Option<u64>,
    /// DSP blocks of the uniform baseline there.
    pub dsp_uniform: Option<u64>,
    /// Largest DSP saving over the sweep (uniform minus optimized, both `ok`).
    pub max_dsp_saving: Option<i64>,
}

/// The summary line of a sweep.
pub fn summary(s: &Sweep) -> SummaryRow {
    let ok = |k: &str| {
        s.rows
            .iter()
            .filter(|r| r.kind == k && r.status == "ok")
            .count()
    };
    let near = (0..s.budgets.len()).min_by(|&a, &b| {
        let d = |i: usize| (s.budgets[i] / s.spec_budget_rms).ln().abs();
        d(a).total_cmp(&d(b))
    });
    let at = |k: &str| {
        near.and_then(|p| {
            s.rows
                .iter()
                .find(|r| r.point == p && r.kind == k)
                .and_then(|r| r.dsp_blocks)
        })
    };
    let mut saving: Option<i64> = None;
    for o in s
        .rows
        .iter()
        .filter(|r| r.kind == "optimized" && r.status == "ok")
    {
        if let Some(u) = s
            .rows
            .iter()
            .find(|u| u.point == o.point && u.kind == "uniform" && u.status == "ok")
        {
            if let (Some(a), Some(b)) = (u.dsp_blocks, o.dsp_blocks) {
                let d = a as i64 - b as i64;
                saving = Some(saving.map_or(d, |x| x.max(d)));
            }
        }
    }
    SummaryRow {
        spec: s.name.clone(),
        points: s.budgets.len(),
        optimized_ok: ok("optimized"),
        uniform_ok: ok("uniform"),
        budget_rms: near.map_or(s.spec_budget_rms, |p| s.budgets[p]),
        dsp_optimized: at("optimized"),
        dsp_uniform: at("uniform"),
        max_dsp_saving: saving,
    }
}

/// Writes `dir/summary.csv` and `dir/summary.md` of a batch.
pub fn write_summary(dir: &Path, rows: &[SummaryRow]) -> Result<()> {
    std::fs::create_dir_all(dir).map_err(|e| Error::io(dir, e))?;
    crate::util::csvio::write_atomic(&dir.join("summary.csv"), &csv_bytes(rows, &["spec"])?)?;
    let mut md = String::from("# qforge explore: summary\n\n| spec | points | optimized ok | uniform ok | budget RMS near the spec's | DSP optimized | DSP uniform | largest DSP saving |\n|---|---|---|---|---|---|---|---|\n");
    let o = |v: Option<u64>| v.map_or("-".to_string(), |x| x.to_string());
    for r in rows {
        md.push_str(&format!(
            "| [{0}]({0}/pareto.svg) | {1} | {2} | {3} | {4:.3e} | {5} | {6} | {7} |\n",
            r.spec,
            r.points,
            r.optimized_ok,
            r.uniform_ok,
            r.budget_rms,
            o(r.dsp_optimized),
            o(r.dsp_uniform),
            r.max_dsp_saving.map_or("-".to_string(), |x| x.to_string())
        ));
    }
    crate::util::csvio::write_atomic(&dir.join("summary.md"), md.as_bytes())
}

// ---------------------------------------------------------------------------------------
// pareto.svg (plotters, with the drawing helpers of the design plots)

use crate::report::plots::{
    draw_legend, err, legend_line, log_range, or_note, render_svg, tick, GREY, OPT, TICKS, UNI,
};
use plotters::prelude::*;

/// `pareto.svg`: every cost column of `pareto.csv` (DSP blocks, multipliers, coefficient
/// bits, state bits, adder + register bits), one panel each, against the measured RMS
/// error (log axis), optimized vs uniform, with the budget of each point as a grey marker;
/// rows without a design are left out of the plot (they are in `pareto.csv`).
pub fn pareto(s: &Sweep) -> String {
    or_note(pareto_inner(s), "pareto")
}

/// The cost columns of [`pareto`]: axis label and value.
type CostColumn = (&'static str, fn(&ParetoRow) -> Option<u64>);

const COST_COLUMNS: [CostColumn; 5] = [
    ("DSP blocks", |r| r.dsp_blocks),
    ("multipliers", |r| r.multipliers),
    ("coefficient bits", |r| r.coefficient_bits),
    ("state bits", |r| r.state_bits),
    ("adder + register bits", |r| r.adder_register_bits),
];

/// `(measured RMS, cost)` of the rows of `kind`, sorted by error.
fn pareto_series(s: &Sweep, kind: &str, cost: fn(&ParetoRow) -> Option<u64>) -> Vec<(f64, f64)> {
    let mut v: Vec<(f64, f64)> = s
        .rows
        .iter()
        .filter(|r| r.kind == kind)
        .filter_map(|r| Some((r.measured_rms?, cost(r)? as f64)))
        .filter(|(x, _)| *x > 0.0)
        .collect();
    v.sort_by(|a, b| a.0.total_cmp(&b.0));
    v
}

/// One panel of `pareto.svg`: one cost column against the error on the shared `x` range.
fn pareto_panel<DB: DrawingBackend>(
    area: &DrawingArea<DB, plotters::coord::Shift>,
    s: &Sweep,
    x: (f64, f64),
    (label, cost): CostColumn,
    legend: bool,
) -> Result<(), String> {
    let (o, u) = (
        pareto_series(s, "optimized", cost),
        pareto_series(s, "uniform", cost),
    );
    let ymax = o.iter().chain(&u).map(|p| p.1).fold(1.0, f64::max) * 1.1;
    let mut ch = ChartBuilder::on(area)
        .margin(10)
        .x_label_area_size(40)
        .y_label_area_size(60)
        .build_cartesian_2d((x.0..x.1).log_scale(), 0.0..ymax)
        .map_err(err)?;
    ch.configure_mesh()
        .x_desc("measured RMS error (worst output)")
        .y_desc(label)
        .x_labels(TICKS)
        .x_label_formatter(&tick)
        .y_labels(TICKS)
        .y_label_formatter(&tick)
        .draw()
        .map_err(err)?;
    for (pts, color, name) in [(&o, OPT, "optimized"), (&u, UNI, "uniform")] {
        ch.draw_series(LineSeries::new(pts.iter().copied(), color.stroke_width(2)))
            .map_err(err)?
            .label(name)
            .legend(legend_line(color));
        ch.draw_series(pts.iter().map(|&p| Circle::new(p, 3, color.filled())))
            .map_err(err)?;
    }
    ch.draw_series(
        s.budgets
            .iter()
            .map(|&b| Cross::new((b, ymax * 0.03), 4, GREY.stroke_width(1))),
    )
    .map_err(err)?
    .label("budget points")
    .legend(|(x, y)| Cross::new((x + 10, y), 4, GREY.stroke_width(1)));
    if legend {
        draw_legend(&mut ch, SeriesLabelPosition::UpperRight)?;
    }
    Ok(())
}

fn pareto_inner(s: &Sweep) -> Result<String, String> {
    let x = log_range(
        s.rows
            .iter()
            .filter_map(|r| r.measured_rms)
            .chain(s.budgets.iter().copied()),
    );
    render_svg((1000, 1020), |root| {
        let root = root
            .titled(
                &format!("{}: cost against bit-true error", s.name),
                ("sans-serif", 20),
            )
            .map_err(err)?;
        let panels = root.split_evenly((3, 2));
        for (i, (area, column)) in panels.iter().zip(COST_COLUMNS).enumerate() {
            pareto_panel(area, s, x, column, i == 0)?;
        }
        Ok(())
    })
}

#[cfg(test)]
mod shard_tests {
    use super::*;

    fn env<'a>(vars: &'a [(&'a str, &'a str)]) -> impl Fn(&str) -> Option<String> + 'a {
        move |k| {
            vars.iter()
                .find(|(n, _)| *n == k)
                .map(|(_, v)| v.to_string())
        }
    }

    #[test]
    fn auto_reads_slurm_kubernetes_and_the_qforge_variable() {
        let p = |s: &str, vars: &[(&str, &str)]| Shard::parse_env(s, env(vars));
        assert_eq!(p("1/3", &[]).unwrap(), Shard { index: 1, count: 3 });
        let slurm = p("auto/4", &[("SLURM_ARRAY_TASK_ID", "2")]).unwrap();
        assert_eq!(slurm, Shard { index: 2, count: 4 });
        // --array=1-4: the index counts from the array's first task.
        let one_based = [
            ("SLURM_ARRAY_TASK_ID", "1"),
            ("SLURM_ARRAY_TASK_MIN", "1"),
            ("SLURM_ARRAY_TASK_COUNT", "4"),
        ];
        assert_eq!(p("auto/4", &one_based).unwrap().index, 0);
        let k8s = p("auto/4", &[("JOB_COMPLETION_INDEX", "3")]).unwrap();
        assert_eq!(k8s.index, 3);
        assert_eq!(
            p("auto/4", &[("QFORGE_SHARD_INDEX", "1")]).unwrap().index,
            1
        );
        // Slurm first when several are set.
        let both = [("JOB_COMPLETION_INDEX", "3"), ("SLURM_ARRAY_TASK_ID", "0")];
        assert_eq!(p("auto/4", &both).unwrap().index, 0);
        for (vars, needle) in [
            (&[][..], "none of SLURM_ARRAY_TASK_ID"),
            (&[("JOB_COMPLETION_INDEX", "4")][..], "not below N = 4"),
            (&[("QFORGE_SHARD_INDEX", "x")][..], "not a shard index"),
            (
                &[
                    ("SLURM_ARRAY_TASK_ID", "0"),
                    ("SLURM_ARRAY_TASK_COUNT", "3"),
                ][..],
                "the Slurm array has 3 tasks",
            ),
        ] {
            let e = p("auto/4", vars).unwrap_err();
            assert_eq!(e.exit_code(), 2);
            assert!(e.to_string().contains(needle), "{vars:?}: {e}");
        }
    }
}
