//! COLMAP's camera models as intrinsics with analytic Jacobians: every model
//! of pycolmap 4.2's `CameraModelId`, with COLMAP's names, ids, parameter
//! order and parameter groups, and COLMAP's `ImgFromCam` reproduced formula
//! for formula (colmap/src/colmap/sensor/models.h), so that a pixel computed
//! here equals pycolmap's `Camera.img_from_cam` to rounding
//! (crates/lieba-py/tests/test_camera_models.py checks all of them).
//!
//! A model is a unit type implementing [`Intrinsics`]; the solver will be
//! generic over it and monomorphised, as it is over
//! [`crate::camera::CameraModel`]. Readers get an [`AnyModel`] from a COLMAP
//! name or id and hand it a [`ModelVisitor`] to reach the static type.
//!
//! | id | name | parameters | file |
//! |---|---|---|---|
//! | 0 | SIMPLE_PINHOLE | f, cx, cy | pinhole.rs |
//! | 1 | PINHOLE | fx, fy, cx, cy | pinhole.rs |
//! | 2 | SIMPLE_RADIAL | f, cx, cy, k | pinhole.rs |
//! | 3 | RADIAL | f, cx, cy, k1, k2 | pinhole.rs |
//! | 4 | OPENCV | fx, fy, cx, cy, k1, k2, p1, p2 | opencv.rs |
//! | 5 | OPENCV_FISHEYE | fx, fy, cx, cy, k1, k2, k3, k4 | fisheye.rs |
//! | 6 | FULL_OPENCV | fx, fy, cx, cy, k1, k2, p1, p2, k3, k4, k5, k6 | opencv.rs |
//! | 7 | FOV | fx, fy, cx, cy, omega | fov.rs |
//! | 8 | SIMPLE_RADIAL_FISHEYE | f, cx, cy, k | fisheye.rs |
//! | 9 | RADIAL_FISHEYE | f, cx, cy, k1, k2 | fisheye.rs |
//! | 10 | THIN_PRISM_FISHEYE | fx, fy, cx, cy, k1, k2, p1, p2, k3, k4, sx1, sy1 | fisheye.rs |
//! | 11 | RAD_TAN_THIN_PRISM_FISHEYE | fx, fy, cx, cy, k0…k5, p0, p1, s0…s3 | fisheye.rs |
//! | 12 | SIMPLE_DIVISION | f, cx, cy, k | division.rs |
//! | 13 | DIVISION | fx, fy, cx, cy, k | division.rs |
//! | 14 | SIMPLE_FISHEYE | f, cx, cy | fisheye.rs |
//! | 15 | FISHEYE | fx, fy, cx, cy | fisheye.rs |
//! | 16 | EUCM | fx, fy, cx, cy, alpha, beta | eucm.rs |
//! | 17 | EQUIRECTANGULAR | w, h | equirectangular.rs |
//!
//! No model is refused. EQUIRECTANGULAR has no focal length, principal point
//! or distortion: its two parameters are the image size, which COLMAP's
//! bundle adjuster always holds constant while it refines the poses and
//! points seen by such a camera (`ParameterizeCameras`: a camera without
//! focal-length parameters is a constant block). It is supported the same
//! way: its parameters are [`Intrinsics::METADATA_PARAMS_IDXS`], which a
//! solver must never refine, and its pixel Jacobian with respect to the point
//! is what the poses and points need. Its azimuth wraps at the image's left
//! and right edges (a point straight behind the camera), where the projection
//! jumps by the image width, in COLMAP as here.
//!
//! Where the result differs from COLMAP's (all outside any image a real
//! camera takes):
//! * a pixel that would not be finite is `None` (COLMAP returns it, e.g.
//!   FULL_OPENCV where its rational distortion's denominator vanishes);
//! * the division models return `None` when the point is on the ray opposite
//!   to the one the model images (COLMAP's `2 / (w + disc)` is then
//!   negative or infinite, and it returns the antipode's pixel or ±∞), and
//!   where the discriminant is exactly zero (the rim of the image, where the
//!   Jacobian does not exist);
//! * [`Intrinsics::img_from_cam_with_jacobians`] of EQUIRECTANGULAR is `None`
//!   exactly at the poles (a point on the camera's y axis), where the
//!   azimuth and so the Jacobian are undefined; `img_from_cam` returns
//!   COLMAP's pixel there.

