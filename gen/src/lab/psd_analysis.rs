//! `qforge analyze`: the measures of the thesis' chapter 1 on recorded or simulated signals.
//!
//! - Welch power spectral density ([`crate::math::spectrum`], qforge's one Welch): periodic
//!   Hann window, one-sided, in units²/Hz, each segment's mean removed, normalized by the
//!   window power `U = Σ w²` so that `Σ_k P_k Δf` equals the window-weighted mean square of
//!   the segment (Parseval). Defaults as the thesis (fig. 3.26): 1000-sample segments, 40
//!   averages, 50 % overlap.
//! - Cumulative noise (1.12-1.15): `p(F) = Σ_{f_i ≤ F} P_i Δf`, the RMS noise `sqrt(p(F))`,
//!   the resolution `sqrt(p(F)) / S` and the ±3σ resolution `6 sqrt(p(F)) / S`.
//! - SNR at a test tone (3.53): `10 log10(p_signal / p_noise)`.
//! - The variability of a measured transfer function over a band (1.24):
//!   `Δ(F) = 20 log10(‖G‖∞ ‖G⁻¹‖∞)` on `F`, from the cross-spectral estimate
//!   `H = P_xy / P_xx`.

use crate::error::{Error, Result};
use crate::report::plots::{loglog, Series};
use crate::util::csvio::{data_err, format_g17, write_atomic};
pub use crate::util::csvio::{read_columns, Columns};
use rustfft::num_complex::Complex64;
use serde::Serialize;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

/// Half width in bins of the band counted as a tone (Hann: main lobe ±2 bins, one more
/// for an off-bin tone). Leakage further out (Hann side lobes, -31 dB and falling) counts
/// as noise, so the SNR is meaningful up to about 50 dB.
pub const TONE_HALF_WIDTH_BINS: usize = 3;

pub use crate::math::spectrum::{
    cross_spectrum, hann, welch, Psd, Spectrum, WelchOptions, DEFAULT_AVERAGES, DEFAULT_OVERLAP,
    DEFAULT_SEGMENT,
};

impl Psd {
    /// Cumulative noise power `p(F_k) = Σ_{i ≤ k} P_i Δf` (1.12, 1.15), per bin.
    pub fn cumulative_power(&self) -> Vec<f64> {
        let mut acc = 0.0;
        self.value
            .iter()
            .map(|p| {
                acc += p * self.df;
                acc
            })
            .collect()
    }

    /// Noise power in the band `[lo, hi]` Hz: the bins whose frequency lies in it.
    pub fn band_power(&self, lo: f64, hi: f64) -> f64 {
        self.freq
            .iter()
            .zip(&self.value)
            .filter(|(f, _)| **f >= lo && **f <= hi)
            .map(|(_, p)| p * self.df)
            .sum()
    }

    /// Resolution over `[lo, hi]` for the sensitivity `s` (signal units per metre).
    pub fn band_resolution(&self, lo: f64, hi: f64, s: f64) -> Resolution {
        Resolution::from_power(self.band_power(lo, hi), s)
    }

    /// The resolution from DC up to each bin (bandwidth = the bin frequency), from bin 1 on.
    pub fn resolution_curve(&self, s: f64) -> Vec<(f64, Resolution)> {
        self.freq
            .iter()
            .zip(self.cumulative_power())
            .skip(1)
            .map(|(f, p)| (*f, Resolution::from_power(p, s)))
            .collect()
    }

