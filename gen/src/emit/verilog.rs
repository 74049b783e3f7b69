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

use super::{Emitted, Header};
use crate::error::{Error, Result};
use askama::Template;
use qforge_model::{Design, Format, Operand, Overflow, Rounding, Target};
use std::collections::HashSet;
use std::path::PathBuf;

mod folded;

/// A `localparam` line: declaration and the comment that says why.
#[derive(Debug, Clone)]
struct Param {
    decl: String,
    comment: String,
}

/// One declared wire or register with its comment.
#[derive(Debug, Clone)]
struct Line {
    code: String,
    comment: String,
}

/// One sum of the IR, rendered.
#[derive(Debug, Clone)]
struct SumView {
    /// Heading comment lines.
    heading: Vec<String>,
    /// Its localparams (accumulator width, shift, rounding constant, limits).
    params: Vec<Param>,
    /// Its wires, in data-flow order.
    wires: Vec<Line>,
}

/// A port line of the module.
#[derive(Debug, Clone)]
struct PortView {
    decl: String,
    comment: String,
}

#[derive(Template)]
#[template(path = "verilog/module.v", escape = "none")]
struct ModuleView {
    header: Vec<String>,
    name: String,
    ports: Vec<PortView>,
    widths: Vec<Param>,
    coefs: Vec<Param>,
    regs: Vec<Line>,
    sums: Vec<SumView>,
    resets: Vec<String>,
    loads: Vec<String>,
    unused: Option<String>,
}

/// An input or output of the test bench.
#[derive(Debug, Clone)]
struct TbPort {
    /// `reg`/`wire` declaration.
    decl: String,
    /// Port connection, `.in_u(in_u)`.
    conn: String,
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
    /// `reg signed [63:0] v_<name>;` lines.
    reads: Vec<String>,
    /// `in_x = v_x[15:0];` lines.
    applies: Vec<String>,
    /// `in_x = ~v_x[15:0];` lines (garbage while `en` is low).
    garbles: Vec<String>,
    /// `in_x = 16'sd0;` lines.
    zeros: Vec<String>,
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
    /// Width of the concatenated outputs (hold check).
    out_bits: u32,
    /// `{out_a, out_b}`.
    out_concat: String,
}

