//! The BAL camera (Snavely's Bundler model, "Bundle Adjustment in the
//! Large"): world-to-camera rotation R (stored in files as an angle-axis
//! vector) and translation t, focal length f, radial distortion k1, k2:
//!
//! ```text
//!     P = R X + t,   p = −P.xy / P.z,   x = f (1 + k1 |p|² + k2 |p|⁴) p
//! ```
//!
//! (image origin at the centre, y up). The camera looks down its −z axis,
//! so a point is in front of it when P.z < 0 (the depth is −P.z).
//!
//! The tangent-space correction is δ = (ω, Δt, Δf, Δk1, Δk2), DIM = 9: the
//! rotation is corrected in so(3) on the left, R ← exp([ω]×) R, the other six
//! are added. Since exp([ω]×) R X ≈ R X + ω × R X, with q = R X,
//!
//! ```text
//!     ∂P/∂ω = −[q]×,   ∂P/∂t = I,   ∂P/∂X = R.
//! ```
//!
//! The perspective division p = −(P1/P3, P2/P3) gives
//!
//! ```text
//!     ∂p/∂P = −(1/P3) [[1, 0, p1], [0, 1, p2]],
//! ```
//!
//! and with r2 = |p|², d = 1 + k1 r2 + k2 r2² and x = f d p,
//!
//! ```text
//!     ∂d/∂p = (2 k1 + 4 k2 r2) p,     ∂x/∂p = f (d I + p (∂d/∂p)ᵀ),
//!     ∂x/∂f = d p,   ∂x/∂k1 = f r2 p,   ∂x/∂k2 = f r2² p.
//! ```
//!
//! So for each image row i with g = ∂x_i/∂P = (∂x_i/∂p)(∂p/∂P) (a 3-vector),
//!
//! ```text
//!     ∂x_i/∂ω = −gᵀ[q]× = (q × g)ᵀ,   ∂x_i/∂t = gᵀ,   ∂x_i/∂X = (Rᵀ g)ᵀ.
//! ```
//!
//! Gauge (method.md §5): the rotation parameters are ω (index 0) and the
//! "centre" parameters are t (index 3). t is not the optical centre
//! c = −Rᵀt, but holding camera 1's ω and t fixes its pose just as well,
//! and one fixed component of camera 2's t fixes the scale as long as it is
//! not zero for the problem at hand. Under the change of world frame
//! X′ = rᵀ(X − t0)/s we have X = s r X′ + t0, so
//!
//! ```text
//!     P = R X + t = s (R r X′ + (R t0 + t)/s),
//! ```
//!
//! and since p is invariant under P ↦ s P for s > 0, the same camera in the
//! new frame is R′ = R r, t′ = (R t0 + t)/s (its centre is −R′ᵀt′ =
//! rᵀ(c − t0)/s and its axes R′ᵀ = rᵀ Rᵀ, as for any camera).

use super::CameraModel;
use crate::so3::{self, Mat3};

/// Index of each tangent parameter of [`BalCamera`].
pub(crate) const OMEGA: usize = 0;
pub(crate) const T: usize = 3;
pub(crate) const F: usize = 6;
pub(crate) const K1: usize = 7;
pub(crate) const K2: usize = 8;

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
        [
            w[0], w[1], w[2], self.t[0], self.t[1], self.t[2], self.f, self.k1, self.k2,
        ]
    }
}

impl BalCamera {
    /// RX, P = RX + t, p = −P.xy/P.z and |p|², or `None` unless the point
    /// is in front (P.z < 0: BAL cameras look down −z; also rejects NaN).
    #[inline(always)]
    fn normalised(&self, x: &[f64; 3]) -> Option<([f64; 3], [f64; 3], [f64; 2], f64)> {
        let q = so3::mul_vec(&self.r, x);
        let pc = [q[0] + self.t[0], q[1] + self.t[1], q[2] + self.t[2]];
        if !(pc[2] < 0.0) {
            return None;
        }
        let inv = 1.0 / pc[2];
        let p = [-pc[0] * inv, -pc[1] * inv];
        Some((q, pc, p, p[0] * p[0] + p[1] * p[1]))
    }
}

