//! Architectures: the parallel datapath (one multiplier per product, one sample per
//! clock) or the folded one (the products of a sample time-multiplexed on `k` shared
//! multiply-accumulate units), the scheduler of the folded one, and the choice between
//! them (`target.architecture = "auto"`).
//!
//! The schedule is a list schedule of the IR's nonzero terms, derived from the IR alone:
//! sums are taken in evaluation order (which is a topological order: a sum reads only
//! signals of earlier sums), each whole on one unit so that it accumulates in one register;
//! its terms are issued one per clock, those whose operand is ready first, on the unit
//! where the sum finishes earliest. A signal becomes readable [`WRITE_DELAY`] + 1 cycles
//! after the issue of its sum's last term. Because the IR's sums are exact, the order of
//! the terms changes no bit ([`qforge_model::run_folded`] is compared with the simulator in
//! the tests).

use crate::cost::fmax::ClockPlan;
use crate::cost::{folded_dsp_blocks, Cost, MAX_UNITS};
use crate::error::{Error, Result};
use crate::spec::{Architecture, ArchitectureRequest, Device, Target as SpecTarget};
use qforge_model::folded::is_zero_term;
use qforge_model::schedule::{signed_bits, WRITE_DELAY};
use qforge_model::{Design, MacUnit, Op, Operand, Schedule, Target, Write};
use serde::Serialize;

/// How the terms of a design divide: what needs a multiplier and what does not.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub struct MultiplyCount {
    /// Every term of every sum.
    pub terms: usize,
    /// Terms whose coefficient is exactly zero (left out by every backend).
    pub zero: usize,
    /// Terms of weight one (an operand added as it is).
    pub weight_one: usize,
    /// Terms whose coefficient is `±2^k` (a shift, no multiplier in the parallel datapath).
    pub power_of_two: usize,
    /// Terms that need a real multiplier.
    pub multiplies: usize,
}

impl MultiplyCount {
    /// Counts the terms of a design.
    pub fn of(d: &Design) -> MultiplyCount {
        let mut m = MultiplyCount {
            terms: 0,
            zero: 0,
            weight_one: 0,
            power_of_two: 0,
            multiplies: 0,
        };
        for s in &d.sums {
            for t in &s.terms {
                m.terms += 1;
                match t.coef {
                    None => m.weight_one += 1,
                    Some(c) => {
                        let r = d.coefficients[c].raw;
                        if r == 0 {
                            m.zero += 1;
                        } else if r.unsigned_abs().is_power_of_two() {
                            m.power_of_two += 1;
                        } else {
                            m.multiplies += 1;
                        }
                    }
                }
            }
        }
        m
    }

    /// Ops per sample of the folded architecture: every nonzero term goes through a
    /// shared unit (a `±2^k` or weight-one term costs a clock but no hardware).
    pub fn folded_ops(&self) -> usize {
        self.terms - self.zero
    }
}

