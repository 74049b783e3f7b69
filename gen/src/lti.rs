//! Discrete linear time-invariant systems in state-space form, with the measures qforge
//! needs: poles, DC gain, H2 and L1 norms, impulse responses and simulation.

use crate::linalg::{self, LinalgError, LinalgResult};
use nalgebra::{Complex, DMatrix, DVector};

/// A discrete state-space system `x[k+1] = A x + B u`, `y = C x + D u`.
#[derive(Debug, Clone, PartialEq)]
pub struct StateSpace {
    /// n x n
    pub a: DMatrix<f64>,
    /// n x inputs
    pub b: DMatrix<f64>,
    /// outputs x n
    pub c: DMatrix<f64>,
    /// outputs x inputs
    pub d: DMatrix<f64>,
}

/// Block length of the impulse-response truncation rule (the references' rule).
pub const IMPULSE_BLOCK: usize = 4096;
/// A block whose samples are all below this fraction of the path's peak ends the response.
pub const IMPULSE_REL_TOL: f64 = 1e-15;
/// Longest impulse response [`StateSpace::l1_norm`] computes (2^22 samples).
pub const IMPULSE_MAX_LEN: usize = 1 << 22;

/// The L1 norm (sum of absolute impulse-response samples) per input-output path.
#[derive(Debug, Clone, PartialEq)]
pub struct L1Norm {
    /// outputs x inputs: `sum_k |h_ij[k]|`, `h[0] = D`.
    pub norm: DMatrix<f64>,
    /// Samples summed, `h[0]` included (1 + a multiple of [`IMPULSE_BLOCK`]).
    pub length_used: usize,
    /// Every path ended with a whole block below [`IMPULSE_REL_TOL`] times its peak
    /// within [`IMPULSE_MAX_LEN`] samples. When false, `norm` is a lower bound only.
    pub converged: bool,
}

impl StateSpace {
    /// A system from its matrices, checking that the shapes fit.
    pub fn new(
        a: DMatrix<f64>,
        b: DMatrix<f64>,
        c: DMatrix<f64>,
        d: DMatrix<f64>,
    ) -> LinalgResult<Self> {
        let n = a.nrows();
        if !a.is_square()
            || b.nrows() != n
            || c.ncols() != n
            || d.nrows() != c.nrows()
            || d.ncols() != b.ncols()
        {
            return Err(LinalgError::Dimension(format!(
                "A {}x{}, B {}x{}, C {}x{}, D {}x{}",
                a.nrows(),
                a.ncols(),
                b.nrows(),
                b.ncols(),
                c.nrows(),
                c.ncols(),
                d.nrows(),
                d.ncols()
            )));
        }
        Ok(StateSpace { a, b, c, d })
    }

    /// Number of states n.
    pub fn n_states(&self) -> usize {
        self.a.nrows()
    }

    /// Number of inputs.
    pub fn n_inputs(&self) -> usize {
        self.b.ncols()
    }

    /// Number of outputs.
    pub fn n_outputs(&self) -> usize {
        self.c.nrows()
    }

    /// The eigenvalues of `A` (balanced real Schur, [`linalg::eigenvalues`]).
    pub fn poles(&self) -> LinalgResult<Vec<Complex<f64>>> {
        linalg::eigenvalues(&self.a)
    }

    /// Largest pole modulus (0 without states).
    pub fn max_pole_radius(&self) -> LinalgResult<f64> {
        linalg::spectral_radius(&self.a)
    }

    /// All poles strictly inside the unit circle (false when they cannot be computed).
    pub fn is_stable(&self) -> bool {
        matches!(self.max_pole_radius(), Ok(r) if r < 1.0)
    }

    /// The similar system `A' = T^-1 A T`, `B' = T^-1 B`, `C' = C T`, `D' = D`
    /// (state `x = T x'`); an error if `T` is singular.
    pub fn similarity(&self, t: &DMatrix<f64>) -> LinalgResult<StateSpace> {
        let n = self.n_states();
        if t.shape() != (n, n) {
            return Err(LinalgError::Dimension(format!(
                "T is {}x{}, system has {n} states",
                t.nrows(),
                t.ncols()
            )));
        }
        let a = linalg::solve(t, &(&self.a * t), "similarity T")?;
        let b = linalg::solve(t, &self.b, "similarity T")?;
        Ok(StateSpace {
            a,
            b,
            c: &self.c * t,
            d: self.d.clone(),
        })
    }