    /// SNR at a test tone (3.53): the tone's power is the PSD over its main lobe
    /// (±[`TONE_HALF_WIDTH_BINS`] bins around the nearest bin) less the noise density
    /// there; the noise is the rest of `[lo, hi]` (default: the whole spectrum).
    pub fn snr_at(
        &self,
        tone_hz: f64,
        band: Option<(f64, f64)>,
    ) -> std::result::Result<Snr, String> {
        let nyq = *self.freq.last().unwrap_or(&0.0);
        if !(tone_hz > 0.0 && tone_hz < nyq) {
            return Err(format!(
                "test tone {tone_hz} Hz is not in (0, Nyquist = {nyq} Hz)"
            ));
        }
        let (lo, hi) = band.unwrap_or((0.0, nyq));
        let k0 = (tone_hz / self.df).round() as usize;
        let ka = k0.saturating_sub(TONE_HALF_WIDTH_BINS);
        let kb = (k0 + TONE_HALF_WIDTH_BINS).min(self.value.len() - 1);
        let mut noise = 0.0;
        let mut noise_bins = 0usize;
        for (k, (&f, &p)) in self.freq.iter().zip(&self.value).enumerate() {
            if (ka..=kb).contains(&k) || f < lo || f > hi || k == 0 {
                continue;
            }
            noise += p * self.df;
            noise_bins += 1;
        }
        if noise_bins == 0 || noise <= 0.0 {
            return Err(format!(
                "no noise bins in the band {lo}..{hi} Hz outside the tone's main lobe"
            ));
        }
        let density = noise / (noise_bins as f64 * self.df);
        let lobe: f64 = self.value[ka..=kb].iter().map(|p| p * self.df).sum();
        let signal = (lobe - density * self.df * (kb - ka + 1) as f64).max(0.0);
        Ok(Snr {
            tone_hz,
            tone_bin_hz: self.freq[k0.min(self.freq.len() - 1)],
            signal_power: signal,
            noise_power: noise,
            snr_db: 10.0 * (signal / noise).log10(),
        })
    }
}

/// Noise power, RMS and resolutions in one bandwidth.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Resolution {
    /// Noise power `p(F)` in units².
    pub power: f64,
    /// RMS noise `sqrt(p(F))` in signal units.
    pub rms: f64,
    /// RMS resolution `sqrt(p(F)) / S` in metres (of the sensitivity's length unit).
    pub resolution_rms: f64,
    /// ±3σ resolution, `6 sqrt(p(F)) / S` (99.7 % of Gaussian samples).
    pub resolution_3sigma: f64,
}

impl Resolution {
    /// From a band's noise power and the sensitivity `s`.
    pub fn from_power(power: f64, s: f64) -> Resolution {
        let rms = power.max(0.0).sqrt();
        Resolution {
            power,
            rms,
            resolution_rms: rms / s,
            resolution_3sigma: 6.0 * rms / s,
        }
    }
}

/// Signal-to-noise ratio at a test tone.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Snr {
    /// The tone asked for.
    pub tone_hz: f64,
    /// The bin nearest to it.
    pub tone_bin_hz: f64,
    /// Tone power (units²).
    pub signal_power: f64,
    /// Noise power in the band, tone lobe excluded (units²).
    pub noise_power: f64,
    /// `10 log10(signal / noise)`.
    pub snr_db: f64,
}

/// A measured transfer function `H = P_xy / P_xx` with its coherence.
#[derive(Debug, Clone, PartialEq)]
pub struct Transfer {
    /// Bin frequencies in Hz.
    pub freq: Vec<f64>,
    /// `H(f)`.
    pub h: Vec<Complex64>,
    /// Magnitude-squared coherence `|P_xy|² / (P_xx P_yy)`.
    pub coherence: Vec<f64>,
    /// Segments averaged.
    pub segments: usize,
}

/// Estimates the transfer function from `x` (input) to `y` (output).
pub fn transfer_estimate(
    x: &[f64],
    y: &[f64],
    rate: f64,
    opt: &WelchOptions,
) -> std::result::Result<Transfer, String> {
    let pxy = cross_spectrum(x, y, rate, opt)?;
    let pxx = welch(x, rate, opt)?;
    let pyy = welch(y, rate, opt)?;
    let h = pxy
        .value
        .iter()
        .zip(&pxx.value)
        .map(|(c, p)| c / *p)
        .collect();
    let coherence = pxy
        .value
        .iter()
        .zip(pxx.value.iter().zip(&pyy.value))
        .map(|(c, (a, b))| c.norm_sqr() / (a * b))
        .collect();
    Ok(Transfer {
        freq: pxy.freq,
        h,
        coherence,
        segments: pxy.segments,
    })
}

