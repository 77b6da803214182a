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

/// The largest dense reduced camera system lieba allocates (8 GiB: 32 768
/// unknowns, about 3 640 cameras of 9 parameters). `auto` chooses dense up
/// to 2500 unknowns only (see `ReducedSystem::new`).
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

#[cfg(test)]
pub(crate) mod tests {
    //! The reduced camera system of a small problem, built element by
    //! element from [`CameraBlocks`] and solved by a textbook Cholesky
    //! factorisation: what the solvers of this module (and the tests of
    //! `dense`, `sparse` and `iterative`) are checked against.

    use super::*;
    use crate::blocks::ChainPlan;
    use crate::camera::{CameraModel, KanataniCamera};
    use crate::loss::Loss;
    use crate::schur::schur_equals_dense;
    use std::sync::Arc;

    pub(crate) const D: usize = KanataniCamera::DIM;

    /// The 4-camera problem of `schur_equals_dense`, evaluated and its
    /// points eliminated in two chunks: the pieces of its S.
    pub(crate) struct Reduced {
        pub pattern: Pattern,
        pub chunks: Vec<Chunk>,
        pub g: Vec<f64>,
        pub gd: Vec<f64>,
        pub gc: Vec<f64>,
        pub fixed: Vec<u32>,
        pub lambda: f64,
    }

    impl Reduced {
        /// At damping `lambda`, with camera 1's pose and camera 2's t_x
        /// held (the gauge's 7) and camera 3's f; the chunks form the pair
        /// blocks, or with `chain` the chain preconditioner's blocks
        /// instead (as for the iterative solver).
        pub(crate) fn new(lambda: f64, chain: bool) -> Self {
            let problem = schur_equals_dense::problem();
            let nc = problem.num_cameras();
            let mut fixed = vec![0u32; nc];
            fixed[0] = 0b111_111_000;
            fixed[1] = 1 << 3;
            fixed[2] = 1 << 0;
            let pattern = Pattern::new(&problem);
            let mut chunks = Chunk::split(&problem, &pattern, 2, !chain, None);
            if chain {
                let plan = Arc::new(ChainPlan::new(&pattern, nc));
                for ch in &mut chunks {
                    ch.set_chain(Arc::clone(&plan), D);
                }
            }
            let (mut g, mut gd, mut gc) =
                (vec![0.0; D * D * nc], vec![0.0; D * nc], vec![0.0; D * nc]);
            for ch in &mut chunks {
                ch.evaluate(&problem, &fixed, &Loss::Trivial, false)
                    .expect("every point is in front of its cameras");
                for i in 0..g.len() {
                    g[i] += ch.g[i];
                }
                for i in 0..gd.len() {
                    gd[i] += ch.g_diag_gn[i];
                    gc[i] += ch.gc[i];
                }
                ch.eliminate(&problem, &pattern, lambda, false, !chain)
                    .expect("the damped point blocks are definite");
            }
            Reduced {
                pattern,
                chunks,
                g,
                gd,
                gc,
                fixed,
                lambda,
            }
        }

        pub(crate) fn blocks(&self) -> CameraBlocks<'_> {
            CameraBlocks {
                dim: D,
                g: &self.g,
                g_diag_gn: &self.gd,
                gc: &self.gc,
                lambda: self.lambda,
                fixed: &self.fixed,
                chunks: &self.chunks,
            }
        }

