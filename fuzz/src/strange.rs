//! Valid-but-strange specs from fuzzer bytes, built with `arbitrary` (each byte string is
//! one spec; a mutated byte string is a nearby spec): extreme sample rates, formats at the
//! limits of the IR (1 to 64 bits, fraction bits far outside the word), poles on and
//! outside the unit circle and within 1e-9 of z = 1, huge and tiny coefficients, no ports
//! and long port lists, every filter type, rounding, overflow and architecture.
//! The shape is always a spec (the keys and types of docs/SCHEMA.md); the values are what
//! a user might bring, or worse.

use arbitrary::{Result, Unstructured};
use toml::{Table, Value};

/// A spec's text and whether it is JSON (else TOML). Bytes that run out give the
/// smallest choices (`arbitrary` reads zeros), so every input makes a spec.
pub fn spec_from_bytes(b: &[u8]) -> (String, bool) {
    let mut u = Unstructured::new(b);
    let json = u.arbitrary::<bool>().unwrap_or(false);
    let table = spec(&mut u).unwrap_or_default();
    let text = if json {
        serde_json::to_string_pretty(&table).unwrap_or_default()
    } else {
        toml::to_string(&table).unwrap_or_default()
    };
    (text, json)
}

const RATES: &[f64] = &[
    1000.0,
    1e5,
    5e5,
    1e-300,
    5e-324,
    1e300,
    1.7976931348623157e308,
    1e-3,
    1.0,
    3.0,
    1e12,
    4e9,
];

/// A number from a list of the usual and the extreme, or any f64.
fn number(u: &mut Unstructured, usual: f64) -> Result<f64> {
    Ok(match u.int_in_range(0u8..=15)? {
        0..=7 => usual * (1.0 + 0.5 * (u.int_in_range(-100i32..=100)? as f64 / 100.0)),
        8 => *u.choose(&[1e300, -1e300, 1e-300, 5e-324, 0.0, -0.0, 1e15, -1e15])?,
        9 => usual * 10f64.powi(u.int_in_range(-40i32..=40)?),
        10 => {
            let x = u.arbitrary::<f64>()?;
            if x.is_finite() {
                x
            } else {
                usual
            }
        }
        _ => usual,
    })
}

fn format(u: &mut Unstructured) -> Result<String> {
    let signed = u.ratio(7u8, 8u8)?;
    let word = match u.int_in_range(0u8..=15)? {
        0 => *u.choose(&[0u32, 1, 2, 63, 64, 65, 128, 4294967295])?,
        1 => *u.choose(&[2u32, 3, 48, 62, 63, 64])?,
        _ => u.int_in_range(2u32..=32)?,
    };
    let frac: i64 = match u.int_in_range(0u8..=15)? {
        0 => *u.choose(&[-2147483648i64, -200, -64, 0, 64, 200, 2147483647])?,
        1 => word as i64 + u.int_in_range(0i64..=40)?,
        2 => -(u.int_in_range(0i64..=40)?),
        _ => word as i64 - 1 - u.int_in_range(0i64..=4)?,
    };
    Ok(format!("{}{word}.{frac}", if signed { "s" } else { "u" }))
}

fn name(u: &mut Unstructured, base: &str, i: usize) -> Result<String> {
    Ok(match u.int_in_range(0u8..=63)? {
        0 => (*u.choose(&[
            "", "module", "in__a", "x y", "é", "_a", "a_", "entity", "9a",
        ])?)
        .to_string(),
        1 => format!("{base}{}", "x".repeat(u.int_in_range(40usize..=300)?)),
        2 => format!("{base}{i}_{}", "q".repeat(40)),
        _ => format!("{base}{i}"),
    })
}

