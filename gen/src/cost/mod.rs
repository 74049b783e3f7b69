//! The hardware cost a design is optimized for: DSP blocks, adder and register bits,
//! coefficient bits, under a parallel or a folded cost model.

pub mod fmax;

use crate::analyze::wordlength::Requirements;
use crate::realize::float_datapath::FloatDatapath;
use qforge_model::{Design, Schedule};
use serde::Serialize;

/// Hardware cost, compared lexicographically by [`Cost::key`]:
/// `(dsp_blocks, adder_bits + register_bits, coefficient_bits)`.
///
/// A product of an `a`-bit coefficient and a `b`-bit operand on a `P x Q` DSP costs
/// `min(ceil(a/P) ceil(b/Q), ceil(a/Q) ceil(b/P))` blocks; `±2^k` coefficients cost none.
/// Adder bits: `sum over sums of acc_width * (terms - 1)`. Register bits: state words plus
/// output words (the output register of the parallel design).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub struct Cost {
    /// DSP blocks.
    pub dsp_blocks: u64,
    /// Non-trivial products.
    pub multipliers: u64,
    /// Adder bits.
    pub adder_bits: u64,
    /// Register bits (states and outputs).
    pub register_bits: u64,
    /// Sum of non-trivial coefficient words.
    pub coefficient_bits: u64,
    /// Sum of state words.
    pub state_bits: u64,
}

impl Cost {
    /// The lexicographic comparison key.
    pub fn key(&self) -> (u64, u64, u64) {
        (
            self.dsp_blocks,
            self.adder_bits + self.register_bits,
            self.coefficient_bits,
        )
    }

    pub(crate) fn scalar(&self) -> f64 {
        self.dsp_blocks as f64 * 1e9
            + (self.adder_bits + self.register_bits) as f64 * 1e3
            + self.coefficient_bits as f64
    }

    /// DSP blocks of an `a x b` product on a `P x Q` multiplier.
    pub fn blocks(a: u32, b: u32, (p, q): (u32, u32)) -> u64 {
        let c = |x: u32, y: u32| x.div_ceil(y) as u64;
        (c(a, p) * c(b, q)).min(c(a, q) * c(b, p))
    }

    /// The cost of a design under a cost model: as [`Cost::of_design`], with the DSP
    /// blocks of `units` shared units when folded.
    pub fn of_design_model(d: &Design, mult: (u32, u32), model: CostModel) -> Cost {
        let mut c = Cost::of_design(d, mult);
        if let CostModel::Folded { units } = model {
            let mut wc = 0u32;
            let mut wo = 0u32;
            for s in &d.sums {
                for t in &s.terms {
                    let cw = match t.coef {
                        Some(ci) if d.coefficients[ci].raw == 0 => continue,
                        Some(ci) => d.coefficients[ci].format.word,
                        None => 2,
                    };
                    wc = wc.max(cw);
                    wo = wo.max(d.operand_format(t.operand).map_or(1, |f| f.word));
                }
            }
            c.dsp_blocks = units as u64 * Cost::blocks(wc, wo, mult);
        }
        c
    }

    /// The DSP blocks of a design as built: one multiplier per non-trivial product for the
    /// parallel datapath, or the shared units of its schedule when folded
    /// ([`folded_dsp_blocks`]). The one count the report gives everywhere.
    pub fn dsp_blocks_of(d: &Design, mult: (u32, u32)) -> u64 {
        match &d.schedule {
            Some(s) => folded_dsp_blocks(s, mult),
            None => Cost::of_design(d, mult).dsp_blocks,
        }
    }

    /// The cost of a design (the parallel datapath's DSP blocks).
    pub fn of_design(d: &Design, mult: (u32, u32)) -> Cost {
        let mut c = Cost {
            dsp_blocks: 0,
            multipliers: 0,
            adder_bits: 0,
            register_bits: 0,
            coefficient_bits: 0,
            state_bits: 0,
        };
        for s in &d.sums {
            for t in &s.terms {
                if let Some(ci) = t.coef {
                    let k = &d.coefficients[ci];
                    if k.raw.abs() != 1 && k.raw != 0 {
                        let b = d.operand_format(t.operand).map_or(1, |f| f.word);
                        c.dsp_blocks += Cost::blocks(k.format.word, b, mult);
                        c.multipliers += 1;
                        c.coefficient_bits += k.format.word as u64;
                    }
                }
            }
            c.adder_bits += s.acc_width as u64 * s.terms.len().saturating_sub(1) as u64;
        }
        c.state_bits = d.states.iter().map(|r| r.format.word as u64).sum();
        c.register_bits =
            c.state_bits + d.outputs.iter().map(|p| p.format.word as u64).sum::<u64>();
        c
    }
}

/// What the DSP-block count of [`Cost`] models.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub enum CostModel {
    /// One multiplier per non-trivial product.
    Parallel,
    /// `units` shared multiply-accumulate units, each as wide as the widest product it
    /// computes: only the widest coefficient and operand words count, so the descent is free
    /// to keep the others long where that lowers the error.
    Folded {
        /// Units the sample rate needs at the target clock (estimate).
        units: u32,
    },
}

impl CostModel {
    /// The model for a spec's target: folded when `target.clock_hz` gives more than a few
    /// clocks per sample and the architecture is not forced parallel; the unit count is
    /// the product count over the clocks available (the scheduler's overhead included).
    pub fn of(req: &Requirements, dp: &FloatDatapath) -> CostModel {
        use crate::spec::ArchitectureRequest;
        let t = &req.target;
        let Some(plan) = fmax::ClockPlan::of(t) else {
            return CostModel::Parallel;
        };
        if t.architecture == ArchitectureRequest::Parallel {
            return CostModel::Parallel;
        }
        let clock = plan.planned_hz;
        let avail = (clock / req.sample_rate_hz).floor();
        let overhead = 2.0 + qforge_model::schedule::WRITE_DELAY as f64;
        if avail < 2.0 * overhead {
            return CostModel::Parallel;
        }
        let terms: usize = dp.sums.iter().map(|s| s.terms.len()).sum();
        let units = (terms as f64 / (avail - overhead)).ceil().max(1.0) as u32;
        CostModel::Folded {
            units: units.min(MAX_UNITS),
        }
    }
}

/// DSP blocks of a folded design: each unit's widest product on the device multiplier.
pub fn folded_dsp_blocks(s: &Schedule, mult: (u32, u32)) -> u64 {
    s.units
        .iter()
        .map(|u| Cost::blocks(u.coef_width, u.operand_width, mult))
        .sum()
}

/// Largest unit count `auto` tries.
pub const MAX_UNITS: u32 = 16;
