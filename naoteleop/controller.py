"""The teleoperation controller: one tick = freshest skeleton frame in, one safe joint command out.

Per tick (default 100 Hz, NAO's DCM period): take the freshest skeleton frame (older ones are
dropped, as the seed's queue of one did), retarget it (:class:`naoteleop.retarget.Retargeter`),
move each arm target to the closest point the arm can reach (:meth:`Controller.reachable`), run
the static balance on the legs (:class:`naoteleop.balance.Balancer`) and one IK step on each arm
(:func:`naoteleop.ik.step`, the seed's law with the target velocity fed forward), and pass the
result through the safety layer. A chain whose joints were not tracked in a frame keeps its
previous target; before the clip starts the robot moves (slowly) to the first frame's posture.

Safety is the controller's, not the backend's:

* every command is finite, inside the joint limits and within ``velocity_fraction`` of each
  joint's velocity limit (a rate limit against the previous command); L/RHipYawPitch are equal;
* tracking loss (no valid frame) holds the last posture; after ``loss_timeout_s`` the robot eases
  to the safe posture (StandInit, double support) until tracking comes back;
* :func:`run` wakes the robot before reading the posture it starts from, and always ends by
  easing to the safe posture, whatever stopped it (end of input, Ctrl-C, a backend error): on
  one foot the balance first puts the other foot down; on a robot that can fall the balance then
  keeps holding the legs while the rest eases to StandInit; then it closes the backend (a real
  robot then rests). Every phase moves the robot through one :func:`drive` step.
* the run log streams to ``RunOptions.log_dir`` (:class:`naoteleop.runlog.RunLogWriter`): the
  memory a run needs does not grow with its length.

This module is over 500 lines: the run loop (:func:`run`, :func:`drive`, getting ready, the safe
stop) still lives beside the tick while the live-input, browser-view and NAOqi work land in it;
it is the next thing to move to a module of its own.

Gains: :data:`PRESETS` keep the seed's K (10 /s, and 3 /s for the low-gain set) with the damping
k = 0.01 m; README.md ("Gains") says why, with the measurements.
"""

from __future__ import annotations

import itertools
import math
import time
from collections.abc import Callable, Iterable, Iterator, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal, Protocol

import numpy as np

from naoteleop import balance, ik, kinematics, nao, safety, wholebody
from naoteleop.balance.lifts import LiftMeter
from naoteleop.errors import BackendError, InvalidInputError, UnknownNameError
from naoteleop.filters import Flag
from naoteleop.nao import FloatArray
from naoteleop.reach import ArmReach
from naoteleop.retarget import Retargeter, TargetFrame, retarget
from naoteleop.robots.base import Robot, RobotState
from naoteleop.runlog import RunLog, RunLogWriter
from naoteleop.skeleton import Motion, SkeletonFrame

ARM_CHAINS: tuple[str, ...] = ("LArm", "RArm")
LEG_CHAINS: tuple[str, ...] = ("LLeg", "RLeg")
JOINT_NAMES: tuple[str, ...] = nao.BODY_JOINTS

ROBOT_SOLVER: Literal["naoqi"] = "naoqi"
"""The solver that leaves the arms' IK to the robot (``ALMotion.setPositions``); naoteleop's own
matrix IK then serves where the controller still needs one (the ready posture, the legs)."""

Solver = Literal["dq", "matrix", "wb", "naoqi"]
SOLVERS: tuple[Solver, ...] = (*ik.SOLVERS, "wb", ROBOT_SOLVER)
"""The control solvers: the seed's per-limb ``dq`` and ``matrix`` (with the static balance on the
legs), the whole-body QP ``wb`` (:mod:`naoteleop.wholebody`: all joints in one problem), and
``naoqi``, the robot's own Cartesian control for the arms (with the static balance on the legs)."""

PRESETS: dict[str, dict[str, tuple[float, float]]] = {
    # name: {solver: (gain K [1/s], damping k [m])}; wb's damping is its QP's own (not k)
    "seed": {"dq": (10.0, 0.01), "matrix": (10.0, 0.0), "wb": (10.0, 0.0)},
    "low": {"dq": (3.0, 0.01), "matrix": (3.0, 0.0), "wb": (3.0, 0.0)},
}
"""The seed's gain sets, K = 10 /s and a low-gain K = 3 /s (see the module docstring on k)."""


def check_solver(solver: str) -> None:
    """Raise :class:`UnknownNameError` unless ``solver`` is one of :data:`SOLVERS`."""
    if solver not in SOLVERS:
        raise UnknownNameError("solver", solver, SOLVERS)


SAFE_POSTURE: dict[str, float] = dict(nao.STAND_INIT)


def own_solver(solver: str) -> str:
    """The IK method (or preset entry) naoteleop itself uses for ``solver``: ``"matrix"`` for the
    robot's own IK, the solver itself otherwise."""
    return "matrix" if solver == ROBOT_SOLVER else solver


def preset(name: str, solver: str) -> tuple[float, float]:
    """(gain, damping) of a preset for a solver."""
    check_solver(solver)
    solver = own_solver(solver)
    if name not in PRESETS:
        raise UnknownNameError("gain preset", name, PRESETS)
    return PRESETS[name][solver]


