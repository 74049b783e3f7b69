//! `qforge verify DIR`: every backend on every vector of a design folder, the Verilator
//! lint, the Yosys synthesis check and the Cortex-M4 build; results merged into
//! `report.json`.

use super::{BackendResult, Verdict};
use crate::error::{Error, Result};
use qforge_model::Design;
use serde::Serialize;
use std::path::Path;

/// Everything `qforge verify` found.
#[derive(Debug, Clone, Serialize)]
pub struct VerifyAll {
    /// One line per backend and stimulus (and `en` mode).
    pub results: Vec<BackendResult>,
    /// Verilator `--lint-only -Wall` warnings on the emitted module (must be empty).
    pub lint_warnings: Vec<String>,
    /// Yosys generic synthesis: cells and multipliers.
    pub synthesis_generic: Option<super::verilog::SynthStats>,
    /// Cortex-M4 code size of the emitted C, when the cross compiler is installed.
    pub arm_size: Option<super::c::ArmSize>,
    /// What was skipped and why (a missing optional tool).
    pub notes: Vec<String>,
}

impl VerifyAll {
    /// Whether every backend matched every sample, the lint is clean and synthesis passed.
    pub fn passed(&self) -> bool {
        self.results
            .iter()
            .all(|r| matches!(r.verdict, Verdict::Pass { .. }))
            && self.lint_warnings.is_empty()
            && self.synthesis_generic.is_some()
    }
}

/// The stimuli of a design folder: the stems of `vectors/*.in.csv`, sorted.
pub fn stimuli(dir: &Path) -> Result<Vec<String>> {
    stimuli_in(&dir.join("vectors"))
}

/// The stems of `vdir/*.in.csv`, sorted (each must have its `.out.csv`).
pub fn stimuli_in(vdir: &Path) -> Result<Vec<String>> {
    let vdir = vdir.to_path_buf();
    let rd = std::fs::read_dir(&vdir).map_err(|e| Error::io(&vdir, e))?;
    let mut v: Vec<String> = rd
        .filter_map(|e| e.ok())
        .filter_map(|e| {
            e.file_name()
                .to_str()
                .and_then(|n| n.strip_suffix(".in.csv"))
                .map(str::to_string)
        })
        .collect();
    v.sort();
    if v.is_empty() {
        return Err(Error::Usage(format!(
            "{}: no vectors (*.in.csv); regenerate the folder with `qforge design SPEC --out DIR`",
            vdir.display()
        )));
    }
    for stim in &v {
        let out = vdir.join(format!("{stim}.out.csv"));
        if !out.is_file() {
            return Err(Error::Usage(format!(
                "{}: missing (the model's expected outputs of {stim}.in.csv); write vectors with `qforge vectors DIR --out {}`",
                out.display(),
                vdir.display()
            )));
        }
    }
    Ok(v)
}

/// `qforge verify DIR --rtl FILE...`: the user's Verilog (`rtl`) in the design's test
/// bench on one simulator, every vector of `rtl.vectors` (default `DIR/vectors`) in both
/// `en` modes, compared with the model's outputs. Missing tools and bad paths are errors;
/// mismatches and tool failures on the user's files are in the results.
pub fn verify_rtl(
    dir: &Path,
    design: &Design,
    rtl: &super::verilog::Rtl,
    sim: super::verilog::Simulator,
) -> Result<Vec<BackendResult>> {
    let vdir = rtl.vectors.clone().unwrap_or_else(|| dir.join("vectors"));
    let stim = stimuli_in(&vdir)?;
    super::verilog::run_rtl(dir, design, &stim, rtl, sim)
}

