//! The "Bundle Adjustment in the Large" text format (Agarwal, Snavely,
//! Seitz, Szeliski, ECCV 2010):
//!
//! ```text
//!     num_cameras num_points num_observations
//!     cam_idx point_idx x y                  (num_observations lines)
//!     r1 r2 r3 t1 t2 t3 f k1 k2              (per camera, 9 numbers)
//!     X Y Z                                  (per point, 3 numbers)
//! ```
//!
//! The official files put one parameter per line; any whitespace layout of
//! the parameter block is accepted. Blank lines and `#` comment lines are
//! skipped everywhere, as in the other readers.
//!
//! Points behind a camera. A BAL camera looks down −z: P = R X + t must
//! have P.z < 0 for the projection to be defined. The official files do
//! contain such observations (problem-49-7776-pre of ladybug has 31, all of
//! 10 points that lie behind every camera observing them; dubrovnik
//! problem-16-22106-pre has none), so they are not an error: the reader
//! skips those observations, drops the points they leave with no
//! observation (and points the file never observes, which the Schur
//! complement could not invert), renumbers the remaining points in file
//! order, and says so in the returned warnings (the solver needs every
//! point in front of the cameras that observe it). Points seen from one
//! camera only (a depth that no observation fixes) are dropped with their
//! observations and a warning, as a COLMAP model's are (by every use of
//! the reader: a conversion to COLMAP drops them too), unless no point is
//! seen by two cameras (then the file is kept as read, for conversion, and
//! a solve refuses it naming the point). Note that the published initial costs of
//! ladybug (8.5091e5) include the skipped observations; after skipping, the
//! initial cost is 8.5080e5.

use super::text::{agree, count, truncate};
use super::{atomic, text};
use crate::camera::BalCamera;
use crate::error::{Error, Location, Result};
use crate::problem::{Observation, Problem};
use std::fmt::Write;
use std::path::Path;

/// An observation line is at least "0 0 1 2\n".
const MIN_OBSERVATION_BYTES: u64 = 8;
/// A parameter is at least one character and a separator.
const MIN_PARAMETER_BYTES: u64 = 2;
/// How many skipped observations a warning lists.
const MAX_EXAMPLES: usize = 5;
/// The names of a camera's 9 numbers, in file order.
const CAMERA_PARAM_NAMES: [&str; 9] = ["r1", "r2", "r3", "t1", "t2", "t3", "f", "k1", "k2"];

/// Reads a BAL file. Besides the problem, returns warnings for the user,
/// one line each (observations skipped because their point is behind the
/// camera, points dropped for want of observations); see the module
/// documentation.
pub fn read_bal(path: &Path) -> Result<(Problem<BalCamera>, Vec<String>)> {
    let file = std::fs::File::open(path).map_err(|e| Error::io(path, e))?;
    let len = file.metadata().map_err(|e| Error::io(path, e))?.len();
    read_bal_from(path, std::io::BufReader::with_capacity(1 << 20, file), len)
}

/// Parses BAL text; `path` names it in errors. Returns the problem and
/// warnings as [`read_bal`].
pub fn parse_bal(path: &Path, content: &str) -> Result<(Problem<BalCamera>, Vec<String>)> {
    read_bal_from(path, content.as_bytes(), content.len() as u64)
}

/// Reads BAL text from `reader`, streaming: line by line, so that a large
/// file is never held whole beside the problem it describes (peak memory
/// is the problem plus its parameter block, not the text). `len` is the
/// input's size in bytes, which bounds the header's counts before anything
/// is allocated for them; `path` names the input in errors.
pub fn read_bal_from(
    path: &Path,
    reader: impl std::io::BufRead,
    len: u64,
) -> Result<(Problem<BalCamera>, Vec<String>)> {
    read_bal_part(path, reader, len, None).map(|(problem, warnings, _)| (problem, warnings))
}

/// What a pass over a BAL file's observation lines tells a distributed
/// solve before any shard reads its part ([`scan_bal`]).
pub struct BalScan {
    pub num_cameras: usize,
    /// Observation lines per point.
    pub observations_per_point: Vec<u32>,
    /// Per point, the lowest camera index of its observation lines
    /// (`u32::MAX` when no line names it).
    pub first_camera: Vec<u32>,
}

/// Reads only the header and the observation lines of a BAL file (checking
/// them as [`read_bal`] does), streaming, keeping 8 bytes per point.
pub fn scan_bal(path: &Path) -> Result<BalScan> {
    let file = std::fs::File::open(path).map_err(|e| Error::io(path, e))?;
    let len = file.metadata().map_err(|e| Error::io(path, e))?.len();
    let reader = std::io::BufReader::with_capacity(1 << 20, file);
    let mut lines = text::DataLines::new(path, reader);
    let (header_line, [nc, np, no], _) = read_header(path, &mut lines, len)?;
    let mut scan = BalScan {
        num_cameras: nc,
        observations_per_point: vec![0; np],
        first_camera: vec![u32::MAX; np],
    };
    let mut last = header_line;
    for k in 0..no {
        let Some((line_no, line)) = lines.next()? else {
            return Err(Error::parse(
                path,
                Location::Line(last),
                format!(
                    "the file ends after {k} of the {no} observation lines the header declares"
                ),
            ));
        };
        let o = parse_observation(path, line_no, line, k, no, nc, np)?;
        let n = &mut scan.observations_per_point[o.point as usize];
        *n = n.saturating_add(1);
        let first = &mut scan.first_camera[o.point as usize];
        *first = (*first).min(o.camera);
        last = line_no;
    }
    Ok(scan)
}

