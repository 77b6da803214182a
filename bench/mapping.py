"""lieba's incremental mapper (lieba.mapping) against COLMAP's
(pycolmap.incremental_mapping) on databases synthesized by pycolmap
(docs/mapping.md has the figures).

A scene is pycolmap.synthesize_dataset's (SIMPLE_RADIAL cameras, 1024x768,
f 1280, k 0.05; one camera shared by every image, or one camera per image;
--points-per-image × images points, every one visible in every image),
each point then tracked over a window of --track-length consecutive images
(cyclically in image id order), Gaussian noise of --noise px on the
keypoints (pycolmap.synthesize_noise). pycolmap writes every point matched
in every pair it matches (SyntheticDatasetOptions.track_length prunes the
ground truth's observations, not the matches) and no outlier among the
verified matches (inlier_match_ratio's outliers stay in the raw matches),
so the matches are rewritten from the windows: a pair's verified matches
are the keypoints of the points both images track, plus --outliers × as
many random keypoint pairs (wrong matches that passed verification); pairs
with fewer than 15 are dropped.

For each database, with --threads each (2 by default) and one random seed:
  colmap     pycolmap.incremental_mapping, twice (its run-to-run spread)
  re+colmap  lieba.mapping with bundle_adjuster="colmap" (COLMAP's bundle
             adjustments timed inside the same pipeline: their share of
             COLMAP's mapping time, and the like-for-like comparison)
  re+lieba   lieba.mapping with bundle_adjuster="lieba"
and per run: total time, time in global / local bundle adjustment,
registered images (of the largest model), RMS reprojection error over
every observation, camera-centre errors (as a fraction of the ground
truth's camera extent) and rotation errors (degrees) against the ground
truth after the least-squares similarity of the centres
(pycolmap.estimate_sim3d), median and max over the registered images. A
"# floors" line per scene checks the issue's floors.

    nice -n 10 python bench/mapping.py --images 100 300 --cameras shared per-image \
        --work /tmp/bench --reuse --json rows.jsonl
"""
from __future__ import annotations

import argparse
import json
import math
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
    o.track_length = -1  # every point in every image; pruned below
    o.num_points2D_without_point3D = 50
    # pycolmap writes every point's match in every pair it matches (and the
    # matches are rewritten below): CHAINED keeps that to consecutive pairs
    # (EXHAUSTIVE takes 7 minutes for 300 images).
    o.match_config = pycolmap.SyntheticDatasetMatchConfig.CHAINED
    db = pycolmap.Database.open(path)
    gt = pycolmap.synthesize_dataset(o, db)
    n = pycolmap.SyntheticNoiseOptions()
    n.point2D_stddev = noise
    pycolmap.synthesize_noise(n, gt, db)
    rng = np.random.default_rng(seed)
    # Each point is tracked over a window of track_length consecutive
    # images (cyclically, in image id order), as in a video or a walk
    # around: point3D id -> [(image id, keypoint index)].
    image_ids = sorted(gt.images)
    keypoint = {i: {p.point3D_id: k for k, p in enumerate(gt.images[i].points2D)
                    if p.has_point3D()} for i in image_ids}
    tracks = {}
    for point_id in sorted(gt.points3D):
        start = int(rng.integers(len(image_ids)))
        window = sorted(image_ids[(start + k) % len(image_ids)] for k in range(track_length))
        tracks[point_id] = [(i, keypoint[i][point_id]) for i in window if point_id in keypoint[i]]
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
            "observations": sum(len(t) for t in tracks.values()), "pairs": kept,
            "outlier_matches": wrong}


def rms(rec):
    """sqrt(mean squared reprojection error) over every observation."""
    total, n = 0.0, 0
    for image_id in rec.reg_image_ids():
        image = rec.images[image_id]
        camera = rec.cameras[image.camera_id]
        pose = image.cam_from_world()
        ids = [(p.point3D_id, p.xy) for p in image.points2D if p.has_point3D()]
        if not ids:
            continue
        xyz = np.array([rec.points3D[i].xyz for i, _ in ids])
        obs = np.array([xy for _, xy in ids])
        cam = (pose.matrix()[:, :3] @ xyz.T).T + pose.matrix()[:, 3]
        proj = np.array(camera.img_from_cam(cam))
        total += float(np.sum((proj - obs) ** 2))
        n += len(ids)
    return math.sqrt(total / n) if n else float("nan")


