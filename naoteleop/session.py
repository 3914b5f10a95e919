"""A teleoperation session: drive a robot with a :class:`~naoteleop.controller.Controller` from a
motion, tick by tick, and log every tick in bounded memory.

:func:`run` wakes the robot, reads the posture it starts from, eases to the first frame's
posture (:func:`get_ready`), runs the clip at its timestamps (each tick takes the freshest frame
not later than its time; older ones are dropped), and always ends with :func:`stop_safely`
(on one foot the balance puts the other foot down first; then every joint eases to StandInit;
then the backend closes), whatever stopped it. Every phase moves the robot through the one
:func:`drive` step (command, keep to the clock, advance, read).

The log (:class:`naoteleop.runlog.RunLogWriter`) streams every tick to ``RunOptions.log_dir``
when one is given and keeps running statistics and a decimated copy for the plots, so that the
memory a session needs does not grow with its length.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from naoteleop import balance, kinematics, nao, safety
from naoteleop.controller import ARM_CHAINS, JOINT_NAMES, Controller, ControllerConfig, TickInfo
from naoteleop.errors import BackendError, InvalidInputError
from naoteleop.nao import FloatArray
from naoteleop.robots.base import Robot, RobotState
from naoteleop.runlog import RunLog, RunLogWriter
from naoteleop.skeleton import Motion

NAN3 = np.full(3, np.nan)


class Recorder(Protocol):
    """What :func:`run` writes a bag through (:class:`naoteleop.record.BagRecorder`)."""

    def write_skeleton(
        self, t: float, joint_names: Sequence[str], positions: FloatArray, valid: np.ndarray
    ) -> None: ...

    def write_targets(self, t: float, targets: Mapping[str, FloatArray]) -> None: ...

    def write_support(self, t: float, state: str, polygon: FloatArray | None = None) -> None: ...

    def write_joints(self, t: float, topic: str, names: Sequence[str], positions: FloatArray) -> None: ...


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
        recorder: a :class:`naoteleop.record.BagRecorder` (any :class:`Recorder`) or None.
        log_dir: stream every tick's columns there (:class:`naoteleop.runlog.RunLogWriter`), or
            None (running statistics and the decimated copy only).
    """

    realtime: bool = False
    tail_s: float = 0.5
    ready_s: float = 4.0
    stop_ease_s: float = 6.0
    progress: Callable[[int, int], None] | None = None
    recorder: Recorder | Any = None
    log_dir: Path | str | None = None


class Pacer:
    """Keeps a loop to the wall clock (``realtime``) or lets it run as fast as it can."""

    def __init__(self, realtime: bool, dt: float) -> None:
        self.realtime = realtime
        self.dt = dt
        self.restart()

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


def drive(robot: Robot, command: FloatArray, pacer: Pacer) -> RobotState:
    """One step of the robot: send ``command`` ((J,) in :data:`JOINT_NAMES` order), keep to the
    clock, let one period pass, and return what the robot reads then."""
    robot.command(dict(zip(JOINT_NAMES, command.tolist(), strict=True)))
    pacer.wait()
    robot.advance(pacer.dt)
    return robot.read()


class _ErrorStats:
    """Running rms and max of a distance per chain."""

    def __init__(self) -> None:
        self._sq: dict[str, float] = {}
        self._count: dict[str, int] = {}
        self._max: dict[str, float] = {}

    def add(self, chain: str, error_m: float) -> None:
        self._sq[chain] = self._sq.get(chain, 0.0) + error_m * error_m
        self._count[chain] = self._count.get(chain, 0) + 1
        self._max[chain] = max(self._max.get(chain, -math.inf), error_m)

    def summary(self) -> dict[str, dict[str, float]]:
        return {
            chain: {"rms_error_m": math.sqrt(self._sq[chain] / n), "max_error_m": self._max[chain]}
            for chain, n in self._count.items()
        }


