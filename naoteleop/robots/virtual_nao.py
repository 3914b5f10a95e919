"""A virtual NAO served over the NAOqi protocol (libqi), to try a setup before plugging in a robot.

``VirtualNao`` registers ``ALMotion``, ``ALMemory``, ``ALRobotPosture`` and ``ALAutonomousLife``
in a standalone qi session, with NAOqi's method names and argument lists (a subset: see each
service class), backed by the kinematic NAO (:class:`~naoteleop.robots.kinematic.KinematicRobot`)
or, with ``physics=True``, the MuJoCo NAO (``make_robot("mujoco")``). A background thread
advances it at 100 Hz real time:

* ALMotion's command angle of each stiff joint moves toward its target at the joint's velocity
  limit times the ``fractionMaxSpeed`` of the last call (``setAngles`` is non-blocking, as in
  NAOqi); the backend follows the command angles;
* a joint with stiffness 0 does not follow (``setAngles`` on it does nothing, as on the robot),
  so a client must ``wakeUp`` first. The kinematic backend then holds the joint where it is; the
  MuJoCo backend, which has no per-joint stiffness in naoteleop's Robot interface, holds it too;
* the robot starts resting (Crouch, stiffness 0) with autonomous life ``"solitary"``.

Names can be a joint, a chain (``"Head"``, ``"LArm"``, ``"LLeg"``, ``"RLeg"``, ``"RArm"``),
``"Body"``, or a list of those, as in NAOqi. Angles outside the joint limits are clipped, as the
real robot does, and counted (:attr:`VirtualNao.limit_violations`) so that tests can assert that a
client never sent one; non-finite angles are refused with an error. Every call is logged in
:attr:`VirtualNao.calls` with its arrival time (``time.perf_counter_ns``).

It listens on loopback only unless ``allow_remote=True``.
"""

from __future__ import annotations

import gc
import ipaddress
import logging
import math
import signal
import threading
import time
from collections import deque
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from types import FrameType
from typing import Any
from urllib.parse import urlsplit

import numpy as np

from naoteleop import nao
from naoteleop.errors import BackendError, InvalidInputError
from naoteleop.robots.base import Robot
from naoteleop.robots.naoqi import (
    FSR_KEYS,
    GRAVITY,
    INERTIAL_KEYS,
    NAOQI_BODY_NAMES,
    NAOQI_CHAINS,
    QI_SETTLE_S,
    _import_qi,
    joint_names,
)

qi = _import_qi()

log = logging.getLogger(__name__)

RATE_HZ = 100.0

POSTURES: dict[str, dict[str, float]] = {
    "StandInit": {**nao.STAND_INIT, "LHand": 0.25, "RHand": 0.25},
    "Crouch": {
        "HeadYaw": 0.0, "HeadPitch": 0.0,
        "LShoulderPitch": 1.55, "LShoulderRoll": 0.15, "LElbowYaw": -1.22, "LElbowRoll": -0.52,
        "LWristYaw": 0.0, "LHand": 0.25,
        "RShoulderPitch": 1.55, "RShoulderRoll": -0.15, "RElbowYaw": 1.22, "RElbowRoll": 0.52,
        "RWristYaw": 0.0, "RHand": 0.25,
        "LHipYawPitch": 0.0, "LHipRoll": 0.0, "LHipPitch": -0.87, "LKneePitch": 2.11,
        "LAnklePitch": -1.18, "LAnkleRoll": 0.0,
        "RHipYawPitch": 0.0, "RHipRoll": 0.0, "RHipPitch": -0.87, "RKneePitch": 2.11,
        "RAnklePitch": -1.18, "RAnkleRoll": 0.0,
    },
    "StandZero": {
        **{n: 0.0 for n in NAOQI_BODY_NAMES},
        "LElbowRoll": nao.JOINTS["LElbowRoll"].upper, "RElbowRoll": nao.JOINTS["RElbowRoll"].lower,
    },
}  # fmt: skip
"""Joint angles [rad] of the postures the virtual ALRobotPosture knows (approximations of
NAOqi's; Crouch is the rest posture)."""

