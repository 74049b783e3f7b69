//! Reading a spec: serde into raw structs (unknown fields rejected), then validation into
//! the typed [`Spec`], every error located at its field.

use super::names::check_name;
use super::spans::{json_spans, toml_spans, SpanMap};
use super::{
    Budget, Complex, Covariance, Discretization, Filter, FilterKind, KalmanSpec, NoiseConvention,
    OutputSpec, OverflowPolicy, PortSpec, ResponseKind, ResponseLimit, SourceInfo, Spec,
    StimulusRms, Target, Time,
};
use crate::error::{Diagnostic, Error, Result};
use nalgebra::DMatrix;
use qforge_model::{Format, Rounding};
use serde::de::{Deserializer, SeqAccess, Visitor};
use serde::Deserialize;
use std::collections::BTreeMap;
use std::fmt;
use std::path::Path;

mod misc;
use misc::{RawNoiseModel, RawRational, RawTaps};

/// Filter types this version designs.
const TYPES: &[&str] = &[
    "state_space",
    "transfer_function",
    "zpk",
    "sos",
    "fir",
    "kalman",
    "complementary",
    "inverse",
    "h2_fusion",
    "hinf_fusion",
];
/// Filter types of the schema that this version does not design yet.
const FUSION_TYPES: &[&str] = &[];

/// Relative tolerance of the conjugate-pair and symmetry checks.
const REL_TOL: f64 = 1e-9;

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawSpec {
    version: i64,
    name: String,
    #[serde(default)]
    description: Option<String>,
    sample_rate_hz: f64,
    #[serde(default)]
    input: Vec<RawPort>,
    #[serde(default)]
    output: Vec<RawPort>,
    filter: RawFilter,
    /// Read by its own pass ([`read_budget`]): a budget error never stops a reader that
    /// only needs the filter (`inspect`, `simulate --float`).
    #[serde(default, rename = "budget")]
    _budget: Option<serde::de::IgnoredAny>,
    #[serde(default)]
    target: Option<RawTarget>,
}

/// The `[budget]` table alone (every other top-level key ignored: the strict pass over the
/// whole document checks them).
#[derive(Deserialize)]
struct BudgetPeek {
    budget: Option<RawBudget>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawPort {
    name: String,
    #[serde(default)]
    format: Option<String>,
}

type Rows = Vec<Vec<f64>>;

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawFilter {
    #[serde(rename = "type")]
    kind: String,
    time: Option<String>,
    discretization: Option<String>,
    prewarp_hz: Option<f64>,
    a: Option<Rows>,
    b: Option<Rows>,
    c: Option<Rows>,
    d: Option<Rows>,
    g: Option<Rows>,
    e: Option<Rows>,
    q: Option<RawCov>,
    r: Option<RawCov>,
    noise: Option<String>,
    num: Option<Vec<f64>>,
    den: Option<Vec<f64>>,
    zeros: Option<Rows>,
    poles: Option<Rows>,
    gain: Option<f64>,
    sections: Option<Rows>,
    taps: Option<RawTaps>,
    crossover_hz: Option<f64>,
    method: Option<String>,
    order: Option<i64>,
    transition_hz: Option<f64>,
    model: Option<RawRational>,
    bandwidth_hz: Option<f64>,
    dc: Option<String>,
    variant: Option<String>,
    noise_model: Option<Vec<RawNoiseModel>>,
    weight: Option<super::fusion::RawTf>,
    sensor: Option<Vec<super::fusion::RawSensor>>,
    hankel_tol: Option<f64>,
    fast_modes: Option<String>,
}

impl RawFilter {
    /// The type-specific fields that are present.
    fn present(&self) -> Vec<&'static str> {
        let fields = [
            ("a", self.a.is_some()),
            ("b", self.b.is_some()),
            ("c", self.c.is_some()),
            ("d", self.d.is_some()),
            ("g", self.g.is_some()),
            ("e", self.e.is_some()),
            ("q", self.q.is_some()),
            ("r", self.r.is_some()),
            ("noise", self.noise.is_some()),
            ("num", self.num.is_some()),
            ("den", self.den.is_some()),
            ("zeros", self.zeros.is_some()),
            ("poles", self.poles.is_some()),
            ("gain", self.gain.is_some()),
            ("sections", self.sections.is_some()),
            ("taps", self.taps.is_some()),
            ("crossover_hz", self.crossover_hz.is_some()),
            ("method", self.method.is_some()),
            ("order", self.order.is_some()),
            ("transition_hz", self.transition_hz.is_some()),
            ("model", self.model.is_some()),
            ("bandwidth_hz", self.bandwidth_hz.is_some()),
            ("dc", self.dc.is_some()),
            ("variant", self.variant.is_some()),
            ("noise_model", self.noise_model.is_some()),
            ("weight", self.weight.is_some()),
            ("sensor", self.sensor.is_some()),
            ("hankel_tol", self.hankel_tol.is_some()),
            ("fast_modes", self.fast_modes.is_some()),
        ];
        fields.iter().filter(|(_, p)| *p).map(|(n, _)| *n).collect()
    }
}

/// The type-specific fields of each filter type.
fn fields_of(kind: &str) -> &'static [&'static str] {
    match kind {
        "state_space" => &["a", "b", "c", "d"],
        "transfer_function" => &["num", "den"],
        "zpk" => &["zeros", "poles", "gain"],
        "sos" => &["sections"],
        "fir" => &["taps"],
        "kalman" => &[
            "a",
            "b",
            "c",
            "g",
            "e",
            "q",
            "r",
            "noise",
            "variant",
            "noise_model",
        ],
        "complementary" => &["crossover_hz", "method", "order", "taps", "transition_hz"],
        "inverse" => &["model", "bandwidth_hz", "dc"],
        "h2_fusion" | "hinf_fusion" => &["weight", "sensor", "order", "hankel_tol", "fast_modes"],
        _ => &[],
    }
}

/// A covariance as written: a number or an array of rows.
enum RawCov {
    Scalar(f64),
    Matrix(Rows),
}

impl<'de> Deserialize<'de> for RawCov {
    fn deserialize<D: Deserializer<'de>>(d: D) -> std::result::Result<Self, D::Error> {
        struct V;
        impl<'de> Visitor<'de> for V {
            type Value = RawCov;
            fn expecting(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
                f.write_str("a number (a multiple of the identity) or a matrix (an array of rows)")
            }
            fn visit_f64<E>(self, v: f64) -> std::result::Result<RawCov, E> {
                Ok(RawCov::Scalar(v))
            }
            fn visit_i64<E>(self, v: i64) -> std::result::Result<RawCov, E> {
                Ok(RawCov::Scalar(v as f64))
            }
            fn visit_u64<E>(self, v: u64) -> std::result::Result<RawCov, E> {
                Ok(RawCov::Scalar(v as f64))
            }
            fn visit_seq<A: SeqAccess<'de>>(
                self,
                mut s: A,
            ) -> std::result::Result<RawCov, A::Error> {
                let mut rows = Vec::new();
                while let Some(r) = s.next_element::<Vec<f64>>()? {
                    rows.push(r);
                }
                Ok(RawCov::Matrix(rows))
            }
        }
        d.deserialize_any(V)
    }
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawBudget {
    output_error_rms: f64,
    output_error_max: Option<f64>,
    pole_radius_max: Option<f64>,
    overflow: Option<String>,
    overflow_sigma: Option<f64>,
    output_error_dc: Option<f64>,
    output_error_rms_chirp: Option<f64>,
    output_error_rms_sine: Option<f64>,
    output_error_rms_step: Option<f64>,
    response: Option<Vec<RawResponse>>,
    keep_unit_circle_zeros: Option<bool>,
}

