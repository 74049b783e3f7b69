//! Filter spec files (`docs/SCHEMA.md`, version 1): TOML or JSON by extension.
//!
//! [`load`] reads and validates a file into a [`Spec`]: every field checked, unknown fields
//! rejected, defaults applied. Problems that need the float design (an unstable filter, a
//! Riccati equation without a stabilizing solution) are found by [`crate::reference::float_reference`], which
//! reports them against the same file and field through [`Spec::diag`].

use crate::error::{Diagnostic, Error, Result};
use nalgebra::DMatrix;
use qforge_model::{Format, Rounding};
use serde::Serialize;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

mod device;
mod fusion;
mod fusion_misc;
mod names;
mod read;
mod spans;

pub use device::{Architecture, ArchitectureRequest, Device};
pub use fusion::{ContinuousTf, FastModes, FusionNorm, FusionSpec, Reduction, SensorModel};
pub use fusion_misc::{
    ComplementaryMethod, ComplementarySpec, InverseDc, InverseSpec, KalmanExtSpec, NoiseModelSpec,
    RationalSpec,
};

/// A complex number as the spec writes it, `[re, im]`.
pub type Complex = nalgebra::Complex<f64>;

/// A validated filter spec.
#[derive(Debug, Clone)]
pub struct Spec {
    /// Schema version (1).
    pub version: u32,
    /// Name: HDL entity, C prefix, file stem.
    pub name: String,
    /// Free text.
    pub description: String,
    /// Rate of the discrete filter.
    pub sample_rate_hz: f64,
    /// Input ports, in order.
    pub inputs: Vec<PortSpec>,
    /// Output ports, in order.
    pub outputs: Vec<OutputSpec>,
    /// The filter description.
    pub filter: Filter,
    /// What the quantized implementation must achieve.
    pub budget: Budget,
    /// Cost-model and code hints.
    pub target: Target,
    /// Where the spec came from, for diagnostics.
    pub source: SourceInfo,
}

/// An input port: its name and exact format.
#[derive(Debug, Clone, PartialEq)]
pub struct PortSpec {
    /// Port name.
    pub name: String,
    /// Format of the raw codes.
    pub format: Format,
}

/// An output port: its name and, optionally, a format (else the optimizer picks it).
#[derive(Debug, Clone, PartialEq)]
pub struct OutputSpec {
    /// Port name.
    pub name: String,
    /// Given format, if any.
    pub format: Option<Format>,
}

/// Continuous or discrete time.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Time {
    /// `s`-domain; needs a discretization.
    Continuous,
    /// `z`-domain at `sample_rate_hz`.
    Discrete,
}

/// How a continuous filter becomes discrete.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Discretization {
    /// Zero-order hold (exact, matrix exponential).
    Zoh,
    /// Bilinear transform, optionally prewarped at a frequency in Hz.
    Tustin {
        /// Prewarp frequency, Hz.
        prewarp_hz: Option<f64>,
    },
}

/// The filter: its time domain, discretization and description.
#[derive(Debug, Clone)]
pub struct Filter {
    /// `time` (default discrete).
    pub time: Time,
    /// Present exactly when `time` is continuous.
    pub discretization: Option<Discretization>,
    /// The description by `type`.
    pub kind: FilterKind,
}

/// A covariance: a scalar (times identity) or a full matrix.
#[derive(Debug, Clone, PartialEq)]
pub enum Covariance {
    /// `s * I`.
    Scalar(f64),
    /// A square symmetric matrix.
    Matrix(DMatrix<f64>),
}

impl Covariance {
    /// As an `n x n` matrix.
    pub fn to_matrix(&self, n: usize) -> DMatrix<f64> {
        match self {
            Covariance::Scalar(s) => DMatrix::identity(n, n) * *s,
            Covariance::Matrix(m) => m.clone(),
        }
    }
}

/// Noise convention of a Kalman spec.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum NoiseConvention {
    /// `q`, `r` are the discrete covariances (default).
    Discrete,
    /// `q`, `r` are continuous intensities, discretized as MATLAB `kalmd` does.
    Continuous,
}