mod division;
mod equirectangular;
mod eucm;
mod fisheye;
mod fov;
mod opencv;
mod pinhole;

use crate::error::Error;

pub use division::{Division, SimpleDivision};
pub use equirectangular::Equirectangular;
pub use eucm::Eucm;
pub use fisheye::{
    Fisheye, OpenCvFisheye, RadTanThinPrismFisheye, RadialFisheye, SimpleFisheye,
    SimpleRadialFisheye, ThinPrismFisheye,
};
pub use fov::Fov;
pub use opencv::{FullOpenCv, OpenCv};
pub use pinhole::{Pinhole, Radial, SimplePinhole, SimpleRadial};

/// COLMAP's `std::numeric_limits<double>::epsilon()`, the depth below which
/// its perspective models refuse a point.
pub(crate) const EPS: f64 = f64::EPSILON;

/// A COLMAP camera model: the pixel of a point in the camera frame and its
/// analytic derivatives.
///
/// `params` holds the model's parameters in COLMAP's order
/// ([`Intrinsics::PARAM_NAMES`]); it must have at least `NUM_PARAMS`
/// elements (the methods index it and panic on a shorter slice). `p_cam` is
/// (u, v, w) in COLMAP's camera frame: x right, y down, z forward.
pub trait Intrinsics: Copy + Send + Sync + std::fmt::Debug + 'static {
    /// COLMAP's model name, e.g. "SIMPLE_RADIAL".
    const NAME: &'static str;
    /// COLMAP's model id (`CameraModelId`, as stored in cameras.bin).
    const MODEL_ID: i32;
    /// Number of parameters.
    const NUM_PARAMS: usize;
    /// The parameters' names in order, as in pycolmap's `params_info`.
    const PARAM_NAMES: &'static [&'static str];
    /// COLMAP's `focal_length_idxs`.
    const FOCAL_LENGTH_IDXS: &'static [usize];

    /// The smallest focal length among `params` (COLMAP's order), NaN if
    /// any is (`f64::min` would drop a NaN); `None` for a model without.
    fn smallest_focal(params: &[f64]) -> Option<f64> {
        Self::FOCAL_LENGTH_IDXS
            .iter()
            .map(|&i| params[i])
            .reduce(|a, b| {
                if a.is_nan() || b.is_nan() {
                    f64::NAN
                } else {
                    a.min(b)
                }
            })
    }
    /// COLMAP's `principal_point_idxs`.
    const PRINCIPAL_POINT_IDXS: &'static [usize];
    /// COLMAP's `extra_params_idxs` (the distortion).
    const EXTRA_PARAMS_IDXS: &'static [usize];
    /// COLMAP's `metadata_params_idxs`: parameters that describe the image,
    /// not the lens (EQUIRECTANGULAR's w, h). Never refined, as in COLMAP.
    const METADATA_PARAMS_IDXS: &'static [usize] = &[];

    /// The pixel of `p_cam`, or `None` where COLMAP's `ImgFromCam` is
    /// undefined (behind the camera for the perspective and fisheye models,
    /// the zero vector for EQUIRECTANGULAR; see the module doc for the few
    /// other cases).
    fn img_from_cam(params: &[f64], p_cam: [f64; 3]) -> Option<[f64; 2]> {
        Self::project::<false>(params, p_cam, &mut [], &mut [0.0; 6])
    }

    /// The same pixel (to the last bit) and its Jacobians: `d_params` is
    /// 2×NUM_PARAMS row-major (∂(x, y)/∂params; it must have at least
    /// 2·NUM_PARAMS elements), `d_point` is 2×3 row-major (∂(x, y)/∂p_cam).
    /// Both are written in full when the result is `Some`; on `None` their
    /// contents are unspecified.
    fn img_from_cam_with_jacobians(
        params: &[f64],
        p_cam: [f64; 3],
        d_params: &mut [f64],
        d_point: &mut [f64; 6],
    ) -> Option<[f64; 2]> {
        Self::project::<true>(params, p_cam, d_params, d_point)
    }

    /// The one projection each model writes: with `J`, also the Jacobians
    /// as [`Intrinsics::img_from_cam_with_jacobians`]; without, `d_params`
    /// and `d_point` are not touched.
    fn project<const J: bool>(
        params: &[f64],
        p_cam: [f64; 3],
        d_params: &mut [f64],
        d_point: &mut [f64; 6],
    ) -> Option<[f64; 2]>;
}

