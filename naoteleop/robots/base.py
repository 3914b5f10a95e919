"""The robot backend interface: read joint angles and sensors, send joint targets, advance time.

Backends are thin adapters (kinematic, MuJoCo, NAOqi, ...). They do not check commands for
safety: the controller does (limits, velocity limits, NaN), before anything reaches a backend.
Kinematics and balance never import a backend, and this interface knows none of them: the
registry of backends by name is :mod:`naoteleop.robots` (``make_robot``).

A backend says what it measures through its capabilities (:attr:`Robot.has_imu`,
:attr:`Robot.has_contacts`, :attr:`Robot.has_ground_truth`); consumers read those, never the
backend's name.
"""

from __future__ import annotations

import abc
import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any, ClassVar

from naoteleop import geometry, nao
from naoteleop.closing import Closeable
from naoteleop.errors import InvalidInputError, UnknownNameError
from naoteleop.nao import FloatArray


@dataclass(frozen=True)
class RobotState:
    """What a controller can read from a robot at one instant.

    Attributes:
        time_s: the backend's clock [s] (simulated time for simulators, monotonic for robots).
        angles: {NAOqi joint name: measured angle [rad]}.
        torso_angle_x: torso roll relative to gravity [rad] (ALMemory's InertialSensor AngleX);
            ``None`` where the backend does not measure it (:attr:`Robot.has_imu` is False).
        torso_angle_y: torso pitch relative to gravity [rad] (AngleY; positive leans forward);
            ``None`` where not measured.
        foot_force_n: {"left": total FSR force [N], "right": ...} (0 when the sole is in the air;
            meaningful only where :attr:`Robot.has_contacts`).
        fell: the backend's own verdict (torso past 45 degrees, or a body other than a sole on the
            floor); ``False`` where the backend cannot tell.
        extra: backend-specific readings (e.g. ``"torso_height_m"``), for reports only.
    """

    time_s: float
    angles: Mapping[str, float]
    torso_angle_x: float | None = None
    torso_angle_y: float | None = None
    foot_force_n: Mapping[str, float] = field(default_factory=lambda: {"left": 0.0, "right": 0.0})
    fell: bool = False
    extra: Mapping[str, float] = field(default_factory=dict)

    @property
    def tilt(self) -> tuple[float, float] | None:
        """(torso_angle_x, torso_angle_y) [rad] where both are measured and finite, else None."""
        x, y = self.torso_angle_x, self.torso_angle_y
        if x is None or y is None or not (math.isfinite(x) and math.isfinite(y)):
            return None
        return x, y

    @property
    def tilt_deg(self) -> float:
        """Torso inclination from the vertical [deg] (the two angles combined); NaN where not
        measured."""
        tilt = self.tilt
        return math.nan if tilt is None else math.degrees(math.hypot(*tilt))


