//! CI smoke run of every fuzz target (fixed seed and count, a few seconds each), and the
//! replay of every committed regression input (`fuzz/regressions/<target>/*`): each must
//! now run without a panic, a hang or a wrong result. The million-execution runs are in
//! README ("Fuzzing"): `cargo run --release -p qforge-fuzz -- run TARGET --execs 1000000`.

use qforge_fuzz::engine::{self, Config};
use qforge_fuzz::targets;

fn smoke(name: &str, execs: u64) {
    let t = targets::by_name(name).expect("a target");
    let mut cfg = Config::new(&qforge_fuzz::repo_root(), execs);
    cfg.seed = 20261218;
    let s = engine::run(&t, &cfg);
    assert_eq!(s.execs, execs);
    assert!(s.seeds > 0, "{name}: no seeds");
    let found: Vec<String> = s
        .findings
        .iter()
        .map(|f| {
            format!(
                "{}: {}\ninput:\n{}",
                f.kind,
                f.message,
                String::from_utf8_lossy(&f.input)
            )
        })
        .collect();
    assert!(found.is_empty(), "{name}: {}", found.join("\n\n"));
    eprintln!(
        "{name}: {} executions in {:.2} s, {} signatures",
        s.execs, s.seconds, s.signatures
    );
}

#[test]
fn spec_toml_smoke() {
    smoke("spec_toml", 20_000);
}

#[test]
fn spec_json_smoke() {
    smoke("spec_json", 20_000);
}

#[test]
fn spec_structured_smoke() {
    smoke("spec_structured", 5_000);
}

#[test]
fn csv_real_smoke() {
    smoke("csv_real", 20_000);
}

#[test]
fn csv_raw_smoke() {
    smoke("csv_raw", 20_000);
}

#[test]
fn design_json_smoke() {
    smoke("design_json", 20_000);
}

#[test]
fn design_values_smoke() {
    smoke("design_values", 5_000);
}

/// The whole design flow is slow (0.01 to seconds per spec): 100 strange specs (the seed
/// once reached two hangs, nalgebra's balancing on a 1e300 coefficient and the impulse sums
/// of poles 1e-6 from the circle, and a design.json float that did not round-trip; all
/// fixed, their inputs are in `fuzz/regressions/design_flow/`).
#[test]
fn design_flow_smoke() {
    smoke("design_flow", 100);
}

#[test]
fn committed_regressions_run_clean() {
    let dir = qforge_fuzz::repo_root().join("fuzz/regressions");
    let mut n = 0;
    for t in targets::all() {
        let Ok(rd) = std::fs::read_dir(dir.join(t.name)) else {
            continue;
        };
        let mut files: Vec<_> = rd.flatten().map(|e| e.path()).collect();
        files.sort();
        for f in files {
            let input = std::fs::read(&f).unwrap();
            // Under a watchdog: a hang that came back fails here instead of stalling CI.
            let (tx, rx) = std::sync::mpsc::channel();
            let name = t.name;
            std::thread::spawn(move || {
                let t = targets::by_name(name).unwrap();
                let _ = tx.send(engine::run_one(&t, &input));
            });
            let r = rx
                .recv_timeout(std::time::Duration::from_secs(120))
                .unwrap_or_else(|_| panic!("{}: still running after 120 s", f.display()));
            assert!(r.is_ok(), "{}: {:?}", f.display(), r);
            n += 1;
        }
    }
    assert!(n > 0, "no regression inputs under {}", dir.display());
}
