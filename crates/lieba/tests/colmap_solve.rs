//! COLMAP models solved the way COLMAP's bundle adjuster sets them up
//! (io/colmap_problem.rs): one intrinsics block per COLMAP camera, shared
//! by its images; what is refined by COLMAP's options; written back.
//!
//! The scenes are synthetic: 12 images on a circle around 300 points, the
//! keypoints the true projections plus 0.5 px of noise, the start 2 % off
//! in focal length with perturbed poses and points.

use lieba::camera::{CameraModel, ColmapCamera};
use lieba::intrinsics::{self, AnyModel, Intrinsics};
use lieba::io::{
    matrix_to_quaternion, ColmapProblem, Keypoint, Scene, SceneCamera, SceneImage, ScenePoint,
    TrackElement,
};
use lieba::so3;
use lieba::{Options, Refine};

/// A small deterministic generator (xorshift), uniform in [0, 1) and normal.
struct Rng(u64);
impl Rng {
    fn uniform(&mut self) -> f64 {
        self.0 ^= self.0 << 13;
        self.0 ^= self.0 >> 7;
        self.0 ^= self.0 << 17;
        (self.0 >> 11) as f64 / (1u64 << 53) as f64
    }
    fn normal(&mut self) -> f64 {
        let (u, v) = (self.uniform().max(1e-300), self.uniform());
        (-2.0 * u.ln()).sqrt() * (std::f64::consts::TAU * v).cos()
    }
}

/// Plausible parameters of `model` for a 1000 × 800 image.
fn true_params(model: AnyModel) -> Vec<f64> {
    let mut p = vec![0.0; model.num_params()];
    for &i in model.focal_length_idxs() {
        p[i] = 800.0 + 10.0 * i as f64;
    }
    let pp = model.principal_point_idxs();
    if pp.len() == 2 {
        p[pp[0]] = 500.0;
        p[pp[1]] = 400.0;
    }
    for (k, &i) in model.extra_params_idxs().iter().enumerate() {
        p[i] = if k == 0 { 0.02 } else { 0.002 };
    }
    p
}

