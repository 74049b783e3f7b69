//! The vhdl backend (being written).

use super::{Emitted, Header};
use crate::error::Result;
use qforge_model::Design;

/// The vhdl files of a design.
pub fn emit(design: &Design, header: &Header) -> Result<Vec<Emitted>> {
    let _ = (design, header);
    Ok(Vec::new())
}
