"""COLMAP's incremental mapper with lieba as its global bundle adjuster.

``incremental_mapping`` takes pycolmap 4.2's arguments and gives its result::

    import pycolmap, lieba.colmap
    # models = pycolmap.incremental_mapping("database.db", "images", "sparse")
    models = lieba.colmap.incremental_mapping("database.db", "images", "sparse")
    # {0: pycolmap.Reconstruction, ...}, each written to sparse/0, sparse/1, ...

It runs COLMAP's ``IncrementalPipeline`` (controllers/incremental_pipeline.cc,
COLMAP 4.2) step by step through pycolmap's ``IncrementalMapper``: the same
initial-pair search and its relaxations, the same image registration
(structure-based, then structure-less as COLMAP's fallback), triangulation,
local refinement, the global-BA schedule (ba_global_frames_ratio /
_points_ratio / _frames_freq / _points_freq), IterativeGlobalRefinement
(complete and merge tracks, retriangulate, then up to
ba_global_max_refinements rounds of global BA, normalisation, track
completion and point filtering until fewer than
ba_global_max_refinement_change of the observations change), frame
filtering, the multiple-models loop, min_model_size and the discard rules.
Every global bundle adjustment — the initial pair's and those of the
iterative global refinement — is lieba's (its COLMAP-model solve, as in
``lieba.colmap.bundle_adjustment``, through a scratch model in /dev/shm
without the keypoints that have no 3-D point) set up as COLMAP's ``IncrementalMapper::AdjustGlobalBundle`` sets up Ceres:
observations behind their camera deleted first, every registered image, the
gauge TWO_CAMS_FROM_WORLD, constant cameras and (with fix_existing_frames)
constant existing images, and the solver options of
``options.get_global_bundle_adjustment()`` (what is refined, iterations,
threads, loss). The local bundle adjustments stay COLMAP's
(``IncrementalMapper.iterative_local_refinement``); docs/mapping.md says why,
with the measurements, and lists what pycolmap does not expose.

``bundle_adjuster="colmap"`` runs the same re-implementation with
pycolmap's ``IncrementalMapper.adjust_global_bundle`` instead (for a like-for-like
comparison and to time COLMAP's own global BA); ``stats`` (a dict) is filled
with the time of every bundle adjustment.

Command line (``lieba map`` runs exactly this)::

    python -m lieba.mapping DATABASE --images DIR --output DIR [--input DIR]
        [--threads N] [--quiet] [--bundle-adjuster lieba|colmap]
        [--min-model-size N] [--no-multiple-models] [--max-num-models N]
        [--ba-global-max-num-iterations N] [--ba-global-max-refinements N]
        [--ba-local-max-num-iterations N] [--init-min-num-inliers N]
        [--abs-pose-min-num-inliers N] [--no-refine-focal-length]
        [--no-refine-extra-params] [--refine-principal-point]
        [--no-extract-colors] [--random-seed N] [--stats FILE]

DATABASE is a COLMAP database with features and matches; the models are
written to DIR/0, DIR/1, ... (COLMAP's binary format). --threads N: 2 means
2 threads for COLMAP's steps and lieba's solves (default: all cores).
--quiet prints nothing but errors (COLMAP's own log is silenced too).
--stats FILE writes the timings (JSON). Exit status: 0 when at least one
model was reconstructed and written; 1 when the mapper reconstructed
nothing; 2 for an invocation that cannot run (bad arguments, DATABASE
missing or not a COLMAP database, pycolmap not installed: ``pip install
pycolmap==4.2.1``); 130 after Ctrl-C, the models reconstructed so far
written.
"""

from __future__ import annotations

import argparse
import copy
import json
import os
import sys
import time
from typing import Any, Callable, Dict, List, Optional

__all__ = ["incremental_mapping", "main", "MappingError"]

#: pycolmap version this module was written against and tested with.
PYCOLMAP_VERSION = "4.2.1"


class MappingError(RuntimeError):
    """The mapping cannot start: pycolmap missing, database missing or
    unreadable, or an option lieba's bundle adjuster does not support."""


def _pycolmap() -> Any:
    try:
        import pycolmap
    except ImportError as exc:
        raise MappingError(
            f"pycolmap is not installed ({exc}); lieba's mapper runs COLMAP's through it: "
            f"pip install pycolmap=={PYCOLMAP_VERSION}") from None
    return pycolmap


def _open_database(pycolmap: Any, path: str) -> Any:
    if not os.path.exists(path):
        raise MappingError(f"database {path} does not exist")
    if not os.path.isfile(path):
        raise MappingError(f"database {path} is not a file")
    try:
        with open(path, "rb") as f:
            head = f.read(16)
    except OSError as exc:
        raise MappingError(f"database {path} cannot be read: {exc.strerror}") from None
    if head != b"SQLite format 3\x00":
        raise MappingError(f"database {path} is not a COLMAP database (not an SQLite file)")
    try:
        database = pycolmap.Database.open(path)
        database.num_images()  # the tables must be readable
    except Exception as exc:  # pycolmap raises its own types
        raise MappingError(f"database {path} cannot be read as a COLMAP database: {exc}") from None
    return database