/// `n` ports (every input has a format; an output only sometimes).
fn ports(u: &mut Unstructured, base: &str, n: usize, with_format: bool) -> Result<Vec<Value>> {
    let mut v = Vec::with_capacity(n);
    for i in 0..n {
        let mut t = Table::new();
        t.insert("name".into(), Value::String(name(u, base, i)?));
        if with_format || u.ratio(1u8, 3u8)? {
            t.insert("format".into(), Value::String(format(u)?));
        }
        v.push(Value::Table(t));
    }
    Ok(v)
}

/// A port count for a multi-input (or multi-output) filter: none, a few, or many.
fn port_count(u: &mut Unstructured) -> Result<usize> {
    Ok(match u.int_in_range(0u8..=31)? {
        0 => 0,
        1 => u.int_in_range(4usize..=40)?,
        2 => 200,
        _ => u.int_in_range(1usize..=3)?,
    })
}

fn arr(v: Vec<f64>) -> Value {
    Value::Array(v.into_iter().map(Value::Float).collect())
}

fn mat(rows: Vec<Vec<f64>>) -> Value {
    Value::Array(rows.into_iter().map(arr).collect())
}

/// A pole radius: inside, on, just inside (1 - 1e-9) or outside the unit circle.
fn radius(u: &mut Unstructured) -> Result<f64> {
    Ok(match u.int_in_range(0u8..=23)? {
        0 => 1.0,
        1 => 1.0 - 1e-9,
        2 => 1.0 + 1e-6,
        3 => 0.0,
        4 => 1e-12,
        5 => u.int_in_range(101u32..=400)? as f64 / 100.0,
        6 => 1.0 - 1e-6,
        7 => 0.999,
        _ => u.int_in_range(5u32..=98)? as f64 / 100.0,
    })
}

