//! The folded Verilog module: the design's products time-multiplexed on the shared
//! multiply-accumulate units of its [`Schedule`] (timing: `qforge_model::schedule`).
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

use super::{extend, lit, one_line, quantizer, range, sgn, Line, Names, Param, PortView, QuantIn};
use crate::emit::Header;
use crate::error::{Error, Result};
use askama::Template;
use qforge_model::{Design, Operand, Schedule, Target};
use std::collections::{BTreeMap, HashSet};

/// One shared unit, rendered.
struct UnitView {
    /// Heading comment.
    heading: String,
    /// Width localparams.
    params: Vec<Param>,
    /// Register declarations.
    regs: Vec<Line>,
    /// Defaults of the decode block.
    defaults: Vec<String>,
    /// `(step literal, assignments, comment)` of the decode case.
    cases: Vec<(String, String, String)>,
    /// Product and shift wires.
    wires: Vec<Line>,
    /// The shift mux (`None` when the unit has one shift).
    shift_mux: Option<ShiftMux>,
    /// Clocked statements (pipeline and accumulator).
    clocked: Vec<String>,
}

/// The mux of a unit's distinct shifts.
struct ShiftMux {
    target: String,
    select: String,
    width: String,
    /// `(select literal, expression)`.
    cases: Vec<(String, String)>,
}

/// A sum's quantizer.
struct QuantView {
    heading: Vec<String>,
    params: Vec<Param>,
    wires: Vec<Line>,
}

#[derive(Template)]
#[template(path = "verilog/folded.v", escape = "none")]
struct FoldedView {
    header: Vec<String>,
    name: String,
    cycles: u32,
    units_n: usize,
    ops_n: usize,
    ports: Vec<PortView>,
    widths: Vec<Param>,
    control: Vec<Param>,
    coefs: Vec<Param>,
    regs: Vec<Line>,
    units: Vec<UnitView>,
    quants: Vec<QuantView>,
    resets: Vec<String>,
    input_loads: Vec<String>,
    /// `(step literal, statements)` of the write case.
    writes: Vec<(String, Vec<String>)>,
    commits: Vec<String>,
    unused: Option<String>,
}

/// Bits of a counter that holds `0..n-1` (at least one).
fn counter_bits(n: u32) -> u32 {
    (32 - n.saturating_sub(1).leading_zeros()).max(1)
}

