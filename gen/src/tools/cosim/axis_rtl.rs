//! `qforge verify DIR --rtl FILE... --top NAME` when the user's top has the AXI4-Stream
//! wrapper's ports (`s_axis_tdata`, `m_axis_tdata`, ...; docs/PACKAGING.md): the module
//! runs in the design's self-checking AXI bench (`hdl/tb_<name>_axis.v`) under random
//! `tvalid`/`tready` on both sides, on every vector, and the bench's first mismatch is
//! turned into the sample, the output port (decoded from the lanes of `m_axis_tdata`), the
//! model's code and the module's code.

use super::verilog::{Rtl, Simulator};
use super::{BackendResult, Verdict};
use crate::emit::axis::AxisPlan;
use crate::error::{Error, Result};
use crate::util::scratch::scratch_dir;
use qforge_model::Design;
use std::path::{Path, PathBuf};

/// Whether the module `top` of `files` has the AXI4-Stream wrapper's ports: its header
/// (from `module <top>` to the first `);`) names `s_axis_tdata` and `m_axis_tdata`.
pub fn is_axis_top(files: &[PathBuf], top: &str) -> Result<bool> {
    for f in files {
        let text = std::fs::read_to_string(f).map_err(|e| Error::io(f, e))?;
        let mut rest = text.as_str();
        while let Some(i) = rest.find("module") {
            let after = &rest[i + "module".len()..];
            let before_ok =
                i == 0 || !rest[..i].ends_with(|c: char| c.is_alphanumeric() || c == '_');
            let name = after.trim_start();
            let named = name.strip_prefix(top).filter(|r| {
                before_ok && !r.starts_with(|c: char| c.is_alphanumeric() || c == '_' || c == '$')
            });
            if let Some(r) = named {
                let header = r.split(");").next().unwrap_or(r);
                return Ok(header.contains("s_axis_tdata") && header.contains("m_axis_tdata"));
            }
            rest = after;
        }
    }
    Ok(false)
}

/// The bench's sample index, tdata got and expected of a line
/// `FAIL <exp>: sample <k>: m_axis_tdata <hex>, expected <hex>`.
fn tdata_mismatch(line: &str) -> Option<(usize, &str, &str)> {
    let (_, r) = line.split_once(": sample ")?;
    let (k, r) = r.split_once(": m_axis_tdata ")?;
    let (got, exp) = r.split_once(", expected ")?;
    Some((k.trim().parse().ok()?, got.trim(), exp.trim()))
}

/// Bit `b` of a hex string (most significant digit first); `None` for x/z digits.
fn hex_bit(hex: &str, b: u32) -> Option<bool> {
    let digits = hex.as_bytes();
    let d = (b / 4) as usize;
    if d >= digits.len() {
        return Some(false);
    }
    let c = digits[digits.len() - 1 - d] as char;
    c.to_digit(16).map(|v| v >> (b % 4) & 1 == 1)
}

/// The lane `[lo, lo + word)` of a hex tdata as the port's code (sign-extended when signed).
fn lane_code(hex: &str, lo: u32, word: u32, signed: bool) -> Option<i64> {
    let mut v: i128 = 0;
    for b in (0..word.min(64)).rev() {
        v = (v << 1) | i128::from(hex_bit(hex, lo + b)?);
    }
    if signed && word <= 64 && v >> (word - 1) & 1 == 1 {
        v -= 1i128 << word;
    }
    Some(v as i64)
}

