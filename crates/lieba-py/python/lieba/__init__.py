"""lieba: bundle adjustment in the Kanatani-Sugaya formulation.

Rotations corrected in so(3), analytic derivatives, Levenberg-Marquardt, the
gauge fixed by normalisation, points eliminated by the Schur complement.
The solver runs in Rust with the GIL released.

Example (the bundled Oxford dinosaur, from a checkout)::

    import lieba
    problem = lieba.read_vgg("data/viff.xy", "data/dino_Ps.mat")
    result = lieba.solve(problem, strategy="paper", gauge_axis="y", threads=2)
    print(result.summary.final_e_px, result.summary.iterations)   # 1.625876..., 149
    cameras, points = result.problem.cameras, result.problem.points  # (36, 15), (4983, 3)
"""

from __future__ import annotations

import json
import math
import os
from dataclasses import dataclass
from typing import Any, Callable, Dict, List, Optional, Sequence, Tuple, Union

import numpy as np

from . import _lieba

__version__ = _lieba.__version__

__all__ = [
    "Problem",
    "Result",
    "Summary",
    "ResultWarning",
    "read_bal",
    "read_vgg",
    "write_bal",
    "solve",
    "write_reconstruction",
    "CAMERA_COLUMNS",
]

#: Column meaning of the camera array, per camera model.
CAMERA_COLUMNS: Dict[str, List[str]] = {
    # f, principal point, optical centre t (world), R row-major whose
    # columns are the camera axes in the world: x = f (r1.d)/(r3.d) + u0, d = X - t
    "kanatani": ["f", "u0", "v0", "tx", "ty", "tz",
                 "r11", "r12", "r13", "r21", "r22", "r23", "r31", "r32", "r33"],
    # as in a BAL file: angle-axis (world to camera), t, f, k1, k2
    "bal": ["r1", "r2", "r3", "t1", "t2", "t3", "f", "k1", "k2"],
}

#: Tangent parameters that `fixed_cameras` masks, per camera model.
CAMERA_PARAMETERS: Dict[str, List[str]] = {
    "kanatani": ["f", "u0", "v0", "tx", "ty", "tz", "wx", "wy", "wz"],
    "bal": ["wx", "wy", "wz", "tx", "ty", "tz", "f", "k1", "k2"],
}


class ResultWarning(UserWarning):
    """A finished solve doubts its result (the CLI's exit status 3): it
    stopped at max_iterations before its stopping rule was met, fits far
    beyond pixel noise, or reached a degenerate state (focal lengths
    collapsing towards 0, points receding to infinity). The
    message gives the quantity that tripped it; the result is returned all
    the same, and ``summary.warnings`` lists it too."""


def _warn(notes: Sequence[Tuple[str, bool]], stacklevel: int) -> None:
    """Issues a solve's notes: (text, doubt) pairs from the native module,
    a doubt about the result as ResultWarning, the rest as UserWarning."""
    import warnings
    for text, doubt in notes:
        warnings.warn(text, ResultWarning if doubt else UserWarning, stacklevel=stacklevel)


def _float_array(name: str, value: Any, shape: tuple) -> np.ndarray:
    """`value` as a C-contiguous float64 array of `shape` (-1 = any)."""
    try:
        arr = np.asarray(value)
    except Exception as exc:  # pragma: no cover - numpy's own message
        raise ValueError(f"{name}: not convertible to an array ({exc})") from None
    if arr.dtype == object or not (np.issubdtype(arr.dtype, np.floating) or np.issubdtype(arr.dtype, np.integer)):
        raise ValueError(f"{name}: dtype {arr.dtype} is not numeric (expected float64)")
    if arr.ndim != len(shape) or any(s != -1 and s != n for s, n in zip(shape, arr.shape)):
        want = "(" + ", ".join("N" if s == -1 else str(s) for s in shape) + ")"
        raise ValueError(f"{name}: shape {arr.shape}, expected {want}")
    arr = np.ascontiguousarray(arr, dtype=np.float64)
    bad = ~np.isfinite(arr)
    if bad.any():
        idx = tuple(int(i) for i in np.argwhere(bad)[0])
        raise ValueError(f"{name}: non-finite value {arr[idx]} at index {idx}")
    return arr


def _bool_array(name: str, value: Any, shape: tuple) -> np.ndarray:
    arr = np.asarray(value)
    if arr.dtype != np.bool_:
        raise ValueError(f"{name}: dtype {arr.dtype}, expected bool")
    if arr.shape != shape:
        raise ValueError(f"{name}: shape {arr.shape}, expected {shape}")
    return np.ascontiguousarray(arr)