POSTURE_FAMILY = {"StandInit": "Standing", "StandZero": "Standing", "Crouch": "Crouching"}
POSTURE_TOLERANCE = 0.05  # [rad] max joint difference for getPosture to name a posture
LIFE_STATES = ("solitary", "interactive", "safeguard", "disabled")
REST_SPEED = 0.3  # fractionMaxSpeed of rest()
BLOCKING_TIMEOUT_S = 20.0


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


def _is_loopback(host: str) -> bool:
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def _check_listen(listen: str, allow_remote: bool) -> None:
    parts = urlsplit(listen)
    if parts.scheme != "tcp" or not parts.hostname:
        raise InvalidInputError(f"listen URL {listen!r} is not tcp://HOST:PORT (e.g. tcp://127.0.0.1:9559)")
    try:
        parts.port  # noqa: B018 - validates the port
    except ValueError as exc:
        raise InvalidInputError(f"listen URL {listen!r} has a bad port: {exc}") from None
    if not allow_remote and not _is_loopback(parts.hostname):
        raise InvalidInputError(
            f"refusing to listen on {listen!r}: the virtual NAO binds to loopback (127.0.0.1) unless "
            "--allow-remote (allow_remote=True) is given"
        )


def _as_list(values: Any, count: int, what: str) -> list[float]:
    """A scalar broadcast to ``count`` values or a list of exactly ``count``."""
    if isinstance(values, (int, float)):
        return [float(values)] * count
    items = list(values)
    if len(items) != count:
        raise ValueError(f"{what}: {len(items)} values for {count} joints")
    return [float(v) for v in items]


class _Core:
    """The virtual robot's state, shared by the services and the 100 Hz thread (under ``lock``)."""

    def __init__(self, robot: Robot, calls: deque[Call], violations: list[LimitViolation]) -> None:
        self.robot = robot
        self.calls = calls
        self.violations = violations
        self.lock = threading.Lock()
        self.stopping = threading.Event()
        self.index = {n: i for i, n in enumerate(NAOQI_BODY_NAMES)}
        self.lower = np.array([nao.JOINTS[n].lower for n in NAOQI_BODY_NAMES])
        self.upper = np.array([nao.JOINTS[n].upper for n in NAOQI_BODY_NAMES])
        self.speed = np.array([nao.JOINTS[n].velocity for n in NAOQI_BODY_NAMES])
        crouch = POSTURES["Crouch"]
        self.state = robot.read()
        self.backend_names = tuple(n for n in NAOQI_BODY_NAMES if n in self.state.angles)
        # start from where the backend is (hands, which it does not model: Crouch's value)
        start = [float(self.state.angles.get(n, crouch[n])) for n in NAOQI_BODY_NAMES]
        self.command = np.clip(start, self.lower, self.upper)
        self.sensed = self.command.copy()
        self.target = self.command.copy()
        self.fraction = np.ones(len(NAOQI_BODY_NAMES))
        self.stiffness = np.zeros(len(NAOQI_BODY_NAMES))
        self.reply_delay_s = 0.0
        self.life_state = "solitary"
        self.memory: dict[str, Any] = {}
        self.tick_count = 0

    # --- called under the lock ----------------------------------------------------------------

    def sensed_from_state(self) -> None:
        for n in self.backend_names:
            self.sensed[self.index[n]] = float(self.state.angles[n])
        for i, n in enumerate(NAOQI_BODY_NAMES):
            if n not in self.backend_names:  # hands: they follow their command exactly
                self.sensed[i] = self.command[i]

    def step(self, dt: float) -> None:
        stiff = self.stiffness > 0.0
        max_step = self.speed * self.fraction * dt
        moved = self.command + np.clip(self.target - self.command, -max_step, max_step)
        self.command = np.where(stiff, moved, self.sensed)
        self.target = np.where(stiff, self.target, self.command)
        self.robot.command({n: float(self.command[self.index[n]]) for n in self.backend_names})
        self.robot.advance(dt)
        self.state = self.robot.read()
        self.sensed_from_state()
        self.tick_count += 1

    # --- helpers for the services -------------------------------------------------------------

    def log(self, service: str, method: str, *args: Any) -> int:
        """Record a call (arrival time returned, ns), then wait ``reply_delay_s`` if set."""
        t = time.perf_counter_ns()
        self.calls.append(Call(t, service, method, args))
        if self.reply_delay_s > 0.0:
            self.stopping.wait(self.reply_delay_s)
        return t

    def checked(self, method: str, joints: Sequence[str], values: Sequence[float], t_ns: int) -> list[float]:
        out = []
        for name, value in zip(joints, values, strict=True):
            i = self.index[name]
            if not math.isfinite(value):
                self.violations.append(LimitViolation(t_ns, method, name, value, None))
                raise ValueError(f"{method}: angle for {name} is not finite ({value})")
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
        idx = [self.index[n] for n in joints]
        deadline = time.monotonic() + timeout_s
        while not self.stopping.is_set() and time.monotonic() < deadline:
            with self.lock:
                if np.all(np.abs(self.command[idx] - self.target[idx]) < 1e-9):
                    return True
            time.sleep(1.0 / RATE_HZ)
        return False

    def go_to(self, angles: dict[str, float], fraction: float) -> bool:
        """Stiffen the body, move every joint to ``angles`` at ``fraction``; blocks until reached."""
        with self.lock:
            self.stiffness[:] = 1.0
            names = list(angles)
            idx = [self.index[n] for n in names]
            values = np.clip([angles[n] for n in names], self.lower[idx], self.upper[idx])
            self.set_targets(names, values.tolist(), fraction)
        return self.wait_reached(names)


