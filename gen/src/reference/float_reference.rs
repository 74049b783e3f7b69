//! The float reference design: every spec as a discrete state-space `(A, B, C, D)` in a
//! well-conditioned form, with what is known of its structure.
//!
//! [`float_reference`] turns a validated [`Spec`] into the discrete float filter that every
//! fixed-point design is measured against (docs/FLOAT_REFERENCE.md says what it is):
//!
//! - `transfer_function` and `zpk` are never multiplied out into a companion form: the roots
//!   of a tf's polynomials are found in double-double ([`crate::math::roots`]), a zpk's are used as
//!   given, and the filter is the cascade of its real first/second-order sections, each in a
//!   normal form ([`crate::math::sections`]). Tustin maps every root exactly; ZOH discretizes the
//!   continuous cascade by the balanced matrix exponential, with the discrete poles known
//!   exactly as `e^{p T}`.
//! - `sos` is the cascade of its sections as given (each in the same normal form); `fir`
//!   (and a tf or zpk whose poles are all at the origin) the delay line of its taps, its
//!   poles exactly zero.
//! - `state_space` keeps its coordinates (discretized by ZOH, the balanced matrix
//!   exponential, or Tustin as scipy's `cont2discrete`); Kalman specs are solved (DARE) and
//!   converted to the schema's estimator form.
//!
//! [`ReferenceStructure`] keeps the poles, zeros, sections and FIR taps that the spec gives
//! exactly, so that inspection and every realization start from them instead of from
//! eigenvalues of a matrix. [`cross_check`] computes the reference a second, independent way.

use crate::error::Result;
use crate::math::linalg::{self, LinalgError};
use crate::math::lti::StateSpace;
use crate::math::sections::{self, RootSection, Zpk};
use crate::spec::{Complex, Discretization, FilterKind, KalmanSpec, NoiseConvention, Spec, Time};
use nalgebra::DMatrix;

/// The float reference of a spec.
#[derive(Debug, Clone, PartialEq)]
pub struct FloatReference {
    /// The discrete filter, inputs and outputs in the spec's port order.
    pub ss: StateSpace,
    /// The Kalman design behind `ss`, for `type = "kalman"`.
    pub kalman: Option<KalmanSolution>,
    /// What is known exactly of the discrete filter (poles, zeros, sections, taps).
    pub structure: ReferenceStructure,
    /// Choices in the spec that qforge judges poor but builds (each names its field and
    /// what to do); the design report lists them.
    pub warnings: Vec<String>,
}

/// What the spec gives exactly about its discrete filter, beyond the state space.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct ReferenceStructure {
    /// How `ss` was built (one line, for `inspect` and the report).
    pub form: String,
    /// The discrete poles when they are known without an eigenvalue computation (roots of
    /// the spec, `e^{p T}` of the continuous ones, zeros of an FIR), repeated by multiplicity.
    pub poles: Option<Vec<Complex>>,
    /// The discrete zeros, poles and gain when known (SISO tf, zpk, sos, Tustin of them).
    pub zpk: Option<Zpk>,
    /// The spec's sections, normalized to `a0 = 1` (`sos` specs).
    pub sos: Option<Vec<[f64; 6]>>,
    /// The taps of a structurally FIR filter (fir spec, or all poles exactly at the origin,
    /// or a nilpotent-by-structure `A`).
    pub fir_taps: Option<Vec<f64>>,
    /// The continuous zpk and the sample period of a ZOH-discretized tf or zpk (for the
    /// second reference of [`cross_check`]).
    pub continuous_zoh: Option<(Zpk, f64)>,
}

impl ReferenceStructure {
    fn form(form: impl Into<String>) -> ReferenceStructure {
        ReferenceStructure {
            form: form.into(),
            ..Default::default()
        }
    }

