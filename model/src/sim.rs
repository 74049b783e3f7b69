//! Bit-true execution (stub, being written).
/// stub
pub struct Simulator;
/// stub
pub struct RunStats;
