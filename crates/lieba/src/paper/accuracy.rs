//! Is the predicted covariance right? A simulation with known noise
//! (`lieba experiment covariance`, docs/method.md §10).
//!
//! A scene of the paper's cameras (f = 600, principal point (300, 300))
//! on an arc around a cloud of points is observed with Gaussian pixel noise
//! σ, `trials` times. Each noisy copy is solved from the truth, its error
//! δ = solution ⊖ truth (rotations as log(R R_trueᵀ), everything else by
//! difference) is moved into the stated gauge to first order (the
//! similarity that restores the gauge's constraints: δ_g = δ − N (C N)⁻¹ C δ
//! with C the held parameters; for minimum-trace the orthogonal
//! δ − N (NᵀN)⁻¹ Nᵀ δ), and compared with the covariance lieba predicts at
//! the solution (scaled by its σ̂):
//!
//! * NEES = mean of δ_bᵀ Σ_b⁻¹ δ_b / dim_b over the camera blocks and over
//!   the points (1 when the prediction is right), with its standard error
//!   from the spread of the trials' means;
//! * the trace ratio, predicted over empirical, of the cameras' and the
//!   points' summed block traces;
//! * the efficiency tr(KCR)/tr(MSE): the KCR lower bound is the covariance
//!   at the true parameters with the true σ, MSE the trials' mean δ_g δ_gᵀ.
//!   Bundle adjustment is optimal, so it is ≈ 1 at small noise.

use crate::camera::{CameraModel, KanataniCamera};
use crate::covariance::{covariance, Covariance, CovarianceGauge, CovarianceOptions};
use crate::error::{Error, Result};
use crate::options::Options;
use crate::paper::look_at;
use crate::problem::{Observation, Problem};
use crate::rng::Rng;
use crate::so3;

/// What to simulate.
#[derive(Clone, Debug)]
pub struct AccuracyOptions {
    pub cameras: usize,
    pub points: usize,
    /// Pixel noise σ.
    pub sigma: f64,
    pub trials: usize,
    pub seed: u64,
    pub gauge: CovarianceGauge,
    pub threads: usize,
}

impl Default for AccuracyOptions {
    fn default() -> Self {
        AccuracyOptions {
            cameras: 6,
            points: 40,
            sigma: 1.0,
            trials: 200,
            seed: 1,
            gauge: CovarianceGauge::Lieba,
            threads: 1,
        }
    }
}

/// The experiment's figures (see the module documentation).
#[derive(Clone, Debug, serde::Serialize)]
pub struct AccuracyReport {
    pub gauge: &'static str,
    pub cameras: usize,
    pub points: usize,
    pub sigma_px: f64,
    pub trials: usize,
    pub nees_cameras: f64,
    pub nees_cameras_se: f64,
    pub nees_points: f64,
    pub nees_points_se: f64,
    pub trace_ratio_cameras: f64,
    pub trace_ratio_points: f64,
    pub trace_kcr: f64,
    pub trace_mse: f64,
    pub efficiency: f64,
    /// Mean σ̂ over the trials (should be σ).
    pub mean_sigma_hat_px: f64,
}

/// The simulated truth: `cameras` cameras 3–4 units from `points` points in
/// the cube [−1, 1]³, spread over 120° of azimuth and ±30° of elevation,
/// each aimed near the centre with a random roll and focal length.
pub fn scene(cameras: usize, points: usize, seed: u64) -> (Vec<KanataniCamera>, Vec<[f64; 3]>) {
    let mut rng = Rng::new(seed);
    let pts: Vec<[f64; 3]> = (0..points)
        .map(|_| {
            [
                2.0 * rng.uniform() - 1.0,
                2.0 * rng.uniform() - 1.0,
                2.0 * rng.uniform() - 1.0,
            ]
        })
        .collect();
    // Spread in azimuth, elevation, distance, aim and roll: cameras on a
    // circle looking at its centre are a critical motion for the focal
    // lengths (the paper's camera refines f, u0, v0 of every camera).
    let cams = (0..cameras)
        .map(|k| {
            let a = (-60.0 + 120.0 * k as f64 / (cameras.max(2) - 1) as f64).to_radians();
            let b = (30.0 * (2.0 * rng.uniform() - 1.0)).to_radians();
            let d = 3.0 + rng.uniform();
            let centre = [d * a.sin() * b.cos(), d * b.sin(), -d * a.cos() * b.cos()];
            let aim = [0.3 * rng.normal(), 0.3 * rng.normal(), 0.3 * rng.normal()];
            let roll = so3::exp(&[0.0, 0.0, 0.5 * rng.normal()]);
            KanataniCamera {
                f: 600.0 * (1.0 + 0.1 * rng.normal()),
                u0: 300.0,
                v0: 300.0,
                t: centre,
                r: so3::mul(&look_at(centre, aim), &roll),
            }
        })
        .collect();
    (cams, pts)
}

