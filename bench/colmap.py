#!/usr/bin/env python3
"""lieba against COLMAP's bundle adjuster (pycolmap 4.2.1) on synthetic COLMAP models.

For every case it synthesizes a reconstruction with pycolmap
(synthesize_dataset, seeded), perturbs it, writes it as a COLMAP text model
and bundle-adjusts that same model with COLMAP (in this process) and with
`lieba solve` (a subprocess), same refine options, gauge, tolerances and
threads, and prints one table: per case COLMAP's and lieba's final RMS
reprojection error, iterations and solve seconds, lieba's time to reach
COLMAP's final cost x (1 + 1e-6) and the ratio of that to COLMAP's time.

    python3 bench/colmap.py [--threads 2] [--sizes small,large] [--lieba PATH]
        [--models SIMPLE_PINHOLE,OPENCV,...] [--layouts shared,per-image,rig]
        [--refine focal,extra,poses,sensor-from-rig,points]
        [--gauge two-cams-from-world|three-points|free]
        [--function-tolerance 1e-10] [--gradient-tolerance 0] [--max-iterations 100]
        [--colmap-only] [--lieba-plain] [--json out.json] [--keep DIR]

The first run creates bench/.venv-colmap from bench/requirements-colmap.txt
(pycolmap 4.2.1, numpy; re-installed when that file changes) and the script
re-executes itself there. Without --lieba it uses target/release/lieba and
skips lieba, saying so, when that does not exist (it never builds);
--colmap-only (alias --dry-run) runs the COLMAP side alone. A lieba run
that fails (e.g. a binary without --refine/--gauge) is reported under the
table and the run goes on; --lieba-plain calls such a binary without those
flags (not like for like).

Cases. Sizes: small = 24 images, 600 points; large = 300 images, 20000
points; tracks of 6 observations (SyntheticDatasetOptions.track_length = 6)
in both. Layouts: `shared` = one camera for all images (one rig of one
sensor, one frame per image), `per-image` = one camera per image (one rig,
camera and frame per image), `rig` = one rig of 2 sensors (2 cameras, the
sensors' sensor_from_rig as pycolmap draws them: 5 deg about z, 5 cm), half
as many frames as images, camera model --rig-model. Models: every model
pycolmap 4.2.1 has, each with fixed ground-truth parameters (MODELS below),
at the small size; at the large size by default the seven of LARGE_MODELS
without FULL_OPENCV's per-image case (about 3 minutes of COLMAP alone),
which keeps the default run near 10 minutes on 2 cores; --models and
--large-models choose others (all = every model). pycolmap puts the points
on the unit sphere and the frames on a sphere of radius 5 looking at its
centre, so the points are seen within about 11.5 deg of the optical axis
and higher-order distortion is weakly determined: EUCM (only alpha(beta-1)
matters at small angles), FOV and FULL_OPENCV with a camera per image run
into COLMAP's 100-iteration cap.

Perturbation (numpy, seeded per case): every keypoint + N(0, 0.5 px) per
coordinate, every focal length x 1.02 (principal point and distortion
left true), every frame's rig_from_world rotated by N(0, 0.2 deg) per axis
and shifted by N(0, 0.02) per coordinate, every non-reference
sensor_from_rig by N(0, 0.1 deg) and N(0, 0.005), every point by N(0, 0.01).
Keypoints without a 3-D point are dropped (pycolmap's track_length pruning
leaves them), so images.txt holds only observations.

COLMAP: pycolmap.create_default_bundle_adjuster(options, config, rec).solve()
on the model read back from the text files, with every registered image in
the config and the gauge fixed as --gauge (two-cams-from-world is what
pycolmap.bundle_adjustment() does; it returns nothing, so the adjuster is
called directly to get Ceres' summary), the refine options as
refine_focal_length, refine_principal_point, refine_extra_params,
refine_rig_from_world, refine_sensor_from_rig, refine_points3D, trivial
loss, COLMAP's automatic linear solver (DENSE_SCHUR up to 50 images,
SPARSE_SCHUR up to 1000), solver_options.num_threads = --threads and
min_num_residuals_for_cpu_multi_threading = 0 (COLMAP otherwise runs one
thread below 50000 residuals), function_tolerance, gradient_tolerance,
parameter_tolerance and max_num_iterations as given. Seconds: the wall
clock of solve() (Ceres' total_time_in_seconds in brackets); iterations:
Ceres' successful steps minus its iteration 0.

lieba: `lieba solve DIR --output OUT --json J --threads N --quiet
--max-iterations M --function-tolerance F --refine R --gauge G` (and
--constant-* when given; --gauge free is passed as `--gauge lieba
--gauge-axis none`, lieba's free gauge; with --gauge three-points lieba also
gets the three points COLMAP held as --constant-points, because
THREE_POINTS holds 9 coordinates, 2 more than the gauge's 7, so the
minimum depends on which three points, and COLMAP picks them in its hash
map's order). Seconds: seconds.total of the JSON (reading excluded);
iterations: accepted steps. lieba's cost_px2 (history) and final_cost_px2
are ½Σr² in px², Ceres' convention, and history[].seconds is cumulative
since the solve began (crates/lieba/src/summary.rs), so the time to reach
COLMAP's final cost x (1 + 1e-6) is the seconds of the first accepted
history entry at or below it, no conversion needed. The script checks
that convention: ½Σr² recomputed from lieba's written model must equal its
final_cost_px2.

RMS = sqrt(Σ‖r‖² / n) px over all n track elements (observations),
computed here with pycolmap's cameras and poses from the refined model
(COLMAP's in memory, lieba's read from OUT with pycolmap), not taken from
either solver. cost = ½Σr² px².
"""
import argparse
import hashlib
import json
import math
import os
import subprocess
import sys
import tempfile
import time
import venv
import zlib
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
BENCH = ROOT / "bench"
VENV = BENCH / ".venv-colmap"
REQUIREMENTS = BENCH / "requirements-colmap.txt"
LIEBA = ROOT / "target" / "release" / "lieba"
REACH_TOL = 1e-6  # "reached" = at or below COLMAP's final cost x (1 + 1e-6), as bench/compare.py

