//! Seeded synthetic scenes: noise-free data converges to E ≈ 0 and recovers
//! the truth up to the gauge; Gaussian noise σ gives e ≈ σ (method.md §7).

use lieba::{so3, CameraModel, GaugeAxis, KanataniCamera, Observation, Options, Problem, Strategy};

/// xorshift64* and Box–Muller: reproducible without a dependency.
struct Rng(u64);
impl Rng {
    fn uniform(&mut self) -> f64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        (self.0.wrapping_mul(0x2545F4914F6CDD1D) >> 11) as f64 / (1u64 << 53) as f64
    }
    fn normal(&mut self) -> f64 {
        let (u, v) = (self.uniform().max(1e-300), self.uniform());
        (-2.0 * u.ln()).sqrt() * (2.0 * std::f64::consts::PI * v).cos()
    }
}

/// Cameras on a ring looking at a cloud of points at the origin.
fn scene(num_cameras: usize, num_points: usize, seed: u64) -> (Vec<KanataniCamera>, Vec<[f64; 3]>) {
    let mut rng = Rng(seed);
    let cameras = (0..num_cameras)
        .map(|k| {
            // Varied elevations and rolls: circular motion with varying
            // focal lengths is a critical configuration.
            let a = 2.0 * k as f64 / num_cameras as f64;
            let b = 0.6 * (rng.uniform() - 0.5);
            let d = 4.0 + rng.uniform();
            let centre = [d * a.sin() * b.cos(), d * b.sin(), -d * a.cos() * b.cos()];
            // Look near the origin: optical axes through one common point
            // are critical for varying focal lengths (Sturm), so aim each
            // camera at its own point.
            let target = [0.4 * rng.normal(), 0.4 * rng.normal(), 0.4 * rng.normal()];
            let z = {
                let v = [
                    target[0] - centre[0],
                    target[1] - centre[1],
                    target[2] - centre[2],
                ];
                let n = so3::dot(&v, &v).sqrt();
                [v[0] / n, v[1] / n, v[2] / n]
            };
            let roll = 0.5 * rng.normal();
            let x = so3::cross(&[roll.sin(), roll.cos(), 0.0], &z);
            let nx = so3::dot(&x, &x).sqrt();
            let x = [x[0] / nx, x[1] / nx, x[2] / nx];
            let y = so3::cross(&z, &x);
            KanataniCamera {
                f: 600.0 + 50.0 * rng.normal(),
                u0: 320.0 + 5.0 * rng.normal(),
                v0: 240.0 + 5.0 * rng.normal(),
                t: centre,
                r: [[x[0], y[0], z[0]], [x[1], y[1], z[1]], [x[2], y[2], z[2]]],
            }
        })
        .collect();
    let points = (0..num_points)
        .map(|_| [rng.normal(), rng.normal(), rng.normal()])
        .collect();
    (cameras, points)
}

fn observe(
    cameras: &[KanataniCamera],
    points: &[[f64; 3]],
    sigma: f64,
    seed: u64,
) -> Vec<Observation> {
    let mut rng = Rng(seed);
    let mut obs = Vec::new();
    for (a, x) in points.iter().enumerate() {
        for (k, c) in cameras.iter().enumerate() {
            let p = c.project(x).unwrap();
            obs.push(Observation {
                camera: k as u32,
                point: a as u32,
                xy: [p[0] + sigma * rng.normal(), p[1] + sigma * rng.normal()],
            });
        }
    }
    obs
}

/// The truth perturbed (camera 1 kept, so the gauge frame is the truth's).
fn perturbed(
    cameras: &[KanataniCamera],
    points: &[[f64; 3]],
    seed: u64,
) -> (Vec<KanataniCamera>, Vec<[f64; 3]>) {
    let mut rng = Rng(seed);
    let mut cams = cameras.to_vec();
    for c in cams.iter_mut().skip(1) {
        c.f += 5.0 * rng.normal();
        c.u0 += 2.0 * rng.normal();
        c.v0 += 2.0 * rng.normal();
        for v in &mut c.t {
            *v += 0.02 * rng.normal();
        }
        c.r = so3::mul(
            &so3::exp(&[
                0.005 * rng.normal(),
                0.005 * rng.normal(),
                0.005 * rng.normal(),
            ]),
            &c.r,
        );
    }
    // Keep camera 2's fixed coordinate (the gauge holds it).
    cams[1].t = cameras[1].t;
    let pts = points
        .iter()
        .map(|x| {
            [
                x[0] + 0.01 * rng.normal(),
                x[1] + 0.01 * rng.normal(),
                x[2] + 0.01 * rng.normal(),
            ]
        })
        .collect();
    (cams, pts)
}

