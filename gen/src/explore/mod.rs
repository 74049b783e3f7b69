//! `qforge explore`: cost against error over a sweep of budgets.

pub mod sweep;