/// Something to do with a model's static type, for [`AnyModel::visit`]: the
/// readers know the model at run time, the solver wants it at compile time.
pub trait ModelVisitor {
    type Output;
    fn visit<M: Intrinsics>(self) -> Self::Output;
}

/// A COLMAP camera model known at run time (from a cameras.txt name or a
/// cameras.bin id). Variants are in COLMAP's id order.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum AnyModel {
    SimplePinhole,
    Pinhole,
    SimpleRadial,
    Radial,
    OpenCv,
    OpenCvFisheye,
    FullOpenCv,
    Fov,
    SimpleRadialFisheye,
    RadialFisheye,
    ThinPrismFisheye,
    RadTanThinPrismFisheye,
    SimpleDivision,
    Division,
    SimpleFisheye,
    Fisheye,
    Eucm,
    Equirectangular,
}

/// A camera model name that is not one of COLMAP's.

/// Runs `$body` with `$M` the static type of the model `$m`.
macro_rules! with_model {
    ($m:expr, $M:ident => $body:expr) => {
        match $m {
            AnyModel::SimplePinhole => {
                type $M = SimplePinhole;
                $body
            }
            AnyModel::Pinhole => {
                type $M = Pinhole;
                $body
            }
            AnyModel::SimpleRadial => {
                type $M = SimpleRadial;
                $body
            }
            AnyModel::Radial => {
                type $M = Radial;
                $body
            }
            AnyModel::OpenCv => {
                type $M = OpenCv;
                $body
            }
            AnyModel::OpenCvFisheye => {
                type $M = OpenCvFisheye;
                $body
            }
            AnyModel::FullOpenCv => {
                type $M = FullOpenCv;
                $body
            }
            AnyModel::Fov => {
                type $M = Fov;
                $body
            }
            AnyModel::SimpleRadialFisheye => {
                type $M = SimpleRadialFisheye;
                $body
            }
            AnyModel::RadialFisheye => {
                type $M = RadialFisheye;
                $body
            }
            AnyModel::ThinPrismFisheye => {
                type $M = ThinPrismFisheye;
                $body
            }
            AnyModel::RadTanThinPrismFisheye => {
                type $M = RadTanThinPrismFisheye;
                $body
            }
            AnyModel::SimpleDivision => {
                type $M = SimpleDivision;
                $body
            }
            AnyModel::Division => {
                type $M = Division;
                $body
            }
            AnyModel::SimpleFisheye => {
                type $M = SimpleFisheye;
                $body
            }
            AnyModel::Fisheye => {
                type $M = Fisheye;
                $body
            }
            AnyModel::Eucm => {
                type $M = Eucm;
                $body
            }
            AnyModel::Equirectangular => {
                type $M = Equirectangular;
                $body
            }
        }
    };
}

