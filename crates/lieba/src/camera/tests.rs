//! One test suite for every camera model, in the way Sophus tests every Lie
//! group with one suite: each check below is generic over [`CameraModel`]
//! and [`camera_suite!`] runs all of them for a model over several seeds.
//!
//! What the suite needs beyond the trait is in [`TestCamera`]: how to draw
//! a random but valid camera, and the pinhole part of the model (which way
//! it looks, its focal length and principal point), against which
//! `centre()` and `rotation()` are checked.
//!
//! Finite differences are central, x ↦ (f(x + h) − f(x − h)) / 2h with
//! h = [`STEP`], and are compared entry by entry with relative tolerance
//! [`RTOL`]: |analytic − fd| ≤ RTOL · (|fd| + 1). The "+ 1" (pixels per unit
//! of the parameter) covers the rounding of pixel values of ~10³ over 2h.
//! On the seeds below the largest difference is under a tenth of that
//! tolerance, and a 10⁻⁵ relative error in one Jacobian entry fails it.
//!
//! A new model joins the suite by implementing [`TestCamera`] and adding a
//! `camera_suite!` line at the end of this file. (COLMAP's division models
//! also image points behind the camera, so the behind-the-camera check does
//! not apply to them; their Jacobians are checked in intrinsics/tests.rs.)

use super::{BalCamera, CameraModel, ColmapCamera, KanataniCamera, RigCamera};
use crate::gauge::GaugeParams;
use crate::intrinsics::{self, Intrinsics};
use crate::rng::Rng;
use crate::so3::{self, Mat3};

/// Step of the first-order central differences.
pub(super) const STEP: f64 = 1e-6;
/// Relative tolerance of analytic against finite-difference derivatives.
pub(super) const RTOL: f64 = 1e-6;

/// A camera model the suite can exercise.
pub(super) trait TestCamera: GaugeParams {
    /// A random camera with plausible intrinsics and any orientation.
    fn random(rng: &mut Rng) -> Self;
    /// +1 when the camera looks along the third column of `rotation()`
    /// (the paper's camera), −1 when along its negative (BAL's).
    const AXIS: f64;
    /// Focal length, pixels.
    fn focal(&self) -> f64;
    /// The pixel of the optical axis.
    fn principal_point(&self) -> [f64; 2];
}

impl TestCamera for KanataniCamera {
    fn random(rng: &mut Rng) -> Self {
        KanataniCamera {
            f: 300.0 + 1200.0 * rng.uniform(),
            u0: 200.0 + 400.0 * rng.uniform(),
            v0: 200.0 + 400.0 * rng.uniform(),
            t: random_vec(rng, 3.0),
            r: random_rotation(rng),
        }
    }
    const AXIS: f64 = 1.0;
    fn focal(&self) -> f64 {
        self.f
    }
    fn principal_point(&self) -> [f64; 2] {
        [self.u0, self.v0]
    }
}

impl TestCamera for BalCamera {
    fn random(rng: &mut Rng) -> Self {
        BalCamera {
            r: random_rotation(rng),
            t: random_vec(rng, 3.0),
            f: 300.0 + 1200.0 * rng.uniform(),
            // Strong enough that the distortion terms of ∂x/∂p matter at
            // |p| ≈ 0.5, weak enough that x stays monotonic in |p|.
            k1: 0.6 * (rng.uniform() - 0.5),
            k2: 0.2 * (rng.uniform() - 0.5),
        }
    }
    const AXIS: f64 = -1.0;
    fn focal(&self) -> f64 {
        self.f
    }
    fn principal_point(&self) -> [f64; 2] {
        [0.0, 0.0]
    }
}