/// Runs every backend. Missing required tools are `Error::Tool` (exit 2); mismatches are
/// in the result (the caller exits 1).
pub fn verify_dir(dir: &Path, design: &Design) -> Result<VerifyAll> {
    for sub in ["hdl", "c", "rust"] {
        if !dir.join(sub).is_dir() {
            return Err(Error::Usage(format!(
                "{}: no generated code ({sub}/ missing); regenerate the folder with `qforge design SPEC --out DIR`",
                dir.display()
            )));
        }
    }
    let stim = stimuli(dir)?;
    let mut results = Vec::new();
    results.extend(super::verilog::run_icarus(dir, design, &stim)?);
    results.extend(super::verilog::run_verilator(dir, design, &stim)?);
    results.extend(super::vhdl::run(dir, design, &stim)?);
    results.extend(super::c::run(dir, design, &stim)?);
    results.extend(super::rust::run(dir, design, &stim)?);
    let lint_warnings = super::verilog::lint_verilator(dir, design)?;
    let synthesis_generic = Some(super::verilog::synth_yosys(dir, design)?);
    let arm_size = super::c::cross_size_arm(dir, design)?;
    Ok(VerifyAll {
        results,
        lint_warnings,
        synthesis_generic,
        arm_size,
        notes: super::c::notes(),
    })
}

/// Adds the synthesis figures and the ARM code size to `dir/report.json`.
pub fn update_report(dir: &Path, v: &VerifyAll) -> Result<()> {
    let path = dir.join("report.json");
    let text = std::fs::read_to_string(&path).map_err(|e| Error::io(&path, e))?;
    let mut r: serde_json::Value = serde_json::from_str(&text)
        .map_err(|e| Error::Usage(format!("{}: not JSON: {e}", path.display())))?;
    if let Some(obj) = r.as_object_mut() {
        if let Some(s) = &v.synthesis_generic {
            let synth = obj
                .entry("synthesis")
                .or_insert_with(|| serde_json::json!({}));
            synth["generic"] = serde_json::to_value(s).unwrap_or_default();
        }
        if let Some(a) = &v.arm_size {
            obj.insert(
                "c_cortex_m4_size".into(),
                serde_json::to_value(a).unwrap_or_default(),
            );
        }
        let passed = v
            .results
            .iter()
            .filter(|r| matches!(r.verdict, Verdict::Pass { .. }))
            .count();
        obj.insert(
            "cosimulation".into(),
            serde_json::json!({ "runs": v.results.len(), "passed": passed, "lint_warnings": v.lint_warnings.len(), "notes": v.notes, "backends": backends(v) }),
        );
    }
    let mut out = serde_json::to_string_pretty(&r)
        .map_err(|e| Error::Internal(format!("verification report serialization: {e}")))?;
    out.push('\n');
    crate::util::csvio::write_atomic(&path, out.as_bytes())
}

/// Per backend: runs, passed, and the first failure's line (`report.json`
/// `cosimulation.backends`, which the report's summary shows).
fn backends(v: &VerifyAll) -> serde_json::Map<String, serde_json::Value> {
    let mut m = serde_json::Map::new();
    for r in &v.results {
        let e = m
            .entry(r.backend.clone())
            .or_insert_with(|| serde_json::json!({ "runs": 0, "passed": 0 }));
        e["runs"] = (e["runs"].as_u64().unwrap_or(0) + 1).into();
        if matches!(r.verdict, Verdict::Pass { .. }) {
            e["passed"] = (e["passed"].as_u64().unwrap_or(0) + 1).into();
        } else if e.get("first_failure").is_none() {
            e["first_failure"] = line(r).into();
        }
    }
    m
}

/// One printable line per result.
pub fn line(r: &BackendResult) -> String {
    match &r.verdict {
        Verdict::Pass { samples } => format!(
            "PASS {:<16} {:<28} {samples} samples",
            r.backend, r.stimulus
        ),
        Verdict::Mismatch {
            sample,
            port,
            expected,
            got,
        } => {
            format!(
                "FAIL {:<16} {:<28} sample {sample}, port {port}: expected {expected}, got {got}",
                r.backend, r.stimulus
            )
        }
        Verdict::Failed { message } => {
            format!("FAIL {:<16} {:<28} {message}", r.backend, r.stimulus)
        }
    }
}
