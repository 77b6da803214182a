//! The Oxford VGG multi-view format: a tracks file and projection matrices.
//!
//! * Tracks (`viff.xy`): one line per point, `x1 y1 x2 y2 … xM yM` in pixels
//!   for M frames, `-1 -1` where the point is not seen in that frame.
//! * Projection matrices, one 3×4 per frame, in any of: the official MATLAB
//!   file (`dino_Ps.mat`, a cell array), plain text with the 3×4 matrices
//!   stacked (3M lines of 4 numbers), or a directory of one text file per
//!   frame (`*.P`, 3 lines of 4 numbers, sorted by name).

use super::{mat, text};
use crate::error::{Error, Location, Result};
use std::path::{Path, PathBuf};

/// The tracks of a VGG sequence: per point, per frame, the pixel or
/// nothing where the point is not seen.
#[derive(Clone, Debug, PartialEq)]
pub struct Tracks {
    pub num_frames: usize,
    /// Point by frame, row-major; `[NaN, NaN]` where not seen. One flat
    /// array (16 bytes a pair) rather than a vector per row, so that a file
    /// of short rows does not cost many times its size (issue 15: 15x for
    /// rows `1 2`, now 7x with the text). Readers refuse non-finite
    /// numbers, so NaN only ever marks a gap.
    cells: Vec<[f64; 2]>,
    /// The line of the file each row came from.
    pub lines: Vec<usize>,
}

impl Tracks {
    /// Tracks from rows of `num_frames` pixels (`None`: not seen), each
    /// from the given line. Panics if a row has another width, a pixel is
    /// not finite, or `lines` is not one per row.
    pub fn new(num_frames: usize, rows: &[Vec<Option<[f64; 2]>>], lines: Vec<usize>) -> Tracks {
        assert_eq!(rows.len(), lines.len(), "one line number per row");
        let mut cells = Vec::with_capacity(rows.len() * num_frames);
        for row in rows {
            assert_eq!(row.len(), num_frames, "a row of another width");
            cells.extend(row.iter().map(|xy| match xy {
                Some(xy) => {
                    assert!(xy.iter().all(|v| v.is_finite()), "a non-finite pixel");
                    *xy
                }
                None => GAP,
            }));
        }
        Tracks {
            num_frames,
            cells,
            lines,
        }
    }

    /// The number of tracks (points).
    pub fn num_points(&self) -> usize {
        self.lines.len()
    }

    /// Track `point`'s pixel in each frame, `None` where not seen.
    pub fn row(&self, point: usize) -> impl Iterator<Item = Option<[f64; 2]>> + Clone + '_ {
        let at = point * self.num_frames;
        self.cells[at..at + self.num_frames]
            .iter()
            .map(|xy| (!xy[0].is_nan()).then_some(*xy))
    }

    /// Every track, in order.
    pub fn rows(&self) -> impl Iterator<Item = impl Iterator<Item = Option<[f64; 2]>> + '_> {
        (0..self.num_points()).map(|p| self.row(p))
    }
}

/// The mark of a frame where a track is not seen.
const GAP: [f64; 2] = [f64::NAN, f64::NAN];

/// Reads a tracks file. Every line must have the same even number of
/// fields; a pair is missing only when both are −1.
pub fn read_tracks(path: &Path) -> Result<Tracks> {
    let content = text::read_to_string(path)?;
    parse_tracks(path, &content)
}

