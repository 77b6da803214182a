"""lieba.colmap: a pycolmap Reconstruction to a lieba Problem and back.

The reprojection errors are recomputed by pycolmap (Image.project_point, its
own pose and camera model) on the written-back reconstruction and compared
with lieba's costs: that checks the pose, intrinsics and pixel conventions
both ways. Synthetic reconstructions, and the real COLMAP model in the
repository's data/colmap-maupertuis (LIEBA_COLMAP_MAUPERTUIS names another
copy); if that model is missing its test is skipped, which fails the session
(conftest.py)."""

import math
import os
from pathlib import Path

import numpy as np
import pytest

pycolmap = pytest.importorskip("pycolmap", reason="pycolmap is not installed")

import lieba  # noqa: E402
from lieba.colmap import problem_from_reconstruction, update_reconstruction  # noqa: E402

MAUPERTUIS = Path(os.environ.get("LIEBA_COLMAP_MAUPERTUIS", Path(__file__).resolve().parents[3] / "data" / "colmap-maupertuis"))
REL = 1e-9  # the conventions agree to rounding (about 1e-15 here)


def rel(a, b):
    return abs(a - b) / abs(b)


def rms_from_cost(cost_px2, n):
    return math.sqrt(2.0 * cost_px2 / n)


def look_at(centre, target=(0.0, 0.0, 0.0), down=(0.0, 0.0, -1.0)):
    """COLMAP cam_from_world (R_cw, t_cw) of a camera at `centre` looking at `target`."""
    z = np.asarray(target, float) - centre
    z /= np.linalg.norm(z)
    x = np.cross(down, z)
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    r_cw = np.vstack([x, y, z])
    return r_cw, -r_cw @ centre


def rotation(axis_angle):
    return pycolmap.Rotation3d(np.asarray(axis_angle, float)).matrix()


def synthetic(models=("SIMPLE_PINHOLE",) * 4, camera_of_image=(1, 2, 3, 4), n_points=30,
              noise=0.5, duplicate=False, seed=7):
    """A reconstruction of 4 images (ids 1..4) around a cloud of points, with
    exact projections plus `noise` px, then poses, focal lengths and points
    perturbed so that there is something to adjust. models[c - 1] is the
    model of camera c. Each image also has 3 keypoints without a 3-D point;
    with `duplicate`, image 2 sees point 0 twice."""
    rng = np.random.default_rng(seed)
    rec = pycolmap.Reconstruction()
    w, h = 640, 480
    f_true = {1: 800.0, 2: 820.0, 3: 790.0, 4: 810.0}
    for cid in sorted(set(camera_of_image)):
        model = models[cid - 1]
        f, cx, cy = f_true[cid], 320.0, 240.0
        params = {"SIMPLE_PINHOLE": [f, cx, cy], "PINHOLE": [f, f, cx, cy],
                  "SIMPLE_RADIAL": [f, cx, cy, 0.0], "RADIAL": [f, cx, cy, 0.0, 0.0],
                  "OPENCV": [f, f, cx, cy, 0.0, 0.0, 0.0, 0.0]}[model]
        rec.add_camera_with_trivial_rig(pycolmap.Camera(model=model, width=w, height=h,
                                                        params=params, camera_id=cid))
    xyz = rng.uniform(-1.0, 1.0, size=(n_points, 3))
    for iid, cid in zip(range(1, 5), camera_of_image):
        angle = 0.35 * (iid - 2.5)
        centre = np.array([8.0 * math.sin(angle), -8.0 * math.cos(angle), 0.5 * (iid - 2.5)])
        r_cw, t_cw = look_at(centre)
        f, cx, cy = f_true[cid], 320.0, 240.0
        cam = xyz @ r_cw.T + t_cw
        uv = f * cam[:, :2] / cam[:, 2:] + (cx, cy) + rng.normal(0.0, noise, size=(n_points, 2))
        keypoints = [pycolmap.Point2D(p) for p in uv]
        keypoints += [pycolmap.Point2D(rng.uniform((0, 0), (w, h))) for _ in range(3)]
        if duplicate and iid == 2:
            keypoints.append(pycolmap.Point2D(uv[0] + (0.3, -0.2)))
        image = pycolmap.Image(name=f"{iid:02d}.png", points2D=pycolmap.Point2DList(keypoints),
                               camera_id=cid, image_id=iid)
        # perturbed initial pose
        r0 = rotation(rng.normal(0.0, 0.01, 3)) @ r_cw
        t0 = t_cw + rng.normal(0.0, 0.05, 3)
        rec.add_image_with_trivial_frame(image, pycolmap.Rigid3d(pycolmap.Rotation3d(r0), t0))
    for j in range(n_points):
        track = pycolmap.Track()
        for iid in range(1, 5):
            track.add_element(iid, j)
        if duplicate and j == 0:
            track.add_element(2, n_points + 3)
        rec.add_point3D(xyz[j] + rng.normal(0.0, 0.02, 3), track)
    for cid in rec.cameras:
        cam = rec.cameras[cid]
        p = np.array(cam.params)
        if models[cid - 1] == "PINHOLE":
            p[:2] *= 1.01
        else:
            p[0] *= 1.01
        cam.params = p
    return rec