def _strip_unobserved_points2D(directory: str) -> None:
    """Rewrites the binary model in ``directory`` without the 2-D points
    that have no 3-D point (the keypoints COLMAP keeps in every image,
    typically 3 to 10 times the observations), renumbering the tracks in
    points3D.bin to match. The bundle adjustment sees the same problem;
    lieba reads and writes a model a fraction of the size (a 300-image
    model with 12 050 keypoints per image: 89 MB -> 4 MB). The ids of
    images, cameras, frames and points are unchanged, which is all that the
    solution is copied back by."""
    import struct

    import numpy as np

    point2d = np.dtype([("x", "<f8"), ("y", "<f8"), ("id", "<i8")])
    element = np.dtype([("image", "<u4"), ("index", "<u4")])
    path = os.path.join(directory, "images.bin")
    with open(path, "rb") as f:
        buf = f.read()
    (num_images,) = struct.unpack_from("<Q", buf, 0)
    off = 8
    out = [buf[:8]]
    remaps: Dict[int, Any] = {}
    for _ in range(num_images):
        (image_id,) = struct.unpack_from("<I", buf, off)
        name_end = buf.index(b"\0", off + 64)  # id, qvec, tvec, camera id, name
        (num,) = struct.unpack_from("<Q", buf, name_end + 1)
        start = name_end + 9
        points = np.frombuffer(buf, dtype=point2d, count=num, offset=start)
        keep = points["id"] != -1
        remaps[image_id] = np.where(keep, np.cumsum(keep) - 1, -1)
        out.append(buf[off:name_end + 1])
        out.append(struct.pack("<Q", int(keep.sum())))
        out.append(points[keep].tobytes())
        off = start + point2d.itemsize * num
    if off != len(buf):
        raise ValueError(f"{path}: {len(buf) - off} bytes after the last image")
    path3 = os.path.join(directory, "points3D.bin")
    with open(path3, "rb") as f:
        buf3 = f.read()
    (num_points,) = struct.unpack_from("<Q", buf3, 0)
    heads, spans, off = [], [], 8
    for _ in range(num_points):
        (length,) = struct.unpack_from("<Q", buf3, off + 43)  # id, xyz, rgb, error
        heads.append(buf3[off:off + 51])
        spans.append((off + 51, length))
        off += 51 + element.itemsize * length
    if off != len(buf3):
        raise ValueError(f"{path3}: {len(buf3) - off} bytes after the last point")
    ids = sorted(remaps)
    base = np.zeros(max(ids) + 1 if ids else 1, dtype=np.int64)
    total = 0
    for i in ids:
        base[i] = total
        total += len(remaps[i])
    table = np.concatenate([remaps[i] for i in ids]) if ids else np.zeros(0, dtype=np.int64)
    allel = np.frombuffer(b"".join(buf3[o:o + element.itemsize * n] for o, n in spans),
                          dtype=element).copy()
    new = table[base[allel["image"]] + allel["index"]]
    if (new < 0).any():
        raise ValueError(f"{path3}: a track element refers to a 2-D point without its 3-D point")
    allel["index"] = new
    raw = allel.tobytes()
    pieces = [buf3[:8]]
    pos = 0
    for head, (_, n) in zip(heads, spans):
        pieces.append(head)
        pieces.append(raw[pos:pos + element.itemsize * n])
        pos += element.itemsize * n
    with open(path, "wb") as f:
        f.write(b"".join(out))
    with open(path3, "wb") as f:
        f.write(b"".join(pieces))


