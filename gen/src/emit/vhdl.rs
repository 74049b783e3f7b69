//! The VHDL-2008 backend: `hdl/<name>.vhd` (the entity, `ieee.numeric_std` only) and
//! `hdl/tb_<name>.vhd` (a GHDL/`std.textio` test bench that replays CSV vectors).
//!
//! The datapath is one concurrent statement per product, accumulator, shift and overflow
//! step, in IR order, plus one clocked process for the state and output registers (latency
//! 1, one sample per clock). Every value inside a sum is `signed`: an unsigned operand is
//! zero-extended by one bit (`signed('0' & x)`). Arithmetic follows FIXED_POINT.md:
//!
//! * a term is `resize(product, W_ACC)` shifted LEFT to the accumulator LSB; the IR proves
//!   every term and the exact sum (rounding constant included) fit `W_ACC` bits, so
//!   `numeric_std`'s sign-keeping `resize` and the modular `+` are exact;
//! * quantization is `shift_right` (arithmetic on `signed`) after adding `2^(s-1)` for
//!   `nearest`, or an exact `shift_left` when `s <= 0`, into a word `W_Q` wide enough for
//!   the exact quantized value (or, for a huge left shift, wide enough to decide overflow);
//! * `wrap` keeps the low bits by slicing (never `resize`, which keeps the sign bit),
//!   `saturate` compares with the format's limits.
//!
//! Constants wider than a VHDL `integer` are written as sized hex bit-string literals
//! (`signed'(40X"FFFFFFFFFF")`) computed here.

use super::{Emitted, Header};
use crate::error::{Error, Result};
use askama::Template;
use qforge_model::{Design, Format, Operand, Overflow, Rounding, Target};
use std::collections::HashMap;
use std::path::PathBuf;

/// A port of the entity.
struct PortView {
    /// `in_u`, `out_x_hat`.
    name: String,
    /// `signed` or `unsigned`.
    vtype: &'static str,
    /// Width constant, e.g. `W_IN_U`.
    wconst: String,
    /// Width in bits.
    width: u32,
    /// Index of the MSB (`width - 1`).
    hi: u32,
    /// Comment (format).
    comment: String,
}

/// A width, shift or value constant of the architecture.
struct ConstView {
    /// Declaration, e.g. `W_X0 : natural := 18`.
    decl: String,
    /// Why.
    comment: String,
}

/// A signal of the architecture.
struct SignalView {
    /// Identifier.
    name: String,
    /// Type, e.g. `signed(W_X0 - 1 downto 0)`.
    vtype: String,
    /// Why this width.
    comment: String,
}

/// One concurrent assignment.
struct AssignView {
    /// Left-hand side.
    lhs: String,
    /// Right-hand side (already one expression; continuation lines indented).
    rhs: String,
    /// Comment lines above the statement.
    pre: Vec<String>,
    /// Trailing comment (after the `;`), with its `  -- ` or empty.
    post: String,
}

/// One sum of the IR: its comment and its statements.
struct SumView {
    /// Heading comment lines.
    comments: Vec<String>,
    /// Statements in order (products, accumulator, shift, overflow).
    assigns: Vec<AssignView>,
}

/// A clocked register: `reg <= next` at an accepting edge, zero at reset.
struct RegView {
    /// Register (state signal or output port).
    name: String,
    /// Its next value.
    next: String,
}

/// The entity template.
#[derive(Template)]
#[template(path = "vhdl/entity.vhd", escape = "none")]
struct EntityView {
    header: Vec<String>,
    name: String,
    inputs: Vec<PortView>,
    outputs: Vec<PortView>,
    consts: Vec<ConstView>,
    signals: Vec<SignalView>,
    sums: Vec<SumView>,
    regs: Vec<RegView>,
    latency: u32,
}

/// An input column of the test bench.
struct TbInView {
    /// Port name.
    name: String,
    /// Port type, e.g. `signed(15 downto 0)`.
    vtype: String,
    /// Not the first column: a comma precedes it.
    comma: bool,
    /// Wider than a VHDL integer: read digit by digit.
    wide: bool,
    /// Wide only: the variable read into.
    var: String,
    /// Wide only: its declaration type.
    var_type: String,
    /// The assignment of the port from the value read (`iv` or `var`).
    assign: String,
}

