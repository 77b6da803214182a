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
        })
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

    /// Number of free camera parameters given the extra `gauge` mask bits.
    pub(crate) fn num_free_camera_params(&self, gauge: &[u32]) -> usize {
        let all = (1u32 << C::DIM) - 1;
        self.fixed
            .iter()
            .zip(gauge)
            .map(|(f, g)| (all & !(f | g)).count_ones() as usize)
            .sum()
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
