//! The float reference: every spec as a discrete float filter (tf, zpk, SOS, FIR, state
//! space, and the designed filters: Kalman, fusion, complementary, inverse), the filter
//! every fixed-point design is measured against.

pub mod complementary;
pub mod discretize;
pub mod float_reference;
pub mod fusion;
pub mod inverse;
pub mod kalman;
pub mod kalman_variants;

use crate::error::Result;
use crate::spec;
use std::path::Path;

/// Reads a spec and builds its float reference: everything `qforge check` validates.
pub fn load_reference(path: &Path) -> Result<(spec::Spec, float_reference::FloatReference)> {
    let spec = spec::load(path)?;
    let reference = float_reference::float_reference(&spec)?;
    Ok((spec, reference))
}

/// Reads a spec for its filter and builds the float reference, the budget unchecked
/// ([`spec::load_filter`]): `qforge inspect` and `simulate --float` work on any spec whose
/// filter is valid.
pub fn load_float_reference(path: &Path) -> Result<(spec::Spec, float_reference::FloatReference)> {
    let spec = spec::load_filter(path)?;
    let reference = float_reference::float_reference(&spec)?;
    Ok((spec, reference))
}
