//! Whether a finished solve can be trusted: the doubts that a summary
//! carries besides its termination (`Summary::doubts`), each with the
//! quantity that tripped it.
//!
//! A stopping rule says only that the cost stopped falling. Hostile but
//! legal inputs stop so too: focal lengths of 1e-12 px stop after one step
//! with e unchanged at 140 px, observations all at (0, 0) drive the focal
//! lengths to 1e-152, observations in micro-pixels end at e = 1.5e7 px.
//! These checks look at what was reached:
//!
//! - **the stop**: `max_iterations` (other than 0, the evaluation alone)
//!   reached before the rule was met, or no step accepted at all;
//! - **the fit**: the final RMS reprojection error beyond [`NOISE_LIMIT_PX`]
//!   (with a robust loss, the loss's own RMS, √(2·cost/n)): no detector's
//!   noise is that large, so the model does not explain its observations;
//! - **the geometry**: focal lengths that fell below [`COLLAPSE`] of their
//!   start or changed sign, and points that receded to more than
//!   [`RECEDED_SPREADS`] camera spreads from the cameras, [`RECEDED_GROWTH`]
//!   times farther than they started.
//!
//! Each is a warning in the summary and the JSON; the CLI exits with status
//! 3 when there is one (README, "Exit status").

use crate::camera::CameraModel;
use crate::problem::Problem;
use crate::summary::{Summary, Termination};

/// The RMS reprojection error (px) beyond which a fit is not pixel noise.
pub const NOISE_LIMIT_PX: f64 = 10.0;
/// A focal length below this fraction of its start has collapsed.
pub const COLLAPSE: f64 = 1e-3;
/// A point this many camera spreads from the cameras' centroid is far ...
pub const RECEDED_SPREADS: f64 = 1e3;
/// ... and has receded if it is this many times farther than it started.
pub const RECEDED_GROWTH: f64 = 1e2;

/// Adds to `summary` the doubts that it shows alone (the stop and the fit)
/// and, given the state before the solve, those of the geometry.
pub(crate) fn judge<C: CameraModel>(summary: &mut Summary, before: &Before, problem: &Problem<C>) {
    let mut doubts = of_summary(summary);
    doubts.extend(of_focal(&before.focal, &problem.cameras));
    doubts.extend(of_points(before, problem));
    doubts.into_iter().for_each(|d| summary.doubt(d));
}

/// As [`judge`] where only the cameras are at hand (a distributed solve's
/// driver: the points are the shards').
pub(crate) fn judge_cameras<C: CameraModel>(
    summary: &mut Summary,
    focal: &[Option<f64>],
    cameras: &[C],
) {
    let mut doubts = of_summary(summary);
    doubts.extend(of_focal(focal, cameras));
    doubts.into_iter().for_each(|d| summary.doubt(d));
}

/// Each camera's smallest focal length (`None` for a model without).
pub(crate) fn focal_lengths<C: CameraModel>(cameras: &[C]) -> Vec<Option<f64>> {
    cameras.iter().map(|c| c.focal_px()).collect()
}

/// The doubts that the summary alone shows: the stop and the fit.
pub(crate) fn of_summary(s: &Summary) -> Vec<String> {
    let mut out = Vec::new();
    match s.termination {
        // A limit of 0 asks for the evaluation alone (the cost, the
        // covariance at the given values): nothing to doubt.
        Termination::MaxIterations { iterations, max } if max > 0 => {
            let accepted: Vec<f64> = s
                .history
                .iter()
                .filter(|r| r.accepted || r.iteration == 0)
                .filter_map(|r| r.cost_px2)
                .collect();
            let last = match accepted.as_slice() {
                [.., a, b] if *b > 0.0 => format!(
                    "; the last step changed the cost by {:.3e} of it",
                    (a - b).abs() / b
                ),
                _ => String::new(),
            };
            out.push(format!(
                "stopped at max_iterations ({}) before the stopping rule was met \
                 ({} {:e}){last}: the result may not be a minimum (raise --max-iterations)",
                crate::words::counted(iterations, "accepted step"),
                s.stop_measure,
                s.stop_threshold
            ));
        }
        Termination::DampingLimit { damping, .. } if s.iterations == 0 => out.push(format!(
            "no step lowered the cost: the damping reached {damping:.1e} before any \
             step was accepted, so the result is the initial state (the problem is \
             stuck: look for huge or degenerate values, or it is already at its \
             minimum to rounding)"
        )),
        _ => {}
    }
    let n = s.num_observations.max(1) as f64;
    let (fit, initial, what) = if s.loss.is_trivial() {
        (s.final_rms_px, s.initial_rms_px, "RMS reprojection error")
    } else {
        (
            (2.0 * s.final_cost_px2 / n).sqrt(),
            (2.0 * s.initial_cost_px2 / n).sqrt(),
            "RMS of the robust loss, √(2·cost/n),",
        )
    };
    if fit > NOISE_LIMIT_PX || fit.is_nan() {
        out.push(format!(
            "the final {what} is {fit:.4e} px (from {initial:.4e} px): far beyond pixel \
             noise (the limit of this check is {NOISE_LIMIT_PX} px), so the model does not \
             explain its observations (wrong units or camera model, bad initial values, \
             outliers: a robust loss such as --loss huber:2 bounds them)"
        ));
    }
    out
}

