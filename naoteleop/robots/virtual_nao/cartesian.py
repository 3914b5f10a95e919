"""ALMotion's Cartesian control, answered with naoteleop's own kinematics and matrix IK.

One implementation for ``getPosition``/``getTransform`` (forward kinematics,
:func:`naoteleop.kinematics.fk_matrix`) and for ``setPositions``/``setTransforms``/
``positionInterpolations``/``transformInterpolations`` (the Moore-Penrose IK,
:func:`naoteleop.ik.solve` with ``method="matrix"``, inside the joint limits; the joints then move
at their velocity limits times ``fractionMaxSpeed``). On a real NAO, ALMotion's own IK answers
these calls instead.

Frames (NAOqi's constants): ``FRAME_TORSO`` 0 (the torso, where naoteleop's chains are expressed),
``FRAME_WORLD`` 1 (fixed: the robot frame where the robot started, moved by nothing else),
``FRAME_ROBOT`` 2 (on the floor between the feet: the feet's average position, z up, x along the
feet's average heading; moved in the world frame by walking). The torso's pose in the robot frame
comes from the legs' forward kinematics with the soles flat on the floor.

Effectors: ``Head``, ``LArm``, ``RArm`` (the hand point of naoteleop's arm chain: the URDF gripper
frame, HandOffsetX ahead of the wrist), ``LLeg``, ``RLeg`` (the soles), ``Torso``. A 6D position is
``[x, y, z, wx, wy, wz]`` [m, rad] with the rotation as roll, pitch, yaw (``R = Rz(wz) Ry(wy)
Rx(wx)``); a transform is 12 or 16 floats, a 4 x 4 matrix row by row.

The axis mask (``AXIS_MASK_X`` 1, ``_Y`` 2, ``_Z`` 4, ``_WX`` 8, ``_WY`` 16, ``_WZ`` 32): the IK
controls the position only (naoteleop's arm IK is a position solver; NAO's 5-joint arm cannot
reach every 6D pose anyway), so the rotation bits are accepted and not controlled; a position
axis left out of the mask keeps its current coordinate.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from naoteleop import ik, kinematics, nao
from naoteleop.nao import FloatArray
from naoteleop.robots.virtual_nao.core import NaoqiError

FRAME_TORSO, FRAME_WORLD, FRAME_ROBOT = 0, 1, 2
FRAMES = {FRAME_TORSO: "FRAME_TORSO", FRAME_WORLD: "FRAME_WORLD", FRAME_ROBOT: "FRAME_ROBOT"}
EFFECTORS: tuple[str, ...] = ("Head", "LArm", "RArm", "LLeg", "RLeg", "Torso")
IK_CHAINS: tuple[str, ...] = ("LArm", "RArm", "LLeg", "RLeg")
"""Effectors whose position the virtual NAO controls (the head has two joints, the torso none)."""
AXIS_POSITION = 7  # AXIS_MASK_VEL: x, y, z


def check_frame(frame: Any) -> int:
    value = int(frame)
    if value not in FRAMES:
        raise NaoqiError(
            f"unknown frame {frame!r}: valid are 0 (FRAME_TORSO), 1 (FRAME_WORLD), 2 (FRAME_ROBOT)"
        )
    return value


def check_effector(name: Any, controlled: bool = False) -> str:
    effector = str(name)
    valid = IK_CHAINS if controlled else EFFECTORS
    if effector not in valid:
        raise NaoqiError(
            f"effector {effector!r} is not {'controlled' if controlled else 'known'} here: "
            f"valid are {', '.join(valid)}"
        )
    return effector


def rotation_rpy(wx: float, wy: float, wz: float) -> FloatArray:
    """(3, 3) ``Rz(wz) Ry(wy) Rx(wx)``."""
    cx, sx, cy, sy, cz, sz = (
        math.cos(wx),
        math.sin(wx),
        math.cos(wy),
        math.sin(wy),
        math.cos(wz),
        math.sin(wz),
    )
    return np.array(
        [
            [cz * cy, cz * sy * sx - sz * cx, cz * sy * cx + sz * sx],
            [sz * cy, sz * sy * sx + cz * cx, sz * sy * cx - cz * sx],
            [-sy, cy * sx, cy * cx],
        ]
    )


def position6d(T: FloatArray) -> list[float]:
    """``[x, y, z, wx, wy, wz]`` of a (4, 4) pose."""
    R = T[:3, :3]
    wy = math.atan2(-R[2, 0], math.hypot(R[0, 0], R[1, 0]))
    wx = math.atan2(R[2, 1], R[2, 2])
    wz = math.atan2(R[1, 0], R[0, 0])
    return [float(v) for v in (*T[:3, 3], wx, wy, wz)]


def transform_from_6d(values: Sequence[float]) -> FloatArray:
    v = finite_floats(values, 6, "a 6D position [x, y, z, wx, wy, wz]")
    T = np.eye(4)
    T[:3, :3] = rotation_rpy(v[3], v[4], v[5])
    T[:3, 3] = v[:3]
    return T


def transform_from_list(values: Sequence[float]) -> FloatArray:
    """A (4, 4) pose from NAOqi's 12 or 16 floats (row by row)."""
    items = list(values)
    if len(items) not in (12, 16):
        raise NaoqiError(f"a transform is 12 or 16 floats (a 4 x 4 matrix row by row), got {len(items)}")
    v = finite_floats(items, len(items), "a transform")
    T = np.eye(4)
    T[:3, :] = np.reshape(v[:12], (3, 4))
    return T


