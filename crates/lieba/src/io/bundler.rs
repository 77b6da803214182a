//! Bundler's `bundle.out`, version 0.3 (Snavely, Seitz, Szeliski, "Photo
//! Tourism", SIGGRAPH 2006; bundler_sfm/README):
//!
//! ```text
//!     # Bundle file v0.3
//!     num_cameras num_points
//!     f k1 k2                       per camera: 5 lines
//!     R (3 lines of 3)
//!     t
//!     X Y Z                         per point: 3 lines
//!     R G B                         (colour, 0 to 255)
//!     n  cam key x y  cam key x y …  (view list)
//! ```
//!
//! The camera model is BAL's (camera/bal.rs): P = R X + t, p = −P.xy/P.z,
//! x = f (1 + k1 |p|² + k2 |p|⁴) p, pixels relative to the image centre,
//! y up. A camera with f = 0 is not registered; a point observed by one is
//! an error. Blank lines and other `#` lines are skipped; numbers may be
//! laid out on any lines, as long as each block has its count.
//!
//! In the [`Scene`], registered camera k is image k + 1 (see scene.rs for
//! the image size and principal point), and the writer puts image id i
//! back as camera i − 1, filling ids no image has with unregistered
//! cameras (so unregistered cameras after the last registered one, which
//! the scene does not record, are not written).
//!
//! `key`, the index of the keypoint in the image's `.key` file, is the
//! keypoint's index in the scene (its position in the image's list, which
//! COLMAP writes as POINT2D_IDX), and the writer writes that index as the
//! key: keys survive Bundler → Bundler and Bundler → COLMAP → Bundler, and
//! COLMAP's POINT2D_IDX survives COLMAP → Bundler → COLMAP. The keys no
//! view uses are keypoints without a position ([`Keypoint::xy`] `None`).
//! Two exceptions, each with a warning: a view that puts a key already on
//! one 3-D point on another gets a new index after the camera's last key
//! (a COLMAP keypoint observes one point), and a file whose keys would
//! need more keypoint slots than its size allows ([`BYTES_PER_SLOT`]) has
//! its keypoints numbered from 0 instead, so that a hostile key does not
//! allocate gigabytes.
//!
//! [`Keypoint::xy`]: super::scene::Keypoint::xy

use super::scene::Scene;
use super::text::{agree, count, truncate};
use super::{atomic, text};
use crate::camera::BalCamera;
use crate::error::{Error, Location, Result};
use crate::problem::Observation;
use std::fmt::Write;
use std::path::Path;

/// A number of the file takes at least 2 bytes (digit and separator).
const MIN_TOKEN_BYTES: u64 = 2;
/// Numbers per camera (f k1 k2, R, t) and per point before its view list.
const CAMERA_NUMBERS: u64 = 15;
const POINT_NUMBERS: u64 = 7;
/// A file may need one keypoint slot (each camera's largest key + 1,
/// summed) per this many of its bytes, beyond [`FREE_SLOTS`]. A slot takes
/// 24 bytes, so hostile keys cost at most 3 times the file plus 768 KiB,
/// and with the views' own 4.5 bytes per byte a file stays within issue
/// 15's bound of 8 times its size plus 1 MiB (tests/reader_memory.rs).
/// Bundler's kermit example needs one slot per 9 bytes. A file that needs
/// more has its keypoints numbered instead, with a warning.
pub const BYTES_PER_SLOT: usize = 8;
pub const FREE_SLOTS: usize = 1 << 15;
/// Bundler's rotations are printed to 10 digits; this is far looser and
/// still catches a matrix that is not a rotation.
const ROTATION_TOLERANCE: f64 = 1e-6;
/// The largest |x| or |y| of a view: a quarter of f64::MAX, so that the
/// scene's corner-origin keypoint (x + w/2, w/2 ≥ max |x|) stays finite.
const MAX_PIXEL: f64 = f64::MAX / 4.0;

