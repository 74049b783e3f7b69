//! The folded schedule against its design: [`Schedule::validate`] checks that a schedule
//! computes every term of the design once, where and when the timing of
//! [`crate::schedule`] allows, and [`run_folded`] executes it cycle by cycle, register by
//! register, the way the emitted hardware does.

use crate::format::quantize;
use crate::ir::{Design, Operand, Target};
use crate::schedule::{signed_bits, Op, Schedule, ScheduleError, Write, WRITE_DELAY};

/// True when a term contributes nothing (its coefficient is exactly zero).
pub fn is_zero_term(d: &Design, sum: usize, term: usize) -> bool {
    matches!(d.sums[sum].terms[term].coef, Some(c) if d.coefficients[c].raw == 0)
}

impl Schedule {
    /// The coefficient raw code an op multiplies by (1 for a weight-one term).
    pub fn op_coef(d: &Design, op: &Op) -> i64 {
        match d.sums[op.sum as usize].terms[op.term as usize].coef {
            Some(c) => d.coefficients[c].raw,
            None => 1,
        }
    }

    /// Checks the schedule against its design: every nonzero term issued exactly once,
    /// one op per unit and cycle, a sum's ops contiguous on one unit with `first` on the
    /// first, shifts and widths as the design needs, signals read only after they are
    /// written, writes where [`WRITE_DELAY`] puts them, and `cycles` covering every write.
    pub fn validate(&self, d: &Design) -> Result<(), ScheduleError> {
        let err = |m: String| Err(ScheduleError(m));
        if self.writes.len() != d.sums.len() {
            return err(format!(
                "{} writes for {} sums",
                self.writes.len(),
                d.sums.len()
            ));
        }
        // Register widths the hardware (and `run_folded`'s 128-bit registers) can hold: a
        // width beyond them would wrap the product width (found by the design_values fuzz
        // target: a coefficient register of 2^32 - 1 bits).
        for (u, unit) in self.units.iter().enumerate() {
            let ok = |w: u32| (1..=crate::ir::MAX_ACC_WIDTH).contains(&w);
            if !ok(unit.operand_width)
                || !ok(unit.coef_width)
                || !ok(unit.acc_width)
                || unit.operand_width + unit.coef_width > crate::ir::MAX_ACC_WIDTH
            {
                return err(format!(
                    "unit {u}: register widths {} x {} -> {} outside 1..={} bits (product \
                     included)",
                    unit.operand_width,
                    unit.coef_width,
                    unit.acc_width,
                    crate::ir::MAX_ACC_WIDTH
                ));
            }
        }
        let mut seen: Vec<Vec<bool>> = d.sums.iter().map(|s| vec![false; s.terms.len()]).collect();
        let mut busy = std::collections::HashSet::new();
        let mut per_sum: Vec<Vec<&Op>> = vec![Vec::new(); d.sums.len()];
        let mut prev: Option<(u32, u32)> = None;
        for op in &self.ops {
            let (s, t, u) = (op.sum as usize, op.term as usize, op.unit as usize);
            if s >= d.sums.len() || t >= d.sums[s].terms.len() || u >= self.units.len() {
                return err(format!("op {op:?} refers to a missing sum, term or unit"));
            }
            if prev.is_some_and(|p| p >= (op.cycle, op.unit)) {
                return err(format!("ops are not sorted by (cycle, unit) at {op:?}"));
            }
            prev = Some((op.cycle, op.unit));
            if !busy.insert((op.cycle, op.unit)) {
                return err(format!("unit {u} issues twice in cycle {}", op.cycle));
            }
            if is_zero_term(d, s, t) {
                return err(format!("op {op:?} multiplies by an exact zero"));
            }
            if std::mem::replace(&mut seen[s][t], true) {
                return err(format!("term {t} of sum {s} is issued twice"));
            }
            let sum = &d.sums[s];
            let term = &sum.terms[t];
            let tf = d.term_frac(term).expect("validated design");
            if op.shift as i64 != (sum.acc_frac - tf) as i64 {
                return err(format!("op {op:?}: shift must be {}", sum.acc_frac - tf));
            }
            let unit = &self.units[u];
            let of = d.operand_format(term.operand).expect("validated design");
            let cw = match term.coef {
                Some(c) => signed_bits(d.coefficients[c].format),
                None => 2,
            };
            if signed_bits(of) > unit.operand_width || cw > unit.coef_width {
                return err(format!("op {op:?} does not fit unit {u}'s registers"));
            }
            if sum.acc_width > unit.acc_width {
                return err(format!("sum {s} is wider than unit {u}'s accumulator"));
            }
            per_sum[s].push(op);
        }
        // Last op per (unit, cycle) ordering: a sum's ops are contiguous on its unit.
        let mut unit_seq: Vec<Vec<&Op>> = vec![Vec::new(); self.units.len()];
        for op in &self.ops {
            unit_seq[op.unit as usize].push(op);
        }
        for seq in &unit_seq {
            let mut done = std::collections::HashSet::new();
            let mut cur: Option<u32> = None;
            for op in seq {
                if cur != Some(op.sum) {
                    if !done.insert(op.sum) {
                        return err(format!(
                            "the ops of sum {} are interleaved with another sum's on their unit",
                            op.sum
                        ));
                    }
                    if !op.first {
                        return err(format!("sum {}: its first op is not marked first", op.sum));
                    }
                    cur = Some(op.sum);
                } else if op.first {
                    return err(format!("sum {}: more than one op marked first", op.sum));
                }
            }
        }
        let mut sig_write = vec![0u32; d.signals.len()];
        for (s, w) in self.writes.iter().enumerate() {
            if w.sum as usize != s {
                return err(format!("write {s} is for sum {}", w.sum));
            }
            for (t, done) in seen[s].iter().enumerate() {
                if !done && !is_zero_term(d, s, t) {
                    return err(format!("term {t} of sum {s} is never issued"));
                }
            }
            let ops = &per_sum[s];
            match (w.unit, ops.is_empty()) {
                (None, true) => {}
                (Some(u), false) => {
                    if ops.iter().any(|o| o.unit != u) {
                        return err(format!("sum {s} is spread over several units"));
                    }
                    let last = ops.iter().map(|o| o.cycle).max().expect("not empty");
                    if w.cycle != last + WRITE_DELAY {
                        return err(format!(
                            "sum {s} must be written in cycle {}",
                            last + WRITE_DELAY
                        ));
                    }
                }
                _ => return err(format!("sum {s}: its write's unit does not match its ops")),
            }
            if w.unit.is_some() && w.cycle + 2 > self.cycles {
                return err(format!(
                    "sum {s} is written in cycle {}, after the commit (cycles {})",
                    w.cycle, self.cycles
                ));
            }
            if let Target::Signal(j) = d.sums[s].target {
                sig_write[j] = w.cycle;
            }
        }
        for op in &self.ops {
            let term = &d.sums[op.sum as usize].terms[op.term as usize];
            if let Operand::Signal(j) = term.operand {
                let wj = d
                    .sums
                    .iter()
                    .position(|x| x.target == Target::Signal(j))
                    .expect("validated");
                if self.writes[wj].unit.is_some() && op.cycle <= sig_write[j] {
                    return err(format!(
                        "op {op:?} reads signal {j} before it is written (cycle {})",
                        sig_write[j]
                    ));
                }
            }
        }
        if self.cycles < 1 {
            return err("a sample needs at least one cycle".into());
        }
        Ok(())
    }
}

