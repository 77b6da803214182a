"""lieba from Python: arrays in and out, the same figures as the CLI,
validation errors, the callback, Ctrl-C and the GIL."""

import json
import os
import signal
import subprocess
import threading
import time
from pathlib import Path

import numpy as np
import pytest

import lieba

ROOT = Path(__file__).resolve().parents[3]
DATA = ROOT / "data"
CLI = ROOT / "target" / "release" / "lieba"


@pytest.fixture(scope="module")
def dino():
    with pytest.warns(UserWarning, match="mirror image"):
        return lieba.read_vgg(DATA / "viff.xy", DATA / "dino_Ps.mat")


def test_read_vgg_shapes_and_initialisation(dino):
    assert dino.camera_model == "kanatani"
    assert dino.cameras.shape == (36, 15) and dino.cameras.dtype == np.float64
    assert dino.points.shape == (4983, 3)
    assert dino.observations.shape == (16432, 4)
    init = dino.initialisation
    assert init["report"]["mirrored"] is True
    assert init["report"]["max_abs_skew_px"] > 1.0
    assert dino.track_rows[:3] == [0, 1, 2]


def test_paper_run_is_the_cli_bit_for_bit(dino, tmp_path):
    if not CLI.exists():
        pytest.skip(f"{CLI} not built (cargo build --release)")
    out = tmp_path / "cli.json"
    subprocess.run([str(CLI), "solve", "--strategy", "paper", "--gauge-axis", "y", "--threads", "1",
                    "--quiet", "--json", str(out)], check=True, capture_output=True)
    cli = json.loads(out.read_text())
    r = lieba.solve(dino, strategy="paper", gauge_axis="y", threads=1)
    s = r.summary.to_dict()
    for key in ("iterations", "linear_solves", "initial_cost", "final_cost", "final_e_px",
                "initial_cost_px2", "final_cost_px2", "num_unknowns", "termination"):
        assert s[key] == cli[key], key
    assert [h["e_px"] for h in s["history"]] == [h["e_px"] for h in cli["history"]]
    assert r.summary.iterations == 149
    assert f"{r.summary.final_e_px:.6f}" == "1.625876"
    assert not r.interrupted


def test_arrays_round_trip_to_the_same_solution(dino):
    again = lieba.Problem(dino.cameras, dino.points, dino.observations, camera_model="kanatani")
    np.testing.assert_array_equal(again.cameras, dino.cameras)
    # 20 of the 127 iterations the dinosaur takes: the stop is doubted.
    with pytest.warns(lieba.ResultWarning, match="stopped at max_iterations"):
        a = lieba.solve(dino, threads=1, max_iterations=20)
    assert a.summary.warnings and "max_iterations (20 accepted steps)" in a.summary.warnings[-1]
    with pytest.warns(lieba.ResultWarning):
        b = lieba.solve(again, threads=1, max_iterations=20)
    assert a.summary.final_cost == b.summary.final_cost
    np.testing.assert_array_equal(a.points, b.points)
    np.testing.assert_array_equal(a.cameras, b.cameras)
    # The input is not modified.
    np.testing.assert_array_equal(again.points, dino.points)


def test_the_preconditioner_is_recorded_and_an_unused_one_is_reported(dino):
    with pytest.warns(lieba.ResultWarning, match="max_iterations"):
        r = lieba.solve(dino, threads=1, max_iterations=2, linear_solver="iterative",
                        preconditioner="chain")
    assert r.summary.to_dict()["preconditioner"] == "chain"
    with pytest.warns(lieba.ResultWarning, match="max_iterations"), \
            pytest.warns(UserWarning, match="preconditioner chain not used"):
        r = lieba.solve(dino, threads=1, max_iterations=2, linear_solver="dense",
                        preconditioner="chain")
    assert r.summary.to_dict()["preconditioner"] is None


def test_default_strategy_reaches_the_minimum(dino):
    r = lieba.solve(dino, threads=2)
    # A clean solve: the summary's warnings list is there, and empty.
    assert r.summary.warnings == []
    assert r.summary.termination["reason"] == "function_tolerance"
    assert r.summary.iterations < 149
    assert r.summary.final_e_px < 1.6005


