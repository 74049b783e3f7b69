//! The fusion-design specs `type = "h2_fusion"` and `type = "hinf_fusion"` (SCHEMA.md,
//! "Fusion designs"): their typed form and the validation of their raw fields.

use serde::Deserialize;

/// Which norm the fusion synthesis minimizes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FusionNorm {
    /// `h2_fusion`: the Riccati-based H2-optimal filter.
    H2,
    /// `hinf_fusion`: the central H∞-suboptimal filter, γ by bisection to 1 %.
    Hinf,
}

/// A continuous transfer function `num(s)/den(s)`, descending powers, proper, leading zeros
/// of `num` removed.
#[derive(Debug, Clone, PartialEq)]
pub struct ContinuousTf {
    /// Numerator.
    pub num: Vec<f64>,
    /// Denominator, leading coefficient non-zero.
    pub den: Vec<f64>,
}

/// One sensor: `y_i = S_i x + N_i w_i`.
#[derive(Debug, Clone, PartialEq)]
pub struct SensorModel {
    /// `S_i(s)`: displacement to sensor output.
    pub model: ContinuousTf,
    /// `N_i(s)`: shapes unit white noise `w_i` added to the output.
    pub noise: ContinuousTf,
}

/// How the designed filter's order is reduced (balanced truncation of the slow part).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Reduction {
    /// Keep every slow state.
    None,
    /// Keep this many states in the final filter.
    Order(usize),
    /// Drop the states whose Hankel singular value / largest is below this.
    HankelTol(f64),
}

/// What happens to the filter modes faster than the sample rate (`|Re s| > 2 pi fs`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FastModes {
    /// Singular perturbation: their static gain moves into `D` (default; keeps DC gain).
    Residualize,
    /// Dropped outright (keeps the high-frequency match of the rest, loses their DC gain).
    Truncate,
    /// Kept and discretized with the rest.
    Keep,
}

/// A fusion-filter design from sensor and noise models.
#[derive(Debug, Clone, PartialEq)]
pub struct FusionSpec {
    /// H2 or H∞.
    pub norm: FusionNorm,
    /// Performance weight `T_W(s)` on the estimation error `u - x`; biproper.
    pub weight: ContinuousTf,
    /// The sensors, in input order.
    pub sensors: Vec<SensorModel>,
    /// Order reduction (`order` or `hankel_tol`).
    pub reduction: Reduction,
    /// Handling of modes above the sample rate (`fast_modes`).
    pub fast_modes: FastModes,
}

/// `{ num = [...], den = [...] }` as written.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub(crate) struct RawTf {
    pub(crate) num: Vec<f64>,
    pub(crate) den: Vec<f64>,
}

/// One `[[filter.sensor]]` as written.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub(crate) struct RawSensor {
    pub(crate) model: RawTf,
    pub(crate) noise: RawTf,
}

/// The fusion fields of `[filter]` as written.
pub(crate) struct RawFusion<'a> {
    pub(crate) weight: Option<&'a RawTf>,
    pub(crate) sensor: Option<&'a [RawSensor]>,
    pub(crate) order: Option<i64>,
    pub(crate) hankel_tol: Option<f64>,
    pub(crate) fast_modes: Option<&'a str>,
}

