"""The virtual ALMotion: stiffness, joint control, Cartesian control, whole-body balancer, walking.

NAOqi 2.8 method names and argument lists. Joint control and the Cartesian calls are described in
the package docstring and :mod:`~naoteleop.robots.virtual_nao.cartesian` (the Cartesian calls'
arguments and their IK: :mod:`~naoteleop.robots.virtual_nao.effectors`); the whole-body balancer
in :mod:`~naoteleop.robots.virtual_nao.wholebody`; walking in
:mod:`~naoteleop.robots.virtual_nao.locomotion`.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from naoteleop import nao
from naoteleop.nao import FloatArray
from naoteleop.robots.naoqi import NAOQI_BODY_NAMES, NAOQI_CHAINS, joint_names
from naoteleop.robots.virtual_nao import cartesian, effectors, locomotion, wholebody
from naoteleop.robots.virtual_nao.core import (
    BLOCKING_TIMEOUT_S,
    Core,
    NaoqiError,
    Schedule,
    as_list,
    check_times,
    fraction,
    listify,
    not_available,
    qi,
    served,
)
from naoteleop.robots.virtual_nao.postures import REST_SPEED, current_posture, go_to_posture

S = "ALMotion"


def _names(names: Any) -> list[str]:
    try:
        return joint_names(names)
    except Exception as exc:  # UnknownNameError: one line with the valid names
        raise NaoqiError(str(exc)) from None


@qi.multiThreaded()
class ALMotion:
    """The virtual ALMotion (NAOqi 2.8 method names and arguments)."""

    def __init__(self, core: Core) -> None:
        self.core = core
        self.walk = locomotion.Walk(core)
        self.wb = wholebody.WholeBody(core)

    # --- stiffness ---------------------------------------------------------------------------

    @served(S)
    def wakeUp(self) -> None:
        """Stiffness on; a resting (crouched) NAO stands up to StandInit through an interpolation."""
        self.core.log(S, "wakeUp")
        with self.core.lock:
            limp = self.core.stiffness <= 0.0
            self.core.command = np.where(limp, self.core.sensed, self.core.command)
            self.core.stiffness[:] = 1.0
            self.core.target = self.core.command.copy()
        if current_posture(self.core, tolerance_rad=0.15) == "Crouch":
            go_to_posture(self.core, "StandInit", REST_SPEED)

    @served(S)
    def rest(self) -> None:
        """Stop walking, go to Crouch (blocking), then stiffness 0."""
        self.core.log(S, "rest")
        self.walk.stop()
        self.wb.disable()
        go_to_posture(self.core, "Crouch", REST_SPEED)
        with self.core.lock:
            self.core.stiffness[:] = 0.0

    @served(S)
    def robotIsWakeUp(self) -> bool:
        self.core.log(S, "robotIsWakeUp")
        with self.core.lock:
            return bool(np.any(self.core.stiffness > 0.0))

    @served(S)
    def setStiffnesses(self, names: Any, stiffnesses: Any) -> None:
        self.core.log(S, "setStiffnesses", names, stiffnesses)
        self._set_stiffnesses(names, stiffnesses)

    def _set_stiffnesses(self, names: Any, stiffnesses: Any) -> None:
        joints = _names(names)
        values = as_list(stiffnesses, len(joints), "setStiffnesses")
        if not all(math.isfinite(v) for v in values):
            raise NaoqiError(f"stiffnesses must be finite, got {values}")
        with self.core.lock:
            for n, v in zip(joints, values, strict=True):
                self.core.stiffness[self.core.index[n]] = min(max(v, 0.0), 1.0)

    @served(S)
    def stiffnessInterpolation(self, names: Any, stiffnessLists: Any, timeLists: Any) -> None:
        """Simplified: waits the last time of the (first) list, then sets the final stiffnesses."""
        self.core.log(S, "stiffnessInterpolation", names, stiffnessLists, timeLists)
        joints = _names(names)
        finals = [v[-1] if isinstance(v, list) else v for v in listify(stiffnessLists, len(joints))]
        times = timeLists if isinstance(timeLists, list) else [timeLists]
        last = times[0] if times and isinstance(times[0], list) else times
        duration = float(last[-1]) if last else 0.0
        self.core.sleep_sim(min(max(duration, 0.0), BLOCKING_TIMEOUT_S))
        self._set_stiffnesses(joints, [float(v) for v in finals])

    @served(S)
    def getStiffnesses(self, names: Any) -> list[float]:
        self.core.log(S, "getStiffnesses", names)
        joints = _names(names)
        with self.core.lock:
            return [float(self.core.stiffness[self.core.index[n]]) for n in joints]

    # --- joint control -----------------------------------------------------------------------

    @served(S)
    def setAngles(self, names: Any, angles: Any, fractionMaxSpeed: Any) -> None:
        """Non-blocking: new targets for the stiff joints (joints with stiffness 0 ignore it)."""
        t = self.core.log(S, "setAngles", names, angles, fractionMaxSpeed)
        self._set_angles("setAngles", t, names, angles, fractionMaxSpeed)

    def _set_angles(self, method: str, t: int, names: Any, angles: Any, fraction_max_speed: Any) -> None:
        joints = _names(names)
        speed = fraction(fraction_max_speed)
        wanted = as_list(angles, len(joints), method)
        with self.core.lock:
            values = self.core.checked(method, joints, wanted, t)
            self.core.set_targets(joints, values, speed)

    @served(S)
    def changeAngles(self, names: Any, changes: Any, fractionMaxSpeed: Any) -> None:
        """Non-blocking: targets = current command angles + ``changes``."""
        t = self.core.log(S, "changeAngles", names, changes, fractionMaxSpeed)
        joints = _names(names)
        speed = fraction(fractionMaxSpeed)
        deltas = as_list(changes, len(joints), "changeAngles")
        with self.core.lock:
            wanted = [
                float(self.core.command[self.core.index[n]]) + d for n, d in zip(joints, deltas, strict=True)
            ]
            values = self.core.checked("changeAngles", joints, wanted, t)
            self.core.set_targets(joints, values, speed)

    @served(S)
    def angleInterpolation(self, names: Any, angleLists: Any, timeLists: Any, isAbsolute: Any) -> None:
        """Blocking: each joint passes its keys at their times (within its velocity limit)."""
        t = self.core.log(S, "angleInterpolation", names, angleLists, timeLists, isAbsolute)
        joints = _names(names)
        schedule: Schedule = {}
        with self.core.lock:
            for n, angles, times in zip(joints, listify(angleLists, len(joints)),
                                        listify(timeLists, len(joints)), strict=True):  # fmt: skip
                a = [float(v) for v in (angles if isinstance(angles, list) else [angles])]
                ts = [float(v) for v in (times if isinstance(times, list) else [times])]
                if len(a) != len(ts):
                    raise NaoqiError(f"{n}: {len(a)} angles for {len(ts)} times")
                check_times(n, ts)
                base = 0.0 if isAbsolute else float(self.core.command[self.core.index[n]])
                absolute = self.core.checked("angleInterpolation", [n] * len(a), [base + v for v in a], t)
                schedule[n] = list(zip(ts, absolute, strict=True))
        self.core.run_schedule(schedule)

    @served(S)
    def angleInterpolationWithSpeed(self, names: Any, targetAngles: Any, maxSpeedFraction: Any) -> None:
        """Blocking setAngles (a scalar, a list, or a one-element list per joint)."""
        t = self.core.log(S, "angleInterpolationWithSpeed", names, targetAngles, maxSpeedFraction)
        self._set_angles("angleInterpolationWithSpeed", t, names, targetAngles, maxSpeedFraction)
        self.core.wait_reached(_names(names))

    @served(S)
    def getAngles(self, names: Any, useSensors: Any) -> list[float]:
        """Sensed angles (``useSensors`` true) or ALMotion's command angles [rad]."""
        self.core.log(S, "getAngles", names, useSensors)
        joints = _names(names)
        with self.core.lock:
            source = self.core.sensed if useSensors else self.core.command
            return [float(source[self.core.index[n]]) for n in joints]

    @served(S)
    def killAll(self) -> None:
        """Stops every joint where its command is now (stiffness unchanged) and the walk."""
        self.core.log(S, "killAll")
        self.walk.stop()
        with self.core.lock:
            self.core.target = self.core.command.copy()

    # --- Cartesian control -------------------------------------------------------------------

    @served(S)
    def getPosition(self, name: Any, frame: Any, useSensorValues: Any) -> list[float]:
        """``[x, y, z, wx, wy, wz]`` of an effector in ``frame`` [m, rad]."""
        self.core.log(S, "getPosition", name, frame, useSensorValues)
        return cartesian.position6d(self._pose(name, frame, useSensorValues))

    @served(S)
    def getTransform(self, name: Any, frame: Any, useSensorValues: Any) -> list[float]:
        """The effector's 4 x 4 pose in ``frame``, 16 floats row by row."""
        self.core.log(S, "getTransform", name, frame, useSensorValues)
        return [float(v) for v in self._pose(name, frame, useSensorValues).reshape(-1)]

    def _pose(self, name: Any, frame: Any, use_sensors: Any) -> FloatArray:
        return effectors.pose(self.core, name, frame, use_sensors)

    @served(S)
    def setPositions(
        self, names: Any, frame: Any, position: Any, fractionMaxSpeed: Any, axisMask: Any
    ) -> None:
        """Non-blocking: each effector heads for its 6D position (the matrix IK, joint and speed
        limits); a new call interrupts the previous one."""
        self.core.log(S, "setPositions", names, frame, position, fractionMaxSpeed, axisMask)
        self._set_cartesian(names, frame, position, fractionMaxSpeed, axisMask, cartesian.transform_from_6d)

    @served(S)
    def setTransforms(
        self, names: Any, frame: Any, transform: Any, fractionMaxSpeed: Any, axisMask: Any
    ) -> None:
        """Non-blocking, as setPositions, with 12 or 16 floats (a 4 x 4 pose row by row)."""
        self.core.log(S, "setTransforms", names, frame, transform, fractionMaxSpeed, axisMask)
        self._set_cartesian(
            names, frame, transform, fractionMaxSpeed, axisMask, cartesian.transform_from_list
        )

    def _set_cartesian(
        self, names: Any, frame: Any, values: Any, speed: Any, mask: Any, parse: effectors.Parse
    ) -> None:
        effectors.set_targets(self.core, names, frame, values, speed, mask, parse)

    @served(S)
    def positionInterpolations(
        self, effectorNames: Any, frame: Any, paths: Any, axisMasks: Any, relativeTimes: Any
    ) -> None:
        """Blocking: each effector passes its 6D positions at the given times."""
        self.core.log(S, "positionInterpolations", effectorNames, frame, paths, axisMasks, relativeTimes)
        self._interpolate(effectorNames, frame, paths, axisMasks, relativeTimes, cartesian.transform_from_6d)

    @served(S)
    def transformInterpolations(
        self, effectorNames: Any, frame: Any, paths: Any, axisMasks: Any, relativeTimes: Any
    ) -> None:
        """Blocking: each effector passes its transforms (12 or 16 floats) at the given times."""
        self.core.log(S, "transformInterpolations", effectorNames, frame, paths, axisMasks, relativeTimes)
        self._interpolate(
            effectorNames, frame, paths, axisMasks, relativeTimes, cartesian.transform_from_list
        )

    def _interpolate(
        self, names: Any, frame: Any, paths: Any, masks: Any, times: Any, parse: effectors.Parse
    ) -> None:
        effectors.interpolate(self.core, names, frame, paths, masks, times, parse)

    # the deprecated single-effector forms (NAOqi 1.x scripts still use them)

    @served(S)
    def setPosition(
        self, effectorName: Any, space: Any, position: Any, fractionMaxSpeed: Any, axisMask: Any
    ) -> None:
        """Deprecated form of setPositions for one effector."""
        self.core.log(S, "setPosition", effectorName, space, position, fractionMaxSpeed, axisMask)
        self._set_cartesian(
            effectorName, space, position, fractionMaxSpeed, axisMask, cartesian.transform_from_6d
        )

    @served(S)
    def setTransform(
        self, effectorName: Any, space: Any, transform: Any, fractionMaxSpeed: Any, axisMask: Any
    ) -> None:
        """Deprecated form of setTransforms for one effector."""
        self.core.log(S, "setTransform", effectorName, space, transform, fractionMaxSpeed, axisMask)
        self._set_cartesian(
            effectorName, space, transform, fractionMaxSpeed, axisMask, cartesian.transform_from_list
        )

    @served(S)
    def changePosition(
        self, effectorName: Any, space: Any, positionChange: Any, fractionMaxSpeed: Any, axisMask: Any
    ) -> None:
        """Non-blocking: the effector's current 6D position in ``space`` plus ``positionChange``."""
        self.core.log(S, "changePosition", effectorName, space, positionChange, fractionMaxSpeed, axisMask)
        now = cartesian.position6d(self._pose(effectorName, space, False))
        change = cartesian.finite_floats(positionChange, 6, "positionChange")
        target = [a + b for a, b in zip(now, change, strict=True)]
        self._set_cartesian(
            effectorName, space, target, fractionMaxSpeed, axisMask, cartesian.transform_from_6d
        )

    @served(S)
    def positionInterpolation(
        self, effectorName: Any, space: Any, path: Any, axisMask: Any, durations: Any, isAbsolute: Any
    ) -> None:
        """Deprecated, blocking: one effector through 6D positions (relative to the current one
        unless ``isAbsolute``) at the given times."""
        self.core.log(S, "positionInterpolation", effectorName, space, path, axisMask, durations, isAbsolute)
        poses = effectors.paths_per_effector(path, 1)[0]
        if not isAbsolute:
            now = cartesian.position6d(self._pose(effectorName, space, False))
            poses = [[a + float(b) for a, b in zip(now, p, strict=True)] for p in poses]
        self._interpolate(effectorName, space, [poses], axisMask, durations, cartesian.transform_from_6d)

    @served(S)
    def transformInterpolation(
        self, effectorName: Any, space: Any, path: Any, axisMask: Any, duration: Any, isAbsolute: Any
    ) -> None:
        """Deprecated, blocking: one effector through transforms (absolute; a relative path is
        refused, as its composition is ambiguous) at the given times."""
        self.core.log(S, "transformInterpolation", effectorName, space, path, axisMask, duration, isAbsolute)
        if not isAbsolute:
            raise NaoqiError(
                "relative transform paths are not available in the virtual NAO: use isAbsolute True"
            )
        self._interpolate(
            effectorName,
            space,
            effectors.paths_per_effector(path, 1),
            axisMask,
            duration,
            cartesian.transform_from_list,
        )

    # --- whole-body balancer -----------------------------------------------------------------

    @served(S)
    def wbEnable(self, isEnabled: Any) -> None:
        self.core.log(S, "wbEnable", isEnabled)
        self.wb.enable(bool(isEnabled))

    @served(S)
    def wbFootState(self, stateName: Any, supportLeg: Any) -> None:
        self.core.log(S, "wbFootState", stateName, supportLeg)
        self.wb.foot_state(str(stateName), str(supportLeg))

    @served(S)
    def wbEnableBalanceConstraint(self, isEnable: Any, supportLeg: Any) -> None:
        self.core.log(S, "wbEnableBalanceConstraint", isEnable, supportLeg)
        self.wb.balance_constraint(bool(isEnable), str(supportLeg))

    @served(S)
    def wbGoToBalance(self, supportLeg: Any, duration: Any) -> None:
        self.core.log(S, "wbGoToBalance", supportLeg, duration)
        self.wb.go_to_balance(str(supportLeg), float(duration))

    @served(S)
    def wbEnableEffectorControl(self, effectorName: Any, isEnabled: Any) -> None:
        self.core.log(S, "wbEnableEffectorControl", effectorName, isEnabled)
        self.wb.effector_control(str(effectorName), bool(isEnabled))

    @served(S)
    def wbSetEffectorControl(self, effectorName: Any, targetCoordinate: Any) -> None:
        self.core.log(S, "wbSetEffectorControl", effectorName, targetCoordinate)
        self.wb.set_effector(str(effectorName), targetCoordinate)

    @served(S)
    def wbEnableEffectorOptimization(self, effectorName: Any, isActive: Any) -> None:
        self.core.log(S, "wbEnableEffectorOptimization", effectorName, isActive)
        self.wb.effector_optimization(str(effectorName), bool(isActive))

    # --- locomotion --------------------------------------------------------------------------

    @served(S)
    def moveInit(self) -> None:
        """Prepares the walk: StandInit if the robot is not standing there."""
        self.core.log(S, "moveInit")
        self.walk.refuse_without_gait("moveInit")
        if current_posture(self.core) != "StandInit":
            go_to_posture(self.core, "StandInit", 0.5)

    @served(S)
    def moveTo(self, *args: Any) -> None:
        """Blocking: ``moveTo(x, y, theta[, moveConfig])`` [m, m, rad] in FRAME_ROBOT, or
        ``moveTo([[x, y, theta], ...][, moveConfig])``."""
        self.core.log(S, "moveTo", *args)
        self.walk.move_to(args)

    @served(S)
    def move(self, *args: Any) -> None:
        """Non-blocking: ``move(x, y, theta[, moveConfig])`` velocities [m/s, m/s, rad/s] in FRAME_ROBOT."""
        self.core.log(S, "move", *args)
        self.walk.move(args, normalized=False)

    @served(S)
    def moveToward(self, *args: Any) -> None:
        """Non-blocking: ``moveToward(x, y, theta[, moveConfig])`` normalized velocities in [-1, 1]."""
        self.core.log(S, "moveToward", *args)
        self.walk.move(args, normalized=True)

    @served(S)
    def stopMove(self) -> None:
        self.core.log(S, "stopMove")
        self.walk.stop()

    @served(S)
    def moveIsActive(self) -> bool:
        self.core.log(S, "moveIsActive")
        return self.walk.active()

    @served(S)
    def waitUntilMoveIsFinished(self) -> None:
        self.core.log(S, "waitUntilMoveIsFinished")
        self.walk.wait_finished()

    @served(S)
    def getRobotPosition(self, useSensors: Any) -> list[float]:
        """``[x, y, theta]`` of FRAME_ROBOT in FRAME_WORLD [m, m, rad]."""
        self.core.log(S, "getRobotPosition", useSensors)
        with self.core.lock:
            return [float(v) for v in self.core.base_pose]

    @served(S)
    def getRobotVelocity(self) -> list[float]:
        """``[vx, vy, vtheta]`` in FRAME_ROBOT [m/s, m/s, rad/s]."""
        self.core.log(S, "getRobotVelocity")
        return self.walk.velocity()

    @served(S)
    def getMoveConfig(self, config: Any) -> list[list[Any]]:
        """The move config (``"Max"``, ``"Min"`` or ``"Default"``) as ``[[name, value], ...]``."""
        self.core.log(S, "getMoveConfig", config)
        return locomotion.move_config(str(config))

    # --- general tools -----------------------------------------------------------------------

    @served(S)
    def getBodyNames(self, name: Any) -> list[str]:
        self.core.log(S, "getBodyNames", name)
        if name == "Chains":
            return list(NAOQI_CHAINS)
        return _names(name)

    @served(S)
    def getJointNames(self, name: Any) -> list[str]:
        """The deprecated name of getBodyNames."""
        self.core.log(S, "getJointNames", name)
        if name == "Chains":
            return list(NAOQI_CHAINS)
        return _names(name)

    @served(S)
    def getLimits(self, name: Any) -> list[list[float]]:
        """[[minAngle, maxAngle, maxVelocity, maxTorque], ...] [rad, rad, rad/s, N m] per joint."""
        self.core.log(S, "getLimits", name)
        return [
            [nao.JOINTS[n].lower, nao.JOINTS[n].upper, nao.JOINTS[n].velocity, nao.JOINTS[n].effort]
            for n in _names(name)
        ]

    @served(S)
    def getSummary(self) -> str:
        """NAOqi's summary text: the joints' stiffness, command and sensor angles, and the tasks."""
        self.core.log(S, "getSummary")
        core = self.core
        with core.lock:
            rows = [
                f"  {n:<16}{core.stiffness[i]:>9.2f}{core.command[i]:>11.2f}{core.sensed[i]:>10.2f}"
                for i, n in enumerate(NAOQI_BODY_NAMES)
            ]
        tasks = "  Walk" if self.walk.active() else "  (none)"
        return (
            "---------------------- Model ----------------------\n"
            "  Type:                         naoH25\n  Version:                      VERSION_50\n"
            "---------------------- Joints ---------------------\n"
            "  Name              Stiffness    Command    Sensor\n" + "\n".join(rows) + "\n"
            "---------------------- Tasks ----------------------\n" + tasks + "\n"
        )


