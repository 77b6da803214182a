"""Bundle-adjusting a pycolmap reconstruction with lieba.

The one-line switch from pycolmap (every COLMAP camera model, cameras shared
by many images, COLMAP's refine options)::

    import pycolmap, lieba.colmap
    rec = pycolmap.Reconstruction("sparse/0")
    # pycolmap.bundle_adjustment(rec, pycolmap.BundleAdjustmentOptions())
    summary = lieba.colmap.bundle_adjustment(rec, pycolmap.BundleAdjustmentOptions())

``bundle_adjustment`` refines ``rec`` in place, as pycolmap's does, and
returns lieba's summary. Or from a model on disk: ``lieba.colmap.refine(
"sparse/0", "refined/")`` (as ``lieba solve sparse/0 --output refined/``).

The older per-image route below maps each image onto lieba's paper camera
(SIMPLE_PINHOLE and PINHOLE with fx = fy only) and stays for code that uses it.

Example::

    import pycolmap, lieba
    from lieba.colmap import problem_from_reconstruction, update_reconstruction

    rec = pycolmap.Reconstruction("sparse/0")          # a text or binary model
    problem, mapping = problem_from_reconstruction(rec)
    result = lieba.solve(problem)
    update_reconstruction(rec, result.problem, mapping)  # in place
    rec.write("sparse/0-lieba")

The conversion (written against and tested with pycolmap 4.2.1; it needs the
rig/frame API: ``Image.cam_from_world()`` a method, ``Frame.set_cam_from_world``):

* One lieba "kanatani" camera per registered image: lieba has one focal
  length and principal point per image. COLMAP's ``cam_from_world`` maps
  ``x_cam = R_cw X + t_cw``; the lieba camera row is (f, cx, cy, c, R) with
  R = R_cwᵀ (the camera axes as columns) and the optical centre c = −R_cwᵀ t_cw.
  COLMAP's pixel convention (the centre of the top-left pixel is (0.5, 0.5))
  is the same for the stored 2-D points and the principal point, and its
  pinhole projection is f·x/z + c — lieba's — so no pixel offset is applied.
* Camera models: SIMPLE_PINHOLE (f, cx, cy); PINHOLE (fx, fy, cx, cy) only
  when fx == fy exactly. Any other model is a ValueError naming it (the
  radial and fisheye models are not the paper's camera).
* A COLMAP camera shared by several registered images: its f, cx, cy are
  held fixed for all of them (``fixed_cameras`` columns f, u0, v0), so the
  per-image copies stay equal and writing back is exact; only the poses and
  the points are refined. A camera used by one registered image is refined.
* Observations: every 2-D point of a registered image that has a 3-D point.
  Points: the ``xyz`` of every 3-D point with such an observation (3-D points
  without one are left out and left alone on write-back).
* Quaternions are normalised when read (a text model stores them to 6
  digits; pycolmap does not renormalise them), so lieba starts from the
  rotation of the normalised quaternion; the poses written back are exact rotations.
* COLMAP lets an image observe a 3-D point with several (near-identical)
  2-D points; each is a residual of its own, as in COLMAP's bundle
  adjuster (``duplicates="keep"``, the default), or they become one
  observation at their mean (``"mean"``, with a warning), or the first, or a
  ValueError.
* Not supported (ValueError): a frame holding several registered images (a
  multi-camera rig — this Problem would move its cameras independently;
  ``bundle_adjustment`` solves rigs) and a 3-D point behind a camera that
  observes it.

lieba returns its result in the input's frame (the gauge is undone), so the
written-back reconstruction keeps the world frame and scale of the input.
"""

from __future__ import annotations

from dataclasses import dataclass, field
import json
import os
from typing import Any, Callable, Dict, List, Optional, Tuple, Union

import numpy as np

from . import Problem, Result, Summary, _lieba, _warn

#: pycolmap's loss function names → lieba's (loss_function_scale is the A).
_LOSSES = {"TRIVIAL": None, "HUBER": "huber", "CAUCHY": "cauchy", "SOFT_L1": "soft_l1"}


