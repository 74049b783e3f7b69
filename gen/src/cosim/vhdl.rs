//! Co-simulation of the vhdl backend (being written).
