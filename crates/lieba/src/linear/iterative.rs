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

use super::{small, CameraBlocks};
use crate::blocks::NotPositiveDefinite;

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
        }
    }

    /// The preconditioner from the diagonal blocks G_κ + λD_κ − Σ Wᵀ E⁻¹ W,
    /// and b = −g_c + Σ Wᵀ E⁻¹ g_α.
    pub fn assemble(&mut self, blocks: &CameraBlocks) -> Result<(), NotPositiveDefinite> {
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

    /// z = M⁻¹ r, block by block.
    fn precondition(&mut self) {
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
