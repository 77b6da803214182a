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
    let rows = text::fixed_rows::<4>(path, content, "a correspondence is x y x' y'")?;
    if rows.is_empty() {
        return Err(Error::parse(path, Location::File, "no correspondences"));
    }
    Ok((
        rows.iter().map(|r| r.1).collect(),
        rows.iter().map(|r| r.0).collect(),
    ))
}