/// `images` images of `cameras` COLMAP cameras (image i uses camera
/// i mod cameras), all of `model`.
fn scene(model: AnyModel, images: usize, cameras: usize, seed: u64) -> Scene {
    let mut rng = Rng(seed);
    let mut s = Scene::default();
    let truth = true_params(model);
    for c in 0..cameras {
        s.cameras.push(SceneCamera {
            id: c as u32 + 1,
            model,
            width: 1000,
            height: 800,
            params: truth.clone(),
        });
    }
    let points: Vec<[f64; 3]> = (0..300)
        .map(|_| {
            [
                4.0 * rng.uniform() - 2.0,
                4.0 * rng.uniform() - 2.0,
                4.0 * rng.uniform() - 2.0,
            ]
        })
        .collect();
    let mut tracks: Vec<Vec<TrackElement>> = vec![Vec::new(); points.len()];
    for i in 0..images {
        // On a circle of radius 5 around the points, up and down by ±1,
        // looking at the origin: strong perspective, so that focal length
        // and distance are told apart.
        let a = std::f64::consts::TAU * i as f64 / images as f64;
        let centre = [
            5.0 * a.sin(),
            (2 * (i % 2) as i32 - 1) as f64,
            -5.0 * a.cos(),
        ];
        let n = so3::dot(&centre, &centre).sqrt();
        let z = [-centre[0] / n, -centre[1] / n, -centre[2] / n];
        let x = so3::cross(&[0.0, 1.0, 0.0], &z);
        let nx = so3::dot(&x, &x).sqrt();
        let x = [x[0] / nx, x[1] / nx, x[2] / nx];
        let y = so3::cross(&z, &x);
        let r = [x, y, z]; // rows: the camera axes in the world frame
        let rc = so3::mul_vec(&r, &centre);
        let t = [-rc[0], -rc[1], -rc[2]];
        let mut keypoints = Vec::new();
        for (j, x) in points.iter().enumerate() {
            let q = so3::mul_vec(&r, x);
            let p = [q[0] + t[0], q[1] + t[1], q[2] + t[2]];
            let Some(px) = model.img_from_cam(&truth, p) else {
                continue;
            };
            if !(0.0..1000.0).contains(&px[0]) || !(0.0..800.0).contains(&px[1]) {
                continue;
            }
            tracks[j].push(TrackElement {
                image_id: i as u32 + 1,
                keypoint: keypoints.len() as u32,
            });
            keypoints.push(Keypoint {
                xy: Some([px[0] + 0.5 * rng.normal(), px[1] + 0.5 * rng.normal()]),
                point3d: Some(j as u64 + 1),
            });
            // A keypoint without a 3-D point now and then.
            if j % 7 == 0 {
                keypoints.push(Keypoint {
                    xy: Some([rng.uniform() * 1000.0, rng.uniform() * 800.0]),
                    point3d: None,
                });
            }
        }
        // The start: pose perturbed.
        let w = [
            0.01 * rng.normal(),
            0.01 * rng.normal(),
            0.01 * rng.normal(),
        ];
        let r0 = so3::mul(&so3::exp(&w), &r);
        s.images.push(SceneImage {
            id: i as u32 + 1,
            name: format!("image{i:03}.jpg"),
            camera_id: (i % cameras) as u32 + 1,
            q: matrix_to_quaternion(&r0),
            t: [
                t[0] + 0.02 * rng.normal(),
                t[1] + 0.02 * rng.normal(),
                t[2] + 0.02 * rng.normal(),
            ],
            keypoints,
        });
    }
    for (j, x) in points.iter().enumerate() {
        s.points.push(ScenePoint {
            id: j as u64 + 1,
            xyz: [
                x[0] + 0.01 * rng.normal(),
                x[1] + 0.01 * rng.normal(),
                x[2] + 0.01 * rng.normal(),
            ],
            rgb: Some([j as u8, 2, 3]),
            error: 1.0,
            track: std::mem::take(&mut tracks[j]),
        });
    }
    // Focal lengths 2 % off.
    for c in &mut s.cameras {
        for &i in model.focal_length_idxs() {
            c.params[i] *= 1.02;
        }
    }
    s
}

/// Solves `scene` in model `M` with `options`, returns the summary, the
/// solved problem and the scene written back.
fn solve<M: Intrinsics>(
    scene: &Scene,
    options: &Options,
) -> (lieba::Summary, ColmapProblem<ColmapCamera<M>>, Scene) {
    let mut cp = ColmapProblem::<ColmapCamera<M>>::new(scene, options).unwrap();
    let summary = lieba::solve(&mut cp.problem, options).unwrap();
    let mut out = scene.clone();
    cp.write_back(&mut out).unwrap();
    (summary, cp, out)
}

fn options() -> Options {
    Options {
        threads: 2,
        ..Options::default()
    }
}

