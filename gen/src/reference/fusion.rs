//! H2- and H∞-optimal sensor-fusion filters from sensor and noise models (thesis section
//! 3.4, `type = "h2_fusion"` / `"hinf_fusion"`), their order reduction, and the
//! continuous filter that [`crate::reference::float_reference::float_reference`] discretizes.
//!
//! # The generalized plant (thesis 3.36, 3.46)
//! Exogenous inputs `w = [x, w_1, ..., w_m]` (displacement, unit white noises), control
//! input `u` (the estimate), measurements `y_i = S_i x + N_i w_i`, performance output
//! `z = T_W (u - x)`, filter `u = K y`. States: per sensor the states of `S_i` then `N_i`,
//! then those of `T_W` (driven by `u - x`). With biproper weight and noise models
//! `D11 = [-D_W, 0, ...] != 0`: no filter cancels it, the H2 norm is infinite for every K,
//! and (as MATLAB's `h2syn`) both syntheses work on the strictly proper part, the closed
//! loop with `D11` left out. The filters are strictly proper (`D_K = 0`), so the closed
//! loop's feed-through is exactly `D11`.
//!
//! # Numerics
//! - Frequency scaling: every model is rewritten in `s~ = s / ω0`, `ω0` the geometric
//!   middle of the model roots' span (the thesis' models span 62.8 .. 6.3e9 rad/s, so
//!   `ω0 ≈ 6.3e5`); the syntheses and the reduction run in `s~`, the filter is unscaled at
//!   the end (`A = ω0 A~`, `B = ω0 B~`). H2 norms scale by `sqrt(ω0)`, H∞ norms not at all.
//! - Normalization: `u~ = D12 u` gives `D12 = 1`; `y~ = Σ^-1 U^T y` (SVD `D21 = U Σ V^T`)
//!   gives orthonormal rows `D21 D21^T = I`. The thesis' `D21 D21^T` has condition ~4e12;
//!   after this the Riccati data are well scaled and `I - D21^T D21` is an exact projector.
//! - Riccati equations by [`continuous::care`] (matrix sign function + Newton refinement, residual
//!   checked).
//!
//! # Reduction (continuous, before discretization)
//! 1. Modes with `Re s < -2 pi fs` (faster than the sample rate; the thesis' H2 filter has
//!    two near -2e7 and -6.3e7 rad/s at 500 kHz) are split off by the spectral projector
//!    `(I - sign(A + 2 pi fs I)) / 2` and residualized (singular perturbation: their DC gain
//!    moves into `D`), truncated, or kept (`fast_modes`).
//! 2. The slow part is balanced (continuous Gramians, square-root method) and truncated to
//!    `order` states or to the Hankel values above `hankel_tol`; the a-priori bound on the
//!    H∞ error is `2 Σ dropped σ`. Continuous rather than discrete balancing: "fast" is
//!    defined in s, the reduction does not depend on the discretization chosen, and with
//!    Tustin (a bilinear map preserves Hankel singular values) it would give the same values.
//! 3. What each step cost is measured on a frequency grid up to Nyquist (max magnitude
//!    deviation in dB per input and of the fused sum `Σ K_i`, and the absolute error).

use crate::error::Result;
use crate::math::c2d::tf_to_ss;
use crate::math::continuous;
use crate::math::continuous::ContinuousSs;
use crate::math::linalg::{self, LinalgError};
use crate::spec::{ContinuousTf, FastModes, FilterKind, FusionNorm, FusionSpec, Reduction, Spec};
use nalgebra::{Complex, DMatrix};
use serde::Serialize;

/// Bisection on γ stops when `γ_hi / γ_lo <= 1 + GAMMA_REL_TOL` (1 %).
pub const GAMMA_REL_TOL: f64 = 0.01;

/// Frequency points per decade of the deviation grid.
const GRID_PER_DECADE: usize = 40;

/// The generalized plant in the scaled frequency `s~ = s / ω0`.
#[derive(Debug, Clone)]
pub struct Plant {
    /// `A` (n x n).
    pub a: DMatrix<f64>,
    /// Exogenous input matrix, columns `[x, w_1, ..., w_m]`.
    pub b1: DMatrix<f64>,
    /// Control input matrix (n x 1).
    pub b2: DMatrix<f64>,
    /// Performance output `z` (1 x n).
    pub c1: DMatrix<f64>,
    /// Measurements (m x n).
    pub c2: DMatrix<f64>,
    /// `w -> z` feed-through (`[-D_W, 0, ...]`).
    pub d11: DMatrix<f64>,
    /// `u -> z` feed-through (`D_W`).
    pub d12: DMatrix<f64>,
    /// `w -> y` feed-through.
    pub d21: DMatrix<f64>,
    /// The frequency scale ω0, rad/s.
    pub omega0: f64,
    /// An orthonormal basis of the null space of `D21` (columns), computed accurately (see
    /// [`null_space_d21`]); unchanged by the normalization `y~ = T y`.
    pub d21_null: DMatrix<f64>,
    /// `D21^+ C2` ((1 + m) x n), computed from the model feed-throughs with full relative
    /// accuracy ([`pinv_d21`]); unchanged by the normalization `y~ = T y` (it equals
    /// `D21~^T C2~` there). The filter Riccati data are formed from it: `A - B1 D21^+ C2`
    /// and `C2^T (D21 D21^T)^-1 C2 = (D21^+ C2)^T (D21^+ C2)`.
    pub d21_pinv_c2: DMatrix<f64>,
}

/// An orthonormal basis of the null space of `D21 = [d_s | diag(d_n)]` (column 0: the
/// sensors' feed-through of x, then one noise feed-through per sensor). With every `d_n,i`
/// non-zero it is the single vector `[1; -d_s,i / d_n,i]`, normalized: each component has
/// full relative accuracy, which the filter Riccati term `B1 (I - D21^+ D21) B1^T` needs
/// (for the thesis the x component is 3e-9 and `1 - D21^T D21` would lose it entirely).
/// Otherwise the eigenvectors of the projector `I - D21^+ D21` (absolute accuracy only).
pub fn null_space_d21(d21: &DMatrix<f64>) -> DMatrix<f64> {
    let m = d21.nrows();
    if (0..m).all(|i| d21[(i, 1 + i)] != 0.0) {
        let mut v = DMatrix::zeros(1 + m, 1);
        v[(0, 0)] = 1.0;
        for i in 0..m {
            v[(1 + i, 0)] = -d21[(i, 0)] / d21[(i, 1 + i)];
        }
        let n = v.norm();
        return v / n;
    }
    let pinv = d21
        .clone()
        .pseudo_inverse(1e-15 * d21.norm())
        .unwrap_or_else(|_| DMatrix::zeros(1 + m, m));
    let proj = DMatrix::<f64>::identity(1 + m, 1 + m) - pinv * d21;
    let e = linalg::symmetrize(&proj).symmetric_eigen();
    let cols: Vec<usize> = (0..=m).filter(|&j| e.eigenvalues[j] > 0.5).collect();
    DMatrix::from_fn(1 + m, cols.len(), |i, j| e.eigenvectors[(i, cols[j])])
}

