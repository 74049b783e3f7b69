//! The bit-true simulator and the compiled program against a hand-written i64 loop
//! specialized to the same 6-state, 2-input design, in one run: prints samples/s of each
//! and their ratios to the hand-written loop, for 2^14..2^20 samples (linear scaling).
//! Run: `cargo bench -p qforge-model`.
//!
//! Targets: simulator >= 0.5x (issue: fixed-point core), compiled >= 0.9x (issue 14).

// The baseline is written the way one writes such a loop by hand: indexed, fixed sizes.
#![allow(clippy::needless_range_loop, clippy::type_complexity)]

use qforge_model::ir::{Coefficient, Design, Operand, Port, Register, Sum, Target, Term};
use qforge_model::{Format, Overflow, Rounding, Simulator};
use std::hint::black_box;
use std::time::Instant;

const N: usize = 6;
const M: usize = 2;
// Coefficients s18.17 (|c| < 1), states s24.20, inputs s16.15; products have 37 fraction
// bits; the state update drops 17 bits with round half up.
const CF: i32 = 17;
const XF: i32 = 20;
const UF: i32 = 15;

fn coefficients() -> ([[i64; N]; N], [[i64; M]; N], [i64; N], [i64; M]) {
    // A stable, dense A: 0.12 * a pseudo-random matrix (row sums < 1 keep it contractive).
    let mut s: u64 = 0x9E37_79B9_7F4A_7C15;
    let mut r = || {
        s ^= s << 13;
        s ^= s >> 7;
        s ^= s << 17;
        ((s >> 11) as f64 / (1u64 << 53) as f64) * 2.0 - 1.0
    };
    let q = |x: f64| (x * (1i64 << CF) as f64).round() as i64;
    let mut a = [[0i64; N]; N];
    let mut b = [[0i64; M]; N];
    let mut c = [0i64; N];
    let mut d = [0i64; M];
    for i in 0..N {
        for j in 0..N {
            a[i][j] = q(0.15 * r());
        }
        for j in 0..M {
            b[i][j] = q(0.5 * r());
        }
        c[i] = q(0.9 * r());
    }
    for j in 0..M {
        d[j] = q(0.5 * r());
    }
    (a, b, c, d)
}

fn design() -> Design {
    let (a, b, c, d) = coefficients();
    let cf = Format::s(18, CF);
    let mut coefs = Vec::new();
    let mut push = |name: String, raw: i64| {
        coefs.push(Coefficient {
            name,
            raw,
            format: cf,
            value: cf.to_real(raw),
        });
        coefs.len() - 1
    };
    let mut out_terms = Vec::new();
    for (i, &ci) in c.iter().enumerate() {
        out_terms.push(Term {
            coef: Some(push(format!("c{i}"), ci)),
            operand: Operand::State(i),
        });
    }
    for (j, &dj) in d.iter().enumerate() {
        // D u has 32 fraction bits; aligned to 37 by the accumulator.
        out_terms.push(Term {
            coef: Some(push(format!("d{j}"), dj)),
            operand: Operand::Input(j),
        });
    }
    let mut state_terms = Vec::new();
    for i in 0..N {
        let mut t = Vec::new();
        for j in 0..N {
            t.push(Term {
                coef: Some(push(format!("a{i}_{j}"), a[i][j])),
                operand: Operand::State(j),
            });
        }
        for j in 0..M {
            t.push(Term {
                coef: Some(push(format!("b{i}_{j}"), b[i][j])),
                operand: Operand::Input(j),
            });
        }
        state_terms.push(t);
    }
    let sum = |target, terms| Sum {
        target,
        terms,
        acc_width: 64,
        acc_frac: CF + XF,
        rounding: Rounding::Nearest,
        overflow: Overflow::Saturate,
        note: String::new(),
    };
    let mut sums = vec![sum(Target::Output(0), out_terms)];
    for (i, t) in state_terms.into_iter().enumerate() {
        sums.push(sum(Target::State(i), t));
    }
    let mut d = Design {
        format_version: qforge_model::FORMAT_VERSION,
        name: "bench6".into(),
        generator: "bench".into(),
        sample_rate_hz: 1.0,
        realization: "given".into(),
        inputs: (0..M)
            .map(|j| Port {
                name: format!("u{j}"),
                format: Format::s(16, UF),
            })
            .collect(),
        outputs: vec![Port {
            name: "y".into(),
            format: Format::s(24, XF),
        }],
        states: (0..N)
            .map(|i| Register {
                name: format!("x{i}"),
                format: Format::s(24, XF),
                note: String::new(),
            })
            .collect(),
        signals: vec![],
        coefficients: coefs,
        sums,
        latency: 1,
        clocks_per_sample: 1,
        schedule: None,
    };
    for i in 0..d.sums.len() {
        d.sums[i].acc_width = d.required_acc_width(&d.sums[i]).unwrap();
        assert!(d.sums[i].acc_width <= 64);
    }
    d
}

