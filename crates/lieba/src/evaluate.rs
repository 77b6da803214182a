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
                let projected = problem.cameras[cam].project_with_jacobians(xa, jc, jp);
                // COLMAP's rule (`Problem::zero_behind`): behind the camera,
                // residual 0 and no derivative.
                let behind = projected.is_none();
                if behind && !problem.zero_behind {
                    return Err(BehindCamera {
                        point: a,
                        camera: cam,
                    });
                }
                let pred = projected.unwrap_or([0.0; 2]);
                if point_fixed || behind {
                    jp.fill(0.0);
                }
                if behind {
                    jc.fill(0.0);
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
                // The residual that the curvature term multiplies (Σ of a
                // block's residuals; the corrected one with a loss).
                let mut rho_curvature = [0.0; 2];
                let rho = if behind {
                    // Weight 0 marks it for the acceleration.
                    self.weight[lo] = 0.0;
                    [0.0; 2]
                } else if let Some(kps) = problem.keypoints_of_block(oi) {
                    let (rho, weight, cost, sum) = combine_keypoints(kps, pred, loss, jc, jp, dim);
                    self.cost += cost;
                    self.weight[lo] = weight;
                    rho_curvature = sum;
                    rho
                } else {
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
                    rho_curvature = rho;
                    rho
                };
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
                if second_order && !behind {
                    // W_ακ = J_pᵀJ_c + the curvature's point–camera block.
                    let w = &mut self.w[lo * 3 * dim..(lo + 1) * 3 * dim];
                    let h = &mut self.h_local;
                    h.fill(0.0);
                    if problem.cameras[cam].add_residual_hessian(xa, rho_curvature, h) {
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
            // A damping scale of exactly 0 (no residual of the point has a
            // derivative there) is floored, as the cameras' are
            // (`CameraSums::floor_damping`).
            for d in &mut e_diag {
                if *d == 0.0 {
                    *d = crate::blocks::MIN_DAMPING_SCALE;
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
        let one = |sq: f64| {
            0.5 * if loss.is_trivial() {
                sq
            } else {
                loss.evaluate(sq)[0]
            }
        };
        for oi in self.obs.clone() {
            let o = &problem.observations[oi];
            let x = &self.x_new[o.point as usize - self.points.start];
            let Some(p) = cameras[o.camera as usize].project(x) else {
                if problem.zero_behind {
                    continue;
                }
                return f64::INFINITY;
            };
            let sq = |xy: &[f64; 2]| {
                let (dx, dy) = (p[0] - xy[0], p[1] - xy[1]);
                dx * dx + dy * dy
            };
            match problem.keypoints_of_block(oi) {
                None => cost += one(sq(&o.xy)),
                Some(kps) => cost += kps.iter().map(|xy| one(sq(xy))).sum::<f64>(),
            }
        }
        cost
    }
}

/// The residuals of one block's several keypoints xᵢ, projected at `pred`
/// with Jacobians `jc`, `jp`, as one residual of the block: replaces the
/// Jacobians by L·J and returns (L⁻ᵀ b, a scalar weight for the
/// acceleration's finite difference, the cost ½Σρ(‖rᵢ‖²), Σ r̃ᵢ for the
/// curvature), where LᵀL = M = Σ AᵢᵀAᵢ and b = Σ Aᵢᵀ r̃ᵢ, Aᵢ and r̃ᵢ
/// keypoint i's Triggs-corrected factor and residual (Aᵢ = I, r̃ᵢ = rᵢ
/// without a loss: L = √n·I). Then JᵀM J and Jᵀb, the Gauss–Newton blocks
/// and gradient, are the sums of the keypoints' own, exactly, and so is
/// the model's decrease ρ̃ᵀJ̃Δ + ½‖J̃Δ‖². Out of line: only blocks of
/// several keypoints call it, and the evaluation's loop stays as it was.
#[inline(never)]
fn combine_keypoints(
    kps: &[[f64; 2]],
    pred: [f64; 2],
    loss: &Loss,
    jc: &mut [f64],
    jp: &mut [f64; 6],
    dim: usize,
) -> ([f64; 2], f64, f64, [f64; 2]) {
    let mut cost = 0.0;
    let mut sum = [0.0; 2];
    if loss.is_trivial() {
        for xy in kps {
            let r = [pred[0] - xy[0], pred[1] - xy[1]];
            cost += 0.5 * (r[0] * r[0] + r[1] * r[1]);
            sum = [sum[0] + r[0], sum[1] + r[1]];
        }
        let s = (kps.len() as f64).sqrt();
        jc.iter_mut().for_each(|v| *v *= s);
        jp.iter_mut().for_each(|v| *v *= s);
        return ([sum[0] / s, sum[1] / s], s, cost, sum);
    }
    // M (symmetric: m00, m01, m11) and b.
    let (mut m00, mut m01, mut m11) = (0.0, 0.0, 0.0);
    let mut b = [0.0; 2];
    for xy in kps {
        let r = [pred[0] - xy[0], pred[1] - xy[1]];
        let sq = r[0] * r[0] + r[1] * r[1];
        cost += 0.5 * loss.evaluate(sq)[0];
        let (scale, sqrt_rho1, alpha_s) = loss.corrector(sq);
        // A = √ρ′ (I − (α/s) r rᵀ), r̃ = scale·r.
        let a00 = sqrt_rho1 * (1.0 - alpha_s * r[0] * r[0]);
        let a01 = -sqrt_rho1 * alpha_s * r[0] * r[1];
        let a11 = sqrt_rho1 * (1.0 - alpha_s * r[1] * r[1]);
        m00 += a00 * a00 + a01 * a01;
        m01 += a00 * a01 + a01 * a11;
        m11 += a01 * a01 + a11 * a11;
        let rt = [scale * r[0], scale * r[1]];
        // A is symmetric: Aᵀr̃ = A r̃.
        b[0] += a00 * rt[0] + a01 * rt[1];
        b[1] += a01 * rt[0] + a11 * rt[1];
        sum = [sum[0] + rt[0], sum[1] + rt[1]];
    }
    let l00 = m00.sqrt();
    let l01 = if l00 > 0.0 { m01 / l00 } else { 0.0 };
    let d = m11 - l01 * l01;
    if !(l00 > 0.0) || !(d > 0.0) {
        // Every ρ′ is 0: so are M and b, and the block has no step.
        jc.iter_mut().for_each(|v| *v = 0.0);
        jp.iter_mut().for_each(|v| *v = 0.0);
        return ([0.0; 2], 0.0, cost, [0.0; 2]);
    }
    let l11 = d.sqrt();
    for k in 0..dim {
        let (j0, j1) = (jc[k], jc[dim + k]);
        jc[k] = l00 * j0 + l01 * j1;
        jc[dim + k] = l11 * j1;
    }
    for i in 0..3 {
        let (j0, j1) = (jp[i], jp[3 + i]);
        jp[i] = l00 * j0 + l01 * j1;
        jp[3 + i] = l11 * j1;
    }
    let r0 = b[0] / l00;
    let rho = [r0, (b[1] - l01 * r0) / l11];
    (rho, (0.5 * (m00 + m11)).sqrt(), cost, sum)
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
