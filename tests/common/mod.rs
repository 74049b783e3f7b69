//! Shared helpers of the CLI integration tests.
#![allow(dead_code)]

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

/// The repository root.
pub fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// `../shared/spec/examples` beside the repository (the shared regression set).
pub fn shared_examples() -> PathBuf {
    let p = root().join("../shared/spec/examples");
    assert!(
        p.is_dir(),
        "the shared regression set is missing: expected {} (a copy of shared/ beside the repository)",
        p.display()
    );
    p
}

/// Names of the shared examples (spec stems that have a ref/ folder).
pub fn example_names() -> Vec<String> {
    let mut v: Vec<String> = std::fs::read_dir(shared_examples().join("ref"))
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    v.sort();
    assert!(
        v.len() >= 10,
        "expected the 10 shared examples, found {v:?}"
    );
    v
}

/// Runs the qforge binary.
pub fn qforge(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_qforge"))
        .args(args)
        .current_dir(root())
        .output()
        .expect("run qforge")
}

/// Reads a CSV of numbers: header and rows.
pub fn read_csv(path: &Path) -> (Vec<String>, Vec<Vec<f64>>) {
    let text = std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let mut lines = text.lines();
    let header = lines
        .next()
        .unwrap()
        .split(',')
        .map(str::to_string)
        .collect();
    let rows = lines
        .map(|l| l.split(',').map(|v| v.parse::<f64>().unwrap()).collect())
        .collect();
    (header, rows)
}

/// A fresh temporary directory.
pub fn tempdir() -> tempfile::TempDir {
    tempfile::tempdir().unwrap()
}