/// One `[[budget.response]]` entry as written.
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawResponse {
    band_hz: Vec<f64>,
    ripple_db: Option<f64>,
    attenuation_db: Option<f64>,
    deviation_db: Option<f64>,
    input: Option<String>,
    output: Option<String>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawTarget {
    multiplier: Option<String>,
    rounding: Option<String>,
    clock_hz: Option<f64>,
    dsp_blocks: Option<i64>,
    device: Option<String>,
    architecture: Option<String>,
    channels: Option<i64>,
}

/// Only `filter.type`, read leniently before the strict pass (so that fusion specs get
/// "not supported yet" rather than a list of unknown fields).
#[derive(Deserialize)]
struct Peek {
    filter: Option<PeekFilter>,
}

#[derive(Deserialize)]
struct PeekFilter {
    #[serde(rename = "type")]
    kind: Option<String>,
}

/// Diagnostics context: the file name and where each field is.
struct Ctx<'a> {
    file: String,
    spans: &'a SpanMap,
    pos: BTreeMap<String, (usize, usize)>,
    /// `filter.type`, when known (to list the fields of that type).
    kind: Option<String>,
}

impl Ctx<'_> {
    fn located(&self, field: &str, message: impl Into<String>) -> Diagnostic {
        let mut d = Diagnostic::new(self.file.clone(), field, message);
        if let Some((l, c)) = locate(&self.pos, field) {
            d = d.at(l, c);
        } else if !self.pos.is_empty() {
            // A field the file lacks altogether: point at the document.
            d = d.at(1, 1);
        }
        d
    }

    fn err(&self, field: &str, message: impl Into<String>, help: impl Into<String>) -> Error {
        Error::Spec(Box::new(self.located(field, message).with_help(help)))
    }
}

/// Position of `field`, or of its nearest enclosing field that has one.
pub(crate) fn locate(
    pos: &BTreeMap<String, (usize, usize)>,
    field: &str,
) -> Option<(usize, usize)> {
    let mut key = field.to_string();
    loop {
        if let Some(&p) = pos.get(&key) {
            return Some(p);
        }
        match key.rfind(['.', '[']) {
            Some(i) => key.truncate(i),
            None => return None,
        }
    }
}

/// Parses and validates; see [`super::parse`]. The budget is validated by its own pass:
/// the second value is the validated budget, or the error it has (the spec's budget is
/// then [`Budget::unset`]).
pub(crate) fn parse(text: &str, path: &Path) -> Result<(Spec, Result<Budget>)> {
    let file = path.display().to_string();
    let json = path
        .extension()
        .is_some_and(|e| e.eq_ignore_ascii_case("json"));
    let (spans, raw) = if json {
        read_json(text, &file)?
    } else {
        read_toml(text, &file)?
    };
    let ctx = Ctx {
        file,
        spans: &spans,
        pos: spans.positions(),
        kind: None,
    };
    let spec = validate(raw, &ctx, path)?;
    let budget = read_budget(text, json, &ctx).and_then(|b| {
        let mut budget = budget(&ctx, &b)?;
        budget.response = response_limits(
            &ctx,
            b.response.as_deref().unwrap_or_default(),
            spec.sample_rate_hz,
            &spec.inputs,
            &spec.outputs,
        )?;
        if budget.keep_unit_circle_zeros && (spec.inputs.len() != 1 || spec.outputs.len() != 1) {
            return Err(ctx.err(
                "budget.keep_unit_circle_zeros",
                format!(
                    "applies to a SISO filter; this spec has {} inputs and {} outputs",
                    spec.inputs.len(),
                    spec.outputs.len()
                ),
                "remove it, or limit the response of each path with [[budget.response]]",
            ));
        }
        Ok(budget)
    });
    Ok((spec, budget))
}

/// The `[budget]` table, deserialized on its own (errors located as the strict pass does).
fn read_budget(text: &str, json: bool, ctx: &Ctx<'_>) -> Result<RawBudget> {
    let peek = if json {
        serde_json::from_str::<BudgetPeek>(text).map_err(|e| json_serde_error(ctx, text, &e))?
    } else {
        toml::from_str::<BudgetPeek>(text)
            .map_err(|e| serde_error(ctx, e.message(), e.span().map(|s| s.start)))?
    };
    peek.budget.ok_or_else(|| {
        ctx.err(
            "budget",
            "the spec has no [budget] table",
            "add [budget] with output_error_rms (the allowed RMS error per output, in output units)",
        )
    })
}

fn read_toml(text: &str, file: &str) -> Result<(SpanMap, RawSpec)> {
    let (doc, errors) = toml::de::DeTable::parse_recoverable(text);
    let spans = toml_spans(text, doc.get_ref());
    if let Some(e) = errors.first() {
        let (field, line_col) = match e.span() {
            Some(s) => (
                spans
                    .path_at(s.start)
                    .map(|l| l.path.clone())
                    .unwrap_or_default(),
                Some(spans.line_col(s.start)),
            ),
            None => (String::new(), None),
        };
        let mut d = Diagnostic::new(
            file,
            field,
            format!("TOML syntax error: {}", e.message().trim()),
        )
        .with_help("fix the TOML syntax (https://toml.io); strings need quotes, arrays brackets");
        if let Some((l, c)) = line_col {
            d = d.at(l, c);
        }
        return Err(Error::Spec(Box::new(d)));
    }
    let mut ctx = Ctx {
        file: file.to_string(),
        spans: &spans,
        pos: spans.positions(),
        kind: None,
    };
    if let Ok(p) = toml::from_str::<Peek>(text) {
        ctx.kind = p.filter.as_ref().and_then(|f| f.kind.clone());
        check_type(&ctx, p)?;
    }
    match toml::from_str::<RawSpec>(text) {
        Ok(raw) => Ok((spans, raw)),
        Err(e) => Err(serde_error(&ctx, e.message(), e.span().map(|s| s.start))),
    }
}

fn read_json(text: &str, file: &str) -> Result<(SpanMap, RawSpec)> {
    let spans = json_spans(text);
    let offset_of = |e: &serde_json::Error| json_offset(text, e);
    let mut ctx = Ctx {
        file: file.to_string(),
        spans: &spans,
        pos: spans.positions(),
        kind: None,
    };
    if let Err(e) = serde_json::from_str::<serde_json::Value>(text) {
        let field = offset_of(&e)
            .and_then(|o| spans.path_at(o))
            .map(|l| l.path.clone())
            .unwrap_or_default();
        let msg = e.to_string();
        let msg = msg.split(" at line ").next().unwrap_or(&msg).to_string();
        let mut d = Diagnostic::new(file, field, format!("JSON syntax error: {msg}")).with_help(
            "fix the JSON syntax: keys and strings in double quotes, no trailing commas",
        );
        if e.line() > 0 {
            d = d.at(e.line(), e.column().max(1));
        }
        return Err(Error::Spec(Box::new(d)));
    }
    if let Ok(p) = serde_json::from_str::<Peek>(text) {
        ctx.kind = p.filter.as_ref().and_then(|f| f.kind.clone());
        check_type(&ctx, p)?;
    }
    match serde_json::from_str::<RawSpec>(text) {
        Ok(raw) => Ok((spans, raw)),
        Err(e) => Err(json_serde_error(&ctx, text, &e)),
    }
}

/// Byte offset of a serde_json error position.
fn json_offset(text: &str, e: &serde_json::Error) -> Option<usize> {
    if e.line() == 0 {
        return None;
    }
    let start: usize = text
        .split_inclusive('\n')
        .take(e.line() - 1)
        .map(str::len)
        .sum();
    Some(start + e.column().saturating_sub(1))
}

/// A located diagnostic of a serde_json structure error.
fn json_serde_error(ctx: &Ctx<'_>, text: &str, e: &serde_json::Error) -> Error {
    let msg = e.to_string();
    let msg = msg.split(" at line ").next().unwrap_or(&msg).to_string();
    let mut err = serde_error(ctx, &msg, json_offset(text, e).map(|o| o.saturating_sub(1)));
    if let Error::Spec(d) = &mut err {
        if e.line() > 0 {
            d.line = Some(e.line());
            d.column = Some(e.column().max(1));
        }
    }
    err
}

