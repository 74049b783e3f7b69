//! Complementary fusion filters (`type = "complementary"`, thesis section 3.2).
//!
//! The slow sensor is low-passed, the fast one high-passed with the complementary filter,
//! and the two are summed. Both methods are realized as
//! `x_hat = HP-delay(y_fast) + LP(y_slow - y_fast)`, so `LP + HP` is exactly one (IIR) or a
//! pure delay of `(taps - 1)/2` samples (FIR) by construction, in float and in the
//! quantized datapath alike (only the split of the feed-through `D = [d, 1 - d]` of the IIR
//! is quantized per path).
//!
//! - IIR: order 1 `LP = w/(s + w)`, order 2 `LP = (2 w s + w^2)/(s + w)^2`,
//!   `w = 2 pi crossover_hz`, Tustin-discretized prewarped at the crossover.
//! - FIR: a linear-phase equiripple low-pass by Parks-McClellan (`pm-remez`), pass band
//!   up to `crossover - transition/2`, stop band from `crossover + transition/2`, equal
//!   weights; a ripple above the usual limit ([`USABLE_RIPPLE`]) is built with a warning.

use crate::error::Result;
use crate::math::c2d::{c2d_tustin, prewarp_period, tf_to_ss};
use crate::math::lti::StateSpace;
use crate::spec::{ComplementaryMethod, ComplementarySpec, Spec};
use nalgebra::{Complex, DMatrix};
use std::f64::consts::PI;

/// Largest usable FIR ripple: pass-band deviation <= 1 % and stop-band gain <= -40 dB
/// (equal weights, so both ripples equal the design's weighted error).
pub const USABLE_RIPPLE: f64 = 0.01;

/// Longest FIR the "taps needed" search designs.
pub const MAX_SEARCH_TAPS: usize = 8001;

/// An equiripple low-pass design.
#[derive(Debug, Clone, PartialEq)]
pub struct LowPass {
    /// Taps `h[0..N]` (symmetric).
    pub taps: Vec<f64>,
    /// Pass- and stop-band ripple (maximum deviation), linear.
    pub ripple: f64,
}

/// The continuous low-pass `(num, den)` of an IIR complementary filter.
pub fn iir_lowpass(order: u32, w: f64) -> (Vec<f64>, Vec<f64>) {
    if order == 1 {
        (vec![w], vec![1.0, w])
    } else {
        (vec![2.0 * w, w * w], vec![1.0, 2.0 * w, w * w])
    }
}

/// The continuous high-pass `(num, den)` of an IIR complementary filter (`1 - LP`).
pub fn iir_highpass(order: u32, w: f64) -> (Vec<f64>, Vec<f64>) {
    if order == 1 {
        (vec![1.0, 0.0], vec![1.0, w])
    } else {
        (vec![1.0, 0.0, 0.0], vec![1.0, 2.0 * w, w * w])
    }
}

/// Designs the equiripple linear-phase low-pass (normalized band edges in cycles/sample).
pub fn remez_lowpass(
    taps: usize,
    f_pass: f64,
    f_stop: f64,
) -> std::result::Result<LowPass, String> {
    use pm_remez::{constant, pm_parameters, pm_remez, BandSetting};
    let bands = [
        BandSetting::new(0.0, f_pass, constant(1.0)).map_err(|e| e.to_string())?,
        BandSetting::new(f_stop, 0.5, constant(0.0)).map_err(|e| e.to_string())?,
    ];
    let params = pm_parameters(taps, &bands).map_err(|e| e.to_string())?;
    let d = pm_remez(&params).map_err(|e| format!("Parks-McClellan failed: {e}"))?;
    Ok(LowPass {
        taps: d.impulse_response,
        ripple: d.weighted_error.abs(),
    })
}

/// Kaiser's length estimate for an equiripple low-pass with ripples `dp`, `ds` and a
/// normalized transition width `df`: `N = (-20 log10 sqrt(dp ds) - 13) / (14.6 df) + 1`,
/// rounded up to odd.
pub fn kaiser_taps(dp: f64, ds: f64, df: f64) -> usize {
    let n = ((-20.0 * (dp * ds).sqrt().log10() - 13.0) / (14.6 * df) + 1.0).ceil() as usize;
    n.max(3) | 1
}

