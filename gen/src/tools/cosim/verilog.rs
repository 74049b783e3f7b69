//! Co-simulation of the Verilog backend with Icarus Verilog and Verilator, lint with
//! `verilator --lint-only -Wall`, and synthesis with Yosys.
//!
//! Each simulator is invoked once per design: the emitted test bench
//! (`hdl/tb_<name>.v`) reads a list of `<in.csv> <out.csv> <mode>` lines and replays every
//! stimulus in both `en` modes in one run. Build products live in a temporary folder,
//! never in the design folder.

use super::{compare, tool, BackendResult, EnMode, Verdict};
use crate::error::{Error, Result};
use crate::util::scratch::scratch_dir;
use qforge_model::Design;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::Command;

/// Cell counts of a Yosys synthesis (`synth -top <name>`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
pub struct SynthStats {
    /// Cells after the full generic synthesis (gates and flip-flops).
    pub cells: u64,
    /// `$mul` cells right after elaboration (`proc; opt -fast`, before `alumacc` merges
    /// them into `$macc` and techmap turns them into gates): the multipliers the design
    /// infers.
    pub multipliers: u64,
}

/// The module and test bench of a design folder, as absolute paths (the tools run in a
/// temporary directory, where a relative `dir` would name nothing).
fn sources(dir: &Path, design: &Design) -> Result<(PathBuf, PathBuf)> {
    let dir = &super::absolute(dir)?;
    let m = dir.join("hdl").join(format!("{}.v", design.name));
    let t = dir.join("hdl").join(format!("tb_{}.v", design.name));
    for p in [&m, &t] {
        if !p.is_file() {
            return Err(Error::Usage(format!(
                "{}: missing; emit the Verilog backend first (qforge design writes it)",
                p.display()
            )));
        }
    }
    Ok((m, t))
}

/// One planned run: the list file and what each of its lines is.
struct Plan {
    list: PathBuf,
    /// (stimulus name, mode, expected output file, produced output file, header problem)
    runs: Vec<(String, EnMode, PathBuf, PathBuf, Option<String>)>,
}

/// Copies the input vectors into `work` (simple relative names for the test bench) and
/// writes the list file.
fn plan(vdir: &Path, design: &Design, stimuli: &[String], work: &Path) -> Result<Plan> {
    let mut text = String::new();
    let mut runs = Vec::new();
    let in_names: Vec<String> = design.inputs.iter().map(|p| p.name.clone()).collect();
    for (k, stim) in stimuli.iter().enumerate() {
        let src = vdir.join(format!("{stim}.in.csv"));
        let expected = vdir.join(format!("{stim}.out.csv"));
        let local = format!("s{k}.in.csv");
        std::fs::copy(&src, work.join(&local)).map_err(|e| Error::io(&src, e))?;
        // The test bench takes columns in port order; check the header here.
        let (header, _) = crate::util::csvio::read_raw(&src)?;
        let problem = (header != in_names).then(|| {
            format!(
                "{}: input header {header:?}, the test bench expects {in_names:?}",
                src.display()
            )
        });
        for mode in EnMode::ALL {
            let out = format!("s{k}_{}.out.csv", mode.name());
            let m = match mode {
                EnMode::Held => 0,
                EnMode::Gaps => 1,
            };
            text.push_str(&format!("{local} {out} {m}\n"));
            runs.push((
                stim.clone(),
                mode,
                expected.clone(),
                work.join(out),
                problem.clone(),
            ));
        }
    }
    let list = work.join("stimuli.list");
    std::fs::write(&list, text).map_err(|e| Error::io(&list, e))?;
    Ok(Plan { list, runs })
}

