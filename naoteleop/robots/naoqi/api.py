"""NAOqi's names for a NAO H25: body joints in ``ALMotion``'s order, chains, effectors, frames, and
the ``ALMemory`` keys of the inertial unit and the foot pressure sensors (FSRs). Shared by the
client (:class:`~naoteleop.robots.naoqi.NaoqiRobot`) and the virtual NAO."""

from __future__ import annotations

from collections.abc import Sequence

from naoteleop import nao
from naoteleop.errors import UnknownNameError

GRAVITY = 9.80665  # [m/s^2], to turn the FSRs' kilograms into newtons

NAOQI_BODY_NAMES: tuple[str, ...] = (
    "HeadYaw", "HeadPitch",
    "LShoulderPitch", "LShoulderRoll", "LElbowYaw", "LElbowRoll", "LWristYaw", "LHand",
    "LHipYawPitch", "LHipRoll", "LHipPitch", "LKneePitch", "LAnklePitch", "LAnkleRoll",
    "RHipYawPitch", "RHipRoll", "RHipPitch", "RKneePitch", "RAnklePitch", "RAnkleRoll",
    "RShoulderPitch", "RShoulderRoll", "RElbowYaw", "RElbowRoll", "RWristYaw", "RHand",
)  # fmt: skip
"""``ALMotion.getBodyNames("Body")`` of a NAO H25, in NAOqi's order (Head, LArm, LLeg, RLeg, RArm)."""

NAOQI_CHAINS: dict[str, tuple[str, ...]] = {
    "Head": NAOQI_BODY_NAMES[0:2],
    "LArm": NAOQI_BODY_NAMES[2:8],
    "LLeg": NAOQI_BODY_NAMES[8:14],
    "RLeg": NAOQI_BODY_NAMES[14:20],
    "RArm": NAOQI_BODY_NAMES[20:26],
}
"""NAOqi's chain names and their joints (the arms include WristYaw and Hand)."""

INERTIAL_KEYS: tuple[str, str] = (
    "Device/SubDeviceList/InertialSensor/AngleX/Sensor/Value",
    "Device/SubDeviceList/InertialSensor/AngleY/Sensor/Value",
)
"""ALMemory keys of the torso angles relative to gravity [rad]: roll (X) and pitch (Y)."""


def fsr_key(side: str, sensor: str) -> str:
    """ALMemory key of one foot pressure sensor [kg]; ``side`` is ``"L"`` or ``"R"``, ``sensor``
    one of :data:`naoteleop.nao.FSR_NAMES`."""
    return f"Device/SubDeviceList/{side}Foot/FSR/{sensor}/Sensor/Value"


FSR_KEYS: tuple[str, ...] = tuple(fsr_key(side, s) for side in ("L", "R") for s in nao.FSR_NAMES)
"""The eight FSR keys: the left foot's four (in :data:`naoteleop.nao.FSR_NAMES` order), then the right's."""

SENSOR_KEYS: tuple[str, ...] = (*INERTIAL_KEYS, *FSR_KEYS)

FRAME_TORSO = 0  # ALMotion's frame constants
AXIS_MASK_VEL = 7  # x, y and z: position only
EFFECTORS: tuple[str, ...] = ("Head", "LArm", "RArm", "LLeg", "RLeg", "Torso")


def joint_names(names: str | Sequence[str]) -> list[str]:
    """Expand NAOqi ``names`` (a joint, a chain, ``"Body"``, or a list of those) into joint names.

    Raises :class:`UnknownNameError` listing the valid joints and chains."""
    items = [names] if isinstance(names, str) else list(names)
    out: list[str] = []
    for item in items:
        item = str(item)
        if item in ("Body", "Joints", "JointActuators", "Actuators"):
            out.extend(NAOQI_BODY_NAMES)
        elif item in NAOQI_CHAINS:
            out.extend(NAOQI_CHAINS[item])
        elif item in NAOQI_BODY_NAMES:
            out.append(item)
        else:
            raise UnknownNameError("joint or chain", item, (*NAOQI_CHAINS, "Body", *NAOQI_BODY_NAMES))
    return out