fn check_type(ctx: &Ctx<'_>, p: Peek) -> Result<()> {
    let Some(kind) = p.filter.and_then(|f| f.kind) else {
        return Ok(());
    };
    if FUSION_TYPES.contains(&kind.as_str()) {
        return Err(ctx.err(
            "filter.type",
            format!("filter type `{kind}` is not supported yet by this qforge version"),
            format!(
                "supported types: {}; give the designed filter as a state_space (as examples/h2_fusion_k1k2.toml does)",
                TYPES.join(", ")
            ),
        ));
    }
    if !TYPES.contains(&kind.as_str()) {
        let mut help = format!("valid types: {}", TYPES.join(", "));
        if let Some(s) = closest(&kind, TYPES) {
            help = format!("did you mean `{s}`? {help}");
        }
        return Err(ctx.err("filter.type", format!("unknown filter type `{kind}`"), help));
    }
    Ok(())
}

/// Turns a serde message at a byte offset into a located diagnostic.
fn serde_error(ctx: &Ctx<'_>, msg: &str, offset: Option<usize>) -> Error {
    let msg = msg.trim();
    let here = offset
        .and_then(|o| ctx.spans.path_at(o))
        .map(|l| l.path.clone())
        .unwrap_or_default();
    let line_col = offset.map(|o| ctx.spans.line_col(o));
    let join = |p: &str, k: &str| {
        if p.is_empty() {
            k.to_string()
        } else {
            format!("{p}.{k}")
        }
    };
    let (field, message, help) = if let Some(rest) = msg.strip_prefix("unknown field `") {
        let (name, tail) = rest.split_once('`').unwrap_or((rest, ""));
        let mut valid: Vec<&str> = tail.split('`').skip(1).step_by(2).collect();
        let field = if here.rsplit(['.', ']']).next() == Some(name) {
            here.clone()
        } else {
            join(&here, name)
        };
        if let Some(kind) = ctx
            .kind
            .as_deref()
            .filter(|_| field == format!("filter.{name}"))
        {
            valid = ["type", "time", "discretization", "prewarp_hz"]
                .into_iter()
                .chain(fields_of(kind).iter().copied())
                .collect();
        }
        let mut help = if valid.is_empty() {
            "remove it".to_string()
        } else {
            format!(
                "remove it or fix its spelling; valid fields here: {}",
                valid.join(", ")
            )
        };
        if let Some(s) = closest(name, &valid) {
            help = format!("did you mean `{s}`? {help}");
        }
        (field, format!("unknown field `{name}`"), help)
    } else if let Some(rest) = msg.strip_prefix("missing field `") {
        let name = rest.split('`').next().unwrap_or(rest);
        let table = offset.map(|o| ctx.spans.table_at(o)).unwrap_or_default();
        (
            join(&table, name),
            format!("missing required field `{name}`"),
            format!("add `{name}` (see SCHEMA.md)"),
        )
    } else {
        (
            here,
            msg.to_string(),
            "see SCHEMA.md for what this field holds".to_string(),
        )
    };
    let mut d = Diagnostic::new(ctx.file.clone(), field.clone(), message).with_help(help);
    if let Some((l, c)) = line_col.or_else(|| locate(&ctx.pos, &field)) {
        d = d.at(l, c);
    }
    Error::Spec(Box::new(d))
}

/// The candidate closest to `s` by edit distance, if close enough to be a likely typo.
fn closest<'a>(s: &str, candidates: &[&'a str]) -> Option<&'a str> {
    fn lev(a: &str, b: &str) -> usize {
        let b: Vec<char> = b.chars().collect();
        let mut prev: Vec<usize> = (0..=b.len()).collect();
        for (i, ca) in a.chars().enumerate() {
            let mut cur = vec![i + 1];
            for (j, cb) in b.iter().enumerate() {
                let sub = prev.get(j).copied().unwrap_or(0) + usize::from(ca != *cb);
                let del = prev.get(j + 1).copied().unwrap_or(0) + 1;
                let ins = cur.get(j).copied().unwrap_or(0) + 1;
                cur.push(sub.min(del).min(ins));
            }
            prev = cur;
        }
        prev.last().copied().unwrap_or(0)
    }
    candidates
        .iter()
        .map(|c| (lev(s, c), *c))
        .filter(|(d, c)| *d <= (c.len().max(s.len()) / 3).max(1))
        .min_by_key(|(d, _)| *d)
        .map(|(_, c)| c)
}

fn plural(n: usize, one: &str, many: &str) -> String {
    format!("{n} {}", if n == 1 { one } else { many })
}

/// `x`, checked finite.
fn finite(ctx: &Ctx<'_>, field: &str, x: f64) -> Result<f64> {
    if x.is_finite() {
        Ok(x)
    } else {
        Err(ctx.err(
            field,
            format!("is {x}; every number in a spec must be finite"),
            "replace it with a finite value",
        ))
    }
}

/// `x`, checked finite and > 0.
fn positive(ctx: &Ctx<'_>, field: &str, x: f64, help: &str) -> Result<f64> {
    let x = finite(ctx, field, x)?;
    if x > 0.0 {
        Ok(x)
    } else {
        Err(ctx.err(field, format!("is {x}; it must be greater than 0"), help))
    }
}

fn vector(ctx: &Ctx<'_>, field: &str, v: &[f64]) -> Result<Vec<f64>> {
    v.iter()
        .enumerate()
        .map(|(i, x)| finite(ctx, &format!("{field}[{i}]"), *x))
        .collect()
}

/// A matrix from rows: equal row lengths, finite entries. No rows is `0 x 0`.
fn matrix(ctx: &Ctx<'_>, field: &str, rows: &[Vec<f64>]) -> Result<DMatrix<f64>> {
    let cols = rows.first().map_or(0, Vec::len);
    for (i, r) in rows.iter().enumerate() {
        if r.len() != cols {
            return Err(ctx.err(
                &format!("{field}[{i}]"),
                format!(
                    "row {i} has {} but row 0 has {}",
                    plural(r.len(), "entry", "entries"),
                    cols
                ),
                "every row of a matrix must have the same length",
            ));
        }
        for (j, x) in r.iter().enumerate() {
            finite(ctx, &format!("{field}[{i}][{j}]"), *x)?;
        }
    }
    Ok(DMatrix::from_fn(rows.len(), cols, |i, j| {
        rows.get(i).and_then(|r| r.get(j)).copied().unwrap_or(0.0)
    }))
}

fn require<'a, T>(ctx: &Ctx<'_>, field: &str, v: &'a Option<T>, kind: &str) -> Result<&'a T> {
    v.as_ref().ok_or_else(|| {
        let name = field.rsplit('.').next().unwrap_or(field);
        ctx.err(
            field,
            format!("missing field `{name}`, required for a `{kind}` filter"),
            format!(
                "a `{kind}` filter has the fields {}",
                fields_of(kind).join(", ")
            ),
        )
    })
}

fn check_dims(
    ctx: &Ctx<'_>,
    field: &str,
    m: &DMatrix<f64>,
    rows: (usize, &str),
    cols: (usize, &str),
) -> Result<()> {
    let name = field.rsplit('.').next().unwrap_or(field);
    if m.nrows() != rows.0 {
        return Err(ctx.err(
            field,
            format!("has {} but {}", plural(m.nrows(), "row", "rows"), rows.1),
            format!("`{name}` must be {} x {}", rows.0, cols.0),
        ));
    }
    if m.ncols() != cols.0 && m.nrows() > 0 {
        return Err(ctx.err(
            field,
            format!(
                "has {} but {}",
                plural(m.ncols(), "column", "columns"),
                cols.1
            ),
            format!("`{name}` must be {} x {}", rows.0, cols.0),
        ));
    }
    Ok(())
}

