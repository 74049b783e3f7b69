//! `qforge design`: spec -> float reference -> every realization -> word lengths ->
//! bit-true verification (tighten and retry) -> the cheapest design that meets the budget.
//!
//! One pass list, written once (DESIGN.md): each candidate structure goes through the same
//! analysis, optimization, lowering and verification.

use crate::analyze::wordlength::Requirements;
use crate::check::measure::{self, VerificationReport, VerifyOptions};
use crate::cost::Cost;
use crate::error::{Error, Result};
use crate::optimize::word_lengths::{self, Optimizer, Options, Solution};
use crate::realize::float_datapath::FloatDatapath;
use crate::realize::structures;
use crate::reference::float_reference::FloatReference;
use crate::spec::Spec;
use serde::Serialize;

/// Filled in by [`design`] once the parallel datapath is verified.
fn placeholder_choice() -> crate::arch::fold::ArchChoice {
    crate::arch::fold::ArchChoice {
        architecture: crate::spec::Architecture::Parallel,
        requested: crate::spec::ArchitectureRequest::Auto,
        units: 0,
        clock_hz: None,
        device: None,
        schedule_clock_hz: None,
        clock_plan: None,
        clocks_available: None,
        dsp_limit: None,
        multiplier: (18, 25),
        dsp_blocks: 0,
        multiply_count: crate::arch::fold::MultiplyCount {
            terms: 0,
            zero: 0,
            weight_one: 0,
            power_of_two: 0,
            multiplies: 0,
        },
        candidates: Vec::new(),
        reason: String::new(),
    }
}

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
    /// Optimized cost (structures that got the greedy descent).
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
    pub stimuli: Vec<measure::Stimulus>,
    /// The architecture decision (`solution.design` carries its schedule when folded).
    pub architecture: crate::arch::fold::ArchChoice,
    /// Choices qforge judges poor but builds (from the float design), for the report.
    pub warnings: Vec<String>,
    /// Time of each design phase, in order (`qforge design --timings`). Never written to
    /// `design.json` or `report.json`: those stay byte-identical across runs.
    pub timings: Vec<PhaseTime>,
}

/// The time one design phase took.
#[derive(Debug, Clone, PartialEq)]
pub struct PhaseTime {
    /// The phase, e.g. `"analysis (uniform baselines)"`.
    pub phase: String,
    /// Wall-clock seconds.
    pub wall_s: f64,
    /// CPU seconds (user + system) of the whole process, every thread, over the phase;
    /// `None` where the operating system does not say (only Linux' `/proc` is read).
    pub cpu_s: Option<f64>,
}

/// User + system CPU seconds of this process so far (all threads), from `/proc/self/stat`
/// (Linux; `None` elsewhere). Clock ticks are taken as 100 per second, the `USER_HZ` of
/// every Linux port.
pub fn process_cpu_seconds() -> Option<f64> {
    let s = std::fs::read_to_string("/proc/self/stat").ok()?;
    let rest = s.get(s.rfind(')')? + 2..)?;
    let f: Vec<&str> = rest.split_whitespace().collect();
    // utime and stime are fields 14 and 15 of stat(5); `rest` starts at field 3.
    let t = |i: usize| f.get(i - 3)?.parse::<f64>().ok();
    Some((t(14)? + t(15)?) / 100.0)
}

/// Measures consecutive phases: [`Clock::lap`] closes the current phase.
#[derive(Debug)]
pub struct Clock {
    wall: std::time::Instant,
    cpu: Option<f64>,
    /// The phases closed so far.
    pub phases: Vec<PhaseTime>,
}

impl Default for Clock {
    fn default() -> Self {
        Clock::new()
    }
}

impl Clock {
    /// Starts the first phase now.
    pub fn new() -> Clock {
        Clock {
            wall: std::time::Instant::now(),
            cpu: process_cpu_seconds(),
            phases: Vec::new(),
        }
    }

    /// Starts the next phase now without recording the current one (it was measured
    /// elsewhere, e.g. by [`design`]'s own clock).
    pub fn restart(&mut self) {
        self.wall = std::time::Instant::now();
        self.cpu = process_cpu_seconds();
    }