/// Whether the text starts like a bundle file.
pub fn looks_like_bundler(content: &str) -> bool {
    content.trim_start().starts_with("# Bundle file")
}

/// Reads a bundle file into a [`Scene`]; returns warnings (unregistered
/// cameras) with it. The file is streamed, never held whole.
pub fn read_bundler(path: &Path) -> Result<(Scene, Vec<String>)> {
    let file = std::fs::File::open(path).map_err(|e| Error::io(path, e))?;
    let len = file.metadata().map_err(|e| Error::io(path, e))?.len();
    read_bundler_from(path, std::io::BufReader::with_capacity(1 << 20, file), len)
}

/// Parses bundle-file text; `path` names it in errors.
pub fn parse_bundler(path: &Path, content: &str) -> Result<(Scene, Vec<String>)> {
    read_bundler_from(path, content.as_bytes(), content.len() as u64)
}

/// Reads a bundle file from `reader`, line by line (issue 15: a file of
/// short views held whole beside its scene cost 8.5x its size). `len` is
/// the input's size in bytes, which bounds the header's counts before
/// anything is allocated for them; `path` names the input in errors.
pub fn read_bundler_from(
    path: &Path,
    mut reader: impl std::io::BufRead,
    len: u64,
) -> Result<(Scene, Vec<String>)> {
    let not_utf8 = |line: usize| Error::parse(path, Location::Line(line), "not UTF-8 text");
    let read_line = |reader: &mut dyn std::io::BufRead, line: &mut String, no: usize| {
        line.clear();
        reader.read_line(line).map_err(|e| {
            if e.kind() == std::io::ErrorKind::InvalidData {
                not_utf8(no)
            } else {
                Error::io(path, e)
            }
        })
    };
    let mut first = String::new();
    read_line(&mut reader, &mut first, 1)?;
    let mut skipped = 1;
    if first.trim().is_empty() {
        // Blank to the end: an empty file.
        let mut next = String::new();
        loop {
            skipped += 1;
            if read_line(&mut reader, &mut next, skipped)? == 0 {
                return Err(Error::parse(
                    path,
                    Location::File,
                    "empty file: expected the header '# Bundle file v0.3'",
                ));
            }
            if !next.trim().is_empty() {
                break;
            }
        }
    }
    if !looks_like_bundler(&first) {
        return Err(Error::parse(
            path,
            Location::Line(1),
            "expected the header '# Bundle file v0.3'",
        ));
    }
    if !first.contains("v0.3") {
        return Err(Error::parse(
            path,
            Location::Line(1),
            format!(
                "'{}': only version v0.3 is supported",
                first.trim().chars().take(40).collect::<String>()
            ),
        ));
    }
    let mut tokens = Tokens {
        path,
        lines: text::DataLines::after(path, reader, skipped),
        current: String::new(),
        pos: 0,
        line: 1,
    };
    let nc: u64 = tokens.int("num_cameras")?;
    let np: u64 = tokens.int("num_points")?;
    let need = nc
        .checked_mul(CAMERA_NUMBERS)
        .and_then(|a| {
            np.checked_mul(POINT_NUMBERS + 1)
                .and_then(|b| a.checked_add(b))
        })
        .and_then(|n| n.checked_mul(MIN_TOKEN_BYTES));
    if need.is_none_or(|n| n > len) || nc > u32::MAX as u64 || np > u32::MAX as u64 {
        return Err(Error::parse(
            path,
            Location::Line(tokens.line),
            format!(
                "the header declares {} and {}, more than the file's {} can hold",
                count(
                    usize::try_from(nc).unwrap_or(usize::MAX),
                    "camera",
                    "cameras"
                ),
                count(usize::try_from(np).unwrap_or(usize::MAX), "point", "points"),
                count(usize::try_from(len).unwrap_or(usize::MAX), "byte", "bytes")
            ),
        ));
    }
    let (nc, np) = (nc as usize, np as usize);
    let mut cameras: Vec<Option<BalCamera>> = Vec::with_capacity(nc);
    for k in 0..nc {
        let mut v = [0.0; 15];
        // The line of f (the first number), for an error about it.
        let mut f_line = 0;
        for (j, slot) in v.iter_mut().enumerate() {
            *slot = tokens.f64(&|| format!("number {} of the 15 of camera {k}", j + 1))?;
            if j == 0 {
                f_line = tokens.line;
            }
        }
        let line = tokens.line;
        let r = [[v[3], v[4], v[5]], [v[6], v[7], v[8]], [v[9], v[10], v[11]]];
        if v[0] == 0.0 {
            cameras.push(None);
            continue;
        }
        if !(v[0] > 0.0) {
            return Err(Error::parse(
                path,
                Location::Line(f_line),
                format!(
                    "camera {k} f = {}: a focal length must be positive (0 marks a camera \
                     that is not registered)",
                    v[0]
                ),
            ));
        }
        for i in 0..3 {
            for j in 0..3 {
                let dot: f64 = (0..3).map(|m| r[i][m] * r[j][m]).sum();
                let want = if i == j { 1.0 } else { 0.0 };
                if (dot - want).abs() > ROTATION_TOLERANCE {
                    return Err(Error::parse(
                        path,
                        Location::Line(line),
                        format!(
                            "camera {k}: R is not a rotation (row {} · row {} = {dot})",
                            i + 1,
                            j + 1
                        ),
                    ));
                }
            }
        }
        let det = r[0][0] * (r[1][1] * r[2][2] - r[1][2] * r[2][1])
            - r[0][1] * (r[1][0] * r[2][2] - r[1][2] * r[2][0])
            + r[0][2] * (r[1][0] * r[2][1] - r[1][1] * r[2][0]);
        if !(det > 0.0) {
            return Err(Error::parse(
                path,
                Location::Line(line),
                format!("camera {k}: R is a reflection (det R = {det}), not a rotation"),
            ));
        }
        cameras.push(Some(BalCamera {
            r,
            t: [v[12], v[13], v[14]],
            f: v[0],
            k1: v[1],
            k2: v[2],
        }));
    }
    let mut points = Vec::with_capacity(np);
    let mut colours = Vec::with_capacity(np);
    let mut observations = Vec::new();
    // Each view's key, saturated to 32 bits: kept only when every key is
    // below 2^32 - 1 (the slots test below), so nothing is lost then.
    let mut keys: Vec<u32> = Vec::new();
    // The keypoint slots the keys need: each camera's largest key + 1.
    let mut largest = vec![None::<u64>; nc];
    for j in 0..np {
        let what = |c: &str| format!("{c} of point {j}");
        let x = [
            tokens.f64(&|| what("X"))?,
            tokens.f64(&|| what("Y"))?,
            tokens.f64(&|| what("Z"))?,
        ];
        let rgb: [u8; 3] = [
            tokens.int(&what("red (0 to 255)"))?,
            tokens.int(&what("green (0 to 255)"))?,
            tokens.int(&what("blue (0 to 255)"))?,
        ];
        // Reserved at most as many as the file can hold (a view takes at
        // least 8 bytes): a hostile n fails at the end of the file.
        let n: u64 = tokens.int(&what("the view count"))?;
        let room = n.min(len / 8) as usize;
        observations.reserve(room);
        keys.reserve(room);
        for v in 0..n {
            let cam: u64 = tokens.int(&format!("the camera of view {v} of point {j}"))?;
            let line = tokens.line;
            let Some(slot) = cameras.get(cam as usize) else {
                return Err(Error::parse(
                    path,
                    Location::Line(line),
                    format!(
                        "view {v} of point {j} names camera {cam}; there {} {nc}",
                        agree(nc, "is", "are")
                    ),
                ));
            };
            if slot.is_none() {
                return Err(Error::parse(
                    path,
                    Location::Line(line),
                    format!(
                        "view {v} of point {j} names camera {cam}, which is not registered \
                         (f = 0)"
                    ),
                ));
            }
            let key: u64 = tokens.int(&format!("the key of view {v} of point {j}"))?;
            let xy = [
                tokens.f64(&|| format!("x of view {v} of point {j}"))?,
                tokens.f64(&|| format!("y of view {v} of point {j}"))?,
            ];
            // The scene moves the origin to the image's corner (x + w/2,
            // with w/2 ≥ max |x|): beyond this, that sum would be infinite.
            if let Some(c) = xy.iter().find(|c| c.abs() > MAX_PIXEL) {
                return Err(Error::parse(
                    path,
                    Location::Line(tokens.line),
                    format!(
                        "view {v} of point {j}: a pixel coordinate of {c:e}, beyond ±{MAX_PIXEL:e}, \
                         cannot be placed in an image"
                    ),
                ));
            }
            observations.push(Observation {
                camera: cam as u32,
                point: j as u32,
                xy,
            });
            keys.push(u32::try_from(key).unwrap_or(u32::MAX));
            let l = &mut largest[cam as usize];
            *l = Some(l.map_or(key, |l| l.max(key)));
        }
        points.push(x);
        colours.push(rgb);
    }
    if let Some(r) = tokens.next_token()? {
        return Err(Error::parse(
            path,
            Location::Line(tokens.line),
            format!(
                "extra field '{}' after the {nc} cameras and {np} points the header declares",
                truncate(&tokens.current[r])
            ),
        ));
    }
    let mut warnings = Vec::new();
    let unregistered: Vec<usize> = (0..nc).filter(|&k| cameras[k].is_none()).collect();
    if !unregistered.is_empty() {
        let n = unregistered.len();
        warnings.push(format!(
            "{n} of the {} {} not registered (f = 0) and {} left out: {:?}",
            count(nc, "camera", "cameras"),
            agree(n, "is", "are"),
            agree(n, "is", "are"),
            unregistered
        ));
    }
    let mut slots = largest
        .iter()
        .flatten()
        .fold(0u64, |a, &k| a.saturating_add(k.saturating_add(1)));
    let len = usize::try_from(len).unwrap_or(usize::MAX);
    let allowed = len / BYTES_PER_SLOT + FREE_SLOTS;
    if slots <= allowed as u64 {
        // A view whose key an earlier view of its camera has taken gets a
        // keypoint of its own after the keys (scene.rs), so those count
        // as slots too: a file of views that all reuse one key and a key
        // at the limit would otherwise hold both.
        slots += reused_keys(&observations, &keys, &largest);
    }
    let keys: Option<Vec<u32>> =
        (slots <= allowed as u64 && slots <= u32::MAX as u64).then_some(keys);
    if keys.is_none() {
        let top = largest.iter().flatten().max().copied().unwrap_or(0);
        warnings.push(format!(
            "the keys (up to {top}) would need {slots} keypoint slots, more than the {allowed} \
             a file of {} may have: the keys are not kept, each image's keypoints are numbered \
             from 0 in the order of their 3-D points",
            count(len, "byte", "bytes")
        ));
    }
    let (scene, more) = Scene::from_bal_parts(
        "a bundle file",
        &cameras,
        &points,
        Some(&colours),
        &observations,
        keys.as_deref(),
    );
    warnings.extend(more);
    Ok((scene, warnings))
}

