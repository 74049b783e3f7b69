//! Property test of the whole chain: random stable discrete filters (orders 1 to 8, 1 to 3
//! inputs, random input formats and rounding modes) are quantized by the optimizer,
//! emitted, and co-simulated on Icarus Verilog, GHDL and the C backend (gcc); every output
//! sample must equal the bit-true model's. proptest shrinks a mismatch to a small case.
//! A quarter of the cases are emitted as the parallel datapath, the others folded on 1 to
//! 3 shared multiply-accumulate units (and the schedule's register-level execution is
//! compared with the model as well). Independently, a quarter are built in the
//! delta-operator form.
//! Cases: `QFORGE_PROP_CASES` per half (default 20 in CI, two halves with different fixed
//! seeds that the test harness runs concurrently: 40 in all). `scripts/soak.sh` runs 250
//! per half (500); the counts and times are in README ("Tests and CI").

use proptest::prelude::*;
use proptest::test_runner::{Config, RngAlgorithm, TestRng, TestRunner};
use qforge_gen::analyze::wordlength::Requirements;
use qforge_gen::check::measure::{self, Stimulus};
use qforge_gen::optimize::word_lengths::{self, Options};
use qforge_gen::realize::float_datapath::FloatDatapath;
use qforge_gen::tools::cosim::{self, EnMode, Verdict};
use std::path::Path;

/// A random filter: poles inside radius 0.95 as real or complex pairs, mixed by a random
/// similarity, random B, C, D; written as a discrete state-space spec.
#[derive(Debug, Clone)]
struct Case {
    order: usize,
    inputs: usize,
    seed: u64,
    in_bits: Vec<(u32, i32)>,
    floor: bool,
    /// 0: the parallel datapath; k > 0: folded on k shared units.
    fold: u32,
}

fn case() -> impl Strategy<Value = Case> {
    (
        1usize..=8,
        1usize..=3,
        any::<u64>(),
        prop::collection::vec((8u32..=20, 0i32..=4), 3),
        any::<bool>(),
        0u32..=3,
    )
        .prop_map(|(order, inputs, seed, fmts, floor, fold)| Case {
            order,
            inputs,
            seed,
            in_bits: fmts
                .into_iter()
                .take(inputs)
                .map(|(w, d)| (w, w as i32 - 1 - d))
                .collect(),
            floor,
            fold,
        })
}

struct Rng(u64);
impl Rng {
    fn next(&mut self) -> f64 {
        self.0 ^= self.0 << 13;
        self.0 ^= self.0 >> 7;
        self.0 ^= self.0 << 17;
        (self.0 >> 11) as f64 / (1u64 << 53) as f64 * 2.0 - 1.0
    }
}

#[allow(clippy::needless_range_loop)] // index loops mirror the matrix formulas
fn spec_text(c: &Case) -> String {
    let n = c.order;
    let mut r = Rng(c.seed | 1);
    let mut a = vec![vec![0.0f64; n]; n];
    let mut k = 0;
    while k < n {
        let radius = 0.2 + 0.75 * (r.next() * 0.5 + 0.5);
        if k + 1 < n && r.next() > 0.0 {
            let w = std::f64::consts::PI * (r.next() * 0.5 + 0.5);
            a[k][k] = radius * w.cos();
            a[k][k + 1] = radius * w.sin();
            a[k + 1][k] = -radius * w.sin();
            a[k + 1][k + 1] = radius * w.cos();
            k += 2;
        } else {
            a[k][k] = radius * if r.next() > 0.0 { 1.0 } else { -1.0 };
            k += 1;
        }
    }
    // Mix by T = I + 0.3 * upper-triangular random (well conditioned, exactly invertible).
    let mut t = vec![vec![0.0f64; n]; n];
    for (i, row) in t.iter_mut().enumerate() {
        row[i] = 1.0;
        for v in row.iter_mut().skip(i + 1) {
            *v = 0.3 * r.next();
        }
    }
    // A' = T A T^-1 via solving; with unit upper-triangular T, T^-1 by back substitution.
    let mut ti = vec![vec![0.0f64; n]; n];
    for j in 0..n {
        for i in (0..n).rev() {
            let mut s = if i == j { 1.0 } else { 0.0 };
            for k in i + 1..n {
                s -= t[i][k] * ti[k][j];
            }
            ti[i][j] = s;
        }
    }
    let mul = |x: &Vec<Vec<f64>>, y: &Vec<Vec<f64>>| -> Vec<Vec<f64>> {
        (0..x.len())
            .map(|i| {
                (0..y[0].len())
                    .map(|j| (0..y.len()).map(|k| x[i][k] * y[k][j]).sum())
                    .collect()
            })
            .collect()
    };
    let am = mul(&mul(&t, &a), &ti);
    let b: Vec<Vec<f64>> = (0..n)
        .map(|_| (0..c.inputs).map(|_| 0.5 * r.next()).collect())
        .collect();
    let cm: Vec<f64> = (0..n).map(|_| 0.5 * r.next()).collect();
    let d: Vec<f64> = (0..c.inputs).map(|_| 0.3 * r.next()).collect();
    let mat = |m: &Vec<Vec<f64>>| {
        format!(
            "[{}]",
            m.iter()
                .map(|row| format!(
                    "[{}]",
                    row.iter()
                        .map(|v| format!("{v:e}"))
                        .collect::<Vec<_>>()
                        .join(", ")
                ))
                .collect::<Vec<_>>()
                .join(", ")
        )
    };
    let mut s = String::from("version = 1\nname = \"rnd\"\nsample_rate_hz = 1000.0\n");
    for (i, (w, f)) in c.in_bits.iter().enumerate() {
        s += &format!("[[input]]\nname = \"u{i}\"\nformat = \"s{w}.{f}\"\n");
    }
    s += "[[output]]\nname = \"y\"\n[filter]\ntype = \"state_space\"\n";
    s += &format!(
        "a = {}\nb = {}\nc = {}\nd = {}\n",
        mat(&am),
        mat(&b),
        mat(&vec![cm]),
        mat(&vec![d])
    );
    s += "[budget]\noutput_error_rms = 1e-3\n";
    s += &format!(
        "[target]\nrounding = \"{}\"\n",
        if c.floor { "floor" } else { "nearest" }
    );
    s
}

