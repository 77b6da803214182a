//! The covariance at the solution: gauges related by the gauge
//! transformation, the prediction checked against simulated scatter, and
//! clear refusals.

use lieba::covariance::{covariance, Block, CovarianceGauge, CovarianceOptions};
use lieba::paper::accuracy::{self, AccuracyOptions};
use lieba::{CameraModel, KanataniCamera, Options, Problem};

fn solved(cameras: usize, points: usize, seed: u64) -> Problem<KanataniCamera> {
    let (cams, pts) = accuracy::scene(cameras, points, seed);
    let obs = accuracy::observe(&cams, &pts, 0.5, seed + 7).unwrap();
    let mut problem = Problem::new(cams, pts, obs).unwrap();
    lieba::solve(
        &mut problem,
        &Options {
            threads: 1,
            ..Options::default()
        },
    )
    .unwrap();
    problem
}

/// The whole covariance matrix (cameras, then points) from cross blocks.
fn full(
    problem: &Problem<KanataniCamera>,
    gauge: CovarianceGauge,
) -> (Vec<f64>, usize, lieba::Covariance) {
    let (nc, np) = (problem.num_cameras(), problem.num_points());
    let blocks: Vec<Block> = (0..nc)
        .map(Block::Camera)
        .chain((0..np).map(Block::Point))
        .collect();
    let cross = blocks
        .iter()
        .flat_map(|&a| blocks.iter().map(move |&b| (a, b)))
        .collect();
    let cov = covariance(
        problem,
        &CovarianceOptions {
            gauge,
            cross,
            threads: 1,
            ..CovarianceOptions::default()
        },
    )
    .unwrap();
    let d = KanataniCamera::DIM;
    let n = d * nc + 3 * np;
    let at = |b: Block| match b {
        Block::Camera(c) => c * d,
        Block::Point(p) => d * nc + 3 * p,
    };
    let mut m = vec![0.0; n * n];
    for x in &cov.cross {
        for i in 0..x.rows {
            for j in 0..x.cols {
                m[(at(x.a) + i) * n + at(x.b) + j] = x.values[i * x.cols + j];
            }
        }
    }
    (m, n, cov)
}

fn held(cov: &lieba::Covariance) -> Vec<usize> {
    let d = KanataniCamera::DIM;
    let mut out = Vec::new();
    for (c, &m) in cov.gauge_held.iter().enumerate() {
        for k in 0..d {
            if m & (1 << k) != 0 {
                out.push(c * d + k);
            }
        }
    }
    out
}

/// T Σ Tᵀ with T = I − N (C N)⁻¹ C (C: the held rows; orthogonal when none).
fn transform(m: &[f64], n: usize, gen: &[[f64; 7]], held: &[usize]) -> Vec<f64> {
    let mut t = vec![0.0; n * n];
    for j in 0..n {
        let mut e = vec![0.0; n];
        e[j] = 1.0;
        let col = accuracy::align(&e, gen, held);
        for i in 0..n {
            t[i * n + j] = col[i];
        }
    }
    let mut tm = vec![0.0; n * n];
    for i in 0..n {
        for k in 0..n {
            let v = t[i * n + k];
            if v != 0.0 {
                for j in 0..n {
                    tm[i * n + j] += v * m[k * n + j];
                }
            }
        }
    }
    let mut out = vec![0.0; n * n];
    for i in 0..n {
        for j in 0..n {
            out[i * n + j] = (0..n).map(|k| tm[i * n + k] * t[j * n + k]).sum();
        }
    }
    out
}

fn assert_close(a: &[f64], b: &[f64], what: &str) {
    let scale = b.iter().map(|v| v.abs()).fold(0.0, f64::max);
    let worst = a
        .iter()
        .zip(b)
        .map(|(x, y)| (x - y).abs())
        .fold(0.0, f64::max);
    assert!(
        worst <= 1e-6 * scale,
        "{what}: max |difference| {worst:e} against {scale:e}"
    );
}