/// The pseudo-inverse `D21^+ = D21^T (D21 D21^T)^-1` of `D21 = [d_s | diag(d_n)]`.
///
/// With every `d_n,i` non-zero, from the exact right inverse `E = [0; diag(1/d_n)]` and the
/// null vector `v = [1; -a] / ν` (`a_i = d_s,i / d_n,i`, `ν² = 1 + Σ a_j²`): `D21^+ = (I -
/// v v^T) E`, whose entries are `a_i / (ν² d_n,i)` (row x), `-a_k a_i / (ν² d_n,i)` (k != i)
/// and `(1 + Σ_{j != i} a_j²) / (ν² d_n,i)` (k = i): products and sums of positive terms,
/// each with full relative accuracy. Why: through `(D21 D21^T)^-1` (condition ~4e12 for the
/// thesis) or the normalization `y~ = T y` the entries that carry the slow sensor's
/// information cancel to ~1e-5 of their terms, and the filter Riccati solution, hence the
/// claimed H2 cost, was off by 1.7e-6 relative. Otherwise the SVD pseudo-inverse (absolute
/// accuracy only).
pub fn pinv_d21(d21: &DMatrix<f64>) -> DMatrix<f64> {
    let m = d21.nrows();
    if (0..m).all(|i| d21[(i, 1 + i)] != 0.0) {
        let dn: Vec<f64> = (0..m).map(|i| d21[(i, 1 + i)]).collect();
        let a: Vec<f64> = (0..m).map(|i| d21[(i, 0)] / dn[i]).collect();
        let a2: Vec<f64> = a.iter().map(|v| v * v).collect();
        let nu2 = 1.0 + a2.iter().sum::<f64>();
        let mut p = DMatrix::zeros(1 + m, m);
        for i in 0..m {
            p[(0, i)] = a[i] / (nu2 * dn[i]);
            for k in 0..m {
                p[(1 + k, i)] = if k == i {
                    let rest: f64 = (0..m).filter(|&j| j != i).map(|j| a2[j]).sum();
                    (1.0 + rest) / (nu2 * dn[i])
                } else {
                    -a[k] * a[i] / (nu2 * dn[i])
                };
            }
        }
        return p;
    }
    d21.clone()
        .pseudo_inverse(1e-15 * d21.norm())
        .unwrap_or_else(|_| DMatrix::zeros(1 + m, m))
}

/// A continuous filter `u = K y` (states, m inputs, 1 output).
#[derive(Debug, Clone, PartialEq)]
pub struct Synthesis {
    /// The filter in the scaled frequency `s~`.
    pub k: ContinuousSs,
    /// H2: the optimal cost of the strictly proper part that the Riccati solutions give,
    /// `sqrt(trace(B1^T X B1) + trace(F2 Y F2^T))`, in the scaled frequency.
    pub h2_claimed: Option<f64>,
    /// H∞: the γ of the central controller (feasible end of the bisection).
    pub gamma: Option<f64>,
    /// H∞: the largest γ found infeasible (the optimum lies in `[gamma_lower, gamma]`).
    pub gamma_lower: Option<f64>,
    /// Relative residuals of the two Riccati equations.
    pub riccati_residuals: [f64; 2],
    /// The closed loop of the strictly proper part ([`closed_loop`]), built from the
    /// normalized plant and filter (`y~ = T y`, `u~ = D12 u`: the same system, but without
    /// the cancellation `B_K D21` suffers in the original coordinates, where the two
    /// columns of `B_K` are ~1e6 and of opposite sign). Scaled frequency.
    pub closed_loop: ContinuousSs,
}

/// Everything a fusion design produced, in rad/s.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct FusionDesign {
    /// `h2_fusion` or `hinf_fusion`.
    pub filter_type: String,
    /// Frequency scale ω0 used by the syntheses, rad/s.
    pub omega0: f64,
    /// States of the generalized plant (= of the full-order filter).
    pub plant_states: usize,
    /// Full-order continuous filter: poles `[re, im]`, rad/s.
    pub full_poles: Vec<[f64; 2]>,
    /// Full-order filter DC gains `K_i(0)`.
    pub full_dc_gain: Vec<f64>,
    /// H2: optimal cost claimed by the Riccati solutions (strictly proper part).
    pub h2_claimed: Option<f64>,
    /// H2 norm of the strictly proper closed loop, from its Gramian (the independent check).
    pub closed_loop_h2: f64,
    /// H∞ norm of the strictly proper closed loop (Hamiltonian iteration).
    pub closed_loop_hinf: f64,
    /// The left-out feed-through `||D11||` (the closed loop's norm at infinite frequency).
    pub feedthrough: f64,
    /// H∞: γ of the central controller.
    pub gamma: Option<f64>,
    /// H∞: largest γ found infeasible.
    pub gamma_lower: Option<f64>,
    /// Relative residuals of the two Riccati equations.
    pub riccati_residuals: [f64; 2],
    /// How the modes above the sample rate were handled.
    pub fast_modes: String,
    /// Those modes (poles `[re, im]`, rad/s).
    pub fast_poles: Vec<[f64; 2]>,
    /// Hankel singular values of the full-order filter, descending (fast modes included:
    /// they are not small, which is why they are handled separately).
    pub full_hankel_singular_values: Vec<f64>,
    /// Hankel singular values of the slow part (what `order` / `hankel_tol` select from),
    /// descending.
    pub hankel_singular_values: Vec<f64>,
    /// States of the final filter.
    pub states: usize,
    /// A-priori bound `2 Σ dropped σ` on the balanced-truncation error (H∞ norm).
    pub truncation_bound: f64,
    /// Measured max `|K_slow - K_reduced|` over the grid (at most the bound).
    pub truncation_error: f64,
    /// Max `|20 log10 |K_i,reduced / K_i,full||` up to Nyquist, per input (all steps).
    pub max_deviation_db: Vec<f64>,
    /// Same for the fused response `G_xd = Σ S_i K_i` (displacement to estimate).
    pub fused_max_deviation_db: f64,
    /// Max `|K_i,reduced - K_i,full|` up to Nyquist, per input.
    pub max_abs_error: Vec<f64>,
    /// Reduced continuous filter: poles `[re, im]`, rad/s.
    pub poles: Vec<[f64; 2]>,
    /// Reduced filter DC gains.
    pub dc_gain: Vec<f64>,
    /// What was done, in words.
    pub notes: Vec<String>,
    /// The reduced continuous filter (rad/s), before discretization.
    #[serde(skip)]
    pub reduced: ContinuousSs,
    /// The full-order continuous filter (rad/s).
    #[serde(skip)]
    pub full: ContinuousSs,
}

fn lin(e: LinalgError) -> String {
    e.to_string()
}

/// Roots of a polynomial (descending powers; none for a constant or a polynomial whose
/// roots cannot be found, which then does not set the frequency scale).
fn roots(p: &[f64]) -> Vec<Complex<f64>> {
    let p: Vec<f64> = p.iter().copied().skip_while(|v| *v == 0.0).collect();
    if p.len() < 2 {
        return Vec::new();
    }
    crate::math::roots::poly_roots(&p)
        .map(|r| r.flat())
        .unwrap_or_default()
}

/// `ω0`: the geometric middle of the span of the non-zero model roots (1 if none).
pub fn frequency_scale(f: &FusionSpec) -> f64 {
    let mut mags: Vec<f64> = Vec::new();
    let mut add = |t: &ContinuousTf| {
        for r in roots(&t.num).into_iter().chain(roots(&t.den)) {
            if r.norm() > 0.0 && r.norm().is_finite() {
                mags.push(r.norm());
            }
        }
    };
    add(&f.weight);
    for s in &f.sensors {
        add(&s.model);
        add(&s.noise);
    }
    let lo = mags.iter().copied().fold(f64::INFINITY, f64::min);
    let hi = mags.iter().copied().fold(0.0, f64::max);
    if mags.is_empty() {
        1.0
    } else {
        (lo * hi).sqrt()
    }
}

