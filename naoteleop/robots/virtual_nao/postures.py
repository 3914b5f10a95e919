"""NAO's predefined postures and the virtual ALRobotPosture.

The eight postures of NAOqi's ALRobotPosture for NAO (``Stand``, ``StandInit``, ``StandZero``,
``Crouch``, ``Sit``, ``SitRelax``, ``LyingBelly``, ``LyingBack``) with their families. NAOqi ships
them as a posture library, not as a table: ``StandZero`` is documented as every joint at zero
(the elbows then sit at their limit nearest zero); ``StandInit`` is naoteleop's
:data:`naoteleop.nao.STAND_INIT` (the controller's safe posture); the others are the joint values
a NAO shows in them, to about 0.05 rad. Each posture also gives the torso's pitch relative to
gravity [rad] that the kinematic NAO's inertial unit then reports (it has no physics to find it).

``goToPosture`` tells the truth: it returns True only when the sensed joints end within
:data:`POSTURE_TOLERANCE_RAD` of the posture and the torso within :data:`TORSO_TOLERANCE_RAD` of
the posture's inclination (with ``--physics``, a robot that fell or slid is not in the posture).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from naoteleop import nao
from naoteleop.robots.naoqi import NAOQI_BODY_NAMES
from naoteleop.robots.virtual_nao.core import Core, NaoqiError, fraction, qi, served

_ARMS_DOWN = {
    "LShoulderPitch": 1.40, "LShoulderRoll": 0.25, "LElbowYaw": -1.39, "LElbowRoll": -0.99, "LWristYaw": 0.0,
    "RShoulderPitch": 1.40, "RShoulderRoll": -0.25, "RElbowYaw": 1.39, "RElbowRoll": 0.99, "RWristYaw": 0.0,
    "LHand": 0.25, "RHand": 0.25,
}  # fmt: skip
_HEAD = {"HeadYaw": 0.0, "HeadPitch": 0.0}
_ARMS_ALONG = {
    "LShoulderPitch": 1.50, "LShoulderRoll": 0.10, "LElbowYaw": -1.40, "LElbowRoll": -0.10, "LWristYaw": 0.0,
    "RShoulderPitch": 1.50, "RShoulderRoll": -0.10, "RElbowYaw": 1.40, "RElbowRoll": 0.10, "RWristYaw": 0.0,
    "LHand": 0.25, "RHand": 0.25,
}  # fmt: skip


def _legs(hip_yaw_pitch: float, hip_roll: float, hip_pitch: float, knee: float, ankle_pitch: float,
          ankle_roll: float) -> dict[str, float]:  # fmt: skip
    """Both legs, mirrored in roll."""
    out = {}
    for side, sign in (("L", 1.0), ("R", -1.0)):
        out.update({
            f"{side}HipYawPitch": hip_yaw_pitch, f"{side}HipRoll": sign * hip_roll,
            f"{side}HipPitch": hip_pitch, f"{side}KneePitch": knee,
            f"{side}AnklePitch": ankle_pitch, f"{side}AnkleRoll": sign * ankle_roll,
        })  # fmt: skip
    return out


_LYING = {**_HEAD, **_ARMS_ALONG, **_legs(0.0, 0.0, 0.0, 0.0, 0.0, 0.0)}  # on the back or the belly


def _elbows_zero() -> dict[str, float]:
    return {"LElbowRoll": nao.JOINTS["LElbowRoll"].upper, "RElbowRoll": nao.JOINTS["RElbowRoll"].lower}


@dataclass(frozen=True)
class Posture:
    """A predefined posture: joint angles {name: rad}, family, torso pitch [rad] (positive: forward)."""

    angles: dict[str, float]
    family: str
    torso_pitch_rad: float = 0.0


PREDEFINED: dict[str, Posture] = {
    "Stand": Posture({**_HEAD, **_ARMS_DOWN, **_legs(0.0, 0.0, -0.17, 0.35, -0.18, 0.0)}, "Standing"),
    "StandInit": Posture({**nao.STAND_INIT, "LHand": 0.25, "RHand": 0.25}, "Standing"),
    "StandZero": Posture({**{n: 0.0 for n in NAOQI_BODY_NAMES}, **_elbows_zero()}, "Standing"),
    "Crouch": Posture(
        {
            **_HEAD,
            "LShoulderPitch": 1.55,
            "LShoulderRoll": 0.15,
            "LElbowYaw": -1.22,
            "LElbowRoll": -0.52,
            "LWristYaw": 0.0,
            "LHand": 0.25,
            "RShoulderPitch": 1.55,
            "RShoulderRoll": -0.15,
            "RElbowYaw": 1.22,
            "RElbowRoll": 0.52,
            "RWristYaw": 0.0,
            "RHand": 0.25,
            **_legs(0.0, 0.0, -0.87, 2.11, -1.18, 0.0),
        },
        "Crouching",
    ),
    "Sit": Posture(
        {
            **_HEAD,
            "LShoulderPitch": 0.86,
            "LShoulderRoll": 0.30,
            "LElbowYaw": -0.50,
            "LElbowRoll": -1.20,
            "LWristYaw": 0.0,
            "LHand": 0.30,
            "RShoulderPitch": 0.86,
            "RShoulderRoll": -0.30,
            "RElbowYaw": 0.50,
            "RElbowRoll": 1.20,
            "RWristYaw": 0.0,
            "RHand": 0.30,
            **_legs(-0.61, 0.26, -1.53, 1.40, 0.84, 0.0),
        },
        "Sitting",
    ),
    "SitRelax": Posture(
        {
            **_HEAD,
            "LShoulderPitch": 2.00,
            "LShoulderRoll": 0.20,
            "LElbowYaw": -1.00,
            "LElbowRoll": -0.10,
            "LWristYaw": 0.0,
            "LHand": 0.30,
            "RShoulderPitch": 2.00,
            "RShoulderRoll": -0.20,
            "RElbowYaw": 1.00,
            "RElbowRoll": 0.10,
            "RWristYaw": 0.0,
            "RHand": 0.30,
            **_legs(-0.61, 0.26, -1.10, 1.40, 0.84, 0.0),
        },
        "Sitting",
        -0.40,
    ),
    "LyingBelly": Posture(
        _LYING,
        "LyingBelly",
        math.pi / 2,
    ),
    "LyingBack": Posture(
        _LYING,
        "LyingBack",
        -math.pi / 2,
    ),
}
"""NAO's predefined postures (see the module docstring)."""

