//! The float reference design: every spec as a discrete state-space `(A, B, C, D)`.