/// The folded schedule of a design on `units` shared multiply-accumulate units.
pub fn schedule(d: &Design, units: u32) -> Schedule {
    let k = units.max(1) as usize;
    let mut free = vec![0u32; k];
    let mut sig_ready = vec![0u32; d.signals.len()];
    let mut unit = vec![
        MacUnit {
            operand_width: 1,
            coef_width: 2,
            acc_width: 1,
        };
        k
    ];
    let mut ops: Vec<Op> = Vec::new();
    let mut writes = Vec::new();
    for (si, s) in d.sums.iter().enumerate() {
        let mut terms: Vec<(u32, usize)> = (0..s.terms.len())
            .filter(|&t| !is_zero_term(d, si, t))
            .map(|t| {
                let ready = match s.terms[t].operand {
                    Operand::Signal(j) => sig_ready[j],
                    _ => 0,
                };
                (ready, t)
            })
            .collect();
        if terms.is_empty() {
            writes.push(Write {
                sum: si as u32,
                unit: None,
                cycle: 0,
            });
            continue;
        }
        terms.sort();
        let ow = terms
            .iter()
            .map(|&(_, t)| signed_bits(d.operand_format(s.terms[t].operand).expect("valid")))
            .max()
            .expect("not empty");
        let cw = terms
            .iter()
            .map(|&(_, t)| match s.terms[t].coef {
                Some(c) => signed_bits(d.coefficients[c].format),
                None => 2,
            })
            .max()
            .expect("not empty");
        // The unit where this sum's last op issues earliest; ties: the unit whose
        // registers grow least, then the lowest index.
        let issue = |u: usize| -> Vec<u32> {
            let mut c = free[u];
            terms
                .iter()
                .map(|&(r, _)| {
                    c = c.max(r);
                    c += 1;
                    c - 1
                })
                .collect()
        };
        let growth = |u: usize| -> u32 {
            let m = &unit[u];
            ow.saturating_sub(m.operand_width)
                + cw.saturating_sub(m.coef_width)
                + s.acc_width.saturating_sub(m.acc_width)
        };
        let best = (0..k)
            .min_by_key(|&u| (*issue(u).last().expect("not empty"), growth(u), u))
            .expect("k >= 1");
        let cycles = issue(best);
        for (n, (&(_, t), &c)) in terms.iter().zip(&cycles).enumerate() {
            let tf = d.term_frac(&s.terms[t]).expect("valid");
            ops.push(Op {
                cycle: c,
                unit: best as u32,
                sum: si as u32,
                term: t as u32,
                shift: (s.acc_frac - tf) as u32,
                first: n == 0,
            });
        }
        let last = *cycles.last().expect("not empty");
        free[best] = last + 1;
        let m = &mut unit[best];
        m.operand_width = m.operand_width.max(ow);
        m.coef_width = m.coef_width.max(cw);
        m.acc_width = m.acc_width.max(s.acc_width);
        writes.push(Write {
            sum: si as u32,
            unit: Some(best as u32),
            cycle: last + WRITE_DELAY,
        });
        if let Target::Signal(j) = s.target {
            sig_ready[j] = last + WRITE_DELAY + 1;
        }
    }
    ops.sort_by_key(|o| (o.cycle, o.unit));
    // Units that got no op (more units than useful) are dropped.
    let used: Vec<bool> = (0..k)
        .map(|u| ops.iter().any(|o| o.unit as usize == u))
        .collect();
    let remap: Vec<u32> = used
        .iter()
        .scan(0u32, |n, &u| {
            let r = *n;
            if u {
                *n += 1;
            }
            Some(r)
        })
        .collect();
    for o in &mut ops {
        o.unit = remap[o.unit as usize];
    }
    for w in &mut writes {
        if let Some(u) = w.unit {
            w.unit = Some(remap[u as usize]);
        }
    }
    let units: Vec<MacUnit> = unit
        .into_iter()
        .zip(&used)
        .filter(|(_, u)| **u)
        .map(|(m, _)| m)
        .collect();
    let cycles = writes
        .iter()
        .filter(|w| w.unit.is_some())
        .map(|w| w.cycle + 2)
        .max()
        .unwrap_or(1);
    Schedule {
        units,
        ops,
        writes,
        cycles,
    }
}

/// The design folded on `units` units: the schedule attached, latency and clocks per
/// sample set from it.
pub fn fold(d: &Design, units: u32) -> Design {
    let s = schedule(d, units);
    let mut f = d.clone();
    f.clocks_per_sample = s.cycles;
    f.latency = s.cycles + 1;
    f.schedule = Some(s);
    f
}

/// One architecture considered by `auto`.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ArchCandidate {
    /// `parallel` or `folded`.
    pub architecture: Architecture,
    /// Shared units (folded) or multipliers (parallel).
    pub units: u32,
    /// Clocks per sample.
    pub clocks_per_sample: u32,
    /// Estimated DSP blocks on the target multiplier.
    pub dsp_blocks: u64,
    /// Meets the sample rate and the DSP limit.
    pub feasible: bool,
    /// Why not, when it does not.
    pub why_not: Option<String>,
}

