//! The float reference against the independent references of the shared example set
//! (`shared/spec/examples/ref/<name>/meta.json` and the stimulus CSVs, computed with
//! scipy / mpmath / 256-bit simulation outside this project).
//!
//! The spec parser is written elsewhere, so the example TOML is read generically
//! (`toml::Value`) and turned into a `Spec` here.

use nalgebra::{Complex, DMatrix};
use qforge_gen::math::linalg;
use qforge_gen::math::lti::StateSpace;
use qforge_gen::reference::float_reference::{float_reference, FloatReference};
use qforge_gen::spec::{
    Budget, Covariance, Discretization, Filter, FilterKind, KalmanSpec, NoiseConvention,
    OutputSpec, PortSpec, SourceInfo, Spec, Target, Time,
};
use qforge_model::Format;
use serde_json::Value as Json;
use std::path::PathBuf;

const EXAMPLES: [&str; 10] = [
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
const STIMULI: [&str; 4] = ["step", "chirp", "noise", "sine"];

/// `shared/spec/examples` found from the crate upwards (`QFORGE_EXAMPLES` overrides).
fn examples_dir() -> PathBuf {
    if let Ok(p) = std::env::var("QFORGE_EXAMPLES") {
        return PathBuf::from(p);
    }
    let mut dir = PathBuf::from(env!("CARGO_MANIFEST_DIR"));
    loop {
        let cand = dir.join("shared/spec/examples");
        if cand.join("ref").is_dir() {
            return cand;
        }
        assert!(
            dir.pop(),
            "shared/spec/examples/ref not found above {}; set QFORGE_EXAMPLES",
            env!("CARGO_MANIFEST_DIR")
        );
    }
}

fn meta(name: &str) -> Json {
    let p = examples_dir().join("ref").join(name).join("meta.json");
    serde_json::from_str(&std::fs::read_to_string(&p).unwrap()).unwrap()
}

fn jmat(v: &Json) -> DMatrix<f64> {
    let rows: Vec<Vec<f64>> = v
        .as_array()
        .unwrap()
        .iter()
        .map(|r| {
            r.as_array()
                .unwrap()
                .iter()
                .map(|x| x.as_f64().unwrap())
                .collect()
        })
        .collect();
    let nc = rows.first().map_or(0, |r| r.len());
    DMatrix::from_fn(rows.len(), nc, |i, j| rows[i][j])
}

fn meta_ss(m: &Json) -> StateSpace {
    let d = &m["discrete"];
    StateSpace::new(jmat(&d["a"]), jmat(&d["b"]), jmat(&d["c"]), jmat(&d["d"])).unwrap()
}

// ---- TOML -> Spec ---------------------------------------------------------------------------

fn tnum(v: &toml::Value) -> f64 {
    v.as_float()
        .or_else(|| v.as_integer().map(|i| i as f64))
        .unwrap()
}

fn tvec(v: &toml::Value) -> Vec<f64> {
    v.as_array().unwrap().iter().map(tnum).collect()
}

fn tmat(v: &toml::Value) -> DMatrix<f64> {
    let rows: Vec<Vec<f64>> = v.as_array().unwrap().iter().map(tvec).collect();
    let nc = rows.first().map_or(0, |r| r.len());
    DMatrix::from_fn(rows.len(), nc, |i, j| rows[i][j])
}

fn tcov(v: &toml::Value) -> Covariance {
    if v.is_array() {
        Covariance::Matrix(tmat(v))
    } else {
        Covariance::Scalar(tnum(v))
    }
}

fn load_spec(name: &str) -> Spec {
    let text = std::fs::read_to_string(examples_dir().join(format!("{name}.toml"))).unwrap();
    spec_from_toml(&text)
}

fn spec_from_toml(text: &str) -> Spec {
    let v: toml::Value = toml::from_str(text).unwrap();
    let f = &v["filter"];
    let get = |k: &str| f.get(k);
    let time = match get("time").and_then(|t| t.as_str()) {
        Some("continuous") => Time::Continuous,
        _ => Time::Discrete,
    };
    let discretization = get("discretization").map(|d| match d.as_str().unwrap() {
        "zoh" => Discretization::Zoh,
        "tustin" => Discretization::Tustin {
            prewarp_hz: get("prewarp_hz").map(tnum),
        },
        other => panic!("discretization {other}"),
    });
    let kind = match f["type"].as_str().unwrap() {
        "state_space" => {
            let (a, b, c) = (tmat(&f["a"]), tmat(&f["b"]), tmat(&f["c"]));
            let d = get("d")
                .map(tmat)
                .unwrap_or_else(|| DMatrix::zeros(c.nrows(), b.ncols()));
            FilterKind::StateSpace { a, b, c, d }
        }
        "transfer_function" => FilterKind::TransferFunction {
            num: tvec(&f["num"]),
            den: tvec(&f["den"]),
        },
        "kalman" => {
            let (a, b, c) = (tmat(&f["a"]), tmat(&f["b"]), tmat(&f["c"]));
            let g = get("g").map(tmat).unwrap_or_else(|| b.clone());
            let e = get("e").map(tmat).unwrap_or_else(|| c.clone());
            let noise = match get("noise").and_then(|n| n.as_str()) {
                Some("continuous") => NoiseConvention::Continuous,
                _ => NoiseConvention::Discrete,
            };
            FilterKind::Kalman(KalmanSpec {
                a,
                b,
                c,
                g,
                q: tcov(&f["q"]),
                r: tcov(&f["r"]),
                e,
                noise,
            })
        }
        other => panic!("filter type {other} not used by the examples"),
    };
    let ports = |k: &str| {
        v[k].as_array()
            .unwrap()
            .iter()
            .map(|p| p["name"].as_str().unwrap().to_string())
            .collect::<Vec<_>>()
    };
    Spec {
        version: 1,
        name: v["name"].as_str().unwrap().into(),
        description: String::new(),
        sample_rate_hz: tnum(&v["sample_rate_hz"]),
        inputs: ports("input")
            .into_iter()
            .map(|name| PortSpec {
                name,
                format: Format::s(16, 15),
            })
            .collect(),
        outputs: ports("output")
            .into_iter()
            .map(|name| OutputSpec { name, format: None })
            .collect(),
        filter: Filter {
            time,
            discretization,
            kind,
        },
        budget: Budget::rms(1e-5),
        target: Target::default(),
        source: SourceInfo::default(),
    }
}

// ---- comparisons ----------------------------------------------------------------------------

/// `max |got - want| / max |want|` (0/0 = 0).
fn rel(got: &DMatrix<f64>, want: &DMatrix<f64>) -> f64 {
    assert_eq!(got.shape(), want.shape());
    let scale = want.amax();
    let diff = (got - want).amax();
    if scale == 0.0 {
        diff
    } else {
        diff / scale
    }
}

/// Element-wise relative error, for measures where every entry matters on its own scale.
fn rel_elem(got: &DMatrix<f64>, want: &DMatrix<f64>) -> f64 {
    assert_eq!(got.shape(), want.shape());
    got.iter()
        .zip(want.iter())
        .map(|(g, w)| {
            if *w == 0.0 {
                g.abs()
            } else {
                (g - w).abs() / w.abs()
            }
        })
        .fold(0.0, f64::max)
}

fn check(what: &str, err: f64, tol: f64) {
    eprintln!("{what:<58} rel err {err:.2e}");
    assert!(err <= tol, "{what}: relative error {err:.3e} > {tol:.0e}");
}

/// Largest relative distance after matching each reference pole to the nearest unused pole.
fn pole_match(got: &[Complex<f64>], want: &[Complex<f64>]) -> f64 {
    assert_eq!(got.len(), want.len());
    let mut used = vec![false; got.len()];
    let mut worst = 0.0f64;
    for w in want {
        let (i, d) = got
            .iter()
            .enumerate()
            .filter(|(i, _)| !used[*i])
            .map(|(i, g)| (i, (g - w).norm()))
            .min_by(|a, b| a.1.partial_cmp(&b.1).unwrap())
            .unwrap();
        used[i] = true;
        worst = worst.max(d / w.norm().max(f64::MIN_POSITIVE));
    }
    worst
}

fn meta_poles(m: &Json) -> Vec<Complex<f64>> {
    m["poles"]
        .as_array()
        .unwrap()
        .iter()
        .map(|p| Complex::new(p[0].as_f64().unwrap(), p[1].as_f64().unwrap()))
        .collect()
}

fn design(name: &str) -> FloatReference {
    float_reference(&load_spec(name)).unwrap_or_else(|e| panic!("{name}: {e}"))
}

fn read_csv(name: &str, stim: &str, dir: &str) -> Vec<Vec<f64>> {
    let p = examples_dir()
        .join("ref")
        .join(name)
        .join(format!("{stim}.{dir}.csv"));
    let text = std::fs::read_to_string(&p).unwrap();
    text.lines()
        .skip(1)
        .filter(|l| !l.trim().is_empty())
        .map(|l| {
            l.split(',')
                .map(|x| x.trim().parse::<f64>().unwrap())
                .collect()
        })
        .collect()
}

// ---- tests ----------------------------------------------------------------------------------

#[test]
fn zoh_of_kalman_act3_plant_matches_reference() {
    let spec = load_spec("kalman_act3");
    let FilterKind::Kalman(k) = &spec.filter.kind else {
        panic!()
    };
    let (ad, bd) = linalg::zoh(&k.a, &k.b, spec.sample_period()).unwrap();
    let m = meta("kalman_act3");
    let pd = &m["kalman"]["plant_discrete"];
    check("kalman_act3 ZOH A_d", rel(&ad, &jmat(&pd["a"])), 1e-9);
    check("kalman_act3 ZOH B_d", rel(&bd, &jmat(&pd["b"])), 1e-9);
}

#[test]
fn kalman_designs_match_reference() {
    for name in ["kalman_act3", "kalman_act3_kalmd", "kalman_fusion_gmr_sg"] {
        let fr = design(name);
        let m = meta(name);
        let km = &m["kalman"];
        let sol = fr.kalman.as_ref().unwrap();
        let pd = &km["plant_discrete"];
        check(
            &format!("{name} plant A_d"),
            rel(&sol.plant_a, &jmat(&pd["a"])),
            1e-9,
        );
        check(
            &format!("{name} plant B_d"),
            rel(&sol.plant_b, &jmat(&pd["b"])),
            1e-9,
        );
        check(
            &format!("{name} plant G_d"),
            rel(&sol.plant_g, &jmat(&pd["g"])),
            1e-9,
        );
        check(
            &format!("{name} Q_d"),
            rel(&sol.q_d, &jmat(&km["q_discrete_GQGt"])),
            1e-9,
        );
        check(
            &format!("{name} R_d"),
            rel(&sol.r_d, &jmat(&km["r"])),
            1e-12,
        );
        check(
            &format!("{name} P a-priori"),
            rel(&sol.p_apriori, &jmat(&km["P_apriori"])),
            1e-9,
        );
        check(
            &format!("{name} K (elementwise)"),
            rel_elem(&sol.k, &jmat(&km["K"])),
            1e-9,
        );
        check(
            &format!("{name} A_d K"),
            rel_elem(&sol.predictor_gain, &jmat(&km["predictor_gain_AK"])),
            1e-9,
        );
        assert!(
            sol.dare_residual_rel < 1e-12,
            "{name}: DARE residual {}",
            sol.dare_residual_rel
        );
        eprintln!(
            "{name:<58} DARE residual {:.2e} (ref {:.2e})",
            sol.dare_residual_rel,
            km["dare_residual_rel"].as_f64().unwrap()
        );
        let want = meta_ss(&m);
        check(
            &format!("{name} estimator A_f"),
            rel(&fr.ss.a, &want.a),
            1e-9,
        );
        check(
            &format!("{name} estimator B_f"),
            rel(&fr.ss.b, &want.b),
            1e-9,
        );
        check(
            &format!("{name} estimator C_f"),
            rel(&fr.ss.c, &want.c),
            1e-9,
        );
        check(
            &format!("{name} estimator D_f"),
            rel(&fr.ss.d, &want.d),
            1e-9,
        );
    }
}

#[test]
fn kalmd_noise_by_van_loan_reproduces_the_kalmd_example() {
    // kalman_act3 with noise = "continuous" is exactly the filter kalman_act3_kalmd encodes
    // (its q is Van Loan's Q_d of this plant, its r is R / T).
    let text = std::fs::read_to_string(examples_dir().join("kalman_act3.toml")).unwrap();
    let text = text.replace("q = 0.1\n", "q = 0.1\nnoise = \"continuous\"\n");
    let fr = float_reference(&spec_from_toml(&text)).unwrap();
    let sol = fr.kalman.unwrap();
    let m = meta("kalman_act3_kalmd");
    let km = &m["kalman"];
    check(
        "act3 kalmd: Van Loan Q_d vs kalmd example q",
        rel(&sol.q_d, &jmat(&km["q_discrete_GQGt"])),
        1e-9,
    );
    assert!((sol.r_d[(0, 0)] - 1e4).abs() < 1e-9);
    check(
        "act3 kalmd: P",
        rel(&sol.p_apriori, &jmat(&km["P_apriori"])),
        1e-9,
    );
    check("act3 kalmd: K", rel_elem(&sol.k, &jmat(&km["K"])), 1e-9);
    check(
        "act3 kalmd: estimator A_f",
        rel(&fr.ss.a, &meta_ss(&m).a),
        1e-9,
    );
}

#[test]
fn tustin_discretizations_match_reference() {
    for name in [
        "h2_fusion_k1k2",
        "h2_fusion_dyn",
        "complementary_1k",
        "sensor_gmr8",
        "sensor_sg8",
    ] {
        let fr = design(name);
        let want = meta_ss(&meta(name));
        check(&format!("{name} Tustin A_d"), rel(&fr.ss.a, &want.a), 1e-9);
        check(&format!("{name} Tustin B_d"), rel(&fr.ss.b, &want.b), 1e-9);
        check(&format!("{name} Tustin C_d"), rel(&fr.ss.c, &want.c), 1e-9);
        check(&format!("{name} Tustin D_d"), rel(&fr.ss.d, &want.d), 1e-9);
    }
}

#[test]
fn compensator_g4_tf_prewarp_matches_reference() {
    // A different realization than the reference's cascade: compare realization-free facts.
    let fr = design("compensator_g4");
    let m = meta("compensator_g4");
    let want = meta_ss(&m);
    check(
        "compensator_g4 poles",
        pole_match(&fr.ss.poles().unwrap(), &meta_poles(&m)),
        1e-9,
    );
    check("compensator_g4 D", rel(&fr.ss.d, &want.d), 1e-9);
    check(
        "compensator_g4 DC gain",
        rel(&fr.ss.dc_gain().unwrap(), &jmat(&m["dc_gain"])),
        1e-9,
    );
    let (h, hw) = (fr.ss.impulse_response(512), want.impulse_response(512));
    let peak = hw.iter().map(|x| x.amax()).fold(0.0, f64::max);
    let err = h
        .iter()
        .zip(&hw)
        .map(|(a, b)| (a - b).amax())
        .fold(0.0, f64::max)
        / peak;
    check("compensator_g4 impulse response (rel. to peak)", err, 1e-9);
}

#[test]
fn measures_match_reference_on_all_examples() {
    for name in EXAMPLES {
        let m = meta(name);
        let ss = meta_ss(&m);
        check(
            &format!("{name} poles"),
            pole_match(&ss.poles().unwrap(), &meta_poles(&m)),
            1e-6,
        );
        let r = ss.max_pole_radius().unwrap();
        check(
            &format!("{name} max pole radius"),
            (r - m["max_pole_radius"].as_f64().unwrap()).abs() / r,
            1e-6,
        );
        assert!(ss.is_stable());
        // Element-wise, except that an entry that is zero up to rounding (complementary_1k's
        // y_fast path: -1.2e-15) is compared relative to the largest entry.
        let dc = ss.dc_gain().unwrap();
        let dc_want = jmat(&m["dc_gain"]);
        let dc_err = dc
            .iter()
            .zip(dc_want.iter())
            .map(|(g, w)| (g - w).abs() / w.abs().max(1e-9 * dc_want.amax()))
            .fold(0.0, f64::max);
        check(&format!("{name} DC gain"), dc_err, 1e-6);
        check(
            &format!("{name} H2 norm"),
            rel_elem(&ss.h2_norm().unwrap(), &jmat(&m["h2_norm"])),
            1e-6,
        );
        let l1 = ss.l1_norm();
        assert!(l1.converged, "{name}: L1 did not converge");
        // The rigorous tail bound (not the references' truncation rule) ends the sum; the
        // reported norm is the sum plus the bound, within 1e-12 of the true norm.
        assert!(l1.tail_rel <= 1e-12, "{name} L1 tail {:e}", l1.tail_rel);
        check(
            &format!("{name} L1 norm"),
            rel_elem(&l1.norm, &jmat(&m["l1_norm"])),
            1e-6,
        );
    }
}

#[test]
fn simulate_reproduces_reference_outputs() {
    for name in EXAMPLES {
        let m = meta(name);
        let ours = design(name).ss;
        for (label, ss) in [("meta ss", meta_ss(&m)), ("designed", ours)] {
            let mut worst = 0.0f64;
            for stim in STIMULI {
                let u = read_csv(name, stim, "in");
                let want = read_csv(name, stim, "out");
                let y = ss.simulate(&u);
                assert_eq!(y.len(), want.len());
                let peak = want.iter().flatten().fold(0.0f64, |a, v| a.max(v.abs()));
                let err = y
                    .iter()
                    .flatten()
                    .zip(want.iter().flatten())
                    .map(|(a, b)| (a - b).abs())
                    .fold(0.0, f64::max);
                worst = worst.max(err / peak);
            }
            check(
                &format!("{name} simulate ({label}) vs CSV, 4 stimuli"),
                worst,
                1e-9,
            );
        }
    }
}

#[test]
fn balancing_recovers_stm32_kalman6_poles() {
    let m = meta("stm32_kalman6");
    let ss = meta_ss(&m);
    let want = meta_poles(&m);
    let balanced = pole_match(&linalg::eigenvalues(&ss.a).unwrap(), &want);
    let raw = match linalg::eigenvalues_unbalanced(&ss.a) {
        Ok(p) => pole_match(&p, &want),
        Err(_) => f64::INFINITY,
    };
    eprintln!(
        "stm32_kalman6 poles: balanced rel err {balanced:.2e} ({:.1} digits), unbalanced {raw:.2e} ({:.1} digits)",
        -balanced.log10(),
        -raw.log10()
    );
    check("stm32_kalman6 poles (balanced)", balanced, 1e-6);
    assert!(
        raw > 100.0 * balanced.max(1e-16),
        "balancing should matter here: {raw:.2e} vs {balanced:.2e}"
    );
}