#[test]
fn the_gauges_are_related_by_the_gauge_transformation() {
    let problem = solved(6, 30, 3);
    let gen = accuracy::similarity_generators(&problem.cameras, &problem.points);
    let (lieba_gauge, n, cl) = full(&problem, CovarianceGauge::Lieba);
    let (colmap, _, cc) = full(&problem, CovarianceGauge::TwoCamsFromWorld);
    let (trace, _, ct) = full(&problem, CovarianceGauge::MinimumTrace);
    assert_eq!(
        (cl.gauge, cc.gauge, ct.gauge),
        ("lieba", "two-cams-from-world", "minimum-trace")
    );
    assert_eq!(held(&cl).len(), 7);
    assert_eq!(held(&cc).len(), 7);
    assert!(ct.gauge_held.iter().all(|&m| m == 0));
    // For the paper's camera, whose centre parameters are the centre in the
    // world, the world axis of camera 2's largest displacement.
    let (o1, o2) = (problem.cameras[0].t, problem.cameras[1].t);
    let d = [o2[0] - o1[0], o2[1] - o1[1], o2[2] - o1[2]];
    let j = (0..3)
        .max_by(|&a, &b| d[a].abs().total_cmp(&d[b].abs()))
        .unwrap();
    let mut want = (3..9).collect::<Vec<_>>();
    want.push(9 + 3 + j);
    assert_eq!(held(&cc), want, "camera 2 from camera 1: {d:?}");
    // Each gauge's covariance is the other's moved by the gauge map.
    assert_close(
        &transform(&lieba_gauge, n, &gen, &held(&cc)),
        &colmap,
        "lieba → two-cams",
    );
    assert_close(
        &transform(&colmap, n, &gen, &held(&cl)),
        &lieba_gauge,
        "two-cams → lieba",
    );
    assert_close(
        &transform(&lieba_gauge, n, &gen, &[]),
        &trace,
        "lieba → minimum-trace",
    );
    // The minimum-trace one has the least trace, and the held rows of a
    // gauge are zero.
    let tr = |m: &[f64]| (0..n).map(|i| m[i * n + i]).sum::<f64>();
    assert!(tr(&trace) < tr(&lieba_gauge) && tr(&trace) < tr(&colmap));
    for h in held(&cl) {
        assert_eq!(lieba_gauge[h * n + h], 0.0);
    }
    // Diagonal blocks agree with the cross blocks.
    let d = KanataniCamera::DIM;
    for (c, m) in cl.cameras.iter().enumerate() {
        for k in 0..d {
            for l in 0..d {
                assert!(
                    (m[k * d + l] - lieba_gauge[(c * d + k) * n + c * d + l]).abs()
                        <= 1e-12 * m[k * d + k].abs().max(1e-300) + 1e-300
                );
            }
        }
    }
}

#[test]
fn a_given_sigma_scales_the_covariance() {
    let problem = solved(6, 30, 5);
    let est = covariance(&problem, &CovarianceOptions::default()).unwrap();
    assert!(
        est.sigma_estimated && est.sigma > 0.3 && est.sigma < 0.8,
        "σ̂ {}",
        est.sigma
    );
    let given = covariance(
        &problem,
        &CovarianceOptions {
            sigma: Some(2.0),
            ..CovarianceOptions::default()
        },
    )
    .unwrap();
    assert!(!given.sigma_estimated);
    let r = 4.0 / (est.sigma * est.sigma);
    for (a, b) in est.points.iter().zip(&given.points) {
        let scale = b.iter().map(|v| v.abs()).fold(0.0, f64::max);
        for i in 0..9 {
            assert!(
                (a[i] * r - b[i]).abs() <= 1e-9 * scale,
                "{a:?} × {r} against {b:?}"
            );
        }
    }
}

/// The floors of the issue at a small size: NEES within 3 standard errors
/// of 1, predicted and empirical traces within 10 %, efficiency ≈ 1 (fixed
/// seeds, so the outcome is the same on every run).
#[test]
fn the_prediction_matches_the_scatter_and_reaches_the_kcr_bound() {
    for gauge in [
        CovarianceGauge::Lieba,
        CovarianceGauge::TwoCamsFromWorld,
        CovarianceGauge::MinimumTrace,
    ] {
        let r = accuracy::run(&AccuracyOptions {
            cameras: 6,
            points: 40,
            sigma: 0.1,
            trials: 100,
            gauge,
            ..AccuracyOptions::default()
        })
        .unwrap();
        assert_eq!(r.gauge, gauge.word());
        let within = |nees: f64, se: f64| (nees - 1.0).abs() <= 3.0 * se && se < 0.2;
        assert!(within(r.nees_cameras, r.nees_cameras_se), "{r:?}");
        assert!(within(r.nees_points, r.nees_points_se), "{r:?}");
        for ratio in [r.trace_ratio_cameras, r.trace_ratio_points] {
            assert!((ratio - 1.0).abs() < 0.1, "{r:?}");
        }
        assert!((r.efficiency - 1.0).abs() < 0.1, "{r:?}");
        assert!((r.mean_sigma_hat_px / 0.1 - 1.0).abs() < 0.05, "{r:?}");
    }
}

