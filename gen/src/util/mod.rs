//! Small shared helpers: CSV input and output, output folders written atomically, scratch
//! directories.

pub mod csvio;
pub mod outdir;
pub mod scratch;