#[test]
fn a_shared_camera_is_refined_once_from_all_its_images() {
    let s = scene(AnyModel::OpenCv, 12, 1, 7);
    let (summary, cp, out) = solve::<intrinsics::OpenCv>(&s, &options());
    // The noise is 0.5 px in x and in y: the RMS of the 2-D error at the
    // minimum is a little below 0.5·√2 ≈ 0.707 px (√(dof/n) of it).
    assert!(
        summary.final_rms_px < 0.7 && summary.final_rms_px > 0.6,
        "{}",
        summary.final_rms_px
    );
    // Unknowns: 6 per pose, fx fy k1 k2 p1 p2 once (cx, cy held), 3 per point.
    assert_eq!(
        summary.num_unknowns,
        6 * 12 + 6 + 3 * cp.problem.num_points()
    );
    // Every image's copy of the intrinsics is the same, bit for bit.
    let first = cp.problem.cameras[0].intrinsics().to_vec();
    for c in &cp.problem.cameras {
        assert_eq!(c.intrinsics(), &first[..]);
    }
    // The focal length came back from 2 % off to within 0.2 %; the
    // principal point was not refined and is the input's, bit for bit.
    let p = &out.cameras[0].params;
    assert!((p[0] / 800.0 - 1.0).abs() < 2e-3, "fx {}", p[0]);
    assert!((p[1] / 810.0 - 1.0).abs() < 2e-3, "fy {}", p[1]);
    assert_eq!(
        (p[2], p[3]),
        (s.cameras[0].params[2], s.cameras[0].params[3])
    );
    // The minimum in the shared unknowns: the cost does not fall when fx
    // moves in every image at once.
    let cost = |df: f64| {
        let mut pr = cp.problem.clone();
        for c in &mut pr.cameras {
            c.params[0] += df;
        }
        pr.sum_squared_residuals().unwrap()
    };
    let (c0, h) = (cost(0.0), 1e-3);
    let slope = (cost(h) - cost(-h)) / (2.0 * h);
    let curvature = (cost(h) - 2.0 * c0 + cost(-h)) / (h * h);
    assert!(
        slope.abs() < 1e-4 * curvature.max(1e-12) + 1e-6 * c0,
        "slope {slope}, curvature {curvature}, cost {c0}"
    );
    // Names, keypoints (with and without a 3-D point), colours and tracks
    // are the input's.
    for (a, b) in s.images.iter().zip(&out.images) {
        assert_eq!(
            (&a.name, &a.keypoints, a.camera_id),
            (&b.name, &b.keypoints, b.camera_id)
        );
    }
    for (a, b) in s.points.iter().zip(&out.points) {
        assert_eq!((a.id, a.rgb, &a.track), (b.id, b.rgb, &b.track));
    }
    // The scene's own reprojection error is the one the summary reports.
    let rms = out.reprojection().unwrap().rms;
    assert!(
        ((rms - summary.final_rms_px) / rms).abs() < 1e-9,
        "{rms} vs {}",
        summary.final_rms_px
    );
}

#[test]
fn a_shared_camera_beats_holding_its_intrinsics() {
    let s = scene(AnyModel::SimpleRadial, 12, 1, 11);
    let (refined, _, _) = solve::<intrinsics::SimpleRadial>(&s, &options());
    let held = Options {
        refine: Some(Refine {
            focal_length: false,
            extra_params: false,
            ..Refine::COLMAP
        }),
        ..options()
    };
    let (fixed, _, _) = solve::<intrinsics::SimpleRadial>(&s, &held);
    assert!(refined.final_rms_px < 0.7, "{}", refined.final_rms_px);
    assert!(
        fixed.final_rms_px > refined.final_rms_px * 1.2,
        "{} vs {}",
        fixed.final_rms_px,
        refined.final_rms_px
    );
}

#[test]
fn every_model_converges_with_shared_and_own_cameras() {
    struct Check(usize);
    impl lieba::intrinsics::ModelVisitor for Check {
        type Output = ();
        fn visit<M: Intrinsics>(self) {
            let model = AnyModel::from_name(M::NAME).unwrap();
            let s = scene(model, 12, self.0, 3);
            let (summary, cp, _) = solve::<M>(&s, &options());
            let n = cp.problem.num_observations();
            assert!(n > 1000, "{} {n}", M::NAME);
            assert!(
                summary.final_rms_px < 0.72,
                "{} with {} cameras: RMS {}",
                M::NAME,
                self.0,
                summary.final_rms_px
            );
        }
    }
    for model in AnyModel::ALL {
        for cameras in [1, 12] {
            model.visit(Check(cameras));
        }
    }
}

