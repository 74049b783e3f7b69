//! Analysis of a realization: word-length analysis (L1 scaling, noise gains, exact
//! difference system), frequency-response budgets, and inspection of a float reference.

pub mod inspect;
pub mod response;
pub mod wordlength;
