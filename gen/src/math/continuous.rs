//! Continuous-time linear algebra for the fusion syntheses ([`crate::reference::fusion`]): the matrix
//! sign function, continuous algebraic Riccati and Lyapunov equations, and the H2 and H∞
//! norms of continuous systems.
//!
//! Hand-written: there is no maintained Rust crate for continuous Riccati equations, and
//! nalgebra has no ordered Schur form (the usual Laub/Schur method needs one). The Riccati
//! solver therefore uses the matrix sign function of the Hamiltonian (Roberts 1971;
//! Newton iteration with determinant scaling, Byers 1987), refined by Newton-Kleinman
//! steps, and accepts the result only after a relative residual check. Systems are
//! expected frequency-scaled (poles near 1 rad/s) by the caller.
//!
//! Continuous systems are [`ContinuousSs`], a type of their own: `x' = A x + B u`,
//! `y = C x + D u`. The discrete [`StateSpace`] and its norms, responses and simulations do
//! not accept one (and the continuous norms here do not accept a discrete system); the
//! matrices cross over only by name ([`ContinuousSs::from_matrices`],
//! [`ContinuousSs::into_matrices`]) or by a discretization ([`crate::math::c2d`]).

use crate::math::linalg::{self, LinalgError, LinalgResult};
use crate::math::lti::StateSpace;
use nalgebra::{Complex, DMatrix};

/// A continuous-time system `x' = A x + B u`, `y = C x + D u`.
#[derive(Debug, Clone, PartialEq)]
pub struct ContinuousSs {
    /// State matrix, n x n.
    pub a: DMatrix<f64>,
    /// Input matrix, n x m.
    pub b: DMatrix<f64>,
    /// Output matrix, p x n.
    pub c: DMatrix<f64>,
    /// Feedthrough, p x m.
    pub d: DMatrix<f64>,
}

impl ContinuousSs {
    /// The matrices of `ss` read as a continuous system (the caller says so: a spec with
    /// `time = "continuous"`, a continuous transfer function's realization).
    pub fn from_matrices(ss: StateSpace) -> ContinuousSs {
        let StateSpace { a, b, c, d } = ss;
        ContinuousSs { a, b, c, d }
    }

    /// The matrices in the container the form conversions use (no discretization: the
    /// result is still continuous in meaning).
    pub fn into_matrices(self) -> StateSpace {
        let ContinuousSs { a, b, c, d } = self;
        StateSpace { a, b, c, d }
    }

    /// States.
    pub fn n_states(&self) -> usize {
        self.a.nrows()
    }

    /// Inputs.
    pub fn n_inputs(&self) -> usize {
        self.b.ncols()
    }

    /// Outputs.
    pub fn n_outputs(&self) -> usize {
        self.c.nrows()
    }

    /// [`StateSpace::similarity`]: a change of state coordinates keeps the time domain.
    pub fn similarity(&self, t: &DMatrix<f64>) -> LinalgResult<ContinuousSs> {
        Ok(ContinuousSs::from_matrices(
            self.clone().into_matrices().similarity(t)?,
        ))
    }

    /// [`StateSpace::diagonally_balanced`]: a diagonal similarity keeps the time domain.
    pub fn diagonally_balanced(&self) -> ContinuousSs {
        ContinuousSs::from_matrices(self.clone().into_matrices().diagonally_balanced())
    }
}

/// Relative residual accepted by [`care`].
pub const CARE_TOL: f64 = 1e-9;
/// Relative residual accepted by [`lyap`].
pub const LYAP_TOL: f64 = 1e-10;
/// Largest order [`lyap`] solves by the Kronecker (vec) form; above it, the sign iteration.
pub const LYAP_KRONECKER_MAX: usize = 20;

fn finite(m: &DMatrix<f64>, what: &str) -> LinalgResult<()> {
    if m.iter().all(|v| v.is_finite()) {
        Ok(())
    } else {
        Err(LinalgError::NonFinite(what.to_string()))
    }
}

fn inverse(m: &DMatrix<f64>, what: &str) -> LinalgResult<DMatrix<f64>> {
    let n = m.nrows();
    linalg::solve(m, &DMatrix::identity(n, n), what)
}

/// `log |det m|` from the LU factors (no overflow for large or tiny determinants).
fn log_abs_det(m: &DMatrix<f64>) -> f64 {
    let lu = m.clone().lu();
    lu.u().diagonal().iter().map(|v| v.abs().ln()).sum()
}

