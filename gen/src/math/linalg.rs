//! Dense linear algebra qforge needs beyond nalgebra: the matrix exponential, balanced
//! eigenvalues, discrete Lyapunov and Riccati equations, and the zero-order-hold and
//! Van Loan discretizations built on them. Everything is `f64` on [`DMatrix`].
//!
//! Each solver checks its own result (a relative residual) and returns a [`LinalgError`]
//! instead of a silently wrong answer.

use nalgebra::{Complex, DMatrix, DVector};

/// Why a linear-algebra routine could not give a trustworthy result.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum LinalgError {
    /// Operand shapes do not fit together.
    #[error("dimension mismatch: {0}")]
    Dimension(String),
    /// A matrix that must be inverted is singular to working precision.
    #[error("singular matrix: {0}")]
    Singular(String),
    /// An iteration did not converge.
    #[error("no convergence: {0}")]
    NoConvergence(String),
    /// The computed solution does not satisfy its equation (relative residual too big).
    #[error("residual too large: {what}: relative residual {residual:.3e}")]
    Residual {
        /// The equation.
        what: String,
        /// The relative residual reached.
        residual: f64,
    },
    /// A Riccati equation has no stabilizing solution.
    #[error("no stabilizing solution: {0}")]
    NotStabilizing(String),
    /// A matrix contains NaN or infinity.
    #[error("non-finite entries: {0}")]
    NonFinite(String),
}

/// Result alias of this module.
pub type LinalgResult<T> = std::result::Result<T, LinalgError>;

fn check_square(a: &DMatrix<f64>, what: &str) -> LinalgResult<usize> {
    if !a.is_square() {
        return Err(LinalgError::Dimension(format!(
            "{what} is {}x{}, not square",
            a.nrows(),
            a.ncols()
        )));
    }
    Ok(a.nrows())
}

fn check_finite(a: &DMatrix<f64>, what: &str) -> LinalgResult<()> {
    if a.iter().all(|v| v.is_finite()) {
        Ok(())
    } else {
        Err(LinalgError::NonFinite(what.to_string()))
    }
}

/// Maximum absolute column sum (the matrix 1-norm).
pub fn norm1(a: &DMatrix<f64>) -> f64 {
    a.column_iter()
        .map(|c| c.iter().map(|v| v.abs()).sum::<f64>())
        .fold(0.0, f64::max)
}

/// Solves `a x = b` by LU with partial pivoting; an error if `a` is singular.
pub fn solve(a: &DMatrix<f64>, b: &DMatrix<f64>, what: &str) -> LinalgResult<DMatrix<f64>> {
    check_square(a, what)?;
    if a.nrows() != b.nrows() {
        return Err(LinalgError::Dimension(format!(
            "{what}: {} rows vs {}",
            a.nrows(),
            b.nrows()
        )));
    }
    if a.nrows() == 0 {
        return Ok(b.clone());
    }
    let x = a
        .clone()
        .lu()
        .solve(b)
        .ok_or_else(|| LinalgError::Singular(what.to_string()))?;
    check_finite(&x, what)?;
    Ok(x)
}

// ---------------------------------------------------------------------------------------------
// Matrix exponential
// ---------------------------------------------------------------------------------------------

/// Padé coefficients b_0..b_m of Higham (2005), table 2.3 / eq. (2.11).
const PADE3: [f64; 4] = [120.0, 60.0, 12.0, 1.0];
const PADE5: [f64; 6] = [30240.0, 15120.0, 3360.0, 420.0, 30.0, 1.0];
const PADE7: [f64; 8] = [
    17297280.0, 8648640.0, 1995840.0, 277200.0, 25200.0, 1512.0, 56.0, 1.0,
];
const PADE9: [f64; 10] = [
    17643225600.0,
    8821612800.0,
    2075673600.0,
    302702400.0,
    30270240.0,
    2162160.0,
    110880.0,
    3960.0,
    90.0,
    1.0,
];
const PADE13: [f64; 14] = [
    64764752532480000.0,
    32382376266240000.0,
    7771770303897600.0,
    1187353796428800.0,
    129060195264000.0,
    10559470521600.0,
    670442572800.0,
    33522128640.0,
    1323241920.0,
    40840800.0,
    960960.0,
    16380.0,
    182.0,
    1.0,
];
/// theta_m of Higham (2005), table 2.3: the largest 1-norm for which Padé [m/m] reaches
/// unit roundoff in double precision.
const THETA: [(usize, f64); 4] = [
    (3, 1.495585217958292e-2),
    (5, 2.53939833006323e-1),
    (7, 9.504178996162932e-1),
    (9, 2.097847961257068e0),
];
const THETA13: f64 = 5.371920351148152e0;

