//! Model-inversion compensators (`type = "inverse"`, thesis section 3.1).
//!
//! From a minimum-phase sensor model `G(s) = N(s)/D(s)` (degrees `m <= n`, relative degree
//! `r = n - m`) the compensator is `F(s) = D(s) / (N(s) Q(s))`: the inverse `1/G` with `r`
//! added poles, the roots of `Q`, so that it is proper. `w_b = 2 pi bandwidth_hz`:
//!
//! - `dc = "unity"`: `Q(s) = (1 + s/w_b)^r`: `r` real poles at `-w_b`, `F(0) G(0) = 1`.
//! - `dc = "loop"` (the thesis' G4): `F` keeps the DC and high-frequency gains of
//!   `G3 = 1/(1 + G)` (`F(0) G(0) = G(0)/(1 + G(0))`, `F(inf) = 1` for `m < n`) with its
//!   poles moved: `Q(s) = k ((s + w_b)^r + g)`, `k = d_n / n_m` (leading coefficients),
//!   `g = Q(0)/k - w_b^r`, `Q(0) = 1 + D(0)/N(0)`. For `r = 2` (G1 of eq. 3.3) the pair is
//!   `-w_b +- j sqrt(g)`: with `w_b = 100 w0` this is exactly G4 (eq. 3.5 moved to
//!   `w0 (-100 +- 1i)`).
//!
//! A model with a zero in the closed right half plane (non-minimum phase, or a zero on the
//! imaginary axis) has no stable inverse and is rejected at `filter.model.num`.

use crate::error::Result;
use crate::math::c2d::tf_to_ss;
use crate::math::lti::StateSpace;
use crate::reference::discretize::discretize_spec;
use crate::spec::{InverseDc, InverseSpec, Spec};
use nalgebra::Complex;
use std::f64::consts::PI;

/// Product of two polynomials (descending powers).
pub fn conv(p: &[f64], q: &[f64]) -> Vec<f64> {
    let mut r = vec![0.0; p.len() + q.len() - 1];
    for (i, a) in p.iter().enumerate() {
        for (j, b) in q.iter().enumerate() {
            r[i + j] += a * b;
        }
    }
    r
}

/// Roots of a polynomial (descending powers, leading coefficient non-zero), each as often
/// as it occurs ([`crate::math::roots::poly_roots`]).
pub fn roots(p: &[f64]) -> std::result::Result<Vec<Complex<f64>>, String> {
    if p.len() < 2 {
        return Ok(Vec::new());
    }
    crate::math::roots::poly_roots(p).map(|r| r.flat())
}

/// `(s + w)^r`, descending powers.
fn shifted_power(w: f64, r: usize) -> Vec<f64> {
    (0..r).fold(vec![1.0], |acc, _| conv(&acc, &[1.0, w]))
}

/// The continuous compensator `F(s) = (num, den)`; errors are `(field, message)`.
pub fn compensator(
    inv: &InverseSpec,
) -> std::result::Result<(Vec<f64>, Vec<f64>), (String, String)> {
    let (num, den) = (&inv.model.num, &inv.model.den);
    let (m, n) = (num.len() - 1, den.len() - 1);
    let field = |f: &str| format!("filter.model.{f}");
    // Minimum phase: every zero strictly in the left half plane.
    let zeros = roots(num).map_err(|e| {
        (
            field("num"),
            format!("the zeros of G cannot be computed: {e}"),
        )
    })?;
    let scale = zeros.iter().fold(1.0f64, |a, z| a.max(z.norm()));
    if let Some(z) = zeros.iter().find(|z| z.re >= -1e-12 * scale) {
        return Err((
            field("num"),
            format!(
                "G(s) is not minimum phase: it has a zero at s = {:.6e}{:+.6e}i (Re >= 0), so 1/G(s) is unstable; zeros of G: [{}]",
                z.re,
                z.im,
                zeros.iter().map(|z| format!("{:.4e}{:+.4e}i", z.re, z.im)).collect::<Vec<_>>().join(", ")
            ),
        ));
    }
    let r = n - m;
    let wb = 2.0 * PI * inv.bandwidth_hz;
    let q: Vec<f64> = match (r, inv.dc) {
        (0, _) => vec![1.0],
        (_, InverseDc::Unity) => shifted_power(wb, r)
            .iter()
            .map(|c| c / wb.powi(r as i32))
            .collect(),
        (_, InverseDc::Loop) => {
            let (n0, d0) = (num[m], den[n]);
            let q0 = 1.0 + d0 / n0;
            let k = den[0] / num[0];
            let mut q = shifted_power(wb, r);
            q[r] += q0 / k - wb.powi(r as i32);
            q.iter().map(|c| c * k).collect()
        }
    };
    let qroots = roots(&q).map_err(|e| (field("den"), e))?;
    if let Some(p) = qroots.iter().find(|p| p.re >= 0.0) {
        return Err((
            "filter.bandwidth_hz".into(),
            format!(
                "the added poles are not stable (one at s = {:.4e}{:+.4e}i): with dc = \"loop\" and relative degree {r} the DC relation moves them into the right half plane",
                p.re, p.im
            ),
        ));
    }
    Ok((den.clone(), conv(num, &q)))
}

/// The discrete compensator of `spec` (discretized as `spec.filter.discretization` says).
pub fn design(spec: &Spec, inv: &InverseSpec) -> Result<StateSpace> {
    let (num, den) = compensator(inv).map_err(|(f, m)| {
        spec.error(
            &f,
            m,
            Some("model inversion needs a minimum-phase model; compensate a non-minimum-phase sensor another way (e.g. a fusion filter)"),
        )
    })?;
    let ss = tf_to_ss(&num, &den).map_err(|m| spec.error("filter.model", m, None))?;
    discretize_spec(spec, ss)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::spec::RationalSpec;

    #[test]
    fn unity_inverse_of_a_first_order_sensor() {
        // G = 10/(s + 5): F = (s + 5)/(10 (1 + s/w)).
        let inv = InverseSpec {
            model: RationalSpec {
                num: vec![10.0],
                den: vec![1.0, 5.0],
            },
            bandwidth_hz: 100.0,
            dc: InverseDc::Unity,
        };
        let (num, den) = compensator(&inv).unwrap();
        let w = 2.0 * PI * 100.0;
        assert_eq!(num, vec![1.0, 5.0]);
        assert!((den[0] - 10.0 / w).abs() < 1e-15 && (den[1] - 10.0).abs() < 1e-12);
    }

    #[test]
    fn right_half_plane_zero_is_rejected() {
        let inv = InverseSpec {
            model: RationalSpec {
                num: vec![-1.0, 2.0],
                den: vec![1.0, 3.0, 1.0],
            },
            bandwidth_hz: 100.0,
            dc: InverseDc::Unity,
        };
        let (f, m) = compensator(&inv).unwrap_err();
        assert_eq!(f, "filter.model.num");
        assert!(
            m.contains("not minimum phase") && m.contains("2.000000e0"),
            "{m}"
        );
    }
}
