"""The NAO H25 humanoid (V5 geometry) as data.

Everything here is a constant: joint names (NAOqi's), limits, the kinematic chains as modified
Denavit-Hartenberg (Craig) tables with a fixed base and effector transform, link masses, centres
of mass and inertias, and the sole contact polygons. Lengths are Aldebaran's published values;
limits, masses, CoMs and inertias are those of the NaoH25V50 model that qibullet's wheel ships
(which the tests read as an independent reference).

Frames: the torso frame is NAO's (x forward, y left, z up, origin at the torso joint).
A chain's joint ``i`` turns about the z axis of MDH frame ``i``; one MDH row is
``(theta_offset, d, a, alpha)`` with the modified convention of DQRobotics'
``DQ_SerialManipulatorMDH``: ``T_{i-1,i} = Rx(alpha) Tx(a) Rz(theta_offset + q_i) Tz(d)``.

Where this deviates from the seed thesis (tables 3.2-3.5):

* the arm table lacks ElbowOffsetY (15 mm): here it is ``a`` of the ElbowYaw row;
* the seed gives one table for both arms and one for both legs; mirrored chains need mirrored
  twists and offsets (right arm: ``theta_2 = -pi/2`` and the following twists negated; left leg:
  base twist ``-3 pi/4`` and ``theta_2 = +pi/4``). The seed's tables are the left arm and the
  right leg;
* the first twist of each chain is moved into the base transform, and the effector transforms
  are the inverse of the last MDH frame's zero-pose rotation, so that each effector frame is the
  URDF's ``l_gripper``/``r_gripper``/``l_sole``/``r_sole`` (torso-aligned at q = 0);
* the URDF places ``r_gripper`` at HandOffsetZ 12.13 mm below the wrist and ``l_gripper`` at
  12.31 mm (Aldebaran's figure); each side follows the URDF.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass
from typing import Literal, NamedTuple

import numpy as np
from numpy.typing import NDArray

from naoteleop.errors import UnknownNameError

FloatArray = NDArray[np.float64]

# --- Lengths [m] (Aldebaran, NAO H25 V5) -------------------------------------------------------
NECK_OFFSET_Z = 0.1265
SHOULDER_OFFSET_Y = 0.098
SHOULDER_OFFSET_Z = 0.100
UPPER_ARM_LENGTH = 0.105
ELBOW_OFFSET_Y = 0.015
LOWER_ARM_LENGTH = 0.05595
HAND_OFFSET_X = 0.05775
HAND_OFFSET_Z_LEFT = 0.01231
HAND_OFFSET_Z_RIGHT = 0.01213  # the URDF's value; Aldebaran's documentation gives 0.01231
HIP_OFFSET_Y = 0.050
HIP_OFFSET_Z = 0.085
THIGH_LENGTH = 0.100
TIBIA_LENGTH = 0.1029
FOOT_HEIGHT = 0.04511

CHAINS: tuple[str, ...] = ("LArm", "RArm", "LLeg", "RLeg")
ALL_CHAINS: tuple[str, ...] = ("Head", *CHAINS)

Support = Literal["double", "left", "right"]
"""Which feet carry the robot: both, the left one (the right foot lifted) or the right one."""
SUPPORTS: tuple[Support, ...] = ("double", "left", "right")
Side = Literal["left", "right"]
SIDES: tuple[Side, ...] = ("left", "right")


@dataclass(frozen=True)
class Joint:
    """One revolute joint: NAOqi name, position limits [rad], velocity [rad/s], torque [N m]."""

    name: str
    lower: float
    upper: float
    velocity: float
    effort: float


# name, lower, upper, max velocity, max effort (values of the NaoH25V50 URDF)
_JOINT_ROWS: tuple[tuple[str, float, float, float, float], ...] = (
    ("HeadYaw", -2.08567, 2.08567, 8.26797, 1.547),
    ("HeadPitch", -0.671952, 0.514872, 7.19407, 1.532),
    ("LShoulderPitch", -2.08567, 2.08567, 8.26797, 1.329),
    ("LShoulderRoll", -0.314159, 1.32645, 7.19407, 1.7835),
    ("LElbowYaw", -2.08567, 2.08567, 8.26797, 1.547),
    ("LElbowRoll", -1.54462, -0.0349066, 7.19407, 1.532),
    ("LWristYaw", -1.82387, 1.82387, 24.6229, 0.4075),
    ("LHand", 0.0, 1.0, 8.33, 0.292),
    ("RShoulderPitch", -2.08567, 2.08567, 8.26797, 1.329),
    ("RShoulderRoll", -1.32645, 0.314159, 7.19407, 1.783),
    ("RElbowYaw", -2.08567, 2.08567, 8.26797, 1.547),
    ("RElbowRoll", 0.0349066, 1.54462, 7.19407, 1.532),
    ("RWristYaw", -1.82387, 1.82387, 24.6229, 0.4075),
    ("RHand", 0.0, 1.0, 8.33, 0.292),
    ("LHipYawPitch", -1.14529, 0.740718, 4.16174, 3.348),
    ("LHipRoll", -0.379435, 0.79046, 4.16174, 3.348),
    ("LHipPitch", -1.53589, 0.48398, 6.40239, 3.023),
    ("LKneePitch", -0.0923279, 2.11255, 6.40239, 3.023),
    ("LAnklePitch", -1.18944, 0.922581, 6.40239, 3.023),
    ("LAnkleRoll", -0.397761, 0.768992, 4.16174, 3.348),
    ("RHipYawPitch", -1.14529, 0.740718, 4.16174, 3.348),
    ("RHipRoll", -0.79046, 0.379435, 4.16174, 3.348),
    ("RHipPitch", -1.53589, 0.48398, 6.40239, 3.0226),
    ("RKneePitch", -0.0923279, 2.11255, 6.40239, 3.0226),
    ("RAnklePitch", -1.1863, 0.932006, 6.40239, 3.0226),
    ("RAnkleRoll", -0.768992, 0.397761, 4.16174, 3.348),
)

JOINTS: dict[str, Joint] = {row[0]: Joint(*row) for row in _JOINT_ROWS}
"""Every actuated joint of the NAO H25, keyed by NAOqi name (hands included)."""

BODY_JOINTS: tuple[str, ...] = tuple(name for name in JOINTS if not name.endswith("Hand"))
"""The 24 joints of the kinematic chains (the two hand grippers left out)."""


def _rot_x(angle: float) -> FloatArray:
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def _transform(rotation: FloatArray, translation: tuple[float, float, float]) -> FloatArray:
    T = np.eye(4)
    T[:3, :3] = rotation
    T[:3, 3] = translation
    return T


@dataclass(frozen=True)
class ChainModel:
    """One kinematic chain of the NAO.

    Attributes:
        name: ``"LArm"``, ``"RArm"``, ``"LLeg"``, ``"RLeg"`` or ``"Head"``.
        joints: NAOqi joint names, base to tip.
        mdh: (n, 4) modified DH rows ``(theta_offset [rad], d [m], a [m], alpha [rad])``.
        T_torso_from_base: (4, 4) pose of MDH frame 0 in the torso frame.
        T_last_from_effector: (4, 4) pose of the effector in the last MDH frame.
        effector: the URDF frame name of the effector.
    """

    name: str
    joints: tuple[str, ...]
    mdh: FloatArray
    T_torso_from_base: FloatArray
    T_last_from_effector: FloatArray
    effector: str

    @property
    def dof(self) -> int:
        return len(self.joints)

    @property
    def base_in_torso(self) -> FloatArray:
        """(3,) position of the chain base (shoulder, hip or neck joint) in the torso frame [m]."""
        return self.T_torso_from_base[:3, 3].copy()


_HALF_PI = np.pi / 2
_QUARTER_PI = np.pi / 4

# Zero-pose rotation of the last MDH frame in the torso frame, as columns; the effector
# transform undoes it so that effectors are torso-aligned at q = 0 (like the URDF frames).
_R_LAST_LARM = np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])  # (Y, Z, X)
_R_LAST_RARM = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])  # (-Y, -Z, X)
_R_LAST_LEG = np.array([[0.0, 0.0, 1.0], [0.0, -1.0, 0.0], [1.0, 0.0, 0.0]])  # (Z, -Y, X)
_R_LAST_HEAD = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]])  # (X, -Z, Y)


def _effector(R_torso_from_last: FloatArray, offset_in_torso: tuple[float, float, float]) -> FloatArray:
    """Effector pose in the last MDH frame, given a torso-aligned offset from that frame's origin."""
    R_last_from_torso = R_torso_from_last.T
    return _transform(R_last_from_torso, tuple(R_last_from_torso @ np.asarray(offset_in_torso)))


