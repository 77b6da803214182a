//! Preprocessing: what is solved for, and in which frame, before the first
//! evaluation (Ceres' `preprocessor`).
//!
//! 1. The gauge (method.md §5, [`crate::gauge`]) is chosen; its constants
//!    join the caller's (`fixed`, one bit per tangent parameter and camera).
//! 2. Problems that cannot be solved are refused: a camera with free
//!    parameters and no observation, a free point seen fewer than twice (its
//!    depth is undetermined).
//! 3. The unknowns are counted and with them the degrees of freedom of
//!    Eq. 33: dof = 2n − (unknowns − the frame's freedoms left among them).
//!    The frame's 7 freedoms are no unknowns of the statistic whichever the
//!    gauge, so e does not depend on the choice. Without redundancy
//!    (dof ≤ 0) the damped steps still lower the cost, but e is undefined
//!    and reported as NaN (null in JSON).
//! 4. The problem is moved into the normalised frame (Eq. 27), and after
//!    the solve back into the caller's; constant points come back exactly as
//!    given, not through the rounding of the map and its inverse.

use crate::camera::CameraModel;
use crate::error::{Error, Result};
use crate::gauge::{Gauge, GaugeParams};
use crate::options::Options;
use crate::problem::Problem;

/// The problem's unknowns and frame, as the minimizer sees them.
pub(crate) struct Preprocessed {
    pub gauge: Gauge,
    /// Per camera, the bits of the tangent parameters held constant: the
    /// caller's and the gauge's.
    pub fixed: Vec<u32>,
    /// 3·(free points) + free camera parameters after the gauge.
    pub num_unknowns: usize,
    /// 2n − (unknowns − unobservable freedoms among them), Eq. 33.
    pub dof: i64,
    constant_points: Vec<(usize, [f64; 3])>,
}

impl Preprocessed {
    /// Steps 1–3 above; the problem is not moved yet.
    pub fn new<C: GaugeParams>(problem: &Problem<C>, options: &Options) -> Result<Self> {
        let gauge = Gauge::choose(problem, options.gauge_axis)?;
        let mut fixed: Vec<u32> = problem
            .fixed
            .iter()
            .zip(&gauge.fixed)
            .map(|(a, b)| a | b)
            .collect();
        // A shared parameter is held in every copy or in none.
        if let Some(layout) = &problem.layout {
            layout.unify(&mut fixed, C::DIM);
        }
        let n = problem.num_observations();
        let num_unknowns = 3 * problem.num_free_points() + problem.num_free_camera_params(&fixed);
        let dof = 2 * n as i64 - (num_unknowns - gauge.free_freedoms.min(num_unknowns)) as i64;
        if n == 0 || num_unknowns == 0 {
            return Err(Error::NothingToSolve {
                observations: n,
                unknowns: num_unknowns,
            });
        }
        check_observability(problem, &fixed)?;
        let constant_points = (0..problem.num_points())
            .filter(|&a| problem.fixed_points[a])
            .map(|a| (a, problem.points[a]))
            .collect();
        Ok(Preprocessed {
            gauge,
            fixed,
            num_unknowns,
            dof,
            constant_points,
        })
    }

    /// Moves the problem into the normalised frame.
    pub fn normalise<C: CameraModel>(&self, problem: &mut Problem<C>) {
        self.gauge.normalise(problem);
    }

    /// Moves the problem back into the caller's frame.
    pub fn restore<C: CameraModel>(&self, problem: &mut Problem<C>) {
        self.gauge.restore(problem);
        for &(a, x) in &self.constant_points {
            problem.points[a] = x;
        }
    }
}

/// Step 2 above.
pub(crate) fn check_observability<C: CameraModel>(
    problem: &Problem<C>,
    fixed: &[u32],
) -> Result<()> {
    let all = (1u32 << C::DIM) - 1;
    let mut seen = vec![0usize; problem.num_cameras()];
    for o in &problem.observations {
        seen[o.camera as usize] += 1;
    }
    if let Some(camera) = (0..seen.len()).find(|&k| seen[k] == 0 && fixed[k] & all != all) {
        return Err(Error::UnobservedCamera { camera });
    }
    let ranges = problem.point_ranges();
    if let Some(point) = (0..problem.num_points())
        .find(|&a| !problem.fixed_points[a] && ranges[a + 1] - ranges[a] < 2)
    {
        return Err(Error::UnderdeterminedPoint {
            point,
            observations: ranges[point + 1] - ranges[point],
        });
    }
    Ok(())
}
