//! A problem whose camera model is known only at run time, behind one
//! object-safe trait: what [`refine_scene`] hands a front end's solve of a
//! COLMAP model.
//!
//! Why erased: `refine_scene` builds the problem in one of 36 camera types
//! (18 COLMAP models, with or without a rig). Were the front end's solve
//! generic over the type, every crate that implements it (the CLI, the
//! Python module, tests) would compile the whole solver once per type
//! again: a generic is instantiated in the crate that calls it. Behind
//! [`AnyProblem`] the solver is compiled here, once per type.

use crate::covariance::{Covariance, CovarianceOptions};
use crate::error::Result;
use crate::gauge::GaugeParams;
use crate::io::{ColmapKind, ColmapProblem, ImageCamera, Scene, VisitColmap};
use crate::options::Options;
use crate::problem::Problem;
use crate::summary::{IterationRecord, Summary};
use std::any::Any;

/// A [`Problem`] of some camera model, with what a front end does to it.
/// Every `Problem<C>` is one.
pub trait AnyProblem: Send {
    fn num_cameras(&self) -> usize;
    fn num_points(&self) -> usize;
    fn num_observations(&self) -> usize;
    /// The camera model's parameter names (`CameraModel::PARAM_NAMES`).
    fn param_names(&self) -> &'static [&'static str];
    /// [`Problem::fix`].
    fn fix(&mut self, camera: usize, param: usize) -> Result<()>;
    /// [`crate::solve_with_callback`].
    fn solve(
        &mut self,
        options: &Options,
        callback: &mut (dyn FnMut(&IterationRecord) -> bool + Send),
    ) -> Result<Summary>;
    /// [`crate::covariance()`].
    fn covariance(&self, options: &CovarianceOptions) -> Result<Covariance>;
    fn boxed_clone(&self) -> Box<dyn AnyProblem>;
    fn as_any(&self) -> &dyn Any;
    /// [`crate::report::write_report`] with `self` solved from `initial`
    /// (which must be a problem of the same camera model).
    #[cfg(feature = "report")]
    fn write_report(
        &self,
        path: &std::path::Path,
        title: &str,
        initial: &dyn AnyProblem,
        summary: &Summary,
        covariance: Option<&Covariance>,
    ) -> Result<()>;
}

impl<C: GaugeParams + Send + 'static> AnyProblem for Problem<C> {
    fn num_cameras(&self) -> usize {
        Problem::num_cameras(self)
    }
    fn num_points(&self) -> usize {
        Problem::num_points(self)
    }
    fn num_observations(&self) -> usize {
        Problem::num_observations(self)
    }
    fn param_names(&self) -> &'static [&'static str] {
        C::PARAM_NAMES
    }
    fn fix(&mut self, camera: usize, param: usize) -> Result<()> {
        Problem::fix(self, camera, param)
    }
    fn solve(
        &mut self,
        options: &Options,
        callback: &mut (dyn FnMut(&IterationRecord) -> bool + Send),
    ) -> Result<Summary> {
        crate::lm::solve_with_callback(self, options, callback)
    }
    fn covariance(&self, options: &CovarianceOptions) -> Result<Covariance> {
        crate::covariance::covariance(self, options)
    }
    fn boxed_clone(&self) -> Box<dyn AnyProblem> {
        Box::new(self.clone())
    }
    fn as_any(&self) -> &dyn Any {
        self
    }
    #[cfg(feature = "report")]
    fn write_report(
        &self,
        path: &std::path::Path,
        title: &str,
        initial: &dyn AnyProblem,
        summary: &Summary,
        covariance: Option<&Covariance>,
    ) -> Result<()> {
        let initial = initial
            .as_any()
            .downcast_ref::<Problem<C>>()
            .ok_or_else(|| {
                crate::Error::InvalidOption(
                    "the report's initial problem is of another camera model".into(),
                )
            })?;
        crate::report::write_report(path, title, initial, self, summary, covariance)
    }
}

/// Runs the solve of a COLMAP model's problem, whatever its camera model
/// and whether its images are rig cameras: what [`refine_scene`] calls
/// with the problem in the scene's model, what it holds and why, and the
/// warnings of its setup.
pub trait SolveColmap {
    fn solve(
        &mut self,
        problem: &mut dyn AnyProblem,
        held: &[String],
        warnings: &[String],
    ) -> Result<Summary>;
}

/// Refines `scene` in place the way COLMAP's bundle adjuster would
/// ([`ColmapProblem`] in the scene's camera model, of
/// [`RigCamera`](crate::camera::RigCamera)s when it has a rig of several
/// sensors, of [`ColmapCamera`](crate::camera::ColmapCamera)s otherwise;
/// solved by `solver`, written back). Returns the summary, with what was
/// held (`Summary::held`), and the setup's warnings.
pub fn refine_scene(
    scene: &mut Scene,
    options: &Options,
    solver: &mut dyn SolveColmap,
) -> Result<(Summary, Vec<String>)> {
    struct Visit<'a, 'b> {
        scene: &'a mut Scene,
        options: &'a Options,
        solver: &'a mut (dyn SolveColmap + 'b),
    }
    impl VisitColmap for Visit<'_, '_> {
        type Output = Result<(Summary, Vec<String>)>;
        fn visit<C: ImageCamera>(self) -> Self::Output {
            let mut cp = ColmapProblem::<C>::new(self.scene, self.options)?;
            let mut summary = self.solver.solve(&mut cp.problem, &cp.held, &cp.warnings)?;
            summary.held = std::mem::take(&mut cp.held);
            cp.write_back(self.scene)?;
            Ok((summary, std::mem::take(&mut cp.warnings)))
        }
    }
    ColmapKind::of(scene)?.visit(Visit {
        scene,
        options,
        solver,
    })
}