#[test]
fn refusals_say_what_is_wrong() {
    // No redundancy: two cameras, five points, nothing to estimate σ from.
    let (cams, pts) = accuracy::scene(3, 8, 2);
    let obs = accuracy::observe(&cams[..2], &pts[..5], 0.0, 1).unwrap();
    let problem = Problem::new(cams[..2].to_vec(), pts[..5].to_vec(), obs).unwrap();
    let e = covariance(&problem, &CovarianceOptions::default())
        .unwrap_err()
        .to_string();
    assert!(e.contains("degrees of freedom") && e.contains("σ"), "{e}");
    // A camera that sees only two points is not determined.
    let (cams, pts) = accuracy::scene(4, 12, 2);
    let mut obs = accuracy::observe(&cams[..3], &pts, 0.3, 1).unwrap();
    for (a, x) in pts.iter().enumerate().take(2) {
        let p = cams[3].project(x).unwrap();
        obs.push(lieba::Observation {
            camera: 3,
            point: a as u32,
            xy: p,
        });
    }
    let problem = Problem::new(cams, pts, obs).unwrap();
    let e = refusal(&problem, Some(1.0));
    assert!(
        e.contains("camera 3") && e.contains("not determined"),
        "{e}"
    );
    assert!(refusal(&problem, Some(f64::NAN)).contains("sigma"));
    // A non-finite parameter is named, not reported as an undetermined point.
    let (mut cams, pts) = accuracy::scene(4, 12, 2);
    let obs = accuracy::observe(&cams, &pts, 0.3, 1).unwrap();
    cams[2].f = f64::NAN;
    let problem = Problem::new(cams.clone(), pts.clone(), obs.clone()).unwrap();
    let e = refusal(&problem, None);
    assert!(e.contains("camera 2") && e.contains("not finite"), "{e}");
    cams[2].f = 600.0;
    // Constants that fix only part of the frame (camera 1's pose: the scale
    // is still free) leave S singular: refused, not huge numbers.
    let mut partial = Problem::new(cams.clone(), pts.clone(), obs.clone()).unwrap();
    for k in 3..9 {
        partial.fix(0, k).unwrap();
    }
    let e = refusal(&partial, Some(1.0));
    assert!(e.contains("not determined"), "{e}");
    // A camera nobody sees has no information: held, its block zero.
    let mut with_unseen = cams.clone();
    with_unseen.push(cams[0]);
    let problem = Problem::new(with_unseen, pts, obs).unwrap();
    let c = covariance(&problem, &CovarianceOptions::default()).unwrap();
    assert!(c.cameras[4].iter().all(|&v| v == 0.0));
    assert!(c.cameras[1].iter().any(|&v| v != 0.0));
}

/// Takahashi's selected inverse on the sparse factor gives what the whole
/// S⁻¹ gives: cameras, points and a cross block of two cameras that see no
/// point together (read by solves), in both kinds of gauge.
#[test]
fn the_selected_inverse_equals_the_dense_one() {
    use lieba::paper::synthetic::{synthetic_bal, SyntheticOptions};
    let (mut problem, _, _) = synthetic_bal(&SyntheticOptions {
        cameras: 12,
        points: 300,
        views: 3,
        noise_px: 0.5,
        seed: 4,
    })
    .unwrap();
    lieba::solve(
        &mut problem,
        &Options {
            threads: 1,
            ..Options::default()
        },
    )
    .unwrap();
    for gauge in [CovarianceGauge::Lieba, CovarianceGauge::MinimumTrace] {
        let run = |selected: bool| {
            covariance(
                &problem,
                &CovarianceOptions {
                    gauge,
                    cross: vec![
                        (Block::Camera(0), Block::Camera(6)),
                        (Block::Camera(1), Block::Point(7)),
                    ],
                    threads: 1,
                    selected_inverse: Some(selected),
                    ..CovarianceOptions::default()
                },
            )
            .unwrap()
        };
        let (dense, sparse) = (run(false), run(true));
        let flat = |c: &lieba::Covariance| -> Vec<f64> {
            c.cameras
                .iter()
                .flatten()
                .chain(c.points.iter().flatten())
                .chain(c.cross.iter().flat_map(|x| x.values.iter()))
                .copied()
                .collect()
        };
        assert_close(&flat(&sparse), &flat(&dense), gauge.word());
    }
}

/// The error of the covariance of `problem` with the given σ (`None`: σ̂).
fn refusal(problem: &Problem<KanataniCamera>, sigma: Option<f64>) -> String {
    covariance(
        problem,
        &CovarianceOptions {
            sigma,
            ..CovarianceOptions::default()
        },
    )
    .unwrap_err()
    .to_string()
}