/// The architecture decision, for the report.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ArchChoice {
    /// `parallel` or `folded`.
    pub architecture: Architecture,
    /// What the spec asked for (`auto`, `parallel`, `folded`).
    pub requested: ArchitectureRequest,
    /// Shared multiply-accumulate units (folded; 0 for parallel).
    pub units: u32,
    /// `target.clock_hz`.
    pub clock_hz: Option<f64>,
    /// `target.device`.
    pub device: Option<Device>,
    /// The clock the schedule is sized from: the smaller of `clock_hz` and the device's
    /// planning fmax (or the design's measured fmax on a re-plan); the constraints
    /// (`hdl/<name>.sdc`) and `qforge synth` use the same clock.
    pub schedule_clock_hz: Option<f64>,
    /// How `schedule_clock_hz` was chosen and where its fmax limit comes from.
    pub clock_plan: Option<ClockPlan>,
    /// Clocks available per sample at that clock.
    pub clocks_available: Option<u32>,
    /// `target.dsp_blocks`.
    pub dsp_limit: Option<u32>,
    /// DSP operand widths of the cost model.
    pub multiplier: (u32, u32),
    /// Estimated DSP blocks of the chosen architecture.
    pub dsp_blocks: u64,
    /// Terms by kind.
    pub multiply_count: MultiplyCount,
    /// Every architecture considered.
    pub candidates: Vec<ArchCandidate>,
    /// Why this one, in a sentence.
    pub reason: String,
}

