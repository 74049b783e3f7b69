//! Discrete linear time-invariant systems in state-space form, with the measures qforge
//! needs: poles, DC gain, H2 and L1 norms, impulse responses and simulation.

use nalgebra::DMatrix;

/// A discrete state-space system `x[k+1] = A x + B u`, `y = C x + D u`.
#[derive(Debug, Clone, PartialEq)]
pub struct StateSpace {
    /// n x n
    pub a: DMatrix<f64>,
    /// n x inputs
    pub b: DMatrix<f64>,
    /// outputs x n
    pub c: DMatrix<f64>,
    /// outputs x inputs
    pub d: DMatrix<f64>,
}
