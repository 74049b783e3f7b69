//! Bad input through the command line: clear errors, exit code 2, JSON under --json, and
//! no output file left behind.

mod common;
use common::*;
use serde_json::Value;

const GOOD: &str = r#"version = 1
name = "lp1"
sample_rate_hz = 1000.0

[[input]]
name = "u"
format = "s16.15"

[[output]]
name = "y"

[filter]
type = "state_space"
a = [[0.5]]
b = [[0.5]]
c = [[1.0]]

[budget]
output_error_rms = 1e-4
"#;

fn write(dir: &tempfile::TempDir, name: &str, text: &str) -> String {
    let p = dir.path().join(name);
    std::fs::write(&p, text).unwrap();
    p.to_str().unwrap().to_string()
}

#[test]
fn good_spec_checks() {
    let dir = tempdir();
    let p = write(&dir, "good.toml", GOOD);
    let o = qforge(&["check", &p]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let o = qforge(&["check", &p, "--json"]);
    let v: Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(v["ok"], true);
    assert_eq!(v["n_states"], 1);
}

/// (description, replaced text, replacement, expected field, message fragment)
const CASES: &[(&str, &str, &str, &str, &str)] = &[
    ("unknown field", "sample_rate_hz = 1000.0", "sample_rate_hz = 1000.0\nsampel = 3", "sampel", "unknown field"),
    ("wrong b rows", "b = [[0.5]]", "b = [[0.5], [1.0]]", "filter.b", "row"),
    ("unstable filter", "a = [[0.5]]", "a = [[1.5]]", "filter", "unstable"),
    ("continuous without discretization", "type = \"state_space\"", "type = \"state_space\"\ntime = \"continuous\"", "filter.discretization", ""),
    ("discretization on discrete", "type = \"state_space\"", "type = \"state_space\"\ndiscretization = \"zoh\"", "filter.discretization", ""),
    ("bad format string", "format = \"s16.15\"", "format = \"q16.15\"", "input[0].format", "q16.15"),
    ("reserved name", "name = \"lp1\"", "name = \"module\"", "name", "reserved"),
    ("double underscore", "name = \"u\"", "name = \"in__a\"", "input[0].name", ""),
    ("non-positive budget", "output_error_rms = 1e-4", "output_error_rms = -1e-4", "budget.output_error_rms", ""),
    ("prewarp with zoh", "type = \"state_space\"", "type = \"state_space\"\ntime = \"continuous\"\ndiscretization = \"zoh\"\nprewarp_hz = 10.0", "filter.prewarp_hz", ""),
    ("non-finite number", "a = [[0.5]]", "a = [[nan]]", "filter.a", ""),
    ("missing budget field", "output_error_rms = 1e-4", "pole_radius_max = 0.9", "budget", "output_error_rms"),
];

#[test]
fn bad_specs_exit_2_with_located_errors() {
    let dir = tempdir();
    for (i, (what, from, to, field, frag)) in CASES.iter().enumerate() {
        assert!(GOOD.contains(from), "{what}: pattern not in the good spec");
        let text = GOOD.replacen(from, to, 1);
        let p = write(&dir, &format!("bad{i}.toml"), &text);
        let o = qforge(&["check", &p]);
        assert_eq!(
            o.status.code(),
            Some(2),
            "{what}: exit code; stderr {}",
            String::from_utf8_lossy(&o.stderr)
        );
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(
            err.contains(&p),
            "{what}: error does not name the file: {err}"
        );
        assert!(
            err.contains(field),
            "{what}: error does not name `{field}`: {err}"
        );
        assert!(
            err.to_lowercase().contains(&frag.to_lowercase()),
            "{what}: error lacks `{frag}`: {err}"
        );
        assert!(!err.contains("panicked"), "{what}: panic: {err}");
        let o = qforge(&["check", &p, "--json"]);
        assert_eq!(o.status.code(), Some(2), "{what}: --json exit code");
        let v: Value = serde_json::from_slice(&o.stdout).unwrap_or_else(|e| {
            panic!(
                "{what}: --json output is not JSON ({e}): {}",
                String::from_utf8_lossy(&o.stdout)
            )
        });
        assert_eq!(v["ok"], false);
        assert_eq!(v["error"]["file"], Value::String(p.clone()), "{what}");
        assert!(
            v["error"]["field"].as_str().unwrap().starts_with(field),
            "{what}: field {}",
            v["error"]["field"]
        );
        assert!(
            v["error"]["line"].is_u64(),
            "{what}: TOML errors carry a line: {v}"
        );
    }
}

#[test]
fn missing_file_and_usage_errors() {
    let o = qforge(&["check", "does/not/exist.toml"]);
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("does/not/exist.toml"));
    let o = qforge(&["frobnicate"]);
    assert_eq!(o.status.code(), Some(2));
    let o = qforge(&[
        "simulate",
        "examples/kalman_act3.toml",
        "--input",
        "x.csv",
        "--output",
        "y.csv",
    ]);
    assert_eq!(
        o.status.code(),
        Some(2),
        "a spec without --float is a usage error"
    );
    for cmd in ["check", "inspect", "simulate"] {
        let o = qforge(&[cmd, "--help"]);
        assert!(o.status.success(), "{cmd} --help");
    }
}