/// A steady-state Kalman estimator to design.
#[derive(Debug, Clone)]
pub struct KalmanSpec {
    /// Plant `A` (n x n).
    pub a: DMatrix<f64>,
    /// Plant input matrix (n x m); may have zero columns.
    pub b: DMatrix<f64>,
    /// Measurement matrix (p x n).
    pub c: DMatrix<f64>,
    /// Process-noise input matrix (n x g); default `b`.
    pub g: DMatrix<f64>,
    /// Process noise (g x g).
    pub q: Covariance,
    /// Measurement noise (p x p).
    pub r: Covariance,
    /// Estimated outputs `e x` (outputs x n); default `c`.
    pub e: DMatrix<f64>,
    /// Noise convention.
    pub noise: NoiseConvention,
}

/// The filter description, by `type`.
#[derive(Debug, Clone)]
pub enum FilterKind {
    /// `x' = A x + B u`, `y = C x + D u`.
    StateSpace {
        /// n x n
        a: DMatrix<f64>,
        /// n x inputs
        b: DMatrix<f64>,
        /// outputs x n
        c: DMatrix<f64>,
        /// outputs x inputs
        d: DMatrix<f64>,
    },
    /// SISO, descending powers; proper.
    TransferFunction {
        /// Numerator.
        num: Vec<f64>,
        /// Denominator (leading coefficient non-zero).
        den: Vec<f64>,
    },
    /// SISO zeros, poles and gain; conjugate pairs complete.
    Zpk {
        /// Zeros.
        zeros: Vec<Complex>,
        /// Poles.
        poles: Vec<Complex>,
        /// Gain.
        gain: f64,
    },
    /// Cascade of second-order sections `[b0, b1, b2, a0, a1, a2]`, normalized to `a0 = 1`.
    Sos {
        /// Sections, normalized.
        sections: Vec<[f64; 6]>,
    },
    /// FIR taps.
    Fir {
        /// Taps `h[0..]`.
        taps: Vec<f64>,
    },
    /// A Kalman estimator to design.
    Kalman(KalmanSpec),
    /// A complementary filter to design (`type = "complementary"`).
    Complementary(ComplementarySpec),
    /// A Kalman variant: weighted inputs or colored measurement noise (`type = "kalman"`).
    KalmanExt(KalmanExtSpec),
    /// A model-inversion compensator to design (`type = "inverse"`).
    Inverse(InverseSpec),
    /// An H2- or H∞-optimal fusion filter to design from models (`h2_fusion`, `hinf_fusion`).
    Fusion(FusionSpec),
}

impl FilterKind {
    /// The schema's `type` string.
    pub fn type_name(&self) -> &'static str {
        match self {
            FilterKind::StateSpace { .. } => "state_space",
            FilterKind::TransferFunction { .. } => "transfer_function",
            FilterKind::Zpk { .. } => "zpk",
            FilterKind::Sos { .. } => "sos",
            FilterKind::Fir { .. } => "fir",
            FilterKind::Kalman(_) => "kalman",
            FilterKind::Complementary(_) => "complementary",
            FilterKind::KalmanExt(_) => "kalman",
            FilterKind::Inverse(_) => "inverse",
            FilterKind::Fusion(f) => match f.norm {
                FusionNorm::H2 => "h2_fusion",
                FusionNorm::Hinf => "hinf_fusion",
            },
        }
    }
}

/// Overflow policy of the budget.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum OverflowPolicy {
    /// Nothing overflows for any input in range (L1 scaling), outputs included.
    Never,
    /// Every internal node is scaled so that it never overflows (L1, as `Never`); only the
    /// output ports saturate (clamp to their format). The error against the float reference
    /// clipped to the output format stays within the analytic bound (clipping is
    /// 1-Lipschitz).
    Saturate,
    /// Tighter statistical (L2) scaling of every node at `Budget::overflow_sigma` standard
    /// deviations of the uniform-noise response; every node saturates where it overflows,
    /// and the report counts the events on every stimulus. No guaranteed bound.
    SaturateInternal,
}