class Problem:
    """A bundle-adjustment problem.

    Parameters
    ----------
    cameras : array, shape (M, 15) for ``camera_model="kanatani"``
        (f, u0, v0, tx, ty, tz, r11 ... r33: focal length and principal point
        in pixels, optical centre t in the world, R row-major with the camera
        axes as columns), or (M, 9) for ``"bal"`` (angle-axis r1 r2 r3 and
        translation t of P = R X + t, f, k1, k2, as in a BAL file). float64.
    points : array, shape (N, 3), float64 — world points.
    observations : array, shape (n, 4), float64 — camera index, point index,
        x, y (pixels). Indices must be integers in range; each camera may see
        each point once.
    camera_model : "kanatani" (the paper's camera) or "bal".
    fixed_cameras : bool array, shape (M, 9), optional — True holds that
        tangent parameter constant (order in ``CAMERA_PARAMETERS[model]``).
    fixed_points : bool array, shape (N,), optional — True holds the point.

    Raises ValueError naming the argument for a wrong shape, dtype, index or
    a non-finite value.
    """

    def __init__(self, cameras: Any, points: Any, observations: Any,
                 camera_model: str = "kanatani", fixed_cameras: Any = None,
                 fixed_points: Any = None) -> None:
        if camera_model not in CAMERA_COLUMNS:
            raise ValueError(f'camera_model {camera_model!r}: expected "kanatani" or "bal"')
        ncol = len(CAMERA_COLUMNS[camera_model])
        cams = _float_array("cameras", cameras, (-1, ncol))
        pts = _float_array("points", points, (-1, 3))
        obs = _float_array("observations", observations, (-1, 4))
        if len(cams) == 0 or len(pts) == 0 or len(obs) == 0:
            raise ValueError("cameras, points and observations must not be empty")
        for col, name, n in ((0, "camera", len(cams)), (1, "point", len(pts))):
            idx = obs[:, col]
            bad = np.flatnonzero((idx != np.floor(idx)) | (idx < 0) | (idx >= n))
            if bad.size:
                i = int(bad[0])
                raise ValueError(f"observations[{i}]: {name} index {float(idx[i])!r} is not an integer in [0, {n})")
        if camera_model == "kanatani":
            r = cams[:, 6:].reshape(-1, 3, 3)
            err = np.abs(np.einsum("kij,kil->kjl", r, r) - np.eye(3)).max(axis=(1, 2))
            bad = np.flatnonzero(err > 1e-6)
            if bad.size:
                raise ValueError(f"cameras[{int(bad[0])}]: R is not a rotation (|RᵀR - I| = {err[bad[0]]:.2e})")
            if (np.linalg.det(r) < 0).any():
                raise ValueError(f"cameras[{int(np.flatnonzero(np.linalg.det(r) < 0)[0])}]: det R < 0")
        fc = None if fixed_cameras is None else _bool_array("fixed_cameras", fixed_cameras, (len(cams), 9))
        fp = None if fixed_points is None else _bool_array("fixed_points", fixed_points, (len(pts),))
        self._p = _lieba._Problem(camera_model, cams, pts, obs, fc, fp)

    @classmethod
    def _wrap(cls, inner: Any) -> "Problem":
        self = cls.__new__(cls)
        self._p = inner
        return self

    @property
    def camera_model(self) -> str:
        return self._p.camera_model

    @property
    def cameras(self) -> np.ndarray:
        """(M, 15) or (M, 9) float64, as in the constructor."""
        return self._p.cameras

    @property
    def points(self) -> np.ndarray:
        """(N, 3) float64."""
        return self._p.points

    @property
    def observations(self) -> np.ndarray:
        """(n, 4) float64: camera, point, x, y — sorted by (point, camera)."""
        return self._p.observations

    @property
    def track_rows(self) -> Optional[List[int]]:
        """For VGG sequences, the tracks-file row of each point."""
        return self._p.track_rows

    @property
    def initialisation(self) -> Optional[Dict[str, Any]]:
        """For VGG sequences: what Appendix A/B discarded and skipped."""
        s = self._p.init_json
        return None if s is None else json.loads(s)

    def cost_px2(self) -> Optional[float]:
        """½ Σ squared pixel residuals at this state (None if a point is behind a camera)."""
        return self._p.cost_px2()

    def __repr__(self) -> str:
        return (f"lieba.Problem({self.camera_model}: {len(self.cameras)} cameras, "
                f"{len(self.points)} points, {len(self.observations)} observations)")