class _Mapper:
    """One run of COLMAP's IncrementalPipeline (Run, Reconstruct,
    ReconstructSubModel, InitializeReconstruction) over pycolmap's building
    blocks, the global bundle adjustments done by ``bundle_adjuster``."""

    def __init__(self, pycolmap: Any, options: Any, database: Any, manager: Any, *,
                 bundle_adjuster: str, log: Callable[[str], None],
                 initial_image_pair_callback: Optional[Callable[[], None]],
                 next_image_callback: Optional[Callable[[], None]],
                 cancellation_token: Any, lieba_options: Dict[str, Any]) -> None:
        self.pc = pycolmap
        self.log = log
        self.bundle_adjuster = bundle_adjuster
        self.lieba_options = dict(lieba_options)
        self.initial_image_pair_callback = initial_image_pair_callback
        self.next_image_callback = next_image_callback
        self.cancellation_token = cancellation_token
        self.manager = manager
        self.start = time.perf_counter()
        log("Loading database")
        t = time.perf_counter()
        # The pipeline object builds the database cache exactly as COLMAP's
        # (min_num_matches, ignore_watermarks, image_names, load_all_images,
        # pose priors) and applies CustomizeIncrementalPipelineOptions
        # (min_model_size capped by the number of images) to ``options``.
        self.pipeline = pycolmap.IncrementalPipeline(options, database, manager)
        self.options = options
        self.cache = self.pipeline.database_cache
        log(f"Elapsed time: {(time.perf_counter() - t) / 60:.3f} [minutes]")
        self.interrupted = False
        self._scratch: Any = None
        self.stats: Dict[str, Any] = {
            "bundle_adjuster": bundle_adjuster, "global": [], "local": [],
            "global_seconds": 0.0, "local_seconds": 0.0}
        if bundle_adjuster == "lieba":
            self._check_lieba_supported()

    # -- stopping --------------------------------------------------------
    def stopped(self) -> bool:
        if self.interrupted:
            return True
        token = self.cancellation_token
        if token is not None and token.is_cancelled():
            return True
        limit = self.options.max_runtime_seconds
        return limit > 0 and time.perf_counter() - self.start > limit

    def _check_lieba_supported(self) -> None:
        mapper = self.options.get_mapper()
        problems = []
        if self.options.use_prior_position:
            problems.append("use_prior_position (COLMAP's pose-prior bundle adjuster)")
        if mapper.ba_global_ignore_redundant_points3D:
            problems.append("mapper.ba_global_ignore_redundant_points3D (a two-stage solve "
                            "that leaves points out)")
        ba = self.options.get_global_bundle_adjustment()
        if ba.constant_rig_from_world_rotation:
            problems.append("constant_rig_from_world_rotation")
        if ba.min_track_length > 0:
            problems.append("min_track_length > 0")
        if problems:
            raise MappingError(
                "lieba's global bundle adjustment does not support "
                + "; ".join(problems) + " (use bundle_adjuster='colmap')")

    # -- bundle adjustment -----------------------------------------------
    def adjust_global_bundle(self, mapper: Any, mapper_options: Any, ba_options: Any,
                             rec: Any, what: str) -> None:
        t = time.perf_counter()
        record: Dict[str, Any] = {"what": what, "images": rec.num_reg_images(),
                                  "points": rec.num_points3D()}
        if self.bundle_adjuster == "colmap":
            mapper.adjust_global_bundle(mapper_options, ba_options)
        else:
            record.update(self._lieba_global_bundle(mapper, mapper_options, ba_options, rec))
        seconds = time.perf_counter() - t
        record["seconds"] = seconds
        record["observations"] = rec.compute_num_observations()
        self.stats["global"].append(record)
        self.stats["global_seconds"] += seconds
        extra = ""
        if "iterations" in record:
            extra = f", {record['iterations']} iterations, RMS {record['final_rms_px']:.4f} px"
        self.log(f"=> Global bundle adjustment ({self.bundle_adjuster}): {record['images']} images, "
                 f"{record['points']} points, {record['observations']} observations, "
                 f"{seconds:.3f} s{extra}")

    def _lieba_global_bundle(self, mapper: Any, mapper_options: Any, ba_options: Any,
                             rec: Any) -> Dict[str, Any]:
        """COLMAP's IncrementalMapper::AdjustGlobalBundle with lieba solving."""
        mapper.observation_manager.filter_observations_with_negative_depth()
        solver = ba_options.ceres.solver_options
        # lieba has no gradient test; its relative-decrease rule at 1e-6
        # stands in for the Ceres gradient_tolerance (1.0) COLMAP's global
        # BA stops on (docs/mapping.md: at lieba's default 1e-10 the initial
        # pair's two-view BA wanders down the flat focal/distortion valley).
        tolerance = float(solver.function_tolerance) if solver.function_tolerance > 0 else 1e-6
        overrides: Dict[str, Any] = {"gauge": "two-cams-from-world",
                                     "function_tolerance": tolerance}
        # (Newer COLMAP sources solve small models with stricter tolerances
        # and twice the iterations; pycolmap 4.2.1's adjust_global_bundle
        # does not: with 3 allowed it runs 3 on a two-image model.)
        if mapper_options.fix_existing_frames:
            existing = set(int(f) for f in mapper.existing_frame_ids)
            constant = sorted(int(d.id) for fid in existing if rec.exists_frame(fid)
                              and rec.frame(fid).has_pose() for d in rec.frame(fid).image_ids)
            if constant:
                overrides["constant_images"] = constant
        if mapper_options.constant_cameras:
            overrides["constant_cameras"] = sorted(int(c) for c in mapper_options.constant_cameras)
        if mapper_options.constant_rigs:
            for rig_id in mapper_options.constant_rigs:
                if rec.exists_rig(rig_id) and rec.rig(rig_id).non_ref_sensors:
                    raise MappingError(
                        f"constant_rigs: rig {rig_id} has non-reference sensors, whose "
                        "sensor_from_rig lieba cannot hold per rig (use bundle_adjuster='colmap')")
        overrides.update(self.lieba_options)
        summary = self._bundle_adjustment(rec, ba_options, overrides)
        data = summary.to_dict()
        return {"iterations": data.get("iterations"),
                "final_rms_px": data.get("final_rms_px", float("nan")),
                "termination": (data.get("termination") or {}).get("reason"),
                "solver_seconds": (data.get("seconds") or {}).get("total")}

    def _bundle_adjustment(self, rec: Any, ba_options: Any, overrides: Dict[str, Any]) -> Any:
        """``lieba.colmap.bundle_adjustment(rec, ba_options, **overrides)``,
        its model files in a RAM-backed scratch directory (/dev/shm when
        there is one): lieba writes its output durably (fsync), which on a
        disk costs ~50 ms a call — more than the solve of most of the
        mapper's bundle adjustments."""
        import shutil
        import tempfile

        from . import Summary, _lieba
        from . import colmap as _colmap
        if self._scratch is None:
            shm = "/dev/shm"
            base = shm if os.path.isdir(shm) and os.access(shm, os.W_OK) else None
            self._scratch = tempfile.TemporaryDirectory(prefix="lieba-mapping-", dir=base)
        src = os.path.join(self._scratch.name, "in")
        dst = os.path.join(self._scratch.name, "out")
        settings = _colmap.options_from_pycolmap(ba_options)
        settings.update(overrides)
        for attempt in range(2):
            for d in (src, dst):
                shutil.rmtree(d, ignore_errors=True)
            try:
                os.makedirs(src)
                rec.write_binary(src)
                try:
                    _strip_unobserved_points2D(src)
                except ValueError:
                    pass  # a layout it does not know (checked before writing): the full model
                break
            except (OSError, ValueError):
                # e.g. /dev/shm full: the default temporary directory instead.
                self._scratch.cleanup()
                self._scratch = tempfile.TemporaryDirectory(prefix="lieba-mapping-")
                src = os.path.join(self._scratch.name, "in")
                dst = os.path.join(self._scratch.name, "out")
                if attempt:
                    raise
        # lieba.colmap.refine's call, keeping its stop reason: Ctrl-C during
        # the solve ends it with the best state reached (lieba's own signal
        # handling), which is copied back before the mapping stops too.
        summary_json, stop, notes = _lieba.solve_colmap(src, dst, settings, "colmap-bin", None)
        solved = self.pc.Reconstruction(dst)
        _colmap._copy_solution(solved, rec)
        for note in notes:
            text = note[0] if isinstance(note, (tuple, list)) else str(note)
            # Several keypoints of an image on one point are common in
            # COLMAP's models and lieba treats them as COLMAP does.
            if "several keypoints" not in text:
                self.log(f"   lieba: {text}")
        if stop == "keyboard_interrupt":
            raise KeyboardInterrupt
        return Summary(json.loads(summary_json))

    def close(self) -> None:
        if self._scratch is not None:
            self._scratch.cleanup()
            self._scratch = None

    def iterative_global_refinement(self, mapper: Any, mapper_options: Any, rec: Any) -> None:
        """IncrementalMapper::IterativeGlobalRefinement, then FilterFrames
        (incremental_pipeline.cc's IterativeGlobalRefinement)."""
        o = self.options
        self.log("Retriangulation and Global bundle adjustment")
        tri = o.get_triangulation()
        ba = o.get_global_bundle_adjustment()
        mapper.complete_and_merge_tracks(tri)
        mapper.retriangulate(tri)
        for _ in range(o.ba_global_max_refinements):
            num_observations = rec.compute_num_observations()
            self.adjust_global_bundle(mapper, mapper_options, ba, rec, "refinement")
            if not o.use_prior_position:
                rec.normalize()
            changed = mapper.complete_and_merge_tracks(tri) + mapper.filter_points(mapper_options)
            ratio = 0.0 if num_observations == 0 else changed / num_observations
            if ratio < o.ba_global_max_refinement_change:
                break
        mapper.filter_frames(mapper_options)

    def iterative_local_refinement(self, mapper: Any, mapper_options: Any, image_id: int) -> None:
        o = self.options
        t = time.perf_counter()
        mapper.iterative_local_refinement(
            o.ba_local_max_refinements, o.ba_local_max_refinement_change, mapper_options,
            o.get_local_bundle_adjustment(), o.get_triangulation(), image_id)
        seconds = time.perf_counter() - t
        self.stats["local"].append(seconds)
        self.stats["local_seconds"] += seconds

    # -- the pipeline ----------------------------------------------------
    def initialize_reconstruction(self, mapper: Any, mapper_options: Any, rec: Any) -> Any:
        S = self.pc.IncrementalPipelineStatus
        o = self.options
        if not o.is_initial_pair_provided():
            self.log("Finding good initial image pair")
            found = mapper.find_initial_image_pair(mapper_options, o.init_image_id1, o.init_image_id2)
            if found is None:
                self.log("=> No good initial image pair found.")
                return S.NO_INITIAL_PAIR
            (image_id1, image_id2), cam2_from_cam1 = found
        else:
            image_id1, image_id2 = o.init_image_id1, o.init_image_id2
            if not (rec.exists_image(image_id1) and rec.exists_image(image_id2)):
                self.log(f"=> Initial image pair #{image_id1} and #{image_id2} does not exist.")
                return S.NO_INITIAL_PAIR
            cam2_from_cam1 = mapper.estimate_initial_two_view_geometry(
                mapper_options, image_id1, image_id2)
            if cam2_from_cam1 is None:
                self.log("=> Provided pair is unsuitable for initialization.")
                return S.BAD_INITIAL_PAIR
        self.log(f"Registering initial image pair #{image_id1} and #{image_id2}")
        mapper.register_initial_image_pair(mapper_options, image_id1, image_id2, cam2_from_cam1)
        tri = o.get_triangulation()
        tri.min_angle = mapper_options.init_min_tri_angle
        for image_id in (image_id1, image_id2):
            for data_id in rec.image(image_id).frame.image_ids:
                mapper.triangulate_image(tri, data_id.id)
        if rec.num_points3D() == 0:
            return S.BAD_INITIAL_PAIR
        self.log("Global bundle adjustment")
        self.adjust_global_bundle(mapper, mapper_options, o.get_global_bundle_adjustment(), rec,
                                  "initial")
        rec.normalize()
        mapper.filter_points(mapper_options)
        mapper.filter_frames(mapper_options)
        if rec.num_reg_frames() == 0 or rec.num_points3D() == 0:
            return S.BAD_INITIAL_PAIR
        if rec.num_points3D() < mapper_options.abs_pose_min_num_inliers:
            return S.BAD_INITIAL_PAIR
        if o.extract_colors:
            for image_id in (image_id1, image_id2):
                for data_id in rec.image(image_id).frame.image_ids:
                    self._extract_colors(rec, data_id.id)
        return S.SUCCESS

    def _extract_colors(self, rec: Any, image_id: int) -> None:
        if not rec.extract_colors_for_image(image_id, self.options.image_path):
            self.log(f"Could not read image {rec.image(image_id).name} at path "
                     f"{self.options.image_path}.")

    def _check_run_global_refinement(self, rec: Any, prev_frames: int, prev_points: int) -> bool:
        o = self.options
        frames, points = rec.num_reg_frames(), rec.num_points3D()
        return (frames >= o.ba_global_frames_ratio * prev_frames
                or frames >= o.ba_global_frames_freq + prev_frames
                or points >= o.ba_global_points_ratio * prev_points
                or points >= o.ba_global_points_freq + prev_points)

    def _unknown_sensor_from_rig(self, rec: Any) -> bool:
        rigs = {}
        for image in rec.images.values():
            rig = image.frame.rig
            rigs[rig.rig_id] = rig
        for rig in rigs.values():
            for sensor_id, pose in rig.non_ref_sensors.items():
                if sensor_id.type == self.pc.SensorType.CAMERA and pose is None:
                    return True
        return False

    def reconstruct_sub_model(self, mapper: Any, mapper_options: Any, rec: Any) -> Any:
        S = self.pc.IncrementalPipelineStatus
        o = self.options
        mapper.begin_reconstruction(rec)
        try:
            if self._unknown_sensor_from_rig(rec):
                return S.UNKNOWN_SENSOR_FROM_RIG
            if rec.num_reg_frames() == 0:
                status = self.initialize_reconstruction(mapper, mapper_options, rec)
                if status != S.SUCCESS:
                    return status
            if self.initial_image_pair_callback is not None:
                self.initial_image_pair_callback()

            snapshot_prev_frames = rec.num_reg_frames()
            ba_prev_frames = rec.num_reg_frames()
            ba_prev_points = rec.num_points3D()
            if o.structure_less_registration_only:
                structure_less_flags = [True]
            elif o.structure_less_registration_fallback:
                structure_less_flags = [False, True]
            else:
                structure_less_flags = [False]
            obs = mapper.observation_manager

            reg_next_success = prev_reg_next_success = True
            while True:
                if self.stopped():
                    break
                prev_reg_next_success = reg_next_success
                reg_next_success = False
                next_image_id = None
                for structure_less in structure_less_flags:
                    next_images = mapper.find_next_images(mapper_options, structure_less)
                    for reg_trial, next_image_id in enumerate(next_images):
                        self.log(f"Registering image #{next_image_id} "
                                 f"(num_reg_frames={rec.num_reg_frames()})")
                        if structure_less:
                            self.log(f"=> Image sees {obs.num_visible_correspondences(next_image_id)}"
                                     f" / {obs.num_correspondences(next_image_id)} correspondences"
                                     " (structure-less)")
                            reg_next_success = mapper.register_next_structure_less_image(
                                mapper_options, next_image_id)
                        else:
                            self.log(f"=> Image sees {obs.num_visible_points3D(next_image_id)} / "
                                     f"{obs.num_observations(next_image_id)} points")
                            reg_next_success = mapper.register_next_image(mapper_options, next_image_id)
                        if reg_next_success:
                            break
                        self.log("=> Could not register, trying another image.")
                        # If the initial model fails to continue for some
                        # time, abort and try a different initial pair.
                        if reg_trial >= 30 and rec.num_reg_images() < o.min_model_size:
                            break
                    if reg_next_success:
                        break

                if reg_next_success:
                    frame_image_ids = [d.id for d in rec.image(next_image_id).frame.image_ids]
                    tri = o.get_triangulation()
                    for image_id in frame_image_ids:
                        mapper.triangulate_image(tri, image_id)
                    self.iterative_local_refinement(mapper, mapper_options, next_image_id)
                    if self._check_run_global_refinement(rec, ba_prev_frames, ba_prev_points):
                        self.iterative_global_refinement(mapper, mapper_options, rec)
                        ba_prev_points = rec.num_points3D()
                        ba_prev_frames = rec.num_reg_frames()
                    if o.extract_colors:
                        for image_id in frame_image_ids:
                            self._extract_colors(rec, image_id)
                    if (o.snapshot_frames_freq > 0
                            and rec.num_reg_frames() >= o.snapshot_frames_freq + snapshot_prev_frames):
                        snapshot_prev_frames = rec.num_reg_frames()
                        self._write_snapshot(rec)
                    if self.next_image_callback is not None:
                        self.next_image_callback()

                if mapper.num_shared_reg_images() >= o.max_model_overlap:
                    break
                # If no image could be registered, try a single final global
                # iterative bundle adjustment and try again to register one
                # image. If this fails once, then exit the incremental mapping.
                if not reg_next_success and prev_reg_next_success:
                    self.iterative_global_refinement(mapper, mapper_options, rec)
                if not (reg_next_success or prev_reg_next_success):
                    break

            if self.stopped():
                return S.INTERRUPTED
            # Only run the final global BA if the last incremental BA was not global.
            if (rec.num_reg_frames() > 0 and rec.num_reg_frames() != ba_prev_frames
                    and rec.num_points3D() != ba_prev_points):
                self.iterative_global_refinement(mapper, mapper_options, rec)
            return S.SUCCESS
        except KeyboardInterrupt:
            self.interrupted = True
            self.log("=> Interrupted (Ctrl-C): keeping the reconstruction so far")
            return S.INTERRUPTED

    def _write_snapshot(self, rec: Any) -> None:
        path = os.path.join(self.options.snapshot_path, f"{int(time.time() * 1000):010d}")
        self.log("Creating snapshot")
        os.makedirs(path, exist_ok=True)
        rec.write(path)

    def reconstruct(self, mapper: Any, mapper_options: Any, continue_reconstruction: bool) -> bool:
        """COLMAP's Reconstruct; True for STOP, False for CONTINUE."""
        S = self.pc.IncrementalPipelineStatus
        o = self.options
        for num_trials in range(o.init_num_trials):
            if self.stopped():
                return True
            idx = self.manager.add() if (not continue_reconstruction or num_trials > 0) else 0
            rec = self.manager.get(idx)
            status = self.reconstruct_sub_model(mapper, mapper_options, rec)
            if status == S.INTERRUPTED:
                rec.update_point_3d_errors()
                self.log("Keeping reconstruction due to interrupt")
                mapper.end_reconstruction(False)
                self.pc.align_reconstruction_to_orig_rig_scales(self.cache.rigs, rec)
                return True
            if status == S.UNKNOWN_SENSOR_FROM_RIG:
                self.log("Discarding reconstruction due to unknown sensor_from_rig poses: "
                         "configure the rigs' poses, or reconstruct without rigs first")
                mapper.end_reconstruction(True)
                self.manager.delete(idx)
                return True
            if status == S.BAD_INITIAL_PAIR:
                self.log("Discarding reconstruction due to bad initial pair")
                mapper.end_reconstruction(True)
                self.manager.delete(idx)
                continue
            if status == S.NO_INITIAL_PAIR:
                self.log("Discarding reconstruction due to no initial pair")
                mapper.end_reconstruction(True)
                self.manager.delete(idx)
                return False
            # SUCCESS
            num_reg_images = rec.num_reg_images()
            total_num_reg_images = mapper.num_total_reg_images()
            if ((o.multiple_models and self.manager.size() > 1
                 and num_reg_images < o.min_model_size) or num_reg_images == 0):
                self.log("Discarding reconstruction due to insufficient size")
                mapper.end_reconstruction(True)
                self.manager.delete(idx)
            else:
                rec.update_point_3d_errors()
                self.log(f"Keeping successful reconstruction ({num_reg_images} images, "
                         f"{rec.num_points3D()} points)")
                mapper.end_reconstruction(False)
                self.pc.align_reconstruction_to_orig_rig_scales(self.cache.rigs, rec)
            if (not o.multiple_models or self.manager.size() >= o.max_num_models
                    or total_num_reg_images >= self.cache.num_images() - 1):
                return True
        return False

    def run(self) -> None:
        if self.cache.num_images() == 0:
            self.log("No images with matches")
            return
        if self.options.use_prior_position and self.cache.num_pose_priors() == 0:
            self.log("No pose priors")
            return
        if self.manager.size() > 1:
            raise MappingError("can only continue from a single reconstruction, "
                               f"but {self.manager.size()} are given")
        continue_reconstruction = self.manager.size() > 0
        num_images = self.cache.num_images()
        mapper_options = self.options.get_mapper()
        mapper = self.pc.IncrementalMapper(self.cache)
        if self.reconstruct(mapper, mapper_options, continue_reconstruction):
            return
        for _ in range(2):
            if mapper.num_total_reg_images() == num_images or self.stopped():
                break
            self.log("=> Relaxing the initialization constraints.")
            mapper_options.init_min_num_inliers = int(mapper_options.init_min_num_inliers / 2)
            mapper.reset_initialization_stats()
            if self.reconstruct(mapper, mapper_options, False):
                break
            if mapper.num_total_reg_images() == num_images or self.stopped():
                break
            self.log("=> Relaxing the initialization constraints.")
            mapper_options.init_min_tri_angle /= 2
            mapper.reset_initialization_stats()
            if self.reconstruct(mapper, mapper_options, False):
                break