/// `t(s)` realized in the scaled frequency `s~ = s / ω0`, diagonally balanced.
fn realize_scaled(t: &ContinuousTf, omega0: f64) -> std::result::Result<ContinuousSs, String> {
    let scale = |p: &[f64]| -> Vec<f64> {
        let n = p.len();
        p.iter()
            .enumerate()
            .map(|(i, v)| v * omega0.powi((n - 1 - i) as i32))
            .collect()
    };
    let (num, den) = (scale(&t.num), scale(&t.den));
    let lead = den[0];
    let num: Vec<f64> = num.iter().map(|v| v / lead).collect();
    let den: Vec<f64> = den.iter().map(|v| v / lead).collect();
    let ss = ContinuousSs::from_matrices(tf_to_ss(&num, &den)?);
    Ok(ss.diagonally_balanced())
}

/// Where a model lives in the spec, for errors: `(field, what)`.
type Located = (String, String);

/// Builds the generalized plant in the scaled frequency. Errors name the model field.
pub fn plant(f: &FusionSpec, omega0: f64) -> std::result::Result<Plant, Located> {
    let m = f.sensors.len();
    let mut blocks: Vec<(ContinuousSs, String)> = Vec::new();
    for (i, s) in f.sensors.iter().enumerate() {
        for (t, name) in [(&s.model, "model"), (&s.noise, "noise")] {
            let field = format!("filter.sensor[{i}].{name}");
            let ss = realize_scaled(t, omega0).map_err(|e| (field.clone(), e))?;
            blocks.push((ss, field));
        }
    }
    let w = realize_scaled(&f.weight, omega0).map_err(|e| ("filter.weight".to_string(), e))?;
    blocks.push((w, "filter.weight".into()));
    for (b, field) in &blocks {
        let ab = continuous::abscissa(&b.a).map_err(|e| (field.clone(), lin(e)))?;
        if ab >= 0.0 {
            return Err((
                field.clone(),
                format!(
                    "has a pole with real part {:.4e} rad/s >= 0: the models must be stable (the filter cannot stabilize a sensor or noise model, and an unstable weight has no finite cost)",
                    ab * omega0
                ),
            ));
        }
    }
    let n: usize = blocks.iter().map(|(b, _)| b.n_states()).sum();
    let mut p = Plant {
        a: DMatrix::zeros(n, n),
        b1: DMatrix::zeros(n, 1 + m),
        b2: DMatrix::zeros(n, 1),
        c1: DMatrix::zeros(1, n),
        c2: DMatrix::zeros(m, n),
        d11: DMatrix::zeros(1, 1 + m),
        d12: DMatrix::zeros(1, 1),
        d21: DMatrix::zeros(m, 1 + m),
        omega0,
        d21_null: DMatrix::zeros(1 + m, 0),
        d21_pinv_c2: DMatrix::zeros(1 + m, n),
    };
    let mut off = 0;
    for (k, (b, _)) in blocks.iter().enumerate() {
        let nb = b.n_states();
        p.a.view_mut((off, off), (nb, nb)).copy_from(&b.a);
        if k < 2 * m {
            let i = k / 2;
            let col = if k % 2 == 0 { 0 } else { 1 + i };
            p.b1.view_mut((off, col), (nb, 1)).copy_from(&b.b);
            p.c2.view_mut((i, off), (1, nb)).copy_from(&b.c);
            p.d21[(i, col)] = b.d[(0, 0)];
        } else {
            p.b1.view_mut((off, 0), (nb, 1)).copy_from(&(-&b.b));
            p.b2.view_mut((off, 0), (nb, 1)).copy_from(&b.b);
            p.c1.view_mut((0, off), (1, nb)).copy_from(&b.c);
            p.d11[(0, 0)] = -b.d[(0, 0)];
            p.d12[(0, 0)] = b.d[(0, 0)];
        }
        off += nb;
    }
    p.d21_null = null_space_d21(&p.d21);
    p.d21_pinv_c2 = matmul2(&pinv_d21(&p.d21), &p.c2);
    Ok(p)
}

/// The plant with `D12 = 1` and orthonormal rows of `D21`; returns it with `(δ, T)` such
/// that the original filter is `K = K~ T / δ`.
fn normalize(p: &Plant) -> std::result::Result<(Plant, f64, DMatrix<f64>), String> {
    let delta = p.d12[(0, 0)];
    if delta == 0.0 {
        return Err("the weight has no feed-through (D12 = 0)".into());
    }
    let svd = p.d21.clone().svd(true, true);
    let (u, s) = (svd.u.clone().expect("u"), svd.singular_values.clone());
    let m = p.d21.nrows();
    let smax = s.max();
    let smin = s.iter().copied().take(m).fold(f64::INFINITY, f64::min);
    if smin.is_nan() || smin <= 1e-15 * smax {
        return Err(format!(
            "D21 (measurement feed-through of displacement and noise) is rank deficient (singular values {smax:.3e} .. {smin:.3e}): some measurement has no noise at high frequency"
        ));
    }
    let mut t = u.transpose();
    for i in 0..m {
        t.row_mut(i).unscale_mut(s[i]);
    }
    // One re-orthonormalization (T <- L^-1 T, L L^T = (T D21)(T D21)^T, well conditioned):
    // the SVD leaves T D21 orthonormal only to ~eps / (σ_min / σ_max) (3e-10 for the
    // thesis), which the large entries of B1 would amplify.
    let d1 = matmul2(&t, &p.d21);
    let g = matmul2(&d1, &d1.transpose());
    let l = g
        .cholesky()
        .ok_or("D21 normalization: (T D21)(T D21)^T is not positive definite")?
        .l();
    let t = linalg::solve(&l, &t, "Cholesky factor").map_err(lin)?;
    let q = Plant {
        b2: &p.b2 / delta,
        d12: DMatrix::from_element(1, 1, 1.0),
        c2: matmul2(&t, &p.c2),
        d21: matmul2(&t, &p.d21),
        ..p.clone()
    };
    Ok((q, delta, t))
}

/// Undo [`normalize`] on a filter of the normalized plant.
fn denormalize(k: &ContinuousSs, delta: f64, t: &DMatrix<f64>) -> ContinuousSs {
    ContinuousSs {
        a: k.a.clone(),
        b: &k.b * t,
        c: &k.c / delta,
        d: &k.d * t / delta,
    }
}

/// H2-optimal filter of the strictly proper part (`D11` left out), `D_K = 0`.
///
/// The control equation is solved on the normalized plant; the filter equation on the
/// normalized plant with its states rescaled so that `Y` has a unit diagonal
/// ([`riccati_balance`], from a first solve), and `X` is carried over (`X~ = D X D`).
/// Why: the thesis' `Y` spans 3e2 .. 3.5e-12, and the cost lives in its smallest entries,
/// which a residual relative to `||Y||` does not pin down.
pub fn h2_synthesis(p: &Plant) -> std::result::Result<Synthesis, String> {
    let (q, delta, t) = normalize(p)?;
    let (qb, d) = riccati_balance(&q)?;
    let (kt, cost2, res) = h2_core(&q, &qb, &d)?;
    Ok(Synthesis {
        closed_loop: closed_loop(&qb, &kt),
        k: denormalize(&kt, delta, &t),
        h2_claimed: Some(cost2.max(0.0).sqrt()),
        gamma: None,
        gamma_lower: None,
        riccati_residuals: res,
    })
}

/// The plant with states `x = D x~`, `D_i = sqrt(Y_ii)` of its H2 filter Riccati solution
/// (1 where that is zero), so that `Y~ = D^-1 Y D^-1` has a unit diagonal; and `D`.
pub fn riccati_balance(q: &Plant) -> std::result::Result<(Plant, Vec<f64>), String> {
    let n = q.a.nrows();
    let y = solve_y(q, None)?.x;
    let ymax = (0..n).map(|i| y[(i, i)]).fold(0.0f64, f64::max);
    let d: Vec<f64> = (0..n)
        .map(|i| {
            let yi = y[(i, i)];
            if yi > 1e-300 && yi > 1e-30 * ymax {
                yi.sqrt()
            } else {
                1.0
            }
        })
        .collect();
    let mut r = q.clone();
    for i in 0..n {
        for j in 0..n {
            r.a[(i, j)] *= d[j] / d[i];
        }
        r.b1.row_mut(i).unscale_mut(d[i]);
        r.b2.row_mut(i).unscale_mut(d[i]);
        r.c1.column_mut(i).scale_mut(d[i]);
        r.c2.column_mut(i).scale_mut(d[i]);
        r.d21_pinv_c2.column_mut(i).scale_mut(d[i]);
    }
    Ok((r, d))
}

