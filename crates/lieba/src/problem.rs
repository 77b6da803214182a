//! The bundle-adjustment problem: cameras, points and the observations that
//! tie them, stored contiguously by point (all observations of point 0,
//! then of point 1, …, each point's sorted by camera), which is the order
//! in which the Schur complement consumes them.
//!
//! A camera may observe one point several times (COLMAP: several keypoints
//! of one image on one 3-D point; a BAL file that repeats a line). Each
//! keypoint is a residual of its own, as in COLMAP's and Ceres' problem,
//! but the solver's blocks are one per (point, camera): the residuals of one
//! block share the projection and its Jacobians J, so they fall on the same
//! camera block and the same W. The evaluation sums them exactly
//! (evaluate.rs): JᵀJ·n and Jᵀ Σ rᵢ without a loss, Jᵀ(Σ AᵢᵀAᵢ)J and
//! Jᵀ Σ Aᵢᵀr̃ᵢ with one (the Triggs-corrected Aᵢ, r̃ᵢ of each keypoint), and
//! the cost ½Σ over every keypoint.

use crate::camera::CameraModel;
use crate::error::{Error, Result};

/// One image measurement of one point by one camera, in pixels.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Observation {
    pub camera: u32,
    pub point: u32,
    pub xy: [f64; 2],
}

/// A problem over camera model `C`.
#[derive(Clone, Debug)]
pub struct Problem<C: CameraModel> {
    pub cameras: Vec<C>,
    pub points: Vec<[f64; 3]>,
    /// Sorted by (point, camera); see [`Problem::new`]. Read-only outside
    /// the crate, since `point_start` indexes it.
    pub(crate) observations: Vec<Observation>,
    /// Per camera, bit k set = tangent parameter k held constant
    /// (`C::PARAM_NAMES[k]`). The gauge adds its own 7 bits when solving.
    pub(crate) fixed: Vec<u32>,
    /// Per point, `true` = held constant.
    pub(crate) fixed_points: Vec<bool>,
    /// `point_start[α]..point_start[α+1]` are point α's observations.
    point_start: Vec<usize>,
    /// Where several keypoints of one camera fall on one point: block i's
    /// keypoints are `keypoints[keypoint_start[i]..keypoint_start[i + 1]]`
    /// (ordered by their pixels) and its `xy` is their mean. Both empty when every
    /// block has one keypoint (then `xy` is the keypoint).
    keypoint_start: Vec<u32>,
    keypoints: Vec<[f64; 2]>,
    /// COLMAP's rule for an observation whose point is behind its camera:
    /// its residual is 0 and has no derivative (COLMAP's cost function sets
    /// it so), rather than making the state infeasible (lieba's rule for
    /// the paper's and BAL's problems: a step that puts a point behind a
    /// camera that sees it is refused). Set for COLMAP models.
    pub(crate) zero_behind: bool,
    /// Which parameters several cameras share; `None`: every camera's
    /// parameters are its own (the paper's and BAL's cameras).
    pub(crate) layout: Option<Layout>,
    /// What the input calls the cameras and points, for errors
    /// ([`Problem::set_input_names`]); `None`: their 0-based indices.
    names: Option<std::sync::Arc<InputNames>>,
}

/// A problem's points and observations without its cameras
/// ([`Problem::tracks`]): all that the elimination, the back substitution
/// and the products read besides the blocks of the chunks.
#[derive(Clone, Copy)]
pub(crate) struct Tracks<'a> {
    pub num_cameras: usize,
    pub points: &'a [[f64; 3]],
    /// Sorted by (point, camera), as [`Problem`]'s.
    pub observations: &'a [Observation],
    /// `point_start[α]..point_start[α+1]` are point α's observations.
    pub point_start: &'a [usize],
    pub fixed_points: &'a [bool],
}

impl Tracks<'_> {
    pub fn num_cameras(&self) -> usize {
        self.num_cameras
    }

    pub fn num_points(&self) -> usize {
        self.points.len()
    }

    pub fn point_ranges(&self) -> &[usize] {
        self.point_start
    }

    /// Point α's observations.
    pub fn observations_of(&self, point: usize) -> &[Observation] {
        &self.observations[self.point_start[point]..self.point_start[point + 1]]
    }
}