/// A COLMAP image: any pose, focal lengths 300–1500 px (fx = fy, so that
/// the axis check below has one focal length), principal point 200–600 px,
/// distortion parameters of ±0.05 (each model's Jacobians with fx ≠ fy are
/// checked in intrinsics/tests.rs).
impl<M: Intrinsics> TestCamera for ColmapCamera<M> {
    fn random(rng: &mut Rng) -> Self {
        let mut params = vec![0.0; M::NUM_PARAMS];
        let f = 300.0 + 1200.0 * rng.uniform();
        for &i in M::FOCAL_LENGTH_IDXS {
            params[i] = f;
        }
        for &i in M::PRINCIPAL_POINT_IDXS {
            params[i] = 200.0 + 400.0 * rng.uniform();
        }
        for &i in M::EXTRA_PARAMS_IDXS {
            params[i] = 0.1 * (rng.uniform() - 0.5);
        }
        ColmapCamera::new(random_rotation(rng), random_vec(rng, 3.0), &params)
    }
    const AXIS: f64 = 1.0;
    fn focal(&self) -> f64 {
        self.params[M::FOCAL_LENGTH_IDXS[0]]
    }
    fn principal_point(&self) -> [f64; 2] {
        let c = M::PRINCIPAL_POINT_IDXS;
        [self.params[c[0]], self.params[c[1]]]
    }
}

/// An image of a rig's sensor: any frame pose, a sensor up to 1 away in
/// any orientation, the intrinsics as for [`ColmapCamera`] (fx = fy).
impl<M: Intrinsics> TestCamera for RigCamera<M> {
    fn random(rng: &mut Rng) -> Self {
        let c = ColmapCamera::<M>::random(rng);
        let frame = (random_rotation(rng), random_vec(rng, 3.0));
        let sensor = (random_rotation(rng), random_vec(rng, 0.5));
        RigCamera::new(frame, sensor, c.intrinsics())
    }
    const AXIS: f64 = 1.0;
    fn focal(&self) -> f64 {
        self.params[M::FOCAL_LENGTH_IDXS[0]]
    }
    fn principal_point(&self) -> [f64; 2] {
        let c = M::PRINCIPAL_POINT_IDXS;
        [self.params[c[0]], self.params[c[1]]]
    }
}

fn random_vec(rng: &mut Rng, scale: f64) -> [f64; 3] {
    [
        scale * rng.normal(),
        scale * rng.normal(),
        scale * rng.normal(),
    ]
}

/// A rotation by an angle up to π about a random axis.
fn random_rotation(rng: &mut Rng) -> Mat3 {
    let w = random_vec(rng, 1.0);
    let n = so3::dot(&w, &w).sqrt();
    let angle = std::f64::consts::PI * rng.uniform();
    so3::exp(&[w[0] * angle / n, w[1] * angle / n, w[2] * angle / n])
}

fn add(a: &[f64; 3], b: &[f64; 3], s: f64) -> [f64; 3] {
    [a[0] + s * b[0], a[1] + s * b[1], a[2] + s * b[2]]
}

fn column(m: &Mat3, j: usize) -> [f64; 3] {
    [m[0][j], m[1][j], m[2][j]]
}

/// The world point at normalised image coordinates (u, v) and depth z:
/// centre + rotation · (u z, v z, ±z), the sign that of the optical axis.
fn at_depth<C: TestCamera>(cam: &C, u: f64, v: f64, z: f64) -> [f64; 3] {
    let w = [u * z, v * z, C::AXIS * z];
    add(&cam.centre(), &so3::mul_vec(&cam.rotation(), &w), 1.0)
}

/// Points in front of `cam`, at depths 2 to 20 and up to 0.6 off the axis
/// in normalised coordinates.
pub(super) fn points_in_front<C: TestCamera>(cam: &C, rng: &mut Rng, n: usize) -> Vec<[f64; 3]> {
    (0..n)
        .map(|_| {
            let u = 1.2 * (rng.uniform() - 0.5);
            let v = 1.2 * (rng.uniform() - 0.5);
            at_depth(cam, u, v, 2.0 + 18.0 * rng.uniform())
        })
        .collect()
}

/// The unit tangent vector along parameter k, times h.
fn tangent<C: CameraModel>(k: usize, h: f64) -> Vec<f64> {
    let mut d = vec![0.0; C::DIM];
    d[k] = h;
    d
}

