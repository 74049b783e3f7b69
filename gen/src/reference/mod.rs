//! The float reference: every spec as a discrete float filter (tf, zpk, SOS, FIR, state
//! space, and the designed filters: Kalman, fusion, complementary, inverse), the filter
//! every fixed-point design is measured against.

pub mod complementary;
pub mod float_reference;
pub mod fusion;
pub mod inverse;
pub mod kalman_variants;
