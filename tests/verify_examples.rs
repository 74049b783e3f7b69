//! `qforge design --clock-hz 100e6 --device ice40` (the README's folded designs: `auto`
//! folds every shared example at that clock) then `qforge verify` on every shared example,
//! with the real tools: Icarus Verilog, Verilator (simulation and -Wall lint), GHDL, gcc
//! and clang, plain and with the sanitizers, Yosys synthesis and the Cortex-M4 cross build.
//! Every backend must match the bit-true model on every sample of every vector, the HDL
//! with `en` held high and pulsed with gaps. The designs come from the shared cache of
//! `tests/common` (the synth tier and `hdl_golden` use the same folders).

mod common;
use common::*;

fn folded_verifies(name: &str) {
    let d = design_example(name, &FOLDED);
    let r = assert_verify_passes(&d);
    // At 100 MHz every shared example (0.1 to 1 MSPS) folds: one DSP-sized unit or a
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
    assert!(
        d.read(&format!("hdl/{name}.v"))
            .contains("output wire ready"),
        "{name}: no ready port"
    );
}

/// The parallel datapath (`qforge design` without a clock, as `hdl/<example>/` holds it)
/// through `qforge verify`: a soak (`scripts/soak.sh`), since CI's budget goes to the
/// folded designs; the random-filter property test co-simulates the parallel datapath in
/// CI.
fn parallel_verifies(name: &str) {
    let d = design_example(name, &[]);
    let r = assert_verify_passes(&d);
    assert_eq!(r["architecture"], "parallel", "{name}");
    assert_eq!(r["clocks_per_sample"].as_u64(), Some(1), "{name}");
}

macro_rules! examples {
    ($($name:ident),*) => {
        $( #[test] fn $name() { folded_verifies(stringify!($name)); } )*
        /// `parallel::<example>`: the soak's parallel designs.
        mod parallel {
            $(
                #[test]
                #[ignore = "soak: scripts/soak.sh co-simulates the parallel designs"]
                fn $name() { super::parallel_verifies(stringify!($name)); }
            )*
        }
    };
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
    assert_eq!(example_names(), SHARED.to_vec());
}

#[test]
fn verify_without_generated_code_is_a_usage_error() {
    let d = design_example("complementary_1k", &[]);
    std::fs::remove_dir_all(d.dir.join("hdl")).unwrap();
    let o = qforge(&["verify", d.arg()]);
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("hdl/ missing"));
}
