//! H2/H∞ fusion designs (`h2_fusion`, `hinf_fusion`): the thesis' example designs and meets
//! its budget, the H∞ synthesis is checked independently, reduction bounds hold, the
//! design is compared with the thesis' printed filter (3.42-3.43), and spec errors are
//! located.

use qforge_gen::math::continuous;
use qforge_gen::math::continuous::ContinuousSs;
use qforge_gen::math::lti::StateSpace;
use qforge_gen::reference::float_reference::float_reference;
use qforge_gen::reference::fusion::{self, FusionDesign};
use qforge_gen::spec::{self, FilterKind, Spec};
use std::path::Path;

const EXAMPLE: &str = concat!(
    env!("CARGO_MANIFEST_DIR"),
    "/../examples/h2_fusion_thesis.toml"
);
const PRINTED: &str = concat!(
    env!("CARGO_MANIFEST_DIR"),
    "/../examples/h2_fusion_k1k2.toml"
);

fn text() -> String {
    std::fs::read_to_string(EXAMPLE).unwrap()
}

fn parse(t: &str) -> Spec {
    spec::parse(t, Path::new("f.toml")).unwrap_or_else(|e| panic!("{e}"))
}

fn design(t: &str) -> FusionDesign {
    fusion::design(&parse(t)).unwrap_or_else(|e| panic!("{e}"))
}

#[test]
fn thesis_example_designs_and_meets_its_budget() {
    let s = spec::load(Path::new(EXAMPLE)).unwrap();
    let r = float_reference(&s).unwrap();
    assert_eq!(r.ss.n_states(), 1);
    let mut progress = |_: usize, _: usize, _: &str| {};
    let o = qforge_gen::flow::design(&s, &r, &mut progress).unwrap_or_else(|e| panic!("{e}"));
    assert!(o.violations.is_empty(), "{:?}", o.violations);
    let rms = o.verification.summary.measured_rms[0];
    eprintln!(
        "measured RMS {rms:e}, budget {:e}",
        s.budget.output_error_rms
    );
    assert!(rms <= s.budget.output_error_rms);
}

#[test]
fn hinf_gamma_bisection_is_checked_independently() {
    let h = design(&text().replace("\"h2_fusion\"", "\"hinf_fusion\""));
    let h2 = design(&text());
    let (g, lo) = (h.gamma.unwrap(), h.gamma_lower.unwrap());
    eprintln!(
        "γ = {g:e} (infeasible {lo:e}), achieved {:e}; H2 filter's H∞ {:e}",
        h.closed_loop_hinf, h2.closed_loop_hinf
    );
    assert!(g / lo <= 1.0 + fusion::GAMMA_REL_TOL + 1e-12);
    // The central filter achieves at most γ, and no filter beats the infeasible bound.
    assert!(h.closed_loop_hinf <= g * (1.0 + 1e-9));
    assert!(h.closed_loop_hinf >= lo * (1.0 - 1e-9));
    // Each design wins in its own norm.
    assert!(h.closed_loop_hinf < h2.closed_loop_hinf);
    assert!(h2.closed_loop_h2 < h.closed_loop_h2);
}

#[test]
fn hinf_norm_agrees_with_a_dense_sweep() {
    // The Hamiltonian iteration against a brute-force sweep with golden-section refinement.
    let s = parse(&text());
    let d = fusion::design(&s).unwrap();
    let k = &d.full;
    for i in 0..2 {
        let path = ContinuousSs::from_matrices(
            StateSpace::new(
                k.a.clone(),
                k.b.columns(i, 1).into_owned(),
                k.c.clone(),
                k.d.columns(i, 1).into_owned(),
            )
            .unwrap(),
        );
        let (n, _) = continuous::hinf_norm(&path).unwrap();
        let f = |lw: f64| continuous::sigma_max(&path, 10f64.powf(lw));
        let (mut best, mut at) = (f(-3.0).max(continuous::sigma_max(&path, 0.0)), -3.0);
        for j in 0..=4000 {
            let lw = -3.0 + 12.0 * j as f64 / 4000.0;
            if f(lw) > best {
                best = f(lw);
                at = lw;
            }
        }
        let (mut a, mut b) = (at - 0.003, at + 0.003);
        for _ in 0..100 {
            let (c, e) = (b - 0.618 * (b - a), a + 0.618 * (b - a));
            if f(c) > f(e) {
                b = e
            } else {
                a = c
            }
        }
        best = best.max(f(0.5 * (a + b)));
        assert!(
            (n / best - 1.0).abs() < 1e-6,
            "path {i}: {n:e} vs sweep {best:e}"
        );
    }
}