@dataclass(frozen=True)
class ControllerConfig:
    """Options of the controller.

    Attributes:
        solver: ``"dq"``, ``"matrix"``, ``"wb"`` (see :data:`SOLVERS`) or ``"naoqi"`` (the arms'
            targets go to the robot's own Cartesian control, a backend with ``set_positions``;
            the legs keep the balance).
        gain: K [1/s]; ``None`` = the ``preset``'s.
        damping: k [m] of the dq solver; ``None`` = the ``preset``'s.
        preset: ``"seed"`` or ``"low"`` (see :data:`PRESETS`).
        rate_hz: control rate [Hz].
        feed_forward: feed the targets' velocity forward (eq. 2.33's term the seed set to zero).
        balance: run the static balance on the legs (else the legs follow their targets by IK,
            HipYawPitch held). The ``wb`` solver always keeps its CoM constraint.
        velocity_fraction: commands move each joint at most this fraction of its speed limit.
        loss_timeout_s: hold the posture this long without a valid frame, then ease to safety.
        ease_speed_rad_s: joint speed used when easing to the safe posture [rad/s].
        ease_accel_rad_s2: joint acceleration of the easing profile [rad/s^2].
        mirror: mirror mode of the retargeting (the robot moves like the person's mirror image).
        pinv_ratio: the ``matrix`` arms' singular-value damping ratio
            (:data:`naoteleop.ik.MATRIX_DAMPING_RATIO`; 0 = the seed's pure Moore-Penrose law).
        balance_method: ``"capture"`` (the planned CoM shift and the capture-point safety on the
            seed's static balance) or ``"static"`` (the seed's alone); see
            :mod:`naoteleop.balance.balancer`.
    """

    solver: Solver = "dq"
    gain: float | None = None
    damping: float | None = None
    preset: str = "seed"
    rate_hz: float = 100.0
    feed_forward: bool = True
    balance: bool = True
    velocity_fraction: float = 0.9
    loss_timeout_s: float = 0.5
    ease_speed_rad_s: float = 1.0
    ease_accel_rad_s2: float = 2.0
    mirror: bool = False
    pinv_ratio: float = ik.MATRIX_DAMPING_RATIO
    balance_method: str = "capture"

    def __post_init__(self) -> None:
        check_solver(self.solver)
        if self.balance_method not in balance.METHODS:
            raise UnknownNameError("balance method", self.balance_method, balance.METHODS)
        preset(self.preset, self.solver)
        for name in (
            "rate_hz",
            "velocity_fraction",
            "loss_timeout_s",
            "ease_speed_rad_s",
            "ease_accel_rad_s2",
        ):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise InvalidInputError(f"controller option {name} must be > 0, got {value}")
        if self.velocity_fraction > 1.0:
            raise InvalidInputError(f"velocity_fraction must be <= 1, got {self.velocity_fraction}")
        if not (math.isfinite(self.pinv_ratio) and self.pinv_ratio >= 0):
            raise InvalidInputError(f"controller option pinv_ratio must be >= 0, got {self.pinv_ratio}")
        for name in ("gain", "damping"):
            value = getattr(self, name)
            if value is not None and not (math.isfinite(value) and value >= 0):
                raise InvalidInputError(f"controller option {name} must be >= 0, got {value}")

    @property
    def ik_solver(self) -> ik.Method:
        """The per-limb IK method naoteleop runs where it needs one (the ready posture, the legs,
        the balance): ``"matrix"`` for ``naoqi`` (:func:`own_solver`), ``"dq"`` for ``wb``."""
        if self.solver == "wb":
            return "dq"
        return "dq" if own_solver(self.solver) == "dq" else "matrix"

    @property
    def dt(self) -> float:
        return 1.0 / self.rate_hz

    @property
    def gains(self) -> tuple[float, float]:
        """(gain K [1/s], damping k [m]) in force."""
        gain, damping = preset(self.preset, self.solver)
        return (
            gain if self.gain is None else float(self.gain),
            damping if self.damping is None else float(self.damping),
        )


@dataclass
class TickInfo:
    """What one tick decided, for logs and reports."""

    mode: str  # "track" | "hold" | "ease" | "ready"
    targets: dict[str, FloatArray]  # chain -> (3,) this tick's goal, torso frame [m]
    support: str  # the balance's support state ("double" if balance is off)
    com_xy: FloatArray = field(default_factory=lambda: np.zeros(2))
    polygon: FloatArray = field(default_factory=lambda: np.zeros((0, 2)))
    com_margin_m: float = float("nan")


