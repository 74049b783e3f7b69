//! Property test of the whole chain: random stable discrete filters (orders 1 to 8, 1 to 3
//! inputs, random input formats) written as every spec type that can hold them (state
//! space; SISO also transfer function, zpk, SOS and FIR), built in a random one of the
//! realizations that apply (given, modal, balanced, SOS cascade, FIR forms: the registry of
//! `realize::structures`), quantized by the optimizer with a random rounding (nearest,
//! floor) and overflow mode (never; saturate and saturate_internal with a narrow output
//! format), emitted parallel or folded on 1 to 3 shared multiply-accumulate units, and
//! co-simulated on Icarus Verilog, GHDL and the C backend (gcc and clang, plain and with the
//! sanitizers), on every 2nd case (`QFORGE_PROP_RUST_EVERY`) the Rust backend (rustc, with
//! overflow checks), and on every 8th case (`QFORGE_PROP_VERILATOR_EVERY`) Verilator too; every
//! output sample must equal the bit-true model's (the folded schedule's register-level
//! execution as well). A quarter of the cases (by seed) are built in the delta-operator
//! form instead (`x + (A - I) x + B u`; the registry offers it only for poles near z = 1,
//! which these random filters do not have), and a SISO IIR filter (tf, zpk, SOS) may also
//! draw the delta-operator cascade `delta_sos`, built on it for the same reason. proptest shrinks a mismatch to a small case.
//! Cases: `QFORGE_PROP_CASES` per half (default 100 in CI, two halves with different fixed
//! seeds that the test harness runs concurrently: 200 in all). `scripts/soak.sh random`
//! runs more; the counts and times are in README ("Tests and CI").

use proptest::prelude::*;
use proptest::test_runner::{Config, RngAlgorithm, TestRng, TestRunner};
use qforge_gen::analyze::wordlength::Requirements;
use qforge_gen::check::measure::{self, Stimulus};
use qforge_gen::optimize::word_lengths::{self, Options};
use qforge_gen::realize::float_datapath::FloatDatapath;
use qforge_gen::tools::cosim::{self, EnMode, Verdict};
use std::path::Path;

/// A random filter: poles inside radius 0.95 as real or complex pairs, mixed by a random
/// similarity, random B, C, D; written as the spec type `form`.
#[derive(Debug, Clone)]
struct Case {
    order: usize,
    inputs: usize,
    seed: u64,
    in_bits: Vec<(u32, i32)>,
    floor: bool,
    /// 0: the parallel datapath; k > 0: folded on k shared units.
    fold: u32,
    /// 0 state space, 1 transfer function, 2 zpk, 3 SOS, 4 FIR (1..=4 make it SISO).
    form: u8,
    /// Which applicable realization (modulo their count).
    structure: usize,
    /// 0 never, 1 saturate, 2 saturate_internal (with a narrow output format).
    overflow: u8,
}