/// The matrix exponential `e^A` by scaling and squaring with Padé approximants of degree
/// 3, 5, 7, 9 or 13 (Higham, "The scaling and squaring method for the matrix exponential
/// revisited", SIAM J. Matrix Anal. Appl. 26(4), 2005, algorithm 2.3), with the degree and
/// the number of squarings chosen from `d_k = ||A^k||_1^(1/k)` instead of `||A||_1`
/// (Al-Mohy and Higham, "A new scaling and squaring algorithm for the matrix exponential",
/// SIAM J. Matrix Anal. Appl. 31(3), 2009, algorithm 3.1; the powers' norms are computed
/// exactly, the `ell` backward-error correction is left out): a non-normal matrix with a
/// large norm but small powers is not over-scaled, so fewer squarings amplify rounding.
/// Balance the argument first ([`expm_balanced`]).
pub fn expm(a: &DMatrix<f64>) -> LinalgResult<DMatrix<f64>> {
    let n = check_square(a, "expm argument")?;
    check_finite(a, "expm argument")?;
    let id = DMatrix::<f64>::identity(n, n);
    if n == 0 {
        return Ok(id);
    }
    let a2 = a * a;
    let a4 = &a2 * &a2;
    let a6 = &a4 * &a2;
    let d4 = norm1(&a4).powf(0.25);
    let d6 = norm1(&a6).powf(1.0 / 6.0);
    let eta1 = d4.max(d6);
    let a8 = &a4 * &a4;
    let d8 = norm1(&a8).powf(0.125);
    let eta3 = d6.max(d8);
    for &(m, theta) in &THETA {
        let eta = if m <= 5 { eta1 } else { eta3 };
        if eta <= theta {
            let b: &[f64] = match m {
                3 => &PADE3,
                5 => &PADE5,
                7 => &PADE7,
                _ => &PADE9,
            };
            // U = A (b_m A^{m-1} + ... + b_1 I), V = b_{m-1} A^{m-1} + ... + b_0 I (even/odd split).
            let mut u_inner = &id * b[1];
            let mut v = &id * b[0];
            let mut pow = id.clone();
            for k in 1..=m / 2 {
                pow = &pow * &a2;
                u_inner += &pow * b[2 * k + 1];
                v += &pow * b[2 * k];
            }
            let u = a * u_inner;
            return pade_solve(&u, &v, "expm Padé denominator");
        }
    }
    // Degree 13 with scaling A / 2^s, s from eta5 = min(eta3, max(d8, d10)).
    let d10 = norm1(&(&a8 * &a2)).powf(0.1);
    let eta5 = eta3.min(d8.max(d10));
    let s = if eta5 > THETA13 {
        (eta5 / THETA13).log2().ceil().max(0.0) as i32
    } else {
        0
    };
    let scale = 2f64.powi(-s);
    let a1 = a * scale;
    let a2 = &a2 * (scale * scale);
    let a4 = &a2 * &a2;
    let a6 = &a4 * &a2;
    let b = &PADE13;
    let u_inner = &a6 * (&a6 * b[13] + &a4 * b[11] + &a2 * b[9])
        + &a6 * b[7]
        + &a4 * b[5]
        + &a2 * b[3]
        + &id * b[1];
    let u = &a1 * u_inner;
    let v = &a6 * (&a6 * b[12] + &a4 * b[10] + &a2 * b[8])
        + &a6 * b[6]
        + &a4 * b[4]
        + &a2 * b[2]
        + &id * b[0];
    let mut r = pade_solve(&u, &v, "expm Padé denominator")?;
    for _ in 0..s {
        r = &r * &r;
    }
    check_finite(&r, "expm result (overflow)")?;
    Ok(r)
}

/// `e^A` computed on the balanced matrix: `e^A = D e^(D^-1 A D) D^-1` with the exact
/// power-of-two diagonal `D` of [`balance`] (the balancing step of MATLAB's `expm`), so a
/// badly scaled `A` (a companion form with entries 1e20) does not inflate the norm that
/// decides the squarings.
pub fn expm_balanced(a: &DMatrix<f64>) -> LinalgResult<DMatrix<f64>> {
    check_square(a, "expm argument")?;
    check_finite(a, "expm argument")?;
    let (b, d) = balance(a);
    // Keep the balancing only when it reduces the norm (it may not for a normal matrix).
    if norm1(&b) >= norm1(a) {
        return expm(a);
    }
    let mut e = expm(&b)?;
    for i in 0..e.nrows() {
        for j in 0..e.ncols() {
            e[(i, j)] *= d[i] / d[j];
        }
    }
    check_finite(&e, "expm result (overflow)")?;
    Ok(e)
}