def _fraction(value: Any) -> float:
    f = float(value)
    if not (0.0 < f <= 1.0):
        raise ValueError(f"fractionMaxSpeed must be in (0, 1], got {f}")
    return f


@qi.multiThreaded()
class ALMotion:
    """The virtual ALMotion (NAOqi 2.8 method names and arguments)."""

    def __init__(self, core: _Core) -> None:
        self.core = core

    def wakeUp(self) -> None:
        """Stiffness 1 on every joint; the robot stays where it is."""
        self.core.log("ALMotion", "wakeUp")
        with self.core.lock:
            self.core.stiffness[:] = 1.0
            self.core.target = self.core.command.copy()

    def rest(self) -> None:
        """Go to Crouch (blocking), then stiffness 0."""
        self.core.log("ALMotion", "rest")
        self.core.go_to(POSTURES["Crouch"], REST_SPEED)
        with self.core.lock:
            self.core.stiffness[:] = 0.0

    def robotIsWakeUp(self) -> bool:
        self.core.log("ALMotion", "robotIsWakeUp")
        with self.core.lock:
            return bool(np.any(self.core.stiffness > 0.0))

    def setStiffnesses(self, names: Any, stiffnesses: Any) -> None:
        self.core.log("ALMotion", "setStiffnesses", names, stiffnesses)
        joints = joint_names(names)
        values = _as_list(stiffnesses, len(joints), "setStiffnesses")
        if not all(math.isfinite(v) for v in values):
            raise ValueError(f"setStiffnesses: stiffnesses must be finite, got {values}")
        with self.core.lock:
            for n, v in zip(joints, values, strict=True):
                self.core.stiffness[self.core.index[n]] = min(max(v, 0.0), 1.0)

    def stiffnessInterpolation(self, names: Any, stiffnessLists: Any, timeLists: Any) -> None:
        """Simplified: waits the last time of the (first) list, then sets the final stiffnesses."""
        self.core.log("ALMotion", "stiffnessInterpolation", names, stiffnessLists, timeLists)
        joints = joint_names(names)
        finals = [v[-1] if isinstance(v, list) else v for v in _listify(stiffnessLists, len(joints))]
        times = timeLists if isinstance(timeLists, list) else [timeLists]
        last = times[0] if times and isinstance(times[0], list) else times
        duration = float(last[-1]) if last else 0.0
        self.core.stopping.wait(min(max(duration, 0.0), BLOCKING_TIMEOUT_S))
        self.setStiffnesses(joints, [float(v) for v in finals])

    def getStiffnesses(self, names: Any) -> list[float]:
        self.core.log("ALMotion", "getStiffnesses", names)
        joints = joint_names(names)
        with self.core.lock:
            return [float(self.core.stiffness[self.core.index[n]]) for n in joints]

    def setAngles(self, names: Any, angles: Any, fractionMaxSpeed: Any) -> None:
        """Non-blocking: new targets for the stiff joints (joints with stiffness 0 ignore it)."""
        t = self.core.log("ALMotion", "setAngles", names, angles, fractionMaxSpeed)
        joints = joint_names(names)
        fraction = _fraction(fractionMaxSpeed)
        with self.core.lock:
            values = self.core.checked("setAngles", joints, _as_list(angles, len(joints), "setAngles"), t)
            self.core.set_targets(joints, values, fraction)

    def changeAngles(self, names: Any, changes: Any, fractionMaxSpeed: Any) -> None:
        """Non-blocking: targets = current command angles + ``changes``."""
        t = self.core.log("ALMotion", "changeAngles", names, changes, fractionMaxSpeed)
        joints = joint_names(names)
        fraction = _fraction(fractionMaxSpeed)
        deltas = _as_list(changes, len(joints), "changeAngles")
        with self.core.lock:
            wanted = [
                float(self.core.command[self.core.index[n]]) + d for n, d in zip(joints, deltas, strict=True)
            ]
            values = self.core.checked("changeAngles", joints, wanted, t)
            self.core.set_targets(joints, values, fraction)

    def angleInterpolation(self, names: Any, angleLists: Any, timeLists: Any, isAbsolute: Any) -> None:
        """Simplified and blocking: each joint heads for its key ``k`` from time ``t_{k-1}`` on, at the
        speed that reaches it at ``t_k`` (within its velocity limit); returns once all are reached."""
        t = self.core.log("ALMotion", "angleInterpolation", names, angleLists, timeLists, isAbsolute)
        joints = joint_names(names)
        schedule: dict[str, list[tuple[float, float]]] = {}  # joint -> [(time [s], angle [rad])]
        with self.core.lock:
            for n, angles, times in zip(joints, _listify(angleLists, len(joints)),
                                        _listify(timeLists, len(joints)), strict=True):  # fmt: skip
                a = [float(v) for v in (angles if isinstance(angles, list) else [angles])]
                ts = [float(v) for v in (times if isinstance(times, list) else [times])]
                if (
                    not a
                    or len(a) != len(ts)
                    or ts[0] <= 0
                    or any(b <= c for b, c in zip(ts[1:], ts, strict=False))
                ):
                    raise ValueError(f"angleInterpolation: {n} needs one increasing positive time per angle")
                base = 0.0 if isAbsolute else float(self.core.command[self.core.index[n]])
                absolute = self.core.checked("angleInterpolation", [n] * len(a), [base + v for v in a], t)
                schedule[n] = list(zip(ts, absolute, strict=True))
        start = time.monotonic()
        started = dict.fromkeys(schedule, -1)  # index of the key each joint heads for
        while not self.core.stopping.is_set():
            elapsed = time.monotonic() - start
            with self.core.lock:
                for n, keys in schedule.items():
                    k = started[n]
                    previous = 0.0 if k < 0 else keys[k][0]
                    if k + 1 < len(keys) and elapsed >= previous:
                        tk, ak = keys[k + 1]
                        j = self.core.index[n]
                        needed = abs(ak - self.core.command[j]) / (
                            self.core.speed[j] * max(tk - elapsed, 0.01)
                        )
                        self.core.set_targets([n], [ak], min(max(float(needed), 1e-3), 1.0))
                        started[n] = k + 1
            if all(started[n] == len(keys) - 1 and elapsed >= keys[-1][0] for n, keys in schedule.items()):
                break
            time.sleep(1.0 / RATE_HZ)
        self.core.wait_reached(joints)

    def angleInterpolationWithSpeed(self, names: Any, targetAngles: Any, maxSpeedFraction: Any) -> None:
        """Blocking setAngles."""
        self.setAngles(names, targetAngles, maxSpeedFraction)
        self.core.wait_reached(joint_names(names))

    def getAngles(self, names: Any, useSensors: Any) -> list[float]:
        """Sensed angles (``useSensors`` true) or ALMotion's command angles [rad]."""
        self.core.log("ALMotion", "getAngles", names, useSensors)
        joints = joint_names(names)
        with self.core.lock:
            source = self.core.sensed if useSensors else self.core.command
            return [float(source[self.core.index[n]]) for n in joints]

    def getBodyNames(self, name: Any) -> list[str]:
        self.core.log("ALMotion", "getBodyNames", name)
        if name == "Chains":
            return list(NAOQI_CHAINS)
        return joint_names(name)

    def getJointNames(self, name: Any) -> list[str]:
        """The deprecated name of getBodyNames."""
        return self.getBodyNames(name)

    def getLimits(self, name: Any) -> list[list[float]]:
        """[[minAngle, maxAngle, maxVelocity, maxTorque], ...] [rad, rad, rad/s, N m] per joint."""
        self.core.log("ALMotion", "getLimits", name)
        return [
            [nao.JOINTS[n].lower, nao.JOINTS[n].upper, nao.JOINTS[n].velocity, nao.JOINTS[n].effort]
            for n in joint_names(name)
        ]

    def moveInit(self) -> None:
        """Harmless: the virtual NAO does not walk; logged only."""
        self.core.log("ALMotion", "moveInit")

    def stopMove(self) -> None:
        self.core.log("ALMotion", "stopMove")

    def killAll(self) -> None:
        """Stops every joint where its command is now (stiffness unchanged)."""
        self.core.log("ALMotion", "killAll")
        with self.core.lock:
            self.core.target = self.core.command.copy()

    def getSummary(self) -> str:
        self.core.log("ALMotion", "getSummary")
        core = self.core
        with core.lock:
            rows = [
                f"{n:16s} {core.stiffness[i]:4.2f} {core.command[i]:+.3f} {core.sensed[i]:+.3f}"
                for i, n in enumerate(NAOQI_BODY_NAMES)
            ]
        return "virtual NAO\nJoint            Stiff Command Sensor\n" + "\n".join(rows)