#[test]
fn noise_free_data_converges_to_zero_and_recovers_the_truth() {
    for strategy in [Strategy::Paper, Strategy::Default] {
        let (cams, pts) = scene(6, 60, 7);
        let obs = observe(&cams, &pts, 0.0, 1);
        let (c0, p0) = perturbed(&cams, &pts, 3);
        let mut problem = Problem::new(c0, p0, obs).unwrap();
        let options = Options {
            strategy,
            gauge_axis: GaugeAxis::X,
            epsilon_px: 0.0,
            max_iterations: 200,
            function_tolerance: 0.0,
            threads: 2,
            ..Options::default()
        };
        let s = lieba::solve(&mut problem, &options).unwrap();
        assert!(s.final_e_px < 1e-6, "{strategy}: e = {}", s.final_e_px);
        // Camera 1 and camera 2's x coordinate are the gauge; with them at
        // the truth, the rest is the truth.
        for (got, want) in problem.cameras.iter().zip(&cams) {
            assert!(
                (got.f - want.f).abs() < 1e-5,
                "{strategy}: e {} f {:?} vs {:?}",
                s.final_e_px,
                problem.cameras.iter().map(|c| c.f).collect::<Vec<_>>(),
                cams.iter().map(|c| c.f).collect::<Vec<_>>()
            );
            assert!((got.u0 - want.u0).abs() < 1e-5);
            for i in 0..3 {
                assert!((got.t[i] - want.t[i]).abs() < 1e-8);
                for j in 0..3 {
                    assert!((got.r[i][j] - want.r[i][j]).abs() < 1e-8);
                }
            }
        }
        for (got, want) in problem.points.iter().zip(&pts) {
            for i in 0..3 {
                assert!((got[i] - want[i]).abs() < 1e-8);
            }
        }
    }
}

#[test]
fn gaussian_noise_gives_e_near_sigma() {
    // e²/σ² ~ χ²(dof)/dof: mean 1, standard deviation sqrt(2/dof).
    for (sigma, seed) in [(0.5, 11u64), (1.0, 12), (2.0, 13)] {
        let (cams, pts) = scene(8, 150, seed);
        let obs = observe(&cams, &pts, sigma, seed + 100);
        let (c0, p0) = perturbed(&cams, &pts, seed + 200);
        let mut problem = Problem::new(c0, p0, obs).unwrap();
        let s = lieba::solve(
            &mut problem,
            &Options {
                threads: 1,
                ..Options::default()
            },
        )
        .unwrap();
        let ratio = (s.final_e_px / sigma).powi(2);
        let sd = (2.0 / s.dof as f64).sqrt();
        assert!(
            (ratio - 1.0).abs() < 4.0 * sd,
            "σ {sigma}: e²/σ² = {ratio}, sd {sd}"
        );
    }
}

#[test]
fn fixed_parameters_stay_fixed() {
    let (cams, pts) = scene(5, 40, 21);
    let obs = observe(&cams, &pts, 0.3, 5);
    let (c0, p0) = perturbed(&cams, &pts, 6);
    let mut problem = Problem::new(c0.clone(), p0.clone(), obs).unwrap();
    for c in 0..5 {
        problem.fix(c, 1).unwrap(); // u0
        problem.fix(c, 2).unwrap(); // v0
    }
    for a in [3, 17, 28] {
        problem.fix_point(a).unwrap();
    }
    assert!(problem.fix(5, 0).is_err());
    assert!(problem.fix(0, 9).is_err());
    assert!(problem.fix_point(40).is_err());
    let options = Options {
        threads: 2,
        ..Options::default()
    };
    let s = lieba::solve(&mut problem, &options).unwrap();
    // Three constant points fix the frame: no gauge constants on top.
    assert_eq!(s.num_unknowns, 3 * 37 + 5 * 7);
    assert_eq!(s.gauge_axis, lieba::GaugeAxis::None);
    for (got, start) in problem.cameras.iter().zip(&c0) {
        assert_eq!(got.u0, start.u0);
        assert_eq!(got.v0, start.v0);
    }
    for a in [3, 17, 28] {
        assert_eq!(problem.points[a], p0[a]);
    }
    assert_ne!(problem.points[4], p0[4]);
    assert!(s.final_e_px < s.initial_e_px);
}

