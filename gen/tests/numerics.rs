//! The float reference, its norms and its realizations on the issue-11 cases, against the
//! independent mpmath references of `gen/tests/data/numerics/` (`make_cases.py`: 60-digit
//! partial fractions of the exact rational function, exact ZOH of each continuous mode,
//! exact bilinear map, closed-form norm sums with a rigorous tail bound).

use nalgebra::Complex;
use qforge_gen::realize::structures;
use serde_json::Value;
use std::path::{Path, PathBuf};

fn data() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/data/numerics")
}

fn cases() -> Vec<String> {
    let mut v: Vec<String> = std::fs::read_dir(data())
        .unwrap()
        .filter_map(|e| {
            let n = e.unwrap().file_name().into_string().unwrap();
            n.strip_suffix(".ref.json").map(str::to_string)
        })
        .collect();
    v.sort();
    assert!(v.len() >= 13, "{v:?}");
    v
}

fn reference(name: &str) -> Value {
    serde_json::from_str(&std::fs::read_to_string(data().join(format!("{name}.ref.json"))).unwrap())
        .unwrap()
}

fn load(
    name: &str,
) -> (
    qforge_gen::spec::Spec,
    qforge_gen::reference::float_reference::FloatReference,
) {
    qforge_gen::load_reference(&data().join(format!("{name}.toml")))
        .unwrap_or_else(|e| panic!("{name}: {e}"))
}

fn column(path: &Path) -> Vec<f64> {
    std::fs::read_to_string(path)
        .unwrap()
        .lines()
        .skip(1)
        .map(|l| l.trim().parse().unwrap())
        .collect()
}

fn ref_poles(r: &Value) -> Vec<Complex<f64>> {
    r["poles"]
        .as_array()
        .unwrap()
        .iter()
        .map(|p| Complex::new(p[0].as_f64().unwrap(), p[1].as_f64().unwrap()))
        .collect()
}

/// Float reference outputs within 1e-9 of the output peak on every stimulus.
#[test]
fn float_reference_matches_the_independent_outputs() {
    for name in cases() {
        let (_, fr) = load(&name);
        for stim in ["step", "noise"] {
            let u = column(&data().join(format!("{name}.{stim}.in.csv")));
            let want = column(&data().join(format!("{name}.{stim}.out.csv")));
            let rows: Vec<Vec<f64>> = u.iter().map(|v| vec![*v]).collect();
            let got = fr.ss.simulate(&rows);
            let peak = want.iter().fold(0.0f64, |m, v| m.max(v.abs()));
            let err = got
                .iter()
                .zip(&want)
                .map(|(g, w)| (g[0] - w).abs())
                .fold(0.0, f64::max);
            println!("{name:>20} {stim:>5}: {:.2e} of the peak", err / peak);
            assert!(
                err <= 1e-9 * peak,
                "{name}/{stim}: {err:e} vs peak {peak:e}"
            );
        }
    }
}

/// Poles, DC gain, H2 and L1 norms against the references (1e-6 relative for the norms;
/// poles to 1e-9, FIR poles exactly zero, a rounded triple root as its centroid).
#[test]
fn poles_and_norms_match_the_independent_references() {
    for name in cases() {
        let (_, fr) = load(&name);
        let r = reference(&name);
        let h2 = fr
            .ss
            .h2_norm()
            .unwrap_or_else(|e| panic!("{name}: H2: {e}"))[(0, 0)];
        let l1 = fr.ss.l1_norm();
        assert!(l1.converged, "{name}: L1");
        let dc = fr.ss.dc_gain().unwrap()[(0, 0)];
        let rel = |g: f64, w: f64| (g - w).abs() / w.abs();
        let (w_h2, w_l1, w_dc) = (
            r["h2_norm"].as_f64().unwrap(),
            r["l1_norm"].as_f64().unwrap(),
            r["dc_gain"].as_f64().unwrap(),
        );
        println!(
            "{name:>20}: H2 {:.1e}, L1 {:.1e} ({} samples), DC {:.1e}",
            rel(h2, w_h2),
            rel(l1.norm[(0, 0)], w_l1),
            l1.length_used,
            (dc - w_dc).abs() / w_dc.abs().max(w_l1)
        );
        assert!(rel(h2, w_h2) <= 1e-6, "{name}: H2 {h2} vs {w_h2}");
        assert!(
            rel(l1.norm[(0, 0)], w_l1) <= 1e-6,
            "{name}: L1 {} vs {w_l1}",
            l1.norm[(0, 0)]
        );
        // The reported L1 is an upper bound (sum plus tail bound) up to the rounding of a
        // float64 sum over up to 3e7 samples.
        assert!(
            l1.norm[(0, 0)] >= w_l1 * (1.0 - 1e-9),
            "{name}: L1 below the truth"
        );
        assert!(
            (dc - w_dc).abs() <= 1e-9 * w_dc.abs().max(w_l1),
            "{name}: DC {dc} vs {w_dc}"
        );
        let got = fr
            .structure
            .poles
            .clone()
            .unwrap_or_else(|| fr.ss.poles().unwrap());
        let want = ref_poles(&r);
        assert_eq!(got.len(), want.len(), "{name}: pole count");
        if name.starts_with("fir") {
            assert!(
                got.iter().all(|p| p.re == 0.0 && p.im == 0.0),
                "{name}: {got:?}"
            );
            assert!(fr.structure.is_fir(), "{name}");
            continue;
        }
        if name == "triple_tf" {
            // The exact roots of the rounded polynomial are a cluster ~1e-5 wide; qforge
            // reports the triple root at its centroid.
            let c: Complex<f64> = want.iter().sum::<Complex<f64>>() / 3.0;
            assert!(
                got.iter().all(|p| (p - c).norm() < 1e-12),
                "{name}: {got:?} vs {c}"
            );
            continue;
        }
        let mut left = want.clone();
        for p in &got {
            let (i, d) = left
                .iter()
                .enumerate()
                .map(|(i, w)| (i, (p - w).norm()))
                .min_by(|a, b| a.1.total_cmp(&b.1))
                .unwrap();
            assert!(
                d <= 1e-9 * p.norm().max(1.0),
                "{name}: pole {p} off by {d:e}"
            );
            left.remove(i);
        }
    }
}