/// Parses the text of a tracks file; `path` names it in errors.
pub fn parse_tracks(path: &Path, content: &str) -> Result<Tracks> {
    // Rows are counted first so that the arrays are allocated once, at
    // their size.
    let num_rows = text::data_lines(content).count();
    let mut cells = Vec::new();
    let mut lines = Vec::with_capacity(num_rows);
    let mut width = None;
    let mut buf = Vec::new();
    for (line_no, line) in text::data_lines(content) {
        text::numbers(path, line_no, line, &mut buf)?;
        let w = match width {
            Some(w) => w,
            None => {
                width = Some(buf.len());
                // A row of w fields takes at least 2w bytes, so a file
                // holds at most (len + 1) / 4 pairs whatever its first
                // line claims.
                let pairs = num_rows.saturating_mul(buf.len() / 2);
                cells.reserve_exact(pairs.min((content.len() + 1) / 4));
                buf.len()
            }
        };
        if buf.len() != w {
            return Err(Error::parse(
                path,
                Location::Line(line_no),
                format!(
                    "{}, but the first track line has {w}",
                    text::count(buf.len(), "field", "fields")
                ),
            ));
        }
        if w % 2 != 0 {
            return Err(Error::parse(
                path,
                Location::Line(line_no),
                format!(
                    "{}: expected x y pairs (an even count)",
                    text::count(w, "field", "fields")
                ),
            ));
        }
        for (frame, xy) in buf.chunks_exact(2).enumerate() {
            let missing = (xy[0] == -1.0, xy[1] == -1.0);
            cells.push(match missing {
                (true, true) => GAP,
                (false, false) => [xy[0], xy[1]],
                _ => {
                    return Err(Error::parse(
                        path,
                        Location::Line(line_no),
                        format!(
                            "frame {}: ({}, {}) is half missing (-1 marks both coordinates)",
                            frame + 1,
                            xy[0],
                            xy[1]
                        ),
                    ))
                }
            });
        }
        lines.push(line_no);
    }
    let num_frames = width.unwrap_or(0) / 2;
    if lines.is_empty() || num_frames == 0 {
        return Err(Error::parse(path, Location::File, "no tracks in the file"));
    }
    Ok(Tracks {
        num_frames,
        cells,
        lines,
    })
}

/// Reads projection matrices from a MAT file, a stacked text file or a
/// directory of per-frame `*.P` files, by what `path` is.
pub fn read_projections(path: &Path) -> Result<Vec<[[f64; 4]; 3]>> {
    if path.is_dir() {
        return read_projection_dir(path);
    }
    let bytes = std::fs::read(path).map_err(|e| Error::io(path, e))?;
    parse_projections(path, &bytes)
}

/// Parses projection matrices from a MAT file's or a text file's bytes;
/// `path` names it in errors.
pub fn parse_projections(path: &Path, bytes: &[u8]) -> Result<Vec<[[f64; 4]; 3]>> {
    if bytes.starts_with(b"MATLAB 5.0 MAT-file") {
        return mat::read_projection_cells(bytes, None).map_err(|e| e.in_file(path));
    }
    let content = std::str::from_utf8(bytes)
        .map_err(|_| Error::parse(path, Location::File, "neither a MAT file nor UTF-8 text"))?;
    read_projection_text(path, content)
}

/// Stacked 3×4 matrices: 3M data lines of 4 numbers.
fn read_projection_text(path: &Path, content: &str) -> Result<Vec<[[f64; 4]; 3]>> {
    let mut out = Vec::with_capacity(text::data_lines(content).count() / 3);
    let mut current = [[0.0; 4]; 3];
    let mut row = 0;
    let mut last_line = 0;
    text::for_each_row::<4>(
        path,
        content,
        "a projection-matrix row has 4",
        |line_no, values| {
            current[row] = values;
            row += 1;
            if row == 3 {
                out.push(current);
                row = 0;
            }
            last_line = line_no;
        },
    )?;
    if row != 0 {
        return Err(Error::parse(
            path,
            Location::Line(last_line),
            format!(
                "the file ends inside matrix {} after {row} of its 3 rows",
                out.len() + 1
            ),
        ));
    }
    if out.is_empty() {
        return Err(Error::parse(path, Location::File, "no projection matrices"));
    }
    Ok(out)
}

/// One `*.P` file per frame (3×4, whitespace separated), in name order.
fn read_projection_dir(dir: &Path) -> Result<Vec<[[f64; 4]; 3]>> {
    let entries = std::fs::read_dir(dir).map_err(|e| Error::io(dir, e))?;
    let mut files: Vec<PathBuf> = Vec::new();
    for e in entries {
        let p = e.map_err(|e| Error::io(dir, e))?.path();
        if p.extension().is_some_and(|x| x.eq_ignore_ascii_case("p")) {
            files.push(p);
        }
    }
    files.sort();
    if files.is_empty() {
        return Err(Error::parse(
            dir,
            Location::File,
            "no *.P files in the directory",
        ));
    }
    let mut out = Vec::with_capacity(files.len());
    for f in &files {
        let content = text::read_to_string(f)?;
        let ms = read_projection_text(f, &content)?;
        if ms.len() != 1 {
            return Err(Error::parse(
                f,
                Location::File,
                format!(
                    "{}: a per-frame file holds one",
                    text::count(ms.len(), "matrix", "matrices")
                ),
            ));
        }
        out.push(ms[0]);
    }
    Ok(out)
}