impl OverflowPolicy {
    /// The spec spelling.
    pub fn name(self) -> &'static str {
        match self {
            OverflowPolicy::Never => "never",
            OverflowPolicy::Saturate => "saturate",
            OverflowPolicy::SaturateInternal => "saturate_internal",
        }
    }
}

/// Optional RMS limits on the deterministic verification stimuli (`budget.output_error_rms_*`),
/// in output units, per output, against the float reference (clipped to the output format
/// where the output saturates).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct StimulusRms {
    /// `output_error_rms_chirp`: the 0.9 full-scale chirp, DC to Nyquist.
    pub chirp: Option<f64>,
    /// `output_error_rms_sine`: the 0.9 full-scale sine at the peak-gain frequency.
    pub sine: Option<f64>,
    /// `output_error_rms_step`: zero, then the largest, then the smallest code.
    pub step: Option<f64>,
}

/// The most channels a TDM wrapper may serve (`target.channels`): the states live in
/// register arrays / distributed RAM indexed by the channel.
pub const MAX_CHANNELS: u32 = 4096;

/// Where the chirp and sine RMS limits of a saturating design (`saturate`,
/// `saturate_internal`) default to when the spec gives none: this many times
/// `output_error_rms` (where values clip, a narrow-band signal must not cost much more
/// than noise). With `never` nothing clips, and they apply only when given.
pub const DEFAULT_STIMULUS_RMS_FACTOR: f64 = 3.0;

/// The budget the quantized implementation must meet.
#[derive(Debug, Clone, PartialEq)]
pub struct Budget {
    /// RMS of (bit-true - float) per output, uniform full-range inputs.
    pub output_error_rms: f64,
    /// Guaranteed bound on |bit-true - float| (float clipped to saturating outputs), if asked for.
    pub output_error_max: Option<f64>,
    /// Quantized poles must lie inside this radius.
    pub pole_radius_max: Option<f64>,
    /// Overflow policy.
    pub overflow: OverflowPolicy,
    /// Standard deviations of the L2 scaling, exactly when `overflow = "saturate_internal"`.
    pub overflow_sigma: Option<f64>,
    /// Bound on the steady-state error (drift) for a constant input, if asked for.
    pub output_error_dc: Option<f64>,
    /// RMS limits on the chirp, sine and step stimuli.
    pub stimulus_rms: StimulusRms,
    /// Frequency-response limits on the quantized filter (`[[budget.response]]`), in spec
    /// order; empty when the spec gives none.
    pub response: Vec<ResponseLimit>,
    /// `keep_unit_circle_zeros`: only structures whose quantization keeps the float
    /// filter's zeros on the unit circle exactly (through coefficient ties) are candidates.
    pub keep_unit_circle_zeros: bool,
}

/// What a `[[budget.response]]` entry limits over its band.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum ResponseKind {
    /// `ripple_db`: pass band: the largest minus the smallest magnitude of the quantized
    /// response over the band, in dB (peak to peak, as scipy's `rp`), at most this.
    Ripple(f64),
    /// `attenuation_db`: stop band: the quantized magnitude stays this many dB below the
    /// float filter's peak gain (its largest magnitude over all frequencies) on the band.
    Attenuation(f64),
    /// `deviation_db`: `|20 log10 |H_q / H_float||` at most this over the band.
    Deviation(f64),
}

impl ResponseKind {
    /// The spec key (`ripple_db`, `attenuation_db`, `deviation_db`).
    pub fn key(&self) -> &'static str {
        match self {
            ResponseKind::Ripple(_) => "ripple_db",
            ResponseKind::Attenuation(_) => "attenuation_db",
            ResponseKind::Deviation(_) => "deviation_db",
        }
    }

    /// The limit, dB.
    pub fn limit_db(&self) -> f64 {
        match *self {
            ResponseKind::Ripple(x) | ResponseKind::Attenuation(x) | ResponseKind::Deviation(x) => {
                x
            }
        }
    }
}

