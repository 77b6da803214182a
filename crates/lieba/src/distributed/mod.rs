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
//! Sharding: the cameras are cut into `count` runs of consecutive indices
//! holding about equal numbers of observations (camera clusters: BAL files
//! and sequences number neighbouring cameras together), and a point goes to
//! the cluster of the lowest camera that observes it. A shard then touches
//! its cluster's cameras and the neighbours its points reach, so the
//! camera-pair blocks it returns are few. Each shard computes the same
//! assignment from one pass over the observation lines, then reads its part.

mod driver;
pub mod output;
mod shard;
pub mod wire;

pub use driver::{solve, Distributed, Interrupted, Transport};
pub use shard::{split, Shard};
pub use wire::{Op, Wire};

/// The cluster of each camera: `count` runs of consecutive cameras with
/// about equal numbers of observations.
pub fn camera_clusters(observations_per_camera: &[u64], count: usize) -> Vec<u32> {
    let total: u64 = observations_per_camera.iter().sum();
    let count = count.max(1) as u64;
    let mut done = 0u64;
    observations_per_camera
        .iter()
        .map(|&n| {
            // The cluster whose share of the observations the camera's
            // first observation falls in.
            let k = (done * count / total.max(1)).min(count - 1);
            done += n;
            k as u32
        })
        .collect()
}

/// The shard of each point: the cluster of the lowest camera observing it
/// (`first_camera`, `u32::MAX` for a point no observation names: no shard).
pub fn assign_points(first_camera: &[u32], clusters: &[u32]) -> Vec<u32> {
    first_camera
        .iter()
        .map(|&c| {
            if c == u32::MAX {
                u32::MAX
            } else {
                clusters[c as usize]
            }
        })
        .collect()
}

#[cfg(test)]
mod tests;
