//! The state of one LM trial: the normal-equation blocks at the current
//! linearisation, the reduced camera system, the step, its geodesic
//! correction and the candidate (method.md §4 steps 2–4; Eqs. 24, 30, 31).

use crate::blocks::{for_each_chunk, Chunk, NotPositiveDefinite, Pattern};
use crate::camera::CameraModel;
use crate::error::{Error, Result};
use crate::linear::{CameraBlocks, ReducedSystem};
use crate::loss::Loss;
use crate::options::Options;
use crate::problem::Problem;
use crate::schur::schur_operator;
use crate::summary::Seconds;
use std::time::Instant;

/// Geodesic acceleration is kept while 2‖Δ₂‖_D / ‖Δ‖_D ≤ α (Transtrum &
/// Sethna recommend α ≈ 0.75); a larger correction means the curvature is
/// not trusted that far: Transtrum & Sethna reject the step, lieba falls
/// back to the unaccelerated Δ and lets the cost decide.
const ACCELERATION_LIMIT: f64 = 0.75;

pub(super) struct Solver<'a, C: CameraModel> {
    pool: std::sync::Arc<rayon::ThreadPool>,
    pattern: Pattern,
    chunks: Vec<Chunk>,
    fixed: Vec<u32>,
    g: Vec<f64>,
    g_diag_gn: Vec<f64>,
    gc: Vec<f64>,
    /// The reduced camera system and its solver.
    pub(super) rcs: ReducedSystem,
    /// The damping of the last trial (for the matrix-free product).
    lambda: f64,
    cameras_new: Vec<C>,
    /// The camera step of the last trial (DIM per camera).
    dc: Vec<f64>,
    /// The geodesic-acceleration correction of the cameras.
    dc2: Vec<f64>,
    /// Scratch: one camera's scaled step.
    scaled: Vec<f64>,
    loss: Loss,
    /// Points whose damped block is indefinite get their own damping.
    adaptive_point_damping: bool,
    problem: &'a mut Problem<C>,
}

/// Outcome of one trial step.
enum Trial {
    /// Candidate cost (½Σρ², +∞ if invalid), predicted decrease and ‖Δ‖.
    Step {
        cost: f64,
        predicted: f64,
        step_norm: f64,
    },
    /// The damped system was not positive definite.
    Indefinite,
}

impl<'a, C: CameraModel> Solver<'a, C> {
    pub(super) fn new(
        problem: &'a mut Problem<C>,
        options: &Options,
        threads: usize,
        pool: std::sync::Arc<rayon::ThreadPool>,
        fixed: &[u32],
    ) -> Result<Self> {
        // More chunks than points would only add empty partial sums.
        let threads = threads.min(problem.num_points()).max(1);
        let pattern = Pattern::new(problem);
        let (nc, dim) = (problem.num_cameras(), C::DIM);
        let rcs = match &problem.layout {
            Some(layout) => ReducedSystem::folded(
                options.linear_solver,
                layout.unknowns(),
                layout.block_starts(),
                dim,
                &pattern,
                threads,
            )?,
            None => ReducedSystem::new(options.linear_solver, nc, dim, &pattern, threads)?,
        };
        let chunks = Chunk::split(
            problem,
            &pattern,
            threads,
            rcs.needs_pairs(),
            rcs.shared_plan(),
        );
        Ok(Solver {
            pool,
            chunks,
            fixed: fixed.to_vec(),
            g: vec![0.0; dim * dim * nc],
            g_diag_gn: vec![0.0; dim * nc],
            gc: vec![0.0; dim * nc],
            rcs,
            lambda: options.initial_damping,
            cameras_new: problem.cameras.clone(),
            dc: vec![0.0; dim * nc],
            scaled: vec![0.0; dim],
            dc2: vec![0.0; dim * nc],
            adaptive_point_damping: options.exact_hessian,
            loss: options.loss,
            pattern,
            problem,
        })
    }

