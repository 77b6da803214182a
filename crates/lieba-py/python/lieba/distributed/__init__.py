"""Exact distributed Levenberg-Marquardt on a Ray cluster.

The points, and with them almost all of the memory and the work, are split
into shards; each shard is a Ray actor holding its part in lieba's Rust
core. Per LM trial every shard evaluates its residuals, eliminates its
points and returns its part of the reduced camera system (the blocks of the
cameras and camera pairs its points see); the driver, this process, sums
the parts, solves for the camera step with the single-machine code and
sends it back; the shards back-substitute their point steps. The
accept/reject decisions, the damping and the stop are those of
``lieba.solve``; only the order of the sums over the points differs, so the
iteration count and the stop are the same and the final cost agrees to
about 1e-12 relative (docs/distributed.md).

Example::

    import lieba.distributed
    result = lieba.distributed.solve("problem-49-7776-pre.txt", shards=4,
                                     output="refined.bal", threads=1)
    print(result.summary.final_cost_px2, result.stats["communication_seconds"])

``address=None`` starts a Ray on this machine; ``"auto"`` joins the
cluster this machine is part of (``ray start --head`` on one machine,
``ray start --address HEAD:6379`` on the others), ``"ray://HOST:10001"``
one through Ray Client. Every shard reads its part of a BAL file itself,
so the path must be the same on every machine (a shared file system).

Ray is an optional dependency: ``pip install lieba[ray]``.
"""

from __future__ import annotations

import json
import os
import resource
import struct
import tempfile
import time
import warnings
from dataclasses import dataclass, field
from typing import Any, Callable, Dict, List, Optional, Union

import numpy as np

from .. import _lieba, Problem, Summary, _warn

__all__ = ["solve", "DistributedResult"]

_OPS = {name: code for name, (code, _) in _lieba._DISTRIBUTED_OPS.items()}
_CHANGES_STATE = {code for code, changes in _lieba._DISTRIBUTED_OPS.values() if changes}
_STATE_REQUEST = struct.pack("<d", _OPS["State"])
_SET_STATE = struct.pack("<d", _OPS["SetState"])
#: Requests at least this long go through Ray's object store once, not once per shard.
_PUT_BYTES = 100_000
#: How often one shard may be restarted in a solve before the solve gives up.
MAX_RESTARTS = 3


def _ray():
    try:
        import ray
    except ImportError:
        raise ImportError(
            "lieba.distributed needs Ray: pip install 'lieba[ray]' (or pip install ray)") from None
    return ray


def _get(ray, refs):
    """`ray.get`, raising a shard's own error (OSError, ValueError naming the
    file and line) rather than Ray's wrapper of it."""
    try:
        return ray.get(refs)
    except ray.exceptions.RayTaskError as e:
        cause = getattr(e, "cause", None)
        if isinstance(cause, Exception):
            raise cause from None
        raise


def _peak_rss_bytes() -> int:
    # ru_maxrss is in KiB on Linux.
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024