impl CameraModel for BalCamera {
    const DIM: usize = 9;
    const PARAM_NAMES: &'static [&'static str] =
        &["wx", "wy", "wz", "tx", "ty", "tz", "f", "k1", "k2"];

    #[inline(always)]
    fn project(&self, x: &[f64; 3]) -> Option<[f64; 2]> {
        let (_, _, p, r2) = self.normalised(x)?;
        let fd = self.f * (1.0 + r2 * (self.k1 + self.k2 * r2));
        Some([fd * p[0], fd * p[1]])
    }

    #[inline(always)]
    fn project_with_jacobians(
        &self,
        x: &[f64; 3],
        jc: &mut [f64],
        jp: &mut [f64; 6],
    ) -> Option<[f64; 2]> {
        let (q, pc, p, r2) = self.normalised(x)?;
        let inv = 1.0 / pc[2];
        let d = 1.0 + r2 * (self.k1 + self.k2 * r2);
        // ∂d/∂p = dd · p
        let dd = 2.0 * self.k1 + 4.0 * self.k2 * r2;
        for i in 0..2 {
            // Row i of ∂x/∂p = f (d e_i + p_i dd p).
            let mut a = [self.f * dd * p[i] * p[0], self.f * dd * p[i] * p[1]];
            a[i] += self.f * d;
            // g = ∂x_i/∂P = aᵀ ∂p/∂P = −(1/P3) (a1, a2, a·p).
            let g = [-a[0] * inv, -a[1] * inv, -(a[0] * p[0] + a[1] * p[1]) * inv];
            let gw = so3::cross(&q, &g);
            let gx = so3::mul_t_vec(&self.r, &g);
            let o = i * Self::DIM;
            for k in 0..3 {
                jc[o + OMEGA + k] = gw[k];
                jc[o + T + k] = g[k];
                jp[i * 3 + k] = gx[k];
            }
            jc[o + F] = d * p[i];
            jc[o + K1] = self.f * r2 * p[i];
            jc[o + K2] = self.f * r2 * r2 * p[i];
        }
        let fd = self.f * d;
        Some([fd * p[0], fd * p[1]])
    }

    fn focal_px(&self) -> Option<f64> {
        Some(self.f)
    }
    fn centre(&self) -> [f64; 3] {
        so3::pose_centre(&self.r, &self.t)
    }

    /// Rᵀ: its columns are the camera axes in the world frame.
    fn rotation(&self) -> Mat3 {
        so3::transpose(&self.r)
    }

    /// R′ = R r, t′ = (R t0 + t)/s (see the module doc).
    fn in_frame(&self, r: &Mat3, t: &[f64; 3], s: f64) -> Self {
        let (r, t) = so3::pose_in_frame(&self.r, &self.t, r, t, s);
        BalCamera { r, t, ..*self }
    }

    #[inline(always)]
    fn retract(&self, delta: &[f64]) -> Self {
        let w = [delta[OMEGA], delta[OMEGA + 1], delta[OMEGA + 2]];
        let (r, t) = so3::retract_pose(&self.r, &self.t, w, [delta[T], delta[T + 1], delta[T + 2]]);
        BalCamera {
            r,
            t,
            f: self.f + delta[F],
            k1: self.k1 + delta[K1],
            k2: self.k2 + delta[K2],
        }
    }

    const WIRE_LEN: usize = 15;
    fn to_wire(&self, out: &mut Vec<f64>) {
        super::mat3_to_wire(&self.r, out);
        out.extend_from_slice(&self.t);
        out.extend_from_slice(&[self.f, self.k1, self.k2]);
    }
    fn from_wire(v: &[f64]) -> Self {
        BalCamera {
            r: super::mat3_from_wire(&v[0..9]),
            t: [v[9], v[10], v[11]],
            f: v[12],
            k1: v[13],
            k2: v[14],
        }
    }
    fn wire_model() -> String {
        "bal".into()
    }
}

/// Model-specific tests; the generic suite of camera/tests.rs checks the
/// derivatives, retraction, change of frame and visibility on random
/// cameras.
#[cfg(test)]
mod tests {
    use super::*;

    /// Camera 0 of ladybug/problem-49-7776-pre.txt.
    const LADYBUG_CAM0: [f64; 9] = [
        1.5741515942940262e-02,
        -1.2790936163850642e-02,
        -4.4008498081980789e-03,
        -3.4093839577186584e-02,
        -1.0751387104921525e-01,
        1.1202240291236032e+00,
        3.9975152639358436e+02,
        -3.1770643852803579e-07,
        5.8820490534594022e-13,
    ];
    /// Points 0, 1, 2 of the same file (all seen by camera 0).
    const LADYBUG_PTS: [[f64; 3]; 3] = [
        [
            -6.1200015717226364e-01,
            5.7175904776028286e-01,
            -1.8470812764548823e+00,
        ],
        [
            1.7074972220818254e+00,
            9.5386921723786655e-01,
            -6.8771685779735616e+00,
        ],
        [
            -3.7336956576509006e-01,
            1.5358796912679662e+00,
            -4.7824230492903839e+00,
        ],
    ];
    /// Camera 0 of tiny-gtsam/dubrovnik-3-7-pre.txt.
    const DUBROVNIK_CAM0: [f64; 9] = [
        -1.6943983532198115e-02,
        1.1171804676513932e-02,
        2.4643508831711991e-03,
        7.3030995682610689e-01,
        -2.6490818471043420e-01,
        -1.7127892627337182e+00,
        1.4300319432711681e+03,
        -7.5572758535864072e-08,
        3.2377569465570913e-14,
    ];
    /// Point 0 of the same file.
    const DUBROVNIK_PT0: [f64; 3] = [
        -1.2055995050700867e+01,
        1.2838775976205760e+01,
        -4.1099369264082803e+01,
    ];

