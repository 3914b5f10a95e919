"""The tick: :class:`Controller`, one safe joint command from the freshest targets (retarget, reachable
targets, balance, IK, safety). Over 500 lines because :class:`Controller` is one object whose
methods share its state (the last command, the targets, the balance, the ease); its parts that need
no state live in the sibling modules."""

from __future__ import annotations

import math
from collections.abc import Mapping

import numpy as np

from naoteleop import balance, geometry, ik, kinematics, nao, reach, safety, wholebody
from naoteleop.controller import lookahead
from naoteleop.controller.config import (
    ARM_CHAINS,
    JOINT_NAMES,
    LEG_CHAINS,
    ROBOT_SOLVER,
    SAFE_POSTURE,
    ControllerConfig,
    TickInfo,
)
from naoteleop.errors import InvalidInputError
from naoteleop.nao import FloatArray
from naoteleop.reach import ArmReach
from naoteleop.retarget import Retargeter, TargetFrame
from naoteleop.robots.base import RobotState


class Controller:
    """Explicit-state teleoperation controller; see the module docstring.

    Args:
        config: the options.
        initial_angles: the robot's measured posture at the start {joint: rad}.
        has_imu: the backend measures the torso inclination (else the balance assumes flat soles).
    """

    def __init__(
        self,
        config: ControllerConfig,
        initial_angles: Mapping[str, float],
        has_imu: bool,
        arm_servo_lag_s: float = 0.0,
        arm_servo_stiffness: float = 0.0,
    ) -> None:
        self.config = config
        self.has_imu = has_imu
        # [s] the robot's arm joints trail a command by this (:attr:`Robot.arm_servo_lag_s`): the
        # arms' commands are sent that much ahead (:meth:`sendable`)
        lag = float(arm_servo_lag_s)
        self.arm_servo_lag_s = min(lag, MAX_SERVO_LEAD_S) if math.isfinite(lag) and lag > 0.0 else 0.0
        # [N m/rad] the arm servos' stiffness (:attr:`Robot.arm_servo_stiffness`): the arms'
        # commands carry the torque their motion needs over it (:meth:`sendable`); 0: they do not
        kp = float(arm_servo_stiffness)
        self.arm_servo_stiffness = kp if math.isfinite(kp) and kp > 0.0 else 0.0
        self.gain, self.damping = config.gains
        self.safety = safety.SafetyLayer(JOINT_NAMES, config.dt, config.velocity_fraction)
        self.lower, self.upper = self.safety.lower, self.safety.upper
        self.index = {n: i for i, n in enumerate(JOINT_NAMES)}
        self.slices = {
            c: np.array([self.index[n] for n in nao.joint_names(c)]) for c in (*ARM_CHAINS, *LEG_CHAINS)
        }
        start = np.array([float(initial_angles.get(n, SAFE_POSTURE[n])) for n in JOINT_NAMES])
        if not np.all(np.isfinite(start)):
            raise InvalidInputError("the robot's initial joint angles are not finite")
        self.q = np.clip(start, self.lower, self.upper)
        # (J,) the last command :meth:`sendable` sent: q, the arms led (read only there; wb and a
        # robot without a servo lag send q itself)
        self._sent = self.q.copy()
        self.safe = np.array([SAFE_POSTURE[n] for n in JOINT_NAMES])
        self.retargeter = Retargeter(mirror=config.mirror)
        self.wholebody: wholebody.WholeBody | None = None
        # the per-limb IK law (the wb solver's reachable targets and ready posture use dq)
        self.ik_method: ik.Method = config.ik_solver
        if config.solver == "wb":
            self.wholebody = wholebody.WholeBody(
                self.q,
                wholebody.WholeBodyConfig(
                    dt=config.dt, velocity_fraction=config.velocity_fraction, hand_gain=self.gain
                ),
            )
        self._wb_stepped = False  # the wb solver has stood on one foot
        self.balancer = (
            balance.Balancer(self.ik_method, config.dt, gain=None, damping=None, method=config.balance_method)
            if config.balance and self.wholebody is None
            else None
        )
        if self.balancer is not None:
            self.balancer.reset(self._angles(self.q))
        self.frame: TargetFrame | None = None  # the freshest valid targets
        # the arms' postures of ticks k = 0.. planned from a whole clip, which the arms follow
        # (:func:`naoteleop.controller.lookahead.plan_arms`), or None (a live feed, or no plan:
        # the solver's law moves the arms on line)
        self.arm_plan: lookahead.ArmPlan | None = None
        self.frame_period = 1.0 / 30.0  # [s], measured from the frames' times
        self.reach_q = {c: self.q[self.slices[c]].copy() for c in ARM_CHAINS}  # the closest points'
        # postures [rad] (ArmReach's; :meth:`reachable`) and their joint velocity [rad/s]
        self.reach = ArmReach(
            q={c: q.copy() for c, q in self.reach_q.items()},
            posture_cost_m_rad=REACH_BASIN_COST_M / 1.5,
            max_posture_cost_m=REACH_BASIN_COST_M,
        )
        self.reach_velocity = {c: np.zeros(len(q)) for c, q in self.reach_q.items()}
        self.reach_limited = False
        self.arm_scale = 1.0  # the capture-point safety's factor on this tick's arm steps
        self._ease_velocity = np.zeros_like(self.q)  # (J,) [rad/s] of the last easing tick
        self._ease_last = np.full_like(self.q, np.nan)  # (J,) its output (NaN: none yet)
        self.raw_points: dict[str, FloatArray] = {}
        self.frame_velocity = {c: np.zeros(3) for c in nao.CHAINS}
        self.last_valid_t = -math.inf
        self.frame_t = -math.inf  # controller time of the freshest frame [s]
        leg_joints = {n for c in LEG_CHAINS for n in nao.joint_names(c)}
        self._upper_body = np.array([i for i, n in enumerate(JOINT_NAMES) if n not in leg_joints])
        self._arm_joints = np.concatenate([self.slices[c] for c in ARM_CHAINS])
        self._arm_effort = {c: nao.effort_limits(c) for c in ARM_CHAINS}  # [N m] (URDF)
        self._arm_joint_names = [n for c in ARM_CHAINS for n in nao.joint_names(c)]
        self.stance: dict[str, FloatArray] | None = None  # the person's standing targets
        self.nominal_soles = {
            chain: kinematics.fk_matrix(chain, self.q[self.slices[chain]])[:3, 3] for chain in LEG_CHAINS
        }

    def measured_angles(self, state: RobotState) -> dict[str, float]:
        """The measured angles, with the last command standing in for a joint that is missing or
        not finite in ``state`` (a sensor glitch must not reach the balance as NaN)."""
        angles = self._angles(self.q)
        for name, value in state.angles.items():
            if name in self.index and math.isfinite(value):
                angles[name] = float(value)
        return angles

    def _angles(self, q: FloatArray) -> dict[str, float]:
        return dict(zip(JOINT_NAMES, q.tolist(), strict=True))

    # --- inputs --------------------------------------------------------------------------------

    def plan_basins(self) -> None:
        """The arm targets' basin kept at :data:`PLANNED_BASIN_COST_M`, not
        :data:`REACH_BASIN_COST_M`: for a clip's plan (:mod:`.lookahead`), whose arm moves
        between basins within its speed limits, and for its planner."""
        self.reach.max_posture_cost_m = PLANNED_BASIN_COST_M
        self.reach.posture_cost_m_rad = PLANNED_BASIN_COST_M / 1.5

    def reachable(self, frame: TargetFrame) -> TargetFrame:
        """``frame`` with each arm target moved to the closest point the arm can reach (the raw
        targets are kept in :attr:`raw_points`; metrics call the error against them the
        ``imitation_error``, against the reachable ones the tracking error).

        The seed's rescaling keeps a target within the arm's length but not within its joint
        limits: a person raises an arm sideways to 90 degrees, NAO's ShoulderRoll stops at 76.
        The closest reachable point and its posture come from :class:`naoteleop.reach.ArmReach`
        (warm-started from the arm's last command, with a workspace table against local minima,
        branch flips rate-limited), whatever the control solver, so that all are measured against
        one reference; :attr:`reach_q` keeps the postures (the tick pulls the arm toward them
        where the target is out of reach, see :meth:`arm_step`).
        """
        # warm-started from the last solution, staying near the arm's own posture
        arm = {c: self.q[self.slices[c]].copy() for c in ARM_CHAINS}
        points, self.reach_limited = self.reach.update(frame.time, dict(frame.points), prefer=arm)
        for chain in ARM_CHAINS:
            self.reach_q[chain] = self.reach.q[chain].copy()
        self.raw_points = dict(frame.points)
        return TargetFrame(
            frame.time, {**frame.points, **points}, frame.support, frame.valid, frame.flags,
            frame.foot_offset, frame.chain_valid,
        )  # fmt: skip

    def observe(self, t: float, frame: TargetFrame) -> None:
        """Take a new retargeted frame at controller time ``t`` [s].

        A chain whose joints were not tracked in this frame keeps its previous target (and stops
        moving); a frame in which no chain was tracked is ignored (tracking loss)."""
        fresh = [c for c in nao.CHAINS if frame.is_chain_valid(c)]
        if not fresh:
            return
        previous = self.frame
        if previous is not None and len(fresh) < len(nao.CHAINS):
            held = {
                c: (frame.points[c] if c in fresh else self.raw_points.get(c, previous.points[c]))
                for c in nao.CHAINS
            }
            frame = TargetFrame(
                frame.time,
                held,
                frame.support,
                frame.valid,
                frame.flags,
                frame.foot_offset,
                frame.chain_valid,
            )
        elif previous is None and len(fresh) < len(nao.CHAINS) and not any(c in fresh for c in ARM_CHAINS):
            return  # nothing to move yet: wait for the arms
        previous_postures = {c: q.copy() for c, q in self.reach_q.items()}
        if self.wholebody is None:
            frame = self.reachable(frame)
        else:  # the QP finds the closest feasible motion itself
            self.raw_points = dict(frame.points)
        if previous is not None and 0.0 < frame.time - previous.time < 0.25:
            dt_frame = frame.time - previous.time
            self.frame_period = dt_frame
            for c in nao.CHAINS:
                moved = (frame.points[c] - previous.points[c]) / dt_frame
                jumped = self.reach.limited.get(c, False)  # no velocity from a branch flip
                self.frame_velocity[c] = moved if c in fresh and not jumped else np.zeros(3)
            for c in ARM_CHAINS:
                turned = self.reach_q[c] - previous_postures[c]
                # no joint velocity from a flip either (a posture of another basin)
                flipped = self.reach.limited.get(c, False) or float(np.max(np.abs(turned))) > REACH_FLIP_RAD
                self.reach_velocity[c] = turned / dt_frame if c in fresh and not flipped else 0.0 * turned
        else:
            self.frame_velocity = {c: np.zeros(3) for c in nao.CHAINS}
            self.reach_velocity = {c: np.zeros(len(q)) for c, q in self.reach_q.items()}
        if self.stance is None and frame.support == "double":
            self.stance = {c: frame.points[c].copy() for c in nao.CHAINS}
        self.frame = frame
        self.frame_t = t
        self.last_valid_t = t

    # --- the tick ------------------------------------------------------------------------------

    def tick(self, t: float, state: RobotState) -> tuple[FloatArray, TickInfo]:
        """The next command (J,) [rad] in :data:`JOINT_NAMES` order, and what was decided."""
        cfg = self.config
        lost_for = t - self.last_valid_t
        plan_k: int | None = None  # the look-ahead plan's tick the arms follow, if they do
        # the balance feeds back the measured angles; wb plans on its own last command
        measured: Mapping[str, float] = self.measured_angles(state) if self.wholebody is None else {}
        desired = self.q.copy()
        if self.frame is None or lost_for > cfg.loss_timeout_s:
            mode = "ease"
            desired = self.eased_toward(self.safe)
            requested, swing_offset = "double", None
            targets = (
                {}
                if self.frame is None
                else {**{c: self.frame.points[c] for c in ARM_CHAINS}, **self.leg_targets(self.frame)}
            )
            if self.wholebody is not None:
                info = TickInfo(mode=mode, targets=targets, support="double")
                self._whole_body(self.wholebody, info, "double", None, None, None, posture=desired)
                return self.q.copy(), info
        else:
            frame = self.frame
            mode = "track" if lost_for <= 1.5 * self.frame_period + cfg.dt else "hold"
            targets = {**{c: frame.points[c] for c in ARM_CHAINS}, **self.leg_targets(frame)}
            # the freshest frame's targets carried forward by their velocity for up to one frame
            # period (frames come at 30 Hz, ticks at 100 Hz): the goal of this tick
            ahead = min(max(t - self.frame_t, 0.0), self.frame_period)
            # a slow link (the backend measured replies later than a tick): aim where the target
            # will be when the command arrives and its effect is read back
            latency = float(state.extra.get("latency_s", 0.0))
            lead = min(latency, MAX_LEAD_S) if math.isfinite(latency) and latency > 0.0 else 0.0
            hand_velocities = {}
            # a clip's look-ahead plan: the arms follow its postures, unless the torso rocks
            follow_plan = mode == "track" and self.arm_plan is not None and not self.rocking()
            plan_k = round((t + lead) / cfg.dt) if follow_plan else None
            for chain in ARM_CHAINS:
                idx = self.slices[chain]
                v = self.frame_velocity[chain] if mode == "track" else np.zeros(3)
                goal = frame.points[chain] + v * ahead
                targets[chain] = goal  # the reachable target (the logs' and the errors')
                goal = goal + v * lead
                planned_q = None
                if plan_k is not None and self.arm_plan is not None:
                    planned_q = self.arm_plan.command(
                        chain, plan_k, self.q[idx], cfg.dt, self.safety.max_step[idx]
                    )
                hand_velocities[chain] = v
                if cfg.solver == ROBOT_SOLVER:  # the robot's IK moves the arm: follow what it measures
                    desired[idx] = [measured[n] for n in nao.joint_names(chain)]
                    continue
                if self.wholebody is not None:
                    continue
                if planned_q is not None:  # the safety layer keeps it within the speed limits
                    desired[idx] = planned_q
                elif mode == "track":  # a hold keeps the arm's posture (desired = the last command)
                    desired[idx] = self.arm_step(chain, goal, v, ahead + lead)
            requested = frame.support
            swing_offset = self._swing_offset(frame)
            if self.wholebody is not None:
                info = TickInfo(mode=mode, targets=targets, support="double")
                self._whole_body(
                    self.wholebody,
                    info, requested, swing_offset,
                    {c: targets[c] for c in ARM_CHAINS},
                    hand_velocities if cfg.feed_forward else None,
                )  # fmt: skip
                return self.q.copy(), info
            if self.balancer is None:
                hip = float(self.q[self.index["LHipYawPitch"]])
                for chain in LEG_CHAINS:
                    idx = self.slices[chain]
                    desired[idx] = ik.step(
                        chain, self.q[idx], targets[chain], self.ik_method, gain=self.gain,
                        damping=self.damping, dt=cfg.dt, fixed={nao.joint_names(chain)[0]: hip},
                    )  # fmt: skip
        info = TickInfo(mode=mode, targets=targets, support="double")
        self._balance(desired, info, state, measured, requested, swing_offset)
        previous, self.q = self.q, self.safe_command(desired)
        upcoming = self._plan_upcoming(plan_k) if plan_k is not None else None
        return self.sendable(previous, upcoming), info

    def _plan_upcoming(self, k: int) -> dict[str, FloatArray]:
        """{arm chain: (n,) [rad]} the arms' next commands if they take the plan's step after tick
        ``k`` from this tick's command (:attr:`q`); an arm without a finite plan there is left out."""
        out: dict[str, FloatArray] = {}
        if self.arm_plan is None:
            return out
        for chain in ARM_CHAINS:
            now, after = self.arm_plan.posture(chain, k), self.arm_plan.posture(chain, k + 1)
            if now is not None and after is not None:
                out[chain] = self.q[self.slices[chain]] + (after - now)
        return out

    def arm_step(self, chain: str, goal: FloatArray, velocity: FloatArray, ahead_s: float) -> FloatArray:
        """(n,) the arm's next joint angles [rad] toward ``goal`` (3,) [m, torso frame] moving at
        ``velocity`` (3,) [m/s]: the control solver's step (:func:`naoteleop.ik.step`, the seed's
        law), blended with a joint-space step toward the closest point's posture
        (:attr:`reach_q`, carried ``ahead_s`` [s] forward by its joint velocity):
        ``q + dt (q*' + K (q* - q))``, with weight ``w`` in [0, 1].

        The pull finishes an approach the seed's laws make very slowly: on the workspace boundary
        (a straight arm, joints at limits) they converge toward the closest point at a vanishing
        rate (300 iterations still 8-14 mm away), so an arm held there kept drifting. ``w`` is
        the product of three ramps: the raw target out of reach (its distance from the closest
        point past :data:`REACH_PULL_GAP_M`, over :data:`REACH_PULL_RAMP_M`), the arm near its
        point (the solver's error below :data:`REACH_PULL_ERROR_M`, full at one ramp less) and
        its posture near the closest point's (:data:`REACH_PULL_APART_RAD`). Far from the point
        (fast motion, an arm turning to another basin) a joint-space pull measured worse than the
        seed's law (arm error vs the reference, kinematic, dq: RMS 65-78 against 41-44 mm on
        mixamo_arm_swings), so there ``w = 0``; inside the workspace too.
        """
        cfg = self.config
        idx = self.slices[chain]
        q = self.q[idx]
        step = ik.step(
            chain, q, goal, self.ik_method, gain=self.gain, damping=self.damping, dt=cfg.dt,
            target_velocity=velocity if cfg.feed_forward else None, pinv_ratio=cfg.pinv_ratio,
        )  # fmt: skip
        error = float(np.linalg.norm(kinematics.fk_matrix(chain, q)[:3, 3] - goal))  # [m]
        step = self.catch_up(chain, q, goal, step, error)
        gap = self.reach.gap.get(chain, 0.0)
        if gap <= REACH_PULL_GAP_M:
            return step
        w = min((gap - REACH_PULL_GAP_M) / REACH_PULL_RAMP_M, 1.0)
        w *= min(max((REACH_PULL_ERROR_M - error) / REACH_PULL_RAMP_M, 0.0), 1.0)
        apart = float(np.max(np.abs(self.reach_q[chain] - q)))
        w *= min(max((REACH_PULL_APART_RAD - apart) / (0.5 * REACH_PULL_APART_RAD), 0.0), 1.0)
        if w == 0.0:
            return step
        q_velocity = self.reach_velocity[chain] if cfg.feed_forward else 0.0 * q
        q_goal = self.reach_q[chain] + q_velocity * ahead_s
        pulled = q + cfg.dt * (q_velocity + self.gain * (q_goal - q))
        return np.asarray(np.clip((1.0 - w) * step + w * pulled, self.lower[idx], self.upper[idx]))

    def catch_up(
        self, chain: str, q: FloatArray, goal: FloatArray, step: FloatArray, error_m: float
    ) -> FloatArray:
        """(n,) ``step`` [rad] (the control law's next angles from ``q``), or, when the arm is
        ``error_m`` more than ``config.catch_up_m`` from ``goal`` (3,) [m] and the capture-point safety is not
        slowing the arms much (:attr:`arm_scale` at least :data:`CATCH_UP_MIN_SCALE`), the
        posture within one tick's joint travel (the safety layer's speed limits) of ``q`` that
        is closest to ``goal``, searched from the law's step (:func:`naoteleop.reach.closest_from`
        in that box: never farther than the law's step, clipped into the box, would be).

        Far from the goal the seed's laws, linear in the error, lose the motion that the speed
        limits allow: their step points past the joint limits or the speed limits, and the clip
        keeps what is left of each joint's step, not the best motion. (A fully bent arm in the
        corner of its ShoulderPitch, ShoulderRoll and ElbowRoll limits, asked to reach up and
        out, CMU 131_03: the clipped law moved the hand 2 cm in 0.15 s while the target moved
        25 cm, 219 mm behind; a follower taking the best step the speed limits allow stays
        within 44 mm, ``bench/arm_speed_bound.py``.) Near the goal the law is as the seed has
        it. The capture-point safety's slowing applies to the step as to the law's."""
        threshold = self.config.catch_up_m
        if threshold <= 0.0 or self.arm_scale < CATCH_UP_MIN_SCALE or error_m <= threshold:
            return step
        idx = self.slices[chain]
        travel = self.safety.max_step[idx]
        low = np.maximum(self.lower[idx], q - travel)
        high = np.maximum(np.minimum(self.upper[idx], q + travel), low)
        start = np.clip(step, low, high)
        best, _, _ = reach.closest_from(chain, goal, start, CATCH_UP_ITERATIONS, bounds=(low, high))
        return np.asarray(best)

    def _whole_body(
        self,
        solver: wholebody.WholeBody,
        info: TickInfo,
        requested: str,
        swing_offset: FloatArray | None,
        hand_targets: Mapping[str, FloatArray] | None,
        hand_velocities: Mapping[str, FloatArray] | None,
        posture: FloatArray | None = None,
    ) -> None:
        """The ``wb`` solver for all joints: one QP step, then the safety layer; its support, CoM,
        polygon and sole targets go into ``info``. ``posture`` (24,) = this tick's joint goal
        (easing, getting ready) instead of the hands' targets."""
        out = solver.step(
            self.q, hand_targets, hand_velocities, requested, swing_offset,
            posture_weight=None if posture is None else 1.0, posture=posture,
        )  # fmt: skip
        self._wb_stepped = self._wb_stepped or out.support != "double"
        info.support, info.com_xy, info.polygon = out.support, out.com_xy, out.polygon
        info.com_margin_m = out.com_margin_m
        if info.targets:
            for side, chain in (("left", "LLeg"), ("right", "RLeg")):
                info.targets[chain] = out.sole_targets[side]
        self.q = self.safe_command(out.q)
        if posture is not None:
            # the QP's answer is this tick's eased command: the ease goes on from its speed (the
            # QP never returns the posture exactly, and the ease would restart from rest every
            # tick: the arms crept 0.1 rad in a 4 s ready phase)
            self._ease_last = self.q.copy()

    def _balance(
        self,
        desired: FloatArray,
        info: TickInfo,
        state: RobotState,
        measured: Mapping[str, float],
        requested: str,
        swing_offset: FloatArray | None,
    ) -> None:
        """Run the balance (if on): its leg angles go into ``desired`` (in place), its support,
        CoM, polygon and sole targets into ``info``."""
        if self.balancer is None:
            return
        tilt = state.tilt if self.has_imu else None  # a NaN reading: none this tick
        tilt_x, tilt_y = tilt or (None, None)
        arm_angles = dict(zip(self._arm_joint_names, desired[self._arm_joints].tolist(), strict=True))
        out = self.balancer.update(
            measured, requested, swing_offset, tilt_x, tilt_y,
            anticipate=self._anticipated(info), arm_angles=arm_angles,
        )  # fmt: skip
        for name, value in out.leg_angles.items():
            desired[self.index[name]] = value
        info.support, info.com_xy, info.polygon = out.support, out.com_xy, out.polygon
        info.com_margin_m = out.com_margin_m
        if info.targets:  # the legs' targets are the balance's sole targets
            for side, chain in (("left", "LLeg"), ("right", "RLeg")):
                info.targets[chain] = np.asarray(out.sole_targets[side], dtype=float)
        deviation = self.balancer.tilt_deviation()
        by_capture = arm_speed_scale(out.capture_margin_m)
        by_tilt = arm_speed_scale(math.nan, deviation)
        self.arm_scale = min(by_capture, by_tilt)
        if by_tilt < 1.0:  # the torso rocks: slow the arms' whole step
            for chain in ARM_CHAINS:
                idx = self.slices[chain]
                desired[idx] = self.q[idx] + self.arm_scale * (desired[idx] - self.q[idx])
        elif by_capture < 1.0:  # the capture point nears the polygon's edge: slow the arms toward it
            toward_edge = -geometry.margin_gradient(out.capture_xy, out.polygon)
            self.slow_arms_toward(desired, out.ground_axes.T @ toward_edge, by_capture)

    def slow_arms_toward(self, desired: FloatArray, direction_torso: FloatArray, scale: float) -> None:
        """Scale by ``scale`` the part of the arms' step in ``desired`` (J,) [rad] (in place) that
        moves the whole-body CoM along ``direction_torso`` (3,) (torso frame), by the least
        joint-space change; the rest of the step, and a step that moves the CoM away, stay."""
        angles = self._angles(self.q)
        idx = self._arm_joints
        J = np.hstack([kinematics.com_jacobian(c, angles) for c in ARM_CHAINS])  # (3, 10)
        g = J.T @ direction_torso  # d(CoM along the direction) / dq
        step = desired[idx] - self.q[idx]
        along = float(g @ step)
        gg = float(g @ g)
        if along > 0.0 and gg > 1e-12:
            desired[idx] = self.q[idx] + step - (1.0 - scale) * along * g / gg

    def _anticipated(self, info: TickInfo) -> str | None:
        """While tracking in double support, the one-leg support the person's support detector is
        about to confirm (its pending switch: the first sign of a lift), else None."""
        detector = getattr(self.retargeter, "detector", None)
        if info.mode != "track" or detector is None or detector.state != "double":
            return None
        if detector.pending_since is None or detector.pending_count < 1:  # no switch pending
            return None
        side = detector.pending_target
        if side not in ("left", "right"):
            return None
        return {"left": "right", "right": "left"}[side] if self.config.mirror else side

    def leg_targets(self, frame: TargetFrame) -> dict[str, FloatArray]:
        """The legs' targets (torso frame [m]): the robot's standing soles moved by the person's
        foot displacement from their own standing pose.

        The seed's rescaling (eq. 3.4-3.5) maps a person standing straight to straight robot
        legs, a singular posture that NAO does not stand in; legs are therefore retargeted
        relative to the stance (first double-support frame), as the swing foot's offset.
        """
        if self.stance is None:
            return {c: self.nominal_soles[c].copy() for c in LEG_CHAINS}
        return {c: self.nominal_soles[c] + (frame.points[c] - self.stance[c]) for c in LEG_CHAINS}

    def _swing_offset(self, frame: TargetFrame) -> FloatArray | None:
        """The swing sole's desired offset from its nominal place (balance's input), or None."""
        if frame.support == "double" or self.stance is None:
            return None
        swing = "LLeg" if frame.support == "right" else "RLeg"
        support = "RLeg" if swing == "LLeg" else "LLeg"
        moved = frame.points[swing] - self.stance[swing]
        return np.asarray(moved - (frame.points[support] - self.stance[support]))

    def sendable(self, previous: FloatArray, upcoming: Mapping[str, FloatArray] | None = None) -> FloatArray:
        """(J,) the command to send for :attr:`q` (J,) [rad], the command of this tick after
        ``previous`` (J,): ``q``, its arm joints led by the servos' lag
        (``q + lag (q - previous) / dt``: a position servo trailing a ramp by ``lag`` then follows
        ``q`` itself) and, on a robot whose servos' stiffness is known, offset by the torque their
        motion needs over it (:meth:`_torque_offset`; ``upcoming`` {arm chain: (n,) [rad]}: the
        arm's next command where it is known, the look-ahead plan's), made safe against the last
        command sent (joint and speed limits). Without a lag or a stiffness, ``q`` itself.

        The torque feed-forward, measured on the MuJoCo NAO (diagnostic runs, dq, the same plan,
        the arm's error at the measured joints against the plan's posture, max / RMS, mm):
        lr_punches' left arm 59 / 21.8 -> 51 / 15.6, its right 52 / 23.1 -> 33 / 13.1; on the
        ticks where the plan is slow, 30 / 8.9 -> 24 / 6.8 (gravity's sag). With the plan's
        torque limits counting gravity, the other joints' pull and the friction, 25 / 11.3 and
        31 / 8.7.

        Measured on the MuJoCo NAO (its servos trail by 23 ms; ``bench/real_motion.py``, arm error
        against the independent reference, dq, max / RMS, mm): mixamo_arm_swings 109 / 42 ->
        89 / 30, lr_punches 194 / 55 -> 181 / 46, cmu_131_01 83 / 12.3 -> 77 / 11.1; cmu_01_01
        38 / 10.2 -> 47 / 10.6. Leading the arms' goals instead (the tick aiming that much further
        along the target's path, as for a slow link) did less (111 / 31, 191 / 50, 76 / 11): the
        goal's velocity comes from 30 Hz frames, the command's from the tick's own steps. The
        ``wb`` solver's commands are not led: led, its MuJoCo NAO fell on cmu_131_03."""
        if self.arm_servo_lag_s == 0.0 and self.arm_servo_stiffness == 0.0:  # fixed for the run
            return self.q.copy()  # no lead, never a led command to follow
        led = self.q.copy()
        arms = self._arm_joints
        led[arms] += self.arm_servo_lag_s / self.config.dt * (self.q[arms] - previous[arms])
        if self.arm_servo_stiffness > 0.0:
            for chain in ARM_CHAINS:
                after = None if upcoming is None else upcoming.get(chain)
                led[self.slices[chain]] += self._torque_offset(chain, previous, after)
        self._sent = self.safety.clip(led, self._sent, count=False)
        return self._sent.copy()

    def _torque_offset(self, chain: str, previous: FloatArray, upcoming: FloatArray | None) -> FloatArray:
        """(n,) [rad] the arm's command offset that makes its servos give the torque its motion
        needs: :func:`naoteleop.kinematics.chain_torques` through ``previous`` (J,), :attr:`q` and
        ``upcoming`` (n,) (the next command expected; None: the same step again, no acceleration)
        [rad], within the joints' torque limits, over :attr:`arm_servo_stiffness`, at most
        :data:`MAX_TORQUE_OFFSET_RAD`."""
        idx = self.slices[chain]
        now = self.q[idx]
        after = 2.0 * now - previous[idx] if upcoming is None else upcoming
        tau = kinematics.chain_torques(chain, [previous[idx], now, after], self.config.dt)[0]
        tau = np.clip(tau, -self._arm_effort[chain], self._arm_effort[chain])
        offset = np.clip(tau / self.arm_servo_stiffness, -MAX_TORQUE_OFFSET_RAD, MAX_TORQUE_OFFSET_RAD)
        return np.asarray(np.where(np.isfinite(offset), offset, 0.0))

    def safe_command(self, desired: FloatArray) -> FloatArray:
        """``desired`` made safe against the previous command: NaN -> previous value, rate- and
        position-limited, HipYawPitch equal. Returns a new array."""
        return self.safety.clip(desired, self.q)

    @property
    def interventions(self) -> int:
        """Joint samples the safety layer had to change (NaN, limit, speed)."""
        return self.safety.interventions

    def ready_posture(self, frame: TargetFrame) -> FloatArray:
        """(J,) the posture to take before tracking starts: the arms solved for ``frame``'s
        targets (offline IK from the current command), the legs as they are."""
        q = self.q.copy()
        for chain in ARM_CHAINS:
            idx = self.slices[chain]
            raw = np.asarray(frame.points[chain], dtype=float)
            solved = ik.solve(chain, raw, q0=self.q[idx], method=self.ik_method)
            if solved.converged:
                q[idx] = solved.q
            else:  # out of reach: the closest point's posture (ArmReach's, as tracking will use)
                self.reach.q[chain] = self.q[idx].copy()
                _, q[idx] = self.reach.closest(chain, raw)
            self.reach_q[chain] = q[idx].copy()
            self.reach.q[chain] = q[idx].copy()
        return q

    def move_toward(self, goal: FloatArray, state: RobotState) -> tuple[FloatArray, TickInfo]:
        """One tick toward ``goal`` (J,) at the easing speed, the balance holding double support."""
        desired = self.eased_toward(goal)
        info = TickInfo(mode="ready", targets={}, support="double")
        if self.wholebody is not None:
            self._whole_body(self.wholebody, info, "double", None, None, None, posture=desired)
            return self.q.copy(), info
        self._balance(desired, info, state, self.measured_angles(state), "double", None)
        previous, self.q = self.q, self.safe_command(desired)
        return self.sendable(previous), info

    def eased_toward(self, goal: FloatArray) -> FloatArray:
        """(J,) the last command moved one tick toward ``goal`` on a smooth profile: each joint
        accelerates at most ``ease_accel_rad_s2`` up to ``ease_speed_rad_s`` and decelerates to
        arrive at rest. A joint whose command something else changed since the last easing tick
        starts again from rest. (A constant-speed ease starts and stops with a jolt: the MuJoCo NAO
        fell backwards at the end of every run when its legs eased to StandInit at 1 rad/s.)"""
        dt = self.config.dt
        accel = self.config.ease_accel_rad_s2
        error = goal - self.q
        previous = np.where(self.q == self._ease_last, self._ease_velocity, 0.0)
        # the fastest speed from which ticks decelerating by accel * dt still stop at the goal
        half = 0.5 * accel * dt
        stop_speed = np.sqrt(half * half + 2.0 * accel * np.abs(error)) - half
        wanted = np.sign(error) * np.minimum(self.config.ease_speed_rad_s, stop_speed)
        velocity = np.clip(wanted, previous - accel * dt, previous + accel * dt)
        step = velocity * dt
        step = np.where(np.abs(step) >= np.abs(error), error, step)  # never overshoot
        eased = np.asarray(self.q + step)
        self._ease_velocity = step / dt
        self._ease_last = eased.copy()
        return eased

    def ease_step(self) -> FloatArray:
        """One tick toward the safe posture (for stopping). With ``wb``, every tick is a QP step
        toward the eased posture: it first puts a lifted foot down and recentres the CoM, and it
        keeps the CoM over the feet while the legs ease (easing the joints straight to StandInit
        after a step made the MuJoCo NAO fall while stopping: left-leg-raise, a fall that no run
        counted before the stop phase was watched)."""
        wb = self.wholebody
        if wb is not None:
            info = TickInfo(mode="ease", targets={}, support="double")
            self._whole_body(wb, info, "double", None, None, None, posture=self.eased_toward(self.safe))
            return self.q.copy()
        previous, self.q = self.q, self.safe_command(self.eased_toward(self.safe))
        return self.sendable(previous)

    @property
    def stepped(self) -> bool:
        """A foot has left the floor in this run (with the balance or the ``wb`` solver)."""
        if self.wholebody is not None:
            return self._wb_stepped
        return self.balancer is not None and self.balancer.stepped

    def rocking(self) -> bool:
        """Whether the torso rocks enough (its tilt's deviation, last measured) that the tilt
        safety slows the arms (:func:`arm_speed_scale`). A clip's plan is then left for the
        solver's law toward the tick's target, slowed: the plan's posture, slowed, measured worse
        (MuJoCo, dq, arm max vs the reference: lr_punches 253 mm against 207, cmu_131_03 216
        against 180), and followed unslowed the MuJoCo NAO fell (mixamo_01_01_fast); both measured
        before the balance compensated the arms' fast motion and this safety became a backstop."""
        return arm_speed_scale(math.nan, self.tilt_deviation_rad()) < 1.0

    def tilt_deviation_rad(self) -> float:
        """The balance's torso tilt deviation from its reset [rad] (NaN: not measured, no balance,
        or the ``wb`` solver)."""
        return math.nan if self.balancer is None else float(self.balancer.tilt_deviation())

    @property
    def balance_phase(self) -> str | None:
        """The balance's phase (``"stand"``, ``"shift"``, ...), or None without a balance."""
        if self.wholebody is not None:
            return str(self.wholebody.phase)
        return None if self.balancer is None else str(self.balancer.phase)

    def at_safe_posture(self, tolerance_rad: float = 1e-3, legs: bool = True) -> bool:
        """The last command is within ``tolerance_rad`` of the safe posture (``legs=False``: the
        joints other than the legs')."""
        error = np.abs(self.q - self.safe)
        if not legs:
            error = error[self._upper_body]
        return bool(np.max(error) <= tolerance_rad)


