//! `qforge synth DIR`: synthesis figures of a design folder's Verilog with the real tools.
//!
//! - Yosys `synth_ice40` without and with DSPs (`-dsp`): `SB_LUT4`, flip-flops (`SB_DFF*`),
//!   `SB_CARRY`, `SB_MAC16`;
//! - nextpnr-ice40 on the `-dsp` netlist for an iCE40 UP5K in its SG48 package: the achieved
//!   fmax and the sample rate it allows (`fmax / clocks_per_sample`). An UP5K SG48 has 39 user
//!   I/Os, fewer than the designs' ports, so place and route runs on a small wrapper
//!   ([`wrapper_verilog`], `hdl/<name>_ice40_top.v`) that serializes the data ports through
//!   shift registers and registers every core input and output: the fmax is the core's;
//! - Yosys `synth_xilinx` (7 series): LUT1..LUT6, flip-flops (`FD*`), `CARRY4`, `DSP48E1`.
//!
//! It also writes the timing constraints `hdl/<name>.sdc` ([`sdc`]). Every build product lives
//! in a temporary folder; the design folder only gets the wrapper, the constraints and the
//! `synthesis` keys of `report.json`, written at the end and atomically.

use crate::error::{Error, Result};
use crate::tools::cosim::{run, tool};
use crate::util::csvio::write_atomic;
use crate::util::scratch::scratch_dir;
use serde::Serialize;
use serde_json::Value;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Instant;

/// `SB_MAC16` blocks of an iCE40 UP5K.
pub const UP5K_SB_MAC16: u64 = 8;
/// Logic cells (one `SB_LUT4` and one flip-flop each) of an iCE40 UP5K.
pub const UP5K_LUTS: u64 = 5280;
/// The clock of the constraints file when the design folder names none, Hz.
pub const DEFAULT_SDC_CLOCK_HZ: f64 = 100e6;
/// The place-and-route target when the design folder names no clock, Hz (the 12 MHz
/// oscillator of the usual UP5K boards). nextpnr's achieved fmax is reported either way.
pub const DEFAULT_PNR_CLOCK_HZ: f64 = 12e6;
/// nextpnr's placer seed: fixed, so that the figures are reproducible.
pub const PNR_SEED: u64 = 1;
/// The iCE40 part and package of place and route.
pub const ICE40_DEVICE: &str = "iCE40 UP5K SG48";
/// What the iCE40 fmax is.
pub const ICE40_NOTE: &str = "fmax of the core inside a serialized-I/O wrapper";

/// Which device families to synthesize for.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Device {
    /// iCE40 UP5K: Yosys with and without DSPs, nextpnr place and route.
    Ice40,
    /// Xilinx 7 series: Yosys `synth_xilinx`.
    Xilinx7,
    /// Both.
    All,
}

impl Device {
    /// Parses `ice40`, `xilinx7` or `all`.
    pub fn parse(s: &str) -> Result<Device> {
        match s {
            "ice40" => Ok(Device::Ice40),
            "xilinx7" => Ok(Device::Xilinx7),
            "all" => Ok(Device::All),
            other => Err(Error::Usage(format!(
                "--device {other}: use `ice40`, `xilinx7` or `all`"
            ))),
        }
    }

    fn ice40(self) -> bool {
        matches!(self, Device::Ice40 | Device::All)
    }

    fn xilinx7(self) -> bool {
        matches!(self, Device::Xilinx7 | Device::All)
    }
}

/// iCE40 figures: cell counts of the core (the run with DSPs unless `_no_dsp`) and the
/// fmax of place and route.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Ice40 {
    /// `SB_MAC16` DSP blocks (`synth_ice40 -dsp`).
    pub sb_mac16: u64,
    /// The cost model's DSP blocks of 16x16 for this design
    /// ([`crate::cost::Cost::dsp_blocks_of`]), the count `qforge design` reports; Yosys
    /// may map fewer (a narrow product into LUTs) or more.
    pub cost_model_dsp_blocks: u64,
    /// `SB_LUT4` cells (`synth_ice40 -dsp`).
    pub luts: u64,
    /// Flip-flops, every `SB_DFF*` cell (`synth_ice40 -dsp`).
    pub flip_flops: u64,
    /// `SB_CARRY` cells (`synth_ice40 -dsp`).
    pub carries: u64,
    /// nextpnr's achieved fmax of the clock, MHz; `None` when place and route was not
    /// possible (the design does not fit the part; see `place_and_route`).
    pub fmax_mhz: Option<f64>,
    /// `fmax_mhz * 1e6 / clocks_per_sample`, Hz.
    pub max_sample_rate_hz: Option<f64>,
    /// Whether `max_sample_rate_hz` reaches the design's sample rate.
    pub meets_sample_rate: bool,
    /// `SB_LUT4` cells without DSPs (`synth_ice40`: multipliers in logic).
    pub luts_no_dsp: u64,
    /// Flip-flops without DSPs.
    pub flip_flops_no_dsp: u64,
    /// `SB_CARRY` cells without DSPs.
    pub carries_no_dsp: u64,
    /// Logic cells nextpnr used for the wrapper and the core, when it ran.
    pub logic_cells: Option<u64>,
    /// The target frequency given to nextpnr, MHz.
    pub target_mhz: f64,
    /// nextpnr's placer seed.
    pub seed: u64,
    /// `ok`, or why place and route did not run or failed to fit.
    pub place_and_route: String,
    /// The part and package.
    pub device: String,
    /// What `fmax_mhz` is.
    pub note: String,
}