/// Sign-extends the low `w` bits of `v` (two's complement wrap to `w` bits).
fn wrap(v: i128, w: u32) -> i128 {
    if w >= 128 {
        v
    } else {
        let s = 128 - w;
        (v << s) >> s
    }
}

/// Executes the folded schedule cycle by cycle, register by register, on a sequence of
/// input rows (raw codes, one row per sample, `inputs.len()` a multiple of the input
/// count), and returns the output rows. Every register wraps to its width as hardware
/// does; the quantizers are [`quantize`]. This is the hardware's behaviour, not the IR's
/// semantics: a test compares it with [`crate::Simulator`] with `==`.
pub fn run_folded(d: &Design, sched: &Schedule, inputs: &[i64]) -> Vec<i64> {
    let ni = d.inputs.len().max(1);
    let mut out = Vec::new();
    let mut x = vec![0i64; d.states.len()];
    let mut sig = vec![0i64; d.signals.len()];
    let nu = sched.units.len();
    let mut by_cycle: Vec<Vec<&Op>> = vec![Vec::new(); sched.cycles as usize];
    for op in &sched.ops {
        by_cycle[op.cycle as usize].push(op);
    }
    let mut writes_at: Vec<Vec<&Write>> = vec![Vec::new(); sched.cycles as usize];
    for w in &sched.writes {
        if w.unit.is_some() {
            writes_at[w.cycle as usize].push(w);
        }
    }
    for row in inputs.chunks(ni).take(inputs.len() / ni) {
        let in_r: Vec<i64> = row.to_vec();
        let mut x_next = vec![0i64; d.states.len()];
        let mut y_next = vec![0i64; d.outputs.len()];
        // (a, b, op) registers, (p, op) registers, accumulators.
        let mut ab: Vec<Option<(i128, i128, Op)>> = vec![None; nu];
        let mut pr: Vec<Option<(i128, Op)>> = vec![None; nu];
        let mut acc = vec![0i128; nu];
        for c in 0..sched.cycles as usize {
            // Quantizers read the accumulators during this cycle.
            let mut loads = Vec::new();
            for w in &writes_at[c] {
                let s = &d.sums[w.sum as usize];
                let u = w.unit.expect("filtered") as usize;
                let v = wrap(acc[u], s.acc_width);
                let tf = d.target_format(s.target).expect("validated");
                let q = quantize(v, s.acc_frac, tf, s.rounding, s.overflow).raw as i64;
                loads.push((s.target, q));
            }
            // Next register values (end of this cycle).
            let mut next_ab = vec![None; nu];
            for op in &by_cycle[c] {
                let term = &d.sums[op.sum as usize].terms[op.term as usize];
                let v = match term.operand {
                    Operand::Input(i) => in_r[i],
                    Operand::State(i) => x[i],
                    Operand::Signal(i) => sig[i],
                } as i128;
                let u = &sched.units[op.unit as usize];
                next_ab[op.unit as usize] = Some((
                    wrap(v, u.operand_width),
                    wrap(Schedule::op_coef(d, op) as i128, u.coef_width),
                    **op,
                ));
            }
            let mut next_pr = vec![None; nu];
            for (k, r) in ab.iter().enumerate() {
                if let Some((a, b, op)) = r {
                    next_pr[k] = Some((
                        wrap(a.wrapping_mul(*b), sched.units[k].product_width()),
                        *op,
                    ));
                }
            }
            for (k, r) in pr.iter().enumerate() {
                if let Some((p, op)) = r {
                    let w = sched.units[k].acc_width;
                    let sh = wrap(p.wrapping_shl(op.shift), w);
                    acc[k] = if op.first {
                        sh
                    } else {
                        wrap(acc[k].wrapping_add(sh), w)
                    };
                }
            }
            ab = next_ab;
            pr = next_pr;
            for (t, q) in loads {
                match t {
                    Target::Signal(j) => sig[j] = q,
                    Target::State(j) => x_next[j] = q,
                    Target::Output(j) => y_next[j] = q,
                }
            }
        }
        x = x_next;
        out.extend_from_slice(&y_next);
    }
    out
}
