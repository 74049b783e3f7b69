//! The Verilog backend against the bit-true model: every shared example designs with the
//! real flow, then Icarus Verilog and Verilator match the model's vectors sample for sample
//! in both `en` modes, `verilator --lint-only -Wall` is silent and Yosys synthesizes with
//! `check -assert` and no latch. Hand-built designs stress the corner cases of the
//! arithmetic (unsigned ports, negative and oversized fractions, left-shift quantization,
//! saturate and wrap that really overflow, floor and nearest on negative values, signal
//! chains, accumulators wider than 64 bits).

use qforge_gen::check::measure::{self, Stimulus};
use qforge_gen::emit::{self, Header};
use qforge_gen::tools::cosim::verilog::{lint_verilator, run, synth_yosys};
use qforge_gen::tools::cosim::{BackendResult, Verdict};
use qforge_model::{
    Coefficient, Design, Format, Operand, Overflow, Port, Register, Rounding, Sum, Target, Term,
};
use std::path::{Path, PathBuf};
use std::sync::Mutex;
use std::time::Instant;

fn examples_dir() -> PathBuf {
    PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/../examples"))
}

fn example_names() -> Vec<String> {
    let mut v: Vec<String> = std::fs::read_dir(examples_dir())
        .unwrap()
        .filter_map(|e| {
            let p = e.unwrap().path();
            (p.extension()? == "toml").then(|| p.file_stem().unwrap().to_string_lossy().into())
        })
        .collect();
    v.sort();
    assert_eq!(v.len(), 10, "expected the 10 shared examples, found {v:?}");
    v
}

/// The stimulus names of a design folder (`vectors/<stim>.in.csv`).
fn stimuli(dir: &Path) -> Vec<String> {
    let mut v: Vec<String> = std::fs::read_dir(dir.join("vectors"))
        .unwrap()
        .filter_map(|e| {
            let n = e.unwrap().file_name().to_string_lossy().into_owned();
            n.strip_suffix(".in.csv").map(str::to_string)
        })
        .collect();
    v.sort();
    v
}

/// Runs the real flow on an example into `dir`; returns the design.
fn design_example(name: &str, dir: &Path) -> Design {
    let spec_path = examples_dir().join(format!("{name}.toml"));
    let (spec, reference) = qforge_gen::load_reference(&spec_path).unwrap();
    let outcome = qforge_gen::flow::design(&spec, &reference, &mut |_, _, _| {}).unwrap();
    let report = qforge_gen::report::design_folder::build(&spec, &outcome);
    qforge_gen::report::design_folder::write_dir(
        dir,
        &spec,
        &outcome,
        &report,
        "qforge design (test)",
    )
    .unwrap();
    outcome.solution.design.clone()
}

/// Every result passed, with the number of samples compared; panics naming the failures.
fn assert_all_pass(what: &str, results: &[BackendResult], expected_runs: usize) -> usize {
    let bad: Vec<&BackendResult> = results
        .iter()
        .filter(|r| !matches!(r.verdict, Verdict::Pass { .. }))
        .collect();
    assert!(bad.is_empty(), "{what}: {} failures: {bad:#?}", bad.len());
    assert_eq!(results.len(), expected_runs, "{what}: result count");
    results
        .iter()
        .map(|r| match r.verdict {
            Verdict::Pass { samples } => samples,
            _ => 0,
        })
        .sum()
}

/// Checks one design folder with every tool; returns a report line.
fn check_folder(what: &str, dir: &Path, design: &Design) -> String {
    let t0 = Instant::now();
    let lint = lint_verilator(dir, design).unwrap();
    assert!(
        lint.is_empty(),
        "{what}: verilator -Wall warnings:\n{}",
        lint.join("\n")
    );
    let synth = synth_yosys(dir, design).unwrap();
    let stims = stimuli(dir);
    assert!(!stims.is_empty(), "{what}: no vectors");
    let results = run(dir, design, &stims).unwrap();
    let samples = assert_all_pass(what, &results, stims.len() * 2 * 2);
    for backend in ["icarus", "verilator"] {
        assert_eq!(
            results.iter().filter(|r| r.backend == backend).count(),
            stims.len() * 2,
            "{what}: {backend} results"
        );
    }
    format!(
        "{what:<22} {:>3} stimuli x 2 modes x 2 simulators pass ({samples} samples), yosys {} cells, {} multipliers, {:.1} s",
        stims.len(),
        synth.cells,
        synth.multipliers,
        t0.elapsed().as_secs_f64()
    )
}

