//! A neutral reconstruction, the meeting point of every format: COLMAP
//! cameras, images and 3-D points, which BAL and Bundler files map into
//! without loss of the numbers they carry.
//!
//! Conventions (COLMAP's): an image's pose is world-to-camera,
//! x_cam = R X + t with R from the unit quaternion q = (w, x, y, z); pixels
//! have their origin at the top-left corner, y down, and a camera projects
//!
//! ```text
//!     u = x_cam.xy / x_cam.z,   pixel = f (1 + k1 |u|² + k2 |u|⁴) u + c.
//! ```
//!
//! # Scene → BAL
//!
//! The BAL camera (camera/bal.rs) projects P = R_b X + t_b,
//! p = −P.xy / P.z, x = f (1 + k1 |p|² + k2 |p|⁴) p, origin at the
//! principal point, y up. With D = diag(1, −1, −1),
//!
//! ```text
//!     R_b = D R,   t_b = D t,   observation (x − cx, −(y − cy)),
//! ```
//!
//! P = D x_cam = (x, −y, −z), so p = (x/z, −y/z) = (u1, −u2), and the BAL
//! prediction f d p equals the COLMAP pixel minus c with y negated: the two
//! agree exactly (checked numerically in the tests). D is its own inverse,
//! so the write-back is R = D R_b, t = D t_b. A point is in front of the
//! COLMAP camera (x_cam.z > 0) exactly when it is in front of the BAL
//! camera (P.z < 0).
//!
//! SIMPLE_PINHOLE (f, cx, cy), PINHOLE (fx, fy, cx, cy) with fx = fy,
//! SIMPLE_RADIAL (f, cx, cy, k) and RADIAL (f, cx, cy, k1, k2) map to one
//! BAL camera per image. The principal point is not a BAL parameter, so it
//! stays fixed (COLMAP's own bundle adjuster does not refine it by
//! default); distortion terms the model lacks are held at 0. A COLMAP
//! camera shared by several images has its f, k1, k2 held fixed in every
//! image, so that the copies stay equal and the write-back is exact.
//!
//! # BAL → Scene
//!
//! A BAL file has no image sizes, names or colours. Each BAL camera k
//! becomes image k + 1 with its own RADIAL camera k + 1 of width
//! w = 2⌈max |x|⌉ and height h = 2⌈max |y|⌉ over its observations (at least
//! 2), principal point (w/2, h/2), so that every observation lies inside
//! the image; point j becomes 3-D point j + 1. Going back gives the same
//! BAL numbers up to the rounding of x + cx − cx (an ulp of the pixel
//! coordinate) and of the rotation's round trip through a quaternion.
//! Each image's keypoints are its observations in the order of their
//! points (a bundle file's keys, where it has them: see bundler.rs).
//!
//! What a reader makes up this way — sizes, names, camera models, ids,
//! keypoint indices — is recorded in [`Scene::invented`] with how, and
//! the writers of formats that carry it say so (format.rs).

use super::text::{agree, count};
use crate::camera::bal::{F, K1, K2};
use crate::camera::{BalCamera, CameraModel};
use crate::error::{Error, Result};
use crate::problem::{Observation, Problem};
use crate::so3::Mat3;
use std::collections::HashMap;

/// COLMAP's camera models: every model of pycolmap 4.2, with COLMAP's
/// names, ids and parameter order ([`crate::intrinsics`]).
pub use crate::intrinsics::AnyModel as ColmapModel;

/// A COLMAP camera (intrinsics, possibly shared by several images).
#[derive(Clone, Debug, PartialEq)]
pub struct SceneCamera {
    pub id: u32,
    pub model: ColmapModel,
    pub width: u64,
    pub height: u64,
    /// `model.num_params()` numbers in COLMAP's order (f or fx fy, cx cy, …).
    pub params: Vec<f64>,
}

/// A 2-D keypoint of an image, in pixels, and the 3-D point it observes.
/// Its index (COLMAP's POINT2D_IDX, Bundler's key) is its position in the
/// image's list.
///
/// 24 bytes: a keypoint is one of a model's most numerous records, and a
/// COLMAP keypoint or Bundler view takes as little as 7 bytes of text
/// (issue 15's memory bound: options took 40).
#[derive(Clone, Copy)]
pub struct Keypoint {
    /// NaN when not placed (see [`Keypoint::xy`]); readers refuse
    /// non-finite pixels, so NaN marks only that.
    xy: [f64; 2],
    /// [`NO_POINT`] when it observes none.
    point3d: u64,
}

/// COLMAP's invalid 3-D point id (`kInvalidPoint3DId`, written −1): a
/// keypoint that observes no 3-D point. No reader returns it as an id.
const NO_POINT: u64 = u64::MAX;

impl Keypoint {
    /// A keypoint at `xy` (`None`: not placed) observing `point3d`. Panics
    /// if `xy` is not finite or `point3d` is `u64::MAX` (COLMAP's "none").
    pub fn new(xy: Option<[f64; 2]>, point3d: Option<u64>) -> Keypoint {
        let mut kp = Keypoint {
            xy: [f64::NAN; 2],
            point3d: NO_POINT,
        };
        kp.set_xy(xy);
        kp.set_point3d(point3d);
        kp
    }

    /// Its pixel; `None` when the source gives the index but not the
    /// position: a bundle file lists only the keys its views use, so the
    /// keys between them (in the image's `.key` file) have no position
    /// here, and no 3-D point.
    pub fn xy(&self) -> Option<[f64; 2]> {
        (!self.xy[0].is_nan()).then_some(self.xy)
    }

    /// The 3-D point it observes.
    pub fn point3d(&self) -> Option<u64> {
        (self.point3d != NO_POINT).then_some(self.point3d)
    }

    pub fn set_xy(&mut self, xy: Option<[f64; 2]>) {
        self.xy = match xy {
            Some(xy) => {
                assert!(xy.iter().all(|v| v.is_finite()), "a non-finite keypoint");
                xy
            }
            None => [f64::NAN; 2],
        };
    }

    pub fn set_point3d(&mut self, point3d: Option<u64>) {
        self.point3d = match point3d {
            Some(p) => {
                assert_ne!(p, NO_POINT, "u64::MAX is COLMAP's invalid point id");
                p
            }
            None => NO_POINT,
        };
    }
}

impl PartialEq for Keypoint {
    fn eq(&self, other: &Keypoint) -> bool {
        self.xy() == other.xy() && self.point3d() == other.point3d()
    }
}

impl std::fmt::Debug for Keypoint {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Keypoint")
            .field("xy", &self.xy())
            .field("point3d", &self.point3d())
            .finish()
    }
}

/// An image: its pose (world to camera) and keypoints.
#[derive(Clone, Debug, PartialEq)]
pub struct SceneImage {
    pub id: u32,
    pub name: String,
    pub camera_id: u32,
    /// Unit quaternion (w, x, y, z) of R in x_cam = R X + t.
    pub q: [f64; 4],
    pub t: [f64; 3],
    pub keypoints: Vec<Keypoint>,
}

/// One element of a 3-D point's track: keypoint `keypoint` of image
/// `image_id`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct TrackElement {
    pub image_id: u32,
    pub keypoint: u32,
}

/// A 3-D point.
#[derive(Clone, Debug, PartialEq)]
pub struct ScenePoint {
    pub id: u64,
    pub xyz: [f64; 3],
    /// `None` when the source has no colours (BAL).
    pub rgb: Option<[u8; 3]>,
    /// Mean reprojection error over the track, pixels (COLMAP's ERROR;
    /// −1 when unknown).
    pub error: f64,
    pub track: Vec<TrackElement>,
}

