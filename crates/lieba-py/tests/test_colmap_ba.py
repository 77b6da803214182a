"""lieba.colmap.bundle_adjustment against pycolmap.bundle_adjustment on the
same synthetic reconstruction (pycolmap 4.2.1): a camera shared by all images
and one camera per image, in several camera models. Both refine what
BundleAdjustmentOptions says (focal length and distortion, poses, points;
not the principal point) and lieba must reach COLMAP's cost; what lieba
reports must be what pycolmap computes from the reconstruction it wrote."""

import numpy as np
import pytest

pycolmap = pytest.importorskip("pycolmap")
import lieba.colmap  # noqa: E402


def synthesize(model: str, shared: bool, seed: int = 3):
    """24 images (one rig of one camera over 24 frames when `shared`, else 24
    rigs of one frame each), 600 points, then perturbed: focal length 2 % off,
    poses and points moved, keypoints with 0.5 px of noise."""
    pycolmap.set_random_seed(seed)
    o = pycolmap.SyntheticDatasetOptions()
    o.num_rigs, o.num_cameras_per_rig = (1, 1) if shared else (24, 1)
    o.num_frames_per_rig = 24 if shared else 1
    o.num_points3D = 600
    o.num_points2D_without_point3D = 3
    o.camera_model_id = getattr(pycolmap.CameraModelId, model)
    width, height = 1024, 768
    params = {"SIMPLE_PINHOLE": [1280, 512, 384], "PINHOLE": [1280, 1270, 512, 384],
              "SIMPLE_RADIAL": [1280, 512, 384, 0.05], "OPENCV": [1280, 1270, 512, 384, 0.05, 0.01, 0.001, -0.001],
              "OPENCV_FISHEYE": [1280, 1270, 512, 384, 0.05, 0.01, 0.0, 0.0]}[model]
    o.camera_params = params
    rec = noisy_keypoints(pycolmap.synthesize_dataset(o), np.random.default_rng(seed))
    rng = np.random.default_rng(seed + 1)
    for cid, camera in rec.cameras.items():
        p = np.array(camera.params, dtype=float)
        p[list(camera.focal_length_idxs())] *= 1.02
        camera.params = p
    for fid, frame in rec.frames.items():
        t = frame.rig_from_world
        frame.rig_from_world = pycolmap.Rigid3d(t.rotation, t.translation + rng.normal(0.0, 0.02, 3))
    for pid, point in rec.points3D.items():
        point.xyz = point.xyz + rng.normal(0.0, 0.01, 3)
    return rec


def noisy_keypoints(rec, rng):
    """rec with 0.5 px of noise on every keypoint (through its text model:
    pycolmap cannot replace an image's keypoints in place)."""
    import tempfile
    with tempfile.TemporaryDirectory() as d:
        rec.write_text(d)
        path = f"{d}/images.txt"
        with open(path) as f:
            lines = f.read().split("\n")
        out, data = [], 0
        for line in lines:
            if line.startswith("#") or not line.strip():
                out.append(line)
                continue
            data += 1
            if data % 2 == 1:
                out.append(line)
                continue
            f = line.split()
            for k in range(0, len(f), 3):
                f[k] = repr(float(f[k]) + rng.normal(0.0, 0.5))
                f[k + 1] = repr(float(f[k + 1]) + rng.normal(0.0, 0.5))
            out.append(" ".join(f))
        with open(path, "w") as f:
            f.write("\n".join(out))
        return pycolmap.Reconstruction(d)


def cost(rec) -> float:
    """½Σ‖r‖² over every track element, px² (Ceres' cost)."""
    total = 0.0
    for iid, image in rec.images.items():
        camera = rec.cameras[image.camera_id]
        pose = image.cam_from_world()
        for p in image.points2D:
            if p.has_point3D():
                x = camera.img_from_cam(pose * rec.points3D[p.point3D_id].xyz)
                total += 0.5 * float(np.sum((x - p.xy) ** 2))
    return total


def count(rec) -> int:
    return sum(1 for i in rec.images.values() for p in i.points2D if p.has_point3D())


