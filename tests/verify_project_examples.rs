//! `qforge design` then `qforge verify` on the project's own examples, the spec types that
//! qforge designs from models (`h2_fusion`, `hinf_fusion`, `complementary`, the Kalman
//! variants, `inverse`), with the real tools: every backend must match the bit-true model on
//! every sample. The shared examples are in `tests/verify_examples.rs`; this file is separate
//! so the two lists can change independently.
//!
//! Left out: `complementary_fir` (66 states: its co-simulation alone would take a large part
//! of the CI time; it designs and meets its budget in `gen/tests/fusion_misc.rs`).

mod common;
use common::*;

/// Project examples deliberately not co-simulated (see the module documentation).
const NOT_VERIFIED: [&str; 1] = ["complementary_fir"];

fn design_and_verify_project(name: &str) {
    let dir = tempdir();
    let out = dir.path().join(name);
    let spec = root().join("examples").join(format!("{name}.toml"));
    let t = std::time::Instant::now();
    let o = qforge(&[
        "design",
        spec.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--quiet",
    ]);
    assert!(
        o.status.success(),
        "{name}: design failed: {}",
        String::from_utf8_lossy(&o.stderr)
    );
    let designed = t.elapsed().as_secs_f64();
    let o = qforge(&["verify", out.to_str().unwrap()]);
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(
        o.status.success(),
        "{name}: verify exit {:?}\n{stdout}\n{}",
        o.status.code(),
        String::from_utf8_lossy(&o.stderr)
    );
    for backend in ["icarus", "verilator", "ghdl", "gcc", "gcc-asan-ubsan"] {
        assert!(
            stdout
                .lines()
                .any(|l| l.starts_with("PASS") && l.contains(backend)),
            "{name}: no passing {backend} run:\n{stdout}"
        );
    }
    assert!(
        !stdout.lines().any(|l| l.starts_with("FAIL")),
        "{name}:\n{stdout}"
    );
    assert!(
        stdout.contains("/gaps"),
        "{name}: en pulsed with gaps was not exercised"
    );
    let r: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("report.json")).unwrap()).unwrap();
    assert_eq!(r["verified"], true, "{name}: {}", r["violations"]);
    assert!(
        r["synthesis"]["generic"]["cells"].as_u64().unwrap() > 0,
        "{name}: synthesis figures missing"
    );
    eprintln!(
        "{name}: design {designed:.1} s, design + verify {:.1} s",
        t.elapsed().as_secs_f64()
    );
}

/// One test per example, and `VERIFIED`: the project examples co-simulated here.
macro_rules! examples {
    ($($name:ident),*) => {
        const VERIFIED: &[&str] = &[$(stringify!($name)),*];
        $( #[test] fn $name() { design_and_verify_project(stringify!($name)); } )*
    };
}

examples!(
    complementary_iir2,
    h2_fusion_thesis,
    hinf_fusion_thesis,
    inverse_g4,
    kalman_colored,
    kalman_weighted_gmr_sg
);

#[test]
fn every_project_example_is_verified_or_excluded() {
    let shared: Vec<String> = example_names();
    let mut own: Vec<String> = std::fs::read_dir(root().join("examples"))
        .unwrap()
        .filter_map(|e| {
            let p = e.unwrap().path();
            (p.extension()? == "toml").then(|| p.file_stem().unwrap().to_string_lossy().into())
        })
        .filter(|n| !shared.contains(n))
        .collect();
    own.sort();
    let mut listed: Vec<String> = VERIFIED
        .iter()
        .chain(NOT_VERIFIED.iter())
        .map(|s| s.to_string())
        .collect();
    listed.sort();
    assert_eq!(
        own, listed,
        "examples/ beyond the shared set must be listed in VERIFIED (and get a test) or NOT_VERIFIED"
    );
}
