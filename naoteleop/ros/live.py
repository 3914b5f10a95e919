"""The two nodes' logic without ROS: openni tf samples in, a live controller loop out.

Nothing here imports rospy; :mod:`naoteleop.ros.nodes` wraps these classes in ROS 1 nodes, and a
ROS 2 node would wrap the same ones.

``kinect_to_nao_publisher`` side
    :func:`parse_openni_child` reads openni_tracker's frame names (``head_1``, ``/left_hand_2``);
    :class:`SkeletonAssembler` groups the per-joint tf samples into one skeleton frame per user
    (openni_tracker sends one transform per joint, each with its own stamp) and picks the user to
    follow; :class:`OpenniRetargeting` runs the same :class:`~naoteleop.retarget.Retargeter` as
    ``naoteleop run`` on the followed user's frames.

``nao_controller`` side
    :class:`TargetGrouper` puts the four target topics back together by stamp; :class:`TickClock`
    says when to tick; :class:`LiveDriver` runs the same :class:`~naoteleop.controller.Controller`
    tick as ``naoteleop run`` against any backend, with the same ready phase, hold, ease and safe
    stop.

Positions in the fixed frame (``openni_depth_frame``: x away from the camera, y to its left, z up,
metres) go into the retargeting as they are: the retargeting uses only body-relative geometry
(the torso frame of each skeleton frame, and heights along z), so turning the person to face +x
first, as the bag reader does, changes nothing but rounding.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from naoteleop import balance, ik, kinematics, nao
from naoteleop.controller import (
    ARM_CHAINS,
    JOINT_NAMES,
    Controller,
    ControllerConfig,
    RunOptions,
    TickInfo,
    stop_safely,
)
from naoteleop.errors import InvalidInputError
from naoteleop.nao import FloatArray
from naoteleop.retarget import Retargeter, TargetFrame
from naoteleop.robots.base import Robot, RobotState
from naoteleop.skeleton import OPENNI_JOINTS, SkeletonFrame
from naoteleop.sources.openni_tf import _CHILD, OPENNI_PARENT

FIXED_FRAME = OPENNI_PARENT
"""openni_tracker's parent frame of the skeleton (the default fixed frame)."""


def parse_openni_child(child_frame_id: str) -> tuple[str, str] | None:
    """(joint, user) of an openni_tracker frame name (``"head_1"`` -> ``("head", "1")``; no suffix
    -> user ``""``), or None for a frame that is not a skeleton joint."""
    m = _CHILD.match(child_frame_id)  # the bag reader's pattern: one definition of the names
    if m is None:
        return None
    return m.group("joint"), m.group("user") or ""


@dataclass(frozen=True)
class StampedSkeleton:
    """One user's skeleton frame: ``stamp_ns`` (its first transform's stamp, ns since the epoch),
    ``frame`` (time = seconds since the followed user's first frame), ``new_person`` (the user
    followed changed or the stream restarted: the retargeting starts again)."""

    stamp_ns: int
    user: str
    frame: SkeletonFrame
    new_person: bool


