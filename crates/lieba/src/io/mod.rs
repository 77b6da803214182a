//! Reading and writing problems, one file per format.

pub(crate) mod atomic;
pub(crate) mod bal;
pub(crate) mod bundler;
pub(crate) mod colmap;
pub(crate) mod colmap_problem;
pub(crate) mod format;
#[doc(hidden)]
pub mod fuzzing;
pub(crate) mod mat;
pub(crate) mod matches;
pub(crate) mod npz;
pub(crate) mod output;
pub mod rigs;
pub(crate) mod scene;
pub(crate) mod text;
pub(crate) mod unit;
pub(crate) mod vgg;

use crate::error::Result;

pub use bal::{looks_like_bal, parse_bal, read_bal, read_bal_from, write_bal};
pub use bundler::{looks_like_bundler, parse_bundler, read_bundler, write_bundler};
pub use colmap::{
    is_colmap_dir, read_colmap_binary, read_colmap_text, write_colmap_binary, write_colmap_text,
};
pub use colmap_problem::{
    scene_model, visit_colmap, ColmapKind, ColmapProblem, ImageCamera, VisitColmap,
};
pub use format::{
    conversion_warnings, read_scene, write_ply, write_scene, write_scene_with, Format,
};
pub use matches::{parse_matches, read_matches};
pub use npz::{write_npz, NpyArray};
pub use output::write_reconstruction;
pub use scene::{
    matrix_to_quaternion, quaternion_to_matrix, BalMapping, ColmapModel, Invented, Keypoint,
    Reprojection, Scene, SceneCamera, SceneImage, ScenePoint, TrackElement,
};
pub use unit::{write_dir, MODEL_FILES};
pub use vgg::{parse_projections, parse_tracks, read_projections, read_tracks, Tracks};

/// Writes a file atomically: a temporary name in the same directory, then a
/// rename.
pub fn write_atomic(path: &std::path::Path, contents: &[u8]) -> Result<()> {
    atomic::write(path, contents)
}

/// Checks that an output can be written — a file (`directory` false) or a
/// directory that will be created if needed — by creating and removing a
/// file beside it, so that a solve is not spent on an output that fails.
pub fn probe_output(path: &std::path::Path, directory: bool) -> Result<()> {
    atomic::probe(path, directory)
}
