//! Packaging of a design folder: the constraints (`hdl/<name>.sdc`, `hdl/<name>.xdc`, one
//! clock), the FuseSoC CAPI2 core file (`<name>.core`: RTL, benches, vectors, constraints;
//! targets `sim` (Icarus, self-checking), `sim_axis` (the AXI4-Stream wrapper under random
//! backpressure), `sim_ghdl` (GHDL, self-checking), `lint` (Verilator `-Wall`)), the list of
//! vectors the self-checking benches replay (`vectors/check.list`), and a cocotb test of the
//! core on Icarus reading the same vectors (`cocotb/test_<name>.py`).

use super::{Emitted, Header};
use crate::error::{Error, Result};
use askama::Template;
use qforge_model::Design;
use serde_json::Value;
use std::path::PathBuf;

/// The clock the design was planned for, Hz, where it came from, and whether it is one
/// (`false`: the folder names no clock, and the slowest clock that meets the sample rate is
/// used). Read from report.json `architecture_choice.schedule_clock_hz`, else
/// `clock_hz` (folders of older versions).
pub fn planned_clock(report: &Value, sample_rate_hz: f64, cps: u32) -> (f64, String, bool) {
    let pos = |v: Option<&Value>| {
        v.and_then(Value::as_f64)
            .filter(|f| f.is_finite() && *f > 0.0)
    };
    let ac = report.get("architecture_choice");
    if let Some(c) = pos(ac.and_then(|a| a.get("schedule_clock_hz"))) {
        let target = pos(report.get("clock_hz"));
        let why = match target {
            Some(t) if t > c => format!(
                "the clock the design was planned for, report.json architecture_choice.schedule_clock_hz \
                 (target.clock_hz {:.3} MHz limited by the fmax of architecture_choice.clock_plan)",
                t / 1e6
            ),
            _ => "the clock the design was planned for, report.json architecture_choice.schedule_clock_hz"
                .to_string(),
        };
        return (c, why, true);
    }
    if let Some(c) = pos(report.get("clock_hz")) {
        return (c, "report.json clock_hz".to_string(), true);
    }
    (
        sample_rate_hz * f64::from(cps),
        format!(
            "no clock_hz in the design folder: the slowest clock that meets the sample rate ({sample_rate_hz:.4e} Hz x {cps} clock(s) per sample)"
        ),
        false,
    )
}

/// The timing constraints of core `name` (`hdl/<name>.sdc`): the clock, and why there are no
/// multicycle paths.
pub fn sdc(name: &str, clock_hz: f64, clock_source: &str, folded: bool, cps: u32) -> String {
    let period_ns = 1e9 / clock_hz;
    let mut s = comment(&format!(
        "{name}.sdc: timing constraints of `{name}` (hdl/{name}.v), written by `qforge design` \
         and `qforge synth`. Clock: {:.6} MHz, from {clock_source}.",
        clock_hz / 1e6
    ));
    s.push_str(&format!(
        "create_clock -name clk -period {period_ns:.3} [get_ports clk]\n"
    ));
    s.push_str(if folded {
        "# Multicycle paths: none. The folded datapath registers every multiplier input, product\n\
         # and accumulator, and each step of its schedule takes one clock, so every path is one\n\
         # clock and needs no multicycle exception.\n"
    } else if cps <= 1 {
        "# Multicycle paths: none. The parallel datapath takes one sample per clock (en may stay\n\
         # high), so every register-to-register path must close in one clock period.\n"
    } else {
        "# Multicycle paths: none declared. `en` is pulsed at most once every clocks_per_sample\n\
         # clocks, so paths between en-gated registers would allow a multicycle exception; it is\n\
         # left out (conservative: every path must close in one clock period).\n"
    });
    s
}

/// The Xilinx (Vivado) constraints of core `name` (`hdl/<name>.xdc`): the same clock as the
/// `.sdc`.
pub fn xdc(name: &str, clock_hz: f64, clock_source: &str) -> String {
    let mut s = comment(&format!(
        "{name}.xdc: Vivado timing constraints of `{name}` (hdl/{name}.v), the same clock as \
         {name}.sdc. Clock: {:.6} MHz, from {clock_source}. Every path is one clock (see \
         {name}.sdc); pins and I/O standards belong to the board.",
        clock_hz / 1e6
    ));
    s.push_str(&format!(
        "create_clock -name clk -period {:.3} [get_ports clk]\n",
        1e9 / clock_hz
    ));
    s
}