/// The variability (1.24) of a frequency response over the bins in `[lo, hi]`:
/// `20 log10(max |H| · max |1/H|)` in dB, with the bins' frequencies at the extremes.
pub fn variability_db(
    freq: &[f64],
    h: &[Complex64],
    lo: f64,
    hi: f64,
) -> std::result::Result<Variability, String> {
    let mut max = (0.0f64, f64::NAN);
    let mut min = (f64::INFINITY, f64::NAN);
    for (f, v) in freq.iter().zip(h) {
        if *f < lo || *f > hi {
            continue;
        }
        let m = v.norm();
        if m > max.0 {
            max = (m, *f);
        }
        if m < min.0 {
            min = (m, *f);
        }
    }
    if max.1.is_nan() {
        return Err(format!("no frequency bins in the band {lo}..{hi} Hz"));
    }
    Ok(Variability {
        lo_hz: lo,
        hi_hz: hi,
        max_gain: max.0,
        max_at_hz: max.1,
        min_gain: min.0,
        min_at_hz: min.1,
        delta_db: 20.0 * (max.0 / min.0).log10(),
    })
}

/// Variability of a transfer function over a band.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Variability {
    /// Band start (Hz).
    pub lo_hz: f64,
    /// Band end (Hz).
    pub hi_hz: f64,
    /// `‖G‖∞` on the band.
    pub max_gain: f64,
    /// Where it is reached.
    pub max_at_hz: f64,
    /// `1 / ‖G⁻¹‖∞` on the band.
    pub min_gain: f64,
    /// Where it is reached.
    pub min_at_hz: f64,
    /// `Δ(F)` in dB.
    pub delta_db: f64,
}

// ---------------------------------------------------------------------------------------
// The command

/// Everything `qforge analyze` is asked to do.
#[derive(Debug, Clone, PartialEq)]
pub struct AnalyzeOptions {
    /// Sample rate of the data (Hz).
    pub rate: f64,
    /// Sensitivity `S` in signal units per metre (default 1).
    pub sensitivity: f64,
    /// Welch settings.
    pub welch: WelchOptions,
    /// A test tone for the SNR (Hz).
    pub tone: Option<f64>,
    /// A band `[lo, hi]` (Hz) for the band resolution, the SNR's noise and the variability.
    pub band: Option<(f64, f64)>,
    /// Two columns, input and output, of a measured transfer function.
    pub transfer: Option<(String, String)>,
    /// Only these columns (default: all).
    pub columns: Option<Vec<String>>,
}

impl AnalyzeOptions {
    /// Defaults (thesis settings, `S = 1`) at a sample rate.
    pub fn new(rate: f64) -> Self {
        AnalyzeOptions {
            rate,
            sensitivity: 1.0,
            welch: WelchOptions::default(),
            tone: None,
            band: None,
            transfer: None,
            columns: None,
        }
    }
}

/// Results of one signal.
#[derive(Debug, Clone, Serialize)]
pub struct SignalSummary {
    /// Column name.
    pub name: String,
    /// Samples.
    pub samples: usize,
    /// Variance of the whole record (mean removed), units².
    pub variance: f64,
    /// Resolution over the whole spectrum (DC to Nyquist).
    pub full_band: Resolution,
    /// Resolution over `--band`, when given.
    pub band: Option<Resolution>,
    /// SNR at `--tone`, when given.
    pub snr: Option<Snr>,
}

/// What `analyze` found, also written as `DIR/summary.json`.
#[derive(Debug, Clone, Serialize)]
pub struct AnalysisSummary {
    /// Input file.
    pub input: String,
    /// Sample rate (Hz).
    pub rate_hz: f64,
    /// Sensitivity (signal units per metre).
    pub sensitivity: f64,
    /// Welch settings as asked.
    pub welch: WelchOptions,
    /// Segments actually averaged.
    pub segments_used: usize,
    /// Bin spacing (Hz).
    pub df_hz: f64,
    /// Notes (fewer averages than asked, ...).
    pub notes: Vec<String>,
    /// Per signal.
    pub signals: Vec<SignalSummary>,
    /// The variability of `--transfer IN OUT` over the band (or the whole spectrum).
    pub transfer: Option<TransferSummary>,
    /// Files written.
    pub files: Vec<String>,
}

