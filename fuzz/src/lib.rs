//! # qforge-fuzz: fuzz targets of qforge on the stable toolchain
//!
//! An in-process, seeded mutation engine ([`engine`]) and the targets ([`targets`]): the
//! spec reader (TOML, JSON, and specs generated with `arbitrary` by [`strange`]), the CSV
//! input reader (real and raw), `design.json` loading and validation, and the whole design
//! flow on strange but valid specs. `qforge-fuzz run TARGET --execs N` runs one;
//! `fuzz/tests/smoke.rs` runs each briefly in CI and replays every committed regression
//! input (`fuzz/regressions/<target>/`). README ("Fuzzing") has the measured counts.

pub mod engine;
pub mod strange;
pub mod targets;

/// The repository root (the seeds are read from it).
pub fn repo_root() -> std::path::PathBuf {
    std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .expect("fuzz/ is inside the repository")
        .to_path_buf()
}
