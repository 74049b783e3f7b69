//! The folded architecture's decisions: the schedule computes the model's integers
//! (register-level execution against the simulator, `==`), `auto` picks the cheapest
//! architecture that meets the sample rate and the DSP limit, and says why, or fails with
//! `Impossible` naming what to change.

use qforge_gen::arch::fold::{self, MultiplyCount};
use qforge_gen::check::measure;
use qforge_gen::spec::{Architecture, ArchitectureRequest, Device};
use qforge_model::{run_folded, Design, Simulator};
use std::path::PathBuf;

fn shared(name: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../../shared/spec/examples")
        .join(format!("{name}.toml"))
}

/// The verified parallel design of a shared example, with its spec's target.
fn parallel(name: &str) -> (Design, qforge_gen::spec::Target) {
    let (spec, reference) = qforge_gen::load_reference(&shared(name)).unwrap();
    let o = qforge_gen::flow::design(&spec, &reference, &mut |_, _, _| {}).unwrap();
    assert!(o.violations.is_empty(), "{name}: {:?}", o.violations);
    assert!(o.solution.design.schedule.is_none());
    (o.solution.design, spec.target)
}

fn noise(d: &Design, n: usize) -> Vec<i64> {
    let formats: Vec<_> = d.inputs.iter().map(|p| p.format).collect();
    measure::uniform_noise(&formats, n, 7)
}

#[test]
fn every_schedule_computes_the_models_integers() {
    for name in [
        "kalman_act3",
        "h2_fusion_k1k2",
        "compensator_g4",
        "complementary_1k",
    ] {
        let (d, _) = parallel(name);
        let input = noise(&d, 3000);
        let mut sim = Simulator::new(&d).unwrap();
        let want = sim.run(&input).unwrap();
        let mut lengths = Vec::new();
        for k in 1..=3 {
            let f = fold::fold(&d, k);
            f.validate().unwrap();
            let s = f.schedule.as_ref().unwrap();
            s.validate(&f).unwrap();
            assert_eq!(f.clocks_per_sample, s.cycles);
            assert_eq!(f.latency, s.cycles + 1);
            // Every nonzero term is issued exactly once.
            assert_eq!(s.ops.len(), MultiplyCount::of(&d).folded_ops(), "{name}");
            let got = run_folded(&f, s, &input);
            assert!(
                got == want,
                "{name} on {k} unit(s): the schedule differs from the model"
            );
            lengths.push(s.cycles);
        }
        // More units never lengthen the schedule.
        assert!(
            lengths.windows(2).all(|w| w[1] <= w[0]),
            "{name}: {lengths:?}"
        );
    }
}

#[test]
fn a_broken_schedule_is_rejected() {
    let (d, _) = parallel("kalman_act3");
    let f = fold::fold(&d, 1);
    let s = f.schedule.clone().unwrap();
    // Drop an op: a term is never issued.
    let mut bad = f.clone();
    bad.schedule.as_mut().unwrap().ops.pop();
    assert!(bad.schedule.as_ref().unwrap().validate(&bad).is_err());
    assert!(bad.validate().is_err());
    // Two ops of one unit in one cycle.
    let mut bad = f.clone();
    let ops = &mut bad.schedule.as_mut().unwrap().ops;
    ops[1].cycle = ops[0].cycle;
    assert!(bad.schedule.as_ref().unwrap().validate(&bad).is_err());
    // A write before the accumulator holds the sum.
    let mut bad = f.clone();
    bad.schedule.as_mut().unwrap().writes[0].cycle -= 1;
    assert!(bad.schedule.as_ref().unwrap().validate(&bad).is_err());
    // Latency that does not match the schedule.
    let mut bad = f.clone();
    bad.latency = s.cycles;
    assert!(bad.validate().is_err());
    // A parallel design must have latency 1.
    let mut bad = d.clone();
    bad.latency = 2;
    assert!(bad.validate().is_err());
}

#[test]
fn auto_folds_when_the_clock_allows_and_says_why() {
    let (d, mut t) = parallel("kalman_act3");
    // No clock: parallel.
    let (p, c) = fold::choose(&d, &t).unwrap();
    assert!(p.schedule.is_none());
    assert_eq!(c.architecture, Architecture::Parallel);
    assert!(c.reason.contains("no target.clock_hz"), "{}", c.reason);
    // 100 MHz at the spec's sample rate: folded on one unit, far fewer DSP blocks.
    t.clock_hz = Some(100e6);
    let (f, c) = fold::choose(&d, &t).unwrap();
    let s = f.schedule.as_ref().expect("folded");
    assert_eq!(c.architecture, Architecture::Folded);
    assert_eq!(c.units, 1);
    let par = c
        .candidates
        .iter()
        .find(|x| x.architecture == Architecture::Parallel)
        .unwrap();
    assert!(c.dsp_blocks < par.dsp_blocks, "{c:?}");
    assert!(s.cycles <= c.clocks_available.unwrap());
    assert!(c.reason.contains("folded on 1 unit"), "{}", c.reason);
    // The device's planning fmax caps the schedule clock.
    t.device = Some(Device::Ice40);
    let (_, c) = fold::choose(&d, &t).unwrap();
    assert_eq!(
        c.schedule_clock_hz,
        Some(qforge_gen::cost::fmax::planning(Device::Ice40).hz)
    );
    t.device = None;
    // A clock just fast enough for 1 clock per sample: only the parallel datapath fits.
    t.clock_hz = Some(d.sample_rate_hz * 1.5);
    let (p, c) = fold::choose(&d, &t).unwrap();
    assert!(p.schedule.is_none(), "{c:?}");
    // Forced folded at that clock: impossible, and the error names the clock.
    t.architecture = ArchitectureRequest::Folded;
    let e = fold::choose(&d, &t).unwrap_err().to_string();
    assert!(e.contains("clock"), "{e}");
    // A clock slower than the sample rate is impossible whatever the architecture.
    t.architecture = ArchitectureRequest::Auto;
    t.clock_hz = Some(d.sample_rate_hz / 2.0);
    let e = fold::choose(&d, &t).unwrap_err().to_string();
    assert!(e.contains("slower than"), "{e}");
}

#[test]
fn the_dsp_limit_and_the_clock_together_choose_the_unit_count() {
    let (d, mut t) = parallel("h2_fusion_k1k2");
    let one = fold::fold(&d, 1);
    let c1 = one.schedule.as_ref().unwrap().cycles;
    // Half the clocks one unit needs: at least two units.
    t.clock_hz = Some(d.sample_rate_hz * (c1 / 2 + 1) as f64);
    let (f, c) = fold::choose(&d, &t).unwrap();
    assert_eq!(c.architecture, Architecture::Folded, "{c:?}");
    assert!(c.units >= 2, "{c:?}");
    assert!(f.clocks_per_sample <= c.clocks_available.unwrap());
    // ... and a DSP limit below what those units need makes it impossible (the parallel
    // datapath needs even more).
    t.dsp_blocks = Some((c.dsp_blocks - 1) as u32);
    let e = fold::choose(&d, &t).unwrap_err().to_string();
    assert!(e.contains("DSP"), "{e}");
}