/// A reconstruction in COLMAP's terms; see the module documentation.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Scene {
    pub cameras: Vec<SceneCamera>,
    pub images: Vec<SceneImage>,
    pub points: Vec<ScenePoint>,
    /// What the reader made up because its format does not carry it.
    pub invented: Invented,
    /// COLMAP 4's rigs and frames, when the model has them.
    pub rigs: Option<super::rigs::Rigs>,
}

/// What a reader made up for a [`Scene`] because its format does not
/// carry it, each with how it was made (`None`: read from the file). The
/// writers of formats that do carry a field say so when they write it
/// (`format::write_scene`), and those that cannot carry a field the scene
/// really has say that it is left out. Colours (`ScenePoint::rgb`) and
/// keypoint positions (`Keypoint::xy`) say it themselves, by `None`.
/// Empty for a COLMAP model, which carries everything.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct Invented {
    /// The format the scene was read from, for messages ("a BAL file").
    pub source: String,
    /// Image, camera and 3-D point ids.
    pub ids: Option<String>,
    /// Camera models and which images share a camera.
    pub cameras: Option<String>,
    /// Image widths and heights, and the principal points made from them.
    pub image_sizes: Option<String>,
    pub image_names: Option<String>,
    /// Keypoint indices (COLMAP's POINT2D_IDX, Bundler's keys).
    pub keypoint_ids: Option<String>,
}

impl Invented {
    /// Whether nothing was invented.
    pub fn is_empty(&self) -> bool {
        self.ids.is_none()
            && self.cameras.is_none()
            && self.image_sizes.is_none()
            && self.image_names.is_none()
            && self.keypoint_ids.is_none()
    }
}

/// Which BAL camera and point of a [`Problem`] made by
/// [`Scene::to_bal_problem`] stand for which image and 3-D point of the
/// scene (indices into `Scene::images` and `Scene::points`).
#[derive(Clone, Debug, PartialEq)]
pub struct BalMapping {
    pub image_of_camera: Vec<usize>,
    pub point_of: Vec<usize>,
}

/// How a COLMAP pixel becomes a model's observation: (x − cx, ±(y − cy)).
#[derive(Clone, Copy, Debug)]
pub(crate) struct Pixels {
    pub offset: [f64; 2],
    /// BAL's y axis points up.
    pub flip_y: bool,
}

impl Pixels {
    /// COLMAP's own pixels.
    pub const COLMAP: Pixels = Pixels {
        offset: [0.0, 0.0],
        flip_y: false,
    };

    fn of(&self, xy: [f64; 2]) -> [f64; 2] {
        let y = xy[1] - self.offset[1];
        [xy[0] - self.offset[0], if self.flip_y { -y } else { y }]
    }
}

/// Reprojection errors of a scene, pixels.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Reprojection {
    pub count: usize,
    pub mean: f64,
    pub rms: f64,
    pub max: f64,
}

/// D = diag(1, −1, −1) applied on the left: negates rows 2 and 3.
fn flip_rows(r: &Mat3) -> Mat3 {
    [r[0], r[1].map(|v| -v), r[2].map(|v| -v)]
}

fn flip_vec(t: &[f64; 3]) -> [f64; 3] {
    [t[0], -t[1], -t[2]]
}

/// The rotation matrix of quaternion (w, x, y, z), normalised first (text
/// files round the quaternion to a few digits).
pub fn quaternion_to_matrix(q: &[f64; 4]) -> Mat3 {
    let mut q = *q;
    let mut n = (q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3]).sqrt();
    if !(n > 1e-150 && n < 1e150) {
        // A tiny (or huge) quaternion: scaled by its largest component
        // first, so that the norm does not underflow (or overflow).
        let m = q.iter().fold(0.0f64, |a, v| a.max(v.abs()));
        q = q.map(|v| v / m);
        n = (q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3]).sqrt();
    }
    let [w, x, y, z] = q.map(|v| v / n);
    [
        [
            1.0 - 2.0 * (y * y + z * z),
            2.0 * (x * y - w * z),
            2.0 * (x * z + w * y),
        ],
        [
            2.0 * (x * y + w * z),
            1.0 - 2.0 * (x * x + z * z),
            2.0 * (y * z - w * x),
        ],
        [
            2.0 * (x * z - w * y),
            2.0 * (y * z + w * x),
            1.0 - 2.0 * (x * x + y * y),
        ],
    ]
}

/// The unit quaternion (w ≥ 0) of a rotation matrix, by Shepperd's method:
/// the largest of 4w², 4x², 4y², 4z² (from the trace and the diagonal) is
/// taken square root of, the other three follow from off-diagonal sums and
/// differences divided by it, so nothing is divided by a small number.
pub fn matrix_to_quaternion(r: &Mat3) -> [f64; 4] {
    let tr = r[0][0] + r[1][1] + r[2][2];
    let q = if tr >= r[0][0].max(r[1][1]).max(r[2][2]) {
        let s = 2.0 * (1.0 + tr).sqrt(); // 4w
        [
            s / 4.0,
            (r[2][1] - r[1][2]) / s,
            (r[0][2] - r[2][0]) / s,
            (r[1][0] - r[0][1]) / s,
        ]
    } else if r[0][0] >= r[1][1] && r[0][0] >= r[2][2] {
        let s = 2.0 * (1.0 + r[0][0] - r[1][1] - r[2][2]).sqrt(); // 4x
        [
            (r[2][1] - r[1][2]) / s,
            s / 4.0,
            (r[0][1] + r[1][0]) / s,
            (r[0][2] + r[2][0]) / s,
        ]
    } else if r[1][1] >= r[2][2] {
        let s = 2.0 * (1.0 + r[1][1] - r[0][0] - r[2][2]).sqrt(); // 4y
        [
            (r[0][2] - r[2][0]) / s,
            (r[0][1] + r[1][0]) / s,
            s / 4.0,
            (r[1][2] + r[2][1]) / s,
        ]
    } else {
        let s = 2.0 * (1.0 + r[2][2] - r[0][0] - r[1][1]).sqrt(); // 4z
        [
            (r[1][0] - r[0][1]) / s,
            (r[0][2] + r[2][0]) / s,
            (r[1][2] + r[2][1]) / s,
            s / 4.0,
        ]
    };
    let n = q.iter().map(|v| v * v).sum::<f64>().sqrt();
    let sign = if q[0] < 0.0 { -1.0 } else { 1.0 };
    q.map(|v| sign * v / n)
}

/// Intrinsics of a COLMAP camera in BAL terms.
#[derive(Clone, Copy, Debug)]
struct BalIntrinsics {
    f: f64,
    c: [f64; 2],
    k1: f64,
    k2: f64,
    /// Whether the model has k1, k2 (else they are held at 0).
    has: [bool; 2],
}

fn bal_intrinsics(cam: &SceneCamera) -> Result<BalIntrinsics> {
    let p = &cam.params;
    let unsupported = |why: &str| {
        Error::InvalidProblem(format!(
            "camera {}: model {} {why}; lieba's BAL camera supports SIMPLE_PINHOLE, \
             PINHOLE with fx = fy, SIMPLE_RADIAL and RADIAL",
            cam.id,
            cam.model.name()
        ))
    };
    if p.len() != cam.model.num_params() {
        return Err(Error::InvalidProblem(format!(
            "camera {}: model {} needs {} parameters, it has {}",
            cam.id,
            cam.model.name(),
            cam.model.num_params(),
            p.len()
        )));
    }
    let i = match cam.model {
        ColmapModel::SimplePinhole => BalIntrinsics {
            f: p[0],
            c: [p[1], p[2]],
            k1: 0.0,
            k2: 0.0,
            has: [false, false],
        },
        ColmapModel::Pinhole if p[0] == p[1] => BalIntrinsics {
            f: p[0],
            c: [p[2], p[3]],
            k1: 0.0,
            k2: 0.0,
            has: [false, false],
        },
        ColmapModel::Pinhole => {
            return Err(unsupported(&format!(
                "has fx = {} ≠ fy = {}, and a BAL camera has one focal length",
                p[0], p[1]
            )))
        }
        ColmapModel::SimpleRadial => BalIntrinsics {
            f: p[0],
            c: [p[1], p[2]],
            k1: p[3],
            k2: 0.0,
            has: [true, false],
        },
        ColmapModel::Radial => BalIntrinsics {
            f: p[0],
            c: [p[1], p[2]],
            k1: p[3],
            k2: p[4],
            has: [true, true],
        },
        _ => return Err(unsupported("has no BAL equivalent")),
    };
    if !(i.f > 0.0) {
        return Err(Error::InvalidProblem(format!(
            "camera {}: focal length {} (it must be positive)",
            cam.id, i.f
        )));
    }
    Ok(i)
}