fn validate(raw: RawSpec, ctx: &Ctx<'_>, path: &Path) -> Result<Spec> {
    if raw.version != 1 {
        return Err(ctx.err(
            "version",
            format!(
                "spec version {} is not supported; this qforge reads version 1",
                raw.version
            ),
            "set version = 1 and check the spec against SCHEMA.md",
        ));
    }
    if let Err((m, h)) = check_name(&raw.name) {
        return Err(ctx.err("name", m, h));
    }
    let sample_rate_hz = positive(
        ctx,
        "sample_rate_hz",
        raw.sample_rate_hz,
        "give the sample rate in Hz",
    )?;

    if raw.input.is_empty() {
        return Err(ctx.err(
            "input",
            "the spec declares no inputs",
            "add an [[input]] table with name and format",
        ));
    }
    if raw.output.is_empty() {
        return Err(ctx.err(
            "output",
            "the spec declares no outputs",
            "add an [[output]] table with a name",
        ));
    }
    let mut seen: BTreeMap<String, String> = BTreeMap::new();
    let mut inputs = Vec::new();
    let mut outputs = Vec::new();
    let ports = raw
        .input
        .iter()
        .map(|p| ("input", p))
        .chain(raw.output.iter().map(|p| ("output", p)));
    let (mut ni, mut no) = (0, 0);
    for (dir, p) in ports {
        let idx = if dir == "input" { &mut ni } else { &mut no };
        let at = format!("{dir}[{idx}]");
        *idx += 1;
        if let Err((m, h)) = check_name(&p.name) {
            return Err(ctx.err(&format!("{at}.name"), m, h));
        }
        if let Some(first) = seen.get(&p.name) {
            return Err(ctx.err(
                &format!("{at}.name"),
                format!("port name `{}` is already used by {first}", p.name),
                "port names (inputs and outputs together) must be unique",
            ));
        }
        seen.insert(p.name.clone(), at.clone());
        let format = match &p.format {
            Some(s) => Some(s.parse::<Format>().map_err(|e| {
                ctx.err(
                    &format!("{at}.format"),
                    format!("`{s}` is not a valid format: {e}"),
                    "write s<word>.<frac> (signed) or u<word>.<frac> (unsigned), 1 <= word <= 64, e.g. s16.15",
                )
            })?),
            None => None,
        };
        if dir == "input" {
            let format = format.ok_or_else(|| {
                ctx.err(
                    &format!("{at}.format"),
                    format!("input `{}` has no format", p.name),
                    "inputs are exact in their format: add e.g. format = \"s16.15\"",
                )
            })?;
            inputs.push(PortSpec {
                name: p.name.clone(),
                format,
            });
        } else {
            outputs.push(OutputSpec {
                name: p.name.clone(),
                format,
            });
        }
    }

    let filter = filter(
        ctx,
        &raw.filter,
        sample_rate_hz,
        inputs.len(),
        outputs.len(),
    )?;
    let target = target(ctx, raw.target.as_ref())?;
    Ok(Spec {
        version: 1,
        name: raw.name,
        description: raw.description.unwrap_or_default(),
        sample_rate_hz,
        inputs,
        outputs,
        filter,
        budget: Budget::unset(),
        target,
        source: SourceInfo {
            file: path.to_path_buf(),
            spans: ctx.pos.clone(),
        },
    })
}

fn budget(ctx: &Ctx<'_>, b: &RawBudget) -> Result<Budget> {
    let output_error_rms = positive(
        ctx,
        "budget.output_error_rms",
        b.output_error_rms,
        "give the allowed RMS error per output in output units, e.g. 1/4 LSB of the output",
    )?;
    let output_error_max = b
        .output_error_max
        .map(|x| {
            positive(
                ctx,
                "budget.output_error_max",
                x,
                "give a positive bound, or omit it",
            )
        })
        .transpose()?;
    let pole_radius_max = match b.pole_radius_max {
        Some(x) => {
            let x = finite(ctx, "budget.pole_radius_max", x)?;
            if !(x > 0.0 && x <= 1.0) {
                return Err(ctx.err(
                    "budget.pole_radius_max",
                    format!("is {x}; it must be in (0, 1]"),
                    "a pole radius bound for a stable discrete filter lies in (0, 1], e.g. 0.999",
                ));
            }
            Some(x)
        }
        None => None,
    };
    let overflow = match b.overflow.as_deref() {
        None | Some("never") => OverflowPolicy::Never,
        Some("saturate") => OverflowPolicy::Saturate,
        Some("saturate_internal") => OverflowPolicy::SaturateInternal,
        Some(o) => {
            return Err(ctx.err(
                "budget.overflow",
                format!("`{o}` is not an overflow policy"),
                "use overflow = \"never\" (default), \"saturate\" (only the outputs saturate) or \"saturate_internal\" (with overflow_sigma)",
            ))
        }
    };
    let overflow_sigma = match (overflow, b.overflow_sigma) {
        (OverflowPolicy::SaturateInternal, Some(x)) => Some(positive(
            ctx,
            "budget.overflow_sigma",
            x,
            "give the standard deviations of the statistical scaling, e.g. 4.5",
        )?),
        (OverflowPolicy::SaturateInternal, None) => {
            return Err(ctx.err(
                "budget.overflow_sigma",
                "overflow = \"saturate_internal\" scales every node statistically and needs the number of standard deviations it holds",
                "add overflow_sigma = 4.5 (the node holds 4.5 sigma of its uniform-noise response), or use overflow = \"saturate\" (internal nodes never overflow, only the outputs saturate)",
            ))
        }
        (_, Some(_)) => {
            return Err(ctx.err(
                "budget.overflow_sigma",
                format!(
                    "overflow_sigma is the statistical scaling of overflow = \"saturate_internal\"; this spec has overflow = \"{}\"",
                    overflow.name()
                ),
                "drop overflow_sigma, or set overflow = \"saturate_internal\"",
            ))
        }
        (_, None) => None,
    };
    let opt_positive = |field: &str, v: Option<f64>, help: &str| {
        v.map(|x| positive(ctx, field, x, help)).transpose()
    };
    let output_error_dc = opt_positive(
        "budget.output_error_dc",
        b.output_error_dc,
        "give the allowed steady-state error for a constant input, in output units, or omit it",
    )?;
    let per = "give the allowed RMS error on this stimulus, in output units, or omit it";
    let stimulus_rms = StimulusRms {
        chirp: opt_positive(
            "budget.output_error_rms_chirp",
            b.output_error_rms_chirp,
            per,
        )?,
        sine: opt_positive("budget.output_error_rms_sine", b.output_error_rms_sine, per)?,
        step: opt_positive("budget.output_error_rms_step", b.output_error_rms_step, per)?,
    };
    if overflow == OverflowPolicy::SaturateInternal && output_error_max.is_some() {
        return Err(ctx.err(
            "budget.output_error_max",
            "a guaranteed maximum error needs nodes that never overflow: with overflow = \"saturate_internal\" an internal node can saturate and the analysis bounds nothing",
            "use overflow = \"saturate\" (internal nodes never overflow, only the outputs saturate: the bound holds against the clipped float reference) or \"never\", or drop output_error_max",
        ));
    }
    Ok(Budget {
        output_error_rms,
        output_error_max,
        pole_radius_max,
        overflow,
        overflow_sigma,
        output_error_dc,
        stimulus_rms,
        response: Vec::new(),
        keep_unit_circle_zeros: b.keep_unit_circle_zeros.unwrap_or(false),
    })
}

