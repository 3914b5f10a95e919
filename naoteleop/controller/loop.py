"""The run loop: :func:`run` (getting ready, the ticks, the safe stop), :func:`drive`, :class:`Pacer`,
:class:`RunOptions`."""

from __future__ import annotations

import itertools
import math
import time
from collections.abc import Callable, Iterable, Iterator, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from naoteleop import kinematics, nao, safety
from naoteleop.balance.lifts import LiftMeter
from naoteleop.controller import lookahead
from naoteleop.controller.config import (
    ARM_CHAINS,
    JOINT_NAMES,
    ROBOT_SOLVER,
    SAFE_POSTURE,
    ControllerConfig,
    TickInfo,
)
from naoteleop.controller.tick import NAN3, Controller
from naoteleop.controller.watch import (
    FallWatch,
    _ErrorStats,
    _foot_clearance,
    _lift_metrics,
    _watch_lifts,
    continuous_start,
)
from naoteleop.errors import BackendError, InvalidInputError
from naoteleop.nao import FloatArray
from naoteleop.robots.base import Robot, RobotState
from naoteleop.runlog import RunLog, RunLogWriter
from naoteleop.skeleton import Motion, SkeletonFrame


@dataclass
class RunOptions:
    """How :func:`run` drives a backend.

    Attributes:
        realtime: keep to the wall clock (always true for a robot that is not simulated).
        tail_s: keep running this long after the last frame (the robot settles) [s].
        ready_s: at most this long to take the first frame's posture before the clip starts
            (not logged) [s].
        stop_ease_s: at most this long easing to the safe posture at the end [s].
        progress: a callback (done, total) called about 10 times a second, or None.
        recorder: a :class:`naoteleop.record.BagRecorder` or None.
        log_dir: stream every tick's columns there (:class:`naoteleop.runlog.RunLogWriter`: one
            ``.npy`` per column), or None (running statistics and the decimated copy only).
        on_tick: called after each tick with a :class:`TickEvent` (on the control thread: it must
            return at once and copy what it keeps; :mod:`naoteleop.view` takes a snapshot at a
            capped rate), or None.
    """

    realtime: bool = False
    tail_s: float = 0.5
    ready_s: float = 4.0
    stop_ease_s: float = 6.0
    progress: Callable[[int, int], None] | None = None
    recorder: Any = None
    on_tick: Callable[[TickEvent], None] | None = None
    log_dir: Path | str | None = None


@dataclass(frozen=True, slots=True)
class TickEvent:
    """One tick as :attr:`RunOptions.on_tick` sees it: references, not copies (read, do not keep).

    Attributes:
        t: run time [s]; tick_us: the tick's compute time [us].
        controller, info, state: the controller, what the tick decided, the state read after it.
        measured: (J,) measured angles, :data:`JOINT_NAMES` order [rad].
        motion, frame_index: the clip and the index of the freshest frame not later than ``t``;
            for a live :class:`FrameFeed`, None and the feed's sequence number.
        skeleton: the freshest skeleton frame taken (a live feed's; None for a clip: see motion).
    """

    t: float
    tick_us: float
    controller: Controller
    info: TickInfo
    state: RobotState
    measured: FloatArray
    motion: Motion | None
    frame_index: int
    skeleton: SkeletonFrame | None = None


MEASURED_LIMIT_TOLERANCE_RAD = safety.MEASURED_LIMIT_TOLERANCE_RAD

LOOK_AHEAD_SOLVERS = ("dq", "matrix")
"""The solvers whose arms follow a clip's look-ahead plan (:mod:`.lookahead`)."""


class FrameFeed(Protocol):
    """A live skeleton source for :func:`run` (a camera, ...): frames arrive on their own clock,
    and each tick takes the freshest one (the run keeps to the wall clock).

    Attributes:
        source: what it reads (``"camera:0"``, a file), for the run's metadata.
    """

    source: str

    def start(self) -> None:
        """Open the device and start producing frames (raises a NaoTeleopError if it cannot)."""

    def latest(self) -> tuple[int, SkeletonFrame] | None:
        """The freshest frame and its sequence number (increasing by one per frame produced), or
        None before the first one. Frame times [s] count from the feed's start."""

    def finished(self) -> bool:
        """True once no frame will come any more (end of a video, a closed device)."""

    def stop(self) -> None:
        """Stop producing frames and release the device (idempotent)."""

    def stats(self) -> dict[str, Any]:
        """Counts for the run's metadata (images captured, dropped, ...)."""


