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
//! Two strategies:
//!
//! * `paper` — method.md §4 exactly: H Gauss–Newton, λ₀ = 1e-4, λ ← 10λ on
//!   Ẽ > E, accept otherwise and λ ← λ/10, stop when |Ẽ − E| ≤ δ with
//!   δ = n·ε²/f0² (Sec. 6.4).
//! * `default` — the same linear algebra with two changes, aimed at why the
//!   paper's rule creeps on the dinosaur. That problem has a long, curved,
//!   nearly flat valley: its cameras circle a turntable with their optical
//!   axes nearly through one point, which is close to a critical motion for
//!   varying focal lengths, and with all 9 parameters free the focal lengths,
//!   principal points and poses trade off along it (between the paper's
//!   stopping point and the minimum camera 1's f changes from 2719 to about
//!   1100 px). A straight Gauss–Newton step leaves the curved floor, so only
//!   about half of each predicted decrease is realised and tiny steps
//!   follow one another for thousands of iterations.
//!   (1) Geodesic acceleration (Transtrum & Sethna 2012): after solving for
//!   Δ, the second directional derivative of the residuals along Δ,
//!   r_vv ≈ (2/h)[(r(x + hΔ) − r(x))/h − JΔ] with h = 0.1, gives the
//!   correction Δ₂ = −(H + λD)⁻¹ Jᵀ r_vv with the factorisation already
//!   made (one more residual pass and two triangular solves); the step
//!   Δ + ½Δ₂ bends along the valley. It is kept while 2‖Δ₂‖/‖Δ‖ ≤ 0.75,
//!   and beyond that the plain Δ is tried instead.
//!   (2) Damping by the gain ratio ρ = actual / predicted decrease
//!   (Nielsen 1999): λ ← λ·max(1/3, 1 − (2ρ − 1)³) after a success,
//!   λ ← λ·ν, ν ← 2ν after a failure, instead of factors of 10, which
//!   wastes a solve on almost every paper iteration.
//!   It stops at the minimum itself: |ΔE|/E ≤ `function_tolerance` (1e-10).
//!   On the dinosaur it needs 127 iterations (138 solves) where the paper's
//!   rule stops after 149 at a higher error (and needs 3713 to converge),
//!   and plain Gauss–Newton with the same damping (`geodesic_acceleration:
//!   false`) needs 1657. The exact Hessian (`exact_hessian`, the residual
//!   curvature added to the blocks) is available but slower there (848
//!   iterations with acceleration, 5054 without): along the valley it has
//!   negative curvature, which keeps λ up. BENCHMARKS.md has the commands.

use crate::blocks::{Chunk, NotPositiveDefinite, Pattern};
use crate::camera::CameraModel;
use crate::error::{Error, Result};
use crate::gauge::{Gauge, GaugeAxis};
use crate::linear::{CameraBlocks, LinearSolver, ReducedSystem};
use crate::loss::Loss;
use crate::problem::Problem;
use crate::summary::{IterationRecord, Seconds, Summary, Termination};
use rayon::prelude::*;
use std::time::Instant;

/// The LM variant.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum Strategy {
    /// method.md §4 as the paper states it.
    Paper,
    /// Geodesic acceleration and gain-ratio damping; see the module documentation.
    #[default]
    Default,
}

impl std::str::FromStr for Strategy {
    type Err = Error;
    fn from_str(s: &str) -> Result<Self> {
        match s {
            "paper" => Ok(Strategy::Paper),
            "default" => Ok(Strategy::Default),
            _ => Err(Error::InvalidOption(format!(
                "strategy '{s}': expected paper or default"
            ))),
        }
    }
}

impl std::fmt::Display for Strategy {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Strategy::Paper => "paper",
            Strategy::Default => "default",
        })
    }
}

