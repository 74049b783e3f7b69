//! The folded Verilog module: the design's products time-multiplexed on the shared
//! multiply-accumulate units of its schedule (timing: `qforge_model::schedule`; every
//! width and shift: the [`FoldPlan`]).
//!
//! Per unit: a combinational decode of the step counter selects the operand and the
//! coefficient of the op issued in this cycle; operand/coefficient, product and accumulator
//! are registers (so synthesis can pack them into a DSP block with its pipeline registers);
//! the product is shifted into the accumulator LSB of its sum through a small mux of the
//! unit's distinct shifts. Each sum has its own quantizer reading its unit's accumulator in
//! its write cycle; signals are registers, states and outputs have shadow registers that are
//! committed together in the last cycle, when `valid` rises. The datapath registers (operand,
//! coefficient, product, accumulator) are not reset: after reset none is read before it is
//! written (their valid flags are reset), so the outputs are those of a full reset.

use super::{
    control_ports, extend, lit, one_line, quantizer, range, value, vty, Assign, Decl, Names, Param,
    PortView, QuantIn, Val, Vals,
};
use crate::emit::plan::{Fit, FoldPlan, OpPlan, Plan, UnitPlan, WritePlan};
use crate::emit::Header;
use crate::error::Result;
use askama::Template;
use qforge_model::{Design, Target};
use std::collections::{BTreeMap, HashSet};

/// The registers and wires of one shared unit (the template writes their statements).
struct UnitView {
    /// Heading comment.
    heading: String,
    /// Width localparams.
    params: Vec<Param>,
    w_o: String,
    w_c: String,
    w_p: String,
    w_a: String,
    issue: String,
    opnd: String,
    coef: String,
    first: String,
    a: String,
    b: String,
    v1: String,
    f1: String,
    pr: String,
    v2: String,
    f2: String,
    acc: String,
    mul: String,
    pext: String,
    psh: String,
    /// The multiplier inputs at product width.
    ae: String,
    be: String,
    /// The product register at accumulator width.
    pe: String,
    /// One shift: the aligned product and its shift.
    single: Option<(String, u32)>,
    /// Several shifts: the index registers and the mux.
    mux: Option<ShiftMux>,
    /// The decode case.
    cases: Vec<CaseView>,
}

/// The mux of a unit's distinct shifts.
struct ShiftMux {
    /// Index registers at issue, input and product stage.
    sel: String,
    s1: String,
    s2: String,
    /// MSB index of the index registers.
    hi: u32,
    /// Index zero, as a literal.
    zero: String,
    /// The shifts, e.g. `[0, 3]`.
    list: String,
    /// `(select literal, expression)`.
    cases: Vec<(String, String)>,
}

/// One arm of a unit's decode: the op issued in a cycle.
struct CaseView {
    step: String,
    /// Operand and coefficient at register width.
    oe: String,
    ce: String,
    first: bool,
    /// Shift index literal (several shifts).
    sel: Option<String>,
    comment: String,
}

/// A sum's quantizer.
struct QuantView {
    heading: Vec<String>,
    params: Vec<Param>,
    wires: Vec<Decl>,
}

#[derive(Template)]
#[template(path = "verilog/folded.v", escape = "none")]
pub(super) struct FoldedView {
    header: Vec<String>,
    name: String,
    cycles: u32,
    units_n: usize,
    ops_n: usize,
    ports: Vec<PortView>,
    widths: Vec<Param>,
    control: Vec<Param>,
    coefs: Vec<Param>,
    regs: Vec<Decl>,
    units: Vec<UnitView>,
    quants: Vec<QuantView>,
    resets: Vec<Assign>,
    input_loads: Vec<Assign>,
    /// `(step literal, statements)` of the write case.
    writes: Vec<(String, Vec<Assign>)>,
    commits: Vec<Assign>,
    unused: Option<String>,
}

