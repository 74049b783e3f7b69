//! `qforge explore`: on every shared example the optimized designs are never costlier than
//! the uniform baselines at the same budget; shards merge into the unsharded sweep byte for
//! byte; the worker count does not change a byte.

mod common;
use common::*;
use std::path::Path;

/// Rows of `pareto.csv` as (header -> value) maps.
fn pareto(dir: &Path) -> Vec<std::collections::HashMap<String, String>> {
    let text = std::fs::read_to_string(dir.join("pareto.csv")).unwrap();
    let mut lines = text.lines();
    let header: Vec<String> = lines.next().unwrap().split(',').map(String::from).collect();
    lines
        .map(|l| {
            // The `infeasible` column is last and may hold commas (quoted).
            let v: Vec<String> = l.splitn(header.len(), ',').map(String::from).collect();
            header.iter().cloned().zip(v).collect()
        })
        .collect()
}

fn run_ok(args: &[&str]) {
    let o = qforge(args);
    assert!(
        o.status.success(),
        "qforge {args:?}: exit {:?}\n{}\n{}",
        o.status.code(),
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    );
}

fn key(r: &std::collections::HashMap<String, String>) -> (u64, u64, u64) {
    let u = |k: &str| {
        r[k].parse::<u64>()
            .unwrap_or_else(|_| panic!("{k} in {r:?}"))
    };
    (
        u("dsp_blocks"),
        u("adder_register_bits"),
        u("coefficient_bits"),
    )
}

/// The shared examples (the thesis filters with independent references). The project's
/// own further examples (fusion designs, a 66-state FIR) are designed in their own tests;
/// sweeping them here would only lengthen CI.
fn examples() -> Vec<String> {
    assert_eq!(example_names(), SHARED.to_vec());
    SHARED.map(String::from).to_vec()
}

#[test]
fn optimized_is_never_above_uniform_on_every_example() {
    let dir = tempdir();
    for name in examples() {
        let spec = root().join("examples").join(format!("{name}.toml"));
        let out = dir.path().join(&name);
        // The 8-state sensor models are the slow ones (the sensitivity table analyses every
        // coefficient twice): 3 points there keep the tier inside the CI budget.
        let points: usize = if name.starts_with("sensor_") { 3 } else { 5 };
        let points_arg = points.to_string();
        let t = std::time::Instant::now();
        run_ok(&[
            "explore",
            spec.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
            "--points",
            &points_arg,
            "--quiet",
        ]);
        let rows = pareto(&out);
        assert_eq!(rows.len(), 2 * points, "{name}: two rows per point");
        for f in ["pareto.svg", "sensitivity.csv", "sweep.json"] {
            assert!(out.join(f).is_file(), "{name}: {f} missing");
        }
        let mut compared = 0;
        for p in 0..points {
            let at = |k: &str| {
                rows.iter()
                    .find(|r| r["point"] == p.to_string() && r["kind"] == k)
                    .unwrap_or_else(|| panic!("{name}: point {p} has no {k} row"))
            };
            let (o, u) = (at("optimized"), at("uniform"));
            // Both feasible: both designed and measured within the budget.
            if o["status"] == "ok" && u["status"] == "ok" {
                assert!(
                    key(o) <= key(u),
                    "{name}, budget {}: optimized cost {:?} above uniform {:?}",
                    o["budget_rms"],
                    key(o),
                    key(u)
                );
                compared += 1;
            }
            for r in [o, u] {
                if r["status"] != "ok" {
                    assert!(
                        !r["infeasible"].is_empty(),
                        "{name}: a {} row gives no reason",
                        r["status"]
                    );
                }
            }
        }
        assert!(
            compared >= if points >= 5 { 3 } else { 2 },
            "{name}: only {compared} points where both are feasible"
        );
        eprintln!(
            "{name}: {compared}/{points} points compared, {:.1} s",
            t.elapsed().as_secs_f64()
        );
    }
}

