//! Random designs and inputs shared by the model's property tests (fixed seeds).

#![allow(dead_code)]

use proptest::prelude::*;
use proptest::test_runner::{Config, RngAlgorithm, TestRng, TestRunner};
use qforge_model::ir::{Coefficient, Design, Operand, Port, Register, Sum, Target, Term};
use qforge_model::schedule::{signed_bits, WRITE_DELAY};
use qforge_model::{Format, MacUnit, Op, Overflow, Rounding, Schedule, Write};
use std::ops::RangeInclusive;

pub fn arb_rounding() -> impl Strategy<Value = Rounding> {
    prop_oneof![Just(Rounding::Floor), Just(Rounding::Nearest)]
}

pub fn arb_overflow() -> impl Strategy<Value = Overflow> {
    prop_oneof![Just(Overflow::Wrap), Just(Overflow::Saturate)]
}

pub fn runner(cases: u32) -> TestRunner {
    TestRunner::new_with_rng(
        Config {
            cases,
            failure_persistence: None,
            ..Config::default()
        },
        TestRng::from_seed(RngAlgorithm::ChaCha, &[7u8; 32]),
    )
}

/// The ranges a random design is drawn from.
#[derive(Debug, Clone)]
pub struct Shape {
    /// Word lengths of ports, states and signals.
    pub port_word: RangeInclusive<u32>,
    /// Fraction bits of ports, states and signals.
    pub port_frac: RangeInclusive<i32>,
    /// Word lengths of coefficients (signed).
    pub coef_word: RangeInclusive<u32>,
    /// Fraction bits of coefficients.
    pub coef_frac: RangeInclusive<i32>,
    /// Most states and signals.
    pub max_states: usize,
    pub max_signals: usize,
    /// Most terms per sum (exclusive bound of `next() % n`).
    pub max_terms: u64,
    /// Rounding and overflow drawn per sum (else one pair per design).
    pub mixed_modes: bool,
}

/// The shape of `bigint_reference.rs`'s designs: ports up to 24 bits, coefficients up to
/// 40, up to 4 states and 2 signals, one rounding and overflow per design.
pub fn classic() -> Shape {
    Shape {
        port_word: 2..=24,
        port_frac: -4..=30,
        coef_word: 2..=40,
        coef_frac: -10..=50,
        max_states: 4,
        max_signals: 2,
        max_terms: 5,
        mixed_modes: false,
    }
}

/// Wide words: coefficients up to 64 bits and ports up to 40, so most accumulators need
/// more than 64 bits; modes per sum.
pub fn wide() -> Shape {
    Shape {
        port_word: 2..=40,
        port_frac: -8..=40,
        coef_word: 2..=64,
        coef_frac: -20..=70,
        max_states: 4,
        max_signals: 3,
        max_terms: 5,
        mixed_modes: true,
    }
}

/// Signal cascades: up to 8 signals (each sum may read every earlier one), many terms,
/// modes per sum.
pub fn cascade() -> Shape {
    Shape {
        port_word: 2..=20,
        port_frac: -4..=24,
        coef_word: 2..=24,
        coef_frac: -6..=30,
        max_states: 6,
        max_signals: 8,
        max_terms: 9,
        mixed_modes: true,
    }
}

/// A random design: inputs, states and signals, sums with random terms, accumulators at
/// exactly the required width (designs beyond 128 bits do not validate: callers skip them).
pub fn arb_design(shape: Shape) -> impl Strategy<Value = Design> {
    let port_fmt = (
        any::<bool>(),
        shape.port_word.clone(),
        shape.port_frac.clone(),
    )
        .prop_map(|(s, w, f)| Format {
            signed: s,
            word: w,
            frac: f,
        });
    (
        prop::collection::vec(port_fmt.clone(), 1..=3),
        prop::collection::vec(port_fmt.clone(), 1..=2),
        prop::collection::vec(port_fmt.clone(), 0..=shape.max_states),
        prop::collection::vec(port_fmt, 0..=shape.max_signals),
        prop::collection::vec(
            (
                any::<i64>(),
                shape.coef_word.clone(),
                shape.coef_frac.clone(),
            ),
            1..=12,
        ),
        any::<u64>(),
        arb_rounding(),
        arb_overflow(),
    )
        .prop_map(
            move |(ins, outs, states, signals, coefs, seed, rounding, overflow)| {
                let coefficients: Vec<Coefficient> = coefs
                    .iter()
                    .enumerate()
                    .map(|(i, &(raw, w, f))| {
                        let fmt = Format::s(w, f);
                        let raw = fmt.wrap(raw as i128).0 as i64;
                        Coefficient {
                            name: format!("c{i}"),
                            raw,
                            format: fmt,
                            value: fmt.to_real(raw),
                        }
                    })
                    .collect();
                let mut d = Design {
                    format_version: qforge_model::FORMAT_VERSION,
                    name: "t".into(),
                    generator: "test".into(),
                    sample_rate_hz: 1.0,
                    realization: "random".into(),
                    inputs: ins
                        .iter()
                        .enumerate()
                        .map(|(i, &f)| Port {
                            name: format!("i{i}"),
                            format: f,
                        })
                        .collect(),
                    outputs: outs
                        .iter()
                        .enumerate()
                        .map(|(i, &f)| Port {
                            name: format!("o{i}"),
                            format: f,
                        })
                        .collect(),
                    states: states
                        .iter()
                        .enumerate()
                        .map(|(i, &f)| Register {
                            name: format!("x{i}"),
                            format: f,
                            note: String::new(),
                        })
                        .collect(),
                    signals: signals
                        .iter()
                        .enumerate()
                        .map(|(i, &f)| Register {
                            name: format!("w{i}"),
                            format: f,
                            note: String::new(),
                        })
                        .collect(),
                    coefficients,
                    sums: vec![],
                    latency: 1,
                    clocks_per_sample: 1,
                    schedule: None,
                };
                let mut rng = seed;
                let mut next = || {
                    rng ^= rng << 13;
                    rng ^= rng >> 7;
                    rng ^= rng << 17;
                    rng
                };
                let mut targets: Vec<Target> = (0..signals.len()).map(Target::Signal).collect();
                targets.extend((0..outs.len()).map(Target::Output));
                targets.extend((0..states.len()).map(Target::State));
                let mut written_signals = 0;
                for t in targets {
                    let mut ops: Vec<Operand> = (0..ins.len()).map(Operand::Input).collect();
                    ops.extend((0..states.len()).map(Operand::State));
                    ops.extend((0..written_signals).map(Operand::Signal));
                    let n_terms = (next() % shape.max_terms) as usize;
                    let terms: Vec<Term> = (0..n_terms)
                        .map(|_| Term {
                            coef: if next() % 4 == 0 {
                                None
                            } else {
                                Some((next() % d.coefficients.len() as u64) as usize)
                            },
                            operand: ops[(next() % ops.len() as u64) as usize],
                        })
                        .collect();
                    if let Target::Signal(_) = t {
                        written_signals += 1;
                    }
                    let (rounding, overflow) = if shape.mixed_modes {
                        let m = next();
                        (
                            if m & 1 == 0 {
                                Rounding::Floor
                            } else {
                                Rounding::Nearest
                            },
                            if m & 2 == 0 {
                                Overflow::Wrap
                            } else {
                                Overflow::Saturate
                            },
                        )
                    } else {
                        (rounding, overflow)
                    };
                    let mut s = Sum {
                        target: t,
                        terms,
                        acc_width: 0,
                        acc_frac: 0,
                        rounding,
                        overflow,
                        note: String::new(),
                    };
                    let finest = s
                        .terms
                        .iter()
                        .map(|t| d.term_frac(t).unwrap())
                        .max()
                        .unwrap_or(0);
                    s.acc_frac = finest + (next() % 3) as i32;
                    s.acc_width = d.required_acc_width(&s).unwrap_or(200);
                    d.sums.push(s);
                }
                d
            },
        )
}

