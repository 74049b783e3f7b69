//! The compiled bit-true model: a [`Design`] turned once into a specialized program that
//! computes exactly what [`crate::Simulator`] computes, faster.
//!
//! # The program
//! Compilation ([`Compiled::new`], or [`Design::compile`]) proves, per sum, what the hot loop
//! may skip, and groups the sums so that nothing is decided per operation at run time:
//!
//! * **Terms.** Every sum becomes a flat list of `(coefficient, operand slot)` pairs. The
//!   term's alignment shift is folded into the coefficient (`c << shift`), and so is a left
//!   shift of the quantization (a target with more fraction bits than the accumulator):
//!   both are exact, and the sum's interval bound proves the shifted coefficient and every
//!   partial sum fit the lane (every term's range contains zero, so every partial sum lies
//!   inside the bound of the whole sum). Zero coefficients are dropped; terms on one operand
//!   are merged (their bound is the sum of theirs).
//! * **Lane.** `i64` when the sum's exact interval (rounding constant and folded left shift
//!   included) fits 64 bits, `i128` otherwise. The IR's stored `acc_width` may be wider; the
//!   lane follows the proven bound.
//! * **Quantization.** `(acc + half) >> shift` for both roundings (`half` is zero for
//!   `floor`), then one of three overflow kernels: *in range* (the bound proves the rounded
//!   value fits the target: nothing to do, whatever the design's overflow mode), *saturate*
//!   (`clamp`) or *wrap* (`((r - min) & mask) + min`).
//! * **Blocks.** Sums are levelled by their signal dependencies (a sum that reads a signal
//!   comes after the sum that writes it; states and outputs are never read in the sample
//!   that writes them), and each level's sums are grouped by class (lane, overflow kernel).
//!   One block runs one monomorphized kernel over its sums: the only dispatch at run time is
//!   one `match` per block and sample. An `i64` block whose sums read few distinct values
//!   (at most [`MAX_DENSE`]) stores dense rows of a fixed width, whose dot products the
//!   compiler unrolls like a loop written by hand for the design.
//! * **Fused.** When every sum reads only inputs and states (no signals) in the `i64` lane,
//!   over at most [`MAX_DENSE`] values (the usual state-space design), the whole sample is
//!   one matrix of dense rows over a fixed-size local array kept across the frame. Each
//!   row keeps its quantization constants beside its coefficients; the rows are grouped
//!   by overflow kernel, and with one or two kernels (the usual design) both are chosen
//!   once per frame. The next states are written into the sample buffer that the next
//!   sample snapshots: no copy, no per-row dispatch.
//! * **Values.** Inputs, states, signals, next states and outputs live in one array of
//!   256 (or 65536) slots indexed by `u8` (`u16`) slots: no bounds check in the hot loop.
//!
//! Quantizations the lanes cannot hold (a left shift that takes the value beyond 127 bits)
//! run the general [`quantize`], in their own block kind.
//!
//! # Folded designs
//! A design's `schedule` only says when and where each term is computed in hardware; the
//! integers per sample are the IR's (FIXED_POINT.md, "Folded architecture"). The compiled
//! program ignores the schedule: its outputs are those of the parallel evaluation, which a
//! test compares with [`crate::run_folded`] (the register-by-register execution) with `==`.
//!
//! # Channels
//! [`CompiledBank`] runs many independent channels of one design: every value slot holds
//! [`LANES`] channels side by side (channel-minor), so each term is one coefficient times a
//! vector of channels, the loop the compiler vectorizes.
//!
//! The compiled program computes outputs only; [`crate::Simulator`] also counts overflow
//! events per sum.

use crate::format::{quantize, Format, Overflow, Rounding};
use crate::ir::{signed_width, Design, Operand, Target};
use crate::ModelError;

/// Widest dense row (distinct values one block reads) with a fixed-size kernel.
pub const MAX_DENSE: usize = 16;

/// Channels per lane group in a [`CompiledBank`].
pub const LANES: usize = 8;

/// Most value slots (inputs, states, signals, next states, outputs) a compiled design may
/// have.
pub const MAX_SLOTS: usize = 1 << 16;

/// Overflow kernel of a block.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
enum Ovf {
    /// The bound proves the rounded value fits: no operation.
    InRange,
    /// Clamp to `[lo, hi]`.
    Saturate,
    /// Keep the low bits: `((r - lo) & mask) + lo`.
    Wrap,
}

fn ovf_name(o: Ovf) -> &'static str {
    match o {
        Ovf::InRange => "in-range",
        Ovf::Saturate => "saturate",
        Ovf::Wrap => "wrap",
    }
}

/// Quantization constants of an `i64` sum: `r = (acc + half) >> shift`, then the overflow
/// kernel with `lo` and `hi` (for [`Ovf::Wrap`], `hi` is the mask `2^word - 1`).
#[derive(Debug, Clone, Copy)]
struct Post64 {
    half: i64,
    shift: u32,
    lo: i64,
    hi: i64,
}

/// The `i128` counterpart of [`Post64`].
#[derive(Debug, Clone, Copy)]
struct Post128 {
    half: i128,
    shift: u32,
    lo: i128,
    hi: i128,
}

/// What [`quantize`] needs for a sum of the general kind.
#[derive(Debug, Clone, Copy)]
struct PostGeneral {
    acc_frac: i32,
    fmt: Format,
    rounding: Rounding,
    overflow: Overflow,
}

/// A run of sums sharing one kernel. `I` is the slot index type.
#[derive(Debug, Clone)]
enum Block<I> {
    /// `i64` terms: `terms[prev end..end]` per sum.
    Sparse64 {
        ovf: Ovf,
        terms: Vec<(i64, I)>,
        sums: Vec<(u32, Post64, I)>,
    },
    /// `i64` dense rows of `width` coefficients over the value slots `0..width`.
    Dense64 {
        ovf: Ovf,
        width: usize,
        rows: Vec<i64>,
        sums: Vec<(Post64, I)>,
    },
    /// `i128` terms.
    Wide {
        ovf: Ovf,
        terms: Vec<(i128, I)>,
        sums: Vec<(u32, Post128, I)>,
    },
    /// `i128` terms, quantized by [`quantize`].
    General {
        terms: Vec<(i128, I)>,
        sums: Vec<(u32, PostGeneral, I)>,
    },
}

