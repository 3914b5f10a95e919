"""A kinematic NAO: joints follow their targets at up to their velocity limits, nothing falls.

Useful to check a pipeline without physics; the torso is assumed upright and both soles on
the floor.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from naoteleop import nao
from naoteleop.robots.base import Robot, RobotState, check_fraction, indexed_targets


class KinematicRobot(Robot):
    """Joint angles move toward the commanded targets, each at most ``velocity * fraction`` per
    second; the state is exact (no sensor noise)."""

    name = "kinematic"
    simulated = True
    can_fall = False

    def __init__(self, initial: Mapping[str, float] | None = None) -> None:
        start = dict(nao.STAND_INIT if initial is None else initial)
        self._names = nao.BODY_JOINTS
        self._q = np.array([start.get(n, 0.0) for n in self._names], dtype=float)
        lower = np.array([nao.JOINTS[n].lower for n in self._names])
        upper = np.array([nao.JOINTS[n].upper for n in self._names])
        self._q = np.clip(self._q, lower, upper)
        self._target = self._q.copy()
        self._speed = np.array([nao.JOINTS[n].velocity for n in self._names])
        self._fraction = 1.0
        self._index = {n: i for i, n in enumerate(self._names)}
        self._time_s = 0.0

    def read(self) -> RobotState:
        angles = dict(zip(self._names, self._q.tolist(), strict=True))
        return RobotState(time_s=self._time_s, angles=angles, foot_force_n={"left": 26.0, "right": 26.0})

    def command(self, angles: Mapping[str, float], fraction_max_speed: float = 1.0) -> None:
        fraction = check_fraction(fraction_max_speed)
        for i, value in indexed_targets(angles, self._index):
            self._target[i] = value
        self._fraction = fraction

    def advance(self, dt: float) -> None:
        max_step = self._speed * self._fraction * dt
        self._q = self._q + np.clip(self._target - self._q, -max_step, max_step)
        self._time_s += dt
