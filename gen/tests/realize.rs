//! Realization tiers: every registered structure against every system it applies to.
//!
//! The shared examples are read from `<QFORGE_REF_DIR or /work/shared/spec/examples/ref>/
//! <name>/meta.json` (`discrete`: a, b, c, d). A missing file fails the test (never a skip).

use nalgebra::{Complex, DMatrix};
use qforge_gen::math::lti::StateSpace;
use qforge_gen::realize::float_datapath::{FloatDatapath, Operand, Target};
use qforge_gen::realize::structures::{self, Context, Mode};
use qforge_gen::reference::float_reference::ReferenceStructure;
use qforge_gen::spec::FilterKind;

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

/// Equivalence tolerance: impulse response to 1e-9 of each path's peak.
const EQ_TOL: f64 = 1e-9;
const EQ_SAMPLES: usize = 2000;

fn ref_dir() -> std::path::PathBuf {
    std::env::var_os("QFORGE_REF_DIR")
        .map(Into::into)
        .unwrap_or_else(|| "/work/shared/spec/examples/ref".into())
}

fn matrix(v: &serde_json::Value) -> DMatrix<f64> {
    let rows: Vec<Vec<f64>> = serde_json::from_value(v.clone()).unwrap();
    let (r, c) = (rows.len(), rows.first().map_or(0, |x| x.len()));
    DMatrix::from_fn(r, c, |i, j| rows[i][j])
}

fn example(name: &str) -> StateSpace {
    let p = ref_dir().join(name).join("meta.json");
    let text = std::fs::read_to_string(&p).unwrap_or_else(|e| panic!("{}: {e}", p.display()));
    let m: serde_json::Value = serde_json::from_str(&text).unwrap();
    let d = &m["discrete"];
    StateSpace::new(
        matrix(&d["a"]),
        matrix(&d["b"]),
        matrix(&d["c"]),
        matrix(&d["d"]),
    )
    .unwrap()
}

/// Controller canonical form of `num(z^-1) / den(z^-1)` (den[0] = 1, same lengths).
fn tf_to_ss(num: &[f64], den: &[f64]) -> StateSpace {
    let n = den.len() - 1;
    let b0 = num[0];
    let a = DMatrix::from_fn(n, n, |i, j| {
        if i == 0 {
            -den[j + 1]
        } else if i == j + 1 {
            1.0
        } else {
            0.0
        }
    });
    let b = DMatrix::from_fn(n, 1, |i, _| if i == 0 { 1.0 } else { 0.0 });
    let c = DMatrix::from_fn(1, n, |_, j| num[j + 1] - b0 * den[j + 1]);
    StateSpace::new(a, b, c, DMatrix::from_element(1, 1, b0)).unwrap()
}

fn conv(x: &[f64], y: &[f64]) -> Vec<f64> {
    let mut o = vec![0.0; x.len() + y.len() - 1];
    for (i, a) in x.iter().enumerate() {
        for (j, b) in y.iter().enumerate() {
            o[i + j] += a * b;
        }
    }
    o
}

/// A 4th-order elliptic-like lowpass: zeros on the unit circle, two pole pairs.
fn sos4() -> StateSpace {
    let sec = |r: f64, phi: f64, th: f64| {
        (
            vec![1.0, -2.0 * th.cos(), 1.0],
            vec![1.0, -2.0 * r * phi.cos(), r * r],
        )
    };
    let (b1, a1) = sec(0.75, 0.35, 1.2);
    let (b2, a2) = sec(0.95, 0.55, 1.6);
    let num: Vec<f64> = conv(&b1, &b2).iter().map(|v| 0.05 * v).collect();
    tf_to_ss(&num, &conv(&a1, &a2))
}

/// 3rd order, strictly proper (relative degree 1), one real zero: exercises the
/// first-order section and zeros with `D = 0`.
fn iir3_strict() -> StateSpace {
    let den = conv(&[1.0, -0.5], &[1.0, -1.2, 0.72]);
    tf_to_ss(&[0.0, 0.2, 0.1, 0.0], &den)
}

fn fir5_taps() -> Vec<f64> {
    vec![0.1, -0.25, 0.7, 0.33, -0.05]
}

fn fir5() -> (StateSpace, FilterKind) {
    let h = fir5_taps();
    (fir_state_space(&h), FilterKind::Fir { taps: h })
}