/// How many views use a key that an earlier view of the same camera uses:
/// one bit per keypoint slot (`largest`: each camera's largest key, summed
/// within the allowance before this is called).
fn reused_keys(observations: &[Observation], keys: &[u32], largest: &[Option<u64>]) -> u64 {
    let mut offset = Vec::with_capacity(largest.len());
    let mut total = 0usize;
    for l in largest {
        offset.push(total);
        total += l.map_or(0, |l| l as usize + 1);
    }
    let mut taken = vec![0u64; total.div_ceil(64)];
    let mut reused = 0;
    for (o, &k) in observations.iter().zip(keys) {
        let bit = offset[o.camera as usize] + k as usize;
        let (word, mask) = (bit / 64, 1u64 << (bit % 64));
        if taken[word] & mask != 0 {
            reused += 1;
        }
        taken[word] |= mask;
    }
    reused
}

/// The numbers of the file in order, with their line numbers, read one
/// line at a time.
struct Tokens<'a, R> {
    path: &'a Path,
    lines: text::DataLines<'a, R>,
    /// The current line, and where its next token starts.
    current: String,
    pos: usize,
    /// The line of the token last read.
    line: usize,
}

impl<R: std::io::BufRead> Tokens<'_, R> {
    /// Where the next token is in `current`, or `None` at the end.
    fn next_token(&mut self) -> Result<Option<std::ops::Range<usize>>> {
        loop {
            let rest = &self.current[self.pos..];
            let skip = rest.len() - rest.trim_start().len();
            let start = self.pos + skip;
            if start < self.current.len() {
                let tail = &self.current[start..];
                let end = start + tail.find(char::is_whitespace).unwrap_or(tail.len());
                self.pos = end;
                return Ok(Some(start..end));
            }
            match self.lines.next()? {
                Some((no, l)) => {
                    self.current.clear();
                    self.current.push_str(l);
                    self.pos = 0;
                    self.line = no;
                }
                None => return Ok(None),
            }
        }
    }

    fn token(&mut self, what: &str) -> Result<&str> {
        match self.next_token()? {
            Some(r) => Ok(&self.current[r]),
            None => Err(Error::parse(
                self.path,
                Location::Line(self.line),
                format!("the file ends where {what} should be"),
            )),
        }
    }

    fn int<T: std::str::FromStr>(&mut self, what: &str) -> Result<T> {
        let path = self.path;
        let t = self.token(what)?;
        match t.parse() {
            Ok(v) => Ok(v),
            Err(_) => {
                let message = format!(
                    "{what} '{}' is not a non-negative integer in range",
                    truncate(t)
                );
                Err(Error::parse(path, Location::Line(self.line), message))
            }
        }
    }

    fn f64(&mut self, what: &dyn Fn() -> String) -> Result<f64> {
        let path = self.path;
        let t = self.token(&what())?;
        let message = match t.parse::<f64>() {
            Ok(v) if v.is_finite() => return Ok(v),
            Ok(_) => format!("{} is {}, not a finite number", what(), truncate(t)),
            Err(_) => format!("{} '{}' is not a number", what(), truncate(t)),
        };
        Err(Error::parse(path, Location::Line(self.line), message))
    }
}

