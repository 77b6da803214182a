//! Levenberg–Marquardt on the block-sparse normal equations.
//!
//! Each iteration evaluates the residuals and blocks at the current state,
//! then tries damped steps until one is accepted:
//!
//! ```text
//!     (H + λ·D) Δ = −g      D = diag of the Gauss–Newton Hessian   (§4, step 3)
//! ```
//!
//! solved by eliminating the points ([`crate::schur`]) and solving the
//! reduced camera system ([`crate::linear`]); the candidate moves points and
//! linear parameters additively and rotations by R ← exp([ω]×) R (Eq. 24).
//!
//! How λ changes and when the loop stops is the strategy's
//! ([`crate::strategy`], which also says why the default differs from the
//! paper); which parameters are held and in which frame the problem is
//! solved, the preprocessing's ([`crate::preprocess`]). This file is the
//! loop itself; `trial.rs` holds the state of one trial.

pub(crate) mod points;
pub(crate) mod trial;
#[cfg(test)]
mod tests;

use crate::blocks::{Chunk, Pattern};
use crate::camera::CameraModel;
use crate::error::Result;
use crate::gauge::GaugeParams;
use crate::linear::ReducedSystem;
use crate::options::Options;
use crate::preprocess::Preprocessed;
use crate::problem::Problem;
use crate::strategy;
use crate::summary::{
    big_e, e_of, Counts, IterationRecord, Outcome, Seconds, Summary, Termination,
};
use points::Chunks;
use std::sync::Arc;
use std::time::Instant;
use trial::Solver;

/// Above this damping no step will be found: the problem is stuck.
const MAX_DAMPING: f64 = 1e32;

/// Solves `problem` in place: on return its cameras and points are the
/// refined ones, in the frame they were given in.
pub fn solve<C: GaugeParams>(problem: &mut Problem<C>, options: &Options) -> Result<Summary> {
    solve_with_callback(problem, options, |_| true)
}

/// As [`solve`], calling `callback` with the initial state (iteration 0)
/// and after every LM trial; returning `false` stops the solve at the best
/// state reached (termination `interrupted`).
pub fn solve_with_callback<C: GaugeParams>(
    problem: &mut Problem<C>,
    options: &Options,
    callback: impl FnMut(&IterationRecord) -> bool + Send,
) -> Result<Summary> {
    options.validate()?;
    let threads = options.resolved_threads();
    let pool = crate::blocks::thread_pool(threads)?;
    // The whole LM loop runs inside the pool, so that its parallel stages
    // start without waking threads from outside (the callback therefore
    // runs on a pool thread; it must be Send).
    let inner = Arc::clone(&pool);
    let solved = &mut *problem;
    pool.install(move || run(solved, options, threads, inner, callback))
        .map_err(|e| problem.rename(e))
}

/// Preprocesses, iterates in the normalised frame, restores the caller's
/// frame whatever happened, and assembles the summary.
fn run<C: GaugeParams>(
    problem: &mut Problem<C>,
    options: &Options,
    threads: usize,
    pool: Arc<rayon::ThreadPool>,
    mut callback: impl FnMut(&IterationRecord) -> bool,
) -> Result<Summary> {
    let start = Instant::now();
    let pre = Preprocessed::new(problem, options)?;
    let initial_rms = rms(problem, options, None);
    let before = crate::verdict::Before::of(problem);
    pre.normalise(problem);
    let outcome = iterate(problem, options, threads, pool, &pre, &mut callback, start);
    pre.restore(problem);
    let mut outcome = outcome?;
    let rms = (
        initial_rms.unwrap_or_else(|| rms_of(outcome.initial_cost, problem.num_observations())),
        rms(problem, options, Some(outcome.cost)).unwrap_or(f64::NAN),
    );
    outcome.seconds.total = start.elapsed().as_secs_f64();
    let counts = Counts {
        threads,
        num_cameras: problem.num_cameras(),
        num_points: problem.num_points(),
        num_observations: problem.num_observations(),
        num_unknowns: pre.num_unknowns,
        dof: pre.dof,
    };
    let mut summary = Summary::assemble(options, &pre.gauge, counts, outcome, rms);
    crate::verdict::judge(&mut summary, &before, problem);
    Ok(summary)
}