        /// S (both triangles, row-major) and b, element by element from
        /// the blocks (not for a `chain` system, which has no pair blocks).
        pub(crate) fn by_hand(&self) -> (Vec<f64>, Vec<f64>) {
            let blocks = self.blocks();
            let n = self.fixed.len() * D;
            let (mut s, mut b) = (vec![0.0; n * n], vec![0.0; n]);
            for c in 0..self.fixed.len() {
                for k in 0..D {
                    for l in 0..=k {
                        let v = blocks.diagonal(c, k, l);
                        s[(c * D + k) * n + c * D + l] = v;
                        s[(c * D + l) * n + c * D + k] = v;
                    }
                    b[c * D + k] = blocks.rhs(c, k);
                }
            }
            for (p, &(a, bc)) in self.pattern.pairs.iter().enumerate() {
                let (a, bc) = (a as usize, bc as usize);
                for k in 0..D {
                    for l in 0..D {
                        let v = blocks.pair(p, a, bc, k, l);
                        s[(a * D + k) * n + bc * D + l] = v;
                        s[(bc * D + l) * n + a * D + k] = v;
                    }
                }
            }
            (s, b)
        }
    }

    /// x = S⁻¹ b by the small dense Cholesky (`linear::small`, no faer) of
    /// the full, row-major `s`.
    pub(crate) fn solve_by_hand(s: &[f64], b: &[f64]) -> Vec<f64> {
        let n = b.len();
        let mut l = s.to_vec();
        let pivot = super::small::cholesky_in_place(&mut l, n, 0.0);
        assert_eq!(pivot, Ok(()), "the hand-built S is positive definite");
        let mut y = b.to_vec();
        super::small::solve_factored(&l, n, &mut y);
        y
    }

    /// out = S v for the full, row-major `s`.
    pub(crate) fn times(s: &[f64], v: &[f64], out: &mut [f64]) {
        let n = v.len();
        for (i, o) in out.iter_mut().enumerate() {
            *o = (0..n).map(|j| s[i * n + j] * v[j]).sum();
        }
    }

    /// ‖b − S x‖ / ‖b‖.
    pub(crate) fn relative_residual(s: &[f64], x: &[f64], b: &[f64]) -> f64 {
        let mut sx = vec![0.0; b.len()];
        times(s, x, &mut sx);
        let r2: f64 = b.iter().zip(&sx).map(|(b, v)| (b - v) * (b - v)).sum();
        let b2: f64 = b.iter().map(|v| v * v).sum();
        (r2 / b2).sqrt()
    }

    /// Every entry of `x` within `rel` × the largest of `expected`.
    pub(crate) fn assert_close(what: &str, x: &[f64], expected: &[f64], rel: f64) {
        assert_eq!(x.len(), expected.len(), "{what}: length");
        let scale = expected.iter().map(|v| v.abs()).fold(0.0, f64::max);
        assert!(scale > 0.0, "{what}: the expected solution is zero");
        for (i, (a, e)) in x.iter().zip(expected).enumerate() {
            assert!(
                (a - e).abs() <= rel * scale,
                "{what}: unknown {i} is {a:e}, expected {e:e} (scale {scale:e})"
            );
        }
    }

    /// The unknowns of the constant parameters of `fixed`.
    pub(crate) fn fixed_unknowns(fixed: &[u32]) -> Vec<usize> {
        (0..fixed.len() * D)
            .filter(|&i| fixed[i / D] & (1 << (i % D)) != 0)
            .collect()
    }

    /// Dense and sparse Cholesky give the hand-built system's solution;
    /// conjugate gradients meet their forcing term ‖b − S x‖ ≤ 0.1‖b‖; all
    /// three leave the constant parameters' steps exactly 0.
    #[test]
    fn every_solver_solves_the_hand_built_system() {
        let r = Reduced::new(1e-3, false);
        let (s, b) = r.by_hand();
        let expected = solve_by_hand(&s, &b);
        assert!(relative_residual(&s, &expected, &b) < 1e-12);
        let nc = r.fixed.len();
        for choice in [
            LinearSolver::Dense,
            LinearSolver::Sparse,
            LinearSolver::Iterative,
        ] {
            let mut rs = ReducedSystem::new(choice, Preconditioner::Jacobi, nc, D, &r.pattern, 1)
                .expect("a small system");
            assert_eq!(rs.kind(), choice);
            assert_eq!(rs.assemble(&r.blocks(), &r.pattern), Ok(()));
            let mut apply = |v: &[f64], out: &mut [f64]| times(&s, v, out);
            assert_eq!(rs.solve(&mut apply), Ok(()), "{choice:?}");
            let x = rs.solution();
            if choice == LinearSolver::Iterative {
                let rel = relative_residual(&s, x, &b);
                assert!(rel <= 0.1 + 1e-12, "CG stopped at relative residual {rel}");
                assert!(rs.last_iterations() >= 1);
            } else {
                assert_close(&format!("{choice:?}"), x, &expected, 1e-9);
                assert_eq!(rs.last_iterations(), 1);
            }
            for i in fixed_unknowns(&r.fixed) {
                assert_eq!(x[i], 0.0, "{choice:?}: constant unknown {i}");
            }
        }
    }

    /// `auto` chooses as `LinearSolver::Auto` documents: dense up to 1500
    /// unknowns, or 2500 when most camera pairs are co-visible; beyond,
    /// sparse, or iterative when most pairs are co-visible.
    #[test]
    fn auto_chooses_by_size_and_co_visibility() {
        let r = Reduced::new(1e-3, false);
        let pattern = &r.pattern;
        // Every pair of the 4 cameras sees a common point.
        assert_eq!(pattern.pairs.len(), 6);
        let auto = |nc: usize, dim: usize| {
            ReducedSystem::new(
                LinearSolver::Auto,
                Preconditioner::Jacobi,
                nc,
                dim,
                pattern,
                1,
            )
            .map(|s| s.kind())
        };
        assert_eq!(auto(4, D).ok(), Some(LinearSolver::Dense));
        // 100 cameras, 6 co-visible pairs of 4950: sparse pattern.
        assert_eq!(auto(100, 15).ok(), Some(LinearSolver::Dense)); // 1500 unknowns
        assert_eq!(auto(100, 16).ok(), Some(LinearSolver::Sparse)); // 1600
                                                                    // 4 cameras, every pair co-visible: dense pattern.
        assert_eq!(auto(4, 625).ok(), Some(LinearSolver::Dense)); // 2500
        assert_eq!(auto(4, 626).ok(), Some(LinearSolver::Iterative)); // 2504
        let it = ReducedSystem::new(
            LinearSolver::Iterative,
            Preconditioner::Jacobi,
            4,
            D,
            pattern,
            1,
        )
        .expect("a small system");
        assert_eq!(it.preconditioner(), Some(Preconditioner::Jacobi));
        assert!(!it.needs_pairs(), "CG never forms the pair blocks");
        let dense = ReducedSystem::new(
            LinearSolver::Dense,
            Preconditioner::Jacobi,
            4,
            D,
            pattern,
            1,
        )
        .expect("a small system");
        assert_eq!(dense.preconditioner(), None);
        assert!(dense.needs_pairs());
    }

    /// A dense system beyond 8 GiB is refused with an error before
    /// anything is allocated; 2¹⁵ unknowns (exactly 8 GiB) is allowed.
    #[test]
    fn a_dense_system_beyond_eight_gib_is_an_error() {
        assert!(check_dense_size(3641, 32768).is_ok());
        match check_dense_size(3641, 32769) {
            Err(Error::DenseTooLarge {
                cameras,
                gib,
                max_gib,
            }) => {
                assert_eq!(cameras, 3641);
                assert_eq!(max_gib, 8.0);
                assert!(gib > 8.0, "{gib} GiB");
            }
            other => panic!("expected DenseTooLarge, got {other:?}"),
        }
        let r = Reduced::new(1e-3, false);
        // 10 000 cameras of 9 parameters: 60 GiB.
        let refused = ReducedSystem::new(
            LinearSolver::Dense,
            Preconditioner::Jacobi,
            10_000,
            D,
            &r.pattern,
            1,
        );
        assert!(matches!(
            refused,
            Err(Error::DenseTooLarge {
                cameras: 10_000,
                ..
            })
        ));
    }

    /// A NaN in a camera block is reported by every solver as a failed
    /// solve (the trial is then rejected), never returned as a step.
    #[test]
    fn a_nan_in_the_system_fails_the_solve() {
        let mut r = Reduced::new(1e-3, false);
        // Camera 4's f–f element (free; camera 3's f is held).
        r.g[3 * D * D] = f64::NAN;
        let (s, _) = r.by_hand();
        for choice in [
            LinearSolver::Dense,
            LinearSolver::Sparse,
            LinearSolver::Iterative,
        ] {
            let mut rs = ReducedSystem::new(choice, Preconditioner::Jacobi, 4, D, &r.pattern, 1)
                .expect("a small system");
            let mut apply = |v: &[f64], out: &mut [f64]| times(&s, v, out);
            let solved = rs
                .assemble(&r.blocks(), &r.pattern)
                .and_then(|()| rs.solve(&mut apply));
            assert!(solved.is_err(), "{choice:?}: {solved:?}");
        }
    }
}
