//! The readers' entry points as the fuzz targets (`fuzz/` at the
//! repository's root) and their regression test
//! (`crates/lieba/tests/fuzz_regressions.rs`) call them: one function per
//! reader, each taking one input of bytes. Not a stable API.
//!
//! A reader of several files (a COLMAP model, a directory of `*.P` files)
//! takes one input cut at each [`SEPARATOR`]: cameras, images, points3D for
//! COLMAP (a part that is missing is an empty file), one `*.P` file per
//! part for the projection directory. Text readers decode the bytes as
//! their `read_*` function does (UTF-8, or an error naming the line).
//!
//! Besides "Ok or Err, never a panic", each checks what a successful read
//! promises: every number it returns is finite.

use super::scene::Scene;
use super::{bal, bundler, colmap, matches, text, vgg};
use crate::error::Result;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};

/// Where one input is cut into files.
pub const SEPARATOR: &[u8] = b"\n--8<--\n";

/// At most this many files in the projection directory of one input.
pub const MAX_FILES: usize = 64;

/// The name given to a single-file input in errors.
fn input() -> &'static Path {
    Path::new("fuzz-input")
}

/// `data` cut at each [`SEPARATOR`], into at most `max` parts (the last
/// keeps any further separators).
pub fn split(data: &[u8], max: usize) -> Vec<&[u8]> {
    let mut parts = Vec::new();
    let mut rest = data;
    while parts.len() + 1 < max {
        match rest.windows(SEPARATOR.len()).position(|w| w == SEPARATOR) {
            Some(at) => {
                parts.push(&rest[..at]);
                rest = &rest[at + SEPARATOR.len()..];
            }
            None => break,
        }
    }
    parts.push(rest);
    parts
}

fn decode(path: &Path, data: &[u8]) -> Result<String> {
    text::decode(path, data.to_vec())
}

fn finite(values: impl IntoIterator<Item = f64>, what: &str) {
    for v in values {
        assert!(v.is_finite(), "{what}: a reader returned {v}");
    }
}

/// `read` is true for a scene as a reader returned it, false for one
/// converted from a BAL problem, whose keypoints (shifted to a corner
/// origin) are computed and overflow for coordinates near f64::MAX
/// (docs/fuzzing.md, findings).
fn check_scene(scene: &Scene, read: bool) {
    for c in &scene.cameras {
        finite(c.params.iter().copied(), "camera parameter");
        assert_eq!(
            c.params.len(),
            c.model.num_params(),
            "camera {} has the wrong number of parameters",
            c.id
        );
    }
    for i in &scene.images {
        finite(i.q.iter().chain(&i.t).copied(), "image pose");
        if read {
            for k in &i.keypoints {
                finite(k.xy().into_iter().flatten(), "keypoint");
            }
        }
    }
    for p in &scene.points {
        finite(p.xyz.iter().copied().chain([p.error]), "point");
    }
    // The conversion that `lieba solve` makes of every scene.
    if let Ok((problem, _, _)) = scene.to_bal_problem() {
        check_bal_problem(&problem);
    }
}

fn check_bal_problem(problem: &crate::Problem<crate::BalCamera>) {
    for c in &problem.cameras {
        finite(
            c.r.iter()
                .flatten()
                .chain(&c.t)
                .chain([&c.f, &c.k1, &c.k2])
                .copied(),
            "camera",
        );
    }
    for p in &problem.points {
        finite(p.iter().copied(), "point");
    }
    for o in problem.iter_observations() {
        finite(o.xy, "observation");
        assert!((o.camera as usize) < problem.num_cameras(), "camera index");
        assert!((o.point as usize) < problem.num_points(), "point index");
    }
}

/// A BAL file.
pub fn bal(data: &[u8]) -> Result<()> {
    // Streamed, as `read_bal` reads a file: the text is not copied.
    let (problem, _warnings) = bal::read_bal_from(input(), data, data.len() as u64)?;
    check_bal_problem(&problem);
    check_scene(&Scene::from_bal(&problem), false);
    Ok(())
}

/// [`bal`] without the conversion to a scene: the reader alone (its
/// memory is what `tests/reader_memory.rs` meters; a scene of every
/// observation is the converter's, not the reader's).
pub fn bal_read(data: &[u8]) -> Result<()> {
    let (problem, _warnings) = bal::read_bal_from(input(), data, data.len() as u64)?;
    check_bal_problem(&problem);
    Ok(())
}

