//! The point side of an LM trial: everything that runs over the
//! observations and points (evaluation, elimination, back substitution,
//! candidates), behind one trait so that the camera side (`trial.rs`) runs
//! the same whether the points are here, in chunks on this machine's
//! threads ([`Chunks`]), or in shards on other machines
//! ([`crate::distributed`]).

use crate::blocks::MIN_DAMPING_SCALE;
use crate::blocks::{for_each_chunk, Chunk, Pattern};
use crate::camera::CameraModel;
use crate::error::{Error, Result};
use crate::loss::Loss;
use crate::problem::Problem;
use std::ops::DerefMut;
use std::sync::Arc;

/// The camera blocks' sums over all points at the last evaluation: G_κ
/// (D×D per camera; only the lower triangles are read), the diagonal of
/// its Gauss–Newton part (the damping scale) and the camera gradient.
pub(crate) struct CameraSums {
    pub g: Vec<f64>,
    pub g_diag_gn: Vec<f64>,
    pub gc: Vec<f64>,
}

impl CameraSums {
    pub fn new(num_cameras: usize, dim: usize) -> Self {
        CameraSums {
            g: vec![0.0; dim * dim * num_cameras],
            g_diag_gn: vec![0.0; dim * num_cameras],
            gc: vec![0.0; dim * num_cameras],
        }
    }

    pub fn clear(&mut self) {
        self.g.fill(0.0);
        self.g_diag_gn.fill(0.0);
        self.gc.fill(0.0);
    }

    /// After the last [`CameraSums::add`]: a damping scale of exactly 0 (a
    /// parameter whose every residual has no derivative, e.g. under
    /// COLMAP's rule for points behind the camera) becomes
    /// [`MIN_DAMPING_SCALE`], so that the damped system stays definite,
    /// as Ceres clamps its LM diagonal below by `min_lm_diagonal`.
    pub fn floor_damping(&mut self) {
        for d in &mut self.g_diag_gn {
            if *d == 0.0 {
                *d = MIN_DAMPING_SCALE;
            }
        }
    }

    /// Adds a part's sums over the cameras it touches.
    pub fn add(&mut self, dim: usize, touched: &[u32], g: &[f64], g_diag_gn: &[f64], gc: &[f64]) {
        for &k in touched {
            let k = k as usize;
            for i in k * dim * dim..(k + 1) * dim * dim {
                self.g[i] += g[i];
            }
            for i in k * dim..(k + 1) * dim {
                self.g_diag_gn[i] += g_diag_gn[i];
                self.gc[i] += gc[i];
            }
        }
    }
}

/// What the camera side of a trial asks of the points. The partial sums
/// over the points (`s_diag`, `s_pairs`, `rhs`, `prod`, `gc2`, `rhs2`) are
/// read from [`PointSide::partials`] after the call that fills them; every
/// sum is taken in a fixed order, so that a solve is deterministic. The
/// camera model is the point side's own: the camera side (`trial.rs`) and
/// the LM loop are compiled once, whatever the cameras.
pub(crate) trait PointSide: Send {
    /// The camera block size (the model's `DIM`).
    fn dim(&self) -> usize;
    fn num_cameras(&self) -> usize;
    /// The camera pairs some point sees together (the reduced system's
    /// sparsity).
    fn pattern(&self) -> &Pattern;
    /// Evaluates residuals and blocks at the current state; adds the camera
    /// blocks into `sums` (cleared first) and returns the cost ½Σρ².
    fn evaluate(&mut self, second_order: bool, sums: &mut CameraSums) -> Result<f64>;
    /// Eliminates the points at damping λ; false when some point's damped
    /// block is not positive definite.
    fn eliminate(&mut self, lambda: f64, with_pairs: bool) -> bool;
    /// The parts whose partial sums the camera system is assembled from.
    fn partials(&self) -> &[Chunk];
    /// Σ_α Wᵀ E⁻¹ W v into the partials' `prod`.
    fn product(&mut self, v: &[f64]);
    /// The point steps for the camera step `dc`; adds g_pᵀΔp, λΔpᵀD_pΔp
    /// and ‖Δp‖² into `dots`.
    fn back_substitute(&mut self, dc: &[f64], dots: &mut (f64, f64, f64));
    /// The candidate cameras at α·Δc (on the manifold), from the current
    /// ones and the camera step `dc`.
    fn retract(&mut self, dc: &[f64], alpha: f64);
    /// The candidate points X + α·ΔX with the candidate cameras of the last
    /// [`PointSide::retract`]; its cost (+∞ when a point is behind a
    /// camera).
    fn candidate(&mut self, alpha: f64) -> f64;
    /// As [`PointSide::candidate`], where its cost is not needed (geodesic
    /// acceleration's finite difference).
    fn move_candidate(&mut self, alpha: f64) {
        self.candidate(alpha);
    }
    /// Geodesic acceleration's right-hand side into the partials' `gc2`
    /// and `rhs2` (after `retract(dc, h)` and `move_candidate(h)`).
    fn acceleration_rhs(&mut self, dc: &[f64], h: f64);
    /// The point parts Δp₂ for the camera part `dc2`; adds ‖Δp‖²_D and
    /// ‖Δp₂‖²_D into `norms`.
    fn acceleration_back_substitute(&mut self, dc2: &[f64], norms: &mut (f64, f64));
    /// The point steps become Δp + ½Δp₂.
    fn keep_acceleration(&mut self);
    /// The candidate (the cameras of the last retract, the points of the
    /// last `candidate`) becomes the current state.
    fn accept(&mut self);
    /// Why the initial cost is not finite.
    fn non_finite(&mut self) -> Error;
}