class Controller:
    """Explicit-state teleoperation controller; see the module docstring.

    Args:
        config: the options.
        initial_angles: the robot's measured posture at the start {joint: rad}.
        has_imu: the backend measures the torso inclination (else the balance assumes flat soles).
    """

    def __init__(self, config: ControllerConfig, initial_angles: Mapping[str, float], has_imu: bool) -> None:
        self.config = config
        self.has_imu = has_imu
        self.gain, self.damping = config.gains
        self.safety = safety.SafetyLayer(JOINT_NAMES, config.dt, config.velocity_fraction)
        self.lower, self.upper = self.safety.lower, self.safety.upper
        self.index = {n: i for i, n in enumerate(JOINT_NAMES)}
        self.slices = {
            c: np.array([self.index[n] for n in nao.joint_names(c)]) for c in (*ARM_CHAINS, *LEG_CHAINS)
        }
        start = np.array([float(initial_angles.get(n, SAFE_POSTURE[n])) for n in JOINT_NAMES])
        if not np.all(np.isfinite(start)):
            raise InvalidInputError("the robot's initial joint angles are not finite")
        self.q = np.clip(start, self.lower, self.upper)
        self.safe = np.array([SAFE_POSTURE[n] for n in JOINT_NAMES])
        self.retargeter = Retargeter(mirror=config.mirror)
        self.wholebody: wholebody.WholeBody | None = None
        # the per-limb IK law (the wb solver's reachable targets and ready posture use dq)
        self.ik_method: ik.Method = config.ik_solver
        if config.solver == "wb":
            self.wholebody = wholebody.WholeBody(
                self.q,
                wholebody.WholeBodyConfig(
                    dt=config.dt, velocity_fraction=config.velocity_fraction, hand_gain=self.gain
                ),
            )
        self._wb_stepped = False  # the wb solver has stood on one foot
        self.balancer = (
            balance.Balancer(self.ik_method, config.dt, gain=None, damping=None, method=config.balance_method)
            if config.balance and self.wholebody is None
            else None
        )
        if self.balancer is not None:
            self.balancer.reset(self._angles(self.q))
        self.frame: TargetFrame | None = None  # the freshest valid targets
        self.frame_period = 1.0 / 30.0  # [s], measured from the frames' times
        self.reach_q = {c: self.q[self.slices[c]].copy() for c in ARM_CHAINS}  # the closest points'
        # postures [rad] (ArmReach's; :meth:`reachable`) and their joint velocity [rad/s]
        self.reach = ArmReach(
            q={c: q.copy() for c, q in self.reach_q.items()},
            posture_cost_m_rad=REACH_BASIN_COST_M / 1.5,
            max_posture_cost_m=REACH_BASIN_COST_M,
        )
        self.reach_velocity = {c: np.zeros(len(q)) for c, q in self.reach_q.items()}
        self.reach_limited = False
        self.arm_scale = 1.0  # the capture-point safety's factor on this tick's arm steps
        self._ease_velocity = np.zeros_like(self.q)  # (J,) [rad/s] of the last easing tick
        self._ease_last = np.full_like(self.q, np.nan)  # (J,) its output (NaN: none yet)
        self.raw_points: dict[str, FloatArray] = {}
        self.frame_velocity = {c: np.zeros(3) for c in nao.CHAINS}
        self.last_valid_t = -math.inf
        self.frame_t = -math.inf  # controller time of the freshest frame [s]
        leg_joints = {n for c in LEG_CHAINS for n in nao.joint_names(c)}
        self._upper_body = np.array([i for i, n in enumerate(JOINT_NAMES) if n not in leg_joints])
        self.stance: dict[str, FloatArray] | None = None  # the person's standing targets
        self.nominal_soles = {
            chain: kinematics.fk_matrix(chain, self.q[self.slices[chain]])[:3, 3] for chain in LEG_CHAINS
        }

    def measured_angles(self, state: RobotState) -> dict[str, float]:
        """The measured angles, with the last command standing in for a joint that is missing or
        not finite in ``state`` (a sensor glitch must not reach the balance as NaN)."""
        angles = self._angles(self.q)
        for name, value in state.angles.items():
            if name in self.index and math.isfinite(value):
                angles[name] = float(value)
        return angles

    def _angles(self, q: FloatArray) -> dict[str, float]:
        return dict(zip(JOINT_NAMES, q.tolist(), strict=True))

    # --- inputs --------------------------------------------------------------------------------

    def reachable(self, frame: TargetFrame) -> TargetFrame:
        """``frame`` with each arm target moved to the closest point the arm can reach (the raw
        targets are kept in :attr:`raw_points`; metrics call the error against them the
        ``imitation_error``, against the reachable ones the tracking error).

        The seed's rescaling keeps a target within the arm's length but not within its joint
        limits: a person raises an arm sideways to 90 degrees, NAO's ShoulderRoll stops at 76.
        The closest reachable point and its posture come from :class:`naoteleop.reach.ArmReach`
        (warm-started from the arm's last command, with a workspace table against local minima,
        branch flips rate-limited), whatever the control solver, so that all are measured against
        one reference; :attr:`reach_q` keeps the postures (the tick pulls the arm toward them
        where the target is out of reach, see :meth:`arm_step`).
        """
        # warm-started from the last solution, staying near the arm's own posture
        arm = {c: self.q[self.slices[c]].copy() for c in ARM_CHAINS}
        points, self.reach_limited = self.reach.update(frame.time, dict(frame.points), prefer=arm)
        for chain in ARM_CHAINS:
            self.reach_q[chain] = self.reach.q[chain].copy()
        self.raw_points = dict(frame.points)
        return TargetFrame(
            frame.time, {**frame.points, **points}, frame.support, frame.valid, frame.flags,
            frame.foot_offset, frame.chain_valid,
        )  # fmt: skip

    def observe(self, t: float, frame: TargetFrame) -> None:
        """Take a new retargeted frame at controller time ``t`` [s].

        A chain whose joints were not tracked in this frame keeps its previous target (and stops
        moving); a frame in which no chain was tracked is ignored (tracking loss)."""
        fresh = [c for c in nao.CHAINS if frame.is_chain_valid(c)]
        if not fresh:
            return
        previous = self.frame
        if previous is not None and len(fresh) < len(nao.CHAINS):
            held = {
                c: (frame.points[c] if c in fresh else self.raw_points.get(c, previous.points[c]))
                for c in nao.CHAINS
            }
            frame = TargetFrame(
                frame.time,
                held,
                frame.support,
                frame.valid,
                frame.flags,
                frame.foot_offset,
                frame.chain_valid,
            )
        elif previous is None and len(fresh) < len(nao.CHAINS) and not any(c in fresh for c in ARM_CHAINS):
            return  # nothing to move yet: wait for the arms
        previous_postures = {c: q.copy() for c, q in self.reach_q.items()}
        if self.wholebody is None:
            frame = self.reachable(frame)
        else:  # the QP finds the closest feasible motion itself
            self.raw_points = dict(frame.points)
        if previous is not None and 0.0 < frame.time - previous.time < 0.25:
            dt_frame = frame.time - previous.time
            self.frame_period = dt_frame
            for c in nao.CHAINS:
                moved = (frame.points[c] - previous.points[c]) / dt_frame
                jumped = self.reach.limited.get(c, False)  # no velocity from a branch flip
                self.frame_velocity[c] = moved if c in fresh and not jumped else np.zeros(3)
            for c in ARM_CHAINS:
                turned = self.reach_q[c] - previous_postures[c]
                # no joint velocity from a flip either (a posture of another basin)
                flipped = self.reach.limited.get(c, False) or float(np.max(np.abs(turned))) > REACH_FLIP_RAD
                self.reach_velocity[c] = turned / dt_frame if c in fresh and not flipped else 0.0 * turned
        else:
            self.frame_velocity = {c: np.zeros(3) for c in nao.CHAINS}
            self.reach_velocity = {c: np.zeros(len(q)) for c, q in self.reach_q.items()}
        if self.stance is None and frame.support == "double":
            self.stance = {c: frame.points[c].copy() for c in nao.CHAINS}
        self.frame = frame
        self.frame_t = t
        self.last_valid_t = t

    # --- the tick ------------------------------------------------------------------------------

    def tick(self, t: float, state: RobotState) -> tuple[FloatArray, TickInfo]:
        """The next command (J,) [rad] in :data:`JOINT_NAMES` order, and what was decided."""
        cfg = self.config
        lost_for = t - self.last_valid_t
        # the balance feeds back the measured angles; wb plans on its own last command
        measured: Mapping[str, float] = self.measured_angles(state) if self.wholebody is None else {}
        desired = self.q.copy()
        if self.frame is None or lost_for > cfg.loss_timeout_s:
            mode = "ease"
            desired = self.eased_toward(self.safe)
            requested, swing_offset = "double", None
            targets = (
                {}
                if self.frame is None
                else {**{c: self.frame.points[c] for c in ARM_CHAINS}, **self.leg_targets(self.frame)}
            )
            if self.wholebody is not None:
                info = TickInfo(mode=mode, targets=targets, support="double")
                self._whole_body(self.wholebody, info, "double", None, None, None, posture=desired)
                return self.q.copy(), info
        else:
            frame = self.frame
            mode = "track" if lost_for <= 1.5 * self.frame_period + cfg.dt else "hold"
            targets = {**{c: frame.points[c] for c in ARM_CHAINS}, **self.leg_targets(frame)}
            # the freshest frame's targets carried forward by their velocity for up to one frame
            # period (frames come at 30 Hz, ticks at 100 Hz): the goal of this tick
            ahead = min(max(t - self.frame_t, 0.0), self.frame_period)
            # a slow link (the backend measured replies later than a tick): aim where the target
            # will be when the command arrives and its effect is read back
            latency = float(state.extra.get("latency_s", 0.0))
            lead = min(latency, MAX_LEAD_S) if math.isfinite(latency) and latency > 0.0 else 0.0
            hand_velocities = {}
            for chain in ARM_CHAINS:
                idx = self.slices[chain]
                v = self.frame_velocity[chain] if mode == "track" else np.zeros(3)
                goal = frame.points[chain] + v * ahead
                targets[chain] = goal
                goal = goal + v * lead
                hand_velocities[chain] = v
                if cfg.solver == ROBOT_SOLVER:  # the robot's IK moves the arm: follow what it measures
                    desired[idx] = [measured[n] for n in nao.joint_names(chain)]
                    continue
                if self.wholebody is not None:
                    continue
                if mode == "track":  # a hold keeps the arm's posture (desired = the last command)
                    desired[idx] = self.arm_step(chain, goal, v, ahead + lead)
            requested = frame.support
            swing_offset = self._swing_offset(frame)
            if self.wholebody is not None:
                info = TickInfo(mode=mode, targets=targets, support="double")
                self._whole_body(
                    self.wholebody,
                    info, requested, swing_offset,
                    {c: targets[c] for c in ARM_CHAINS},
                    hand_velocities if cfg.feed_forward else None,
                )  # fmt: skip
                return self.q.copy(), info
            if self.balancer is None:
                hip = float(self.q[self.index["LHipYawPitch"]])
                for chain in LEG_CHAINS:
                    idx = self.slices[chain]
                    desired[idx] = ik.step(
                        chain, self.q[idx], targets[chain], self.ik_method, gain=self.gain,
                        damping=self.damping, dt=cfg.dt, fixed={nao.joint_names(chain)[0]: hip},
                    )  # fmt: skip
        info = TickInfo(mode=mode, targets=targets, support="double")
        self._balance(desired, info, state, measured, requested, swing_offset)
        self.q = self.safe_command(desired)
        return self.q.copy(), info

    def arm_step(self, chain: str, goal: FloatArray, velocity: FloatArray, ahead_s: float) -> FloatArray:
        """(n,) the arm's next joint angles [rad] toward ``goal`` (3,) [m, torso frame] moving at
        ``velocity`` (3,) [m/s]: the control solver's step (:func:`naoteleop.ik.step`, the seed's
        law), blended with a joint-space step toward the closest point's posture
        (:attr:`reach_q`, carried ``ahead_s`` [s] forward by its joint velocity):
        ``q + dt (q*' + K (q* - q))``, with weight ``w`` in [0, 1].

        The pull finishes an approach the seed's laws make very slowly: on the workspace boundary
        (a straight arm, joints at limits) they converge toward the closest point at a vanishing
        rate (300 iterations still 8-14 mm away), so an arm held there kept drifting. ``w`` is
        the product of three ramps: the raw target out of reach (its distance from the closest
        point past :data:`REACH_PULL_GAP_M`, over :data:`REACH_PULL_RAMP_M`), the arm near its
        point (the solver's error below :data:`REACH_PULL_ERROR_M`, full at one ramp less) and
        its posture near the closest point's (:data:`REACH_PULL_APART_RAD`). Far from the point
        (fast motion, an arm turning to another basin) a joint-space pull measured worse than the
        seed's law (arm error vs the reference, kinematic, dq: RMS 65-78 against 41-44 mm on
        mixamo_arm_swings), so there ``w = 0``; inside the workspace too.
        """
        cfg = self.config
        idx = self.slices[chain]
        q = self.q[idx]
        step = ik.step(
            chain, q, goal, self.ik_method, gain=self.gain, damping=self.damping, dt=cfg.dt,
            target_velocity=velocity if cfg.feed_forward else None, pinv_ratio=cfg.pinv_ratio,
        )  # fmt: skip
        gap = self.reach.gap.get(chain, 0.0)
        if gap <= REACH_PULL_GAP_M:
            return step
        error = float(np.linalg.norm(kinematics.fk_matrix(chain, q)[:3, 3] - goal))
        w = min((gap - REACH_PULL_GAP_M) / REACH_PULL_RAMP_M, 1.0)
        w *= min(max((REACH_PULL_ERROR_M - error) / REACH_PULL_RAMP_M, 0.0), 1.0)
        apart = float(np.max(np.abs(self.reach_q[chain] - q)))
        w *= min(max((REACH_PULL_APART_RAD - apart) / (0.5 * REACH_PULL_APART_RAD), 0.0), 1.0)
        if w == 0.0:
            return step
        q_velocity = self.reach_velocity[chain] if cfg.feed_forward else 0.0 * q
        q_goal = self.reach_q[chain] + q_velocity * ahead_s
        pulled = q + cfg.dt * (q_velocity + self.gain * (q_goal - q))
        return np.asarray(np.clip((1.0 - w) * step + w * pulled, self.lower[idx], self.upper[idx]))

    def _whole_body(
        self,
        solver: wholebody.WholeBody,
        info: TickInfo,
        requested: str,
        swing_offset: FloatArray | None,
        hand_targets: Mapping[str, FloatArray] | None,
        hand_velocities: Mapping[str, FloatArray] | None,
        posture: FloatArray | None = None,
    ) -> None:
        """The ``wb`` solver for all joints: one QP step, then the safety layer; its support, CoM,
        polygon and sole targets go into ``info``. ``posture`` (24,) = this tick's joint goal
        (easing, getting ready) instead of the hands' targets."""
        out = solver.step(
            self.q, hand_targets, hand_velocities, requested, swing_offset,
            posture_weight=None if posture is None else 1.0, posture=posture,
        )  # fmt: skip
        self._wb_stepped = self._wb_stepped or out.support != "double"
        info.support, info.com_xy, info.polygon = out.support, out.com_xy, out.polygon
        info.com_margin_m = out.com_margin_m
        if info.targets:
            for side, chain in (("left", "LLeg"), ("right", "RLeg")):
                info.targets[chain] = out.sole_targets[side]
        self.q = self.safe_command(out.q)
        if posture is not None:
            # the QP's answer is this tick's eased command: the ease goes on from its speed (the
            # QP never returns the posture exactly, and the ease would restart from rest every
            # tick: the arms crept 0.1 rad in a 4 s ready phase)
            self._ease_last = self.q.copy()

    def _balance(
        self,
        desired: FloatArray,
        info: TickInfo,
        state: RobotState,
        measured: Mapping[str, float],
        requested: str,
        swing_offset: FloatArray | None,
    ) -> None:
        """Run the balance (if on): its leg angles go into ``desired`` (in place), its support,
        CoM, polygon and sole targets into ``info``."""
        if self.balancer is None:
            return
        tilt = state.tilt if self.has_imu else None  # a NaN reading: none this tick
        tilt_x, tilt_y = tilt or (None, None)
        out = self.balancer.update(
            measured, requested, swing_offset, tilt_x, tilt_y, anticipate=self._anticipated(info)
        )
        for name, value in out.leg_angles.items():
            desired[self.index[name]] = value
        info.support, info.com_xy, info.polygon = out.support, out.com_xy, out.polygon
        info.com_margin_m = out.com_margin_m
        if info.targets:  # the legs' targets are the balance's sole targets
            for side, chain in (("left", "LLeg"), ("right", "RLeg")):
                info.targets[chain] = np.asarray(out.sole_targets[side], dtype=float)
        self.arm_scale = arm_speed_scale(out.capture_margin_m, self.balancer.tilt_deviation())
        if self.arm_scale < 1.0:  # the capture point nears the polygon's edge: slow the arms
            for chain in ARM_CHAINS:
                idx = self.slices[chain]
                desired[idx] = self.q[idx] + self.arm_scale * (desired[idx] - self.q[idx])

    def _anticipated(self, info: TickInfo) -> str | None:
        """While tracking in double support, the one-leg support the person's support detector is
        about to confirm (its pending switch: the first sign of a lift), else None."""
        detector = getattr(self.retargeter, "detector", None)
        if info.mode != "track" or detector is None or detector.state != "double":
            return None
        if detector.pending_since is None or detector.pending_count < 1:  # no switch pending
            return None
        side = detector.pending_target
        if side not in ("left", "right"):
            return None
        return {"left": "right", "right": "left"}[side] if self.config.mirror else side

    def leg_targets(self, frame: TargetFrame) -> dict[str, FloatArray]:
        """The legs' targets (torso frame [m]): the robot's standing soles moved by the person's
        foot displacement from their own standing pose.

        The seed's rescaling (eq. 3.4-3.5) maps a person standing straight to straight robot
        legs, a singular posture that NAO does not stand in; legs are therefore retargeted
        relative to the stance (first double-support frame), as the swing foot's offset.
        """
        if self.stance is None:
            return {c: self.nominal_soles[c].copy() for c in LEG_CHAINS}
        return {c: self.nominal_soles[c] + (frame.points[c] - self.stance[c]) for c in LEG_CHAINS}

    def _swing_offset(self, frame: TargetFrame) -> FloatArray | None:
        """The swing sole's desired offset from its nominal place (balance's input), or None."""
        if frame.support == "double" or self.stance is None:
            return None
        swing = "LLeg" if frame.support == "right" else "RLeg"
        support = "RLeg" if swing == "LLeg" else "LLeg"
        moved = frame.points[swing] - self.stance[swing]
        return np.asarray(moved - (frame.points[support] - self.stance[support]))

    def safe_command(self, desired: FloatArray) -> FloatArray:
        """``desired`` made safe against the previous command: NaN -> previous value, rate- and
        position-limited, HipYawPitch equal. Returns a new array."""
        return self.safety.clip(desired, self.q)

    @property
    def interventions(self) -> int:
        """Joint samples the safety layer had to change (NaN, limit, speed)."""
        return self.safety.interventions

    def ready_posture(self, frame: TargetFrame) -> FloatArray:
        """(J,) the posture to take before tracking starts: the arms solved for ``frame``'s
        targets (offline IK from the current command), the legs as they are."""
        q = self.q.copy()
        for chain in ARM_CHAINS:
            idx = self.slices[chain]
            raw = np.asarray(frame.points[chain], dtype=float)
            solved = ik.solve(chain, raw, q0=self.q[idx], method=self.ik_method)
            if solved.converged:
                q[idx] = solved.q
            else:  # out of reach: the closest point's posture (ArmReach's, as tracking will use)
                self.reach.q[chain] = self.q[idx].copy()
                _, q[idx] = self.reach.closest(chain, raw)
            self.reach_q[chain] = q[idx].copy()
            self.reach.q[chain] = q[idx].copy()
        return q

    def move_toward(self, goal: FloatArray, state: RobotState) -> tuple[FloatArray, TickInfo]:
        """One tick toward ``goal`` (J,) at the easing speed, the balance holding double support."""
        desired = self.eased_toward(goal)
        info = TickInfo(mode="ready", targets={}, support="double")
        if self.wholebody is not None:
            self._whole_body(self.wholebody, info, "double", None, None, None, posture=desired)
            return self.q.copy(), info
        self._balance(desired, info, state, self.measured_angles(state), "double", None)
        self.q = self.safe_command(desired)
        return self.q.copy(), info

    def eased_toward(self, goal: FloatArray) -> FloatArray:
        """(J,) the last command moved one tick toward ``goal`` on a smooth profile: each joint
        accelerates at most ``ease_accel_rad_s2`` up to ``ease_speed_rad_s`` and decelerates to
        arrive at rest. A joint whose command something else changed since the last easing tick
        starts again from rest. (A constant-speed ease starts and stops with a jolt: the MuJoCo NAO
        fell backwards at the end of every run when its legs eased to StandInit at 1 rad/s.)"""
        dt = self.config.dt
        accel = self.config.ease_accel_rad_s2
        error = goal - self.q
        previous = np.where(self.q == self._ease_last, self._ease_velocity, 0.0)
        # the fastest speed from which ticks decelerating by accel * dt still stop at the goal
        half = 0.5 * accel * dt
        stop_speed = np.sqrt(half * half + 2.0 * accel * np.abs(error)) - half
        wanted = np.sign(error) * np.minimum(self.config.ease_speed_rad_s, stop_speed)
        velocity = np.clip(wanted, previous - accel * dt, previous + accel * dt)
        step = velocity * dt
        step = np.where(np.abs(step) >= np.abs(error), error, step)  # never overshoot
        eased = np.asarray(self.q + step)
        self._ease_velocity = step / dt
        self._ease_last = eased.copy()
        return eased

    def ease_step(self) -> FloatArray:
        """One tick toward the safe posture (for stopping). With ``wb``, every tick is a QP step
        toward the eased posture: it first puts a lifted foot down and recentres the CoM, and it
        keeps the CoM over the feet while the legs ease (easing the joints straight to StandInit
        after a step made the MuJoCo NAO fall while stopping: left-leg-raise, a fall that no run
        counted before the stop phase was watched)."""
        wb = self.wholebody
        if wb is not None:
            info = TickInfo(mode="ease", targets={}, support="double")
            self._whole_body(wb, info, "double", None, None, None, posture=self.eased_toward(self.safe))
            return self.q.copy()
        self.q = self.safe_command(self.eased_toward(self.safe))
        return self.q.copy()

    @property
    def stepped(self) -> bool:
        """A foot has left the floor in this run (with the balance or the ``wb`` solver)."""
        if self.wholebody is not None:
            return self._wb_stepped
        return self.balancer is not None and self.balancer.stepped

    @property
    def balance_phase(self) -> str | None:
        """The balance's phase (``"stand"``, ``"shift"``, ...), or None without a balance."""
        if self.wholebody is not None:
            return str(self.wholebody.phase)
        return None if self.balancer is None else str(self.balancer.phase)

    def at_safe_posture(self, tolerance_rad: float = 1e-3, legs: bool = True) -> bool:
        """The last command is within ``tolerance_rad`` of the safe posture (``legs=False``: the
        joints other than the legs')."""
        error = np.abs(self.q - self.safe)
        if not legs:
            error = error[self._upper_body]
        return bool(np.max(error) <= tolerance_rad)


