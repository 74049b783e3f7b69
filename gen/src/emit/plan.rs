//! The emit plan: every width, alignment, constant and overflow decision of a design's
//! code, computed once from the IR ([`qforge_model::Design`]) and shared by every backend.
//!
//! A backend's view only names the plan's items its language's way; the templates loop
//! and substitute. So the Verilog, VHDL, C and any later backend cannot disagree on an
//! intermediate width: there is one [`QuantPlan`] per sum, one [`UnitPlan`] per shared
//! multiply-accumulate unit. Reasons that the templates print beside a width are kept
//! here as data (the interval the accumulator needs, the bits a shift drops).
//!
//! The quantizer (FIXED_POINT.md "quantize") is planned as:
//! * `dropped > 0`: add the rounding constant `2^(dropped-1)` for `nearest` (the IR's
//!   accumulator width includes it), then an arithmetic right shift by
//!   `min(dropped, acc_width - 1)` (a longer floor shift leaves only the sign either way);
//!   the value stays `acc_width` bits;
//! * `dropped < 0`: an exact left shift by `min(-dropped, word + 1)`: shifting further
//!   changes neither the low `word` bits (zero) nor the saturation decision (any nonzero
//!   value is out of range), and keeps the intermediate narrow;
//! * then the value (`width` bits, two's complement) is fitted to the target word: wrap
//!   keeps the low bits (or sign-extends a narrower value), saturate compares with the
//!   format's limits, but only with the limits the value can reach at its width.

use crate::error::{Error, Result};
use qforge_model::{
    schedule::signed_bits, Design, Format, Operand, Overflow, Rounding, Schedule, Target,
};

/// The emit plan of one design.
#[derive(Debug, Clone)]
pub struct Plan {
    /// One plan per sum, in IR order.
    pub sums: Vec<SumPlan>,
    /// Per coefficient: a term with a nonzero coefficient uses it.
    pub coef_used: Vec<bool>,
    /// Per coefficient: its width as a two's-complement value (one more bit when unsigned).
    pub coef_bits: Vec<u32>,
    /// Per coefficient: its raw code fits `int32_t` (software backends store it so).
    pub coef_fits_i32: Vec<bool>,
    /// Per coefficient: the name every backend gives it, saying where it belongs
    /// ([`coefficient_names`]).
    pub coef_names: Vec<String>,
    /// What the nonzero terms read.
    pub reads: Reads,
    /// The folded datapath, when the design has a schedule.
    pub folded: Option<FoldPlan>,
}

/// Which operands some term (or op) reads.
#[derive(Debug, Clone, Default)]
pub struct Reads {
    /// Per input port.
    pub inputs: Vec<bool>,
    /// Per state register.
    pub states: Vec<bool>,
    /// Per signal.
    pub signals: Vec<bool>,
}

impl Reads {
    fn new(d: &Design) -> Reads {
        Reads {
            inputs: vec![false; d.inputs.len()],
            states: vec![false; d.states.len()],
            signals: vec![false; d.signals.len()],
        }
    }

    fn mark(&mut self, op: Operand) {
        match op {
            Operand::Input(i) => self.inputs[i] = true,
            Operand::State(i) => self.states[i] = true,
            Operand::Signal(i) => self.signals[i] = true,
        }
    }
}

/// The word class of a software backend's accumulator.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum AccClass {
    /// At most 32 bits.
    W32,
    /// At most 64 bits.
    W64,
    /// At most 128 bits (two words).
    W128,
}

/// One sum: its terms aligned into the accumulator, then its quantizer.
#[derive(Debug, Clone)]
pub struct SumPlan {
    /// Index in the IR.
    pub index: usize,
    /// Where the quantized value goes.
    pub target: Target,
    /// The target's format.
    pub target_format: Format,
    /// Accumulator width (from the IR).
    pub acc_width: u32,
    /// Accumulator LSB weight `2^-acc_frac`.
    pub acc_frac: i32,
    /// Bits the exact sum's interval needs (the reason for `acc_width`).
    pub required_width: u32,
    /// Terms in IR order (a zero coefficient is kept, marked `zero`).
    pub terms: Vec<TermPlan>,
    /// The quantization into the target format.
    pub quant: QuantPlan,
    /// The accumulator's word class in software.
    pub class: AccClass,
}