def _listify(values: Any, count: int) -> list[Any]:
    """One entry per joint: a bare value (or one joint's list) applies to one joint."""
    if count == 1 and not (isinstance(values, list) and values and isinstance(values[0], list)):
        return [values]
    items = list(values) if isinstance(values, list) else [values] * count
    if len(items) != count:
        raise ValueError(f"{len(items)} entries for {count} joints")
    return items


@qi.multiThreaded()
class ALMemory:
    """The virtual ALMemory: device keys (joints, inertial unit, FSRs in kg) and inserted data."""

    def __init__(self, core: _Core) -> None:
        self.core = core

    def getData(self, key: Any) -> Any:
        self.core.log("ALMemory", "getData", key)
        with self.core.lock:
            return _memory_value(self.core, str(key))

    def getListData(self, keys: Any) -> list[Any]:
        self.core.log("ALMemory", "getListData", keys)
        with self.core.lock:
            return [_memory_value(self.core, str(k)) for k in keys]

    def insertData(self, key: Any, value: Any) -> None:
        self.core.log("ALMemory", "insertData", key, value)
        with self.core.lock:
            self.core.memory[str(key)] = value

    def insertListData(self, items: Any) -> None:
        self.core.log("ALMemory", "insertListData", items)
        with self.core.lock:
            for key, value in items:
                self.core.memory[str(key)] = value

    def getDataListName(self) -> list[str]:
        self.core.log("ALMemory", "getDataListName")
        with self.core.lock:
            return sorted({*_device_keys(), *self.core.memory})


