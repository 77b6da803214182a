//! The reduced camera system assembled as a dense matrix and solved by
//! faer's Cholesky factorisation, for problems with few cameras (the
//! dinosaur's S is 324 × 324). The matrix, right-hand side and factorisation
//! workspace are allocated once; each LM trial refills them in place.
//!
//! Assembly adds, in chunk order, the damped camera blocks G_κ + λ·diag,
//! each chunk's −Σ Wᵀ E⁻¹ W, and the pair blocks into the lower triangle
//! (the only one the factorisation reads). Parameters held constant have
//! zero rows and columns; their diagonal is set to 1 so the system stays
//! definite and their step is exactly 0.

use super::CameraBlocks;
use crate::blocks::Pattern;
use faer::dyn_stack::{MemBuffer, MemStack};
use faer::linalg::cholesky::llt;
use faer::linalg::cholesky::llt::factor::LltError;
use faer::{Conj, Mat, Par};

pub(crate) use crate::blocks::NotPositiveDefinite;

pub(crate) struct DenseSystem {
    dim: usize,
    mat: Mat<f64>,
    rhs: Mat<f64>,
    buffer: MemBuffer,
    par: Par,
}

impl DenseSystem {
    pub fn new(num_cameras: usize, dim: usize, threads: usize) -> Self {
        let n = num_cameras * dim;
        // Below a few hundred unknowns threading the factorisation costs more
        // than it saves.
        let par = if n >= 1024 && threads > 1 {
            Par::rayon(threads)
        } else {
            Par::Seq
        };
        let req = llt::factor::cholesky_in_place_scratch::<f64>(n, par, Default::default())
            .or(llt::solve::solve_in_place_scratch::<f64>(n, 1, par));
        DenseSystem {
            dim,
            mat: Mat::zeros(n, n),
            rhs: Mat::zeros(n, 1),
            buffer: MemBuffer::new(req),
            par,
        }
    }

    /// The assembled matrix (lower triangle), before factorisation.
    #[cfg(test)]
    pub fn matrix(&self) -> &Mat<f64> {
        &self.mat
    }

    /// Fills S (lower triangle) and b = −g_c + Σ Wᵀ E⁻¹ g_α.
    pub fn assemble(&mut self, blocks: &CameraBlocks, pattern: &Pattern) {
        let dim = self.dim;
        let nc = blocks.fixed.len();
        for c in 0..nc {
            for k in 0..dim {
                for l in 0..=k {
                    self.mat[(c * dim + k, c * dim + l)] = blocks.diagonal(c, k, l);
                }
                self.rhs[(c * dim + k, 0)] = blocks.rhs(c, k);
            }
        }
        // Blocks of camera pairs nobody sees together stay zero: clear every
        // off-diagonal block first (the factorisation overwrote them), then
        // add the pairs.
        for c in 0..nc {
            for r in (c + 1) * dim..nc * dim {
                for k in 0..dim {
                    self.mat[(r, c * dim + k)] = 0.0;
                }
            }
        }
        for (p, &(a, b)) in pattern.pairs.iter().enumerate() {
            let (a, b) = (a as usize, b as usize);
            for k in 0..dim {
                for l in 0..dim {
                    // Block (a, b) holds S_ab[k][l]; the lower triangle is (b, a).
                    self.mat[(b * dim + l, a * dim + k)] = blocks.pair(p, a, b, k, l);
                }
            }
        }
    }

    /// Clears the lower triangle of S (the factorisation overwrote it) and
    /// hands it out with the right-hand side, for a caller that adds the
    /// elements itself (the folded system of shared parameters).
    pub fn clear_lower(&mut self) -> (&mut Mat<f64>, &mut Mat<f64>) {
        let n = self.mat.nrows();
        for c in 0..n {
            self.mat.col_as_slice_mut(c)[c..].fill(0.0);
            self.rhs[(c, 0)] = 0.0;
        }
        (&mut self.mat, &mut self.rhs)
    }