/// One term of a sum.
#[derive(Debug, Clone)]
pub struct TermPlan {
    /// Index in its sum.
    pub index: usize,
    /// The value it reads.
    pub operand: Operand,
    /// The operand's format.
    pub operand_format: Format,
    /// Its coefficient (`None`: weight one).
    pub coef: Option<usize>,
    /// The coefficient is exactly zero: the term is left out.
    pub zero: bool,
    /// LSB weight of the term's exact value, `2^-frac`.
    pub frac: i32,
    /// Left shift that aligns it to the accumulator LSB.
    pub align: u32,
    /// Width of the term before that shift: `acc_width - align`.
    pub body_width: u32,
    /// The exact product, when there is a coefficient.
    pub product: Option<ProductPlan>,
    /// Both factors fit `int32_t` (a software backend multiplies in 64 bits).
    pub small: bool,
}

/// An exact product of two two's-complement factors.
#[derive(Debug, Clone, Copy)]
pub struct ProductPlan {
    /// The coefficient's width as a signed value.
    pub coef_bits: u32,
    /// The operand's width as a signed value.
    pub operand_bits: u32,
    /// `coef_bits + operand_bits`: every product of such factors fits.
    pub width: u32,
}

/// The shift step of a quantizer.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum QuantStep {
    /// The accumulator LSB is the target's: nothing to shift.
    Exact,
    /// Arithmetic right shift, after adding `half` (rounding to nearest).
    Right {
        /// Shift count (`min(dropped, acc_width - 1)`).
        by: u32,
        /// The rounding constant `2^(dropped-1)`, for `nearest`.
        half: Option<i128>,
    },
    /// Exact left shift.
    Left {
        /// Shift count (`min(-dropped, word + 1)`: enough to decide the overflow).
        by: u32,
        /// The exact shift, `-dropped`.
        exact: u32,
    },
}

impl QuantStep {
    /// Why a left shift is shorter than the exact one (empty otherwise), for a comment.
    pub fn cap_note(&self) -> String {
        match *self {
            QuantStep::Left { by, exact } if by < exact => {
                format!(" (by {by}: enough to decide the overflow)")
            }
            _ => String::new(),
        }
    }
}

/// How a value of one width becomes another.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Fit {
    /// Same width.
    Same,
    /// Sign-extend from `from` to `to` bits.
    Extend {
        /// Source width.
        from: u32,
        /// Result width.
        to: u32,
    },
    /// Keep the low `to` of `from` bits.
    Truncate {
        /// Source width.
        from: u32,
        /// Result width.
        to: u32,
    },
}

impl Fit {
    /// The fit from `from` to `to` bits.
    pub fn new(from: u32, to: u32) -> Fit {
        use std::cmp::Ordering::*;
        match from.cmp(&to) {
            Equal => Fit::Same,
            Less => Fit::Extend { from, to },
            Greater => Fit::Truncate { from, to },
        }
    }
}

/// Overflow handling of a quantizer.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum OverflowPlan {
    /// Keep the low `word` bits (the design proves the value fits, or wants the wrap).
    Wrap,
    /// Clamp to `[min, max]`.
    Saturate {
        /// The largest code; compared only when `check_max` (the value can exceed it).
        max: i128,
        /// The smallest code; compared only when `check_min`.
        min: i128,
        /// The quantized value can exceed `max` at its width.
        check_max: bool,
        /// The quantized value can be below `min` at its width.
        check_min: bool,
        /// For a left shift by `l`: the limits before the shift, `ceil(min / 2^l)` and
        /// `floor(max / 2^l)` (software saturates before shifting).
        pre_shift: Option<(i128, i128)>,
    },
}

/// The quantization of an exact accumulator to its target's format.
#[derive(Debug, Clone, Copy)]
pub struct QuantPlan {
    /// Fraction bits dropped, `acc_frac - target frac` (negative: the target is finer).
    pub dropped: i32,
    /// The shift.
    pub step: QuantStep,
    /// Width of the shifted value, before overflow handling.
    pub width: u32,
    /// From `width` to the target word.
    pub fit: Fit,
    /// Wrap or saturate.
    pub overflow: OverflowPlan,
}

