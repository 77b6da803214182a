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

#[cfg(test)]
mod tests {
    use crate::blocks::{BehindCamera, Chunk, Pattern, MIN_DAMPING_SCALE};
    use crate::camera::{CameraModel, KanataniCamera};
    use crate::loss::Loss;
    use crate::problem::{Observation, Problem};
    use crate::schur::schur_equals_dense::problem;

    const D: usize = KanataniCamera::DIM;

    /// The whole problem as one chunk, evaluated.
    fn evaluated(p: &Problem<KanataniCamera>, fixed: &[u32], loss: &Loss) -> Chunk {
        let pattern = Pattern::new(p);
        let mut ch = Chunk::split(p, &pattern, 1, true, None).remove(0);
        assert_eq!(ch.points, 0..p.num_points());
        assert_eq!(
            ch.evaluate(p, fixed, loss, false),
            Ok(()),
            "every point is in front of its cameras"
        );
        ch
    }

    /// ½Σρ(‖ρ‖²) from the projections alone.
    fn cost(p: &Problem<KanataniCamera>, loss: &Loss) -> f64 {
        p.observations
            .iter()
            .map(|o| {
                let xy = p.cameras[o.camera as usize]
                    .project(&p.points[o.point as usize])
                    .expect("in front");
                let (dx, dy) = (xy[0] - o.xy[0], xy[1] - o.xy[1]);
                0.5 * loss.evaluate(dx * dx + dy * dy)[0]
            })
            .sum()
    }

    /// Central differences of `f` along camera parameter k of camera c
    /// (on the manifold, by `retract`) and along point coordinate i.
    fn d_camera<T>(
        p: &Problem<KanataniCamera>,
        c: usize,
        k: usize,
        f: impl Fn(&Problem<KanataniCamera>) -> T,
        sub: impl Fn(&T, &T, f64) -> T,
    ) -> T {
        // Small: the cost's third derivatives along a rotation are ~1e8.
        let h = 1e-6;
        let mut delta = [0.0; D];
        let (mut plus, mut minus) = (p.clone(), p.clone());
        delta[k] = h;
        plus.cameras[c] = p.cameras[c].retract(&delta);
        delta[k] = -h;
        minus.cameras[c] = p.cameras[c].retract(&delta);
        sub(&f(&plus), &f(&minus), 2.0 * h)
    }

    fn d_point<T>(
        p: &Problem<KanataniCamera>,
        a: usize,
        i: usize,
        f: impl Fn(&Problem<KanataniCamera>) -> T,
        sub: impl Fn(&T, &T, f64) -> T,
    ) -> T {
        // Small: the cost's third derivatives along a rotation are ~1e8.
        let h = 1e-6;
        let (mut plus, mut minus) = (p.clone(), p.clone());
        plus.points[a][i] += h;
        minus.points[a][i] -= h;
        sub(&f(&plus), &f(&minus), 2.0 * h)
    }

    fn close(what: &str, got: f64, expected: f64, scale: f64) {
        assert!(
            (got - expected).abs() <= 1e-6 * scale,
            "{what}: {got:e}, finite differences {expected:e}"
        );
    }

    /// The camera and point gradients a chunk accumulates are the central
    /// differences of the cost ½Σρ(‖ρ‖²), without a loss and with Huber's
    /// (the Triggs correction keeps J̃ᵀρ̃ = ρ′Jᵀρ, the exact gradient).
    #[test]
    fn the_gradient_is_that_of_the_cost() {
        let p = problem();
        let fixed = vec![0u32; p.num_cameras()];
        for loss in [Loss::Trivial, Loss::Huber(0.8)] {
            let ch = evaluated(&p, &fixed, &loss);
            assert!((ch.cost - cost(&p, &loss)).abs() <= 1e-12 * ch.cost);
            if loss != Loss::Trivial {
                assert!(
                    ch.weight.iter().any(|&w| w < 1.0),
                    "some residual is beyond Huber's threshold"
                );
            }
            let scale = ch
                .gc
                .iter()
                .chain(&ch.gp)
                .map(|v| v.abs())
                .fold(1.0, f64::max);
            let sub = |a: &f64, b: &f64, h: f64| (a - b) / h;
            for c in 0..p.num_cameras() {
                for k in 0..D {
                    let fd = d_camera(&p, c, k, |q| cost(q, &loss), sub);
                    close(
                        &format!("{loss:?} g_c[{c}][{k}]"),
                        ch.gc[c * D + k],
                        fd,
                        scale,
                    );
                }
            }
            for a in 0..p.num_points() {
                for i in 0..3 {
                    let fd = d_point(&p, a, i, |q| cost(q, &loss), sub);
                    close(
                        &format!("{loss:?} g_p[{a}][{i}]"),
                        ch.gp[a * 3 + i],
                        fd,
                        scale,
                    );
                }
            }
        }
    }

