//! Helpers shared by the `gen` integration tests.

use qforge_gen::{Diagnostic, Error};
use std::path::Path;

/// The located error of a spec `text` read as `file`; panics when the spec is accepted or
/// the error is not a spec error.
pub fn spec_error(text: &str, file: &str) -> Diagnostic {
    match qforge_gen::spec::parse(text, Path::new(file)) {
        Ok(_) => panic!("spec was accepted:\n{text}"),
        Err(Error::Spec(d)) => *d,
        Err(e) => panic!("not a spec error: {e}"),
    }
}