/// The controllable delay-line state space of FIR taps `h`.
fn fir_state_space(h: &[f64]) -> StateSpace {
    let n = h.len() - 1;
    let a = DMatrix::from_fn(n, n, |i, j| if i == j + 1 { 1.0 } else { 0.0 });
    let b = DMatrix::from_fn(n, 1, |i, _| if i == 0 { 1.0 } else { 0.0 });
    let c = DMatrix::from_fn(1, n, |_, j| h[j + 1]);
    StateSpace::new(a, b, c, DMatrix::from_element(1, 1, h[0])).unwrap()
}

/// A system from a spec's `[filter]` table (discrete, SISO), through the float reference:
/// its state space, kind and known structure.
fn from_spec(filter: &str) -> (StateSpace, Option<FilterKind>, Option<ReferenceStructure>) {
    from_spec_at(filter, 1000.0)
}

/// [`from_spec`] at a sample rate.
fn from_spec_at(
    filter: &str,
    rate: f64,
) -> (StateSpace, Option<FilterKind>, Option<ReferenceStructure>) {
    let text = format!(
        "version = 1\nname = \"t\"\nsample_rate_hz = {rate:?}\n[[input]]\nname = \"u\"\nformat = \"s16.15\"\n[[output]]\nname = \"y\"\n[filter]\n{filter}\n[budget]\noutput_error_rms = 1e-5\n"
    );
    let spec = qforge_gen::spec::parse(&text, std::path::Path::new("t.toml")).unwrap();
    let fr = qforge_gen::reference::float_reference::float_reference(&spec).unwrap();
    (fr.ss, Some(spec.filter.kind), Some(fr.structure))
}

type System = (
    String,
    StateSpace,
    Option<FilterKind>,
    Option<ReferenceStructure>,
);

/// Every test system: name, reference, spec kind, known structure.
fn systems() -> Vec<System> {
    let mut v: Vec<System> = EXAMPLES
        .iter()
        .map(|n| (n.to_string(), example(n), None, None))
        .collect();
    v.push(("sos4_elliptic_like".into(), sos4(), None, None));
    v.push(("iir3_strictly_proper".into(), iir3_strict(), None, None));
    let (f, k) = fir5();
    v.push(("fir5".into(), f.clone(), Some(k), None));
    v.push(("fir5_as_state_space".into(), f, None, None));
    // The same filter given as sos (its own sections), tf and zpk, through the reference.
    let (ss, k, st) = from_spec(
        "type = \"sos\"\nsections = [[0.05, -0.0362311, 0.05, 1.0, -1.4121, 0.5625], [1.0, 0.0583961, 1.0, 1.0, -1.6247, 0.9025]]",
    );
    v.push(("sos4_spec_sos".into(), ss, k, st));
    let (ss, k, st) = from_spec(
        "type = \"zpk\"\nzeros = [[0.4, 0.9], [0.4, -0.9], [-0.5, 0.0]]\npoles = [[0.9, 0.0], [0.9, 0.0], [0.6, 0.3], [0.6, -0.3], [0.6, 0.3], [0.6, -0.3]]\ngain = 0.01",
    );
    v.push(("repeated_pole_zpk".into(), ss, k, st));
    let (ss, k, st) =
        from_spec("type = \"transfer_function\"\nnum = [0.2, 0.3, 0.1]\nden = [1.0, 0.0, 0.0]");
    v.push(("fir3_as_tf".into(), ss, k, st));
    // Linear-phase FIRs (fir_symmetric applies to these only): type I (odd, symmetric) and
    // type IV (even, antisymmetric).
    for (name, h) in [
        (
            "fir7_symmetric",
            vec![0.05, -0.2, 0.3, 0.7, 0.3, -0.2, 0.05],
        ),
        ("fir6_antisymmetric", vec![0.1, -0.4, 0.6, -0.6, 0.4, -0.1]),
    ] {
        v.push((
            name.into(),
            fir_state_space(&h),
            Some(FilterKind::Fir { taps: h }),
            None,
        ));
    }
    v
}

/// The 5th-order Butterworth low-pass at 0.46 Hz (corpus f003) as a continuous zpk,
/// ZOH-discretized at 200 kHz: fs/fc 4.3e5, poles within 1.5e-5 of z = 1.
const BUTTER5_ZOH: &str = "type = \"zpk\"\ntime = \"continuous\"\ndiscretization = \"zoh\"\nzeros = []\npoles = [[-2.8979187924219993, 0.0], [-2.3444655513879233, 1.703353928526864], [-2.3444655513879233, -1.703353928526864], [-0.8955061551769234, 2.756084551227125], [-0.8955061551769234, -2.756084551227125]]\ngain = 204.3765463448957";