impl QuantPlan {
    /// The quantizer of an `aw`-bit accumulator with LSB `2^-acc_frac` into `tf` (see the
    /// module documentation).
    pub fn new(aw: u32, acc_frac: i32, tf: Format, r: Rounding, o: Overflow) -> QuantPlan {
        let dropped = acc_frac - tf.frac;
        let (step, width) = if dropped > 0 {
            let half = (r == Rounding::Nearest).then(|| 1i128 << (dropped - 1));
            let by = (dropped as u32).min(aw - 1);
            (QuantStep::Right { by, half }, aw)
        } else if dropped < 0 {
            let exact = (-dropped) as u32;
            let by = exact.min(tf.word + 1);
            (QuantStep::Left { by, exact }, aw + by)
        } else {
            (QuantStep::Exact, aw)
        };
        let w = tf.word;
        let overflow = match o {
            Overflow::Wrap => OverflowPlan::Wrap,
            Overflow::Saturate => {
                let pre_shift = match step {
                    QuantStep::Left { by, .. } => Some((
                        -floor_div_pow2(-tf.min_raw(), by),
                        floor_div_pow2(tf.max_raw(), by),
                    )),
                    _ => None,
                };
                OverflowPlan::Saturate {
                    max: tf.max_raw(),
                    min: tf.min_raw(),
                    check_max: if tf.signed { width > w } else { width > w + 1 },
                    check_min: !tf.signed || width > w,
                    pre_shift,
                }
            }
        };
        QuantPlan {
            dropped,
            step,
            width,
            fit: Fit::new(width, w),
            overflow,
        }
    }
}

/// The folded datapath of a design with a schedule.
#[derive(Debug, Clone)]
pub struct FoldPlan {
    /// Clocks per sample.
    pub cycles: u32,
    /// Bits of the step counter (`0..cycles-1`).
    pub step_bits: u32,
    /// The shared units.
    pub units: Vec<UnitPlan>,
    /// The sums written from a unit's accumulator, in schedule order.
    pub writes: Vec<WritePlan>,
    /// Sums with no nonzero term: constant zero, never written.
    pub zero_sums: Vec<usize>,
    /// The coefficients the ops use, in order of first use.
    pub coefs: Vec<usize>,
    /// What the ops read.
    pub reads: Reads,
}

/// One shared multiply-accumulate unit.
#[derive(Debug, Clone)]
pub struct UnitPlan {
    /// Index in the schedule.
    pub index: usize,
    /// Operand register width (the widest operand, two's complement).
    pub operand_width: u32,
    /// Coefficient register width.
    pub coef_width: u32,
    /// Product register width: `operand_width + coef_width`.
    pub product_width: u32,
    /// Accumulator width: the widest accumulator among its sums.
    pub acc_width: u32,
    /// Its distinct product shifts, ascending.
    pub shifts: Vec<u32>,
    /// Bits of an index into `shifts`.
    pub shift_bits: u32,
    /// From the product register to the accumulator width.
    pub product_fit: Fit,
    /// Its ops in schedule order.
    pub ops: Vec<OpPlan>,
    /// The sums it writes.
    pub sums: Vec<usize>,
}

/// One op: a term's product issued on a unit.
#[derive(Debug, Clone)]
pub struct OpPlan {
    /// Position in the schedule's op list.
    pub order: usize,
    /// The unit it issues on.
    pub unit: usize,
    /// Issue cycle.
    pub cycle: u32,
    /// Sum index.
    pub sum: usize,
    /// Term index in the sum.
    pub term: usize,
    /// Left shift of the product to the sum's accumulator LSB.
    pub shift: u32,
    /// Index of `shift` in the unit's shifts.
    pub shift_index: usize,
    /// First op of its sum: the accumulator loads instead of adding.
    pub first: bool,
    /// The operand.
    pub operand: Operand,
    /// Its format.
    pub operand_format: Format,
    /// From the operand (as a signed value) to the operand register.
    pub operand_fit: Fit,
    /// The coefficient (`None`: weight one).
    pub coef: Option<usize>,
    /// From the coefficient (as a signed value) to the coefficient register.
    pub coef_fit: Fit,
}

