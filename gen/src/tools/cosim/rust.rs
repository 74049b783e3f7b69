//! Co-simulation of the Rust backend: builds `rust/<name>_harness.rs` (which includes
//! `rust/<name>.rs`) with `rustc --edition 2021 -C opt-level=2 -D warnings` twice, once
//! plain (`rustc`) and once with `-C overflow-checks=on -C debug-assertions=on`
//! (`rustc-checked`: an accumulator too narrow for its sum, or an input outside its
//! format, panics), runs each binary once on every stimulus and compares with the model's
//! vectors. Like the C harness it has no `en`: each stimulus is reported as `<stim>/held`.

use super::{compare, tool, BackendResult};
use crate::error::{Error, Result};
use crate::util::scratch::scratch_dir;
use qforge_model::Design;
use std::path::{Path, PathBuf};
use std::process::Command;

/// Flags of every build (the module must compile without a warning).
pub const FLAGS: [&str; 5] = ["--edition", "2021", "-C", "opt-level=2", "-Dwarnings"];

/// Extra flags of the checked build.
pub const CHECKED_FLAGS: [&str; 4] = ["-C", "overflow-checks=on", "-C", "debug-assertions=on"];

/// `rustc` on PATH, or how to get it.
pub fn rustc() -> Result<PathBuf> {
    tool("rustc", "rustc").map_err(|_| Error::Tool {
        tool: "rustc".into(),
        message: "not found on PATH; install a stable Rust toolchain (https://rustup.rs, or `apt-get install -y rustc`) and retry".into(),
    })
}

/// Builds the harness of the design folder `dir` into `exe` (`checked`: with overflow
/// checks and debug assertions).
pub fn build(dir: &Path, design: &Design, exe: &Path, checked: bool) -> Result<()> {
    let name = crate::emit::rust::crate_name(design);
    let harness = dir.join("rust").join(format!("{name}_harness.rs"));
    for p in [harness.clone(), dir.join("rust").join(format!("{name}.rs"))] {
        if !p.is_file() {
            return Err(Error::Usage(format!(
                "{}: missing; regenerate the folder with `qforge design SPEC --out DIR`",
                p.display()
            )));
        }
    }
    let mut cmd = Command::new(rustc()?);
    cmd.args(FLAGS);
    if checked {
        cmd.args(CHECKED_FLAGS);
    }
    cmd.arg(&harness).arg("-o").arg(exe);
    super::run(
        &mut cmd,
        if checked {
            "rustc-checked build"
        } else {
            "rustc build"
        },
    )
    .map(|_| ())
}

/// Builds and runs the emitted Rust of `dir` on `dir/vectors/<stim>.in.csv` for every
/// stimulus, plain and checked. Backends `rustc`, `rustc-checked`. A build or run failure
/// (a panic included) is a `Failed` verdict; no `rustc` is an error.
pub fn run(dir: &Path, design: &Design, stimuli: &[String]) -> Result<Vec<BackendResult>> {
    run_builds(dir, design, stimuli, &[false, true])
}

/// [`run`] with the given builds only (`true`: the checked one), e.g. the checked build
/// alone where compile time counts.
pub fn run_builds(
    dir: &Path,
    design: &Design,
    stimuli: &[String],
    builds: &[bool],
) -> Result<Vec<BackendResult>> {
    rustc()?;
    let tmp = scratch_dir("rust")?;
    let mut results = Vec::new();
    for &checked in builds {
        let backend = if checked { "rustc-checked" } else { "rustc" };
        let work = tmp.path().join(backend);
        std::fs::create_dir_all(&work).map_err(|e| Error::io(&work, e))?;
        let exe = work.join("harness");
        if let Err(e) = build(dir, design, &exe, checked) {
            if matches!(e, Error::Usage(_)) {
                return Err(e);
            }
            results.extend(super::fail_all(backend, stimuli, &e.to_string()));
            continue;
        }
        let outs: Vec<PathBuf> = stimuli
            .iter()
            .map(|s| work.join(format!("{s}.out.csv")))
            .collect();
        let mut run = Command::new(&exe);
        for (s, o) in stimuli.iter().zip(&outs) {
            run.arg(dir.join("vectors").join(format!("{s}.in.csv")))
                .arg(o);
        }
        let out = run.output().map_err(|e| Error::Tool {
            tool: backend.to_string(),
            message: format!("cannot start {}: {e}", exe.display()),
        })?;
        let stderr = String::from_utf8_lossy(&out.stderr).into_owned();
        if !out.status.success() || !stderr.trim().is_empty() {
            results.extend(super::fail_all(
                backend,
                stimuli,
                &format!("harness {} ({}):\n{stderr}", out.status, exe.display()),
            ));
            continue;
        }
        for (s, o) in stimuli.iter().zip(&outs) {
            let expected = dir.join("vectors").join(format!("{s}.out.csv"));
            results.push(BackendResult {
                backend: backend.to_string(),
                stimulus: format!("{s}/held"),
                verdict: compare(&expected, o)?,
            });
        }
    }
    Ok(results)
}

/// Samples per second of the emitted Rust of `design` (emitted afresh into a scratch
/// folder) built with `-C opt-level=2` (`rustc -O`), from the harness's `--bench N` on
/// full-range noise.
pub fn bench(design: &Design, samples: u64) -> Result<f64> {
    let tmp = scratch_dir("rust")?;
    let plan = crate::emit::plan::Plan::new(design)?;
    let header = crate::emit::Header::new(design, "qforge bench --compare");
    crate::emit::write(
        tmp.path(),
        &crate::emit::rust::emit_planned(design, &plan, &header)?,
    )?;
    let exe = tmp.path().join("harness");
    build(tmp.path(), design, &exe, false)?;
    let text = super::run(
        Command::new(&exe).arg("--bench").arg(samples.to_string()),
        "rust harness --bench",
    )?;
    text.split_whitespace()
        .nth(1)
        .and_then(|t| t.parse().ok())
        .ok_or_else(|| Error::Tool {
            tool: "rust harness".into(),
            message: format!("unexpected --bench output: {text}"),
        })
}
