//! The C backend: `c/<name>.h`, `c/<name>.c` (the library) and `c/<name>_harness.c` (a
//! test harness that replays CSV vectors).
//!
//! The emitted C is C99 with `<stdint.h>` only, no dynamic memory, no float, and no
//! undefined or implementation-defined behaviour for any input:
//! - every product and sum is computed in unsigned arithmetic (wrap-around is defined) of
//!   the accumulator's width class: `uint32_t` for accumulators of at most 32 bits,
//!   `uint64_t` up to 64 bits, and a two-word `qf_i128` (emitted only when a sum needs it)
//!   up to 128 bits. Since the design proves every exact sum fits its accumulator, the
//!   modular result is the exact one; a helper maps it back to signed without UB;
//! - right shifts of negative values are done on the complement (`-((~u) >> s) - 1`), so
//!   they are arithmetic (floor) on any compiler;
//! - wrap and saturate are explicit.
//!
//! Every width class, shift, constant literal and identifier is decided here, in the view;
//! the templates (`templates/c/`) only loop and substitute.

use super::plan::{
    coef_symbol, port_lane, word_lane, AccClass, Lane, OverflowPlan, Plan, QuantStep, SumPlan,
    TermPlan,
};
use super::{Emitted, Header};
use crate::error::{Error, Result};
use askama::Template;
use qforge_model::{Design, Format, Operand, Overflow, Rounding, Target};
use std::path::PathBuf;

/// One port, as the header and the harness see it.
#[derive(Debug, Clone)]
struct PortView {
    /// Port index (spec order).
    index: usize,
    /// Spec name (CSV header).
    name: String,
    /// Format, e.g. `s16.15`.
    format: String,
    /// Local identifier in the step function (`in_<name>`).
    local: String,
    /// Storage type of the local.
    ctype: &'static str,
    /// Smallest code, as a C literal.
    min_lit: String,
    /// Largest code, as a C literal.
    max_lit: String,
}

/// A state register.
#[derive(Debug, Clone)]
struct StateView {
    /// Struct field.
    field: String,
    /// Field type.
    ctype: &'static str,
    /// Local holding the next value.
    next: String,
    /// Comment: format and evidence.
    comment: String,
}

/// A coefficient constant.
#[derive(Debug, Clone)]
struct CoefView {
    /// Identifier (`k_<name>`).
    ident: String,
    /// Type.
    ctype: &'static str,
    /// Raw code literal.
    literal: String,
    /// Comment: format, real value and quantized value.
    comment: String,
}

/// One sum: comment lines, the accumulator declaration, one line per term, the store.
#[derive(Debug, Clone)]
struct SumView {
    comment: Vec<String>,
    /// Accumulator variable and type.
    acc: String,
    acc_ty: &'static str,
    /// Its initial value (the rounding constant).
    acc_init: String,
    /// `Some(k)`: the initial value is `2^k`, half an output LSB.
    half_note: Option<i32>,
    terms: Vec<TermView>,
    /// The store: `[const <ty> ]<dest> = (<cast>)<q>;`.
    store_ty: Option<&'static str>,
    dest: String,
    cast: String,
    q: String,
}

/// Everything the three templates substitute.
#[derive(Debug, Clone)]
struct View {
    header_lines: Vec<String>,
    name: String,
    upper: String,
    n_in: usize,
    n_out: usize,
    port_t: String,
    port_ctype: &'static str,
    port_why: String,
    inputs: Vec<PortView>,
    outputs: Vec<PortView>,
    states: Vec<StateView>,
    /// The struct has no state: a placeholder member (C forbids empty structs).
    no_state: bool,
    coefs: Vec<CoefView>,
    unused_coefs: Vec<String>,
    /// Input locals read by some sum.
    used_inputs: Vec<PortView>,
    sums: Vec<SumView>,
    /// No sum reads an input: `(void)in;`.
    void_in: bool,
    /// Signals no sum reads: `(void)x;`.
    unread_signals: Vec<String>,
    /// Helpers to emit.
    h: HelperFlags,
    realization: String,
}

#[derive(Template)]
#[template(path = "c/filter.h", escape = "none")]
struct HTemplate<'a> {
    v: &'a View,
}

#[derive(Template)]
#[template(path = "c/filter.c", escape = "none")]
struct CTemplate<'a> {
    v: &'a View,
}

#[derive(Template)]
#[template(path = "c/harness.c", escape = "none")]
struct HarnessTemplate<'a> {
    v: &'a View,
}