/// What the geometric checks compare the result with, taken before the
/// solve.
pub(crate) struct Before {
    /// Each camera's smallest focal length (`None` for a model without).
    focal: Vec<Option<f64>>,
    /// Each point's distance from the cameras' centroid in camera spreads;
    /// empty when the cameras have no spread (one camera, one centre).
    reach: Vec<f32>,
}

impl Before {
    pub(crate) fn of<C: CameraModel>(problem: &Problem<C>) -> Before {
        Before {
            focal: focal_lengths(&problem.cameras),
            reach: reach(problem),
        }
    }
}

/// Each point's distance from the cameras' centroid over the RMS distance
/// of the cameras from it (empty without spread).
fn reach<C: CameraModel>(problem: &Problem<C>) -> Vec<f32> {
    let centres: Vec<[f64; 3]> = problem.cameras.iter().map(|c| c.centre()).collect();
    let m = centres.len().max(1) as f64;
    let mut g = [0.0; 3];
    for c in &centres {
        (0..3).for_each(|k| g[k] += c[k] / m);
    }
    let dist = |x: &[f64; 3]| {
        ((x[0] - g[0]).powi(2) + (x[1] - g[1]).powi(2) + (x[2] - g[2]).powi(2)).sqrt()
    };
    let spread = (centres.iter().map(|c| dist(c).powi(2)).sum::<f64>() / m).sqrt();
    if centres.len() < 2 || !(spread > 0.0) || !spread.is_finite() {
        return Vec::new();
    }
    problem
        .points
        .iter()
        .map(|x| (dist(x) / spread) as f32)
        .collect()
}

/// Focal lengths that collapsed (from `before`'s to the cameras').
fn of_focal<C: CameraModel>(before: &[Option<f64>], cameras: &[C]) -> Vec<String> {
    let mut out = Vec::new();
    let mut collapsed = 0;
    let mut worst: Option<(f64, f64)> = None;
    for (c, f0) in cameras.iter().zip(before) {
        let (Some(f0), Some(f)) = (*f0, c.focal_px()) else {
            continue;
        };
        if f0 > 0.0 && !(f > COLLAPSE * f0) {
            collapsed += 1;
            if worst.is_none_or(|(w, _)| f.abs() < w.abs()) {
                worst = Some((f, f0));
            }
        }
    }
    if let Some((f, f0)) = worst {
        out.push(format!(
            "{} of the {} collapsed: focal lengths fell below {COLLAPSE} of their start \
             or changed sign (the worst {f:.4e} from {f0:.4e}), a degenerate solution \
             (observations that do not constrain the cameras, or wrong initial values)",
            collapsed,
            crate::words::counted(cameras.len(), "camera")
        ));
    }
    out
}

/// Points that receded towards infinity.
fn of_points<C: CameraModel>(before: &Before, problem: &Problem<C>) -> Option<String> {
    let after = reach(problem);
    if !after.is_empty() && after.len() == before.reach.len() {
        let mut receded = 0;
        let mut farthest = (0.0f32, 0.0f32);
        for (&a, &b) in after.iter().zip(&before.reach) {
            let far = !(a <= RECEDED_SPREADS as f32);
            if far && !(a <= RECEDED_GROWTH as f32 * b.max(1.0)) {
                receded += 1;
                if !(a <= farthest.0) {
                    farthest = (a, b);
                }
            }
        }
        if receded > 0 {
            return Some(format!(
                "{receded} of the {} receded towards infinity: more than {RECEDED_SPREADS} \
                 camera spreads from the cameras and over {RECEDED_GROWTH} times farther \
                 than at the start (the farthest {:.3e} spreads, from {:.3e}); their depth \
                 is not determined by the observations",
                crate::words::counted(problem.num_points(), "point"),
                farthest.0,
                farthest.1
            ));
        }
    }
    None
}
