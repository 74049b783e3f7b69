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

use super::plan::{
    Fit, FoldPlan, OpPlan, OverflowPlan, Plan, QuantStep, SumPlan, UnitPlan, WritePlan,
};
use super::{Emitted, Header};
use crate::error::{Error, Result};
use askama::Template;
use qforge_model::{Design, Format, Operand, Target};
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
    /// Identifier, e.g. `W_X0`.
    name: String,
    /// Type, e.g. `natural`.
    ty: String,
    /// Value, e.g. `18`.
    value: String,
    /// Why.
    comment: String,
}

impl ConstView {
    fn new(name: &str, ty: impl Into<String>, value: impl ToString, comment: String) -> Self {
        ConstView {
            name: name.to_string(),
            ty: ty.into(),
            value: value.to_string(),
            comment,
        }
    }

    /// `constant <name> : natural := <value>;`.
    fn natural(name: &str, value: u32, comment: String) -> Self {
        ConstView::new(name, "natural", value, comment)
    }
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
    /// Right-hand side, one expression over one or more lines (the template indents the
    /// continuation lines).
    rhs: Vec<String>,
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
    /// The TDM entity's channel memories (`None`: the single-channel entity).
    tdm: Option<TdmView>,
}

/// The TDM entity (`<name>_tdm`): the same sums, every state register replaced by a memory
/// of `channels` entries read and written at the sample's channel `ch`.
struct TdmView {
    /// C, the channels served.
    channels: u32,
    /// Bits of a channel id (`ch`).
    ch_w: u32,
    /// The states' memories.
    mems: Vec<MemView>,
}

/// One state's memory in the TDM entity.
struct MemView {
    /// The state signal (read at `ch`).
    state: String,
    /// The memory signal, `<state>_mem`, of type `<state>_mem_t`.
    mem: String,
    /// Element type, e.g. `signed(W_X0 - 1 downto 0)`.
    vtype: String,
    /// Its next value (written at `ch` at an accepting edge).
    next: String,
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
    /// `signed` or `unsigned`.
    base: &'static str,
    /// Signed port.
    signed: bool,
    /// Port width and MSB index.
    width: u32,
    msb: u32,
}

/// An output column of the test bench.
struct TbOutView {
    /// Port name.
    name: String,
    /// Port type.
    vtype: String,
    /// Not the first column.
    comma: bool,
    /// Its codes fit a VHDL integer (written with `to_integer`).
    fits: bool,
    /// Signed port.
    signed: bool,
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
    emit_planned(design, &Plan::new(design)?, header)
}