def _arm_rows(side: float) -> FloatArray:
    """MDH rows of an arm; ``side`` is +1 for the left arm, -1 for the right."""
    return np.array(
        [
            [0.0, 0.0, 0.0, 0.0],  # ShoulderPitch (twist -pi/2 in the base)
            [side * _HALF_PI, 0.0, 0.0, _HALF_PI],  # ShoulderRoll
            [0.0, UPPER_ARM_LENGTH, ELBOW_OFFSET_Y, side * _HALF_PI],  # ElbowYaw
            [0.0, 0.0, 0.0, -side * _HALF_PI],  # ElbowRoll
            [0.0, LOWER_ARM_LENGTH, 0.0, side * _HALF_PI],  # WristYaw
        ]
    )


def _leg_rows(side: float) -> FloatArray:
    """MDH rows of a leg; ``side`` is +1 for the left leg, -1 for the right."""
    return np.array(
        [
            [-_HALF_PI, 0.0, 0.0, 0.0],  # HipYawPitch (twist in the base)
            [side * _QUARTER_PI, 0.0, 0.0, -_HALF_PI],  # HipRoll
            [0.0, 0.0, 0.0, _HALF_PI],  # HipPitch
            [0.0, 0.0, -THIGH_LENGTH, 0.0],  # KneePitch
            [0.0, 0.0, -TIBIA_LENGTH, 0.0],  # AnklePitch
            [0.0, 0.0, 0.0, -_HALF_PI],  # AnkleRoll
        ]
    )


