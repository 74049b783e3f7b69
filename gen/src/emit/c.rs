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

use super::{Emitted, Header};
use crate::error::{Error, Result};
use askama::Template;
use qforge_model::{Design, Format, Operand, Overflow, Rounding, Sum, Target};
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
    acc_decl: String,
    terms: Vec<String>,
    store: String,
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
    /// `(void)x;` lines for parameters or signals nothing reads.
    voids: Vec<String>,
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
    let v = view(design, header)?;
    let render = |r: std::result::Result<String, askama::Error>| {
        r.map(|mut s| {
            // askama drops the template's final newline; C wants one.
            s.push('\n');
            s
        })
        .map_err(|e| Error::Internal(format!("C template rendering failed: {e}")))
    };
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

/// Whether every code of the format fits `int32_t`.
fn fits_i32(f: Format) -> bool {
    f.min_raw() >= i128::from(i32::MIN) && f.max_raw() <= i128::from(i32::MAX)
}

/// Narrowest signed storage type holding the format.
fn ctype(f: Format) -> &'static str {
    if fits_i32(f) {
        "int32_t"
    } else {
        "int64_t"
    }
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

/// `floor(a / 2^l)` for `l >= 0`.
fn floor_div_pow2(a: i128, l: u32) -> i128 {
    if l >= 127 {
        if a < 0 {
            -1
        } else {
            0
        }
    } else {
        a >> l
    }
}

/// `ceil(a / 2^l)` for `l >= 0`.
fn ceil_div_pow2(a: i128, l: u32) -> i128 {
    -floor_div_pow2(-a, l)
}

/// The accumulator width class of a sum.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Class {
    W32,
    W64,
    W128,
}

