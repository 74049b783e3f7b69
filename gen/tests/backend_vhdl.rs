//! VHDL backend co-simulation with GHDL: the emitted entity matches the bit-true model on
//! every vector, with `en` held high and with gaps, for every shared example and for
//! hand-built corner-case designs.

use qforge_gen::arch::fold::fold;
use qforge_gen::check::measure::{uniform_noise, write_vectors, Stimulus};
use qforge_gen::emit::{self, Header};
use qforge_gen::tools::cosim::{self, EnMode, Verdict};
use qforge_model::schedule::WRITE_DELAY;
use qforge_model::{
    run_folded, Coefficient, Design, Format, Operand, Overflow, Port, Register, Rounding,
    Simulator, Sum, Target, Term,
};
use std::path::Path;
use std::time::Instant;

/// Stimulus names of a design folder (`vectors/<name>.in.csv`), sorted.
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

fn assert_all_pass(what: &str, results: &[cosim::BackendResult], expected: usize) {
    assert_eq!(results.len(), expected, "{what}: result count");
    for r in results {
        assert_eq!(r.backend, "ghdl");
        assert!(
            matches!(r.verdict, Verdict::Pass { samples } if samples > 0),
            "{what} {}: {:?}",
            r.stimulus,
            r.verdict
        );
    }
}

fn example(name: &str) {
    let path = Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/../examples")).join(name);
    let (spec, reference) = qforge_gen::load_reference(&path).unwrap();
    let outcome = qforge_gen::flow::design(&spec, &reference, &mut |_, _, _| {}).unwrap();
    let report = qforge_gen::report::design_folder::build(&spec, &outcome);
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("design");
    qforge_gen::report::design_folder::write_dir(
        &dir,
        &spec,
        &outcome,
        &report,
        "qforge design (test)",
    )
    .unwrap();
    let design = &outcome.solution.design;
    assert!(dir.join(format!("hdl/{}.vhd", design.name)).is_file());
    let stims = stimuli(&dir);
    let samples: usize = stims
        .iter()
        .map(|s| {
            std::fs::read_to_string(dir.join(format!("vectors/{s}.in.csv")))
                .unwrap()
                .lines()
                .count()
                - 1
        })
        .sum();
    // Every vector with en held high; with gaps only the noise and the output worst cases
    // (GHDL is slow: all vectors in both modes take over 6 minutes on 2 cores).
    let mut jobs: Vec<(String, EnMode)> = stims.iter().map(|s| (s.clone(), EnMode::Held)).collect();
    jobs.extend(
        stims
            .iter()
            .filter(|s| *s == "noise" || s.starts_with("worst_out"))
            .map(|s| (s.clone(), EnMode::Gaps)),
    );
    let gaps = jobs.len() - stims.len();
    assert!(
        gaps >= 2,
        "{name}: noise and an output worst case in gaps mode"
    );
    let t = Instant::now();
    let results = cosim::vhdl::run_jobs(&dir, design, &jobs).unwrap();
    println!(
        "{name}: ghdl {} stimuli held + {gaps} gaps ({samples} samples held, {} states) in {:.1} s",
        stims.len(),
        design.states.len(),
        t.elapsed().as_secs_f64()
    );
    assert_all_pass(name, &results, jobs.len());
}

macro_rules! examples {
    ($($test:ident => $file:literal,)*) => {
        $(
            #[test]
        #[ignore = "the example tier is tests/verify_examples.rs (qforge verify runs every backend); run with --ignored"]
            fn $test() {
                example($file);
            }
        )*
    };
}

examples! {
    example_compensator_g4 => "compensator_g4.toml",
    example_complementary_1k => "complementary_1k.toml",
    example_h2_fusion_dyn => "h2_fusion_dyn.toml",
    example_h2_fusion_k1k2 => "h2_fusion_k1k2.toml",
    example_kalman_act3 => "kalman_act3.toml",
    example_kalman_act3_kalmd => "kalman_act3_kalmd.toml",
    example_kalman_fusion_gmr_sg => "kalman_fusion_gmr_sg.toml",
    example_sensor_gmr8 => "sensor_gmr8.toml",
    example_sensor_sg8 => "sensor_sg8.toml",
    example_stm32_kalman6 => "stm32_kalman6.toml",
}