def incremental_mapping(database_path: Any, image_path: Any, output_path: Any,
                        options: Any = None, input_path: Any = "",
                        initial_image_pair_callback: Optional[Callable[[], None]] = None,
                        next_image_callback: Optional[Callable[[], None]] = None,
                        cancellation_token: Any = None, *,
                        bundle_adjuster: str = "lieba", quiet: bool = False,
                        stats: Optional[Dict[str, Any]] = None,
                        lieba_options: Optional[Dict[str, Any]] = None) -> Dict[int, Any]:
    """``pycolmap.incremental_mapping`` with lieba's global bundle
    adjustments: the same arguments, the same result (a dict index ->
    ``pycolmap.Reconstruction``, each written to ``output_path/index``).

    options : a ``pycolmap.IncrementalPipelineOptions`` (copied; None for its
        defaults), its BA options honoured. input_path : a model to continue.
    bundle_adjuster : "lieba" (default) or "colmap" (pycolmap's global BA
        through the same re-implementation, for comparisons).
    quiet : no progress lines and COLMAP's log at warnings only.
    stats : a dict filled with the run's timings: ``total_seconds``,
        ``global_seconds`` and ``local_seconds`` (time in global and local
        bundle adjustment), ``global`` (one record per global BA: images,
        points, observations, seconds, …), ``local`` (seconds per local
        refinement), ``interrupted``.
    lieba_options : lieba's solve options for its global BAs (e.g.
        ``{"function_tolerance": 1e-6}``), over those from ``options``.

    Ctrl-C ends the mapping as COLMAP's cancellation does: the
    reconstruction so far is kept, written, and returned (``stats
    ["interrupted"]`` is True; the command line exits with 130).
    Raises MappingError (pycolmap missing, database missing or unreadable,
    an option lieba does not support).
    """
    if bundle_adjuster not in ("lieba", "colmap"):
        raise ValueError(f"bundle_adjuster {bundle_adjuster!r}: expected 'lieba' or 'colmap'")
    pycolmap = _pycolmap()
    database_path, image_path, output_path = (os.fspath(p) for p in
                                              (database_path, image_path, output_path))
    options = pycolmap.IncrementalPipelineOptions() if options is None else copy.deepcopy(options)
    options.image_path = image_path
    database = _open_database(pycolmap, database_path)

    def log(line: str) -> None:
        if not quiet:
            print(line, flush=True)

    saved_level = pycolmap.logging.minloglevel
    if quiet:
        pycolmap.logging.minloglevel = 1  # warnings and errors
    t0 = time.perf_counter()
    try:
        manager = pycolmap.ReconstructionManager()
        if input_path:
            manager.read(os.fspath(input_path))
        run = _Mapper(pycolmap, options, database, manager, bundle_adjuster=bundle_adjuster,
                      log=log, initial_image_pair_callback=initial_image_pair_callback,
                      next_image_callback=next_image_callback,
                      cancellation_token=cancellation_token, lieba_options=lieba_options or {})
        try:
            run.run()
        except KeyboardInterrupt:
            run.interrupted = True
            log("=> Interrupted (Ctrl-C)")
        finally:
            run.close()
        os.makedirs(output_path, exist_ok=True)
        manager.write(output_path)
        total = time.perf_counter() - t0
        log(f"Elapsed time: {total / 60:.3f} [minutes]; bundle adjustment: global "
            f"{run.stats['global_seconds']:.2f} s ({len(run.stats['global'])}), local "
            f"{run.stats['local_seconds']:.2f} s ({len(run.stats['local'])})")
        if stats is not None:
            stats.clear()
            stats.update(run.stats)
            stats["total_seconds"] = total
            stats["interrupted"] = run.interrupted
        return {i: manager.get(i) for i in range(manager.size())}
    finally:
        pycolmap.logging.minloglevel = saved_level
        database.close()


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        # `lieba map` (the CLI) runs this module under that name.
        prog="lieba map" if sys.argv[0] == "lieba map" else "python -m lieba.mapping",
        description="COLMAP's incremental mapper (through pycolmap) with lieba's global bundle "
                    "adjustment; writes the models to OUTPUT/0, OUTPUT/1, ...")
    p.add_argument("database", metavar="DATABASE", help="COLMAP database with features and matches")
    p.add_argument("--images", required=True, metavar="DIR", help="the images (for the colours)")
    p.add_argument("--output", required=True, metavar="DIR", help="where the models are written")
    p.add_argument("--input", metavar="DIR", default="", help="a model to continue from")
    p.add_argument("--threads", type=int, default=-1, metavar="N",
                   help="threads for COLMAP's steps and lieba's solves (default: all cores)")
    p.add_argument("--quiet", action="store_true", help="print nothing but errors")
    p.add_argument("--bundle-adjuster", choices=("lieba", "colmap"), default="lieba",
                   help="who does the global bundle adjustments (default lieba)")
    p.add_argument("--min-model-size", type=int, metavar="N")
    p.add_argument("--no-multiple-models", action="store_true")
    p.add_argument("--max-num-models", type=int, metavar="N")
    p.add_argument("--ba-global-max-num-iterations", type=int, metavar="N")
    p.add_argument("--ba-global-max-refinements", type=int, metavar="N")
    p.add_argument("--ba-local-max-num-iterations", type=int, metavar="N")
    p.add_argument("--init-min-num-inliers", type=int, metavar="N")
    p.add_argument("--abs-pose-min-num-inliers", type=int, metavar="N")
    p.add_argument("--no-refine-focal-length", action="store_true")
    p.add_argument("--no-refine-extra-params", action="store_true")
    p.add_argument("--refine-principal-point", action="store_true")
    p.add_argument("--no-extract-colors", action="store_true")
    p.add_argument("--random-seed", type=int, metavar="N")
    p.add_argument("--stats", metavar="FILE", help="write the timings as JSON")
    return p