/// Writes BAL intrinsics back into a COLMAP camera's parameters.
fn set_bal_intrinsics(cam: &mut SceneCamera, f: f64, k1: f64, k2: f64) {
    let p = &mut cam.params;
    match cam.model {
        ColmapModel::SimplePinhole => p[0] = f,
        ColmapModel::Pinhole => {
            p[0] = f;
            p[1] = f;
        }
        ColmapModel::SimpleRadial => {
            p[0] = f;
            p[3] = k1;
        }
        ColmapModel::Radial => {
            p[0] = f;
            p[3] = k1;
            p[4] = k2;
        }
        _ => {}
    }
}

/// The error for a keypoint on a 3-D point whose position is unknown
/// (no reader makes one: only keypoints without a 3-D point lack it).
fn unplaced(image: &SceneImage, point: u64) -> Error {
    Error::InvalidProblem(format!(
        "image {} ({}) observes 3-D point {point} at a keypoint without a position",
        image.id, image.name
    ))
}

/// How many examples a warning lists.
const MAX_EXAMPLES: usize = 5;

/// The cases a warning counts, keeping only the first [`MAX_EXAMPLES`]
/// described: a hostile file can have millions (issue 15: a string per
/// case made a Bundler file of repeated views cost 15x its size).
#[derive(Default)]
struct Examples {
    count: usize,
    first: Vec<String>,
}

impl Examples {
    fn push(&mut self, describe: impl FnOnce() -> String) {
        if self.first.len() < MAX_EXAMPLES {
            self.first.push(describe());
        }
        self.count += 1;
    }

    /// "a, b, c, d, e, …".
    fn text(&self) -> String {
        let more = if self.count > self.first.len() {
            ", …"
        } else {
            ""
        };
        format!("{}{more}", self.first.join(", "))
    }
}

fn examples<T: std::fmt::Display>(items: &[T]) -> String {
    let list: Vec<String> = items
        .iter()
        .take(MAX_EXAMPLES)
        .map(|i| i.to_string())
        .collect();
    format!(
        "{}{}",
        list.join(", "),
        if items.len() > MAX_EXAMPLES {
            ", …"
        } else {
            ""
        }
    )
}

/// What [`Scene::gather`] collects of a scene besides its cameras: the
/// problem's points and observations, which image and 3-D point each
/// camera and point is, their names for errors, and the warnings.
struct Gathered {
    points: Vec<[f64; 3]>,
    observations: Vec<Observation>,
    mapping: BalMapping,
    names: crate::problem::InputNames,
    warnings: Vec<String>,
}

impl Scene {
    pub(crate) fn camera_index(&self) -> HashMap<u32, usize> {
        self.cameras
            .iter()
            .enumerate()
            .map(|(i, c)| (c.id, i))
            .collect()
    }

    fn point_index(&self) -> HashMap<u64, usize> {
        self.points
            .iter()
            .enumerate()
            .map(|(i, p)| (p.id, i))
            .collect()
    }

    /// The BAL camera of image `ii` (an index into `images`) and the
    /// principal point of its camera.
    pub(crate) fn bal_camera_of(&self, ii: usize) -> Result<(BalCamera, [f64; 2])> {
        let image = &self.images[ii];
        let cam = self
            .cameras
            .iter()
            .find(|c| c.id == image.camera_id)
            .ok_or_else(|| {
                Error::InvalidProblem(format!(
                    "image {} ({}) uses camera {}, which the model does not have",
                    image.id, image.name, image.camera_id
                ))
            })?;
        self.bal_camera(image, cam)
    }

    /// The BAL camera of an image with its intrinsics.
    fn bal_camera(&self, image: &SceneImage, cam: &SceneCamera) -> Result<(BalCamera, [f64; 2])> {
        let k = bal_intrinsics(cam)?;
        let r = quaternion_to_matrix(&image.q);
        Ok((
            BalCamera {
                r: flip_rows(&r),
                t: flip_vec(&image.t),
                f: k.f,
                k1: k.k1,
                k2: k.k2,
            },
            k.c,
        ))
    }

    /// The problem of the scene in camera model `C`, made by `camera` from
    /// each image and its camera, with the observations in the model's
    /// pixels (`Pixels`): what [`Scene::to_bal_problem`] documents, without
    /// the holding of parameters, which is the caller's.
    pub(crate) fn gather<C: CameraModel>(
        &self,
        camera: impl Fn(&SceneImage, &SceneCamera) -> Result<(C, Pixels)>,
    ) -> Result<(Problem<C>, BalMapping, Vec<String>)> {
        // Per image, its camera (made as the image is reached, so that the
        // errors come in the model's order).
        let made = std::cell::RefCell::new(Vec::with_capacity(self.images.len()));
        let make = |image: &SceneImage, scene_camera: &SceneCamera| -> Result<Pixels> {
            let (c, px) = camera(image, scene_camera)?;
            made.borrow_mut().push(c);
            Ok(px)
        };
        let behind = |image: usize, x: &[f64; 3]| made.borrow()[image].project(x).is_none();
        let gathered = self.gather_tracks(&make, &behind)?;
        let made = made.into_inner();
        let cameras = gathered
            .mapping
            .image_of_camera
            .iter()
            .map(|&ii| made[ii])
            .collect();
        let mut problem = Problem::new(cameras, gathered.points, gathered.observations)?;
        problem.set_zero_behind(true);
        problem.set_input_names(gathered.names);
        Ok((problem, gathered.mapping, gathered.warnings))
    }

