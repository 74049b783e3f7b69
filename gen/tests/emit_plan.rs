//! The emit plan's quantizer against the model: every backend renders
//! [`QuantPlan`] (its shift caps, its exact widths, the saturation comparisons it leaves
//! out), so the plan itself is checked against `qforge_model::quantize` on random
//! accumulators, formats, roundings and overflow modes (fixed seed).

use proptest::prelude::*;
use qforge_gen::emit::plan::{Fit, OverflowPlan, QuantPlan, QuantStep};
use qforge_model::{quantize, Format, Overflow, Rounding};

/// The low `word` bits of `v` as a code of `tf` (sign-extended when signed).
fn low_bits(v: i128, tf: Format) -> i128 {
    let m = (1i128 << tf.word) - 1;
    let u = v & m;
    if tf.signed && u >> (tf.word - 1) == 1 {
        u - (1i128 << tf.word)
    } else {
        u
    }
}

/// What hardware built from the plan computes: the planned shift, then the fit (low
/// bits) with only the planned comparisons.
fn run_plan(q: &QuantPlan, tf: Format, x: i128) -> i128 {
    let v = match q.step {
        QuantStep::Right { by, half } => (x + half.unwrap_or(0)) >> by,
        QuantStep::Left { by, .. } => x << by,
        QuantStep::Exact => x,
    };
    let lim = 1i128 << (q.width - 1);
    assert!(
        (-lim..lim).contains(&v),
        "{v} does not fit the planned {} bits",
        q.width
    );
    match q.overflow {
        OverflowPlan::Wrap => low_bits(v, tf),
        OverflowPlan::Saturate {
            max,
            min,
            check_max,
            check_min,
            ..
        } => {
            if check_max && v > max {
                max
            } else if check_min && v < min {
                min
            } else {
                low_bits(v, tf)
            }
        }
    }
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 4000, rng_seed: proptest::test_runner::RngSeed::Fixed(13), max_global_rejects: 100_000, ..ProptestConfig::default() })]

    /// The planned quantizer (its shift caps, its exact widths, the comparisons it
    /// leaves out) equals the model's `quantize` on every value the accumulator holds.
    #[test]
    fn planned_quantizer_matches_the_model(
        aw in 2u32..40,
        acc_frac in -12i32..40,
        signed in any::<bool>(),
        word in 1u32..40,
        frac in -12i32..40,
        nearest in any::<bool>(),
        saturate in any::<bool>(),
        pick in any::<u64>(),
    ) {
        let tf = Format::new(signed, word, frac).unwrap();
        let r = if nearest { Rounding::Nearest } else { Rounding::Floor };
        let o = if saturate { Overflow::Saturate } else { Overflow::Wrap };
        let q = QuantPlan::new(aw, acc_frac, tf, r, o);
        let half = match q.step {
            QuantStep::Right { half: Some(h), .. } => h,
            _ => 0,
        };
        let (lo, hi) = (-(1i128 << (aw - 1)), (1i128 << (aw - 1)) - 1 - half);
        prop_assume!(lo <= hi);
        let span = (hi - lo + 1) as u128;
        for k in 0..8u64 {
            let x = match k {
                0 => lo,
                1 => hi,
                2 => 0i128.clamp(lo, hi),
                _ => lo + (u128::from(pick.wrapping_mul(k + 1).rotate_left(k as u32 * 7)) % span) as i128,
            };
            let want = quantize(x, acc_frac, tf, r, o).raw;
            prop_assert_eq!(run_plan(&q, tf, x), want, "x = {}, plan {:?}", x, q);
        }
    }
}

#[test]
fn left_shift_is_capped_at_word_plus_one_and_limits_follow_the_width() {
    let tf = Format::new(true, 8, 20).unwrap();
    let q = QuantPlan::new(10, 0, tf, Rounding::Floor, Overflow::Saturate);
    assert_eq!(q.step, QuantStep::Left { by: 9, exact: 20 });
    assert_eq!(q.width, 19);
    assert!(matches!(
        q.overflow,
        OverflowPlan::Saturate {
            check_max: true,
            check_min: true,
            pre_shift: Some((0, 0)),
            ..
        }
    ));
    // A 6-bit value in a signed 8-bit target can reach neither limit.
    let q = QuantPlan::new(
        6,
        3,
        Format::new(true, 8, 3).unwrap(),
        Rounding::Floor,
        Overflow::Saturate,
    );
    assert_eq!(q.fit, Fit::Extend { from: 6, to: 8 });
    assert!(matches!(
        q.overflow,
        OverflowPlan::Saturate {
            check_max: false,
            check_min: false,
            ..
        }
    ));
}
