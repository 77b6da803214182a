//! The distributed solve over in-process shards equals the solve on one
//! machine: the same stop and iteration count exactly, the final cost to
//! 1e-9 relative, the same cameras and points to the order of the sums.

use lieba::distributed::{self, Shard, Transport};
use lieba::paper::synthetic::{synthetic_bal, SyntheticOptions};
use lieba::{GaugeAxis, GaugeParams, LinearSolver, Options, Problem, Strategy, Summary};
use std::path::{Path, PathBuf};

/// The shards in this process, asked in turn.
struct InProcess(Vec<Shard>);

impl Transport for InProcess {
    fn call(&mut self, request: &[f64]) -> Result<Vec<Vec<f64>>, String> {
        Ok(self.0.iter_mut().map(|s| s.handle(request)).collect())
    }
}

fn data(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../data")
        .join(name)
}

fn dinosaur() -> Problem<lieba::KanataniCamera> {
    let tracks = lieba::io::read_tracks(&data("viff.xy")).unwrap();
    let ps = lieba::io::read_projections(&data("dino_Ps.mat")).unwrap();
    lieba::init::from_vgg(&tracks, &ps, 600.0).unwrap().problem
}

fn synthetic() -> Problem<lieba::BalCamera> {
    let o = SyntheticOptions {
        cameras: 24,
        points: 1500,
        views: 4,
        noise_px: 1.0,
        seed: 11,
    };
    synthetic_bal(&o).unwrap().0
}

/// The single-machine solve and the distributed one over `count` shards of
/// the same problem; returns both summaries and the largest difference of
/// the points.
fn both<C: GaugeParams>(
    problem: &Problem<C>,
    count: usize,
    options: &Options,
) -> (Summary, Summary, f64) {
    let mut single = problem.clone();
    let s1 = lieba::solve(&mut single, options).unwrap();
    let shards = distributed::split(problem, count)
        .unwrap()
        .iter()
        .map(|part| Shard::from_part(&C::wire_model(), part, options).unwrap())
        .collect();
    let mut transport = InProcess(shards);
    let d = distributed::solve::<C>(&mut transport, options, |_| true).unwrap();
    assert_eq!(d.shards, count);
    let mut worst: f64 = 0.0;
    for shard in &transport.0 {
        let (ids, xs) = shard.points();
        for (&i, x) in ids.iter().zip(xs) {
            let y = single.points[i as usize];
            for k in 0..3 {
                worst = worst.max((x[k] - y[k]).abs() / y[k].abs().max(1.0));
            }
        }
    }
    (s1, d.summary, worst)
}

fn assert_same(s1: &Summary, s2: &Summary, what: &str) {
    assert_eq!(s1.iterations, s2.iterations, "{what}: iterations");
    // The same stop; its measured change is a difference of costs, equal
    // only to the order of the sums.
    assert_eq!(
        std::mem::discriminant(&s1.termination),
        std::mem::discriminant(&s2.termination),
        "{what}: stop {:?} vs {:?}",
        s1.termination,
        s2.termination
    );
    let rel = (s1.final_cost_px2 - s2.final_cost_px2).abs() / s1.final_cost_px2;
    assert!(
        rel <= 1e-9,
        "{what}: final cost {} vs {} ({rel:e})",
        s1.final_cost_px2,
        s2.final_cost_px2
    );
    assert_eq!(s1.num_unknowns, s2.num_unknowns, "{what}: unknowns");
    assert_eq!(
        s1.num_observations, s2.num_observations,
        "{what}: observations"
    );
}

#[test]
fn the_paper_run_on_the_dinosaur_is_the_same_over_1_2_and_4_shards() {
    let problem = dinosaur();
    let options = Options {
        strategy: Strategy::Paper,
        gauge_axis: GaugeAxis::Y,
        threads: 2,
        ..Options::default()
    };
    for count in [1, 2, 4] {
        let (s1, s2, dx) = both(&problem, count, &options);
        assert_same(&s1, &s2, &format!("dinosaur, {count} shards"));
        assert_eq!(s1.iterations, 149);
        assert!(dx < 1e-6, "{count} shards: points differ by {dx:e}");
    }
}

#[test]
fn the_default_strategy_with_each_linear_solver_is_the_same_over_shards() {
    let problem = synthetic();
    for solver in [
        LinearSolver::Dense,
        LinearSolver::Sparse,
        LinearSolver::Iterative,
    ] {
        let options = Options {
            linear_solver: solver,
            threads: 2,
            ..Options::default()
        };
        for count in [1, 2, 4] {
            let (s1, s2, dx) = both(&problem, count, &options);
            assert_same(&s1, &s2, &format!("synthetic, {solver:?}, {count} shards"));
            assert!(
                dx < 1e-6,
                "{solver:?}, {count} shards: points differ by {dx:e}"
            );
        }
    }
}

