//! The paper's camera (method.md §1): focal length f, principal point
//! (u0, v0), optical centre t and orientation R (columns = camera axes in
//! the world frame); aspect ratio 1, no skew.
//!
//! With a = Rᵀ(X − t) the point in camera coordinates and m = (a1/a3, a2/a3),
//!
//! ```text
//!     x = f·m1 + u0,   y = f·m2 + v0
//! ```
//!
//! which is x = f0·p/r, y = f0·q/r of Eq. 1 with P = K Rᵀ [I | −t].
//!
//! The tangent-space correction is δ = (Δf, Δu0, Δv0, Δt, ω): the first six
//! are added, the rotation is corrected in so(3) as R ← exp([ω]×) R (Eq. 24).
//! Since a(ω) = Rᵀ exp(−[ω]×) d with d = X − t,
//!
//! ```text
//!     ∂a/∂X = Rᵀ,   ∂a/∂t = −Rᵀ,   ∂a/∂ω = Rᵀ [d]×
//! ```
//!
//! and with b = ∂x/∂a = (f/a3)(1, 0, −m1) the rows of method.md's table
//! follow: ∂x/∂X = R b, ∂x/∂t = −R b, ∂x/∂ω = (R b) × d, ∂x/∂f = m1,
//! ∂x/∂u0 = 1 (and the same for y with a2, m2, v0).

use super::CameraModel;
use crate::so3::{self, Mat3};

/// Index of each tangent parameter of [`KanataniCamera`].
pub(crate) const F: usize = 0;
pub(crate) const U0: usize = 1;
pub(crate) const V0: usize = 2;
pub(crate) const T: usize = 3;
pub(crate) const OMEGA: usize = 6;

/// The paper's camera: `x = f·(r1·d)/(r3·d) + u0`, `y = f·(r2·d)/(r3·d) + v0`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct KanataniCamera {
    /// Focal length, pixels.
    pub f: f64,
    /// Principal point, pixels.
    pub u0: f64,
    pub v0: f64,
    /// Optical centre in the world frame.
    pub t: [f64; 3],
    /// Orientation: the columns are the camera's x, y, z axes in the world.
    pub r: Mat3,
}

impl KanataniCamera {
    /// The point in camera coordinates, a = Rᵀ (X − t).
    #[inline(always)]
    pub fn to_camera(&self, x: &[f64; 3]) -> [f64; 3] {
        let d = [x[0] - self.t[0], x[1] - self.t[1], x[2] - self.t[2]];
        so3::mul_t_vec(&self.r, &d)
    }

    /// The 3×4 projection matrix K Rᵀ [I | −t] with K = [[f, 0, u0], [0, f, v0],
    /// [0, 0, f0]] (method.md §1).
    pub fn projection_matrix(&self, f0: f64) -> [[f64; 4]; 3] {
        let k = [
            [self.f, 0.0, self.u0],
            [0.0, self.f, self.v0],
            [0.0, 0.0, f0],
        ];
        let krt = so3::mul(&k, &so3::transpose(&self.r));
        let kt = so3::mul_vec(&krt, &self.t);
        let mut p = [[0.0; 4]; 3];
        for i in 0..3 {
            p[i][..3].copy_from_slice(&krt[i]);
            p[i][3] = -kt[i];
        }
        p
    }
}

