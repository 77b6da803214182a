//! The bundle-adjustment problem: cameras, points and the observations that
//! tie them, stored contiguously by point (all observations of point 0,
//! then of point 1, …, each point's sorted by camera), which is the order
//! in which the Schur complement consumes them.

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
    /// Which parameters several cameras share; `None`: every camera's
    /// parameters are its own (the paper's and BAL's cameras).
    pub(crate) layout: Option<Layout>,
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

impl<C: CameraModel> Problem<C> {
    /// Builds a problem, sorting the observations by (point, camera) and
    /// checking that every index is in range, every number finite, and no
    /// camera sees the same point twice.
    pub fn new(
        cameras: Vec<C>,
        points: Vec<[f64; 3]>,
        mut observations: Vec<Observation>,
    ) -> Result<Self> {
        let (nc, np) = (cameras.len(), points.len());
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
        observations.sort_by_key(|o| (o.point, o.camera));
        for w in observations.windows(2) {
            if w[0].point == w[1].point && w[0].camera == w[1].camera {
                return Err(Error::InvalidProblem(format!(
                    "camera {} observes point {} twice",
                    w[0].camera, w[0].point
                )));
            }
        }
        let mut point_start = vec![0usize; np + 1];
        for o in &observations {
            point_start[o.point as usize + 1] += 1;
        }
        for i in 0..np {
            point_start[i + 1] += point_start[i];
        }
        Ok(Problem {
            fixed: vec![0; nc],
            fixed_points: vec![false; np],
            cameras,
            points,
            observations,
            point_start,
            layout: None,
        })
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

    pub fn num_observations(&self) -> usize {
        self.observations.len()
    }

    /// All observations, sorted by (point, camera).
    pub fn observations(&self) -> &[Observation] {
        &self.observations
    }

    /// Per camera, the mask of constant parameters (bit k = parameter k).
    pub fn fixed(&self) -> &[u32] {
        &self.fixed
    }

    /// The observations of point α.
    pub fn observations_of(&self, point: usize) -> &[Observation] {
        &self.observations[self.point_start[point]..self.point_start[point + 1]]
    }

    pub(crate) fn point_ranges(&self) -> &[usize] {
        &self.point_start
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

    /// E of Eq. 4 in pixels² (Σ squared pixel residuals, not divided by f0²),
    /// `None` when some point is behind a camera that observes it.
    pub fn sum_squared_residuals(&self) -> Option<f64> {
        let mut sum = 0.0;
        for o in &self.observations {
            let p = self.cameras[o.camera as usize].project(&self.points[o.point as usize])?;
            let (dx, dy) = (p[0] - o.xy[0], p[1] - o.xy[1]);
            sum += dx * dx + dy * dy;
        }
        Some(sum)
    }
}