    /// [`Scene::gather`] without the camera model (compiled once):
    /// `camera` makes image i's camera (the i-th call) and says in which
    /// pixels its keypoints are, `behind(i, x)` whether x is behind image
    /// i's camera.
    fn gather_tracks(
        &self,
        camera: &dyn Fn(&SceneImage, &SceneCamera) -> Result<Pixels>,
        behind_camera: &dyn Fn(usize, &[f64; 3]) -> bool,
    ) -> Result<Gathered> {
        let cam_of = self.camera_index();
        let point_of = self.point_index();
        let mut warnings = Vec::new();
        if u32::try_from(self.points.len()).is_err() {
            return Err(Error::InvalidProblem(format!(
                "{} 3-D points: lieba's problems number points in 32 bits",
                self.points.len()
            )));
        }
        // Per image: its observations (scene point, keypoint index, pixel in
        // the problem's convention).
        let mut per_image: Vec<Vec<(u32, u32, [f64; 2])>> = Vec::with_capacity(self.images.len());
        let mut behind = Vec::new();
        let mut merged = Vec::new();
        let mut num_behind = 0usize;
        let mut num_merged = 0usize;
        for image in &self.images {
            let ci = *cam_of.get(&image.camera_id).ok_or_else(|| {
                Error::InvalidProblem(format!(
                    "image {} ({}) uses camera {}, which the model does not have",
                    image.id, image.name, image.camera_id
                ))
            })?;
            let px = camera(image, &self.cameras[ci])?;
            let ii = per_image.len();
            // (scene point, keypoint index, pixel), allocated once at its
            // size and then merged and filtered in place (issue 15: the
            // copies made a hostile model cost 16x its size).
            let mut obs: Vec<(u32, u32, [f64; 2])> = Vec::with_capacity(
                image
                    .keypoints
                    .iter()
                    .filter(|kp| kp.point3d().is_some())
                    .count(),
            );
            for (k, kp) in image.keypoints.iter().enumerate() {
                let Some(pid) = kp.point3d() else { continue };
                let pi = *point_of.get(&pid).ok_or_else(|| {
                    Error::InvalidProblem(format!(
                        "image {} ({}) has a keypoint on 3-D point {pid}, which the model does \
                         not have",
                        image.id, image.name
                    ))
                })?;
                let xy = kp.xy().ok_or_else(|| unplaced(image, pid))?;
                obs.push((pi as u32, k as u32, px.of(xy)));
            }
            // By point, and within a point by keypoint: one residual per
            // keypoint, as in COLMAP's bundle adjuster (several keypoints of
            // one image on one point are several residuals of one block).
            obs.sort_unstable_by_key(|o| (o.0, o.1));
            let mut r = 0;
            while r < obs.len() {
                let pi = obs[r].0;
                let mut e = r + 1;
                while e < obs.len() && obs[e].0 == pi {
                    e += 1;
                }
                if e - r > 1 {
                    num_merged += 1;
                    if merged.len() < MAX_EXAMPLES {
                        merged.push(format!(
                            "image {} point {} ({} keypoints)",
                            image.id,
                            self.points[pi as usize].id,
                            e - r
                        ));
                    }
                }
                if behind_camera(ii, &self.points[pi as usize].xyz) {
                    num_behind += e - r;
                    if behind.len() < MAX_EXAMPLES {
                        behind.push(format!(
                            "image {} point {}",
                            image.id, self.points[pi as usize].id
                        ));
                    }
                }
                r = e;
            }
            per_image.push(obs);
        }
        if num_merged > 0 {
            warnings.push(format!(
                "in {} an image observes one 3-D point with several keypoints; each keypoint is \
                 a residual of its own, as in COLMAP's bundle adjuster: {}{}",
                count(num_merged, "case", "cases"),
                merged.join(", "),
                if num_merged > MAX_EXAMPLES {
                    ", …"
                } else {
                    ""
                }
            ));
        }
        if num_behind > 0 {
            warnings.push(format!(
                "{} of a point behind the camera (x_cam.z <= 0) at the start; as in COLMAP's \
                 cost function, such a residual is 0 and has no derivative while the point is \
                 behind: {}{}",
                count(num_behind, "observation is", "observations are"),
                behind.join(", "),
                if num_behind > MAX_EXAMPLES {
                    ", …"
                } else {
                    ""
                }
            ));
        }

        // A point needs two usable observations, or its depth is free (the
        // solver would refuse the whole problem): such points are left out.
        // Views are distinct images: two keypoints of one image do not fix
        // a depth. (COLMAP's bundle adjuster refuses a track of length 1
        // outright; such points are left out here, kept unchanged, and said.)
        let mut views = vec![0usize; self.points.len()];
        for obs in &per_image {
            for (k, (pi, _, _)) in obs.iter().enumerate() {
                if k == 0 || obs[k - 1].0 != *pi {
                    views[*pi as usize] += 1;
                }
            }
        }
        let single: Vec<u64> = (0..self.points.len())
            .filter(|&pi| views[pi] == 1)
            .map(|pi| self.points[pi].id)
            .collect();
        if !single.is_empty() {
            for obs in &mut per_image {
                obs.retain(|(pi, _, _)| views[*pi as usize] >= 2);
            }
            let n = single.len();
            warnings.push(format!(
                "{} {} a single usable observation ({} depth is undetermined) and {} left out \
                 of the adjustment (kept unchanged): {}",
                count(n, "3-D point", "3-D points"),
                agree(n, "has", "have"),
                agree(n, "its", "their"),
                agree(n, "is", "are"),
                examples(&single)
            ));
        }
        // Number the images and points that keep an observation.
        let mut point_new = vec![u32::MAX; self.points.len()];
        for obs in &per_image {
            for (pi, _, _) in obs {
                point_new[*pi as usize] = 0;
            }
        }
        let mut mapping = BalMapping {
            image_of_camera: Vec::new(),
            point_of: Vec::new(),
        };
        for (pi, slot) in point_new.iter_mut().enumerate() {
            if *slot == 0 {
                *slot = mapping.point_of.len() as u32;
                mapping.point_of.push(pi);
            }
        }
        let unused_points: Vec<u64> = point_new
            .iter()
            .enumerate()
            .filter(|&(i, s)| *s == u32::MAX && views[i] != 1)
            .map(|(i, _)| self.points[i].id)
            .collect();
        if !unused_points.is_empty() {
            let n = unused_points.len();
            warnings.push(format!(
                "{n} of the {} {} no usable observation and {} left out of the adjustment \
                 (kept unchanged): {}",
                count(self.points.len(), "3-D point", "3-D points"),
                agree(n, "has", "have"),
                agree(n, "is", "are"),
                examples(&unused_points)
            ));
        }
        let mut observations = Vec::with_capacity(per_image.iter().map(|o| o.len()).sum());
        let mut unused_images = Vec::new();
        for (ii, obs) in per_image.into_iter().enumerate() {
            if obs.is_empty() {
                unused_images.push(self.images[ii].id);
                continue;
            }
            let camera = mapping.image_of_camera.len() as u32;
            mapping.image_of_camera.push(ii);
            for (pi, _, xy) in obs {
                observations.push(Observation {
                    camera,
                    point: point_new[pi as usize],
                    xy,
                });
            }
        }
        if !unused_images.is_empty() {
            let n = unused_images.len();
            warnings.push(format!(
                "{n} of the {} {} no usable 3-D point and {} left out of the adjustment (kept \
                 unchanged): {}",
                count(self.images.len(), "image", "images"),
                agree(n, "observes", "observe"),
                agree(n, "is", "are"),
                examples(&unused_images)
            ));
        }
        if mapping.image_of_camera.is_empty() {
            return Err(Error::InvalidProblem(
                "no image observes a 3-D point in front of it: nothing to adjust".into(),
            ));
        }
        let points = mapping
            .point_of
            .iter()
            .map(|&pi| self.points[pi].xyz)
            .collect();
        let names = crate::problem::InputNames {
            camera_word: "image",
            point_word: "point3D",
            camera_ids: mapping
                .image_of_camera
                .iter()
                .map(|&ii| self.images[ii].id as u64)
                .collect(),
            point_ids: mapping
                .point_of
                .iter()
                .map(|&pi| self.points[pi].id)
                .collect(),
            ..Default::default()
        };
        Ok(Gathered {
            points,
            observations,
            mapping,
            names,
            warnings,
        })
    }