/// The matrix sign function `sign(Z)` by the scaled Newton iteration
/// `Z <- (c Z + (c Z)^-1) / 2`, `c = |det Z|^(-1/n)` while far from convergence, then
/// unscaled until the relative change is below `1e-14` (at most 100 steps). Returns the
/// result and the number of steps. An eigenvalue on (or numerically at) the imaginary axis
/// makes the iteration fail: an error.
pub fn sign(z: &DMatrix<f64>) -> LinalgResult<(DMatrix<f64>, usize)> {
    let n = z.nrows();
    if !z.is_square() {
        return Err(LinalgError::Dimension("sign: matrix not square".into()));
    }
    finite(z, "sign argument")?;
    let mut x = z.clone();
    let mut scaling = true;
    let mut small_steps = 0;
    for k in 1..=100 {
        let c = if scaling && n > 0 {
            let l = log_abs_det(&x) / n as f64;
            if l.is_finite() {
                (-l).exp()
            } else {
                1.0
            }
        } else {
            1.0
        };
        let xi = inverse(&x, "sign iterate (eigenvalue on the imaginary axis)")?;
        let next = (&x * c + xi / c) * 0.5;
        finite(&next, "sign iterate")?;
        let change = linalg::norm1(&(&next - &x)) / linalg::norm1(&next).max(f64::MIN_POSITIVE);
        x = next;
        if change < 1e-2 {
            scaling = false;
        }
        if change < 1e-14 {
            return Ok((x, k));
        }
        if change < 1e-10 {
            // Quadratic convergence: one or two more steps reach working precision.
            small_steps += 1;
            if small_steps >= 2 {
                return Ok((x, k));
            }
        }
    }
    Err(LinalgError::NoConvergence(
        "matrix sign iteration (100 steps)".into(),
    ))
}

/// Solves the continuous Lyapunov equation `M X + X M^T + Q = 0` for a stable `M`.
///
/// `n <= 20` ([`LYAP_KRONECKER_MAX`]): the vec form `(I ⊗ M + M ⊗ I) vec X = -vec Q` by LU
/// with one step of iterative refinement; above, the scaled sign iteration (Roberts):
/// `M <- (c M + (c M)^-1)/2`, `Q <- (c Q + c^-1 M^-1 Q M^-T)/2`, `X = Q_∞ / 2`. The result
/// is accepted when `||M X + X M^T + Q||_F <= 1e-10 (2 ||M||_F ||X||_F + ||Q||_F)`.
pub fn lyap(m: &DMatrix<f64>, q: &DMatrix<f64>) -> LinalgResult<DMatrix<f64>> {
    let n = m.nrows();
    if !m.is_square() || q.shape() != (n, n) {
        return Err(LinalgError::Dimension(format!(
            "lyap: M {}x{}, Q {}x{}",
            m.nrows(),
            m.ncols(),
            q.nrows(),
            q.ncols()
        )));
    }
    if n == 0 {
        return Ok(DMatrix::zeros(0, 0));
    }
    finite(m, "Lyapunov M")?;
    finite(q, "Lyapunov Q")?;
    let x = if n <= LYAP_KRONECKER_MAX {
        let id = DMatrix::<f64>::identity(n, n);
        let k = id.kronecker(m) + m.kronecker(&id);
        let rhs = DMatrix::from_column_slice(n * n, 1, (-q).as_slice());
        let lu = k.clone().lu();
        let mut v = lu
            .solve(&rhs)
            .ok_or_else(|| LinalgError::Singular("Lyapunov (λ_i + λ_j = 0)".into()))?;
        let r = &rhs - &k * &v;
        if let Some(dv) = lu.solve(&r) {
            v += dv;
        }
        DMatrix::from_column_slice(n, n, v.as_slice())
    } else {
        let mut a = m.clone();
        let mut qq = q.clone();
        let mut scaling = true;
        let mut done = false;
        for _ in 0..100 {
            let c = if scaling {
                (-log_abs_det(&a) / n as f64).exp()
            } else {
                1.0
            };
            let ai = inverse(&a, "Lyapunov sign iterate")?;
            let next = (&a * c + &ai / c) * 0.5;
            qq = (&qq * c + &ai * &qq * ai.transpose() / c) * 0.5;
            let change = linalg::norm1(&(&next - &a)) / linalg::norm1(&next);
            a = next;
            if change < 1e-2 {
                scaling = false;
            }
            if change < 1e-13 {
                done = true;
                break;
            }
        }
        if !done {
            return Err(LinalgError::NoConvergence("Lyapunov sign iteration".into()));
        }
        qq * 0.5
    };
    let x = linalg::symmetrize(&x);
    finite(&x, "Lyapunov solution")?;
    let res = (m * &x + &x * m.transpose() + q).norm();
    let scale = 2.0 * m.norm() * x.norm() + q.norm();
    let rel = if scale > 0.0 { res / scale } else { 0.0 };
    if rel > LYAP_TOL {
        return Err(LinalgError::Residual {
            what: "continuous Lyapunov equation".into(),
            residual: rel,
        });
    }
    Ok(x)
}

