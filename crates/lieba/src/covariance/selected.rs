//! Takahashi's selected inverse of S on its sparse Cholesky factor's
//! pattern, for camera systems too large to invert whole.

use super::linalg::MIN_PIVOT;
use faer::dyn_stack::{MemBuffer, MemStack};
use faer::linalg::cholesky::llt::factor::LltError;
use faer::{Conj, Mat, Par};

/// S⁻¹ on the pattern of S's sparse Cholesky factor, by Takahashi's
/// recursion: with S = L Lᵀ (after the fill-reducing permutation) and R_j
/// the rows below the diagonal of L's column j, from the last column to the
/// first,
///
/// ```text
///     Z_ij = −(1/L_jj) Σ_{k∈R_j} L_kj Z_ik     (i ∈ R_j)
///     Z_jj = 1/L_jj² − (1/L_jj) Σ_{k∈R_j} L_kj Z_kj
/// ```
///
/// Every Z_ik needed lies on L's pattern (the filled graph is chordal), and
/// that pattern holds every block of S: all that the cameras' and points'
/// covariances read. The work is Σ_j |R_j|², not n³.
pub(crate) struct SelectedInverse {
    n: usize,
    /// L's columns, rows sorted (diagonal first), in the permuted order.
    col_ptr: Vec<usize>,
    rows: Vec<usize>,
    l: Vec<f64>,
    z: Vec<f64>,
    /// Permuted index of each original index.
    to_permuted: Vec<usize>,
    /// The scaling of S to a unit diagonal (original order): S⁻¹ =
    /// D Z̃ D with D = diag(d).
    d: Vec<f64>,
    symbolic: faer::sparse::linalg::cholesky::SymbolicCholesky<usize>,
    l_values: Vec<f64>,
}

impl SelectedInverse {
    /// From the lower triangle of S as (row, column, value), row ≥ column
    /// (repeats are added). Err(pivot) when S is not positive definite.
    pub fn new(n: usize, mut lower: Vec<(usize, usize, f64)>) -> std::result::Result<Self, usize> {
        use faer::sparse::linalg::cholesky::{
            factorize_symbolic_cholesky, CholeskySymbolicParams, SymbolicCholeskyRaw,
            SymmetricOrdering,
        };
        use faer::sparse::linalg::SupernodalThreshold;
        use faer::sparse::{SparseColMatRef, SymbolicSparseColMatRef};
        // Scaled to a unit diagonal (as the dense inverse is), so that a
        // pivot of rounding size means a singular direction.
        let mut diag = vec![0.0; n];
        for &(r, c, v) in &lower {
            if r == c {
                diag[r] += v;
            }
        }
        if let Some(i) = diag.iter().position(|&v| !(v > 0.0) || !v.is_finite()) {
            return Err(i);
        }
        let d: Vec<f64> = diag.iter().map(|v| 1.0 / v.sqrt()).collect();
        for t in lower.iter_mut() {
            t.2 *= d[t.0] * d[t.1];
        }
        lower.sort_by_key(|&(r, c, _)| (c, r));
        let mut col_ptr = vec![0usize; n + 1];
        let mut row_idx = Vec::with_capacity(lower.len());
        let mut values: Vec<f64> = Vec::with_capacity(lower.len());
        let mut last = (usize::MAX, usize::MAX);
        for &(r, c, v) in &lower {
            if (r, c) == last {
                *values.last_mut().unwrap() += v;
                continue;
            }
            last = (r, c);
            row_idx.push(r);
            values.push(v);
            col_ptr[c + 1] += 1;
        }
        for c in 0..n {
            col_ptr[c + 1] += col_ptr[c];
        }
        let pattern = SymbolicSparseColMatRef::new_checked(n, n, &col_ptr, None, &row_idx);
        let params = CholeskySymbolicParams {
            supernodal_flop_ratio_threshold: SupernodalThreshold::FORCE_SIMPLICIAL,
            ..Default::default()
        };
        let symbolic =
            factorize_symbolic_cholesky(pattern, faer::Side::Lower, SymmetricOrdering::Amd, params)
                .map_err(|_| 0usize)?;
        let par = Par::Seq;
        let req = symbolic.factorize_numeric_llt_scratch::<f64>(par, Default::default());
        let mut buffer = MemBuffer::new(req);
        let mut l_values = vec![0.0; symbolic.len_val()];
        let a = SparseColMatRef::new(pattern, &values);
        symbolic
            .factorize_numeric_llt(
                &mut l_values,
                a,
                faer::Side::Lower,
                Default::default(),
                par,
                MemStack::new(&mut buffer),
                Default::default(),
            )
            .map_err(|e| match e {
                // faer's index is the permuted column + 1.
                LltError::NonPositivePivot { index } => {
                    let k = index.saturating_sub(1).min(n.saturating_sub(1));
                    symbolic.perm().map_or(k, |p| p.arrays().0[k])
                }
            })?;
        let SymbolicCholeskyRaw::Simplicial(simplicial) = symbolic.raw() else {
            return Err(0);
        };
        let (lp, li) = (simplicial.col_ptr(), simplicial.row_idx());
        let mut out_ptr = vec![0usize; n + 1];
        let (mut rows, mut l) = (Vec::with_capacity(li.len()), Vec::with_capacity(li.len()));
        for j in 0..n {
            let mut col: Vec<(usize, f64)> =
                (lp[j]..lp[j + 1]).map(|p| (li[p], l_values[p])).collect();
            col.sort_by_key(|x| x.0);
            if col.first().map(|x| x.0) != Some(j) || !(col[0].1 * col[0].1 > MIN_PIVOT) {
                return Err(symbolic.perm().map_or(j, |p| p.arrays().0[j]));
            }
            rows.extend(col.iter().map(|x| x.0));
            l.extend(col.iter().map(|x| x.1));
            out_ptr[j + 1] = rows.len();
        }
        let mut to_permuted: Vec<usize> = (0..n).collect();
        if let Some(perm) = symbolic.perm() {
            let (fwd, _) = perm.arrays();
            for (p, &o) in fwd.iter().enumerate() {
                to_permuted[o] = p;
            }
        }
        let mut s = SelectedInverse {
            n,
            col_ptr: out_ptr,
            z: vec![0.0; rows.len()],
            rows,
            l,
            to_permuted,
            d,
            symbolic,
            l_values,
        };
        s.recurse();
        if !s.z.iter().all(|v| v.is_finite()) {
            return Err(0);
        }
        Ok(s)
    }

