//! What a covariance reports: the σ figures, the terminal line, the JSON
//! and NumPy's `.npz` the CLI writes, and the cross-block names.

use super::{Block, Covariance};
use crate::error::Result;

impl Covariance {
    /// (median, worst) σ of the seen cameras' optical centres and of the
    /// free points, along each one's least determined direction
    /// ([`worst_sigma`]), in the scene's units.
    pub fn sigma_figures(&self) -> ((f64, f64), (f64, f64)) {
        let centres: Vec<[f64; 9]> = self
            .centres
            .iter()
            .zip(&self.cameras)
            .filter(|(_, m)| m.iter().any(|&v| v != 0.0))
            .map(|(c, _)| *c)
            .collect();
        let points: Vec<[f64; 9]> = self
            .points
            .iter()
            .filter(|m| m.iter().any(|&v| v != 0.0))
            .copied()
            .collect();
        (sigma_figures(&centres), sigma_figures(&points))
    }

    /// [`Covariance::sigma_figures`] as text (centres' median and worst,
    /// points' median and worst): "n/a" where there is no figure (no free
    /// points or cameras), never NaN.
    pub fn sigma_texts(&self) -> [String; 4] {
        let ((cm, cw), (pm, pw)) = self.sigma_figures();
        [cm, cw, pm, pw].map(|v| {
            if v.is_finite() {
                format!("{v:.3e}")
            } else {
                "n/a".into()
            }
        })
    }

    /// The terminal summary's line.
    pub fn summary_line(&self) -> String {
        let [cm, cw, pm, pw] = self.sigma_texts();
        format!(
            "covariance   gauge {}, σ {:.6} px ({}); σ of camera centres median {}, worst \
             {}; of points median {}, worst {} (scene units, along the least \
             determined direction); {:.3} s",
            self.gauge,
            self.sigma,
            if self.sigma_estimated {
                "σ̂ = e, Eq. 33"
            } else {
                "given"
            },
            cm,
            cw,
            pm,
            pw,
            self.seconds
        )
    }

    /// The JSON the CLI writes (`--covariance`) and Python reads.
    pub fn to_json(&self) -> serde_json::Value {
        use serde_json::json;
        let dim = self.parameter_names.len();
        let rows =
            |m: &[f64], n: usize| -> Vec<Vec<f64>> { m.chunks(n).map(|r| r.to_vec()).collect() };
        let names = |mask: u32| -> Vec<&str> {
            (0..dim)
                .filter(|&k| mask & (1 << k) != 0)
                .map(|k| self.parameter_names[k])
                .collect()
        };
        let block = |b: Block| match b {
            Block::Camera(c) => json!({ "camera": c }),
            Block::Point(p) => json!({ "point": p }),
        };
        let ((cm, cw), (pm, pw)) = self.sigma_figures();
        json!({
            "gauge": self.gauge,
            "sigma_px": self.sigma,
            "sigma_estimated": self.sigma_estimated,
            "dof": self.dof,
            "parameter_names": self.parameter_names,
            "units": "σ² (JᵀJ)⁻¹ with J of the pixel residuals; a camera's rotation parameters \
                      are the so(3) correction of R ← exp([ω]×) R, in radians; lengths in the \
                      scene's units; focal lengths and principal points in pixels",
            "camera_centre_sigma": { "median": cm, "worst": cw },
            "point_sigma": { "median": pm, "worst": pw },
            "null_space_residual": self.null_space_residual,
            "seconds": self.seconds,
            "least_determined": self.directions.iter().map(|d| json!({
                "variance": d.variance,
                "components": d.components.iter().map(|(c, p, w)| json!({
                    "camera": c, "parameter": p, "weight": w,
                })).collect::<Vec<_>>(),
            })).collect::<Vec<_>>(),
            "cameras": self.cameras.iter().enumerate().map(|(c, m)| json!({
                "index": c,
                "held": names(self.held[c]),
                "gauge_held": names(self.gauge_held[c]),
                "covariance": rows(m, dim),
                "centre_covariance": rows(&self.centres[c], 3),
            })).collect::<Vec<_>>(),
            "points": self.points.iter().enumerate().map(|(a, m)| json!({
                "index": a,
                "covariance": rows(m, 3),
            })).collect::<Vec<_>>(),
            "cross": self.cross.iter().map(|x| json!({
                "a": block(x.a),
                "b": block(x.b),
                "covariance": rows(&x.values, x.cols),
            })).collect::<Vec<_>>(),
        })
    }
}

