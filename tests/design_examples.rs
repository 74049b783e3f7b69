//! `qforge design` on every shared example: the design meets its budget in bit-true
//! measurement, the prediction agrees with the measurement, the optimizer beats (or at
//! worst ties) the uniform baseline, and the folder's vectors replay bit-exactly.

mod common;
use common::*;
use serde_json::Value;

fn f(v: &Value) -> f64 {
    v.as_f64().unwrap_or_else(|| panic!("not a number: {v}"))
}

fn cost_key(c: &Value) -> (u64, u64, u64) {
    let u = |k: &str| {
        c[k].as_u64()
            .unwrap_or_else(|| panic!("cost key {k} missing in {c}"))
    };
    (
        u("dsp_blocks"),
        u("adder_bits") + u("register_bits"),
        u("coefficient_bits"),
    )
}

#[test]
fn every_example_designs_and_meets_its_budget() {
    let dir = tempdir();
    let mut below = 0;
    let names = example_names();
    eprintln!(
        "{:<22} {:>11} {:>11} {:>11} {:>7} {:>9} {:>9}  realization",
        "example", "budget", "predicted", "measured", "dB", "DSP opt", "DSP unif"
    );
    // Design the ten in two threads (the cache keeps them for the later tiers), then check.
    let queue = std::sync::Mutex::new(names.clone());
    std::thread::scope(|s| {
        for _ in 0..2 {
            s.spawn(|| {
                while let Some(name) = queue.lock().unwrap().pop() {
                    cached_design(&example_spec(&name), &[]);
                }
            });
        }
    });
    for name in &names {
        let d = design_example(name, &[]);
        let out = &d.dir;
        let r = d.report();
        let meta: Value = serde_json::from_str(
            &std::fs::read_to_string(shared_examples().join("ref").join(name).join("meta.json"))
                .unwrap(),
        )
        .unwrap();
        let budget = &meta["budget"];
        let rms_budget = f(&budget["output_error_rms"]);
        assert_eq!(r["verified"], true, "{name}: {}", r["violations"]);
        for key in [
            "name",
            "realization",
            "inputs",
            "outputs",
            "states",
            "cost",
            "baseline_uniform",
            "error",
            "poles",
            "saturation_events",
            "latency",
            "clocks_per_sample",
        ] {
            assert!(!r[key].is_null(), "{name}: report.json lacks `{key}`");
        }
        for (i, out_port) in r["outputs"].as_array().unwrap().iter().enumerate() {
            assert!(out_port["format"].is_string(), "{name}: output format");
            let pred = f(&r["error"]["predicted_rms"][i]);
            let meas = f(&r["error"]["measured_rms"][i]);
            let mmax = f(&r["error"]["measured_max"][i]);
            let bound = f(&r["error"]["bound_max"][i]);
            assert!(
                meas <= rms_budget,
                "{name}: measured RMS {meas:e} > budget {rms_budget:e}"
            );
            let db = 20.0 * (pred / meas).log10();
            assert!(
                db.abs() <= 2.0,
                "{name}: predicted {pred:e} vs measured {meas:e}: {db:.2} dB"
            );
            assert!(
                mmax <= bound,
                "{name}: a measurement ({mmax:e}) exceeds the guaranteed bound ({bound:e})"
            );
            if let Some(m) = budget["output_error_max"].as_f64() {
                assert!(
                    bound <= m,
                    "{name}: bound_max {bound:e} > output_error_max {m:e}"
                );
                assert!(
                    mmax <= m,
                    "{name}: measured max {mmax:e} > output_error_max {m:e}"
                );
            }
            if i == 0 {
                eprintln!(
                    "{name:<22} {rms_budget:>11.3e} {pred:>11.3e} {meas:>11.3e} {db:>+7.2} {:>9} {:>9}  {}",
                    r["cost"]["dsp_blocks"], r["baseline_uniform"]["dsp_blocks"], r["realization"].as_str().unwrap()
                );
            }
        }
        if budget["overflow"] == "never" {
            assert_eq!(
                r["saturation_events"], 0,
                "{name}: overflow events with overflow = never"
            );
        }
        if let Some(limit) = budget["pole_radius_max"].as_f64() {
            assert!(
                f(&r["poles"]["quantized_max_radius"]) <= limit,
                "{name}: quantized poles outside {limit}"
            );
        }
        let (opt, base) = (cost_key(&r["cost"]), cost_key(&r["baseline_uniform"]));
        assert!(
            opt <= base,
            "{name}: optimized cost {opt:?} above the uniform baseline {base:?}"
        );
        assert!(r["baseline_uniform"]["word_length"].as_u64().is_some());
        if opt < base {
            below += 1;
        }
        assert!(
            r["candidates"].as_array().unwrap().len() >= 3,
            "{name}: at least given, balanced and modal are tried"
        );
        // The design folder's vectors replay bit-exactly through the CLI's bit-true model.
        let replay = dir.path().join(format!("{name}_noise.csv"));
        let vin = out.join("vectors/noise.in.csv");
        simulate(out, &["--raw"], &vin, &replay, name);
        assert_eq!(
            std::fs::read_to_string(&replay).unwrap(),
            std::fs::read_to_string(out.join("vectors/noise.out.csv")).unwrap(),
            "{name}: replay differs"
        );
    }
    assert!(
        below * 2 > names.len(),
        "optimized cost below the uniform baseline on only {below} of {} examples",
        names.len()
    );
}