/// Every camera's observation of every point, with Gaussian noise σ.
pub fn observe(
    cameras: &[KanataniCamera],
    points: &[[f64; 3]],
    sigma: f64,
    rng_seed: u64,
) -> Result<Vec<Observation>> {
    let mut rng = Rng::new(rng_seed);
    let mut obs = Vec::with_capacity(cameras.len() * points.len());
    for (a, x) in points.iter().enumerate() {
        for (k, c) in cameras.iter().enumerate() {
            let p = c
                .project(x)
                .ok_or_else(|| Error::InvalidOption(format!("point {a} is behind camera {k}")))?;
            obs.push(Observation {
                camera: k as u32,
                point: a as u32,
                xy: [p[0] + sigma * rng.normal(), p[1] + sigma * rng.normal()],
            });
        }
    }
    Ok(obs)
}

/// The parameters' difference a ⊖ b: cameras (in the tangent order
/// f, u0, v0, t, ω with ω = log(R_a R_bᵀ)), then points.
pub fn difference(
    a: (&[KanataniCamera], &[[f64; 3]]),
    b: (&[KanataniCamera], &[[f64; 3]]),
) -> Vec<f64> {
    let mut d = Vec::with_capacity(9 * a.0.len() + 3 * a.1.len());
    for (ca, cb) in a.0.iter().zip(b.0) {
        let w = so3::log(&so3::mul(&ca.r, &so3::transpose(&cb.r)));
        d.extend([
            ca.f - cb.f,
            ca.u0 - cb.u0,
            ca.v0 - cb.v0,
            ca.t[0] - cb.t[0],
            ca.t[1] - cb.t[1],
            ca.t[2] - cb.t[2],
            w[0],
            w[1],
            w[2],
        ]);
    }
    for (xa, xb) in a.1.iter().zip(b.1) {
        d.extend([xa[0] - xb[0], xa[1] - xb[1], xa[2] - xb[2]]);
    }
    d
}

/// The 7 similarity generators at (cameras, points), one column each, as
/// rows of the parameter vector of [`difference`]: translation x, y, z,
/// rotation about x, y, z (about the points' centroid), scale. By central
/// differences of the transformed scene.
pub fn similarity_generators(cameras: &[KanataniCamera], points: &[[f64; 3]]) -> Vec<[f64; 7]> {
    let n = points.len() as f64;
    let mut centroid = [0.0; 3];
    for x in points {
        for i in 0..3 {
            centroid[i] += x[i] / n;
        }
    }
    let transform = |g: usize, e: f64| {
        // X′ = s R (X − m) + m + τ, as the camera map in_frame(r, t, s):
        // X′ = rᵀ (X − t)/s ⇒ r = Rᵀ, s = 1/s_g, t = m − R ᵀ(m + τ)/s_g.
        let (mut w, mut tau, mut scale) = ([0.0; 3], [0.0; 3], 1.0);
        match g {
            0..=2 => tau[g] = e,
            3..=5 => w[g - 3] = e,
            _ => scale = 1.0 + e,
        }
        let r = so3::exp(&w);
        let rt = so3::transpose(&r);
        let mt = [
            centroid[0] + tau[0],
            centroid[1] + tau[1],
            centroid[2] + tau[2],
        ];
        let back = so3::mul_vec(&rt, &mt);
        let t = [
            centroid[0] - back[0] / scale,
            centroid[1] - back[1] / scale,
            centroid[2] - back[2] / scale,
        ];
        let cams: Vec<KanataniCamera> = cameras
            .iter()
            .map(|c| c.in_frame(&rt, &t, 1.0 / scale))
            .collect();
        let pts: Vec<[f64; 3]> = points
            .iter()
            .map(|x| {
                let d = [x[0] - centroid[0], x[1] - centroid[1], x[2] - centroid[2]];
                let p = so3::mul_vec(&r, &d);
                [
                    scale * p[0] + mt[0],
                    scale * p[1] + mt[1],
                    scale * p[2] + mt[2],
                ]
            })
            .collect();
        (cams, pts)
    };
    let len = 9 * cameras.len() + 3 * points.len();
    let mut out = vec![[0.0; 7]; len];
    let eps = 1e-6;
    for g in 0..7 {
        let (cp, pp) = transform(g, eps);
        let (cm, pm) = transform(g, -eps);
        let d = difference((&cp, &pp), (&cm, &pm));
        for i in 0..len {
            out[i][g] = d[i] / (2.0 * eps);
        }
    }
    out
}