/// Writes a scene as a bundle file, atomically; see the module
/// documentation for the camera numbering. Every image's camera must map
/// to the BAL camera (scene.rs).
pub fn write_bundler(path: &Path, scene: &Scene) -> Result<()> {
    let mut slot_of = Vec::with_capacity(scene.images.len());
    let mut nc = 0usize;
    for im in &scene.images {
        if im.id == 0 {
            return Err(Error::InvalidProblem(format!(
                "cannot write {}: image id 0 ({}) has no Bundler camera number (image i is \
                 camera i − 1)",
                path.display(),
                im.name
            )));
        }
        slot_of.push(im.id as usize - 1);
        nc = nc.max(im.id as usize);
    }
    // Ids far sparser than the images would write mostly empty cameras.
    if nc > 16 * scene.images.len() + 1024 {
        return Err(Error::InvalidProblem(format!(
            "cannot write {}: image ids up to {nc} for {} images would make a bundle file of \
             mostly unregistered cameras",
            path.display(),
            scene.images.len()
        )));
    }
    let mut slots: Vec<Option<(BalCamera, [f64; 2])>> = vec![None; nc];
    for (ii, &k) in slot_of.iter().enumerate() {
        if slots[k].is_some() {
            return Err(Error::InvalidProblem(format!(
                "cannot write {}: image id {} appears twice",
                path.display(),
                k + 1
            )));
        }
        slots[k] = Some(scene.bal_camera_of(ii)?);
    }
    let image_of: std::collections::HashMap<u32, usize> = scene
        .images
        .iter()
        .enumerate()
        .map(|(i, im)| (im.id, i))
        .collect();
    let mut out = format!("# Bundle file v0.3\n{} {}\n", nc, scene.points.len());
    for slot in &slots {
        match slot {
            None => out.push_str("0 0 0\n0 0 0\n0 0 0\n0 0 0\n0 0 0\n"),
            Some((c, _)) => {
                let _ = writeln!(out, "{:e} {:e} {:e}", c.f, c.k1, c.k2);
                for row in &c.r {
                    let _ = writeln!(out, "{:e} {:e} {:e}", row[0], row[1], row[2]);
                }
                let _ = writeln!(out, "{:e} {:e} {:e}", c.t[0], c.t[1], c.t[2]);
            }
        }
    }
    for p in &scene.points {
        let _ = writeln!(out, "{:e} {:e} {:e}", p.xyz[0], p.xyz[1], p.xyz[2]);
        let rgb = p.rgb.unwrap_or([0, 0, 0]);
        let _ = writeln!(out, "{} {} {}", rgb[0], rgb[1], rgb[2]);
        let _ = write!(out, "{}", p.track.len());
        for el in &p.track {
            let ii = *image_of.get(&el.image_id).ok_or_else(|| {
                Error::InvalidProblem(format!(
                    "point {}: track names image {}, which the scene does not have",
                    p.id, el.image_id
                ))
            })?;
            let im = &scene.images[ii];
            let kp = im.keypoints.get(el.keypoint as usize).ok_or_else(|| {
                Error::InvalidProblem(format!(
                    "point {}: track names keypoint {} of image {}, which has {}",
                    p.id,
                    el.keypoint,
                    im.id,
                    count(im.keypoints.len(), "keypoint", "keypoints")
                ))
            })?;
            let xy = kp.xy().ok_or_else(|| {
                Error::InvalidProblem(format!(
                    "point {}: keypoint {} of image {} has no position",
                    p.id, el.keypoint, im.id
                ))
            })?;
            let c = slots[slot_of[ii]].map_or([0.0; 2], |s| s.1);
            let _ = write!(
                out,
                " {} {} {:e} {:e}",
                slot_of[ii],
                el.keypoint,
                xy[0] - c[0],
                -(xy[1] - c[1])
            );
        }
        out.push('\n');
    }
    atomic::write(path, out.as_bytes())
}