def _device_keys() -> list[str]:
    keys = [*INERTIAL_KEYS, *FSR_KEYS]
    keys += [f"Device/SubDeviceList/{s}Foot/FSR/TotalWeight/Sensor/Value" for s in "LR"]
    for n in NAOQI_BODY_NAMES:
        keys += [f"Device/SubDeviceList/{n}/Position/{k}/Value" for k in ("Sensor", "Actuator")]
        keys.append(f"Device/SubDeviceList/{n}/Hardness/Actuator/Value")
    return keys


def _memory_value(core: _Core, key: str) -> Any:
    state = core.state
    if key == INERTIAL_KEYS[0]:
        return float(state.torso_angle_x or 0.0)  # a backend without an IMU stands upright
    if key == INERTIAL_KEYS[1]:
        return float(state.torso_angle_y or 0.0)
    if key.startswith("Device/SubDeviceList/") and "/FSR/" in key:
        side = "left" if key.startswith("Device/SubDeviceList/LFoot") else "right"
        weight_kg = float(state.foot_force_n.get(side, 0.0)) / GRAVITY
        if "/TotalWeight/" in key:
            return weight_kg
        if key in FSR_KEYS:
            return weight_kg / len(nao.FSR_NAMES)
    parts = key.split("/")
    if len(parts) == 6 and parts[0] == "Device" and parts[2] in core.index:
        i = core.index[parts[2]]
        what = (parts[3], parts[4])
        if what == ("Position", "Sensor"):
            return float(core.sensed[i])
        if what == ("Position", "Actuator"):
            return float(core.command[i])
        if what == ("Hardness", "Actuator"):
            return float(core.stiffness[i])
    if key in core.memory:
        return core.memory[key]
    raise KeyError(f"ALMemory: no data for key {key!r}")


