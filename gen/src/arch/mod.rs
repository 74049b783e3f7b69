//! Architectures: folding a datapath onto shared multiply-accumulate units (schedules).

pub mod fold;
