//! `qforge fusion-demo`: the thesis' two-sensor H2 fusion, end to end.
//!
//! Two simulated sensors measure one trajectory (seeded): the GMR sensor and the strain
//! gauges with the noise models 3.35 (`N1`, `N2`, shaping unit-variance white noise) and,
//! with [`SensorModel::Dynamic`], the sensor models 3.47 (`S1`, `S2`); every continuous
//! model is discretized by Tustin at the filter's sample rate (500 kHz for the thesis'
//! filters). The fusion filter spec (default `examples/h2_fusion_k1k2.toml`, the thesis'
//! printed H2 filter for ideal sensors, 3.42-3.43) is designed with [`crate::flow::design`]
//! and run bit-true by [`qforge_model::Simulator`] on the two sensor signals, quantized to
//! the input formats. Then [`crate::lab::psd_analysis`] analyzes each sensor's error and the fused
//! output's error, and the demo tabulates the resolution per sensor and fused, and the
//! improvement factor, in the spirit of thesis table 3.1 and section 3.4.5.
//!
//! Units and scaling: positions are in the units the noise models 3.35 are referred to
//! ("model units", u). Both sensor signals are multiplied by one gain `G` (chosen so that
//! the larger signal peaks at [`INPUT_PEAK_FRACTION`] of the input format's full scale)
//! before quantization; the fused output is divided by `G` and by its calibrated
//! sensitivity (the least-squares gain of the fused output against the true trajectory,
//! the DC gain of `K1 + K2` for the printed filter: 0.992).

use crate::error::{Error, Result};
use crate::lab::psd_analysis::{self, AnalysisSummary, Columns, Psd, Resolution, WelchOptions};
use crate::math::c2d::{c2d_tustin, tf_to_ss};
use crate::math::lti::StateSpace;
use crate::reference::float_reference::FloatReference;
use crate::spec::Spec;
use serde::Serialize;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

/// GMR noise model N1 (3.35): numerator, denominator in descending powers of s.
pub const N1: ([f64; 2], [f64; 2]) = ([5.033e-15, 3.162e-5], [1.592e-6, 1.0]);
/// Strain-gauge noise model N2 (3.35).
pub const N2: ([f64; 2], [f64; 2]) = ([1e-6, 0.06283], [1.0, 62.83]);
/// GMR sensor model S1 (3.47).
pub const S1: ([f64; 2], [f64; 2]) = ([1.592e-7, 0.1], [1.592e-4, 1.0]);
/// Strain-gauge sensor model S2 (3.47).
pub const S2: ([f64; 2], [f64; 2]) = ([8.754e-9, 0.55], [1.592e-5, 1.0]);
/// Fraction of the input full scale the larger sensor signal peaks at.
pub const INPUT_PEAK_FRACTION: f64 = 0.9;

/// How the sensors respond to the position.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub enum SensorModel {
    /// `y_i = x + N_i w_i`: the plant of 3.36, for which the default filter was designed.
    Ideal,
    /// `y_i = S_i x + N_i w_i` with the models 3.47 (for filters that compensate them, as
    /// 3.48); each sensor's own position estimate is its reading inverted through `S_i`.
    Dynamic,
}

/// The demo's settings.
#[derive(Debug, Clone, PartialEq)]
pub struct DemoOptions {
    /// The two-input, one-output fusion filter spec.
    pub spec: PathBuf,
    /// Samples simulated.
    pub samples: usize,
    /// Seed of the sensor noises.
    pub seed: u64,
    /// Sensor model.
    pub sensors: SensorModel,
    /// Trajectory amplitude in model units (slow sine plus steps, peak `amplitude`).
    pub amplitude: f64,
    /// Welch settings of the analysis.
    pub welch: WelchOptions,
}