/// What an input calls a problem's cameras and points, and where they are:
/// errors about camera i or point j name them so ("point 942 of
/// problem.txt (line 8123)"), never by lieba's 0-based index, which
/// differs where the reader dropped or renumbered.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct InputNames {
    /// The input file or model directory (empty: not said).
    pub file: std::path::PathBuf,
    /// The input's word for a camera ("camera", "image") and a point
    /// ("point", "point3D").
    pub camera_word: &'static str,
    pub point_word: &'static str,
    /// Per camera and per point, the input's id (empty: the index).
    pub camera_ids: Vec<u64>,
    pub point_ids: Vec<u64>,
    /// Per camera and per point, the line where it is given (empty: none).
    pub camera_lines: Vec<u32>,
    pub point_lines: Vec<u32>,
}

impl InputNames {
    fn name(&self, word: &str, i: usize, ids: &[u64], lines: &[u32]) -> String {
        let id = ids.get(i).copied().unwrap_or(i as u64);
        let mut out = format!("{word} {id}");
        if !self.file.as_os_str().is_empty() {
            out += &format!(" of {}", self.file.display());
        }
        if let Some(line) = lines.get(i) {
            out += &format!(" (line {line})");
        }
        out
    }

    /// Camera `i` as the input calls it.
    pub fn camera(&self, i: usize) -> String {
        self.name(self.camera_word, i, &self.camera_ids, &self.camera_lines)
    }

    /// Point `j` as the input calls it.
    pub fn point(&self, j: usize) -> String {
        self.name(self.point_word, j, &self.point_ids, &self.point_lines)
    }

    /// `error` with the cameras and points it names by index named as the
    /// input does; any other error unchanged.
    pub fn rename(&self, error: crate::Error) -> crate::Error {
        use crate::Error as E;
        let words = match error {
            E::BehindCamera { point, camera } => format!(
                "{} is behind {} that observes it",
                self.point(point),
                self.camera(camera)
            ),
            E::NonFiniteResidual { camera, point } => format!(
                "the reprojection error of {} in {} is not finite at the initial values (a \
                 non-finite or huge camera parameter, point or observation)",
                self.point(point),
                self.camera(camera)
            ),
            E::UnobservedCamera { camera } => format!(
                "{} has no observations, so its parameters are undetermined (hold them \
                 constant or remove it)",
                self.camera(camera)
            ),
            E::UnderdeterminedPoint {
                point,
                observations,
            } => format!(
                "{} is observed {observations} time(s): its depth is undetermined (hold it \
                 constant or remove it)",
                self.point(point)
            ),
            other => return other,
        };
        E::InvalidProblem(words)
    }
}

/// Parameters shared by several cameras of a problem: a COLMAP camera's
/// intrinsics, used by every image taken with it.
///
/// A camera of the solver is one image; its tangent vector lists all the
/// parameters its projection depends on, its own (the pose) and shared
/// ones (the intrinsics), in groups (`[pose, intrinsics]`). Each group of
/// each camera is a copy of one parameter block; cameras whose groups name
/// the same block hold equal values there, receive the same step and so
/// stay equal. The unknowns of the reduced camera system are the blocks'
/// parameters, each once: with P the 0/1 matrix that copies unknowns into
/// the cameras' tangent vectors (Δc = P Δu), the reduced system in the
/// unknowns is Pᵀ S P Δu = Pᵀ b (see linear/folded.rs).
#[derive(Clone, Debug, PartialEq)]
pub struct Layout {
    /// `unknown[κ·DIM + k]`: the unknown that parameter k of camera κ is.
    unknown: Vec<u32>,
    num_unknowns: usize,
    /// The blocks' unknowns are contiguous: block b is
    /// `block_start[b]..block_start[b + 1]`.
    block_start: Vec<u32>,
}

