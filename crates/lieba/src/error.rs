//! Errors. Every failure on user input is one of these, carrying where it
//! happened; nothing on user input panics.

use std::path::PathBuf;

/// Where in an input a problem was found.
#[derive(Debug, Clone, PartialEq)]
pub enum Location {
    /// A line of a text file (1-based).
    Line(usize),
    /// A byte offset into a binary file.
    Byte(usize),
    /// The file as a whole.
    File,
}

impl std::fmt::Display for Location {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Location::Line(l) => write!(f, "line {l}"),
            Location::Byte(b) => write!(f, "byte {b}"),
            Location::File => write!(f, "file"),
        }
    }
}

#[derive(Debug, thiserror::Error)]
pub enum Error {
    #[error("{}: {source}", path.display())]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("{}: {at}: {message}", path.display())]
    Parse {
        path: PathBuf,
        at: Location,
        message: String,
    },
    /// The problem as given cannot be solved (e.g. a singular projection
    /// matrix, a frame without a camera, a degenerate gauge).
    #[error("invalid problem: {0}")]
    InvalidProblem(String),
    /// An option has a value outside its domain.
    #[error("invalid option: {0}")]
    InvalidOption(String),
}

impl Error {
    pub(crate) fn parse(path: &std::path::Path, at: Location, message: impl Into<String>) -> Self {
        Error::Parse {
            path: path.to_path_buf(),
            at,
            message: message.into(),
        }
    }

    pub(crate) fn io(path: &std::path::Path, source: std::io::Error) -> Self {
        Error::Io {
            path: path.to_path_buf(),
            source,
        }
    }
}

pub type Result<T> = std::result::Result<T, Error>;