/// The c files of a design: `c/<name>.h`, `c/<name>.c`, `c/<name>_harness.c`.
pub fn emit(design: &Design, header: &Header) -> Result<Vec<Emitted>> {
    design
        .validate()
        .map_err(|e| Error::Internal(format!("design `{}` is invalid: {e}", design.name)))?;
    emit_planned(design, &Plan::new(design)?, header)
}

/// The C files of a design, from its emit plan.
pub fn emit_planned(design: &Design, plan: &Plan, header: &Header) -> Result<Vec<Emitted>> {
    let design = &plan.named(design); // coefficient names from the plan
    let v = view(design, plan, header)?;
    let render = |r| super::rendered_with_newline(r, "C");
    let h = render(HTemplate { v: &v }.render())?;
    let c = render(CTemplate { v: &v }.render())?;
    let t = render(HarnessTemplate { v: &v }.render())?;
    Ok(vec![
        Emitted {
            path: PathBuf::from(format!("c/{}.h", v.name)),
            contents: h,
        },
        Emitted {
            path: PathBuf::from(format!("c/{}.c", v.name)),
            contents: c,
        },
        Emitted {
            path: PathBuf::from(format!("c/{}_harness.c", v.name)),
            contents: t,
        },
    ])
}

/// C keywords (C99 and later) a register name must not collide with.
const C_KEYWORDS: &[&str] = &[
    "auto", "break", "case", "char", "const", "continue", "default", "do", "double", "else",
    "enum", "extern", "float", "for", "goto", "if", "inline", "int", "long", "register",
    "restrict", "return", "short", "signed", "sizeof", "static", "struct", "switch", "typedef",
    "union", "unsigned", "void", "volatile", "while", "bool", "true", "false", "in", "out", "s",
];

/// A C identifier from a design name: non-alphanumerics become `_`; a leading digit or a
/// keyword gets a `_` prefix/suffix.
fn ident(name: &str) -> String {
    let mut s: String = name
        .chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || c == '_' {
                c
            } else {
                '_'
            }
        })
        .collect();
    if s.is_empty() || s.starts_with(|c: char| c.is_ascii_digit()) {
        s.insert(0, '_');
    }
    if C_KEYWORDS.contains(&s.as_str()) {
        s.push('_');
    }
    s
}

/// The C name of a 32- or 64-bit lane.
fn lane_ctype(l: Lane) -> &'static str {
    if l == Lane::I32 {
        "int32_t"
    } else {
        "int64_t"
    }
}

/// Narrowest signed storage type holding the format (the plan's [`word_lane`]; formats
/// it refuses, unsigned 64-bit, were refused by [`check_design`] before).
fn ctype(f: Format) -> &'static str {
    lane_ctype(word_lane(f).unwrap_or(Lane::I64))
}

/// An `int64_t` literal.
fn lit64(v: i128) -> String {
    if v == i128::from(i64::MIN) {
        "(-INT64_C(9223372036854775807) - 1)".to_string()
    } else {
        format!("INT64_C({v})")
    }
}

/// An `int32_t` literal.
fn lit32(v: i128) -> String {
    if v == i128::from(i32::MIN) {
        "(-INT32_C(2147483647) - 1)".to_string()
    } else {
        format!("INT32_C({v})")
    }
}

/// Literal in the given storage type.
fn lit(ct: &str, v: i128) -> String {
    if ct == "int32_t" {
        lit32(v)
    } else {
        lit64(v)
    }
}

fn unsupported(design: &Design, what: String) -> Error {
    Error::Internal(format!(
        "design `{}`: the C backend cannot emit {what}",
        design.name
    ))
}

fn check_format(design: &Design, what: &str, f: Format) -> Result<()> {
    if !f.signed && f.word >= 64 {
        return Err(unsupported(
            design,
            format!("{what} in format {f}: unsigned 64-bit codes do not fit the model's i64"),
        ));
    }
    Ok(())
}

/// Refuses what C cannot hold: no inputs or outputs, unsigned 64-bit codes.
fn check_design(design: &Design) -> Result<()> {
    if design.inputs.is_empty() || design.outputs.is_empty() {
        return Err(unsupported(
            design,
            "a design without inputs or outputs (C has no zero-length arrays)".into(),
        ));
    }
    for p in design.inputs.iter().chain(&design.outputs) {
        check_format(design, &format!("port `{}`", p.name), p.format)?;
    }
    for r in design.states.iter().chain(&design.signals) {
        check_format(design, &format!("register `{}`", r.name), r.format)?;
    }
    Ok(())
}