/// The measured transfer function's summary.
#[derive(Debug, Clone, Serialize)]
pub struct TransferSummary {
    /// Input column.
    pub input: String,
    /// Output column.
    pub output: String,
    /// Its variability.
    pub variability: Variability,
    /// Smallest coherence on the band.
    pub min_coherence: f64,
}

/// The command-line settings checked: a usage error names the flag and what it needs.
fn check_options(opts: &AnalyzeOptions) -> Result<()> {
    if !(opts.sensitivity.is_finite() && opts.sensitivity != 0.0) {
        return Err(Error::Usage(format!(
            "--sensitivity {} must be finite and non-zero",
            opts.sensitivity
        )));
    }
    opts.welch.validate().map_err(Error::Usage)?;
    if !(opts.rate > 0.0 && opts.rate.is_finite()) {
        return Err(Error::Usage(format!(
            "--rate {} must be positive",
            opts.rate
        )));
    }
    let nyq = opts.rate / 2.0;
    if let Some((lo, hi)) = opts.band {
        if !(lo >= 0.0 && hi > lo && lo < nyq) {
            return Err(Error::Usage(format!(
                "--band {lo} {hi}: need 0 <= LO < HI and LO below Nyquist ({nyq} Hz)"
            )));
        }
    }
    Ok(())
}

/// The columns to analyze (`--columns`, default all), each checked to exist with the
/// `--transfer` pair, and long enough for one segment.
fn select_columns(source: &Path, cols: &Columns, opts: &AnalyzeOptions) -> Result<Vec<String>> {
    let selected: Vec<String> = match &opts.columns {
        Some(c) => c.clone(),
        None => cols.names.clone(),
    };
    let mut names_needed = selected.clone();
    if let Some((i, o)) = &opts.transfer {
        names_needed.push(i.clone());
        names_needed.push(o.clone());
    }
    for n in &names_needed {
        if cols.get(n).is_none() {
            return Err(data_err(
                source,
                format!("column `{n}`"),
                None,
                format!(
                    "missing column `{n}`; the file has {}",
                    cols.names.join(", ")
                ),
                "name an existing column (the header row)",
            ));
        }
    }
    let n = cols.data.first().map_or(0, Vec::len);
    if opts.welch.available(n) == 0 {
        return Err(data_err(
            source,
            String::new(),
            None,
            format!(
                "{n} samples are too short for one segment of {} samples",
                opts.welch.segment
            ),
            "record more samples or choose a shorter --segment",
        ));
    }
    Ok(selected)
}

/// The summary of one signal from its samples `x` and PSD `p`.
fn signal_summary(name: &str, x: &[f64], p: &Psd, opts: &AnalyzeOptions) -> Result<SignalSummary> {
    let mean = x.iter().sum::<f64>() / x.len() as f64;
    let variance = x.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / x.len() as f64;
    let snr = match opts.tone {
        Some(t) => Some(
            p.snr_at(t, opts.band)
                .map_err(|m| Error::Usage(format!("--tone: {m}")))?,
        ),
        None => None,
    };
    Ok(SignalSummary {
        name: name.to_string(),
        samples: x.len(),
        variance,
        full_band: p.band_resolution(0.0, opts.rate / 2.0, opts.sensitivity),
        band: opts
            .band
            .map(|(lo, hi)| p.band_resolution(lo, hi, opts.sensitivity)),
        snr,
    })
}

/// Writes `out/name` and records it in `files`.
fn write_file(out: &Path, name: &str, bytes: &[u8], files: &mut Vec<String>) -> Result<()> {
    let p = out.join(name);
    write_atomic(&p, bytes)?;
    files.push(p.display().to_string());
    Ok(())
}

/// `psd.csv`: the frequency column, then each signal's PSD.
fn psd_csv(selected: &[String], psds: &[Psd]) -> String {
    let mut text = String::from("freq_hz");
    for name in selected {
        let _ = write!(text, ",{name}");
    }
    text.push('\n');
    let bins = psds.first().map_or(0, |p| p.freq.len());
    for k in 0..bins {
        text.push_str(&format_g17(psds[0].freq[k]));
        for p in psds {
            text.push(',');
            text.push_str(&format_g17(p.value[k]));
        }
        text.push('\n');
    }
    text
}