fn run_case(c: &Case) -> Result<(), TestCaseError> {
    let dir = tempfile::tempdir().unwrap();
    let text = spec_text(c);
    let spec = qforge_gen::spec::parse(&text, Path::new("rnd.toml"))
        .map_err(|e| TestCaseError::fail(format!("spec: {e}\n{text}")))?;
    let reference = qforge_gen::reference::float_reference::float_reference(&spec)
        .map_err(|e| TestCaseError::fail(format!("reference: {e}")))?;
    // A quarter of the cases in the delta-operator form (`x + (A - I) x + B u`: a weight-one
    // self term beside each state's own coefficient), the others as given.
    let dp = if c.seed % 4 == 1 {
        FloatDatapath::from_state_space_delta(&reference.ss, "delta_given")
    } else {
        FloatDatapath::from_state_space(&reference.ss, "given")
    };
    let req = Requirements::from(&spec);
    let sol = match word_lengths::optimize(
        &dp,
        &reference.ss,
        &req,
        &Options {
            greedy: false,
            ..Options::default()
        },
    ) {
        Ok(s) => s,
        // A random filter whose budget no word length meets is not a backend case.
        Err(qforge_gen::Error::Impossible { .. }) => return Ok(()),
        Err(e) => return Err(TestCaseError::fail(format!("optimize: {e}"))),
    };
    let folded;
    let d = if c.fold > 0 {
        folded = qforge_gen::arch::fold::fold(&sol.design, c.fold);
        &folded
    } else {
        &sol.design
    };
    d.validate()
        .map_err(|e| TestCaseError::fail(format!("folded design: {e}")))?;
    let formats: Vec<_> = d.inputs.iter().map(|p| p.format).collect();
    let m = formats.len();
    let stimuli = vec![
        Stimulus::new("noise", m, measure::uniform_noise(&formats, 160, c.seed)),
        Stimulus::new("step", m, measure::step(&formats, 2, 40)),
    ];
    if let Some(sched) = &d.schedule {
        // The schedule executed register by register computes the model's integers.
        let mut sim = qforge_model::Simulator::new(d).unwrap();
        for st in &stimuli {
            sim.reset();
            let want = sim.run(&st.codes).unwrap();
            let got = qforge_model::run_folded(d, sched, &st.codes);
            prop_assert!(
                got == want,
                "run_folded differs from the model on {}",
                st.name
            );
        }
    }
    std::fs::create_dir_all(dir.path().join("vectors")).unwrap();
    measure::write_vectors(&dir.path().join("vectors"), d, &stimuli, usize::MAX)
        .map_err(|e| TestCaseError::fail(e.to_string()))?;
    qforge_gen::emit::write(
        dir.path(),
        &qforge_gen::emit::emit_all(d, "random property test").unwrap(),
    )
    .unwrap();
    let names = vec!["noise".to_string(), "step".to_string()];
    let mut results = cosim::verilog::run_icarus(dir.path(), d, &names)
        .map_err(|e| TestCaseError::fail(e.to_string()))?;
    results.extend(
        cosim::vhdl::run_modes(dir.path(), d, &names, &[EnMode::Gaps])
            .map_err(|e| TestCaseError::fail(e.to_string()))?,
    );
    results.extend(
        cosim::c::run(dir.path(), d, &names).map_err(|e| TestCaseError::fail(e.to_string()))?,
    );
    for r in &results {
        prop_assert!(
            matches!(r.verdict, Verdict::Pass { .. }),
            "{} {}: {:?}\nspec:\n{}",
            r.backend,
            r.stimulus,
            r.verdict,
            text
        );
    }
    Ok(())
}

/// Cases per half in CI (each case: an optimized design, Icarus, GHDL, gcc and clang plain
/// and sanitized, a few seconds of CPU); the soak sets `QFORGE_PROP_CASES`.
const CI_CASES: u32 = 20;

fn run_half(seed: u8) {
    let cases: u32 = std::env::var("QFORGE_PROP_CASES")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(CI_CASES);
    let mut runner = TestRunner::new_with_rng(
        Config {
            cases,
            failure_persistence: None,
            max_shrink_iters: 64,
            ..Config::default()
        },
        TestRng::from_seed(RngAlgorithm::ChaCha, &[seed; 32]),
    );
    runner.run(&case(), |c| run_case(&c)).unwrap();
}

#[test]
fn random_filters_match_on_icarus_ghdl_and_c_first_half() {
    run_half(42);
}

#[test]
fn random_filters_match_on_icarus_ghdl_and_c_second_half() {
    run_half(43);
}