#[test]
#[ignore = "the example tier is tests/verify_examples.rs (qforge verify runs every backend); run with --ignored"]
fn every_example_matches_the_model_in_icarus_and_verilator() {
    let tmp = tempfile::tempdir().unwrap();
    let names = example_names();
    let queue = Mutex::new(names.clone());
    let lines = Mutex::new(Vec::new());
    let t0 = Instant::now();
    std::thread::scope(|s| {
        for _ in 0..2 {
            s.spawn(|| loop {
                let Some(name) = queue.lock().unwrap().pop() else {
                    break;
                };
                let dir = tmp.path().join(&name);
                let d = design_example(&name, &dir);
                let line = check_folder(&name, &dir, &d);
                eprintln!("{line}");
                lines.lock().unwrap().push(line);
            });
        }
    });
    let lines = lines.into_inner().unwrap();
    assert_eq!(lines.len(), names.len());
    eprintln!(
        "{} examples in {:.1} s",
        names.len(),
        t0.elapsed().as_secs_f64()
    );
}

// ---------------------------------------------------------------------------------------
// Hand-built corner cases

fn port(name: &str, f: &str) -> Port {
    Port {
        name: name.into(),
        format: f.parse().unwrap(),
    }
}

fn reg(name: &str, f: &str) -> Register {
    Register {
        name: name.into(),
        format: f.parse().unwrap(),
        note: String::new(),
    }
}

fn coef(name: &str, raw: i64, f: &str) -> Coefficient {
    let format: Format = f.parse().unwrap();
    Coefficient {
        name: name.into(),
        raw,
        format,
        value: format.to_real(raw),
    }
}

fn term(coef: Option<usize>, operand: Operand) -> Term {
    Term { coef, operand }
}

/// A sum with the narrowest accumulator the model accepts (plus `extra` bits).
fn sum(
    d: &Design,
    target: Target,
    terms: Vec<Term>,
    acc_frac: i32,
    rounding: Rounding,
    overflow: Overflow,
    extra: u32,
) -> Sum {
    let mut s = Sum {
        target,
        terms,
        acc_width: 128,
        acc_frac,
        rounding,
        overflow,
        note: String::new(),
    };
    s.acc_width = d
        .required_acc_width(&s)
        .unwrap_or_else(|| panic!("{}: sum for {target:?} is unbounded", d.name))
        + extra;
    s
}

fn base(name: &str, inputs: Vec<Port>, outputs: Vec<Port>, states: Vec<Register>) -> Design {
    Design {
        format_version: qforge_model::ir::FORMAT_VERSION,
        name: name.into(),
        generator: "qforge test".into(),
        sample_rate_hz: 1.0,
        realization: "hand_built".into(),
        inputs,
        outputs,
        states,
        signals: Vec::new(),
        coefficients: Vec::new(),
        sums: Vec::new(),
        latency: 1,
        clocks_per_sample: 1,
        schedule: None,
    }
}

/// Writes the Verilog and the vectors (full-range noise, extremes) of a hand-built design.
fn folder(root: &Path, d: &Design) -> PathBuf {
    d.validate().unwrap();
    let dir = root.join(&d.name);
    let files = emit::verilog::emit(d, &Header::new(d, "hand-built test design")).unwrap();
    emit::write(&dir, &files).unwrap();
    let formats: Vec<Format> = d.inputs.iter().map(|p| p.format).collect();
    let m = formats.len();
    let mut extremes = Vec::new();
    for k in 0..64 {
        for (i, f) in formats.iter().enumerate() {
            let pick = (k >> (i % 3)) % 4;
            extremes.push(match pick {
                0 => f.max_raw() as i64,
                1 => f.min_raw() as i64,
                2 => 0,
                _ => (f.max_raw() / 2) as i64,
            });
        }
    }
    let stims = vec![
        Stimulus::new("noise", m, measure::uniform_noise(&formats, 300, 7)),
        Stimulus::new("extremes", m, extremes),
        Stimulus::new("chirp", m, measure::chirp(&formats, 200)),
    ];
    measure::write_vectors(&dir.join("vectors"), d, &stims, usize::MAX).unwrap();
    dir
}