/// `resolution.csv`: the bandwidth column, then each signal's noise RMS, RMS resolution
/// and ±3σ resolution.
fn resolution_csv(selected: &[String], curves: &[Vec<(f64, Resolution)>]) -> String {
    let mut text = String::from("bandwidth_hz");
    for name in selected {
        let _ = write!(
            text,
            ",{name}_noise_rms,{name}_resolution_rms,{name}_resolution_3sigma"
        );
    }
    text.push('\n');
    for k in 0..curves.first().map_or(0, Vec::len) {
        text.push_str(&format_g17(curves[0][k].0));
        for c in curves {
            let r = c[k].1;
            for v in [r.rms, r.resolution_rms, r.resolution_3sigma] {
                text.push(',');
                text.push_str(&format_g17(v));
            }
        }
        text.push('\n');
    }
    text
}

/// The `psd.svg` and `resolution.svg` plots.
fn spectrum_plots(
    selected: &[String],
    psds: &[Psd],
    curves: &[Vec<(f64, Resolution)>],
) -> (String, String) {
    let series: Vec<Series> = selected
        .iter()
        .zip(psds)
        .map(|(name, p)| Series {
            name: name.clone(),
            points: p
                .freq
                .iter()
                .copied()
                .zip(p.value.iter().copied())
                .skip(1)
                .collect(),
        })
        .collect();
    let psd = loglog(
        "Power spectral density (Welch, Hann)",
        "frequency / Hz",
        "PSD / units²/Hz",
        &series,
    );
    let series: Vec<Series> = selected
        .iter()
        .zip(curves)
        .map(|(name, c)| Series {
            name: format!("{name} RMS"),
            points: c.iter().map(|(f, r)| (*f, r.resolution_rms)).collect(),
        })
        .collect();
    let resolution = loglog(
        "Resolution (RMS) versus bandwidth",
        "bandwidth / Hz",
        "resolution RMS / m (signal units / S)",
        &series,
    );
    (psd, resolution)
}

/// The measured transfer function `i -> o` (`--transfer`): its variability over the band
/// (or DC+df to Nyquist), written as `transfer.csv` and `transfer.svg`.
fn transfer_summary(
    source: &Path,
    cols: &Columns,
    (i, o): (&str, &str),
    opts: &AnalyzeOptions,
    out: &Path,
    files: &mut Vec<String>,
) -> Result<TransferSummary> {
    let x = cols.get(i).expect("checked");
    let y = cols.get(o).expect("checked");
    let t = transfer_estimate(x, y, opts.rate, &opts.welch).map_err(|m| {
        data_err(
            source,
            format!("columns `{i}`, `{o}`"),
            None,
            m,
            "check the data and settings",
        )
    })?;
    let df = opts.rate / opts.welch.segment as f64;
    let (lo, hi) = opts.band.unwrap_or((df, opts.rate / 2.0));
    let v = variability_db(&t.freq, &t.h, lo, hi).map_err(Error::Usage)?;
    let min_coherence = t
        .freq
        .iter()
        .zip(&t.coherence)
        .filter(|(f, _)| **f >= lo && **f <= hi)
        .map(|(_, c)| *c)
        .fold(f64::INFINITY, f64::min);
    let mut text = String::from("freq_hz,magnitude,magnitude_db,phase_deg,coherence\n");
    for k in 0..t.freq.len() {
        let h = t.h[k];
        let _ = writeln!(
            text,
            "{},{},{},{},{}",
            format_g17(t.freq[k]),
            format_g17(h.norm()),
            format_g17(20.0 * h.norm().log10()),
            format_g17(h.arg().to_degrees()),
            format_g17(t.coherence[k])
        );
    }
    write_file(out, "transfer.csv", text.as_bytes(), files)?;
    let svg = loglog(
        &format!(
            "|H| = |P_xy / P_xx|, {i} -> {o}; variability {:.2} dB on {lo}..{hi} Hz",
            v.delta_db
        ),
        "frequency / Hz",
        "|H|",
        &[Series {
            name: format!("{i} -> {o}"),
            points: t
                .freq
                .iter()
                .zip(&t.h)
                .skip(1)
                .map(|(f, h)| (*f, h.norm()))
                .collect(),
        }],
    );
    write_file(out, "transfer.svg", svg.as_bytes(), files)?;
    Ok(TransferSummary {
        input: i.to_string(),
        output: o.to_string(),
        variability: v,
        min_coherence,
    })
}

