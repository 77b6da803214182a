//! Camera models: the projection of a world point and its analytic
//! derivatives with respect to the camera's tangent-space correction and the
//! point.
//!
//! The evaluation is generic over [`CameraModel`] and monomorphised, so a
//! model pays only for its own parameters: `DIM` is a constant and every
//! loop over it unrolls. The block kernels that need only `DIM` are
//! compiled per block size ([`BLOCK_SIZES`]), where it is a constant too,
//! and the LM loop once (docs/development.md, "What is compiled per camera
//! model"). The trait is the projection and its derivatives, and
//! where the camera is; which parameters the gauge holds and what `auto`
//! means for a model is the gauge stage's (`gauge::GaugeParams`).

pub(crate) mod bal;
pub(crate) mod colmap;
pub(crate) mod kanatani;
pub(crate) mod rig;
#[cfg(test)]
mod tests;

pub use bal::BalCamera;
pub use colmap::ColmapCamera;
pub use kanatani::KanataniCamera;
pub use rig::RigCamera;

/// The most parameters a camera model has (a rig's camera of
/// RAD_TAN_THIN_PRISM_FISHEYE: 12 of the rig and sensor poses, 16 of the
/// model): the size of the kernels' local copies of a Jacobian or a W
/// block. `DIM ≤ MAX_DIM` is checked where they are made (at compile time
/// in the evaluation, on entry in the block kernels).
pub(crate) const MAX_DIM: usize = 28;

/// The camera block sizes (`DIM`) of the supported models: 9 for the
/// paper's and BAL's cameras, 6 + the model's parameters for COLMAP's
/// (2, 3, 4, 5, 6, 8, 12 or 16 of them: 8 to 22) and 12 + them for a rig's
/// (14 to 28). The block kernels (elimination, products, back
/// substitution) are compiled once per size here, as Ceres' Schur
/// eliminators are compiled for a short list of block sizes, and once for
/// any other size, which they then read at run time ([`with_block_size`]).
/// The evaluation (projection and Jacobians) stays compiled per camera
/// type.
#[cfg_attr(not(test), allow(dead_code))] // the list with_block_size matches
pub(crate) const BLOCK_SIZES: [usize; 14] = [8, 9, 10, 11, 12, 14, 15, 16, 17, 18, 20, 22, 24, 28];

/// Runs `$body` with `$D` a constant: the camera block size `$dim` when it
/// is one of [`BLOCK_SIZES`], otherwise 0, which tells a kernel to read the
/// size at run time ([`block_size`]).
macro_rules! with_block_size {
    ($dim:expr, $D:ident => $body:expr) => {
        match $dim {
            8 => {
                const $D: usize = 8;
                $body
            }
            9 => {
                const $D: usize = 9;
                $body
            }
            10 => {
                const $D: usize = 10;
                $body
            }
            11 => {
                const $D: usize = 11;
                $body
            }
            12 => {
                const $D: usize = 12;
                $body
            }
            14 => {
                const $D: usize = 14;
                $body
            }
            15 => {
                const $D: usize = 15;
                $body
            }
            16 => {
                const $D: usize = 16;
                $body
            }
            17 => {
                const $D: usize = 17;
                $body
            }
            18 => {
                const $D: usize = 18;
                $body
            }
            20 => {
                const $D: usize = 20;
                $body
            }
            22 => {
                const $D: usize = 22;
                $body
            }
            24 => {
                const $D: usize = 24;
                $body
            }
            28 => {
                const $D: usize = 28;
                $body
            }
            _ => {
                const $D: usize = 0;
                $body
            }
        }
    };
}
pub(crate) use with_block_size;

/// As [`with_block_size`] for the baseline kernels (CPUs without AVX2 and
/// FMA, [`crate::simd`]). On x86-64 those are the rare fallback of the
/// x86-64-v3 twins, so only the most common sizes get their own (9: BAL's
/// and the paper's cameras; 10: SIMPLE_RADIAL, PINHOLE and the other
/// four-parameter models; 14: OPENCV, OPENCV_FISHEYE) and every other
/// size reads its size at run time; elsewhere (aarch64) they are the only
/// kernels and every size of [`BLOCK_SIZES`] has its own.
#[cfg(target_arch = "x86_64")]
macro_rules! with_baseline_block_size {
    ($dim:expr, $D:ident => $body:expr) => {
        match $dim {
            9 => {
                const $D: usize = 9;
                $body
            }
            10 => {
                const $D: usize = 10;
                $body
            }
            14 => {
                const $D: usize = 14;
                $body
            }
            _ => {
                const $D: usize = 0;
                $body
            }
        }
    };
}
#[cfg(not(target_arch = "x86_64"))]
macro_rules! with_baseline_block_size {
    ($dim:expr, $D:ident => $body:expr) => {
        with_block_size!($dim, $D => $body)
    };
}
pub(crate) use with_baseline_block_size;