// ---------------------------------------------------------------------------------------
// Hand-built corner cases

/// A term builder: `(coefficient index or None, operand)`.
fn term(coef: Option<usize>, operand: Operand) -> Term {
    Term { coef, operand }
}

fn coef(name: &str, raw: i64, format: Format) -> Coefficient {
    Coefficient {
        name: name.into(),
        raw,
        format,
        value: format.to_real(raw),
    }
}

/// A sum whose accumulator is exactly as wide as the model requires (filled in by
/// [`finish`]), with LSB `acc_frac`.
fn sum(target: Target, terms: Vec<Term>, acc_frac: i32, r: Rounding, o: Overflow) -> Sum {
    Sum {
        target,
        terms,
        acc_width: 0,
        acc_frac,
        rounding: r,
        overflow: o,
        note: "hand-built".into(),
    }
}

#[allow(clippy::too_many_arguments)]
fn design(
    name: &str,
    inputs: &[(&str, Format)],
    outputs: &[(&str, Format)],
    states: &[(&str, Format)],
    signals: &[(&str, Format)],
    coefficients: Vec<Coefficient>,
    sums: Vec<Sum>,
) -> Design {
    let port = |&(n, f): &(&str, Format)| Port {
        name: n.into(),
        format: f,
    };
    let reg = |&(n, f): &(&str, Format)| Register {
        name: n.into(),
        format: f,
        note: "hand-built".into(),
    };
    let mut d = Design {
        format_version: qforge_model::FORMAT_VERSION,
        name: name.into(),
        generator: "qforge test".into(),
        sample_rate_hz: 1.0,
        realization: "hand".into(),
        inputs: inputs.iter().map(port).collect(),
        outputs: outputs.iter().map(port).collect(),
        states: states.iter().map(reg).collect(),
        signals: signals.iter().map(reg).collect(),
        coefficients,
        sums,
        latency: 1,
        clocks_per_sample: 1,
        schedule: None,
    };
    for i in 0..d.sums.len() {
        let w = d.required_acc_width(&d.sums[i]).unwrap();
        d.sums[i].acc_width = w;
    }
    d.validate().unwrap();
    d
}

/// Full-range noise and the format extremes of a design's inputs.
fn test_stimuli(d: &Design) -> Vec<Stimulus> {
    let formats: Vec<Format> = d.inputs.iter().map(|p| p.format).collect();
    let n_in = formats.len();
    // Extremes: every input at its min or max, in a fixed pattern.
    let mut ext = Vec::new();
    for k in 0..64usize {
        for (i, f) in formats.iter().enumerate() {
            let hi = (k >> (i % 3)) % 3 != 0;
            ext.push(if hi { f.max_raw() } else { f.min_raw() } as i64);
        }
    }
    vec![
        Stimulus::new("noise", n_in, uniform_noise(&formats, 300, 11)),
        Stimulus::new("extremes", n_in, ext),
    ]
}

/// Emits, writes vectors (full-range noise and the format extremes), checks that the sums
/// listed in `must_overflow` really overflow on them, and co-simulates both modes.
fn check(d: &Design, must_overflow: &[usize]) {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path();
    let files = emit::vhdl::emit(d, &Header::new(d, "test")).unwrap();
    emit::write(dir, &files).unwrap();
    let stims = test_stimuli(d);
    write_vectors(&dir.join("vectors"), d, &stims, usize::MAX).unwrap();
    let mut sim = Simulator::new(d).unwrap();
    let mut events = vec![0u64; d.sums.len()];
    for s in &stims {
        sim.reset();
        sim.run(&s.codes).unwrap();
        for (e, n) in events.iter_mut().zip(&sim.stats().overflow_events) {
            *e += n;
        }
    }
    for &si in must_overflow {
        assert!(events[si] > 0, "{}: sum {si} never overflows", d.name);
    }
    let names: Vec<String> = stims.iter().map(|s| s.name.clone()).collect();
    let results = cosim::vhdl::run(dir, d, &names).unwrap();
    assert_all_pass(&d.name, &results, 4);
}

