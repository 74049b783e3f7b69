//! Bad specs: each is rejected with the exact field path, a position (TOML) and a useful
//! message.

mod common;

use common::spec_error;
use qforge_gen::spec::parse;
use qforge_gen::Diagnostic;
use std::path::Path;

/// A valid SISO spec (FIR) to mutate.
const FIR: &str = r#"version = 1
name = "lp"
sample_rate_hz = 1000.0

[[input]]
name = "x"
format = "s16.15"

[[output]]
name = "y"

[filter]
type = "fir"
taps = [0.5, 0.5]

[budget]
output_error_rms = 1e-5
"#;

/// A valid two-input continuous state-space spec to mutate.
const SS: &str = r#"version = 1
name = "fusion"
sample_rate_hz = 500000.0

[[input]]
name = "y_a"
format = "s16.15"

[[input]]
name = "y_b"
format = "s16.15"

[[output]]
name = "x_hat"
format = "s18.15"

[filter]
type = "state_space"
time = "continuous"
discretization = "tustin"
a = [[-1.0, 0.0], [0.0, -2.0]]
b = [[1.0, 0.5], [0.0, 1.0]]
c = [[1.0, 1.0]]
d = [[0.0, 0.0]]

[budget]
output_error_rms = 3e-5
"#;

/// A valid Kalman spec to mutate.
const KALMAN: &str = r#"version = 1
name = "kal"
sample_rate_hz = 100000.0

[[input]]
name = "u"
format = "s16.15"

[[input]]
name = "y"
format = "s16.15"

[[output]]
name = "x_hat"

[filter]
type = "kalman"
time = "continuous"
discretization = "zoh"
a = [[-1.0, 2.0], [-2.0, -1.0]]
b = [[1.0], [0.5]]
c = [[1.0, 0.0]]
q = 0.1
r = 0.1

[budget]
output_error_rms = 1e-5
"#;

fn replace(base: &str, from: &str, to: &str) -> String {
    assert!(base.contains(from), "test bug: {from:?} not in base");
    base.replacen(from, to, 1)
}

/// Asserts the field path, a TOML position (exact when given) and a message fragment.
fn bad(text: &str, field: &str, at: Option<(usize, usize)>, msg: &str) -> Diagnostic {
    let d = spec_error(text, "examples/bad.toml");
    assert_eq!(d.file, "examples/bad.toml");
    assert_eq!(d.field, field, "{d}");
    assert!(d.line.is_some() && d.column.is_some(), "no position: {d}");
    if let Some((l, c)) = at {
        assert_eq!((d.line, d.column), (Some(l), Some(c)), "{d}");
    }
    assert!(
        d.message.contains(msg),
        "message {:?} lacks {msg:?}",
        d.message
    );
    assert!(d.help.is_some(), "no help: {d}");
    d
}

#[test]
fn bases_are_valid() {
    for t in [FIR, SS, KALMAN] {
        parse(t, Path::new("ok.toml")).unwrap_or_else(|e| panic!("{e}"));
    }
}

#[test]
fn unknown_field() {
    let d = bad(
        &replace(FIR, "taps = [0.5, 0.5]", "taps = [0.5, 0.5]\ntapz = 1"),
        "filter.tapz",
        Some((15, 1)),
        "unknown field `tapz`",
    );
    let help = d.help.unwrap_or_default();
    assert!(help.contains("did you mean `taps`?"), "{help}");
    bad(
        &replace(FIR, "output_error_rms", "output_error_rmss"),
        "budget.output_error_rmss",
        Some((17, 1)),
        "unknown field",
    );
    bad(
        &replace(FIR, "name = \"x\"", "name = \"x\"\nsigned = true"),
        "input[0].signed",
        Some((7, 1)),
        "unknown field `signed`",
    );
}

#[test]
fn field_of_another_type() {
    bad(
        &replace(FIR, "taps = [0.5, 0.5]", "taps = [0.5, 0.5]\nden = [1.0]"),
        "filter.den",
        Some((15, 7)),
        "does not belong to a `fir` filter",
    );
}

