//! Bit-true execution of a [`Design`]: integers only, exact.
//!
//! The simulator compiles the design once into a flat plan (aligned coefficients, one value
//! array for inputs, states and signals) and then steps it. Sums whose accumulator fits 64
//! bits run in `i64` (dense rows without indices where most operands take part, index
//! lists otherwise); wider ones in `i128`. Either way the result is exactly
//! FIXED_POINT.md's, since every accumulator is at least as wide as the exact interval
//! bound of its sum.

use crate::format::{quantize, Format, Overflow, Rounding};
use crate::ir::{Design, Operand, Target};
use crate::ModelError;

#[derive(Debug, Clone, Copy)]
enum Slot {
    Output(usize),
    State(usize),
    Value(usize),
}

/// How a sum's terms are stored.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Kind {
    /// `(value index, aligned coefficient)` pairs in `terms[start..end]`.
    Sparse,
    /// One aligned coefficient per value slot in `dense[start..end]`: no indices and no
    /// bounds checks in the loop (dense state-space rows).
    Dense,
    /// `i128` pairs in `wide_terms[start..end]` (accumulators wider than 64 bits).
    Wide,
}

#[derive(Debug, Clone)]
struct PlanSum {
    start: usize,
    end: usize,
    kind: Kind,
    slot: Slot,
    /// acc_frac - target frac
    shift: i32,
    half: i64,
    lo: i64,
    hi: i64,
    fmt: Format,
    rounding: Rounding,
    overflow: Overflow,
    acc_frac: i32,
}

/// Counts from a run: samples and overflow (saturation or wrap) events per sum.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct RunStats {
    /// Samples stepped since the last reset.
    pub samples: u64,
    /// Per sum (design order): how often its rounded value left the target format
    /// (saturated or wrapped, by the sum's overflow mode).
    pub overflow_events: Vec<u64>,
}

impl RunStats {
    /// All overflow events.
    pub fn total_overflows(&self) -> u64 {
        self.overflow_events.iter().sum()
    }
}

/// Executes a design sample by sample on raw codes.
#[derive(Debug, Clone)]
pub struct Simulator {
    n_in: usize,
    n_out: usize,
    n_state: usize,
    in_fmt: Vec<Format>,
    sums: Vec<PlanSum>,
    terms: Vec<(usize, i64)>,
    dense: Vec<i64>,
    wide_terms: Vec<(usize, i128)>,
    /// inputs | states | signals
    vals: Vec<i64>,
    next: Vec<i64>,
    stats: RunStats,
}

impl Simulator {
    /// Compiles a design (validating it first).
    pub fn new(design: &Design) -> Result<Simulator, ModelError> {
        design.validate()?;
        let n_in = design.inputs.len();
        let n_state = design.states.len();
        let n_vals = n_in + n_state + design.signals.len();
        let index = |op: Operand| match op {
            Operand::Input(i) => i,
            Operand::State(i) => n_in + i,
            Operand::Signal(i) => n_in + n_state + i,
        };
        let mut sums = Vec::with_capacity(design.sums.len());
        let mut terms = Vec::new();
        let mut dense = Vec::new();
        let mut wide_terms = Vec::new();
        for (si, s) in design.sums.iter().enumerate() {
            let kind = if s.acc_width > 64 {
                Kind::Wide
            } else if 2 * s.terms.len() >= n_vals {
                Kind::Dense
            } else {
                Kind::Sparse
            };
            let start = match kind {
                Kind::Wide => wide_terms.len(),
                Kind::Sparse => terms.len(),
                Kind::Dense => {
                    dense.resize(dense.len() + n_vals, 0i64);
                    dense.len() - n_vals
                }
            };
            for t in &s.terms {
                let c: i128 = t.coef.map_or(1, |c| design.coefficients[c].raw as i128);
                let tf = design
                    .term_frac(t)
                    .ok_or(ModelError::BadIndex { sum: si })?;
                let shift = (s.acc_frac - tf) as u32;
                // validate() proved |c << shift| * max|operand| fits the accumulator and
                // every format holds a code of magnitude >= 1, so this cannot overflow;
                // nor can two terms on one operand merged into a dense row.
                let cs = c << shift;
                match kind {
                    Kind::Wide => wide_terms.push((index(t.operand), cs)),
                    Kind::Sparse => terms.push((index(t.operand), cs as i64)),
                    Kind::Dense => dense[start + index(t.operand)] += cs as i64,
                }
            }
            let end = match kind {
                Kind::Wide => wide_terms.len(),
                Kind::Sparse => terms.len(),
                Kind::Dense => start + n_vals,
            };
            let fmt = design
                .target_format(s.target)
                .ok_or(ModelError::BadIndex { sum: si })?;
            let shift = s.acc_frac - fmt.frac;
            // Only used on the i64 path, where the bound (which includes it) fits 64 bits.
            let half = if shift > 0 && shift < 64 && s.rounding == Rounding::Nearest {
                1i64 << (shift - 1)
            } else {
                0
            };
            let slot = match s.target {
                Target::Output(i) => Slot::Output(i),
                Target::State(i) => Slot::State(i),
                Target::Signal(i) => Slot::Value(n_in + n_state + i),
            };
            sums.push(PlanSum {
                start,
                end,
                kind,
                slot,
                shift,
                half,
                lo: fmt.min_raw() as i64,
                hi: fmt.max_raw() as i64,
                fmt,
                rounding: s.rounding,
                overflow: s.overflow,
                acc_frac: s.acc_frac,
            });
        }
        Ok(Simulator {
            n_in,
            n_out: design.outputs.len(),
            n_state,
            in_fmt: design.inputs.iter().map(|p| p.format).collect(),
            stats: RunStats {
                samples: 0,
                overflow_events: vec![0; sums.len()],
            },
            sums,
            terms,
            dense,
            wide_terms,
            vals: vec![0; n_vals],
            next: vec![0; n_state],
        })
    }

