//! Elimination of the points: the Schur complement (method.md §6, Eqs. 30–31).
//!
//! The damped normal equations, cameras c and points p, are
//!
//! ```text
//!     ┌ G   Wᵀ ┐ ┌Δc┐     ┌g_c┐       G = blockdiag(G_κ) + damping
//!     └ W   E  ┘ └Δp┘ = − └g_p┘       E = blockdiag(E_α) + damping
//! ```
//!
//! E is block diagonal (3×3 per point), so the points are eliminated one at
//! a time. The reduced camera system (Eq. 30) is
//!
//! ```text
//!     S Δc = −g_c + Σ_α W_αᵀ E_α⁻¹ g_α,    S = G − Σ_α W_αᵀ E_α⁻¹ W_α
//! ```
//!
//! where point α contributes −W_ακᵀ E_α⁻¹ W_αλ to block (κ, λ) for every
//! pair of cameras that both see it; and back substitution (Eq. 31) is
//!
//! ```text
//!     Δp_α = −E_α⁻¹ (g_α + Σ_κ W_ακ Δc_κ).
//! ```
//!
//! Damping multiplies each diagonal element by (1 + λ) in the paper's form
//! (H + λ·diag H); with second-order terms in H the scale is the diagonal of
//! the Gauss–Newton part, which is never negative.

use crate::blocks::{add_wt_times, ChainPlan, Chunk, NotPositiveDefinite, Pattern, SharedPlan};
use crate::camera::{block_size, with_baseline_block_size, with_block_size, CameraModel, MAX_DIM};
use crate::problem::{Problem, Tracks};
use crate::simd::{Fused, MulAdd, Separate};

/// Beyond this a point's own damping gives up: its block is not made
/// definite by any reasonable damping (not finite, or zero scale).
const MAX_POINT_DAMPING: f64 = 1e16;

/// Inverse of a symmetric 3×3 matrix by Cholesky, `None` unless positive
/// definite (every pivot above 0 and finite).
#[inline(always)]
fn spd_inverse3(m: &[f64; 9]) -> Option<[f64; 9]> {
    let l00 = m[0].sqrt();
    if !(l00 > 0.0) || !l00.is_finite() {
        return None;
    }
    let l10 = m[3] / l00;
    let l20 = m[6] / l00;
    let d1 = m[4] - l10 * l10;
    if !(d1 > 0.0) {
        return None;
    }
    let l11 = d1.sqrt();
    let l21 = (m[7] - l20 * l10) / l11;
    let d2 = m[8] - l20 * l20 - l21 * l21;
    if !(d2 > 0.0) {
        return None;
    }
    let l22 = d2.sqrt();
    // L⁻¹ (lower triangular), then M⁻¹ = L⁻ᵀ L⁻¹.
    let i00 = 1.0 / l00;
    let i11 = 1.0 / l11;
    let i22 = 1.0 / l22;
    let i10 = -l10 * i00 * i11;
    let i21 = -l21 * i11 * i22;
    let i20 = -(l20 * i00 + l21 * i10) * i22;
    let inv = [
        i00 * i00 + i10 * i10 + i20 * i20,
        i10 * i11 + i20 * i21,
        i20 * i22,
        i10 * i11 + i20 * i21,
        i11 * i11 + i21 * i21,
        i21 * i22,
        i20 * i22,
        i21 * i22,
        i22 * i22,
    ];
    inv.iter().all(|v| v.is_finite()).then_some(inv)
}