/// A COLMAP text model: cameras.txt, images.txt, points3D.txt.
pub fn colmap_text(data: &[u8]) -> Result<()> {
    let dir = Path::new("fuzz-model");
    let mut parts = split(data, 3);
    parts.resize(3, b"");
    let texts = [
        decode(&dir.join("cameras.txt"), parts[0])?,
        decode(&dir.join("images.txt"), parts[1])?,
        decode(&dir.join("points3D.txt"), parts[2])?,
    ];
    let scene = colmap::parse_colmap_text(dir, [&texts[0], &texts[1], &texts[2]])?;
    check_scene(&scene, true);
    Ok(())
}

/// A COLMAP binary model: cameras.bin, images.bin, points3D.bin.
pub fn colmap_binary(data: &[u8]) -> Result<()> {
    let mut parts = split(data, 3);
    parts.resize(3, b"");
    let scene =
        colmap::parse_colmap_binary(Path::new("fuzz-model"), [parts[0], parts[1], parts[2]])?;
    check_scene(&scene, true);
    Ok(())
}

/// A Bundler `bundle.out`.
pub fn bundler(data: &[u8]) -> Result<()> {
    // Streamed, as `read_bundler` reads a file: the text is not copied.
    let (scene, _warnings) = bundler::read_bundler_from(input(), data, data.len() as u64)?;
    check_scene(&scene, true);
    Ok(())
}

/// A VGG tracks file (`viff.xy`).
pub fn tracks(data: &[u8]) -> Result<()> {
    let content = decode(input(), data)?;
    let tracks = vgg::parse_tracks(input(), &content)?;
    for row in tracks.rows() {
        let row: Vec<_> = row.collect();
        assert_eq!(row.len(), tracks.num_frames, "a row of another width");
        finite(row.iter().flatten().flatten().copied(), "track");
    }
    Ok(())
}

/// Projection matrices from one file: stacked text, or MAT v5 (by its
/// header), as `read_projections` tells them apart.
pub fn projections(data: &[u8]) -> Result<()> {
    let ps = vgg::parse_projections(input(), data)?;
    assert!(!ps.is_empty());
    finite(ps.iter().flatten().flatten().copied(), "projection");
    Ok(())
}

/// A directory of `*.P` files, one per part of the input, named so that
/// name order is part order (alternately `.P` and `.p`), read by
/// `read_projections` from a fresh temporary directory.
pub fn projections_dir(data: &[u8]) -> Result<()> {
    static COUNTER: AtomicU64 = AtomicU64::new(0);
    let dir: PathBuf = std::env::temp_dir().join(format!(
        "lieba-fuzz-P-{}-{}",
        std::process::id(),
        COUNTER.fetch_add(1, Ordering::Relaxed)
    ));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).expect("a temporary directory for the *.P files");
    struct Remove<'a>(&'a Path);
    impl Drop for Remove<'_> {
        fn drop(&mut self) {
            let _ = std::fs::remove_dir_all(self.0);
        }
    }
    let _remove = Remove(&dir);
    let parts = split(data, MAX_FILES);
    for (i, part) in parts.iter().enumerate() {
        let ext = if i % 2 == 0 { "P" } else { "p" };
        std::fs::write(dir.join(format!("frame{i:03}.{ext}")), part).expect("writing a *.P file");
    }
    let ps = vgg::read_projections(&dir)?;
    assert_eq!(ps.len(), parts.len(), "one matrix per *.P file");
    finite(ps.iter().flatten().flatten().copied(), "projection");
    Ok(())
}

/// A two-view matches file.
pub fn matches(data: &[u8]) -> Result<()> {
    let content = decode(input(), data)?;
    let (pairs, lines) = matches::parse_matches(input(), &content)?;
    assert_eq!(pairs.len(), lines.len());
    finite(pairs.iter().flatten().copied(), "match");
    Ok(())
}

/// The longest error message a reader may give: a bad token is quoted
/// cut short, so no input makes a message of its own size.
pub const MAX_MESSAGE: usize = 4096;

/// `result`, after checking that an error's message is short.
pub fn bounded(result: Result<()>) -> Result<()> {
    if let Err(e) = &result {
        let n = e.to_string().len();
        assert!(n <= MAX_MESSAGE, "an error message of {n} bytes");
    }
    result
}

/// Every reader target: its name (the fuzz target's and the regression
/// directory's) and entry point.
pub const TARGETS: &[(&str, fn(&[u8]) -> Result<()>)] = &[
    ("bal", bal),
    ("colmap_text", colmap_text),
    ("colmap_bin", colmap_binary),
    ("bundler", bundler),
    ("tracks", tracks),
    ("projections_text", projections),
    ("projections_mat", projections),
    ("projections_dir", projections_dir),
    ("matches", matches),
];