impl Layout {
    /// A layout from [`Layout::unknowns`] and [`Layout::block_starts`] (a
    /// distributed solve's shard gets them so), checked.
    pub(crate) fn from_parts(unknown: Vec<u32>, block_start: Vec<u32>) -> Result<Layout> {
        let n = block_start.last().copied().unwrap_or(0);
        let ordered =
            block_start.windows(2).all(|w| w[0] < w[1]) && block_start.first() == Some(&0);
        if !ordered || unknown.iter().any(|&u| u >= n) {
            return Err(Error::InvalidProblem(
                "parameter blocks: the layout's unknowns are out of order or out of range".into(),
            ));
        }
        Ok(Layout {
            unknown,
            num_unknowns: n as usize,
            block_start,
        })
    }

    /// The unknown of parameter k of camera κ is `unknown[κ·dim + k]`.
    pub(crate) fn unknowns(&self) -> &[u32] {
        &self.unknown
    }

    /// Where each block's unknowns start (one more entry: the end).
    pub(crate) fn block_starts(&self) -> &[u32] {
        &self.block_start
    }

    /// Makes the constant parameters agree between copies: an unknown is
    /// constant when any copy of it is held (`fixed[κ]` bit k), and then
    /// every copy is.
    pub(crate) fn unify(&self, fixed: &mut [u32], dim: usize) {
        let mut held = vec![false; self.num_unknowns];
        for (i, &u) in self.unknown.iter().enumerate() {
            if fixed[i / dim] & (1 << (i % dim)) != 0 {
                held[u as usize] = true;
            }
        }
        for (i, &u) in self.unknown.iter().enumerate() {
            if held[u as usize] {
                fixed[i / dim] |= 1 << (i % dim);
            }
        }
    }

    /// Number of unknowns not held constant (after [`Layout::unify`]).
    pub(crate) fn num_free(&self, fixed: &[u32], dim: usize) -> usize {
        let mut free = vec![false; self.num_unknowns];
        for (i, &u) in self.unknown.iter().enumerate() {
            if fixed[i / dim] & (1 << (i % dim)) == 0 {
                free[u as usize] = true;
            }
        }
        free.iter().filter(|f| **f).count()
    }
}

/// [`Problem::new`]'s checks and arrangement of the observations, which do
/// not depend on the camera model (compiled once): the blocks sorted by
/// (point, camera), each point's start, and the keypoints of blocks of
/// several.
#[allow(clippy::type_complexity)]
fn arrange(
    nc: usize,
    points: &[[f64; 3]],
    mut observations: Vec<Observation>,
) -> Result<(Vec<Observation>, Vec<usize>, Vec<u32>, Vec<[f64; 2]>)> {
    let np = points.len();
    for (i, o) in observations.iter().enumerate() {
        if o.camera as usize >= nc {
            return Err(Error::InvalidProblem(format!(
                "observation {i}: camera {} out of range (there are {nc})",
                o.camera
            )));
        }
        if o.point as usize >= np {
            return Err(Error::InvalidProblem(format!(
                "observation {i}: point {} out of range (there are {np})",
                o.point
            )));
        }
        if !o.xy.iter().all(|v| v.is_finite()) {
            return Err(Error::InvalidProblem(format!(
                "observation {i} (camera {}, point {}): non-finite coordinate",
                o.camera, o.point
            )));
        }
    }
    for (i, p) in points.iter().enumerate() {
        if !p.iter().all(|v| v.is_finite()) {
            return Err(Error::InvalidProblem(format!(
                "point {i}: non-finite coordinate"
            )));
        }
    }
    if u32::try_from(observations.len()).is_err() {
        return Err(Error::InvalidProblem(format!(
            "{} observations: lieba numbers observations in 32 bits",
            observations.len()
        )));
    }
    // In place (a stable sort's buffer is half the observations again):
    // a block's keypoints are ordered by their pixels, so that the
    // order is the same whatever the input's.
    observations.sort_unstable_by(|a, b| {
        (a.point, a.camera)
            .cmp(&(b.point, b.camera))
            .then(a.xy[0].total_cmp(&b.xy[0]))
            .then(a.xy[1].total_cmp(&b.xy[1]))
    });
    let (observations, keypoint_start, keypoints) = group_keypoints(observations);
    let mut point_start = vec![0usize; np + 1];
    for o in &observations {
        point_start[o.point as usize + 1] += 1;
    }
    for i in 0..np {
        point_start[i + 1] += point_start[i];
    }
    Ok((observations, point_start, keypoint_start, keypoints))
}

