//! The state of one LM trial: the normal-equation blocks at the current
//! linearisation, the reduced camera system, the step, its geodesic
//! correction and the candidate (method.md §4 steps 2–4; Eqs. 24, 30, 31).
//! This is the camera side; what runs over the points is a [`PointSide`].

use super::points::{CameraSums, PointSide};
use crate::blocks::NotPositiveDefinite;
use crate::error::Result;
use crate::linear::{CameraBlocks, ReducedSystem};
use crate::schur::apply_schur;
use crate::strategy::MAX_EXTRAPOLATION;
use crate::summary::Seconds;
use std::time::Instant;

/// Geodesic acceleration is kept while 2‖Δ₂‖_D / ‖Δ‖_D ≤ α (Transtrum &
/// Sethna recommend α ≈ 0.75); a larger correction means the curvature is
/// not trusted that far: Transtrum & Sethna reject the step, lieba falls
/// back to the unaccelerated Δ and lets the cost decide.
const ACCELERATION_LIMIT: f64 = 0.75;

/// The camera side over a [`PointSide`], compiled once: the camera model
/// is the point side's.
pub(crate) struct Solver<'a> {
    pool: std::sync::Arc<rayon::ThreadPool>,
    /// The camera block size.
    dim: usize,
    fixed: Vec<u32>,
    sums: CameraSums,
    /// The reduced camera system and its solver.
    pub(crate) rcs: ReducedSystem,
    /// The damping of the last trial (for the matrix-free product).
    lambda: f64,
    /// The camera step of the last trial (DIM per camera).
    dc: Vec<f64>,
    /// The geodesic-acceleration correction of the cameras.
    dc2: Vec<f64>,
    /// The points: here, or in shards.
    pub(crate) points: &'a mut dyn PointSide,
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

impl<'a> Solver<'a> {
    /// The camera side over `points`, with the reduced system `rcs`; `fixed`
    /// holds the constant parameters' bits per camera.
    pub(crate) fn new(
        points: &'a mut dyn PointSide,
        rcs: ReducedSystem,
        fixed: &[u32],
        initial_damping: f64,
        pool: std::sync::Arc<rayon::ThreadPool>,
    ) -> Self {
        let (nc, dim) = (points.num_cameras(), points.dim());
        Solver {
            pool,
            dim,
            fixed: fixed.to_vec(),
            sums: CameraSums::new(nc, dim),
            rcs,
            lambda: initial_damping,
            dc: vec![0.0; dim * nc],
            dc2: vec![0.0; dim * nc],
            points,
        }
    }