    /// Number of inputs.
    pub fn n_inputs(&self) -> usize {
        self.n_in
    }

    /// Number of outputs.
    pub fn n_outputs(&self) -> usize {
        self.n_out
    }

    /// Back to the zero state; counters cleared.
    pub fn reset(&mut self) {
        self.vals.iter_mut().for_each(|v| *v = 0);
        self.next.iter_mut().for_each(|v| *v = 0);
        self.stats.samples = 0;
        self.stats.overflow_events.iter_mut().for_each(|v| *v = 0);
    }

    /// Current state codes.
    pub fn state(&self) -> &[i64] {
        &self.vals[self.n_in..self.n_in + self.n_state]
    }

    /// Counters since the last reset.
    pub fn stats(&self) -> &RunStats {
        &self.stats
    }

    /// One sample: `inputs` (one raw code per input port) to `outputs` (one per output).
    pub fn step(&mut self, inputs: &[i64], outputs: &mut [i64]) -> Result<(), ModelError> {
        if inputs.len() != self.n_in || outputs.len() != self.n_out {
            return Err(ModelError::InputCount {
                expected: self.n_in,
            });
        }
        self.check_inputs(inputs)?;
        self.vals[..self.n_in].copy_from_slice(inputs);
        self.step_loaded(outputs);
        Ok(())
    }

    fn check_inputs(&self, row: &[i64]) -> Result<(), ModelError> {
        for (i, (&x, f)) in row.iter().zip(&self.in_fmt).enumerate() {
            if !f.contains(x as i128) {
                return Err(ModelError::InputOutOfRange { input: i });
            }
        }
        Ok(())
    }

    #[inline]
    fn step_loaded(&mut self, outputs: &mut [i64]) {
        for (si, p) in self.sums.iter().enumerate() {
            let (v, overflowed) = match p.kind {
                Kind::Dense => {
                    let acc: i64 = self.dense[p.start..p.end]
                        .iter()
                        .zip(&self.vals)
                        .map(|(c, v)| c * v)
                        .sum();
                    finish64(p, acc)
                }
                Kind::Sparse => {
                    let mut acc = 0i64;
                    for &(src, c) in &self.terms[p.start..p.end] {
                        acc += c * self.vals[src];
                    }
                    finish64(p, acc)
                }
                Kind::Wide => {
                    let mut acc: i128 = 0;
                    for &(src, c) in &self.wide_terms[p.start..p.end] {
                        acc += c * self.vals[src] as i128;
                    }
                    let q = quantize(acc, p.acc_frac, p.fmt, p.rounding, p.overflow);
                    (q.raw as i64, q.overflowed)
                }
            };
            if overflowed {
                self.stats.overflow_events[si] += 1;
            }
            match p.slot {
                Slot::Output(i) => outputs[i] = v,
                Slot::State(i) => self.next[i] = v,
                Slot::Value(i) => self.vals[i] = v,
            }
        }
        let n_in = self.n_in;
        self.vals[n_in..n_in + self.n_state].copy_from_slice(&self.next);
        self.stats.samples += 1;
    }

