"""The virtual NAO's state and its 100 Hz step, shared by the services (see the package docstring).

Everything here runs in the server's process; the services (``motion``, ``memory``, ``posture``)
call into :class:`Core` under its ``lock``. Service methods are wrapped by :func:`served`, which
turns every failure into NAOqi-style one-line error text (``"ALMotion.setAngles: ..."``) instead
of a Python traceback on the client's side.
"""

from __future__ import annotations

import functools
import itertools
import math
import threading
import time
from collections import deque
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any, TypeVar

import numpy as np

from naoteleop import nao
from naoteleop.errors import NaoTeleopError
from naoteleop.robots.base import Robot
from naoteleop.robots.naoqi import NAOQI_BODY_NAMES, _import_qi

qi = _import_qi()

RATE_HZ = 100.0
BLOCKING_TIMEOUT_S = 20.0
REACHED_RAD = 1e-9  # a joint's command is at its target


@dataclass(frozen=True)
class Call:
    """One call received: arrival time (``time.perf_counter_ns``), service, method, arguments."""

    time_ns: int
    service: str
    method: str
    args: tuple[Any, ...]


@dataclass(frozen=True)
class LimitViolation:
    """An angle a client sent outside the joint limits (or not finite), and what it became."""

    time_ns: int
    method: str
    joint: str
    value: float
    applied: float | None  # the clipped value, None when refused


class NaoqiError(Exception):
    """A call refused the way NAOqi refuses it: the message goes to the client as one line."""


F = TypeVar("F", bound=Callable[..., Any])


def one_line(error: BaseException) -> str:
    """An exception as one line: its message (a ``NaoTeleopError``'s or ours) or ``Type: message``."""
    text = " ".join(str(error).split())
    if isinstance(error, (NaoqiError, NaoTeleopError, ValueError)):
        return text
    if isinstance(error, TypeError):
        return f"wrong arguments ({text})"
    return f"{type(error).__name__}: {text}"


def served(service: str) -> Callable[[F], F]:
    """Wrap a service method: the call is logged by the method itself; the result goes back as a
    finished ``qi.Future`` (a value, or an error with one line ``"Service.method: reason"``)."""

    def wrap(fn: F) -> F:
        @functools.wraps(fn)
        def method(self: Any, *args: Any) -> Any:
            promise = qi.Promise()
            try:
                value = fn(self, *args)
            except Exception as exc:  # every failure is the client's answer, never a traceback
                promise.setError(f"{service}.{fn.__name__}: {one_line(exc)}")
            else:
                promise.setValue(value)
            return promise.future()

        return method  # type: ignore[return-value]

    return wrap


def not_available(service: str, name: str) -> Callable[..., Any]:
    """A method of NAOqi's API that the virtual NAO does not serve: a clear error naming it."""

    def method(self: Any, *args: Any) -> Any:
        promise = qi.Promise()
        promise.setError(
            f"{service}.{name} is not available in the virtual NAO (see the README's method table)"
        )
        return promise.future()

    method.__name__ = name
    return method


def as_list(values: Any, count: int, what: str) -> list[float]:
    """A scalar broadcast to ``count`` values, or a list of exactly ``count`` (a one-element list
    per joint, ``[[a], [b]]``, as NAOqi's ALValue conversion accepts it, is flattened)."""
    if isinstance(values, (int, float)):
        return [float(values)] * count
    items = [v[0] if isinstance(v, (list, tuple)) and len(v) == 1 else v for v in values]
    if len(items) == 1 and count > 1 and isinstance(items[0], (int, float)):
        return [float(items[0])] * count
    if len(items) != count:
        raise NaoqiError(f"{what}: {len(items)} values for {count} joints")
    return [float(v) for v in items]


def listify(values: Any, count: int) -> list[Any]:
    """One entry per joint: a bare value (or one joint's list) applies to one joint."""
    if count == 1 and not (isinstance(values, list) and values and isinstance(values[0], list)):
        return [values]
    items = list(values) if isinstance(values, list) else [values] * count
    if len(items) != count:
        raise NaoqiError(f"{len(items)} entries for {count} joints")
    return items


def fraction(value: Any) -> float:
    f = float(value)
    if not (0.0 < f <= 1.0):
        raise NaoqiError(f"fractionMaxSpeed must be in (0, 1], got {f}")
    return f