/// Solver options. `Options::default()` is lieba's default configuration.
#[derive(Clone, Debug)]
pub struct Options {
    pub strategy: Strategy,
    pub gauge_axis: GaugeAxis,
    /// ε of the paper's stopping rule: stop when |ΔE| ≤ δ = n·ε²/f0²
    /// (Sec. 6.4), n the number of observations. Pixels.
    pub epsilon_px: f64,
    /// The default strategy stops when |ΔE| ≤ function_tolerance · E.
    pub function_tolerance: f64,
    /// Scale constant f0 of Eq. 1, pixels.
    pub f0: f64,
    /// Upper bound on accepted iterations.
    pub max_iterations: usize,
    /// Worker threads; 0 = one per core.
    pub threads: usize,
    /// λ₀ (the paper's c = 0.0001).
    pub initial_damping: f64,
    /// Add the residual curvature Σ ρ·∇²ρ to the Gauss–Newton Hessian
    /// (the exact Hessian of ½Σρ²). Off by default; see the module
    /// documentation for why.
    pub exact_hessian: bool,
    /// Geodesic acceleration in the default strategy (on by default; off
    /// leaves Gauss–Newton with gain-ratio damping).
    pub geodesic_acceleration: bool,
    /// Robust loss (Ceres' definitions), applied with the Triggs correction.
    pub loss: Loss,
    /// Solver of the reduced camera system.
    pub linear_solver: LinearSolver,
}

impl Default for Options {
    fn default() -> Self {
        Options {
            strategy: Strategy::Default,
            gauge_axis: GaugeAxis::Auto,
            epsilon_px: 0.01,
            function_tolerance: 1e-10,
            f0: 600.0,
            max_iterations: 10_000,
            threads: 0,
            initial_damping: 1e-4,
            exact_hessian: false,
            geodesic_acceleration: true,
            loss: Loss::Trivial,
            linear_solver: LinearSolver::Auto,
        }
    }
}

impl Options {
    /// Says what is wrong with the options, if anything.
    pub fn validate(&self) -> Result<()> {
        let bad = |m: String| Err(Error::InvalidOption(m));
        if !(self.epsilon_px >= 0.0) || !self.epsilon_px.is_finite() {
            return bad(format!(
                "epsilon {} px: must be finite and ≥ 0",
                self.epsilon_px
            ));
        }
        if !(self.f0 > 0.0) || !self.f0.is_finite() {
            return bad(format!("f0 {}: must be finite and > 0", self.f0));
        }
        if !(self.function_tolerance >= 0.0) || !self.function_tolerance.is_finite() {
            return bad(format!(
                "function tolerance {}: must be finite and ≥ 0",
                self.function_tolerance
            ));
        }
        if !(self.initial_damping > 0.0) || !self.initial_damping.is_finite() {
            return bad(format!(
                "initial damping {}: must be finite and > 0",
                self.initial_damping
            ));
        }
        if self.exact_hessian && !self.loss.is_trivial() {
            return bad(format!(
                "the exact Hessian is not available with the robust loss {}",
                self.loss
            ));
        }
        if self.threads > 1024 {
            return bad(format!("threads {}: at most 1024", self.threads));
        }
        Ok(())
    }

    pub(crate) fn resolved_threads(&self) -> usize {
        if self.threads == 0 {
            std::thread::available_parallelism()
                .map(|n| n.get())
                .unwrap_or(1)
        } else {
            self.threads
        }
    }
}

/// Above this damping no step will be found: the problem is stuck.
const MAX_DAMPING: f64 = 1e32;

/// Geodesic acceleration is kept while 2‖Δ₂‖_D / ‖Δ‖_D ≤ α (Transtrum &
/// Sethna recommend α ≈ 0.75); a larger correction means the curvature is
/// not trusted that far: Transtrum & Sethna reject the step, lieba falls
/// back to the unaccelerated Δ and lets the cost decide.
const ACCELERATION_LIMIT: f64 = 0.75;

/// Solves `problem` in place: on return its cameras and points are the
/// refined ones, in the frame they were given in.
pub fn solve<C: CameraModel>(problem: &mut Problem<C>, options: &Options) -> Result<Summary> {
    solve_with_callback(problem, options, |_| true)
}

