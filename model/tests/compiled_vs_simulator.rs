//! The compiled program against the reference [`Simulator`], `==` sample for sample, on
//! random designs (fixed seeds): one channel in frames of random lengths, many channels
//! in a bank, and folded designs against the register-by-register `run_folded`. A
//! coverage count proves the random designs reach every kernel the compiler has (lanes,
//! overflow kernels, dense and sparse blocks, left shifts, signal cascades) and that
//! saturation and wrap fire.

mod common;

use common::{arb_design, cascade, classic, fold_serial, random_inputs, runner, wide, Shape};
use proptest::prelude::*;
use qforge_model::ir::{Coefficient, Design, Operand, Port, Register, Sum, Target, Term};
use qforge_model::{
    run_folded, Compiled, CompiledBank, Format, ModelError, Overflow, Rounding, Simulator,
};
use std::collections::BTreeMap;
use std::sync::Mutex;

/// What the random designs reached (summed over the cases of one test).
#[derive(Default)]
struct Coverage(BTreeMap<&'static str, u64>);

impl Coverage {
    fn add(&mut self, key: &'static str, n: u64) {
        *self.0.entry(key).or_default() += n;
    }

    fn record(&mut self, d: &Design, c: &Compiled, sim: &Simulator) {
        self.add("designs", 1);
        for line in c.describe() {
            // "fused R x W (N runs: ...)": three runs (all three overflow kernels) take the
            // per-run dispatch (`fused_rows_of_three_kernels`: random designs rarely do).
            if let Some(runs) = line
                .strip_prefix("fused ")
                .and_then(|l| l.split_once(" ("))
                .and_then(|(_, r)| r.split_whitespace().next())
                .and_then(|n| n.parse::<usize>().ok())
            {
                self.add(
                    if runs > 2 {
                        "fused 3+ runs"
                    } else {
                        "fused 1-2 runs"
                    },
                    1,
                );
            }
            if line.starts_with("i64") && !line.contains("dense") {
                self.add("i64 sparse", 1);
            }
            for key in [
                "i64", "i128", "general", "dense", "fused", "in-range", "saturate", "wrap",
            ] {
                if line.split_whitespace().any(|w| w == key) {
                    self.add(key, 1);
                }
            }
        }
        for (s, &n) in d.sums.iter().zip(&sim.stats().overflow_events) {
            if n > 0 {
                self.add(
                    match s.overflow {
                        Overflow::Saturate => "saturation fired",
                        Overflow::Wrap => "wrap fired",
                    },
                    1,
                );
            }
            let f = d.target_format(s.target).unwrap();
            if s.acc_frac < f.frac {
                self.add("left shift", 1);
            }
            if s.acc_frac > f.frac {
                self.add(
                    match s.rounding {
                        Rounding::Floor => "right shift floor",
                        Rounding::Nearest => "right shift nearest",
                    },
                    1,
                );
            }
            if s.acc_width > 64 {
                self.add("acc > 64 bits", 1);
            }
            if s.terms
                .iter()
                .any(|t| matches!(t.operand, Operand::Signal(_)))
            {
                self.add("reads a signal", 1);
            }
        }
        if d.inputs.iter().any(|p| !p.format.signed) {
            self.add("unsigned input", 1);
        }
    }

    fn require(&self, keys: &[&str]) {
        for k in keys {
            assert!(
                self.0.get(k).copied().unwrap_or(0) > 0,
                "no random design reached `{k}`: {:?}",
                self.0
            );
        }
        eprintln!("coverage: {:?}", self.0);
    }
}

/// Compiled `==` Simulator on one design: the whole run, the same run in frames of random
/// lengths (state carries over), and a bank of channels with different inputs each.
fn check_design(d: &Design, seed: u64, cov: &Mutex<Coverage>) -> Result<(), TestCaseError> {
    let n = 48;
    let rows = random_inputs(d, n, seed);
    let flat: Vec<i64> = rows.concat();
    let mut sim = Simulator::new(d).unwrap();
    let want = sim.run(&flat).unwrap();
    let mut c = d.compile().unwrap();
    let got = c.run(&flat).unwrap();
    prop_assert_eq!(&got, &want, "one frame");
    prop_assert_eq!(c.state(), sim.state());
    // Frames of 1, 2, 3, ... samples: the state carries over between calls.
    c.reset();
    let (ni, no) = (d.inputs.len(), d.outputs.len());
    let mut framed = vec![0i64; n * no];
    let (mut k, mut len) = (0, 1);
    while k < n {
        let m = len.min(n - k);
        c.process(
            &flat[k * ni..(k + m) * ni],
            &mut framed[k * no..(k + m) * no],
        )
        .unwrap();
        k += m;
        len += 1;
    }
    prop_assert_eq!(&framed, &want, "frames");
    // A bank of channels: channel ch gets the rows of seed + ch.
    for channels in [1usize, 3, 8, 11] {
        let per: Vec<Vec<Vec<i64>>> = (0..channels)
            .map(|ch| random_inputs(d, n, seed.wrapping_add(ch as u64 * 7919)))
            .collect();
        let mut inputs = vec![0i64; n * ni * channels];
        for (ch, rows) in per.iter().enumerate() {
            for (k, row) in rows.iter().enumerate() {
                for (i, &x) in row.iter().enumerate() {
                    inputs[(k * ni + i) * channels + ch] = x;
                }
            }
        }
        let mut bank = CompiledBank::new(d, channels).unwrap();
        let mut out = vec![0i64; n * no * channels];
        // Two frames, to carry the state over.
        let half = n / 2;
        bank.process(
            &inputs[..half * ni * channels],
            &mut out[..half * no * channels],
        )
        .unwrap();
        bank.process(
            &inputs[half * ni * channels..],
            &mut out[half * no * channels..],
        )
        .unwrap();
        for (ch, rows) in per.iter().enumerate() {
            let mut s = Simulator::new(d).unwrap();
            let want = s.run(&rows.concat()).unwrap();
            for k in 0..n {
                for j in 0..no {
                    prop_assert_eq!(
                        out[(k * no + j) * channels + ch],
                        want[k * no + j],
                        "bank of {}: channel {} sample {} output {}",
                        channels,
                        ch,
                        k,
                        j
                    );
                }
            }
        }
    }
    cov.lock().unwrap().record(d, &c, &sim);
    Ok(())
}

fn run_shape(shape: Shape, cases: u32) -> Coverage {
    let cov = Mutex::new(Coverage::default());
    runner(cases)
        .run(&(arb_design(shape), any::<u64>()), |(d, seed)| {
            prop_assume!(d.validate().is_ok());
            check_design(&d, seed, &cov)
        })
        .unwrap();
    cov.into_inner().unwrap()
}

#[test]
fn compiled_matches_simulator_classic_designs() {
    let cov = run_shape(classic(), 400);
    cov.require(&[
        "i64",
        "i128",
        "dense",
        "fused",
        "fused 1-2 runs",
        "i64 sparse",
        "in-range",
        "saturate",
        "wrap",
        "saturation fired",
        "wrap fired",
        "left shift",
        "right shift floor",
        "right shift nearest",
        "reads a signal",
        "unsigned input",
    ]);
}

#[test]
fn compiled_matches_simulator_wide_designs() {
    let cov = run_shape(wide(), 300);
    // (The general kernel, for left shifts beyond 127 bits, is too rare here: see
    // `huge_left_shift_takes_the_general_kernel`.)
    cov.require(&[
        "i128",
        "acc > 64 bits",
        "saturation fired",
        "wrap fired",
        "left shift",
    ]);
}

#[test]
fn compiled_matches_simulator_signal_cascades() {
    let cov = run_shape(cascade(), 300);
    cov.require(&[
        "i64",
        "dense",
        "reads a signal",
        "saturation fired",
        "wrap fired",
    ]);
}

/// Folded designs compute the IR's integers per sample: the compiled program (which
/// ignores the schedule) equals the register-by-register execution of a serial schedule.
#[test]
fn compiled_matches_run_folded() {
    let folded = std::sync::atomic::AtomicU32::new(0);
    runner(200)
        .run(&(arb_design(classic()), any::<u64>()), |(d, seed)| {
            prop_assume!(d.validate().is_ok());
            let f = fold_serial(&d);
            prop_assert!(f.validate().is_ok(), "{:?}", f.validate());
            let flat = random_inputs(&f, 32, seed).concat();
            let hw = run_folded(&f, f.schedule.as_ref().unwrap(), &flat);
            let mut c = f.compile().unwrap();
            prop_assert_eq!(c.run(&flat).unwrap(), hw);
            folded.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
            Ok(())
        })
        .unwrap();
    let folded = folded.into_inner();
    assert!(folded >= 100, "only {folded} folded designs validated");
}

fn one_sum_design(
    input: Format,
    coef: (i64, Format),
    out: Format,
    state: Format,
    acc_frac: i32,
) -> Design {
    let mut d = Design {
        format_version: qforge_model::FORMAT_VERSION,
        name: "t".into(),
        generator: "test".into(),
        sample_rate_hz: 1.0,
        realization: "x".into(),
        inputs: vec![Port {
            name: "u".into(),
            format: input,
        }],
        outputs: vec![Port {
            name: "y".into(),
            format: out,
        }],
        states: vec![Register {
            name: "x".into(),
            format: state,
            note: String::new(),
        }],
        signals: vec![],
        coefficients: vec![Coefficient {
            name: "k".into(),
            raw: coef.0,
            format: coef.1,
            value: coef.1.to_real(coef.0),
        }],
        sums: vec![],
        latency: 1,
        clocks_per_sample: 1,
        schedule: None,
    };
    for target in [Target::Output(0), Target::State(0)] {
        let mut s = Sum {
            target,
            terms: vec![
                Term {
                    coef: Some(0),
                    operand: Operand::Input(0),
                },
                Term {
                    coef: Some(0),
                    operand: Operand::State(0),
                },
            ],
            acc_width: 0,
            acc_frac,
            rounding: Rounding::Nearest,
            overflow: Overflow::Saturate,
            note: String::new(),
        };
        s.acc_width = d.required_acc_width(&s).unwrap();
        d.sums.push(s);
    }
    d
}

#[test]
fn errors_are_checked_before_anything_runs() {
    let d = one_sum_design(
        Format::s(16, 15),
        (3, Format::s(4, 1)),
        Format::s(16, 15),
        Format::s(16, 15),
        16,
    );
    let mut c = d.compile().unwrap();
    let mut y = [0i64; 2];
    assert_eq!(
        c.process(&[1, 40000], &mut y),
        Err(ModelError::InputOutOfRange { input: 0 })
    );
    assert_eq!(c.state(), &[0]);
    assert_eq!(
        c.process(&[1, 2], &mut [0i64; 3]),
        Err(ModelError::OutputCount { expected: 2 })
    );
    c.process(&[32767, 32767], &mut y).unwrap();
    let mut sim = Simulator::new(&d).unwrap();
    assert_eq!(sim.run(&[32767, 32767]).unwrap(), y.to_vec());
    assert_eq!(y[0], 32767, "1.5 * (1 - 2^-15) saturates at s16.15");
    let mut bank = CompiledBank::new(&d, 2).unwrap();
    assert_eq!(
        bank.process(&[1, 2, 3], &mut [0i64; 3]),
        Err(ModelError::InputCount { expected: 1 })
    );
    assert!(CompiledBank::new(&d, 0).is_err());
    // A u64 format's codes do not fit i64.
    let u64d = one_sum_design(
        Format::s(16, 15),
        (3, Format::s(4, 1)),
        Format::u(64, 15),
        Format::s(16, 15),
        16,
    );
    assert_eq!(u64d.compile().err(), Some(ModelError::UnsignedWord64));
}

/// A left shift so large that the lanes cannot fold it: the general kernel, checked
/// against the simulator on codes that wrap and saturate.
#[test]
fn huge_left_shift_takes_the_general_kernel() {
    for overflow in [Overflow::Wrap, Overflow::Saturate] {
        let mut d = one_sum_design(
            Format::s(40, 0),
            (i64::MAX >> 1, Format::s(64, 0)),
            Format::s(64, 100),
            Format::s(8, 0),
            0,
        );
        for s in &mut d.sums {
            s.overflow = overflow;
        }
        assert!(d.validate().is_ok());
        let mut c = d.compile().unwrap();
        assert!(
            c.describe().iter().any(|l| l.starts_with("general")),
            "{:?}",
            c.describe()
        );
        let inputs: Vec<i64> = vec![1, -1, 0, (1 << 39) - 1, -(1 << 39), 12345, 0, 0];
        let want = Simulator::new(&d).unwrap().run(&inputs).unwrap();
        assert_eq!(c.run(&inputs).unwrap(), want);
    }
}

/// The input range check (one pass per frame, specialized by input count and by whether
/// every input shares one format) refuses exactly the codes outside each input's format,
/// for one channel and for a bank, with mixed signed, unsigned and 64-bit formats.
#[test]
fn input_range_check_is_exact_per_format() {
    let pool = [
        Format::s(16, 15),
        Format::u(8, 0),
        Format::s(64, 0),
        Format::s(3, 1),
        Format::u(63, 2),
    ];
    let mut checked = 0;
    for n_in in [1usize, 2, 3, 5, 9] {
        for uniform in [false, true] {
            let mut d = one_sum_design(
                Format::s(16, 15),
                (3, Format::s(4, 1)),
                Format::s(16, 15),
                Format::s(16, 15),
                16,
            );
            let formats: Vec<Format> = (0..n_in)
                .map(|i| {
                    if uniform {
                        pool[0]
                    } else {
                        pool[(i + 1) % pool.len()]
                    }
                })
                .collect();
            d.inputs = formats
                .iter()
                .enumerate()
                .map(|(i, &f)| Port {
                    name: format!("u{i}"),
                    format: f,
                })
                .collect();
            // The one sum reads input 0 only if its format keeps the sum in range.
            if d.validate().is_err() {
                continue;
            }
            let mid: Vec<i64> = formats.iter().map(|f| f.min_raw() as i64 / 2).collect();
            for (i, f) in formats.iter().enumerate() {
                let (lo, hi) = (f.min_raw(), f.max_raw());
                for (code, ok) in [(lo, true), (hi, true), (lo - 1, false), (hi + 1, false)] {
                    let Ok(code) = i64::try_from(code) else {
                        continue;
                    };
                    for channels in [1usize, 3] {
                        // Three samples; the code at sample 1 of the last channel.
                        let mut frame = Vec::new();
                        for k in 0..3 {
                            for (j, &m) in mid.iter().enumerate() {
                                for ch in 0..channels {
                                    let hit = k == 1 && j == i && ch == channels - 1;
                                    frame.push(if hit { code } else { m });
                                }
                            }
                        }
                        let want = if ok {
                            Ok(())
                        } else {
                            Err(ModelError::InputOutOfRange { input: i })
                        };
                        let mut y = vec![0i64; 3 * channels];
                        let got = if channels == 1 {
                            d.compile().unwrap().process(&frame, &mut y)
                        } else {
                            CompiledBank::new(&d, channels)
                                .unwrap()
                                .process(&frame, &mut y)
                        };
                        assert_eq!(got, want, "{n_in} inputs {formats:?}: input {i} = {code}");
                        checked += 1;
                    }
                }
            }
        }
    }
    // Every shape ran (none skipped by validate), out-of-range codes included.
    assert!(checked >= 150, "only {checked} checks ran");
}

/// A fused design whose rows need all three overflow kernels (in range, saturate, wrap),
/// interleaved in row order: the rows are grouped by kernel (three runs, the per-run
/// dispatch) and still write their own states and outputs, `==` the simulator.
#[test]
fn fused_rows_of_three_kernels() {
    let mut d = one_sum_design(
        Format::s(8, 7),
        (3, Format::s(4, 1)),
        Format::s(8, 7),
        Format::s(8, 7),
        9,
    );
    let st = |i: usize| Register {
        name: format!("x{i}"),
        format: Format::s(8, 7),
        note: String::new(),
    };
    d.states = (0..4).map(st).collect();
    d.outputs.push(Port {
        name: "y1".into(),
        format: Format::s(8, 7),
    });
    d.coefficients.push(Coefficient {
        name: "q".into(),
        raw: 1,
        format: Format::s(4, 2),
        value: 0.25,
    });
    // (target, coefficient, overflow): 1.5 x u overflows s8.7 (saturate or wrap), 0.25 x u
    // does not (in range).
    let rows = [
        (Target::State(0), 0, Overflow::Wrap),
        (Target::State(1), 1, Overflow::Saturate),
        (Target::State(2), 0, Overflow::Saturate),
        (Target::State(3), 1, Overflow::Wrap),
        (Target::Output(1), 0, Overflow::Wrap),
    ];
    let template = d.sums[0].clone();
    d.sums.truncate(1); // output 0 = 1.5 (u + x0), saturating
    for (target, coef, overflow) in rows {
        let prev = match target {
            Target::State(i) if i > 0 => Operand::State(i - 1),
            _ => Operand::State(3),
        };
        let mut s = Sum {
            target,
            terms: vec![
                Term {
                    coef: Some(coef),
                    operand: Operand::Input(0),
                },
                Term {
                    coef: Some(1),
                    operand: prev,
                },
            ],
            overflow,
            ..template.clone()
        };
        s.acc_width = d.required_acc_width(&s).unwrap();
        d.sums.push(s);
    }
    d.validate().unwrap();
    let mut c = d.compile().unwrap();
    let fused = c.describe().into_iter().find(|l| l.starts_with("fused"));
    assert!(
        fused.as_deref().is_some_and(|l| l.contains("(3 runs")),
        "{:?}",
        c.describe()
    );
    let u: Vec<i64> = (0..200).map(|k| ((k * 37 + 11) % 256) - 128).collect();
    let mut sim = Simulator::new(&d).unwrap();
    assert_eq!(c.run(&u).unwrap(), sim.run(&u).unwrap());
    assert_eq!(c.state(), sim.state());
    let events = &sim.stats().overflow_events;
    assert!(events.iter().filter(|&&n| n > 0).count() >= 4, "{events:?}");
}