#[test]
fn shards_read_their_part_of_a_bal_file_themselves() {
    let problem = synthetic();
    let dir = std::env::temp_dir().join(format!("lieba-distributed-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("synthetic.bal");
    lieba::io::write_bal(&path, &problem).unwrap();
    let (read, _) = lieba::io::read_bal(&path).unwrap();
    let options = Options {
        threads: 1,
        ..Options::default()
    };
    let mut single = read.clone();
    let s1 = lieba::solve(&mut single, &options).unwrap();
    for count in [1, 2, 4] {
        let mut points = 0;
        let shards: Vec<Shard> = (0..count)
            .map(|k| {
                let (s, warnings) = Shard::from_bal(&path, k, count, &options).unwrap();
                assert!(warnings.is_empty(), "{warnings:?}");
                points += s.counts().0;
                s
            })
            .collect();
        assert_eq!(points, read.num_points(), "every point in one shard");
        let mut transport = InProcess(shards);
        let d = distributed::solve::<lieba::BalCamera>(&mut transport, &options, |_| true).unwrap();
        assert_same(&s1, &d.summary, &format!("BAL file, {count} shards"));
        assert!(d.bytes_sent > 0 && d.bytes_received > 0);
    }
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn a_shard_that_replies_with_an_error_ends_the_solve_with_it() {
    struct Failing(Vec<Shard>, usize);
    impl Transport for Failing {
        fn call(&mut self, request: &[f64]) -> Result<Vec<Vec<f64>>, String> {
            self.1 += 1;
            if self.1 == 5 {
                return Err("shard 1 is gone".into());
            }
            Ok(self.0.iter_mut().map(|s| s.handle(request)).collect())
        }
    }
    let problem = synthetic();
    let options = Options {
        threads: 1,
        ..Options::default()
    };
    let shards = distributed::split(&problem, 2)
        .unwrap()
        .iter()
        .map(|part| Shard::from_part("bal", part, &options).unwrap())
        .collect();
    let mut t = Failing(shards, 0);
    let e = distributed::solve::<lieba::BalCamera>(&mut t, &options, |_| true)
        .err()
        .expect("the failure ends the solve");
    assert!(e.to_string().contains("shard 1 is gone"), "{e}");
}

#[test]
fn a_colmap_model_with_a_shared_camera_is_the_same_over_shards_and_written_back() {
    let path = data("colmap-maupertuis");
    let options = Options {
        threads: 1,
        ..Options::default()
    };
    let format = lieba::io::Format::guess_input(&path).unwrap();
    let (mut scene, _) = lieba::io::read_scene(&path, format).unwrap();
    struct Plain<'a>(&'a Options);
    impl lieba::refine::SolveColmap for Plain<'_> {
        fn solve(
            &mut self,
            problem: &mut dyn lieba::refine::AnyProblem,
            _: &[String],
            _: &[String],
        ) -> lieba::Result<Summary> {
            problem.solve(self.0, &mut |_| true)
        }
    }
    let (s1, _) = lieba::refine::refine_scene(&mut scene, &options, &mut Plain(&options)).unwrap();
    let dir = std::env::temp_dir().join(format!("lieba-distributed-colmap-{}", std::process::id()));
    // 4 images: no point's lowest image is the last, so 3 shards at most.
    for count in [1, 2, 3] {
        let shards: Vec<Shard> = (0..count)
            .map(|k| Shard::from_colmap(&path, k, count, &options).unwrap().0)
            .collect();
        let model = shards[0].model();
        assert_eq!(model, "colmap:SIMPLE_PINHOLE");
        let mut transport = InProcess(shards);
        let d = distributed::solve_model(&model, &mut transport, &options, &mut |_| true).unwrap();
        assert_same(&s1, &d.summary, &format!("COLMAP model, {count} shards"));
        let (mut ids, mut points) = (Vec::new(), Vec::new());
        for shard in &transport.0 {
            let (i, x) = shard.points();
            ids.extend_from_slice(i);
            points.extend_from_slice(x);
        }
        let wire: Vec<f64> = d.cameras.concat();
        let out = dir.join(format!("shards-{count}"));
        distributed::output::write_colmap(&path, &out, &options, &wire, &ids, &points).unwrap();
        let (back, _) = lieba::io::read_scene(&out, format).unwrap();
        assert_eq!(back.points.len(), scene.points.len());
        for (a, b) in back.points.iter().zip(&scene.points) {
            assert_eq!(a.id, b.id);
            for k in 0..3 {
                assert!(
                    (a.xyz[k] - b.xyz[k]).abs() <= 1e-9 * b.xyz[k].abs().max(1.0),
                    "{count} shards: point {}",
                    a.id
                );
            }
        }
        for (a, b) in back.images.iter().zip(&scene.images) {
            assert_eq!(a.id, b.id);
        }
        assert_eq!(back.cameras[0].params.len(), scene.cameras[0].params.len());
        let rel = (back.cameras[0].params[0] - scene.cameras[0].params[0]).abs()
            / scene.cameras[0].params[0];
        assert!(
            rel < 1e-9,
            "the shared focal length is refined alike ({rel:e})"
        );
    }
    std::fs::remove_dir_all(&dir).unwrap();
}

/// The synthetic problem with one observation in every seven repeated by
/// its camera, 0.6 px and −0.3 px off the first (several keypoints of one
/// image on one point, as COLMAP has them).
fn with_repeats() -> Problem<lieba::BalCamera> {
    let p = synthetic();
    let mut obs = p.all_observations();
    let extra: Vec<_> = obs
        .iter()
        .step_by(7)
        .map(|o| lieba::Observation {
            xy: [o.xy[0] + 0.6, o.xy[1] - 0.3],
            ..*o
        })
        .collect();
    obs.extend(extra);
    Problem::new(p.cameras.clone(), p.points.clone(), obs).unwrap()
}

/// ½Σρ(‖r‖²) over every residual, repeats included, from the cameras'
/// projections alone (nothing of the solver's).
fn objective(p: &Problem<lieba::BalCamera>, loss: &lieba::Loss) -> f64 {
    use lieba::CameraModel;
    p.all_observations()
        .iter()
        .map(|o| {
            let q = p.cameras[o.camera as usize]
                .project(&p.points[o.point as usize])
                .unwrap();
            let sq = (q[0] - o.xy[0]).powi(2) + (q[1] - o.xy[1]).powi(2);
            0.5 * loss.evaluate(sq)[0]
        })
        .sum()
}

/// The largest |∂/∂X| over the points of the objective with the repeats
/// of [`with_repeats`] (whatever `p`'s own observations), by central
/// differences.
fn point_gradient(p: &Problem<lieba::BalCamera>, loss: &lieba::Loss) -> f64 {
    let mut q = with_repeats();
    q.cameras = p.cameras.clone();
    q.points = p.points.clone();
    let p = q.clone();
    let mut worst: f64 = 0.0;
    for a in 0..p.num_points() {
        for k in 0..3 {
            let h = 1e-6 * p.points[a][k].abs().max(1.0);
            q.points[a][k] = p.points[a][k] + h;
            let up = objective(&q, loss);
            q.points[a][k] = p.points[a][k] - h;
            let down = objective(&q, loss);
            q.points[a][k] = p.points[a][k];
            worst = worst.max(((up - down) / (2.0 * h)).abs());
        }
    }
    worst
}

#[test]
fn repeated_observations_are_residuals_of_their_own_in_every_solver_and_over_shards() {
    let problem = with_repeats();
    let plain = synthetic();
    assert_eq!(
        problem.num_observations(),
        plain.num_observations() + plain.num_observations().div_ceil(7)
    );
    assert_eq!(problem.observations().len(), plain.observations().len());
    for loss in [lieba::Loss::Trivial, lieba::Loss::Huber(1.0)] {
        let start = objective(&problem, &loss);
        let gradient0 = point_gradient(&problem, &loss);
        let mut finals = Vec::new();
        for solver in [
            LinearSolver::Dense,
            LinearSolver::Sparse,
            LinearSolver::Iterative,
        ] {
            let options = Options {
                linear_solver: solver,
                loss,
                threads: 2,
                function_tolerance: 1e-14,
                max_iterations: 1000,
                ..Options::default()
            };
            let what = format!("{loss}, {solver:?}");
            // Over shards: the same solve. (With Huber's loss this
            // synthetic problem has a long flat tail, where the shards'
            // other order of the sums takes another path, with or without
            // repeats: 149 and 176 iterations without them.)
            if loss.is_trivial() {
                let (s1, s2, dx) = both(&problem, 2, &options);
                assert_same(&s1, &s2, &format!("{what}, 2 shards"));
                assert!(dx < 1e-6, "{what}: points differ by {dx:e}");
                assert_eq!(s1.num_observations, problem.num_observations(), "{what}");
            }
            // The cost reported is the objective over every residual.
            let mut solved = problem.clone();
            let s = lieba::solve(&mut solved, &options).unwrap();
            assert_eq!(s.num_observations, problem.num_observations(), "{what}");
            let rel = (s.initial_cost_px2 - start).abs() / start;
            assert!(
                rel < 1e-12,
                "{what}: initial cost {} vs {start}",
                s.initial_cost_px2
            );
            let end = objective(&solved, &loss);
            assert!(
                (s.final_cost_px2 - end).abs() <= 1e-9 * end,
                "{what}: final cost {} vs {end}",
                s.final_cost_px2
            );
            // A minimum of the objective with the repeats (the gradient of
            // a solver that counted each block once would not vanish).
            let g = point_gradient(&solved, &loss);
            assert!(
                g < 1e-5 * gradient0,
                "{what}: |∂/∂X| {g:e} at the end, {gradient0:e} at the start"
            );
            finals.push(end);
            if solver == LinearSolver::Dense {
                // What the check tells apart: the minimum without the
                // repeats is far from stationary for the objective with them.
                let mut other = plain.clone();
                lieba::solve(&mut other, &options).unwrap();
                let wrong = point_gradient(&other, &loss);
                assert!(wrong > 1e-3 * gradient0, "{what}: {wrong:e}");
            }
        }
        for f in &finals {
            assert!(
                (f - finals[0]).abs() <= 1e-8 * finals[0],
                "{loss}: {finals:?}"
            );
        }
    }
}
