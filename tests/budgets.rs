//! Budgets users write and can trust (issue 12): output-only saturation, "met" on every
//! stimulus, feasible budgets designed and impossible ones said once, one DSP count, and a
//! float reference that never depends on the budget.
//!
//! The filters are the issue's, designed with scipy (`tests/data/*.toml`); the bit-true
//! output is also checked against float references computed by scipy
//! (`tests/data/budgets/make_refs.py`), not only against qforge's own.

mod common;
use common::*;
use serde_json::Value;
use std::path::{Path, PathBuf};

fn data(name: &str) -> PathBuf {
    root().join("tests/data").join(name)
}

fn json(path: &Path) -> Value {
    serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap()
}

fn f(v: &Value) -> f64 {
    v.as_f64().unwrap_or_else(|| panic!("not a number: {v}"))
}

/// `qforge design SPEC --out DIR --quiet`; the exit code and stderr.
fn design(spec: &Path, out: &Path, extra: &[&str]) -> (Option<i32>, String, String) {
    let mut args = vec![
        "design",
        spec.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--quiet",
    ];
    args.extend_from_slice(extra);
    let o = qforge(&args);
    (
        o.status.code(),
        String::from_utf8_lossy(&o.stdout).into_owned(),
        String::from_utf8_lossy(&o.stderr).into_owned(),
    )
}

fn stimulus<'a>(r: &'a Value, name: &str) -> &'a Value {
    r["stimuli"]
        .as_array()
        .unwrap()
        .iter()
        .find(|s| s["name"] == name)
        .unwrap_or_else(|| panic!("no stimulus {name}"))
}

/// The properties every design of a saturating spec must have in its report: met on every
/// stimulus, chirp and sine within their RMS limit (3 x the budget by default), no
/// internal overflow, no output saturation where the reference fits, step and DC reported.
fn assert_met_everywhere(name: &str, r: &Value) {
    assert_eq!(r["verified"], true, "{name}: {}", r["violations"]);
    let budget = f(&r["error"]["budget_rms"]);
    for s in r["stimuli"].as_array().unwrap() {
        let sn = s["name"].as_str().unwrap();
        assert_eq!(s["internal_overflow_events"], 0, "{name} {sn}");
        for (o, fits) in s["reference_fits"].as_array().unwrap().iter().enumerate() {
            if fits == true {
                assert_eq!(
                    s["output_overflow_events"][o], 0,
                    "{name}: {sn} saturates the output although its reference fits"
                );
            }
        }
        if let Some(lim) = s["rms_limit"].as_f64() {
            assert!(f(&s["rms_error"][0]) <= lim, "{name} {sn}");
        }
    }
    for sn in ["chirp", "sine"] {
        let s = stimulus(r, sn);
        assert!(
            f(&s["rms_limit"]) <= 3.0 * budget * (1.0 + 1e-12),
            "{name} {sn}"
        );
        assert!(
            f(&s["rms_error"][0]) <= 3.0 * budget,
            "{name}: {sn} RMS {} vs budget {budget}",
            s["rms_error"][0]
        );
    }
    assert!(f(&stimulus(r, "step")["rms_error"][0]).is_finite());
    assert!(f(&r["error"]["dc_error"][0]).abs() <= f(&r["error"]["dc_bound"][0]));
    assert!(f(&r["error"]["dc_bound"][0]) > 0.0);
}

