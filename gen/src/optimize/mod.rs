//! Word-length optimization and lowering: from an analyzed float datapath to a quantized
//! `qforge_model::Design`, with structural coefficient ties.

pub mod lower;
pub mod ties;
pub mod word_lengths;