def _options_from_args(pycolmap: Any, a: argparse.Namespace) -> Any:
    o = pycolmap.IncrementalPipelineOptions()
    o.num_threads = a.threads
    if a.min_model_size is not None:
        o.min_model_size = a.min_model_size
    if a.no_multiple_models:
        o.multiple_models = False
    if a.max_num_models is not None:
        o.max_num_models = a.max_num_models
    if a.ba_global_max_num_iterations is not None:
        o.ba_global_max_num_iterations = a.ba_global_max_num_iterations
    if a.ba_global_max_refinements is not None:
        o.ba_global_max_refinements = a.ba_global_max_refinements
    if a.ba_local_max_num_iterations is not None:
        o.ba_local_max_num_iterations = a.ba_local_max_num_iterations
    if a.init_min_num_inliers is not None:
        o.mapper.init_min_num_inliers = a.init_min_num_inliers
    if a.abs_pose_min_num_inliers is not None:
        o.mapper.abs_pose_min_num_inliers = a.abs_pose_min_num_inliers
    if a.no_refine_focal_length:
        o.ba_refine_focal_length = False
    if a.no_refine_extra_params:
        o.ba_refine_extra_params = False
    if a.refine_principal_point:
        o.ba_refine_principal_point = True
    if a.no_extract_colors:
        o.extract_colors = False
    if a.random_seed is not None:
        o.random_seed = a.random_seed
    if not o.check():
        raise MappingError("the options do not pass COLMAP's checks (see its log)")
    return o


