//! The float reference design: every spec as a discrete state-space `(A, B, C, D)`.
//!
//! [`float_reference`] turns a validated [`Spec`] into the discrete float filter that every
//! fixed-point design is measured against: continuous descriptions are discretized (exact
//! ZOH by the matrix exponential, or Tustin with optional prewarp, as scipy's
//! `cont2discrete` / MATLAB's `c2d`), rational descriptions are realized in controllable
//! canonical form, and Kalman specs are solved (DARE) and converted to the schema's
//! estimator form.

use crate::error::Result;
use crate::linalg::{self, LinalgError};
use crate::lti::StateSpace;
use crate::spec::{Complex, Discretization, FilterKind, KalmanSpec, NoiseConvention, Spec, Time};
use nalgebra::DMatrix;

/// The float reference of a spec.
#[derive(Debug, Clone, PartialEq)]
pub struct FloatReference {
    /// The discrete filter, inputs and outputs in the spec's port order.
    pub ss: StateSpace,
    /// The Kalman design behind `ss`, for `type = "kalman"`.
    pub kalman: Option<KalmanSolution>,
}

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

/// Builds the discrete float filter of `spec` and checks that it is stable.
///
/// Errors name the offending field: a Riccati equation without a stabilizing solution or an
/// undetectable plant (`filter`), a prewarp frequency at or above Nyquist
/// (`filter.prewarp_hz`), an improper transfer function (`filter.num`), an unstable
/// result (`filter`).
pub fn float_reference(spec: &Spec) -> Result<FloatReference> {
    let (ss, kalman) = match &spec.filter.kind {
        FilterKind::StateSpace { a, b, c, d } => {
            let ss = StateSpace::new(a.clone(), b.clone(), c.clone(), d.clone()).map_err(|e| {
                spec.error(
                    "filter",
                    format!("state-space matrices do not fit: {e}"),
                    None,
                )
            })?;
            (discretize_spec(spec, ss)?, None)
        }
        FilterKind::TransferFunction { num, den } => {
            let ss = tf_to_ss(num, den).map_err(|m| spec.error("filter.num", m, None))?;
            (discretize_spec(spec, ss)?, None)
        }
        FilterKind::Zpk { zeros, poles, gain } => {
            let (num, den) =
                zpk_to_tf(zeros, poles, *gain).map_err(|m| spec.error("filter.zeros", m, None))?;
            let ss = tf_to_ss(&num, &den).map_err(|m| spec.error("filter.zeros", m, None))?;
            (discretize_spec(spec, ss)?, None)
        }
        FilterKind::Sos { sections } => {
            require_discrete(spec, "sos")?;
            (
                sos_to_ss(sections).map_err(|m| spec.error("filter.sections", m, None))?,
                None,
            )
        }
        FilterKind::Fir { taps } => {
            require_discrete(spec, "fir")?;
            (fir_to_ss(taps), None)
        }
        FilterKind::Kalman(k) => {
            let (ss, sol) = kalman_design(spec, k)?;
            (ss, Some(sol))
        }
        FilterKind::Complementary(c) => (crate::complementary::design(spec, c)?, None),
        FilterKind::KalmanExt(k) => crate::kalman_variants::design(spec, k)?,
        FilterKind::Inverse(inv) => (crate::inverse::design(spec, inv)?, None),
        FilterKind::Fusion(_) => (
            discretize_spec(spec, crate::fusion::continuous_filter(spec)?)?,
            None,
        ),
    };
    let radius = ss.max_pole_radius().map_err(|e| {
        spec.error(
            "filter",
            format!("the poles of the discrete filter cannot be computed: {e}"),
            None,
        )
    })?;
    if radius.is_nan() || radius >= 1.0 {
        return Err(spec.error(
            "filter",
            format!("the discrete filter is unstable: pole radius {radius:.6} (must be < 1)"),
            Some("qforge implements stable filters only; check the filter coefficients, the sample rate and the discretization"),
        ));
    }
    Ok(FloatReference { ss, kalman })
}

fn require_discrete(spec: &Spec, what: &str) -> Result<()> {
    if spec.filter.time == Time::Continuous {
        return Err(spec.error(
            "filter.time",
            format!("a `{what}` filter is discrete only"),
            Some("remove `time`"),
        ));
    }
    Ok(())
}

