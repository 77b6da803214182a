//! The reduced camera system when cameras share parameters
//! ([`crate::problem::Layout`]): a COLMAP camera's intrinsics, used by
//! every image taken with it.
//!
//! The points are eliminated per camera exactly as without sharing (the
//! chunks' blocks are those of the cameras' full tangent vectors). With P
//! the 0/1 matrix that copies the unknowns into the cameras' parameters
//! (Δc = P Δu; each row has a single 1), the system in the unknowns is
//!
//! ```text
//!     (Pᵀ S P) Δu = Pᵀ b,
//! ```
//!
//! i.e. every element of S is added to the element of its two parameters'
//! unknowns. A shared intrinsics block so collects its own blocks from every
//! image that uses it, and the blocks between itself and those images' poses
//! (from each image's diagonal block) and between pairs of them (from the
//! pair blocks of co-visible images): the coupling the issue's COLMAP layout
//! asks for, with the points eliminated once. The damping is Pᵀ (λD) P =
//! λ·diag(Pᵀ G P) because G is block diagonal per camera, so it is the
//! paper's λ·diag(H) in the unknowns too.
//!
//! The folded system is stored as a scalar lower-triangular compressed-column
//! matrix whose pattern (the unknowns that share a camera or a point) is
//! built once, with for every element of the cameras' blocks the position it
//! is added to. It is solved by dense Cholesky, by faer's sparse Cholesky
//! (symbolic analysis once), or by conjugate gradients on the assembled
//! matrix with the Jacobi preconditioner: the shared blocks couple many
//! cameras, so S is formed in every case (the matrix-free product of the
//! unshared solver would have to unfold and fold every vector anyway).
//! A constant unknown has zero off-diagonal elements and right-hand side
//! and a positive diagonal (one per copy), so its step is exactly 0.

use super::dense::DenseSystem;
use super::iterative::IterativeSystem;
use super::sparse::SparseSystem;
use super::{CameraBlocks, LinearSolver};
use crate::blocks::{NotPositiveDefinite, Pattern};
use crate::error::Result;

/// The high bit of a plan entry: the element lands on the diagonal twice
/// (both copies of a shared parameter in a pair block).
const TWICE: u32 = 1 << 31;

enum Backend {
    Dense(DenseSystem),
    Sparse(SparseSystem),
    Iterative(IterativeSystem),
}

pub(crate) struct FoldedSystem {
    /// The cameras' tangent dimension.
    dim: usize,
    /// Per camera parameter, its unknown.
    unknown: Vec<u32>,
    col_ptr: Vec<usize>,
    row_idx: Vec<usize>,
    values: Vec<f64>,
    /// Per unknown, the position of its diagonal element in `values`.
    diag_at: Vec<usize>,
    /// For every element the cameras' blocks supply, in the order
    /// [`FoldedSystem::assemble`] visits them, its position in `values`
    /// (with [`TWICE`]).
    plan: Vec<u32>,
    rhs: Vec<f64>,
    backend: Backend,
    /// The solution unfolded into the cameras' parameters.
    dc: Vec<f64>,
    /// Scratch: a right-hand side or solution in the unknowns.
    x: Vec<f64>,
}

