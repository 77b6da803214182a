//! A COLMAP image taken by a sensor of a rig, as a camera of the solver:
//! the pose of its frame rig_from_world (R_f, t_f), its sensor's
//! sensor_from_rig (R_s, t_s) and its camera's intrinsics in model `M`,
//!
//! ```text
//!     x_cam = R_s (R_f X + t_f) + t_s,
//! ```
//!
//! the pixel being COLMAP's `ImgFromCam` of x_cam.
//!
//! The tangent-space correction is δ = (ω_f, Δt_f, ω_s, Δt_s, Δparams),
//! DIM = 12 + `M::NUM_PARAMS`, in three groups: the frame's pose, which
//! every image of the frame shares, the sensor's pose, which every image of
//! the sensor shares, and the intrinsics, which every image of one COLMAP
//! camera shares ([`crate::problem::Problem::share_blocks`]). Both
//! rotations are corrected on the left, R ← exp([ω]×) R, the rest
//! additively. With q_f = R_f X, u = q_f + t_f, q_s = R_s u, g_i =
//! ∂pixel_i/∂x_cam (the model's point Jacobian) and h_i = R_sᵀ g_i,
//!
//! ```text
//!     ∂pixel_i/∂ω_f = (q_f × h_i)ᵀ,  ∂pixel_i/∂t_f = h_iᵀ,
//!     ∂pixel_i/∂ω_s = (q_s × g_i)ᵀ,  ∂pixel_i/∂t_s = g_iᵀ,
//!     ∂pixel_i/∂X = (R_fᵀ h_i)ᵀ,
//! ```
//!
//! and ∂pixel/∂params is the model's own. Under the change of world frame
//! X′ = rᵀ(X − t0)/s the frame's pose becomes R_f′ = R_f r, t_f′ = (R_f t0
//! + t_f)/s, as a [`super::ColmapCamera`]'s, and t_s′ = t_s/s: x_cam scales
//! by 1/s, which no model's pixel sees, and every copy of a sensor moves
//! the same way.

use super::colmap::MAX_INTRINSICS;
use super::CameraModel;
use crate::intrinsics::Intrinsics;
use crate::so3::{self, Mat3};
use std::marker::PhantomData;

/// Index of the frame's ω and t, the sensor's ω and t in the tangent
/// vector; the intrinsics follow at 12.
pub(crate) const OMEGA_F: usize = 0;
pub(crate) const T_F: usize = 3;
const OMEGA_S: usize = 6;
const T_S: usize = 9;
/// Where the intrinsics start in the tangent vector.
pub const INTRINSICS: usize = 12;

/// The names of the tangent parameters: the frame's pose, the sensor's
/// (s…), then the intrinsics by position (the model's own names are
/// `M::PARAM_NAMES`).
const NAMES: [&str; INTRINSICS + MAX_INTRINSICS] = [
    "wx", "wy", "wz", "tx", "ty", "tz", "swx", "swy", "swz", "stx", "sty", "stz", "p0", "p1", "p2",
    "p3", "p4", "p5", "p6", "p7", "p8", "p9", "p10", "p11", "p12", "p13", "p14", "p15",
];

/// An image of a rig's sensor: the frame's pose, the sensor's pose in the
/// rig and the intrinsics of its camera in model `M`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RigCamera<M: Intrinsics> {
    /// rig_from_world rotation and translation (the frame's).
    pub r_f: Mat3,
    pub t_f: [f64; 3],
    /// sensor_from_rig rotation and translation (the identity for a rig's
    /// reference sensor).
    pub r_s: Mat3,
    pub t_s: [f64; 3],
    /// The model's parameters in COLMAP's order; entries from
    /// `M::NUM_PARAMS` on are unused (0).
    pub params: [f64; MAX_INTRINSICS],
    model: PhantomData<M>,
}

impl<M: Intrinsics> RigCamera<M> {
    /// From the frame's pose (r_f, t_f), the sensor's (r_s, t_s) and the
    /// model's parameters (as [`super::ColmapCamera::new`]).
    pub fn new(frame: (Mat3, [f64; 3]), sensor: (Mat3, [f64; 3]), params: &[f64]) -> Self {
        let mut p = [0.0; MAX_INTRINSICS];
        let n = params.len().min(M::NUM_PARAMS);
        p[..n].copy_from_slice(&params[..n]);
        RigCamera {
            r_f: frame.0,
            t_f: frame.1,
            r_s: sensor.0,
            t_s: sensor.1,
            params: p,
            model: PhantomData,
        }
    }

    /// The model's parameters.
    pub fn intrinsics(&self) -> &[f64] {
        &self.params[..M::NUM_PARAMS]
    }

    /// The image's cam_from_world, sensor_from_rig ∘ rig_from_world:
    /// (R_s R_f, R_s t_f + t_s).
    pub fn cam_from_world(&self) -> (Mat3, [f64; 3]) {
        let t = so3::mul_vec(&self.r_s, &self.t_f);
        (
            so3::mul(&self.r_s, &self.r_f),
            [t[0] + self.t_s[0], t[1] + self.t_s[1], t[2] + self.t_s[2]],
        )
    }

