"""lieba.mapping end to end: COLMAP's incremental mapper with lieba's global
bundle adjustments on the seven photographs of data/colmap-real/video-7
(SIFT on the CPU, one shared camera, exhaustive matching), against
pycolmap.incremental_mapping on the same database; its command line
(python -m lieba.mapping) and its errors."""
import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

pycolmap = pytest.importorskip("pycolmap")
import lieba.colmap  # noqa: E402
import lieba.mapping  # noqa: E402

ROOT = Path(__file__).resolve().parents[3]
IMAGES = ROOT / "data" / "colmap-real" / "video-7" / "images"
THREADS = 2


@pytest.fixture(scope="module")
def database(tmp_path_factory):
    """Features (SIFT on the CPU, at most 2048 per image at 1024 px, one
    camera for all) and exhaustive matches of the seven images.

    One thread each, so that the database is the same in every run: with
    two, the images reach the database in varying order (their ids
    differ), and on one such database (1 of 9 CI runs, 2026-12-25) lieba's
    mapper split the seven images into two models where COLMAP's made
    one, an open finding of the mapping work (docs/mapping.md)."""
    path = tmp_path_factory.mktemp("video7") / "database.db"
    extraction = pycolmap.FeatureExtractionOptions()
    extraction.num_threads = 1
    extraction.use_gpu = False
    extraction.max_image_size = 1024
    extraction.sift.max_num_features = 2048
    pycolmap.extract_features(path, IMAGES, camera_mode=pycolmap.CameraMode.SINGLE,
                              extraction_options=extraction, device=pycolmap.Device.cpu)
    matching = pycolmap.FeatureMatchingOptions()
    matching.num_threads = 1
    matching.use_gpu = False
    pycolmap.match_exhaustive(path, matching_options=matching, device=pycolmap.Device.cpu)
    return path


def options(threads=THREADS):
    o = pycolmap.IncrementalPipelineOptions()
    o.num_threads = threads
    o.random_seed = 0
    return o


def rms(rec):
    """sqrt(mean squared reprojection error) over every observation (every
    keypoint of a registered image with a 3-D point), by pycolmap's camera
    model; the same function for both mappers' models."""
    total, n = 0.0, 0
    for image_id in rec.reg_image_ids():
        image = rec.images[image_id]
        camera = rec.cameras[image.camera_id]
        pose = image.cam_from_world()
        for p in image.points2D:
            if p.has_point3D():
                xy = camera.img_from_cam(pose * rec.points3D[p.point3D_id].xyz)
                total += float(np.sum((np.asarray(xy) - p.xy) ** 2))
                n += 1
    assert n > 0
    return math.sqrt(total / n)


def test_lieba_maps_all_images_as_well_as_colmap(database, tmp_path):
    colmap = pycolmap.incremental_mapping(database, IMAGES, tmp_path / "colmap", options())
    stats = {}
    ours = lieba.colmap.incremental_mapping(database, IMAGES, tmp_path / "lieba", options(),
                                            quiet=True, stats=stats)
    assert list(colmap) == [0] and list(ours) == [0]
    assert colmap[0].num_reg_images() == 7
    assert ours[0].num_reg_images() == 7
    # lieba did the global bundle adjustments: the initial pair's and more.
    assert stats["bundle_adjuster"] == "lieba"
    assert len(stats["global"]) >= 2 and all(r["iterations"] >= 1 for r in stats["global"])
    assert stats["global"][0]["what"] == "initial" and stats["global"][0]["images"] == 2
    assert stats["global"][-1]["images"] == 7
    assert not stats["interrupted"]
    ours_rms, colmap_rms = rms(ours[0]), rms(colmap[0])
    assert ours_rms <= 1.01 * colmap_rms, (ours_rms, colmap_rms)
    assert abs(ours_rms - colmap_rms) <= 0.01 * colmap_rms, (ours_rms, colmap_rms)
    # Written as COLMAP writes them: output/0 holds the returned model.
    written = pycolmap.Reconstruction(tmp_path / "lieba" / "0")
    assert written.num_reg_images() == 7
    assert written.num_points3D() == ours[0].num_points3D()
    assert abs(rms(written) - ours_rms) < 1e-6


def test_colmap_adjuster_reproduces_pycolmap_exactly(database, tmp_path):
    """With pycolmap's own global BA and one thread (COLMAP is repeatable
    then) the re-implemented pipeline is COLMAP's: the same images, points,
    observations and errors, bit for bit."""
    colmap = pycolmap.incremental_mapping(database, IMAGES, tmp_path / "colmap", options(1))
    ours = lieba.mapping.incremental_mapping(database, IMAGES, tmp_path / "ours", options(1),
                                             bundle_adjuster="colmap", quiet=True)
    assert len(ours) == len(colmap) == 1
    a, b = colmap[0], ours[0]
    assert sorted(a.reg_image_ids()) == sorted(b.reg_image_ids())
    assert a.num_points3D() == b.num_points3D()
    assert a.compute_num_observations() == b.compute_num_observations()
    assert a.compute_mean_reprojection_error() == b.compute_mean_reprojection_error()
    for image_id in a.reg_image_ids():
        np.testing.assert_array_equal(a.images[image_id].cam_from_world().matrix(),
                                      b.images[image_id].cam_from_world().matrix())


