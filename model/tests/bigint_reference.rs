//! The model's quantization and execution against a big-integer reference written
//! directly from FIXED_POINT.md, on random values, formats and designs (fixed seeds).

mod common;

use common::{arb_design, arb_overflow, arb_rounding, classic, runner};
use num_bigint::BigInt;
use num_traits::{One, Signed, Zero};
use proptest::prelude::*;
use qforge_model::ir::{Coefficient, Design, Operand, Port, Sum, Target, Term};
use qforge_model::{quantize, Format, Overflow, Rounding, Simulator};

/// FIXED_POINT.md "quantize", with unbounded integers and floor division.
fn reference_quantize(
    x: &BigInt,
    fx: i32,
    to: Format,
    rounding: Rounding,
    overflow: Overflow,
) -> (BigInt, bool) {
    let s = fx - to.frac;
    let shifted = if s <= 0 {
        x * (BigInt::one() << (-s) as usize)
    } else {
        let d = BigInt::one() << s as usize;
        let num = match rounding {
            Rounding::Floor => x.clone(),
            Rounding::Nearest => x + (BigInt::one() << (s - 1) as usize),
        };
        floor_div(&num, &d)
    };
    let (lo, hi) = if to.signed {
        (
            -(BigInt::one() << (to.word - 1) as usize),
            (BigInt::one() << (to.word - 1) as usize) - 1,
        )
    } else {
        (BigInt::zero(), (BigInt::one() << to.word as usize) - 1)
    };
    if shifted >= lo && shifted <= hi {
        return (shifted, false);
    }
    let v = match overflow {
        Overflow::Saturate => {
            if shifted < lo {
                lo
            } else {
                hi
            }
        }
        Overflow::Wrap => {
            let m = BigInt::one() << to.word as usize;
            let mut r = ((&shifted % &m) + &m) % &m;
            if to.signed && r >= (BigInt::one() << (to.word - 1) as usize) {
                r -= &m;
            }
            r
        }
    };
    (v, true)
}

fn floor_div(a: &BigInt, d: &BigInt) -> BigInt {
    let q = a / d;
    if (a % d).is_zero() || !a.is_negative() {
        q
    } else {
        q - 1
    }
}

fn arb_format() -> impl Strategy<Value = Format> {
    (any::<bool>(), 1u32..=64, -40i32..=100).prop_map(|(s, w, f)| Format {
        signed: s,
        word: w,
        frac: f,
    })
}

#[test]
fn quantize_matches_bigint_reference() {
    // Values up to 125 bits (an accumulator of at most 128 bits leaves room for the
    // rounding constant), every format, both modes.
    let strat = (
        any::<i128>(),
        0u32..=125,
        -60i32..=160,
        arb_format(),
        arb_rounding(),
        arb_overflow(),
    );
    runner(20_000)
        .run(&strat, |(x, bits, fx, to, r, o)| {
            let x = x >> (127 - bits.min(126));
            let got = quantize(x, fx, to, r, o);
            let (want, ovf) = reference_quantize(&BigInt::from(x), fx, to, r, o);
            prop_assert_eq!(
                BigInt::from(got.raw),
                want,
                "x={} fx={} to={} {:?} {:?}",
                x,
                fx,
                to,
                r,
                o
            );
            prop_assert_eq!(got.overflowed, ovf);
            Ok(())
        })
        .unwrap();
}

#[test]
fn from_real_matches_floor_half_up() {
    let strat = (-1.0e6f64..1.0e6, arb_format());
    runner(20_000)
        .run(&strat, |(x, f)| {
            let (raw, sat) = f.from_real(x).unwrap();
            // Reference: exact rational x * 2^f + 1/2, floored, then saturated.
            let scaled = x * 2f64.powi(f.frac); // exact power-of-two scaling in range
            prop_assume!(scaled.is_finite() && scaled.abs() < 1e300);
            let want = (scaled + 0.5).floor();
            let (lo, hi) = (f.min_raw() as f64, f.max_raw() as f64);
            let want_sat = want < lo || want > hi;
            let want = want.clamp(lo, hi);
            if scaled.abs() < 4.0e15 {
                prop_assert_eq!(raw as f64, want);
                prop_assert_eq!(sat, want_sat);
            }
            Ok(())
        })
        .unwrap();
}

