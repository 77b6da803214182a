//! Reading and writing problems, one file per format.

pub(crate) mod atomic;
pub(crate) mod bal;
pub(crate) mod mat;
pub(crate) mod matches;
pub(crate) mod output;
pub(crate) mod text;
pub(crate) mod vgg;

pub use bal::{looks_like_bal, parse_bal, read_bal, write_bal};
pub use matches::{parse_matches, read_matches};
pub use output::write_reconstruction;
pub use vgg::{parse_projections, parse_tracks, read_projections, read_tracks, Tracks};

/// Writes a file atomically: a temporary name in the same directory, then a
/// rename.
pub fn write_atomic(path: &std::path::Path, contents: &[u8]) -> crate::Result<()> {
    atomic::write(path, contents)
}