class SkeletonAssembler:
    """Groups openni tf samples into skeleton frames and chooses the user to follow.

    A user's frame closes when all 15 joints arrived, or (partial: the missing joints are not
    tracked) when one of its joints arrives again. The user followed is ``user`` if given, else
    the first one whose frame is complete (all 15 joints: fully tracked); it is released when it
    has sent no frame for ``lost_after_s`` (stamp time of the other users' samples) or when its
    stamps jump back by more than a second (a replay started again). Another user never takes over
    while the followed one is being tracked.

    Args:
        user: follow this user (``"1"``; ``""`` for frames without a suffix), or None (automatic).
        lost_after_s: release the followed user after this long without its frames [s].
    """

    def __init__(self, user: str | None = None, lost_after_s: float = 1.0) -> None:
        if not (math.isfinite(lost_after_s) and lost_after_s > 0):
            raise InvalidInputError(f"lost_after_s must be > 0, got {lost_after_s}")
        self.fixed_user = None if user is None else str(user)
        self.lost_after_ns = int(lost_after_s * 1e9)
        self.followed: str | None = self.fixed_user
        self.pending: dict[str, dict[str, tuple[float, float, float]]] = {}
        self.first_ns: dict[str, int] = {}
        self.t0_ns: int | None = None  # the followed user's first frame stamp
        self.last_ns: int | None = None  # the followed user's last frame stamp
        self.new_person = True

    def add(self, stamp_ns: int, joint: str, user: str, xyz: Sequence[float]) -> list[StampedSkeleton]:
        """Take one joint sample (position [m] in the fixed frame); return the frames it closes
        for the followed user (zero or one)."""
        out: list[StampedSkeleton] = []
        current = self.pending.setdefault(user, {})
        if joint in current:
            out += self._close(user)
            current = self.pending.setdefault(user, {})
        if not current:
            self.first_ns[user] = int(stamp_ns)
        current[joint] = (float(xyz[0]), float(xyz[1]), float(xyz[2]))
        if len(current) == len(OPENNI_JOINTS):
            out += self._close(user)
        if (
            self.fixed_user is None
            and self.followed is not None
            and self.last_ns is not None
            and stamp_ns - self.last_ns > self.lost_after_ns
        ):
            self._release()
        return out

    def _release(self) -> None:
        self.followed = self.fixed_user
        self.t0_ns = self.last_ns = None
        self.new_person = True

    def _close(self, user: str) -> list[StampedSkeleton]:
        joints = self.pending.pop(user, {})
        stamp = self.first_ns.pop(user, 0)
        if self.followed is None and len(joints) == len(OPENNI_JOINTS):
            self.followed = user
        if user != self.followed or not joints:
            return []
        if self.last_ns is not None and stamp < self.last_ns - 1_000_000_000:
            self._release()  # the stream went back in time: a replay restarted
            self.followed = user
        if self.last_ns is not None and stamp <= self.last_ns:
            return []  # out of order or repeated: drop
        if self.t0_ns is None:
            self.t0_ns = stamp
        self.last_ns = stamp
        positions = {name: np.array(p) for name, p in joints.items()}
        frame = SkeletonFrame((stamp - self.t0_ns) * 1e-9, positions)
        new, self.new_person = self.new_person, False
        return [StampedSkeleton(stamp, user, frame, new)]


@dataclass(frozen=True)
class StampedTargets:
    """The kinect node's output for one skeleton frame: the targets (torso frame [m]) and the
    support polygon of the requested support with the soles at their targets, (k, 3) torso frame."""

    stamp_ns: int
    user: str
    targets: TargetFrame
    polygon_in_torso: FloatArray


def support_polygon_in_torso(support: str, sole_targets: Mapping[str, FloatArray]) -> FloatArray:
    """(k, 3) the support polygon (counter-clockwise hull of the supporting soles' contact points)
    of ``support`` with flat soles at ``sole_targets`` {"LLeg", "RLeg": (3,) torso frame [m]}; z is
    the supporting soles' mean height."""
    sides = ("left", "right") if support == "double" else (balance.check_support(support),)
    points = np.vstack(
        [balance.contact_points_in_torso(s, _translation(sole_targets[_LEG[s]])) for s in sides]
    )
    hull = balance.convex_hull(points[:, :2])
    z = float(np.mean([sole_targets[_LEG[s]][2] for s in sides]))
    return np.column_stack([hull, np.full(len(hull), z)])


_LEG = {"left": "LLeg", "right": "RLeg"}


def _translation(p: FloatArray) -> FloatArray:
    T = np.eye(4)
    T[:3, 3] = p
    return T


