"""Static stability of a posture: support polygon, CoM projection and margin, in a ground frame.

Seed sections 2.5 and 3.4.6: the robot is statically stable while the ground projection of its
centre of mass lies inside the support polygon, the convex hull of the contact points of the
feet on the floor.

Ground frame
    The polygon and the CoM projection are given in a *ground frame*: origin at the sole of the
    supporting foot (the left sole in double support), z along gravity, x along the torso's
    heading. Its orientation comes from the measured torso inclination (``AngleX``, ``AngleY``)
    when there is one, otherwise from the support sole's FK assuming that sole lies flat.

:func:`stability` is the array version (any posture); :class:`FootGeometry` is the same
geometry on Python floats for the balancer's tick (numpy's per-call overhead dominates on
2- and 3-vectors), built from one batched FK pass.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from naoteleop import geometry, kinematics, nao
from naoteleop.errors import UnknownNameError
from naoteleop.geometry import Point
from naoteleop.nao import SUPPORTS, FloatArray, Side, Support
from naoteleop.rotations import heading_free, rotation_from_tilt

LEG_OF_SIDE: dict[str, str] = {"left": "LLeg", "right": "RLeg"}
OTHER_SIDE: dict[str, Side] = {"left": "right", "right": "left"}


def leg_q(side: str, angles: Mapping[str, float]) -> FloatArray:
    """(6,) the angles of a leg (``"left"``/``"right"``) from a {joint: rad} mapping (missing = 0)."""
    return np.array([float(angles.get(n, 0.0)) for n in nao.joint_names(LEG_OF_SIDE[side])])


def sole_poses(angles: Mapping[str, float]) -> dict[str, FloatArray]:
    """{"left", "right": (4, 4) sole pose in the torso frame} by FK."""
    return {side: kinematics.fk_matrix(LEG_OF_SIDE[side], leg_q(side, angles)) for side in ("left", "right")}


def contact_points_in_torso(side: str, T_torso_sole: ArrayLike) -> FloatArray:
    """(4, 3) a sole's contact points (:func:`naoteleop.nao.sole_polygon`) in the torso frame."""
    T = np.asarray(T_torso_sole, dtype=float)
    poly = nao.sole_polygon(side)
    local = np.column_stack([poly, np.zeros(len(poly))])
    return np.asarray(local @ T[:3, :3].T + T[:3, 3])


def sole_clearances(angles: Mapping[str, float], support: str) -> dict[str, float]:
    """{"left", "right": height [m] of each sole's lowest contact point above the floor}, from FK
    with the supporting sole flat on the floor (the left sole in double support)."""
    poses = sole_poses(angles)
    ref = "left" if support == "double" else support
    R_ground_from_torso = poses[ref][:3, :3].T  # ground axes = the reference sole's
    out = {}
    for side in ("left", "right"):
        points = contact_points_in_torso(side, poses[side]) - poses[ref][:3, 3]
        out[side] = float((points @ R_ground_from_torso.T)[:, 2].min())
    return out


def check_support(support: str) -> Support:
    """``support`` if it is one of :data:`naoteleop.nao.SUPPORTS`, else :class:`UnknownNameError`."""
    if support not in SUPPORTS:
        raise UnknownNameError("support", support, SUPPORTS)
    return support


@dataclass(frozen=True)
class Stability:
    """The static stability of a posture, in the ground frame (see the module docstring).

    Attributes:
        com_xy: (2,) ground projection of the CoM [m].
        polygon: (k, 2) support polygon, counter-clockwise [m].
        margin_m: signed distance of ``com_xy`` to the polygon's edge (positive inside) [m].
        R_ground_torso: (3, 3) rotation of the torso in the ground frame.
        origin_in_torso: (3,) the ground frame's origin (a sole) in the torso frame [m].
    """

    com_xy: FloatArray
    polygon: FloatArray
    margin_m: float
    R_ground_torso: FloatArray
    origin_in_torso: FloatArray


def ground_rotation(
    T_torso_origin_sole: FloatArray, torso_angle_x: float | None, torso_angle_y: float | None
) -> FloatArray:
    """(3, 3) R_ground_torso: from the measured tilt if given, else from the sole assumed flat."""
    if torso_angle_x is not None and torso_angle_y is not None:
        return rotation_from_tilt(torso_angle_x, torso_angle_y)
    return heading_free(T_torso_origin_sole[:3, :3].T)