Schedule = dict[str, list[tuple[float, float]]]
"""{joint: [(time from the start [s], angle [rad]), ...]} with increasing times."""


class Core:
    """The virtual robot's state, shared by the services and the 100 Hz thread (under ``lock``).

    Attributes of note: ``command`` (ALMotion's command angles), ``sensed`` (the backend's
    measured angles), ``target``/``fraction`` (where each stiff joint heads and how fast),
    ``stiffness``; all (26,) in :data:`NAOQI_BODY_NAMES` order. ``clock_s`` is the simulated time
    [s]; ``speedup`` how many simulated seconds pass per wall-clock second (1: real time).
    """

    def __init__(
        self,
        robot: Robot,
        calls: deque[Call],
        violations: list[LimitViolation],
        initial: dict[str, float],
        speedup: float = 1.0,
    ) -> None:
        self.robot = robot
        self.calls = calls
        self.violations = violations
        self.speedup = float(speedup)
        self.lock = threading.Lock()
        self.stopping = threading.Event()
        self.index = {n: i for i, n in enumerate(NAOQI_BODY_NAMES)}
        self.lower = np.array([nao.JOINTS[n].lower for n in NAOQI_BODY_NAMES])
        self.upper = np.array([nao.JOINTS[n].upper for n in NAOQI_BODY_NAMES])
        self.speed = np.array([nao.JOINTS[n].velocity for n in NAOQI_BODY_NAMES])
        self.state = robot.read()
        self.backend_names = tuple(n for n in NAOQI_BODY_NAMES if n in self.state.angles)
        # start from where the backend is (hands, which it does not model: the initial value)
        start = [float(self.state.angles.get(n, initial[n])) for n in NAOQI_BODY_NAMES]
        self.command = np.clip(start, self.lower, self.upper)
        self.sensed = self.command.copy()
        self.target = self.command.copy()
        self.fraction = np.ones(len(NAOQI_BODY_NAMES))
        self.stiffness = np.zeros(len(NAOQI_BODY_NAMES))
        self.reply_delay_s = 0.0
        self.life_state = "solitary"
        self.memory: dict[str, Any] = {}
        self.tick_count = 0
        self.clock_s = 0.0
        self.posture_pitch = 0.0  # [rad] the kinematic NAO's torso pitch, set by its postures
        self.base_pose = np.zeros(3)  # (x [m], y [m], theta [rad]) of FRAME_ROBOT in FRAME_WORLD
        self.step_hooks: list[Callable[[float], None]] = []  # called under the lock after each step

    # --- called under the lock ----------------------------------------------------------------

    def sensed_from_state(self) -> None:
        for n in self.backend_names:
            self.sensed[self.index[n]] = float(self.state.angles[n])
        for i, n in enumerate(NAOQI_BODY_NAMES):
            if n not in self.backend_names:  # hands: they follow their command exactly
                self.sensed[i] = self.command[i]

    def step(self, dt: float) -> None:
        """Advance ``dt`` [s] of simulated time."""
        stiff = self.stiffness > 0.0
        max_step = self.speed * self.fraction * dt
        moved = self.command + np.clip(self.target - self.command, -max_step, max_step)
        self.command = np.where(stiff, moved, self.command)  # a limp joint holds its last command
        self.target = np.where(stiff, self.target, self.command)
        self.robot.command({n: float(self.command[self.index[n]]) for n in self.backend_names})
        self.robot.advance(dt)
        self.state = self.robot.read()
        self.sensed_from_state()
        self.tick_count += 1
        self.clock_s += dt
        for hook in self.step_hooks:
            hook(dt)

    # --- helpers for the services -------------------------------------------------------------

    def log(self, service: str, method: str, *args: Any) -> int:
        """Record a call (arrival time returned, ns), then wait ``reply_delay_s`` if set."""
        t = time.perf_counter_ns()
        self.calls.append(Call(t, service, method, args))
        if self.reply_delay_s > 0.0:
            self.stopping.wait(self.reply_delay_s)
        return t

    def sleep_sim(self, seconds: float) -> None:
        """Wait ``seconds`` of simulated time (shorter in wall time when the server runs faster)."""
        self.stopping.wait(max(seconds, 0.0) / self.speedup)

    def checked(self, method: str, joints: Sequence[str], values: Sequence[float], t_ns: int) -> list[float]:
        """Angles clipped into the limits (clips counted); a non-finite angle is refused."""
        out = []
        for name, value in zip(joints, values, strict=True):
            i = self.index[name]
            if not math.isfinite(value):
                self.violations.append(LimitViolation(t_ns, method, name, value, None))
                raise NaoqiError(f"angle for {name} is not finite ({value})")
            applied = min(max(value, float(self.lower[i])), float(self.upper[i]))
            if applied != value:
                self.violations.append(LimitViolation(t_ns, method, name, value, applied))
            out.append(applied)
        return out

    def set_targets(self, joints: Sequence[str], angles: Sequence[float], fraction: float) -> None:
        """Under the lock: targets for the stiff joints among ``joints`` (others are ignored)."""
        for name, angle in zip(joints, angles, strict=True):
            i = self.index[name]
            if self.stiffness[i] > 0.0:
                self.target[i] = angle
                self.fraction[i] = fraction

    def wait_reached(self, joints: Sequence[str], timeout_s: float = BLOCKING_TIMEOUT_S) -> bool:
        """Block until every joint's command is at its target (True), or the timeout."""
        idx = [self.index[n] for n in joints]
        deadline = time.monotonic() + timeout_s
        while not self.stopping.is_set() and time.monotonic() < deadline:
            with self.lock:
                if np.all(np.abs(self.command[idx] - self.target[idx]) < REACHED_RAD):
                    return True
            time.sleep(1.0 / RATE_HZ / self.speedup)
        return False

    def go_to(self, angles: dict[str, float], speed_fraction: float) -> bool:
        """Stiffen the body and interpolate every joint to ``angles`` in joint space, all arriving
        together (the slowest joint at ``speed_fraction`` of its velocity limit sets the duration,
        the others go slower: a straight line between the postures, as a posture interpolation
        is); blocks until the commands get there (True) or the timeout."""
        with self.lock:
            self.stiffness[:] = 1.0
            names = list(angles)
            idx = np.array([self.index[n] for n in names])
            values = np.clip([angles[n] for n in names], self.lower[idx], self.upper[idx])
            distance = np.abs(values - self.command[idx])
            duration = float(np.max(distance / (self.speed[idx] * speed_fraction), initial=0.0))
            fractions = distance / (self.speed[idx] * duration) if duration > 0 else np.ones(len(idx))
            for name, value, f in zip(names, values.tolist(), fractions.tolist(), strict=True):
                self.set_targets([name], [value], min(max(f, 1e-4), 1.0))
        return self.wait_reached(names)

    def run_schedule(self, schedule: Schedule) -> None:
        """Blocking: each joint heads for its key ``k`` from time ``t_{k-1}`` on, at the speed that
        reaches it at ``t_k`` (within its velocity limit); returns once all are reached."""
        with self.lock:
            start = self.clock_s
        started = dict.fromkeys(schedule, -1)  # index of the key each joint heads for
        while not self.stopping.is_set():
            with self.lock:
                elapsed = self.clock_s - start
                for n, keys in schedule.items():
                    k = started[n]
                    previous = 0.0 if k < 0 else keys[k][0]
                    if k + 1 < len(keys) and elapsed >= previous:
                        tk, ak = keys[k + 1]
                        j = self.index[n]
                        needed = abs(ak - self.command[j]) / (self.speed[j] * max(tk - elapsed, 0.01))
                        self.set_targets([n], [ak], min(max(float(needed), 1e-3), 1.0))
                        started[n] = k + 1
            if all(started[n] == len(keys) - 1 and elapsed >= keys[-1][0] for n, keys in schedule.items()):
                break
            time.sleep(1.0 / RATE_HZ / self.speedup)
        self.wait_reached(list(schedule))


def check_times(what: str, times: Sequence[float]) -> None:
    """Raise unless ``times`` is non-empty, positive and strictly increasing."""
    if not times or times[0] <= 0 or any(b <= a for a, b in itertools.pairwise(times)):
        raise NaoqiError(f"{what}: times must be positive and strictly increasing, got {list(times)}")
