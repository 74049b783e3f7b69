//! The float datapath: a realization (structure) before quantization.
//!
//! A [`FloatDatapath`] has exactly the shape of the IR ([`qforge_model::Design`]): ordered
//! sums of products writing states, signals and outputs, with the same evaluation rules
//! (states read the previous sample, signals are written before they are read), but with
//! real coefficients and no formats yet. Realizations build one; analysis reads its
//! [`NodeSystem`]; the optimizer chooses formats and lowers it into the IR. So every
//! structure (state space, modal, cascade, FIR) goes through one analysis and one lowering.

use crate::math::lti::StateSpace;
use nalgebra::{DMatrix, DVector};
pub use qforge_model::{Operand, Target};

/// One product `coef * operand` (an exact weight of one is written `1.0`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FTerm {
    /// Real coefficient.
    pub coef: f64,
    /// What it multiplies.
    pub operand: Operand,
}

/// A sum of products writing one target.
#[derive(Debug, Clone, PartialEq)]
pub struct FSum {
    /// What it writes.
    pub target: Target,
    /// Its terms.
    pub terms: Vec<FTerm>,
}

/// A realization before quantization.
#[derive(Debug, Clone, PartialEq)]
pub struct FloatDatapath {
    /// Realization name, e.g. `modal`, `balanced`, `sos_cascade`.
    pub realization: String,
    /// Number of inputs.
    pub n_inputs: usize,
    /// Number of outputs.
    pub n_outputs: usize,
    /// Names of the state registers.
    pub state_names: Vec<String>,
    /// Names of the intermediate signals.
    pub signal_names: Vec<String>,
    /// Sums, in evaluation order; each output and state written exactly once.
    pub sums: Vec<FSum>,
}

/// The datapath as one linear system with a noise input per quantization point:
/// `x[k+1] = A x + B u + Be e`, node values `z = Cn x + Dn u + Den e`, where `z_j` is the
/// quantized value written by sum `j` and `e_j` the error its quantization adds.
#[derive(Debug, Clone, PartialEq)]
pub struct NodeSystem {
    /// n x n
    pub a: DMatrix<f64>,
    /// n x inputs
    pub b: DMatrix<f64>,
    /// n x sums
    pub be: DMatrix<f64>,
    /// sums x n
    pub cn: DMatrix<f64>,
    /// sums x inputs
    pub dn: DMatrix<f64>,
    /// sums x sums
    pub den: DMatrix<f64>,
    /// For each output, the sum that writes it.
    pub output_sum: Vec<usize>,
    /// For each state, the sum that writes it.
    pub state_sum: Vec<usize>,
}

impl NodeSystem {
    /// The input-output system `(A, B, C, D)` (noise left out).
    pub fn io_system(&self) -> StateSpace {
        let rows = |m: &DMatrix<f64>| {
            DMatrix::from_fn(self.output_sum.len(), m.ncols(), |i, j| {
                m[(self.output_sum[i], j)]
            })
        };
        StateSpace {
            a: self.a.clone(),
            b: self.b.clone(),
            c: rows(&self.cn),
            d: rows(&self.dn),
        }
    }

    /// The system from the inputs to every node (`Cn`, `Dn`): for scaling.
    pub fn node_system(&self) -> StateSpace {
        StateSpace {
            a: self.a.clone(),
            b: self.b.clone(),
            c: self.cn.clone(),
            d: self.dn.clone(),
        }
    }

    /// The system from the noise sources to the outputs.
    pub fn noise_to_outputs(&self) -> StateSpace {
        let rows = |m: &DMatrix<f64>| {
            DMatrix::from_fn(self.output_sum.len(), m.ncols(), |i, j| {
                m[(self.output_sum[i], j)]
            })
        };
        StateSpace {
            a: self.a.clone(),
            b: self.be.clone(),
            c: rows(&self.cn),
            d: rows(&self.den),
        }
    }

    /// The system from the noise sources to every node.
    pub fn noise_to_nodes(&self) -> StateSpace {
        StateSpace {
            a: self.a.clone(),
            b: self.be.clone(),
            c: self.cn.clone(),
            d: self.den.clone(),
        }
    }
}

impl FloatDatapath {
    /// Number of states.
    pub fn n_states(&self) -> usize {
        self.state_names.len()
    }

