//! Realizations: the structures a float reference can be built as (modal, balanced,
//! cascades, FIR forms), each a float datapath of sums of products.

pub mod cross_check;
pub mod float_datapath;
pub mod structures;