/// A sum written from its unit's accumulator.
#[derive(Debug, Clone, Copy)]
pub struct WritePlan {
    /// Sum index.
    pub sum: usize,
    /// The unit.
    pub unit: usize,
    /// The write cycle.
    pub cycle: u32,
    /// From the unit's accumulator to the sum's.
    pub acc_fit: Fit,
}

/// Bits of a counter that holds `0..n-1` (at least one).
pub fn counter_bits(n: u32) -> u32 {
    (32 - n.saturating_sub(1).leading_zeros()).max(1)
}

/// `floor(a / 2^l)` for `l >= 0`.
fn floor_div_pow2(a: i128, l: u32) -> i128 {
    if l >= 127 {
        if a < 0 {
            -1
        } else {
            0
        }
    } else {
        a >> l
    }
}

/// Whether a raw code fits `int32_t`.
fn fits_i32(v: i128) -> bool {
    (i128::from(i32::MIN)..=i128::from(i32::MAX)).contains(&v)
}

fn bad(d: &Design, what: &str) -> Error {
    Error::Internal(format!("design `{}`: {what} has a bad index", d.name))
}

impl Plan {
    /// The plan of a design (validated first).
    pub fn new(d: &Design) -> Result<Plan> {
        d.validate()
            .map_err(|e| Error::Internal(format!("design `{}` is invalid: {e}", d.name)))?;
        let coef_bits: Vec<u32> = d
            .coefficients
            .iter()
            .map(|c| signed_bits(c.format))
            .collect();
        let mut coef_used = vec![false; d.coefficients.len()];
        let mut reads = Reads::new(d);
        let mut sums = Vec::with_capacity(d.sums.len());
        for si in 0..d.sums.len() {
            let sp = sum_plan(d, si, &coef_bits)?;
            for t in sp.terms.iter().filter(|t| !t.zero) {
                if let Some(c) = t.coef {
                    coef_used[c] = true;
                }
                reads.mark(t.operand);
            }
            sums.push(sp);
        }
        let folded = match &d.schedule {
            Some(s) => Some(fold_plan(d, s, &sums, &coef_bits)?),
            None => None,
        };
        Ok(Plan {
            sums,
            coef_used,
            coef_fits_i32: d
                .coefficients
                .iter()
                .map(|c| fits_i32(c.raw.into()))
                .collect(),
            coef_bits,
            coef_names: coefficient_names(d),
            reads,
            folded,
        })
    }
}

impl Plan {
    /// The design with its coefficients named as the plan names them ([`coefficient_names`]),
    /// the one every backend renders, so that all of them agree.
    pub fn named(&self, d: &Design) -> Design {
        let mut d = d.clone();
        for (c, n) in d.coefficients.iter_mut().zip(&self.coef_names) {
            c.name.clone_from(n);
        }
        d
    }
}

/// The symbol of a coefficient in software backends: its name with a `k_` prefix (so that
/// a matrix entry `a_1_2` does not read as a variable), unless the name has one already
/// (`k_<target>_<operand>`, [`coefficient_names`]).
pub fn coef_symbol(name: &str) -> String {
    if name.starts_with("k_") {
        name.to_string()
    } else {
        format!("k_{name}")
    }
}

/// The name of an operand in coefficient names: a register's name, `in_<port>`.
fn operand_name(d: &Design, op: Operand) -> Option<String> {
    Some(match op {
        Operand::Input(i) => format!("in_{}", d.inputs.get(i)?.name),
        Operand::State(i) => d.states.get(i)?.name.clone(),
        Operand::Signal(i) => d.signals.get(i)?.name.clone(),
    })
}