    /// The BAL problem of the scene (see the module documentation), which
    /// BAL camera and point stand for which image and 3-D point, and
    /// warnings: observations skipped because the point is behind the
    /// camera, several keypoints of one image on one 3-D point merged into
    /// their mean, shared cameras whose intrinsics are held fixed, images
    /// and points left out because they have no usable observation.
    pub fn to_bal_problem(&self) -> Result<(Problem<BalCamera>, BalMapping, Vec<String>)> {
        let cam_of = self.camera_index();
        let (mut problem, mapping, mut warnings) = self.gather(|image, camera| {
            let (bal, c) = self.bal_camera(image, camera)?;
            Ok((
                bal,
                Pixels {
                    offset: c,
                    flip_y: true,
                },
            ))
        })?;
        // Hold fixed what the models lack and what cameras share.
        // Every image counts, kept or not: a camera shared with a left-out
        // image must not change under it either.
        let mut users = vec![0usize; self.cameras.len()];
        for im in &self.images {
            if let Some(&ci) = cam_of.get(&im.camera_id) {
                users[ci] += 1;
            }
        }
        let mut shared = Vec::new();
        for (c, &ii) in mapping.image_of_camera.iter().enumerate() {
            let ci = cam_of[&self.images[ii].camera_id];
            let k = bal_intrinsics(&self.cameras[ci])?;
            if users[ci] > 1 {
                for param in [F, K1, K2] {
                    problem.fix(c, param)?;
                }
            } else {
                for (param, has) in [(K1, k.has[0]), (K2, k.has[1])] {
                    if !has {
                        problem.fix(c, param)?;
                    }
                }
            }
        }
        for (ci, &n) in users.iter().enumerate() {
            if n > 1 {
                shared.push(format!("camera {} ({n} images)", self.cameras[ci].id));
            }
        }
        if !shared.is_empty() {
            let n = shared.len();
            warnings.push(format!(
                "{} {} shared by several images; {} f, k1, k2 are held fixed (lieba's BAL \
                 camera has intrinsics per image): {}",
                count(n, "camera", "cameras"),
                agree(n, "is", "are"),
                agree(n, "its", "their"),
                examples(&shared)
            ));
        }
        Ok((problem, mapping, warnings))
    }

    /// Writes the solved values of `problem` (made by
    /// [`Scene::to_bal_problem`] with `mapping`) back: image poses, the
    /// intrinsics of their cameras, point positions and their ERROR (the
    /// mean reprojection error over the track). Ids, names, colours,
    /// keypoints and everything left out of the problem stay as they were.
    pub fn apply_bal_solution(
        &mut self,
        problem: &Problem<BalCamera>,
        mapping: &BalMapping,
    ) -> Result<()> {
        if problem.num_cameras() != mapping.image_of_camera.len()
            || problem.num_points() != mapping.point_of.len()
        {
            return Err(Error::InvalidProblem(format!(
                "the problem ({} cameras, {} points) does not match the mapping ({} images, {} \
                 points)",
                problem.num_cameras(),
                problem.num_points(),
                mapping.image_of_camera.len(),
                mapping.point_of.len()
            )));
        }
        let cam_of = self.camera_index();
        for (bal, &ii) in problem.cameras.iter().zip(&mapping.image_of_camera) {
            let image = &mut self.images[ii];
            image.q = matrix_to_quaternion(&flip_rows(&bal.r));
            image.t = flip_vec(&bal.t);
            if let Some(&ci) = cam_of.get(&image.camera_id) {
                set_bal_intrinsics(&mut self.cameras[ci], bal.f, bal.k1, bal.k2);
            }
        }
        for (x, &pi) in problem.points.iter().zip(&mapping.point_of) {
            self.points[pi].xyz = *x;
        }
        self.update_errors(&mapping.point_of)
    }

    /// Recomputes the ERROR (mean reprojection error over the track) of
    /// the points `points` (indices into `Scene::points`).
    pub(crate) fn update_errors(&mut self, points: &[usize]) -> Result<()> {
        let errors = self.point_errors()?;
        for &pi in points {
            if let Some(e) = errors[pi] {
                self.points[pi].error = e;
            }
        }
        Ok(())
    }

    /// Per 3-D point, the mean reprojection error over its track (pixels),
    /// `None` when no track element projects (behind every camera).
    fn point_errors(&self) -> Result<Vec<Option<f64>>> {
        let mut sums = vec![(0.0, 0usize); self.points.len()];
        self.for_each_residual(|pi, d| {
            sums[pi].0 += d;
            sums[pi].1 += 1;
        })?;
        Ok(sums
            .into_iter()
            .map(|(s, n)| (n > 0).then(|| s / n as f64))
            .collect())
    }

    /// Calls `f(point index, |residual|)` for every track element whose
    /// point is in front of its camera.
    fn for_each_residual(&self, mut f: impl FnMut(usize, f64)) -> Result<()> {
        let cam_of = self.camera_index();
        let image_of: HashMap<u32, usize> = self
            .images
            .iter()
            .enumerate()
            .map(|(i, im)| (im.id, i))
            .collect();
        // Per image: its rotation and its camera (index into `cameras`).
        let mut cache: Vec<Option<(Mat3, usize)>> = vec![None; self.images.len()];
        for (pi, p) in self.points.iter().enumerate() {
            for el in &p.track {
                let Some(&ii) = image_of.get(&el.image_id) else {
                    return Err(Error::InvalidProblem(format!(
                        "3-D point {}: track names image {}, which the model does not have",
                        p.id, el.image_id
                    )));
                };
                let image = &self.images[ii];
                let Some(kp) = image.keypoints.get(el.keypoint as usize) else {
                    return Err(Error::InvalidProblem(format!(
                        "3-D point {}: track names keypoint {} of image {}, which has {}",
                        p.id,
                        el.keypoint,
                        image.id,
                        count(image.keypoints.len(), "keypoint", "keypoints")
                    )));
                };
                if cache[ii].is_none() {
                    let ci = *cam_of.get(&image.camera_id).ok_or_else(|| {
                        Error::InvalidProblem(format!(
                            "image {} uses camera {}, which the model does not have",
                            image.id, image.camera_id
                        ))
                    })?;
                    cache[ii] = Some((quaternion_to_matrix(&image.q), ci));
                }
                let Some((r, ci)) = &cache[ii] else { continue };
                let xy = kp.xy().ok_or_else(|| unplaced(image, p.id))?;
                let camera = &self.cameras[*ci];
                if camera.params.len() < camera.model.num_params() {
                    return Err(Error::InvalidProblem(format!(
                        "camera {}: model {} has {} parameters, the camera lists {}",
                        camera.id,
                        camera.model,
                        camera.model.num_params(),
                        camera.params.len()
                    )));
                }
                let q = crate::so3::mul_vec(r, &p.xyz);
                let x_cam = [q[0] + image.t[0], q[1] + image.t[1], q[2] + image.t[2]];
                if let Some(x) = camera.model.img_from_cam(&camera.params, x_cam) {
                    f(pi, (x[0] - xy[0]).hypot(x[1] - xy[1]));
                }
            }
        }
        Ok(())
    }

    /// Reprojection errors over every track element in front of its
    /// camera, by COLMAP's projection of the camera's model (pycolmap's
    /// `Camera.img_from_cam`).
    pub fn reprojection(&self) -> Result<Reprojection> {
        let (mut n, mut sum, mut sum2, mut max) = (0usize, 0.0, 0.0, 0.0f64);
        self.for_each_residual(|_, d| {
            n += 1;
            sum += d;
            sum2 += d * d;
            max = max.max(d);
        })?;
        let nf = n.max(1) as f64;
        Ok(Reprojection {
            count: n,
            mean: sum / nf,
            rms: (sum2 / nf).sqrt(),
            max,
        })
    }