/// The RMS reprojection error sqrt(Σ‖ρ‖²/n), px: from the cost ½Σ‖ρ‖²
/// when there is no robust loss (`None` before it is known), otherwise by
/// one pass over the raw residuals (`None` when a point is behind a camera).
fn rms<C: CameraModel>(problem: &Problem<C>, options: &Options, cost: Option<f64>) -> Option<f64> {
    let n = problem.num_observations().max(1) as f64;
    if options.loss.is_trivial() {
        return cost.map(|c| (2.0 * c / n).sqrt());
    }
    problem.sum_squared_residuals().map(|s| (s / n).sqrt())
}

/// The RMS reprojection error from the cost ½Σ‖ρ‖² of n observations.
pub(crate) fn rms_of(cost: f64, num_observations: usize) -> f64 {
    (2.0 * cost / num_observations.max(1) as f64).sqrt()
}

/// The points of `problem` in `threads` chunks, and the reduced camera
/// system chosen for it.
pub(crate) fn local_points<C: CameraModel, B: std::ops::DerefMut<Target = Problem<C>> + Send>(
    problem: B,
    options: &Options,
    threads: usize,
    pool: Arc<rayon::ThreadPool>,
    fixed: &[u32],
) -> Result<(Chunks<C, B>, ReducedSystem)> {
    // More chunks than points would only add empty partial sums.
    let threads = threads.min(problem.num_points()).max(1);
    let pattern = Pattern::new(&*problem);
    let rcs = reduced_system::<C>(&problem, options, &pattern, threads)?;
    let mut chunks = Chunk::split(
        &*problem,
        &pattern,
        threads,
        rcs.needs_pairs(),
        rcs.shared_plan(),
    );
    if let Some(plan) = rcs.chain_plan() {
        for ch in &mut chunks {
            ch.set_chain(Arc::clone(&plan), C::DIM);
        }
    }
    let points = Chunks::new(
        pool,
        pattern,
        chunks,
        fixed.to_vec(),
        options.loss,
        options.exact_hessian,
        problem,
    );
    Ok((points, rcs))
}

/// The reduced camera system for `problem`'s cameras (folded when they
/// share parameters).
fn reduced_system<C: CameraModel>(
    problem: &Problem<C>,
    options: &Options,
    pattern: &Pattern,
    threads: usize,
) -> Result<ReducedSystem> {
    let (nc, dim) = (problem.num_cameras(), C::DIM);
    match &problem.layout {
        Some(layout) => ReducedSystem::folded(
            options.linear_solver,
            layout.unknowns(),
            layout.block_starts(),
            dim,
            pattern,
            threads,
        ),
        None => ReducedSystem::new(
            options.linear_solver,
            options.preconditioner,
            nc,
            dim,
            pattern,
            threads,
        ),
    }
}

/// The LM iterations in the normalised frame: evaluate, then try damped
/// steps at that linearisation until `rule` accepts one or says stop.
fn iterate<C: CameraModel>(
    problem: &mut Problem<C>,
    options: &Options,
    threads: usize,
    pool: Arc<rayon::ThreadPool>,
    pre: &Preprocessed,
    callback: &mut impl FnMut(&IterationRecord) -> bool,
    start: Instant,
) -> Result<Outcome> {
    let num_observations = problem.num_observations();
    let (mut points, rcs) = local_points(problem, options, threads, Arc::clone(&pool), &pre.fixed)?;
    let mut solver = Solver::new(&mut points, rcs, &pre.fixed, options.initial_damping, pool);
    iterate_with(
        &mut solver,
        options,
        num_observations,
        pre.dof,
        callback,
        start,
    )
}