/// `(section, k)` of a DF2T cascade register name: `w<s>` is `(s, 0)`, `s<s>_<k>` is
/// `(s, k)` (the names `realize::structures::cascade_datapath` gives).
fn cascade_slot(name: &str) -> Option<(usize, usize)> {
    let num = |t: &str| t.parse::<usize>().ok().filter(|_| !t.starts_with('+'));
    if let Some(sec) = name.strip_prefix('w') {
        return Some((num(sec)?, 0));
    }
    let (sec, k) = name.strip_prefix('s')?.split_once('_')?;
    Some((num(sec)?, num(k)?))
}

/// Whether `name` is a matrix entry name of the IR (`a_1_2`: matrix `a`, row 1, column 2).
fn is_matrix_entry(name: &str) -> bool {
    let mut it = name.split('_');
    matches!(it.next(), Some("a" | "b" | "c" | "d"))
        && it.clone().count() == 2
        && it.all(|t| !t.is_empty() && t.bytes().all(|b| b.is_ascii_digit()))
}

/// The names of the coefficients, saying where each belongs (the same in every backend):
/// - a state-space entry keeps its IR name, matrix and entry (`a_1_2`: row 1, column 2 of
///   `A`);
/// - a DF2T cascade coefficient (registers `w<s>`, `s<s>_<k>`) is `sos<s>_b<k>` (the
///   section's numerator, on the section's input) or `sos<s>_a<k>` (on the section's own
///   output; its value is `-a<k>`, the DF2T sign);
/// - any other is `k_<target>_<operand>`: the coefficient of `<operand>` in the sum that
///   writes `<target>` (register names; ports as `in_<name>` and `out_<name>`).
///
/// A coefficient is named after its first use; a name that would repeat gets `_<index>`.
pub fn coefficient_names(d: &Design) -> Vec<String> {
    let mut first_use: Vec<Option<(Target, Operand)>> = vec![None; d.coefficients.len()];
    for sum in &d.sums {
        for t in &sum.terms {
            if let Some(c) = t.coef.filter(|&c| c < first_use.len()) {
                first_use[c].get_or_insert((sum.target, t.operand));
            }
        }
    }
    let target_name = |t: Target| -> Option<String> {
        Some(match t {
            Target::Output(i) => format!("out_{}", d.outputs.get(i)?.name),
            Target::State(i) => d.states.get(i)?.name.clone(),
            Target::Signal(i) => d.signals.get(i)?.name.clone(),
        })
    };
    let derive = |c: usize| -> Option<String> {
        let ir = &d.coefficients[c].name;
        if is_matrix_entry(ir) {
            return Some(ir.clone());
        }
        let (target, op) = first_use[c]?;
        let (tn, on) = (target_name(target)?, operand_name(d, op)?);
        if let (Some((sec, k)), Target::State(_) | Target::Signal(_)) = (cascade_slot(&tn), target)
        {
            let own = format!("w{sec}");
            let input = if sec == 0 {
                matches!(op, Operand::Input(0))
            } else {
                on == format!("w{}", sec - 1)
            };
            if on == own && k > 0 {
                return Some(format!("sos{sec}_a{k}"));
            }
            if input {
                return Some(format!("sos{sec}_b{k}"));
            }
        }
        Some(format!("k_{tn}_{on}"))
    };
    let mut names: Vec<String> = (0..d.coefficients.len())
        .map(|c| derive(c).unwrap_or_else(|| d.coefficients[c].name.clone()))
        .collect();
    let mut seen = std::collections::HashMap::new();
    for n in &names {
        *seen.entry(n.clone()).or_insert(0usize) += 1;
    }
    for (c, n) in names.iter_mut().enumerate() {
        if seen[n.as_str()] > 1 {
            *n = format!("{n}_{c}");
        }
    }
    names
}