/// As [`read_bal_from`], keeping only the points `keep` marks (by their
/// index in the file; all when `None`) and their observations: a shard of
/// a distributed solve reads its part so. Also returns, per point of the
/// problem, its index in the file (empty when `keep` is `None`).
pub fn read_bal_part(
    path: &Path,
    reader: impl std::io::BufRead,
    len: u64,
    keep: Option<&[bool]>,
) -> Result<(Problem<BalCamera>, Vec<String>, Vec<u32>)> {
    let at = |line: usize, message: String| Error::parse(path, Location::Line(line), message);
    let mut lines = text::DataLines::new(path, reader);
    let (header_line, [nc, np, no], num_params) = read_header(path, &mut lines, len)?;

    let mut observations = Vec::with_capacity(no);
    // Line numbers only for the warnings, 4 bytes each (files of more
    // than 2³² lines would be numbered modulo that; none is near).
    let mut obs_lines: Vec<u32> = Vec::with_capacity(no);
    let mut last = header_line;
    for k in 0..no {
        let Some((line_no, line)) = lines.next()? else {
            return Err(at(
                last,
                format!(
                    "the file ends after {k} of the {no} observation lines the header declares"
                ),
            ));
        };
        let o = parse_observation(path, line_no, line, k, no, nc, np)?;
        if keep.is_none_or(|keep| keep.get(o.point as usize) == Some(&true)) {
            observations.push(o);
            obs_lines.push(line_no as u32);
        }
        last = line_no;
    }
    // The file index of each point kept, in file order; the observations
    // renumbered to them.
    let file_index: Vec<u32> = match keep {
        Some(keep) => (0..np as u32)
            .filter(|&p| keep.get(p as usize) == Some(&true))
            .collect(),
        None => Vec::new(),
    };
    if keep.is_some() {
        let mut local = vec![u32::MAX; np];
        for (l, &p) in file_index.iter().enumerate() {
            local[p as usize] = l as u32;
        }
        for o in &mut observations {
            o.point = local[o.point as usize];
        }
    }
    let kept_point = |n: usize| match keep {
        Some(keep) if n >= 9 * nc => keep.get((n - 9 * nc) / 3) == Some(&true),
        _ => true,
    };
    let mut n = 0usize;

    let stored = match keep {
        Some(_) => 9 * nc + 3 * file_index.len(),
        None => num_params,
    };
    let mut params = Vec::with_capacity(stored);
    // The line of each camera's and each kept point's first number, for
    // errors that name them (`InputNames`).
    let mut camera_lines: Vec<u32> = Vec::with_capacity(nc);
    let mut point_lines: Vec<u32> = Vec::with_capacity(stored.saturating_sub(9 * nc) / 3);
    while let Some((line_no, line)) = lines.next()? {
        for token in line.split_whitespace() {
            if n == num_params {
                return Err(at(
                    line_no,
                    format!(
                        "extra token '{}' after the {num_params} camera and point parameters \
                         ({nc} cameras × 9 + {np} points × 3)",
                        truncate(token)
                    ),
                ));
            }
            let what = || describe_param(n, nc);
            let v: f64 = token.parse().map_err(|_| {
                at(
                    line_no,
                    format!("{} '{}' is not a number", what(), truncate(token)),
                )
            })?;
            if !v.is_finite() {
                return Err(at(
                    line_no,
                    format!("{} is {}, not a finite number", what(), truncate(token)),
                ));
            }
            if n < 9 * nc && n % 9 == 0 {
                camera_lines.push(line_no as u32);
            }
            if kept_point(n) {
                if n >= 9 * nc && (n - 9 * nc) % 3 == 0 {
                    point_lines.push(line_no as u32);
                }
                params.push(v);
            }
            n += 1;
            // A BAL camera's f (its 7th number) is a focal length in pixels.
            if n <= 9 * nc && n % 9 == 7 && !(v > 0.0) {
                return Err(at(
                    line_no,
                    format!(
                        "camera {} f = {}: a focal length must be positive",
                        n / 9,
                        truncate(token)
                    ),
                ));
            }
            // The rotation exp([r]×) needs |r|² finite (else NaN).
            if n <= 9 * nc && n % 9 == 3 {
                let r = &params[n - 3..];
                if !(r[0] * r[0] + r[1] * r[1] + r[2] * r[2]).is_finite() {
                    return Err(at(
                        line_no,
                        format!(
                            "camera {} r1 r2 r3 = ({:e}, {:e}, {:e}): an angle-axis vector \
                             this long has no rotation matrix in f64",
                            n / 9,
                            r[0],
                            r[1],
                            r[2]
                        ),
                    ));
                }
            }
        }
        last = line_no;
    }
    if n < num_params {
        return Err(at(
            last,
            format!(
                "the file ends after {n} of the {num_params} camera and point parameters \
                 ({nc} cameras × 9 + {np} points × 3)"
            ),
        ));
    }

    let (cam_params, point_params) = params.split_at(9 * nc);
    let cameras: Vec<BalCamera> = cam_params
        .chunks_exact(9)
        .map(|c| {
            let mut p = [0.0; 9];
            p.copy_from_slice(c);
            BalCamera::from_params(&p)
        })
        .collect();
    let points: Vec<[f64; 3]> = point_params
        .chunks_exact(3)
        .map(|x| [x[0], x[1], x[2]])
        .collect();
    let (mut problem, warnings, remaining) = drop_unprojectable(
        path,
        cameras,
        points,
        observations,
        &obs_lines,
        keep.is_some(),
    )?;
    // Per problem point: its index among those read, then in the file.
    let read: Vec<u32> = match remaining {
        Some(r) => r,
        None => (0..problem.num_points() as u32).collect(),
    };
    let in_file = |l: u32| match keep {
        Some(_) => file_index[l as usize],
        None => l,
    };
    problem.set_input_names(crate::problem::InputNames {
        file: path.to_path_buf(),
        camera_word: "camera",
        point_word: "point",
        camera_ids: Vec::new(),
        point_ids: read.iter().map(|&l| in_file(l) as u64).collect(),
        camera_lines,
        point_lines: read.iter().map(|&l| point_lines[l as usize]).collect(),
    });
    let file_index = match keep {
        Some(_) => read.iter().map(|&l| file_index[l as usize]).collect(),
        None => file_index,
    };
    Ok((problem, warnings, file_index))
}