fn pade_solve(u: &DMatrix<f64>, v: &DMatrix<f64>, what: &str) -> LinalgResult<DMatrix<f64>> {
    solve(&(v - u), &(v + u), what)
}

/// Zero-order hold of `x' = A x + B u` over `t` seconds: `(A_d, B_d)` from
/// `expm([[A, B], [0, 0]] t) = [[A_d, B_d], [0, I]]` ([`expm_balanced`]).
pub fn zoh(
    a: &DMatrix<f64>,
    b: &DMatrix<f64>,
    t: f64,
) -> LinalgResult<(DMatrix<f64>, DMatrix<f64>)> {
    let n = check_square(a, "A")?;
    if b.nrows() != n {
        return Err(LinalgError::Dimension(format!(
            "B has {} rows, A is {n}x{n}",
            b.nrows()
        )));
    }
    let m = b.ncols();
    let mut aug = DMatrix::<f64>::zeros(n + m, n + m);
    aug.view_mut((0, 0), (n, n)).copy_from(&(a * t));
    aug.view_mut((0, n), (n, m)).copy_from(&(b * t));
    let e = expm_balanced(&aug)?;
    Ok((
        e.view((0, 0), (n, n)).into_owned(),
        e.view((0, n), (n, m)).into_owned(),
    ))
}

/// Van Loan's method for the discretized process noise of MATLAB `kalmd`:
/// `Q_d = ∫_0^T e^{A t} W e^{A^T t} dt` with `W = G q G^T` (n x n, symmetric).
///
/// With `M = [[-A, W], [0, A^T]] T`, `e^M = [[*, F12], [0, F22]]`, `F22 = e^{A^T T}` and
/// `Q_d = F22^T F12` (C. F. Van Loan, "Computing integrals involving the matrix exponential",
/// IEEE TAC 23(3), 1978). The result is symmetrized.
pub fn van_loan_noise(a: &DMatrix<f64>, w: &DMatrix<f64>, t: f64) -> LinalgResult<DMatrix<f64>> {
    let n = check_square(a, "A")?;
    if w.shape() != (n, n) {
        return Err(LinalgError::Dimension(format!(
            "W is {}x{}, A is {n}x{n}",
            w.nrows(),
            w.ncols()
        )));
    }
    let mut m = DMatrix::<f64>::zeros(2 * n, 2 * n);
    m.view_mut((0, 0), (n, n)).copy_from(&(-a * t));
    m.view_mut((0, n), (n, n)).copy_from(&(w * t));
    m.view_mut((n, n), (n, n)).copy_from(&(a.transpose() * t));
    let e = expm(&m)?;
    let f12 = e.view((0, n), (n, n)).into_owned();
    let f22 = e.view((n, n), (n, n)).into_owned();
    let q = f22.transpose() * f12;
    Ok(symmetrize(&q))
}

/// `(X + X^T) / 2`.
pub fn symmetrize(x: &DMatrix<f64>) -> DMatrix<f64> {
    (x + x.transpose()) * 0.5
}

/// `A` is nilpotent by structure: the directed graph with an edge `j -> i` for every
/// non-zero `a_ij` has no cycle (a permuted strictly triangular matrix), so every
/// eigenvalue is exactly zero whatever the values.
pub fn structurally_nilpotent(a: &DMatrix<f64>) -> bool {
    let n = a.nrows();
    // Kahn's algorithm on the in-degrees.
    let mut indeg: Vec<usize> = (0..n)
        .map(|i| (0..n).filter(|&j| a[(i, j)] != 0.0).count())
        .collect();
    let mut ready: Vec<usize> = (0..n).filter(|&i| indeg[i] == 0).collect();
    let mut seen = 0;
    while let Some(j) = ready.pop() {
        seen += 1;
        for i in 0..n {
            if a[(i, j)] != 0.0 {
                indeg[i] -= 1;
                if indeg[i] == 0 {
                    ready.push(i);
                }
            }
        }
    }
    seen == n
}

// ---------------------------------------------------------------------------------------------
// Eigenvalues
// ---------------------------------------------------------------------------------------------