    /// One trial at damping λ: the step, with the geodesic correction when
    /// `accelerate` (kept while 2‖Δ₂‖/‖Δ‖ ≤ α, otherwise the plain step Δ is
    /// tried: that costs one evaluation where a rejection would cost another
    /// elimination and factorisation; a NaN ratio is not kept either), and
    /// its candidate. Returns the candidate's cost (+∞ when it is invalid),
    /// the decrease the unaccelerated model predicted, and (‖Δ‖, linear
    /// iterations) when a step was solved.
    pub(super) fn step(
        &mut self,
        lambda: f64,
        accelerate: bool,
        seconds: &mut Seconds,
    ) -> (f64, f64, Option<(f64, usize)>) {
        match self.trial(lambda, !accelerate, seconds) {
            Trial::Indefinite => (f64::INFINITY, 0.0, None),
            Trial::Step {
                cost,
                predicted,
                step_norm,
            } => {
                let step = Some((step_norm, self.rcs.last_iterations()));
                if !accelerate {
                    return (cost, predicted, step);
                }
                let t = Instant::now();
                if 2.0 * self.accelerate() <= ACCELERATION_LIMIT {
                    self.keep_acceleration();
                }
                let cost = self.candidate(1.0);
                seconds.update += t.elapsed().as_secs_f64();
                (cost, predicted, step)
            }
        }
    }

    pub(super) fn evaluate(&mut self, second_order: bool) -> Result<f64> {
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
        self.g.fill(0.0);
        self.g_diag_gn.fill(0.0);
        self.gc.fill(0.0);
        let dim = C::DIM;
        let mut cost = 0.0;
        for ch in &self.chunks {
            cost += ch.cost;
            for &k in &ch.touched_cameras {
                let k = k as usize;
                for i in k * dim * dim..(k + 1) * dim * dim {
                    self.g[i] += ch.g[i];
                }
                for i in k * dim..(k + 1) * dim {
                    self.g_diag_gn[i] += ch.g_diag_gn[i];
                    self.gc[i] += ch.gc[i];
                }
            }
        }
        Ok(cost)
    }

    /// Solves the damped system for the step (cameras in `dc`, points in
    /// the chunks' `dp`), forms the candidate and returns its cost.
    fn trial(&mut self, lambda: f64, with_candidate: bool, seconds: &mut Seconds) -> Trial {
        let t0 = Instant::now();
        let adaptive = self.adaptive_point_damping;
        let with_pairs = self.rcs.needs_pairs();
        let problem = &*self.problem;
        let pattern = &self.pattern;
        for_each_chunk(&self.pool, &mut self.chunks, |c| {
            c.indefinite = c
                .eliminate(problem, pattern, lambda, adaptive, with_pairs)
                .is_err()
        });
        if self.chunks.iter().any(|c| c.indefinite) {
            seconds.schur += t0.elapsed().as_secs_f64();
            return Trial::Indefinite;
        }
        let blocks = CameraBlocks {
            dim: C::DIM,
            g: &self.g,
            g_diag_gn: &self.g_diag_gn,
            gc: &self.gc,
            lambda,
            fixed: &self.fixed,
            chunks: &self.chunks,
        };
        let assembled = self.rcs.assemble(&blocks, &self.pattern);
        let t1 = Instant::now();
        seconds.schur += (t1 - t0).as_secs_f64();
        if assembled.is_err() {
            return Trial::Indefinite;
        }
        self.lambda = lambda;
        let solved = self.solve_rcs(false);
        let problem = &*self.problem;
        match solved {
            Ok(()) => self.dc.copy_from_slice(self.rcs.solution()),
            Err(_) => {
                seconds.solve += t1.elapsed().as_secs_f64();
                return Trial::Indefinite;
            }
        }
        let t2 = Instant::now();
        seconds.solve += (t2 - t1).as_secs_f64();
        // The predicted decrease ½(−gᵀΔ + λΔᵀDΔ), cameras then points.
        let dim = C::DIM;
        let (mut gd, mut dd) = (0.0, 0.0);
        for k in 0..problem.num_cameras() {
            for i in k * dim..(k + 1) * dim {
                gd += self.gc[i] * self.dc[i];
                dd += lambda * self.g_diag_gn[i] * self.dc[i] * self.dc[i];
            }
        }
        let dc = &self.dc;
        for_each_chunk(&self.pool, &mut self.chunks, |c| {
            c.step_dot = c.back_substitute(problem, dc)
        });
        let mut step2: f64 = self.dc.iter().map(|v| v * v).sum();
        for c in &self.chunks {
            gd += c.step_dot.0;
            dd += c.step_dot.1;
            step2 += c.step_dot.2;
        }
        // With geodesic acceleration the candidate is formed after the
        // correction, not here.
        let cost = if with_candidate {
            self.candidate(1.0)
        } else {
            f64::NAN
        };
        seconds.update += t2.elapsed().as_secs_f64();
        Trial::Step {
            cost,
            predicted: 0.5 * (-gd + dd),
            step_norm: step2.sqrt(),
        }
    }

