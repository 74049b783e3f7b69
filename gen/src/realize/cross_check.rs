//! The float reference computed a second, independent way: [`cross_check`] simulates the
//! reference and a second computation of the same filter (closed-form ZOH modes, the
//! parallel form of its roots, or the modal / balanced realization) and compares them.

use crate::error::Result;
use crate::math::c2d::zoh_mode;
use crate::math::sections::{self, Zpk};
use crate::realize::structures::{balanced_realization, modal_realization};
use crate::reference::float_reference::FloatReference;
use crate::spec::{Complex, FilterKind, Spec};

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
/// A difference above [`CROSS_CHECK_TOL`] of the output scale (the larger of the output
/// peak and the settled level of a full-scale constant input) is an error "the float
/// reference is numerically unreliable", located at the spec field that defines the filter.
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
            modal_realization(ss)
                .map(|s| {
                    (
                        "the modal realization (eigenvectors)".to_string(),
                        s.simulate(&u),
                    )
                })
                .or_else(|e1| {
                    balanced_realization(ss)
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
    // The output scale is the larger of the stimulus' output peak and the level a constant
    // full-scale input settles to (sum of |DC gains|): a filter much slower than the
    // stimulus has barely started to respond, and its tiny early output would turn float64
    // rounding of the (correct) states into a large relative difference.
    if let Ok(dc) = ss.dc_gain() {
        for (o, peak) in peaks.iter_mut().enumerate() {
            let settle: f64 = (0..m).map(|i| dc[(o, i)].abs()).sum();
            if settle.is_finite() {
                *peak = peak.max(settle);
            }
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
                "the float reference is numerically unreliable: {} and {method} differ by {worst:.3e} of the output scale (the larger of the output peak and the settled level of a full-scale constant input) on a {n}-sample full-scale stimulus (float64 computations of one filter agree to {CROSS_CHECK_TOL:e})",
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
                let (pole, _, gain) = zoh_mode(term.pole, Complex::new(1.0, 0.0), t);
                (pole, gain, vec![term.coefs[0]], w)
            })
            .collect(),
    })
}