impl AnyModel {
    /// Every model, in COLMAP's id order (`ALL[id]` has that id).
    pub const ALL: [AnyModel; 18] = [
        AnyModel::SimplePinhole,
        AnyModel::Pinhole,
        AnyModel::SimpleRadial,
        AnyModel::Radial,
        AnyModel::OpenCv,
        AnyModel::OpenCvFisheye,
        AnyModel::FullOpenCv,
        AnyModel::Fov,
        AnyModel::SimpleRadialFisheye,
        AnyModel::RadialFisheye,
        AnyModel::ThinPrismFisheye,
        AnyModel::RadTanThinPrismFisheye,
        AnyModel::SimpleDivision,
        AnyModel::Division,
        AnyModel::SimpleFisheye,
        AnyModel::Fisheye,
        AnyModel::Eucm,
        AnyModel::Equirectangular,
    ];

    /// The model with COLMAP name `name` (exact, upper case, as COLMAP
    /// writes it in cameras.txt).
    pub fn from_name(name: &str) -> Result<AnyModel, Error> {
        AnyModel::ALL
            .into_iter()
            .find(|m| m.name() == name)
            .ok_or_else(|| Error::UnknownCameraModel {
                name: name.to_string(),
                known: AnyModel::names().join(", "),
            })
    }

    /// The model with COLMAP id `id`, or `None` (COLMAP's kInvalid is -1).
    pub fn from_id(id: i32) -> Option<AnyModel> {
        AnyModel::ALL.into_iter().find(|m| m.id() == id)
    }

    /// All COLMAP names, in id order.
    pub fn names() -> Vec<&'static str> {
        AnyModel::ALL.iter().map(|m| m.name()).collect()
    }

    /// Calls `v.visit::<M>()` with `M` this model's type.
    pub fn visit<V: ModelVisitor>(self, v: V) -> V::Output {
        with_model!(self, M => v.visit::<M>())
    }

    pub fn name(self) -> &'static str {
        with_model!(self, M => M::NAME)
    }
    pub fn id(self) -> i32 {
        with_model!(self, M => M::MODEL_ID)
    }
    pub fn num_params(self) -> usize {
        with_model!(self, M => M::NUM_PARAMS)
    }
    pub fn param_names(self) -> &'static [&'static str] {
        with_model!(self, M => M::PARAM_NAMES)
    }
    pub fn focal_length_idxs(self) -> &'static [usize] {
        with_model!(self, M => M::FOCAL_LENGTH_IDXS)
    }
    pub fn principal_point_idxs(self) -> &'static [usize] {
        with_model!(self, M => M::PRINCIPAL_POINT_IDXS)
    }
    pub fn extra_params_idxs(self) -> &'static [usize] {
        with_model!(self, M => M::EXTRA_PARAMS_IDXS)
    }
    pub fn metadata_params_idxs(self) -> &'static [usize] {
        with_model!(self, M => M::METADATA_PARAMS_IDXS)
    }

    /// [`Intrinsics::img_from_cam`] of this model.
    pub fn img_from_cam(self, params: &[f64], p_cam: [f64; 3]) -> Option<[f64; 2]> {
        with_model!(self, M => M::img_from_cam(params, p_cam))
    }

    /// [`Intrinsics::img_from_cam_with_jacobians`] of this model.
    pub fn img_from_cam_with_jacobians(
        self,
        params: &[f64],
        p_cam: [f64; 3],
        d_params: &mut [f64],
        d_point: &mut [f64; 6],
    ) -> Option<[f64; 2]> {
        with_model!(self, M => M::img_from_cam_with_jacobians(params, p_cam, d_params, d_point))
    }
}

impl std::fmt::Display for AnyModel {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

impl std::str::FromStr for AnyModel {
    type Err = Error;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        AnyModel::from_name(s)
    }
}

// ---------------------------------------------------------------------------
// The shared chain of most models: perspective division, optionally the
// equidistant fisheye mapping, a distortion, then focal length and principal
// point. Each step returns its value and, when `J`, its 2×2 Jacobian.