POSTURES: dict[str, dict[str, float]] = {
    name: {n: min(max(v, nao.JOINTS[n].lower), nao.JOINTS[n].upper) for n, v in p.angles.items()}
    for name, p in PREDEFINED.items()
}
"""{posture: {joint: rad}} inside the joint limits (the form older code imports)."""

POSTURE_FAMILY: dict[str, str] = {name: p.family for name, p in PREDEFINED.items()}
FAMILIES: tuple[str, ...] = ("Standing", "Crouching", "Sitting", "LyingBelly", "LyingBack", "Unknown")
POSTURE_TOLERANCE_RAD = 0.05  # getPosture names a posture when every joint is this close
FAMILY_TOLERANCE_RAD = 0.35  # getPostureFamily: the family of the posture every joint is this close to
REACHED_TOLERANCE_RAD = 0.10  # goToPosture: every sensed joint this close at the end
TORSO_TOLERANCE_RAD = math.radians(20.0)  # goToPosture: torso inclination this close
REST_SPEED = 0.2  # fractionMaxSpeed of rest() and of wakeUp's standing up
PHYSICS_POSTURE_SPEED = 0.25
"""With --physics, postures interpolate at most this fraction of the joints' speed limits
(``maxSpeedFraction`` is a maximum in NAOqi too): faster, the MuJoCo NAO falls between postures."""


def posture_vector(name: str) -> np.ndarray:
    angles = POSTURES[name]
    return np.array([angles[n] for n in NAOQI_BODY_NAMES])


def torso_pitch(core: Core) -> float:
    """The torso pitch the inertial unit reads [rad] (under the lock)."""
    return float(core.state.torso_angle_y or 0.0) + core.posture_pitch


