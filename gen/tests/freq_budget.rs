//! Frequency-response budgets (`[[budget.response]]`) and structural coefficient
//! constraints (ties), measured on designs of filters as scipy writes them
//! (`tests/data/freq_*.toml`).
//!
//! Every response figure is measured here independently of the optimizer and of qforge's
//! state-space code: the impulse response of the lowered IR (its sums run in f64 with the
//! quantized coefficient values, sample by sample), zero-padded to 2^18 samples and
//! transformed by RustFFT; the float reference is the spec's own SOS sections or taps
//! evaluated as polynomials in `z^-1`. Structural checks read the IR's coefficients and
//! compare with `==`.

mod common;

use qforge_gen::flow::Outcome;
use qforge_gen::spec::{FilterKind, ResponseKind, Spec};
use qforge_gen::{Diagnostic, Error};
use qforge_model::{Design, Operand, Target};
use rustfft::num_complex::Complex;
use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::sync::{Mutex, OnceLock};

/// FFT length of the independent response measurement.
const FFT_LEN: usize = 1 << 18;

fn data(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../tests/data")
        .join(name)
}

fn load(name: &str) -> (Spec, qforge_gen::reference::float_reference::FloatReference) {
    qforge_gen::load_reference(&data(name)).unwrap()
}

fn design(
    spec: &Spec,
    reference: &qforge_gen::reference::float_reference::FloatReference,
) -> Outcome {
    let o = qforge_gen::flow::design(spec, reference, &mut |_, _, _| {}).unwrap();
    assert!(o.violations.is_empty(), "{}: {:?}", spec.name, o.violations);
    o
}