impl Chunk {
    /// Eliminates this chunk's points with damping λ: fills `e_inv`, and the
    /// chunk's partial sums `s_diag`, `s_pairs` (−Σ Wᵀ E⁻¹ W) and `rhs`
    /// (Σ Wᵀ E⁻¹ g_α).
    #[inline(always)]
    fn eliminate_in<M: MulAdd, const STORED: bool>(
        &mut self,
        dim: usize,
        tracks: Tracks,
        pattern: &Pattern,
        lambda: f64,
        adaptive: bool,
        with_pairs: bool,
    ) -> Result<(), NotPositiveDefinite> {
        assert!(dim <= MAX_DIM);
        let dd = dim * dim;
        for &k in &self.touched_cameras {
            let k = k as usize;
            self.s_diag[k * dd..(k + 1) * dd].fill(0.0);
            self.rhs[k * dim..(k + 1) * dim].fill(0.0);
        }
        for &p in &self.touched_pairs {
            let p = p as usize;
            self.s_pairs[p * dd..(p + 1) * dd].fill(0.0);
        }
        self.s_shared.fill(0.0);
        self.s_chain.fill(0.0);
        let shared = self.shared.clone();
        let chain = self.chain.clone();
        let ranges = tracks.point_start;
        // Whether W is stored: a parameter of the kernel, so that the
        // stored path's loop is round 2's as compiled then (with the test
        // for W inside the loop, the elimination was 15 % slower).
        debug_assert!(if STORED {
            self.w.len() == 3 * dim * self.obs.len()
        } else {
            self.w.is_empty()
        });
        for a in self.points.clone() {
            let la = a - self.points.start;
            // E_α + λ_α D_α. With second-order terms E_α can be indefinite
            // (a point with a large residual); then this point alone gets
            // more damping, ×10 at a time, so that one outlier does not hold
            // the damping of every other unknown high. The quadratic model
            // stays exact: its damping is per point.
            if tracks.fixed_points[a] {
                // A constant point: no step (E⁻¹ = 0) and, its Jacobian
                // being zero, nothing to eliminate.
                self.e_inv[la * 9..la * 9 + 9].fill(0.0);
                self.lambda_point[la] = 0.0;
                continue;
            }
            let e: [f64; 9] = self.e[la * 9..la * 9 + 9].try_into().unwrap();
            let mut lambda_a = lambda;
            let inv = loop {
                let mut m = e;
                for i in 0..3 {
                    m[i * 4] += lambda_a * self.e_diag_gn[la * 3 + i];
                }
                if let Some(inv) = spd_inverse3(&m) {
                    break inv;
                }
                if !adaptive || lambda_a > MAX_POINT_DAMPING {
                    return Err(NotPositiveDefinite::Point { index: a });
                }
                lambda_a = (lambda_a * 10.0).max(1e-8);
            };
            self.lambda_point[la] = lambda_a;
            self.e_inv[la * 9..la * 9 + 9].copy_from_slice(&inv);
            let gp = &self.gp[la * 3..la * 3 + 3];
            // v = E⁻¹ g_α
            let v = [
                inv[0] * gp[0] + inv[1] * gp[1] + inv[2] * gp[2],
                inv[3] * gp[0] + inv[4] * gp[1] + inv[5] * gp[2],
                inv[6] * gp[0] + inv[7] * gp[1] + inv[8] * gp[2],
            ];
            let o0 = ranges[a] - self.obs.start;
            let count = ranges[a + 1] - ranges[a];
            let pair_start = pattern.pair_start[a];
            let chain_links = !with_pairs && chain.is_some();
            let span = 3 * dim;
            if STORED || !with_pairs {
                // W stored, or S matrix-free: each observation's Y_i, then
                // the pairs from the stored W. (The loop below, run
                // matrix-free, made that path 50 % slower on the ring.)
                for i in 0..count {
                    let cam = tracks.observations[ranges[a] + i].camera as usize;
                    // W and Y in locals (see `local`).
                    let mut w_copy = [0.0; 3 * MAX_DIM];
                    self.w_stored_or_formed::<M, STORED>(o0 + i, dim, &mut w_copy[..span]);
                    let w = &w_copy[..span];
                    let mut y_copy = [0.0; 3 * MAX_DIM];
                    self.eliminate_observation::<M>(dim, cam, &inv, &v, w, &mut y_copy[..span]);
                    if with_pairs || chain_links {
                        self.y[i * span..(i + 1) * span].copy_from_slice(&y_copy[..span]);
                    }
                    if chain_links && !STORED {
                        self.w_point[i * span..(i + 1) * span].copy_from_slice(w);
                    }
                }
                if with_pairs {
                    // Off-diagonal blocks for every pair i < j of this
                    // point's views, −W_iᵀ Y_j, W_i read where it is stored.
                    let mut pid = pair_start;
                    for i in 0..count {
                        let w = &self.w[(o0 + i) * span..(o0 + i + 1) * span];
                        for j in i + 1..count {
                            let p = pattern.point_pairs[pid] as usize;
                            pid += 1;
                            let y = &self.y[j * span..(j + 1) * span];
                            sub_wt_y::<M>(dim, &mut self.s_pairs[p * dd..(p + 1) * dd], w, y);
                        }
                    }
                }
            } else {
                // Assembled S with W formed: per observation j, Y_j and the
                // off-diagonal blocks of the pairs (i, j), i < j, −W_iᵀ Y_j,
                // W_i from the point's scratch, where each W goes once
                // formed. The pairs are visited j-major here and i-major
                // above, and the bits are the same because a pair block
                // gets at most one term per point (a point's observations
                // are of distinct cameras: `Problem::new`).
                for j in 0..count {
                    let cam = tracks.observations[ranges[a] + j].camera as usize;
                    let mut w_copy = [0.0; 3 * MAX_DIM];
                    self.w_stored_or_formed::<M, false>(o0 + j, dim, &mut w_copy[..span]);
                    let w = &w_copy[..span];
                    let mut y_copy = [0.0; 3 * MAX_DIM];
                    self.eliminate_observation::<M>(dim, cam, &inv, &v, w, &mut y_copy[..span]);
                    let y = &y_copy[..span];
                    for i in 0..j {
                        // (i, j)'s place among the point's pairs, which the
                        // pattern numbers i-major.
                        let at = i * count - i * (i + 1) / 2 + (j - i - 1);
                        let p = pattern.point_pairs[pair_start + at] as usize;
                        let wi = &self.w_point[i * span..(i + 1) * span];
                        sub_wt_y::<M>(dim, &mut self.s_pairs[p * dd..(p + 1) * dd], wi, y);
                    }
                    self.w_point[j * span..(j + 1) * span].copy_from_slice(w);
                }
            }
            if let Some(plan) = &shared {
                sub_shared_blocks(
                    plan,
                    &inv,
                    &mut self.s_shared,
                    &mut self.shared_sum,
                    &mut self.shared_touched,
                );
            }
            // The chain preconditioner's links: the pair blocks it keeps.
            if let Some(chain) = chain.as_ref().filter(|_| chain_links) {
                let mut pid = pair_start;
                for i in 0..count {
                    for j in i + 1..count {
                        let s = chain.slot[pattern.point_pairs[pid] as usize];
                        pid += 1;
                        if s == ChainPlan::NONE {
                            continue;
                        }
                        let s = s as usize;
                        // Rows are the slot's first camera's.
                        let ci = tracks.observations[ranges[a] + i].camera;
                        let (r, c) = if ci == chain.slot_cameras[s].0 {
                            (i, j)
                        } else {
                            (j, i)
                        };
                        // W_r where it is stored, else from the scratch.
                        let w = if STORED {
                            &self.w[(o0 + r) * span..(o0 + r + 1) * span]
                        } else {
                            &self.w_point[r * span..(r + 1) * span]
                        };
                        let y = &self.y[c * span..(c + 1) * span];
                        sub_wt_y::<M>(dim, &mut self.s_chain[s * dd..(s + 1) * dd], w, y);
                    }
                }
            }
        }
        Ok(())
    }

    /// One observation's part of the elimination, W its block (a local
    /// copy), camera `cam`, E⁻¹ `inv` and v = E⁻¹g_α of its point: Y =
    /// E⁻¹W into `y`, and the camera's right-hand side Wᵀv, diagonal block
    /// −WᵀY and shared columns.
    #[inline(always)]
    fn eliminate_observation<M: MulAdd>(
        &mut self,
        dim: usize,
        cam: usize,
        inv: &[f64; 9],
        v: &[f64; 3],
        w: &[f64],
        y: &mut [f64],
    ) {
        let dd = dim * dim;
        for r in 0..3 {
            for k in 0..dim {
                y[r * dim + k] = M::dot3(
                    [inv[r * 3], inv[r * 3 + 1], inv[r * 3 + 2]],
                    [w[k], w[dim + k], w[2 * dim + k]],
                );
            }
        }
        let rhs = &mut self.rhs[cam * dim..(cam + 1) * dim];
        for k in 0..dim {
            rhs[k] += w[k] * v[0] + w[dim + k] * v[1] + w[2 * dim + k] * v[2];
        }
        // The whole block, though only its lower triangle is read (S is
        // symmetric): full rows vectorise, the triangle's rows of length
        // k + 1 did not. The lower triangle's sums are the same operations
        // as before.
        sub_wt_y::<M>(dim, &mut self.s_diag[cam * dd..(cam + 1) * dd], w, y);
        if let Some(plan) = &self.shared {
            add_shared_columns(
                plan,
                cam,
                dim,
                w,
                &mut self.shared_sum,
                &mut self.shared_touched,
            );
        }
    }