/// An output column of the test bench.
struct TbOutView {
    /// Port name.
    name: String,
    /// Port type.
    vtype: String,
    /// Not the first column.
    comma: bool,
    /// The statement writing the value to line `lo`.
    write: String,
}

/// The test bench template.
#[derive(Template)]
#[template(path = "vhdl/tb.vhd", escape = "none")]
struct TbView {
    header: Vec<String>,
    name: String,
    inputs: Vec<TbInView>,
    outputs: Vec<TbOutView>,
    in_header: String,
    out_header: String,
    any_wide: bool,
}

/// The VHDL files of a design: `hdl/<name>.vhd` and `hdl/tb_<name>.vhd`.
pub fn emit(design: &Design, header: &Header) -> Result<Vec<Emitted>> {
    design
        .validate()
        .map_err(|e| Error::Usage(format!("vhdl: design `{}` is invalid: {e}", design.name)))?;
    let entity = entity_view(design, header)?;
    let tb = tb_view(design, header);
    let render = |r: std::result::Result<String, askama::Error>| {
        r.map(|mut s| {
            if !s.ends_with('\n') {
                s.push('\n');
            }
            s
        })
        .map_err(|e| Error::Usage(format!("vhdl template: {e}")))
    };
    Ok(vec![
        Emitted {
            path: PathBuf::from(format!("hdl/{}.vhd", design.name)),
            contents: render(entity.render())?,
        },
        Emitted {
            path: PathBuf::from(format!("hdl/tb_{}.vhd", design.name)),
            contents: render(tb.render())?,
        },
    ])
}

/// `signed` or `unsigned`.
fn vtype(f: Format) -> &'static str {
    if f.signed {
        "signed"
    } else {
        "unsigned"
    }
}

/// A `signed` constant of `width` bits holding `v`: `to_signed` when `v` is a VHDL integer
/// (32 bits, symmetric range to be portable), else a sized hex bit-string literal of the
/// two's complement pattern.
pub fn signed_literal(v: i128, width: u32) -> String {
    let lim = (1i128 << 31) - 1;
    if (-lim..=lim).contains(&v) {
        return format!("to_signed({v}, {width})");
    }
    let bit = |i: u32| -> u32 {
        if i < 127 {
            ((v >> i) & 1) as u32
        } else {
            u32::from(v < 0)
        }
    };
    let digits = width.div_ceil(4);
    let mut hex = String::with_capacity(digits as usize);
    for d in (0..digits).rev() {
        let mut n = 0;
        for b in 0..4 {
            let i = d * 4 + b;
            if i < width {
                n |= bit(i) << b;
            }
        }
        hex.push(
            char::from_digit(n, 16)
                .expect("a hex digit")
                .to_ascii_uppercase(),
        );
    }
    format!("signed'({width}X\"{hex}\")")
}

/// An operand as a `signed` expression, with its width.
struct Val {
    expr: String,
    width: u32,
    fmt: Format,
    label: String,
}

/// Base names of a target: (identifier stem for acc_/q_/p_, constant stem, next-value
/// signal, register or `None` for a signal).
fn target_names(d: &Design, t: Target) -> (String, String, String) {
    match t {
        Target::Output(i) => {
            let n = format!("out_{}", d.outputs[i].name);
            (n.clone(), n.to_ascii_uppercase(), format!("{n}_next"))
        }
        Target::State(i) => {
            let n = d.states[i].name.clone();
            (n.clone(), n.to_ascii_uppercase(), format!("{n}_next"))
        }
        Target::Signal(i) => {
            let n = d.signals[i].name.clone();
            (n.clone(), n.to_ascii_uppercase(), n)
        }
    }
}