impl<I: Copy> Block<I> {
    fn map<J>(&self, f: impl Fn(I) -> J) -> Block<J> {
        let t64 = |t: &[(i64, I)]| t.iter().map(|&(c, s)| (c, f(s))).collect();
        let t128 = |t: &[(i128, I)]| t.iter().map(|&(c, s)| (c, f(s))).collect();
        match self {
            Block::Sparse64 { ovf, terms, sums } => Block::Sparse64 {
                ovf: *ovf,
                terms: t64(terms),
                sums: sums.iter().map(|&(e, p, d)| (e, p, f(d))).collect(),
            },
            Block::Dense64 {
                ovf,
                width,
                rows,
                sums,
            } => Block::Dense64 {
                ovf: *ovf,
                width: *width,
                rows: rows.clone(),
                sums: sums.iter().map(|&(p, d)| (p, f(d))).collect(),
            },
            Block::Wide { ovf, terms, sums } => Block::Wide {
                ovf: *ovf,
                terms: t128(terms),
                sums: sums.iter().map(|&(e, p, d)| (e, p, f(d))).collect(),
            },
            Block::General { terms, sums } => Block::General {
                terms: t128(terms),
                sums: sums.iter().map(|&(e, p, d)| (e, p, f(d))).collect(),
            },
        }
    }

    fn describe(&self) -> String {
        let ovf = |o: &Ovf| ovf_name(*o);
        match self {
            Block::Sparse64 {
                ovf: o,
                terms,
                sums,
            } => format!("i64 {} {} sums / {} terms", ovf(o), sums.len(), terms.len()),
            Block::Dense64 {
                ovf: o,
                width,
                sums,
                ..
            } => format!("i64 {} dense {} x {width}", ovf(o), sums.len()),
            Block::Wide {
                ovf: o,
                terms,
                sums,
            } => format!(
                "i128 {} {} sums / {} terms",
                ovf(o),
                sums.len(),
                terms.len()
            ),
            Block::General { terms, sums } => {
                format!("general {} sums / {} terms", sums.len(), terms.len())
            }
        }
    }
}

/// One sum, analysed: its terms (aligned coefficients, merged per slot), kernel and target.
#[derive(Debug, Clone)]
struct SumPlan {
    level: usize,
    kind: Kind,
    terms: Vec<(i128, u32)>,
    dest: u32,
    post128: Post128,
    general: PostGeneral,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
enum Kind {
    I64(Ovf),
    I128(Ovf),
    General,
}

/// The slot layout and the compiled blocks (slots as `u32`).
#[derive(Debug, Clone)]
struct Program {
    n_in: usize,
    n_out: usize,
    n_state: usize,
    /// First next-state slot.
    next_base: usize,
    /// First output slot.
    out_base: usize,
    n_slots: usize,
    /// Raw range of each input.
    in_range: Vec<(i64, i64)>,
    blocks: Vec<Block<u32>>,
}

/// Rejects formats whose codes do not fit the `i64` raw codes of the model's interface.
fn check_format(f: Format) -> Result<(), ModelError> {
    if !f.signed && f.word >= 64 {
        Err(ModelError::UnsignedWord64)
    } else {
        Ok(())
    }
}

impl Program {
    fn new(design: &Design, dense: bool) -> Result<Program, ModelError> {
        design.validate()?;
        let n_in = design.inputs.len();
        let n_state = design.states.len();
        let n_sig = design.signals.len();
        let n_out = design.outputs.len();
        let next_base = n_in + n_state + n_sig;
        let out_base = next_base + n_state;
        let n_slots = out_base + n_out;
        if n_slots > MAX_SLOTS {
            return Err(ModelError::TooManyValues { values: n_slots });
        }
        let formats = design
            .inputs
            .iter()
            .chain(&design.outputs)
            .map(|p| p.format)
            .chain(
                design
                    .states
                    .iter()
                    .chain(&design.signals)
                    .map(|r| r.format),
            )
            .chain(design.coefficients.iter().map(|c| c.format));
        for f in formats {
            check_format(f)?;
        }
        let slot = |op: Operand| -> u32 {
            (match op {
                Operand::Input(i) => i,
                Operand::State(i) => n_in + i,
                Operand::Signal(i) => n_in + n_state + i,
            }) as u32
        };
        let mut signal_level = vec![0usize; n_sig];
        let mut plans = Vec::with_capacity(design.sums.len());
        for (si, s) in design.sums.iter().enumerate() {
            let bad = ModelError::BadIndex { sum: si };
            let fmt = design.target_format(s.target).ok_or(bad)?;
            let (mut lo, mut hi) = design.sum_interval(s).ok_or(bad)?;
            let shift = s.acc_frac - fmt.frac;
            // A left shift of the quantization is exact: fold it into the coefficients when
            // the shifted bound still fits i128 (with room for nothing else: no rounding).
            let left = if shift < 0 {
                let l = shift.unsigned_abs();
                let fits = l < 127
                    && lo.checked_mul(1i128 << l).is_some()
                    && hi.checked_mul(1i128 << l).is_some()
                    && signed_width(lo << l, hi << l) <= 127;
                if fits {
                    lo <<= l;
                    hi <<= l;
                    Some(l)
                } else {
                    None
                }
            } else {
                Some(0)
            };
            let mut level = 0;
            let mut terms: Vec<(i128, u32)> = Vec::with_capacity(s.terms.len());
            for t in &s.terms {
                if let Operand::Signal(j) = t.operand {
                    level = level.max(signal_level[j] + 1);
                }
                let c: i128 = t.coef.map_or(1, |c| design.coefficients[c].raw as i128);
                if c == 0 {
                    continue;
                }
                let tf = design.term_frac(t).ok_or(bad)?;
                // validate(): 0 <= acc_frac - tf < 127 and |c << sh| * max|operand| fits
                // the bound (every format holds a code of magnitude 1).
                let sh = (s.acc_frac - tf) as u32 + left.unwrap_or(0);
                let cs = c << sh;
                let sl = slot(t.operand);
                match terms.iter_mut().find(|(_, x)| *x == sl) {
                    Some(e) => e.0 += cs,
                    None => terms.push((cs, sl)),
                }
            }
            terms.retain(|&(c, _)| c != 0);
            terms.sort_by_key(|&(_, s)| s);
            let width = signed_width(lo, hi);
            let (eff_shift, half) = match left {
                Some(_) if shift > 0 => {
                    let sh = shift as u32;
                    let half = if s.rounding == Rounding::Nearest {
                        1i128 << (sh - 1) // sh <= 126: sum_interval holds it
                    } else {
                        0
                    };
                    (sh, half)
                }
                _ => (0, 0),
            };
            // The rounded range: floor is monotonic and `hi` already holds the half.
            let (rlo, rhi) = if eff_shift >= 127 {
                (lo >> 127, hi >> 127)
            } else {
                (lo >> eff_shift, hi >> eff_shift)
            };
            let in_range = rlo >= fmt.min_raw() && rhi <= fmt.max_raw();
            let ovf = match (in_range, s.overflow) {
                (true, _) => Ovf::InRange,
                (false, Overflow::Saturate) => Ovf::Saturate,
                (false, Overflow::Wrap) => Ovf::Wrap,
            };
            let kind = match left {
                None => Kind::General,
                Some(_) if width <= 64 => Kind::I64(ovf),
                Some(_) => Kind::I128(ovf),
            };
            let (plo, phi) = match ovf {
                Ovf::Wrap => (fmt.min_raw(), (1i128 << fmt.word) - 1),
                _ => (fmt.min_raw(), fmt.max_raw()),
            };
            let lane_bits = if kind == Kind::General || width > 64 {
                127
            } else {
                63
            };
            let dest = match s.target {
                Target::Signal(j) => {
                    signal_level[j] = level;
                    (n_in + n_state + j) as u32
                }
                Target::State(j) => (next_base + j) as u32,
                Target::Output(j) => (out_base + j) as u32,
            };
            if kind == Kind::General {
                // The general quantizer works on the term alignment alone.
                debug_assert!(left.is_none());
            }
            plans.push(SumPlan {
                level,
                kind,
                terms,
                dest,
                post128: Post128 {
                    half,
                    shift: eff_shift.min(lane_bits),
                    lo: plo,
                    hi: phi,
                },
                general: PostGeneral {
                    acc_frac: s.acc_frac,
                    fmt,
                    rounding: s.rounding,
                    overflow: s.overflow,
                },
            });
        }
        let mut order: Vec<usize> = (0..plans.len()).collect();
        order.sort_by_key(|&i| (plans[i].level, plans[i].kind, i));
        let mut blocks = Vec::new();
        let mut k = 0;
        while k < order.len() {
            let (level, kind) = (plans[order[k]].level, plans[order[k]].kind);
            let mut e = k;
            while e < order.len() && (plans[order[e]].level, plans[order[e]].kind) == (level, kind)
            {
                e += 1;
            }
            let group: Vec<&SumPlan> = order[k..e].iter().map(|&i| &plans[i]).collect();
            blocks.push(make_block(kind, &group, dense));
            k = e;
        }
        Ok(Program {
            n_in,
            n_out,
            n_state,
            next_base,
            out_base,
            n_slots,
            in_range: design
                .inputs
                .iter()
                .map(|p| (p.format.min_raw() as i64, p.format.max_raw() as i64))
                .collect(),
            blocks,
        })
    }