/// The stimuli of a vectors folder: the stems of its `*.in.csv`, sorted.
pub fn stimuli(vectors: &std::path::Path) -> Result<Vec<String>> {
    let rd = std::fs::read_dir(vectors).map_err(|e| Error::io(vectors, e))?;
    let mut v = Vec::new();
    for e in rd {
        let e = e.map_err(|e| Error::io(vectors, e))?;
        if let Some(s) = e
            .file_name()
            .to_str()
            .and_then(|n| n.strip_suffix(".in.csv"))
        {
            v.push(s.to_string());
        }
    }
    v.sort();
    Ok(v)
}

/// `text` as `# ` comment lines of at most 100 columns (broken at blanks).
fn comment(text: &str) -> String {
    let mut out = String::new();
    let mut line = String::from("#");
    for w in text.split_whitespace() {
        if line.len() > 1 && line.len() + 1 + w.len() > 100 {
            out.push_str(&line);
            out.push('\n');
            line = String::from("#");
        }
        line.push(' ');
        line.push_str(w);
    }
    out.push_str(&line);
    out.push('\n');
    out
}

/// A stimulus of the check list: its vectors and the bench mode.
struct Check {
    stim: String,
    mode: u32,
}

#[derive(Template)]
#[template(path = "fusesoc/core.core", escape = "none")]
struct CoreView<'a> {
    header: Vec<String>,
    name: &'a str,
    realization: &'a str,
    stimuli: &'a [String],
    /// A TDM design: the TDM cores and `vectors/tdm/` too, `sim_axis` on them.
    tdm: bool,
}

/// A port as the cocotb test drives or reads it.
struct PyPort {
    id: String,
    signed: bool,
}

#[derive(Template)]
#[template(path = "cocotb/test.py", escape = "none")]
struct CocotbView<'a> {
    header: Vec<String>,
    name: &'a str,
    folded: bool,
    latency: u32,
    inputs: Vec<PyPort>,
    outputs: Vec<PyPort>,
}

/// The package files of `d`: constraints at the clock `report` (the folder's report.json)
/// plans for, the core file, `vectors/check.list` over `stimuli` (stems of
/// `vectors/*.in.csv`) and the cocotb test; `channels` > 1: a TDM design (its TDM cores and
/// `vectors/tdm/` in the core file, `sim_axis` on the interleaved channels).
pub fn emit(
    d: &Design,
    header: &Header,
    report: &Value,
    stimuli: &[String],
    channels: u32,
) -> Result<Vec<Emitted>> {
    let name = d.name.as_str();
    let cps = d.clocks_per_sample.max(1);
    let folded = d.schedule.is_some();
    let (clock_hz, source, _) = planned_clock(report, d.sample_rate_hz, cps);
    let render = |r: std::result::Result<String, askama::Error>| {
        r.map(|mut s| {
            if !s.ends_with('\n') {
                s.push('\n');
            }
            s
        })
        .map_err(|e| Error::Internal(format!("package template: {e}")))
    };
    // Every stimulus with gaps (mode 1), and the first also held (mode 0, full rate).
    let mut checks: Vec<Check> = stimuli
        .iter()
        .map(|s| Check {
            stim: s.clone(),
            mode: 1,
        })
        .collect();
    if let Some(s) = stimuli.first() {
        checks.insert(
            0,
            Check {
                stim: s.clone(),
                mode: 0,
            },
        );
    }
    let list: String = checks
        .iter()
        .map(|c| {
            format!(
                "vectors/{0}.in.csv vectors/{0}.out.csv {1}\n",
                c.stim, c.mode
            )
        })
        .collect();
    let core = CoreView {
        header: header.lines(),
        name,
        realization: &d.realization,
        stimuli,
        tdm: channels > 1,
    };
    let py = |ports: &[qforge_model::Port], prefix: &str| {
        ports
            .iter()
            .map(|p| PyPort {
                id: format!("{prefix}_{}", p.name),
                signed: p.format.signed,
            })
            .collect()
    };
    let cocotb = CocotbView {
        header: header.lines(),
        name,
        folded,
        latency: d.latency,
        inputs: py(&d.inputs, "in"),
        outputs: py(&d.outputs, "out"),
    };
    Ok(vec![
        Emitted {
            path: PathBuf::from(format!("hdl/{name}.sdc")),
            contents: sdc(name, clock_hz, &source, folded, cps),
        },
        Emitted {
            path: PathBuf::from(format!("hdl/{name}.xdc")),
            contents: xdc(name, clock_hz, &source),
        },
        Emitted {
            path: PathBuf::from("vectors/check.list"),
            contents: list,
        },
        Emitted {
            path: PathBuf::from(format!("{name}.core")),
            contents: render(core.render())?,
        },
        Emitted {
            path: PathBuf::from(format!("cocotb/test_{name}.py")),
            contents: render(cocotb.render())?,
        },
    ])
}