    /// The residuals of every observation, in the sorted order (2 each).
    fn residuals(p: &Problem<KanataniCamera>) -> Vec<f64> {
        p.observations
            .iter()
            .flat_map(|o| {
                let xy = p.cameras[o.camera as usize]
                    .project(&p.points[o.point as usize])
                    .expect("in front");
                [xy[0] - o.xy[0], xy[1] - o.xy[1]]
            })
            .collect()
    }

    /// The Gauss–Newton blocks G_κ = Σ J_cᵀJ_c and E_α = Σ J_pᵀJ_p, and the
    /// stored Jacobians, are those of central differences of the
    /// residuals.
    #[test]
    fn the_gauss_newton_blocks_are_those_of_finite_difference_jacobians() {
        let p = problem();
        let (nc, np, no) = (p.num_cameras(), p.num_points(), p.observations.len());
        let ch = evaluated(&p, &vec![0; nc], &Loss::Trivial);
        let sub = |a: &Vec<f64>, b: &Vec<f64>, h: f64| -> Vec<f64> {
            a.iter().zip(b).map(|(a, b)| (a - b) / h).collect()
        };
        // Per camera parameter (c, k): its column of the stacked Jacobian.
        let cam_cols: Vec<Vec<f64>> = (0..nc * D)
            .map(|i| d_camera(&p, i / D, i % D, residuals, sub))
            .collect();
        let point_cols: Vec<Vec<f64>> = (0..np * 3)
            .map(|i| d_point(&p, i / 3, i % 3, residuals, sub))
            .collect();
        let jscale = ch
            .jc
            .iter()
            .chain(&ch.jp)
            .map(|v| v.abs())
            .fold(1.0, f64::max);
        for (oi, o) in p.observations.iter().enumerate() {
            let c = o.camera as usize;
            for r in 0..2 {
                for k in 0..D {
                    close(
                        &format!("J_c of observation {oi}, row {r}, parameter {k}"),
                        ch.jc[oi * 2 * D + r * D + k],
                        cam_cols[c * D + k][oi * 2 + r],
                        jscale,
                    );
                }
                for i in 0..3 {
                    close(
                        &format!("J_p of observation {oi}, row {r}, coordinate {i}"),
                        ch.jp[oi * 6 + r * 3 + i],
                        point_cols[o.point as usize * 3 + i][oi * 2 + r],
                        jscale,
                    );
                }
            }
        }
        let dot = |a: &[f64], b: &[f64], rows: std::ops::Range<usize>| -> f64 {
            rows.map(|j| a[j] * b[j]).sum()
        };
        let gscale = ch.g.iter().map(|v| v.abs()).fold(1.0, f64::max);
        for c in 0..nc {
            for k in 0..D {
                for l in 0..D {
                    let fd = dot(&cam_cols[c * D + k], &cam_cols[c * D + l], 0..2 * no);
                    close(
                        &format!("G[{c}][{k}][{l}]"),
                        ch.g[c * D * D + k * D + l],
                        fd,
                        gscale,
                    );
                }
                let fd = dot(&cam_cols[c * D + k], &cam_cols[c * D + k], 0..2 * no);
                close(
                    &format!("diag G[{c}][{k}]"),
                    ch.g_diag_gn[c * D + k],
                    fd,
                    gscale,
                );
            }
        }
        let escale = ch.e.iter().map(|v| v.abs()).fold(1.0, f64::max);
        for a in 0..np {
            for i in 0..3 {
                for j in 0..3 {
                    let fd = dot(&point_cols[a * 3 + i], &point_cols[a * 3 + j], 0..2 * no);
                    close(
                        &format!("E[{a}][{i}][{j}]"),
                        ch.e[a * 9 + i * 3 + j],
                        fd,
                        escale,
                    );
                }
            }
        }
    }