/// The points of one problem in chunks, one per thread of `pool`. `B` is
/// how the problem is held: borrowed for one solve, owned by a shard.
pub(crate) struct Chunks<C: CameraModel, B: DerefMut<Target = Problem<C>>> {
    pub pool: Arc<rayon::ThreadPool>,
    pub pattern: Pattern,
    pub chunks: Vec<Chunk>,
    pub fixed: Vec<u32>,
    pub loss: Loss,
    /// Points whose damped block is indefinite get their own damping.
    pub adaptive_point_damping: bool,
    pub problem: B,
    /// The candidate cameras ([`PointSide::retract`]).
    cameras_new: Vec<C>,
    /// Scratch: one camera's scaled step.
    scaled: Vec<f64>,
}

impl<C: CameraModel, B: DerefMut<Target = Problem<C>>> Chunks<C, B> {
    pub fn new(
        pool: Arc<rayon::ThreadPool>,
        pattern: Pattern,
        chunks: Vec<Chunk>,
        fixed: Vec<u32>,
        loss: Loss,
        adaptive_point_damping: bool,
        problem: B,
    ) -> Self {
        Chunks {
            pool,
            pattern,
            chunks,
            fixed,
            loss,
            adaptive_point_damping,
            cameras_new: problem.cameras.clone(),
            scaled: vec![0.0; C::DIM],
            problem,
        }
    }
}

impl<C: CameraModel, B: DerefMut<Target = Problem<C>> + Send> PointSide for Chunks<C, B> {
    fn dim(&self) -> usize {
        C::DIM
    }

    fn num_cameras(&self) -> usize {
        self.problem.num_cameras()
    }

    fn pattern(&self) -> &Pattern {
        &self.pattern
    }

    fn evaluate(&mut self, second_order: bool, sums: &mut CameraSums) -> Result<f64> {
        let problem = &*self.problem;
        let (fixed, loss) = (&self.fixed, &self.loss);
        for_each_chunk(&self.pool, &mut self.chunks, |c| {
            c.behind = c.evaluate(problem, fixed, loss, second_order).err()
        });
        if let Some(b) = self.chunks.iter().find_map(|c| c.behind) {
            return Err(Error::BehindCamera {
                point: b.point,
                camera: b.camera,
            });
        }
        // Reduce the chunks' camera blocks in chunk order.
        sums.clear();
        let mut cost = 0.0;
        for ch in &self.chunks {
            cost += ch.cost;
            sums.add(C::DIM, &ch.touched_cameras, &ch.g, &ch.g_diag_gn, &ch.gc);
        }
        sums.floor_damping();
        Ok(cost)
    }

    fn eliminate(&mut self, lambda: f64, with_pairs: bool) -> bool {
        let adaptive = self.adaptive_point_damping;
        let (tracks, pattern) = (self.problem.tracks(), &self.pattern);
        for_each_chunk(&self.pool, &mut self.chunks, |c| {
            c.indefinite = c
                .eliminate_tracks(C::DIM, tracks, pattern, lambda, adaptive, with_pairs)
                .is_err()
        });
        !self.chunks.iter().any(|c| c.indefinite)
    }

