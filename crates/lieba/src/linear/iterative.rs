//! The reduced camera system solved iteratively: conjugate gradients on
//! S Δc = b, preconditioned by the inverse of S's diagonal blocks (the
//! Schur–Jacobi preconditioner), with S never formed: each product
//!
//! ```text
//!     S v = (G + λD) v − Σ_α W_αᵀ E_α⁻¹ (W_α v)
//! ```
//!
//! is one pass over the observations (the caller supplies it). The
//! iteration stops when ‖r‖ ≤ η‖b‖ (an inexact Newton step; η = 0.1, the
//! forcing term Ceres uses) or after `MAX_ITERATIONS`.
//!
//! With the chain preconditioner ([`crate::blocks::ChainPlan`]) M is S's
//! block tridiagonal part over clusters of consecutive cameras of the
//! chain instead: each cluster's block S_qq (its cameras' diagonal blocks
//! and the pair blocks between them) and the blocks S_q,q−1 between
//! neighbouring clusters (the links), which point elimination sums beside
//! the diagonal blocks. M is factored by block Cholesky,
//!
//! ```text
//!     L_00 L_00ᵀ = S_00,   L_q,q−1 = S_q,q−1 L_q−1,q−1⁻ᵀ,
//!     L_qq L_qqᵀ = S_qq − L_q,q−1 L_q,q−1ᵀ,
//! ```
//!
//! and z = M⁻¹ r is one forward and one backward block substitution. On a
//! long sequence or ring, where Schur–Jacobi sees no coupling between
//! cameras and CG needs a step per camera of the chain to carry a change
//! along it, M carries it along the whole chain at once. A link whose
//! Schur complement is not positive definite (the block tridiagonal part
//! of an SPD matrix need not be) is dropped: the chain restarts there with
//! the cluster's own block S_qq, a principal submatrix of S. So M is SPD
//! whenever S is; where S is not (it can be with the exact Hessian), a
//! cluster block that is not fails the trial as a camera block of
//! Schur–Jacobi would, and the damping grows.

use super::{small, CameraBlocks};
use crate::blocks::{ChainPlan, NotPositiveDefinite};
use crate::options::Preconditioner;
use std::sync::Arc;

/// Relative residual at which CG stops.
const FORCING: f64 = 0.1;
/// Upper bound on CG iterations per solve.
const MAX_ITERATIONS: usize = 500;

pub(crate) struct IterativeSystem {
    dim: usize,
    /// The preconditioner's blocks: block i is unknowns
    /// `block_start[i]..block_start[i + 1]`, its inverse (full storage) at
    /// `precond[precond_at[i]..]`. One block per camera without sharing.
    block_start: Vec<usize>,
    precond_at: Vec<usize>,
    precond: Vec<f64>,
    b: Vec<f64>,
    x: Vec<f64>,
    r: Vec<f64>,
    z: Vec<f64>,
    p: Vec<f64>,
    q: Vec<f64>,
    scratch: Vec<f64>,
    /// CG steps of the last solve, plus those of its re-solves
    /// (geodesic acceleration).
    pub last_iterations: usize,
    /// The chain preconditioner's factor, when it is the preconditioner.
    chain: Option<ChainFactor>,
}

/// The block Cholesky factor of S's block tridiagonal part over the
/// chain's clusters.
struct ChainFactor {
    plan: Arc<ChainPlan>,
    /// Per cluster q: L_qq (n_q×n_q, lower triangle; n_q = D × its cameras).
    diag: Vec<Vec<f64>>,
    /// Per cluster q ≥ 1: L_q,q−1 (n_q×n_q−1); before factoring, S_q−1,q.
    sub: Vec<Vec<f64>>,
    /// Whether cluster q is linked to q − 1.
    linked: Vec<bool>,
    /// Scratch: one cluster's right-hand side.
    v: Vec<f64>,
    /// Scratch: one link's L_q,q−1 as it is solved for, and a cluster
    /// block kept while its link is tried (each up to (8·D)²).
    x: Vec<f64>,
    saved: Vec<f64>,
}

impl IterativeSystem {
    pub fn new(num_cameras: usize, dim: usize) -> Self {
        let starts: Vec<usize> = (0..=num_cameras).map(|c| c * dim).collect();
        let mut s = Self::with_blocks(&starts);
        s.dim = dim;
        s
    }