/// As [`solve`], calling `callback` with the initial state (iteration 0)
/// and after every LM trial; returning `false` stops the solve at the best
/// state reached (termination `interrupted`).
pub fn solve_with_callback<C: CameraModel>(
    problem: &mut Problem<C>,
    options: &Options,
    callback: impl FnMut(&IterationRecord) -> bool + Send,
) -> Result<Summary> {
    options.validate()?;
    let threads = options.resolved_threads();
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .map_err(|e| Error::InvalidOption(format!("cannot start {threads} threads: {e}")))?;
    // The whole LM loop runs inside the pool, so that its parallel stages
    // start without waking threads from outside (the callback therefore
    // runs on a pool thread; it must be Send).
    let pool = std::sync::Arc::new(pool);
    let inner = pool.clone();
    pool.install(move || run(problem, options, threads, inner, callback))
}

/// The matrix-free product v ↦ S v = (G + λD) v − Σ_α Wᵀ E⁻¹ W v for the
/// iterative solver (the direct ones never call it).
fn schur_operator<'a, C: CameraModel>(
    pool: &'a rayon::ThreadPool,
    chunks: &'a mut [Chunk],
    problem: &'a Problem<C>,
    g: &'a [f64],
    gd: &'a [f64],
    fixed: &'a [u32],
    lambda: f64,
) -> impl FnMut(&[f64], &mut [f64]) + 'a {
    let dim = C::DIM;
    move |v: &[f64], out: &mut [f64]| {
        for_each_chunk(pool, chunks, |c| c.schur_product(problem, v));
        let dd = dim * dim;
        for (c, &mask) in fixed.iter().enumerate() {
            for k in 0..dim {
                let i = c * dim + k;
                if mask & (1 << k) != 0 {
                    out[i] = v[i];
                    continue;
                }
                // G is stored as its lower triangle.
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
                for ch in chunks.iter() {
                    s -= ch.prod[i];
                }
                out[i] = s;
            }
        }
    }
}

/// Runs `f` on every chunk in parallel in `pool`.
fn for_each_chunk(
    pool: &rayon::ThreadPool,
    chunks: &mut [Chunk],
    f: impl Fn(&mut Chunk) + Send + Sync,
) {
    pool.install(|| chunks.par_iter_mut().for_each(f));
}