class OpenniRetargeting:
    """``kinect_to_nao_publisher``'s logic: openni tf samples -> the followed user's targets.

    Args:
        user, lost_after_s: see :class:`SkeletonAssembler`.
        mirror: the retargeting's mirror mode.
    """

    def __init__(self, user: str | None = None, mirror: bool = False, lost_after_s: float = 1.0) -> None:
        self.assembler = SkeletonAssembler(user, lost_after_s)
        self.retargeter = Retargeter(mirror=mirror)

    def add(self, stamp_ns: int, child_frame_id: str, xyz: Sequence[float]) -> list[StampedTargets]:
        """One transform of ``child_frame_id`` (position [m] in the fixed frame); returns the
        targets of the frames it closes (none for a frame that is not an openni joint)."""
        parsed = parse_openni_child(child_frame_id)
        if parsed is None:
            return []
        out = []
        for skel in self.assembler.add(stamp_ns, parsed[0], parsed[1], xyz):
            if skel.new_person:
                self.retargeter.reset()
            frame = self.retargeter.update(skel.frame)
            polygon = support_polygon_in_torso(frame.support, frame.points)
            out.append(StampedTargets(skel.stamp_ns, skel.user, frame, polygon))
        return out


# --- nao_controller side ---------------------------------------------------------------------


class TargetGrouper:
    """Puts the four target topics (one point per chain, all stamped with their skeleton frame's
    stamp) back together.

    A stamp's group closes when its four chains arrived, or, with the chains that arrived (the
    others were not tracked in that frame), when a point with a newer stamp arrives. A group older
    than the last one closed is dropped, unless the stamps went back by more than a second (a
    replay started again: the grouping starts again).
    """

    def __init__(self) -> None:
        self.open: dict[int, dict[str, FloatArray]] = {}
        self.last_closed: int | None = None

    def add(
        self, stamp_ns: int, chain: str, point: Sequence[float]
    ) -> list[tuple[int, dict[str, FloatArray]]]:
        """Take one chain's target (3,) [m]; return the groups it closes, oldest first."""
        if chain not in nao.CHAINS:
            raise InvalidInputError(f"unknown target chain {chain!r}; valid: {', '.join(nao.CHAINS)}")
        p = np.array(point, dtype=float).reshape(3)
        if not np.all(np.isfinite(p)):
            return []  # never let a non-finite target in
        if self.last_closed is not None and stamp_ns <= self.last_closed:
            if stamp_ns >= self.last_closed - 1_000_000_000:
                return []
            self.open, self.last_closed = {}, None
        self.open.setdefault(int(stamp_ns), {})[chain] = p
        closed = []
        for stamp in sorted(self.open):
            group = self.open[stamp]
            if len(group) == len(nao.CHAINS) or stamp < stamp_ns:
                closed.append((stamp, self.open.pop(stamp)))
                self.last_closed = stamp
        return closed


def target_frame(
    time_s: float, points: Mapping[str, FloatArray], support: str, previous: Mapping[str, FloatArray]
) -> TargetFrame:
    """A :class:`TargetFrame` from received targets: chains missing from ``points`` are not valid
    this frame and take their ``previous`` point (else the chain's rest target)."""
    from naoteleop.retarget import rest_target

    full = {c: np.asarray(points.get(c, previous.get(c, rest_target(c))), dtype=float) for c in nao.CHAINS}
    left_minus_right = full["LLeg"] - full["RLeg"]
    offset = -left_minus_right if support == "left" else left_minus_right
    valid = {c: c in points for c in nao.CHAINS}
    return TargetFrame(float(time_s), full, support, all(valid.values()), 0, offset, valid)