def current_posture(core: Core, tolerance_rad: float = POSTURE_TOLERANCE_RAD) -> str:
    """The posture whose joints are all within ``tolerance_rad`` of the sensed angles and whose
    torso pitch matches, else ``"Unknown"``."""
    with core.lock:
        sensed = core.sensed.copy()
        pitch = torso_pitch(core)
        roll = float(core.state.torso_angle_x or 0.0)
    best, best_error = "Unknown", math.inf
    for name, posture in PREDEFINED.items():
        error = float(np.max(np.abs(sensed - posture_vector(name))))
        tilted = abs(pitch - posture.torso_pitch_rad) > TORSO_TOLERANCE_RAD or abs(roll) > TORSO_TOLERANCE_RAD
        if error < tolerance_rad and not tilted and error < best_error:
            best, best_error = name, error
    return best


def go_to_posture(core: Core, name: str, speed_fraction: float) -> bool:
    """Interpolate to posture ``name`` (blocking) and say honestly whether the robot got there."""
    posture = PREDEFINED[name]
    if core.robot.has_contacts:  # a physical NAO: no faster than it stays on its feet
        speed_fraction = min(speed_fraction, PHYSICS_POSTURE_SPEED)
    core.go_to(POSTURES[name], speed_fraction)
    if not core.robot.has_imu:
        with core.lock:  # no physics to find the torso's inclination: the posture gives it
            core.posture_pitch = posture.torso_pitch_rad
    core.sleep_sim(0.3)  # let the body settle before judging
    with core.lock:
        error = float(np.max(np.abs(core.sensed - posture_vector(name))))
        pitch = torso_pitch(core)
        roll = float(core.state.torso_angle_x or 0.0)
        fell = bool(core.state.fell) and posture.family in ("Standing", "Crouching")
    upright = abs(pitch - posture.torso_pitch_rad) <= TORSO_TOLERANCE_RAD and abs(roll) <= TORSO_TOLERANCE_RAD
    return error <= REACHED_TOLERANCE_RAD and upright and not fell


def posture_name(value: Any) -> str:
    name = str(value)
    if name not in PREDEFINED:
        raise NaoqiError(f"unknown posture {name!r}: valid are {', '.join(PREDEFINED)}")
    return name


@qi.multiThreaded()
class ALRobotPosture:
    """The virtual ALRobotPosture (NAOqi 2.8 method names and arguments)."""

    def __init__(self, core: Core) -> None:
        self.core = core
        self.max_try = 3

    @served("ALRobotPosture")
    def goToPosture(self, postureName: Any, maxSpeedFraction: Any) -> bool:
        """Stiffens the body and interpolates to the posture (blocking); True only if it got there.
        An unknown name returns False, as NAOqi does."""
        return self._go("goToPosture", postureName, maxSpeedFraction)

    @served("ALRobotPosture")
    def applyPosture(self, postureName: Any, maxSpeedFraction: Any) -> bool:
        """As goToPosture (NAOqi's applyPosture skips the path planning; here both interpolate)."""
        return self._go("applyPosture", postureName, maxSpeedFraction)

    def _go(self, method: str, posture_name: Any, max_speed_fraction: Any) -> bool:
        self.core.log("ALRobotPosture", method, posture_name, max_speed_fraction)
        speed = fraction(max_speed_fraction)
        if str(posture_name) not in PREDEFINED:
            return False
        return go_to_posture(self.core, str(posture_name), speed)

    @served("ALRobotPosture")
    def getPosture(self) -> str:
        self.core.log("ALRobotPosture", "getPosture")
        return current_posture(self.core)

    @served("ALRobotPosture")
    def getPostureFamily(self) -> str:
        self.core.log("ALRobotPosture", "getPostureFamily")
        return POSTURE_FAMILY.get(current_posture(self.core, FAMILY_TOLERANCE_RAD), "Unknown")

    @served("ALRobotPosture")
    def getPostureList(self) -> list[str]:
        self.core.log("ALRobotPosture", "getPostureList")
        return list(PREDEFINED)

    @served("ALRobotPosture")
    def getPostureFamilyList(self) -> list[str]:
        self.core.log("ALRobotPosture", "getPostureFamilyList")
        return list(FAMILIES)

    @served("ALRobotPosture")
    def setMaxTryNumber(self, maxTryNumber: Any) -> None:
        self.core.log("ALRobotPosture", "setMaxTryNumber", maxTryNumber)
        self.max_try = int(maxTryNumber)

    @served("ALRobotPosture")
    def stopMove(self) -> None:
        self.core.log("ALRobotPosture", "stopMove")
        with self.core.lock:
            self.core.target = self.core.command.copy()
