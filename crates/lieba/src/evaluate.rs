//! Residuals, analytic Jacobians and the blocks of the normal equations
//! (method.md §3 and §6) for one chunk of points.
//!
//! For each observation, ρ = (x̂ − x, ŷ − y) in pixels and its Jacobians J_c,
//! J_p come from the camera model; the blocks of [`crate::blocks`] are
//! accumulated from them. Parameters the caller or the gauge holds constant
//! have their Jacobian columns set to zero, so they receive no step.
//!
//! With `second_order`, the residual curvature Σ ρ·∇²ρ that Gauss–Newton
//! drops is added to E_α, W_ακ and G_κ: the blocks are then those of the
//! exact Hessian of ½Σρ², with the same sparsity (each residual involves
//! one camera and one point). The diagonals of the Gauss–Newton part are
//! kept apart as the damping scale.
//!
//! With a robust loss, each observation's residual and Jacobians are
//! replaced by their Triggs-corrected versions ([`crate::loss`]) before the
//! blocks are formed, and the cost is ½Σρ(‖ρ‖²).

use crate::blocks::BehindCamera;
use crate::blocks::{w_of, Chunk};
use crate::camera::{CameraModel, MAX_DIM};
use crate::loss::Loss;
use crate::problem::Problem;
use crate::simd::{Fused, MulAdd, Separate};

