//! Solvers of the reduced camera system S Δc = b (method.md §6, Eq. 30):
//! dense Cholesky for few cameras, sparse Cholesky (symbolic analysis once
//! per problem) for many, chosen by size unless the caller says.

pub(crate) mod dense;
pub(crate) mod sparse;

use crate::blocks::{Chunk, Pattern};
use crate::error::{Error, Result};
use dense::{DenseSystem, NotPositiveDefinite};
use sparse::SparseSystem;

/// Which solver of the reduced camera system.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum LinearSolver {
    /// Dense up to 1500 unknowns (≈ 166 cameras of 9 parameters) or when
    /// more than half of the camera pairs are co-visible, sparse beyond.
    #[default]
    Auto,
    Dense,
    Sparse,
}

impl std::str::FromStr for LinearSolver {
    type Err = Error;
    fn from_str(s: &str) -> Result<Self> {
        match s {
            "auto" => Ok(LinearSolver::Auto),
            "dense" => Ok(LinearSolver::Dense),
            "sparse" => Ok(LinearSolver::Sparse),
            _ => Err(Error::InvalidOption(format!(
                "linear solver '{s}': expected auto, dense or sparse"
            ))),
        }
    }
}

impl std::fmt::Display for LinearSolver {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            LinearSolver::Auto => "auto",
            LinearSolver::Dense => "dense",
            LinearSolver::Sparse => "sparse",
        })
    }
}

/// The reduced camera system with the solver chosen for it.
pub(crate) enum ReducedSystem {
    Dense(DenseSystem),
    Sparse(SparseSystem),
}

impl ReducedSystem {
    pub fn new(
        choice: LinearSolver,
        num_cameras: usize,
        dim: usize,
        pattern: &Pattern,
        threads: usize,
    ) -> Result<Self> {
        let n = num_cameras * dim;
        let pairs = num_cameras * num_cameras.saturating_sub(1) / 2;
        let dense = match choice {
            LinearSolver::Dense => true,
            LinearSolver::Sparse => false,
            LinearSolver::Auto => n <= 1500 || (2 * pattern.pairs.len() > pairs && n <= 6000),
        };
        Ok(if dense {
            ReducedSystem::Dense(DenseSystem::new(num_cameras, dim, threads))
        } else {
            ReducedSystem::Sparse(SparseSystem::new(num_cameras, dim, pattern, threads)?)
        })
    }

    pub fn name(&self) -> &'static str {
        match self {
            ReducedSystem::Dense(_) => "dense",
            ReducedSystem::Sparse(_) => "sparse",
        }
    }

    #[allow(clippy::too_many_arguments)]
    pub fn assemble(
        &mut self,
        g: &[f64],
        g_diag_gn: &[f64],
        gc: &[f64],
        lambda: f64,
        fixed: &[u32],
        chunks: &[Chunk],
        pattern: &Pattern,
    ) {
        match self {
            ReducedSystem::Dense(s) => s.assemble(g, g_diag_gn, gc, lambda, fixed, chunks, pattern),
            ReducedSystem::Sparse(s) => {
                s.assemble(g, g_diag_gn, gc, lambda, fixed, chunks, pattern)
            }
        }
    }

    pub fn solve(&mut self) -> std::result::Result<(), NotPositiveDefinite> {
        match self {
            ReducedSystem::Dense(s) => s.solve(),
            ReducedSystem::Sparse(s) => s.solve(),
        }
    }

    pub fn solve_again(&mut self, b: &mut [f64]) {
        match self {
            ReducedSystem::Dense(s) => s.solve_again(b),
            ReducedSystem::Sparse(s) => s.solve_again(b),
        }
    }

    pub fn solution(&self) -> &[f64] {
        match self {
            ReducedSystem::Dense(s) => s.solution(),
            ReducedSystem::Sparse(s) => s.solution(),
        }
    }
}
