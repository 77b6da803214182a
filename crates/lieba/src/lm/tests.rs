//! The minimizer's contract: accepted trials never raise the cost, the
//! callback and the limits stop it where they say, and the caller's frame
//! comes back.

use super::*;
use crate::camera::BalCamera;
use crate::error::Error;
use crate::options::{GaugeAxis, Strategy};
use crate::paper::synthetic::{synthetic_bal, SyntheticOptions};

fn ring(noise_px: f64) -> Problem<BalCamera> {
    let o = SyntheticOptions {
        cameras: 8,
        points: 300,
        views: 3,
        noise_px,
        seed: 7,
    };
    synthetic_bal(&o).unwrap().0
}

fn options(strategy: Strategy) -> Options {
    Options {
        strategy,
        threads: 1,
        ..Options::default()
    }
}

#[test]
fn accepted_trials_never_raise_the_cost_and_rejections_raise_the_damping() {
    for strategy in [Strategy::Paper, Strategy::Default] {
        let mut p = ring(1.0);
        let s = solve(&mut p, &options(strategy)).unwrap();
        assert!(s.final_cost_px2 < s.initial_cost_px2);
        let mut best = s.history[0].cost_px2.unwrap();
        for w in s.history.windows(2) {
            let (before, trial) = (&w[0], &w[1]);
            if trial.accepted {
                let c = trial.cost_px2.unwrap();
                assert!(c <= best, "{strategy}: accepted {c} above {best}");
                best = c;
                assert_eq!(trial.iteration, before.iteration + 1);
            } else {
                assert_eq!(trial.iteration, before.iteration);
            }
            if !before.accepted {
                assert!(trial.damping > before.damping, "{strategy}");
            }
        }
        assert_eq!(s.final_cost_px2, best);
        assert_eq!(s.linear_solves + 1, s.history.len());
        let stop = match strategy {
            Strategy::Paper => "converged",
            Strategy::Default => "function_tolerance",
        };
        assert_eq!(s.termination.reason(), stop);
        assert!(s.termination.value() <= s.termination.threshold());
    }
}

#[test]
fn a_callback_stops_at_the_trial_it_is_shown() {
    for stop_after in [0, 1, 2] {
        let mut p = ring(1.0);
        let mut seen = 0;
        let s = solve_with_callback(&mut p, &options(Strategy::Default), |_| {
            seen += 1;
            seen <= stop_after
        })
        .unwrap();
        assert_eq!(s.history.len(), stop_after + 1);
        assert!(matches!(s.termination, Termination::Interrupted { .. }));
        // The problem holds the best state reached, in the caller's frame.
        let cost = 0.5 * p.sum_squared_residuals().unwrap();
        assert!((cost - s.final_cost_px2).abs() <= 1e-9 * cost);
    }
}

#[test]
fn max_iterations_bounds_the_accepted_steps() {
    let mut p = ring(1.0);
    let o = Options {
        max_iterations: 2,
        ..options(Strategy::Paper)
    };
    let s = solve(&mut p, &o).unwrap();
    assert_eq!(s.iterations, 2);
    assert_eq!(
        s.termination,
        Termination::MaxIterations {
            iterations: 2,
            max: 2
        }
    );
}

#[test]
fn a_problem_at_its_minimum_comes_back_where_it_was_in_every_gauge() {
    for axis in [GaugeAxis::None, GaugeAxis::X, GaugeAxis::Z] {
        let mut p = ring(0.0);
        // Noise-free observations of the initial state: it is the minimum.
        let truth = p.clone();
        let obs: Vec<_> = p.observations().to_vec();
        let mut exact = Vec::with_capacity(obs.len());
        for o in &obs {
            let xy = p.cameras[o.camera as usize]
                .project(&p.points[o.point as usize])
                .unwrap();
            exact.push(crate::problem::Observation { xy, ..*o });
        }
        p = Problem::new(truth.cameras.clone(), truth.points.clone(), exact).unwrap();
        let o = Options {
            gauge_axis: axis,
            ..options(Strategy::Default)
        };
        let s = solve(&mut p, &o).unwrap();
        assert!(s.final_cost_px2 <= 1e-20, "{axis}: {}", s.final_cost_px2);
        for (a, b) in p.points.iter().zip(&truth.points) {
            for k in 0..3 {
                assert!((a[k] - b[k]).abs() <= 1e-9 * (1.0 + b[k].abs()), "{axis}");
            }
        }
    }
}

/// `ring(0.0)` with observations replaced by the exact projections of the
/// initial state: its cost is 0.
fn exact_ring() -> Problem<BalCamera> {
    let p = ring(0.0);
    let exact = p
        .observations()
        .iter()
        .map(|o| crate::problem::Observation {
            xy: p.cameras[o.camera as usize]
                .project(&p.points[o.point as usize])
                .unwrap(),
            ..*o
        })
        .collect();
    Problem::new(p.cameras.clone(), p.points.clone(), exact).unwrap()
}

#[test]
fn a_solve_that_finds_no_step_says_so() {
    let mut p = exact_ring();
    let o = Options {
        gauge_axis: GaugeAxis::None,
        ..options(Strategy::Default)
    };
    let s = solve(&mut p, &o).unwrap();
    assert_eq!(s.initial_cost_px2, 0.0);
    assert!(matches!(s.termination, Termination::DampingLimit { .. }));
    assert_eq!(s.iterations, 0);
    assert!(s.warnings()[0].starts_with("no step lowered the cost"));
    assert_eq!(s.final_rms_px, 0.0);
    // A solve that did move says nothing.
    let s = solve(&mut ring(1.0), &options(Strategy::Default)).unwrap();
    assert!(s.warnings().is_empty());
    let n = s.num_observations as f64;
    assert!((s.final_rms_px - (2.0 * s.final_cost_px2 / n).sqrt()).abs() < 1e-12);
}

#[test]
fn non_finite_or_empty_problems_are_refused() {
    // A camera parameter that is NaN, an observation far beyond f64's
    // squares: no cost to minimise, and the error names the observation.
    let mut p = exact_ring();
    let mut params = p.cameras[2].to_params();
    params[6] = f64::NAN;
    p.cameras[2] = BalCamera::from_params(&params);
    match solve(&mut p, &options(Strategy::Default)) {
        Err(Error::NonFiniteResidual { camera: 2, .. }) => {}
        other => panic!("{other:?}"),
    }
    let p = exact_ring();
    let mut obs = p.observations().to_vec();
    obs[5].xy = [1e300, 1e300];
    let mut p = Problem::new(p.cameras.clone(), p.points.clone(), obs.clone()).unwrap();
    match solve(&mut p, &options(Strategy::Paper)) {
        Err(Error::NonFiniteResidual { camera, point }) => {
            assert_eq!(
                (camera, point),
                (obs[5].camera as usize, obs[5].point as usize)
            )
        }
        other => panic!("{other:?}"),
    }
    // Everything held constant: nothing to solve.
    let mut p = exact_ring();
    for c in 0..p.num_cameras() {
        for k in 0..9 {
            p.fix(c, k).unwrap();
        }
    }
    for a in 0..p.num_points() {
        p.fix_point(a).unwrap();
    }
    match solve(&mut p, &options(Strategy::Default)) {
        Err(Error::NothingToSolve { unknowns: 0, .. }) => {}
        other => panic!("{other:?}"),
    }
}
