"""What a run watches and reports: falls (:class:`FallWatch`), one-leg lifts, the run's metrics and
violations."""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any, Literal

import numpy as np

from naoteleop import balance, safety
from naoteleop.balance.lifts import LiftMeter
from naoteleop.controller.config import TickInfo
from naoteleop.controller.tick import Controller
from naoteleop.filters import Flag
from naoteleop.retarget import retarget
from naoteleop.robots.base import RobotState
from naoteleop.runlog import RunLog
from naoteleop.skeleton import Motion, SkeletonFrame

FALL_TILT_DEG = 45.0


"""A torso inclined further than this [deg] has fallen (the run stops; ``naoteleop run`` exits 3)."""


FALL_TORSO_HEIGHT_M = 0.2


"""A torso lower than this above the floor [m] has fallen (NAO's stands at about 0.33 m; sitting
or kneeling it is lower than 0.2 m), where the backend measures it."""


def continuous_start(motion: Motion, window_s: float = 1.0) -> int:
    """Index of the first frame of the clip's continuous motion: 0, or, where the frames right
    after the first ones jump faster than a body moves (a T-pose calibration frame at the start of
    a mocap file, say, as :class:`~naoteleop.filters.JointGuard` sees it), the frame at which the
    guard accepts the motion again. The run starts there: the ready phase reaches that posture
    and tracking starts without a jump flag."""
    times = np.asarray(motion.times, dtype=float)
    n = max(int(np.searchsorted(times, times[0] + window_s)), 2)
    if len(motion) < 2:
        return 0
    flags = retarget(motion[:n], filter=None, human_leg_length=1.0).flags  # support unused here
    first = np.nonzero(flags & int(Flag.JUMP))[0]
    if len(first) == 0 or first[0] > 3:  # only a jump right after the start
        return 0
    k = int(first[0])
    while k < len(flags) and flags[k] & int(Flag.JUMP | Flag.HELD):
        k += 1
    return k if k < len(motion) else 0


def fall_reason(state: RobotState) -> str | None:
    """Why ``state`` is a fall (the backend's verdict, a tilt past :data:`FALL_TILT_DEG`, the torso
    below :data:`FALL_TORSO_HEIGHT_M`), or None if the robot stands."""
    tilt = state.tilt_deg
    if math.isfinite(tilt) and tilt > FALL_TILT_DEG:
        return f"torso tilted {tilt:.0f} deg (more than {FALL_TILT_DEG:.0f})"
    height = state.extra.get("torso_height_m")
    if height is not None and math.isfinite(height) and height < FALL_TORSO_HEIGHT_M:
        return f"torso {100 * height:.0f} cm above the floor (less than {100 * FALL_TORSO_HEIGHT_M:.0f})"
    if state.fell:
        return "the backend reports a fall (a body other than a sole on the floor)"
    return None


class FallWatch:
    """The first fall of a run, in whichever phase it happens (getting ready, tracking, stopping):
    a robot that falls while it eases to the safe posture has fallen as much as one that falls
    while tracking (metrics ``fell``, ``fell_at_s``, ``fall_reason``, ``fall_phase``).

    Attributes:
        t: the run time of the next tick of the stop phase [s] (the run sets it to the end of
            its log before the stop; the ready phase's ticks count as time 0).
    """

    def __init__(self) -> None:
        self.fell = False
        self.t = 0.0
        self._first: dict[str, Any] = {}

    def check(self, state: RobotState, t: float, phase: Literal["ready", "track", "stop"]) -> bool:
        """Look at ``state`` (read at run time ``t`` [s] in ``phase``); True if the robot has fallen."""
        reason = fall_reason(state)
        if reason is not None and not self.fell:
            self.fell = True
            where = {"ready": " while getting ready", "track": "", "stop": " while stopping"}[phase]
            self._first = {"fell_at_s": t, "fall_reason": reason + where, "fall_phase": phase}
        return reason is not None

    def metrics(self) -> dict[str, Any]:
        """{"fell": bool, and for a fall "fell_at_s", "fall_reason", "fall_phase"}."""
        return {"fell": self.fell, **self._first}


