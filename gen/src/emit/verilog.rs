//! The Verilog backend: one synthesizable Verilog-2001 module per design
//! (`hdl/<name>.v`) and its self-checking test bench (`hdl/tb_<name>.v`, for Icarus
//! Verilog and Verilator).
//!
//! The module is the parallel datapath of FIXED_POINT.md's "Hardware interface": every
//! sum of the IR is combinational logic between the state registers, and the accepting
//! clock edge loads the output registers and the next state (latency 1, one sample per
//! clock). Every product is its own wire, exactly as wide as the product of its explicitly
//! sign- or zero-extended operands; every term is extended and shifted into the
//! accumulator width as its own wire, so no Verilog expression depends on
//! context-determined widths or on mixing signed and unsigned operands. Rounding is
//! "add half, then `>>>`", saturation compares against `localparam` limits, wrap keeps
//! the low bits. Bits that the arithmetic provably discards (the high bits of a wrapped
//! value, say) are collected into one `unused` wire so that `verilator -Wall` stays quiet
//! without switching any warning off elsewhere.

use super::plan::{OverflowPlan, Plan, QuantStep, Reads, SumPlan, TermPlan};
use super::{Emitted, Header};
use crate::error::{Error, Result};
use askama::Template;
use qforge_model::{Design, Format, Operand, Overflow, Rounding, Target};
use std::collections::HashSet;
use std::path::PathBuf;

mod folded;

/// A `localparam`: `localparam <ty> <name> = <value>;`, and why.
#[derive(Debug, Clone)]
struct Param {
    /// `integer`, `signed [15:0]`, `[W_STEP-1:0]`.
    ty: String,
    name: String,
    value: String,
    comment: String,
}

impl Param {
    fn new(ty: impl Into<String>, name: &str, value: impl ToString, comment: String) -> Param {
        Param {
            ty: ty.into(),
            name: name.to_string(),
            value: value.to_string(),
            comment,
        }
    }

    /// `localparam integer <name> = <value>;`.
    fn int(name: &str, value: u32, comment: impl Into<String>) -> Param {
        Param::new("integer", name, value, comment.into())
    }
}

/// A declared wire or register: `<kind> <ty><name>[ = <init>];`, and why.
#[derive(Debug, Clone)]
struct Decl {
    /// `wire` or `reg ` (padded so that names line up).
    kind: &'static str,
    /// Type prefix with its trailing space (`signed [W_X-1:0] `), or empty.
    ty: String,
    /// Identifier (or a comma-separated list of them).
    name: String,
    /// Continuous assignment of a wire.
    init: Option<String>,
    comment: String,
}

impl Decl {
    fn wire(ty: String, name: &str, init: String, comment: impl Into<String>) -> Decl {
        Decl {
            kind: "wire",
            ty,
            name: name.to_string(),
            init: Some(init),
            comment: comment.into(),
        }
    }

    fn reg(ty: String, name: &str, comment: impl Into<String>) -> Decl {
        Decl {
            kind: "reg ",
            ty,
            name: name.to_string(),
            init: None,
            comment: comment.into(),
        }
    }
}

/// A clocked assignment `<lhs> <= <rhs>;`.
#[derive(Debug, Clone)]
struct Assign {
    lhs: String,
    rhs: String,
}

impl Assign {
    fn new(lhs: &str, rhs: impl Into<String>) -> Assign {
        Assign {
            lhs: lhs.to_string(),
            rhs: rhs.into(),
        }
    }

    /// `<lhs> <= {<w>{1'b0}};`.
    fn zero(lhs: &str, w: &str) -> Assign {
        Assign::new(lhs, zeros(w))
    }
}

/// `{W{1'b0}}`: a zero of a width parameter.
fn zeros(w: &str) -> String {
    format!("{{{w}{{1'b0}}}}")
}

/// One sum of the IR, rendered.
#[derive(Debug, Clone)]
struct SumView {
    /// Heading comment lines.
    heading: Vec<String>,
    /// Its localparams (accumulator width, shift, rounding constant, limits).
    params: Vec<Param>,
    /// Its wires, in data-flow order.
    wires: Vec<Decl>,
}

/// A port of the module: `<dir> <ty><name>`.
#[derive(Debug, Clone)]
struct PortView {
    /// `input  wire`, `output reg `, `output wire`.
    dir: &'static str,
    /// Type prefix with its trailing space, or empty.
    ty: String,
    name: String,
    comment: String,
}

impl PortView {
    fn bit(dir: &'static str, name: &str, comment: impl Into<String>) -> PortView {
        PortView {
            dir,
            ty: String::new(),
            name: name.to_string(),
            comment: comment.into(),
        }
    }
}

