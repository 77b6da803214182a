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
//! Three solvers, as for unshared cameras:
//!
//! * dense Cholesky: the elements are added at their unknowns' indices;
//! * faer's sparse Cholesky on a scalar lower-triangular compressed-column
//!   matrix whose pattern (the unknowns that share a camera or a point) is
//!   built once from the blocks, with for every element of the cameras'
//!   blocks the position it is added to (symbolic analysis once);
//! * conjugate gradients on Pᵀ S P applied matrix-free (P x, then the
//!   cameras' S, then Pᵀ: no pair blocks are formed), preconditioned by the
//!   diagonal of Pᵀ S P from the cameras' diagonal blocks.
//!
//! A constant unknown has zero off-diagonal elements and right-hand side
//! and a positive diagonal (one per copy), so its step is exactly 0.

use super::dense::DenseSystem;
use super::iterative::IterativeSystem;
use super::sparse::SparseSystem;
use super::{CameraBlocks, LinearSolver};
use crate::blocks::{NotPositiveDefinite, Pattern, SharedPlan};
use crate::error::Result;
use std::sync::Arc;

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
    values: Vec<f64>,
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
    /// Scratch: the pair blocks summed over the chunks.
    pair_sum: Vec<f64>,
    /// Scratch of the matrix-free product: a vector in the cameras'
    /// parameters and its product.
    v: Vec<f64>,
    out: Vec<f64>,
    /// Conjugate gradients' preconditioner (empty for the other solvers).
    jacobi: Jacobi,
}

/// The block-Jacobi preconditioner of the folded system: the inverses of
/// its diagonal blocks, one per parameter block. A block that one camera
/// owns is that camera's diagonal block of S restricted to it; a shared
/// block is exact too, from the sums that elimination forms with
/// [`SharedPlan`] (without them, the pair blocks' share would be missing,
/// and it is what the flat directions of shared intrinsics are made of).
#[derive(Default)]
struct Jacobi {
    shared: Option<Arc<SharedPlan>>,
    /// Per camera parameter, its block.
    block_of: Vec<u32>,
    block_start: Vec<u32>,
    /// Per block, where its matrix is gathered in `values` (n_b² each).
    block_at: Vec<usize>,
    values: Vec<f64>,
    /// Per unknown, whether it is constant.
    constant: Vec<bool>,
}