impl DemoOptions {
    /// The defaults: 2^20 samples (2.1 s at 500 kHz), seed 1, ideal sensors, amplitude
    /// 0.05 u, 20000-sample segments (25 Hz bins at 500 kHz), as many averages as fit.
    pub fn new(spec: PathBuf) -> Self {
        DemoOptions {
            spec,
            samples: 1 << 20,
            seed: 1,
            sensors: SensorModel::Ideal,
            amplitude: 0.05,
            welch: WelchOptions {
                segment: 20_000,
                averages: 10_000,
                overlap: 0.5,
            },
        }
    }
}

/// One row of the result table: the resolution of each signal over one band.
#[derive(Debug, Clone, Serialize)]
pub struct BandRow {
    /// What the band is.
    pub label: String,
    /// Band start (Hz).
    pub lo_hz: f64,
    /// Band end (Hz).
    pub hi_hz: f64,
    /// GMR sensor alone.
    pub gmr: Resolution,
    /// Strain gauges alone.
    pub strain_gauge: Resolution,
    /// Fused output.
    pub fused: Resolution,
    /// The fused error less the fused path's tracking error of the trajectory (the float
    /// filter's response to the noise-free sensor signals minus the trajectory).
    pub fused_noise: Resolution,
    /// `min(gmr, strain_gauge) / fused` (RMS): better than the better single sensor by this.
    pub factor_vs_best: f64,
    /// The same factor for `fused_noise`.
    pub noise_factor_vs_best: f64,
}

/// What the demo measured.
#[derive(Debug, Clone, Serialize)]
pub struct DemoResult {
    /// Filter name.
    pub filter: String,
    /// Sample rate (Hz).
    pub rate_hz: f64,
    /// Samples.
    pub samples: usize,
    /// Sensor model.
    pub sensors: SensorModel,
    /// Gain from model units to input units (both inputs).
    pub input_gain: f64,
    /// Input values saturated on quantization (per input).
    pub saturated: Vec<usize>,
    /// Overflow events in the bit-true datapath.
    pub overflow_events: u64,
    /// Calibrated fused sensitivity (output units per model unit, after `1/G`).
    pub fused_sensitivity: f64,
    /// Where the two sensors' error PSDs cross (Hz).
    pub crossover_hz: f64,
    /// The table.
    pub rows: Vec<BandRow>,
    /// The analysis of the three errors.
    #[serde(skip)]
    pub analysis: AnalysisSummary,
}

/// A first-order (or any) discrete SISO system run over a signal.
fn run_siso(ss: &StateSpace, u: &[f64]) -> Vec<f64> {
    let n = ss.n_states();
    let mut x = nalgebra::DVector::<f64>::zeros(n);
    u.iter()
        .map(|&v| {
            let y = (&ss.c * &x)[(0, 0)] + ss.d[(0, 0)] * v;
            x = &ss.a * &x + ss.b.column(0) * v;
            y
        })
        .collect()
}

fn discrete(model: &([f64; 2], [f64; 2]), t: f64, what: &str) -> Result<StateSpace> {
    let ss = tf_to_ss(&model.0, &model.1).map_err(|e| Error::Internal(format!("{what}: {e}")))?;
    c2d_tustin(&crate::math::continuous::ContinuousSs::from_matrices(ss), t)
        .map_err(|e| Error::Internal(format!("{what}: {e}")))
}

/// The trajectory: a 20 Hz sine of 0.6 `amplitude` plus steps of ±0.4 `amplitude` every
/// 0.1 s (within ±`amplitude`).
pub fn trajectory(n: usize, rate: f64, amplitude: f64) -> Vec<f64> {
    (0..n)
        .map(|k| {
            let t = k as f64 / rate;
            let step = match ((t / 0.1) as usize) % 4 {
                0 => 0.0,
                1 => 0.4,
                2 => -0.4,
                _ => 0.2,
            };
            amplitude * (0.6 * (2.0 * std::f64::consts::PI * 20.0 * t).sin() + step)
        })
        .collect()
}

