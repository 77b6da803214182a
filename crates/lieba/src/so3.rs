//! Rotations and their corrections in the Lie algebra so(3) (method.md §2).
//!
//! A correction is an infinitesimal rotation ω ∈ so(3), applied on the left:
//!
//! ```text
//!     R ← exp([ω]×) R,        [ω]× = [[0, −ω3, ω2], [ω3, 0, −ω1], [−ω2, ω1, 0]]
//! ```
//!
//! `exp` is the Rodrigues formula for a rotation by θ = ‖ω‖ about ω/θ,
//!
//! ```text
//!     exp([ω]×) = I + (sin θ / θ) [ω]× + ((1 − cos θ) / θ²) [ω]×²
//! ```
//!
//! and `log` its inverse on angles in [0, π]. Both coefficients are 0/0 at
//! θ = 0, so below a small angle they are replaced by their Taylor series,
//! written out term by term next to the branch.

/// A 3×3 matrix, row-major: `m[row][col]`.
pub type Mat3 = [[f64; 3]; 3];

/// The identity rotation.
pub const IDENTITY: Mat3 = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];

/// Below this angle (radians) the Taylor branches are used. At θ = 1e-4 the
/// first dropped terms are θ⁴/120 ≈ 1e-18 and θ⁴/720, below f64 resolution.
const SMALL_ANGLE: f64 = 1e-4;

/// The skew-symmetric matrix [ω]× with [ω]× v = ω × v.
pub fn hat(w: &[f64; 3]) -> Mat3 {
    [[0.0, -w[2], w[1]], [w[2], 0.0, -w[0]], [-w[1], w[0], 0.0]]
}

/// Rodrigues: exp([ω]×).
pub fn exp(w: &[f64; 3]) -> Mat3 {
    let theta2 = dot(w, w);
    let theta = theta2.sqrt();
    // a = sin θ / θ, b = (1 − cos θ) / θ²
    let (a, b) = if theta < SMALL_ANGLE {
        // sin θ/θ = 1 − θ²/6 + θ⁴/120 − …,  (1 − cos θ)/θ² = 1/2 − θ²/24 + θ⁴/720 − …
        (1.0 - theta2 / 6.0, 0.5 - theta2 / 24.0)
    } else {
        (theta.sin() / theta, (1.0 - theta.cos()) / theta2)
    };
    let k = hat(w);
    let k2 = mul(&k, &k);
    let mut r = IDENTITY;
    for i in 0..3 {
        for j in 0..3 {
            r[i][j] += a * k[i][j] + b * k2[i][j];
        }
    }
    r
}

/// The rotation vector ω with exp([ω]×) = R, ‖ω‖ ∈ [0, π].
pub fn log(r: &Mat3) -> [f64; 3] {
    let cos_theta = ((r[0][0] + r[1][1] + r[2][2] - 1.0) * 0.5).clamp(-1.0, 1.0);
    // The axial vector of R − Rᵀ equals 2 sin θ · axis.
    let v = [r[2][1] - r[1][2], r[0][2] - r[2][0], r[1][0] - r[0][1]];
    let sin_theta = 0.5 * dot(&v, &v).sqrt();
    let theta = sin_theta.atan2(cos_theta);
    if theta < SMALL_ANGLE {
        // θ / (2 sin θ) = 1/2 + θ²/12 + …
        let s = 0.5 + theta * theta / 12.0;
        return [v[0] * s, v[1] * s, v[2] * s];
    }
    if theta > std::f64::consts::PI - 1e-6 {
        // Near π, sin θ → 0 and the axial vector loses the axis. Read it
        // from the symmetric part instead: R + I ≈ 2 n nᵀ (exactly at θ = π).
        let diag = [r[0][0], r[1][1], r[2][2]];
        let k = (0..3)
            .max_by(|&a, &b| diag[a].total_cmp(&diag[b]))
            .unwrap_or(0);
        let mut n = [0.0; 3];
        n[k] = ((diag[k] - cos_theta) / (1.0 - cos_theta)).max(0.0).sqrt();
        for i in 0..3 {
            if i != k {
                n[i] = (r[i][k] + r[k][i]) / (2.0 * (1.0 - cos_theta) * n[k]);
            }
        }
        // Fix the sign with the (small) axial vector.
        if dot(&n, &v) < 0.0 {
            n = [-n[0], -n[1], -n[2]];
        }
        let norm = dot(&n, &n).sqrt();
        return [
            n[0] * theta / norm,
            n[1] * theta / norm,
            n[2] * theta / norm,
        ];
    }
    let s = theta / (2.0 * sin_theta);
    [v[0] * s, v[1] * s, v[2] * s]
}