    /// A system whose preconditioner has the blocks `block_start[i]..block_start[i + 1]`
    /// (the folded system's parameter blocks). Only
    /// [`IterativeSystem::assemble_blocks`] fills it.
    pub fn with_blocks(block_start: &[usize]) -> Self {
        let nb = block_start.len() - 1;
        let n = block_start[nb];
        let mut precond_at = Vec::with_capacity(nb + 1);
        let mut at = 0;
        let mut largest = 0;
        for i in 0..nb {
            precond_at.push(at);
            let len = block_start[i + 1] - block_start[i];
            at += len * len;
            largest = largest.max(len);
        }
        precond_at.push(at);
        IterativeSystem {
            dim: 0,
            block_start: block_start.to_vec(),
            precond_at,
            precond: vec![0.0; at],
            b: vec![0.0; n],
            x: vec![0.0; n],
            r: vec![0.0; n],
            z: vec![0.0; n],
            p: vec![0.0; n],
            q: vec![0.0; n],
            scratch: vec![0.0; largest * largest],
            last_iterations: 0,
            chain: None,
        }
    }

    /// The chain preconditioner along `plan` instead of Schur–Jacobi (a
    /// system of one block per camera).
    pub fn with_chain(num_cameras: usize, dim: usize, plan: Arc<ChainPlan>) -> Self {
        let mut s = Self::new(num_cameras, dim);
        let nq = plan.num_clusters();
        let size = |q: usize| dim * cluster_cameras(&plan, q).len();
        s.chain = Some(ChainFactor {
            diag: (0..nq).map(|q| vec![0.0; size(q) * size(q)]).collect(),
            sub: (0..nq)
                .map(|q| {
                    if q == 0 {
                        Vec::new()
                    } else {
                        vec![0.0; size(q) * size(q - 1)]
                    }
                })
                .collect(),
            linked: vec![false; nq],
            v: vec![0.0; dim * ChainPlan::CLUSTER],
            x: vec![0.0; (dim * ChainPlan::CLUSTER).pow(2)],
            saved: vec![0.0; (dim * ChainPlan::CLUSTER).pow(2)],
            plan,
        });
        s
    }

    /// The preconditioner this system applies.
    pub fn preconditioner(&self) -> Preconditioner {
        if self.chain.is_some() {
            Preconditioner::Chain
        } else {
            Preconditioner::Jacobi
        }
    }

    /// The chain the preconditioner follows, if it is the chain's.
    pub fn chain_plan(&self) -> Option<Arc<ChainPlan>> {
        self.chain.as_ref().map(|c| Arc::clone(&c.plan))
    }

