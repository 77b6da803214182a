"""COLMAP's own objective on real models: lieba's residuals are COLMAP's,
one per keypoint with a 3-D point (several keypoints of one image on one
point included; a point behind its camera counts as residual 0, as COLMAP's
cost function has it), so its initial ½Σr² and residual count are Ceres'
for the same model, the RMS it reports is the one pycolmap computes on the
model it wrote, and that model is at least as good as COLMAP's.

The real models are the repository's data/colmap-real/ (sfm-92: 92 images,
2898 images-point pairs with several keypoints; video-7: 7 images, 18)."""
import json
import math
import os
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

pycolmap = pytest.importorskip("pycolmap")
import lieba.colmap  # noqa: E402

ROOT = Path(__file__).resolve().parents[3]
REAL = ROOT / "data" / "colmap-real"


def squared(rec):
    """(Σ‖r‖² over every keypoint with a 3-D point, their number), with
    COLMAP's rule: a point behind its camera contributes 0."""
    total, n = 0.0, 0
    for image in rec.images.values():
        camera = rec.cameras[image.camera_id]
        pose = image.cam_from_world()
        for p in image.points2D:
            if p.has_point3D():
                n += 1
                x_cam = pose * rec.points3D[p.point3D_id].xyz
                if x_cam[2] <= np.finfo(float).eps:
                    continue
                total += float(np.sum((camera.img_from_cam(x_cam) - p.xy) ** 2))
    return total, n


def ceres_start(rec):
    """Ceres' initial cost and residual blocks for the model, as
    pycolmap.bundle_adjustment sets the problem up (defaults, its gauge)."""
    options = pycolmap.BundleAdjustmentOptions()
    options.print_summary = False
    options.ceres.solver_options.max_num_iterations = 0
    config = pycolmap.BundleAdjustmentConfig()
    for iid in rec.reg_image_ids():
        config.add_image(iid)
    config.fix_gauge(pycolmap.BundleAdjustmentGauge.TWO_CAMS_FROM_WORLD)
    copy = pycolmap.Reconstruction(rec)
    s = pycolmap.create_default_bundle_adjuster(options, config, copy).solve().ceres_summary
    return s.initial_cost, s.num_residual_blocks


def repeated_keypoints(rec):
    """Pairs (image, 3-D point) with several keypoints."""
    seen, repeats = set(), set()
    for iid, image in rec.images.items():
        for p in image.points2D:
            if p.has_point3D():
                key = (iid, p.point3D_id)
                (repeats if key in seen else seen).add(key)
    return len(repeats)


def synthesized_with_repeats():
    """A synthesized model (a camera per image) where some images see a
    point with a second keypoint (0.7 px off the first)."""
    pycolmap.set_random_seed(11)
    o = pycolmap.SyntheticDatasetOptions()
    o.num_rigs, o.num_cameras_per_rig, o.num_frames_per_rig = 12, 1, 1
    o.num_points3D, o.track_length = 150, 5
    o.camera_model_id = pycolmap.CameraModelId.SIMPLE_RADIAL
    rec = pycolmap.synthesize_dataset(o)
    rng = np.random.default_rng(11)
    # Noise, then text files edited: each image repeats a few of its
    # observations as new keypoints on the same 3-D point.
    import tempfile
    d = tempfile.mkdtemp(prefix="lieba-repeats-")
    rec.write_text(d)
    lines = Path(d, "images.txt").read_text().splitlines()
    added = {}  # image id -> [(point2D index, point id)]
    out, data = [], 0
    for line in lines:
        if line.startswith("#") or not line.strip():
            out.append(line)
            continue
        data += 1
        if data % 2 == 1:
            header = line.split()
            out.append(line)
            continue
        f = line.split()
        kps = [[float(f[k]) + rng.normal(0, 0.5), float(f[k + 1]) + rng.normal(0, 0.5), f[k + 2]]
               for k in range(0, len(f), 3)]
        extra = []
        for k, kp in enumerate(kps):
            if kp[2] != "-1" and k % 7 == 0:
                extra.append([kp[0] + 0.7, kp[1] - 0.4, kp[2]])
                added.setdefault(int(header[0]), []).append((len(kps) + len(extra) - 1, int(kp[2])))
        out.append(" ".join(f"{x!r} {y!r} {p}" for x, y, p in kps + extra))
    Path(d, "images.txt").write_text("\n".join(out) + "\n")
    # The tracks list the new keypoints too.
    pts = Path(d, "points3D.txt").read_text().splitlines()
    extra_track = {}
    for iid, items in added.items():
        for idx, pid in items:
            extra_track.setdefault(pid, []).append(f"{iid} {idx}")
    pts = [line if line.startswith("#") or not line.strip() or int(line.split()[0]) not in extra_track
           else line + " " + " ".join(extra_track[int(line.split()[0])]) for line in pts]
    Path(d, "points3D.txt").write_text("\n".join(pts) + "\n")
    rec = pycolmap.Reconstruction(d)
    shutil.rmtree(d)
    for frame in rec.frames.values():
        t = frame.rig_from_world
        frame.rig_from_world = pycolmap.Rigid3d(t.rotation, t.translation + rng.normal(0.0, 0.01, 3))
    return rec