#[test]
fn matrix_dimensions() {
    let d = bad(
        &replace(SS, "b = [[1.0, 0.5], [0.0, 1.0]]", "b = [[1.0], [0.0]]"),
        "filter.b",
        Some((22, 5)),
        "has 1 column but the spec declares 2 inputs ([[input]])",
    );
    assert_eq!(d.to_string().lines().next(), Some("examples/bad.toml:22:5: filter.b: has 1 column but the spec declares 2 inputs ([[input]])"));
    bad(
        &replace(
            SS,
            "a = [[-1.0, 0.0], [0.0, -2.0]]",
            "a = [[-1.0, 0.0], [0.0]]",
        ),
        "filter.a[1]",
        Some((21, 19)),
        "row 1 has 1 entry but row 0 has 2",
    );
    bad(
        &replace(SS, "c = [[1.0, 1.0]]", "c = [[1.0, 1.0], [1.0, 0.0]]"),
        "filter.c",
        None,
        "has 2 rows but the spec declares 1 output",
    );
    bad(
        &replace(SS, "d = [[0.0, 0.0]]", "d = [[0.0]]"),
        "filter.d",
        None,
        "has 1 column but the spec declares 2 inputs",
    );
    bad(
        &replace(SS, "a = [[-1.0, 0.0], [0.0, -2.0]]", "a = [[-1.0, 0.0]]"),
        "filter.a",
        None,
        "a must be square",
    );
}

#[test]
fn non_finite_numbers() {
    bad(
        &replace(SS, "[0.0, -2.0]]", "[0.0, nan]]"),
        "filter.a[1][1]",
        Some((21, 25)),
        "is NaN; every number in a spec must be finite",
    );
    bad(
        &replace(FIR, "sample_rate_hz = 1000.0", "sample_rate_hz = inf"),
        "sample_rate_hz",
        Some((3, 18)),
        "is inf",
    );
    bad(
        &replace(FIR, "output_error_rms = 1e-5", "output_error_rms = -inf"),
        "budget.output_error_rms",
        None,
        "finite",
    );
}

#[test]
fn discretization_rules() {
    bad(
        &replace(SS, "discretization = \"tustin\"\n", ""),
        "filter.discretization",
        Some((17, 1)),
        "continuous-time filter needs a discretization",
    );
    bad(
        &replace(
            FIR,
            "type = \"fir\"",
            "type = \"fir\"\ndiscretization = \"zoh\"",
        ),
        "filter.discretization",
        Some((14, 18)),
        "but the filter is discrete-time",
    );
    bad(
        &replace(
            SS,
            "discretization = \"tustin\"",
            "discretization = \"zoh\"\nprewarp_hz = 10.0",
        ),
        "filter.prewarp_hz",
        Some((21, 14)),
        "prewarping only applies to tustin",
    );
    bad(
        &replace(
            SS,
            "discretization = \"tustin\"",
            "discretization = \"tustin\"\nprewarp_hz = 250000.0",
        ),
        "filter.prewarp_hz",
        None,
        "is not below the Nyquist frequency 250000 Hz",
    );
    bad(
        &replace(
            SS,
            "discretization = \"tustin\"",
            "discretization = \"bilinear\"",
        ),
        "filter.discretization",
        None,
        "`bilinear` is not a discretization method",
    );
    bad(
        &replace(
            FIR,
            "type = \"fir\"",
            "type = \"fir\"\ntime = \"continuous\"",
        ),
        "filter.time",
        None,
        "discrete-time only",
    );
}