def main(argv: Optional[List[str]] = None) -> int:
    a = _parser().parse_args(argv)
    prog = "lieba.mapping"
    try:
        pycolmap = _pycolmap()
        options = _options_from_args(pycolmap, a)
        stats: Dict[str, Any] = {}
        models = incremental_mapping(a.database, a.images, a.output, options, a.input,
                                     bundle_adjuster=a.bundle_adjuster, quiet=a.quiet, stats=stats)
    except MappingError as exc:
        print(f"{prog}: error: {exc}", file=sys.stderr)
        return 2
    if a.stats:
        stats["models"] = {str(i): {"images": r.num_reg_images(), "points": r.num_points3D()}
                           for i, r in models.items()}
        with open(a.stats, "w") as f:
            json.dump(stats, f, indent=1)
    if stats.get("interrupted"):
        print(f"{prog}: interrupted; {len(models)} model(s) written to {a.output}", file=sys.stderr)
        return 130
    if not models:
        print(f"{prog}: no model was reconstructed", file=sys.stderr)
        return 1
    if not a.quiet:
        for i, r in models.items():
            print(f"model {i}: {r.num_reg_images()} images, {r.num_points3D()} points, "
                  f"mean reprojection error {r.compute_mean_reprojection_error():.4f} px, "
                  f"written to {os.path.join(a.output, str(i))}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