/// Runs the user's AXI4-Stream module in the design's AXI bench on every stimulus
/// (random handshakes on both sides, mode 1): one result per stimulus.
pub fn run(
    dir: &Path,
    design: &Design,
    stimuli: &[String],
    rtl: &Rtl,
    sim: Simulator,
) -> Result<Vec<BackendResult>> {
    let dir = super::absolute(dir)?;
    let name = &design.name;
    let bench = dir.join("hdl").join(format!("tb_{name}_axis.v"));
    let text = std::fs::read_to_string(&bench).map_err(|e| {
        Error::Usage(format!(
            "{}: {e}; the AXI4-Stream bench is written by `qforge design SPEC --out DIR`",
            bench.display()
        ))
    })?;
    if dir.join("vectors/tdm/check.list").is_file() {
        return Err(Error::Usage(format!(
            "{}: a TDM design (target.channels > 1); --rtl checks a single-channel AXI4-Stream \
             wrapper (run its bench on vectors/tdm/check.list, docs/PACKAGING.md)",
            dir.display()
        )));
    }
    let top = rtl.top.as_deref().unwrap_or(name);
    let work = scratch_dir("axis-rtl")?;
    let from = format!("    {name}_axis dut (");
    if text.matches(&from).count() != 1 {
        return Err(Error::Usage(format!(
            "{}: not the bench qforge writes (no single `{}` line); regenerate the folder",
            bench.display(),
            from.trim()
        )));
    }
    let tb_file = work.path().join(format!("tb_{name}_axis.v"));
    std::fs::write(&tb_file, text.replace(&from, &format!("    {top} dut (")))
        .map_err(|e| Error::io(&tb_file, e))?;
    let vdir = super::absolute(&rtl.vectors.clone().unwrap_or_else(|| dir.join("vectors")))?;
    let mut list = String::new();
    let mut runs = Vec::new();
    for s in stimuli {
        let i = vdir.join(format!("{s}.in.csv"));
        let o = vdir.join(format!("{s}.out.csv"));
        let (_, rows) = crate::util::csvio::read_raw(&o)?;
        list.push_str(&format!("{} {} 1\n", i.display(), o.display()));
        runs.push((s.clone(), o, rows.len()));
    }
    let list_file = work.path().join("axis.list");
    std::fs::write(&list_file, list).map_err(|e| Error::io(&list_file, e))?;
    let mut files: Vec<PathBuf> = Vec::new();
    for f in &rtl.files {
        files.push(super::absolute(f)?);
    }
    files.push(tb_file);
    let tb = format!("tb_{name}_axis");
    // The AXI bench is written for Icarus (its garbage generator replicates a 32-bit word
    // over tdata): Verilator's width warnings on it are not fatal.
    let flags = ["-Wno-fatal"];
    let out = match super::verilog::build_and_run(sim, work.path(), &tb, &files, &list_file, &flags)
    {
        Ok(s) => s,
        Err(Error::ToolFailed { message, .. }) => message,
        Err(e) => return Err(e),
    };
    let p = AxisPlan::new(design, 1);
    let label = |s: &str| format!("{s}/axis");
    let mut results = Vec::new();
    for (s, o, n) in &runs {
        let key = format!("FAIL {}:", o.display());
        let first = out.lines().find(|l| l.starts_with(&key));
        let verdict = match first {
            None if out
                .lines()
                .any(|l| l.starts_with(&format!("PASS {name}_axis"))) =>
            {
                Verdict::Pass { samples: *n }
            }
            None if out.contains("FAIL") => Verdict::Failed {
                message: "the AXI bench failed on another stimulus".into(),
            },
            None => Verdict::Failed {
                message: format!("the AXI bench did not finish:\n{out}"),
            },
            Some(l) => match tdata_mismatch(l) {
                Some((k, got, exp)) => p
                    .outputs
                    .iter()
                    .find_map(|lane| {
                        let g = lane_code(got, lane.lo, lane.word, lane.signed);
                        let e = lane_code(exp, lane.lo, lane.word, lane.signed)?;
                        match g {
                            Some(g) if g == e => None,
                            Some(g) => Some(Verdict::Mismatch {
                                sample: k,
                                port: lane.name.clone(),
                                expected: e,
                                got: g,
                            }),
                            None => Some(Verdict::Failed {
                                message: format!("sample {k}: {} lane is x/z ({l})", lane.name),
                            }),
                        }
                    })
                    .unwrap_or_else(|| Verdict::Failed {
                        message: format!("{l} (in the padding bits of a lane)"),
                    }),
                None => Verdict::Failed {
                    message: l.to_string(),
                },
            },
        };
        results.push(BackendResult {
            backend: sim.name().to_string(),
            stimulus: label(s),
            verdict,
        });
    }
    Ok(results)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn lanes_decode_signed_and_unsigned() {
        // tdata 0x00fffe01: lane [7:0] = 1, lane [23:8] = 0xfffe = -2 signed
        assert_eq!(lane_code("00fffe01", 0, 8, true), Some(1));
        assert_eq!(lane_code("00fffe01", 8, 16, true), Some(-2));
        assert_eq!(lane_code("00fffe01", 8, 16, false), Some(0xfffe));
        assert_eq!(lane_code("00fxfe01", 8, 16, true), None);
        let l = "FAIL /v/step.out.csv: sample 19: m_axis_tdata 00ff, expected 00fe";
        assert_eq!(tdata_mismatch(l), Some((19, "00ff", "00fe")));
    }

    #[test]
    fn the_wrapper_is_told_by_its_ports() {
        let d = tempfile::tempdir().unwrap();
        let f = d.path().join("a.v");
        std::fs::write(
            &f,
            "module f_axis_x (input wire a);\nendmodule\nmodule f_axis (\n input wire [7:0] s_axis_tdata,\n output wire [7:0] m_axis_tdata\n);\nendmodule\nmodule f (input wire en);\nendmodule\n",
        )
        .unwrap();
        assert!(is_axis_top(std::slice::from_ref(&f), "f_axis").unwrap());
        assert!(!is_axis_top(std::slice::from_ref(&f), "f").unwrap());
        assert!(!is_axis_top(std::slice::from_ref(&f), "f_axis_x").unwrap());
    }
}
