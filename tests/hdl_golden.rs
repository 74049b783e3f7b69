//! `hdl/<example>/` holds the generated Verilog, VHDL and C of every shared example as the
//! README ships it: the parallel datapath of `qforge design examples/<example>.toml` in
//! `hdl/<example>/`, and the folded one of `qforge design examples/<example>.toml
//! --clock-hz 100e6 --device ice40` in `hdl/<example>/folded/`, committed so that review sees
//! what a change did to the hardware. This test takes the folders `qforge design` writes
//! (through the design cache of `tests/common`, as the other tiers do) and fails on any
//! difference. To accept a change: `QFORGE_BLESS=1 cargo test --test hdl_golden`, then
//! review `git diff hdl/`.

mod common;
use common::*;
use std::path::Path;

/// The synthesizable sources and the C library of a design folder (test benches and
/// harnesses are not kept): (file name, contents).
fn kept_files(name: &str, folder: &Path) -> Vec<(String, String)> {
    [
        format!("hdl/{name}.v"),
        format!("hdl/{name}.vhd"),
        format!("c/{name}.c"),
        format!("c/{name}.h"),
    ]
    .into_iter()
    .map(|rel| {
        let p = folder.join(&rel);
        let text = std::fs::read_to_string(&p).unwrap_or_else(|e| panic!("{}: {e}", p.display()));
        (rel.rsplit('/').next().unwrap().to_string(), text)
    })
    .collect()
}

/// Compares (or, blessing, writes) the kept files of `qforge design <example> <flags>`
/// with `hdl/<example>/<sub>`; returns the stale paths.
fn check(name: &str, flags: &[&str], sub: &str) -> Vec<String> {
    let bless = std::env::var_os("QFORGE_BLESS").is_some();
    let folder = cached_design(&example_spec(name), flags);
    let dir = root().join("hdl").join(name).join(sub);
    let mut stale = Vec::new();
    for (file, contents) in kept_files(name, &folder) {
        let path = dir.join(&file);
        if bless {
            std::fs::create_dir_all(&dir).unwrap();
            std::fs::write(&path, &contents).unwrap();
        } else if std::fs::read_to_string(&path).ok().as_deref() != Some(contents.as_str()) {
            stale.push(path.display().to_string());
        }
    }
    stale
}

fn assert_fresh(stale: Vec<String>) {
    assert!(
        stale.is_empty(),
        "generated code differs from the committed copy (review, then bless with QFORGE_BLESS=1 cargo test --test hdl_golden):\n  {}",
        stale.join("\n  ")
    );
}

#[test]
fn committed_hdl_matches_the_generator() {
    assert_eq!(example_names(), SHARED.to_vec());
    assert_fresh(SHARED.iter().flat_map(|n| check(n, &[], "")).collect());
}

#[test]
fn committed_folded_hdl_matches_the_generator() {
    let stale: Vec<String> = SHARED
        .iter()
        .flat_map(|n| check(n, &FOLDED, "folded"))
        .collect();
    assert_fresh(stale);
    // The folded files are the folded architecture (a ready port), not a copy of the
    // parallel ones.
    for n in SHARED {
        let v = std::fs::read_to_string(root().join(format!("hdl/{n}/folded/{n}.v"))).unwrap();
        assert!(v.contains("output wire ready"), "hdl/{n}/folded/{n}.v");
        assert!(
            v.contains("--clock-hz 1e8 --device ice40"),
            "hdl/{n}/folded/{n}.v"
        );
    }
}