    /// Whether the filter is an FIR by structure.
    pub fn is_fir(&self) -> bool {
        self.fir_taps.is_some()
    }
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
    let mut warnings = Vec::new();
    let (ss, kalman, structure) = match &spec.filter.kind {
        FilterKind::StateSpace { a, b, c, d } => {
            let ss = StateSpace::new(a.clone(), b.clone(), c.clone(), d.clone()).map_err(|e| {
                spec.error(
                    "filter",
                    format!("state-space matrices do not fit: {e}"),
                    None,
                )
            })?;
            let ss = discretize_spec(spec, ss)?;
            let st = state_space_structure(&ss, "the spec's state space");
            (ss, None, st)
        }
        FilterKind::TransferFunction { num, den } => {
            let zpk = Zpk::from_tf(num, den).map_err(|m| spec.error("filter.num", m, None))?;
            let (ss, st) = rational_reference(spec, zpk, "filter.den", Some((num, den)))?;
            (ss, None, st)
        }
        FilterKind::Zpk { zeros, poles, gain } => {
            let zpk =
                Zpk::new(zeros, poles, *gain).map_err(|m| spec.error("filter.zeros", m, None))?;
            let (ss, st) = rational_reference(spec, zpk, "filter.poles", None)?;
            (ss, None, st)
        }
        FilterKind::Sos { sections } => {
            require_discrete(spec, "sos")?;
            let (ss, st) =
                sos_reference(sections).map_err(|m| spec.error("filter.sections", m, None))?;
            (ss, None, st)
        }
        FilterKind::Fir { taps } => {
            require_discrete(spec, "fir")?;
            (fir_to_ss(taps), None, fir_structure(taps))
        }
        FilterKind::Kalman(k) => {
            let (ss, sol) = kalman_design(spec, k)?;
            let st = state_space_structure(&ss, "the steady-state Kalman estimator");
            (ss, Some(sol), st)
        }
        FilterKind::Complementary(c) => {
            let (ss, w) = crate::reference::complementary::design(spec, c)?;
            warnings = w;
            let st = state_space_structure(&ss, "the complementary filter pair");
            (ss, None, st)
        }
        FilterKind::KalmanExt(k) => {
            let (ss, sol) = crate::reference::kalman_variants::design(spec, k)?;
            let st = state_space_structure(&ss, "the Kalman variant's estimator");
            (ss, sol, st)
        }
        FilterKind::Inverse(inv) => {
            let ss = crate::reference::inverse::design(spec, inv)?;
            let st = state_space_structure(&ss, "the model-inversion compensator");
            (ss, None, st)
        }
        FilterKind::Fusion(_) => {
            let ss = discretize_spec(spec, crate::reference::fusion::continuous_filter(spec)?)?;
            let st = state_space_structure(&ss, "the fusion filter");
            (ss, None, st)
        }
    };
    let radius = match &structure.poles {
        Some(p) => Ok(p.iter().map(|z| z.norm()).fold(0.0, f64::max)),
        None => ss.max_pole_radius(),
    }
    .map_err(|e| {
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
    Ok(FloatReference {
        ss,
        kalman,
        structure,
        warnings,
    })
}

/// The structure of a state space: FIR when `A` is nilpotent by its sparsity pattern
/// (no cycle in the graph of its non-zero entries), else only the form.
fn state_space_structure(ss: &StateSpace, form: &str) -> ReferenceStructure {
    let mut st = ReferenceStructure::form(form);
    if structurally_nilpotent(&ss.a) {
        st.poles = Some(vec![Complex::new(0.0, 0.0); ss.n_states()]);
        if ss.n_inputs() == 1 && ss.n_outputs() == 1 {
            st.fir_taps = Some(
                ss.impulse_response(ss.n_states() + 1)
                    .iter()
                    .map(|m| m[(0, 0)])
                    .collect(),
            );
        }
    }
    st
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

fn fir_structure(taps: &[f64]) -> ReferenceStructure {
    ReferenceStructure {
        form: format!("the delay line of the {} taps", taps.len()),
        poles: Some(vec![Complex::new(0.0, 0.0); taps.len().saturating_sub(1)]),
        fir_taps: Some(taps.to_vec()),
        ..Default::default()
    }
}

/// The reference of a SISO rational filter given by its roots (`zpk` of a tf or a zpk spec).
fn rational_reference(
    spec: &Spec,
    zpk: Zpk,
    pole_field: &str,
    tf: Option<(&Vec<f64>, &Vec<f64>)>,
) -> Result<(StateSpace, ReferenceStructure)> {
    let sec_err = |m: String| spec.error(pole_field, m, None);
    match (spec.filter.time, spec.filter.discretization) {
        (Time::Discrete, _) => {
            if zpk.all_poles_at_origin() {
                // An FIR: H = k Π(z - z_j) / z^n, taps from the given numerator when a tf
                // gives it (exact), else from the zeros.
                let n = zpk.poles.len();
                let taps: Vec<f64> = match tf {
                    Some((num, den)) => {
                        let d0 = den.iter().copied().find(|v| *v != 0.0).unwrap_or(1.0);
                        let num: Vec<f64> = num.iter().copied().skip_while(|v| *v == 0.0).collect();
                        let mut t = vec![0.0; n + 1 - num.len()];
                        t.extend(num.iter().map(|v| v / d0));
                        t
                    }
                    None => {
                        let mut t = vec![0.0; n - zpk.zeros.len()];
                        t.extend(
                            poly_from_roots(&zpk.zeros)
                                .map_err(sec_err)?
                                .iter()
                                .map(|v| v * zpk.gain),
                        );
                        t
                    }
                };
                let ss = fir_to_ss(&taps);
                let mut st = fir_structure(&taps);
                st.form = format!(
                    "the delay line of the {} taps (every pole at the origin)",
                    taps.len()
                );
                st.zpk = Some(zpk);
                return Ok((ss, st));
            }
            let secs = zpk.sections(true).map_err(sec_err)?;
            let ss = sections::cascade_state_space(&secs);
            let st = ReferenceStructure {
                form: cascade_form(&secs, tf.is_some()),
                poles: Some(zpk.poles.clone()),
                zpk: Some(zpk),
                ..Default::default()
            };
            Ok((ss, st))
        }
        (Time::Continuous, None) => Err(spec.error(
            "filter.discretization",
            "a continuous filter needs a discretization",
            Some("add `discretization = \"tustin\"` or `\"zoh\"`"),
        )),
        (Time::Continuous, Some(Discretization::Tustin { prewarp_hz })) => {
            let t = tustin_step(spec, prewarp_hz)?;
            let d = zpk.tustin(t).map_err(|m| {
                spec.error(
                    "filter.discretization",
                    format!("Tustin discretization failed: {m}"),
                    None,
                )
            })?;
            let secs = d.sections(true).map_err(sec_err)?;
            let ss = sections::cascade_state_space(&secs);
            let st = ReferenceStructure {
                form: format!(
                    "{} (the bilinear map of every continuous root)",
                    cascade_form(&secs, tf.is_some())
                ),
                poles: Some(d.poles.clone()),
                zpk: Some(d),
                ..Default::default()
            };
            Ok((ss, st))
        }
        (Time::Continuous, Some(Discretization::Zoh)) => {
            let t = spec.sample_period();
            let secs = zpk.sections(false).map_err(sec_err)?;
            let css = sections::cascade_state_space(&secs);
            let ss = c2d_zoh(&css, t).map_err(|e| {
                spec.error(
                    "filter.discretization",
                    format!("ZOH discretization failed: {e}"),
                    None,
                )
            })?;
            let poles: Vec<Complex> = zpk.poles.iter().map(|p| (p * t).exp()).collect();
            let poles = sections::exact_conjugates(&poles, 0.0).unwrap_or(poles);
            let st = ReferenceStructure {
                form: format!(
                    "the ZOH (balanced matrix exponential) of {}; discrete poles e^(p T)",
                    cascade_form(&secs, tf.is_some())
                ),
                poles: Some(poles),
                continuous_zoh: Some((zpk, t)),
                ..Default::default()
            };
            Ok((ss, st))
        }
    }
}

fn cascade_form(secs: &[RootSection], from_tf: bool) -> String {
    format!(
        "a cascade of {} real section(s) in normal form, from the {}",
        secs.len(),
        if from_tf {
            "roots of the tf polynomials (double-double Aberth-Ehrlich)"
        } else {
            "given roots"
        }
    )
}

fn tustin_step(spec: &Spec, prewarp_hz: Option<f64>) -> Result<f64> {
    let t = spec.sample_period();
    match prewarp_hz {
        None => Ok(t),
        Some(f) => prewarp_period(f, t).map_err(|m| {
            spec.error(
                "filter.prewarp_hz",
                m,
                Some("the prewarp frequency must lie in (0, sample_rate_hz / 2)"),
            )
        }),
    }
}

/// The reference of an `sos` spec: its sections as given, each in normal form.
fn sos_reference(
    sections: &[[f64; 6]],
) -> std::result::Result<(StateSpace, ReferenceStructure), String> {
    let mut norm = Vec::with_capacity(sections.len());
    let mut secs = Vec::with_capacity(sections.len());
    let (mut zeros, mut poles, mut gain) = (Vec::new(), Vec::new(), 1.0);
    for (i, s) in sections.iter().enumerate() {
        if s[3] == 0.0 {
            return Err(format!("section {i}: a0 = 0"));
        }
        let n: [f64; 6] = [
            s[0] / s[3],
            s[1] / s[3],
            s[2] / s[3],
            1.0,
            s[4] / s[3],
            s[5] / s[3],
        ];
        norm.push(n);
        // A section with a2 = b2 = 0 is first order (its pole and zero at the origin cancel).
        let first = n[2] == 0.0 && n[5] == 0.0;
        let (b, a): (&[f64], &[f64]) = if first {
            (&n[..2], &n[3..5])
        } else {
            (&n[..3], &n[3..])
        };
        let p = crate::math::roots::poly_roots(a)
            .map_err(|e| format!("section {i}: {e}"))?
            .flat();
        let bz: Vec<f64> = b.iter().copied().skip_while(|v| *v == 0.0).collect();
        let (z, g) = if bz.is_empty() {
            (vec![], 0.0)
        } else {
            (
                crate::math::roots::poly_roots(&bz)
                    .map_err(|e| format!("section {i}: {e}"))?
                    .flat(),
                bz[0],
            )
        };
        gain *= g;
        zeros.extend(z.iter().copied());
        poles.extend(p.iter().copied());
        secs.push(RootSection {
            poles: p,
            zeros: z,
            gain: g,
        });
    }
    let all_fir = secs.iter().all(|s| s.poles.iter().all(|p| p.norm() == 0.0));
    let zpk = Zpk {
        zeros,
        poles: poles.clone(),
        gain,
    };
    if all_fir && !secs.is_empty() {
        // The product of the numerators in z^-1 (double-double convolution).
        let mut taps = vec![twofloat::TwoFloat::from(1.0)];
        for s in &norm {
            let b = [s[0], s[1], s[2]];
            let mut t = vec![twofloat::TwoFloat::from(0.0); taps.len() + 2];
            for (i, x) in taps.iter().enumerate() {
                for (j, &y) in b.iter().enumerate() {
                    t[i + j] += *x * y;
                }
            }
            taps = t;
        }
        let mut taps: Vec<f64> = taps.iter().map(|v| v.hi() + v.lo()).collect();
        while taps.len() > 1 && taps[taps.len() - 1] == 0.0 {
            taps.pop();
        }
        let ss = fir_to_ss(&taps);
        let mut st = fir_structure(&taps);
        st.form = format!(
            "the delay line of the {} taps of the FIR sections",
            taps.len()
        );
        st.sos = Some(norm);
        st.zpk = Some(zpk);
        return Ok((ss, st));
    }
    let ss = sections::cascade_state_space(&secs);
    Ok((
        ss,
        ReferenceStructure {
            form: format!(
                "the cascade of the {} given sections, each in normal form (roots of each section in double-double)",
                secs.len()
            ),
            poles: Some(poles),
            zpk: Some(zpk),
            sos: Some(norm),
            ..Default::default()
        },
    ))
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

/// Largest difference between the reference and its second computation, as a fraction of
/// the output peak, that [`cross_check`] accepts (both are float64 computations of the same
/// filter; on well-conditioned forms they agree to ~1e-13).
pub const CROSS_CHECK_TOL: f64 = 1e-8;

/// Samples of the pseudo-random stimulus [`cross_check`] runs.
pub const CROSS_CHECK_SAMPLES: usize = 4096;

/// The outcome of [`cross_check`].
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct CrossCheck {
    /// The second way the reference was computed.
    pub method: String,
    /// Largest output difference over the stimulus, relative to the output peak (0 when no
    /// second computation was possible, see `method`).
    pub max_rel_difference: f64,
    /// Samples compared.
    pub samples: usize,
}

/// The float reference computed a second, independent way and simulated beside it on a
/// pseudo-random full-scale stimulus ([`CROSS_CHECK_SAMPLES`] samples):
///
/// - a ZOH-discretized tf or zpk: each continuous mode discretized in closed form
///   (`e^{p T}`, `(e^{p T} - 1)/p` from the partial fractions of the continuous roots),
///   against the matrix exponential of the cascade;
/// - a discrete (or Tustin-mapped) tf, zpk or sos: the parallel (partial-fraction, Jordan
///   chains for repeated poles) form against the cascade;
/// - any other filter: its modal (else balanced) realization against the state space.
///
/// A difference above [`CROSS_CHECK_TOL`] of the output peak is an error "the float reference
/// is numerically unreliable", located at the spec field that defines the filter.
pub fn cross_check(spec: &Spec, reference: &FloatReference) -> Result<CrossCheck> {
    let ss = &reference.ss;
    let (m, p) = (ss.n_inputs(), ss.n_outputs());
    let n = CROSS_CHECK_SAMPLES;
    let mut seed: u64 = 0x9e37_79b9_7f4a_7c15;
    let u: Vec<Vec<f64>> = (0..n)
        .map(|_| {
            (0..m)
                .map(|_| {
                    seed = seed
                        .wrapping_mul(6364136223846793005)
                        .wrapping_add(1442695040888963407);
                    ((seed >> 11) as f64 / (1u64 << 53) as f64) * 2.0 - 1.0
                })
                .collect()
        })
        .collect();
    let y = ss.simulate(&u);
    let st = &reference.structure;
    let field = match &spec.filter.kind {
        FilterKind::TransferFunction { .. } => "filter.den",
        FilterKind::Zpk { .. } => "filter.poles",
        FilterKind::Sos { .. } => "filter.sections",
        FilterKind::StateSpace { .. } => "filter.a",
        _ => "filter",
    };
    let second: std::result::Result<(String, Vec<Vec<f64>>), String> =
        if let Some((zpk, t)) = &st.continuous_zoh {
            zoh_modes(zpk, *t).map(|sys| {
                (
                    "each continuous mode discretized in closed form (partial fractions, e^(p T))"
                        .to_string(),
                    sys.simulate(&u),
                )
            })
        } else if let (Some(zpk), false) = (&st.zpk, st.is_fir()) {
            Ok((
                "the parallel (partial-fraction) form of the same roots".to_string(),
                ParallelForm::discrete(zpk).simulate(&u),
            ))
        } else if st.is_fir() {
            Err("an FIR delay line is exact (no second computation needed)".to_string())
        } else {
            crate::realize::structures::modal_realization(ss)
                .map(|s| {
                    (
                        "the modal realization (eigenvectors)".to_string(),
                        s.simulate(&u),
                    )
                })
                .or_else(|e1| {
                    crate::realize::structures::balanced_realization(ss)
                        .map(|(s, _)| ("the balanced realization".to_string(), s.simulate(&u)))
                        .map_err(|e2| format!("{e1}; {e2}"))
                })
        };
    let (method, y2) = match second {
        Ok(v) => v,
        Err(why) => {
            return Ok(CrossCheck {
                method: format!("none: {why}"),
                max_rel_difference: 0.0,
                samples: 0,
            })
        }
    };
    let mut peaks = vec![0.0f64; p];
    let mut errs = vec![0.0f64; p];
    for (a, b) in y.iter().zip(&y2) {
        for o in 0..p {
            peaks[o] = peaks[o].max(a[o].abs());
            errs[o] = errs[o].max((a[o] - b[o]).abs());
        }
    }
    let overall = peaks.iter().copied().fold(0.0, f64::max);
    let mut worst = 0.0f64;
    for o in 0..p {
        let scale = if peaks[o] > 0.0 { peaks[o] } else { overall };
        let e = if scale > 0.0 {
            errs[o] / scale
        } else {
            errs[o]
        };
        worst = worst.max(if e.is_nan() { f64::INFINITY } else { e });
    }
    if worst > CROSS_CHECK_TOL {
        return Err(spec.error(
            field,
            format!(
                "the float reference is numerically unreliable: {} and {method} differ by {worst:.3e} of the output peak on a {n}-sample full-scale stimulus (float64 computations of one filter agree to {CROSS_CHECK_TOL:e})",
                reference.structure.form
            ),
            Some("give the filter in a better-conditioned form (zpk or sos instead of a high-order tf; a balanced or modal state space), or at a lower sample rate relative to its bandwidth"),
        ));
    }
    Ok(CrossCheck {
        method,
        max_rel_difference: worst,
        samples: n,
    })
}

/// `(e^x - 1) / x`, accurate for small `x`.
fn phi1(x: Complex) -> Complex {
    if x.norm() < 1e-3 {
        let one = Complex::new(1.0, 0.0);
        one + x / 2.0 + x * x / 6.0 + x * x * x / 24.0 + x * x * x * x / 120.0
    } else {
        (x.exp() - Complex::new(1.0, 0.0)) / x
    }
}

/// A SISO filter in parallel (partial-fraction) form with complex modes, simulated in
/// complex arithmetic: `y = D u + Σ_modes Re(w_i c_i ξ_i)` (w = 2 for the upper member of a
/// conjugate pair, 1 for a real pole); each distinct pole a Jordan chain
/// `ξ_m <- p ξ_m + b u`, `ξ_i <- p ξ_i + ξ_{i+1}`.
struct ParallelForm {
    d: f64,
    chains: Vec<(Complex, Complex, Vec<Complex>, f64)>,
}

impl ParallelForm {
    fn discrete(zpk: &Zpk) -> ParallelForm {
        let (d, terms) = sections::partial_fractions(zpk);
        ParallelForm {
            d,
            chains: terms
                .into_iter()
                .map(|t| {
                    let w = if t.pole.im > 0.0 { 2.0 } else { 1.0 };
                    // state i (0-based) carries 1/(z - p)^(m - i): coefficient r_(m - i).
                    let m = t.multiplicity;
                    let c = (0..m).map(|i| t.coefs[m - i - 1]).collect();
                    (t.pole, Complex::new(1.0, 0.0), c, w)
                })
                .collect(),
        }
    }

    fn simulate(&self, u: &[Vec<f64>]) -> Vec<Vec<f64>> {
        let mut xs: Vec<Vec<Complex>> = self
            .chains
            .iter()
            .map(|c| vec![Complex::new(0.0, 0.0); c.2.len()])
            .collect();
        u.iter()
            .map(|row| {
                let uk = row[0];
                let mut y = self.d * uk;
                for ((p, b, c, w), x) in self.chains.iter().zip(xs.iter_mut()) {
                    let mut acc = Complex::new(0.0, 0.0);
                    for (ci, xi) in c.iter().zip(x.iter()) {
                        acc += ci * xi;
                    }
                    y += w * acc.re;
                    let m = x.len();
                    for i in 0..m {
                        let next = if i + 1 < m { x[i + 1] } else { b * uk };
                        x[i] = p * x[i] + next;
                    }
                }
                vec![y]
            })
            .collect()
    }
}

/// The exact ZOH of a continuous zpk with simple poles, mode by mode: `H(s) = D + Σ r/(s - p)`
/// gives the discrete modes `e^{p T}` with input gains `T φ(p T)` (φ(x) = (e^x - 1)/x).
fn zoh_modes(zpk: &Zpk, t: f64) -> std::result::Result<ParallelForm, String> {
    let (d, terms) = sections::partial_fractions(zpk);
    if terms.iter().any(|t| t.multiplicity > 1) {
        return Err("repeated continuous poles (no closed form per mode here)".into());
    }
    Ok(ParallelForm {
        d,
        chains: terms
            .into_iter()
            .map(|term| {
                let w = if term.pole.im > 0.0 { 2.0 } else { 1.0 };
                let x = term.pole * t;
                (x.exp(), phi1(x) * t, vec![term.coefs[0]], w)
            })
            .collect(),
    })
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
    use crate::spec::{Budget, Covariance, Filter, OutputSpec, PortSpec, SourceInfo, Target};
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
            budget: Budget::rms(1e-5),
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