def _arm_joints(prefix: str) -> tuple[str, ...]:
    return tuple(prefix + j for j in ("ShoulderPitch", "ShoulderRoll", "ElbowYaw", "ElbowRoll", "WristYaw"))


def _leg_joints(prefix: str) -> tuple[str, ...]:
    return tuple(
        prefix + j for j in ("HipYawPitch", "HipRoll", "HipPitch", "KneePitch", "AnklePitch", "AnkleRoll")
    )


CHAIN_MODELS: dict[str, ChainModel] = {
    "Head": ChainModel(
        "Head",
        ("HeadYaw", "HeadPitch"),
        np.array([[0.0, 0.0, 0.0, 0.0], [0.0, 0.0, 0.0, -_HALF_PI]]),
        _transform(np.eye(3), (0.0, 0.0, NECK_OFFSET_Z)),
        _effector(_R_LAST_HEAD, (0.0, 0.0, 0.0)),
        "Head",
    ),
    "LArm": ChainModel(
        "LArm",
        _arm_joints("L"),
        _arm_rows(+1.0),
        _transform(_rot_x(-_HALF_PI), (0.0, SHOULDER_OFFSET_Y, SHOULDER_OFFSET_Z)),
        _effector(_R_LAST_LARM, (HAND_OFFSET_X, 0.0, -HAND_OFFSET_Z_LEFT)),
        "l_gripper",
    ),
    "RArm": ChainModel(
        "RArm",
        _arm_joints("R"),
        _arm_rows(-1.0),
        _transform(_rot_x(-_HALF_PI), (0.0, -SHOULDER_OFFSET_Y, SHOULDER_OFFSET_Z)),
        _effector(_R_LAST_RARM, (HAND_OFFSET_X, 0.0, -HAND_OFFSET_Z_RIGHT)),
        "r_gripper",
    ),
    "LLeg": ChainModel(
        "LLeg",
        _leg_joints("L"),
        _leg_rows(+1.0),
        _transform(_rot_x(-3 * _QUARTER_PI), (0.0, HIP_OFFSET_Y, -HIP_OFFSET_Z)),
        _effector(_R_LAST_LEG, (0.0, 0.0, -FOOT_HEIGHT)),
        "l_sole",
    ),
    "RLeg": ChainModel(
        "RLeg",
        _leg_joints("R"),
        _leg_rows(-1.0),
        _transform(_rot_x(-_QUARTER_PI), (0.0, -HIP_OFFSET_Y, -HIP_OFFSET_Z)),
        _effector(_R_LAST_LEG, (0.0, 0.0, -FOOT_HEIGHT)),
        "r_sole",
    ),
}