/// A stabilizing solution of a continuous algebraic Riccati equation.
#[derive(Debug, Clone, PartialEq)]
pub struct CareSolution {
    /// The symmetric solution `X`.
    pub x: DMatrix<f64>,
    /// Relative residual `||A^T X + X A - X G X + Q||_F / (2||A|| ||X|| + ||G|| ||X||^2 + ||Q||)`.
    pub residual_rel: f64,
    /// Largest real part of the eigenvalues of `A - G X` (negative: stabilizing).
    pub closed_loop_abscissa: f64,
    /// Sign-function iterations used.
    pub iterations: usize,
}

fn care_residual(
    a: &DMatrix<f64>,
    g: &DMatrix<f64>,
    q: &DMatrix<f64>,
    x: &DMatrix<f64>,
) -> (DMatrix<f64>, f64) {
    let r = a.transpose() * x + x * a - x * g * x + q;
    let scale = 2.0 * a.norm() * x.norm() + g.norm() * x.norm().powi(2) + q.norm();
    let rel = if scale > 0.0 { r.norm() / scale } else { 0.0 };
    (r, rel)
}

/// Solves `A^T X + X A - X G X + Q = 0` (`G`, `Q` symmetric; `G` may be indefinite, as in
/// H∞ synthesis) for the stabilizing solution, `A - G X` stable.
///
/// Method: `W = sign(H)` of the Hamiltonian `H = [[A, -G], [-Q, -A^T]]` ([`sign`]); the
/// stable invariant subspace `[I; X]` satisfies `[W12; W22 + I] X = -[W11 + I; W21]`, solved
/// in the least-squares sense (SVD); then up to three Newton-Kleinman refinement steps
/// `(A - G X)^T Δ + Δ (A - G X) + R(X) = 0` while they reduce the residual. Errors: a
/// Hamiltonian eigenvalue on the imaginary axis or a rank-deficient subspace (no
/// stabilizing solution), a residual above [`CARE_TOL`], or `A - G X` not stable.
pub fn care(a: &DMatrix<f64>, g: &DMatrix<f64>, q: &DMatrix<f64>) -> LinalgResult<CareSolution> {
    let n = a.nrows();
    if !a.is_square() || g.shape() != (n, n) || q.shape() != (n, n) {
        return Err(LinalgError::Dimension("care: A, G, Q must be n x n".into()));
    }
    if n == 0 {
        return Ok(CareSolution {
            x: DMatrix::zeros(0, 0),
            residual_rel: 0.0,
            closed_loop_abscissa: f64::NEG_INFINITY,
            iterations: 0,
        });
    }
    let mut h = DMatrix::<f64>::zeros(2 * n, 2 * n);
    h.view_mut((0, 0), (n, n)).copy_from(a);
    h.view_mut((0, n), (n, n)).copy_from(&(-g));
    h.view_mut((n, 0), (n, n)).copy_from(&(-q));
    h.view_mut((n, n), (n, n)).copy_from(&(-a.transpose()));
    let (w, iterations) = sign(&h).map_err(|e| {
        LinalgError::NotStabilizing(format!(
            "Hamiltonian sign function failed ({e}): eigenvalues on the imaginary axis"
        ))
    })?;
    let id = DMatrix::<f64>::identity(n, n);
    let mut lhs = DMatrix::<f64>::zeros(2 * n, n);
    lhs.view_mut((0, 0), (n, n))
        .copy_from(&w.view((0, n), (n, n)));
    lhs.view_mut((n, 0), (n, n))
        .copy_from(&(w.view((n, n), (n, n)) + &id));
    let mut rhs = DMatrix::<f64>::zeros(2 * n, n);
    rhs.view_mut((0, 0), (n, n))
        .copy_from(&(-(w.view((0, 0), (n, n)) + &id)));
    rhs.view_mut((n, 0), (n, n))
        .copy_from(&(-w.view((n, 0), (n, n))));
    let svd = lhs.svd(true, true);
    let smax = svd.singular_values.max();
    let smin = svd.singular_values.min();
    if smin.is_nan() || smin <= 1e-12 * smax {
        return Err(LinalgError::NotStabilizing(format!(
            "the stable invariant subspace is not a graph [I; X] (rank test {:.1e})",
            smin / smax
        )));
    }
    let mut x = svd
        .solve(&rhs, 0.0)
        .map_err(|e| LinalgError::Singular(format!("care least squares: {e}")))?;
    x = linalg::symmetrize(&x);
    finite(&x, "Riccati solution")?;
    let (mut r, mut rel) = care_residual(a, g, q, &x);
    for _ in 0..3 {
        if rel < 1e-15 {
            break;
        }
        let ac = a - g * &x;
        let Ok(dx) = lyap(&ac.transpose(), &r) else {
            break;
        };
        let xn = linalg::symmetrize(&(&x + dx));
        let (rn, reln) = care_residual(a, g, q, &xn);
        if reln.is_nan() || reln >= rel {
            break;
        }
        x = xn;
        r = rn;
        rel = reln;
    }
    if rel > CARE_TOL {
        return Err(LinalgError::Residual {
            what: "continuous algebraic Riccati equation".into(),
            residual: rel,
        });
    }
    let abscissa = linalg::eigenvalues(&(a - g * &x))?
        .iter()
        .map(|z| z.re)
        .fold(f64::NEG_INFINITY, f64::max);
    if abscissa >= 0.0 {
        return Err(LinalgError::NotStabilizing(format!(
            "A - G X has an eigenvalue with real part {abscissa:.3e} >= 0"
        )));
    }
    Ok(CareSolution {
        x,
        residual_rel: rel,
        closed_loop_abscissa: abscissa,
        iterations,
    })
}

