//! # qforge-model: the meaning of every bit
//!
//! The datapath IR of a quantized filter ([`Design`]), the fixed-point formats it is built
//! from ([`Format`]) and its exact, integer-only execution: the [`Simulator`] (the reference,
//! with overflow counters) and the [`Compiled`] program (the same integers, specialized for
//! speed, one channel or a [`CompiledBank`] of many). The semantics are
//! `docs/FIXED_POINT.md`; every backend qforge emits computes exactly what this crate computes.
//!
//! ```
//! use qforge_model::{Format, Rounding, Overflow, quantize};
//! let q = quantize(5, 1, Format::s(4, 0), Rounding::Nearest, Overflow::Wrap);
//! assert_eq!(q.raw, 3); // 2.5 rounds half up to 3
//! ```

pub mod bench6;
pub mod compiled;
pub mod folded;
pub mod format;
pub mod ir;
pub mod schedule;
pub mod sim;
pub mod typed;

pub use compiled::{Compiled, CompiledBank};
pub use folded::run_folded;
pub use format::{quantize, Format, Overflow, Quantized, Rounding};
pub use ir::{Coefficient, Design, Operand, Port, Register, Sum, Target, Term, FORMAT_VERSION};
pub use schedule::{MacUnit, Op, Schedule, Write};
pub use sim::{RunStats, Simulator};

use std::fmt;

/// Errors of the model: small, `Copy`, naming the offending parameter.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ModelError {
    /// A format string does not match `^[su]\d+\.-?\d+$`.
    BadFormatString,
    /// A word length outside `1..=64`.
    BadWordLength {
        /// The offending word length.
        word: u32,
    },
    /// A real value is NaN or infinite.
    NonFinite,
    /// A sum's accumulator would need more than 128 bits.
    AccumulatorTooWide {
        /// Index of the sum in `Design::sums`.
        sum: usize,
        /// Bits it would need.
        bits: u32,
    },
    /// A sum's stored accumulator is narrower than its exact bound.
    AccumulatorTooNarrow {
        /// Index of the sum.
        sum: usize,
        /// Bits stored in the design.
        stored: u32,
        /// Bits the interval bound needs.
        needed: u32,
    },
    /// A term's fraction bits are finer than its sum's accumulator LSB.
    TermFinerThanAccumulator {
        /// Index of the sum.
        sum: usize,
        /// Index of the term.
        term: usize,
    },
    /// An operand, coefficient or target index is out of range.
    BadIndex {
        /// Index of the sum.
        sum: usize,
    },
    /// A signal is read before the sum that writes it, or written twice.
    SignalOrder {
        /// Index of the sum.
        sum: usize,
    },
    /// An output or state is never written, or written twice.
    TargetCoverage {
        /// Index of the output or state (see the message).
        index: usize,
        /// `true` for a state, `false` for an output.
        state: bool,
    },
    /// A coefficient's raw code does not fit its format.
    CoefficientOutOfRange {
        /// Index of the coefficient.
        coefficient: usize,
    },
    /// An input code does not fit its port's format.
    InputOutOfRange {
        /// Index of the input.
        input: usize,
    },
    /// The wrong number of inputs was given to `step`.
    InputCount {
        /// Expected number of inputs.
        expected: usize,
    },
    /// A `fixed` type's layout (signedness, bits, fraction bits) differs from the format.
    TypeLayoutMismatch,
    /// The folded schedule does not fit the design (see `Schedule::validate` for why), or
    /// `latency` / `clocks_per_sample` do not match the architecture.
    BadSchedule,
    /// The wrong number of output slots was given (the frame's samples times the outputs).
    OutputCount {
        /// Expected number of output codes.
        expected: usize,
    },
    /// An unsigned 64-bit format: its codes do not fit the `i64` raw codes of the model.
    UnsignedWord64,
    /// More value slots (inputs, states, signals, next states, outputs) than the compiled
    /// model holds ([`compiled::MAX_SLOTS`]).
    TooManyValues {
        /// Slots the design needs.
        values: usize,
    },
    /// A design without inputs or without outputs (nothing to compute, and no backend can
    /// emit a port list that is empty).
    NoPorts,
    /// The design's `format_version` is not one this crate reads.
    UnsupportedVersion {
        /// The version found.
        found: u32,
    },
}

impl fmt::Display for ModelError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match *self {
            ModelError::BadFormatString => write!(
                f,
                "not a format string: expected s<word>.<frac> or u<word>.<frac>, e.g. s16.15"
            ),
            ModelError::BadWordLength { word } => {
                write!(f, "word length {word} is outside 1..=64")
            }
            ModelError::NonFinite => write!(f, "value is not finite"),
            ModelError::AccumulatorTooWide { sum, bits } => {
                write!(f, "sum {sum} needs a {bits}-bit accumulator; at most 128 bits are supported")
            }
            ModelError::AccumulatorTooNarrow { sum, stored, needed } => write!(
                f,
                "sum {sum} stores a {stored}-bit accumulator but its exact bound needs {needed} bits"
            ),
            ModelError::TermFinerThanAccumulator { sum, term } => write!(
                f,
                "term {term} of sum {sum} has more fraction bits than the accumulator"
            ),
            ModelError::BadIndex { sum } => write!(f, "sum {sum} refers to a missing port, state, signal or coefficient"),
            ModelError::SignalOrder { sum } => {
                write!(f, "sum {sum} reads a signal before it is written, or writes one twice")
            }
            ModelError::TargetCoverage { index, state } => write!(
                f,
                "{} {index} is not written exactly once",
                if state { "state" } else { "output" }
            ),
            ModelError::CoefficientOutOfRange { coefficient } => {
                write!(f, "coefficient {coefficient}: raw code does not fit its format")
            }
            ModelError::InputOutOfRange { input } => {
                write!(f, "input {input}: raw code does not fit its format")
            }
            ModelError::TypeLayoutMismatch => {
                write!(f, "the fixed-point type's layout differs from the port's format")
            }
            ModelError::BadSchedule => write!(
                f,
                "the folded schedule does not fit the design, or latency / clocks_per_sample do not match the architecture"
            ),
            ModelError::InputCount { expected } => write!(f, "expected {expected} input codes"),
            ModelError::OutputCount { expected } => {
                write!(f, "expected room for {expected} output codes")
            }
            ModelError::UnsignedWord64 => write!(
                f,
                "a u64 format: its raw codes do not fit the model's i64 codes (use at most 63 unsigned bits)"
            ),
            ModelError::TooManyValues { values } => write!(
                f,
                "the design has {values} value slots; the compiled model holds at most {}",
                compiled::MAX_SLOTS
            ),
            ModelError::NoPorts => write!(
                f,
                "a design needs at least one input and one output port"
            ),
            ModelError::UnsupportedVersion { found } => write!(
                f,
                "design format_version {found} is not supported (this qforge reads {})",
                ir::FORMAT_VERSION
            ),
        }
    }
}

impl std::error::Error for ModelError {}