def run(
    motion: Motion | FrameFeed, robot: Robot, config: ControllerConfig, options: RunOptions | None = None
) -> RunLog:
    """Teleoperate ``robot`` with ``motion`` and return the per-tick log (metrics not yet set).

    The frames of a :class:`Motion` are fed at their timestamps relative to the first one; each tick
    takes the freshest frame not later than its time. A :class:`FrameFeed` runs on the wall clock
    until it is finished (plus ``tail_s``) or Ctrl-C (which ends a live run as the end of a clip
    does: safely, with a log); each tick takes its freshest frame. Frames
    that no tick took count as ``dropped_frames``. A backend error stops the run safely and is
    re-raised.
    """
    opts = options or RunOptions()
    if isinstance(motion, Motion):
        if len(motion) == 0:
            raise InvalidInputError(f"{motion.source or 'the motion'}: no frames to run")
        return _run(motion, None, robot, config, opts)
    motion.start()
    try:
        return _run(None, motion, robot, config, opts)
    finally:
        motion.stop()


def plans_arms(motion: Motion | FrameFeed | None, config: ControllerConfig) -> bool:
    """Whether :func:`run` plans the arms of ``motion`` ahead (:mod:`.lookahead`): a clip (not a
    live feed), ``config.look_ahead`` on, a solver of :data:`LOOK_AHEAD_SOLVERS`."""
    return isinstance(motion, Motion) and config.look_ahead and config.solver in LOOK_AHEAD_SOLVERS


