//! The Rust backend: `rust/<name>.rs` (a `no_std`-compatible module: only `core`, no
//! allocation, no floating point) and `rust/<name>_harness.rs` (a std test harness that
//! replays CSV vectors and measures samples per second).
//!
//! The module holds the coefficients as `const`s, the state registers in a `Filter`
//! struct and one `step(&mut self, inputs: &[Port; N_IN]) -> [Port; N_OUT]`. Every value is
//! stored in the narrowest signed integer of its format ([`Lane`]); every sum is computed in
//! plain signed arithmetic of its accumulator's lane (`i32`, `i64` or `i128`), which the
//! design proves wide enough for the exact sum and every partial sum (every term's interval
//! contains zero), so no operation overflows: a build with `-C overflow-checks=on` panics
//! if one did. Rust's `>>` on signed integers is arithmetic (floor), so rounding is "add
//! half, shift". A folded design's schedule computes the same sums; software runs them in
//! IR order, as the C backend does, and the result is the same per sample.
//!
//! Behind `#[cfg(feature = "fixed")]` the module offers typed port conversions with the
//! `fixed` crate, when every port's format fits one of its types; without the feature
//! the module has no dependency.
//!
//! Every lane, shift and limit comes from the emit plan ([`Plan`]); this view only names
//! them the Rust way, and the templates (`templates/rust/`) loop and substitute.

use super::plan::{
    coef_symbol, port_lane, Fit, Lane, OverflowPlan, Plan, QuantStep, SumPlan, TermPlan,
};
use super::{Emitted, Header};
use crate::error::{Error, Result};
use askama::Template;
use qforge_model::{Design, Format, Operand, Overflow, Rounding, Target};
use std::path::PathBuf;

/// A port, as the module and the harness see it.
#[derive(Debug, Clone)]
struct PortView {
    /// Port index (spec order).
    index: usize,
    /// Spec name (CSV header).
    name: String,
    /// Format, e.g. `s16.15`.
    format: String,
    /// Local in `step` (`in_<name>`).
    local: String,
    /// Its type (the format's lane).
    ty: &'static str,
    /// Smallest and largest code.
    min: i128,
    max: i128,
    /// The `fixed` type of the port (`FixedI32<U15>`), when the format fits one.
    fixed: Option<String>,
}

/// A state register.
#[derive(Debug, Clone)]
struct StateView {
    field: String,
    ty: &'static str,
    next: String,
    doc: String,
}

/// A coefficient constant.
#[derive(Debug, Clone)]
struct CoefView {
    ident: String,
    ty: &'static str,
    raw: i64,
    doc: String,
}

/// One term's addend, or why there is none.
#[derive(Debug, Clone)]
enum TermKind {
    /// `T::from(k) * T::from(x)` (or, for an `i128` accumulator with factors that fit
    /// `i32`, the product taken in `i64` and widened), shifted left by `.2` when nonzero.
    Product(String, String, u32),
    /// `i128::from(i64::from(k) * i64::from(x))`, shifted.
    Product64(String, String, u32),
    /// `T::from(x)`, shifted.
    Plain(String, u32),
    /// Zero coefficient: left out.
    Zero,
}

#[derive(Debug, Clone)]
struct TermView {
    kind: TermKind,
    /// The first addend of the sum (no leading `+`).
    lead: bool,
    why: String,
}

/// The shift step of a quantizer.
#[derive(Debug, Clone)]
enum ShiftKind {
    /// `acc >> by`.
    Right(u32),
    /// `acc`.
    Exact,
    /// `Q::from(acc) << by` (exact: `Q` holds the shifted width).
    Left(u32),
}

/// Overflow handling into the target's storage type.
#[derive(Debug, Clone)]
enum StoreKind {
    /// Clamp: `Some(limit)` where the value can reach past it.
    Saturate(Option<i128>, Option<i128>),
    /// Keep the low `word` bits: `wrap_s(q as i64, word)` / `wrap_u`.
    WrapSigned(u32),
    WrapUnsigned(u32),
    /// The value fits: a plain conversion.
    Fits,
}