/// A 2×2 matrix, row-major.
pub(crate) type M2 = [f64; 4];

pub(crate) const I2: M2 = [1.0, 0.0, 0.0, 1.0];

pub(crate) fn mul2(a: &M2, b: &M2) -> M2 {
    [
        a[0] * b[0] + a[1] * b[2],
        a[0] * b[1] + a[1] * b[3],
        a[2] * b[0] + a[3] * b[2],
        a[2] * b[1] + a[3] * b[3],
    ]
}

/// The distortion of a model built on the shared chain, in COLMAP's
/// `Distortion` coordinates: normalised image coordinates (u/w, v/w), or for
/// the fisheye models the equidistant coordinates of
/// [`fisheye_from_normal`].
pub(crate) trait Lens {
    /// Whether the distortion applies to the equidistant fisheye
    /// coordinates (COLMAP's `BasePerspectiveFisheyeCameraModel`).
    const FISHEYE: bool;
    /// The distorted coordinates of `ab` (COLMAP's `ab + Distortion(ab)`, or
    /// for FOV its distortion factor applied). When `J`, also writes
    /// ∂/∂ab into `d_ab` and ∂/∂extra (2×extra.len(), row-major) into
    /// `d_extra`, which has at least 2·extra.len() elements.
    fn distort<const J: bool>(
        extra: &[f64],
        ab: [f64; 2],
        d_ab: &mut M2,
        d_extra: &mut [f64],
    ) -> [f64; 2];
}

/// COLMAP's `FisheyeFromNormal`: (a, b)·atan(r)/r with r = |(a, b)|, the
/// identity when r ≤ ε. When `J`, `d` gets its Jacobian.
pub(crate) fn fisheye_from_normal<const J: bool>(a: f64, b: f64, d: &mut M2) -> [f64; 2] {
    let r = (a * a + b * b).sqrt();
    if r > EPS {
        let theta = r.atan();
        let s = theta / r;
        if J {
            let g = atan_ratio_slope(r * r, s);
            *d = [s + a * a * g, a * b * g, a * b * g, s + b * b * g];
        }
        [a * s, b * s]
    } else {
        if J {
            *d = I2;
        }
        [a, b]
    }
}

/// g(r) = s′(r)/r for s(r) = atan(r)/r, i.e. (1/(1 + r²) − s)/r², given
/// r² and s; by its Taylor series −2/3 + 4r²/5 − 6r⁴/7 + 8r⁶/9 − 10r⁸/11
/// (truncation below 10⁻¹⁹) where r² < 10⁻⁴ and the difference would
/// cancel.
pub(crate) fn atan_ratio_slope(r2: f64, s: f64) -> f64 {
    if r2 < 1e-4 {
        -2.0 / 3.0 + r2 * (4.0 / 5.0 + r2 * (-6.0 / 7.0 + r2 * (8.0 / 9.0 - r2 * 10.0 / 11.0)))
    } else {
        (1.0 / (1.0 + r2) - s) / r2
    }
}

/// A radial factor 1 + R(r²) applied to (a, b) with R' = dR/d(r²): the
/// Jacobian of (a, b)·(1 + R).
pub(crate) fn radial_jacobian(a: f64, b: f64, radial: f64, d_radial: f64) -> M2 {
    let c = 2.0 * a * b * d_radial;
    [
        1.0 + radial + 2.0 * a * a * d_radial,
        c,
        c,
        1.0 + radial + 2.0 * b * b * d_radial,
    ]
}

/// The most distortion parameters of a [`Lens`] model (RAD_TAN_THIN_PRISM's 12).
const MAX_EXTRA: usize = 12;