def chain(name: str) -> ChainModel:
    """The :class:`ChainModel` of ``name``; raises :class:`UnknownNameError` listing the choices."""
    try:
        return CHAIN_MODELS[name]
    except KeyError:
        raise UnknownNameError("chain", name, ALL_CHAINS) from None


def joint_names(chain_name: str) -> tuple[str, ...]:
    """NAOqi joint names of a chain, base to tip."""
    return chain(chain_name).joints


class Limits(NamedTuple):
    """Limits of some joints, each (n,) in the order the joints were named."""

    lower: FloatArray  # [rad]
    upper: FloatArray  # [rad]
    velocity: FloatArray  # [rad/s]


def limits_of(names: Iterable[str]) -> Limits:
    """(lower, upper, velocity) limits of the joints ``names`` (new arrays); raises
    :class:`UnknownNameError` for a name that is not a joint."""
    rows = [joint(n) for n in names]
    return Limits(
        np.array([j.lower for j in rows], dtype=float),
        np.array([j.upper for j in rows], dtype=float),
        np.array([j.velocity for j in rows], dtype=float),
    )


def limits(chain_name: str) -> tuple[FloatArray, FloatArray]:
    """(lower, upper) position limits of a chain's joints [rad], each of shape (n,)."""
    lower, upper, _ = limits_of(joint_names(chain_name))
    return lower, upper


def velocity_limits(chain_name: str) -> FloatArray:
    """(n,) maximum joint speeds of a chain [rad/s]."""
    return limits_of(joint_names(chain_name)).velocity


def effort_limits(chain_name: str) -> FloatArray:
    """(n,) maximum joint torques of a chain [N m] (the URDF's effort)."""
    return np.array([joint(n).effort for n in joint_names(chain_name)], dtype=float)


def joint(name: str) -> Joint:
    """The :class:`Joint` called ``name``; raises :class:`UnknownNameError` listing the choices."""
    try:
        return JOINTS[name]
    except KeyError:
        raise UnknownNameError("joint", name, JOINTS) from None


def chain_of(joint_name: str) -> str:
    """The chain a joint belongs to (``"LHand"`` belongs to ``"LArm"``)."""
    for model in CHAIN_MODELS.values():
        if joint_name in model.joints:
            return model.name
    if joint_name in ("LHand", "RHand"):
        return joint_name[0] + "Arm"
    raise UnknownNameError("joint", joint_name, JOINTS)


# --- Mass properties ---------------------------------------------------------------------------


@dataclass(frozen=True)
class Link:
    """A rigid body of the NAO.

    Attributes:
        name: the URDF link name.
        joint: the joint that moves it (``None`` for the torso).
        mass: [kg].
        com: (3,) centre of mass in the link frame [m]; link frames are torso-aligned at q = 0
            and have their origin on the moving joint's axis (the URDF's convention).
        inertia: (6,) ``(ixx, iyy, izz, ixy, ixz, iyz)`` about the CoM, link axes [kg m^2].
    """

    name: str
    joint: str | None
    mass: float
    com: tuple[float, float, float]
    inertia: tuple[float, float, float, float, float, float]


