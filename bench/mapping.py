"""lieba's incremental mapper (lieba.mapping) against COLMAP's
(pycolmap.incremental_mapping) on databases synthesized by pycolmap.

A scene is pycolmap.synthesize_dataset's (SIMPLE_RADIAL cameras, 1024x768,
f 1280, k 0.05; one camera shared by every image, or one camera per image),
its observations pruned to tracks of --track-length images
(SyntheticDatasetOptions.track_length), Gaussian noise of --noise px on the
keypoints (pycolmap.synthesize_noise). pycolmap writes dense two-view
geometries (every point matched in every pair, whatever track_length says,
and no outlier among the inlier matches: the outliers of inlier_match_ratio
stay in the raw matches), so the matches are rewritten from the pruned
ground truth: a pair's inlier matches are the keypoints of the points both
images observe, plus --outliers × as many random keypoint pairs (wrong
matches that passed verification); pairs with fewer than 15 are dropped.

For each database, with --threads each (2 by default) and one random seed:
  colmap     pycolmap.incremental_mapping, twice (its run-to-run spread)
  re+colmap  lieba.mapping with bundle_adjuster="colmap" (COLMAP's BA timed
             inside the same pipeline: its share of the mapping time)
  re+lieba   lieba.mapping with bundle_adjuster="lieba"
and per run: total time, time in global / local bundle adjustment,
registered images, RMS reprojection error (over every observation),
camera-centre and rotation errors against the ground truth after a
similarity alignment (pycolmap.align_reconstructions_via_proj_centers, then
the median and max over the registered images).

    nice -n 10 python bench/mapping.py --images 100 --cameras shared per-image
    nice -n 10 python bench/mapping.py --images 300 --cameras shared
"""
from __future__ import annotations

import argparse
import json
import os
import shutil
import sys
import tempfile
import time

import numpy as np
import pycolmap


def synthesize(directory, num_images, shared, num_points, track_length, noise, outliers, seed):
    """A database in directory/database.db and the ground truth in directory/gt."""
    os.makedirs(directory, exist_ok=True)
    path = os.path.join(directory, "database.db")
    if os.path.exists(path):
        os.remove(path)
    pycolmap.set_random_seed(seed)
    o = pycolmap.SyntheticDatasetOptions()
    o.num_rigs, o.num_frames_per_rig = (1, num_images) if shared else (num_images, 1)
    o.num_cameras_per_rig = 1
    o.num_points3D = num_points
    o.track_length = track_length
    o.num_points2D_without_point3D = 50
    db = pycolmap.Database.open(path)
    gt = pycolmap.synthesize_dataset(o, db)
    n = pycolmap.SyntheticNoiseOptions()
    n.point2D_stddev = noise
    pycolmap.synthesize_noise(n, gt, db)
    rng = np.random.default_rng(seed)
    # point3D id -> [(image id, keypoint index)] of the pruned ground truth
    tracks = {}
    for image_id, image in gt.images.items():
        for k, p in enumerate(image.points2D):
            if p.has_point3D():
                tracks.setdefault(p.point3D_id, []).append((image_id, k))
    pairs = {}
    for obs in tracks.values():
        obs.sort()
        for a in range(len(obs)):
            for b in range(a + 1, len(obs)):
                pairs.setdefault((obs[a][0], obs[b][0]), []).append((obs[a][1], obs[b][1]))
    num_keypoints = {i: len(im.points2D) for i, im in gt.images.items()}
    template = None
    for (i, j) in [(1, 2)]:
        template = db.read_two_view_geometry(i, j)
    db.clear_matches()
    db.clear_two_view_geometries()
    kept = wrong = 0
    for (i, j), matches in sorted(pairs.items()):
        m = np.array(matches, dtype=np.uint32)
        k = int(round(outliers * len(m)))
        if k:
            bad = np.stack([rng.integers(0, num_keypoints[i], k),
                            rng.integers(0, num_keypoints[j], k)], axis=1).astype(np.uint32)
            m = np.concatenate([m, bad])
            wrong += k
        if len(m) < 15:
            continue
        kept += 1
        tvg = pycolmap.TwoViewGeometry()
        tvg.config = template.config
        tvg.inlier_matches = m
        db.write_matches(i, j, m)
        db.write_two_view_geometry(i, j, tvg)
    db.close()
    gt_dir = os.path.join(directory, "gt")
    shutil.rmtree(gt_dir, ignore_errors=True)
    os.makedirs(gt_dir)
    gt.write(gt_dir)
    return {"images": num_images, "cameras": len(gt.cameras), "points": num_points,
            "observations": gt.compute_num_observations(), "pairs": kept,
            "outlier_matches": wrong}
