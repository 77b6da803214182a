//! The reduced camera system as a sparse matrix, solved by faer's sparse
//! Cholesky factorisation. The pattern of S is that of the co-visibility
//! graph (one D×D block per camera and per pair of cameras that see a
//! common point) and does not change between LM iterations, so the
//! symbolic analysis (AMD ordering, elimination tree, supernodes) is done
//! once per problem; each trial refills the values in place and factorises
//! numerically into preallocated storage.
//!
//! Storage is the lower triangle in compressed columns: column (a, k) holds
//! rows (a, l ≥ k) of camera a's diagonal block, then rows (b, 0..D) of every
//! camera b > a that shares a point with a. Parameters held constant have
//! zero rows and columns and a unit diagonal, as in [`super::dense`].

use super::CameraBlocks;
use crate::blocks::NotPositiveDefinite;
use crate::blocks::Pattern;
use crate::error::Error;
use faer::dyn_stack::{MemBuffer, MemStack};
use faer::linalg::cholesky::llt::factor::{LltError, LltRegularization};
use faer::sparse::linalg::cholesky::{
    factorize_symbolic_cholesky, LltRef, SymbolicCholesky, SymmetricOrdering,
};
use faer::sparse::{SparseColMatRef, SymbolicSparseColMatRef};
use faer::{Conj, Mat, Par, Side};

pub(crate) struct SparseSystem {
    dim: usize,
    col_ptr: Vec<usize>,
    row_idx: Vec<usize>,
    values: Vec<f64>,
    /// Start of column (a, k) in `values` (its diagonal entry).
    col_start: Vec<usize>,
    /// For pair p = (a, b) and k: where rows (b, 0..D) of column (a, k) start.
    pair_start: Vec<usize>,
    symbolic: SymbolicCholesky<usize>,
    l_values: Vec<f64>,
    rhs: Mat<f64>,
    buffer: MemBuffer,
    par: Par,
}

impl SparseSystem {
    pub fn new(
        num_cameras: usize,
        dim: usize,
        pattern: &Pattern,
        threads: usize,
    ) -> Result<Self, Error> {
        let n = num_cameras * dim;
        // Partners of each camera, in increasing order, with their pair index.
        let mut partners: Vec<Vec<(usize, usize)>> = vec![Vec::new(); num_cameras];
        for (p, &(a, b)) in pattern.pairs.iter().enumerate() {
            partners[a as usize].push((b as usize, p));
        }
        for list in &mut partners {
            list.sort_unstable();
        }
        let mut col_ptr = Vec::with_capacity(n + 1);
        let mut row_idx = Vec::new();
        let mut col_start = vec![0; n];
        let mut pair_start = vec![0; pattern.pairs.len() * dim];
        col_ptr.push(0);
        for a in 0..num_cameras {
            for k in 0..dim {
                col_start[a * dim + k] = row_idx.len();
                row_idx.extend((k..dim).map(|l| a * dim + l));
                for &(b, p) in &partners[a] {
                    pair_start[p * dim + k] = row_idx.len();
                    row_idx.extend((0..dim).map(|l| b * dim + l));
                }
                col_ptr.push(row_idx.len());
            }
        }
        Self::from_structure(dim, col_ptr, row_idx, col_start, pair_start, threads)
    }

    /// A system of the given lower-triangular compressed-column structure
    /// (each column's diagonal first): the symbolic analysis is done here,
    /// once. `col_start` and `pair_start` locate the blocks for
    /// [`SparseSystem::assemble`]; a caller that fills the values itself
    /// ([`SparseSystem::set_values`]) may leave `pair_start` empty.
    pub fn from_structure(
        dim: usize,
        col_ptr: Vec<usize>,
        row_idx: Vec<usize>,
        col_start: Vec<usize>,
        pair_start: Vec<usize>,
        threads: usize,
    ) -> Result<Self, Error> {
        let n = col_ptr.len() - 1;
        let symbolic_ref = SymbolicSparseColMatRef::new_checked(n, n, &col_ptr, None, &row_idx);
        let symbolic = factorize_symbolic_cholesky(
            symbolic_ref,
            Side::Lower,
            SymmetricOrdering::Amd,
            Default::default(),
        )
        .map_err(|e| Error::InvalidProblem(format!("sparse symbolic Cholesky: {e:?}")))?;
        let par = if threads > 1 {
            Par::rayon(threads)
        } else {
            Par::Seq
        };
        let req = symbolic
            .factorize_numeric_llt_scratch::<f64>(par, Default::default())
            .or(symbolic.solve_in_place_scratch::<f64>(1, par));
        let l_values = vec![0.0; symbolic.len_val()];
        let nnz = row_idx.len();
        Ok(SparseSystem {
            dim,
            values: vec![0.0; nnz],
            col_ptr,
            row_idx,
            col_start,
            pair_start,
            symbolic,
            l_values,
            rhs: Mat::zeros(n, 1),
            buffer: MemBuffer::new(req),
            par,
        })
    }

    /// Fills S and b = −g_c + Σ Wᵀ E⁻¹ g_α (as [`super::dense::DenseSystem::assemble`]).
    pub fn assemble(&mut self, blocks: &CameraBlocks, pattern: &Pattern) {
        let dim = self.dim;
        for c in 0..blocks.fixed.len() {
            for l in 0..dim {
                // Column (c, l), rows (c, k ≥ l): element (k, l) of the block.
                let start = self.col_start[c * dim + l];
                for k in l..dim {
                    self.values[start + (k - l)] = blocks.diagonal(c, k, l);
                }
                self.rhs[(c * dim + l, 0)] = blocks.rhs(c, l);
            }
        }
        for (p, &(a, b)) in pattern.pairs.iter().enumerate() {
            let (a, b) = (a as usize, b as usize);
            for k in 0..dim {
                let start = self.pair_start[p * dim + k];
                for l in 0..dim {
                    self.values[start + l] = blocks.pair(p, a, b, k, l);
                }
            }
        }
    }