def pycolmap_residuals(rec, skip=()):
    """Per-observation residuals by pycolmap's own projection, over every 2-D
    point of a registered image with a 3-D point, except (image, point2D
    index) pairs in `skip`. Returns {(image_id, point3D_id): [residual, ...]}."""
    out = {}
    for iid in rec.reg_image_ids():
        image = rec.images[iid]
        for idx in image.get_observation_point2D_idxs():
            if (iid, idx) in skip:
                continue
            p2 = image.points2D[idx]
            pred = image.project_point(rec.points3D[p2.point3D_id].xyz)
            assert pred is not None
            out.setdefault((iid, p2.point3D_id), []).append(np.asarray(pred) - p2.xy)
    return out


def pycolmap_rms(rec, skip=()):
    res = [r for rs in pycolmap_residuals(rec, skip).values() for r in rs]
    return math.sqrt(np.mean(np.sum(np.square(res), axis=1))), len(res)


def kanatani_residuals(problem):
    """lieba's residuals from its own camera rows (x = f (r1.d)/(r3.d) + u0, d = X - t)."""
    cams, pts, obs = problem.cameras, problem.points, problem.observations
    c = cams[obs[:, 0].astype(int)]
    d = pts[obs[:, 1].astype(int)] - c[:, 3:6]
    r = c[:, 6:].reshape(-1, 3, 3)
    q = np.einsum("nij,ni->nj", r, d)  # (r1.d, r2.d, r3.d): the columns of R
    pred = c[:, :1] * q[:, :2] / q[:, 2:] + c[:, 1:3]
    return pred - obs[:, 2:]


def colmap_mean_error(problem, mapping):
    """COLMAP's mean reprojection error (4.x: the mean over 3-D points of each
    point's mean residual norm over its track) from lieba's residuals."""
    norms = np.linalg.norm(kanatani_residuals(problem), axis=1)
    pj = problem.observations[:, 1].astype(int)
    per_point = np.bincount(pj, norms) / np.bincount(pj)
    return float(per_point.mean())


def normalise_rotations(rec):
    """Makes every frame's quaternion unit, as lieba.colmap reads it (a text
    model stores it to 6 digits and pycolmap keeps it as read)."""
    for fid in rec.frames:
        frame = rec.frames[fid]
        pose = frame.rig_from_world
        q = pycolmap.Rotation3d(np.asarray(pose.rotation.quat))
        q.normalize()
        frame.rig_from_world = pycolmap.Rigid3d(q, np.asarray(pose.translation))