impl FoldedSystem {
    /// `unknown`: per camera parameter its unknown; `block_start`: the
    /// unknowns of block b are `block_start[b]..block_start[b + 1]`.
    pub fn new(
        choice: LinearSolver,
        unknown: &[u32],
        block_start: &[u32],
        dim: usize,
        pattern: &Pattern,
        threads: usize,
    ) -> Result<Self> {
        let nb = block_start.len() - 1;
        let n = block_start[nb] as usize;
        let nc = unknown.len() / dim;
        // Dense up to 1000 unknowns, conjugate gradients beyond: forming
        // the pair blocks is what costs with shared intrinsics (every pair
        // block carries them), and CG needs none. 300 COLMAP images sharing
        // one OPENCV camera (1806 unknowns; bench/colmap.py large/shared/
        // OPENCV, 2 threads): COLMAP's final cost after 0.93 s dense, 0.50 s
        // iterative. A dense system is filled by the unknowns' indices
        // themselves; the compressed columns and the plan are for the
        // sparse solver.
        let choice = match choice {
            LinearSolver::Auto if n <= 1000 => LinearSolver::Dense,
            LinearSolver::Auto => LinearSolver::Iterative,
            other => other,
        };
        let mut block_of = vec![0u32; n];
        for b in 0..nb {
            for u in block_start[b]..block_start[b + 1] {
                block_of[u as usize] = b as u32;
            }
        }
        if matches!(choice, LinearSolver::Dense | LinearSolver::Iterative) {
            let mut jacobi = Jacobi::default();
            let backend = if choice == LinearSolver::Dense {
                super::check_dense_size(nc, n)?;
                Backend::Dense(DenseSystem::new(n, 1, threads))
            } else {
                let starts: Vec<usize> = block_start.iter().map(|&s| s as usize).collect();
                let mut at = Vec::with_capacity(nb + 1);
                let mut total = 0;
                for b in 0..nb {
                    at.push(total);
                    total += (starts[b + 1] - starts[b]).pow(2);
                }
                at.push(total);
                jacobi = Jacobi {
                    shared: SharedPlan::new(unknown, block_start, dim).map(Arc::new),
                    block_of: unknown.iter().map(|&u| block_of[u as usize]).collect(),
                    block_start: block_start.to_vec(),
                    block_at: at,
                    values: vec![0.0; total],
                    constant: vec![false; n],
                };
                Backend::Iterative(IterativeSystem::with_blocks(&starts))
            };
            return Ok(FoldedSystem {
                dim,
                unknown: unknown.to_vec(),
                values: Vec::new(),
                plan: Vec::new(),
                rhs: vec![0.0; n],
                backend,
                dc: vec![0.0; unknown.len()],
                x: vec![0.0; n],
                // The dense fold sums the chunks' pair blocks; CG forms none.
                pair_sum: if choice == LinearSolver::Dense {
                    vec![0.0; pattern.pairs.len() * dim * dim]
                } else {
                    Vec::new()
                },
                v: vec![0.0; unknown.len()],
                out: vec![0.0; unknown.len()],
                jacobi,
            });
        }
        let u = |c: usize, k: usize| unknown[c * dim + k] as usize;
        // The block pattern: per column block, the row blocks below it that
        // share a camera or a point with it.
        let mut below: Vec<Vec<u32>> = vec![Vec::new(); nb];
        let mut link = |r: usize, c: usize| {
            let (br, bc) = (block_of[r], block_of[c]);
            if br != bc {
                below[br.min(bc) as usize].push(br.max(bc));
            }
        };
        // Every camera has the same groups: it is enough to link each
        // group's first parameter with each other group's.
        let firsts: Vec<usize> = (0..dim)
            .filter(|&k| k == 0 || block_of[u(0, k)] != block_of[u(0, k - 1)])
            .collect();
        for c in 0..nc {
            for &k in &firsts {
                for &l in &firsts {
                    link(u(c, k), u(c, l));
                }
            }
        }
        for &(a, b) in &pattern.pairs {
            for &k in &firsts {
                for &l in &firsts {
                    link(u(a as usize, k), u(b as usize, l));
                }
            }
        }
        for list in &mut below {
            list.sort_unstable();
            list.dedup();
        }
        // Scalar compressed columns: column j of block B holds B's rows
        // j.. (its diagonal block's lower part), then every block below B.
        let size = |b: usize| (block_start[b + 1] - block_start[b]) as usize;
        let mut col_ptr = Vec::with_capacity(n + 1);
        let mut row_idx = Vec::new();
        col_ptr.push(0);
        for (b, list) in below.iter().enumerate() {
            for c in block_start[b] as usize..block_start[b + 1] as usize {
                row_idx.extend(c..block_start[b + 1] as usize);
                for &r in list {
                    row_idx.extend(
                        block_start[r as usize] as usize..block_start[r as usize + 1] as usize,
                    );
                }
                col_ptr.push(row_idx.len());
            }
        }
        // Where the element (r, c), r ≥ c, is stored.
        let position = |r: usize, c: usize| -> usize {
            let (br, bc) = (block_of[r] as usize, block_of[c] as usize);
            if br == bc {
                return col_ptr[c] + (r - c);
            }
            let list = &below[bc];
            let k = list.binary_search(&(br as u32)).expect("linked blocks");
            let before: usize = list[..k].iter().map(|&x| size(x as usize)).sum();
            let j = c - block_start[bc] as usize;
            col_ptr[c] + (size(bc) - j) + before + (r - block_start[br] as usize)
        };
        let mut plan =
            Vec::with_capacity(nc * dim * (dim + 1) / 2 + pattern.pairs.len() * dim * dim);
        for c in 0..nc {
            for k in 0..dim {
                for l in 0..=k {
                    let (r, q) = (u(c, k).max(u(c, l)), u(c, k).min(u(c, l)));
                    plan.push(position(r, q) as u32);
                }
            }
        }
        for &(a, b) in &pattern.pairs {
            let (a, b) = (a as usize, b as usize);
            for k in 0..dim {
                for l in 0..dim {
                    let (x, y) = (u(a, k), u(b, l));
                    let at = position(x.max(y), x.min(y)) as u32;
                    plan.push(if x == y { at | TWICE } else { at });
                }
            }
        }
        let diag_at: Vec<usize> = (0..n).map(|c| col_ptr[c]).collect();
        let nnz = row_idx.len();
        let backend = Backend::Sparse(SparseSystem::from_structure(
            1,
            col_ptr,
            row_idx,
            diag_at,
            Vec::new(),
            threads,
        )?);
        Ok(FoldedSystem {
            dim,
            unknown: unknown.to_vec(),
            values: vec![0.0; nnz],
            plan,
            rhs: vec![0.0; n],
            backend,
            dc: vec![0.0; unknown.len()],
            x: vec![0.0; n],
            pair_sum: vec![0.0; pattern.pairs.len() * dim * dim],
            v: Vec::new(),
            out: Vec::new(),
            jacobi: Jacobi::default(),
        })
    }