    /// The plain state-space datapath: one sum per output (`C x + D u`), then one per
    /// state (`A x + B u`). Zero coefficients are left out.
    pub fn from_state_space(ss: &StateSpace, realization: &str) -> FloatDatapath {
        let n = ss.a.nrows();
        let m = ss.b.ncols();
        let p = ss.c.nrows();
        let mut sums = Vec::with_capacity(n + p);
        let row = |cm: &DMatrix<f64>, dm: &DMatrix<f64>, i: usize| -> Vec<FTerm> {
            let mut t = Vec::new();
            for j in 0..n {
                if cm[(i, j)] != 0.0 {
                    t.push(FTerm {
                        coef: cm[(i, j)],
                        operand: Operand::State(j),
                    });
                }
            }
            for j in 0..m {
                if dm[(i, j)] != 0.0 {
                    t.push(FTerm {
                        coef: dm[(i, j)],
                        operand: Operand::Input(j),
                    });
                }
            }
            t
        };
        for i in 0..p {
            sums.push(FSum {
                target: Target::Output(i),
                terms: row(&ss.c, &ss.d, i),
            });
        }
        for i in 0..n {
            sums.push(FSum {
                target: Target::State(i),
                terms: row(&ss.a, &ss.b, i),
            });
        }
        FloatDatapath {
            realization: realization.to_string(),
            n_inputs: m,
            n_outputs: p,
            state_names: (0..n).map(|i| format!("x{i}")).collect(),
            signal_names: vec![],
            sums,
        }
    }

    /// The delta-operator datapath of a state space: each state sum is
    /// `x_i + Σ_j (A - I)_ij x_j + Σ_j B_ij u_j`, the identity term an exact weight of one
    /// (an adder, no multiplier). With poles near z = 1 the coefficients `A - I` are small
    /// and keep their relative precision in a short word, where `A`'s diagonal would need
    /// as many bits as its distance from 1 is small. Outputs as
    /// [`Self::from_state_space`].
    pub fn from_state_space_delta(ss: &StateSpace, realization: &str) -> FloatDatapath {
        let n = ss.a.nrows();
        let mut am1 = ss.a.clone();
        for i in 0..n {
            am1[(i, i)] -= 1.0;
        }
        let delta = StateSpace {
            a: am1,
            b: ss.b.clone(),
            c: ss.c.clone(),
            d: ss.d.clone(),
        };
        let mut dp = FloatDatapath::from_state_space(&delta, realization);
        for sum in &mut dp.sums {
            if let Target::State(i) = sum.target {
                sum.terms.insert(
                    0,
                    FTerm {
                        coef: 1.0,
                        operand: Operand::State(i),
                    },
                );
            }
        }
        dp
    }

    /// The datapath a quantized design implements, with its exact (quantized) coefficient
    /// values: the structure the bit-true model really runs, for worst-case stimuli.
    pub fn from_design(d: &qforge_model::Design) -> FloatDatapath {
        FloatDatapath {
            realization: d.realization.clone(),
            n_inputs: d.inputs.len(),
            n_outputs: d.outputs.len(),
            state_names: d.states.iter().map(|r| r.name.clone()).collect(),
            signal_names: d.signals.iter().map(|r| r.name.clone()).collect(),
            sums: d
                .sums
                .iter()
                .map(|s| FSum {
                    target: s.target,
                    terms: s
                        .terms
                        .iter()
                        .map(|t| FTerm {
                            coef: t.coef.map_or(1.0, |c| d.coefficients[c].quantized_value()),
                            operand: t.operand,
                        })
                        .collect(),
                })
                .collect(),
        }
    }

    /// Replaces every coefficient through `f` (e.g. quantization), keeping the structure.
    pub fn map_coefficients(&self, mut f: impl FnMut(usize, usize, f64) -> f64) -> FloatDatapath {
        let mut d = self.clone();
        for (si, s) in d.sums.iter_mut().enumerate() {
            for (ti, t) in s.terms.iter_mut().enumerate() {
                t.coef = f(si, ti, t.coef);
            }
        }
        d
    }

