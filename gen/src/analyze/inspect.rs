//! `qforge inspect`: the discrete float reference of a spec and its measures.

use crate::error::Result;
use crate::math::lti::StateSpace;
use crate::reference::float_reference::FloatReference;
use crate::spec::Spec;
use nalgebra::DMatrix;
use serde::Serialize;

/// What `inspect` reports: matrices row-major, poles as `[re, im]`, norms outputs x inputs.
#[derive(Debug, Clone, Serialize)]
pub struct Inspection {
    /// Spec name.
    pub name: String,
    /// Filter type.
    pub filter_type: String,
    /// Sample rate, Hz.
    pub sample_rate_hz: f64,
    /// Input port names.
    pub inputs: Vec<String>,
    /// Output port names.
    pub outputs: Vec<String>,
    /// Number of states.
    pub n_states: usize,
    /// Discrete A.
    pub a: Vec<Vec<f64>>,
    /// Discrete B.
    pub b: Vec<Vec<f64>>,
    /// Discrete C.
    pub c: Vec<Vec<f64>>,
    /// Discrete D.
    pub d: Vec<Vec<f64>>,
    /// Poles `[re, im]`.
    pub poles: Vec<[f64; 2]>,
    /// Largest pole radius.
    pub max_pole_radius: f64,
    /// DC gain, outputs x inputs.
    pub dc_gain: Vec<Vec<f64>>,
    /// H2 norm per input-output pair (D included).
    pub h2_norm: Vec<Vec<f64>>,
    /// L1 norm of the impulse response (worst-case peak gain) per pair (D included).
    pub l1_norm: Vec<Vec<f64>>,
    /// Samples of impulse response summed for the L1 norm.
    pub l1_length_used: usize,
    /// Whether the L1 sum reached its tail bound (always true when inspect succeeds).
    pub l1_converged: bool,
    /// Largest rigorous tail bound of the L1 sums, relative to the sum (the reported L1 is
    /// the sum plus this bound).
    pub l1_tail_rel: f64,
    /// How the float reference's state space was built.
    pub reference_form: String,
    /// Where the poles come from: `roots` (the spec's roots, or maps of them: exact to
    /// rounding), `structure` (an FIR: exactly zero) or `eigenvalues` (of the balanced `A`).
    pub poles_source: String,
    /// The second, independent computation of the reference and its agreement.
    pub reference_check: crate::realize::cross_check::CrossCheck,
    /// The Kalman gains, for `type = "kalman"`.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub kalman: Option<KalmanInfo>,
    /// The fusion design (Hankel singular values, norms, reduction), for
    /// `h2_fusion` / `hinf_fusion`.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub fusion: Option<crate::reference::fusion::FusionDesign>,
}

/// Kalman design details.
#[derive(Debug, Clone, Serialize)]
pub struct KalmanInfo {
    /// Measurement-update gain K (n x measurements).
    pub k: Vec<Vec<f64>>,
    /// Predictor gain `A_d K`.
    pub predictor_gain: Vec<Vec<f64>>,
    /// A-priori covariance P.
    pub p_apriori: Vec<Vec<f64>>,
    /// Relative DARE residual.
    pub dare_residual_rel: f64,
}

/// A matrix as row-major nested vectors.
pub fn rows(m: &DMatrix<f64>) -> Vec<Vec<f64>> {
    (0..m.nrows())
        .map(|i| m.row(i).iter().copied().collect())
        .collect()
}