# --- The run loop ----------------------------------------------------------------------------


@dataclass
class RunOptions:
    """How :func:`run` drives a backend.

    Attributes:
        realtime: keep to the wall clock (always true for a robot that is not simulated).
        tail_s: keep running this long after the last frame (the robot settles) [s].
        ready_s: at most this long to take the first frame's posture before the clip starts
            (not logged) [s].
        stop_ease_s: at most this long easing to the safe posture at the end [s].
        progress: a callback (done, total) called about 10 times a second, or None.
        recorder: a :class:`naoteleop.record.BagRecorder` or None.
        log_dir: stream every tick's columns there (:class:`naoteleop.runlog.RunLogWriter`: one
            ``.npy`` per column), or None (running statistics and the decimated copy only).
        on_tick: called after each tick with a :class:`TickEvent` (on the control thread: it must
            return at once and copy what it keeps; :mod:`naoteleop.view` takes a snapshot at a
            capped rate), or None.
    """

    realtime: bool = False
    tail_s: float = 0.5
    ready_s: float = 4.0
    stop_ease_s: float = 6.0
    progress: Callable[[int, int], None] | None = None
    recorder: Any = None
    on_tick: Callable[[TickEvent], None] | None = None
    log_dir: Path | str | None = None


@dataclass(frozen=True, slots=True)
class TickEvent:
    """One tick as :attr:`RunOptions.on_tick` sees it: references, not copies (read, do not keep).

    Attributes:
        t: run time [s]; tick_us: the tick's compute time [us].
        controller, info, state: the controller, what the tick decided, the state read after it.
        measured: (J,) measured angles, :data:`JOINT_NAMES` order [rad].
        motion, frame_index: the clip and the index of the freshest frame not later than ``t``;
            for a live :class:`FrameFeed`, None and the feed's sequence number.
        skeleton: the freshest skeleton frame taken (a live feed's; None for a clip: see motion).
    """

    t: float
    tick_us: float
    controller: Controller
    info: TickInfo
    state: RobotState
    measured: FloatArray
    motion: Motion | None
    frame_index: int
    skeleton: SkeletonFrame | None = None