    /// M's block Cholesky factor over the clusters (the module's comment).
    fn factor_chain(&mut self, blocks: &CameraBlocks) -> Result<(), NotPositiveDefinite> {
        let dim = self.dim;
        let dd = dim * dim;
        let chain = self.chain.as_mut().unwrap();
        let plan = Arc::clone(&chain.plan);
        let cl = ChainPlan::CLUSTER;
        let fixed = |c: u32, k: usize| blocks.fixed[c as usize] & (1 << k) != 0;
        // The diagonal blocks of S, and b.
        for (q, d) in chain.diag.iter_mut().enumerate() {
            let cams = cluster_cameras(&plan, q);
            let n = dim * cams.len();
            d.fill(0.0);
            for (i, &c) in cams.iter().enumerate() {
                let c = c as usize;
                for k in 0..dim {
                    for l in 0..=k {
                        let v = blocks.diagonal(c, k, l);
                        d[(i * dim + k) * n + i * dim + l] = v;
                        d[(i * dim + l) * n + i * dim + k] = v;
                    }
                    self.b[c * dim + k] = blocks.rhs(c, k);
                }
            }
        }
        for sub in &mut chain.sub {
            sub.fill(0.0);
        }
        // The kept pairs: within a cluster into its diagonal block (both
        // triangles), between clusters q and q + 1 into S_q,q+1 (in `sub`
        // of q + 1, rows q's).
        for (s, &(a, b)) in plan.slot_cameras.iter().enumerate() {
            let (pa, pb) = (
                plan.position[a as usize] as usize,
                plan.position[b as usize] as usize,
            );
            let (qa, qb) = (pa / cl, pb / cl);
            let (ia, ib) = (pa % cl, pb % cl);
            let na = dim * cluster_cameras(&plan, qa).len();
            let nb = dim * cluster_cameras(&plan, qb).len();
            for k in 0..dim {
                if fixed(a, k) {
                    continue;
                }
                for l in 0..dim {
                    if fixed(b, l) {
                        continue;
                    }
                    let v: f64 = blocks
                        .chunks
                        .iter()
                        .filter(|ch| !ch.s_chain.is_empty())
                        .map(|ch| ch.s_chain[s * dd + k * dim + l])
                        .sum();
                    if qa == qb {
                        let d = &mut chain.diag[qa];
                        d[(ia * dim + k) * na + ib * dim + l] += v;
                        d[(ib * dim + l) * na + ia * dim + k] += v;
                    } else {
                        chain.sub[qb][(ia * dim + k) * nb + ib * dim + l] += v;
                    }
                }
            }
        }
        // Block Cholesky, cluster by cluster (no allocation: the LM loop
        // calls this every trial).
        let ChainFactor {
            diag,
            sub,
            linked,
            x,
            saved,
            ..
        } = chain;
        for q in 0..diag.len() {
            let n = diag[q].len().isqrt();
            linked[q] = false;
            if q > 0 && sub[q].iter().any(|&v| v != 0.0) {
                let np = diag[q - 1].len().isqrt();
                // X = L_q,q−1 = S_q,q−1 L⁻ᵀ: row r of X solves L xᵀ = column
                // r of B = S_q−1,q (np×n).
                let (b, lp, x) = (&sub[q], &diag[q - 1], &mut x[..n * np]);
                for r in 0..n {
                    for i in 0..np {
                        let mut v = b[i * n + r];
                        for k in 0..i {
                            v -= lp[i * np + k] * x[r * np + k];
                        }
                        x[r * np + i] = v / lp[i * np + i];
                    }
                }
                sub[q].copy_from_slice(x);
                let (d, saved) = (&mut diag[q], &mut saved[..n * n]);
                saved.copy_from_slice(d);
                for k in 0..n {
                    for l in 0..=k {
                        let mut v = d[k * n + l];
                        for i in 0..np {
                            v -= x[k * np + i] * x[l * np + i];
                        }
                        d[k * n + l] = v;
                    }
                }
                if small::cholesky_in_place(d, n, 0.0).is_ok() {
                    linked[q] = true;
                    continue;
                }
                d.copy_from_slice(saved);
            }
            small::cholesky_in_place(&mut diag[q], n, 0.0).map_err(|j| {
                NotPositiveDefinite::CameraBlock {
                    camera: cluster_cameras(&plan, q)[j / dim] as usize,
                }
            })?;
        }
        Ok(())
    }

    /// z = M⁻¹ r over the clusters: L y = r forward, Lᵀ z = y backward.
    fn precondition_chain(&mut self) {
        let dim = self.dim;
        let chain = self.chain.as_mut().unwrap();
        let plan = &chain.plan;
        let nq = chain.diag.len();
        let v = &mut chain.v;
        // Forward: y_q = L_qq⁻¹ (r_q − L_q,q−1 y_q−1), into z.
        for q in 0..nq {
            let cams = cluster_cameras(plan, q);
            let n = dim * cams.len();
            for (i, &c) in cams.iter().enumerate() {
                let c = c as usize;
                v[i * dim..(i + 1) * dim].copy_from_slice(&self.r[c * dim..(c + 1) * dim]);
            }
            if chain.linked[q] {
                let prev = cluster_cameras(plan, q - 1);
                let np = dim * prev.len();
                let x = &chain.sub[q];
                for k in 0..n {
                    let mut t = 0.0;
                    for (j, &c) in prev.iter().enumerate() {
                        let c = c as usize;
                        for i in 0..dim {
                            t += x[k * np + j * dim + i] * self.z[c * dim + i];
                        }
                    }
                    v[k] -= t;
                }
            }
            let l = &chain.diag[q];
            for i in 0..n {
                let mut t = v[i];
                for k in 0..i {
                    t -= l[i * n + k] * v[k];
                }
                v[i] = t / l[i * n + i];
            }
            for (i, &c) in cams.iter().enumerate() {
                let c = c as usize;
                self.z[c * dim..(c + 1) * dim].copy_from_slice(&v[i * dim..(i + 1) * dim]);
            }
        }
        // Backward: z_q = L_qq⁻ᵀ (y_q − L_q+1,qᵀ z_q+1).
        for q in (0..nq).rev() {
            let cams = cluster_cameras(plan, q);
            let n = dim * cams.len();
            for (i, &c) in cams.iter().enumerate() {
                let c = c as usize;
                v[i * dim..(i + 1) * dim].copy_from_slice(&self.z[c * dim..(c + 1) * dim]);
            }
            if q + 1 < nq && chain.linked[q + 1] {
                let next = cluster_cameras(plan, q + 1);
                let x = &chain.sub[q + 1];
                for (j, &c) in next.iter().enumerate() {
                    let c = c as usize;
                    for r in 0..dim {
                        let zr = self.z[c * dim + r];
                        let row = &x[(j * dim + r) * n..(j * dim + r + 1) * n];
                        for i in 0..n {
                            v[i] -= row[i] * zr;
                        }
                    }
                }
            }
            let l = &chain.diag[q];
            for i in (0..n).rev() {
                let mut t = v[i];
                for k in i + 1..n {
                    t -= l[k * n + i] * v[k];
                }
                v[i] = t / l[i * n + i];
            }
            for (i, &c) in cams.iter().enumerate() {
                let c = c as usize;
                self.z[c * dim..(c + 1) * dim].copy_from_slice(&v[i * dim..(i + 1) * dim]);
            }
        }
    }

