//! Bit-true checking: stimuli, measurement of a design against its float reference, and
//! `qforge simulate`.

pub mod measure;
pub mod simulate;
