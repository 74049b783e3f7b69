//! The datapath IR: one serializable description (`design.json`) of a quantized filter.
//!
//! A [`Design`] lists its ports, state registers, intermediate signals and integer
//! coefficients, each with its [`Format`], and the ordered list of exact
//! sums-of-products ([`Sum`]) that compute one sample. Every arithmetic decision is here:
//! the accumulator width and LSB of every sum, its rounding and its overflow handling.
//! Backends render it; none decides anything.
//!
//! # Evaluation of one sample (FIXED_POINT.md, "One sample step")
//! Sums are evaluated in list order. A sum reads inputs (the current sample's codes),
//! states (always the values of the previous sample: all states update together) and
//! signals (written by an earlier sum of the same sample). Its exact value is
//! `sum_i coef_i * operand_i`, each term aligned to the accumulator LSB `2^-acc_frac` by a
//! left shift; the value is then quantized to the target's format with the sum's rounding
//! and overflow. Writing a state sets the state's next value; writing a signal or an output
//! sets it for the rest of the sample.

use crate::format::{Format, Overflow, Rounding};
use crate::ModelError;
use serde::{Deserialize, Serialize};
use std::path::Path;

/// Version of the `design.json` layout this crate reads and writes.
pub const FORMAT_VERSION: u32 = 1;

/// Widest accumulator any backend must support.
pub const MAX_ACC_WIDTH: u32 = 128;

/// A boundary port.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Port {
    /// Port name (the spec's).
    pub name: String,
    /// Raw-code format.
    pub format: Format,
}

/// A stored value: a state register or an intermediate signal.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Register {
    /// Identifier, unique in the design (`x0`, `s1_w`, ...).
    pub name: String,
    /// Format of the stored code.
    pub format: Format,
    /// Why this format: the evidence (L1 bound, noise gain, guard bits).
    #[serde(default)]
    pub note: String,
}

/// An integer coefficient.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Coefficient {
    /// Identifier (`a0_1`, `b2_0`, ...).
    pub name: String,
    /// Raw code; the coefficient is `raw * 2^-format.frac`.
    pub raw: i64,
    /// Format; `raw` fits it.
    pub format: Format,
    /// The float value it approximates (documentation; never used by the bit-true path).
    pub value: f64,
}

impl Coefficient {
    /// The exact real value of the quantized coefficient.
    pub fn quantized_value(&self) -> f64 {
        self.format.to_real(self.raw)
    }
}

/// What a term multiplies, or what a sum writes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Operand {
    /// Input port `i` (this sample's code).
    Input(usize),
    /// State register `i` (previous sample's value).
    State(usize),
    /// Signal `i` (written earlier in this sample).
    Signal(usize),
}

/// Where a sum's quantized result goes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Target {
    /// Output port `i`.
    Output(usize),
    /// Next value of state `i`.
    State(usize),
    /// Signal `i`.
    Signal(usize),
}

/// One product `coefficient * operand` (or the operand alone, weight one).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Term {
    /// Index into `Design::coefficients`; `None` is an exact weight of one.
    pub coef: Option<usize>,
    /// The multiplied value.
    pub operand: Operand,
}

/// An exact sum of products and its quantization.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Sum {
    /// What it writes.
    pub target: Target,
    /// Its terms (may be empty: the value zero).
    pub terms: Vec<Term>,
    /// Accumulator width in bits (two's complement); at least [`Design::required_acc_width`].
    pub acc_width: u32,
    /// Accumulator fraction bits: its LSB weighs `2^-acc_frac`; no finer than any term.
    pub acc_frac: i32,
    /// Rounding when bits are dropped.
    pub rounding: Rounding,
    /// Overflow handling to the target's word.
    pub overflow: Overflow,
    /// Why (evidence for the chosen formats), for reports and comments.
    #[serde(default)]
    pub note: String,
}

/// A quantized filter: the whole datapath.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Design {
    /// Layout version, [`FORMAT_VERSION`].
    pub format_version: u32,
    /// Filter name (HDL entity, C prefix).
    pub name: String,
    /// What generated it, e.g. `qforge 0.1.0`.
    pub generator: String,
    /// Sample rate, Hz (documentation).
    pub sample_rate_hz: f64,
    /// Name of the realization (structure) the datapath implements.
    pub realization: String,
    /// Input ports, in spec order.
    pub inputs: Vec<Port>,
    /// Output ports, in spec order.
    pub outputs: Vec<Port>,
    /// State registers.
    pub states: Vec<Register>,
    /// Intermediate signals (quantized wires inside one sample).
    #[serde(default)]
    pub signals: Vec<Register>,
    /// Coefficients.
    pub coefficients: Vec<Coefficient>,
    /// The sums, in evaluation order.
    pub sums: Vec<Sum>,
    /// Hardware latency in clocks (FIXED_POINT.md, "Hardware interface").
    pub latency: u32,
    /// Fewest clocks between two accepted samples.
    pub clocks_per_sample: u32,
    /// The folded architecture's schedule; `None` for the parallel datapath (one sample
    /// per clock, latency 1).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub schedule: Option<crate::schedule::Schedule>,
}