/// A 2nd-order Butterworth low-pass at 100 Hz (scipy `butter(2, 100, fs=1e6, output='zpk')`,
/// tests/data/highrate/lp100_1msps.toml): poles 6.3e-4 from z = 1, where `delta_sos` is
/// offered.
const LP100_1MSPS: &str =
    "type = \"zpk\"\nzeros = [[-1.0, 0.0], [-1.0, 0.0]]\npoles = [[0.9995557117353978, 0.00044409096018082364], [0.9995557117353978, -0.00044409096018082364]]\ngain = 9.865221074441505e-08";

fn lp100_system() -> System {
    let (ss, k, st) = from_spec_at(LP100_1MSPS, 1e6);
    ("lp100_1msps".into(), ss, k, st)
}

/// Highly oversampled systems: the delta-operator structures apply to these only.
fn oversampled_systems() -> Vec<System> {
    let (ss, k, st) = from_spec_at(BUTTER5_ZOH, 200000.0);
    vec![("butter5_zoh_oversampled".into(), ss, k, st)]
}

fn ctx<'a>(s: &'a System) -> Context<'a> {
    Context {
        ss: &s.1,
        kind: s.2.as_ref(),
        structure: s.3.as_ref(),
    }
}

/// Greedy pole matching; the largest distance.
fn pole_distance(a: &[Complex<f64>], b: &[Complex<f64>]) -> f64 {
    assert_eq!(a.len(), b.len());
    let mut left: Vec<Complex<f64>> = b.to_vec();
    let mut worst = 0.0f64;
    for p in a {
        let (i, d) = left
            .iter()
            .enumerate()
            .map(|(i, q)| (i, (p - q).norm()))
            .min_by(|x, y| x.1.total_cmp(&y.1))
            .unwrap();
        worst = worst.max(d);
        left.remove(i);
    }
    worst
}

fn structure(name: &str) -> &'static structures::Structure {
    structures::structures()
        .iter()
        .find(|s| s.name == name)
        .unwrap_or_else(|| panic!("no structure {name}"))
}

/// The equivalence tier of one structure: on every system it applies to, the datapath's
/// input-output system has the reference impulse response (1e-9 of the peak, 2000
/// samples) and poles (1e-7; FIR excluded: a nilpotent matrix's computed eigenvalues are
/// only eps^(1/n) accurate). Returns the systems it was run on.
fn equivalence_tier(name: &str) -> Vec<String> {
    equivalence_tier_on(name, systems())
}

/// [`equivalence_tier`] on given systems.
fn equivalence_tier_on(name: &str, systems: Vec<System>) -> Vec<String> {
    let s = structure(name);
    let mut ran = Vec::new();
    for sys in systems {
        let ctx = ctx(&sys);
        let (sys_name, ss, kind) = (sys.0.clone(), &sys.1, &sys.2);
        if !(s.applies)(&ctx) {
            continue;
        }
        let dp = (s.build)(&ctx).unwrap_or_else(|e| panic!("{name} on {sys_name}: {e}"));
        assert_eq!(dp.realization, name);
        let err = structures::equivalence_error(ss, &dp, EQ_SAMPLES).unwrap();
        let io = dp.node_system().unwrap().io_system();
        // Eigenvalues of a nilpotent matrix or a Jordan block are only eps^(1/m) accurate.
        let fir = matches!(kind, Some(FilterKind::Fir { .. }))
            || sys_name.starts_with("fir")
            || sys_name.contains("repeated");
        let pd = if fir || ss.n_states() == 0 {
            0.0
        } else {
            pole_distance(&ss.poles().unwrap(), &io.poles().unwrap())
        };
        println!(
            "{name:>14} {sys_name:>22}: equivalence error {err:.2e}, pole distance {pd:.1e}, \
             {} multipliers, coefficient span {:.2e}",
            structures::multiplier_count(&dp),
            structures::coefficient_span(&dp)
        );
        assert!(
            err <= EQ_TOL,
            "{name} on {sys_name}: impulse responses differ by {err:e} of the peak"
        );
        assert!(pd <= 1e-7, "{name} on {sys_name}: poles moved by {pd:e}");
        ran.push(sys_name);
    }
    ran
}

/// [`equivalence_tier`] on the ordinary and the oversampled systems; it must apply to one.
fn equivalence_tier_all(name: &str) -> Vec<String> {
    let mut ran = equivalence_tier(name);
    if name.starts_with("delta_") {
        assert!(
            ran.is_empty(),
            "{name} applies to {ran:?}, poles far from z = 1"
        );
        ran = equivalence_tier_on(name, oversampled_systems());
        // delta_sos is offered only 1e-4..1e-3 from z = 1: the 100 Hz low-pass at 1 MSPS.
        ran.extend(equivalence_tier_on(name, vec![lp100_system()]));
    }
    assert!(!ran.is_empty(), "{name}: applies to no test system");
    ran
}

