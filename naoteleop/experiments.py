"""The balance experiments: stand still, raise the left leg, raise the right leg.

``run_experiment(name, backend=..., solver=..., out_dir=...)`` drives a robot backend with the
:class:`naoteleop.balance.Balancer` in the loop at 100 Hz and writes ``out_dir/metrics.json``
(and ``out_dir/timeseries.npz``: per tick ``t``, ``tilt_deg``, ``margin_m``, ``swing_height_m``,
``single``, ..., and on a simulator the ground truth ``com_world_xy`` (N, 2) and
``support_points_xy`` (N, 8, 2) the supporting soles' contact points, NaN-padded [m]).

* ``stand``: 10 s in double support at the start posture.
* ``left-leg-raise`` (stand on the right foot) / ``right-leg-raise`` (stand on the left foot):
  stand 1 s; request single support (the balancer shifts the CoM over the support foot first);
  lift the swing sole 4.5 cm; hold 2.5 s on one foot; request double support (the foot is put
  down, then the CoM goes back to the middle); stand 1 s.

The start posture, :data:`START_POSTURE`, is :data:`naoteleop.nao.STAND_INIT` (NAO's StandInit
with the ankles set so that the soles are flat under an upright torso).

Metrics (metrics.json):
    name, backend, solver, gain, damping, duration_s;
    fell: torso past 45 degrees or anything but a sole on the floor (MuJoCo; always false on the
        kinematic backend, which cannot fall);
    max_torso_tilt_deg: largest torso inclination from the vertical (None where the backend does
        not measure it: the kinematic one);
    max_tilt_change_deg: largest rotation of the torso's z axis away from its start direction
        (None where not measured);
    min_com_margin_m: smallest signed margin of the CoM projection to the support polygon during
        single support (MuJoCo: the simulator's whole-body CoM and the support sole's contact
        polygon in the world; kinematic: FK with the support sole flat on the floor);
    min_com_margin_all_m: the same over the whole run (polygon of the feet in support);
    single_support_s: time the balancer spent in single support;
    swing_above_3cm_s: time the swing sole's lowest corner was 3 cm or more above the floor;
    max_foot_clearance_m: the largest height of the swing sole's lowest corner over the floor;
    limit_violations: balancer commands outside the joint limits plus measured samples more than
        :data:`naoteleop.safety.MEASURED_LIMIT_TOLERANCE_RAD` outside (MuJoCo's limits are soft);
    rate_violations: balancer commands further than ``velocity * dt`` from the previous command
        (both counted by :class:`naoteleop.safety.SafetyLayer` before it makes the command safe);
    phases: the sequence of balancer phases visited; wall_s, real_time_factor.
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from naoteleop import balance, nao, rotations, safety
from naoteleop.errors import InvalidInputError, UnknownNameError
from naoteleop.nao import FloatArray
from naoteleop.robots import make_robot
from naoteleop.robots.base import Robot, RobotState

EXPERIMENTS: tuple[str, ...] = ("stand", "left-leg-raise", "right-leg-raise")
EXPERIMENT_BACKENDS: tuple[str, ...] = ("kinematic", "mujoco")
DT_S = 0.01
MEASURED_LIMIT_TOLERANCE_RAD = safety.MEASURED_LIMIT_TOLERANCE_RAD
LIFT_HEIGHT_M = 0.045
HOLD_S = 2.5
STAND_S = 10.0
SWING_SPEED_MPS = 0.08


def start_posture() -> dict[str, float]:
    """A copy of :data:`naoteleop.nao.STAND_INIT` (the soles flat under an upright torso)."""
    return dict(nao.STAND_INIT)


START_POSTURE: dict[str, float] = start_posture()


class _Script:
    """The requested support and swing offset over time for one experiment (a tiny state machine
    driven by the balancer's reported phase, so that the hold time counts from the lift)."""

    def __init__(self, name: str) -> None:
        self.name = name
        self.support = {"stand": "double", "left-leg-raise": "right", "right-leg-raise": "left"}[name]
        self.stage = "stand"
        self.stage_t0 = 0.0
        self.single_t0: float | None = None

    def __call__(self, t: float, phase: str) -> tuple[str, FloatArray | None, bool]:
        """(requested support, swing offset, finished) at time ``t`` [s], given the balancer's phase."""
        if self.name == "stand":
            return "double", None, t >= STAND_S
        if self.stage == "stand":
            if t >= 1.0:
                self.stage, self.stage_t0 = "raise", t
            return "double", None, False
        if self.stage == "raise":
            if phase == "single" and self.single_t0 is None:
                self.single_t0 = t
            if self.single_t0 is not None and t - self.single_t0 >= HOLD_S + LIFT_HEIGHT_M / SWING_SPEED_MPS:
                self.stage, self.stage_t0 = "lower", t
            return self.support, np.array([0.0, 0.0, LIFT_HEIGHT_M]), t - self.stage_t0 > 12.0
        if self.stage == "lower":
            if phase == "stand":
                self.stage, self.stage_t0 = "final", t
            return "double", None, t - self.stage_t0 > 8.0
        return "double", None, t - self.stage_t0 >= 1.0


def run_experiment(
    name: str,
    *,
    backend: str = "kinematic",
    solver: str = "dq",
    out_dir: Path | str | None = None,
    gain: float | None = None,
    damping: float | None = None,
    robot_options: Mapping[str, Any] | None = None,
) -> dict[str, Any]:
    """Run experiment ``name`` (one of :data:`EXPERIMENTS`) and return its metrics (see the module
    docstring); also written to ``out_dir/metrics.json`` when ``out_dir`` is given.

    Args:
        name: ``"stand"``, ``"left-leg-raise"`` or ``"right-leg-raise"``.
        backend: ``"kinematic"`` or ``"mujoco"``.
        solver: ``"dq"`` or ``"matrix"`` (the static balance's leg IK) or ``"wb"`` (the
            whole-body QP, :class:`naoteleop.wholebody.WholeBodyBalancer`).
        out_dir: folder for metrics.json and timeseries.npz (created).
        gain, damping: IK gain K [1/s] and damping k [m]; ``None`` = the defaults.
        robot_options: extra keyword options of the backend (e.g. ``frames_dir`` for MuJoCo).
    """
    if name not in EXPERIMENTS:
        raise UnknownNameError("experiment", name, EXPERIMENTS)
    if backend not in EXPERIMENT_BACKENDS:
        raise UnknownNameError("experiment backend", backend, EXPERIMENT_BACKENDS)
    balancer: Any
    if solver == "wb":  # the whole-body QP behind the balancer's API
        from naoteleop.wholebody import WholeBodyBalancer

        balancer = WholeBodyBalancer(DT_S, gain=gain, swing_speed_mps=SWING_SPEED_MPS)
    else:
        balancer = balance.Balancer(
            solver=solver, dt=DT_S, gain=gain, damping=damping, swing_speed_mps=SWING_SPEED_MPS
        )
    options = dict(robot_options or {})
    robot = make_robot(backend, initial=START_POSTURE, **options)
    try:
        metrics, series = _run(robot, balancer, name, backend)
    finally:
        robot.close()
    metrics.update(
        name=name,
        backend=backend,
        solver=solver,
        gain=balancer.gain,
        damping=balancer.damping,
    )
    if out_dir is not None:
        out = Path(out_dir)
        out.mkdir(parents=True, exist_ok=True)
        (out / "metrics.json").write_text(json.dumps(metrics, indent=2, sort_keys=True) + "\n")
        np.savez_compressed(out / "timeseries.npz", **series)
    return metrics


def _run(robot: Robot, balancer: Any, name: str, backend: str) -> tuple[dict[str, Any], dict[str, Any]]:
    names = nao.BODY_JOINTS
    layer = safety.SafetyLayer(names, DT_S, velocity_fraction=1.0)
    physics = robot.has_ground_truth
    script = _Script(name)

    state = robot.read()
    balancer.reset(state.angles)
    command = np.array([START_POSTURE[n] for n in names])
    z0 = _torso_z_axis(state)
    swing = {"left-leg-raise": "left", "right-leg-raise": "right"}.get(name)

    rows: dict[str, list[Any]] = {
        k: [] for k in ("t", "tilt_deg", "tilt_change_deg", "margin_m", "swing_height_m", "single")
    }
    phases: list[str] = []
    truth: dict[str, list[FloatArray]] = {"com_world_xy": [], "support_points_xy": []}  # ground truth
    fell = False
    measured_violations = 0
    single_ticks = 0
    above_ticks = 0
    margins_single: list[float] = []
    margins_all: list[float] = []
    max_clearance = 0.0
    phase, support = "stand", "double"
    t0_wall = time.perf_counter()
    t = 0.0
    finished = False
    while not finished:
        request, offset, finished = script(t, phase)
        out = balancer.update(state.angles, request, offset, *(state.tilt or (None, None)))
        phase, support = out.phase, out.support
        if not phases or phases[-1] != phase:
            phases.append(phase)
        desired = command.copy()
        for i, n in enumerate(names):
            if n in out.leg_angles:
                desired[i] = out.leg_angles[n]
        # The balancer promises finite commands, limits and rates itself: the safety layer counts
        # its breaches while it makes the command safe whatever it returned.
        if not np.all(np.isfinite(desired)):
            raise InvalidInputError(f"experiment {name}: non-finite command at t={t:.2f} s")
        command = layer.clip(desired, command)
        robot.command(dict(zip(names, command.tolist(), strict=True)))
        robot.advance(DT_S)
        t += DT_S
        state = robot.read()

        measured = np.array([state.angles[n] for n in names])
        measured_violations += safety.measured_outside(measured, layer.lower, layer.upper)
        fell = fell or state.fell
        if physics:
            margin = robot.ground_truth_margin(support)
            truth["com_world_xy"].append(robot.ground_truth_com()[:2])
            points = np.full((8, 2), np.nan)
            contact = robot.ground_truth_contacts(support)
            points[: len(contact)] = contact
            truth["support_points_xy"].append(points)
            heights = {s: float(state.extra[f"{s}_sole_height_m"]) for s in ("left", "right")}
            tilt_deg = float(state.extra["tilt_deg"])
        else:
            margin = balance.stability(state.angles, support).margin_m
            heights = balance.sole_clearances(state.angles, support)
            tilt_deg = state.tilt_deg
        z = _torso_z_axis(state)
        change_deg = (
            math.nan if z is None or z0 is None else float(np.rad2deg(np.arccos(np.clip(z @ z0, -1.0, 1.0))))
        )
        margins_all.append(margin)
        single = support in ("left", "right")
        if single:
            single_ticks += 1
            margins_single.append(margin)
        swing_h = heights[swing] if swing is not None else max(heights.values())
        if swing is not None:
            max_clearance = max(max_clearance, swing_h)
            if swing_h >= 0.03:
                above_ticks += 1
        for key, value in (
            ("t", t), ("tilt_deg", tilt_deg), ("tilt_change_deg", change_deg), ("margin_m", margin),
            ("swing_height_m", swing_h), ("single", single),
        ):  # fmt: skip
            rows[key].append(value)
        if fell and physics:
            break
    wall = time.perf_counter() - t0_wall
    metrics: dict[str, Any] = {
        "fell": bool(fell),
        "duration_s": round(t, 6),
        "max_torso_tilt_deg": _finite_max(rows["tilt_deg"]),
        "max_tilt_change_deg": _finite_max(rows["tilt_change_deg"]),
        "min_com_margin_m": float(min(margins_single)) if margins_single else None,
        "min_com_margin_all_m": float(min(margins_all)),
        "single_support_s": round(single_ticks * DT_S, 6),
        "swing_above_3cm_s": round(above_ticks * DT_S, 6),
        "max_foot_clearance_m": float(max_clearance),
        "limit_violations": layer.limit_breaches + measured_violations,
        "rate_violations": layer.rate_breaches,
        "phases": phases,
        "wall_s": wall,
        "real_time_factor": t / wall if wall > 0 else None,
    }
    series = {k: np.asarray(v) for k, v in rows.items()}
    series.update({k: np.asarray(v) for k, v in truth.items() if v})
    return metrics, series


def _finite_max(values: list[float]) -> float | None:
    """The largest finite value, or None where there is none (the quantity was not measured)."""
    finite = [v for v in values if math.isfinite(v)]
    return float(max(finite)) if finite else None


def _torso_z_axis(state: RobotState) -> FloatArray | None:
    """(3,) the torso's z axis in the world frame (no yaw), or None where it is not measured."""
    tilt = state.tilt
    if tilt is None:
        return None
    R = rotations.rotation_from_tilt(*tilt)
    return np.asarray(R[:, 2])