/// Unsigned ports, state and coefficient; saturate and wrap that overflow.
fn unsigned_ports_saturate_and_wrap_design() -> Design {
    design(
        "t_unsigned",
        &[("a", Format::u(8, 0)), ("b", Format::s(6, 1))],
        &[("sat", Format::u(7, 0)), ("wrp", Format::u(5, 1))],
        &[("x0", Format::u(9, 2))],
        &[],
        vec![
            coef("k0", 3, Format::u(2, 1)),   // 1.5, unsigned
            coef("k1", -5, Format::s(4, 2)),  // -1.25
            coef("k2", 200, Format::u(8, 8)), // 0.78
        ],
        vec![
            // sat = saturate(1.5 a - 1.25 b + x0), nearest
            sum(
                Target::Output(0),
                vec![
                    term(Some(0), Operand::Input(0)),
                    term(Some(1), Operand::Input(1)),
                    term(None, Operand::State(0)),
                ],
                3,
                Rounding::Nearest,
                Overflow::Saturate,
            ),
            // wrp = wrap(a + 0.78 x0), floor
            sum(
                Target::Output(1),
                vec![
                    term(None, Operand::Input(0)),
                    term(Some(2), Operand::State(0)),
                ],
                10,
                Rounding::Floor,
                Overflow::Wrap,
            ),
            // x0 = saturate(0.78 x0 + 1.5 a)
            sum(
                Target::State(0),
                vec![
                    term(Some(2), Operand::State(0)),
                    term(Some(0), Operand::Input(0)),
                ],
                10,
                Rounding::Nearest,
                Overflow::Saturate,
            ),
        ],
    )
}

#[test]
fn unsigned_ports_saturate_and_wrap() {
    let d = unsigned_ports_saturate_and_wrap_design();
    check(&d, &[0, 1, 2]);
}

/// Negative frac, frac > word, s <= 0 (left-shift) quantization with wrap and saturate,
/// and a left shift far beyond the target word.
fn negative_frac_and_left_shift_quantization_design() -> Design {
    design(
        "t_shift",
        &[("u", Format::s(8, -3)), ("v", Format::s(5, 9))],
        &[
            ("y0", Format::s(12, -1)),
            ("y1", Format::s(6, 2)),
            ("y2", Format::s(10, 12)),
            ("y3", Format::s(4, 40)),
        ],
        &[("x0", Format::s(7, 10))],
        &[],
        vec![
            coef("k0", 37, Format::s(7, 10)), // frac > word
            coef("k1", -3, Format::s(3, -2)), // negative frac: -12
        ],
        vec![
            // y0: u (frac -3) * k1 (frac -2) -> frac -5, to frac -1: s = -4 (left), wrap
            sum(
                Target::Output(0),
                vec![term(Some(1), Operand::Input(0))],
                -5,
                Rounding::Floor,
                Overflow::Wrap,
            ),
            // y1: u + x0 at acc frac 10, to frac 2: right shift 8, saturate (overflows)
            sum(
                Target::Output(1),
                vec![term(None, Operand::Input(0)), term(None, Operand::State(0))],
                10,
                Rounding::Nearest,
                Overflow::Saturate,
            ),
            // y2: v * k0 (frac 19) to frac 12, floor, saturate
            sum(
                Target::Output(2),
                vec![term(Some(0), Operand::Input(1))],
                19,
                Rounding::Floor,
                Overflow::Saturate,
            ),
            // y3: v (frac 9) to frac 40: left shift 31 >> word: saturate
            sum(
                Target::Output(3),
                vec![term(None, Operand::Input(1))],
                9,
                Rounding::Floor,
                Overflow::Saturate,
            ),
            // x0 = wrap(k0 * x0 + v) at frac 20, nearest
            sum(
                Target::State(0),
                vec![
                    term(Some(0), Operand::State(0)),
                    term(None, Operand::Input(1)),
                ],
                20,
                Rounding::Nearest,
                Overflow::Wrap,
            ),
        ],
    )
}

#[test]
fn negative_frac_and_left_shift_quantization() {
    let d = negative_frac_and_left_shift_quantization_design();
    check(&d, &[0, 1, 3]);
}

