"""lieba.distributed on a local Ray: the same solve as lieba.solve over 1, 2
and 4 shards (iterations and stop exactly, final cost to 1e-9), a BAL file
read by the shards themselves and written back, a shard killed mid-solve,
the shell command. Skipped (and so failing scripts/test, which installs
Ray) without Ray."""

import json
import os
import signal
import subprocess
import sys
import warnings
from pathlib import Path

import numpy as np
import pytest

ray = pytest.importorskip("ray")

import lieba  # noqa: E402
import lieba.distributed as ld  # noqa: E402

ROOT = Path(__file__).resolve().parents[3]
DATA = ROOT / "data"


@pytest.fixture(scope="module", autouse=True)
def local_ray():
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        ray.init(num_cpus=2, include_dashboard=False, logging_level="error", log_to_driver=False)
    yield
    ray.shutdown()


@pytest.fixture(scope="module")
def dinosaur():
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the mirror-image note of the initial values
        return lieba.read_vgg(DATA / "viff.xy", DATA / "dino_Ps.mat")


def synthetic_bal(tmp_path, cameras=16, points=1200):
    """A seeded ring of BAL cameras around points near the origin, each
    point seen by 4 consecutive cameras, with noisy initial values."""
    path = tmp_path / "synthetic.bal"
    rng = np.random.default_rng(3)
    angles = np.linspace(0, 2 * np.pi, cameras, endpoint=False)
    cams = []
    for a in angles:
        # camera looking at the origin from radius 10 (BAL: P = R X + t, looks down -z)
        c = np.array([10 * np.cos(a), 10 * np.sin(a), 0.0])
        z = c / np.linalg.norm(c)  # -z axis points to the origin: camera z = +c direction
        x = np.array([-np.sin(a), np.cos(a), 0.0])
        y = np.cross(z, x)
        R = np.stack([x, y, z])
        t = -R @ c
        w = _rotvec(R)
        cams.append([*w, *t, 500.0, 0.0, 0.0])
    cams = np.array(cams)
    X = rng.uniform(-2, 2, size=(points, 3))
    obs = []
    for j, x in enumerate(X):
        first = rng.integers(cameras)
        for k in range(4):
            i = (first + k) % cameras
            w, t, f = cams[i, :3], cams[i, 3:6], cams[i, 6]
            P = _rodrigues(w) @ x + t
            p = -P[:2] / P[2] * f + rng.normal(0, 0.5, 2)
            obs.append([i, j, *p])
    noisy = cams.copy()
    noisy[:, 3:6] += rng.normal(0, 0.01, (cameras, 3))
    pb = lieba.Problem(noisy, X + rng.normal(0, 0.01, X.shape), np.array(obs), camera_model="bal")
    lieba.write_bal(pb, path)
    return path


def _rodrigues(w):
    th = np.linalg.norm(w)
    if th < 1e-12:
        return np.eye(3)
    k = w / th
    K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + np.sin(th) * K + (1 - np.cos(th)) * K @ K


def _rotvec(R):
    th = np.arccos(np.clip((np.trace(R) - 1) / 2, -1, 1))
    if th < 1e-12:
        return np.zeros(3)
    w = np.array([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]]) / (2 * np.sin(th))
    return w * th


def assert_same(single, distributed):
    a, b = single.summary, distributed.summary
    assert a.iterations == b.iterations
    assert a.termination["reason"] == b.termination["reason"]
    assert abs(a.final_cost_px2 - b.final_cost_px2) <= 1e-9 * a.final_cost_px2
    assert a.num_unknowns == b.num_unknowns and a.num_observations == b.num_observations