    /// Sets the matrix's values (in the order of its structure) and the
    /// right-hand side.
    pub fn set_values(&mut self, values: &[f64], rhs: &[f64]) {
        self.values.copy_from_slice(values);
        for (i, v) in rhs.iter().enumerate() {
            self.rhs[(i, 0)] = *v;
        }
    }

    /// Factorises S numerically and overwrites b with the solution.
    pub fn solve(&mut self) -> Result<(), NotPositiveDefinite> {
        let n = self.rhs.nrows();
        let a = SparseColMatRef::new(
            SymbolicSparseColMatRef::new_checked(n, n, &self.col_ptr, None, &self.row_idx),
            &self.values,
        );
        let stack = MemStack::new(&mut self.buffer);
        self.symbolic
            .factorize_numeric_llt(
                &mut self.l_values,
                a,
                Side::Lower,
                LltRegularization::default(),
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

    fn substitute(&mut self) {
        let llt = LltRef::new(&self.symbolic, &self.l_values);
        let stack = MemStack::new(&mut self.buffer);
        llt.solve_in_place_with_conj(Conj::No, self.rhs.as_mut(), self.par, stack);
    }

    /// Solves S x = b again with the last factor, overwriting `b`.
    pub fn solve_again(&mut self, b: &mut [f64]) {
        for (i, v) in b.iter().enumerate() {
            self.rhs[(i, 0)] = *v;
        }
        self.substitute();
        b.copy_from_slice(self.rhs.col_as_slice(0));
    }

    pub fn solution(&self) -> &[f64] {
        self.rhs.col_as_slice(0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::linear::tests::{assert_close, fixed_unknowns, solve_by_hand, Reduced, D};

    fn system(r: &Reduced) -> SparseSystem {
        SparseSystem::new(r.fixed.len(), D, &r.pattern, 1)
            .expect("the co-visibility structure is valid")
    }

    /// The sparse factorisation solves the hand-built S x = b; the symbolic
    /// analysis done once is reused by a second numeric factorisation of
    /// another system of the same pattern (another damping), which gives
    /// that system's solution, and `solve_again` reuses its factor.
    #[test]
    fn solves_as_a_plain_cholesky_and_reuses_its_symbolic_analysis() {
        let first = Reduced::new(1e-3, false);
        let mut sparse = system(&first);
        sparse.assemble(&first.blocks(), &first.pattern);
        assert_eq!(sparse.solve(), Ok(()));
        let (s, b) = first.by_hand();
        assert_close("first", sparse.solution(), &solve_by_hand(&s, &b), 1e-9);

        let second = Reduced::new(0.5, false);
        sparse.assemble(&second.blocks(), &second.pattern);
        assert_eq!(sparse.solve(), Ok(()));
        let (s, b) = second.by_hand();
        assert_close("second", sparse.solution(), &solve_by_hand(&s, &b), 1e-9);

        let mut other: Vec<f64> = (0..b.len()).map(|i| ((i * 5) as f64).cos()).collect();
        for i in fixed_unknowns(&second.fixed) {
            other[i] = 0.0;
        }
        let expected = solve_by_hand(&s, &other);
        sparse.solve_again(&mut other);
        assert_close("solve_again", &other, &expected, 1e-9);
    }

    /// An indefinite system (a negative damping) is a failed pivot, not a
    /// panic, and the next definite system still solves with the same
    /// symbolic analysis.
    #[test]
    fn an_indefinite_system_fails_and_the_next_one_still_solves() {
        let r = Reduced::new(1e-3, false);
        let mut sparse = system(&r);
        let indefinite = CameraBlocks {
            lambda: -2.0,
            ..r.blocks()
        };
        sparse.assemble(&indefinite, &r.pattern);
        assert!(matches!(
            sparse.solve(),
            Err(NotPositiveDefinite::Pivot { .. })
        ));
        sparse.assemble(&r.blocks(), &r.pattern);
        assert_eq!(sparse.solve(), Ok(()));
        let (s, b) = r.by_hand();
        assert_close(
            "after a failure",
            sparse.solution(),
            &solve_by_hand(&s, &b),
            1e-9,
        );
    }

    /// A structure given by hand (the 1-D Laplacian, tridiagonal 2, −1)
    /// with its values set directly, as the folded system does, solves to
    /// the known solution.
    #[test]
    fn a_hand_written_structure_with_set_values_solves() {
        // Lower triangle by columns, each column's diagonal first.
        let n = 5;
        let mut col_ptr = vec![0];
        let mut row_idx = Vec::new();
        let mut values = Vec::new();
        for j in 0..n {
            row_idx.push(j);
            values.push(2.0);
            if j + 1 < n {
                row_idx.push(j + 1);
                values.push(-1.0);
            }
            col_ptr.push(row_idx.len());
        }
        let mut sparse = SparseSystem::from_structure(1, col_ptr, row_idx, vec![], vec![], 1)
            .expect("a valid structure");
        // x = (1, 2, 3, 4, 5): b = S x = (0, 0, 0, 0, 6).
        sparse.set_values(&values, &[0.0, 0.0, 0.0, 0.0, 6.0]);
        assert_eq!(sparse.solve(), Ok(()));
        for (i, x) in sparse.solution().iter().enumerate() {
            assert!((x - (i + 1) as f64).abs() < 1e-12, "x[{i}] = {x}");
        }
    }
}
