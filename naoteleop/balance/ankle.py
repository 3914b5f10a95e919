"""Sole-flat ankles of the NAO's legs: the ankle pitch and roll that keep a sole parallel to a
goal plane given the hip and knee angles (the legs' IK is position-only; it solves the hip and
knee with the ankle held, then these set the ankle)."""

from __future__ import annotations

import math
from functools import cache, lru_cache

import numpy as np

from naoteleop import kinematics, nao
from naoteleop.balance.stability import LEG_OF_SIDE
from naoteleop.errors import InvalidInputError
from naoteleop.nao import FloatArray


def _flat_ankle(side: str, q: FloatArray, R_torso_sole_goal: FloatArray) -> tuple[float, float]:
    """(ankle pitch, ankle roll) [rad] that turn the sole's normal (z axis) to that of
    ``R_torso_sole_goal`` given the first four joints of ``q`` (its yaw is the hip's); clipped to
    the limits.

    Product of exponentials: the links are torso-aligned at q = 0, so ``R_torso_sole(q) =
    R_upper(q1..q4) Ry(pitch) Rx(roll)`` (the ankle axes are +y then +x at q = 0), and
    ``Ry(p) Rx(r) e_z = (sin p cos r, -sin r, cos p cos r)``."""
    gx, gy, gz = np.asarray(R_torso_sole_goal, dtype=float)[:, 2].tolist()
    q0, q1, q2, q3 = np.asarray(q, dtype=float)[:4].tolist()
    return _flat_ankle_floats(LEG_OF_SIDE[side], q0, q1, q2, q3, gx, gy, gz)


def _flat_ankle_floats(
    chain_name: str, q0: float, q1: float, q2: float, q3: float, gx: float, gy: float, gz: float
) -> tuple[float, float]:
    """:func:`_flat_ankle` on Python floats: the leg's first four angles and the goal normal
    ``(gx, gy, gz)`` (torso frame)."""
    (a00, a01, a02), (a10, a11, a12), (a20, a21, a22) = _hip_yaw_rotation_T(chain_name, q0)
    _, _, lower, upper = _leg_axes(chain_name)
    # NAO's leg: HipRoll about +x, HipPitch and KneePitch about +y at q = 0 (checked in _leg_axes),
    # so R_upper = Rot(a1, q1) Rx(q2) Ry(q3 + q4) and v = R_upper^T g is a few scalar rotations.
    wx = a00 * gx + a01 * gy + a02 * gz
    wy = a10 * gx + a11 * gy + a12 * gz
    wz = a20 * gx + a21 * gy + a22 * gz
    c, s = math.cos(q1), math.sin(q1)
    wy, wz = c * wy + s * wz, -s * wy + c * wz  # Rx(-q2)
    c, s = math.cos(q2 + q3), math.sin(q2 + q3)
    vx, vz = c * wx - s * wz, s * wx + c * wz  # Ry(-(q3 + q4))
    roll = -math.asin(min(1.0, max(-1.0, wy)))
    pitch = math.atan2(vx, vz)
    return min(upper[4], max(lower[4], pitch)), min(upper[5], max(lower[5], roll))


@lru_cache(maxsize=16)
def _hip_yaw_rotation_T(chain_name: str, t: float) -> tuple[tuple[float, float, float], ...]:
    """Rows of ``Rot(a_0, t)^T`` (the hip yaw-pitch rotation, transposed) as floats; the
    balancer holds that joint, so this is computed once per value."""
    K, K2, _, _ = _leg_axes(chain_name)
    R1 = np.eye(3) + math.sin(t) * K[0] + (1.0 - math.cos(t)) * K2[0]
    rows = R1.T.tolist()
    return tuple((float(r[0]), float(r[1]), float(r[2])) for r in rows)


@cache
def _leg_axes(chain_name: str) -> tuple[FloatArray, FloatArray, tuple[float, ...], tuple[float, ...]]:
    """([a]x (6, 3, 3), [a]x^2 (6, 3, 3), lower limits, upper limits) of a leg, with a_i the
    zero-pose joint axes in the torso frame."""
    model = nao.chain(chain_name)
    axes = kinematics.joint_frames(chain_name, np.zeros(model.dof))[:-1, :3, 2]
    expected = np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 1.0, 0.0], [0.0, 1.0, 0.0], [1.0, 0.0, 0.0]])
    if not np.allclose(axes[1:], expected, atol=1e-12):
        raise InvalidInputError(f"{chain_name}: leg axes are not (x, y, y, y, x) after the hip yaw-pitch")
    K = np.array([[[0.0, -a[2], a[1]], [a[2], 0.0, -a[0]], [-a[1], a[0], 0.0]] for a in axes])
    lower, upper = nao.limits(chain_name)
    return K, K @ K, tuple(lower.tolist()), tuple(upper.tolist())
