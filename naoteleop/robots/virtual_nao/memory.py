"""The virtual ALMemory: device keys (joints, inertial unit, foot pressure sensors) and inserted data.

Inertial unit (``Device/SubDeviceList/InertialSensor/<name>/Sensor/Value``): ``AngleX``/``AngleY``
torso roll/pitch relative to gravity [rad] (the backend's, plus the posture's pitch on the
kinematic NAO), ``AngleZ`` the heading in the world frame [rad], ``GyrX``/``GyrY``/``GyrZ`` their
rates [rad/s] (zero when still), ``AccX``/``AccY``/``AccZ`` [m/s^2] with NAO's sign convention
(about -9.81 on Z standing upright).

Foot pressure sensors (``Device/SubDeviceList/{L,R}Foot/FSR/<FrontLeft|...>/Sensor/Value`` and
``.../TotalWeight/Sensor/Value``) [kg]: with physics, the contact forces of each sole (split
equally among its four sensors); on the kinematic NAO, the robot's weight shared between the feet
and between each sole's sensors by where the centre of mass projects over the soles.

Joints: ``Device/SubDeviceList/<joint>/Position/{Sensor,Actuator}/Value`` [rad],
``.../Hardness/Actuator/Value`` (stiffness in [0, 1]).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from naoteleop import kinematics, nao
from naoteleop.robots.naoqi import FSR_KEYS, GRAVITY, NAOQI_BODY_NAMES, fsr_key
from naoteleop.robots.virtual_nao.core import Core, NaoqiError, not_available, qi, served
from naoteleop.robots.virtual_nao.postures import torso_pitch

S = "ALMemory"
IMU = "Device/SubDeviceList/InertialSensor/{}/Sensor/Value"
IMU_NAMES = ("AngleX", "AngleY", "AngleZ", "GyrX", "GyrY", "GyrZ", "AccX", "AccY", "AccZ")
TOTAL_WEIGHT = "Device/SubDeviceList/{}Foot/FSR/TotalWeight/Sensor/Value"


def device_keys() -> list[str]:
    keys = [IMU.format(n) for n in IMU_NAMES] + list(FSR_KEYS) + [TOTAL_WEIGHT.format(s) for s in "LR"]
    for n in NAOQI_BODY_NAMES:
        keys += [f"Device/SubDeviceList/{n}/Position/{k}/Value" for k in ("Sensor", "Actuator")]
        keys.append(f"Device/SubDeviceList/{n}/Hardness/Actuator/Value")
    return keys


class Inertial:
    """Angles and their rates, updated after each simulation step (under the lock)."""

    def __init__(self, core: Core) -> None:
        self.core = core
        self.angles = self._angles()
        self.rates = np.zeros(3)
        core.step_hooks.append(self._step)

    def _angles(self) -> np.ndarray:
        c = self.core
        return np.array([float(c.state.torso_angle_x or 0.0), torso_pitch(c), float(c.base_pose[2])])

    def _step(self, dt: float) -> None:
        now = self._angles()
        delta = now - self.angles
        delta[2] = (delta[2] + math.pi) % (2 * math.pi) - math.pi
        self.rates = delta / dt if dt > 0 else np.zeros(3)
        self.angles = now

    def value(self, name: str) -> float:
        ax, ay, az = self.angles.tolist()
        if name.startswith("Angle"):
            return float({"AngleX": ax, "AngleY": ay, "AngleZ": az}[name])
        if name.startswith("Gyr"):
            return float(self.rates["XYZ".index(name[-1])])
        acc = {
            "AccX": GRAVITY * math.sin(ay),
            "AccY": -GRAVITY * math.sin(ax) * math.cos(ay),
            "AccZ": -GRAVITY * math.cos(ax) * math.cos(ay),
        }
        return float(acc[name])


def kinematic_fsr_kg(core: Core) -> dict[str, float]:
    """{FSR key: kg} of the kinematic NAO: the weight shared by where the CoM is over the soles."""
    angles = {n: float(v) for n, v in zip(NAOQI_BODY_NAMES, core.sensed.tolist(), strict=True)}
    com = kinematics.com(angles)
    out: dict[str, float] = {}
    soles = {
        s: kinematics.fk_matrix(f"{s}Leg", [angles[n] for n in nao.joint_names(f"{s}Leg")]) for s in "LR"
    }
    y_l, y_r = soles["L"][1, 3], soles["R"][1, 3]
    share_left = min(max((com[1] - y_r) / (y_l - y_r), 0.0), 1.0) if y_l != y_r else 0.5
    for side, share in (("L", share_left), ("R", 1.0 - share_left)):
        local = np.linalg.inv(soles[side]) @ np.append(com, 1.0)
        polygon = nao.sole_polygon(
            "left" if side == "L" else "right"
        )  # FrontLeft, RearLeft, RearRight, FrontRight
        xs, ys = polygon[:, 0], polygon[:, 1]
        front = min(max((local[0] - xs.min()) / (xs.max() - xs.min()), 0.0), 1.0)
        left = min(max((local[1] - ys.min()) / (ys.max() - ys.min()), 0.0), 1.0)
        if 0.05 < share < 0.95:  # on both feet each sole presses about evenly across its width
            left = 0.5
        weight = nao.TOTAL_MASS * share
        for sensor, (x, y) in zip(nao.FSR_NAMES, polygon.tolist(), strict=True):
            fx = front if x >= xs.mean() else 1.0 - front
            fy = left if y >= ys.mean() else 1.0 - left
            out[fsr_key(side, sensor)] = float(weight * fx * fy)
    return out


def memory_value(core: Core, inertial: Inertial, key: str) -> Any:
    """The value of ``key`` now (under the lock); NaoqiError for a key nobody inserted."""
    parts = key.split("/")
    if key.startswith("Device/SubDeviceList/InertialSensor/") and len(parts) == 6 and parts[3] in IMU_NAMES:
        return inertial.value(parts[3])
    if (
        key.startswith("Device/SubDeviceList/")
        and "/FSR/" in key
        and (key in FSR_KEYS or "/TotalWeight/" in key)
    ):
        side = parts[2][0]
        if not core.robot.has_contacts:  # the kinematic NAO: from where the CoM is
            values = kinematic_fsr_kg(core)
        else:
            values = {}
            for s, name in (("L", "left"), ("R", "right")):
                kg = float(core.state.foot_force_n.get(name, 0.0)) / GRAVITY
                values.update({fsr_key(s, sensor): kg / len(nao.FSR_NAMES) for sensor in nao.FSR_NAMES})
        if "/TotalWeight/" in key:
            return float(sum(values[fsr_key(side, s)] for s in nao.FSR_NAMES))
        return values[key]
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
    raise NaoqiError(f"no data for key {key!r}")


@qi.multiThreaded()
class ALMemory:
    """The virtual ALMemory (NAOqi 2.8 method names and arguments)."""

    def __init__(self, core: Core) -> None:
        self.core = core
        self.inertial = Inertial(core)

    @served(S)
    def getData(self, key: Any) -> Any:
        self.core.log(S, "getData", key)
        with self.core.lock:
            return memory_value(self.core, self.inertial, str(key))

    @served(S)
    def getListData(self, keys: Any) -> list[Any]:
        self.core.log(S, "getListData", keys)
        with self.core.lock:
            return [memory_value(self.core, self.inertial, str(k)) for k in keys]

    @served(S)
    def insertData(self, key: Any, value: Any) -> None:
        self.core.log(S, "insertData", key, value)
        self._store([(key, value)])

    @served(S)
    def insertListData(self, items: Any) -> None:
        self.core.log(S, "insertListData", items)
        self._store(items)

    def _store(self, items: Any) -> None:
        with self.core.lock:
            for key, value in items:
                self.core.memory[str(key)] = value

    @served(S)
    def raiseEvent(self, name: Any, value: Any) -> None:
        """Stores the value under the event's name (no subscriber is called)."""
        self.core.log(S, "raiseEvent", name, value)
        self._store([(name, value)])

    @served(S)
    def declareEvent(self, name: Any) -> None:
        self.core.log(S, "declareEvent", name)

    @served(S)
    def removeData(self, key: Any) -> None:
        self.core.log(S, "removeData", key)
        with self.core.lock:
            self.core.memory.pop(str(key), None)

    @served(S)
    def getDataListName(self) -> list[str]:
        self.core.log(S, "getDataListName")
        with self.core.lock:
            return sorted({*device_keys(), *self.core.memory})

    @served(S)
    def getDataList(self, filter: Any) -> list[str]:
        """The keys that contain ``filter``."""
        self.core.log(S, "getDataList", filter)
        with self.core.lock:
            return sorted(k for k in {*device_keys(), *self.core.memory} if str(filter) in k)


ALMEMORY_NOT_SERVED: tuple[str, ...] = (
    "subscribeToEvent", "unsubscribeToEvent", "subscribeToMicroEvent", "unsubscribeToMicroEvent",
    "subscriber", "getDataOnChange", "getEventHistory", "getEventList", "getMicroEventList",
    "getSubscribers", "getType", "getTimestamp", "getDataPtr", "setDescription", "getDescriptionList",
)  # fmt: skip
"""Documented ALMemory methods the virtual NAO does not serve: they answer \"not available\"."""

for _name in ALMEMORY_NOT_SERVED:
    setattr(ALMemory, _name, not_available(S, _name))
del _name