/// Floor and nearest on negative values (round half up), and a signal chain (cascade)
/// whose state reads the previous sample.
fn rounding_and_cascade_design() -> Design {
    design(
        "t_cascade",
        &[("u", Format::s(10, 0))],
        &[
            ("fl", Format::s(10, 0)),
            ("nr", Format::s(10, 0)),
            ("y", Format::s(12, 2)),
        ],
        &[("x0", Format::s(12, 2))],
        &[("s0", Format::s(11, 1)), ("s1", Format::s(12, 2))],
        vec![
            coef("k_half", 1, Format::s(2, 1)), // 0.5: exact ties
            coef("k_a", 3, Format::s(3, 2)),    // 0.75
            coef("k_b", -13, Format::s(5, 4)),  // -0.8125
        ],
        vec![
            sum(
                Target::Output(0),
                vec![term(Some(0), Operand::Input(0))],
                1,
                Rounding::Floor,
                Overflow::Wrap,
            ),
            sum(
                Target::Output(1),
                vec![term(Some(0), Operand::Input(0))],
                1,
                Rounding::Nearest,
                Overflow::Wrap,
            ),
            // s0 = 0.75 u (to frac 1, nearest)
            sum(
                Target::Signal(0),
                vec![term(Some(1), Operand::Input(0))],
                2,
                Rounding::Nearest,
                Overflow::Saturate,
            ),
            // s1 = s0 - 0.8125 x0 (old state)
            sum(
                Target::Signal(1),
                vec![
                    term(None, Operand::Signal(0)),
                    term(Some(2), Operand::State(0)),
                ],
                6,
                Rounding::Floor,
                Overflow::Saturate,
            ),
            sum(
                Target::Output(2),
                vec![term(None, Operand::Signal(1))],
                2,
                Rounding::Floor,
                Overflow::Wrap,
            ),
            sum(
                Target::State(0),
                vec![term(None, Operand::Signal(1))],
                2,
                Rounding::Floor,
                Overflow::Wrap,
            ),
        ],
    )
}

#[test]
fn rounding_and_cascade() {
    let d = rounding_and_cascade_design();
    check(&d, &[]);
}

/// Ports and coefficients wider than 32 bits, accumulators wider than 64 bits: bit-string
/// literals, digit-by-digit CSV parsing and writing in the test bench.
fn wide_ports_coefficients_and_accumulators_design() -> Design {
    design(
        "t_wide",
        &[("a", Format::s(40, 20)), ("b", Format::u(36, 0))],
        &[
            ("y", Format::s(48, 10)),
            ("z", Format::u(40, 0)),
            ("n", Format::s(8, 0)),
        ],
        &[("x0", Format::s(50, 30))],
        &[],
        vec![
            coef("k_big", -0x55_1234_5678, Format::s(40, 38)), // about -1.33
            coef("k_pos", 0x3_FFFF_FFF1, Format::s(36, 34)),   // about 1
            coef("k_tiny", 7, Format::s(4, 60)),
        ],
        vec![
            sum(
                Target::Output(0),
                vec![
                    term(Some(0), Operand::Input(0)),
                    term(Some(1), Operand::State(0)),
                    term(None, Operand::Input(1)),
                ],
                64,
                Rounding::Nearest,
                Overflow::Saturate,
            ),
            sum(
                Target::Output(1),
                vec![
                    term(Some(1), Operand::Input(1)),
                    term(Some(2), Operand::Input(0)),
                ],
                80,
                Rounding::Floor,
                Overflow::Wrap,
            ),
            // n: huge right shift of a small value (floor gives the sign)
            sum(
                Target::Output(2),
                vec![term(Some(2), Operand::Input(0))],
                80,
                Rounding::Floor,
                Overflow::Wrap,
            ),
            sum(
                Target::State(0),
                vec![
                    term(Some(0), Operand::State(0)),
                    term(Some(1), Operand::Input(0)),
                ],
                68,
                Rounding::Nearest,
                Overflow::Saturate,
            ),
        ],
    )
}

