//! The compiled bit-true program against the reference simulator on every shared example,
//! parallel and folded (the README's flags), `==` sample for sample: one channel in frames
//! of uneven lengths and a bank of channels with different inputs each. Inputs are
//! full-range codes with a quarter of them at the ports' extremes, so that saturating sums
//! saturate. The random-design property test is `model/tests/compiled_vs_simulator.rs`.

mod common;
use common::*;
use qforge_model::{CompiledBank, Design, Simulator};

/// `n` samples of `d`'s inputs, interleaved by sample (xorshift; fixed seed).
fn inputs(d: &Design, n: usize, seed: u64) -> Vec<i64> {
    let mut s = seed | 1;
    let mut next = move || {
        s ^= s << 13;
        s ^= s >> 7;
        s ^= s << 17;
        s
    };
    let mut v = Vec::with_capacity(n * d.inputs.len());
    for _ in 0..n {
        for p in &d.inputs {
            let (lo, hi) = (p.format.min_raw(), p.format.max_raw());
            let r = next();
            v.push(match r % 8 {
                0 => lo as i64,
                1 => hi as i64,
                _ => (lo + (next() as u128 % (hi - lo + 1) as u128) as i128) as i64,
            });
        }
    }
    v
}

fn check(name: &str, flags: &[&str]) -> (usize, u64) {
    let folder = cached_design(&example_spec(name), flags);
    let d = Design::load(&folder.join("design.json"))
        .unwrap_or_else(|e| panic!("{name} {flags:?}: {e}"));
    let (ni, no) = (d.inputs.len(), d.outputs.len());
    let n = 3000;
    let u = inputs(&d, n, 0x5eed ^ name.len() as u64);
    let mut sim = Simulator::new(&d).unwrap();
    let want = sim.run(&u).unwrap();
    let overflows = sim.stats().total_overflows();
    let mut c = d.compile().unwrap();
    // Frames of 1, 2, 3, ... samples: the state carries over between calls.
    let mut got = vec![0i64; n * no];
    let (mut k, mut len) = (0, 1);
    while k < n {
        let m = len.min(n - k);
        c.process(&u[k * ni..(k + m) * ni], &mut got[k * no..(k + m) * no])
            .unwrap();
        k += m;
        len += 1;
    }
    assert!(got == want, "{name} {flags:?}: compiled != simulator");
    assert_eq!(c.state(), sim.state(), "{name} {flags:?}: final state");
    // A bank of 5 channels, channel ch fed the codes of seed + ch.
    let channels = 5;
    let per: Vec<Vec<i64>> = (0..channels)
        .map(|ch| inputs(&d, n, 77 + ch as u64))
        .collect();
    let mut bank_in = vec![0i64; n * ni * channels];
    for (ch, u) in per.iter().enumerate() {
        for (j, &x) in u.iter().enumerate() {
            bank_in[j * channels + ch] = x;
        }
    }
    let mut bank = CompiledBank::new(&d, channels).unwrap();
    let mut bank_out = vec![0i64; n * no * channels];
    bank.process(&bank_in, &mut bank_out).unwrap();
    for (ch, u) in per.iter().enumerate() {
        let want = Simulator::new(&d).unwrap().run(u).unwrap();
        let got: Vec<i64> = (0..n * no).map(|j| bank_out[j * channels + ch]).collect();
        assert!(
            got == want,
            "{name} {flags:?}: bank channel {ch} != simulator"
        );
    }
    eprintln!(
        "{name} {flags:?}: {n} samples equal, {overflows} overflow events; compiled: {}",
        c.describe().join("; ")
    );
    (n, overflows)
}

#[test]
fn compiled_matches_simulator_on_every_shared_example() {
    let mut checked = 0;
    for name in SHARED {
        for flags in [&[][..], &FOLDED[..]] {
            checked += check(name, flags).0;
        }
    }
    assert_eq!(checked, 2 * SHARED.len() * 3000);
}
