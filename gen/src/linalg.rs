//! Dense linear algebra qforge needs beyond nalgebra.
