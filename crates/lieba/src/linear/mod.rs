//! Solvers of the reduced camera system S Δc = b (method.md §6, Eq. 30).

pub(crate) mod dense;
