"""Torso inclination (ALMemory's AngleX/AngleY) and the rotations it stands for.

NAO's inertial unit reports the torso's roll ``AngleX`` and pitch ``AngleY`` [rad] relative to
gravity, with ``R_world_torso = Rz(yaw) Ry(AngleY) Rx(AngleX)`` (AngleY > 0 leans forward).
One implementation on Python floats (the balancer's tick uses the rows directly); the array
functions wrap it.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike

from naoteleop.nao import FloatArray

Rows = tuple[tuple[float, float, float], tuple[float, float, float], tuple[float, float, float]]
"""A (3, 3) rotation as three rows of floats."""


def tilt_rows(angle_x: float, angle_y: float) -> Rows:
    """Rows of ``Ry(angle_y) Rx(angle_x)`` (no yaw)."""
    cx, sx = math.cos(angle_x), math.sin(angle_x)
    cy, sy = math.cos(angle_y), math.sin(angle_y)
    return ((cy, sy * sx, sy * cx), (0.0, cx, -sx), (-sy, cy * sx, cy * cx))


def tilt_of_rows(R: Sequence[Sequence[float]]) -> tuple[float, float]:
    """(angle_x, angle_y) [rad] of a rotation given by rows, under ``Rz Ry Rx``."""
    return math.atan2(R[2][1], R[2][2]), math.asin(min(max(-R[2][0], -1.0), 1.0))


def rotation_from_tilt(angle_x: float, angle_y: float) -> FloatArray:
    """(3, 3) ``R_world_torso = Ry(angle_y) Rx(angle_x)`` (ALMemory's AngleX/AngleY, no yaw)."""
    return np.array(tilt_rows(float(angle_x), float(angle_y)))


def tilt_from_rotation(R_world_torso: ArrayLike) -> tuple[float, float]:
    """(angle_x, angle_y) [rad] of a (3, 3) ``R_world_torso`` under ``Rz(yaw) Ry(angle_y) Rx(angle_x)``."""
    return tilt_of_rows(np.asarray(R_world_torso, dtype=float).tolist())


def heading_free(R_world_torso: ArrayLike) -> FloatArray:
    """(3, 3) the same tilt with the yaw removed (ground axes follow the torso's heading)."""
    return np.array(tilt_rows(*tilt_from_rotation(R_world_torso)))


def heading_free_rows_of_transpose(R_torso_sole: Sequence[Sequence[float]]) -> Rows:
    """Rows of ``heading_free(R_torso_sole^T)``: the ground axes of a sole assumed flat, given the
    sole's orientation in the torso frame (the first three rows of a pose are enough)."""
    return tilt_rows(*tilt_of_rows(tuple(zip(*R_torso_sole[:3], strict=False))))
