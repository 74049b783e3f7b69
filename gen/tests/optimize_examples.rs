//! Word-length optimization on the shared examples, checked bit-true against the float
//! reference (the given realization from `meta.json`).

use nalgebra::DMatrix;
use qforge_gen::analyze::wordlength::Requirements;
use qforge_gen::math::lti::StateSpace;
use qforge_gen::optimize::word_lengths::{optimize, Options, Solution};
use qforge_gen::realize::float_datapath::FloatDatapath;
use qforge_gen::spec::{Budget, OutputSpec, OverflowPolicy, PortSpec, Target};
use qforge_gen::Error;
use qforge_model::{Design, Format, Simulator};
use serde_json::Value;
use std::path::PathBuf;
use std::time::Instant;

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

fn ref_dir() -> PathBuf {
    PathBuf::from("/work/shared/spec/examples/ref")
}

fn matrix(v: &Value) -> DMatrix<f64> {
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
    let (r, c) = (rows.len(), rows.first().map_or(0, |r| r.len()));
    DMatrix::from_fn(r, c, |i, j| rows[i][j])
}

fn load(name: &str) -> (StateSpace, Requirements) {
    let text = std::fs::read_to_string(ref_dir().join(name).join("meta.json")).unwrap();
    let m: Value = serde_json::from_str(&text).unwrap();
    let d = &m["discrete"];
    let ss = StateSpace::new(
        matrix(&d["a"]),
        matrix(&d["b"]),
        matrix(&d["c"]),
        matrix(&d["d"]),
    )
    .unwrap();
    let inputs = m["inputs"]
        .as_array()
        .unwrap()
        .iter()
        .map(|p| PortSpec {
            name: p["name"].as_str().unwrap().into(),
            format: p["format"].as_str().unwrap().parse().unwrap(),
        })
        .collect();
    let outputs = m["outputs"]
        .as_array()
        .unwrap()
        .iter()
        .map(|p| OutputSpec {
            name: p["name"].as_str().unwrap().into(),
            format: p["format"].as_str().map(|s| s.parse::<Format>().unwrap()),
        })
        .collect();
    let b = &m["budget"];
    let budget = Budget {
        output_error_max: b["output_error_max"].as_f64(),
        pole_radius_max: b["pole_radius_max"].as_f64(),
        overflow: match b["overflow"].as_str() {
            Some("saturate") => OverflowPolicy::Saturate,
            _ => OverflowPolicy::Never,
        },
        ..Budget::rms(b["output_error_rms"].as_f64().unwrap())
    };
    let req = Requirements {
        name: name.into(),
        source_file: format!("{name}.toml"),
        sample_rate_hz: m["sample_rate_hz"].as_f64().unwrap(),
        inputs,
        outputs,
        budget,
        target: Target::default(),
    };
    (ss, req)
}

/// splitmix64
struct Rng(u64);
impl Rng {
    fn next(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }
}

/// Measured RMS of bit-true minus float per output, and the overflow events, on 2^16
/// i.i.d. uniform full-range raw inputs.
fn measure(design: &Design, reference: &StateSpace, seed: u64) -> (Vec<f64>, u64) {
    let n = 1 << 16;
    let mut rng = Rng(seed);
    let m = design.inputs.len();
    let mut raw = Vec::with_capacity(n * m);
    let mut real = Vec::with_capacity(n);
    for _ in 0..n {
        let mut row = Vec::with_capacity(m);
        for p in &design.inputs {
            let f = p.format;
            let span = (f.max_raw() - f.min_raw() + 1) as u64;
            let r = f.min_raw() as i64 + (rng.next() % span) as i64;
            raw.push(r);
            row.push(f.to_real(r));
        }
        real.push(row);
    }
    let mut sim = Simulator::new(design).unwrap();
    let out = sim.run(&raw).unwrap();
    let yf = reference.simulate(&real);
    let p = design.outputs.len();
    let mut rms = vec![0.0; p];
    for k in 0..n {
        for o in 0..p {
            let e = design.outputs[o].format.to_real(out[k * p + o]) - yf[k][o];
            rms[o] += e * e;
        }
    }
    for r in &mut rms {
        *r = (*r / n as f64).sqrt();
    }
    (rms, sim.stats().total_overflows())
}

