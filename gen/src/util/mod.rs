//! Small shared helpers: CSV input and output.

pub mod csvio;
