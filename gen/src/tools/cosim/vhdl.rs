//! Co-simulation of the VHDL backend with GHDL (backend name `ghdl`).
//!
//! `hdl/<name>.vhd` and `hdl/tb_<name>.vhd` are analysed (`ghdl -a --std=08`) and
//! elaborated once in a temporary work directory; ONE `ghdl -r` then replays every
//! stimulus in both `en` modes (the test bench reads a list file), because GHDL (mcode) is
//! slow to start and to simulate. The output CSVs are compared with the model's.

use super::{compare, tool, BackendResult, EnMode, Verdict};
use crate::error::{Error, Result};
use crate::util::scratch::scratch_dir;
use qforge_model::Design;
use std::path::Path;
use std::process::Command;

/// The backend name in results.
pub const BACKEND: &str = "ghdl";

/// Runs GHDL on the design folder `dir` (emitted `hdl/` and `vectors/`) for every stimulus
/// in both `en` modes; one result per stimulus and mode (`<stim>/held`, `<stim>/gaps`).
///
/// Errors: GHDL missing (`Error::Tool` with the install command), or an I/O failure of the
/// temporary directory. A compile or simulation failure gives `Verdict::Failed` results.
pub fn run(dir: &Path, design: &Design, stimuli: &[String]) -> Result<Vec<BackendResult>> {
    run_modes(dir, design, stimuli, &EnMode::ALL)
}

/// As [`run`], restricted to the given `en` modes.
pub fn run_modes(
    dir: &Path,
    design: &Design,
    stimuli: &[String],
    modes: &[EnMode],
) -> Result<Vec<BackendResult>> {
    let jobs: Vec<(String, EnMode)> = stimuli
        .iter()
        .flat_map(|s| modes.iter().map(move |m| (s.clone(), *m)))
        .collect();
    run_jobs(dir, design, &jobs)
}

/// As [`run`], for an explicit list of (stimulus, mode) pairs, in one GHDL run.
pub fn run_jobs(
    dir: &Path,
    design: &Design,
    jobs: &[(String, EnMode)],
) -> Result<Vec<BackendResult>> {
    let ghdl = tool("ghdl", "ghdl")?;
    let tmp = scratch_dir("ghdl")?;
    let work = tmp.path();
    let failed = |message: String| -> Vec<BackendResult> {
        jobs.iter()
            .map(|(s, m)| BackendResult {
                backend: BACKEND.to_string(),
                stimulus: format!("{s}/{}", m.name()),
                verdict: Verdict::Failed {
                    message: message.clone(),
                },
            })
            .collect()
    };
    let name = &design.name;
    // GHDL runs in the temporary directory: the sources by absolute path.
    let hdl = super::absolute(dir)?.join("hdl");
    let sources = [
        hdl.join(format!("{name}.vhd")),
        hdl.join(format!("tb_{name}.vhd")),
    ];
    for s in &sources {
        if !s.is_file() {
            return Ok(failed(format!("{} is missing", s.display())));
        }
    }
    let std_args = ["--std=08", "--workdir=."];
    let mut analyse = Command::new(&ghdl);
    analyse
        .current_dir(work)
        .arg("-a")
        .args(std_args)
        .args(&sources);
    if let Err(e) = super::run(&mut analyse, "ghdl -a") {
        return Ok(failed(e.to_string()));
    }
    let mut elab = Command::new(&ghdl);
    elab.current_dir(work)
        .arg("-e")
        .args(std_args)
        .arg(format!("tb_{name}"));
    if let Err(e) = super::run(&mut elab, "ghdl -e") {
        return Ok(failed(e.to_string()));
    }

    // Inputs are copied under short names: the list file is split at blanks.
    let mut list = String::new();
    for (k, (stim, mode)) in jobs.iter().enumerate() {
        let src = dir.join("vectors").join(format!("{stim}.in.csv"));
        let dst = work.join(format!("in_{k}.csv"));
        std::fs::copy(&src, &dst).map_err(|e| Error::io(&src, e))?;
        list.push_str(&format!("in_{k}.csv out_{k}.csv {}\n", mode.name()));
    }
    let list_path = work.join("list.txt");
    std::fs::write(&list_path, list).map_err(|e| Error::io(&list_path, e))?;
    let mut sim = Command::new(&ghdl);
    sim.current_dir(work)
        .arg("-r")
        .args(std_args)
        .arg(format!("tb_{name}"))
        .arg("-gLIST=list.txt")
        .arg("--ieee-asserts=disable-at-0");
    if let Err(e) = super::run(&mut sim, "ghdl -r") {
        return Ok(failed(e.to_string()));
    }

    let mut results = Vec::with_capacity(jobs.len());
    for (k, (stim, mode)) in jobs.iter().enumerate() {
        let expected = dir.join("vectors").join(format!("{stim}.out.csv"));
        let verdict = compare(&expected, &work.join(format!("out_{k}.csv")))?;
        results.push(BackendResult {
            backend: BACKEND.to_string(),
            stimulus: format!("{stim}/{}", mode.name()),
            verdict,
        });
    }
    Ok(results)
}
