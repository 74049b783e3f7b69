//! The bit-true simulator, the compiled program and the emitted Rust backend against a
//! hand-written i64 loop specialized to the same 6-state, 2-input design
//! ([`qforge_model::bench6`]), in one run: prints samples/s of each and their ratios to the
//! hand-written loop, for 2^14..2^20 samples (linear scaling).
//! Run: `cargo bench -p qforge-model`.
//!
//! It also writes the design to `target/bench6/design.json`, for
//! `qforge bench target/bench6 --compare`.
//!
//! A second table times [`CompiledBank`], many independent channels of the design processed
//! together, in channel-samples per second: a different layout from the single-channel
//! loops above (shown beside the hand loop only as a reference, never as its ratio).
//!
//! Targets: simulator >= 0.5x (issue: fixed-point core), compiled >= 0.9x, emitted Rust at
//! least 1x (issue 14). `emitted/bench6.rs` is `qforge`'s Rust backend output for the design,
//! kept fresh by the `qforge-gen` test `emit::rust::tests::bench6_emitted_is_fresh`.

use qforge_model::bench6::{design, Hand, M};
use qforge_model::{CompiledBank, Simulator};
use std::hint::black_box;
use std::time::Instant;

fn inputs(n: usize) -> Vec<i64> {
    let mut s: u64 = 12345;
    (0..n * M)
        .map(|_| {
            s = s
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            ((s >> 48) as i64) - 32768
        })
        .collect()
}

fn best_of<F: FnMut()>(reps: usize, mut f: F) -> f64 {
    let mut best = f64::INFINITY;
    for _ in 0..reps {
        let t = Instant::now();
        f();
        best = best.min(t.elapsed().as_secs_f64());
    }
    best
}

// `feature = "fixed"` is the emitted module's opt-in; this crate does not declare it.
#[allow(dead_code, unexpected_cfgs)]
#[path = "emitted/bench6.rs"]
mod emitted;

/// The emitted module on the same interleaved i64 frames as the others.
fn run_emitted(f: &mut emitted::Filter, u: &[i64], y: &mut [i64]) {
    for (uk, yk) in u.chunks_exact(M).zip(y.iter_mut()) {
        *yk = i64::from(f.step(&[uk[0] as i32, uk[1] as i32])[0]);
    }
}

fn main() {
    let d = design();
    // The design as a folder for `qforge bench target/bench6 --compare`, which times the
    // hand-written loop beside the others only for this design.
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../target/bench6");
    if std::fs::create_dir_all(&dir).is_ok() {
        let _ = std::fs::write(dir.join("design.json"), d.to_json());
    }
    println!("bit-true simulator, compiled program and emitted Rust vs hand-written i64 loop, 6 states, 2 inputs (best of 5)");
    let compiled = d.compile().unwrap();
    println!("compiled program: {}", compiled.describe().join("; "));
    println!(
        "{:>9} {:>14} {:>14} {:>14} {:>14} {:>9} {:>9} {:>9}",
        "samples",
        "sim samples/s",
        "comp samples/s",
        "rust samples/s",
        "hand samples/s",
        "sim/hand",
        "comp/hand",
        "rust/hand"
    );
    for log2 in [14u32, 16, 18, 20] {
        let n = 1usize << log2;
        let u = inputs(n);
        let mut sim = Simulator::new(&d).unwrap();
        let mut hand = Hand::new();
        let mut rust = emitted::Filter::new();
        // All compute the same thing, bit for bit.
        let mut comp = compiled.clone();
        let y_model = sim.run(&u).unwrap();
        let mut y_hand = vec![0i64; n];
        hand.run(&u, &mut y_hand);
        assert_eq!(
            y_model, y_hand,
            "the hand-written loop and the model disagree"
        );
        let mut y_comp = vec![0i64; n];
        comp.process(&u, &mut y_comp).unwrap();
        assert_eq!(
            y_comp, y_model,
            "the compiled program and the model disagree"
        );
        let mut y_rust = vec![0i64; n];
        run_emitted(&mut rust, &u, &mut y_rust);
        assert_eq!(y_rust, y_model, "the emitted Rust and the model disagree");
        let t_model = best_of(5, || {
            sim.reset();
            black_box(sim.run(black_box(&u)).unwrap());
        });
        let t_comp = best_of(5, || {
            comp.reset();
            comp.process(black_box(&u), black_box(&mut y_comp)).unwrap();
        });
        let t_rust = best_of(5, || {
            rust.reset();
            run_emitted(&mut rust, black_box(&u), black_box(&mut y_rust));
        });
        let t_hand = best_of(5, || {
            hand.reset();
            hand.run(black_box(&u), black_box(&mut y_hand));
        });
        println!(
            "{:>9} {:>14.3e} {:>14.3e} {:>14.3e} {:>14.3e} {:>9.3} {:>9.3} {:>9.3}",
            n,
            n as f64 / t_model,
            n as f64 / t_comp,
            n as f64 / t_rust,
            n as f64 / t_hand,
            t_hand / t_model,
            t_hand / t_comp,
            t_hand / t_rust
        );
    }
    // Many channels of one design: channel-samples/s, the same total work per row.
    const CHANNELS: usize = 64;
    println!(
        "CompiledBank, {CHANNELS} channels (channel-minor frames): channel-samples/s (best of 5)"
    );
    println!(
        "{:>9} {:>16} {:>16}",
        "samples", "bank ch-samples/s", "hand samples/s"
    );
    for log2 in [14u32, 16, 18, 20] {
        let n = 1usize << log2;
        let per = n / CHANNELS;
        let u = inputs(n); // (sample, input, channel) order: `per` samples of each channel
        let mut bank = CompiledBank::new(&d, CHANNELS).unwrap();
        let mut y_bank = vec![0i64; n];
        bank.process(&u, &mut y_bank).unwrap();
        // Channel 0 against the simulator on its own samples.
        let u0: Vec<i64> = (0..per)
            .flat_map(|k| (0..M).map(move |i| (k, i)))
            .map(|(k, i)| u[(k * M + i) * CHANNELS])
            .collect();
        let want = Simulator::new(&d).unwrap().run(&u0).unwrap();
        let got: Vec<i64> = (0..per).map(|k| y_bank[k * CHANNELS]).collect();
        assert_eq!(got, want, "the bank's channel 0 and the model disagree");
        let mut hand = Hand::new();
        let u_hand = inputs(n);
        let mut y_hand = vec![0i64; n];
        let t_bank = best_of(5, || {
            bank.reset();
            bank.process(black_box(&u), black_box(&mut y_bank)).unwrap();
        });
        let t_hand = best_of(5, || {
            hand.reset();
            hand.run(black_box(&u_hand), black_box(&mut y_hand));
        });
        println!(
            "{:>9} {:>16.3e} {:>16.3e}",
            n,
            n as f64 / t_bank,
            n as f64 / t_hand
        );
    }
}