fn sum_plan(d: &Design, si: usize, coef_bits: &[u32]) -> Result<SumPlan> {
    let s = &d.sums[si];
    let tf = d.target_format(s.target).ok_or_else(|| bad(d, "a sum"))?;
    let aw = s.acc_width;
    let mut terms = Vec::with_capacity(s.terms.len());
    for (k, t) in s.terms.iter().enumerate() {
        let of = d
            .operand_format(t.operand)
            .ok_or_else(|| bad(d, "a term"))?;
        let frac = d.term_frac(t).ok_or_else(|| bad(d, "a term"))?;
        let align = (s.acc_frac - frac) as u32;
        let zero = t.coef.is_some_and(|c| d.coefficients[c].raw == 0);
        let product = t.coef.map(|c| ProductPlan {
            coef_bits: coef_bits[c],
            operand_bits: signed_bits(of),
            width: coef_bits[c] + signed_bits(of),
        });
        let small = of.min_raw() >= i128::from(i32::MIN)
            && of.max_raw() <= i128::from(i32::MAX)
            && t.coef
                .is_none_or(|c| fits_i32(d.coefficients[c].raw.into()));
        terms.push(TermPlan {
            index: k,
            operand: t.operand,
            operand_format: of,
            coef: t.coef,
            zero,
            frac,
            align,
            body_width: aw - align,
            product,
            small,
        });
    }
    let class = if aw <= 32 {
        AccClass::W32
    } else if aw <= 64 {
        AccClass::W64
    } else {
        AccClass::W128
    };
    Ok(SumPlan {
        index: si,
        target: s.target,
        target_format: tf,
        acc_width: aw,
        acc_frac: s.acc_frac,
        required_width: d.required_acc_width(s).unwrap_or(aw),
        terms,
        quant: QuantPlan::new(aw, s.acc_frac, tf, s.rounding, s.overflow),
        class,
    })
}

fn fold_plan(d: &Design, s: &Schedule, sums: &[SumPlan], coef_bits: &[u32]) -> Result<FoldPlan> {
    let mut reads = Reads::new(d);
    let mut coefs = Vec::new();
    let mut units = Vec::with_capacity(s.units.len());
    for (u, unit) in s.units.iter().enumerate() {
        let mut shifts: Vec<u32> = s
            .ops
            .iter()
            .filter(|o| o.unit as usize == u)
            .map(|o| o.shift)
            .collect();
        shifts.sort_unstable();
        shifts.dedup();
        let mut ops = Vec::new();
        for (order, op) in s
            .ops
            .iter()
            .enumerate()
            .filter(|(_, o)| o.unit as usize == u)
        {
            let (si, ti) = (op.sum as usize, op.term as usize);
            let t = sums
                .get(si)
                .and_then(|sp| sp.terms.get(ti))
                .ok_or_else(|| bad(d, "an op"))?;
            reads.mark(t.operand);
            if let Some(c) = t.coef {
                if !coefs.contains(&c) {
                    coefs.push(c);
                }
            }
            ops.push(OpPlan {
                order,
                unit: u,
                cycle: op.cycle,
                sum: si,
                term: ti,
                shift: op.shift,
                shift_index: shifts.binary_search(&op.shift).unwrap_or(0),
                first: op.first,
                operand: t.operand,
                operand_format: t.operand_format,
                operand_fit: Fit::new(signed_bits(t.operand_format), unit.operand_width),
                coef: t.coef,
                coef_fit: match t.coef {
                    Some(c) => Fit::new(coef_bits[c], unit.coef_width),
                    None => Fit::Same,
                },
            });
        }
        units.push(UnitPlan {
            index: u,
            operand_width: unit.operand_width,
            coef_width: unit.coef_width,
            product_width: unit.product_width(),
            acc_width: unit.acc_width,
            shift_bits: counter_bits(shifts.len() as u32),
            shifts,
            product_fit: Fit::new(unit.product_width(), unit.acc_width),
            ops,
            sums: s
                .writes
                .iter()
                .filter(|w| w.unit == Some(u as u32))
                .map(|w| w.sum as usize)
                .collect(),
        });
    }
    let mut writes = Vec::new();
    let mut zero_sums = Vec::new();
    for w in &s.writes {
        let si = w.sum as usize;
        let sp = sums.get(si).ok_or_else(|| bad(d, "a write"))?;
        match w.unit {
            Some(u) => {
                let unit = units.get(u as usize).ok_or_else(|| bad(d, "a write"))?;
                writes.push(WritePlan {
                    sum: si,
                    unit: u as usize,
                    cycle: w.cycle,
                    acc_fit: Fit::new(unit.acc_width, sp.acc_width),
                });
            }
            None => zero_sums.push(si),
        }
    }
    Ok(FoldPlan {
        cycles: s.cycles,
        step_bits: counter_bits(s.cycles),
        units,
        writes,
        zero_sums,
        coefs,
        reads,
    })
}

