"""Walking on the kinematic virtual NAO: ``moveTo``, ``move``, ``moveToward`` move the robot frame's
pose in the world frame at a NAO's walk speeds (the joints keep their posture: no steps are
animated). With ``--physics`` every walk call is refused with NAOqi-style text: naoteleop has no
gait for the MuJoCo NAO, and a walk that only slid the base would lie about the physics.

Speeds: NAOqi's move config (``MaxStepX`` [m], ``MaxStepY`` [m], the feet's lateral distance
including the 0.1 m stance, ``MaxStepTheta`` [rad], ``MaxStepFrequency`` in [0, 1], documented
defaults 0.04, 0.14, 0.349, 1.0 and maxima 0.08, 0.16, 0.524, 1.0) with
:data:`STEP_RATE_HZ` steps a second at frequency 1: forward ``MaxStepX`` per step, sideways and
turning half of ``MaxStepY - 0.1`` and ``MaxStepTheta`` per step (one step of each pair leads).
Default top speeds: 0.1 m/s forward, 0.05 m/s sideways, 0.44 rad/s turning.
"""

from __future__ import annotations

import math
import time
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from naoteleop.robots.virtual_nao.core import Core, NaoqiError

STEP_RATE_HZ = 2.5  # [steps/s] at MaxStepFrequency 1 (a NAO's step lasts about 0.4 s)
STANCE_WIDTH_M = 0.1  # the feet's lateral distance standing (part of MaxStepY)
_CONFIG_NAMES = ("MaxStepX", "MaxStepY", "MaxStepTheta", "MaxStepFrequency", "StepHeight")
MOVE_CONFIG: dict[str, dict[str, float]] = {
    "Default": dict(zip(_CONFIG_NAMES, (0.04, 0.14, 0.349, 1.0, 0.02), strict=True)),
    "Max": dict(zip(_CONFIG_NAMES, (0.08, 0.16, 0.524, 1.0, 0.04), strict=True)),
    "Min": dict(zip(_CONFIG_NAMES, (0.001, 0.101, 0.001, 0.0, 0.005), strict=True)),
}
"""NAOqi's move config for NAO: {"Default" | "Max" | "Min": {parameter: value [m, rad, 1]}}."""
REACHED_M = 1e-4
REACHED_RAD = 1e-4


def move_config(which: str) -> list[list[Any]]:
    if which not in MOVE_CONFIG:
        raise NaoqiError(f"unknown move config {which!r}: valid are {', '.join(MOVE_CONFIG)}")
    return [[k, v] for k, v in MOVE_CONFIG[which].items()]


def _config(value: Any) -> dict[str, float]:
    """A move config (``[[name, value], ...]`` or ``{name: value}``) clipped into Min..Max."""
    out = dict(MOVE_CONFIG["Default"])
    if value is None:
        return out
    pairs = value.items() if isinstance(value, Mapping) else value
    for item in pairs:
        name, v = (item[0], item[1]) if not isinstance(value, Mapping) else item
        if name not in out:
            continue  # NAOqi accepts other walk parameters (TorsoWx, ...): nothing to do here
        f = float(v)
        if not math.isfinite(f):
            raise NaoqiError(f"move config {name} is not finite ({v})")
        out[name] = min(max(f, MOVE_CONFIG["Min"][name]), MOVE_CONFIG["Max"][name])
    return out


def top_speeds(config: Mapping[str, float]) -> np.ndarray:
    """(3,) top speeds (vx [m/s], vy [m/s], vtheta [rad/s]) of a move config."""
    rate = STEP_RATE_HZ * max(config["MaxStepFrequency"], 0.1)
    return np.array(
        [
            config["MaxStepX"] * rate,
            0.5 * (config["MaxStepY"] - STANCE_WIDTH_M) * rate,
            0.5 * config["MaxStepTheta"] * rate,
        ]
    )


def _wrap(angle: float) -> float:
    return (angle + math.pi) % (2.0 * math.pi) - math.pi


def _xyt(values: Sequence[Any], what: str) -> np.ndarray:
    v = np.array([float(x) for x in values])
    if v.shape != (3,) or not np.all(np.isfinite(v)):
        raise NaoqiError(f"{what} needs three finite numbers (x, y, theta), got {list(values)}")
    return v