/// Pixel, ∂(x, y)/∂δ (2×DIM) and ∂(x, y)/∂X (2×3), all row-major.
fn jacobians<C: CameraModel>(cam: &C, x: &[f64; 3]) -> ([f64; 2], Vec<f64>, [f64; 6]) {
    let mut jc = vec![f64::NAN; 2 * C::DIM];
    let mut jp = [f64::NAN; 6];
    let pixel = cam
        .project_with_jacobians(x, &mut jc, &mut jp)
        .expect("the point is in front of the camera");
    (pixel, jc, jp)
}

/// Pixel of `x + dx` seen by the camera moved by `delta`.
fn predict<C: CameraModel>(cam: &C, delta: &[f64], x: &[f64; 3], dx: &[f64; 3]) -> [f64; 2] {
    cam.retract(delta)
        .project(&add(x, dx, 1.0))
        .expect("the point stays in front of the camera")
}

fn name<C: CameraModel>(k: usize) -> &'static str {
    if k < C::DIM {
        C::PARAM_NAMES[k]
    } else {
        ["X", "Y", "Z"][k - C::DIM]
    }
}

fn assert_close(an: f64, fd: f64, rtol: f64, what: &dyn Fn() -> String) {
    assert!(
        (an - fd).abs() <= rtol * (fd.abs() + 1.0),
        "{}: analytic {an}, finite difference {fd} (difference {:e})",
        what(),
        an - fd
    );
}

fn assert_pixels_close(a: [f64; 2], b: [f64; 2], rtol: f64, what: &dyn Fn() -> String) {
    for i in 0..2 {
        assert!(
            (a[i] - b[i]).abs() <= rtol * (a[i].abs() + 1.0),
            "{}: {a:?} vs {b:?}",
            what()
        );
    }
}

fn assert_vec_close(a: &[f64; 3], b: &[f64; 3], tol: f64, what: &dyn Fn() -> String) {
    for i in 0..3 {
        assert!((a[i] - b[i]).abs() <= tol, "{}: {a:?} vs {b:?}", what());
    }
}

fn assert_mat_close(a: &Mat3, b: &Mat3, tol: f64, what: &dyn Fn() -> String) {
    for i in 0..3 {
        assert_vec_close(&a[i], &b[i], tol, what);
    }
}

// ---------------------------------------------------------------- checks

/// The constants describe a tangent space of DIM parameters with disjoint
/// centre and rotation triples.
pub(super) fn check_layout<C: GaugeParams>() {
    assert_eq!(C::PARAM_NAMES.len(), C::DIM);
    assert!(C::CENTRE + 3 <= C::DIM && C::ROTATION + 3 <= C::DIM);
    assert!(C::CENTRE + 3 <= C::ROTATION || C::ROTATION + 3 <= C::CENTRE);
}

/// `project_with_jacobians` returns the pixel of `project` (to rounding:
/// the two may order the same operations differently).
pub(super) fn check_same_pixel<C: CameraModel>(cam: &C, x: &[f64; 3]) {
    let (pixel, _, _) = jacobians(cam, x);
    let want = cam.project(x).unwrap();
    assert_pixels_close(pixel, want, 1e-12, &|| format!("{cam:?} at {x:?}"));
}

/// ∂(x, y)/∂δ against central differences of `project(retract(δ))` over
/// every tangent parameter, ∂(x, y)/∂X against central differences in X.
/// Returns the 2×(DIM+3) Jacobian, row-major.
pub(super) fn check_jacobians<C: CameraModel>(cam: &C, x: &[f64; 3]) -> Vec<f64> {
    let (_, jc, jp) = jacobians(cam, x);
    let n = C::DIM + 3;
    let mut j = vec![0.0; 2 * n];
    for k in 0..n {
        let (p, m) = if k < C::DIM {
            (
                predict(cam, &tangent::<C>(k, STEP), x, &[0.0; 3]),
                predict(cam, &tangent::<C>(k, -STEP), x, &[0.0; 3]),
            )
        } else {
            let mut dx = [0.0; 3];
            dx[k - C::DIM] = STEP;
            let back = [-dx[0], -dx[1], -dx[2]];
            let none = vec![0.0; C::DIM];
            (predict(cam, &none, x, &dx), predict(cam, &none, x, &back))
        };
        for r in 0..2 {
            let an = if k < C::DIM {
                jc[r * C::DIM + k]
            } else {
                jp[r * 3 + k - C::DIM]
            };
            let fd = (p[r] - m[r]) / (2.0 * STEP);
            assert_close(an, fd, RTOL, &|| {
                format!("∂{}/∂{} of {cam:?} at {x:?}", ["x", "y"][r], name::<C>(k))
            });
            j[r * n + k] = an;
        }
    }
    j
}

