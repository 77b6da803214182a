//! Exact Levenberg–Marquardt over shards of the points (docs/distributed.md).
//!
//! The points, and with them almost all of the memory and the work, split
//! cleanly: each shard holds some points and all their observations, and
//! per trial evaluates its residuals, eliminates its points and returns its
//! part of the reduced camera system — the blocks of the cameras and camera
//! pairs its points see. The driver sums the parts in shard order, solves
//! the reduced system and sends the camera step back; the shards
//! back-substitute their point steps. The camera side of the trial is the
//! single-machine one (`lm/trial.rs`), over a [`crate::lm::points::PointSide`]
//! whose calls are requests to the shards, so the accept/reject decisions,
//! the damping and the stop are the same code; only the order of the sums
//! over the points differs from a solve on one machine.
//!
//! The transport is the caller's ([`Transport`]): the Python package's
//! `lieba.distributed` runs the shards as Ray actors.
//!
//! Sharding ([`shard_of_points`]): the cameras are cut into `count` runs of
//! consecutive indices (camera clusters: BAL files and sequences number
//! neighbouring cameras together), and a point goes to the cluster of the
//! lowest camera that observes it; the runs are chosen so that each
//! cluster gets about the same number of observations. A shard then touches
//! its cluster's cameras and the neighbours its points reach, so the
//! camera-pair blocks it returns are few. Each shard computes the same
//! assignment from one pass over the observation lines, then reads its part
//! (a BAL file), or reads the model and keeps its part of the problem (a
//! COLMAP model). Cameras that share parameters are folded by the driver,
//! from the layout the shards report.

mod driver;
pub mod output;
mod shard;
pub mod wire;

pub use driver::{solve, solve_model, Distributed, Transport};
pub use shard::{split, Shard};
pub use wire::Op;

/// The shard of each point: the cameras are cut into `count` runs of
/// consecutive indices (camera clusters) holding about equal numbers of
/// observations of the points whose lowest camera they are, and a point
/// goes to the cluster of its lowest camera (`first_camera`; `u32::MAX`, a
/// point no observation names, goes nowhere: `u32::MAX`). `track_length`
/// is each point's number of observations.
pub fn shard_of_points(
    first_camera: &[u32],
    track_length: &[u32],
    num_cameras: usize,
    count: usize,
) -> Vec<u32> {
    let mut weight = vec![0u64; num_cameras];
    for (&c, &n) in first_camera.iter().zip(track_length) {
        if c != u32::MAX {
            weight[c as usize] += u64::from(n);
        }
    }
    // Greedy runs: a run closes before a camera when adding it would
    // overshoot the run's share of the weight left by more than half the
    // camera's weight, or when the cameras with weight left are just
    // enough for one per remaining run (so that no shard is empty while
    // there are cameras enough).
    let total: u64 = weight.iter().sum();
    let mut positive_from = vec![0usize; num_cameras + 1];
    for c in (0..num_cameras).rev() {
        positive_from[c] = positive_from[c + 1] + usize::from(weight[c] > 0);
    }
    let mut cluster = vec![0u32; num_cameras];
    let (mut k, mut run, mut before_run, mut done) = (0usize, 0u64, 0u64, 0u64);
    for c in 0..num_cameras {
        let w = weight[c];
        if w > 0 && run > 0 && k + 1 < count {
            let share = (total - before_run) as f64 / (count - k) as f64;
            let must = positive_from[c] <= count - k - 1;
            if must || run as f64 + w as f64 / 2.0 > share {
                k += 1;
                run = 0;
                before_run = done;
            }
        }
        cluster[c] = k as u32;
        run += w;
        done += w;
    }
    first_camera
        .iter()
        .map(|&c| {
            if c == u32::MAX {
                u32::MAX
            } else {
                cluster[c as usize]
            }
        })
        .collect()
}

#[cfg(test)]
mod tests;