#[cfg(test)]
mod tests {
    use super::*;

    const ONE: &str = "# Bundle file v0.3
2 1
100 0 0
1 0 0
0 1 0
0 0 1
0 0 -5
0 0 0
0 0 0
0 0 0
0 0 0
0 0 0
0.1 0.2 0.3
10 20 30
1 0 5 1.5 -2.5
";

    fn err(content: &str) -> (Location, String) {
        match parse_bundler(Path::new("bundle.out"), content) {
            Err(Error::Parse { at, message, path }) => {
                assert_eq!(path, Path::new("bundle.out"));
                (at, message)
            }
            Err(e) => panic!("expected a parse error, got {e}"),
            Ok(_) => panic!("expected a parse error for {content}"),
        }
    }

    #[test]
    fn reads_a_small_file() {
        let (s, w) = parse_bundler(Path::new("b.out"), ONE).unwrap();
        assert_eq!(s.images.len(), 1);
        assert_eq!(s.points.len(), 1);
        assert_eq!(s.points[0].rgb, Some([10, 20, 30]));
        assert_eq!(w.len(), 1, "{w:?}");
        assert!(w[0].contains("[1]"), "{w:?}");
        // The image is 2⌈1.5⌉ × 2⌈2.5⌉ = 4 × 6 with c = (2, 3), so BAL
        // (1.5, −2.5) is pixel (2 + 1.5, 3 + 2.5).
        assert_eq!(s.cameras[0].params, vec![100.0, 2.0, 3.0, 0.0, 0.0]);
        assert_eq!((s.cameras[0].width, s.cameras[0].height), (4, 6));
        // The view's key 5 is the keypoint's index; keys 0 to 4 have no
        // position.
        assert_eq!(s.images[0].keypoints.len(), 6);
        assert_eq!(s.images[0].keypoints[5].xy(), Some([3.5, 5.5]));
        assert!(s.images[0].keypoints[..5].iter().all(|k| k.xy().is_none()));
        assert_eq!(s.points[0].track[0].keypoint, 5);
    }