/// `[[budget.response]]`: each entry a band inside `[0, fs/2]`, exactly one limit, and the
/// path's port names resolved.
fn response_limits(
    ctx: &Ctx<'_>,
    raw: &[RawResponse],
    fs: f64,
    inputs: &[PortSpec],
    outputs: &[OutputSpec],
) -> Result<Vec<ResponseLimit>> {
    let mut v = Vec::with_capacity(raw.len());
    for (k, r) in raw.iter().enumerate() {
        let at = |f: &str| format!("budget.response[{k}].{f}");
        if r.band_hz.len() != 2 {
            return Err(ctx.err(
                &at("band_hz"),
                format!(
                    "has {} values; it must be [low, high] in Hz",
                    r.band_hz.len()
                ),
                "write the band as two frequencies, e.g. band_hz = [0.0, 100e3]",
            ));
        }
        let lo = finite(ctx, &at("band_hz[0]"), r.band_hz[0])?;
        let hi = finite(ctx, &at("band_hz[1]"), r.band_hz[1])?;
        let nyq = fs / 2.0;
        if !(0.0 <= lo && lo < hi && hi <= nyq) {
            return Err(ctx.err(
                &at("band_hz"),
                format!("[{lo}, {hi}] is not a band inside [0, {nyq}] Hz (low < high)"),
                format!("give 0 <= low < high <= sample_rate_hz / 2 = {nyq}"),
            ));
        }
        let given: Vec<(&str, f64)> = [
            ("ripple_db", r.ripple_db),
            ("attenuation_db", r.attenuation_db),
            ("deviation_db", r.deviation_db),
        ]
        .into_iter()
        .filter_map(|(n, x)| x.map(|x| (n, x)))
        .collect();
        let [(key, x)] = given[..] else {
            return Err(ctx.err(
                &format!("budget.response[{k}]"),
                if given.is_empty() {
                    "gives no limit".to_string()
                } else {
                    format!(
                        "gives {} limits ({}); one entry limits one thing",
                        given.len(),
                        given.iter().map(|g| g.0).collect::<Vec<_>>().join(", ")
                    )
                },
                "give exactly one of ripple_db (pass band), attenuation_db (stop band) or \
                 deviation_db (against the float response); repeat the band in another \
                 [[budget.response]] for a second limit",
            ));
        };
        let x = positive(
            ctx,
            &at(key),
            x,
            "a limit in dB is a positive number, e.g. ripple_db = 0.5",
        )?;
        let kind = match key {
            "ripple_db" => ResponseKind::Ripple(x),
            "attenuation_db" => ResponseKind::Attenuation(x),
            _ => ResponseKind::Deviation(x),
        };
        let port =
            |field: &str, name: &Option<String>, names: Vec<&str>| -> Result<Option<usize>> {
                let Some(name) = name else { return Ok(None) };
                match names.iter().position(|n| n == name) {
                    Some(i) => Ok(Some(i)),
                    None => Err(ctx.err(
                        &at(field),
                        format!("`{name}` is not an {field} of the spec"),
                        format!(
                            "name one of the {field}s: {}; or omit it for every {field}",
                            names.join(", ")
                        ),
                    )),
                }
            };
        v.push(ResponseLimit {
            band_hz: (lo, hi),
            kind,
            input: port(
                "input",
                &r.input,
                inputs.iter().map(|p| p.name.as_str()).collect(),
            )?,
            output: port(
                "output",
                &r.output,
                outputs.iter().map(|p| p.name.as_str()).collect(),
            )?,
        });
    }
    Ok(v)
}

fn target(ctx: &Ctx<'_>, t: Option<&RawTarget>) -> Result<Target> {
    let mut target = Target::default();
    let Some(t) = t else { return Ok(target) };
    if let Some(m) = &t.multiplier {
        let bad = || {
            ctx.err(
                "target.multiplier",
                format!("`{m}` is not a multiplier size"),
                "write the DSP operand widths as \"AxB\" with positive integers, e.g. \"18x25\"",
            )
        };
        let (a, b) = m.split_once('x').ok_or_else(bad)?;
        let num = |s: &str| -> Option<u32> {
            if s.is_empty() || !s.bytes().all(|c| c.is_ascii_digit()) {
                return None;
            }
            s.parse().ok().filter(|v| *v > 0)
        };
        let (a, b) = (num(a).ok_or_else(bad)?, num(b).ok_or_else(bad)?);
        target.multiplier = (a.min(b), a.max(b));
    }
    match t.rounding.as_deref() {
        None | Some("nearest") => {}
        Some("floor") => target.rounding = Rounding::Floor,
        Some(o) => {
            return Err(ctx.err(
                "target.rounding",
                format!("`{o}` is not a rounding mode"),
                "use rounding = \"nearest\" (default, round half up) or \"floor\" (truncate toward -inf)",
            ))
        }
    }
    if let Some(d) = &t.device {
        let dev = crate::spec::Device::parse(d).ok_or_else(|| {
            ctx.err(
                "target.device",
                format!("`{d}` is not a supported device family"),
                format!(
                    "use device = {} (iCE40 UltraPlus, ECP5, Xilinx 7 series)",
                    crate::spec::Device::allowed()
                ),
            )
        })?;
        target.device = Some(dev);
        if t.multiplier.is_none() {
            target.multiplier = dev.multiplier();
        }
    }
    if let Some(f) = t.clock_hz {
        if !(f.is_finite() && f > 0.0) {
            return Err(ctx.err(
                "target.clock_hz",
                format!("{f} is not a clock frequency"),
                "give the FPGA clock in Hz as a positive number, e.g. clock_hz = 100e6",
            ));
        }
        target.clock_hz = Some(f);
    }
    if let Some(n) = t.dsp_blocks {
        if !(1..=100_000).contains(&n) {
            return Err(ctx.err(
                "target.dsp_blocks",
                format!("{n} is not a DSP block count"),
                "give the most DSP blocks the design may use, a positive integer",
            ));
        }
        target.dsp_blocks = Some(n as u32);
    }
    if let Some(a) = t.architecture.as_deref() {
        target.architecture = crate::spec::ArchitectureRequest::parse(a).ok_or_else(|| {
            ctx.err(
                "target.architecture",
                format!("`{a}` is not an architecture"),
                "use architecture = \"auto\" (default), \"parallel\" or \"folded\"",
            )
        })?;
    }
    if let Some(c) = t.channels {
        if !(1..=crate::spec::MAX_CHANNELS as i64).contains(&c) {
            return Err(ctx.err(
                "target.channels",
                format!("{c} is not a channel count"),
                format!(
                    "give the channels one core serves (TDM), 1 to {}",
                    crate::spec::MAX_CHANNELS
                ),
            ));
        }
        target.channels = c as u32;
    }
    Ok(target)
}

fn siso(ctx: &Ctx<'_>, kind: &str, ni: usize, no: usize) -> Result<()> {
    if ni != 1 {
        return Err(ctx.err(
            "input[1]",
            format!("a `{kind}` filter is single-input single-output but the spec declares {ni} inputs ([[input]])"),
            "declare one [[input]], or describe a multi-input filter as a state_space",
        ));
    }
    if no != 1 {
        return Err(ctx.err(
            "output[1]",
            format!("a `{kind}` filter is single-input single-output but the spec declares {no} outputs ([[output]])"),
            "declare one [[output]], or describe a multi-output filter as a state_space",
        ));
    }
    Ok(())
}

/// `filter.time`: continuous for `inverse` and the fusion filters (which must not say
/// discrete), discrete by default; `sos` and `fir` are discrete only.
fn filter_time(ctx: &Ctx<'_>, f: &RawFilter, kind: &str) -> Result<Time> {
    let fusion = matches!(kind, "h2_fusion" | "hinf_fusion");
    if fusion && f.time.as_deref() == Some("discrete") {
        return Err(ctx.err(
            "filter.time",
            format!("a `{kind}` filter is designed from continuous models; time is continuous"),
            "remove `time` (the sensor, noise and weight models are in s)",
        ));
    }
    let time =
        match f.time.as_deref() {
            None if kind == "inverse" || fusion => Time::Continuous,
            None | Some("discrete") => Time::Discrete,
            Some("continuous") => Time::Continuous,
            Some(o) => return Err(ctx.err(
                "filter.time",
                format!("`{o}` is not a time domain"),
                "use time = \"continuous\" (coefficients in s) or \"discrete\" (in z, the default)",
            )),
        };
    if time == Time::Continuous && matches!(kind, "sos" | "fir") {
        return Err(ctx.err(
            "filter.time",
            format!("a `{kind}` filter is discrete-time only"),
            "remove time = \"continuous\", or write a continuous filter as transfer_function, zpk or state_space",
        ));
    }
    Ok(time)
}