/// Every tangent parameter moves the projection of some point (given the
/// Jacobians of several points): none is dead.
pub(super) fn check_all_parameters_live<C: CameraModel>(jacobians: &[Vec<f64>]) {
    let n = C::DIM + 3;
    for k in 0..C::DIM {
        assert!(
            jacobians.iter().any(|j| j[k] != 0.0 || j[n + k] != 0.0),
            "no point's projection depends on {}",
            C::PARAM_NAMES[k]
        );
    }
}

/// `retract` at δ = 0 is the identity, and moving by δ then by −δ comes back
/// to second order in δ (for the additive parameters and exp-based
/// rotations of both models it comes back exactly, to rounding).
pub(super) fn check_retract<C: CameraModel>(cam: &C, points: &[[f64; 3]], rng: &mut Rng) {
    let zero = cam.retract(&vec![0.0; C::DIM]);
    for x in points {
        assert_pixels_close(
            zero.project(x).unwrap(),
            cam.project(x).unwrap(),
            1e-12,
            &|| format!("retract(0) of {cam:?} at {x:?}"),
        );
    }
    let dir: Vec<f64> = (0..C::DIM).map(|_| rng.normal()).collect();
    // The largest pixel difference after δ = ε·dir then −δ.
    let round_trip = |eps: f64| {
        let d: Vec<f64> = dir.iter().map(|v| eps * v).collect();
        let minus: Vec<f64> = d.iter().map(|v| -v).collect();
        let back = cam.retract(&d).retract(&minus);
        points
            .iter()
            .map(|x| {
                let (a, b) = (cam.project(x).unwrap(), back.project(x).unwrap());
                (a[0] - b[0]).abs().max((a[1] - b[1]).abs())
            })
            .fold(0.0, f64::max)
    };
    let (big, small) = (round_trip(1e-3), round_trip(1e-4));
    assert!(
        small <= big / 50.0 + 1e-9,
        "retract(δ) then retract(−δ) of {cam:?} is off by {big:e} px at |δ| ~ 1e-3 and \
         {small:e} px at 1e-4: not second order"
    );
}

/// The CENTRE parameters are those `gauge_translation` reports (and the
/// optical centre when `CENTRE_IS_OPTICAL_CENTRE`): moving them moves it by
/// δ and leaves the rotation; moving the ROTATION parameters by ω rotates
/// the camera by |ω| and leaves `gauge_translation`.
pub(super) fn check_gauge_parameters<C: GaugeParams>(cam: &C, rng: &mut Rng) {
    if C::CENTRE_IS_OPTICAL_CENTRE {
        assert_eq!(cam.gauge_translation(), cam.centre());
    }
    let v = random_vec(rng, 0.1);
    let mut d = vec![0.0; C::DIM];
    d[C::CENTRE..C::CENTRE + 3].copy_from_slice(&v);
    let moved = cam.retract(&d);
    let what = || format!("{cam:?} moved by {v:?} in its CENTRE parameters");
    assert_vec_close(
        &moved.gauge_translation(),
        &add(&cam.gauge_translation(), &v, 1.0),
        1e-12,
        &what,
    );
    assert_mat_close(&moved.rotation(), &cam.rotation(), 0.0, &what);

    let w = random_vec(rng, 0.1);
    let mut d = vec![0.0; C::DIM];
    d[C::ROTATION..C::ROTATION + 3].copy_from_slice(&w);
    let moved = cam.retract(&d);
    let what = || format!("{cam:?} moved by {w:?} in its ROTATION parameters");
    assert_vec_close(
        &moved.gauge_translation(),
        &cam.gauge_translation(),
        0.0,
        &what,
    );
    let rel = so3::mul(&so3::transpose(&cam.rotation()), &moved.rotation());
    let angle = so3::dot(&so3::log(&rel), &so3::log(&rel)).sqrt();
    assert!(
        (angle - so3::dot(&w, &w).sqrt()).abs() < 1e-12,
        "{}: turned by {angle}",
        what()
    );
}

