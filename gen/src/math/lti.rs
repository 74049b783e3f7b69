//! Discrete linear time-invariant systems in state-space form, with the measures qforge
//! needs: poles, DC gain, H2 and L1 norms, impulse responses and simulation.

use crate::math::linalg::{self, LinalgError, LinalgResult};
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

/// Samples between two checks of the tail bound in [`StateSpace::impulse_sums`].
pub const IMPULSE_BLOCK: usize = 1024;
/// [`StateSpace::l1_norm`] stops when the rigorous tail bound of every path is below this
/// fraction of the path's sum (so the reported L1, sum plus tail bound, is an upper bound
/// within 1e-12 of the true value).
pub const IMPULSE_TAIL_REL: f64 = 1e-12;
/// Largest decay horizon `K` (`||A^K||_F <= 1/2`) accepted: 2^24 samples, a pole radius
/// within about 4e-8 of the unit circle (issue 11 asks for poles within 1e-7 of the circle;
/// 16 times the horizon of the corpus' notch, whose poles lie within 1e-6 of z = 1). Beyond it the impulse response decays too slowly to be
/// summed (the sums run tens of horizons: at 2^30, a pole 1e-9 from the circle, one norm
/// took minutes and `qforge design` did not finish in 10 minutes, found by the design_flow
/// fuzz target) and the norms are an error, never a truncated sum.
pub const DECAY_HORIZON_MAX: u64 = 1 << 24;
/// Past this many samples, [`StateSpace::impulse_sums`] accepts a tail bound of
/// 1e-7 of the sum (L1 or energy): the reported norms stay rigorous upper bounds,
/// and a resonator 1e-6 from the unit circle needs ~40 % fewer samples.
pub const LONG_SUM: usize = 1 << 20;

fn rel_long(needed: SumsNeeded) -> f64 {
    match needed {
        SumsNeeded::L1 => 1e-7,
        SumsNeeded::Energy => 1e-7,
    }
}

/// Agreement required between the Gramian H2 norm and the impulse-response energy
/// (relative, on the squared norm, beyond the tail bound).
pub const H2_CROSS_CHECK_REL: f64 = 1e-6;

/// The L1 norm (sum of absolute impulse-response samples) per input-output path.
#[derive(Debug, Clone, PartialEq)]
pub struct L1Norm {
    /// outputs x inputs: `sum_k |h_ij[k]|`, `h[0] = D`, plus the rigorous bound on the part
    /// not summed (an upper bound of the true norm, within [`IMPULSE_TAIL_REL`], or 1e-7
    /// for sums longer than [`LONG_SUM`] samples).
    pub norm: DMatrix<f64>,
    /// Samples summed, `h[0]` included.
    pub length_used: usize,
    /// The sum reached its tail bound. When false (the system does not decay within
    /// [`DECAY_HORIZON_MAX`], or overflows), `norm` is `|D|` only and must not be used.
    pub converged: bool,
    /// Largest tail bound over the paths, relative to the path's sum.
    pub tail_rel: f64,
}

/// Impulse-response sums with rigorous tail bounds ([`StateSpace::impulse_sums`]).
#[derive(Debug, Clone, PartialEq)]
pub struct ImpulseSums {
    /// outputs x inputs: `sum_{k<N} |h[k]|`.
    pub l1_head: DMatrix<f64>,
    /// outputs x inputs: bound on `sum_{k>=N} |h[k]|`.
    pub l1_tail: DMatrix<f64>,
    /// outputs x inputs: `sum_{k<N} h[k]^2`.
    pub energy_head: DMatrix<f64>,
    /// outputs x inputs: bound on `sum_{k>=N} h[k]^2`.
    pub energy_tail: DMatrix<f64>,
    /// N, the samples summed (`h[0]` included).
    pub length: usize,
    /// The decay horizon K: `||A^K||_F <= q <= 1/2` (1 without states).
    pub horizon: u64,
}

