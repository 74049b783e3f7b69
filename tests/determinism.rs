//! Determinism: the same spec gives byte-identical `design.json`, HDL, C and vectors with
//! `--jobs 1` and `--jobs N`, and across runs (the worker threads of `qforge design` only
//! change the order in which candidate structures finish, never the result).

mod common;
use common::*;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// Every file of `design.json`, `hdl/`, `c/` and `vectors/` (relative path -> bytes).
fn outputs(dir: &Path) -> BTreeMap<PathBuf, Vec<u8>> {
    let mut m = BTreeMap::new();
    m.insert(
        PathBuf::from("design.json"),
        std::fs::read(dir.join("design.json")).unwrap(),
    );
    for sub in ["hdl", "c", "vectors"] {
        for e in std::fs::read_dir(dir.join(sub)).unwrap().flatten() {
            let p = e.path();
            m.insert(
                p.strip_prefix(dir).unwrap().to_path_buf(),
                std::fs::read(&p).unwrap(),
            );
        }
    }
    m
}

/// Designs `spec` with each `--jobs` value into the same path (so the provenance headers
/// are equal), and checks every output byte-identical to the first run.
fn check(spec: &str, flags: &[&str]) {
    let t = tempdir();
    let out = t.path().join("out");
    let mut first: Option<(String, BTreeMap<PathBuf, Vec<u8>>)> = None;
    for jobs in ["1", "2", "4", "2"] {
        let mut args = vec![
            "design",
            spec,
            "--out",
            out.to_str().unwrap(),
            "--quiet",
            "--jobs",
            jobs,
        ];
        args.extend_from_slice(flags);
        let o = qforge(&args);
        assert!(
            o.status.code() == Some(0) || o.status.code() == Some(1),
            "{spec} --jobs {jobs}: {}",
            String::from_utf8_lossy(&o.stderr)
        );
        let now = outputs(&out);
        assert!(now.len() > 5, "{spec}: only {} files", now.len());
        match &first {
            None => first = Some((jobs.to_string(), now)),
            Some((j0, want)) => {
                assert_eq!(
                    want.keys().collect::<Vec<_>>(),
                    now.keys().collect::<Vec<_>>(),
                    "{spec}: --jobs {j0} and --jobs {jobs} wrote different files"
                );
                for (k, v) in want {
                    assert!(
                        now[k] == *v,
                        "{spec}: {} differs between --jobs {j0} and --jobs {jobs}",
                        k.display()
                    );
                }
            }
        }
    }
}

#[test]
fn a_design_is_byte_identical_with_any_jobs_and_across_runs() {
    // Several candidate structures (modal, balanced, SOS cascade, ...) designed in parallel.
    check("examples/kalman_act3.toml", &[]);
    check("tests/data/q15_biquad.toml", &[]);
}

#[test]
fn a_folded_design_is_byte_identical_with_any_jobs() {
    check(
        "examples/complementary_1k.toml",
        &["--clock-hz", "100e6", "--device", "ice40"],
    );
}
