//! Reading the complementary, Kalman-variant and model-inversion fields (kept apart from
//! the base reader so that the filter types of other branches merge cleanly).

use super::super::{
    ComplementaryMethod, ComplementarySpec, Covariance, FilterKind, InverseDc, InverseSpec,
    KalmanExtSpec, NoiseModelSpec, RationalSpec, Time,
};
use super::{finite, plural, positive, require, vector, Ctx, RawFilter};
use crate::error::Result;
use serde::de::{Deserializer, SeqAccess, Visitor};
use serde::Deserialize;
use std::fmt;

/// `{ num = [...], den = [...] }`.
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
pub(super) struct RawRational {
    num: Vec<f64>,
    den: Vec<f64>,
}

/// One `[[filter.noise_model]]`.
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
pub(super) struct RawNoiseModel {
    shape: RawRational,
}

/// `taps`: a list of taps (`fir`) or a tap count (`complementary`).
pub(super) enum RawTaps {
    Count(f64),
    List(Vec<f64>),
}

impl<'de> Deserialize<'de> for RawTaps {
    fn deserialize<D: Deserializer<'de>>(d: D) -> std::result::Result<Self, D::Error> {
        struct V;
        impl<'de> Visitor<'de> for V {
            type Value = RawTaps;
            fn expecting(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
                f.write_str("an array of taps (fir) or a number of taps (complementary)")
            }
            fn visit_f64<E>(self, v: f64) -> std::result::Result<RawTaps, E> {
                Ok(RawTaps::Count(v))
            }
            fn visit_i64<E>(self, v: i64) -> std::result::Result<RawTaps, E> {
                Ok(RawTaps::Count(v as f64))
            }
            fn visit_u64<E>(self, v: u64) -> std::result::Result<RawTaps, E> {
                Ok(RawTaps::Count(v as f64))
            }
            fn visit_seq<A: SeqAccess<'de>>(
                self,
                mut s: A,
            ) -> std::result::Result<RawTaps, A::Error> {
                let mut v = Vec::new();
                while let Some(x) = s.next_element::<f64>()? {
                    v.push(x);
                }
                Ok(RawTaps::List(v))
            }
        }
        d.deserialize_any(V)
    }
}

/// The taps of a `fir` filter (a list).
pub(super) fn tap_list<'a>(ctx: &Ctx<'_>, t: &'a RawTaps) -> Result<&'a [f64]> {
    match t {
        RawTaps::List(v) => Ok(v),
        RawTaps::Count(_) => Err(ctx.err(
            "filter.taps",
            "is a number; a `fir` filter's taps are a list",
            "write taps = [h0, h1, ...] (a tap count belongs to a complementary FIR)",
        )),
    }
}

/// A complementary filter has a fixed discretization: no `time`, `discretization`,
/// `prewarp_hz`.
pub(super) fn no_time_fields(ctx: &Ctx<'_>, f: &RawFilter) -> Result<()> {
    for (name, present) in [
        ("time", f.time.is_some()),
        ("discretization", f.discretization.is_some()),
        ("prewarp_hz", f.prewarp_hz.is_some()),
    ] {
        if present {
            return Err(ctx.err(
                &format!("filter.{name}"),
                format!("a `complementary` filter has no `{name}`: it is designed in continuous time and Tustin-discretized, prewarped at the crossover"),
                format!("remove `{name}`"),
            ));
        }
    }
    Ok(())
}

fn rational(ctx: &Ctx<'_>, field: &str, r: &RawRational, strictly: bool) -> Result<RationalSpec> {
    let num = vector(ctx, &format!("{field}.num"), &r.num)?;
    let den = vector(ctx, &format!("{field}.den"), &r.den)?;
    let den: Vec<f64> = den.into_iter().skip_while(|x| *x == 0.0).collect();
    if den.is_empty() {
        return Err(ctx.err(
            &format!("{field}.den"),
            "is zero or empty",
            "give the denominator coefficients, highest power first",
        ));
    }
    let num: Vec<f64> = num.into_iter().skip_while(|x| *x == 0.0).collect();
    if num.is_empty() {
        return Err(ctx.err(
            &format!("{field}.num"),
            "is zero or empty",
            "give a non-zero numerator, highest power first",
        ));
    }
    if num.len() > den.len() || (strictly && num.len() == den.len()) {
        return Err(ctx.err(
            &format!("{field}.num"),
            format!(
                "numerator degree {} with denominator degree {}: the model must be {}",
                num.len() - 1,
                den.len() - 1,
                if strictly { "strictly proper" } else { "proper" }
            ),
            if strictly {
                "a colored-noise shaping filter is strictly proper; put its white (feed-through) part into `r`"
            } else {
                "a realizable model has len(num) <= len(den) (after leading zeros)"
            },
        ));
    }
    Ok(RationalSpec { num, den })
}