    /// Position of (r, c), r ≥ c (permuted), on the pattern.
    fn position(&self, r: usize, c: usize) -> Option<usize> {
        let (a, b) = (self.col_ptr[c], self.col_ptr[c + 1]);
        self.rows[a..b].binary_search(&r).ok().map(|k| a + k)
    }

    fn recurse(&mut self) {
        for j in (0..self.n).rev() {
            let (a, b) = (self.col_ptr[j], self.col_ptr[j + 1]);
            let d = self.l[a];
            // Off-diagonal entries of column j first (they need only later
            // columns), then the diagonal.
            for t in a + 1..b {
                let i = self.rows[t];
                let mut sum = 0.0;
                for q in a + 1..b {
                    let k = self.rows[q];
                    let (r, c) = (i.max(k), i.min(k));
                    let at = self.position(r, c).expect("the filled pattern is closed");
                    sum += self.l[q] * self.z[at];
                }
                self.z[t] = -sum / d;
            }
            let mut sum = 0.0;
            for q in a + 1..b {
                sum += self.l[q] * self.z[q];
            }
            self.z[a] = 1.0 / (d * d) - sum / d;
        }
    }

    /// (S⁻¹)_ij in the original order, if it is on the pattern.
    pub fn get(&self, i: usize, j: usize) -> Option<f64> {
        let (p, q) = (self.to_permuted[i], self.to_permuted[j]);
        self.position(p.max(q), p.min(q))
            .map(|at| self.d[i] * self.d[j] * self.z[at])
    }

    /// Overwrites `x` (n × k, column-major) with S⁻¹ x.
    pub fn solve(&self, x: &mut Mat<f64>) {
        let llt = faer::sparse::linalg::cholesky::LltRef::new(&self.symbolic, &self.l_values);
        let req = self
            .symbolic
            .solve_in_place_scratch::<f64>(x.ncols(), Par::Seq);
        let mut buffer = MemBuffer::new(req);
        for j in 0..x.ncols() {
            for i in 0..self.n {
                x[(i, j)] *= self.d[i];
            }
        }
        llt.solve_in_place_with_conj(Conj::No, x.as_mut(), Par::Seq, MemStack::new(&mut buffer));
        for j in 0..x.ncols() {
            for i in 0..self.n {
                x[(i, j)] *= self.d[i];
            }
        }
    }
}

#[cfg(test)]
mod selected_inverse_tests {
    use super::*;
    use crate::covariance::linalg::spd_inverse;

    /// Takahashi's entries equal the dense inverse's on the pattern, and
    /// solves agree with it, for a banded-plus-arrow matrix.
    #[test]
    fn takahashi_equals_the_dense_inverse_on_the_pattern() {
        let n = 30;
        let mut lower = Vec::new();
        let mut dense = Mat::<f64>::zeros(n, n);
        let mut add = |r: usize, c: usize, v: f64, lower: &mut Vec<(usize, usize, f64)>| {
            lower.push((r.max(c), r.min(c), v));
            dense[(r, c)] += v;
            if r != c {
                dense[(c, r)] += v;
            }
        };
        for i in 0..n {
            add(i, i, 10.0 + i as f64 * 0.1, &mut lower);
            if i + 1 < n {
                add(i + 1, i, -1.0 + 0.01 * i as f64, &mut lower);
            }
            if i + 7 < n && i % 3 == 0 {
                add(i + 7, i, 0.5, &mut lower);
            }
            if i > 0 && i % 5 == 0 {
                add(n - 1, i, 0.3, &mut lower);
            }
        }
        let sel = SelectedInverse::new(n, lower.clone()).unwrap();
        let inv = spd_inverse(dense.clone(), 1).unwrap();
        let mut checked = 0;
        for &(r, c, _) in &lower {
            let z = sel.get(r, c).expect("S's pattern is on L's");
            assert!(
                (z - inv[(r, c)]).abs() <= 1e-12 * inv[(r, r)].abs(),
                "({r}, {c})"
            );
            checked += 1;
        }
        assert!(checked > n);
        let mut x = Mat::<f64>::identity(n, n);
        sel.solve(&mut x);
        for i in 0..n {
            for j in 0..n {
                assert!((x[(i, j)] - inv[(i, j)]).abs() <= 1e-12);
            }
        }
    }
}
