//! A COLMAP model as a problem of the solver, set up the way COLMAP's
//! bundle adjuster sets it up (colmap/estimators/bundle_adjustment.cc), and
//! the solution written back.
//!
//! * Each image is a [`ColmapCamera<M>`]: its pose cam_from_world and a copy
//!   of its camera's intrinsics. The intrinsics of one COLMAP camera are one
//!   parameter block shared by every image that uses it
//!   ([`Problem::share_blocks`]), so they are refined once, from all those
//!   images, and the copies stay equal.
//! * In a model with a rig of several sensors each image is a
//!   [`RigCamera<M>`]: its frame's rig_from_world, its sensor's
//!   sensor_from_rig and the intrinsics, each a shared block (a frame's
//!   pose shared by the frame's images, a sensor's by all its images), so
//!   that cam_from_world = sensor_from_rig ∘ rig_from_world holds after the
//!   solve. A reference sensor's sensor_from_rig is the identity, held.
//!   Every image must be in a frame, every camera sensor's sensor_from_rig
//!   known and the reference sensor a camera; refused by name otherwise.
//! * What is refined follows COLMAP's `BundleAdjustmentOptions`
//!   ([`Refine`]): by default the focal length, the extra (distortion)
//!   parameters, the poses and the points, not the principal point. A
//!   model's metadata parameters (EQUIRECTANGULAR's image size) are never
//!   refined. `constant_images`, `constant_cameras` and `constant_points`
//!   hold chosen poses, intrinsics and points, by COLMAP id. With rigs,
//!   poses are frames' (`refine_rig_from_world`; a constant image holds
//!   its frame, as in COLMAP) and sensors' (`sensor_from_rig`).
//! * The frame is free by default, as in COLMAP (the damping handles the
//!   seven unobservable freedoms); COLMAP's gauges TWO_CAMS_FROM_WORLD and
//!   THREE_POINTS are available (`gauge`), as is lieba's (`gauge_axis`;
//!   not with rigs, whose gauge must act on frames).
//! * Written back: poses of the images whose pose was refined (with rigs:
//!   the composed pose of every image whose frame or sensor moved, and the
//!   frames' and refined sensors' poses in the rigs and frames), the
//!   intrinsics of cameras that had a parameter refined, the positions and
//!   mean reprojection errors of the points in the problem. Everything else
//!   (ids, names, keypoints, colours, track order, what was held) is left
//!   untouched, bit for bit.
//!
//! Observations are gathered as for BAL ([`Scene::gather`]), as COLMAP's
//! bundle adjuster has them: one residual per keypoint with a 3-D point
//! (several keypoints of one image on one point are several residuals); a
//! residual whose point is behind its camera is 0 while it is (COLMAP's
//! cost function), and counts; points seen by a single image, which
//! COLMAP's adjuster refuses, are left out; each with a warning.

use super::rigs::{Pose, Rigs, CAMERA};
use super::scene::{matrix_to_quaternion, quaternion_to_matrix, BalMapping, Pixels, Scene};
use crate::camera::{ColmapCamera, RigCamera};
use crate::error::{Error, Result};
use crate::intrinsics::{AnyModel, Intrinsics};
use crate::options::{GaugeAxis, GaugeMethod, Options, Refine};
use crate::problem::Problem;
use crate::so3::Mat3;
use std::collections::{HashMap, HashSet};

/// A camera of the solver that is one COLMAP image: a [`ColmapCamera`]
/// (the image's own pose) or a [`RigCamera`] (its frame's pose and its
/// sensor's sensor_from_rig). Both start their tangent vector with the
/// pose that the gauges and `constant_images` hold (ω at 0, t at 3): the
/// image's, or its frame's.
pub trait ImageCamera: crate::gauge::GaugeParams {
    type Model: Intrinsics;
    /// Whether the camera has a sensor_from_rig, the group at 6..12.
    const RIG: bool;
    /// Where the intrinsics start in the tangent vector.
    const INTRINSICS: usize;
    /// From its frame's pose, its sensor's (ignored without `RIG`) and the
    /// model's parameters.
    fn of_poses(frame: (Mat3, [f64; 3]), sensor: (Mat3, [f64; 3]), params: &[f64]) -> Self;
    /// The frame's pose (the image's own without `RIG`).
    fn frame_pose(&self) -> (Mat3, [f64; 3]);
    /// sensor_from_rig (the identity without `RIG`).
    fn sensor_pose(&self) -> (Mat3, [f64; 3]);
    /// The image's cam_from_world.
    fn cam_from_world(&self) -> (Mat3, [f64; 3]);
    fn params(&self) -> &[f64];
}