ALMOTION_NOT_SERVED: tuple[str, ...] = (
    "setFootSteps", "setFootStepsWithSpeed", "getFootSteps", "getNextRobotPosition", "getRobotPosition2D",
    "setCollisionProtectionEnabled", "getCollisionProtectionEnabled",
    "setExternalCollisionProtectionEnabled", "setFallManagerEnabled", "getFallManagerEnabled",
    "setSmartStiffnessEnabled", "getSmartStiffnessEnabled", "setBreathEnabled", "getBreathEnabled",
    "setIdlePostureEnabled", "setMoveArmsEnabled", "getMoveArmsEnabled", "angleInterpolationBezier",
    "getTaskList", "areResourcesAvailable", "killTask", "killTasksUsingResources", "killMove", "getCOM",
    "getSensorNames", "setMotionConfig", "updateTrackerTarget", "setDiagnosisEffectEnabled",
    "changeTransform", "getWalkArmsEnabled", "setWalkArmsEnabled", "setWalkTargetVelocity", "walkTo",
    "walkInit", "closeHand", "openHand", "wbSetEffectorControlNumber",
)  # fmt: skip
"""Documented ALMotion methods the virtual NAO does not serve: they answer "not available"."""

for _name in ALMOTION_NOT_SERVED:
    setattr(ALMotion, _name, not_available(S, _name))
del _name