macro_rules! equivalence_tests {
    ($($test:ident => $name:literal),* $(,)?) => {
        $(
            #[test]
            fn $test() {
                equivalence_tier_all($name);
            }
        )*
        /// Every registered structure has its equivalence test above.
        #[test]
        fn every_structure_has_an_equivalence_test() {
            let tested = [$($name),*];
            let registered: Vec<&str> = structures::structures().iter().map(|s| s.name).collect();
            assert_eq!(registered, tested);
        }
    };
}

equivalence_tests! {
    equivalence_given => "given",
    equivalence_balanced => "balanced",
    equivalence_modal => "modal",
    equivalence_delta_modal => "delta_modal",
    equivalence_delta_balanced => "delta_balanced",
    equivalence_sos_cascade => "sos_cascade",
    equivalence_delta_sos => "delta_sos",
    equivalence_sos_given => "sos_given",
    equivalence_fir_direct => "fir_direct",
    equivalence_fir_transposed => "fir_transposed",
    equivalence_fir_symmetric => "fir_symmetric",
}

#[test]
fn structures_apply_where_expected() {
    let ran = equivalence_tier("sos_cascade");
    assert_eq!(
        ran,
        [
            "compensator_g4",
            "sensor_gmr8",
            "sensor_sg8",
            "sos4_elliptic_like",
            "iir3_strictly_proper",
            "sos4_spec_sos",
            "repeated_pole_zpk"
        ]
    );
    assert_eq!(equivalence_tier("sos_given"), ["sos4_spec_sos"]);
    assert_eq!(
        equivalence_tier("fir_direct"),
        [
            "fir5",
            "fir5_as_state_space",
            "fir3_as_tf",
            "fir7_symmetric",
            "fir6_antisymmetric"
        ]
    );
    assert_eq!(
        equivalence_tier("fir_symmetric"),
        ["fir7_symmetric", "fir6_antisymmetric"]
    );
    // Modal: every IIR system (12 matrices + the sos and repeated-pole specs); given: all 19.
    assert_eq!(equivalence_tier("modal").len(), 14);
    assert_eq!(equivalence_tier("given").len(), 19);
    for s in structures::structures() {
        assert!(!s.doc.is_empty() && !s.doc.contains('\n'), "{}", s.name);
    }
}

fn rel_offdiag_and_diag_error(w: &DMatrix<f64>, want: &[f64]) -> f64 {
    let scale = want.iter().cloned().fold(0.0, f64::max);
    let mut e = 0.0f64;
    for i in 0..w.nrows() {
        for j in 0..w.ncols() {
            let t = if i == j { want[i] } else { 0.0 };
            e = e.max((w[(i, j)] - t).abs());
        }
    }
    e / scale
}

#[test]
fn balanced_gramians_are_equal_and_diagonal() {
    for (name, ss, _, _) in systems() {
        if name.starts_with("fir") {
            continue;
        }
        let (b, hsv) = structures::balanced_realization(&ss).unwrap();
        let (wc, wo) = structures::gramians(&b).unwrap();
        let (ec, eo) = (
            rel_offdiag_and_diag_error(&wc, &hsv),
            rel_offdiag_and_diag_error(&wo, &hsv),
        );
        println!(
            "balanced {name:>22}: HSV {:.3e}..{:.3e}, Gramian errors {ec:.1e} {eo:.1e}",
            hsv[hsv.len() - 1],
            hsv[0]
        );
        assert!(
            ec <= 1e-6 && eo <= 1e-6,
            "{name}: Gramians off by {ec:e} / {eo:e}"
        );
        assert!(hsv.windows(2).all(|w| w[0] >= w[1]));
    }
}

/// The state-to-state coefficient of sum `State(i)` on `State(j)` in the datapath, if any.
fn a_terms(dp: &FloatDatapath) -> Vec<(usize, usize, f64)> {
    let mut v = Vec::new();
    for s in &dp.sums {
        if let Target::State(i) = s.target {
            for t in &s.terms {
                if let Operand::State(j) = t.operand {
                    v.push((i, j, t.coef));
                }
            }
        }
    }
    v
}

