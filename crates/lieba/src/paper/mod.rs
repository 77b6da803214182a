//! The paper's reproductions, built on the core (they use [`crate::solve`]
//! and the camera models like any other caller, and the core does not use
//! them):
//!
//! - [`two_view`]: the two-view pipeline of method.md §9 — the fundamental
//!   matrix by Hartley's normalised 8-point method, the focal lengths
//!   (Bougnoux), the relative pose, triangulation and bundle adjustment,
//!   compared with the optimal F;
//! - [`experiment`]: the paper's two-view experiment (Sec. 7.1), simulated;
//! - [`synthetic`]: seeded synthetic BAL problems of any size;
//! - [`accuracy`]: the predicted covariance checked against simulated
//!   scatter (NEES, trace ratios, the KCR lower bound).

pub mod accuracy;
pub mod experiment;
pub mod synthetic;
pub mod two_view;

use crate::so3::{self, Mat3};

/// The axes of a camera at `centre` looking at `target`, as the columns of
/// a rotation (lieba's R, camera to world): z the unit viewing direction,
/// x = (0, 1, 0) × z normalised (horizontal), y = z × x.
pub(crate) fn look_at(centre: [f64; 3], target: [f64; 3]) -> Mat3 {
    let v = [
        target[0] - centre[0],
        target[1] - centre[1],
        target[2] - centre[2],
    ];
    let n = so3::dot(&v, &v).sqrt();
    let z = [v[0] / n, v[1] / n, v[2] / n];
    let x = so3::cross(&[0.0, 1.0, 0.0], &z);
    let nx = so3::dot(&x, &x).sqrt();
    let x = [x[0] / nx, x[1] / nx, x[2] / nx];
    let y = so3::cross(&z, &x);
    [[x[0], y[0], z[0]], [x[1], y[1], z[1]], [x[2], y[2], z[2]]]
}