/// The control Riccati solution on `q` (H2 for `gamma = None`), carried to the
/// coordinates `x = D x~`: `X~ = D X D`.
fn solve_x(
    q: &Plant,
    d: &[f64],
    gamma: Option<f64>,
) -> std::result::Result<(DMatrix<f64>, f64), String> {
    let n = q.a.nrows();
    let ax = &q.a - &q.b2 * &q.c1;
    let mut gx = &q.b2 * q.b2.transpose();
    if let Some(g) = gamma {
        gx -= &q.b1 * q.b1.transpose() / (g * g);
    }
    let gx = linalg::symmetrize(&gx);
    let qx = DMatrix::zeros(n, n); // C1^T (I - D12 D12^T) C1 = 0 for a scalar z
    let x =
        continuous::care(&ax, &gx, &qx).map_err(|e| format!("control Riccati equation: {e}"))?;
    let xb = DMatrix::from_fn(n, n, |i, j| x.x[(i, j)] * d[i] * d[j]);
    Ok((xb, x.residual_rel))
}

/// The filter Riccati solution on `q` (H2 for `gamma = None`). Its data come from the
/// accurately computed `M = D21^+ C2` ([`Plant::d21_pinv_c2`]): `A - B1 M`, `M^T M`, with
/// compensated products.
fn solve_y(q: &Plant, gamma: Option<f64>) -> std::result::Result<continuous::CareSolution, String> {
    let mc = &q.d21_pinv_c2;
    let ay = &q.a - matmul2(&q.b1, mc);
    let mut gy = matmul2(&mc.transpose(), mc);
    if let Some(g) = gamma {
        gy -= q.c1.transpose() * &q.c1 / (g * g);
    }
    let gy = linalg::symmetrize(&gy);
    let bn = &q.b1 * &q.d21_null;
    let qy = linalg::symmetrize(&(&bn * bn.transpose()));
    continuous::care(&ay.transpose(), &gy, &qy).map_err(|e| format!("filter Riccati equation: {e}"))
}

/// One H2 solve: `X` on `q`, `Y` on the balanced `qb`; the filter in `qb` coordinates,
/// `cost^2 = trace(B1^T X B1) + trace(F2 Y F2^T)`, residuals.
fn h2_core(
    q: &Plant,
    qb: &Plant,
    d: &[f64],
) -> std::result::Result<(ContinuousSs, f64, [f64; 2]), String> {
    let (x, rx) = solve_x(q, d, None)?;
    let y = solve_y(qb, None)?;
    let f2 = -(qb.b2.transpose() * &x + &qb.c1);
    let l2 = -(&y.x * qb.c2.transpose() + &qb.b1 * qb.d21.transpose());
    let kt = ContinuousSs {
        a: &qb.a + &qb.b2 * &f2 + &l2 * &qb.c2,
        b: -&l2,
        c: f2.clone(),
        d: DMatrix::zeros(1, qb.c2.nrows()),
    };
    let cost2 = (qb.b1.transpose() * &x * &qb.b1).trace() + (&f2 * &y.x * f2.transpose()).trace();
    Ok((kt, cost2, [rx, y.residual_rel]))
}

/// The central H∞ filter at `gamma` (in `qb` coordinates), or why γ is infeasible.
fn hinf_central(
    q: &Plant,
    qb: &Plant,
    d: &[f64],
    gamma: f64,
) -> std::result::Result<(ContinuousSs, [f64; 2]), String> {
    let n = q.a.nrows();
    let g2 = gamma.powi(-2);
    let (x, rx) = solve_x(q, d, Some(gamma)).map_err(|e| format!("X: {e}"))?;
    let y = solve_y(qb, Some(gamma)).map_err(|e| format!("Y: {e}"))?;
    let psd = |m: &DMatrix<f64>| {
        let e = m.clone().symmetric_eigenvalues();
        let max = e.iter().fold(0.0f64, |a, v| a.max(v.abs()));
        e.iter().all(|v| *v >= -1e-9 * max.max(1e-300))
    };
    if !psd(&x) || !psd(&y.x) {
        return Err("X or Y not positive semidefinite".into());
    }
    let rho = linalg::spectral_radius(&(&y.x * &x)).map_err(lin)?;
    if rho >= gamma * gamma * (1.0 - 1e-9) {
        return Err(format!("rho(X Y) = {rho:.3e} >= gamma^2"));
    }
    let q = qb;
    let f2 = -(&q.c1 + q.b2.transpose() * &x);
    let l2 = -(&q.b1 * q.d21.transpose() + &y.x * q.c2.transpose());
    let id = DMatrix::<f64>::identity(n, n);
    let z = linalg::solve(&(&id - &y.x * &x * g2), &id, "I - Y X / gamma^2").map_err(lin)?;
    let zl = &z * &l2;
    let a = &q.a
        + &q.b1 * q.b1.transpose() * &x * g2
        + &q.b2 * &f2
        + &zl * (&q.c2 + &q.d21 * q.b1.transpose() * &x * g2);
    Ok((
        ContinuousSs {
            a,
            b: -zl,
            c: f2,
            d: DMatrix::zeros(1, q.c2.nrows()),
        },
        [rx, y.residual_rel],
    ))
}

/// Closed loop of the plant and a strictly proper filter, with `D11` left out
/// (the strictly proper part): `A = [[A, B2 C_K], [B_K C2, A_K]]`, `B = [B1; B_K D21]`,
/// `C = [C1, D12 C_K]` in the states `(x_p, x_K)`; when the filter has the plant's order,
/// the result is given in the error coordinates `(x_p, e = x_p - x_K)` (the exact
/// similarity `T = T^-1 = [[I, 0], [I, -I]]`). Why: `z` is the tiny difference of two O(1)
/// signals (the weighted displacement and its estimate; the thesis' optimum has
/// `||z||_2^2 ~ 1e-12` of them), so a Gramian in `(x_p, x_K)` loses ~12 digits to
/// cancellation; in `(x_p, e)` the observability Gramian holds only small entries.
pub fn closed_loop(p: &Plant, k: &ContinuousSs) -> ContinuousSs {
    let (n, nk) = (p.a.nrows(), k.n_states());
    if n != nk {
        return closed_loop_plain(p, k);
    }
    let nw = p.b1.ncols();
    // Entries as compensated sums of products (each exact up to one rounding of the
    // result): x' = (A + B2 C_K) x - B2 C_K e + B1 w,
    // e' = (A + B2 C_K - B_K C2 - A_K) x + (A_K - B2 C_K) e + (B1 - B_K D21) w,
    // z = (C1 + D12 C_K) x - D12 C_K e.
    let mut a = DMatrix::zeros(2 * n, 2 * n);
    let mut b = DMatrix::zeros(2 * n, nw);
    let mut c = DMatrix::zeros(1, 2 * n);
    let b2ck = |i: usize, j: usize| (0..p.b2.ncols()).map(move |l| (p.b2[(i, l)], k.c[(l, j)]));
    let bkc2 = |i: usize, j: usize| (0..k.b.ncols()).map(move |l| (-k.b[(i, l)], p.c2[(l, j)]));
    for i in 0..n {
        for j in 0..n {
            a[(i, j)] = dot2(std::iter::once((p.a[(i, j)], 1.0)).chain(b2ck(i, j)));
            a[(i, n + j)] = -dot2(b2ck(i, j));
            a[(n + i, j)] = dot2(
                [(p.a[(i, j)], 1.0), (-k.a[(i, j)], 1.0)]
                    .into_iter()
                    .chain(b2ck(i, j))
                    .chain(bkc2(i, j)),
            );
            a[(n + i, n + j)] =
                dot2(std::iter::once((k.a[(i, j)], 1.0)).chain(b2ck(i, j).map(|(x, y)| (-x, y))));
        }
        for j in 0..nw {
            b[(i, j)] = p.b1[(i, j)];
            b[(n + i, j)] = dot2(
                std::iter::once((p.b1[(i, j)], 1.0))
                    .chain((0..k.b.ncols()).map(|l| (-k.b[(i, l)], p.d21[(l, j)]))),
            );
        }
    }
    for j in 0..n {
        let dck = || (0..p.d12.ncols()).map(|l| (p.d12[(0, l)], k.c[(l, j)]));
        c[(0, j)] = dot2(std::iter::once((p.c1[(0, j)], 1.0)).chain(dck()));
        c[(0, n + j)] = -dot2(dck());
    }
    ContinuousSs {
        a,
        b,
        c,
        d: DMatrix::zeros(1, nw),
    }
}