/// The hand-written baseline: the same arithmetic, specialized (constant sizes, shifts).
struct Hand {
    a: [[i64; N]; N],
    b: [[i64; M]; N],
    c: [i64; N],
    d: [i64; M],
    x: [i64; N],
}

impl Hand {
    #[inline(always)]
    fn q(acc: i64) -> i64 {
        const S: u32 = (CF + XF - XF) as u32;
        const LO: i64 = -(1 << 23);
        const HI: i64 = (1 << 23) - 1;
        ((acc + (1 << (S - 1))) >> S).clamp(LO, HI)
    }

    fn run(&mut self, u: &[i64], y: &mut [i64]) {
        const US: u32 = (XF - UF) as u32; // align u*c (32 frac) to 37
        for (uk, yk) in u.chunks_exact(M).zip(y.iter_mut()) {
            let mut acc = 0i64;
            for i in 0..N {
                acc += self.c[i] * self.x[i];
            }
            for j in 0..M {
                acc += (self.d[j] * uk[j]) << US;
            }
            *yk = Self::q(acc);
            let mut nx = [0i64; N];
            for i in 0..N {
                let mut acc = 0i64;
                for j in 0..N {
                    acc += self.a[i][j] * self.x[j];
                }
                for j in 0..M {
                    acc += (self.b[i][j] * uk[j]) << US;
                }
                nx[i] = Self::q(acc);
            }
            self.x = nx;
        }
    }
}

fn inputs(n: usize) -> Vec<i64> {
    let mut s: u64 = 12345;
    (0..n * M)
        .map(|_| {
            s = s
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            ((s >> 48) as i64) - 32768
        })
        .collect()
}

fn best_of<F: FnMut()>(reps: usize, mut f: F) -> f64 {
    let mut best = f64::INFINITY;
    for _ in 0..reps {
        let t = Instant::now();
        f();
        best = best.min(t.elapsed().as_secs_f64());
    }
    best
}

fn main() {
    let d = design();
    let (a, b, c, dd) = coefficients();
    println!("bit-true simulator and compiled program vs hand-written i64 loop, 6 states, 2 inputs (best of 5)");
    let compiled = d.compile().unwrap();
    println!("compiled program: {}", compiled.describe().join("; "));
    println!(
        "{:>9} {:>14} {:>14} {:>14} {:>10} {:>10}",
        "samples", "sim samples/s", "comp samples/s", "hand samples/s", "sim/hand", "comp/hand"
    );
    for log2 in [14u32, 16, 18, 20] {
        let n = 1usize << log2;
        let u = inputs(n);
        let mut sim = Simulator::new(&d).unwrap();
        let mut hand = Hand {
            a,
            b,
            c,
            d: dd,
            x: [0; N],
        };
        // Both compute the same thing, bit for bit.
        let mut comp = compiled.clone();
        let y_model = sim.run(&u).unwrap();
        let mut y_hand = vec![0i64; n];
        hand.run(&u, &mut y_hand);
        assert_eq!(
            y_model, y_hand,
            "the hand-written loop and the model disagree"
        );
        let mut y_comp = vec![0i64; n];
        comp.process(&u, &mut y_comp).unwrap();
        assert_eq!(
            y_comp, y_model,
            "the compiled program and the model disagree"
        );
        let t_model = best_of(5, || {
            sim.reset();
            black_box(sim.run(black_box(&u)).unwrap());
        });
        let t_comp = best_of(5, || {
            comp.reset();
            comp.process(black_box(&u), black_box(&mut y_comp)).unwrap();
        });
        let t_hand = best_of(5, || {
            hand.x = [0; N];
            hand.run(black_box(&u), black_box(&mut y_hand));
        });
        println!(
            "{:>9} {:>14.3e} {:>14.3e} {:>14.3e} {:>10.3} {:>10.3}",
            n,
            n as f64 / t_model,
            n as f64 / t_comp,
            n as f64 / t_hand,
            t_hand / t_model,
            t_hand / t_comp
        );
    }
}