LINKS: tuple[Link, ...] = (
    Link("torso", None, 1.04956, (-0.00413, 0.0, 0.04342),
         (0.00308361, 0.0028835, 0.0015924, 1.43116e-05, -3.30211e-05, -2.70793e-05)),
    Link("Neck", "HeadYaw", 0.07842, (-1e-05, 0.0, -0.02742),
         (1.60324e-05, 1.70394e-05, 5.53372e-06, 1.57e-09, 3.16276e-09, -5.295e-08)),
    Link("Head", "HeadPitch", 0.60533, (-0.00112, 0.0, 0.05258),
         (0.000957766, 0.000816836, 0.000984976, 8.78814e-06, 5.33702e-06, -2.99579e-05)),
    Link("LShoulder", "LShoulderPitch", 0.09304, (-0.00165, -0.02663, 0.00014),
         (1.83025e-05, 1.39005e-05, 2.01862e-05, 2.06011e-06, 1.88776e-09, -3.66592e-07)),
    Link("LBicep", "LShoulderRoll", 0.15777, (0.02455, 0.00563, 0.0033),
         (8.7181e-05, 0.000274712, 0.000241812, -2.53381e-05, -1.4213e-05, 4.71439e-07)),
    Link("LElbow", "LElbowYaw", 0.06483, (-0.02744, 0.0, -0.00014),
         (5.59588e-06, 2.66179e-05, 2.76294e-05, 4.21e-09, 2.92241e-07, -1.84e-09)),
    Link("LForeArm", "LElbowRoll", 0.07761, (0.02556, 0.00281, 0.00076),
         (2.46746e-05, 3.83837e-05, 3.59708e-05, 3.23152e-06, 1.58221e-06, 1.39194e-07)),
    Link("l_wrist", "LWristYaw", 0.18533, (0.03434, -0.00088, 0.00308),
         (6.86477e-05, 0.000135756, 0.000133228, 1.15465e-07, -2.87254e-06, 2.67539e-06)),
    Link("RShoulder", "RShoulderPitch", 0.09304, (-0.00165, 0.02663, 0.00014),
         (1.83025e-05, 1.39005e-05, 2.01862e-05, -2.06011e-06, 1.88776e-09, 3.66592e-07)),
    Link("RBicep", "RShoulderRoll", 0.15777, (0.02455, -0.00563, 0.0033),
         (0.000103401, 0.00027077, 0.000254529, 5.48849e-05, -1.32643e-05, 9.16707e-06)),
    Link("RElbow", "RElbowYaw", 0.06483, (-0.02744, 0.0, -0.00014),
         (5.59588e-06, 2.66179e-05, 2.76294e-05, 4.21e-09, 2.92241e-07, -1.84e-09)),
    Link("RForeArm", "RElbowRoll", 0.07761, (0.02556, -0.00281, 0.00076),
         (2.47331e-05, 3.84719e-05, 3.59319e-05, -3.2418e-06, 9.06451e-07, -1.38804e-07)),
    Link("r_wrist", "RWristYaw", 0.18533, (0.03434, 0.00088, 0.00308),
         (6.86477e-05, 0.000135756, 0.000133228, 1.13165e-05, -2.87254e-06, 3.68003e-06)),
    Link("LPelvis", "LHipYawPitch", 0.06981, (-0.00781, -0.01114, 0.02661),
         (2.3407e-05, 4.76355e-05, 4.97021e-05, 1.07922e-06, -1.76003e-06, 2.76058e-06)),
    Link("LHip", "LHipRoll", 0.14053, (-0.01549, 0.00029, -0.00515),
         (2.38445e-05, 6.08246e-05, 5.43691e-05, -6.53605e-07, 7.12893e-06, -2.14072e-07)),
    Link("LThigh", "LHipPitch", 0.38968, (0.00138, 0.00221, -0.05373),
         (0.000509844, 0.000465358, 0.000301098, 2.11296e-06, 5.64129e-05, -7.91029e-06)),
    Link("LTibia", "LKneePitch", 0.30142, (0.00453, 0.00225, -0.04936),
         (0.000446171, 0.000388084, 0.000185516, 3.70584e-06, -3.09008e-05, 6.01953e-06)),
    Link("LAnklePitch", "LAnklePitch", 0.13416, (0.00045, 0.00029, 0.00685),
         (3.22034e-05, 6.7943e-05, 5.48269e-05, -8.83212e-09, 4.27549e-06, 2.84849e-07)),
    Link("l_ankle", "LAnkleRoll", 0.17184, (0.02542, 0.0033, -0.03239),
         (8.72911e-05, 0.000353024, 0.000412846, 8.71925e-06, -2.10563e-06, 3.73459e-07)),
    Link("RPelvis", "RHipYawPitch", 0.06981, (-0.00781, 0.01114, 0.02661),
         (3.18766e-05, 5.18361e-05, 5.39657e-05, -1.07152e-06, -1.77295e-06, -7.00664e-06)),
    Link("RHip", "RHipRoll", 0.14053, (-0.01549, -0.00029, -0.00515),
         (2.38475e-05, 6.0824e-05, 5.43727e-05, 6.12085e-07, 7.10235e-06, 2.12392e-07)),
    Link("RThigh", "RHipPitch", 0.38968, (0.00138, -0.00221, -0.05373),
         (0.000510607, 0.0004665, 0.000301333, -2.02799e-06, 5.69893e-05, 7.09563e-06)),
    Link("RTibia", "RKneePitch", 0.30142, (0.00453, -0.00225, -0.04936),
         (0.000446921, 0.000387711, 0.000183741, -3.96872e-06, -3.94009e-05, -5.00034e-06)),
    Link("RAnklePitch", "RAnklePitch", 0.13416, (0.00045, -0.00029, 0.00685),
         (3.22017e-05, 6.79885e-05, 5.48747e-05, 4.68321e-08, 4.28821e-06, -2.71089e-07)),
    Link("r_ankle", "RAnkleRoll", 0.17184, (0.02542, -0.0033, -0.03239),
         (8.71513e-05, 0.000352156, 0.000412125, -8.53992e-06, -2.35184e-06, -4.81708e-07)),
)  # fmt: skip