# Ground truth per camera model (1024 x 768 images). Distortion is mild:
# the points are seen within about 11.5 deg of the optical axis.
MODELS = {
    "SIMPLE_PINHOLE": [1280, 512, 384],
    "PINHOLE": [1280, 1260, 515, 380],
    "SIMPLE_RADIAL": [1280, 512, 384, 0.05],
    "RADIAL": [1280, 512, 384, 0.05, -0.02],
    "OPENCV": [1280, 1260, 515, 380, 0.05, -0.02, 0.001, -0.0005],
    "OPENCV_FISHEYE": [1280, 1260, 515, 380, 0.02, -0.01, 0.005, -0.002],
    "FULL_OPENCV": [1280, 1260, 515, 380, 0.05, -0.02, 0.001, -0.0005, 0.01, 0.002, -0.001, 0.001],
    "FOV": [1280, 1260, 515, 380, 0.1],
    "SIMPLE_RADIAL_FISHEYE": [1280, 512, 384, 0.02],
    "RADIAL_FISHEYE": [1280, 512, 384, 0.02, -0.01],
    "THIN_PRISM_FISHEYE": [1280, 1260, 515, 380, 0.02, -0.01, 0.001, -0.0005, 0.005, -0.002, 0.001, -0.0005],
    "RAD_TAN_THIN_PRISM_FISHEYE": [1280, 1260, 515, 380, 0.02, -0.01, 0.005, -0.002, 0.001, -0.0005,
                                   0.001, -0.0005, 0.001, -0.0005, 0.0005, -0.0002],
    "SIMPLE_DIVISION": [1280, 512, 384, -0.05],
    "DIVISION": [1280, 1260, 515, 380, -0.05],
    "SIMPLE_FISHEYE": [1280, 512, 384],
    "FISHEYE": [1280, 1260, 515, 380],
    "EUCM": [1280, 1260, 515, 380, 0.6, 1.1],
    # No focal length: COLMAP holds its parameters constant whatever refine_* say.
    "EQUIRECTANGULAR": [1024, 768],
}
# The large size's default models, and a case left out of the default run:
# every model at the large size takes far longer, and FULL_OPENCV with a
# camera per image alone takes COLMAP about 3 minutes (100 iterations on a
# nearly dense reduced camera system of 300 x 18 parameters). Asked for by
# name (--models/--large-models FULL_OPENCV), it runs.
LARGE_MODELS = ("SIMPLE_PINHOLE", "PINHOLE", "SIMPLE_RADIAL", "RADIAL", "OPENCV", "OPENCV_FISHEYE", "FULL_OPENCV")
LARGE_DEFAULT_SKIP = {("FULL_OPENCV", "per-image")}
SIZES = {"small": (24, 600), "large": (300, 20000)}  # images, points
TRACK_LENGTH = 6
LAYOUTS = ("shared", "per-image", "rig")
REFINE = ("focal", "principal-point", "extra", "poses", "sensor-from-rig", "points")
DEFAULT_REFINE = "focal,extra,poses,sensor-from-rig,points"  # COLMAP's defaults
GAUGES = ("two-cams-from-world", "three-points", "free")


