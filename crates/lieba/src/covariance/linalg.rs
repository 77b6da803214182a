//! Small dense linear algebra for the covariance: the inverse of S when it
//! is formed whole, small symmetric solves and eigendecompositions, and the
//! 7×7 products of the minimum-trace projection.

use crate::linear::small;
use faer::dyn_stack::{MemBuffer, MemStack};
use faer::linalg::cholesky::llt;
use faer::linalg::cholesky::llt::factor::LltError;
use faer::{Conj, Mat, Par};

/// The inverse of a symmetric positive definite matrix (full storage), by
/// faer's Cholesky; Err(pivot) when it is not positive definite.
/// The smallest pivot of the unit-diagonal-scaled S taken as information.
/// An exactly singular direction (camera 1's pose held and the scale left
/// free) leaves 1.2e-13 after the elimination's rounding; the weakest
/// determined direction of the bench problems is the dinosaur's, 8.6e-8
/// (dubrovnik 3.8e-3, Maupertuis 3.4e-4).
pub(super) const MIN_PIVOT: f64 = 1e-10;

pub(super) fn spd_inverse(mut s: Mat<f64>, threads: usize) -> std::result::Result<Mat<f64>, usize> {
    let n = s.nrows();
    // Scaled to a unit diagonal first (D^-½ S D^-½): the parameters' units
    // (radians, pixels, lengths) spread S's diagonal over many orders of
    // magnitude, and the factorisation's pivots should not see that.
    let mut d = vec![0.0; n];
    for i in 0..n {
        let v = s[(i, i)];
        if !(v > 0.0) || !v.is_finite() {
            return Err(i);
        }
        d[i] = 1.0 / v.sqrt();
    }
    for j in 0..n {
        for i in 0..n {
            s[(i, j)] *= d[i] * d[j];
        }
    }
    let par = if n >= 512 && threads > 1 {
        Par::rayon(threads)
    } else {
        Par::Seq
    };
    let req = llt::factor::cholesky_in_place_scratch::<f64>(n, par, Default::default())
        .or(llt::solve::solve_in_place_scratch::<f64>(n, n, par));
    let mut buffer = MemBuffer::new(req);
    llt::factor::cholesky_in_place(
        s.as_mut(),
        Default::default(),
        par,
        MemStack::new(&mut buffer),
        Default::default(),
    )
    .map_err(|e| match e {
        LltError::NonPositivePivot { index } => index,
    })?;
    // A pivot that is rounding, not information: the matrix is singular in
    // that direction (a freedom the gauge or the constants leave open), and
    // its inverse would be huge numbers rather than an error.
    if let Some(j) = (0..n).find(|&j| !(s[(j, j)] * s[(j, j)] > MIN_PIVOT)) {
        return Err(j);
    }
    let mut inv = Mat::<f64>::identity(n, n);
    llt::solve::solve_in_place_with_conj(
        s.as_ref(),
        Conj::No,
        inv.as_mut(),
        par,
        MemStack::new(&mut buffer),
    );
    for j in 0..n {
        for i in 0..n {
            inv[(i, j)] *= d[i] * d[j];
        }
    }
    if (0..n).any(|j| inv.col_as_slice(j).iter().any(|v| !v.is_finite())) {
        return Err(0);
    }
    Ok(inv)
}

/// Solves the small symmetric positive definite system m x = b (full
/// storage, n ≤ 64) by Cholesky; `None` if it is not positive definite.
pub(super) fn small_solve(m: &[f64], b: &[f64], n: usize) -> Option<Vec<f64>> {
    let mut l = m.to_vec();
    let scale = (0..n).map(|i| m[i * n + i].abs()).fold(0.0, f64::max);
    small::cholesky_in_place(&mut l, n, 1e-14 * scale).ok()?;
    let mut y = b.to_vec();
    small::solve_factored(&l, n, &mut y);
    Some(y)
}

/// Eigenvalues and eigenvectors (columns, row-major n×n) of a symmetric
/// matrix by cyclic Jacobi rotations.
pub fn symmetric_eigen(m: &[f64], n: usize) -> (Vec<f64>, Vec<f64>) {
    let mut a = m.to_vec();
    let mut v = vec![0.0; n * n];
    for i in 0..n {
        v[i * n + i] = 1.0;
    }
    for _sweep in 0..64 {
        let off: f64 = (0..n)
            .flat_map(|i| (0..n).filter(move |&j| j != i).map(move |j| (i, j)))
            .map(|(i, j)| a[i * n + j] * a[i * n + j])
            .sum();
        let total: f64 = a.iter().map(|x| x * x).sum();
        if off <= 1e-30 * total || off == 0.0 {
            break;
        }
        for p in 0..n {
            for q in p + 1..n {
                let apq = a[p * n + q];
                if apq == 0.0 {
                    continue;
                }
                let theta = (a[q * n + q] - a[p * n + p]) / (2.0 * apq);
                let t = theta.signum() / (theta.abs() + (theta * theta + 1.0).sqrt());
                let t = if theta == 0.0 { 1.0 } else { t };
                let c = 1.0 / (t * t + 1.0).sqrt();
                let s = t * c;
                for k in 0..n {
                    let (akp, akq) = (a[k * n + p], a[k * n + q]);
                    a[k * n + p] = c * akp - s * akq;
                    a[k * n + q] = s * akp + c * akq;
                }
                for k in 0..n {
                    let (apk, aqk) = (a[p * n + k], a[q * n + k]);
                    a[p * n + k] = c * apk - s * aqk;
                    a[q * n + k] = s * apk + c * aqk;
                }
                for k in 0..n {
                    let (vkp, vkq) = (v[k * n + p], v[k * n + q]);
                    v[k * n + p] = c * vkp - s * vkq;
                    v[k * n + q] = s * vkp + c * vkq;
                }
            }
        }
    }
    ((0..n).map(|i| a[i * n + i]).collect(), v)
}

pub(super) fn transpose(m: &[f64], rows: usize, cols: usize) -> Vec<f64> {
    let mut out = vec![0.0; rows * cols];
    for i in 0..rows {
        for j in 0..cols {
            out[j * rows + i] = m[i * cols + j];
        }
    }
    out
}

pub(super) fn dot7(a: &[f64; 7], b: &[f64; 7]) -> f64 {
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}

/// Row vector times 7×7.
pub(super) fn mul7(v: &[f64; 7], m: &[[f64; 7]; 7]) -> [f64; 7] {
    let mut out = [0.0; 7];
    for j in 0..7 {
        out[j] = (0..7).map(|i| v[i] * m[i][j]).sum();
    }
    out
}

pub(super) fn mat7(a: &[[f64; 7]; 7], b: &[[f64; 7]; 7]) -> [[f64; 7]; 7] {
    let mut out = [[0.0; 7]; 7];
    for i in 0..7 {
        for j in 0..7 {
            out[i][j] = (0..7).map(|k| a[i][k] * b[k][j]).sum();
        }
    }
    out
}