fn entity_view(d: &Design, header: &Header) -> Result<EntityView> {
    let mut consts = Vec::new();
    let mut signals = Vec::new();
    let mut names: HashMap<String, String> = HashMap::new();
    let mut claim = |id: &str, what: &str| -> Result<()> {
        let key = id.to_ascii_lowercase();
        if let Some(prev) = names.insert(key, what.to_string()) {
            return Err(Error::Usage(format!(
                "vhdl: identifier `{id}` ({what}) collides with {prev} (VHDL is case-insensitive)"
            )));
        }
        Ok(())
    };
    for fixed in ["clk", "rst", "en", "valid", d.name.as_str()] {
        claim(fixed, "a port or the entity")?;
    }

    let port = |prefix: &str, p: &qforge_model::Port| PortView {
        name: format!("{prefix}_{}", p.name),
        vtype: vtype(p.format),
        wconst: format!(
            "W_{}_{}",
            prefix.to_ascii_uppercase(),
            p.name.to_ascii_uppercase()
        ),
        width: p.format.word,
        hi: p.format.word - 1,
        comment: format!("{} `{}`, {} (raw code)", prefix, p.name, p.format),
    };
    let inputs: Vec<PortView> = d.inputs.iter().map(|p| port("in", p)).collect();
    let outputs: Vec<PortView> = d.outputs.iter().map(|p| port("out", p)).collect();
    for p in inputs.iter().chain(&outputs) {
        claim(&p.name, "a port")?;
        claim(&p.wconst, "a width constant")?;
        consts.push(ConstView {
            decl: format!("{} : natural := {}", p.wconst, p.width),
            comment: format!("port {}: {}", p.name, p.comment),
        });
    }

    // State registers and signals.
    let mut regs = Vec::new();
    for r in &d.states {
        let w = format!("W_{}", r.name.to_ascii_uppercase());
        claim(&w, "a width constant")?;
        claim(&r.name, "a state register")?;
        claim(&format!("{}_next", r.name), "a next-state value")?;
        consts.push(ConstView {
            decl: format!("{w} : natural := {}", r.format.word),
            comment: format!("state {} {}: {}", r.name, r.format, r.note),
        });
        signals.push(SignalView {
            name: r.name.clone(),
            vtype: format!("{}({w} - 1 downto 0)", vtype(r.format)),
            comment: format!("state register, {}", r.format),
        });
        signals.push(SignalView {
            name: format!("{}_next", r.name),
            vtype: format!("{}({w} - 1 downto 0)", vtype(r.format)),
            comment: format!("next state, {}", r.format),
        });
        regs.push(RegView {
            name: r.name.clone(),
            next: format!("{}_next", r.name),
        });
    }
    for r in &d.signals {
        let w = format!("W_{}", r.name.to_ascii_uppercase());
        claim(&w, "a width constant")?;
        claim(&r.name, "a signal")?;
        consts.push(ConstView {
            decl: format!("{w} : natural := {}", r.format.word),
            comment: format!("signal {} {}: {}", r.name, r.format, r.note),
        });
        signals.push(SignalView {
            name: r.name.clone(),
            vtype: format!("{}({w} - 1 downto 0)", vtype(r.format)),
            comment: format!("quantized signal, {}", r.format),
        });
    }
    for (p, o) in outputs.iter().zip(&d.outputs) {
        claim(&format!("{}_next", p.name), "a next-output value")?;
        signals.push(SignalView {
            name: format!("{}_next", p.name),
            vtype: format!("{}({} - 1 downto 0)", p.vtype, p.wconst),
            comment: format!("output value of the sample being accepted, {}", o.format),
        });
        regs.push(RegView {
            name: p.name.clone(),
            next: format!("{}_next", p.name),
        });
    }

    // Coefficients: signed constants (an unsigned coefficient gets one zero bit on top).
    let mut coefs = Vec::new();
    for c in &d.coefficients {
        let cname = c.name.to_ascii_uppercase();
        let w = format!("W_{cname}");
        claim(&cname, "a coefficient")?;
        claim(&w, "a width constant")?;
        let width = c.format.word + u32::from(!c.format.signed);
        let ext = if c.format.signed {
            String::new()
        } else {
            " (+1 zero bit: unsigned)".to_string()
        };
        consts.push(ConstView {
            decl: format!("{w} : natural := {width}"),
            comment: format!("coefficient {} {}{ext}", c.name, c.format),
        });
        consts.push(ConstView {
            decl: format!(
                "{cname} : signed({w} - 1 downto 0) := {}",
                signed_literal(i128::from(c.raw), width)
            ),
            comment: format!(
                "{} = {} * 2^{} = {:e} (wanted {:e})",
                c.name,
                c.raw,
                -c.format.frac,
                c.quantized_value(),
                c.value
            ),
        });
        coefs.push((cname, width));
    }

    let operand = |op: Operand| -> Val {
        let (name, fmt) = match op {
            Operand::Input(i) => (format!("in_{}", d.inputs[i].name), d.inputs[i].format),
            Operand::State(i) => (d.states[i].name.clone(), d.states[i].format),
            Operand::Signal(i) => (d.signals[i].name.clone(), d.signals[i].format),
        };
        if fmt.signed {
            Val {
                expr: name.clone(),
                width: fmt.word,
                fmt,
                label: name,
            }
        } else {
            Val {
                expr: format!("signed('0' & {name})"),
                width: fmt.word + 1,
                fmt,
                label: name,
            }
        }
    };

    let mut sums = Vec::new();
    for sum in &d.sums {
        let tf = d
            .target_format(sum.target)
            .ok_or_else(|| Error::Usage("vhdl: bad target".into()))?;
        let (stem, cstem, next) = target_names(d, sum.target);
        let acc = format!("acc_{stem}");
        let wacc = format!("W_ACC_{cstem}");
        claim(&acc, "an accumulator")?;
        claim(&wacc, "a width constant")?;
        consts.push(ConstView {
            decl: format!("{wacc} : natural := {}", sum.acc_width),
            comment: format!(
                "accumulator of {stem}, LSB 2^-{}: {}",
                sum.acc_frac, sum.note
            ),
        });
        signals.push(SignalView {
            name: acc.clone(),
            vtype: format!("signed({wacc} - 1 downto 0)"),
            comment: format!("exact sum, LSB 2^-{}", sum.acc_frac),
        });
        let mut comments = vec![format!(
            "{stem} ({tf}) = {} of {} term(s), {:?} rounding, {:?} overflow",
            match sum.target {
                Target::Output(_) => "output",
                Target::State(_) => "next state",
                Target::Signal(_) => "signal",
            },
            sum.terms.len(),
            sum.rounding,
            sum.overflow
        )];
        if !sum.note.is_empty() {
            comments.push(sum.note.clone());
        }
        let mut assigns = Vec::new();
        let mut acc_terms = Vec::new();
        let mut acc_pre = Vec::new();
        for (k, t) in sum.terms.iter().enumerate() {
            let v = operand(t.operand);
            let term_frac = d.term_frac(t).expect("validated");
            let shift = (sum.acc_frac - term_frac) as u32;
            let (expr, label) = match t.coef {
                None => (v.expr.clone(), format!("{} (weight 1)", v.label)),
                Some(ci) => {
                    let (cname, cw) = &coefs[ci];
                    let p = format!("p_{stem}_{k}");
                    claim(&p, "a product")?;
                    let pw = cw + v.width;
                    signals.push(SignalView {
                        name: p.clone(),
                        vtype: format!("signed({} downto 0)", pw - 1),
                        comment: format!(
                            "{} ({}) * {} ({}): exact, {pw} bits, LSB 2^-{term_frac}",
                            d.coefficients[ci].name, d.coefficients[ci].format, v.label, v.fmt
                        ),
                    });
                    assigns.push(AssignView {
                        lhs: p.clone(),
                        rhs: format!("{cname} * {}", v.expr),
                        pre: Vec::new(),
                        post: String::new(),
                    });
                    (p.clone(), p)
                }
            };
            let resized = format!("resize({expr}, {wacc})");
            if shift == 0 {
                acc_terms.push(resized);
            } else {
                acc_pre.push(format!(
                    "{label}: LSB 2^-{term_frac}, shifted left by {shift} to 2^-{}",
                    sum.acc_frac
                ));
                acc_terms.push(format!("shift_left({resized}, {shift})"));
            }
        }
        let rhs = if acc_terms.is_empty() {
            "(others => '0')".to_string()
        } else {
            acc_terms.join("\n      + ")
        };
        assigns.push(AssignView {
            lhs: acc.clone(),
            rhs,
            pre: acc_pre,
            post: String::new(),
        });

        // Quantization into q_<stem>, wide enough for the exact shifted value.
        let q = format!("q_{stem}");
        let wq = format!("W_Q_{cstem}");
        claim(&q, "a quantized value")?;
        claim(&wq, "a width constant")?;
        let s = sum.acc_frac - tf.frac;
        let need = tf.word + 1;
        let (wq_val, qrhs, why) = if s > 0 {
            // A floor shift of W_ACC - 1 or more leaves only the sign.
            let sh = (s as u32).min(sum.acc_width - 1);
            let wqv = sum.acc_width.max(need);
            let sum_expr = if sum.rounding == Rounding::Nearest {
                let half = format!("HALF_{cstem}");
                claim(&half, "a rounding constant")?;
                consts.push(ConstView {
                    decl: format!(
                        "{half} : signed({wacc} - 1 downto 0) := {}",
                        signed_literal(1i128 << (s - 1), sum.acc_width)
                    ),
                    comment: format!(
                        "2^{}: half an LSB of {stem}, round half up (the bound includes it)",
                        s - 1
                    ),
                });
                format!("{acc} + {half}")
            } else {
                acc.clone()
            };
            let resized = if wqv > sum.acc_width {
                format!("resize({sum_expr}, {wq})")
            } else {
                sum_expr
            };
            (
                wqv,
                format!("shift_right({resized}, {sh})"),
                format!(
                    "drops {s} bit(s) ({:?}): arithmetic shift right{}",
                    sum.rounding,
                    if wqv > sum.acc_width {
                        ", widened to hold the target word + 1"
                    } else {
                        ""
                    }
                ),
            )
        } else {
            let l = (-s) as u32;
            // Shifting further than word + 1 changes neither the wrapped low bits (zero)
            // nor the saturation decision (any nonzero value is out of range).
            let l_eff = l.min(tf.word + 1);
            let wqv = (sum.acc_width + l_eff).max(need);
            let rhs = if l_eff == 0 {
                format!("resize({acc}, {wq})")
            } else {
                format!("shift_left(resize({acc}, {wq}), {l_eff})")
            };
            (
                wqv,
                rhs,
                format!(
                    "exact left shift by {l}{}",
                    if l_eff < l {
                        format!(" (by {l_eff}: enough to decide the overflow)")
                    } else {
                        String::new()
                    }
                ),
            )
        };
        consts.push(ConstView {
            decl: format!("{wq} : natural := {wq_val}"),
            comment: format!("{stem} before overflow handling: {why}"),
        });
        signals.push(SignalView {
            name: q.clone(),
            vtype: format!("signed({wq} - 1 downto 0)"),
            comment: format!("{stem} in LSBs of 2^-{}, before overflow handling", tf.frac),
        });
        assigns.push(AssignView {
            lhs: q.clone(),
            rhs: qrhs,
            pre: Vec::new(),
            post: String::new(),
        });
        let tw = tf.word;
        let low = |e: &str| -> String {
            if tf.signed {
                format!("{e}({} downto 0)", tw - 1)
            } else {
                format!("unsigned({e}({} downto 0))", tw - 1)
            }
        };
        let (orhs, opost) = match sum.overflow {
            Overflow::Wrap => (low(&q), format!("  -- wrap: low {tw} bits")),
            Overflow::Saturate => {
                let (mx, mn) = (format!("MAX_{cstem}"), format!("MIN_{cstem}"));
                claim(&mx, "a saturation limit")?;
                claim(&mn, "a saturation limit")?;
                consts.push(ConstView {
                    decl: format!(
                        "{mx} : signed({wq} - 1 downto 0) := {}",
                        signed_literal(tf.max_raw(), wq_val)
                    ),
                    comment: format!("largest code of {tf}"),
                });
                consts.push(ConstView {
                    decl: format!(
                        "{mn} : signed({wq} - 1 downto 0) := {}",
                        signed_literal(tf.min_raw(), wq_val)
                    ),
                    comment: format!("smallest code of {tf}"),
                });
                (
                    format!(
                        "{} when {q} > {mx} else\n    {} when {q} < {mn} else\n    {}",
                        low(&mx),
                        low(&mn),
                        low(&q)
                    ),
                    format!("  -- saturate to {tf}"),
                )
            }
        };
        assigns.push(AssignView {
            lhs: next,
            rhs: orhs,
            pre: Vec::new(),
            post: opost,
        });
        sums.push(SumView { comments, assigns });
    }

    Ok(EntityView {
        header: header.lines(),
        name: d.name.clone(),
        inputs,
        outputs,
        consts,
        signals,
        sums,
        regs,
        latency: d.latency,
    })
}