/// A filter of type `kind` (0, 1 state space, 2 tf, 3 zpk, 4 sos, 5 fir, 6 kalman) with
/// `n_in` inputs and `n_out` outputs (state space).
fn filter(u: &mut Unstructured, kind: u8, n_in: usize, n_out: usize) -> Result<Table> {
    let mut f = Table::new();
    let order = u.int_in_range(0usize..=5)?;
    // Continuous where the type allows it (tustin not for a Kalman plant), now and then
    // where it does not.
    let continuous = u.ratio(1u8, 5u8)? && (kind <= 3 || kind == 6 || u.ratio(1u8, 8u8)?);
    if continuous {
        f.insert("time".into(), Value::String("continuous".into()));
        let d = if kind == 6 {
            "zoh"
        } else {
            *u.choose(&["zoh", "tustin"])?
        };
        f.insert("discretization".into(), Value::String(d.into()));
    }
    let pole = |u: &mut Unstructured| -> Result<f64> {
        let r = radius(u)?;
        let s = if u.arbitrary::<bool>()? { 1.0 } else { -1.0 };
        Ok(if continuous {
            -1e3 * (1.0 - r) * 1e2
        } else {
            s * r
        })
    };
    match kind {
        0 | 1 => {
            f.insert("type".into(), Value::String("state_space".into()));
            let n = order.max(usize::from(kind == 0));
            let mut a = vec![vec![0.0; n]; n];
            for (i, row) in a.iter_mut().enumerate() {
                row[i] = pole(u)?;
                if i + 1 < n && u.ratio(1u8, 3u8)? {
                    row[i + 1] = number(u, 0.3)?;
                }
            }
            f.insert("a".into(), mat(a));
            let b = (0..n)
                .map(|_| (0..n_in).map(|_| number(u, 0.5)).collect())
                .collect::<Result<Vec<Vec<f64>>>>()?;
            f.insert("b".into(), mat(b));
            let c = (0..n_out)
                .map(|_| (0..n).map(|_| number(u, 0.5)).collect())
                .collect::<Result<Vec<Vec<f64>>>>()?;
            f.insert("c".into(), mat(c));
            if u.arbitrary::<bool>()? {
                let d = (0..n_out)
                    .map(|_| (0..n_in).map(|_| number(u, 0.2)).collect())
                    .collect::<Result<Vec<Vec<f64>>>>()?;
                f.insert("d".into(), mat(d));
            }
        }
        2 => {
            f.insert("type".into(), Value::String("transfer_function".into()));
            // den = prod (z - p_k) with real poles, num random of at most that length.
            let mut den = vec![1.0];
            for _ in 0..order {
                let p = pole(u)?;
                let mut next = vec![0.0; den.len() + 1];
                for (i, c) in den.iter().enumerate() {
                    next[i] += c;
                    next[i + 1] -= c * p;
                }
                den = next;
            }
            let nlen = u.int_in_range(1usize..=den.len() + 1)?;
            let num = (0..nlen)
                .map(|_| number(u, 0.1))
                .collect::<Result<Vec<_>>>()?;
            f.insert("num".into(), arr(num));
            f.insert("den".into(), arr(den));
        }
        3 => {
            f.insert("type".into(), Value::String("zpk".into()));
            let mut poles = Vec::new();
            let mut k = 0;
            while k < order {
                let r = radius(u)?;
                if k + 1 < order && u.arbitrary::<bool>()? {
                    let w = u.int_in_range(0u32..=314)? as f64 / 100.0;
                    let (re, im) = if continuous {
                        (-1e3 * (1.0 - r).abs() - 1.0, 1e3 * w)
                    } else {
                        (r * w.cos(), r * w.sin())
                    };
                    poles.push(arr(vec![re, im]));
                    poles.push(arr(vec![re, -im]));
                    k += 2;
                } else {
                    poles.push(arr(vec![pole(u)?, 0.0]));
                    k += 1;
                }
            }
            let nz = u.int_in_range(0usize..=order)?;
            let zeros = (0..nz)
                .map(|_| Ok(arr(vec![number(u, -1.0)?, 0.0])))
                .collect::<Result<Vec<_>>>()?;
            f.insert("zeros".into(), Value::Array(zeros));
            f.insert("poles".into(), Value::Array(poles));
            f.insert("gain".into(), Value::Float(number(u, 0.1)?));
        }
        4 => {
            f.insert("type".into(), Value::String("sos".into()));
            let n = order.div_ceil(2).max(1);
            let mut sections = Vec::new();
            for _ in 0..n {
                let r = radius(u)?;
                let w = u.int_in_range(0u32..=314)? as f64 / 100.0;
                sections.push(vec![
                    number(u, 0.1)?,
                    number(u, 0.2)?,
                    number(u, 0.1)?,
                    if u.ratio(1u8, 20u8)? { 0.0 } else { 1.0 },
                    -2.0 * r * w.cos(),
                    r * r,
                ]);
            }
            f.insert("sections".into(), mat(sections));
        }
        5 => {
            f.insert("type".into(), Value::String("fir".into()));
            let n = match u.int_in_range(0u8..=7)? {
                0 => 0,
                1 => u.int_in_range(60usize..=300)?,
                _ => u.int_in_range(1usize..=16)?,
            };
            let taps = (0..n).map(|_| number(u, 0.1)).collect::<Result<Vec<_>>>()?;
            f.insert("taps".into(), arr(taps));
        }
        _ => {
            f.insert("type".into(), Value::String("kalman".into()));
            let n = order.max(1);
            let a = (0..n)
                .map(|i| {
                    (0..n)
                        .map(|j| if i == j { pole(u) } else { Ok(0.0) })
                        .collect()
                })
                .collect::<Result<Vec<Vec<f64>>>>()?;
            f.insert("a".into(), mat(a));
            let b = (0..n)
                .map(|_| Ok(vec![number(u, 0.5)?]))
                .collect::<Result<Vec<_>>>()?;
            f.insert("b".into(), mat(b));
            let c = vec![(0..n).map(|_| number(u, 1.0)).collect::<Result<Vec<_>>>()?];
            f.insert("c".into(), mat(c));
            f.insert("q".into(), Value::Float(number(u, 0.1)?));
            f.insert("r".into(), Value::Float(number(u, 0.1)?));
        }
    }
    Ok(f)
}