/// δ moved into the gauge: held parameters `held` (indices into δ), or
/// orthogonally for minimum-trace (`held` empty).
pub fn align(delta: &[f64], n: &[[f64; 7]], held: &[usize]) -> Vec<f64> {
    // δ − N A⁻¹ B δ with A = C N, B = C (or A = NᵀN, B = Nᵀ).
    let mut a = [[0.0; 7]; 7];
    let mut b = [0.0; 7];
    if held.is_empty() {
        for (row, &d) in n.iter().zip(delta) {
            for i in 0..7 {
                b[i] += row[i] * d;
                for j in 0..7 {
                    a[i][j] += row[i] * row[j];
                }
            }
        }
    } else {
        for (i, &h) in held.iter().enumerate().take(7) {
            a[i] = n[h];
            b[i] = delta[h];
        }
    }
    let x = solve7(a, b);
    delta
        .iter()
        .zip(n)
        .map(|(d, row)| d - (0..7).map(|j| row[j] * x[j]).sum::<f64>())
        .collect()
}

/// Gaussian elimination with partial pivoting of a 7×7 system.
fn solve7(mut a: [[f64; 7]; 7], mut b: [f64; 7]) -> [f64; 7] {
    for c in 0..7 {
        let p = (c..7)
            .max_by(|&i, &j| a[i][c].abs().total_cmp(&a[j][c].abs()))
            .unwrap();
        a.swap(c, p);
        b.swap(c, p);
        for r in c + 1..7 {
            let f = a[r][c] / a[c][c];
            for k in c..7 {
                a[r][k] -= f * a[c][k];
            }
            b[r] -= f * b[c];
        }
    }
    let mut x = [0.0; 7];
    for r in (0..7).rev() {
        let s: f64 = (r + 1..7).map(|k| a[r][k] * x[k]).sum();
        x[r] = (b[r] - s) / a[r][r];
    }
    x
}

/// The indices into δ of the parameters a covariance's gauge holds.
fn held_indices(cov: &Covariance) -> Vec<usize> {
    let dim = KanataniCamera::DIM;
    let mut out = Vec::new();
    for (c, &m) in cov.gauge_held.iter().enumerate() {
        for k in 0..dim {
            if m & (1 << k) != 0 {
                out.push(c * dim + k);
            }
        }
    }
    out
}

/// xᵀ Σ⁻¹ x / dim over the block's parameters with nonzero variance
/// (the held ones are left out).
fn nees(x: &[f64], cov: &[f64], n: usize) -> Option<f64> {
    let free: Vec<usize> = (0..n).filter(|&i| cov[i * n + i] > 0.0).collect();
    let f = free.len();
    if f == 0 {
        return None;
    }
    let (values, vectors) = crate::covariance::symmetric_eigen(
        &free
            .iter()
            .flat_map(|&i| free.iter().map(move |&j| cov[i * n + j]))
            .collect::<Vec<_>>(),
        f,
    );
    let mut q = 0.0;
    for (e, &lambda) in values.iter().enumerate() {
        if !(lambda > 0.0) {
            return None;
        }
        let p: f64 = free
            .iter()
            .enumerate()
            .map(|(i, &k)| vectors[i * f + e] * x[k])
            .sum();
        q += p * p / lambda;
    }
    Some(q / f as f64)
}

fn mean_se(v: &[f64]) -> (f64, f64) {
    let n = v.len() as f64;
    let m = v.iter().sum::<f64>() / n;
    let var = v.iter().map(|x| (x - m) * (x - m)).sum::<f64>() / (n - 1.0).max(1.0);
    (m, (var / n).sqrt())
}

