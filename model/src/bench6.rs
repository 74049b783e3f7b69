//! The benchmark design `bench6` and its hand-written i64 loop: the baseline the compiled
//! program (`cargo bench -p qforge-model`) and the emitted Rust backend are measured
//! against (issue 14: compiled >= 0.9x, emitted Rust >= 1x the hand loop).
//!
//! The loop is written the way one writes such a loop by hand: indexed, fixed sizes.
#![allow(clippy::needless_range_loop)]

use crate::ir::{Coefficient, Design, Operand, Port, Register, Sum, Target, Term};
use crate::{Format, Overflow, Rounding};

/// States of the benchmark design.
pub const N: usize = 6;
/// Inputs of the benchmark design.
pub const M: usize = 2;
// Coefficients s18.17 (|c| < 1), states s24.20, inputs s16.15; products have 37 fraction
// bits; the state update drops 17 bits with round half up.
const CF: i32 = 17;
const XF: i32 = 20;
const UF: i32 = 15;

/// Its raw coefficients `(A, B, C, D)` (format s18.17).
#[allow(clippy::type_complexity)]
pub fn coefficients() -> ([[i64; N]; N], [[i64; M]; N], [i64; N], [i64; M]) {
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

/// The benchmark design `bench6`: 6 states, 2 inputs, one output, dense A.
pub fn design() -> Design {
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
        format_version: crate::FORMAT_VERSION,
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
#[derive(Debug, Clone)]
pub struct Hand {
    a: [[i64; N]; N],
    b: [[i64; M]; N],
    c: [i64; N],
    d: [i64; M],
    x: [i64; N],
}

impl Hand {
    /// The loop at the zero state.
    pub fn new() -> Hand {
        let (a, b, c, d) = coefficients();
        Hand {
            a,
            b,
            c,
            d,
            x: [0; N],
        }
    }

    /// Back to the zero state.
    pub fn reset(&mut self) {
        self.x = [0; N];
    }

    #[inline(always)]
    fn q(acc: i64) -> i64 {
        const S: u32 = (CF + XF - XF) as u32;
        const LO: i64 = -(1 << 23);
        const HI: i64 = (1 << 23) - 1;
        ((acc + (1 << (S - 1))) >> S).clamp(LO, HI)
    }

    /// Runs `u` (interleaved by sample, `M` per sample) into `y` (one per sample).
    pub fn run(&mut self, u: &[i64], y: &mut [i64]) {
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

impl Default for Hand {
    fn default() -> Hand {
        Hand::new()
    }
}
