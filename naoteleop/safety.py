"""The one safety layer between a controller and a robot, and the violation counts of a run.

Every command that leaves a controller (the teleoperation controller, the balance experiments)
goes through :meth:`SafetyLayer.clip`: it is finite (a non-finite joint keeps its previous
command), within ``velocity_fraction`` of each joint's speed limit of the previous command, inside
the joint limits, and L/RHipYawPitch (one motor) are equal. The layer counts what it had to
change; :func:`count_violations` counts, after a run, what a log shows outside the limits.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from naoteleop import nao
from naoteleop.errors import InvalidInputError
from naoteleop.nao import FloatArray

MEASURED_LIMIT_TOLERANCE_RAD = 0.02
"""A measured angle counts as a limit violation beyond this [rad]: MuJoCo's joint limits are
soft constraints and a position servo pushed against one overshoots it a little."""

_HIP_JOINTS = ("LHipYawPitch", "RHipYawPitch")


@dataclass(frozen=True)
class Violations:
    """Counts of joint samples outside the limits.

    Attributes:
        limit: commanded samples outside the joint limits or not finite, plus measured samples
            more than :data:`MEASURED_LIMIT_TOLERANCE_RAD` outside.
        velocity: command steps larger than ``velocity * dt``.
    """

    limit: int
    velocity: int


class SafetyLayer:
    """Joint limits, speed limits and the HipYawPitch coupling for a fixed set of joints.

    Args:
        names: the joints, in the column order of the commands.
        dt: the command period [s].
        velocity_fraction: a command moves each joint at most this fraction of its speed limit
            per second (0 < fraction <= 1).

    Attributes:
        interventions: joint samples :meth:`clip` had to change (non-finite, too fast, outside).
        limit_breaches: desired samples outside the joint limits (non-finite ones not counted).
        rate_breaches: desired samples further than the speed limit allows from the previous
            command.
    """

    def __init__(self, names: Sequence[str], dt: float, velocity_fraction: float = 1.0) -> None:
        if not (0.0 < velocity_fraction <= 1.0):
            raise InvalidInputError(f"velocity_fraction must be in (0, 1], got {velocity_fraction}")
        if not (np.isfinite(dt) and dt > 0):
            raise InvalidInputError(f"the command period must be > 0 [s], got {dt}")
        self.names = tuple(names)
        limits = nao.limits_of(self.names)
        self.lower: FloatArray = limits.lower
        self.upper: FloatArray = limits.upper
        self.max_step: FloatArray = limits.velocity * velocity_fraction * dt  # [rad] per command
        index = {n: i for i, n in enumerate(self.names)}
        hips = set(_HIP_JOINTS) <= set(index)
        self._hips = (index[_HIP_JOINTS[0]], index[_HIP_JOINTS[1]]) if hips else None
        self.interventions = 0
        self.limit_breaches = 0
        self.rate_breaches = 0

    def clip(self, desired: FloatArray, previous: FloatArray, count: bool = True) -> FloatArray:
        """(J,) the safe command nearest ``desired`` (J,) given the ``previous`` (J,) safe command;
        RHipYawPitch takes LHipYawPitch's value. Returns a new array; counts what it changed
        (unless ``count`` is false: a command already made safe, re-checked after a change)."""
        finite = np.isfinite(desired)
        q = np.where(finite, desired, previous)
        q = previous + np.clip(q - previous, -self.max_step, self.max_step)
        q = np.clip(q, self.lower, self.upper)
        if self._hips is not None:
            q[self._hips[1]] = q[self._hips[0]]
        if not count:
            return np.asarray(q)
        self.interventions += int(np.sum(np.abs(q - desired) > 1e-12) + np.sum(~finite))
        self.limit_breaches += int(np.sum((desired < self.lower) | (desired > self.upper)))
        self.rate_breaches += int(np.sum(np.abs(desired - previous) > self.max_step + 1e-12))
        return np.asarray(q)


class ViolationCounter:
    """:class:`Violations` of a run counted as its commands come, in time order (constant memory).

    Args:
        joint_names: (J,) the columns of the commands.
        dt: the command period [s].
    """

    def __init__(self, joint_names: Sequence[str], dt: float) -> None:
        self.lower, self.upper, speed = nao.limits_of(joint_names)
        self._max_step = speed * dt * (1 + 1e-9)
        self._previous: FloatArray | None = None
        self.limit = 0
        self.velocity = 0

    def add(self, commanded: FloatArray, measured: FloatArray) -> None:
        """Count (k, J) commanded and measured rows that follow the rows added before."""
        cmd = np.asarray(commanded, dtype=float)
        if len(cmd) == 0:
            return
        self.limit += int(np.sum((cmd < self.lower) | (cmd > self.upper) | ~np.isfinite(cmd)))
        self.limit += measured_outside(np.asarray(measured, dtype=float), self.lower, self.upper)
        rows = cmd if self._previous is None else np.concatenate([self._previous[None], cmd])
        self.velocity += int(np.sum(np.abs(np.diff(rows, axis=0)) > self._max_step))
        self._previous = cmd[-1].copy()

    def result(self) -> Violations:
        return Violations(self.limit, self.velocity)


def count_violations(
    joint_names: Sequence[str], commanded: FloatArray, measured: FloatArray, dt: float
) -> Violations:
    """Violations in a run's (N, J) commanded and measured joint angles, ``dt`` [s] apart (see
    :class:`Violations`)."""
    counter = ViolationCounter(joint_names, dt)
    counter.add(commanded, measured)
    return counter.result()


def measured_outside(measured: FloatArray, lower: FloatArray, upper: FloatArray) -> int:
    """Measured samples ((J,) or (N, J)) more than :data:`MEASURED_LIMIT_TOLERANCE_RAD` outside
    the (J,) limits ``lower``/``upper``."""
    tol = MEASURED_LIMIT_TOLERANCE_RAD
    return int(np.sum((measured < lower - tol) | (measured > upper + tol)))