/// The spec and its design, designed once per test binary (tests share them).
fn designed(name: &'static str) -> &'static (Spec, Outcome) {
    type Cell = &'static OnceLock<(Spec, Outcome)>;
    static CACHE: OnceLock<Mutex<HashMap<&'static str, Cell>>> = OnceLock::new();
    let cell: Cell = *CACHE
        .get_or_init(Default::default)
        .lock()
        .unwrap()
        .entry(name)
        .or_insert_with(|| Box::leak(Box::new(OnceLock::new())));
    cell.get_or_init(|| {
        let (spec, reference) = load(name);
        let o = design(&spec, &reference);
        (spec, o)
    })
}

/// Impulse response (input 0 -> output 0) of the IR's datapath with its quantized
/// coefficients, the sums evaluated in listed order as `docs/FIXED_POINT.md` says (states
/// read the previous sample, signals the current one), in f64 without node rounding.
fn ir_impulse(d: &Design, len: usize) -> Vec<f64> {
    let coef = |t: &qforge_model::Term| t.coef.map_or(1.0, |c| d.coefficients[c].quantized_value());
    let mut x = vec![0.0; d.states.len()];
    let mut h = Vec::with_capacity(len);
    for k in 0..len {
        let u = if k == 0 { 1.0 } else { 0.0 };
        let mut sig = vec![0.0; d.signals.len()];
        let mut next = x.clone();
        let mut y = 0.0;
        for s in &d.sums {
            let v: f64 = s
                .terms
                .iter()
                .map(|t| {
                    coef(t)
                        * match t.operand {
                            Operand::Input(_) => u,
                            Operand::State(i) => x[i],
                            Operand::Signal(i) => sig[i],
                        }
                })
                .sum();
            match s.target {
                Target::Output(0) => y = v,
                Target::Output(_) => {}
                Target::State(i) => next[i] = v,
                Target::Signal(i) => sig[i] = v,
            }
        }
        x = next;
        h.push(y);
    }
    h
}

/// The IR's impulse response (up to where it has decayed below 1e-18 of its peak) and `|H_q|`
/// on the FFT bins `0..=N/2`; asserts the response has decayed (the truncation is
/// negligible).
fn ir_magnitude(d: &Design) -> (Vec<f64>, Vec<f64>) {
    let h = ir_impulse(d, FFT_LEN);
    let peak = h.iter().fold(0.0f64, |a, v| a.max(v.abs()));
    let tail = h[FFT_LEN - 1000..]
        .iter()
        .fold(0.0f64, |a, v| a.max(v.abs()));
    assert!(
        tail <= 1e-14 * peak,
        "{}: impulse response not decayed within {FFT_LEN} samples ({tail:e} of {peak:e})",
        d.name
    );
    let mut buf: Vec<Complex<f64>> = h.iter().map(|&v| Complex::new(v, 0.0)).collect();
    rustfft::FftPlanner::new()
        .plan_fft_forward(FFT_LEN)
        .process(&mut buf);
    let keep = h
        .iter()
        .rposition(|v| v.abs() > 1e-18 * peak)
        .map_or(1, |k| k + 1);
    let mag = buf[..=FFT_LEN / 2].iter().map(|c| c.norm()).collect();
    (h[..keep].to_vec(), mag)
}

/// The float filter's `|H|` at `w` (rad/sample), straight from the spec's sections or taps
/// (polynomials in `z^-1`, Horner).
fn spec_at(spec: &Spec, w: f64) -> f64 {
    let poly = |c: &[f64], z1: Complex<f64>| {
        c.iter()
            .rev()
            .fold(Complex::new(0.0, 0.0), |a, &v| a * z1 + v)
    };
    let z1 = Complex::new(w.cos(), -w.sin());
    match &spec.filter.kind {
        FilterKind::Sos { sections } => sections
            .iter()
            .map(|s| poly(&s[..3], z1) / poly(&s[3..], z1))
            .product::<Complex<f64>>()
            .norm(),
        FilterKind::Fir { taps } => poly(taps, z1).norm(),
        k => panic!("no independent reference for {k:?}"),
    }
}

/// `|H_q|` at `w` from the impulse response `h` by a direct DTFT sum: the band edges fall
/// between FFT bins.
fn dtft(h: &[f64], w: f64) -> f64 {
    h.iter()
        .enumerate()
        .map(|(k, &v)| Complex::from_polar(v, -w * k as f64))
        .sum::<Complex<f64>>()
        .norm()
}

/// A limit's value (dB) on `(quantized, float)` magnitudes sampled over its band.
fn band_metric(kind: ResponseKind, pts: &[(f64, f64)], float_peak: f64) -> f64 {
    assert!(pts.len() > 10, "too few points in the band");
    let db = |x: f64| 20.0 * x.log10();
    let max_q = pts
        .iter()
        .map(|p| db(p.0))
        .fold(f64::NEG_INFINITY, f64::max);
    let min_q = pts.iter().map(|p| db(p.0)).fold(f64::INFINITY, f64::min);
    match kind {
        ResponseKind::Ripple(_) => max_q - min_q,
        ResponseKind::Attenuation(_) => db(float_peak) - max_q,
        ResponseKind::Deviation(_) => pts.iter().map(|p| db(p.0 / p.1).abs()).fold(0.0, f64::max),
    }
}

fn meets(kind: ResponseKind, v: f64) -> bool {
    match kind {
        ResponseKind::Ripple(l) | ResponseKind::Deviation(l) => v <= l,
        ResponseKind::Attenuation(l) => v >= l,
    }
}

/// Every limit of the spec, measured independently on `o`'s design: `(kind, band, value)`,
/// from the FFT bins inside the band and the DTFT at its two edges (at 200 points across a
/// band narrower than 200 bins); the attenuation
/// reference is the float filter's peak over the bins.
fn independent(spec: &Spec, o: &Outcome) -> Vec<(ResponseKind, (f64, f64), f64)> {
    let (h, q) = ir_magnitude(&o.solution.design);
    let fs = spec.sample_rate_hz;
    let rad = |hz: f64| 2.0 * std::f64::consts::PI * hz / fs;
    let f: Vec<f64> = (0..q.len())
        .map(|k| spec_at(spec, rad(k as f64 * fs / FFT_LEN as f64)))
        .collect();
    let float_peak = f.iter().cloned().fold(0.0, f64::max);
    spec.budget
        .response
        .iter()
        .map(|l| {
            let (lo, hi) = l.band_hz;
            let mut pts: Vec<(f64, f64)> = (0..q.len())
                .filter(|&k| {
                    let hz = k as f64 * fs / FFT_LEN as f64;
                    hz >= lo && hz <= hi
                })
                .map(|k| (q[k], f[k]))
                .collect();
            // The edges, and a narrow band (a notch) densely.
            let extra = if pts.len() < 200 { 200 } else { 2 };
            for j in 0..extra {
                let e = lo + (hi - lo) * j as f64 / (extra - 1) as f64;
                pts.push((dtft(&h, rad(e)), spec_at(spec, rad(e))));
            }
            (l.kind, l.band_hz, band_metric(l.kind, &pts, float_peak))
        })
        .collect()
}

#[test]
fn response_budgets_hold_on_the_exact_quantized_response() {
    println!("| filter | limit | band (Hz) | limit dB | float | predicted | measured (exact) | independent (FFT) | met |");
    for name in [
        "freq_ellip_lp6.toml",
        "freq_ellip_bp8.toml",
        "freq_notch50k.toml",
    ] {
        let (spec, o) = designed(name);
        assert!(spec.budget.response.len() >= 2);
        let ind = independent(spec, o);
        assert_eq!(o.solution.response.len(), spec.budget.response.len());
        for (r, (kind, band, v)) in o.solution.response.iter().zip(&ind) {
            println!(
                "| {} | {} | {:.0}..{:.0} | {} | {:.4} | {:.4} | {:.4} | {:.4} | {} |",
                spec.name,
                r.key,
                band.0,
                band.1,
                r.limit_db,
                r.float_db,
                r.predicted_db,
                r.measured_db,
                v,
                r.met
            );
            assert!(r.met, "{}: {r:?}", spec.name);
            assert!(
                meets(*kind, *v),
                "{}: {} measures {v:.4} dB independently (limit {})",
                spec.name,
                r.key,
                r.limit_db
            );
            // The report's exact figure and the FFT agree (bins sample the band, the report
            // refines the extrema: bins can only see less ripple/deviation and more attenuation).
            assert!(
                (r.measured_db - v).abs() < 0.01,
                "{}: {} report {:.5} vs FFT {v:.5}",
                spec.name,
                r.key,
                r.measured_db
            );
            // The first-order prediction is close to the truth at these word lengths.
            assert!(
                (r.predicted_db - r.measured_db).abs() < 0.05,
                "{}: {r:?}",
                spec.name
            );
        }
    }
}

#[test]
fn the_response_budget_changes_the_design() {
    let (spec, with) = designed("freq_ellip_lp6.toml");
    let (_, reference) = load("freq_ellip_lp6.toml");
    let mut loose = spec.clone();
    loose.budget.response.clear();
    let without = design(&loose, &reference);
    let w = independent(spec, with);
    let wo = independent(spec, &without);
    println!(
        "ellip_lp6, RMS budget {:e}: cost with the response budget {:?}, without {:?}",
        spec.budget.output_error_rms, with.solution.cost, without.solution.cost
    );
    for ((kind, band, a), (_, _, b)) in w.iter().zip(&wo) {
        println!(
            "  {} over {band:?}: with {a:.4} dB, without {b:.4} dB (limit {})",
            match kind {
                ResponseKind::Ripple(_) => "ripple",
                ResponseKind::Attenuation(_) => "attenuation",
                ResponseKind::Deviation(_) => "deviation",
            },
            kind.limit_db()
        );
        assert!(meets(*kind, *a));
    }
    assert!(
        wo.iter().any(|(k, _, v)| !meets(*k, *v)),
        "without the response budget the design should miss the mask: {wo:?}"
    );
    assert_ne!(with.solution.design, without.solution.design);
}

/// Per DF2T section of a cascade design: `(b0, b1, b2)` as quantized in the IR (the terms
/// reading the section input in the sums writing `w_i`, `s_i_1` and `s_i_2`).
fn sections(d: &Design) -> Vec<[f64; 3]> {
    let val = |t: &qforge_model::Term| t.coef.map_or(1.0, |c| d.coefficients[c].quantized_value());
    (0..d.signals.len())
        .map(|i| {
            let input = if i == 0 {
                Operand::Input(0)
            } else {
                Operand::Signal(i - 1)
            };
            let state = |j: usize| {
                let k = d
                    .states
                    .iter()
                    .position(|s| s.name == format!("s{i}_{j}"))
                    .unwrap();
                Target::State(k)
            };
            let b = |t: Target| -> f64 {
                let s = d.sums.iter().find(|s| s.target == t).unwrap();
                s.terms.iter().find(|x| x.operand == input).map_or(0.0, val)
            };
            [b(Target::Signal(i)), b(state(1)), b(state(2))]
        })
        .collect()
}

#[test]
fn a_notch_keeps_its_zeros_exactly_on_the_unit_circle() {
    let (spec, o) = designed("freq_notch50k.toml");
    let FilterKind::Sos { sections: s } = &spec.filter.kind else {
        panic!()
    };
    assert_eq!(s[0][0], s[0][2], "scipy's notch has b0 == b2");
    let d = &o.solution.design;
    assert_eq!(d.realization, "sos_cascade", "keep_unit_circle_zeros");
    let [b0, b1, b2] = sections(d)[0];
    assert_eq!(b0, b2, "b0 and b2 quantized apart: {b0:e} vs {b2:e}");
    // b0 z^2 + b1 z + b2: a complex pair with |z|^2 = b2 / b0 = 1.
    let disc = 4.0 * b0 * b2 - b1 * b1;
    assert!(disc > 0.0);
    let z = Complex::new(-b1 / (2.0 * b0), disc.sqrt() / (2.0 * b0));
    assert!(
        (z.norm() - 1.0).abs() <= 4.0 * f64::EPSILON,
        "|zero| = {} (b0 {b0:e}, b1 {b1:e}, b2 {b2:e})",
        z.norm()
    );
    let r = qforge_gen::report::design_folder::build(spec, o);
    let u = r.structural_constraints.unit_circle_zeros.as_ref().unwrap();
    assert!(u.kept && u.float_count == 2, "{u:?}");
    assert!(r.structural_constraints.ties.iter().all(|t| t.kept));
    println!(
        "notch: b0 = b2 = {b0:.10e}, b1 = {b1:.10e}, zeros at |z| = {}; {}",
        z.norm(),
        r.structural_constraints.summary
    );
}

#[test]
fn elliptic_sections_keep_their_zeros_on_the_unit_circle() {
    for name in ["freq_ellip_lp6.toml", "freq_ellip_bp8.toml"] {
        let (spec, o) = designed(name);
        let d = &o.solution.design;
        assert_eq!(d.realization, "sos_cascade", "{name}");
        for (i, [b0, _, b2]) in sections(d).into_iter().enumerate() {
            assert_eq!(b0, b2, "{name}: section {i}: b0 {b0:e} != b2 {b2:e}");
        }
        let r = qforge_gen::report::design_folder::build(spec, o);
        let u = r.structural_constraints.unit_circle_zeros.unwrap();
        assert!(u.kept, "{name}: {u:?}");
    }
}

#[test]
fn linear_phase_firs_keep_exact_symmetry() {
    for (name, sign) in [("freq_fir15.toml", 1.0), ("freq_hilbert21.toml", -1.0)] {
        let (spec, o) = designed(name);
        let FilterKind::Fir { taps } = &spec.filter.kind else {
            panic!()
        };
        let n = taps.len();
        let h = ir_impulse(&o.solution.design, n + 4);
        assert!(
            h[n..].iter().all(|v| *v == 0.0),
            "{name}: not a {n}-tap FIR"
        );
        let nonzero = h.iter().filter(|v| **v != 0.0).count();
        assert!(nonzero >= 6, "{name}: {h:?}");
        for k in 0..n {
            assert_eq!(
                h[k],
                sign * h[n - 1 - k],
                "{name} ({}): tap {k} {:e} vs tap {} {:e}",
                o.solution.design.realization,
                h[k],
                n - 1 - k,
                h[n - 1 - k]
            );
        }
        let r = qforge_gen::report::design_folder::build(spec, o);
        let lp = r.structural_constraints.linear_phase.as_ref().unwrap();
        assert!(lp.kept, "{name}: {lp:?}");
        println!(
            "{name}: {}: {}",
            o.solution.design.realization, r.structural_constraints.summary
        );
    }
}

fn spec_error(text: &str) -> Diagnostic {
    common::spec_error(text, "freq.toml")
}

const BASE: &str = r#"version = 1
name = "lp"
sample_rate_hz = 1000.0

[[input]]
name = "x"
format = "s16.15"

[[output]]
name = "y"

[filter]
type = "fir"
taps = [0.25, 0.5, 0.25]

[budget]
output_error_rms = 1e-4
"#;

#[test]
fn response_keys_are_validated() {
    let with = |entry: &str| format!("{BASE}\n[[budget.response]]\n{entry}\n");
    let ok = qforge_gen::spec::parse(
        &with("band_hz = [0.0, 100.0]\nripple_db = 0.5\ninput = \"x\"\noutput = \"y\""),
        Path::new("freq.toml"),
    )
    .unwrap();
    assert_eq!(ok.budget.response.len(), 1);
    assert_eq!(ok.budget.response[0].kind, ResponseKind::Ripple(0.5));
    assert_eq!(
        (ok.budget.response[0].input, ok.budget.response[0].output),
        (Some(0), Some(0))
    );
    let d = spec_error(&with("band_hz = [0.0, 600.0]\nripple_db = 0.5"));
    assert_eq!(d.field, "budget.response[0].band_hz");
    assert!(d.message.contains("not a band inside [0, 500] Hz"), "{d}");
    assert_eq!(d.line, Some(20), "{d}");
    let d = spec_error(&with("band_hz = [100.0]\nripple_db = 0.5"));
    assert_eq!(d.field, "budget.response[0].band_hz");
    let d = spec_error(&with(
        "band_hz = [0.0, 100.0]\nripple_db = 0.5\nattenuation_db = 40.0",
    ));
    assert_eq!(d.field, "budget.response[0]");
    assert!(
        d.message
            .contains("gives 2 limits (ripple_db, attenuation_db)"),
        "{d}"
    );
    let d = spec_error(&with("band_hz = [0.0, 100.0]"));
    assert!(d.message.contains("gives no limit"), "{d}");
    let d = spec_error(&with("band_hz = [0.0, 100.0]\nattenuation_db = -3.0"));
    assert_eq!(d.field, "budget.response[0].attenuation_db");
    let d = spec_error(&with(
        "band_hz = [0.0, 100.0]\ndeviation_db = 0.1\noutput = \"z\"",
    ));
    assert_eq!(d.field, "budget.response[0].output");
    assert!(d.message.contains("`z` is not an output"), "{d}");
    let d = spec_error(&with("band_hz = [0.0, 100.0]\nripple_db = 0.5\nedge = 3"));
    assert!(d.message.contains("unknown field `edge`"), "{d}");
}

#[test]
fn a_limit_the_float_filter_misses_is_a_spec_error() {
    let (mut spec, reference) = load("freq_ellip_lp6.toml");
    // The float filter has 0.5 dB of ripple: 0.4 dB cannot be promised.
    spec.budget.response[0].kind = ResponseKind::Ripple(0.4);
    match qforge_gen::flow::design(&spec, &reference, &mut |_, _, _| {}) {
        Err(Error::Spec(d)) => {
            assert_eq!(d.field, "budget.response[0].ripple_db");
            assert!(
                d.message
                    .contains("the float filter itself has ripple 0.5000 dB"),
                "{d}"
            );
        }
        other => panic!(
            "expected a spec error, got {:?}",
            other.map(|o| o.solution.cost)
        ),
    }
    // A deviation band over a zero of the float response.
    let (mut spec, reference) = load("freq_notch50k.toml");
    spec.budget.response[0].kind = ResponseKind::Deviation(1.0);
    spec.budget.response[0].band_hz = (49e3, 51e3);
    match qforge_gen::flow::design(&spec, &reference, &mut |_, _, _| {}) {
        Err(Error::Spec(d)) => {
            assert_eq!(d.field, "budget.response[0].deviation_db");
            assert!(d.message.contains("a deviation in dB is undefined"), "{d}");
        }
        other => panic!(
            "expected a spec error, got {:?}",
            other.map(|o| o.solution.cost)
        ),
    }
}

#[test]
fn mimo_limits_apply_per_path() {
    use qforge_gen::spec::ResponseLimit;
    // The shared complementary filter: y_slow low-passed, y_fast high-passed (1 kHz).
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../examples/complementary_1k.toml");
    let (mut spec, reference) = qforge_gen::load_reference(&path).unwrap();
    let limit = |band_hz, kind, input| ResponseLimit {
        band_hz,
        kind,
        input,
        output: None,
    };
    spec.budget.response = vec![
        // The low-pass path passes up to a few hundred Hz.
        limit((0.0, 200.0), ResponseKind::Deviation(0.01), Some(0)),
        // and is at least 40 dB down from 200 kHz.
        limit((200e3, 500e3), ResponseKind::Attenuation(40.0), Some(0)),
        // Both paths: within 0.05 dB of the float response around 20 kHz.
        limit((15e3, 25e3), ResponseKind::Deviation(0.05), None),
    ];
    let o = design(&spec, &reference);
    let r = &o.solution.response;
    let paths: Vec<(usize, &str)> = r.iter().map(|x| (x.index, x.input.as_str())).collect();
    assert_eq!(
        paths,
        vec![(0, "y_slow"), (1, "y_slow"), (2, "y_slow"), (2, "y_fast")]
    );
    for x in r {
        assert!(x.met, "{x:?}");
        assert_eq!(x.output, "x_hat");
        println!(
            "{} #{} {} on {:?}: float {:.4}, predicted {:.4}, measured {:.4}",
            x.input, x.index, x.key, x.band_hz, x.float_db, x.predicted_db, x.measured_db
        );
    }
    // The high-pass path is not 40 dB down at 200 kHz: the same limit on it is the spec's
    // error, located at the entry.
    spec.budget.response[1].input = Some(1);
    match qforge_gen::flow::design(&spec, &reference, &mut |_, _, _| {}) {
        Err(Error::Spec(d)) => {
            assert_eq!(d.field, "budget.response[1].attenuation_db");
            assert!(d.message.contains("on y_fast -> x_hat"), "{d}");
        }
        other => panic!(
            "expected a spec error, got {:?}",
            other.map(|o| o.solution.cost)
        ),
    }
}