    /// Ends the current phase as `phase` and starts the next one.
    pub fn lap(&mut self, phase: &str) {
        let cpu = process_cpu_seconds();
        self.phases.push(PhaseTime {
            phase: phase.to_string(),
            wall_s: self.wall.elapsed().as_secs_f64(),
            cpu_s: cpu.zip(self.cpu).map(|(a, b)| a - b),
        });
        self.wall = std::time::Instant::now();
        self.cpu = cpu;
    }
}

/// How many structures (cheapest uniform baselines first) get the full greedy descent.
pub const GREEDY_CANDIDATES: usize = 3;

/// A structure also gets the descent only if its baseline needs at most this many times
/// the DSP blocks of the best baseline (the descent rarely saves more than that).
pub const GREEDY_DSP_RATIO: f64 = 1.5;

/// Worker threads of [`design`] set by [`set_jobs`] (0: one per core, at most 4).
static JOBS: std::sync::atomic::AtomicUsize = std::sync::atomic::AtomicUsize::new(0);

/// Sets the worker threads of [`design`] (`qforge design --jobs N`; 0: one per core, at
/// most 4). The design does not depend on it (tests/determinism.rs checks byte equality).
pub fn set_jobs(n: usize) {
    JOBS.store(n, std::sync::atomic::Ordering::Relaxed);
}

/// `f` over `items` on the worker threads ([`set_jobs`]), results in input order.
fn parallel_map<T: Sync, R: Send>(items: &[T], f: impl Fn(&T) -> R + Sync) -> Vec<R> {
    let workers = match JOBS.load(std::sync::atomic::Ordering::Relaxed) {
        0 => std::thread::available_parallelism()
            .map_or(1, |n| n.get())
            .clamp(1, 4),
        n => n,
    };
    if workers == 1 || items.len() < 2 {
        return items.iter().map(&f).collect();
    }
    let next = std::sync::atomic::AtomicUsize::new(0);
    let mut out: Vec<Option<R>> = (0..items.len()).map(|_| None).collect();
    let slots = std::sync::Mutex::new(&mut out);
    std::thread::scope(|s| {
        for _ in 0..workers.min(items.len()) {
            s.spawn(|| loop {
                let i = next.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
                if i >= items.len() {
                    break;
                }
                let r = f(&items[i]);
                slots.lock().expect("no worker panicked")[i] = Some(r);
            });
        }
    });
    out.into_iter()
        .map(|r| r.expect("every item was mapped"))
        .collect()
}

/// Progress reports: `(step, total, message)`.
pub type Progress<'a> = &'a mut dyn FnMut(usize, usize, &str);

/// Verification options for a solution: the analytic bound joins the checks (and gives
/// the headroom a reference needs to "fit" a saturating output's format). With
/// `overflow = "saturate_internal"` the bound holds only where nothing saturated, and is
/// checked only there ([`VerificationReport::violations`]).
fn verify_options(sol: &Solution) -> VerifyOptions {
    let bound = sol.analysis.outputs.iter().map(|o| o.bound_max).collect();
    // Where the white-noise prediction is unreliable (correlated rounding of slowly moving
    // states) the bit-true measurement is the figure the budget is checked with: measure it
    // over a run long enough for the slow error to build up.
    let unreliable = sol
        .analysis
        .outputs
        .iter()
        .any(|o| o.prediction_unreliable.is_some());
    let d = VerifyOptions::default();
    VerifyOptions {
        bound_max: Some(bound),
        noise_samples: if unreliable {
            UNRELIABLE_NOISE_SAMPLES.max(d.noise_samples)
        } else {
            d.noise_samples
        },
        ..d
    }
}

/// Samples of the bit-true noise run of a design whose RMS prediction is unreliable
/// (`OutputAnalysis::prediction_unreliable`): one time constant of poles 1e-6 from z = 1.
pub const UNRELIABLE_NOISE_SAMPLES: usize = 1 << 20;

/// The structure-independent floor of the RMS budget: an output port with a given format
/// rounds, whatever comes before it. One error, naming it, when that alone reaches the
/// budget.
fn check_port_rounding(spec: &Spec) -> Result<()> {
    let b = spec.budget.output_error_rms;
    for o in &spec.outputs {
        let Some(f) = o.format else { continue };
        let r = word_lengths::port_rounding_rms(f, spec.target.rounding);
        if r >= b {
            return Err(Error::Impossible {
                constraint: format!("budget.output_error_rms = {b:e}"),
                needed: format!(
                    "output {}: rounding to its format {f} alone gives an RMS error of {r:.3e} of the {b:.3e} budget; widen the output format (more fraction bits) or raise the budget",
                    o.name
                ),
            });
        }
    }
    Ok(())
}