class Failed(Exception):
    pass


# ---------------------------------------------------------------- environment
def in_venv():
    return Path(sys.prefix).resolve() == VENV.resolve()


def ensure_venv():
    """bench/.venv-colmap with bench/requirements-colmap.txt, re-installed when that file changes."""
    stamp = VENV / "requirements.sha256"
    digest = hashlib.sha256(REQUIREMENTS.read_bytes()).hexdigest()
    if stamp.exists() and stamp.read_text().strip() == digest:
        return
    print(f"installing {REQUIREMENTS.relative_to(ROOT)} into {VENV.relative_to(ROOT)}", file=sys.stderr)
    try:
        venv.create(VENV, with_pip=True, clear=True)
    except Exception:  # Debian without python3-venv
        sudo = [] if os.geteuid() == 0 else ["sudo"]
        env = {"DEBIAN_FRONTEND": "noninteractive", "PATH": "/usr/sbin:/usr/bin:/sbin:/bin"}
        apt = sudo + ["apt-get", "-o", "DPkg::Lock::Timeout=900"]
        subprocess.run(apt + ["update"], check=True, env=env)
        subprocess.run(apt + ["install", "-y", "python3-venv"], check=True, env=env)
        venv.create(VENV, with_pip=True, clear=True)
    subprocess.run([VENV / "bin" / "python", "-m", "pip", "install", "--quiet", "-r", REQUIREMENTS], check=True)
    stamp.write_text(digest + "\n")


# ---------------------------------------------------------------- arguments
def csv(value, allowed, what, ap):
    items = [v.strip() for v in value.split(",") if v.strip()]
    bad = [v for v in items if v not in allowed]
    if bad:
        ap.error(f"unknown {what} {bad}; choose from {','.join(allowed)}")
    return items


def ids(value):
    return [int(v) for v in value.split(",") if v.strip()] if value else []


def parse_args():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--sizes", default="small,large", help=f"comma list of {','.join(SIZES)}")
    ap.add_argument("--models", default=None, help="comma list of camera models, or all (default all: "
                    + ",".join(MODELS) + ")")
    ap.add_argument("--large-models", default=None,
                    help="the models of the large size (default: --models when given, else "
                         + ",".join(LARGE_MODELS) + " without per-image FULL_OPENCV, to keep the default "
                         "run near 10 minutes)")
    ap.add_argument("--layouts", default=",".join(LAYOUTS), help=f"comma list of {','.join(LAYOUTS)}")
    ap.add_argument("--rig-model", default="SIMPLE_RADIAL", help="camera model of the rig case's two sensors")
    ap.add_argument("--lieba", type=Path, default=None, help=f"lieba binary (default {LIEBA.relative_to(ROOT)})")
    ap.add_argument("--colmap-only", "--dry-run", action="store_true", help="run the COLMAP side only")
    ap.add_argument("--lieba-plain", action="store_true",
                    help="call lieba without --refine, --gauge and --constant-* (for binaries that predate "
                         "them: not a like-for-like comparison, the table says so)")
    ap.add_argument("--refine", default=DEFAULT_REFINE, help=f"comma list of {','.join(REFINE)} "
                    f"(default COLMAP's: {DEFAULT_REFINE})")
    ap.add_argument("--gauge", default="two-cams-from-world", choices=GAUGES,
                    help="two-cams-from-world (pycolmap.bundle_adjustment's), three-points, or free "
                         "(nothing held: BundleAdjustmentGauge.UNSPECIFIED; the damping handles it)")
    ap.add_argument("--constant-images", default="", help="image ids whose pose is held (COLMAP: their "
                    "frames' rig_from_world)")
    ap.add_argument("--constant-cameras", default="", help="camera ids whose intrinsics are held")
    ap.add_argument("--constant-points", default="", help="point ids held (ids of the written model)")
    ap.add_argument("--function-tolerance", type=float, default=1e-10,
                    help="|Δcost|/cost stopping threshold, both solvers")
    ap.add_argument("--gradient-tolerance", type=float, default=0.0,
                    help="Ceres' gradient_tolerance (COLMAP only: lieba has no gradient test; COLMAP's "
                         "default is 1e-4)")
    ap.add_argument("--parameter-tolerance", type=float, default=0.0,
                    help="Ceres' parameter_tolerance (COLMAP only; COLMAP's default is 0)")
    ap.add_argument("--max-iterations", type=int, default=100,
                    help="Ceres' max_num_iterations and lieba's --max-iterations (COLMAP's default 100)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--timeout", type=float, default=900, help="seconds per lieba run before it is killed")
    ap.add_argument("--json", type=Path, default=None, help="write every case's figures as JSON")
    ap.add_argument("--keep", type=Path, default=None,
                    help="keep each case's input model and lieba's output under this directory")
    a = ap.parse_args()
    a.sizes = csv(a.sizes, SIZES, "sizes", ap)
    given = a.models
    a.models = list(MODELS) if a.models in (None, "all") else csv(a.models, MODELS, "models", ap)
    a.large_skip = set()
    if a.large_models is None:
        a.large_models = a.models if given else list(LARGE_MODELS)
        a.large_skip = set() if given else LARGE_DEFAULT_SKIP
    else:
        a.large_models = list(MODELS) if a.large_models == "all" else csv(a.large_models, MODELS, "models", ap)
    a.layouts = csv(a.layouts, LAYOUTS, "layouts", ap)
    if a.rig_model not in MODELS:
        ap.error(f"--rig-model {a.rig_model}: choose from {','.join(MODELS)}")
    a.refine = csv(a.refine, REFINE, "refine options", ap)
    for name in ("constant_images", "constant_cameras", "constant_points"):
        try:
            setattr(a, name, ids(getattr(a, name)))
        except ValueError:
            ap.error(f"--{name.replace('_', '-')}: comma list of integer ids")
    if a.threads < 1:
        ap.error("--threads must be at least 1")
    a.lieba_path = None
    if not a.colmap_only:
        path = (a.lieba or LIEBA).resolve()
        if path.is_file() and os.access(path, os.X_OK):
            a.lieba_path = path
        elif a.lieba:
            ap.error(f"--lieba {a.lieba}: {path} is not an executable file")
        else:
            print(f"note: {LIEBA} does not exist: lieba skipped (give --lieba PATH, or build it with "
                  f"cargo build --release -p lieba-cli)", file=sys.stderr)
    return a