    /// Checks the frame lengths and every input code; returns the number of samples.
    fn check(&self, inputs: &[i64], outputs: &[i64], channels: usize) -> Result<usize, ModelError> {
        let row = self.n_in * channels;
        if row == 0 || !inputs.len().is_multiple_of(row) {
            return Err(ModelError::InputCount {
                expected: self.n_in,
            });
        }
        let n = inputs.len() / row;
        if outputs.len() != n * self.n_out * channels {
            return Err(ModelError::OutputCount {
                expected: n * self.n_out * channels,
            });
        }
        // One pass over the frame with a running flag (no early exit: the loop stays
        // branch-free and vectorizes); the slow search for the offending port only on an
        // error.
        let bad = if self.in_range.iter().all(|r| *r == self.in_range[0]) {
            let (lo, hi) = self.in_range[0];
            let span = (hi as u64).wrapping_sub(lo as u64);
            if span & span.wrapping_add(1) == 0 {
                // A format's range: `x - lo` has no bit above the span's. One OR per code.
                let any = inputs
                    .iter()
                    .fold(0u64, |a, &x| a | (x as u64).wrapping_sub(lo as u64));
                any & !span != 0
            } else {
                inputs.iter().fold(false, |b, &x| b | (x < lo) | (x > hi))
            }
        } else if channels == 1 {
            macro_rules! fixed {
                ($($n:literal)*) => {
                    match self.n_in {
                        $($n => out_of_range::<$n>(inputs, &self.in_range),)*
                        _ => out_of_range_dyn(inputs, &self.in_range, 1),
                    }
                };
            }
            fixed!(1 2 3 4 5 6 7 8)
        } else {
            out_of_range_dyn(inputs, &self.in_range, channels)
        };
        if bad {
            for frame in inputs.chunks_exact(row) {
                for (i, port) in frame.chunks_exact(channels).enumerate() {
                    let (lo, hi) = self.in_range[i];
                    if port.iter().any(|&x| x < lo || x > hi) {
                        return Err(ModelError::InputOutOfRange { input: i });
                    }
                }
            }
        }
        Ok(n)
    }
}

/// Whether a frame of `N` inputs per sample (one channel) has a code outside its range.
fn out_of_range<const N: usize>(inputs: &[i64], range: &[(i64, i64)]) -> bool {
    let range: &[(i64, i64); N] = range.try_into().expect("N inputs");
    let spans = range.map(|(lo, hi)| (hi as u64).wrapping_sub(lo as u64));
    if spans.iter().any(|s| s & s.wrapping_add(1) != 0) {
        return out_of_range_dyn(inputs, range, 1);
    }
    // Format ranges (see `check`): one OR per code, per port.
    let mut any = [0u64; N];
    for frame in inputs.chunks_exact(N) {
        for i in 0..N {
            any[i] |= (frame[i] as u64).wrapping_sub(range[i].0 as u64);
        }
    }
    (0..N).any(|i| any[i] & !spans[i] != 0)
}

/// [`out_of_range`] for any count of inputs and channels (channel-minor frames).
fn out_of_range_dyn(inputs: &[i64], range: &[(i64, i64)], channels: usize) -> bool {
    let mut bad = false;
    for frame in inputs.chunks_exact(range.len() * channels) {
        for (port, &(lo, hi)) in frame.chunks_exact(channels).zip(range) {
            for &x in port {
                bad |= (x < lo) | (x > hi);
            }
        }
    }
    bad
}

fn post64(p: &Post128) -> Post64 {
    // Only called for i64 sums: every constant fits (the bound holds the half; the range
    // and the mask of a format of at most 63 unsigned or 64 signed bits fit i64).
    Post64 {
        half: p.half as i64,
        shift: p.shift,
        lo: p.lo as i64,
        hi: p.hi as i64,
    }
}

fn make_block(kind: Kind, group: &[&SumPlan], dense: bool) -> Block<u32> {
    let ends = |group: &[&SumPlan]| -> Vec<u32> {
        let mut e = 0u32;
        group
            .iter()
            .map(|p| {
                e += p.terms.len() as u32;
                e
            })
            .collect()
    };
    match kind {
        Kind::I64(ovf) => {
            let width = group
                .iter()
                .flat_map(|p| p.terms.iter().map(|&(_, s)| s as usize + 1))
                .max()
                .unwrap_or(1);
            let nnz: usize = group.iter().map(|p| p.terms.len()).sum();
            // Dense rows cost `width` multiplies each but no index loads: worth it while
            // the rows are not mostly zeros.
            if dense && width <= MAX_DENSE && group.len() * width <= 2 * nnz + group.len() {
                let mut rows = vec![0i64; group.len() * width];
                for (r, p) in group.iter().enumerate() {
                    for &(c, s) in &p.terms {
                        rows[r * width + s as usize] = c as i64;
                    }
                }
                Block::Dense64 {
                    ovf,
                    width,
                    rows,
                    sums: group.iter().map(|p| (post64(&p.post128), p.dest)).collect(),
                }
            } else {
                Block::Sparse64 {
                    ovf,
                    terms: group
                        .iter()
                        .flat_map(|p| p.terms.iter().map(|&(c, s)| (c as i64, s)))
                        .collect(),
                    sums: ends(group)
                        .into_iter()
                        .zip(group)
                        .map(|(e, p)| (e, post64(&p.post128), p.dest))
                        .collect(),
                }
            }
        }
        Kind::I128(ovf) => Block::Wide {
            ovf,
            terms: group.iter().flat_map(|p| p.terms.clone()).collect(),
            sums: ends(group)
                .into_iter()
                .zip(group)
                .map(|(e, p)| (e, p.post128, p.dest))
                .collect(),
        },
        Kind::General => Block::General {
            terms: group.iter().flat_map(|p| p.terms.clone()).collect(),
            sums: ends(group)
                .into_iter()
                .zip(group)
                .map(|(e, p)| (e, p.general, p.dest))
                .collect(),
        },
    }
}

// ---------------------------------------------------------------------------------------
// Overflow kernels

trait Ovf64 {
    fn apply(r: i64, p: &Post64) -> i64;
}
trait Ovf128 {
    fn apply(r: i128, p: &Post128) -> i128;
}

struct InRange;
struct Saturate;
struct Wrap;

impl Ovf64 for InRange {
    #[inline(always)]
    fn apply(r: i64, _: &Post64) -> i64 {
        r
    }
}
impl Ovf64 for Saturate {
    #[inline(always)]
    fn apply(r: i64, p: &Post64) -> i64 {
        r.max(p.lo).min(p.hi)
    }
}
impl Ovf64 for Wrap {
    #[inline(always)]
    fn apply(r: i64, p: &Post64) -> i64 {
        (r.wrapping_sub(p.lo) & p.hi).wrapping_add(p.lo)
    }
}
impl Ovf128 for InRange {
    #[inline(always)]
    fn apply(r: i128, _: &Post128) -> i128 {
        r
    }
}
impl Ovf128 for Saturate {
    #[inline(always)]
    fn apply(r: i128, p: &Post128) -> i128 {
        r.max(p.lo).min(p.hi)
    }
}
impl Ovf128 for Wrap {
    #[inline(always)]
    fn apply(r: i128, p: &Post128) -> i128 {
        (r.wrapping_sub(p.lo) & p.hi).wrapping_add(p.lo)
    }
}

// ---------------------------------------------------------------------------------------
// Single channel: value stores with bounds-check-free slots

/// The value array of one channel, indexed by a slot type whose every value is in range.
trait Store: Clone + std::fmt::Debug {
    type Idx: Copy + std::fmt::Debug;
    fn zeroed() -> Self;
    fn idx(slot: u32) -> Self::Idx;
    fn get(&self, i: Self::Idx) -> i64;
    fn set(&mut self, i: Self::Idx, v: i64);
    fn all(&self) -> &[i64];
    fn all_mut(&mut self) -> &mut [i64];
}

#[derive(Debug, Clone)]
struct Small(Box<[i64; 256]>);

impl Store for Small {
    type Idx = u8;
    fn zeroed() -> Self {
        Small(Box::new([0; 256]))
    }
    fn idx(slot: u32) -> u8 {
        slot as u8
    }
    #[inline(always)]
    fn get(&self, i: u8) -> i64 {
        self.0[i as usize]
    }
    #[inline(always)]
    fn set(&mut self, i: u8, v: i64) {
        self.0[i as usize] = v;
    }
    #[inline(always)]
    fn all(&self) -> &[i64] {
        &self.0[..]
    }
    #[inline(always)]
    fn all_mut(&mut self) -> &mut [i64] {
        &mut self.0[..]
    }
}

#[derive(Debug, Clone)]
struct Large(Box<[i64; MAX_SLOTS]>);

impl Store for Large {
    type Idx = u16;
    fn zeroed() -> Self {
        Large(
            vec![0i64; MAX_SLOTS]
                .into_boxed_slice()
                .try_into()
                .expect("MAX_SLOTS values"),
        )
    }
    fn idx(slot: u32) -> u16 {
        slot as u16
    }
    #[inline(always)]
    fn get(&self, i: u16) -> i64 {
        self.0[i as usize]
    }
    #[inline(always)]
    fn set(&mut self, i: u16, v: i64) {
        self.0[i as usize] = v;
    }
    #[inline(always)]
    fn all(&self) -> &[i64] {
        &self.0[..]
    }
    #[inline(always)]
    fn all_mut(&mut self) -> &mut [i64] {
        &mut self.0[..]
    }
}

#[derive(Debug, Clone)]
struct Kernel<S: Store> {
    blocks: Vec<Block<S::Idx>>,
    vals: S,
}

#[inline(always)]
fn sparse64<O: Ovf64, S: Store>(
    terms: &[(i64, S::Idx)],
    sums: &[(u32, Post64, S::Idx)],
    v: &mut S,
) {
    let mut start = 0usize;
    for &(end, p, dest) in sums {
        let mut acc = 0i64;
        for &(c, src) in &terms[start..end as usize] {
            acc += c * v.get(src);
        }
        start = end as usize;
        v.set(dest, O::apply((acc + p.half) >> p.shift, &p));
    }
}

#[inline(always)]
fn dense64<O: Ovf64, S: Store, const W: usize>(rows: &[i64], sums: &[(Post64, S::Idx)], v: &mut S) {
    // A level's sums read only values written before it: a snapshot is exact.
    let x: [i64; W] = v.all()[..W].try_into().expect("W <= slots");
    for (row, &(p, dest)) in rows.chunks_exact(W).zip(sums) {
        let row: &[i64; W] = row.try_into().expect("chunks of W");
        let mut acc = 0i64;
        for k in 0..W {
            acc += row[k] * x[k];
        }
        v.set(dest, O::apply((acc + p.half) >> p.shift, &p));
    }
}

fn dense64_dyn<O: Ovf64, S: Store>(
    width: usize,
    rows: &[i64],
    sums: &[(Post64, S::Idx)],
    v: &mut S,
) {
    for (row, &(p, dest)) in rows.chunks_exact(width).zip(sums) {
        let acc: i64 = row.iter().zip(&v.all()[..width]).map(|(c, x)| c * x).sum();
        v.set(dest, O::apply((acc + p.half) >> p.shift, &p));
    }
}

#[inline(always)]
fn wide<O: Ovf128, S: Store>(terms: &[(i128, S::Idx)], sums: &[(u32, Post128, S::Idx)], v: &mut S) {
    let mut start = 0usize;
    for &(end, p, dest) in sums {
        let mut acc = 0i128;
        for &(c, src) in &terms[start..end as usize] {
            acc += c * v.get(src) as i128;
        }
        start = end as usize;
        v.set(dest, O::apply((acc + p.half) >> p.shift, &p) as i64);
    }
}

fn general<S: Store>(terms: &[(i128, S::Idx)], sums: &[(u32, PostGeneral, S::Idx)], v: &mut S) {
    let mut start = 0usize;
    for &(end, p, dest) in sums {
        let mut acc = 0i128;
        for &(c, src) in &terms[start..end as usize] {
            acc += c * v.get(src) as i128;
        }
        start = end as usize;
        let q = quantize(acc, p.acc_frac, p.fmt, p.rounding, p.overflow);
        v.set(dest, q.raw as i64);
    }
}

fn dense_dispatch<O: Ovf64, S: Store>(
    width: usize,
    rows: &[i64],
    sums: &[(Post64, S::Idx)],
    v: &mut S,
) {
    macro_rules! fixed {
        ($($w:literal)*) => {
            match width {
                $($w => dense64::<O, S, $w>(rows, sums, v),)*
                _ => dense64_dyn::<O, S>(width, rows, sums, v),
            }
        };
    }
    fixed!(1 2 3 4 5 6 7 8 9 10 11 12 13 14 15 16);
}

impl<S: Store> Kernel<S> {
    fn new(p: &Program) -> Kernel<S> {
        Kernel {
            blocks: p.blocks.iter().map(|b| b.map(S::idx)).collect(),
            vals: S::zeroed(),
        }
    }