    /// The preconditioner from the diagonal blocks G_κ + λD_κ − Σ Wᵀ E⁻¹ W,
    /// and b = −g_c + Σ Wᵀ E⁻¹ g_α.
    pub fn assemble(&mut self, blocks: &CameraBlocks) -> Result<(), NotPositiveDefinite> {
        if self.chain.is_some() {
            return self.factor_chain(blocks);
        }
        let dim = self.dim;
        let dd = dim * dim;
        for c in 0..blocks.fixed.len() {
            let m = &mut self.scratch;
            for k in 0..dim {
                for l in 0..=k {
                    let v = blocks.diagonal(c, k, l);
                    m[k * dim + l] = v;
                    m[l * dim + k] = v;
                }
                self.b[c * dim + k] = blocks.rhs(c, k);
            }
            spd_inverse(m, &mut self.precond[c * dd..(c + 1) * dd], dim)
                .map_err(|()| NotPositiveDefinite::CameraBlock { camera: c })?;
        }
        Ok(())
    }

    /// The preconditioner from blocks that `fill(i, m)` writes (block i's
    /// lower triangle, row-major, into the zeroed n_i×n_i `m`), and b. A
    /// block that is not positive definite is reported as `camera: i`.
    pub fn assemble_blocks(
        &mut self,
        mut fill: impl FnMut(usize, &mut [f64]),
        b: &[f64],
    ) -> Result<(), NotPositiveDefinite> {
        for i in 0..self.block_start.len() - 1 {
            let n = self.block_start[i + 1] - self.block_start[i];
            let m = &mut self.scratch[..n * n];
            m.fill(0.0);
            fill(i, m);
            for k in 0..n {
                for l in 0..k {
                    m[l * n + k] = m[k * n + l];
                }
            }
            let at = self.precond_at[i];
            spd_inverse(m, &mut self.precond[at..at + n * n], n)
                .map_err(|()| NotPositiveDefinite::CameraBlock { camera: i })?;
        }
        self.b.copy_from_slice(b);
        Ok(())
    }

    /// Solves S x = b by preconditioned CG; `apply(v, out)` computes S v.
    pub fn solve(
        &mut self,
        apply: &mut dyn FnMut(&[f64], &mut [f64]),
    ) -> Result<(), NotPositiveDefinite> {
        self.last_iterations = 0;
        self.cg(apply)
    }

    fn cg(&mut self, apply: &mut dyn FnMut(&[f64], &mut [f64])) -> Result<(), NotPositiveDefinite> {
        let n = self.b.len();
        let b_norm = dot(&self.b, &self.b).sqrt();
        self.x.fill(0.0);
        if b_norm == 0.0 {
            return Ok(());
        }
        self.r.copy_from_slice(&self.b);
        self.precondition();
        self.p.copy_from_slice(&self.z);
        let mut rz = dot(&self.r, &self.z);
        for step in 0..MAX_ITERATIONS {
            self.last_iterations += 1;
            apply(&self.p, &mut self.q);
            let pq = dot(&self.p, &self.q);
            if !(pq > 0.0) {
                return Err(NotPositiveDefinite::Curvature { step });
            }
            let alpha = rz / pq;
            for i in 0..n {
                self.x[i] += alpha * self.p[i];
                self.r[i] -= alpha * self.q[i];
            }
            if dot(&self.r, &self.r).sqrt() <= FORCING * b_norm {
                break;
            }
            self.precondition();
            let rz_new = dot(&self.r, &self.z);
            let beta = rz_new / rz;
            rz = rz_new;
            for i in 0..n {
                self.p[i] = self.z[i] + beta * self.p[i];
            }
        }
        Ok(())
    }