# ---------------------------------------------------------------- cases
def cases(a):
    for size in a.sizes:
        for model in (a.large_models if size == "large" else a.models):
            for layout in ("shared", "per-image"):
                if layout in a.layouts and not (size == "large" and (model, layout) in a.large_skip):
                    yield size, model, layout
        if "rig" in a.layouts:
            yield size, a.rig_model, "rig"


def case_name(size, model, layout):
    return f"{size}/{'rig2' if layout == 'rig' else layout}/{model}"


def synthesize(pycolmap, size, model, layout, seed):
    images, points = SIZES[size]
    o = pycolmap.SyntheticDatasetOptions()
    if layout == "shared":
        o.num_rigs, o.num_cameras_per_rig, o.num_frames_per_rig = 1, 1, images
    elif layout == "per-image":
        o.num_rigs, o.num_cameras_per_rig, o.num_frames_per_rig = images, 1, 1
    else:
        o.num_rigs, o.num_cameras_per_rig, o.num_frames_per_rig = 1, 2, images // 2
    o.num_points3D = points
    o.track_length = TRACK_LENGTH
    o.num_points2D_without_point3D = 0
    o.camera_model_id = getattr(pycolmap.CameraModelId, model)
    o.camera_params = [float(p) for p in MODELS[model]]
    pycolmap.set_random_seed(seed)
    return pycolmap.synthesize_dataset(o)


def small_rotation(pycolmap, np, rng, sigma_deg):
    return pycolmap.Rotation3d(rng.normal(0.0, math.radians(sigma_deg), 3))