def options_from_pycolmap(options: Any) -> Dict[str, Any]:
    """lieba's options for a pycolmap ``BundleAdjustmentOptions``: what is
    refined (refine_focal_length, refine_principal_point,
    refine_extra_params, refine_rig_from_world, refine_sensor_from_rig,
    refine_points3D), the loss (ceres.loss_function_type and _scale), and
    from ceres.solver_options max_num_iterations and num_threads (-1: all
    cores). lieba stops on its own rule (function_tolerance, relative
    decrease of the cost), not Ceres' gradient tolerance."""
    words = []
    for attr, word in [("refine_focal_length", "focal"),
                       ("refine_principal_point", "principal-point"),
                       ("refine_extra_params", "extra"),
                       ("refine_rig_from_world", "poses"),
                       ("refine_sensor_from_rig", "sensor-from-rig"),
                       ("refine_points3D", "points")]:
        if getattr(options, attr, False):
            words.append(word)
    out: Dict[str, Any] = {"refine": ",".join(words) if words else "none"}
    ceres = getattr(options, "ceres", None)
    if ceres is not None:
        loss = str(getattr(ceres.loss_function_type, "name", ceres.loss_function_type)).split(".")[-1]
        if loss not in _LOSSES:
            raise ValueError(f"loss_function_type {loss}: lieba has {', '.join(_LOSSES)}")
        if _LOSSES[loss] is not None:
            out["loss"] = f"{_LOSSES[loss]}:{float(ceres.loss_function_scale)!r}"
        solver = ceres.solver_options
        out["max_iterations"] = int(solver.max_num_iterations)
        if int(solver.num_threads) > 0:
            out["threads"] = int(solver.num_threads)
    return out


def refine(input: Union[str, "os.PathLike[str]"], output: Union[str, "os.PathLike[str]"], *,
           format: Optional[str] = None,
           callback: Optional[Callable[[Dict[str, Any]], Optional[bool]]] = None,
           **options: Any) -> Summary:
    """Refines the COLMAP model in ``input`` (text or binary) the way COLMAP's
    bundle adjuster would and writes it to ``output`` in the same format, as
    ``lieba solve input --output output``. ``options`` as for
    :func:`lieba.solve`, plus refine (e.g. "focal,extra" or
    ["focal", "extra"]; default COLMAP's: all but the principal point),
    constant_images, constant_cameras, constant_points (lists of ids) and
    gauge ("lieba", "two-cams-from-world", "three-points"). Warnings (merged
    duplicate keypoints, points left out) are issued as UserWarning."""
    return _refine(input, output, format, callback, options, stacklevel=4)


def _refine(input: Any, output: Any, format: Optional[str], callback: Any,
            options: Dict[str, Any], stacklevel: int) -> Summary:
    """`refine`, its warnings issued `stacklevel` frames up (the caller's
    line, through `refine` or `bundle_adjustment`)."""
    summary_json, _stop, notes = _lieba.solve_colmap(
        os.fspath(input), os.fspath(output), options, format, callback)
    _warn(notes, stacklevel=stacklevel)
    return Summary(json.loads(summary_json))


def bundle_adjustment(reconstruction: Any, options: Any = None, **overrides: Any) -> Summary:
    """Refines a pycolmap ``Reconstruction`` in place, like
    ``pycolmap.bundle_adjustment(reconstruction, options)``: every camera
    model, one intrinsics block per camera shared by its images, what
    ``options`` (a ``pycolmap.BundleAdjustmentOptions``, or None for its
    defaults) says is refined. ``overrides`` are lieba's options by name
    (they win over ``options``), e.g. threads=2 or constant_images=[1].

    Returns lieba's summary (``final_rms_px``, ``iterations``, ``history``,
    ``held``, …). The reconstruction's cameras, image poses and 3-D points
    (position and error) are updated; everything else is left as it was.
    """
    import tempfile

    settings = {} if options is None else options_from_pycolmap(options)
    settings.update(overrides)
    with tempfile.TemporaryDirectory(prefix="lieba-") as tmp:
        src, dst = os.path.join(tmp, "in"), os.path.join(tmp, "out")
        os.makedirs(src)
        reconstruction.write_binary(src)
        summary = _refine(src, dst, "colmap-bin", None, settings, stacklevel=4)
        import pycolmap
        solved = pycolmap.Reconstruction(dst)
    _copy_solution(solved, reconstruction)
    return summary


def _copy_solution(solved: Any, rec: Any) -> None:
    """Copies the intrinsics, poses and 3-D points of ``solved`` into ``rec``
    (the same model refined: same ids). Poses are the rigs' sensor_from_rig
    and the frames' rig_from_world, which lieba wrote consistent with the
    images' poses (copying an image's pose into its frame would go through
    ``rec``'s old sensor_from_rig)."""
    for camera_id, camera in solved.cameras.items():
        rec.cameras[camera_id].params = camera.params
    for rig_id, rig in solved.rigs.items():
        for sensor_id in rig.non_ref_sensors:
            if rig.has_sensor_from_rig(sensor_id):
                rec.rigs[rig_id].set_sensor_from_rig(sensor_id, rig.sensor_from_rig(sensor_id))
    for image_id, image in solved.images.items():
        if not image.has_pose:
            continue
        frame_id = rec.images[image_id].frame_id
        rec.frames[frame_id].rig_from_world = solved.frames[frame_id].rig_from_world
    for point_id, point in solved.points3D.items():
        rec.points3D[point_id].xyz = point.xyz
        rec.points3D[point_id].error = point.error