/// Chooses the architecture of a quantized (parallel) design and returns the design to
/// emit. `Error::Impossible` when nothing meets the sample rate and the DSP limit.
pub fn choose(d: &Design, t: &SpecTarget) -> Result<(Design, ArchChoice)> {
    let mult = t.multiplier;
    let count = MultiplyCount::of(d);
    let plan = ClockPlan::of(t);
    let sched_clock = plan.as_ref().map(|p| p.planned_hz);
    let avail = sched_clock.map(|c| (c / d.sample_rate_hz).floor().min(u32::MAX as f64) as u32);
    if let (Some(a), Some(c)) = (avail, sched_clock) {
        if a < 1 {
            return Err(Error::Impossible {
                constraint: format!(
                    "target.clock_hz: a {c:.4e} Hz clock is slower than the {:.4e} Hz sample rate",
                    d.sample_rate_hz
                ),
                needed: format!(
                    "a clock of at least the sample rate ({:.4e} Hz); raise target.clock_hz",
                    d.sample_rate_hz
                ),
            });
        }
    }
    let limit = t.dsp_blocks;
    let judge = |cps: u32, dsp: u64| -> Option<String> {
        let mut why = Vec::new();
        if let Some(a) = avail {
            if cps > a {
                why.push(format!("needs {cps} clocks per sample, {a} available"));
            }
        }
        if let Some(l) = limit {
            if dsp > l as u64 {
                why.push(format!("needs {dsp} DSP blocks, the limit is {l}"));
            }
        }
        (!why.is_empty()).then(|| why.join("; "))
    };
    let par_dsp = Cost::of_design(d, mult).dsp_blocks;
    let mut cands = vec![ArchCandidate {
        architecture: Architecture::Parallel,
        units: count.multiplies as u32,
        clocks_per_sample: 1,
        dsp_blocks: par_dsp,
        feasible: false,
        why_not: judge(1, par_dsp),
    }];
    let mut folded: Vec<Design> = Vec::new();
    let want_folded = t.architecture != ArchitectureRequest::Parallel
        && (t.clock_hz.is_some() || t.architecture == ArchitectureRequest::Folded)
        && count.folded_ops() > 0;
    if want_folded {
        let mut prev_cycles = u32::MAX;
        for k in 1..=MAX_UNITS {
            let f = fold(d, k);
            let s = f.schedule.as_ref().expect("folded");
            if s.units.len() < k as usize || s.cycles >= prev_cycles {
                break; // more units no longer shorten the schedule
            }
            prev_cycles = s.cycles;
            let dsp = folded_dsp_blocks(s, mult);
            cands.push(ArchCandidate {
                architecture: Architecture::Folded,
                units: k,
                clocks_per_sample: s.cycles,
                dsp_blocks: dsp,
                feasible: false,
                why_not: judge(s.cycles, dsp),
            });
            let meets = avail.is_none_or(|a| s.cycles <= a);
            folded.push(f);
            if meets {
                break; // the fewest units that meet the rate: more only cost DSPs
            }
        }
    }
    for c in &mut cands {
        c.feasible = c.why_not.is_none();
    }
    let allowed = |c: &ArchCandidate| {
        t.architecture.allows(c.architecture)
            && (t.architecture != ArchitectureRequest::Auto
                || t.clock_hz.is_some()
                || c.architecture == Architecture::Parallel)
    };
    // Cheapest: fewest DSP blocks; ties to the parallel datapath (latency 1), then fewer
    // clocks per sample.
    let pick = cands
        .iter()
        .enumerate()
        .filter(|(_, c)| c.feasible && allowed(c))
        .min_by_key(|(i, c)| (c.dsp_blocks, c.clocks_per_sample, *i))
        .map(|(i, _)| i);
    let Some(i) = pick else {
        let tried: Vec<String> = cands
            .iter()
            .filter(|c| allowed(c))
            .map(|c| {
                format!(
                    "{} x{}: {}",
                    c.architecture,
                    c.units,
                    c.why_not.clone().unwrap_or_default()
                )
            })
            .collect();
        return Err(Error::Impossible {
            constraint: format!(
                "target: no {} architecture meets the sample rate ({:.4e} Hz at a {} clock) and the DSP limit ({})",
                match t.architecture {
                    ArchitectureRequest::Auto => "",
                    ArchitectureRequest::Parallel => "parallel",
                    ArchitectureRequest::Folded => "folded",
                },
                d.sample_rate_hz,
                sched_clock.map_or("unknown".to_string(), |c| format!("{c:.4e} Hz")),
                limit.map_or("none".to_string(), |l| l.to_string())
            ),
            needed: format!(
                "a faster clock (target.clock_hz), a higher target.dsp_blocks, or a cheaper structure; tried: {}",
                tried.join("; ")
            ),
        });
    };
    let c = cands[i].clone();
    let design = if c.architecture == Architecture::Parallel {
        d.clone()
    } else {
        folded[i - 1].clone()
    };
    let mut reason = match (c.architecture, t.architecture) {
        (_, ArchitectureRequest::Parallel) => "parallel, as target.architecture asks".to_string(),
        (Architecture::Parallel, _) if t.clock_hz.is_none() => {
            "parallel: no target.clock_hz, so one sample per clock is assumed".to_string()
        }
        (Architecture::Parallel, _) => format!(
            "parallel: {} DSP blocks, no folded schedule is cheaper at {} clocks per sample",
            c.dsp_blocks,
            avail.unwrap_or(1)
        ),
        (_, ArchitectureRequest::Folded) if t.clock_hz.is_none() => format!(
            "folded on {} unit(s), as target.architecture asks: {} clocks per sample",
            c.units, c.clocks_per_sample
        ),
        _ => format!(
            "folded on {} unit(s): {} DSP blocks instead of {} for the parallel datapath; {} of the {} clocks per sample available at {:.4e} Hz",
            c.units,
            c.dsp_blocks,
            par_dsp,
            c.clocks_per_sample,
            avail.unwrap_or(0),
            sched_clock.unwrap_or(0.0)
        ),
    };
    if let Some(p) = plan
        .as_ref()
        .filter(|p| p.planned_hz < p.clock_hz || t.measured_fmax.is_some())
    {
        reason.push_str(&format!("; {}", p.describe()));
    }
    let choice = ArchChoice {
        architecture: c.architecture,
        requested: t.architecture,
        units: if c.architecture == Architecture::Folded {
            c.units
        } else {
            0
        },
        clock_hz: t.clock_hz,
        device: t.device,
        schedule_clock_hz: sched_clock,
        clock_plan: plan,
        clocks_available: avail,
        dsp_limit: limit,
        multiplier: mult,
        dsp_blocks: c.dsp_blocks,
        multiply_count: count,
        candidates: cands,
        reason,
    };
    Ok((design, choice))
}