#[test]
fn a_robust_loss_resists_gross_outliers() {
    let (cams, pts) = scene(6, 80, 31);
    let mut obs = observe(&cams, &pts, 0.5, 9);
    // 5 % of the observations moved by 40 px.
    for (i, o) in obs.iter_mut().enumerate() {
        if i % 20 == 7 {
            o.xy[0] += 40.0;
            o.xy[1] -= 25.0;
        }
    }
    let (c0, p0) = perturbed(&cams, &pts, 10);
    let focal_error = |loss: lieba::Loss| {
        let mut problem = Problem::new(c0.clone(), p0.clone(), obs.clone()).unwrap();
        let options = Options {
            threads: 2,
            gauge_axis: GaugeAxis::X,
            loss,
            ..Options::default()
        };
        let s = lieba::solve(&mut problem, &options).unwrap();
        assert_eq!(s.loss, loss);
        // The reported cost is ½Σρ(s) at the result.
        let recomputed: f64 = problem
            .observations()
            .iter()
            .map(|o| {
                let p = problem.cameras[o.camera as usize]
                    .project(&problem.points[o.point as usize])
                    .unwrap();
                let sq = (p[0] - o.xy[0]).powi(2) + (p[1] - o.xy[1]).powi(2);
                0.5 * loss.evaluate(sq)[0]
            })
            .sum();
        assert!((recomputed - s.final_cost_px2).abs() < 1e-9 * recomputed);
        let mut last = f64::INFINITY;
        for r in s.history.iter().filter(|r| r.accepted) {
            assert!(r.cost_px2.unwrap() <= last);
            last = r.cost_px2.unwrap();
        }
        problem
            .cameras
            .iter()
            .zip(&cams)
            .map(|(a, b)| (a.f - b.f).abs())
            .fold(0.0, f64::max)
    };
    let plain = focal_error(lieba::Loss::Trivial);
    for loss in [
        lieba::Loss::Huber(2.0),
        lieba::Loss::Cauchy(2.0),
        lieba::Loss::SoftL1(2.0),
    ] {
        let robust = focal_error(loss);
        assert!(
            robust < 0.5 * plain,
            "{loss}: focal error {robust} vs least squares {plain}"
        );
    }
}

#[test]
fn gauge_choices_and_unsolvable_problems() {
    let (cams, pts) = scene(4, 30, 41);
    let obs = observe(&cams, &pts, 0.3, 2);
    let (c0, p0) = perturbed(&cams, &pts, 3);
    // No gauge: all 9M + 3N unknowns, and the same minimum.
    let solve = |axis: GaugeAxis| {
        let mut p = Problem::new(c0.clone(), p0.clone(), obs.clone()).unwrap();
        let options = Options {
            threads: 1,
            gauge_axis: axis,
            ..Options::default()
        };
        lieba::solve(&mut p, &options).unwrap()
    };
    let (free, fixed) = (solve(GaugeAxis::None), solve(GaugeAxis::Auto));
    assert_eq!(free.num_unknowns, 3 * 30 + 4 * 9);
    assert_eq!(fixed.num_unknowns, 3 * 30 + 4 * 9 - 7);
    assert!((free.final_cost_px2 - fixed.final_cost_px2).abs() < 1e-6 * fixed.final_cost_px2);
    // The frame's freedoms are no unknowns of e's statistic either way.
    assert_eq!(free.dof, fixed.dof);
    assert!((free.final_e_px - fixed.final_e_px).abs() < 1e-6 * fixed.final_e_px);
    // Constant pose parameters with an explicit axis are ambiguous.
    let mut p = Problem::new(c0.clone(), p0.clone(), obs.clone()).unwrap();
    p.fix(2, 3).unwrap();
    let options = Options {
        gauge_axis: GaugeAxis::X,
        ..Options::default()
    };
    let e = lieba::solve(&mut p, &options).unwrap_err().to_string();
    assert!(e.contains("already fix"), "{e}");
    // A point seen once, a camera seen by nobody: refused, and the problem
    // is left in its own frame.
    let mut once = obs.clone();
    once.retain(|o| !(o.point == 5 && o.camera != 0));
    let mut p = Problem::new(c0.clone(), p0.clone(), once).unwrap();
    let e = lieba::solve(&mut p, &Options::default())
        .unwrap_err()
        .to_string();
    assert!(e.contains("point 5 is observed 1 time"), "{e}");
    assert_eq!(p.points, p0);
    let mut none = obs.clone();
    none.retain(|o| o.camera != 3);
    let mut p = Problem::new(c0.clone(), p0.clone(), none).unwrap();
    let e = lieba::solve(&mut p, &Options::default())
        .unwrap_err()
        .to_string();
    assert!(e.contains("camera 3 has no observations"), "{e}");
}