NAN3 = np.full(3, np.nan)
FALL_TILT_DEG = 45.0
"""A torso inclined further than this [deg] has fallen (the run stops; ``naoteleop run`` exits 3)."""
FALL_TORSO_HEIGHT_M = 0.2
"""A torso lower than this above the floor [m] has fallen (NAO's stands at about 0.33 m; sitting
or kneeling it is lower than 0.2 m), where the backend measures it."""
MEASURED_LIMIT_TOLERANCE_RAD = safety.MEASURED_LIMIT_TOLERANCE_RAD
MAX_LEAD_S = 0.5
"""At most this far ahead [s] the arm targets are aimed for a slow link's measured latency."""
REACH_PULL_GAP_M = 0.002
REACH_PULL_ERROR_M = 0.02
REACH_PULL_RAMP_M = 0.01
"""The arm's joint-space pull toward its closest point's posture (:meth:`Controller.arm_step`)
acts where the raw target is more than ``REACH_PULL_GAP_M`` out of reach (fully one ramp
further) and the solver's own error is below ``REACH_PULL_ERROR_M`` (fully one ramp below) [m]."""
REACH_PULL_APART_RAD = 0.4
"""... and its posture is within this [rad] (one joint) of the arm's (fully within half of it)."""
REACH_BASIN_COST_M = 0.015
"""The arm's target keeps the arm's basin (its posture family) unless another basin's point is
closer by more than this [m] (:class:`naoteleop.reach.ArmReach`'s ``max_posture_cost_m``; a
posture 1.5 rad or more from the arm's costs all of it, a nearer one proportionally less):
turning the arm over through 2.4 rad of ElbowYaw for a point 13 mm closer (NAO's right arm raised
sideways to its ShoulderRoll limit, synthetic:right-arm-raise) is worse than the 13 mm."""
REACH_FLIP_RAD = 0.3
"""A closest point's posture turning a joint more than this [rad] between two frames changed
basin: no joint velocity is fed forward from it."""


