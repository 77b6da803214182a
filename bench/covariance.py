#!/usr/bin/env python3
"""lieba's covariance at the solution against pycolmap's estimate_ba_covariance (pycolmap 4.2.1).

    bench/.venv-colmap/bin/python bench/covariance.py [--lieba PATH] [--threads 2]
        [--json out.json] [--keep DIR] [--bal FILE] [--synthetic 24x600] [--repeat 3]

Cases: the COLMAP sample model data/colmap-maupertuis (4 images, SIMPLE_PINHOLE); the dinosaur
(data/viff.xy + data/dino_Ps.mat) converted by `lieba convert viff.xy --projections dino_Ps.mat DIR
--to colmap` (one SIMPLE_PINHOLE = the paper's f, u0, v0 per frame), once with f, u0, v0 refined
(the paper's problem) and once with COLMAP's defaults (u0, v0 held); the --bal file converted by
`lieba convert FILE DIR --to colmap` (one RADIAL camera per image: BAL's f, k1, k2, principal point
held at the invented image centre, which COLMAP's defaults refine exactly as BAL does); and synthetic
COLMAP models made with bench/colmap.py's synthesize() + perturbed() (one shared SIMPLE_RADIAL
camera, tracks of 6, seed 0; --synthetic IMAGESxPOINTS,..., default 24x600 and 100x5000). For each:

1. The model is read with pycolmap, observations of one 3-D point by several keypoints of
   one image are cut down to the first keypoint (lieba merges them into one observation at
   their mean, COLMAP keeps every keypoint as a residual: the problems would differ), and it
   is written back as text (images and points in ascending id order).
2. lieba refines it (`solve --output REFINED`, COLMAP's default refine options: focal and
   extra parameters, poses, points; principal point held). Both estimators then work on
   REFINED: lieba with `--max-iterations 0` (no step: the covariance is evaluated at exactly
   the parameters of REFINED), pycolmap on pycolmap.Reconstruction(REFINED).
3. pycolmap: create_default_ceres_bundle_adjuster(options, config, rec) with the same refine
   options and BundleAdjustmentGauge.TWO_CAMS_FROM_WORLD (never solved), then
   estimate_ba_covariance(BACovarianceOptions(damping=0), rec, adjuster). pycolmap's
   covariance is (JᵀJ)⁻¹, not scaled by σ̂², so lieba runs with --sigma 1.
4. Compared (relative Frobenius difference ‖A − B‖_F / ‖B‖_F, B = pycolmap's):
   * intrinsics: the marginal covariance of the refined intrinsics (gauge invariant; pycolmap's
     get_other_params_cov(camera.params) against lieba's intrinsics block);
   * poses directly in lieba's own two-cams-from-world gauge (--covariance-gauge
     two-cams-from-world), which is COLMAP's TWO_CAMS_FROM_WORLD: both hold the pose of the image
     of lowest id and the component of the second image's translation along which it lies
     farthest from the first in the first's axes (the script checks that the two hold the same
     images and component; no gauge map is applied). pycolmap's rotation tangent is
     Ceres' quaternion manifold, q ← [cos|δ|, sin|δ| δ/|δ|] ⊗ q: a left correction like lieba's
     R ← exp([ω]×) R but with δ = ω/2 (half angle), so lieba's 6×6 is mapped by
     T = diag(½,½,½,1,1,1) before comparing; the translation is t of x = R X + t in both;
   * points: pycolmap's get_point_cov is the covariance of a point *conditioned* on every
     pose and intrinsic held (its own 3×3 block (JᵀJ)_pp⁻¹; gauge invariant), not the marginal
     covariance lieba writes. The like-for-like lieba figure is a second run on REFINED with
     `--refine points` (poses and intrinsics held), whose point covariance is that same
     conditional one. lieba's marginal point covariance (gauge dependent) has no pycolmap
     counterpart: the table only gives its size against the conditional one.
5. With pyceres installed: Ceres' Covariance (default CovarianceOptions: SPARSE_QR, SuiteSparse,
   --threads threads) on the ceres Problem of pycolmap's adjuster (`.problem`, the same blocks,
   manifolds and held blocks as pycolmap's estimate), diagonal blocks of every free pose, every
   free camera and up to CERES_MAX_POINTS points, in the tangent space; compared with pycolmap
   (poses, intrinsics) and lieba (poses, intrinsics, and lieba's *marginal* point covariances,
   which Ceres also gives). Then the same on the adjuster with BundleAdjustmentGauge.UNSPECIFIED
   (no gauge): Ceres is expected to refuse the rank deficiency; its glog message is recorded.
6. Seconds (best of --repeat): lieba's covariance = the covariance JSON's `seconds` (the
   covariance computation alone; when the JSON has none, the wall-clock difference of
   `solve REFINED --max-iterations 0` with and without --covariance), pycolmap the adjuster's
   set-up and the estimate_ba_covariance call (wall clock).

And on a BAL file (default Dubrovnik 16), for --covariance-gauge minimum-trace and lieba (σ̂):
`lieba solve FILE --threads N --quiet --json s.json --covariance c.json`, --repeat runs each,
median of the LM seconds (s.json seconds.total, the solve alone) and of the covariance seconds
(c.json `seconds`).
"""
import argparse
import json
import math
import os
import subprocess
import sys
import tempfile
import time

