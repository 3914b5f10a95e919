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
* the run loop (:mod:`naoteleop.session`, :func:`run` re-exported here) wakes the robot before
  reading the posture it starts from and always ends by easing to the safe posture, whatever
  stopped it.

Gains: :data:`PRESETS` keep the seed's K (10 /s, and 3 /s for the low-gain set) with the damping
k = 0.01 m; README.md ("Gains") says why, with the measurements.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np

from naoteleop import balance, ik, kinematics, nao, safety, wholebody
from naoteleop.errors import InvalidInputError, UnknownNameError
from naoteleop.nao import FloatArray
from naoteleop.retarget import Retargeter, TargetFrame
from naoteleop.robots.base import RobotState

ARM_CHAINS: tuple[str, ...] = ("LArm", "RArm")
LEG_CHAINS: tuple[str, ...] = ("LLeg", "RLeg")
JOINT_NAMES: tuple[str, ...] = nao.BODY_JOINTS

Solver = Literal["dq", "matrix", "wb"]
SOLVERS: tuple[Solver, ...] = (*ik.SOLVERS, "wb")
"""The control solvers: the seed's per-limb ``dq`` and ``matrix`` (with the static balance on the
legs) and the whole-body QP ``wb`` (:mod:`naoteleop.wholebody`: all joints in one problem)."""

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


def preset(name: str, solver: str) -> tuple[float, float]:
    """(gain, damping) of a preset for a solver."""
    check_solver(solver)
    if name not in PRESETS:
        raise UnknownNameError("gain preset", name, PRESETS)
    return PRESETS[name][solver]


