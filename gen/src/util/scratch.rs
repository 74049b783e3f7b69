//! Scratch directories for the external tools (simulators, compilers, synthesis).

use crate::error::{Error, Result};

/// A fresh directory `qforge-<what>-XXXXXX` in the system's temporary directory, removed
/// when the returned guard drops; the error names the temporary directory.
pub fn scratch_dir(what: &str) -> Result<tempfile::TempDir> {
    tempfile::Builder::new()
        .prefix(&format!("qforge-{what}-"))
        .tempdir()
        .map_err(|e| Error::io(std::env::temp_dir(), e))
}