NAN3 = np.full(3, np.nan)


CATCH_UP_ITERATIONS = 8


"""Iterations of :meth:`Controller.catch_up`'s search (projected Levenberg-Marquardt)."""


CATCH_UP_MIN_SCALE = 0.3


"""... and only while the capture-point safety lets the arms move at least this fraction of their
step (:func:`arm_speed_scale`): catching up whatever the slowing (its floor is 0.2) made the
MuJoCo NAO fall on mixamo_01_01_fast (at 6.3 s, while tracking); from 0.3 up it stood."""


MAX_LEAD_S = 0.5


"""At most this far ahead [s] the arm targets are aimed for a slow link's measured latency."""


MAX_SERVO_LEAD_S = 0.1


"""At most this far ahead [s] the arms' commands are led for a robot's servo lag
(:meth:`Controller.sendable`)."""


MAX_TORQUE_OFFSET_RAD = 0.3


"""At most this much [rad] an arm joint's command is offset for the torque its motion needs
(:meth:`Controller.sendable`)."""


REACH_PULL_GAP_M = 0.002


REACH_PULL_ERROR_M = 0.02


REACH_PULL_RAMP_M = 0.01


"""The arm's joint-space pull toward its closest point's posture (:meth:`Controller.arm_step`)
acts where the raw target is more than ``REACH_PULL_GAP_M`` out of reach (fully one ramp
further) and the solver's own error is below ``REACH_PULL_ERROR_M`` (fully one ramp below) [m]."""


