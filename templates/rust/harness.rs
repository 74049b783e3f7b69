{% for l in v.header_lines -%}
//! {{ l }}
{% endfor -%}
//!
//! Test harness of `{{ v.name }}` (not part of the module): for every pair of arguments
//! `<in.csv> <out.csv>`, runs `Filter::new()`, then `step` on every row of the input CSV
//! (raw codes; header = input port names, any order), and writes the output CSV (header =
//! output port names in spec order, decimal raw codes, LF line ends). `--bench N` runs N
//! samples of full-range noise and prints `samples_per_s <rate> checksum <sum>`.
//! Build: `rustc --edition 2021 -C opt-level=2 {{ v.name }}_harness.rs`.

#[allow(dead_code)]
#[path = "{{ v.name }}.rs"]
mod filter;

use filter::{Filter, Port, INPUT_MAX, INPUT_MIN, INPUT_NAMES, N_IN, N_OUT, OUTPUT_NAMES};
use std::fmt::Write as _;

fn run(in_path: &str, out_path: &str) -> Result<(), String> {
    let text =
        std::fs::read_to_string(in_path).map_err(|e| format!("{in_path}: cannot read: {e}"))?;
    let mut lines = text.lines();
    let header = lines
        .next()
        .ok_or_else(|| format!("{in_path}: no header"))?;
    let mut col_port: Vec<usize> = Vec::new();
    for tok in header.trim_end_matches('\r').split(',') {
        let tok = tok.trim();
        match INPUT_NAMES.iter().position(|n| *n == tok) {
            Some(p) if !col_port.contains(&p) => col_port.push(p),
            _ => return Err(format!("{in_path}: unknown or duplicate column `{tok}`")),
        }
    }
    if col_port.len() != N_IN {
        return Err(format!(
            "{in_path}: {} columns, expected {N_IN}",
            col_port.len()
        ));
    }
    let mut out = OUTPUT_NAMES.join(",");
    out.push('\n');
    let mut f = Filter::new();
    for (row, line) in lines.enumerate() {
        let line = line.trim_end_matches('\r');
        if line.is_empty() {
            continue;
        }
        let mut inputs: [Port; N_IN] = [0; N_IN];
        let toks: Vec<&str> = line.split(',').collect();
        if toks.len() != N_IN {
            return Err(format!(
                "{in_path}: row {}: {} values, expected {N_IN}",
                row + 2,
                toks.len()
            ));
        }
        for (k, t) in toks.iter().enumerate() {
            let p = col_port[k];
            match t.trim().parse::<i64>() {
                Ok(x) if (INPUT_MIN[p]..=INPUT_MAX[p]).contains(&x) => inputs[p] = x as Port,
                _ => {
                    return Err(format!(
                        "{in_path}: row {}, column {}: not a code of the port's format",
                        row + 2,
                        INPUT_NAMES[p]
                    ))
                }
            }
        }
        let y = f.step(&inputs);
        for (j, v) in y.iter().enumerate() {
            let sep = if j + 1 < N_OUT { "," } else { "\n" };
            let _ = write!(out, "{v}{sep}");
        }
    }
    std::fs::write(out_path, out).map_err(|e| format!("{out_path}: cannot write: {e}"))
}

/// Samples per second of `step` on `n` samples of full-range uniform noise (xorshift64*).
fn bench(n: u64) {
    const FRAMES: usize = 4096;
    let mut seed: u64 = 0x9e37_79b9_7f4a_7c15;
    let mut frames = vec![[0 as Port; N_IN]; FRAMES];
    for fr in frames.iter_mut() {
        for (k, x) in fr.iter_mut().enumerate() {
            seed ^= seed >> 12;
            seed ^= seed << 25;
            seed ^= seed >> 27;
            let r = seed.wrapping_mul(0x2545_f491_4f6c_dd1d);
            let span = (INPUT_MAX[k] as i128 - INPUT_MIN[k] as i128 + 1) as u128;
            *x = (INPUT_MIN[k] as i128 + (u128::from(r) % span) as i128) as Port;
        }
    }
    let mut f = Filter::new();
    let mut sum: i64 = 0;
    let t = std::time::Instant::now();
    for i in 0..n {
        let y = f.step(std::hint::black_box(&frames[(i as usize) % FRAMES]));
        sum = sum.wrapping_add(y[0] as i64);
    }
    let s = t.elapsed().as_secs_f64();
    println!("samples_per_s {} checksum {sum}", n as f64 / s.max(1e-9));
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    if args.len() == 3 && args[1] == "--bench" {
        match args[2].parse() {
            Ok(n) => return bench(n),
            Err(_) => {
                eprintln!("--bench: not a sample count: {}", args[2]);
                std::process::exit(2);
            }
        }
    }
    if args.len() < 3 || args.len() % 2 != 1 {
        eprintln!(
            "usage: {} <in.csv> <out.csv> [<in.csv> <out.csv> ...] | --bench N",
            args[0]
        );
        std::process::exit(2);
    }
    for pair in args[1..].chunks(2) {
        if let Err(e) = run(&pair[0], &pair[1]) {
            eprintln!("{e}");
            std::process::exit(1);
        }
    }
}