/// Projects an approximately orthogonal matrix to the nearest rotation by a
/// few Newton steps of the polar decomposition (R ← (R + R⁻ᵀ)/2); used
/// when a rotation is read from a file with a few digits.
pub fn orthonormalize(r: &Mat3) -> Mat3 {
    let mut q = *r;
    for _ in 0..20 {
        let inv_t = transpose(&inverse(&q).unwrap_or(IDENTITY));
        let mut next = q;
        let mut change = 0.0f64;
        for i in 0..3 {
            for j in 0..3 {
                next[i][j] = 0.5 * (q[i][j] + inv_t[i][j]);
                change = change.max((next[i][j] - q[i][j]).abs());
            }
        }
        q = next;
        if change < 1e-15 {
            break;
        }
    }
    q
}

pub fn dot(a: &[f64; 3], b: &[f64; 3]) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

pub fn cross(a: &[f64; 3], b: &[f64; 3]) -> [f64; 3] {
    [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]
}

pub fn mul(a: &Mat3, b: &Mat3) -> Mat3 {
    let mut c = [[0.0; 3]; 3];
    for i in 0..3 {
        for j in 0..3 {
            c[i][j] = a[i][0] * b[0][j] + a[i][1] * b[1][j] + a[i][2] * b[2][j];
        }
    }
    c
}

pub fn transpose(a: &Mat3) -> Mat3 {
    [
        [a[0][0], a[1][0], a[2][0]],
        [a[0][1], a[1][1], a[2][1]],
        [a[0][2], a[1][2], a[2][2]],
    ]
}

/// A · v.
pub fn mul_vec(a: &Mat3, v: &[f64; 3]) -> [f64; 3] {
    [dot(&a[0], v), dot(&a[1], v), dot(&a[2], v)]
}

/// Aᵀ · v.
pub fn mul_t_vec(a: &Mat3, v: &[f64; 3]) -> [f64; 3] {
    [
        a[0][0] * v[0] + a[1][0] * v[1] + a[2][0] * v[2],
        a[0][1] * v[0] + a[1][1] * v[1] + a[2][1] * v[2],
        a[0][2] * v[0] + a[1][2] * v[1] + a[2][2] * v[2],
    ]
}

/// The optical centre −Rᵀt of the world-to-camera pose x_cam = R X + t.
pub fn pose_centre(r: &Mat3, t: &[f64; 3]) -> [f64; 3] {
    let c = mul_t_vec(r, t);
    [-c[0], -c[1], -c[2]]
}

/// The pose x_cam = R X + t in the world frame X′ = r0ᵀ(X − t0)/s: with
/// X = s r0 X′ + t0, x_cam = s (R r0 X′ + (R t0 + t)/s), and a pixel does
/// not see the factor s > 0, so the pose is (R r0, (R t0 + t)/s).
pub fn pose_in_frame(r: &Mat3, t: &[f64; 3], r0: &Mat3, t0: &[f64; 3], s: f64) -> (Mat3, [f64; 3]) {
    let rt = mul_vec(r, t0);
    (
        mul(r, r0),
        [(rt[0] + t[0]) / s, (rt[1] + t[1]) / s, (rt[2] + t[2]) / s],
    )
}

