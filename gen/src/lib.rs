//! # qforge-gen: every decision between a spec and a quantized datapath
//!
//! Spec reading ([`spec`]), the float reference design ([`design`], on [`lti`] and
//! [`linalg`]), realizations, analysis, word-length optimization, and emission. The result
//! of a design is a [`qforge_model::Design`]; every backend renders that IR.

// `Error` carries a located `Diagnostic` by value (~150 bytes); boxing it is an API choice
// left to the lead, so the size lint is silenced crate-wide for now.
#![allow(clippy::result_large_err)]

pub mod analyze;
pub mod csvio;
pub mod datapath;
pub mod design;
pub mod error;
pub mod linalg;
pub mod lower;
pub mod lti;
pub mod optimize;
pub mod spec;

pub use error::{Diagnostic, Error, Result};