/// The values of the folded module: input registers, outputs and states with their
/// shadows, signal registers. Returns the values and the shadows (outputs, then states).
fn folded_values(
    names: &mut Names,
    d: &Design,
    v: &mut FoldedView,
) -> Result<(Vals, Vec<String>, Vec<String>)> {
    let mut inputs = Vec::new();
    for p in &d.inputs {
        let what = "raw code, taken at the accepting edge";
        let port = super::port(names, p, true, &mut v.widths, &mut v.ports, what)?;
        let r = names.take(format!("{}_r", port.ident))?;
        v.regs.push(Decl::reg(
            vty(p.format, &port.w),
            &r,
            "the accepted sample, held for the whole schedule",
        ));
        v.resets.push(Assign::zero(&r, &port.w));
        v.input_loads.push(Assign::new(&r, port.ident));
        inputs.push(Val {
            ident: r,
            w: port.w,
            format: p.format,
        });
    }
    let mut outputs = Vec::new();
    let mut out_shadows = Vec::new();
    for p in &d.outputs {
        let what = "raw code, held until the next valid";
        let o = super::port(names, p, false, &mut v.widths, &mut v.ports, what)?;
        let sh = names.take(format!("{}_nx", o.ident))?;
        v.regs.push(Decl::reg(
            vty(p.format, &o.w),
            &sh,
            format!(
                "shadow of {}: loaded in its write cycle, committed at the end",
                o.ident
            ),
        ));
        v.resets.push(Assign::zero(&o.ident, &o.w));
        v.resets.push(Assign::zero(&sh, &o.w));
        out_shadows.push(sh);
        outputs.push(o);
    }
    v.ports.push(PortView::bit(
        "output reg ",
        "valid",
        format!(
            "high for one clock, {} clocks after the accepting edge",
            d.latency
        ),
    ));
    v.ports.push(PortView::bit(
        "output wire",
        "ready",
        "high when the next en is accepted (idle, or the schedule's last cycle)",
    ));
    let (states, state_shadows) = folded_registers(names, d, v)?;
    Ok((
        Vals {
            inputs,
            outputs,
            states: states.0,
            signals: states.1,
        },
        out_shadows,
        state_shadows,
    ))
}

type Registers = ((Vec<Val>, Vec<Val>), Vec<String>);

/// The state registers (with their shadows) and the signal registers.
fn folded_registers(names: &mut Names, d: &Design, v: &mut FoldedView) -> Result<Registers> {
    let mut states = Vec::new();
    let mut shadows = Vec::new();
    for r in &d.states {
        let comment = format!("state {} is {}: {}", r.name, r.format, one_line(&r.note));
        let s = value(names, r.name.clone(), r.format, &mut v.widths, comment)?;
        let sh = names.take(format!("{}_nx", s.ident))?;
        v.regs.push(Decl::reg(
            vty(r.format, &s.w),
            &s.ident,
            format!("state {} (this sample's value)", r.format),
        ));
        v.regs.push(Decl::reg(
            vty(r.format, &s.w),
            &sh,
            "its next value, committed at the end of the sample",
        ));
        v.resets.push(Assign::zero(&s.ident, &s.w));
        v.resets.push(Assign::zero(&sh, &s.w));
        shadows.push(sh);
        states.push(s);
    }
    let mut signals = Vec::new();
    for r in &d.signals {
        let comment = format!("signal {} is {}: {}", r.name, r.format, one_line(&r.note));
        let s = value(names, r.name.clone(), r.format, &mut v.widths, comment)?;
        v.regs.push(Decl::reg(
            vty(r.format, &s.w),
            &s.ident,
            "written in its sum's write cycle, read by later ops",
        ));
        v.resets.push(Assign::zero(&s.ident, &s.w));
        signals.push(s);
    }
    Ok(((states, signals), shadows))
}

/// Renders the folded module of a design with a schedule.
pub(super) fn module(d: &Design, plan: &Plan, f: &FoldPlan, header: &Header) -> Result<FoldedView> {
    let mut names = Names(HashSet::new());
    for fixed in [
        "clk",
        "rst",
        "en",
        "valid",
        "ready",
        "unused",
        "busy",
        "step",
        "last_cycle",
        "accept",
        "W_STEP",
        "LAST_STEP",
        "STEP_ONE",
    ] {
        names.take(fixed.to_string())?;
    }
    let step_lit = |c: u32| lit(f.step_bits, c as i128, false);
    let mut v = FoldedView {
        header: header.lines(),
        name: names.take(d.name.clone())?,
        cycles: f.cycles,
        units_n: f.units.len(),
        ops_n: f.units.iter().map(|u| u.ops.len()).sum(),
        ports: control_ports(
            "synchronous, active high: state and outputs to zero, valid low, idle",
            "a rising edge with en and ready high takes one input sample",
        ),
        widths: Vec::new(),
        control: vec![
            Param::int(
                "W_STEP",
                f.step_bits,
                format!("step counter bits: 0..{}", f.cycles - 1),
            ),
            Param::new(
                "[W_STEP-1:0]",
                "LAST_STEP",
                step_lit(f.cycles - 1),
                "the cycle that commits states and outputs".into(),
            ),
            Param::new(
                "[W_STEP-1:0]",
                "STEP_ONE",
                step_lit(1),
                "counter increment".into(),
            ),
        ],
        coefs: Vec::new(),
        regs: Vec::new(),
        units: Vec::new(),
        quants: Vec::new(),
        resets: Vec::new(),
        input_loads: Vec::new(),
        writes: Vec::new(),
        commits: Vec::new(),
        unused: None,
    };
    let (vals, out_shadows, state_shadows) = folded_values(&mut names, d, &mut v)?;
    let shadows = (out_shadows, state_shadows);

    // Coefficients the schedule uses.
    let mut coef_ids: BTreeMap<usize, String> = BTreeMap::new();
    for &c in &f.coefs {
        let p = super::coef_param(&mut names, &d.coefficients[c])?;
        coef_ids.insert(c, p.name.clone());
        v.coefs.push(p);
    }
    let key = |p: &Param| format!("localparam {} {} = {};", p.ty, p.name, p.value);
    v.coefs
        .sort_by(|a, b| key(a).cmp(&key(b)).then(a.comment.cmp(&b.comment)));

    let mut dropped: Vec<String> = Vec::new();
    for u in &f.units {
        let uv = unit_view(&mut names, d, u, &vals, &coef_ids, &step_lit, &mut dropped)?;
        v.units.push(uv);
    }
    let mut writes: BTreeMap<u32, Vec<Assign>> = BTreeMap::new();
    for w in &f.writes {
        let (qv, write) = quant_view(&mut names, d, plan, w, &vals, &shadows, &mut dropped)?;
        v.quants.push(qv);
        writes.entry(w.cycle).or_default().push(write);
    }
    v.writes = writes.into_iter().map(|(c, a)| (step_lit(c), a)).collect();
    for (s, sh) in vals.states.iter().zip(&shadows.1) {
        v.commits.push(Assign::new(&s.ident, sh.clone()));
    }
    for (o, sh) in vals.outputs.iter().zip(&shadows.0) {
        v.commits.push(Assign::new(&o.ident, sh.clone()));
    }
    dropped.extend(vals.unread(&f.reads));
    v.unused = (!dropped.is_empty()).then(|| format!("{{1'b0, {}}}", dropped.join(", ")));
    Ok(v)
}