impl<C: CameraModel> Problem<C> {
    /// Builds a problem, sorting the observations by (point, camera) and
    /// checking that every index is in range and every number finite. A
    /// camera that sees a point several times gives one residual per
    /// observation (see the module documentation).
    pub fn new(
        cameras: Vec<C>,
        points: Vec<[f64; 3]>,
        observations: Vec<Observation>,
    ) -> Result<Self> {
        let (nc, np) = (cameras.len(), points.len());
        let (observations, point_start, keypoint_start, keypoints) =
            arrange(nc, &points, observations)?;
        Ok(Problem {
            fixed: vec![0; nc],
            fixed_points: vec![false; np],
            cameras,
            points,
            observations,
            point_start,
            keypoint_start,
            keypoints,
            zero_behind: false,
            layout: None,
            names: None,
        })
    }

    /// Gives an observation whose point is behind its camera the residual
    /// 0, as COLMAP does, instead of refusing the state (see the field).
    pub fn set_zero_behind(&mut self, on: bool) {
        self.zero_behind = on;
    }

    /// Names the cameras and points as the input does, for errors about
    /// them (see [`InputNames`]).
    pub fn set_input_names(&mut self, names: InputNames) {
        self.names = Some(std::sync::Arc::new(names));
    }

    /// What the input calls the cameras and points, if it was said.
    pub fn input_names(&self) -> Option<&InputNames> {
        self.names.as_deref()
    }

    /// `error` with its cameras and points named as the input does.
    pub(crate) fn rename(&self, error: crate::Error) -> crate::Error {
        match &self.names {
            Some(n) => n.rename(error),
            None => error,
        }
    }

    /// Whether observations behind their camera count as residual 0.
    pub fn zero_behind(&self) -> bool {
        self.zero_behind
    }

    /// The keypoints of block `i` (an index into the sorted observations)
    /// when it has several, `None` when it has one (its `xy`).
    #[inline(always)]
    pub(crate) fn keypoints_of_block(&self, i: usize) -> Option<&[[f64; 2]]> {
        if self.keypoint_start.is_empty() {
            return None;
        }
        let (a, b) = (
            self.keypoint_start[i] as usize,
            self.keypoint_start[i + 1] as usize,
        );
        (b - a > 1).then(|| &self.keypoints[a..b])
    }

    /// Number of blocks (distinct (point, camera) pairs) that see several
    /// keypoints.
    pub fn num_repeated(&self) -> usize {
        (0..self.observations.len())
            .filter(|&i| self.keypoints_of_block(i).is_some())
            .count()
    }

    /// Every residual's observation (one per keypoint, repeats included),
    /// sorted by (point, camera), a block's keypoints by their pixels.
    pub fn all_observations(&self) -> Vec<Observation> {
        let mut out = Vec::with_capacity(self.num_observations());
        out.extend(self.iter_observations());
        out
    }