/// Turns a simulator's stdout and the produced files into verdicts.
fn verdicts(backend: &str, plan: &Plan, stdout: &str) -> Result<Vec<BackendResult>> {
    let mut tb_errors: BTreeMap<usize, String> = BTreeMap::new();
    let mut global: Option<String> = None;
    for l in stdout.lines() {
        if let Some(rest) = l.strip_prefix("TBERR ") {
            let (idx, msg) = rest.split_once(' ').unwrap_or((rest, ""));
            match idx.parse::<usize>() {
                Ok(i) => {
                    tb_errors.entry(i).or_insert_with(|| msg.to_string());
                }
                Err(_) => global = Some(msg.to_string()),
            }
        }
    }
    let done = stdout.lines().any(|l| l.starts_with("TBDONE "));
    let mut out = Vec::new();
    for (i, (stim, mode, expected, got, problem)) in plan.runs.iter().enumerate() {
        let verdict = if let Some(p) = problem {
            Verdict::Failed { message: p.clone() }
        } else if let Some(g) = &global {
            Verdict::Failed {
                message: format!("test bench: {g}"),
            }
        } else if let Some(m) = tb_errors.get(&i) {
            Verdict::Failed {
                message: format!("test bench: {m}"),
            }
        } else if !done {
            Verdict::Failed {
                message: format!("the simulation did not finish:\n{stdout}"),
            }
        } else {
            compare(expected, got)?
        };
        out.push(BackendResult {
            backend: backend.to_string(),
            stimulus: format!("{stim}/{}", mode.name()),
            verdict,
        });
    }
    Ok(out)
}

/// The Verilog under test: the module `qforge design` wrote, or the user's own files.
#[derive(Debug, Clone, Default)]
pub struct Rtl {
    /// The user's Verilog files (`qforge verify --rtl`); empty: the generated module.
    pub files: Vec<PathBuf>,
    /// The user's top module (`--top`); `None`: the design's name.
    pub top: Option<String>,
    /// The vectors folder (`*.in.csv`, `*.out.csv`); `None`: `DIR/vectors`.
    pub vectors: Option<PathBuf>,
}

/// Which Verilog simulator `qforge verify --rtl` runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Simulator {
    /// Icarus Verilog (`iverilog -g2005`, `vvp`).
    Icarus,
    /// Verilator (`--binary --timing`).
    Verilator,
}

impl Simulator {
    /// The backend name in results.
    pub fn name(self) -> &'static str {
        match self {
            Simulator::Icarus => "icarus",
            Simulator::Verilator => "verilator",
        }
    }
}

/// The files to compile (module files, then the test bench) for `rtl`, absolute. With a
/// user top other than the design's name, the generated bench is copied into `work` with
/// its one instantiation (`    <name> dut (`) renamed.
fn rtl_sources(dir: &Path, design: &Design, rtl: &Rtl, work: &Path) -> Result<Vec<PathBuf>> {
    let (m, t) = sources(dir, design)?;
    if rtl.files.is_empty() {
        return Ok(vec![m, t]);
    }
    let mut files = Vec::with_capacity(rtl.files.len() + 1);
    for f in &rtl.files {
        if !f.is_file() {
            return Err(Error::Usage(format!(
                "--rtl {}: no such file; give the Verilog files of your module",
                f.display()
            )));
        }
        files.push(super::absolute(f)?);
    }
    match rtl.top.as_deref().filter(|t| *t != design.name) {
        None => files.push(t),
        Some(top) => {
            let text = std::fs::read_to_string(&t).map_err(|e| Error::io(&t, e))?;
            let from = format!("    {} dut (", design.name);
            if text.matches(&from).count() != 1 {
                return Err(Error::Usage(format!(
                    "{}: not the bench qforge writes (no single `{}` line); regenerate the folder with `qforge design SPEC --out DIR`",
                    t.display(),
                    from.trim()
                )));
            }
            let bench = work.join(format!("tb_{}.v", design.name));
            let text = text.replace(&from, &format!("    {top} dut ("));
            std::fs::write(&bench, text).map_err(|e| Error::io(&bench, e))?;
            files.push(bench);
        }
    }
    Ok(files)
}