#[derive(Template)]
#[template(path = "verilog/module.v", escape = "none")]
struct ModuleView {
    header: Vec<String>,
    name: String,
    ports: Vec<PortView>,
    widths: Vec<Param>,
    coefs: Vec<Param>,
    regs: Vec<Decl>,
    sums: Vec<SumView>,
    resets: Vec<Assign>,
    loads: Vec<Assign>,
    unused: Option<String>,
    /// The TDM core's channel memories (`None`: the single-channel core).
    tdm: Option<TdmView>,
    /// The accepting condition of the registers: `en`, or `take` in the TDM core.
    take: &'static str,
}

/// The TDM core (`<name>_tdm`): the same sums, with every state register replaced by a
/// memory of `channels` entries read and written at the sample's channel `ch`.
#[derive(Debug, Clone)]
struct TdmView {
    /// C, the channels served.
    channels: u32,
    /// Bits of a channel id (`ch`, `tuser`).
    ch_w: u32,
    /// Per state: `<state>_mem[ch] <= <next>` at an accepting edge.
    writes: Vec<Assign>,
    /// Per state: `<state>_mem[clr_ch] <= 0` while clearing.
    clears: Vec<Assign>,
}

/// Bits of a channel id `0..channels` (at least 1).
pub(crate) fn channel_bits(channels: u32) -> u32 {
    (u32::BITS - channels.saturating_sub(1).leading_zeros()).max(1)
}

/// A port of the design under test, as the test bench declares and connects it.
#[derive(Debug, Clone)]
struct TbPort {
    /// `reg ` (driven by the bench) or `wire`.
    kind: &'static str,
    /// Type prefix with its trailing space, e.g. `signed [15:0] `.
    ty: String,
    /// Port name.
    id: String,
}

/// An input of the test bench: the port and the 64-bit value read from the CSV.
#[derive(Debug, Clone)]
struct TbInput {
    id: String,
    /// `v_<name>`.
    var: String,
    /// MSB index of the port.
    msb: u32,
    /// Zero at the port's width, as a literal.
    zero: String,
}

#[derive(Template)]
#[template(path = "verilog/tb.v", escape = "none")]
struct TbView {
    header: Vec<String>,
    name: String,
    latency: u32,
    latency_msb: u32,
    /// The design has a `ready` output (folded): samples are applied when it is high.
    folded: bool,
    ports: Vec<TbPort>,
    inputs: Vec<TbInput>,
    /// `$fscanf` format of one row, e.g. `%d,%d\n` (escaped for a Verilog string).
    row_format: String,
    /// `v_a, v_b`.
    row_args: String,
    n_inputs: usize,
    /// Output header line (escaped), e.g. `y0,y1\n`.
    out_header: String,
    /// `%0d,%0d\n`.
    out_format: String,
    /// `out_a, out_b`.
    out_args: String,
    /// MSB index of the concatenated outputs (hold check).
    out_msb: u32,
    /// `{out_a, out_b}`.
    out_concat: String,
    /// The outputs (standalone mode: one expected register `e_<id>` each).
    outs: Vec<TbPort>,
    /// `e_out_a, e_out_b`.
    expect_args: String,
    /// `{e_out_a, e_out_b}`.
    expect_concat: String,
    /// `%0d %0d` (a message's values).
    out_format_sp: String,
    /// `$fscanf` format of an expected row, `%d,%d\n`.
    expect_format: String,
}

/// A value the datapath reads: an input port, a state register or a signal wire.
#[derive(Debug, Clone)]
struct Val {
    ident: String,
    /// Its width parameter.
    w: String,
    format: Format,
}

/// The values of a design by kind (outputs are written, never read).
struct Vals {
    inputs: Vec<Val>,
    outputs: Vec<Val>,
    states: Vec<Val>,
    signals: Vec<Val>,
}

impl Vals {
    fn operand(&self, op: Operand) -> &Val {
        match op {
            Operand::Input(i) => &self.inputs[i],
            Operand::State(i) => &self.states[i],
            Operand::Signal(i) => &self.signals[i],
        }
    }

    fn target(&self, t: Target) -> &Val {
        match t {
            Target::Output(i) => &self.outputs[i],
            Target::State(i) => &self.states[i],
            Target::Signal(i) => &self.signals[i],
        }
    }

    /// The identifiers of the values `reads` says nothing reads.
    fn unread(&self, reads: &Reads) -> Vec<String> {
        let pick = |v: &[Val], r: &[bool]| -> Vec<String> {
            v.iter()
                .zip(r)
                .filter(|(_, &r)| !r)
                .map(|(v, _)| v.ident.clone())
                .collect()
        };
        let mut out = pick(&self.inputs, &reads.inputs);
        out.extend(pick(&self.states, &reads.states));
        out.extend(pick(&self.signals, &reads.signals));
        out
    }
}

/// `signed [W-1:0] ` (or without `signed `): the type prefix of a value of format `f`.
fn vty(f: Format, w: &str) -> String {
    format!("{}{} ", sgn(f), range(w))
}