    #[test]
    fn bad_files_name_the_line() {
        let (at, m) = err(&ONE.replace("# Bundle file v0.3", "# Bundle file v0.2"));
        assert_eq!(at, Location::Line(1), "{m}");
        let (at, m) = err(&ONE.replace("0.1 0.2 0.3", "0.1 nan 0.3"));
        assert_eq!(at, Location::Line(13), "{m}");
        assert!(m.contains("Y of point 0 is nan"), "{m}");
        let (at, m) = err(&ONE.replace("1 0 5 1.5 -2.5", "1 1 5 1.5 -2.5"));
        assert_eq!(at, Location::Line(15), "{m}");
        assert!(m.contains("not registered"), "{m}");
        let (at, m) = err(&ONE.replace("1 0 5 1.5 -2.5", "1 7 5 1.5 -2.5"));
        assert_eq!(at, Location::Line(15), "{m}");
        assert!(m.contains("names camera 7; there are 2"), "{m}");
        let (at, m) = err(&ONE.replace("1 0 5 1.5 -2.5", "1000000000 0 5 1.5 -2.5"));
        assert_eq!(at, Location::Line(15), "{m}");
        assert!(m.contains("the file ends where"), "{m}");
        let (at, m) = err(&ONE.replace("2 1\n", "99999999 99999999\n"));
        assert_eq!(at, Location::Line(2), "{m}");
        assert!(m.contains("more than the file"), "{m}");
        let (at, m) = err(&ONE.replace("0 1 0\n", "0 2 0\n"));
        assert_eq!(at, Location::Line(7), "{m}");
        assert!(m.contains("not a rotation"), "{m}");
        // A reflection passes RRᵀ = I but is no rotation.
        let (at, m) = err(&ONE.replace("0 1 0\n", "0 -1 0\n"));
        assert_eq!(at, Location::Line(7), "{m}");
        assert!(m.contains("reflection"), "{m}");
        let (at, m) = err(&ONE.replace("10 20 30", "10 256 30"));
        assert_eq!(at, Location::Line(14), "{m}");
        assert!(m.contains("green"), "{m}");
        let (at, m) = err(&format!("{ONE}7\n"));
        assert_eq!(at, Location::Line(16), "{m}");
        assert!(m.contains("extra field '7'"), "{m}");
    }