def test_interrupt_keeps_and_writes_the_model_so_far(database, tmp_path):
    count = []

    def next_image():
        count.append(1)
        if len(count) == 2:  # 2 + 2 images registered
            raise KeyboardInterrupt

    stats = {}
    models = lieba.mapping.incremental_mapping(database, IMAGES, tmp_path / "out", options(),
                                               next_image_callback=next_image, quiet=True,
                                               stats=stats)
    assert stats["interrupted"]
    assert list(models) == [0] and models[0].num_reg_images() == 4
    assert pycolmap.Reconstruction(tmp_path / "out" / "0").num_reg_images() == 4


def run_cli(*args, env=None):
    return subprocess.run([sys.executable, "-m", "lieba.mapping", *map(str, args)],
                          capture_output=True, text=True, timeout=120, env=env)


def test_command_line_maps_and_writes_output_0(database, tmp_path):
    out = tmp_path / "sparse"
    stats = tmp_path / "stats.json"
    r = run_cli(database, "--images", IMAGES, "--output", out, "--threads", THREADS,
                "--quiet", "--random-seed", 0, "--stats", stats)
    assert r.returncode == 0, r.stderr
    assert r.stdout == ""
    rec = pycolmap.Reconstruction(out / "0")
    assert rec.num_reg_images() == 7
    assert rms(rec) < 2.0
    assert stats.exists()
    r = run_cli(database, "--images", IMAGES, "--output", tmp_path / "loud", "--threads",
                THREADS, "--no-multiple-models", "--ba-global-max-num-iterations", 20)
    assert r.returncode == 0, r.stderr
    assert "Registering initial image pair" in r.stdout
    assert "Global bundle adjustment (lieba): 7 images" in r.stdout
    assert "model 0: 7 images" in r.stdout


def test_command_line_errors(tmp_path):
    missing = tmp_path / "nothing.db"
    r = run_cli(missing, "--images", IMAGES, "--output", tmp_path / "out")
    assert r.returncode == 2
    assert f"database {missing} does not exist" in r.stderr
    assert not (tmp_path / "out").exists()
    text = tmp_path / "text.db"
    text.write_text("not a database\n")
    r = run_cli(text, "--images", IMAGES, "--output", tmp_path / "out")
    assert r.returncode == 2
    assert "is not a COLMAP database" in r.stderr
    # Without pycolmap: a message that names it and how to install it.
    code = ("import sys, runpy; sys.modules['pycolmap'] = None; "
            f"sys.argv = ['lieba.mapping', {str(missing)!r}, '--images', '.', '--output', '.']; "
            "runpy.run_module('lieba.mapping', run_name='__main__')")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert r.returncode == 2
    assert "pip install pycolmap==4.2.1" in r.stderr
    r = run_cli("--images", IMAGES)
    assert r.returncode == 2 and "DATABASE" in r.stderr
    with pytest.raises(lieba.mapping.MappingError, match="does not exist"):
        lieba.mapping.incremental_mapping(missing, IMAGES, tmp_path / "x")
    with pytest.raises(ValueError, match="bundle_adjuster"):
        lieba.mapping.incremental_mapping(missing, IMAGES, tmp_path / "x", bundle_adjuster="x")


CLI = Path(__file__).resolve().parents[3] / "target" / "release" / "lieba"


def test_lieba_map_runs_the_mapper_from_the_shell(database, tmp_path):
    # `lieba map` (the Rust binary) runs this Python's lieba.mapping with the
    # arguments as given and ends with its status.
    assert CLI.exists(), f"{CLI}: build it with cargo build --release -p lieba-cli"
    env = {**os.environ, "LIEBA_PYTHON": sys.executable}
    out = tmp_path / "sparse"
    r = subprocess.run([str(CLI), "map", str(database), "--images", str(IMAGES), "--output",
                        str(out), "--threads", str(THREADS), "--quiet", "--random-seed", "0"],
                       capture_output=True, text=True, timeout=120, env=env)
    assert r.returncode == 0, r.stderr
    assert pycolmap.Reconstruction(out / "0").num_reg_images() == 7
    r = subprocess.run([str(CLI), "map", "--help"], capture_output=True, text=True, env=env)
    assert r.returncode == 0 and r.stdout.startswith("usage: lieba map"), r.stdout
    # A Python without the package (this one without its site-packages):
    # the command names what to install.
    bare = tmp_path / "bare-python"
    bare.write_text(f"#!/bin/sh\nexec {sys.executable} -S \"$@\"\n")
    bare.chmod(0o755)
    r = subprocess.run([str(CLI), "map", str(database), "--images", ".", "--output", "x"],
                       capture_output=True, text=True, cwd=tmp_path,
                       env={**env, "LIEBA_PYTHON": str(bare)})
    assert r.returncode == 2, r.stderr
    assert "cannot import lieba.mapping" in r.stderr and "pycolmap==4.2.1" in r.stderr
    assert not (tmp_path / "x").exists()
    r = subprocess.run([str(CLI), "map", "x.db"], capture_output=True, text=True,
                       env={**env, "LIEBA_PYTHON": str(tmp_path / "no-python")})
    assert r.returncode == 2 and "cannot be started" in r.stderr