    /// Geodesic acceleration (Transtrum & Sethna 2012): after a trial, the
    /// second-order correction Δ₂ = −(H + λD)⁻¹ Jᵀ r_vv, r_vv the second
    /// directional derivative of the residuals along Δ; the step becomes
    /// Δ + ½Δ₂, which bends with a curved valley. Computes Δ₂ (`dc2`, the
    /// chunks' `dp2`) and returns ‖Δ₂‖_D/‖Δ‖_D; the step is left as Δ.
    fn accelerate(&mut self) -> f64 {
        const H: f64 = 0.1;
        let dim = C::DIM;
        self.candidate(H);
        let problem = &*self.problem;
        let (cams, dc) = (&self.cameras_new, &self.dc);
        for_each_chunk(&self.pool, &mut self.chunks, |c| {
            c.acceleration_rhs(problem, cams, dc, H)
        });
        for i in 0..self.dc2.len() {
            let (c, k) = (i / dim, i % dim);
            let mut b = -self.chunks.iter().map(|ch| ch.gc2[i]).sum::<f64>();
            b += self.chunks.iter().map(|ch| ch.rhs2[i]).sum::<f64>();
            self.dc2[i] = if self.fixed[c] & (1 << k) != 0 {
                0.0
            } else {
                b
            };
        }
        let _ = self.solve_rcs(true);
        let problem = &*self.problem;
        let dc2 = &self.dc2;
        for_each_chunk(&self.pool, &mut self.chunks, |c| {
            c.acceleration_back_substitute(problem, dc2)
        });
        let (mut n1, mut n2) = (0.0, 0.0);
        for i in 0..self.dc.len() {
            n1 += self.g_diag_gn[i] * self.dc[i] * self.dc[i];
            n2 += self.g_diag_gn[i] * self.dc2[i] * self.dc2[i];
        }
        for ch in &self.chunks {
            for i in 0..ch.dp.len() {
                let d = ch.e_diag_gn[i];
                n1 += d * ch.dp[i] * ch.dp[i];
                n2 += d * ch.dp2[i] * ch.dp2[i];
            }
        }
        (n2 / n1.max(f64::MIN_POSITIVE)).sqrt()
    }

    /// The step becomes Δ + ½Δ₂ (after [`Solver::accelerate`]).
    fn keep_acceleration(&mut self) {
        for ch in &mut self.chunks {
            for i in 0..ch.dp.len() {
                ch.dp[i] += 0.5 * ch.dp2[i];
            }
        }
        for i in 0..self.dc.len() {
            self.dc[i] += 0.5 * self.dc2[i];
        }
    }

    /// Solves the reduced camera system last assembled (its solution is then
    /// `rcs.solution()`), or with `again` re-solves it for the right-hand
    /// side in `dc2` (geodesic acceleration), in place.
    fn solve_rcs(&mut self, again: bool) -> std::result::Result<(), NotPositiveDefinite> {
        let mut op = schur_operator(
            &self.pool,
            &mut self.chunks,
            &*self.problem,
            &self.g,
            &self.g_diag_gn,
            &self.fixed,
            self.lambda,
        );
        if again {
            self.rcs.solve_again(&mut self.dc2, &mut op);
            Ok(())
        } else {
            self.pool.install(|| self.rcs.solve(&mut op))
        }
    }

    /// Forms the candidate state + α·Δ (cameras on the manifold) from the
    /// last step and returns its cost (+∞ when a point is behind a camera).
    fn candidate(&mut self, alpha: f64) -> f64 {
        let dim = C::DIM;
        let problem = &*self.problem;
        for (k, cam) in problem.cameras.iter().enumerate() {
            for i in 0..dim {
                self.scaled[i] = alpha * self.dc[k * dim + i];
            }
            self.cameras_new[k] = cam.retract(&self.scaled);
        }
        let (cameras_new, loss) = (&self.cameras_new, &self.loss);
        for_each_chunk(&self.pool, &mut self.chunks, |c| {
            c.move_points(problem, alpha);
            c.candidate_cost = c.candidate_cost(problem, cameras_new, loss);
        });
        self.chunks.iter().map(|c| c.candidate_cost).sum()
    }

    /// The problem being solved (in the normalised frame).
    pub(super) fn problem(&self) -> &Problem<C> {
        self.problem
    }

    pub(super) fn accept(&mut self) {
        self.problem.cameras.copy_from_slice(&self.cameras_new);
        for ch in &self.chunks {
            self.problem.points[ch.points.clone()].copy_from_slice(&ch.x_new);
        }
    }
}
