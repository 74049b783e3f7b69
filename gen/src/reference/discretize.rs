//! Discretization of a continuous spec's state space as its `filter.discretization` asks,
//! with errors located at the spec's fields.

use crate::error::Result;
use crate::math::c2d::{c2d_tustin, c2d_zoh, prewarp_period};
use crate::math::continuous::ContinuousSs;
use crate::math::lti::StateSpace;
use crate::spec::{Discretization, Spec, Time};

/// `ss` is the spec's filter in its own time domain (`filter.time`): returned as is when
/// discrete, read as a [`ContinuousSs`] and discretized when continuous.
pub(crate) fn discretize_spec(spec: &Spec, ss: StateSpace) -> Result<StateSpace> {
    if spec.filter.time == Time::Discrete {
        return Ok(ss);
    }
    continuous_to_discrete(spec, &ContinuousSs::from_matrices(ss))
}

/// A continuous system discretized as `filter.discretization` asks.
pub(crate) fn continuous_to_discrete(spec: &Spec, ss: &ContinuousSs) -> Result<StateSpace> {
    match (spec.filter.time, spec.filter.discretization) {
        (Time::Discrete, _) => Err(crate::error::Error::Internal(
            "a continuous system for a discrete spec".into(),
        )),
        (Time::Continuous, None) => Err(spec.error(
            "filter.discretization",
            "a continuous filter needs a discretization",
            Some("add `discretization = \"tustin\"` or `\"zoh\"`"),
        )),
        (Time::Continuous, Some(Discretization::Zoh)) => {
            c2d_zoh(ss, spec.sample_period()).map_err(|e| {
                spec.error(
                    "filter.discretization",
                    format!("ZOH discretization failed: {e}"),
                    None,
                )
            })
        }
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
            c2d_tustin(ss, t_eff).map_err(|e| {
                spec.error(
                    "filter.discretization",
                    format!("Tustin discretization failed: {e}"),
                    None,
                )
            })
        }
    }
}