/// Sensors with dynamics (thesis 3.47) on top of the 3.35 noise models: a 5-state plant.
fn dynamic_text(extra: &str) -> String {
    text()
        .replace("order = 1\n", extra)
        .replacen(
            "model = { num = [1.0], den = [1.0] }",
            "model = { num = [1.592e-7, 0.1], den = [1.592e-4, 1.0] }",
            1,
        )
        .replacen(
            "model = { num = [1.0], den = [1.0] }",
            "model = { num = [8.754e-9, 0.55], den = [1.592e-5, 1.0] }",
            1,
        )
}

#[test]
fn balanced_truncation_respects_its_bound() {
    let full = design(&dynamic_text(""));
    eprintln!("{}", fusion::render_text(&full));
    assert_eq!(full.plant_states, 5);
    let n = full.hankel_singular_values.len();
    assert!(n >= 2, "{:?}", full.hankel_singular_values);
    for r in 1..n {
        let d = design(&dynamic_text(&format!("order = {r}\n")));
        assert_eq!(d.states, r);
        let want: f64 = 2.0 * full.hankel_singular_values[r..].iter().sum::<f64>();
        assert!((d.truncation_bound / want - 1.0).abs() < 1e-6);
        assert!(
            d.truncation_error <= d.truncation_bound * (1.0 + 1e-9),
            "order {r}: {} > {}",
            d.truncation_error,
            d.truncation_bound
        );
    }
    let t = design(&dynamic_text("hankel_tol = 1e-3\n"));
    let kept = full
        .hankel_singular_values
        .iter()
        .filter(|s| **s >= 1e-3 * full.hankel_singular_values[0])
        .count();
    assert_eq!(t.states, kept);
    // Too high an order is a located error.
    let e = fusion::design(&parse(&dynamic_text("order = 9\n")))
        .unwrap_err()
        .to_string();
    assert!(e.contains("filter.order") && e.contains("exceeds"), "{e}");
}

#[test]
fn fast_mode_treatments() {
    let keep = design(&text().replace("order = 1\n", "fast_modes = \"keep\"\n"));
    assert_eq!(keep.states, 3);
    assert!(keep.fast_poles.is_empty());
    let trunc = design(&text().replace("order = 1\n", "fast_modes = \"truncate\"\n"));
    let resid = design(&text());
    assert_eq!((trunc.states, resid.states), (1, 1));
    // Residualization keeps the DC gain, truncation does not.
    for i in 0..2 {
        assert!((resid.dc_gain[i] - resid.full_dc_gain[i]).abs() < 1e-9);
    }
    assert!(trunc
        .dc_gain
        .iter()
        .zip(&trunc.full_dc_gain)
        .any(|(a, b)| (a - b).abs() > 1e-3));
}

/// The thesis' printed filter (a continuous state space).
fn printed() -> ContinuousSs {
    let s = spec::load(Path::new(PRINTED)).unwrap();
    let FilterKind::StateSpace { a, b, c, d } = s.filter.kind else {
        panic!()
    };
    ContinuousSs::from_matrices(StateSpace::new(a, b, c, d).unwrap())
}

