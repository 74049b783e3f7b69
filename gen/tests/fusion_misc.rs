//! Complementary filters, Kalman variants and the model-inversion compensator: each example
//! loads, designs with the normal flow and meets its budget; the float designs are checked
//! against their defining properties.

use nalgebra::DMatrix;
use qforge_gen::math::c2d::{c2d_tustin, prewarp_period, tf_to_ss};
use qforge_gen::math::continuous::ContinuousSs;
use qforge_gen::math::lti::StateSpace;
use qforge_gen::reference::complementary::{self, iir_highpass, USABLE_RIPPLE};
use qforge_gen::reference::kalman_variants;
use qforge_gen::report::design_folder;
use qforge_gen::spec::{self, FilterKind, Spec};
use qforge_gen::{flow, load_reference};
use std::path::{Path, PathBuf};

fn example(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../examples")
        .join(format!("{name}.toml"))
}

fn load(name: &str) -> (Spec, qforge_gen::reference::float_reference::FloatReference) {
    load_reference(&example(name)).unwrap_or_else(|e| panic!("{name}: {e}"))
}

fn column(ss: &StateSpace, j: usize) -> StateSpace {
    StateSpace {
        a: ss.a.clone(),
        b: ss.b.columns(j, 1).into_owned(),
        c: ss.c.clone(),
        d: ss.d.columns(j, 1).into_owned(),
    }
}

fn impulse(ss: &StateSpace, len: usize) -> Vec<f64> {
    ss.impulse_response(len).iter().map(|h| h[(0, 0)]).collect()
}

/// Designs through the normal flow; the budget holds and the report builds.
fn designs_within_budget(name: &str) -> design_folder::Report {
    let (spec, reference) = load(name);
    let t = std::time::Instant::now();
    let o = flow::design(&spec, &reference, &mut |_, _, _| {})
        .unwrap_or_else(|e| panic!("{name}: {e}"));
    assert!(o.violations.is_empty(), "{name}: {:?}", o.violations);
    let r = design_folder::build(&spec, &o);
    eprintln!(
        "{name}: {} states, {} ({} DSP), RMS measured {:.3e} / budget {:.3e}, complementarity {:?}, {:.1} s",
        reference.ss.n_states(),
        r.realization,
        r.cost.dsp_blocks,
        r.error.measured_rms[0],
        spec.budget.output_error_rms,
        r.complementarity_error,
        t.elapsed().as_secs_f64()
    );
    assert!(r.error.measured_rms[0] <= spec.budget.output_error_rms);
    r
}

#[test]
fn complementary_iir_sums_to_one_in_float() {
    for (name, order) in [("complementary_iir2", 2), ("complementary_1k_iir1", 1)] {
        let spec = if name == "complementary_iir2" {
            load(name).0
        } else {
            let text = std::fs::read_to_string(example("complementary_iir2"))
                .unwrap()
                .replace("order = 2", "order = 1");
            spec::parse(&text, Path::new("c1.toml")).unwrap()
        };
        let ss = qforge_gen::reference::float_reference::float_reference(&spec)
            .unwrap()
            .ss;
        assert_eq!(ss.n_states(), order);
        // DC gains of the two paths sum to one; the sum's impulse response is the identity's.
        let dc = ss.dc_gain().unwrap();
        assert!((dc[(0, 0)] + dc[(0, 1)] - 1.0).abs() < 1e-12, "{dc}");
        let sum = StateSpace {
            b: DMatrix::from_column_slice(
                ss.n_states(),
                1,
                (ss.b.column(0) + ss.b.column(1)).as_slice(),
            ),
            d: DMatrix::from_element(1, 1, ss.d[(0, 0)] + ss.d[(0, 1)]),
            ..ss.clone()
        };
        let h = impulse(&sum, 5000);
        assert!((h[0] - 1.0).abs() < 1e-12);
        assert!(h[1..].iter().all(|v| v.abs() < 1e-12));
        assert!(complementary::complementarity_error(&ss, 0) < 1e-12);
        // The high-pass path is the Tustin image (prewarped) of s^k/(s + w)^k itself.
        let w = 2.0 * std::f64::consts::PI * 1000.0;
        let (num, den) = iir_highpass(order as u32, w);
        let t = prewarp_period(1000.0, spec.sample_period()).unwrap();
        let hp_s = ContinuousSs::from_matrices(tf_to_ss(&num, &den).unwrap());
        let hp = c2d_tustin(&hp_s, t).unwrap();
        let (a, b) = (impulse(&column(&ss, 1), 3000), impulse(&hp, 3000));
        for (k, (x, y)) in a.iter().zip(&b).enumerate() {
            assert!((x - y).abs() < 1e-12, "HP sample {k}: {x} vs {y}");
        }
    }
    // The first-order filter equals the hand-written shared example complementary_1k.
    let text = std::fs::read_to_string(example("complementary_iir2"))
        .unwrap()
        .replace("order = 2", "order = 1");
    let c1 = qforge_gen::reference::float_reference::float_reference(
        &spec::parse(&text, Path::new("c1.toml")).unwrap(),
    )
    .unwrap()
    .ss;
    let given = load("complementary_1k").1.ss;
    for j in 0..2 {
        let (x, y) = (
            impulse(&column(&c1, j), 2000),
            impulse(&column(&given, j), 2000),
        );
        for (a, b) in x.iter().zip(&y) {
            assert!((a - b).abs() < 1e-12, "path {j}: {a} vs {b}");
        }
    }
}

