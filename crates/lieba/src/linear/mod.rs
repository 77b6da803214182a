//! Solvers of the reduced camera system S Δc = b (method.md §6, Eq. 30):
//! dense Cholesky for few cameras, sparse Cholesky (symbolic analysis once
//! per problem) for many, chosen by size unless the caller says.

pub(crate) mod dense;
pub(crate) mod folded;
pub(crate) mod iterative;
pub(crate) mod small;
pub(crate) mod sparse;

use crate::blocks::NotPositiveDefinite;
use crate::blocks::{Chunk, Pattern};
use crate::error::{Error, Result};
pub(crate) use crate::options::{LinearSolver, Preconditioner};
use dense::DenseSystem;
use folded::FoldedSystem;
use iterative::IterativeSystem;
use sparse::SparseSystem;

/// The pieces the reduced camera system is assembled from, shared by the
/// three solvers: the camera blocks G_κ (only their lower triangles are
/// read), the damping, the camera gradient, the constant parameters and the
/// chunks' partial sums.
/// Entries of a constant parameter are those of the identity (its step is
/// exactly 0).
pub(crate) struct CameraBlocks<'a> {
    pub dim: usize,
    pub g: &'a [f64],
    pub g_diag_gn: &'a [f64],
    pub gc: &'a [f64],
    pub lambda: f64,
    pub fixed: &'a [u32],
    pub chunks: &'a [Chunk],
}

impl CameraBlocks<'_> {
    fn is_fixed(&self, camera: usize, k: usize) -> bool {
        self.fixed[camera] & (1 << k) != 0
    }

    /// Element (k, l), k ≥ l, of camera c's diagonal block of S:
    /// G + λ·diag − Σ Wᵀ E⁻¹ W.
    #[inline]
    pub fn diagonal(&self, c: usize, k: usize, l: usize) -> f64 {
        let mut v = self.damped_gauss_newton(c, k, l);
        if self.is_fixed(c, k) || self.is_fixed(c, l) {
            return v;
        }
        let (dim, dd) = (self.dim, self.dim * self.dim);
        for ch in self.chunks {
            v += ch.s_diag[c * dd + k * dim + l];
        }
        v
    }

    /// Element (k, l), k ≥ l, of camera c's G + λ·diag, without the
    /// elimination's terms.
    #[inline]
    pub fn damped_gauss_newton(&self, c: usize, k: usize, l: usize) -> f64 {
        if self.is_fixed(c, k) || self.is_fixed(c, l) {
            return if k == l { 1.0 } else { 0.0 };
        }
        let (dim, dd) = (self.dim, self.dim * self.dim);
        let mut v = self.g[c * dd + k * dim + l];
        if k == l {
            v += self.lambda * self.g_diag_gn[c * dim + k];
        }
        v
    }

    /// Element (k, l) of the block of pair p = (a, b): rows of camera a's
    /// parameter k, columns of camera b's parameter l.
    #[inline]
    pub fn pair(&self, p: usize, a: usize, b: usize, k: usize, l: usize) -> f64 {
        if self.is_fixed(a, k) || self.is_fixed(b, l) {
            return 0.0;
        }
        let (dim, dd) = (self.dim, self.dim * self.dim);
        self.chunks
            .iter()
            .map(|ch| ch.s_pairs[p * dd + k * dim + l])
            .sum()
    }

    /// Entry k of camera c's right-hand side −g_c + Σ Wᵀ E⁻¹ g_α.
    #[inline]
    pub fn rhs(&self, c: usize, k: usize) -> f64 {
        if self.is_fixed(c, k) {
            return 0.0;
        }
        let i = c * self.dim + k;
        -self.gc[i] + self.chunks.iter().map(|ch| ch.rhs[i]).sum::<f64>()
    }
}

/// The largest dense reduced camera system lieba allocates (8 GiB: 11 585
/// cameras of 9 parameters). `auto` never chooses dense beyond 6000 unknowns.
const MAX_DENSE_BYTES: f64 = 8.0 * (1u64 << 30) as f64;

