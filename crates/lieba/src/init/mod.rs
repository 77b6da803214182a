//! Initial values (method.md §8): cameras from projection matrices
//! (Appendix A) and points by linear triangulation (Appendix B).

pub(crate) mod decompose;
pub(crate) mod triangulate;

pub use decompose::{decompose, Decomposition};
pub use triangulate::triangulate;

use crate::camera::{CameraModel, KanataniCamera};
use crate::error::{Error, Result};
use crate::io::Tracks;
use crate::problem::{Observation, Problem};

/// What the initial values discarded (method.md §8, Appendix A).
#[derive(Clone, Debug, Default, serde::Serialize, PartialEq)]
pub struct InitReport {
    /// How f was chosen from the decomposed K.
    pub focal_rule: String,
    /// Largest |skew| of K (pixels) over the frames, which the model drops.
    pub max_abs_skew_px: f64,
    /// Range of fy/fx over the frames; the model has aspect ratio 1.
    pub aspect_min: f64,
    pub aspect_max: f64,
    /// Tracks seen in fewer than two frames, skipped.
    pub skipped_single_view_tracks: usize,
    /// Tracks whose rays do not determine a point (parallel), skipped.
    pub skipped_untriangulable: usize,
    /// Triangulated points behind a camera that sees them, skipped.
    pub skipped_points_behind: usize,
    /// The input put the points behind the cameras; the mirror image
    /// X ↦ −X, t ↦ −t is reconstructed instead (it projects identically).
    pub mirrored: bool,
}

/// A VGG sequence turned into a problem with Appendix A/B initial values.
#[derive(Clone, Debug)]
pub struct Sequence {
    pub problem: Problem<KanataniCamera>,
    pub report: InitReport,
    /// Per problem point, the tracks-file row (0-based) it came from.
    pub track_rows: Vec<usize>,
    /// Per problem point, the tracks-file line it came from.
    pub track_lines: Vec<usize>,
    /// Warnings for the user, one line each.
    pub warnings: Vec<String>,
}