    /// Runs many samples: `inputs` is row-major (`samples x n_inputs`); returns the
    /// outputs row-major (`samples x n_outputs`). Every input code is range-checked first.
    pub fn run(&mut self, inputs: &[i64]) -> Result<Vec<i64>, ModelError> {
        if self.n_in == 0 || !inputs.len().is_multiple_of(self.n_in) {
            return Err(ModelError::InputCount {
                expected: self.n_in,
            });
        }
        for row in inputs.chunks_exact(self.n_in) {
            self.check_inputs(row)?;
        }
        let n = inputs.len() / self.n_in;
        let n_out = self.n_out;
        let mut out = vec![0i64; n * n_out];
        if n_out == 0 || n == 0 {
            return Ok(out);
        }
        let all_dense = self.sums.iter().all(|p| p.kind == Kind::Dense);
        macro_rules! fixed {
            ($($w:literal)*) => {
                match self.vals.len() {
                    $($w if all_dense => self.run_fixed::<$w>(inputs, &mut out),)*
                    _ => self.run_general(inputs, &mut out),
                }
            };
        }
        fixed!(1 2 3 4 5 6 7 8 9 10 11 12 13 14 15 16 17 18 19 20 21 22 23 24);
        Ok(out)
    }

    fn run_general(&mut self, inputs: &[i64], out: &mut [i64]) {
        for (row, orow) in inputs
            .chunks_exact(self.n_in)
            .zip(out.chunks_exact_mut(self.n_out))
        {
            self.vals[..self.n_in].copy_from_slice(row);
            self.step_loaded(orow);
        }
    }

    /// The same computation as [`Self::step_loaded`] for designs whose sums are all dense
    /// rows over `W` values: fixed-size arrays let the compiler unroll the dot products
    /// (the speed of a loop written by hand for the design).
    fn run_fixed<const W: usize>(&mut self, inputs: &[i64], out: &mut [i64]) {
        let rows: Vec<[i64; W]> = self
            .dense
            .chunks_exact(W)
            .map(|c| <[i64; W]>::try_from(c).expect("dense rows have W entries"))
            .collect();
        let (n_in, n_state) = (self.n_in, self.n_state);
        let mut vals = [0i64; W];
        vals.copy_from_slice(&self.vals);
        let mut next = [0i64; W];
        for (row, orow) in inputs
            .chunks_exact(n_in)
            .zip(out.chunks_exact_mut(self.n_out))
        {
            vals[..n_in].copy_from_slice(row);
            for (si, (p, r)) in self.sums.iter().zip(&rows).enumerate() {
                let mut acc = 0i64;
                for k in 0..W {
                    acc += r[k] * vals[k];
                }
                let (v, overflowed) = finish64(p, acc);
                if overflowed {
                    self.stats.overflow_events[si] += 1;
                }
                match p.slot {
                    Slot::Output(i) => orow[i] = v,
                    Slot::State(i) => next[i] = v,
                    Slot::Value(i) => vals[i] = v,
                }
            }
            vals[n_in..n_in + n_state].copy_from_slice(&next[..n_state]);
        }
        self.stats.samples += (inputs.len() / n_in) as u64;
        self.vals.copy_from_slice(&vals);
        self.next.copy_from_slice(&next[..n_state]);
    }
}

/// Quantizes a 64-bit exact sum (fast path; falls back to the general rule).
#[inline(always)]
fn finish64(p: &PlanSum, acc: i64) -> (i64, bool) {
    if p.shift > 0 {
        // The accumulator bound includes the rounding constant: the add cannot overflow.
        // A floor shift of 63 or more bits leaves the sign (0 or -1).
        let r = (acc + p.half) >> p.shift.min(63);
        if r >= p.lo && r <= p.hi {
            (r, false)
        } else {
            let (v, _) = match p.overflow {
                Overflow::Saturate => p.fmt.saturate(r as i128),
                Overflow::Wrap => p.fmt.wrap(r as i128),
            };
            (v as i64, true)
        }
    } else {
        let q = quantize(acc as i128, p.acc_frac, p.fmt, p.rounding, p.overflow);
        (q.raw as i64, q.overflowed)
    }
}
