//! # qforge-gen: every decision between a spec and a quantized datapath
//!
//! Spec reading ([`spec`]), the float reference design ([`design`], on [`lti`] and
//! [`linalg`]), realizations, analysis, word-length optimization, and emission. The result
//! of a design is a [`qforge_model::Design`]; every backend renders that IR.

pub mod csvio;
pub mod datapath;
pub mod design;
pub mod error;
pub mod linalg;
pub mod lti;
pub mod spec;

pub use error::{Diagnostic, Error, Result};