/// The port storage type and why (the plan's [`port_lane`]).
fn port_type(design: &Design) -> Result<(&'static str, String)> {
    let p = port_lane(design).ok_or_else(|| {
        unsupported(
            design,
            "ports wider than 64 bits (the model's codes are i64)".into(),
        )
    })?;
    Ok((lane_ctype(p.lane), p.why("int32_t")))
}

/// The coefficient constants (those a nonzero term uses) and the comments of the others.
fn coef_views(design: &Design, plan: &Plan, coef_ident: &[String]) -> (Vec<CoefView>, Vec<String>) {
    let mut coefs = Vec::new();
    let mut unused_coefs = Vec::new();
    for (i, c) in design.coefficients.iter().enumerate() {
        let comment = format!(
            "{} = {:.17e} ({}, exactly {:.17e})",
            c.name,
            c.value,
            c.format,
            c.quantized_value()
        );
        if plan.coef_used[i] {
            let ct = if plan.coef_fits_i32[i] {
                "int32_t"
            } else {
                "int64_t"
            };
            coefs.push(CoefView {
                ident: coef_ident[i].clone(),
                ctype: ct,
                literal: lit(ct, i128::from(c.raw)),
                comment,
            });
        } else {
            unused_coefs.push(format!("{comment}: {}", "no nonzero term uses it"));
        }
    }
    (coefs, unused_coefs)
}

fn port_view(i: usize, p: &qforge_model::Port) -> PortView {
    PortView {
        index: i,
        name: p.name.clone(),
        format: p.format.to_string(),
        local: format!("in_{}", ident(&p.name)),
        ctype: ctype(p.format),
        min_lit: lit64(p.format.min_raw()),
        max_lit: lit64(p.format.max_raw()),
    }
}

fn view(design: &Design, plan: &Plan, header: &Header) -> Result<View> {
    check_design(design)?;
    let name = ident(&design.name);
    let upper = name.to_ascii_uppercase();
    let (port_ctype, port_why) = port_type(design)?;
    let inputs: Vec<PortView> = design
        .inputs
        .iter()
        .enumerate()
        .map(|(i, p)| port_view(i, p))
        .collect();
    let outputs: Vec<PortView> = design
        .outputs
        .iter()
        .enumerate()
        .map(|(i, p)| port_view(i, p))
        .collect();
    let states: Vec<StateView> = design
        .states
        .iter()
        .map(|r| StateView {
            field: ident(&r.name),
            ctype: ctype(r.format),
            next: format!("{}_next", ident(&r.name)),
            comment: if r.note.is_empty() {
                r.format.to_string()
            } else {
                format!("{}: {}", r.format, r.note)
            },
        })
        .collect();
    let signal_ident: Vec<String> = design.signals.iter().map(|r| ident(&r.name)).collect();
    let coef_ident: Vec<String> = design
        .coefficients
        .iter()
        .map(|c| ident(&coef_symbol(&c.name)))
        .collect();
    let (coefs, unused_coefs) = coef_views(design, plan, &coef_ident);
    let mut flags = Helpers::default();
    let sn = SumNames {
        coef_ident: &coef_ident,
        inputs: &inputs,
        states: &states,
        signal_ident: &signal_ident,
    };
    let sums = plan
        .sums
        .iter()
        .map(|sp| sum_view(design, sp, &sn, &mut flags))
        .collect();
    let unread_signals = signal_ident
        .iter()
        .zip(&plan.reads.signals)
        .filter(|(_, &read)| !read)
        .map(|(id, _)| id.clone())
        .collect();
    let used_inputs = inputs
        .iter()
        .zip(&plan.reads.inputs)
        .filter(|(_, &u)| u)
        .map(|(p, _)| p.clone())
        .collect();
    Ok(View {
        header_lines: header.lines(),
        port_t: format!("{name}_port_t"),
        name,
        upper,
        n_in: design.inputs.len(),
        n_out: design.outputs.len(),
        port_ctype,
        port_why,
        inputs,
        outputs,
        no_state: states.is_empty(),
        states,
        coefs,
        unused_coefs,
        used_inputs,
        sums,
        void_in: !plan.reads.inputs.iter().any(|&u| u),
        unread_signals,
        h: HelperFlags::from(&flags),
        realization: design.realization.clone(),
    })
}