/// Analyzes columns already in memory and writes `DIR/psd.csv`, `DIR/resolution.csv`,
/// `DIR/summary.json`, the SVG plots and (with a transfer pair) `DIR/transfer.csv`.
/// `source` names the data in errors.
pub fn analyze_columns(
    source: &Path,
    cols: &Columns,
    opts: &AnalyzeOptions,
    out: &Path,
) -> Result<AnalysisSummary> {
    check_options(opts)?;
    let selected = select_columns(source, cols, opts)?;
    std::fs::create_dir_all(out).map_err(|e| Error::io(out, e))?;
    let mut psds = Vec::new();
    for name in &selected {
        let x = cols.get(name).expect("checked");
        let p = welch(x, opts.rate, &opts.welch).map_err(|m| {
            data_err(
                source,
                format!("column `{name}`"),
                None,
                m,
                "check the data and settings",
            )
        })?;
        psds.push(p);
    }
    let notes: Vec<String> = psds
        .first()
        .and_then(|p| p.note.clone())
        .into_iter()
        .collect();
    let signals = selected
        .iter()
        .zip(&psds)
        .map(|(name, p)| signal_summary(name, cols.get(name).expect("checked"), p, opts))
        .collect::<Result<Vec<_>>>()?;
    let mut files = Vec::new();
    write_file(
        out,
        "psd.csv",
        psd_csv(&selected, &psds).as_bytes(),
        &mut files,
    )?;
    let curves: Vec<Vec<(f64, Resolution)>> = psds
        .iter()
        .map(|p| p.resolution_curve(opts.sensitivity))
        .collect();
    let text = resolution_csv(&selected, &curves);
    write_file(out, "resolution.csv", text.as_bytes(), &mut files)?;
    let (psd_svg, resolution_svg) = spectrum_plots(&selected, &psds, &curves);
    write_file(out, "psd.svg", psd_svg.as_bytes(), &mut files)?;
    write_file(out, "resolution.svg", resolution_svg.as_bytes(), &mut files)?;
    let transfer = match &opts.transfer {
        None => None,
        Some((i, o)) => Some(transfer_summary(
            source,
            cols,
            (i, o),
            opts,
            out,
            &mut files,
        )?),
    };
    let summary_path: PathBuf = out.join("summary.json");
    files.push(summary_path.display().to_string());
    let summary = AnalysisSummary {
        input: source.display().to_string(),
        rate_hz: opts.rate,
        sensitivity: opts.sensitivity,
        welch: opts.welch,
        segments_used: psds.first().map_or(0, |p| p.segments),
        df_hz: opts.rate / opts.welch.segment as f64,
        notes,
        signals,
        transfer,
        files,
    };
    let json = serde_json::to_string_pretty(&summary)
        .map_err(|e| Error::Internal(format!("analysis summary serialization: {e}")))?;
    write_atomic(&summary_path, json.as_bytes())?;
    Ok(summary)
}

/// `qforge analyze`: reads `input` and runs [`analyze_columns`].
pub fn analyze_file(input: &Path, opts: &AnalyzeOptions, out: &Path) -> Result<AnalysisSummary> {
    let cols = read_columns(input)?;
    analyze_columns(input, &cols, opts, out)
}