/// A Verilog sized literal of `width` bits holding `v` (two's complement): decimal when
/// that is exact and short, hexadecimal otherwise (never more digits than bits, so
/// neither Icarus nor Verilator truncates).
fn lit(width: u32, v: i128, signed: bool) -> String {
    let s = if signed { "s" } else { "" };
    let fits_pos = width >= 2 || !signed;
    if (0..(1i128 << 62)).contains(&v) && fits_pos {
        let limit = if signed { width - 1 } else { width };
        if limit >= 127 || v < (1i128 << limit) {
            return format!("{width}'{s}d{v}");
        }
    }
    let ndig = width.div_ceil(4);
    let mut digits = String::with_capacity(ndig as usize);
    for d in (0..ndig).rev() {
        let mut nib = 0u32;
        for b in 0..4 {
            let bit = d * 4 + b;
            if bit < width {
                let one = if bit >= 127 {
                    v < 0
                } else {
                    (v >> bit) & 1 == 1
                };
                if one {
                    nib |= 1 << b;
                }
            }
        }
        digits.push(char::from_digit(nib, 16).expect("a nibble"));
    }
    format!("{width}'{s}h{digits}")
}

/// `signed ` or nothing.
fn sgn(f: Format) -> &'static str {
    if f.signed {
        "signed "
    } else {
        ""
    }
}

/// Extends (or truncates) `src` (`width` bits; `signed` says whether its MSB is a sign
/// bit) to exactly `to` bits; truncated bits go to `dropped`.
fn extend(src: &str, width: u32, signed: bool, to: u32, dropped: &mut Vec<String>) -> String {
    use std::cmp::Ordering::*;
    match to.cmp(&width) {
        Equal => src.to_string(),
        Greater => {
            let fill = if signed {
                format!("{src}[{}]", width - 1)
            } else {
                "1'b0".to_string()
            };
            format!("{{{{{}{{{fill}}}}}, {src}}}", to - width)
        }
        Less => {
            dropped.push(format!("{src}[{}:{to}]", width - 1));
            format!("{src}[{}:0]", to - 1)
        }
    }
}

/// `[W_X-1:0]`.
fn range(wparam: &str) -> String {
    format!("[{wparam}-1:0]")
}

/// A readable rounding name.
fn rounding_name(r: Rounding) -> &'static str {
    match r {
        Rounding::Floor => "floor (arithmetic shift right)",
        Rounding::Nearest => "nearest (add half an LSB, then arithmetic shift right)",
    }
}

/// Identifier registry: every generated name is unique or emission fails loudly.
struct Names(HashSet<String>);

impl Names {
    fn take(&mut self, name: String) -> Result<String> {
        if !is_identifier(&name) {
            return Err(Error::Usage(format!(
                "verilog backend: `{name}` is not a usable Verilog identifier; rename the port or register"
            )));
        }
        if !self.0.insert(name.to_ascii_lowercase()) {
            return Err(Error::Usage(format!(
                "verilog backend: the generated name `{name}` is used twice; rename a port, register or coefficient"
            )));
        }
        Ok(name)
    }
}

/// Verilog-2001 / SystemVerilog keywords a spec name could plausibly hit.
const KEYWORDS: &[&str] = &[
    "always",
    "and",
    "assign",
    "begin",
    "bit",
    "buf",
    "byte",
    "case",
    "casex",
    "casez",
    "cell",
    "config",
    "default",
    "defparam",
    "design",
    "disable",
    "do",
    "edge",
    "else",
    "end",
    "endcase",
    "endfunction",
    "endgenerate",
    "endmodule",
    "endtask",
    "event",
    "for",
    "force",
    "forever",
    "fork",
    "function",
    "generate",
    "genvar",
    "if",
    "initial",
    "inout",
    "input",
    "int",
    "integer",
    "join",
    "library",
    "localparam",
    "logic",
    "longint",
    "module",
    "nand",
    "negedge",
    "nor",
    "not",
    "or",
    "output",
    "parameter",
    "posedge",
    "real",
    "reg",
    "repeat",
    "shortint",
    "signed",
    "string",
    "supply0",
    "supply1",
    "table",
    "task",
    "time",
    "tri",
    "unsigned",
    "wait",
    "while",
    "wire",
    "xnor",
    "xor",
];

fn is_identifier(s: &str) -> bool {
    let mut c = s.chars();
    matches!(c.next(), Some(ch) if ch.is_ascii_alphabetic() || ch == '_')
        && c.all(|ch| ch.is_ascii_alphanumeric() || ch == '_')
        && !KEYWORDS.contains(&s)
}

/// The module and test bench of a design.
pub fn emit(design: &Design, header: &Header) -> Result<Vec<Emitted>> {
    design
        .validate()
        .map_err(|e| Error::Internal(format!("verilog backend: invalid design: {e}")))?;
    emit_planned(design, &Plan::new(design)?, header)
}