    /// Back substitution (Eq. 31) for this chunk's points given the camera
    /// step `dc` (DIM per camera), into `dp`. Returns
    /// (g_pᵀΔp, Δpᵀ D_p Δp) for the model's predicted decrease, and ‖Δp‖².
    #[inline(always)]
    fn back_substitute_in<M: MulAdd, const STORED: bool>(
        &mut self,
        dim: usize,
        tracks: Tracks,
        dc: &[f64],
    ) -> (f64, f64, f64) {
        let (mut gdp, mut dpd, mut norm2) = (0.0, 0.0, 0.0);
        for a in self.points.clone() {
            let la = a - self.points.start;
            let g = [self.gp[la * 3], self.gp[la * 3 + 1], self.gp[la * 3 + 2]];
            let dp = self.point_step::<M, STORED>(dim, tracks, a, g, dc);
            for r in 0..3 {
                self.dp[la * 3 + r] = dp[r];
                gdp += g[r] * dp[r];
                dpd += self.lambda_point[la] * self.e_diag_gn[la * 3 + r] * dp[r] * dp[r];
                norm2 += dp[r] * dp[r];
            }
        }
        (gdp, dpd, norm2)
    }

    /// −E_α⁻¹ (g + Σ_κ W_ακ Δc_κ) for point α, with the E_α⁻¹ of the last
    /// elimination.
    #[inline(always)]
    fn point_step<M: MulAdd, const STORED: bool>(
        &self,
        dim: usize,
        tracks: Tracks,
        a: usize,
        g: [f64; 3],
        dc: &[f64],
    ) -> [f64; 3] {
        let ranges = tracks.point_start;
        let mut b = g;
        for oi in ranges[a]..ranges[a + 1] {
            let cam = tracks.observations[oi].camera as usize;
            let lo = oi - self.obs.start;
            self.add_w_times::<M, STORED>(lo, dim, &dc[cam * dim..(cam + 1) * dim], &mut b);
        }
        let la = a - self.points.start;
        let inv = &self.e_inv[la * 9..la * 9 + 9];
        std::array::from_fn(|r| {
            -(inv[r * 3] * b[0] + inv[r * 3 + 1] * b[1] + inv[r * 3 + 2] * b[2])
        })
    }

    /// This chunk's part of the matrix-free product: prod_κ = Σ_α W_ακᵀ
    /// E_α⁻¹ (Σ_λ W_αλ v_λ), with the E_α⁻¹ of the last elimination.
    #[inline(always)]
    fn schur_product_in<M: MulAdd, const STORED: bool>(
        &mut self,
        dim: usize,
        tracks: Tracks,
        v: &[f64],
    ) {
        assert!(dim <= MAX_DIM);
        for &k in &self.touched_cameras {
            let k = k as usize;
            self.prod[k * dim..(k + 1) * dim].fill(0.0);
        }
        let ranges = tracks.point_start;
        // W is stored for the matrix-free product (`Chunk::store_w`) and
        // read in place here; multiplied in product form if it is not.
        for a in self.points.clone() {
            let la = a - self.points.start;
            let mut y = [0.0; 3];
            for oi in ranges[a]..ranges[a + 1] {
                let cam = tracks.observations[oi].camera as usize;
                let lo = oi - self.obs.start;
                self.add_w_times::<M, STORED>(lo, dim, &v[cam * dim..(cam + 1) * dim], &mut y);
            }
            let inv = &self.e_inv[la * 9..la * 9 + 9];
            let z: [f64; 3] = std::array::from_fn(|r| {
                inv[r * 3] * y[0] + inv[r * 3 + 1] * y[1] + inv[r * 3 + 2] * y[2]
            });
            for oi in ranges[a]..ranges[a + 1] {
                let cam = tracks.observations[oi].camera as usize;
                let lo = oi - self.obs.start;
                if STORED {
                    let mut w_copy = [0.0; 3 * MAX_DIM];
                    self.w_stored_or_formed::<M, true>(lo, dim, &mut w_copy[..3 * dim]);
                    let w = &w_copy[..3 * dim];
                    let out = &mut self.prod[cam * dim..(cam + 1) * dim];
                    for k in 0..dim {
                        out[k] += M::dot3([w[k], w[dim + k], w[2 * dim + k]], z);
                    }
                } else {
                    let (jc, jp) = self.local_jacobians(lo, dim);
                    let out = &mut self.prod[cam * dim..(cam + 1) * dim];
                    add_wt_times::<M>(&jc, &jp, dim, z, out);
                }
            }
        }
    }

    /// The candidate points X + α·ΔX.
    pub fn move_points(&mut self, points: &[[f64; 3]], alpha: f64) {
        for (la, a) in self.points.clone().enumerate() {
            let x = &points[a];
            let dp = &self.dp[la * 3..la * 3 + 3];
            self.x_new[la] = [
                x[0] + alpha * dp[0],
                x[1] + alpha * dp[1],
                x[2] + alpha * dp[2],
            ];
        }
    }
}