/// `add_residual_hessian`, when the model provides it, against finite
/// differences of the analytic Jacobians, and directly against second
/// differences of ρ·(x, y). When it does not, `h` is left alone.
///
/// With z = (δ, ΔX) and φ(z) = ρ·(x, y)(retract(δ), X + ΔX), the Hessian is
/// ∂²φ/∂z² at 0 in the fixed chart δ ↦ retract(δ). The analytic Jacobian at
/// z = h e_l is in the chart centred on the moved camera, which differs from
/// the fixed one by I + h A_l + O(h²); for additive parameters A_l = 0 and
/// for rotations corrected by exp, A_l e_k = ½ e_l × e_k is antisymmetric in
/// (k, l). So the matrix M of central differences of ρ·J differs from the
/// Hessian by an antisymmetric part only, and H = (M + Mᵀ)/2 with H = Hᵀ.
pub(super) fn check_residual_hessian<C: CameraModel>(cam: &C, x: &[f64; 3], rho: [f64; 2]) {
    let n = C::DIM + 3;
    let mut h = vec![0.0; n * n];
    if !cam.add_residual_hessian(x, rho, &mut h) {
        assert!(h.iter().all(|&v| v == 0.0), "returned false but wrote h");
        return;
    }
    // It adds to what h holds.
    let mut twice = h.clone();
    assert!(cam.add_residual_hessian(x, rho, &mut twice));
    for (a, b) in h.iter().zip(&twice) {
        assert!((2.0 * a - b).abs() <= 1e-12 * a.abs(), "h not added to");
    }
    let at = |z: &[f64]| {
        let moved = cam.retract(&z[..C::DIM]);
        let p = add(x, &[z[C::DIM], z[C::DIM + 1], z[C::DIM + 2]], 1.0);
        (moved, p)
    };
    // ρ·J at z, over the n variables.
    let grad = |z: &[f64]| {
        let (moved, p) = at(z);
        let (_, jc, jp) = jacobians(&moved, &p);
        (0..n)
            .map(|k| {
                (0..2)
                    .map(|r| {
                        rho[r]
                            * if k < C::DIM {
                                jc[r * C::DIM + k]
                            } else {
                                jp[r * 3 + k - C::DIM]
                            }
                    })
                    .sum::<f64>()
            })
            .collect::<Vec<f64>>()
    };
    let mut m = vec![0.0; n * n];
    for l in 0..n {
        let mut zp = vec![0.0; n];
        let mut zm = vec![0.0; n];
        zp[l] = STEP;
        zm[l] = -STEP;
        let (gp, gm) = (grad(&zp), grad(&zm));
        for k in 0..n {
            m[k * n + l] = (gp[k] - gm[k]) / (2.0 * STEP);
        }
    }
    let value = |z: &[f64]| {
        let (moved, p) = at(z);
        let pixel = moved.project(&p).unwrap();
        rho[0] * pixel[0] + rho[1] * pixel[1]
    };
    let s = 1e-4;
    for k in 0..n {
        for l in 0..n {
            let what = || format!("∂²/∂{}∂{} of {cam:?} at {x:?}", name::<C>(k), name::<C>(l));
            let an = h[k * n + l];
            let sym = h[l * n + k];
            assert!(
                (an - sym).abs() <= 1e-12 * (an.abs() + 1.0),
                "{} is not symmetric: {an} vs {sym}",
                what()
            );
            assert_close(an, 0.5 * (m[k * n + l] + m[l * n + k]), RTOL, &what);
            let mut z = [vec![0.0; n], vec![0.0; n], vec![0.0; n], vec![0.0; n]];
            for (zi, (a, b)) in z.iter_mut().zip([(s, s), (s, -s), (-s, s), (-s, -s)]) {
                zi[k] += a;
                zi[l] += b;
            }
            let fd2 = (value(&z[0]) - value(&z[1]) - value(&z[2]) + value(&z[3])) / (4.0 * s * s);
            assert_close(an, fd2, 2e-4, &what);
        }
    }
}

