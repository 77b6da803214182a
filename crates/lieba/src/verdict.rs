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
//!   reached before the rule was met (no step accepted at all is a plain
//!   warning: a converged input ends so too);
//! - **the fit**: the final RMS reprojection error beyond [`NOISE_LIMIT_PX`]
//!   without a robust loss (with one, outliers are expected): no
//!   detector's noise is that large, so the model does not explain its
//!   observations;
//! - **the geometry**: focal lengths that fell below [`COLLAPSE`] of their
//!   start or changed sign, and points that receded to more than
//!   [`RECEDED_SPREADS`] camera spreads from the cameras, [`RECEDED_GROWTH`]
//!   times farther than they started (more than [`RECEDED_SHARE`] of the
//!   points; fewer are a plain warning).
//!
//! Each is a warning in the summary and the JSON; the CLI exits with status
//! 3 when there is one (docs/cli.md, "Exit status and honest stops").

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
/// Receded points beyond this share of all are a degenerate solution (a
/// doubt); fewer are points of their own with too little parallax, said in
/// a warning (ladybug 49-7776 has 12 of 7766, as with Ceres).
pub const RECEDED_SHARE: f64 = 0.01;

/// Adds to `summary` the doubts that it shows alone (the stop and the fit)
/// and, given the state before the solve, those of the geometry.
pub(crate) fn judge<C: CameraModel>(summary: &mut Summary, before: &Before, problem: &Problem<C>) {
    notes_of_summary(summary)
        .into_iter()
        .for_each(|n| summary.note(n));
    let mut doubts = of_summary(summary);
    doubts.extend(of_focal(&before.focal, &problem.cameras));
    match of_points(before, problem) {
        Some((text, true)) => doubts.push(text),
        Some((text, false)) => summary.note(text),
        None => {}
    }
    doubts.into_iter().for_each(|d| summary.doubt(d));
}

/// As [`judge`] where only the cameras are at hand (a distributed solve's
/// driver: the points are the shards').
pub(crate) fn judge_cameras<C: CameraModel>(
    summary: &mut Summary,
    focal: &[Option<f64>],
    cameras: &[C],
) {
    notes_of_summary(summary)
        .into_iter()
        .for_each(|n| summary.note(n));
    let mut doubts = of_summary(summary);
    doubts.extend(of_focal(focal, cameras));
    doubts.into_iter().for_each(|d| summary.doubt(d));
}

/// Each camera's smallest focal length (`None` for a model without).
pub(crate) fn focal_lengths<C: CameraModel>(cameras: &[C]) -> Vec<Option<f64>> {
    cameras.iter().map(|c| c.focal_px()).collect()
}

/// Warnings of the stop that are not doubts: no step found at all is
/// stuck or already at its minimum to rounding (re-solving a converged
/// result ends so); a stuck state far from a fit is doubted by the fit.
fn notes_of_summary(s: &Summary) -> Vec<String> {
    match s.termination {
        Termination::DampingLimit { damping, .. } if s.iterations == 0 => vec![format!(
            "no step lowered the cost: the damping reached {damping:.1e} before any \
             step was accepted, so the result is the initial state (the problem is \
             stuck: look for huge or degenerate values, or it is already at its \
             minimum to rounding)"
        )],
        _ => Vec::new(),
    }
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
        _ => {}
    }
    // An evaluation alone (max_iterations 0) says nothing of a fit; with a
    // robust loss outliers are expected, so the raw RMS is no measure of it.
    let evaluation = matches!(s.termination, Termination::MaxIterations { max: 0, .. });
    let (fit, initial) = (s.final_rms_px, s.initial_rms_px);
    if !evaluation && s.loss.is_trivial() && (fit > NOISE_LIMIT_PX || fit.is_nan()) {
        out.push(format!(
            "the final RMS reprojection error is {fit:.4e} px (from {initial:.4e} px): far beyond pixel \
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

/// Points that receded towards infinity, and whether they are so many
/// that the result is doubted.
fn of_points<C: CameraModel>(before: &Before, problem: &Problem<C>) -> Option<(String, bool)> {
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
            let many = receded as f64 > RECEDED_SHARE * after.len() as f64;
            return Some((
                format!(
                    "{receded} of the {} receded towards infinity: more than \
                     {RECEDED_SPREADS} camera spreads from the cameras and over \
                     {RECEDED_GROWTH} times farther than at the start (the farthest {:.3e} \
                     spreads, from {:.3e}); their depth is not determined by the \
                     observations{}",
                    crate::words::counted(problem.num_points(), "point"),
                    farthest.0,
                    farthest.1,
                    if many {
                        ""
                    } else {
                        " (too few, under 1 % of the points, to doubt the result)"
                    }
                ),
                many,
            ));
        }
    }
    None
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::camera::BalCamera;
    use crate::problem::Observation;

    /// Two BAL cameras a unit apart (spread 0.5) seeing every point.
    fn problem(points: Vec<[f64; 3]>) -> Problem<BalCamera> {
        let camera =
            |x: f64| BalCamera::from_params(&[0.0, 0.0, 0.0, -x, 0.0, 0.0, 500.0, 0.0, 0.0]);
        let observations = (0..points.len() as u32)
            .flat_map(|p| {
                (0..2).map(move |c| Observation {
                    camera: c,
                    point: p,
                    xy: [0.0, 0.0],
                })
            })
            .collect();
        Problem::new(vec![camera(0.0), camera(1.0)], points, observations).unwrap()
    }

    #[test]
    fn a_few_receding_points_are_a_warning_and_many_a_doubt() {
        let start: Vec<[f64; 3]> = (0..200).map(|i| [i as f64 * 0.01, 0.0, -10.0]).collect();
        let before = Before::of(&problem(start.clone()));
        assert!(of_points(&before, &problem(start.clone())).is_none());
        let mut few = start.clone();
        few[3][2] = -1e9;
        let (text, doubt) = of_points(&before, &problem(few)).unwrap();
        assert!(!doubt, "{text}");
        assert!(text.starts_with("1 of the 200 points receded"), "{text}");
        let mut many = start.clone();
        many.iter_mut().take(5).for_each(|x| x[2] = -1e9);
        assert!(of_points(&before, &problem(many)).unwrap().1);
        // Far from the start and farther still is not receding.
        let far: Vec<[f64; 3]> = start.iter().map(|x| [x[0], x[1], -1e5]).collect();
        let before = Before::of(&problem(far.clone()));
        let farther: Vec<[f64; 3]> = far.iter().map(|x| [x[0], x[1], -5e6]).collect();
        assert!(of_points(&before, &problem(farther)).is_none());
    }

    #[test]
    fn a_focal_length_through_zero_or_below_a_thousandth_collapses() {
        let cams =
            |f: f64| vec![BalCamera::from_params(&[0.0, 0.0, 0.0, 0.0, 0.0, 0.0, f, 0.0, 0.0]); 3];
        let before = focal_lengths(&cams(500.0));
        assert!(of_focal(&before, &cams(400.0)).is_empty());
        assert!(of_focal(&before, &cams(0.4))[0].starts_with("3 of the 3 cameras collapsed"));
        assert_eq!(of_focal(&before, &cams(-500.0)).len(), 1);
        assert_eq!(of_focal(&before, &cams(f64::NAN)).len(), 1);
    }
}