import numpy as np
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
BENCH = ROOT / "bench"
sys.path.insert(0, str(BENCH))
from colmap import captured_stderr  # noqa: E402  (glog's fd 2 to a file; .text after the block)
LIEBA = ROOT / "target" / "release" / "lieba"
MAUPERTUIS = ROOT / "data" / "colmap-maupertuis"
DINO_TRACKS, DINO_PS = ROOT / "data" / "viff.xy", ROOT / "data" / "dino_Ps.mat"
# The published BAL files are not in the repository: LIEBA_BAL_DIR names the
# folder that holds them (as for scripts/test), or --bal a file.
BAL = (Path(os.environ["LIEBA_BAL_DIR"]) / "dubrovnik" / "problem-16-22106-pre.txt"
       if os.environ.get("LIEBA_BAL_DIR") else "")
ROT = 0.5  # pycolmap's rotation tangent = ROT x lieba's (Ceres' quaternion manifold: half angle)


def parse_args():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--lieba", type=Path, default=LIEBA)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--json", type=Path, default=None)
    ap.add_argument("--keep", type=Path, default=None, help="keep the models and lieba's JSON here")
    ap.add_argument("--bal", default=str(BAL), help="BAL file for the timing row and the converted case (default: "
                         "$LIEBA_BAL_DIR/dubrovnik/problem-16-22106-pre.txt; '' = skip)")
    ap.add_argument("--synthetic", default="24x600,100x5000",
                    help="comma list of IMAGESxPOINTS, one synthetic case each ('' = none)")
    ap.add_argument("--repeat", type=int, default=3, help="timed runs; the best is reported")
    a = ap.parse_args()
    if not (a.lieba.is_file() and os.access(a.lieba, os.X_OK)):
        ap.error(f"--lieba {a.lieba}: not an executable file")
    return a


# ---------------------------------------------------------------- helpers
def rel_fro(a, b, np):
    a, b = np.asarray(a, float), np.asarray(b, float)
    return float(np.linalg.norm(a - b) / np.linalg.norm(b))


def run(cmd, timeout=1800):
    t0 = time.perf_counter()
    p = subprocess.run([str(c) for c in cmd], capture_output=True, text=True, timeout=timeout)
    wall = time.perf_counter() - t0
    if p.returncode != 0:
        raise RuntimeError(f"{' '.join(map(str, cmd))}: exit {p.returncode}: {(p.stdout + p.stderr)[-500:]}")
    return wall, p.stdout + p.stderr


def best_of(n, cmd):
    walls = []
    for _ in range(n):
        w, _ = run(cmd)
        walls.append(w)
    return min(walls)


def text_order(model_dir):
    """Image ids and point ids in the order of images.txt / points3D.txt (lieba's problem order)."""
    images, points = [], []
    lines = [l for l in (model_dir / "images.txt").read_text().splitlines() if l and not l.startswith("#")]
    for line in lines[0::2]:
        images.append(int(line.split()[0]))
    for line in (model_dir / "points3D.txt").read_text().splitlines():
        if line and not line.startswith("#"):
            points.append(int(line.split()[0]))
    return images, points


def dedup(rec):
    """Keep the first keypoint of every (image, 3-D point) pair; returns how many were dropped."""
    dropped = 0
    for iid in sorted(rec.reg_image_ids()):
        seen = set()
        for idx in list(rec.images[iid].get_observation_point2D_idxs()):
            pid = rec.images[iid].points2D[idx].point3D_id
            if pid in seen:
                rec.delete_observation(iid, idx)
                dropped += 1
            else:
                seen.add(pid)
    return dropped


def sort_model(model_dir):
    """Rewrite images.txt (two lines per image) and points3D.txt in ascending id order, the order
    COLMAP's std::set of image ids gives its gauge; lieba's camera index = this file order."""
    path = model_dir / "images.txt"
    lines = path.read_text().splitlines()
    head = [l for l in lines if l.startswith("#")]
    body = [l for l in lines if not l.startswith("#")]
    pairs = sorted(zip(body[0::2], body[1::2]), key=lambda p: int(p[0].split()[0]))
    path.write_text("\n".join(head + [x for p in pairs for x in p]) + "\n")
    path = model_dir / "points3D.txt"
    lines = path.read_text().splitlines()
    head = [l for l in lines if l.startswith("#")]
    body = sorted((l for l in lines if l and not l.startswith("#")), key=lambda l: int(l.split()[0]))
    path.write_text("\n".join(head + body) + "\n")


# ---------------------------------------------------------------- pycolmap side
def ba_setup(pycolmap, rec, gauge, principal_point):
    o = pycolmap.BundleAdjustmentOptions()
    o.refine_focal_length, o.refine_principal_point, o.refine_extra_params = True, principal_point, True
    o.refine_rig_from_world, o.refine_sensor_from_rig, o.refine_points3D = True, True, True
    o.print_summary = False
    config = pycolmap.BundleAdjustmentConfig()
    for iid in sorted(rec.reg_image_ids()):
        config.add_image(iid)
    config.fix_gauge(gauge)
    return o, config