    /// Solves again for another right-hand side (overwritten with x).
    pub fn solve_again(&mut self, b: &mut [f64], apply: &mut dyn FnMut(&[f64], &mut [f64])) {
        self.b.copy_from_slice(b);
        if self.cg(apply).is_err() || !self.x.iter().all(|v| v.is_finite()) {
            self.x.fill(0.0);
        }
        b.copy_from_slice(&self.x);
    }

    pub fn solution(&self) -> &[f64] {
        &self.x
    }

    /// z = M⁻¹ r, block by block (or along the chain).
    fn precondition(&mut self) {
        if self.chain.is_some() {
            return self.precondition_chain();
        }
        for i in 0..self.block_start.len() - 1 {
            let (start, n) = (
                self.block_start[i],
                self.block_start[i + 1] - self.block_start[i],
            );
            let m = &self.precond[self.precond_at[i]..self.precond_at[i] + n * n];
            let r = &self.r[start..start + n];
            for (k, z) in self.z[start..start + n].iter_mut().enumerate() {
                *z = m[k * n..(k + 1) * n]
                    .iter()
                    .zip(r)
                    .map(|(a, b)| a * b)
                    .sum();
            }
        }
    }
}

/// The cameras of cluster q, in chain order.
fn cluster_cameras(plan: &ChainPlan, q: usize) -> &[u32] {
    let cl = ChainPlan::CLUSTER;
    &plan.order[q * cl..((q + 1) * cl).min(plan.order.len())]
}

fn dot(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}