@dataclass(frozen=True)
class ControllerConfig:
    """Options of the controller.

    Attributes:
        solver: ``"dq"``, ``"matrix"`` or ``"wb"`` (see :data:`SOLVERS`).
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
        mirror: mirror mode of the retargeting (the robot moves like the person's mirror image).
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
    mirror: bool = False

    def __post_init__(self) -> None:
        check_solver(self.solver)
        preset(self.preset, self.solver)
        for name in ("rate_hz", "velocity_fraction", "loss_timeout_s", "ease_speed_rad_s"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise InvalidInputError(f"controller option {name} must be > 0, got {value}")
        if self.velocity_fraction > 1.0:
            raise InvalidInputError(f"velocity_fraction must be <= 1, got {self.velocity_fraction}")
        for name in ("gain", "damping"):
            value = getattr(self, name)
            if value is not None and not (math.isfinite(value) and value >= 0):
                raise InvalidInputError(f"controller option {name} must be >= 0, got {value}")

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
        self.ik_method: ik.Method = "dq" if config.solver == "wb" else config.solver
        if config.solver == "wb":
            self.wholebody = wholebody.WholeBody(
                self.q,
                wholebody.WholeBodyConfig(
                    dt=config.dt, velocity_fraction=config.velocity_fraction, hand_gain=self.gain
                ),
            )
        self.balancer = (
            balance.Balancer(self.ik_method, config.dt, gain=None, damping=None)
            if config.balance and self.wholebody is None
            else None
        )
        if self.balancer is not None:
            self.balancer.reset(self._angles(self.q))
        self.frame: TargetFrame | None = None  # the freshest valid targets
        self.frame_period = 1.0 / 30.0  # [s], measured from the frames' times
        self.reach_q = {c: self.q[self.slices[c]].copy() for c in ARM_CHAINS}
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
        The closest reachable point comes from a warm-started :func:`naoteleop.ik.solve` (the dq
        solver, whatever the control solver, so that both are measured against one reference).
        """
        points = dict(frame.points)
        for chain in ARM_CHAINS:
            result = ik.solve(
                chain, frame.points[chain], q0=self.reach_q[chain], method="dq",
                tolerance_m=1e-4, max_iterations=15, restarts=0,
            )  # fmt: skip
            self.reach_q[chain] = result.q
            points[chain] = result.position
        self.raw_points = dict(frame.points)
        return TargetFrame(
            frame.time, points, frame.support, frame.valid, frame.flags, frame.foot_offset, frame.chain_valid
        )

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
        if self.wholebody is None:
            frame = self.reachable(frame)
        else:  # the QP finds the closest feasible motion itself
            self.raw_points = dict(frame.points)
        if previous is not None and 0.0 < frame.time - previous.time < 0.25:
            dt_frame = frame.time - previous.time
            self.frame_period = dt_frame
            for c in nao.CHAINS:
                moved = (frame.points[c] - previous.points[c]) / dt_frame
                self.frame_velocity[c] = moved if c in fresh else np.zeros(3)
        else:
            self.frame_velocity = {c: np.zeros(3) for c in nao.CHAINS}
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
        measured = self.measured_angles(state)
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
            hand_velocities = {}
            for chain in ARM_CHAINS:
                idx = self.slices[chain]
                v = self.frame_velocity[chain] if mode == "track" else np.zeros(3)
                goal = frame.points[chain] + v * ahead
                targets[chain] = goal
                hand_velocities[chain] = v
                if self.wholebody is not None:
                    continue
                desired[idx] = ik.step(
                    chain, self.q[idx], goal, self.ik_method, gain=self.gain, damping=self.damping,
                    dt=cfg.dt, target_velocity=v if cfg.feed_forward else None,
                )  # fmt: skip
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
        info.support, info.com_xy, info.polygon = out.support, out.com_xy, out.polygon
        info.com_margin_m = out.com_margin_m
        if info.targets:
            for side, chain in (("left", "LLeg"), ("right", "RLeg")):
                info.targets[chain] = out.sole_targets[side]
        self.q = self.safe_command(out.q)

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
        out = self.balancer.update(measured, requested, swing_offset, *(tilt or (None, None)))
        for name, value in out.leg_angles.items():
            desired[self.index[name]] = value
        info.support, info.com_xy, info.polygon = out.support, out.com_xy, out.polygon
        info.com_margin_m = out.com_margin_m
        if info.targets:  # the legs' targets are the balance's sole targets
            for side, chain in (("left", "LLeg"), ("right", "RLeg")):
                info.targets[chain] = np.asarray(out.sole_targets[side], dtype=float)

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
            q[idx] = ik.solve(chain, frame.points[chain], q0=self.q[idx], method=self.ik_method).q
            self.reach_q[chain] = q[idx].copy()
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
        """(J,) the last command moved one tick toward ``goal`` at the easing speed."""
        step = self.config.ease_speed_rad_s * self.config.dt
        return np.asarray(self.q + np.clip(goal - self.q, -step, step))

    def ease_step(self) -> FloatArray:
        """One tick toward the safe posture (for stopping). With ``wb``, the QP first puts a lifted
        foot down and recentres the CoM; then, standing, the joints ease straight to it."""
        wb = self.wholebody
        if wb is not None and (wb.support != "double" or wb.phase != "stand"):
            info = TickInfo(mode="ease", targets={}, support="double")
            self._whole_body(wb, info, "double", None, None, None, posture=self.eased_toward(self.safe))
            return self.q.copy()
        self.q = self.safe_command(self.eased_toward(self.safe))
        return self.q.copy()

    def at_safe_posture(self, tolerance_rad: float = 1e-3, legs: bool = True) -> bool:
        """The last command is within ``tolerance_rad`` of the safe posture (``legs=False``: the
        joints other than the legs')."""
        error = np.abs(self.q - self.safe)
        if not legs:
            error = error[self._upper_body]
        return bool(np.max(error) <= tolerance_rad)


# --- The run loop lives in naoteleop.session ----------------------------------------------------

MEASURED_LIMIT_TOLERANCE_RAD = safety.MEASURED_LIMIT_TOLERANCE_RAD

_SESSION_NAMES = ("run", "RunOptions", "run_metrics", "violations", "NAN3")


def __getattr__(name: str) -> Any:
    """The run loop's names (:func:`naoteleop.session.run`, ``RunOptions``, ``run_metrics``,
    ``violations``) are importable from here as before; looked up on use, because the session
    module imports this one."""
    if name in _SESSION_NAMES:
        from naoteleop import session

        return getattr(session, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