/// The sign-matched worst-case input for node `state` (FloPoCo/dspfilters style): drives
/// every input at full scale with the sign of its impulse response to that state, so the
/// state peaks at its L1 bound at the last sample. `neg` flips the target sign.
fn worst_case_input(ss: &StateSpace, design: &Design, state: usize, neg: bool) -> Vec<i64> {
    let len = 4096;
    let to_state = StateSpace {
        a: ss.a.clone(),
        b: ss.b.clone(),
        c: DMatrix::identity(ss.a.nrows(), ss.a.nrows()),
        d: DMatrix::zeros(ss.a.nrows(), ss.b.ncols()),
    };
    let h = to_state.impulse_response(len + 1);
    let m = design.inputs.len();
    let mut raw = vec![0i64; len * m];
    for k in 0..len {
        // x[len-1] = sum_k h[len-1-k] u[k]; the state is read after the step at len-1.
        let hk = &h[len - k];
        for i in 0..m {
            let f = design.inputs[i].format;
            let pos = (hk[(state, i)] >= 0.0) != neg;
            raw[k * m + i] = if pos {
                f.max_raw() as i64
            } else {
                f.min_raw() as i64
            };
        }
    }
    // one more sample so the peaked state is written
    raw.extend(std::iter::repeat_n(0, m));
    raw
}

fn run(name: &str) -> (StateSpace, Requirements, qforge_gen::Result<Solution>, f64) {
    let (ss, req) = load(name);
    let dp = FloatDatapath::from_state_space(&ss, "given");
    let t = Instant::now();
    let r = optimize(&dp, &ss, &req, &Options::default());
    (ss, req, r, t.elapsed().as_secs_f64())
}

#[test]
fn examples_meet_budget_bit_true() {
    let mut rows = Vec::new();
    let mut strictly_better = 0;
    let mut solved = 0;
    for name in EXAMPLES {
        let (ss, req, r, secs) = run(name);
        let sol = match r {
            Ok(s) => s,
            Err(e) => {
                assert_eq!(name, "stm32_kalman6", "{name}: {e}");
                assert!(matches!(e, Error::Impossible { .. }), "{name}: {e}");
                rows.push(format!(
                    "{name:22} Impossible in the given form ({secs:.2} s): {e}"
                ));
                continue;
            }
        };
        solved += 1;
        sol.design.validate().unwrap();
        assert!(sol.cost.key() <= sol.baseline.cost.key(), "{name}");
        if sol.cost.key() < sol.baseline.cost.key() {
            strictly_better += 1;
        }
        let (meas, ovf) = measure(&sol.design, &ss, 0x5eed ^ name.len() as u64);
        assert_eq!(ovf, 0, "{name}: overflow events with overflow = never");
        for (o, out) in sol.analysis.outputs.iter().enumerate() {
            let b = req.budget.output_error_rms;
            assert!(
                out.predicted_rms <= b,
                "{name}: predicted {} > {b}",
                out.predicted_rms
            );
            assert!(meas[o] <= b, "{name}: measured {} > {b}", meas[o]);
            if let Some(mx) = req.budget.output_error_max {
                assert!(
                    out.bound_max <= mx,
                    "{name}: bound {} > {mx}",
                    out.bound_max
                );
            }
            let db = 20.0 * (out.predicted_rms / meas[o]).log10();
            assert!(
                db.abs() <= 2.0,
                "{name}: predicted {} vs measured {} ({db:.2} dB)",
                out.predicted_rms,
                meas[o]
            );
            if let Some(r) = req.budget.pole_radius_max {
                assert!(sol.analysis.quantized_max_radius <= r);
            }
            rows.push(format!(
                "{name:22} dsp {:>3}/{:<3} bits {:>5}/{:<5} coefbits {:>4}/{:<4} W={:<2} pred {:.3e} meas {:.3e} ({db:+.2} dB) budget {:.1e} bound {:.2e} deadband {:.2e} r {:.5} {secs:.2} s",
                sol.cost.dsp_blocks,
                sol.baseline.cost.dsp_blocks,
                sol.cost.adder_bits + sol.cost.register_bits,
                sol.baseline.cost.adder_bits + sol.baseline.cost.register_bits,
                sol.cost.coefficient_bits,
                sol.baseline.cost.coefficient_bits,
                sol.baseline.word_length,
                out.predicted_rms,
                meas[o],
                b,
                out.bound_max,
                out.deadband,
                sol.analysis.quantized_max_radius
            ));
        }
        // The sign-matched worst case never overflows the (unsabotaged) design.
        for st in 0..ss.a.nrows() {
            for neg in [false, true] {
                let mut sim = Simulator::new(&sol.design).unwrap();
                sim.run(&worst_case_input(&ss, &sol.design, st, neg))
                    .unwrap();
                assert_eq!(
                    sim.stats().total_overflows(),
                    0,
                    "{name}: worst case for x{st}"
                );
            }
        }
    }
    println!("example                optimized/uniform cost, predicted vs measured RMS");
    for r in &rows {
        println!("{r}");
    }
    assert!(solved >= 9);
    assert!(
        strictly_better * 2 > solved,
        "optimized strictly cheaper on only {strictly_better} of {solved}"
    );
}

