//! # qforge-gen: every decision between a spec and a quantized datapath
//!
//! Spec reading ([`spec`]), the float reference design ([`design`], on [`lti`] and
//! [`linalg`]), realizations, analysis, word-length optimization, and emission. The result
//! of a design is a [`qforge_model::Design`]; every backend renders that IR.

pub mod analyze;
pub mod care;
pub mod complementary;
pub mod cosim;
pub mod csvio;
pub mod datapath;
pub mod design;
pub mod emit;
pub mod error;
pub mod explore;
pub mod flow;
pub mod fold;
pub mod fusion;
pub mod fusion_demo;
pub mod inspect;
pub mod inverse;
pub mod kalman_variants;
pub mod linalg;
pub mod lower;
pub mod lti;
pub mod optimize;
pub mod plots;
pub mod realize;
pub mod report;
pub mod resolution;
pub mod response;
pub mod roots;
pub mod sections;
pub mod simulate;
pub mod spec;
pub mod synth;
pub mod ties;
pub mod verify;

pub use error::{Diagnostic, Error, Result};

use std::path::Path;

/// Reads a spec and builds its float reference: everything `qforge check` validates.
pub fn load_reference(path: &Path) -> Result<(spec::Spec, design::FloatReference)> {
    let spec = spec::load(path)?;
    let reference = design::float_reference(&spec)?;
    Ok((spec, reference))
}

/// Reads a spec for its filter and builds the float reference, the budget unchecked
/// ([`spec::load_filter`]): `qforge inspect` and `simulate --float` work on any spec whose
/// filter is valid.
pub fn load_float_reference(path: &Path) -> Result<(spec::Spec, design::FloatReference)> {
    let spec = spec::load_filter(path)?;
    let reference = design::float_reference(&spec)?;
    Ok((spec, reference))
}
