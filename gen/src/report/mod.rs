//! The design folder a `qforge design` writes: IR, report (JSON, Markdown, HTML) and plots.

pub mod design_folder;
pub mod plots;
pub mod render;
