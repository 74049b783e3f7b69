//! Co-simulation of the c backend (being written).
