//! Numerics under everything else: dense linear algebra, state-space systems, polynomial
//! roots in double-double, root sections, Welch spectra, continuous-time Riccati/Gramian
//! solvers. Knows no spec and no hardware.

pub mod c2d;
pub mod continuous;
pub mod linalg;
pub mod lti;
pub mod roots;
pub mod sections;
pub mod spectrum;