/// The module and test bench of a design, from its emit plan.
pub fn emit_planned(design: &Design, plan: &Plan, header: &Header) -> Result<Vec<Emitted>> {
    let design = &plan.named(design); // coefficient names from the plan
    let tb = tb_view(design, header);
    let render = |r: std::result::Result<String, askama::Error>| {
        r.map_err(|e| Error::Internal(format!("verilog template: {e}")))
    };
    let mut m = match &plan.folded {
        Some(f) => render(folded::module(design, plan, f, header)?.render())?,
        None => render(module_view(design, plan, header, 1)?.render())?,
    };
    m.push('\n');
    let mut t = render(tb.render())?;
    t.push('\n');
    Ok(vec![
        Emitted {
            path: PathBuf::from(format!("hdl/{}.v", design.name)),
            contents: m,
        },
        Emitted {
            path: PathBuf::from(format!("hdl/tb_{}.v", design.name)),
            contents: t,
        },
    ])
}

/// The TDM core `hdl/<name>_tdm.v` of a parallel design: one datapath, `channels` copies
/// of the state (see [`TdmView`]). The arithmetic is the single-channel module's, sum for
/// sum; only where the state lives changes.
pub fn emit_tdm(design: &Design, plan: &Plan, header: &Header, channels: u32) -> Result<Emitted> {
    if plan.folded.is_some() || channels < 2 {
        return Err(Error::Internal(format!(
            "verilog backend: a TDM core needs a parallel design and at least 2 channels \
             ({channels} asked)"
        )));
    }
    let design = &plan.named(design);
    let mut m = module_view(design, plan, header, channels)?
        .render()
        .map_err(|e| Error::Internal(format!("verilog template: {e}")))?;
    m.push('\n');
    Ok(Emitted {
        path: PathBuf::from(format!("hdl/{}_tdm.v", design.name)),
        contents: m,
    })
}

/// The clock, reset and enable ports.
fn control_ports(rst: &str, en: &str) -> Vec<PortView> {
    vec![
        PortView::bit("input  wire", "clk", "rising-edge clock"),
        PortView::bit("input  wire", "rst", rst),
        PortView::bit("input  wire", "en", en),
    ]
}

/// Takes a value's identifier and its width parameter `W_<ID>`, declared with `comment`.
fn value(
    names: &mut Names,
    id: String,
    format: Format,
    widths: &mut Vec<Param>,
    comment: String,
) -> Result<Val> {
    let ident = names.take(id)?;
    let w = names.take(format!("W_{}", ident.to_ascii_uppercase()))?;
    widths.push(Param::int(&w, format.word, comment));
    Ok(Val { ident, w, format })
}

/// Declares the port `in_<name>` (`input`) or `out_<name>` and its width parameter;
/// `what` follows the format in the port's comment.
fn port(
    names: &mut Names,
    p: &qforge_model::Port,
    input: bool,
    widths: &mut Vec<Param>,
    ports: &mut Vec<PortView>,
    what: &str,
) -> Result<Val> {
    let (prefix, dir, kind) = if input {
        ("in", "input  wire", "input")
    } else {
        ("out", "output reg ", "output")
    };
    let v = value(
        names,
        format!("{prefix}_{}", p.name),
        p.format,
        widths,
        format!("{kind} {} is {}", p.name, p.format),
    )?;
    ports.push(PortView {
        dir,
        ty: vty(p.format, &v.w),
        name: v.ident.clone(),
        comment: format!("{} {what}", p.format),
    });
    Ok(v)
}

/// The ports, registers and signals of the parallel module, with their width parameters.
fn parallel_values(names: &mut Names, d: &Design, m: &mut ModuleView) -> Result<Vals> {
    let mut inputs = Vec::new();
    for p in &d.inputs {
        inputs.push(port(
            names,
            p,
            true,
            &mut m.widths,
            &mut m.ports,
            "raw code",
        )?);
    }
    let mut outputs = Vec::new();
    for p in &d.outputs {
        let what = "raw code, held until the next valid";
        outputs.push(port(names, p, false, &mut m.widths, &mut m.ports, what)?);
    }
    m.ports.push(PortView::bit(
        "output reg ",
        "valid",
        format!(
            "high for one clock, {} clock(s) after the accepting edge",
            d.latency
        ),
    ));
    let mut states = Vec::new();
    for r in &d.states {
        let comment = format!("state {} is {}: {}", r.name, r.format, one_line(&r.note));
        let v = value(names, r.name.clone(), r.format, &mut m.widths, comment)?;
        m.regs.push(Decl::reg(
            vty(r.format, &v.w),
            &v.ident,
            format!("state {}", r.format),
        ));
        states.push(v);
    }
    let mut signals = Vec::new();
    for r in &d.signals {
        let comment = format!("signal {} is {}: {}", r.name, r.format, one_line(&r.note));
        signals.push(value(
            names,
            r.name.clone(),
            r.format,
            &mut m.widths,
            comment,
        )?);
    }
    Ok(Vals {
        inputs,
        outputs,
        states,
        signals,
    })
}