class Summary:
    """The solve's summary: the same fields as the CLI's ``--json``
    (``initial_e_px``, ``final_e_px``, ``iterations``, ``termination``,
    ``seconds``, ``history``, …) as attributes; ``to_dict()`` returns them."""

    def __init__(self, data: Dict[str, Any]) -> None:
        self._data = data

    def __getattr__(self, name: str) -> Any:
        try:
            return self._data[name]
        except KeyError:
            raise AttributeError(name) from None

    def to_dict(self) -> Dict[str, Any]:
        return json.loads(json.dumps(self._data))

    @property
    def history(self) -> List[Dict[str, Any]]:
        """Every LM trial: iteration, e_px, cost, cost_px2, damping, step_norm,
        linear_iterations, accepted, seconds."""
        return self._data["history"]

    def __repr__(self) -> str:
        t = self._data["termination"]
        return (f"lieba.Summary({self._data['strategy']}: e {self._data['initial_e_px']:.6f} -> "
                f"{self._data['final_e_px']:.6f} px, {self._data['iterations']} iterations, {t['reason']})")


class Covariance:
    """The covariance of a solution's parameters (as ``lieba solve
    --covariance``; docs/method.md §10): σ² (JᵀJ)⁻¹ in a stated gauge.

    cameras : (M, D, D) array, each camera's tangent parameters in the order
        of ``parameter_names`` (rotation: the so(3) correction of
        R ← exp([ω]×) R, radians; lengths in the scene's units; focal
        lengths and principal points in pixels).
    points : (N, 3, 3) array.
    centres : (M, 3, 3) array, the optical centres' covariance.
    cross : {(a, b): array} for the requested pairs of blocks ("c3", "p7").
    gauge, sigma, sigma_estimated, dof : what it is scaled by and in.
    """

    def __init__(self, data: Dict[str, Any]) -> None:
        self._data = data
        self.gauge: str = data["gauge"]
        self.sigma: float = data["sigma_px"]
        self.sigma_estimated: bool = data["sigma_estimated"]
        self.dof: int = data["dof"]
        self.parameter_names: List[str] = list(data["parameter_names"])
        self.seconds: float = data["seconds"]
        d = len(self.parameter_names)
        self.cameras = np.array([c["covariance"] for c in data["cameras"]], dtype=float).reshape(-1, d, d)
        self.centres = np.array([c["centre_covariance"] for c in data["cameras"]], dtype=float).reshape(-1, 3, 3)
        self.points = np.array([p["covariance"] for p in data["points"]], dtype=float).reshape(-1, 3, 3)

        def name(b: Dict[str, int]) -> str:
            return f"c{b['camera']}" if "camera" in b else f"p{b['point']}"
        self.cross = {(name(x["a"]), name(x["b"])): np.array(x["covariance"], dtype=float)
                      for x in data["cross"]}

    def to_dict(self) -> Dict[str, Any]:
        """The CLI's --covariance JSON, as a dict."""
        return json.loads(json.dumps(self._data))

    def __repr__(self) -> str:
        return (f"lieba.Covariance(gauge {self.gauge}, σ {self.sigma:.6f} px, "
                f"{len(self.cameras)} cameras, {len(self.points)} points)")


def covariance(problem: "Problem", gauge: str = "minimum-trace", *, sigma: Optional[float] = None,
               cross: Sequence[Tuple[str, str]] = (), threads: int = 0,
               loss: Optional[str] = None) -> Covariance:
    """The covariance of `problem`'s parameters at their current values
    (call it on a solved problem, or use ``Result.covariance``).

    gauge : "minimum-trace" (nothing held; the Moore–Penrose inverse, the
        least trace), "lieba" (camera 1's pose and one centre component of
        camera 2 held) or "two-cams-from-world" (COLMAP's). When held points
        or poses fix the frame, the covariance is unique and its gauge is
        "constants".
    sigma : the pixel noise; default σ̂ = e of Eq. 33.
    cross : pairs of blocks for cross-covariances, "cN" (camera N) or "pN"
        (point N), 0-based.
    Raises ValueError saying which parameters are not determined, or why σ̂
    does not exist.
    """
    text = _lieba.covariance(problem._p, gauge, sigma, [(str(a), str(b)) for a, b in cross],
                             int(threads), loss)
    return Covariance(json.loads(text))


@dataclass
class Result:
    """What `solve` returns: the refined problem, its summary, and whether
    the solve was interrupted (Ctrl-C or the callback) — then ``problem``
    holds the best state reached. ``covariance()`` gives the covariance of
    the refined parameters."""

    problem: Problem
    summary: Summary
    interrupted: bool
    stopped_by: Optional[str]

    def covariance(self, gauge: str = "minimum-trace", *, sigma: Optional[float] = None,
                   cross: Sequence[Tuple[str, str]] = (), threads: int = 0) -> Covariance:
        """`lieba.covariance` of the refined problem, with the solve's loss."""
        return covariance(self.problem, gauge, sigma=sigma, cross=cross, threads=threads,
                          loss=self.summary.loss)

    @property
    def cameras(self) -> np.ndarray:
        return self.problem.cameras

    @property
    def points(self) -> np.ndarray:
        return self.problem.points