REACH_PULL_APART_RAD = 0.4


"""... and its posture is within this [rad] (one joint) of the arm's (fully within half of it)."""


REACH_BASIN_COST_M = 0.015


"""The arm's target keeps the arm's basin (its posture family) unless another basin's point is
closer by more than this [m] (:class:`naoteleop.reach.ArmReach`'s ``max_posture_cost_m``; a
posture 1.5 rad or more from the arm's costs all of it, a nearer one proportionally less):
turning the arm over through 2.4 rad of ElbowYaw for a point 13 mm closer (NAO's right arm raised
sideways to its ShoulderRoll limit, synthetic:right-arm-raise) is worse than the 13 mm."""


PLANNED_BASIN_COST_M = 0.004
"""... and with a clip's plan, unless it is closer by more than this [m] (ArmReach's own default):
the plan moves the arm from one basin to the next within the speed limits, and a target held in
its basin 15 mm from the closest point kept the plan's arm there (mixamo_tpose_131_03's right arm
at 3.05-3.13 s, 5-15 mm from the independent reference; with this, within 5 mm)."""


REACH_FLIP_RAD = 0.3


"""A closest point's posture turning a joint more than this [rad] between two frames changed
basin: no joint velocity is fed forward from it."""


ARM_SLOW_MARGIN_M = (0.01, 0.03)