/// One `[[budget.response]]` entry: a limit on the quantized filter's magnitude response
/// over a frequency band, for one path or for every path.
#[derive(Debug, Clone, PartialEq)]
pub struct ResponseLimit {
    /// The band `[lo, hi]`, Hz, `0 <= lo < hi <= sample_rate_hz / 2`.
    pub band_hz: (f64, f64),
    /// What is limited.
    pub kind: ResponseKind,
    /// The input of the path (index into the inputs); `None`: every input.
    pub input: Option<usize>,
    /// The output of the path (index into the outputs); `None`: every output.
    pub output: Option<usize>,
}

impl Budget {
    /// A budget with only the RMS error given (every other key at its default).
    pub fn rms(output_error_rms: f64) -> Budget {
        Budget {
            output_error_rms,
            output_error_max: None,
            pole_radius_max: None,
            overflow: OverflowPolicy::Never,
            overflow_sigma: None,
            output_error_dc: None,
            stimulus_rms: StimulusRms::default(),
            response: Vec::new(),
            keep_unit_circle_zeros: false,
        }
    }

    /// The RMS limit of a named verification stimulus (`noise`, `chirp`, `sine`, `step`),
    /// and whether the spec gave it (`false`: the default of a saturating design,
    /// [`DEFAULT_STIMULUS_RMS_FACTOR`] times `output_error_rms` on the chirp and the sine).
    /// `None`: no RMS limit.
    pub fn stimulus_rms_limit(&self, stimulus: &str) -> Option<(f64, bool)> {
        let given = match stimulus {
            "noise" => return Some((self.output_error_rms, true)),
            "chirp" => self.stimulus_rms.chirp,
            "sine" => self.stimulus_rms.sine,
            "step" => self.stimulus_rms.step,
            _ => return None,
        };
        match (given, stimulus) {
            (Some(v), _) => Some((v, true)),
            (None, "chirp" | "sine") if self.overflow != OverflowPolicy::Never => {
                Some((DEFAULT_STIMULUS_RMS_FACTOR * self.output_error_rms, false))
            }
            _ => None,
        }
    }

    /// Every error limit multiplied by `k` (the RMS, the maximum, the DC error and the
    /// per-stimulus RMS limits): a budget point of `qforge explore`.
    pub fn scaled(&self, k: f64) -> Budget {
        let s = |v: Option<f64>| v.map(|x| x * k);
        Budget {
            output_error_rms: self.output_error_rms * k,
            output_error_max: s(self.output_error_max),
            output_error_dc: s(self.output_error_dc),
            stimulus_rms: StimulusRms {
                chirp: s(self.stimulus_rms.chirp),
                sine: s(self.stimulus_rms.sine),
                step: s(self.stimulus_rms.step),
            },
            ..self.clone()
        }
    }
}

/// Hints for the cost model and emitted code.
#[derive(Debug, Clone, PartialEq)]
pub struct Target {
    /// DSP multiplier operand widths, sorted ascending (`18x25` -> `(18, 25)`).
    pub multiplier: (u32, u32),
    /// Rounding of every quantization.
    pub rounding: Rounding,
    /// The FPGA clock, Hz (`None`: unknown, the parallel datapath is emitted).
    pub clock_hz: Option<f64>,
    /// The most DSP blocks the design may use.
    pub dsp_blocks: Option<u32>,
    /// The device family of the synthesis estimate.
    pub device: Option<Device>,
    /// The architecture asked for.
    pub architecture: ArchitectureRequest,
    /// Channels of the AXI4-Stream wrapper (time-division multiplexing, TDM): one
    /// parallel core serves this many independent filters, one state copy each (1: no TDM).
    pub channels: u32,
    /// This design's own measured fmax, which replaces the device's planning figure
    /// (`qforge design --synth` re-plans with it); `None`: the planning table
    /// (`crate::cost::fmax`).
    pub measured_fmax: Option<MeasuredFmax>,
}