def colmap_covariance(pycolmap, rec, gauge, repeat, principal_point=False):
    o, config = ba_setup(pycolmap, rec, gauge, principal_point)
    co = pycolmap.BACovarianceOptions()
    co.damping = 0.0
    co.params = pycolmap.BACovarianceOptionsParams.ALL
    setup, call, cov = [], [], None
    for _ in range(repeat):
        # The adjuster writes nothing into rec before solve(); a fresh copy per run all the same.
        r = pycolmap.Reconstruction(rec)
        t0 = time.perf_counter()
        adjuster = pycolmap.create_default_ceres_bundle_adjuster(o, config, r)
        t1 = time.perf_counter()
        with captured_stderr():
            c = pycolmap.estimate_ba_covariance(co, r, adjuster)
        t2 = time.perf_counter()
        setup.append(t1 - t0)
        call.append(t2 - t1)
        cov, keep = c, (r, adjuster)
    return cov, keep[0], min(setup), min(call)


# ---------------------------------------------------------------- Ceres' Covariance (pyceres)
def glog_errors(text):
    """The glog lines of severity E/F/W (without their prefix), joined."""
    out = []
    for line in text.splitlines():
        if line[:1] in "EFW" and "] " in line:
            out.append(line.split("] ", 1)[1].strip())
    return " | ".join(out) if out else text.strip()[-400:]


CERES_MAX_POINTS = 500  # point blocks asked of Ceres: all up to this many, else this many evenly spaced