impl Chunk {
    /// Geodesic acceleration, first half: with the candidate at X + hΔ in
    /// `x_new` and `cameras_h`, the directional second derivative of every
    /// residual along Δ by finite differences,
    ///
    /// ```text
    ///     r_vv ≈ (2/h) [ (r(x + hΔ) − r(x))/h − J Δ ]
    /// ```
    ///
    /// and the right-hand side of (H + λD) Δ₂ = −Jᵀ r_vv reduced to the
    /// cameras like g: gc2 = J_cᵀ r_vv, gp2 = J_pᵀ r_vv, rhs2 = Σ Wᵀ E⁻¹ gp2.
    #[inline(always)]
    fn acceleration_rhs_in<C: CameraModel, M: MulAdd, const STORED: bool>(
        &mut self,
        problem: &Problem<C>,
        cameras_h: &[C],
        dc: &[f64],
        h: f64,
    ) {
        let dim = C::DIM;
        const { assert!(C::DIM <= MAX_DIM) };
        for &k in &self.touched_cameras {
            let k = k as usize;
            self.gc2[k * dim..(k + 1) * dim].fill(0.0);
            self.rhs2[k * dim..(k + 1) * dim].fill(0.0);
        }
        let ranges = problem.point_ranges();
        for a in self.points.clone() {
            let la = a - self.points.start;
            let xh = self.x_new[la];
            let dp = [self.dp[la * 3], self.dp[la * 3 + 1], self.dp[la * 3 + 2]];
            let mut gp2 = [0.0; 3];
            for oi in ranges[a]..ranges[a + 1] {
                let o = &problem.observations[oi];
                let lo = oi - self.obs.start;
                let cam = o.camera as usize;
                let pred = cameras_h[cam].project(&xh);
                let (jc_copy, jp) = self.local_jacobians(lo, dim);
                let jc = &jc_copy[..2 * dim];
                let d = &dc[cam * dim..(cam + 1) * dim];
                // A block of several keypoints: its residual's change is the
                // projection's, times its weight (exact without a loss).
                // Under COLMAP's rule a residual behind its camera, at x
                // (weight 0) or at x + hΔ, has no second derivative.
                let group = problem.keypoints_of_block(oi).is_some();
                let skip = problem.zero_behind && (pred.is_none() || self.weight[lo] == 0.0);
                let moved = if group && !skip {
                    match (pred, problem.cameras[cam].project(&problem.points[a])) {
                        (Some(p), Some(q)) => [p[0] - q[0], p[1] - q[1]],
                        _ => [f64::NAN; 2],
                    }
                } else {
                    [0.0; 2]
                };
                let mut rvv = [0.0; 2];
                if !skip {
                    let pred = pred.unwrap_or([f64::NAN; 2]);
                    for r in 0..2 {
                        let mut jd =
                            jp[r * 3] * dp[0] + jp[r * 3 + 1] * dp[1] + jp[r * 3 + 2] * dp[2];
                        for k in 0..dim {
                            jd += jc[r * dim + k] * d[k];
                        }
                        // With a robust loss the residual's weight is frozen
                        // at x.
                        let change = if group {
                            self.weight[lo] * moved[r]
                        } else {
                            self.weight[lo] * (pred[r] - o.xy[r]) - self.residual[lo * 2 + r]
                        };
                        rvv[r] = (2.0 / h) * (change / h - jd);
                    }
                }
                let gc2 = &mut self.gc2[cam * dim..(cam + 1) * dim];
                for k in 0..dim {
                    gc2[k] += jc[k] * rvv[0] + jc[dim + k] * rvv[1];
                }
                for i in 0..3 {
                    gp2[i] += jp[i] * rvv[0] + jp[3 + i] * rvv[1];
                }
            }
            self.gp2[la * 3..la * 3 + 3].copy_from_slice(&gp2);
            let inv = &self.e_inv[la * 9..la * 9 + 9];
            let v = [
                inv[0] * gp2[0] + inv[1] * gp2[1] + inv[2] * gp2[2],
                inv[3] * gp2[0] + inv[4] * gp2[1] + inv[5] * gp2[2],
                inv[6] * gp2[0] + inv[7] * gp2[1] + inv[8] * gp2[2],
            ];
            for oi in ranges[a]..ranges[a + 1] {
                let cam = problem.observations[oi].camera as usize;
                let lo = oi - self.obs.start;
                if STORED {
                    let mut w_copy = [0.0; 3 * MAX_DIM];
                    self.w_stored_or_formed::<M, true>(lo, dim, &mut w_copy[..3 * dim]);
                    let w = &w_copy[..3 * dim];
                    let rhs2 = &mut self.rhs2[cam * dim..(cam + 1) * dim];
                    for k in 0..dim {
                        rhs2[k] += w[k] * v[0] + w[dim + k] * v[1] + w[2 * dim + k] * v[2];
                    }
                } else {
                    let (jc, jp) = self.local_jacobians(lo, dim);
                    let rhs2 = &mut self.rhs2[cam * dim..(cam + 1) * dim];
                    add_wt_times::<M>(&jc, &jp, dim, v, rhs2);
                }
            }
        }
    }

    /// Geodesic acceleration, second half: Δp₂ = −E⁻¹(gp2 + W Δc₂).
    #[inline(always)]
    fn acceleration_back_substitute_in<M: MulAdd, const STORED: bool>(
        &mut self,
        dim: usize,
        tracks: Tracks,
        dc2: &[f64],
    ) {
        for a in self.points.clone() {
            let la = a - self.points.start;
            let g = [self.gp2[la * 3], self.gp2[la * 3 + 1], self.gp2[la * 3 + 2]];
            let dp = self.point_step::<M, STORED>(dim, tracks, a, g, dc2);
            self.dp2[la * 3..la * 3 + 3].copy_from_slice(&dp);
        }
    }
}

/// The kernels' entry points. The kernels that read the camera only for
/// its block size are compiled once per size of
/// [`crate::camera::BLOCK_SIZES`] (and once for any other size; the
/// baseline kernels for fewer sizes on x86-64, `with_baseline_block_size`),
/// not per camera type: the generic entry points below only pass `C::DIM` and the
/// problem's [`Tracks`] on. Each runs its x86-64-v3 twin when the CPU has
/// AVX2 and FMA ([`crate::simd`]; the same bits, wider vectors), and each
/// (size, W stored or not) is a function of its own (with both cases
/// inlined into one, the dinosaur's elimination, W stored, ran 20 %
/// slower).
impl Chunk {
    /// Eliminates this chunk's points with damping λ: fills `e_inv`, and the
    /// chunk's partial sums `s_diag`, `s_pairs` (−Σ Wᵀ E⁻¹ W) and `rhs`
    /// (Σ Wᵀ E⁻¹ g_α).
    #[inline]
    pub fn eliminate<C: CameraModel>(
        &mut self,
        problem: &Problem<C>,
        pattern: &Pattern,
        lambda: f64,
        adaptive: bool,
        with_pairs: bool,
    ) -> Result<(), NotPositiveDefinite> {
        self.eliminate_tracks(
            C::DIM,
            problem.tracks(),
            pattern,
            lambda,
            adaptive,
            with_pairs,
        )
    }

    /// [`Chunk::eliminate`] for camera blocks of size `dim`.
    pub(crate) fn eliminate_tracks(
        &mut self,
        dim: usize,
        tracks: Tracks,
        pattern: &Pattern,
        lambda: f64,
        adaptive: bool,
        with_pairs: bool,
    ) -> Result<(), NotPositiveDefinite> {
        let stored = !self.w.is_empty();
        #[cfg(target_arch = "x86_64")]
        if crate::simd::v3() {
            return with_block_size!(dim, D => {
                // SAFETY: the CPU has AVX2 and FMA (simd::v3).
                unsafe {
                    if stored {
                        v3::eliminate::<D, true>(self, dim, tracks, pattern, lambda, adaptive, with_pairs)
                    } else {
                        v3::eliminate::<D, false>(self, dim, tracks, pattern, lambda, adaptive, with_pairs)
                    }
                }
            });
        }
        with_baseline_block_size!(dim, D => {
            if stored {
                plain::eliminate::<D, true>(self, dim, tracks, pattern, lambda, adaptive, with_pairs)
            } else {
                plain::eliminate::<D, false>(self, dim, tracks, pattern, lambda, adaptive, with_pairs)
            }
        })
    }