/// The `localparam` of a coefficient's raw code.
fn coef_param(names: &mut Names, k: &qforge_model::Coefficient) -> Result<Param> {
    let id = names.take(k.name.to_ascii_uppercase())?;
    Ok(Param::new(
        format!("{}[{}:0]", sgn(k.format), k.format.word - 1),
        &id,
        lit(k.format.word, k.raw as i128, k.format.signed),
        format!(
            "{} = {:e} (target {:e})",
            k.format,
            k.quantized_value(),
            k.value
        ),
    ))
}

fn module_view(d: &Design, plan: &Plan, header: &Header, channels: u32) -> Result<ModuleView> {
    let mut names = Names(HashSet::new());
    for fixed in ["clk", "rst", "en", "valid", "unused"] {
        names.take(fixed.to_string())?;
    }
    let tdm = channels > 1;
    if tdm {
        for fixed in [
            "ch", "ready", "take", "clearing", "clr_ch", "CHANNELS", "CH_W", "LAST_CH", "CH_ONE",
        ] {
            names.take(fixed.to_string())?;
        }
    }
    let name = if tdm {
        names.take(format!("{}_tdm", d.name))?
    } else {
        names.take(d.name.clone())?
    };
    let mut m = ModuleView {
        header: header.lines(),
        name,
        ports: control_ports(
            "synchronous, active high: state and outputs to zero, valid low",
            "a rising edge with en high takes one input sample",
        ),
        widths: Vec::new(),
        coefs: Vec::new(),
        regs: Vec::new(),
        sums: Vec::new(),
        resets: Vec::new(),
        loads: Vec::new(),
        unused: None,
        tdm: None,
        take: if tdm { "take" } else { "en" },
    };
    let vals = parallel_values(&mut names, d, &mut m)?;
    let mut tv = TdmView {
        channels,
        ch_w: channel_bits(channels),
        writes: Vec::new(),
        clears: Vec::new(),
    };
    if tdm {
        m.ports.insert(
            3,
            PortView {
                dir: "input  wire",
                ty: "[CH_W-1:0] ".into(),
                name: "ch".into(),
                comment: format!(
                    "channel of the sample taken at this edge, 0 .. {}",
                    channels - 1
                ),
            },
        );
        m.ports.push(PortView::bit(
            "output wire",
            "ready",
            format!("low while the {channels} state copies are cleared (rst, power-up)"),
        ));
        // Every state register becomes a memory of C entries, read at the sample's channel.
        let mut regs = Vec::new();
        for (r, v) in m.regs.iter().zip(&vals.states) {
            let mem = names.take(format!("{}_mem", v.ident))?;
            regs.push(Decl::reg(
                r.ty.clone(),
                &format!("{mem} [0:CHANNELS-1]"),
                format!("{}, one per channel", r.comment),
            ));
            regs.push(Decl::wire(
                r.ty.clone(),
                &v.ident,
                format!("{mem}[ch]"),
                "the state of the sample's channel",
            ));
            tv.clears
                .push(Assign::new(&format!("{mem}[clr_ch]"), zeros(&v.w)));
        }
        m.regs = regs;
    }
    // Coefficients actually used (a zero coefficient is an exact zero term: left out).
    let mut coef_ids = vec![String::new(); d.coefficients.len()];
    for (i, c) in d.coefficients.iter().enumerate() {
        if plan.coef_used[i] {
            let p = coef_param(&mut names, c)?;
            coef_ids[i] = p.name.clone();
            m.coefs.push(p);
        }
    }
    let mut dropped: Vec<String> = Vec::new();
    for sp in &plan.sums {
        let sv = sum_view(&mut names, d, sp, &vals, &coef_ids, &mut dropped)?;
        m.sums.push(sv.0);
        if let Some((reg, next)) = sv.1 {
            let t = vals.target(sp.target);
            debug_assert_eq!(reg, t.ident);
            if tdm && matches!(sp.target, Target::State(_)) {
                tv.writes
                    .push(Assign::new(&format!("{}_mem[ch]", t.ident), next));
            } else {
                m.resets.push(Assign::zero(&t.ident, &t.w));
                m.loads.push(Assign::new(&t.ident, next));
            }
        }
    }
    dropped.extend(vals.unread(&plan.reads));
    m.unused = (!dropped.is_empty()).then(|| format!("{{1'b0, {}}}", dropped.join(", ")));
    if tdm {
        m.tdm = Some(tv);
    }
    Ok(m)
}