"""The capture-point safety slows the arms (``"capture"`` balance): full speed while the capture
point is more than 30 mm inside the support polygon, linearly slower to 20 % at 10 mm (arms
swung at human speed rocked the MuJoCo NAO over its toes while the static CoM margin was still
positive). Only the part of the arms' step that moves the CoM toward the nearest edge is slowed
(:meth:`Controller.slow_arms_toward`): slowing the whole step held a bent arm 91 mm behind its
reference in CMU 131_03's hop (kinematic, dq), against 66 mm."""


ARM_SLOW_TILT_RAD = (0.085, 0.14)


"""... and full speed while the torso's tilt is within 4.9 degrees of the balance's reset one,
linearly slower to 20 % at 8 degrees: a backstop for the robot rocking over its toes or heels.
What rocked the MuJoCo NAO was the arms' reaction (CMU 01_01's jumps at 2x speed, punches): the
balance now moves the torso against the arms' fast motion (``Balancer(momentum_gain)``), and the
torso's tilt stays within 4.7 degrees on the tuning clips with the arms at full speed (diagnostic
runs, dq; most of it the leg servos' give on one foot). This slowing was tuned before that
compensation existed (1.1 to 2.9 degrees; from 0.6 degrees the demo's slow arm raise missed its
1 cm): slowing there, the arms then lagged up to 200 mm behind the reference on the clips the
compensation keeps standing (cmu_131_03 214 mm, 31 without the slowing). While the torso rocks,
the arms' whole step is slowed, by the smaller of the two factors: slowing only its CoM motion
along the lean, as for the capture point, let the MuJoCo NAO fall on 4 of 16 corpus clips (dq,
before the compensation)."""


def arm_speed_scale(capture_margin_m: float, tilt_deviation_rad: float = 0.0) -> float:
    """The factor (0.2 .. 1) on the arms' step for a capture-point margin [m] and a torso tilt
    deviation [rad] (NaN: no limit from it)."""
    scale = 1.0
    if math.isfinite(capture_margin_m):
        low, high = ARM_SLOW_MARGIN_M
        scale = min(scale, 0.2 + 0.8 * (capture_margin_m - low) / (high - low))
    if math.isfinite(tilt_deviation_rad):
        small, large = ARM_SLOW_TILT_RAD
        scale = min(scale, 1.0 - 0.8 * (tilt_deviation_rad - small) / (large - small))
    return min(max(scale, 0.2), 1.0)