@qi.multiThreaded()
class ALRobotPosture:
    """The virtual ALRobotPosture: ``StandInit``, ``StandZero`` and ``Crouch``."""

    def __init__(self, core: _Core) -> None:
        self.core = core

    def goToPosture(self, postureName: Any, maxSpeedFraction: Any) -> bool:
        """Stiffens the body and moves to the posture (blocking); False for an unknown name."""
        self.core.log("ALRobotPosture", "goToPosture", postureName, maxSpeedFraction)
        posture = POSTURES.get(str(postureName))
        if posture is None:
            return False
        return self.core.go_to(posture, _fraction(maxSpeedFraction))

    def applyPosture(self, postureName: Any, maxSpeedFraction: Any) -> bool:
        return self.goToPosture(postureName, maxSpeedFraction)

    def getPosture(self) -> str:
        """The posture within 0.05 rad of the sensed angles on every joint, else ``"Unknown"``."""
        self.core.log("ALRobotPosture", "getPosture")
        return _current_posture(self.core)

    def getPostureFamily(self) -> str:
        self.core.log("ALRobotPosture", "getPostureFamily")
        return POSTURE_FAMILY.get(_current_posture(self.core), "Unknown")

    def getPostureList(self) -> list[str]:
        self.core.log("ALRobotPosture", "getPostureList")
        return list(POSTURES)

    def stopMove(self) -> None:
        self.core.log("ALRobotPosture", "stopMove")
        with self.core.lock:
            self.core.target = self.core.command.copy()


def _current_posture(core: _Core) -> str:
    with core.lock:
        sensed = core.sensed.copy()
    for name, angles in POSTURES.items():
        ref = np.clip([angles[n] for n in NAOQI_BODY_NAMES], core.lower, core.upper)
        if np.max(np.abs(sensed - ref)) < POSTURE_TOLERANCE:
            return name
    return "Unknown"