#[test]
fn bad_names() {
    bad(
        &replace(FIR, "name = \"lp\"", "name = \"module\""),
        "name",
        Some((2, 8)),
        "`module` is a reserved word of Verilog, SystemVerilog",
    );
    bad(
        &replace(FIR, "name = \"x\"", "name = \"signal\""),
        "input[0].name",
        Some((6, 8)),
        "reserved word of VHDL",
    );
    bad(
        &replace(FIR, "name = \"y\"", "name = \"volatile\""),
        "output[0].name",
        None,
        "reserved word of C",
    );
    bad(
        &replace(FIR, "name = \"lp\"", "name = \"low__pass\""),
        "name",
        None,
        "double underscore",
    );
    let d = bad(
        &replace(FIR, "name = \"lp\"", "name = \"LowPass\""),
        "name",
        None,
        "upper-case letter `L`",
    );
    assert!(d.help.unwrap_or_default().contains("`lowpass`"));
    bad(
        &replace(FIR, "name = \"lp\"", "name = \"lp_\""),
        "name",
        None,
        "ends with an underscore",
    );
    bad(
        &replace(
            FIR,
            "name = \"lp\"",
            &format!("name = \"{}\"", "a".repeat(49)),
        ),
        "name",
        None,
        "more than the 48 allowed",
    );
}

#[test]
fn duplicate_ports() {
    bad(
        &replace(SS, "name = \"y_b\"", "name = \"y_a\""),
        "input[1].name",
        Some((10, 8)),
        "`y_a` is already used by input[0]",
    );
    bad(
        &replace(SS, "name = \"x_hat\"", "name = \"y_b\""),
        "output[0].name",
        None,
        "already used by input[1]",
    );
}

#[test]
fn bad_format_string() {
    bad(
        &replace(FIR, "format = \"s16.15\"", "format = \"s16,15\""),
        "input[0].format",
        Some((7, 10)),
        "`s16,15` is not a valid format",
    );
    bad(
        &replace(SS, "format = \"s18.15\"", "format = \"s65.15\""),
        "output[0].format",
        None,
        "word length 65",
    );
    bad(
        &replace(FIR, "format = \"s16.15\"\n", ""),
        "input[0].format",
        Some((5, 1)),
        "input `x` has no format",
    );
}

#[test]
fn budget_values() {
    bad(
        &replace(FIR, "output_error_rms = 1e-5", "output_error_rms = 0.0"),
        "budget.output_error_rms",
        Some((17, 20)),
        "must be greater than 0",
    );
    bad(
        &replace(
            FIR,
            "output_error_rms = 1e-5",
            "output_error_rms = 1e-5\noutput_error_max = -1.0",
        ),
        "budget.output_error_max",
        None,
        "greater than 0",
    );
    bad(
        &replace(
            FIR,
            "output_error_rms = 1e-5",
            "output_error_rms = 1e-5\npole_radius_max = 1.5",
        ),
        "budget.pole_radius_max",
        None,
        "in (0, 1]",
    );
    bad(
        &replace(
            FIR,
            "output_error_rms = 1e-5",
            "output_error_rms = 1e-5\noverflow = \"wrap\"",
        ),
        "budget.overflow",
        None,
        "not an overflow policy",
    );
}

#[test]
fn missing_required_fields() {
    bad(
        &replace(FIR, "output_error_rms = 1e-5\n", ""),
        "budget.output_error_rms",
        Some((16, 1)),
        "missing required field `output_error_rms`",
    );
    bad(
        &replace(FIR, "taps = [0.5, 0.5]\n", ""),
        "filter.taps",
        Some((12, 1)),
        "missing field `taps`, required for a `fir` filter",
    );
    bad(
        &replace(KALMAN, "r = 0.1\n", ""),
        "filter.r",
        None,
        "required for a `kalman` filter",
    );
    bad(
        &replace(FIR, "version = 1\n", ""),
        "version",
        None,
        "missing required field `version`",
    );
}