#[test]
fn shards_merge_into_the_unsharded_sweep_and_jobs_do_not_matter() {
    let dir = tempdir();
    let spec = root().join("examples").join("compensator_g4.toml");
    let spec = spec.to_str().unwrap();
    let p = |n: &str| dir.path().join(n).to_str().unwrap().to_string();
    let common = ["--points", "5", "--quiet"];
    let with = |extra: &[&str]| {
        let mut v = vec!["explore", spec];
        v.extend(extra);
        v.extend(common);
        run_ok(&v);
    };
    with(&["--out", &p("j1"), "--jobs", "1"]);
    with(&["--out", &p("j2"), "--jobs", "2"]);
    for k in 0..3 {
        with(&["--out", &p(&format!("s{k}")), "--shard", &format!("{k}/3")]);
    }
    run_ok(&[
        "explore",
        "--merge",
        &p("s2"),
        &p("s0"),
        &p("s1"),
        "--out",
        &p("merged"),
    ]);
    for f in ["pareto.csv", "sensitivity.csv", "pareto.svg", "sweep.json"] {
        let a = std::fs::read(dir.path().join("j1").join(f)).unwrap();
        for other in ["j2", "merged"] {
            let b = std::fs::read(dir.path().join(other).join(f)).unwrap();
            assert!(a == b, "{f}: {other} differs from the --jobs 1 run");
        }
    }
    // A shard holds only its points.
    let s1 = pareto(&dir.path().join("s1"));
    assert!(
        s1.iter().all(|r| r["point"] == "1" || r["point"] == "4"),
        "{s1:?}"
    );
    // A missing shard is named.
    let o = qforge(&["explore", "--merge", &p("s0"), &p("s1"), "--out", &p("bad")]);
    assert_eq!(o.status.code(), Some(2));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("point 2") && err.contains("a shard is missing"),
        "{err}"
    );
}

#[test]
fn auto_shards_read_the_scheduler_index_and_merge_into_the_sweep() {
    let dir = tempdir();
    let spec = root().join("tests/data/synth_lp1.toml");
    let spec = spec.to_str().unwrap();
    let p = |n: &str| dir.path().join(n).to_str().unwrap().to_string();
    // The child sees only the variables set here (CI may itself run in an array job).
    let run = |out: &str, shard: Option<&str>, vars: &[(&str, &str)]| {
        let mut c = std::process::Command::new(env!("CARGO_BIN_EXE_qforge"));
        c.args(["explore", spec, "--points", "3", "--quiet", "--out", out]);
        if let Some(s) = shard {
            c.args(["--shard", s]);
        }
        for v in qforge_gen::explore::sweep::SHARD_INDEX_VARS
            .iter()
            .chain(&["SLURM_ARRAY_TASK_MIN", "SLURM_ARRAY_TASK_COUNT"])
        {
            c.env_remove(v);
        }
        c.envs(vars.iter().copied());
        c.output().unwrap()
    };
    let ok = |o: std::process::Output| {
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    };
    ok(run(&p("whole"), None, &[]));
    // Slurm (--array=1-3), a Kubernetes Indexed Job, a GitHub Actions matrix.
    ok(run(
        &p("s0"),
        Some("auto/3"),
        &[("SLURM_ARRAY_TASK_ID", "1"), ("SLURM_ARRAY_TASK_MIN", "1")],
    ));
    ok(run(
        &p("s1"),
        Some("auto/3"),
        &[("JOB_COMPLETION_INDEX", "1")],
    ));
    ok(run(
        &p("s2"),
        Some("auto/3"),
        &[("QFORGE_SHARD_INDEX", "2")],
    ));
    let o = qforge(&[
        "explore",
        "--merge",
        &p("s0"),
        &p("s1"),
        &p("s2"),
        "--out",
        &p("merged"),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    for f in ["pareto.csv", "sensitivity.csv", "sweep.json"] {
        let a = std::fs::read(dir.path().join("whole").join(f)).unwrap();
        let b = std::fs::read(dir.path().join("merged").join(f)).unwrap();
        assert!(
            a == b,
            "{f}: the merged auto shards differ from the whole sweep"
        );
    }
    let s1 = pareto(&dir.path().join("s1"));
    assert!(s1.iter().all(|r| r["point"] == "1"), "{s1:?}");
    // No scheduler variable: bad usage, naming the variables.
    let o = run(&p("none"), Some("auto/3"), &[]);
    assert_eq!(o.status.code(), Some(2));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("JOB_COMPLETION_INDEX"), "{err}");
    assert!(!dir.path().join("none").exists());
}