/// Runs the experiment.
pub fn run(o: &AccuracyOptions) -> Result<AccuracyReport> {
    if o.cameras < 3 || o.points < 8 || o.trials < 2 || !(o.sigma > 0.0) || !o.sigma.is_finite() {
        return Err(Error::InvalidOption(format!(
            "experiment covariance: need at least 3 cameras, 8 points, 2 trials and σ > 0 (got \
             {} cameras, {} points, {} trials, σ {})",
            o.cameras, o.points, o.trials, o.sigma
        )));
    }
    let (cams, pts) = scene(o.cameras, o.points, o.seed);
    let dim = KanataniCamera::DIM;
    let options = Options {
        threads: o.threads,
        ..Options::default()
    };
    let cov_options = |sigma: Option<f64>| CovarianceOptions {
        gauge: o.gauge,
        sigma,
        threads: o.threads,
        ..CovarianceOptions::default()
    };
    // The KCR bound: at the truth, with the true σ.
    let truth = Problem::new(cams.clone(), pts.clone(), observe(&cams, &pts, 0.0, 0)?)?;
    let kcr = covariance(&truth, &cov_options(Some(o.sigma)))?;
    let trace = |m: &[f64], n: usize| (0..n).map(|i| m[i * n + i]).sum::<f64>();
    let trace_kcr = kcr.cameras.iter().map(|m| trace(m, dim)).sum::<f64>()
        + kcr.points.iter().map(|m| trace(m, 3)).sum::<f64>();
    let n = similarity_generators(&cams, &pts);
    let held = held_indices(&kcr);
    let (mut nees_c, mut nees_p) = (Vec::new(), Vec::new());
    let (mut pred_c, mut pred_p, mut emp_c, mut emp_p) = (0.0, 0.0, 0.0, 0.0);
    let mut sigma_hat = 0.0;
    for trial in 0..o.trials {
        let obs = observe(
            &cams,
            &pts,
            o.sigma,
            o.seed.wrapping_mul(1000) + trial as u64 + 1,
        )?;
        let mut problem = Problem::new(cams.clone(), pts.clone(), obs)?;
        crate::lm::solve(&mut problem, &options)?;
        let cov = covariance(&problem, &cov_options(None))?;
        sigma_hat += cov.sigma / o.trials as f64;
        let delta = difference((&problem.cameras, &problem.points), (&cams, &pts));
        let d = align(&delta, &n, &held);
        let (mut qc, mut qp) = ((0.0, 0), (0.0, 0));
        for (c, m) in cov.cameras.iter().enumerate() {
            let x = &d[c * dim..(c + 1) * dim];
            if let Some(q) = nees(x, m, dim) {
                qc = (qc.0 + q, qc.1 + 1);
            }
            pred_c += trace(m, dim);
            emp_c += x.iter().map(|v| v * v).sum::<f64>();
        }
        let base = dim * o.cameras;
        for (a, m) in cov.points.iter().enumerate() {
            let x = &d[base + 3 * a..base + 3 * a + 3];
            if let Some(q) = nees(x, m, 3) {
                qp = (qp.0 + q, qp.1 + 1);
            }
            pred_p += trace(m, 3);
            emp_p += x.iter().map(|v| v * v).sum::<f64>();
        }
        nees_c.push(qc.0 / qc.1.max(1) as f64);
        nees_p.push(qp.0 / qp.1.max(1) as f64);
    }
    let (nc, nc_se) = mean_se(&nees_c);
    let (np, np_se) = mean_se(&nees_p);
    let t = o.trials as f64;
    let trace_mse = (emp_c + emp_p) / t;
    Ok(AccuracyReport {
        gauge: kcr.gauge,
        cameras: o.cameras,
        points: o.points,
        sigma_px: o.sigma,
        trials: o.trials,
        nees_cameras: nc,
        nees_cameras_se: nc_se,
        nees_points: np,
        nees_points_se: np_se,
        trace_ratio_cameras: pred_c / emp_c,
        trace_ratio_points: pred_p / emp_p,
        trace_kcr,
        trace_mse,
        efficiency: trace_kcr / trace_mse,
        mean_sigma_hat_px: sigma_hat,
    })
}