def _run(
    motion: Motion | None, feed: FrameFeed | None, robot: Robot, config: ControllerConfig, opts: RunOptions
) -> RunLog:
    realtime = opts.realtime or not robot.simulated or feed is not None
    robot_ik = config.solver == ROBOT_SOLVER
    if robot_ik and not callable(getattr(robot, "set_positions", None)):
        robot.close()
        raise InvalidInputError(
            f"solver {ROBOT_SOLVER!r} needs a robot with its own Cartesian control (--backend naoqi), "
            f"not {robot.name!r}"
        )
    dt = config.dt
    skipped = 0
    if motion is not None:
        skipped = continuous_start(motion)
        motion = motion[skipped:]  # the ready phase reaches the first frame of the continuous motion
        times = np.asarray(motion.times, dtype=float) - float(motion.times[0])
        n_ticks = math.floor((times[-1] + opts.tail_s) / dt) + 1
    else:
        times, n_ticks = np.zeros(0), 0
    seq = -1  # the feed's last frame taken
    taken_frame: SkeletonFrame | None = None
    end_tick: int | None = None  # the feed's last tick (finished + tail)
    controller: Controller | None = None
    stop_error: BackendError | None = None
    writer = RunLogWriter(JOINT_NAMES, nao.CHAINS, opts.log_dir)
    counter = safety.ViolationCounter(JOINT_NAMES, dt)
    imitation = _ErrorStats()
    max_clearance = 0.0
    pacer = Pacer(realtime, dt)
    stats = {"dropped_frames": 0, "lost_ticks": 0, "eased_ticks": 0}
    watch = FallWatch()
    lifts = LiftMeter()
    limited_ticks = 0
    clip_ticks = 0  # ticks within the clip's span (tracked_fraction counts these only)
    lost_in_clip = 0
    next_frame = 0
    last_progress = 0.0
    wall0 = time.perf_counter()
    # planned before the robot wakes (a few seconds for a long clip: a real robot would stand
    # waiting), from the safe posture: the ready phase takes the first frame's posture anyway
    arm_plan = None
    plan_s = 0.0  # [s] spent planning
    try:
        if motion is not None and plans_arms(motion, config):  # a failure: the finally closes
            started = time.perf_counter()
            arm_plan = lookahead.plan_arms(
                motion, config, SAFE_POSTURE, n_ticks, torque_limited=robot.can_fall,
                joint_damping=robot.arm_joint_damping,
            )  # fmt: skip
            plan_s = time.perf_counter() - started
        robot.wake_up()  # first: the controller starts from the woken posture, read after it
        state = robot.read()
        controller = Controller(
            config, state.angles, has_imu=robot.has_imu, arm_servo_lag_s=robot.arm_servo_lag_s,
            arm_servo_stiffness=robot.arm_servo_stiffness,
        )  # fmt: skip
        controller.arm_plan = arm_plan
        if arm_plan is not None:
            controller.plan_basins()
        state = _get_ready(
            robot, controller, _first_frames(motion, feed, opts.ready_s), opts, pacer, state, watch
        )
        wall0 = time.perf_counter()
        pacer.restart()
        for k in itertools.count():
            if motion is not None and k >= n_ticks:
                break
            if watch.fell and robot.simulated:  # fell while getting ready: nothing to track
                break
            t = k * dt
            t0 = time.perf_counter_ns()
            fresh: SkeletonFrame | None = None
            if motion is not None:  # the freshest frame not later than t; older ones are dropped
                last = int(np.searchsorted(times, t + 1e-9, side="right")) - 1
                if last >= next_frame:
                    stats["dropped_frames"] += last - next_frame
                    fresh = motion.frame(last)
                    next_frame = last + 1
            elif feed is not None:
                try:
                    taken = feed.latest()
                except KeyboardInterrupt:
                    break  # Ctrl-C ends a live run like the end of a clip
                if taken is not None and taken[0] > seq:
                    stats["dropped_frames"] += taken[0] - seq - 1 if seq >= 0 else 0
                    seq, fresh = taken
                    taken_frame = fresh
                if end_tick is None and feed.finished():
                    end_tick = k + int(opts.tail_s / dt)
                if end_tick is not None and k >= end_tick:
                    break
            if fresh is not None:
                controller.observe(t, controller.retargeter.update(fresh))
            command, info = controller.tick(t, state)
            tick_us = (time.perf_counter_ns() - t0) / 1e3
            angles = dict(zip(JOINT_NAMES, command.tolist(), strict=True))
            if robot_ik and info.mode != "ease" and info.targets:  # the arms: ALMotion.setPositions
                for chain in ARM_CHAINS:
                    for name in nao.joint_names(chain):
                        del angles[name]
                robot.set_positions({c: info.targets[c] for c in ARM_CHAINS})  # type: ignore[attr-defined]
            try:
                state = drive(robot, angles, pacer)
            except KeyboardInterrupt:
                if feed is None:
                    raise
                break  # Ctrl-C (mostly lands in the wait) ends a live run like the end of a clip
            stats["lost_ticks"] += info.mode != "track"
            stats["eased_ticks"] += info.mode == "ease"
            if len(times) == 0 or t <= times[-1] + 1e-9:  # a live feed: every tick
                clip_ticks += 1
                lost_in_clip += info.mode != "track"
            watch.check(state, t, "track")
            readings = controller.measured_angles(state)
            measured = np.array([readings[n] for n in JOINT_NAMES])
            counter.add(command[None], measured[None])
            max_clearance = max(max_clearance, _foot_clearance(state, readings, info.support))
            limited_ticks += _watch_lifts(lifts, t, controller, info, readings, fresh)
            tracking = info.mode == "track"
            body = kinematics.body_fk(readings)
            reached = {chain: body.effector(chain)[:3, 3] for chain in nao.CHAINS}
            # errors count only while tracking: a held or eased posture has no target
            targets = {c: info.targets[c] if tracking and c in info.targets else NAN3 for c in nao.CHAINS}
            if tracking:
                for chain in ARM_CHAINS:
                    raw = controller.raw_points.get(chain)
                    if raw is not None:
                        imitation.add(chain, float(np.linalg.norm(reached[chain] - raw)))
            writer.add(
                t, command, measured, info.support, info.com_xy, info.polygon, info.com_margin_m,
                state.tilt_deg, tick_us, targets, reached,
            )  # fmt: skip
            if opts.on_tick is not None:
                index, latest = (last, None) if motion is not None else (seq, taken_frame)
                opts.on_tick(TickEvent(t, tick_us, controller, info, state, measured, motion, index, latest))
            if opts.recorder is not None:
                _record_tick(opts.recorder, t, motion, fresh, info, command, measured)
            if (
                opts.progress is not None
                and motion is not None
                and (time.perf_counter() - last_progress > 0.1 or k == n_ticks - 1)
            ):  # a live feed has no end to show progress toward
                last_progress = time.perf_counter()
                opts.progress(k + 1, n_ticks)
            if watch.fell and robot.simulated:
                break
    finally:
        if controller is None:  # failed while waking up: nothing was commanded
            robot.close()
        else:
            watch.t = (n_ticks if motion is not None else 0) * dt
            stop_error = stop_safely(robot, controller, opts, pacer, state, watch)
        log = writer.finish()
    if stop_error is not None:  # the run went well, the link was lost while stopping: say it
        raise stop_error
    gain, damping = config.gains
    legs = None if controller is None else controller.balancer
    counts = counter.result()
    if feed is not None:
        stats.update(feed.stats())
    log.meta = {
        "source": motion.source if motion is not None else feed.source if feed is not None else "",
        "backend": robot.name,
        "solver": config.solver,
        "gain": gain,  # the arms' (the wb QP's hand gain); the legs' own below
        "damping": damping,
        # the legs' IK gains: the balance's own (None: no per-limb balance, e.g. wb)
        "leg_gain": None if legs is None else legs.gain,
        "leg_damping": None if legs is None else legs.damping,
        "preset": config.preset,
        "rate_hz": config.rate_hz,
        "feed_forward": config.feed_forward,
        "look_ahead": arm_plan is not None,  # the arms followed a plan of the whole clip
        "look_ahead_s": plan_s,
        "realtime": realtime,
        "wall_s": time.perf_counter() - wall0,
        **stats,
        **watch.metrics(),
        "limit_violations": counts.limit,
        "velocity_violations": counts.velocity,
        "max_foot_clearance_m": max_clearance,
        "safety_interventions": controller.interventions if controller is not None else 0,
        "tracked_fraction": 1.0 - lost_in_clip / max(clip_ticks, 1),
        "imitation_error": imitation.summary(),
        "skipped_leading_frames": skipped,
        "dt": dt,
        **_lift_metrics(lifts, controller, limited_ticks * dt),
    }
    return log


