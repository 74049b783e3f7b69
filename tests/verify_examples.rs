//! `qforge design --clock-hz 100e6` (architecture `auto`: the folded datapath wherever it
//! is cheaper at that clock) then `qforge verify` on every shared example, with the real tools:
//! Icarus Verilog, Verilator (simulation and -Wall lint), GHDL, gcc (and clang), plain and
//! with the sanitizers, Yosys synthesis and the Cortex-M4 cross build. Every backend must
//! match the bit-true model on every sample.

mod common;
use common::*;
use serde_json::Value;

fn design_and_verify(name: &str) {
    let dir = tempdir();
    let out = dir.path().join(name);
    let spec = root().join("examples").join(format!("{name}.toml"));
    let o = qforge(&[
        "design",
        spec.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--quiet",
        "--clock-hz",
        "100e6",
    ]);
    assert!(
        o.status.success(),
        "{name}: design failed: {}",
        String::from_utf8_lossy(&o.stderr)
    );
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
    let r: Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("report.json")).unwrap()).unwrap();
    assert!(
        r["synthesis"]["generic"]["cells"].as_u64().unwrap() > 0,
        "{name}: synthesis figures missing"
    );
    assert!(r["synthesis"]["generic"]["multipliers"].is_u64());
    // At 100 MHz every shared example (0.5 to 2.5 MSPS) folds: one DSP-sized unit or a
    // few instead of one multiplier per product.
    assert_eq!(
        r["architecture"], "folded",
        "{name}: {}",
        r["architecture_choice"]
    );
    let cps = r["clocks_per_sample"].as_u64().unwrap();
    assert!(cps > 1);
    assert_eq!(r["latency"].as_u64().unwrap(), cps + 1);
    let rate = r["architecture_choice"]["clocks_available"]
        .as_u64()
        .unwrap();
    assert!(
        cps <= rate,
        "{name}: {cps} clocks per sample, {rate} available"
    );
    let verilog = std::fs::read_to_string(out.join("hdl").join(format!("{name}.v"))).unwrap();
    assert!(
        verilog.contains("output wire ready"),
        "{name}: no ready port"
    );
}

macro_rules! examples {
    ($($name:ident),*) => { $( #[test] fn $name() { design_and_verify(stringify!($name)); } )* };
}

examples!(
    compensator_g4,
    complementary_1k,
    h2_fusion_dyn,
    h2_fusion_k1k2,
    kalman_act3,
    kalman_act3_kalmd,
    kalman_fusion_gmr_sg,
    sensor_gmr8,
    sensor_sg8,
    stm32_kalman6
);

#[test]
fn every_shared_example_has_a_verify_test() {
    let listed = [
        "compensator_g4",
        "complementary_1k",
        "h2_fusion_dyn",
        "h2_fusion_k1k2",
        "kalman_act3",
        "kalman_act3_kalmd",
        "kalman_fusion_gmr_sg",
        "sensor_gmr8",
        "sensor_sg8",
        "stm32_kalman6",
    ];
    assert_eq!(example_names(), listed.to_vec());
}

#[test]
fn verify_without_generated_code_is_a_usage_error() {
    let dir = tempdir();
    let out = dir.path().join("d");
    let o = qforge(&[
        "design",
        root()
            .join("examples/complementary_1k.toml")
            .to_str()
            .unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--quiet",
    ]);
    assert!(o.status.success());
    std::fs::remove_dir_all(out.join("hdl")).unwrap();
    let o = qforge(&["verify", out.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("hdl/ missing"));
}
