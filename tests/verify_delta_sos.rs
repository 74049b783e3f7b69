//! The delta-operator cascade `delta_sos` (issue 15 item 1) through `qforge design` and
//! `qforge verify`, on a low-pass whose poles lie 6.3e-4 from z = 1
//! (`tests/data/highrate/lp100_1msps.toml`): the optimizer picks it because it is cheaper
//! than every shift-operator form (`--no-delta` designs the same spec without the delta
//! forms, for the comparison), two designs, a few seconds in CI; and (ignored in CI: 35 s of CPU, run by
//! `bash scripts/soak.sh delta`) every backend (Icarus, Verilator, GHDL, gcc, clang, rustc
//! and the sanitizers) matches the bit-true model on every sample of every vector. In CI the
//! random co-simulation (`tests/random_filters_cosim.rs`) draws `delta_sos` on every backend.

mod common;
use common::*;

fn spec() -> std::path::PathBuf {
    root().join("tests/data/highrate/lp100_1msps.toml")
}

#[test]
fn delta_sos_is_chosen_where_cheaper() {
    let with = design(&spec(), &[]);
    let without = design(&spec(), &["--no-delta"]);
    let (rw, ro) = (with.report(), without.report());
    assert_eq!(with.design_json()["realization"], "delta_sos");
    let chosen = ro["realization"].as_str().unwrap();
    assert!(!chosen.starts_with("delta_"), "--no-delta chose {chosen}");
    let names = |r: &serde_json::Value| -> Vec<String> {
        r["candidates"]
            .as_array()
            .unwrap()
            .iter()
            .map(|c| c["realization"].as_str().unwrap().to_string())
            .collect()
    };
    assert!(names(&rw).iter().any(|n| n == "delta_sos"));
    assert!(!names(&ro).iter().any(|n| n.starts_with("delta_")));
    let dsp = |r: &serde_json::Value| r["cost"]["dsp_blocks"].as_u64().unwrap();
    assert!(
        dsp(&rw) < dsp(&ro),
        "delta_sos {} DSP blocks, without the delta forms ({chosen}) {}",
        dsp(&rw),
        dsp(&ro)
    );
    assert_eq!(rw["verified"], true);
}

#[test]
#[ignore = "qforge verify on every backend, 35 s of CPU: bash scripts/soak.sh delta"]
fn delta_sos_design_is_bit_exact_on_every_backend() {
    let with = design(&spec(), &[]);
    assert_eq!(with.design_json()["realization"], "delta_sos");
    assert_verify_passes(&with);
}
