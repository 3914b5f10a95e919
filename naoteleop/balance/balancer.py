"""The static balancer of the NAO's legs: CoM shifting over the support foot, swing foot, tilt.

Uses the support state machine of :mod:`naoteleop.balance.support` and the ground frame and
geometry of :mod:`naoteleop.balance.stability`.

CoM shifting
    As in the seed and Kofinas: the torso is moved over the support foot by moving the feet in the
    torso frame the opposite way (both feet together in double support; the swing foot follows the
    support foot plus its offset). The soles are kept parallel to the floor: ankle pitch and roll
    cancel the orientation of the rest of the leg (the legs' IK is position-only; it solves the
    hip and knee with the ankle held). The measured torso inclination, when given (low-pass
    filtered, ``tilt_filter_s``), does two things: it sets the ground frame in which the
    measured CoM (FK of the measured joints) is projected and fed back, and an integral on the
    torso's tilt error (``tilt_gain``) turns the torso back about its own origin (all sole
    targets and orientations turn together in the torso frame; turning it about the support
    ankle instead moves the CoM and, in simulation, made single support unstable). L and R
    HipYawPitch (one motor) are held equal, at their value at :meth:`Balancer.reset`.

Tick-level API (call every ``dt``)::

    balancer = Balancer(solver="dq", dt=0.01)
    balancer.reset(angles)                         # measured {joint: rad}, both feet on the floor
    out = balancer.update(angles, requested_support="left", swing_foot_offset=(0, 0, 0.04),
                          torso_angle_x=state.torso_angle_x, torso_angle_y=state.torso_angle_y)
    robot.command({**arm_commands, **out.leg_angles})

``swing_foot_offset`` is the desired swing-sole position relative to its nominal standing place,
(3,) [m] in the ground frame (x forward, y left, z up); ``None`` = (0, 0, 0). Pass
``torso_angle_x/y=None`` where the robot does not measure its inclination (the kinematic backend):
the support sole is then assumed flat and no tilt correction is made. ``out.leg_angles`` are
inside the joint limits and within ``velocity * dt`` of the previous command.

The tick's arithmetic on 2- and 3-vectors is done on Python floats (numpy's per-call overhead
dominates at that size) with the one implementation of each formula in :mod:`naoteleop.geometry`
and :mod:`naoteleop.rotations`; the FK of all chains is one batched pass.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from functools import cache, lru_cache

import numpy as np
from numpy.typing import ArrayLike

from naoteleop import geometry, ik, kinematics, nao
from naoteleop.balance.stability import LEG_OF_SIDE, OTHER_SIDE, FootGeometry, check_support, leg_q
from naoteleop.balance.support import Phase, SupportState, next_phase
from naoteleop.errors import InvalidInputError, UnknownNameError
from naoteleop.geometry import Point
from naoteleop.nao import FloatArray, Side, Support
from naoteleop.rotations import heading_free, heading_free_rows_of_transpose, tilt_from_rotation, tilt_rows


@dataclass(frozen=True)
class BalanceOutput:
    """One tick's result of :meth:`Balancer.update`.

    Attributes:
        leg_angles: {joint: rad} the 12 leg joint commands (limits and rate respected).
        support: ``"double"``, ``"left"`` or ``"right"``: the feet that carry the robot now.
        phase: one of :data:`PHASES`.
        com_xy: (2,) measured CoM ground projection in the ground frame of ``support`` [m].
        polygon: (k, 2) support polygon of ``support`` in that frame [m].
        com_margin_m: signed margin of ``com_xy`` to ``polygon`` [m] (positive inside).
        com_target_xy: (2,) where the CoM is being driven, same frame [m].
        swing_offset: (3,) commanded swing-sole offset from its nominal place, ground frame [m].
        sole_targets: {"left", "right": (3,) sole position targets in the torso frame [m]}.
    """

    leg_angles: dict[str, float]
    support: str
    phase: str
    com_xy: FloatArray
    polygon: FloatArray
    com_margin_m: float
    com_target_xy: FloatArray
    swing_offset: FloatArray
    sole_targets: dict[str, FloatArray] = field(default_factory=dict)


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


_LLEG, _RLEG = kinematics.BODY_CHAINS.index("LLeg"), kinematics.BODY_CHAINS.index("RLeg")


class Balancer:
    """The support state machine and CoM controller of the module docstring (explicit state).

    Args:
        solver: IK method, ``"dq"`` or ``"matrix"``.
        dt: tick period [s].
        gain: IK gain K [1/s] (``None`` = :data:`naoteleop.ik.DEFAULT_GAIN`).
        damping: damping k [m] of the ``"dq"`` solver (``None`` = the default).
        com_gain: CoM feedback gain [1/s].
        com_speed_mps: cap on the CoM shifting speed [m/s].
        swing_speed_mps: cap on the swing sole's speed [m/s].
        min_margin_m: margin over the single foot required before it may carry the robot [m].
        shift_tolerance_m: distance of the CoM to the foot's centre required as well [m].
        tilt_gain: integral gain of the torso-inclination correction [1/s] (3 oscillates in
            the MuJoCo NAO; 0 turns the correction off).
        tilt_filter_s: time constant of the low-pass filter on the measured inclination [s].
        com_feedback: ``"measured"`` (CoM from the measured joints, projected with the measured
            inclination) or ``"model"`` (from the commanded legs, the soles assumed flat).
        max_offset_m: (3,) bounds on |swing offset| per axis [m].
        max_shift_m: bound on the feet's shift relative to the torso, per ground axis [m].
        max_tilt_correction_rad: bound on the tilt correction, per axis [rad].
        swing_clearance_m: the swing sole rises this high before it moves sideways [m].
    """

    q: dict[str, FloatArray]
    hip_yaw_pitch: float
    nominal: dict[str, FloatArray]
    R_torso_sole0: FloatArray
    R_ground_torso0: FloatArray
    tilt0: tuple[float, float]
    foot_shift: FloatArray
    swing_offset: FloatArray
    tilt_correction: FloatArray
    tilt_filtered: FloatArray | None
    stepped: bool

    def __init__(
        self,
        solver: str = "dq",
        dt: float = ik.DEFAULT_DT,
        *,
        gain: float | None = None,
        damping: float | None = None,
        com_gain: float = 3.0,
        com_speed_mps: float = 0.04,
        swing_speed_mps: float = 0.08,
        min_margin_m: float = 0.012,
        shift_tolerance_m: float = 0.006,
        tilt_gain: float = 1.0,
        tilt_filter_s: float = 0.05,
        com_feedback: str = "measured",
        max_offset_m: Sequence[float] = (0.08, 0.06, 0.12),
        max_shift_m: float = 0.08,
        max_tilt_correction_rad: float = 0.2,
        swing_clearance_m: float = 0.015,
    ) -> None:
        self.solver: ik.Method = ik.check_solver(solver)
        if not (np.isfinite(dt) and dt > 0):
            raise InvalidInputError(f"Balancer: dt must be > 0 [s], got {dt}")
        self.dt = float(dt)
        self.gain = ik.DEFAULT_GAIN if gain is None else float(gain)
        self.damping = ik.DEFAULT_DAMPING if damping is None else float(damping)
        self.com_gain = com_gain
        self.com_speed_mps = com_speed_mps
        self.swing_speed_mps = swing_speed_mps
        self.min_margin_m = min_margin_m
        self.shift_tolerance_m = shift_tolerance_m
        self.tilt_gain = tilt_gain
        self.tilt_filter_s = tilt_filter_s
        if com_feedback not in ("measured", "model"):
            raise UnknownNameError("com_feedback", com_feedback, ("measured", "model"))
        self.com_feedback = com_feedback
        self.max_offset_m = np.asarray(max_offset_m, dtype=float)
        self.max_shift_m = float(max_shift_m)
        self.max_tilt_correction_rad = float(max_tilt_correction_rad)
        self.swing_clearance_m = float(swing_clearance_m)
        self._names = {side: nao.joint_names(LEG_OF_SIDE[side]) for side in nao.SIDES}
        limits = {side: nao.limits_of(self._names[side]) for side in nao.SIDES}
        self._lower = {side: limits[side].lower for side in nao.SIDES}
        self._upper = {side: limits[side].upper for side in nao.SIDES}
        self._rate = {side: limits[side].velocity * self.dt for side in nao.SIDES}
        self._all_leg_names = self._names["left"] + self._names["right"]
        self._sole_local_xy: dict[str, list[Point]] = {
            side: [(float(x), float(y)) for x, y in nao.sole_polygon(side).tolist()] for side in nao.SIDES
        }
        self.state = SupportState()
        self.reset(nao.STAND_INIT)  # every attribute exists; update() resets at its first posture
        self._reset_done = False

    # --- state -------------------------------------------------------------------------------

    def reset(self, angles: Mapping[str, float]) -> None:
        """Start in double support at the posture ``angles`` (both soles on the floor).

        The sole positions and the sole orientation in the torso frame at this posture become the
        nominal ones; the torso inclination they imply (with the soles flat) is the one kept.
        """
        self.state = SupportState()
        self.stepped = False  # a foot has left the floor since the reset
        self.q = {
            side: np.clip(leg_q(side, angles), self._lower[side], self._upper[side]) for side in self._names
        }
        self.hip_yaw_pitch = float(self.q["left"][0])
        self.q["right"][0] = self.hip_yaw_pitch
        poses = {side: kinematics.fk_matrix(LEG_OF_SIDE[side], self.q[side]) for side in self.q}
        self.nominal = {side: poses[side][:3, 3].copy() for side in poses}
        self.R_torso_sole0 = poses["left"][:3, :3].copy()
        self.R_ground_torso0 = heading_free(self.R_torso_sole0.T)
        self.tilt0 = tilt_from_rotation(self.R_ground_torso0)
        self._R0_rows = tuple(tuple(row) for row in self.R_ground_torso0.tolist())
        self._nominal_ground = {
            side: tuple((self.R_ground_torso0 @ self.nominal[side]).tolist()) for side in self.nominal
        }
        self.foot_shift = np.zeros(2)  # soles' displacement relative to the torso, ground axes [m]
        self.swing_offset = np.zeros(3)
        self.tilt_correction = np.zeros(2)  # (x, y) [rad]
        self.tilt_filtered = None
        self._reset_done = True

    @property
    def support(self) -> Support:
        """The feet that carry the robot now."""
        return self.state.support

    @property
    def phase(self) -> Phase:
        """The state machine's phase (:data:`naoteleop.balance.support.PHASES`)."""
        return self.state.phase

    @property
    def target_side(self) -> Side | None:
        """The foot the CoM is being shifted over (phase ``"shift"``)."""
        return self.state.target_side

    # --- tick --------------------------------------------------------------------------------

    def update(
        self,
        angles: Mapping[str, float],
        requested_support: str,
        swing_foot_offset: ArrayLike | None = None,
        torso_angle_x: float | None = None,
        torso_angle_y: float | None = None,
    ) -> BalanceOutput:
        """One tick; see the module docstring. ``angles`` are the measured joint angles (all
        joints: the arms' and head's move the CoM)."""
        if not self._reset_done:
            self.reset(angles)
        request = check_support(requested_support)
        offset = self._checked_offset(swing_foot_offset)
        tilt = self._filtered_tilt(torso_angle_x, torso_angle_y)

        # measurement: CoM relative to each sole, in ground axes
        model = self.com_feedback == "model"  # the commanded legs, the soles flat
        body = kinematics.body_fk(
            angles, {"LLeg": self.q["left"], "RLeg": self.q["right"]} if model else None
        )
        soles = {"left": body.effectors[_LLEG].tolist(), "right": body.effectors[_RLEG].tolist()}
        com_t = body.com
        frame_side: Side = "left" if self.support == "double" else self.support
        if model:
            R = self._R0_rows
        elif tilt is not None:
            R = tilt_rows(*tilt)
        else:
            R = heading_free_rows_of_transpose(soles[frame_side])
        geo = FootGeometry(R, soles, com_t.tolist(), self._sole_local_xy)

        x, y, z = self.swing_offset.tolist()
        self.state = next_phase(
            self.state,
            request,
            geo,
            math.sqrt(x * x + y * y + z * z),
            min_margin_m=self.min_margin_m,
            shift_tolerance_m=self.shift_tolerance_m,
        )
        support = self.state.support
        self.stepped = self.stepped or support != "double"
        frame_side = "left" if support == "double" else support

        # CoM target, relative to the frame sole
        target = self._com_target(geo, frame_side)
        com_x, com_y = geo.com_rel[frame_side]
        self._shift_feet(target[0] - com_x, target[1] - com_y)

        # swing sole offset
        if support == "double":
            self.swing_offset = np.zeros(3)
        else:
            self._move_swing(offset if self.state.phase == "single" else (0.0, 0.0, 0.0))

        # tilt correction (integral on the torso's inclination error)
        if tilt is not None:
            k = self.tilt_gain * self.dt
            bound = self.max_tilt_correction_rad
            tx, ty = self.tilt_correction.tolist()
            tx = min(max(tx + k * (self.tilt0[0] - tilt[0]), -bound), bound)
            ty = min(max(ty + k * (self.tilt0[1] - tilt[1]), -bound), bound)
            self.tilt_correction = np.array([tx, ty])

        R_goal = self._ground_torso_goal_rows()
        targets = self._sole_targets_floats(R_goal)
        self._solve_legs(targets, R_goal[2])

        polygon = geo.double_polygon(frame_side) if support == "double" else geo.foot_polygon(support)
        return BalanceOutput(
            leg_angles=self._leg_angles(),
            support=support,
            phase=self.state.phase,
            com_xy=np.array([com_x, com_y]),
            polygon=np.array(polygon, dtype=float).reshape(-1, 2),
            com_margin_m=geometry.margin(com_x, com_y, polygon),
            com_target_xy=np.array(target, dtype=float),
            swing_offset=self.swing_offset.copy(),
            sole_targets={side: np.array(t) for side, t in targets.items()},
        )

    # --- pieces ------------------------------------------------------------------------------

    def _filtered_tilt(self, torso_angle_x: float | None, torso_angle_y: float | None) -> Point | None:
        """The low-pass filtered torso inclination (x, y) [rad], or None where it is not measured."""
        if torso_angle_x is None or torso_angle_y is None:
            return None
        raw_x, raw_y = float(torso_angle_x), float(torso_angle_y)
        if not (math.isfinite(raw_x) and math.isfinite(raw_y)):
            raise InvalidInputError(f"torso angles are not finite: {[raw_x, raw_y]}")
        if self.tilt_filtered is None:
            filtered_x, filtered_y = raw_x, raw_y
        else:
            alpha = self.dt / (self.dt + self.tilt_filter_s)
            prev_x, prev_y = self.tilt_filtered.tolist()
            filtered_x, filtered_y = prev_x + alpha * (raw_x - prev_x), prev_y + alpha * (raw_y - prev_y)
        self.tilt_filtered = np.array([filtered_x, filtered_y])
        return filtered_x, filtered_y

    def _com_target(self, geo: FootGeometry, frame_side: Side) -> Point:
        """Where the CoM is driven, relative to the sole ``frame_side``, ground axes [m]."""
        state = self.state
        if state.phase == "shift" and state.target_side is not None:
            foot = state.target_side
            cx, cy = geometry.centroid(geo.foot_polygon(foot))
            ox, oy = geo.sole_offset(foot, frame_side)
            return cx + ox, cy + oy
        if state.support == "double":
            return geometry.centroid(geo.double_polygon(frame_side))
        return geometry.centroid(geo.foot_polygon(state.support))

    def _shift_feet(self, error_x: float, error_y: float) -> None:
        """Move the feet (relative to the torso) against the CoM error (target - CoM) [m],
        rate-limited to ``com_speed_mps`` and bounded by ``max_shift_m``."""
        gain = self.com_gain * self.dt
        step_x, step_y = gain * error_x, gain * error_y
        cap = self.com_speed_mps * self.dt
        norm = math.sqrt(step_x * step_x + step_y * step_y)
        if norm > cap:
            scale = cap / norm
            step_x, step_y = step_x * scale, step_y * scale
        shift_x, shift_y = self.foot_shift.tolist()
        bound = self.max_shift_m
        self.foot_shift = np.array(
            [min(max(shift_x - step_x, -bound), bound), min(max(shift_y - step_y, -bound), bound)]
        )

    def _checked_offset(self, swing_foot_offset: ArrayLike | None) -> tuple[float, float, float]:
        """The requested swing offset as floats, clipped to ``max_offset_m`` and to z >= 0."""
        if swing_foot_offset is None:
            x = y = z = 0.0
        else:
            offset = np.asarray(swing_foot_offset, dtype=float)
            if offset.shape != (3,):
                raise InvalidInputError(
                    f"swing_foot_offset must be a finite (3,) [m], got {swing_foot_offset!r}"
                )
            x, y, z = offset.tolist()
            if not (math.isfinite(x) and math.isfinite(y) and math.isfinite(z)):
                raise InvalidInputError(
                    f"swing_foot_offset must be a finite (3,) [m], got {swing_foot_offset!r}"
                )
        bx, by, bz = self.max_offset_m.tolist()
        x, y, z = min(max(x, -bx), bx), min(max(y, -by), by), min(max(z, -bz), bz)
        return x, y, max(z, 0.0)

    def _leg_angles(self) -> dict[str, float]:
        return dict(zip(self._all_leg_names, self.q["left"].tolist() + self.q["right"].tolist(), strict=True))

    def _move_swing(self, goal: tuple[float, float, float]) -> None:
        """Rate-limited move of the swing offset toward ``goal``: up before sideways, sideways
        before down, so the sole never drags along the floor."""
        cx, cy, cz = self.swing_offset.tolist()
        gx, gy, gz = goal
        clear = self.swing_clearance_m
        dx, dy = gx - cx, gy - cy
        if math.sqrt(dx * dx + dy * dy) > 1e-4:
            if cz < clear - 1e-9:
                gx, gy, gz = cx, cy, clear
            else:
                gz = max(gz, clear)
        dx, dy, dz = gx - cx, gy - cy, gz - cz
        cap = self.swing_speed_mps * self.dt
        norm = math.sqrt(dx * dx + dy * dy + dz * dz)
        if norm > cap:
            scale = cap / norm
            dx, dy, dz = dx * scale, dy * scale, dz * scale
        x, y, z = cx + dx, cy + dy, cz + dz
        if math.sqrt(x * x + y * y + z * z) < 1e-9:
            self.swing_offset = np.zeros(3)
        else:
            self.swing_offset = np.array([x, y, z])

    def _ground_torso_goal_rows(self) -> tuple[tuple[float, float, float], ...]:
        """Rows of the torso orientation aimed at, ``rotation_from_tilt(correction) R_ground_torso0``:
        the reset one turned by the tilt correction."""
        A = tilt_rows(*self.tilt_correction.tolist())
        B = self._R0_rows
        return tuple(
            (
                a0 * B[0][0] + a1 * B[1][0] + a2 * B[2][0],
                a0 * B[0][1] + a1 * B[1][1] + a2 * B[2][1],
                a0 * B[0][2] + a1 * B[1][2] + a2 * B[2][2],
            )
            for a0, a1, a2 in A
        )

    def _sole_targets_floats(
        self, R_goal: Sequence[Sequence[float]]
    ) -> dict[str, tuple[float, float, float]]:
        """Sole position targets in the torso frame from the shift, the swing offset and the
        tilt correction (which turns the torso about its own origin, not about the feet), given
        the rows of :meth:`_ground_torso_goal_rows`:
        ``R_goal^T (R_ground_torso0 nominal + shift [+ swing offset])``."""
        sx, sy = self.foot_shift.tolist()
        swing = OTHER_SIDE[self.support] if self.support in ("left", "right") else None
        (g00, g01, g02), (g10, g11, g12), (g20, g21, g22) = R_goal
        targets = {}
        for side, (vx, vy, vz) in self._nominal_ground.items():
            vx, vy, vz = vx + sx, vy + sy, vz + 0.0
            if side == swing:
                ox, oy, oz = self.swing_offset.tolist()
                vx, vy, vz = vx + ox, vy + oy, vz + oz
            targets[side] = (
                g00 * vx + g10 * vy + g20 * vz,
                g01 * vx + g11 * vy + g21 * vz,
                g02 * vx + g12 * vy + g22 * vz,
            )
        return targets

    def _solve_legs(self, targets: Mapping[str, Sequence[float]], sole_normal: Sequence[float]) -> None:
        """One IK step per leg toward ``targets`` (torso frame), the hip yaw-pitch held, the
        ankles set to keep the sole's normal along ``sole_normal`` (torso frame), rate and
        position limited."""
        gx, gy, gz = sole_normal
        for side in ("left", "right"):
            q_prev = self.q[side]
            names = self._names[side]
            fixed = {names[0]: self.hip_yaw_pitch, names[4]: float(q_prev[4]), names[5]: float(q_prev[5])}
            q = ik.step(
                LEG_OF_SIDE[side],
                q_prev,
                targets[side],
                self.solver,
                gain=self.gain,
                damping=self.damping,
                dt=self.dt,
                fixed=fixed,
            )
            q0, q1, q2, q3 = q[:4].tolist()
            q[4], q[5] = _flat_ankle_floats(LEG_OF_SIDE[side], q0, q1, q2, q3, gx, gy, gz)
            rate = self._rate[side]
            q = q_prev + np.minimum(np.maximum(q - q_prev, -rate), rate)
            q = np.minimum(np.maximum(q, self._lower[side]), self._upper[side])
            if math.isfinite(q @ q):  # inside the limits: only NaN makes it non-finite
                self.q[side] = q