impl Chunk {
    /// Evaluates residuals, Jacobians and blocks at the problem's state.
    /// `fixed[κ]` has bit k set for every constant parameter of camera κ.
    #[inline(always)]
    fn evaluate_in<C: CameraModel, M: MulAdd>(
        &mut self,
        problem: &Problem<C>,
        fixed: &[u32],
        loss: &Loss,
        second_order: bool,
    ) -> Result<(), BehindCamera> {
        let dim = C::DIM;
        const { assert!(C::DIM <= MAX_DIM) };
        for &k in &self.touched_cameras {
            let k = k as usize;
            self.g[k * dim * dim..(k + 1) * dim * dim].fill(0.0);
            self.g_diag_gn[k * dim..(k + 1) * dim].fill(0.0);
            self.gc[k * dim..(k + 1) * dim].fill(0.0);
        }
        self.cost = 0.0;
        // W is stored with second-order terms (they change it) or where
        // `Chunk::store_w` says so (small problems, the matrix-free product);
        // otherwise the elimination forms it (`Chunk::w_stored_or_formed`) and
        // the other kernels multiply in product form (`blocks::w_times`).
        let store_w = second_order || self.store_w;
        let stored_w = if store_w { 3 * dim * self.obs.len() } else { 0 };
        if self.w.len() != stored_w {
            self.w = vec![0.0; stored_w];
        }
        let n = dim + 3;
        for a in self.points.clone() {
            let la = a - self.points.start;
            let xa = &problem.points[a];
            let mut e = [0.0; 9];
            let mut gp = [0.0; 3];
            let mut e_diag = [0.0; 3];
            let range = problem.point_ranges()[a]..problem.point_ranges()[a + 1];
            let point_fixed = problem.fixed_points[a];
            for oi in range {
                let o = &problem.observations[oi];
                let lo = oi - self.obs.start;
                let cam = o.camera as usize;
                // The Jacobians are formed in locals (see `jc_copy` below).
                let mut jc_local = [0.0; 2 * MAX_DIM];
                let jc = &mut jc_local[..2 * dim];
                let mut jp_local = [0.0; 6];
                let jp = &mut jp_local;
                let pred = problem.cameras[cam]
                    .project_with_jacobians(xa, jc, jp)
                    .ok_or(BehindCamera {
                        point: a,
                        camera: cam,
                    })?;
                if point_fixed {
                    jp.fill(0.0);
                }
                let mask = fixed[cam];
                if mask != 0 {
                    for k in 0..dim {
                        if mask & (1 << k) != 0 {
                            jc[k] = 0.0;
                            jc[dim + k] = 0.0;
                        }
                    }
                }
                let mut rho = [pred[0] - o.xy[0], pred[1] - o.xy[1]];
                let sq = rho[0] * rho[0] + rho[1] * rho[1];
                if loss.is_trivial() {
                    self.cost += 0.5 * sq;
                    self.weight[lo] = 1.0;
                } else {
                    // The Triggs correction (crate::loss): ρ̃ = scale·ρ,
                    // J̃ = √ρ′ (J − (α/s) ρ ρᵀJ).
                    self.cost += 0.5 * loss.evaluate(sq)[0];
                    let (scale, sqrt_rho1, alpha_s) = loss.corrector(sq);
                    for k in 0..dim {
                        let t = alpha_s * (rho[0] * jc[k] + rho[1] * jc[dim + k]);
                        jc[k] = sqrt_rho1 * (jc[k] - t * rho[0]);
                        jc[dim + k] = sqrt_rho1 * (jc[dim + k] - t * rho[1]);
                    }
                    for i in 0..3 {
                        let t = alpha_s * (rho[0] * jp[i] + rho[1] * jp[3 + i]);
                        jp[i] = sqrt_rho1 * (jp[i] - t * rho[0]);
                        jp[3 + i] = sqrt_rho1 * (jp[3 + i] - t * rho[1]);
                    }
                    rho = [scale * rho[0], scale * rho[1]];
                    self.weight[lo] = scale;
                }
                // Copies whose address never left this function: the
                // locals' did (into the camera model), so the compiler had
                // to assume that a store into the blocks below might change
                // them, reloaded them after every store and ran the block
                // products scalar. These cannot alias the chunk's arrays.
                let (jc_copy, jp) = (jc_local, jp_local);
                let jc = &jc_copy[..2 * dim];
                self.jc[lo * 2 * dim..(lo + 1) * 2 * dim].copy_from_slice(jc);
                self.jp[lo * 6..lo * 6 + 6].copy_from_slice(&jp);
                self.residual[lo * 2] = rho[0];
                self.residual[lo * 2 + 1] = rho[1];
                // E_α += J_pᵀJ_p, g_α += J_pᵀρ
                for i in 0..3 {
                    gp[i] = M::add2(gp[i], [jp[i], jp[3 + i]], rho);
                    for j in 0..3 {
                        e[i * 3 + j] =
                            M::add2(e[i * 3 + j], [jp[i], jp[3 + i]], [jp[j], jp[3 + j]]);
                    }
                    e_diag[i] = M::add2(e_diag[i], [jp[i], jp[3 + i]], [jp[i], jp[3 + i]]);
                }
                // G_κ += J_cᵀJ_c, g_κ += J_cᵀρ
                let g = &mut self.g[cam * dim * dim..(cam + 1) * dim * dim];
                let gc = &mut self.gc[cam * dim..(cam + 1) * dim];
                let gd = &mut self.g_diag_gn[cam * dim..(cam + 1) * dim];
                // The whole block is summed, though G_κ is symmetric and
                // only its lower triangle is read: rows of fixed length
                // vectorise, where the triangle's rows of length k + 1 ran
                // scalar, bounds-checked, and took 45 % of the evaluation
                // (perf on dubrovnik). The lower triangle's sums are the
                // same operations in the same order as before.
                let (jc0, jc1) = (&jc[..dim], &jc[dim..2 * dim]);
                for k in 0..dim {
                    let a = [jc0[k], jc1[k]];
                    gc[k] = M::add2(gc[k], a, rho);
                    gd[k] = M::add2(gd[k], a, a);
                    let row = &mut g[k * dim..(k + 1) * dim];
                    let mut acc = [0.0; MAX_DIM];
                    for l in 0..dim {
                        acc[l] = M::add2(row[l], a, [jc0[l], jc1[l]]);
                    }
                    row.copy_from_slice(&acc[..dim]);
                }
                if store_w {
                    // W_ακ = J_pᵀJ_c, the formula a kernel forms it by.
                    w_of::<M>(jc, &jp, dim, &mut self.w[lo * 3 * dim..(lo + 1) * 3 * dim]);
                }
                if second_order {
                    // W_ακ = J_pᵀJ_c + the curvature's point–camera block.
                    let w = &mut self.w[lo * 3 * dim..(lo + 1) * 3 * dim];
                    let h = &mut self.h_local;
                    h.fill(0.0);
                    if problem.cameras[cam].add_residual_hessian(xa, rho, h) {
                        if mask != 0 {
                            for k in 0..dim {
                                if mask & (1 << k) != 0 {
                                    for l in 0..n {
                                        h[k * n + l] = 0.0;
                                        h[l * n + k] = 0.0;
                                    }
                                }
                            }
                        }
                        if point_fixed {
                            for k in dim..n {
                                for l in 0..n {
                                    h[k * n + l] = 0.0;
                                    h[l * n + k] = 0.0;
                                }
                            }
                        }
                        for k in 0..dim {
                            for l in 0..dim {
                                g[k * dim + l] += h[k * n + l];
                            }
                        }
                        for i in 0..3 {
                            for k in 0..dim {
                                w[i * dim + k] += h[(dim + i) * n + k];
                            }
                            for j in 0..3 {
                                e[i * 3 + j] += h[(dim + i) * n + dim + j];
                            }
                        }
                    }
                }
            }
            self.e[la * 9..la * 9 + 9].copy_from_slice(&e);
            self.gp[la * 3..la * 3 + 3].copy_from_slice(&gp);
            self.e_diag_gn[la * 3..la * 3 + 3].copy_from_slice(&e_diag);
        }
        Ok(())
    }