    /// The system diagonally scaled by the (exact, power-of-two) balancing of `A`: the same
    /// transfer function, better conditioned for solves.
    fn balanced(&self) -> StateSpace {
        let (a, d) = linalg::balance(&self.a);
        let mut b = self.b.clone();
        let mut c = self.c.clone();
        for i in 0..d.len() {
            b.row_mut(i).unscale_mut(d[i]);
            c.column_mut(i).scale_mut(d[i]);
        }
        StateSpace {
            a,
            b,
            c,
            d: self.d.clone(),
        }
    }

    /// DC gain `C (I - A)^-1 B + D` (outputs x inputs); an error with a pole at z = 1.
    pub fn dc_gain(&self) -> LinalgResult<DMatrix<f64>> {
        let s = self.balanced();
        let n = s.n_states();
        let x = linalg::solve(
            &(DMatrix::identity(n, n) - &s.a),
            &s.b,
            "I - A (pole at z = 1)",
        )?;
        Ok(&s.c * x + &s.d)
    }

    /// H2 norm of every input-output path (outputs x inputs):
    /// `sqrt(d_ij^2 + b_j^T W_i b_j)`, `W_i` the observability Gramian of output i
    /// (`A^T W A - W + c_i^T c_i = 0`). Needs a stable system.
    pub fn h2_norm(&self) -> LinalgResult<DMatrix<f64>> {
        let s = self.balanced();
        if !s.is_stable() {
            return Err(LinalgError::NotStabilizing(
                "H2 norm of an unstable system is infinite".into(),
            ));
        }
        let mut out = DMatrix::zeros(s.n_outputs(), s.n_inputs());
        for i in 0..s.n_outputs() {
            let ci = s.c.row(i).into_owned();
            let w = linalg::dlyap_obs(&s.a, &(ci.transpose() * &ci))?;
            for j in 0..s.n_inputs() {
                let bj = s.b.column(j);
                let v = (bj.transpose() * &w * bj)[(0, 0)];
                out[(i, j)] = (s.d[(i, j)].powi(2) + v.max(0.0)).sqrt();
            }
        }
        Ok(out)
    }

    /// The first `len` impulse-response matrices `h[0] = D`, `h[k] = C A^(k-1) B`
    /// (each outputs x inputs).
    pub fn impulse_response(&self, len: usize) -> Vec<DMatrix<f64>> {
        let mut out = Vec::with_capacity(len);
        if len == 0 {
            return out;
        }
        out.push(self.d.clone());
        let mut x = self.b.clone();
        for _ in 1..len {
            out.push(&self.c * &x);
            x = &self.a * x;
        }
        out
    }

    /// L1 norm of every path, `sum_k |h_ij[k]|` with `h[0] = D`. Truncation as the
    /// references': after `h[0]`, blocks of [`IMPULSE_BLOCK`] samples are added until every
    /// path has had a block with all `|h[k]| < 1e-15 max_k |h[k]|` (that path's peak so far;
    /// the block is included). At most [`IMPULSE_MAX_LEN`] samples; see [`L1Norm::converged`].
    pub fn l1_norm(&self) -> L1Norm {
        let (p, m) = (self.n_outputs(), self.n_inputs());
        let mut norm = self.d.abs();
        let mut peak = self.d.abs();
        let mut done = DMatrix::from_element(p, m, false);
        let mut x = self.b.clone();
        let mut len = 1;
        let mut converged = p * m == 0;
        while !converged && len < IMPULSE_MAX_LEN {
            let mut block_max = DMatrix::<f64>::zeros(p, m);
            for _ in 0..IMPULSE_BLOCK {
                let h = &self.c * &x;
                for (k, v) in h.iter().enumerate() {
                    let a = v.abs();
                    norm[k] += a;
                    if a > block_max[k] {
                        block_max[k] = a;
                    }
                    if a > peak[k] {
                        peak[k] = a;
                    }
                }
                x = &self.a * x;
            }
            len += IMPULSE_BLOCK;
            if !block_max.iter().all(|v| v.is_finite()) {
                break;
            }
            for k in 0..p * m {
                if block_max[k] < IMPULSE_REL_TOL * peak[k] || peak[k] == 0.0 {
                    done[k] = true;
                }
            }
            converged = done.iter().all(|&d| d);
        }
        L1Norm {
            norm,
            length_used: len,
            converged,
        }
    }

