//! C backend co-simulation: every shared example designs, its emitted C compiles with gcc
//! (and clang where installed) plain and with ASan+UBSan, and matches the bit-true model on
//! every vector; the Cortex-M4 cross build compiles (sizes printed, no soft-float calls);
//! hand-built corner-case designs (unsigned ports, negative frac, frac > word, left-shift
//! quantization, saturation and wrap that fire, floor and nearest on negative values, a
//! signal cascade, a ~90-bit accumulator, 64-bit ports) match too; sabotaged C fails.

use qforge_gen::check::measure::{self, Stimulus};
use qforge_gen::emit::{self, Header};
use qforge_gen::tools::cosim::{self, c as cc, BackendResult, Verdict};
use qforge_model::{
    Coefficient, Design, Format, Operand, Overflow, Port, Register, Rounding, Simulator, Sum,
    Target, Term,
};
use std::path::Path;
use std::time::Instant;

fn stimuli_of(dir: &Path) -> Vec<String> {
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

fn assert_all_pass(what: &str, results: &[BackendResult], n_stimuli: usize) -> usize {
    let mut samples = 0;
    for r in results {
        match &r.verdict {
            Verdict::Pass { samples: n } => samples += n,
            v => panic!("{what}: {} {}: {v:?}", r.backend, r.stimulus),
        }
    }
    let backends = cc::compilers().len() * 2;
    assert_eq!(
        results.len(),
        n_stimuli * backends,
        "{what}: one result per stimulus and backend"
    );
    samples
}

/// Soft-float or libgcc/libc routines that must not appear in the Cortex-M4 object.
fn check_arm(what: &str, dir: &Path, design: &Design) {
    match cc::cross_size_arm(dir, design).unwrap() {
        Some(s) => {
            eprintln!(
                "{what}: Cortex-M4 text {} data {} bss {}",
                s.text, s.data, s.bss
            );
            assert_eq!(s.data, 0, "{what}: no initialized data");
            assert_eq!(s.bss, 0, "{what}: no static state");
        }
        None => eprintln!("{what}: arm-none-eabi-gcc not installed, no Cortex-M4 build"),
    }
    if let Some(syms) = cc::arm_undefined_symbols(dir, design).unwrap() {
        assert!(
            syms.is_empty(),
            "{what}: the Cortex-M4 object calls {syms:?} (expected no library routine)"
        );
    }
}

fn example(name: &str) {
    let t0 = Instant::now();
    let spec_path =
        Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/../examples")).join(format!("{name}.toml"));
    let (spec, reference) = qforge_gen::load_reference(&spec_path).unwrap();
    let outcome = qforge_gen::flow::design(&spec, &reference, &mut |_, _, _| {}).unwrap();
    let report = qforge_gen::report::design_folder::build(&spec, &outcome);
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join(name);
    qforge_gen::report::design_folder::write_dir(
        &dir,
        &spec,
        &outcome,
        &report,
        "qforge design (test)",
    )
    .unwrap();
    let t1 = Instant::now();
    let design = &outcome.solution.design;
    let stims = stimuli_of(&dir);
    let results = cc::run(&dir, design, &stims).unwrap();
    let samples = assert_all_pass(name, &results, stims.len());
    eprintln!(
        "{name}: {} stimuli x {} builds pass ({samples} samples compared); design {:.1}s, C cosim {:.1}s; {:?}",
        stims.len(),
        cc::compilers().len() * 2,
        (t1 - t0).as_secs_f64(),
        t1.elapsed().as_secs_f64(),
        cc::notes()
    );
    check_arm(name, &dir, design);
}

macro_rules! examples {
    ($($name:ident)*) => {$(
        #[test]
        #[ignore = "the example tier is tests/verify_examples.rs (qforge verify runs every backend); run with --ignored"]
        fn $name() {
            example(stringify!($name));
        }
    )*};
}

examples!(
    compensator_g4 complementary_1k h2_fusion_dyn h2_fusion_k1k2 kalman_act3
    kalman_act3_kalmd kalman_fusion_gmr_sg sensor_gmr8 sensor_sg8 stm32_kalman6
);

// ---------------------------------------------------------------------------------------
// Hand-built corner cases

/// A small design builder: terms are `(coefficient index or None, operand)`; each sum's
/// accumulator gets its exact required width plus `extra` bits.
struct Builder {
    d: Design,
}

impl Builder {
    fn new(name: &str, inputs: &[(&str, Format)], outputs: &[(&str, Format)]) -> Builder {
        let port = |(n, f): &(&str, Format)| Port {
            name: n.to_string(),
            format: *f,
        };
        Builder {
            d: Design {
                format_version: qforge_model::FORMAT_VERSION,
                name: name.into(),
                generator: "backend_c test".into(),
                sample_rate_hz: 1.0,
                realization: "hand_built".into(),
                inputs: inputs.iter().map(port).collect(),
                outputs: outputs.iter().map(port).collect(),
                states: vec![],
                signals: vec![],
                coefficients: vec![],
                sums: vec![],
                latency: 1,
                clocks_per_sample: 1,
                schedule: None,
            },
        }
    }

    fn state(&mut self, name: &str, f: Format) -> usize {
        self.d.states.push(Register {
            name: name.into(),
            format: f,
            note: "hand-built".into(),
        });
        self.d.states.len() - 1
    }

    fn signal(&mut self, name: &str, f: Format) -> usize {
        self.d.signals.push(Register {
            name: name.into(),
            format: f,
            note: "hand-built".into(),
        });
        self.d.signals.len() - 1
    }

    fn coef(&mut self, raw: i64, f: Format) -> Option<usize> {
        let name = format!("c{}", self.d.coefficients.len());
        self.d.coefficients.push(Coefficient {
            name,
            raw,
            format: f,
            value: f.to_real(raw),
        });
        Some(self.d.coefficients.len() - 1)
    }

    #[allow(clippy::too_many_arguments)]
    fn sum(
        &mut self,
        target: Target,
        terms: &[(Option<usize>, Operand)],
        acc_frac: Option<i32>,
        rounding: Rounding,
        overflow: Overflow,
        extra: u32,
    ) {
        let terms: Vec<Term> = terms
            .iter()
            .map(|&(coef, operand)| Term { coef, operand })
            .collect();
        let finest = terms
            .iter()
            .map(|t| self.d.term_frac(t).unwrap())
            .max()
            .unwrap_or(0);
        let mut s = Sum {
            target,
            terms,
            acc_width: 128,
            acc_frac: acc_frac.unwrap_or(finest),
            rounding,
            overflow,
            note: "hand-built".into(),
        };
        s.acc_width = self.d.required_acc_width(&s).unwrap() + extra;
        self.d.sums.push(s);
    }

    fn build(self) -> Design {
        self.d.validate().unwrap();
        self.d
    }
}

/// Uniform noise plus the corners (every input at min/max, alternating and held).
fn corner_stimuli(d: &Design) -> Vec<Stimulus> {
    let formats: Vec<Format> = d.inputs.iter().map(|p| p.format).collect();
    let m = formats.len();
    let mut ext = Vec::new();
    for k in 0..64 {
        for (j, f) in formats.iter().enumerate() {
            let hi = (k / 8 + j) % 2 == 0;
            ext.push(if hi { f.max_raw() } else { f.min_raw() } as i64);
        }
    }
    let mut alt = Vec::new();
    for k in 0..64 {
        for f in &formats {
            alt.push(if k % 2 == 0 { f.max_raw() } else { f.min_raw() } as i64);
        }
    }
    vec![
        Stimulus::new("noise", m, measure::uniform_noise(&formats, 2000, 7)),
        Stimulus::new("noise2", m, measure::uniform_noise(&formats, 2000, 99)),
        Stimulus::new("extremes", m, ext),
        Stimulus::new("alternating", m, alt),
        Stimulus::new("step", m, measure::step(&formats, 4, 100)),
    ]
}

/// Emits, writes vectors, co-simulates; returns the per-sum overflow counts of the model on
/// the stimuli (to prove saturation or wrap really fired).
fn check_design(d: &Design) -> Vec<u64> {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path();
    let stims = corner_stimuli(d);
    measure::write_vectors(&dir.join("vectors"), d, &stims, usize::MAX).unwrap();
    let header = Header::new(d, "backend_c test");
    emit::write(dir, &emit::c::emit(d, &header).unwrap()).unwrap();
    let names: Vec<String> = stims.iter().map(|s| s.name.clone()).collect();
    let results = cc::run(dir, d, &names).unwrap();
    assert_all_pass(&d.name, &results, names.len());
    check_arm(&d.name, dir, d);
    let mut sim = Simulator::new(d).unwrap();
    let mut overflows = vec![0u64; d.sums.len()];
    for s in &stims {
        sim.reset();
        sim.run(&s.codes).unwrap();
        for (o, n) in overflows.iter_mut().zip(&sim.stats().overflow_events) {
            *o += n;
        }
    }
    overflows
}

use Operand::{Input as I, Signal as G, State as S};
use Overflow::{Saturate as Sat, Wrap};
use Rounding::{Floor, Nearest};

#[test]
fn corner_unsigned_negative_frac_frac_beyond_word() {
    let mut b = Builder::new(
        "corner_unsigned",
        &[("a", Format::u(8, 0)), ("b", Format::u(12, -3))],
        &[
            ("y", Format::s(10, -2)),
            ("z", Format::u(6, 1)),
            ("q", Format::u(8, 0)),
        ],
    );
    let x = b.state("x", Format::u(10, 2));
    let c0 = b.coef(45, Format::s(7, 20)); // frac > word: 45 * 2^-20
    let c1 = b.coef(-3, Format::s(3, -2)); // negative frac: -12
    let c2 = b.coef(3, Format::u(2, 2)); // 0.75 unsigned
    b.sum(
        Target::Output(0),
        &[(c0, I(0)), (c1, I(1)), (None, S(x))],
        None,
        Floor,
        Sat,
        0,
    );
    b.sum(
        Target::Output(1),
        &[(c2, I(0)), (c0, I(1))],
        None,
        Nearest,
        Sat,
        0,
    );
    b.sum(
        Target::Output(2),
        &[(None, I(0)), (None, I(0))],
        None,
        Floor,
        Wrap,
        0,
    );
    b.sum(
        Target::State(x),
        &[(c2, S(x)), (c2, I(0))],
        None,
        Nearest,
        Sat,
        1,
    );
    let ov = check_design(&b.build());
    assert!(
        ov[1] > 0 && ov[2] > 0,
        "saturation and wrap must fire: {ov:?}"
    );
}

#[test]
fn corner_left_shift_quantization() {
    // s = acc_frac - target frac <= 0: a left shift, exact, then saturate or wrap;
    // including a shift of 70 bits (beyond every 64-bit word).
    let mut b = Builder::new(
        "corner_lshift",
        &[("u", Format::s(8, 0)), ("v", Format::u(5, -1))],
        &[
            ("y_sat", Format::s(12, 6)),
            ("y_wrap", Format::s(12, 6)),
            ("y_eq", Format::s(6, 0)),
            ("y_far_sat", Format::s(16, 70)),
            ("y_far_wrap", Format::s(16, 70)),
            ("y_u", Format::u(7, 2)),
        ],
    );
    let c = b.coef(3, Format::s(3, 0));
    b.sum(
        Target::Output(0),
        &[(c, I(0)), (None, I(1))],
        None,
        Floor,
        Sat,
        0,
    );
    b.sum(
        Target::Output(1),
        &[(c, I(0)), (None, I(1))],
        None,
        Floor,
        Wrap,
        0,
    );
    b.sum(Target::Output(2), &[(c, I(0))], None, Nearest, Sat, 0);
    b.sum(Target::Output(3), &[(c, I(0))], None, Floor, Sat, 0);
    b.sum(Target::Output(4), &[(c, I(0))], None, Floor, Wrap, 0);
    b.sum(
        Target::Output(5),
        &[(c, I(0)), (None, I(1))],
        None,
        Nearest,
        Sat,
        0,
    );
    let ov = check_design(&b.build());
    assert!(
        ov.iter().all(|&n| n > 0),
        "every sum overflows somewhere: {ov:?}"
    );
}

#[test]
fn corner_rounding_negative_values_and_cascade() {
    // y = 0.75 u (u signed): floor and nearest on negative halves; a cascade of signals;
    // an integrator that wraps (modular) and one that saturates.
    let mut b = Builder::new(
        "corner_round",
        &[("u", Format::s(8, 0))],
        &[
            ("y_floor", Format::s(8, 0)),
            ("y_near", Format::s(8, 0)),
            ("y_cas", Format::s(10, 1)),
            ("y_int", Format::s(8, 0)),
            ("y_sat", Format::s(8, 0)),
        ],
    );
    let c = b.coef(3, Format::s(3, 2));
    let h = b.coef(-1, Format::s(2, 1)); // -0.5
    let w1 = b.signal("w1", Format::s(9, 1));
    let w2 = b.signal("w2", Format::s(9, 0));
    let unused = b.signal("w_unused", Format::s(4, 0));
    let xi = b.state("xi", Format::s(8, 0));
    let xs = b.state("xs", Format::s(8, 0));
    b.sum(Target::Output(0), &[(c, I(0))], None, Floor, Sat, 0);
    b.sum(Target::Output(1), &[(c, I(0))], None, Nearest, Sat, 0);
    b.sum(
        Target::Signal(w1),
        &[(c, I(0)), (h, S(xi))],
        None,
        Nearest,
        Sat,
        0,
    );
    b.sum(
        Target::Signal(w2),
        &[(h, G(w1)), (None, G(w1))],
        None,
        Floor,
        Sat,
        0,
    );
    b.sum(Target::Signal(unused), &[(None, I(0))], None, Floor, Sat, 0);
    b.sum(
        Target::Output(2),
        &[(None, G(w1)), (h, G(w2)), (None, S(xs))],
        None,
        Nearest,
        Sat,
        0,
    );
    b.sum(Target::Output(3), &[(None, S(xi))], None, Floor, Wrap, 0);
    b.sum(Target::Output(4), &[(None, S(xs))], None, Floor, Sat, 0);
    b.sum(
        Target::State(xi),
        &[(None, S(xi)), (None, I(0))],
        None,
        Floor,
        Wrap,
        0,
    );
    b.sum(
        Target::State(xs),
        &[(None, S(xs)), (None, G(w2))],
        None,
        Floor,
        Sat,
        0,
    );
    let ov = check_design(&b.build());
    assert!(ov[4] > 0, "the signal w_unused saturates: {ov:?}");
    assert!(
        ov[8] > 0 && ov[9] > 0,
        "integrators wrap and saturate: {ov:?}"
    );
}

#[test]
fn corner_wide_accumulator_90_bits() {
    // Terms aligned by large left shifts: an accumulator of ~90 bits, in two words; 64-bit
    // ports and state (int64_t port type), full-range signed 64 x 64 products.
    let mut b = Builder::new(
        "corner_wide",
        &[("u", Format::s(32, 0)), ("v", Format::s(64, 10))],
        &[
            ("y_floor", Format::s(32, -20)),
            ("y_near", Format::s(32, -40)),
            ("y_wrap", Format::s(20, -30)),
            ("y_lsh", Format::s(64, 70)),
            ("y_lsh_wrap", Format::s(64, 70)),
            ("y_far", Format::s(16, -100)),
            ("y_x", Format::s(64, 0)),
            ("y_u", Format::u(20, -60)),
        ],
    );
    let x = b.state("x", Format::s(64, 0));
    let c0 = b.coef(-(1 << 23) + 5, Format::s(24, 0));
    let c1 = b.coef((1 << 39) - 77, Format::s(40, 30));
    let c2 = b.coef(i64::MIN, Format::s(64, 64)); // -1.0
    let c3 = b.coef(0x5555_5555_5555_5555, Format::s(64, 63));
    let wide = [(c0, I(0)), (c1, I(0)), (None, I(1))];
    for (o, r, ov) in [
        (0, Floor, Sat),
        (1, Nearest, Sat),
        (2, Nearest, Wrap),
        (3, Floor, Sat),
        (4, Floor, Wrap),
        (5, Floor, Sat),
        (7, Floor, Sat),
    ] {
        b.sum(Target::Output(o), &wide, None, r, ov, 0);
    }
    b.sum(Target::Output(6), &[(c2, S(x))], None, Floor, Sat, 0);
    b.sum(
        Target::State(x),
        &[(c3, S(x)), (None, I(1))],
        None,
        Floor,
        Wrap,
        0,
    );
    let d = b.build();
    let widths: Vec<u32> = d.sums.iter().map(|s| s.acc_width).collect();
    assert!(
        widths.iter().any(|&w| (85..=100).contains(&w)),
        "a ~90-bit accumulator: {widths:?}"
    );
    let ov = check_design(&d);
    assert!(
        ov[0] > 0 && ov[2] > 0 && ov[3] > 0,
        "overflows fire: {ov:?}"
    );
}

/// A design whose every sum runs in 64 bits (33..64), with nearest on negative values.
#[test]
fn corner_64_bit_class() {
    let mut b = Builder::new(
        "corner_mid",
        &[("u", Format::s(24, 23))],
        &[("y", Format::s(16, 15)), ("z", Format::s(16, 15))],
    );
    let x = b.state("x", Format::s(30, 28));
    let a = b.coef(-2_000_000_001, Format::s(32, 31));
    let k = b.coef(1_234_567, Format::s(22, 21));
    b.sum(
        Target::Output(0),
        &[(a, S(x)), (k, I(0))],
        None,
        Nearest,
        Sat,
        0,
    );
    b.sum(Target::Output(1), &[(a, I(0))], None, Floor, Wrap, 0);
    b.sum(
        Target::State(x),
        &[(a, S(x)), (k, I(0))],
        None,
        Nearest,
        Sat,
        0,
    );
    let ov = check_design(&b.build());
    eprintln!("corner_mid overflow events {ov:?}");
}

// ---------------------------------------------------------------------------------------
// Sabotage: the tests can fail

fn sabotaged(d: &Design, edit: impl Fn(&str) -> String) -> Vec<BackendResult> {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path();
    let stims = corner_stimuli(d);
    measure::write_vectors(&dir.join("vectors"), d, &stims, usize::MAX).unwrap();
    let header = Header::new(d, "backend_c sabotage");
    let mut files = emit::c::emit(d, &header).unwrap();
    let src = files
        .iter_mut()
        .find(|f| {
            f.path.extension().is_some_and(|e| e == "c")
                && !f.path.to_string_lossy().contains("harness")
        })
        .unwrap();
    let before = src.contents.clone();
    src.contents = edit(&src.contents);
    assert_ne!(before, src.contents, "the sabotage changed the code");
    emit::write(dir, &files).unwrap();
    let names: Vec<String> = stims.iter().map(|s| s.name.clone()).collect();
    cc::run(dir, d, &names).unwrap()
}

fn rounding_design() -> Design {
    let mut b = Builder::new(
        "sabotage",
        &[("u", Format::s(8, 0))],
        &[("y", Format::s(8, 0))],
    );
    let c = b.coef(3, Format::s(3, 2));
    b.sum(Target::Output(0), &[(c, I(0))], None, Nearest, Sat, 0);
    b.build()
}

#[test]
fn sabotage_rounding_constant_is_caught() {
    // Drop the round-half-up constant: nearest becomes floor.
    let r = sabotaged(&rounding_design(), |c| {
        c.replace(
            "= UINT32_C(2); /* + 2^1: round half up */",
            "= UINT32_C(0);",
        )
    });
    // Noise hits every residue; every build must catch it there.
    let noise: Vec<_> = r.iter().filter(|r| r.stimulus == "noise/held").collect();
    assert_eq!(noise.len(), cc::compilers().len() * 2);
    assert!(
        noise
            .iter()
            .all(|r| matches!(r.verdict, Verdict::Mismatch { .. })),
        "{r:?}"
    );
}

#[test]
fn sabotage_truncating_shift_is_caught() {
    // Round toward zero instead of floor on negative values.
    let r = sabotaged(&rounding_design(), |c| {
        c.replace(
            "return -(int64_t)((uint64_t)~(uint64_t)x >> s) - 1;",
            "return -(int64_t)((0u - (uint64_t)x) >> s);",
        )
    });
    assert!(
        r.iter()
            .any(|r| matches!(r.verdict, Verdict::Mismatch { .. })),
        "{r:?}"
    );
}

#[test]
fn notes_and_compilers() {
    let cs = cc::compilers();
    assert!(cs.contains(&"gcc"), "gcc is required: {cs:?}");
    for n in cc::notes() {
        eprintln!("note: {n}");
    }
    let _ = cosim::EnMode::ALL;
}