    /// A scene from BAL cameras (`None` = not registered, as Bundler's
    /// f = 0), points, optional colours and observations (camera, point,
    /// BAL xy), with each observation's keypoint index when the source has
    /// them (Bundler's keys); see the module documentation for the
    /// numbering and image sizes. `source` names the format in
    /// [`Scene::invented`]. Returns warnings with the scene: views that
    /// put a key already on one 3-D point on another.
    pub(crate) fn from_bal_parts(
        source: &str,
        cameras: &[Option<BalCamera>],
        points: &[[f64; 3]],
        colours: Option<&[[u8; 3]]>,
        observations: &[Observation],
        keys: Option<&[u32]>,
    ) -> (Scene, Vec<String>) {
        // Half-extent of each camera's observations, and with keys the
        // number of keypoint slots (the largest key + 1).
        let mut extent = vec![[1.0f64; 2]; cameras.len()];
        let mut slots = vec![0usize; cameras.len()];
        // Views per camera and per point, so that keypoints and tracks are
        // allocated at their size (a Vec grown by doubling holds up to
        // twice it: issue 15).
        let mut per_camera = vec![0usize; cameras.len()];
        let mut per_point = vec![0u32; points.len()];
        // A keypoint is x + the half-extent: beyond this the sum would
        // overflow (or the image size would not be a number); such views are
        // left out, with a warning.
        const LARGEST: f64 = 1e300;
        let fits = |o: &Observation| o.xy[0].abs() <= LARGEST && o.xy[1].abs() <= LARGEST;
        for (i, o) in observations.iter().enumerate() {
            if !fits(o) {
                continue;
            }
            per_camera[o.camera as usize] += 1;
            per_point[o.point as usize] += 1;
            let e = &mut extent[o.camera as usize];
            e[0] = e[0].max(o.xy[0].abs().ceil());
            e[1] = e[1].max(o.xy[1].abs().ceil());
            if let Some(keys) = keys {
                let s = &mut slots[o.camera as usize];
                *s = (*s).max(keys[i] as usize + 1);
            }
        }
        let mut scene = Scene::default();
        let mut image_index = vec![usize::MAX; cameras.len()];
        for (k, cam) in cameras.iter().enumerate() {
            let Some(cam) = cam else { continue };
            let [ex, ey] = extent[k];
            let (w, h) = (2.0 * ex, 2.0 * ey);
            let id = k as u32 + 1;
            scene.cameras.push(SceneCamera {
                id,
                model: ColmapModel::Radial,
                width: w as u64,
                height: h as u64,
                params: vec![cam.f, ex, ey, cam.k1, cam.k2],
            });
            image_index[k] = scene.images.len();
            scene.images.push(SceneImage {
                id,
                name: format!("camera{k:05}"),
                camera_id: id,
                q: matrix_to_quaternion(&flip_rows(&cam.r)),
                t: flip_vec(&cam.t),
                keypoints: {
                    // With keys, views go to their key's slot and only a
                    // reused key adds one (room is made then); without,
                    // every view adds one.
                    let mut kps = Vec::with_capacity(match keys {
                        Some(_) => slots[k],
                        None => per_camera[k],
                    });
                    kps.resize(slots[k], Keypoint::new(None, None));
                    kps
                },
            });
        }
        scene.points = points
            .iter()
            .enumerate()
            .map(|(j, x)| ScenePoint {
                id: j as u64 + 1,
                xyz: *x,
                rgb: colours.and_then(|c| c.get(j).copied()),
                error: -1.0,
                track: Vec::with_capacity(per_point[j] as usize),
            })
            .collect();
        let mut reused = Examples::default();
        let mut too_large = Examples::default();
        for (i, o) in observations.iter().enumerate() {
            if !fits(o) {
                too_large.push(|| {
                    format!(
                        "camera {} point {} at ({:e}, {:e}) px",
                        o.camera, o.point, o.xy[0], o.xy[1]
                    )
                });
                continue;
            }
            let ii = image_index[o.camera as usize];
            let Some(image) = scene.images.get_mut(ii) else {
                continue;
            };
            // This view and the camera's views after it.
            per_camera[o.camera as usize] -= 1;
            let [ex, ey] = extent[o.camera as usize];
            let point = &mut scene.points[o.point as usize];
            let kp = Keypoint::new(Some([o.xy[0] + ex, ey - o.xy[1]]), Some(point.id));
            let key = keys.map(|k| k[i] as usize);
            let index = match key {
                Some(k) if image.keypoints[k].point3d().is_none() => {
                    image.keypoints[k] = kp;
                    k
                }
                _ => {
                    if let Some(k) = key {
                        let next = image.keypoints.len();
                        reused.push(|| {
                            format!(
                                "camera {} key {k} (point {} → keypoint {next})",
                                o.camera, o.point
                            )
                        });
                    }
                    if image.keypoints.len() == image.keypoints.capacity() {
                        // Room for every view of this camera still to
                        // come, at most: never more than twice the views.
                        image
                            .keypoints
                            .reserve_exact(per_camera[o.camera as usize] + 1);
                    }
                    image.keypoints.push(kp);
                    image.keypoints.len() - 1
                }
            };
            point.track.push(TrackElement {
                image_id: image.id,
                keypoint: index as u32,
            });
        }
        if let Ok(errors) = scene.point_errors() {
            for (p, e) in scene.points.iter_mut().zip(errors) {
                // An error that overflows stays unknown (−1): a COLMAP file
                // with ERROR inf would not be read back.
                if let Some(e) = e.filter(|e| e.is_finite()) {
                    p.error = e;
                }
            }
        }
        let mut warnings = Vec::new();
        if too_large.count > 0 {
            let n = too_large.count;
            warnings.push(format!(
                "{} beyond ±1e300 px {} left out: a COLMAP keypoint (x plus half the image) \
                 would not be a finite number: {}",
                count(n, "observation", "observations"),
                agree(n, "is", "are"),
                too_large.text()
            ));
        }
        if reused.count > 0 {
            let n = reused.count;
            warnings.push(format!(
                "{} {} a key that an earlier view of the same camera puts on another 3-D point \
                 (a keypoint observes one 3-D point): each is given a new keypoint index after \
                 its camera's last key: {}",
                count(n, "view", "views"),
                agree(n, "uses", "use"),
                reused.text()
            ));
        }
        scene.invented = Invented {
            source: source.to_string(),
            ids: Some(
                "image and camera k + 1 for camera k of the file, 3-D point j + 1 for its \
                 point j"
                    .into(),
            ),
            cameras: Some("one RADIAL camera per image, with the file's f, k1, k2".into()),
            image_sizes: Some(
                "2⌈max |x|⌉ × 2⌈max |y|⌉ px from each image's observations (x, y relative to \
                 the image centre), principal point at the centre"
                    .into(),
            ),
            image_names: Some("camera00000, camera00001, … for camera 0, 1, … of the file".into()),
            keypoint_ids: keys.is_none().then(|| {
                "each image's observations numbered from 0 in the order of their 3-D points".into()
            }),
        };
        (scene, warnings)
    }

    /// The scene of a problem over the paper's camera (a VGG sequence with
    /// its initial or refined values): one SIMPLE_PINHOLE camera (f, u0, v0)
    /// per frame — the same model, COLMAP's projection f·x/z + c — and the
    /// pose x_cam = Rᵀ(X − t), i.e. R_cw = Rᵀ, t_cw = −Rᵀt. VGG files carry
    /// no image size: each image is made just large enough for its
    /// observations and principal point. Image k is named `frameNNN`.
    pub fn from_kanatani(problem: &Problem<crate::camera::KanataniCamera>) -> Scene {
        let nc = problem.num_cameras();
        let mut size = vec![[1.0f64; 2]; nc];
        for (k, c) in problem.cameras.iter().enumerate() {
            size[k] = [size[k][0].max(c.u0.ceil()), size[k][1].max(c.v0.ceil())];
        }
        for o in problem.iter_observations() {
            let s = &mut size[o.camera as usize];
            s[0] = s[0].max(o.xy[0].ceil() + 1.0);
            s[1] = s[1].max(o.xy[1].ceil() + 1.0);
        }
        let mut scene = Scene::default();
        for (k, c) in problem.cameras.iter().enumerate() {
            let id = k as u32 + 1;
            let r_cw = crate::so3::transpose(&c.r);
            let t = crate::so3::mul_vec(&r_cw, &c.t);
            scene.cameras.push(SceneCamera {
                id,
                model: ColmapModel::SimplePinhole,
                width: size[k][0].clamp(1.0, 1e9) as u64,
                height: size[k][1].clamp(1.0, 1e9) as u64,
                params: vec![c.f, c.u0, c.v0],
            });
            scene.images.push(SceneImage {
                id,
                name: format!("frame{k:03}"),
                camera_id: id,
                q: matrix_to_quaternion(&r_cw),
                t: [-t[0], -t[1], -t[2]],
                keypoints: Vec::new(),
            });
        }
        scene.points = problem
            .points
            .iter()
            .enumerate()
            .map(|(j, x)| ScenePoint {
                id: j as u64 + 1,
                xyz: *x,
                rgb: None,
                error: -1.0,
                track: Vec::new(),
            })
            .collect();
        for o in problem.iter_observations() {
            let image = &mut scene.images[o.camera as usize];
            scene.points[o.point as usize].track.push(TrackElement {
                image_id: image.id,
                keypoint: image.keypoints.len() as u32,
            });
            image
                .keypoints
                .push(Keypoint::new(Some(o.xy), Some(o.point as u64 + 1)));
        }
        scene.invented = Invented {
            source: "a VGG sequence".into(),
            ids: Some(
                "image and camera k + 1 for frame k (from 0), 3-D point j + 1 for the j-th \
                 track kept"
                    .into(),
            ),
            cameras: None,
            image_sizes: Some(
                "just large enough for each frame's observations and principal point".into(),
            ),
            image_names: Some("frame000, frame001, … for frame 0, 1, …".into()),
            keypoint_ids: Some(
                "each image's observations numbered from 0 in the order of their tracks".into(),
            ),
        };
        scene
    }