/// Every run of `plan` failed with the same message (the tool rejected the sources).
fn all_failed(backend: &str, plan: &Plan, message: &str) -> Vec<BackendResult> {
    plan.runs
        .iter()
        .map(|(stim, mode, ..)| BackendResult {
            backend: backend.to_string(),
            stimulus: format!("{stim}/{}", mode.name()),
            verdict: Verdict::Failed {
                message: message.to_string(),
            },
        })
        .collect()
}

/// Builds and runs one simulator on every stimulus in both `en` modes: verdicts per run. A
/// missing tool is an error (exit 2); a tool that fails on the sources gives `Failed`
/// verdicts naming it and its output.
pub fn run_rtl(
    dir: &Path,
    design: &Design,
    stimuli: &[String],
    rtl: &Rtl,
    sim: Simulator,
) -> Result<Vec<BackendResult>> {
    if !rtl.files.is_empty() {
        for f in &rtl.files {
            if !f.is_file() {
                return Err(Error::Usage(format!(
                    "--rtl {}: no such file; give the Verilog files of your module",
                    f.display()
                )));
            }
        }
        let top = rtl.top.as_deref().unwrap_or(&design.name);
        if super::axis_rtl::is_axis_top(&rtl.files, top)? {
            return super::axis_rtl::run(dir, design, stimuli, rtl, sim);
        }
    }
    let work = scratch_dir("verilog")?;
    let vdir = rtl.vectors.clone().unwrap_or_else(|| dir.join("vectors"));
    let plan = plan(&vdir, design, stimuli, work.path())?;
    let files = rtl_sources(dir, design, rtl, work.path())?;
    let tb = format!("tb_{}", design.name);
    match build_and_run(sim, work.path(), &tb, &files, &plan.list, &[]) {
        Ok(stdout) => verdicts(sim.name(), &plan, &stdout),
        Err(e) => failed_or(e, sim, &plan),
    }
}

/// Builds `files` (top `tb`) with `sim` in `work` and runs the bench once with
/// `+list=<list>`: its stdout, or the tool's failure (its output in the message).
/// `verilator_flags` go to Verilator's build only.
pub(crate) fn build_and_run(
    sim: Simulator,
    work: &Path,
    tb: &str,
    files: &[PathBuf],
    list: &Path,
    verilator_flags: &[&str],
) -> Result<String> {
    let mut c = match sim {
        Simulator::Icarus => {
            let iverilog = tool("iverilog", "iverilog")?;
            let vvp = tool("vvp", "iverilog")?;
            let exe = work.join("sim.vvp");
            super::run(
                Command::new(iverilog)
                    .args(["-g2005", "-Wall", "-s", tb, "-o"])
                    .arg(&exe)
                    .args(files),
                "iverilog",
            )?;
            let mut c = Command::new(vvp);
            c.arg("-n").arg(&exe);
            c
        }
        Simulator::Verilator => {
            let verilator = tool("verilator", "verilator")?;
            let obj = work.join("obj");
            super::run(
                Command::new(verilator)
                    .current_dir(work)
                    .args(["--binary", "--timing", "--timescale", "1ns/1ps", "-O2"])
                    .args(verilator_flags)
                    .args(["-j", "2", "--top-module", tb, "--Mdir"])
                    .arg(&obj)
                    .args(["-o", "sim"])
                    .args(files),
                "verilator",
            )?;
            Command::new(obj.join("sim"))
        }
    };
    c.current_dir(work).arg(format!("+list={}", list.display()));
    super::run(&mut c, &format!("{} simulation", sim.name()))
}

/// A tool failure as `Failed` verdicts of every run; any other error as it is.
fn failed_or(e: Error, sim: Simulator, plan: &Plan) -> Result<Vec<BackendResult>> {
    match e {
        Error::ToolFailed { .. } => Ok(all_failed(sim.name(), plan, &e.to_string())),
        e => Err(e),
    }
}