/// A placed fmax of the design itself that the schedule is re-planned for.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct MeasuredFmax {
    /// Hz.
    pub hz: f64,
    /// What was measured, with which tool, in a sentence.
    pub source: String,
}

impl Default for Target {
    fn default() -> Self {
        Target {
            multiplier: (18, 25),
            rounding: Rounding::Nearest,
            clock_hz: None,
            dsp_blocks: None,
            device: None,
            architecture: ArchitectureRequest::Auto,
            channels: 1,
            measured_fmax: None,
        }
    }
}

/// Where a spec came from: the file name and where each field sits in it.
#[derive(Debug, Clone, Default)]
pub struct SourceInfo {
    /// The path as the user gave it.
    pub file: PathBuf,
    /// 1-based (line, column) of each field path that has a known position
    /// (`filter.a`, `input[1].format`, ...). Empty for JSON and for specs built in code.
    pub spans: BTreeMap<String, (usize, usize)>,
}

impl Spec {
    /// A diagnostic about `field` of this spec, located when the field's position is known
    /// (falling back to the nearest enclosing field that has one).
    pub fn diag(&self, field: &str, message: impl Into<String>) -> Diagnostic {
        let mut d = Diagnostic::new(self.source.file.display().to_string(), field, message);
        let mut key = field.to_string();
        loop {
            if let Some(&(l, c)) = self.source.spans.get(&key) {
                d = d.at(l, c);
                break;
            }
            match key.rfind(['.', '[']) {
                Some(i) => key.truncate(i),
                None => break,
            }
        }
        d
    }

    /// A spec error about `field`.
    pub fn error(&self, field: &str, message: impl Into<String>, help: Option<&str>) -> Error {
        let mut d = self.diag(field, message);
        if let Some(h) = help {
            d = d.with_help(h);
        }
        Error::Spec(Box::new(d))
    }

    /// Sample period `1 / sample_rate_hz`, seconds.
    pub fn sample_period(&self) -> f64 {
        1.0 / self.sample_rate_hz
    }
}

/// Reads and validates a spec file (`.toml` or `.json`), its budget included.
pub fn load(path: &Path) -> Result<Spec> {
    let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
    parse(&text, path)
}

/// Reads a spec file for its filter alone (`qforge inspect`, `simulate --float`): every
/// field but the budget is validated; a budget with an error (or none) becomes
/// [`Budget::unset`], which nothing designs from. The float reference never depends on the
/// budget.
pub fn load_filter(path: &Path) -> Result<Spec> {
    let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
    parse_filter(&text, path)
}

/// Parses and validates spec text; `path` names the file in diagnostics and its extension
/// picks the syntax (`.json` is JSON, anything else TOML).
pub fn parse(text: &str, path: &Path) -> Result<Spec> {
    let (mut spec, budget) = read::parse(text, path)?;
    spec.budget = budget?;
    Ok(spec)
}

/// As [`parse`], with the budget unchecked (see [`load_filter`]).
pub fn parse_filter(text: &str, path: &Path) -> Result<Spec> {
    let (mut spec, budget) = read::parse(text, path)?;
    if let Ok(b) = budget {
        spec.budget = b;
    }
    Ok(spec)
}

impl Budget {
    /// The placeholder budget of a spec read by [`load_filter`] whose budget did not
    /// validate: a NaN RMS that [`Budget::require`] refuses.
    pub fn unset() -> Budget {
        Budget::rms(f64::NAN)
    }