class ShardActor:
    """One shard, as a Ray actor (``ray.remote(ShardActor)``): it reads its
    part itself (``kind`` "path": `source` is a BAL file or a COLMAP
    model's directory; "part": `source` is the camera model and `part` the
    bytes of `_lieba.split`)."""

    def __init__(self, kind: str, source: str, part: Optional[bytes], index: int, count: int,
                 options: Dict[str, Any]) -> None:
        # A failure to read the part is raised by `warnings()`, the first
        # call, as itself (Ray raises a task's error as an instance of its
        # type; a constructor's would be a bare ActorDiedError).
        self.error: Optional[BaseException] = None
        try:
            if kind == "path":
                self.shard = _lieba._Shard.from_path(source, index, count, options)
            else:
                self.shard = _lieba._Shard.from_part(source, part, options)
        except Exception as e:  # noqa: BLE001 - raised again by warnings()
            self.error = e
        self.busy = 0.0

    def handle(self, request: bytes):
        t = time.perf_counter()
        reply = self.shard.handle(request)
        dt = time.perf_counter() - t
        self.busy += dt
        return dt, reply

    def set_state(self, state) -> None:
        """Back to a checkpoint: `state` is the (seconds, reply) of a State request."""
        reply = state[1]
        self._check(self.shard.handle(_SET_STATE + reply[8:]))

    def replay(self, request: bytes) -> None:
        self._check(self.shard.handle(request))

    @staticmethod
    def _check(reply: bytes) -> None:
        if struct.unpack_from("<d", reply)[0] != 0.0:
            raise RuntimeError("a replayed request failed on the restarted shard")

    def warnings(self) -> List[str]:
        if self.error is not None:
            raise self.error
        return self.shard.warnings()

    def points(self):
        return self.shard.points()

    def model(self) -> str:
        return self.shard.model()

    def write_observations(self, path: str) -> None:
        self.shard.write_observations(path)

    def stats(self) -> Dict[str, Any]:
        points, observations = self.shard.counts()
        return {"pid": os.getpid(), "points": points, "observations": observations,
                "peak_rss_bytes": _peak_rss_bytes(), "busy_seconds": self.busy}


class _Group:
    """The transport the Rust driver calls: one request to every shard,
    their replies in shard order. A shard that died is restarted from its
    source, brought back to the last checkpoint (its state after an
    accepted step, every `checkpoint_every` steps) and the requests since
    replayed, which repeat exactly; the solve goes on with a warning."""

    def __init__(self, make: Callable[[int], Any], count: int, checkpoint_every: int) -> None:
        self.ray = _ray()
        self.make = make
        self.actors = [make(k) for k in range(count)]
        self.every = max(1, int(checkpoint_every))
        self.prepare: Any = None
        self.log: List[Any] = []
        self.state: List[Any] = [None] * count
        self.accepts = 0
        self.restarts = [0] * count
        self.communication_seconds = 0.0
        self.transport_seconds = 0.0
        self.checkpoint_seconds = 0.0

    def __call__(self, request: bytes) -> List[bytes]:
        ray = self.ray
        op = int(struct.unpack_from("<d", request)[0])
        arg = ray.put(request) if len(request) >= _PUT_BYTES else request
        t0 = time.perf_counter()
        refs = [a.handle.remote(arg) for a in self.actors]
        replies, busiest = [], 0.0
        for k, ref in enumerate(refs):
            try:
                dt, reply = ray.get(ref)
            except (ray.exceptions.RayActorError, ray.exceptions.ObjectLostError) as e:
                self._restart(k, e)
                dt, reply = ray.get(self.actors[k].handle.remote(arg))
            busiest = max(busiest, dt)
            replies.append(reply)
        wall = time.perf_counter() - t0
        self.transport_seconds += wall
        self.communication_seconds += max(0.0, wall - busiest)
        if op == _OPS["Prepare"]:
            self.prepare = arg
        elif op in _CHANGES_STATE:
            self.log.append(arg)
        if op == _OPS["Accept"]:
            self.accepts += 1
            if self.accepts % self.every == 0:
                self._checkpoint()
        return replies

    def _checkpoint(self) -> None:
        t = time.perf_counter()
        refs = [a.handle.remote(_STATE_REQUEST) for a in self.actors]
        self.ray.wait(refs, num_returns=len(refs))
        self.state, self.log = refs, []
        self.checkpoint_seconds += time.perf_counter() - t

    def _restart(self, k: int, error: BaseException) -> None:
        ray = self.ray
        self.restarts[k] += 1
        if self.restarts[k] > MAX_RESTARTS:
            raise RuntimeError(f"shard {k} died {self.restarts[k]} times: giving up ({error})")
        warnings.warn(
            f"lieba.distributed: shard {k} died ({type(error).__name__}); restarting it from its "
            f"source at the last accepted state ({len(self.log)} requests to replay)",
            RuntimeWarning, stacklevel=2)
        try:
            ray.kill(self.actors[k], no_restart=True)
        except Exception:
            pass
        actor = self.make(k)
        _get(ray, actor.warnings.remote())
        if self.prepare is not None:
            ray.get(actor.replay.remote(self.prepare))
        if self.state[k] is not None:
            ray.get(actor.set_state.remote(self.state[k]))
        for request in self.log:
            ray.get(actor.replay.remote(request))
        self.actors[k] = actor