/// One impossible-budget error for every structure that failed: the first structure's
/// reason, then each structure's reason in one line, structures with the same reason on
/// one line, and "as above" for the first one's.
fn combine_impossible(first: Option<Error>, results: &[CandidateResult]) -> Error {
    // The help of an impossible budget (its numbers), or the first line of another failure
    // (an internal error's help only asks for a report: its first line says what broke).
    let line = |why: &str| -> String {
        why.lines()
            .map(str::trim)
            .find_map(|l| l.strip_prefix("help: "))
            .filter(|_| !why.starts_with("internal error"))
            .or_else(|| why.lines().next())
            .unwrap_or("")
            .to_string()
    };
    let headline = match &first {
        Some(Error::Impossible { needed, .. }) => Some(needed.clone()),
        _ => None,
    };
    let mut groups: Vec<(String, Vec<String>)> = Vec::new();
    for r in results {
        let why = line(r.failure.as_deref().unwrap_or(""));
        match groups.iter_mut().find(|(w, _)| *w == why) {
            Some((_, names)) => names.push(r.realization.clone()),
            None => groups.push((why, vec![r.realization.clone()])),
        }
    }
    let g: Vec<String> = groups
        .iter()
        .map(|(why, names)| {
            let why = if headline.as_deref() == Some(why.as_str()) {
                "as above"
            } else {
                why.as_str()
            };
            format!("{}: {why}", names.join(", "))
        })
        .collect();
    let tried = format!("structures tried:\n    {}", g.join("\n    "));
    match first {
        Some(Error::Impossible { constraint, needed }) => Error::Impossible {
            constraint,
            needed: format!("{needed}\n  {tried}"),
        },
        _ => Error::Impossible {
            constraint: "no realization could be built".into(),
            needed: tried,
        },
    }
}

/// Runs the whole design flow. Errors: bad spec (located), or `Error::Impossible` when no
/// structure can meet the budget (naming the constraint). A design whose verification
/// fails after all retries is returned with its `violations` (the caller exits 1).
pub fn design(spec: &Spec, reference: &FloatReference, progress: Progress) -> Result<Outcome> {
    let mut clock = Clock::new();
    check_float_reference(spec, reference)?;
    spec.budget
        .require(&spec.source.file.display().to_string())?;
    clock.lap("float reference cross-check");
    let tdm_target = tdm_target(&spec.target)?;
    let mut o = design_parallel(spec, reference, progress, &mut clock)?;
    let (d, choice) = crate::arch::fold::choose(&o.solution.design, &tdm_target)?;
    o.solution.design = d;
    // One set of numbers: the design's DSP blocks are those of the architecture chosen
    // (the cost model applied to it), and the uniform baseline is costed the same way.
    let mult = spec.target.multiplier;
    o.solution.cost.dsp_blocks = choice.dsp_blocks;
    let b = &o.solution.baseline.design;
    let b = if choice.architecture == crate::spec::Architecture::Folded {
        crate::arch::fold::fold(b, choice.units)
    } else {
        b.clone()
    };
    o.solution.baseline.cost.dsp_blocks = Cost::dsp_blocks_of(&b, mult);
    o.architecture = choice;
    clock.lap("architecture");
    o.timings = clock.phases;
    Ok(o)
}

/// The target the architecture is chosen for: with TDM (`target.channels` > 1) the core is
/// parallel (one sample of some channel per clock; `auto` picks it), and an explicit
/// `folded` is refused before anything is designed (the folded TDM core is not built).
fn tdm_target(t: &crate::spec::Target) -> Result<crate::spec::Target> {
    use crate::spec::ArchitectureRequest as A;
    if t.channels <= 1 {
        return Ok(t.clone());
    }
    if t.architecture == A::Folded {
        return Err(Error::Usage(format!(
            "target.channels = {}: the TDM wrapper serves its channels from the parallel core \
             only; the folded architecture (target.architecture = \"folded\" or --architecture \
             folded) is not supported with TDM\n  help: use architecture = \"parallel\" or \
             \"auto\" with channels, or one folded core per channel (channels = 1)",
            t.channels
        )));
    }
    Ok(crate::spec::Target {
        architecture: A::Parallel,
        ..t.clone()
    })
}