/// Runs the design's bit-true model on the scipy stimuli and compares with scipy's float
/// reference, clipped to the output format (the output saturates): returns per part
/// (chirp, sine, step) the RMS and the largest error.
fn against_scipy(name: &str, dir: &Path, tmp: &Path) -> Vec<(f64, f64)> {
    let (_, inp) = read_csv(&data(&format!("budgets/{name}.in.csv")));
    let (_, refs) = read_csv(&data(&format!("budgets/{name}.ref.csv")));
    let d = json(&dir.join("design.json"));
    let fmt = d["outputs"][0]["format"].as_str().unwrap();
    let (word, frac): (i32, i32) = {
        let (w, q) = fmt[1..].split_once('.').unwrap();
        (w.parse().unwrap(), q.parse().unwrap())
    };
    let lsb = 2f64.powi(-frac);
    let (lo, hi) = (
        -(2f64.powi(word - 1)) * lsb,
        (2f64.powi(word - 1) - 1.0) * lsb,
    );
    let mut out = Vec::new();
    for part in 0..3 {
        let codes: Vec<i64> = inp
            .iter()
            .filter(|r| r[0] == part as f64)
            .map(|r| r[1] as i64)
            .collect();
        let yref: Vec<f64> = refs
            .iter()
            .filter(|r| r[0] == part as f64)
            .map(|r| r[1])
            .collect();
        let fin = tmp.join(format!("{name}_{part}.in.csv"));
        let fout = tmp.join(format!("{name}_{part}.out.csv"));
        let text: String = std::iter::once("u".to_string())
            .chain(codes.iter().map(|c| c.to_string()))
            .collect::<Vec<_>>()
            .join("\n");
        std::fs::write(&fin, text + "\n").unwrap();
        simulate(dir, &["--raw"], &fin, &fout, "simulate");
        let (_, y) = read_csv(&fout);
        assert_eq!(y.len(), yref.len());
        let (mut sq, mut mx) = (0.0, 0.0f64);
        for (yq, yf) in y.iter().zip(&yref) {
            let e = yq[0] * lsb - yf.clamp(lo, hi);
            sq += e * e;
            mx = mx.max(e.abs());
        }
        out.push(((sq / y.len() as f64).sqrt(), mx));
    }
    out
}

/// The first case: a 6th-order elliptic low-pass (scipy SOS, 1 MSPS) with a 16-bit
/// output and `overflow = "saturate"`. Before: "verified" with a chirp RMS error of 1.03
/// (51,000 x the budget). Now the internal nodes never overflow and only the output clamps.
#[test]
fn elliptic_16bit_saturating_output_meets_its_budget_on_every_stimulus() {
    let tmp = tempdir();
    let out = tmp.path().join("ellip");
    let spec = data("ellip6_lp_sat.toml");
    let (code, stdout, stderr) = design(&spec, &out, &[]);
    assert_eq!(code, Some(0), "{stderr}");
    assert!(stdout.contains("budget met on every stimulus"), "{stdout}");
    let r = json(&out.join("report.json"));
    assert_met_everywhere("ellip6_lp_sat", &r);
    assert_eq!(r["error"]["overflow"], "saturate");
    // The worst cases drive the reference past the 16-bit range (L1 gain 2.35): the
    // output saturates there, and the error against the clipped reference stays bounded.
    let w = stimulus(&r, "worst_out0");
    assert!(f(&w["reference_peak"][0]) > 2.0);
    assert!(w["output_overflow_events"][0].as_u64().unwrap() > 0);
    assert!(f(&w["max_error"][0]) <= f(&r["error"]["bound_max"][0]));
    // Only the output sum saturates: every other sum wraps (proved not to overflow).
    let d = json(&out.join("design.json"));
    for s in d["sums"].as_array().unwrap() {
        let is_out = s["target"].get("output").is_some();
        let ovf = s["overflow"].as_str().unwrap();
        assert_eq!(ovf == "saturate", is_out, "{}", s["target"]);
    }
    // Independently of qforge's float reference: scipy's sosfilt on a chirp, the pass-band
    // sine with the largest internal gain, and a step.
    let budget = f(&r["error"]["budget_rms"]);
    let bound = f(&r["error"]["bound_max"][0]);
    let m = against_scipy("ellip6_lp_sat", &out, tmp.path());
    for (part, (rms, max)) in ["chirp", "sine", "step"].iter().zip(&m) {
        eprintln!("ellip6_lp_sat vs scipy, {part}: RMS {rms:.3e}, max {max:.3e}");
        assert!(*max <= bound, "{part}: max {max} > bound {bound}");
        if *part != "step" {
            assert!(*rms <= 3.0 * budget, "{part}: RMS {rms} vs budget {budget}");
        }
    }
    // The same filter with output_error_max (a guarantee against the clipped reference) and
    // an output_error_dc: designs and meets both.
    let text = std::fs::read_to_string(&spec).unwrap().replace(
        "overflow = \"saturate\"",
        "overflow = \"saturate\"\noutput_error_max = 4e-4\noutput_error_dc = 1e-4",
    );
    let spec2 = tmp.path().join("ellip_max.toml");
    std::fs::write(&spec2, text).unwrap();
    let out2 = tmp.path().join("ellip_max");
    let (code, _, stderr) = design(&spec2, &out2, &[]);
    assert_eq!(code, Some(0), "{stderr}");
    let r = json(&out2.join("report.json"));
    assert_met_everywhere("ellip6_lp_sat (max, dc)", &r);
    assert!(f(&r["error"]["bound_max"][0]) <= 4e-4);
    assert!(f(&r["error"]["measured_max"][0]) <= 4e-4);
    assert!(f(&r["error"]["dc_bound"][0]) <= 1e-4);
    assert!(f(&r["error"]["dc_error"][0]).abs() <= 1e-4);
    assert_eq!(r["error"]["budget_dc"], 1e-4);
}