/// A camera and the points moved by a similarity X′ = rᵀ(X − t)/s project
/// the same; the centre and axes move the same way; and moving back by
/// the inverse similarity recovers the camera.
pub(super) fn check_in_frame<C: GaugeParams>(cam: &C, points: &[[f64; 3]], rng: &mut Rng) {
    let r = random_rotation(rng);
    let t = random_vec(rng, 3.0);
    let s = 0.2 + 5.0 * rng.uniform();
    let to_frame = |x: &[f64; 3]| {
        let y = so3::mul_t_vec(&r, &add(x, &t, -1.0));
        [y[0] / s, y[1] / s, y[2] / s]
    };
    let moved = cam.in_frame(&r, &t, s);
    let what = || format!("{cam:?} in the frame r = {r:?}, t = {t:?}, s = {s}");
    for x in points {
        let a = cam.project(x).unwrap();
        let b = moved.project(&to_frame(x)).unwrap();
        assert_pixels_close(a, b, 1e-9, &what);
    }
    assert_vec_close(&moved.centre(), &to_frame(&cam.centre()), 1e-9, &what);
    let axes = so3::mul(&so3::transpose(&r), &cam.rotation());
    assert_mat_close(&moved.rotation(), &axes, 1e-12, &what);
    // The inverse of X′ = rᵀ(X − t)/s: r ← rᵀ, t ← −rᵀt/s, s ← 1/s.
    let rt = so3::mul_t_vec(&r, &t);
    let back = moved.in_frame(
        &so3::transpose(&r),
        &[-rt[0] / s, -rt[1] / s, -rt[2] / s],
        1.0 / s,
    );
    let what = || format!("{cam:?} moved to r = {r:?}, t = {t:?}, s = {s} and back");
    assert_vec_close(&back.centre(), &cam.centre(), 1e-9, &what);
    assert_vec_close(
        &back.gauge_translation(),
        &cam.gauge_translation(),
        1e-9,
        &what,
    );
    assert_mat_close(&back.rotation(), &cam.rotation(), 1e-12, &what);
    for x in points {
        assert_pixels_close(
            back.project(x).unwrap(),
            cam.project(x).unwrap(),
            1e-9,
            &what,
        );
    }
}

/// No pixel (from either projection) for a point behind the camera (the
/// points in front mirrored through the centre, and one on the axis just
/// behind the centre), or for a point that is not a number. (The centre
/// itself has depth 0 only up to the rounding of `centre()`.)
pub(super) fn check_behind<C: TestCamera>(cam: &C, points: &[[f64; 3]]) {
    let mut jc = vec![0.0; 2 * C::DIM];
    let mut jp = [0.0; 6];
    let c = cam.centre();
    let mirrored = points.iter().map(|x| add(&c, &add(x, &c, -1.0), -1.0));
    let others = [at_depth(cam, 0.0, 0.0, -1e-6), [f64::NAN, 0.0, 0.0]];
    for x in mirrored.chain(others) {
        assert_eq!(cam.project(&x), None, "{cam:?} projects {x:?}");
        assert_eq!(
            cam.project_with_jacobians(&x, &mut jc, &mut jp),
            None,
            "{cam:?} projects {x:?}"
        );
    }
}