def ceres_covariance(pyceres, pycolmap, refined, gauge, principal_point, images, points, threads, repeat):
    """Ceres' Covariance (default options: SPARSE_QR, SuiteSparse) on the ceres Problem of pycolmap's
    adjuster (create_default_ceres_bundle_adjuster(...).problem, never solved), i.e. the same
    parameter blocks, manifolds and constant blocks as pycolmap's estimate: every non-constant pose
    block (the frame's 7-vector rig_from_world.params: quaternion xyzw + translation; tangent =
    EigenQuaternionManifold x (Subset)Euclidean), every non-constant camera's params (tangent = the
    free ones), and up to CERES_MAX_POINTS points; diagonal blocks only, in the tangent space."""
    rec = pycolmap.Reconstruction(str(refined))
    o, config = ba_setup(pycolmap, rec, gauge, principal_point)
    adjuster = pycolmap.create_default_ceres_bundle_adjuster(o, config, rec)
    problem = adjuster.problem
    pose, cams, pts = {}, {}, {}
    for iid in images:
        b = rec.frames[rec.images[iid].frame_id].rig_from_world.params
        if problem.has_parameter_block(b) and not problem.is_parameter_block_constant(b):
            pose[iid] = b
        cid = rec.images[iid].camera_id
        c = rec.cameras[cid].params
        if cid not in cams and problem.has_parameter_block(c) and not problem.is_parameter_block_constant(c):
            cams[cid] = c
    step = max(1, len(points) // CERES_MAX_POINTS) if len(points) > CERES_MAX_POINTS else 1
    for pid in points[::step][:CERES_MAX_POINTS]:
        x = rec.points3D[pid].xyz
        if problem.has_parameter_block(x) and not problem.is_parameter_block_constant(x):
            pts[pid] = x
    blocks = [(b, b) for d in (pose, cams, pts) for b in d.values()]
    co = pyceres.CovarianceOptions()
    co.num_threads = threads
    out = dict(algorithm=str(co.algorithm_type), sparse_library=str(co.sparse_linear_algebra_library_type),
               num_threads=threads, blocks=dict(poses=len(pose), cameras=len(cams), points=len(pts)))
    walls = []
    for _ in range(repeat):
        cov = pyceres.Covariance(co)
        with captured_stderr() as err:
            t0 = time.perf_counter()
            ok = cov.compute(blocks, problem)
            walls.append(time.perf_counter() - t0)
        if not ok:
            out.update(ok=False, seconds=min(walls), error=glog_errors(err.text))
            del cov, problem, adjuster
            return out, None
    tangent = lambda b: np.asarray(cov.get_covariance_block_tangent_space(b, b, problem))  # noqa: E731
    res = dict(pose={k: tangent(b) for k, b in pose.items()}, camera={k: tangent(b) for k, b in cams.items()},
               point={k: tangent(b) for k, b in pts.items()})
    out.update(ok=True, seconds=min(walls))
    del cov, problem, adjuster
    return out, res


# ---------------------------------------------------------------- one COLMAP case
def colmap_case(name, source_rec, work, a, pycolmap, np, pyceres=None, principal_point=False):
    """principal_point: refine the principal point too (lieba --refine focal,principal-point,extra,
    poses,points; pycolmap refine_principal_point), else COLMAP's defaults on both sides."""
    work.mkdir(parents=True, exist_ok=True)
    model, refined = work / "model", work / "refined"
    model.mkdir(exist_ok=True)
    rec = pycolmap.Reconstruction(source_rec)
    dropped = dedup(rec)
    rec.write_text(str(model))
    sort_model(model)
    L = [a.lieba, "solve"]
    common = ["--threads", a.threads, "--quiet"]
    refine = ["--refine", "focal,principal-point,extra,poses,points"] if principal_point else []
    # 1. refine with lieba
    wall_refine, _ = run(L + [model] + common + refine + ["--json", work / "refine.json", "--output", refined,
                                                          "--gauge", "two-cams-from-world"])
    s_refine = json.loads((work / "refine.json").read_text())
    images, points = text_order(refined)
    if text_order(model) != (images, points):
        raise RuntimeError("lieba's written model orders images/points unlike its input")
    # 2. lieba's covariances at REFINED
    at = L + [refined] + common + ["--max-iterations", 0]
    at_r = at + refine
    run(at_r + ["--json", work / "plain.json"])
    wall_plain = best_of(a.repeat, at_r + ["--json", work / "plain.json"])
    cov_cmd = at_r + ["--json", work / "tc.json", "--covariance", work / "two-cams.json",
                    "--covariance-gauge", "two-cams-from-world", "--sigma", 1]
    walls_cov, json_cov = [], []
    for _ in range(a.repeat):
        w, _ = run(cov_cmd)
        walls_cov.append(w)
        json_cov.append(json.loads((work / "two-cams.json").read_text()).get("seconds"))
    wall_cov = min(walls_cov)
    lt = json.loads((work / "two-cams.json").read_text())
    run(at + ["--refine", "points", "--covariance", work / "points-only.json", "--sigma", 1])
    lp = json.loads((work / "points-only.json").read_text())
    # 3. pycolmap's
    crec = pycolmap.Reconstruction(str(refined))
    cov, crec, c_setup, c_call = colmap_covariance(pycolmap, crec, pycolmap.BundleAdjustmentGauge.TWO_CAMS_FROM_WORLD,
                                                   a.repeat, principal_point)
    if cov is None:
        raise RuntimeError("pycolmap.estimate_ba_covariance returned None")
    names = lt["parameter_names"]
    row = dict(case=name, images=len(images), points=len(points), dropped_duplicates=dropped,
               cameras=len({crec.images[i].camera_id for i in images}),
               camera_models=sorted({str(crec.cameras[crec.images[i].camera_id].model).split(".")[-1]
                                     for i in images}),
               refined_intrinsics="focal, principal point, extra" if principal_point else
               "focal, extra (principal point held)",
               observations=s_refine.get("observations"), lieba_refine_seconds=s_refine["seconds"]["total"],
               lieba_refine_wall=wall_refine, lieba_final_rms=s_refine.get("final_rms_px"),
               parameter_names=names, notes=[])
    # --- poses, two-cams-from-world
    # COLMAP: image1 = lowest id, image2 = the next (with a baseline), held component
    # argmax |(cam1_from_world * cam2_from_world^-1).translation| = argmax |R1 (o2 - o1)|.
    first, second = images[0], images[1]
    if sorted(images) != images:
        raise RuntimeError("the model's images are not in ascending id order")
    base = (crec.images[first].cam_from_world() * crec.images[second].cam_from_world().inverse()).translation
    k_colmap = int(np.argmax(np.abs(base)))
    held2 = [n for n in lt["cameras"][1]["gauge_held"]]
    k_lieba = [k for k in range(3) if names[3 + k] in held2]
    row["gauge"] = dict(first=first, second=second, colmap_component="xyz"[k_colmap],
                        lieba_component="".join("xyz"[k] for k in k_lieba),
                        baseline_R1_o2_minus_o1=[float(v) for v in base])
    if k_lieba != [k_colmap]:
        row["notes"].append(f"lieba holds t{row['gauge']['lieba_component']} of image {second}, COLMAP "
                            f"t{row['gauge']['colmap_component']}: the pose figures compare different gauges")
    pose_diffs, rot_diffs, held_c = [], [], []
    T = np.diag([ROT] * 3 + [1.0] * 3)
    for cam in lt["cameras"]:
        i = cam["index"]
        iid = images[i]
        c = cov.get_cam_cov_from_world(iid)
        if c is None:
            held_c.append(iid)
            continue
        c = np.asarray(c)
        free = [k for k in range(6) if not (iid == second and k == 3 + k_colmap)]
        if len(free) != c.shape[0]:
            row["notes"].append(f"image {iid}: pycolmap {c.shape[0]} free pose parameters, expected {len(free)}")
            continue
        raw = np.asarray(cam["covariance"], float)[:6, :6]
        lf = (T @ raw @ T)[np.ix_(free, free)]  # lieba's own gauge; only the half-angle tangent map
        pose_diffs.append(rel_fro(lf, c, np))
        nr = sum(1 for k in free if k < 3)
        rot_diffs.append(rel_fro(lf[:nr, :nr], c[:nr, :nr], np))
        if "pose_example" not in row and iid != second:
            row["pose_example"] = dict(image=iid, rel_fro_without_half_angle_map=rel_fro(
                raw[np.ix_(free, free)], c, np))
    # A lower bound of the condition number of the gauge-fixed JᵀJ that all three invert (in
    # Ceres' tangent coordinates): by interlacing, cond(JᵀJ) = cond(C) >= cond of any principal
    # block of C; here each image's pose + intrinsics block of lieba's covariance.
    conds = []
    for cam in lt["cameras"]:
        iid = images[cam["index"]]
        if iid == first:
            continue
        free = [k for k in range(6) if not (iid == second and k == 3 + k_colmap)]
        free += [k for k in range(6, len(names)) if names[k] not in cam["held"]]
        Tn = np.diag([ROT] * 3 + [1.0] * (len(names) - 3))
        blk = (Tn @ np.asarray(cam["covariance"], float) @ Tn)[np.ix_(free, free)]
        ev = np.linalg.eigvalsh(blk)
        conds.append(float(ev[-1] / ev[0]))
    row["condition_lower_bound"] = max(conds) if conds else None
    if held_c != [first]:
        row["notes"].append(f"pycolmap holds the poses of images {held_c}, expected [{first}]")
    row["pose"] = dict(compared=len(pose_diffs), held_by_both=held_c,
                       median=float(np.median(pose_diffs)) if pose_diffs else None,
                       max=max(pose_diffs) if pose_diffs else None,
                       rotation_block_max=max(rot_diffs) if rot_diffs else None)
    # --- intrinsics: every distinct COLMAP camera, against lieba's block of the first image using it
    intr_diffs, intr_diag, seen, li_by_cam, first_li, first_ci, intr_names = [], [], {}, {}, None, None, None
    for cam in lt["cameras"]:
        cid = crec.images[images[cam["index"]]].camera_id
        if cid in seen:
            continue
        seen[cid] = cam["index"]
        intr = [k for k in range(6, len(names)) if names[k] not in cam["held"]]
        li = np.asarray(cam["covariance"], float)[np.ix_(intr, intr)]
        li_by_cam[cid] = li
        ci = cov.get_other_params_cov(crec.cameras[cid].params)
        if ci is None or np.asarray(ci).shape != li.shape:
            row["notes"].append(f"camera {cid}: pycolmap intrinsics covariance "
                                f"{None if ci is None else np.asarray(ci).shape}, lieba {li.shape}")
            continue
        ci = np.asarray(ci)
        intr_diffs.append(rel_fro(li, ci, np))
        intr_diag.append(float(np.max(np.abs(np.diag(li) / np.diag(ci) - 1))))
        if first_li is None:
            first_li, first_ci, intr_names = li, ci, [names[k] for k in intr]
    row["intrinsics"] = dict(names=intr_names, cameras_compared=len(intr_diffs),
                             lieba=None if first_li is None else first_li.tolist(),
                             colmap=None if first_ci is None else first_ci.tolist(),
                             rel_fro=max(intr_diffs) if intr_diffs else None,
                             rel_fro_median=float(np.median(intr_diffs)) if intr_diffs else None,
                             diag_max_rel=max(intr_diag) if intr_diag else None)
    # --- points
    cond, marg_vs_cond, missing = [], [], 0
    lpoints = {p["index"]: p["covariance"] for p in lp["points"]}
    for p in lt["points"]:
        pid = points[p["index"]]
        c = cov.get_point_cov(pid)
        if c is None:
            missing += 1
            continue
        cond.append(rel_fro(lpoints[p["index"]], c, np))
        marg_vs_cond.append(math.sqrt(np.trace(np.asarray(p["covariance"])) / np.trace(np.asarray(c))))
    row["points_conditional"] = dict(compared=len(cond), missing_in_colmap=missing,
                                     median=float(np.median(cond)), max=max(cond))
    row["points_marginal_over_conditional_sigma"] = dict(median=float(np.median(marg_vs_cond)),
                                                         max=max(marg_vs_cond))
    # --- Ceres' Covariance on pycolmap's problem, with COLMAP's gauge and without any
    if pyceres is not None:
        G = pycolmap.BundleAdjustmentGauge
        info, res = ceres_covariance(pyceres, pycolmap, refined, G.TWO_CAMS_FROM_WORLD, principal_point,
                                     images, points, a.threads, a.repeat)
        if res is not None:
            cp = [rel_fro(res["pose"][iid], cov.get_cam_cov_from_world(iid), np) for iid in res["pose"]]
            cc = [rel_fro(res["camera"][cid], cov.get_other_params_cov(crec.cameras[cid].params), np)
                  for cid in res["camera"]]
            cl = [rel_fro(li_by_cam[cid], res["camera"][cid], np) for cid in res["camera"]]
            lpose = {images[c["index"]]: np.asarray(c["covariance"], float)[:6, :6] for c in lt["cameras"]}
            lp_pose = []
            for iid, c in res["pose"].items():
                free = [k for k in range(6) if not (iid == second and k == 3 + k_colmap)]
                lp_pose.append(rel_fro((T @ lpose[iid] @ T)[np.ix_(free, free)], c, np))
            lmarg = {points[p["index"]]: p["covariance"] for p in lt["points"]}
            pm = [rel_fro(lmarg[pid], c, np) for pid, c in res["point"].items()]
            info.update(pose_vs_colmap_max=max(cp) if cp else None,
                        intrinsics_vs_colmap_max=max(cc) if cc else None,
                        lieba_vs_ceres=dict(intrinsics_max=max(cl) if cl else None,
                                            pose_median=float(np.median(lp_pose)) if lp_pose else None,
                                            pose_max=max(lp_pose) if lp_pose else None,
                                            points_marginal_median=float(np.median(pm)) if pm else None,
                                            points_marginal_max=max(pm) if pm else None))
        row["ceres"] = info
        free_info, _ = ceres_covariance(pyceres, pycolmap, refined, G.UNSPECIFIED, principal_point,
                                        images, points, a.threads, 1)
        row["ceres_free_gauge"] = free_info
    have_json = all(v is not None for v in json_cov)
    row["seconds"] = dict(lieba_solve_no_cov=wall_plain, lieba_solve_with_cov=wall_cov,
                          lieba_cov=min(json_cov) if have_json else wall_cov - wall_plain,
                          lieba_cov_source="covariance JSON seconds" if have_json else "wall-clock difference",
                          lieba_cov_json_runs=json_cov,
                          colmap_setup=c_setup, colmap_estimate=c_call)
    # --- free gauge: pycolmap 4.2.1 with BundleAdjustmentGauge.UNSPECIFIED (information only)
    try:
        free_cov, _, _, free_call = colmap_covariance(pycolmap, pycolmap.Reconstruction(str(refined)),
                                                      pycolmap.BundleAdjustmentGauge.UNSPECIFIED, 1)
        if free_cov is None:
            row["colmap_free_gauge"] = "returned None"
        else:
            # the free problem has a 7-dimensional null space: compare the size of what it returned
            last = images[-1]
            fc, gc = free_cov.get_cam_cov_from_world(last), cov.get_cam_cov_from_world(last)
            ratio = (float(np.trace(np.asarray(fc)) / np.trace(np.asarray(gc)))
                     if fc is not None and gc is not None else None)
            row["colmap_free_gauge"] = (f"returned covariances ({free_call:.3f} s; image {last}'s pose "
                                        f"covariance trace {fmt(ratio)} x the gauge-fixed one)")
    except Exception as e:  # noqa: BLE001
        row["colmap_free_gauge"] = f"failed: {e}"
    return row


# ---------------------------------------------------------------- BAL timing
def bal_timing(a, work):
    """Median over --repeat runs of the LM seconds (summary seconds.total) and the covariance
    seconds (covariance JSON `seconds`) for each of the minimum-trace and lieba covariance gauges."""
    import statistics
    work.mkdir(parents=True, exist_ok=True)
    base = [a.lieba, "solve", a.bal, "--threads", a.threads, "--quiet"]
    s1, c = work / "bal-s.json", work / "bal-c.json"
    out = dict(file=str(a.bal), runs=a.repeat, gauges={})
    for gauge in ("minimum-trace", "lieba"):
        lm, cv, walls = [], [], []
        for _ in range(a.repeat):
            w, _ = run(base + ["--json", s1, "--covariance", c, "--covariance-gauge", gauge])
            walls.append(w)
            lm.append(json.loads(s1.read_text())["seconds"]["total"])
            cj = json.loads(c.read_text())
            cv.append(cj.get("seconds"))
        s = json.loads(s1.read_text())
        out.update(cameras=len(cj["cameras"]), points=len(cj["points"]),
                   observations=s.get("observations"), iterations=s.get("iterations"))
        med_cov = statistics.median(cv) if all(v is not None for v in cv) else None
        out["gauges"][gauge] = dict(lm_seconds_runs=lm, cov_seconds_runs=cv, wall_runs=walls,
                                    lm_seconds=statistics.median(lm), cov_seconds=med_cov,
                                    cov_over_lm=None if med_cov is None else med_cov / statistics.median(lm),
                                    sigma_px=cj["sigma_px"], camera_centre_sigma=cj["camera_centre_sigma"],
                                    point_sigma=cj["point_sigma"])
    return out


# ---------------------------------------------------------------- main
def fmt(v, spec=".2e"):
    return "-" if v is None else format(v, spec)


def main():
    a = parse_args()
    import numpy as np
    import pycolmap

    import colmap as colbench  # bench/colmap.py: synthesize(), perturbed()

    print(f"pycolmap {pycolmap.__version__} (Ceres {pycolmap.__ceres_version__}), numpy {np.__version__}; "
          f"lieba {a.lieba}; threads {a.threads} (lieba --threads {a.threads}; pycolmap's estimator "
          f"runs on one thread, Eigen); best of {a.repeat} runs")
    try:
        import pyceres
        print(f"pyceres {getattr(pyceres, '__version__', '?')} (Ceres {getattr(pyceres, '__ceres_version__', '?')}): "
              "Ceres' Covariance on pycolmap's adjuster problem")
        pyceres_note = f"pyceres {getattr(pyceres, '__version__', '?')}"
    except ImportError as e:
        pyceres = None
        print(f"pyceres: not importable ({e}); Ceres' Covariance skipped")
        pyceres_note = "not installed: skipped"
    load = os.getloadavg()
    cases, failures = [], []  # (name, reconstruction, refine the principal point, notes)
    tmp = tempfile.TemporaryDirectory(prefix="lieba-covbench-")
    root = a.keep.resolve() if a.keep else Path(tmp.name)
    root.mkdir(parents=True, exist_ok=True)
    if MAUPERTUIS.is_dir():
        cases.append(("maupertuis", pycolmap.Reconstruction(str(MAUPERTUIS)), False, []))
    else:
        print(f"note: {MAUPERTUIS} missing, skipped")
    # The dinosaur, converted by lieba (VGG tracks + projection matrices -> COLMAP, one
    # SIMPLE_PINHOLE camera f, cx, cy per frame: the paper's camera). Twice: with the paper's
    # parameter set (f, u0, v0 refined) and with COLMAP's defaults (principal point held).
    try:
        conv = root / "dino-colmap"
        _, log = run([a.lieba, "convert", DINO_TRACKS, "--projections", DINO_PS, conv, "--to", "colmap"])
        notes = [f"converted by `lieba convert {DINO_TRACKS.name} --projections {DINO_PS.name} DIR --to colmap` "
                 "(initial reconstruction of Appendix A/B, one SIMPLE_PINHOLE per frame)"]
        drec = pycolmap.Reconstruction(str(conv))
        cases.append(("dinosaur (f, u0, v0)", drec, True, notes))
        cases.append(("dinosaur (f; u0, v0 held)", drec, False, notes))
    except Exception as e:  # noqa: BLE001
        failures.append(("dinosaur conversion", str(e)))
    # The BAL file, converted by lieba (one RADIAL camera f, cx, cy, k1, k2 per image, cx, cy at the
    # invented image centre; BAL's f, k1, k2 = RADIAL's f, k1, k2: COLMAP's defaults refine exactly
    # those, the principal point is held at 0 offset as in BAL).
    if a.bal and Path(a.bal).is_file():
        try:
            conv = root / "bal-colmap"
            run([a.lieba, "convert", a.bal, conv, "--to", "colmap"])
            brec = pycolmap.Reconstruction(str(conv))
            # the conversion keeps the problem: lieba's initial cost on the BAL file and on the model
            c1, c2 = root / "bal-init.json", root / "balc-init.json"
            run([a.lieba, "solve", a.bal, "--quiet", "--max-iterations", 0, "--json", c1])
            run([a.lieba, "solve", conv, "--quiet", "--max-iterations", 0, "--json", c2])
            e1 = json.loads(c1.read_text())["initial_cost_px2"]
            e2 = json.loads(c2.read_text())["initial_cost_px2"]
            cases.append((f"{Path(a.bal).parent.name} {Path(a.bal).stem} (BAL -> COLMAP)", brec, False,
                          [f"converted by `lieba convert FILE DIR --to colmap` (RADIAL per image); initial "
                           f"½Σρ² {e1:.10e} px² on the BAL file, {e2:.10e} on the model "
                           f"(rel. {abs(e1 - e2) / e1:.1e})"]))
        except Exception as e:  # noqa: BLE001
            failures.append(("BAL conversion", str(e)))
    for size in filter(None, a.synthetic.split(",")):
        n_img, n_pts = (int(v) for v in size.lower().split("x"))
        colbench.SIZES["cov"] = (n_img, n_pts)
        truth = colbench.synthesize(pycolmap, "cov", "SIMPLE_RADIAL", "shared", 0)
        cases.append((f"synthetic {n_img}x{n_pts} SIMPLE_RADIAL",
                      colbench.perturbed(pycolmap, np, truth, 0), False, []))
    rows = []
    for k, (name, rec, pp, notes) in enumerate(cases):
        try:
            row = colmap_case(name, rec, root / f"case{k}", a, pycolmap, np, pyceres, pp)
            row["notes"] = notes + row["notes"]
            rows.append(row)
        except Exception as e:  # noqa: BLE001
            failures.append((name, str(e)))
    bal = None
    a.bal = Path(a.bal) if a.bal else None
    if a.bal and a.bal.is_file():
        try:
            bal = bal_timing(a, root / "bal")
        except Exception as e:  # noqa: BLE001
            failures.append(("bal", str(e)))
    elif a.bal:
        failures.append(("bal", f"{a.bal} missing"))
    else:
        print("skipped: the BAL timing row and the converted BAL case (no --bal and no LIEBA_BAL_DIR)")

    print("\nlieba vs pycolmap.estimate_ba_covariance, at the same (lieba-refined) parameters, σ = 1, "
          "relative Frobenius differences (pycolmap's as reference)")
    head = (f"{'case':<34} {'img':>4} {'pts':>5} | {'intrinsics':>10} | {'poses med':>9} {'max':>8} "
            f"{'rot max':>8} | {'pts(cond) med':>13} {'max':>8} | {'marg/cond σ':>11}")
    print(head)
    print("-" * len(head))
    for r in rows:
        p, q = r["pose"], r["points_conditional"]
        print(f"{r['case']:<34} {r['images']:>4} {r['points']:>5} | {fmt(r['intrinsics']['rel_fro']):>10} | "
              f"{fmt(p['median']):>9} {fmt(p['max']):>8} {fmt(p['rotation_block_max']):>8} | "
              f"{fmt(q['median']):>13} {fmt(q['max']):>8} | "
              f"{r['points_marginal_over_conditional_sigma']['median']:>11.2f}")
    print("\nseconds (best of runs): lieba = `solve REFINED --max-iterations 0` without / with --covariance "
          "(two-cams-from-world, wall clock) and the covariance alone (its JSON's `seconds`); pycolmap = adjuster "
          "set-up + estimate_ba_covariance (wall clock)")
    head = (f"{'case':<34} | {'lieba refine':>12} | {'lieba no cov':>12} {'with cov':>9} {'cov':>8} | "
            f"{'colmap setup':>12} {'estimate':>9}")
    print(head)
    print("-" * len(head))
    for r in rows:
        s = r["seconds"]
        print(f"{r['case']:<34} | {r['lieba_refine_seconds']:>12.4f} | {s['lieba_solve_no_cov']:>12.4f} "
              f"{s['lieba_solve_with_cov']:>9.4f} {s['lieba_cov']:>8.4f} | {s['colmap_setup']:>12.4f} "
              f"{s['colmap_estimate']:>9.4f}")
    print("\nCeres' Covariance (pyceres; default CovarianceOptions: SPARSE_QR, SuiteSparse) on pycolmap's adjuster "
          "problem, TWO_CAMS_FROM_WORLD, diagonal blocks in the tangent space; then the same with no gauge")
    head = (f"{'case':<34} | {'blocks p/c/x':>14} | {'poses vs colmap':>15} {'intr vs colmap':>14} | "
            f"{'lieba pose max':>14} {'lieba intr':>10} {'lieba pts(marg) max':>19} | {'ceres s':>8} | no gauge")
    print(head)
    print("-" * len(head))
    for r in rows:
        c = r.get("ceres")
        if c is None:
            continue
        b = c["blocks"]
        fg = r["ceres_free_gauge"]
        free = "succeeded (!)" if fg["ok"] else f"FAILED: {fg['error']}"
        if c["ok"]:
            lv = c["lieba_vs_ceres"]
            print(f"{r['case']:<34} | {b['poses']:>4}/{b['cameras']:>3}/{b['points']:>5} | "
                  f"{fmt(c['pose_vs_colmap_max']):>15} {fmt(c['intrinsics_vs_colmap_max']):>14} | "
                  f"{fmt(lv['pose_max']):>14} {fmt(lv['intrinsics_max']):>10} {fmt(lv['points_marginal_max']):>19} | "
                  f"{c['seconds']:>8.4f} | {free}")
        else:
            print(f"{r['case']:<34} | {b['poses']:>4}/{b['cameras']:>3}/{b['points']:>5} | FAILED: {c['error']} "
                  f"({c['seconds']:.3f} s) | {free}")
    for r in rows:
        ex = r.get("pose_example")
        g = r["gauge"]
        print(f"note {r['case']}: {r['dropped_duplicates']} duplicate keypoints dropped; gauge: both hold image "
              f"{g['first']}'s pose and one translation component of image {g['second']}: COLMAP t{g['colmap_component']} "
              f"(argmax |R1(o2-o1)| = {[round(x, 4) for x in g['baseline_R1_o2_minus_o1']]}), lieba "
              f"t{g['lieba_component']}"
              + (" (the same: poses compared directly in lieba's gauge)" if g["colmap_component"] == g["lieba_component"]
                 else " (DIFFERENT: the pose figures compare different gauges)")
              + (f"; without the half-angle map image {ex['image']}'s pose differs by "
                 f"{ex['rel_fro_without_half_angle_map']:.2f}" if ex else "")
              + f"; pycolmap with gauge UNSPECIFIED: {r['colmap_free_gauge']}")
        print(f"note {r['case']}: condition number of the gauge-fixed JᵀJ >= {fmt(r['condition_lower_bound'])} "
              "(largest over images of cond(pose + intrinsics block of the covariance))")
        print(f"note {r['case']}: {r['cameras']} camera(s) {r['camera_models']}, refined: {r['refined_intrinsics']}; "
              f"intrinsics compared on {r['intrinsics']['cameras_compared']} camera(s), rel. Frobenius median "
              f"{fmt(r['intrinsics']['rel_fro_median'])} max {fmt(r['intrinsics']['rel_fro'])}, largest relative "
              f"variance difference {fmt(r['intrinsics']['diag_max_rel'])}; lieba final RMS {r['lieba_final_rms']:.4f} px")
        if r["intrinsics"]["colmap"] is not None:
            print(f"note {r['case']}: intrinsics {r['intrinsics']['names']} (first camera) variance lieba "
                  f"{np.diag(r['intrinsics']['lieba']).tolist()} pycolmap {np.diag(r['intrinsics']['colmap']).tolist()}")
        for n in r["notes"]:
            print(f"note {r['case']}: {n}")
    if bal:
        print(f"\nBAL {bal['file']} ({bal['cameras']} cameras, {bal['points']} points, {bal['iterations']} iterations, "
              f"--threads {a.threads}; median of {bal['runs']} runs per gauge, σ̂):")
        for gauge, g in bal["gauges"].items():
            print(f"  --covariance-gauge {gauge:<13}: LM seconds.total {g['lm_seconds']:.3f} s, covariance "
                  + ("- (the JSON has no seconds)" if g["cov_seconds"] is None else
                     f"{g['cov_seconds']:.3f} s (JSON seconds; {g['cov_over_lm']:.2f} x LM)")
                  + f"; σ̂ {g['sigma_px']:.4f} px")
    for name, why in failures:
        print(f"FAILED {name}: {why}")
    print(f"load average {load[0]:.2f} at the start, {os.getloadavg()[0]:.2f} at the end (other work on the "
          "machine inflates the seconds)")
    if a.json:
        a.json.write_text(json.dumps(dict(threads=a.threads, pycolmap=pycolmap.__version__, lieba=str(a.lieba),
                                          pyceres=pyceres_note, cases=rows, bal=bal, failures=failures),
                                     indent=1) + "\n")
    return 1 if failures else 0


if __name__ == "__main__":
    rc = main()
    sys.stdout.flush()
    sys.stderr.flush()
    # os._exit: pycolmap's and pyceres' modules tear down in an order that crashes (glog check
    # failure in a Ceres destructor at interpreter exit) once a ceres Problem has been shared.
    os._exit(rc)