#[test]
fn complementary_fir_is_delay_complementary_and_usable() {
    let (spec, r) = load("complementary_fir");
    let ss = r.ss;
    assert_eq!(ss.n_states(), 44 + 22);
    assert!(complementary::complementarity_error(&ss, 22) < 1e-12);
    // The low-pass meets the usable ripple: |LP - 1| <= 1 % in the pass band, <= -40 dB in
    // the stop band, linear phase (symmetric taps).
    let h = impulse(&column(&ss, 0), 45);
    for k in 0..45 {
        assert!((h[k] - h[44 - k]).abs() < 1e-15, "tap {k} not symmetric");
    }
    let fs = spec.sample_rate_hz;
    let resp = |f: f64| {
        let w = 2.0 * std::f64::consts::PI * f / fs;
        let (re, im) = h.iter().enumerate().fold((0.0, 0.0), |(re, im), (k, v)| {
            (re + v * (w * k as f64).cos(), im - v * (w * k as f64).sin())
        });
        (re * re + im * im).sqrt()
    };
    for i in 0..=100 {
        let fp = 5000.0 * i as f64 / 100.0;
        assert!(
            (resp(fp) - 1.0).abs() <= USABLE_RIPPLE * 1.0001,
            "pass {fp} Hz"
        );
        let fst = 35000.0 + (fs / 2.0 - 35000.0) * i as f64 / 100.0;
        assert!(resp(fst) <= USABLE_RIPPLE * 1.0001, "stop {fst} Hz");
    }
    // Two taps fewer: the user's explicit choice is built, with a warning saying how many
    // taps the usual ripple needs.
    let text = std::fs::read_to_string(example("complementary_fir"))
        .unwrap()
        .replace("taps = 45", "taps = 43");
    let s = spec::parse(&text, Path::new("f.toml")).unwrap();
    let r = qforge_gen::reference::float_reference::float_reference(&s).unwrap();
    assert_eq!(r.warnings.len(), 1, "{:?}", r.warnings);
    let w = &r.warnings[0];
    assert!(
        w.starts_with("filter.taps: 43 taps") && w.contains("it needs 45 taps"),
        "{w}"
    );
    assert!(load("complementary_fir").1.warnings.is_empty());
}

