//! `qforge design` then `qforge verify` on linear-phase FIRs (issue 15 item 5, issue 14
//! item 3): the optimizer picks `fir_symmetric` (pre-adders, one multiplier per tap pair),
//! and every backend (Icarus, Verilator, GHDL, gcc, clang and the sanitizers) must match the
//! bit-true model on every sample of every vector. The antisymmetric Hilbert transformer
//! takes the pre-adder's subtraction (a `-1` weight) through every backend.

mod common;
use common::*;

fn design_and_verify(spec: &str, multipliers: u64) {
    let d = design(&root().join("tests/data").join(spec), &[]);
    let dj = d.design_json();
    assert_eq!(dj["realization"], "fir_symmetric", "{spec}");
    let r = d.report();
    let got = r["cost"]["multipliers"].as_u64().unwrap();
    assert!(
        got <= multipliers,
        "{spec}: {got} multipliers, at most {multipliers} expected (one per tap pair)"
    );
    let r = assert_verify_passes(&d);
    assert_eq!(r["verified"], true, "{spec}: {}", r["violations"]);
}

/// 15 taps, symmetric: 7 pairs and the centre tap, at most 8 multipliers (one pair is
/// 4e-18, which the optimizer drops).
#[test]
fn symmetric_fir15_cosimulates_on_every_backend() {
    design_and_verify("freq_fir15.toml", 8);
}

/// 21 taps, antisymmetric (type III, zero centre tap): 10 pairs, of which the even ones are
/// float noise (1e-16), so at most 10 multipliers.
#[test]
fn antisymmetric_hilbert21_cosimulates_on_every_backend() {
    design_and_verify("freq_hilbert21.toml", 10);
}