    #[inline(always)]
    fn run_blocks(&mut self) {
        let v = &mut self.vals;
        for b in &self.blocks {
            match b {
                Block::Sparse64 { ovf, terms, sums } => match ovf {
                    Ovf::InRange => sparse64::<InRange, S>(terms, sums, v),
                    Ovf::Saturate => sparse64::<Saturate, S>(terms, sums, v),
                    Ovf::Wrap => sparse64::<Wrap, S>(terms, sums, v),
                },
                Block::Dense64 {
                    ovf,
                    width,
                    rows,
                    sums,
                } => match ovf {
                    Ovf::InRange => dense_dispatch::<InRange, S>(*width, rows, sums, v),
                    Ovf::Saturate => dense_dispatch::<Saturate, S>(*width, rows, sums, v),
                    Ovf::Wrap => dense_dispatch::<Wrap, S>(*width, rows, sums, v),
                },
                Block::Wide { ovf, terms, sums } => match ovf {
                    Ovf::InRange => wide::<InRange, S>(terms, sums, v),
                    Ovf::Saturate => wide::<Saturate, S>(terms, sums, v),
                    Ovf::Wrap => wide::<Wrap, S>(terms, sums, v),
                },
                Block::General { terms, sums } => general::<S>(terms, sums, v),
            }
        }
    }

