//! Co-simulation of the C backend: compiles `c/<name>.c` with `c/<name>_harness.c` with
//! every installed C compiler (gcc, and clang when present), once plain
//! (`-std=c99 -Wall -Wextra -Werror -pedantic -O2`) and once with
//! `-fsanitize=undefined,address -fno-sanitize-recover=all -g` (any sanitizer report is a
//! failure), runs each binary once on every stimulus and compares with the model's
//! vectors. The C harness has no `en`: each stimulus is reported once as `<stim>/held`.
//!
//! [`cross_size_arm`] builds the library for a Cortex-M4 (Thumb-2, no FPU use) with
//! `arm-none-eabi-gcc` and reports its section sizes.

use super::{compare, tool, BackendResult};
use crate::error::{Error, Result};
use crate::util::scratch::scratch_dir;
use qforge_model::Design;
use std::path::{Path, PathBuf};
use std::process::Command;

/// Warning and language flags of every build (the library must compile clean with them).
pub const STRICT_FLAGS: [&str; 6] = [
    "-std=c99",
    "-Wall",
    "-Wextra",
    "-Werror",
    "-pedantic",
    "-O2",
];

/// Extra flags of the sanitized build.
pub const SANITIZE_FLAGS: [&str; 3] = [
    "-fsanitize=undefined,address",
    "-fno-sanitize-recover=all",
    "-g",
];

/// Host C compilers this runner knows, in order.
const KNOWN: [&str; 2] = ["gcc", "clang"];

/// The installed host compilers among gcc and clang (gcc first).
pub fn compilers() -> Vec<&'static str> {
    KNOWN
        .iter()
        .copied()
        .filter(|c| tool(c, c).is_ok())
        .collect()
}

/// What is missing (e.g. `clang: not installed ...`), for the report.
pub fn notes() -> Vec<String> {
    let mut v = Vec::new();
    for c in KNOWN {
        if tool(c, c).is_err() {
            v.push(format!(
                "{c}: not installed; its co-simulation was skipped (apt-get install -y {c})"
            ));
        }
    }
    if tool("arm-none-eabi-gcc", "gcc-arm-none-eabi").is_err() {
        v.push(
            "arm-none-eabi-gcc: not installed; no Cortex-M4 build (apt-get install -y gcc-arm-none-eabi)"
                .to_string(),
        );
    }
    v
}

fn lib_name(design: &Design) -> String {
    design
        .name
        .chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || c == '_' {
                c
            } else {
                '_'
            }
        })
        .collect()
}