def read_vgg(tracks: str, projections: str, f0: float = 600.0) -> Problem:
    """Reads a VGG sequence (tracks file like viff.xy; projection matrices as
    a MATLAB v5 file, stacked 3x4 text, or a directory of *.P files) and
    computes the initial values (Appendix A decomposition, f = (fx + fy)/2;
    Appendix B triangulation). Errors name the file and line. What the
    initial values had to do — tracks skipped, the mirror image taken when
    the matrices put the points behind the cameras — is said with
    `warnings.warn` (UserWarning) and kept in ``problem.initialisation``."""
    problem = Problem._wrap(_lieba.read_vgg(str(tracks), str(projections), float(f0)))
    import warnings
    for w in (problem.initialisation or {}).get("warnings", []):
        warnings.warn(w, UserWarning, stacklevel=2)
    return problem


def read_bal(path: str) -> Problem:
    """Reads a "Bundle Adjustment in the Large" file as a "bal" problem.
    Observations of points behind their camera are skipped; the reader's
    warnings say how many (`warnings.warn` with a `UserWarning`)."""
    inner, warnings_ = _lieba.read_bal(str(path))
    if warnings_:
        import warnings
        for w in warnings_:
            warnings.warn(f"{path}: {w}", UserWarning, stacklevel=2)
    return Problem._wrap(inner)


def write_bal(problem: Problem, path: str) -> None:
    """Writes a "bal" problem as a BAL file (full precision, atomically)."""
    _lieba.write_bal(problem._p, str(path))


def write_reconstruction(problem: Problem, directory: str) -> None:
    """Writes cameras.txt, projections.txt, points.txt and points.ply (the
    CLI's ``--output``) for a "kanatani" problem, atomically."""
    _lieba.write_reconstruction(problem._p, str(directory))


def solve(problem: Problem, strategy: str = "default", *,
          callback: Optional[Callable[[Dict[str, Any]], Optional[bool]]] = None,
          report: Optional[Union[str, "os.PathLike[str]"]] = None,
          **options: Any) -> Result:
    """Bundle-adjusts a copy of `problem` (the input is not modified).

    strategy : "default" (geodesic acceleration, gain-ratio damping, stops at
        |ΔE|/E < function_tolerance) or "paper" (method.md §4, stops at
        |ΔE| ≤ n ε²/f0²).
    **options : the solver's options by name, as ``lieba solve`` has them
        (``option_specs()`` lists them with their defaults): gauge_axis,
        epsilon, function_tolerance, f0, max_iterations, threads,
        initial_damping, exact_hessian, geodesic_acceleration,
        step_extrapolation, loss (None or
        "huber:A", "cauchy:A", "soft_l1:A", Ceres' definitions, A in pixels)
        linear_solver ("auto", "dense", "sparse" or "iterative") and
        preconditioner ("jacobi" or "chain", the iterative solver's). None
        means the default. A bad name or value raises ValueError naming it.
        Results are bit-for-bit repeatable for a given thread count.
    callback : called with the initial state (iteration 0) and after every
        LM trial with a dict (iteration, e_px, cost, cost_px2, damping,
        step_norm, linear_iterations, accepted, seconds); returning False
        stops the solve at the best state reached (``Result.interrupted``).
    report : a path: write the self-contained HTML report there (as
        ``lieba solve --report``: convergence, sparsity, 3-D view, residuals,
        summary), atomically.

    The GIL is released while solving. Ctrl-C stops the solve cleanly and
    returns the best state reached, marked interrupted.
    """
    inner, summary_json, stopped_by, notes = _lieba.solve(
        problem._p, {"strategy": strategy, **options}, callback,
        None if report is None else os.fspath(report))
    _warn(notes, stacklevel=3)
    data = json.loads(summary_json)
    init = problem.initialisation
    if init is not None:
        # As the CLI's JSON: what the initial values discarded.
        data["initialisation"] = init["report"]
    summary = Summary(data)
    return Result(Problem._wrap(inner), summary, summary.termination["reason"] == "interrupted", stopped_by)


def option_specs() -> List[Tuple[str, str, str, str]]:
    """The options `solve` takes: (name, kind, default, help) per option,
    from the library's one definition of them (the CLI's flags too)."""
    return list(_lieba.option_specs())


from . import colmap  # noqa: E402,F401  (needs pycolmap only when called)
