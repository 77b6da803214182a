//! A COLMAP model as a problem of the solver, set up the way COLMAP's
//! bundle adjuster sets it up (colmap/estimators/bundle_adjustment.cc), and
//! the solution written back.
//!
//! * Each image is a [`ColmapCamera<M>`]: its pose cam_from_world and a copy
//!   of its camera's intrinsics. The intrinsics of one COLMAP camera are one
//!   parameter block shared by every image that uses it
//!   ([`Problem::share_blocks`]), so they are refined once, from all those
//!   images, and the copies stay equal.
//! * What is refined follows COLMAP's `BundleAdjustmentOptions`
//!   ([`Refine`]): by default the focal length, the extra (distortion)
//!   parameters, the poses and the points, not the principal point. A
//!   model's metadata parameters (EQUIRECTANGULAR's image size) are never
//!   refined. `constant_images`, `constant_cameras` and `constant_points`
//!   hold chosen poses, intrinsics and points, by COLMAP id.
//! * The frame is free by default, as in COLMAP (the damping handles the
//!   seven unobservable freedoms); COLMAP's gauges TWO_CAMS_FROM_WORLD and
//!   THREE_POINTS are available (`gauge`), as is lieba's (`gauge_axis`).
//! * Written back: poses of the images whose pose was refined, the
//!   intrinsics of cameras that had a parameter refined, the positions and
//!   mean reprojection errors of the points in the problem. Everything else
//!   (ids, names, keypoints, colours, track order, what was held) is left
//!   untouched, bit for bit.
//!
//! Observations are gathered as for BAL ([`Scene::gather`]): several
//! keypoints of one image on one point become one observation at their
//! mean, points behind their camera are skipped, points left with one
//! observation are left out; each with a warning.

use super::scene::{quaternion_to_matrix, BalMapping, Pixels, Scene};
use crate::camera::colmap::INTRINSICS;
use crate::camera::{CameraModel, ColmapCamera};
use crate::error::{Error, Result};
use crate::intrinsics::{AnyModel, Intrinsics};
use crate::options::{GaugeMethod, Options, Refine};
use crate::problem::Problem;
use std::collections::HashMap;