def both_adjusters(rec):
    """(Ceres' initial cost, its residual blocks, COLMAP's refined copy,
    lieba's refined copy, lieba's summary, lieba's notes) for `rec`:
    pycolmap.bundle_adjustment with its defaults (function tolerance 1e-10,
    2 threads) and lieba.colmap.bundle_adjustment with the same options."""
    sq0, _ = squared(rec)
    initial_cost, blocks = ceres_start(rec)
    # Our own sum is Ceres' (a check of this test's arithmetic).
    assert initial_cost == pytest.approx(0.5 * sq0, rel=1e-12)
    theirs, ours = pycolmap.Reconstruction(rec), pycolmap.Reconstruction(rec)
    options = pycolmap.BundleAdjustmentOptions()
    options.print_summary = False
    options.ceres.solver_options.function_tolerance = 1e-10
    options.ceres.solver_options.num_threads = 2
    pycolmap.bundle_adjustment(theirs, options)
    with pytest.warns(UserWarning) as said:
        summary = lieba.colmap.bundle_adjustment(ours, options, threads=2)
    return initial_cost, blocks, theirs, ours, summary, [str(w.message) for w in said]


@pytest.fixture(scope="module", params=["video-7", "sfm-92", "synthesized-repeats"])
def model(request):
    if request.param == "synthesized-repeats":
        return request.param, synthesized_with_repeats()
    return request.param, pycolmap.Reconstruction(str(REAL / request.param))


def test_the_same_residuals_cost_and_rms_as_colmap_and_no_worse(model):
    name, rec = model
    assert repeated_keypoints(rec) > 0, name
    sq0, n = squared(rec)
    initial_cost, blocks, theirs, ours, summary, notes = both_adjusters(rec)
    # 1. COLMAP's residuals and cost at the start.
    assert summary.num_observations == blocks == n, name
    assert summary.initial_cost_px2 == pytest.approx(initial_cost, rel=1e-9), name
    assert summary.initial_rms_px == pytest.approx(math.sqrt(sq0 / n), rel=1e-9), name
    # 2. The RMS lieba reports is pycolmap's on the model lieba wrote.
    sq, n1 = squared(ours)
    assert n1 == n
    assert summary.final_rms_px == pytest.approx(math.sqrt(sq / n), rel=1e-9), name
    assert summary.final_cost_px2 == pytest.approx(0.5 * sq, rel=1e-9), name
    # 3. At least as good as COLMAP.
    colmap_sq, _ = squared(theirs)
    assert math.sqrt(sq / n) <= math.sqrt(colmap_sq / n) * (1 + 1e-6), (name, sq, colmap_sq)
    # lieba says what was done with the repeated keypoints.
    assert any("several keypoints" in w and "residual of its own" in w for w in notes), notes