/// The fewest odd taps whose design reaches [`USABLE_RIPPLE`], searched from the Kaiser
/// estimate (down while it holds, else up); `None` above [`MAX_SEARCH_TAPS`].
pub fn taps_needed(f_pass: f64, f_stop: f64) -> Option<usize> {
    let ok = |n: usize| remez_lowpass(n, f_pass, f_stop).is_ok_and(|d| d.ripple <= USABLE_RIPPLE);
    let mut n = kaiser_taps(USABLE_RIPPLE, USABLE_RIPPLE, f_stop - f_pass).min(MAX_SEARCH_TAPS);
    if ok(n) {
        while n > 3 && ok(n - 2) {
            n -= 2;
        }
        return Some(n);
    }
    // Up in growing steps, then bisect back (odd lengths).
    let mut lo = n;
    let mut step = 2;
    loop {
        let hi = lo + step;
        if hi > MAX_SEARCH_TAPS {
            return None;
        }
        if ok(hi) {
            let (mut a, mut b) = (lo, hi);
            while b - a > 2 {
                let mid = (a + (b - a) / 2) | 1;
                let mid = if mid >= b { b - 2 } else { mid };
                if ok(mid) {
                    b = mid;
                } else {
                    a = mid;
                }
            }
            return Some(b);
        }
        lo = hi;
        step *= 2;
    }
}

/// The discrete complementary filter of `spec`: inputs `[y_slow, y_fast]`, one output; and
/// the warnings of a choice qforge judges poor but builds (a FIR whose ripple exceeds
/// [`USABLE_RIPPLE`]: the user asked for these taps).
pub fn design(spec: &Spec, c: &ComplementarySpec) -> Result<(StateSpace, Vec<String>)> {
    let t = spec.sample_period();
    match c.method {
        ComplementaryMethod::Iir { order } => {
            let w = 2.0 * PI * c.crossover_hz;
            let (num, den) = iir_lowpass(order, w);
            let lp = tf_to_ss(&num, &den).map_err(|m| spec.error("filter", m, None))?;
            let lp = crate::math::continuous::ContinuousSs::from_matrices(lp);
            let t_eff = prewarp_period(c.crossover_hz, t)
                .map_err(|m| spec.error("filter.crossover_hz", m, None))?;
            let lp = c2d_tustin(&lp, t_eff).map_err(|e| {
                spec.error("filter", format!("Tustin discretization failed: {e}"), None)
            })?;
            Ok((fuse(&lp), Vec::new()))
        }
        ComplementaryMethod::Fir {
            taps,
            transition_hz,
        } => {
            let fs = spec.sample_rate_hz;
            let f_pass = (c.crossover_hz - transition_hz / 2.0) / fs;
            let f_stop = (c.crossover_hz + transition_hz / 2.0) / fs;
            let lp = remez_lowpass(taps, f_pass, f_stop)
                .map_err(|m| spec.error("filter.taps", m, None))?;
            if lp.ripple.is_nan() {
                return Err(spec.error(
                    "filter.taps",
                    format!("the equiripple design of {taps} taps did not converge"),
                    Some("change `taps` or `transition_hz`"),
                ));
            }
            let mut warnings = Vec::new();
            if lp.ripple > USABLE_RIPPLE {
                let need = match taps_needed(f_pass, f_stop) {
                    Some(n) => format!(
                        "it needs {n} taps (Kaiser estimate {})",
                        kaiser_taps(USABLE_RIPPLE, USABLE_RIPPLE, f_stop - f_pass)
                    ),
                    None => format!("it needs more than {MAX_SEARCH_TAPS} taps"),
                };
                warnings.push(format!(
                    "filter.taps: {taps} taps give the equiripple low-pass a ripple of {:.3} % ({:.1} dB stop band) for a {transition_hz} Hz transition band at {fs} Hz, above the usual {} % (-40 dB); {need}; built as asked (raise `taps`, widen `transition_hz`, or lower the sample rate)",
                    100.0 * lp.ripple,
                    20.0 * lp.ripple.log10(),
                    100.0 * USABLE_RIPPLE
                ));
            }
            Ok((fir_fused(&lp.taps), warnings))
        }
    }
}

/// `x_hat = y_fast + LP(y_slow - y_fast)` from a discrete SISO low-pass.
fn fuse(lp: &StateSpace) -> StateSpace {
    let n = lp.n_states();
    let mut b = DMatrix::zeros(n, 2);
    for i in 0..n {
        b[(i, 0)] = lp.b[(i, 0)];
        b[(i, 1)] = -lp.b[(i, 0)];
    }
    let d0 = lp.d[(0, 0)];
    StateSpace {
        a: lp.a.clone(),
        b,
        c: lp.c.clone(),
        d: DMatrix::from_row_slice(1, 2, &[d0, 1.0 - d0]),
    }
}