struct Solver<'a, C: CameraModel> {
    pool: std::sync::Arc<rayon::ThreadPool>,
    pattern: Pattern,
    chunks: Vec<Chunk>,
    fixed: Vec<u32>,
    g: Vec<f64>,
    g_diag_gn: Vec<f64>,
    gc: Vec<f64>,
    /// The reduced camera system and its solver.
    rcs: ReducedSystem,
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
    fn evaluate(&mut self, second_order: bool) -> Result<f64> {
        let problem = &*self.problem;
        let (fixed, loss) = (&self.fixed, &self.loss);
        for_each_chunk(&self.pool, &mut self.chunks, |c| {
            c.behind = c.evaluate(problem, fixed, loss, second_order).err()
        });
        if let Some(b) = self.chunks.iter().find_map(|c| c.behind) {
            return Err(Error::InvalidProblem(format!(
                "point {} is behind camera {} that observes it",
                b.point, b.camera
            )));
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

    fn accept(&mut self) {
        self.problem.cameras.copy_from_slice(&self.cameras_new);
        for ch in &self.chunks {
            self.problem.points[ch.points.clone()].copy_from_slice(&ch.x_new);
        }
    }
}

fn run<C: CameraModel>(
    problem: &mut Problem<C>,
    options: &Options,
    threads: usize,
    pool: std::sync::Arc<rayon::ThreadPool>,
    mut callback: impl FnMut(&IterationRecord) -> bool,
) -> Result<Summary> {
    let start = Instant::now();
    let f0 = options.f0;
    let gauge = Gauge::choose(problem, options.gauge_axis)?;
    let fixed: Vec<u32> = problem
        .fixed
        .iter()
        .zip(&gauge.fixed)
        .map(|(a, b)| a | b)
        .collect();
    let n = problem.num_observations();
    let num_unknowns = 3 * problem.num_free_points() + problem.num_free_camera_params(&gauge.fixed);
    // The frame's 7 freedoms are not estimated whichever the gauge (Eq. 33).
    let dof = 2 * n as i64 - (num_unknowns - gauge.free_freedoms.min(num_unknowns)) as i64;
    check_observability(problem, &fixed)?;
    // Constant points come back exactly as given, not through the rounding
    // of the gauge's map and its inverse.
    let constant_points: Vec<(usize, [f64; 3])> = (0..problem.num_points())
        .filter(|&a| problem.fixed_points[a])
        .map(|a| (a, problem.points[a]))
        .collect();
    gauge.normalise(problem);
    // From here on the problem is in the normalised frame: whatever happens,
    // it goes back to the caller's frame.
    let outcome = iterate(
        problem,
        options,
        threads,
        pool,
        &fixed,
        dof,
        &mut callback,
        start,
    );
    gauge.restore(problem);
    for (a, x) in constant_points {
        problem.points[a] = x;
    }
    let Outcome {
        termination,
        history,
        iterations,
        linear_solves,
        initial_cost,
        cost,
        mut seconds,
        linear_solver,
    } = outcome?;
    seconds.total = start.elapsed().as_secs_f64();
    Ok(Summary {
        strategy: options.strategy.to_string(),
        loss: options.loss.to_string(),
        linear_solver: linear_solver.to_string(),
        threads,
        num_cameras: problem.num_cameras(),
        num_points: problem.num_points(),
        num_observations: n,
        num_unknowns,
        dof,
        f0,
        gauge_axis: if gauge.active {
            ["x", "y", "z"][gauge.component].to_string()
        } else {
            "none".to_string()
        },
        gauge_scale: gauge.scale,
        gauge_fixed_value: gauge.fixed_value,
        initial_cost: big_e(initial_cost, f0),
        final_cost: big_e(cost, f0),
        initial_cost_px2: initial_cost,
        final_cost_px2: cost,
        initial_e_px: e_of(initial_cost, dof),
        final_e_px: e_of(cost, dof),
        iterations,
        linear_solves,
        termination,
        stop_measure: if options.strategy == Strategy::Paper {
            "abs_change_E".into()
        } else {
            "relative_change".into()
        },
        stop_threshold: if options.strategy == Strategy::Paper {
            n as f64 * options.epsilon_px.powi(2) / (f0 * f0)
        } else {
            options.function_tolerance
        },
        seconds,
        history,
        initialisation: None,
    })
}

/// Refuses problems that cannot be solved: a camera with free parameters
/// and no observation, a free point seen fewer than twice (its depth is
/// undetermined). Without redundancy (dof ≤ 0) the damped steps still
/// lower the cost, but e of Eq. 33 is undefined and reported as NaN (null
/// in JSON).
fn check_observability<C: CameraModel>(problem: &Problem<C>, fixed: &[u32]) -> Result<()> {
    let all = (1u32 << C::DIM) - 1;
    let mut seen = vec![0usize; problem.num_cameras()];
    for o in &problem.observations {
        seen[o.camera as usize] += 1;
    }
    if let Some(k) = (0..seen.len()).find(|&k| seen[k] == 0 && fixed[k] & all != all) {
        return Err(Error::InvalidProblem(format!(
            "camera {k} has no observations, so its parameters are undetermined \
             (hold them constant or remove the camera)"
        )));
    }
    let ranges = problem.point_ranges();
    if let Some(a) = (0..problem.num_points())
        .find(|&a| !problem.fixed_points[a] && ranges[a + 1] - ranges[a] < 2)
    {
        return Err(Error::InvalidProblem(format!(
            "point {a} is observed {} time(s): its depth is undetermined (hold it constant or remove it)",
            ranges[a + 1] - ranges[a]
        )));
    }
    Ok(())
}

/// What the LM iterations produced, for the summary.
struct Outcome {
    termination: Termination,
    history: Vec<IterationRecord>,
    iterations: usize,
    linear_solves: usize,
    /// ½Σρ² (px²) before and after.
    initial_cost: f64,
    cost: f64,
    seconds: Seconds,
    /// The solver the reduced camera system got.
    linear_solver: &'static str,
}

/// The LM iterations in the normalised frame.
#[allow(clippy::too_many_arguments)]
fn iterate<C: CameraModel>(
    problem: &mut Problem<C>,
    options: &Options,
    threads: usize,
    pool: std::sync::Arc<rayon::ThreadPool>,
    fixed: &[u32],
    dof: i64,
    callback: &mut impl FnMut(&IterationRecord) -> bool,
    start: Instant,
) -> Result<Outcome> {
    let mut seconds = Seconds::default();
    let f0 = options.f0;
    let n = problem.num_observations();
    let fixed = fixed.to_vec();
    // More chunks than points would only add empty partial sums.
    let threads = threads.min(problem.num_points()).max(1);
    let pattern = Pattern::new(problem);
    let nc = problem.num_cameras();
    let dim = C::DIM;
    let rcs = ReducedSystem::new(options.linear_solver, nc, dim, &pattern, threads)?;
    let chunks = Chunk::split(problem, &pattern, threads, rcs.needs_pairs());
    let mut solver = Solver {
        pool,
        chunks,
        fixed,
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
    };
    let paper = options.strategy == Strategy::Paper;
    let second_order = options.exact_hessian;

    let t = Instant::now();
    let mut cost = solver.evaluate(second_order)?;
    seconds.evaluate += t.elapsed().as_secs_f64();
    let initial_cost = cost;
    // δ = n·ε²/f0² in units of E; in ½Σρ² units that is ½·n·ε².
    let delta_e = n as f64 * options.epsilon_px.powi(2) / (f0 * f0);
    let mut lambda = options.initial_damping;
    let mut nu = 2.0;
    let mut iterations = 0;
    let mut linear_solves = 0;
    let record = |iteration,
                  cost: Option<f64>,
                  damping,
                  step: Option<(f64, usize)>,
                  accepted,
                  start: &Instant| IterationRecord {
        iteration,
        e_px: cost.map(|c| e_of(c, dof)),
        cost: cost.map(|c| big_e(c, f0)),
        cost_px2: cost,
        damping,
        step_norm: step.map(|s| s.0),
        linear_iterations: step.map_or(0, |s| s.1),
        accepted,
        seconds: start.elapsed().as_secs_f64(),
    };
    // Reserved up front so that recording trials does not allocate in the
    // loop (two trials per iteration is the paper's rule's typical rate).
    let mut history = Vec::with_capacity(2 * options.max_iterations.min(50_000) + 16);
    history.push(record(0, Some(cost), lambda, None, true, &start));
    // The callback sees the initial state first (as Ceres' iteration 0).
    let proceed = callback(&history[0]);
    let termination = 'outer: loop {
        if !proceed {
            break interrupted(0);
        }
        if iterations >= options.max_iterations {
            break Termination {
                reason: "max_iterations".into(),
                value: iterations as f64,
                threshold: options.max_iterations as f64,
            };
        }
        // Try damped steps at the current linearisation until one is accepted.
        let new_cost = loop {
            if lambda > MAX_DAMPING {
                break 'outer Termination {
                    reason: "damping_limit".into(),
                    value: lambda,
                    threshold: MAX_DAMPING,
                };
            }
            linear_solves += 1;
            let accelerate = !paper && options.geodesic_acceleration;
            let trial = solver.trial(lambda, !accelerate, &mut seconds);
            let step = match trial {
                Trial::Step { step_norm, .. } => Some((step_norm, solver.rcs.last_iterations())),
                Trial::Indefinite => None,
            };
            let (cand, predicted) = match trial {
                Trial::Step { predicted, .. } if accelerate => {
                    // Geodesic acceleration: keep Δ + ½Δ₂ only while the
                    // correction is small against the step, 2‖Δ₂‖/‖Δ‖ ≤ α.
                    let t = Instant::now();
                    let ratio = solver.accelerate();
                    // Otherwise the plain step Δ is tried: it costs one
                    // evaluation where a rejection would cost another
                    // elimination and factorisation (on ladybug, with camera
                    // 1 held, 69 iterations and 69 solves instead of 73 and
                    // 76). A NaN ratio (a non-finite Δ₂) is not kept either.
                    if 2.0 * ratio <= ACCELERATION_LIMIT {
                        solver.keep_acceleration();
                    }
                    let cand = solver.candidate(1.0);
                    seconds.update += t.elapsed().as_secs_f64();
                    (cand, predicted)
                }
                Trial::Step {
                    cost, predicted, ..
                } => (cost, predicted),
                Trial::Indefinite => (f64::INFINITY, 0.0),
            };
            let valid = cand.is_finite();
            // The paper accepts Ẽ ≤ E (step 5 rejects only Ẽ > E); the
            // default asks for a strict decrease.
            let accepted = valid && if paper { cand <= cost } else { cand < cost };
            history.push(record(
                iterations + usize::from(accepted),
                valid.then_some(cand),
                lambda,
                step,
                accepted,
                &start,
            ));
            let go_on = callback(history.last().unwrap());
            if accepted {
                if paper {
                    lambda /= 10.0;
                } else {
                    // Nielsen: ρ = actual / predicted decrease of the
                    // (unaccelerated) model.
                    let rho = if predicted > 0.0 {
                        (cost - cand) / predicted
                    } else {
                        1.0
                    };
                    lambda *= (1.0 - (2.0 * rho - 1.0).powi(3)).max(1.0 / 3.0);
                    nu = 2.0;
                }
                if !go_on {
                    solver.accept();
                    iterations += 1;
                    cost = cand;
                    break 'outer interrupted(iterations);
                }
                break cand;
            }
            if !go_on {
                break 'outer interrupted(iterations);
            }
            if paper {
                lambda *= 10.0;
            } else {
                lambda *= nu;
                nu *= 2.0;
            }
        };
        solver.accept();
        iterations += 1;
        let change = cost - new_cost;
        let old_cost = cost;
        cost = new_cost;
        if paper {
            // |Ẽ − E| ≤ δ, both in units of E.
            let value = big_e(change.abs(), f0);
            if value <= delta_e {
                break Termination {
                    reason: "converged".into(),
                    value,
                    threshold: delta_e,
                };
            }
        } else {
            let value = change.abs() / old_cost.max(f64::MIN_POSITIVE);
            if value <= options.function_tolerance {
                break Termination {
                    reason: "function_tolerance".into(),
                    value,
                    threshold: options.function_tolerance,
                };
            }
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
        linear_solver: solver.rcs.name(),
    })
}

/// E of Eq. 4 (Σρ²/f0²) from the cost ½Σρ² in px².
fn big_e(cost: f64, f0: f64) -> f64 {
    2.0 * cost / (f0 * f0)
}

/// e = f0·sqrt(E/dof) with E = Σρ²/f0² (Eqs. 4, 33), from the cost ½Σρ²
/// in px²; NaN without redundancy.
fn e_of(cost: f64, dof: i64) -> f64 {
    if dof > 0 {
        (2.0 * cost / dof as f64).sqrt()
    } else {
        f64::NAN
    }
}

fn interrupted(iterations: usize) -> Termination {
    Termination {
        reason: "interrupted".into(),
        value: iterations as f64,
        threshold: 0.0,
    }
}
