"""The controller's options (:class:`ControllerConfig`), its solvers and gain presets, and what a tick
decided (:class:`TickInfo`)."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from naoteleop import balance, ik, nao
from naoteleop.errors import InvalidInputError, UnknownNameError
from naoteleop.nao import FloatArray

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
        catch_up_m: an arm farther than this [m] from its goal takes the step that its speed
            limits allow closest to the goal instead of the law's (``dq``/``matrix``;
            :meth:`Controller.catch_up`); 0 = the seed's law alone.
        look_ahead: plan a clip's arm motion before the run with the whole clip in view
            (:mod:`naoteleop.controller.lookahead`: an arm too slow for the person starts early),
            and have the arms follow it instead of the solver's law;
            ``dq``/``matrix`` on a :class:`~naoteleop.skeleton.Motion` only (a live source has no
            future).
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
    catch_up_m: float = 0.03
    look_ahead: bool = True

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
        if not (math.isfinite(self.catch_up_m) and self.catch_up_m >= 0):
            raise InvalidInputError(f"controller option catch_up_m must be >= 0 [m], got {self.catch_up_m}")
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