    #[test]
    fn write_then_read_keeps_the_numbers() {
        let (s, _) = parse_bundler(Path::new("b.out"), ONE).unwrap();
        let dir = crate::scratch::scratch_dir("lieba-bundler", "write-read");
        let out = dir.join("bundle.out");
        write_bundler(&out, &s).unwrap();
        let text = std::fs::read_to_string(&out).unwrap();
        // The trailing unregistered camera is not in the scene.
        assert!(text.starts_with("# Bundle file v0.3\n1 1\n"), "{text}");
        let (t, w) = read_bundler(&out).unwrap();
        assert!(w.is_empty(), "{w:?}");
        assert_eq!(t, s);
        // One before a registered camera keeps its place.
        let mut moved = s.clone();
        moved.images[0].id = 2;
        moved.points[0].track[0].image_id = 2;
        write_bundler(&out, &moved).unwrap();
        let text = std::fs::read_to_string(&out).unwrap();
        assert!(
            text.starts_with("# Bundle file v0.3\n2 1\n0 0 0\n"),
            "{text}"
        );
        // The key is the file's (5), not renumbered.
        assert!(text.ends_with("\n1 1 5 1.5e0 -2.5e0\n"), "{text}");
    }

    /// Two points of one registered camera (camera 0 of 2).
    fn two_points(view_a: &str, view_b: &str) -> String {
        ONE.replacen("2 1\n", "2 2\n", 1).replace(
            "0.1 0.2 0.3\n10 20 30\n1 0 5 1.5 -2.5\n",
            &format!("0.1 0.2 0.3\n10 20 30\n{view_a}\n0 0 1\n1 2 3\n{view_b}\n"),
        )
    }