fn case() -> impl Strategy<Value = Case> {
    (
        (1usize..=8, 1usize..=3, any::<u64>()),
        prop::collection::vec((8u32..=20, 0i32..=4), 3),
        any::<bool>(),
        0u32..=3,
        (0u8..=4, 0usize..8, 0u8..=2),
    )
        .prop_map(
            |((order, inputs, seed), fmts, floor, fold, (form, structure, overflow))| Case {
                order,
                inputs: if form == 0 { inputs } else { 1 },
                seed,
                in_bits: fmts
                    .into_iter()
                    .take(if form == 0 { inputs } else { 1 })
                    .map(|(w, d)| (w, w as i32 - 1 - d))
                    .collect(),
                floor,
                fold,
                form,
                structure,
                overflow,
            },
        )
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
    // The poles as (re, im >= 0) pairs; complex ones stand for their conjugate pair.
    let mut poles: Vec<(f64, f64)> = Vec::new();
    while k < n {
        let radius = 0.2 + 0.75 * (r.next() * 0.5 + 0.5);
        if k + 1 < n && r.next() > 0.0 {
            let w = std::f64::consts::PI * (r.next() * 0.5 + 0.5);
            a[k][k] = radius * w.cos();
            a[k][k + 1] = radius * w.sin();
            a[k + 1][k] = -radius * w.sin();
            a[k + 1][k + 1] = radius * w.cos();
            poles.push((radius * w.cos(), radius * w.sin()));
            k += 2;
        } else {
            a[k][k] = radius * if r.next() > 0.0 { 1.0 } else { -1.0 };
            poles.push((a[k][k], 0.0));
            k += 1;
        }
    }
    if c.form > 0 {
        return siso_spec_text(c, &poles, &mut r);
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
    let filter = format!(
        "type = \"state_space\"\na = {}\nb = {}\nc = {}\nd = {}\n",
        mat(&am),
        mat(&b),
        mat(&vec![cm]),
        mat(&vec![d])
    );
    spec_around(c, &filter)
}

/// Formats a vector as a TOML array.
fn vec_text(v: &[f64]) -> String {
    format!(
        "[{}]",
        v.iter()
            .map(|x| format!("{x:e}"))
            .collect::<Vec<_>>()
            .join(", ")
    )
}

/// The spec around a `[filter]` body: ports, budget (with the overflow mode) and target.
fn spec_around(c: &Case, filter: &str) -> String {
    let mut s = String::from("version = 1\nname = \"rnd\"\nsample_rate_hz = 1000.0\n");
    for (i, (w, f)) in c.in_bits.iter().enumerate() {
        s += &format!("[[input]]\nname = \"u{i}\"\nformat = \"s{w}.{f}\"\n");
    }
    s += "[[output]]\nname = \"y\"\n";
    // A saturating output gets a narrow format (10 to 14 bits, 1 integer bit).
    let w = 10 + (c.seed % 5) as u32;
    if c.overflow > 0 {
        s += &format!("format = \"s{w}.{}\"\n", w - 2);
    }
    s += "[filter]\n";
    s += filter;
    s += "[budget]\noutput_error_rms = 1e-3\n";
    match c.overflow {
        1 => s += "overflow = \"saturate\"\n",
        2 => s += "overflow = \"saturate_internal\"\noverflow_sigma = 4.0\n",
        _ => {}
    }
    s += &format!(
        "[target]\nrounding = \"{}\"\n",
        if c.floor { "floor" } else { "nearest" }
    );
    s
}

/// The SISO forms of the same poles: transfer function (the expanded polynomials), zpk,
/// SOS (one section per pole pair, real poles paired) and FIR (order + 1 to 3 order + 1
/// random taps; the poles are not used).
fn siso_spec_text(c: &Case, poles: &[(f64, f64)], r: &mut Rng) -> String {
    let n = c.order;
    // Zeros: real, within +-1.2, one per pole (a proper filter).
    let zeros: Vec<f64> = (0..n).map(|_| 1.2 * r.next()).collect();
    let gain = 0.05 + 0.2 * (r.next() * 0.5 + 0.5);
    let filter = match c.form {
        1 => {
            let mut den = vec![1.0];
            let mul = |p: &mut Vec<f64>, q: &[f64]| {
                let mut out = vec![0.0; p.len() + q.len() - 1];
                for (i, a) in p.iter().enumerate() {
                    for (j, b) in q.iter().enumerate() {
                        out[i + j] += a * b;
                    }
                }
                *p = out;
            };
            for &(re, im) in poles {
                if im == 0.0 {
                    mul(&mut den, &[1.0, -re]);
                } else {
                    mul(&mut den, &[1.0, -2.0 * re, re * re + im * im]);
                }
            }
            let mut num = vec![gain];
            for z in &zeros {
                mul(&mut num, &[1.0, -z]);
            }
            format!(
                "type = \"transfer_function\"\nnum = {}\nden = {}\n",
                vec_text(&num),
                vec_text(&den)
            )
        }
        2 => {
            let mut ps = Vec::new();
            for &(re, im) in poles {
                ps.push(format!("[{re:e}, {im:e}]"));
                if im != 0.0 {
                    ps.push(format!("[{re:e}, {:e}]", -im));
                }
            }
            let zs: Vec<String> = zeros.iter().map(|z| format!("[{z:e}, 0.0]")).collect();
            format!(
                "type = \"zpk\"\nzeros = [{}]\npoles = [{}]\ngain = {gain:e}\n",
                zs.join(", "),
                ps.join(", ")
            )
        }
        3 => {
            // Sections: each complex pair, and real poles two by two; zeros two by two.
            let mut dens: Vec<[f64; 3]> = Vec::new();
            let mut pending: Option<f64> = None;
            for &(re, im) in poles {
                if im != 0.0 {
                    dens.push([1.0, -2.0 * re, re * re + im * im]);
                } else if let Some(p) = pending.take() {
                    dens.push([1.0, -(p + re), p * re]);
                } else {
                    pending = Some(re);
                }
            }
            if let Some(p) = pending {
                dens.push([1.0, -p, 0.0]);
            }
            let mut zi = zeros.iter();
            let rows: Vec<String> = dens
                .iter()
                .enumerate()
                .map(|(k, d)| {
                    let z1 = *zi.next().unwrap_or(&0.0);
                    let z2 = *zi.next().unwrap_or(&0.0);
                    let g = if k == 0 { gain } else { 1.0 };
                    vec_text(&[g, -g * (z1 + z2), g * z1 * z2, d[0], d[1], d[2]])
                })
                .collect();
            format!("type = \"sos\"\nsections = [{}]\n", rows.join(", "))
        }
        _ => {
            let taps: Vec<f64> = (0..n + 1 + (c.seed as usize % (2 * n + 1)))
                .map(|_| 0.3 * r.next())
                .collect();
            format!("type = \"fir\"\ntaps = {}\n", vec_text(&taps))
        }
    };
    spec_around(c, &filter)
}

fn run_case(c: &Case) -> Result<(), TestCaseError> {
    let dir = tempfile::tempdir().unwrap();
    let text = spec_text(c);
    let spec = qforge_gen::spec::parse(&text, Path::new("rnd.toml"))
        .map_err(|e| TestCaseError::fail(format!("spec: {e}\n{text}")))?;
    let reference = qforge_gen::reference::float_reference::float_reference(&spec)
        .map_err(|e| TestCaseError::fail(format!("reference: {e}")))?;
    // A random one of the realizations that apply and built (the registry's order), and
    // for a SISO IIR filter also `delta_sos`, which the registry offers only for poles near
    // z = 1 (these filters have none), built from the same reference and verified as the
    // registry's candidates are.
    let mut built: Vec<FloatDatapath> =
        qforge_gen::realize::structures::candidates_for(&reference, Some(&spec.filter.kind))
            .into_iter()
            .filter_map(|c| c.datapath.ok())
            .collect();
    if (1..=3).contains(&c.form) && !built.iter().any(|d| d.realization == "delta_sos") {
        use qforge_gen::realize::structures::{self, Context};
        let ctx = Context {
            ss: &reference.ss,
            kind: Some(&spec.filter.kind),
            structure: Some(&reference.structure),
        };
        let dp = structures::delta_sos(&ctx)
            .map_err(|e| TestCaseError::fail(format!("delta_sos: {e}\n{text}")))?;
        let err = structures::equivalence_error(&reference.ss, &dp, structures::VERIFY_SAMPLES)
            .map_err(|e| TestCaseError::fail(format!("delta_sos: {e}")))?;
        prop_assert!(
            err <= structures::VERIFY_TOL,
            "delta_sos differs from the reference by {err:e}\n{text}"
        );
        built.push(dp);
    }
    let dp = if c.seed % 4 == 1 {
        FloatDatapath::from_state_space_delta(&reference.ss, "delta_given")
    } else if built.is_empty() {
        FloatDatapath::from_state_space(&reference.ss, "given")
    } else {
        built[c.structure % built.len()].clone()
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
    if runs_rust(c) {
        results.extend(
            cosim::rust::run_builds(dir.path(), d, &names, &[true])
                .map_err(|e| TestCaseError::fail(e.to_string()))?,
        );
    }
    if runs_verilator(c) {
        results.extend(
            cosim::verilog::run_verilator(dir.path(), d, &names)
                .map_err(|e| TestCaseError::fail(e.to_string()))?,
        );
    }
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
/// and sanitized, about 2 s of CPU); the soak sets `QFORGE_PROP_CASES`.
const CI_CASES: u32 = 100;

/// Verilator (a C++ build per design, the slowest backend) runs on the cases whose seed is
/// a multiple of this (`QFORGE_PROP_VERILATOR_EVERY`, default 8; 1: every case).
fn verilator_every() -> u64 {
    std::env::var("QFORGE_PROP_VERILATOR_EVERY")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(8u64)
        .max(1)
}

/// The Rust backend (one rustc build per design, about 0.5 s of CPU; the checked build
/// only: overflow checks and debug assertions on, so a too-narrow accumulator panics) runs
/// on the cases whose seed is 1 modulo this (`QFORGE_PROP_RUST_EVERY`, default 2: the odd
/// seeds, which include every delta-form case, `seed % 4 == 1`; 1: every case).
fn rust_every() -> u64 {
    std::env::var("QFORGE_PROP_RUST_EVERY")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(2u64)
        .max(1)
}

/// The generator seed of half `half` (0 or 1): `[42 + half; 32]` (CI's fixed cases), or,
/// with `QFORGE_PROP_SEED=S`, one derived from `S` and the half, so that soak chunks with
/// different `S` run different cases (`scripts/soak.sh random`).
fn half_seed(half: u8) -> [u8; 32] {
    match std::env::var("QFORGE_PROP_SEED")
        .ok()
        .and_then(|v| v.parse::<u64>().ok())
    {
        None => [42 + half; 32],
        Some(s) => {
            let mut b = [0x5a; 32];
            b[..8].copy_from_slice(&s.to_le_bytes());
            b[8] = half;
            b
        }
    }
}

/// With `QFORGE_PROP_LOG=FILE`, appends one line per passed case (the soak counts them,
/// also when a long run is stopped before its end).
fn log_pass(half: u8, c: &Case) {
    let Some(path) = std::env::var_os("QFORGE_PROP_LOG") else {
        return;
    };
    use std::io::Write;
    let line = format!(
        "pass half={half} seed={} order={} inputs={} form={} structure={} fold={} overflow={} floor={} verilator={} rust={}\n",
        c.seed,
        c.order,
        c.inputs,
        c.form,
        c.structure,
        c.fold,
        c.overflow,
        c.floor,
        runs_verilator(c),
        runs_rust(c),
    );
    let f = std::fs::OpenOptions::new()
        .create(true)
        .append(true)
        .open(&path);
    if let Ok(mut f) = f {
        let _ = f.write_all(line.as_bytes());
    }
}

/// Whether case `c` also runs on Verilator ([`verilator_every`]).
fn runs_verilator(c: &Case) -> bool {
    c.seed.is_multiple_of(verilator_every())
}

/// Whether case `c` also runs the Rust backend ([`rust_every`]).
fn runs_rust(c: &Case) -> bool {
    c.seed % rust_every() == 1 % rust_every()
}

fn run_half(half: u8) {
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
        TestRng::from_seed(RngAlgorithm::ChaCha, &half_seed(half)),
    );
    runner
        .run(&case(), |c| {
            run_case(&c)?;
            log_pass(half, &c);
            Ok(())
        })
        .unwrap();
}

#[test]
fn random_filters_match_on_icarus_ghdl_and_c_first_half() {
    run_half(0);
}

#[test]
fn random_filters_match_on_icarus_ghdl_and_c_second_half() {
    run_half(1);
}