/// Where two PSDs cross: the first bin (from bin 1) at which `a / b`, smoothed over 5 bins
/// in the log, changes sign; geometric interpolation between the bins.
pub fn crossover(a: &Psd, b: &Psd) -> Option<f64> {
    let r: Vec<f64> = a
        .value
        .iter()
        .zip(&b.value)
        .map(|(x, y)| (x / y).ln())
        .collect();
    let smooth = |k: usize| {
        let lo = k.saturating_sub(2).max(1);
        let hi = (k + 2).min(r.len() - 1);
        r[lo..=hi].iter().sum::<f64>() / (hi - lo + 1) as f64
    };
    let s0 = smooth(1).signum();
    for k in 2..r.len() {
        let (p, q) = (smooth(k - 1), smooth(k));
        if q.signum() != s0 {
            let f = |k: usize| a.freq[k];
            let frac = p / (p - q);
            return Some(f(k - 1) * (f(k) / f(k - 1)).powf(frac));
        }
    }
    None
}

/// The two sensors' readings of the trajectory `x` (position through the sensor model,
/// plus its coloured noise), and the discrete sensor models.
fn sensor_readings(
    opts: &DemoOptions,
    x: &[f64],
    t: f64,
) -> Result<(Vec<Vec<f64>>, [StateSpace; 2])> {
    let n = x.len();
    let noise_models = [discrete(&N1, t, "N1")?, discrete(&N2, t, "N2")?];
    let sensor_models = [discrete(&S1, t, "S1")?, discrete(&S2, t, "S2")?];
    let mut readings = Vec::new();
    for i in 0..2 {
        let w = psd_analysis::gaussian_noise(n, opts.seed.wrapping_mul(2).wrapping_add(i as u64));
        let v = run_siso(&noise_models[i], &w);
        let sx = match opts.sensors {
            SensorModel::Ideal => x.to_vec(),
            SensorModel::Dynamic => run_siso(&sensor_models[i], x),
        };
        readings.push(sx.iter().zip(&v).map(|(a, b)| a + b).collect::<Vec<f64>>());
    }
    Ok((readings, sensor_models))
}

/// The readings scaled by one gain into the input formats and quantized.
struct QuantizedInputs {
    /// The gain (input units per position unit).
    gain: f64,
    /// Interleaved raw codes, `samples x 2`.
    codes: Vec<i64>,
    /// Saturated samples per input.
    saturated: Vec<usize>,
    /// Each input's quantized value back in position units.
    quantized: Vec<Vec<f64>>,
}

/// One gain for both inputs puts the larger peak at [`INPUT_PEAK_FRACTION`] of the
/// smaller full scale; the scaled readings rounded to the input formats.
fn quantize_inputs(spec: &Spec, readings: &[Vec<f64>]) -> Result<QuantizedInputs> {
    let n = readings[0].len();
    let peak = readings
        .iter()
        .flatten()
        .fold(0.0f64, |m, v| m.max(v.abs()));
    let full = spec
        .inputs
        .iter()
        .map(|p| p.format.max_value().min(-p.format.min_value()))
        .fold(f64::INFINITY, f64::min);
    let gain = INPUT_PEAK_FRACTION * full / peak;
    let mut codes = vec![0i64; 2 * n];
    let mut saturated = vec![0usize; 2];
    let mut quantized = vec![vec![0.0; n]; 2];
    for i in 0..2 {
        let f = spec.inputs[i].format;
        for k in 0..n {
            let (c, sat) = f
                .from_real(readings[i][k] * gain)
                .map_err(|e| Error::Internal(e.to_string()))?;
            codes[2 * k + i] = c;
            saturated[i] += sat as usize;
            quantized[i][k] = f.to_real(c) / gain;
        }
    }
    Ok(QuantizedInputs {
        gain,
        codes,
        saturated,
        quantized,
    })
}