    /// One trial at damping λ: the step, with the geodesic correction when
    /// `accelerate` (kept while 2‖Δ₂‖/‖Δ‖ ≤ α, otherwise the plain step Δ is
    /// tried: that costs one evaluation where a rejection would cost another
    /// elimination and factorisation; a NaN ratio is not kept either), and
    /// its candidate. Returns the candidate's cost (+∞ when it is invalid),
    /// the decrease the unaccelerated model predicted, and (‖Δ‖, linear
    /// iterations) when a step was solved.
    pub(crate) fn step(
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

    pub(crate) fn evaluate(&mut self, second_order: bool) -> Result<f64> {
        self.points.evaluate(second_order, &mut self.sums)
    }

    /// Solves the damped system for the step (cameras in `dc`, points in
    /// the chunks' `dp`), forms the candidate and returns its cost.
    fn trial(&mut self, lambda: f64, with_candidate: bool, seconds: &mut Seconds) -> Trial {
        let t0 = Instant::now();
        let with_pairs = self.rcs.needs_pairs();
        if !self.points.eliminate(lambda, with_pairs) {
            seconds.schur += t0.elapsed().as_secs_f64();
            return Trial::Indefinite;
        }
        let blocks = CameraBlocks {
            dim: self.dim,
            g: &self.sums.g,
            g_diag_gn: &self.sums.g_diag_gn,
            gc: &self.sums.gc,
            lambda,
            fixed: &self.fixed,
            chunks: self.points.partials(),
        };
        let assembled = self.rcs.assemble(&blocks, self.points.pattern());
        let t1 = Instant::now();
        seconds.schur += (t1 - t0).as_secs_f64();
        if assembled.is_err() {
            return Trial::Indefinite;
        }
        self.lambda = lambda;
        match self.solve_rcs(false) {
            Ok(()) => self.dc.copy_from_slice(self.rcs.solution()),
            Err(_) => {
                seconds.solve += t1.elapsed().as_secs_f64();
                return Trial::Indefinite;
            }
        }
        let t2 = Instant::now();
        seconds.solve += (t2 - t1).as_secs_f64();
        // The predicted decrease ½(−gᵀΔ + λΔᵀDΔ), cameras then points.
        let dim = self.dim;
        let (mut gd, mut dd) = (0.0, 0.0);
        for k in 0..self.points.num_cameras() {
            for i in k * dim..(k + 1) * dim {
                gd += self.sums.gc[i] * self.dc[i];
                dd += lambda * self.sums.g_diag_gn[i] * self.dc[i] * self.dc[i];
            }
        }
        let step2: f64 = self.dc.iter().map(|v| v * v).sum();
        let mut dots = (gd, dd, step2);
        self.points.back_substitute(&self.dc, &mut dots);
        let (gd, dd, step2) = dots;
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
        let dim = self.dim;
        self.retract(H);
        self.points.move_candidate(H);
        self.points.acceleration_rhs(&self.dc, H);
        let parts = self.points.partials();
        for i in 0..self.dc2.len() {
            let (c, k) = (i / dim, i % dim);
            let mut b = -parts.iter().map(|ch| ch.gc2[i]).sum::<f64>();
            b += parts.iter().map(|ch| ch.rhs2[i]).sum::<f64>();
            self.dc2[i] = if self.fixed[c] & (1 << k) != 0 {
                0.0
            } else {
                b
            };
        }
        let _ = self.solve_rcs(true);
        let (mut n1, mut n2) = (0.0, 0.0);
        for i in 0..self.dc.len() {
            n1 += self.sums.g_diag_gn[i] * self.dc[i] * self.dc[i];
            n2 += self.sums.g_diag_gn[i] * self.dc2[i] * self.dc2[i];
        }
        let mut norms = (n1, n2);
        self.points
            .acceleration_back_substitute(&self.dc2, &mut norms);
        let (n1, n2) = norms;
        (n2 / n1.max(f64::MIN_POSITIVE)).sqrt()
    }

    /// The step becomes Δ + ½Δ₂ (after [`Solver::accelerate`]).
    fn keep_acceleration(&mut self) {
        self.points.keep_acceleration();
        for i in 0..self.dc.len() {
            self.dc[i] += 0.5 * self.dc2[i];
        }
    }

    /// Solves the reduced camera system last assembled (its solution is then
    /// `rcs.solution()`), or with `again` re-solves it for the right-hand
    /// side in `dc2` (geodesic acceleration), in place.
    fn solve_rcs(&mut self, again: bool) -> std::result::Result<(), NotPositiveDefinite> {
        let (dim, lambda) = (self.dim, self.lambda);
        let (sums, fixed, points) = (&self.sums, &self.fixed, &mut self.points);
        let mut op = |v: &[f64], out: &mut [f64]| {
            points.product(v);
            apply_schur(
                dim,
                points.partials(),
                &sums.g,
                &sums.g_diag_gn,
                fixed,
                lambda,
                v,
                out,
            );
        };
        if again {
            self.rcs.solve_again(&mut self.dc2, &mut op);
            Ok(())
        } else {
            let rcs = &mut self.rcs;
            self.pool.install(|| rcs.solve(&mut op))
        }
    }

    /// Forms the candidate state + α·Δ (cameras on the manifold) from the
    /// last step and returns its cost (+∞ when a point is behind a camera).
    fn candidate(&mut self, alpha: f64) -> f64 {
        self.retract(alpha);
        self.points.candidate(alpha)
    }

    /// The candidate cameras (on the manifold) at α·Δ.
    fn retract(&mut self, alpha: f64) {
        self.points.retract(&self.dc, alpha);
    }

    /// After accepting the step Δ at cost `cost`, tries the candidates at
    /// 2Δ, 4Δ, … up to [`MAX_EXTRAPOLATION`]·Δ while each lowers the cost,
    /// and leaves the last that did formed (Δ itself when none did).
    /// Returns its cost and its multiple of Δ.
    pub(crate) fn extrapolate(&mut self, mut cost: f64) -> (f64, f64) {
        let mut alpha = 1.0;
        while alpha < MAX_EXTRAPOLATION {
            let longer = self.candidate(2.0 * alpha);
            if !(longer < cost) {
                // The candidate formed is the longer one: form α·Δ again
                // (its cost is known: locally only the points are moved, a
                // distributed solve sends one more candidate request).
                self.retract(alpha);
                self.points.move_candidate(alpha);
                break;
            }
            cost = longer;
            alpha *= 2.0;
        }
        (cost, alpha)
    }

    pub(crate) fn accept(&mut self) {
        self.points.accept();
    }
}