/// The inverse of a symmetric positive definite D×D matrix `m` (full
/// storage), by Cholesky, into `out`.
fn spd_inverse(m: &mut [f64], out: &mut [f64], dim: usize) -> Result<(), ()> {
    assert!(dim <= 32, "blocks of at most 32 parameters");
    small::cholesky_in_place(m, dim, 0.0).map_err(|_| ())?;
    // Columns of the inverse: solve L Lᵀ x = e_c.
    for c in 0..dim {
        let mut y = [0.0f64; 32];
        let y = &mut y[..dim];
        y[c] = 1.0;
        small::solve_factored(m, dim, y);
        for i in 0..dim {
            out[i * dim + c] = y[i];
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::linear::tests::{
        assert_close, fixed_unknowns, relative_residual, solve_by_hand, times, Reduced, D,
    };

    /// S with the blocks between different cameras zeroed: its own
    /// Schur–Jacobi preconditioner.
    fn block_diagonal(s: &[f64], n: usize) -> Vec<f64> {
        let mut out = s.to_vec();
        for i in 0..n {
            for j in 0..n {
                if i / D != j / D {
                    out[i * n + j] = 0.0;
                }
            }
        }
        out
    }

    /// Preconditioned CG stops at its forcing term ‖b − S x‖ ≤ 0.1‖b‖
    /// within the iteration bound, and the constant parameters (identity
    /// rows, zero right-hand side) get a step of exactly 0.
    #[test]
    fn cg_meets_its_forcing_term_and_leaves_constants_at_zero() {
        let r = Reduced::new(1e-3, true);
        let (s, b) = Reduced::new(1e-3, false).by_hand();
        let mut cg = IterativeSystem::new(r.fixed.len(), D);
        assert_eq!(cg.preconditioner(), Preconditioner::Jacobi);
        assert_eq!(cg.assemble(&r.blocks()), Ok(()));
        let mut apply = |v: &[f64], out: &mut [f64]| times(&s, v, out);
        assert_eq!(cg.solve(&mut apply), Ok(()));
        let rel = relative_residual(&s, cg.solution(), &b);
        assert!(rel <= FORCING + 1e-12, "relative residual {rel}");
        assert!((1..=MAX_ITERATIONS).contains(&cg.last_iterations));
        for i in fixed_unknowns(&r.fixed) {
            assert_eq!(cg.solution()[i], 0.0, "constant unknown {i}");
        }
        // A descent direction of the quadratic model: bᵀx > 0.
        let bx: f64 = b.iter().zip(cg.solution()).map(|(b, x)| b * x).sum();
        assert!(bx > 0.0);
    }

    /// Where S is block diagonal the Schur–Jacobi preconditioner is S⁻¹:
    /// CG takes one step and it is the direct solution.
    #[test]
    fn with_s_block_diagonal_the_preconditioner_is_exact() {
        let r = Reduced::new(1e-3, true);
        let (s, b) = Reduced::new(1e-3, false).by_hand();
        let s = block_diagonal(&s, b.len());
        let mut cg = IterativeSystem::new(r.fixed.len(), D);
        assert_eq!(cg.assemble(&r.blocks()), Ok(()));
        let mut apply = |v: &[f64], out: &mut [f64]| times(&s, v, out);
        assert_eq!(cg.solve(&mut apply), Ok(()));
        assert_eq!(cg.last_iterations, 1);
        assert_close("one step", cg.solution(), &solve_by_hand(&s, &b), 1e-9);
    }

    /// Four cameras are one cluster of the chain: the chain preconditioner
    /// is S itself, so CG takes one step to the direct solution.
    #[test]
    fn on_one_cluster_the_chain_preconditioner_is_s() {
        let r = Reduced::new(1e-3, true);
        let (s, b) = Reduced::new(1e-3, false).by_hand();
        let plan = r.chunks[0]
            .chain
            .clone()
            .expect("the chunks follow the chain");
        assert_eq!(plan.num_clusters(), 1);
        let mut cg = IterativeSystem::with_chain(r.fixed.len(), D, plan);
        assert_eq!(cg.preconditioner(), Preconditioner::Chain);
        assert_eq!(cg.assemble(&r.blocks()), Ok(()));
        let mut apply = |v: &[f64], out: &mut [f64]| times(&s, v, out);
        assert_eq!(cg.solve(&mut apply), Ok(()));
        assert_eq!(cg.last_iterations, 1);
        assert_close("chain", cg.solution(), &solve_by_hand(&s, &b), 1e-8);
    }

    /// An operator with negative curvature is reported (the trial fails),
    /// not iterated on; a re-solve that fails gives the step 0, not
    /// garbage.
    #[test]
    fn negative_curvature_is_reported_and_a_failed_resolve_gives_zero() {
        let r = Reduced::new(1e-3, true);
        let (s, b) = Reduced::new(1e-3, false).by_hand();
        let mut cg = IterativeSystem::new(r.fixed.len(), D);
        assert_eq!(cg.assemble(&r.blocks()), Ok(()));
        let mut negated = |v: &[f64], out: &mut [f64]| {
            times(&s, v, out);
            out.iter_mut().for_each(|o| *o = -*o);
        };
        assert_eq!(
            cg.solve(&mut negated),
            Err(NotPositiveDefinite::Curvature { step: 0 })
        );
        let mut again = b.clone();
        cg.solve_again(&mut again, &mut negated);
        assert!(again.iter().all(|&v| v == 0.0));
    }

    /// The folded system's path: blocks filled from their lower triangles
    /// (mirrored here) precondition exactly where S is block diagonal, and
    /// a zero right-hand side is the zero step without an iteration.
    #[test]
    fn blocks_filled_by_the_caller_precondition_and_zero_rhs_is_zero() {
        let (s, b) = Reduced::new(1e-3, false).by_hand();
        let n = b.len();
        let s = block_diagonal(&s, n);
        let starts: Vec<usize> = (0..=n / D).map(|c| c * D).collect();
        let mut cg = IterativeSystem::with_blocks(&starts);
        let fill = |i: usize, m: &mut [f64]| {
            for k in 0..D {
                for l in 0..=k {
                    m[k * D + l] = s[(i * D + k) * n + i * D + l];
                }
            }
        };
        let mut apply = |v: &[f64], out: &mut [f64]| times(&s, v, out);
        assert_eq!(cg.assemble_blocks(fill, &vec![0.0; n]), Ok(()));
        assert_eq!(cg.solve(&mut apply), Ok(()));
        assert_eq!(cg.last_iterations, 0);
        assert!(cg.solution().iter().all(|&v| v == 0.0));
        assert_eq!(cg.assemble_blocks(fill, &b), Ok(()));
        assert_eq!(cg.solve(&mut apply), Ok(()));
        assert_eq!(cg.last_iterations, 1);
        assert_close("filled blocks", cg.solution(), &solve_by_hand(&s, &b), 1e-9);
    }
}
