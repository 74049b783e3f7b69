//! Co-simulation of the verilog backend (being written).