/// The FIR complementary filter: a delay line of `y_slow - y_fast` (`N - 1` states), a
/// delay line of `y_fast` (`(N - 1)/2` states), `x_hat = sum h_k (y_slow - y_fast)[k - i]
/// + y_fast[k - (N - 1)/2]`.
pub fn fir_fused(h: &[f64]) -> StateSpace {
    let nt = h.len();
    let nd = nt - 1;
    let delay = nd / 2;
    let n = nd + delay;
    let mut a = DMatrix::zeros(n, n);
    for i in 1..nd {
        a[(i, i - 1)] = 1.0;
    }
    for i in 1..delay {
        a[(nd + i, nd + i - 1)] = 1.0;
    }
    let mut b = DMatrix::zeros(n, 2);
    if nd > 0 {
        b[(0, 0)] = 1.0;
        b[(0, 1)] = -1.0;
    }
    let mut c = DMatrix::zeros(1, n);
    for j in 1..nt {
        c[(0, j - 1)] = h[j];
    }
    let mut d = DMatrix::from_row_slice(1, 2, &[h[0], -h[0]]);
    if delay > 0 {
        b[(nd, 1)] = 1.0;
        c[(0, n - 1)] = 1.0;
    } else {
        d[(0, 1)] += 1.0;
    }
    StateSpace { a, b, c, d }
}

/// The group delay (samples) that `LP + HP` should equal: 0 for IIR, `(taps - 1)/2` for FIR.
pub fn target_delay(c: &ComplementarySpec) -> usize {
    match c.method {
        ComplementaryMethod::Iir { .. } => 0,
        ComplementaryMethod::Fir { taps, .. } => (taps - 1) / 2,
    }
}

/// Frequencies of the complementarity-error grid over `[0, pi]`.
pub const ERROR_GRID: usize = 2048;

/// `max over w of |H_1(w) + H_2(w) - e^{-j w delay}|` of a two-input, one-output system
/// (`H_1` from the slow input, `H_2` from the fast one), on [`ERROR_GRID`] + 1 frequencies
/// from 0 to Nyquist (the sum's impulse response, summed until a block of 4096 samples is
/// below 1e-300 relative, at most 2^18 samples).
pub fn complementarity_error(ss: &StateSpace, delay: usize) -> f64 {
    let b = ss.b.column(0) + ss.b.column(1);
    let d = ss.d[(0, 0)] + ss.d[(0, 1)];
    let mut e = vec![d];
    let mut x = b.clone_owned();
    let peak = |v: &[f64]| v.iter().fold(0.0f64, |m, y| m.max(y.abs()));
    let n = ss.n_states();
    let max_len = 1usize << 18;
    while e.len() < max_len {
        let start = e.len();
        for _ in 0..4096 {
            e.push((&ss.c * &x)[(0, 0)]);
            x = &ss.a * x;
        }
        let block = peak(&e[start..]);
        if x.amax() == 0.0 || (e.len() > n + 1 && block <= 1e-17 * peak(&e[..start]).max(1e-300)) {
            break;
        }
    }
    while e.len() > 1 && e[e.len() - 1] == 0.0 {
        e.pop();
    }
    if e.len() <= delay {
        e.resize(delay + 1, 0.0);
    }
    e[delay] -= 1.0;
    let mut worst = 0.0f64;
    for k in 0..=ERROR_GRID {
        let w = PI * k as f64 / ERROR_GRID as f64;
        let step = Complex::new(0.0, -w).exp();
        let mut z = Complex::new(1.0, 0.0);
        let mut acc = Complex::new(0.0, 0.0);
        for v in &e {
            acc += z * *v;
            z *= step;
        }
        worst = worst.max(acc.norm());
    }
    worst
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fir_fused_sums_to_a_delay() {
        let h = [0.1, 0.2, 0.4, 0.2, 0.1];
        let ss = fir_fused(&h);
        assert_eq!(ss.n_states(), 6);
        let ir = ss.impulse_response(8);
        for (k, m) in ir.iter().enumerate() {
            let lp = if k < 5 { h[k] } else { 0.0 };
            assert_eq!(m[(0, 0)], lp, "LP sample {k}");
            let hp = if k == 2 { 1.0 - lp } else { -lp };
            assert!((m[(0, 1)] - hp).abs() < 1e-15, "HP sample {k}");
        }
        assert!(complementarity_error(&ss, 2) < 1e-15);
        assert!((complementarity_error(&ss, 1) - 2.0).abs() < 1e-3);
    }

    #[test]
    fn taps_needed_matches_a_direct_search() {
        let (fp, fs) = (0.1, 0.15);
        let n = taps_needed(fp, fs).unwrap();
        assert!(remez_lowpass(n, fp, fs).unwrap().ripple <= USABLE_RIPPLE);
        assert!(remez_lowpass(n - 2, fp, fs).unwrap().ripple > USABLE_RIPPLE);
        let k = kaiser_taps(USABLE_RIPPLE, USABLE_RIPPLE, fs - fp);
        assert!(
            (n as f64 - k as f64).abs() <= 0.25 * k as f64,
            "{n} vs Kaiser {k}"
        );
    }
}
