#!/usr/bin/env python3
"""lieba against COLMAP's bundle adjuster (pycolmap, Ceres inside) on the
Oxford dinosaur, from the same initial values, same thread count.

    .venv/bin/python bench/colmap_dino.py [--threads 2] [--repeat 3]
        [--lieba PATH] [--tight-iterations 10000] [--json out.json]

(.venv is the one scripts/test builds: the `lieba` Python package and
pycolmap 4.2.1.)  Without --lieba the CLI is built with cargo and
target/release/lieba is used.

The same initial values.  `lieba.read_vgg` (the Python binding of the CLI's
reader: Appendix A decomposition with f = (fx + fy)/2, Appendix B
triangulation, the mirror image X -> -X because the projection matrices put
the points behind the cameras) gives the cameras and points the CLI starts
from.  They are copied into an in-memory pycolmap Reconstruction: one
SIMPLE_PINHOLE camera (f, cx, cy) per image, cam_from_world = (R^T, -R^T t)
from lieba's (R with the camera axes as columns, optical centre t), one
Point2D per observation, one Point3D per lieba point with its track.  Both
projections are f x/z + c with no pixel offset, so the cost is the same
function; the script checks that ½Σr² of the reconstruction (computed with
pycolmap's own Image.project_point), lieba's initial cost from the CLI's
JSON and Ceres' initial cost agree to 1e-9 relative.

COLMAP's adjuster: pycolmap.create_default_bundle_adjuster with every image
in the config, refine_focal_length and refine_principal_point on, no extra
parameters (SIMPLE_PINHOLE has none), trivial loss, the gauge fixed by
BundleAdjustmentGauge.TWO_CAMS_FROM_WORLD (first pose constant, one
translation coordinate of the second: 7 dof, the minimum -- Ceres reports
15266 effective parameters, lieba's unknown count), the linear solver chosen
by COLMAP (DENSE_SCHUR for 36 images), num_threads = --threads and
min_num_residuals_for_cpu_multi_threading = 0 (COLMAP otherwise forces one
thread below 50000 residuals; the dinosaur has 32864).  Two configurations:
COLMAP's default solver options (max_num_iterations 100, function_tolerance
0, gradient_tolerance 1e-4) and tight ones (function_tolerance 1e-10,
gradient_tolerance 1e-10, max_num_iterations --tight-iterations).

lieba: `lieba solve --threads T --quiet --json` (default strategy) and
`--strategy paper --gauge-axis y`.

e is lieba's (method.md §7, Eq. 33): e = f0 sqrt(E / dof) with E = Σ(r/f0)²,
i.e. e = sqrt(Σr² / dof), dof = 2n - (3N + 9M - 7) = 17598 -- the residual
sum of squares over the degrees of freedom, not over the 2n residual
components (that RMS is also printed, as "rms").  cost = ½Σr² in px² (the
Ceres convention).  Seconds: lieba's seconds.total (the solve; reading and
initial values excluded), Ceres' total_time_in_seconds (preprocessor,
minimizer, postprocessor; building the reconstruction and COLMAP's problem
excluded).  Medians over --repeat runs (the tight COLMAP run: --tight-repeat).
"time to reach": the cumulative solve time of lieba's first accepted
iteration whose ½Σr² is at or below the peer's final ½Σr² x (1 + 1e-6)
(from lieba's JSON history), and the other way round from Ceres'
per-iteration lines (minimizer_progress_to_stdout, captured from fd 1;
their costs have 7 significant digits, their times are since Solve()).
"""
import argparse
import json
import math
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
CONVERGED_E = 1.600295
PAPER_E = 1.625876
REACH_TOL = 1e-6          # "reached" = at or below the target cost x (1 + 1e-6), as bench/compare.py