    /// Back substitution (Eq. 31) for this chunk's points given the camera
    /// step `dc`, into `dp`: (g_pᵀΔp, Δpᵀ D_p Δp, ‖Δp‖²).
    #[cfg(test)]
    pub fn back_substitute<C: CameraModel>(
        &mut self,
        problem: &Problem<C>,
        dc: &[f64],
    ) -> (f64, f64, f64) {
        self.back_substitute_tracks(C::DIM, problem.tracks(), dc)
    }

    /// [`Chunk::back_substitute`] for camera blocks of size `dim`.
    pub(crate) fn back_substitute_tracks(
        &mut self,
        dim: usize,
        tracks: Tracks,
        dc: &[f64],
    ) -> (f64, f64, f64) {
        #[cfg(target_arch = "x86_64")]
        if crate::simd::v3() {
            // SAFETY: as above.
            return with_block_size!(dim, D => unsafe { v3::back_substitute::<D>(self, dim, tracks, dc) });
        }
        with_baseline_block_size!(dim, D => plain::back_substitute::<D>(self, dim, tracks, dc))
    }

    /// This chunk's part of the matrix-free product Σ_α W_ακᵀ E_α⁻¹ W_α v.
    #[cfg(test)]
    pub fn schur_product<C: CameraModel>(&mut self, problem: &Problem<C>, v: &[f64]) {
        self.schur_product_tracks(C::DIM, problem.tracks(), v)
    }

    /// [`Chunk::schur_product`] for camera blocks of size `dim`.
    pub(crate) fn schur_product_tracks(&mut self, dim: usize, tracks: Tracks, v: &[f64]) {
        #[cfg(target_arch = "x86_64")]
        if crate::simd::v3() {
            // SAFETY: as above.
            return with_block_size!(dim, D => unsafe { v3::schur_product::<D>(self, dim, tracks, v) });
        }
        with_baseline_block_size!(dim, D => plain::schur_product::<D>(self, dim, tracks, v))
    }

    /// Geodesic acceleration's right-hand side (see `acceleration_rhs_in`):
    /// it projects, so it is compiled per camera type, as the evaluation.
    pub fn acceleration_rhs<C: CameraModel>(
        &mut self,
        problem: &Problem<C>,
        cameras_h: &[C],
        dc: &[f64],
        h: f64,
    ) {
        #[cfg(target_arch = "x86_64")]
        if crate::simd::v3() {
            // SAFETY: as above.
            return unsafe { v3::acceleration_rhs(self, problem, cameras_h, dc, h) };
        }
        if self.w.is_empty() {
            self.acceleration_rhs_in::<C, Separate, false>(problem, cameras_h, dc, h)
        } else {
            self.acceleration_rhs_in::<C, Separate, true>(problem, cameras_h, dc, h)
        }
    }

    /// Geodesic acceleration's point part Δp₂ = −E⁻¹(gp2 + W Δc₂).
    #[cfg(test)]
    pub fn acceleration_back_substitute<C: CameraModel>(
        &mut self,
        problem: &Problem<C>,
        dc2: &[f64],
    ) {
        self.acceleration_back_substitute_tracks(C::DIM, problem.tracks(), dc2)
    }

    /// [`Chunk::acceleration_back_substitute`] for camera blocks of size
    /// `dim`.
    pub(crate) fn acceleration_back_substitute_tracks(
        &mut self,
        dim: usize,
        tracks: Tracks,
        dc2: &[f64],
    ) {
        #[cfg(target_arch = "x86_64")]
        if crate::simd::v3() {
            // SAFETY: as above.
            return with_block_size!(dim, D => unsafe { v3::acceleration_back_substitute::<D>(self, dim, tracks, dc2) });
        }
        with_baseline_block_size!(dim, D => plain::acceleration_back_substitute::<D>(self, dim, tracks, dc2))
    }
}

