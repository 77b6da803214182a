//! COLMAP models solved the way COLMAP's bundle adjuster sets them up
//! (io/colmap_problem.rs): one intrinsics block per COLMAP camera, shared
//! by its images; what is refined by COLMAP's options; written back.
//!
//! The scenes are synthetic: 12 images on a circle around 300 points, the
//! keypoints the true projections plus 0.5 px of noise, the start 2 % off
//! in focal length with perturbed poses and points.

use lieba::camera::{CameraModel, ColmapCamera, RigCamera};
use lieba::intrinsics::{self, AnyModel, Intrinsics};
use lieba::io::rigs::{Frame, Pose, Rig, Rigs, Sensor};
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

/// The pose (R, t) of image i of n on a circle of radius 5 around the
/// points, up and down by ±1, looking at the origin: strong perspective,
/// so that focal length and distance are told apart.
fn on_circle(i: usize, n: usize) -> (so3::Mat3, [f64; 3]) {
    let a = std::f64::consts::TAU * i as f64 / n as f64;
    let centre = [
        5.0 * a.sin(),
        (2 * (i % 2) as i32 - 1) as f64,
        -5.0 * a.cos(),
    ];
    let d = so3::dot(&centre, &centre).sqrt();
    let z = [-centre[0] / d, -centre[1] / d, -centre[2] / d];
    let x = so3::cross(&[0.0, 1.0, 0.0], &z);
    let nx = so3::dot(&x, &x).sqrt();
    let x = [x[0] / nx, x[1] / nx, x[2] / nx];
    let y = so3::cross(&z, &x);
    let r = [x, y, z]; // rows: the camera axes in the world frame
    let rc = so3::mul_vec(&r, &centre);
    (r, [-rc[0], -rc[1], -rc[2]])
}

/// The keypoints of image `id` at pose (r, t): the true projections of the
/// points in the 1000 × 800 image plus 0.5 px of noise, and now and then
/// one without a 3-D point; the tracks get their elements.
fn observe(
    model: AnyModel,
    truth: &[f64],
    (r, t): (&so3::Mat3, &[f64; 3]),
    points: &[[f64; 3]],
    id: u32,
    tracks: &mut [Vec<TrackElement>],
    rng: &mut Rng,
) -> Vec<Keypoint> {
    let mut keypoints = Vec::new();
    for (j, x) in points.iter().enumerate() {
        let q = so3::mul_vec(r, x);
        let p = [q[0] + t[0], q[1] + t[1], q[2] + t[2]];
        let Some(px) = model.img_from_cam(truth, p) else {
            continue;
        };
        if !(0.0..1000.0).contains(&px[0]) || !(0.0..800.0).contains(&px[1]) {
            continue;
        }
        tracks[j].push(TrackElement {
            image_id: id,
            keypoint: keypoints.len() as u32,
        });
        keypoints.push(Keypoint::new(
            Some([px[0] + 0.5 * rng.normal(), px[1] + 0.5 * rng.normal()]),
            Some(j as u64 + 1),
        ));
        if j % 7 == 0 {
            keypoints.push(Keypoint::new(
                Some([rng.uniform() * 1000.0, rng.uniform() * 800.0]),
                None,
            ));
        }
    }
    keypoints
}

/// `images` images of `cameras` COLMAP cameras (image i uses camera
/// i mod cameras), all of `model`.
fn scene(model: AnyModel, images: usize, cameras: usize, seed: u64) -> Scene {
    scene_posed(model, images, cameras, seed, |i| on_circle(i, images))
}