#[test]
fn wide_ports_coefficients_and_accumulators() {
    let d = wide_ports_coefficients_and_accumulators_design();
    assert!(d.sums.iter().any(|s| s.acc_width > 64));
    check(&d, &[3]);
}

// ---------------------------------------------------------------------------------------
// The folded architecture

/// Zero coefficients (mixed with others, and a sum, output and state, with no nonzero term
/// at all), weight-one terms, an unsigned input, a signal read by a later sum.
fn zero_terms_design() -> Design {
    design(
        "t_zero",
        &[("u", Format::s(8, 0)), ("w", Format::u(6, 0))],
        &[
            ("y0", Format::s(10, 0)),
            ("y1", Format::s(6, 0)),
            ("y2", Format::s(12, 2)),
        ],
        &[("x0", Format::s(10, 2)), ("x1", Format::s(8, 0))],
        &[("s0", Format::s(10, 1))],
        vec![
            coef("k_zero", 0, Format::s(4, 2)),
            coef("k1", 5, Format::s(4, 2)), // 1.25
        ],
        vec![
            // y0 = 0 u + 1.25 w + u
            sum(
                Target::Output(0),
                vec![
                    term(Some(0), Operand::Input(0)),
                    term(Some(1), Operand::Input(1)),
                    term(None, Operand::Input(0)),
                ],
                2,
                Rounding::Floor,
                Overflow::Saturate,
            ),
            // y1 = 0 u: no nonzero term
            sum(
                Target::Output(1),
                vec![term(Some(0), Operand::Input(0))],
                2,
                Rounding::Floor,
                Overflow::Wrap,
            ),
            // x0 = saturate(1.25 x0 + w), nearest
            sum(
                Target::State(0),
                vec![
                    term(Some(1), Operand::State(0)),
                    term(None, Operand::Input(1)),
                ],
                4,
                Rounding::Nearest,
                Overflow::Saturate,
            ),
            // x1 = 0 w: no nonzero term
            sum(
                Target::State(1),
                vec![term(Some(0), Operand::Input(1))],
                2,
                Rounding::Floor,
                Overflow::Wrap,
            ),
            // s0 = 1.25 u + x1
            sum(
                Target::Signal(0),
                vec![
                    term(Some(1), Operand::Input(0)),
                    term(None, Operand::State(1)),
                ],
                2,
                Rounding::Nearest,
                Overflow::Saturate,
            ),
            // y2 = s0 + 1.25 x0
            sum(
                Target::Output(2),
                vec![
                    term(None, Operand::Signal(0)),
                    term(Some(1), Operand::State(0)),
                ],
                4,
                Rounding::Floor,
                Overflow::Wrap,
            ),
        ],
    )
}

/// Emits the folded design into `dir` with its vectors; returns the stimulus names and
/// the number of input rows.
fn emit_folded(f: &Design, dir: &Path) -> (Vec<String>, usize) {
    let files = emit::vhdl::emit(f, &Header::new(f, "test")).unwrap();
    let entity = &files[0].contents;
    assert!(entity.contains("FOLDED architecture"), "{}", f.name);
    assert!(entity.contains("ready : out std_logic"), "{}", f.name);
    emit::write(dir, &files).unwrap();
    let stims = test_stimuli(f);
    write_vectors(&dir.join("vectors"), f, &stims, usize::MAX).unwrap();
    let rows = stims.iter().map(|s| s.codes.len() / s.n_inputs).sum();
    (stims.iter().map(|s| s.name.clone()).collect(), rows)
}