def pose_errors(rec, gt):
    """Camera centres' and rotations' errors against the ground truth after
    the least-squares similarity (pycolmap.estimate_sim3d) of the centres:
    (median, max) of the centre errors as a fraction of the ground truth's
    camera extent (its centres' RMS distance from their mean), (median,
    max) of the rotation errors in degrees."""
    ids = sorted(i for i in rec.reg_image_ids() if gt.exists_image(i))
    c_rec = np.array([rec.images[i].projection_center() for i in ids])
    c_gt = np.array([gt.images[i].projection_center() for i in ids])
    sim = pycolmap.estimate_sim3d(c_rec, c_gt)
    m = sim.matrix()
    s = float(sim.scale)
    r_s = m[:, :3] / s
    moved = (m[:, :3] @ c_rec.T).T + m[:, 3]
    extent = float(np.sqrt(np.mean(np.sum((c_gt - c_gt.mean(0)) ** 2, axis=1))))
    centre = np.linalg.norm(moved - c_gt, axis=1) / extent
    angles = []
    for i in ids:
        r_rec = rec.images[i].cam_from_world().rotation.matrix() @ r_s.T
        r_gt = gt.images[i].cam_from_world().rotation.matrix()
        c = (np.trace(r_rec @ r_gt.T) - 1) / 2
        angles.append(math.degrees(math.acos(max(-1.0, min(1.0, c)))))
    return (float(np.median(centre)), float(centre.max()),
            float(np.median(angles)), float(np.max(angles)))


def run(kind, database, gt, work, threads, seed):
    out = os.path.join(work, kind)
    shutil.rmtree(out, ignore_errors=True)
    o = pycolmap.IncrementalPipelineOptions()
    o.num_threads = threads
    o.random_seed = seed
    o.extract_colors = False
    stats = {}
    t = time.perf_counter()
    if kind.startswith("colmap"):
        models = pycolmap.incremental_mapping(database, work, out, o)
    else:
        import lieba.mapping
        models = lieba.mapping.incremental_mapping(
            database, work, out, o, bundle_adjuster=kind.split("+")[1], quiet=True, stats=stats)
    total = time.perf_counter() - t
    best = max(models.values(), key=lambda r: r.num_reg_images()) if models else None
    row = {"run": kind, "seconds": total, "models": len(models),
           "registered": best.num_reg_images() if best else 0,
           "points": best.num_points3D() if best else 0,
           "observations": best.compute_num_observations() if best else 0}
    if stats:
        row.update(global_ba_seconds=stats["global_seconds"], global_bas=len(stats["global"]),
                   local_ba_seconds=stats["local_seconds"], local_bas=len(stats["local"]))
    if best:
        row["rms_px"] = rms(best)
        (row["centre_median"], row["centre_max"], row["rotation_median_deg"],
         row["rotation_max_deg"]) = pose_errors(best, gt)
    print(json.dumps(row), flush=True)
    return row