/// The shared chain for model `M` with distortion `M as Lens`: COLMAP's
/// `ImgFromCam` of the perspective and fisheye models.
pub(crate) fn lens_img_from_cam<M: Intrinsics + Lens, const J: bool>(
    params: &[f64],
    p: [f64; 3],
    d_params: &mut [f64],
    d_point: &mut [f64; 6],
) -> Option<[f64; 2]> {
    let [u, v, w] = p;
    // COLMAP: `if (w < eps) return false` (and a NaN depth is no depth).
    if !(w >= EPS) {
        return None;
    }
    let nf = M::FOCAL_LENGTH_IDXS.len();
    let (fx, fy) = if nf == 1 {
        (params[0], params[0])
    } else {
        (params[0], params[1])
    };
    let (cx, cy) = (params[nf], params[nf + 1]);
    let extra = &params[nf + 2..M::NUM_PARAMS];
    let ne = extra.len();

    let inv_w = 1.0 / w;
    let (a, b) = (u * inv_w, v * inv_w);
    let mut d_fish = I2;
    let ab = if M::FISHEYE {
        fisheye_from_normal::<J>(a, b, &mut d_fish)
    } else {
        [a, b]
    };
    let mut d_ab = I2;
    let mut d_extra = [0.0; 2 * MAX_EXTRA];
    let [xd, yd] = M::distort::<J>(extra, ab, &mut d_ab, &mut d_extra);
    let x = fx * xd + cx;
    let y = fy * yd + cy;
    if !(x.is_finite() && y.is_finite()) {
        return None;
    }
    if J {
        let n = M::NUM_PARAMS;
        let d_params = &mut d_params[..2 * n];
        d_params.fill(0.0);
        if nf == 1 {
            d_params[0] = xd;
            d_params[n] = yd;
        } else {
            d_params[0] = xd;
            d_params[n + 1] = yd;
        }
        d_params[nf] = 1.0;
        d_params[n + nf + 1] = 1.0;
        for k in 0..ne {
            d_params[nf + 2 + k] = fx * d_extra[k];
            d_params[n + nf + 2 + k] = fy * d_extra[ne + k];
        }
        // ∂(xd, yd)/∂(a, b), then ∂(a, b)/∂(u, v, w) = [1/w 0 −a/w; 0 1/w −b/w].
        let m = if M::FISHEYE {
            mul2(&d_ab, &d_fish)
        } else {
            d_ab
        };
        let row = |m0: f64, m1: f64, f: f64| {
            [
                f * m0 * inv_w,
                f * m1 * inv_w,
                -f * (m0 * a + m1 * b) * inv_w,
            ]
        };
        let rx = row(m[0], m[1], fx);
        let ry = row(m[2], m[3], fy);
        d_point[..3].copy_from_slice(&rx);
        d_point[3..].copy_from_slice(&ry);
    }
    Some([x, y])
}

/// Implements [`Intrinsics`] for a [`Lens`] model through
/// [`lens_img_from_cam`].
macro_rules! lens_intrinsics {
    ($ty:ident, $name:literal, $id:literal, [$($p:literal),* $(,)?],
     focal: [$($f:literal),*], pp: [$($c:literal),*], extra: [$($e:literal),*]) => {
        impl $crate::intrinsics::Intrinsics for $ty {
            const NAME: &'static str = $name;
            const MODEL_ID: i32 = $id;
            const NUM_PARAMS: usize = Self::PARAM_NAMES.len();
            const PARAM_NAMES: &'static [&'static str] = &[$($p),*];
            const FOCAL_LENGTH_IDXS: &'static [usize] = &[$($f),*];
            const PRINCIPAL_POINT_IDXS: &'static [usize] = &[$($c),*];
            const EXTRA_PARAMS_IDXS: &'static [usize] = &[$($e),*];

            fn project<const J: bool>(
                params: &[f64],
                p_cam: [f64; 3],
                d_params: &mut [f64],
                d_point: &mut [f64; 6],
            ) -> Option<[f64; 2]> {
                $crate::intrinsics::lens_img_from_cam::<Self, J>(params, p_cam, d_params, d_point)
            }
        }
    };
}
pub(crate) use lens_intrinsics;

#[cfg(test)]
mod tests;