impl CameraModel for KanataniCamera {
    const DIM: usize = 9;
    const PARAM_NAMES: &'static [&'static str] =
        &["f", "u0", "v0", "tx", "ty", "tz", "wx", "wy", "wz"];

    #[inline(always)]
    fn project(&self, x: &[f64; 3]) -> Option<[f64; 2]> {
        let a = self.to_camera(x);
        if !(a[2] > 0.0) {
            return None;
        }
        Some([
            self.f * a[0] / a[2] + self.u0,
            self.f * a[1] / a[2] + self.v0,
        ])
    }

    #[inline(always)]
    fn project_with_jacobians(
        &self,
        x: &[f64; 3],
        jc: &mut [f64],
        jp: &mut [f64; 6],
    ) -> Option<[f64; 2]> {
        let d = [x[0] - self.t[0], x[1] - self.t[1], x[2] - self.t[2]];
        let a = so3::mul_t_vec(&self.r, &d);
        if !(a[2] > 0.0) {
            return None;
        }
        let inv = 1.0 / a[2];
        let m = [a[0] * inv, a[1] * inv];
        let s = self.f * inv;
        for (row, mi) in m.iter().enumerate() {
            // b = ∂(x or y)/∂a = (f/a3)(e_row − m_row e3); ∂/∂X = R b.
            let mut b = [0.0; 3];
            b[row] = s;
            b[2] = -s * mi;
            let gx = so3::mul_vec(&self.r, &b);
            let gw = so3::cross(&gx, &d);
            let o = row * Self::DIM;
            jc[o + F] = *mi;
            jc[o + U0] = if row == 0 { 1.0 } else { 0.0 };
            jc[o + V0] = if row == 1 { 1.0 } else { 0.0 };
            for k in 0..3 {
                jc[o + T + k] = -gx[k];
                jc[o + OMEGA + k] = gw[k];
                jp[row * 3 + k] = gx[k];
            }
        }
        Some([self.f * m[0] + self.u0, self.f * m[1] + self.v0])
    }

    /// Second derivatives over z = (f, u0, v0, t, ω, X). With A = ∂a/∂(t, ω, X)
    /// (3×9: rows −r_iᵀ, (r_i × d)ᵀ, r_iᵀ) and m = a_i/a3 (i = 1 for x, 2 for y):
    ///
    /// ```text
    ///     ∂²x/∂f∂z   = ∂m/∂z = (A_i − m A_3)/a3
    ///     ∂²x/∂z∂z'  = f [ Aᵀ (∇²_a m) A + (∇²a_i − m ∇²a_3)/a3 ]
    ///     ∇²_a m     : (a_i, a3) entries −1/a3², (a3, a3) entry 2m/a3²
    ///     ∇²a_i      : ωω block ½(r_i dᵀ + d r_iᵀ) − (r_i·d) I,
    ///                  ωX block [r_i]×, ωt block −[r_i]×, the rest 0
    /// ```
    ///
    /// (the ωω block is the Hessian at 0 of the second-order term
    /// ½ Rᵀ ω×(ω×d) of a(ω)). u0 and v0 enter linearly.
    fn add_residual_hessian(&self, x: &[f64; 3], rho: [f64; 2], h: &mut [f64]) -> bool {
        const N: usize = 12;
        const G: usize = 3; // first geometric variable (t); ω at 6, X at 9
        let d = [x[0] - self.t[0], x[1] - self.t[1], x[2] - self.t[2]];
        let a = so3::mul_t_vec(&self.r, &d);
        if !(a[2] > 0.0) {
            return true;
        }
        let inv = 1.0 / a[2];
        let col = |i: usize| [self.r[0][i], self.r[1][i], self.r[2][i]];
        let ri = [col(0), col(1), col(2)];
        // A: 3×9 over (t, ω, X).
        let mut amat = [[0.0; 9]; 3];
        for i in 0..3 {
            let rxd = so3::cross(&ri[i], &d);
            for k in 0..3 {
                amat[i][k] = -ri[i][k];
                amat[i][3 + k] = rxd[k];
                amat[i][6 + k] = ri[i][k];
            }
        }
        for (row, &w) in rho.iter().enumerate() {
            if w == 0.0 {
                continue;
            }
            let m = a[row] * inv;
            let wf = w * self.f;
            // ∂m/∂z for the geometric variables.
            let mut dm = [0.0; 9];
            for k in 0..9 {
                dm[k] = (amat[row][k] - m * amat[2][k]) * inv;
            }
            // (f, geometric) and (geometric, f).
            for k in 0..9 {
                h[F * N + G + k] += w * dm[k];
                h[(G + k) * N + F] += w * dm[k];
            }
            // Aᵀ Q A with Q having q_i3 = q_3i = −1/a3², q_33 = 2m/a3².
            let q13 = -inv * inv;
            let q33 = 2.0 * m * inv * inv;
            for k in 0..9 {
                for l in 0..9 {
                    let v = q13 * (amat[row][k] * amat[2][l] + amat[2][k] * amat[row][l])
                        + q33 * amat[2][k] * amat[2][l];
                    h[(G + k) * N + G + l] += wf * v;
                }
            }
            // (∇²a_row − m ∇²a_3)/a3: ωω, ωX and ωt blocks.
            let c = [(row, 1.0), (2, -m)];
            for (i, coef) in c {
                let s = wf * coef * inv;
                let rd = so3::dot(&ri[i], &d);
                let hat = so3::hat(&ri[i]);
                for j in 0..3 {
                    for l in 0..3 {
                        let ww = 0.5 * (ri[i][j] * d[l] + d[j] * ri[i][l])
                            - if j == l { rd } else { 0.0 };
                        h[(OMEGA + j) * N + OMEGA + l] += s * ww;
                        // ω–X and X–ω
                        h[(OMEGA + j) * N + 9 + l] += s * hat[j][l];
                        h[(9 + l) * N + OMEGA + j] += s * hat[j][l];
                        // ω–t and t–ω
                        h[(OMEGA + j) * N + T + l] -= s * hat[j][l];
                        h[(T + l) * N + OMEGA + j] -= s * hat[j][l];
                    }
                }
            }
        }
        true
    }

    fn focal_px(&self) -> Option<f64> {
        Some(self.f)
    }
    fn centre(&self) -> [f64; 3] {
        self.t
    }

    fn rotation(&self) -> Mat3 {
        self.r
    }

    fn in_frame(&self, r: &Mat3, t: &[f64; 3], s: f64) -> Self {
        let d = [self.t[0] - t[0], self.t[1] - t[1], self.t[2] - t[2]];
        let c = so3::mul_t_vec(r, &d);
        KanataniCamera {
            t: [c[0] / s, c[1] / s, c[2] / s],
            r: so3::mul(&so3::transpose(r), &self.r),
            ..*self
        }
    }

    #[inline(always)]
    fn retract(&self, delta: &[f64]) -> Self {
        let w = [delta[OMEGA], delta[OMEGA + 1], delta[OMEGA + 2]];
        KanataniCamera {
            f: self.f + delta[F],
            u0: self.u0 + delta[U0],
            v0: self.v0 + delta[V0],
            t: [
                self.t[0] + delta[T],
                self.t[1] + delta[T + 1],
                self.t[2] + delta[T + 2],
            ],
            r: so3::mul(&so3::exp(&w), &self.r),
        }
    }

    const WIRE_LEN: usize = 15;
    fn to_wire(&self, out: &mut Vec<f64>) {
        out.extend_from_slice(&[self.f, self.u0, self.v0]);
        out.extend_from_slice(&self.t);
        super::mat3_to_wire(&self.r, out);
    }
    fn from_wire(v: &[f64]) -> Self {
        KanataniCamera {
            f: v[0],
            u0: v[1],
            v0: v[2],
            t: [v[3], v[4], v[5]],
            r: super::mat3_from_wire(&v[6..15]),
        }
    }
    fn wire_model() -> String {
        "kanatani".into()
    }
}

/// Model-specific tests; the generic suite of camera/tests.rs checks the
/// derivatives, retraction, change of frame and visibility.
#[cfg(test)]
mod tests {
    use super::*;

    fn camera() -> KanataniCamera {
        KanataniCamera {
            f: 610.0,
            u0: 330.0,
            v0: 250.0,
            t: [0.3, -0.2, -4.0],
            r: so3::exp(&[0.1, -0.25, 0.05]),
        }
    }

    const X: [f64; 3] = [0.4, 0.3, 1.2];

    #[test]
    fn projection_matrix_reproduces_the_projection() {
        let cam = camera();
        let f0 = 600.0;
        let p = cam.projection_matrix(f0);
        let xh = [X[0], X[1], X[2], 1.0];
        let v: Vec<f64> = (0..3)
            .map(|i| (0..4).map(|j| p[i][j] * xh[j]).sum())
            .collect();
        let want = cam.project(&X).unwrap();
        assert!((f0 * v[0] / v[2] - want[0]).abs() < 1e-9);
        assert!((f0 * v[1] / v[2] - want[1]).abs() < 1e-9);
    }
}
