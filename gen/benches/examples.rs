//! Design time and bit-true model speed on every bundled example and the 20-state test
//! filter: `cargo bench -p qforge-gen`. Prints one table; nothing is asserted (numbers go
//! into the issue notes and the README).

use qforge_gen::check::measure;
use qforge_gen::{flow, load_reference};
use qforge_model::Simulator;
use std::path::PathBuf;
use std::time::Instant;

fn main() {
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("..");
    let mut specs: Vec<PathBuf> = std::fs::read_dir(root.join("examples"))
        .expect("examples/")
        .map(|e| e.expect("entry").path())
        .filter(|p| p.extension().is_some_and(|e| e == "toml"))
        .collect();
    specs.sort();
    specs.push(root.join("tests/data/bank20.toml"));
    println!(
        "{:<22} {:>6} {:>10} {:>12} {:>14}  realization",
        "spec", "states", "design s", "DSP blocks", "model samp/s"
    );
    for path in specs {
        let (spec, reference) = load_reference(&path).expect("spec loads");
        let t = Instant::now();
        let o = flow::design(&spec, &reference, &mut |_, _, _| {}).expect("designs");
        let secs = t.elapsed().as_secs_f64();
        let d = &o.solution.design;
        let formats: Vec<_> = d.inputs.iter().map(|p| p.format).collect();
        let n = 1 << 20;
        let codes = measure::uniform_noise(&formats, n, 1);
        let mut sim = Simulator::new(d).expect("valid");
        let mut best = f64::INFINITY;
        for _ in 0..3 {
            sim.reset();
            let t = Instant::now();
            std::hint::black_box(sim.run(&codes).expect("runs"));
            best = best.min(t.elapsed().as_secs_f64());
        }
        println!(
            "{:<22} {:>6} {:>10.2} {:>12} {:>14.3e}  {}",
            spec.name,
            d.states.len(),
            secs,
            o.solution.cost.dsp_blocks,
            n as f64 / best,
            d.realization
        );
    }
}