def _watch_lifts(
    lifts: LiftMeter,
    t: float,
    controller: Controller,
    info: TickInfo,
    readings: Mapping[str, float],
    fresh: SkeletonFrame | None,
) -> bool:
    """Feed the tick to ``lifts`` (:class:`naoteleop.balance.lifts.LiftMeter`: the person's
    ankles from the freshest skeleton frame, world z over their leg length); True if the balance
    limited something this tick (a delayed shift, a refused foot held down)."""
    detector = getattr(controller.retargeter, "detector", None)
    if fresh is not None and detector is not None:
        left, right = fresh.joints.get("left_foot"), fresh.joints.get("right_foot")
        if (
            left is not None
            and right is not None
            and fresh.is_valid("left_foot")
            and fresh.is_valid("right_foot")
        ):
            dz = float(left[2] - right[2]) / detector.leg_length
            if math.isfinite(dz):
                lifts.person_dz = (-dz, dz) if controller.config.mirror else (dz, -dz)
    frame = controller.frame
    if frame is not None and info.mode == "track":
        lifts.add(t, frame.support, lifts.person_dz, lambda side: balance.sole_clearances(readings, side))
    balancer = controller.balancer
    return controller.arm_scale < 1.0 or (balancer is not None and balancer.limiting)


def _lift_metrics(lifts: LiftMeter, controller: Controller, limited_s: float) -> dict[str, Any]:
    """``lift_latency_s`` (per one-leg period of the person, None = no lift), ``refused_lifts``
    (those periods without a lift plus the lifts the balance aborted) and ``limited_s``."""
    latencies = lifts.latencies()
    aborted = controller.balancer.refused_lifts if controller.balancer is not None else 0
    return {
        "lift_latency_s": latencies,
        "refused_lifts": sum(x is None for x in latencies) + aborted,
        "limited_s": limited_s,
    }


def _foot_clearance(state: RobotState, angles: Mapping[str, float], support: str) -> float:
    """Height of the higher sole above the floor [m]: the simulator's reading where there is one,
    else from FK with the supporting sole flat on the floor (the left one in double support)."""
    if "left_sole_height_m" in state.extra and "right_sole_height_m" in state.extra:
        return max(float(state.extra["left_sole_height_m"]), float(state.extra["right_sole_height_m"]))
    return max(balance.sole_clearances(angles, support).values())


def run_metrics(log: RunLog) -> dict[str, Any]:
    """The run's ``metrics.json`` content (:func:`naoteleop.report.compute_metrics` plus the run's
    own counts)."""
    from naoteleop import report

    keys = (
        "source", "backend", "solver", "gain", "damping", "leg_gain", "leg_damping", "preset", "rate_hz",
        "feed_forward", "look_ahead", "look_ahead_s",
        "limit_violations", "velocity_violations", "fell", "max_foot_clearance_m", "dropped_frames",
        "lost_ticks", "eased_ticks", "tracked_fraction", "safety_interventions", "wall_s", "imitation_error",
        "fell_at_s", "fall_reason", "fall_phase", "skipped_leading_frames", "lift_latency_s",
        "refused_lifts", "limited_s",
    )  # fmt: skip
    return report.compute_metrics(log, **{k: log.meta[k] for k in keys if k in log.meta})


def violations(log: RunLog, dt: float) -> dict[str, int]:
    """:func:`naoteleop.safety.count_violations` of a log, as metrics."""
    counts = safety.count_violations(log.joint_names, log.commanded, log.measured, dt)
    return {"limit_violations": counts.limit, "velocity_violations": counts.velocity}


class _ErrorStats:
    """Running rms and max of a distance per chain (constant memory)."""

    def __init__(self) -> None:
        self._sq: dict[str, float] = {}
        self._count: dict[str, int] = {}
        self._max: dict[str, float] = {}

    def add(self, chain: str, error_m: float) -> None:
        self._sq[chain] = self._sq.get(chain, 0.0) + error_m * error_m
        self._count[chain] = self._count.get(chain, 0) + 1
        self._max[chain] = max(self._max.get(chain, -math.inf), error_m)

    def summary(self) -> dict[str, dict[str, float]]:
        return {
            chain: {"rms_error_m": math.sqrt(self._sq[chain] / n), "max_error_m": self._max[chain]}
            for chain, n in self._count.items()
        }