impl<M: Intrinsics> ImageCamera for ColmapCamera<M> {
    type Model = M;
    const RIG: bool = false;
    const INTRINSICS: usize = crate::camera::colmap::INTRINSICS;
    fn of_poses(frame: (Mat3, [f64; 3]), _: (Mat3, [f64; 3]), params: &[f64]) -> Self {
        ColmapCamera::new(frame.0, frame.1, params)
    }
    fn frame_pose(&self) -> (Mat3, [f64; 3]) {
        (self.r, self.t)
    }
    fn sensor_pose(&self) -> (Mat3, [f64; 3]) {
        (IDENTITY, [0.0; 3])
    }
    fn cam_from_world(&self) -> (Mat3, [f64; 3]) {
        (self.r, self.t)
    }
    fn params(&self) -> &[f64] {
        self.intrinsics()
    }
}

impl<M: Intrinsics> ImageCamera for RigCamera<M> {
    type Model = M;
    const RIG: bool = true;
    const INTRINSICS: usize = crate::camera::rig::INTRINSICS;
    fn of_poses(frame: (Mat3, [f64; 3]), sensor: (Mat3, [f64; 3]), params: &[f64]) -> Self {
        RigCamera::new(frame, sensor, params)
    }
    fn frame_pose(&self) -> (Mat3, [f64; 3]) {
        (self.r_f, self.t_f)
    }
    fn sensor_pose(&self) -> (Mat3, [f64; 3]) {
        (self.r_s, self.t_s)
    }
    fn cam_from_world(&self) -> (Mat3, [f64; 3]) {
        RigCamera::cam_from_world(self)
    }
    fn params(&self) -> &[f64] {
        self.intrinsics()
    }
}

const IDENTITY: Mat3 = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];

/// The pose parameters of a camera's tangent vector: the frame's (or the
/// image's), then a rig camera's sensor_from_rig.
const FRAME_BITS: u32 = (1 << 6) - 1;
const SENSOR_BITS: u32 = FRAME_BITS << 6;

/// A COLMAP model's problem, each image a camera `C` ([`ColmapCamera`] for
/// a model without rigs of several sensors, [`RigCamera`] with them), and
/// what it was made from.
pub struct ColmapProblem<C: ImageCamera> {
    pub problem: Problem<C>,
    /// Which image and 3-D point each camera and point of the problem is.
    pub mapping: BalMapping,
    /// Per camera of the problem, its pose: an index into `Rigs::frames`
    /// for a rig camera, into `Scene::images` otherwise.
    frame_of: Vec<usize>,
    /// Per pose, whether it is held by the caller (a constant image, or
    /// poses not refined): not written back.
    frame_held: Vec<bool>,
    /// Per camera of the problem, its sensor (an index into `sensors`),
    /// `None` for a rig's reference sensor and without rigs.
    sensor_of: Vec<Option<usize>>,
    /// The non-reference sensors: (index into `Rigs::rigs`, index into its
    /// `sensors`), and whether each is held.
    sensors: Vec<(usize, usize)>,
    sensor_held: Vec<bool>,
    /// Per COLMAP camera (index into `Scene::cameras`), whether any of its
    /// parameters is refined: only those are written back.
    intrinsics_refined: Vec<bool>,
    /// What is held and why, one line each, for the summary.
    pub held: Vec<String>,
    pub warnings: Vec<String>,
}

/// The one model of the cameras the scene's images use, or an error
/// naming two that differ (a problem is monomorphised over one model).
pub fn scene_model(scene: &Scene) -> Result<AnyModel> {
    let used: HashSet<u32> = scene.images.iter().map(|i| i.camera_id).collect();
    let mut models = scene.cameras.iter().filter(|c| used.contains(&c.id));
    let first = models.next().ok_or_else(|| {
        Error::InvalidProblem("no image uses a camera of the model: nothing to adjust".into())
    })?;
    if let Some(other) = models.find(|c| c.model != first.model) {
        return Err(Error::InvalidProblem(format!(
            "camera {} is {} and camera {} is {}: lieba adjusts a model whose cameras share one \
             camera model (convert the others, e.g. with COLMAP's image_undistorter)",
            first.id, first.model, other.id, other.model
        )));
    }
    Ok(first.model)
}

fn pose_of(p: &Pose) -> (Mat3, [f64; 3]) {
    (quaternion_to_matrix(&p.q), p.t)
}