fn unsupported(design: &Design, what: String) -> Error {
    Error::Usage(format!(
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

fn view(design: &Design, header: &Header) -> Result<View> {
    design
        .validate()
        .map_err(|e| Error::Internal(format!("design `{}` is invalid: {e}", design.name)))?;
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
    let name = ident(&design.name);
    let upper = name.to_ascii_uppercase();
    let all_i32 = design
        .inputs
        .iter()
        .chain(&design.outputs)
        .all(|p| fits_i32(p.format));
    let port_ctype = if all_i32 { "int32_t" } else { "int64_t" };
    let port_why = if all_i32 {
        "every port code fits int32_t".to_string()
    } else {
        let wide: Vec<String> = design
            .inputs
            .iter()
            .chain(&design.outputs)
            .filter(|p| !fits_i32(p.format))
            .map(|p| format!("{} is {}", p.name, p.format))
            .collect();
        format!("not every port fits int32_t: {}", wide.join(", "))
    };
    let port_view = |i: usize, p: &qforge_model::Port| PortView {
        index: i,
        name: p.name.clone(),
        format: p.format.to_string(),
        local: format!("in_{}", ident(&p.name)),
        ctype: ctype(p.format),
        min_lit: lit64(p.format.min_raw()),
        max_lit: lit64(p.format.max_raw()),
    };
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

    // Coefficients referenced by a nonzero term.
    let mut coef_used = vec![false; design.coefficients.len()];
    let mut input_used = vec![false; design.inputs.len()];
    let mut signal_read = vec![false; design.signals.len()];
    for s in &design.sums {
        for t in &s.terms {
            if let Some(c) = t.coef {
                if design.coefficients[c].raw == 0 {
                    continue;
                }
                coef_used[c] = true;
            }
            match t.operand {
                Operand::Input(i) => input_used[i] = true,
                Operand::State(_) => {}
                Operand::Signal(k) => signal_read[k] = true,
            }
        }
    }
    let coef_ident: Vec<String> = design
        .coefficients
        .iter()
        .map(|c| format!("k_{}", ident(&c.name)))
        .collect();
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
        if coef_used[i] {
            let ct = if i128::from(c.raw) >= i128::from(i32::MIN)
                && i128::from(c.raw) <= i128::from(i32::MAX)
            {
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

    let mut flags = Helpers::default();
    let mut sums = Vec::with_capacity(design.sums.len());
    for (si, s) in design.sums.iter().enumerate() {
        sums.push(sum_view(
            design,
            si,
            s,
            &coef_ident,
            &inputs,
            &states,
            &signal_ident,
            &mut flags,
        )?);
    }
    let mut voids = Vec::new();
    if !input_used.iter().any(|&u| u) {
        voids.push("(void)in; /* no sum reads an input */".to_string());
    }
    if design.states.is_empty() {
        voids.push("(void)s; /* no state */".to_string());
    }
    for (k, read) in signal_read.iter().enumerate() {
        if !read {
            voids.push(format!(
                "(void){}; /* signal written but read by no sum */",
                signal_ident[k]
            ));
        }
    }
    let used_inputs = inputs
        .iter()
        .zip(&input_used)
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
        voids,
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

#[allow(clippy::too_many_arguments)]
fn sum_view(
    design: &Design,
    si: usize,
    s: &Sum,
    coef_ident: &[String],
    inputs: &[PortView],
    states: &[StateView],
    signal_ident: &[String],
    flags: &mut Helpers,
) -> Result<SumView> {
    let bad = || {
        Error::Internal(format!(
            "design `{}`: sum {si} has a bad index",
            design.name
        ))
    };
    let tf = design.target_format(s.target).ok_or_else(bad)?;
    let (target_desc, dest, acc) = match s.target {
        Target::Output(i) => {
            let n = &design.outputs[i].name;
            (
                format!("output {n}"),
                format!("out[{i}]"),
                format!("acc_out_{}", ident(n)),
            )
        }
        Target::State(i) => (
            format!("next state {}", design.states[i].name),
            states[i].next.clone(),
            format!("acc_{}", states[i].next),
        ),
        Target::Signal(i) => (
            format!("signal {}", design.signals[i].name),
            signal_ident[i].clone(),
            format!("acc_{}", signal_ident[i]),
        ),
    };
    let class = if s.acc_width <= 32 {
        Class::W32
    } else if s.acc_width <= 64 {
        Class::W64
    } else {
        Class::W128
    };
    let shift = s.acc_frac - tf.frac;
    let mut comment = vec![format!(
        "{target_desc} ({tf}) = {} {} of {} term(s), exact in s{} with LSB 2^-{} ({} accumulator); shift {}",
        rounding_name(s.rounding),
        overflow_name(s.overflow),
        s.terms.len(),
        s.acc_width,
        s.acc_frac,
        match class {
            Class::W32 => "uint32_t",
            Class::W64 => "uint64_t",
            Class::W128 => "two-word qf_i128",
        },
        shift
    )];
    if !s.note.is_empty() {
        comment.push(format!("why: {}", s.note));
    }
    // Rounding constant 2^(s-1) starts the accumulator (its bound includes it).
    let half: u128 = if shift > 0 && s.rounding == Rounding::Nearest {
        1u128 << (shift - 1) as u32
    } else {
        0
    };
    let acc_decl = match class {
        Class::W32 => format!("uint32_t {acc} = UINT32_C({half});"),
        Class::W64 => format!("uint64_t {acc} = UINT64_C({half});"),
        Class::W128 => format!(
            "qf_i128 {acc} = {}(UINT64_C({}), UINT64_C({}));",
            flags.call("qf_i128_make"),
            (half >> 64) as u64,
            half as u64
        ),
    };
    let acc_decl = if half != 0 {
        format!("{acc_decl} /* + 2^{}: round half up */", shift - 1)
    } else {
        acc_decl
    };
    let mut terms = Vec::new();
    for t in &s.terms {
        let opf = design.operand_format(t.operand).ok_or_else(bad)?;
        let term_frac = design.term_frac(t).ok_or_else(bad)?;
        let sh = (s.acc_frac - term_frac) as u32;
        let (opx, opname) = match t.operand {
            Operand::Input(i) => (inputs[i].local.clone(), design.inputs[i].name.clone()),
            Operand::State(i) => (
                format!("s->{}", states[i].field),
                design.states[i].name.clone(),
            ),
            Operand::Signal(i) => (signal_ident[i].clone(), design.signals[i].name.clone()),
        };
        let (coef, cname) = match t.coef {
            Some(c) => {
                if design.coefficients[c].raw == 0 {
                    terms.push(format!(
                        "/* {} * {opname}: zero coefficient, no term */",
                        design.coefficients[c].name
                    ));
                    continue;
                }
                (
                    Some(coef_ident[c].clone()),
                    design.coefficients[c].name.clone(),
                )
            }
            None => (None, "1".to_string()),
        };
        let why = format!("/* {cname} * {opname} ({opf}), << {sh} */");
        // Both factors in int32_t: their product is exact in int64_t (one SMULL on a
        // Cortex-M4) instead of a 64 x 64 or two-word multiply.
        let small = fits_i32(opf)
            && t.coef.is_none_or(|c| {
                let r = i128::from(design.coefficients[c].raw);
                r >= i128::from(i32::MIN) && r <= i128::from(i32::MAX)
            });
        let line = match class {
            Class::W64 if small && coef.is_some() => {
                let k = coef.clone().unwrap_or_default();
                let p = format!("(uint64_t){}({k}, {opx})", flags.call("qf_smul32"));
                let p = if sh == 0 { p } else { format!("({p} << {sh})") };
                format!("{acc} += {p}; {why}")
            }
            Class::W128 if small && coef.is_some() => {
                let k = coef.clone().unwrap_or_default();
                let p = format!(
                    "{}({}({k}, {opx}))",
                    flags.call("qf_i128_from"),
                    flags.call("qf_smul32")
                );
                let p = if sh == 0 {
                    p
                } else {
                    format!("{}({p}, {sh}u)", flags.call("qf_i128_shl"))
                };
                let add = flags.call("qf_i128_add");
                format!("{acc} = {add}({acc}, {p}); {why}")
            }
            Class::W32 | Class::W64 => {
                let u = if class == Class::W32 {
                    "uint32_t"
                } else {
                    "uint64_t"
                };
                let shl = |e: String| {
                    if sh == 0 {
                        e
                    } else {
                        format!("({e} << {sh})")
                    }
                };
                match coef {
                    Some(k) => {
                        let ks = shl(format!("({u}){k}"));
                        let mul = flags.call(if class == Class::W32 {
                            "qf_mul32"
                        } else {
                            "qf_mul64"
                        });
                        format!("{acc} += {mul}({ks}, ({u}){opx}); {why}")
                    }
                    None => {
                        let xs = shl(format!("({u}){opx}"));
                        format!("{acc} += ({u}){xs}; {why}")
                    }
                }
            }
            Class::W128 => {
                let p = match coef {
                    Some(k) => format!("{}({k}, {opx})", flags.call("qf_i128_mul")),
                    None => format!("{}({opx})", flags.call("qf_i128_from")),
                };
                let p = if sh == 0 {
                    p
                } else {
                    format!("{}({p}, {sh}u)", flags.call("qf_i128_shl"))
                };
                let add = flags.call("qf_i128_add");
                format!("{acc} = {add}({acc}, {p}); {why}")
            }
        };
        terms.push(line);
    }
    // The exact value as int64_t (narrow classes) and the quantization.
    let v = match class {
        Class::W32 => format!("(int64_t){}({acc})", flags.call("qf_s32")),
        Class::W64 => format!("{}({acc})", flags.call("qf_s64")),
        Class::W128 => acc.clone(),
    };
    let (lo, hi) = (tf.min_raw(), tf.max_raw());
    let wrap = |flags: &mut Helpers, u: String| {
        let f = flags.call(if tf.signed { "qf_wrap_s" } else { "qf_wrap_u" });
        format!("{f}({u}, {}u)", tf.word)
    };
    let q = match (class, shift.cmp(&0), s.overflow) {
        // right shift (floor; nearest already added its constant)
        (Class::W128, std::cmp::Ordering::Greater, o) => {
            let r = format!("{}({v}, {shift}u)", flags.call("qf_i128_asr"));
            match o {
                Overflow::Saturate => format!(
                    "{}({r}, {}, {})",
                    flags.call("qf_i128_sat"),
                    lit64(lo),
                    lit64(hi)
                ),
                Overflow::Wrap => wrap(flags, format!("{r}.lo")),
            }
        }
        (_, std::cmp::Ordering::Greater, o) => {
            let r = format!("{}({v}, {shift}u)", flags.call("qf_asr64"));
            match o {
                Overflow::Saturate => format!(
                    "{}({r}, {}, {})",
                    flags.call("qf_sat64"),
                    lit64(lo),
                    lit64(hi)
                ),
                Overflow::Wrap => wrap(flags, format!("(uint64_t){r}")),
            }
        }
        (Class::W128, std::cmp::Ordering::Equal, o) => match o {
            Overflow::Saturate => format!(
                "{}({v}, {}, {})",
                flags.call("qf_i128_sat"),
                lit64(lo),
                lit64(hi)
            ),
            Overflow::Wrap => wrap(flags, format!("{v}.lo")),
        },
        (_, std::cmp::Ordering::Equal, o) => match o {
            Overflow::Saturate => format!(
                "{}({v}, {}, {})",
                flags.call("qf_sat64"),
                lit64(lo),
                lit64(hi)
            ),
            Overflow::Wrap => wrap(flags, format!("(uint64_t){v}")),
        },
        // left shift by l = -shift: exact, then clamp or keep the low bits
        (c, std::cmp::Ordering::Less, o) => {
            let l = (-shift) as u32;
            match o {
                Overflow::Saturate => {
                    let lt = lit64(ceil_div_pow2(lo, l));
                    let ht = lit64(floor_div_pow2(hi, l));
                    if c == Class::W128 {
                        format!(
                            "{}({v}, {l}u, {lt}, {ht}, {}, {})",
                            flags.call("qf_i128_shl_sat"),
                            lit64(lo),
                            lit64(hi)
                        )
                    } else {
                        format!(
                            "{}({v}, {l}u, {lt}, {ht}, {}, {})",
                            flags.call("qf_shl_sat64"),
                            lit64(lo),
                            lit64(hi)
                        )
                    }
                }
                Overflow::Wrap => {
                    let low = if c == Class::W128 {
                        format!("{}({v}.lo)", flags.call("qf_s64"))
                    } else {
                        v.clone()
                    };
                    let shl = flags.call("qf_shl64");
                    wrap(flags, format!("{shl}({low}, {l}u)"))
                }
            }
        }
    };
    let store = match s.target {
        Target::Output(_) => {
            let pt = format!("{}_port_t", ident(&design.name));
            format!("{dest} = ({pt}){q};")
        }
        Target::State(i) => format!(
            "const {} {dest} = ({}){q};",
            states[i].ctype, states[i].ctype
        ),
        Target::Signal(i) => {
            let ct = ctype(design.signals[i].format);
            format!("const {ct} {dest} = ({ct}){q};")
        }
    };
    Ok(SumView {
        comment,
        acc_decl,
        terms,
        store,
    })
}