@qi.multiThreaded()
class ALAutonomousLife:
    """The virtual ALAutonomousLife: only the state (no abilities run)."""

    def __init__(self, core: _Core) -> None:
        self.core = core

    def setState(self, state: Any) -> None:
        self.core.log("ALAutonomousLife", "setState", state)
        if state not in LIFE_STATES:
            raise ValueError(f"ALAutonomousLife: unknown state {state!r}; valid: {', '.join(LIFE_STATES)}")
        with self.core.lock:
            self.core.life_state = str(state)

    def getState(self) -> str:
        self.core.log("ALAutonomousLife", "getState")
        with self.core.lock:
            return self.core.life_state


def _make_backend(physics: bool) -> Robot:
    if not physics:
        from naoteleop.robots.kinematic import KinematicRobot

        return KinematicRobot(initial=POSTURES["Crouch"])
    try:
        from naoteleop.robots.base import make_robot

        return make_robot("mujoco", initial=POSTURES["Crouch"])
    except ModuleNotFoundError as exc:
        raise BackendError(
            f"--physics needs the MuJoCo NAO (naoteleop.robots.mujoco_sim), which is not available: {exc}"
        ) from None


class VirtualNao:
    """A virtual NAO served over qi; start it with :meth:`start` (or as a context manager).

    Args:
        listen: ``tcp://HOST:PORT``; port 0 picks a free port (see :attr:`url`).
        physics: simulate with MuJoCo instead of the kinematic NAO.
        allow_remote: allow a non-loopback listen address.
        max_calls: how many calls :attr:`calls` keeps (the oldest are dropped).

    Attributes:
        calls: the received calls, oldest first (:class:`Call`).
        limit_violations: angles received outside the limits or not finite (:class:`LimitViolation`).
    """

    def __init__(
        self,
        listen: str = "tcp://127.0.0.1:0",
        physics: bool = False,
        allow_remote: bool = False,
        max_calls: int = 200_000,
    ) -> None:
        _check_listen(listen, allow_remote)
        self.listen = listen
        self.physics = physics
        self.calls: deque[Call] = deque(maxlen=max_calls)
        self.limit_violations: list[LimitViolation] = []
        self._core: _Core | None = None
        self._session: Any = None
        self._thread: threading.Thread | None = None
        self._url: str | None = None
        self._error: BaseException | None = None

    @property
    def url(self) -> str:
        """The URL clients connect to (with the actual port)."""
        if self._url is None:
            raise BackendError("the virtual NAO is not started")
        return self._url

    @property
    def running(self) -> bool:
        return self._thread is not None and self._thread.is_alive()

    def start(self) -> VirtualNao:
        if self._session is not None:
            return self
        robot = _make_backend(self.physics)
        core = _Core(robot, self.calls, self.limit_violations)
        session = qi.Session()
        try:
            session.listenStandalone(self.listen)
        except RuntimeError as exc:
            session.close()
            robot.close()
            raise BackendError(
                f"the virtual NAO cannot listen on {self.listen}: {str(exc).splitlines()[-1]} "
                "(is a virtual NAO or naoqi already running there? pick another port)"
            ) from None
        for service in (ALMotion(core), ALMemory(core), ALRobotPosture(core), ALAutonomousLife(core)):
            session.registerService(type(service).__name__, service)
        self._core, self._session = core, session
        self._url = session.endpoints()[0]
        self._thread = threading.Thread(target=self._run, name="virtual-nao-100Hz", daemon=True)
        self._thread.start()
        return self

    def _run(self) -> None:
        core = self._core
        assert core is not None
        period = 1.0 / RATE_HZ
        last = time.monotonic()
        deadline = last + period
        try:
            while not core.stopping.is_set():
                now = time.monotonic()
                if now < deadline:
                    core.stopping.wait(deadline - now)
                    continue
                dt = min(now - last, 5 * period)
                last = now
                deadline = max(deadline + period, now)
                with core.lock:
                    core.step(dt)
        except BaseException as exc:  # keep the fault for stop() and the log; stop serving
            self._error = exc
            log.error("virtual NAO simulation failed: %s", exc)

    def stop(self) -> None:
        """Stop the simulation thread and close the session (clients see a disconnection); idempotent."""
        core, self._core = self._core, None
        if core is not None:
            core.stopping.set()
        if self._thread is not None:
            self._thread.join(timeout=5.0)
            self._thread = None
        if self._session is not None:
            try:
                self._session.close()
            finally:
                self._session = None
        if core is not None:
            core.robot.close()
        # libqi objects left in reference cycles until interpreter exit, or a session still tearing
        # down its sockets then, can abort the process ("terminate called without an active
        # exception"): collect them now and give libqi a moment to finish
        gc.collect()
        time.sleep(QI_SETTLE_S)

    def __enter__(self) -> VirtualNao:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    # --- for tests ----------------------------------------------------------------------------

    def calls_to(self, method: str) -> list[Call]:
        """The logged calls whose method is ``method`` (e.g. ``"setAngles"``)."""
        return [c for c in list(self.calls) if c.method == method]

    def stiffness(self, name: str) -> float:
        core = self._require_core()
        with core.lock:
            return float(core.stiffness[core.index[name]])

    def angles(self) -> dict[str, float]:
        """The sensed angles {joint: rad} now."""
        core = self._require_core()
        with core.lock:
            return dict(zip(NAOQI_BODY_NAMES, core.sensed.tolist(), strict=True))

    @property
    def reply_delay_s(self) -> float:
        """Extra time every call waits before it is handled [s] (a slow link or a busy robot)."""
        return self._require_core().reply_delay_s

    @reply_delay_s.setter
    def reply_delay_s(self, value: float) -> None:
        if not (value >= 0.0 and math.isfinite(value)):
            raise InvalidInputError(f"reply_delay_s must be a finite number of seconds >= 0, got {value}")
        self._require_core().reply_delay_s = float(value)

    @property
    def error(self) -> BaseException | None:
        """The exception that stopped the simulation thread, if any."""
        return self._error

    def _require_core(self) -> _Core:
        if self._core is None:
            raise BackendError("the virtual NAO is not started")
        return self._core