#[test]
fn version_and_types() {
    bad(
        &replace(FIR, "version = 1", "version = 2"),
        "version",
        Some((1, 11)),
        "spec version 2 is not supported",
    );
    bad(
        &replace(FIR, "version = 1", "version = \"1\""),
        "version",
        Some((1, 11)),
        "invalid type",
    );
    // h2_fusion is read now (gen/tests/fusion_spec.rs); a fusion spec without its
    // discretization is a located error.
    bad(
        &replace(
            &replace(FIR, "taps = [0.5, 0.5]\n", ""),
            "type = \"fir\"",
            "type = \"h2_fusion\"\nweight = { num = [1.0], den = [1.0] }",
        ),
        "filter.discretization",
        None,
        "is missing",
    );
    bad(
        &replace(
            FIR,
            "type = \"fir\"",
            "type = \"complementary\"\ncrossover_hz = 1000.0",
        ),
        "input",
        None,
        "a `complementary` filter has two inputs",
    );
    let d = bad(
        &replace(FIR, "type = \"fir\"", "type = \"iir\""),
        "filter.type",
        None,
        "unknown filter type `iir`",
    );
    assert!(d
        .help
        .unwrap_or_default()
        .contains("transfer_function, zpk, sos, fir, kalman"));
}

#[test]
fn kalman_rules() {
    bad(
        &replace(
            KALMAN,
            "discretization = \"zoh\"",
            "discretization = \"tustin\"",
        ),
        "filter.discretization",
        Some((19, 18)),
        "tustin is not available for a kalman plant",
    );
    bad(
        &replace(KALMAN, "r = 0.1", "r = [[1.0, 0.0], [0.0, 1.0]]"),
        "filter.r",
        None,
        "is 2 x 2 but must be 1 x 1 (c has 1 rows)",
    );
    bad(
        &replace(KALMAN, "r = 0.1", "r = 0.0"),
        "filter.r",
        None,
        "must be > 0",
    );
    bad(
        &replace(
            KALMAN,
            "q = 0.1",
            "g = [[1.0, 0.0], [0.0, 1.0]]\nq = [[1.0, 0.5], [0.4, 1.0]]",
        ),
        "filter.q[0][1]",
        None,
        "must be symmetric",
    );
    bad(
        &replace(
            KALMAN,
            "q = 0.1",
            "g = [[1.0, 0.0], [0.0, 1.0]]\nq = [[1.0, 2.0], [2.0, 1.0]]",
        ),
        "filter.q",
        None,
        "not positive semidefinite",
    );
    bad(
        &replace(
            KALMAN,
            "c = [[1.0, 0.0]]\nq = 0.1\nr = 0.1",
            "c = [[1.0, 0.0], [1.0, 0.0]]\ne = [[1.0, 0.0]]\nq = 0.1\nr = [[1.0, 1.0], [1.0, 1.0]]",
        ),
        "input",
        None,
        "3 inputs, but the spec declares 2",
    );
    let three = replace(
        KALMAN,
        "[[output]]",
        "[[input]]\nname = \"y2\"\nformat = \"s16.15\"\n\n[[output]]",
    );
    bad(
        &replace(
            &three,
            "c = [[1.0, 0.0]]\nq = 0.1\nr = 0.1",
            "c = [[1.0, 0.0], [1.0, 0.0]]\ne = [[1.0, 0.0]]\nq = 0.1\nr = [[1.0, 1.0], [1.0, 1.0]]",
        ),
        "filter.r",
        None,
        "not positive definite",
    );
    bad(
        &replace(KALMAN, "r = 0.1", "r = 0.1\nnoise = \"continuous\"")
            .replace("time = \"continuous\"\ndiscretization = \"zoh\"\n", ""),
        "filter.noise",
        None,
        "needs a continuous plant",
    );
    bad(
        &replace(KALMAN, "q = 0.1", "q = \"big\""),
        "filter.q",
        None,
        "expected a number (a multiple of the identity) or a matrix",
    );
}

