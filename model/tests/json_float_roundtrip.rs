//! design.json keeps every double exactly: serde_json's default float parser is best-effort
//! (it may land one ulp off), so the model enables its `float_roundtrip` feature. A
//! coefficient value of a fuzzed design (`-0.9999999999996543`) came back one ulp off and
//! the design.json did not round-trip (found by the design_flow fuzz target).

#[test]
fn doubles_round_trip_through_json() {
    let mut x: u64 = 0x9e37_79b9_7f4a_7c15;
    let mut values = vec![
        -0.9999999999996543f64,
        1e-300,
        5e-324,
        f64::MAX,
        0.1,
        1.0 / 3.0,
    ];
    for _ in 0..20_000 {
        x ^= x << 13;
        x ^= x >> 7;
        x ^= x << 17;
        let v = f64::from_bits(x);
        if v.is_finite() {
            values.push(v);
        }
        // Values near 1, where most coefficients live.
        values.push(1.0 - (x >> 11) as f64 * f64::EPSILON / (1u64 << 53) as f64 * 4096.0);
    }
    for v in values {
        let text = serde_json::to_string(&v).unwrap();
        let back: f64 = serde_json::from_str(&text).unwrap();
        assert_eq!(back.to_bits(), v.to_bits(), "{v:e} -> {text} -> {back:e}");
    }
}