/// Xilinx 7-series figures of Yosys `synth_xilinx` (no part: cell counts only).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Xilinx7 {
    /// `DSP48E1` slices.
    pub dsp48: u64,
    /// The cost model's DSP blocks of 25x18 for this design (as [`Ice40`]'s).
    pub cost_model_dsp_blocks: u64,
    /// LUT1..LUT6 cells and `INV` (a LUT1 on the part), summed.
    pub luts: u64,
    /// Flip-flops, every `FD*` cell.
    pub flip_flops: u64,
    /// `CARRY4` cells.
    pub carries: u64,
}

/// The wall-clock time of one tool run.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ToolTime {
    /// What ran, e.g. `yosys synth_ice40 -dsp`.
    pub step: String,
    /// Seconds.
    pub seconds: f64,
}

/// Everything `qforge synth` found, and the files it writes into the design folder.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Synth {
    /// The design (top module) name.
    pub name: String,
    /// The design's sample rate, Hz.
    pub sample_rate_hz: f64,
    /// Fewest clocks between two accepted samples (design.json).
    pub clocks_per_sample: u32,
    /// Whether the core is a folded (time-multiplexed) one: it has a `ready` output.
    pub folded: bool,
    /// The clock of the constraints file, Hz.
    pub clock_hz: f64,
    /// Where `clock_hz` came from.
    pub clock_source: String,
    /// iCE40 figures, when asked for.
    pub ice40: Option<Ice40>,
    /// Xilinx 7-series figures, when asked for.
    pub xilinx7: Option<Xilinx7>,
    /// How long each tool took.
    pub tool_seconds: Vec<ToolTime>,
    /// The place-and-route wrapper (`hdl/<name>_ice40_top.v`), when iCE40 ran.
    #[serde(skip)]
    pub wrapper: Option<String>,
    /// The constraints file (`hdl/<name>.sdc`).
    #[serde(skip)]
    pub sdc: String,
}

impl Synth {
    /// Why the design does not fit the UP5K or misses its sample rate (empty: it does, or
    /// iCE40 was not asked for).
    pub fn problems(&self) -> Vec<String> {
        let mut v = Vec::new();
        let Some(i) = &self.ice40 else {
            return v;
        };
        if i.sb_mac16 > UP5K_SB_MAC16 {
            v.push(format!(
                "{} SB_MAC16, the UP5K has {UP5K_SB_MAC16}",
                i.sb_mac16
            ));
        }
        if i.luts > UP5K_LUTS {
            v.push(format!("{} LUTs, the UP5K has {UP5K_LUTS}", i.luts));
        }
        match i.max_sample_rate_hz {
            Some(_) if i.meets_sample_rate => {}
            Some(r) => v.push(format!(
                "max sample rate {:.4e} Hz at fmax {:.2} MHz / {} clocks per sample is below the sample rate {:.4e} Hz",
                r,
                i.fmax_mhz.unwrap_or(0.0),
                self.clocks_per_sample,
                self.sample_rate_hz
            )),
            None => v.push(format!("no fmax: {}", i.place_and_route)),
        }
        v
    }
}

/// One port of the core as Yosys elaborates it.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct CorePort {
    /// Port name.
    pub name: String,
    /// Input (else output).
    pub input: bool,
    /// Bits.
    pub width: usize,
}

/// The core's HDL file and name, checked.
fn core_source(dir: &Path) -> Result<(qforge_model::Design, PathBuf)> {
    if !dir.join("design.json").is_file() {
        return Err(Error::Usage(format!(
            "{}: not a design folder (no design.json); create one with `qforge design SPEC --out {}`",
            dir.display(),
            dir.display()
        )));
    }
    let design = crate::check::simulate::load_design(dir)?;
    let v = dir.join("hdl").join(format!("{}.v", design.name));
    if !v.is_file() {
        return Err(Error::Usage(format!(
            "{}: missing; regenerate the folder with `qforge design SPEC --out {}` (it writes the Verilog)",
            v.display(),
            dir.display()
        )));
    }
    Ok((design, v))
}

fn read_json(path: &Path) -> Result<Value> {
    let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
    serde_json::from_str(&text).map_err(|e| {
        Error::Data(Box::new(
            crate::Diagnostic::new(path.display().to_string(), "", format!("not JSON: {e}"))
                .with_help("regenerate the folder with `qforge design SPEC --out DIR`"),
        ))
    })
}

/// The design's clock in Hz, if `report.json` (top-level or `target.clock_hz`) or
/// `design.json` names one.
fn clock_of(report: &Value, design_json: &Value) -> Option<(f64, String)> {
    let candidates = [
        (report.get("clock_hz"), "report.json clock_hz"),
        (
            report.get("target").and_then(|t| t.get("clock_hz")),
            "report.json target.clock_hz",
        ),
        (design_json.get("clock_hz"), "design.json clock_hz"),
    ];
    candidates.into_iter().find_map(|(v, from)| {
        v.and_then(Value::as_f64)
            .filter(|f| f.is_finite() && *f > 0.0)
            .map(|f| (f, from.to_string()))
    })
}