/// `n` input rows: uniform codes over each port's range, a quarter of them at the range's
/// ends (so that saturation and wrap fire).
pub fn random_inputs(d: &Design, n: usize, seed: u64) -> Vec<Vec<i64>> {
    let mut rng = seed | 1;
    let mut next = move || {
        rng ^= rng << 13;
        rng ^= rng >> 7;
        rng ^= rng << 17;
        rng
    };
    (0..n)
        .map(|_| {
            d.inputs
                .iter()
                .map(|p| {
                    let (lo, hi) = (p.format.min_raw(), p.format.max_raw());
                    let r = next();
                    match r % 8 {
                        0 => lo as i64,
                        1 => hi as i64,
                        _ => {
                            let span = (hi - lo + 1) as u128;
                            (lo + (next() as u128 % span) as i128) as i64
                        }
                    }
                })
                .collect()
        })
        .collect()
}

/// A valid folded schedule of `d` on one unit: every nonzero term in sum order, a stall
/// before an op that reads a signal not yet written. Returns the design with it.
pub fn fold_serial(d: &Design) -> Design {
    let mut f = d.clone();
    let mut unit = MacUnit {
        operand_width: 1,
        coef_width: 2,
        acc_width: 1,
    };
    let mut ops = Vec::new();
    let mut writes = Vec::new();
    let mut cycle = 0u32;
    let mut sig_write: Vec<Option<u32>> = vec![None; d.signals.len()];
    for (si, s) in d.sums.iter().enumerate() {
        let mut last = None;
        for (ti, t) in s.terms.iter().enumerate() {
            let c = t.coef.map_or(1, |c| d.coefficients[c].raw);
            if c == 0 {
                continue;
            }
            if let Operand::Signal(j) = t.operand {
                if let Some(w) = sig_write[j] {
                    cycle = cycle.max(w + 1);
                }
            }
            let of = d.operand_format(t.operand).unwrap();
            unit.operand_width = unit.operand_width.max(signed_bits(of));
            if let Some(ci) = t.coef {
                unit.coef_width = unit.coef_width.max(signed_bits(d.coefficients[ci].format));
            }
            unit.acc_width = unit.acc_width.max(s.acc_width);
            ops.push(Op {
                cycle,
                unit: 0,
                sum: si as u32,
                term: ti as u32,
                shift: (s.acc_frac - d.term_frac(t).unwrap()) as u32,
                first: last.is_none(),
            });
            last = Some(cycle);
            cycle += 1;
        }
        let w = match last {
            Some(c) => Write {
                sum: si as u32,
                unit: Some(0),
                cycle: c + WRITE_DELAY,
            },
            None => Write {
                sum: si as u32,
                unit: None,
                cycle: 0,
            },
        };
        if let Target::Signal(j) = s.target {
            sig_write[j] = w.unit.map(|_| w.cycle);
        }
        writes.push(w);
    }
    let cycles = writes
        .iter()
        .filter(|w| w.unit.is_some())
        .map(|w| w.cycle + 2)
        .max()
        .unwrap_or(1);
    f.schedule = Some(Schedule {
        units: vec![unit],
        ops,
        writes,
        cycles,
    });
    f.clocks_per_sample = cycles;
    f.latency = cycles + 1;
    f
}