/// Parlett-Reinsch balancing (nalgebra's 2-norm variant, powers of two, so exact):
/// returns `(D^-1 A D, d)` with `D = diag(d)`. The eigenvalues are unchanged; their
/// computed accuracy improves a lot for badly scaled matrices.
///
/// nalgebra's loop never ends when a squared row or column norm overflows (an entry above
/// ~1e154: `inf >= 2 inf` holds forever; a fuzzed spec with a 1e300 coefficient hung
/// `qforge design` here). Its decisions depend only on ratios of norms, so a matrix with an
/// entry beyond `2^±500` is balanced scaled by a power of two (exact) that brings its
/// largest entry to about 1, which gives the same `D`, and scaled back; every other matrix
/// is balanced as it is.
pub fn balance(a: &DMatrix<f64>) -> (DMatrix<f64>, DVector<f64>) {
    let mut m = a.clone();
    if m.nrows() == 0 || !m.iter().all(|v| v.is_finite()) {
        let n = m.nrows();
        return (m, DVector::from_element(n, 1.0));
    }
    let amax = m.amax();
    let scale = if amax > 2f64.powi(500) || (amax > 0.0 && amax < 2f64.powi(-500)) {
        // 2^-e with 2^(e-1) <= amax < 2^e (e clamped so that 2^-e is a normal double).
        let e = (amax.log2().floor() as i32 + 1).clamp(-1000, 1000);
        Some(2f64.powi(-e))
    } else {
        None
    };
    if let Some(s) = scale {
        m *= s;
    }
    let d = nalgebra::linalg::balancing::balance_parlett_reinsch(&mut m);
    if let Some(s) = scale {
        m /= s;
    }
    (m, d)
}

/// Eigenvalues of a real square matrix: balancing ([`balance`]), then the real Schur form.
/// Complex eigenvalues come in conjugate pairs.
pub fn eigenvalues(a: &DMatrix<f64>) -> LinalgResult<Vec<Complex<f64>>> {
    let n = check_square(a, "eigenvalue argument")?;
    check_finite(a, "eigenvalue argument")?;
    // A triangular matrix (a FIR's delay line) has its diagonal as eigenvalues, exactly;
    // the QR iteration may not converge on such nilpotent shift matrices.
    let lower = (0..n).all(|i| (i + 1..n).all(|j| a[(i, j)] == 0.0));
    let upper = (0..n).all(|i| (0..i).all(|j| a[(i, j)] == 0.0));
    if lower || upper {
        return Ok((0..n).map(|i| Complex::new(a[(i, i)], 0.0)).collect());
    }
    let (b, _) = balance(a);
    eigenvalues_unbalanced(&b)
}

/// Eigenvalues from the real Schur form without balancing (kept to show what balancing buys;
/// prefer [`eigenvalues`]).
pub fn eigenvalues_unbalanced(a: &DMatrix<f64>) -> LinalgResult<Vec<Complex<f64>>> {
    let n = check_square(a, "eigenvalue argument")?;
    check_finite(a, "eigenvalue argument")?;
    if n == 0 {
        return Ok(Vec::new());
    }
    let schur = nalgebra::Schur::try_new(a.clone(), f64::EPSILON, 1000 * n.max(10))
        .ok_or_else(|| LinalgError::NoConvergence("real Schur (QR) iteration".into()))?;
    Ok(schur.complex_eigenvalues().iter().copied().collect())
}

/// Largest eigenvalue modulus (0 for an empty matrix).
pub fn spectral_radius(a: &DMatrix<f64>) -> LinalgResult<f64> {
    Ok(eigenvalues(a)?.iter().map(|z| z.norm()).fold(0.0, f64::max))
}

// ---------------------------------------------------------------------------------------------
// Discrete Lyapunov equations
// ---------------------------------------------------------------------------------------------

/// Largest order solved by the Kronecker (vec) method; above it, squared Smith iteration.
pub const DLYAP_KRONECKER_MAX: usize = 40;

/// Relative residual accepted by [`dlyap`].
pub const DLYAP_TOL: f64 = 1e-9;

/// Solves the discrete Lyapunov (Stein) equation `A X A^T - X + Q = 0`.
///
/// Method: for `n <= 40` ([`DLYAP_KRONECKER_MAX`]) the vec form
/// `(A ⊗ A - I) vec X = -vec Q` by LU with partial pivoting plus one step of iterative
/// refinement (`O(n^6)` work, `n^2` unknowns: fine up to 40, 1600 unknowns). Above that the
/// squared Smith iteration `X <- X + A_k X A_k^T, A_k <- A_k^2`, which needs `rho(A) < 1`
/// and converges quadratically. Either way the result is accepted only when
/// `||A X A^T - X + Q||_F / (||A||_F^2 ||X||_F + ||X||_F + ||Q||_F) <= 1e-9`. A unique
/// solution needs `λ_i λ_j != 1` for all eigenvalue pairs; for a badly scaled `A`,
/// balance it first (the Gramian transforms with the similarity).
pub fn dlyap(a: &DMatrix<f64>, q: &DMatrix<f64>) -> LinalgResult<DMatrix<f64>> {
    let n = check_square(a, "A")?;
    if q.shape() != (n, n) {
        return Err(LinalgError::Dimension(format!(
            "Q is {}x{}, A is {n}x{n}",
            q.nrows(),
            q.ncols()
        )));
    }
    check_finite(a, "A")?;
    check_finite(q, "Q")?;
    if n == 0 {
        return Ok(DMatrix::zeros(0, 0));
    }
    let x = if n <= DLYAP_KRONECKER_MAX {
        dlyap_kronecker(a, q)?
    } else {
        dlyap_smith(a, q)?
    };
    let x = if q == &q.transpose() {
        symmetrize(&x)
    } else {
        x
    };
    let res = dlyap_residual(a, q, &x);
    if res.is_nan() || res > DLYAP_TOL {
        return Err(LinalgError::Residual {
            what: "discrete Lyapunov equation A X A^T - X + Q = 0".into(),
            residual: res,
        });
    }
    Ok(x)
}