fn yosys_error(message: String) -> Error {
    Error::Tool {
        tool: "yosys".into(),
        message,
    }
}

/// Cell counts by type of module `name` in a `stat -json` file.
fn cells_by_type(path: &Path, module: &str) -> Result<BTreeMap<String, u64>> {
    let v = read_json(path)?;
    let modules = v.get("modules").and_then(Value::as_object);
    let m = modules
        .and_then(|m| {
            m.iter()
                .find(|(k, _)| k.trim_start_matches('\\') == module)
                .map(|(_, v)| v)
        })
        .ok_or_else(|| {
            yosys_error(format!(
                "{}: no module `{module}` in `stat -json`",
                path.display()
            ))
        })?;
    Ok(m.get("num_cells_by_type")
        .and_then(Value::as_object)
        .map(|o| {
            o.iter()
                .map(|(k, v)| (k.clone(), v.as_u64().unwrap_or(0)))
                .collect()
        })
        .unwrap_or_default())
}

fn sum_where(cells: &BTreeMap<String, u64>, pred: impl Fn(&str) -> bool) -> u64 {
    cells.iter().filter(|(k, _)| pred(k)).map(|(_, n)| *n).sum()
}

/// (LUTs, flip-flops, carries, MACs) of an iCE40 netlist.
fn ice40_counts(c: &BTreeMap<String, u64>) -> (u64, u64, u64, u64) {
    (
        sum_where(c, |k| k == "SB_LUT4"),
        sum_where(c, |k| k.starts_with("SB_DFF")),
        sum_where(c, |k| k == "SB_CARRY"),
        sum_where(c, |k| k == "SB_MAC16"),
    )
}

/// (LUTs, flip-flops, carries, DSPs) of a Xilinx 7-series netlist; an `INV` cell counts as
/// a LUT (it is a LUT1 on the part).
fn xilinx_counts(c: &BTreeMap<String, u64>) -> (u64, u64, u64, u64) {
    let lut = |k: &str| {
        k == "INV"
            || k.strip_prefix("LUT")
                .is_some_and(|d| matches!(d, "1" | "2" | "3" | "4" | "5" | "6"))
    };
    (
        sum_where(c, lut),
        sum_where(c, |k| k.starts_with("FD")),
        sum_where(c, |k| k == "CARRY4"),
        sum_where(c, |k| k.starts_with("DSP48")),
    )
}

/// The ports of module `module` in a Yosys `write_json` netlist.
fn ports_of(path: &Path, module: &str) -> Result<Vec<CorePort>> {
    let v = read_json(path)?;
    let ports = v
        .get("modules")
        .and_then(|m| m.get(module))
        .and_then(|m| m.get("ports"))
        .and_then(Value::as_object)
        .ok_or_else(|| yosys_error(format!("{}: no ports of module `{module}`", path.display())))?;
    Ok(ports
        .iter()
        .map(|(name, p)| CorePort {
            name: name.clone(),
            input: p.get("direction").and_then(Value::as_str) == Some("input"),
            width: p
                .get("bits")
                .and_then(Value::as_array)
                .map_or(1, |b| b.len()),
        })
        .collect())
}

/// Puts the data ports in the design's port order (`in_<name>`, `out_<name>`), the others
/// after them by name.
fn order_ports(ports: Vec<CorePort>, design: &qforge_model::Design) -> Vec<CorePort> {
    let mut rank: BTreeMap<String, usize> = BTreeMap::new();
    for (i, p) in design.inputs.iter().enumerate() {
        rank.insert(format!("in_{}", p.name), i);
    }
    for (i, p) in design.outputs.iter().enumerate() {
        rank.insert(format!("out_{}", p.name), design.inputs.len() + i);
    }
    let mut ports = ports;
    ports.sort_by(|a, b| {
        let ka = rank.get(&a.name).copied().unwrap_or(usize::MAX);
        let kb = rank.get(&b.name).copied().unwrap_or(usize::MAX);
        ka.cmp(&kb).then_with(|| a.name.cmp(&b.name))
    });
    ports
}

/// Control ports of the core, wired to pins of the wrapper through a register.
const CONTROL_IN: [&str; 2] = ["rst", "en"];
const CONTROL_OUT: [&str; 2] = ["valid", "ready"];

