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
//! eigenvalues of a matrix. [`cross_check`](crate::realize::cross_check::cross_check) computes the reference a second, independent way.

use crate::error::Result;
use crate::math::c2d::{c2d_zoh, fir_to_ss, poly_from_roots, prewarp_period};
use crate::math::continuous::ContinuousSs;
use crate::math::lti::StateSpace;
use crate::math::sections::{self, RootSection, Zpk};
use crate::reference::discretize::discretize_spec;
use crate::reference::kalman::{kalman_design, KalmanSolution};
use crate::spec::{Complex, Discretization, FilterKind, Spec, Time};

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
    /// second reference of [`cross_check`](crate::realize::cross_check::cross_check)).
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
            let k = crate::reference::fusion::continuous_filter(spec)?;
            let ss = crate::reference::discretize::continuous_to_discrete(spec, &k)?;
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

pub use crate::math::linalg::structurally_nilpotent;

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
            // The sections of a continuous zpk: a continuous system.
            let css = ContinuousSs::from_matrices(sections::cascade_state_space(&secs));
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::spec::{
        Budget, Covariance, Filter, KalmanSpec, NoiseConvention, OutputSpec, PortSpec, SourceInfo,
        Target,
    };
    use nalgebra::DMatrix;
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

    // The Kalman tests below spell out their whole KalmanSpec on purpose (each matrix is
    // the case under test), so `duplicates` lists them as a pair; a builder would hide them.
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