class FrameFeed(Protocol):
    """A live skeleton source for :func:`run` (a camera, ...): frames arrive on their own clock,
    and each tick takes the freshest one (the run keeps to the wall clock).

    Attributes:
        source: what it reads (``"camera:0"``, a file), for the run's metadata.
    """

    source: str

    def start(self) -> None:
        """Open the device and start producing frames (raises a NaoTeleopError if it cannot)."""

    def latest(self) -> tuple[int, SkeletonFrame] | None:
        """The freshest frame and its sequence number (increasing by one per frame produced), or
        None before the first one. Frame times [s] count from the feed's start."""

    def finished(self) -> bool:
        """True once no frame will come any more (end of a video, a closed device)."""

    def stop(self) -> None:
        """Stop producing frames and release the device (idempotent)."""

    def stats(self) -> dict[str, Any]:
        """Counts for the run's metadata (images captured, dropped, ...)."""


def run(
    motion: Motion | FrameFeed, robot: Robot, config: ControllerConfig, options: RunOptions | None = None
) -> RunLog:
    """Teleoperate ``robot`` with ``motion`` and return the per-tick log (metrics not yet set).

    The frames of a :class:`Motion` are fed at their timestamps relative to the first one; each tick
    takes the freshest frame not later than its time. A :class:`FrameFeed` runs on the wall clock
    until it is finished (plus ``tail_s``) or Ctrl-C (which ends a live run as the end of a clip
    does: safely, with a log); each tick takes its freshest frame. Frames
    that no tick took count as ``dropped_frames``. A backend error stops the run safely and is
    re-raised.
    """
    opts = options or RunOptions()
    if isinstance(motion, Motion):
        if len(motion) == 0:
            raise InvalidInputError(f"{motion.source or 'the motion'}: no frames to run")
        return _run(motion, None, robot, config, opts)
    motion.start()
    try:
        return _run(None, motion, robot, config, opts)
    finally:
        motion.stop()