/// The helper functions a design calls (clang warns on unused `static inline` functions,
/// so only those are emitted). `call` records a helper and its dependencies and returns
/// its name, so a call and its definition never disagree.
#[derive(Debug, Default)]
struct Helpers {
    used: std::collections::BTreeSet<&'static str>,
}

impl Helpers {
    fn call(&mut self, name: &'static str) -> &'static str {
        let deps: &[&'static str] = match name {
            "qf_wrap_s" => &["qf_s64"],
            "qf_shl_sat64" => &["qf_shl64", "qf_s64"],
            "qf_i128_make" => &["qf_i128"],
            "qf_i128_from" | "qf_i128_shl" | "qf_i128_asr" => &["qf_i128_make"],
            "qf_i128_add" | "qf_i128_lt" => &["qf_i128"],
            "qf_i128_mul" => &["qf_i128", "qf_mul64"],
            "qf_i128_sat" => &["qf_i128_lt", "qf_i128_from", "qf_s64"],
            "qf_i128_shl_sat" => &["qf_i128_lt", "qf_i128_from", "qf_s64", "qf_shl64"],
            _ => &[],
        };
        for d in deps {
            self.call(d);
        }
        self.used.insert(name);
        name
    }

    fn has(&self, name: &str) -> bool {
        self.used.contains(name)
    }
}

/// Which helpers the template emits.
#[derive(Debug, Clone, Default)]
struct HelperFlags {
    mul32: bool,
    s32: bool,
    mul64: bool,
    smul32: bool,
    s64: bool,
    asr64: bool,
    sat64: bool,
    wrap_s: bool,
    wrap_u: bool,
    shl64: bool,
    shl_sat64: bool,
    i128: bool,
    i128_make: bool,
    i128_from: bool,
    i128_add: bool,
    i128_mul: bool,
    i128_shl: bool,
    i128_asr: bool,
    i128_lt: bool,
    i128_sat: bool,
    i128_shl_sat: bool,
}

impl HelperFlags {
    fn from(h: &Helpers) -> HelperFlags {
        HelperFlags {
            mul32: h.has("qf_mul32"),
            s32: h.has("qf_s32"),
            mul64: h.has("qf_mul64"),
            smul32: h.has("qf_smul32"),
            s64: h.has("qf_s64"),
            asr64: h.has("qf_asr64"),
            sat64: h.has("qf_sat64"),
            wrap_s: h.has("qf_wrap_s"),
            wrap_u: h.has("qf_wrap_u"),
            shl64: h.has("qf_shl64"),
            shl_sat64: h.has("qf_shl_sat64"),
            i128: h.has("qf_i128"),
            i128_make: h.has("qf_i128_make"),
            i128_from: h.has("qf_i128_from"),
            i128_add: h.has("qf_i128_add"),
            i128_mul: h.has("qf_i128_mul"),
            i128_shl: h.has("qf_i128_shl"),
            i128_asr: h.has("qf_i128_asr"),
            i128_lt: h.has("qf_i128_lt"),
            i128_sat: h.has("qf_i128_sat"),
            i128_shl_sat: h.has("qf_i128_shl_sat"),
        }
    }
}

fn rounding_name(r: Rounding) -> &'static str {
    match r {
        Rounding::Floor => "floor",
        Rounding::Nearest => "nearest",
    }
}

fn overflow_name(o: Overflow) -> &'static str {
    match o {
        Overflow::Wrap => "wrap",
        Overflow::Saturate => "saturate",
    }
}

/// One term's statement.
#[derive(Debug, Clone)]
enum TermOp {
    /// `acc += <expr>;` (one-word accumulators).
    Add(String),
    /// `acc = <add>(acc, <expr>);` (two-word accumulators).
    Call(&'static str, String),
    /// A term left out (zero coefficient).
    Zero,
}

/// One term of a sum: its statement and why (`C * x (s16.15), << 3`).
#[derive(Debug, Clone)]
struct TermView {
    op: TermOp,
    why: String,
}

/// The names and sources a sum's view needs.
struct SumNames<'a> {
    coef_ident: &'a [String],
    inputs: &'a [PortView],
    states: &'a [StateView],
    signal_ident: &'a [String],
}