def perturbed(pycolmap, np, truth, seed):
    """A new Reconstruction: truth with only its observed keypoints, perturbed (see the docstring)."""
    rng = np.random.default_rng(seed)
    out = pycolmap.Reconstruction()
    for cid in sorted(truth.cameras):
        camera = truth.cameras[cid]
        params = np.array(camera.params, dtype=float)
        params[list(camera.focal_length_idxs())] *= 1.02
        camera.params = params
        out.add_camera(camera)
    for rid in sorted(truth.rigs):
        rig = truth.rigs[rid]
        for sensor_id, sensor_from_rig in sorted(rig.non_ref_sensors.items(), key=lambda kv: kv[0].id):
            if sensor_from_rig is not None:
                rig.set_sensor_from_rig(sensor_id, pycolmap.Rigid3d(
                    small_rotation(pycolmap, np, rng, 0.1) * sensor_from_rig.rotation,
                    sensor_from_rig.translation + rng.normal(0.0, 0.005, 3)))
        out.add_rig(rig)
    for fid in sorted(truth.frames):
        frame = truth.frames[fid]
        new = pycolmap.Frame()
        new.frame_id, new.rig_id = fid, frame.rig_id
        rig_from_world = frame.rig_from_world
        new.rig_from_world = pycolmap.Rigid3d(small_rotation(pycolmap, np, rng, 0.2) * rig_from_world.rotation,
                                              rig_from_world.translation + rng.normal(0.0, 0.02, 3))
        for data_id in frame.data_ids:
            new.add_data_id(data_id)
        out.add_frame(new)
    kept = {iid: [] for iid in truth.images}
    pids = sorted(truth.points3D)
    for pid in pids:
        for el in truth.points3D[pid].track.elements:
            kept[el.image_id].append(el.point2D_idx)
    slot = {}
    for iid in sorted(truth.images):
        image = truth.images[iid]
        keep = sorted(kept[iid])
        slot[iid] = {old: new for new, old in enumerate(keep)}
        points2D = image.points2D
        xy = np.array([points2D[k].xy for k in keep]).reshape(-1, 2) + rng.normal(0.0, 0.5, (len(keep), 2))
        new = pycolmap.Image(name=image.name, points2D=pycolmap.Point2DList([pycolmap.Point2D(v) for v in xy]),
                             camera_id=image.camera_id, image_id=iid)
        new.frame_id = image.frame_id
        out.add_image(new)
    for pid in pids:
        point = truth.points3D[pid]
        track = pycolmap.Track()
        for el in point.track.elements:
            track.add_element(el.image_id, slot[el.image_id][el.point2D_idx])
        out.add_point3D(point.xyz + rng.normal(0.0, 0.01, 3), track)
    return out


def squared_residuals(np, rec):
    """Σ‖r‖² (px²) over every track element of rec, their number, and the number of those left out
    because pycolmap's projection gives no finite point (behind the camera, or outside the model's
    domain)."""
    xyz = {pid: p.xyz for pid, p in rec.points3D.items()}
    total, n, bad = 0.0, 0, 0
    for iid in rec.reg_image_ids():
        image = rec.images[iid]
        idxs = image.get_observation_point2D_idxs()
        if not idxs:
            continue
        points2D = image.points2D
        obs = [points2D[k] for k in idxs]
        x = np.array([p.xy for p in obs])
        world = np.array([xyz[p.point3D_id] for p in obs])
        proj = image.camera.img_from_cam(image.cam_from_world() * world)
        r2 = np.sum((proj - x) ** 2, axis=1)
        finite = np.isfinite(r2)
        total += float(np.sum(r2[finite]))
        n += int(np.count_nonzero(finite))
        bad += len(obs) - int(np.count_nonzero(finite))
    return total, n, bad


# ---------------------------------------------------------------- COLMAP
class captured_stderr:
    """Redirects file descriptor 2 (where glog writes) to a temporary file; .text after the block."""

    def __enter__(self):
        sys.stderr.flush()
        self.saved = os.dup(2)
        self.file = tempfile.TemporaryFile(mode="w+")
        os.dup2(self.file.fileno(), 2)
        return self

    def __exit__(self, *exc):
        sys.stderr.flush()
        os.dup2(self.saved, 2)
        os.close(self.saved)
        self.file.seek(0)
        self.text = self.file.read()
        self.file.close()
        return False


