//! The two-view pipeline ([`two_view()`]), from correspondences to the
//! optimal reconstruction (method.md §9, "Two views"):
//!
//! 1. F by Hartley's normalised 8-point least squares with rank 2;
//! 2. the focal lengths from F with the principal points given (imaginary
//!    values fall back to a guess, with a warning);
//! 3. R, t from the essential matrix, chosen by cheirality over all points;
//! 4. linear triangulation;
//! 5. bundle adjustment with both principal points fixed and the gauge of
//!    method.md §5 (7 degrees of freedom), e of Eq. 32 (dof = N − 7).
//!
//! For comparison, the optimal F ([`optimal_f`](super::optimal_f)): with
//! the principal points known, bundle adjustment and the optimal F minimise
//! the same function, so they must agree.

use super::{self as tv, fundamental_of, Correspondence, OptimalF};
use crate::camera::{CameraModel, KanataniCamera};
use crate::error::Result;
use crate::lm::solve;
use crate::options::Options;
use crate::problem::{Observation, Problem};
use crate::so3::Mat3;
use crate::summary::Summary;

/// Options of the two-view pipeline.
#[derive(Clone, Debug)]
pub struct TwoViewOptions {
    /// Principal points of the two cameras (pixels); `None` = image centre.
    pub principal_points: Option<[[f64; 2]; 2]>,
    /// Image width and height (pixels), for the default principal points.
    pub image_size: [f64; 2],
    /// Focal length used when the one computed from F is imaginary.
    pub focal_guess: f64,
    /// Bundle-adjustment options (f0, strategy, threads, tolerances).
    pub solve: Options,
}

impl Default for TwoViewOptions {
    fn default() -> Self {
        TwoViewOptions {
            principal_points: None,
            image_size: [600.0, 600.0],
            focal_guess: 600.0,
            solve: Options::default(),
        }
    }
}

/// What the pipeline produced.
#[derive(Clone, Debug)]
pub struct TwoViewResult {
    /// The refined reconstruction (camera 1 at the origin, ‖t₂‖ fixed by
    /// the gauge of the initial solution).
    pub problem: Problem<KanataniCamera>,
    /// The bundle adjustment's summary (e of Eq. 32 per iteration).
    pub summary: Summary,
    /// F from the 8-point algorithm, ‖F‖ = 1.
    pub f_eight_point: Mat3,
    /// The optimal F (geometric, from the Sampson optimum) and its error
    /// per iteration.
    pub optimal: OptimalF,
    /// The focal lengths computed from the 8-point F (`None` when imaginary).
    pub focal_from_f: [Option<f64>; 2],
    /// The focal lengths bundle adjustment started from.
    pub focal_initial: [f64; 2],
    /// F of the bundle-adjusted cameras, ‖F‖ = 1, sign matched to `optimal.f`.
    pub f_bundle: Mat3,
    /// ‖F_bundle − F_optimal‖_F.
    pub f_distance: f64,
    pub warnings: Vec<String>,
}

/// The focal lengths, in units of the larger image side, that real lenses
/// have (a 180° fisheye is about 0.16, a 2000 mm telephoto on a full-frame
/// sensor about 55): beyond these the two views are taken as not
/// determining the focal length, and the summary doubts the result.
pub const PLAUSIBLE_FOCAL: [f64; 2] = [0.1, 100.0];