/// Signed width (bits) needed to hold every integer in `[lo, hi]`.
pub fn signed_width(lo: i128, hi: i128) -> u32 {
    let need = |v: i128| -> u32 {
        // bits b such that -2^(b-1) <= v <= 2^(b-1) - 1
        if v >= 0 {
            129 - v.leading_zeros()
        } else {
            129 - (!v).leading_zeros()
        }
    };
    need(lo).max(need(hi)).max(1)
}

impl Design {
    /// The architecture's name: `parallel` or `folded`.
    pub fn architecture(&self) -> &'static str {
        if self.schedule.is_some() {
            "folded"
        } else {
            "parallel"
        }
    }

    /// Reads and validates a `design.json`.
    pub fn load(path: &Path) -> Result<Design, LoadError> {
        let text = std::fs::read_to_string(path).map_err(LoadError::Io)?;
        Design::from_json(&text)
    }

    /// Parses and validates a design from JSON text.
    pub fn from_json(text: &str) -> Result<Design, LoadError> {
        let d: Design = serde_json::from_str(text).map_err(LoadError::Json)?;
        d.validate().map_err(LoadError::Invalid)?;
        Ok(d)
    }

    /// Deterministic, pretty JSON (byte-identical for equal designs), ending in a newline.
    pub fn to_json(&self) -> String {
        let mut s = serde_json::to_string_pretty(self).expect("a Design always serializes");
        s.push('\n');
        s
    }

    /// Format of an operand.
    pub fn operand_format(&self, op: Operand) -> Option<Format> {
        match op {
            Operand::Input(i) => self.inputs.get(i).map(|p| p.format),
            Operand::State(i) => self.states.get(i).map(|r| r.format),
            Operand::Signal(i) => self.signals.get(i).map(|r| r.format),
        }
    }

    /// Format of a target.
    pub fn target_format(&self, t: Target) -> Option<Format> {
        match t {
            Target::Output(i) => self.outputs.get(i).map(|p| p.format),
            Target::State(i) => self.states.get(i).map(|r| r.format),
            Target::Signal(i) => self.signals.get(i).map(|r| r.format),
        }
    }

    /// Fraction bits of a term's exact product.
    pub fn term_frac(&self, t: &Term) -> Option<i32> {
        let of = self.operand_format(t.operand)?.frac;
        match t.coef {
            None => Some(of),
            Some(c) => Some(self.coefficients.get(c)?.format.frac + of),
        }
    }

    /// The exact interval `[lo, hi]` (in accumulator LSBs) a sum can take over every
    /// operand value its formats allow, including the rounding constant. `None` when it
    /// does not fit `i128` or an index is bad.
    pub fn sum_interval(&self, sum: &Sum) -> Option<(i128, i128)> {
        let mut lo: i128 = 0;
        let mut hi: i128 = 0;
        for t in &sum.terms {
            let of = self.operand_format(t.operand)?;
            let c: i128 = match t.coef {
                None => 1,
                Some(ci) => self.coefficients.get(ci)?.raw as i128,
            };
            let shift = sum.acc_frac.checked_sub(self.term_frac(t)?)?;
            if !(0..127).contains(&shift) {
                return None;
            }
            let p1 = c.checked_mul(of.min_raw())?;
            let p2 = c.checked_mul(of.max_raw())?;
            let (plo, phi) = (p1.min(p2), p1.max(p2));
            let m = 1i128.checked_shl(shift as u32)?;
            lo = lo.checked_add(plo.checked_mul(m)?)?;
            hi = hi.checked_add(phi.checked_mul(m)?)?;
        }
        let tf = self.target_format(sum.target)?;
        let s = sum.acc_frac - tf.frac;
        if s > 0 && sum.rounding == Rounding::Nearest {
            if s > 126 {
                return None;
            }
            hi = hi.checked_add(1i128 << (s - 1))?;
        }
        Some((lo, hi))
    }

    /// The accumulator width a sum needs at least: the signed width of its interval bound
    /// (rounding constant included). `None` beyond 128 bits.
    pub fn required_acc_width(&self, sum: &Sum) -> Option<u32> {
        let (lo, hi) = self.sum_interval(sum)?;
        let w = signed_width(lo, hi);
        (w <= MAX_ACC_WIDTH).then_some(w)
    }

    /// Checks every structural rule: indices, evaluation order, coverage of outputs and
    /// states, coefficient ranges, and accumulator widths (bound met, at most 128 bits).
    pub fn validate(&self) -> Result<(), ModelError> {
        if self.format_version != FORMAT_VERSION {
            return Err(ModelError::UnsupportedVersion {
                found: self.format_version,
            });
        }
        if self.inputs.is_empty() || self.outputs.is_empty() {
            return Err(ModelError::NoPorts);
        }
        for (i, c) in self.coefficients.iter().enumerate() {
            if !c.format.contains(c.raw as i128) {
                return Err(ModelError::CoefficientOutOfRange { coefficient: i });
            }
        }
        let mut out_written = vec![false; self.outputs.len()];
        let mut state_written = vec![false; self.states.len()];
        let mut sig_written = vec![false; self.signals.len()];
        for (si, sum) in self.sums.iter().enumerate() {
            for (ti, t) in sum.terms.iter().enumerate() {
                if self.operand_format(t.operand).is_none() {
                    return Err(ModelError::BadIndex { sum: si });
                }
                if let Some(c) = t.coef {
                    if c >= self.coefficients.len() {
                        return Err(ModelError::BadIndex { sum: si });
                    }
                }
                if let Operand::Signal(k) = t.operand {
                    if !sig_written[k] {
                        return Err(ModelError::SignalOrder { sum: si });
                    }
                }
                let tf = self.term_frac(t).ok_or(ModelError::BadIndex { sum: si })?;
                if tf > sum.acc_frac {
                    return Err(ModelError::TermFinerThanAccumulator { sum: si, term: ti });
                }
            }
            let slot = match sum.target {
                Target::Output(i) => out_written.get_mut(i),
                Target::State(i) => state_written.get_mut(i),
                Target::Signal(i) => sig_written.get_mut(i),
            };
            match slot {
                None => return Err(ModelError::BadIndex { sum: si }),
                Some(w) if *w => {
                    return Err(match sum.target {
                        Target::Signal(_) => ModelError::SignalOrder { sum: si },
                        Target::State(i) => ModelError::TargetCoverage {
                            index: i,
                            state: true,
                        },
                        Target::Output(i) => ModelError::TargetCoverage {
                            index: i,
                            state: false,
                        },
                    })
                }
                Some(w) => *w = true,
            }
            let needed = match self.sum_interval(sum) {
                Some((lo, hi)) => signed_width(lo, hi),
                None => {
                    return Err(ModelError::AccumulatorTooWide {
                        sum: si,
                        bits: MAX_ACC_WIDTH + 1,
                    })
                }
            };
            if needed > MAX_ACC_WIDTH {
                return Err(ModelError::AccumulatorTooWide {
                    sum: si,
                    bits: needed,
                });
            }
            if sum.acc_width < needed {
                return Err(ModelError::AccumulatorTooNarrow {
                    sum: si,
                    stored: sum.acc_width,
                    needed,
                });
            }
            if sum.acc_width > MAX_ACC_WIDTH {
                return Err(ModelError::AccumulatorTooWide {
                    sum: si,
                    bits: sum.acc_width,
                });
            }
        }
        if let Some(i) = out_written.iter().position(|w| !w) {
            return Err(ModelError::TargetCoverage {
                index: i,
                state: false,
            });
        }
        if let Some(i) = state_written.iter().position(|w| !w) {
            return Err(ModelError::TargetCoverage {
                index: i,
                state: true,
            });
        }
        match &self.schedule {
            None if self.latency != 1 || self.clocks_per_sample != 1 => {
                Err(ModelError::BadSchedule)
            }
            Some(s)
                if s.validate(self).is_err()
                    || self.clocks_per_sample != s.cycles
                    || self.latency != s.cycles + 1 =>
            {
                Err(ModelError::BadSchedule)
            }
            _ => Ok(()),
        }
    }
}

/// Why a `design.json` could not be loaded.
#[derive(Debug)]
pub enum LoadError {
    /// Reading the file failed.
    Io(std::io::Error),
    /// The JSON does not match the layout.
    Json(serde_json::Error),
    /// The layout is valid but the design breaks a rule.
    Invalid(ModelError),
}

impl std::fmt::Display for LoadError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            LoadError::Io(e) => write!(f, "{e}"),
            LoadError::Json(e) => write!(f, "not a qforge design.json: {e}"),
            LoadError::Invalid(e) => write!(f, "invalid design: {e}"),
        }
    }
}

impl std::error::Error for LoadError {}