def local_probe(model_dir, threads, images=(30, 90, 150, 210, 270)):
    """What a local BA by lieba would cost, on a mapped model: for each
    image of `images`, its local bundle (the 5 images sharing the most
    points with it, as FindLocalBundle's 6), a model of those images and
    their points seen twice or more built from pycolmap's objects, lieba's
    call on it (COLMAP's local BA options: soft L1, the three-points gauge,
    the camera held) and Ceres' solve of the same model with pycolmap's
    bundle adjuster. Prints the seconds of each part and their medians."""
    import collections
    import statistics

    import lieba.colmap
    from lieba import _lieba
    rec = pycolmap.Reconstruction(model_dir)
    o = pycolmap.IncrementalPipelineOptions()
    o.num_threads = threads
    local = o.get_local_bundle_adjustment()
    columns = collections.defaultdict(list)
    scratch = tempfile.mkdtemp(prefix="lieba-local-", dir="/dev/shm" if os.path.isdir("/dev/shm") else None)
    for x in images:
        if not rec.exists_image(x):
            continue
        t = {}
        shared = collections.Counter()
        for p in rec.images[x].get_observation_points2D():
            for el in rec.points3D[p.point3D_id].track.elements:
                if el.image_id != x:
                    shared[el.image_id] += 1
        config = [x] + [i for i, _ in shared.most_common(5)]
        t0 = time.perf_counter()
        sub = pycolmap.Reconstruction()
        cid = rec.images[x].camera_id
        for c in {rec.images[i].camera_id for i in config}:
            sub.add_camera_with_trivial_rig(rec.cameras[c])
        tracks = collections.defaultdict(list)
        for i in config:
            obs = rec.images[i].get_observation_points2D()
            for k, p in enumerate(obs):
                tracks[p.point3D_id].append((i, k))
            image = pycolmap.Image(rec.images[i].name, np.array([p.xy for p in obs]),
                                   rec.images[i].camera_id, i)
            sub.add_image_with_trivial_frame(image, rec.images[i].cam_from_world())
        for pid, els in tracks.items():
            if len(els) > 1:
                track = pycolmap.Track()
                track.add_elements([pycolmap.TrackElement(i, k) for i, k in els])
                sub.add_point3D(rec.points3D[pid].xyz, track)
        t["build"] = time.perf_counter() - t0
        src, dst = os.path.join(scratch, f"{x}-in"), os.path.join(scratch, f"{x}-out")
        os.makedirs(src)
        t0 = time.perf_counter()
        sub.write_binary(src)
        t["write"] = time.perf_counter() - t0
        settings = lieba.colmap.options_from_pycolmap(local)
        settings.update(gauge="three-points", function_tolerance=1e-6,
                        constant_cameras=sorted({rec.images[i].camera_id for i in config}))
        t0 = time.perf_counter()
        summary, _, _ = _lieba.solve_colmap(src, dst, settings, "colmap-bin", None)
        t["lieba_call"] = time.perf_counter() - t0
        summary = json.loads(summary)
        t["lieba_solve"] = summary["seconds"]["total"]
        t0 = time.perf_counter()
        solved = pycolmap.Reconstruction(dst)
        for i in config:
            solved.images[i].cam_from_world()
        for p in solved.points3D.values():
            p.xyz  # noqa: B018 - the copy back's reads
        t["read_back"] = time.perf_counter() - t0
        copy = pycolmap.Reconstruction(sub)
        cfg = pycolmap.BundleAdjustmentConfig()
        for i in config:
            cfg.add_image(i)
        for c in {rec.images[i].camera_id for i in config}:
            cfg.set_constant_cam_intrinsics(c)
        cfg.fix_gauge(pycolmap.BundleAdjustmentGauge.THREE_POINTS)
        t0 = time.perf_counter()
        pycolmap.create_default_bundle_adjuster(local, cfg, copy).solve()
        t["ceres_solve"] = time.perf_counter() - t0
        t["lieba_total"] = t["build"] + t["write"] + t["lieba_call"] + t["read_back"]
        t["observations"] = sum(len(v) for v in tracks.values() if len(v) > 1)
        t["lieba_iterations"] = summary["iterations"]
        for k, v in t.items():
            columns[k].append(v)
        print(json.dumps({"image": x, **t}), flush=True)
    shutil.rmtree(scratch, ignore_errors=True)
    print("# local probe medians " + json.dumps(
        {k: statistics.median(v) for k, v in columns.items()}), flush=True)