    #[test]
    fn keys_are_the_keypoint_indices() {
        let (s, w) =
            parse_bundler(Path::new("b.out"), &two_points("1 0 7 1 1", "1 0 2 -1 -1")).unwrap();
        assert_eq!(w.len(), 1, "{w:?}");
        let im = &s.images[0];
        assert_eq!(im.keypoints.len(), 8);
        assert_eq!(im.keypoints[7].point3d(), Some(1));
        assert_eq!(im.keypoints[2].point3d(), Some(2));
        assert_eq!(im.keypoints.iter().filter(|k| k.xy().is_none()).count(), 6);
        assert_eq!(s.invented.keypoint_ids, None);
        assert!(s.invented.image_sizes.is_some() && s.invented.image_names.is_some());
    }

    #[test]
    fn a_key_on_two_points_gets_a_new_index() {
        let (s, w) =
            parse_bundler(Path::new("b.out"), &two_points("1 0 3 1 1", "1 0 3 -1 -1")).unwrap();
        let all = w.join("\n");
        assert!(
            all.contains(
                "1 view uses a key that an earlier view of the same camera puts on \
                          another 3-D point"
            ) && all.contains("camera 0 key 3 (point 1 → keypoint 4)"),
            "{all}"
        );
        let im = &s.images[0];
        assert_eq!(im.keypoints.len(), 5);
        assert_eq!(im.keypoints[3].point3d(), Some(1));
        assert_eq!(im.keypoints[4].point3d(), Some(2));
        assert_eq!(s.points[1].track[0].keypoint, 4);
    }

    #[test]
    fn a_huge_key_is_not_allocated() {
        // 4·10⁹ slots would take 160 GB: the keys are numbered instead.
        let text = ONE.replace("1 0 5 1.5 -2.5", "1 0 4000000000 1.5 -2.5");
        let (s, w) = parse_bundler(Path::new("b.out"), &text).unwrap();
        let all = w.join("\n");
        assert!(
            all.contains("the keys (up to 4000000000) would need"),
            "{all}"
        );
        assert_eq!(s.images[0].keypoints.len(), 1);
        assert!(s.invented.keypoint_ids.is_some());
        // The largest the file may have is kept.
        let top = FREE_SLOTS - 1;
        let text = ONE.replace("1 0 5 1.5 -2.5", &format!("1 0 {top} 1.5 -2.5"));
        let (s, _) = parse_bundler(Path::new("b.out"), &text).unwrap();
        assert_eq!(s.images[0].keypoints.len(), FREE_SLOTS);
    }

    #[test]
    fn an_empty_file_says_so() {
        for content in ["", "\n  \n"] {
            let (at, m) = err(content);
            assert_eq!(at, Location::File);
            assert!(m.starts_with("empty file"), "{m}");
        }
    }
}