/// `a b` with every entry a compensated dot product ([`dot2`]).
pub fn matmul2(a: &DMatrix<f64>, b: &DMatrix<f64>) -> DMatrix<f64> {
    DMatrix::from_fn(a.nrows(), b.ncols(), |i, j| {
        dot2((0..a.ncols()).map(|l| (a[(i, l)], b[(l, j)])))
    })
}

/// `Σ a_i b_i` by the compensated dot product (Ogita, Rump, Oishi 2005, Dot2: FMA for the
/// exact product error, TwoSum for the addition error): as accurate as if computed in
/// twice the working precision, then rounded.
pub fn dot2(terms: impl Iterator<Item = (f64, f64)>) -> f64 {
    let (mut s, mut c) = (0.0f64, 0.0f64);
    for (a, b) in terms {
        let p = a * b;
        let ep = a.mul_add(b, -p);
        let t = s + p;
        let z = t - s;
        let es = (s - (t - z)) + (p - z);
        s = t;
        c += es + ep;
    }
    s + c
}

/// [`closed_loop`] in the states `(x_p, x_K)`.
pub fn closed_loop_plain(p: &Plant, k: &ContinuousSs) -> ContinuousSs {
    let (n, nk) = (p.a.nrows(), k.n_states());
    let mut a = DMatrix::zeros(n + nk, n + nk);
    a.view_mut((0, 0), (n, n)).copy_from(&p.a);
    a.view_mut((0, n), (n, nk)).copy_from(&(&p.b2 * &k.c));
    a.view_mut((n, 0), (nk, n)).copy_from(&(&k.b * &p.c2));
    a.view_mut((n, n), (nk, nk)).copy_from(&k.a);
    let mut b = DMatrix::zeros(n + nk, p.b1.ncols());
    b.view_mut((0, 0), (n, p.b1.ncols())).copy_from(&p.b1);
    b.view_mut((n, 0), (nk, p.b1.ncols()))
        .copy_from(&(&k.b * &p.d21));
    let mut c = DMatrix::zeros(1, n + nk);
    c.view_mut((0, 0), (1, n)).copy_from(&p.c1);
    c.view_mut((0, n), (1, nk)).copy_from(&(&p.d12 * &k.c));
    ContinuousSs {
        a,
        b,
        c,
        d: DMatrix::zeros(1, p.b1.ncols()),
    }
}

/// The central H∞-suboptimal filter of the strictly proper part, γ by bisection (in log
/// scale) until `γ_hi / γ_lo <= 1.01`. The upper start is the H∞ norm the H2 filter
/// achieves (feasible by construction, times 1.05); the lower start is found by halving.
pub fn hinf_synthesis(p: &Plant) -> std::result::Result<Synthesis, String> {
    let h2 = h2_synthesis(p)?;
    let (hi0, _) = continuous::hinf_norm(&closed_loop(p, &h2.k)).map_err(lin)?;
    let (q, delta, t) = normalize(p)?;
    let (qb, d) = riccati_balance(&q)?;
    let central = |g: f64| hinf_central(&q, &qb, &d, g);
    let mut hi = hi0 * 1.05;
    let mut best = None;
    for _ in 0..20 {
        match central(hi) {
            Ok(r) => {
                best = Some(r);
                break;
            }
            Err(_) => hi *= 2.0,
        }
    }
    let mut best = best.ok_or("no feasible γ found above the H2 filter's H∞ norm")?;
    let mut lo = hi / 2.0;
    let mut found_lo = false;
    for _ in 0..60 {
        match central(lo) {
            Ok(r) => {
                hi = lo;
                best = r;
                lo /= 2.0;
            }
            Err(_) => {
                found_lo = true;
                break;
            }
        }
    }
    if !found_lo {
        return Err("γ bisection: no infeasible lower bound found".into());
    }
    while hi / lo > 1.0 + GAMMA_REL_TOL {
        let mid = (hi * lo).sqrt();
        match central(mid) {
            Ok(r) => {
                hi = mid;
                best = r;
            }
            Err(_) => lo = mid,
        }
    }
    Ok(Synthesis {
        closed_loop: closed_loop(&qb, &best.0),
        k: denormalize(&best.0, delta, &t),
        h2_claimed: None,
        gamma: Some(hi),
        gamma_lower: Some(lo),
        riccati_residuals: best.1,
    })
}

/// Runs the synthesis a spec asks for, on its plant.
pub fn synthesize(f: &FusionSpec, p: &Plant) -> std::result::Result<Synthesis, String> {
    match f.norm {
        FusionNorm::H2 => h2_synthesis(p),
        FusionNorm::Hinf => hinf_synthesis(p),
    }
}

/// `(slow, fast)` parts of `k` split at `Re s = -w`: block-diagonalized by the spectral
/// projector `(I - sign(A + w I)) / 2` onto the fast invariant subspace.
pub fn split_fast(
    k: &ContinuousSs,
    w: f64,
) -> std::result::Result<(ContinuousSs, ContinuousSs), String> {
    let n = k.n_states();
    let id = DMatrix::<f64>::identity(n, n);
    let mut shift = w;
    let s = loop {
        match continuous::sign(&(&k.a + &id * shift)) {
            Ok((s, _)) => break s,
            Err(_) if shift < 1.1 * w => shift *= 1.01,
            Err(e) => return Err(format!("fast/slow split: {e}")),
        }
    };
    let basis = |p: DMatrix<f64>| -> DMatrix<f64> {
        let svd = p.svd(true, false);
        let u = svd.u.expect("u");
        let cols: Vec<usize> = (0..n).filter(|&j| svd.singular_values[j] > 0.5).collect();
        DMatrix::from_fn(n, cols.len(), |i, j| u[(i, cols[j])])
    };
    let vs = basis((&id + &s) * 0.5);
    let vf = basis((&id - &s) * 0.5);
    let (ns, nf) = (vs.ncols(), vf.ncols());
    if ns + nf != n {
        return Err(format!(
            "fast/slow split: subspace dimensions {ns} + {nf} != {n}"
        ));
    }
    let mut t = DMatrix::zeros(n, n);
    t.view_mut((0, 0), (n, ns)).copy_from(&vs);
    t.view_mut((0, ns), (n, nf)).copy_from(&vf);
    let kt = k.similarity(&t).map_err(lin)?;
    let part = |o: usize, m: usize, d: DMatrix<f64>| ContinuousSs {
        a: kt.a.view((o, o), (m, m)).into_owned(),
        b: kt.b.view((o, 0), (m, kt.n_inputs())).into_owned(),
        c: kt.c.view((0, o), (kt.n_outputs(), m)).into_owned(),
        d,
    };
    Ok((
        part(0, ns, kt.d.clone()),
        part(ns, nf, DMatrix::zeros(kt.n_outputs(), kt.n_inputs())),
    ))
}