    /// This budget, unless it is [`Budget::unset`] (an error naming the spec's budget: the
    /// caller read the spec with [`load_filter`] and must read it with [`load`] to design).
    pub fn require(&self, spec_file: &str) -> Result<&Budget> {
        if self.output_error_rms.is_finite() {
            Ok(self)
        } else {
            Err(Error::Spec(Box::new(
                Diagnostic::new(spec_file, "budget", "the spec's budget was not validated")
                    .with_help("read the spec with spec::load (which checks the budget) before designing from it"),
            )))
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const MIN: &str = r#"
version = 1
name = "ss"
sample_rate_hz = 1000.0
[[input]]
name = "u"
format = "s16.15"
[[input]]
name = "v"
format = "u8.8"
[[output]]
name = "y"
[filter]
type = "state_space"
a = [[0.5]]
b = [[1, 2]]
c = [[1.0]]
[budget]
output_error_rms = 1e-4
"#;

    fn spec(text: &str) -> Spec {
        parse(text, Path::new("t.toml")).unwrap_or_else(|e| panic!("{e}"))
    }

    #[test]
    fn defaults_are_applied() {
        let s = spec(MIN);
        assert_eq!(s.description, "");
        assert_eq!(s.filter.time, Time::Discrete);
        assert_eq!(s.filter.discretization, None);
        assert_eq!(s.budget.overflow, OverflowPolicy::Never);
        assert_eq!(s.budget.output_error_max, None);
        assert_eq!(s.target, Target::default());
        assert_eq!(s.inputs[1].format, Format::u(8, 8));
        let FilterKind::StateSpace { b, d, .. } = &s.filter.kind else {
            panic!("kind")
        };
        assert_eq!(b[(0, 1)], 2.0, "integers are numbers");
        assert_eq!(d, &DMatrix::zeros(1, 2));
    }

    #[test]
    fn kalman_defaults() {
        let text = MIN
            .replace(
                "type = \"state_space\"",
                "type = \"kalman\"\nq = 1.0\nr = 2.0",
            )
            .replace("b = [[1, 2]]", "b = [[1]]");
        let s = spec(&text);
        let FilterKind::Kalman(k) = &s.filter.kind else {
            panic!("kind")
        };
        assert_eq!(k.g, k.b);
        assert_eq!(k.e, k.c);
        assert_eq!(k.noise, NoiseConvention::Discrete);
        assert_eq!(k.r.to_matrix(1)[(0, 0)], 2.0);
    }

    #[test]
    fn spans_feed_later_diagnostics() {
        let s = spec(MIN);
        assert_eq!(s.source.spans.get("filter.a"), Some(&(15, 5)));
        let d = s.diag("filter.a[0][0]", "unstable");
        assert_eq!((d.line, d.column), (Some(15), Some(7)));
        let d = s.diag("filter.not_there", "x");
        assert_eq!(d.line, Some(13), "falls back to [filter]");
        let e = s.error("filter.b", "bad", Some("fix it"));
        assert!(
            e.to_string().starts_with("t.toml:16:5: filter.b: bad"),
            "{e}"
        );
    }

    #[test]
    fn never_panics_on_truncated_or_garbled_input() {
        let examples = concat!(env!("CARGO_MANIFEST_DIR"), "/../examples");
        let mut texts = vec![MIN.to_string()];
        if let Ok(dir) = std::fs::read_dir(examples) {
            for e in dir.flatten() {
                if let Ok(t) = std::fs::read_to_string(e.path()) {
                    texts.push(t);
                }
            }
        }
        for t in &texts {
            for cut in (0..t.len()).step_by(13).filter(|i| t.is_char_boundary(*i)) {
                let _ = parse(&t[..cut], Path::new("t.toml"));
                let garbled: String = t
                    .char_indices()
                    .map(|(i, c)| if i == cut { ']' } else { c })
                    .collect();
                let _ = parse(&garbled, Path::new("t.toml"));
                let zeroed: String = t
                    .char_indices()
                    .map(|(i, c)| {
                        if i == cut && c.is_ascii_digit() {
                            '0'
                        } else {
                            c
                        }
                    })
                    .collect();
                let _ = parse(&zeroed, Path::new("t.toml"));
            }
        }
        let json = r#"{"version": 1, "name": "a", "sample_rate_hz": 1, "input": [{"name": "x", "format": "s8.7"}], "output": [{"name": "y"}], "filter": {"type": "fir", "taps": [1]}, "budget": {"output_error_rms": 1}}"#;
        assert!(parse(json, Path::new("a.json")).is_ok());
        for cut in 0..json.len() {
            let _ = parse(&json[..cut], Path::new("a.json"));
        }
    }
}