def main():
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--images", type=int, nargs="+", default=[100])
    p.add_argument("--cameras", nargs="+", choices=("shared", "per-image"), default=["shared"])
    p.add_argument("--points-per-image", type=int, default=40,
                   help="scene points = this × images (default 40)")
    p.add_argument("--track-length", type=int, default=12)
    p.add_argument("--noise", type=float, default=0.5, help="keypoint noise, px (default 0.5)")
    p.add_argument("--outliers", type=float, default=0.05,
                   help="wrong matches per right one in the verified matches (default 0.05)")
    p.add_argument("--threads", type=int, default=2)
    p.add_argument("--seed", type=int, default=1)
    p.add_argument("--runs", nargs="+", default=["colmap", "colmap#2", "re+colmap", "re+lieba"])
    p.add_argument("--work", default=None, help="directory for the databases and models")
    p.add_argument("--json", default=None, help="append the rows to this file (JSON lines)")
    p.add_argument("--reuse", action="store_true",
                   help="reuse a database of the same parameters already in --work")
    p.add_argument("--local-probe", metavar="MODEL",
                   help="only time a local BA by lieba against Ceres' on this mapped model")
    a = p.parse_args()
    if a.local_probe:
        local_probe(a.local_probe, a.threads)
        return []
    work = a.work or tempfile.mkdtemp(prefix="lieba-mapping-bench-")
    print(f"# pycolmap {pycolmap.__version__}, {a.threads} threads, seed {a.seed}; work {work}",
          flush=True)
    rows = []
    for n in a.images:
        for cameras in a.cameras:
            d = os.path.join(work, f"{n}-{cameras}")
            stamp = os.path.join(d, "scene.json")
            params = dict(name=f"{n}-{cameras}", points_per_image=a.points_per_image,
                          track_length=a.track_length, noise=a.noise, outliers=a.outliers,
                          seed=a.seed)
            scene = None
            if a.reuse and os.path.exists(stamp):
                with open(stamp) as f:
                    old = json.load(f)
                if all(old.get(k) == v for k, v in params.items()):
                    scene = old
            if scene is None:
                scene = synthesize(d, n, cameras == "shared", a.points_per_image * n,
                                   a.track_length, a.noise, a.outliers, a.seed)
                scene.update(params)
                with open(stamp, "w") as f:
                    json.dump(scene, f)
            print("# scene " + json.dumps(scene), flush=True)
            gt = pycolmap.Reconstruction(os.path.join(d, "gt"))
            scene_rows = {}
            for kind in a.runs:
                row = run(kind, os.path.join(d, "database.db"), gt, d, a.threads, a.seed)
                row["scene"] = scene["name"]
                rows.append(row)
                scene_rows[kind] = row
                if a.json:
                    with open(a.json, "a") as f:
                        f.write(json.dumps(row) + "\n")
            floors(scene["name"], scene_rows)
    return rows


def floors(name, r):
    """The issue's floors for one scene, from its runs."""
    c1, c2, rc, rl = (r.get(k) for k in ("colmap", "colmap#2", "re+colmap", "re+lieba"))
    if not (c1 and c2 and rc and rl):
        return
    keys = ("rms_px", "centre_median", "centre_max", "rotation_median_deg", "rotation_max_deg")
    spread = {k: abs(c1[k] - c2[k]) for k in keys}
    worst = {k: max(c1[k], c2[k], rc[k]) for k in keys}
    ba_colmap = rc["global_ba_seconds"] + rc["local_ba_seconds"]
    ba_lieba = rl["global_ba_seconds"] + rl["local_ba_seconds"]
    out = {
        "scene": name,
        "registered": [c1["registered"], c2["registered"], rc["registered"], rl["registered"]],
        "same_registered": rl["registered"] >= max(c1["registered"], c2["registered"]),
        "errors_within_spread": all(rl[k] <= worst[k] + spread[k] for k in keys),
        "colmap_seconds": [c1["seconds"], c2["seconds"]],
        "colmap_ba_share": ba_colmap / rc["seconds"],
        "colmap_global_ba_share": rc["global_ba_seconds"] / rc["seconds"],
        "ba_ratio": ba_lieba / ba_colmap,
        "global_ba_ratio": rl["global_ba_seconds"] / rc["global_ba_seconds"],
        "ba_saved_s": ba_colmap - ba_lieba,
        "total_saved_s_vs_re+colmap": rc["seconds"] - rl["seconds"],
        "total_saved_s_vs_colmap_mean": (c1["seconds"] + c2["seconds"]) / 2 - rl["seconds"],
    }
    out["floor_ba_0.3"] = out["ba_ratio"] <= 0.3
    out["floor_total_half_of_saving"] = (out["total_saved_s_vs_colmap_mean"]
                                         >= 0.5 * out["ba_saved_s"])
    print("# floors " + json.dumps(out), flush=True)


if __name__ == "__main__":
    main()