/// The fused path's sensitivity: the least-squares gain from `x` to the fused output, or
/// with no motion the DC gain of the fused path, `sum_i K_i(1) S_i(0)`.
fn fused_sensitivity(
    fused: &[f64],
    x: &[f64],
    reference: &FloatReference,
    sensors: SensorModel,
) -> Result<f64> {
    let xx: f64 = x.iter().map(|v| v * v).sum();
    if xx > 0.0 {
        return Ok(fused.iter().zip(x).map(|(a, b)| a * b).sum::<f64>() / xx);
    }
    let dc = reference
        .ss
        .dc_gain()
        .map_err(|e| Error::Usage(format!("fusion filter DC gain: {e}")))?;
    let s0 = match sensors {
        SensorModel::Ideal => [1.0, 1.0],
        SensorModel::Dynamic => [S1.0[1] / S1.1[1], S2.0[1] / S2.1[1]],
    };
    Ok(dc[(0, 0)] * s0[0] + dc[(0, 1)] * s0[1])
}

/// The position errors analyzed: each sensor's own estimate, the fused output, and the
/// fused output's noise (its error minus the float filter's tracking error on the
/// noise-free sensor signals).
#[allow(clippy::too_many_arguments)]
fn error_columns(
    opts: &DemoOptions,
    x: &[f64],
    t: f64,
    inputs: &QuantizedInputs,
    sensor_models: &[StateSpace; 2],
    reference: &FloatReference,
    fused_raw: Vec<f64>,
    sensitivity: f64,
) -> Result<Columns> {
    let gain = inputs.gain;
    let estimate = |i: usize| -> Result<Vec<f64>> {
        Ok(match opts.sensors {
            SensorModel::Ideal => inputs.quantized[i].clone(),
            SensorModel::Dynamic => {
                let m = if i == 0 { &S1 } else { &S2 };
                let inv = discrete(&(m.1, m.0), t, "inverse sensor model")?;
                run_siso(&inv, &inputs.quantized[i])
            }
        })
    };
    let err =
        |e: Vec<f64>, s: f64| -> Vec<f64> { e.iter().zip(x).map(|(a, b)| a / s - b).collect() };
    let clean: Vec<Vec<f64>> = match opts.sensors {
        SensorModel::Ideal => vec![x.to_vec(), x.to_vec()],
        SensorModel::Dynamic => vec![
            run_siso(&sensor_models[0], x),
            run_siso(&sensor_models[1], x),
        ],
    };
    let u: Vec<Vec<f64>> = (0..x.len())
        .map(|k| vec![clean[0][k] * gain, clean[1][k] * gain])
        .collect();
    let tracking: Vec<f64> = reference
        .ss
        .simulate(&u)
        .iter()
        .zip(x)
        .map(|(y, b)| y[0] / gain / sensitivity - b)
        .collect();
    let fused_err = err(fused_raw, sensitivity);
    let fused_noise: Vec<f64> = fused_err
        .iter()
        .zip(&tracking)
        .map(|(a, b)| a - b)
        .collect();
    Ok(Columns {
        names: vec![
            "gmr".into(),
            "strain_gauge".into(),
            "fused".into(),
            "fused_noise".into(),
        ],
        data: vec![
            err(estimate(0)?, 1.0),
            err(estimate(1)?, 1.0),
            fused_err,
            fused_noise,
        ],
    })
}