#[test]
fn deterministic() {
    for name in ["sensor_gmr8", "kalman_fusion_gmr_sg"] {
        let (_, _, a, _) = run(name);
        let (_, _, b, _) = run(name);
        assert_eq!(a.unwrap().design.to_json(), b.unwrap().design.to_json());
    }
}

#[test]
fn sabotage_one_guard_bit_overflows() {
    let (ss, _, r, _) = run("sensor_gmr8");
    let sol = r.unwrap();
    // The most critical state: highest ratio of its worst-case peak to its format's range.
    let n = ss.a.nrows();
    let l1 = StateSpace {
        a: ss.a.clone(),
        b: ss.b.clone(),
        c: DMatrix::identity(n, n),
        d: DMatrix::zeros(n, ss.b.ncols()),
    }
    .l1_norm()
    .norm;
    let util = |i: usize| {
        let peak: f64 = (0..ss.b.ncols()).map(|k| l1[(i, k)]).sum();
        peak / sol.design.states[i].format.msb_weight()
    };
    let crit = (0..n).max_by(|&a, &b| util(a).total_cmp(&util(b))).unwrap();
    assert!(
        util(crit) > 0.5,
        "state x{crit} has more than one guard bit"
    );
    let mut bad = sol.design.clone();
    bad.states[crit].format.word -= 1;
    bad.validate().unwrap();
    let mut events = 0;
    for neg in [false, true] {
        let mut sim = Simulator::new(&bad).unwrap();
        sim.run(&worst_case_input(&ss, &bad, crit, neg)).unwrap();
        events += sim.stats().total_overflows();
    }
    println!(
        "sabotaged x{crit} (utilization {:.3}): {events} overflow events",
        util(crit)
    );
    assert!(events > 0, "removing a guard bit of x{crit} went unnoticed");
}

#[test]
fn impossible_budget_names_the_constraint() {
    let (ss, mut req) = load("compensator_g4");
    req.budget.output_error_rms = 1e-30;
    let dp = FloatDatapath::from_state_space(&ss, "given");
    match optimize(&dp, &ss, &req, &Options::default()) {
        Err(Error::Impossible { constraint, needed }) => {
            assert!(
                constraint.contains("budget.output_error_rms"),
                "{constraint}: {needed}"
            );
        }
        other => panic!("expected Impossible, got {:?}", other.map(|s| s.cost)),
    }
}

#[test]
fn given_output_format_too_small_is_a_spec_error() {
    let (ss, mut req) = load("sensor_gmr8");
    req.outputs[0].format = Some("s8.7".parse().unwrap());
    let dp = FloatDatapath::from_state_space(&ss, "given");
    let e = optimize(&dp, &ss, &req, &Options::default()).err().unwrap();
    let msg = e.to_string();
    assert!(msg.contains("output[0].format"), "{msg}");
}

#[test]
fn from_spec_end_to_end() {
    let path = PathBuf::from("/work/shared/spec/examples/h2_fusion_k1k2.toml");
    let (spec, fr) = qforge_gen::load_reference(&path).unwrap();
    let req = Requirements::from(&spec);
    let dp = FloatDatapath::from_state_space(&fr.ss, "given");
    let sol = optimize(&dp, &fr.ss, &req, &Options::default()).unwrap();
    sol.design.validate().unwrap();
    assert_eq!(sol.design.name, spec.name);
    assert_eq!(
        sol.design.generator,
        concat!("qforge ", env!("CARGO_PKG_VERSION"))
    );
    let (meas, ovf) = measure(&sol.design, &fr.ss, 7);
    assert_eq!(ovf, 0);
    assert!(meas[0] <= spec.budget.output_error_rms);
    // The result serializes for the report.
    let json = serde_json::to_string(&sol).unwrap();
    assert!(json.contains("predicted_rms"));
}