class TickClock:
    """When the controller ticks: a 100 Hz clock (period ``dt``) phase-locked to the frames.

    Two ticks are never closer than ``dt`` (so the controller's per-tick speed limits hold in wall
    time). A fresh frame is ticked on as soon as that allows; a clock tick that would fall less
    than ``dt`` before the next expected frame waits for that frame instead (at most half a period
    past its expected time), so that frames at 30 Hz are not held back by up to a tick.
    """

    def __init__(self, dt: float) -> None:
        self.dt = float(dt)
        self.last_tick: float | None = None
        self.last_arrival: float | None = None
        self.frame_period: float | None = None

    def arrived(self, t: float) -> None:
        """A fresh frame arrived at ``t`` [s]."""
        if self.last_arrival is not None:
            gap = t - self.last_arrival
            if 0.0 < gap < 0.25:
                self.frame_period = gap if self.frame_period is None else 0.8 * self.frame_period + 0.2 * gap
        self.last_arrival = t

    def due(self, fresh: bool) -> float:
        """The time of the next tick [s] (``fresh``: a frame is waiting)."""
        if self.last_tick is None:
            return -math.inf
        due = self.last_tick + self.dt
        if fresh or self.last_arrival is None or self.frame_period is None:
            return due
        expected = self.last_arrival + self.frame_period
        while expected < due - 0.5 * self.frame_period:
            expected += self.frame_period
        if due < expected < due + self.dt:
            return expected + 0.5 * min(self.frame_period, self.dt)
        return due

    def ticked(self, t: float) -> None:
        self.last_tick = t


@dataclass
class LiveStep:
    """One tick of :class:`LiveDriver`: the command (J,) [rad] in :data:`JOINT_NAMES` order, what
    the tick decided, the stamp [ns] of the frame first used by this tick (None if no new frame)
    and the robot's state read after it."""

    command: FloatArray
    info: TickInfo
    mode: str  # "wait" (no frame yet), "ready", "track", "hold", "ease"
    source_stamp_ns: int | None
    state: RobotState