/// Compiles the module and test bench with Icarus Verilog (`iverilog -g2005`) and replays
/// every stimulus in both `en` modes in one `vvp` run.
pub fn run_icarus(dir: &Path, design: &Design, stimuli: &[String]) -> Result<Vec<BackendResult>> {
    run_rtl(dir, design, stimuli, &Rtl::default(), Simulator::Icarus)
}

/// Builds the module and test bench with Verilator (`--binary --timing`) and replays every
/// stimulus in both `en` modes in one run of the executable.
pub fn run_verilator(
    dir: &Path,
    design: &Design,
    stimuli: &[String],
) -> Result<Vec<BackendResult>> {
    run_rtl(dir, design, stimuli, &Rtl::default(), Simulator::Verilator)
}

/// `verilator --lint-only -Wall` on the module alone; returns every warning (the emitted
/// code must give none: an empty list).
pub fn lint_verilator(dir: &Path, design: &Design) -> Result<Vec<String>> {
    let verilator = tool("verilator", "verilator")?;
    let (m, _) = sources(dir, design)?;
    let out = Command::new(verilator)
        .arg("--lint-only")
        .arg("-Wall")
        .arg("--top-module")
        .arg(&design.name)
        .arg(&m)
        .output()
        .map_err(|e| Error::Tool {
            tool: "verilator".into(),
            message: format!("cannot start: {e}"),
        })?;
    let text = format!(
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    let mut warnings: Vec<String> = text
        .lines()
        .filter(|l| l.starts_with("%Warning") || l.starts_with("%Error"))
        .map(str::to_string)
        .collect();
    if warnings.is_empty() && !out.status.success() {
        warnings.push(format!(
            "verilator --lint-only failed ({}): {text}",
            out.status
        ));
    }
    Ok(warnings)
}

/// Synthesizes the module with Yosys (`synth -top <name>`), asserts `check -assert` (no
/// combinational loops, no multiple or missing drivers) and that no latch was inferred,
/// and counts the cells.
pub fn synth_yosys(dir: &Path, design: &Design) -> Result<SynthStats> {
    let yosys = tool("yosys", "yosys")?;
    let (m, _) = sources(dir, design)?;
    let work = scratch_dir("verilog")?;
    let coarse = work.path().join("coarse.txt");
    let fine = work.path().join("fine.txt");
    let script = format!(
        "read_verilog {m}; synth -top {n} -run :coarse; proc; opt -fast; tee -q -o {c} stat; \
         synth -top {n} -run coarse:; check -assert; \
         select -assert-none t:$dlatch t:$adlatch t:$_DLATCH_*; tee -q -o {f} stat",
        m = m.display(),
        n = design.name,
        c = coarse.display(),
        f = fine.display()
    );
    super::run(
        Command::new(yosys)
            .current_dir(work.path())
            .arg("-q")
            .arg("-p")
            .arg(&script),
        "yosys",
    )?;
    let read = |p: &Path| std::fs::read_to_string(p).map_err(|e| Error::io(p, e));
    let (c, f) = (read(&coarse)?, read(&fine)?);
    let cells = stat_count(&f, "Number of cells:").ok_or_else(|| Error::ToolFailed {
        tool: "yosys".into(),
        message: format!("no cell count in `stat`:\n{f}"),
    })?;
    let multipliers = stat_count(&c, "$mul").unwrap_or(0);
    Ok(SynthStats { cells, multipliers })
}

/// The number on the (first) `stat` line that starts with `key`.
fn stat_count(text: &str, key: &str) -> Option<u64> {
    text.lines()
        .map(str::trim)
        .find(|l| l.starts_with(key) && l[key.len()..].starts_with(char::is_whitespace))
        .and_then(|l| l.split_whitespace().last())
        .and_then(|v| v.parse().ok())
}

/// Icarus and Verilator on every stimulus in both modes: the results of both.
pub fn run(dir: &Path, design: &Design, stimuli: &[String]) -> Result<Vec<BackendResult>> {
    let mut v = run_icarus(dir, design, stimuli)?;
    v.extend(run_verilator(dir, design, stimuli)?);
    Ok(v)
}