/// A sum's heading: what it computes, and why.
fn sum_heading(d: &Design, sp: &SumPlan, kind: &str, target_name: &str) -> Vec<String> {
    let s = &d.sums[sp.index];
    let shift = sp.quant.dropped;
    let mut heading =
        vec![format!(
        "sum {}: {kind} {target_name} ({}) = quantize(s{}.{} accumulator), {} bits dropped, {}, {}",
        sp.index,
        sp.target_format,
        sp.acc_width,
        sp.acc_frac,
        shift,
        if shift > 0 { rounding_name(s.rounding) } else { "exact (no bits dropped)" },
        match s.overflow {
            Overflow::Wrap => "wrap (keep the low bits)",
            Overflow::Saturate => "saturate (clamp to the format's range)",
        }
    )];
    if !s.note.is_empty() {
        heading.push(format!("why: {}", one_line(&s.note)));
    }
    heading
}

/// The `W_ACC_<TAG>` parameter of a sum.
fn acc_param(names: &mut Names, sp: &SumPlan, tag: &str, rounding_note: bool) -> Result<Param> {
    let w_acc = names.take(format!("W_ACC_{}", tag.to_ascii_uppercase()))?;
    let half = matches!(sp.quant.step, QuantStep::Right { half: Some(_), .. });
    Ok(Param::int(
        &w_acc,
        sp.acc_width,
        format!(
            "accumulator: the exact sum's interval needs {} bits{}",
            sp.required_width,
            if rounding_note && half {
                " (rounding constant included)"
            } else {
                ""
            }
        ),
    ))
}

/// One sum of the parallel module: its view and, for a register target, the register
/// and its next value.
fn sum_view(
    names: &mut Names,
    d: &Design,
    sp: &SumPlan,
    vals: &Vals,
    coef_ids: &[String],
    dropped: &mut Vec<String>,
) -> Result<(SumView, Option<(String, String)>)> {
    let (tag, target_name, kind) = match sp.target {
        Target::Output(i) => (
            vals.outputs[i].ident.clone(),
            d.outputs[i].name.clone(),
            "output",
        ),
        Target::State(i) => (d.states[i].name.clone(), d.states[i].name.clone(), "state"),
        Target::Signal(i) => (
            d.signals[i].name.clone(),
            d.signals[i].name.clone(),
            "signal",
        ),
    };
    let mut heading = sum_heading(d, sp, kind, &target_name);
    let wp = acc_param(names, sp, &tag, true)?;
    let w_acc = wp.name.clone();
    let acc = names.take(format!("acc_{tag}"))?;
    let mut params = vec![wp];
    let mut wires = Vec::new();
    let mut addends = Vec::new();
    for t in &sp.terms {
        let v = vals.operand(t.operand);
        if t.zero {
            let c = &d.coefficients[t.coef.expect("a zero coefficient")];
            heading.push(format!(
                "term {}: {} * {} left out: the coefficient is exactly zero",
                t.index, c.name, v.ident
            ));
            continue;
        }
        addends.push(term_wires(
            names, d, sp, t, v, &tag, &w_acc, coef_ids, &mut wires, dropped,
        )?);
    }
    let sum_expr = if addends.is_empty() {
        zeros(&w_acc)
    } else {
        addends.join(" + ")
    };
    wires.push(Decl::wire(
        format!("signed {} ", range(&w_acc)),
        &acc,
        sum_expr,
        "exact sum: no term can overflow the accumulator",
    ));
    let target = vals.target(sp.target);
    let final_id = match sp.target {
        Target::Signal(_) => target.ident.clone(),
        _ => names.take(format!("{tag}_next"))?,
    };
    quantizer(
        names,
        QuantIn {
            sum: sp,
            tag: &tag,
            acc: &acc,
            w_acc: &w_acc,
            final_id: &final_id,
            w_t: &target.w,
        },
        &mut params,
        &mut wires,
        dropped,
    )?;
    let reg = match sp.target {
        Target::Signal(_) => None,
        _ => Some((target.ident.clone(), final_id)),
    };
    Ok((
        SumView {
            heading,
            params,
            wires,
        },
        reg,
    ))
}