/// Where each image's poses come from in a model with rigs.
struct RigIndex {
    /// Per scene image: its frame (index into `Rigs::frames`) and its
    /// sensor (index into the non-reference sensors), `None` for the
    /// reference sensor.
    of_image: Vec<(usize, Option<usize>)>,
    /// The non-reference sensors: (rig index, index into its `sensors`).
    sensors: Vec<(usize, usize)>,
}

impl RigIndex {
    /// Every image must be in a frame (COLMAP 4 puts each in one), every
    /// camera sensor of a rig of several must have a known sensor_from_rig,
    /// and such a rig's reference sensor must be a camera; refused by name
    /// otherwise.
    fn new(scene: &Scene, rigs: &Rigs) -> Result<Self> {
        let mut sensor_index: HashMap<(u32, u32), usize> = HashMap::new();
        let mut sensors = Vec::new();
        let mut reference: HashMap<u32, u32> = HashMap::new();
        for (ri, rig) in rigs.rigs.iter().enumerate() {
            if !rig.sensors.is_empty() && rig.reference.kind != CAMERA {
                return Err(Error::InvalidProblem(format!(
                    "rig {}: its reference sensor is not a camera (type {}, id {}): lieba \
                     solves rigs whose poses are those of a camera",
                    rig.id, rig.reference.kind, rig.reference.id
                )));
            }
            reference.insert(rig.id, rig.reference.id);
            for (si, (s, pose)) in rig.sensors.iter().enumerate() {
                if s.kind != CAMERA {
                    continue;
                }
                if pose.is_none() {
                    return Err(Error::InvalidProblem(format!(
                        "rig {}: the sensor_from_rig of camera {} is not known (HAS_POSE 0): \
                         lieba cannot solve its images",
                        rig.id, s.id
                    )));
                }
                sensor_index.insert((rig.id, s.id), sensors.len());
                sensors.push((ri, si));
            }
        }
        let mut in_frame: HashMap<u64, (usize, Option<usize>)> = HashMap::new();
        for (fi, frame) in rigs.frames.iter().enumerate() {
            for &(s, image) in &frame.data {
                if s.kind != CAMERA {
                    continue;
                }
                let sensor = if reference.get(&frame.rig_id) == Some(&s.id) {
                    None
                } else {
                    Some(sensor_index[&(frame.rig_id, s.id)])
                };
                in_frame.insert(image, (fi, sensor));
            }
        }
        let of_image = scene
            .images
            .iter()
            .map(|im| {
                in_frame.get(&(im.id as u64)).copied().ok_or_else(|| {
                    Error::InvalidProblem(format!(
                        "image {} ({}) is in no frame: in a model with rigs of several sensors \
                         lieba takes every pose from a frame (COLMAP 4 puts each image in one)",
                        im.id, im.name
                    ))
                })
            })
            .collect::<Result<_>>()?;
        Ok(RigIndex { of_image, sensors })
    }
}