/// The table's rows: the decade around the crossover `fc` (when found), then `df` up to
/// 1, 10, 30, 100 kHz and Nyquist (those below Nyquist).
fn band_rows(psd: &[Psd], fc: f64, fs: f64) -> Vec<BandRow> {
    let df = psd[0].df;
    let mut bands: Vec<(String, f64, f64)> = Vec::new();
    if fc.is_finite() {
        let (lo, hi) = (fc / 10f64.sqrt(), fc * 10f64.sqrt());
        bands.push((format!("crossover decade {:.0}-{:.0} Hz", lo, hi), lo, hi));
    }
    for b in [1e3, 1e4, 3e4, 1e5, fs / 2.0] {
        if b <= fs / 2.0 {
            bands.push((format!("{df:.0} Hz-{:.0} kHz", b / 1e3), df, b));
        }
    }
    bands
        .into_iter()
        .map(|(label, lo, hi)| {
            let r: Vec<Resolution> = psd.iter().map(|p| p.band_resolution(lo, hi, 1.0)).collect();
            BandRow {
                label,
                lo_hz: lo,
                hi_hz: hi,
                gmr: r[0],
                strain_gauge: r[1],
                fused: r[2],
                fused_noise: r[3],
                factor_vs_best: r[0].resolution_rms.min(r[1].resolution_rms) / r[2].resolution_rms,
                noise_factor_vs_best: r[0].resolution_rms.min(r[1].resolution_rms)
                    / r[3].resolution_rms,
            }
        })
        .collect()
}

/// Runs the demo; writes `out/analysis/` (psd.csv, resolution.csv, SVG plots),
/// `out/design/` (the designed filter), `out/table.md` and `out/result.json`.
pub fn run(opts: &DemoOptions, out: &Path) -> Result<DemoResult> {
    let (spec, reference) = crate::reference::load_reference(&opts.spec)?;
    if spec.inputs.len() != 2 || spec.outputs.len() != 1 {
        return Err(Error::Usage(format!(
            "{}: the fusion demo needs a filter with two inputs (GMR, strain gauges) and one output; this one has {} and {}",
            opts.spec.display(),
            spec.inputs.len(),
            spec.outputs.len()
        )));
    }
    let fs = spec.sample_rate_hz;
    let t = 1.0 / fs;
    let n = opts.samples;
    if opts.welch.available(n) == 0 {
        return Err(Error::Usage(format!(
            "{n} samples are too short for one {}-sample analysis segment",
            opts.welch.segment
        )));
    }
    let x = trajectory(n, fs, opts.amplitude);
    let (readings, sensor_models) = sensor_readings(opts, &x, t)?;
    let inputs = quantize_inputs(&spec, &readings)?;
    // Design and run bit-true.
    let outcome = crate::flow::design(&spec, &reference, &mut |_, _, _| {})?;
    let report = crate::report::design_folder::build(&spec, &outcome);
    let command = format!("qforge fusion-demo --spec {}", opts.spec.display());
    std::fs::create_dir_all(out).map_err(|e| Error::io(out, e))?;
    crate::report::design_folder::write_dir(
        &out.join("design"),
        &spec,
        &outcome,
        &report,
        &command,
    )?;
    let design = &outcome.solution.design;
    let mut sim = qforge_model::Simulator::new(design)
        .map_err(|e| Error::Internal(format!("invalid design: {e}")))?;
    let y = sim
        .run(&inputs.codes)
        .map_err(|e| Error::Internal(format!("bit-true run failed: {e}")))?;
    let of = design.outputs[0].format;
    let fused_raw: Vec<f64> = y.iter().map(|&c| of.to_real(c) / inputs.gain).collect();
    let sensitivity = fused_sensitivity(&fused_raw, &x, &reference, opts.sensors)?;
    let cols = error_columns(
        opts,
        &x,
        t,
        &inputs,
        &sensor_models,
        &reference,
        fused_raw,
        sensitivity,
    )?;
    let aopts = psd_analysis::AnalyzeOptions {
        welch: opts.welch,
        ..psd_analysis::AnalyzeOptions::new(fs)
    };
    let analysis = psd_analysis::analyze_columns(
        Path::new("fusion-demo errors"),
        &cols,
        &aopts,
        &out.join("analysis"),
    )?;
    let psd: Vec<Psd> = cols
        .data
        .iter()
        .map(|e| psd_analysis::welch(e, fs, &opts.welch).map_err(Error::Usage))
        .collect::<Result<_>>()?;
    let fc = crossover(&psd[0], &psd[1]).unwrap_or(f64::NAN);
    let result = DemoResult {
        filter: spec.name.clone(),
        rate_hz: fs,
        samples: n,
        sensors: opts.sensors,
        input_gain: inputs.gain,
        saturated: inputs.saturated,
        overflow_events: sim.stats().total_overflows(),
        fused_sensitivity: sensitivity,
        crossover_hz: fc,
        rows: band_rows(&psd, fc, fs),
        analysis,
    };
    crate::util::csvio::write_atomic(&out.join("table.md"), render_table(&result).as_bytes())?;
    let json = serde_json::to_string_pretty(&result)
        .map_err(|e| Error::Internal(format!("fusion demo result serialization: {e}")))?;
    crate::util::csvio::write_atomic(&out.join("result.json"), json.as_bytes())?;
    Ok(result)
}