#[test]
fn toml_syntax_error_has_position() {
    let d = spec_error(
        &replace(FIR, "taps = [0.5, 0.5]", "taps = [0.5 0.5]"),
        "examples/bad.toml",
    );
    assert_eq!((d.line, d.column), (Some(14), Some(9)), "{d}");
    assert!(d.message.starts_with("TOML syntax error"), "{d}");
    let d = spec_error(
        &replace(FIR, "name = \"lp\"", "name = lp"),
        "examples/bad.toml",
    );
    assert_eq!(d.line, Some(2), "{d}");
}

#[test]
fn json_variant() {
    let json = r#"{
  "version": 1, "name": "lp", "sample_rate_hz": 1000.0,
  "input": [{"name": "x", "format": "s16.15"}],
  "output": [{"name": "y"}],
  "filter": {"type": "fir", "taps": [0.5, 0.5]},
  "budget": {"output_error_rms": 1e-5}
}"#;
    let s = parse(json, Path::new("lp.json")).unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(s.inputs.len(), 1);
    assert_eq!(s.source.spans.get("filter.taps[1]"), Some(&(5, 43)));

    let d = spec_error(&json.replace("\"taps\"", "\"tapz\""), "lp.json");
    assert_eq!(d.field, "filter.tapz");
    assert!(d.message.contains("unknown field `tapz`"));
    assert_eq!(d.line, Some(5));

    let d = spec_error(&json.replace("[0.5, 0.5]", "[0.5, \"a\"]"), "lp.json");
    assert_eq!(d.field, "filter.taps[1]");
    assert_eq!(d.line, Some(5));

    let d = spec_error(&json.replace("[0.5, 0.5]", "[0.5, 0.5"), "lp.json");
    assert!(d.message.starts_with("JSON syntax error"), "{d}");
    assert_eq!(d.line, Some(5));

    let d = spec_error(&json.replace("\"s16.15\"", "\"q16\""), "lp.json");
    assert_eq!(d.field, "input[0].format");
    assert_eq!((d.line, d.column), (Some(3), Some(37)));
    assert_eq!(d.file, "lp.json");
}

#[test]
fn sos_rules() {
    let sos = replace(FIR, "type = \"fir\"\ntaps = [0.5, 0.5]", "type = \"sos\"\nsections = [[1.0, 0.0, 0.0, 1.0, -0.5, 0.0], [1.0, 2.0, 1.0, 0.0, 0.1, 0.2]]");
    bad(&sos, "filter.sections[1][3]", Some((14, 62)), "a0 is 0");
    let short = sos.replace(", [1.0, 2.0, 1.0, 0.0, 0.1, 0.2]", ", [1.0, 2.0]");
    bad(
        &short,
        "filter.sections[1]",
        None,
        "has 2 numbers; a section is [b0, b1, b2, a0, a1, a2]",
    );
    let ok = sos.replace("0.0, 0.1, 0.2]", "2.0, 0.1, 0.2]");
    let s = parse(&ok, Path::new("sos.toml")).unwrap_or_else(|e| panic!("{e}"));
    let qforge_gen::spec::FilterKind::Sos { sections } = &s.filter.kind else {
        panic!("not sos")
    };
    assert_eq!(sections[1], [0.5, 1.0, 0.5, 1.0, 0.05, 0.1]);
}

#[test]
fn zpk_rules() {
    let zpk = replace(
        FIR,
        "type = \"fir\"\ntaps = [0.5, 0.5]",
        "type = \"zpk\"\nzeros = [[-1.0, 0.0]]\npoles = [[0.5, 0.25], [0.5, -0.25]]\ngain = 0.1",
    );
    parse(&zpk, Path::new("z.toml")).unwrap_or_else(|e| panic!("{e}"));
    bad(
        &zpk.replace("[0.5, -0.25]", "[0.5, -0.2]"),
        "filter.poles[0]",
        Some((15, 10)),
        "has no conjugate [0.5, -0.25]",
    );
    bad(
        &zpk.replace("[[-1.0, 0.0]]", "[[-1.0, 0.0], [1.0, 0.0], [0.0, 0.0]]"),
        "filter.zeros",
        None,
        "has 3 zeros but filter.poles has only 2",
    );
    bad(
        &zpk.replace("[[-1.0, 0.0]]", "[[-1.0]]"),
        "filter.zeros[0]",
        None,
        "a root is written [re, im]",
    );
}

