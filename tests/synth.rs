//! `qforge synth`: Yosys and nextpnr-ice40 figures of a small design, and its errors.

mod common;
use common::*;
use serde_json::Value;

fn num(v: &Value, key: &str) -> f64 {
    v.get(key)
        .and_then(Value::as_f64)
        .unwrap_or_else(|| panic!("`{key}` missing or not a number in {v}"))
}

#[test]
fn synth_reports_cells_and_fmax_of_a_small_design() {
    let d = design(&root().join("tests/data/synth_lp1.toml"), &[]);
    let out = &d.dir;
    let report_path = out.join("report.json");
    let before: Value =
        serde_json::from_str(&std::fs::read_to_string(&report_path).unwrap()).unwrap();

    let o = qforge(&["synth", out.to_str().unwrap(), "--json"]);
    let stdout = String::from_utf8_lossy(&o.stdout);
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert_eq!(
        o.status.code(),
        Some(0),
        "qforge synth: the one-state filter fits the UP5K and meets 1 MSPS\n{stdout}{stderr}"
    );
    let printed: Value = serde_json::from_str(&stdout).expect("--json prints one JSON object");

    let report: Value =
        serde_json::from_str(&std::fs::read_to_string(&report_path).unwrap()).unwrap();
    // Every key of the report is kept.
    for k in before.as_object().unwrap().keys() {
        assert!(report.get(k).is_some(), "report.json lost `{k}`");
    }
    let synth = &report["synthesis"];
    assert_eq!(
        synth, &printed["synthesis"],
        "--json prints what report.json gets"
    );

    let design: Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("design.json")).unwrap()).unwrap();
    let cps = num(&design, "clocks_per_sample");
    let rate = num(&design, "sample_rate_hz");

    let ice = &synth["ice40"];
    let mac = num(ice, "sb_mac16");
    let luts = num(ice, "luts");
    let fmax = num(ice, "fmax_mhz");
    let max_rate = num(ice, "max_sample_rate_hz");
    assert!((0.0..=8.0).contains(&mac), "sb_mac16 {mac}");
    assert!(luts > 0.0 && luts <= 5280.0, "luts {luts}");
    assert!(num(ice, "flip_flops") > 0.0);
    assert!(
        num(ice, "luts_no_dsp") >= luts,
        "no DSPs: the multipliers go to LUTs"
    );
    assert!(fmax > 0.0 && fmax < 1000.0, "fmax_mhz {fmax}");
    assert_eq!(
        max_rate,
        fmax * 1e6 / cps,
        "max_sample_rate_hz = fmax / clocks_per_sample"
    );
    assert_eq!(ice["meets_sample_rate"], Value::Bool(max_rate >= rate));
    assert_eq!(ice["device"], "iCE40 UP5K SG48");
    assert!(ice["note"].as_str().unwrap().contains("wrapper"));

    let x = &synth["xilinx7"];
    assert!(num(x, "dsp48") >= 0.0);
    assert!(num(x, "luts") > 0.0);
    assert!(num(x, "flip_flops") > 0.0);

    // The wrapper and the constraints are in hdl/.
    let top = std::fs::read_to_string(out.join("hdl/synth_lp1_ice40_top.v")).unwrap();
    assert!(top.starts_with("// synth_lp1_ice40_top: place-and-route wrapper"));
    assert!(top.contains("synth_lp1 core ("));
    let sdc = std::fs::read_to_string(out.join("hdl/synth_lp1.sdc")).unwrap();
    assert!(sdc.contains("create_clock -name clk -period"), "{sdc}");
    assert!(sdc.contains("Multicycle"), "{sdc}");

    // No build product in the folder.
    let mut names: Vec<String> = std::fs::read_dir(out.join("hdl"))
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    names.sort();
    assert!(
        names
            .iter()
            .all(|n| !n.ends_with(".json") && !n.ends_with(".log") && !n.starts_with('.')),
        "{names:?}"
    );

    // Without the Verilog: a usage error naming the file, nothing written.
    std::fs::remove_file(out.join("hdl/synth_lp1.sdc")).unwrap();
    std::fs::remove_file(out.join("hdl/synth_lp1.v")).unwrap();
    let o = qforge(&["synth", out.to_str().unwrap()]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(
        err.contains("synth_lp1.v") && err.contains("qforge design"),
        "{err}"
    );
    assert!(!out.join("hdl/synth_lp1.sdc").exists());
}

#[test]
fn synth_without_a_design_folder_is_a_usage_error() {
    let dir = tempdir();
    let missing = dir.path().join("nothing_here");
    let o = qforge(&["synth", missing.to_str().unwrap()]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(err.contains("nothing_here"), "{err}");
    assert!(
        err.contains("design.json") && err.contains("qforge design"),
        "{err}"
    );
    assert!(!missing.exists(), "nothing is created");

    let o = qforge(&["synth", dir.path().to_str().unwrap(), "--device", "ecp5"]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(err.contains("ice40") && err.contains("xilinx7"), "{err}");
}

#[test]
fn synth_without_the_tools_names_the_debian_package() {
    let dir = tempdir();
    let d = design(&root().join("tests/data/synth_lp1.toml"), &[]);
    let out = &d.dir;
    let o = std::process::Command::new(env!("CARGO_BIN_EXE_qforge"))
        .args(["synth", out.to_str().unwrap()])
        .current_dir(root())
        .env("PATH", dir.path())
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(
        err.contains("yosys") && err.contains("apt-get install"),
        "{err}"
    );
    assert!(!out.join("hdl/synth_lp1.sdc").exists(), "nothing written");
}

/// Issue 7's acceptance: the 3rd-order Kalman filter and the H2 fusion filter, designed
/// for a 100 MHz clock on iCE40 (`auto` folds them), fit an iCE40 UP5K (at most 8
/// SB_MAC16, under its 5280 LUTs) and meet their sample rates at the fmax nextpnr reports.
fn fits_the_up5k(name: &str) {
    let d = design_example(name, &FOLDED);
    let out = &d.dir;
    let o = qforge(&["synth", out.to_str().unwrap(), "--device", "ice40"]);
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert_eq!(
        o.status.code(),
        Some(0),
        "{name}: {stdout}{}",
        String::from_utf8_lossy(&o.stderr)
    );
    let r: Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("report.json")).unwrap()).unwrap();
    assert_eq!(r["architecture"], "folded");
    let ice = &r["synthesis"]["ice40"];
    let macs = num(ice, "sb_mac16");
    assert!((1.0..=8.0).contains(&macs), "{name}: {ice}");
    assert!(num(ice, "luts") < 5280.0, "{name}: {ice}");
    let d: Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("design.json")).unwrap()).unwrap();
    let rate = num(&d, "sample_rate_hz");
    let max_rate = num(ice, "max_sample_rate_hz");
    assert!(max_rate >= rate, "{name}: {max_rate} < {rate}: {ice}");
    assert_eq!(ice["meets_sample_rate"], true);
    // The schedule was sized for a clock the part reaches.
    let sched_clock = num(&r["architecture_choice"], "schedule_clock_hz");
    assert!(num(ice, "fmax_mhz") * 1e6 >= sched_clock, "{name}: {ice}");
}

#[test]
fn kalman_act3_fits_an_ice40_up5k() {
    fits_the_up5k("kalman_act3");
}

#[test]
fn h2_fusion_k1k2_fits_an_ice40_up5k() {
    fits_the_up5k("h2_fusion_k1k2");
}