/// The place-and-route wrapper of core `name` with ports `ports` (`hdl/<name>_ice40_top.v`).
///
/// Pins: `clk`, `rst`, `en`, `sin`, `sout`, `valid` (and `ready` when the core has it).
/// The core's data inputs, concatenated in port order, are loaded from a shift register fed
/// by `sin` (one bit per clock, first bit to the most significant end) into registers when
/// `en` is high; `rst` and `en` reach the core registered, so the core sees `en` one clock
/// after the pin with the inputs that pin loaded. The data outputs are copied into a
/// parallel-load shift register when the core's `valid` is high and shift out of `sout`,
/// most significant bit first. Every core port is driven by or feeds a wrapper register,
/// so the clock's fmax is set by the core (or by the wrapper's one-LUT paths, which are
/// shorter).
pub fn wrapper_verilog(name: &str, ports: &[CorePort]) -> Result<String> {
    for c in ["clk", "rst", "en"] {
        if !ports.iter().any(|p| p.input && p.name == c && p.width == 1) {
            return Err(Error::Usage(format!(
                "module `{name}` has no 1-bit input `{c}`: not a qforge core; regenerate it with `qforge design`"
            )));
        }
    }
    let data_in: Vec<&CorePort> = ports
        .iter()
        .filter(|p| p.input && p.name != "clk" && !CONTROL_IN.contains(&p.name.as_str()))
        .collect();
    let data_out: Vec<&CorePort> = ports
        .iter()
        .filter(|p| !p.input && !CONTROL_OUT.contains(&p.name.as_str()))
        .collect();
    let ctl_out: Vec<&CorePort> = ports
        .iter()
        .filter(|p| !p.input && CONTROL_OUT.contains(&p.name.as_str()))
        .collect();
    let w_in: usize = data_in.iter().map(|p| p.width).sum();
    let w_out: usize = data_out.iter().map(|p| p.width).sum();
    let has_valid = ctl_out.iter().any(|p| p.name == "valid");
    let pin_bits = ports.iter().map(|p| p.width).sum::<usize>();

    let mut s = String::new();
    let mut line = |l: &str| {
        s.push_str(l);
        s.push('\n');
    };
    line(&format!(
        "// {name}_ice40_top: place-and-route wrapper of `{name}` (hdl/{name}.v), written by `qforge synth`."
    ));
    line(
        "// Not part of the design: it exists only to measure the core's fmax with nextpnr-ice40.",
    );
    line(&format!(
        "// An iCE40 UP5K in its SG48 package has 39 user I/Os; the core has {pin_bits} port bits. This module"
    ));
    line("// serializes the data ports: a shift register fed by pin `sin` is copied into registers that");
    line("// drive the core's data inputs when `en` is high, and the core's data outputs are loaded into a");
    line("// shift register (when the core's `valid` is high) that shifts out of pin `sout`. `rst`, `en` and");
    line(
        "// the core's control outputs are registered too. Every core port is driven by or feeds a",
    );
    line("// register of this module, so the clock's fmax that nextpnr reports is the core's.");
    line(&format!(
        "// Data inputs, most significant first: {} ({w_in} bits).",
        if data_in.is_empty() {
            "none".to_string()
        } else {
            data_in
                .iter()
                .map(|p| format!("{}[{}]", p.name, p.width))
                .collect::<Vec<_>>()
                .join(", ")
        }
    ));
    line(&format!(
        "// Data outputs, most significant first: {} ({w_out} bits).",
        if data_out.is_empty() {
            "none".to_string()
        } else {
            data_out
                .iter()
                .map(|p| format!("{}[{}]", p.name, p.width))
                .collect::<Vec<_>>()
                .join(", ")
        }
    ));
    line("");
    line(&format!("module {name}_ice40_top ("));
    let mut pins = vec![
        "    input  wire clk    // the core's clock".to_string(),
        "    input  wire rst    // registered, then the core's rst".to_string(),
        "    input  wire en     // loads the input registers; registered, then the core's en"
            .to_string(),
    ];
    if w_in > 0 {
        pins.push(
            "    input  wire sin    // serial input data, one bit per clock, most significant first"
                .to_string(),
        );
    }
    if w_out > 0 {
        pins.push(
            "    output wire sout   // serial output data, most significant first".to_string(),
        );
    }
    for p in &ctl_out {
        pins.push(format!(
            "    output reg  {n}{pad}// the core's {n}, registered",
            n = p.name,
            pad = " ".repeat(7usize.saturating_sub(p.name.len()))
        ));
    }
    let n_pins = pins.len();
    for (i, p) in pins.into_iter().enumerate() {
        // The comma goes before the comment.
        let (decl, comment) = p.split_once("//").unwrap_or((&p, ""));
        let decl = decl.trim_end();
        let sep = if i + 1 < n_pins { "," } else { "" };
        line(&format!(
            "{:<24}// {}",
            format!("{decl}{sep}"),
            comment.trim()
        ));
    }
    line(");");
    if w_in > 0 {
        line(&format!("    localparam integer W_IN = {w_in};"));
    }
    if w_out > 0 {
        line(&format!("    localparam integer W_OUT = {w_out};"));
    }
    line("");
    line("    reg rst_q;");
    line("    reg en_q;");
    if w_in > 0 {
        line("    reg [W_IN-1:0] in_sr;  // serial-to-parallel shift register");
        line("    reg [W_IN-1:0] in_q;   // the core's data inputs");
    }
    if w_out > 0 {
        line("    wire [W_OUT-1:0] core_out;");
        line("    reg [W_OUT-1:0] out_sr;  // parallel-to-serial shift register");
    }
    for p in &ctl_out {
        line(&format!("    wire core_{};", p.name));
    }
    line("");
    line("    always @(posedge clk) begin");
    line("        rst_q <= rst;");
    line("        en_q <= en;");
    if w_in > 0 {
        if w_in == 1 {
            line("        in_sr <= sin;");
        } else {
            line("        in_sr <= {in_sr[W_IN-2:0], sin};");
        }
        line("        if (en) in_q <= in_sr;");
    }
    for p in &ctl_out {
        line(&format!("        {n} <= core_{n};", n = p.name));
    }
    if w_out > 0 {
        let shift = if w_out == 1 {
            "1'b0".to_string()
        } else {
            "{out_sr[W_OUT-2:0], 1'b0}".to_string()
        };
        if has_valid {
            line("        if (core_valid) out_sr <= core_out;");
            line(&format!("        else out_sr <= {shift};"));
        } else {
            line("        out_sr <= core_out;");
        }
    }
    line("    end");
    if w_out > 0 {
        line("");
        line("    assign sout = out_sr[W_OUT-1];");
    }
    line("");
    let mut conns = vec![
        ".clk(clk)".to_string(),
        ".rst(rst_q)".to_string(),
        ".en(en_q)".to_string(),
    ];
    let mut hi = w_in;
    for p in &data_in {
        conns.push(format!(".{}(in_q[{}:{}])", p.name, hi - 1, hi - p.width));
        hi -= p.width;
    }
    let mut hi = w_out;
    for p in &data_out {
        conns.push(format!(
            ".{}(core_out[{}:{}])",
            p.name,
            hi - 1,
            hi - p.width
        ));
        hi -= p.width;
    }
    for p in &ctl_out {
        conns.push(format!(".{n}(core_{n})", n = p.name));
    }
    line(&format!("    {name} core ("));
    let n = conns.len();
    for (i, c) in conns.iter().enumerate() {
        line(&format!("        {c}{}", if i + 1 < n { "," } else { "" }));
    }
    line("    );");
    line("endmodule");
    Ok(s)
}