def round_trip(rec, skip=(), **kwargs):
    """problem -> solve -> write back; checks lieba's initial and final RMS
    against pycolmap's, and returns (problem, mapping, result, initial rms)."""
    rms0, n0 = pycolmap_rms(rec, skip)
    problem, mapping = problem_from_reconstruction(rec, **kwargs)
    n = len(problem.observations)
    assert n == n0
    assert rel(rms_from_cost(problem.cost_px2(), n), rms0) < REL
    result = lieba.solve(problem, threads=1)
    assert rel(rms_from_cost(result.summary.initial_cost_px2, n), rms0) < REL
    update_reconstruction(rec, result.problem, mapping)
    rms1, n1 = pycolmap_rms(rec, skip)
    assert n1 == n
    assert rel(rms1, rms_from_cost(result.summary.final_cost_px2, n)) < REL
    return problem, mapping, result, rms0


def test_synthetic_round_trip_matches_pycolmap():
    rec = synthetic()
    problem, mapping, result, rms0 = round_trip(rec)
    assert problem.cameras.shape == (4, 15) and problem.points.shape == (30, 3)
    assert len(problem.observations) == 120  # the 12 keypoints without a 3-D point are left out
    assert mapping.image_ids == [1, 2, 3, 4] and mapping.camera_ids == [1, 2, 3, 4]
    assert mapping.shared_camera_ids == [] and mapping.merged_observations == []
    rms1, _ = pycolmap_rms(rec)
    assert rms1 < 0.6 < rms0  # the perturbation is undone, down to about the 0.5 px noise
    # every focal length was refined and written back
    for k, cid in enumerate(mapping.camera_ids):
        assert rec.cameras[cid].params[0] == result.problem.cameras[k, 0]
    # Point3D.error was refreshed: COLMAP's mean error from lieba's own residuals
    assert rel(rec.compute_mean_reprojection_error(), colmap_mean_error(result.problem, mapping)) < REL
    # a second conversion reads back what was written
    again, _ = problem_from_reconstruction(rec)
    np.testing.assert_allclose(again.cameras, result.problem.cameras, rtol=0, atol=1e-9)
    np.testing.assert_array_equal(again.points, result.problem.points)


def test_shared_camera_keeps_its_intrinsics():
    # camera 1 is used by images 1 and 4; cameras 2 and 3 by one image each; camera 3 is PINHOLE
    models = ("SIMPLE_PINHOLE", "SIMPLE_PINHOLE", "PINHOLE")
    rec = synthetic(models=models, camera_of_image=(1, 2, 3, 1))
    before = {cid: np.array(rec.cameras[cid].params) for cid in rec.cameras}
    problem, mapping, result, _ = round_trip(rec)
    assert mapping.camera_ids == [1, 2, 3, 1] and mapping.shared_camera_ids == [1]
    assert mapping.camera_models == {1: "SIMPLE_PINHOLE", 2: "SIMPLE_PINHOLE", 3: "PINHOLE"}
    np.testing.assert_array_equal(rec.cameras[1].params, before[1])  # held fixed
    assert rec.cameras[2].params[0] != before[2][0]  # refined
    p3 = rec.cameras[3].params
    assert p3[0] == p3[1] == result.problem.cameras[2, 0] and p3[0] != before[3][0]


def test_duplicate_observations():
    rec = synthetic(duplicate=True)
    with pytest.raises(ValueError, match=r"image 2 observes 3-D point 1 with several 2-D points \[0, 33\]"):
        problem_from_reconstruction(rec, duplicates="error")
    with pytest.raises(ValueError, match="duplicates 'drop'"):
        problem_from_reconstruction(rec, duplicates="drop")
    # "first": pycolmap's RMS without the later 2-D point is lieba's
    with pytest.warns(UserWarning, match="1 .* pairs have several 2-D points"):
        problem, mapping, _, _ = round_trip(synthetic(duplicate=True), skip={(2, 33)},
                                            duplicates="first")
    assert mapping.merged_observations == [(2, 1, [0, 33])]
    # "mean": one observation at the mean of the two
    with pytest.warns(UserWarning, match="kept the mean"):
        problem, mapping = problem_from_reconstruction(rec, duplicates="mean")
    assert len(problem.observations) == 120
    image = rec.images[2]
    mean = (np.asarray(image.points2D[0].xy) + image.points2D[33].xy) / 2
    obs = problem.observations
    row = obs[(obs[:, 0] == 1) & (obs[:, 1] == 0)]
    np.testing.assert_array_equal(row[0, 2:], mean)
    # "keep" (the default): both are residuals, as in COLMAP, and lieba's
    # cost is pycolmap's sum over every 2-D point.
    problem, mapping = problem_from_reconstruction(rec)
    assert len(problem.observations) == 121 and mapping.merged_observations == [(2, 1, [0, 33])]
    obs = problem.observations
    rows = obs[(obs[:, 0] == 1) & (obs[:, 1] == 0)]
    np.testing.assert_array_equal(rows[:, 2:], [image.points2D[0].xy, image.points2D[33].xy])
    rms, n = pycolmap_rms(rec)
    assert n == 121 and rel(rms_from_cost(problem.cost_px2(), n), rms) < 1e-12