def small_problem():
    rng = np.random.default_rng(3)
    cams, obs = [], []
    pts = rng.normal(size=(30, 3))
    for k in range(4):
        a = 0.3 * k
        c, s = np.cos(a), np.sin(a)
        r = np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])  # columns: camera axes
        t = -4.0 * r[:, 2]
        cams.append(np.r_[600.0 + k, 320.0, 240.0, t, r.ravel()])
        for i, x in enumerate(pts):
            d = r.T @ (x - t)
            obs.append([k, i, 600.0 * d[0] / d[2] + 320.0 + rng.normal(0, 0.3),
                        600.0 * d[1] / d[2] + 240.0 + rng.normal(0, 0.3)])
    return np.array(cams), pts, np.array(obs)


@pytest.mark.parametrize("kwargs, message", [
    (dict(cameras=np.zeros((4, 14))), "cameras: shape (4, 14), expected (N, 15)"),
    (dict(cameras=np.array([["a"] * 15] * 4)), "cameras: dtype"),
    (dict(points=np.zeros(30)), "points: shape (30,), expected (N, 3)"),
    (dict(camera_model="pinhole"), "camera_model 'pinhole'"),
    (dict(fixed_points=np.zeros(30)), "fixed_points: dtype float64, expected bool"),
    (dict(fixed_cameras=np.zeros((4, 8), dtype=bool)), "fixed_cameras: shape (4, 8), expected (4, 9)"),
])
def test_validation_errors(kwargs, message):
    cams, pts, obs = small_problem()
    args = dict(cameras=cams, points=pts, observations=obs)
    args.update(kwargs)
    with pytest.raises(ValueError, match=message.replace("(", r"\(").replace(")", r"\)")):
        lieba.Problem(**args)


def test_index_and_value_errors():
    cams, pts, obs = small_problem()
    o = obs.copy(); o[5, 0] = 4
    with pytest.raises(ValueError, match=r"observations\[5\]: camera index 4.0 is not an integer in \[0, 4\)"):
        lieba.Problem(cams, pts, o)
    o = obs.copy(); o[7, 1] = 2.5
    with pytest.raises(ValueError, match=r"observations\[7\]: point index 2.5"):
        lieba.Problem(cams, pts, o)
    p = pts.copy(); p[3, 1] = np.nan
    with pytest.raises(ValueError, match=r"points: non-finite value nan at index \(3, 1\)"):
        lieba.Problem(cams, p, obs)
    c = cams.copy(); c[2, 6] = 2.0
    with pytest.raises(ValueError, match=r"cameras\[2\]: R is not a rotation"):
        lieba.Problem(c, pts, obs)
    # A repeated observation is a second residual of its camera and point.
    o = np.vstack([obs, obs[:1]])
    twice = lieba.Problem(cams, pts, o)
    assert len(twice.observations) == len(obs) + 1
    once, alone = lieba.Problem(cams, pts, obs), lieba.Problem(cams, pts, obs[:1])
    assert twice.cost_px2() == pytest.approx(once.cost_px2() + alone.cost_px2(), rel=1e-12)
    with pytest.raises(ValueError, match="linear_solver 'pcg': expected auto, dense, sparse or iterative"):
        lieba.solve(lieba.Problem(cams, pts, obs), linear_solver="pcg")
    with pytest.raises(ValueError, match="unknown loss 'tukey'"):
        lieba.solve(lieba.Problem(cams, pts, obs), loss="tukey:1")
    r = lieba.solve(lieba.Problem(cams, pts, obs), loss="huber:1.0", threads=1)
    assert r.summary.loss == "huber:1" and r.summary.final_cost < r.summary.initial_cost
    with pytest.raises(ValueError, match="epsilon"):
        lieba.solve(lieba.Problem(cams, pts, obs), strategy="paper", epsilon=-1.0)