/// Executes a design with big integers, straight from FIXED_POINT.md.
fn reference_run(d: &Design, inputs: &[Vec<i64>]) -> Vec<Vec<BigInt>> {
    let mut states: Vec<BigInt> = vec![BigInt::zero(); d.states.len()];
    let mut outs = Vec::new();
    for u in inputs {
        let mut signals: Vec<BigInt> = vec![BigInt::zero(); d.signals.len()];
        let mut next = states.clone();
        let mut y = vec![BigInt::zero(); d.outputs.len()];
        for s in &d.sums {
            let mut acc = BigInt::zero();
            for t in &s.terms {
                let v = match t.operand {
                    Operand::Input(i) => BigInt::from(u[i]),
                    Operand::State(i) => states[i].clone(),
                    Operand::Signal(i) => signals[i].clone(),
                };
                let c = t
                    .coef
                    .map_or(BigInt::one(), |c| BigInt::from(d.coefficients[c].raw));
                let shift = s.acc_frac - d.term_frac(t).unwrap();
                acc += (c * v) << shift as usize;
            }
            let f = d.target_format(s.target).unwrap();
            let (q, _) = reference_quantize(&acc, s.acc_frac, f, s.rounding, s.overflow);
            match s.target {
                Target::Output(i) => y[i] = q,
                Target::State(i) => next[i] = q,
                Target::Signal(i) => signals[i] = q,
            }
        }
        states = next;
        outs.push(y);
    }
    outs
}

#[test]
fn simulator_matches_bigint_reference_on_random_designs() {
    runner(600)
        .run(&(arb_design(classic()), any::<u64>()), |(d, seed)| {
            prop_assume!(d.validate().is_ok());
            let mut sim = Simulator::new(&d).unwrap();
            let mut rng = seed | 1;
            let inputs: Vec<Vec<i64>> = (0..64)
                .map(|_| {
                    d.inputs
                        .iter()
                        .map(|p| {
                            rng ^= rng << 13;
                            rng ^= rng >> 7;
                            rng ^= rng << 17;
                            let span = (p.format.max_raw() - p.format.min_raw() + 1) as u128;
                            (p.format.min_raw() + (rng as u128 % span) as i128) as i64
                        })
                        .collect()
                })
                .collect();
            let want = reference_run(&d, &inputs);
            let flat: Vec<i64> = inputs.concat();
            let got = sim.run(&flat).unwrap();
            // The per-sample path (general plan) agrees with the batch path (which may
            // take the fixed-width dense kernel).
            let stats = sim.stats().clone();
            sim.reset();
            let mut y = vec![0i64; d.outputs.len()];
            let mut stepped = Vec::new();
            for row in &inputs {
                sim.step(row, &mut y).unwrap();
                stepped.extend_from_slice(&y);
            }
            prop_assert_eq!(&stepped, &got);
            prop_assert_eq!(sim.stats(), &stats);
            for (k, w) in want.iter().enumerate() {
                for (j, wj) in w.iter().enumerate() {
                    prop_assert_eq!(
                        &BigInt::from(got[k * d.outputs.len() + j]),
                        wj,
                        "sample {} output {}",
                        k,
                        j
                    );
                }
            }
            Ok(())
        })
        .unwrap();
}

#[test]
fn validate_rejects_narrow_accumulator() {
    let d = Design {
        format_version: qforge_model::FORMAT_VERSION,
        name: "t".into(),
        generator: "test".into(),
        sample_rate_hz: 1.0,
        realization: "x".into(),
        inputs: vec![Port {
            name: "u".into(),
            format: Format::s(16, 15),
        }],
        outputs: vec![Port {
            name: "y".into(),
            format: Format::s(16, 15),
        }],
        states: vec![],
        signals: vec![],
        coefficients: vec![Coefficient {
            name: "k".into(),
            raw: 3,
            format: Format::s(4, 1),
            value: 1.5,
        }],
        sums: vec![Sum {
            target: Target::Output(0),
            terms: vec![Term {
                coef: Some(0),
                operand: Operand::Input(0),
            }],
            acc_width: 18,
            acc_frac: 16,
            rounding: Rounding::Nearest,
            overflow: Overflow::Saturate,
            note: String::new(),
        }],
        latency: 1,
        clocks_per_sample: 1,
        schedule: None,
    };
    // 3 * [-32768, 32767] = [-98304, 98301], + rounding 1 -> needs 18 bits.
    assert_eq!(d.required_acc_width(&d.sums[0]), Some(18));
    assert!(d.validate().is_ok());
    let mut narrow = d.clone();
    narrow.sums[0].acc_width = 17;
    assert!(matches!(
        narrow.validate(),
        Err(qforge_model::ModelError::AccumulatorTooNarrow {
            sum: 0,
            stored: 17,
            needed: 18
        })
    ));
    let mut sim = Simulator::new(&d).unwrap();
    let mut y = [0i64];
    sim.step(&[32767], &mut y).unwrap();
    assert_eq!(y[0], 32767); // 1.5 * (1 - 2^-15) saturates at s16.15
    assert_eq!(sim.stats().overflow_events, vec![1]);
    assert!(sim.step(&[40000], &mut y).is_err());
    let json = d.to_json();
    assert_eq!(Design::from_json(&json).unwrap(), d);
}
