"""Type stubs of pursuit._native (the Rust extension)."""

from typing import Any, Dict, List, Optional, Sequence, Tuple

import numpy as np
import numpy.typing as npt

ArrayF = npt.NDArray[np.float64]

class Error(ValueError):
    """A pursuit error: bad input (file, line, key and what is wrong) or a failed run."""

class Robot:
    """A robot model: a preset, a URDF file or a DH table, cut to a chain."""

    @staticmethod
    def load(
        spec: str,
        tip: Optional[str] = None,
        lock: Optional[Dict[str, float]] = None,
        tool: Optional[Sequence[float]] = None,
        base: Optional[str] = None,
    ) -> "Robot": ...
    @property
    def dof(self) -> int: ...
    @property
    def name(self) -> str: ...
    @property
    def joint_names(self) -> List[str]: ...
    @property
    def limits(self) -> Dict[str, ArrayF]: ...
    def kinematics(
        self, q: npt.ArrayLike, qd: Optional[npt.ArrayLike] = None
    ) -> Tuple[ArrayF, ArrayF, ArrayF]: ...

class Controller:
    """The pursuit controller, stepped from the caller's loop."""

    def __init__(
        self,
        robot: Optional[Robot] = None,
        scenario: Optional[str] = None,
        lam: float = 12.0,
        xi: float = 0.8,
        task: str = "position",
        lam_min: Optional[float] = None,
        lam_max: Optional[float] = None,
        period: float = 0.004,
        q0: Optional[npt.ArrayLike] = None,
    ) -> None: ...
    @property
    def dof(self) -> int: ...
    @property
    def period(self) -> float: ...
    def reset(self, q: npt.ArrayLike, qd: Optional[npt.ArrayLike] = None) -> None: ...
    def step(
        self,
        q: npt.ArrayLike,
        qd: npt.ArrayLike,
        position: npt.ArrayLike,
        velocity: Optional[npt.ArrayLike] = None,
        acceleration: Optional[npt.ArrayLike] = None,
        orientation: Optional[npt.ArrayLike] = None,
        angular_velocity: Optional[npt.ArrayLike] = None,
        angular_acceleration: Optional[npt.ArrayLike] = None,
        dt: Optional[float] = None,
    ) -> Dict[str, Any]: ...
    def measure(
        self,
        t: float,
        position: npt.ArrayLike,
        orientation: Optional[npt.ArrayLike] = None,
        arrival: Optional[float] = None,
    ) -> str: ...
    def step_estimated(
        self, t: float, q: npt.ArrayLike, qd: npt.ArrayLike
    ) -> Dict[str, Any]: ...

def run(scenario: str) -> Tuple[str, List[str], ArrayF]: ...
def tune(
    t: List[float],
    zeta: List[float],
    xi: float = 0.8,
    period: Optional[float] = None,
    delay: Optional[int] = None,
    hold: Optional[str] = None,
    min_damping: float = 0.5,
    settle_time: Optional[float] = None,
    settle_band: float = 0.02,
) -> str: ...
def identify(
    t: List[float],
    cmd: List[List[float]],
    q: List[List[float]],
    names: Optional[List[str]] = None,
    hold: str = "zoh",
    max_delay: float = 0.1,
) -> str: ...
def sweep_plan(spec: str) -> Tuple[str, List[str]]: ...
def run_summary(scenario: str, base_dir: str) -> str: ...
def sweep_table(spec: str, summaries: List[str]) -> str: ...
def sweep_local(spec: str, threads: Optional[int] = None) -> str: ...