def test_reader_errors_name_file_and_line(tmp_path):
    bad = tmp_path / "tracks.xy"
    lines = (DATA / "viff.xy").read_text().splitlines()[:20]
    lines[6] = lines[6].replace("-1.00", "x", 1)
    bad.write_text("\n".join(lines) + "\n")
    with pytest.raises(ValueError, match=r"tracks.xy: line 7: field \d+ 'x' is not a number"):
        lieba.read_vgg(bad, DATA / "dino_Ps.mat")
    with pytest.raises(OSError, match="missing.xy"):
        lieba.read_vgg(tmp_path / "missing.xy", DATA / "dino_Ps.mat")


def test_fixed_masks():
    cams, pts, obs = small_problem()
    fixed_c = np.zeros((4, 9), dtype=bool)
    fixed_c[:, 1:3] = True  # principal points
    fixed_p = np.zeros(30, dtype=bool)
    fixed_p[[2, 11]] = True
    r = lieba.solve(lieba.Problem(cams, pts, obs, fixed_cameras=fixed_c, fixed_points=fixed_p), threads=1)
    np.testing.assert_array_equal(r.cameras[:, 1:3], cams[:, 1:3])
    np.testing.assert_array_equal(r.points[[2, 11]], pts[[2, 11]])
    assert r.summary.num_unknowns == 3 * 28 + 4 * 7  # constant points fix the frame: no gauge
    assert r.summary.gauge_axis == "none"


def test_callback_sees_every_trial_and_can_stop(dino):
    seen = []

    def cb(record):
        seen.append(record)
        # The first record is the initial state (iteration 0, accepted).
        return False if sum(r["accepted"] for r in seen) >= 4 else None

    r = lieba.solve(dino, strategy="paper", gauge_axis="y", threads=2, callback=cb)
    assert r.interrupted and r.stopped_by == "callback"
    assert r.summary.iterations == 3
    assert seen[0]["iteration"] == 0 and seen[0]["step_norm"] is None
    assert seen[0]["cost_px2"] == pytest.approx(r.summary.initial_cost_px2, rel=1e-15)
    assert set(seen[0]) == {"iteration", "e_px", "cost", "cost_px2", "damping", "step_norm",
                            "linear_iterations", "accepted", "seconds"}
    assert r.summary.final_cost_px2 == pytest.approx(r.problem.cost_px2(), rel=1e-12)


def test_callback_exception_propagates(dino):
    def cb(record):
        raise RuntimeError("from the callback")

    with pytest.raises(RuntimeError, match="from the callback"):
        lieba.solve(dino, threads=1, callback=cb)


def test_ctrl_c_returns_the_best_state_marked_interrupted(dino):
    # A process started in the background inherits SIGINT ignored, and then
    # Python installs no KeyboardInterrupt handler: install it here.
    previous = signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        timer = threading.Timer(0.15, lambda: os.kill(os.getpid(), signal.SIGINT))
        timer.start()
        r = lieba.solve(dino, strategy="paper", gauge_axis="y", epsilon=0.0, max_iterations=100000, threads=1)
        timer.join()
    finally:
        signal.signal(signal.SIGINT, previous)
    assert r.interrupted and r.stopped_by == "keyboard_interrupt"
    assert 0 < r.summary.iterations < 100000
    assert r.summary.final_cost < r.summary.initial_cost
    assert r.summary.final_cost_px2 == pytest.approx(r.problem.cost_px2(), rel=1e-12)


def test_the_gil_is_released_while_solving(dino):
    ticks = [0]
    stop = threading.Event()

    def spin():
        while not stop.is_set():
            ticks[0] += 1
            time.sleep(0.001)

    t = threading.Thread(target=spin)
    t.start()
    start = time.perf_counter()
    lieba.solve(dino, strategy="paper", gauge_axis="y", threads=1)
    elapsed = time.perf_counter() - start
    stop.set()
    t.join()
    # The other thread ran throughout (about one tick per millisecond).
    assert ticks[0] > 0.3 * elapsed * 1000


