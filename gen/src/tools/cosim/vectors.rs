//! `qforge vectors DIR --stimulus KIND --samples N --out DIR`: raw test vectors of any
//! length for a user's own bench, in the format the generated benches read
//! (`<name>.in.csv`: a header of input port names, one row of raw codes per sample;
//! `<name>.out.csv`: the bit-true model's raw output codes from the zero state).
//!
//! The default length covers the design's slowest time constant: `tau = -1 / ln r`
//! samples for the largest pole radius `r` of the quantized datapath; the default is
//! `max(1024, 5 tau)` (a step settles to e^-5 = 0.7 % in 5 tau), capped at
//! [`DEFAULT_CAP`] samples (the message says when the cap cut it short).

use crate::check::measure::{self, Stimulus};
use crate::error::{Error, Result};
use crate::realize::float_datapath::FloatDatapath;
use qforge_model::{Design, Format};
use std::path::{Path, PathBuf};

/// The shortest default vector.
pub const DEFAULT_MIN: usize = 1024;
/// Time constants the default length covers.
pub const TIME_CONSTANTS: f64 = 5.0;
/// The longest default vector (2^20 samples: about 10 s of Icarus per `en` mode on a
/// small design; longer ones on request with `--samples`).
pub const DEFAULT_CAP: usize = 1 << 20;

/// The longest level of the design folder's `vectors/step` (two levels of it per step
/// vector): the folder's vectors run on every backend in both `en` modes in CI, so they
/// cover the slowest time constant only up to this; `qforge vectors` writes longer ones.
pub const FOLDER_STEP_HOLD_CAP: usize = 8192;

/// The hold length of each level of the design folder's step vector: at least `min`,
/// else 3 time constants (95 % settled), at most [`FOLDER_STEP_HOLD_CAP`].
pub fn folder_step_hold(design: &Design, min: usize) -> usize {
    let tau = slowest_time_constant(design).unwrap_or(f64::INFINITY);
    let want = (3.0 * tau).ceil().min(FOLDER_STEP_HOLD_CAP as f64) as usize;
    want.max(min)
}

/// The stimulus of `qforge vectors`.
#[derive(Debug, Clone, PartialEq)]
pub enum Kind {
    /// Uniform full-range noise (the design's seed).
    Noise,
    /// A linear sweep from DC to Nyquist at 0.9 of full scale.
    Chirp,
    /// A sine at the peak-gain frequency, phased so the paths add up.
    Sine,
    /// Zero for 8 samples, then the largest code for half the rest, then the smallest.
    Step,
    /// The sign-matched worst cases of every output and state (their own lengths, up to
    /// the samples asked for).
    Worst,
    /// Inputs from a CSV (header of input port names; real values, or raw codes with
    /// `raw`), as `qforge simulate` reads them.
    File {
        /// The CSV.
        path: PathBuf,
        /// Raw integer codes instead of real values.
        raw: bool,
    },
}

impl Kind {
    /// `noise|chirp|sine|step|worst`, anything else a file name.
    pub fn parse(s: &str, raw: bool) -> Kind {
        match s {
            "noise" => Kind::Noise,
            "chirp" => Kind::Chirp,
            "sine" => Kind::Sine,
            "step" => Kind::Step,
            "worst" => Kind::Worst,
            other => Kind::File {
                path: PathBuf::from(other),
                raw,
            },
        }
    }
}

/// The slowest time constant of the design's datapath in samples (`-1 / ln r` for its
/// largest pole radius `r`; 0 for a FIR), or `None` when it does not decay (`r >= 1`) or
/// cannot be computed.
pub fn slowest_time_constant(design: &Design) -> Option<f64> {
    let ns = FloatDatapath::from_design(design).node_system().ok()?;
    if ns.a.nrows() == 0 {
        return Some(0.0);
    }
    let r = ns.io_system().max_pole_radius().ok()?;
    if r == 0.0 {
        Some(0.0)
    } else if r < 1.0 {
        Some(-1.0 / r.ln())
    } else {
        None
    }
}

/// The default length and, when the cap cut it, the length the time constant asked for.
pub fn default_samples(design: &Design) -> (usize, Option<f64>) {
    match slowest_time_constant(design) {
        Some(tau) => {
            let want = (TIME_CONSTANTS * tau).ceil().max(DEFAULT_MIN as f64);
            if want > DEFAULT_CAP as f64 {
                (DEFAULT_CAP, Some(want))
            } else {
                (want as usize, None)
            }
        }
        None => (DEFAULT_CAP, Some(f64::INFINITY)),
    }
}

/// The stimuli of `kind`, `samples` long (the worst cases: at most that long).
pub fn stimuli(design: &Design, kind: &Kind, samples: usize) -> Result<Vec<Stimulus>> {
    let formats: Vec<Format> = design.inputs.iter().map(|p| p.format).collect();
    let m = formats.len();
    let n = samples.max(1);
    let node_system = || {
        FloatDatapath::from_design(design)
            .node_system()
            .map_err(|e| Error::Internal(format!("{}: datapath: {e}", design.name)))
    };
    Ok(match kind {
        Kind::Noise => vec![Stimulus::new(
            "noise",
            m,
            measure::uniform_noise(&formats, n, measure::DEFAULT_SEED),
        )],
        Kind::Chirp => vec![Stimulus::new("chirp", m, measure::chirp(&formats, n))],
        Kind::Step => {
            let lead = 8.min(n);
            vec![Stimulus::new(
                "step",
                m,
                measure::step(&formats, lead, (n - lead) / 2),
            )]
        }
        Kind::Sine => {
            let ss = node_system()?.io_system();
            let (w, phase) = measure::peak_gain_frequency(&ss, &[], &[]).unwrap_or((0.0, vec![]));
            vec![Stimulus::new(
                "sine",
                m,
                measure::sine(&formats, n, w, &phase),
            )]
        }
        Kind::Worst => {
            let pad = measure::WORST_CASE_PAD;
            let (v, _) = measure::all_worst_cases(&node_system()?, &formats, n.max(pad + 1) - pad);
            v
        }
        Kind::File { path, raw } => {
            let cols: Vec<crate::util::csvio::Column> = design
                .inputs
                .iter()
                .map(|p| crate::util::csvio::Column {
                    name: p.name.clone(),
                    format: p.format,
                })
                .collect();
            let t = crate::util::csvio::read_inputs(path, &cols, *raw)?;
            let name = path
                .file_stem()
                .and_then(|s| s.to_str())
                .map(|s| s.strip_suffix(".in").unwrap_or(s).to_string())
                .filter(|s| !s.is_empty())
                .unwrap_or_else(|| "file".into());
            vec![Stimulus::new(name, m, t.codes)]
        }
    })
}

/// Writes the vectors of `kind` into `out` (created if missing; files of the same names
/// replaced): returns the files written.
pub fn write(design: &Design, kind: &Kind, samples: usize, out: &Path) -> Result<Vec<PathBuf>> {
    let stim = stimuli(design, kind, samples)?;
    measure::write_vectors(out, design, &stim, usize::MAX)
}