    /// Simulates from the zero state: `u[k]` is row k (one value per input); returns one row
    /// of outputs per sample, `y[k] = C x + D u[k]`, then `x <- A x + B u[k]`.
    ///
    /// # Panics
    /// If a row's length differs from the number of inputs.
    pub fn simulate(&self, u: &[Vec<f64>]) -> Vec<Vec<f64>> {
        let (n, m, p) = (self.n_states(), self.n_inputs(), self.n_outputs());
        let mut x = DVector::<f64>::zeros(n);
        let mut xn = DVector::<f64>::zeros(n);
        let mut out = Vec::with_capacity(u.len());
        for row in u {
            assert_eq!(
                row.len(),
                m,
                "simulate: a sample has {} values, the system {m} inputs",
                row.len()
            );
            let mut y = vec![0.0; p];
            for (i, yi) in y.iter_mut().enumerate() {
                let mut s = 0.0;
                for j in 0..n {
                    s += self.c[(i, j)] * x[j];
                }
                for (j, uj) in row.iter().enumerate() {
                    s += self.d[(i, j)] * uj;
                }
                *yi = s;
            }
            for i in 0..n {
                let mut s = 0.0;
                for j in 0..n {
                    s += self.a[(i, j)] * x[j];
                }
                for (j, uj) in row.iter().enumerate() {
                    s += self.b[(i, j)] * uj;
                }
                xn[i] = s;
            }
            std::mem::swap(&mut x, &mut xn);
            out.push(y);
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn first_order(a: f64, b: f64, c: f64, d: f64) -> StateSpace {
        let m = |v: f64| DMatrix::from_element(1, 1, v);
        StateSpace::new(m(a), m(b), m(c), m(d)).unwrap()
    }

    #[test]
    fn first_order_measures_closed_form() {
        // H(z) = d + c b / (z - a): h[k] = c b a^(k-1).
        let (a, b, c, d) = (0.5, 2.0, 0.75, 0.1);
        let s = first_order(a, b, c, d);
        assert_eq!((s.n_states(), s.n_inputs(), s.n_outputs()), (1, 1, 1));
        assert!((s.dc_gain().unwrap()[(0, 0)] - (d + c * b / (1.0 - a))).abs() < 1e-15);
        let h2 = (d * d + (c * b).powi(2) / (1.0 - a * a)).sqrt();
        assert!((s.h2_norm().unwrap()[(0, 0)] - h2).abs() < 1e-15);
        let l1 = s.l1_norm();
        assert!(l1.converged);
        assert_eq!(l1.length_used, 1 + 2 * IMPULSE_BLOCK);
        assert!((l1.norm[(0, 0)] - (d + c * b / (1.0 - a))).abs() < 1e-14);
        let h = s.impulse_response(4);
        assert_eq!(
            h.iter().map(|m| m[(0, 0)]).collect::<Vec<_>>(),
            vec![d, c * b, c * b * a, c * b * a * a]
        );
        // Alternating sign: L1 > |DC gain|.
        let s = first_order(-0.5, 1.0, 1.0, 0.0);
        assert!((s.l1_norm().norm[(0, 0)] - 2.0).abs() < 1e-14);
        assert!(s.is_stable());
        assert!(!first_order(1.0, 1.0, 1.0, 0.0).is_stable());
    }

    #[test]
    fn l1_reports_non_convergence() {
        let l1 = first_order(0.9999999, 1.0, 1.0, 0.0).l1_norm();
        assert!(!l1.converged);
        assert_eq!(l1.length_used, 1 + IMPULSE_MAX_LEN);
    }

    #[test]
    fn simulate_matches_impulse_response_and_similarity_keeps_io() {
        let a = DMatrix::from_row_slice(2, 2, &[0.5, 0.3, -0.2, 0.4]);
        let b = DMatrix::from_row_slice(2, 2, &[1.0, 0.0, 0.5, 2.0]);
        let c = DMatrix::from_row_slice(1, 2, &[1.0, -1.0]);
        let d = DMatrix::from_row_slice(1, 2, &[0.25, 0.0]);
        let s = StateSpace::new(a, b, c, d).unwrap();
        let mut u = vec![vec![0.0, 0.0]; 10];
        u[0][1] = 1.0;
        let y = s.simulate(&u);
        let h = s.impulse_response(10);
        for k in 0..10 {
            assert!((y[k][0] - h[k][(0, 1)]).abs() < 1e-15);
        }
        let t = DMatrix::from_row_slice(2, 2, &[2.0, 1.0, 0.0, 3.0]);
        let s2 = s.similarity(&t).unwrap();
        let y2 = s2.simulate(&u);
        for k in 0..10 {
            assert!((y[k][0] - y2[k][0]).abs() < 1e-14);
        }
        assert!((s.h2_norm().unwrap() - s2.h2_norm().unwrap()).amax() < 1e-14);
    }
}