/// The observability form `A^T X A - X + Q = 0` (e.g. `Q = C^T C`: the observability
/// Gramian), solved as [`dlyap`] of `A^T`.
pub fn dlyap_obs(a: &DMatrix<f64>, q: &DMatrix<f64>) -> LinalgResult<DMatrix<f64>> {
    dlyap(&a.transpose(), q)
}

/// Relative residual of `A X A^T - X + Q = 0` as [`dlyap`] defines it.
pub fn dlyap_residual(a: &DMatrix<f64>, q: &DMatrix<f64>, x: &DMatrix<f64>) -> f64 {
    let r = a * x * a.transpose() - x + q;
    let scale = a.norm().powi(2) * x.norm() + x.norm() + q.norm();
    if scale == 0.0 {
        0.0
    } else {
        r.norm() / scale
    }
}

fn dlyap_kronecker(a: &DMatrix<f64>, q: &DMatrix<f64>) -> LinalgResult<DMatrix<f64>> {
    let n = a.nrows();
    let nn = n * n;
    // Column-major vec: vec(A X A^T) = (A ⊗ A) vec X; entry ((i,j),(k,l)) = a_ik a_jl with
    // row index i + n j and column index k + n l.
    let mut m = DMatrix::<f64>::zeros(nn, nn);
    for j in 0..n {
        for i in 0..n {
            let row = i + n * j;
            for l in 0..n {
                let ajl = a[(j, l)];
                if ajl == 0.0 {
                    continue;
                }
                for k in 0..n {
                    m[(row, k + n * l)] = a[(i, k)] * ajl;
                }
            }
            m[(row, row)] -= 1.0;
        }
    }
    let rhs = DVector::from_iterator(nn, q.iter().map(|v| -v));
    let lu = m.clone().lu();
    let mut x = lu.solve(&rhs).ok_or_else(|| {
        LinalgError::Singular("A ⊗ A - I (an eigenvalue pair with λ_i λ_j = 1)".into())
    })?;
    // One step of iterative refinement.
    let r = &rhs - &m * &x;
    if let Some(dx) = lu.solve(&r) {
        x += dx;
    }
    let x = DMatrix::from_column_slice(n, n, x.as_slice());
    check_finite(&x, "Lyapunov solution")?;
    Ok(x)
}

fn dlyap_smith(a: &DMatrix<f64>, q: &DMatrix<f64>) -> LinalgResult<DMatrix<f64>> {
    let mut ak = a.clone();
    let mut x = q.clone();
    for _ in 0..64 {
        let dx = &ak * &x * ak.transpose();
        x += &dx;
        ak = &ak * &ak;
        check_finite(&x, "Smith iteration (A not Schur-stable?)")?;
        if dx.norm() <= f64::EPSILON * x.norm() {
            return Ok(x);
        }
    }
    Err(LinalgError::NoConvergence(
        "squared Smith iteration for A X A^T - X + Q = 0 (needs rho(A) < 1)".into(),
    ))
}

// ---------------------------------------------------------------------------------------------
// Discrete algebraic Riccati equation (filter form)
// ---------------------------------------------------------------------------------------------

/// Relative residual accepted by [`dare_filter`].
pub const DARE_TOL: f64 = 1e-9;

/// The stabilizing solution of a filtering DARE, with its checks.
#[derive(Debug, Clone, PartialEq)]
pub struct DareFilterSolution {
    /// The a-priori (one-step prediction) error covariance `P` (n x n, symmetric).
    pub p: DMatrix<f64>,
    /// `||P - (A P A^T - A P C^T (C P C^T + R)^-1 C P A^T + Q)||_F / ||P||_F`.
    pub residual_rel: f64,
    /// Doubling steps taken.
    pub iterations: usize,
    /// Spectral radius of the closed loop `(I - K C) A`, `K = P C^T (C P C^T + R)^-1`.
    pub closed_loop_radius: f64,
}