    fn run(&mut self, p: &Program, inputs: &[i64], outputs: &mut [i64], n: usize) {
        let (n_in, n_out, n_state) = (p.n_in, p.n_out, p.n_state);
        let (nb, ob) = (p.next_base, p.out_base);
        for k in 0..n {
            self.vals.all_mut()[..n_in].copy_from_slice(&inputs[k * n_in..(k + 1) * n_in]);
            self.run_blocks();
            let v = self.vals.all_mut();
            v.copy_within(nb..nb + n_state, n_in);
            outputs[k * n_out..(k + 1) * n_out].copy_from_slice(&v[ob..ob + n_out]);
        }
    }

    fn reset(&mut self) {
        self.vals.all_mut().iter_mut().for_each(|x| *x = 0);
    }
}

// ---------------------------------------------------------------------------------------
// Single channel, state-space shape: one fused kernel

/// Most rows (states plus outputs) of a [`Fused`] program.
const MAX_FUSED_ROWS: usize = 32;

/// The shape of most filters in state-space form: every sum reads only inputs and states
/// (no signals), in the `i64` lane, over at most [`MAX_DENSE`] values. The whole sample is
/// one matrix of dense rows (states first, in state order, then outputs) over the values
/// `inputs | states`, kept in a fixed-size local array across the samples of a frame: the
/// loop a hand-written filter has.
///
/// The rows are grouped by overflow kernel (each row writes its own place), one run per
/// kernel, whose kernel is monomorphized; each row loads its own quantization constants.
/// With one or two runs (the usual design) the kernels are chosen once per frame; with
/// three, by one `match` per run and sample.
#[derive(Debug, Clone)]
struct Fused {
    n_in: usize,
    n_state: usize,
    width: usize,
    /// States plus outputs.
    n_rows: usize,
    /// The rows (states, then outputs), grouped by overflow kernel.
    rows: Vec<FusedRow>,
    /// Runs of rows with one overflow kernel: `(end row, kernel)`, in row order.
    runs: Vec<(usize, Ovf)>,
    /// `inputs | states` (only the states persist between frames).
    vals: [i64; MAX_DENSE],
}

/// One row of a [`Fused`] program: its coefficients and quantization side by side (one
/// pointer walks both: no register spilled in the row loop).
#[derive(Debug, Clone, Copy)]
struct FusedRow {
    /// Coefficients over `inputs | states` (zeros past the width).
    coef: [i64; MAX_DENSE],
    post: Post64,
    /// Where the row writes in the sample buffer: `n_in + r` for the row `r` of the
    /// states-then-outputs order (below [`FUSED_BUF`]).
    dest: usize,
}

/// The sample buffer of a [`Fused`] program: `inputs | states | outputs`.
const FUSED_BUF: usize = 64;
const _: () = assert!(MAX_DENSE + MAX_FUSED_ROWS <= FUSED_BUF && FUSED_BUF.is_power_of_two());

/// Fixed-width dot products of a run of fused rows, quantized by one kernel.
#[inline(always)]
#[allow(clippy::needless_range_loop)] // indexed like the hand-written loop it matches
fn fused_rows<O: Ovf64, const W: usize>(
    rows: &[FusedRow],
    x: &[i64; W],
    out: &mut [i64; FUSED_BUF],
) {
    for row in rows {
        let mut acc = 0i64;
        for k in 0..W {
            acc += row.coef[k] * x[k];
        }
        out[row.dest & (FUSED_BUF - 1)] =
            O::apply((acc + row.post.half) >> row.post.shift, &row.post);
    }
}

impl Fused {
    /// The fused form of a program, when it has that shape.
    fn new(p: &Program) -> Option<Fused> {
        let width = p.n_in + p.n_state;
        let n_rows = p.n_state + p.n_out;
        if p.n_out == 0
            || width > MAX_DENSE
            || n_rows > MAX_FUSED_ROWS
            || p.out_base != p.next_base + p.n_state
        {
            return None;
        }
        let mut rows = vec![[0i64; MAX_DENSE]; n_rows];
        let mut posts: Vec<Option<(Ovf, Post64)>> = vec![None; n_rows];
        let mut place =
            |dest: u32, ovf: Ovf, post: &Post64, terms: &mut dyn Iterator<Item = (i64, u32)>| {
                // States write next-state slots, outputs output slots: row = dest - next_base.
                let r = (dest as usize).checked_sub(p.next_base)?;
                let row = rows.get_mut(r)?;
                for (c, s) in terms {
                    *row.get_mut(s as usize).filter(|_| (s as usize) < width)? = c;
                }
                posts[r] = Some((ovf, *post));
                Some(())
            };
        for b in &p.blocks {
            match b {
                Block::Dense64 {
                    ovf,
                    width: w,
                    rows: rs,
                    sums,
                } => {
                    for (row, (post, dest)) in rs.chunks_exact(*w).zip(sums) {
                        let mut it = row
                            .iter()
                            .enumerate()
                            .filter(|(_, &c)| c != 0)
                            .map(|(s, &c)| (c, s as u32));
                        place(*dest, *ovf, post, &mut it)?;
                    }
                }
                Block::Sparse64 { ovf, terms, sums } => {
                    let mut start = 0usize;
                    for &(end, post, dest) in sums {
                        let mut it = terms[start..end as usize].iter().copied();
                        place(dest, *ovf, &post, &mut it)?;
                        start = end as usize;
                    }
                }
                Block::Wide { .. } | Block::General { .. } => return None,
            }
        }
        let posts = posts.into_iter().collect::<Option<Vec<_>>>()?;
        // Rows grouped by overflow kernel (stable: states before outputs within one), each
        // writing its own place: at most three runs, usually one or two.
        let mut rows: Vec<(Ovf, FusedRow)> = rows
            .into_iter()
            .zip(&posts)
            .enumerate()
            .map(|(r, (coef, q))| {
                let dest = p.n_in + r;
                (
                    q.0,
                    FusedRow {
                        coef,
                        post: q.1,
                        dest,
                    },
                )
            })
            .collect();
        rows.sort_by_key(|r| r.0);
        let mut runs: Vec<(usize, Ovf)> = Vec::new();
        for (r, q) in rows.iter().enumerate() {
            match runs.last_mut() {
                Some(last) if last.1 == q.0 => last.0 = r + 1,
                _ => runs.push((r + 1, q.0)),
            }
        }
        let rows = rows.into_iter().map(|r| r.1).collect();
        Some(Fused {
            n_in: p.n_in,
            n_state: p.n_state,
            width,
            n_rows,
            rows,
            runs,
            vals: [0; MAX_DENSE],
        })
    }

