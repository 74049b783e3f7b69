//! The steady-state Kalman estimator of a `kalman` spec: discretization of the plant and
//! its noise, the filtering DARE, and the detectability check.

use crate::error::Result;
use crate::math::linalg::{self, LinalgError};
use crate::math::lti::StateSpace;
use crate::spec::{Complex, Discretization, KalmanSpec, NoiseConvention, Spec, Time};
use nalgebra::DMatrix;

/// A solved steady-state Kalman estimator (schema v1 conventions).
#[derive(Debug, Clone, PartialEq)]
pub struct KalmanSolution {
    /// Discrete plant `A_d`.
    pub plant_a: DMatrix<f64>,
    /// Discrete plant input matrix `B_d`.
    pub plant_b: DMatrix<f64>,
    /// Discrete process-noise input matrix `G_d`.
    pub plant_g: DMatrix<f64>,
    /// Measurement matrix `C`.
    pub plant_c: DMatrix<f64>,
    /// Discrete process-noise covariance `Q_d` (n x n).
    pub q_d: DMatrix<f64>,
    /// Discrete measurement-noise covariance `R_d`.
    pub r_d: DMatrix<f64>,
    /// A-priori error covariance `P` (stabilizing DARE solution).
    pub p_apriori: DMatrix<f64>,
    /// Measurement-update gain `K = P C^T (C P C^T + R_d)^-1` (MATLAB's `M`).
    pub k: DMatrix<f64>,
    /// Predictor gain `A_d K` (what the thesis prints).
    pub predictor_gain: DMatrix<f64>,
    /// Relative DARE residual of `P`.
    pub dare_residual_rel: f64,
}

/// PBH detectability of `(A, C)`: every eigenvalue with `|λ| >= 1` must have
/// `rank [λ I - A; C] = n`. Returns the first undetectable eigenvalue, if any.
pub fn undetectable_mode(
    a: &DMatrix<f64>,
    c: &DMatrix<f64>,
) -> std::result::Result<Option<Complex>, LinalgError> {
    let n = a.nrows();
    let scale = a.norm().max(c.norm()).max(1.0);
    for lam in linalg::eigenvalues(a)? {
        if lam.norm() < 1.0 - 1e-12 {
            continue;
        }
        let m = DMatrix::<Complex>::from_fn(n + c.nrows(), n, |i, j| {
            if i < n {
                let diag = if i == j { lam } else { Complex::new(0.0, 0.0) };
                diag - Complex::new(a[(i, j)], 0.0)
            } else {
                Complex::new(c[(i - n, j)], 0.0)
            }
        });
        let sv = m.svd(false, false).singular_values;
        let smin = sv.iter().copied().fold(f64::INFINITY, f64::min);
        if smin <= 1e-10 * scale {
            return Ok(Some(lam));
        }
    }
    Ok(None)
}

pub(crate) fn kalman_design(spec: &Spec, k: &KalmanSpec) -> Result<(StateSpace, KalmanSolution)> {
    let t = spec.sample_period();
    let n = k.a.nrows();
    let (m, ng, p) = (k.b.ncols(), k.g.ncols(), k.c.nrows());
    let lin = |e: LinalgError| spec.error("filter", format!("Kalman design failed: {e}"), None);
    let (ad, bd, gd) = match (spec.filter.time, spec.filter.discretization) {
        (Time::Discrete, _) => (k.a.clone(), k.b.clone(), k.g.clone()),
        (Time::Continuous, Some(Discretization::Zoh)) => {
            let mut bg = DMatrix::zeros(n, m + ng);
            bg.view_mut((0, 0), (n, m)).copy_from(&k.b);
            bg.view_mut((0, m), (n, ng)).copy_from(&k.g);
            let (ad, bgd) = linalg::zoh(&k.a, &bg, t).map_err(lin)?;
            let bd = bgd.view((0, 0), (n, m)).into_owned();
            let gd = bgd.view((0, m), (n, ng)).into_owned();
            (ad, bd, gd)
        }
        (Time::Continuous, Some(Discretization::Tustin { .. })) => {
            return Err(spec.error(
                "filter.discretization",
                "a Kalman plant cannot be discretized with tustin (it adds a feed-through the estimator has no place for)",
                Some("use `discretization = \"zoh\"`"),
            ))
        }
        (Time::Continuous, None) => {
            return Err(spec.error(
                "filter.discretization",
                "a continuous Kalman plant needs a discretization",
                Some("add `discretization = \"zoh\"`"),
            ))
        }
    };
    let q = k.q.to_matrix(ng);
    let r = k.r.to_matrix(p);
    let (q_d, r_d) = match k.noise {
        NoiseConvention::Discrete => (linalg::symmetrize(&(&gd * &q * gd.transpose())), r),
        NoiseConvention::Continuous => {
            if spec.filter.time != Time::Continuous {
                return Err(spec.error(
                    "filter.noise",
                    "`noise = \"continuous\"` needs a continuous plant",
                    Some("give the continuous plant with `time = \"continuous\"`, or use discrete noise covariances"),
                ));
            }
            let w = linalg::symmetrize(&(&k.g * &q * k.g.transpose()));
            (linalg::van_loan_noise(&k.a, &w, t).map_err(lin)?, r / t)
        }
    };
    if let Some(lam) = undetectable_mode(&ad, &k.c).map_err(lin)? {
        return Err(spec.error(
            "filter.c",
            format!("the plant is not detectable: the mode at z = {:.6}{:+.6}i (|z| >= 1) is not seen by c", lam.re, lam.im),
            Some("a steady-state Kalman filter needs every unstable or marginal mode observed; add a measurement or remove the mode"),
        ));
    }
    let sol = linalg::dare_filter(&ad, &k.c, &q_d, &r_d).map_err(|e| {
        spec.error(
            "filter",
            format!("the Kalman Riccati equation has no stabilizing solution: {e}"),
            Some("check that q and r are positive (semi)definite and the plant is detectable and stabilizable from the noise"),
        )
    })?;
    let gain = linalg::filter_gain(&k.c, &r_d, &sol.p).map_err(lin)?;
    let id = DMatrix::<f64>::identity(n, n);
    let ikc = &id - &gain * &k.c;
    let af = &ikc * &ad;
    let ikcb = &ikc * &bd;
    let mut bf = DMatrix::zeros(n, m + p);
    bf.view_mut((0, 0), (n, m)).copy_from(&ikcb);
    bf.view_mut((0, m), (n, p)).copy_from(&gain);
    let cf = &k.e * &af;
    let ne = k.e.nrows();
    let mut df = DMatrix::zeros(ne, m + p);
    df.view_mut((0, 0), (ne, m)).copy_from(&(&k.e * &ikcb));
    df.view_mut((0, m), (ne, p)).copy_from(&(&k.e * &gain));
    let ss = StateSpace {
        a: af,
        b: bf,
        c: cf,
        d: df,
    };
    let predictor_gain = &ad * &gain;
    let sol = KalmanSolution {
        plant_a: ad,
        plant_b: bd,
        plant_g: gd,
        plant_c: k.c.clone(),
        q_d,
        r_d,
        p_apriori: sol.p,
        k: gain,
        predictor_gain,
        dare_residual_rel: sol.residual_rel,
    };
    Ok((ss, sol))
}