/// Folds `d` on 1 and 2 units; checks the model side (`run_folded` == `Simulator`, `==` on
/// every output code) and co-simulates the folded VHDL with GHDL in both `en` modes.
fn check_folded(d: &Design) {
    let stims = test_stimuli(d);
    let mut sim = Simulator::new(d).unwrap();
    for k in [1u32, 2] {
        let f = fold(d, k);
        f.validate().unwrap();
        let sched = f.schedule.as_ref().unwrap();
        assert_eq!(sched.units.len(), k as usize, "{} on {k} units", d.name);
        assert!(sched.cycles > WRITE_DELAY, "{}", d.name);
        for s in &stims {
            sim.reset();
            let want = sim.run(&s.codes).unwrap();
            assert_eq!(
                run_folded(&f, sched, &s.codes),
                want,
                "{} on {k} units, {}: run_folded differs from the simulator",
                d.name,
                s.name
            );
        }
        let tmp = tempfile::tempdir().unwrap();
        let (names, rows) = emit_folded(&f, tmp.path());
        let t = Instant::now();
        let results = cosim::vhdl::run(tmp.path(), &f, &names).unwrap();
        println!(
            "{} folded x{k} ({} cycles/sample): ghdl {rows} samples x 2 modes in {:.1} s",
            d.name,
            sched.cycles,
            t.elapsed().as_secs_f64()
        );
        assert_all_pass(&format!("{} folded x{k}", d.name), &results, 4);
    }
}

#[test]
fn folded_unsigned_weight_one() {
    check_folded(&unsigned_ports_saturate_and_wrap_design());
}

#[test]
fn folded_shift_quantization() {
    check_folded(&negative_frac_and_left_shift_quantization_design());
}

#[test]
fn folded_cascade() {
    check_folded(&rounding_and_cascade_design());
}

#[test]
fn folded_zero_terms() {
    let d = zero_terms_design();
    let f = fold(&d, 1);
    let sched = f.schedule.as_ref().unwrap();
    // y1 and x1 have no nonzero term: never written; k_zero is never issued.
    assert_eq!(sched.writes.iter().filter(|w| w.unit.is_none()).count(), 2);
    assert!(sched
        .ops
        .iter()
        .all(|o| d.sums[o.sum as usize].terms[o.term as usize].coef != Some(0)));
    check_folded(&d);
}

#[test]
fn folded_wide() {
    check_folded(&wide_ports_coefficients_and_accumulators_design());
}

/// The test bench's monitor catches a wrong latency (here: the test bench told one clock
/// more than the entity has), and a wrong coefficient is a mismatch: the check can fail.
#[test]
fn folded_cosim_detects_errors() {
    let f = fold(&rounding_and_cascade_design(), 2);
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path();
    let (names, _) = emit_folded(&f, dir);
    let tb = dir.join("hdl/tb_t_cascade.vhd");
    let text = std::fs::read_to_string(&tb).unwrap();
    let decl = format!("constant LATENCY : positive := {};", f.latency);
    assert!(text.contains(&decl));
    let wrong = format!("constant LATENCY : positive := {};", f.latency + 1);
    std::fs::write(&tb, text.replace(&decl, &wrong)).unwrap();
    let results = cosim::vhdl::run_modes(dir, &f, &names[..1], &[EnMode::Held]).unwrap();
    assert!(
        matches!(&results[0].verdict, Verdict::Failed { message } if message.contains("tb: valid")),
        "{:?}",
        results[0].verdict
    );
    std::fs::write(&tb, text).unwrap();
    let ent = dir.join("hdl/t_cascade.vhd");
    let text = std::fs::read_to_string(&ent).unwrap();
    // The coefficient -13 (s5): its constant, whatever the plan names it.
    let k = text
        .lines()
        .find(|l| l.contains(": signed(") && l.contains(":= to_signed(-13, 5)"))
        .expect("the coefficient -13 in s5 is declared")
        .to_string();
    std::fs::write(
        &ent,
        text.replace(&k, &k.replace("to_signed(-13, 5)", "to_signed(-12, 5)")),
    )
    .unwrap();
    let results = cosim::vhdl::run_modes(dir, &f, &names[..1], &[EnMode::Held]).unwrap();
    assert!(
        matches!(results[0].verdict, Verdict::Mismatch { .. }),
        "{:?}",
        results[0].verdict
    );
}

/// A parallel design's test bench has no `ready` port (ready is constantly high there).
#[test]
fn parallel_has_no_ready_port() {
    let d = rounding_and_cascade_design();
    let files = emit::vhdl::emit(&d, &Header::new(&d, "test")).unwrap();
    assert!(!files[0].contents.contains("ready"));
    assert!(files[1]
        .contents
        .contains("signal ready : std_logic := '1';"));
    assert!(!files[1].contents.contains("ready => ready"));
}
