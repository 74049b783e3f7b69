//! Kalman variants of the thesis (section 3.3): weighted inputs (eq. 3.17) and colored
//! measurement noise (eqs. 3.24-3.26), both on top of the schema-v1 steady-state estimator
//! of [`crate::reference::float_reference`].
//!
//! - Colored noise: each measurement `y_i = c_i x + v_i + w_i` has a colored part
//!   `v_i = N_i n_i`, `N_i` a strictly proper shaping filter (state `xi_i`) driven by unit
//!   white noise `n_i` (same convention as `q`), and a white part `w_i` of covariance `r`.
//!   The state is augmented, `x_a = [x; xi_1; ...]`, `A_a = diag(A, A_v1, ...)`,
//!   `G_a = diag(G, B_v1, ...)`, `q_a = diag(q, 1, ...)`, `C_a = [C, diag(C_v1, ...)]`;
//!   the estimate is `e x` of the plant part only (`E_a = [E, 0]`).
//! - Weighted: one SISO steady-state filter per measurement (row `c_i`, variance `r_ii`,
//!   and its noise model if given), each estimating `e x`; the estimates are combined by
//!   inverse-variance weighting, `x_hat = sum_i w_i x_hat_i`,
//!   `w_i = (1/s_i^2) / sum_j (1/s_j^2)`, where `s_i^2 = trace(E P_i^+ E^T)` is the
//!   a-posteriori variance of filter i's estimate (`P^+ = (I - K c) P`). For two sensors
//!   this is eq. 3.17, `s = x_1 + s_1^2/(s_1^2 + s_2^2) (x_2 - x_1)`. The filter is one
//!   state space with all the filters' states.

use crate::error::Result;
use crate::math::c2d::tf_to_ss;
use crate::math::lti::StateSpace;
use crate::reference::kalman::{kalman_design, KalmanSolution};
use crate::spec::{Covariance, KalmanExtSpec, KalmanSpec, NoiseModelSpec, Spec};
use nalgebra::DMatrix;

/// A designed weighted-input Kalman filter.
#[derive(Debug, Clone)]
pub struct WeightedDesign {
    /// The combined filter: inputs `[u; y_1; ...; y_p]`, outputs `e x_hat`.
    pub ss: StateSpace,
    /// Weight of each sensor's estimate (sum 1).
    pub weights: Vec<f64>,
    /// A-posteriori estimate variance `trace(E P_i^+ E^T)` of each filter.
    pub variances: Vec<f64>,
    /// Each sensor's SISO filter design.
    pub filters: Vec<KalmanSolution>,
}

fn blockdiag(blocks: &[&DMatrix<f64>]) -> DMatrix<f64> {
    let (r, c) = blocks
        .iter()
        .fold((0, 0), |(r, c), b| (r + b.nrows(), c + b.ncols()));
    let mut m = DMatrix::zeros(r, c);
    let (mut i, mut j) = (0, 0);
    for b in blocks {
        m.view_mut((i, j), b.shape()).copy_from(b);
        i += b.nrows();
        j += b.ncols();
    }
    m
}

/// The plant augmented with one colored-noise model per measurement (see the module doc).
pub fn augment(
    k: &KalmanSpec,
    models: &[NoiseModelSpec],
) -> std::result::Result<KalmanSpec, String> {
    let p = k.c.nrows();
    if models.len() != p {
        return Err(format!(
            "{} noise models for {p} measurements",
            models.len()
        ));
    }
    let mut av = Vec::new();
    let mut bv = Vec::new();
    let mut cv = Vec::new();
    for (i, m) in models.iter().enumerate() {
        let s =
            tf_to_ss(&m.shape.num, &m.shape.den).map_err(|e| format!("noise model {i}: {e}"))?;
        if s.d[(0, 0)] != 0.0 {
            return Err(format!("noise model {i} is not strictly proper"));
        }
        av.push(s.a);
        bv.push(s.b);
        cv.push(s.c);
    }
    let q = k.q.to_matrix(k.g.ncols());
    let eye = DMatrix::identity(p, p);
    let mut a_blocks = vec![&k.a];
    a_blocks.extend(av.iter());
    let mut g_blocks = vec![&k.g];
    g_blocks.extend(bv.iter());
    let a = blockdiag(&a_blocks);
    let g = blockdiag(&g_blocks);
    let na = a.nrows();
    let n = k.a.nrows();
    let mut b = DMatrix::zeros(na, k.b.ncols());
    b.view_mut((0, 0), k.b.shape()).copy_from(&k.b);
    let mut c = DMatrix::zeros(p, na);
    c.view_mut((0, 0), k.c.shape()).copy_from(&k.c);
    let mut at = n;
    for (i, ci) in cv.iter().enumerate() {
        c.view_mut((i, at), (1, ci.ncols())).copy_from(ci);
        at += ci.ncols();
    }
    let mut e = DMatrix::zeros(k.e.nrows(), na);
    e.view_mut((0, 0), k.e.shape()).copy_from(&k.e);
    Ok(KalmanSpec {
        a,
        b,
        c,
        g,
        q: Covariance::Matrix(blockdiag(&[&q, &eye])),
        r: k.r.clone(),
        e,
        noise: k.noise,
    })
}