/// Validates the fusion fields; `err(field, message, help)` builds a located error.
pub(crate) fn validate<E>(
    norm: FusionNorm,
    raw: RawFusion<'_>,
    n_inputs: usize,
    n_outputs: usize,
    err: &dyn Fn(&str, String, String) -> E,
) -> Result<FusionSpec, E> {
    let kind = match norm {
        FusionNorm::H2 => "h2_fusion",
        FusionNorm::Hinf => "hinf_fusion",
    };
    let weight = raw.weight.ok_or_else(|| {
        err(
            "filter.weight",
            format!("missing field `weight`, required for a `{kind}` filter"),
            "give the performance weight T_W(s), e.g. weight = { num = [0.01, 6.283e5], den = [1.0, 6.283e5] }".into(),
        )
    })?;
    let weight = tf(weight, "filter.weight", err)?;
    if weight.num.len() != weight.den.len() {
        return Err(err(
            "filter.weight.num",
            format!(
                "the weight is strictly proper (numerator degree {} < denominator degree {}): the estimation error would not be penalized at high frequency and the synthesis is singular (D12 = 0)",
                weight.num.len() - 1,
                weight.den.len() - 1
            ),
            "use a biproper weight (equal degrees), e.g. T_W(s) = 0.01 (s + 2 pi 1e7)/(s + 2 pi 1e5)".into(),
        ));
    }
    let sensors = raw.sensor.unwrap_or_default();
    if sensors.is_empty() {
        return Err(err(
            "filter.sensor",
            format!("a `{kind}` filter needs at least one [[filter.sensor]]"),
            "add one [[filter.sensor]] with `model` and `noise` per input".into(),
        ));
    }
    if sensors.len() != n_inputs {
        return Err(err(
            "filter.sensor",
            format!(
                "there are {} [[filter.sensor]] tables but the spec declares {n_inputs} inputs ([[input]]); one sensor per input, in order",
                sensors.len()
            ),
            "declare one [[input]] per sensor".into(),
        ));
    }
    if n_outputs != 1 {
        return Err(err(
            "output",
            format!("a `{kind}` filter has one output (the position estimate) but the spec declares {n_outputs}"),
            "declare exactly one [[output]]".into(),
        ));
    }
    let mut out = Vec::with_capacity(sensors.len());
    for (i, s) in sensors.iter().enumerate() {
        let at = format!("filter.sensor[{i}]");
        out.push(SensorModel {
            model: tf(&s.model, &format!("{at}.model"), err)?,
            noise: tf(&s.noise, &format!("{at}.noise"), err)?,
        });
    }
    let reduction = match (raw.order, raw.hankel_tol) {
        (Some(_), Some(_)) => {
            return Err(err(
                "filter.hankel_tol",
                "both `order` and `hankel_tol` are given".into(),
                "give one of them: `order` (states kept) or `hankel_tol` (relative Hankel value dropped)".into(),
            ))
        }
        (Some(o), None) => {
            if o < 1 {
                return Err(err(
                    "filter.order",
                    format!("is {o}; the reduced order must be at least 1"),
                    "give the number of states to keep".into(),
                ));
            }
            Reduction::Order(o as usize)
        }
        (None, Some(t)) => {
            if !(t.is_finite() && t > 0.0 && t < 1.0) {
                return Err(err(
                    "filter.hankel_tol",
                    format!("is {t}; it must lie in (0, 1)"),
                    "states whose Hankel singular value / the largest is below hankel_tol are dropped, e.g. 1e-6".into(),
                ));
            }
            Reduction::HankelTol(t)
        }
        (None, None) => Reduction::None,
    };
    let fast_modes = match raw.fast_modes {
        None | Some("residualize") => FastModes::Residualize,
        Some("truncate") => FastModes::Truncate,
        Some("keep") => FastModes::Keep,
        Some(o) => {
            return Err(err(
                "filter.fast_modes",
                format!("`{o}` is not a fast-mode treatment"),
                "use fast_modes = \"residualize\" (default), \"truncate\" or \"keep\"".into(),
            ))
        }
    };
    Ok(FusionSpec {
        norm,
        weight,
        sensors: out,
        reduction,
        fast_modes,
    })
}

fn tf<E>(
    raw: &RawTf,
    field: &str,
    err: &dyn Fn(&str, String, String) -> E,
) -> Result<ContinuousTf, E> {
    for (name, v) in [("num", &raw.num), ("den", &raw.den)] {
        if let Some(i) = v.iter().position(|x| !x.is_finite()) {
            return Err(err(
                &format!("{field}.{name}[{i}]"),
                format!("is {}; every number in a spec must be finite", v[i]),
                "replace it with a finite value".into(),
            ));
        }
    }
    let den: Vec<f64> = raw.den.clone();
    match den.first() {
        None => {
            return Err(err(
                &format!("{field}.den"),
                "is empty".into(),
                "give the denominator coefficients in descending powers of s".into(),
            ))
        }
        Some(&0.0) => {
            return Err(err(
                &format!("{field}.den[0]"),
                "the leading denominator coefficient is 0".into(),
                "den is in descending powers of s: drop the leading zeros".into(),
            ))
        }
        _ => {}
    }
    let Some(first) = raw.num.iter().position(|x| *x != 0.0) else {
        return Err(err(
            &format!("{field}.num"),
            "is empty or all zeros: the transfer function would be identically zero".into(),
            "give a non-zero numerator".into(),
        ));
    };
    let num = raw.num[first..].to_vec();
    if num.len() > den.len() {
        return Err(err(
            &format!("{field}.num"),
            format!(
                "the transfer function is improper: numerator degree {} exceeds denominator degree {}",
                num.len() - 1,
                den.len() - 1
            ),
            "sensor, noise and weight models must be proper (len(num) <= len(den))".into(),
        ));
    }
    Ok(ContinuousTf { num, den })
}