/// The tf, zpk and sos forms of one filter get the same candidate structures, and modal,
/// balanced and sos realizations are built for the elliptic and Bessel filters (the
/// companion form made them fail "not minimal").
#[test]
fn every_input_form_gets_the_same_realizations() {
    let names = |name: &str| -> Vec<(String, Result<usize, String>)> {
        let (s, fr) = load(name);
        structures::candidates_for(&fr, Some(&s.filter.kind))
            .into_iter()
            .map(|c| {
                (
                    c.structure.to_string(),
                    c.datapath.map(|d| structures::multiplier_count(&d)),
                )
            })
            .collect()
    };
    for case in [
        "ellip8_tf",
        "ellip5_tf",
        "bessel4_zpk_zoh",
        "bessel4_tf_zoh",
        "notch10_tf",
    ] {
        let c = names(case);
        println!("{case}: {c:?}");
        for want in ["given", "balanced", "modal", "sos_cascade"] {
            let r = c
                .iter()
                .find(|(n, _)| n == want)
                .unwrap_or_else(|| panic!("{case}: no {want}"));
            assert!(r.1.is_ok(), "{case}: {want} failed: {:?}", r.1);
        }
    }
    let tf: Vec<String> = names("ellip8_tf").into_iter().map(|c| c.0).collect();
    let sos: Vec<String> = names("ellip8_sos").into_iter().map(|c| c.0).collect();
    assert_eq!(sos, [&tf[..], &["sos_given".to_string()]].concat());
    assert!(names("ellip8_sos").iter().all(|c| c.1.is_ok()));
    // FIR given as a tf: the FIR structures, no IIR ones.
    let fir: Vec<String> = names("fir31_tf").into_iter().map(|c| c.0).collect();
    assert!(
        fir.contains(&"fir_direct".to_string()) && !fir.contains(&"modal".to_string()),
        "{fir:?}"
    );
    // Repeated poles: the modal form has real Jordan chains instead of failing.
    let rep = names("repeated_zpk");
    assert!(
        rep.iter().any(|(n, r)| n == "modal" && r.is_ok()),
        "{rep:?}"
    );
}

/// The second, independent computation agrees on every case, and a wrong reference is
/// refused: the Bessel ZOH computed as the old code did (companion form, unbalanced expm)
/// disagrees with the per-mode closed form by far more than float64 allows.
#[test]
fn cross_check_agrees_and_refuses_a_wrong_reference() {
    for name in cases() {
        let (s, fr) = load(&name);
        let c = qforge_gen::realize::cross_check::cross_check(&s, &fr)
            .unwrap_or_else(|e| panic!("{name}: {e}"));
        println!("{name:>20}: {} {:.1e}", c.method, c.max_rel_difference);
        assert!(c.max_rel_difference <= 1e-11, "{name}: {c:?}");
    }
    // A reference that is wrong by 1e-6 in one coefficient (the size of error a companion
    // form made) is refused.
    let (s, mut fr) = load("bessel4_zpk_zoh");
    fr.ss.a[(0, 0)] *= 1.0 + 1e-6;
    let err = qforge_gen::realize::cross_check::cross_check(&s, &fr).unwrap_err();
    let d = err.diagnostic().unwrap();
    assert_eq!(d.field, "filter.poles");
    assert!(
        d.message
            .starts_with("the float reference is numerically unreliable"),
        "{}",
        d.message
    );
}