def test_write_reconstruction(dino, tmp_path):
    with pytest.warns(lieba.ResultWarning, match="max_iterations"):
        r = lieba.solve(dino, threads=2, max_iterations=2)
    lieba.write_reconstruction(r.problem, tmp_path / "out")
    assert sorted(p.name for p in (tmp_path / "out").iterdir()) == [
        "cameras.txt", "points.ply", "points.txt", "projections.txt"]


BAL = DATA / "bal" / "dubrovnik-3-7-pre.txt"


def test_bal_round_trip_is_the_cli_bit_for_bit(tmp_path):
    p = lieba.read_bal(BAL)
    assert p.camera_model == "bal" and p.cameras.shape == (3, 9) and p.observations.shape == (19, 4)
    assert p.cost_px2() == pytest.approx(2.7642199844e03, rel=1e-10)
    # The file's own numbers as arrays give the problem the reader gives.
    tokens = BAL.read_text().split()
    nc, npt, no = map(int, tokens[:3])
    body = np.array(tokens[3:], dtype=float)
    obs = body[: 4 * no].reshape(no, 4)
    cams = body[4 * no : 4 * no + 9 * nc].reshape(nc, 9)
    pts = body[4 * no + 9 * nc :].reshape(npt, 3)
    again = lieba.Problem(cams, pts, obs, camera_model="bal")
    a = lieba.solve(p, threads=1)
    b = lieba.solve(again, threads=1)
    assert a.summary.final_cost_px2 < 0.2 * a.summary.initial_cost_px2
    assert a.summary.final_cost == b.summary.final_cost
    np.testing.assert_array_equal(b.points, a.points)
    lieba.write_bal(a.problem, tmp_path / "out.txt")
    back = lieba.read_bal(tmp_path / "out.txt")
    np.testing.assert_array_equal(back.points, a.points)
    if CLI.exists():
        out = tmp_path / "cli.json"
        subprocess.run([str(CLI), "solve", str(BAL), "--threads", "1", "--quiet", "--json", str(out)],
                       check=True, capture_output=True)
        cli = json.loads(out.read_text())
        assert a.summary.final_cost == cli["final_cost"]
        assert a.summary.iterations == cli["iterations"]


def test_bal_errors(tmp_path):
    bad = tmp_path / "bad.txt"
    bad.write_text("3 7 4000000000\n0 0 1 2\n")
    with pytest.raises(ValueError, match="header claims 4000000000 observations"):
        lieba.read_bal(bad)
    with pytest.raises(ValueError, match="write_bal writes BAL problems"):
        with pytest.warns(UserWarning, match="mirror image"):
            dino = lieba.read_vgg(DATA / "viff.xy", DATA / "dino_Ps.mat")
        lieba.write_bal(dino, tmp_path / "x.txt")


def test_solve_writes_the_html_report(dino, tmp_path):
    path = tmp_path / "report.html"
    with pytest.warns(lieba.ResultWarning, match="max_iterations"):
        r = lieba.solve(dino, threads=2, max_iterations=3, report=path)
    html = path.read_text()
    for fig in ("fig-convergence", "fig-sparsity", "fig-scene", "fig-residuals", "fig-residuals-per-camera"):
        assert f'<div id="{fig}"' in html
    assert "<script src" not in html
    assert f"<td>iterations</td><td class=\"num\">{r.summary.iterations}</td>" in html
    assert not list(tmp_path.glob("*.tmp*"))


def test_a_hostile_but_legal_problem_is_doubted_not_reported_as_success():
    # Dubrovnik's 3 cameras with focal lengths of 1e-12 px: the cost stops
    # falling after a step, far beyond pixel noise; the result comes back
    # with a ResultWarning that names the RMS, also in summary.warnings.
    p = lieba.read_bal(BAL)
    cams = p.cameras.copy()
    cams[:, 6] = 1e-12
    q = lieba.Problem(cams, p.points, p.observations, camera_model="bal")
    with pytest.warns(lieba.ResultWarning, match="far beyond pixel noise") as caught:
        r = lieba.solve(q, threads=1)
    assert r.summary.termination["reason"] != "converged"
    doubts = [str(w.message) for w in caught if w.category is lieba.ResultWarning]
    assert doubts and all(d in r.summary.warnings for d in doubts)