#[test]
fn every_linear_solver_reaches_the_same_minimum() {
    let (cams, pts) = scene(7, 120, 51);
    let obs = observe(&cams, &pts, 0.5, 52);
    let (c0, p0) = perturbed(&cams, &pts, 53);
    let mut costs = Vec::new();
    for solver in [
        lieba::LinearSolver::Dense,
        lieba::LinearSolver::Sparse,
        lieba::LinearSolver::Iterative,
    ] {
        for strategy in [Strategy::Default, Strategy::Paper] {
            let mut p = Problem::new(c0.clone(), p0.clone(), obs.clone()).unwrap();
            let options = Options {
                threads: 2,
                linear_solver: solver,
                strategy,
                epsilon_px: 1e-4,
                ..Options::default()
            };
            let s = lieba::solve(&mut p, &options).unwrap();
            assert_eq!(s.linear_solver, solver);
            costs.push((solver, strategy, s.final_cost_px2));
        }
    }
    let best = costs.iter().map(|c| c.2).fold(f64::INFINITY, f64::min);
    for (solver, strategy, c) in costs {
        assert!(
            (c - best) / best < 1e-6,
            "{solver} {strategy}: {c} vs {best}"
        );
    }
}

#[test]
fn the_synthetic_bal_generator_is_seeded_and_solvable() {
    let o = lieba::paper::synthetic::SyntheticOptions {
        cameras: 20,
        points: 400,
        views: 4,
        noise_px: 1.0,
        seed: 5,
    };
    let (mut p, _, _) = lieba::paper::synthetic::synthetic_bal(&o).unwrap();
    let (q, _, _) = lieba::paper::synthetic::synthetic_bal(&o).unwrap();
    assert_eq!(p.points, q.points);
    assert_eq!(p.num_observations(), 1600);
    let s = lieba::solve(
        &mut p,
        &Options {
            threads: 2,
            ..Options::default()
        },
    )
    .unwrap();
    // e estimates σ (method.md §7).
    assert!((s.final_e_px - 1.0).abs() < 0.1, "e = {}", s.final_e_px);
    assert!(
        lieba::paper::synthetic::synthetic_bal(&lieba::paper::synthetic::SyntheticOptions {
            views: 1,
            ..o
        })
        .is_err()
    );
}

#[test]
fn the_chain_preconditioner_needs_far_fewer_cg_steps_on_a_ring_and_reaches_the_same_minimum() {
    // 60 cameras on a ring, each point seen by 5 consecutive cameras: the
    // long chain of couplings that Schur–Jacobi does not see.
    let o = lieba::paper::synthetic::SyntheticOptions {
        cameras: 60,
        points: 3000,
        views: 5,
        noise_px: 1.0,
        seed: 11,
    };
    let (p0, _, _) = lieba::paper::synthetic::synthetic_bal(&o).unwrap();
    let run = |solver, preconditioner| {
        let mut p = p0.clone();
        let options = Options {
            threads: 2,
            linear_solver: solver,
            preconditioner,
            max_iterations: 12,
            ..Options::default()
        };
        let s = lieba::solve(&mut p, &options).unwrap();
        let cg: usize = s.history.iter().map(|h| h.linear_iterations).sum();
        (s.final_cost_px2, cg, s.history.len())
    };
    use lieba::{LinearSolver, Preconditioner};
    let (sparse, _, _) = run(LinearSolver::Sparse, Preconditioner::Jacobi);
    let (jacobi, cg_jacobi, _) = run(LinearSolver::Iterative, Preconditioner::Jacobi);
    let (chain, cg_chain, _) = run(LinearSolver::Iterative, Preconditioner::Chain);
    for c in [jacobi, chain] {
        assert!((c - sparse).abs() / sparse < 1e-6, "{c} vs sparse {sparse}");
    }
    assert!(
        3 * cg_chain < cg_jacobi,
        "CG steps: chain {cg_chain}, Schur–Jacobi {cg_jacobi}"
    );
    // Deterministic for a thread count.
    assert_eq!(run(LinearSolver::Iterative, Preconditioner::Chain).0, chain);
}