    /// The scene of a BAL problem; see the module documentation.
    pub fn from_bal(problem: &Problem<BalCamera>) -> Scene {
        Scene::from_bal_with_warnings(problem).0
    }

    /// As [`Scene::from_bal`], with what was left out (observations too
    /// large for a keypoint).
    pub fn from_bal_with_warnings(problem: &Problem<BalCamera>) -> (Scene, Vec<String>) {
        let cameras: Vec<Option<BalCamera>> = problem.cameras.iter().copied().map(Some).collect();
        Scene::from_bal_parts(
            "a BAL file",
            &cameras,
            &problem.points,
            None,
            &problem.all_observations(),
            None,
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::so3;

    /// COLMAP's projection written out directly.
    fn colmap_pixel(cam: &SceneCamera, image: &SceneImage, x: &[f64; 3]) -> [f64; 2] {
        let r = quaternion_to_matrix(&image.q);
        let xc = so3::mul_vec(&r, x);
        let xc = [xc[0] + image.t[0], xc[1] + image.t[1], xc[2] + image.t[2]];
        let u = [xc[0] / xc[2], xc[1] / xc[2]];
        let p = &cam.params;
        let r2 = u[0] * u[0] + u[1] * u[1];
        let d = 1.0 + p[3] * r2 + p[4] * r2 * r2;
        [p[0] * d * u[0] + p[1], p[0] * d * u[1] + p[2]]
    }

    fn radial_camera() -> SceneCamera {
        SceneCamera {
            id: 7,
            model: ColmapModel::Radial,
            width: 1000,
            height: 800,
            params: vec![900.0, 480.0, 410.0, -0.12, 0.03],
        }
    }

    fn image(q: [f64; 4]) -> SceneImage {
        SceneImage {
            id: 3,
            name: "a.jpg".into(),
            camera_id: 7,
            q,
            t: [0.3, -0.2, 4.0],
            keypoints: vec![],
        }
    }

    #[test]
    fn colmap_and_bal_projections_agree() {
        let cam = radial_camera();
        let q = matrix_to_quaternion(&so3::exp(&[0.2, -0.4, 0.1]));
        let im = image(q);
        let scene = Scene {
            cameras: vec![cam.clone()],
            images: vec![im.clone()],
            points: vec![],
            ..Default::default()
        };
        let (bal, c) = scene.bal_camera(&im, &cam).unwrap();
        for x in [[0.5, -0.3, 1.0], [-1.0, 0.7, 2.5], [0.0, 0.0, 0.0]] {
            let px = colmap_pixel(&cam, &im, &x);
            let b = bal.project(&x).unwrap();
            let want = [px[0] - c[0], -(px[1] - c[1])];
            for i in 0..2 {
                assert!((b[i] - want[i]).abs() < 1e-9, "{b:?} vs {want:?}");
            }
        }
        // Behind the COLMAP camera is behind the BAL camera.
        assert!(bal.project(&[0.0, 0.0, -10.0]).is_none());
    }

    #[test]
    fn quaternions_round_trip() {
        for w in [
            [0.0, 0.0, 0.0],
            [3.1, 0.0, 0.0],
            [0.0, -3.1, 0.1],
            [0.1, 0.2, 3.0],
            [1.0, -2.0, 0.5],
        ] {
            let r = so3::exp(&w);
            let q = matrix_to_quaternion(&r);
            assert!(q[0] >= 0.0);
            let back = quaternion_to_matrix(&q);
            for i in 0..3 {
                for j in 0..3 {
                    assert!((r[i][j] - back[i][j]).abs() < 1e-15, "{w:?}");
                }
            }
        }
        // COLMAP's convention: q = (cos θ/2, sin θ/2 · axis), R = I + …
        let q = [0.5f64.sqrt(), 0.0, 0.0, 0.5f64.sqrt()]; // 90° about z
        let r = quaternion_to_matrix(&q);
        assert!((r[0][1] + 1.0).abs() < 1e-15 && (r[1][0] - 1.0).abs() < 1e-15);
    }

    #[test]
    fn unsupported_models_are_named() {
        let mut cam = radial_camera();
        cam.model = ColmapModel::OpenCv;
        cam.params = vec![1.0; 8];
        let err = bal_intrinsics(&cam).unwrap_err().to_string();
        assert!(err.contains("camera 7: model OPENCV"), "{err}");
        cam.model = ColmapModel::Pinhole;
        cam.params = vec![900.0, 901.0, 1.0, 1.0];
        let err = bal_intrinsics(&cam).unwrap_err().to_string();
        assert!(err.contains("fx = 900 ≠ fy = 901"), "{err}");
    }

    #[test]
    fn model_ids_are_colmaps() {
        assert_eq!(ColmapModel::SimplePinhole.id(), 0);
        assert_eq!(ColmapModel::Pinhole.id(), 1);
        assert_eq!(ColmapModel::SimpleRadial.id(), 2);
        assert_eq!(ColmapModel::Radial.id(), 3);
        assert_eq!(ColmapModel::OpenCv.id(), 4);
        assert_eq!(ColmapModel::ThinPrismFisheye.id(), 10);
        assert_eq!(ColmapModel::Equirectangular.id(), 17);
        assert_eq!(ColmapModel::from_id(18), None);
        assert_eq!(ColmapModel::from_name("FOV").ok(), Some(ColmapModel::Fov));
    }

    /// Two images on their own SIMPLE_RADIAL cameras and one shared
    /// PINHOLE camera for two more; four points.
    fn small_scene() -> Scene {
        let cam = |id, model, params: Vec<f64>| SceneCamera {
            id,
            model,
            width: 640,
            height: 480,
            params,
        };
        let mut scene = Scene {
            cameras: vec![
                cam(
                    1,
                    ColmapModel::SimpleRadial,
                    vec![500.0, 320.0, 240.0, 0.01],
                ),
                cam(
                    2,
                    ColmapModel::SimpleRadial,
                    vec![510.0, 320.0, 240.0, -0.02],
                ),
                cam(3, ColmapModel::Pinhole, vec![480.0, 480.0, 300.0, 250.0]),
            ],
            images: vec![],
            points: vec![],
            ..Default::default()
        };
        let xs = [
            [0.1, 0.2, 5.0],
            [-0.3, 0.1, 6.0],
            [0.2, -0.2, 4.0],
            [0.0, 0.0, -5.0],
        ];
        for (k, camera_id) in [1u32, 2, 3, 3].into_iter().enumerate() {
            let q = matrix_to_quaternion(&so3::exp(&[0.01 * k as f64, -0.02, 0.0]));
            let mut im = SceneImage {
                id: 10 + k as u32,
                name: format!("{k}.jpg"),
                camera_id,
                q,
                t: [0.1 * k as f64, 0.0, 0.0],
                keypoints: vec![Keypoint::new(Some([1.0, 2.0]), None)],
            };
            let ci = (camera_id - 1) as usize;
            for (j, x) in xs.iter().enumerate() {
                let px = if x[2] > 0.0 {
                    let c = &scene.cameras[ci];
                    let (bal, pp) = scene.bal_camera(&im, c).unwrap();
                    let b = bal.project(x).unwrap();
                    [b[0] + pp[0] + 0.3, pp[1] - b[1] - 0.2]
                } else {
                    [5.0, 5.0]
                };
                im.keypoints
                    .push(Keypoint::new(Some(px), Some(100 + j as u64)));
            }
            // Image 10 sees point 100 twice, at ±0.5 px about the first.
            if k == 0 {
                let xy = im.keypoints[1].xy().unwrap();
                im.keypoints[1].set_xy(Some([xy[0] + 0.5, xy[1]]));
                im.keypoints
                    .push(Keypoint::new(Some([xy[0] - 0.5, xy[1]]), Some(100)));
            }
            scene.images.push(im);
        }
        for (j, x) in xs.iter().enumerate() {
            let id = 100 + j as u64;
            let track = scene
                .images
                .iter()
                .flat_map(|im| {
                    im.keypoints
                        .iter()
                        .enumerate()
                        .filter(move |(_, kp)| kp.point3d() == Some(id))
                        .map(move |(k, _)| TrackElement {
                            image_id: im.id,
                            keypoint: k as u32,
                        })
                })
                .collect();
            scene.points.push(ScenePoint {
                id,
                xyz: *x,
                rgb: Some([1, 2, 3]),
                error: -1.0,
                track,
            });
        }
        scene
    }

    #[test]
    fn to_bal_problem_fixes_merges_and_skips_as_documented() {
        let scene = small_scene();
        let (problem, mapping, warnings) = scene.to_bal_problem().unwrap();
        let all = warnings.join("\n");
        // Point 103 is behind every camera: its 4 residuals count and are
        // 0, as in COLMAP's cost function.
        assert!(
            all.contains("4 observations are of a point behind the camera"),
            "{all}"
        );
        assert!(!all.contains("no usable observation"), "{all}");
        assert!(problem.zero_behind());
        assert!(all.contains("image 10 point 100 (2 keypoints)"), "{all}");
        assert!(all.contains("camera 3 (2 images)"), "{all}");
        assert!(
            all.contains("1 camera is shared by several images; its f, k1, k2 are held"),
            "{all}"
        );
        assert_eq!(mapping.image_of_camera, vec![0, 1, 2, 3]);
        assert_eq!(mapping.point_of, vec![0, 1, 2, 3]);
        // 12 in front, one of them with a second keypoint, and 4 behind.
        assert_eq!(problem.num_observations(), 17);
        assert_eq!(problem.observations().len(), 16);
        assert_eq!(problem.num_repeated(), 1);
        // Own SIMPLE_RADIAL camera: f and k1 free, k2 fixed; shared
        // PINHOLE: f, k1, k2 fixed.
        assert_eq!(problem.fixed(), &[1 << K2, 1 << K2, 7 << F, 7 << F]);
        // The block of the two keypoints has their mean; each is a
        // residual.
        let o = problem.observations()[0];
        assert_eq!((o.camera, o.point), (0, 0));
        let want = scene.images[0].keypoints[1].xy().unwrap()[0] - 0.5 - 320.0;
        assert!((o.xy[0] - want).abs() < 1e-12, "{o:?} vs {want}");
        let both = problem.all_observations_of(0);
        let own: Vec<_> = both.iter().filter(|b| b.camera == 0).collect();
        assert_eq!(own.len(), 2);
        assert!((own[0].xy[0] + own[1].xy[0] - 2.0 * want).abs() < 1e-12);
        assert!(own[0].xy != own[1].xy);
    }

    #[test]
    fn single_view_points_and_bad_focal_lengths() {
        // Point 101 keeps one observation only: left out with a warning
        // (its depth is undetermined), the rest is solved.
        let mut scene = small_scene();
        let keep = scene.images[0].id;
        for im in &mut scene.images {
            if im.id != keep {
                for kp in &mut im.keypoints {
                    if kp.point3d() == Some(101) {
                        kp.set_point3d(None);
                    }
                }
            }
        }
        for p in &mut scene.points {
            if p.id == 101 {
                p.track.retain(|t| t.image_id == keep);
            }
        }
        let (problem, mapping, warnings) = scene.to_bal_problem().unwrap();
        let all = warnings.join("\n");
        assert!(
            all.contains("1 3-D point has a single usable observation"),
            "{all}"
        );
        assert!(!mapping
            .point_of
            .iter()
            .any(|&pi| scene.points[pi].id == 101));
        assert!(problem.observations_of(0).len() >= 2);
        // A focal length that is not positive is refused, naming the camera.
        let mut scene = small_scene();
        scene.cameras[0].params[0] = 0.0;
        let e = scene.to_bal_problem().unwrap_err().to_string();
        assert!(
            e.contains(&format!("camera {}", scene.cameras[0].id)) && e.contains("positive"),
            "{e}"
        );
    }

    #[test]
    fn tiny_quaternions_normalise() {
        let r = quaternion_to_matrix(&[1e-200, 0.0, 0.0, 1e-200]);
        let want = so3::exp(&[0.0, 0.0, std::f64::consts::FRAC_PI_2]);
        for i in 0..3 {
            for j in 0..3 {
                assert!((r[i][j] - want[i][j]).abs() < 1e-15, "{r:?}");
            }
        }
    }

    #[test]
    fn write_back_is_exact_and_keeps_the_rest() {
        let scene = small_scene();
        let (mut problem, mapping, _) = scene.to_bal_problem().unwrap();
        // Write the problem's own values back: nothing may change but the
        // quaternion's last bits and the errors.
        let mut same = scene.clone();
        same.apply_bal_solution(&problem, &mapping).unwrap();
        assert_eq!(same.cameras, scene.cameras);
        for (a, b) in same.images.iter().zip(&scene.images) {
            for i in 0..4 {
                assert!((a.q[i] - b.q[i]).abs() < 1e-15);
            }
            assert_eq!((&a.name, &a.keypoints, a.t), (&b.name, &b.keypoints, b.t));
        }
        // Errors are the mean reprojection over the track: 0.3, 0.2 off
        // for points 101 and 102 in every image.
        let e = 0.3f64.hypot(0.2);
        assert!(
            (same.points[1].error - e).abs() < 1e-9,
            "{}",
            same.points[1].error
        );
        assert_eq!(
            same.points[3].error, -1.0,
            "point 103 is not in the problem"
        );
        // A changed focal length goes to the image's own camera.
        problem.cameras[1].f = 555.0;
        problem.cameras[1].k1 = 0.5;
        problem.points[2] = [0.0, 0.0, 3.0];
        same.apply_bal_solution(&problem, &mapping).unwrap();
        assert_eq!(same.cameras[1].params, vec![555.0, 320.0, 240.0, 0.5]);
        assert_eq!(same.cameras[0], scene.cameras[0]);
        assert_eq!(same.points[2].xyz, [0.0, 0.0, 3.0]);
        assert_eq!(same.points[2].rgb, Some([1, 2, 3]));
    }
}