    /// ρ′ of each loss, written out from its definition (crate::loss).
    fn rho1(loss: &Loss, s: f64) -> f64 {
        match *loss {
            Loss::Trivial => 1.0,
            Loss::Huber(a) if s <= a * a => 1.0,
            Loss::Huber(a) => a / s.sqrt(),
            Loss::Cauchy(a) => 1.0 / (1.0 + s / (a * a)),
            Loss::SoftL1(a) => 1.0 / (1.0 + s / (a * a)).sqrt(),
        }
    }

    /// A robust loss scales each residual and its Jacobians by √ρ′(s) (ρ″ ≤
    /// 0 for these losses, so the Triggs correction has α = 0), records that
    /// scale as the observation's weight and counts ½ρ(s) in the cost; an
    /// inlier of Huber's keeps weight 1 and its residual.
    #[test]
    fn a_robust_loss_weights_residuals_and_jacobians_by_its_definition() {
        let p = problem();
        let fixed = vec![0u32; p.num_cameras()];
        let plain = evaluated(&p, &fixed, &Loss::Trivial);
        for loss in [Loss::Huber(0.8), Loss::Cauchy(0.5), Loss::SoftL1(1.0)] {
            let ch = evaluated(&p, &fixed, &loss);
            let mut expected_cost = 0.0;
            let (mut inliers, mut outliers) = (0, 0);
            for lo in 0..p.observations.len() {
                let r = [plain.residual[lo * 2], plain.residual[lo * 2 + 1]];
                let s = r[0] * r[0] + r[1] * r[1];
                expected_cost += 0.5 * loss.evaluate(s)[0];
                let w = rho1(&loss, s).sqrt();
                if w == 1.0 {
                    inliers += 1;
                } else {
                    outliers += 1;
                }
                let near = |a: f64, b: f64, scale: f64| (a - b).abs() <= 1e-12 * scale.max(1.0);
                assert!(near(ch.weight[lo], w, 1.0), "{loss:?} weight of {lo}");
                for i in 0..2 {
                    assert!(near(ch.residual[lo * 2 + i], w * r[i], r[i].abs()));
                }
                for i in 0..2 * D {
                    let j = plain.jc[lo * 2 * D + i];
                    assert!(near(ch.jc[lo * 2 * D + i], w * j, j.abs()), "{loss:?} J_c");
                }
                for i in 0..6 {
                    let j = plain.jp[lo * 6 + i];
                    assert!(near(ch.jp[lo * 6 + i], w * j, j.abs()), "{loss:?} J_p");
                }
            }
            assert!((ch.cost - expected_cost).abs() <= 1e-12 * expected_cost);
            assert!(ch.cost < plain.cost, "{loss:?} discounts large residuals");
            assert!(outliers > 0);
            if let Loss::Huber(_) = loss {
                assert!(inliers > 0, "Huber keeps its inliers as they are");
            }
        }
    }

    /// Camera 3 moved so that about half the points it sees are behind it.
    fn with_points_behind_camera_3() -> (Problem<KanataniCamera>, Vec<Observation>) {
        let mut p = problem();
        let cam = &p.cameras[3];
        let mut depths: Vec<f64> = p
            .observations
            .iter()
            .filter(|o| o.camera == 3)
            .map(|o| cam.to_camera(&p.points[o.point as usize])[2])
            .collect();
        depths.sort_by(f64::total_cmp);
        let mid = depths.len() / 2;
        // Moving the centre by Δ along z lowers every depth by Δ·r₃₃.
        let shift = 0.5 * (depths[mid - 1] + depths[mid]) / cam.r[2][2];
        p.cameras[3].t[2] += shift;
        let (front, behind): (Vec<Observation>, Vec<Observation>) =
            p.observations.iter().copied().partition(|o| {
                p.cameras[o.camera as usize]
                    .project(&p.points[o.point as usize])
                    .is_some()
            });
        assert!(!behind.is_empty() && behind.iter().all(|o| o.camera == 3));
        assert!(front.iter().any(|o| o.camera == 3));
        (p, front)
    }

