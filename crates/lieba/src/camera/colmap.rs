//! A COLMAP image as a camera of the solver: its pose cam_from_world
//! (x_cam = R X + t) and its camera's intrinsics in model `M`
//! ([`crate::intrinsics`]), the pixel being COLMAP's `ImgFromCam` of x_cam.
//!
//! The tangent-space correction is δ = (ω, Δt, Δparams), DIM = 6 +
//! `M::NUM_PARAMS`, in two groups: the pose (ω, Δt), the image's own, and
//! the intrinsics, which every image of one COLMAP camera shares
//! ([`crate::problem::Problem::share_blocks`]). The rotation is corrected
//! on the left, R ← exp([ω]×) R, the rest additively. With q = R X and
//! g_i = ∂pixel_i/∂x_cam (the model's point Jacobian),
//!
//! ```text
//!     ∂pixel_i/∂ω = (q × g_i)ᵀ,  ∂pixel_i/∂t = g_iᵀ,  ∂pixel_i/∂X = (Rᵀ g_i)ᵀ,
//! ```
//!
//! and ∂pixel/∂params is the model's own. Under the change of world frame
//! X′ = rᵀ(X − t0)/s the pose becomes R′ = R r, t′ = (R t0 + t)/s (x_cam
//! scales by s, which no model's pixel sees) and the intrinsics stay.

use super::CameraModel;
use crate::intrinsics::Intrinsics;
use crate::so3::{self, Mat3};
use std::marker::PhantomData;

/// The most parameters of a COLMAP model (RAD_TAN_THIN_PRISM_FISHEYE's 16).
pub const MAX_INTRINSICS: usize = 16;

/// Index of ω and t in the tangent vector; the intrinsics follow at 6.
pub(crate) const OMEGA: usize = 0;
pub(crate) const T: usize = 3;
/// Where the intrinsics start in the tangent vector.
pub const INTRINSICS: usize = 6;

/// The names of the tangent parameters: the pose's, then the intrinsics'
/// by position (the model's own names are `M::PARAM_NAMES`).
const NAMES: [&str; INTRINSICS + MAX_INTRINSICS] = [
    "wx", "wy", "wz", "tx", "ty", "tz", "p0", "p1", "p2", "p3", "p4", "p5", "p6", "p7", "p8", "p9",
    "p10", "p11", "p12", "p13", "p14", "p15",
];

/// A COLMAP image: pose and the intrinsics of its camera in model `M`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ColmapCamera<M: Intrinsics> {
    /// cam_from_world rotation.
    pub r: Mat3,
    pub t: [f64; 3],
    /// The model's parameters in COLMAP's order; entries from
    /// `M::NUM_PARAMS` on are unused (0).
    pub params: [f64; MAX_INTRINSICS],
    model: PhantomData<M>,
}

impl<M: Intrinsics> ColmapCamera<M> {
    /// From a pose and the model's parameters (`params.len()` must be
    /// `M::NUM_PARAMS`; extra entries are ignored, missing ones are 0).
    pub fn new(r: Mat3, t: [f64; 3], params: &[f64]) -> Self {
        let mut p = [0.0; MAX_INTRINSICS];
        let n = params.len().min(M::NUM_PARAMS);
        p[..n].copy_from_slice(&params[..n]);
        ColmapCamera {
            r,
            t,
            params: p,
            model: PhantomData,
        }
    }

    /// The model's parameters.
    pub fn intrinsics(&self) -> &[f64] {
        &self.params[..M::NUM_PARAMS]
    }
}

impl<M: Intrinsics> CameraModel for ColmapCamera<M> {
    const DIM: usize = INTRINSICS + M::NUM_PARAMS;
    const PARAM_NAMES: &'static [&'static str] = NAMES.split_at(INTRINSICS + M::NUM_PARAMS).0;

    #[inline(always)]
    fn project(&self, x: &[f64; 3]) -> Option<[f64; 2]> {
        let q = so3::mul_vec(&self.r, x);
        let p = [q[0] + self.t[0], q[1] + self.t[1], q[2] + self.t[2]];
        M::project::<false>(&self.params, p, &mut [], &mut [0.0; 6])
    }

    #[inline(always)]
    fn project_with_jacobians(
        &self,
        x: &[f64; 3],
        jc: &mut [f64],
        jp: &mut [f64; 6],
    ) -> Option<[f64; 2]> {
        let q = so3::mul_vec(&self.r, x);
        let p = [q[0] + self.t[0], q[1] + self.t[1], q[2] + self.t[2]];
        let n = M::NUM_PARAMS;
        let mut d_params = [0.0; 2 * MAX_INTRINSICS];
        let mut d_point = [0.0; 6];
        let pixel = M::project::<true>(&self.params, p, &mut d_params, &mut d_point)?;
        for i in 0..2 {
            let g = [d_point[3 * i], d_point[3 * i + 1], d_point[3 * i + 2]];
            let gw = so3::cross(&q, &g);
            let gx = so3::mul_t_vec(&self.r, &g);
            let o = i * Self::DIM;
            for k in 0..3 {
                jc[o + OMEGA + k] = gw[k];
                jc[o + T + k] = g[k];
                jp[i * 3 + k] = gx[k];
            }
            jc[o + INTRINSICS..o + INTRINSICS + n].copy_from_slice(&d_params[i * n..(i + 1) * n]);
        }
        Some(pixel)
    }

    #[inline(always)]
    fn retract(&self, delta: &[f64]) -> Self {
        let w = [delta[OMEGA], delta[OMEGA + 1], delta[OMEGA + 2]];
        let mut params = self.params;
        for k in 0..M::NUM_PARAMS {
            params[k] += delta[INTRINSICS + k];
        }
        let (r, t) = so3::retract_pose(&self.r, &self.t, w, [delta[T], delta[T + 1], delta[T + 2]]);
        ColmapCamera {
            r,
            t,
            params,
            model: PhantomData,
        }
    }

    fn focal_px(&self) -> Option<f64> {
        M::smallest_focal(&self.params)
    }
    fn centre(&self) -> [f64; 3] {
        so3::pose_centre(&self.r, &self.t)
    }

    /// Rᵀ: its columns are the camera axes (x right, y down, z forward) in
    /// the world frame.
    fn rotation(&self) -> Mat3 {
        so3::transpose(&self.r)
    }

    fn in_frame(&self, r: &Mat3, t: &[f64; 3], s: f64) -> Self {
        let (r, t) = so3::pose_in_frame(&self.r, &self.t, r, t, s);
        ColmapCamera { r, t, ..*self }
    }

    const WIRE_LEN: usize = 12 + MAX_INTRINSICS;
    fn to_wire(&self, out: &mut Vec<f64>) {
        super::mat3_to_wire(&self.r, out);
        out.extend_from_slice(&self.t);
        out.extend_from_slice(&self.params);
    }
    fn from_wire(v: &[f64]) -> Self {
        let mut c = ColmapCamera::new(super::mat3_from_wire(&v[0..9]), [v[9], v[10], v[11]], &[]);
        c.params.copy_from_slice(&v[12..12 + MAX_INTRINSICS]);
        c
    }
    fn wire_model() -> String {
        format!("colmap:{}", M::NAME)
    }
}