/// A sum's accumulator type, the rounding constant and its declaration's initial value.
fn acc_init(sp: &SumPlan, flags: &mut Helpers) -> (&'static str, String, Option<i32>) {
    // Rounding constant 2^(s-1) starts the accumulator (its bound includes it).
    let half: u128 = match sp.quant.step {
        QuantStep::Right { half: Some(h), .. } => h as u128,
        _ => 0,
    };
    let note = (half != 0).then_some(sp.quant.dropped - 1);
    match sp.class {
        AccClass::W32 => ("uint32_t", format!("UINT32_C({half})"), note),
        AccClass::W64 => ("uint64_t", format!("UINT64_C({half})"), note),
        AccClass::W128 => (
            "qf_i128",
            format!(
                "{}(UINT64_C({}), UINT64_C({}))",
                flags.call("qf_i128_make"),
                (half >> 64) as u64,
                half as u64
            ),
            note,
        ),
    }
}

/// The statement adding one (nonzero) term to the accumulator.
fn term_op(
    t: &TermPlan,
    class: AccClass,
    coef: Option<&str>,
    opx: &str,
    flags: &mut Helpers,
) -> TermOp {
    let sh = t.align;
    let shl64 = |e: String| if sh == 0 { e } else { format!("({e} << {sh})") };
    let shl128 = |flags: &mut Helpers, p: String| {
        if sh == 0 {
            p
        } else {
            format!("{}({p}, {sh}u)", flags.call("qf_i128_shl"))
        }
    };
    // Both factors in int32_t: their product is exact in int64_t (one SMULL on a
    // Cortex-M4) instead of a 64 x 64 or two-word multiply.
    match (class, coef) {
        (AccClass::W64, Some(k)) if t.small => {
            let p = format!("(uint64_t){}({k}, {opx})", flags.call("qf_smul32"));
            TermOp::Add(shl64(p))
        }
        (AccClass::W128, Some(k)) if t.small => {
            let p = format!(
                "{}({}({k}, {opx}))",
                flags.call("qf_i128_from"),
                flags.call("qf_smul32")
            );
            let p = shl128(flags, p);
            TermOp::Call(flags.call("qf_i128_add"), p)
        }
        (AccClass::W32 | AccClass::W64, coef) => {
            let u = if class == AccClass::W32 {
                "uint32_t"
            } else {
                "uint64_t"
            };
            match coef {
                Some(k) => {
                    let ks = shl64(format!("({u}){k}"));
                    let mul = flags.call(if class == AccClass::W32 {
                        "qf_mul32"
                    } else {
                        "qf_mul64"
                    });
                    TermOp::Add(format!("{mul}({ks}, ({u}){opx})"))
                }
                None => TermOp::Add(format!("({u}){}", shl64(format!("({u}){opx}")))),
            }
        }
        (AccClass::W128, coef) => {
            let p = match coef {
                Some(k) => format!("{}({k}, {opx})", flags.call("qf_i128_mul")),
                None => format!("{}({opx})", flags.call("qf_i128_from")),
            };
            let p = shl128(flags, p);
            TermOp::Call(flags.call("qf_i128_add"), p)
        }
    }
}

fn sum_view(design: &Design, sp: &SumPlan, n: &SumNames<'_>, flags: &mut Helpers) -> SumView {
    let s = &design.sums[sp.index];
    let tf = sp.target_format;
    let (target_desc, dest, acc) = match sp.target {
        Target::Output(i) => {
            let name = &design.outputs[i].name;
            (
                format!("output {name}"),
                format!("out[{i}]"),
                format!("acc_out_{}", ident(name)),
            )
        }
        Target::State(i) => (
            format!("next state {}", design.states[i].name),
            n.states[i].next.clone(),
            format!("acc_{}", n.states[i].next),
        ),
        Target::Signal(i) => (
            format!("signal {}", design.signals[i].name),
            n.signal_ident[i].clone(),
            format!("acc_{}", n.signal_ident[i]),
        ),
    };
    let mut comment = vec![format!(
        "{target_desc} ({tf}) = {} {} of {} term(s), exact in s{} with LSB 2^-{} ({} accumulator); shift {}",
        rounding_name(s.rounding),
        overflow_name(s.overflow),
        s.terms.len(),
        sp.acc_width,
        sp.acc_frac,
        match sp.class {
            AccClass::W32 => "uint32_t",
            AccClass::W64 => "uint64_t",
            AccClass::W128 => "two-word qf_i128",
        },
        sp.quant.dropped
    )];
    if !s.note.is_empty() {
        comment.push(format!("why: {}", s.note));
    }
    let (acc_ty, acc_init, half_note) = acc_init(sp, flags);
    let mut terms = Vec::new();
    for t in &sp.terms {
        let (opx, opname) = match t.operand {
            Operand::Input(i) => (n.inputs[i].local.clone(), design.inputs[i].name.clone()),
            Operand::State(i) => (
                format!("s->{}", n.states[i].field),
                design.states[i].name.clone(),
            ),
            Operand::Signal(i) => (n.signal_ident[i].clone(), design.signals[i].name.clone()),
        };
        let cname = t
            .coef
            .map_or("1".to_string(), |c| design.coefficients[c].name.clone());
        if t.zero {
            terms.push(TermView {
                op: TermOp::Zero,
                why: format!("{cname} * {opname}: zero coefficient, no term"),
            });
            continue;
        }
        let coef = t.coef.map(|c| n.coef_ident[c].as_str());
        terms.push(TermView {
            op: term_op(t, sp.class, coef, &opx, flags),
            why: format!("{cname} * {opname} ({}), << {}", t.operand_format, t.align),
        });
    }
    let q = quantize_expr(sp, &acc, flags);
    let (store_ty, cast) = match sp.target {
        Target::Output(_) => (None, format!("{}_port_t", ident(&design.name))),
        Target::State(i) => (Some(n.states[i].ctype), n.states[i].ctype.to_string()),
        Target::Signal(i) => {
            let ct = ctype(design.signals[i].format);
            (Some(ct), ct.to_string())
        }
    };
    SumView {
        comment,
        acc,
        acc_ty,
        acc_init,
        half_note,
        terms,
        store_ty,
        dest,
        cast,
        q,
    }
}