def _first_frames(motion: Motion | None, feed: FrameFeed | None, wait_s: float) -> Iterator[SkeletonFrame]:
    """The frames :func:`_get_ready` may take the start posture from: a motion's first 30; a
    feed's frames as they come, for at most ``wait_s`` [s] (a person may not be in view yet)."""
    if motion is not None:
        yield from (motion.frame(i) for i in range(min(len(motion), 30)))
        return
    if feed is None:
        return
    seq, deadline = -1, time.perf_counter() + wait_s
    while time.perf_counter() < deadline and not feed.finished():
        taken = feed.latest()
        if taken is not None and taken[0] > seq:
            seq = taken[0]
            yield taken[1]
        else:
            time.sleep(0.005)


def _get_ready(
    robot: Robot,
    controller: Controller,
    frames: Iterable[SkeletonFrame],
    opts: RunOptions,
    pacer: Pacer,
    state: RobotState,
    watch: FallWatch | None = None,
) -> RobotState:
    """Before the clip: move (easing speed) to the posture of the first valid frame, so that
    tracking does not start with a jump; bounded by ``opts.ready_s``. A fall goes to ``watch``
    (a simulated robot that fell stops moving)."""
    first = None
    for frame in frames:
        candidate = controller.retargeter.update(frame)
        if all(candidate.is_chain_valid(c) for c in ARM_CHAINS):
            first = candidate
            break
    controller.retargeter.reset()
    if first is None:
        return state
    goal = controller.ready_posture(first)
    pacer.restart()
    for _ in range(int(opts.ready_s / pacer.dt)):
        if np.max(np.abs(controller.q - goal)) < 1e-3:
            break
        command, _ = controller.move_toward(goal, state)
        state = drive(robot, _named(command), pacer)
        if watch is not None and watch.check(state, 0.0, "ready") and robot.simulated:
            break
    return state


def _record_tick(
    recorder: Any,
    t: float,
    motion: Motion | None,
    frame: SkeletonFrame | None,
    info: TickInfo,
    command: FloatArray,
    measured: FloatArray,
) -> None:
    if frame is not None:  # at its own time (from the clip's start): replays agree
        frame_t = frame.time - (float(motion.times[0]) if motion is not None else 0.0)
        names = tuple(frame.valid) or tuple(frame.joints)
        positions = np.array([frame.joints.get(n, NAN3) for n in names], dtype=float)
        valid = np.array([frame.is_valid(n) for n in names], dtype=bool)
        recorder.write_skeleton(frame_t, names, np.where(valid[:, None], positions, 0.0), valid)
    if info.targets:
        recorder.write_targets(t, info.targets)
    recorder.write_support(t, info.support, info.polygon if len(info.polygon) else None)
    recorder.write_joints(t, "/joint_commands", JOINT_NAMES, command)
    recorder.write_joints(t, "/joint_states", JOINT_NAMES, measured)