def stability(
    angles: Mapping[str, float],
    support: str,
    torso_angle_x: float | None = None,
    torso_angle_y: float | None = None,
    *,
    com_in_torso: ArrayLike | None = None,
    poses: Mapping[str, FloatArray] | None = None,
) -> Stability:
    """CoM projection, support polygon and margin of a posture.

    Args:
        angles: {joint: rad}, missing joints count as 0.
        support: ``"double"`` (both soles' points), ``"left"`` or ``"right"``.
        torso_angle_x, torso_angle_y: measured torso inclination [rad]; ``None`` = assume the
            origin sole (the support sole; the left one in double support) lies flat.
        com_in_torso: (3,) the CoM if already computed (else :func:`kinematics.com`).
        poses: sole poses if already computed (else :func:`sole_poses`).
    """
    check_support(support)
    poses = sole_poses(angles) if poses is None else poses
    origin_side = "left" if support == "double" else support
    T_origin = poses[origin_side]
    R = ground_rotation(T_origin, torso_angle_x, torso_angle_y)
    origin = T_origin[:3, 3]
    sides = ("left", "right") if support == "double" else (support,)
    points = np.vstack([contact_points_in_torso(side, poses[side]) for side in sides])
    polygon = geometry.convex_hull(((points - origin) @ R.T)[:, :2])
    com_t = kinematics.com(angles) if com_in_torso is None else np.asarray(com_in_torso, dtype=float)
    com_xy = (R @ (com_t - origin))[:2]
    return Stability(
        com_xy=com_xy,
        polygon=polygon,
        margin_m=geometry.signed_margin(com_xy, polygon),
        R_ground_torso=R,
        origin_in_torso=origin.copy(),
    )


class FootGeometry:
    """One tick's measured geometry, on floats: ground axes are the first two rows of
    ``R_ground_torso``; polygons are lists of (x, y) [m] relative to a sole's origin."""

    __slots__ = ("R", "_double", "_feet", "_local", "com_rel", "soles")

    def __init__(
        self,
        R: Sequence[Sequence[float]],
        soles: Mapping[str, Sequence[Sequence[float]]],
        com: Sequence[float],
        sole_local: Mapping[str, Sequence[Point]],
    ) -> None:
        self.R = R
        self.soles = soles
        (r00, r01, r02), (r10, r11, r12) = R[0], R[1]
        cx, cy, cz = com
        self.com_rel: dict[str, Point] = {}
        for side, T in soles.items():
            vx, vy, vz = cx - T[0][3], cy - T[1][3], cz - T[2][3]
            self.com_rel[side] = (r00 * vx + r01 * vy + r02 * vz, r10 * vx + r11 * vy + r12 * vz)
        self._local = sole_local
        self._feet: dict[str, list[Point]] = {}
        self._double: dict[str, list[Point]] = {}

    def foot_polygon(self, side: str) -> list[Point]:
        """(4) a sole's polygon in ground axes, relative to that sole's origin; convex and
        counter-clockwise (for tilts below 90 degrees). The contact points lie at z = 0 of the
        sole frame, so only the first two columns of ``R R_torso_sole`` matter."""
        polygon = self._feet.get(side)
        if polygon is None:
            (r00, r01, r02), (r10, r11, r12) = self.R[0], self.R[1]
            (s00, s01, _, _), (s10, s11, _, _), (s20, s21, _, _) = self.soles[side][:3]
            m00 = r00 * s00 + r01 * s10 + r02 * s20
            m01 = r00 * s01 + r01 * s11 + r02 * s21
            m10 = r10 * s00 + r11 * s10 + r12 * s20
            m11 = r10 * s01 + r11 * s11 + r12 * s21
            polygon = [(x * m00 + y * m01, x * m10 + y * m11) for x, y in self._local[side]]
            self._feet[side] = polygon
        return polygon

    def sole_offset(self, side: str, origin_side: str) -> Point:
        """Position of sole ``side`` relative to sole ``origin_side``, ground axes."""
        (r00, r01, r02), (r10, r11, r12) = self.R[0], self.R[1]
        T, T0 = self.soles[side], self.soles[origin_side]
        vx, vy, vz = T[0][3] - T0[0][3], T[1][3] - T0[1][3], T[2][3] - T0[2][3]
        return r00 * vx + r01 * vy + r02 * vz, r10 * vx + r11 * vy + r12 * vz

    def sole_height(self, side: str, origin_side: str) -> float:
        """Height [m] of the lowest contact point of sole ``side`` above the origin of sole
        ``origin_side`` (taken as on the floor), along the ground frame's z."""
        r20, r21, r22 = self.R[2]
        T, T0 = self.soles[side], self.soles[origin_side]
        base = r20 * (T[0][3] - T0[0][3]) + r21 * (T[1][3] - T0[1][3]) + r22 * (T[2][3] - T0[2][3])
        a = r20 * T[0][0] + r21 * T[1][0] + r22 * T[2][0]  # ground z of the sole's x axis
        b = r20 * T[0][1] + r21 * T[1][1] + r22 * T[2][1]  # and of its y axis
        return base + min(a * x + b * y for x, y in self._local[side])

    def double_polygon(self, origin_side: str) -> list[Point]:
        """The two-feet polygon in ground axes relative to sole ``origin_side`` (once per tick)."""
        polygon = self._double.get(origin_side)
        if polygon is None:
            points: list[Point] = []
            for side in ("left", "right"):
                ox, oy = self.sole_offset(side, origin_side)
                points.extend((x + ox, y + oy) for x, y in self.foot_polygon(side))
            polygon = self._double[origin_side] = geometry.hull(points)
        return polygon