#[test]
fn modal_is_block_diagonal_in_normal_form_with_unit_state_gains() {
    for (name, ss, _, st) in systems() {
        if name.starts_with("fir") || name.contains("repeated") {
            continue;
        }
        let (modes, m) = match st.as_ref().and_then(|s| s.zpk.as_ref()) {
            Some(z) => structures::modal_from_zpk(z).unwrap(),
            None => structures::modal_with_modes(&ss).unwrap(),
        };
        let dp = FloatDatapath::from_state_space(&m, "modal");
        let mut block = vec![0; m.n_states()];
        let mut k = 0;
        for (bi, md) in modes.iter().enumerate() {
            let size = if matches!(md, Mode::Real(_)) { 1 } else { 2 };
            for _ in 0..size {
                block[k] = bi;
                k += 1;
            }
        }
        assert_eq!(k, m.n_states());
        for (i, j, _) in a_terms(&dp) {
            assert_eq!(block[i], block[j], "{name}: term A[{i}][{j}] across blocks");
        }
        let mut k = 0;
        for md in &modes {
            match *md {
                Mode::Real(p) => {
                    assert_eq!(m.a[(k, k)], p);
                    k += 1;
                }
                Mode::Pair { sigma, omega } => {
                    assert!(omega > 0.0);
                    assert_eq!(m.a[(k, k)], sigma);
                    assert_eq!(m.a[(k + 1, k + 1)], sigma);
                    assert_eq!(m.a[(k, k + 1)], omega);
                    assert_eq!(m.a[(k + 1, k)], -omega);
                    k += 2;
                }
            }
        }
        let (wc, _) = structures::gramians(&m).unwrap();
        let worst = (0..m.n_states())
            .map(|i| (wc[(i, i)] - 1.0).abs())
            .fold(0.0, f64::max);
        assert!(worst <= 1e-9, "{name}: state L2 gains off 1 by {worst:e}");
    }
}

/// Repeated poles: the modal form of a zpk is real Jordan chains (a double real pole at 0.9
/// and a double pair), with the reference's impulse response; the eigenvector path refuses.
#[test]
fn repeated_poles_give_real_jordan_chains() {
    let sys = systems()
        .into_iter()
        .find(|s| s.0 == "repeated_pole_zpk")
        .unwrap();
    let zpk = sys.3.as_ref().unwrap().zpk.as_ref().unwrap();
    let (modes, m) = structures::modal_from_zpk(zpk).unwrap();
    assert_eq!(m.n_states(), 6);
    assert_eq!(
        modes.iter().filter(|x| matches!(x, Mode::Real(_))).count(),
        2
    );
    // Real chain: states 0, 1 with 0.9 on the diagonal and a coupling 0 -> 1.
    assert_eq!((m.a[(0, 0)], m.a[(1, 1)]), (0.9, 0.9));
    assert!(m.a[(0, 1)] != 0.0 && m.a[(1, 0)] == 0.0);
    // Pair chain: two normal-form blocks coupled by a 2x2 block above the diagonal.
    assert_eq!((m.a[(2, 2)], m.a[(2, 3)], m.a[(3, 2)]), (0.6, 0.3, -0.3));
    assert!(m.a.view((2, 4), (2, 2)).iter().any(|v| *v != 0.0));
    assert!(m.a.view((4, 2), (2, 2)).iter().all(|v| *v == 0.0));
    let dp = FloatDatapath::from_state_space(&m, "modal");
    let e = structures::equivalence_error(&sys.1, &dp, EQ_SAMPLES).unwrap();
    assert!(e <= 1e-12, "{e:e}");
    assert!(structures::modal_with_modes(&sys.1).is_err());
}

#[test]
fn stm32_kalman6_coefficient_spans() {
    let ss = example("stm32_kalman6");
    let cands = structures::candidates(&ss, None);
    let dp = |n: &str| {
        let c = cands.iter().find(|c| c.structure == n).unwrap();
        c.datapath.as_ref().unwrap().clone()
    };
    for n in ["given", "balanced", "modal"] {
        println!(
            "stm32_kalman6 {n}: all coefficients span {:.3e}, state-to-state span {:.3e}",
            structures::coefficient_span(&dp(n)),
            structures::dynamics_span(&dp(n))
        );
    }
    // Measured: all coefficients 2.8e60 / 5.2e6 / 7.1e4 (the feed-through D, 6.6e-5,
    // is invariant), state-to-state 7.1e49 / 7.5e2 / 1.9.
    let all = structures::coefficient_span(&dp("given"));
    assert!(all > 1e50, "given span {all:e}");
    let span = |n: &str| structures::dynamics_span(&dp(n));
    let (g, b, m) = (span("given"), span("balanced"), span("modal"));
    assert!(g > 1e49, "given state-to-state span {g:e}");
    assert!(b < 1e4, "balanced span {b:e}");
    assert!(m < 1e4, "modal span {m:e}");
}