impl FoldedSystem {
    pub fn new(
        choice: LinearSolver,
        unknown: &[u32],
        num_unknowns: usize,
        dim: usize,
        pattern: &Pattern,
        threads: usize,
    ) -> Result<Self> {
        let n = num_unknowns;
        let nc = unknown.len() / dim;
        let u = |c: usize, k: usize| unknown[c * dim + k] as usize;
        // Every element, in assembly order, as (row, column) in the unknowns.
        let mut elements: Vec<(usize, usize, bool)> = Vec::new();
        for c in 0..nc {
            for k in 0..dim {
                for l in 0..=k {
                    elements.push(lower(u(c, k), u(c, l), false));
                }
            }
        }
        for &(a, b) in &pattern.pairs {
            let (a, b) = (a as usize, b as usize);
            for k in 0..dim {
                for l in 0..dim {
                    elements.push(lower(u(a, k), u(b, l), true));
                }
            }
        }
        let mut rows: Vec<Vec<usize>> = vec![Vec::new(); n];
        for &(r, c, _) in &elements {
            if r != c {
                rows[c].push(r);
            }
        }
        let mut col_ptr = Vec::with_capacity(n + 1);
        let mut row_idx = Vec::new();
        let mut diag_at = Vec::with_capacity(n);
        col_ptr.push(0);
        for (c, list) in rows.iter_mut().enumerate() {
            list.sort_unstable();
            list.dedup();
            diag_at.push(row_idx.len());
            row_idx.push(c);
            row_idx.extend_from_slice(list);
            col_ptr.push(row_idx.len());
        }
        drop(rows);
        let plan = elements
            .iter()
            .map(|&(r, c, twice)| {
                let at = if r == c {
                    diag_at[c]
                } else {
                    let col = &row_idx[col_ptr[c] + 1..col_ptr[c + 1]];
                    col_ptr[c] + 1 + col.binary_search(&r).unwrap_or(0)
                };
                at as u32 | if twice && r == c { TWICE } else { 0 }
            })
            .collect();
        let nnz = row_idx.len();
        let density = 2 * (nnz - n) > n * n.saturating_sub(1) / 2;
        let choice = match choice {
            LinearSolver::Auto if n <= 1500 || (density && n <= 6000) => LinearSolver::Dense,
            LinearSolver::Auto => LinearSolver::Sparse,
            other => other,
        };
        let backend = match choice {
            LinearSolver::Dense => {
                super::check_dense_size(nc, n)?;
                Backend::Dense(DenseSystem::new(n, 1, threads))
            }
            LinearSolver::Iterative => Backend::Iterative(IterativeSystem::new(n, 1)),
            _ => Backend::Sparse(SparseSystem::from_structure(
                1,
                col_ptr.clone(),
                row_idx.clone(),
                (0..n).map(|c| diag_at[c]).collect(),
                Vec::new(),
                threads,
            )?),
        };
        Ok(FoldedSystem {
            dim,
            unknown: unknown.to_vec(),
            values: vec![0.0; nnz],
            col_ptr,
            row_idx,
            diag_at,
            plan,
            rhs: vec![0.0; n],
            backend,
            dc: vec![0.0; unknown.len()],
            x: vec![0.0; n],
        })
    }

    pub fn kind(&self) -> LinearSolver {
        match self.backend {
            Backend::Dense(_) => LinearSolver::Dense,
            Backend::Sparse(_) => LinearSolver::Sparse,
            Backend::Iterative(_) => LinearSolver::Iterative,
        }
    }

    pub fn last_iterations(&self) -> usize {
        match &self.backend {
            Backend::Iterative(s) => s.last_iterations,
            _ => 1,
        }
    }

    /// Adds every element of the cameras' blocks to its unknowns' element,
    /// in the order of [`FoldedSystem::new`]'s plan.
    pub fn assemble(
        &mut self,
        blocks: &CameraBlocks,
        pattern: &Pattern,
    ) -> std::result::Result<(), NotPositiveDefinite> {
        let dim = self.dim;
        let nc = self.unknown.len() / dim;
        self.values.fill(0.0);
        self.rhs.fill(0.0);
        let mut plan = self.plan.iter();
        let values = &mut self.values;
        let mut add = |v: f64| {
            let at = *plan.next().expect("plan covers every element");
            let v = if at & TWICE != 0 { 2.0 * v } else { v };
            values[(at & !TWICE) as usize] += v;
        };
        for c in 0..nc {
            for k in 0..dim {
                for l in 0..=k {
                    add(blocks.diagonal(c, k, l));
                }
            }
        }
        for (p, &(a, b)) in pattern.pairs.iter().enumerate() {
            let (a, b) = (a as usize, b as usize);
            for k in 0..dim {
                for l in 0..dim {
                    add(blocks.pair(p, a, b, k, l));
                }
            }
        }
        for c in 0..nc {
            for k in 0..dim {
                self.rhs[self.unknown[c * dim + k] as usize] += blocks.rhs(c, k);
            }
        }
        self.load()
    }