/// The sized kernels: one function per camera block size `D` (0: the size
/// `dim` read at run time; [`block_size`]) and multiply-add mode, compiled
/// twice by [`sized_kernels`]: plainly, and with AVX2 and FMA enabled.
macro_rules! sized_kernels {
    ($M:ty $(, $feature:literal)?) => {
        $(#[target_feature(enable = $feature)])?
        #[inline(never)]
        pub(super) fn eliminate<const D: usize, const STORED: bool>(
            ch: &mut Chunk,
            dim: usize,
            tracks: Tracks,
            pattern: &Pattern,
            lambda: f64,
            adaptive: bool,
            with_pairs: bool,
        ) -> Result<(), NotPositiveDefinite> {
            let dim = block_size::<D>(dim);
            ch.eliminate_in::<$M, STORED>(dim, tracks, pattern, lambda, adaptive, with_pairs)
        }

        $(#[target_feature(enable = $feature)])?
        #[inline(never)]
        pub(super) fn back_substitute<const D: usize>(
            ch: &mut Chunk,
            dim: usize,
            tracks: Tracks,
            dc: &[f64],
        ) -> (f64, f64, f64) {
            let dim = block_size::<D>(dim);
            if ch.w.is_empty() {
                ch.back_substitute_in::<$M, false>(dim, tracks, dc)
            } else {
                ch.back_substitute_in::<$M, true>(dim, tracks, dc)
            }
        }

        $(#[target_feature(enable = $feature)])?
        #[inline(never)]
        pub(super) fn schur_product<const D: usize>(
            ch: &mut Chunk,
            dim: usize,
            tracks: Tracks,
            v: &[f64],
        ) {
            let dim = block_size::<D>(dim);
            if ch.w.is_empty() {
                ch.schur_product_in::<$M, false>(dim, tracks, v)
            } else {
                ch.schur_product_in::<$M, true>(dim, tracks, v)
            }
        }

        $(#[target_feature(enable = $feature)])?
        #[inline(never)]
        pub(super) fn acceleration_back_substitute<const D: usize>(
            ch: &mut Chunk,
            dim: usize,
            tracks: Tracks,
            dc2: &[f64],
        ) {
            let dim = block_size::<D>(dim);
            if ch.w.is_empty() {
                ch.acceleration_back_substitute_in::<$M, false>(dim, tracks, dc2)
            } else {
                ch.acceleration_back_substitute_in::<$M, true>(dim, tracks, dc2)
            }
        }
    };
}

/// The sized kernels for CPUs without AVX2 and FMA.
mod plain {
    use super::*;
    sized_kernels!(Separate);
}

/// The x86-64-v3 twins: the kernels above inlined into functions compiled
/// with AVX2 and FMA enabled.
#[cfg(target_arch = "x86_64")]
mod v3 {
    use super::*;
    sized_kernels!(Fused, "avx2,fma");

    #[target_feature(enable = "avx2,fma")]
    pub(super) fn acceleration_rhs<C: CameraModel>(
        ch: &mut Chunk,
        problem: &Problem<C>,
        cameras_h: &[C],
        dc: &[f64],
        h: f64,
    ) {
        if ch.w.is_empty() {
            ch.acceleration_rhs_in::<C, Fused, false>(problem, cameras_h, dc, h)
        } else {
            ch.acceleration_rhs_in::<C, Fused, true>(problem, cameras_h, dc, h)
        }
    }
}

/// Adds camera `cam`'s W columns of its shared blocks to their column sums
/// Σ_b (3×n_b, row-major), noting the blocks touched.
#[inline(always)]
fn add_shared_columns(
    plan: &SharedPlan,
    cam: usize,
    dim: usize,
    w: &[f64],
    sums: &mut [f64],
    touched: &mut Vec<u32>,
) {
    for k in 0..dim {
        let b = plan.block[cam * dim + k];
        if b == SharedPlan::NONE {
            continue;
        }
        let b = b as usize;
        let (n, at) = (plan.size[b], plan.sum_at[b]);
        let j = plan.local[cam * dim + k] as usize;
        if !touched.contains(&(b as u32)) {
            touched.push(b as u32);
        }
        for r in 0..3 {
            sums[at + r * n + j] += w[r * dim + k];
        }
    }
}

/// s_b −= Σ_bᵀ E⁻¹ Σ_b for the blocks one point touched (lower triangle), and
/// clears their sums.
fn sub_shared_blocks(
    plan: &SharedPlan,
    inv: &[f64; 9],
    s_shared: &mut [f64],
    sums: &mut [f64],
    touched: &mut Vec<u32>,
) {
    for &b in touched.iter() {
        let b = b as usize;
        let (n, at, m) = (plan.size[b], plan.sum_at[b], plan.matrix_at[b]);
        let sum = &mut sums[at..at + 3 * n];
        for k in 0..n {
            let y = [
                inv[0] * sum[k] + inv[1] * sum[n + k] + inv[2] * sum[2 * n + k],
                inv[3] * sum[k] + inv[4] * sum[n + k] + inv[5] * sum[2 * n + k],
                inv[6] * sum[k] + inv[7] * sum[n + k] + inv[8] * sum[2 * n + k],
            ];
            for l in 0..=k {
                s_shared[m + k * n + l] -=
                    y[0] * sum[l] + y[1] * sum[n + l] + y[2] * sum[2 * n + l];
            }
        }
        sum.fill(0.0);
    }
    touched.clear();
}

/// A copy of `block` in the first entries of a local array, for the
/// kernels that read a chunk's J or W while they store into its sums: no
/// store can alias a local whose address never left the function, so the
/// compiler keeps the block in registers and vectorises the products. Read
/// from the chunk's arrays, it was reloaded after every store and the
/// products ran scalar (perf on dubrovnik).
#[inline(always)]
fn local<const N: usize>(block: &[f64]) -> [f64; N] {
    let mut out = [0.0; N];
    out[..block.len()].copy_from_slice(block);
    out
}

impl Chunk {
    /// J_c and J_p of local observation `lo` in locals ([`local`]), for the
    /// kernels that store into the chunk's sums while they read them.
    #[inline(always)]
    fn local_jacobians(&self, lo: usize, dim: usize) -> ([f64; 2 * MAX_DIM], [f64; 6]) {
        let (jc, jp) = self.jacobians(lo, dim);
        (local(jc), local(jp))
    }
}

/// S −= Wᵀ Y for 3×D blocks W, Y (S is D×D, row-major).
#[inline(always)]
fn sub_wt_y<M: MulAdd>(dim: usize, s: &mut [f64], w: &[f64], y: &[f64]) {
    let (s, w, y) = (&mut s[..dim * dim], &w[..3 * dim], &y[..3 * dim]);
    let (y0, y1, y2) = (&y[..dim], &y[dim..2 * dim], &y[2 * dim..]);
    for k in 0..dim {
        let wk = [w[k], w[dim + k], w[2 * dim + k]];
        let row = &mut s[k * dim..(k + 1) * dim];
        for l in 0..dim {
            row[l] = M::sub3(row[l], wk, [y0[l], y1[l], y2[l]]);
        }
    }
}

/// The matrix-free product v ↦ S v = (G + λD) v − Σ_α Wᵀ E⁻¹ W v for the
/// iterative solver (the direct ones never call it), given the partial
/// products Σ_α Wᵀ E⁻¹ W v of `parts` (their `prod`, from
/// [`Chunk::schur_product`] or a shard's).
#[allow(clippy::too_many_arguments)]
pub(crate) fn apply_schur(
    dim: usize,
    parts: &[Chunk],
    g: &[f64],
    gd: &[f64],
    fixed: &[u32],
    lambda: f64,
    v: &[f64],
    out: &mut [f64],
) {
    let dd = dim * dim;
    for (c, &mask) in fixed.iter().enumerate() {
        for k in 0..dim {
            let i = c * dim + k;
            if mask & (1 << k) != 0 {
                out[i] = v[i];
                continue;
            }
            // Only G's lower triangle is read (its upper one is summed
            // too, but not needed).
            let mut s = lambda * gd[i] * v[i];
            for l in 0..dim {
                let gkl = if l <= k {
                    g[c * dd + k * dim + l]
                } else {
                    g[c * dd + l * dim + k]
                };
                if mask & (1 << l) == 0 {
                    s += gkl * v[c * dim + l];
                }
            }
            for ch in parts {
                s -= ch.prod[i];
            }
            out[i] = s;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn spd_inverse3_inverts_and_rejects_indefinite() {
        let m = [4.0, 1.0, 0.5, 1.0, 3.0, 0.2, 0.5, 0.2, 2.0];
        let inv = spd_inverse3(&m).unwrap();
        for i in 0..3 {
            for j in 0..3 {
                let v: f64 = (0..3).map(|k| m[i * 3 + k] * inv[k * 3 + j]).sum();
                assert!((v - if i == j { 1.0 } else { 0.0 }).abs() < 1e-14);
            }
        }
        assert!(spd_inverse3(&[1.0, 2.0, 0.0, 2.0, 1.0, 0.0, 0.0, 0.0, 1.0]).is_none());
        assert!(spd_inverse3(&[f64::NAN, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0]).is_none());
    }
}

#[cfg(test)]
pub(crate) mod schur_equals_dense {
    use crate::blocks::{Chunk, Pattern};
    use crate::camera::{CameraModel, KanataniCamera};
    use crate::linear::dense::DenseSystem;
    use crate::problem::{Observation, Problem};
    use crate::so3;

    /// A small problem: 4 cameras, 12 points, most points seen by 2–4 views.
    pub(crate) fn problem() -> Problem<KanataniCamera> {
        let cams: Vec<KanataniCamera> = (0..4)
            .map(|k| KanataniCamera {
                f: 500.0 + 20.0 * k as f64,
                u0: 320.0 + k as f64,
                v0: 240.0 - k as f64,
                t: [k as f64 - 1.5, 0.2 * k as f64, -5.0],
                r: so3::exp(&[0.02 * k as f64, -0.05 * k as f64, 0.01]),
            })
            .collect();
        let mut points = Vec::new();
        let mut obs = Vec::new();
        for a in 0..12u32 {
            let x = [
                (a as f64 * 0.37).sin(),
                (a as f64 * 0.71).cos(),
                0.3 * (a as f64 * 1.3).sin(),
            ];
            points.push(x);
            for k in 0..4u32 {
                if (a + k) % 5 == 4 {
                    continue; // not every camera sees every point
                }
                let p = cams[k as usize].project(&x).unwrap();
                // A residual, so the gradient is not zero.
                let n = [((a * 7 + k) as f64).sin(), ((a * 3 + k) as f64).cos()];
                obs.push(Observation {
                    camera: k,
                    point: a,
                    xy: [p[0] + n[0], p[1] + n[1]],
                });
            }
        }
        Problem::new(cams, points, obs).unwrap()
    }

    #[test]
    fn schur_path_equals_a_dense_solve_of_the_full_normal_equations() {
        schur_path_matches_the_full_system(false);
    }

    /// With the residual curvature (the exact Hessian) added to G, W and E
    /// (W is then stored, since the curvature changes it), the Schur path
    /// must still give the full system's step.
    #[test]
    fn with_second_order_terms_the_schur_path_equals_the_full_exact_system() {
        schur_path_matches_the_full_system(true);
    }

    /// Chunks store W up to `STORED_W_BYTES` and form it beyond; the
    /// iterative solver's always store it.
    #[test]
    fn w_is_stored_on_small_problems_and_formed_on_large_ones() {
        let d = KanataniCamera::DIM;
        let per_obs = 3 * d * std::mem::size_of::<f64>();
        let at_limit = crate::blocks::STORED_W_BYTES / per_obs;
        assert!(crate::blocks::stores_w(d, at_limit, true));
        assert!(!crate::blocks::stores_w(d, at_limit + 1, true));
        assert!(crate::blocks::stores_w(d, 10 * at_limit, false));
        let problem = problem();
        let pattern = Pattern::new(&problem);
        let ch = Chunk::split(&problem, &pattern, 1, true, None).remove(0);
        assert!(ch.store_w, "a small problem's W is stored");
    }

    /// Formed W (`store_w` cleared, as `Chunk::split` clears it on large
    /// problems) has the stored W's bits for every observation; with
    /// second-order terms W is stored whatever `store_w` says.
    #[test]
    fn formed_w_has_the_stored_bits_and_curvature_is_stored() {
        let problem = problem();
        let d = KanataniCamera::DIM;
        let pattern = Pattern::new(&problem);
        let mut ch = Chunk::split(&problem, &pattern, 1, true, None).remove(0);
        let fixed = vec![0u32; problem.num_cameras()];
        let trivial = crate::loss::Loss::Trivial;
        ch.evaluate(&problem, &fixed, &trivial, false).unwrap();
        assert_eq!(ch.w.len(), 3 * d * problem.num_blocks());
        let stored = ch.w.clone();
        ch.store_w = false;
        ch.evaluate(&problem, &fixed, &trivial, true).unwrap();
        assert_eq!(ch.w.len(), 3 * d * problem.num_blocks());
        let curved = ch.w.clone();
        ch.evaluate(&problem, &fixed, &trivial, false).unwrap();
        assert!(ch.w.is_empty());
        for lo in 0..problem.num_blocks() {
            let formed = ch.w_block_here(lo, d);
            for i in 0..3 * d {
                assert_eq!(
                    formed[i].to_bits(),
                    stored[lo * 3 * d + i].to_bits(),
                    "observation {lo}, entry {i}"
                );
            }
        }
        assert_ne!(curved, stored, "the curvature terms changed W");
    }

    /// The elimination gives the same bits whether W is stored (round 2's
    /// loop) or formed (the fused pair loop). The back substitution, the
    /// matrix-free product and both halves of the acceleration, which
    /// without stored W multiply in product form (J_pᵀ(J_c x),
    /// `blocks::w_times`), agree with the stored W's to rounding.
    #[test]
    fn stored_and_formed_w_eliminate_to_the_same_bits() {
        let problem = problem();
        let pattern = Pattern::new(&problem);
        let fixed = vec![0u32; problem.num_cameras()];
        let trivial = crate::loss::Loss::Trivial;
        let dc: Vec<f64> = (0..problem.num_cameras() * KanataniCamera::DIM)
            .map(|i| 1e-3 * ((i * 7919 % 13) as f64 - 6.0))
            .collect();
        let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
        let run = |store_w: bool, with_pairs: bool| {
            let mut ch = Chunk::split(&problem, &pattern, 1, with_pairs, None).remove(0);
            ch.store_w = store_w;
            ch.evaluate(&problem, &fixed, &trivial, false).unwrap();
            assert_eq!(ch.w.is_empty(), !store_w);
            ch.eliminate(&problem, &pattern, 1e-3, false, with_pairs)
                .unwrap();
            let elimination = [bits(&ch.s_diag), bits(&ch.s_pairs), bits(&ch.rhs)];
            let (gdp, dpd, norm2) = ch.back_substitute(&problem, &dc);
            ch.schur_product(&problem, &dc);
            ch.move_points(&problem.points, 0.1);
            ch.acceleration_rhs(&problem, &problem.cameras, &dc, 0.1);
            ch.acceleration_back_substitute(&problem, &dc);
            let products = [
                ("dp", ch.dp.clone()),
                ("prod", ch.prod.clone()),
                ("rhs2", ch.rhs2.clone()),
                ("dp2", ch.dp2.clone()),
                ("gp'dp", vec![gdp]),
                ("dp'Ddp", vec![dpd]),
                ("|dp|²", vec![norm2]),
            ];
            (elimination, products)
        };
        for with_pairs in [true, false] {
            let (stored, formed) = (run(true, with_pairs), run(false, with_pairs));
            if with_pairs {
                assert!(
                    stored.0[1].iter().any(|&v| v != 0),
                    "pair blocks were formed"
                );
            }
            assert_eq!(stored.0, formed.0, "with_pairs {with_pairs}");
            for ((what, s), (_, f)) in stored.1.iter().zip(&formed.1) {
                // Each value against the largest of its kind.
                let scale = s.iter().map(|v| v.abs()).fold(0.0, f64::max);
                assert!(scale > 0.0, "{what} is zero");
                for (a, b) in s.iter().zip(f) {
                    assert!(
                        (a - b).abs() <= 1e-13 * scale,
                        "{what}: stored {a:e}, product form {b:e} (with_pairs {with_pairs})"
                    );
                }
            }
        }
    }

    fn schur_path_matches_the_full_system(second_order: bool) {
        let problem = problem();
        let d = KanataniCamera::DIM;
        let (nc, np) = (problem.num_cameras(), problem.num_points());
        let mut fixed = vec![0u32; nc];
        fixed[0] = 0b111_111_000; // camera 1's t and ω, as the gauge does
        fixed[1] = 1 << 4;
        // The residual curvature makes S indefinite at λ = 1e-3 here.
        let lambda = if second_order { 1.0 } else { 1e-3 };
        let pattern = Pattern::new(&problem);
        let mut chunks = Chunk::split(&problem, &pattern, 3, true, None);
        let (mut g, mut gd, mut gc) = (vec![0.0; d * d * nc], vec![0.0; d * nc], vec![0.0; d * nc]);
        for ch in &mut chunks {
            ch.evaluate(&problem, &fixed, &crate::loss::Loss::Trivial, second_order)
                .unwrap();
        }
        for ch in &chunks {
            for i in 0..g.len() {
                g[i] += ch.g[i];
            }
            for i in 0..gd.len() {
                gd[i] += ch.g_diag_gn[i];
                gc[i] += ch.gc[i];
            }
        }
        for ch in &mut chunks {
            ch.eliminate(&problem, &pattern, lambda, false, true)
                .unwrap();
        }
        let mut dense = DenseSystem::new(nc, d, 1);
        let blocks = crate::linear::CameraBlocks {
            dim: d,
            g: &g,
            g_diag_gn: &gd,
            gc: &gc,
            lambda,
            fixed: &fixed,
            chunks: &chunks,
        };
        dense.assemble(&blocks, &pattern);
        dense.solve().unwrap();
        let dc = dense.solution().to_vec();
        let mut dp = vec![0.0; 3 * np];
        for ch in &mut chunks {
            ch.back_substitute(&problem, &dc);
            dp[ch.points.start * 3..ch.points.end * 3].copy_from_slice(&ch.dp);
        }

        // The full (9M + 3N)² system from the same Jacobians.
        let n = d * nc + 3 * np;
        let mut h = faer::Mat::<f64>::zeros(n, n);
        let mut b = faer::Mat::<f64>::zeros(n, 1);
        // The damping scales the Gauss–Newton diagonal, also with the
        // curvature added.
        let mut diag_gn = vec![0.0; n];
        for ch in &chunks {
            for oi in ch.obs.clone() {
                let o = &problem.observations[oi];
                let lo = oi - ch.obs.start;
                let index = |k: usize| {
                    if k < d {
                        o.camera as usize * d + k
                    } else {
                        d * nc + 3 * o.point as usize + k - d
                    }
                };
                if second_order {
                    let m = d + 3;
                    let mut hr = vec![0.0; m * m];
                    let rho = [ch.residual[lo * 2], ch.residual[lo * 2 + 1]];
                    let cam = &problem.cameras[o.camera as usize];
                    assert!(cam.add_residual_hessian(
                        &problem.points[o.point as usize],
                        rho,
                        &mut hr
                    ));
                    for k in 0..m {
                        for l in 0..m {
                            h[(index(k), index(l))] += hr[k * m + l];
                        }
                    }
                }
                let mut row = vec![(0usize, 0.0f64); d + 3];
                for r in 0..2 {
                    for k in 0..d {
                        row[k] = (o.camera as usize * d + k, ch.jc[lo * 2 * d + r * d + k]);
                    }
                    for i in 0..3 {
                        row[d + i] = (d * nc + 3 * o.point as usize + i, ch.jp[lo * 6 + r * 3 + i]);
                    }
                    let res = ch.residual[lo * 2 + r];
                    for &(i, vi) in &row {
                        b[(i, 0)] -= vi * res;
                        diag_gn[i] += vi * vi;
                        for &(j, vj) in &row {
                            h[(i, j)] += vi * vj;
                        }
                    }
                }
            }
        }
        for (i, gn) in diag_gn.iter().enumerate() {
            h[(i, i)] += lambda * gn;
        }
        for c in 0..nc {
            for k in 0..d {
                if fixed[c] & (1 << k) != 0 {
                    let i = c * d + k;
                    for j in 0..n {
                        h[(i, j)] = 0.0;
                        h[(j, i)] = 0.0;
                    }
                    h[(i, i)] = 1.0;
                    b[(i, 0)] = 0.0;
                }
            }
        }
        use faer::linalg::solvers::Solve;
        let x = h.llt(faer::Side::Lower).unwrap().solve(&b);
        let scale = (0..n).map(|i| x[(i, 0)].abs()).fold(0.0, f64::max);
        for i in 0..d * nc {
            assert!(
                (x[(i, 0)] - dc[i]).abs() < 1e-9 * scale,
                "camera unknown {i}: {} vs {}",
                x[(i, 0)],
                dc[i]
            );
        }
        for i in 0..3 * np {
            assert!(
                (x[(d * nc + i, 0)] - dp[i]).abs() < 1e-9 * scale,
                "point unknown {i}"
            );
        }
    }
}