#[test]
fn candidates_report_failures_and_counts() {
    // A repeated pole: modal reports why instead of panicking; the others still build.
    let a = DMatrix::from_row_slice(2, 2, &[0.5, 1.0, 0.0, 0.5]);
    let ss = StateSpace::new(
        a,
        DMatrix::from_row_slice(2, 1, &[0.0, 1.0]),
        DMatrix::from_row_slice(1, 2, &[1.0, 0.0]),
        DMatrix::from_element(1, 1, 0.0),
    )
    .unwrap();
    let c = structures::candidates(&ss, None);
    let names: Vec<&str> = c.iter().map(|c| c.structure).collect();
    assert_eq!(names, ["given", "balanced", "modal", "sos_cascade"]);
    let modal = c.iter().find(|c| c.structure == "modal").unwrap();
    let err = modal.datapath.as_ref().unwrap_err();
    assert!(err.contains("repeated pole"), "{err}");
    assert_eq!(modal.multipliers(), None);
    // given: 0.5, 1, 0.5, 1, 1: two multipliers... all are powers of two.
    assert_eq!(c[0].multipliers(), Some(0));
    assert!(c[1].multipliers().unwrap() > 0);
    // FIR from the spec taps: 4 non-trivial taps (-0.25 is a shift), delays free.
    let (f, k) = fir5();
    let c = structures::candidates(&f, Some(&k));
    let fd = c.iter().find(|c| c.structure == "fir_direct").unwrap();
    assert_eq!(fd.multipliers(), Some(4));
    assert!(structures::is_trivial_coefficient(-0.125));
    assert!(!structures::is_trivial_coefficient(0.3));
}

/// The equivalence tier can fail: one coefficient of every structure's datapath moved by
/// 1e-6 (relative) is caught on the first system the structure applies to.
#[test]
fn sabotaged_coefficient_fails_equivalence() {
    for s in structures::structures() {
        let sys = systems()
            .into_iter()
            .chain(oversampled_systems())
            .chain([lp100_system()])
            .find(|sys| (s.applies)(&ctx(sys)))
            .unwrap();
        let ctx = ctx(&sys);
        let (sys_name, ss) = (sys.0.clone(), &sys.1);
        let dp = (s.build)(&ctx).unwrap();
        // The first coefficient that is not an exact 1 (a wire), else the first; for
        // delta_sos the first feedback `-α` (its `β0` of a low-pass is 1e-7 and moves the
        // output by 1e-13 when moved by 1e-6).
        let feedback_only = s.name == "delta_sos";
        let (si, ti) = dp
            .sums
            .iter()
            .enumerate()
            .flat_map(|(i, x)| x.terms.iter().enumerate().map(move |(j, t)| (i, j, *t)))
            .filter(|(_, _, t)| {
                !feedback_only || (matches!(t.operand, Operand::Signal(_)) && t.coef < 0.0)
            })
            .map(|(i, j, t)| (i, j, t.coef))
            .find(|&(_, _, c)| c != 1.0)
            .map(|(i, j, _)| (i, j))
            .unwrap_or((0, 0));
        let bad = dp.map_coefficients(|i, j, c| {
            if (i, j) == (si, ti) {
                c * (1.0 + 1e-6)
            } else {
                c
            }
        });
        let e = structures::equivalence_error(ss, &bad, EQ_SAMPLES).unwrap();
        assert!(
            e > EQ_TOL,
            "{} on {sys_name}: sabotage not seen ({e:e})",
            s.name
        );
        let c = structures::candidates_in(ctx);
        assert!(c
            .iter()
            .any(|c| c.structure == s.name && c.datapath.is_ok()));
    }
}

#[test]
fn siso_zeros_of_known_systems() {
    let close = |got: &[Complex<f64>], want: &[Complex<f64>]| pole_distance(got, want);
    let (z, k) = structures::siso_zeros(&sos4()).unwrap();
    let want: Vec<Complex<f64>> = [1.2f64, -1.2, 1.6, -1.6]
        .iter()
        .map(|&t| Complex::from_polar(1.0, t))
        .collect();
    assert!(close(&z, &want) < 1e-9, "{z:?}");
    assert!((k - 0.05).abs() < 1e-15);
    // 0.2 z^-1 + 0.1 z^-2: relative degree 1, zeros {0, -0.5} (in z), gain 0.2.
    let (z, k) = structures::siso_zeros(&iir3_strict()).unwrap();
    assert!(
        close(&z, &[Complex::new(0.0, 0.0), Complex::new(-0.5, 0.0)]) < 1e-9,
        "{z:?}"
    );
    assert!((k - 0.2).abs() < 1e-14);
}