pub(super) fn complementary(
    ctx: &Ctx<'_>,
    f: &RawFilter,
    fs: f64,
    ni: usize,
    no: usize,
) -> Result<FilterKind> {
    let k = "complementary";
    if ni != 2 {
        return Err(ctx.err(
            "input",
            format!("a `complementary` filter has two inputs (the slow sensor, then the fast one) but the spec declares {ni} ([[input]])"),
            "declare the low-passed (slow) sensor first, then the high-passed (fast) one",
        ));
    }
    if no != 1 {
        return Err(ctx.err(
            "output",
            format!(
                "a `complementary` filter has one output but the spec declares {no} ([[output]])"
            ),
            "declare one [[output]], the fused estimate",
        ));
    }
    let fc = positive(
        ctx,
        "filter.crossover_hz",
        *require(ctx, "filter.crossover_hz", &f.crossover_hz, k)?,
        "give the crossover frequency in Hz",
    )?;
    if fc >= fs / 2.0 {
        return Err(ctx.err(
            "filter.crossover_hz",
            format!("{fc} Hz is not below the Nyquist frequency {} Hz", fs / 2.0),
            "the crossover must lie in (0, sample_rate_hz / 2)",
        ));
    }
    let method = require(ctx, "filter.method", &f.method, k)?;
    let forbid = |name: &str, present: bool, m: &str| -> Result<()> {
        if present {
            Err(ctx.err(
                &format!("filter.{name}"),
                format!("`{name}` does not belong to method = \"{m}\""),
                "iir takes `order`; fir takes `taps` and `transition_hz`",
            ))
        } else {
            Ok(())
        }
    };
    let method = match method.as_str() {
        "iir" => {
            forbid("taps", f.taps.is_some(), "iir")?;
            forbid("transition_hz", f.transition_hz.is_some(), "iir")?;
            let order = *require(ctx, "filter.order", &f.order, k)?;
            if !(order == 1 || order == 2) {
                return Err(ctx.err(
                    "filter.order",
                    format!("is {order}; a complementary IIR filter has order 1 or 2"),
                    "use order = 1 or order = 2",
                ));
            }
            ComplementaryMethod::Iir {
                order: order as u32,
            }
        }
        "fir" => {
            forbid("order", f.order.is_some(), "fir")?;
            let taps = match require(ctx, "filter.taps", &f.taps, k)? {
                RawTaps::Count(n) => *n,
                RawTaps::List(_) => {
                    return Err(ctx.err(
                        "filter.taps",
                        "is a list; a complementary FIR takes the number of taps",
                        "write taps = 61 (odd): qforge designs the taps",
                    ))
                }
            };
            if !(taps.fract() == 0.0 && (3.0..=100_001.0).contains(&taps) && taps % 2.0 == 1.0) {
                return Err(ctx.err(
                    "filter.taps",
                    format!("is {taps}; a complementary FIR needs an odd number of taps >= 3"),
                    "an odd length gives an integer group delay (taps - 1)/2, so that the high-pass is delay minus low-pass",
                ));
            }
            let tw = positive(
                ctx,
                "filter.transition_hz",
                *require(ctx, "filter.transition_hz", &f.transition_hz, k)?,
                "give the transition band width in Hz",
            )?;
            if fc - tw / 2.0 <= 0.0 || fc + tw / 2.0 >= fs / 2.0 {
                return Err(ctx.err(
                    "filter.transition_hz",
                    format!(
                        "the transition band {} .. {} Hz (crossover +- transition_hz / 2) does not fit in (0, {} Hz)",
                        fc - tw / 2.0,
                        fc + tw / 2.0,
                        fs / 2.0
                    ),
                    "make the transition band narrower than twice the crossover and keep it below Nyquist",
                ));
            }
            ComplementaryMethod::Fir {
                taps: taps as usize,
                transition_hz: tw,
            }
        }
        o => {
            return Err(ctx.err(
                "filter.method",
                format!("`{o}` is not a complementary method"),
                "use method = \"iir\" (order 1 or 2) or \"fir\" (Parks-McClellan)",
            ))
        }
    };
    Ok(FilterKind::Complementary(ComplementarySpec {
        crossover_hz: fc,
        method,
    }))
}