/// The corner-case designs.
fn corner_designs() -> Vec<Design> {
    let mut v = Vec::new();

    // Unsigned input and output, unsigned coefficient, negative fraction bits, saturation
    // of an unsigned target from a signed accumulator (negative values clamp to 0).
    {
        let mut d = base(
            "corner_unsigned",
            vec![port("u", "u8.0"), port("s", "s6.-2")],
            vec![port("y", "u7.-1"), port("z", "u12.3")],
            vec![reg("x", "u9.0")],
        );
        d.coefficients = vec![
            coef("cu", 200, "u8.7"),
            coef("cn", -3, "s4.-1"),
            coef("cx", 77, "u7.7"),
        ];
        let y = sum(
            &d,
            Target::Output(0),
            vec![
                term(Some(0), Operand::Input(0)),
                term(Some(1), Operand::Input(1)),
                term(None, Operand::State(0)),
            ],
            7,
            Rounding::Nearest,
            Overflow::Saturate,
            0,
        );
        let z = sum(
            &d,
            Target::Output(1),
            vec![
                term(None, Operand::Input(0)),
                term(Some(2), Operand::State(0)),
            ],
            7,
            Rounding::Floor,
            Overflow::Saturate,
            2,
        );
        let x = sum(
            &d,
            Target::State(0),
            vec![
                term(None, Operand::Input(0)),
                term(Some(2), Operand::State(0)),
            ],
            7,
            Rounding::Floor,
            Overflow::Wrap,
            0,
        );
        d.sums = vec![y, z, x];
        v.push(d);
    }

    // Left-shift quantization (s < 0), fraction bits beyond the word (s12.20, s4.9),
    // wrap that really wraps, nearest and floor on negative values.
    {
        let mut d = base(
            "corner_shift",
            vec![port("a", "s12.20")],
            vec![
                port("fine", "s16.24"),
                port("wrapped", "s5.8"),
                port("flo", "s6.10"),
            ],
            vec![reg("x", "s10.12")],
        );
        d.coefficients = vec![coef("k", -7, "s4.9"), coef("h", 5, "s4.2")];
        let fine = sum(
            &d,
            Target::Output(0),
            vec![term(None, Operand::Input(0))],
            20,
            Rounding::Nearest,
            Overflow::Saturate,
            0,
        );
        let wrapped = sum(
            &d,
            Target::Output(1),
            vec![
                term(Some(0), Operand::Input(0)),
                term(Some(1), Operand::State(0)),
            ],
            29,
            Rounding::Nearest,
            Overflow::Wrap,
            0,
        );
        let flo = sum(
            &d,
            Target::Output(2),
            vec![
                term(Some(0), Operand::Input(0)),
                term(None, Operand::State(0)),
            ],
            29,
            Rounding::Floor,
            Overflow::Saturate,
            3,
        );
        let x = sum(
            &d,
            Target::State(0),
            vec![
                term(None, Operand::Input(0)),
                term(Some(0), Operand::State(0)),
            ],
            21,
            Rounding::Nearest,
            Overflow::Wrap,
            0,
        );
        d.sums = vec![fine, wrapped, flo, x];
        v.push(d);
    }

    // A signal chain (cascade): w1 from the input and a state, w2 from w1, the output from
    // w2; a zero coefficient; a saturating narrow signal; an empty sum.
    {
        let mut d = base(
            "corner_chain",
            vec![port("u", "s10.9")],
            vec![port("y", "s8.6"), port("nil", "s3.0")],
            vec![reg("x1", "s12.10"), reg("x2", "s9.8")],
        );
        d.signals = vec![reg("w1", "s7.5"), reg("w2", "s11.9")];
        d.coefficients = vec![
            coef("a", 3001, "s13.12"),
            coef("b", -1500, "s12.11"),
            coef("zero", 0, "s5.4"),
            coef("c", 9, "s5.3"),
        ];
        let w1 = sum(
            &d,
            Target::Signal(0),
            vec![
                term(Some(0), Operand::Input(0)),
                term(Some(1), Operand::State(0)),
                term(Some(2), Operand::State(1)),
            ],
            22,
            Rounding::Nearest,
            Overflow::Saturate,
            0,
        );
        let w2 = sum(
            &d,
            Target::Signal(1),
            vec![
                term(Some(3), Operand::Signal(0)),
                term(None, Operand::State(1)),
            ],
            8,
            Rounding::Floor,
            Overflow::Saturate,
            0,
        );
        let y = sum(
            &d,
            Target::Output(0),
            vec![term(Some(1), Operand::Signal(1))],
            20,
            Rounding::Nearest,
            Overflow::Saturate,
            0,
        );
        let nil = sum(
            &d,
            Target::Output(1),
            vec![],
            0,
            Rounding::Floor,
            Overflow::Wrap,
            0,
        );
        let x1 = sum(
            &d,
            Target::State(0),
            vec![
                term(None, Operand::Signal(1)),
                term(Some(0), Operand::State(0)),
            ],
            22,
            Rounding::Nearest,
            Overflow::Wrap,
            0,
        );
        let x2 = sum(
            &d,
            Target::State(1),
            vec![term(None, Operand::Signal(0))],
            5,
            Rounding::Floor,
            Overflow::Wrap,
            0,
        );
        d.sums = vec![w1, w2, y, nil, x1, x2];
        v.push(d);
    }

    // Wide: 64-bit ports and coefficients, accumulators beyond 64 and up to 128 bits.
    {
        let mut d = base(
            "corner_wide",
            vec![port("a", "s64.40"), port("b", "u48.10")],
            vec![port("y", "s64.30"), port("z", "u40.0")],
            vec![reg("x", "s60.50")],
        );
        d.coefficients = vec![
            coef("big", -(1 << 39) + 12345, "s40.40"),
            coef("small", 3, "s3.70"),
            coef("ub", (1 << 41) - 3, "u41.60"),
        ];
        let y = sum(
            &d,
            Target::Output(0),
            vec![
                term(Some(0), Operand::Input(0)),
                term(Some(1), Operand::Input(1)),
                term(None, Operand::State(0)),
            ],
            80,
            Rounding::Nearest,
            Overflow::Saturate,
            0,
        );
        let z = sum(
            &d,
            Target::Output(1),
            vec![
                term(Some(2), Operand::Input(1)),
                term(None, Operand::Input(0)),
            ],
            70,
            Rounding::Floor,
            Overflow::Saturate,
            1,
        );
        let x = sum(
            &d,
            Target::State(0),
            vec![
                term(Some(0), Operand::State(0)),
                term(Some(2), Operand::Input(1)),
            ],
            90,
            Rounding::Nearest,
            Overflow::Wrap,
            0,
        );
        d.sums = vec![y, z, x];
        v.push(d);
    }
    v
}

