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

/// A ring whose point 0 is seen along rays that diverge a little, as if
/// it were beyond infinity: its cost falls for as long as it recedes, as
/// that of ladybug's distant points does.
fn ring_with_a_receding_point() -> Problem<BalCamera> {
    let mut p = ring(0.5);
    let obs: Vec<usize> = (0..p.observations.len())
        .filter(|&i| p.observations[i].point == 0)
        .collect();
    let centre = |p: &Problem<BalCamera>, c: usize| {
        let cam = &p.cameras[c];
        [0, 1, 2].map(|k| -(0..3).map(|j| cam.r[j][k] * cam.t[j]).sum::<f64>())
    };
    let (mut axis, mut mean) = ([0.0; 3], [0.0; 3]);
    for &i in &obs {
        let c = p.observations[i].camera as usize;
        let centre = centre(&p, c);
        for k in 0..3 {
            // A BAL camera looks down −z: its axis in the world is −Rᵀe_z.
            axis[k] -= p.cameras[c].r[2][k];
            mean[k] += centre[k] / obs.len() as f64;
        }
    }
    for &i in &obs {
        let c = p.observations[i].camera as usize;
        let centre = centre(&p, c);
        let far = [0, 1, 2].map(|k| centre[k] + 1e9 * (axis[k] + 1e-3 * (centre[k] - mean[k])));
        p.observations[i].xy = p.cameras[c].project(&far).expect("in front");
    }
    p
}

#[test]
fn longer_steps_follow_a_receding_point_and_never_raise_the_cost() {
    let run = |extrapolate: bool| {
        let mut p = ring_with_a_receding_point();
        // Only point 0 is free: the cameras and the other points are held.
        p.fixed.fill((1 << BalCamera::DIM) - 1);
        p.fixed_points.fill(true);
        p.fixed_points[0] = false;
        let o = Options {
            step_extrapolation: extrapolate,
            max_iterations: 15,
            ..options(Strategy::Default)
        };
        let s = solve(&mut p, &o).unwrap();
        // The state kept is the one whose cost was recorded.
        let cost = 0.5 * p.sum_squared_residuals().unwrap();
        assert!((cost - s.final_cost_px2).abs() <= 1e-12 * cost);
        s
    };
    let (on, off) = (run(true), run(false));
    let accepted = |s: &Summary| -> Vec<f64> {
        s.history
            .iter()
            .filter(|t| t.accepted)
            .map(|t| t.cost_px2.unwrap())
            .collect()
    };
    let (costs_on, costs_off) = (accepted(&on), accepted(&off));
    for costs in [&costs_on, &costs_off] {
        assert!(costs.windows(2).all(|w| w[1] <= w[0]));
    }
    // Damped steps let the point creep (each about 1.2× the last); longer
    // ones reach within 5 iterations (costs_on[5]) the cost that 15 damped
    // ones reach.
    let reached = costs_on.iter().position(|&c| c <= off.final_cost_px2);
    assert!(
        reached.is_some_and(|i| i <= 5),
        "{costs_on:?} against {costs_off:?}"
    );
    assert!(on.final_cost_px2 < off.final_cost_px2);
}

#[test]
fn fruitless_extrapolation_waits_longer_each_time_in_a_row() {
    let mut x = strategy::Extrapolation::new(true);
    assert!(!x.tries(1.0), "the first step has nothing to grow from");
    let mut chances = Vec::new();
    let mut norm = 1.0;
    for _ in 0..40 {
        norm *= 2.0;
        let t = x.tries(norm);
        if t {
            x.found(false);
        }
        chances.push(t);
    }
    let tried: Vec<usize> = (0..40).filter(|&i| chances[i]).collect();
    // Waits of 0, 1, 3, 7, 15 chances between the tries.
    assert_eq!(tried, [0, 1, 3, 7, 15, 31]);
    // A step that shrank is no chance; a success ends the waiting.
    assert!(!x.tries(norm / 2.0));
    x.found(true);
    assert!(x.tries(norm));
    x.found(false);
    assert!(x.tries(2.0 * norm), "the first fruitless try makes no wait");
    let mut y = strategy::Extrapolation::new(false);
    assert!(!y.tries(1.0) && !y.tries(2.0));
    // The paper's rule never extrapolates.
    let paper = strategy::rule(&options(Strategy::Paper), 100);
    assert!(!paper.extrapolates());
    assert!(strategy::rule(&options(Strategy::Default), 100).extrapolates());
}