/// Solves the *filtering* discrete algebraic Riccati equation for the a-priori covariance
///
/// `P = A P A^T - A P C^T (C P C^T + R)^-1 C P A^T + Q`
///
/// (`a`: n x n state transition, `c`: p x n measurement matrix, `q`: n x n process noise,
/// `r`: p x p measurement noise, positive definite) by the structured doubling algorithm
/// (SDA; E. K.-W. Chu, H.-Y. Fan, W.-W. Lin, "A structure-preserving doubling algorithm for
/// continuous-time algebraic Riccati equations", LAA 396, 2005, and its discrete form),
/// written directly for the filter (dual) equation:
///
/// `F_0 = A^T`, `G_0 = C^T R^-1 C`, `H_0 = Q`,
/// `W_k = I + G_k H_k`,
/// `F_{k+1} = F_k W_k^-1 F_k`, `G_{k+1} = G_k + F_k W_k^-1 G_k F_k^T`,
/// `H_{k+1} = H_k + F_k^T H_k W_k^-1 F_k`,
///
/// and `H_k -> P` quadratically. The solution is accepted only when the iteration converged,
/// the relative residual is below [`DARE_TOL`] (1e-9) and `(I - K C) A` is Schur-stable
/// (spectral radius < 1): otherwise there is no stabilizing solution and an error is returned.
///
/// Hand-written because no maintained Rust crate solves DAREs.
pub fn dare_filter(
    a: &DMatrix<f64>,
    c: &DMatrix<f64>,
    q: &DMatrix<f64>,
    r: &DMatrix<f64>,
) -> LinalgResult<DareFilterSolution> {
    let n = check_square(a, "A")?;
    let p_meas = c.nrows();
    if c.ncols() != n || q.shape() != (n, n) || r.shape() != (p_meas, p_meas) {
        return Err(LinalgError::Dimension(format!(
            "A {n}x{n}, C {}x{}, Q {}x{}, R {}x{}",
            c.nrows(),
            c.ncols(),
            q.nrows(),
            q.ncols(),
            r.nrows(),
            r.ncols()
        )));
    }
    for (m, w) in [(a, "A"), (c, "C"), (q, "Q"), (r, "R")] {
        check_finite(m, w)?;
    }
    let r_chol = nalgebra::Cholesky::new(symmetrize(r))
        .ok_or_else(|| LinalgError::Singular("R is not positive definite".into()))?;
    let id = DMatrix::<f64>::identity(n, n);
    let mut f = a.transpose();
    let mut g = symmetrize(&(c.transpose() * r_chol.solve(c)));
    let mut h = symmetrize(q);
    let mut iterations = 0;
    let mut converged = false;
    let mut last_dh = f64::INFINITY;
    for k in 1..=100 {
        iterations = k;
        let w = &id + &g * &h;
        let lu = w.lu();
        let wf = lu
            .solve(&f)
            .ok_or_else(|| LinalgError::Singular("I + G_k H_k in SDA".into()))?;
        let wg = lu
            .solve(&g)
            .ok_or_else(|| LinalgError::Singular("I + G_k H_k in SDA".into()))?;
        let h_new = symmetrize(&(&h + f.transpose() * &h * &wf));
        let g_new = symmetrize(&(&g + &f * wg * f.transpose()));
        let f_new = &f * wf;
        check_finite(&h_new, "SDA iterate (no stabilizing solution?)")?;
        let dh = (&h_new - &h).norm();
        last_dh = dh;
        h = h_new;
        g = g_new;
        f = f_new;
        if dh <= 1e-15 * h.norm() || h.norm() == 0.0 {
            converged = true;
            break;
        }
    }
    // A last step that still moved P by more than 1e-10 relative means no convergence; a
    // stagnating last digit or two is left to the residual check below.
    if !converged && (last_dh.is_nan() || last_dh > 1e-10 * h.norm()) {
        return Err(LinalgError::NoConvergence(
            "SDA doubling for the filter DARE (100 steps)".into(),
        ));
    }
    let p = h;
    let residual_rel = dare_filter_residual(a, c, q, r, &p)?;
    if residual_rel.is_nan() || residual_rel > DARE_TOL {
        return Err(LinalgError::Residual {
            what: "filter DARE P = A P A^T - A P C^T (C P C^T + R)^-1 C P A^T + Q".into(),
            residual: residual_rel,
        });
    }
    let k = filter_gain(c, r, &p)?;
    let closed = (&id - &k * c) * a;
    let closed_loop_radius = spectral_radius(&closed)?;
    if closed_loop_radius.is_nan() || closed_loop_radius >= 1.0 {
        return Err(LinalgError::NotStabilizing(format!(
            "closed loop (I - K C) A has spectral radius {closed_loop_radius:.6}"
        )));
    }
    Ok(DareFilterSolution {
        p,
        residual_rel,
        iterations,
        closed_loop_radius,
    })
}