class Walk:
    """The walk state (under ``core.lock``): a goal pose in the world (moveTo) or a velocity."""

    def __init__(self, core: Core) -> None:
        self.core = core
        self.goals: list[np.ndarray] = []  # world poses still to reach, in order
        self.velocity_cmd = np.zeros(3)  # robot-frame velocity of move/moveToward
        self.speeds = top_speeds(MOVE_CONFIG["Default"])
        self.current = np.zeros(3)
        core.step_hooks.append(self._step)

    def refuse_without_gait(self, method: str) -> None:
        if self.core.robot.has_contacts:  # a physical NAO: walking needs a gait
            raise NaoqiError(
                f"walking is not available with --physics: naoteleop has no gait for the MuJoCo NAO "
                f"({method} refused; the kinematic virtual NAO walks)"
            )
        with self.core.lock:
            legs_awake = bool(np.all(self.core.stiffness > 0.0))
        if not legs_awake:
            raise NaoqiError(f"{method}: the robot is not awake (stiffness 0): call wakeUp first")

    def _step(self, dt: float) -> None:  # under the lock, after each simulation step
        pose = self.core.base_pose
        v = np.zeros(3)
        if self.goals:
            goal = self.goals[0]
            c, s = math.cos(pose[2]), math.sin(pose[2])
            dx, dy = goal[0] - pose[0], goal[1] - pose[1]
            error = np.array([c * dx + s * dy, -s * dx + c * dy, _wrap(goal[2] - pose[2])])
            if abs(error[0]) < REACHED_M and abs(error[1]) < REACHED_M and abs(error[2]) < REACHED_RAD:
                self.core.base_pose = goal.copy()
                self.goals.pop(0)
            else:
                v = np.clip(error / dt, -self.speeds, self.speeds)
        elif np.any(self.velocity_cmd != 0.0):
            v = np.clip(self.velocity_cmd, -self.speeds, self.speeds)
        if np.any(v != 0.0):
            c, s = math.cos(pose[2]), math.sin(pose[2])
            self.core.base_pose = np.array(
                [
                    pose[0] + dt * (c * v[0] - s * v[1]),
                    pose[1] + dt * (s * v[0] + c * v[1]),
                    _wrap(pose[2] + dt * v[2]),
                ]
            )
        self.current = v

    def move_to(self, args: Sequence[Any]) -> None:
        """``(x, y, theta[, config])`` or ``([[x, y, theta], ...][, config])``; blocks until there."""
        self.refuse_without_gait("moveTo")
        if args and isinstance(args[0], (list, tuple)):
            steps = [_xyt(p, "moveTo") for p in args[0]]
            config = args[1] if len(args) > 1 else None
        else:
            if len(args) not in (3, 4):
                raise NaoqiError(
                    "moveTo takes (x, y, theta[, moveConfig]) or ([[x, y, theta], ...][, moveConfig])"
                )
            steps = [_xyt(args[:3], "moveTo")]
            config = args[3] if len(args) == 4 else None
        speeds = top_speeds(_config(config))
        with self.core.lock:
            pose = self.core.base_pose.copy()
            goals = []
            for step in steps:  # each relative to the robot frame where the previous one ends
                c, s = math.cos(pose[2]), math.sin(pose[2])
                pose = np.array(
                    [
                        pose[0] + c * step[0] - s * step[1],
                        pose[1] + s * step[0] + c * step[1],
                        _wrap(pose[2] + step[2]),
                    ]
                )
                goals.append(pose)
            self.goals, self.velocity_cmd, self.speeds = goals, np.zeros(3), speeds
        self.wait_finished()

    def move(self, args: Sequence[Any], normalized: bool) -> None:
        method = "moveToward" if normalized else "move"
        self.refuse_without_gait(method)
        if len(args) not in (3, 4):
            raise NaoqiError(f"{method} takes (x, y, theta[, moveConfig])")
        v = _xyt(args[:3], method)
        speeds = top_speeds(_config(args[3] if len(args) == 4 else None))
        if normalized:
            if np.any(np.abs(v) > 1.0):
                raise NaoqiError(f"moveToward: normalized velocities must be in [-1, 1], got {v.tolist()}")
            v = v * speeds
        with self.core.lock:
            self.goals, self.velocity_cmd, self.speeds = [], v, speeds

    def stop(self) -> None:
        with self.core.lock:
            self.goals, self.velocity_cmd = [], np.zeros(3)

    def active(self) -> bool:
        with self.core.lock:
            return bool(self.goals) or bool(np.any(self.velocity_cmd != 0.0))

    def velocity(self) -> list[float]:
        with self.core.lock:
            return [float(v) for v in self.current]

    def wait_finished(self, timeout_s: float = 120.0) -> None:
        """Block until no moveTo goal is left (a velocity walk never finishes by itself)."""
        deadline = time.monotonic() + timeout_s
        while not self.core.stopping.is_set() and time.monotonic() < deadline:
            with self.core.lock:
                if not self.goals:
                    return
            time.sleep(0.01)