#[test]
fn constant_images_cameras_and_points_come_back_bit_for_bit() {
    let s = scene(AnyModel::Radial, 12, 3, 5);
    let options = Options {
        constant_images: vec![2, 5],
        constant_cameras: vec![3],
        constant_points: vec![10, 11, 12],
        ..options()
    };
    // Images 2 and 5 keep their perturbed start: the minimum is worse than
    // the noise, but it is one.
    let (summary, _, out) = solve::<intrinsics::Radial>(&s, &options);
    assert!(
        matches!(
            summary.termination,
            lieba::Termination::FunctionTolerance { .. }
        ),
        "{:?}",
        summary.termination
    );
    for id in [2usize, 5] {
        assert_eq!(s.images[id - 1].q, out.images[id - 1].q);
        assert_eq!(s.images[id - 1].t, out.images[id - 1].t);
    }
    assert_ne!(s.images[0].t, out.images[0].t);
    assert_eq!(s.cameras[2].params, out.cameras[2].params);
    assert_ne!(s.cameras[0].params, out.cameras[0].params);
    for id in [10usize, 11, 12] {
        assert_eq!(s.points[id - 1].xyz, out.points[id - 1].xyz);
    }
    let bad = Options {
        constant_images: vec![99],
        ..Options::default()
    };
    let e = ColmapProblem::<ColmapCamera<intrinsics::Radial>>::new(&s, &bad)
        .err()
        .unwrap();
    assert!(e.to_string().contains("constant_images '99'"), "{e}");
}

#[test]
fn colmap_gauges_hold_what_they_say() {
    let s = scene(AnyModel::SimplePinhole, 12, 1, 9);
    for (gauge, dof_fixed) in [
        (lieba::GaugeMethod::TwoCamsFromWorld, 7),
        (lieba::GaugeMethod::ThreePoints, 9),
    ] {
        let o = Options { gauge, ..options() };
        let (summary, cp, _) = solve::<intrinsics::SimplePinhole>(&s, &o);
        let free = 6 * 12 + 1 + 3 * cp.problem.num_points();
        assert_eq!(summary.num_unknowns, free - dof_fixed, "{gauge:?}");
        assert!(summary.final_rms_px < 0.7, "{gauge:?}");
    }
}

#[test]
fn mixed_models_and_bad_parameter_counts_are_refused_by_name() {
    let mut s = scene(AnyModel::SimpleRadial, 4, 2, 1);
    s.cameras[1].model = AnyModel::Pinhole;
    s.cameras[1].params = vec![800.0, 800.0, 500.0, 400.0];
    let e = lieba::io::scene_model(&s).unwrap_err().to_string();
    assert!(
        e.contains("camera 1 is SIMPLE_RADIAL and camera 2 is PINHOLE"),
        "{e}"
    );
    let mut s = scene(AnyModel::SimpleRadial, 4, 1, 1);
    s.cameras[0].params.pop();
    let e = ColmapProblem::<ColmapCamera<intrinsics::SimpleRadial>>::new(&s, &Options::default())
        .err()
        .unwrap()
        .to_string();
    assert!(
        e.contains("SIMPLE_RADIAL has 4 parameters, the camera lists 3"),
        "{e}"
    );
    let _ = <lieba::camera::ColmapCamera<intrinsics::SimpleRadial> as CameraModel>::DIM;
}

/// Writes the synthetic scene of the tests as a COLMAP text model to
/// $LIEBA_WRITE_SCENE (for looking at it with the CLI or pycolmap).
#[test]
#[ignore]
fn write_the_synthetic_scene() {
    let dir = std::path::PathBuf::from(std::env::var("LIEBA_WRITE_SCENE").unwrap());
    let model: AnyModel = std::env::var("LIEBA_MODEL")
        .unwrap_or("SIMPLE_PINHOLE".into())
        .parse()
        .unwrap();
    let cams: usize = std::env::var("LIEBA_CAMERAS")
        .unwrap_or("1".into())
        .parse()
        .unwrap();
    std::fs::create_dir_all(&dir).unwrap();
    lieba::io::write_colmap_text(&dir, &scene(model, 12, cams, 3)).unwrap();
}
