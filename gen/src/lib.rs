//! # qforge-gen: every decision between a spec and a quantized datapath
//!
//! Spec reading ([`spec`]), the float reference design ([`reference`](mod@reference), on
//! [`math`]), realizations ([`realize`]), analysis ([`analyze`]), folding ([`arch`]),
//! word-length optimization ([`optimize`], on [`cost`]), bit-true checks ([`check`]), the
//! design flow ([`flow`]), and emission ([`emit`]).
//!
//! The folders, in the order of the data flow; a folder uses only folders before it
//! (`gen/tests/layering.rs` enforces this): [`error`] and [`util`], [`math`], [`spec`],
//! [`reference`](mod@reference), [`realize`], [`analyze`], [`cost`], [`arch`], [`optimize`],
//! [`check`], [`flow`], [`emit`], [`tools`], [`report`], [`explore`], [`lab`].
//!
//! The result of a design is a [`qforge_model::Design`]; every backend renders that IR.

pub mod analyze;
pub mod arch;
pub mod check;
pub mod cost;
pub mod emit;
pub mod error;
pub mod explore;
pub mod flow;
pub mod lab;
pub mod math;
pub mod optimize;
pub mod realize;
pub mod reference;
pub mod report;
pub mod spec;
pub mod tools;
pub mod util;

pub use error::{Diagnostic, Error, Result};
pub use reference::{load_float_reference, load_reference};