def stop_safely(
    robot: Robot,
    controller: Controller,
    opts: RunOptions,
    pacer: Pacer | bool,
    state: RobotState,
    watch: FallWatch | None = None,
) -> BackendError | None:
    """Bring the robot to the safe posture (at most ``opts.stop_ease_s`` per stage), then close
    the backend.

    On one foot, the balance first puts the swing foot down and recentres the CoM (a robot eased
    straight to StandInit from single support falls); then, on a robot that can fall and has
    stood on one foot during the run, the arms and head ease to StandInit while the balance keeps
    holding the legs in double support (easing
    the legs to StandInit's joint angles after a step ignores where the foot landed: the MuJoCo
    NAO then falls over within a second; the old stop never read the robot while easing, so no
    test saw it). Elsewhere (or without the balance) every joint eases to StandInit. A lost
    connection ends the easing: the backend's own close() handles what it can, and the error is
    returned (:func:`run` raises it when nothing else went wrong first). ``pacer`` may be a bool
    (realtime or not) for callers with no pacer of their own. Every state read goes to ``watch``
    (a fall while stopping counts; a simulated robot that fell stops easing).
    """
    if isinstance(pacer, bool):
        pacer = Pacer(pacer, controller.config.dt)

    def step(command: FloatArray, state: RobotState) -> tuple[RobotState, bool]:
        state = drive(robot, _named(command), pacer)
        if watch is None:
            return state, False
        watch.t += pacer.dt
        if watch.fell:  # already counted (while tracking, say): a simulated robot stops here
            return state, robot.simulated
        return state, watch.check(state, watch.t, "stop") and robot.simulated

    try:
        budget = int(opts.stop_ease_s / pacer.dt)
        pacer.restart()
        balancer = controller.balancer
        if balancer is not None:
            for _ in range(budget):
                if balancer.support == "double" and balancer.phase == "stand":
                    break
                command, _ = controller.move_toward(controller.q, state)  # legs: balance only
                state, done = step(command, state)
                if done:
                    return None
        hold_legs = controller.stepped and robot.can_fall
        if robot.can_fall and controller.balance_phase is not None:
            # the balance (or wb's QP) keeps the legs under the CoM while the rest eases, and
            # until a rocking torso has settled
            for _ in range(budget):
                settled = not (controller.tilt_deviation_rad() > STOP_SETTLED_TILT_RAD)
                if controller.at_safe_posture(legs=False) and controller.balance_phase == "stand" and settled:
                    break
                command, _ = controller.move_toward(controller.safe, state)
                state, done = step(command, state)
                if done:
                    return None
        if not hold_legs:
            for _ in range(budget):
                if controller.at_safe_posture():
                    break
                state, done = step(controller.ease_step(), state)
                if done:
                    break
    except BackendError as exc:
        return exc  # the connection is gone: the backend's own close() handles the robot
    finally:
        robot.close()
    return None


STOP_SETTLED_TILT_RAD = 0.02


"""The stop eases the legs to StandInit once the torso's tilt is within this [rad] of the
balance's reset one (easing them while the MuJoCo NAO still rocked 6 degrees after a clip of
jumps at 2x speed made it fall)."""


def _named(command: FloatArray) -> dict[str, float]:
    """{joint: rad} of a (J,) command in :data:`JOINT_NAMES` order."""
    return dict(zip(JOINT_NAMES, command.tolist(), strict=True))


class Pacer:
    """Keeps a loop to the wall clock (``realtime``) or lets it run as fast as it can."""

    def __init__(self, realtime: bool, dt: float) -> None:
        self.realtime = realtime
        self.dt = dt
        self._deadline = time.perf_counter() + dt

    def restart(self) -> None:
        """The next :meth:`wait` ends one period from now."""
        self._deadline = time.perf_counter() + self.dt

    def wait(self) -> None:
        """Sleep until the end of this period (realtime only); the next period starts then."""
        if self.realtime:
            delay = self._deadline - time.perf_counter()
            if delay > 0:
                time.sleep(delay)
        self._deadline += self.dt


def drive(robot: Robot, angles: Mapping[str, float], pacer: Pacer) -> RobotState:
    """One step of the robot, the same in every phase of a run: send ``angles`` {joint: rad},
    keep to the clock, let one period pass, and return what the robot reads then."""
    robot.command(angles)
    pacer.wait()
    robot.advance(pacer.dt)
    return robot.read()