/// The VHDL files of a design, from its emit plan.
pub fn emit_planned(design: &Design, plan: &Plan, header: &Header) -> Result<Vec<Emitted>> {
    let design = &plan.named(design); // coefficient names from the plan
    let entity = match &plan.folded {
        None => entity_view(design, plan, header, 1)?.render(),
        Some(f) => folded_view(design, plan, f, header)?.render(),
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

/// The TDM entity `hdl/<name>_tdm.vhd` of a parallel design: one datapath, `channels`
/// copies of the state (see [`TdmView`]); the arithmetic is the single-channel entity's.
pub fn emit_tdm(design: &Design, plan: &Plan, header: &Header, channels: u32) -> Result<Emitted> {
    if plan.folded.is_some() || channels < 2 {
        return Err(Error::Internal(format!(
            "vhdl backend: a TDM entity needs a parallel design and at least 2 channels \
             ({channels} asked)"
        )));
    }
    let design = &plan.named(design);
    let mut e = entity_view(design, plan, header, channels)?
        .render()
        .map_err(|e| Error::Internal(format!("vhdl template: {e}")))?;
    if !e.ends_with('\n') {
        e.push('\n');
    }
    Ok(Emitted {
        path: PathBuf::from(format!("hdl/{}_tdm.vhd", design.name)),
        contents: e,
    })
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
fn common(d: &Design, plan: &Plan, names: &mut Names, folded: bool) -> Result<Common> {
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
        consts.push(ConstView::natural(
            &p.wconst,
            p.width,
            format!("port {}: {}", p.name, p.comment),
        ));
    }

    // State registers and signals.
    let mut regs = Vec::new();
    for r in &d.states {
        let w = format!("W_{}", r.name.to_ascii_uppercase());
        names.claim(&w, "a width constant")?;
        names.claim(&r.name, "a state register")?;
        names.claim(&format!("{}_next", r.name), "a next-state value")?;
        consts.push(ConstView::natural(
            &w,
            r.format.word,
            format!("state {} {}: {}", r.name, r.format, r.note),
        ));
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
        consts.push(ConstView::natural(
            &w,
            r.format.word,
            format!("signal {} {}: {}", r.name, r.format, r.note),
        ));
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

    let coefs = coef_consts(d, plan, names, &mut consts)?;
    Ok(Common {
        inputs,
        outputs,
        consts,
        signals,
        regs,
        coefs,
    })
}

/// The coefficient constants: signed (an unsigned coefficient gets one zero bit on top).
/// Returns each one's name and width.
fn coef_consts(
    d: &Design,
    plan: &Plan,
    names: &mut Names,
    consts: &mut Vec<ConstView>,
) -> Result<Vec<(String, u32)>> {
    let mut coefs = Vec::new();
    for (c, &width) in d.coefficients.iter().zip(&plan.coef_bits) {
        let cname = c.name.to_ascii_uppercase();
        let w = format!("W_{cname}");
        names.claim(&cname, "a coefficient")?;
        names.claim(&w, "a width constant")?;
        let ext = if c.format.signed {
            String::new()
        } else {
            " (+1 zero bit: unsigned)".to_string()
        };
        consts.push(ConstView::natural(
            &w,
            width,
            format!("coefficient {} {}{ext}", c.name, c.format),
        ));
        consts.push(ConstView::new(
            &cname,
            format!("signed({w} - 1 downto 0)"),
            signed_literal(i128::from(c.raw), width),
            format!(
                "{} = {} * 2^{} = {:e} (wanted {:e})",
                c.name,
                c.raw,
                -c.format.frac,
                c.quantized_value(),
                c.value
            ),
        ));
        coefs.push((cname, width));
    }
    Ok(coefs)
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
    sp: &SumPlan,
    names: &mut Names,
    consts: &mut Vec<ConstView>,
) -> Result<AccNames> {
    let (stem, cstem, next) = target_names(d, sp.target);
    let acc = format!("acc_{stem}");
    let wacc = format!("W_ACC_{cstem}");
    names.claim(&acc, "an accumulator")?;
    names.claim(&wacc, "a width constant")?;
    consts.push(ConstView::natural(
        &wacc,
        sp.acc_width,
        format!(
            "accumulator of {stem}, LSB 2^-{}: {}",
            sp.acc_frac, d.sums[sp.index].note
        ),
    ));
    Ok(AccNames {
        stem,
        cstem,
        next,
        acc,
        wacc,
    })
}

/// The heading comment lines of a sum.
fn sum_comments(d: &Design, sp: &SumPlan, stem: &str) -> Vec<String> {
    let sum = &d.sums[sp.index];
    let mut comments = vec![format!(
        "{stem} ({}) = {} of {} term(s), {:?} rounding, {:?} overflow",
        sp.target_format,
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

/// The shift step of a quantizer: the `q_` value's right-hand side and why.
fn quant_shift(
    d: &Design,
    sp: &SumPlan,
    n: &AccNames,
    wq: &str,
    names: &mut Names,
    consts: &mut Vec<ConstView>,
) -> Result<(String, String)> {
    let (stem, cstem, acc, wacc) = (&n.stem, &n.cstem, &n.acc, &n.wacc);
    let dropped = sp.quant.dropped;
    Ok(match sp.quant.step {
        QuantStep::Right { by, half } => {
            let sum_expr = match half {
                Some(h) => {
                    let half = format!("HALF_{cstem}");
                    names.claim(&half, "a rounding constant")?;
                    consts.push(ConstView::new(
                        &half,
                        format!("signed({wacc} - 1 downto 0)"),
                        signed_literal(h, sp.acc_width),
                        format!(
                            "2^{}: half an LSB of {stem}, round half up (the bound includes it)",
                            dropped - 1
                        ),
                    ));
                    format!("{acc} + {half}")
                }
                None => acc.clone(),
            };
            (
                format!("shift_right({sum_expr}, {by})"),
                format!(
                    "drops {dropped} bit(s) ({:?}): arithmetic shift right",
                    d.sums[sp.index].rounding
                ),
            )
        }
        QuantStep::Left { by, exact } => (
            format!("shift_left(resize({acc}, {wq}), {by})"),
            format!("exact left shift by {exact}{}", sp.quant.step.cap_note()),
        ),
        QuantStep::Exact => (
            format!("resize({acc}, {wq})"),
            "exact left shift by 0".to_string(),
        ),
    })
}

fn quantizer(
    d: &Design,
    sp: &SumPlan,
    n: &AccNames,
    names: &mut Names,
    consts: &mut Vec<ConstView>,
) -> Result<QuantView> {
    let tf = sp.target_format;
    let (stem, cstem) = (&n.stem, &n.cstem);
    let q = format!("q_{stem}");
    let wq = format!("W_Q_{cstem}");
    names.claim(&q, "a quantized value")?;
    names.claim(&wq, "a width constant")?;
    let (qrhs, why) = quant_shift(d, sp, n, &wq, names, consts)?;
    let wq_val = sp.quant.width;
    consts.push(ConstView::natural(
        &wq,
        wq_val,
        format!("{stem} before overflow handling: {why}"),
    ));
    let q_decl = SignalView {
        name: q.clone(),
        vtype: format!("signed({wq} - 1 downto 0)"),
        comment: format!("{stem} in LSBs of 2^-{}, before overflow handling", tf.frac),
    };
    let q_assign = AssignView {
        lhs: q.clone(),
        rhs: vec![qrhs],
        pre: Vec::new(),
        post: String::new(),
    };
    let tw = tf.word;
    // The target word of a `W_Q`-bit value: its low bits, or sign-extended when narrower.
    let low = |e: &str| -> String {
        let bits = match sp.quant.fit {
            Fit::Extend { to, .. } => format!("resize({e}, {to})"),
            Fit::Same | Fit::Truncate { .. } => format!("{e}({} downto 0)", tw - 1),
        };
        if tf.signed {
            bits
        } else {
            format!("unsigned({bits})")
        }
    };
    let (orhs, opost) = match sp.quant.overflow {
        OverflowPlan::Wrap => (vec![low(&q)], format!("  -- wrap: low {tw} bits")),
        OverflowPlan::Saturate {
            max,
            min,
            check_max,
            check_min,
            ..
        } => {
            let mut lines = Vec::new();
            for (check, lim, big, cmp, what) in [
                (check_max, max, "MAX", '>', "largest"),
                (check_min, min, "MIN", '<', "smallest"),
            ] {
                if !check {
                    continue;
                }
                let c = format!("{big}_{cstem}");
                names.claim(&c, "a saturation limit")?;
                consts.push(ConstView::new(
                    &c,
                    format!("signed({wq} - 1 downto 0)"),
                    signed_literal(lim, wq_val),
                    format!("{what} code of {tf}"),
                ));
                lines.push(format!("{} when {q} {cmp} {c} else", low(&c)));
            }
            lines.push(low(&q));
            (lines, format!("  -- saturate to {tf}"))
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
    Val {
        expr: if fmt.signed {
            name.clone()
        } else {
            format!("signed('0' & {name})")
        },
        fmt,
        label: name,
    }
}

fn entity_view(d: &Design, plan: &Plan, header: &Header, channels: u32) -> Result<EntityView> {
    let mut names = Names::new(d)?;
    let Common {
        inputs,
        outputs,
        mut consts,
        mut signals,
        mut regs,
        coefs,
    } = common(d, plan, &mut names, false)?;
    let tdm = if channels > 1 {
        for fixed in ["ch", "ready", "take", "clearing", "clr_ch", "CHANNELS"] {
            names.claim(fixed, "a TDM signal")?;
        }
        let mut mems = Vec::new();
        for r in &d.states {
            let mem = format!("{}_mem", r.name);
            names.claim(&mem, "a TDM state memory")?;
            names.claim(&format!("{mem}_t"), "a TDM memory type")?;
            mems.push(MemView {
                state: r.name.clone(),
                vtype: format!(
                    "{}(W_{} - 1 downto 0)",
                    vtype(r.format),
                    r.name.to_ascii_uppercase()
                ),
                next: format!("{}_next", r.name),
                mem,
            });
        }
        regs.drain(..d.states.len()); // the states live in the memories
        Some(TdmView {
            channels,
            ch_w: super::verilog::channel_bits(channels),
            mems,
        })
    } else {
        None
    };
    let mut sums = Vec::new();
    for sp in &plan.sums {
        let n = acc_decl(d, sp, &mut names, &mut consts)?;
        signals.push(SignalView {
            name: n.acc.clone(),
            vtype: format!("signed({} - 1 downto 0)", n.wacc),
            comment: format!("exact sum, LSB 2^-{}", sp.acc_frac),
        });
        let comments = sum_comments(d, sp, &n.stem);
        let mut assigns = Vec::new();
        let acc = acc_assign(d, sp, &n, &coefs, &mut names, &mut signals, &mut assigns)?;
        assigns.push(acc);
        let qv = quantizer(d, sp, &n, &mut names, &mut consts)?;
        signals.push(qv.q_decl);
        assigns.push(qv.q_assign);
        assigns.push(qv.out_assign);
        sums.push(SumView { comments, assigns });
    }
    Ok(EntityView {
        header: header.lines(),
        name: if tdm.is_some() {
            format!("{}_tdm", d.name)
        } else {
            d.name.clone()
        },
        inputs,
        outputs,
        consts,
        signals,
        sums,
        regs,
        latency: d.latency,
        tdm,
    })
}

/// The products of a sum (declared, assigned) and its accumulator's assignment.
fn acc_assign(
    d: &Design,
    sp: &SumPlan,
    n: &AccNames,
    coefs: &[(String, u32)],
    names: &mut Names,
    signals: &mut Vec<SignalView>,
    assigns: &mut Vec<AssignView>,
) -> Result<AssignView> {
    let mut acc_terms = Vec::new();
    let mut acc_pre = Vec::new();
    for t in &sp.terms {
        let v = operand_val(d, t.operand, "in");
        let (expr, label) = match (t.coef, t.product) {
            (Some(ci), pp) => {
                let pp = pp.expect("a term with a coefficient has a product");
                let p = format!("p_{}_{}", n.stem, t.index);
                names.claim(&p, "a product")?;
                signals.push(SignalView {
                    name: p.clone(),
                    vtype: format!("signed({} downto 0)", pp.width - 1),
                    comment: format!(
                        "{} ({}) * {} ({}): exact, {} bits, LSB 2^-{}",
                        d.coefficients[ci].name,
                        d.coefficients[ci].format,
                        v.label,
                        v.fmt,
                        pp.width,
                        t.frac
                    ),
                });
                assigns.push(AssignView {
                    lhs: p.clone(),
                    rhs: vec![format!("{} * {}", coefs[ci].0, v.expr)],
                    pre: Vec::new(),
                    post: String::new(),
                });
                (p.clone(), p)
            }
            (None, _) => (v.expr.clone(), format!("{} (weight 1)", v.label)),
        };
        let resized = format!("resize({expr}, {})", n.wacc);
        if t.align == 0 {
            acc_terms.push(resized);
        } else {
            acc_pre.push(format!(
                "{label}: LSB 2^-{}, shifted left by {} to 2^-{}",
                t.frac, t.align, sp.acc_frac
            ));
            acc_terms.push(format!("shift_left({resized}, {})", t.align));
        }
    }
    let rhs = if acc_terms.is_empty() {
        vec!["(others => '0')".to_string()]
    } else {
        acc_terms
            .into_iter()
            .enumerate()
            .map(|(i, t)| if i == 0 { t } else { format!("  + {t}") })
            .collect()
    };
    Ok(AssignView {
        lhs: n.acc.clone(),
        rhs,
        pre: acc_pre,
        post: String::new(),
    })
}

/// One op issued in a cycle: operand and coefficient loaded into its unit's registers.
struct IssueView {
    /// Comment line.
    comment: String,
    /// Unit register names.
    a: String,
    b: String,
    f1: String,
    v1: String,
    /// `resize(<operand>, W_MACu_A)`.
    a_expr: String,
    /// The coefficient at register width.
    b_expr: String,
    /// Shift index register, index and width constant (several shifts).
    sel: Option<(String, usize, String)>,
    /// `'1'` or `'0'`.
    first: char,
}

/// One sum written in a cycle: read from its unit's accumulator, quantized, stored.
struct WriteView {
    /// Comment lines.
    comments: Vec<String>,
    /// The sum's accumulator variable, the unit's accumulator and the width constant.
    acc: String,
    unit_acc: String,
    wacc: String,
    /// The quantizer's `q_` variable assignment and the overflow step.
    q: AssignView,
    out: AssignView,
}

/// One `when` arm of the folded process's step decode: the ops issued and the sums
/// written in that cycle.
struct CycleView {
    /// The cycle (value of `step`).
    step: u32,
    issues: Vec<IssueView>,
    writes: Vec<WriteView>,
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
    /// Registers reset to zero: `(name, is a single bit)`.
    reset: Vec<(String, bool)>,
    /// The shared units (their pipeline statements are in the template).
    units: Vec<UnitNames>,
    /// The step decode.
    cycles: Vec<CycleView>,
    /// Registers loaded from their shadows at the end of the sample.
    regs: Vec<RegView>,
    /// Input registers loaded at an accepting edge: `(register, port)`.
    latch: Vec<(String, String)>,
    latency: u32,
    clocks: u32,
    n_units: usize,
}

/// The names of one shared unit's registers and its shifts.
struct UnitNames {
    u: usize,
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
    /// One shift: `Some(None)` when it is zero, `Some(Some(s))` otherwise.
    single: Option<Option<u32>>,
    /// `(when label, shift or None when zero)` of the shift case (several shifts).
    shift_arms: Vec<(String, Option<u32>)>,
}

/// Registers reset to zero: `(name, is a single bit)`.
type Resets = Vec<(String, bool)>;

/// The control constants and signals, the input registers, the reset list and the latch
/// of the folded architecture.
fn folded_control(
    d: &Design,
    f: &FoldPlan,
    names: &mut Names,
    c: &mut Common,
) -> Result<(Resets, Vec<(String, String)>)> {
    for id in ["ready", "busy", "step", "W_STEP", "LAST", "fold"] {
        names.claim(
            id,
            "a control signal or constant of the folded architecture",
        )?;
    }
    c.consts.push(ConstView::natural(
        "W_STEP",
        f.step_bits,
        format!("step counts the {} cycles of a sample", f.cycles),
    ));
    c.consts.push(ConstView::new(
        "LAST",
        "unsigned(W_STEP - 1 downto 0)",
        format!("to_unsigned({}, W_STEP)", f.cycles - 1),
        "the last cycle: commit, ready for the next sample".into(),
    ));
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
        ("busy".to_string(), true),
        ("step".to_string(), false),
        ("valid".to_string(), true),
    ];
    let mut latch = Vec::new();
    for (p, port) in c.inputs.iter().zip(&d.inputs) {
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
        reset.push((r.clone(), false));
        latch.push((r, p.name.clone()));
    }
    for r in &c.regs {
        reset.push((r.name.clone(), false));
        reset.push((r.next.clone(), false));
    }
    for r in &d.signals {
        reset.push((r.name.clone(), false));
    }
    c.signals.splice(0..0, ctrl);
    Ok((reset, latch))
}

/// Claims a unit's names, declares its constants, registers and variable.
fn unit_names(
    m: &UnitPlan,
    names: &mut Names,
    c: &mut Common,
    vars: &mut Vec<SignalView>,
    reset: &mut Vec<(String, bool)>,
) -> Result<UnitNames> {
    let u = m.index;
    let id = |s: &str| format!("mac{u}_{s}");
    let cid = |s: &str| format!("W_MAC{u}_{s}");
    let multi = m.shifts.len() > 1;
    let un = UnitNames {
        u,
        a: id("a"),
        b: id("b"),
        p: id("p"),
        acc: id("acc"),
        v1: id("v1"),
        v2: id("v2"),
        f1: id("first1"),
        f2: id("first2"),
        sh: multi.then(|| (id("sh1"), id("sh2"))),
        t: id("t"),
        wa: cid("A"),
        wb: cid("B"),
        wacc: cid("ACC"),
        wsh: cid("SH"),
        single: (!multi).then(|| m.shifts.first().copied().filter(|&s| s > 0)),
        shift_arms: m
            .shifts
            .iter()
            .enumerate()
            .map(|(k, &s)| {
                let label = if k + 1 == m.shifts.len() {
                    "others".to_string()
                } else {
                    k.to_string()
                };
                (label, (s > 0).then_some(s))
            })
            .collect(),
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
    unit_consts(m, &un, &wp, &mut c.consts);
    if let Some((s1, s2)) = &un.sh {
        names.claim(s1, "a register of a shared unit")?;
        names.claim(s2, "a register of a shared unit")?;
        names.claim(&un.wsh, "a width constant")?;
        c.consts.push(ConstView::natural(
            &un.wsh,
            m.shift_bits,
            format!(
                "unit {u} shift index into its {} distinct shifts ({})",
                m.shifts.len(),
                m.shifts
                    .iter()
                    .map(u32::to_string)
                    .collect::<Vec<_>>()
                    .join(", ")
            ),
        ));
    }
    for (name, vt, comment) in unit_registers(&un, &wp) {
        // Reset policy (docs/FIXED_POINT.md, the same in Verilog): only the valid flags of
        // a unit's pipeline are reset; its data registers are read only behind them.
        if name == un.v1 || name == un.v2 {
            reset.push((name.clone(), true));
        }
        c.signals.push(SignalView {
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
    Ok(un)
}

/// The width constants of a unit.
fn unit_consts(m: &UnitPlan, un: &UnitNames, wp: &str, consts: &mut Vec<ConstView>) {
    let u = m.index;
    consts.push(ConstView::natural(
        &un.wa,
        m.operand_width,
        format!(
            "unit {u} operand register: its widest operand, two's complement (an unsigned one +1 bit)"
        ),
    ));
    consts.push(ConstView::natural(
        &un.wb,
        m.coef_width,
        format!(
            "unit {u} coefficient register: its widest coefficient, two's complement (weight one: 2 bits)"
        ),
    ));
    consts.push(ConstView::natural(
        wp,
        m.product_width,
        format!("unit {u} product a * b: exact, {} + {} bits", un.wa, un.wb),
    ));
    consts.push(ConstView::natural(
        &un.wacc,
        m.acc_width,
        format!(
            "unit {u} accumulator: its widest sum's accumulator; every partial sum fits, so wrapping is exact"
        ),
    ));
}

/// A unit's registers: (name, type, comment).
fn unit_registers(un: &UnitNames, wp: &str) -> Vec<(String, String, String)> {
    let bit = || "std_logic".to_string();
    let mut regs = vec![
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
        (un.v1.clone(), bit(), "a and b hold an op".to_string()),
        (
            un.f1.clone(),
            bit(),
            "that op is the first of its sum".to_string(),
        ),
    ];
    let sh_type = format!("unsigned({} - 1 downto 0)", un.wsh);
    if let Some((s1, _)) = &un.sh {
        regs.push((s1.clone(), sh_type.clone(), "its shift (index)".to_string()));
    }
    regs.push((
        un.p.clone(),
        format!("signed({wp} - 1 downto 0)"),
        "product a * b of the op issued two cycles ago".into(),
    ));
    regs.push((un.v2.clone(), bit(), "p holds an op".into()));
    regs.push((
        un.f2.clone(),
        bit(),
        "p's op is the first of its sum".into(),
    ));
    if let Some((_, s2)) = &un.sh {
        regs.push((s2.clone(), sh_type, "p's shift (index)".into()));
    }
    regs.push((
        un.acc.clone(),
        format!("signed({} - 1 downto 0)", un.wacc),
        "accumulator: the sum being computed, at its LSB".into(),
    ));
    regs
}

/// The decode of one op.
fn issue_view(d: &Design, op: &OpPlan, un: &UnitNames, coefs: &[(String, u32)]) -> IssueView {
    let sum = &d.sums[op.sum];
    let v = operand_val(d, op.operand, "in_r");
    let (b_expr, coef_label) = match op.coef {
        Some(ci) => (
            format!("resize({}, {})", coefs[ci].0, un.wb),
            format!(
                "{} ({})",
                d.coefficients[ci].name, d.coefficients[ci].format
            ),
        ),
        None => (format!("to_signed(1, {})", un.wb), "1 (weight one)".into()),
    };
    IssueView {
        comment: format!(
            "unit {}: term {} of {}: {coef_label} * {} ({}), shift {}{}",
            un.u,
            op.term,
            target_names(d, sum.target).0,
            v.label,
            v.fmt,
            op.shift,
            if op.first { ", first" } else { "" }
        ),
        a: un.a.clone(),
        b: un.b.clone(),
        f1: un.f1.clone(),
        v1: un.v1.clone(),
        a_expr: format!("resize({}, {})", v.expr, un.wa),
        b_expr,
        sel: un
            .sh
            .as_ref()
            .map(|(s1, _)| (s1.clone(), op.shift_index, un.wsh.clone())),
        first: if op.first { '1' } else { '0' },
    }
}

/// The write of one sum: its accumulator constant and variable, its quantizer.
fn write_view(
    d: &Design,
    plan: &Plan,
    w: &WritePlan,
    un: &UnitNames,
    names: &mut Names,
    consts: &mut Vec<ConstView>,
    vars: &mut Vec<SignalView>,
) -> Result<WriteView> {
    let sp = &plan.sums[w.sum];
    let n = acc_decl(d, sp, names, consts)?;
    let qv = quantizer(d, sp, &n, names, consts)?;
    vars.push(SignalView {
        name: n.acc.clone(),
        vtype: format!("signed({} - 1 downto 0)", n.wacc),
        comment: format!(
            "exact sum, LSB 2^-{}: the low bits of {}'s accumulator",
            sp.acc_frac, un.acc
        ),
    });
    vars.push(qv.q_decl);
    let mut comments = sum_comments(d, sp, &n.stem);
    comments.push(format!(
        "written from unit {}'s accumulator (last op 3 cycles ago)",
        w.unit
    ));
    Ok(WriteView {
        comments,
        acc: n.acc,
        unit_acc: un.acc.clone(),
        wacc: n.wacc,
        q: qv.q_assign,
        out: qv.out_assign,
    })
}

fn folded_view(d: &Design, plan: &Plan, f: &FoldPlan, header: &Header) -> Result<FoldedView> {
    let mut names = Names::new(d)?;
    let mut c = common(d, plan, &mut names, true)?;
    let (mut reset, latch) = folded_control(d, f, &mut names, &mut c)?;
    let mut vars = Vec::new();
    let mut units = Vec::new();
    let mut summary = Vec::new();
    for m in &f.units {
        let un = unit_names(m, &mut names, &mut c, &mut vars, &mut reset)?;
        let sums_on: Vec<String> = m
            .sums
            .iter()
            .map(|&s| target_names(d, d.sums[s].target).0)
            .collect();
        summary.push(format!(
            "unit {}: {} op(s) in cycles {}..{}, sums {}",
            m.index,
            m.ops.len(),
            m.ops.first().map_or(0, |o| o.cycle),
            m.ops.last().map_or(0, |o| o.cycle),
            sums_on.join(", ")
        ));
        units.push(un);
    }
    let mut arms: Vec<CycleView> = (0..f.cycles)
        .map(|step| CycleView {
            step,
            issues: Vec::new(),
            writes: Vec::new(),
        })
        .collect();
    let mut ops: Vec<&OpPlan> = f.units.iter().flat_map(|u| &u.ops).collect();
    ops.sort_by_key(|o| o.order);
    for op in ops {
        let un = &units[op.unit];
        arms[op.cycle as usize]
            .issues
            .push(issue_view(d, op, un, &c.coefs));
    }
    for w in &f.writes {
        let un = &units[w.unit];
        let wv = write_view(d, plan, w, un, &mut names, &mut c.consts, &mut vars)?;
        arms[w.cycle as usize].writes.push(wv);
    }
    if !f.zero_sums.is_empty() {
        let zero: Vec<String> = f
            .zero_sums
            .iter()
            .map(|&s| {
                let (stem, _, next) = target_names(d, d.sums[s].target);
                if next == stem {
                    stem
                } else {
                    next
                }
            })
            .collect();
        summary.push(format!(
            "constant zero (no nonzero term, never written, reset value): {}",
            zero.join(", ")
        ));
    }
    Ok(FoldedView {
        header: header.lines(),
        name: d.name.clone(),
        inputs: c.inputs,
        outputs: c.outputs,
        summary,
        consts: c.consts,
        signals: c.signals,
        vars,
        reset,
        units,
        cycles: arms
            .into_iter()
            .filter(|a| !a.issues.is_empty() || !a.writes.is_empty())
            .collect(),
        regs: c.regs,
        latch,
        latency: d.latency,
        clocks: f.cycles,
        n_units: f.units.len(),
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
            TbInView {
                vtype: format!("{}({} downto 0)", vtype(p.format), w - 1),
                comma: i > 0,
                wide,
                var_type: format!("signed({w} downto 0)"),
                var,
                base: vtype(p.format),
                signed: p.format.signed,
                width: w,
                msb: w - 1,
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
            TbOutView {
                vtype: format!("{}({} downto 0)", vtype(p.format), p.format.word - 1),
                comma: i > 0,
                fits: fits_integer(p.format),
                signed: p.format.signed,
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