/// Runs the whole pipeline on pixel correspondences `x y x' y'`.
pub fn two_view(matches: &[[f64; 4]], options: &TwoViewOptions) -> Result<TwoViewResult> {
    options.solve.validate()?;
    let f0 = options.solve.f0;
    let c: Vec<Correspondence> = matches
        .iter()
        .map(|m| Correspondence {
            x: [m[0], m[1]],
            x2: [m[2], m[3]],
        })
        .collect();
    let pp = options.principal_points.unwrap_or([
        [options.image_size[0] / 2.0, options.image_size[1] / 2.0],
        [options.image_size[0] / 2.0, options.image_size[1] / 2.0],
    ]);
    let f8 = tv::eight_point(&c)?;
    let mut warnings = Vec::new();
    let [w, h] = options.image_size;
    let outside = c
        .iter()
        .filter(|m| {
            [m.x, m.x2]
                .iter()
                .any(|p| !(p[0] >= 0.0 && p[0] <= w && p[1] >= 0.0 && p[1] <= h))
        })
        .count();
    if outside > 0 {
        warnings.push(format!(
            "{outside} of the {} correspondences lie outside the image size {w} × {h} px: \
             give the images' size (--image-size W H), which sets the default principal \
             points and the range of plausible focal lengths",
            c.len()
        ));
    }
    let (r1, r2) = tv::focal_lengths(&f8, pp[0], pp[1]);
    let mut focal_from_f = [None, None];
    let mut focal_initial = [options.focal_guess; 2];
    for (k, r) in [r1, r2].into_iter().enumerate() {
        match r {
            Ok(f) if f.is_finite() && f > 0.0 => {
                focal_from_f[k] = Some(f);
                focal_initial[k] = f;
            }
            Ok(f) => warnings.push(format!(
                "focal length of camera {} from F is {f}: using the guess {} px",
                k + 1,
                options.focal_guess
            )),
            Err(e) => warnings.push(format!(
                "{e}: using the guess {} px for camera {}",
                options.focal_guess,
                k + 1
            )),
        }
    }
    let rec = tv::relative_pose(
        &f8,
        (focal_initial[0], pp[0]),
        (focal_initial[1], pp[1]),
        &c,
        f0,
    )?;
    // Correspondences whose rays do not meet in front of both cameras are
    // left out of the bundle adjustment (they would have no valid
    // projection); the optimal F below still uses all of them.
    let keep: Vec<usize> = (0..c.len())
        .filter(|&a| {
            let x = &rec.points[a];
            x.iter().all(|v| v.is_finite())
                && rec.cameras.iter().all(|cam| cam.project(x).is_some())
        })
        .collect();
    if keep.len() < c.len() {
        let dropped: Vec<usize> = (0..c.len())
            .filter(|a| !keep.contains(a))
            .map(|a| a + 1)
            .take(5)
            .collect();
        warnings.push(format!(
            "{} of {} correspondences triangulate behind a camera or not at all and are left out \
             of bundle adjustment (correspondences {:?}{})",
            c.len() - keep.len(),
            c.len(),
            dropped,
            if c.len() - keep.len() > dropped.len() {
                ", …"
            } else {
                ""
            }
        ));
    }
    let observations = keep
        .iter()
        .enumerate()
        .flat_map(|(i, &a)| {
            [
                Observation {
                    camera: 0,
                    point: i as u32,
                    xy: c[a].x,
                },
                Observation {
                    camera: 1,
                    point: i as u32,
                    xy: c[a].x2,
                },
            ]
        })
        .collect();
    let points: Vec<[f64; 3]> = keep.iter().map(|&a| rec.points[a]).collect();
    let mut problem = Problem::new(rec.cameras.to_vec(), points, observations)?;
    for cam in 0..2 {
        problem.fix(cam, crate::camera::kanatani::U0)?;
        problem.fix(cam, crate::camera::kanatani::V0)?;
    }
    let mut summary = solve(&mut problem, &options.solve)?;
    let size = w.max(h);
    for (k, cam) in problem.cameras.iter().enumerate() {
        let ratio = cam.f / size;
        if !(ratio >= PLAUSIBLE_FOCAL[0] && ratio <= PLAUSIBLE_FOCAL[1]) {
            summary.doubt(format!(
                "camera {}'s focal length after bundle adjustment is {:.4e} px, {ratio:.3} \
                 times the image size {w} × {h} px, outside [{}, {}] of it (no real lens): \
                 check --image-size and the principal points, or the two views are in a \
                 configuration that does not determine the focal lengths (optical axes that \
                 nearly meet)",
                k + 1,
                cam.f,
                PLAUSIBLE_FOCAL[0],
                PLAUSIBLE_FOCAL[1]
            ));
        }
    }
    let optimal = tv::optimal_f(&c)?;
    let mut f_bundle = fundamental_of(&problem.cameras[0], &problem.cameras[1]);
    let dot: f64 = (0..9)
        .map(|i| f_bundle[i / 3][i % 3] * optimal.f[i / 3][i % 3])
        .sum();
    if dot < 0.0 {
        for row in &mut f_bundle {
            for v in row {
                *v = -*v;
            }
        }
    }
    let f_distance = (0..9)
        .map(|i| (f_bundle[i / 3][i % 3] - optimal.f[i / 3][i % 3]).powi(2))
        .sum::<f64>()
        .sqrt();
    Ok(TwoViewResult {
        problem,
        summary,
        f_eight_point: f8,
        optimal,
        focal_from_f,
        focal_initial,
        f_bundle,
        f_distance,
        warnings,
    })
}
