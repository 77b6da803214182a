//! The solves of whole models, in one test binary: COLMAP models in every
//! camera model and rig (`colmap`), and the distributed solve against the
//! one-machine solve (`distributed`). Both instantiate the solver for every
//! camera model, so they share one build (a test binary each cost as much
//! to compile as the library).

mod colmap;
mod distributed;