/// `filter.discretization` and `filter.prewarp_hz`: required for a continuous filter,
/// refused for a discrete one; a prewarp only with tustin, below Nyquist.
fn filter_discretization(
    ctx: &Ctx<'_>,
    f: &RawFilter,
    time: Time,
    fs: f64,
) -> Result<Option<Discretization>> {
    let discretization = match (time, f.discretization.as_deref()) {
        (Time::Discrete, None) => None,
        (Time::Discrete, Some(d)) => return Err(ctx.err(
            "filter.discretization",
            format!("discretization = \"{d}\" is given but the filter is discrete-time"),
            "remove `discretization`, or set time = \"continuous\" if the coefficients are in s",
        )),
        (Time::Continuous, None) => {
            return Err(ctx.err(
                "filter.discretization",
                "is missing: a continuous-time filter needs a discretization",
                "add discretization = \"zoh\" or \"tustin\"",
            ))
        }
        (Time::Continuous, Some("zoh")) => Some(Discretization::Zoh),
        (Time::Continuous, Some("tustin")) => Some(Discretization::Tustin { prewarp_hz: None }),
        (Time::Continuous, Some(o)) => {
            return Err(ctx.err(
                "filter.discretization",
                format!("`{o}` is not a discretization method"),
                "use discretization = \"zoh\" or \"tustin\"",
            ))
        }
    };
    let discretization = match (discretization, f.prewarp_hz) {
        (d, None) => d,
        (Some(Discretization::Tustin { .. }), Some(p)) => {
            let p = positive(ctx, "filter.prewarp_hz", p, "give the prewarp frequency in Hz, or omit it")?;
            if p >= fs / 2.0 {
                return Err(ctx.err(
                    "filter.prewarp_hz",
                    format!("{p} Hz is not below the Nyquist frequency {} Hz (sample_rate_hz / 2)", fs / 2.0),
                    "prewarp at a frequency inside the band the filter works in",
                ));
            }
            Some(Discretization::Tustin { prewarp_hz: Some(p) })
        }
        (Some(Discretization::Zoh), Some(_)) => {
            return Err(ctx.err(
                "filter.prewarp_hz",
                "prewarp_hz is given with discretization = \"zoh\"; prewarping only applies to tustin",
                "remove `prewarp_hz` (zoh is exact at the samples), or use discretization = \"tustin\"",
            ))
        }
        (None, Some(_)) => {
            return Err(ctx.err(
                "filter.prewarp_hz",
                "prewarp_hz is given but the filter is discrete-time; prewarping only applies to tustin",
                "remove `prewarp_hz`",
            ))
        }
    };

    Ok(discretization)
}

/// The filter's own fields, read by its `type`.
fn filter_kind(
    ctx: &Ctx<'_>,
    f: &RawFilter,
    kind: &str,
    time: Time,
    discretization: Option<Discretization>,
    fs: f64,
    (ni, no): (usize, usize),
) -> Result<FilterKind> {
    Ok(match kind {
        "state_space" => state_space(ctx, f, ni, no)?,
        "transfer_function" => {
            siso(ctx, kind, ni, no)?;
            transfer_function(ctx, f)?
        }
        "zpk" => {
            siso(ctx, kind, ni, no)?;
            zpk(ctx, f)?
        }
        "sos" => {
            siso(ctx, kind, ni, no)?;
            sos(ctx, f)?
        }
        "h2_fusion" | "hinf_fusion" => fusion_kind(ctx, f, kind, ni, no)?,
        "fir" => {
            siso(ctx, kind, ni, no)?;
            let taps = vector(
                ctx,
                "filter.taps",
                misc::tap_list(ctx, require(ctx, "filter.taps", &f.taps, "fir")?)?,
            )?;
            if taps.is_empty() {
                return Err(ctx.err(
                    "filter.taps",
                    "has no taps",
                    "give at least one tap, h[0] first",
                ));
            }
            FilterKind::Fir { taps }
        }
        "complementary" => misc::complementary(ctx, f, fs, ni, no)?,
        "inverse" => {
            siso(ctx, kind, ni, no)?;
            misc::inverse(ctx, f, time)?
        }
        _ => {
            if discretization.is_some_and(|d| matches!(d, Discretization::Tustin { .. })) {
                return Err(ctx.err(
                    "filter.discretization",
                    "tustin is not available for a kalman plant: the bilinear map adds a feed-through the estimator has no place for",
                    "use discretization = \"zoh\" (the process-noise input g is discretized like b)",
                ));
            }
            misc::kalman_ext(ctx, f, kalman(ctx, f, time, ni, no)?)?
        }
    })
}

fn filter(ctx: &Ctx<'_>, f: &RawFilter, fs: f64, ni: usize, no: usize) -> Result<Filter> {
    let kind = f.kind.as_str();
    // (check_type already ran on the lenient read; repeat for safety.)
    if !TYPES.contains(&kind) {
        check_type(
            ctx,
            Peek {
                filter: Some(PeekFilter {
                    kind: Some(f.kind.clone()),
                }),
            },
        )?;
    }
    let own = fields_of(kind);
    if let Some(x) = f.present().into_iter().find(|x| !own.contains(x)) {
        return Err(ctx.err(
            &format!("filter.{x}"),
            format!("field `{x}` does not belong to a `{kind}` filter"),
            format!(
                "a `{kind}` filter has the fields {} (plus type, time, discretization, prewarp_hz); remove `{x}` or change `type`",
                own.join(", ")
            ),
        ));
    }

    if kind == "complementary" {
        misc::no_time_fields(ctx, f)?;
    }
    let time = filter_time(ctx, f, kind)?;
    let discretization = filter_discretization(ctx, f, time, fs)?;
    let kind = filter_kind(ctx, f, kind, time, discretization, fs, (ni, no))?;
    Ok(Filter {
        time,
        discretization,
        kind,
    })
}

fn fusion_kind(
    ctx: &Ctx<'_>,
    f: &RawFilter,
    kind: &str,
    ni: usize,
    no: usize,
) -> Result<FilterKind> {
    use super::fusion::{validate, FusionNorm, RawFusion};
    let norm = if kind == "h2_fusion" {
        FusionNorm::H2
    } else {
        FusionNorm::Hinf
    };
    let raw = RawFusion {
        weight: f.weight.as_ref(),
        sensor: f.sensor.as_deref(),
        order: f.order,
        hankel_tol: f.hankel_tol,
        fast_modes: f.fast_modes.as_deref(),
    };
    let err = |field: &str, m: String, h: String| ctx.err(field, m, h);
    Ok(FilterKind::Fusion(validate(norm, raw, ni, no, &err)?))
}

/// `filter.a` of a `kind` filter: square with at least one row (`what` names the filter in
/// the message, e.g. "a Kalman plant").
fn square_a(ctx: &Ctx<'_>, f: &RawFilter, kind: &str, what: &str) -> Result<DMatrix<f64>> {
    let a = matrix(ctx, "filter.a", require(ctx, "filter.a", &f.a, kind)?)?;
    let n = a.nrows();
    if n == 0 {
        return Err(ctx.err(
            "filter.a",
            format!("has no rows: {what} needs at least one state"),
            "give a as n x n rows",
        ));
    }
    check_dims(
        ctx,
        "filter.a",
        &a,
        (n, "a must be square"),
        (n, &format!("a has {n} rows (a must be square)")),
    )?;
    Ok(a)
}