/// The pose corrected by (ω, Δt): R ← exp([ω]×) R, t ← t + Δt.
#[inline(always)]
pub fn retract_pose(r: &Mat3, t: &[f64; 3], w: [f64; 3], dt: [f64; 3]) -> (Mat3, [f64; 3]) {
    (mul(&exp(&w), r), [t[0] + dt[0], t[1] + dt[1], t[2] + dt[2]])
}

pub fn det(a: &Mat3) -> f64 {
    dot(&a[0], &cross(&a[1], &a[2]))
}

/// A⁻¹ by the adjugate, `None` when |det A| is not above 1e-300 or not finite.
pub fn inverse(a: &Mat3) -> Option<Mat3> {
    let d = det(a);
    if !d.is_finite() || d.abs() <= 1e-300 {
        return None;
    }
    // Columns of the inverse transpose are cross products of the rows.
    let c0 = cross(&a[1], &a[2]);
    let c1 = cross(&a[2], &a[0]);
    let c2 = cross(&a[0], &a[1]);
    Some([
        [c0[0] / d, c1[0] / d, c2[0] / d],
        [c0[1] / d, c1[1] / d, c2[1] / d],
        [c0[2] / d, c1[2] / d, c2[2] / d],
    ])
}

#[cfg(test)]
mod tests {
    use super::*;

    fn max_diff(a: &Mat3, b: &Mat3) -> f64 {
        let mut m = 0.0f64;
        for i in 0..3 {
            for j in 0..3 {
                m = m.max((a[i][j] - b[i][j]).abs());
            }
        }
        m
    }

    #[test]
    fn exp_is_a_rotation_and_log_inverts_it() {
        for w in [
            [0.3, -0.2, 0.9],
            [1e-9, 2e-9, -1e-9],
            [5e-5, 0.0, 0.0],
            [0.0, 0.0, 3.1],
            [2.0, 1.0, -0.5],
        ] {
            let r = exp(&w);
            let rtr = mul(&transpose(&r), &r);
            assert!(max_diff(&rtr, &IDENTITY) < 1e-14);
            assert!((det(&r) - 1.0).abs() < 1e-14);
            let back = log(&r);
            for k in 0..3 {
                assert!((back[k] - w[k]).abs() < 1e-12, "{w:?} -> {back:?}");
            }
        }
    }

    #[test]
    fn small_angle_branch_matches_closed_form_at_the_switch() {
        // Just above and below the switch the two branches agree.
        let a = exp(&[SMALL_ANGLE * 0.999_999, 0.0, 0.0]);
        let b = exp(&[SMALL_ANGLE * 1.000_001, 0.0, 0.0]);
        assert!(max_diff(&a, &b) < 1e-9);
    }

    #[test]
    fn log_near_pi_keeps_the_axis() {
        let axis = [0.6, 0.0, 0.8];
        let theta = std::f64::consts::PI - 1e-8;
        let w = [axis[0] * theta, axis[1] * theta, axis[2] * theta];
        let back = log(&exp(&w));
        for k in 0..3 {
            assert!((back[k] - w[k]).abs() < 1e-6, "{back:?}");
        }
    }

    #[test]
    fn derivative_of_exp_at_zero_is_hat() {
        // d/dε exp(ε[ω]×) R at ε = 0 equals [ω]× R (method.md §2, ΔR = ω × R).
        let w = [0.2, -0.7, 0.4];
        let r = exp(&[0.1, 0.2, 0.3]);
        let h = 1e-6;
        let plus = mul(&exp(&[w[0] * h, w[1] * h, w[2] * h]), &r);
        let minus = mul(&exp(&[-w[0] * h, -w[1] * h, -w[2] * h]), &r);
        let want = mul(&hat(&w), &r);
        for i in 0..3 {
            for j in 0..3 {
                let fd = (plus[i][j] - minus[i][j]) / (2.0 * h);
                assert!((fd - want[i][j]).abs() < 1e-9);
            }
        }
    }
}