#[test]
fn csv_with_wrong_columns_is_an_error_and_leaves_no_output() {
    let dir = tempdir();
    let spec = write(&dir, "good.toml", GOOD);
    let out = dir.path().join("out.csv");
    for (what, csv, frag) in [
        ("missing column", "v\n0.1\n", "missing column `u`"),
        ("extra column", "u,v\n0.1,0.2\n", "unexpected column `v`"),
        ("duplicate column", "u,u\n0.1,0.2\n", "duplicate column `u`"),
        ("not a number", "u\nabc\n", "not a number"),
    ] {
        let inp = write(&dir, "in.csv", csv);
        let o = qforge(&[
            "simulate",
            &spec,
            "--float",
            "--input",
            &inp,
            "--output",
            out.to_str().unwrap(),
        ]);
        assert_eq!(o.status.code(), Some(2), "{what}");
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(
            err.contains(frag) && err.contains("in.csv"),
            "{what}: {err}"
        );
        assert!(!out.exists(), "{what}: an output file was left behind");
    }
    // Saturating real inputs are counted and reported.
    let inp = write(&dir, "in.csv", "u\n0.5\n3.0\n-7\n");
    let o = qforge(&[
        "simulate",
        &spec,
        "--float",
        "--input",
        &inp,
        "--output",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success());
    assert!(
        String::from_utf8_lossy(&o.stderr).contains("u: 2"),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
    let (h, rows) = read_csv(&out);
    assert_eq!(h, vec!["y"]);
    // y[0] = 0 (zero state, c x), y[1] = 0.5 * 0.5
    assert_eq!(rows[0][0], 0.0);
    assert_eq!(rows[1][0], 0.25);
}

#[test]
fn analyze_bad_data_exits_2_naming_file_and_column() {
    let dir = tempdir();
    let out = dir.path().join("out");
    let out = out.to_str().unwrap();
    let bad = write(&dir, "bad.csv", "a,b\n1,x\n");
    let o = qforge(&["analyze", "--input", &bad, "--rate", "1000", "--out", out]);
    assert_eq!(o.status.code(), Some(2));
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(e.contains("bad.csv") && e.contains("column `b`"), "{e}");
    let short = write(&dir, "short.csv", "a\n1\n2\n");
    let o = qforge(&["analyze", "--input", &short, "--rate", "1000", "--out", out]);
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("too short"));
    let o = qforge(&[
        "analyze",
        "--input",
        &short,
        "--rate",
        "1000",
        "--columns",
        "z",
        "--out",
        out,
    ]);
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("missing column `z`"));
}