@pytest.mark.parametrize("shards", [1, 2, 4])
def test_the_paper_run_on_the_dinosaur_is_the_single_machine_one(dinosaur, shards):
    options = dict(strategy="paper", gauge_axis="y", threads=1)
    single = lieba.solve(dinosaur, **options)
    result = ld.solve(dinosaur, shards=shards, **options)
    assert_same(single, result)
    assert result.summary.iterations == 149
    # The same values to the order of the sums.
    np.testing.assert_allclose(result.problem.points, single.problem.points, rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(result.problem.cameras, single.problem.cameras, rtol=1e-9, atol=1e-9)
    stats = result.stats
    assert stats["shards"] == shards and len(stats["shard"]) == shards
    assert sum(s["points"] for s in stats["shard"]) == dinosaur.points.shape[0]
    assert stats["bytes_per_iteration"] > 0 and stats["communication_seconds"] >= 0
    d = result.summary.to_dict()["distributed"]
    assert d["shards"] == shards and all(s["peak_rss_bytes"] > 0 for s in d["shard"])


@pytest.mark.parametrize("shards", [1, 2, 4])
def test_shards_read_a_bal_file_themselves_and_the_output_is_lieba_solves(tmp_path, shards):
    path = synthetic_bal(tmp_path)
    options = dict(threads=1, linear_solver="sparse")
    single = lieba.solve(lieba.read_bal(path), **options)
    out = tmp_path / f"refined-{shards}.bal"
    result = ld.solve(path, shards=shards, output=out, **options)
    assert_same(single, result)
    assert np.array_equal(result.point_ids, np.arange(single.problem.points.shape[0]))
    assert np.abs(result.points - single.problem.points).max() < 1e-8
    back = lieba.read_bal(out)
    assert np.array_equal(back.observations, single.problem.observations)
    assert np.abs(back.points - single.problem.points).max() < 1e-8
    assert not [p for p in os.listdir(tmp_path) if p.startswith(".")], "no part file left"


def test_the_iterative_solver_runs_matrix_free_over_the_shards(tmp_path):
    path = synthetic_bal(tmp_path)
    options = dict(threads=1, linear_solver="iterative")
    single = lieba.solve(lieba.read_bal(path), **options)
    result = ld.solve(path, shards=2, **options)
    assert_same(single, result)
    assert result.summary.linear_solver == "iterative"


def _shard_pids():
    pids = []
    for d in os.listdir("/proc"):
        if d.isdigit():
            try:
                cmd = Path(f"/proc/{d}/cmdline").read_bytes()
            except OSError:
                continue
            if cmd.startswith(b"ray::ShardActor"):
                pids.append(int(d))
    return pids


def test_a_shard_killed_mid_solve_is_restarted_and_the_solve_is_unchanged(dinosaur):
    options = dict(strategy="paper", gauge_axis="y", threads=1)
    single = lieba.solve(dinosaur, **options)
    killed = []

    def kill_one(record):
        if record["iteration"] == 40 and not killed:
            pids = _shard_pids()
            assert pids, "the shards run as ray::ShardActor processes"
            os.kill(pids[0], signal.SIGKILL)
            killed.append(pids[0])
        return True

    with pytest.warns(RuntimeWarning, match="shard .* died"):
        result = ld.solve(dinosaur, shards=2, callback=kill_one, checkpoint_every=5, **options)
    assert killed
    assert result.stats["restarts"] == 1
    assert_same(single, result)
    np.testing.assert_allclose(result.problem.points, single.problem.points, rtol=1e-9, atol=1e-9)


def test_a_callback_returning_false_keeps_the_best_state(dinosaur):
    result = ld.solve(dinosaur, shards=2, strategy="paper", gauge_axis="y", threads=1,
                      callback=lambda r: r["iteration"] < 10)
    assert result.interrupted and result.summary.iterations == 10
    assert result.summary.final_cost_px2 < result.summary.initial_cost_px2


def test_errors_name_the_problem(tmp_path, dinosaur):
    with pytest.raises(OSError, match="no such file"):
        ld.solve(tmp_path / "missing.bal", shards=2)
    lines = synthetic_bal(tmp_path).read_text().splitlines()
    lines[2] = "1 0 x 4"
    bad = tmp_path / "bad.bal"
    bad.write_text("\n".join(lines) + "\n")
    with pytest.raises(ValueError, match=r"bad\.bal: line 3: .*'x'"):
        ld.solve(bad, shards=2)
    with pytest.raises(ValueError, match="shard .* gets no point"):
        ld.solve(dinosaur, shards=40)
    with pytest.raises(ValueError, match="output"):
        ld.solve(dinosaur, shards=1, output=tmp_path / "x.bal")


def test_the_shell_command_writes_the_json_and_the_output(tmp_path):
    path = synthetic_bal(tmp_path)
    js, out = tmp_path / "summary.json", tmp_path / "out"
    # lieba solve's flags (--no-extrapolation, not a name of its own), and
    # --output DIR as lieba solve writes it: DIR/problem.txt.
    run = subprocess.run(
        [sys.executable, "-m", "lieba.distributed", str(path), "--shards", "2", "--threads", "1",
         "--json", str(js), "--output", str(out), "--quiet", "--no-extrapolation"],
        capture_output=True, text=True, timeout=600)
    assert run.returncode == 0, run.stderr
    summary = json.loads(js.read_text())
    assert summary["distributed"]["shards"] == 2
    assert summary["iterations"] > 0 and summary["final_cost_px2"] < summary["initial_cost_px2"]
    assert lieba.read_bal(out / "problem.txt").points.shape[0] == summary["num_points"]
    cli_flags = subprocess.run([str(ROOT / "target" / "release" / "lieba"), "solve", "--help"],
                               capture_output=True, text=True).stdout
    ours = subprocess.run([sys.executable, "-m", "lieba.distributed", "--help"],
                          capture_output=True, text=True).stdout
    for name, flag, _sets in lieba._lieba.option_flags():
        assert f"--{flag}" in cli_flags and f"--{flag}" in ours, flag
    # A stop at the limit is doubted, as by lieba solve: status 3.
    cut = subprocess.run(
        [sys.executable, "-m", "lieba.distributed", str(path), "--shards", "2", "--threads", "1",
         "--max-iterations", "1", "--quiet"], capture_output=True, text=True, timeout=600)
    assert cut.returncode == 3, cut.stderr
    assert "stopped at max_iterations" in cut.stderr
    assert "MiB moved per iteration" in run.stdout
    bad = subprocess.run([sys.executable, "-m", "lieba.distributed", str(tmp_path / "none.bal")],
                         capture_output=True, text=True, timeout=600)
    assert bad.returncode == 1 and "no such file" in bad.stderr


MAUPERTUIS = DATA / "colmap-maupertuis"


@pytest.mark.parametrize("shards", [1, 3])
def test_a_colmap_model_is_refined_as_lieba_solve_refines_it(tmp_path, shards):
    pycolmap = pytest.importorskip("pycolmap")
    from lieba import colmap
    single_out, out = tmp_path / "single", tmp_path / "distributed"
    # The model has 5 images that see a point through 2 keypoints: merged.
    with pytest.warns(UserWarning, match="several keypoints"):
        single = colmap.refine(MAUPERTUIS, single_out, threads=1)
    with pytest.warns(UserWarning, match="several keypoints") as said:
        result = ld.solve(MAUPERTUIS, shards=shards, output=out, threads=1)
    assert len([w for w in said if "several keypoints" in str(w.message)]) == 1, "said once"
    a, b = single, result.summary
    assert a.iterations == b.iterations and a.termination["reason"] == b.termination["reason"]
    assert abs(a.final_cost_px2 - b.final_cost_px2) <= 1e-9 * a.final_cost_px2
    ra, rb = pycolmap.Reconstruction(str(single_out)), pycolmap.Reconstruction(str(out))
    assert set(ra.points3D) == set(rb.points3D) and set(ra.images) == set(rb.images)
    for pid, p in ra.points3D.items():
        np.testing.assert_allclose(rb.points3D[pid].xyz, p.xyz, rtol=1e-9, atol=1e-9)
    for cid, c in ra.cameras.items():
        np.testing.assert_allclose(rb.cameras[cid].params, c.params, rtol=1e-9)