    /// (q_f, q_s, x_cam) of world point `x`.
    #[inline(always)]
    fn chain(&self, x: &[f64; 3]) -> ([f64; 3], [f64; 3], [f64; 3]) {
        let qf = so3::mul_vec(&self.r_f, x);
        let u = [
            qf[0] + self.t_f[0],
            qf[1] + self.t_f[1],
            qf[2] + self.t_f[2],
        ];
        let qs = so3::mul_vec(&self.r_s, &u);
        let p = [
            qs[0] + self.t_s[0],
            qs[1] + self.t_s[1],
            qs[2] + self.t_s[2],
        ];
        (qf, qs, p)
    }
}

impl<M: Intrinsics> CameraModel for RigCamera<M> {
    const DIM: usize = INTRINSICS + M::NUM_PARAMS;
    const PARAM_NAMES: &'static [&'static str] = NAMES.split_at(INTRINSICS + M::NUM_PARAMS).0;

    #[inline(always)]
    fn project(&self, x: &[f64; 3]) -> Option<[f64; 2]> {
        let (_, _, p) = self.chain(x);
        M::project::<false>(&self.params, p, &mut [], &mut [0.0; 6])
    }

    #[inline(always)]
    fn project_with_jacobians(
        &self,
        x: &[f64; 3],
        jc: &mut [f64],
        jp: &mut [f64; 6],
    ) -> Option<[f64; 2]> {
        let (qf, qs, p) = self.chain(x);
        let n = M::NUM_PARAMS;
        let mut d_params = [0.0; 2 * MAX_INTRINSICS];
        let mut d_point = [0.0; 6];
        let pixel = M::project::<true>(&self.params, p, &mut d_params, &mut d_point)?;
        for i in 0..2 {
            let g = [d_point[3 * i], d_point[3 * i + 1], d_point[3 * i + 2]];
            let h = so3::mul_t_vec(&self.r_s, &g);
            let hw = so3::cross(&qf, &h);
            let gw = so3::cross(&qs, &g);
            let hx = so3::mul_t_vec(&self.r_f, &h);
            let o = i * Self::DIM;
            for k in 0..3 {
                jc[o + OMEGA_F + k] = hw[k];
                jc[o + T_F + k] = h[k];
                jc[o + OMEGA_S + k] = gw[k];
                jc[o + T_S + k] = g[k];
                jp[i * 3 + k] = hx[k];
            }
            jc[o + INTRINSICS..o + INTRINSICS + n].copy_from_slice(&d_params[i * n..(i + 1) * n]);
        }
        Some(pixel)
    }

    /// Each group from its own part of δ only, so that copies of one block
    /// that receive the same part stay bit-identical.
    #[inline(always)]
    fn retract(&self, delta: &[f64]) -> Self {
        let wf = [delta[OMEGA_F], delta[OMEGA_F + 1], delta[OMEGA_F + 2]];
        let ws = [delta[OMEGA_S], delta[OMEGA_S + 1], delta[OMEGA_S + 2]];
        let mut params = self.params;
        for k in 0..M::NUM_PARAMS {
            params[k] += delta[INTRINSICS + k];
        }
        let part = |at: usize| [delta[at], delta[at + 1], delta[at + 2]];
        let (r_f, t_f) = so3::retract_pose(&self.r_f, &self.t_f, wf, part(T_F));
        let (r_s, t_s) = so3::retract_pose(&self.r_s, &self.t_s, ws, part(T_S));
        RigCamera {
            r_f,
            t_f,
            r_s,
            t_s,
            params,
            model: PhantomData,
        }
    }

    fn focal_px(&self) -> Option<f64> {
        M::smallest_focal(&self.params)
    }
    /// −(R_s R_f)ᵀ (R_s t_f + t_s).
    fn centre(&self) -> [f64; 3] {
        let (r, t) = self.cam_from_world();
        so3::pose_centre(&r, &t)
    }

    /// (R_s R_f)ᵀ: its columns are the camera axes in the world frame.
    fn rotation(&self) -> Mat3 {
        so3::transpose(&so3::mul(&self.r_s, &self.r_f))
    }

    fn in_frame(&self, r: &Mat3, t: &[f64; 3], s: f64) -> Self {
        let (r_f, t_f) = so3::pose_in_frame(&self.r_f, &self.t_f, r, t, s);
        RigCamera {
            r_f,
            t_f,
            t_s: [self.t_s[0] / s, self.t_s[1] / s, self.t_s[2] / s],
            ..*self
        }
    }

    const WIRE_LEN: usize = 24 + MAX_INTRINSICS;
    fn to_wire(&self, out: &mut Vec<f64>) {
        super::mat3_to_wire(&self.r_f, out);
        out.extend_from_slice(&self.t_f);
        super::mat3_to_wire(&self.r_s, out);
        out.extend_from_slice(&self.t_s);
        out.extend_from_slice(&self.params);
    }
    fn from_wire(v: &[f64]) -> Self {
        let w = super::mat3_from_wire;
        let mut c = RigCamera::new(
            (w(&v[0..9]), [v[9], v[10], v[11]]),
            (w(&v[12..21]), [v[21], v[22], v[23]]),
            &[],
        );
        c.params.copy_from_slice(&v[24..24 + MAX_INTRINSICS]);
        c
    }
    fn wire_model() -> String {
        format!("rig:{}", M::NAME)
    }
}