pub(crate) fn discretize_spec(spec: &Spec, ss: StateSpace) -> Result<StateSpace> {
    match (spec.filter.time, spec.filter.discretization) {
        (Time::Discrete, _) => Ok(ss),
        (Time::Continuous, None) => Err(spec.error(
            "filter.discretization",
            "a continuous filter needs a discretization",
            Some("add `discretization = \"tustin\"` or `\"zoh\"`"),
        )),
        (Time::Continuous, Some(Discretization::Zoh)) => c2d_zoh(&ss, spec.sample_period())
            .map_err(|e| {
                spec.error(
                    "filter.discretization",
                    format!("ZOH discretization failed: {e}"),
                    None,
                )
            }),
        (Time::Continuous, Some(Discretization::Tustin { prewarp_hz })) => {
            let t = spec.sample_period();
            let t_eff = match prewarp_hz {
                None => t,
                Some(f) => prewarp_period(f, t).map_err(|m| {
                    spec.error(
                        "filter.prewarp_hz",
                        m,
                        Some("the prewarp frequency must lie in (0, sample_rate_hz / 2)"),
                    )
                })?,
            };
            c2d_tustin(&ss, t_eff).map_err(|e| {
                spec.error(
                    "filter.discretization",
                    format!("Tustin discretization failed: {e}"),
                    None,
                )
            })
        }
    }
}

/// The Tustin step that prewarps at `f_hz`: `T' = 2/w tan(w T/2)`, `w = 2 pi f`
/// (MATLAB `c2d(..., 'tustin', 'PrewarpFrequency', w)`).
pub fn prewarp_period(f_hz: f64, t: f64) -> std::result::Result<f64, String> {
    let w = 2.0 * std::f64::consts::PI * f_hz;
    if !(f_hz > 0.0 && w * t / 2.0 < std::f64::consts::FRAC_PI_2) {
        return Err(format!(
            "prewarp frequency {f_hz} Hz is not in (0, Nyquist = {} Hz)",
            0.5 / t
        ));
    }
    Ok(2.0 / w * (w * t / 2.0).tan())
}

/// Exact zero-order-hold discretization over `t` seconds (`C`, `D` unchanged).
pub fn c2d_zoh(ss: &StateSpace, t: f64) -> std::result::Result<StateSpace, LinalgError> {
    let (a, b) = linalg::zoh(&ss.a, &ss.b, t)?;
    Ok(StateSpace {
        a,
        b,
        c: ss.c.clone(),
        d: ss.d.clone(),
    })
}

/// Bilinear (Tustin) discretization with step `t`, scipy `cont2discrete(..., 'bilinear')`
/// (alpha = 1/2): with `M = I - A t/2`, `A_d = M^-1 (I + A t/2)`, `B_d = M^-1 B t`,
/// `C_d = C M^-1`, `D_d = D + C B_d / 2`. For prewarping pass [`prewarp_period`] as `t`.
pub fn c2d_tustin(ss: &StateSpace, t: f64) -> std::result::Result<StateSpace, LinalgError> {
    let n = ss.n_states();
    let id = DMatrix::<f64>::identity(n, n);
    let ima = &id - &ss.a * (t / 2.0);
    let a = linalg::solve(
        &ima,
        &(&id + &ss.a * (t / 2.0)),
        "I - A T/2 (pole at s = 2/T)",
    )?;
    let b = linalg::solve(&ima, &(&ss.b * t), "I - A T/2 (pole at s = 2/T)")?;
    let c = linalg::solve(
        &ima.transpose(),
        &ss.c.transpose(),
        "I - A T/2 (pole at s = 2/T)",
    )?
    .transpose();
    let d = &ss.d + &ss.c * &b * 0.5;
    Ok(StateSpace { a, b, c, d })
}