/// Builds the initial problem: each P decomposed (Appendix A) into the
/// paper's camera with f = (fx + fy)/2, and each track triangulated
/// (Appendix B) with the model's projection matrices. Tracks seen in fewer
/// than two frames, and points that triangulate behind a camera that sees
/// them or not at all, are skipped with a warning and counted in the report.
pub fn from_vgg(tracks: &Tracks, projections: &[[[f64; 4]; 3]], f0: f64) -> Result<Sequence> {
    if projections.len() != tracks.num_frames {
        return Err(Error::InvalidProblem(format!(
            "the tracks have {} frames but there are {} projection matrices",
            tracks.num_frames,
            projections.len()
        )));
    }
    let mut cameras = Vec::with_capacity(projections.len());
    let mut report = InitReport {
        focal_rule: "f = (fx + fy)/2 of the decomposed K; u0, v0 from K; skew dropped".into(),
        aspect_min: f64::INFINITY,
        aspect_max: f64::NEG_INFINITY,
        ..Default::default()
    };
    for (frame, p) in projections.iter().enumerate() {
        let d = decompose(p).map_err(|reason| Error::Projection { frame, reason })?;
        report.max_abs_skew_px = report.max_abs_skew_px.max(d.skew().abs());
        let aspect = d.fy() / d.fx();
        report.aspect_min = report.aspect_min.min(aspect);
        report.aspect_max = report.aspect_max.max(aspect);
        cameras.push(d.camera());
    }
    let model_p: Vec<_> = cameras.iter().map(|c| c.projection_matrix(f0)).collect();
    // Triangulate every track seen twice (Appendix B).
    let mut candidates: Vec<(usize, [f64; 3])> = Vec::new();
    let mut views = Vec::new();
    let mut pv = Vec::new();
    for (row, track) in tracks.rows().enumerate() {
        views.clear();
        views.extend(track.enumerate().filter_map(|(k, xy)| xy.map(|xy| (k, xy))));
        if views.len() < 2 {
            report.skipped_single_view_tracks += 1;
            continue;
        }
        pv.clear();
        pv.extend(views.iter().map(|&(k, xy)| (model_p[k], xy)));
        match triangulate(&pv, f0) {
            Some(x) => candidates.push((row, x)),
            None => report.skipped_untriangulable += 1,
        }
    }
    // A projection matrix fixes the image only up to sign, so a metric
    // reconstruction may come out mirrored: det Q > 0 and every point at
    // negative depth (the Oxford dinosaur is such a case). Its mirror image
    // X ↦ −X, t ↦ −t (R unchanged) projects identically and has the points
    // in front, so lieba reconstructs that one. The cost is the same
    // function of the parameters up to the reflection, so the LM iterates
    // are the paper's (its normalised problem is this one reflected through
    // the origin).
    let (mut front, mut back) = (0usize, 0usize);
    for &(row, x) in &candidates {
        for (k, xy) in tracks.row(row).enumerate() {
            if xy.is_some() {
                if cameras[k].to_camera(&x)[2] > 0.0 {
                    front += 1;
                } else {
                    back += 1;
                }
            }
        }
    }
    if back > front {
        report.mirrored = true;
        for c in &mut cameras {
            c.t = [-c.t[0], -c.t[1], -c.t[2]];
        }
        for (_, x) in &mut candidates {
            *x = [-x[0], -x[1], -x[2]];
        }
    }
    let mut points = Vec::new();
    let mut observations = Vec::new();
    let mut track_rows = Vec::new();
    let mut track_lines = Vec::new();
    let mut warnings = Vec::new();
    let mut behind_examples = Vec::new();
    if report.mirrored {
        warnings.push(
            "the projection matrices put the points behind the cameras: reconstructing the \
             mirror image X -> -X, which projects identically (outputs are in that frame)"
                .to_string(),
        );
    }
    for (row, x) in candidates {
        let track = tracks.row(row);
        if track
            .clone()
            .enumerate()
            .any(|(k, xy)| xy.is_some() && cameras[k].project(&x).is_none())
        {
            report.skipped_points_behind += 1;
            if behind_examples.len() < 5 {
                behind_examples.push(tracks.lines[row]);
            }
            continue;
        }
        let id = points.len() as u32;
        points.push(x);
        track_rows.push(row);
        track_lines.push(tracks.lines[row]);
        for (k, xy) in track.enumerate() {
            if let Some(xy) = xy {
                observations.push(Observation {
                    camera: k as u32,
                    point: id,
                    xy,
                });
            }
        }
    }
    if report.skipped_untriangulable > 0 {
        warnings.push(format!(
            "skipped {} tracks whose rays do not determine a point",
            report.skipped_untriangulable
        ));
    }
    if report.skipped_single_view_tracks > 0 {
        warnings.push(format!(
            "skipped {} tracks seen in fewer than two frames",
            report.skipped_single_view_tracks
        ));
    }
    if report.skipped_points_behind > 0 {
        warnings.push(format!(
            "skipped {} tracks that triangulate behind a camera that sees them (lines {:?}{})",
            report.skipped_points_behind,
            behind_examples,
            if report.skipped_points_behind > behind_examples.len() {
                ", …"
            } else {
                ""
            }
        ));
    }
    if points.is_empty() {
        return Err(Error::InvalidProblem(
            "no track is seen in two frames: nothing to reconstruct".into(),
        ));
    }
    let mut problem = Problem::new(cameras, points, observations)?;
    // Frames that no kept track sees have nothing to adjust: held constant.
    let mut seen = vec![false; problem.num_cameras()];
    for o in problem.observations() {
        seen[o.camera as usize] = true;
    }
    let unseen: Vec<usize> = (0..seen.len()).filter(|&k| !seen[k]).collect();
    if !unseen.is_empty() {
        for &k in &unseen {
            for param in 0..KanataniCamera::DIM {
                problem.fix(k, param)?;
            }
        }
        warnings.push(format!(
            "frames {:?} are seen by no track: their cameras are held constant",
            unseen.iter().map(|k| k + 1).collect::<Vec<_>>()
        ));
    }
    Ok(Sequence {
        problem,
        report,
        track_rows,
        track_lines,
        warnings,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::error::ProjectionFailure;
    use crate::so3;

    /// Two cameras on the x axis looking along +z; a track of a point at
    /// z = −5 projects to valid pixels (the formula does not care) but
    /// triangulates behind both: skipped and counted, not reconstructed.
    #[test]
    fn points_behind_the_cameras_are_skipped_and_counted() {
        let f0 = 600.0;
        let cams: Vec<KanataniCamera> = [-1.0, 1.0]
            .iter()
            .map(|&x| KanataniCamera {
                f: 600.0,
                u0: 300.0,
                v0: 300.0,
                t: [x, 0.0, 0.0],
                r: so3::IDENTITY,
            })
            .collect();
        let project = |c: &KanataniCamera, x: [f64; 3]| {
            let a = c.to_camera(&x);
            [c.f * a[0] / a[2] + c.u0, c.f * a[1] / a[2] + c.v0]
        };
        let pts = [
            [0.1, 0.2, 5.0],
            [0.3, -0.1, 6.0],
            [0.0, 0.1, 5.5],
            [0.2, 0.2, -5.0],
        ];
        let rows: Vec<Vec<_>> = pts
            .iter()
            .map(|&x| cams.iter().map(|c| Some(project(c, x))).collect())
            .collect();
        let tracks = Tracks::new(2, &rows, vec![1, 2, 3, 4]);
        let ps: Vec<_> = cams.iter().map(|c| c.projection_matrix(1.0)).collect();
        let seq = from_vgg(&tracks, &ps, f0).unwrap();
        assert_eq!(seq.report.skipped_points_behind, 1);
        assert!(!seq.report.mirrored);
        assert_eq!(seq.track_lines, vec![1, 2, 3]);
        assert!(seq
            .warnings
            .iter()
            .any(|w| w.contains("behind a camera") && w.contains("[4]")));
        for (got, want) in seq.problem.points.iter().zip(&pts) {
            for i in 0..3 {
                assert!((got[i] - want[i]).abs() < 1e-9);
            }
        }
    }

    #[test]
    fn a_bad_projection_names_its_frame_and_why() {
        let tracks = Tracks::new(3, &[vec![Some([1.0, 2.0]); 3]], vec![1]);
        let good = KanataniCamera {
            f: 600.0,
            u0: 300.0,
            v0: 300.0,
            t: [0.0; 3],
            r: so3::IDENTITY,
        }
        .projection_matrix(1.0);
        let mut bad = good;
        bad[2] = [0.0, 0.0, 0.0, 1.0];
        match from_vgg(&tracks, &[good, good, bad], 600.0) {
            Err(e @ Error::Projection { frame: 2, .. }) => {
                assert!(matches!(
                    e,
                    Error::Projection {
                        reason: ProjectionFailure::Singular { .. },
                        ..
                    }
                ));
                assert_eq!(
                    e.to_string(),
                    "invalid problem: projection matrix of frame 3: the left 3×3 part of the \
                     projection matrix is singular (det 0.000e0)"
                );
            }
            other => panic!("{:?}", other.map(|_| ())),
        }
        match from_vgg(&tracks, &[[[0.0; 4]; 3], good, good], 600.0) {
            Err(e) => assert_eq!(
                e.to_string(),
                "invalid problem: projection matrix of frame 1: the projection matrix is zero"
            ),
            Ok(_) => panic!("a zero projection matrix was accepted"),
        }
    }
}
