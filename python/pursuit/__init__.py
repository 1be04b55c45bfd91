"""pursuit: real-time kinematic pursuit control of manipulators, from Python.

The tool of a robot arm chases a moving target with a second-order resolved-acceleration law
and online tuning of its gain, without inverse kinematics each tick (docs/python.md). numpy
arrays in and out; every error is a :class:`pursuit.Error` (a ``ValueError``) carrying the
command line's one-line message.

>>> import pursuit
>>> robot = pursuit.Robot.load("kr30-3")
>>> pose, J, Jdot = robot.kinematics([0.0, -1.57, 1.57, 0.0, 0.5, 0.0])
>>> J.shape
(6, 6)
"""

from __future__ import annotations

import json
import os
from typing import Any, Dict, Optional, Sequence

import numpy as np

from . import _native
from ._native import Controller, Error, Robot

__all__ = [
    "Controller",
    "Error",
    "Robot",
    "RunResult",
    "SweepResult",
    "run",
    "sweep",
    "tune",
    "identify",
]


class RunResult:
    """The outcome of :func:`run`: ``summary`` (the keys of summary.json) and ``trace`` (the
    columns of trace.csv as numpy arrays; an empty CSV cell is NaN)."""

    def __init__(self, summary: Dict[str, Any], trace: Dict[str, np.ndarray]):
        self.summary = summary
        self.trace = trace

    def __repr__(self) -> str:
        rows = len(next(iter(self.trace.values()))) if self.trace else 0
        return f"RunResult(settle_time_s={self.summary.get('settle_time_s')}, rows={rows})"


def _text(scenario: "str | os.PathLike[str]") -> str:
    return os.fspath(scenario)


def run(scenario: "str | os.PathLike[str]") -> RunResult:
    """Simulate a scenario, given as a path to a TOML file or as TOML text, like
    ``pursuit run``. The GIL is released while it runs."""
    summary, columns, data = _native.run(_text(scenario))
    trace = {name: np.ascontiguousarray(data[:, k]) for k, name in enumerate(columns)}
    return RunResult(json.loads(summary), trace)


def tune(
    T: "float | Sequence[float]",
    zeta: "float | Sequence[float]",
    xi: float = 0.8,
    period: Optional[float] = None,
    delay: Optional[int] = None,
    hold: Optional[str] = None,
    min_damping: float = 0.5,
    settle_time: Optional[float] = None,
    settle_band: float = 0.02,
) -> Dict[str, Any]:
    """Stability analysis of the pursuit loop, like ``pursuit tune --json``: critical λ,
    recommended λ bounds, poles. ``T``, ``zeta``: one drive, or one per joint."""
    ts = [float(T)] if np.isscalar(T) else [float(x) for x in T]  # type: ignore[arg-type]
    zs = [float(zeta)] if np.isscalar(zeta) else [float(x) for x in zeta]  # type: ignore[arg-type]
    return json.loads(
        _native.tune(ts, zs, xi, period, delay, hold, min_damping, settle_time, settle_band)
    )


def identify(
    t: "Sequence[float]",
    cmd: Any,
    q: Any,
    names: Optional[Sequence[str]] = None,
    hold: str = "zoh",
    max_delay: float = 0.1,
) -> Dict[str, Any]:
    """The drive model per joint fitted to a response, like ``pursuit identify --json``:
    ``t`` (n,), ``cmd`` and ``q`` (n, joints) or (n,) — commanded and measured positions. Returns
    ``{"joints": [{"name", "T", "zeta", "delay_s", "fit_rms"}, ...], "drive": {...}, ...}``."""
    tt = np.asarray(t, dtype=float).ravel()
    c = np.asarray(cmd, dtype=float)
    m = np.asarray(q, dtype=float)
    c = c.reshape(len(tt), -1) if c.ndim == 1 else c
    m = m.reshape(len(tt), -1) if m.ndim == 1 else m
    nm = None if names is None else [str(x) for x in names]
    return json.loads(
        _native.identify(tt.tolist(), c.tolist(), m.tolist(), nm, hold, float(max_delay))
    )


class SweepResult:
    """The table of a sweep: ``csv`` (the text of ``pursuit sweep``'s results.csv) and
    ``columns`` (name → numpy array; numbers as float, empty cells NaN, text as str)."""

    def __init__(self, csv_text: str):
        import csv
        import io

        self.csv = csv_text
        rows = list(csv.reader(io.StringIO(csv_text)))
        header, body = rows[0], rows[1:]
        self.columns: Dict[str, np.ndarray] = {}
        for k, name in enumerate(header):
            cells = [r[k] for r in body]
            try:
                self.columns[name] = np.array(
                    [float(c) if c != "" else np.nan for c in cells], dtype=float
                )
            except ValueError:
                self.columns[name] = np.array(cells, dtype=object)

    def __len__(self) -> int:
        return len(next(iter(self.columns.values()))) if self.columns else 0


def sweep(
    spec: "str | os.PathLike[str]",
    executor: str = "local",
    threads: Optional[int] = None,
) -> SweepResult:
    """Run a sweep file (``pursuit sweep``'s format). ``executor="local"``: all cores of this
    machine (``threads`` workers); ``executor="ray"``: one Ray task per run on the cluster
    ``ray.init()`` connected to (a local one is started if none). The table is the same
    either way, and the same as ``pursuit sweep``'s results.csv."""
    path = _text(spec)
    if executor == "local":
        return SweepResult(_native.sweep_local(path, threads))
    if executor == "ray":
        from ._ray import run_on_ray

        base_dir, scenarios = _native.sweep_plan(path)
        summaries = run_on_ray(scenarios, base_dir)
        return SweepResult(_native.sweep_table(path, summaries))
    raise Error(f"executor: '{executor}': expected \"local\" or \"ray\"")
