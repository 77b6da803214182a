//! Whitespace-separated numbers, line by line, with errors that name the
//! file, line and column.

use crate::error::{Error, Location, Result};
use std::path::Path;

/// Reads a whole file as UTF-8 text.
pub fn read_to_string(path: &Path) -> Result<String> {
    let bytes = std::fs::read(path).map_err(|e| Error::io(path, e))?;
    decode(path, bytes)
}

/// A file's bytes as UTF-8 text; `path` names it in errors.
pub fn decode(path: &Path, bytes: Vec<u8>) -> Result<String> {
    String::from_utf8(bytes).map_err(|e| {
        let line = 1 + e.as_bytes()[..e.utf8_error().valid_up_to()]
            .iter()
            .filter(|&&b| b == b'\n')
            .count();
        Error::parse(path, Location::Line(line), "not UTF-8 text")
    })
}

/// The finite numbers of one line; `Err` names the column of the first bad
/// field.
pub fn numbers(path: &Path, line_no: usize, line: &str, out: &mut Vec<f64>) -> Result<()> {
    out.clear();
    for (col, field) in line.split_whitespace().enumerate() {
        let v: f64 = field.parse().map_err(|_| {
            Error::parse(
                path,
                Location::Line(line_no),
                format!("field {} '{}' is not a number", col + 1, truncate(field)),
            )
        })?;
        if !v.is_finite() {
            return Err(Error::parse(
                path,
                Location::Line(line_no),
                format!(
                    "field {} is {}, not a finite number",
                    col + 1,
                    truncate(field)
                ),
            ));
        }
        out.push(v);
    }
    Ok(())
}

/// Calls `row` with (line number, numbers) of every data line, each
/// exactly `N` finite numbers; `expected` completes the error "K numbers:
/// …" (e.g. "a correspondence is x y x' y'"). Callers build their result
/// as they go, so no intermediate copy of the rows is held.
pub fn for_each_row<const N: usize>(
    path: &Path,
    content: &str,
    expected: &str,
    mut row: impl FnMut(usize, [f64; N]),
) -> Result<()> {
    let mut buf = Vec::with_capacity(N);
    for (line_no, line) in data_lines(content) {
        numbers(path, line_no, line, &mut buf)?;
        let values: [f64; N] = buf.as_slice().try_into().map_err(|_| {
            Error::parse(
                path,
                Location::Line(line_no),
                format!("{}: {expected}", count(buf.len(), "number", "numbers")),
            )
        })?;
        row(line_no, values);
    }
    Ok(())
}

/// The data lines of a text read as a stream: `next` yields (1-based line
/// number, text) of each line that is not blank or a `#` comment, reusing
/// one buffer, so that a file is never held whole. A line that is not
/// UTF-8 is an error naming it.
pub struct DataLines<'p, R> {
    path: &'p Path,
    reader: R,
    line: String,
    line_no: usize,
}

impl<'p, R: std::io::BufRead> DataLines<'p, R> {
    pub fn new(path: &'p Path, reader: R) -> Self {
        Self::after(path, reader, 0)
    }

    /// As `new`, for a reader that has already read `lines` lines (they
    /// count in the line numbers).
    pub fn after(path: &'p Path, reader: R, lines: usize) -> Self {
        DataLines {
            path,
            reader,
            line: String::new(),
            line_no: lines,
        }
    }

    /// The next data line, or `None` at the end.
    #[allow(clippy::should_implement_trait)]
    pub fn next(&mut self) -> Result<Option<(usize, &str)>> {
        loop {
            self.line.clear();
            self.line_no += 1;
            let n = self.reader.read_line(&mut self.line).map_err(|e| {
                if e.kind() == std::io::ErrorKind::InvalidData {
                    Error::parse(self.path, Location::Line(self.line_no), "not UTF-8 text")
                } else {
                    Error::io(self.path, e)
                }
            })?;
            if n == 0 {
                return Ok(None);
            }
            if is_data(&self.line) {
                let l = self.line.trim_end_matches(['\n', '\r']);
                return Ok(Some((self.line_no, l)));
            }
        }
    }
}

/// Lines that carry data: not blank, not a `#` comment. Yields (1-based
/// line number, text).
pub fn data_lines(text: &str) -> impl Iterator<Item = (usize, &str)> {
    text.lines()
        .enumerate()
        .map(|(i, l)| (i + 1, l))
        .filter(|(_, l)| is_data(l))
}

/// Whether a line carries data: not blank, not a `#` comment.
pub fn is_data(line: &str) -> bool {
    let t = line.trim();
    !t.is_empty() && !t.starts_with('#')
}

/// A field as quoted in an error message: its first 24 characters, then
/// "…" if there are more (a binary file read as text has very long ones).
pub(crate) fn truncate(s: &str) -> String {
    if s.chars().count() > 24 {
        format!("{}…", s.chars().take(24).collect::<String>())
    } else {
        s.to_string()
    }
}

/// "1 camera", "2 cameras": `n` with the noun in the number it takes.
pub(crate) fn count(n: usize, one: &str, many: &str) -> String {
    format!("{n} {}", if n == 1 { one } else { many })
}

/// The word of `one` or `many` that agrees with `n` ("is" or "are").
pub(crate) fn agree<'a>(n: usize, one: &'a str, many: &'a str) -> &'a str {
    if n == 1 {
        one
    } else {
        many
    }
}