    /// ½ Σ ρ² of this chunk's observations with the candidate cameras and
    /// this chunk's candidate points (`x_new`); +∞ when a point is behind a
    /// camera that sees it.
    #[inline(always)]
    fn candidate_cost_in<C: CameraModel>(
        &self,
        problem: &Problem<C>,
        cameras: &[C],
        loss: &Loss,
    ) -> f64 {
        let mut cost = 0.0;
        for oi in self.obs.clone() {
            let o = &problem.observations[oi];
            let x = &self.x_new[o.point as usize - self.points.start];
            match cameras[o.camera as usize].project(x) {
                Some(p) => {
                    let (dx, dy) = (p[0] - o.xy[0], p[1] - o.xy[1]);
                    let sq = dx * dx + dy * dy;
                    cost += 0.5
                        * if loss.is_trivial() {
                            sq
                        } else {
                            loss.evaluate(sq)[0]
                        };
                }
                None => return f64::INFINITY,
            }
        }
        cost
    }
}

/// The entry points: each runs its x86-64-v3 twin when the CPU has AVX2
/// and FMA ([`crate::simd`]; the same bits, wider vectors).
impl Chunk {
    /// Evaluates residuals, Jacobians and blocks at the problem's state.
    /// `fixed[κ]` has bit k set for every constant parameter of camera κ.
    pub fn evaluate<C: CameraModel>(
        &mut self,
        problem: &Problem<C>,
        fixed: &[u32],
        loss: &Loss,
        second_order: bool,
    ) -> Result<(), BehindCamera> {
        #[cfg(target_arch = "x86_64")]
        if crate::simd::v3() {
            // SAFETY: the CPU has AVX2 and FMA (simd::v3).
            return unsafe { v3::evaluate(self, problem, fixed, loss, second_order) };
        }
        self.evaluate_in::<C, Separate>(problem, fixed, loss, second_order)
    }

    /// ½ Σ ρ² of this chunk's observations at the candidate (see
    /// `candidate_cost_in`).
    pub fn candidate_cost<C: CameraModel>(
        &self,
        problem: &Problem<C>,
        cameras: &[C],
        loss: &Loss,
    ) -> f64 {
        #[cfg(target_arch = "x86_64")]
        if crate::simd::v3() {
            // SAFETY: as above.
            return unsafe { v3::candidate_cost(self, problem, cameras, loss) };
        }
        self.candidate_cost_in(problem, cameras, loss)
    }
}

/// The x86-64-v3 twins of the kernels above.
#[cfg(target_arch = "x86_64")]
mod v3 {
    use super::*;

    #[target_feature(enable = "avx2,fma")]
    pub(super) fn evaluate<C: CameraModel>(
        ch: &mut Chunk,
        problem: &Problem<C>,
        fixed: &[u32],
        loss: &Loss,
        second_order: bool,
    ) -> Result<(), BehindCamera> {
        ch.evaluate_in::<C, Fused>(problem, fixed, loss, second_order)
    }

    #[target_feature(enable = "avx2,fma")]
    pub(super) fn candidate_cost<C: CameraModel>(
        ch: &Chunk,
        problem: &Problem<C>,
        cameras: &[C],
        loss: &Loss,
    ) -> f64 {
        ch.candidate_cost_in(problem, cameras, loss)
    }
}