/// Refuses a dense system of `n` unknowns beyond [`MAX_DENSE_BYTES`].
pub(crate) fn check_dense_size(num_cameras: usize, n: usize) -> Result<()> {
    let bytes = (n as f64).powi(2) * 8.0;
    if bytes > MAX_DENSE_BYTES {
        return Err(Error::DenseTooLarge {
            cameras: num_cameras,
            gib: bytes / (1u64 << 30) as f64,
            max_gib: MAX_DENSE_BYTES / (1u64 << 30) as f64,
        });
    }
    Ok(())
}

/// The reduced camera system with the solver chosen for it.
pub(crate) enum ReducedSystem {
    Dense(DenseSystem),
    Sparse(SparseSystem),
    Iterative(IterativeSystem),
    /// Cameras that share parameters: the system in the unknowns.
    Folded(Box<FoldedSystem>),
}

impl ReducedSystem {
    /// The system in the unknowns of a problem whose cameras share
    /// parameters (`unknown`: per camera parameter, its unknown).
    pub fn folded(
        choice: LinearSolver,
        unknown: &[u32],
        block_start: &[u32],
        dim: usize,
        pattern: &Pattern,
        threads: usize,
    ) -> Result<Self> {
        Ok(ReducedSystem::Folded(Box::new(FoldedSystem::new(
            choice,
            unknown,
            block_start,
            dim,
            pattern,
            threads,
        )?)))
    }

    pub fn new(
        choice: LinearSolver,
        preconditioner: Preconditioner,
        num_cameras: usize,
        dim: usize,
        pattern: &Pattern,
        threads: usize,
    ) -> Result<Self> {
        let n = num_cameras * dim;
        let pairs = num_cameras * num_cameras.saturating_sub(1) / 2;
        // Most camera pairs co-visible: S is dense, and so is its sparse
        // factor. Up to 2500 unknowns a dense factorisation is cheap (≈ 5
        // GFlop); beyond it conjugate gradients win by far: 300 COLMAP
        // images with their own OPENCV camera (4200 unknowns, every pair
        // co-visible; bench/colmap.py large/per-image/OPENCV) took 6.0 s
        // dense, 7.5 s sparse, 1.0 s iterative to the same cost.
        let dense_pattern = 2 * pattern.pairs.len() > pairs;
        let choice = match choice {
            LinearSolver::Auto if n <= 1500 || (dense_pattern && n <= 2500) => LinearSolver::Dense,
            LinearSolver::Auto if dense_pattern => LinearSolver::Iterative,
            LinearSolver::Auto => LinearSolver::Sparse,
            other => other,
        };
        if choice == LinearSolver::Dense {
            check_dense_size(num_cameras, n)?;
        }
        Ok(match choice {
            LinearSolver::Dense => {
                ReducedSystem::Dense(DenseSystem::new(num_cameras, dim, threads))
            }
            LinearSolver::Iterative => ReducedSystem::Iterative(match preconditioner {
                Preconditioner::Jacobi => IterativeSystem::new(num_cameras, dim),
                Preconditioner::Chain => IterativeSystem::with_chain(
                    num_cameras,
                    dim,
                    std::sync::Arc::new(crate::blocks::ChainPlan::new(pattern, num_cameras)),
                ),
            }),
            _ => ReducedSystem::Sparse(SparseSystem::new(num_cameras, dim, pattern, threads)?),
        })
    }

    pub fn kind(&self) -> LinearSolver {
        match self {
            ReducedSystem::Dense(_) => LinearSolver::Dense,
            ReducedSystem::Sparse(_) => LinearSolver::Sparse,
            ReducedSystem::Iterative(_) => LinearSolver::Iterative,
            ReducedSystem::Folded(s) => s.kind(),
        }
    }