#[test]
fn inverse_g4_reproduces_compensator_g4() {
    let a = load("inverse_g4").1.ss;
    let b = load("compensator_g4").1.ss;
    let (x, y) = (impulse(&a, 400), impulse(&b, 400));
    let peak = y.iter().fold(0.0f64, |m, v| m.max(v.abs()));
    for (k, (p, q)) in x.iter().zip(&y).enumerate() {
        assert!((p - q).abs() <= 1e-9 * peak, "sample {k}: {p} vs {q}");
    }
    // The state matrices differ: compensator_g4 is an SOS spec, whose float reference is the
    // cascade of its sections in normal form; the inverse is built from a transfer function.
    // The same filter means the same impulse response (above) and the same poles.
    let (mut pa, mut pb) = (a.poles().unwrap(), b.poles().unwrap());
    for p in [&mut pa, &mut pb] {
        p.sort_by(|x, y| (x.re, x.im).partial_cmp(&(y.re, y.im)).unwrap());
    }
    for (p, q) in pa.iter().zip(&pb) {
        assert!((p - q).norm() <= 1e-7, "poles {pa:?} vs {pb:?}");
    }
    // G1 G4 at DC = C/(1 + C).
    let dc = a.dc_gain().unwrap()[(0, 0)] * 1e4;
    assert!((dc - 1e4 / 10001.0).abs() < 1e-9, "{dc}");
    // A non-minimum-phase model is rejected at its numerator.
    let text = std::fs::read_to_string(example("inverse_g4"))
        .unwrap()
        .replace(
            "num = [394784176043.5743]",
            "num = [-1e3, 394784176043.5743]",
        );
    let s = spec::parse(&text, Path::new("nmp.toml")).unwrap();
    let d = qforge_gen::reference::float_reference::float_reference(&s).unwrap_err();
    let d = d.diagnostic().unwrap();
    assert_eq!(d.field, "filter.model.num");
    assert!(d.message.contains("not minimum phase"), "{}", d.message);
    assert!(d.line.is_some(), "located");
}

#[test]
fn weighted_kalman_is_inverse_variance_combination() {
    let (spec, r) = load("kalman_weighted_gmr_sg");
    let FilterKind::KalmanExt(ext) = &spec.filter.kind else {
        panic!("kind")
    };
    let w = kalman_variants::design_weighted(&spec, ext).unwrap();
    assert_eq!(r.ss.n_states(), 6);
    assert!((w.weights.iter().sum::<f64>() - 1.0).abs() < 1e-15);
    // Eq. 3.17: weight of sensor 2 = s1^2 / (s1^2 + s2^2).
    let (v1, v2) = (w.variances[0], w.variances[1]);
    assert!((w.weights[1] - v1 / (v1 + v2)).abs() < 1e-14);
    // The SISO filters' predictor gains are the thesis' printed K_GMR, K_SG (3.28), 3 digits.
    let thesis = [[-2.11e-4, 1.74e-4, 3.12e-4], [-1.49e-5, 1.28e-5, 2.58e-5]];
    for (f, t) in w.filters.iter().zip(thesis) {
        for (i, ti) in t.iter().enumerate() {
            let g = f.predictor_gain[(i, 0)];
            assert!((g - ti).abs() <= 0.01 * ti.abs(), "{g} vs {ti}");
        }
    }
    eprintln!("weights {:?}, variances {:?}", w.weights, w.variances);
}

#[test]
fn colored_noise_kalman_augments_the_state() {
    let (spec, r) = load("kalman_colored");
    assert_eq!(r.ss.n_states(), 4);
    let sol = r.kalman.unwrap();
    assert_eq!(sol.plant_c.ncols(), 4);
    // The estimated output reads the plant part only.
    let FilterKind::KalmanExt(ext) = &spec.filter.kind else {
        panic!("kind")
    };
    let aug = kalman_variants::augment(&ext.base, &ext.noise_models).unwrap();
    assert_eq!(aug.e.columns(3, 1).amax(), 0.0);
    assert!(sol.dare_residual_rel < 1e-9);
    // Colored noise the filter knows about changes the gain from the white-noise filter.
    let white = load("kalman_act3").1.kalman.unwrap();
    assert!((sol.k.rows(0, 3) - &white.k).amax() > 1e-3 * white.k.amax());
}

#[test]
fn every_new_example_designs_and_meets_its_budget() {
    for name in [
        "complementary_iir2",
        "hinf_fusion_thesis",
        "inverse_g4",
        "kalman_weighted_gmr_sg",
        "kalman_colored",
        "complementary_fir",
    ] {
        let r = designs_within_budget(name);
        if name.starts_with("complementary") {
            let e = r
                .complementarity_error
                .expect("complementary reports its error");
            assert!(e < 1e-3, "{name}: complementarity error {e}");
        } else {
            assert!(r.complementarity_error.is_none());
        }
    }
}