def parse_args():
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--threads", type=int, default=2)
    p.add_argument("--repeat", type=int, default=3, help="runs of lieba and of COLMAP default (median)")
    p.add_argument("--tight-repeat", type=int, default=1, help="runs of COLMAP tight (median)")
    p.add_argument("--tight-iterations", type=int, default=10000)
    p.add_argument("--lieba", type=Path, default=None, help="lieba binary (default: cargo build)")
    p.add_argument("--tracks", type=Path, default=ROOT / "data" / "viff.xy")
    p.add_argument("--projections", type=Path, default=ROOT / "data" / "dino_Ps.mat")
    p.add_argument("--json", type=Path, default=None)
    return p.parse_args()


# ---------------------------------------------------------------- lieba
def run_lieba(binary, args, extra, name):
    runs = []
    for _ in range(args.repeat):
        with tempfile.TemporaryDirectory() as d:
            j = Path(d) / "s.json"
            subprocess.run([str(binary), "solve", "--tracks", str(args.tracks), "--projections",
                            str(args.projections), "--threads", str(args.threads), "--quiet",
                            "--json", str(j)] + extra, check=True, capture_output=True)
            runs.append(json.loads(j.read_text()))
    runs.sort(key=lambda s: s["seconds"]["total"])
    s = runs[len(runs) // 2]                      # the median run (its history too)
    return dict(solver=name, threads=s["threads"], initial=s["initial_cost_px2"],
                final=s["final_cost_px2"], initial_e=s["initial_e_px"], final_e=s["final_e_px"],
                steps=s["iterations"], solves=s["linear_solves"],
                seconds=statistics.median(r["seconds"]["total"] for r in runs),
                all_seconds=[r["seconds"]["total"] for r in runs],
                termination=s["termination"]["reason"], dof=s["dof"], n_obs=s["num_observations"],
                history=[(h["cost_px2"], h["seconds"]) for h in s["history"] if h["accepted"]])


# ---------------------------------------------------------------- COLMAP
def build_reconstruction(pycolmap, problem):
    """An in-memory pycolmap Reconstruction holding lieba's initial values."""
    cams, pts, obs = problem.cameras, problem.points, problem.observations
    ci, pj = obs[:, 0].astype(int), obs[:, 1].astype(int)
    rec = pycolmap.Reconstruction()
    slot = np.zeros(len(obs), dtype=int)          # index of each observation in its image
    for k in range(len(cams)):
        rec.add_camera_with_trivial_rig(pycolmap.Camera(
            model="SIMPLE_PINHOLE", width=720, height=576, params=list(cams[k, :3]), camera_id=k + 1))
    for k in range(len(cams)):
        sel = np.flatnonzero(ci == k)
        slot[sel] = np.arange(len(sel))
        image = pycolmap.Image(name=f"viff.{k:03d}.ppm",
                               points2D=pycolmap.Point2DList([pycolmap.Point2D(obs[i, 2:4]) for i in sel]),
                               camera_id=k + 1, image_id=k + 1)
        r, t = cams[k, 6:].reshape(3, 3), cams[k, 3:6]
        rec.add_image_with_trivial_frame(image, pycolmap.Rigid3d(pycolmap.Rotation3d(r.T), -r.T @ t))
    by_point = np.argsort(pj, kind="stable")
    starts = np.searchsorted(pj[by_point], np.arange(len(pts) + 1))
    for j in range(len(pts)):
        track = pycolmap.Track()
        for i in by_point[starts[j]:starts[j + 1]]:
            track.add_element(int(ci[i]) + 1, int(slot[i]))
        rec.add_point3D(pts[j], track)
    return rec


def colmap_cost(rec):
    """½Σr² (px²) and the number of observations, by pycolmap's projection."""
    total, n = 0.0, 0
    for iid in rec.reg_image_ids():
        image = rec.images[iid]
        for idx in image.get_observation_point2D_idxs():
            p2 = image.points2D[idx]
            r = np.asarray(image.project_point(rec.points3D[p2.point3D_id].xyz)) - np.asarray(p2.xy)
            total += 0.5 * float(r @ r)
            n += 1
    return total, n


def parse_progress(text):
    """(cost, cumulative seconds) of Ceres' successful iterations, from its
    per-iteration lines (iter cost cost_change |gradient| |step| tr_ratio
    tr_radius ls_iter iter_time total_time); costs have 7 digits."""
    out = []
    for line in text.splitlines():
        f = line.split()
        if len(f) == 10 and f[0].isdigit() and float(f[2]) >= 0:
            out.append((float(f[1]), float(f[9])))
    return out


def run_colmap(pycolmap, problem, args, name, tight, repeat):
    runs = []
    for _ in range(repeat):
        rec = build_reconstruction(pycolmap, problem)
        o = pycolmap.BundleAdjustmentOptions()
        o.refine_focal_length = True
        o.refine_principal_point = True
        o.refine_extra_params = False
        o.print_summary = False
        o.ceres.solver_options.num_threads = args.threads
        o.ceres.min_num_residuals_for_cpu_multi_threading = 0
        if tight:
            so = o.ceres.solver_options
            so.function_tolerance = 1e-10
            so.gradient_tolerance = 1e-10
            so.max_num_iterations = args.tight_iterations
        config = pycolmap.BundleAdjustmentConfig()
        for iid in rec.reg_image_ids():
            config.add_image(iid)
        config.fix_gauge(pycolmap.BundleAdjustmentGauge.TWO_CAMS_FROM_WORLD)
        so = o.ceres.solver_options
        so.logging_type = type(so.logging_type).PER_MINIMIZER_ITERATION
        so.minimizer_progress_to_stdout = True     # Ceres' iteration lines, for the history
        adjuster = pycolmap.create_default_bundle_adjuster(o, config, rec)
        sys.stdout.flush()
        saved = os.dup(1)
        with tempfile.TemporaryFile(mode="w+") as log:
            os.dup2(log.fileno(), 1)
            try:
                t0 = time.perf_counter()
                summary = adjuster.solve()
                wall = time.perf_counter() - t0
            finally:
                sys.stdout.flush()
                os.dup2(saved, 1)
                os.close(saved)
            log.seek(0)
            history = parse_progress(log.read())
        cs = summary.ceres_summary
        final, _ = colmap_cost(rec)
        runs.append(dict(cs=cs, wall=wall, final_check=final, history=history))
    runs.sort(key=lambda r: r["cs"].total_time_in_seconds)
    r = runs[len(runs) // 2]
    cs = r["cs"]
    return dict(solver=name, threads=cs.num_threads_used, initial=cs.initial_cost, final=cs.final_cost,
                final_check=r["final_check"],
                # Ceres counts iteration 0 as a successful step
                steps=cs.num_successful_steps - 1, solves=cs.num_linear_solves,
                seconds=statistics.median(x["cs"].total_time_in_seconds for x in runs),
                all_seconds=[x["cs"].total_time_in_seconds for x in runs],
                wall=statistics.median(x["wall"] for x in runs),
                termination=f"{cs.termination_type.name}: {cs.message}",
                linear_solver=cs.linear_solver_type_used.name,
                effective_parameters=cs.num_effective_parameters_reduced, history=r["history"])


# ---------------------------------------------------------------- main
def main():
    args = parse_args()
    import pycolmap
    import lieba

    binary = args.lieba
    if binary is None:
        subprocess.run(["cargo", "build", "--release", "--quiet", "-p", "lieba-cli"], cwd=ROOT, check=True)
        binary = ROOT / "target" / "release" / "lieba"

    problem = lieba.read_vgg(str(args.tracks), str(args.projections))
    rows = [run_lieba(binary, args, [], "lieba default"),
            run_lieba(binary, args, ["--strategy", "paper", "--gauge-axis", "y"], "lieba paper (y gauge)")]
    dof, n_obs = rows[0]["dof"], rows[0]["n_obs"]

    def e_of(cost):                                # Eq. 33: sqrt(Σr² / dof)
        return math.sqrt(2 * cost / dof)

    def rms_of(cost):                              # RMS over the 2n residual components
        return math.sqrt(2 * cost / (2 * n_obs))

    for r in rows:                                 # e as lieba prints it is sqrt(2 cost / dof)
        for c, e in ((r["initial"], r["initial_e"]), (r["final"], r["final_e"])):
            assert abs(e_of(c) - e) < 1e-9 * e, (r["solver"], e_of(c), e)

    rec0 = build_reconstruction(pycolmap, problem)
    c0, n0 = colmap_cost(rec0)
    assert n0 == n_obs, (n0, n_obs)
    for r in rows:
        assert abs(r["initial"] - c0) < 1e-9 * c0, ("initial values differ", r["initial"], c0)

    peers = [run_colmap(pycolmap, problem, args, "COLMAP default", False, args.repeat),
             run_colmap(pycolmap, problem, args, "COLMAP tight", True, args.tight_repeat)]
    for p in peers:
        assert abs(p["initial"] - c0) < 1e-9 * c0, ("Ceres' initial cost differs", p["initial"], c0)
        assert abs(p["final"] - p["final_check"]) < 1e-6 * p["final"], (p["final"], p["final_check"])

    print(f"Oxford dinosaur: {problem}; dof {dof}; threads {args.threads}; pycolmap {pycolmap.__version__}")
    print(f"same initial values: ½Σr² = {c0:.6f} px² (pycolmap's projection) = lieba's "
          f"{rows[0]['initial']:.6f} = Ceres' {peers[0]['initial']:.6f}")
    print("e = sqrt(Σr²/dof) px (lieba's Eq. 33), rms = sqrt(Σr²/2n) px, cost = ½Σr² px²; "
          f"seconds: median of {args.repeat} (COLMAP tight: {args.tight_repeat})")
    print(f"converged minimum e = {CONVERGED_E} px (½Σr² = 22533.75 px²); the paper's rule stops at {PAPER_E} px")
    print()
    hdr = (f"{'solver':<22} {'thr':>3} {'initial e':>10} {'final e':>10} {'final rms':>10} "
           f"{'initial ½Σr²':>13} {'final ½Σr²':>13} {'iter':>5} {'solves':>6} {'seconds':>8}")
    print(hdr)
    for r in rows + peers:
        print(f"{r['solver']:<22} {r['threads']:>3} {e_of(r['initial']):>10.6f} {e_of(r['final']):>10.6f} "
              f"{rms_of(r['final']):>10.6f} {r['initial']:>13.4f} {r['final']:>13.4f} {r['steps']:>5} "
              f"{r['solves']:>6} {r['seconds']:>8.3f}")
    print()
    for p in peers:
        print(f"{p['solver']}: {p['linear_solver']}, {p['effective_parameters']} effective parameters, "
              f"{p['termination']}; wall time of solve() {p['wall']:.3f} s; runs {', '.join(f'{s:.3f}' for s in p['all_seconds'])}")
    print()
    def reach_table(title, solvers, targets, faster):
        print(title)
        for r in solvers:
            for p in targets:
                goal = p["final"] * (1 + REACH_TOL)
                reach = next((s for c, s in r["history"] if c <= goal), None)
                if reach is None:
                    print(f"  {r['solver']:<22} never reaches {p['solver']:<22} {p['final']:.4f} "
                          f"(e {e_of(p['final']):.6f}); it stops at {r['final']:.4f}")
                    continue
                print(f"  {r['solver']:<22} reaches {p['solver']:<22} {p['final']:.4f} (e {e_of(p['final']):.6f}) "
                      f"after {reach:8.4f} s: {reach / p['seconds']:.4f} of its {p['seconds']:.3f} s"
                      + (f" ({p['seconds'] / reach:.1f}x faster)" if faster else ""))

    reach_table(f"lieba's time to reach the peer's final ½Σr² x (1 + {REACH_TOL:g}) (from lieba's "
                "per-iteration history), and the ratio to the peer's time:", rows, peers, True)
    print()
    reach_table("the other way: COLMAP's time to reach lieba's final ½Σr² x (1 + 1e-6) (from Ceres' "
                "per-iteration lines, 7 digits), and the ratio to lieba's time:", peers, rows, False)

    if args.json:
        args.json.write_text(json.dumps(dict(threads=args.threads, dof=dof, initial_cost_px2=c0,
                                             rows=rows + peers), indent=1) + "\n")


if __name__ == "__main__":
    sys.exit(main())
