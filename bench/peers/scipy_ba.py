#!/usr/bin/env python3
"""Peer: SciPy least_squares as in the SciPy cookbook "Large-scale bundle
adjustment in scipy" (scipy-cookbook ipython/bundle_adjustment.ipynb).

    scipy_ba.py FILE [--threads N] [--all-observations]

The cookbook's setup unchanged: x = (9 parameters per camera, 3 per
point), the BAL projection in numpy (bench/peers/bal.py's rotate/project
are the cookbook's), least_squares(method='trf', x_scale='jac', ftol=1e-4,
jac_sparsity = the 2x9 / 2x3 block pattern, jac='2-point' finite
differences, tr_solver = lsmr, SciPy's choice for a sparse Jacobian). No
gauge is fixed (the cookbook fixes none; trf's trust region copes with the
rank deficiency). Observations behind their camera at the start are left
out, as for lieba and the other peers, unless --all-observations (the
cookbook keeps them: published ladybug 49-7776 result 1.3409e+04 after 15
function evaluations).

--threads is set as OMP/OpenBLAS/MKL threads by the bench but has no effect
that matters: the finite differences, the sparse products and LSMR are
single-threaded numpy/scipy code.
"""
import argparse
import sys
import time
from pathlib import Path

import numpy as np
from scipy.optimize import least_squares
from scipy.sparse import lil_matrix

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bal import Bal, project  # noqa: E402


def fun(params, n_cameras, n_points, camera_indices, point_indices, points_2d):
    camera_params = params[:n_cameras * 9].reshape((n_cameras, 9))
    points_3d = params[n_cameras * 9:].reshape((n_points, 3))
    points_proj = project(camera_params[camera_indices], points_3d[point_indices])
    return (points_proj - points_2d).ravel()


def bundle_adjustment_sparsity(n_cameras, n_points, camera_indices, point_indices):
    m = camera_indices.size * 2
    n = n_cameras * 9 + n_points * 3
    A = lil_matrix((m, n), dtype=int)
    i = np.arange(camera_indices.size)
    for s in range(9):
        A[2 * i, camera_indices * 9 + s] = 1
        A[2 * i + 1, camera_indices * 9 + s] = 1
    for s in range(3):
        A[2 * i, n_cameras * 9 + point_indices * 3 + s] = 1
        A[2 * i + 1, n_cameras * 9 + point_indices * 3 + s] = 1
    return A


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("file")
    ap.add_argument("--threads", type=int, default=1, help="no effect (single-threaded code)")
    ap.add_argument("--all-observations", action="store_true")
    a = ap.parse_args()
    b = Bal(a.file, keep_behind=a.all_observations)
    print("problem", b.describe())
    x0 = np.hstack((b.cams.ravel(), b.pts.ravel()))
    args = (b.nc, b.npt, b.cam_idx, b.pt_idx, b.obs)
    t0 = time.perf_counter()
    A = bundle_adjustment_sparsity(b.nc, b.npt, b.cam_idx, b.pt_idx)
    t1 = time.perf_counter()
    res = least_squares(fun, x0, jac_sparsity=A, verbose=2, x_scale="jac", ftol=1e-4, method="trf", args=args)
    t2 = time.perf_counter()
    init_cost = 0.5 * float(np.sum(fun(x0, *args) ** 2))
    print(f"RESULT initial_cost={init_cost:.10e} final_cost={res.cost:.10e} iterations={res.njev} "
          f"nfev={res.nfev} njev={res.njev} total_seconds={t2 - t1:.6f} setup_seconds={t1 - t0:.6f} "
          f"optimality={res.optimality:.3e} status={res.status} observations={b.no} threads_used=1")


if __name__ == "__main__":
    main()
