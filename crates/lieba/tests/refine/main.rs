//! The solves of whole models, in one test binary: COLMAP models in every
//! camera model, and rigs (`colmap`), and the distributed solve against the
//! one-machine solve (`distributed`). Both instantiate the solver for
//! several camera types, so they share one build (as two binaries each cost
//! about as much to compile as the library).

mod colmap;
mod distributed;