/// The weighted-input filter (eq. 3.17 and its n-sensor form).
pub fn design_weighted(spec: &Spec, ext: &KalmanExtSpec) -> Result<WeightedDesign> {
    let k = &ext.base;
    let (m, p, ne) = (k.b.ncols(), k.c.nrows(), k.e.nrows());
    let r = k.r.to_matrix(p);
    let mut parts = Vec::new();
    for i in 0..p {
        let mut sub = KalmanSpec {
            c: k.c.rows(i, 1).into_owned(),
            r: Covariance::Scalar(r[(i, i)]),
            ..k.clone()
        };
        if !ext.noise_models.is_empty() {
            sub = augment(&sub, &ext.noise_models[i..=i])
                .map_err(|e| spec.error(&format!("filter.noise_model[{i}]"), e, None))?;
        }
        let (ss, sol) = kalman_design(spec, &sub)?;
        let na = sub.a.nrows();
        let post = (DMatrix::identity(na, na) - &sol.k * &sub.c) * &sol.p_apriori;
        let var = (&sub.e * post * sub.e.transpose()).trace();
        if !(var > 0.0 && var.is_finite()) {
            return Err(spec.error(
                "filter.r",
                format!("the estimate of sensor {i} has variance {var:e}; inverse-variance weighting needs a positive variance"),
                None,
            ));
        }
        parts.push((ss, sol, var));
    }
    let inv_sum: f64 = parts.iter().map(|(_, _, v)| 1.0 / v).sum();
    let weights: Vec<f64> = parts.iter().map(|(_, _, v)| (1.0 / v) / inv_sum).collect();
    let n: usize = parts.iter().map(|(s, _, _)| s.n_states()).sum();
    let mut a = DMatrix::zeros(n, n);
    let mut b = DMatrix::zeros(n, m + p);
    let mut c = DMatrix::zeros(ne, n);
    let mut d = DMatrix::zeros(ne, m + p);
    let mut at = 0;
    for (i, ((s, _, _), w)) in parts.iter().zip(&weights).enumerate() {
        let ni = s.n_states();
        a.view_mut((at, at), (ni, ni)).copy_from(&s.a);
        b.view_mut((at, 0), (ni, m)).copy_from(&s.b.columns(0, m));
        b.view_mut((at, m + i), (ni, 1)).copy_from(&s.b.column(m));
        c.view_mut((0, at), (ne, ni)).copy_from(&(&s.c * *w));
        let du = d.columns(0, m) + s.d.columns(0, m) * *w;
        d.view_mut((0, 0), (ne, m)).copy_from(&du);
        d.view_mut((0, m + i), (ne, 1))
            .copy_from(&(s.d.column(m) * *w));
        at += ni;
    }
    Ok(WeightedDesign {
        ss: StateSpace { a, b, c, d },
        weights,
        variances: parts.iter().map(|(_, _, v)| *v).collect(),
        filters: parts.into_iter().map(|(_, s, _)| s).collect(),
    })
}

/// The float filter of a Kalman variant; the solution is the (augmented) MISO design, or
/// `None` for the weighted variant (see [`design_weighted`] for its parts).
pub fn design(spec: &Spec, ext: &KalmanExtSpec) -> Result<(StateSpace, Option<KalmanSolution>)> {
    if ext.weighted {
        return Ok((design_weighted(spec, ext)?.ss, None));
    }
    let aug = augment(&ext.base, &ext.noise_models)
        .map_err(|e| spec.error("filter.noise_model", e, None))?;
    let (ss, sol) = kalman_design(spec, &aug)?;
    Ok((ss, Some(sol)))
}