class LiveDriver:
    """The controller loop of ``naoteleop run`` fed by live frames, one tick per :meth:`step`.

    :meth:`start` wakes the robot and reads the posture the controller starts from. Before the
    first frame the robot holds that posture; on the first frame it moves its arms (easing speed,
    at most ``ready_s``) to that frame's arm posture, the balance holding the legs, then tracks;
    the controller's own safety does the rest (hold after a missed frame, ease to StandInit after
    ``loss_timeout_s`` without one).
    :meth:`stop` lands a lifted foot, eases to StandInit and closes the backend (a NAO rests).

    Args:
        robot: the backend (not yet woken).
        config: the controller options (``rate_hz`` is the tick rate).
        ready_s: at most this long to take the first frame's posture [s].
    """

    def __init__(self, robot: Robot, config: ControllerConfig, ready_s: float = 4.0) -> None:
        self.robot = robot
        self.config = config
        self.ready_s = float(ready_s)
        self.controller: Controller | None = None
        self.state: RobotState | None = None
        self.ready_goal: FloatArray | None = None
        self.ready_until = math.inf
        self.tracking = False
        self.latest: tuple[float, TargetFrame, int] | None = None  # (arrival [s], frame, stamp [ns])
        self.observed: tuple[float, TargetFrame, int] | None = None

    def start(self) -> RobotState:
        self.robot.wake_up()
        self.state = self.robot.read()
        self.controller = Controller(
            self.config,
            self.state.angles,
            has_imu=self.robot.has_imu,
            arm_servo_lag_s=self.robot.arm_servo_lag_s,
            arm_servo_stiffness=self.robot.arm_servo_stiffness,
        )
        return self.state

    def step(
        self,
        t: float,
        fresh: tuple[float, TargetFrame, int] | None = None,
        on_command: Callable[[FloatArray, str, int | None], None] | None = None,
    ) -> LiveStep:
        """One tick at driver time ``t`` [s]: decide, call ``on_command(command, mode, stamp)``
        (publish it), command the robot and let one tick pass.

        ``fresh``: (arrival time [s], frame, stamp [ns]) of a frame that arrived since the last
        tick (the freshest one; older ones are dropped), or None."""
        ctl, state = self.controller, self.state
        if ctl is None or state is None:
            raise InvalidInputError("LiveDriver.step before start()")
        if fresh is not None:
            self.latest = fresh
        if not self.tracking and self.latest is not None and self.ready_goal is None:
            self.ready_goal = self._ready_goal(ctl, self.latest[1])
            self.ready_until = t + self.ready_s
        if not self.tracking and self.ready_goal is not None:
            arms = np.concatenate([ctl.slices[c] for c in ARM_CHAINS])
            if t < self.ready_until and np.max(np.abs(ctl.q[arms] - self.ready_goal[arms])) >= 1e-3:
                command, info = ctl.move_toward(self.ready_goal, state)
                return self._send(command, info, "ready", None, on_command)
            self.tracking = True
        if not self.tracking:
            command, info = ctl.move_toward(ctl.q, state)  # no frame yet: hold, balance on
            return self._send(command, info, "wait", None, on_command)
        stamp = None
        if self.latest is not None and self.latest is not self.observed:
            arrival, frame, stamp = self.latest
            ctl.observe(arrival, frame)
            self.observed = self.latest
        command, info = ctl.tick(t, state)
        return self._send(command, info, info.mode, stamp, on_command)

    @staticmethod
    def _ready_goal(ctl: Controller, frame: TargetFrame) -> FloatArray:
        """(J,) the arms solved for ``frame``'s targets from the current command, the legs as they
        are. Like :meth:`Controller.ready_posture` but from one start only, and with WristYaw held
        (it moves the hand by at most 12 mm): its restarts can land on a far posture (ElbowYaw
        flipped by 2.8 rad for arms hanging straight down, 3 s of easing) and a free WristYaw
        wanders by 1.6 rad, time that a live run would spend not tracking (here 0.9 s)."""
        q = ctl.q.copy()
        for chain in ARM_CHAINS:
            idx = ctl.slices[chain]
            wrist = {nao.joint_names(chain)[-1]: float(ctl.q[idx][-1])}
            result = ik.solve(
                chain, frame.points[chain], q0=ctl.q[idx], method=ctl.ik_method, restarts=0, fixed=wrist
            )
            q[idx] = result.q
            ctl.reach_q[chain] = result.q.copy()
        return q

    def _send(
        self,
        command: FloatArray,
        info: TickInfo,
        mode: str,
        stamp: int | None,
        on_command: Callable[[FloatArray, str, int | None], None] | None,
    ) -> LiveStep:
        if on_command is not None:
            on_command(command, mode, stamp)
        self.robot.command(dict(zip(JOINT_NAMES, command.tolist(), strict=True)))
        # a simulator steps one tick; a real robot's clock is the caller's (no wait here)
        self.robot.advance(self.config.dt if self.robot.simulated else 0.0)
        self.state = self.robot.read()
        return LiveStep(command, info, mode, stamp, self.state)

    def measured_angles(self) -> dict[str, float]:
        """The last state's joint angles {joint: rad} (the last command where a reading is missing)."""
        if self.controller is None or self.state is None:
            raise InvalidInputError("LiveDriver.measured_angles before start()")
        return self.controller.measured_angles(self.state)

    def stop(self, stop_ease_s: float = 6.0) -> None:
        """Land a lifted foot, ease to StandInit (in real time, bounded by ``stop_ease_s`` each)
        and close the backend; safe to call before :meth:`start` (it only closes)."""
        if self.controller is None or self.state is None:
            self.robot.close()
            return
        stop_safely(self.robot, self.controller, RunOptions(stop_ease_s=stop_ease_s), True, self.state)


# --- What the controller node shows --------------------------------------------------------------

ROBOT_FRAMES: dict[str, str] = {"LArm": "l_gripper", "RArm": "r_gripper", "LLeg": "l_sole", "RLeg": "r_sole"}
"""The tf children the controller node publishes under ``torso`` (qibullet's URDF frame names)."""


def robot_frames(angles: Mapping[str, float]) -> dict[str, FloatArray]:
    """{frame name: (4, 4) pose in the torso frame} of the grippers and soles, by FK of ``angles``
    {joint: rad} (missing joints = 0)."""
    out = {}
    for chain, frame in ROBOT_FRAMES.items():
        q = np.array([float(angles.get(n, 0.0)) for n in nao.joint_names(chain)])
        out[frame] = kinematics.fk_matrix(chain, q)
    return out
