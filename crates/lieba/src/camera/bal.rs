//! The BAL camera (Snavely's Bundler model, "Bundle Adjustment in the
//! Large"): world-to-camera rotation R (stored in files as an angle-axis
//! vector) and translation t, focal length f, radial distortion k1, k2:
//!
//! ```text
//!     P = R X + t,   p = −P.xy / P.z,   x = f (1 + k1 |p|² + k2 |p|⁴) p
//! ```
//!
//! (image origin at the centre, y up).

use crate::so3::{self, Mat3};

/// A BAL camera.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BalCamera {
    /// World-to-camera rotation.
    pub r: Mat3,
    pub t: [f64; 3],
    pub f: f64,
    pub k1: f64,
    pub k2: f64,
}

impl BalCamera {
    /// From the 9 numbers of a BAL file: angle-axis r1 r2 r3, t1 t2 t3, f, k1, k2.
    pub fn from_params(p: &[f64; 9]) -> Self {
        BalCamera {
            r: so3::exp(&[p[0], p[1], p[2]]),
            t: [p[3], p[4], p[5]],
            f: p[6],
            k1: p[7],
            k2: p[8],
        }
    }

    /// The 9 numbers of a BAL file.
    pub fn to_params(&self) -> [f64; 9] {
        let w = so3::log(&self.r);
        [w[0], w[1], w[2], self.t[0], self.t[1], self.t[2], self.f, self.k1, self.k2]
    }
}
