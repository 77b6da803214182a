#!/usr/bin/env python3
"""Peer: pycolmap's bundle adjuster (COLMAP's C++ cost functions on Ceres).

    pycolmap_ba.py FILE [--threads N] [--all-observations]

Maps the BAL problem to a pycolmap Reconstruction: one RADIAL camera
(f, cx = 0, cy = 0, k1, k2) with a trivial rig per BAL camera, one image
with a trivial frame per camera. BAL: P = R X + t, p = -P.xy/P.z, camera
looking down -z, y up. COLMAP: x_cam = R' X + t', u = x_cam.xy / x_cam.z,
camera looking down +z, y down. With F = diag(1, -1, -1), R' = F R and t' = F t, so
x_cam = F P, u = (-P.x/P.z, +P.y/P.z): the BAL observation (x, y) is the
COLMAP pixel (x, -y) (principal point 0). The y flip leaves every squared
residual as it is, so the cost is BAL's; the script checks that Ceres'
initial cost equals the numpy BAL cost of bench/peers/bal.py.
(F = diag(-1, -1, 1) gives the same u but x_cam.z < 0 in front of the
camera: COLMAP's cost function returns zero residuals there, and the
initial cost comes out 0 (checked). For the same reason COLMAP gives the
behind-camera observations zero residuals when --all-observations keeps
them: ladybug's initial cost is then 8.5080209034e5, not 8.5091246068e5.)

Options are pycolmap's defaults (BundleAdjustmentOptions(): refine focal
and extra params, not the principal point; Ceres options as COLMAP sets
them, auto-selected linear solver) except: num_threads = --threads,
print_summary off. Gauge: BundleAdjustmentGauge.TWO_CAMS_FROM_WORLD, the
lightest gauge COLMAP offers: image 1's pose held and one translation
coordinate of image 2 (7 DOF, the similarity gauge); it does not change
the minimum cost.
"""
import argparse
import sys
import time
from pathlib import Path

import numpy as np
import pycolmap

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bal import Bal  # noqa: E402

F = np.diag([1.0, -1.0, -1.0])


def build(b: Bal):
    rec = pycolmap.Reconstruction()
    flip = np.array([1.0, -1.0])
    # per camera: list of (observation index) in file order -> point2D index
    order = np.argsort(b.cam_idx, kind="stable")
    counts = np.bincount(b.cam_idx, minlength=b.nc)
    starts = np.concatenate([[0], np.cumsum(counts)])
    p2d_idx = np.empty(b.no, np.int64)
    for i in range(b.nc):
        obs_i = order[starts[i]:starts[i + 1]]
        p2d_idx[obs_i] = np.arange(len(obs_i))
        f, k1, k2 = b.cams[i, 6:9]
        ext = np.abs(b.obs[obs_i]).max() if len(obs_i) else 1.0
        size = int(2 * np.ceil(ext) + 2)
        cam = pycolmap.Camera(model="RADIAL", width=size, height=size, params=[f, 0.0, 0.0, k1, k2], camera_id=i + 1)
        rec.add_camera_with_trivial_rig(cam)
        img = pycolmap.Image(name=f"cam{i}", keypoints=b.obs[obs_i] * flip, camera_id=i + 1, image_id=i + 1)
        R = F @ pycolmap.Rotation3d(b.cams[i, :3].copy()).matrix()
        rec.add_image_with_trivial_frame(img, pycolmap.Rigid3d(pycolmap.Rotation3d(R), F @ b.cams[i, 3:6]))
    tracks = [pycolmap.Track() for _ in range(b.npt)]
    for o in range(b.no):
        tracks[b.pt_idx[o]].add_element(int(b.cam_idx[o]) + 1, int(p2d_idx[o]))
    for j in range(b.npt):
        rec.add_point3D(b.pts[j], tracks[j])
    return rec


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("file")
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--all-observations", action="store_true", help="keep behind-camera observations")
    a = ap.parse_args()
    b = Bal(a.file, keep_behind=a.all_observations)
    print("problem", b.describe())
    numpy_cost = b.cost()
    rec = build(b)
    print("reconstruction", rec.summary().replace("\n", " "))
    opts = pycolmap.BundleAdjustmentOptions()
    opts.print_summary = False
    opts.ceres.solver_options.num_threads = a.threads
    config = pycolmap.BundleAdjustmentConfig()
    for i in range(b.nc):
        config.add_image(i + 1)
    config.fix_gauge(pycolmap.BundleAdjustmentGauge.TWO_CAMS_FROM_WORLD)
    t0 = time.perf_counter()
    ba = pycolmap.create_default_bundle_adjuster(opts, config, rec)
    t1 = time.perf_counter()
    summary = ba.solve()
    t2 = time.perf_counter()
    s = summary.ceres_summary
    print(s.FullReport() if hasattr(s, "FullReport") else s)
    print(f"numpy BAL initial cost {numpy_cost:.10e}; Ceres initial cost {s.initial_cost:.10e}; "
          f"relative difference {abs(s.initial_cost - numpy_cost) / numpy_cost:.2e}")
    print(f"RESULT initial_cost={s.initial_cost:.10e} final_cost={s.final_cost:.10e} "
          f"iterations={s.num_successful_steps + s.num_unsuccessful_steps - 1} successful={s.num_successful_steps - 1} "
          f"total_seconds={s.total_time_in_seconds:.6f} setup_seconds={t1 - t0:.6f} wall_solve_seconds={t2 - t1:.6f} "
          f"linear_solver={str(s.linear_solver_type_used).split('.')[-1]} "
          f"threads_used={s.num_threads_used} observations={b.no} "
          f"termination={str(s.termination_type).split('.')[-1]}")


if __name__ == "__main__":
    main()