def run(motion: Motion, robot: Robot, config: ControllerConfig, options: RunOptions | None = None) -> RunLog:
    """Teleoperate ``robot`` with ``motion`` and return the run's log (metrics not yet set).

    A backend error stops the run safely and is re-raised.
    """
    opts = options or RunOptions()
    if len(motion) == 0:
        raise InvalidInputError(f"{motion.source or 'the motion'}: no frames to run")
    realtime = opts.realtime or not robot.simulated
    dt = config.dt
    times = np.asarray(motion.times, dtype=float) - float(motion.times[0])
    n_ticks = math.floor((times[-1] + opts.tail_s) / dt) + 1
    writer = RunLogWriter(JOINT_NAMES, nao.CHAINS, opts.log_dir)
    counter = safety.ViolationCounter(JOINT_NAMES, dt)
    imitation = _ErrorStats()
    stats = {"dropped_frames": 0, "lost_ticks": 0, "eased_ticks": 0, "fell": False}
    max_clearance = 0.0
    controller: Controller | None = None
    pacer = Pacer(realtime, dt)
    next_frame = 0
    last_progress = 0.0
    wall0 = time.perf_counter()
    try:
        robot.wake_up()  # first: the controller starts from the woken posture, read after it
        state = robot.read()
        controller = Controller(config, state.angles, has_imu=robot.has_imu)
        state = get_ready(robot, controller, motion, opts.ready_s, pacer, state)
        wall0 = time.perf_counter()
        pacer.restart()
        for k in range(n_ticks):
            t = k * dt
            t0 = time.perf_counter_ns()
            last = int(np.searchsorted(times, t + 1e-9, side="right")) - 1  # the freshest frame
            new_frame = last >= next_frame
            if new_frame:
                stats["dropped_frames"] += last - next_frame
                controller.observe(t, controller.retargeter.update(motion.frame(last)))
                next_frame = last + 1
            command, info = controller.tick(t, state)
            tick_us = (time.perf_counter_ns() - t0) / 1e3
            state = drive(robot, command, pacer)
            stats["lost_ticks"] += info.mode != "track"
            stats["eased_ticks"] += info.mode == "ease"
            stats["fell"] = stats["fell"] or state.fell
            readings = controller.measured_angles(state)
            measured = np.array([readings[n] for n in JOINT_NAMES])
            counter.add(command[None], measured[None])
            max_clearance = max(max_clearance, _foot_clearance(state, readings, info.support))
            tracking = info.mode == "track"
            body = kinematics.body_fk(readings)
            reached = {chain: body.effector(chain)[:3, 3] for chain in nao.CHAINS}
            # errors count only while tracking: a held or eased posture has no target
            targets = {c: info.targets[c] if tracking and c in info.targets else NAN3 for c in nao.CHAINS}
            if tracking:
                for chain in ARM_CHAINS:
                    if chain in controller.raw_points:
                        imitation.add(
                            chain, float(np.linalg.norm(reached[chain] - controller.raw_points[chain]))
                        )
            writer.add(
                t, command, measured, info.support, info.com_xy, info.polygon, info.com_margin_m,
                state.tilt_deg, tick_us, targets, reached,
            )  # fmt: skip
            if opts.recorder is not None:
                _record_tick(opts.recorder, t, motion, last if new_frame else None, info, command, measured)
            if opts.progress is not None and (time.perf_counter() - last_progress > 0.1 or k == n_ticks - 1):
                last_progress = time.perf_counter()
                opts.progress(k + 1, n_ticks)
            if stats["fell"] and robot.simulated:
                break
    finally:
        if controller is None:  # failed while waking up: nothing was commanded
            robot.close()
        else:
            stop_safely(robot, controller, opts.stop_ease_s, pacer, state)
        log = writer.finish()
    gain, damping = config.gains
    counts = counter.result()
    ticks = log.summary["frames"] if log.summary else len(log.times)
    log.meta = {
        "source": motion.source,
        "backend": robot.name,
        "solver": config.solver,
        "gain": gain,
        "damping": damping,
        "preset": config.preset,
        "rate_hz": config.rate_hz,
        "feed_forward": config.feed_forward,
        "realtime": realtime,
        "wall_s": time.perf_counter() - wall0,
        **stats,
        "limit_violations": counts.limit,
        "velocity_violations": counts.velocity,
        "max_foot_clearance_m": max_clearance,
        "safety_interventions": controller.interventions if controller is not None else 0,
        "tracked_fraction": 1.0 - stats["lost_ticks"] / max(ticks, 1),
        "imitation_error": imitation.summary(),
        "dt": dt,
    }
    return log


def _foot_clearance(state: RobotState, angles: Mapping[str, float], support: str) -> float:
    """Height of the higher sole above the floor [m]: the simulator's reading where there is one,
    else from FK with the supporting sole flat on the floor (the left one in double support)."""
    if "left_sole_height_m" in state.extra and "right_sole_height_m" in state.extra:
        return max(float(state.extra["left_sole_height_m"]), float(state.extra["right_sole_height_m"]))
    return max(balance.sole_clearances(angles, support).values())


