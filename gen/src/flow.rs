//! `qforge design`: spec -> float reference -> every realization -> word lengths ->
//! bit-true verification (tighten and retry) -> the cheapest design that meets the budget.
//!
//! One pass list, written once (DESIGN.md): each candidate structure goes through the same
//! analysis, optimization, lowering and verification.

use crate::analyze::Requirements;
use crate::datapath::FloatDatapath;
use crate::design::FloatReference;
use crate::error::{Error, Result};
use crate::optimize::{self, Cost, Options, Solution};
use crate::realize;
use crate::spec::Spec;
use crate::verify::{self, VerificationReport, VerifyOptions};
use serde::Serialize;

/// How often the optimizer is re-run with a tighter margin when a measurement misses.
pub const MAX_RETRIES: usize = 4;
/// Factor applied to the optimizer's RMS margin on each retry.
pub const TIGHTEN: f64 = 0.7;

/// What happened to one candidate structure.
#[derive(Debug, Clone, Serialize)]
pub struct CandidateResult {
    /// Structure name.
    pub realization: String,
    /// Non-trivial multipliers of the float structure.
    pub float_multipliers: Option<usize>,
    /// Optimized cost, when the structure could meet the budget.
    pub cost: Option<Cost>,
    /// Smallest uniform word length meeting the budget in this structure.
    pub uniform_word_length: Option<u32>,
    /// Uniform-baseline cost in this structure.
    pub uniform_cost: Option<Cost>,
    /// Why it was not usable, if it was not.
    pub failure: Option<String>,
}

/// A finished (verified or failed) design.
#[derive(Debug, Clone)]
pub struct Outcome {
    /// The chosen structure's float datapath.
    pub datapath: FloatDatapath,
    /// The optimizer's result (design, analysis, cost, baseline).
    pub solution: Solution,
    /// The bit-true verification of `solution.design`.
    pub verification: VerificationReport,
    /// Budget violations found in verification (empty when the design is good).
    pub violations: Vec<String>,
    /// Every candidate tried, in registry order.
    pub candidates: Vec<CandidateResult>,
    /// Optimizer re-runs with a tighter margin that verification required.
    pub retries: usize,
    /// The stimuli of the verification, for the co-simulation vectors.
    pub stimuli: Vec<verify::Stimulus>,
}

/// Progress reports: `(step, total, message)`.
pub type Progress<'a> = &'a mut dyn FnMut(usize, usize, &str);

/// Verification options for a solution: the analytic bound joins the checks.
fn verify_options(sol: &Solution) -> VerifyOptions {
    VerifyOptions {
        bound_max: Some(sol.analysis.outputs.iter().map(|o| o.bound_max).collect()),
        ..VerifyOptions::default()
    }
}

/// Runs the whole design flow. Errors: bad spec (located), or `Error::Impossible` when no
/// structure can meet the budget (naming the constraint). A design whose verification
/// fails after all retries is returned with its `violations` (the caller exits 1).
pub fn design(spec: &Spec, reference: &FloatReference, progress: Progress) -> Result<Outcome> {
    let req = Requirements::from(spec);
    let cands = realize::candidates(&reference.ss, Some(&spec.filter.kind));
    let total = cands.len() + 1;
    let mut results = Vec::new();
    let mut solved: Vec<(usize, FloatDatapath, Solution)> = Vec::new();
    let mut first_impossible: Option<Error> = None;
    for (i, c) in cands.iter().enumerate() {
        progress(
            i,
            total,
            &format!("optimizing word lengths: {}", c.structure),
        );
        let mut r = CandidateResult {
            realization: c.structure.to_string(),
            float_multipliers: c.multipliers(),
            cost: None,
            uniform_word_length: None,
            uniform_cost: None,
            failure: None,
        };
        match &c.datapath {
            Err(why) => r.failure = Some(format!("structure not built: {why}")),
            Ok(dp) => match optimize::optimize(dp, &reference.ss, &req, &Options::default()) {
                Ok(sol) => {
                    r.cost = Some(sol.cost);
                    r.uniform_word_length = Some(sol.baseline.word_length);
                    r.uniform_cost = Some(sol.baseline.cost);
                    solved.push((i, dp.clone(), sol));
                }
                // A located spec error (e.g. a given output format that cannot hold the
                // worst case) is the spec's fault whatever the structure: report it.
                Err(e @ Error::Spec(_)) => return Err(e),
                Err(e) => {
                    r.failure = Some(e.to_string());
                    if first_impossible.is_none() {
                        first_impossible = Some(e);
                    }
                }
            },
        }
        results.push(r);
    }
    if solved.is_empty() {
        let reasons: Vec<String> = results
            .iter()
            .map(|r| {
                format!(
                    "{}: {}",
                    r.realization,
                    r.failure.clone().unwrap_or_default()
                )
            })
            .collect();
        return Err(match first_impossible {
            Some(Error::Impossible { constraint, needed }) => Error::Impossible {
                constraint,
                needed: format!(
                    "{needed}\n  structures tried:\n    {}",
                    reasons.join("\n    ")
                ),
            },
            _ => Error::Impossible {
                constraint: "no realization could be built".into(),
                needed: reasons.join("; "),
            },
        });
    }
    // Cheapest first; ties keep registry order (deterministic).
    solved.sort_by_key(|(i, _, s)| (s.cost.key(), *i));
    progress(total - 1, total, "verifying bit-true");
    let mut fallback: Option<Outcome> = None;
    for (_, dp, sol) in solved {
        let mut sol = sol;
        let mut retries = 0;
        loop {
            let ns = FloatDatapath::from_design(&sol.design)
                .node_system()
                .map_err(|e| {
                    Error::Usage(format!(
                        "internal: the lowered design is not a valid datapath: {e}"
                    ))
                })?;
            let vo = verify_options(&sol);
            let (stimuli, _) = verify::suite(&sol.design, &ns, &vo);
            let report = verify::verify(&sol.design, &reference.ss, &ns, &vo)?;
            let violations = report.check(&spec.budget);
            let outcome = Outcome {
                datapath: dp.clone(),
                solution: sol.clone(),
                verification: report,
                violations,
                candidates: results.clone(),
                retries,
                stimuli,
            };
            if outcome.violations.is_empty() {
                return Ok(outcome);
            }
            if retries == MAX_RETRIES {
                fallback.get_or_insert(outcome);
                break;
            }
            retries += 1;
            let opts = Options {
                margin: sol.margin_used * TIGHTEN,
                ..Options::default()
            };
            match optimize::optimize(&dp, &reference.ss, &req, &opts) {
                Ok(s) => sol = s,
                Err(_) => {
                    fallback.get_or_insert(outcome);
                    break;
                }
            }
        }
    }
    Ok(fallback.expect("at least one solved candidate"))
}