def test_a_point_behind_its_cameras_counts_as_colmap_counts_it():
    """A point moved behind the cameras that see it: its residuals are 0
    for COLMAP and for lieba, and count; the solve goes on and ends no
    worse than COLMAP's."""
    rec = pycolmap.Reconstruction(str(REAL / "video-7"))
    image = rec.images[rec.reg_image_ids()[0]]
    pid = next(p.point3D_id for p in image.points2D if p.has_point3D())
    rec.points3D[pid].xyz = image.projection_center() - 2 * image.cam_from_world().rotation.matrix()[2]
    _, n = squared(rec)
    initial_cost, blocks, theirs, ours, summary, notes = both_adjusters(rec)
    assert summary.num_observations == blocks == n == 2616
    assert summary.initial_cost_px2 == pytest.approx(initial_cost, rel=1e-9)
    assert any("behind the camera" in w and "residual is 0" in w for w in notes), notes
    sq, _ = squared(ours)
    assert summary.final_cost_px2 == pytest.approx(0.5 * sq, rel=1e-9)
    assert sq <= squared(theirs)[0] * (1 + 1e-6)


def test_cli_json_and_report_headline_give_pycolmaps_rms(tmp_path):
    lieba_bin = ROOT / "target" / "release" / "lieba"
    if not lieba_bin.exists():
        pytest.fail(f"{lieba_bin} is missing: scripts/test builds it (cargo test --release)")
    out, js, html = tmp_path / "out", tmp_path / "s.json", tmp_path / "r.html"
    subprocess.run([str(lieba_bin), "solve", str(REAL / "video-7"), "--output", str(out), "--json", str(js),
                    "--report", str(html), "--threads", "2", "--quiet"], check=True)
    s = json.loads(js.read_text())
    rec = pycolmap.Reconstruction(str(out))
    sq, n = squared(rec)
    assert s["num_observations"] == n == 2616
    assert s["final_rms_px"] == pytest.approx(math.sqrt(sq / n), rel=1e-9)
    headline = html.read_text().split('<span id="rms">', 1)[1].split("</span>", 1)[0]
    before, after = (float(v) for v in headline.split("→"))
    assert after == pytest.approx(s["final_rms_px"], abs=1e-6)
    assert before == pytest.approx(s["initial_rms_px"], abs=1e-6)


def test_nothing_lieba_does_not_refine_changes(tmp_path):
    """Ids, names, keypoints, tracks and the principal points (held by
    default) of the written model are the input's."""
    src = REAL / "sfm-92"
    out = tmp_path / "out"
    with pytest.warns(UserWarning, match="several keypoints"):
        lieba.colmap.refine(str(src), str(out), threads=2)
    a, b = pycolmap.Reconstruction(str(src)), pycolmap.Reconstruction(str(out))
    assert sorted(a.images) == sorted(b.images) and sorted(a.points3D) == sorted(b.points3D)
    for iid, image in a.images.items():
        assert image.name == b.images[iid].name
        assert [tuple(p.xy) for p in image.points2D] == [tuple(p.xy) for p in b.images[iid].points2D]
        assert [p.point3D_id for p in image.points2D] == [p.point3D_id for p in b.images[iid].points2D]
    for pid, p in a.points3D.items():
        assert [(e.image_id, e.point2D_idx) for e in p.track.elements] == \
               [(e.image_id, e.point2D_idx) for e in b.points3D[pid].track.elements]
        assert tuple(p.color) == tuple(b.points3D[pid].color)
    for cid, camera in a.cameras.items():
        pp = list(camera.principal_point_idxs())
        assert list(np.asarray(camera.params)[pp]) == list(np.asarray(b.cameras[cid].params)[pp])


def test_refine_never_writes_over_its_input(tmp_path):
    src = tmp_path / "model"
    shutil.copytree(REAL / "video-7", src, ignore=shutil.ignore_patterns("images"))
    before = {p.name: p.read_bytes() for p in src.iterdir()}
    for out in (src, tmp_path / "sub" / ".." / "model"):
        (tmp_path / "sub").mkdir(exist_ok=True)
        with pytest.raises(ValueError, match="is the input"):
            lieba.colmap.refine(str(src), str(out), threads=1)
    assert {p.name: p.read_bytes() for p in src.iterdir()} == before
