import os
from typing import Any, Callable, Dict, List, Optional, Tuple, Union

import numpy as np
import numpy.typing as npt

__version__: str
CAMERA_COLUMNS: Dict[str, List[str]]
CAMERA_PARAMETERS: Dict[str, List[str]]

class Problem:
    def __init__(
        self,
        cameras: npt.ArrayLike,          # (M, 15) "kanatani" | (M, 9) "bal", float64
        points: npt.ArrayLike,           # (N, 3) float64
        observations: npt.ArrayLike,     # (n, 4) float64: camera, point, x, y
        camera_model: str = ...,         # "kanatani" | "bal"
        fixed_cameras: Optional[npt.ArrayLike] = ...,  # (M, 9) bool
        fixed_points: Optional[npt.ArrayLike] = ...,   # (N,) bool
    ) -> None: ...
    @property
    def camera_model(self) -> str: ...
    @property
    def cameras(self) -> npt.NDArray[np.float64]: ...
    @property
    def points(self) -> npt.NDArray[np.float64]: ...
    @property
    def observations(self) -> npt.NDArray[np.float64]: ...
    @property
    def track_rows(self) -> Optional[List[int]]: ...
    @property
    def initialisation(self) -> Optional[Dict[str, Any]]: ...
    def cost_px2(self) -> Optional[float]: ...

class ResultWarning(UserWarning):
    """A finished solve doubts its result (the CLI's exit status 3)."""

class Summary:
    initial_e_px: float
    final_e_px: float
    initial_cost: float
    final_cost: float
    initial_cost_px2: float
    final_cost_px2: float
    iterations: int
    linear_solves: int
    termination: Dict[str, Any]
    strategy: str
    linear_solver: str  # "dense" | "sparse" | "iterative"
    preconditioner: Optional[str]  # "jacobi" | "chain"; None unless iterative
    threads: int
    seconds: Dict[str, float]
    num_cameras: int
    num_points: int
    num_observations: int
    num_unknowns: int
    dof: int
    # What the user must be told (always present, empty when all is well):
    # options not followed, then the doubts about the result.
    warnings: List[str]
    @property
    def history(self) -> List[Dict[str, Any]]: ...
    def to_dict(self) -> Dict[str, Any]: ...

class Covariance:
    gauge: str  # "minimum-trace" | "lieba" | "two-cams-from-world" | "constants"
    sigma: float
    sigma_estimated: bool
    dof: int
    parameter_names: List[str]
    seconds: float
    cameras: npt.NDArray[np.float64]  # (M, D, D)
    centres: npt.NDArray[np.float64]  # (M, 3, 3)
    points: npt.NDArray[np.float64]  # (N, 3, 3)
    cross: Dict[Tuple[str, str], npt.NDArray[np.float64]]
    def __init__(self, data: Dict[str, Any]) -> None: ...
    def to_dict(self) -> Dict[str, Any]: ...

def covariance(
    problem: Problem,
    gauge: str = ...,
    *,
    sigma: Optional[float] = ...,
    cross: Sequence[Tuple[str, str]] = ...,
    threads: int = ...,
    loss: Optional[str] = ...,
) -> Covariance: ...

class Result:
    problem: Problem
    summary: Summary
    interrupted: bool
    stopped_by: Optional[str]  # "callback" | "keyboard_interrupt" | None
    @property
    def cameras(self) -> npt.NDArray[np.float64]: ...
    @property
    def points(self) -> npt.NDArray[np.float64]: ...
    def covariance(
        self,
        gauge: str = ...,
        *,
        sigma: Optional[float] = ...,
        cross: Sequence[Tuple[str, str]] = ...,
        threads: int = ...,
    ) -> Covariance: ...

def read_vgg(tracks: str, projections: str, f0: float = ...) -> Problem: ...
def read_bal(path: str) -> Problem: ...
def write_bal(problem: Problem, path: str) -> None: ...
def write_reconstruction(problem: Problem, directory: str) -> None: ...
# The keyword options below are the library's options (lieba.option_specs(),
# the CLI's solve flags); tests/test_options.py checks that they agree.
def solve(
    problem: Problem,
    strategy: str = ...,
    *,
    callback: Optional[Callable[[Dict[str, Any]], Optional[bool]]] = ...,
    report: Optional[Union[str, os.PathLike[str]]] = ...,
    gauge_axis: Optional[str] = ...,
    epsilon: Optional[float] = ...,
    function_tolerance: Optional[float] = ...,
    f0: Optional[float] = ...,
    max_iterations: Optional[int] = ...,
    threads: Optional[int] = ...,
    threads_exact: Optional[bool] = ...,
    initial_damping: Optional[float] = ...,
    exact_hessian: Optional[bool] = ...,
    geodesic_acceleration: Optional[bool] = ...,
    step_extrapolation: Optional[bool] = ...,
    loss: Optional[str] = ...,
    linear_solver: Optional[str] = ...,
    preconditioner: Optional[str] = ...,
    refine: Optional[Union[str, List[str]]] = ...,
    constant_images: Optional[Union[str, List[int]]] = ...,
    constant_cameras: Optional[Union[str, List[int]]] = ...,
    constant_points: Optional[Union[str, List[int]]] = ...,
    gauge: Optional[str] = ...,
) -> Result: ...

def option_specs() -> List[Tuple[str, str, str, str]]: ...

from . import colmap as colmap
