//! The folded (time-multiplexed) architecture: a static schedule of a design's products on
//! a few shared multiply-accumulate units, and its cycle-by-cycle exact execution.
//!
//! A [`Schedule`] does not change what a design computes: the IR's sums are exact, so the
//! order in which their terms are accumulated is free (FIXED_POINT.md, "Operations"). It
//! only says *when* and *where* each term is computed. [`crate::run_folded`] executes a schedule
//! register by register, the way the emitted hardware does, so that a test can prove, with
//! `==`, that the schedule computes the same integers as [`crate::Simulator`].
//!
//! # Timing of one sample (all backends follow it)
//! The rising edge that accepts a sample (`en` and `ready` high) latches the inputs and
//! starts cycle 0; cycle `c` is the clock period after that edge plus `c` clocks.
//!
//! * An op issued in cycle `c` on unit `u` loads the unit's operand register (the selected
//!   input, state or signal, sign-extended to the unit's operand width) and coefficient
//!   register at the end of cycle `c`; the product register `p = a * b` is loaded at the end
//!   of cycle `c + 1`; the accumulator at the end of cycle `c + 2`: `acc <= p << shift`
//!   for the first op of a sum, `acc + (p << shift)` for the others.
//! * A sum whose last op was issued in cycle `c` is written in cycle `c + 3`
//!   ([`WRITE_DELAY`]): its quantizer reads the unit's accumulator during that cycle and its
//!   target register loads the quantized value at the end of it. A signal so written can be
//!   read by an op issued in any later cycle; a state or an output goes to a shadow register.
//! * A sum without a nonzero term is the constant zero: its target register is never
//!   written (it stays at its reset value, zero).
//! * At the end of the last cycle `cycles - 1` the states load their shadow registers, the
//!   outputs load theirs and `valid` rises; `ready` is high during that cycle (and whenever
//!   idle), so the next sample may be accepted at the same edge: `clocks_per_sample =
//!   cycles` and `latency = cycles + 1`.

use serde::{Deserialize, Serialize};

/// Cycles from the issue of a sum's last op to the cycle in which the sum is written:
/// operand/coefficient register, product register, accumulator.
pub const WRITE_DELAY: u32 = 3;

/// One shared multiply-accumulate unit: the widths of its registers.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MacUnit {
    /// Operand register width (two's complement): the widest operand it multiplies.
    pub operand_width: u32,
    /// Coefficient register width (two's complement): the widest coefficient it uses.
    pub coef_width: u32,
    /// Accumulator width: the widest accumulator among its sums.
    pub acc_width: u32,
}

impl MacUnit {
    /// Width of the product register.
    pub fn product_width(&self) -> u32 {
        self.operand_width + self.coef_width
    }
}

/// One multiply-accumulate: term `term` of sum `sum`, issued in `cycle` on `unit`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Op {
    /// Issue cycle.
    pub cycle: u32,
    /// Unit index.
    pub unit: u32,
    /// Index into `Design::sums`.
    pub sum: u32,
    /// Index into that sum's `terms`.
    pub term: u32,
    /// Left shift of the product into the sum's accumulator LSB.
    pub shift: u32,
    /// First op of its sum (the accumulator is loaded, not added to).
    pub first: bool,
}

/// When and where a sum is written.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Write {
    /// Index into `Design::sums`.
    pub sum: u32,
    /// The unit whose accumulator holds it; `None` for the constant zero (no nonzero term).
    pub unit: Option<u32>,
    /// The cycle in which its quantizer reads the accumulator (0 for a constant).
    pub cycle: u32,
}

/// A folded schedule of a whole sample.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Schedule {
    /// The shared units.
    pub units: Vec<MacUnit>,
    /// Every op, sorted by `(cycle, unit)`.
    pub ops: Vec<Op>,
    /// One write per sum, in sum order.
    pub writes: Vec<Write>,
    /// Clocks per sample: the last cycle commits states and outputs.
    pub cycles: u32,
}

/// Why a schedule does not fit its design.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ScheduleError(pub String);

impl std::fmt::Display for ScheduleError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "invalid schedule: {}", self.0)
    }
}

impl std::error::Error for ScheduleError {}

/// Two's-complement width of a format's values (one more bit when unsigned).
pub fn signed_bits(f: crate::Format) -> u32 {
    f.word + u32::from(!f.signed)
}