@pytest.mark.parametrize("model", ["SIMPLE_RADIAL", "RADIAL", "OPENCV"])
def test_unsupported_model_is_named(model):
    rec = synthetic(models=("SIMPLE_PINHOLE", model, "SIMPLE_PINHOLE", "SIMPLE_PINHOLE"))
    with pytest.raises(ValueError, match=f"camera 2: camera model {model} is not supported"):
        problem_from_reconstruction(rec)


def test_pinhole_needs_equal_focal_lengths():
    rec = synthetic(models=("PINHOLE",) * 4)
    problem_from_reconstruction(rec)  # fx == fy: accepted
    cam = rec.cameras[3]
    cam.params = [800.0, 801.0, 320.0, 240.0]
    with pytest.raises(ValueError, match="camera 3: PINHOLE with fx = 800.0 != fy = 801.0"):
        problem_from_reconstruction(rec)


def test_write_back_checks_the_problem():
    rec = synthetic()
    problem, mapping = problem_from_reconstruction(rec)
    other, _ = problem_from_reconstruction(synthetic(n_points=20))
    with pytest.raises(ValueError, match="the problem has 4 cameras and 20 points"):
        update_reconstruction(rec, other, mapping)
    update_reconstruction(rec, lieba.solve(problem, threads=1), mapping)  # a Result is accepted


def test_maupertuis_round_trip():
    if not (MAUPERTUIS / "images.txt").exists():
        pytest.skip(f"{MAUPERTUIS} not found (it is part of the repository: data/colmap-maupertuis)")
    rec = pycolmap.Reconstruction(str(MAUPERTUIS))
    assert rec.num_reg_images() == 4 and rec.num_points3D() == 1039
    # all 3355 observations, as in its README: RMS 0.490 px
    rms_all, n_all = pycolmap_rms(rec)
    assert n_all == 3355 and abs(rms_all - 0.490) < 5e-4
    with pytest.warns(UserWarning, match="5 .* pairs have several 2-D points"):
        problem, mapping = problem_from_reconstruction(rec, duplicates="first")
    skip = {(iid, idx) for iid, _, idxs in mapping.merged_observations for idx in idxs[1:]}
    # the stored quaternions are not quite unit (|q| - 1 up to 3.9e-7): lieba reads them
    # normalised, so its initial RMS is pycolmap's as read only to about 2e-7 ...
    rms_raw, _ = pycolmap_rms(rec, skip)
    assert 1e-9 < rel(rms_from_cost(problem.cost_px2(), 3350), rms_raw) < 1e-6
    # ... and pycolmap's exactly once they are normalised
    normalise_rotations(rec)
    with pytest.warns(UserWarning):
        problem, mapping, result, rms0 = round_trip(rec, skip=skip, duplicates="first")
    assert mapping.shared_camera_ids == [1]  # one SIMPLE_PINHOLE camera for the 4 images: fixed
    assert result.summary.num_unknowns == 4 * 6 + 1039 * 3 - 7
    rms1, n = pycolmap_rms(rec, skip)
    assert n == 3350 and rms1 <= rms0
