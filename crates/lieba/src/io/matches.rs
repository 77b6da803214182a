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
    let mut out = Vec::new();
    let mut lines = Vec::new();
    let mut buf = Vec::new();
    for (line_no, line) in text::data_lines(content) {
        text::numbers(path, line_no, line, &mut buf)?;
        if buf.len() != 4 {
            return Err(Error::parse(
                path,
                Location::Line(line_no),
                format!("{} numbers: a correspondence is x y x' y'", buf.len()),
            ));
        }
        out.push([buf[0], buf[1], buf[2], buf[3]]);
        lines.push(line_no);
    }
    if out.is_empty() {
        return Err(Error::parse(path, Location::File, "no correspondences"));
    }
    Ok((out, lines))
}
