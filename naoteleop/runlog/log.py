"""The run log (:class:`RunLog`): the per-tick arrays a report plots and the exact summary."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from naoteleop.nao import FloatArray

MAX_POLYGON_VERTICES = 16
"""A support polygon is stored padded with NaN to this many vertices."""


@dataclass
class RunLog:
    """Per-tick record of a run (N ticks, J joints).

    Attributes:
        times: (N,) controller time of each tick [s] from the start of the run.
        joint_names: (J,) NAOqi names, the column order of ``commanded`` and ``measured``.
        commanded: (N, J) joint commands sent [rad].
        measured: (N, J) joint angles read back [rad].
        targets: {chain: (N, 3)} retargeted effector targets, torso frame [m].
        reached: {chain: (N, 3)} effector at the measured joints (FK), torso frame [m].
        support: (N,) support state per tick: "double" | "left" | "right".
        com_xy: (N, 2) whole-body CoM projected on the ground, in the support-foot frame
            (sole frame of the supporting foot; the left sole in double support) [m].
        polygons: per tick, (k, 2) support polygon in the same frame as ``com_xy`` [m].
        com_margin_m: (N,) signed distance of the CoM projection to the polygon edge [m]
            (positive inside).
        torso_tilt_deg: (N,) measured torso inclination from vertical [deg] (NaN where the
            backend does not measure it).
        tick_us: (N,) controller compute per tick [us] (retarget + balance + IK + checks).
        metrics: the run's metrics.json content.
        meta: free-form description (source, backend, solver, gains, ...).
        stride: the rows are every ``stride``-th tick of the run (1: every tick).
        summary: :meth:`RunStats.summary` of every tick of the run (``None``: compute it from
            these arrays, which then hold every tick).
        stream_dir: where the full-resolution columns were written, or ``None``.
    """

    times: FloatArray
    joint_names: tuple[str, ...]
    commanded: FloatArray
    measured: FloatArray
    targets: dict[str, FloatArray]
    reached: dict[str, FloatArray]
    support: tuple[str, ...]
    com_xy: FloatArray
    polygons: list[FloatArray]
    com_margin_m: FloatArray
    torso_tilt_deg: FloatArray
    tick_us: FloatArray
    metrics: dict[str, Any] = field(default_factory=dict)
    meta: dict[str, Any] = field(default_factory=dict)
    stride: int = 1
    summary: dict[str, Any] | None = None
    stream_dir: Path | None = None

    def __post_init__(self) -> None:
        n = len(self.times)
        for name in ("commanded", "measured", "com_xy", "com_margin_m", "torso_tilt_deg", "tick_us"):
            value = np.asarray(getattr(self, name))
            if len(value) != n:
                raise ValueError(f"RunLog.{name} has {len(value)} rows, times has {n}")