impl<C: ImageCamera> ColmapProblem<C> {
    /// The problem of `scene`, whose cameras must all be of model `C::Model`
    /// ([`scene_model`]), with what `options` says is refined. A model with
    /// rigs of several sensors needs [`RigCamera`]s (the constraint
    /// cam_from_world = sensor_from_rig ∘ rig_from_world is kept by
    /// sharing the frame's and the sensor's poses); one without, either.
    pub fn new(scene: &Scene, options: &Options) -> Result<Self> {
        let refine = options.refine.unwrap_or(Refine::COLMAP);
        let rigs = scene.rigs.as_ref().filter(|_| C::RIG);
        if !C::RIG {
            if let Some(rig) = scene
                .rigs
                .as_ref()
                .and_then(|r| r.rigs.iter().find(|r| !r.sensors.is_empty()))
            {
                return Err(Error::InvalidProblem(format!(
                    "rig {} has {} sensors: its images are solved as rig cameras \
                     (ColmapProblem<RigCamera>, as refine_scene does); solving them one by one \
                     would drop the sensor_from_rig constraint",
                    rig.id,
                    rig.sensors.len() + 1
                )));
            }
        } else if rigs.is_none() {
            return Err(Error::InvalidProblem(
                "the model has no rigs: its images are solved as COLMAP cameras".into(),
            ));
        }
        if C::RIG && !matches!(options.gauge_axis, GaugeAxis::Auto | GaugeAxis::None) {
            return Err(Error::option(
                "gauge_axis",
                options.gauge_axis.word(),
                "auto or none for a model with rigs (lieba's gauge moves images, not frames; \
                 use gauge two-cams-from-world or three-points)",
            ));
        }
        for cam in &scene.cameras {
            if cam.params.len() != C::Model::NUM_PARAMS {
                return Err(Error::InvalidProblem(format!(
                    "camera {}: model {} has {} parameters, the camera lists {}",
                    cam.id,
                    C::Model::NAME,
                    C::Model::NUM_PARAMS,
                    cam.params.len()
                )));
            }
        }
        let index = rigs.map(|r| RigIndex::new(scene, r)).transpose()?;
        let image_index: HashMap<u32, usize> = scene
            .images
            .iter()
            .enumerate()
            .map(|(i, im)| (im.id, i))
            .collect();
        let (mut problem, mapping, warnings) = scene.gather(|image, camera| {
            if camera.model.id() != C::Model::MODEL_ID {
                return Err(Error::InvalidProblem(format!(
                    "camera {} is {}, not {}",
                    camera.id,
                    camera.model,
                    C::Model::NAME
                )));
            }
            let (frame, sensor) = match (&index, rigs) {
                (Some(index), Some(rigs)) => {
                    let (fi, s) = index.of_image[image_index[&image.id]];
                    let sensor = s.map_or((IDENTITY, [0.0; 3]), |s| {
                        let (ri, si) = index.sensors[s];
                        // RigIndex::new refused unknown sensor_from_rig.
                        pose_of(
                            &rigs.rigs[ri].sensors[si]
                                .1
                                .expect("a known sensor_from_rig"),
                        )
                    });
                    (pose_of(&rigs.frames[fi].rig_from_world), sensor)
                }
                _ => (
                    (quaternion_to_matrix(&image.q), image.t),
                    (IDENTITY, [0.0; 3]),
                ),
            };
            Ok((C::of_poses(frame, sensor, &camera.params), Pixels::COLMAP))
        })?;
        let cam_of = scene.camera_index();
        let nc = problem.num_cameras();
        // Per problem camera, its COLMAP camera (index into scene.cameras).
        let camera_of: Vec<usize> = mapping
            .image_of_camera
            .iter()
            .map(|&ii| cam_of[&scene.images[ii].camera_id])
            .collect();
        let (frame_of, sensor_of, sensors, num_frames): (Vec<usize>, Vec<Option<usize>>, _, _) =
            match &index {
                Some(index) => (
                    mapping
                        .image_of_camera
                        .iter()
                        .map(|&ii| index.of_image[ii].0)
                        .collect(),
                    mapping
                        .image_of_camera
                        .iter()
                        .map(|&ii| index.of_image[ii].1)
                        .collect(),
                    index.sensors.clone(),
                    rigs.map_or(0, |r| r.frames.len()),
                ),
                None => (
                    mapping.image_of_camera.clone(),
                    vec![None; nc],
                    Vec::new(),
                    scene.images.len(),
                ),
            };
        let ns = sensors.len();
        // Blocks: the frame's pose (the image's, without rigs), then a rig
        // camera's sensor_from_rig (a block of its own per image for the
        // reference sensor, held at the identity), then COLMAP camera i's
        // intrinsics.
        let intrinsics_block = |k: usize| (num_frames + ns + nc + camera_of[k]) as u32;
        let block_of: Vec<u32> = (0..nc)
            .flat_map(|k| {
                let sensor = sensor_of[k].unwrap_or(ns + k);
                let frame = frame_of[k] as u32;
                if C::RIG {
                    vec![frame, (num_frames + sensor) as u32, intrinsics_block(k)]
                } else {
                    vec![frame, intrinsics_block(k)]
                }
            })
            .collect();
        // Only cameras used by several images are shared blocks; when every
        // camera has one image (and no rig ties poses), each image's
        // parameters are its own and the solver's unshared path (no
        // folding) applies.
        let mut users = vec![0usize; scene.cameras.len()];
        for &ci in &camera_of {
            users[ci] += 1;
        }
        let n = C::Model::NUM_PARAMS;
        if C::RIG {
            problem.share_blocks(&[6, 6, n], &block_of)?;
        } else if users.iter().any(|&n| n > 1) {
            problem.share_blocks(&[6, n], &block_of)?;
        }

        let mut held = Vec::new();
        let intrinsic_fixed = hold_intrinsics::<C>(refine, options.refine.is_none(), &mut held);
        let all_intrinsics = ((1u32 << n) - 1) << C::INTRINSICS;

        let constant_cameras = lookup(
            "constant_cameras",
            &options.constant_cameras,
            scene.cameras.iter().map(|c| c.id as u64),
        )?;
        let constant_images = lookup(
            "constant_images",
            &options.constant_images,
            scene.images.iter().map(|im| im.id as u64),
        )?;
        // A constant image holds its pose, which for a rig camera is its
        // frame's (as COLMAP holds frames): every image of the frame.
        let mut frame_held = vec![!refine.poses; num_frames];
        for k in 0..nc {
            if constant_images.contains(&(scene.images[mapping.image_of_camera[k]].id as u64)) {
                frame_held[frame_of[k]] = true;
            }
        }
        // As COLMAP: a rig whose reference sensor has no image in the
        // problem has its sensors held, or their poses relative to each
        // other would be free.
        let mut sensor_held = vec![!refine.sensor_from_rig; ns];
        if let Some(rigs) = rigs {
            let mut has_reference = vec![false; rigs.rigs.len()];
            let rig_index: HashMap<u32, usize> = rigs
                .rigs
                .iter()
                .enumerate()
                .map(|(i, r)| (r.id, i))
                .collect();
            for k in 0..nc {
                if sensor_of[k].is_none() {
                    has_reference[rig_index[&rigs.frames[frame_of[k]].rig_id]] = true;
                }
            }
            for (s, &(ri, _)) in sensors.iter().enumerate() {
                if !has_reference[ri] && !sensor_held[s] {
                    sensor_held[s] = true;
                    held.push(format!(
                        "sensor_from_rig of camera {} of rig {}: the rig's reference sensor has \
                         no image in the problem (as COLMAP)",
                        rigs.rigs[ri].sensors[sensors[s].1].0.id, rigs.rigs[ri].id
                    ));
                }
            }
        }
        let mut intrinsics_refined = vec![false; scene.cameras.len()];
        for k in 0..nc {
            let ci = camera_of[k];
            let mut mask = intrinsic_fixed;
            if constant_cameras.contains(&(scene.cameras[ci].id as u64)) {
                mask |= all_intrinsics;
            }
            if frame_held[frame_of[k]] {
                mask |= FRAME_BITS;
            }
            if C::RIG && sensor_of[k].map_or(true, |s| sensor_held[s]) {
                mask |= SENSOR_BITS;
            }
            if mask & all_intrinsics != all_intrinsics {
                intrinsics_refined[ci] = true;
            }
            for b in 0..C::DIM {
                if mask & (1 << b) != 0 {
                    problem.fix(k, b)?;
                }
            }
        }
        let poses = if C::RIG { "frame poses" } else { "poses" };
        if !refine.poses {
            held.push(format!(
                "{poses} of every image: {}",
                why(refine, false, "poses").replace("not in", "poses not in")
            ));
        } else if !constant_images.is_empty() {
            held.push(format!(
                "{poses} of {}: --constant-images",
                crate::words::counted(constant_images.len(), "image")
            ));
        }
        if C::RIG && !refine.sensor_from_rig && ns > 0 {
            held.push(format!(
                "sensor_from_rig of every sensor: {}",
                why(refine, false, "sensor-from-rig").replace("not in", "sensor-from-rig not in")
            ));
        }
        if !constant_cameras.is_empty() {
            held.push(format!(
                "intrinsics of {}: --constant-cameras",
                crate::words::counted(constant_cameras.len(), "camera")
            ));
        }

        // Points.
        let constant_points = lookup(
            "constant_points",
            &options.constant_points,
            scene.points.iter().map(|p| p.id),
        )?;
        let mut num_held_points = 0;
        for (a, &pi) in mapping.point_of.iter().enumerate() {
            if !refine.points || constant_points.contains(&scene.points[pi].id) {
                problem.fix_point(a)?;
                num_held_points += 1;
            }
        }
        if !refine.points {
            held.push("every 3-D point: points not in --refine".to_string());
        } else if num_held_points > 0 {
            held.push(format!(
                "{}: --constant-points",
                crate::words::counted(num_held_points, "3-D point")
            ));
        }

        let mut out = ColmapProblem {
            problem,
            mapping,
            frame_of,
            frame_held,
            sensor_of,
            sensors,
            sensor_held,
            intrinsics_refined,
            held,
            warnings,
        };
        out.fix_gauge(scene, options.gauge)?;
        Ok(out)
    }