/// A SISO rational function `num/den` (descending powers, of s or z) in controllable
/// canonical form (as scipy `tf2ss`): `den` normalized to `den[0] = 1`, `num` left-padded
/// with zeros to the length of `den` (leading zeros beyond that are dropped).
pub fn tf_to_ss(num: &[f64], den: &[f64]) -> std::result::Result<StateSpace, String> {
    let den: Vec<f64> = den.iter().copied().skip_while(|v| *v == 0.0).collect();
    let mut num: Vec<f64> = num.iter().copied().skip_while(|v| *v == 0.0).collect();
    if den.is_empty() {
        return Err("the denominator is zero".into());
    }
    if num.len() > den.len() {
        return Err(format!(
            "improper transfer function: numerator degree {} > denominator degree {}",
            num.len() - 1,
            den.len() - 1
        ));
    }
    if num.is_empty() {
        num.push(0.0);
    }
    let n = den.len() - 1;
    let d0 = den[0];
    let a_coef: Vec<f64> = den.iter().map(|v| v / d0).collect();
    let mut b_coef = vec![0.0; n + 1 - num.len()];
    b_coef.extend(num.iter().map(|v| v / d0));
    let mut a = DMatrix::zeros(n, n);
    for j in 0..n {
        a[(0, j)] = -a_coef[j + 1];
    }
    for i in 1..n {
        a[(i, i - 1)] = 1.0;
    }
    let mut b = DMatrix::zeros(n, 1);
    if n > 0 {
        b[(0, 0)] = 1.0;
    }
    let c = DMatrix::from_fn(1, n, |_, j| b_coef[j + 1] - b_coef[0] * a_coef[j + 1]);
    let d = DMatrix::from_element(1, 1, b_coef[0]);
    Ok(StateSpace { a, b, c, d })
}

/// Monic polynomial with the given roots, descending powers; an error if the roots are not
/// closed under conjugation (imaginary parts of the coefficients not negligible).
pub fn poly_from_roots(roots: &[Complex]) -> std::result::Result<Vec<f64>, String> {
    let mut p = vec![Complex::new(1.0, 0.0)];
    for r in roots {
        let mut q = p.clone();
        q.push(Complex::new(0.0, 0.0));
        for i in 0..p.len() {
            q[i + 1] -= r * p[i];
        }
        p = q;
    }
    let scale: f64 = p.iter().map(|z| z.norm()).fold(1.0, f64::max);
    if p.iter().any(|z| z.im.abs() > 1e-10 * scale) {
        return Err("complex roots must come with their conjugates".into());
    }
    Ok(p.iter().map(|z| z.re).collect())
}

/// `gain * prod(x - z_i) / prod(x - p_i)` as `(num, den)`, descending powers.
pub fn zpk_to_tf(
    zeros: &[Complex],
    poles: &[Complex],
    gain: f64,
) -> std::result::Result<(Vec<f64>, Vec<f64>), String> {
    if zeros.len() > poles.len() {
        return Err(format!(
            "{} zeros but only {} poles: improper",
            zeros.len(),
            poles.len()
        ));
    }
    let num = poly_from_roots(zeros)?
        .into_iter()
        .map(|v| v * gain)
        .collect();
    let den = poly_from_roots(poles)?;
    Ok((num, den))
}

/// Series connection `second ∘ first` (the output of `first` feeds `second`):
/// `A = [[A1, 0], [B2 C1, A2]]`, `B = [B1; B2 D1]`, `C = [D2 C1, C2]`, `D = D2 D1`.
pub fn series(first: &StateSpace, second: &StateSpace) -> StateSpace {
    let (n1, n2) = (first.n_states(), second.n_states());
    let mut a = DMatrix::zeros(n1 + n2, n1 + n2);
    a.view_mut((0, 0), (n1, n1)).copy_from(&first.a);
    a.view_mut((n1, 0), (n2, n1))
        .copy_from(&(&second.b * &first.c));
    a.view_mut((n1, n1), (n2, n2)).copy_from(&second.a);
    let mut b = DMatrix::zeros(n1 + n2, first.n_inputs());
    b.view_mut((0, 0), (n1, first.n_inputs()))
        .copy_from(&first.b);
    b.view_mut((n1, 0), (n2, first.n_inputs()))
        .copy_from(&(&second.b * &first.d));
    let mut c = DMatrix::zeros(second.n_outputs(), n1 + n2);
    c.view_mut((0, 0), (second.n_outputs(), n1))
        .copy_from(&(&second.d * &first.c));
    c.view_mut((0, n1), (second.n_outputs(), n2))
        .copy_from(&second.c);
    StateSpace {
        a,
        b,
        c,
        d: &second.d * &first.d,
    }
}