/// A text rendering of a summary for the terminal.
pub fn render_text(s: &AnalysisSummary) -> String {
    let mut t = String::new();
    let _ = writeln!(
        t,
        "{}: {} Hz, Welch Hann {} samples x {} averages ({} used), {:.0} % overlap, df = {} Hz, S = {}",
        s.input,
        s.rate_hz,
        s.welch.segment,
        s.welch.averages,
        s.segments_used,
        s.welch.overlap * 100.0,
        s.df_hz,
        s.sensitivity
    );
    for n in &s.notes {
        let _ = writeln!(t, "  note: {n}");
    }
    for g in &s.signals {
        let _ = write!(
            t,
            "  {}: variance {:.4e}; DC..Nyquist resolution RMS {:.4e}, ±3σ {:.4e}",
            g.name, g.variance, g.full_band.resolution_rms, g.full_band.resolution_3sigma
        );
        if let Some(b) = g.band {
            let _ = write!(
                t,
                "; band RMS {:.4e}, ±3σ {:.4e}",
                b.resolution_rms, b.resolution_3sigma
            );
        }
        if let Some(snr) = g.snr {
            let _ = write!(t, "; SNR at {} Hz: {:.2} dB", snr.tone_bin_hz, snr.snr_db);
        }
        t.push('\n');
    }
    if let Some(tr) = &s.transfer {
        let v = tr.variability;
        let _ = writeln!(
            t,
            "  transfer {} -> {}: variability {:.3} dB on {}..{} Hz (max {:.4e} at {} Hz, min {:.4e} at {} Hz; min coherence {:.3})",
            tr.input, tr.output, v.delta_db, v.lo_hz, v.hi_hz, v.max_gain, v.max_at_hz, v.min_gain, v.min_at_hz, tr.min_coherence
        );
    }
    let _ = writeln!(t, "  wrote {}", s.files.join(", "));
    t
}