fn spec(u: &mut Unstructured) -> Result<Table> {
    let mut t = Table::new();
    t.insert("version".into(), Value::Integer(1));
    t.insert("name".into(), Value::String(name(u, "strange", 0)?));
    let rate = if u.ratio(1u8, 4u8)? {
        *u.choose(RATES)?
    } else {
        1000.0
    };
    t.insert("sample_rate_hz".into(), Value::Float(rate));
    let kind = u.int_in_range(0u8..=6)?;
    // SISO types get one input and one output, now and then not; a Kalman filter the plant
    // input and the measurement; a state space any count.
    let (n_in, n_out) = match kind {
        0 | 1 => (port_count(u)?, port_count(u)?),
        6 => (2, 1),
        _ if u.ratio(1u8, 16u8)? => (port_count(u)?, port_count(u)?),
        _ => (1, 1),
    };
    let inputs = ports(u, "u", n_in, true)?;
    let outputs = ports(u, "y", n_out, false)?;
    let f = filter(u, kind, n_in.max(1), n_out.max(1))?;
    t.insert("input".into(), Value::Array(inputs));
    t.insert("output".into(), Value::Array(outputs));
    t.insert("filter".into(), Value::Table(f));
    let mut b = Table::new();
    b.insert(
        "output_error_rms".into(),
        Value::Float(number(u, 1e-3)?.abs()),
    );
    if u.ratio(1u8, 4u8)? {
        let o = *u.choose(&["never", "saturate", "saturate_internal"])?;
        b.insert("overflow".into(), Value::String(o.into()));
        if o == "saturate_internal" {
            b.insert("overflow_sigma".into(), Value::Float(number(u, 4.5)?));
        }
    }
    if u.ratio(1u8, 6u8)? {
        b.insert("output_error_max".into(), Value::Float(number(u, 1e-2)?));
    }
    if u.ratio(1u8, 6u8)? {
        b.insert("pole_radius_max".into(), Value::Float(radius(u)?));
    }
    t.insert("budget".into(), Value::Table(b));
    if u.arbitrary::<bool>()? {
        let mut g = Table::new();
        g.insert(
            "rounding".into(),
            Value::String((*u.choose(&["nearest", "floor"])?).into()),
        );
        if u.arbitrary::<bool>()? {
            g.insert(
                "clock_hz".into(),
                Value::Float(*u.choose(&[1e8, 1e3, 1e15, 1.0])?),
            );
            g.insert(
                "architecture".into(),
                Value::String((*u.choose(&["auto", "parallel", "folded"])?).into()),
            );
        }
        if u.ratio(1u8, 4u8)? {
            g.insert(
                "dsp_blocks".into(),
                Value::Integer(u.int_in_range(0i64..=4)?),
            );
        }
        if u.ratio(1u8, 4u8)? {
            g.insert(
                "device".into(),
                Value::String((*u.choose(&["ice40", "xilinx7"])?).into()),
            );
        }
        t.insert("target".into(), Value::Table(g));
    }
    Ok(t)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_byte_string_makes_a_spec_and_most_are_valid_toml_and_json() {
        let mut r = crate::engine::Rng::new(3);
        let (mut toml_n, mut json_n) = (0, 0);
        for i in 0..400 {
            let b = r.bytes(64 << (i % 5));
            let (text, json) = spec_from_bytes(&b);
            assert!(text.contains("version"), "{text}");
            if json {
                json_n += 1;
                serde_json::from_str::<serde_json::Value>(&text).unwrap();
            } else {
                toml_n += 1;
                text.parse::<toml::Table>().unwrap();
            }
        }
        assert!(toml_n > 100 && json_n > 100, "{toml_n} {json_n}");
    }
}