/// Compiles and runs the emitted C of the design folder `dir` on `dir/vectors/<stim>.in.csv`
/// for every stimulus, with every installed compiler, plain and sanitized. Backends:
/// `gcc`, `gcc-asan-ubsan`, `clang`, `clang-asan-ubsan`. A build or run failure is a
/// `Failed` verdict; no compiler at all is an error.
pub fn run(dir: &Path, design: &Design, stimuli: &[String]) -> Result<Vec<BackendResult>> {
    let ccs = compilers();
    if ccs.is_empty() {
        return Err(tool("gcc", "gcc").unwrap_err());
    }
    let name = lib_name(design);
    let src = dir.join("c").join(format!("{name}.c"));
    let harness = dir.join("c").join(format!("{name}_harness.c"));
    for p in [&src, &harness] {
        if !p.is_file() {
            return Err(Error::Usage(format!(
                "{}: missing; emit the C backend first",
                p.display()
            )));
        }
    }
    let tmp = scratch_dir("c")?;
    let mut results = Vec::new();
    for cc in ccs {
        for sanitized in [false, true] {
            let backend = if sanitized {
                format!("{cc}-asan-ubsan")
            } else {
                cc.to_string()
            };
            let work = tmp.path().join(&backend);
            std::fs::create_dir_all(&work).map_err(|e| Error::io(&work, e))?;
            let exe = work.join(format!("{name}_harness"));
            let mut cmd = Command::new(cc);
            cmd.args(STRICT_FLAGS);
            if sanitized {
                cmd.args(SANITIZE_FLAGS);
            }
            cmd.arg("-I")
                .arg(dir.join("c"))
                .arg(&src)
                .arg(&harness)
                .arg("-o")
                .arg(&exe);
            if let Err(e) = super::run(&mut cmd, &format!("{backend} build")) {
                results.extend(super::fail_all(&backend, stimuli, &e.to_string()));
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
            if sanitized {
                run.env(
                    "UBSAN_OPTIONS",
                    "halt_on_error=1:abort_on_error=0:print_stacktrace=1:exitcode=86",
                )
                .env("ASAN_OPTIONS", "detect_leaks=0:exitcode=87");
            }
            let out = run.output().map_err(|e| Error::Tool {
                tool: backend.clone(),
                message: format!("cannot start {}: {e}", exe.display()),
            })?;
            let stderr = String::from_utf8_lossy(&out.stderr).into_owned();
            if !out.status.success() || !stderr.trim().is_empty() {
                results.extend(super::fail_all(
                    &backend,
                    stimuli,
                    &format!("harness {} ({}):\n{stderr}", out.status, exe.display()),
                ));
                continue;
            }
            for (s, o) in stimuli.iter().zip(&outs) {
                let expected = dir.join("vectors").join(format!("{s}.out.csv"));
                results.push(BackendResult {
                    backend: backend.clone(),
                    stimulus: format!("{s}/held"),
                    verdict: compare(&expected, o)?,
                });
            }
        }
    }
    Ok(results)
}

/// Section sizes (bytes) of the library object for a Cortex-M4.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
pub struct ArmSize {
    /// Code and read-only data.
    pub text: u64,
    /// Initialized data.
    pub data: u64,
    /// Zero-initialized data.
    pub bss: u64,
}

/// Compiles `dir/c/<name>.c` with
/// `arm-none-eabi-gcc -std=c99 -mcpu=cortex-m4 -mthumb -O2 -Wall -Wextra -Werror -pedantic -c`
/// and reads its sizes with `arm-none-eabi-size`. `None` when the toolchain is missing;
/// a build failure is an error.
pub fn cross_size_arm(dir: &Path, design: &Design) -> Result<Option<ArmSize>> {
    let (Ok(cc), Ok(size)) = (
        tool("arm-none-eabi-gcc", "gcc-arm-none-eabi"),
        tool("arm-none-eabi-size", "gcc-arm-none-eabi"),
    ) else {
        return Ok(None);
    };
    let name = lib_name(design);
    let src = dir.join("c").join(format!("{name}.c"));
    let tmp = scratch_dir("c")?;
    let obj = tmp.path().join(format!("{name}.o"));
    super::run(
        Command::new(cc)
            .args([
                "-std=c99",
                "-mcpu=cortex-m4",
                "-mthumb",
                "-O2",
                "-Wall",
                "-Wextra",
                "-Werror",
                "-pedantic",
                "-c",
            ])
            .arg("-I")
            .arg(dir.join("c"))
            .arg(&src)
            .arg("-o")
            .arg(&obj),
        "arm-none-eabi-gcc",
    )?;
    let text = super::run(Command::new(size).arg(&obj), "arm-none-eabi-size")?;
    // Berkeley format: "   text    data     bss     dec     hex filename"
    let nums: Vec<u64> = text
        .lines()
        .nth(1)
        .unwrap_or("")
        .split_whitespace()
        .take(3)
        .filter_map(|t| t.parse().ok())
        .collect();
    match nums[..] {
        [text, data, bss] => Ok(Some(ArmSize { text, data, bss })),
        _ => Err(Error::ToolFailed {
            tool: "arm-none-eabi-size".into(),
            message: format!("unexpected output:\n{text}"),
        }),
    }
}

/// Undefined symbols of the Cortex-M4 object (e.g. to check that no soft-float or
/// library routine is called). `None` when the toolchain is missing.
pub fn arm_undefined_symbols(dir: &Path, design: &Design) -> Result<Option<Vec<String>>> {
    let (Ok(cc), Ok(nm)) = (
        tool("arm-none-eabi-gcc", "gcc-arm-none-eabi"),
        tool("arm-none-eabi-nm", "gcc-arm-none-eabi"),
    ) else {
        return Ok(None);
    };
    let name = lib_name(design);
    let src = dir.join("c").join(format!("{name}.c"));
    let tmp = scratch_dir("c")?;
    let obj = tmp.path().join(format!("{name}.o"));
    super::run(
        Command::new(cc)
            .args(["-std=c99", "-mcpu=cortex-m4", "-mthumb", "-O2", "-c"])
            .arg("-I")
            .arg(dir.join("c"))
            .arg(&src)
            .arg("-o")
            .arg(&obj),
        "arm-none-eabi-gcc",
    )?;
    let text = super::run(Command::new(nm).arg("-u").arg(&obj), "arm-none-eabi-nm")?;
    Ok(Some(
        text.lines()
            .filter_map(|l| l.split_whitespace().last().map(str::to_string))
            .collect(),
    ))
}