/// Sections come out by increasing pole radius, odd order gives one first-order section,
/// and every intermediate signal has L1 gain 1 from the input.
#[test]
fn sos_cascade_sections_and_scaling() {
    for (name, ss) in [
        ("sensor_gmr8", example("sensor_gmr8")),
        ("sos4_elliptic_like", sos4()),
        ("iir3_strictly_proper", iir3_strict()),
    ] {
        let (secs, _) = structures::sos_sections(&ss).unwrap();
        let orders: Vec<usize> = secs.iter().map(|s| s.a.len() - 1).collect();
        assert_eq!(orders.iter().sum::<usize>(), ss.n_states(), "{name}");
        assert_eq!(
            orders.iter().filter(|&&o| o == 1).count(),
            ss.n_states() % 2,
            "{name}"
        );
        let radius = |s: &structures::Section| {
            let a = &s.a;
            if a.len() == 2 {
                a[1].abs()
            } else if a[1] * a[1] < 4.0 * a[2] {
                a[2].sqrt()
            } else {
                let d = (a[1] * a[1] - 4.0 * a[2]).sqrt();
                ((-a[1] + d) / 2.0).abs().max(((-a[1] - d) / 2.0).abs())
            }
        };
        assert!(
            secs.windows(2)
                .all(|w| radius(&w[0]) <= radius(&w[1]) + 1e-12),
            "{name}"
        );
        let c = structures::candidates(&ss, None);
        let dp = c
            .iter()
            .find(|c| c.structure == "sos_cascade")
            .unwrap()
            .datapath
            .clone()
            .unwrap();
        let nodes = dp.node_system().unwrap().node_system();
        let l1 = nodes.l1_norm();
        for (j, s) in dp.sums.iter().enumerate() {
            if let Target::Signal(i) = s.target {
                if i + 1 < secs.len() {
                    let g = l1.norm[(j, 0)];
                    assert!((g - 1.0).abs() < 1e-9, "{name}: signal {i} L1 gain {g}");
                }
            }
        }
    }
}

/// The oversampled ZOH filter (poles 1.5e-5 from z = 1): the modal form is built per mode
/// from the continuous roots (its DC gain equals the continuous one, `k / Π(-p)`, computed
/// here directly from the spec's roots, to 1e-9), the balanced and both delta forms are
/// equivalent to the reference; the delta forms keep a weight-one term on each state and
/// state coefficients `A - I` below 1e-3 (the shift-operator modal diagonal is within 1e-4
/// of 1).
#[test]
fn oversampled_zoh_modal_and_delta_forms() {
    let sys = &oversampled_systems()[0];
    let c = ctx(sys);
    for name in [
        "given",
        "modal",
        "balanced",
        "delta_modal",
        "delta_balanced",
    ] {
        assert_eq!(
            equivalence_tier_on(name, oversampled_systems()),
            ["butter5_zoh_oversampled"],
            "{name}"
        );
    }
    // DC gain of the continuous zpk, directly from its roots (ZOH keeps the DC gain).
    let poles = [
        Complex::new(-2.8979187924219993, 0.0),
        Complex::new(-2.3444655513879233, 1.703353928526864),
        Complex::new(-2.3444655513879233, -1.703353928526864),
        Complex::new(-0.8955061551769234, 2.756084551227125),
        Complex::new(-0.8955061551769234, -2.756084551227125),
    ];
    let dc_cont = (204.3765463448957 / poles.iter().map(|p| -p).product::<Complex<f64>>()).re;
    let modal = (structure("modal").build)(&c).unwrap();
    let dc = modal.node_system().unwrap().io_system().dc_gain().unwrap()[(0, 0)];
    // `dc_gain` solves with `I - A`, whose entries (1e-5) carry the 1e-16 absolute rounding
    // of `A`: 1e-11 relative, times the conditioning.
    assert!(
        (dc - dc_cont).abs() <= 1e-9 * dc_cont.abs(),
        "modal DC {dc} vs continuous {dc_cont}"
    );
    let diag = a_terms(&modal)
        .iter()
        .filter(|(i, j, _)| i == j)
        .map(|t| (1.0 - t.2).abs())
        .fold(f64::INFINITY, f64::min);
    assert!(diag < 1e-4, "modal diagonal within {diag:e} of 1");
    for name in ["delta_modal", "delta_balanced"] {
        let dp = (structure(name).build)(&c).unwrap();
        for sum in &dp.sums {
            let Target::State(i) = sum.target else {
                continue;
            };
            let ones = sum
                .terms
                .iter()
                .filter(|t| t.operand == Operand::State(i) && t.coef == 1.0)
                .count();
            assert_eq!(
                ones, 1,
                "{name}: state {i} has {ones} weight-one self terms"
            );
            for t in &sum.terms {
                if matches!(t.operand, Operand::State(_)) && t.coef != 1.0 {
                    assert!(t.coef.abs() < 1e-3, "{name}: state coefficient {}", t.coef);
                }
            }
        }
    }
    // delta_sos: the sections of sos_cascade (the same multipliers), every state an
    // accumulator (one weight-one self term), and the feedback coefficients `-α_j` on the
    // section output small (the poles' distances from z = 1), where DF2T's are near -2, 1.
    // Not offered this close to z = 1 (structures::DELTA_SOS_MIN), but built and equivalent.
    assert!(!(structure("delta_sos").applies)(&c));
    let dsos = structures::delta_sos(&c).unwrap();
    let e = structures::equivalence_error(&sys.1, &dsos, EQ_SAMPLES).unwrap();
    assert!(e <= EQ_TOL, "delta_sos equivalence error {e:e}");
    let sos = (structure("sos_cascade").build)(&c).unwrap();
    assert_eq!(
        structures::multiplier_count(&dsos),
        structures::multiplier_count(&sos)
    );
    assert_eq!(dsos.n_states(), 5);
    for sum in &dsos.sums {
        let Target::State(i) = sum.target else {
            continue;
        };
        let selfs = sum
            .terms
            .iter()
            .filter(|t| t.operand == Operand::State(i))
            .collect::<Vec<_>>();
        assert_eq!(selfs.len(), 1, "delta_sos state {i}");
        assert_eq!(selfs[0].coef, 1.0, "delta_sos state {i}");
        let fb: Vec<f64> = sum
            .terms
            .iter()
            .filter(|t| matches!(t.operand, Operand::Signal(_)) && t.coef < 0.0)
            .map(|t| t.coef)
            .collect();
        assert!(
            !fb.is_empty() && fb.iter().all(|a| a.abs() < 1e-4),
            "delta_sos state {i}: feedback {fb:?}"
        );
    }
}