    /// COLMAP's gauges, by the constants they add.
    fn fix_gauge(&mut self, scene: &Scene, gauge: GaugeMethod) -> Result<()> {
        match gauge {
            GaugeMethod::Lieba => Ok(()),
            GaugeMethod::TwoCamsFromWorld => self.two_cams_from_world(scene),
            GaugeMethod::ThreePoints => self.three_points(scene),
        }
    }

    /// TWO_CAMS_FROM_WORLD, as COLMAP 4.2's `FixGaugeWithTwoCamsFromWorld`
    /// (bench/COLMAP_BA_NOTES.md §3), on frames (an image's own pose
    /// without rigs): images in ascending id, only those whose sensor
    /// qualifies (a rig's reference sensor, or one whose sensor_from_rig
    /// is held); when two of their frames are already constant nothing
    /// more is held; when one is, it is the first, otherwise the first
    /// image's frame is held whole. Of the next image in another frame
    /// with a variable pose whose origin is not the first's, one
    /// translation component of its frame is held: the one of largest
    /// magnitude of its origin in the first frame's axes (COLMAP's index),
    /// in its own translation vector. Without such a pair, THREE_POINTS.
    fn two_cams_from_world(&mut self, scene: &Scene) -> Result<()> {
        let id = |k: usize| scene.images[self.mapping.image_of_camera[k]].id;
        let qualifies = |k: usize| self.sensor_of[k].map_or(true, |s| self.sensor_held[s]);
        let mut order: Vec<usize> = (0..self.problem.num_cameras())
            .filter(|&k| qualifies(k))
            .collect();
        order.sort_by_key(|&k| id(k));
        let mut held: Vec<usize> = Vec::new();
        for &k in &order {
            let f = self.frame_of[k];
            if self.frame_held[f] && held.iter().all(|&h| self.frame_of[h] != f) {
                held.push(k);
            }
        }
        if held.len() >= 2 {
            self.held.push(
                "no gauge constants: two-cams-from-world finds two constant poses already".into(),
            );
            return Ok(());
        }
        let Some(&first) = held.first().or(order.first()) else {
            return self.three_points(scene);
        };
        let origin = |k: usize| {
            let (r, t) = self.problem.cameras[k].frame_pose();
            let c = crate::so3::mul_t_vec(&r, &t);
            [-c[0], -c[1], -c[2]]
        };
        let c1 = origin(first);
        let second = order.iter().copied().find(|&k| {
            let f = self.frame_of[k];
            f != self.frame_of[first] && !self.frame_held[f] && distance(&origin(k), &c1) > 1e-9
        });
        let Some(second) = second else {
            return self.three_points(scene);
        };
        let c2 = origin(second);
        let p = &mut self.problem;
        if !self.frame_held[self.frame_of[first]] {
            for b in 0..6 {
                p.fix(first, b)?;
            }
        }
        // Frame 2's origin in frame 1's axes: R₁ c₂ + t₁.
        let (r1, t1) = p.cameras[first].frame_pose();
        let q = crate::so3::mul_vec(&r1, &c2);
        let v = [q[0] + t1[0], q[1] + t1[1], q[2] + t1[2]];
        let j = (0..3)
            .max_by(|&a, &b| v[a].abs().total_cmp(&v[b].abs()))
            .unwrap_or(0);
        p.fix(second, 3 + j)?;
        let name = |k: usize| match &scene.rigs {
            Some(r) if C::RIG => {
                format!("frame {} (image {})", r.frames[self.frame_of[k]].id, id(k))
            }
            _ => format!("image {}", id(k)),
        };
        self.held.push(format!(
            "pose of {} and translation {} of {}: the gauge two-cams-from-world",
            name(first),
            ["x", "y", "z"][j],
            name(second)
        ));
        Ok(())
    }