/// Skips the observations whose point is behind the camera, drops the
/// points left without observations (renumbering the rest in order), and
/// builds the problem.
fn drop_unprojectable(
    path: &Path,
    cameras: Vec<BalCamera>,
    points: Vec<[f64; 3]>,
    observations: Vec<Observation>,
    obs_lines: &[u32],
    part: bool,
) -> Result<(Problem<BalCamera>, Vec<String>, Option<Vec<u32>>)> {
    let (nc, np, no) = (cameras.len(), points.len(), observations.len());
    let mut warnings = Vec::new();
    let mut skipped = Vec::new();
    let mut seen = vec![false; np];
    let mut seen_any = vec![false; np];
    // The first camera that sees each point from the front, and whether a
    // second one does: a point seen from one camera only has a depth that
    // no observation fixes. It is dropped with its observations, as a
    // COLMAP model's are (COLMAP refuses a track of one image).
    let mut first_camera = vec![u32::MAX; np];
    let mut two_views = vec![false; np];
    let behind = |o: &Observation| {
        let c = &cameras[o.camera as usize];
        let x = &points[o.point as usize];
        let z = c.r[2][0] * x[0] + c.r[2][1] * x[1] + c.r[2][2] * x[2] + c.t[2];
        // A NaN (from overflowing products) counts as behind.
        z.is_nan() || z >= 0.0
    };
    for (o, &line) in observations.iter().zip(obs_lines) {
        seen_any[o.point as usize] = true;
        if behind(o) {
            skipped.push((o.point, o.camera, line));
        } else {
            let p = o.point as usize;
            seen[p] = true;
            match first_camera[p] {
                u32::MAX => first_camera[p] = o.camera,
                c if c != o.camera => two_views[p] = true,
                _ => {}
            }
        }
    }
    // Dropped only where points seen twice remain: a file of single views
    // alone (dubrovnik-1-1) is kept as read, for conversion, and its solve
    // is refused by name. A shard's part always drops them, as the whole
    // file's read would (a part of single views has nothing to adjust).
    let single: Vec<usize> = if part || two_views.iter().any(|&t| t) {
        (0..np).filter(|&p| seen[p] && !two_views[p]).collect()
    } else {
        two_views.iter_mut().for_each(|t| *t = true);
        Vec::new()
    };
    single.iter().for_each(|&p| seen[p] = false);
    // Filtered in place: no second copy of the observations; the single
    // views' observations counted on the way.
    let mut single_observations = 0;
    let mut kept = observations;
    kept.retain(|o| {
        let front = !behind(o);
        if front && !two_views[o.point as usize] {
            single_observations += 1;
        }
        front && two_views[o.point as usize]
    });
    if !skipped.is_empty() {
        let list: Vec<String> = skipped
            .iter()
            .take(MAX_EXAMPLES)
            .map(|(p, c, l)| format!("point {p} camera {c} (line {l})"))
            .collect();
        warnings.push(format!(
            "skipped {} of the {no} observations: the point is behind the camera \
             (P = R X + t has P.z >= 0; a BAL camera looks down -z): {}{}",
            skipped.len(),
            list.join(", "),
            if skipped.len() > MAX_EXAMPLES {
                ", …"
            } else {
                ""
            }
        ));
    }
    let behind_only = (0..np)
        .filter(|&p| seen_any[p] && first_camera[p] == u32::MAX)
        .count();
    let never = (0..np).filter(|&p| !seen_any[p]).count();
    if kept.is_empty() {
        return Err(Error::parse(
            path,
            Location::File,
            if single.is_empty() {
                "every observation has its point behind the camera: nothing to adjust"
            } else {
                "every point is behind its cameras or seen from one camera only: nothing to adjust"
            },
        ));
    }
    let (points, kept, old_index) = if behind_only + never + single.len() > 0 {
        let mut new_index = vec![u32::MAX; np];
        let left = np - behind_only - never - single.len();
        let mut remaining = Vec::with_capacity(left);
        let mut old_index = Vec::with_capacity(left);
        for (p, x) in points.iter().enumerate() {
            if seen[p] {
                new_index[p] = remaining.len() as u32;
                remaining.push(*x);
                old_index.push(p as u32);
            }
        }
        let mut parts = Vec::new();
        if behind_only > 0 {
            parts.push(format!("{behind_only} seen only from behind their cameras"));
        }
        if never > 0 {
            parts.push(format!("{never} that no observation line mentions"));
        }
        if !single.is_empty() {
            parts.push(format!(
                "{} seen from one camera only, with {}: a depth that no observation \
                 fixes, as COLMAP refuses such tracks: {}{}",
                single.len(),
                count(single_observations, "observation", "observations"),
                single
                    .iter()
                    .take(MAX_EXAMPLES)
                    .map(|p| format!("point {p}"))
                    .collect::<Vec<_>>()
                    .join(", "),
                if single.len() > MAX_EXAMPLES {
                    ", …"
                } else {
                    ""
                }
            ));
        }
        warnings.push(format!(
            "dropped {} of the {} ({}); the remaining {} {} file order, renumbered from 0",
            behind_only + never + single.len(),
            count(np, "point", "points"),
            parts.join(", "),
            remaining.len(),
            agree(remaining.len(), "keeps its", "keep their")
        ));
        let kept = kept
            .into_iter()
            .map(|o| Observation {
                point: new_index[o.point as usize],
                ..o
            })
            .collect();
        (remaining, kept, Some(old_index))
    } else {
        (points, kept, None)
    };
    let mut observed = vec![false; nc];
    for o in &kept {
        observed[o.camera as usize] = true;
    }
    let unobserved: Vec<usize> = (0..nc).filter(|&c| !observed[c]).collect();
    // A part sees only some cameras: the whole problem's are counted by
    // the distributed solve.
    if !unobserved.is_empty() && !part {
        warnings.push(format!(
            "{} of the {} {} no point: {:?}{}",
            unobserved.len(),
            count(nc, "camera", "cameras"),
            agree(unobserved.len(), "observes", "observe"),
            &unobserved[..unobserved.len().min(MAX_EXAMPLES)],
            if unobserved.len() > MAX_EXAMPLES {
                " …"
            } else {
                ""
            }
        ));
    }
    let problem = Problem::new(cameras, points, kept)?;
    Ok((problem, warnings, old_index))
}

/// Reads the header line: returns its line number, the counts (cameras,
/// points, observations) and the number of parameters. The counts are
/// bounded by the input's length `len`, so they fit in usize and
/// capacities sized by them are at most a fraction of the input's size.
fn read_header<R: std::io::BufRead>(
    path: &Path,
    lines: &mut text::DataLines<R>,
    len: u64,
) -> Result<(usize, [usize; 3], usize)> {
    let Some((header_line, header)) = lines.next()? else {
        return Err(Error::parse(
            path,
            Location::File,
            "empty file: expected the header 'num_cameras num_points num_observations'",
        ));
    };
    let [nc, np, no] = parse_header(path, header_line, header)?;
    let num_params = check_size(path, header_line, [nc, np, no], len)?;
    Ok((
        header_line,
        [nc as usize, np as usize, no as usize],
        num_params,
    ))
}