/// The steady-state measurement-update gain `K = P C^T (C P C^T + R)^-1` (MATLAB's `M`).
pub fn filter_gain(
    c: &DMatrix<f64>,
    r: &DMatrix<f64>,
    p: &DMatrix<f64>,
) -> LinalgResult<DMatrix<f64>> {
    let s = symmetrize(&(c * p * c.transpose() + r));
    let chol = nalgebra::Cholesky::new(s)
        .ok_or_else(|| LinalgError::Singular("C P C^T + R is not positive definite".into()))?;
    // K^T = S^-1 C P (P, S symmetric).
    let kt = chol.solve(&(c * p));
    Ok(kt.transpose())
}

/// `||P - (A P A^T - A P C^T (C P C^T + R)^-1 C P A^T + Q)||_F / ||P||_F`.
pub fn dare_filter_residual(
    a: &DMatrix<f64>,
    c: &DMatrix<f64>,
    q: &DMatrix<f64>,
    r: &DMatrix<f64>,
    p: &DMatrix<f64>,
) -> LinalgResult<f64> {
    let s = c * p * c.transpose() + r;
    let apc = a * p * c.transpose();
    let x = solve(&s, &apc.transpose(), "C P C^T + R")?;
    let rhs = a * p * a.transpose() - &apc * x + q;
    let pn = p.norm();
    Ok(if pn == 0.0 {
        (p - rhs).norm()
    } else {
        (p - rhs).norm() / pn
    })
}

#[cfg(test)]
mod tests {
    #[test]
    fn balance_ends_on_entries_whose_squares_overflow() {
        // The companion matrix of a fuzzed spec (a 1e300 coefficient): nalgebra's balancing
        // alone never returned.
        for big in [1e300, -1e200, 1.7e308, 1e-300, 4e-320] {
            let a = nalgebra::DMatrix::from_row_slice(
                3,
                3,
                &[
                    0.5, big, 0.0, //
                    1.0, 0.0, 0.0, //
                    0.0, 1.0, -0.25,
                ],
            );
            let (b, d) = super::balance(&a);
            assert!(b.iter().all(|v| v.is_finite()), "{big:e}: {b}");
            // D^-1 A D, entry by entry (powers of two: exact).
            for i in 0..3 {
                for j in 0..3 {
                    assert_eq!(b[(i, j)], a[(i, j)] * d[j] / d[i], "{big:e} ({i},{j})");
                }
            }
            // Returns (a value or an error: the point is that it returns).
            let _ = super::eigenvalues(&a);
        }
    }

    use super::*;

    fn rel(a: &DMatrix<f64>, b: &DMatrix<f64>) -> f64 {
        (a - b).norm() / b.norm()
    }

    #[test]
    fn expm_diagonal_and_rotation() {
        // Diagonal: every Padé degree and scaling path.
        for s in [1e-3, 0.1, 0.9, 2.0, 5.0, 40.0, 700.0] {
            let a = DMatrix::from_diagonal(&DVector::from_vec(vec![-s, s / 3.0, 0.0]));
            let e = expm(&a).unwrap();
            let want =
                DMatrix::from_diagonal(&DVector::from_vec(vec![(-s).exp(), (s / 3.0).exp(), 1.0]));
            assert!(rel(&e, &want) < 1e-13, "s={s}: {}", rel(&e, &want));
        }
        // Rotation generator [[0, w], [-w, 0]] -> [[cos, sin], [-sin, cos]].
        for w in [0.01, 1.0, 3.0, 30.0, 1000.0] {
            let a = DMatrix::from_row_slice(2, 2, &[0.0, w, -w, 0.0]);
            let e = expm(&a).unwrap();
            let want = DMatrix::from_row_slice(2, 2, &[w.cos(), w.sin(), -w.sin(), w.cos()]);
            assert!(
                (&e - &want).amax() < 1e-12 * w.max(1.0),
                "w={w}: {}",
                (&e - &want).amax()
            );
        }
        // Nilpotent Jordan block: e^{[[0,1],[0,0]] t} = [[1, t], [0, 1]].
        let e = expm(&DMatrix::from_row_slice(2, 2, &[0.0, 7.5, 0.0, 0.0])).unwrap();
        assert!(rel(&e, &DMatrix::from_row_slice(2, 2, &[1.0, 7.5, 0.0, 1.0])) < 1e-15);
    }

