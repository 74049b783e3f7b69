//! `qforge bench DIR --compare`: samples per second of the other executable forms of a
//! design, timed in the same run as the simulator and the compiled program: the emitted
//! Rust (built with `rustc -O`), the Verilator model of the emitted Verilog (parallel
//! designs; `verilator -O3`, one clock per sample, `eval()` on both edges) and, for the
//! benchmark design [`qforge_model::bench6`], the hand-written i64 loop. Each is given
//! full-range input codes and timed with its own clock; the outputs are checked equal to
//! the model elsewhere (`qforge verify`), not here.

use crate::error::{Error, Result};
use crate::tools::cosim::{run, tool};
use crate::util::scratch::scratch_dir;
use qforge_model::Design;
use std::process::Command;

/// One measured form.
#[derive(Debug, Clone)]
pub struct Throughput {
    /// What was timed, e.g. `emitted Rust (rustc -O)`.
    pub what: String,
    /// Samples per second; `None` when it could not be measured (`note` says why).
    pub samples_per_second: Option<f64>,
    /// Why not, or how.
    pub note: String,
}

/// Times every form that applies to `design` on `codes` (interleaved by sample; their count
/// sets the number of samples of the others).
pub fn compare(design: &Design, codes: &[i64]) -> Result<Vec<Throughput>> {
    let n = codes.len() / design.inputs.len().max(1);
    let mut out = Vec::new();
    out.push(match crate::tools::cosim::rust::bench(design, n as u64) {
        Ok(r) => Throughput {
            what: "emitted Rust (rustc -O)".into(),
            samples_per_second: Some(r),
            note: String::new(),
        },
        Err(e @ Error::Tool { .. }) => Throughput {
            what: "emitted Rust (rustc -O)".into(),
            samples_per_second: None,
            note: e.to_string(),
        },
        Err(e) => return Err(e),
    });
    out.push(verilator(design, n as u64)?);
    if design.to_json() == qforge_model::bench6::design().to_json() {
        let mut hand = qforge_model::bench6::Hand::new();
        let mut y = vec![0i64; n];
        let mut best = f64::INFINITY;
        for _ in 0..3 {
            hand.reset();
            let t = std::time::Instant::now();
            hand.run(std::hint::black_box(codes), &mut y);
            best = best.min(t.elapsed().as_secs_f64());
            std::hint::black_box(&y);
        }
        out.push(Throughput {
            what: "hand-written i64 loop".into(),
            samples_per_second: Some(n as f64 / best),
            note: String::new(),
        });
    }
    Ok(out)
}

/// The C++ driver of the Verilated module: reset, then one sample per clock with `en` high.
fn driver(design: &Design) -> String {
    let name = &design.name;
    let mut feed = String::new();
    for p in &design.inputs {
        let mask = if p.format.word >= 64 {
            "~0ull".to_string()
        } else {
            format!("((1ull << {}) - 1)", p.format.word)
        };
        feed.push_str(&format!(
            "        s ^= s >> 12; s ^= s << 25; s ^= s >> 27;\n        m->in_{} = (s * 0x2545f4914f6cdd1dull) & {mask};\n",
            p.name
        ));
    }
    let out0 = &design.outputs[0].name;
    format!(
        r#"// qforge bench --compare: throughput driver of the Verilated {name}.
#include "V{name}.h"
#include "verilated.h"
#include <chrono>
#include <cstdint>
#include <cstdio>
#include <cstdlib>

int main(int argc, char **argv) {{
    const uint64_t n = argc > 1 ? strtoull(argv[1], 0, 10) : 1000000;
    V{name} *m = new V{name};
    m->clk = 0; m->rst = 1; m->en = 0; m->eval();
    m->clk = 1; m->eval(); m->clk = 0; m->eval();
    m->rst = 0; m->en = 1;
    uint64_t s = 0x9e3779b97f4a7c15ull, sum = 0;
    const auto t0 = std::chrono::steady_clock::now();
    for (uint64_t i = 0; i < n; i++) {{
{feed}        m->clk = 1; m->eval();
        sum += (uint64_t)m->out_{out0};
        m->clk = 0; m->eval();
    }}
    const double sec = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    printf("samples_per_s %.6e checksum %llu\n", (double)n / sec, (unsigned long long)sum);
    m->final();
    delete m;
    return 0;
}}
"#
    )
}

fn verilator(design: &Design, n: u64) -> Result<Throughput> {
    let what = "Verilator (-O3)".to_string();
    let skip = |note: String| {
        Ok(Throughput {
            what: what.clone(),
            samples_per_second: None,
            note,
        })
    };
    if design.schedule.is_some() {
        return skip("folded design (several clocks per sample); time the parallel one".into());
    }
    if design
        .inputs
        .iter()
        .chain(&design.outputs)
        .any(|p| p.format.word > 64)
    {
        return skip("a port wider than 64 bits".into());
    }
    let v = match tool("verilator", "verilator") {
        Ok(v) => v,
        Err(e) => return skip(e.to_string()),
    };
    let tmp = scratch_dir("verilator-bench")?;
    let plan = crate::emit::plan::Plan::new(design)?;
    let header = crate::emit::Header::new(design, "qforge bench --compare");
    let files = crate::emit::verilog::emit_planned(design, &plan, &header)?;
    crate::emit::write(tmp.path(), &files)?;
    let module = tmp.path().join(format!("hdl/{}.v", design.name));
    let cpp = tmp.path().join("bench.cpp");
    std::fs::write(&cpp, driver(design)).map_err(|e| Error::io(&cpp, e))?;
    let obj = tmp.path().join("obj");
    run(
        Command::new(v)
            .current_dir(tmp.path())
            .args(["--cc", "--exe", "--build", "-O3", "-j", "2", "-Wno-fatal"])
            .arg("--top-module")
            .arg(&design.name)
            .arg("--Mdir")
            .arg(&obj)
            .args(["-CFLAGS", "-O2", "-o", "vbench"])
            .arg(&module)
            .arg(&cpp),
        "verilator (bench build)",
    )?;
    let text = run(
        Command::new(obj.join("vbench")).arg(n.to_string()),
        "verilator bench",
    )?;
    let r = text.split_whitespace().nth(1).and_then(|t| t.parse().ok());
    Ok(Throughput {
        what,
        samples_per_second: r,
        note: if r.is_some() {
            String::new()
        } else {
            format!("unexpected output: {text}")
        },
    })
}