    /// The preconditioner of the iterative solver, `None` for a dense or
    /// sparse factorisation. Cameras that share parameters keep
    /// Schur–Jacobi over their parameter blocks.
    pub fn preconditioner(&self) -> Option<Preconditioner> {
        match self {
            ReducedSystem::Iterative(s) => Some(s.preconditioner()),
            ReducedSystem::Folded(s) => {
                (s.kind() == LinearSolver::Iterative).then_some(Preconditioner::Jacobi)
            }
            _ => None,
        }
    }

    /// Fills the system (or, for the iterative solver, its preconditioner)
    /// and the right-hand side.
    pub fn assemble(
        &mut self,
        blocks: &CameraBlocks,
        pattern: &Pattern,
    ) -> std::result::Result<(), NotPositiveDefinite> {
        match self {
            ReducedSystem::Dense(s) => s.assemble(blocks, pattern),
            ReducedSystem::Sparse(s) => s.assemble(blocks, pattern),
            ReducedSystem::Iterative(s) => return s.assemble(blocks),
            ReducedSystem::Folded(s) => return s.assemble(blocks, pattern),
        }
        Ok(())
    }

    /// The shared parameter blocks whose diagonal blocks point elimination
    /// must sum (the folded system's conjugate gradients).
    pub fn shared_plan(&self) -> Option<std::sync::Arc<crate::blocks::SharedPlan>> {
        match self {
            ReducedSystem::Folded(s) => s.shared_plan(),
            _ => None,
        }
    }

    /// The chain whose link blocks point elimination must sum (the chain
    /// preconditioner).
    pub fn chain_plan(&self) -> Option<std::sync::Arc<crate::blocks::ChainPlan>> {
        match self {
            ReducedSystem::Iterative(s) => s.chain_plan(),
            _ => None,
        }
    }

    /// Whether point elimination must form the camera-pair blocks.
    pub fn needs_pairs(&self) -> bool {
        match self {
            ReducedSystem::Iterative(_) => false,
            ReducedSystem::Folded(s) => s.needs_pairs(),
            _ => true,
        }
    }

    /// Solves S x = b; `apply(v, out)` computes S v for the iterative solver.
    pub fn solve(
        &mut self,
        apply: &mut dyn FnMut(&[f64], &mut [f64]),
    ) -> std::result::Result<(), NotPositiveDefinite> {
        match self {
            ReducedSystem::Dense(s) => s.solve(),
            ReducedSystem::Sparse(s) => s.solve(),
            ReducedSystem::Iterative(s) => s.solve(apply),
            ReducedSystem::Folded(s) => s.solve(apply),
        }?;
        // A factor that passed but left the solution non-finite (a pivot at
        // the edge of rounding) is treated like a failed factorisation.
        match self.solution().iter().position(|v| !v.is_finite()) {
            None => Ok(()),
            Some(index) => Err(NotPositiveDefinite::Pivot { index }),
        }
    }

    pub fn solve_again(&mut self, b: &mut [f64], apply: &mut dyn FnMut(&[f64], &mut [f64])) {
        match self {
            ReducedSystem::Dense(s) => s.solve_again(b),
            ReducedSystem::Sparse(s) => s.solve_again(b),
            ReducedSystem::Iterative(s) => s.solve_again(b, apply),
            ReducedSystem::Folded(s) => s.solve_again(b, apply),
        }
    }

    /// Iterations of the last solve: conjugate-gradient steps, or 1 for a
    /// factorisation.
    pub fn last_iterations(&self) -> usize {
        match self {
            ReducedSystem::Iterative(s) => s.last_iterations,
            ReducedSystem::Folded(s) => s.last_iterations(),
            _ => 1,
        }
    }

    pub fn solution(&self) -> &[f64] {
        match self {
            ReducedSystem::Dense(s) => s.solution(),
            ReducedSystem::Sparse(s) => s.solution(),
            ReducedSystem::Iterative(s) => s.solution(),
            ReducedSystem::Folded(s) => s.solution(),
        }
    }
}