/// The result table (Markdown), with the settings above it.
pub fn render_table(r: &DemoResult) -> String {
    let mut t = String::new();
    let _ = writeln!(
        t,
        "Fusion demo: `{}` bit-true at {} Hz, {} samples, {:?} sensors; inputs = {:.4} x position (model units), quantized ({} / {} saturated); datapath overflows {}; fused sensitivity {:.5}; noise floors cross at {:.0} Hz; Welch {} x {} segments, df {} Hz.\n",
        r.filter,
        r.rate_hz,
        r.samples,
        r.sensors,
        r.input_gain,
        r.saturated[0],
        r.saturated[1],
        r.overflow_events,
        r.fused_sensitivity,
        r.crossover_hz,
        r.analysis.welch.segment,
        r.analysis.segments_used,
        r.analysis.df_hz
    );
    let _ = writeln!(
        t,
        "| band | GMR RMS | GMR ±3σ | strain gauge RMS | strain gauge ±3σ | fused RMS | fused ±3σ | factor vs better sensor | fused noise RMS (tracking removed) | its factor |"
    );
    let _ = writeln!(t, "|---|---|---|---|---|---|---|---|---|---|");
    for row in &r.rows {
        let _ = writeln!(
            t,
            "| {} | {:.3e} | {:.3e} | {:.3e} | {:.3e} | {:.3e} | {:.3e} | {:.2} | {:.3e} | {:.2} |",
            row.label,
            row.gmr.resolution_rms,
            row.gmr.resolution_3sigma,
            row.strain_gauge.resolution_rms,
            row.strain_gauge.resolution_3sigma,
            row.fused.resolution_rms,
            row.fused.resolution_3sigma,
            row.factor_vs_best,
            row.fused_noise.resolution_rms,
            row.noise_factor_vs_best
        );
    }
    t
}

#[cfg(test)]
mod tests {
    use super::*;

    fn spec_path() -> PathBuf {
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../examples/h2_fusion_k1k2.toml")
    }

    #[test]
    fn fused_resolution_beats_both_sensors_where_the_floors_cross() {
        let mut o = DemoOptions::new(spec_path());
        o.samples = 1 << 18;
        let dir = crate::util::scratch::scratch_dir("fusion-demo-test").unwrap();
        let r = run(&o, dir.path()).unwrap();
        assert!(
            (150.0..700.0).contains(&r.crossover_hz),
            "crossover {} Hz (thesis: ~300 Hz)",
            r.crossover_hz
        );
        let band = &r.rows[0];
        assert!(band.label.starts_with("crossover"));
        assert!(band.fused.resolution_rms < band.gmr.resolution_rms);
        assert!(band.fused.resolution_rms < band.strain_gauge.resolution_rms);
        assert!(band.factor_vs_best > 1.1, "{}", band.factor_vs_best);
        assert_eq!(r.saturated, vec![0, 0]);
        assert!(dir.path().join("analysis/psd.csv").is_file());
    }
}