    #[test]
    fn the_suite_s_derivative_checks_hold_on_real_cameras() {
        use crate::camera::tests::{check_jacobians, check_residual_hessian, check_same_pixel};
        let ladybug = BalCamera::from_params(&LADYBUG_CAM0);
        let dubrovnik = BalCamera::from_params(&DUBROVNIK_CAM0);
        let cases = LADYBUG_PTS
            .iter()
            .map(|x| (&ladybug, x))
            .chain([(&dubrovnik, &DUBROVNIK_PT0)]);
        for (cam, x) in cases {
            check_same_pixel(cam, x);
            check_jacobians(cam, x);
            check_residual_hessian(cam, x, [0.7, -1.3]);
        }
    }

    /// The BAL formula computed directly: Rodrigues' rotation of the point
    /// by the angle-axis vector (without so3), then the model.
    fn direct_projection(c: &[f64; 9], x: &[f64; 3]) -> [f64; 2] {
        let th = (c[0] * c[0] + c[1] * c[1] + c[2] * c[2]).sqrt();
        let k = [c[0] / th, c[1] / th, c[2] / th];
        let kx = [
            k[1] * x[2] - k[2] * x[1],
            k[2] * x[0] - k[0] * x[2],
            k[0] * x[1] - k[1] * x[0],
        ];
        let kd = k[0] * x[0] + k[1] * x[1] + k[2] * x[2];
        let mut pc = [0.0; 3];
        for i in 0..3 {
            pc[i] = x[i] * th.cos() + kx[i] * th.sin() + k[i] * kd * (1.0 - th.cos()) + c[3 + i];
        }
        let p = [-pc[0] / pc[2], -pc[1] / pc[2]];
        let r2 = p[0] * p[0] + p[1] * p[1];
        let d = 1.0 + c[7] * r2 + c[8] * r2 * r2;
        [c[6] * d * p[0], c[6] * d * p[1]]
    }

    #[test]
    fn dubrovnik_3_7_residuals_and_cost() {
        // First observation: camera 0, point 0, measured (−385.99, 387.12).
        let cam = BalCamera::from_params(&DUBROVNIK_CAM0);
        let pred = cam.project(&DUBROVNIK_PT0).unwrap();
        let want = direct_projection(&DUBROVNIK_CAM0, &DUBROVNIK_PT0);
        let measured = [-3.859900e+02, 3.871200e+02];
        for i in 0..2 {
            let (res, want_res) = (pred[i] - measured[i], want[i] - measured[i]);
            assert!((res - want_res).abs() < 1e-9, "{res} vs {want_res}");
        }
        // Independently computed (Python, same formula): (−8.0134172704, 7.9005054246).
        assert!((pred[0] - measured[0] + 8.01341727035333).abs() < 1e-8);
        assert!((pred[1] - measured[1] - 7.900505424598123).abs() < 1e-8);

        // The whole file.
        let path = concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../../data/bal/dubrovnik-3-7-pre.txt"
        );
        let text = std::fs::read_to_string(path).unwrap();
        let mut it = text.split_whitespace();
        let mut next = || it.next().unwrap().parse::<f64>().unwrap();
        let (nc, np, no) = (next() as usize, next() as usize, next() as usize);
        assert_eq!((nc, np, no), (3, 7, 19));
        let obs: Vec<(usize, usize, [f64; 2])> = (0..no)
            .map(|_| (next() as usize, next() as usize, [next(), next()]))
            .collect();
        let cams: Vec<BalCamera> = (0..nc)
            .map(|_| {
                let mut p = [0.0; 9];
                p.iter_mut().for_each(|v| *v = next());
                BalCamera::from_params(&p)
            })
            .collect();
        let pts: Vec<[f64; 3]> = (0..np).map(|_| [next(), next(), next()]).collect();
        assert_eq!(cams[0], cam);
        assert_eq!(pts[0], DUBROVNIK_PT0);
        let mut cost = 0.0;
        for (c, p, m) in &obs {
            let pred = cams[*c].project(&pts[*p]).unwrap();
            cost += 0.5 * ((pred[0] - m[0]).powi(2) + (pred[1] - m[1]).powi(2));
        }
        let reference = 2.7642199844e+03;
        assert!(
            ((cost - reference) / reference).abs() < 1e-8,
            "cost {cost} vs {reference}"
        );
    }
}