/// Largest real part of the eigenvalues of `a` (`-inf` without states).
pub fn abscissa(a: &DMatrix<f64>) -> LinalgResult<f64> {
    Ok(linalg::eigenvalues(a)?
        .iter()
        .map(|z| z.re)
        .fold(f64::NEG_INFINITY, f64::max))
}

/// H2 norm of the strictly proper part of a stable continuous system (`D` left out):
/// `sqrt(trace(B^T Wo B))`, `A^T Wo + Wo A + C^T C = 0` (thesis 3.31-3.32).
pub fn h2_norm(ss: &ContinuousSs) -> LinalgResult<f64> {
    if abscissa(&ss.a)? >= 0.0 {
        return Err(LinalgError::NotStabilizing(
            "H2 norm of an unstable system is infinite".into(),
        ));
    }
    let wo = lyap(&ss.a.transpose(), &(ss.c.transpose() * &ss.c))?;
    Ok((ss.b.transpose() * wo * &ss.b).trace().max(0.0).sqrt())
}

/// Frequency response `C (jω I - A)^-1 B + D` (outputs x inputs).
pub fn freq_response(ss: &ContinuousSs, w: f64) -> DMatrix<Complex<f64>> {
    let n = ss.n_states();
    let m = DMatrix::<Complex<f64>>::from_fn(n, n, |i, j| {
        let d = if i == j {
            Complex::new(0.0, w)
        } else {
            Complex::new(0.0, 0.0)
        };
        d - Complex::new(ss.a[(i, j)], 0.0)
    });
    let b = ss.b.map(|v| Complex::new(v, 0.0));
    let x = if n == 0 {
        b
    } else {
        m.lu().solve(&b).unwrap_or_else(|| {
            DMatrix::from_element(n, ss.n_inputs(), Complex::new(f64::INFINITY, 0.0))
        })
    };
    ss.c.map(|v| Complex::new(v, 0.0)) * x + ss.d.map(|v| Complex::new(v, 0.0))
}

