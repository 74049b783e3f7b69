//! Co-simulation: run each backend's generated code on the design folder's vectors with the
//! real tools (Icarus Verilog, Verilator, GHDL, gcc/clang) and compare every output sample
//! with the bit-true model's (`vectors/<stimulus>.out.csv`), with `==`.

use crate::error::{Error, Result};
use crate::util::csvio::read_raw;
use std::path::{Path, PathBuf};
use std::process::Command;

pub mod all;
pub mod axis_rtl;
pub mod c;
pub mod rust;
pub mod vectors;
pub mod verilog;
pub mod vhdl;

/// How the test bench drives `en`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum EnMode {
    /// `en` high on every clock: one sample per clock.
    Held,
    /// `en` pulsed with gaps of varying length between samples.
    Gaps,
}

impl EnMode {
    /// Both modes.
    pub const ALL: [EnMode; 2] = [EnMode::Held, EnMode::Gaps];

    /// Short name (`held`, `gaps`).
    pub fn name(self) -> &'static str {
        match self {
            EnMode::Held => "held",
            EnMode::Gaps => "gaps",
        }
    }
}

/// The outcome of one backend on one stimulus.
#[derive(Debug, Clone, PartialEq, Eq, serde::Serialize)]
pub enum Verdict {
    /// Every output sample matched.
    Pass {
        /// Samples compared.
        samples: usize,
    },
    /// The first mismatching sample.
    Mismatch {
        /// Sample index (0-based, data rows).
        sample: usize,
        /// Output port.
        port: String,
        /// The bit-true model's code.
        expected: i64,
        /// The backend's code.
        got: i64,
    },
    /// The backend produced no comparable output (tool failure, wrong row count, ...).
    Failed {
        /// What happened.
        message: String,
    },
}

/// One line of `qforge verify`.
#[derive(Debug, Clone, PartialEq, Eq, serde::Serialize)]
pub struct BackendResult {
    /// Backend, e.g. `icarus`, `verilator`, `ghdl`, `gcc`, `clang`.
    pub backend: String,
    /// Stimulus name (and `en` mode), e.g. `noise/gaps`.
    pub stimulus: String,
    /// What happened.
    pub verdict: Verdict,
}

/// Finds a tool on PATH, or says how to install it.
pub fn tool(name: &str, debian_package: &str) -> Result<PathBuf> {
    let path = std::env::var_os("PATH").unwrap_or_default();
    for dir in std::env::split_paths(&path) {
        let p = dir.join(name);
        if p.is_file() {
            return Ok(p);
        }
    }
    Err(Error::Tool {
        tool: name.to_string(),
        message: format!("not found on PATH; install it with `apt-get install -y {debian_package}` (Debian) and retry"),
    })
}

/// `path` made absolute against the current directory (for tools that run elsewhere).
pub fn absolute(path: &Path) -> Result<PathBuf> {
    std::path::absolute(path).map_err(|e| Error::io(path, e))
}

/// Runs a command, returning stdout. A tool that cannot be started is `Error::Tool`
/// (missing, exit 2); one that ran and failed is `Error::ToolFailed` carrying its output.
pub fn run(cmd: &mut Command, what: &str) -> Result<String> {
    let out = cmd.output().map_err(|e| Error::Tool {
        tool: what.to_string(),
        message: format!("cannot start: {e}"),
    })?;
    if !out.status.success() {
        return Err(Error::ToolFailed {
            tool: what.to_string(),
            message: format!(
                "{}:\n{}{}",
                out.status,
                String::from_utf8_lossy(&out.stdout),
                String::from_utf8_lossy(&out.stderr)
            ),
        });
    }
    Ok(String::from_utf8_lossy(&out.stdout).into_owned())
}

/// Compares a backend's output CSV with the model's, sample by sample, with `==`.
pub fn compare(expected: &Path, got: &Path) -> Result<Verdict> {
    let (he, re) = read_raw(expected)?;
    let (hg, rg) = match read_raw(got) {
        Ok(x) => x,
        Err(e) => {
            return Ok(Verdict::Failed {
                message: format!("unreadable output: {e}"),
            })
        }
    };
    if he != hg {
        return Ok(Verdict::Failed {
            message: format!("output header {hg:?}, expected {he:?}"),
        });
    }
    for (k, (e, g)) in re.iter().zip(&rg).enumerate() {
        for (j, (a, b)) in e.iter().zip(g).enumerate() {
            if a != b {
                return Ok(Verdict::Mismatch {
                    sample: k,
                    port: he[j].clone(),
                    expected: *a,
                    got: *b,
                });
            }
        }
        if e.len() != g.len() {
            return Ok(Verdict::Failed {
                message: format!("row {k} has {} values, expected {}", g.len(), e.len()),
            });
        }
    }
    if re.len() != rg.len() {
        return Ok(Verdict::Failed {
            message: format!("{} output samples, expected {}", rg.len(), re.len()),
        });
    }
    Ok(Verdict::Pass { samples: re.len() })
}

/// A `Failed` verdict with `message` for every stimulus of a backend that could not be
/// built or run (`<stimulus>/held`: the C and Rust backends run `en` held only).
pub(crate) fn fail_all(backend: &str, stimuli: &[String], message: &str) -> Vec<BackendResult> {
    stimuli
        .iter()
        .map(|s| BackendResult {
            backend: backend.to_string(),
            stimulus: format!("{s}/held"),
            verdict: Verdict::Failed {
                message: message.to_string(),
            },
        })
        .collect()
}