/// A signed machine integer a software backend stores or computes a value in.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub enum Lane {
    /// 8 bits.
    I8,
    /// 16 bits.
    I16,
    /// 32 bits.
    I32,
    /// 64 bits.
    I64,
    /// 128 bits.
    I128,
}

impl Lane {
    /// The narrowest lane of at least `bits` bits (`None` above 128).
    pub fn for_bits(bits: u32) -> Option<Lane> {
        Some(match bits {
            0..=8 => Lane::I8,
            9..=16 => Lane::I16,
            17..=32 => Lane::I32,
            33..=64 => Lane::I64,
            65..=128 => Lane::I128,
            _ => return None,
        })
    }

    /// The narrowest lane holding every code of `f` (`None` above 128 bits).
    pub fn of_format(f: Format) -> Option<Lane> {
        Lane::for_bits(signed_bits(f))
    }

    /// The narrowest lane holding the integer `v`.
    pub fn of_value(v: i128) -> Lane {
        Lane::for_bits(qforge_model::ir::signed_width(v, v)).unwrap_or(Lane::I128)
    }

    /// Its width in bits.
    pub fn bits(self) -> u32 {
        match self {
            Lane::I8 => 8,
            Lane::I16 => 16,
            Lane::I32 => 32,
            Lane::I64 => 64,
            Lane::I128 => 128,
        }
    }
}

impl AccClass {
    /// The signed lane of this word class.
    pub fn lane(self) -> Lane {
        match self {
            AccClass::W32 => Lane::I32,
            AccClass::W64 => Lane::I64,
            AccClass::W128 => Lane::I128,
        }
    }
}

impl QuantPlan {
    /// The lane of the shifted value before overflow handling: the narrowest of 32, 64 or
    /// 128 bits holding `width` bits (a left shift widens the accumulator by `by`).
    pub fn lane(&self) -> Lane {
        Lane::for_bits(self.width)
            .unwrap_or(Lane::I128)
            .max(Lane::I32)
    }
}

/// The lane of a design's raw port codes in software ([`port_lane`]): 32 bits when every
/// port's code fits it, else 64 bits, with the ports that do not fit 32 bits.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct PortLane {
    /// The lane every port code is stored in.
    pub lane: Lane,
    /// `"<port> is <format>"` for each port wider than 32 bits (empty: all fit).
    pub wide: Vec<String>,
}

impl PortLane {
    /// Why the lane was chosen, for a comment, with `narrow` naming the 32-bit type in the
    /// backend's terms (`int32_t`, `32 bits`).
    pub fn why(&self, narrow: &str) -> String {
        if self.wide.is_empty() {
            format!("every port code fits {narrow}")
        } else {
            format!("not every port fits {narrow}: {}", self.wide.join(", "))
        }
    }
}

/// The lane of a design's raw port codes in software: 32 bits when every port's code fits
/// it, else 64 bits. `None` when a port needs more than 64 bits.
pub fn port_lane(d: &Design) -> Option<PortLane> {
    let ports = || d.inputs.iter().chain(&d.outputs);
    if ports().any(|p| signed_bits(p.format) > 64) {
        return None;
    }
    let wide: Vec<String> = ports()
        .filter(|p| signed_bits(p.format) > 32)
        .map(|p| format!("{} is {}", p.name, p.format))
        .collect();
    let lane = if wide.is_empty() {
        Lane::I32
    } else {
        Lane::I64
    };
    Some(PortLane { lane, wide })
}

/// The lane C-like backends store a register or port code in: the narrowest of 32 and 64
/// bits holding every code of `f` (narrower C types are promoted to `int` in every
/// expression anyway). `None` above 64 bits.
pub fn word_lane(f: Format) -> Option<Lane> {
    Lane::of_format(f)
        .map(|l| l.max(Lane::I32))
        .filter(|&l| l <= Lane::I64)
}