    /// Solves S x = b again with the factor of the last successful
    /// [`DenseSystem::solve`], overwriting `b` with x.
    pub fn solve_again(&mut self, b: &mut [f64]) {
        for (i, v) in b.iter().enumerate() {
            self.rhs[(i, 0)] = *v;
        }
        self.substitute();
        b.copy_from_slice(self.rhs.col_as_slice(0));
    }

    /// rhs ← (L Lᵀ)⁻¹ rhs with the factor in `mat`.
    fn substitute(&mut self) {
        let stack = MemStack::new(&mut self.buffer);
        llt::solve::solve_in_place_with_conj(
            self.mat.as_ref(),
            Conj::No,
            self.rhs.as_mut(),
            self.par,
            stack,
        );
    }

    /// The solution of the last [`DenseSystem::solve`].
    pub fn solution(&self) -> &[f64] {
        self.rhs.col_as_slice(0)
    }

    /// Factorises S in place and overwrites b with the solution.
    pub fn solve(&mut self) -> Result<(), NotPositiveDefinite> {
        let stack = MemStack::new(&mut self.buffer);
        llt::factor::cholesky_in_place(
            self.mat.as_mut(),
            Default::default(),
            self.par,
            stack,
            Default::default(),
        )
        .map_err(|e| match e {
            LltError::NonPositivePivot { index } => NotPositiveDefinite::Pivot { index },
        })?;
        self.substitute();
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::linear::tests::{assert_close, solve_by_hand, Reduced, D};

    /// Assembly writes S's lower triangle exactly as the blocks give it,
    /// and the factorisation solves S x = b as a textbook Cholesky does.
    #[test]
    fn assembles_the_lower_triangle_and_solves_as_a_plain_cholesky() {
        let r = Reduced::new(1e-3, false);
        let (s, b) = r.by_hand();
        let n = b.len();
        let mut dense = DenseSystem::new(r.fixed.len(), D, 1);
        dense.assemble(&r.blocks(), &r.pattern);
        let m = dense.matrix();
        for i in 0..n {
            for j in 0..=i {
                assert_eq!(m[(i, j)], s[i * n + j], "element ({i}, {j})");
            }
        }
        assert_eq!(dense.solve(), Ok(()));
        assert_close("dense", dense.solution(), &solve_by_hand(&s, &b), 1e-9);
    }

    /// The system is refilled in place every trial: after a factorisation
    /// overwrote it, a second assembly at another damping gives that
    /// damping's solution, and `solve_again` reuses the factor for another
    /// right-hand side.
    #[test]
    fn refilled_after_a_factorisation_it_solves_the_new_system() {
        let first = Reduced::new(1e-3, false);
        let second = Reduced::new(0.5, false);
        let mut dense = DenseSystem::new(first.fixed.len(), D, 1);
        dense.assemble(&first.blocks(), &first.pattern);
        assert_eq!(dense.solve(), Ok(()));
        dense.assemble(&second.blocks(), &second.pattern);
        assert_eq!(dense.solve(), Ok(()));
        let (s, b) = second.by_hand();
        assert_close(
            "second assembly",
            dense.solution(),
            &solve_by_hand(&s, &b),
            1e-9,
        );
        let mut other: Vec<f64> = (0..b.len()).map(|i| ((i * 7) as f64).sin()).collect();
        for i in crate::linear::tests::fixed_unknowns(&second.fixed) {
            other[i] = 0.0;
        }
        let expected = solve_by_hand(&s, &other);
        dense.solve_again(&mut other);
        assert_close("solve_again", &other, &expected, 1e-9);
    }

    /// A system that is not positive definite (here a negative damping)
    /// is reported as a failed pivot, not solved and not a panic.
    #[test]
    fn an_indefinite_system_is_a_failed_pivot() {
        let r = Reduced::new(1e-3, false);
        let blocks = CameraBlocks {
            lambda: -2.0,
            ..r.blocks()
        };
        let mut dense = DenseSystem::new(r.fixed.len(), D, 1);
        dense.assemble(&blocks, &r.pattern);
        assert!(matches!(
            dense.solve(),
            Err(NotPositiveDefinite::Pivot { .. })
        ));
    }
}