    /// THREE_POINTS, as COLMAP's `FixGaugeWithThreePoints`: points already
    /// constant count first; then points are held, in id order, while each
    /// raises the rank of the matrix of the held points' positions, until
    /// three are held. (COLMAP takes them in hash-map order; it holds 9
    /// coordinates for a 7-dof gauge, so the minimum depends on which.)
    fn three_points(&mut self, scene: &Scene) -> Result<()> {
        let p = &mut self.problem;
        let mut basis: Vec<[f64; 3]> = Vec::new();
        let add = |x: &[f64; 3], basis: &mut Vec<[f64; 3]>| -> bool {
            // Gram–Schmidt: does x raise the rank of the span?
            let mut r = *x;
            for b in basis.iter() {
                let d = crate::so3::dot(&r, b);
                r = [r[0] - d * b[0], r[1] - d * b[1], r[2] - d * b[2]];
            }
            let n = crate::so3::dot(&r, &r).sqrt();
            let scale = crate::so3::dot(x, x).sqrt();
            if n > 1e-9 * scale.max(f64::MIN_POSITIVE) && basis.len() < 3 {
                basis.push([r[0] / n, r[1] / n, r[2] / n]);
                true
            } else {
                false
            }
        };
        let mut constant = 0;
        for a in 0..p.num_points() {
            if p.fixed_points()[a] {
                constant += 1;
                add(&p.points[a].clone(), &mut basis);
            }
        }
        let mut order: Vec<usize> = (0..p.num_points()).collect();
        order.sort_by_key(|&a| scene.points[self.mapping.point_of[a]].id);
        let mut chosen = Vec::new();
        for a in order {
            if constant + chosen.len() >= 3 {
                break;
            }
            if !p.fixed_points()[a] && add(&p.points[a].clone(), &mut basis) {
                chosen.push(a);
            }
        }
        if constant + chosen.len() < 3 {
            return Err(Error::InvalidProblem(
                "the gauge three-points needs three 3-D points whose positions are linearly \
                 independent"
                    .into(),
            ));
        }
        for &a in &chosen {
            p.fix_point(a)?;
        }
        let ids: Vec<String> = chosen
            .iter()
            .map(|&a| scene.points[self.mapping.point_of[a]].id.to_string())
            .collect();
        if !ids.is_empty() {
            self.held.push(format!(
                "3-D points {}: the gauge three-points",
                ids.join(", ")
            ));
        }
        Ok(())
    }

