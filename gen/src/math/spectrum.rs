//! Welch spectral estimates: the one Welch PSD and Hann window of qforge (the error PSD of
//! a design report and `qforge analyze` both use it).
//!
//! Periodic Hann window, one-sided, in units²/Hz, each segment's mean removed, normalized
//! by the window power `U = Σ w²` so that `Σ_k P_k Δf` equals the window-weighted mean
//! square of the segment (Parseval). FFTs by rustfft.

use rustfft::num_complex::Complex64;
use rustfft::FftPlanner;
use serde::Serialize;

/// Segment length of the thesis' PSD estimates (fig. 3.26).
pub const DEFAULT_SEGMENT: usize = 1000;
/// Averages of the thesis' PSD estimates.
pub const DEFAULT_AVERAGES: usize = 40;
/// Segment overlap (fraction of a segment).
pub const DEFAULT_OVERLAP: f64 = 0.5;
/// Welch settings.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct WelchOptions {
    /// Samples per segment.
    pub segment: usize,
    /// Segments averaged (at most; fewer when the data is shorter, with a note).
    pub averages: usize,
    /// Overlap of consecutive segments, a fraction in `[0, 1)`.
    pub overlap: f64,
}

impl Default for WelchOptions {
    fn default() -> Self {
        WelchOptions {
            segment: DEFAULT_SEGMENT,
            averages: DEFAULT_AVERAGES,
            overlap: DEFAULT_OVERLAP,
        }
    }
}

impl WelchOptions {
    /// Samples between the starts of consecutive segments (at least 1).
    pub fn step(&self) -> usize {
        let ov = (self.overlap * self.segment as f64).round() as usize;
        self.segment.saturating_sub(ov).max(1)
    }

    /// Segments that fit in `n` samples (0 when `n < segment`).
    pub fn available(&self, n: usize) -> usize {
        if n < self.segment || self.segment == 0 {
            0
        } else {
            (n - self.segment) / self.step() + 1
        }
    }

    /// Samples needed for `averages` segments.
    pub fn samples_needed(&self) -> usize {
        self.segment + (self.averages.max(1) - 1) * self.step()
    }

    /// Checks the settings (segment of at least 4 samples, at least one average, overlap
    /// in `[0, 1)`); the error says which is off.
    pub fn validate(&self) -> std::result::Result<(), String> {
        if self.segment < 4 {
            return Err(format!(
                "segment length {} is too short (at least 4 samples)",
                self.segment
            ));
        }
        if self.averages == 0 {
            return Err("averages must be at least 1".into());
        }
        if !(0.0..1.0).contains(&self.overlap) {
            return Err(format!(
                "overlap {} is not a fraction in [0, 1)",
                self.overlap
            ));
        }
        Ok(())
    }
}

/// A one-sided spectrum estimate on the bins `f_k = k fs / L`, `k = 0..=L/2`.
#[derive(Debug, Clone, PartialEq)]
pub struct Spectrum<T> {
    /// Bin frequencies in Hz.
    pub freq: Vec<f64>,
    /// The estimate per bin (units²/Hz for a PSD).
    pub value: Vec<T>,
    /// Bin spacing `fs / L` in Hz.
    pub df: f64,
    /// Segments averaged.
    pub segments: usize,
    /// Set when fewer segments than asked for were available.
    pub note: Option<String>,
}

/// A real PSD estimate.
pub type Psd = Spectrum<f64>;

/// The periodic (DFT-even) Hann window of length `n`.
pub fn hann(n: usize) -> Vec<f64> {
    (0..n)
        .map(|i| 0.5 - 0.5 * (2.0 * std::f64::consts::PI * i as f64 / n as f64).cos())
        .collect()
}

/// Averaged one-sided cross spectrum `P_xy = 2 conj(X) Y / (fs U)` (the DC and Nyquist
/// bins not doubled) of the mean-removed, Hann-windowed segments. `x == y` gives the PSD.
pub fn cross_spectrum(
    x: &[f64],
    y: &[f64],
    rate: f64,
    opt: &WelchOptions,
) -> std::result::Result<Spectrum<Complex64>, String> {
    opt.validate()?;
    if !(rate > 0.0 && rate.is_finite()) {
        return Err(format!("sample rate {rate} Hz is not positive"));
    }
    let n = x.len().min(y.len());
    let l = opt.segment;
    let avail = opt.available(n);
    if avail == 0 {
        return Err(format!(
            "{n} samples are too short for one {l}-sample segment"
        ));
    }
    let k = avail.min(opt.averages);
    let note = (avail < opt.averages).then(|| {
        format!(
            "{n} samples hold only {avail} segments of {l} at {:.0} % overlap ({} needed for {}): averaged {avail}",
            opt.overlap * 100.0,
            opt.samples_needed(),
            opt.averages
        )
    });
    let w = hann(l);
    let u: f64 = w.iter().map(|v| v * v).sum();
    let fft = FftPlanner::<f64>::new().plan_fft_forward(l);
    let bins = l / 2 + 1;
    let mut acc = vec![Complex64::new(0.0, 0.0); bins];
    let same = std::ptr::eq(x, y);
    let mut bx = vec![Complex64::new(0.0, 0.0); l];
    let mut by = vec![Complex64::new(0.0, 0.0); l];
    let windowed = |s: &[f64], buf: &mut Vec<Complex64>| {
        let mean = s.iter().sum::<f64>() / l as f64;
        for (i, b) in buf.iter_mut().enumerate() {
            *b = Complex64::new((s[i] - mean) * w[i], 0.0);
        }
    };
    for seg in 0..k {
        let start = seg * opt.step();
        windowed(&x[start..start + l], &mut bx);
        fft.process(&mut bx);
        if same {
            for (a, v) in acc.iter_mut().zip(&bx) {
                *a += v.conj() * v;
            }
        } else {
            windowed(&y[start..start + l], &mut by);
            fft.process(&mut by);
            for ((a, vx), vy) in acc.iter_mut().zip(&bx).zip(&by) {
                *a += vx.conj() * vy;
            }
        }
    }
    let scale = 1.0 / (rate * u * k as f64);
    let value: Vec<Complex64> = acc
        .iter()
        .enumerate()
        .map(|(i, a)| {
            let one_sided = if i == 0 || (l.is_multiple_of(2) && i == l / 2) {
                1.0
            } else {
                2.0
            };
            a * (scale * one_sided)
        })
        .collect();
    let df = rate / l as f64;
    Ok(Spectrum {
        freq: (0..bins).map(|i| i as f64 * df).collect(),
        value,
        df,
        segments: k,
        note,
    })
}

/// Welch PSD of `x` sampled at `rate` Hz, one-sided, units²/Hz.
pub fn welch(x: &[f64], rate: f64, opt: &WelchOptions) -> std::result::Result<Psd, String> {
    let s = cross_spectrum(x, x, rate, opt)?;
    Ok(Spectrum {
        freq: s.freq,
        value: s.value.iter().map(|c| c.re).collect(),
        df: s.df,
        segments: s.segments,
        note: s.note,
    })
}
