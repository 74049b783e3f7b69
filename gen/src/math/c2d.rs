//! Continuous-to-discrete and form conversions of state-space systems: ZOH and Tustin
//! (with prewarping), transfer function / zpk / SOS / FIR to state space, and series
//! connection. Inputs are plain polynomials, roots and matrices, never a spec.

use crate::math::continuous::ContinuousSs;
use crate::math::linalg::{self, LinalgError};
use crate::math::lti::StateSpace;
use nalgebra::DMatrix;

type Complex = nalgebra::Complex<f64>;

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

/// `e^x - 1` of a complex `x`, accurate for small `|x|` (no cancellation):
/// `e^(a + ib) - 1 = expm1(a) cos b - 2 sin^2(b/2) + i e^a sin b`.
pub fn expm1_complex(x: Complex) -> Complex {
    let (sb, cb) = x.im.sin_cos();
    let h = (0.5 * x.im).sin();
    Complex::new(x.re.exp_m1() * cb - 2.0 * h * h, x.re.exp() * sb)
}

/// `(e^x - 1) / x` of a complex `x` (1 at `x = 0`), accurate for small `|x|`: the ZOH input
/// gain of a continuous mode `p` over `T` is `T φ(p T)`.
pub fn phi1(x: Complex) -> Complex {
    if x.norm() < 1e-8 {
        // Taylor: 1 + x/2 + x^2/6 (the next term is below 1e-25).
        Complex::new(1.0, 0.0) + x / 2.0 + x * x / 6.0
    } else {
        expm1_complex(x) / x
    }
}

/// The ZOH of a continuous mode `r / (s - p)` over `t` seconds, exactly per mode: the
/// discrete mode `r T φ(p T) / (z - e^(p T))`; returns `(e^(p T), e^(p T) - 1, r T φ(p T))`,
/// the second accurate to full relative precision (a pole near z = 1 has it tiny).
pub fn zoh_mode(p: Complex, r: Complex, t: f64) -> (Complex, Complex, Complex) {
    let x = p * t;
    let em1 = expm1_complex(x);
    (em1 + Complex::new(1.0, 0.0), em1, r * phi1(x) * t)
}

/// Exact zero-order-hold discretization over `t` seconds (`C`, `D` unchanged).
pub fn c2d_zoh(ss: &ContinuousSs, t: f64) -> std::result::Result<StateSpace, LinalgError> {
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
pub fn c2d_tustin(ss: &ContinuousSs, t: f64) -> std::result::Result<StateSpace, LinalgError> {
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