/// The second case: an 8-pole Butterworth band-pass given as zpk (scipy), 16-bit
/// output, `saturate`. Before: chirp RMS error 1,658 x the budget.
#[test]
fn butterworth_bandpass_zpk_saturating_meets_its_budget_on_every_stimulus() {
    let tmp = tempdir();
    let out = tmp.path().join("bp");
    let (code, _, stderr) = design(&data("butter8_bp_zpk_sat.toml"), &out, &[]);
    assert_eq!(code, Some(0), "{stderr}");
    let r = json(&out.join("report.json"));
    assert_met_everywhere("butter8_bp_zpk_sat", &r);
    let budget = f(&r["error"]["budget_rms"]);
    let bound = f(&r["error"]["bound_max"][0]);
    for (part, (rms, max)) in
        ["chirp", "sine", "step"]
            .iter()
            .zip(against_scipy("butter8_bp_zpk_sat", &out, tmp.path()))
    {
        eprintln!("butter8_bp_zpk_sat vs scipy, {part}: RMS {rms:.3e}, max {max:.3e}");
        assert!(max <= bound, "{part}: max {max} > bound {bound}");
        assert!(rms <= 3.0 * budget, "{part}: RMS {rms} vs budget {budget}");
    }
}

/// Internal saturation is an explicit choice with a stated sigma; its report shows the
/// saturation events of every stimulus, and "met" allows none where the reference fits.
#[test]
fn saturate_internal_reports_events_per_stimulus_and_met_means_none_where_it_fits() {
    let tmp = tempdir();
    let text = std::fs::read_to_string(data("ellip6_lp_sat.toml")).unwrap();
    let no_sigma = text.replace(
        "overflow = \"saturate\"",
        "overflow = \"saturate_internal\"",
    );
    let spec = tmp.path().join("si.toml");
    std::fs::write(&spec, &no_sigma).unwrap();
    let o = qforge(&["check", spec.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(2));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("budget.overflow_sigma") && err.contains("overflow_sigma = 4.5"),
        "{err}"
    );
    std::fs::write(
        &spec,
        no_sigma.replace(
            "overflow = \"saturate_internal\"",
            "overflow = \"saturate_internal\"\noverflow_sigma = 4.5",
        ),
    )
    .unwrap();
    let out = tmp.path().join("si");
    let (code, _, stderr) = design(&spec, &out, &[]);
    let r = json(&out.join("report.json"));
    assert_eq!(r["error"]["overflow"], "saturate_internal");
    assert_eq!(r["error"]["overflow_sigma"], 4.5);
    // The internal nodes are L2-scaled and saturate: an extra sine drives the node closest
    // to its range, and the worst cases saturate internally.
    let _ = stimulus(&r, "sine_node");
    let internal: u64 = r["stimuli"]
        .as_array()
        .unwrap()
        .iter()
        .map(|s| s["internal_overflow_events"].as_u64().unwrap())
        .sum();
    assert!(internal > 0, "no internal saturation at all at 4.5 sigma");
    // "Met" exactly when no stimulus whose reference fits saw an event.
    let bad = r["stimuli"].as_array().unwrap().iter().any(|s| {
        s["overflow_events"].as_u64().unwrap() > 0
            && s["reference_fits"]
                .as_array()
                .unwrap()
                .iter()
                .all(|x| x == true)
    });
    assert_eq!(r["verified"], !bad);
    assert_eq!(code, Some(if bad { 1 } else { 0 }), "{stderr}");
    let md = std::fs::read_to_string(out.join("report.md")).unwrap();
    assert!(md.contains("saturates internally"));
    assert!(md.contains(if bad { "budget not met" } else { "budget met" }));
    // A guarantee and internal saturation do not go together.
    std::fs::write(
        &spec,
        std::fs::read_to_string(&spec)
            .unwrap()
            .replace("[budget]", "[budget]\noutput_error_max = 1e-3"),
    )
    .unwrap();
    let o = qforge(&["check", spec.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(2));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("budget.output_error_max") && err.contains("overflow = \"saturate\""),
        "{err}"
    );
}

