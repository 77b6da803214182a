//! Writing a refined reconstruction of the paper's camera model to a
//! directory. Every file is written to a temporary name and renamed.
//!
//! * `cameras.txt` — one line per frame: `frame f u0 v0 tx ty tz r11 r12 r13
//!   r21 r22 r23 r31 r32 r33` (t the optical centre, R row-major with the
//!   camera axes as columns, world frame).
//! * `projections.txt` — the 3×4 matrices K Rᵀ[I | −t] with K₃₃ = 1, stacked
//!   (3 lines per frame), the format `--projections` reads.
//! * `points.txt` — one line per point: `track X Y Z`, track the 0-based row
//!   of the tracks file.
//! * `points.ply` — the points as an ASCII PLY cloud.

use super::atomic;
use crate::camera::KanataniCamera;
use crate::error::Result;
use crate::problem::Problem;
use std::fmt::Write;
use std::path::Path;

/// Writes cameras, projection matrices and points (text and PLY) to `dir`,
/// creating it if needed. `track_rows[α]` labels point α.
pub fn write_reconstruction(
    dir: &Path,
    problem: &Problem<KanataniCamera>,
    track_rows: &[usize],
) -> Result<()> {
    let mut cams = String::from(
        "# lieba cameras: frame f u0 v0 tx ty tz r11 r12 r13 r21 r22 r23 r31 r32 r33\n\
         # t = optical centre, R columns = camera axes, world frame; x = f*(r1.d)/(r3.d)+u0, d = X-t\n",
    );
    let mut proj =
        String::from("# lieba projection matrices K R^T [I | -t], K33 = 1, 3 rows per frame\n");
    for (k, c) in problem.cameras.iter().enumerate() {
        let _ = write!(cams, "{} {:e} {:e} {:e}", k + 1, c.f, c.u0, c.v0);
        for v in c.t {
            let _ = write!(cams, " {v:e}");
        }
        for row in &c.r {
            for v in row {
                let _ = write!(cams, " {v:e}");
            }
        }
        cams.push('\n');
        for row in c.projection_matrix(1.0) {
            let _ = writeln!(proj, "{:e} {:e} {:e} {:e}", row[0], row[1], row[2], row[3]);
        }
    }
    let mut pts =
        String::from("# lieba points: track X Y Z (track = 0-based row of the tracks file)\n");
    for (a, x) in problem.points.iter().enumerate() {
        let row = track_rows.get(a).copied().unwrap_or(a);
        let _ = writeln!(pts, "{row} {:e} {:e} {:e}", x[0], x[1], x[2]);
    }
    let ply = format_ply(&problem.points, None, "lieba refined points");
    // The four files as one unit (io/unit.rs).
    super::unit::write_dir(dir, |d| {
        atomic::write(&d.join("cameras.txt"), cams.as_bytes())?;
        atomic::write(&d.join("projections.txt"), proj.as_bytes())?;
        atomic::write(&d.join("points.txt"), pts.as_bytes())?;
        atomic::write(&d.join("points.ply"), ply.as_bytes())
    })?;
    Ok(())
}

/// An ASCII PLY cloud of `points`, with a colour per point when given.
pub(crate) fn format_ply(
    points: &[[f64; 3]],
    colours: Option<&[[u8; 3]]>,
    comment: &str,
) -> String {
    let mut ply = format!(
        "ply\nformat ascii 1.0\ncomment {comment}\nelement vertex {}\n\
         property double x\nproperty double y\nproperty double z\n",
        points.len()
    );
    if colours.is_some() {
        ply.push_str("property uchar red\nproperty uchar green\nproperty uchar blue\n");
    }
    ply.push_str("end_header\n");
    for (a, x) in points.iter().enumerate() {
        let _ = write!(ply, "{:e} {:e} {:e}", x[0], x[1], x[2]);
        if let Some(c) = colours.and_then(|c| c.get(a)) {
            let _ = write!(ply, " {} {} {}", c[0], c[1], c[2]);
        }
        ply.push('\n');
    }
    ply
}