/// A 20-state filter (10 resonant modes, radius 0.99, mixed by a dense similarity) in its
/// dense given form meets its budget bit-true. Slow in this form (the design flow gives the
/// descent only to cheap structures; timing lives in `cargo bench -p qforge-gen`), so
/// run with `--ignored`.
#[test]
#[ignore]
fn twenty_states_runtime() {
    let n = 20;
    let mut a = DMatrix::zeros(n, n);
    for k in 0..n / 2 {
        let (r, w) = (0.99 - 0.004 * k as f64, 0.05 + 0.15 * k as f64);
        a[(2 * k, 2 * k)] = r * w.cos();
        a[(2 * k, 2 * k + 1)] = -r * w.sin();
        a[(2 * k + 1, 2 * k)] = r * w.sin();
        a[(2 * k + 1, 2 * k + 1)] = r * w.cos();
    }
    let mut rng = Rng(42);
    let mut unit = || (rng.next() >> 11) as f64 / (1u64 << 53) as f64 - 0.5;
    let t = DMatrix::from_fn(n, n, |i, j| if i == j { 1.0 } else { 0.3 * unit() });
    let b = DMatrix::from_fn(n, 1, |_, _| 0.05 * unit());
    let c = DMatrix::from_fn(1, n, |_, _| 0.2 * unit());
    let ss = StateSpace::new(a, b, c, DMatrix::from_element(1, 1, 0.1))
        .unwrap()
        .similarity(&t)
        .unwrap();
    let (_, mut req) = load("sensor_gmr8");
    req.budget.pole_radius_max = None;
    req.budget.output_error_rms = 1e-4;
    let dp = FloatDatapath::from_state_space(&ss, "given");
    let t0 = Instant::now();
    let sol = optimize(&dp, &ss, &req, &Options::default()).unwrap();
    let secs = t0.elapsed().as_secs_f64();
    let (meas, ovf) = measure(&sol.design, &ss, 3);
    println!(
        "20 states: {secs:.1} s, dsp {} (uniform {}), predicted {:.3e}, measured {:.3e}, overflows {ovf}",
        sol.cost.dsp_blocks, sol.baseline.cost.dsp_blocks, sol.analysis.outputs[0].predicted_rms, meas[0]
    );
    assert!(meas[0] <= 1e-4);
}

/// The Q15 biquad of issue 12 (`tests/data/q15_biquad.toml`): its 16-bit output rounding
/// alone is 88 % of the RMS budget. The fixed 0.8 margin used to make it impossible; now the
/// optimizer finds the floor and designs between it and the budget.
#[test]
fn margin_moves_toward_the_budget_only_as_far_as_needed() {
    let path = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../tests/data/q15_biquad.toml");
    let (spec, fr) = qforge_gen::load_reference(&path).unwrap();
    let req = Requirements::from(&spec);
    let dp = FloatDatapath::from_state_space(&fr.ss, "given");
    let sol = optimize(&dp, &fr.ss, &req, &Options::default()).unwrap();
    let floor = sol
        .rms_floor
        .expect("the 0.8 margin could not be met: floor computed");
    let rounding = 2f64.powi(-15) / 12f64.sqrt() / 1e-5;
    assert!(
        floor >= rounding * (1.0 - 1e-9) && floor < rounding * 1.01,
        "{floor} vs {rounding}"
    );
    assert!(
        (sol.margin - 0.5 * (floor + 1.0)).abs() < 1e-12,
        "{}",
        sol.margin
    );
    let pred = sol.analysis.outputs[0].predicted_rms;
    assert!(pred <= sol.margin * 1e-5 && pred >= floor * 1e-5, "{pred}");
    let (meas, ovf) = measure(&sol.design, &fr.ss, 11);
    assert_eq!(ovf, 0);
    assert!(meas[0] <= 1e-5, "{}", meas[0]);
    // A retry after a missed measurement: tighter than the design that missed, never below
    // the floor.
    let retry = Options {
        margin: sol.margin_used * 0.7,
        margin_limit: sol.margin,
        ..Options::default()
    };
    let tight = optimize(&dp, &fr.ss, &req, &retry).unwrap();
    assert!(
        tight.margin < sol.margin && tight.margin > floor,
        "{}",
        tight.margin
    );
    assert!(tight.analysis.outputs[0].predicted_rms <= tight.margin * 1e-5);
    // Nothing between the floor and a limit below it: impossible, saying so.
    let none = Options {
        margin: 0.5,
        margin_limit: floor * 0.99,
        ..Options::default()
    };
    match optimize(&dp, &fr.ss, &req, &none) {
        Err(Error::Impossible { needed, .. }) => {
            assert!(needed.contains("cannot go below"), "{needed}")
        }
        other => panic!("expected Impossible, got {:?}", other.map(|s| s.margin)),
    }
    // A budget below the floor: one message naming the output rounding.
    let mut tight_req = req.clone();
    tight_req.budget.output_error_rms = 8.5e-6;
    match optimize(&dp, &fr.ss, &tight_req, &Options::default()) {
        Err(Error::Impossible { constraint, needed }) => {
            assert_eq!(constraint, "budget.output_error_rms = 8.5e-6");
            assert!(
                needed.contains(
                    "rounding to the output format s16.15 alone gives an RMS error of 8.810e-6"
                ) && needed.contains("widen the output format"),
                "{needed}"
            );
        }
        other => panic!("expected Impossible, got {:?}", other.map(|s| s.margin)),
    }
    // A budget the 0.8 margin meets keeps it (the shared examples' designs do not change).
    let mut easy = req.clone();
    easy.budget.output_error_rms = 2e-5;
    let e = optimize(&dp, &fr.ss, &easy, &Options::default()).unwrap();
    assert_eq!((e.margin, e.rms_floor), (0.8, None));
}
