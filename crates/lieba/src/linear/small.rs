//! Cholesky of small dense symmetric matrices (full row-major storage), for
//! the blocks of the preconditioners and the covariance's few-unknown
//! systems: one loop order, so that every caller rounds the same way.

/// L Lᵀ = m in place: the lower triangle of `m` (n×n) becomes L. `Err(j)`
/// at the first pivot that is not above `min_pivot` (or not finite); the
/// upper triangle is left as it was.
#[inline]
pub(crate) fn cholesky_in_place(m: &mut [f64], n: usize, min_pivot: f64) -> Result<(), usize> {
    for j in 0..n {
        let mut d = m[j * n + j];
        for k in 0..j {
            d -= m[j * n + k] * m[j * n + k];
        }
        if !(d > min_pivot) || !d.is_finite() {
            return Err(j);
        }
        let d = d.sqrt();
        m[j * n + j] = d;
        for i in j + 1..n {
            let mut s = m[i * n + j];
            for k in 0..j {
                s -= m[i * n + k] * m[j * n + k];
            }
            m[i * n + j] = s / d;
        }
    }
    Ok(())
}

/// Solves L Lᵀ x = y in place, `l` from [`cholesky_in_place`].
#[inline]
pub(crate) fn solve_factored(l: &[f64], n: usize, y: &mut [f64]) {
    for i in 0..n {
        let mut s = y[i];
        for k in 0..i {
            s -= l[i * n + k] * y[k];
        }
        y[i] = s / l[i * n + i];
    }
    for i in (0..n).rev() {
        let mut s = y[i];
        for k in i + 1..n {
            s -= l[k * n + i] * y[k];
        }
        y[i] = s / l[i * n + i];
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn solves_and_refuses_what_is_not_positive_definite() {
        let m = [4.0, 2.0, 0.4, 2.0, 5.0, 1.0, 0.4, 1.0, 3.0];
        let mut l = m;
        cholesky_in_place(&mut l, 3, 0.0).unwrap();
        let mut x = [1.0, -2.0, 0.5];
        solve_factored(&l, 3, &mut x);
        for i in 0..3 {
            let mx: f64 = (0..3).map(|k| m[i * 3 + k] * x[k]).sum();
            assert!((mx - [1.0, -2.0, 0.5][i]).abs() < 1e-14);
        }
        let mut bad = [1.0, 2.0, 2.0, 1.0];
        assert_eq!(cholesky_in_place(&mut bad, 2, 0.0), Err(1));
        let mut nan = [f64::NAN, 0.0, 0.0, 1.0];
        assert_eq!(cholesky_in_place(&mut nan, 2, 0.0), Err(0));
    }
}