/// A Q15 biquad whose 16-bit output rounding alone is 88 % of its RMS budget: the fixed
/// 0.8 margin used to call it impossible (four times, once per structure). It designs, and
/// so does 98 %; above the budget it is impossible in one message naming the output
/// rounding.
#[test]
fn q15_biquad_with_most_of_its_budget_in_output_rounding_designs() {
    let tmp = tempdir();
    let text = std::fs::read_to_string(data("q15_biquad.toml")).unwrap();
    for (budget, share) in [("1.0e-5", 0.881), ("9.0e-6", 0.979)] {
        let spec = tmp.path().join(format!("q15_{budget}.toml"));
        std::fs::write(
            &spec,
            text.replace(
                "output_error_rms = 1.0e-5",
                &format!("output_error_rms = {budget}"),
            ),
        )
        .unwrap();
        let out = tmp.path().join(format!("q15_{budget}"));
        let (code, _, stderr) = design(&spec, &out, &[]);
        assert_eq!(code, Some(0), "budget {budget}: {stderr}");
        let r = json(&out.join("report.json"));
        assert_eq!(r["verified"], true, "{}", r["violations"]);
        let b: f64 = budget.parse().unwrap();
        let rounding = 2f64.powi(-15) / 12f64.sqrt();
        assert!((rounding / b - share).abs() < 1e-3);
        let meas = f(&r["error"]["measured_rms"][0]);
        assert!(meas >= rounding && meas <= b, "{meas} vs {b}");
    }
    let spec = tmp.path().join("q15_tight.toml");
    std::fs::write(
        &spec,
        text.replace("output_error_rms = 1.0e-5", "output_error_rms = 8.0e-6"),
    )
    .unwrap();
    let out = tmp.path().join("q15_tight");
    let (code, _, stderr) = design(&spec, &out, &[]);
    assert_eq!(code, Some(2), "{stderr}");
    assert_eq!(stderr.matches("impossible budget").count(), 1, "{stderr}");
    assert!(
        stderr.contains("rounding to its format s16.15 alone gives an RMS error of 8.810e-6 of the 8.000e-6 budget")
            && stderr.contains("widen the output format"),
        "{stderr}"
    );
    assert!(!out.exists());
}

/// A per-stimulus RMS limit the design cannot meet: the report says "budget not met" and
/// `qforge design` exits 1 (the folder is written, for inspection).
#[test]
fn unmet_stimulus_budget_says_budget_not_met_and_exits_1() {
    let tmp = tempdir();
    let text = std::fs::read_to_string(data("q15_biquad.toml"))
        .unwrap()
        .replace(
            "output_error_rms = 1.0e-5",
            "output_error_rms = 1.0e-5\noutput_error_rms_step = 1.0e-6",
        );
    let spec = tmp.path().join("step.toml");
    std::fs::write(&spec, text).unwrap();
    let out = tmp.path().join("step");
    let (code, _, stderr) = design(&spec, &out, &[]);
    assert_eq!(code, Some(1), "{stderr}");
    assert!(
        stderr.contains("budget not met") && stderr.contains("output_error_rms_step"),
        "{stderr}"
    );
    let r = json(&out.join("report.json"));
    assert_eq!(r["verified"], false);
    assert_eq!(stimulus(&r, "step")["rms_limit"], 1e-6);
    let md = std::fs::read_to_string(out.join("report.md")).unwrap();
    assert!(md.contains("Verification: **budget not met**"), "{md}");
}