/// The quantizer of a sum written from its unit's accumulator, and its write.
fn quant_view(
    names: &mut Names,
    d: &Design,
    plan: &Plan,
    w: &WritePlan,
    vals: &Vals,
    shadows: &(Vec<String>, Vec<String>),
    dropped: &mut Vec<String>,
) -> Result<(QuantView, Assign)> {
    let sp = &plan.sums[w.sum];
    let t = vals.target(sp.target);
    let dest = match sp.target {
        Target::Output(i) => shadows.0[i].clone(),
        Target::State(i) => shadows.1[i].clone(),
        Target::Signal(_) => t.ident.clone(),
    };
    let tag = t.ident.clone();
    let wp = super::acc_param(names, sp, &tag, false)?;
    let w_acc = wp.name.clone();
    let accw = names.take(format!("acc_{tag}"))?;
    let qid = names.take(format!("{tag}_q"))?;
    let mut params = vec![wp];
    let e = fit(&format!("u{}_acc", w.unit), w.acc_fit, dropped);
    let mut wires = vec![Decl::wire(
        format!("signed {} ", range(&w_acc)),
        &accw,
        e,
        format!(
            "unit {}'s accumulator in cycle {}: the exact sum",
            w.unit, w.cycle
        ),
    )];
    let qi = QuantIn {
        sum: sp,
        tag: &tag,
        acc: &accw,
        w_acc: &w_acc,
        final_id: &qid,
        w_t: &t.w,
    };
    quantizer(names, qi, &mut params, &mut wires, dropped)?;
    let s = &d.sums[w.sum];
    let mut heading = vec![format!(
        "sum {}: {tag} ({}) from unit {}, written in cycle {}",
        w.sum, sp.target_format, w.unit, w.cycle
    )];
    if !s.note.is_empty() {
        heading.push(format!("why: {}", one_line(&s.note)));
    }
    Ok((
        QuantView {
            heading,
            params,
            wires,
        },
        Assign::new(&dest, qid),
    ))
}

/// A signed value of `from` bits at another width (a [`Fit`] of the plan).
fn fit(src: &str, f: Fit, dropped: &mut Vec<String>) -> String {
    match f {
        Fit::Same => src.to_string(),
        Fit::Extend { from, to } | Fit::Truncate { from, to } => {
            extend(src, from, true, to, dropped)
        }
    }
}

/// A value as a two's-complement expression (an unsigned one gets a zero bit on top),
/// fitted to a register.
fn signed_fit(src: &str, signed: bool, f: Fit) -> String {
    let mut none = Vec::new();
    if signed {
        fit(src, f, &mut none)
    } else {
        fit(&format!("{{1'b0, {src}}}"), f, &mut none)
    }
}

/// The width parameters of a unit (operand, coefficient, product, accumulator).
fn unit_params(u: &UnitPlan, [w_o, w_c, w_p, w_a]: [&str; 4]) -> Vec<Param> {
    vec![
        Param::int(
            w_o,
            u.operand_width,
            "the widest operand it multiplies, as a signed value",
        ),
        Param::int(w_c, u.coef_width, "the widest coefficient it multiplies by"),
        Param::int(
            w_p,
            u.product_width,
            format!("exact product: {} + {}", u.operand_width, u.coef_width),
        ),
        Param::int(w_a, u.acc_width, "the widest accumulator among its sums"),
    ]
}