/// The timing constraints of core `name` (`hdl/<name>.sdc`): the clock, and why there are no
/// multicycle paths.
pub fn sdc(name: &str, clock_hz: f64, clock_source: &str, folded: bool, cps: u32) -> String {
    let period_ns = 1e9 / clock_hz;
    let mut s = format!(
        "# {name}.sdc: timing constraints of `{name}` (hdl/{name}.v), written by `qforge synth`.\n\
         # Clock: {:.6} MHz, from {clock_source}.\n\
         create_clock -name clk -period {period_ns:.3} [get_ports clk]\n",
        clock_hz / 1e6
    );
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

fn timed<T>(times: &mut Vec<ToolTime>, step: &str, f: impl FnOnce() -> Result<T>) -> Result<T> {
    let t = Instant::now();
    let r = f();
    times.push(ToolTime {
        step: step.to_string(),
        seconds: t.elapsed().as_secs_f64(),
    });
    r
}

/// Runs Yosys on `script`, saved as `work/<file>` (build products stay in `work`).
fn yosys(yosys: &Path, work: &Path, file: &str, script: &str) -> Result<()> {
    let path = work.join(file);
    std::fs::write(&path, script).map_err(|e| Error::io(&path, e))?;
    run(
        Command::new(yosys)
            .current_dir(work)
            .arg("-q")
            .arg("-s")
            .arg(&path),
        "yosys",
    )
    .map(|_| ())
}

/// Result of the nextpnr run: fmax in MHz and logic cells, or why there is none.
type PnrResult = std::result::Result<(f64, Option<u64>), String>;

/// nextpnr-ice40 on the netlist `json`; `Err(reason)` when the design does not fit.
fn nextpnr(nextpnr: &Path, work: &Path, json: &Path, target_mhz: f64) -> Result<PnrResult> {
    let report = work.join("pnr_report.json");
    let log = work.join("nextpnr.log");
    let out = Command::new(nextpnr)
        .current_dir(work)
        .arg("--up5k")
        .arg("--package")
        .arg("sg48")
        .arg("--json")
        .arg(json)
        .arg("--pcf-allow-unconstrained")
        .arg("--freq")
        .arg(format!("{target_mhz}"))
        .arg("--seed")
        .arg(PNR_SEED.to_string())
        .arg("--timing-allow-fail")
        .arg("--report")
        .arg(&report)
        .arg("-q")
        .arg("-l")
        .arg(&log)
        .output()
        .map_err(|e| Error::Tool {
            tool: "nextpnr-ice40".into(),
            message: format!("cannot start: {e}"),
        })?;
    let text = std::fs::read_to_string(&log).unwrap_or_else(|_| {
        format!(
            "{}{}",
            String::from_utf8_lossy(&out.stdout),
            String::from_utf8_lossy(&out.stderr)
        )
    });
    if !out.status.success() {
        let err: Vec<&str> = text.lines().filter(|l| l.starts_with("ERROR")).collect();
        let fit = [
            "no BELs remaining",
            "Unable to place",
            "too many",
            "Failed to",
        ];
        if err.iter().any(|l| fit.iter().any(|f| l.contains(f))) {
            return Ok(Err(format!(
                "does not fit the {ICE40_DEVICE}: {}",
                err.join("; ")
            )));
        }
        return Err(Error::Tool {
            tool: "nextpnr-ice40".into(),
            message: format!("failed ({}):\n{text}", out.status),
        });
    }
    let rep = read_json(&report).ok();
    let from_report = rep.as_ref().and_then(|r| {
        let fmax = r.get("fmax")?.as_object()?;
        fmax.values()
            .filter_map(|v| v.get("achieved").and_then(Value::as_f64))
            .reduce(f64::min)
    });
    let fmax = from_report.or_else(|| fmax_from_log(&text));
    let cells = rep.as_ref().and_then(|r| {
        r.get("utilization")?
            .get("ICESTORM_LC")?
            .get("used")?
            .as_u64()
    });
    match fmax {
        Some(f) if f > 0.0 => Ok(Ok((f, cells))),
        _ => Err(Error::Tool {
            tool: "nextpnr-ice40".into(),
            message: format!("no `Max frequency for clock` in its report or log:\n{text}"),
        }),
    }
}

/// The last `Max frequency for clock '...': F MHz` of a nextpnr log (the one after routing).
fn fmax_from_log(log: &str) -> Option<f64> {
    log.lines()
        .filter_map(|l| {
            let rest = l.split("Max frequency for clock").nth(1)?;
            let rest = rest.split("': ").nth(1)?;
            rest.split_whitespace().next()?.parse::<f64>().ok()
        })
        .next_back()
}

/// Runs the tools for `device` on design folder `dir`. Tool failures and bad input are
/// errors (exit 2); whether the design fits and meets its rate is in the result
/// ([`Synth::problems`]). Nothing is written into `dir` (see [`write_results`]).
pub fn synth_dir(dir: &Path, device: Device) -> Result<Synth> {
    let (design, core) = core_source(dir)?;
    let report_path = dir.join("report.json");
    if !report_path.is_file() {
        return Err(Error::Usage(format!(
            "{}: missing; regenerate the folder with `qforge design SPEC --out {}`",
            report_path.display(),
            dir.display()
        )));
    }
    let report = read_json(&report_path)?;
    let design_json = read_json(&dir.join("design.json"))?;
    let yosys_bin = tool("yosys", "yosys")?;
    let nextpnr_bin = if device.ice40() {
        Some(tool("nextpnr-ice40", "nextpnr-ice40")?)
    } else {
        None
    };
    let name = design.name.clone();
    let cps = design.clocks_per_sample.max(1);
    let clock = clock_of(&report, &design_json);
    let (clock_hz, clock_source) = clock.clone().unwrap_or((
        DEFAULT_SDC_CLOCK_HZ,
        "no clock_hz in the design folder: the default".to_string(),
    ));
    let target_mhz = clock.map_or(DEFAULT_PNR_CLOCK_HZ, |c| c.0) / 1e6;
    let work = scratch_dir("synth")?;
    let w = work.path();
    let core_s = core.display().to_string();

    // Ports (elaborated) and the iCE40 run without DSPs, one Yosys process.
    let mut times = Vec::new();
    let ports_json = w.join("ports.json");
    let nodsp = w.join("ice40_nodsp.json");
    let script = format!(
        "read_verilog {core_s}\nhierarchy -check -top {name}\nproc\nwrite_json {p}\n{synth}",
        p = ports_json.display(),
        synth = if device.ice40() {
            format!(
                "synth_ice40 -top {name}\ntee -q -o {} stat -json\n",
                nodsp.display()
            )
        } else {
            String::new()
        }
    );
    let step = if device.ice40() {
        "yosys synth_ice40"
    } else {
        "yosys read"
    };
    timed(&mut times, step, || {
        yosys(&yosys_bin, w, "ice40.ys", &script)
    })?;
    let ports = order_ports(ports_of(&ports_json, &name)?, &design);
    let folded = ports.iter().any(|p| !p.input && p.name == "ready")
        || design_json.get("architecture").and_then(Value::as_str) == Some("folded");

    let xilinx_job = |times: &mut Vec<ToolTime>| -> Result<Option<Xilinx7>> {
        if !device.xilinx7() {
            return Ok(None);
        }
        let stat = w.join("xilinx7.json");
        let script = format!(
            "read_verilog {core_s}\nsynth_xilinx -top {name}\ntee -q -o {} stat -json\n",
            stat.display()
        );
        timed(times, "yosys synth_xilinx", || {
            yosys(&yosys_bin, w, "xilinx7.ys", &script)
        })?;
        let (luts, flip_flops, carries, dsp48) = xilinx_counts(&cells_by_type(&stat, &name)?);
        Ok(Some(Xilinx7 {
            dsp48,
            cost_model_dsp_blocks: crate::cost::Cost::dsp_blocks_of(&design, (18, 25)),
            luts,
            flip_flops,
            carries,
        }))
    };

    let ice40_job = |times: &mut Vec<ToolTime>| -> Result<Option<(Ice40, String)>> {
        let Some(nextpnr_bin) = &nextpnr_bin else {
            return Ok(None);
        };
        let (luts_no_dsp, flip_flops_no_dsp, carries_no_dsp, _) =
            ice40_counts(&cells_by_type(&nodsp, &name)?);
        let wrapper = wrapper_verilog(&name, &ports)?;
        let top = format!("{name}_ice40_top");
        let top_v = w.join(format!("{top}.v"));
        std::fs::write(&top_v, &wrapper).map_err(|e| Error::io(&top_v, e))?;
        let stat = w.join("ice40_dsp.json");
        let netlist = w.join("ice40_pnr.json");
        // -noflatten: the core stays a module of its own for `stat`; flattened for nextpnr.
        let script = format!(
            "read_verilog {core_s} {}\nsynth_ice40 -dsp -noflatten -top {top}\ntee -q -o {} stat -json\nflatten\nopt_clean\nwrite_json {}\n",
            top_v.display(),
            stat.display(),
            netlist.display()
        );
        timed(times, "yosys synth_ice40 -dsp", || {
            yosys(&yosys_bin, w, "ice40_dsp.ys", &script)
        })?;
        let (luts, flip_flops, carries, sb_mac16) = ice40_counts(&cells_by_type(&stat, &name)?);
        let too_big = sb_mac16 > UP5K_SB_MAC16 || luts > UP5K_LUTS || flip_flops > UP5K_LUTS;
        let pnr = if too_big {
            Err(format!(
                "not run: {sb_mac16} SB_MAC16 (of {UP5K_SB_MAC16}), {luts} LUTs and {flip_flops} flip-flops (of {UP5K_LUTS}) do not fit the {ICE40_DEVICE}"
            ))
        } else {
            timed(times, "nextpnr-ice40", || {
                nextpnr(nextpnr_bin, w, &netlist, target_mhz)
            })?
        };
        let (fmax_mhz, logic_cells, place_and_route) = match pnr {
            Ok((f, c)) => (Some(f), c, "ok".to_string()),
            Err(why) => (None, None, why),
        };
        let max_sample_rate_hz = fmax_mhz.map(|f| f * 1e6 / f64::from(cps));
        Ok(Some((
            Ice40 {
                sb_mac16,
                cost_model_dsp_blocks: crate::cost::Cost::dsp_blocks_of(&design, (16, 16)),
                luts,
                flip_flops,
                carries,
                fmax_mhz,
                max_sample_rate_hz,
                meets_sample_rate: max_sample_rate_hz.is_some_and(|r| r >= design.sample_rate_hz),
                luts_no_dsp,
                flip_flops_no_dsp,
                carries_no_dsp,
                logic_cells,
                target_mhz,
                seed: PNR_SEED,
                place_and_route,
                device: ICE40_DEVICE.to_string(),
                note: ICE40_NOTE.to_string(),
            },
            wrapper,
        )))
    };

    // The Xilinx run beside the iCE40 chain (two cores are common).
    let (ice, xil) = std::thread::scope(|s| {
        let x = s.spawn(|| {
            let mut t = Vec::new();
            (xilinx_job(&mut t), t)
        });
        let mut t = Vec::new();
        let i = ice40_job(&mut t);
        let (xr, xt) = x.join().unwrap_or_else(|_| {
            (
                Err(Error::Tool {
                    tool: "yosys".into(),
                    message: "the synth_xilinx thread panicked".into(),
                }),
                Vec::new(),
            )
        });
        t.extend(xt);
        ((i, t), xr)
    });
    let (ice, ice_times) = ice;
    times.extend(ice_times);
    let ice = ice?;
    let xilinx7 = xil?;
    let (ice40, wrapper) = match ice {
        Some((i, w)) => (Some(i), Some(w)),
        None => (None, None),
    };
    Ok(Synth {
        sdc: sdc(&name, clock_hz, &clock_source, folded, cps),
        name,
        sample_rate_hz: design.sample_rate_hz,
        clocks_per_sample: cps,
        folded,
        clock_hz,
        clock_source,
        ice40,
        xilinx7,
        tool_seconds: times,
        wrapper,
    })
}

/// The `synthesis` keys this run adds to `report.json`.
pub fn report_keys(s: &Synth) -> serde_json::Map<String, Value> {
    let mut m = serde_json::Map::new();
    if let Some(i) = &s.ice40 {
        m.insert("ice40".into(), serde_json::to_value(i).unwrap_or_default());
    }
    if let Some(x) = &s.xilinx7 {
        m.insert(
            "xilinx7".into(),
            serde_json::to_value(x).unwrap_or_default(),
        );
    }
    m
}

/// Writes `hdl/<name>_ice40_top.v` (when iCE40 ran), `hdl/<name>.sdc` and merges the
/// `synthesis` keys into `report.json` (other keys kept), each file atomically.
pub fn write_results(dir: &Path, s: &Synth) -> Result<Vec<PathBuf>> {
    let hdl = dir.join("hdl");
    let mut written = Vec::new();
    if let Some(w) = &s.wrapper {
        let p = hdl.join(format!("{}_ice40_top.v", s.name));
        write_atomic(&p, w.as_bytes())?;
        written.push(p);
    }
    let p = hdl.join(format!("{}.sdc", s.name));
    write_atomic(&p, s.sdc.as_bytes())?;
    written.push(p);
    let path = dir.join("report.json");
    let mut r = read_json(&path)?;
    if let Some(obj) = r.as_object_mut() {
        let synth = obj
            .entry("synthesis")
            .or_insert_with(|| Value::Object(Default::default()));
        if !synth.is_object() {
            *synth = Value::Object(Default::default());
        }
        if let Some(so) = synth.as_object_mut() {
            so.extend(report_keys(s));
        }
    }
    let mut out = serde_json::to_string_pretty(&r)
        .map_err(|e| Error::Internal(format!("synthesis report serialization: {e}")))?;
    out.push('\n');
    write_atomic(&path, out.as_bytes())?;
    written.push(path);
    Ok(written)
}

/// The human table of `qforge synth`.
pub fn render_table(s: &Synth) -> String {
    let mut t = String::new();
    let o = |v: Option<f64>, scale: f64| v.map_or("-".to_string(), |x| format!("{:.2}", x / scale));
    t.push_str(&format!(
        "{}: {}, {} clock(s) per sample, sample rate {:.4} MHz; constraints at {:.3} MHz ({})\n",
        s.name,
        if s.folded { "folded" } else { "parallel" },
        s.clocks_per_sample,
        s.sample_rate_hz / 1e6,
        s.clock_hz / 1e6,
        s.clock_source
    ));
    t.push_str(&format!(
        "  {:<24} {:>5} {:>10} {:>7} {:>7} {:>7} {:>9} {:>14}\n",
        "device", "DSP", "cost model", "LUTs", "FFs", "carries", "fmax MHz", "max rate MHz"
    ));
    if let Some(i) = &s.ice40 {
        t.push_str(&format!(
            "  {:<24} {:>5} {:>10} {:>7} {:>7} {:>7} {:>9} {:>14}\n",
            "iCE40 UP5K (-dsp)",
            i.sb_mac16,
            i.cost_model_dsp_blocks,
            i.luts,
            i.flip_flops,
            i.carries,
            o(i.fmax_mhz, 1.0),
            o(i.max_sample_rate_hz, 1e6)
        ));
        t.push_str(&format!(
            "  {:<24} {:>5} {:>10} {:>7} {:>7} {:>7} {:>9} {:>14}\n",
            "iCE40 UP5K (no DSP)",
            0,
            "",
            i.luts_no_dsp,
            i.flip_flops_no_dsp,
            i.carries_no_dsp,
            "",
            ""
        ));
    }
    if let Some(x) = &s.xilinx7 {
        t.push_str(&format!(
            "  {:<24} {:>5} {:>10} {:>7} {:>7} {:>7} {:>9} {:>14}\n",
            "Xilinx 7 series",
            x.dsp48,
            x.cost_model_dsp_blocks,
            x.luts,
            x.flip_flops,
            x.carries,
            "",
            ""
        ));
    }
    if let Some(i) = &s.ice40 {
        t.push_str(&format!(
            "  iCE40 place and route ({ICE40_DEVICE}, target {:.3} MHz, seed {}): {}; {}\n",
            i.target_mhz, i.seed, i.place_and_route, i.note
        ));
    }
    let times: Vec<String> = s
        .tool_seconds
        .iter()
        .map(|t| format!("{} {:.1} s", t.step, t.seconds))
        .collect();
    t.push_str(&format!("  tools: {}\n", times.join(", ")));
    t
}

#[cfg(test)]
mod tests {
    use super::*;

    fn port(name: &str, input: bool, width: usize) -> CorePort {
        CorePort {
            name: name.into(),
            input,
            width,
        }
    }

    #[test]
    fn wrapper_slices_ports_in_order() {
        let ports = vec![
            port("clk", true, 1),
            port("rst", true, 1),
            port("en", true, 1),
            port("in_a", true, 16),
            port("in_b", true, 12),
            port("out_y", false, 18),
            port("valid", false, 1),
            port("ready", false, 1),
        ];
        let v = wrapper_verilog("f", &ports).unwrap();
        assert!(v.contains("module f_ice40_top ("));
        assert!(v.contains(".in_a(in_q[27:12])"));
        assert!(v.contains(".in_b(in_q[11:0])"));
        assert!(v.contains(".out_y(core_out[17:0])"));
        assert!(v.contains("output reg  ready"));
        assert!(v.contains(".ready(core_ready)"));
        assert!(!v.contains(",,"), "{v}");
        let no_clk = &ports[1..];
        assert!(wrapper_verilog("f", no_clk).is_err());
    }

    #[test]
    fn fmax_parsed_from_the_last_log_line() {
        let log = "Info: Max frequency for clock 'clk$SB_IO_IN_$glb_clk': 20.10 MHz (PASS at 12.00 MHz)\n\
                   Info: Max frequency for clock 'clk$SB_IO_IN_$glb_clk': 25.04 MHz (PASS at 12.00 MHz)\n";
        assert_eq!(fmax_from_log(log), Some(25.04));
        assert_eq!(fmax_from_log("nothing"), None);
    }

    #[test]
    fn xilinx_luts_are_summed() {
        let c: BTreeMap<String, u64> = [
            ("LUT1", 1),
            ("LUT6", 4),
            ("LUT6_2", 100),
            ("INV", 2),
            ("FDRE", 3),
            ("FDSE", 1),
            ("CARRY4", 2),
            ("DSP48E1", 5),
        ]
        .into_iter()
        .map(|(k, v)| (k.to_string(), v))
        .collect();
        assert_eq!(xilinx_counts(&c), (7, 4, 2, 5));
    }

    #[test]
    fn sdc_has_the_period() {
        let s = sdc("f", 100e6, "x", true, 49);
        assert!(s.contains("create_clock -name clk -period 10.000 [get_ports clk]"));
        assert!(s.contains("folded"));
    }
}
