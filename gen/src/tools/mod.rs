//! External tools: co-simulation of every backend (Icarus, Verilator, GHDL, cc) and
//! synthesis (Yosys, nextpnr).

pub mod cosim;
pub mod synth;
pub mod throughput;
