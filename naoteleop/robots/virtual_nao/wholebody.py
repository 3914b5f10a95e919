"""NAOqi's whole-body balancer (``wb*``), backed by naoteleop's static balance
(:class:`naoteleop.balance.Balancer`).

While ``wbEnable(True)`` and ``wbEnableBalanceConstraint(True, supportLeg)`` are on, the balance
runs each 10 ms step on the command angles and drives the legs of the support: ``"Legs"`` keeps
the centre of mass over both feet, ``"LLeg"``/``"RLeg"`` shifts it over that foot (as NAOqi's
balance constraint does); a leg whose ``wbFootState`` is ``"Free"`` is left to the client's own
commands. ``wbGoToBalance(leg, duration)`` blocks until the balance carries the robot on that leg
(or on both for ``"Legs"``). ``wbEnableEffectorControl``/``wbSetEffectorControl`` move the head
(``[wx, wy, wz]``: yaw and pitch) or an arm (``[x, y, z]`` in FRAME_ROBOT, through the Cartesian
module's IK). ``wbEnableEffectorOptimization`` is accepted: the IK already answers the target.
"""

from __future__ import annotations

import time
from typing import Any

from naoteleop import balance, nao
from naoteleop.robots.naoqi import NAOQI_BODY_NAMES
from naoteleop.robots.virtual_nao import cartesian
from naoteleop.robots.virtual_nao.core import RATE_HZ, Core, NaoqiError

SUPPORT_OF_LEG = {"Legs": "double", "LLeg": "left", "RLeg": "right"}
FOOT_STATES = ("Fixed", "Plane", "Free")
EFFECTORS = ("Head", "LArm", "RArm")
EFFECTOR_SPEED = 0.5  # fractionMaxSpeed of the whole-body effector control


def _leg(value: str, method: str) -> str:
    if value not in SUPPORT_OF_LEG:
        raise NaoqiError(f"{method}: supportLeg {value!r} is not one of {', '.join(SUPPORT_OF_LEG)}")
    return value


class WholeBody:
    """The whole-body balancer state (under ``core.lock``)."""

    def __init__(self, core: Core) -> None:
        self.core = core
        self.enabled = False
        self.balance_on = False
        self.support_leg = "Legs"
        self.foot = {"LLeg": "Fixed", "RLeg": "Fixed"}
        self.effectors: set[str] = set()
        self.optimized: set[str] = set()
        self.balancer: balance.Balancer | None = None
        self.last_support = "double"
        core.step_hooks.append(self._step)

    def _angles(self) -> dict[str, float]:
        """The measured angles (the balance's CoM feedback), hands left out."""
        sensed = self.core.sensed.tolist()
        return {n: float(v) for n, v in zip(NAOQI_BODY_NAMES, sensed, strict=True) if not n.endswith("Hand")}

    def _step(self, dt: float) -> None:  # under the lock
        if not (self.enabled and self.balance_on and self.balancer is not None):
            return
        tilt: tuple[float | None, float | None] = (None, None)
        if self.core.state.tilt is not None:
            tilt = self.core.state.tilt
        out = self.balancer.update(self._angles(), SUPPORT_OF_LEG[self.support_leg], None, *tilt)
        self.last_support = out.support
        free = {leg for leg, state in self.foot.items() if state == "Free" and self.support_leg != "Legs"}
        for name, value in out.leg_angles.items():
            if name[0] + "Leg" in free:
                continue
            i = self.core.index[name]
            if self.core.stiffness[i] > 0.0:
                self.core.command[i] = value  # the balance respects the limits and speeds itself
                self.core.target[i] = value

    def enable(self, on: bool) -> None:
        with self.core.lock:
            self.enabled = on
            if on and self.balancer is None:
                self.balancer = balance.Balancer("matrix", 1.0 / RATE_HZ)
                self.balancer.reset(self._angles())
            if not on:
                self.balancer, self.balance_on, self.support_leg = None, False, "Legs"

    def disable(self) -> None:
        self.enable(False)

    def _require(self, method: str) -> None:
        if not self.enabled:
            raise NaoqiError(f"{method}: the whole-body balancer is off: call wbEnable(True) first")

    def foot_state(self, state: str, leg: str) -> None:
        if state not in FOOT_STATES:
            raise NaoqiError(f"wbFootState: stateName {state!r} is not one of {', '.join(FOOT_STATES)}")
        _leg(leg, "wbFootState")
        with self.core.lock:
            for name in ("LLeg", "RLeg") if leg == "Legs" else (leg,):
                self.foot[name] = state

    def balance_constraint(self, on: bool, leg: str) -> None:
        _leg(leg, "wbEnableBalanceConstraint")
        self._require("wbEnableBalanceConstraint")
        with self.core.lock:
            self.balance_on, self.support_leg = on, leg

    def go_to_balance(self, leg: str, duration: float) -> None:
        _leg(leg, "wbGoToBalance")
        self._require("wbGoToBalance")
        if not duration > 0.0:
            raise NaoqiError(f"wbGoToBalance: duration must be > 0 [s], got {duration}")
        with self.core.lock:
            self.balance_on, self.support_leg = True, leg
        wanted = SUPPORT_OF_LEG[leg]
        deadline = time.monotonic() + max(duration, 0.0) / self.core.speedup + 10.0
        done = False
        while not done and not self.core.stopping.is_set() and time.monotonic() < deadline:
            time.sleep(0.01)
            with self.core.lock:  # on both legs: once recentred (the balance's "stand" phase)
                phase = self.balancer.phase if self.balancer is not None else "stand"
                done = self.last_support == wanted and (wanted != "double" or phase == "stand")
        if not done:
            raise NaoqiError(f"wbGoToBalance: the balance did not bring the robot onto {leg}")

    def effector_control(self, effector: str, on: bool) -> None:
        self._switch("wbEnableEffectorControl", self.effectors, effector, on)

    def _switch(self, method: str, switched: set[str], effector: str, on: bool) -> None:
        """Add ``effector`` to (``on``) or drop it from ``switched``."""
        if effector not in EFFECTORS:
            raise NaoqiError(f"effector {effector!r} is not one of {', '.join(EFFECTORS)}")
        self._require(method)
        with self.core.lock:
            (switched.add if on else switched.discard)(effector)

    def set_effector(self, effector: str, target: Any) -> None:
        if effector not in self.effectors:
            raise NaoqiError(f"wbSetEffectorControl: call wbEnableEffectorControl({effector!r}, True) first")
        values = cartesian.finite_floats(target, 3, f"the target of {effector}")
        with self.core.lock:
            angles = dict(zip(NAOQI_BODY_NAMES, self.core.command.tolist(), strict=True))
            base = self.core.base_pose.copy()
        if effector == "Head":  # [wx, wy, wz]: the head turns (yaw) and nods (pitch)
            joints, q = ["HeadYaw", "HeadPitch"], [values[2], values[1]]
        else:
            T = cartesian.transform_from_6d([*values, 0.0, 0.0, 0.0])
            joints = list(nao.joint_names(effector))
            q = cartesian.solve_position(effector, T, cartesian.FRAME_ROBOT, 7, angles, base).tolist()
        with self.core.lock:
            idx = [self.core.index[n] for n in joints]
            clipped = [
                min(max(v, float(self.core.lower[i])), float(self.core.upper[i]))
                for v, i in zip(q, idx, strict=True)
            ]
            self.core.set_targets(joints, clipped, EFFECTOR_SPEED)

    def effector_optimization(self, effector: str, on: bool) -> None:
        self._switch("wbEnableEffectorOptimization", self.optimized, effector, on)