TOTAL_MASS = float(sum(link.mass for link in LINKS))
"""[kg] 5.305 (the URDF's 5.3054 less the finger and sensor frames' 2 mg placeholders)."""
ARM_ROTOR_INERTIA = 0.001  # [kg m^2] an arm joint's reflected rotor inertia (gearbox), an estimate
LEG_ROTOR_INERTIA = 0.003  # [kg m^2] a leg joint's, an estimate (neither is published)

# --- Feet --------------------------------------------------------------------------------------

SOLE_POLYGON_LEFT: FloatArray = np.array(
    [[0.07025, 0.0299], [-0.03025, 0.0299], [-0.02965, -0.0191], [0.07025, -0.0231]]
)
"""(4, 2) xy of the left foot's FSR contact points in the l_sole frame [m], counter-clockwise:
front-left, rear-left, rear-right, front-right (z = 0 on the sole, 0.04511 m below the ankle)."""

SOLE_POLYGON_RIGHT: FloatArray = np.array(
    [[0.07025, 0.0231], [-0.03025, 0.0191], [-0.02965, -0.0299], [0.07025, -0.0299]]
)
"""(4, 2) the right foot's, same order (the URDF's points: a mirror of the left to 0.6 mm)."""

FSR_NAMES: tuple[str, ...] = ("FrontLeft", "RearLeft", "RearRight", "FrontRight")
"""ALMemory's FSR names in the order of the sole polygons' rows."""

FOOT_LENGTH_FRONT = 0.1  # sole extent ahead of the ankle axis [m] (toe of the foot shell)
FOOT_LENGTH_REAR = 0.055  # behind it [m]
FOOT_HALF_WIDTH = 0.045  # [m]


def sole_polygon(side: str) -> FloatArray:
    """(4, 2) contact points of the ``"left"`` or ``"right"`` sole in its sole frame [m]."""
    if side == "left":
        return SOLE_POLYGON_LEFT.copy()
    if side == "right":
        return SOLE_POLYGON_RIGHT.copy()
    raise UnknownNameError("foot", side, ("left", "right"))


# --- Postures [rad] ----------------------------------------------------------------------------

STAND_INIT: dict[str, float] = {
    # Like ALRobotPosture's "StandInit" (knees bent, arms down beside the body), with the ankle
    # pitch -(hip pitch + knee pitch) so that the soles are flat under an upright torso.
    "HeadYaw": 0.0, "HeadPitch": 0.0,
    "LShoulderPitch": 1.40, "LShoulderRoll": 0.25, "LElbowYaw": -1.39, "LElbowRoll": -0.99,
    "LWristYaw": 0.0,
    "RShoulderPitch": 1.40, "RShoulderRoll": -0.25, "RElbowYaw": 1.39, "RElbowRoll": 0.99,
    "RWristYaw": 0.0,
    "LHipYawPitch": 0.0, "LHipRoll": 0.0, "LHipPitch": -0.45, "LKneePitch": 0.70,
    "LAnklePitch": -0.25, "LAnkleRoll": 0.0,
    "RHipYawPitch": 0.0, "RHipRoll": 0.0, "RHipPitch": -0.45, "RKneePitch": 0.70,
    "RAnklePitch": -0.25, "RAnkleRoll": 0.0,
}  # fmt: skip