    /// [`Problem::all_observations`] without the copy.
    pub fn iter_observations(&self) -> impl Iterator<Item = Observation> + '_ {
        self.observations
            .iter()
            .enumerate()
            .flat_map(move |(i, &o)| {
                let (one, many) = match self.keypoints_of_block(i) {
                    None => (Some(o), &[][..]),
                    Some(kps) => (None, kps),
                };
                one.into_iter()
                    .chain(many.iter().map(move |&xy| Observation { xy, ..o }))
            })
    }

    /// The residuals' observations of point α (see
    /// [`Problem::all_observations`]).
    pub fn all_observations_of(&self, point: usize) -> Vec<Observation> {
        let mut out = Vec::new();
        for i in self.point_start[point]..self.point_start[point + 1] {
            self.push_residuals(i, &mut out);
        }
        out
    }

    fn push_residuals(&self, i: usize, out: &mut Vec<Observation>) {
        let o = self.observations[i];
        match self.keypoints_of_block(i) {
            None => out.push(o),
            Some(kps) => out.extend(kps.iter().map(|&xy| Observation { xy, ..o })),
        }
    }

    /// Declares which cameras share parameter blocks. `groups` are the
    /// sizes of the groups of a camera's tangent vector (summing to DIM,
    /// e.g. `[6, 4]` for a pose and four intrinsics); `block_of[κ·G + g]`
    /// names the block that group g of camera κ is a copy of. Cameras that
    /// name one block must hold equal values in that group (the caller
    /// builds them from one source) and the block must be the same group g
    /// in each. Replaces any earlier layout.
    pub fn share_blocks(&mut self, groups: &[usize], block_of: &[u32]) -> Result<()> {
        let ng = groups.len();
        let nc = self.cameras.len();
        if groups.iter().sum::<usize>() != C::DIM || block_of.len() != ng * nc {
            return Err(Error::InvalidProblem(format!(
                "parameter blocks: groups {groups:?} must sum to {} and name a block for each \
                 of the {nc} cameras' {ng} groups ({} given)",
                C::DIM,
                block_of.len()
            )));
        }
        // Block id → (group, first unknown).
        let mut start: std::collections::HashMap<u32, (usize, u32)> = Default::default();
        let mut unknown = Vec::with_capacity(nc * C::DIM);
        let mut next = 0u32;
        let mut block_start = vec![0u32];
        for k in 0..nc {
            for (g, &size) in groups.iter().enumerate() {
                let b = block_of[k * ng + g];
                let &mut (group, first) = start.entry(b).or_insert_with(|| {
                    next += size as u32;
                    block_start.push(next);
                    (g, next - size as u32)
                });
                if group != g {
                    return Err(Error::InvalidProblem(format!(
                        "parameter block {b} is group {group} of one camera and group {g} of \
                         camera {k}"
                    )));
                }
                unknown.extend((0..size as u32).map(|i| first + i));
            }
        }
        self.layout = Some(Layout {
            unknown,
            num_unknowns: next as usize,
            block_start,
        });
        Ok(())
    }

    /// The shared parameter blocks, if any ([`Problem::share_blocks`]).
    pub fn layout(&self) -> Option<&Layout> {
        self.layout.as_ref()
    }

    pub fn num_cameras(&self) -> usize {
        self.cameras.len()
    }

    pub fn num_points(&self) -> usize {
        self.points.len()
    }

    /// Number of residuals: one per observation, repeats included.
    pub fn num_observations(&self) -> usize {
        if self.keypoints.is_empty() {
            self.observations.len()
        } else {
            self.keypoints.len()
        }
    }

    /// Number of blocks: distinct (point, camera) pairs.
    #[cfg(test)]
    pub(crate) fn num_blocks(&self) -> usize {
        self.observations.len()
    }

    /// The blocks, one per distinct (point, camera), sorted so; a block
    /// that sees several keypoints has their mean as `xy`
    /// ([`Problem::all_observations`] lists each).
    pub fn observations(&self) -> &[Observation] {
        &self.observations
    }

    /// Per camera, the mask of constant parameters (bit k = parameter k).
    pub fn fixed(&self) -> &[u32] {
        &self.fixed
    }

    /// The blocks of point α (see [`Problem::observations`]).
    pub fn observations_of(&self, point: usize) -> &[Observation] {
        &self.observations[self.point_start[point]..self.point_start[point + 1]]
    }

    pub(crate) fn point_ranges(&self) -> &[usize] {
        &self.point_start
    }

    /// What the point-side kernels read of the problem, without its camera
    /// model: the block kernels (schur.rs, the covariance) are compiled per
    /// camera block size, not per camera type ([`crate::camera::BLOCK_SIZES`]).
    pub(crate) fn tracks(&self) -> Tracks<'_> {
        Tracks {
            num_cameras: self.cameras.len(),
            points: &self.points,
            observations: &self.observations,
            point_start: &self.point_start,
            fixed_points: &self.fixed_points,
        }
    }

    /// Holds tangent parameter `param` (an index into `C::PARAM_NAMES`) of
    /// camera `camera` constant.
    pub fn fix(&mut self, camera: usize, param: usize) -> Result<()> {
        if camera >= self.cameras.len() || param >= C::DIM {
            return Err(Error::InvalidOption(format!(
                "cannot fix parameter {param} of camera {camera}: there are {} cameras with {} parameters",
                self.cameras.len(),
                C::DIM
            )));
        }
        self.fixed[camera] |= 1 << param;
        Ok(())
    }

    /// Holds point `point` constant.
    pub fn fix_point(&mut self, point: usize) -> Result<()> {
        let n = self.points.len();
        let slot = self.fixed_points.get_mut(point).ok_or_else(|| {
            Error::InvalidOption(format!("cannot fix point {point}: there are {n}"))
        })?;
        *slot = true;
        Ok(())
    }

    /// Per point, whether it is held constant.
    pub fn fixed_points(&self) -> &[bool] {
        &self.fixed_points
    }

    /// Number of points that are not held constant.
    pub(crate) fn num_free_points(&self) -> usize {
        self.fixed_points.iter().filter(|f| !**f).count()
    }

    /// Number of free camera unknowns given the constant parameters
    /// `fixed` (the caller's and the gauge's, unified over shared blocks):
    /// a shared parameter counts once.
    pub(crate) fn num_free_camera_params(&self, fixed: &[u32]) -> usize {
        if let Some(layout) = &self.layout {
            return layout.num_free(fixed, C::DIM);
        }
        let all = (1u32 << C::DIM) - 1;
        fixed.iter().map(|f| (all & !f).count_ones() as usize).sum()
    }

    /// E of Eq. 4 in pixels² (Σ squared pixel residuals over every
    /// keypoint, not divided by f0²), `None` when some point is behind a
    /// camera that observes it (0 for it under [`Problem::zero_behind`]).
    pub fn sum_squared_residuals(&self) -> Option<f64> {
        let mut sum = 0.0;
        for (i, o) in self.observations.iter().enumerate() {
            let Some(p) = self.cameras[o.camera as usize].project(&self.points[o.point as usize])
            else {
                if self.zero_behind {
                    continue;
                }
                return None;
            };
            let one = |xy: &[f64; 2]| {
                let (dx, dy) = (p[0] - xy[0], p[1] - xy[1]);
                dx * dx + dy * dy
            };
            match self.keypoints_of_block(i) {
                None => sum += one(&o.xy),
                Some(kps) => sum += kps.iter().map(one).sum::<f64>(),
            }
        }
        Some(sum)
    }
}