impl Covariance {
    /// Writes the covariance as NumPy's `.npz` (atomically): `cameras`
    /// (M, D, D), `centres` (M, 3, 3), `points` (N, 3, 3), `held` and
    /// `gauge_held` (M, D; 1 where held), `parameter_names`, `gauge`,
    /// `sigma_px`, `sigma_estimated`, `dof`, `least_determined_variance`,
    /// and `cross_A_B` for each cross block (e.g. `cross_c0_p3`).
    pub fn write_npz(&self, path: &std::path::Path) -> Result<()> {
        use crate::io::NpyArray;
        let dim = self.parameter_names.len();
        let (m, n) = (self.cameras.len(), self.points.len());
        let cameras: Vec<f64> = self.cameras.iter().flatten().copied().collect();
        let centres: Vec<f64> = self.centres.iter().flatten().copied().collect();
        let points: Vec<f64> = self.points.iter().flatten().copied().collect();
        let bits = |masks: &[u32]| -> Vec<f64> {
            masks
                .iter()
                .flat_map(|&x| (0..dim).map(move |k| f64::from((x >> k) & 1)))
                .collect()
        };
        let (held, gauge_held) = (bits(&self.held), bits(&self.gauge_held));
        let scalars = [
            self.sigma,
            f64::from(u8::from(self.sigma_estimated)),
            self.dof as f64,
        ];
        let variances: Vec<f64> = self.directions.iter().map(|d| d.variance).collect();
        let name = |b: Block| match b {
            Block::Camera(c) => format!("c{c}"),
            Block::Point(p) => format!("p{p}"),
        };
        let mut arrays = vec![
            ("cameras", NpyArray::F64(vec![m, dim, dim], &cameras)),
            ("centres", NpyArray::F64(vec![m, 3, 3], &centres)),
            ("points", NpyArray::F64(vec![n, 3, 3], &points)),
            ("held", NpyArray::F64(vec![m, dim], &held)),
            ("gauge_held", NpyArray::F64(vec![m, dim], &gauge_held)),
            (
                "parameter_names",
                NpyArray::Strings(self.parameter_names.iter().map(|s| s.to_string()).collect()),
            ),
            ("gauge", NpyArray::Strings(vec![self.gauge.to_string()])),
            ("sigma_px", NpyArray::F64(vec![], &scalars[0..1])),
            ("sigma_estimated", NpyArray::F64(vec![], &scalars[1..2])),
            ("dof", NpyArray::F64(vec![], &scalars[2..3])),
            (
                "least_determined_variance",
                NpyArray::F64(vec![variances.len()], &variances),
            ),
        ];
        let names: Vec<String> = self
            .cross
            .iter()
            .map(|x| format!("cross_{}_{}", name(x.a), name(x.b)))
            .collect();
        for (x, key) in self.cross.iter().zip(&names) {
            arrays.push((key.as_str(), NpyArray::F64(vec![x.rows, x.cols], &x.values)));
        }
        crate::io::write_npz(path, &arrays)
    }
}

/// Parses a cross-covariance block: `c3` or `camera:3`, `p7` or `point:7`
/// (0-based).
pub fn parse_block(text: &str) -> Option<Block> {
    let t = text.trim();
    if let Some(n) = t.strip_prefix("camera:").or_else(|| t.strip_prefix('c')) {
        return n.parse().ok().map(Block::Camera);
    }
    if let Some(n) = t.strip_prefix("point:").or_else(|| t.strip_prefix('p')) {
        return n.parse().ok().map(Block::Point);
    }
    None
}

/// √(largest eigenvalue) of a 3×3 covariance: σ along the least
/// determined direction.
pub fn worst_sigma(m: &[f64; 9]) -> f64 {
    largest_eigenvalue3(m).max(0.0).sqrt()
}

/// The largest eigenvalue of a symmetric 3×3 matrix, in closed form
/// (the trigonometric solution of the characteristic cubic).
pub(super) fn largest_eigenvalue3(m: &[f64; 9]) -> f64 {
    let p1 = m[1] * m[1] + m[2] * m[2] + m[5] * m[5];
    let q = (m[0] + m[4] + m[8]) / 3.0;
    if p1 == 0.0 {
        return m[0].max(m[4]).max(m[8]);
    }
    let p2 = (m[0] - q).powi(2) + (m[4] - q).powi(2) + (m[8] - q).powi(2) + 2.0 * p1;
    let p = (p2 / 6.0).sqrt();
    let b: Vec<f64> = (0..9)
        .map(|i| (m[i] - if i % 4 == 0 { q } else { 0.0 }) / p)
        .collect();
    let det = b[0] * (b[4] * b[8] - b[5] * b[7]) - b[1] * (b[3] * b[8] - b[5] * b[6])
        + b[2] * (b[3] * b[7] - b[4] * b[6]);
    let phi = (det / 2.0).clamp(-1.0, 1.0).acos() / 3.0;
    q + 2.0 * p * phi.cos()
}

/// (median, largest) of [`worst_sigma`] over `blocks`; NaN for none.
pub fn sigma_figures(blocks: &[[f64; 9]]) -> (f64, f64) {
    let mut s: Vec<f64> = blocks.iter().map(worst_sigma).collect();
    if s.is_empty() {
        return (f64::NAN, f64::NAN);
    }
    s.sort_by(f64::total_cmp);
    (s[s.len() / 2], s[s.len() - 1])
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::covariance::linalg::symmetric_eigen;
    use crate::covariance::Block;

    #[test]
    fn eigenvalues_in_closed_form_and_by_jacobi_agree() {
        let ms = [
            [4.0, 1.0, 0.5, 1.0, 3.0, 0.2, 0.5, 0.2, 2.0],
            [1e-6, 0.0, 0.0, 0.0, 3e-6, 0.0, 0.0, 0.0, 2e-6],
            [2.0, 2.0, 0.0, 2.0, 2.0, 0.0, 0.0, 0.0, 1.0],
        ];
        for m in ms {
            let (values, vectors) = symmetric_eigen(&m, 3);
            let top = values.iter().cloned().fold(f64::MIN, f64::max);
            assert!(
                (largest_eigenvalue3(&m) - top).abs() <= 1e-12 * top.abs(),
                "{m:?}"
            );
            // M v = λ v for every column.
            for (e, &lambda) in values.iter().enumerate() {
                for i in 0..3 {
                    let mv: f64 = (0..3).map(|k| m[i * 3 + k] * vectors[k * 3 + e]).sum();
                    assert!((mv - lambda * vectors[i * 3 + e]).abs() <= 1e-12 * top);
                }
            }
        }
        assert_eq!(parse_block("c3"), Some(Block::Camera(3)));
        assert_eq!(parse_block("point:7"), Some(Block::Point(7)));
        assert_eq!(parse_block("x1"), None);
    }
}