/// The block size a kernel compiled for `D` ([`with_block_size`]) works
/// with: `D`, a constant the loops unroll over, or `dim` for the fallback.
#[inline(always)]
pub(crate) const fn block_size<const D: usize>(dim: usize) -> usize {
    if D == 0 {
        dim
    } else {
        D
    }
}

/// A camera model with analytic derivatives.
///
/// A camera's state lives on a manifold (its rotation is a matrix); its
/// correction is a vector δ of `DIM` numbers in the tangent space, applied
/// by [`CameraModel::retract`]. The Jacobians are those of the predicted
/// pixel (x, y) with respect to δ at δ = 0 and to the world point.
pub trait CameraModel: Copy + Send + Sync + std::fmt::Debug + 'static {
    /// Number of tangent-space parameters.
    const DIM: usize;
    /// Their names, in order, as used by `--fix` and in summaries.
    const PARAM_NAMES: &'static [&'static str];

    /// Predicted pixel of world point `x`, or `None` when the point is not in
    /// front of the camera (depth not positive), where the model is undefined.
    fn project(&self, x: &[f64; 3]) -> Option<[f64; 2]>;

    /// Predicted pixel and its Jacobians: `jc` is 2×DIM row-major
    /// (∂(x, y)/∂δ), `jp` is 2×3 row-major (∂(x, y)/∂X). `None` as for
    /// [`CameraModel::project`].
    fn project_with_jacobians(
        &self,
        x: &[f64; 3],
        jc: &mut [f64],
        jp: &mut [f64; 6],
    ) -> Option<[f64; 2]>;

    /// Adds ρx·∇²x + ρy·∇²y to `h`, the (DIM+3)×(DIM+3) row-major Hessian
    /// over (δ, X) at δ = 0, where ρ = (ρx, ρy) is the residual. These are
    /// the second-order terms that Gauss–Newton drops. Returns `false` when
    /// the model does not provide them (the solver then stays Gauss–Newton).
    fn add_residual_hessian(&self, _x: &[f64; 3], _rho: [f64; 2], _h: &mut [f64]) -> bool {
        false
    }

    /// The camera moved by the tangent-space correction `delta` (len DIM).
    fn retract(&self, delta: &[f64]) -> Self;

    /// Optical centre in the world frame.
    fn centre(&self) -> [f64; 3];
    /// The smallest of the camera's focal lengths in pixels, `None` for a
    /// model without one: what a finished solve checks for a collapse
    /// (`verdict`).
    fn focal_px(&self) -> Option<f64> {
        None
    }
    /// Orientation: columns are the camera axes in the world frame.
    fn rotation(&self) -> crate::so3::Mat3;
    /// The same camera in the world frame X′ = Rᵀ(X − t)/s (Eq. 27).
    fn in_frame(&self, r: &crate::so3::Mat3, t: &[f64; 3], s: f64) -> Self;

    /// How many numbers hold the camera exactly (every field an f64): what
    /// a distributed solve sends of it ([`CameraModel::to_wire`]).
    const WIRE_LEN: usize;
    /// Appends the camera's `WIRE_LEN` numbers.
    fn to_wire(&self, out: &mut Vec<f64>);
    /// The camera from its `WIRE_LEN` numbers.
    fn from_wire(v: &[f64]) -> Self;
    /// The name a distributed solve's shards rebuild the type from
    /// (`kanatani`, `bal`, `colmap:OPENCV`, `rig:OPENCV`, …).
    fn wire_model() -> String;
}

/// Appends a rotation matrix, row by row.
pub(crate) fn mat3_to_wire(m: &crate::so3::Mat3, out: &mut Vec<f64>) {
    m.iter().for_each(|row| out.extend_from_slice(row));
}

/// A rotation matrix from 9 numbers, row by row.
pub(crate) fn mat3_from_wire(v: &[f64]) -> crate::so3::Mat3 {
    [[v[0], v[1], v[2]], [v[3], v[4], v[5]], [v[6], v[7], v[8]]]
}