    fn run(&mut self, inputs: &[i64], outputs: &mut [i64]) {
        // One or two runs (the usual design: the states, then the outputs, or one kernel for all): both kernels
        // and the split are fixed for the frame, and the sample loop has no dispatch.
        // More runs: one `match` per run and sample.
        macro_rules! fixed {
            ($f:ident $(, $o:ty)*) => {
                seq_w!(self, $f, inputs, outputs $(, $o)*)
            };
        }
        macro_rules! seq_w {
            ($s:ident, $f:ident, $i:ident, $out:ident $(, $o:ty)*) => {
                match $s.width {
                    1 => $s.$f::<$($o,)* 1>($i, $out),
                    2 => $s.$f::<$($o,)* 2>($i, $out),
                    3 => $s.$f::<$($o,)* 3>($i, $out),
                    4 => $s.$f::<$($o,)* 4>($i, $out),
                    5 => $s.$f::<$($o,)* 5>($i, $out),
                    6 => $s.$f::<$($o,)* 6>($i, $out),
                    7 => $s.$f::<$($o,)* 7>($i, $out),
                    8 => $s.$f::<$($o,)* 8>($i, $out),
                    9 => $s.$f::<$($o,)* 9>($i, $out),
                    10 => $s.$f::<$($o,)* 10>($i, $out),
                    11 => $s.$f::<$($o,)* 11>($i, $out),
                    12 => $s.$f::<$($o,)* 12>($i, $out),
                    13 => $s.$f::<$($o,)* 13>($i, $out),
                    14 => $s.$f::<$($o,)* 14>($i, $out),
                    15 => $s.$f::<$($o,)* 15>($i, $out),
                    16 => $s.$f::<$($o,)* 16>($i, $out),
                    _ => unreachable!("a fused program has 1..=MAX_DENSE values"),
                }
            };
        }
        macro_rules! second {
            ($o1:ty) => {
                match self.runs.get(1).map_or(self.runs[0].1, |r| r.1) {
                    Ovf::InRange => fixed!(run_two, $o1, InRange),
                    Ovf::Saturate => fixed!(run_two, $o1, Saturate),
                    Ovf::Wrap => fixed!(run_two, $o1, Wrap),
                }
            };
        }
        if self.runs.len() <= 2 {
            match self.runs[0].1 {
                Ovf::InRange => second!(InRange),
                Ovf::Saturate => second!(Saturate),
                Ovf::Wrap => second!(Wrap),
            }
        } else {
            fixed!(run_w)
        }
    }