/// One sum.
#[derive(Debug, Clone)]
struct SumView {
    comment: Vec<String>,
    acc: String,
    acc_ty: &'static str,
    /// The rounding constant, when nonzero, and its exponent.
    half: Option<(i128, i32)>,
    terms: Vec<TermView>,
    /// Every term is zero (or there is none) and there is no rounding constant.
    empty: bool,
    q: String,
    q_ty: &'static str,
    shift: ShiftKind,
    shift_why: String,
    store: StoreKind,
    /// `let <dest>: <ty>` (state, signal) or `out[i]` (output).
    let_ty: Option<&'static str>,
    dest: String,
    store_ty: &'static str,
}

/// Everything the templates substitute.
#[derive(Debug, Clone)]
struct View {
    header_lines: Vec<String>,
    name: String,
    realization: String,
    architecture: String,
    n_in: usize,
    n_out: usize,
    port_ty: &'static str,
    port_why: String,
    inputs: Vec<PortView>,
    outputs: Vec<PortView>,
    states: Vec<StateView>,
    coefs: Vec<CoefView>,
    unused_coefs: Vec<String>,
    used_inputs: Vec<PortView>,
    sums: Vec<SumView>,
    void_in: bool,
    unread_signals: Vec<String>,
    wrap_s: bool,
    wrap_u: bool,
    /// The `typenum` fraction types the typed conversions name (`U15`, ...).
    fixed_fracs: Vec<String>,
    /// The `fixed` container types they name (`FixedI32`, ...).
    fixed_types: Vec<String>,
    /// Every port's format fits a `fixed` type.
    fixed_ok: bool,
    /// Why not, when not.
    fixed_why: String,
}

#[derive(Template)]
#[template(path = "rust/filter.rs", escape = "none")]
struct ModuleTemplate<'a> {
    v: &'a View,
}

#[derive(Template)]
#[template(path = "rust/harness.rs", escape = "none")]
struct HarnessTemplate<'a> {
    v: &'a View,
}

/// The Rust files of a design, from its emit plan: `rust/<name>.rs` and
/// `rust/<name>_harness.rs`.
pub fn emit_planned(design: &Design, plan: &Plan, header: &Header) -> Result<Vec<Emitted>> {
    let design = &plan.named(design); // coefficient names from the plan
    let v = view(design, plan, header)?;
    let render = |r| super::rendered_with_newline(r, "Rust");
    let m = render(ModuleTemplate { v: &v }.render())?;
    let h = render(HarnessTemplate { v: &v }.render())?;
    Ok(vec![
        Emitted {
            path: PathBuf::from(format!("rust/{}.rs", v.name)),
            contents: m,
        },
        Emitted {
            path: PathBuf::from(format!("rust/{}_harness.rs", v.name)),
            contents: h,
        },
    ])
}

/// Rust keywords (2021 edition, strict and reserved) and the names the module itself uses.
const KEYWORDS: &[&str] = &[
    "as", "async", "await", "break", "const", "continue", "crate", "dyn", "else", "enum", "extern",
    "false", "fn", "for", "if", "impl", "in", "let", "loop", "match", "mod", "move", "mut", "pub",
    "ref", "return", "self", "static", "struct", "super", "trait", "true", "type", "unsafe", "use",
    "where", "while", "abstract", "become", "box", "do", "final", "macro", "override", "priv",
    "try", "typeof", "unsized", "virtual", "yield", "inputs", "out",
];

/// A snake-case Rust identifier from a design name (non-alphanumerics become `_`, a leading
/// digit or a keyword gets a `_` prefix or suffix).
fn ident(name: &str) -> String {
    let mut s: String = name
        .chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() {
                c.to_ascii_lowercase()
            } else {
                '_'
            }
        })
        .collect();
    if s.is_empty() || s.starts_with(|c: char| c.is_ascii_digit()) {
        s.insert(0, '_');
    }
    if KEYWORDS.contains(&s.as_str()) {
        s.push('_');
    }
    s
}

/// Identifiers for a list of names, made unique by an index suffix where lowercasing made
/// two equal.
fn idents<'a>(names: impl Iterator<Item = &'a str>, f: impl Fn(&str) -> String) -> Vec<String> {
    let mut out: Vec<String> = Vec::new();
    for (i, n) in names.enumerate() {
        let mut id = f(n);
        if out.contains(&id) {
            id = format!("{id}_{i}");
        }
        out.push(id);
    }
    out
}