/// The float reference never depends on the budget: `inspect` and `simulate --float` work
/// on a spec whose budget has an error; `check` and `design` report it.
#[test]
fn float_reference_works_whatever_the_budget() {
    let tmp = tempdir();
    let text = std::fs::read_to_string(data("q15_biquad.toml")).unwrap();
    let cases = [
        text.replace("output_error_rms = 1.0e-5", "output_error_rms = -1.0"),
        text.replace("overflow = \"never\"", "overflow = \"saturate_internal\""),
        text.replace("[budget]", "[budget]\nsurprise = 1"),
        text.replace("[budget]\n", "")
            .replace("output_error_rms = 1.0e-5\n", "")
            .replace("overflow = \"never\"\n", ""),
    ];
    let input = tmp.path().join("in.csv");
    std::fs::write(&input, "u\n0.5\n0.25\n-1\n").unwrap();
    for (i, t) in cases.iter().enumerate() {
        let spec = tmp.path().join(format!("b{i}.toml"));
        std::fs::write(&spec, t).unwrap();
        let s = spec.to_str().unwrap();
        let o = qforge(&["inspect", s]);
        assert!(
            o.status.success(),
            "case {i}: {}",
            String::from_utf8_lossy(&o.stderr)
        );
        let y = tmp.path().join(format!("y{i}.csv"));
        simulate(
            std::path::Path::new(s),
            &["--float"],
            &input,
            &y,
            &format!("case {i}"),
        );
        assert_eq!(read_csv(&y).1.len(), 3);
        for cmd in ["check", "design"] {
            let out = tmp.path().join(format!("d{i}"));
            let o = qforge(
                &[cmd, s, "--out", out.to_str().unwrap(), "--quiet"]
                    [..if cmd == "check" { 2 } else { 5 }],
            );
            assert_eq!(o.status.code(), Some(2), "case {i} {cmd}");
            let err = String::from_utf8_lossy(&o.stderr);
            assert!(err.contains("budget"), "case {i} {cmd}: {err}");
            assert!(!out.exists());
        }
    }
}

/// One set of numbers: the DSP blocks of the headline, of report.json's cost and of the
/// architecture decision are the same count, for a folded and a parallel design.
#[test]
fn dsp_blocks_are_counted_once() {
    let tmp = tempdir();
    for (name, extra) in [
        ("folded", &["--clock-hz", "100e6", "--device", "ice40"][..]),
        ("parallel", &[][..]),
    ] {
        let out = tmp.path().join(name);
        let (code, stdout, stderr) = design(&root().join("examples/kalman_act3.toml"), &out, extra);
        assert_eq!(code, Some(0), "{stderr}");
        let r = json(&out.join("report.json"));
        let n = r["cost"]["dsp_blocks"].as_u64().unwrap();
        assert_eq!(
            r["architecture_choice"]["dsp_blocks"].as_u64(),
            Some(n),
            "{name}"
        );
        assert_eq!(r["architecture"], name);
        assert!(
            stdout.contains(&format!("realization, {n} DSP blocks")),
            "{name}: {stdout}"
        );
        let md = std::fs::read_to_string(out.join("report.md")).unwrap();
        assert!(
            md.contains(&format!("cost model): {n}, the count of the headline")),
            "{name}"
        );
        assert!(md.contains(&format!("| optimized | {n} |")), "{name}");
    }
}

/// An explicit choice qforge judges poor but can build is built, with a warning in the
/// report: a complementary FIR of 13 taps (18 % ripple where 1 % is the usual limit).
#[test]
fn poor_but_buildable_choice_is_built_with_a_warning() {
    let tmp = tempdir();
    let text = std::fs::read_to_string(root().join("examples/complementary_fir.toml"))
        .unwrap()
        .replace("taps = 45", "taps = 13");
    let spec = tmp.path().join("cf13.toml");
    std::fs::write(&spec, text).unwrap();
    let out = tmp.path().join("cf13");
    let (code, _, stderr) = design(&spec, &out, &[]);
    assert_eq!(code, Some(0), "{stderr}");
    assert!(stderr.contains("warning: filter.taps: 13 taps"), "{stderr}");
    let r = json(&out.join("report.json"));
    let w = r["warnings"].as_array().unwrap();
    assert_eq!(w.len(), 1);
    assert!(w[0].as_str().unwrap().contains("it needs 45 taps"), "{w:?}");
    let md = std::fs::read_to_string(out.join("report.md")).unwrap();
    assert!(md.contains("- warning: filter.taps: 13 taps"));
    // The shared example (45 taps) has none.
    assert!(qforge(&["check", "examples/complementary_fir.toml"])
        .status
        .success());
}