def _run(
    motion: Motion | None, feed: FrameFeed | None, robot: Robot, config: ControllerConfig, opts: RunOptions
) -> RunLog:
    realtime = opts.realtime or not robot.simulated or feed is not None
    robot_ik = config.solver == ROBOT_SOLVER
    if robot_ik and not callable(getattr(robot, "set_positions", None)):
        robot.close()
        raise InvalidInputError(
            f"solver {ROBOT_SOLVER!r} needs a robot with its own Cartesian control (--backend naoqi), "
            f"not {robot.name!r}"
        )
    dt = config.dt
    skipped = 0
    if motion is not None:
        skipped = continuous_start(motion)
        motion = motion[skipped:]  # the ready phase reaches the first frame of the continuous motion
        times = np.asarray(motion.times, dtype=float) - float(motion.times[0])
        n_ticks = math.floor((times[-1] + opts.tail_s) / dt) + 1
    else:
        times, n_ticks = np.zeros(0), 0
    seq = -1  # the feed's last frame taken
    taken_frame: SkeletonFrame | None = None
    end_tick: int | None = None  # the feed's last tick (finished + tail)
    controller: Controller | None = None
    stop_error: BackendError | None = None
    writer = RunLogWriter(JOINT_NAMES, nao.CHAINS, opts.log_dir)
    counter = safety.ViolationCounter(JOINT_NAMES, dt)
    imitation = _ErrorStats()
    max_clearance = 0.0
    pacer = Pacer(realtime, dt)
    stats = {"dropped_frames": 0, "lost_ticks": 0, "eased_ticks": 0}
    watch = FallWatch()
    lifts = LiftMeter()
    limited_ticks = 0
    clip_ticks = 0  # ticks within the clip's span (tracked_fraction counts these only)
    lost_in_clip = 0
    next_frame = 0
    last_progress = 0.0
    wall0 = time.perf_counter()
    try:
        robot.wake_up()  # first: the controller starts from the woken posture, read after it
        state = robot.read()
        controller = Controller(config, state.angles, has_imu=robot.has_imu)
        state = _get_ready(
            robot, controller, _first_frames(motion, feed, opts.ready_s), opts, pacer, state, watch
        )
        wall0 = time.perf_counter()
        pacer.restart()
        for k in itertools.count():
            if motion is not None and k >= n_ticks:
                break
            if watch.fell and robot.simulated:  # fell while getting ready: nothing to track
                break
            t = k * dt
            t0 = time.perf_counter_ns()
            fresh: SkeletonFrame | None = None
            if motion is not None:  # the freshest frame not later than t; older ones are dropped
                last = int(np.searchsorted(times, t + 1e-9, side="right")) - 1
                if last >= next_frame:
                    stats["dropped_frames"] += last - next_frame
                    fresh = motion.frame(last)
                    next_frame = last + 1
            elif feed is not None:
                try:
                    taken = feed.latest()
                except KeyboardInterrupt:
                    break  # Ctrl-C ends a live run like the end of a clip
                if taken is not None and taken[0] > seq:
                    stats["dropped_frames"] += taken[0] - seq - 1 if seq >= 0 else 0
                    seq, fresh = taken
                    taken_frame = fresh
                if end_tick is None and feed.finished():
                    end_tick = k + int(opts.tail_s / dt)
                if end_tick is not None and k >= end_tick:
                    break
            if fresh is not None:
                controller.observe(t, controller.retargeter.update(fresh))
            command, info = controller.tick(t, state)
            tick_us = (time.perf_counter_ns() - t0) / 1e3
            angles = dict(zip(JOINT_NAMES, command.tolist(), strict=True))
            if robot_ik and info.mode != "ease" and info.targets:  # the arms: ALMotion.setPositions
                for chain in ARM_CHAINS:
                    for name in nao.joint_names(chain):
                        del angles[name]
                robot.set_positions({c: info.targets[c] for c in ARM_CHAINS})  # type: ignore[attr-defined]
            try:
                state = drive(robot, angles, pacer)
            except KeyboardInterrupt:
                if feed is None:
                    raise
                break  # Ctrl-C (mostly lands in the wait) ends a live run like the end of a clip
            stats["lost_ticks"] += info.mode != "track"
            stats["eased_ticks"] += info.mode == "ease"
            if len(times) == 0 or t <= times[-1] + 1e-9:  # a live feed: every tick
                clip_ticks += 1
                lost_in_clip += info.mode != "track"
            watch.check(state, t, "track")
            readings = controller.measured_angles(state)
            measured = np.array([readings[n] for n in JOINT_NAMES])
            counter.add(command[None], measured[None])
            max_clearance = max(max_clearance, _foot_clearance(state, readings, info.support))
            limited_ticks += _watch_lifts(lifts, t, controller, info, readings, fresh)
            tracking = info.mode == "track"
            body = kinematics.body_fk(readings)
            reached = {chain: body.effector(chain)[:3, 3] for chain in nao.CHAINS}
            # errors count only while tracking: a held or eased posture has no target
            targets = {c: info.targets[c] if tracking and c in info.targets else NAN3 for c in nao.CHAINS}
            if tracking:
                for chain in ARM_CHAINS:
                    raw = controller.raw_points.get(chain)
                    if raw is not None:
                        imitation.add(chain, float(np.linalg.norm(reached[chain] - raw)))
            writer.add(
                t, command, measured, info.support, info.com_xy, info.polygon, info.com_margin_m,
                state.tilt_deg, tick_us, targets, reached,
            )  # fmt: skip
            if opts.on_tick is not None:
                index, latest = (last, None) if motion is not None else (seq, taken_frame)
                opts.on_tick(TickEvent(t, tick_us, controller, info, state, measured, motion, index, latest))
            if opts.recorder is not None:
                _record_tick(opts.recorder, t, motion, fresh, info, command, measured)
            if (
                opts.progress is not None
                and motion is not None
                and (time.perf_counter() - last_progress > 0.1 or k == n_ticks - 1)
            ):  # a live feed has no end to show progress toward
                last_progress = time.perf_counter()
                opts.progress(k + 1, n_ticks)
            if watch.fell and robot.simulated:
                break
    finally:
        if controller is None:  # failed while waking up: nothing was commanded
            robot.close()
        else:
            watch.t = (n_ticks if motion is not None else 0) * dt
            stop_error = _stop_safely(robot, controller, opts, pacer, state, watch)
        log = writer.finish()
    if stop_error is not None:  # the run went well, the link was lost while stopping: say it
        raise stop_error
    gain, damping = config.gains
    legs = None if controller is None else controller.balancer
    counts = counter.result()
    if feed is not None:
        stats.update(feed.stats())
    log.meta = {
        "source": motion.source if motion is not None else feed.source if feed is not None else "",
        "backend": robot.name,
        "solver": config.solver,
        "gain": gain,  # the arms' (the wb QP's hand gain); the legs' own below
        "damping": damping,
        # the legs' IK gains: the balance's own (None: no per-limb balance, e.g. wb)
        "leg_gain": None if legs is None else legs.gain,
        "leg_damping": None if legs is None else legs.damping,
        "preset": config.preset,
        "rate_hz": config.rate_hz,
        "feed_forward": config.feed_forward,
        "realtime": realtime,
        "wall_s": time.perf_counter() - wall0,
        **stats,
        **watch.metrics(),
        "limit_violations": counts.limit,
        "velocity_violations": counts.velocity,
        "max_foot_clearance_m": max_clearance,
        "safety_interventions": controller.interventions if controller is not None else 0,
        "tracked_fraction": 1.0 - lost_in_clip / max(clip_ticks, 1),
        "imitation_error": imitation.summary(),
        "skipped_leading_frames": skipped,
        "dt": dt,
        **_lift_metrics(lifts, controller, limited_ticks * dt),
    }
    return log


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


ARM_SLOW_MARGIN_M = (0.01, 0.03)
"""The capture-point safety slows the arms (``"capture"`` balance): full speed while the capture
point is more than 30 mm inside the support polygon, linearly slower to 20 % at 10 mm (arms
swung at human speed rocked the MuJoCo NAO over its toes while the static CoM margin was still
positive)."""


ARM_SLOW_TILT_RAD = (0.02, 0.05)
"""... and full speed while the torso's tilt is within 1.1 degrees of the balance's reset one,
linearly slower to 20 % at 2.9 degrees (the robot rocking over its toes or heels: CMU 01_01's
jumps at 2x speed rocked the MuJoCo NAO over with the arms at full speed; slowing from 2 to 8
degrees it still fell, 2 s later; from 0.6 degrees the demo's slow arm raise missed its 1 cm)."""


def arm_speed_scale(capture_margin_m: float, tilt_deviation_rad: float = 0.0) -> float:
    """The factor (0.2 .. 1) on the arms' step for a capture-point margin [m] and a torso tilt
    deviation [rad] (NaN: no limit from it)."""
    scale = 1.0
    if math.isfinite(capture_margin_m):
        low, high = ARM_SLOW_MARGIN_M
        scale = min(scale, 0.2 + 0.8 * (capture_margin_m - low) / (high - low))
    if math.isfinite(tilt_deviation_rad):
        small, large = ARM_SLOW_TILT_RAD
        scale = min(scale, 1.0 - 0.8 * (tilt_deviation_rad - small) / (large - small))
    return min(max(scale, 0.2), 1.0)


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
        "feed_forward",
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