__all__ = ["ColmapMapping", "SUPPORTED_CAMERA_MODELS", "bundle_adjustment", "options_from_pycolmap",
           "problem_from_reconstruction", "refine", "update_reconstruction"]

#: COLMAP camera models that map onto lieba's "kanatani" camera.
SUPPORTED_CAMERA_MODELS = ("SIMPLE_PINHOLE", "PINHOLE")


@dataclass
class ColmapMapping:
    """How a lieba problem's rows map onto the pycolmap reconstruction.

    image_ids : COLMAP image id of each lieba camera (row order).
    point3D_ids : COLMAP 3-D point id of each lieba point (row order).
    camera_ids : COLMAP camera id of each lieba camera (row order).
    shared_camera_ids : COLMAP cameras used by several registered images,
        whose f, cx, cy were held fixed.
    camera_models : model name of each COLMAP camera used.
    merged_observations : (image id, point3D id, point2D indices) of each
        image that observes a 3-D point with several 2-D points, which became
        one lieba observation (see ``duplicates``).
    """

    image_ids: List[int]
    point3D_ids: List[int]
    camera_ids: List[int]
    shared_camera_ids: List[int] = field(default_factory=list)
    camera_models: Dict[int, str] = field(default_factory=dict)
    merged_observations: List[Tuple[int, int, List[int]]] = field(default_factory=list)


def _model_name(camera: Any) -> str:
    model = camera.model
    return getattr(model, "name", None) or str(camera.model_name)


def _intrinsics(camera: Any) -> Tuple[float, float, float]:
    """(f, cx, cy) of a supported COLMAP camera, or ValueError."""
    name = _model_name(camera)
    params = np.asarray(camera.params, dtype=np.float64)
    if name == "SIMPLE_PINHOLE":
        f, cx, cy = (float(v) for v in params)
    elif name == "PINHOLE":
        fx, fy, cx, cy = (float(v) for v in params)
        if fx != fy:
            raise ValueError(
                f"camera {camera.camera_id}: PINHOLE with fx = {fx!r} != fy = {fy!r}; lieba's "
                "camera has one focal length (aspect ratio 1), so PINHOLE is supported only "
                "when fx == fy")
        f = fx
    else:
        raise ValueError(
            f"camera {camera.camera_id}: camera model {name} is not supported; lieba's "
            f"camera is the distortion-free pinhole with one focal length "
            f"(supported: {', '.join(SUPPORTED_CAMERA_MODELS)})")
    return float(f), float(cx), float(cy)


def _rotation_matrix(rotation: Any) -> np.ndarray:
    """The rotation matrix of a pycolmap Rotation3d, its quaternion normalised
    first: text models store it to 6 digits and pycolmap does not renormalise
    on reading (|q| - 1 reaches 4e-7 in a real model, and the matrix of a
    non-unit quaternion is not a rotation)."""
    x, y, z, w = np.asarray(rotation.quat, dtype=np.float64) / np.linalg.norm(rotation.quat)
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ])


def _check_frame(rec: Any, image: Any) -> None:
    """ValueError if the image's frame holds other registered images (a rig)."""
    if not getattr(image, "has_frame_id", lambda: True)():
        return
    frame = rec.frames[image.frame_id]
    others = sorted(int(d.id) for d in frame.image_ids if int(d.id) != int(image.image_id))
    if others:
        raise ValueError(
            f"image {image.image_id}: its frame {image.frame_id} also holds images {others} "
            "(a multi-camera rig); lieba refines one pose per image and cannot keep the "
            "rig's relative poses")


