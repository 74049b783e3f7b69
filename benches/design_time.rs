//! Design time of `qforge design` (issue 14, "designs in seconds"): `cargo bench --bench
//! design_time`. Runs the release `qforge` binary on every shared example, the 20-state
//! bank, a 101-tap equiripple FIR, the issue-11 notch and FIR-as-tf cases, and the corpus
//! filters that used to take longest, and prints the CPU seconds (user + system of the
//! child, from `/proc/self/stat`) and wall seconds of each, with the DSP blocks it reports.
//!
//! `QFORGE_BENCH_BASELINE=/path/to/old/qforge` runs that binary on each spec too, in the
//! same run, and prints the ratio (the README's before/after table comes from one such run).
//! `QFORGE_BENCH_TIMEOUT` (seconds, default 600) stops a design that takes longer; it is
//! reported as `>T`. `QFORGE_BENCH_FILTER=a,b` keeps only specs whose name contains one of
//! the strings. Nothing is asserted: performance is measured, not tested.

use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::{Duration, Instant};

/// User + system CPU seconds of this process' waited-for children (`cutime + cstime`).
fn children_cpu() -> f64 {
    let s = std::fs::read_to_string("/proc/self/stat").expect("/proc/self/stat (Linux)");
    // Fields after the parenthesized command name; cutime and cstime are fields 16 and 17.
    let rest = &s[s.rfind(')').expect("stat format") + 2..];
    let f: Vec<&str> = rest.split_whitespace().collect();
    let ticks = |i: usize| f[i - 3].parse::<f64>().expect("stat field");
    // The kernel's USER_HZ is 100 on every Linux this runs on (sysconf(_SC_CLK_TCK)).
    (ticks(16) + ticks(17)) / 100.0
}

struct Run {
    cpu: f64,
    wall: f64,
    /// `None` when it timed out.
    dsp: Option<String>,
    ok: bool,
}

fn design(bin: &Path, spec: &Path, out: &Path, timeout: Duration) -> Run {
    let _ = std::fs::remove_dir_all(out);
    let c0 = children_cpu();
    let t0 = Instant::now();
    let mut child = Command::new("timeout")
        .arg("-s")
        .arg("KILL")
        .arg(format!("{}", timeout.as_secs()))
        .arg(bin)
        .arg("design")
        .arg(spec)
        .arg("--out")
        .arg(out)
        .arg("--quiet")
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::null())
        .spawn()
        .expect("timeout(1) and qforge run");
    let mut text = String::new();
    if let Some(mut so) = child.stdout.take() {
        use std::io::Read;
        let _ = so.read_to_string(&mut text);
    }
    let st = child.wait().expect("waits");
    let wall = t0.elapsed().as_secs_f64();
    let cpu = children_cpu() - c0;
    let dsp = text.lines().next().and_then(|l| {
        let i = l.find(" DSP blocks")?;
        let start = l[..i].rfind(' ')? + 1;
        Some(l[start..i].to_string())
    });
    Run {
        cpu,
        wall,
        ok: st.success(),
        dsp: if st.code().is_some_and(|c| c == 0 || c == 1) {
            dsp
        } else {
            None
        },
    }
}

fn cell(r: &Run, timeout: Duration) -> String {
    if r.dsp.is_none() && r.wall >= timeout.as_secs_f64() - 1.0 {
        format!(">{}", timeout.as_secs())
    } else {
        format!("{:.2}", r.cpu)
    }
}

fn main() {
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR"));
    let shared = root.join("../shared/spec/examples");
    let mut specs: Vec<PathBuf> = std::fs::read_dir(&shared)
        .map(|d| {
            d.filter_map(|e| e.ok().map(|e| e.path()))
                .filter(|p| p.extension().is_some_and(|e| e == "toml"))
                .collect()
        })
        .unwrap_or_default();
    specs.sort();
    for rel in [
        "tests/data/bank20.toml",
        "tests/data/fir101.toml",
        "gen/tests/data/numerics/notch10_tf.toml",
        "gen/tests/data/numerics/fir31_tf.toml",
        "tests/data/corpus/specs/f012_butter_o7_hp_tus_tf.toml",
        "tests/data/corpus/specs/f019_butter_o12_bs_d_sos.toml",
        "tests/data/corpus/specs/f065_cheby2_o4_bp_tus_tf.toml",
        "tests/data/corpus/specs/f075_ellip_o12_lp_zoh_tf.toml",
        "tests/data/corpus/specs/m001_ss5_1in3out_d.toml",
    ] {
        specs.push(root.join(rel));
    }
    if let Ok(f) = std::env::var("QFORGE_BENCH_FILTER") {
        let keys: Vec<&str> = f.split(',').filter(|k| !k.is_empty()).collect();
        specs.retain(|p| {
            let n = p.file_stem().unwrap_or_default().to_string_lossy();
            keys.iter().any(|k| n.contains(k))
        });
    }
    let timeout = Duration::from_secs(
        std::env::var("QFORGE_BENCH_TIMEOUT")
            .ok()
            .and_then(|v| v.parse().ok())
            .unwrap_or(600),
    );
    let bin = PathBuf::from(env!("CARGO_BIN_EXE_qforge"));
    let base = std::env::var_os("QFORGE_BENCH_BASELINE").map(PathBuf::from);
    let tmp = root.join("target/tmp/design-time-bench");
    std::fs::create_dir_all(&tmp).expect("target/tmp");
    if base.is_some() {
        println!(
            "| spec | before CPU s | after CPU s | after wall s | ratio | DSP before / after |"
        );
        println!("|---|---|---|---|---|---|");
    } else {
        println!("| spec | CPU s | wall s | DSP blocks |");
        println!("|---|---|---|---|");
    }
    for spec in &specs {
        let name = spec.file_stem().unwrap_or_default().to_string_lossy();
        let after = design(&bin, spec, &tmp.join(format!("{name}.after")), timeout);
        let dsp = |r: &Run| r.dsp.clone().unwrap_or_else(|| "-".into());
        let flag = if after.ok { "" } else { " (not met)" };
        match &base {
            Some(b) => {
                let before = design(b, spec, &tmp.join(format!("{name}.before")), timeout);
                println!(
                    "| {name} | {} | {}{flag} | {:.2} | {:.1}x | {} / {} |",
                    cell(&before, timeout),
                    cell(&after, timeout),
                    after.wall,
                    before.cpu / after.cpu.max(1e-3),
                    dsp(&before),
                    dsp(&after)
                );
            }
            None => println!(
                "| {name} | {}{flag} | {:.2} | {} |",
                cell(&after, timeout),
                after.wall,
                dsp(&after)
            ),
        }
    }
}
