//! Appendix B: linear triangulation. For each view κ seeing the point at
//! (x, y), with Pᵢ the i-th row of P (K₃₃ = f0, method.md §1):
//!
//! ```text
//!     (x P³ − f0 P¹) · (X, 1) = 0,   (y P³ − f0 P²) · (X, 1) = 0
//! ```
//!
//! Stacked over the views, a 2n × 3 system A X = b solved in the least-
//! squares sense, here through its 3 × 3 normal equations.

use crate::so3;

/// The least-squares X, or `None` when the views do not determine it
/// (fewer than two, or rays that are parallel).
pub fn triangulate(views: &[([[f64; 4]; 3], [f64; 2])], f0: f64) -> Option<[f64; 3]> {
    if views.len() < 2 {
        return None;
    }
    let mut ata = [[0.0; 3]; 3];
    let mut atb = [0.0; 3];
    let mut scale = 0.0f64;
    for (p, xy) in views {
        for (c, row) in [(xy[0], 0), (xy[1], 1)] {
            let a: [f64; 4] = std::array::from_fn(|j| c * p[2][j] - f0 * p[row][j]);
            for i in 0..3 {
                for j in 0..3 {
                    ata[i][j] += a[i] * a[j];
                }
                atb[i] -= a[i] * a[3];
                scale = scale.max(ata[i][i]);
            }
        }
    }
    // Reject when the normal matrix is numerically singular (condition
    // beyond ~1e14).
    let det = so3::det(&ata);
    if !(det.abs() > 1e-14 * scale.powi(3)) {
        return None;
    }
    let inv = so3::inverse(&ata)?;
    let x = so3::mul_vec(&inv, &atb);
    x.iter().all(|v| v.is_finite()).then_some(x)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::camera::{CameraModel, KanataniCamera};

    #[test]
    fn exact_without_noise() {
        let f0 = 600.0;
        let x = [0.3, -0.4, 5.0];
        let cams: Vec<KanataniCamera> = (0..4)
            .map(|k| KanataniCamera {
                f: 700.0 + 10.0 * k as f64,
                u0: 320.0,
                v0: 240.0,
                t: [k as f64 * 0.5 - 1.0, 0.1 * k as f64, 0.0],
                r: so3::exp(&[0.0, 0.05 * k as f64, 0.0]),
            })
            .collect();
        let views: Vec<_> = cams
            .iter()
            .map(|c| (c.projection_matrix(f0), c.project(&x).unwrap()))
            .collect();
        let got = triangulate(&views, f0).unwrap();
        for i in 0..3 {
            assert!((got[i] - x[i]).abs() < 1e-9, "{got:?}");
        }
        assert!(triangulate(&views[..1], f0).is_none());
        // Two views from the same centre: the rays coincide.
        let same = vec![views[0], views[0]];
        assert!(triangulate(&same, f0).is_none());
    }
}