/// The header: exactly 3 non-negative integers, none zero, cameras and
/// points few enough for 32-bit indices.
fn parse_header(path: &Path, line_no: usize, line: &str) -> Result<[u64; 3]> {
    let at = |message: String| Error::parse(path, Location::Line(line_no), message);
    const NAMES: [&str; 3] = ["num_cameras", "num_points", "num_observations"];
    let fields: Vec<&str> = line.split_whitespace().take(4).collect();
    if fields.len() != 3 {
        return Err(at(format!(
            "{} in the header: expected 3, 'num_cameras num_points num_observations'",
            if fields.len() > 3 {
                "more than 3 fields".to_string()
            } else {
                count(fields.len(), "field", "fields")
            }
        )));
    }
    let mut counts = [0u64; 3];
    for (k, field) in fields.iter().enumerate() {
        counts[k] = field.parse().map_err(|_| {
            at(format!(
                "header field {} ({}) '{}' is not a non-negative integer",
                k + 1,
                NAMES[k],
                truncate(field)
            ))
        })?;
        if counts[k] == 0 {
            return Err(at(format!(
                "the header declares 0 {}: a BAL problem needs at least one camera, point and \
                 observation",
                &NAMES[k][4..]
            )));
        }
    }
    Ok(counts)
}

/// Checks the counts against the file's length before anything is
/// allocated for them; returns the number of parameters, 9·nc + 3·np.
fn check_size(path: &Path, line_no: usize, [nc, np, no]: [u64; 3], len: u64) -> Result<usize> {
    let at = |message: String| Error::parse(path, Location::Line(line_no), message);
    let overflow = || {
        at(format!(
            "header counts {nc} {np} {no} are too large to describe a file"
        ))
    };
    let num_params = nc
        .checked_mul(9)
        .and_then(|a| np.checked_mul(3).and_then(|b| a.checked_add(b)))
        .ok_or_else(overflow)?;
    // The last parameter needs no separator after it.
    let need = no
        .checked_mul(MIN_OBSERVATION_BYTES)
        .and_then(|a| {
            num_params
                .checked_mul(MIN_PARAMETER_BYTES)
                .and_then(|b| a.checked_add(b - 1))
        })
        .ok_or_else(overflow)?;
    if need > len {
        let n = |v: u64| usize::try_from(v).unwrap_or(usize::MAX);
        return Err(at(format!(
            "header claims {} but the file has only {} (with {} and {} it needs at least \
             {need})",
            count(n(no), "observation", "observations"),
            count(usize::try_from(len).unwrap_or(usize::MAX), "byte", "bytes"),
            count(n(nc), "camera", "cameras"),
            count(n(np), "point", "points")
        )));
    }
    for (count, what) in [(nc, "cameras"), (np, "points")] {
        if count > u32::MAX as u64 {
            return Err(at(format!(
                "{count} {what}: at most {} are supported",
                u32::MAX
            )));
        }
    }
    // need ≤ len, so num_params < len fits in usize.
    Ok(num_params as usize)
}

/// One observation line, `cam_idx point_idx x y`.
fn parse_observation(
    path: &Path,
    line_no: usize,
    line: &str,
    k: usize,
    no: usize,
    nc: usize,
    np: usize,
) -> Result<Observation> {
    let at = |message: String| Error::parse(path, Location::Line(line_no), message);
    let mut fields = [""; 4];
    let mut n = 0;
    for field in line.split_whitespace() {
        if n < 4 {
            fields[n] = field;
        }
        n += 1;
    }
    if n != 4 {
        return Err(at(format!(
            "{n} field{} where observation {} of the {no} the header declares should be \
             'cam_idx point_idx x y'",
            if n == 1 { "" } else { "s" },
            k + 1
        )));
    }
    let camera = parse_index(path, line_no, fields[0], "camera", nc)?;
    let point = parse_index(path, line_no, fields[1], "point", np)?;
    let mut xy = [0.0f64; 2];
    for (i, name) in ["x", "y"].iter().enumerate() {
        let field = fields[2 + i];
        xy[i] = field
            .parse()
            .map_err(|_| at(format!("{name} '{}' is not a number", truncate(field))))?;
        if !xy[i].is_finite() {
            return Err(at(format!(
                "{name} is {}, not a finite number",
                truncate(field)
            )));
        }
    }
    Ok(Observation { camera, point, xy })
}

/// An index below `count` (≤ 2³² − 1, checked with the header), on line
/// `line_no`.
fn parse_index(path: &Path, line_no: usize, field: &str, what: &str, count: usize) -> Result<u32> {
    let at = |message: String| Error::parse(path, Location::Line(line_no), message);
    match field.parse::<u64>() {
        Ok(i) if i < count as u64 => Ok(i as u32),
        Ok(i) => Err(at(format!(
            "{what} index {i} out of range: the header declares {count} {what}s (0 to {})",
            count - 1
        ))),
        Err(_) if field.parse::<i64>().is_ok() => {
            Err(at(format!("{what} index {field} is negative")))
        }
        Err(_) => Err(at(format!(
            "{what} index '{}' is not a non-negative integer",
            truncate(field)
        ))),
    }
}

/// "camera 2 f" or "point 5 Y" for the parameter at `index`.
fn describe_param(index: usize, nc: usize) -> String {
    if index < 9 * nc {
        format!("camera {} {}", index / 9, CAMERA_PARAM_NAMES[index % 9])
    } else {
        let i = index - 9 * nc;
        format!("point {} {}", i / 3, ["X", "Y", "Z"][i % 3])
    }
}

/// Writes a problem in BAL format, atomically (a temporary name, then a
/// rename), one parameter per line as the official files. Numbers are
/// written in Rust's shortest round-trip form (`{:e}`), so reading the file
/// back gives the same f64s; the rotation goes through its angle-axis
/// vector and back, which may move the matrix by an ulp or so. Observations
/// are in the problem's order (by point, then camera).
pub fn write_bal(path: &Path, problem: &Problem<BalCamera>) -> Result<()> {
    if problem.num_cameras() == 0 || problem.num_points() == 0 || problem.num_observations() == 0 {
        return Err(Error::InvalidProblem(format!(
            "cannot write {} as BAL: the problem has {}, {} and {}, and a BAL file needs at \
             least one of each",
            path.display(),
            count(problem.num_cameras(), "camera", "cameras"),
            count(problem.num_points(), "point", "points"),
            count(problem.num_observations(), "observation", "observations")
        )));
    }
    atomic::write(path, format_bal(problem).as_bytes())
}