#[test]
fn corner_cases_match_the_model() {
    let tmp = tempfile::tempdir().unwrap();
    let designs = corner_designs();
    for d in &designs {
        for s in &d.sums {
            eprintln!("{}: acc {} bits", d.name, s.acc_width);
        }
    }
    assert!(
        designs[3].sums.iter().any(|s| s.acc_width > 64),
        "the wide design must have an accumulator beyond 64 bits"
    );
    let queue = Mutex::new(designs.clone());
    std::thread::scope(|s| {
        for _ in 0..2 {
            s.spawn(|| loop {
                let Some(d) = queue.lock().unwrap().pop() else {
                    break;
                };
                let dir = folder(tmp.path(), &d);
                eprintln!("{}", check_folder(&d.name, &dir, &d));
            });
        }
    });
}

/// Sabotage: flipping the rounding in the emitted code must make the co-simulation fail
/// (the test bench and the comparison can see a one-LSB difference).
#[test]
fn flipped_rounding_is_caught() {
    let tmp = tempfile::tempdir().unwrap();
    let d = corner_designs().remove(1);
    let dir = folder(tmp.path(), &d);
    let path = dir.join("hdl").join(format!("{}.v", d.name));
    let text = std::fs::read_to_string(&path).unwrap();
    // Nearest becomes floor: drop the rounding constant of every sum.
    let sabotaged = text.replace(" + HALF_", " + 0 * HALF_");
    assert_ne!(text, sabotaged, "no rounding constant found to sabotage");
    std::fs::write(&path, sabotaged).unwrap();
    let results = qforge_gen::tools::cosim::verilog::run_icarus(&dir, &d, &stimuli(&dir)).unwrap();
    let mismatches = results
        .iter()
        .filter(|r| matches!(r.verdict, Verdict::Mismatch { .. }))
        .count();
    assert!(
        mismatches > 0,
        "sabotaged rounding went unnoticed: {results:#?}"
    );
}