/// A COLMAP model's problem in model `M`, and what it was made from.
pub struct ColmapProblem<M: Intrinsics> {
    pub problem: Problem<ColmapCamera<M>>,
    /// Which image and 3-D point each camera and point of the problem is.
    pub mapping: BalMapping,
    /// Per camera of the problem, whether its pose is held by the caller
    /// (a constant image, or poses not refined): not written back.
    pose_held: Vec<bool>,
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
    let used: std::collections::HashSet<u32> = scene.images.iter().map(|i| i.camera_id).collect();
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

impl<M: Intrinsics> ColmapProblem<M> {
    /// The problem of `scene`, whose cameras must all be of model `M`
    /// ([`scene_model`]), with what `options` says is refined.
    pub fn new(scene: &Scene, options: &Options) -> Result<Self> {
        let refine = options.refine.unwrap_or(Refine::COLMAP);
        if let Some(rig) = scene
            .rigs
            .as_ref()
            .and_then(|r| r.rigs.iter().find(|r| !r.sensors.is_empty()))
        {
            return Err(Error::InvalidProblem(format!(
                "rig {} has {} sensors: lieba does not solve rigs of several sensors yet (their \
                 sensor_from_rig constraint), and solving its images one by one would drop \
                 the constraint; refused rather than changed",
                rig.id,
                rig.sensors.len() + 1
            )));
        }
        for cam in &scene.cameras {
            if cam.params.len() != M::NUM_PARAMS {
                return Err(Error::InvalidProblem(format!(
                    "camera {}: model {} has {} parameters, the camera lists {}",
                    cam.id,
                    M::NAME,
                    M::NUM_PARAMS,
                    cam.params.len()
                )));
            }
        }
        let (mut problem, mapping, warnings) = scene.gather(|image, camera| {
            if camera.model.id() != M::MODEL_ID {
                return Err(Error::InvalidProblem(format!(
                    "camera {} is {}, not {}",
                    camera.id,
                    camera.model,
                    M::NAME
                )));
            }
            let r = quaternion_to_matrix(&image.q);
            Ok((
                ColmapCamera::<M>::new(r, image.t, &camera.params),
                Pixels::COLMAP,
            ))
        })?;
        let cam_of = scene.camera_index();
        let nc = problem.num_cameras();
        // Per problem camera, its COLMAP camera (index into scene.cameras).
        let camera_of: Vec<usize> = mapping
            .image_of_camera
            .iter()
            .map(|&ii| cam_of[&scene.images[ii].camera_id])
            .collect();
        // Blocks: pose κ is block κ, COLMAP camera i's intrinsics block nc + i.
        let block_of: Vec<u32> = (0..nc)
            .flat_map(|k| [k as u32, (nc + camera_of[k]) as u32])
            .collect();
        // Only cameras used by several images are shared blocks; when every
        // camera has one image, each image's parameters are its own and the
        // solver's unshared path (no folding) applies.
        let mut users = vec![0usize; scene.cameras.len()];
        for &ci in &camera_of {
            users[ci] += 1;
        }
        if users.iter().any(|&n| n > 1) {
            problem.share_blocks(&[INTRINSICS, M::NUM_PARAMS], &block_of)?;
        }

        let mut held = Vec::new();
        // Intrinsics: by parameter group, then whole cameras.
        let mut intrinsic_fixed = 0u32;
        let mut hold_group = |on: bool, idxs: &[usize], what: &str, why: &str| {
            if !on && !idxs.is_empty() {
                for &i in idxs {
                    intrinsic_fixed |= 1 << (INTRINSICS + i);
                }
                let names: Vec<&str> = idxs.iter().map(|&i| M::PARAM_NAMES[i]).collect();
                held.push(format!(
                    "{what} ({}) of every camera: {why}",
                    names.join(", ")
                ));
            }
        };
        let default = options.refine.is_none();
        let why = |default: bool, word: &str| {
            if default {
                format!(
                    "not refined by default (COLMAP's default; --refine with {word} refines it)"
                )
            } else {
                format!("not in --refine {refine}")
            }
        };
        hold_group(
            refine.focal_length,
            M::FOCAL_LENGTH_IDXS,
            "focal length",
            &why(default, "focal"),
        );
        hold_group(
            refine.principal_point,
            M::PRINCIPAL_POINT_IDXS,
            "principal point",
            &why(default, "principal-point"),
        );
        hold_group(
            refine.extra_params,
            M::EXTRA_PARAMS_IDXS,
            "extra parameters",
            &why(default, "extra"),
        );
        hold_group(
            false,
            M::METADATA_PARAMS_IDXS,
            "image size",
            "the model's metadata, never refined (as in COLMAP)",
        );
        let all_intrinsics = ((1u32 << M::NUM_PARAMS) - 1) << INTRINSICS;
        let pose_bits = (1u32 << INTRINSICS) - 1;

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
        let mut pose_held = vec![!refine.poses; nc];
        let mut intrinsics_refined = vec![false; scene.cameras.len()];
        for k in 0..nc {
            let ii = mapping.image_of_camera[k];
            let ci = camera_of[k];
            let mut mask = intrinsic_fixed;
            if constant_cameras.contains(&(scene.cameras[ci].id as u64)) {
                mask |= all_intrinsics;
            }
            if constant_images.contains(&(scene.images[ii].id as u64)) {
                pose_held[k] = true;
            }
            if pose_held[k] {
                mask |= pose_bits;
            }
            if mask & all_intrinsics != all_intrinsics {
                intrinsics_refined[ci] = true;
            }
            for b in 0..INTRINSICS + M::NUM_PARAMS {
                if mask & (1 << b) != 0 {
                    problem.fix(k, b)?;
                }
            }
        }
        if !refine.poses {
            held.push(format!(
                "poses of every image: {}",
                why(false, "poses").replace("not in", "poses not in")
            ));
        } else if !constant_images.is_empty() {
            held.push(format!(
                "poses of {}: --constant-images",
                crate::words::counted(constant_images.len(), "image")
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
            pose_held,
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
    /// (bench/COLMAP_BA_NOTES.md §3): images in ascending id; when two poses
    /// are already constant nothing more is held; when one is, it is the
    /// first camera, otherwise the first image's pose is held whole. Of the
    /// next image with a variable pose whose centre is not the first's, one
    /// translation component is held: the one of largest magnitude of its
    /// centre in the first camera's frame (COLMAP's index), in its own
    /// translation vector. Without such a pair, THREE_POINTS.
    fn two_cams_from_world(&mut self, scene: &Scene) -> Result<()> {
        let id = |k: usize| scene.images[self.mapping.image_of_camera[k]].id;
        let mut order: Vec<usize> = (0..self.problem.num_cameras()).collect();
        order.sort_by_key(|&k| id(k));
        let held: Vec<usize> = order
            .iter()
            .copied()
            .filter(|&k| self.pose_held[k])
            .collect();
        if held.len() >= 2 {
            self.held.push(
                "no gauge constants: two-cams-from-world finds two constant poses already".into(),
            );
            return Ok(());
        }
        let Some(&first) = held.first().or(order.first()) else {
            return Ok(());
        };
        let c1 = self.problem.cameras[first].centre();
        let second = order.iter().copied().find(|&k| {
            let c = self.problem.cameras[k].centre();
            k != first && !self.pose_held[k] && distance(&c, &c1) > 1e-9
        });
        let Some(second) = second else {
            return self.three_points(scene);
        };
        let p = &mut self.problem;
        if !self.pose_held[first] {
            for b in 0..INTRINSICS {
                p.fix(first, b)?;
            }
        }
        // Camera 2's centre in camera 1's frame: R₁ c₂ + t₁.
        let cam1 = &p.cameras[first];
        let c2 = p.cameras[second].centre();
        let q = crate::so3::mul_vec(&cam1.r, &c2);
        let v = [q[0] + cam1.t[0], q[1] + cam1.t[1], q[2] + cam1.t[2]];
        let j = (0..3)
            .max_by(|&a, &b| v[a].abs().total_cmp(&v[b].abs()))
            .unwrap_or(0);
        p.fix(second, 3 + j)?;
        self.held.push(format!(
            "pose of image {} and translation {} of image {}: the gauge two-cams-from-world",
            id(first),
            ["x", "y", "z"][j],
            id(second)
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
        let mut moved = std::collections::HashSet::new();
        for (k, cam) in self.problem.cameras.iter().enumerate() {
            let image = &mut scene.images[self.mapping.image_of_camera[k]];
            if !self.pose_held[k] {
                image.q = super::scene::matrix_to_quaternion(&cam.r);
                image.t = cam.t;
                moved.insert(image.id as u64);
            }
            let ci = cam_of[&image.camera_id];
            if self.intrinsics_refined[ci] {
                scene.cameras[ci].params = cam.intrinsics().to_vec();
            }
        }
        // Rigs of one sensor: a frame's rig_from_world is its image's pose
        // (sensor_from_rig is the identity for the reference sensor).
        if let Some(rigs) = &mut scene.rigs {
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
                        frame.rig_from_world = super::rigs::Pose { q, t };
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

/// Runs the solve of a COLMAP model's problem, whatever its camera model:
/// what [`refine_scene`] calls with the problem in the scene's model, what
/// it holds and why, and the warnings of its setup.
pub trait SolveColmap {
    fn solve<M: Intrinsics>(
        &mut self,
        problem: &mut Problem<ColmapCamera<M>>,
        held: &[String],
        warnings: &[String],
    ) -> Result<crate::Summary>;
}

/// Refines `scene` in place the way COLMAP's bundle adjuster would
/// ([`ColmapProblem`] in the scene's camera model, solved by `solver`,
/// written back). Returns the summary, with what was held
/// (`Summary::held`), and the setup's warnings.
pub fn refine_scene(
    scene: &mut Scene,
    options: &Options,
    solver: impl SolveColmap,
) -> Result<(crate::Summary, Vec<String>)> {
    struct Visit<'a, S> {
        scene: &'a mut Scene,
        options: &'a Options,
        solver: S,
    }
    impl<S: SolveColmap> crate::intrinsics::ModelVisitor for Visit<'_, S> {
        type Output = Result<(crate::Summary, Vec<String>)>;
        fn visit<M: Intrinsics>(mut self) -> Self::Output {
            let mut cp = ColmapProblem::<M>::new(self.scene, self.options)?;
            let mut summary = self.solver.solve(&mut cp.problem, &cp.held, &cp.warnings)?;
            summary.held = std::mem::take(&mut cp.held);
            cp.write_back(self.scene)?;
            Ok((summary, std::mem::take(&mut cp.warnings)))
        }
    }
    let model = scene_model(scene)?;
    model.visit(Visit {
        scene,
        options,
        solver,
    })
}