/// Largest singular value of the frequency response at `w`.
pub fn sigma_max(ss: &ContinuousSs, w: f64) -> f64 {
    let g = freq_response(ss, w);
    if g.iter().any(|z| !z.re.is_finite() || !z.im.is_finite()) {
        return f64::INFINITY;
    }
    g.svd(false, false).singular_values.max()
}

/// The H∞ norm of the strictly proper part of a stable continuous system (`D` left out)
/// and the frequency where it is reached, by the Boyd-Balakrishnan-Bruinsma iteration:
/// a lower bound from a frequency sweep; then, at `γ = (1 + 2e-10) lower`, the
/// imaginary-axis eigenvalues `jω` of the Hamiltonian `[[A, B B^T / γ], [-C^T C / γ, -A^T]]`
/// bracket the frequencies where `σ_max > γ`; their midpoints raise the lower bound, until
/// no such eigenvalue remains (the norm is then within `2e-10` relative, plus the accuracy
/// of the imaginary-axis test).
pub fn hinf_norm(ss: &ContinuousSs) -> LinalgResult<(f64, f64)> {
    if abscissa(&ss.a)? >= 0.0 {
        return Err(LinalgError::NotStabilizing(
            "H∞ norm of an unstable system is infinite".into(),
        ));
    }
    let sp = ContinuousSs {
        d: DMatrix::zeros(ss.n_outputs(), ss.n_inputs()),
        ..ss.clone()
    };
    let n = sp.n_states();
    if n == 0 {
        return Ok((0.0, 0.0));
    }
    let poles = linalg::eigenvalues(&sp.a)?;
    let mut cands: Vec<f64> = vec![0.0];
    cands.extend(poles.iter().map(|p| p.norm()));
    cands.extend(poles.iter().map(|p| p.im.abs()));
    let (lo, hi) = poles
        .iter()
        .map(|p| p.norm())
        .fold((f64::INFINITY, 0.0f64), |(a, b), v| (a.min(v), b.max(v)));
    let (lo, hi) = ((lo * 1e-3).max(1e-300).log10(), (hi * 1e3).log10());
    for k in 0..=400 {
        cands.push(10f64.powf(lo + (hi - lo) * k as f64 / 400.0));
    }
    let (mut best, mut w_best) = (0.0, 0.0);
    for &w in &cands {
        let s = sigma_max(&sp, w);
        if s > best {
            best = s;
            w_best = w;
        }
    }
    if best == 0.0 {
        return Ok((0.0, 0.0));
    }
    let bbt = &sp.b * sp.b.transpose();
    let ctc = sp.c.transpose() * &sp.c;
    for _ in 0..60 {
        let g = best * (1.0 + 2e-10);
        let mut h = DMatrix::<f64>::zeros(2 * n, 2 * n);
        h.view_mut((0, 0), (n, n)).copy_from(&sp.a);
        h.view_mut((0, n), (n, n)).copy_from(&(&bbt / g));
        h.view_mut((n, 0), (n, n)).copy_from(&(&ctc / -g));
        h.view_mut((n, n), (n, n)).copy_from(&(-sp.a.transpose()));
        let eig = linalg::eigenvalues(&h)?;
        let scale = h.norm();
        let mut ws: Vec<f64> = eig
            .iter()
            .filter(|z| z.im >= 0.0 && z.re.abs() <= 1e-8 * scale.max(z.norm()))
            .map(|z| z.im)
            .collect();
        if ws.is_empty() {
            return Ok((best, w_best));
        }
        ws.sort_by(f64::total_cmp);
        let mut mids: Vec<f64> = ws.windows(2).map(|p| 0.5 * (p[0] + p[1])).collect();
        mids.extend(ws.iter().copied());
        let mut improved = false;
        for w in mids {
            let s = sigma_max(&sp, w);
            if s > best * (1.0 + 1e-12) {
                best = s;
                w_best = w;
                improved = true;
            }
        }
        if !improved {
            return Ok((best, w_best));
        }
    }
    Ok((best, w_best))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn m(rows: &[&[f64]]) -> DMatrix<f64> {
        DMatrix::from_fn(rows.len(), rows[0].len(), |i, j| rows[i][j])
    }

    #[test]
    fn sign_of_a_diagonalizable_matrix() {
        let t = m(&[&[1.0, 2.0, 0.5], &[0.0, 1.0, 3.0], &[1.0, 0.0, 1.0]]);
        let d = DMatrix::from_diagonal(&nalgebra::DVector::from_vec(vec![-3.0, 1e-3, 50.0]));
        let ti = t.clone().try_inverse().unwrap();
        let a = &t * d * &ti;
        let (s, _) = sign(&a).unwrap();
        let want =
            &t * DMatrix::from_diagonal(&nalgebra::DVector::from_vec(vec![-1.0, 1.0, 1.0])) * &ti;
        assert!((s - want).norm() < 1e-10);
    }

    #[test]
    fn scalar_care_matches_closed_form() {
        // a x + x a - g x^2 + q = 0: x = (a + sqrt(a^2 + g q)) / g.
        for (a, g, q) in [(1.0, 2.0, 3.0), (-5.0, 1e-3, 7.0), (0.0, 1.0, 1.0)] {
            let s = care(&m(&[&[a]]), &m(&[&[g]]), &m(&[&[q]])).unwrap();
            let want = (a + (a * a + g * q).sqrt()) / g;
            assert!(
                (s.x[(0, 0)] - want).abs() < 1e-12 * want.abs(),
                "{a} {g} {q}"
            );
        }
    }

    #[test]
    fn care_matches_lqr_double_integrator() {
        // A = [[0,1],[0,0]], B = [0;1], Q = I, R = 1: X = [[sqrt3, 1], [1, sqrt3]].
        let a = m(&[&[0.0, 1.0], &[0.0, 0.0]]);
        let g = m(&[&[0.0, 0.0], &[0.0, 1.0]]);
        let s = care(&a, &g, &DMatrix::identity(2, 2)).unwrap();
        let r3 = 3f64.sqrt();
        assert!((s.x - m(&[&[r3, 1.0], &[1.0, r3]])).norm() < 1e-12);
    }

    #[test]
    fn lyap_both_methods_agree() {
        let n = 24;
        let a = DMatrix::from_fn(n, n, |i, j| {
            if i == j {
                -1.0 - i as f64
            } else {
                ((i * 7 + j * 3) % 5) as f64 * 0.1 - 0.2
            }
        });
        let q = DMatrix::from_fn(n, n, |i, j| if i == j { 1.0 + j as f64 } else { 0.0 });
        let x = lyap(&a, &q).unwrap();
        let small = a.view((0, 0), (6, 6)).into_owned();
        let xs = lyap(&small, &q.view((0, 0), (6, 6)).into_owned()).unwrap();
        assert!((&small * &xs + &xs * small.transpose() + q.view((0, 0), (6, 6))).norm() < 1e-10);
        assert!((&a * &x + &x * a.transpose() + &q).norm() < 1e-9 * x.norm());
    }

    #[test]
    fn norms_of_a_first_order_lag() {
        // 1/(s + 2): H2 = sqrt(1/4), H∞ = 1/2 at ω = 0.
        let ss = ContinuousSs::from_matrices(
            StateSpace::new(m(&[&[-2.0]]), m(&[&[1.0]]), m(&[&[1.0]]), m(&[&[5.0]])).unwrap(),
        );
        assert!((h2_norm(&ss).unwrap() - 0.5).abs() < 1e-14);
        let (n, w) = hinf_norm(&ss).unwrap();
        assert!((n - 0.5).abs() < 1e-12 && w == 0.0);
    }

    #[test]
    fn hinf_of_a_resonance() {
        // w0^2 / (s^2 + 2 ζ w0 s + w0^2), peak 1/(2 ζ sqrt(1 - ζ^2)) at w0 sqrt(1 - 2 ζ^2).
        let (w0, z) = (3.0, 0.05);
        let ss = ContinuousSs::from_matrices(
            StateSpace::new(
                m(&[&[0.0, 1.0], &[-w0 * w0, -2.0 * z * w0]]),
                m(&[&[0.0], &[w0 * w0]]),
                m(&[&[1.0, 0.0]]),
                m(&[&[0.0]]),
            )
            .unwrap(),
        );
        let (n, w) = hinf_norm(&ss).unwrap();
        let want = 1.0 / (2.0 * z * (1.0 - z * z).sqrt());
        assert!((n - want).abs() < 1e-8 * want, "{n} vs {want}");
        assert!((w - w0 * (1.0 - 2.0 * z * z).sqrt()).abs() < 1e-4);
    }
}