fn state_space(ctx: &Ctx<'_>, f: &RawFilter, ni: usize, no: usize) -> Result<FilterKind> {
    let k = "state_space";
    let a = square_a(ctx, f, k, "a state-space filter")?;
    let n = a.nrows();
    let b = matrix(ctx, "filter.b", require(ctx, "filter.b", &f.b, k)?)?;
    check_dims(
        ctx,
        "filter.b",
        &b,
        (n, &format!("`a` has {}", plural(n, "state", "states"))),
        (
            ni,
            &format!(
                "the spec declares {} ([[input]])",
                plural(ni, "input", "inputs")
            ),
        ),
    )?;
    let c = matrix(ctx, "filter.c", require(ctx, "filter.c", &f.c, k)?)?;
    check_dims(
        ctx,
        "filter.c",
        &c,
        (
            no,
            &format!(
                "the spec declares {} ([[output]])",
                plural(no, "output", "outputs")
            ),
        ),
        (n, &format!("`a` has {}", plural(n, "state", "states"))),
    )?;
    let d = match &f.d {
        Some(rows) => {
            let d = matrix(ctx, "filter.d", rows)?;
            check_dims(
                ctx,
                "filter.d",
                &d,
                (
                    no,
                    &format!(
                        "the spec declares {} ([[output]])",
                        plural(no, "output", "outputs")
                    ),
                ),
                (
                    ni,
                    &format!(
                        "the spec declares {} ([[input]])",
                        plural(ni, "input", "inputs")
                    ),
                ),
            )?;
            d
        }
        None => DMatrix::zeros(no, ni),
    };
    Ok(FilterKind::StateSpace { a, b, c, d })
}

fn transfer_function(ctx: &Ctx<'_>, f: &RawFilter) -> Result<FilterKind> {
    let k = "transfer_function";
    let num = vector(ctx, "filter.num", require(ctx, "filter.num", &f.num, k)?)?;
    let den = vector(ctx, "filter.den", require(ctx, "filter.den", &f.den, k)?)?;
    let Some(&d0) = den.first() else {
        return Err(ctx.err(
            "filter.den",
            "is empty",
            "give the denominator coefficients, highest power first",
        ));
    };
    if d0 == 0.0 {
        return Err(ctx.err(
            "filter.den[0]",
            "the leading denominator coefficient is 0",
            "den is in descending powers: drop the leading zeros",
        ));
    }
    if num.is_empty() {
        return Err(ctx.err(
            "filter.num",
            "is empty",
            "give the numerator coefficients, highest power first",
        ));
    }
    let Some(first) = num.iter().position(|x| *x != 0.0) else {
        return Err(ctx.err(
            "filter.num",
            "is all zeros: the filter output would be identically zero",
            "give a non-zero numerator",
        ));
    };
    let num: Vec<f64> = num.get(first..).unwrap_or_default().to_vec();
    if num.len() > den.len() {
        return Err(ctx.err(
            "filter.num",
            format!(
                "the transfer function is improper: numerator degree {} exceeds denominator degree {}",
                num.len() - 1,
                den.len() - 1
            ),
            "a realizable filter needs len(num) <= len(den) (after leading zeros); add poles or remove zeros",
        ));
    }
    Ok(FilterKind::TransferFunction { num, den })
}

fn roots(ctx: &Ctx<'_>, field: &str, raw: &[Vec<f64>]) -> Result<Vec<Complex>> {
    let mut out = Vec::with_capacity(raw.len());
    for (i, r) in raw.iter().enumerate() {
        let at = format!("{field}[{i}]");
        let [re, im] = <[f64; 2]>::try_from(r.as_slice()).map_err(|_| {
            ctx.err(
                &at,
                format!("has {}; a root is written [re, im]", plural(r.len(), "number", "numbers")),
                "write a real root x as [x, 0.0] and a complex one as [re, im] (with its conjugate)",
            )
        })?;
        out.push(Complex::new(
            finite(ctx, &format!("{at}[0]"), re)?,
            finite(ctx, &format!("{at}[1]"), im)?,
        ));
    }
    let mut used = vec![false; out.len()];
    for (i, z) in out.iter().enumerate() {
        if used.get(i).copied().unwrap_or(true) {
            continue;
        }
        if z.im.abs() <= REL_TOL * z.norm() {
            continue;
        }
        let tol = REL_TOL * z.norm();
        let partner = out.iter().enumerate().position(|(j, w)| {
            j != i && !used.get(j).copied().unwrap_or(true) && (w - z.conj()).norm() <= tol
        });
        match partner {
            Some(j) => {
                if let Some(u) = used.get_mut(j) {
                    *u = true;
                }
                if let Some(u) = used.get_mut(i) {
                    *u = true;
                }
            }
            None => {
                return Err(ctx.err(
                    &format!("{field}[{i}]"),
                    format!("the complex root [{}, {}] has no conjugate [{}, {}] in {field}", z.re, z.im, z.re, -z.im),
                    "a real filter's complex roots come in conjugate pairs: add the conjugate (or set im = 0 for a real root)",
                ))
            }
        }
    }
    Ok(out)
}

fn zpk(ctx: &Ctx<'_>, f: &RawFilter) -> Result<FilterKind> {
    let zeros = match &f.zeros {
        Some(z) => roots(ctx, "filter.zeros", z)?,
        None => Vec::new(),
    };
    let poles = roots(
        ctx,
        "filter.poles",
        require(ctx, "filter.poles", &f.poles, "zpk")?,
    )?;
    let gain = finite(
        ctx,
        "filter.gain",
        *require(ctx, "filter.gain", &f.gain, "zpk")?,
    )?;
    if gain == 0.0 {
        return Err(ctx.err(
            "filter.gain",
            "is 0: the filter output would be identically zero",
            "give a non-zero gain",
        ));
    }
    if zeros.len() > poles.len() {
        return Err(ctx.err(
            "filter.zeros",
            format!(
                "has {} but filter.poles has only {}: the filter is improper",
                plural(zeros.len(), "zero", "zeros"),
                poles.len()
            ),
            "a realizable zpk filter has at most as many zeros as poles",
        ));
    }
    Ok(FilterKind::Zpk { zeros, poles, gain })
}

fn sos(ctx: &Ctx<'_>, f: &RawFilter) -> Result<FilterKind> {
    let raw = require(ctx, "filter.sections", &f.sections, "sos")?;
    if raw.is_empty() {
        return Err(ctx.err(
            "filter.sections",
            "has no sections",
            "give at least one [b0, b1, b2, a0, a1, a2]",
        ));
    }
    let mut sections = Vec::with_capacity(raw.len());
    for (i, s) in raw.iter().enumerate() {
        let at = format!("filter.sections[{i}]");
        let s = <[f64; 6]>::try_from(s.as_slice()).map_err(|_| {
            ctx.err(
                &at,
                format!(
                    "has {}; a section is [b0, b1, b2, a0, a1, a2]",
                    plural(s.len(), "number", "numbers")
                ),
                "write each section with 6 numbers (scipy sosfilt layout)",
            )
        })?;
        for (j, x) in s.iter().enumerate() {
            finite(ctx, &format!("{at}[{j}]"), *x)?;
        }
        let a0 = s[3];
        if a0 == 0.0 {
            return Err(ctx.err(
                &format!("{at}[3]"),
                "a0 is 0; a section [b0, b1, b2, a0, a1, a2] needs a0 != 0",
                "a0 is the 4th number of a section, normally 1 (other values are normalized)",
            ));
        }
        sections.push(s.map(|x| x / a0));
    }
    Ok(FilterKind::Sos { sections })
}