def _first_frames(motion: Motion | None, feed: FrameFeed | None, wait_s: float) -> Iterator[SkeletonFrame]:
    """The frames :func:`_get_ready` may take the start posture from: a motion's first 30; a
    feed's frames as they come, for at most ``wait_s`` [s] (a person may not be in view yet)."""
    if motion is not None:
        yield from (motion.frame(i) for i in range(min(len(motion), 30)))
        return
    if feed is None:
        return
    seq, deadline = -1, time.perf_counter() + wait_s
    while time.perf_counter() < deadline and not feed.finished():
        taken = feed.latest()
        if taken is not None and taken[0] > seq:
            seq = taken[0]
            yield taken[1]
        else:
            time.sleep(0.005)


def _get_ready(
    robot: Robot,
    controller: Controller,
    frames: Iterable[SkeletonFrame],
    opts: RunOptions,
    pacer: Pacer,
    state: RobotState,
    watch: FallWatch | None = None,
) -> RobotState:
    """Before the clip: move (easing speed) to the posture of the first valid frame, so that
    tracking does not start with a jump; bounded by ``opts.ready_s``. A fall goes to ``watch``
    (a simulated robot that fell stops moving)."""
    first = None
    for frame in frames:
        candidate = controller.retargeter.update(frame)
        if all(candidate.is_chain_valid(c) for c in ARM_CHAINS):
            first = candidate
            break
    controller.retargeter.reset()
    if first is None:
        return state
    goal = controller.ready_posture(first)
    pacer.restart()
    for _ in range(int(opts.ready_s / pacer.dt)):
        if np.max(np.abs(controller.q - goal)) < 1e-3:
            break
        command, _ = controller.move_toward(goal, state)
        state = drive(robot, _named(command), pacer)
        if watch is not None and watch.check(state, 0.0, "ready") and robot.simulated:
            break
    return state


def _record_tick(
    recorder: Any,
    t: float,
    motion: Motion | None,
    frame: SkeletonFrame | None,
    info: TickInfo,
    command: FloatArray,
    measured: FloatArray,
) -> None:
    if frame is not None:  # at its own time (from the clip's start): replays agree
        frame_t = frame.time - (float(motion.times[0]) if motion is not None else 0.0)
        names = tuple(frame.valid) or tuple(frame.joints)
        positions = np.array([frame.joints.get(n, NAN3) for n in names], dtype=float)
        valid = np.array([frame.is_valid(n) for n in names], dtype=bool)
        recorder.write_skeleton(frame_t, names, np.where(valid[:, None], positions, 0.0), valid)
    if info.targets:
        recorder.write_targets(t, info.targets)
    recorder.write_support(t, info.support, info.polygon if len(info.polygon) else None)
    recorder.write_joints(t, "/joint_commands", JOINT_NAMES, command)
    recorder.write_joints(t, "/joint_states", JOINT_NAMES, measured)


def _stop_safely(
    robot: Robot,
    controller: Controller,
    opts: RunOptions,
    pacer: Pacer | bool,
    state: RobotState,
    watch: FallWatch | None = None,
) -> BackendError | None:
    """Bring the robot to the safe posture (at most ``opts.stop_ease_s`` per stage), then close
    the backend.

    On one foot, the balance first puts the swing foot down and recentres the CoM (a robot eased
    straight to StandInit from single support falls); then, on a robot that can fall and has
    stood on one foot during the run, the arms and head ease to StandInit while the balance keeps
    holding the legs in double support (easing
    the legs to StandInit's joint angles after a step ignores where the foot landed: the MuJoCo
    NAO then falls over within a second; the old stop never read the robot while easing, so no
    test saw it). Elsewhere (or without the balance) every joint eases to StandInit. A lost
    connection ends the easing: the backend's own close() handles what it can, and the error is
    returned (:func:`run` raises it when nothing else went wrong first). ``pacer`` may be a bool
    (realtime or not) for callers with no pacer of their own. Every state read goes to ``watch``
    (a fall while stopping counts; a simulated robot that fell stops easing).
    """
    if isinstance(pacer, bool):
        pacer = Pacer(pacer, controller.config.dt)

    def step(command: FloatArray, state: RobotState) -> tuple[RobotState, bool]:
        state = drive(robot, _named(command), pacer)
        if watch is None:
            return state, False
        watch.t += pacer.dt
        if watch.fell:  # already counted (while tracking, say): a simulated robot stops here
            return state, robot.simulated
        return state, watch.check(state, watch.t, "stop") and robot.simulated

    try:
        budget = int(opts.stop_ease_s / pacer.dt)
        pacer.restart()
        balancer = controller.balancer
        if balancer is not None:
            for _ in range(budget):
                if balancer.support == "double" and balancer.phase == "stand":
                    break
                command, _ = controller.move_toward(controller.q, state)  # legs: balance only
                state, done = step(command, state)
                if done:
                    return None
        hold_legs = controller.stepped and robot.can_fall
        for _ in range(budget):
            if not hold_legs:
                if controller.at_safe_posture():
                    break
                command = controller.ease_step()
            else:  # the balance (or wb's QP) keeps the legs under the CoM; the rest eases
                if controller.at_safe_posture(legs=False) and controller.balance_phase == "stand":
                    break
                command, _ = controller.move_toward(controller.safe, state)
            state, done = step(command, state)
            if done:
                break
    except BackendError as exc:
        return exc  # the connection is gone: the backend's own close() handles the robot
    finally:
        robot.close()
    return None


def _named(command: FloatArray) -> dict[str, float]:
    """{joint: rad} of a (J,) command in :data:`JOINT_NAMES` order."""
    return dict(zip(JOINT_NAMES, command.tolist(), strict=True))


class Pacer:
    """Keeps a loop to the wall clock (``realtime``) or lets it run as fast as it can."""

    def __init__(self, realtime: bool, dt: float) -> None:
        self.realtime = realtime
        self.dt = dt
        self._deadline = time.perf_counter() + dt

    def restart(self) -> None:
        """The next :meth:`wait` ends one period from now."""
        self._deadline = time.perf_counter() + self.dt

    def wait(self) -> None:
        """Sleep until the end of this period (realtime only); the next period starts then."""
        if self.realtime:
            delay = self._deadline - time.perf_counter()
            if delay > 0:
                time.sleep(delay)
        self._deadline += self.dt


def drive(robot: Robot, angles: Mapping[str, float], pacer: Pacer) -> RobotState:
    """One step of the robot, the same in every phase of a run: send ``angles`` {joint: rad},
    keep to the clock, let one period pass, and return what the robot reads then."""
    robot.command(angles)
    pacer.wait()
    robot.advance(pacer.dt)
    return robot.read()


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