    /// The sample loop; `rows` runs the rows of one sample over its snapshot of
    /// `inputs | states` into `out` (row r into `out[r]`).
    #[inline(always)]
    fn samples<const W: usize>(
        &mut self,
        inputs: &[i64],
        outputs: &mut [i64],
        rows: impl Fn(&[i64; W], &mut [i64; FUSED_BUF]),
    ) {
        let n_in = self.n_in;
        let n_out = self.n_rows - self.n_state;
        // The row of state or output r writes buf[n_in + r]: the next states land in buf[n_in..W], where the next
        // sample reads them, and the outputs in buf[W..]. Each sample reads a snapshot of
        // buf[..W] (the double buffer), so no row sees a value of its own sample.
        let mut buf = [0i64; FUSED_BUF];
        buf[..W].copy_from_slice(&self.vals[..W]);
        for (u, y) in inputs
            .chunks_exact(n_in)
            .zip(outputs.chunks_exact_mut(n_out))
        {
            for k in 0..W {
                if k < n_in {
                    buf[k] = u[k];
                }
            }
            let x: [i64; W] = buf[..W].try_into().expect("W <= MAX_DENSE");
            rows(&x, &mut buf);
            for (j, yj) in y.iter_mut().enumerate() {
                *yj = buf[W + j];
            }
        }
        self.vals[..W].copy_from_slice(&buf[..W]);
    }

    /// At most two runs: kernels `O1` then `O2`.
    fn run_two<O1: Ovf64, O2: Ovf64, const W: usize>(
        &mut self,
        inputs: &[i64],
        outputs: &mut [i64],
    ) {
        let split = self.runs[0].0;
        let rows = std::mem::take(&mut self.rows);
        let (r1, r2) = rows.split_at(split);
        self.samples::<W>(inputs, outputs, |x, out| {
            fused_rows::<O1, W>(r1, x, out);
            fused_rows::<O2, W>(r2, x, out);
        });
        self.rows = rows;
    }

    /// Any number of runs.
    fn run_w<const W: usize>(&mut self, inputs: &[i64], outputs: &mut [i64]) {
        let rows = std::mem::take(&mut self.rows);
        let runs = std::mem::take(&mut self.runs);
        self.samples::<W>(inputs, outputs, |x, out| {
            let mut r0 = 0;
            for &(end, ovf) in &runs {
                let rs = &rows[r0..end];
                match ovf {
                    Ovf::InRange => fused_rows::<InRange, W>(rs, x, out),
                    Ovf::Saturate => fused_rows::<Saturate, W>(rs, x, out),
                    Ovf::Wrap => fused_rows::<Wrap, W>(rs, x, out),
                }
                r0 = end;
            }
        });
        self.rows = rows;
        self.runs = runs;
    }
}

#[derive(Debug, Clone)]
enum Exec {
    Fused(Fused),
    Small(Kernel<Small>),
    Large(Kernel<Large>),
}

/// A design compiled into a specialized program for one channel (see the module
/// documentation). Bit for bit the [`crate::Simulator`]'s outputs.
#[derive(Debug, Clone)]
pub struct Compiled {
    program: Program,
    exec: Exec,
}

impl Compiled {
    /// Validates and compiles a design.
    pub fn new(design: &Design) -> Result<Compiled, ModelError> {
        let program = Program::new(design, true)?;
        let exec = if let Some(f) = Fused::new(&program) {
            Exec::Fused(f)
        } else if program.n_slots <= 256 {
            Exec::Small(Kernel::new(&program))
        } else {
            Exec::Large(Kernel::new(&program))
        };
        Ok(Compiled { program, exec })
    }

    /// Number of inputs.
    pub fn n_inputs(&self) -> usize {
        self.program.n_in
    }

    /// Number of outputs.
    pub fn n_outputs(&self) -> usize {
        self.program.n_out
    }

    /// Back to the zero state.
    pub fn reset(&mut self) {
        match &mut self.exec {
            Exec::Fused(f) => f.vals = [0; MAX_DENSE],
            Exec::Small(k) => k.reset(),
            Exec::Large(k) => k.reset(),
        }
    }

    /// Current state codes.
    pub fn state(&self) -> &[i64] {
        let v = match &self.exec {
            Exec::Fused(f) => &f.vals[..],
            Exec::Small(k) => k.vals.all(),
            Exec::Large(k) => k.vals.all(),
        };
        &v[self.program.n_in..self.program.n_in + self.program.n_state]
    }

    /// One line per block: lane, overflow kernel, sums and terms (for reports and benches).
    pub fn describe(&self) -> Vec<String> {
        let mut v: Vec<String> = self.program.blocks.iter().map(Block::describe).collect();
        if let Exec::Fused(f) = &self.exec {
            let kinds: Vec<&str> = f.runs.iter().map(|r| ovf_name(r.1)).collect();
            v.push(format!(
                "fused {} x {} ({} runs: {})",
                f.rows.len(),
                f.width,
                f.runs.len(),
                kinds.join(", ")
            ));
        }
        v
    }

    /// Runs a frame of samples: `inputs` interleaved by sample (`samples x n_inputs`, raw
    /// codes), `outputs` the same for the outputs (`samples x n_outputs`). Every input code
    /// is range-checked before the first sample runs; on an error nothing has changed.
    pub fn process(&mut self, inputs: &[i64], outputs: &mut [i64]) -> Result<(), ModelError> {
        let n = self.program.check(inputs, outputs, 1)?;
        match &mut self.exec {
            Exec::Fused(f) => f.run(inputs, outputs),
            Exec::Small(k) => k.run(&self.program, inputs, outputs, n),
            Exec::Large(k) => k.run(&self.program, inputs, outputs, n),
        }
        Ok(())
    }