def run_metrics(log: RunLog) -> dict[str, Any]:
    """The run's ``metrics.json`` content (:func:`naoteleop.report.compute_metrics` plus the run's
    own counts)."""
    from naoteleop import report

    keys = (
        "source", "backend", "solver", "gain", "damping", "preset", "rate_hz", "feed_forward",
        "limit_violations", "velocity_violations", "fell", "max_foot_clearance_m", "dropped_frames",
        "lost_ticks", "eased_ticks", "tracked_fraction", "safety_interventions", "wall_s", "imitation_error",
    )  # fmt: skip
    return report.compute_metrics(log, **{k: log.meta[k] for k in keys if k in log.meta})


def violations(log: RunLog, dt: float) -> dict[str, int]:
    """:func:`naoteleop.safety.count_violations` of a log's rows, as metrics (a decimated log's
    rows only: a streamed run's counts are in ``log.meta``)."""
    counts = safety.count_violations(log.joint_names, log.commanded, log.measured, dt)
    return {"limit_violations": counts.limit, "velocity_violations": counts.velocity}


def get_ready(
    robot: Robot, controller: Controller, motion: Motion, ready_s: float, pacer: Pacer, state: RobotState
) -> RobotState:
    """Before the clip: move (easing speed) to the posture of the first valid frame, so that
    tracking does not start with a jump; at most ``ready_s`` [s]."""
    first = None
    for i in range(min(len(motion), 30)):
        candidate = controller.retargeter.update(motion.frame(i))
        if all(candidate.is_chain_valid(c) for c in ARM_CHAINS):
            first = candidate
            break
    controller.retargeter.reset()
    if first is None:
        return state
    goal = controller.ready_posture(first)
    pacer.restart()
    for _ in range(int(ready_s / pacer.dt)):
        if np.max(np.abs(controller.q - goal)) < 1e-3:
            break
        command, _ = controller.move_toward(goal, state)
        state = drive(robot, command, pacer)
    return state


def _record_tick(
    recorder: Recorder,
    t: float,
    motion: Motion,
    frame_index: int | None,
    info: TickInfo,
    command: FloatArray,
    measured: FloatArray,
) -> None:
    if frame_index is not None:
        frame_t = float(motion.times[frame_index] - motion.times[0])  # its own time: replays agree
        recorder.write_skeleton(
            frame_t, motion.joint_names, motion.positions[frame_index], motion.valid[frame_index]
        )
    if info.targets:
        recorder.write_targets(t, info.targets)
    recorder.write_support(t, info.support, info.polygon if len(info.polygon) else None)
    recorder.write_joints(t, "/joint_commands", JOINT_NAMES, command)
    recorder.write_joints(t, "/joint_states", JOINT_NAMES, measured)


def stop_safely(
    robot: Robot, controller: Controller, stop_ease_s: float, pacer: Pacer, state: RobotState
) -> None:
    """Bring the robot to the safe posture (at most ``stop_ease_s`` [s] per stage), then close
    the backend.

    On one foot, the balance first puts the swing foot down and recentres the CoM (a robot eased
    straight to StandInit from single support falls); then, on a robot that can fall, the arms
    and head ease to StandInit while the balance keeps holding the legs in double support (easing
    the legs to StandInit's joint angles after a step ignores where the foot landed: the MuJoCo
    NAO then falls over within a second). Elsewhere (or without the balance) every joint eases
    to StandInit. A lost connection ends this quietly: the
    backend's own close() handles what it can.
    """
    try:
        budget = int(stop_ease_s / pacer.dt)
        pacer.restart()
        balancer = controller.balancer
        if balancer is not None:
            for _ in range(budget):
                if balancer.support == "double" and balancer.phase == "stand":
                    break
                command, _ = controller.move_toward(controller.q, state)  # legs: balance only
                state = drive(robot, command, pacer)
        hold_legs = balancer is not None and robot.can_fall
        for _ in range(budget):
            if balancer is None or not hold_legs:
                if controller.at_safe_posture():
                    break
                command = controller.ease_step()
            else:  # the balance keeps the legs under the CoM while the rest eases to StandInit
                if controller.at_safe_posture(legs=False) and balancer.phase == "stand":
                    break
                command, _ = controller.move_toward(controller.safe, state)
            state = drive(robot, command, pacer)
    except BackendError:
        pass  # the connection is gone: the backend's own close() handles the robot
    finally:
        robot.close()