/// As [`scene`], image i at the true pose `pose(i)`.
fn scene_posed(
    model: AnyModel,
    images: usize,
    cameras: usize,
    seed: u64,
    pose: impl Fn(usize) -> (so3::Mat3, [f64; 3]),
) -> Scene {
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
        let (r, t) = pose(i);
        let keypoints = observe(
            model,
            &truth,
            (&r, &t),
            &points,
            i as u32 + 1,
            &mut tracks,
            &mut rng,
        );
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
/// $LIEBA_WRITE_SCENE (for looking at it with the CLI or pycolmap; a
/// scratch directory without it) and checks that it reads back whole.
#[test]
#[ignore]
fn write_the_synthetic_scene() {
    let dir = match std::env::var_os("LIEBA_WRITE_SCENE") {
        Some(d) => std::path::PathBuf::from(d),
        None => std::env::temp_dir().join(format!("lieba-synthetic-scene-{}", std::process::id())),
    };
    let model: AnyModel = std::env::var("LIEBA_MODEL")
        .unwrap_or("SIMPLE_PINHOLE".into())
        .parse()
        .unwrap();
    let cams: usize = std::env::var("LIEBA_CAMERAS")
        .unwrap_or("1".into())
        .parse()
        .unwrap();
    std::fs::create_dir_all(&dir).unwrap();
    let written = scene(model, 12, cams, 3);
    lieba::io::write_colmap_text(&dir, &written).unwrap();
    let back = lieba::io::read_colmap_text(&dir).unwrap();
    assert_eq!(back.images.len(), written.images.len());
    assert_eq!(back.points.len(), written.points.len());
    assert_eq!(back.cameras.len(), written.cameras.len());
}

#[test]
fn the_three_solvers_of_the_folded_system_reach_one_minimum() {
    let s = scene(AnyModel::OpenCv, 12, 2, 13);
    let cost = |solver: &str| {
        let mut o = options();
        o.set(
            "linear_solver",
            lieba::option_specs::Value::Text(solver.into()),
        )
        .unwrap();
        let (summary, _, _) = solve::<intrinsics::OpenCv>(&s, &o);
        assert_eq!(summary.linear_solver.word(), solver);
        summary.final_cost_px2
    };
    let dense = cost("dense");
    for solver in ["sparse", "iterative"] {
        let c = cost(solver);
        assert!(
            ((c - dense) / dense).abs() < 1e-8,
            "{solver}: {c} vs dense {dense}"
        );
    }
}

/// b ∘ a: the pose x ↦ R_b (R_a x + t_a) + t_b.
fn compose(b: &(so3::Mat3, [f64; 3]), a: &(so3::Mat3, [f64; 3])) -> (so3::Mat3, [f64; 3]) {
    let t = so3::mul_vec(&b.0, &a.1);
    (
        so3::mul(&b.0, &a.0),
        [t[0] + b.1[0], t[1] + b.1[1], t[2] + b.1[2]],
    )
}

fn perturbed(p: &(so3::Mat3, [f64; 3]), rng: &mut Rng) -> (so3::Mat3, [f64; 3]) {
    let w = [
        0.01 * rng.normal(),
        0.01 * rng.normal(),
        0.01 * rng.normal(),
    ];
    let t = p.1.map(|v| v + 0.02 * rng.normal());
    (so3::mul(&so3::exp(&w), &p.0), t)
}

fn pose_of(p: &Pose) -> (so3::Mat3, [f64; 3]) {
    (lieba::io::quaternion_to_matrix(&p.q), p.t)
}

/// The true sensor_from_rig of the rig scene's second camera.
fn true_sensor() -> (so3::Mat3, [f64; 3]) {
    (so3::exp(&[0.02, 0.15, -0.03]), [0.3, 0.02, 0.05])
}

/// A rig of two sensors (cameras 1, the reference, and 2) in `frames`
/// frames on the circle: image 2f + 1 is camera 1 in frame f + 1, image
/// 2f + 2 camera 2. The keypoints are the true projections plus noise; the
/// start has the frames' poses and sensor_from_rig perturbed, and the
/// images' poses composed from them.
fn rig_scene(model: AnyModel, frames: usize, seed: u64) -> Scene {
    let sensor = true_sensor();
    let mut s = scene_posed(model, 2 * frames, 2, seed, |i| {
        let f = on_circle(i / 2, frames);
        if i % 2 == 0 {
            f
        } else {
            compose(&sensor, &f)
        }
    });
    let mut rng = Rng(seed ^ 0x5eed);
    let sensor0 = perturbed(&sensor, &mut rng);
    let pose = |p: &(so3::Mat3, [f64; 3])| Pose {
        q: matrix_to_quaternion(&p.0),
        t: p.1,
    };
    let camera = |id| Sensor { kind: 0, id };
    let mut rigs = Rigs {
        rigs: vec![Rig {
            id: 1,
            reference: camera(1),
            sensors: vec![(camera(2), Some(pose(&sensor0)))],
        }],
        frames: Vec::new(),
    };
    for f in 0..frames {
        let start = perturbed(&on_circle(f, frames), &mut rng);
        for (k, p) in [start, compose(&sensor0, &start)].iter().enumerate() {
            let im = &mut s.images[2 * f + k];
            (im.q, im.t) = (matrix_to_quaternion(&p.0), p.1);
        }
        rigs.frames.push(Frame {
            id: f as u32 + 1,
            rig_id: 1,
            rig_from_world: pose(&start),
            data: vec![(camera(1), 2 * f as u64 + 1), (camera(2), 2 * f as u64 + 2)],
        });
    }
    s.rigs = Some(rigs);
    s
}

/// Solves a rig scene as rig cameras; returns the summary and the scene
/// written back.
fn solve_rig(scene: &Scene, options: &Options) -> (lieba::Summary, Scene) {
    let mut cp = ColmapProblem::<RigCamera<intrinsics::SimpleRadial>>::new(scene, options).unwrap();
    let summary = lieba::solve(&mut cp.problem, options).unwrap();
    let mut out = scene.clone();
    cp.write_back(&mut out).unwrap();
    (summary, out)
}

/// Every image's pose is sensor_from_rig ∘ rig_from_world of what was
/// written (to the rounding of the quaternions).
fn assert_rig_constraint(s: &Scene) {
    let rigs = s.rigs.as_ref().unwrap();
    let sensor = pose_of(&rigs.rigs[0].sensors[0].1.unwrap());
    for f in &rigs.frames {
        let frame = pose_of(&f.rig_from_world);
        for &(sn, image) in &f.data {
            let want = if sn.id == 1 {
                frame
            } else {
                compose(&sensor, &frame)
            };
            let im = &s.images[image as usize - 1];
            let r = lieba::io::quaternion_to_matrix(&im.q);
            for i in 0..3 {
                assert!(
                    (im.t[i] - want.1[i]).abs() < 1e-12,
                    "image {image}: t {:?} vs {:?}",
                    im.t,
                    want.1
                );
                for j in 0..3 {
                    assert!((r[i][j] - want.0[i][j]).abs() < 1e-12, "image {image}: R");
                }
            }
        }
    }
}

#[test]
fn a_rig_of_two_sensors_is_solved_to_the_noise_and_keeps_its_constraint() {
    let s = rig_scene(AnyModel::SimpleRadial, 8, 13);
    let (summary, out) = solve_rig(&s, &options());
    // 0.5 px of noise in x and y: a little below 0.707 px at the minimum.
    assert!(
        summary.final_rms_px < 0.71 && summary.final_rms_px > 0.6,
        "{}",
        summary.final_rms_px
    );
    // sensor_from_rig was refined, its rotation (free of the gauge) back
    // to the truth within 1e-3 rad.
    let rigs = out.rigs.as_ref().unwrap();
    let got = rigs.rigs[0].sensors[0].1.unwrap();
    assert_ne!(Some(got), s.rigs.as_ref().unwrap().rigs[0].sensors[0].1);
    let rel = so3::mul(&so3::transpose(&true_sensor().0), &pose_of(&got).0);
    let angle = so3::dot(&so3::log(&rel), &so3::log(&rel)).sqrt();
    assert!(angle < 1e-3, "sensor_from_rig off by {angle} rad");
    assert_rig_constraint(&out);
    let rms = out.reprojection().unwrap().rms;
    assert!(((rms - summary.final_rms_px) / rms).abs() < 1e-9, "{rms}");
    // The same through refine_scene's dispatch.
    struct Solve;
    impl lieba::refine::SolveColmap for Solve {
        fn solve(
            &mut self,
            problem: &mut dyn lieba::refine::AnyProblem,
            _: &[String],
            _: &[String],
        ) -> lieba::Result<lieba::Summary> {
            problem.solve(&options(), &mut |_| true)
        }
    }
    let mut again = s.clone();
    let (summary2, _) = lieba::refine::refine_scene(&mut again, &options(), &mut Solve).unwrap();
    assert_eq!(summary2.final_rms_px, summary.final_rms_px);
    assert_eq!(again.rigs, out.rigs);
}

#[test]
fn a_rig_without_sensor_from_rig_refined_holds_it_bit_for_bit() {
    let s = rig_scene(AnyModel::SimpleRadial, 8, 17);
    let options = Options {
        refine: Some(Refine {
            sensor_from_rig: false,
            ..Refine::COLMAP
        }),
        ..options()
    };
    let (summary, out) = solve_rig(&s, &options);
    // The held sensor_from_rig is the perturbed start (0.01 rad off, some
    // 8 px at f = 800): the minimum is above the noise, but it is one.
    assert!(
        matches!(
            summary.termination,
            lieba::Termination::FunctionTolerance { .. }
        ) && summary.final_rms_px < summary.initial_rms_px,
        "{:?} {} -> {}",
        summary.termination,
        summary.initial_rms_px,
        summary.final_rms_px
    );
    let (a, b) = (s.rigs.as_ref().unwrap(), out.rigs.as_ref().unwrap());
    assert_eq!(a.rigs, b.rigs);
    assert_ne!(a.frames[0].rig_from_world, b.frames[0].rig_from_world);
    assert_rig_constraint(&out);
    // A constant image holds its frame, and with it the frame's other
    // image, bit for bit.
    let options = Options {
        constant_images: vec![4],
        ..options
    };
    let (_, out) = solve_rig(&s, &options);
    let b = out.rigs.as_ref().unwrap();
    assert_eq!(a.frames[1], b.frames[1]);
    for i in [2, 3] {
        assert_eq!(
            (s.images[i].q, s.images[i].t),
            (out.images[i].q, out.images[i].t)
        );
    }
}

#[test]
fn a_solved_rig_is_written_and_read_again_in_text_and_binary() {
    let s = rig_scene(AnyModel::SimpleRadial, 6, 19);
    let (_, out) = solve_rig(&s, &options());
    for format in [lieba::io::Format::Colmap, lieba::io::Format::ColmapBin] {
        let dir = std::env::temp_dir().join(format!("lieba-rig-{}-{format}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        lieba::io::write_scene(&dir, format, &out).unwrap();
        let (back, _) = lieba::io::read_scene(&dir, format).unwrap();
        assert_eq!(back.rigs, out.rigs, "{format}");
        for (a, b) in back.images.iter().zip(&out.images) {
            assert_eq!((a.q, a.t), (b.q, b.t), "{format}");
        }
        std::fs::remove_dir_all(&dir).unwrap();
    }
}

#[test]
fn rigs_that_cannot_be_solved_are_refused_by_name() {
    let s = rig_scene(AnyModel::SimpleRadial, 4, 23);
    let err = |s: &Scene, o: &Options| {
        ColmapProblem::<RigCamera<intrinsics::SimpleRadial>>::new(s, o)
            .err()
            .unwrap()
            .to_string()
    };
    let e = ColmapProblem::<ColmapCamera<intrinsics::SimpleRadial>>::new(&s, &options())
        .err()
        .unwrap()
        .to_string();
    assert!(e.contains("rig 1 has 2 sensors"), "{e}");
    let mut unknown = s.clone();
    unknown.rigs.as_mut().unwrap().rigs[0].sensors[0].1 = None;
    let e = err(&unknown, &options());
    assert!(e.contains("HAS_POSE 0") && e.contains("camera 2"), "{e}");
    let mut lonely = s.clone();
    lonely.rigs.as_mut().unwrap().frames[3].data.pop();
    let e = err(&lonely, &options());
    assert!(e.contains("image 8") && e.contains("no frame"), "{e}");
    let axis = Options {
        gauge_axis: lieba::GaugeAxis::X,
        ..options()
    };
    let e = err(&s, &axis);
    assert!(e.contains("gauge_axis"), "{e}");
}

#[test]
fn two_cams_from_world_holds_frames_of_a_rig() {
    let s = rig_scene(AnyModel::SimpleRadial, 6, 29);
    let options = Options {
        gauge: lieba::GaugeMethod::TwoCamsFromWorld,
        ..options()
    };
    let cp = ColmapProblem::<RigCamera<intrinsics::SimpleRadial>>::new(&s, &options).unwrap();
    let line = cp
        .held
        .iter()
        .find(|l| l.contains("two-cams-from-world"))
        .unwrap();
    assert!(
        line.starts_with("pose of frame 1 (image 1) and translation"),
        "{line}"
    );
    assert!(line.contains("of frame 2 (image 3)"), "{line}");
    let (summary, out) = solve_rig(&s, &options);
    assert!(summary.final_rms_px < 0.71, "{}", summary.final_rms_px);
    assert_rig_constraint(&out);
}

#[test]
fn converting_a_model_with_rigs_to_bal_says_the_rigs_are_lost() {
    let mut s = scene(AnyModel::SimpleRadial, 4, 1, 1);
    s.rigs = Some(lieba::io::rigs::Rigs::default());
    let w = lieba::io::conversion_warnings(&s, lieba::io::Format::Bal).join("\n");
    assert!(w.contains("0 rigs and 0 frames"), "{w}");
    s.rigs = None;
    let w = lieba::io::conversion_warnings(&s, lieba::io::Format::Bal).join("\n");
    assert!(!w.contains("rigs"), "{w}");
}