    #[test]
    fn zoh_scalar_closed_form() {
        let (a, b) = zoh(
            &DMatrix::from_element(1, 1, -2.0),
            &DMatrix::from_element(1, 1, 3.0),
            0.5,
        )
        .unwrap();
        let ad = (-1.0f64).exp();
        assert!((a[(0, 0)] - ad).abs() < 1e-15);
        assert!((b[(0, 0)] - 3.0 / 2.0 * (1.0 - ad)).abs() < 1e-15);
    }

    #[test]
    fn van_loan_scalar_closed_form() {
        // ∫_0^T e^{2 a t} w dt = w (e^{2 a T} - 1) / (2 a)
        let (a, w, t) = (-3.0, 0.7, 0.2);
        let q = van_loan_noise(
            &DMatrix::from_element(1, 1, a),
            &DMatrix::from_element(1, 1, w),
            t,
        )
        .unwrap();
        let want = w * ((2.0 * a * t).exp() - 1.0) / (2.0 * a);
        assert!((q[(0, 0)] - want).abs() < 1e-15 * want.abs() * 10.0);
    }

    #[test]
    fn dlyap_residual_small_both_methods() {
        let a = DMatrix::from_fn(6, 6, |i, j| ((i * 7 + j * 3) % 11) as f64 / 25.0 - 0.2);
        assert!(spectral_radius(&a).unwrap() < 1.0);
        let q = DMatrix::from_fn(6, 6, |i, j| if i == j { 1.0 + i as f64 } else { 0.1 });
        let x = dlyap(&a, &q).unwrap();
        assert!(
            dlyap_residual(&a, &q, &x) < 1e-15,
            "{}",
            dlyap_residual(&a, &q, &x)
        );
        let xs = dlyap_smith(&a, &q).unwrap();
        assert!(rel(&xs, &x) < 1e-13);
        // Scalar closed form x = q / (1 - a^2).
        let x = dlyap(
            &DMatrix::from_element(1, 1, 0.9),
            &DMatrix::from_element(1, 1, 2.0),
        )
        .unwrap();
        assert!((x[(0, 0)] - 2.0 / (1.0 - 0.81)).abs() < 1e-13);
        // Unit-circle eigenvalue: singular, reported.
        assert!(dlyap(
            &DMatrix::from_element(1, 1, 1.0),
            &DMatrix::from_element(1, 1, 1.0)
        )
        .is_err());
    }

    #[test]
    fn dare_scalar_closed_form() {
        // p = a^2 p - a^2 p^2 c^2 / (c^2 p + r) + q  <=>  c^2 p^2 + (r - a^2 r - q c^2) p - q r = 0.
        for (a, c, q, r) in [
            (0.9f64, 1.0f64, 0.1f64, 0.1f64),
            (1.5, 2.0, 1e-3, 4.0),
            (-0.3, 0.5, 2.0, 1e-4),
        ] {
            let bq = r - a * a * r - q * c * c;
            let p_want = (-bq + (bq * bq + 4.0 * c * c * q * r).sqrt()) / (2.0 * c * c);
            let m = |v: f64| DMatrix::from_element(1, 1, v);
            let sol = dare_filter(&m(a), &m(c), &m(q), &m(r)).unwrap();
            assert!(
                (sol.p[(0, 0)] - p_want).abs() < 1e-13 * p_want,
                "{} vs {p_want}",
                sol.p[(0, 0)]
            );
            assert!(sol.residual_rel < 1e-14);
            assert!(sol.closed_loop_radius < 1.0);
        }
    }

    #[test]
    fn dare_undetectable_fails() {
        // Unstable mode not seen by C and driven by noise: no stabilizing solution.
        let a = DMatrix::from_row_slice(2, 2, &[1.2, 0.0, 0.0, 0.5]);
        let c = DMatrix::from_row_slice(1, 2, &[0.0, 1.0]);
        let q = DMatrix::identity(2, 2);
        let r = DMatrix::from_element(1, 1, 1.0);
        assert!(dare_filter(&a, &c, &q, &r).is_err());
    }

    #[test]
    fn eigenvalues_of_rotation_and_triangular() {
        let a = DMatrix::from_row_slice(3, 3, &[0.5, 0.4, 0.0, -0.4, 0.5, 0.0, 0.0, 0.0, -0.25]);
        let mut ev = eigenvalues(&a).unwrap();
        ev.sort_by(|x, y| {
            x.re.partial_cmp(&y.re)
                .unwrap()
                .then(x.im.partial_cmp(&y.im).unwrap())
        });
        assert!((ev[0] - Complex::new(-0.25, 0.0)).norm() < 1e-15);
        assert!((ev[1] - Complex::new(0.5, -0.4)).norm() < 1e-15);
        assert!((ev[2] - Complex::new(0.5, 0.4)).norm() < 1e-15);
    }
}