fn lane_ty(l: Lane) -> &'static str {
    match l {
        Lane::I8 => "i8",
        Lane::I16 => "i16",
        Lane::I32 => "i32",
        Lane::I64 => "i64",
        Lane::I128 => "i128",
    }
}

fn unsupported(design: &Design, what: String) -> Error {
    Error::Internal(format!(
        "design `{}`: the Rust backend cannot emit {what}",
        design.name
    ))
}

/// The lane of a stored value; formats wider than 64 bits are refused (ports and
/// registers are 64-bit codes in the model).
fn storage(design: &Design, what: &str, f: Format) -> Result<Lane> {
    match Lane::of_format(f) {
        Some(l) if l <= Lane::I64 => Ok(l),
        _ => Err(unsupported(
            design,
            format!("{what} in format {f}: its codes do not fit i64"),
        )),
    }
}

/// The `fixed` crate type of a format's raw codes, when one fits: a container of the
/// format's lane with `0 <= frac <= bits` fraction bits.
fn fixed_type(f: Format) -> Option<(String, String)> {
    let lane = if f.signed {
        Lane::of_format(f)?
    } else {
        Lane::for_bits(f.word)?
    };
    if f.frac < 0 || f.frac as u32 > lane.bits() || lane > Lane::I64 {
        return None;
    }
    let container = format!("Fixed{}{}", if f.signed { "I" } else { "U" }, lane.bits());
    Some((container, format!("U{}", f.frac)))
}

fn port_view(design: &Design, i: usize, p: &qforge_model::Port) -> Result<PortView> {
    let lane = storage(design, &format!("port `{}`", p.name), p.format)?;
    Ok(PortView {
        index: i,
        name: p.name.clone(),
        format: p.format.to_string(),
        local: format!("in_{}", ident(&p.name)),
        ty: lane_ty(lane),
        min: p.format.min_raw(),
        max: p.format.max_raw(),
        fixed: fixed_type(p.format).map(|(c, u)| format!("{c}<{u}>")),
    })
}