def run_colmap(pycolmap, np, model_dir, a, consts):
    rec = pycolmap.Reconstruction(str(model_dir))
    xyz0 = {pid: p.xyz.copy() for pid, p in rec.points3D.items()}
    sq0, n, bad0 = squared_residuals(np, rec)
    if bad0:
        raise Failed(f"{bad0} observations of the initial model do not project")
    o = pycolmap.BundleAdjustmentOptions()
    o.refine_focal_length = "focal" in a.refine
    o.refine_principal_point = "principal-point" in a.refine
    o.refine_extra_params = "extra" in a.refine
    o.refine_rig_from_world = "poses" in a.refine
    o.refine_sensor_from_rig = "sensor-from-rig" in a.refine
    o.refine_points3D = "points" in a.refine
    o.print_summary = False
    o.ceres.min_num_residuals_for_cpu_multi_threading = 0
    so = o.ceres.solver_options
    so.num_threads = a.threads
    so.function_tolerance = a.function_tolerance
    so.gradient_tolerance = a.gradient_tolerance
    so.parameter_tolerance = a.parameter_tolerance
    so.max_num_iterations = a.max_iterations
    config = pycolmap.BundleAdjustmentConfig()
    for iid in rec.reg_image_ids():
        config.add_image(iid)
    for iid in consts["images"]:
        config.set_constant_rig_from_world_pose(rec.images[iid].frame_id)
    for cid in consts["cameras"]:
        config.set_constant_cam_intrinsics(cid)
    for pid in consts["points"]:
        config.add_constant_point(pid)
    config.fix_gauge({"two-cams-from-world": pycolmap.BundleAdjustmentGauge.TWO_CAMS_FROM_WORLD,
                      "three-points": pycolmap.BundleAdjustmentGauge.THREE_POINTS,
                      "free": pycolmap.BundleAdjustmentGauge.UNSPECIFIED}[a.gauge])
    adjuster = pycolmap.create_default_bundle_adjuster(o, config, rec)
    with captured_stderr() as log:  # Ceres' and COLMAP's glog lines, counted below
        t0 = time.perf_counter()
        summary = adjuster.solve()
        wall = time.perf_counter() - t0
    warnings = [line for line in log.text.splitlines() if line.strip()]
    cs = summary.ceres_summary
    if not math.isclose(cs.initial_cost, 0.5 * sq0, rel_tol=1e-9):
        raise Failed(f"Ceres' initial cost {cs.initial_cost:.10e} is not ½Σr² = {0.5 * sq0:.10e}")
    sq, n1, bad = squared_residuals(np, rec)
    # The points the solve left bit-identical, other than those asked for: THREE_POINTS' choice.
    held = sorted(pid for pid, p in rec.points3D.items()
                  if pid not in consts["points"] and np.array_equal(p.xyz, xyz0[pid]))
    return dict(held_points=held, initial_cost=cs.initial_cost, final_cost=cs.final_cost, own_final_cost=0.5 * sq,
                rms=math.sqrt(sq / n1), initial_rms=math.sqrt(sq0 / n), observations=n, unprojected=bad,
                iterations=cs.num_successful_steps - 1, unsuccessful=cs.num_unsuccessful_steps,
                seconds=wall, ceres_seconds=cs.total_time_in_seconds,
                linear_solver=cs.linear_solver_type_used.name, threads=cs.num_threads_used,
                effective_parameters=cs.num_effective_parameters_reduced,
                termination=f"{cs.termination_type.name}: {cs.message}",
                linear_solver_failures=sum("Linear solver failure" in w for w in warnings),
                log=warnings[-3:])


# ---------------------------------------------------------------- lieba
def lieba_command(a, model_dir, out_dir, json_path, consts):
    cmd = [a.lieba_path, "solve", model_dir, "--output", out_dir, "--json", json_path,
           "--threads", a.threads, "--quiet", "--max-iterations", a.max_iterations,
           "--function-tolerance", repr(a.function_tolerance)]
    if a.lieba_plain:
        return [str(c) for c in cmd]
    # free: lieba's own gauge with no axis held (--gauge-axis none: "none = free gauge")
    cmd += ["--refine", ",".join(a.refine) or "none"]
    cmd += ["--gauge", "lieba", "--gauge-axis", "none"] if a.gauge == "free" else ["--gauge", a.gauge]
    for flag, values in (("--constant-images", consts["images"]), ("--constant-cameras", consts["cameras"]),
                         ("--constant-points", consts["points"])):
        if values:
            cmd += [flag, ",".join(str(v) for v in values)]
    return [str(c) for c in cmd]


def run_lieba(pycolmap, np, model_dir, work, a, colmap_final, consts):
    out_dir, json_path = work / "lieba-out", work / "lieba.json"
    cmd = lieba_command(a, model_dir, out_dir, json_path, consts)
    try:
        p = subprocess.run(cmd, capture_output=True, text=True, timeout=a.timeout)
    except subprocess.TimeoutExpired:
        raise Failed(f"timeout after {a.timeout:g} s")
    if p.returncode != 0:
        tail = (p.stdout + p.stderr).strip().splitlines()[-3:]
        raise Failed(f"exit {p.returncode}: " + " | ".join(tail))
    s = json.loads(json_path.read_text())
    try:
        rec = pycolmap.Reconstruction(str(out_dir))
    except Exception as e:
        raise Failed(f"pycolmap cannot read lieba's model {out_dir}: {e}")
    sq, n, bad = squared_residuals(np, rec)
    accepted = [(h["cost_px2"], h["seconds"]) for h in s["history"] if h["accepted"] and h["cost_px2"] is not None]
    reach = None
    if colmap_final is not None:
        target = colmap_final * (1 + REACH_TOL)
        reach = next((t for c, t in accepted if c <= target), None)
    notes = []
    if bad:
        notes.append(f"{bad} observations of lieba's model do not project (pycolmap): left out of its RMS")
    elif not math.isclose(s["final_cost_px2"], 0.5 * sq, rel_tol=1e-6):
        notes.append(f"final_cost_px2 {s['final_cost_px2']:.10e} but ½Σr² of the written model {0.5 * sq:.10e}")
    return dict(initial_cost=s["initial_cost_px2"], final_cost=s["final_cost_px2"], own_final_cost=0.5 * sq,
                rms=math.sqrt(sq / n), observations=n + bad, unprojected=bad, iterations=s["iterations"],
                seconds=s["seconds"]["total"], reach=reach, threads=s.get("threads"),
                linear_solver=s.get("linear_solver"), termination=s.get("termination"), notes=notes)


