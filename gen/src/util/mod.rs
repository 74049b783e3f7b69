//! Small shared helpers: CSV input and output, scratch directories.

pub mod csvio;
pub mod scratch;