/// Whether a port's codes fit a VHDL integer (32 bits; symmetric range).
fn fits_integer(f: Format) -> bool {
    f.word <= 31
}

fn tb_view(d: &Design, header: &Header) -> TbView {
    let inputs: Vec<TbInView> = d
        .inputs
        .iter()
        .enumerate()
        .map(|(i, p)| {
            let name = format!("in_{}", p.name);
            let w = p.format.word;
            let wide = !fits_integer(p.format);
            let var = format!("v_{name}");
            let assign = match (wide, p.format.signed) {
                (false, true) => format!("{name} <= to_signed(iv, {w});"),
                (false, false) => format!("{name} <= to_unsigned(iv, {w});"),
                (true, true) => format!("{name} <= {var}({} downto 0);", w - 1),
                (true, false) => format!("{name} <= unsigned({var}({} downto 0));", w - 1),
            };
            TbInView {
                vtype: format!("{}({} downto 0)", vtype(p.format), w - 1),
                comma: i > 0,
                wide,
                var_type: format!("signed({w} downto 0)"),
                var,
                assign,
                name,
            }
        })
        .collect();
    let outputs: Vec<TbOutView> = d
        .outputs
        .iter()
        .enumerate()
        .map(|(i, p)| {
            let name = format!("out_{}", p.name);
            let write = match (fits_integer(p.format), p.format.signed) {
                (true, _) => format!("write(lo, to_integer({name}));"),
                (false, true) => format!("write_dec(lo, {name});"),
                (false, false) => format!("write_dec(lo, signed('0' & {name}));"),
            };
            TbOutView {
                vtype: format!("{}({} downto 0)", vtype(p.format), p.format.word - 1),
                comma: i > 0,
                write,
                name,
            }
        })
        .collect();
    let any_wide = d
        .inputs
        .iter()
        .chain(&d.outputs)
        .any(|p| !fits_integer(p.format));
    TbView {
        header: header.lines(),
        name: d.name.clone(),
        in_header: d
            .inputs
            .iter()
            .map(|p| p.name.as_str())
            .collect::<Vec<_>>()
            .join(","),
        out_header: d
            .outputs
            .iter()
            .map(|p| p.name.as_str())
            .collect::<Vec<_>>()
            .join(","),
        inputs,
        outputs,
        any_wide,
    }
}

#[cfg(test)]
mod tests {
    use super::signed_literal;

    #[test]
    fn literals() {
        assert_eq!(signed_literal(-5, 8), "to_signed(-5, 8)");
        assert_eq!(signed_literal(1 << 40, 42), "signed'(42X\"10000000000\")");
        assert_eq!(
            signed_literal(-1i128 << 40, 42),
            "signed'(42X\"30000000000\")"
        );
        assert_eq!(
            signed_literal(i128::from(i64::MIN), 64),
            "signed'(64X\"8000000000000000\")"
        );
        assert_eq!(signed_literal(-(1i128 << 100), 130).len(), 48);
    }
}