#[test]
fn compare_with_the_printed_thesis_filter() {
    let d = design(&text());
    let p = printed();
    let pp = qforge_gen::math::linalg::eigenvalues(&p.a).unwrap();
    let pdc = fusion::dc_gain(&p).unwrap();
    eprintln!("poles designed {:?}\npoles printed {:?}", d.full_poles, pp);
    eprintln!("DC designed {:?} printed {}", d.full_dc_gain, pdc);
    eprintln!(
        "{:>10} {:>12} {:>12} {:>12} {:>12} {:>10} {:>10}",
        "f Hz", "|K1| ours", "|K1| thesis", "|K2| ours", "|K2| thesis", "|ΣK| ours", "|ΣK| th."
    );
    for f in [1.0, 10.0, 100.0, 316.0, 1e3, 1e4, 1e5, 2.5e5] {
        let w = 2.0 * std::f64::consts::PI * f;
        let g = continuous::freq_response(&d.full, w);
        let h = continuous::freq_response(&p, w);
        eprintln!(
            "{f:>10} {:>12.4e} {:>12.4e} {:>12.4e} {:>12.4e} {:>10.5} {:>10.5}",
            g[(0, 0)].norm(),
            h[(0, 0)].norm(),
            g[(0, 1)].norm(),
            h[(0, 1)].norm(),
            (g[(0, 0)] + g[(0, 1)]).norm(),
            (h[(0, 0)] + h[(0, 1)]).norm()
        );
    }
    let slow = |v: &[f64]| v.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    let ours = slow(&d.full_poles.iter().map(|p| p[0]).collect::<Vec<_>>());
    let theirs = slow(&pp.iter().map(|p| p.re).collect::<Vec<_>>());
    assert!((ours / theirs - 1.0).abs() < 0.05, "{ours} vs {theirs}");
}

#[test]
fn fusion_spec_errors_are_located() {
    let cases: &[(&str, &str, &str, &str)] = &[
        (
            "weight = { num = [0.01, 6.283185307179586e5], den = [1.0, 6.283185307179586e5] }\n",
            "",
            "filter.weight",
            "missing field `weight`",
        ),
        (
            "num = [0.01, 6.283185307179586e5], den",
            "num = [6.283185307179586e5], den",
            "filter.weight.num",
            "strictly proper",
        ),
        (
            "discretization = \"tustin\"\n",
            "discretization = \"tustin\"\ntime = \"discrete\"\n",
            "filter.time",
            "continuous",
        ),
        (
            "order = 1\n",
            "order = 1\nhankel_tol = 1e-3\n",
            "filter.hankel_tol",
            "both",
        ),
        ("order = 1\n", "order = 0\n", "filter.order", "at least 1"),
        (
            "order = 1\n",
            "fast_modes = \"drop\"\n",
            "filter.fast_modes",
            "not a fast-mode",
        ),
        (
            "den = [1.0, 62.83]",
            "den = [0.0, 62.83]",
            "filter.sensor[1].noise.den[0]",
            "leading",
        ),
        (
            "noise = { num = [1e-6, 0.06283]",
            "noise = { num = [1e-6, 1.0, 0.06283]",
            "filter.sensor[1].noise.num",
            "improper",
        ),
    ];
    for (from, to, field, msg) in cases {
        assert!(text().contains(from), "{from}");
        let e = spec::parse(&text().replacen(from, to, 1), Path::new("f.toml")).unwrap_err();
        let qforge_gen::Error::Spec(d) = &e else {
            panic!("{e}")
        };
        assert_eq!(d.field, *field, "{e}");
        assert!(d.message.contains(msg), "{e}");
        assert!(d.line.is_some(), "not located: {e}");
    }
    // One sensor too few for the declared inputs.
    let t = text();
    let cut = t.rfind("[[filter.sensor]]").unwrap();
    let end = t[cut..].find("[budget]").unwrap() + cut;
    let e = spec::parse(&format!("{}{}", &t[..cut], &t[end..]), Path::new("f.toml"))
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("filter.sensor") && e.contains("1 [[filter.sensor]]"),
        "{e}"
    );
    // An unstable model is found by the design, located at that model.
    let e = fusion::design(&parse(
        &t.replace("den = [1.0, 62.83]", "den = [1.0, -62.83]"),
    ))
    .unwrap_err()
    .to_string();
    assert!(
        e.contains("filter.sensor[1].noise") && e.contains("stable"),
        "{e}"
    );
}