fn format_bal(problem: &Problem<BalCamera>) -> String {
    let mut out = String::with_capacity(
        48 * problem.num_observations()
            + 24 * (9 * problem.num_cameras() + 3 * problem.num_points()),
    );
    let _ = writeln!(
        out,
        "{} {} {}",
        problem.num_cameras(),
        problem.num_points(),
        problem.num_observations()
    );
    for o in problem.all_observations() {
        let _ = writeln!(out, "{} {} {:e} {:e}", o.camera, o.point, o.xy[0], o.xy[1]);
    }
    for c in &problem.cameras {
        for v in c.to_params() {
            let _ = writeln!(out, "{v:e}");
        }
    }
    for x in &problem.points {
        for v in x {
            let _ = writeln!(out, "{v:e}");
        }
    }
    out
}

/// True when the text looks like BAL: the first data line is exactly 3
/// non-negative integers and the second is 2 non-negative integers and 2
/// numbers. Reads only those two lines.
pub fn looks_like_bal(content: &str) -> bool {
    let mut lines = text::data_lines(content).map(|(_, l)| l);
    let (Some(first), Some(second)) = (lines.next(), lines.next()) else {
        return false;
    };
    let mut first_fields = first.split_whitespace();
    let header = (0..3).all(|_| {
        first_fields
            .next()
            .is_some_and(|f| f.parse::<u64>().is_ok())
    }) && first_fields.next().is_none();
    let mut second_fields = second.split_whitespace();
    let obs = (0..2).all(|_| {
        second_fields
            .next()
            .is_some_and(|f| f.parse::<u64>().is_ok())
    }) && (0..2).all(|_| {
        second_fields
            .next()
            .is_some_and(|f| f.parse::<f64>().is_ok())
    }) && second_fields.next().is_none();
    header && obs
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::path::PathBuf;
    use std::time::{Duration, Instant};

    const TINY: &str = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../data/bal/dubrovnik-3-7-pre.txt"
    );
    const TINY_1_1: &str = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../data/bal/dubrovnik-1-1-pre.txt"
    );
    /// The official BAL files (grail.cs.washington.edu/projects/bal), not in
    /// the repository: paths under the folder named by `LIEBA_BAL_DIR`, laid
    /// out as the official distribution is.
    const BAL_DIR_VAR: &str = "LIEBA_BAL_DIR";
    const LADYBUG: &str = "ladybug/problem-49-7776-pre.txt";
    const DUBROVNIK: &str = "dubrovnik/problem-16-22106-pre.txt";

    fn tiny() -> String {
        std::fs::read_to_string(TINY).expect("the tiny BAL file is in data/bal")
    }

    fn parse(content: &str) -> Result<(Problem<BalCamera>, Vec<String>)> {
        parse_bal(Path::new("test.txt"), content)
    }

    /// The location and message of a parse error.
    fn parse_err(content: &str) -> (Location, String) {
        match parse(content) {
            Err(Error::Parse { at, message, .. }) => (at, message),
            Err(e) => panic!("expected a parse error, got {e}"),
            Ok(_) => panic!("expected a parse error, got a problem"),
        }
    }

    fn assert_err(content: &str, line: usize, fragment: &str) {
        let (at, message) = parse_err(content);
        assert_eq!(at, Location::Line(line), "{message}");
        assert!(
            message.contains(fragment),
            "'{message}' does not contain '{fragment}'"
        );
    }

    /// `content` with 1-based line `n` replaced.
    fn with_line(content: &str, n: usize, new: &str) -> String {
        content
            .lines()
            .enumerate()
            .map(|(i, l)| if i + 1 == n { new } else { l })
            .collect::<Vec<_>>()
            .join("\n")
    }

    /// 0.5 Σ squared pixel residuals with the BAL model, from the pub
    /// fields, over observations in front of their camera.
    fn cost(problem: &Problem<BalCamera>) -> f64 {
        let mut sum = 0.0;
        for o in problem.observations() {
            let c = &problem.cameras[o.camera as usize];
            let x = &problem.points[o.point as usize];
            let p: Vec<f64> = (0..3)
                .map(|i| c.r[i][0] * x[0] + c.r[i][1] * x[1] + c.r[i][2] * x[2] + c.t[i])
                .collect();
            assert!(p[2] < 0.0);
            let (u, v) = (-p[0] / p[2], -p[1] / p[2]);
            let n2 = u * u + v * v;
            let s = c.f * (1.0 + c.k1 * n2 + c.k2 * n2 * n2);
            sum += (s * u - o.xy[0]).powi(2) + (s * v - o.xy[1]).powi(2);
        }
        0.5 * sum
    }

    fn scratch(name: &str) -> crate::scratch::Scratch {
        crate::scratch::scratch_dir("lieba-bal", name)
    }

    #[test]
    fn reads_the_bundled_files() {
        let (p, warnings) = read_bal(Path::new(TINY)).unwrap();
        assert_eq!(
            (p.num_cameras(), p.num_points(), p.num_observations()),
            (3, 7, 19)
        );
        assert!(warnings.is_empty(), "{warnings:?}");
        // First observation line, first camera's f, last point coordinate.
        assert!(p.observations().contains(&Observation {
            camera: 0,
            point: 0,
            xy: [-3.859900e+02, 3.871200e+02]
        }));
        assert_eq!(p.points[6][2], -5.207_029_956_884_606e1);
        let rel = (cost(&p) - 2.7642199844e+03).abs() / 2.7642199844e+03;
        assert!(rel < 1e-9, "cost {}", cost(&p));
        let (p, warnings) = read_bal(Path::new(TINY_1_1)).unwrap();
        assert_eq!(
            (p.num_cameras(), p.num_points(), p.num_observations()),
            (1, 1, 1)
        );
        assert!(warnings.is_empty());
        assert!(
            (cost(&p) - 6.3316421156e+01).abs() < 1e-8,
            "cost {}",
            cost(&p)
        );
    }

    /// The two official files: counts, initial cost, and Ladybug's
    /// observations behind the camera. They are not in the repository, so
    /// the test is ignored by default (cargo reports it as ignored, not
    /// passed); run it with `LIEBA_BAL_DIR=<folder with ladybug/ and
    /// dubrovnik/> cargo test --release -p lieba reads_the_official_files --
    /// --ignored`. Run without the variable or the files, it fails saying
    /// so. What a small file can show (counts, cost, the behind-the-camera
    /// warnings) is checked on data/bal and inline data by the other tests.
    #[test]
    #[ignore = "needs the official BAL files: set LIEBA_BAL_DIR and pass --ignored"]
    fn reads_the_official_files() {
        let dir = std::env::var_os(BAL_DIR_VAR).unwrap_or_else(|| {
            panic!(
                "{BAL_DIR_VAR} is not set: it must name the folder holding {LADYBUG} and \
                 {DUBROVNIK} (from grail.cs.washington.edu/projects/bal)"
            )
        });
        for (file, counts, file_counts, reference) in [
            (
                LADYBUG,
                (49, 7766, 31812),
                (49, 7776, 31843),
                8.5080209034e+05,
            ),
            (
                DUBROVNIK,
                (16, 22106, 83718),
                (16, 22106, 83718),
                4.1856595182e+06,
            ),
        ] {
            let path = &PathBuf::from(&dir).join(file);
            let content = std::fs::read_to_string(path)
                .unwrap_or_else(|e| panic!("{}: {e} ({BAL_DIR_VAR} = {dir:?})", path.display()));
            let file = path.display();
            let header: Vec<usize> = content
                .lines()
                .next()
                .unwrap()
                .split_whitespace()
                .map(|f| f.parse().unwrap())
                .collect();
            assert_eq!((header[0], header[1], header[2]), file_counts);
            assert!(looks_like_bal(&content));
            let (p, warnings) = read_bal(path).unwrap();
            assert_eq!(
                (p.num_cameras(), p.num_points(), p.num_observations()),
                counts,
                "{file}"
            );
            let c = cost(&p);
            assert!(
                (c - reference).abs() / reference < 1e-9,
                "{file}: cost {c:e}"
            );
            if counts == file_counts {
                assert!(warnings.is_empty(), "{warnings:?}");
            } else {
                // Ladybug: 31 observations of 10 points that are behind
                // every camera observing them.
                assert_eq!(warnings.len(), 2, "{warnings:?}");
                assert!(
                    warnings[0].starts_with("skipped 31 of the 31843 observations"),
                    "{}",
                    warnings[0]
                );
                assert!(
                    warnings[0].contains("point 47 camera 0 (line 513)"),
                    "{}",
                    warnings[0]
                );
                assert!(
                    warnings[1]
                        .starts_with("dropped 10 of the 7776 points (10 seen only from behind"),
                    "{}",
                    warnings[1]
                );
            }
            eprintln!("{file}: {counts:?}, cost {c:.10e}, warnings {warnings:?}");
        }
    }

    #[test]
    fn write_then_read_round_trips() {
        let (p, _) = parse(&tiny()).unwrap();
        let dir = scratch("round-trip");
        let out = dir.join("round-trip.txt");
        write_bal(&out, &p).unwrap();
        let written = std::fs::read_to_string(&out).unwrap();
        assert!(looks_like_bal(&written));
        let (q, warnings) = read_bal(&out).unwrap();
        assert!(warnings.is_empty());
        assert_eq!(q.observations(), p.observations());
        for (a, b) in p.points.iter().zip(&q.points) {
            for i in 0..3 {
                assert_eq!(a[i].to_bits(), b[i].to_bits());
            }
        }
        assert_eq!(p.cameras.len(), q.cameras.len());
        for (a, b) in p.cameras.iter().zip(&q.cameras) {
            for (x, y) in
                a.t.iter()
                    .chain([a.f, a.k1, a.k2].iter())
                    .zip(b.t.iter().chain([b.f, b.k1, b.k2].iter()))
            {
                assert_eq!(x.to_bits(), y.to_bits());
            }
            for i in 0..3 {
                for j in 0..3 {
                    assert!(
                        (a.r[i][j] - b.r[i][j]).abs() <= 1e-15,
                        "{:?} {:?}",
                        a.r,
                        b.r
                    );
                }
            }
        }
        // The angle-axis numbers of the file survive write(read(file)).
        let original: Vec<f64> = tiny()
            .split_whitespace()
            .skip(3 + 4 * 19)
            .map(|t| t.parse().unwrap())
            .collect();
        let again: Vec<f64> = written
            .split_whitespace()
            .skip(3 + 4 * 19)
            .map(|t| t.parse().unwrap())
            .collect();
        assert_eq!(original.len(), again.len());
        for (k, (a, b)) in original.iter().zip(&again).enumerate() {
            assert!(
                (a - b).abs() <= 1e-15 * a.abs().max(1.0),
                "parameter {k}: {a} {b}"
            );
        }
        // No temporary file left beside the output.
        let leftovers: Vec<_> = std::fs::read_dir(&*dir)
            .unwrap()
            .filter_map(|e| e.ok())
            .filter(|e| e.file_name().to_string_lossy().contains(".tmp-"))
            .collect();
        assert!(leftovers.is_empty());
    }

    #[test]
    fn any_layout_of_the_parameter_block() {
        // 1 camera at the origin looking down -z, 2 points in front.
        let one_line = "1 2 2\n0 0 1.5 -2\n0 1 3 4\n0 0 0 0 0 0 500 0 0 0.1 0.2 -3 1e0 2 -4\n";
        let (p, w) = parse(one_line).unwrap();
        assert!(w.is_empty());
        assert_eq!(p.points, vec![[0.1, 0.2, -3.0], [1.0, 2.0, -4.0]]);
        assert_eq!(p.cameras[0].f, 500.0);
        let tabs = "# comment\n1 2 2\r\n\r\n0 0 1.5 -2\r\n0 1 3 4\r\n0 0 0\t0 0 0\n500\n0 0\n\n0.1 0.2\n-3 1e0 2 -4";
        let (q, _) = parse(tabs).unwrap();
        assert_eq!(q.points, p.points);
        assert_eq!(q.observations(), p.observations());
    }

    #[test]
    fn observations_behind_the_camera_are_skipped_and_reported() {
        // Point 1 is behind (z = +3); point 0 in front. Two cameras, the
        // second turned by π about y so that it sees point 1 in front and
        // point 0 behind.
        let pi = std::f64::consts::PI;
        let content = format!(
            "2 3 5\n0 0 1 2\n1 0 1 2\n0 1 3 4\n1 1 3 4\n1 2 5 6\n\
             0 0 0 0 0 0 500 0 0\n0 {pi:e} 0 0 0 0 500 0 0\n\
             0.1 0.2 -3\n0.1 0.2 3\n0.5 0.5 7\n"
        );
        let (p, warnings) = parse(&content).unwrap();
        assert_eq!(p.num_points(), 3);
        assert_eq!(p.num_observations(), 3);
        assert_eq!(warnings.len(), 1, "{warnings:?}");
        assert!(warnings[0].starts_with("skipped 2 of the 5 observations"));
        assert!(
            warnings[0].contains("point 0 camera 1 (line 3)"),
            "{}",
            warnings[0]
        );
        assert!(
            warnings[0].contains("point 1 camera 0 (line 4)"),
            "{}",
            warnings[0]
        );
        // All of point 1's observations behind: dropped, point 2 becomes 1.
        let content = "2 3 5\n0 0 1 2\n1 2 5 6\n0 1 3 4\n1 0 3 4\n0 2 7 8\n\
             0 0 0 0 0 0 500 0 0\n0 0 0 0 0 10 500 0 0\n\
             0.1 0.2 -30\n0.1 0.2 3\n0.5 0.5 -70\n";
        let (p, warnings) = parse(content).unwrap();
        assert_eq!(p.num_points(), 2);
        assert_eq!(p.points, vec![[0.1, 0.2, -30.0], [0.5, 0.5, -70.0]]);
        assert_eq!(
            p.observations()
                .iter()
                .map(|o| (o.camera, o.point))
                .collect::<Vec<_>>(),
            vec![(0, 0), (1, 0), (0, 1), (1, 1)]
        );
        assert!(
            warnings[0].starts_with("skipped 1 of the 5 observations"),
            "{warnings:?}"
        );
        assert!(warnings[1].starts_with("dropped 1 of the 3 points (1 seen only from behind"));
        // Without "0 2 7 8", point 2 is seen from camera 1 only: dropped
        // with its observation, as COLMAP input drops it.
        let content = content
            .replace("2 3 5\n", "2 3 4\n")
            .replace("0 2 7 8\n", "");
        let (p, warnings) = parse(&content).unwrap();
        assert_eq!(p.points, vec![[0.1, 0.2, -30.0]]);
        assert_eq!(p.num_observations(), 2);
        assert!(
            warnings[1].starts_with("dropped 2 of the 3 points")
                && warnings[1].contains("1 seen from one camera only, with 1 observation")
                && warnings[1].contains("point 2"),
            "{warnings:?}"
        );
        // A point never observed is dropped too; a camera left without
        // observations is reported.
        let content = "2 2 1\n0 1 1 2\n0 0 0 0 0 0 1 0 0 0 0 0 0 0 0 1 0 0 0 0 -1 0 0 -1\n";
        let (p, warnings) = parse(content).unwrap();
        assert_eq!(p.points, vec![[0.0, 0.0, -1.0]]);
        assert_eq!(p.observations()[0].point, 0);
        assert!(
            warnings[0].contains("1 that no observation line mentions"),
            "{warnings:?}"
        );
        assert!(
            warnings[1].contains("1 of the 2 cameras observes no point: [1]"),
            "{warnings:?}"
        );
        // Everything behind: an error.
        let content = "1 1 1\n0 0 1 2\n0 0 0 0 0 0 1 0 0 0 0 5\n";
        let (at, message) = parse_err(content);
        assert_eq!(at, Location::File);
        assert!(message.contains("every observation"));
    }

    #[test]
    fn bad_headers() {
        let t = tiny();
        assert_err(&with_line(&t, 1, "3 7"), 1, "2 fields in the header");
        assert_err(&with_line(&t, 1, "3 7 19 4"), 1, "more than 3 fields");
        assert_err(
            &with_line(&t, 1, "3 -7 19"),
            1,
            "num_points) '-7' is not a non-negative integer",
        );
        assert_err(
            &with_line(&t, 1, "3 7.0 19"),
            1,
            "not a non-negative integer",
        );
        assert_err(&with_line(&t, 1, "0 7 19"), 1, "declares 0 cameras");
        assert_err(&with_line(&t, 1, "3 0 19"), 1, "declares 0 points");
        assert_err(&with_line(&t, 1, "3 7 0"), 1, "declares 0 observations");
        assert_err(
            &with_line(&t, 1, "18446744073709551615 7 19"),
            1,
            "too large",
        );
        assert_err(
            &with_line(&t, 1, "3 7 18446744073709551615"),
            1,
            "too large",
        );
        assert_err(
            &with_line(&t, 1, "3 7 10000"),
            1,
            "header claims 10000 observations but the file has only",
        );
        for empty in ["", "\n\n  \n", "# only a comment\n"] {
            let (at, message) = parse_err(empty);
            assert_eq!(at, Location::File);
            assert!(message.contains("empty file"), "{message}");
        }
    }

    #[test]
    fn a_hostile_header_fails_fast() {
        let mut content = String::from("3 7 4000000000\n0 0 1 2\n");
        while content.len() < 100 {
            content.push_str("1\n");
        }
        content.truncate(100);
        let start = Instant::now();
        let (at, message) = parse_err(&content);
        assert!(start.elapsed() < Duration::from_millis(100));
        assert_eq!(at, Location::Line(1));
        assert!(
            message
                .contains("header claims 4000000000 observations but the file has only 100 bytes"),
            "{message}"
        );
        // Billions of cameras or points, likewise.
        let (_, message) = parse_err("4000000000 1 1\n0 0 1 2\n");
        assert!(message.contains("but the file has only"), "{message}");
        let (_, message) = parse_err("1 4000000000 1\n0 0 1 2\n");
        assert!(message.contains("but the file has only"), "{message}");
    }

    #[test]
    fn bad_observation_lines() {
        let t = tiny();
        // The header claims one more observation than there are lines: the
        // first parameter line is read as an observation.
        assert_err(
            &with_line(&t, 1, "3 7 20"),
            23,
            "1 field where observation 20 of the 20",
        );
        // The file ends inside the observations.
        let short = "1 1 3\n0 0 1 2\n0 0 1 2\n";
        let short = format!("{short}{}", " ".repeat(40));
        assert_err(
            &short,
            3,
            "the file ends after 2 of the 3 observation lines",
        );
        assert_err(
            &with_line(&t, 3, "5 0 -3.859900e+02 3.871200e+02"),
            3,
            "camera index 5 out of range: the header declares 3 cameras",
        );
        assert_err(
            &with_line(&t, 4, "1 7 -3.859900e+02 3.871200e+02"),
            4,
            "point index 7 out of range: the header declares 7 points",
        );
        assert_err(
            &with_line(&t, 5, "-1 0 -3.859900e+02 3.871200e+02"),
            5,
            "camera index -1 is negative",
        );
        assert_err(
            &with_line(&t, 5, "1 -2 -3.859900e+02 3.871200e+02"),
            5,
            "point index -2 is negative",
        );
        assert_err(
            &with_line(&t, 5, "1.0 0 -3.859900e+02 3.871200e+02"),
            5,
            "camera index '1.0' is not a non-negative integer",
        );
        assert_err(
            &with_line(&t, 6, "0 1 inf 3.871200e+02"),
            6,
            "x is inf, not a finite number",
        );
        assert_err(
            &with_line(&t, 6, "0 1 1 NaN"),
            6,
            "y is NaN, not a finite number",
        );
        assert_err(&with_line(&t, 6, "0 1 1 abc"), 6, "y 'abc' is not a number");
        assert_err(
            &with_line(&t, 7, "0 1 1 2 3"),
            7,
            "5 fields where observation 5",
        );
        assert_err(&with_line(&t, 7, "0 1 1"), 7, "3 fields");
        // A camera seeing a point twice: two residuals of one block, and a
        // written file lists both again.
        let dup = with_line(&t, 4, "0 0 -3.844000e+01 4.921200e+02");
        let p = parse(&dup)
            .expect("a repeated observation is two residuals")
            .0;
        let q = parse(&t).unwrap().0;
        // (The line replaced another observation: as many residuals, one
        // block fewer.)
        assert_eq!(p.num_observations(), q.num_observations());
        assert_eq!(p.observations().len() + 1, q.observations().len());
        assert_eq!(p.num_repeated(), 1);
        let again = parse(&format_bal(&p)).unwrap().0;
        assert_eq!(again.all_observations(), p.all_observations());
    }

    #[test]
    fn bad_parameter_blocks() {
        let t = tiny();
        // The line of each parameter (the file has blank lines between
        // cameras and points).
        let param_lines: Vec<usize> = t
            .lines()
            .enumerate()
            .skip(21)
            .flat_map(|(i, l)| l.split_whitespace().map(move |_| i + 1))
            .collect();
        assert_eq!(param_lines.len(), 48);
        let (r1, f, z0) = (param_lines[0], param_lines[6], param_lines[27 + 2]);
        assert_err(
            &with_line(&t, r1, "abc"),
            r1,
            "camera 0 r1 'abc' is not a number",
        );
        assert_err(
            &with_line(&t, f, "nan"),
            f,
            "camera 0 f is nan, not a finite number",
        );
        assert_err(
            &with_line(&t, z0, "-inf"),
            z0,
            "point 0 Z is -inf, not a finite number",
        );
        // One number too many on point 0's Z line: the extra is the last
        // number of the file.
        assert_err(&with_line(&t, z0, "1 2"), param_lines[47], "extra token");
        let n = t.lines().count();
        assert_err(
            &format!("{t}0.5\n"),
            n + 1,
            "extra token '0.5' after the 48 camera and point parameters",
        );
        assert_err(&format!("{t}\n\n1 2 3\n"), n + 3, "extra token '1'");
        // Two parameters missing: the error names the last line read.
        let lines: Vec<&str> = t.lines().collect();
        let cut = lines[..param_lines[45]].join("\n");
        assert_err(
            &cut,
            param_lines[45],
            "the file ends after 46 of the 48 camera and point parameters",
        );
    }

    #[test]
    fn truncation_never_panics() {
        let t = tiny();
        // Where the last token begins: cutting before it loses a whole
        // number, which must be an error. Cutting inside it may leave a
        // shorter number that parses ("-5.20702" of "-5.2070299…e+01"): no
        // text format without a terminator can tell, so those must only
        // not panic, and parse to the same counts if they parse.
        let last_start = t.trim_end().rfind(char::is_whitespace).unwrap() + 1;
        let full = parse(&t).unwrap().0;
        for len in 0..=t.len() {
            let r = parse(&t[..len]);
            if len < last_start {
                assert!(r.is_err(), "length {len} parsed");
            } else if let Ok((p, _)) = r {
                assert_eq!(p.observations(), full.observations());
                assert_eq!(p.points[..6], full.points[..6]);
            }
            if len >= t.trim_end().len() {
                assert!(parse(&t[..len]).is_ok());
            }
        }
    }

    #[test]
    fn guesses_the_format() {
        assert!(looks_like_bal(&tiny()));
        assert!(looks_like_bal("1 1 1\n0 0 -3.8e2 4\n"));
        assert!(!looks_like_bal(""));
        assert!(!looks_like_bal("1 1 1\n"));
        assert!(!looks_like_bal("1 1\n0 0 1 2\n"));
        assert!(!looks_like_bal("1 1 1 1\n0 0 1 2\n"));
        assert!(!looks_like_bal("1 1 -1\n0 0 1 2\n"));
        assert!(!looks_like_bal("1 1 1.5\n0 0 1 2\n"));
        assert!(!looks_like_bal("1 1 1\n0 0 1 2 3\n"));
        assert!(!looks_like_bal("1 1 1\n0 0.5 1 2\n"));
        assert!(!looks_like_bal("1 1 1\n0 0 1 x\n"));
        // A matches file and a tracks file.
        assert!(!looks_like_bal("1 2 3 4\n5 6 7 8\n"));
        assert!(!looks_like_bal("1 2 -1 -1 3 4\n"));
    }

    #[test]
    fn writing_an_empty_problem_is_an_error() {
        let p: Problem<BalCamera> = Problem::new(vec![], vec![], vec![]).unwrap();
        let dir = scratch("empty");
        assert!(write_bal(&dir.join("empty.txt"), &p).is_err());
    }
}