impl ImpulseSums {
    /// The energies `(sum h^2, tail bound)` of the paths `rows x cols` (for
    /// [`StateSpace::h2_norm_checked_by`] of a subsystem).
    pub fn energy_block(&self, rows: &[usize], cols: &[usize]) -> (DMatrix<f64>, DMatrix<f64>) {
        let pick = |m: &DMatrix<f64>| {
            DMatrix::from_fn(rows.len(), cols.len(), |i, j| m[(rows[i], cols[j])])
        };
        (pick(&self.energy_head), pick(&self.energy_tail))
    }

    /// `sum |h|` plus its tail bound (an upper bound of the L1 norm).
    pub fn l1(&self) -> DMatrix<f64> {
        &self.l1_head + &self.l1_tail
    }
    /// `sum h^2` plus its tail bound (an upper bound of the squared H2 norm).
    pub fn energy(&self) -> DMatrix<f64> {
        &self.energy_head + &self.energy_tail
    }
}

/// Which sums [`StateSpace::impulse_sums`] must bring below its tolerance.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SumsNeeded {
    /// The L1 sums (and, with them, the energies).
    L1,
    /// The energies only (they converge twice as fast).
    Energy,
}

impl StateSpace {
    /// The same system with `A` balanced by an exact power-of-two diagonal similarity
    /// ([`linalg::balance`]), `B` and `C` scaled to match: the transfer function is
    /// unchanged bit for bit in exact arithmetic, and badly scaled realizations (entries
    /// over many decades) give usable Gramians and roots.
    pub fn diagonally_balanced(&self) -> StateSpace {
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

    /// `H(e^{j w})` of every path, `[output][input]`, at the normalized angular frequency `w`.
    pub fn frequency_response(&self, w: f64) -> Option<DMatrix<Complex<f64>>> {
        let n = self.n_states();
        let z = Complex::new(w.cos(), w.sin());
        let a = self.a.map(|x| Complex::new(x, 0.0));
        let b = self.b.map(|x| Complex::new(x, 0.0));
        let c = self.c.map(|x| Complex::new(x, 0.0));
        let d = self.d.map(|x| Complex::new(x, 0.0));
        if n == 0 {
            return Some(d);
        }
        let m = DMatrix::<Complex<f64>>::identity(n, n) * z - a;
        let x = m.lu().solve(&b)?;
        Some(c * x + d)
    }

    /// H2 norm of every input-output path (outputs x inputs):
    /// `sqrt(d_ij^2 + b_j^T W_i b_j)`, `W_i` the observability Gramian of output i
    /// (`A^T W A - W + c_i^T c_i = 0`), on the diagonally balanced system. Right or an error:
    /// the Lyapunov solution must pass its residual check and be positive semidefinite to
    /// rounding, the squared norm must not be negative (never clamped), and the result must
    /// agree with the impulse-response energy `sum h^2` (with its rigorous tail bound,
    /// [`Self::impulse_sums`]) to [`H2_CROSS_CHECK_REL`]. Needs a stable system.
    pub fn h2_norm(&self) -> LinalgResult<DMatrix<f64>> {
        self.h2_norm_checked_by(None)
    }

    /// [`Self::h2_norm`], cross-checked against impulse-response energies the caller already
    /// has (`(sum h^2, its tail bound)`, outputs x inputs, from [`Self::impulse_sums`] of
    /// this system or of a larger one with the same `A` whose paths include these, e.g. the
    /// node system `[u | e] -> z` whose L1 sums the scaling needs), instead of a second
    /// impulse pass; `None` sums them here. The check is the same.
    pub fn h2_norm_checked_by(
        &self,
        energy: Option<(&DMatrix<f64>, &DMatrix<f64>)>,
    ) -> LinalgResult<DMatrix<f64>> {
        let s = self.balanced();
        if !s.is_stable() {
            return Err(LinalgError::NotStabilizing(
                "H2 norm of an unstable system is infinite".into(),
            ));
        }
        let mut out = DMatrix::zeros(s.n_outputs(), s.n_inputs());
        if s.n_states() == 0 {
            return Ok(s.d.abs());
        }
        if crate::math::linalg::structurally_nilpotent(&s.a) {
            // An FIR (every path a polynomial in z^-1 of degree at most n): the H2 norm is
            // the square root of the sum of the squared impulse-response samples, which
            // [`Self::impulse_sums`] gives exactly (its state vanishes after n samples, so
            // its tail bound is zero). The closed form, no Gramian to check it against.
            let exact = |t: &DMatrix<f64>| t.iter().all(|v| *v == 0.0);
            let own;
            let e = match energy {
                Some((h, t)) if h.shape() == out.shape() && exact(t) => h,
                _ => {
                    own = s.impulse_sums(SumsNeeded::Energy, 1e-9)?;
                    if !exact(&own.energy_tail) {
                        return Err(LinalgError::Residual {
                            what: "H2 norm of a structurally nilpotent system: the impulse \
                                   response did not vanish after n samples"
                                .into(),
                            residual: own.energy_tail.amax(),
                        });
                    }
                    &own.energy_head
                }
            };
            return Ok(e.map(f64::sqrt));
        }
        let own;
        let (energy_head, energy_tail) = match energy {
            Some((h, t)) => {
                if h.shape() != out.shape() || t.shape() != out.shape() {
                    return Err(LinalgError::Dimension(format!(
                        "H2 cross-check: energies {}x{} for a {}x{} system",
                        h.nrows(),
                        h.ncols(),
                        out.nrows(),
                        out.ncols()
                    )));
                }
                (h, t)
            }
            None => {
                own = s.impulse_sums(SumsNeeded::Energy, 1e-9)?;
                (&own.energy_head, &own.energy_tail)
            }
        };
        for i in 0..s.n_outputs() {
            let ci = s.c.row(i).into_owned();
            let w = linalg::dlyap_obs(&s.a, &(ci.transpose() * &ci))?;
            let wn = w.norm();
            // Positive semidefinite to rounding: the smallest eigenvalue of the symmetric
            // Gramian may be negative by the solver's error only.
            let ev = linalg::symmetrize(&w).symmetric_eigenvalues();
            let emin = ev.iter().copied().fold(f64::INFINITY, f64::min);
            if emin < -1e-8 * wn {
                return Err(LinalgError::Residual {
                    what: format!(
                        "H2 norm: the observability Gramian of output {i} is indefinite \
                         (eigenvalue {emin:.3e}, norm {wn:.3e}): the realization is too ill \
                         conditioned for a Gramian"
                    ),
                    residual: -emin / wn,
                });
            }
            for j in 0..s.n_inputs() {
                let bj = s.b.column(j);
                let v = (bj.transpose() * &w * bj)[(0, 0)];
                let h2sq = s.d[(i, j)].powi(2) + v;
                let scale = s.d[(i, j)].powi(2) + bj.norm_squared() * wn;
                if h2sq < -1e-12 * scale || h2sq.is_nan() {
                    return Err(LinalgError::Residual {
                        what: format!(
                            "H2 norm of path ({i}, {j}): the Gramian gives a negative square \
                             ({h2sq:.3e})"
                        ),
                        residual: -h2sq / scale.max(f64::MIN_POSITIVE),
                    });
                }
                let h2sq = h2sq.max(0.0);
                // Cross-check against the impulse-response energy.
                let (e, t) = (energy_head[(i, j)], energy_tail[(i, j)]);
                let tol = H2_CROSS_CHECK_REL * e.max(h2sq) + t + 1e-300;
                if (h2sq - e).abs() > tol + t {
                    return Err(LinalgError::Residual {
                        what: format!(
                            "H2 norm of path ({i}, {j}): the Gramian ({:.9e}) and the \
                             impulse-response energy ({:.9e}, tail bound {t:.1e}) disagree",
                            h2sq.sqrt(),
                            e.sqrt()
                        ),
                        residual: (h2sq - e).abs() / e.max(h2sq).max(f64::MIN_POSITIVE),
                    });
                }
                out[(i, j)] = h2sq.sqrt();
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

    /// Sums of `|h[k]|` and `h[k]^2` over every path with rigorous bounds on the tails,
    /// summed until every tail bound is below `rel` of its path's sum (a path that is zero
    /// is measured against the largest sum of its output row, else of all paths). No sample
    /// cap: the length follows from the decay.
    ///
    /// Tail bound (valid for any realization, normal or not): with `K` a power of two such
    /// that `q = ||A^K||_F <= 1/2` (found by squaring), and `x = A^(N-1) b` the state after
    /// N samples, `sum_{k>=N} |h_i[k]| = sum_{j>=0} |c_i A^j x|
    /// <= (sum_{j<K} ||c_i A^j||) ||x|| / (1 - q)`, and the same with squares and `1 - q^2`
    /// for the energy. An error when no `K <= DECAY_HORIZON_MAX` exists (a pole on or within
    /// ~1e-12 of the unit circle) or a value overflows.
    pub fn impulse_sums(&self, needed: SumsNeeded, rel: f64) -> LinalgResult<ImpulseSums> {
        let s = self.balanced();
        let (n, m, p) = (s.n_states(), s.n_inputs(), s.n_outputs());
        let mut l1 = s.d.abs();
        let mut en = s.d.map(|v| v * v);
        let zero = DMatrix::zeros(p, m);
        if n == 0 || m == 0 || p == 0 {
            return Ok(ImpulseSums {
                l1_head: l1,
                l1_tail: zero.clone(),
                energy_head: en,
                energy_tail: zero,
                length: 1,
                horizon: 1,
            });
        }
        // A structurally nilpotent A (an FIR): the state is exactly zero after at most n
        // samples, so the tail is zero once it is and unbounded before; no decay horizon.
        let nilpotent = crate::math::linalg::structurally_nilpotent(&s.a);
        // Decay horizon.
        let mut pk = s.a.clone();
        let mut horizon: u64 = 1;
        let q = loop {
            if nilpotent {
                break 0.0;
            }
            let f = pk.norm();
            if !f.is_finite() {
                return Err(LinalgError::NonFinite(
                    "powers of A overflow: the impulse response does not decay".into(),
                ));
            }
            if f <= 0.5 {
                break f;
            }
            if horizon >= DECAY_HORIZON_MAX {
                let r = linalg::spectral_radius(&s.a).unwrap_or(f64::NAN);
                return Err(LinalgError::NoConvergence(format!(
                    "the impulse response does not decay within 2^{} samples \
                     (||A^(2^{})|| > 1/2, pole radius {r:.15}): no rigorous sum",
                    DECAY_HORIZON_MAX.trailing_zeros(),
                    DECAY_HORIZON_MAX.trailing_zeros()
                )));
            }
            pk = &pk * &pk;
            horizon *= 2;
        };
        // Row factors sum_{j<K} ||c_i A^j|| and their squares.
        let a: Vec<f64> = (0..n * n).map(|k| s.a[(k / n, k % n)]).collect(); // row-major
        let mut r: Vec<f64> = (0..p * n).map(|k| s.c[(k / n, k % n)]).collect(); // rows of C
        let mut rn = vec![0.0; p * n];
        let mut s1 = vec![0.0f64; p];
        let mut s2 = vec![0.0f64; p];
        for _ in 0..if nilpotent { 0 } else { horizon } {
            for i in 0..p {
                let row = &r[i * n..(i + 1) * n];
                let nn: f64 = row.iter().map(|v| v * v).sum();
                s1[i] += nn.sqrt();
                s2[i] += nn;
            }
            // r <- r A
            for i in 0..p {
                for j in 0..n {
                    let mut acc = 0.0;
                    for k in 0..n {
                        acc += r[i * n + k] * a[k * n + j];
                    }
                    rn[i * n + j] = acc;
                }
            }
            std::mem::swap(&mut r, &mut rn);
        }
        // Rounding of these sums: a generous relative margin keeps the bound an upper bound.
        let f1 = (1.0 + 1e-6) / (1.0 - q);
        let f2 = (1.0 + 1e-6) / (1.0 - q * q);
        // Dense row-major copies of C and A, and the states of every input column in lanes
        // of `LANES` columns (`x[(g * n + row)][lane]`, column `g * LANES + lane`; padding
        // columns stay zero), so each product below runs over a whole lane array at once,
        // the loop the compiler vectorizes. Each column's dot product still adds
        // `c[i][0] x[0], c[i][1] x[1], ...` in order from 0.0, so every column rounds exactly
        // as a dot product of its own (a zero entry adds an exact +-0.0 to a sum that
        // started at +0.0: no change).
        const LANES: usize = 4;
        let groups = m.div_ceil(LANES);
        let cm: Vec<f64> = (0..p * n).map(|k| s.c[(k / n, k % n)]).collect();
        let mut x = vec![[0.0f64; LANES]; groups * n];
        for col in 0..m {
            for r in 0..n {
                x[(col / LANES) * n + r][col % LANES] = s.b[(r, col)];
            }
        }
        let mut xn = x.clone();
        let mut len: usize = 1;
        // Per-block sums (`blk[g * p + i][lane]`).
        let mut blk1 = vec![[0.0f64; LANES]; groups * p];
        let mut blk2 = vec![[0.0f64; LANES]; groups * p];
        let mut t1 = DMatrix::<f64>::zeros(p, m);
        let mut t2 = DMatrix::<f64>::zeros(p, m);
        loop {
            blk1.iter_mut().for_each(|v| *v = [0.0; LANES]);
            blk2.iter_mut().for_each(|v| *v = [0.0; LANES]);
            for g in 0..groups {
                let (xg, xng) = (&mut x[g * n..(g + 1) * n], &mut xn[g * n..(g + 1) * n]);
                let (b1, b2) = (&mut blk1[g * p..(g + 1) * p], &mut blk2[g * p..(g + 1) * p]);
                for _ in 0..IMPULSE_BLOCK {
                    // h = C x
                    for (i, (s1v, s2v)) in b1.iter_mut().zip(b2.iter_mut()).enumerate() {
                        let mut hv = [0.0f64; LANES];
                        for (k, xk) in xg.iter().enumerate() {
                            let c = cm[i * n + k];
                            for l in 0..LANES {
                                hv[l] += c * xk[l];
                            }
                        }
                        for l in 0..LANES {
                            s1v[l] += hv[l].abs();
                            s2v[l] += hv[l] * hv[l];
                        }
                    }
                    // x <- A x
                    for (r, out) in xng.iter_mut().enumerate() {
                        let mut acc = [0.0f64; LANES];
                        for (k, xk) in xg.iter().enumerate() {
                            let av = a[r * n + k];
                            for l in 0..LANES {
                                acc[l] += av * xk[l];
                            }
                        }
                        *out = acc;
                    }
                    xg.swap_with_slice(xng);
                    if nilpotent && xg.iter().all(|v| v.iter().all(|x| *x == 0.0)) {
                        // Every later sample of these columns is exactly zero.
                        break;
                    }
                }
            }
            len += IMPULSE_BLOCK;
            for i in 0..p {
                for col in 0..m {
                    l1[(i, col)] += blk1[(col / LANES) * p + i][col % LANES];
                    en[(i, col)] += blk2[(col / LANES) * p + i][col % LANES];
                }
            }
            if !l1.iter().chain(en.iter()).all(|v| v.is_finite()) {
                return Err(LinalgError::NonFinite(
                    "impulse-response sums overflow".into(),
                ));
            }
            // Tail bounds; past LONG_SUM samples the looser `rel_long` is enough.
            let rel = if len > LONG_SUM {
                rel.max(rel_long(needed))
            } else {
                rel
            };
            let mut done = true;
            let overall1 = l1.iter().copied().fold(0.0, f64::max);
            let overall2 = en.iter().copied().fold(0.0, f64::max);
            let xs: Vec<f64> = (0..m)
                .map(|col| {
                    (0..n)
                        .map(|r| x[(col / LANES) * n + r][col % LANES].powi(2))
                        .sum()
                })
                .collect();
            for i in 0..p {
                let row1 = (0..m).map(|j| l1[(i, j)]).fold(0.0, f64::max);
                let row2 = (0..m).map(|j| en[(i, j)]).fold(0.0, f64::max);
                let ref1 = if row1 > 0.0 { row1 } else { overall1 };
                let ref2 = if row2 > 0.0 { row2 } else { overall2 };
                for col in 0..m {
                    if nilpotent {
                        let t = if xs[col] == 0.0 { 0.0 } else { f64::INFINITY };
                        t1[(i, col)] = t;
                        t2[(i, col)] = t;
                    } else {
                        t1[(i, col)] = s1[i] * xs[col].sqrt() * f1;
                        t2[(i, col)] = s2[i] * xs[col] * f2;
                    }
                    let head1 = l1[(i, col)].max(1e-3 * ref1);
                    let head2 = en[(i, col)].max(1e-3 * ref2);
                    let ok = match needed {
                        SumsNeeded::L1 => t1[(i, col)] <= rel * head1 || t1[(i, col)] == 0.0,
                        SumsNeeded::Energy => t2[(i, col)] <= rel * head2 || t2[(i, col)] == 0.0,
                    };
                    done &= ok;
                }
            }
            if done {
                break;
            }
        }
        Ok(ImpulseSums {
            l1_head: l1,
            l1_tail: t1,
            energy_head: en,
            energy_tail: t2,
            length: len,
            horizon,
        })
    }

    /// L1 norm of every path, `sum_k |h_ij[k]|` with `h[0] = D`, as the sum plus its
    /// rigorous tail bound ([`Self::impulse_sums`] to [`IMPULSE_TAIL_REL`], 1e-7 past
    /// [`LONG_SUM`] samples): an upper bound within 1e-12 (1e-7) of the true norm, whatever the pole radius below `1 - ~1e-12`. See
    /// [`L1Norm::converged`] for the systems it cannot sum.
    pub fn l1_norm(&self) -> L1Norm {
        match self.impulse_sums(SumsNeeded::L1, IMPULSE_TAIL_REL) {
            Ok(s) => {
                let tail_rel = s
                    .l1_tail
                    .iter()
                    .zip(s.l1_head.iter())
                    .map(|(t, h)| if *h > 0.0 { t / h } else { 0.0 })
                    .fold(0.0, f64::max);
                L1Norm {
                    norm: s.l1(),
                    length_used: s.length,
                    converged: true,
                    tail_rel,
                }
            }
            Err(_) => L1Norm {
                norm: self.d.abs(),
                length_used: 1,
                converged: false,
                tail_rel: f64::INFINITY,
            },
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
        // The nonzeros of each row of A and C, in column order: the sums below skip the
        // zero products only (an FIR's delay line has one nonzero per row of A).
        let nz = |mat: &DMatrix<f64>| -> Vec<Vec<(usize, f64)>> {
            (0..mat.nrows())
                .map(|i| {
                    (0..mat.ncols())
                        .filter(|&j| mat[(i, j)] != 0.0)
                        .map(|j| (j, mat[(i, j)]))
                        .collect()
                })
                .collect()
        };
        let (a_rows, c_rows) = (nz(&self.a), nz(&self.c));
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
                for &(j, v) in &c_rows[i] {
                    s += v * x[j];
                }
                for (j, uj) in row.iter().enumerate() {
                    s += self.d[(i, j)] * uj;
                }
                *yi = s;
            }
            for i in 0..n {
                let mut s = 0.0;
                for &(j, v) in &a_rows[i] {
                    s += v * x[j];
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
    fn l1_of_a_pole_near_the_unit_circle_has_no_sample_cap() {
        // h[k] = a^(k-1): L1 = 1/(1 - a), 1e7 samples to decay to 1e-12 of the sum.
        let a = 1.0 - 1e-6;
        let l1 = first_order(a, 1.0, 1.0, 0.0).l1_norm();
        assert!(l1.converged);
        let want = 1.0 / (1.0 - a);
        assert!(
            (l1.norm[(0, 0)] - want).abs() < 1e-8 * want,
            "{}",
            l1.norm[(0, 0)]
        );
        assert!(l1.norm[(0, 0)] >= want * (1.0 - 1e-12));
        assert!(l1.length_used > 1 << 22);
        // On the unit circle: refused, not truncated.
        assert!(!first_order(1.0, 1.0, 1.0, 0.0).l1_norm().converged);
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