    /// [`Compiled::process`] into a new vector.
    pub fn run(&mut self, inputs: &[i64]) -> Result<Vec<i64>, ModelError> {
        let n = inputs.len().checked_div(self.program.n_in).unwrap_or(0);
        let mut out = vec![0i64; n * self.program.n_out];
        self.process(inputs, &mut out)?;
        Ok(out)
    }
}

impl Design {
    /// Compiles the design for fast bit-true execution ([`Compiled`]).
    pub fn compile(&self) -> Result<Compiled, ModelError> {
        Compiled::new(self)
    }
}

// ---------------------------------------------------------------------------------------
// Many channels

type Lanes = [i64; LANES];

fn bank_sparse64<O: Ovf64>(terms: &[(i64, u32)], sums: &[(u32, Post64, u32)], v: &mut [Lanes]) {
    let mut start = 0usize;
    for &(end, p, dest) in sums {
        let mut acc = [0i64; LANES];
        for &(c, src) in &terms[start..end as usize] {
            let x = &v[src as usize];
            for l in 0..LANES {
                acc[l] += c * x[l];
            }
        }
        start = end as usize;
        let mut r = [0i64; LANES];
        for l in 0..LANES {
            r[l] = O::apply((acc[l] + p.half) >> p.shift, &p);
        }
        v[dest as usize] = r;
    }
}

fn bank_wide<O: Ovf128>(terms: &[(i128, u32)], sums: &[(u32, Post128, u32)], v: &mut [Lanes]) {
    let mut start = 0usize;
    for &(end, p, dest) in sums {
        let mut acc = [0i128; LANES];
        for &(c, src) in &terms[start..end as usize] {
            let x = &v[src as usize];
            for l in 0..LANES {
                acc[l] += c * x[l] as i128;
            }
        }
        start = end as usize;
        let mut r = [0i64; LANES];
        for l in 0..LANES {
            r[l] = O::apply((acc[l] + p.half) >> p.shift, &p) as i64;
        }
        v[dest as usize] = r;
    }
}

fn bank_general(terms: &[(i128, u32)], sums: &[(u32, PostGeneral, u32)], v: &mut [Lanes]) {
    let mut start = 0usize;
    for &(end, p, dest) in sums {
        let mut acc = [0i128; LANES];
        for &(c, src) in &terms[start..end as usize] {
            let x = &v[src as usize];
            for l in 0..LANES {
                acc[l] += c * x[l] as i128;
            }
        }
        start = end as usize;
        let mut r = [0i64; LANES];
        for l in 0..LANES {
            r[l] = quantize(acc[l], p.acc_frac, p.fmt, p.rounding, p.overflow).raw as i64;
        }
        v[dest as usize] = r;
    }
}

/// Many independent channels of one compiled design: every channel has its own state and
/// computes exactly what a [`Compiled`] (and the [`crate::Simulator`]) of the design
/// computes on that channel's samples. Channels are grouped by [`LANES`] in channel-minor
/// value arrays, so the inner loop over channels vectorizes.
#[derive(Debug, Clone)]
pub struct CompiledBank {
    program: Program,
    channels: usize,
    /// Per lane group, `n_slots` lane vectors.
    vals: Vec<Lanes>,
}

impl CompiledBank {
    /// Validates and compiles a design for `channels` channels (at least one).
    pub fn new(design: &Design, channels: usize) -> Result<CompiledBank, ModelError> {
        if channels == 0 {
            return Err(ModelError::InputCount { expected: 1 });
        }
        let program = Program::new(design, false)?;
        let groups = channels.div_ceil(LANES);
        Ok(CompiledBank {
            vals: vec![[0; LANES]; groups * program.n_slots],
            program,
            channels,
        })
    }

    /// Number of channels.
    pub fn channels(&self) -> usize {
        self.channels
    }

    /// Number of inputs per channel.
    pub fn n_inputs(&self) -> usize {
        self.program.n_in
    }

    /// Number of outputs per channel.
    pub fn n_outputs(&self) -> usize {
        self.program.n_out
    }

    /// Every channel back to the zero state.
    pub fn reset(&mut self) {
        self.vals.iter_mut().for_each(|x| *x = [0; LANES]);
    }

    /// Runs a frame: `inputs[(k * n_inputs + i) * channels + ch]` is input `i` of channel
    /// `ch` at sample `k` (sample-major, then port, channels innermost); `outputs` has the
    /// same layout with `n_outputs`. Every input code is checked first; on an error
    /// nothing has changed.
    pub fn process(&mut self, inputs: &[i64], outputs: &mut [i64]) -> Result<(), ModelError> {
        let p = &self.program;
        let c = self.channels;
        let n = p.check(inputs, outputs, c)?;
        let (n_in, n_out, n_state) = (p.n_in, p.n_out, p.n_state);
        for (g, v) in self.vals.chunks_exact_mut(p.n_slots).enumerate() {
            let ch0 = g * LANES;
            let m = LANES.min(c - ch0);
            for k in 0..n {
                for (i, x) in v[..n_in].iter_mut().enumerate() {
                    let at = (k * n_in + i) * c + ch0;
                    x[..m].copy_from_slice(&inputs[at..at + m]);
                }
                for b in &p.blocks {
                    match b {
                        Block::Sparse64 { ovf, terms, sums } => match ovf {
                            Ovf::InRange => bank_sparse64::<InRange>(terms, sums, v),
                            Ovf::Saturate => bank_sparse64::<Saturate>(terms, sums, v),
                            Ovf::Wrap => bank_sparse64::<Wrap>(terms, sums, v),
                        },
                        Block::Wide { ovf, terms, sums } => match ovf {
                            Ovf::InRange => bank_wide::<InRange>(terms, sums, v),
                            Ovf::Saturate => bank_wide::<Saturate>(terms, sums, v),
                            Ovf::Wrap => bank_wide::<Wrap>(terms, sums, v),
                        },
                        Block::General { terms, sums } => bank_general(terms, sums, v),
                        Block::Dense64 { .. } => unreachable!("a bank compiles without dense rows"),
                    }
                }
                v.copy_within(p.next_base..p.next_base + n_state, n_in);
                for j in 0..n_out {
                    let at = (k * n_out + j) * c + ch0;
                    outputs[at..at + m].copy_from_slice(&v[p.out_base + j][..m]);
                }
            }
        }
        Ok(())
    }
}