/// Standard normal samples (Box-Muller on the crate's deterministic PRNG).
pub fn gaussian_noise(n: usize, seed: u64) -> Vec<f64> {
    let mut rng = crate::check::measure::Rng::new(seed);
    let mut u01 = move || ((rng.next_u64() >> 11) as f64 + 0.5) / (1u64 << 53) as f64;
    let mut out = Vec::with_capacity(n + 1);
    while out.len() < n {
        let (a, b) = (u01(), u01());
        let r = (-2.0 * a.ln()).sqrt();
        let t = 2.0 * std::f64::consts::PI * b;
        out.push(r * t.cos());
        out.push(r * t.sin());
    }
    out.truncate(n);
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn white_noise_psd_integrates_to_its_variance() {
        let sigma = 0.37;
        let x: Vec<f64> = gaussian_noise(400_000, 7)
            .iter()
            .map(|v| v * sigma)
            .collect();
        let opt = WelchOptions {
            segment: 1000,
            averages: 799,
            overlap: 0.5,
        };
        let p = welch(&x, 200e3, &opt).unwrap();
        assert_eq!(p.segments, 799);
        let total = p.band_power(0.0, 100e3);
        let rel = (total / (sigma * sigma) - 1.0).abs();
        assert!(
            rel < 0.01,
            "power {total} vs variance {}: {rel}",
            sigma * sigma
        );
        // A white density: 2 sigma^2 / fs everywhere.
        let density = 2.0 * sigma * sigma / 200e3;
        let mid: f64 = p.value[10..490].iter().sum::<f64>() / 480.0;
        assert!((mid / density - 1.0).abs() < 0.01, "{mid} vs {density}");
    }

    #[test]
    fn parseval_holds_per_segment() {
        // One segment: sum P df equals the window-weighted mean square, exactly.
        let x = gaussian_noise(1024, 3);
        let opt = WelchOptions {
            segment: 1024,
            averages: 1,
            overlap: 0.0,
        };
        let p = welch(&x, 1.0, &opt).unwrap();
        let mean = x.iter().sum::<f64>() / 1024.0;
        let w = hann(1024);
        let u: f64 = w.iter().map(|v| v * v).sum();
        let ms: f64 = x
            .iter()
            .zip(&w)
            .map(|(v, w)| ((v - mean) * w).powi(2))
            .sum::<f64>()
            / u;
        let total: f64 = p.value.iter().sum::<f64>() * p.df;
        assert!((total / ms - 1.0).abs() < 1e-12, "{total} vs {ms}");
    }

    #[test]
    fn a_sine_appears_at_its_frequency_with_its_power() {
        let fs = 10_000.0;
        let (f0, a) = (1234.0, 0.8);
        let x: Vec<f64> = (0..50_000)
            .map(|k| a * (2.0 * std::f64::consts::PI * f0 * k as f64 / fs).sin())
            .collect();
        let p = welch(&x, fs, &WelchOptions::default()).unwrap();
        let (kmax, _) =
            p.value
                .iter()
                .enumerate()
                .fold((0, 0.0), |m, (k, v)| if *v > m.1 { (k, *v) } else { m });
        assert!(
            (p.freq[kmax] - f0).abs() <= p.df,
            "peak at {}",
            p.freq[kmax]
        );
        let lobe = p.band_power(f0 - 3.0 * p.df, f0 + 3.0 * p.df);
        assert!((lobe / (a * a / 2.0) - 1.0).abs() < 0.01, "{lobe}");
        // With a little noise, the SNR is the tone power over the noise power.
        let noise: Vec<f64> = gaussian_noise(50_000, 5).iter().map(|v| v * 0.05).collect();
        let y: Vec<f64> = x.iter().zip(&noise).map(|(a, b)| a + b).collect();
        let p = welch(&y, fs, &WelchOptions::default()).unwrap();
        let snr = p.snr_at(f0, None).unwrap();
        let want = 10.0 * ((a * a / 2.0) / 2.5e-3f64).log10();
        assert!((snr.snr_db - want).abs() < 0.3, "{} vs {want}", snr.snr_db);
    }

    #[test]
    fn white_noise_resolution_scales_with_sqrt_bandwidth() {
        let x = gaussian_noise(200_000, 11);
        let opt = WelchOptions {
            segment: 1000,
            averages: 399,
            overlap: 0.5,
        };
        let p = welch(&x, 100e3, &opt).unwrap();
        let s = 2.5;
        let r1 = p.band_resolution(0.0, 1e3, s);
        let r16 = p.band_resolution(0.0, 16e3, s);
        let ratio = r16.resolution_rms / r1.resolution_rms;
        assert!((ratio / 4.0 - 1.0).abs() < 0.05, "{ratio}");
        assert!((r1.resolution_3sigma / r1.resolution_rms - 6.0).abs() < 1e-12);
        // Absolute: sigma = 1, density 2/fs, band B -> sqrt(2 B / fs) / S.
        let want = (2.0 * 16e3 / 100e3f64).sqrt() / s;
        assert!((r16.resolution_rms / want - 1.0).abs() < 0.02);
    }

    #[test]
    fn variability_of_a_first_order_system_matches_the_analytic_value() {
        // y[k] = a y[k-1] + (1 - a) x[k]: H(z) = (1 - a) / (1 - a z^-1).
        let fs = 100e3;
        let a: f64 = 0.9;
        let x = gaussian_noise(400_000, 13);
        let mut y = vec![0.0; x.len()];
        let mut s = 0.0;
        for (k, v) in x.iter().enumerate() {
            s = a * s + (1.0 - a) * v;
            y[k] = s;
        }
        let opt = WelchOptions {
            segment: 2000,
            averages: 399,
            overlap: 0.5,
        };
        let t = transfer_estimate(&x, &y, fs, &opt).unwrap();
        let (lo, hi) = (500.0, 20e3);
        let got = variability_db(&t.freq, &t.h, lo, hi).unwrap();
        let h = |f: f64| {
            let z = Complex64::from_polar(1.0, -2.0 * std::f64::consts::PI * f / fs);
            Complex64::new(1.0 - a, 0.0) / (Complex64::new(1.0, 0.0) - z * a)
        };
        let exact: Vec<Complex64> = t.freq.iter().map(|f| h(*f)).collect();
        let want = variability_db(&t.freq, &exact, lo, hi).unwrap();
        assert!(
            (got.delta_db - want.delta_db).abs() < 0.2,
            "{} vs {}",
            got.delta_db,
            want.delta_db
        );
        assert!(want.delta_db > 10.0);
        assert!(t.coherence[10] > 0.99);
    }

    #[test]
    fn short_data_is_an_error_and_fewer_averages_a_note() {
        let x = gaussian_noise(900, 1);
        assert!(welch(&x, 1.0, &WelchOptions::default()).is_err());
        let x = gaussian_noise(5000, 1);
        let p = welch(&x, 1.0, &WelchOptions::default()).unwrap();
        assert_eq!(p.segments, 9);
        assert!(p.note.unwrap().contains("only 9 segments"));
    }
}