/// Observations sorted by (point, camera) into one block per distinct pair,
/// with the keypoints of each block when some block has several (see
/// `Problem::keypoint_start`). The blocks are compacted in the input's
/// allocation: a hostile file of one repeated line costs 16 bytes a
/// keypoint beside it, not a second copy.
fn group_keypoints(mut sorted: Vec<Observation>) -> (Vec<Observation>, Vec<u32>, Vec<[f64; 2]>) {
    let repeated = sorted
        .windows(2)
        .any(|w| w[0].point == w[1].point && w[0].camera == w[1].camera);
    if !repeated {
        return (sorted, Vec::new(), Vec::new());
    }
    let keypoints: Vec<[f64; 2]> = sorted.iter().map(|o| o.xy).collect();
    let mut start = Vec::new();
    let (mut i, mut kept) = (0, 0);
    while i < sorted.len() {
        let o = sorted[i];
        let mut j = i + 1;
        while j < sorted.len() && sorted[j].point == o.point && sorted[j].camera == o.camera {
            j += 1;
        }
        let n = (j - i) as f64;
        let sum = keypoints[i..j]
            .iter()
            .fold([0.0, 0.0], |s, k| [s[0] + k[0], s[1] + k[1]]);
        sorted[kept] = Observation {
            xy: [sum[0] / n, sum[1] / n],
            ..o
        };
        kept += 1;
        start.push(i as u32);
        i = j;
    }
    start.push(sorted.len() as u32);
    sorted.truncate(kept);
    sorted.shrink_to_fit();
    (sorted, start, keypoints)
}