/// `centre()` and `rotation()` agree with the projection: a point on the
/// optical axis (centre + rotation · (0, 0, ±d), the sign the model's)
/// projects to the principal point, and there ∂(x, y)/∂X is f/d times the
/// camera's x and y axes (the first two columns of `rotation()`).
pub(super) fn check_centre_and_rotation<C: TestCamera>(cam: &C) {
    let axes = cam.rotation();
    for d in [0.5, 3.0, 40.0] {
        let x = at_depth(cam, 0.0, 0.0, d);
        let (pixel, _, jp) = jacobians(cam, &x);
        let what = || format!("{cam:?} at depth {d} on its axis");
        assert_pixels_close(pixel, cam.principal_point(), 1e-9, &what);
        for row in 0..2 {
            let want = column(&axes, row);
            let got = [jp[row * 3], jp[row * 3 + 1], jp[row * 3 + 2]];
            let g = cam.focal() / d;
            assert_vec_close(
                &got,
                &[g * want[0], g * want[1], g * want[2]],
                1e-9 * g,
                &what,
            );
        }
    }
}

/// The suite for one model, one test per check, each over [`SEEDS`].
macro_rules! camera_suite {
    ($name:ident, $camera:ty) => {
        mod $name {
            use super::*;

            fn each(check: impl Fn(&$camera, &[[f64; 3]], &mut Rng)) {
                for seed in SEEDS {
                    let mut rng = Rng::new(seed);
                    let cam = <$camera as TestCamera>::random(&mut rng);
                    let points = points_in_front(&cam, &mut rng, 8);
                    check(&cam, &points, &mut rng);
                }
            }

            #[test]
            fn layout() {
                check_layout::<$camera>();
            }

            #[test]
            fn project_with_jacobians_gives_the_pixel_of_project() {
                each(|cam, points, _| points.iter().for_each(|x| check_same_pixel(cam, x)));
            }

            #[test]
            fn jacobians_match_central_differences() {
                each(|cam, points, _| {
                    let js: Vec<_> = points.iter().map(|x| check_jacobians(cam, x)).collect();
                    check_all_parameters_live::<$camera>(&js);
                });
            }

            #[test]
            fn residual_hessian_matches_differences_of_the_jacobians() {
                each(|cam, points, rng| {
                    for x in points {
                        check_residual_hessian(cam, x, [rng.normal(), rng.normal()]);
                    }
                });
            }

            #[test]
            fn retract_is_the_identity_at_zero_and_undone_by_minus_delta() {
                each(|cam, points, rng| check_retract(cam, points, rng));
            }

            #[test]
            fn gauge_parameters_are_the_centre_and_rotation() {
                each(|cam, _, rng| check_gauge_parameters(cam, rng));
            }

            #[test]
            fn in_frame_moves_camera_and_scene_together_and_back() {
                each(|cam, points, rng| check_in_frame(cam, points, rng));
            }

            #[test]
            fn behind_the_camera_is_none() {
                each(|cam, points, _| check_behind(cam, points));
            }

            #[test]
            fn centre_and_rotation_agree_with_the_projection() {
                each(|cam, _, _| check_centre_and_rotation(cam));
            }
        }
    };
}

/// The seeds of the random cameras.
const SEEDS: [u64; 6] = [1, 2, 3, 42, 1234, 987654321];

camera_suite!(kanatani, KanataniCamera);
camera_suite!(bal, BalCamera);
camera_suite!(colmap_simple_radial, ColmapCamera<intrinsics::SimpleRadial>);
camera_suite!(colmap_pinhole, ColmapCamera<intrinsics::Pinhole>);
camera_suite!(colmap_opencv, ColmapCamera<intrinsics::OpenCv>);
camera_suite!(colmap_full_opencv, ColmapCamera<intrinsics::FullOpenCv>);
camera_suite!(
    colmap_opencv_fisheye,
    ColmapCamera<intrinsics::OpenCvFisheye>
);
camera_suite!(
    colmap_rad_tan_thin_prism_fisheye,
    ColmapCamera<intrinsics::RadTanThinPrismFisheye>
);
camera_suite!(
    colmap_radial_fisheye,
    ColmapCamera<intrinsics::RadialFisheye>
);
camera_suite!(rig_simple_radial, RigCamera<intrinsics::SimpleRadial>);
camera_suite!(rig_pinhole, RigCamera<intrinsics::Pinhole>);
camera_suite!(rig_opencv, RigCamera<intrinsics::OpenCv>);