/// The product (if any) and the aligned term wire of one term; returns the term's name.
#[allow(clippy::too_many_arguments)]
fn term_wires(
    names: &mut Names,
    d: &Design,
    sp: &SumPlan,
    t: &TermPlan,
    v: &Val,
    tag: &str,
    w_acc: &str,
    coef_ids: &[String],
    wires: &mut Vec<Decl>,
    dropped: &mut Vec<String>,
) -> Result<String> {
    let k = t.index;
    let (src, src_w, src_signed, what) = match (t.coef, t.product) {
        (Some(c), Some(pp)) => {
            let cf = d.coefficients[c].format;
            let p = names.take(format!("p_{tag}_{k}"))?;
            let mut none = Vec::new();
            let ke = extend(&coef_ids[c], cf.word, cf.signed, pp.width, &mut none);
            let oe = extend(
                &v.ident,
                v.format.word,
                v.format.signed,
                pp.width,
                &mut none,
            );
            wires.push(Decl::wire(
                format!("signed [{}:0] ", pp.width - 1),
                &p,
                format!("$signed({ke}) * $signed({oe})"),
                format!(
                    "{} ({cf}) * {} ({}): exact product, {} bits = {} + {}",
                    d.coefficients[c].name,
                    v.ident,
                    v.format,
                    pp.width,
                    pp.coef_bits,
                    pp.operand_bits
                ),
            ));
            (p, pp.width, true, format!("p_{tag}_{k}"))
        }
        _ => (
            v.ident.clone(),
            v.format.word,
            v.format.signed,
            format!("{} (weight one)", v.ident),
        ),
    };
    let a = names.take(format!("t_{tag}_{k}"))?;
    let body = extend(&src, src_w, src_signed, t.body_width, dropped);
    let expr = if t.align == 0 {
        body
    } else {
        format!("{{{body}, {{{}{{1'b0}}}}}}", t.align)
    };
    wires.push(Decl::wire(
        format!("signed {} ", range(w_acc)),
        &a,
        expr,
        format!(
            "{what}, frac {}, {}aligned to the accumulator LSB 2^-{}{}",
            t.frac,
            if src_signed {
                "sign-extended, "
            } else {
                "zero-extended, "
            },
            sp.acc_frac,
            if t.align > 0 {
                format!(" (<< {})", t.align)
            } else {
                String::new()
            }
        ),
    ));
    Ok(a)
}

/// What [`quantizer`] needs to know about one sum.
struct QuantIn<'a> {
    sum: &'a SumPlan,
    tag: &'a str,
    /// The exact sum, `w_acc` bits.
    acc: &'a str,
    w_acc: &'a str,
    /// The wire to declare with the quantized value.
    final_id: &'a str,
    /// Width parameter of the target.
    w_t: &'a str,
}

/// The shift step of a quantizer (FIXED_POINT.md "quantize"): returns the shifted value.
fn quant_shift(
    names: &mut Names,
    qi: &QuantIn<'_>,
    params: &mut Vec<Param>,
    wires: &mut Vec<Decl>,
) -> Result<String> {
    let up = qi.tag.to_ascii_uppercase();
    let tag = qi.tag;
    let sp = qi.sum;
    let acc = qi.acc.to_string();
    Ok(match sp.quant.step {
        QuantStep::Right { by, half } => {
            let sh = names.take(format!("S_{up}"))?;
            params.push(Param::int(
                &sh,
                by,
                format!(
                    "fraction bits dropped: {} - {}",
                    sp.acc_frac, sp.target_format.frac
                ),
            ));
            let q = names.take(format!("q_{tag}"))?;
            let src = match half {
                Some(h) => {
                    let half = names.take(format!("HALF_{up}"))?;
                    params.push(Param::new(
                        format!("signed {}", range(qi.w_acc)),
                        &half,
                        lit(sp.acc_width, h, true),
                        format!("half an output LSB: 2^{}", sp.quant.dropped - 1),
                    ));
                    let rnd = names.take(format!("rnd_{tag}"))?;
                    wires.push(Decl::wire(
                        format!("signed {} ", range(qi.w_acc)),
                        &rnd,
                        format!("{acc} + {half}"),
                        "round half up; the accumulator width includes this constant",
                    ));
                    rnd
                }
                None => acc,
            };
            wires.push(Decl::wire(
                format!("signed {} ", range(qi.w_acc)),
                &q,
                format!("{src} >>> {sh}"),
                "arithmetic shift: toward minus infinity",
            ));
            q
        }
        QuantStep::Left { by, exact } => {
            let q = names.take(format!("q_{tag}"))?;
            wires.push(Decl::wire(
                format!("signed [{}:0] ", sp.quant.width - 1),
                &q,
                format!("{{{acc}, {{{by}{{1'b0}}}}}}"),
                format!(
                    "exact left shift by {exact}: the target is finer than the accumulator{}",
                    sp.quant.step.cap_note()
                ),
            ));
            q
        }
        QuantStep::Exact => acc,
    })
}

