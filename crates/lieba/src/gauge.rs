//! The gauge (method.md §5, Eqs. 26–27).
//!
//! Scale and the world frame are unobservable. The problem is normalised so
//! that camera 1 sits at the origin with R₁ = I and camera 2 has j·t₂ = 1,
//!
//! ```text
//!     X′ = R₁ᵀ (X − t₁)/s,   R′κ = R₁ᵀ Rκ,   t′κ = R₁ᵀ (tκ − t₁)/s,
//!     s  = j · R₁ᵀ (t₂ − t₁)                                   (Eq. 27)
//! ```
//!
//! and those 7 unknowns (t₁, ω₁, j·t₂) are held constant. lieba divides by
//! |s| rather than s: dividing by a negative s would also reflect the scene
//! through the origin and put every point behind the cameras, so when
//! camera 2 lies on the negative side of the axis its component is fixed to
//! −1 instead of 1 (the same gauge, the other orientation). j is the axis
//! along which camera 2 is displaced most in camera 1's frame (so s is as
//! far from 0 as it can be), unless the caller names it. After solving, the
//! inverse map X = s R₁ X′ + t₁ (and likewise for the cameras) returns the
//! result to the caller's frame.

use crate::camera::CameraModel;
use crate::error::{Error, Result};
use crate::problem::Problem;
use crate::so3::{self, Mat3};

/// Which component of camera 2's position is fixed to 1.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum GaugeAxis {
    /// The axis of largest |R₁ᵀ(t₂ − t₁)| component.
    #[default]
    Auto,
    X,
    Y,
    Z,
}

impl std::str::FromStr for GaugeAxis {
    type Err = Error;
    fn from_str(s: &str) -> Result<Self> {
        match s {
            "auto" => Ok(GaugeAxis::Auto),
            "x" => Ok(GaugeAxis::X),
            "y" => Ok(GaugeAxis::Y),
            "z" => Ok(GaugeAxis::Z),
            _ => Err(Error::InvalidOption(format!(
                "gauge axis '{s}': expected auto, x, y or z"
            ))),
        }
    }
}

impl std::fmt::Display for GaugeAxis {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            GaugeAxis::Auto => "auto",
            GaugeAxis::X => "x",
            GaugeAxis::Y => "y",
            GaugeAxis::Z => "z",
        })
    }
}

/// The similarity of Eq. 27 and the constant parameters it implies.
#[derive(Clone, Debug)]
pub(crate) struct Gauge {
    r1: Mat3,
    t1: [f64; 3],
    /// |s| of Eq. 27.
    pub scale: f64,
    /// The value camera 2's component is fixed to, sign(s).
    pub fixed_value: f64,
    /// The chosen axis j (0, 1, 2).
    pub axis: usize,
    /// Per camera, the bits of the tangent parameters the gauge holds.
    pub fixed: Vec<u32>,
}

impl Gauge {
    /// Chooses the gauge for `problem` (needs at least 2 cameras whose
    /// centres differ).
    pub fn choose<C: CameraModel>(problem: &Problem<C>, axis: GaugeAxis) -> Result<Self> {
        if problem.num_cameras() < 2 {
            return Err(Error::InvalidProblem(
                "the gauge needs at least two cameras".into(),
            ));
        }
        let (c1, c2) = (&problem.cameras[0], &problem.cameras[1]);
        let (r1, t1) = (c1.rotation(), c1.centre());
        let t2 = c2.centre();
        let d = so3::mul_t_vec(&r1, &[t2[0] - t1[0], t2[1] - t1[1], t2[2] - t1[2]]);
        let axis = match axis {
            GaugeAxis::X => 0,
            GaugeAxis::Y => 1,
            GaugeAxis::Z => 2,
            GaugeAxis::Auto => (0..3)
                .max_by(|&a, &b| d[a].abs().total_cmp(&d[b].abs()))
                .unwrap_or(0),
        };
        let signed = d[axis];
        let scale = signed.abs();
        let baseline = so3::dot(&d, &d).sqrt();
        // |s| must be a usable fraction of the baseline, or the normalised
        // problem is scaled by a near-zero number.
        if !(scale > 1e-6 * baseline) || !(baseline > 0.0) || !scale.is_finite() {
            return Err(Error::InvalidProblem(format!(
                "gauge: camera 2 is not displaced from camera 1 along axis {} \
                 (displacement in camera 1's frame {d:?}); choose another --gauge-axis",
                ["x", "y", "z"][axis]
            )));
        }
        let mut fixed = vec![0u32; problem.num_cameras()];
        fixed[0] = (0b111 << C::CENTRE) | (0b111 << C::ROTATION);
        fixed[1] = 1 << (C::CENTRE + axis);
        Ok(Gauge {
            r1,
            t1,
            scale,
            fixed_value: signed.signum(),
            axis,
            fixed,
        })
    }

    /// Moves the problem into the normalised frame.
    pub fn normalise<C: CameraModel>(&self, problem: &mut Problem<C>) {
        for c in &mut problem.cameras {
            *c = c.in_frame(&self.r1, &self.t1, self.scale);
        }
        for x in &mut problem.points {
            let d = [x[0] - self.t1[0], x[1] - self.t1[1], x[2] - self.t1[2]];
            let p = so3::mul_t_vec(&self.r1, &d);
            *x = [p[0] / self.scale, p[1] / self.scale, p[2] / self.scale];
        }
    }

    /// Moves the problem back to the frame it was given in.
    pub fn restore<C: CameraModel>(&self, problem: &mut Problem<C>) {
        // The inverse of X′ = R₁ᵀ(X − t₁)/s is the same kind of map with
        // R = R₁ᵀ, t = −R₁ᵀ t₁ / s, scale 1/s.
        let rinv = so3::transpose(&self.r1);
        let tt = so3::mul_t_vec(&self.r1, &self.t1);
        let tinv = [
            -tt[0] / self.scale,
            -tt[1] / self.scale,
            -tt[2] / self.scale,
        ];
        let sinv = 1.0 / self.scale;
        for c in &mut problem.cameras {
            *c = c.in_frame(&rinv, &tinv, sinv);
        }
        for x in &mut problem.points {
            let p = so3::mul_vec(&self.r1, x);
            *x = [
                p[0] * self.scale + self.t1[0],
                p[1] * self.scale + self.t1[1],
                p[2] * self.scale + self.t1[2],
            ];
        }
    }
}