def problem_from_reconstruction(rec: Any, duplicates: str = "keep") -> Tuple[Problem, ColmapMapping]:
    """A "kanatani" lieba Problem from a pycolmap Reconstruction.

    One lieba camera per registered image (in increasing image id), one point
    per observed 3-D point (in increasing point3D id), one observation per
    2-D point of a registered image that has a 3-D point. See the module
    docstring for the conventions and for what is refused. A COLMAP camera
    shared by several registered images has its f, cx, cy fixed
    (``fixed_cameras`` columns 0..2).

    duplicates : what to do when an image observes the same 3-D point with
        several 2-D points (COLMAP allows it: near-identical keypoints of one
        feature). "keep" (default): one observation per 2-D point, as
        COLMAP's bundle adjuster has them, so that lieba's cost is COLMAP's;
        "mean": one observation at their mean; "first": keep the one with
        the lowest point2D index; "error": ValueError. With "mean" or
        "first" a UserWarning says how many were merged; the mapping lists
        them in every case (``merged_observations``).

    Returns the problem and the ColmapMapping that `update_reconstruction`
    needs. Raises ValueError for an unsupported camera model (named), a
    PINHOLE camera with fx != fy, a multi-camera rig frame, an empty
    reconstruction, a 3-D point behind a camera that observes it, or
    duplicates with ``duplicates="error"``.
    """
    if duplicates not in ("keep", "mean", "first", "error"):
        raise ValueError(f"duplicates {duplicates!r}: expected 'keep', 'mean', 'first' or 'error'")
    image_ids = sorted(int(i) for i in rec.reg_image_ids())
    if not image_ids:
        raise ValueError("the reconstruction has no registered images")
    cameras = np.empty((len(image_ids), 15))
    camera_ids: List[int] = []
    models: Dict[int, str] = {}
    intrinsics: Dict[int, Tuple[float, float, float]] = {}
    # (lieba camera, point3D id) -> [(point2D index, xy), ...], in image order
    groups: Dict[Tuple[int, int], List[Tuple[int, np.ndarray]]] = {}
    for k, iid in enumerate(image_ids):
        image = rec.images[iid]
        cid = int(image.camera_id)
        if cid not in intrinsics:
            camera = rec.cameras[cid]
            intrinsics[cid] = _intrinsics(camera)
            models[cid] = _model_name(camera)
        _check_frame(rec, image)
        pose = image.cam_from_world()
        r_cw = _rotation_matrix(pose.rotation)
        t_cw = np.asarray(pose.translation, dtype=np.float64).reshape(3)
        cameras[k, :3] = intrinsics[cid]
        cameras[k, 3:6] = -r_cw.T @ t_cw
        cameras[k, 6:] = r_cw.T.reshape(9)
        camera_ids.append(cid)
        points2D = image.points2D
        for idx in sorted(int(i) for i in image.get_observation_point2D_idxs()):
            p2 = points2D[idx]
            groups.setdefault((k, int(p2.point3D_id)), []).append(
                (idx, np.asarray(p2.xy, dtype=np.float64).reshape(2)))
    if not groups:
        raise ValueError("the registered images have no observations of 3-D points")

    point_ids = sorted({pid for _, pid in groups})
    missing = [pid for pid in point_ids if not rec.exists_point3D(pid)]
    if missing:
        raise ValueError(f"2-D points refer to 3-D points {missing[:5]} that do not exist")
    row = {pid: j for j, pid in enumerate(point_ids)}
    points = np.array([np.asarray(rec.points3D[pid].xyz, dtype=np.float64).reshape(3)
                       for pid in point_ids])
    rows: List[Tuple[int, int, float, float]] = []
    merged: List[Tuple[int, int, List[int]]] = []
    for (k, pid), items in groups.items():
        if len(items) > 1:
            if duplicates == "error":
                raise ValueError(
                    f"image {image_ids[k]} observes 3-D point {pid} with several 2-D points "
                    f"{[i for i, _ in items]}; pass duplicates='keep', 'mean' or 'first'")
            merged.append((image_ids[k], pid, [i for i, _ in items]))
        if duplicates == "keep":
            rows.extend((k, row[pid], xy[0], xy[1]) for _, xy in items)
            continue
        xy = items[0][1] if duplicates == "first" else np.mean([xy for _, xy in items], axis=0)
        rows.append((k, row[pid], xy[0], xy[1]))
    obs = np.array(rows, dtype=np.float64).reshape(-1, 4)
    if merged and duplicates != "keep":
        import warnings
        extra = sum(len(i) - 1 for _, _, i in merged)
        how = "the mean" if duplicates == "mean" else "the first"
        warnings.warn(f"{len(merged)} (image, 3-D point) pairs have several 2-D points "
                      f"({extra} extra observations); kept {how} of each", UserWarning,
                      stacklevel=2)

    cam_of = obs[:, 0].astype(np.intp)
    d = points[obs[:, 1].astype(np.intp)] - cameras[cam_of, 3:6]
    depth = np.einsum("ni,ni->n", d, cameras[cam_of, 6:].reshape(-1, 3, 3)[:, :, 2])
    bad = np.flatnonzero(depth <= 0)
    if bad.size:
        i = int(bad[0])
        raise ValueError(f"3-D point {point_ids[int(obs[i, 1])]} is behind image "
                         f"{image_ids[cam_of[i]]}, which observes it (depth {depth[i]:.3g})")

    counts: Dict[int, int] = {}
    for cid in camera_ids:
        counts[cid] = counts.get(cid, 0) + 1
    shared = sorted(cid for cid, n in counts.items() if n > 1)
    fixed = None
    if shared:
        fixed = np.zeros((len(image_ids), 9), dtype=bool)
        fixed[[k for k, cid in enumerate(camera_ids) if cid in shared], :3] = True

    problem = Problem(cameras, points, obs, camera_model="kanatani", fixed_cameras=fixed)
    return problem, ColmapMapping(image_ids, point_ids, camera_ids, shared, models, merged)