pub(super) fn inverse(ctx: &Ctx<'_>, f: &RawFilter, time: Time) -> Result<FilterKind> {
    if time != Time::Continuous {
        return Err(ctx.err(
            "filter.time",
            "an `inverse` compensator is designed from a continuous model G(s)",
            "remove `time` (it is continuous) and give `discretization`",
        ));
    }
    let model = rational(
        ctx,
        "filter.model",
        require(ctx, "filter.model", &f.model, "inverse")?,
        false,
    )?;
    let bandwidth_hz = positive(
        ctx,
        "filter.bandwidth_hz",
        *require(ctx, "filter.bandwidth_hz", &f.bandwidth_hz, "inverse")?,
        "give the bandwidth of the added poles in Hz",
    )?;
    let dc = match f.dc.as_deref() {
        None | Some("unity") => InverseDc::Unity,
        Some("loop") => InverseDc::Loop,
        Some(o) => {
            return Err(ctx.err(
                "filter.dc",
                format!("`{o}` is not a DC relation"),
                "use dc = \"unity\" (F(0) G(0) = 1, default) or \"loop\" (the thesis' G4: F G = G/(1 + G) at DC)",
            ))
        }
    };
    Ok(FilterKind::Inverse(InverseSpec {
        model,
        bandwidth_hz,
        dc,
    }))
}

/// Wraps a plain Kalman description into its variant when `variant` or `noise_model` is
/// given.
pub(super) fn kalman_ext(ctx: &Ctx<'_>, f: &RawFilter, base: FilterKind) -> Result<FilterKind> {
    let FilterKind::Kalman(base) = base else {
        return Ok(base);
    };
    let weighted = match f.variant.as_deref() {
        None | Some("standard") => false,
        Some("weighted") => true,
        Some(o) => {
            return Err(ctx.err(
                "filter.variant",
                format!("`{o}` is not a Kalman variant"),
                "use variant = \"standard\" (default, one MISO filter) or \"weighted\" (one filter per sensor, inverse-variance weighted)",
            ))
        }
    };
    let p = base.c.nrows();
    if weighted {
        if let Covariance::Matrix(r) = &base.r {
            for i in 0..p {
                for j in 0..p {
                    if i != j && r[(i, j)] != 0.0 {
                        return Err(ctx.err(
                            &format!("filter.r[{i}][{j}]"),
                            format!("is {}; the weighted variant runs one filter per sensor and needs independent (diagonal) measurement noise", r[(i, j)]),
                            "use a diagonal r, or the standard (MISO) variant for correlated noise",
                        ));
                    }
                }
            }
        }
    }
    let noise_models = match &f.noise_model {
        None => Vec::new(),
        Some(list) => {
            if list.len() != p {
                return Err(ctx.err(
                    "filter.noise_model",
                    format!(
                        "has {} but c has {} (one noise model per measurement)",
                        plural(list.len(), "entry", "entries"),
                        plural(p, "row", "rows")
                    ),
                    "give one [[filter.noise_model]] per row of c, in order",
                ));
            }
            let mut out = Vec::with_capacity(p);
            for (i, m) in list.iter().enumerate() {
                out.push(NoiseModelSpec {
                    shape: rational(
                        ctx,
                        &format!("filter.noise_model[{i}].shape"),
                        &m.shape,
                        true,
                    )?,
                });
            }
            out
        }
    };
    for (i, m) in noise_models.iter().enumerate() {
        for (j, x) in m.shape.num.iter().chain(&m.shape.den).enumerate() {
            finite(ctx, &format!("filter.noise_model[{i}].shape[{j}]"), *x)?;
        }
    }
    if !weighted && noise_models.is_empty() {
        return Ok(FilterKind::Kalman(base));
    }
    Ok(FilterKind::KalmanExt(KalmanExtSpec {
        base,
        weighted,
        noise_models,
    }))
}
