#!/usr/bin/env python3
"""Peer: GTSAM's Levenberg-Marquardt on a BAL file, as gtsam's own
python/gtsam/examples/SFMExample_bal.py does it.

    gtsam_ba.py FILE [--threads N] [--all-observations]

gtsam.SfmData.FromBalFile reads the file (converting BAL's camera
convention to GTSAM's: camera looking down +z, y down, so measurements
become (x, -y)); one GeneralSFMFactorCal3Bundler per observation
(PinholeCamera<Cal3Bundler>: pose, f, k1, k2, principal point 0) with unit
isotropic noise, so graph.error = 0.5 * sum r^2 in px^2, BAL's cost.
Observations with the point behind the camera at the initial values
(depth <= 0 in GTSAM's convention, P.z >= 0 in BAL's) are left out, and
points left without any (the same set as lieba's reader and
bench/ceres --drop-behind-camera), unless --all-observations.

Gauge as in the example: a PriorFactorPinholeCameraCal3Bundler on camera 0
(all 9 parameters, sigma 0.1) and a PriorFactorPoint3 on the first point
(sigma 0.1). These are soft and fix more than the 7 gauge DOF (camera 0's
f, k1, k2 too), so they can move the minimum a little: the script reports
the reprojection cost (graph without the priors) as final cost and the
priors' share separately.

LevenbergMarquardtParams are GTSAM's defaults (relative and absolute error
decrease 1e-5, at most 100 iterations, multifrontal Cholesky, COLAMD).
--threads is ignored: the PyPI wheel is built without TBB, so GTSAM runs on
one thread.
"""
import argparse
import time

import gtsam
from gtsam import GeneralSFMFactorCal3Bundler, PriorFactorPinholeCameraCal3Bundler, PriorFactorPoint3, SfmData
from gtsam.symbol_shorthand import P


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("file")
    ap.add_argument("--threads", type=int, default=1, help="ignored (wheel without TBB)")
    ap.add_argument("--all-observations", action="store_true")
    ap.add_argument("--prior-sigma", type=float, default=0.1, help="sigma of the two gauge priors (example: 0.1)")
    a = ap.parse_args()
    t0 = time.perf_counter()
    scene = SfmData.FromBalFile(a.file)
    noise = gtsam.noiseModel.Isotropic.Sigma(2, 1.0)
    reproj = gtsam.NonlinearFactorGraph()
    initial = gtsam.Values()
    for i in range(scene.numberCameras()):
        initial.insert(i, scene.camera(i))
    n_obs = dropped_obs = dropped_pts = 0
    j = 0
    first_point = None
    for t in range(scene.numberTracks()):
        track = scene.track(t)
        X = track.point3()
        kept = []
        for m in range(track.numberMeasurements()):
            i, uv = track.measurement(m)
            depth = scene.camera(i).pose().transformTo(X)[2]
            if depth <= 0 and not a.all_observations:
                dropped_obs += 1
                continue
            kept.append((i, uv))
        if not kept:
            dropped_pts += 1
            continue
        for i, uv in kept:
            reproj.add(GeneralSFMFactorCal3Bundler(uv, noise, i, P(j)))
        n_obs += len(kept)
        initial.insert(P(j), X)
        if first_point is None:
            first_point = X
        j += 1
    graph = gtsam.NonlinearFactorGraph(reproj)
    graph.push_back(PriorFactorPinholeCameraCal3Bundler(0, scene.camera(0), gtsam.noiseModel.Isotropic.Sigma(9, a.prior_sigma)))
    graph.push_back(PriorFactorPoint3(P(0), first_point, gtsam.noiseModel.Isotropic.Sigma(3, a.prior_sigma)))
    print(f"problem {scene.numberCameras()} cameras, {j} points, {n_obs} observations "
          f"(dropped {dropped_obs} behind-camera observations and {dropped_pts} points)")
    params = gtsam.LevenbergMarquardtParams()
    lm = gtsam.LevenbergMarquardtOptimizer(graph, initial, params)
    t1 = time.perf_counter()
    result = lm.optimize()
    t2 = time.perf_counter()
    init_cost, final_cost = reproj.error(initial), reproj.error(result)
    prior_cost = graph.error(result) - final_cost
    print(f"RESULT initial_cost={init_cost:.10e} final_cost={final_cost:.10e} iterations={lm.iterations()} "
          f"total_seconds={t2 - t1:.6f} setup_seconds={t1 - t0:.6f} final_total_error={graph.error(result):.10e} "
          f"final_prior_error={prior_cost:.6e} observations={n_obs} threads_used=1")


if __name__ == "__main__":
    main()