/// A cascade of second-order sections `[b0, b1, b2, a0, a1, a2]` (scipy `sosfilt` layout),
/// two states per section, sections in series in the given order (no sections: `D = 1`).
pub fn sos_to_ss(sections: &[[f64; 6]]) -> std::result::Result<StateSpace, String> {
    let mut acc: Option<StateSpace> = None;
    for (i, s) in sections.iter().enumerate() {
        if s[3] == 0.0 {
            return Err(format!("section {i}: a0 = 0"));
        }
        // Keep exactly two states (z^2 in both numerator and denominator).
        let den = [s[3], s[4], s[5]];
        let num = [s[0], s[1], s[2]];
        let sec = tf_to_ss_fixed_order(&num, &den);
        acc = Some(match acc {
            None => sec,
            Some(prev) => series(&prev, &sec),
        });
    }
    Ok(acc.unwrap_or_else(|| {
        StateSpace::new(
            DMatrix::zeros(0, 0),
            DMatrix::zeros(0, 1),
            DMatrix::zeros(1, 0),
            DMatrix::identity(1, 1),
        )
        .expect("shapes fit")
    }))
}

/// Controllable canonical form of `num/den` with equal lengths, no leading-zero stripping
/// (so a section keeps its nominal order).
fn tf_to_ss_fixed_order(num: &[f64], den: &[f64]) -> StateSpace {
    let n = den.len() - 1;
    let d0 = den[0];
    let a_coef: Vec<f64> = den.iter().map(|v| v / d0).collect();
    let b_coef: Vec<f64> = num.iter().map(|v| v / d0).collect();
    let mut a = DMatrix::zeros(n, n);
    for j in 0..n {
        a[(0, j)] = -a_coef[j + 1];
    }
    for i in 1..n {
        a[(i, i - 1)] = 1.0;
    }
    let mut b = DMatrix::zeros(n, 1);
    b[(0, 0)] = 1.0;
    let c = DMatrix::from_fn(1, n, |_, j| b_coef[j + 1] - b_coef[0] * a_coef[j + 1]);
    StateSpace {
        a,
        b,
        c,
        d: DMatrix::from_element(1, 1, b_coef[0]),
    }
}