/// The quantization of the exact accumulator `acc` (FIXED_POINT.md "quantize").
fn quantize_expr(sp: &SumPlan, acc: &str, flags: &mut Helpers) -> String {
    let tf = sp.target_format;
    let class = sp.class;
    // The exact value as int64_t (narrow classes) or qf_i128.
    let v = match class {
        AccClass::W32 => format!("(int64_t){}({acc})", flags.call("qf_s32")),
        AccClass::W64 => format!("{}({acc})", flags.call("qf_s64")),
        AccClass::W128 => acc.to_string(),
    };
    let wide = class == AccClass::W128;
    let wrap = |flags: &mut Helpers, u: String| {
        let f = flags.call(if tf.signed { "qf_wrap_s" } else { "qf_wrap_u" });
        format!("{f}({u}, {}u)", tf.word)
    };
    // The low word, for wrapping.
    let low = |r: &str| {
        if wide {
            format!("{r}.lo")
        } else {
            format!("(uint64_t){r}")
        }
    };
    let sat = |flags: &mut Helpers, r: &str| {
        format!(
            "{}({r}, {}, {})",
            flags.call(if wide { "qf_i128_sat" } else { "qf_sat64" }),
            lit64(tf.min_raw()),
            lit64(tf.max_raw())
        )
    };
    let saturate = matches!(sp.quant.overflow, OverflowPlan::Saturate { .. });
    match sp.quant.step {
        // right shift (floor; nearest already added its constant)
        QuantStep::Right { by, .. } => {
            let asr = flags.call(if wide { "qf_i128_asr" } else { "qf_asr64" });
            let r = format!("{asr}({v}, {by}u)");
            if saturate {
                sat(flags, &r)
            } else {
                let l = low(&r);
                wrap(flags, l)
            }
        }
        QuantStep::Exact => {
            if saturate {
                sat(flags, &v)
            } else {
                let l = low(&v);
                wrap(flags, l)
            }
        }
        // left shift: exact, then clamp or keep the low bits
        QuantStep::Left { by, .. } => match sp.quant.overflow {
            OverflowPlan::Saturate {
                max,
                min,
                pre_shift,
                ..
            } => {
                let (lt, ht) = pre_shift.expect("a left shift plans its pre-shift limits");
                format!(
                    "{}({v}, {by}u, {}, {}, {}, {})",
                    flags.call(if wide {
                        "qf_i128_shl_sat"
                    } else {
                        "qf_shl_sat64"
                    }),
                    lit64(lt),
                    lit64(ht),
                    lit64(min),
                    lit64(max)
                )
            }
            OverflowPlan::Wrap => {
                let lo = if wide {
                    format!("{}({v}.lo)", flags.call("qf_s64"))
                } else {
                    v.clone()
                };
                let shl = flags.call("qf_shl64");
                wrap(flags, format!("{shl}({lo}, {by}u)"))
            }
        },
    }
}