/// Renders the folded module of a design with a schedule.
pub(super) fn module(d: &Design, s: &Schedule, header: &Header) -> Result<String> {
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
    let name = names.take(d.name.clone())?;
    let up = |s: &str| s.to_ascii_uppercase();
    let w_step = counter_bits(s.cycles);
    let step_lit = |c: u32| lit(w_step, c as i128, false);

    let mut ports = vec![
        PortView {
            decl: "input  wire clk".into(),
            comment: "rising-edge clock".into(),
        },
        PortView {
            decl: "input  wire rst".into(),
            comment: "synchronous, active high: state and outputs to zero, valid low, idle".into(),
        },
        PortView {
            decl: "input  wire en".into(),
            comment: "a rising edge with en and ready high takes one input sample".into(),
        },
    ];
    let mut widths = Vec::new();
    let mut regs = Vec::new();
    let mut resets = Vec::new();
    let mut input_loads = Vec::new();
    let mut in_regs = Vec::new();
    for p in &d.inputs {
        let id = names.take(format!("in_{}", p.name))?;
        let w = names.take(format!("W_{}", up(&id)))?;
        let r = names.take(format!("{id}_r"))?;
        widths.push(Param {
            decl: format!("localparam integer {w} = {};", p.format.word),
            comment: format!("input {} is {}", p.name, p.format),
        });
        ports.push(PortView {
            decl: format!("input  wire {}{} {id}", sgn(p.format), range(&w)),
            comment: format!("{} raw code, taken at the accepting edge", p.format),
        });
        regs.push(Line {
            code: format!("reg  {}{} {r};", sgn(p.format), range(&w)),
            comment: "the accepted sample, held for the whole schedule".into(),
        });
        resets.push(format!("{r} <= {{{w}{{1'b0}}}};"));
        input_loads.push(format!("{r} <= {id};"));
        in_regs.push((r, p.format));
    }
    let mut out_regs = Vec::new();
    for p in &d.outputs {
        let id = names.take(format!("out_{}", p.name))?;
        let w = names.take(format!("W_{}", up(&id)))?;
        let sh = names.take(format!("{id}_nx"))?;
        widths.push(Param {
            decl: format!("localparam integer {w} = {};", p.format.word),
            comment: format!("output {} is {}", p.name, p.format),
        });
        ports.push(PortView {
            decl: format!("output reg  {}{} {id}", sgn(p.format), range(&w)),
            comment: format!("{} raw code, held until the next valid", p.format),
        });
        regs.push(Line {
            code: format!("reg  {}{} {sh};", sgn(p.format), range(&w)),
            comment: format!("shadow of {id}: loaded in its write cycle, committed at the end"),
        });
        resets.push(format!("{id} <= {{{w}{{1'b0}}}};"));
        resets.push(format!("{sh} <= {{{w}{{1'b0}}}};"));
        out_regs.push((id, w, sh));
    }
    ports.push(PortView {
        decl: "output reg  valid".into(),
        comment: format!(
            "high for one clock, {} clocks after the accepting edge",
            d.latency
        ),
    });
    ports.push(PortView {
        decl: "output wire ready".into(),
        comment: "high when the next en is accepted (idle, or the schedule's last cycle)".into(),
    });
    let mut state_regs = Vec::new();
    for r in &d.states {
        let id = names.take(r.name.clone())?;
        let w = names.take(format!("W_{}", up(&id)))?;
        let sh = names.take(format!("{id}_nx"))?;
        widths.push(Param {
            decl: format!("localparam integer {w} = {};", r.format.word),
            comment: format!("state {} is {}: {}", r.name, r.format, one_line(&r.note)),
        });
        regs.push(Line {
            code: format!("reg  {}{} {id};", sgn(r.format), range(&w)),
            comment: format!("state {} (this sample's value)", r.format),
        });
        regs.push(Line {
            code: format!("reg  {}{} {sh};", sgn(r.format), range(&w)),
            comment: "its next value, committed at the end of the sample".into(),
        });
        resets.push(format!("{id} <= {{{w}{{1'b0}}}};"));
        resets.push(format!("{sh} <= {{{w}{{1'b0}}}};"));
        state_regs.push((id, w, sh, r.format));
    }
    let mut sig_regs = Vec::new();
    for r in &d.signals {
        let id = names.take(r.name.clone())?;
        let w = names.take(format!("W_{}", up(&id)))?;
        widths.push(Param {
            decl: format!("localparam integer {w} = {};", r.format.word),
            comment: format!("signal {} is {}: {}", r.name, r.format, one_line(&r.note)),
        });
        regs.push(Line {
            code: format!("reg  {}{} {id};", sgn(r.format), range(&w)),
            comment: "written in its sum's write cycle, read by later ops".into(),
        });
        resets.push(format!("{id} <= {{{w}{{1'b0}}}};"));
        sig_regs.push((id, w, r.format));
    }
    let control = vec![
        Param {
            decl: format!("localparam integer W_STEP = {w_step};"),
            comment: format!("step counter bits: 0..{}", s.cycles - 1),
        },
        Param {
            decl: format!(
                "localparam [W_STEP-1:0] LAST_STEP = {};",
                step_lit(s.cycles - 1)
            ),
            comment: "the cycle that commits states and outputs".into(),
        },
        Param {
            decl: format!("localparam [W_STEP-1:0] STEP_ONE = {};", step_lit(1)),
            comment: "counter increment".into(),
        },
    ];

    // Coefficients the schedule uses.
    let mut coef_ids: BTreeMap<usize, String> = BTreeMap::new();
    let mut coefs = Vec::new();
    for op in &s.ops {
        if let Some(c) = d.sums[op.sum as usize].terms[op.term as usize].coef {
            if coef_ids.contains_key(&c) {
                continue;
            }
            let k = &d.coefficients[c];
            let id = names.take(up(&k.name))?;
            coefs.push(Param {
                decl: format!(
                    "localparam {}[{}:0] {id} = {};",
                    sgn(k.format),
                    k.format.word - 1,
                    lit(k.format.word, k.raw as i128, k.format.signed)
                ),
                comment: format!(
                    "{} = {:e} (target {:e})",
                    k.format,
                    k.quantized_value(),
                    k.value
                ),
            });
            coef_ids.insert(c, id);
        }
    }
    coefs.sort_by(|a, b| a.decl.cmp(&b.decl).then(a.comment.cmp(&b.comment)));

    let mut dropped: Vec<String> = Vec::new();
    let mut read_in = vec![false; d.inputs.len()];
    let mut read_state = vec![false; d.states.len()];
    let mut read_sig = vec![false; d.signals.len()];
    let mut units = Vec::new();
    for (u, unit) in s.units.iter().enumerate() {
        let p = format!("u{u}");
        let (ow, cw, pw, aw) = (
            unit.operand_width,
            unit.coef_width,
            unit.product_width(),
            unit.acc_width,
        );
        let w_o = names.take(format!("W_U{u}_OPND"))?;
        let w_c = names.take(format!("W_U{u}_COEF"))?;
        let w_p = names.take(format!("W_U{u}_PROD"))?;
        let w_a = names.take(format!("W_U{u}_ACC"))?;
        let ops: Vec<_> = s.ops.iter().filter(|o| o.unit as usize == u).collect();
        let mut shifts: Vec<u32> = ops.iter().map(|o| o.shift).collect();
        shifts.sort_unstable();
        shifts.dedup();
        let params = vec![
            Param {
                decl: format!("localparam integer {w_o} = {ow};"),
                comment: "the widest operand it multiplies, as a signed value".into(),
            },
            Param {
                decl: format!("localparam integer {w_c} = {cw};"),
                comment: "the widest coefficient it multiplies by".into(),
            },
            Param {
                decl: format!("localparam integer {w_p} = {pw};"),
                comment: format!("exact product: {ow} + {cw}"),
            },
            Param {
                decl: format!("localparam integer {w_a} = {aw};"),
                comment: "the widest accumulator among its sums".into(),
            },
        ];
        let id = |n: &str| format!("{p}_{n}");
        let mut take = |n: &str| names.take(id(n));
        let (issue, opnd, coef, first) =
            (take("issue")?, take("opnd")?, take("coef")?, take("first")?);
        let (a, b, v1, f1) = (take("a")?, take("b")?, take("v1")?, take("f1")?);
        let (pr, v2, f2, acc) = (take("p")?, take("v2")?, take("f2")?, take("acc")?);
        let (mul, pext, psh) = (take("mul")?, take("pext")?, take("psh")?);
        let sh_bits = counter_bits(shifts.len() as u32);
        let multi = shifts.len() > 1;
        let mut regs_u = vec![
            Line {
                code: format!("reg  {issue};"),
                comment: "an op issues in this cycle".into(),
            },
            Line {
                code: format!("reg  signed {} {opnd};", range(&w_o)),
                comment: "its operand, sign-extended (zero-extended when unsigned)".into(),
            },
            Line {
                code: format!("reg  signed {} {coef};", range(&w_c)),
                comment: "its coefficient, sign-extended".into(),
            },
            Line {
                code: format!("reg  {first};"),
                comment: "first op of its sum: load the accumulator instead of adding".into(),
            },
            Line {
                code: format!("reg  signed {} {a};", range(&w_o)),
                comment: "multiplier input register (operand)".into(),
            },
            Line {
                code: format!("reg  signed {} {b};", range(&w_c)),
                comment: "multiplier input register (coefficient)".into(),
            },
            Line {
                code: format!("reg  {v1}, {f1};"),
                comment: "valid and first flags beside the input registers".into(),
            },
            Line {
                code: format!("reg  signed {} {pr};", range(&w_p)),
                comment: "product register".into(),
            },
            Line {
                code: format!("reg  {v2}, {f2};"),
                comment: "valid and first flags beside the product register".into(),
            },
            Line {
                code: format!("reg  signed {} {acc};", range(&w_a)),
                comment: "accumulator: holds a sum's exact value in its write cycle".into(),
            },
        ];
        let mut defaults = vec![
            format!("{issue} = 1'b0;"),
            format!("{opnd} = {{{w_o}{{1'b0}}}};"),
            format!("{coef} = {{{w_c}{{1'b0}}}};"),
            format!("{first} = 1'b0;"),
        ];
        let (ssel, s1, s2) = if multi {
            let (a0, a1, a2) = (take("shsel")?, take("sh1")?, take("sh2")?);
            regs_u.push(Line {
                code: format!("reg  [{}:0] {a0}, {a1}, {a2};", sh_bits - 1),
                comment: format!(
                    "index of the product's shift among {:?}, at issue, input and product stage",
                    shifts
                ),
            });
            defaults.push(format!("{a0} = {};", lit(sh_bits, 0, false)));
            (a0, a1, a2)
        } else {
            (String::new(), String::new(), String::new())
        };
        let mut cases = Vec::new();
        for op in &ops {
            let sum = &d.sums[op.sum as usize];
            let term = &sum.terms[op.term as usize];
            let (src, fmt) = match term.operand {
                Operand::Input(i) => {
                    read_in[i] = true;
                    (in_regs[i].0.clone(), in_regs[i].1)
                }
                Operand::State(i) => {
                    read_state[i] = true;
                    (state_regs[i].0.clone(), state_regs[i].3)
                }
                Operand::Signal(i) => {
                    read_sig[i] = true;
                    (sig_regs[i].0.clone(), sig_regs[i].2)
                }
            };
            let mut none = Vec::new();
            let oe = if fmt.signed {
                extend(&src, fmt.word, true, ow, &mut none)
            } else {
                extend(
                    &format!("{{1'b0, {src}}}"),
                    fmt.word + 1,
                    true,
                    ow,
                    &mut none,
                )
            };
            let (ce, what) = match term.coef {
                Some(c) => {
                    let k = &d.coefficients[c];
                    let cid = &coef_ids[&c];
                    let e = if k.format.signed {
                        extend(cid, k.format.word, true, cw, &mut none)
                    } else {
                        extend(
                            &format!("{{1'b0, {cid}}}"),
                            k.format.word + 1,
                            true,
                            cw,
                            &mut none,
                        )
                    };
                    (e, format!("{} * {src}", k.name))
                }
                None => (lit(cw, 1, true), format!("{src} (weight one)")),
            };
            let mut asg = format!("{issue} = 1'b1; {opnd} = {oe}; {coef} = {ce};");
            if op.first {
                asg.push_str(&format!(" {first} = 1'b1;"));
            }
            if multi {
                let k = shifts.iter().position(|&x| x == op.shift).expect("listed");
                asg.push_str(&format!(" {ssel} = {};", lit(sh_bits, k as i128, false)));
            }
            let target = match sum.target {
                Target::Output(i) => d.outputs[i].name.clone(),
                Target::State(i) => d.states[i].name.clone(),
                Target::Signal(i) => d.signals[i].name.clone(),
            };
            cases.push((
                step_lit(op.cycle),
                asg,
                format!(
                    "sum {} ({target}) term {}: {what}, << {}{}",
                    op.sum,
                    op.term,
                    op.shift,
                    if op.first { ", first" } else { "" }
                ),
            ));
        }
        let mut none = Vec::new();
        let ae = extend(&a, ow, true, pw, &mut none);
        let be = extend(&b, cw, true, pw, &mut none);
        let mut wires = vec![Line {
            code: format!(
                "wire signed {} {mul} = $signed({ae}) * $signed({be});",
                range(&w_p)
            ),
            comment: "exact product of the input registers".into(),
        }];
        let pe = extend(&pr, pw, true, aw, &mut dropped);
        wires.push(Line {
            code: format!("wire signed {} {pext} = {pe};", range(&w_a)),
            comment:
                "the product at accumulator width (exact: every term fits its sum's accumulator)"
                    .into(),
        });
        let shift_mux = if multi {
            wires.push(Line {
                code: format!("reg  signed {} {psh};", range(&w_a)),
                comment: "the product aligned to its sum's accumulator LSB".into(),
            });
            Some(ShiftMux {
                target: psh.clone(),
                select: s2.clone(),
                width: w_a.clone(),
                cases: shifts
                    .iter()
                    .enumerate()
                    .map(|(k, &sh)| {
                        (
                            lit(sh_bits, k as i128, false),
                            if sh == 0 {
                                pext.clone()
                            } else {
                                format!("{pext} << {sh}")
                            },
                        )
                    })
                    .collect(),
            })
        } else {
            let sh = shifts.first().copied().unwrap_or(0);
            wires.push(Line {
                code: format!(
                    "wire signed {} {psh} = {};",
                    range(&w_a),
                    if sh == 0 {
                        pext.clone()
                    } else {
                        format!("{pext} << {sh}")
                    }
                ),
                comment: format!(
                    "the product aligned to the accumulator LSB: every op shifts by {sh}"
                ),
            });
            None
        };
        let mut clocked = vec![
            format!("{a} <= {opnd};"),
            format!("{b} <= {coef};"),
            format!("{v1} <= {issue} & ~rst;"),
            format!("{f1} <= {first};"),
            format!("{pr} <= {mul};"),
            format!("{v2} <= {v1} & ~rst;"),
            format!("{f2} <= {f1};"),
        ];
        if multi {
            clocked.push(format!("{s1} <= {ssel};"));
            clocked.push(format!("{s2} <= {s1};"));
        }
        clocked.push(format!("if ({v2}) {acc} <= {f2} ? {psh} : {acc} + {psh};"));
        units.push(UnitView {
            heading: format!(
                "unit {u}: shared multiply-accumulate, {} ops per sample, a {ow} x {cw} product",
                ops.len()
            ),
            params,
            regs: regs_u,
            defaults,
            cases,
            wires,
            shift_mux,
            clocked,
        });
    }

    // Quantizers and writes.
    let mut quants = Vec::new();
    let mut writes: BTreeMap<u32, Vec<String>> = BTreeMap::new();
    for w in &s.writes {
        let si = w.sum as usize;
        let sum = &d.sums[si];
        let Some(u) = w.unit else { continue };
        let tf = d.target_format(sum.target).expect("validated");
        let (tag, dest, w_t) = match sum.target {
            Target::Output(i) => (
                out_regs[i].0.clone(),
                out_regs[i].2.clone(),
                out_regs[i].1.clone(),
            ),
            Target::State(i) => (
                state_regs[i].0.clone(),
                state_regs[i].2.clone(),
                state_regs[i].1.clone(),
            ),
            Target::Signal(i) => (
                sig_regs[i].0.clone(),
                sig_regs[i].0.clone(),
                sig_regs[i].1.clone(),
            ),
        };
        let w_acc = names.take(format!("W_ACC_{}", up(&tag)))?;
        let accw = names.take(format!("acc_{tag}"))?;
        let qid = names.take(format!("{tag}_q"))?;
        let mut params = vec![Param {
            decl: format!("localparam integer {w_acc} = {};", sum.acc_width),
            comment: format!(
                "accumulator: the exact sum's interval needs {} bits",
                d.required_acc_width(sum).unwrap_or(sum.acc_width)
            ),
        }];
        let src = format!("u{u}_acc");
        let e = extend(
            &src,
            s.units[u as usize].acc_width,
            true,
            sum.acc_width,
            &mut dropped,
        );
        let mut wires = vec![Line {
            code: format!("wire signed {} {accw} = {e};", range(&w_acc)),
            comment: format!("unit {u}'s accumulator in cycle {}: the exact sum", w.cycle),
        }];
        quantizer(
            &mut names,
            QuantIn {
                sum,
                tf,
                tag: &tag,
                acc: &accw,
                w_acc: &w_acc,
                final_id: &qid,
                w_t: &w_t,
            },
            &mut params,
            &mut wires,
            &mut dropped,
        )?;
        let mut heading = vec![format!(
            "sum {si}: {tag} ({tf}) from unit {u}, written in cycle {}",
            w.cycle
        )];
        if !sum.note.is_empty() {
            heading.push(format!("why: {}", one_line(&sum.note)));
        }
        quants.push(QuantView {
            heading,
            params,
            wires,
        });
        writes
            .entry(w.cycle)
            .or_default()
            .push(format!("{dest} <= {qid};"));
    }
    let writes: Vec<(String, Vec<String>)> =
        writes.into_iter().map(|(c, v)| (step_lit(c), v)).collect();
    let mut commits = Vec::new();
    for (id, _, sh, _) in &state_regs {
        commits.push(format!("{id} <= {sh};"));
    }
    for (id, _, sh) in &out_regs {
        commits.push(format!("{id} <= {sh};"));
    }
    for (i, r) in read_in.iter().enumerate() {
        if !r {
            dropped.push(in_regs[i].0.clone());
        }
    }
    for (i, r) in read_state.iter().enumerate() {
        if !r {
            dropped.push(state_regs[i].0.clone());
        }
    }
    for (i, r) in read_sig.iter().enumerate() {
        if !r {
            dropped.push(sig_regs[i].0.clone());
        }
    }
    let unused = (!dropped.is_empty()).then(|| format!("{{1'b0, {}}}", dropped.join(", ")));
    let view = FoldedView {
        header: header.lines(),
        name,
        cycles: s.cycles,
        units_n: s.units.len(),
        ops_n: s.ops.len(),
        ports,
        widths,
        control,
        coefs,
        regs,
        units,
        quants,
        resets,
        input_loads,
        writes,
        commits,
        unused,
    };
    view.render()
        .map_err(|e| Error::Internal(format!("verilog template: {e}")))
}