    /// The linear system of the datapath with one noise input per sum. Errors if a signal
    /// is read before it is written or a target is not written exactly once.
    pub fn node_system(&self) -> Result<NodeSystem, String> {
        let n = self.n_states();
        let m = self.n_inputs;
        let ns = self.sums.len();
        let width = n + m + ns;
        // Linear form of every signal's quantized value over [x | u | e].
        let mut signal_form: Vec<Option<DVector<f64>>> = vec![None; self.signal_names.len()];
        let mut node = DMatrix::<f64>::zeros(ns, width);
        let mut output_sum = vec![usize::MAX; self.n_outputs];
        let mut state_sum = vec![usize::MAX; n];
        for (j, s) in self.sums.iter().enumerate() {
            let mut v = DVector::<f64>::zeros(width);
            for t in &s.terms {
                match t.operand {
                    Operand::State(i) if i < n => v[i] += t.coef,
                    Operand::Input(i) if i < m => v[n + i] += t.coef,
                    Operand::Signal(k) => match signal_form.get(k).and_then(|f| f.as_ref()) {
                        Some(f) => v.axpy(t.coef, f, 1.0),
                        None => {
                            return Err(format!("sum {j} reads signal {k} before it is written"))
                        }
                    },
                    op => return Err(format!("sum {j} reads a missing operand {op:?}")),
                }
            }
            v[n + m + j] += 1.0;
            let slot = match s.target {
                Target::Output(i) => output_sum.get_mut(i),
                Target::State(i) => state_sum.get_mut(i),
                Target::Signal(k) => {
                    if signal_form.get(k).is_some_and(|f| f.is_none()) {
                        signal_form[k] = Some(v.clone());
                        None
                    } else {
                        return Err(format!(
                            "sum {j} writes signal {k} twice or a missing signal"
                        ));
                    }
                }
            };
            if let Some(slot) = slot {
                if *slot != usize::MAX {
                    return Err(format!("sum {j} writes {:?} a second time", s.target));
                }
                *slot = j;
            } else if !matches!(s.target, Target::Signal(_)) {
                return Err(format!("sum {j} writes a missing target {:?}", s.target));
            }
            node.set_row(j, &v.transpose());
        }
        if output_sum.contains(&usize::MAX) || state_sum.contains(&usize::MAX) {
            return Err("an output or a state is never written".into());
        }
        let a = DMatrix::from_fn(n, n, |i, k| node[(state_sum[i], k)]);
        let b = DMatrix::from_fn(n, m, |i, k| node[(state_sum[i], n + k)]);
        let be = DMatrix::from_fn(n, ns, |i, k| node[(state_sum[i], n + m + k)]);
        Ok(NodeSystem {
            a,
            b,
            be,
            cn: node.columns(0, n).into_owned(),
            dn: node.columns(n, m).into_owned(),
            den: node.columns(n + m, ns).into_owned(),
            output_sum,
            state_sum,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn state_space_round_trip() {
        let ss = StateSpace {
            a: DMatrix::from_row_slice(2, 2, &[0.5, 0.1, -0.2, 0.3]),
            b: DMatrix::from_row_slice(2, 1, &[1.0, 0.0]),
            c: DMatrix::from_row_slice(1, 2, &[0.0, 2.0]),
            d: DMatrix::from_row_slice(1, 1, &[0.25]),
        };
        let dp = FloatDatapath::from_state_space(&ss, "given");
        let sys = dp.node_system().unwrap();
        assert_eq!(sys.io_system(), ss);
        // Noise of the state-0 sum enters state 0 only.
        assert_eq!(sys.be[(0, 1)], 1.0);
        assert_eq!(sys.be[(1, 1)], 0.0);
    }

    #[test]
    fn cascade_through_a_signal() {
        // w = 2 u ; y = 3 w ; x <- 0.5 x + w  => y = 6 u, x+ = 0.5 x + 2 u
        let dp = FloatDatapath {
            realization: "t".into(),
            n_inputs: 1,
            n_outputs: 1,
            state_names: vec!["x".into()],
            signal_names: vec!["w".into()],
            sums: vec![
                FSum {
                    target: Target::Signal(0),
                    terms: vec![FTerm {
                        coef: 2.0,
                        operand: Operand::Input(0),
                    }],
                },
                FSum {
                    target: Target::Output(0),
                    terms: vec![FTerm {
                        coef: 3.0,
                        operand: Operand::Signal(0),
                    }],
                },
                FSum {
                    target: Target::State(0),
                    terms: vec![
                        FTerm {
                            coef: 0.5,
                            operand: Operand::State(0),
                        },
                        FTerm {
                            coef: 1.0,
                            operand: Operand::Signal(0),
                        },
                    ],
                },
            ],
        };
        let s = dp.node_system().unwrap();
        assert_eq!(s.dn[(1, 0)], 6.0);
        assert_eq!(s.b[(0, 0)], 2.0);
        // the signal's rounding error reaches the output times 3
        assert_eq!(s.den[(1, 0)], 3.0);
        assert_eq!(s.den[(1, 1)], 1.0);
        let mut bad = dp.clone();
        bad.sums.swap(0, 1);
        assert!(bad.node_system().is_err());
    }
}