#[allow(clippy::too_many_arguments)]
fn covariance(
    ctx: &Ctx<'_>,
    field: &str,
    raw: &RawCov,
    dim: usize,
    why: &str,
    definite: bool,
) -> Result<Covariance> {
    let kind = if definite {
        "positive definite"
    } else {
        "positive semidefinite"
    };
    match raw {
        RawCov::Scalar(s) => {
            let s = finite(ctx, field, *s)?;
            if s < 0.0 || (definite && s == 0.0) {
                return Err(ctx.err(
                    field,
                    format!(
                        "is {s}; a scalar covariance (times the identity) must be {}",
                        if definite { "> 0" } else { ">= 0" }
                    ),
                    format!("the covariance must be {kind}"),
                ));
            }
            Ok(Covariance::Scalar(s))
        }
        RawCov::Matrix(rows) => {
            let m = matrix(ctx, field, rows)?;
            if m.nrows() != dim || m.ncols() != dim {
                return Err(ctx.err(
                    field,
                    format!(
                        "is {} x {} but must be {dim} x {dim} ({why})",
                        m.nrows(),
                        m.ncols()
                    ),
                    "give a square matrix of that size, or a scalar for a multiple of the identity",
                ));
            }
            let scale = m.iter().fold(0.0f64, |acc, x| acc.max(x.abs()));
            for i in 0..dim {
                for j in (i + 1)..dim {
                    let (x, y) = (m[(i, j)], m[(j, i)]);
                    if (x - y).abs() > REL_TOL * scale {
                        return Err(ctx.err(
                            &format!("{field}[{i}][{j}]"),
                            format!("is {x} but {field}[{j}][{i}] is {y}: a covariance must be symmetric"),
                            "make the matrix symmetric",
                        ));
                    }
                }
                let d = m[(i, i)];
                if d < 0.0 || (definite && d == 0.0) {
                    return Err(ctx.err(
                        &format!("{field}[{i}][{i}]"),
                        format!(
                            "is {d}: a variance on the diagonal must be {}",
                            if definite { "> 0" } else { ">= 0" }
                        ),
                        format!("the covariance must be {kind}"),
                    ));
                }
            }
            if definite {
                if m.clone().cholesky().is_none() {
                    return Err(ctx.err(
                        field,
                        "is not positive definite (its Cholesky factorization fails)",
                        "every measurement needs noise: R must be symmetric positive definite",
                    ));
                }
            } else if dim > 0 {
                let eig = m.clone().symmetric_eigenvalues();
                let min = eig.iter().fold(f64::INFINITY, |a, x| a.min(*x));
                let max = eig.iter().fold(0.0f64, |a, x| a.max(x.abs()));
                if min < -REL_TOL.sqrt() * max {
                    return Err(ctx.err(
                        field,
                        format!("is not positive semidefinite (smallest eigenvalue {min:e})"),
                        "a process-noise covariance must be symmetric positive semidefinite",
                    ));
                }
            }
            Ok(Covariance::Matrix(m))
        }
    }
}

/// `filter.g`, the process-noise input matrix (default `b`), n rows.
fn kalman_g(ctx: &Ctx<'_>, f: &RawFilter, b: &DMatrix<f64>, states: &str) -> Result<DMatrix<f64>> {
    let n = b.nrows();
    Ok(match &f.g {
        Some(rows) => {
            let g = matrix(ctx, "filter.g", rows)?;
            if g.nrows() != n {
                return Err(ctx.err(
                    "filter.g",
                    format!(
                        "has {} but `a` has {states}",
                        plural(g.nrows(), "row", "rows")
                    ),
                    "g is n x (process-noise inputs)",
                ));
            }
            g
        }
        None => b.clone(),
    })
}

/// `filter.e`, the estimated outputs `e x` (default `c`), one row per output.
fn kalman_e(
    ctx: &Ctx<'_>,
    f: &RawFilter,
    c: &DMatrix<f64>,
    no: usize,
    states: &str,
) -> Result<DMatrix<f64>> {
    let (n, p) = (c.ncols(), c.nrows());
    Ok(match &f.e {
        Some(rows) => {
            let e = matrix(ctx, "filter.e", rows)?;
            check_dims(
                ctx,
                "filter.e",
                &e,
                (
                    no,
                    &format!(
                        "the spec declares {} ([[output]])",
                        plural(no, "output", "outputs")
                    ),
                ),
                (n, &format!("`a` has {states}")),
            )?;
            e
        }
        None => {
            if p != no {
                return Err(ctx.err(
                    "output",
                    format!("the estimated outputs default to c x ({p} rows of c) but the spec declares {no} outputs ([[output]])"),
                    "give `e` (outputs x n) for the estimated outputs e x, or declare one output per row of c",
                ));
            }
            c.clone()
        }
    })
}

/// `filter.noise`: the covariances' convention (continuous only with a continuous plant).
fn noise_convention(ctx: &Ctx<'_>, f: &RawFilter, time: Time) -> Result<NoiseConvention> {
    Ok(match f.noise.as_deref() {
        None | Some("discrete") => NoiseConvention::Discrete,
        Some("continuous") => {
            if time != Time::Continuous {
                return Err(ctx.err(
                    "filter.noise",
                    "noise = \"continuous\" needs a continuous plant (time = \"continuous\")",
                    "for a discrete plant give the discrete covariances and remove `noise`",
                ));
            }
            NoiseConvention::Continuous
        }
        Some(o) => {
            return Err(ctx.err(
                "filter.noise",
                format!("`{o}` is not a noise convention"),
                "use noise = \"discrete\" (default) or \"continuous\"",
            ))
        }
    })
}

fn kalman(ctx: &Ctx<'_>, f: &RawFilter, time: Time, ni: usize, no: usize) -> Result<FilterKind> {
    let k = "kalman";
    let a = square_a(ctx, f, k, "a Kalman plant")?;
    let n = a.nrows();
    let states = plural(n, "state", "states");
    let b = matrix(ctx, "filter.b", require(ctx, "filter.b", &f.b, k)?)?;
    if b.nrows() != n {
        return Err(ctx.err(
            "filter.b",
            format!("has {} but `a` has {states}", plural(b.nrows(), "row", "rows")),
            "b is n x (plant inputs); for no plant input write one empty row per state, b = [[], ...]",
        ));
    }
    let c = matrix(ctx, "filter.c", require(ctx, "filter.c", &f.c, k)?)?;
    if c.nrows() == 0 {
        return Err(ctx.err(
            "filter.c",
            "has no rows: a Kalman filter needs at least one measurement",
            "give one row per measurement",
        ));
    }
    check_dims(
        ctx,
        "filter.c",
        &c,
        (c.nrows(), ""),
        (n, &format!("`a` has {states}")),
    )?;
    let (m, p) = (b.ncols(), c.nrows());
    if m + p != ni {
        return Err(ctx.err(
            "input",
            format!(
                "a kalman filter takes the plant inputs (columns of b: {m}) followed by the measurements (rows of c: {p}), {} inputs, but the spec declares {ni} ([[input]])",
                m + p
            ),
            "declare one [[input]] per column of b, then one per row of c",
        ));
    }
    let g = kalman_g(ctx, f, &b, &states)?;
    let e = kalman_e(ctx, f, &c, no, &states)?;
    let q = covariance(
        ctx,
        "filter.q",
        require(ctx, "filter.q", &f.q, k)?,
        g.ncols(),
        &format!(
            "{} has {} columns",
            if f.g.is_some() { "g" } else { "g = b" },
            g.ncols()
        ),
        false,
    )?;
    let r = covariance(
        ctx,
        "filter.r",
        require(ctx, "filter.r", &f.r, k)?,
        p,
        &format!("c has {p} rows"),
        true,
    )?;
    let noise = noise_convention(ctx, f, time)?;
    Ok(FilterKind::Kalman(KalmanSpec {
        a,
        b,
        c,
        g,
        q,
        r,
        e,
        noise,
    }))
}