    /// Writes the solved values back into `scene` (see the module
    /// documentation for what is written and what is left alone).
    pub fn write_back(&self, scene: &mut Scene) -> Result<()> {
        let cam_of = scene.camera_index();
        let mut moved = HashSet::new();
        for (k, cam) in self.problem.cameras.iter().enumerate() {
            let frame_moved = !self.frame_held[self.frame_of[k]];
            let sensor = self.sensor_of[k];
            let sensor_moved = sensor.is_some_and(|s| !self.sensor_held[s]);
            let image = &mut scene.images[self.mapping.image_of_camera[k]];
            if frame_moved || sensor_moved {
                let (r, t) = cam.cam_from_world();
                image.q = matrix_to_quaternion(&r);
                image.t = t;
                moved.insert(image.id as u64);
            }
            let ci = cam_of[&image.camera_id];
            if self.intrinsics_refined[ci] {
                scene.cameras[ci].params = cam.params().to_vec();
            }
            // A rig camera's frame and sensor poses: every copy is equal.
            if let (true, Some(rigs)) = (C::RIG, &mut scene.rigs) {
                let pose = |(r, t): (Mat3, [f64; 3])| Pose {
                    q: matrix_to_quaternion(&r),
                    t,
                };
                if frame_moved {
                    rigs.frames[self.frame_of[k]].rig_from_world = pose(cam.frame_pose());
                }
                if let (true, Some(s)) = (sensor_moved, sensor) {
                    let (ri, si) = self.sensors[s];
                    rigs.rigs[ri].sensors[si].1 = Some(pose(cam.sensor_pose()));
                }
            }
        }
        // Rigs of one sensor without rig cameras: a frame's rig_from_world
        // is its image's pose (sensor_from_rig is the identity for the
        // reference sensor).
        if let (false, Some(rigs)) = (C::RIG, &mut scene.rigs) {
            let pose_of: HashMap<u64, ([f64; 4], [f64; 3])> = scene
                .images
                .iter()
                .map(|im| (im.id as u64, (im.q, im.t)))
                .collect();
            let reference: HashMap<u32, super::rigs::Sensor> =
                rigs.rigs.iter().map(|r| (r.id, r.reference)).collect();
            for frame in &mut rigs.frames {
                let Some(&ref_sensor) = reference.get(&frame.rig_id) else {
                    continue;
                };
                if let Some((_, image)) = frame.data.iter().find(|(s, _)| *s == ref_sensor) {
                    if let (true, Some(&(q, t))) = (moved.contains(image), pose_of.get(image)) {
                        frame.rig_from_world = Pose { q, t };
                    }
                }
            }
        }
        let fixed = self.problem.fixed_points();
        for (a, &pi) in self.mapping.point_of.iter().enumerate() {
            if !fixed[a] {
                scene.points[pi].xyz = self.problem.points[a];
            }
        }
        scene.update_errors(&self.mapping.point_of)
    }
}