/// Never verify against a wrong truth: the float reference is computed a second,
/// independent way ([`crate::realize::cross_check::cross_check`]) before anything is designed against it;
/// a disagreement beyond float64 expectations is a located spec error ("the float reference
/// is numerically unreliable: ..."), exit 2.
fn check_float_reference(spec: &Spec, reference: &FloatReference) -> Result<()> {
    crate::realize::cross_check::cross_check(spec, reference).map(|_| ())
}

/// Stage 1 of the flow for one structure: its uniform baseline (the smallest uniform word
/// length meeting `req`, no greedy descent); `None` when the structure was not built.
/// `qforge explore` uses it for its uniform rows.
pub fn uniform_baseline(
    c: &structures::Candidate,
    reference: &FloatReference,
    req: &Requirements,
) -> Option<Result<Solution>> {
    let opts = Options {
        greedy: false,
        ..Options::default()
    };
    c.datapath
        .as_ref()
        .ok()
        .map(|dp| word_lengths::optimize(dp, &reference.ss, req, &opts))
}

/// The flow up to the verified parallel datapath.
fn design_parallel(
    spec: &Spec,
    reference: &FloatReference,
    progress: Progress,
    clock: &mut Clock,
) -> Result<Outcome> {
    check_port_rounding(spec)?;
    let req = Requirements::from(spec);
    let cands = structures::candidates_for(reference, Some(&spec.filter.kind));
    clock.lap("realizations");
    let total = 3;
    let mut results = Vec::new();
    let mut first_impossible: Option<Error> = None;
    // Stage 1: the uniform baseline of every structure (cheap), on worker threads; the
    // results are collected in registry order, so the outcome does not depend on timing.
    progress(
        0,
        total,
        &format!("uniform baselines of {} structures", cands.len()),
    );
    let baseline_opts = Options {
        greedy: false,
        ..Options::default()
    };
    // Each structure's optimizer is kept: the descent and the retries below reuse its gains
    // and every exact analysis it made.
    let all: Vec<usize> = (0..cands.len()).collect();
    let stage1: Vec<Option<(Option<Optimizer>, Result<Solution>)>> =
        parallel_map(&all, |&i| {
            cands[i].datapath.as_ref().ok().map(|dp| {
                match Optimizer::new(dp, &reference.ss, &req) {
                    Ok(opt) => {
                        let r = opt.run(&baseline_opts);
                        (Some(opt), r)
                    }
                    Err(e) => (None, Err(e)),
                }
            })
        });
    let mut optimizers: Vec<Option<Optimizer>> = Vec::with_capacity(cands.len());
    let mut baselines: Vec<Option<Result<Solution>>> = Vec::with_capacity(cands.len());
    for r in stage1 {
        match r {
            Some((o, b)) => {
                optimizers.push(o);
                baselines.push(Some(b));
            }
            None => {
                optimizers.push(None);
                baselines.push(None);
            }
        }
    }
    clock.lap("analysis (uniform baselines of every structure)");
    let mut feasible: Vec<(usize, Cost)> = Vec::new();
    for (i, (c, b)) in cands.iter().zip(baselines).enumerate() {
        let mut r = CandidateResult {
            realization: c.structure.to_string(),
            float_multipliers: c.multipliers(),
            cost: None,
            uniform_word_length: None,
            uniform_cost: None,
            failure: None,
        };
        match (&c.datapath, b) {
            (Err(why), _) => r.failure = Some(format!("structure not built: {why}")),
            (Ok(_), Some(Ok(sol))) => {
                r.uniform_word_length = Some(sol.baseline.word_length);
                r.uniform_cost = Some(sol.baseline.cost);
                feasible.push((i, sol.baseline.cost));
            }
            // A located spec error (e.g. a given output format that cannot hold the
            // worst case) is the spec's fault whatever the structure: report it.
            (Ok(_), Some(Err(e @ Error::Spec(_)))) => return Err(e),
            (Ok(_), Some(Err(e))) => {
                r.failure = Some(e.to_string());
                if first_impossible.is_none() {
                    first_impossible = Some(e);
                }
            }
            (Ok(_), None) => unreachable!("a built structure always gets a baseline"),
        }
        results.push(r);
    }
    // Stage 2: the greedy descent on the structures whose uniform baseline is cheapest
    // (the descent never costs more than its baseline, and the baseline ranks structures
    // well); the others keep their baseline figures in the report.
    feasible.sort_by_key(|(i, c)| (c.key(), *i));
    let best_dsp = feasible.first().map_or(0, |(_, c)| c.dsp_blocks);
    let chosen: Vec<usize> = feasible
        .iter()
        .take(GREEDY_CANDIDATES)
        .filter(|(_, c)| c.dsp_blocks as f64 <= GREEDY_DSP_RATIO * best_dsp as f64)
        .map(|(i, _)| *i)
        .collect();
    progress(
        1,
        total,
        &format!(
            "optimizing word lengths: {}",
            chosen
                .iter()
                .map(|&i| cands[i].structure)
                .collect::<Vec<_>>()
                .join(", ")
        ),
    );
    let optimized: Vec<Result<Solution>> = parallel_map(&chosen, |&i| {
        optimizers[i]
            .as_ref()
            .expect("feasible structures have an optimizer")
            .run(&Options::default())
    });
    clock.lap("optimization (greedy descent)");
    let mut solved: Vec<(usize, FloatDatapath, Solution)> = Vec::new();
    for (&i, sol) in chosen.iter().zip(optimized) {
        match sol {
            Ok(sol) => {
                results[i].cost = Some(sol.cost);
                solved.push((i, cands[i].datapath.clone().expect("built"), sol));
            }
            Err(e) => results[i].failure = Some(format!("greedy descent failed: {e}")),
        }
    }
    if solved.is_empty() {
        return Err(combine_impossible(first_impossible, &results));
    }
    // Cheapest first; ties keep registry order (deterministic).
    solved.sort_by_key(|(i, _, s)| (s.cost.key(), *i));
    progress(2, total, "verifying bit-true");
    let mut fallback: Option<Outcome> = None;
    for (i, dp, sol) in solved {
        let mut sol = sol;
        let mut retries = 0;
        loop {
            let ns = FloatDatapath::from_design(&sol.design)
                .node_system()
                .map_err(|e| {
                    Error::Internal(format!("the lowered design is not a valid datapath: {e}"))
                })?;
            let vo = verify_options(&sol);
            let (stimuli, _) = measure::suite(&sol.design, &ns, &vo);
            let report = measure::verify(&sol.design, &reference.ss, &ns, &vo)?;
            let found = report.violations(&spec.budget);
            let fixable = found.iter().any(|v| v.kind.tightening_helps());
            clock.lap("confirmation (bit-true simulation)");
            let outcome = Outcome {
                timings: Vec::new(),
                datapath: dp.clone(),
                solution: sol.clone(),
                verification: report,
                violations: found.into_iter().map(|v| v.message).collect(),
                candidates: results.clone(),
                retries,
                stimuli,
                architecture: placeholder_choice(),
                warnings: reference.warnings.clone(),
            };
            if outcome.violations.is_empty() {
                return Ok(outcome);
            }
            if retries == MAX_RETRIES || !fixable {
                let after = match retries {
                    0 => String::new(),
                    n => format!(" after {n} tighter designs"),
                };
                results[i].failure =
                    Some(format!("verification{after}: {}", outcome.violations[0]));
                fallback.get_or_insert(outcome);
                break;
            }
            retries += 1;
            // Tighter than the design that missed; never below what the widest words
            // reach (the optimizer then designs between that floor and this margin).
            let opts = Options {
                margin: sol.margin_used * TIGHTEN,
                margin_limit: sol.margin,
                ..Options::default()
            };
            let retried = optimizers[i]
                .as_ref()
                .expect("solved structures have an optimizer")
                .run(&opts);
            clock.lap("optimization (tighter retry)");
            match retried {
                Ok(s) => sol = s,
                Err(e) => {
                    results[i].failure = Some(format!(
                        "verification: {}; no tighter design: {e}",
                        outcome.violations[0]
                    ));
                    fallback.get_or_insert(outcome);
                    break;
                }
            }
        }
    }
    let mut f = fallback.expect("at least one solved candidate");
    f.candidates = results;
    Ok(f)
}