/// Inspects a spec's float reference.
pub fn inspect(spec: &Spec, reference: &FloatReference) -> Result<Inspection> {
    let ss: &StateSpace = &reference.ss;
    let lin = |e: crate::math::linalg::LinalgError| {
        spec.error(
            "filter",
            format!("cannot analyse the discrete filter: {e}"),
            None,
        )
    };
    let st = &reference.structure;
    let (pole_list, poles_source) = match &st.poles {
        Some(p) if st.is_fir() => (p.clone(), "structure"),
        Some(p) => (p.clone(), "roots"),
        None => (ss.poles().map_err(lin)?, "eigenvalues"),
    };
    let mut poles: Vec<[f64; 2]> = pole_list.iter().map(|p| [p.re, p.im]).collect();
    poles.sort_by(|x, y| x.partial_cmp(y).unwrap_or(std::cmp::Ordering::Equal));
    let max_pole_radius = pole_list.iter().map(|p| p.norm()).fold(0.0, f64::max);
    let l1 = ss.l1_norm();
    if !l1.converged {
        return Err(spec.error(
            "filter",
            "cannot analyse the discrete filter: its impulse response does not decay (a pole on or within ~1e-12 of the unit circle): no rigorous L1 norm",
            None,
        ));
    }
    let reference_check = crate::realize::cross_check::cross_check(spec, reference)?;
    Ok(Inspection {
        name: spec.name.clone(),
        filter_type: spec.filter.kind.type_name().to_string(),
        sample_rate_hz: spec.sample_rate_hz,
        inputs: spec.inputs.iter().map(|p| p.name.clone()).collect(),
        outputs: spec.outputs.iter().map(|p| p.name.clone()).collect(),
        n_states: ss.n_states(),
        a: rows(&ss.a),
        b: rows(&ss.b),
        c: rows(&ss.c),
        d: rows(&ss.d),
        max_pole_radius,
        poles,
        dc_gain: rows(&ss.dc_gain().map_err(lin)?),
        h2_norm: rows(&ss.h2_norm().map_err(lin)?),
        l1_norm: rows(&l1.norm),
        l1_length_used: l1.length_used,
        l1_converged: l1.converged,
        l1_tail_rel: l1.tail_rel,
        reference_form: st.form.clone(),
        poles_source: poles_source.to_string(),
        reference_check,
        kalman: reference.kalman.as_ref().map(|k| KalmanInfo {
            k: rows(&k.k),
            predictor_gain: rows(&k.predictor_gain),
            p_apriori: rows(&k.p_apriori),
            dare_residual_rel: k.dare_residual_rel,
        }),
        fusion: match spec.filter.kind {
            crate::spec::FilterKind::Fusion(_) => Some(crate::reference::fusion::design(spec)?),
            _ => None,
        },
    })
}

/// A readable text rendering of an inspection.
pub fn render_text(i: &Inspection) -> String {
    use std::fmt::Write;
    let mut s = String::new();
    let mat = |s: &mut String, name: &str, m: &[Vec<f64>]| {
        let _ = writeln!(s, "{name} =");
        for r in m {
            let cells: Vec<String> = r.iter().map(|v| format!("{v:>14.6e}")).collect();
            let _ = writeln!(s, "  [{}]", cells.join(" "));
        }
    };
    let _ = writeln!(
        s,
        "{} ({}), {} states, fs = {} Hz",
        i.name, i.filter_type, i.n_states, i.sample_rate_hz
    );
    let _ = writeln!(
        s,
        "inputs: {}; outputs: {}",
        i.inputs.join(", "),
        i.outputs.join(", ")
    );
    mat(&mut s, "A", &i.a);
    mat(&mut s, "B", &i.b);
    mat(&mut s, "C", &i.c);
    mat(&mut s, "D", &i.d);
    let _ = writeln!(s, "poles (|z|):");
    for p in &i.poles {
        let _ = writeln!(
            s,
            "  {:+.9e} {:+.9e}i   |z| = {:.9}",
            p[0],
            p[1],
            p[0].hypot(p[1])
        );
    }
    let _ = writeln!(
        s,
        "max pole radius: {:.12} (poles from {})",
        i.max_pole_radius, i.poles_source
    );
    let _ = writeln!(s, "float reference: {}", i.reference_form);
    let _ = writeln!(
        s,
        "second computation: {} (max difference {:.1e} of the output peak)",
        i.reference_check.method, i.reference_check.max_rel_difference
    );
    let _ = writeln!(
        s,
        "per output, per input:   DC gain        H2 norm        L1 norm (worst-case peak gain)"
    );
    for (o, on) in i.outputs.iter().enumerate() {
        for (k, inn) in i.inputs.iter().enumerate() {
            let _ = writeln!(
                s,
                "  {on} <- {inn}: {:>14.6e} {:>14.6e} {:>14.6e}",
                i.dc_gain[o][k], i.h2_norm[o][k], i.l1_norm[o][k]
            );
        }
    }
    if !i.l1_converged {
        let _ = writeln!(s, "warning: the impulse response did not decay within {} samples; L1 norms are lower bounds", i.l1_length_used);
    }
    if let Some(k) = &i.kalman {
        mat(
            &mut s,
            "Kalman gain K (measurement update, MATLAB's M)",
            &k.k,
        );
        mat(
            &mut s,
            "predictor gain A_d K (what the thesis prints)",
            &k.predictor_gain,
        );
        let _ = writeln!(s, "DARE relative residual: {:.3e}", k.dare_residual_rel);
    }
    if let Some(f) = &i.fusion {
        s.push_str(&crate::reference::fusion::render_text(f));
    }
    s
}