#[test]
fn design_is_deterministic() {
    let dir = tempdir();
    let spec = root().join("examples/h2_fusion_k1k2.toml");
    let mut texts = Vec::new();
    for k in 0..2 {
        let out = dir.path().join(format!("d{k}"));
        let o = design_into(&spec, &out, &["--quiet"]);
        assert!(o.status.success());
        texts.push(std::fs::read(out.join("design.json")).unwrap());
    }
    assert_eq!(texts[0], texts[1], "two runs gave different design.json");
}

#[test]
fn impossible_budget_exits_2_and_leaves_no_folder() {
    let dir = tempdir();
    let text = std::fs::read_to_string(root().join("examples/kalman_act3.toml"))
        .unwrap()
        .replace("output_error_rms = 7.6e-06", "output_error_rms = 1e-30");
    let spec = dir.path().join("tight.toml");
    std::fs::write(&spec, text).unwrap();
    let out = dir.path().join("tight_design");
    let o = design_into(&spec, &out, &["--quiet"]);
    assert_eq!(
        o.status.code(),
        Some(2),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("budget.output_error_rms"),
        "the error names the constraint: {err}"
    );
    assert!(!out.exists(), "a failed design left {}", out.display());
    let leftovers: Vec<_> = std::fs::read_dir(dir.path())
        .unwrap()
        .map(|e| e.unwrap().file_name())
        .collect();
    assert_eq!(
        leftovers.len(),
        1,
        "temporary files left behind: {leftovers:?}"
    );
}

#[test]
fn bench_reports_samples_per_second() {
    let d = design_example("kalman_act3", &[]);
    let o = qforge(&["bench", d.arg(), "--samples", "20000", "--json"]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let v: Value = serde_json::from_slice(&o.stdout).unwrap();
    assert!(v["samples_per_second"].as_f64().unwrap() > 0.0);
    assert!(v["compiled_samples_per_second"].as_f64().unwrap() > 0.0);
    assert_eq!(v["samples"], 20000);
}

#[test]
fn twenty_state_filter_designs() {
    let r = design(&root().join("tests/data/bank20.toml"), &[]).report();
    assert_eq!(r["states"].as_array().unwrap().len(), 20);
    assert!(f(&r["error"]["measured_rms"][0]) <= 1e-4);
    assert_eq!(r["saturation_events"], 0);
    assert!(cost_key(&r["cost"]) < cost_key(&r["baseline_uniform"]));
}

#[test]
fn saturating_design_counts_saturations_and_meets_its_rms_budget() {
    let dir = tempdir();
    let text = std::fs::read_to_string(root().join("examples/sensor_gmr8.toml"))
        .unwrap()
        .replace("overflow = \"never\"", "overflow = \"saturate\"");
    let spec = dir.path().join("sat.toml");
    let out = dir.path().join("sat");
    let run = |text: &str| {
        std::fs::write(&spec, text).unwrap();
        let o = design_into(&spec, &out, &["--quiet"]);
        let r: Value = read_json(&out.join("report.json"));
        (o, r)
    };
    let (o, r) = run(&text);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert_eq!(r["verified"], true);
    assert!(f(&r["error"]["measured_rms"][0]) <= 1.2e-4);
    // `saturate` scales every internal node by L1 (never overflows); the output format is
    // open here, so it is L1-scaled too: nothing saturates on any stimulus.
    assert_eq!(r["saturation_events"], 0);
    // The old statistical scaling is `saturate_internal` with a stated sigma: the worst-case
    // inputs do saturate, and the report counts it per stimulus.
    let si = text.replace(
        "overflow = \"saturate\"",
        "overflow = \"saturate_internal\"\noverflow_sigma = 4.5",
    );
    let (o, r) = run(&si);
    assert_eq!(
        o.status.code(),
        Some(if r["verified"] == true { 0 } else { 1 })
    );
    assert!(r["saturation_events"].as_u64().unwrap() > 0);
    let design = std::fs::read_to_string(out.join("design.json")).unwrap();
    assert!(design.contains("\"saturate\""));
    // A guaranteed maximum and internal saturation do not go together; with `saturate` it
    // is a bound against the clipped reference.
    std::fs::write(
        &spec,
        si.replace("[budget]", "[budget]\noutput_error_max = 1e-3"),
    )
    .unwrap();
    let o = qforge(&["check", spec.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("budget.output_error_max"));
    std::fs::write(
        &spec,
        text.replace("[budget]", "[budget]\noutput_error_max = 1e-3"),
    )
    .unwrap();
    let o = qforge(&["check", spec.to_str().unwrap()]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
}