class Robot(Closeable, abc.ABC):
    """A NAO, simulated or real. Use as a context manager so that it is always closed."""

    name: str = "robot"
    simulated: bool = True
    """True where :meth:`advance` steps a simulation (the controller may run faster than real
    time); False where time is the wall clock."""
    has_imu: ClassVar[bool] = False
    """The torso inclination (``RobotState.torso_angle_x/y``) is measured."""
    has_contacts: ClassVar[bool] = False
    """The soles' contact forces (``RobotState.foot_force_n``) are measured."""
    can_fall: ClassVar[bool] = True
    """The robot has a body that gravity acts on (everything but the kinematic NAO)."""
    arm_servo_lag_s: float = 0.0
    """How long [s] the arm joints trail a command that moves at a constant speed (a position
    servo's velocity gain over its stiffness): the controller commands the arms that much ahead
    (0: not known, no lead)."""
    arm_joint_damping: float = 0.0
    """The arm joints' friction per speed [N m s/rad] that their motors' torque overcomes beside
    the motion's own needs (the look-ahead plan keeps the sum within the torque limits; 0: not
    known)."""
    arm_servo_stiffness: float = 0.0
    """The arm servos' stiffness [N m/rad] (a position servo's proportional gain): the controller
    adds to each arm command the torque the motion needs (gravity and inertia,
    :func:`naoteleop.kinematics.chain_torques`) over it (0: not known, no torque feed-forward)."""
    has_ground_truth: ClassVar[bool] = False
    """A simulator's world state is readable: ``RobotState.extra`` holds ``left_sole_height_m``,
    ``right_sole_height_m`` and ``tilt_deg``, and the ``ground_truth_*`` methods answer."""

    def ground_truth_com(self) -> FloatArray:
        """(3,) the true whole-body centre of mass in the world frame [m]; only where
        :attr:`has_ground_truth`."""
        raise NotImplementedError(f"{self.name}: no ground truth (has_ground_truth is False)")

    def ground_truth_contacts(self, support: str) -> FloatArray:
        """(k, 2) the supporting soles' contact points (``"double"``: both soles') on the floor,
        world frame [m]; only where :attr:`has_ground_truth`."""
        raise NotImplementedError(f"{self.name}: no ground truth (has_ground_truth is False)")

    def ground_truth_margin(self, support: str) -> float:
        """Signed margin [m] of :meth:`ground_truth_com` to the hull of
        :meth:`ground_truth_contacts` (positive inside)."""
        polygon = geometry.convex_hull(self.ground_truth_contacts(support))
        return geometry.signed_margin(self.ground_truth_com()[:2], polygon)

    @abc.abstractmethod
    def read(self) -> RobotState:
        """The latest measured state."""

    @abc.abstractmethod
    def command(self, angles: Mapping[str, float], fraction_max_speed: float = 1.0) -> None:
        """Send joint position targets {name: rad}; joints not named keep their last target."""

    @abc.abstractmethod
    def advance(self, dt: float) -> None:
        """Let ``dt`` [s] of time pass: a simulation steps, a real robot's adapter may wait."""

    def wake_up(self) -> None:
        """Turn motor stiffness on (a no-op for backends that have no stiffness)."""

    def rest(self) -> None:
        """Go to a safe posture and turn stiffness off (a no-op where that means nothing)."""

    def close(self) -> None:
        """Release the connection or simulator; idempotent."""


def check_fraction(fraction_max_speed: float) -> float:
    """``fraction_max_speed`` as a float, or :class:`InvalidInputError` unless it is in (0, 1]."""
    value = float(fraction_max_speed)
    if not 0.0 < value <= 1.0:
        raise InvalidInputError(f"fraction_max_speed must be in (0, 1], got {fraction_max_speed}")
    return value


def indexed_targets(angles: Mapping[str, float], index: Mapping[str, int]) -> list[tuple[int, float]]:
    """[(index, rad)] of a command {joint: rad} for a model whose joints are ``index``'s keys.

    A NAO joint the model leaves out (the hands) is accepted and skipped. Raises
    :class:`UnknownNameError` (naming the valid joints) for any other name and
    :class:`InvalidInputError` for a value that is not finite; nothing is returned then, so a
    backend applies all of a command or none of it."""
    out: list[tuple[int, float]] = []
    for name, raw in angles.items():
        if name not in index:
            if name in nao.JOINTS:  # hands: accepted, not modelled
                continue
            raise UnknownNameError("joint", name, tuple(index))
        value = float(raw)
        if not math.isfinite(value):
            raise InvalidInputError(f"command for {name} is not finite: {value}")
        out.append((index[name], value))
    return out


def __getattr__(name: str) -> Any:
    """``make_robot`` and ``BACKENDS`` moved to :mod:`naoteleop.robots`; importable from here too
    (looked up on use, so that this module does not import the registry that imports it)."""
    if name in ("make_robot", "BACKENDS"):
        import naoteleop.robots

        return getattr(naoteleop.robots, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