@pytest.mark.parametrize("model", ["SIMPLE_PINHOLE", "PINHOLE", "SIMPLE_RADIAL", "OPENCV", "OPENCV_FISHEYE"])
@pytest.mark.parametrize("shared", [True, False])
def test_lieba_reaches_colmaps_cost_and_writes_what_it_reports(model, shared):
    rec = synthesize(model, shared)
    theirs, ours = pycolmap.Reconstruction(rec), pycolmap.Reconstruction(rec)
    options = pycolmap.BundleAdjustmentOptions()
    options.print_summary = False
    pycolmap.bundle_adjustment(theirs, options)
    summary = lieba.colmap.bundle_adjustment(ours, options, threads=2)
    colmap_cost, lieba_cost = cost(theirs), cost(ours)
    # The same minimum: COLMAP stops on its gradient tolerance, lieba on its
    # relative decrease; lieba must not stop higher.
    assert lieba_cost <= colmap_cost * (1 + 1e-6), (lieba_cost, colmap_cost)
    assert lieba_cost < 0.1 * cost(rec)
    # What lieba reports is what pycolmap computes from what lieba wrote.
    rms = (2 * lieba_cost / count(ours)) ** 0.5
    assert summary.final_rms_px == pytest.approx(rms, rel=1e-9)
    # The principal point is held (COLMAP's default), bit for bit; the
    # focal length is refined, once per camera.
    for cid, camera in ours.cameras.items():
        before = rec.cameras[cid]
        pp = list(camera.principal_point_idxs())
        assert list(np.asarray(camera.params)[pp]) == list(np.asarray(before.params)[pp])
        f = list(camera.focal_length_idxs())
        assert not np.array_equal(np.asarray(camera.params)[f], np.asarray(before.params)[f])
    assert any("principal point" in h for h in summary.held)
    # Ids, names and keypoints are the input's.
    for iid, image in ours.images.items():
        assert image.name == rec.images[iid].name
        assert [tuple(p.xy) for p in image.points2D] == [tuple(p.xy) for p in rec.images[iid].points2D]


def test_options_follow_pycolmap_and_constants_hold():
    rec = synthesize("SIMPLE_RADIAL", True)
    options = pycolmap.BundleAdjustmentOptions()
    options.refine_focal_length = False
    options.refine_extra_params = False
    ours = pycolmap.Reconstruction(rec)
    summary = lieba.colmap.bundle_adjustment(ours, options, threads=2, constant_points=[1, 2])
    for cid, camera in ours.cameras.items():
        assert list(camera.params) == list(rec.cameras[cid].params)
    for pid in (1, 2):
        assert list(ours.points3D[pid].xyz) == list(rec.points3D[pid].xyz)
    assert summary.final_rms_px < summary.initial_rms_px
    with pytest.raises(ValueError, match="constant_images '99999'"):
        lieba.colmap.bundle_adjustment(pycolmap.Reconstruction(rec), options, constant_images=[99999])
    assert lieba.colmap.options_from_pycolmap(pycolmap.BundleAdjustmentOptions())["refine"] == \
        "focal,extra,poses,sensor-from-rig,points"


def test_a_rig_of_two_sensors_reaches_colmaps_cost_and_keeps_the_rig():
    """A rig of two sensors (COLMAP's synthetic dataset: sensor_from_rig a
    few degrees about z and 5 cm), 12 frames; both refine frames, the
    second sensor's sensor_from_rig, intrinsics and points."""
    pycolmap.set_random_seed(5)
    o = pycolmap.SyntheticDatasetOptions()
    o.num_rigs, o.num_cameras_per_rig, o.num_frames_per_rig, o.num_points3D = 1, 2, 12, 400
    o.camera_model_id = pycolmap.CameraModelId.SIMPLE_RADIAL
    o.camera_params = [1280, 512, 384, 0.05]
    rec = noisy_keypoints(pycolmap.synthesize_dataset(o), np.random.default_rng(5))
    rng = np.random.default_rng(6)
    for fid, frame in rec.frames.items():
        t = frame.rig_from_world
        frame.rig_from_world = pycolmap.Rigid3d(t.rotation, t.translation + rng.normal(0.0, 0.02, 3))
    for pid, point in rec.points3D.items():
        point.xyz = point.xyz + rng.normal(0.0, 0.01, 3)
    theirs, ours = pycolmap.Reconstruction(rec), pycolmap.Reconstruction(rec)
    options = pycolmap.BundleAdjustmentOptions()
    options.print_summary = False
    pycolmap.bundle_adjustment(theirs, options)
    summary = lieba.colmap.bundle_adjustment(ours, options, threads=2)
    colmap_cost, lieba_cost = cost(theirs), cost(ours)
    assert lieba_cost <= colmap_cost * (1 + 1e-6), (lieba_cost, colmap_cost)
    assert lieba_cost < 0.1 * cost(rec)
    rms = (2 * lieba_cost / count(ours)) ** 0.5
    assert summary.final_rms_px == pytest.approx(rms, rel=1e-9)
    # Every image's pose is its sensor's sensor_from_rig ∘ its frame's
    # rig_from_world, as pycolmap composes them.
    for iid, image in ours.images.items():
        frame = ours.frames[image.frame_id]
        rig = ours.rigs[frame.rig_id]
        composed = frame.rig_from_world
        if not rig.is_ref_sensor(image.camera.sensor_id):
            composed = rig.sensor_from_rig(image.camera.sensor_id) * composed
        np.testing.assert_allclose(image.cam_from_world().matrix(), composed.matrix(), atol=1e-12)