/// The LM iterations of `solver` (its points here or in shards).
#[inline(never)]
pub(crate) fn iterate_with(
    solver: &mut Solver<'_>,
    options: &Options,
    num_observations: usize,
    dof: i64,
    callback: &mut dyn FnMut(&IterationRecord) -> bool,
    start: Instant,
) -> Result<Outcome> {
    let mut seconds = Seconds::default();
    let f0 = options.f0;
    let mut rule = strategy::rule(options, num_observations);
    let mut extrapolation = strategy::Extrapolation::new(rule.extrapolates());
    let second_order = options.exact_hessian;

    let t = Instant::now();
    let mut cost = solver.evaluate(second_order)?;
    seconds.evaluate += t.elapsed().as_secs_f64();
    if !cost.is_finite() {
        return Err(solver.points.non_finite());
    }
    let initial_cost = cost;
    let mut lambda = options.initial_damping;
    let (mut iterations, mut linear_solves) = (0, 0);
    let record = |iteration, cost: Option<f64>, damping, step: Option<(f64, usize)>, accepted| {
        IterationRecord {
            iteration,
            e_px: cost.map(|c| e_of(c, dof)),
            cost: cost.map(|c| big_e(c, f0)),
            cost_px2: cost,
            damping,
            step_norm: step.map(|s| s.0),
            linear_iterations: step.map_or(0, |s| s.1),
            accepted,
            seconds: start.elapsed().as_secs_f64(),
        }
    };
    // Reserved up front so that recording trials does not allocate in the
    // loop (two trials per iteration is the paper's rule's typical rate).
    let mut history = Vec::with_capacity(2 * options.max_iterations.min(50_000) + 16);
    history.push(record(0, Some(cost), lambda, None, true));
    // The callback sees the initial state first (as Ceres' iteration 0).
    let proceed = callback(&history[0]);
    let termination = 'outer: loop {
        if !proceed {
            break Termination::Interrupted { iterations: 0 };
        }
        if iterations >= options.max_iterations {
            break Termination::MaxIterations {
                iterations,
                max: options.max_iterations,
            };
        }
        let new_cost = loop {
            if lambda > MAX_DAMPING {
                break 'outer Termination::DampingLimit {
                    damping: lambda,
                    max: MAX_DAMPING,
                };
            }
            linear_solves += 1;
            let (cand, predicted, mut step) = solver.step(lambda, rule.accelerates(), &mut seconds);
            let valid = cand.is_finite();
            let accepted = valid && rule.accepts(cand, cost);
            // The cost of the step taken: cand, or lower along a longer step.
            let mut taken = cand;
            if let Some((norm, lin)) = step.filter(|_| accepted) {
                if extrapolation.tries(norm) {
                    let t = Instant::now();
                    let (longer, alpha) = solver.extrapolate(cand);
                    seconds.update += t.elapsed().as_secs_f64();
                    extrapolation.found(alpha > 1.0);
                    (taken, step) = (longer, Some((alpha * norm, lin)));
                }
            }
            history.push(record(
                iterations + usize::from(accepted),
                valid.then_some(taken),
                lambda,
                step,
                accepted,
            ));
            let go_on = callback(history.last().unwrap());
            if accepted {
                // ρ is the step Δ's, as the model predicted it.
                lambda = rule.after_success(lambda, cost, cand, predicted);
                if !go_on {
                    solver.accept();
                    iterations += 1;
                    cost = taken;
                    break 'outer Termination::Interrupted { iterations };
                }
                break taken;
            }
            if !go_on {
                break 'outer Termination::Interrupted { iterations };
            }
            lambda = rule.after_failure(lambda);
        };
        solver.accept();
        iterations += 1;
        let old_cost = cost;
        cost = new_cost;
        if let Some(stop) = rule.stop(old_cost, new_cost) {
            break stop;
        }
        let t = Instant::now();
        cost = solver.evaluate(second_order)?;
        seconds.evaluate += t.elapsed().as_secs_f64();
    };
    Ok(Outcome {
        termination,
        history,
        iterations,
        linear_solves,
        initial_cost,
        cost,
        seconds,
        linear_solver: solver.rcs.kind(),
        preconditioner: solver.rcs.preconditioner(),
        shared_parameters: matches!(solver.rcs, ReducedSystem::Folded(_)),
        stop: rule.stop_measure(),
    })
}