# ---------------------------------------------------------------- main
def fmt(v, spec, missing="-"):
    return missing if v is None else format(v, spec)


def main():
    a = parse_args()
    import numpy as np
    import pycolmap

    if pycolmap.__version__ != "4.2.1":
        print(f"warning: pycolmap {pycolmap.__version__}, not 4.2.1", file=sys.stderr)
    print(f"pycolmap {pycolmap.__version__} (Ceres {pycolmap.__ceres_version__}), numpy {np.__version__}; "
          + (f"lieba {a.lieba_path}" if a.lieba_path else "lieba skipped"))
    print(f"threads {a.threads} (COLMAP: solver_options.num_threads {a.threads}, "
          f"min_num_residuals_for_cpu_multi_threading 0; lieba: --threads {a.threads}); "
          f"refine {','.join(a.refine)}; gauge {a.gauge}; function tolerance {a.function_tolerance:g}, "
          f"max iterations {a.max_iterations} (both); gradient tolerance {a.gradient_tolerance:g}, parameter "
          f"tolerance {a.parameter_tolerance:g} (COLMAP only)")
    print("RMS = sqrt(Σ‖r‖²/n) px over all observations, computed from each refined model; seconds = solve "
          "only (COLMAP: wall clock of solve(), Ceres' total_time_in_seconds in brackets; lieba: seconds.total); "
          f"'to COLMAP' = lieba's time to reach COLMAP's final ½Σr² x (1+{REACH_TOL:g}), ratio = that / COLMAP's "
          "seconds")
    if a.lieba_path and a.lieba_plain:
        print("NOTE --lieba-plain: lieba runs with its own refine options and gauge, not the ones above")
    load_start = os.getloadavg()
    head = (f"{'case':<42} {'images':>6} {'obs':>6} {'RMS0':>6} | {'COLMAP RMS':>10} {'iter':>4} "
            f"{'seconds':>17} | {'lieba RMS':>10} {'iter':>4} {'seconds':>8} | {'to COLMAP':>9} {'ratio':>6}")
    print(head)
    print("-" * len(head))
    results, failures, notes = [], [], []
    keep_root = a.keep.resolve() if a.keep else None
    for size, model, layout in cases(a):
        name = case_name(size, model, layout)
        seed = (a.seed * 1000003 + zlib.crc32(name.encode())) % (2 ** 31)
        with tempfile.TemporaryDirectory(prefix="lieba-colbench-") as tmp:
            work = keep_root / name.replace("/", "_") if keep_root else Path(tmp)
            model_dir = work / "model"
            model_dir.mkdir(parents=True, exist_ok=True)
            rec = perturbed(pycolmap, np, synthesize(pycolmap, size, model, layout, seed), seed)
            rec.write_text(str(model_dir))
            row = dict(case=name, size=size, model=model, layout=layout, images=rec.num_reg_images(),
                       points=rec.num_points3D(), cameras=rec.num_cameras(), seed=seed)
            colmap = lieba = None
            # The --constant-* ids this case's model has (lieba refuses ids a model lacks).
            consts = dict(images=[i for i in a.constant_images if rec.exists_image(i)],
                          cameras=[i for i in a.constant_cameras if rec.exists_camera(i)],
                          points=[i for i in a.constant_points if rec.exists_point3D(i)])
            missing = [f"{k} {i}" for k, given in (("image", a.constant_images), ("camera", a.constant_cameras),
                                                   ("point", a.constant_points))
                       for i in given if i not in consts[k + "s"]]
            if missing:
                notes.append((name, "both", "not in this model, left out: " + ", ".join(missing)))
            lieba_consts = consts
            try:
                colmap = run_colmap(pycolmap, np, model_dir, a, consts)
                if a.gauge == "three-points":
                    # THREE_POINTS holds 9 coordinates, 2 more than the 7 of the gauge, so the
                    # minimum depends on which three points; COLMAP picks them in hash-map order.
                    # lieba gets COLMAP's three as constant points (its three-points gauge then
                    # finds three independent constant points and holds nothing more).
                    lieba_consts = dict(consts, points=sorted(consts["points"] + colmap["held_points"]))
                    notes.append((name, "both", f"three-points: COLMAP held points {colmap['held_points']}; "
                                                "lieba gets them as --constant-points"))
                if colmap["linear_solver_failures"]:
                    notes.append((name, "COLMAP", f"{colmap['linear_solver_failures']} linear solver failures "
                                                  f"(rejected steps), e.g. {colmap['log'][-1][-90:]!r}"))
                if colmap["unprojected"]:
                    notes.append((name, "COLMAP", f"{colmap['unprojected']} observations of the refined model do "
                                                  "not project (pycolmap): left out of its RMS"))
                if not colmap["unprojected"] and not math.isclose(colmap["own_final_cost"], colmap["final_cost"],
                                                                  rel_tol=1e-6):
                    notes.append((name, "COLMAP", f"Ceres' final cost {colmap['final_cost']:.10e} but ½Σr² of the "
                                                  f"refined model {colmap['own_final_cost']:.10e}"))
                if not colmap["termination"].startswith("CONVERGENCE"):
                    notes.append((name, "COLMAP", colmap["termination"]))
            except Failed as e:
                failures.append((name, "COLMAP", str(e)))
            if a.lieba_path:
                try:
                    lieba = run_lieba(pycolmap, np, model_dir, work, a, colmap and colmap["final_cost"],
                                      lieba_consts)
                    notes += [(name, "lieba", note) for note in lieba["notes"]]
                    reason = (lieba["termination"] or {}).get("reason")
                    if reason not in (None, "function_tolerance", "converged"):
                        notes.append((name, "lieba", f"stopped by {reason}"))
                except Failed as e:
                    failures.append((name, "lieba", str(e)))
            row.update(colmap=colmap, lieba=lieba)
            results.append(row)
        c, l = colmap or {}, lieba or {}
        obs = c.get("observations") or l.get("observations")
        colmap_secs = "-" if not c else f"{c['seconds']:.3f} ({c['ceres_seconds']:.3f})"
        reach = l.get("reach")
        to = "-" if not (c and l) else ("never" if reach is None else f"{reach:.3f}")
        ratio = "" if reach is None or not c else f"{reach / c['seconds']:.2f}"
        print(f"{name:<42} {row['images']:>6} {fmt(obs, 'd'):>6} {fmt(c.get('initial_rms'), '.2f'):>6} | "
              f"{fmt(c.get('rms'), '.6f'):>10} {fmt(c.get('iterations'), 'd'):>4} {colmap_secs:>17} | "
              f"{fmt(l.get('rms'), '.6f'):>10} {fmt(l.get('iterations'), 'd'):>4} {fmt(l.get('seconds'), '.3f'):>8} | "
              f"{to:>9} {ratio:>6}", flush=True)
    for name, who, why in failures:
        print(f"FAILED {name}: {who}: {why}")
    for name, who, what in notes:
        print(f"note {name}: {who}: {what}")
    ratios = {}
    for r in results:
        if r["colmap"] and r["lieba"] and r["lieba"]["reach"] is not None:
            ratios.setdefault(r["size"], []).append(r["lieba"]["reach"] / r["colmap"]["seconds"])
    for size, rs in ratios.items():
        geo = math.exp(sum(math.log(max(x, 1e-12)) for x in rs) / len(rs))
        print(f"{size}: geometric mean ratio {geo:.3f} over {len(rs)} cases (min {min(rs):.2f}, max {max(rs):.2f})")
    load_end = os.getloadavg()
    print(f"load average {load_start[0]:.2f} at the start, {load_end[0]:.2f} at the end")
    if a.json:
        a.json.write_text(json.dumps(dict(threads=a.threads, refine=a.refine, gauge=a.gauge,
                                          function_tolerance=a.function_tolerance,
                                          gradient_tolerance=a.gradient_tolerance,
                                          parameter_tolerance=a.parameter_tolerance,
                                          max_iterations=a.max_iterations, pycolmap=pycolmap.__version__,
                                          lieba=str(a.lieba_path) if a.lieba_path else None,
                                          cases=results, failures=failures, notes=notes), indent=1) + "\n")
    return 1 if failures and not results else 0


if __name__ == "__main__":
    if not in_venv():
        ensure_venv()
        python = VENV / "bin" / "python"
        os.execv(python, [str(python), str(Path(__file__).resolve()), *sys.argv[1:]])
    sys.exit(main())