def finite_floats(values: Any, count: int, what: str) -> list[float]:
    items = list(values) if isinstance(values, (list, tuple)) else [values]
    if len(items) != count:
        raise NaoqiError(f"{what} needs {count} values, got {len(items)}")
    out = [float(v) for v in items]
    if not all(math.isfinite(v) for v in out):
        raise NaoqiError(f"{what} is not finite: {out}")
    return out


def chain_q(chain: str, angles: Mapping[str, float]) -> FloatArray:
    return np.array([angles[n] for n in nao.joint_names(chain)], dtype=float)


def effector_in_torso(effector: str, angles: Mapping[str, float]) -> FloatArray:
    """(4, 4) pose of ``effector`` in FRAME_TORSO for joint ``angles`` {name: rad}."""
    if effector == "Torso":
        return np.eye(4)
    return np.asarray(kinematics.fk_matrix(effector, chain_q(effector, angles)), dtype=float)


def robot_in_torso(angles: Mapping[str, float]) -> FloatArray:
    """(4, 4) FRAME_ROBOT in FRAME_TORSO: between the soles, the left sole's tilt (flat on the
    floor), heading the soles' mean yaw."""
    left = kinematics.fk_matrix("LLeg", chain_q("LLeg", angles))
    right = kinematics.fk_matrix("RLeg", chain_q("RLeg", angles))
    R_floor = left[:3, :3]
    yaw_l = math.atan2(left[1, 0], left[0, 0])
    yaw_r = math.atan2(right[1, 0], right[0, 0])
    mean_yaw_in_floor = 0.5 * (yaw_l + yaw_r) - yaw_l
    T = np.eye(4)
    T[:3, :3] = R_floor @ rotation_rpy(0.0, 0.0, mean_yaw_in_floor)
    T[:3, 3] = 0.5 * (left[:3, 3] + right[:3, 3])
    return T


def world_from_robot(base_pose: ArrayLike) -> FloatArray:
    x, y, theta = (float(v) for v in np.asarray(base_pose, dtype=float))
    T = np.eye(4)
    T[:3, :3] = rotation_rpy(0.0, 0.0, theta)
    T[:3, 3] = (x, y, 0.0)
    return T


def frame_from_torso(frame: int, angles: Mapping[str, float], base_pose: ArrayLike) -> FloatArray:
    """(4, 4) pose of the torso in ``frame``."""
    if frame == FRAME_TORSO:
        return np.eye(4)
    torso_in_robot: FloatArray = np.asarray(np.linalg.inv(robot_in_torso(angles)), dtype=float)
    if frame == FRAME_ROBOT:
        return torso_in_robot
    return world_from_robot(base_pose) @ torso_in_robot


def pose_in_frame(effector: str, frame: int, angles: Mapping[str, float], base_pose: ArrayLike) -> FloatArray:
    """(4, 4) pose of ``effector`` in ``frame``."""
    return frame_from_torso(frame, angles, base_pose) @ effector_in_torso(effector, angles)


def solve_position(
    chain: str,
    target_in_frame: FloatArray,
    frame: int,
    axis_mask: int,
    angles: Mapping[str, float],
    base_pose: ArrayLike,
) -> FloatArray:
    """(n,) joint angles [rad] of ``chain`` that put its effector at the position of
    ``target_in_frame`` (4, 4) — the matrix IK from ``angles``, inside the joint limits; the
    closest reachable point when out of reach. Position axes outside ``axis_mask`` keep their
    current coordinate in ``frame``."""
    mask = int(axis_mask)
    if not (0 <= mask <= 63):
        raise NaoqiError(
            f"axisMask must be in 0..63 (AXIS_MASK_X 1, _Y 2, _Z 4, _WX 8, _WY 16, _WZ 32), got {mask}"
        )
    q0 = chain_q(chain, angles)
    if mask & AXIS_POSITION == 0:
        return q0
    to_frame = frame_from_torso(frame, angles, base_pose)
    current = (to_frame @ effector_in_torso(chain, angles))[:3, 3]
    wanted = np.array([target_in_frame[i, 3] if mask & (1 << i) else current[i] for i in range(3)])
    in_torso = np.asarray(np.linalg.inv(to_frame) @ np.append(wanted, 1.0), dtype=float)
    result = ik.solve(
        chain, in_torso[:3], q0=q0, method="matrix", tolerance_m=1e-4, max_iterations=100, restarts=1
    )
    return np.asarray(result.q, dtype=float)