fn view(design: &Design, plan: &Plan, header: &Header) -> Result<View> {
    if design.inputs.is_empty() || design.outputs.is_empty() {
        return Err(unsupported(
            design,
            "a design without inputs or outputs (the harness reads and writes CSV columns)".into(),
        ));
    }
    let ports_lane = port_lane(design).ok_or_else(|| {
        unsupported(
            design,
            "ports wider than 64 bits (the model's codes are i64)".into(),
        )
    })?;
    let (port, port_why) = (ports_lane.lane, ports_lane.why("32 bits"));
    let ports = |v: &[qforge_model::Port]| -> Result<Vec<PortView>> {
        v.iter()
            .enumerate()
            .map(|(i, p)| port_view(design, i, p))
            .collect()
    };
    let inputs = ports(&design.inputs)?;
    let outputs = ports(&design.outputs)?;
    let state_ident = idents(design.states.iter().map(|r| r.name.as_str()), ident);
    let mut states = Vec::new();
    for (r, field) in design.states.iter().zip(&state_ident) {
        let lane = storage(design, &format!("state `{}`", r.name), r.format)?;
        states.push(StateView {
            next: format!("{field}_next"),
            field: field.clone(),
            ty: lane_ty(lane),
            doc: if r.note.is_empty() {
                r.format.to_string()
            } else {
                format!("{}: {}", r.format, r.note)
            },
        });
    }
    let signal_ident = idents(design.signals.iter().map(|r| r.name.as_str()), |n| {
        format!("sig_{}", ident(n))
    });
    let mut signal_ty = Vec::new();
    for r in &design.signals {
        signal_ty.push(lane_ty(storage(
            design,
            &format!("signal `{}`", r.name),
            r.format,
        )?));
    }
    let coef_ident = idents(design.coefficients.iter().map(|c| c.name.as_str()), |n| {
        ident(&coef_symbol(n)).to_ascii_uppercase()
    });
    let mut coefs = Vec::new();
    let mut unused_coefs = Vec::new();
    for (i, c) in design.coefficients.iter().enumerate() {
        let doc = format!(
            "{} = {:.17e} ({}, exactly {:.17e})",
            c.name,
            c.value,
            c.format,
            c.quantized_value()
        );
        if plan.coef_used[i] {
            coefs.push(CoefView {
                ident: coef_ident[i].clone(),
                ty: lane_ty(Lane::of_value(c.raw.into())),
                raw: c.raw,
                doc,
            });
        } else {
            unused_coefs.push(format!("{doc}: no nonzero term uses it"));
        }
    }
    let names = Names {
        coefs: &coef_ident,
        inputs: &inputs,
        states: &states,
        signals: &signal_ident,
        signal_ty: &signal_ty,
        port_ty: lane_ty(port),
    };
    let sums = plan
        .sums
        .iter()
        .map(|sp| sum_view(design, sp, &names))
        .collect::<Result<Vec<_>>>()?;
    let wrap_s = sums
        .iter()
        .any(|s| matches!(s.store, StoreKind::WrapSigned(_)));
    let wrap_u = sums
        .iter()
        .any(|s| matches!(s.store, StoreKind::WrapUnsigned(_)));
    let mut fixed_ok = true;
    let mut fixed_why = String::new();
    let mut fixed_fracs = Vec::new();
    let mut fixed_types = Vec::new();
    for p in design.inputs.iter().chain(&design.outputs) {
        match fixed_type(p.format) {
            Some((c, u)) => {
                if !fixed_types.contains(&c) {
                    fixed_types.push(c);
                }
                if !fixed_fracs.contains(&u) {
                    fixed_fracs.push(u);
                }
            }
            None if fixed_ok => {
                fixed_ok = false;
                fixed_why = format!(
                    "port `{}` ({}) has no `fixed` type (fraction bits outside 0..=container bits)",
                    p.name, p.format
                );
            }
            None => {}
        }
    }
    fixed_types.sort();
    fixed_fracs.sort_by_key(|u| u[1..].parse::<u32>().unwrap_or(0));
    Ok(View {
        header_lines: header.lines(),
        name: crate_name(design),
        realization: design.realization.clone(),
        architecture: match &design.schedule {
            Some(s) => format!(
                "folded ({} clocks per sample in hardware); the schedule computes the same sums, run here in IR order",
                s.cycles
            ),
            None => "parallel".to_string(),
        },
        n_in: design.inputs.len(),
        n_out: design.outputs.len(),
        port_ty: lane_ty(port),
        port_why,
        used_inputs: inputs
            .iter()
            .zip(&plan.reads.inputs)
            .filter(|(_, &u)| u)
            .map(|(p, _)| p.clone())
            .collect(),
        void_in: !plan.reads.inputs.iter().any(|&u| u),
        inputs,
        outputs,
        states,
        coefs,
        unused_coefs,
        sums,
        unread_signals: signal_ident
            .iter()
            .zip(&plan.reads.signals)
            .filter(|(_, &r)| !r)
            .map(|(s, _)| s.clone())
            .collect(),
        wrap_s,
        wrap_u,
        fixed_fracs,
        fixed_types,
        fixed_ok,
        fixed_why,
    })
}

/// The file stem of a design's Rust files (the design name, non-alphanumerics as `_`, as
/// the C backend's).
pub fn crate_name(design: &Design) -> String {
    design
        .name
        .chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || c == '_' {
                c
            } else {
                '_'
            }
        })
        .collect()
}

/// The identifiers a sum's view needs.
struct Names<'a> {
    coefs: &'a [String],
    inputs: &'a [PortView],
    states: &'a [StateView],
    signals: &'a [String],
    signal_ty: &'a [&'static str],
    port_ty: &'static str,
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

fn term_view(design: &Design, sp: &SumPlan, t: &TermPlan, n: &Names<'_>) -> TermView {
    let (opx, opname) = match t.operand {
        Operand::Input(i) => (n.inputs[i].local.clone(), design.inputs[i].name.clone()),
        Operand::State(i) => (
            format!("self.{}", n.states[i].field),
            design.states[i].name.clone(),
        ),
        Operand::Signal(i) => (n.signals[i].clone(), design.signals[i].name.clone()),
    };
    let cname = t
        .coef
        .map_or("1".to_string(), |c| design.coefficients[c].name.clone());
    if t.zero {
        return TermView {
            kind: TermKind::Zero,
            lead: false,
            why: format!("{cname} * {opname}: zero coefficient, no term"),
        };
    }
    let kind = match t.coef {
        // Both factors fit i32: the product is exact in i64 (one multiply) instead of a
        // 128-bit one.
        Some(c) if t.small && sp.class.lane() == Lane::I128 => {
            TermKind::Product64(n.coefs[c].clone(), opx, t.align)
        }
        Some(c) => TermKind::Product(n.coefs[c].clone(), opx, t.align),
        None => TermKind::Plain(opx, t.align),
    };
    TermView {
        kind,
        lead: false,
        why: format!("{cname} * {opname} ({}), << {}", t.operand_format, t.align),
    }
}

