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
//!
//! A design with a schedule (`design.schedule`) gets the FOLDED architecture instead
//! (`templates/vhdl/folded.vhd`), following the timing contract of
//! [`qforge_model::schedule`]: the same ports plus `ready`; a `busy` flag and a `step`
//! counter; per shared unit an operand and a coefficient register, a product register and
//! an accumulator, with the op of each cycle decoded from `step`; each sum's quantizer (the
//! same code as the parallel entity's) reads the low bits of its unit's accumulator in its
//! write cycle. Everything is in one clocked process (GHDL simulates it fast), the quantizer
//! values as its variables. The test bench is shared: for a folded design it also drives by
//! `ready`.

use super::{Emitted, Header};
use crate::error::{Error, Result};
use askama::Template;
use qforge_model::{Design, Format, Op, Operand, Overflow, Rounding, Schedule, Target};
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
    /// The assignment of the row variable `r_<name>` from the value read (`iv` or `var`).
    assign: String,
    /// The assignment of garbage to the port.
    garble: String,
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
    /// Folded: the entity has a `ready` port.
    folded: bool,
    latency: u32,
}

/// The VHDL files of a design: `hdl/<name>.vhd` and `hdl/tb_<name>.vhd`.
pub fn emit(design: &Design, header: &Header) -> Result<Vec<Emitted>> {
    design
        .validate()
        .map_err(|e| Error::Internal(format!("vhdl: design `{}` is invalid: {e}", design.name)))?;
    let entity = match &design.schedule {
        None => entity_view(design, header)?.render(),
        Some(s) => folded_view(design, s, header)?.render(),
    };
    let tb = tb_view(design, header);
    let render = |r: std::result::Result<String, askama::Error>| {
        r.map(|mut s| {
            if !s.ends_with('\n') {
                s.push('\n');
            }
            s
        })
        .map_err(|e| Error::Internal(format!("vhdl template: {e}")))
    };
    Ok(vec![
        Emitted {
            path: PathBuf::from(format!("hdl/{}.vhd", design.name)),
            contents: render(entity)?,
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

/// The identifiers of an architecture, case-insensitively unique (VHDL is).
struct Names(HashMap<String, String>);

impl Names {
    fn new(d: &Design) -> Result<Names> {
        let mut n = Names(HashMap::new());
        for fixed in ["clk", "rst", "en", "valid", d.name.as_str()] {
            n.claim(fixed, "a port or the entity")?;
        }
        Ok(n)
    }

    /// Takes `id` for `what`, or says what it collides with.
    fn claim(&mut self, id: &str, what: &str) -> Result<()> {
        let key = id.to_ascii_lowercase();
        if let Some(prev) = self.0.insert(key, what.to_string()) {
            return Err(Error::Usage(format!(
                "vhdl: identifier `{id}` ({what}) collides with {prev} (VHDL is case-insensitive)"
            )));
        }
        Ok(())
    }
}

/// What the parallel and the folded entities share: ports, the width constants of ports,
/// states and signals, the coefficient constants, the state / signal / next-value signals.
struct Common {
    inputs: Vec<PortView>,
    outputs: Vec<PortView>,
    consts: Vec<ConstView>,
    signals: Vec<SignalView>,
    /// Registers loaded from a next value: states, then outputs.
    regs: Vec<RegView>,
    /// Per coefficient: constant name and width.
    coefs: Vec<(String, u32)>,
}

/// The declarations shared by both architectures. `folded` only changes the comments of
/// the next-value signals (shadow registers there).
fn common(d: &Design, names: &mut Names, folded: bool) -> Result<Common> {
    let mut consts = Vec::new();
    let mut signals = Vec::new();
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
        names.claim(&p.name, "a port")?;
        names.claim(&p.wconst, "a width constant")?;
        consts.push(ConstView {
            decl: format!("{} : natural := {}", p.wconst, p.width),
            comment: format!("port {}: {}", p.name, p.comment),
        });
    }

    // State registers and signals.
    let mut regs = Vec::new();
    for r in &d.states {
        let w = format!("W_{}", r.name.to_ascii_uppercase());
        names.claim(&w, "a width constant")?;
        names.claim(&r.name, "a state register")?;
        names.claim(&format!("{}_next", r.name), "a next-state value")?;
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
            comment: if folded {
                format!(
                    "shadow of {}: written by its sum, loaded into it at the end of the sample, {}",
                    r.name, r.format
                )
            } else {
                format!("next state, {}", r.format)
            },
        });
        regs.push(RegView {
            name: r.name.clone(),
            next: format!("{}_next", r.name),
        });
    }
    for r in &d.signals {
        let w = format!("W_{}", r.name.to_ascii_uppercase());
        names.claim(&w, "a width constant")?;
        names.claim(&r.name, "a signal")?;
        consts.push(ConstView {
            decl: format!("{w} : natural := {}", r.format.word),
            comment: format!("signal {} {}: {}", r.name, r.format, r.note),
        });
        signals.push(SignalView {
            name: r.name.clone(),
            vtype: format!("{}({w} - 1 downto 0)", vtype(r.format)),
            comment: if folded {
                format!(
                    "quantized signal register (read by later ops), {}",
                    r.format
                )
            } else {
                format!("quantized signal, {}", r.format)
            },
        });
    }
    for (p, o) in outputs.iter().zip(&d.outputs) {
        names.claim(&format!("{}_next", p.name), "a next-output value")?;
        signals.push(SignalView {
            name: format!("{}_next", p.name),
            vtype: format!("{}({} - 1 downto 0)", p.vtype, p.wconst),
            comment: if folded {
                format!(
                    "shadow of {}: written by its sum, loaded into the port at the end of the sample, {}",
                    p.name, o.format
                )
            } else {
                format!("output value of the sample being accepted, {}", o.format)
            },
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
        names.claim(&cname, "a coefficient")?;
        names.claim(&w, "a width constant")?;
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
    Ok(Common {
        inputs,
        outputs,
        consts,
        signals,
        regs,
        coefs,
    })
}

/// The names of a sum's accumulator: (stem, constant stem, next-value signal, acc, W_ACC).
struct AccNames {
    stem: String,
    cstem: String,
    next: String,
    acc: String,
    wacc: String,
}

/// Claims a sum's accumulator names and declares its width constant.
fn acc_decl(
    d: &Design,
    sum: &qforge_model::Sum,
    names: &mut Names,
    consts: &mut Vec<ConstView>,
) -> Result<AccNames> {
    let (stem, cstem, next) = target_names(d, sum.target);
    let acc = format!("acc_{stem}");
    let wacc = format!("W_ACC_{cstem}");
    names.claim(&acc, "an accumulator")?;
    names.claim(&wacc, "a width constant")?;
    consts.push(ConstView {
        decl: format!("{wacc} : natural := {}", sum.acc_width),
        comment: format!(
            "accumulator of {stem}, LSB 2^-{}: {}",
            sum.acc_frac, sum.note
        ),
    });
    Ok(AccNames {
        stem,
        cstem,
        next,
        acc,
        wacc,
    })
}

/// The heading comment lines of a sum.
fn sum_comments(d: &Design, sum: &qforge_model::Sum, stem: &str) -> Vec<String> {
    let tf = d.target_format(sum.target).expect("validated");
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
    comments
}

/// A sum's quantizer, reading `n.acc`: its constants (pushed), the `q_` value (its
/// declaration and assignment) and the overflow step into `n.next`.
struct QuantView {
    /// `q_<stem>` declaration.
    q_decl: SignalView,
    /// `q_<stem> <= ...`.
    q_assign: AssignView,
    /// `<next> <= ...` (wrap or saturate).
    out_assign: AssignView,
}

fn quantizer(
    d: &Design,
    sum: &qforge_model::Sum,
    n: &AccNames,
    names: &mut Names,
    consts: &mut Vec<ConstView>,
) -> Result<QuantView> {
    let tf = d
        .target_format(sum.target)
        .ok_or_else(|| Error::Internal("vhdl: bad target".into()))?;
    let (stem, cstem, acc, wacc) = (&n.stem, &n.cstem, &n.acc, &n.wacc);
    // Quantization into q_<stem>, wide enough for the exact shifted value.
    let q = format!("q_{stem}");
    let wq = format!("W_Q_{cstem}");
    names.claim(&q, "a quantized value")?;
    names.claim(&wq, "a width constant")?;
    let s = sum.acc_frac - tf.frac;
    let need = tf.word + 1;
    let (wq_val, qrhs, why) = if s > 0 {
        // A floor shift of W_ACC - 1 or more leaves only the sign.
        let sh = (s as u32).min(sum.acc_width - 1);
        let wqv = sum.acc_width.max(need);
        let sum_expr = if sum.rounding == Rounding::Nearest {
            let half = format!("HALF_{cstem}");
            names.claim(&half, "a rounding constant")?;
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
    let q_decl = SignalView {
        name: q.clone(),
        vtype: format!("signed({wq} - 1 downto 0)"),
        comment: format!("{stem} in LSBs of 2^-{}, before overflow handling", tf.frac),
    };
    let q_assign = AssignView {
        lhs: q.clone(),
        rhs: qrhs,
        pre: Vec::new(),
        post: String::new(),
    };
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
            names.claim(&mx, "a saturation limit")?;
            names.claim(&mn, "a saturation limit")?;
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
    let out_assign = AssignView {
        lhs: n.next.clone(),
        rhs: orhs,
        pre: Vec::new(),
        post: opost,
    };
    Ok(QuantView {
        q_decl,
        q_assign,
        out_assign,
    })
}

/// An operand (input port, state or signal register) as a `signed` expression.
fn operand_val(d: &Design, op: Operand, input_prefix: &str) -> Val {
    let (name, fmt) = match op {
        Operand::Input(i) => (
            format!("{input_prefix}_{}", d.inputs[i].name),
            d.inputs[i].format,
        ),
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
}

fn entity_view(d: &Design, header: &Header) -> Result<EntityView> {
    let mut names = Names::new(d)?;
    let Common {
        inputs,
        outputs,
        mut consts,
        mut signals,
        regs,
        coefs,
    } = common(d, &mut names, false)?;

    let mut sums = Vec::new();
    for sum in &d.sums {
        let n = acc_decl(d, sum, &mut names, &mut consts)?;
        let (stem, acc, wacc) = (&n.stem, &n.acc, &n.wacc);
        signals.push(SignalView {
            name: acc.clone(),
            vtype: format!("signed({wacc} - 1 downto 0)"),
            comment: format!("exact sum, LSB 2^-{}", sum.acc_frac),
        });
        let comments = sum_comments(d, sum, stem);
        let mut assigns = Vec::new();
        let mut acc_terms = Vec::new();
        let mut acc_pre = Vec::new();
        for (k, t) in sum.terms.iter().enumerate() {
            let v = operand_val(d, t.operand, "in");
            let term_frac = d.term_frac(t).expect("validated");
            let shift = (sum.acc_frac - term_frac) as u32;
            let (expr, label) = match t.coef {
                None => (v.expr.clone(), format!("{} (weight 1)", v.label)),
                Some(ci) => {
                    let (cname, cw) = &coefs[ci];
                    let p = format!("p_{stem}_{k}");
                    names.claim(&p, "a product")?;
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
        let qv = quantizer(d, sum, &n, &mut names, &mut consts)?;
        signals.push(qv.q_decl);
        assigns.push(qv.q_assign);
        assigns.push(qv.out_assign);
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

/// One `when` arm of the folded process's step decode: the ops issued and the sums
/// written in that cycle.
struct CycleView {
    /// The cycle (value of `step`).
    step: u32,
    /// Statements, already indented relative to the arm.
    lines: Vec<String>,
}

/// The folded entity template.
#[derive(Template)]
#[template(path = "vhdl/folded.vhd", escape = "none")]
struct FoldedView {
    header: Vec<String>,
    name: String,
    inputs: Vec<PortView>,
    outputs: Vec<PortView>,
    /// Schedule summary (comment lines).
    summary: Vec<String>,
    consts: Vec<ConstView>,
    signals: Vec<SignalView>,
    /// Variables of the clocked process.
    vars: Vec<SignalView>,
    /// Reset statements.
    reset: Vec<String>,
    /// MAC pipeline statements (product and accumulator stages), every clock.
    pipeline: Vec<String>,
    /// Defaults before the decode (no issue, valid low).
    defaults: Vec<String>,
    /// The step decode.
    cycles: Vec<CycleView>,
    /// End of the sample: registers load their shadows.
    commit: Vec<String>,
    /// Input registers loaded at an accepting edge.
    latch: Vec<String>,
    latency: u32,
    clocks: u32,
    n_units: usize,
}

/// Bits to count `0..n-1` (at least one).
fn index_bits(n: u32) -> u32 {
    (32 - n.saturating_sub(1).leading_zeros()).max(1)
}

/// Pushes a possibly multi-line statement, continuation lines indented by two spaces.
fn push_stmt(lines: &mut Vec<String>, indent: &str, stmt: &str) {
    for (i, l) in stmt.lines().enumerate() {
        if i == 0 {
            lines.push(format!("{indent}{l}"));
        } else {
            lines.push(format!("{indent}  {}", l.trim_start()));
        }
    }
}

/// The names of one shared unit's registers.
struct UnitNames {
    a: String,
    b: String,
    p: String,
    acc: String,
    v1: String,
    v2: String,
    f1: String,
    f2: String,
    /// Shift-index registers (stage 1, stage 2) when the unit uses several shifts.
    sh: Option<(String, String)>,
    t: String,
    wa: String,
    wb: String,
    wacc: String,
    wsh: String,
    /// The unit's distinct shifts, ascending.
    shifts: Vec<u32>,
}

fn folded_view(d: &Design, sched: &Schedule, header: &Header) -> Result<FoldedView> {
    let mut names = Names::new(d)?;
    let Common {
        inputs,
        outputs,
        mut consts,
        mut signals,
        regs,
        coefs,
    } = common(d, &mut names, true)?;
    for id in ["ready", "busy", "step", "W_STEP", "LAST", "fold"] {
        names.claim(
            id,
            "a control signal or constant of the folded architecture",
        )?;
    }
    let last = sched.cycles - 1;
    let wstep = index_bits(sched.cycles);
    consts.push(ConstView {
        decl: format!("W_STEP : natural := {wstep}"),
        comment: format!("step counts the {} cycles of a sample", sched.cycles),
    });
    consts.push(ConstView {
        decl: format!("LAST : unsigned(W_STEP - 1 downto 0) := to_unsigned({last}, W_STEP)"),
        comment: "the last cycle: commit, ready for the next sample".into(),
    });
    let mut ctrl = vec![
        SignalView {
            name: "busy".into(),
            vtype: "std_logic".into(),
            comment: "a sample is being computed".into(),
        },
        SignalView {
            name: "step".into(),
            vtype: "unsigned(W_STEP - 1 downto 0)".into(),
            comment: "its cycle, 0 at the cycle after the accepting edge".into(),
        },
    ];
    let mut reset = vec![
        "busy <= '0';".to_string(),
        "step <= (others => '0');".to_string(),
        "valid <= '0';".to_string(),
    ];
    let mut latch = Vec::new();
    for (p, port) in inputs.iter().zip(&d.inputs) {
        let r = format!("in_r_{}", port.name);
        names.claim(&r, "an input register")?;
        ctrl.push(SignalView {
            name: r.clone(),
            vtype: format!("{}({} - 1 downto 0)", p.vtype, p.wconst),
            comment: format!(
                "input `{}` of the sample, latched at the accepting edge",
                port.name
            ),
        });
        reset.push(format!("{r} <= (others => '0');"));
        latch.push(format!("{r} <= {};", p.name));
    }
    for r in &regs {
        reset.push(format!("{} <= (others => '0');", r.name));
        reset.push(format!("{} <= (others => '0');", r.next));
    }
    for r in &d.signals {
        reset.push(format!("{} <= (others => '0');", r.name));
    }
    let commit: Vec<String> = regs
        .iter()
        .map(|r| format!("{} <= {};", r.name, r.next))
        .collect();
    signals.splice(0..0, ctrl);

    // Units: registers, widths, pipeline.
    let mut vars = Vec::new();
    let mut units = Vec::new();
    let mut pipeline = Vec::new();
    let mut defaults = Vec::new();
    let mut summary = Vec::new();
    for (u, m) in sched.units.iter().enumerate() {
        let id = |s: &str| format!("mac{u}_{s}");
        let cid = |s: &str| format!("W_MAC{u}_{s}");
        let mut shifts: Vec<u32> = sched
            .ops
            .iter()
            .filter(|o| o.unit as usize == u)
            .map(|o| o.shift)
            .collect();
        shifts.sort_unstable();
        shifts.dedup();
        let un = UnitNames {
            a: id("a"),
            b: id("b"),
            p: id("p"),
            acc: id("acc"),
            v1: id("v1"),
            v2: id("v2"),
            f1: id("first1"),
            f2: id("first2"),
            sh: (shifts.len() > 1).then(|| (id("sh1"), id("sh2"))),
            t: id("t"),
            wa: cid("A"),
            wb: cid("B"),
            wacc: cid("ACC"),
            wsh: cid("SH"),
            shifts,
        };
        let wp = cid("P");
        for n in [
            &un.a, &un.b, &un.p, &un.acc, &un.v1, &un.v2, &un.f1, &un.f2, &un.t,
        ] {
            names.claim(n, "a register of a shared unit")?;
        }
        for n in [&un.wa, &un.wb, &wp, &un.wacc] {
            names.claim(n, "a width constant")?;
        }
        let ops: Vec<&Op> = sched.ops.iter().filter(|o| o.unit as usize == u).collect();
        let sums_on: Vec<String> = sched
            .writes
            .iter()
            .filter(|w| w.unit == Some(u as u32))
            .map(|w| target_names(d, d.sums[w.sum as usize].target).0)
            .collect();
        summary.push(format!(
            "unit {u}: {} op(s) in cycles {}..{}, sums {}",
            ops.len(),
            ops.first().map_or(0, |o| o.cycle),
            ops.last().map_or(0, |o| o.cycle),
            sums_on.join(", ")
        ));
        consts.push(ConstView {
            decl: format!("{} : natural := {}", un.wa, m.operand_width),
            comment: format!(
                "unit {u} operand register: its widest operand, two's complement (an unsigned one +1 bit)"
            ),
        });
        consts.push(ConstView {
            decl: format!("{} : natural := {}", un.wb, m.coef_width),
            comment: format!(
                "unit {u} coefficient register: its widest coefficient, two's complement (weight one: 2 bits)"
            ),
        });
        consts.push(ConstView {
            decl: format!("{wp} : natural := {}", m.product_width()),
            comment: format!("unit {u} product a * b: exact, {} + {} bits", un.wa, un.wb),
        });
        consts.push(ConstView {
            decl: format!("{} : natural := {}", un.wacc, m.acc_width),
            comment: format!(
                "unit {u} accumulator: its widest sum's accumulator; every partial sum fits, so wrapping is exact"
            ),
        });
        let mut regs_u = vec![
            (
                un.a.clone(),
                format!("signed({} - 1 downto 0)", un.wa),
                "operand of the op issued last cycle (sign-extended)".to_string(),
            ),
            (
                un.b.clone(),
                format!("signed({} - 1 downto 0)", un.wb),
                "its coefficient raw code".to_string(),
            ),
            (
                un.v1.clone(),
                "std_logic".into(),
                "a and b hold an op".to_string(),
            ),
            (
                un.f1.clone(),
                "std_logic".into(),
                "that op is the first of its sum".to_string(),
            ),
        ];
        if let Some((s1, s2)) = &un.sh {
            names.claim(s1, "a register of a shared unit")?;
            names.claim(s2, "a register of a shared unit")?;
            names.claim(&un.wsh, "a width constant")?;
            consts.push(ConstView {
                decl: format!(
                    "{} : natural := {}",
                    un.wsh,
                    index_bits(un.shifts.len() as u32)
                ),
                comment: format!(
                    "unit {u} shift index into its {} distinct shifts ({})",
                    un.shifts.len(),
                    un.shifts
                        .iter()
                        .map(u32::to_string)
                        .collect::<Vec<_>>()
                        .join(", ")
                ),
            });
            regs_u.push((
                s1.clone(),
                format!("unsigned({} - 1 downto 0)", un.wsh),
                "its shift (index)".to_string(),
            ));
        }
        regs_u.push((
            un.p.clone(),
            format!("signed({wp} - 1 downto 0)"),
            "product a * b of the op issued two cycles ago".into(),
        ));
        regs_u.push((un.v2.clone(), "std_logic".into(), "p holds an op".into()));
        regs_u.push((
            un.f2.clone(),
            "std_logic".into(),
            "p's op is the first of its sum".into(),
        ));
        if let Some((_, s2)) = &un.sh {
            regs_u.push((
                s2.clone(),
                format!("unsigned({} - 1 downto 0)", un.wsh),
                "p's shift (index)".into(),
            ));
        }
        regs_u.push((
            un.acc.clone(),
            format!("signed({} - 1 downto 0)", un.wacc),
            "accumulator: the sum being computed, at its LSB".into(),
        ));
        for (name, vt, comment) in regs_u {
            reset.push(if vt == "std_logic" {
                format!("{name} <= '0';")
            } else {
                format!("{name} <= (others => '0');")
            });
            signals.push(SignalView {
                name,
                vtype: vt,
                comment: format!("unit {u}: {comment}"),
            });
        }
        vars.push(SignalView {
            name: un.t.clone(),
            vtype: format!("signed({} - 1 downto 0)", un.wacc),
            comment: format!("unit {u}: p shifted to its sum's accumulator LSB"),
        });

        // Pipeline: product stage, then accumulator stage.
        let shifted = |s: u32| -> String {
            if s == 0 {
                format!("{} := resize({}, {});", un.t, un.p, un.wacc)
            } else {
                format!(
                    "{} := shift_left(resize({}, {}), {s});",
                    un.t, un.p, un.wacc
                )
            }
        };
        let pl = &mut pipeline;
        pl.push(format!("-- unit {u}"));
        pl.push(format!("if {} = '1' then", un.v1));
        pl.push(format!("  {} <= {} * {};", un.p, un.a, un.b));
        pl.push("end if;".into());
        pl.push(format!("{} <= {};", un.v2, un.v1));
        pl.push(format!("{} <= {};", un.f2, un.f1));
        if let Some((s1, s2)) = &un.sh {
            pl.push(format!("{s2} <= {s1};"));
        }
        pl.push(format!("if {} = '1' then", un.v2));
        match &un.sh {
            None => pl.push(format!(
                "  {}",
                shifted(un.shifts.first().copied().unwrap_or(0))
            )),
            Some((_, s2)) => {
                pl.push(format!("  case to_integer({s2}) is"));
                for (k, &s) in un.shifts.iter().enumerate() {
                    if k + 1 == un.shifts.len() {
                        pl.push("    when others =>".into());
                    } else {
                        pl.push(format!("    when {k} =>"));
                    }
                    pl.push(format!("      {}", shifted(s)));
                }
                pl.push("  end case;".into());
            }
        }
        pl.push(format!("  if {} = '1' then", un.f2));
        pl.push(format!("    {} <= {};  -- first op of a sum", un.acc, un.t));
        pl.push("  else".into());
        pl.push(format!("    {} <= {} + {};", un.acc, un.acc, un.t));
        pl.push("  end if;".into());
        pl.push("end if;".into());
        defaults.push(format!("{} <= '0';", un.v1));
        units.push(un);
    }
    defaults.push("valid <= '0';".into());

    // The step decode: ops issued and sums written per cycle.
    let mut arms: Vec<Vec<String>> = vec![Vec::new(); sched.cycles as usize];
    for op in &sched.ops {
        let un = &units[op.unit as usize];
        let sum = &d.sums[op.sum as usize];
        let t = &sum.terms[op.term as usize];
        let v = operand_val(d, t.operand, "in_r");
        let (coef_expr, coef_label) = match t.coef {
            Some(ci) => (
                format!("resize({}, {})", coefs[ci].0, un.wb),
                format!(
                    "{} ({})",
                    d.coefficients[ci].name, d.coefficients[ci].format
                ),
            ),
            None => (format!("to_signed(1, {})", un.wb), "1 (weight one)".into()),
        };
        let arm = &mut arms[op.cycle as usize];
        arm.push(format!(
            "-- unit {}: term {} of {}: {coef_label} * {} ({}), shift {}{}",
            op.unit,
            op.term,
            target_names(d, sum.target).0,
            v.label,
            v.fmt,
            op.shift,
            if op.first { ", first" } else { "" }
        ));
        arm.push(format!("{} <= resize({}, {});", un.a, v.expr, un.wa));
        arm.push(format!("{} <= {coef_expr};", un.b));
        if let Some((s1, _)) = &un.sh {
            let k = un
                .shifts
                .binary_search(&op.shift)
                .expect("a shift of the unit");
            arm.push(format!("{s1} <= to_unsigned({k}, {});", un.wsh));
        }
        arm.push(format!("{} <= '{}';", un.f1, if op.first { 1 } else { 0 }));
        arm.push(format!("{} <= '1';", un.v1));
    }
    let mut zero = Vec::new();
    for w in &sched.writes {
        let sum = &d.sums[w.sum as usize];
        let Some(u) = w.unit else {
            let (stem, _, next) = target_names(d, sum.target);
            zero.push(if next == stem { stem } else { next });
            continue;
        };
        let un = &units[u as usize];
        let n = acc_decl(d, sum, &mut names, &mut consts)?;
        let qv = quantizer(d, sum, &n, &mut names, &mut consts)?;
        vars.push(SignalView {
            name: n.acc.clone(),
            vtype: format!("signed({} - 1 downto 0)", n.wacc),
            comment: format!(
                "exact sum, LSB 2^-{}: the low bits of {}'s accumulator",
                sum.acc_frac, un.acc
            ),
        });
        vars.push(qv.q_decl);
        let arm = &mut arms[w.cycle as usize];
        for c in sum_comments(d, sum, &n.stem) {
            arm.push(format!("-- {c}"));
        }
        arm.push(format!(
            "-- written from unit {u}'s accumulator (last op 3 cycles ago)"
        ));
        arm.push(format!("{} := {}({} - 1 downto 0);", n.acc, un.acc, n.wacc));
        push_stmt(
            arm,
            "",
            &format!("{} := {};", qv.q_assign.lhs, qv.q_assign.rhs),
        );
        push_stmt(
            arm,
            "",
            &format!(
                "{} <= {};{}",
                qv.out_assign.lhs, qv.out_assign.rhs, qv.out_assign.post
            ),
        );
    }
    if !zero.is_empty() {
        summary.push(format!(
            "constant zero (no nonzero term, never written, reset value): {}",
            zero.join(", ")
        ));
    }
    let cycles = arms
        .into_iter()
        .enumerate()
        .filter(|(_, l)| !l.is_empty())
        .map(|(c, lines)| CycleView {
            step: c as u32,
            lines,
        })
        .collect();
    Ok(FoldedView {
        header: header.lines(),
        name: d.name.clone(),
        inputs,
        outputs,
        summary,
        consts,
        signals,
        vars,
        reset,
        pipeline,
        defaults,
        cycles,
        commit,
        latch,
        latency: d.latency,
        clocks: sched.cycles,
        n_units: sched.units.len(),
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
            let row = format!("r_{name}");
            let assign = match (wide, p.format.signed) {
                (false, true) => format!("{row} := to_signed(iv, {w});"),
                (false, false) => format!("{row} := to_unsigned(iv, {w});"),
                (true, true) => format!("{row} := {var}({} downto 0);", w - 1),
                (true, false) => format!("{row} := unsigned({var}({} downto 0));", w - 1),
            };
            let garble = format!("{name} <= {}(rand_bits({w}));", vtype(p.format));
            TbInView {
                vtype: format!("{}({} downto 0)", vtype(p.format), w - 1),
                comma: i > 0,
                wide,
                var_type: format!("signed({w} downto 0)"),
                var,
                assign,
                garble,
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
        folded: d.schedule.is_some(),
        latency: d.latency,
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
