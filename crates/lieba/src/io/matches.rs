//! Two-view correspondences: one per line, `x y x' y'` in pixels
//! (blank lines and `#` comments skipped).

use super::text;
use crate::error::{Error, Location, Result};
use std::path::Path;

/// Reads a matches file: the pixel pairs and the line each came from.
pub fn read_matches(path: &Path) -> Result<(Vec<[f64; 4]>, Vec<usize>)> {
    let content = text::read_to_string(path)?;
    parse_matches(path, &content)
}

/// Parses the text of a matches file; `path` names it in errors.
pub fn parse_matches(path: &Path, content: &str) -> Result<(Vec<[f64; 4]>, Vec<usize>)> {
    // Counted first: each array is allocated once, at its size.
    let n = text::data_lines(content).count();
    let (mut rows, mut lines) = (Vec::with_capacity(n), Vec::with_capacity(n));
    text::for_each_row::<4>(
        path,
        content,
        "a correspondence is x y x' y'",
        |line, row| {
            rows.push(row);
            lines.push(line);
        },
    )?;
    if rows.is_empty() {
        return Err(Error::parse(path, Location::File, "no correspondences"));
    }
    Ok((rows, lines))
}