/// Static gain `D - C A^-1 B` of a continuous system.
pub fn dc_gain(k: &ContinuousSs) -> std::result::Result<DMatrix<f64>, String> {
    if k.n_states() == 0 {
        return Ok(k.d.clone());
    }
    Ok(&k.d - &k.c * linalg::solve(&k.a, &k.b, "A (pole at s = 0)").map_err(lin)?)
}

/// Continuous balanced realization (square-root method) and Hankel singular values,
/// descending. States whose Hankel value is below `1e-13` of the largest (non-minimal
/// parts) are dropped right away.
pub fn balance_continuous(
    k: &ContinuousSs,
) -> std::result::Result<(ContinuousSs, Vec<f64>), String> {
    let n = k.n_states();
    if n == 0 {
        return Ok((k.clone(), Vec::new()));
    }
    let wc = continuous::lyap(&k.a, &(&k.b * k.b.transpose()))
        .map_err(|e| format!("controllability Gramian: {e}"))?;
    let wo = continuous::lyap(&k.a.transpose(), &(k.c.transpose() * &k.c))
        .map_err(|e| format!("observability Gramian: {e}"))?;
    let factor = |x: &DMatrix<f64>| {
        let e = linalg::symmetrize(x).symmetric_eigen();
        let mut l = e.eigenvectors.clone();
        for j in 0..l.ncols() {
            l.column_mut(j).scale_mut(e.eigenvalues[j].max(0.0).sqrt());
        }
        l
    };
    let (lc, lo) = (factor(&wc), factor(&wo));
    let svd = (lo.transpose() * &lc).svd(true, true);
    let (u, vt) = (svd.u.expect("u"), svd.v_t.expect("v"));
    let mut order: Vec<usize> = (0..n).collect();
    order.sort_by(|&i, &j| svd.singular_values[j].total_cmp(&svd.singular_values[i]));
    let hsv: Vec<f64> = order.iter().map(|&i| svd.singular_values[i]).collect();
    let keep = hsv.iter().take_while(|&&s| s > 1e-13 * hsv[0]).count();
    let mut t = DMatrix::<f64>::zeros(n, keep);
    let mut ti = DMatrix::<f64>::zeros(keep, n);
    for (c, &i) in order.iter().take(keep).enumerate() {
        let s = hsv[c].sqrt();
        t.set_column(c, &((&lc * vt.row(i).transpose()) / s));
        ti.set_row(c, &((u.column(i).transpose() * lo.transpose()) / s));
    }
    Ok((
        ContinuousSs {
            a: &ti * &k.a * &t,
            b: &ti * &k.b,
            c: &k.c * &t,
            d: k.d.clone(),
        },
        hsv,
    ))
}

/// The first `r` states of a (balanced) system.
fn truncate(k: &ContinuousSs, r: usize) -> ContinuousSs {
    ContinuousSs {
        a: k.a.view((0, 0), (r, r)).into_owned(),
        b: k.b.view((0, 0), (r, k.n_inputs())).into_owned(),
        c: k.c.view((0, 0), (k.n_outputs(), r)).into_owned(),
        d: k.d.clone(),
    }
}

/// `t(jw)`.
fn tf_at(t: &ContinuousTf, w: f64) -> Complex<f64> {
    let s = Complex::new(0.0, w);
    let ev = |p: &[f64]| p.iter().fold(Complex::new(0.0, 0.0), |acc, c| acc * s + c);
    ev(&t.num) / ev(&t.den)
}

/// Multiplies the dynamics by `w` (`K(s) = K~(s / w)`).
fn unscale(k: &ContinuousSs, w: f64) -> ContinuousSs {
    ContinuousSs {
        a: &k.a * w,
        b: &k.b * w,
        c: k.c.clone(),
        d: k.d.clone(),
    }
}

/// Log grid from 1e-4 of the slowest pole (at most 1 rad/s... at least 1e-3 rad/s) to `top`.
fn grid(k: &ContinuousSs, top: f64) -> Vec<f64> {
    let slow = linalg::eigenvalues(&k.a)
        .unwrap_or_default()
        .iter()
        .map(|p| p.norm())
        .filter(|v| *v > 0.0)
        .fold(top, f64::min);
    let lo = (slow * 1e-4).max(1e-3).min(top / 10.0).log10();
    let hi = top.log10();
    let n = ((hi - lo) * GRID_PER_DECADE as f64).ceil().max(2.0) as usize;
    (0..=n)
        .map(|i| 10f64.powf(lo + (hi - lo) * i as f64 / n as f64))
        .collect()
}

fn poles_of(k: &ContinuousSs) -> Vec<[f64; 2]> {
    let mut p: Vec<[f64; 2]> = linalg::eigenvalues(&k.a)
        .unwrap_or_default()
        .iter()
        .map(|z| [z.re, z.im])
        .collect();
    p.sort_by(|a, b| a[0].total_cmp(&b[0]).then(a[1].total_cmp(&b[1])));
    p
}

/// Step 1 of [`design`]: the filter split at the modes faster than the sample rate
/// (`Re s < -w_fast`, scaled frequency) into `(slow, fast)`, the slow part with the fast
/// modes residualized (their DC gain in `D`) or truncated, as `mode` says; a note says
/// what was done.
fn fast_modes(
    mode: FastModes,
    full_scaled: &ContinuousSs,
    w_fast: f64,
    omega0: f64,
    notes: &mut Vec<String>,
) -> std::result::Result<(ContinuousSs, ContinuousSs), String> {
    let (slow, fast) = match mode {
        FastModes::Keep => (
            full_scaled.clone(),
            ContinuousSs {
                a: DMatrix::zeros(0, 0),
                b: DMatrix::zeros(0, full_scaled.n_inputs()),
                c: DMatrix::zeros(1, 0),
                d: DMatrix::zeros(1, full_scaled.n_inputs()),
            },
        ),
        _ => split_fast(full_scaled, w_fast)?,
    };
    let slow = if fast.n_states() == 0 {
        slow
    } else {
        match mode {
            FastModes::Residualize => {
                let g = dc_gain(&fast)?;
                notes.push(format!(
                    "{} mode(s) faster than the sample rate (Re s < -2 pi fs = {:.4e} rad/s) residualized: their DC gain moved into D",
                    fast.n_states(),
                    w_fast * omega0
                ));
                ContinuousSs {
                    d: &slow.d + g,
                    ..slow
                }
            }
            _ => {
                notes.push(format!(
                    "{} mode(s) faster than the sample rate (Re s < -2 pi fs = {:.4e} rad/s) truncated",
                    fast.n_states(),
                    w_fast * omega0
                ));
                slow
            }
        }
    };
    if mode == FastModes::Keep {
        notes.push("fast modes kept (fast_modes = \"keep\")".into());
    }
    Ok((slow, fast))
}

/// Step 2 of [`design`]: the order of the balanced truncation (`filter.order`, or the
/// Hankel values above `hankel_tol` of the largest), at most the `avail` minimal slow
/// states.
fn reduced_order(
    spec: &Spec,
    reduction: Reduction,
    hsv: &[f64],
    avail: usize,
    full_scaled: &ContinuousSs,
    fast: &ContinuousSs,
) -> Result<usize> {
    Ok(match reduction {
        Reduction::None => avail,
        Reduction::Order(o) => {
            if o > avail {
                return Err(spec.error(
                    "filter.order",
                    format!(
                        "order {o} exceeds the {avail} state(s) of the filter's minimal slow part ({} state(s) in the full-order filter, {} fast mode(s) handled)",
                        full_scaled.n_states(),
                        fast.n_states()
                    ),
                    Some("lower `order`, or omit it to keep every slow state"),
                ));
            }
            o
        }
        Reduction::HankelTol(t) => hsv
            .iter()
            .take(avail)
            .filter(|s| **s >= t * hsv[0])
            .count()
            .max(1),
    })
}