#[test]
fn transfer_function_rules() {
    let tf = replace(SS, "a = [[-1.0, 0.0], [0.0, -2.0]]\nb = [[1.0, 0.5], [0.0, 1.0]]\nc = [[1.0, 1.0]]\nd = [[0.0, 0.0]]", "num = [1.0, 2.0]\nden = [1.0, 3.0]")
        .replace("type = \"state_space\"", "type = \"transfer_function\"");
    bad(
        &tf,
        "input[1]",
        Some((9, 1)),
        "single-input single-output but the spec declares 2 inputs",
    );
    let siso = tf.replace("[[input]]\nname = \"y_b\"\nformat = \"s16.15\"\n\n", "");
    let s = parse(&siso, Path::new("tf.toml")).unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(s.filter.kind.type_name(), "transfer_function");
    bad(
        &siso.replace("num = [1.0, 2.0]", "num = [1.0, 2.0, 3.0]"),
        "filter.num",
        None,
        "improper: numerator degree 2 exceeds denominator degree 1",
    );
    bad(
        &siso.replace("den = [1.0, 3.0]", "den = [0.0, 3.0]"),
        "filter.den[0]",
        None,
        "leading denominator coefficient is 0",
    );
    // Leading zeros of num are dropped before the properness check.
    parse(
        &siso.replace("num = [1.0, 2.0]", "num = [0.0, 1.0, 2.0]"),
        Path::new("tf.toml"),
    )
    .unwrap_or_else(|e| panic!("{e}"));
}

#[test]
fn target_values() {
    let t = replace(
        FIR,
        "[budget]",
        "[target]\nmultiplier = \"25x18\"\nrounding = \"floor\"\n\n[budget]",
    );
    let s = parse(&t, Path::new("t.toml")).unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(s.target.multiplier, (18, 25));
    assert_eq!(s.target.rounding, qforge_model::Rounding::Floor);
    bad(
        &t.replace("25x18", "25x0"),
        "target.multiplier",
        Some((17, 14)),
        "`25x0` is not a multiplier size",
    );
    bad(
        &t.replace("\"floor\"", "\"even\""),
        "target.rounding",
        None,
        "not a rounding mode",
    );
}

#[test]
fn no_ports() {
    bad(
        &replace(FIR, "[[output]]\nname = \"y\"\n", ""),
        "output",
        Some((1, 1)),
        "declares no outputs",
    );
    bad(
        &replace(FIR, "[[input]]\nname = \"x\"\nformat = \"s16.15\"\n", ""),
        "input",
        Some((1, 1)),
        "declares no inputs",
    );
}

