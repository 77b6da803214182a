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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::camera::KanataniCamera;
    use crate::options::GaugeAxis;
    use crate::problem::Observation;
    use crate::schur::schur_equals_dense::problem;

    fn options(gauge_axis: GaugeAxis) -> Options {
        Options {
            gauge_axis,
            ..Options::default()
        }
    }

    /// The problem with `keep` deciding which observations stay.
    fn keeping(keep: impl Fn(&Observation) -> bool) -> Problem<KanataniCamera> {
        let p = problem();
        let obs = p
            .observations()
            .iter()
            .copied()
            .filter(|o| keep(o))
            .collect();
        Problem::new(p.cameras.clone(), p.points.clone(), obs).expect("a valid problem")
    }

    /// dof = 2n − (unknowns − the frame's freedoms left among them): 12
    /// points and 4 cameras of 9 are 72 unknowns, the paper's gauge holds
    /// 7 of them, and without a gauge the 7 are counted out instead, so
    /// dof is the same. A parameter the caller holds is one unknown less.
    #[test]
    fn dof_counts_observations_against_unknowns_and_the_gauge() {
        let p = problem();
        let n = p.num_observations() as i64;
        assert_eq!(n, 39, "12 points, 4 cameras, 9 views left out");
        let paper = Preprocessed::new(&p, &options(GaugeAxis::Auto)).expect("solvable");
        assert_eq!(paper.num_unknowns, 72 - 7);
        assert_eq!(paper.dof, 2 * n - 65);
        assert_eq!(paper.fixed, paper.gauge.fixed);

        let free = Preprocessed::new(&p, &options(GaugeAxis::None)).expect("solvable");
        assert_eq!(free.num_unknowns, 72);
        assert_eq!(free.dof, paper.dof);
        assert!(free.fixed.iter().all(|&f| f == 0));

        // The caller holds camera 3's f (not a pose parameter: the gauge
        // stays), joined with the gauge's bits.
        let mut held = p.clone();
        held.fixed[2] = 1 << 0;
        let pre = Preprocessed::new(&held, &options(GaugeAxis::Auto)).expect("solvable");
        assert!(pre.gauge.active);
        assert_eq!(pre.fixed[2], 1 << 0);
        assert_eq!(pre.fixed[0], pre.gauge.fixed[0]);
        assert_eq!(pre.num_unknowns, 64);
        assert_eq!(pre.dof, 2 * n - 64);
    }

    /// A free point seen once (or never) has no depth: refused with an
    /// error naming the point and how often it is seen; held constant it
    /// is accepted.
    #[test]
    fn an_underdetermined_point_is_refused_by_name() {
        let first_of_5 = problem()
            .observations_of(5)
            .first()
            .copied()
            .expect("point 5 is seen");
        let once = keeping(|o| o.point != 5 || *o == first_of_5);
        match Preprocessed::new(&once, &options(GaugeAxis::Auto)) {
            Err(e @ Error::UnderdeterminedPoint { .. }) => {
                assert!(matches!(
                    e,
                    Error::UnderdeterminedPoint {
                        point: 5,
                        observations: 1
                    }
                ));
                let text = e.to_string();
                assert!(
                    text.contains("point 5") && text.contains("1 time"),
                    "{text}"
                );
            }
            Err(e) => panic!("expected an underdetermined point, got {e}"),
            Ok(_) => panic!("a point seen once was accepted"),
        }
        let never = keeping(|o| o.point != 7);
        assert!(matches!(
            Preprocessed::new(&never, &options(GaugeAxis::Auto)),
            Err(Error::UnderdeterminedPoint {
                point: 7,
                observations: 0
            })
        ));
        let mut held = once;
        held.fixed_points[5] = true;
        let pre = Preprocessed::new(&held, &options(GaugeAxis::Auto)).expect("solvable");
        // The constant point fixes the frame: no gauge, 11 free points.
        assert!(!pre.gauge.active);
        assert_eq!(pre.num_unknowns, 3 * 11 + 36);
    }

    /// A camera with free parameters and no observation is refused; held
    /// whole it is accepted and counts no unknown. Nothing free at all is
    /// refused as nothing to solve.
    #[test]
    fn an_unobserved_camera_and_nothing_to_solve_are_refused() {
        let unseen = keeping(|o| o.camera != 3);
        assert!(matches!(
            Preprocessed::new(&unseen, &options(GaugeAxis::Auto)),
            Err(Error::UnobservedCamera { camera: 3 })
        ));
        let mut held = unseen;
        held.fixed[3] = (1 << 9) - 1;
        let pre = Preprocessed::new(&held, &options(GaugeAxis::Auto)).expect("solvable");
        assert!(pre.gauge.active);
        assert_eq!(pre.num_unknowns, 36 + 27 - 7);

        let mut frozen = problem();
        frozen.fixed.iter_mut().for_each(|f| *f = (1 << 9) - 1);
        frozen.fixed_points.iter_mut().for_each(|f| *f = true);
        assert!(matches!(
            Preprocessed::new(&frozen, &options(GaugeAxis::Auto)),
            Err(Error::NothingToSolve { unknowns: 0, .. })
        ));
    }

    /// Normalising and restoring through the preprocessing returns the
    /// problem to the caller's frame.
    #[test]
    fn normalise_and_restore_return_the_callers_frame() {
        let p = problem();
        let pre = Preprocessed::new(&p, &options(GaugeAxis::Auto)).expect("solvable");
        let mut q = p.clone();
        pre.normalise(&mut q);
        assert_ne!(q.points, p.points, "the paper's gauge moves the frame");
        pre.restore(&mut q);
        for (a, b) in q.points.iter().zip(&p.points) {
            for k in 0..3 {
                assert!((a[k] - b[k]).abs() <= 1e-12, "{a:?} vs {b:?}");
            }
        }
    }
}