/// What the reduction cost on a grid up to `nyq` rad/s ([`reduction_cost`]).
struct ReductionCost {
    /// Largest |20 log10 |K_reduced / K_full|| per input (dB).
    dev_db: Vec<f64>,
    /// Largest |K_full - K_reduced| per input.
    abs_err: Vec<f64>,
    /// Largest deviation of the fused response `Σ S_i K_i` (dB) and where (rad/s).
    fused_db: f64,
    fused_at: f64,
    /// Largest error of the truncation alone (slow part against reduced).
    trunc_err: f64,
}

/// Step 3 of [`design`]: the full, slow and reduced filters compared on a grid up to
/// `nyq` rad/s.
fn reduction_cost(
    f: &FusionSpec,
    full: &ContinuousSs,
    slow_u: &ContinuousSs,
    reduced: &ContinuousSs,
    nyq: f64,
) -> ReductionCost {
    let ws = grid(full, nyq);
    let m = full.n_inputs();
    let mut c = ReductionCost {
        dev_db: vec![0.0f64; m],
        abs_err: vec![0.0f64; m],
        fused_db: 0.0,
        fused_at: 0.0,
        trunc_err: 0.0,
    };
    for &w in &ws {
        let g0 = continuous::freq_response(full, w);
        let g1 = continuous::freq_response(reduced, w);
        let gs = continuous::freq_response(slow_u, w);
        for i in 0..m {
            let (a, b) = (g0[(0, i)], g1[(0, i)]);
            c.dev_db[i] = c.dev_db[i].max((20.0 * (b.norm() / a.norm()).log10()).abs());
            c.abs_err[i] = c.abs_err[i].max((a - b).norm());
        }
        let sens: Vec<Complex<f64>> = f.sensors.iter().map(|x| tf_at(&x.model, w)).collect();
        let s0: Complex<f64> = g0.iter().zip(&sens).map(|(k, s)| k * s).sum();
        let s1: Complex<f64> = g1.iter().zip(&sens).map(|(k, s)| k * s).sum();
        let fd = (20.0 * (s1.norm() / s0.norm()).log10()).abs();
        if fd > c.fused_db {
            c.fused_db = fd;
            c.fused_at = w;
        }
        // One output: the largest singular value of the error row is its 2-norm.
        let e = (&gs - &g1).map(|z| z.norm_sqr()).sum().sqrt();
        c.trunc_err = c.trunc_err.max(e);
    }
    c
}

/// Designs the fusion filter of `spec` (which must be `h2_fusion` or `hinf_fusion`):
/// synthesis, the independent closed-loop check, fast-mode handling and balanced
/// reduction. Errors are located at the spec field concerned.
pub fn design(spec: &Spec) -> Result<FusionDesign> {
    let FilterKind::Fusion(f) = &spec.filter.kind else {
        return Err(spec.error("filter.type", "not a fusion filter", None));
    };
    let omega0 = frequency_scale(f);
    let p = plant(f, omega0).map_err(|(field, m)| spec.error(&field, m, None))?;
    let fail = |m: String| {
        spec.error(
            "filter",
            format!("the {} synthesis failed: {m}", spec.filter.kind.type_name()),
            Some("check that every model is stable, the weight biproper, and that each sensor's noise model has a feed-through or the sensors together see x with noise at every frequency"),
        )
    };
    let syn = synthesize(f, &p).map_err(fail)?;
    let cl = &syn.closed_loop;
    let lin_err = |e: LinalgError| fail(e.to_string());
    if continuous::abscissa(&cl.a).map_err(lin_err)? >= 0.0 {
        return Err(fail("the closed loop is not stable".into()));
    }
    let cl_h2 = continuous::h2_norm(cl).map_err(lin_err)? * omega0.sqrt();
    let (cl_hinf, _) = continuous::hinf_norm(cl).map_err(lin_err)?;
    let full_scaled = syn.k.clone();
    if continuous::abscissa(&full_scaled.a).map_err(lin_err)? >= 0.0 {
        return Err(fail(
            "the optimal filter itself is unstable; qforge implements stable filters only".into(),
        ));
    }
    let mut notes = Vec::new();
    // 1. Fast modes.
    let w_fast = 2.0 * std::f64::consts::PI * spec.sample_rate_hz / omega0;
    let (slow, fast) =
        fast_modes(f.fast_modes, &full_scaled, w_fast, omega0, &mut notes).map_err(fail)?;
    let fast_poles: Vec<[f64; 2]> = poles_of(&unscale(&fast, omega0));
    // 2. Balanced reduction of the slow part.
    let (bal, hsv) = balance_continuous(&slow).map_err(fail)?;
    let avail = bal.n_states();
    let r = reduced_order(spec, f.reduction, &hsv, avail, &full_scaled, &fast)?;
    let bound = 2.0 * hsv.iter().skip(r).fold(0.0, |a, v| a + v);
    let reduced_scaled = truncate(&bal, r);
    if r < avail {
        notes.push(format!(
            "balanced truncation from {avail} to {r} states: a-priori error bound 2 Σ dropped σ = {bound:.3e}"
        ));
    }
    if hsv.len() > avail {
        notes.push(format!(
            "{} non-minimal state(s) (Hankel value < 1e-13 of the largest) removed",
            hsv.len() - avail
        ));
    }
    let full = unscale(&full_scaled, omega0);
    let slow_u = unscale(&slow, omega0);
    let reduced = unscale(&reduced_scaled, omega0);
    // 3. What it cost, up to Nyquist.
    let nyq = std::f64::consts::PI * spec.sample_rate_hz;
    let cost = reduction_cost(f, &full, &slow_u, &reduced, nyq);
    notes.push(format!(
        "cost of the reduction up to Nyquist ({:.4e} rad/s): max |Δ| {} dB per input, {:.3e} dB on the fused response Σ S_i K_i (largest at {:.4e} Hz)",
        nyq,
        cost.dev_db.iter().map(|v| format!("{v:.3e}")).collect::<Vec<_>>().join(", "),
        cost.fused_db,
        cost.fused_at / (2.0 * std::f64::consts::PI)
    ));
    let row = |g: DMatrix<f64>| g.row(0).iter().copied().collect::<Vec<f64>>();
    Ok(FusionDesign {
        filter_type: spec.filter.kind.type_name().to_string(),
        omega0,
        plant_states: p.a.nrows(),
        full_poles: poles_of(&full),
        full_dc_gain: row(dc_gain(&full).map_err(fail)?),
        h2_claimed: syn.h2_claimed.map(|v| v * omega0.sqrt()),
        closed_loop_h2: cl_h2,
        closed_loop_hinf: cl_hinf,
        feedthrough: p.d11.norm(),
        gamma: syn.gamma,
        gamma_lower: syn.gamma_lower,
        riccati_residuals: syn.riccati_residuals,
        fast_modes: match f.fast_modes {
            FastModes::Residualize => "residualize",
            FastModes::Truncate => "truncate",
            FastModes::Keep => "keep",
        }
        .into(),
        fast_poles,
        full_hankel_singular_values: balance_continuous(&full_scaled).map_err(fail)?.1,
        hankel_singular_values: hsv,
        states: reduced.n_states(),
        truncation_bound: bound,
        truncation_error: cost.trunc_err,
        max_deviation_db: cost.dev_db,
        fused_max_deviation_db: cost.fused_db,
        max_abs_error: cost.abs_err,
        poles: poles_of(&reduced),
        dc_gain: row(dc_gain(&reduced).map_err(fail)?),
        notes,
        reduced,
        full,
    })
}