def update_reconstruction(rec: Any, result_problem: Any, mapping: ColmapMapping) -> None:
    """Writes a refined lieba problem back into `rec`, in place.

    result_problem : the Problem (or the Result of `lieba.solve`) solved from
        ``problem_from_reconstruction(rec)``; mapping : its ColmapMapping.

    Sets each registered image's pose (through its frame:
    ``frame.set_cam_from_world``), each camera's params (SIMPLE_PINHOLE
    [f, cx, cy], PINHOLE [f, f, cx, cy]) and each observed 3-D point's xyz,
    then recomputes the points' reprojection errors
    (``rec.update_point_3d_errors()``). Raises ValueError if the problem does
    not match the mapping, or if the images sharing a COLMAP camera came back
    with different intrinsics (they cannot, unless the problem's fixed mask
    was changed).
    """
    problem = result_problem.problem if isinstance(result_problem, Result) else result_problem
    if problem.camera_model != "kanatani":
        raise ValueError(f"camera model {problem.camera_model!r}: expected 'kanatani'")
    cams = np.asarray(problem.cameras)
    pts = np.asarray(problem.points)
    if len(cams) != len(mapping.image_ids) or len(pts) != len(mapping.point3D_ids):
        raise ValueError(
            f"the problem has {len(cams)} cameras and {len(pts)} points; the mapping has "
            f"{len(mapping.image_ids)} images and {len(mapping.point3D_ids)} points")

    params: Dict[int, np.ndarray] = {}
    for k, cid in enumerate(mapping.camera_ids):
        fcc = cams[k, :3]
        if cid in params:
            if not np.array_equal(params[cid], fcc):
                raise ValueError(
                    f"camera {cid} is shared by several images, which came back with "
                    f"different (f, cx, cy): {params[cid].tolist()} and {fcc.tolist()}; "
                    "keep their f, u0, v0 fixed")
        else:
            params[cid] = fcc.copy()

    import pycolmap  # only needed here, to build the poses

    for cid, (f, cx, cy) in params.items():
        camera = rec.cameras[cid]
        name = _model_name(camera)
        if name == "SIMPLE_PINHOLE":
            camera.params = [f, cx, cy]
        elif name == "PINHOLE":
            camera.params = [f, f, cx, cy]
        else:
            raise ValueError(f"camera {cid}: camera model {name} is not supported")
    for k, iid in enumerate(mapping.image_ids):
        image = rec.images[iid]
        r = cams[k, 6:].reshape(3, 3)
        r_cw = r.T
        t_cw = -r_cw @ cams[k, 3:6]
        pose = pycolmap.Rigid3d(pycolmap.Rotation3d(r_cw), t_cw)
        rec.frames[image.frame_id].set_cam_from_world(int(image.camera_id), pose)
    for j, pid in enumerate(mapping.point3D_ids):
        rec.points3D[pid].xyz = pts[j]
    rec.update_point_3d_errors()


def incremental_mapping(database_path: Any, image_path: Any, output_path: Any,
                        options: Any = None, input_path: Any = "", *args: Any,
                        **kwargs: Any) -> Dict[int, Any]:
    """``pycolmap.incremental_mapping`` with lieba doing the global bundle
    adjustments: the same arguments and result. See
    :func:`lieba.mapping.incremental_mapping` and docs/mapping.md."""
    from .mapping import incremental_mapping as _incremental_mapping
    return _incremental_mapping(database_path, image_path, output_path, options, input_path,
                                *args, **kwargs)


__all__.append("incremental_mapping")