/// The quantization of an exact accumulator to its target's format: the shift with
/// rounding, then saturation or wrap (FIXED_POINT.md "quantize"), as named wires.
fn quantizer(
    names: &mut Names,
    qi: QuantIn<'_>,
    params: &mut Vec<Param>,
    wires: &mut Vec<Decl>,
    dropped: &mut Vec<String>,
) -> Result<()> {
    let q = quant_shift(names, &qi, params, wires)?;
    let (tf, qw) = (qi.sum.target_format, qi.sum.quant.width);
    let up = qi.tag.to_ascii_uppercase();
    let w = tf.word;
    let expr = match qi.sum.quant.overflow {
        OverflowPlan::Wrap => extend(&q, qw, true, w, dropped),
        OverflowPlan::Saturate {
            max,
            min,
            check_max,
            check_min,
            ..
        } => {
            let mut e = String::new();
            for (check, lim, big, cmp) in
                [(check_max, max, "MAX", '>'), (check_min, min, "MIN", '<')]
            {
                if !check {
                    continue;
                }
                let ql = names.take(format!("Q{big}_{up}"))?;
                let tl = names.take(format!("{big}_{up}"))?;
                let what = if big == "MAX" { "largest" } else { "smallest" };
                params.push(Param::new(
                    format!("signed [{}:0]", qw - 1),
                    &ql,
                    lit(qw, lim, true),
                    format!("{what} {tf} code, at the quantized width"),
                ));
                params.push(Param::new(
                    format!("{}{}", sgn(tf), range(qi.w_t)),
                    &tl,
                    lit(w, lim, tf.signed),
                    format!("{what} {tf} code"),
                ));
                e.push_str(&format!("({q} {cmp} {ql}) ? {tl} : "));
            }
            e.push_str(&extend(&q, qw, true, w, &mut Vec::new()));
            e
        }
    };
    wires.push(Decl::wire(
        vty(tf, qi.w_t),
        qi.final_id,
        expr,
        match qi.sum.quant.overflow {
            OverflowPlan::Wrap => format!("{tf}: low {w} bits (the design proves the value fits)"),
            OverflowPlan::Saturate { .. } => format!("{tf}: clamped to its range"),
        },
    ));
    Ok(())
}

/// A note on one line (comments must not break).
fn one_line(s: &str) -> String {
    s.split_whitespace().collect::<Vec<_>>().join(" ")
}

fn tb_view(d: &Design, header: &Header) -> TbView {
    let mut ports = Vec::new();
    let mut inputs = Vec::new();
    for p in &d.inputs {
        let id = format!("in_{}", p.name);
        let msb = p.format.word - 1;
        ports.push(TbPort {
            kind: "reg ",
            ty: format!("{}[{msb}:0] ", sgn(p.format)),
            id: id.clone(),
        });
        inputs.push(TbInput {
            id,
            var: format!("v_{}", p.name),
            msb,
            zero: lit(p.format.word, 0, p.format.signed),
        });
    }
    let mut out_bits = 0;
    let mut outs = Vec::new();
    let mut out_ports = Vec::new();
    for p in &d.outputs {
        let id = format!("out_{}", p.name);
        ports.push(TbPort {
            kind: "wire",
            ty: format!("{}[{}:0] ", sgn(p.format), p.format.word - 1),
            id: id.clone(),
        });
        out_bits += p.format.word;
        out_ports.push(TbPort {
            kind: "reg ",
            ty: format!("{}[{}:0] ", sgn(p.format), p.format.word - 1),
            id: id.clone(),
        });
        outs.push(id);
    }
    let n = d.inputs.len();
    let row_format = vec!["%d"; n].join(",") + "\\n";
    let row_args = d
        .inputs
        .iter()
        .map(|p| format!("v_{}", p.name))
        .collect::<Vec<_>>()
        .join(", ");
    let out_header = d
        .outputs
        .iter()
        .map(|p| p.name.clone())
        .collect::<Vec<_>>()
        .join(",")
        + "\\n";
    let out_format = vec!["%0d"; d.outputs.len()].join(",") + "\\n";
    let expects: Vec<String> = outs.iter().map(|o| format!("e_{o}")).collect();
    TbView {
        header: header.lines(),
        name: d.name.clone(),
        latency: d.latency,
        latency_msb: d.latency,
        folded: d.schedule.is_some(),
        ports,
        inputs,
        row_format,
        row_args,
        n_inputs: n,
        out_header,
        out_format,
        out_args: outs.join(", "),
        out_msb: out_bits.saturating_sub(1),
        out_concat: format!("{{{}}}", outs.join(", ")),
        expect_args: expects.join(", "),
        expect_concat: format!("{{{}}}", expects.join(", ")),
        out_format_sp: vec!["%0d"; d.outputs.len()].join(" "),
        expect_format: vec!["%d"; d.outputs.len()].join(",") + "\\n",
        outs: out_ports,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn literals_are_exact_and_never_too_long() {
        assert_eq!(lit(16, 7693, true), "16'sd7693");
        assert_eq!(lit(16, -7693, true), "16'she1f3");
        assert_eq!(lit(35, -(1 << 18), true), "35'sh7fffc0000");
        assert_eq!(lit(16, 32767, true), "16'sd32767");
        assert_eq!(lit(16, 65535, false), "16'd65535");
        assert_eq!(lit(1, 0, true), "1'sh0");
        assert_eq!(lit(1, -1, true), "1'sh1");
        assert_eq!(lit(130, -1, true), format!("130'sh3{}", "f".repeat(32)));
    }
}