/// The text `qforge inspect` shows for a fusion design.
pub fn render_text(f: &FusionDesign) -> String {
    use std::fmt::Write;
    let mut s = String::new();
    let list = |v: &[f64]| {
        v.iter()
            .map(|x| format!("{x:.6e}"))
            .collect::<Vec<_>>()
            .join(", ")
    };
    let poles = |v: &[[f64; 2]]| {
        v.iter()
            .map(|p| format!("{:.6e}{:+.6e}i", p[0], p[1]))
            .collect::<Vec<_>>()
            .join(", ")
    };
    let _ = writeln!(
        s,
        "fusion design ({}), frequency scale ω0 = {:.6e} rad/s, plant {} states",
        f.filter_type, f.omega0, f.plant_states
    );
    let _ = writeln!(
        s,
        "  full-order continuous filter poles (rad/s): {}",
        poles(&f.full_poles)
    );
    let _ = writeln!(s, "  full-order DC gains: {}", list(&f.full_dc_gain));
    if let Some(h) = f.h2_claimed {
        let _ = writeln!(s, "  H2 cost of the strictly proper part: {h:.9e} (Riccati), {:.9e} (closed-loop Gramian)", f.closed_loop_h2);
    } else {
        let _ = writeln!(
            s,
            "  closed-loop H2 norm (strictly proper part): {:.9e}",
            f.closed_loop_h2
        );
    }
    if let (Some(g), Some(lo)) = (f.gamma, f.gamma_lower) {
        let _ = writeln!(
            s,
            "  H∞: γ = {g:.6e} (infeasible at {lo:.6e}); achieved {:.9e}",
            f.closed_loop_hinf
        );
    } else {
        let _ = writeln!(
            s,
            "  closed-loop H∞ norm (strictly proper part): {:.9e}",
            f.closed_loop_hinf
        );
    }
    let _ = writeln!(
        s,
        "  feed-through left out of the cost: ||D11|| = {:.6e}",
        f.feedthrough
    );
    let _ = writeln!(
        s,
        "  Riccati relative residuals: {:.3e}, {:.3e}",
        f.riccati_residuals[0], f.riccati_residuals[1]
    );
    let _ = writeln!(
        s,
        "  fast modes ({}): {}",
        f.fast_modes,
        if f.fast_poles.is_empty() {
            "none".into()
        } else {
            poles(&f.fast_poles)
        }
    );
    let _ = writeln!(
        s,
        "  Hankel singular values, full filter: {}",
        list(&f.full_hankel_singular_values)
    );
    let _ = writeln!(
        s,
        "  Hankel singular values, slow part (order / hankel_tol select from these): {}",
        list(&f.hankel_singular_values)
    );
    let _ = writeln!(
        s,
        "  kept {} state(s); truncation bound 2Σσ_dropped = {:.3e}, measured {:.3e}",
        f.states, f.truncation_bound, f.truncation_error
    );
    let _ = writeln!(
        s,
        "  max deviation up to Nyquist: {} dB per input, {:.3e} dB on Σ S_i K_i",
        list(&f.max_deviation_db),
        f.fused_max_deviation_db
    );
    for n in &f.notes {
        let _ = writeln!(s, "  note: {n}");
    }
    s
}

/// The reduced continuous filter of a fusion spec (what `design::float_reference`
/// discretizes).
pub fn continuous_filter(spec: &Spec) -> Result<ContinuousSs> {
    Ok(design(spec)?.reduced)
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::path::Path;

    fn thesis() -> Spec {
        crate::spec::load(Path::new(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../examples/h2_fusion_thesis.toml"
        )))
        .unwrap_or_else(|e| panic!("{e}"))
    }

    fn static_spec(sigma: [f64; 2], norm: &str) -> Spec {
        let text = format!(
            r#"
version = 1
name = "st"
sample_rate_hz = 500000.0
[[input]]
name = "a"
format = "s16.15"
[[input]]
name = "b"
format = "s16.15"
[[output]]
name = "y"
[filter]
type = "{norm}"
weight = {{ num = [0.01, 6.283185307179586e5], den = [1.0, 6.283185307179586e5] }}
discretization = "tustin"
[[filter.sensor]]
model = {{ num = [1.0], den = [1.0] }}
noise = {{ num = [{}], den = [1.0] }}
[[filter.sensor]]
model = {{ num = [1.0], den = [1.0] }}
noise = {{ num = [{}], den = [1.0] }}
[budget]
output_error_rms = 1e-4
"#,
            sigma[0], sigma[1]
        );
        crate::spec::parse(&text, Path::new("st.toml")).unwrap_or_else(|e| panic!("{e}"))
    }

    #[test]
    fn static_sensors_weight_by_inverse_variance() {
        for sigma in [[1e-3, 3e-3], [0.2, 0.05], [1e-4, 1e-2]] {
            let d = design(&static_spec(sigma, "h2_fusion")).unwrap_or_else(|e| panic!("{e}"));
            let want = sigma[1].powi(2) / sigma[0].powi(2);
            let got = d.full_dc_gain[0] / d.full_dc_gain[1];
            assert!(
                (got / want - 1.0).abs() < 1e-9,
                "{sigma:?}: K1/K2 = {got} vs {want}"
            );
            let rel = (d.h2_claimed.unwrap() / d.closed_loop_h2 - 1.0).abs();
            assert!(rel < 1e-6, "{sigma:?}: claimed vs closed loop: {rel:e}");
        }
    }

    #[test]
    fn thesis_h2_design_matches_the_printed_poles() {
        let d = design(&thesis()).unwrap_or_else(|e| panic!("{e}"));
        eprintln!("{}", serde_json::to_string(&d).unwrap());
        let slow = d
            .full_poles
            .iter()
            .map(|p| p[0])
            .fold(f64::NEG_INFINITY, f64::max);
        assert!((slow / -1.98e3 - 1.0).abs() < 0.05, "slow pole {slow}");
        let fast: Vec<f64> = d.fast_poles.iter().map(|p| p[0]).collect();
        assert_eq!(fast.len(), 2);
        assert!((fast[0] / -6.28e7 - 1.0).abs() < 0.01 && (fast[1] / -1.99e7 - 1.0).abs() < 0.01);
        let (claimed, gram) = (d.h2_claimed.unwrap(), d.closed_loop_h2);
        let rel = (claimed / gram - 1.0).abs();
        // The issue's independent check (docs/FUSION.md): the Riccati-claimed cost against
        // the closed-loop Gramian; 1.7e-6 apart before the filter Riccati data were formed
        // from the accurate `D21^+ C2`, ~1e-11 since.
        assert!(
            rel <= 1e-6,
            "claimed {claimed:e} vs closed loop {gram:e}: {rel:e}"
        );
        // Both against the optimum computed at 60 digits (mpmath: the same models, the
        // filter ARE from the stable eigenvectors of its Hamiltonian, cost sqrt(C1 Y C1^T)
        // since X = 0): 1.4739663181580691798e-3.
        let truth = 1.473_966_318_158_069_2e-3;
        for v in [claimed, gram] {
            assert!((v / truth - 1.0).abs() <= 1e-9, "{v:e} vs {truth:e}");
        }
        assert_eq!(d.states, 1);
        assert!(d.fused_max_deviation_db < 0.01);
        let sum: f64 = d.dc_gain.iter().sum();
        assert!((sum - 0.99).abs() < 0.01, "K1 + K2 at DC = {sum}");
    }
}