    fn partials(&self) -> &[Chunk] {
        &self.chunks
    }

    fn product(&mut self, v: &[f64]) {
        let tracks = self.problem.tracks();
        for_each_chunk(&self.pool, &mut self.chunks, |c| {
            c.schur_product_tracks(C::DIM, tracks, v)
        });
    }

    fn back_substitute(&mut self, dc: &[f64], dots: &mut (f64, f64, f64)) {
        let tracks = self.problem.tracks();
        for_each_chunk(&self.pool, &mut self.chunks, |c| {
            c.step_dot = c.back_substitute_tracks(C::DIM, tracks, dc)
        });
        for c in &self.chunks {
            dots.0 += c.step_dot.0;
            dots.1 += c.step_dot.1;
            dots.2 += c.step_dot.2;
        }
    }

    fn retract(&mut self, dc: &[f64], alpha: f64) {
        let dim = C::DIM;
        for (k, cam) in self.problem.cameras.iter().enumerate() {
            for i in 0..dim {
                self.scaled[i] = alpha * dc[k * dim + i];
            }
            self.cameras_new[k] = cam.retract(&self.scaled);
        }
    }

    fn candidate(&mut self, alpha: f64) -> f64 {
        let (problem, loss, cameras_new) = (&*self.problem, &self.loss, &self.cameras_new);
        for_each_chunk(&self.pool, &mut self.chunks, |c| {
            c.move_points(&problem.points, alpha);
            c.candidate_cost = c.candidate_cost(problem, cameras_new, loss);
        });
        self.chunks.iter().map(|c| c.candidate_cost).sum()
    }

    fn move_candidate(&mut self, alpha: f64) {
        let problem = &*self.problem;
        for_each_chunk(&self.pool, &mut self.chunks, |c| {
            c.move_points(&problem.points, alpha)
        });
    }

    fn acceleration_rhs(&mut self, dc: &[f64], h: f64) {
        let (problem, cameras_new) = (&*self.problem, &self.cameras_new);
        for_each_chunk(&self.pool, &mut self.chunks, |c| {
            c.acceleration_rhs(problem, cameras_new, dc, h)
        });
    }

    fn acceleration_back_substitute(&mut self, dc2: &[f64], norms: &mut (f64, f64)) {
        let tracks = self.problem.tracks();
        for_each_chunk(&self.pool, &mut self.chunks, |c| {
            c.acceleration_back_substitute_tracks(C::DIM, tracks, dc2)
        });
        for ch in &self.chunks {
            for i in 0..ch.dp.len() {
                let d = ch.e_diag_gn[i];
                norms.0 += d * ch.dp[i] * ch.dp[i];
                norms.1 += d * ch.dp2[i] * ch.dp2[i];
            }
        }
    }

    fn keep_acceleration(&mut self) {
        for ch in &mut self.chunks {
            for i in 0..ch.dp.len() {
                ch.dp[i] += 0.5 * ch.dp2[i];
            }
        }
    }

    fn accept(&mut self) {
        let problem = &mut *self.problem;
        problem.cameras.copy_from_slice(&self.cameras_new);
        for ch in &self.chunks {
            problem.points[ch.points.clone()].copy_from_slice(&ch.x_new);
        }
    }

    fn non_finite(&mut self) -> Error {
        non_finite(&self.problem)
    }
}

/// Why the initial cost is not finite: the first observation whose
/// predicted pixel or residual is not (a non-finite or huge camera
/// parameter, point or observation).
pub(crate) fn non_finite<C: CameraModel>(problem: &Problem<C>) -> Error {
    match first_non_finite(problem) {
        Some((camera, point)) => Error::NonFiniteResidual { camera, point },
        None => Error::NonFiniteCost,
    }
}

/// The (camera, point) of the first observation whose predicted pixel or
/// residual is not finite.
pub(crate) fn first_non_finite<C: CameraModel>(problem: &Problem<C>) -> Option<(usize, usize)> {
    problem
        .observations()
        .iter()
        .find(|o| {
            match problem.cameras[o.camera as usize].project(&problem.points[o.point as usize]) {
                Some(p) => {
                    let (dx, dy) = (p[0] - o.xy[0], p[1] - o.xy[1]);
                    !(dx * dx + dy * dy).is_finite()
                }
                None => false,
            }
        })
        .map(|o| (o.camera as usize, o.point as usize))
}
