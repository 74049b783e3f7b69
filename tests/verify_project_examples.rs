//! `qforge design` then `qforge verify` on the project's own examples, the spec types that
//! qforge designs from models (`h2_fusion`, `hinf_fusion`, `complementary`, the Kalman
//! variants, `inverse`), with the real tools: every backend must match the bit-true model on
//! every sample of every vector. The shared examples are in `tests/verify_examples.rs`; this
//! file is separate so the two lists can change independently.
//!
//! Left out: `complementary_fir` (66 states: its co-simulation alone would take a large part
//! of the CI time; it designs and meets its budget in `gen/tests/fusion_misc.rs`, and
//! `scripts/soak.sh` co-simulates it).

mod common;
use common::*;

/// Project examples deliberately not co-simulated here (see the module documentation).
const NOT_VERIFIED: [&str; 1] = ["complementary_fir"];

fn design_and_verify_project(name: &str) {
    let d = design_example(name, &[]);
    let r = assert_verify_passes(&d);
    assert_eq!(r["verified"], true, "{name}: {}", r["violations"]);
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

/// The soak (`scripts/soak.sh`): the 66-state complementary FIR, every backend.
#[test]
#[ignore = "soak: 66 states, minutes of co-simulation; scripts/soak.sh runs it"]
fn complementary_fir() {
    design_and_verify_project("complementary_fir");
}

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