    /// COLMAP's rule: with `set_zero_behind(true)` an observation behind
    /// its camera has residual 0, weight 0 and no derivative, so the cost
    /// and every block are those of the problem without it; without the
    /// rule the evaluation names the point and camera. The candidate cost
    /// follows the same rule (+∞ without it).
    #[test]
    fn behind_the_camera_colmaps_rule_contributes_nothing() {
        let (mut p, front) = with_points_behind_camera_3();
        let nc = p.num_cameras();
        let fixed = vec![0u32; nc];
        let pattern = Pattern::new(&p);
        let mut ch = Chunk::split(&p, &pattern, 1, true, None).remove(0);
        match ch.evaluate(&p, &fixed, &Loss::Trivial, false) {
            Err(BehindCamera { point, camera }) => {
                assert_eq!(camera, 3);
                assert!(p.cameras[3].project(&p.points[point]).is_none());
            }
            Ok(()) => panic!("a point behind its camera was evaluated"),
        }
        ch.x_new = p.points.clone();
        assert_eq!(
            ch.candidate_cost(&p, &p.cameras, &Loss::Trivial),
            f64::INFINITY
        );

        p.set_zero_behind(true);
        let zeroed = evaluated(&p, &fixed, &Loss::Trivial);
        let mut only_front =
            Problem::new(p.cameras.clone(), p.points.clone(), front).expect("a valid problem");
        only_front.set_zero_behind(true);
        let reference = evaluated(&only_front, &fixed, &Loss::Trivial);
        for (lo, o) in p.observations.iter().enumerate() {
            if p.cameras[o.camera as usize]
                .project(&p.points[o.point as usize])
                .is_none()
            {
                assert_eq!(zeroed.weight[lo], 0.0);
                assert_eq!(&zeroed.residual[lo * 2..lo * 2 + 2], &[0.0, 0.0]);
                assert!(zeroed.jc[lo * 2 * D..(lo + 1) * 2 * D]
                    .iter()
                    .all(|&v| v == 0.0));
                assert!(zeroed.jp[lo * 6..lo * 6 + 6].iter().all(|&v| v == 0.0));
            }
        }
        let same = |what: &str, a: &[f64], b: &[f64]| {
            let scale = b.iter().map(|v| v.abs()).fold(1.0, f64::max);
            for (i, (x, y)) in a.iter().zip(b).enumerate() {
                assert!((x - y).abs() <= 1e-12 * scale, "{what}[{i}]: {x} vs {y}");
            }
        };
        same("cost", &[zeroed.cost], &[reference.cost]);
        same("g_c", &zeroed.gc, &reference.gc);
        same("G", &zeroed.g, &reference.g);
        same("g_p", &zeroed.gp, &reference.gp);
        same("E", &zeroed.e, &reference.e);
        let mut ch = zeroed;
        ch.x_new = p.points.clone();
        let candidate = ch.candidate_cost(&p, &p.cameras, &Loss::Trivial);
        same("candidate cost", &[candidate], &[reference.cost]);
    }

    /// A constant camera parameter gets no gradient and zero rows and
    /// columns of G; a constant point no gradient and a zero E (its damping
    /// scale floored); every other entry is as without the constants.
    #[test]
    fn constant_parameters_get_no_gradient() {
        let mut p = problem();
        let nc = p.num_cameras();
        let free = evaluated(&p, &vec![0; nc], &Loss::Trivial);
        let mut fixed = vec![0u32; nc];
        fixed[1] = (1 << 1) | (1 << 6); // camera 2's u0 and ω_x
        p.fixed_points[2] = true;
        let ch = evaluated(&p, &fixed, &Loss::Trivial);
        let held = |c: usize, k: usize| fixed[c] & (1 << k) != 0;
        for c in 0..nc {
            for k in 0..D {
                if held(c, k) {
                    assert_eq!(ch.gc[c * D + k], 0.0, "g_c[{c}][{k}]");
                } else {
                    assert_eq!(ch.gc[c * D + k], free.gc[c * D + k]);
                }
                for l in 0..D {
                    let v = ch.g[c * D * D + k * D + l];
                    if held(c, k) || held(c, l) {
                        assert_eq!(v, 0.0, "G[{c}][{k}][{l}]");
                    } else {
                        assert_eq!(v, free.g[c * D * D + k * D + l]);
                    }
                }
            }
        }
        for a in 0..p.num_points() {
            if a == 2 {
                assert!(ch.gp[6..9].iter().all(|&v| v == 0.0));
                assert!(ch.e[18..27].iter().all(|&v| v == 0.0));
                assert!(ch.e_diag_gn[6..9].iter().all(|&v| v == MIN_DAMPING_SCALE));
            } else {
                assert_eq!(&ch.gp[a * 3..a * 3 + 3], &free.gp[a * 3..a * 3 + 3]);
                assert_eq!(&ch.e[a * 9..a * 9 + 9], &free.e[a * 9..a * 9 + 9]);
            }
        }
        // The cost does not depend on what is held.
        assert_eq!(ch.cost, free.cost);
    }
}
