"""The whole-body QP's weights, gains and margins (:class:`WholeBodyConfig`)."""

from __future__ import annotations

import math
from dataclasses import dataclass

from naoteleop.errors import InvalidInputError, UnknownNameError
from naoteleop.wholebody.body import KINEMATICS


@dataclass(frozen=True)
class WholeBodyConfig:
    """Weights, gains and margins of the whole-body QP.

    Attributes:
        dt: tick period [s].
        velocity_fraction: joint speed bound as a fraction of NAO's limits (as the safety layer).
        hand_gain: K of the hand tasks [1/s] (the seed's K = 10 /s).
        hand_weight, swing_weight, torso_weight, com_weight: task weights (rows in metres or
            radians).
        posture_weight: weight of the pull toward StandInit (per joint) [1/rad^2 scale].
        posture_gain: its gain [1/s].
        damping: weight on the step itself (Levenberg-Marquardt style).
        shrink_m: the support polygon is shrunk by this [m] for the CoM and capture point.
        com_gain: CoM task gain [1/s]; com_speed_mps caps its speed [m/s].
        swing_speed_mps: cap on the swing sole's speed [m/s].
        swing_clearance_m: height the swing sole reaches before it moves sideways [m].
        shift_tolerance_m: distance of the CoM to the future support foot's centre before the
            support switches [m].
        capture_point: constrain the capture point as well as the CoM.
        max_offset_m: (3,) bounds on |swing sole offset| per axis [m].
        torso_gain: gain of the torso orientation task [1/s].
        max_hand_error_m: a hand's error is clipped to this length before the gain [m] (a target
            out of reach pulls steadily instead of overshooting the stretched arm).
        kinematics: ``"auto"`` (MuJoCo if installed, else numpy), ``"mujoco"`` or ``"numpy"``.
    """

    dt: float = 0.01
    velocity_fraction: float = 0.9
    hand_gain: float = 10.0
    hand_weight: float = 1.0
    swing_weight: float = 10.0
    torso_weight: float = 0.1
    com_weight: float = 3.0
    posture_weight: float = 2e-5
    posture_gain: float = 1.0
    damping: float = 1e-4
    shrink_m: float = 0.012
    com_gain: float = 3.0
    com_speed_mps: float = 0.04
    swing_speed_mps: float = 0.08
    swing_clearance_m: float = 0.015
    shift_tolerance_m: float = 0.006
    capture_point: bool = True
    max_offset_m: tuple[float, float, float] = (0.08, 0.06, 0.12)
    torso_gain: float = 5.0
    max_hand_error_m: float = 0.05
    kinematics: str = "auto"

    def __post_init__(self) -> None:
        if self.kinematics not in KINEMATICS:
            raise UnknownNameError("whole-body kinematics", self.kinematics, KINEMATICS)
        for name in ("dt", "velocity_fraction", "hand_weight", "swing_weight", "com_weight"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise InvalidInputError(f"WholeBodyConfig.{name} must be > 0, got {value}")