fn sum_view(design: &Design, sp: &SumPlan, n: &Names<'_>) -> Result<SumView> {
    let s = &design.sums[sp.index];
    let tf = sp.target_format;
    let (target_desc, dest, acc, let_ty, store_ty) = match sp.target {
        Target::Output(i) => {
            let name = &design.outputs[i].name;
            (
                format!("output {name}"),
                format!("out[{i}]"),
                format!("acc_out_{}", ident(name)),
                None,
                n.port_ty,
            )
        }
        Target::State(i) => (
            format!("next state {}", design.states[i].name),
            n.states[i].next.clone(),
            format!("acc_{}", n.states[i].next),
            Some(n.states[i].ty),
            n.states[i].ty,
        ),
        Target::Signal(i) => (
            format!("signal {}", design.signals[i].name),
            n.signals[i].clone(),
            format!("acc_{}", n.signals[i]),
            Some(n.signal_ty[i]),
            n.signal_ty[i],
        ),
    };
    let acc_ty = lane_ty(sp.class.lane());
    let mut comment = vec![format!(
        "{target_desc} ({tf}) = {} {} of {} term(s), exact in s{} with LSB 2^-{} ({acc_ty}); shift {}",
        rounding_name(s.rounding),
        overflow_name(s.overflow),
        s.terms.len(),
        sp.acc_width,
        sp.acc_frac,
        sp.quant.dropped
    )];
    if !s.note.is_empty() {
        comment.push(format!("why: {}", s.note));
    }
    let half = match sp.quant.step {
        QuantStep::Right { half: Some(h), .. } => Some((h, sp.quant.dropped - 1)),
        _ => None,
    };
    let mut terms: Vec<TermView> = sp
        .terms
        .iter()
        .map(|t| term_view(design, sp, t, n))
        .collect();
    let mut lead = half.is_none();
    for t in terms
        .iter_mut()
        .filter(|t| !matches!(t.kind, TermKind::Zero))
    {
        t.lead = lead;
        lead = false;
    }
    let empty = lead;
    if sp.quant.width > 128 {
        return Err(unsupported(
            design,
            format!(
                "sum {} whose shifted value needs {} bits (more than i128)",
                sp.index, sp.quant.width
            ),
        ));
    }
    let q_ty = lane_ty(sp.quant.lane());
    let (shift, shift_why) = match sp.quant.step {
        QuantStep::Right { by, half } => (
            ShiftKind::Right(by),
            format!(
                "drop {} fraction bit(s): floor{}",
                sp.quant.dropped,
                if half.is_some() {
                    " after adding half (round half up)"
                } else {
                    ""
                }
            ),
        ),
        QuantStep::Exact => (ShiftKind::Exact, "the LSB is the target's".to_string()),
        QuantStep::Left { by, .. } => (
            ShiftKind::Left(by),
            format!(
                "exact left shift by {}{}",
                -sp.quant.dropped,
                sp.quant.step.cap_note()
            ),
        ),
    };
    let store = match sp.quant.overflow {
        OverflowPlan::Saturate {
            max,
            min,
            check_max,
            check_min,
            ..
        } => StoreKind::Saturate(check_min.then_some(min), check_max.then_some(max)),
        OverflowPlan::Wrap => match sp.quant.fit {
            Fit::Truncate { .. } if tf.signed => StoreKind::WrapSigned(tf.word),
            Fit::Truncate { .. } => StoreKind::WrapUnsigned(tf.word),
            Fit::Same | Fit::Extend { .. } => StoreKind::Fits,
        },
    };
    Ok(SumView {
        comment,
        acc,
        acc_ty,
        half,
        terms,
        empty,
        q: format!("q_{}", dest.replace(['[', ']'], "")),
        q_ty,
        shift,
        shift_why,
        store,
        let_ty,
        dest,
        store_ty,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::path::Path;

    fn bench6_module() -> String {
        let d = qforge_model::bench6::design();
        let header = Header::new(
            &d,
            "cargo test -p qforge-gen --lib bench6_emitted (QFORGE_BLESS=1 rewrites it)",
        );
        let files = emit_planned(&d, &Plan::new(&d).unwrap(), &header).unwrap();
        files[0].contents.clone()
    }

    /// `model/benches/emitted/bench6.rs`, which `cargo bench -p qforge-model` times beside
    /// the hand-written loop, is this backend's output for the benchmark design.
    #[test]
    fn bench6_emitted_is_fresh() {
        let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../model/benches/emitted/bench6.rs");
        let text = bench6_module();
        if std::env::var_os("QFORGE_BLESS").is_some() {
            std::fs::write(&path, &text).unwrap();
        }
        assert!(
            std::fs::read_to_string(&path).ok().as_deref() == Some(text.as_str()),
            "{} is stale: QFORGE_BLESS=1 cargo test -p qforge-gen --lib bench6_emitted",
            path.display()
        );
    }

    /// The `fixed` conversions compile (with the workspace's own build of the crate, next
    /// to this test binary) and `step_fixed` computes what `step` does on raw codes.
    #[test]
    fn fixed_conversions_compile_and_agree_with_step() {
        let deps = std::env::current_exe()
            .unwrap()
            .parent()
            .unwrap()
            .to_path_buf();
        let rlibs: Vec<PathBuf> = std::fs::read_dir(&deps)
            .unwrap()
            .filter_map(|e| e.ok().map(|e| e.path()))
            .filter(|p| {
                p.file_name()
                    .and_then(|n| n.to_str())
                    .is_some_and(|n| n.starts_with("libfixed-") && n.ends_with(".rlib"))
            })
            .collect();
        assert!(
            !rlibs.is_empty(),
            "no libfixed-*.rlib in {}",
            deps.display()
        );
        let tmp = tempfile::tempdir().unwrap();
        std::fs::write(tmp.path().join("bench6.rs"), bench6_module()).unwrap();
        std::fs::write(
            tmp.path().join("main.rs"),
            r#"#[allow(dead_code)]
mod bench6;
use fixed::types::extra::{U15};
use fixed::FixedI16;
fn main() {
    let (mut a, mut b) = (bench6::Filter::new(), bench6::Filter::new());
    let mut s: u32 = 1;
    for _ in 0..10000 {
        s ^= s << 13; s ^= s >> 17; s ^= s << 5;
        let u = [(s & 0xffff) as i16 as i32, (s >> 16) as i16 as i32];
        let y = a.step(&u);
        let x = (FixedI16::<U15>::from_bits(u[0] as i16), FixedI16::<U15>::from_bits(u[1] as i16));
        let z = b.step_fixed(x).expect("in range");
        assert_eq!(z.0.to_bits(), y[0]);
    }
    assert!(bench6::typed::to_raw((FixedI16::<U15>::MIN, FixedI16::<U15>::MAX)).is_some());
    println!("ok");
}
"#,
        )
        .unwrap();
        let exe = tmp.path().join("main");
        let mut errors = Vec::new();
        for rlib in &rlibs {
            let out = std::process::Command::new("rustc")
                .args([
                    "--edition",
                    "2021",
                    "-Dwarnings",
                    "--cfg",
                    "feature=\"fixed\"",
                ])
                .arg("-L")
                .arg(format!("dependency={}", deps.display()))
                .arg("--extern")
                .arg(format!("fixed={}", rlib.display()))
                .arg(tmp.path().join("main.rs"))
                .arg("-o")
                .arg(&exe)
                .output()
                .expect("rustc runs");
            if out.status.success() {
                let run = std::process::Command::new(&exe).output().unwrap();
                assert!(
                    run.status.success() && String::from_utf8_lossy(&run.stdout).trim() == "ok",
                    "{}",
                    String::from_utf8_lossy(&run.stderr)
                );
                return;
            }
            errors.push(String::from_utf8_lossy(&out.stderr).into_owned());
        }
        panic!("no build with the fixed feature:\n{}", errors.join("\n"));
    }
}