/// Why a parameter is held: COLMAP's default, or not asked for.
fn why(refine: Refine, default: bool, word: &str) -> String {
    if default {
        format!("not refined by default (COLMAP's default; --refine with {word} refines it)")
    } else {
        format!("not in --refine {refine}")
    }
}

/// The mask of the intrinsics that `refine` holds in every camera (by
/// parameter group), each group named in `held`.
fn hold_intrinsics<C: ImageCamera>(refine: Refine, default: bool, held: &mut Vec<String>) -> u32 {
    let mut fixed = 0u32;
    let mut hold_group = |on: bool, idxs: &[usize], what: &str, why: &str| {
        if !on && !idxs.is_empty() {
            for &i in idxs {
                fixed |= 1 << (C::INTRINSICS + i);
            }
            let names: Vec<&str> = idxs.iter().map(|&i| C::Model::PARAM_NAMES[i]).collect();
            held.push(format!(
                "{what} ({}) of every camera: {why}",
                names.join(", ")
            ));
        }
    };
    hold_group(
        refine.focal_length,
        C::Model::FOCAL_LENGTH_IDXS,
        "focal length",
        &why(refine, default, "focal"),
    );
    hold_group(
        refine.principal_point,
        C::Model::PRINCIPAL_POINT_IDXS,
        "principal point",
        &why(refine, default, "principal-point"),
    );
    hold_group(
        refine.extra_params,
        C::Model::EXTRA_PARAMS_IDXS,
        "extra parameters",
        &why(refine, default, "extra"),
    );
    hold_group(
        false,
        C::Model::METADATA_PARAMS_IDXS,
        "image size",
        "the model's metadata, never refined (as in COLMAP)",
    );
    fixed
}

/// The ids of `wanted` that `have` has, or an error naming the first
/// that it has not.
fn lookup(
    name: &'static str,
    wanted: &[u64],
    have: impl Iterator<Item = u64>,
) -> Result<std::collections::HashSet<u64>> {
    let have: std::collections::HashSet<u64> = have.collect();
    if let Some(missing) = wanted.iter().find(|id| !have.contains(id)) {
        return Err(Error::option(
            name,
            missing,
            "ids that the model has (this one it has not)",
        ));
    }
    Ok(wanted.iter().copied().collect())
}

fn distance(a: &[f64; 3], b: &[f64; 3]) -> f64 {
    let d = [a[0] - b[0], a[1] - b[1], a[2] - b[2]];
    crate::so3::dot(&d, &d).sqrt()
}

/// Something done with the problem type of a COLMAP model: [`ColmapCamera`]
/// or [`RigCamera`] of its camera model ([`visit_colmap`]).
pub trait VisitColmap {
    type Output;
    fn visit<C: ImageCamera>(self) -> Self::Output;
}

/// Calls `v.visit::<C>()` with the problem type of `scene`: [`RigCamera`]s
/// of its camera model when it has a rig of several sensors,
/// [`ColmapCamera`]s otherwise.
pub fn visit_colmap<V: VisitColmap>(scene: &Scene, v: V) -> Result<V::Output> {
    Ok(ColmapKind::of(scene)?.visit(v))
}

/// The problem type of a scene, known before a visitor borrows it
/// ([`visit_colmap`] for one that only reads it).
#[derive(Clone, Copy, Debug)]
pub struct ColmapKind {
    model: AnyModel,
    rig: bool,
}

impl ColmapKind {
    pub fn of(scene: &Scene) -> Result<ColmapKind> {
        Ok(ColmapKind {
            model: scene_model(scene)?,
            rig: has_rig(scene),
        })
    }

    pub fn visit<V: VisitColmap>(self, v: V) -> V::Output {
        visit_model(self.model, self.rig, v)
    }
}

fn has_rig(scene: &Scene) -> bool {
    scene
        .rigs
        .as_ref()
        .is_some_and(|r| r.has_multi_sensor_rig())
}

fn visit_model<V: VisitColmap>(model: AnyModel, rig: bool, v: V) -> V::Output {
    struct Model<V> {
        v: V,
        rig: bool,
    }
    impl<V: VisitColmap> crate::intrinsics::ModelVisitor for Model<V> {
        type Output = V::Output;
        fn visit<M: Intrinsics>(self) -> V::Output {
            if self.rig {
                self.v.visit::<RigCamera<M>>()
            } else {
                self.v.visit::<ColmapCamera<M>>()
            }
        }
    }
    model.visit(Model { v, rig })
}
