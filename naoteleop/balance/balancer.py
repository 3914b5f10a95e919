"""The balancer of the NAO's legs: CoM shifting over the support foot, swing foot, tilt.

Uses the support state machine of :mod:`naoteleop.balance.support`, the ground frame and
geometry of :mod:`naoteleop.balance.stability` and, for ``method="capture"``, the planned shift
and capture point of :mod:`naoteleop.balance.capture`.

Methods
    ``"static"`` is the seed's static balance: the CoM is driven over the future support foot by
    a feedback law capped at ``com_speed_mps`` (a completed shift takes about 1.6 s), and the
    foot lifts once the CoM is within ``shift_tolerance_m`` of that foot's centre. ``"capture"``
    is the same machine with the dynamics on top (measured in MuJoCo on the real-motion corpus):

    * a shift that starts from a *settled stance* (standing still for ``min_stance_s``: capture
      point within ``settle_m`` of the CoM, tilt within ``settle_tilt_rad`` of the reset's, both
      soles on the floor) follows a planned trajectory
      (:class:`~naoteleop.balance.capture.ShiftPlan`: accelerate hard, decelerate gently toward
      a foot) fed forward to the feet and to the legs' IK (eq. 2.33's velocity term) with a
      weak feedback on top; it may start on the support detector's unconfirmed switch (the
      ``anticipate`` argument: the CoM moves, no foot lifts), and the foot lifts as soon as the
      CoM and the capture point are inside the future support sole with their margins;
    * any other shift (a walk's next step, a hop, the robot still rocking) runs the static law
      and lifts nothing (:attr:`Balancer.slowed`; the person's one-leg period ends without a
      lift: a refused lift for the run's metrics). Lifting at a walk's or a hop's tempo made the
      MuJoCo NAO roll over a sole's edge and fall in every such clip of the corpus;
    * the arms' fast motion is compensated (``momentum_gain``): the feet move with the
      high-passed CoM share of the arms' commanded joints (``arm_angles``), so that the torso
      moves against the arms and the whole body's CoM stays put at the arms' tempo. A punch at
      the speed limits shifts the arms' CoM share by about 9 mm in 0.1 s; uncompensated, the
      ZMP its acceleration asks for leaves the sole and the MuJoCo NAO rocks over its heels or
      toes (see ``momentum_gain``);
    * on one foot the CoM is held by the planned law, the swing foot slows as the capture point
      nears the support sole's edge, a foot lands no sooner than ``min_single_s`` after the lift
      and from a settled stance, a capture point that leaves the support sole lands the swing
      foot at once (straight down, :attr:`Balancer.refused_lifts`), and a landing ends only when
      the swing sole is measured on the floor (pressed down if the robot tipped away from it).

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

This module is over 500 lines (issue 13's rule): the capture method's pieces (the settled-stance
test, the refusals and the emergency landing, the planned shift's feet law) read and write the
balancer's tick state, and the constructor documents two methods' parameters. The next split is
that state into a class of :mod:`naoteleop.balance.capture` with the balancer calling it.

The tick's arithmetic on 2- and 3-vectors is done on Python floats (numpy's per-call overhead
dominates at that size) with the one implementation of each formula in :mod:`naoteleop.geometry`
and :mod:`naoteleop.rotations`; the FK of all chains is one batched pass.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike

from naoteleop import geometry, ik, kinematics, nao
from naoteleop.balance.ankle import _flat_ankle_floats
from naoteleop.balance.capture import CapturePoint, ShiftPlan
from naoteleop.balance.stability import LEG_OF_SIDE, OTHER_SIDE, FootGeometry, check_support, leg_q
from naoteleop.balance.support import Phase, SupportState, next_phase
from naoteleop.errors import InvalidInputError, UnknownNameError
from naoteleop.geometry import Point
from naoteleop.nao import FloatArray, Side, Support
from naoteleop.rotations import heading_free, heading_free_rows_of_transpose, tilt_from_rotation, tilt_rows

METHODS: tuple[str, ...] = ("static", "capture")
"""The balance methods (see the module docstring)."""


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
        capture_xy: (2,) the capture point, same frame as ``com_xy`` [m] (``"static"``: the CoM).
        capture_margin_m: its signed margin to ``polygon`` [m] (``"static"``: NaN).
        ground_axes: (2, 3) the frame's ground x and y axes in the torso frame (rows).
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
    capture_xy: FloatArray = field(default_factory=lambda: np.zeros(2))
    capture_margin_m: float = math.nan
    ground_axes: FloatArray = field(default_factory=lambda: np.eye(3)[:2])


_LLEG, _RLEG = kinematics.BODY_CHAINS.index("LLeg"), kinematics.BODY_CHAINS.index("RLeg")


class Balancer:
    """The support state machine and CoM controller of the module docstring (explicit state).

    Args:
        solver: IK method, ``"dq"`` or ``"matrix"``.
        method: ``"static"`` (the seed's) or ``"capture"`` (see the module docstring).
        dt: tick period [s].
        gain: IK gain K [1/s] (``None`` = :data:`naoteleop.ik.DEFAULT_GAIN`).
        damping: damping k [m] of the ``"dq"`` solver (``None`` = the default).
        com_gain: CoM feedback gain [1/s].
        com_speed_mps: cap on the CoM shifting speed [m/s].
        swing_speed_mps: cap on the swing sole's speed [m/s] (``None``: 0.08, ``"capture"``:
            0.15).
        min_margin_m: margin over the single foot required before it may carry the robot [m]
            (``None``: 0.012, ``"capture"``: 0.008, the capture point's margin being required
            as well).
        shift_tolerance_m: distance of the CoM to the foot's centre required as well [m].
        tilt_gain: integral gain of the torso-inclination correction [1/s] (3 oscillates in
            the MuJoCo NAO; 0 turns the correction off).
        tilt_filter_s: time constant of the low-pass filter on the measured inclination [s].
        com_feedback: ``"measured"`` (CoM from the measured joints, projected with the measured
            inclination) or ``"model"`` (from the commanded legs, the soles assumed flat).
        max_offset_m: (3,) bounds on |swing offset| per axis [m].
        max_shift_m: bound on the feet's shift relative to the torso, per ground axis [m]
            (``None``: 0.08, ``"capture"``: 0.1).
        max_tilt_correction_rad: bound on the tilt correction, per axis [rad].
        swing_clearance_m: the swing sole rises this high before it moves sideways [m].
        shift_accel_mps2: ``"capture"``: (strong, gentle) CoM accelerations of a planned shift
            [m/s^2] (see :mod:`naoteleop.balance.capture`).
        recenter_accel_mps2: ``"capture"``: acceleration and deceleration of any other planned
            CoM motion (a recentring) [m/s^2].
        plan_com_gain: ``"capture"``: the CoM feedback gain while a plan runs [1/s] (the
            measured CoM lags the command; ``com_gain`` once the plan is done).
        plan_feed_forward: ``"capture"``: feet motion per planned CoM motion (the legs move
            with the feet, so the CoM moves less than they do).
        min_capture_margin_m: ``"capture"``: the capture point's margin to the future support
            sole required before a lift [m].
        capture_exit_m: ``"capture"``: in single support, a capture point this far outside
            the support sole [m] lands the swing foot.
        capture_com_speed_mps: ``"capture"``: the cap on the CoM shifting speed [m/s].
        settle_m: ``"capture"``: a shift starts only once the capture point is within this of
            the CoM (the robot is not still rocking from the last one) [m].
        landed_m: ``"capture"``: a landing ends once the swing sole is measured this close
            to the floor [m].
        swing_margin_m: ``"capture"``: in single support the swing sole moves at full speed
            while the capture point is this far inside the support sole, slower nearer the
            edge, and stops at it [m].
        min_stance_s: ``"capture"``: a shift is planned (fast) only after this long standing still
            (a walk's steps come faster than the MuJoCo NAO can follow) [s].
        touchdown_m, touchdown_speed_mps: ``"capture"``: the swing sole's last ``touchdown_m``
            down are at most ``touchdown_speed_mps`` (a soft landing) [m], [m/s].
        min_single_s: ``"capture"``: a lifted foot lands no sooner than this after the lift,
            and only once the capture point is within ``settle_m`` of the CoM [s].
        settle_tilt_rad: ``"capture"``: a shift starts only with the torso's tilt within this
            of the reset's and both soles within ``landed_m`` of the floor [rad].
        tilt_p_gain: ``"capture"``: a proportional part of the tilt correction: this times the
            measured tilt's deviation from the reset's turns the goal torso orientation (and so
            the soles' goal) for this tick only. Negative: the soles give way with the robot's
            rocking instead of being driven flat against it (-0.5 kept the MuJoCo NAO standing
            through CMU 01_01's jumps and a punching clip; +0.5 made every fall earlier; -2
            oscillates) [1]. This one acts on one foot (phases ``"single"``, ``"land"``).
        double_tilt_p_gain: ``"capture"``: the same on both feet (``"stand"``, ``"shift"``,
            ``"recenter"``). With -0.5 there as well, CMU 01_01's jumps at 2x speed rocked the
            MuJoCo NAO over (double support, the tilt growing over four 0.5 s swings) once its
            leg servos were 1.5x stiffer or half as damped (``bench/servo_sensitivity.py``).
            -0.7 kept it standing with legs kp x0.7-2 and kv x0.3-2 on every corpus clip; -0.65
            fell with kp x2 and kv x0.3; -0.8 doubled the arm error of CMU 01_01 as simulated
            (RMS 8 -> 17 mm: the robot rocks more, the tilt safety slows the arms). The two
            differ because -0.8 on one foot as well let the one-leg stand (corpus
            ``biped_one_leg``) fall as simulated, and -0.8 on both feet with -0.5 on one did not
            [1].
        momentum_gain: ``"capture"``: the feet move (relative to the torso, ground axes) by
            this times the arms' CoM share (their mass-weighted CoM over the robot's mass,
            :func:`naoteleop.kinematics.chain_com_share`) less its low-pass (``momentum_filter_s``):
            the torso moves against the arms' fast motion. Keeping the horizontal moment of the
            accelerated masses about the soles at zero gives about 1.8 (the arms' CoM about
            0.40 m above the soles, the mass the legs move, 85 % of the robot's, about 0.26 m).
            Diagnostic runs, MuJoCo, dq, the tilt safety's slowing off, arm max [mm]:
            mixamo_01_01_fast fell at 0 and at -1.5, stood at 1.5 (50 / 69) and 2.0; lr_punches
            128 at 1.5 and 2.0; with the slowing on, the torso's tilt on lr_punches stayed within
            2 degrees at 1.5 (4.7 at 0) [1]. 0 turns it off.
        momentum_filter_s: ``"capture"``: the time constant of that low-pass [s] (the CoM
            feedback, ``com_gain``, takes over the arms' slow motion).
        press_m: ``"capture"``: a landing foot back in place but not on the floor (the robot
            tipped over the support sole's outer edge) goes on down, up to this far below its
            nominal place, at ``emergency_speed_mps`` [m].
        emergency_speed_mps: ``"capture"``: the speed of a foot put down because the capture
            point left the support sole (straight down, no soft touchdown) [m/s].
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
        swing_speed_mps: float | None = None,
        min_margin_m: float | None = None,
        shift_tolerance_m: float = 0.006,
        tilt_gain: float = 1.0,
        tilt_filter_s: float = 0.05,
        com_feedback: str = "measured",
        max_offset_m: Sequence[float] = (0.08, 0.06, 0.12),
        max_shift_m: float | None = None,
        max_tilt_correction_rad: float = 0.2,
        swing_clearance_m: float = 0.015,
        method: str = "static",
        shift_accel_mps2: tuple[float, float] = (1.5, 0.6),
        recenter_accel_mps2: float = 0.4,
        plan_com_gain: float = 0.5,
        plan_feed_forward: float = 1.1,
        min_capture_margin_m: float = 0.005,
        capture_exit_m: float = 0.0,
        capture_com_speed_mps: float = 0.4,
        settle_m: float = 0.01,
        landed_m: float = 0.004,
        swing_margin_m: float = 0.01,
        min_stance_s: float = 0.8,
        touchdown_m: float = 0.01,
        touchdown_speed_mps: float = 0.04,
        min_single_s: float = 0.4,
        emergency_speed_mps: float = 0.3,
        settle_tilt_rad: float = 0.02,
        press_m: float = 0.03,
        tilt_p_gain: float = -0.5,
        double_tilt_p_gain: float = -0.7,
        momentum_gain: float = 1.5,
        momentum_filter_s: float = 0.3,
    ) -> None:
        self.solver: ik.Method = ik.check_solver(solver)
        if method not in METHODS:
            raise UnknownNameError("balance method", method, METHODS)
        self.method = method
        capture = method == "capture"
        if swing_speed_mps is None:
            swing_speed_mps = 0.15 if capture else 0.08
        if min_margin_m is None:
            min_margin_m = 0.008 if capture else 0.012
        if max_shift_m is None:
            max_shift_m = 0.1 if capture else 0.08
        self.shift_accel_mps2 = (float(shift_accel_mps2[0]), float(shift_accel_mps2[1]))
        self.plan_com_gain = float(plan_com_gain)
        self.recenter_accel_mps2 = float(recenter_accel_mps2)
        self.plan_feed_forward = float(plan_feed_forward)
        self.min_capture_margin_m = float(min_capture_margin_m)
        self.capture_exit_m = float(capture_exit_m)
        self.capture_com_speed_mps = float(capture_com_speed_mps)
        self.settle_m = float(settle_m)
        self.landed_m = float(landed_m)
        self.swing_margin_m = float(swing_margin_m)
        self.min_stance_s = float(min_stance_s)
        self.touchdown_m = float(touchdown_m)
        self.touchdown_speed_mps = float(touchdown_speed_mps)
        self.min_single_s = float(min_single_s)
        self.emergency_speed_mps = float(emergency_speed_mps)
        self.settle_tilt_rad = float(settle_tilt_rad)
        self.press_m = float(press_m)
        self.tilt_p_gain = float(tilt_p_gain)
        self.double_tilt_p_gain = float(double_tilt_p_gain)
        self.momentum_gain = float(momentum_gain) if capture else 0.0
        self.momentum_filter_s = float(momentum_filter_s)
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
        self._tilt_p = (0.0, 0.0)  # the proportional part of the tilt correction (x, y) [rad]
        self._arms_com_slow: FloatArray | None = None  # low-passed arms' CoM share, torso [m]
        self.momentum_shift = np.zeros(2)  # the feet's compensation of the arms, ground axes [m]
        self.time = 0.0  # [s] since the reset
        self.plan: ShiftPlan | None = None
        self._plan_side: Side = "left"  # the sole the plan's points are relative to
        self.capture = CapturePoint(self.dt)
        self.capture_xy = (0.0, 0.0)  # relative to the frame sole (ground axes) [m]
        self.refused_lifts = 0
        self.emergency = False  # the swing foot lands straight and fast (capture point outside)
        self._calm_since: float | None = None  # [s] standing settled since
        self._fast = False  # this shift is planned (it started from a settled stance)
        self.slowed = False  # this tick, a shift runs the static law (not from a settled stance)
        self._lifted_at = -math.inf  # [s] the last lift
        self.delayed = False  # this tick, a requested shift waits for the CoM to settle
        self._refused: Support | None = None  # a refused request, until the request changes
        self._last_targets: dict[str, tuple[float, float, float]] | None = None
        self._reset_done = True

    @property
    def limiting(self) -> bool:
        """This tick the capture-point safety slowed a shift (the static law: the robot was not
        standing still), holds a lift back or a refused foot down, or slows the swing foot."""
        return self.delayed or self.slowed or self._refused is not None

    def tilt_deviation(self) -> float:
        """``"capture"``: how far the filtered torso tilt is from the reset's [rad] (the larger
        axis); NaN for ``"static"`` or where the tilt is not measured."""
        tilt = self.tilt_filtered
        if self.method != "capture" or tilt is None:
            return math.nan
        return max(abs(a - b) for a, b in zip(tilt.tolist(), self.tilt0, strict=True))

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
        anticipate: str | None = None,
        arm_angles: Mapping[str, float] | None = None,
    ) -> BalanceOutput:
        """One tick; see the module docstring. ``angles`` are the measured joint angles (all
        joints: the arms' and head's move the CoM). ``anticipate``: ``"capture"`` only: with
        ``requested_support="double"``, a support the person is about to take (the support
        detector's unconfirmed switch): the CoM starts shifting toward it, no foot lifts.
        ``arm_angles``: ``"capture"`` only: the arms' joints as commanded this tick
        {name: rad} (their fast motion is compensated, ``momentum_gain``); None, or a value that
        is not finite: the measured ones in ``angles``."""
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
        self.time += self.dt
        if self.momentum_gain:
            commanded = {n: v for n, v in (arm_angles or {}).items() if math.isfinite(v)}  # NaN: measured
            self._compensate_arms({**angles, **commanded}, R)
        capture = self.method == "capture"
        capture_margin = None
        lift_margin = self.min_capture_margin_m
        phase_before = self.state.phase
        fast_ok = False
        if capture:
            self.capture.update(geo.com_rel)
            self.delayed = False
            calm = phase_before == "stand" and self._settled(geo)
            self._calm_since = (self.time if self._calm_since is None else self._calm_since) if calm else None
            fast_ok = self._calm_since is not None and self.time - self._calm_since >= self.min_stance_s
            pending = (phase_before == "stand" and fast_ok) or (phase_before == "shift" and self._fast)
            if request == "double" and anticipate in ("left", "right") and pending:
                request, lift_margin = check_support(anticipate), math.inf  # shift, never lift
            request = self._capture_safety(geo, request)
            if phase_before == "shift" and self._fast and self.state.target_side == request:
                cx, cy = self.capture.point(request)
                capture_margin = geometry.margin(cx, cy, geo.foot_polygon(request))
            elif phase_before == "shift":
                capture_margin = -math.inf  # not from a settled stance: no lift (refused)

        x, y, z = self.swing_offset.tolist()
        swing_down = self._swing_down(geo) if capture else True
        support_before = self.state.support
        self.state = next_phase(
            self.state,
            request,
            geo,
            math.sqrt(x * x + y * y + z * z),
            min_margin_m=self.min_margin_m,
            shift_tolerance_m=self.shift_tolerance_m,
            capture_margin_m=capture_margin,
            min_capture_margin_m=lift_margin,
            swing_down=swing_down,
        )
        if capture and self.state.phase == "shift" and phase_before in ("stand", "recenter"):
            self._fast, self.plan = fast_ok, None  # planned only from a settled stance
        if capture and self.state.phase in ("stand", "recenter"):
            self._fast = False
        self.slowed = capture and self.state.phase == "shift" and not self._fast
        if capture and self.state.phase == "single" and support_before == "double":
            self._lifted_at = self.time
        support = self.state.support
        self.stepped = self.stepped or support != "double"
        frame_side = "left" if support == "double" else support

        # CoM target, relative to the frame sole
        target = self._com_target(geo, frame_side)
        com_x, com_y = geo.com_rel[frame_side]
        if capture:
            self.capture_xy = self.capture.point(frame_side)
        if capture and (self._fast or support != "double"):  # on one foot: always the fast law
            self._follow_plan(geo, frame_side, target, (com_x, com_y))
        else:
            self.plan = None
            self._shift_feet(target[0] - com_x, target[1] - com_y)

        # swing sole offset
        if support == "double":
            self.swing_offset = np.zeros(3)
        else:
            scale = 1.0
            if capture and self.state.phase == "single":  # slow the swing as the capture point nears the edge
                cx, cy = self.capture.point(support)
                margin = geometry.margin(cx, cy, geo.foot_polygon(support))
                scale = min(max(margin / self.swing_margin_m, 0.0), 1.0)
                self.delayed = self.delayed or scale < 1.0
            goal = offset if self.state.phase == "single" else (0.0, 0.0, 0.0)
            if capture and self.state.phase == "land" and not swing_down and abs(x) + abs(y) < 1e-3:
                goal = (0.0, 0.0, -self.press_m)  # tipped away from it: press the foot down
                self.emergency = True
            self._move_swing(goal, scale, direct=capture and self.emergency)

        # tilt correction (integral on the torso's inclination error)
        if tilt is not None:
            k = self.tilt_gain * self.dt
            bound = self.max_tilt_correction_rad
            tx, ty = self.tilt_correction.tolist()
            tx = min(max(tx + k * (self.tilt0[0] - tilt[0]), -bound), bound)
            ty = min(max(ty + k * (self.tilt0[1] - tilt[1]), -bound), bound)
            self.tilt_correction = np.array([tx, ty])
            kp = 0.0 if not capture else self.double_tilt_p_gain if support == "double" else self.tilt_p_gain
            self._tilt_p = (kp * (self.tilt0[0] - tilt[0]), kp * (self.tilt0[1] - tilt[1]))

        R_goal = self._ground_torso_goal_rows()
        targets = self._sole_targets_floats(R_goal)
        velocities = None
        if capture and self._last_targets is not None:  # the targets' velocity fed forward
            last = self._last_targets
            velocities = {
                side: tuple((a - b) / self.dt for a, b in zip(t, last[side], strict=True))
                for side, t in targets.items()
            }
        self._last_targets = targets
        self._solve_legs(targets, R_goal[2], velocities)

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
            capture_xy=np.array(self.capture_xy if capture else (com_x, com_y)),
            capture_margin_m=geometry.margin(*self.capture_xy, polygon) if capture else math.nan,
            ground_axes=np.array([R[0], R[1]], dtype=float),
        )

    # --- pieces ------------------------------------------------------------------------------

    def _compensate_arms(self, angles: Mapping[str, float], R_rows: Sequence[Sequence[float]]) -> None:
        """Set :attr:`momentum_shift` from the arms' CoM share at ``angles`` {joint: rad} (the
        rows ``R_rows`` of the ground-from-torso rotation): ``momentum_gain`` times its change
        faster than ``momentum_filter_s``, within ``max_shift_m`` per axis."""
        share = np.zeros(3)
        for chain in ("LArm", "RArm"):
            q = [float(angles.get(name, 0.0)) for name in nao.joint_names(chain)]
            share += kinematics.chain_com_share(chain, q)
        slow = self._arms_com_slow
        alpha = self.dt / (self.dt + self.momentum_filter_s)
        slow = share.copy() if slow is None else slow + alpha * (share - slow)
        self._arms_com_slow = slow
        fast = np.asarray(R_rows, dtype=float) @ (share - slow)
        bound = self.max_shift_m
        self.momentum_shift = np.clip(self.momentum_gain * fast[:2], -bound, bound)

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

    def _settled(self, geo: FootGeometry) -> bool:
        """``"capture"``: the robot stands still on both soles: the capture point within
        ``settle_m`` of the CoM, the torso's tilt within ``settle_tilt_rad`` of the reset's,
        both soles within ``landed_m`` of the floor."""
        cx, cy = self.capture.point("left")
        x, y = geo.com_rel["left"]
        if math.hypot(cx - x, cy - y) > self.settle_m:
            return False
        tilt = self.tilt_filtered
        if tilt is not None and max(abs(a - b) for a, b in zip(tilt.tolist(), self.tilt0, strict=True)) > (
            self.settle_tilt_rad
        ):
            return False
        heights = (geo.sole_height("right", "left"), geo.sole_height("left", "right"))
        return max(abs(h) for h in heights) <= self.landed_m

    def _capture_safety(self, geo: FootGeometry, request: Support) -> Support:
        """The request the capture point allows in single support: a capture point outside the
        support sole by more than ``capture_exit_m`` lands the swing foot at once (a refused
        lift: the foot stays down until the request changes); a foot lands only from a settled
        stance (``min_single_s`` after the lift, the capture point near the CoM)."""
        if self._refused is not None:
            if request == self._refused:
                return "double"
            self._refused = None
        support = self.state.support
        if support == "double":
            self.emergency = False
        elif self.state.phase == "single":
            cx, cy = self.capture.point(support)
            if geometry.margin(cx, cy, geo.foot_polygon(support)) < -self.capture_exit_m:
                self.refused_lifts += 1  # falling off the sole: the swing foot lands now
                self._refused = request if request == support else None
                self.emergency = True
                return "double"
            x, y = geo.com_rel[support]
            young = self.time - self._lifted_at < self.min_single_s
            if request != support and (young or math.hypot(cx - x, cy - y) > self.settle_m):
                self.delayed = True  # land from a settled stance
                return support
        return request

    def _swing_down(self, geo: FootGeometry) -> bool:
        """``"capture"``: the swing sole is measured within ``landed_m`` of the floor (with the
        measured tilt; the support sole's origin taken as on the floor)."""
        support = self.state.support
        if support == "double":
            return True
        return geo.sole_height(OTHER_SIDE[support], support) < self.landed_m

    def _follow_plan(self, geo: FootGeometry, frame_side: Side, goal: Point, com: Point) -> None:
        """``"capture"``: move the feet so that the CoM follows a minimum-jerk plan to ``goal``
        (relative to the sole ``frame_side``): the plan's step fed forward plus the feedback law
        on the error to the plan; a new plan whenever the goal moves by more than 5 mm."""
        plan = self.plan
        if plan is not None and frame_side != self._plan_side:  # re-base on the new frame sole
            ox, oy = geo.sole_offset(self._plan_side, frame_side)
            (sx, sy), (gx, gy) = plan.start, plan.goal
            plan = ShiftPlan((sx + ox, sy + oy), (gx + ox, gy + oy), plan.t0, plan.accel, plan.decel)
        if plan is None or math.dist(plan.goal, goal) > 0.005:
            start = com if plan is None else plan.at(self.time)[:2]
            if math.dist(start, com) > self.settle_m:  # far off the old plan: start from the CoM
                start = com
            strong, gentle = self.shift_accel_mps2
            if self.state.phase == "shift":  # toward one foot: push off the other, stop gently
                accel, decel = strong, gentle
            else:  # no hurry: accelerating away from a sole pushes the ZMP to its outer edge
                accel = decel = self.recenter_accel_mps2
            plan = ShiftPlan(start, goal, self.time, accel, decel)
        self.plan, self._plan_side = plan, frame_side
        x0, y0, _, _ = plan.at(self.time - self.dt)
        x1, y1, _, _ = plan.at(self.time)
        gain = (self.com_gain if plan.done(self.time) else self.plan_com_gain) * self.dt
        ff = self.plan_feed_forward
        step_x = ff * (x1 - x0) + gain * (x1 - com[0])
        step_y = ff * (y1 - y0) + gain * (y1 - com[1])
        cap = self.capture_com_speed_mps * self.dt
        norm = math.sqrt(step_x * step_x + step_y * step_y)
        if norm > cap:
            step_x, step_y = step_x * cap / norm, step_y * cap / norm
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

    def _move_swing(
        self, goal: tuple[float, float, float], speed_scale: float = 1.0, direct: bool = False
    ) -> None:
        """Rate-limited move (``speed_scale`` times ``swing_speed_mps``) of the swing offset toward
        ``goal``: up before sideways, sideways before down, so the sole never drags along the
        floor; ``direct``: straight there at ``emergency_speed_mps`` (a foot put down to catch
        the robot)."""
        cx, cy, cz = self.swing_offset.tolist()
        gx, gy, gz = goal
        clear = self.swing_clearance_m
        dx, dy = gx - cx, gy - cy
        if direct:
            speed_scale = self.emergency_speed_mps / self.swing_speed_mps
        elif math.sqrt(dx * dx + dy * dy) > 1e-4:
            if cz < clear - 1e-9:
                gx, gy, gz = cx, cy, clear
            else:
                gz = max(gz, clear)
        dx, dy, dz = gx - cx, gy - cy, gz - cz
        cap = self.swing_speed_mps * self.dt * speed_scale
        if dz < 0.0 and self.method == "capture" and cz < self.touchdown_m and not direct:
            cap = min(cap, self.touchdown_speed_mps * self.dt)  # a soft touchdown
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
        tx, ty = self.tilt_correction.tolist()
        bound = self.max_tilt_correction_rad
        px, py = self._tilt_p
        A = tilt_rows(min(max(tx + px, -bound), bound), min(max(ty + py, -bound), bound))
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
        ``R_goal^T (R_ground_torso0 nominal + shift + momentum shift [+ swing offset])``."""
        sx, sy = (self.foot_shift + self.momentum_shift).tolist()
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

    def _solve_legs(
        self,
        targets: Mapping[str, Sequence[float]],
        sole_normal: Sequence[float],
        velocities: Mapping[str, Sequence[float]] | None = None,
    ) -> None:
        """One IK step per leg toward ``targets`` (torso frame; their ``velocities`` [m/s] fed
        forward if given), the hip yaw-pitch held, the ankles set to keep the sole's normal along
        ``sole_normal`` (torso frame), rate and position limited."""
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
                target_velocity=None if velocities is None else velocities[side],
            )
            q0, q1, q2, q3 = q[:4].tolist()
            q[4], q[5] = _flat_ankle_floats(LEG_OF_SIDE[side], q0, q1, q2, q3, gx, gy, gz)
            rate = self._rate[side]
            q = q_prev + np.minimum(np.maximum(q - q_prev, -rate), rate)
            q = np.minimum(np.maximum(q, self._lower[side]), self._upper[side])
            if math.isfinite(q @ q):  # inside the limits: only NaN makes it non-finite
                self.q[side] = q