def serve(
    listen: str, physics: bool, allow_remote: bool = False, announce: Callable[[str], None] = print
) -> None:
    """Serve a virtual NAO until Ctrl-C or SIGTERM, then stop it cleanly.

    Raises :class:`~naoteleop.errors.BackendError` if it cannot listen or (``physics``) the MuJoCo
    NAO is missing; :class:`~naoteleop.errors.InvalidInputError` for a non-loopback address
    without ``allow_remote``."""
    stop_event = threading.Event()
    previous: Any = None
    in_main = threading.current_thread() is threading.main_thread()

    def on_sigterm(signum: int, frame: FrameType | None) -> None:
        stop_event.set()

    if in_main:
        previous = signal.signal(signal.SIGTERM, on_sigterm)
    virtual = VirtualNao(listen=listen, physics=physics, allow_remote=allow_remote)
    try:
        virtual.start()
        backend = "MuJoCo" if physics else "kinematic"
        announce(
            f"virtual NAO ({backend}) serving ALMotion, ALMemory, ALRobotPosture, ALAutonomousLife at "
            f"{virtual.url}; Ctrl-C to stop"
        )
        try:
            while not stop_event.wait(0.2):
                if not virtual.running:
                    raise BackendError(f"the virtual NAO's simulation stopped: {virtual.error}")
        except KeyboardInterrupt:
            pass
    finally:
        virtual.stop()
        if in_main and previous is not None:
            signal.signal(signal.SIGTERM, previous)
    announce("virtual NAO stopped")


__all__ = [
    "POSTURES",
    "Call",
    "LimitViolation",
    "VirtualNao",
    "serve",
]
