//! The sharding rule (the solve's equality with one machine is
//! tests/refine/distributed.rs).

use super::shard_of_points;

#[test]
fn camera_clusters_share_the_observations_and_points_follow_their_lowest_camera() {
    // A ring of 16 cameras, each point seen by 4 consecutive ones (wrapping
    // round): the wrapped points' lowest camera is 0, 1 or 2, so the last
    // cameras are nobody's lowest, and clusters by camera count would leave
    // the last shard empty.
    let (nc, np) = (16u32, 1600u32);
    let first: Vec<u32> = (0..np)
        .map(|a| {
            let start = a % nc;
            if start + 3 >= nc {
                0
            } else {
                start
            }
        })
        .collect();
    let length = vec![4u32; np as usize];
    for count in [1usize, 2, 3, 4, 5] {
        let shard = shard_of_points(&first, &length, nc as usize, count);
        let mut per = vec![0usize; count];
        for &k in &shard {
            per[k as usize] += 1;
        }
        let fair = np as usize / count;
        for (k, &n) in per.iter().enumerate() {
            assert!(
                n > fair / 2 && n < 2 * fair,
                "{count} shards: shard {k} has {n} points ({per:?})"
            );
        }
        // Consecutive cameras: the shards' clusters are runs.
        for w in first.iter().zip(&shard).collect::<Vec<_>>().windows(2) {
            if w[0].0 < w[1].0 {
                assert!(w[0].1 <= w[1].1);
            }
        }
    }
}

#[test]
fn a_point_no_observation_names_goes_nowhere() {
    let shard = shard_of_points(&[0, u32::MAX, 1], &[2, 0, 2], 2, 2);
    assert_eq!(shard, vec![0, u32::MAX, 1]);
}
