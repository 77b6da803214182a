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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::camera::{CameraModel, KanataniCamera};
    use crate::linear::LinearSolver;
    use crate::loss::Loss;
    use crate::options::Options;
    use crate::problem::{Observation, Problem};
    use crate::schur::schur_equals_dense::problem;
    use std::sync::Arc;

    const D: usize = KanataniCamera::DIM;

    /// The 4-camera problem with its points moved by up to 0.02 (a few
    /// pixels), and the gauge's constants: camera 1's pose, camera 2's t_x.
    fn perturbed() -> (Problem<KanataniCamera>, Vec<u32>) {
        let mut p = problem();
        for (a, x) in p.points.iter_mut().enumerate() {
            for (i, v) in x.iter_mut().enumerate() {
                *v += 0.02 * ((3 * a + i) as f64 * 1.7).sin();
            }
        }
        let mut fixed = vec![0u32; p.num_cameras()];
        fixed[0] = 0b111_111_000;
        fixed[1] = 1 << 3;
        (p, fixed)
    }

    fn options(linear_solver: LinearSolver) -> Options {
        Options {
            linear_solver,
            threads: 1,
            loss: Loss::Trivial,
            exact_hessian: false,
            ..Options::default()
        }
    }

    /// Runs `f` on a solver over `p`'s points (evaluated at `p`), with
    /// the initial cost.
    fn with_solver<T>(
        p: &mut Problem<KanataniCamera>,
        fixed: &[u32],
        linear_solver: LinearSolver,
        f: impl FnOnce(&mut Solver<'_>, f64) -> T,
    ) -> T {
        let pool = crate::blocks::thread_pool(1).expect("a pool of one thread");
        let options = options(linear_solver);
        let (mut points, rcs) = crate::lm::local_points(p, &options, 1, Arc::clone(&pool), fixed)
            .expect("a small problem");
        let mut solver = Solver::new(&mut points, rcs, fixed, 1e-4, Arc::clone(&pool));
        let cost = solver.evaluate(false).expect("every point is in front");
        f(&mut solver, cost)
    }

    /// The decrease of the Gauss–Newton model ½‖ρ + J_c Δc + J_p Δp‖² from
    /// Δ = 0 to the solver's last step, from the chunks' residuals and
    /// Jacobians, and ‖Δ‖.
    fn model_decrease(solver: &Solver<'_>, obs: &[Observation]) -> (f64, f64) {
        let (mut decrease, mut norm2) = (0.0, solver.dc.iter().map(|v| v * v).sum::<f64>());
        for ch in solver.points.partials() {
            norm2 += ch.dp.iter().map(|v| v * v).sum::<f64>();
            for oi in ch.obs.clone() {
                let (o, lo) = (&obs[oi], oi - ch.obs.start);
                let (c, la) = (o.camera as usize, o.point as usize - ch.points.start);
                for r in 0..2 {
                    let rho = ch.residual[lo * 2 + r];
                    let mut lin = rho;
                    for k in 0..D {
                        lin += ch.jc[lo * 2 * D + r * D + k] * solver.dc[c * D + k];
                    }
                    for i in 0..3 {
                        lin += ch.jp[lo * 6 + r * 3 + i] * ch.dp[la * 3 + i];
                    }
                    decrease += 0.5 * (rho * rho - lin * lin);
                }
            }
        }
        (decrease, norm2.sqrt())
    }

    /// One damped step lowers the cost of a perturbed problem; the decrease
    /// the trial predicts, ½(−gᵀΔ + λΔᵀDΔ), is the Gauss–Newton model's
    /// (computed here from the Jacobians), the actual decrease is close to
    /// it, the step's norm is ‖(Δc, Δp)‖, and the accepted state has the
    /// candidate's cost. Dense and sparse factorisations agree.
    #[test]
    fn an_accepted_step_lowers_the_cost_as_the_model_predicts() {
        let lambda = 1e-3;
        let mut predictions = Vec::new();
        for solver_kind in [LinearSolver::Dense, LinearSolver::Sparse] {
            let (mut p, fixed) = perturbed();
            let obs = p.observations().to_vec();
            let (cost0, cost1, predicted) = with_solver(&mut p, &fixed, solver_kind, |s, cost0| {
                let (cost1, predicted, step) = s.step(lambda, false, &mut Seconds::default());
                let (model, norm) = model_decrease(s, &obs);
                assert!(
                    (predicted - model).abs() <= 1e-6 * model,
                    "{solver_kind:?}: predicted {predicted}, model {model}"
                );
                let (step_norm, iterations) = step.expect("a step was solved");
                assert!((step_norm - norm).abs() <= 1e-12 * norm);
                assert_eq!(iterations, 1);
                for (i, &d) in s.dc.iter().enumerate() {
                    if fixed[i / D] & (1 << (i % D)) != 0 {
                        assert_eq!(d, 0.0, "constant parameter {i} moved");
                    }
                }
                s.accept();
                (cost0, cost1, predicted)
            });
            assert!(cost1 < cost0, "{solver_kind:?}: {cost1} ≥ {cost0}");
            let ratio = (cost0 - cost1) / predicted;
            assert!(
                (0.5..1.5).contains(&ratio),
                "{solver_kind:?}: ratio {ratio}"
            );
            let accepted = 0.5 * p.sum_squared_residuals().expect("in front");
            assert!((accepted - cost1).abs() <= 1e-10 * cost1);
            predictions.push(predicted);
        }
        assert!((predictions[0] - predictions[1]).abs() <= 1e-8 * predictions[0]);
    }

    /// A damping at which the damped system is not positive definite is
    /// reported as a failed trial (cost +∞, no step), not a panic; the
    /// solver then takes the next trial as usual.
    #[test]
    fn an_indefinite_system_is_a_failed_trial() {
        for solver_kind in [
            LinearSolver::Dense,
            LinearSolver::Sparse,
            LinearSolver::Iterative,
        ] {
            let (mut p, fixed) = perturbed();
            let before = p.clone();
            with_solver(&mut p, &fixed, solver_kind, |s, cost0| {
                let (cost, predicted, step) = s.step(-2.0, false, &mut Seconds::default());
                assert_eq!(cost, f64::INFINITY, "{solver_kind:?}");
                assert_eq!(predicted, 0.0);
                assert!(step.is_none());
                let (cost, predicted, step) = s.step(1e-3, false, &mut Seconds::default());
                assert!(
                    cost < cost0 && predicted > 0.0 && step.is_some(),
                    "{solver_kind:?}"
                );
            });
            // Nothing was accepted.
            assert_eq!(p.points, before.points);
            assert_eq!(p.cameras, before.cameras);
        }
    }

    /// With geodesic acceleration the trial reports the unaccelerated
    /// model's prediction and step norm (the same as without), and its
    /// candidate still lowers the cost.
    #[test]
    fn an_accelerated_step_keeps_the_plain_prediction() {
        let run = |accelerate: bool| {
            let (mut p, fixed) = perturbed();
            with_solver(&mut p, &fixed, LinearSolver::Dense, |s, cost0| {
                let (cost, predicted, step) = s.step(1e-3, accelerate, &mut Seconds::default());
                (cost0, cost, predicted, step.map(|(n, _)| n))
            })
        };
        let (cost0, plain_cost, plain_prediction, plain_norm) = run(false);
        let (_, cost, prediction, norm) = run(true);
        assert_eq!(prediction, plain_prediction);
        assert_eq!(norm, plain_norm);
        assert!(plain_cost < cost0);
        assert!(
            cost.is_finite() && cost < cost0,
            "accelerated candidate {cost} vs {cost0}"
        );
    }

    /// Extrapolation after an accepted short step (heavy damping) doubles
    /// it while the cost falls, up to 16 Δ, returns the cost of the
    /// candidate it leaves formed: the state accepted has that cost.
    #[test]
    fn extrapolation_leaves_formed_the_candidate_whose_cost_it_returns() {
        for (lambda, expect_alpha) in [(1e3, Some(MAX_EXTRAPOLATION)), (3.0, None)] {
            let (mut p, fixed) = perturbed();
            let (cost1, cost, alpha) =
                with_solver(&mut p, &fixed, LinearSolver::Dense, |s, cost0| {
                    let (cost1, _, _) = s.step(lambda, false, &mut Seconds::default());
                    assert!(cost1 < cost0, "λ = {lambda}");
                    let (cost, alpha) = s.extrapolate(cost1);
                    s.accept();
                    (cost1, cost, alpha)
                });
            assert!(cost <= cost1);
            assert!(alpha >= 1.0 && alpha <= MAX_EXTRAPOLATION && alpha.log2().fract() == 0.0);
            if let Some(a) = expect_alpha {
                assert_eq!(alpha, a, "λ = {lambda}");
            }
            let accepted = 0.5 * p.sum_squared_residuals().expect("in front");
            assert!(
                (accepted - cost).abs() <= 1e-10 * cost,
                "λ = {lambda}, α = {alpha}: accepted {accepted}, returned {cost}"
            );
        }
    }
}