@dataclass
class DistributedResult:
    """What `solve` returns. ``points`` are in the order of ``point_ids``
    (each point's index in the input: a BAL file's point number, or the
    problem's); ``problem`` is the refined `lieba.Problem` when one was
    given. ``stats`` holds the shards' counts and peak memory, the bytes
    moved and the seconds spent in communication."""

    summary: Summary
    cameras: np.ndarray
    points: np.ndarray
    point_ids: np.ndarray
    interrupted: bool
    stopped_by: Optional[str]
    stats: Dict[str, Any] = field(default_factory=dict)
    problem: Optional[Problem] = None


def solve(problem_or_path: Union[Problem, str, "os.PathLike[str]"], shards: int = 2,
          address: Optional[str] = None, *, strategy: str = "default",
          callback: Optional[Callable[[Dict[str, Any]], Optional[bool]]] = None,
          output: Optional[Union[str, "os.PathLike[str]"]] = None,
          checkpoint_every: int = 1, cpus_per_shard: float = 0,
          **options: Any) -> DistributedResult:
    """Bundle-adjusts a problem over `shards` Ray actors.

    problem_or_path : a `lieba.Problem` (split here and sent to the shards),
        the path of a BAL file, or a COLMAP model's directory (text or
        binary; solved as ``lieba solve`` solves it, shared cameras and rigs
        included). From a path each shard reads its part itself and the
        driver never holds the observations.
    address : None starts a Ray on this machine (unless one is running in
        this process); "auto" or "ray://…" joins a cluster.
    output : where to write the result, at the end, as ``lieba solve
        --output`` writes it: a BAL file for a BAL input (atomically, merged
        from the shards' parts), a directory for a COLMAP model (in the
        input's format, by a Ray task that reads the model again).
    checkpoint_every : a shard's state is kept (in Ray's object store) every
        this many accepted steps; a shard that dies is restarted from its
        source, set to the checkpoint and replayed to where the others are.
    cpus_per_shard : the CPUs Ray reserves per shard (0: none, so that any
        number of shards runs on a small machine; a cluster may want the
        thread count).
    strategy, callback, **options : as `lieba.solve` (``threads`` is each
        shard's and the driver's). Ctrl-C stops at the best state reached.
    """
    ray = _ray()
    if not ray.is_initialized():
        ray.init(address=address, include_dashboard=False, logging_level="warning",
                 log_to_driver=True)
    opts = {"strategy": strategy, **options}
    actor_class = ray.remote(ShardActor).options(num_cpus=cpus_per_shard,
                                                 scheduling_strategy="SPREAD")
    given: Optional[Problem] = None
    if isinstance(problem_or_path, Problem):
        given = problem_or_path
        model = given.camera_model
        parts = [ray.put(p) for p in _lieba.split(given._p, int(shards))]

        def make(k: int):
            return actor_class.remote("part", model, parts[k], k, int(shards), opts)
    else:
        path = os.path.abspath(os.fspath(problem_or_path))
        if not os.path.exists(path):
            raise OSError(f"{path}: no such file or directory")
        def make(k: int):
            return actor_class.remote("path", path, None, k, int(shards), opts)
    if output is not None and given is not None:
        raise ValueError("output: a BAL file or COLMAP model is written for a problem read from "
                         "one; for this one use result.problem (lieba.write_reconstruction)")
    t0 = time.perf_counter()
    group = _Group(make, int(shards), checkpoint_every)
    try:
        notes = _get(ray, [a.warnings.remote() for a in group.actors])
        # What every shard says (a COLMAP model's setup, read by each) is
        # said once; the rest names its shard.
        common = [n for n in notes[0] if all(n in other for other in notes[1:])]
        for note in common:
            warnings.warn(note, UserWarning, stacklevel=2)
        for k, mine in enumerate(notes):
            for note in mine:
                if note not in common:
                    warnings.warn(f"shard {k}: {note}", UserWarning, stacklevel=2)
        load_seconds = time.perf_counter() - t0
        if given is None:
            model = ray.get(group.actors[0].model.remote())
        summary_json, stopped_by, notes, camera_rows, camera_wire, stats = \
            _lieba.solve_distributed(model, group, opts, callback)
        _warn(notes, stacklevel=3)
        gathered = ray.get([a.points.remote() for a in group.actors])
        ids = np.concatenate([g[0] for g in gathered])
        xyz = np.concatenate([g[1] for g in gathered])
        order = np.argsort(ids, kind="stable")
        ids, xyz = ids[order], xyz[order]
        shard_stats = ray.get([a.stats.remote() for a in group.actors])
        if output is not None and model == "bal":
            _write_bal(ray, group, os.fspath(output), camera_wire, ids, xyz)
        elif output is not None:
            # Not in the driver: a task reads the model again and writes it back.
            write = ray.remote(_write_colmap).options(num_cpus=cpus_per_shard)
            for note in _get(ray, write.remote(path, os.fspath(output), opts, camera_wire,
                                               ray.put(ids), ray.put(xyz))):
                warnings.warn(note, UserWarning, stacklevel=2)
    finally:
        for a in group.actors:
            ray.kill(a, no_restart=True)
    data = json.loads(summary_json)
    iterations = max(1, data.get("iterations", 0))
    stats = dict(stats)
    stats.update({
        "load_seconds": load_seconds,
        "communication_seconds": group.communication_seconds,
        "transport_seconds": group.transport_seconds,
        "checkpoint_seconds": group.checkpoint_seconds,
        "checkpoint_every": group.every,
        "restarts": sum(group.restarts),
        "bytes_per_iteration": (stats["bytes_sent"] + stats["bytes_received"]) / iterations,
        "driver_peak_rss_bytes": _peak_rss_bytes(),
        "shard": shard_stats,
    })
    data["distributed"] = stats
    summary = Summary(data)
    problem = None
    if given is not None:
        full = given.points.copy()
        full[ids.astype(np.int64)] = xyz
        from .. import Problem as _P
        problem = _P._wrap(_lieba.refined(given._p, camera_wire, full))
    interrupted = summary.termination["reason"] == "interrupted"
    return DistributedResult(summary, camera_rows, xyz, ids, interrupted, stopped_by, stats, problem)


def _write_colmap(source: str, output: str, options: Dict[str, Any], cameras: bytes,
                  ids: np.ndarray, xyz: np.ndarray) -> List[str]:
    """The COLMAP model `source`, refined, written to `output` (a Ray task)."""
    return _lieba.write_colmap(source, output, options, cameras,
                               np.ascontiguousarray(ids, dtype=np.uint64), np.ascontiguousarray(xyz))


def _write_bal(ray, group: _Group, output: str, camera_wire: bytes, ids: np.ndarray,
               xyz: np.ndarray) -> None:
    """Each shard writes its observations beside the output; they are merged
    into the BAL file, which appears whole or not at all."""
    directory = os.path.dirname(os.path.abspath(output))
    with tempfile.TemporaryDirectory(dir=directory, prefix=".lieba-parts-") as tmp:
        parts = [os.path.join(tmp, f"shard-{k}.obs") for k in range(len(group.actors))]
        ray.get([a.write_observations.remote(p) for a, p in zip(group.actors, parts)])
        _lieba.write_bal_parts(output, camera_wire, np.ascontiguousarray(ids, dtype=np.uint64),
                               np.ascontiguousarray(xyz), parts)