#[test]
fn budget_overflow_and_stimulus_keys() {
    let with = |keys: &str| {
        replace(
            FIR,
            "output_error_rms = 1e-5",
            &format!("output_error_rms = 1e-5\n{keys}"),
        )
    };
    // saturate_internal needs its sigma, and only it takes one.
    let d = bad(
        &with("overflow = \"saturate_internal\""),
        "budget.overflow_sigma",
        None,
        "needs the number of standard deviations",
    );
    assert!(d.help.unwrap().contains("overflow_sigma = 4.5"));
    bad(
        &with("overflow = \"saturate\"\noverflow_sigma = 4.5"),
        "budget.overflow_sigma",
        Some((19, 18)),
        "this spec has overflow = \"saturate\"",
    );
    bad(
        &with("overflow = \"saturate_internal\"\noverflow_sigma = 0"),
        "budget.overflow_sigma",
        Some((19, 18)),
        "greater than 0",
    );
    // A guarantee needs nodes that never overflow: fine with saturate, not with
    // saturate_internal.
    let d = bad(
        &with("overflow = \"saturate_internal\"\noverflow_sigma = 4.5\noutput_error_max = 1e-4"),
        "budget.output_error_max",
        Some((20, 20)),
        "saturate_internal",
    );
    assert!(d.help.unwrap().contains("clipped float reference"));
    let s = parse(
        &with("overflow = \"saturate\"\noutput_error_max = 1e-4\noutput_error_dc = 2e-5\noutput_error_rms_chirp = 3e-5\noutput_error_rms_step = 4e-5"),
        Path::new("ok.toml"),
    )
    .unwrap();
    let b = &s.budget;
    assert_eq!(b.overflow, qforge_gen::spec::OverflowPolicy::Saturate);
    assert_eq!(
        (b.output_error_max, b.output_error_dc),
        (Some(1e-4), Some(2e-5))
    );
    assert_eq!(b.stimulus_rms_limit("chirp"), Some((3e-5, true)));
    assert_eq!(
        b.stimulus_rms_limit("sine"),
        Some((3.0 * 1e-5, false)),
        "3 x the RMS budget"
    );
    assert_eq!(b.stimulus_rms_limit("step"), Some((4e-5, true)));
    assert_eq!(b.stimulus_rms_limit("noise"), Some((1e-5, true)));
    assert_eq!(b.stimulus_rms_limit("dc"), None);
    // With overflow = never nothing clips: no default per-stimulus limit.
    let s = parse(FIR, Path::new("ok.toml")).unwrap();
    assert_eq!(s.budget.stimulus_rms_limit("sine"), None);
    assert_eq!(s.budget.overflow_sigma, None);
    for key in [
        "output_error_dc",
        "output_error_rms_chirp",
        "output_error_rms_sine",
        "output_error_rms_step",
    ] {
        bad(
            &with(&format!("{key} = -1e-5")),
            &format!("budget.{key}"),
            Some((18, key.len() + 4)),
            "greater than 0",
        );
    }
    let d = bad(
        &with("overflow = \"clamp\""),
        "budget.overflow",
        None,
        "not an overflow policy",
    );
    assert!(d.help.unwrap().contains("saturate_internal"));
}

#[test]
fn budget_errors_do_not_stop_the_filter_reader() {
    use qforge_gen::spec::parse_filter;
    for text in [
        replace(FIR, "output_error_rms = 1e-5", "output_error_rms = -1e-5"),
        replace(
            FIR,
            "output_error_rms = 1e-5",
            "output_error_rms = 1e-5\nsurprise = 2",
        ),
        replace(FIR, "[budget]\noutput_error_rms = 1e-5\n", ""),
        replace(
            FIR,
            "output_error_rms = 1e-5",
            "overflow = \"saturate_internal\"\noutput_error_rms = 1e-5",
        ),
    ] {
        let s = parse_filter(&text, Path::new("f.toml")).unwrap_or_else(|e| panic!("{e}\n{text}"));
        assert!(s.budget.output_error_rms.is_nan(), "the placeholder budget");
        assert!(s.budget.require("f.toml").is_err());
        let d = spec_error(&text, "f.toml");
        assert!(d.field.starts_with("budget"), "{d}");
    }
    // A missing [budget] names the table.
    let d = bad(
        &replace(FIR, "[budget]\noutput_error_rms = 1e-5\n", ""),
        "budget",
        Some((1, 1)),
        "no [budget] table",
    );
    assert!(d.help.unwrap().contains("output_error_rms"));
    // Filter errors still stop it.
    assert!(parse_filter(
        &replace(FIR, "taps = [0.5, 0.5]", "taps = []"),
        Path::new("f.toml")
    )
    .is_err());
    // A valid budget is kept.
    let s = parse_filter(FIR, Path::new("f.toml")).unwrap();
    assert_eq!(s.budget.output_error_rms, 1e-5);
}