    /// Whether point elimination must form the camera-pair blocks: not for
    /// conjugate gradients, which apply Pᵀ S P matrix-free.
    pub fn needs_pairs(&self) -> bool {
        !matches!(self.backend, Backend::Iterative(_))
    }

    /// The shared blocks whose diagonal blocks elimination must sum (for
    /// conjugate gradients' preconditioner).
    pub fn shared_plan(&self) -> Option<Arc<SharedPlan>> {
        self.jacobi.shared.clone()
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
        let dd = dim * dim;
        let nc = self.unknown.len() / dim;
        if let Backend::Iterative(system) = &mut self.backend {
            self.rhs.fill(0.0);
            for c in 0..nc {
                for k in 0..dim {
                    self.rhs[self.unknown[c * dim + k] as usize] += blocks.rhs(c, k);
                }
            }
            self.jacobi.gather(&self.unknown, blocks);
            let jacobi = &self.jacobi;
            return system.assemble_blocks(
                |b, m| {
                    m.copy_from_slice(&jacobi.values[jacobi.block_at[b]..jacobi.block_at[b + 1]])
                },
                &self.rhs,
            );
        }
        self.pair_sum.fill(0.0);
        for ch in blocks.chunks {
            for (s, v) in self.pair_sum.iter_mut().zip(&ch.s_pairs) {
                *s += v;
            }
        }
        if let Backend::Dense(system) = &mut self.backend {
            let (m, rhs) = system.clear_lower();
            let unknown = &self.unknown;
            let u = |c: usize, k: usize| unknown[c * dim + k] as usize;
            for c in 0..nc {
                for k in 0..dim {
                    for l in 0..=k {
                        let (x, y) = (u(c, k), u(c, l));
                        m[(x.max(y), x.min(y))] += blocks.diagonal(c, k, l);
                    }
                    rhs[(u(c, k), 0)] += blocks.rhs(c, k);
                }
            }
            let fixed = blocks.fixed;
            for (p, &(a, b)) in pattern.pairs.iter().enumerate() {
                let (a, b) = (a as usize, b as usize);
                let (ma, mb) = (fixed[a], fixed[b]);
                let block = &self.pair_sum[p * dd..(p + 1) * dd];
                for k in 0..dim {
                    if ma & (1 << k) != 0 {
                        continue;
                    }
                    let x = u(a, k);
                    for l in 0..dim {
                        if mb & (1 << l) != 0 {
                            continue;
                        }
                        let y = u(b, l);
                        let v = block[k * dim + l];
                        // Both copies of one unknown: the element and its
                        // mirror land on the diagonal.
                        m[(x.max(y), x.min(y))] += if x == y { 2.0 * v } else { v };
                    }
                }
            }
            return Ok(());
        }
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
        let fixed = blocks.fixed;
        for (p, &(a, b)) in pattern.pairs.iter().enumerate() {
            let (ma, mb) = (fixed[a as usize], fixed[b as usize]);
            let block = &self.pair_sum[p * dd..(p + 1) * dd];
            for k in 0..dim {
                let row_fixed = ma & (1 << k) != 0;
                for l in 0..dim {
                    let held = row_fixed || mb & (1 << l) != 0;
                    add(if held { 0.0 } else { block[k * dim + l] });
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
    /// (Only the sparse backend gets here: the dense one is filled in
    /// place and CG needs no matrix.)
    fn load(&mut self) -> std::result::Result<(), NotPositiveDefinite> {
        if let Backend::Sparse(s) = &mut self.backend {
            s.set_values(&self.values, &self.rhs);
        }
        Ok(())
    }

    /// Solves the assembled system and unfolds the solution into the
    /// cameras' parameters ([`FoldedSystem::solution`]).
    pub fn solve(
        &mut self,
        apply: &mut dyn FnMut(&[f64], &mut [f64]),
    ) -> std::result::Result<(), NotPositiveDefinite> {
        let (unknown, v, out) = (&self.unknown, &mut self.v, &mut self.out);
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
                s.solve(&mut |x, y| folded_product(unknown, apply, v, out, x, y))?;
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
    pub fn solve_again(&mut self, b: &mut [f64], apply: &mut dyn FnMut(&[f64], &mut [f64])) {
        self.x.fill(0.0);
        for (v, &u) in b.iter().zip(&self.unknown) {
            self.x[u as usize] += v;
        }
        let (unknown, v, out) = (&self.unknown, &mut self.v, &mut self.out);
        match &mut self.backend {
            Backend::Dense(s) => s.solve_again(&mut self.x),
            Backend::Sparse(s) => s.solve_again(&mut self.x),
            Backend::Iterative(s) => s.solve_again(&mut self.x, &mut |x, y| {
                folded_product(unknown, apply, v, out, x, y)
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

impl Jacobi {
    /// Gathers every block's lower triangle into `values`: the copies'
    /// elements of their cameras' diagonal blocks of S, but for a shared
    /// block the copies' G + λD plus the chunks' −Σ Σ_bᵀ E⁻¹ Σ_b, which
    /// hold every elimination term of its copies and of their pairs. A
    /// constant unknown's row and column are those of the identity.
    fn gather(&mut self, unknown: &[u32], blocks: &CameraBlocks) {
        let dim = blocks.dim;
        self.values.fill(0.0);
        self.constant.fill(false);
        for (i, &u) in unknown.iter().enumerate() {
            if blocks.fixed[i / dim] & (1 << (i % dim)) != 0 {
                self.constant[u as usize] = true;
            }
        }
        let none = SharedPlan::NONE;
        let shared_block = |i: usize| self.shared.as_ref().map_or(none, |p| p.block[i]);
        for c in 0..unknown.len() / dim {
            for k in 0..dim {
                let b = self.block_of[c * dim + k] as usize;
                let start = self.block_start[b];
                let n = (self.block_start[b + 1] - start) as usize;
                let shared = shared_block(c * dim + k) != none;
                for l in 0..=k {
                    if self.block_of[c * dim + l] as usize != b {
                        continue;
                    }
                    let (x, y) = (unknown[c * dim + k], unknown[c * dim + l]);
                    let (r, q) = ((x.max(y) - start) as usize, (x.min(y) - start) as usize);
                    self.values[self.block_at[b] + r * n + q] += if shared {
                        blocks.damped_gauss_newton(c, k, l)
                    } else {
                        blocks.diagonal(c, k, l)
                    };
                }
            }
        }
        if let Some(plan) = &self.shared {
            for s in 0..plan.num_blocks() {
                let (n, m, first) = (plan.size[s], plan.matrix_at[s], plan.first_unknown[s]);
                let b = self.block_of_unknown(first);
                let at = self.block_at[b];
                for k in 0..n {
                    for l in 0..=k {
                        let (ck, cl) = (
                            self.constant[first as usize + k],
                            self.constant[first as usize + l],
                        );
                        if ck || cl {
                            continue;
                        }
                        let v: f64 = blocks
                            .chunks
                            .iter()
                            .map(|ch| ch.s_shared[m + k * n + l])
                            .sum();
                        self.values[at + k * n + l] += v;
                    }
                }
            }
        }
    }

    fn block_of_unknown(&self, u: u32) -> usize {
        self.block_start.partition_point(|&s| s <= u) - 1
    }
}

/// y = Pᵀ S P x with S applied by `apply` in the cameras' parameters
/// (`v`, `out`: scratch of that length).
fn folded_product(
    unknown: &[u32],
    apply: &mut dyn FnMut(&[f64], &mut [f64]),
    v: &mut [f64],
    out: &mut [f64],
    x: &[f64],
    y: &mut [f64],
) {
    for (vi, &u) in v.iter_mut().zip(unknown) {
        *vi = x[u as usize];
    }
    apply(v, out);
    y.fill(0.0);
    for (o, &u) in out.iter().zip(unknown) {
        y[u as usize] += o;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::blocks::Chunk;
    use crate::camera::{CameraModel, KanataniCamera};

    /// The block-Jacobi preconditioner's blocks, shared ones included, are
    /// the diagonal blocks of the dense folded Pᵀ S P, constants and all.
    #[test]
    fn the_preconditioner_blocks_are_the_folded_systems_diagonal_blocks() {
        let mut problem = crate::schur::schur_equals_dense::problem();
        let d = KanataniCamera::DIM;
        // f, u0, v0 shared by cameras 0, 1 and by 2, 3 (equal values, as
        // share_blocks asks); every camera has its own pose.
        for k in [1, 3] {
            let (f, u0, v0) = (
                problem.cameras[k - 1].f,
                problem.cameras[k - 1].u0,
                problem.cameras[k - 1].v0,
            );
            let cam = &mut problem.cameras[k];
            (cam.f, cam.u0, cam.v0) = (f, u0, v0);
        }
        problem
            .share_blocks(&[3, 6], &[0, 10, 0, 11, 1, 12, 1, 13])
            .unwrap();
        let layout = problem.layout().unwrap();
        let (unknown, starts) = (layout.unknowns().to_vec(), layout.block_starts().to_vec());
        // Camera 0's pose held (the gauge), and u0 of the second shared block.
        let fixed = [0b111_111_000, 0, 1 << 1, 1 << 1];
        let pattern = Pattern::new(&problem);
        let mut dense =
            FoldedSystem::new(LinearSolver::Dense, &unknown, &starts, d, &pattern, 1).unwrap();
        let mut cg =
            FoldedSystem::new(LinearSolver::Iterative, &unknown, &starts, d, &pattern, 1).unwrap();
        let plan = cg.shared_plan();
        assert_eq!(plan.as_ref().map(|p| p.num_blocks()), Some(2));
        let mut chunks = Chunk::split(&problem, &pattern, 3, true, plan);
        let nc = problem.num_cameras();
        let (mut g, mut gd, mut gc) = (vec![0.0; d * d * nc], vec![0.0; d * nc], vec![0.0; d * nc]);
        let lambda = 1e-3;
        for ch in &mut chunks {
            ch.evaluate(&problem, &fixed, &crate::loss::Loss::Trivial, false)
                .unwrap();
            ch.eliminate(&problem, &pattern, lambda, false, true)
                .unwrap();
            g.iter_mut().zip(&ch.g).for_each(|(a, b)| *a += b);
            gd.iter_mut().zip(&ch.g_diag_gn).for_each(|(a, b)| *a += b);
            gc.iter_mut().zip(&ch.gc).for_each(|(a, b)| *a += b);
        }
        let blocks = CameraBlocks {
            dim: d,
            g: &g,
            g_diag_gn: &gd,
            gc: &gc,
            lambda,
            fixed: &fixed,
            chunks: &chunks,
        };
        dense.assemble(&blocks, &pattern).unwrap();
        cg.jacobi.gather(&unknown, &blocks);
        let Backend::Dense(system) = &dense.backend else {
            panic!("dense backend")
        };
        let m = system.matrix();
        let mut largest = 0.0f64;
        for b in 0..starts.len() - 1 {
            let (s, n) = (starts[b] as usize, (starts[b + 1] - starts[b]) as usize);
            for r in 0..n {
                for q in 0..=r {
                    let want = m[(s + r, s + q)];
                    let got = cg.jacobi.values[cg.jacobi.block_at[b] + r * n + q];
                    assert!(
                        (got - want).abs() <= 1e-9 * want.abs().max(1.0),
                        "block {b} ({r}, {q}): {got} against {want}"
                    );
                    largest = largest.max(want.abs());
                }
            }
        }
        assert!(largest > 1.0, "the blocks are not trivial");
    }
}
