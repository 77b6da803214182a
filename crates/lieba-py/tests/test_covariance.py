"""The covariance at the solution: Python's against the CLI's, and the COLMAP
gauge against pycolmap.estimate_ba_covariance on the same refined model
(pycolmap 4.2.1). pycolmap returns (JᵀJ)⁻¹ (no σ²), so lieba is run with
--sigma 1; its rotation tangent is the quaternion manifold's, a left
correction of half the angle, so lieba's rotation rows are halved."""

import json
import pathlib
import subprocess

import numpy as np
import pytest

import lieba

ROOT = pathlib.Path(__file__).resolve().parents[3]
DATA = ROOT / "data"
LIEBA = ROOT / "target" / "release" / "lieba"


def cli():
    if not LIEBA.exists():
        pytest.fail(f"{LIEBA} is missing: scripts/test builds it (cargo build --release -p lieba-cli)")
    return str(LIEBA)


def rel(a, b):
    a, b = np.asarray(a, float), np.asarray(b, float)
    return float(np.linalg.norm(a - b) / np.linalg.norm(b))


def test_result_covariance_is_the_clis(tmp_path):
    with pytest.warns(UserWarning, match="mirror image"):
        problem = lieba.read_vgg(DATA / "viff.xy", DATA / "dino_Ps.mat")
    result = lieba.solve(problem, threads=1)
    cov = result.covariance("lieba", cross=[("c0", "c1"), ("c1", "p5")], threads=1)
    assert cov.gauge == "lieba" and cov.sigma_estimated
    assert abs(cov.sigma - result.summary.final_e_px) < 1e-9
    assert cov.cameras.shape == (36, 9, 9) and cov.points.shape[1:] == (3, 3)
    assert np.isfinite(cov.cameras).all() and np.isfinite(cov.points).all()
    # Camera 1's pose is held in this gauge.
    assert not cov.cameras[0][3:, 3:].any()
    assert cov.cross[("c1", "p5")].shape == (9, 3)
    out = tmp_path / "cov.json"
    subprocess.run([cli(), "solve", "--quiet", "--threads", "1", "--covariance", str(out),
                    "--covariance-gauge", "lieba"], check=True, capture_output=True)
    c = json.loads(out.read_text())
    assert rel(cov.cameras, [x["covariance"] for x in c["cameras"]]) < 1e-9
    assert rel(cov.points, [x["covariance"] for x in c["points"]]) < 1e-9
    npz = tmp_path / "cov.npz"
    subprocess.run([cli(), "solve", "--quiet", "--threads", "1", "--covariance", str(npz),
                    "--covariance-gauge", "lieba", "--cross", "c1:p5"], check=True, capture_output=True)
    z = np.load(npz)
    assert str(z["gauge"][0]) == "lieba" and list(z["parameter_names"]) == cov.parameter_names
    assert rel(z["points"], cov.points) < 1e-9 and rel(z["cameras"], cov.cameras) < 1e-9
    assert rel(z["cross_c1_p5"], cov.cross[("c1", "p5")]) < 1e-9
    assert float(z["sigma_px"]) == pytest.approx(cov.sigma, rel=1e-12)
    with pytest.raises(ValueError, match="gauge"):
        result.covariance("nonsense")
    with pytest.raises(ValueError, match="cross block"):
        result.covariance(cross=[("c0", "q1")])


def test_colmaps_gauge_agrees_with_pycolmap(tmp_path):
    pycolmap = pytest.importorskip("pycolmap")
    from test_colmap_ba import synthesize
    rec = synthesize("SIMPLE_RADIAL", shared=True)
    model, refined = tmp_path / "model", tmp_path / "refined"
    model.mkdir()
    rec.write_text(str(model))
    common = ["--threads", "1", "--quiet"]
    subprocess.run([cli(), "solve", str(model), *common, "--output", str(refined),
                    "--gauge", "two-cams-from-world"], check=True, capture_output=True)
    out = tmp_path / "cov.json"
    subprocess.run([cli(), "solve", str(refined), *common, "--max-iterations", "0", "--sigma", "1",
                    "--covariance", str(out), "--covariance-gauge", "two-cams-from-world"],
                   check=True, capture_output=True)
    c = json.loads(out.read_text())
    lines = [l for l in (refined / "images.txt").read_text().splitlines() if l and not l.startswith("#")]
    images = [int(l.split()[0]) for l in lines[0::2]]
    assert images == sorted(images)

    crec = pycolmap.Reconstruction(str(refined))
    o = pycolmap.BundleAdjustmentOptions()
    o.refine_focal_length, o.refine_principal_point, o.refine_extra_params = True, False, True
    o.print_summary = False
    config = pycolmap.BundleAdjustmentConfig()
    for iid in images:
        config.add_image(iid)
    config.fix_gauge(pycolmap.BundleAdjustmentGauge.TWO_CAMS_FROM_WORLD)
    co = pycolmap.BACovarianceOptions()
    co.damping = 0.0
    co.params = pycolmap.BACovarianceOptionsParams.ALL
    adjuster = pycolmap.create_default_ceres_bundle_adjuster(o, config, crec)
    pc = pycolmap.estimate_ba_covariance(co, crec, adjuster)
    assert pc is not None

    names = c["parameter_names"]
    half = np.diag([0.5] * 3 + [1.0] * 3)
    compared = 0
    for cam in c["cameras"]:
        iid = images[cam["index"]]
        theirs = pc.get_cam_cov_from_world(iid)
        held = [names.index(n) for n in cam["gauge_held"] if names.index(n) < 6]
        if theirs is None:
            assert len(held) == 6, f"image {iid}: pycolmap holds it, lieba holds {cam['gauge_held']}"
            continue
        free = [k for k in range(6) if k not in held]
        ours = (half @ np.asarray(cam["covariance"], float)[:6, :6] @ half)[np.ix_(free, free)]
        assert rel(ours, theirs) < 1e-6, f"image {iid}"
        compared += 1
    assert compared == len(images) - 1
    cam0 = c["cameras"][0]
    intr = [k for k in range(6, len(names)) if names[k] not in cam0["held"]]
    camera = crec.cameras[crec.images[images[0]].camera_id]
    theirs = pc.get_other_params_cov(camera.params)
    assert rel(np.asarray(cam0["covariance"], float)[np.ix_(intr, intr)], theirs) < 1e-6