/// The names, decode and shift mux of one shared unit.
fn unit_view(
    names: &mut Names,
    d: &Design,
    u: &UnitPlan,
    vals: &Vals,
    coef_ids: &BTreeMap<usize, String>,
    step_lit: &dyn Fn(u32) -> String,
    dropped: &mut Vec<String>,
) -> Result<UnitView> {
    let i = u.index;
    let (w_o, w_c, w_p, w_a) = (
        names.take(format!("W_U{i}_OPND"))?,
        names.take(format!("W_U{i}_COEF"))?,
        names.take(format!("W_U{i}_PROD"))?,
        names.take(format!("W_U{i}_ACC"))?,
    );
    let mut take = |n: &str| names.take(format!("u{i}_{n}"));
    let (issue, opnd, coef, first) = (take("issue")?, take("opnd")?, take("coef")?, take("first")?);
    let (a, b, v1, f1) = (take("a")?, take("b")?, take("v1")?, take("f1")?);
    let (pr, v2, f2, acc) = (take("p")?, take("v2")?, take("f2")?, take("acc")?);
    let (mul, pext, psh) = (take("mul")?, take("pext")?, take("psh")?);
    let multi = u.shifts.len() > 1;
    let sel = if multi {
        Some((take("shsel")?, take("sh1")?, take("sh2")?))
    } else {
        None
    };
    let params = unit_params(u, [&w_o, &w_c, &w_p, &w_a]);
    let sel_lit = |k: usize| lit(u.shift_bits, k as i128, false);
    let cases = u
        .ops
        .iter()
        .map(|op| {
            case_view(
                d,
                u,
                op,
                vals,
                coef_ids,
                step_lit(op.cycle),
                multi.then(|| sel_lit(op.shift_index)),
            )
        })
        .collect();
    let shift_expr = |sh: u32| {
        if sh == 0 {
            pext.clone()
        } else {
            format!("{pext} << {sh}")
        }
    };
    let mut none = Vec::new();
    let ae = extend(&a, u.operand_width, true, u.product_width, &mut none);
    let be = extend(&b, u.coef_width, true, u.product_width, &mut none);
    let pe = fit(&pr, u.product_fit, dropped);
    let mux = sel.map(|(sel, s1, s2)| ShiftMux {
        sel,
        s1,
        s2,
        hi: u.shift_bits - 1,
        zero: sel_lit(0),
        list: format!("{:?}", u.shifts),
        cases: u
            .shifts
            .iter()
            .enumerate()
            .map(|(k, &sh)| (sel_lit(k), shift_expr(sh)))
            .collect(),
    });
    let single = (!multi).then(|| {
        let sh = u.shifts.first().copied().unwrap_or(0);
        (shift_expr(sh), sh)
    });
    Ok(UnitView {
        heading: format!(
            "unit {i}: shared multiply-accumulate, {} ops per sample, a {} x {} product",
            u.ops.len(),
            u.operand_width,
            u.coef_width
        ),
        params,
        w_o,
        w_c,
        w_p,
        w_a,
        issue,
        opnd,
        coef,
        first,
        a,
        b,
        v1,
        f1,
        pr,
        v2,
        f2,
        acc,
        mul,
        pext,
        psh,
        ae,
        be,
        pe,
        single,
        mux,
        cases,
    })
}

/// The decode arm of one op.
fn case_view(
    d: &Design,
    u: &UnitPlan,
    op: &OpPlan,
    vals: &Vals,
    coef_ids: &BTreeMap<usize, String>,
    step: String,
    sel: Option<String>,
) -> CaseView {
    let src = &vals.operand(op.operand).ident;
    let oe = signed_fit(src, op.operand_format.signed, op.operand_fit);
    let (ce, what) = match op.coef {
        Some(c) => {
            let k = &d.coefficients[c];
            (
                signed_fit(&coef_ids[&c], k.format.signed, op.coef_fit),
                format!("{} * {src}", k.name),
            )
        }
        None => (lit(u.coef_width, 1, true), format!("{src} (weight one)")),
    };
    let target = match d.sums[op.sum].target {
        Target::Output(i) => d.outputs[i].name.clone(),
        Target::State(i) => d.states[i].name.clone(),
        Target::Signal(i) => d.signals[i].name.clone(),
    };
    CaseView {
        step,
        oe,
        ce,
        first: op.first,
        sel,
        comment: format!(
            "sum {} ({target}) term {}: {what}, << {}{}",
            op.sum,
            op.term,
            op.shift,
            if op.first { ", first" } else { "" }
        ),
    }
}