/// A value the datapath reads: an input port, a state register or a signal wire.
#[derive(Debug, Clone)]
struct Val {
    ident: String,
    format: Format,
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

/// Width of a format as a signed two's-complement value (one more bit when unsigned).
fn signed_bits(f: Format) -> u32 {
    f.word + u32::from(!f.signed)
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
    let tb = tb_view(design, header);
    let render = |r: std::result::Result<String, askama::Error>| {
        r.map_err(|e| Error::Internal(format!("verilog template: {e}")))
    };
    let mut m = match &design.schedule {
        Some(s) => folded::module(design, s, header)?,
        None => render(module_view(design, header)?.render())?,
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

fn module_view(d: &Design, header: &Header) -> Result<ModuleView> {
    let mut names = Names(HashSet::new());
    for fixed in ["clk", "rst", "en", "valid", "unused"] {
        names.take(fixed.to_string())?;
    }
    let name = names.take(d.name.clone())?;
    let up = |s: &str| s.to_ascii_uppercase();

    let mut ports = vec![
        PortView {
            decl: "input  wire clk".into(),
            comment: "rising-edge clock".into(),
        },
        PortView {
            decl: "input  wire rst".into(),
            comment: "synchronous, active high: state and outputs to zero, valid low".into(),
        },
        PortView {
            decl: "input  wire en".into(),
            comment: "a rising edge with en high takes one input sample".into(),
        },
    ];
    let mut widths = Vec::new();
    let mut vals_in = Vec::new();
    for p in &d.inputs {
        let id = names.take(format!("in_{}", p.name))?;
        let w = names.take(format!("W_{}", up(&id)))?;
        widths.push(Param {
            decl: format!("localparam integer {w} = {};", p.format.word),
            comment: format!("input {} is {}", p.name, p.format),
        });
        ports.push(PortView {
            decl: format!("input  wire {}{} {id}", sgn(p.format), range(&w)),
            comment: format!("{} raw code", p.format),
        });
        vals_in.push(Val {
            ident: id,
            format: p.format,
        });
    }
    let mut out_ids = Vec::new();
    for p in &d.outputs {
        let id = names.take(format!("out_{}", p.name))?;
        let w = names.take(format!("W_{}", up(&id)))?;
        widths.push(Param {
            decl: format!("localparam integer {w} = {};", p.format.word),
            comment: format!("output {} is {}", p.name, p.format),
        });
        ports.push(PortView {
            decl: format!("output reg  {}{} {id}", sgn(p.format), range(&w)),
            comment: format!("{} raw code, held until the next valid", p.format),
        });
        out_ids.push((id, w));
    }
    ports.push(PortView {
        decl: "output reg  valid".into(),
        comment: format!(
            "high for one clock, {} clock(s) after the accepting edge",
            d.latency
        ),
    });

    let mut regs = Vec::new();
    let mut resets = Vec::new();
    let mut loads = Vec::new();
    let mut vals_state = Vec::new();
    for r in &d.states {
        let id = names.take(r.name.clone())?;
        let w = names.take(format!("W_{}", up(&id)))?;
        widths.push(Param {
            decl: format!("localparam integer {w} = {};", r.format.word),
            comment: format!("state {} is {}: {}", r.name, r.format, one_line(&r.note)),
        });
        regs.push(Line {
            code: format!("reg  {}{} {id};", sgn(r.format), range(&w)),
            comment: format!("state {}", r.format),
        });
        vals_state.push(Val {
            ident: id,
            format: r.format,
        });
    }
    let mut vals_sig = Vec::new();
    for r in &d.signals {
        let id = names.take(r.name.clone())?;
        let w = names.take(format!("W_{}", up(&id)))?;
        widths.push(Param {
            decl: format!("localparam integer {w} = {};", r.format.word),
            comment: format!("signal {} is {}: {}", r.name, r.format, one_line(&r.note)),
        });
        vals_sig.push(Val {
            ident: id,
            format: r.format,
        });
    }

    // Coefficients actually used (a zero coefficient is an exact zero term: left out).
    let mut coef_used = vec![false; d.coefficients.len()];
    for s in &d.sums {
        for t in &s.terms {
            if let Some(c) = t.coef {
                if d.coefficients[c].raw != 0 {
                    coef_used[c] = true;
                }
            }
        }
    }
    let mut coef_ids = vec![String::new(); d.coefficients.len()];
    let mut coefs = Vec::new();
    for (i, c) in d.coefficients.iter().enumerate() {
        if !coef_used[i] {
            continue;
        }
        let id = names.take(up(&c.name))?;
        coefs.push(Param {
            decl: format!(
                "localparam {}[{}:0] {id} = {};",
                sgn(c.format),
                c.format.word - 1,
                lit(c.format.word, c.raw as i128, c.format.signed)
            ),
            comment: format!(
                "{} = {:e} (target {:e})",
                c.format,
                c.quantized_value(),
                c.value
            ),
        });
        coef_ids[i] = id;
    }

    let val = |op: Operand| -> &Val {
        match op {
            Operand::Input(i) => &vals_in[i],
            Operand::State(i) => &vals_state[i],
            Operand::Signal(i) => &vals_sig[i],
        }
    };
    let mut read_in = vec![false; d.inputs.len()];
    let mut read_state = vec![false; d.states.len()];
    let mut read_sig = vec![false; d.signals.len()];
    let mut dropped: Vec<String> = Vec::new();
    let mut sums = Vec::new();
    for (si, s) in d.sums.iter().enumerate() {
        let tf = d.target_format(s.target).expect("validated");
        let (tag, target_name, kind) = match s.target {
            Target::Output(i) => (out_ids[i].0.clone(), d.outputs[i].name.clone(), "output"),
            Target::State(i) => (d.states[i].name.clone(), d.states[i].name.clone(), "state"),
            Target::Signal(i) => (
                d.signals[i].name.clone(),
                d.signals[i].name.clone(),
                "signal",
            ),
        };
        let aw = s.acc_width;
        let w_acc = names.take(format!("W_ACC_{}", up(&tag)))?;
        let acc = names.take(format!("acc_{tag}"))?;
        let shift = s.acc_frac - tf.frac;
        let mut heading = vec![format!(
            "sum {si}: {kind} {target_name} ({tf}) = quantize(s{aw}.{} accumulator), {} bits dropped, {}, {}",
            s.acc_frac,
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
        let mut params = vec![Param {
            decl: format!("localparam integer {w_acc} = {aw};"),
            comment: format!(
                "accumulator: the exact sum's interval needs {} bits{}",
                d.required_acc_width(s).unwrap_or(aw),
                if s.rounding == Rounding::Nearest && shift > 0 {
                    " (rounding constant included)"
                } else {
                    ""
                }
            ),
        }];
        let mut wires = Vec::new();
        let mut addends = Vec::new();
        for (k, t) in s.terms.iter().enumerate() {
            let v = val(t.operand);
            let term_frac = d.term_frac(t).expect("validated");
            let lshift = (s.acc_frac - term_frac) as u32;
            let (src, src_w, src_signed, what) = match t.coef {
                Some(c) if d.coefficients[c].raw == 0 => {
                    heading.push(format!(
                        "term {k}: {} * {} left out: the coefficient is exactly zero",
                        d.coefficients[c].name, v.ident
                    ));
                    continue;
                }
                Some(c) => {
                    let cf = d.coefficients[c].format;
                    let cw = signed_bits(cf);
                    let ow = signed_bits(v.format);
                    let pw = cw + ow;
                    let p = names.take(format!("p_{tag}_{k}"))?;
                    let kid = &coef_ids[c];
                    let mut none = Vec::new();
                    let ke = extend(kid, cf.word, cf.signed, pw, &mut none);
                    let oe = extend(&v.ident, v.format.word, v.format.signed, pw, &mut none);
                    wires.push(Line {
                        code: format!(
                            "wire signed [{}:0] {p} = $signed({ke}) * $signed({oe});",
                            pw - 1
                        ),
                        comment: format!(
                            "{} ({cf}) * {} ({}): exact product, {pw} bits = {cw} + {ow}",
                            d.coefficients[c].name, v.ident, v.format
                        ),
                    });
                    (p, pw, true, format!("p_{tag}_{k}"))
                }
                None => (
                    v.ident.clone(),
                    v.format.word,
                    v.format.signed,
                    format!("{} (weight one)", v.ident),
                ),
            };
            match t.operand {
                Operand::Input(i) => read_in[i] = true,
                Operand::State(i) => read_state[i] = true,
                Operand::Signal(i) => read_sig[i] = true,
            }
            let a = names.take(format!("t_{tag}_{k}"))?;
            let body_w = aw - lshift;
            let body = extend(&src, src_w, src_signed, body_w, &mut dropped);
            let expr = if lshift == 0 {
                body
            } else {
                format!("{{{body}, {{{lshift}{{1'b0}}}}}}")
            };
            wires.push(Line {
                code: format!("wire signed {} {a} = {expr};", range(&w_acc)),
                comment: format!(
                    "{what}, frac {term_frac}, {}aligned to the accumulator LSB 2^-{}{}",
                    if src_signed {
                        "sign-extended, "
                    } else {
                        "zero-extended, "
                    },
                    s.acc_frac,
                    if lshift > 0 {
                        format!(" (<< {lshift})")
                    } else {
                        String::new()
                    }
                ),
            });
            addends.push(a);
        }
        let sum_expr = if addends.is_empty() {
            format!("{{{w_acc}{{1'b0}}}}")
        } else {
            addends.join(" + ")
        };
        wires.push(Line {
            code: format!("wire signed {} {acc} = {sum_expr};", range(&w_acc)),
            comment: "exact sum: no term can overflow the accumulator".into(),
        });

        let (final_id, w_t) = match s.target {
            Target::Signal(i) => (
                vals_sig[i].ident.clone(),
                format!("W_{}", up(&vals_sig[i].ident)),
            ),
            Target::State(i) => (
                names.take(format!("{tag}_next"))?,
                format!("W_{}", up(&vals_state[i].ident)),
            ),
            Target::Output(i) => (names.take(format!("{tag}_next"))?, out_ids[i].1.clone()),
        };
        quantizer(
            &mut names,
            QuantIn {
                sum: s,
                tf,
                tag: &tag,
                acc: &acc,
                w_acc: &w_acc,
                final_id: &final_id,
                w_t: &w_t,
            },
            &mut params,
            &mut wires,
            &mut dropped,
        )?;
        match s.target {
            Target::Output(i) => {
                let (id, w) = &out_ids[i];
                resets.push(format!("{id} <= {{{w}{{1'b0}}}};"));
                loads.push(format!("{id} <= {final_id};"));
            }
            Target::State(i) => {
                let id = &vals_state[i].ident;
                let w = format!("W_{}", up(id));
                resets.push(format!("{id} <= {{{w}{{1'b0}}}};"));
                loads.push(format!("{id} <= {final_id};"));
            }
            Target::Signal(_) => {}
        }
        sums.push(SumView {
            heading,
            params,
            wires,
        });
    }
    for (i, r) in read_in.iter().enumerate() {
        if !r {
            dropped.push(vals_in[i].ident.clone());
        }
    }
    for (i, r) in read_state.iter().enumerate() {
        if !r {
            dropped.push(vals_state[i].ident.clone());
        }
    }
    for (i, r) in read_sig.iter().enumerate() {
        if !r {
            dropped.push(vals_sig[i].ident.clone());
        }
    }
    let unused = (!dropped.is_empty()).then(|| format!("{{1'b0, {}}}", dropped.join(", ")));
    Ok(ModuleView {
        header: header.lines(),
        name,
        ports,
        widths,
        coefs,
        regs,
        sums,
        resets,
        loads,
        unused,
    })
}

/// What [`quantizer`] needs to know about one sum.
struct QuantIn<'a> {
    sum: &'a qforge_model::Sum,
    tf: Format,
    tag: &'a str,
    /// The exact sum, `w_acc` bits.
    acc: &'a str,
    w_acc: &'a str,
    /// The wire to declare with the quantized value.
    final_id: &'a str,
    /// Width parameter of the target.
    w_t: &'a str,
}

/// The quantization of an exact accumulator to its target's format: the shift with
/// rounding, then saturation or wrap (FIXED_POINT.md "quantize"), as named wires.
fn quantizer(
    names: &mut Names,
    qi: QuantIn<'_>,
    params: &mut Vec<Param>,
    wires: &mut Vec<Line>,
    dropped: &mut Vec<String>,
) -> Result<()> {
    let tf = qi.tf;
    let acc = qi.acc.to_string();
    let w_acc = qi.w_acc;
    let final_id = qi.final_id;
    let w_t = qi.w_t;
    let up = |s: &str| s.to_ascii_uppercase();
    let tag = qi.tag;
    let shift = qi.sum.acc_frac - tf.frac;
    let aw = qi.sum.acc_width;
    // Quantization: shift (with rounding), then overflow handling.
    let (q, qw) = if shift > 0 {
        let sh = names.take(format!("S_{}", up(qi.tag)))?;
        params.push(Param {
            decl: format!("localparam integer {sh} = {shift};"),
            comment: format!("fraction bits dropped: {} - {}", qi.sum.acc_frac, tf.frac),
        });
        let q = names.take(format!("q_{tag}"))?;
        let src = if qi.sum.rounding == Rounding::Nearest {
            let half = names.take(format!("HALF_{}", up(qi.tag)))?;
            params.push(Param {
                decl: format!(
                    "localparam signed {} {half} = {};",
                    range(w_acc),
                    lit(aw, 1i128 << (shift - 1), true)
                ),
                comment: format!("half an output LSB: 2^{}", shift - 1),
            });
            let rnd = names.take(format!("rnd_{tag}"))?;
            wires.push(Line {
                code: format!("wire signed {} {rnd} = {acc} + {half};", range(w_acc)),
                comment: "round half up; the accumulator width includes this constant".into(),
            });
            rnd
        } else {
            acc.clone()
        };
        wires.push(Line {
            code: format!("wire signed {} {q} = {src} >>> {sh};", range(w_acc)),
            comment: "arithmetic shift: toward minus infinity".into(),
        });
        (q, aw)
    } else if shift < 0 {
        let l = (-shift) as u32;
        let q = names.take(format!("q_{tag}"))?;
        wires.push(Line {
            code: format!(
                "wire signed [{}:0] {q} = {{{acc}, {{{l}{{1'b0}}}}}};",
                aw + l - 1
            ),
            comment: format!("exact left shift by {l}: the target is finer than the accumulator"),
        });
        (q, aw + l)
    } else {
        (acc.clone(), aw)
    };
    let w = tf.word;
    let expr = match qi.sum.overflow {
        Overflow::Wrap => extend(&q, qw, true, w, dropped),
        Overflow::Saturate => {
            let fit = extend(&q, qw, true, w, &mut Vec::new());
            let need_hi = if tf.signed { qw > w } else { qw > w + 1 };
            let need_lo = if tf.signed { qw > w } else { true };
            let mut e = String::new();
            if need_hi {
                let qmax = names.take(format!("QMAX_{}", up(qi.tag)))?;
                let max = names.take(format!("MAX_{}", up(qi.tag)))?;
                params.push(Param {
                    decl: format!(
                        "localparam signed [{}:0] {qmax} = {};",
                        qw - 1,
                        lit(qw, tf.max_raw(), true)
                    ),
                    comment: format!("largest {tf} code, at the quantized width"),
                });
                params.push(Param {
                    decl: format!(
                        "localparam {}{} {max} = {};",
                        sgn(tf),
                        range(w_t),
                        lit(w, tf.max_raw(), tf.signed)
                    ),
                    comment: format!("largest {tf} code"),
                });
                e.push_str(&format!("({q} > {qmax}) ? {max} : "));
            }
            if need_lo {
                let qmin = names.take(format!("QMIN_{}", up(qi.tag)))?;
                let min = names.take(format!("MIN_{}", up(qi.tag)))?;
                params.push(Param {
                    decl: format!(
                        "localparam signed [{}:0] {qmin} = {};",
                        qw - 1,
                        lit(qw, tf.min_raw(), true)
                    ),
                    comment: format!("smallest {tf} code, at the quantized width"),
                });
                params.push(Param {
                    decl: format!(
                        "localparam {}{} {min} = {};",
                        sgn(tf),
                        range(w_t),
                        lit(w, tf.min_raw(), tf.signed)
                    ),
                    comment: format!("smallest {tf} code"),
                });
                e.push_str(&format!("({q} < {qmin}) ? {min} : "));
            }
            e.push_str(&fit);
            e
        }
    };
    wires.push(Line {
        code: format!("wire {}{} {final_id} = {expr};", sgn(tf), range(w_t)),
        comment: match qi.sum.overflow {
            Overflow::Wrap => format!("{tf}: low {w} bits (the design proves the value fits)"),
            Overflow::Saturate => format!("{tf}: clamped to its range"),
        },
    });
    Ok(())
}

/// A note on one line (comments must not break).
fn one_line(s: &str) -> String {
    s.split_whitespace().collect::<Vec<_>>().join(" ")
}

fn tb_view(d: &Design, header: &Header) -> TbView {
    let mut ports = Vec::new();
    let mut reads = Vec::new();
    let mut applies = Vec::new();
    let mut garbles = Vec::new();
    let mut zeros = Vec::new();
    for p in &d.inputs {
        let id = format!("in_{}", p.name);
        let w = p.format.word;
        ports.push(TbPort {
            decl: format!("reg  {}[{}:0] {id};", sgn(p.format), w - 1),
            conn: format!(".{id}({id})"),
        });
        reads.push(format!("reg signed [63:0] v_{};", p.name));
        applies.push(format!("{id} = v_{}[{}:0];", p.name, w - 1));
        garbles.push(format!("{id} = ~v_{}[{}:0];", p.name, w - 1));
        zeros.push(format!("{id} = {};", lit(w, 0, p.format.signed)));
    }
    let mut out_bits = 0;
    let mut outs = Vec::new();
    for p in &d.outputs {
        let id = format!("out_{}", p.name);
        ports.push(TbPort {
            decl: format!("wire {}[{}:0] {id};", sgn(p.format), p.format.word - 1),
            conn: format!(".{id}({id})"),
        });
        out_bits += p.format.word;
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
    TbView {
        header: header.lines(),
        name: d.name.clone(),
        latency: d.latency,
        latency_msb: d.latency,
        folded: d.schedule.is_some(),
        ports,
        reads,
        applies,
        garbles,
        zeros,
        row_format,
        row_args,
        n_inputs: n,
        out_header,
        out_format,
        out_args: outs.join(", "),
        out_bits,
        out_concat: format!("{{{}}}", outs.join(", ")),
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