    /// Hands the assembled matrix to the backend.
    fn load(&mut self) -> std::result::Result<(), NotPositiveDefinite> {
        match &mut self.backend {
            Backend::Dense(s) => s.set_lower(&self.col_ptr, &self.row_idx, &self.values, &self.rhs),
            Backend::Sparse(s) => s.set_values(&self.values, &self.rhs),
            Backend::Iterative(s) => {
                let diag: Vec<f64> = self.diag_at.iter().map(|&i| self.values[i]).collect();
                return s.assemble_diagonal(&diag, &self.rhs);
            }
        }
        Ok(())
    }

    /// Solves the assembled system and unfolds the solution into the
    /// cameras' parameters ([`FoldedSystem::solution`]).
    pub fn solve(&mut self) -> std::result::Result<(), NotPositiveDefinite> {
        let (col_ptr, row_idx, values) = (&self.col_ptr, &self.row_idx, &self.values);
        let x = match &mut self.backend {
            Backend::Dense(s) => {
                s.solve()?;
                s.solution()
            }
            Backend::Sparse(s) => {
                s.solve()?;
                s.solution()
            }
            Backend::Iterative(s) => {
                s.solve(&mut |v, out| symmetric_product(col_ptr, row_idx, values, v, out))?;
                s.solution()
            }
        };
        for (d, &u) in self.dc.iter_mut().zip(&self.unknown) {
            *d = x[u as usize];
        }
        Ok(())
    }

    /// Solves again for the cameras' right-hand side `b` (geodesic
    /// acceleration): folds it, solves with the last factor, unfolds the
    /// solution into `b`.
    pub fn solve_again(&mut self, b: &mut [f64]) {
        self.x.fill(0.0);
        for (v, &u) in b.iter().zip(&self.unknown) {
            self.x[u as usize] += v;
        }
        let (col_ptr, row_idx, values) = (&self.col_ptr, &self.row_idx, &self.values);
        match &mut self.backend {
            Backend::Dense(s) => s.solve_again(&mut self.x),
            Backend::Sparse(s) => s.solve_again(&mut self.x),
            Backend::Iterative(s) => s.solve_again(&mut self.x, &mut |v, out| {
                symmetric_product(col_ptr, row_idx, values, v, out)
            }),
        }
        for (v, &u) in b.iter_mut().zip(&self.unknown) {
            *v = self.x[u as usize];
        }
    }

    /// The last solution, in the cameras' parameters (DIM per camera).
    pub fn solution(&self) -> &[f64] {
        &self.dc
    }
}

/// (row, column) of the lower triangle for the element at (r, c), and
/// whether it comes from a pair block (where both copies of one unknown
/// put the element and its mirror on the diagonal).
fn lower(r: usize, c: usize, from_pair: bool) -> (usize, usize, bool) {
    (r.max(c), r.min(c), from_pair)
}

/// out = A v for the symmetric A stored as its lower triangle in
/// compressed columns (diagonal first in each column).
fn symmetric_product(
    col_ptr: &[usize],
    row_idx: &[usize],
    values: &[f64],
    v: &[f64],
    out: &mut [f64],
) {
    out.fill(0.0);
    for c in 0..col_ptr.len() - 1 {
        let (start, end) = (col_ptr[c], col_ptr[c + 1]);
        out[c] += values[start] * v[c];
        let mut s = 0.0;
        for i in start + 1..end {
            let r = row_idx[i];
            out[r] += values[i] * v[c];
            s += values[i] * v[r];
        }
        out[c] += s;
    }
}