/// The 10 Hz notch at 1 MSPS (poles 1.05e-6 inside the unit circle): `delta_sos` is
/// offered and equivalent, and its denominator coefficients are the distances of the
/// shift-operator ones from their z = 1 values to 1e-12 relative, checked against values
/// computed exactly from the spec's doubles (`2 + a1` and `(1 + a1) + a2`: each addition
/// is exact by Sterbenz's lemma), not against the roots the structure is built from. (The
/// same sums formed from the roots' shift coefficients, `1 - 2 Re p + |p|^2`, can be off by
/// up to ~5e-8 relative: their rounding of 1e-16 against `α_2 = 3.9e-9`; measured 2e-16 here.)
#[test]
fn delta_sos_of_a_notch_keeps_the_distances_from_one() {
    let notch = || -> System {
        let (ss, k, st) = from_spec_at(
            "type = \"transfer_function\"\nnum = [0.9999989528035454, -1.9999979016592533, 0.9999989528035454]\nden = [1.0, -1.9999979016592533, 0.9999979056070909]",
            1e6,
        );
        ("notch10_1msps".into(), ss, k, st)
    };
    let sys = notch();
    // Not offered 6.3e-5 from z = 1 (structures::DELTA_SOS_MIN), but built and equivalent.
    assert!(!(structure("delta_sos").applies)(&ctx(&sys)));
    let dp = structures::delta_sos(&ctx(&sys)).unwrap();
    let e = structures::equivalence_error(&sys.1, &dp, EQ_SAMPLES).unwrap();
    assert!(e <= EQ_TOL, "delta_sos equivalence error {e:e}");
    let (a1, a2) = (-1.9999979016592533f64, 0.9999979056070909f64);
    let want = [2.0 + a1, (1.0 + a1) + a2];
    for (j, w) in want.iter().enumerate() {
        let got = dp
            .sums
            .iter()
            .find(|s| s.target == Target::State(j))
            .unwrap()
            .terms
            .iter()
            .find(|t| t.operand == Operand::Signal(0))
            .map(|t| -t.coef)
            .unwrap();
        println!("alpha_{}: {got:.17e} exact {w:.17e}", j + 1);
        assert!(
            ((got - w) / w).abs() <= 1e-12,
            "alpha_{} = {got:e}, exact {w:e}",
            j + 1
        );
    }
}