/// `C (zI - A)^-1 B + D` of a discrete system at `z = e^{jωT}`, row 0.
fn discrete_response(ss: &StateSpace, w: f64, fs: f64) -> Vec<nalgebra::Complex<f64>> {
    use nalgebra::{Complex, DMatrix};
    let n = ss.n_states();
    let z = Complex::from_polar(1.0, w / fs);
    let m = DMatrix::<Complex<f64>>::from_fn(n, n, |i, j| {
        let d = if i == j { z } else { Complex::new(0.0, 0.0) };
        d - Complex::new(ss.a[(i, j)], 0.0)
    });
    let b = ss.b.map(|v| Complex::new(v, 0.0));
    let x = m.lu().solve(&b).expect("z on a pole");
    let g = ss.c.map(|v| Complex::new(v, 0.0)) * x + ss.d.map(|v| Complex::new(v, 0.0));
    g.row(0).iter().copied().collect()
}

/// Sensors with dynamics (3.47): their compensation lives in the modes above the sample
/// rate. Residualizing them costs tens of dB on `Σ S_i K_i` near Nyquist; `fast_modes =
/// "keep"` costs nothing in the continuous filter, and after Tustin the fused response
/// stays within a few dB of the continuous design where the residualized one does not.
#[test]
fn keeping_the_fast_modes_of_dynamic_sensors() {
    let resid_text = dynamic_text("");
    let keep_text = dynamic_text("fast_modes = \"keep\"\n");
    let (resid, keep) = (design(&resid_text), design(&keep_text));
    eprintln!("{}", fusion::render_text(&keep));
    assert_eq!(resid.fast_poles.len(), 3, "{:?}", resid.fast_poles);
    assert!(keep.fast_poles.is_empty());
    assert_eq!(keep.states, 5);
    assert!(
        resid.fused_max_deviation_db > 10.0,
        "{}",
        resid.fused_max_deviation_db
    );
    assert!(
        keep.fused_max_deviation_db < 1e-6,
        "{}",
        keep.fused_max_deviation_db
    );
    // The discretized filters (the flow's float reference) against the continuous design.
    let fs = 500e3;
    let s = parse(&resid_text);
    let FilterKind::Fusion(f) = &s.filter.kind else {
        panic!()
    };
    let sens = |w: f64| -> Vec<nalgebra::Complex<f64>> {
        f.sensors
            .iter()
            .map(|x| {
                let jw = nalgebra::Complex::new(0.0, w);
                let ev = |p: &[f64]| {
                    p.iter()
                        .fold(nalgebra::Complex::new(0.0, 0.0), |a, c| a * jw + c)
                };
                ev(&x.model.num) / ev(&x.model.den)
            })
            .collect()
    };
    let dr = float_reference(&parse(&resid_text)).unwrap().ss;
    let dk = float_reference(&parse(&keep_text)).unwrap().ss;
    assert_eq!((dr.n_states(), dk.n_states()), (2, 5));
    eprintln!(
        "{:>9} {:>10} {:>12} {:>12}",
        "f Hz", "|ΣSK| dB", "resid Δ dB", "keep Δ dB"
    );
    let mut worst = [0.0f64; 2];
    for fhz in [1e2, 1e3, 1e4, 3e4, 5e4, 1e5, 1.5e5, 2e5, 2.25e5, 2.4e5] {
        let w = 2.0 * std::f64::consts::PI * fhz;
        let sv = sens(w);
        let fused = |k: &[nalgebra::Complex<f64>]| -> f64 {
            k.iter()
                .zip(&sv)
                .map(|(k, s)| k * s)
                .sum::<nalgebra::Complex<f64>>()
                .norm()
        };
        let g = continuous::freq_response(&keep.full, w);
        let c = fused(&g.row(0).iter().copied().collect::<Vec<_>>());
        let db = |v: f64| 20.0 * (v / c).log10();
        let (r, k) = (
            db(fused(&discrete_response(&dr, w, fs))),
            db(fused(&discrete_response(&dk, w, fs))),
        );
        eprintln!("{fhz:>9.0} {:>10.3} {r:>12.3} {k:>12.3}", 20.0 * c.log10());
        if fhz <= 1e5 {
            worst[0] = worst[0].max(r.abs());
            worst[1] = worst[1].max(k.abs());
        }
    }
    eprintln!(
        "max |Δ| up to 100 kHz: residualized {:.3} dB, kept {:.3} dB",
        worst[0], worst[1]
    );
    assert!(worst[1] < worst[0], "{worst:?}");
}