/// An FIR filter as a delay line: `taps.len() - 1` states `x_i[k] = u[k - i]`, `D = h[0]`,
/// `C = [h[1], ..., h[N-1]]`.
pub fn fir_to_ss(taps: &[f64]) -> StateSpace {
    let n = taps.len().saturating_sub(1);
    let mut a = DMatrix::zeros(n, n);
    for i in 1..n {
        a[(i, i - 1)] = 1.0;
    }
    let mut b = DMatrix::zeros(n, 1);
    if n > 0 {
        b[(0, 0)] = 1.0;
    }
    let c = DMatrix::from_fn(1, n, |_, j| taps[j + 1]);
    let d = DMatrix::from_element(1, 1, taps.first().copied().unwrap_or(0.0));
    StateSpace { a, b, c, d }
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::spec::{
        Budget, Covariance, Filter, OutputSpec, OverflowPolicy, PortSpec, SourceInfo, Target,
    };
    use qforge_model::Format;

    fn spec_with(filter: Filter, rate: f64, n_in: usize, n_out: usize) -> Spec {
        Spec {
            version: 1,
            name: "t".into(),
            description: String::new(),
            sample_rate_hz: rate,
            inputs: (0..n_in)
                .map(|i| PortSpec {
                    name: format!("u{i}"),
                    format: Format::s(16, 15),
                })
                .collect(),
            outputs: (0..n_out)
                .map(|i| OutputSpec {
                    name: format!("y{i}"),
                    format: None,
                })
                .collect(),
            filter,
            budget: Budget {
                output_error_rms: 1e-5,
                output_error_max: None,
                pole_radius_max: None,
                overflow: OverflowPolicy::Never,
                response: Vec::new(),
                keep_unit_circle_zeros: false,
            },
            target: Target::default(),
            source: SourceInfo::default(),
        }
    }

    fn discrete(kind: FilterKind) -> Spec {
        spec_with(
            Filter {
                time: Time::Discrete,
                discretization: None,
                kind,
            },
            1000.0,
            1,
            1,
        )
    }

    fn impulse(ss: &StateSpace, len: usize) -> Vec<f64> {
        ss.impulse_response(len).iter().map(|h| h[(0, 0)]).collect()
    }

    fn assert_close(a: &[f64], b: &[f64], tol: f64) {
        let peak = b.iter().fold(0.0f64, |m, v| m.max(v.abs()));
        for (k, (x, y)) in a.iter().zip(b).enumerate() {
            assert!((x - y).abs() <= tol * peak, "sample {k}: {x} vs {y}");
        }
    }

    #[test]
    fn biquad_sos_tf_zpk_agree() {
        // Two biquads, the second with a0 != 1 in tf form (normalized by tf_to_ss).
        let s1 = [0.2, 0.3, 0.1, 1.0, -0.5, 0.25];
        let s2 = [1.0, -0.4, 0.0, 1.0, 0.1, 0.6];
        let sos = float_reference(&discrete(FilterKind::Sos {
            sections: vec![s1, s2],
        }))
        .unwrap()
        .ss;
        assert_eq!(sos.n_states(), 4);
        // Product polynomial by hand.
        let conv = |p: &[f64], q: &[f64]| {
            let mut r = vec![0.0; p.len() + q.len() - 1];
            for (i, a) in p.iter().enumerate() {
                for (j, b) in q.iter().enumerate() {
                    r[i + j] += a * b;
                }
            }
            r
        };
        let num = conv(&s1[..3], &s2[..3]);
        let den: Vec<f64> = conv(&s1[3..], &s2[3..]).iter().map(|v| v * 2.0).collect();
        let num2: Vec<f64> = num.iter().map(|v| v * 2.0).collect();
        let tf = float_reference(&discrete(FilterKind::TransferFunction { num: num2, den }))
            .unwrap()
            .ss;
        assert_close(&impulse(&sos, 200), &impulse(&tf, 200), 1e-13);
        // zpk: roots of the sections.
        let roots = |a1: f64, a2: f64| {
            let disc = a1 * a1 - 4.0 * a2;
            if disc < 0.0 {
                vec![
                    Complex::new(-a1 / 2.0, (-disc).sqrt() / 2.0),
                    Complex::new(-a1 / 2.0, -(-disc).sqrt() / 2.0),
                ]
            } else {
                vec![
                    Complex::new((-a1 + disc.sqrt()) / 2.0, 0.0),
                    Complex::new((-a1 - disc.sqrt()) / 2.0, 0.0),
                ]
            }
        };
        let mut zeros = roots(s1[1] / s1[0], s1[2] / s1[0]);
        zeros.extend(roots(s2[1], s2[2]));
        let mut poles = roots(s1[4], s1[5]);
        poles.extend(roots(s2[4], s2[5]));
        let zpk = float_reference(&discrete(FilterKind::Zpk {
            zeros,
            poles,
            gain: s1[0] * s2[0],
        }))
        .unwrap()
        .ss;
        assert_close(&impulse(&zpk, 200), &impulse(&tf, 200), 1e-12);
        // A zpk with an unpaired complex root is rejected.
        let bad = FilterKind::Zpk {
            zeros: vec![],
            poles: vec![Complex::new(0.1, 0.2)],
            gain: 1.0,
        };
        assert!(float_reference(&discrete(bad)).is_err());
    }

    #[test]
    fn fir_delay_line_and_short_discrete_numerator() {
        let taps = vec![0.5, -0.25, 0.125, 1.0, 0.0, 2.0];
        let ss = float_reference(&discrete(FilterKind::Fir { taps: taps.clone() }))
            .unwrap()
            .ss;
        assert_eq!(ss.n_states(), 5);
        let mut want = taps.clone();
        want.extend([0.0; 4]);
        assert_eq!(impulse(&ss, 10), want);
        // num = [1] over den = [1, -0.5]: 1/(z - 0.5), one sample of delay.
        let tf = FilterKind::TransferFunction {
            num: vec![1.0],
            den: vec![1.0, -0.5],
        };
        let ss = float_reference(&discrete(tf)).unwrap().ss;
        assert_eq!(impulse(&ss, 4), vec![0.0, 1.0, 0.5, 0.25]);
        let improper = FilterKind::TransferFunction {
            num: vec![1.0, 2.0],
            den: vec![1.0],
        };
        assert!(float_reference(&discrete(improper)).is_err());
    }

    #[test]
    fn unstable_result_is_a_located_error() {
        let tf = FilterKind::TransferFunction {
            num: vec![1.0],
            den: vec![1.0, -1.0023],
        };
        let err = float_reference(&discrete(tf)).unwrap_err();
        let d = err.diagnostic().unwrap();
        assert_eq!(d.field, "filter");
        assert!(d.message.contains("pole radius 1.002300"), "{}", d.message);
    }

    #[test]
    fn kalman_undetectable_plant_is_rejected() {
        let a = DMatrix::from_row_slice(2, 2, &[1.01, 0.0, 0.0, 0.5]);
        let kal = KalmanSpec {
            a,
            b: DMatrix::from_row_slice(2, 1, &[1.0, 1.0]),
            c: DMatrix::from_row_slice(1, 2, &[0.0, 1.0]),
            g: DMatrix::identity(2, 2),
            q: Covariance::Scalar(0.1),
            r: Covariance::Scalar(0.1),
            e: DMatrix::from_row_slice(1, 2, &[1.0, 1.0]),
            noise: NoiseConvention::Discrete,
        };
        let spec = spec_with(
            Filter {
                time: Time::Discrete,
                discretization: None,
                kind: FilterKind::Kalman(kal),
            },
            1e3,
            2,
            1,
        );
        let err = float_reference(&spec).unwrap_err();
        let d = err.diagnostic().unwrap();
        assert_eq!(d.field, "filter.c");
        assert!(d.message.contains("not detectable"), "{}", d.message);
    }

    #[test]
    fn kalman_scalar_matches_closed_form() {
        let (a, c, q, r) = (0.95f64, 2.0f64, 0.01f64, 0.5f64);
        let kal = KalmanSpec {
            a: DMatrix::from_element(1, 1, a),
            b: DMatrix::from_element(1, 1, 1.0),
            c: DMatrix::from_element(1, 1, c),
            g: DMatrix::from_element(1, 1, 1.0),
            q: Covariance::Scalar(q),
            r: Covariance::Scalar(r),
            e: DMatrix::from_element(1, 1, 1.0),
            noise: NoiseConvention::Discrete,
        };
        let spec = spec_with(
            Filter {
                time: Time::Discrete,
                discretization: None,
                kind: FilterKind::Kalman(kal),
            },
            1e3,
            2,
            1,
        );
        let fr = float_reference(&spec).unwrap();
        let bq = r - a * a * r - q * c * c;
        let p = (-bq + (bq * bq + 4.0 * c * c * q * r).sqrt()) / (2.0 * c * c);
        let k = p * c / (c * c * p + r);
        let sol = fr.kalman.unwrap();
        assert!((sol.p_apriori[(0, 0)] - p).abs() < 1e-14 * p);
        assert!((sol.k[(0, 0)] - k).abs() < 1e-14 * k);
        assert!((fr.ss.a[(0, 0)] - (1.0 - k * c) * a).abs() < 1e-15);
        assert!((fr.ss.b[(0, 1)] - k).abs() < 1e-15);
        assert!((fr.ss.d[(0, 0)] - (1.0 - k * c)).abs() < 1e-15);
    }

    #[test]
    fn tustin_prewarp_maps_the_prewarp_frequency_exactly() {
        // H(s) = w/(s + w) prewarped at w: |H_d(e^{j w T})| = |H(j w)| = 1/sqrt(2).
        let fs = 1e4;
        let f = 1500.0;
        let w = 2.0 * std::f64::consts::PI * f;
        let tf = FilterKind::TransferFunction {
            num: vec![w],
            den: vec![1.0, w],
        };
        let spec = spec_with(
            Filter {
                time: Time::Continuous,
                discretization: Some(Discretization::Tustin {
                    prewarp_hz: Some(f),
                }),
                kind: tf,
            },
            fs,
            1,
            1,
        );
        let ss = float_reference(&spec).unwrap().ss;
        let z = Complex::new(0.0, w / fs).exp();
        let h = Complex::new(ss.d[(0, 0)], 0.0) + ss.c[(0, 0)] * ss.b[(0, 0)] / (z - ss.a[(0, 0)]);
        assert!((h.norm() - 0.5f64.sqrt()).abs() < 1e-14, "{}", h.norm());
        // At or above Nyquist: an error on the field.
        let tf = FilterKind::TransferFunction {
            num: vec![w],
            den: vec![1.0, w],
        };
        let spec = spec_with(
            Filter {
                time: Time::Continuous,
                discretization: Some(Discretization::Tustin {
                    prewarp_hz: Some(fs / 2.0),
                }),
                kind: tf,
            },
            fs,
            1,
            1,
        );
        assert_eq!(
            float_reference(&spec)
                .unwrap_err()
                .diagnostic()
                .unwrap()
                .field,
            "filter.prewarp_hz"
        );
    }
}
