//! lieba: bundle adjustment in the formulation of Kanatani and Sugaya
//! (the mathematics: `docs/method.md` at the repository's root) — rotations
//! corrected in so(3), analytic derivatives, Levenberg–Marquardt, the gauge
//! fixed by normalisation, the points eliminated by the Schur complement.
//!
//! The modules below are listed in the order data flows through a solve:
//! read → initial values → options, gauge and preprocessing → evaluate →
//! Schur → linear solve → strategy and LM → summary → covariance → report
//! (and [`refine`], a problem of a camera model known at run time). The paper's
//! reproductions (the two-view pipeline, its experiment and the synthetic
//! generator) are in [`paper`], built on that core.

// Each module uses only those above it (tests/layout.rs checks this).
// The unit tests' scratch directories (the workspace's one helper, shared
// with the test files).
#[cfg(test)]
mod scratch {
    include!(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/tests/common/scratch.rs"
    ));
}
// Foundations:
mod error;
#[macro_use]
mod words;
mod rng;
mod simd;
pub mod so3;
pub mod intrinsics;
pub mod camera;
mod loss;
mod problem;
// What the caller asks for, and how the frame is fixed:
mod options;
mod gauge;
// Reading a problem and its initial values:
pub mod io;
pub mod init;
// Preparing the solve:
mod preprocess;
// One LM iteration: evaluate, eliminate the points, solve for the cameras:
mod blocks;
mod evaluate;
mod schur;
mod linear;
// The minimizer and what it reports:
mod summary;
mod verdict;
mod strategy;
mod lm;
// Past one machine: the same LM over shards of the points.
pub mod distributed;
// How sure the solution is:
pub mod covariance;
// The HTML report: the `report` feature (lieba-cli and lieba-py turn it on).
#[cfg(feature = "report")]
pub mod report;
// A problem of a camera model known at run time, and the COLMAP model's
// solve through it:
pub mod refine;
// The paper's reproductions, built on the above:
pub mod paper;

pub use camera::{BalCamera, CameraModel, KanataniCamera};
pub use covariance::{covariance, Covariance, CovarianceGauge, CovarianceOptions};
pub use error::{Error, GaugeFailure, Location, ProjectionFailure, Result};
pub use gauge::GaugeParams;
pub use init::InitReport;
pub use lm::{solve, solve_with_callback};
pub use loss::Loss;
pub use options::{
    GaugeAxis, GaugeMethod, LinearSolver, Options, Preconditioner, Refine, Strategy,
};
pub use problem::{InputNames, Observation, Problem};
pub use simd::level as simd_level;
pub use summary::{IterationRecord, Seconds, StopMeasure, Summary, Termination};
pub use words::counted;

/// The options a user can set by name, for front ends (the CLI's flags,
/// Python's keywords): [`options::SPECS`], [`Options::set`].
pub mod option_specs {
    pub use crate::options::{spec, Kind, Spec, Value, SPECS};
}
