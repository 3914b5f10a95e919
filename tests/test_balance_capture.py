"""The capture-point balance (issue 9): a one-leg stand from real motion lifts the swing sole at the
person's tempo in MuJoCo, a foot glitch lifts nothing, the planned shift keeps its bounds.

The robot's lift is read from MuJoCo's own sole geometry (``MujocoRobot.sole_height``: the sole
site's corners in the world), the person's from the clip's ankles: neither is the controller's
own bookkeeping."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from naoteleop import controller
from naoteleop.balance.capture import ShiftPlan
from naoteleop.skeleton import Motion
from naoteleop.sources import load

ROOT = Path(__file__).resolve().parents[1]
ONE_LEG = ROOT / "data" / "corpus" / "biped_one_leg.bvh"  # 0.8 s stands on the left leg (a step's pose)
LIFT_M = 0.01
"""The swing sole counts as lifted 10 mm above the floor (as bench/real_motion.py counts it)."""


def _person_lift_s(motion: Motion) -> float:
    """Time [s] (from the clip's start) at which the person's right ankle first rises 5 % of the
    leg length above the left one."""
    dz = motion.joint("right_foot")[:, 2] - motion.joint("left_foot")[:, 2]
    leg = motion.leg_length()
    times = np.asarray(motion.times) - float(motion.times[0])
    return float(times[np.argmax(dz > 0.05 * leg)])


def _mujoco_run(
    motion: Motion, servo: dict[str, float] | None = None, **config: Any
) -> tuple[dict[str, Any], list[tuple[float, float]], float]:
    """(metrics, [(t, MuJoCo's right sole height [m])] per tick, the torso's height at the end [m]);
    ``servo``: :class:`MujocoRobot` gain keywords (``leg_kp`` ...) other than the model's."""
    from naoteleop.robots.mujoco_sim import MujocoRobot

    robot = MujocoRobot(**(servo or {}))
    heights: list[tuple[float, float]] = []

    def watch(event: controller.TickEvent) -> None:
        heights.append((event.t, robot.sole_height("right")))

    log = controller.run(
        motion,
        robot,
        controller.ControllerConfig(**config),
        controller.RunOptions(on_tick=watch),
    )
    return controller.run_metrics(log), heights, float(robot.data.xpos[robot.model.body("torso").id][2])


@pytest.mark.parametrize("solver", ["dq", "matrix"])
def test_a_one_leg_stand_lifts_the_swing_sole_within_half_a_second(solver: str) -> None:
    motion = load(str(ONE_LEG))
    motion = motion[: int(np.searchsorted(motion.times, motion.times[0] + 3.5))]  # the first stand
    person = _person_lift_s(motion)
    metrics, heights, torso_z = _mujoco_run(motion, solver=solver)
    lifted = [t for t, h in heights if h > LIFT_M and t >= person - 0.3]
    assert lifted, (
        f"{solver}: the swing sole never rose {1000 * LIFT_M:.0f} mm (person lifted at {person:.2f} s)"
    )
    latency = lifted[0] - person
    assert latency <= 0.5, f"{solver}: the sole left the floor {latency:.2f} s after the person's ankle"
    assert metrics["fell"] is False and torso_z > 0.28
    # metrics.json says the same (FK of the measured joints against MuJoCo's sole: within 2 ticks)
    reported = metrics["lift_latency_s"]
    assert isinstance(reported, list) and len(reported) == 1 and reported[0] is not None
    assert abs(reported[0] - latency) <= 0.025
    assert metrics["refused_lifts"] == 0


def test_the_seeds_static_balance_misses_that_lift() -> None:
    """The seed's balance (still selectable) shifts too slowly for the same stand: the sole stays
    down and the lift counts as refused (what the test above would see without the capture
    method)."""
    motion = load(str(ONE_LEG))
    motion = motion[: int(np.searchsorted(motion.times, motion.times[0] + 3.5))]
    metrics, heights, _ = _mujoco_run(motion, solver="dq", balance_method="static")
    assert max(h for _, h in heights) < LIFT_M
    assert metrics["lift_latency_s"] == [None] and metrics["refused_lifts"] == 1
    assert metrics["fell"] is False


def test_a_three_frame_foot_glitch_lifts_nothing() -> None:
    """A 1-3 frame glitch of one foot (as Kinect gives) while the person stands: the right ankle
    jumps 9 cm up for 3 frames at 60 Hz (5.4 m/s: no jump for the joint guard; above the
    support detector's raise threshold), twice. MuJoCo's right sole never leaves the floor and
    no lift is counted, although the CoM may start toward the other foot."""
    motion = load(str(ONE_LEG))
    stand = motion[: int(np.searchsorted(motion.times, motion.times[0] + 1.4))]  # before the stand
    positions = np.array(stand.positions)
    foot = stand.joint_names.index("right_foot")
    for start in (30, 60):
        positions[start : start + 3, foot, 2] += 0.09
    glitched = stand.replace(positions=positions)
    metrics, heights, torso_z = _mujoco_run(glitched, solver="dq")
    assert max(h for _, h in heights) < 0.005
    assert metrics["lift_latency_s"] == [] and metrics["fell"] is False and torso_z > 0.28


def test_the_planned_shift_keeps_its_accelerations_and_arrives_at_rest() -> None:
    plan = ShiftPlan((0.0, -0.05), (0.03, 0.004), t0=1.0, accel=1.5, decel=0.6, max_speed=0.2)
    dt = 1e-3
    t = np.arange(0.9, 1.0 + plan.duration + 0.1, dt)
    xy = np.array([plan.at(float(k))[:2] for k in t])
    velocity = np.diff(xy, axis=0) / dt
    speed = np.linalg.norm(velocity, axis=1)
    accel = np.diff(speed) / dt
    assert np.allclose(xy[0], (0.0, -0.05)) and np.allclose(xy[-1], (0.03, 0.004))
    assert speed.max() <= 0.2 + 1e-6
    assert accel.max() <= 1.5 * 1.02 and accel.min() >= -0.6 * 1.02
    assert speed[-50:].max() < 1e-9  # at rest after the plan
    reported = np.array([math.hypot(*plan.at(float(k))[2:]) for k in t[:-1]])
    assert np.allclose(reported, speed, atol=2e-3)  # at() reports the velocity it moves at


def test_cmu_01_01_jumps_end_standing() -> None:
    """CMU 01_01 (jumps forward, then a turn; 23 s) with the dq solver: the seed's static balance
    lets the MuJoCo NAO fall (at 14.3 s on this machine); with the capture balance (the arms slowed as the
    capture point nears the edge, the soles giving way with the rocking) it ends standing: no
    fall in the run, and MuJoCo's torso still 0.28 m up after the stop."""
    motion = load(str(ROOT / "data" / "corpus" / "cmu_01_01.bvh"))
    metrics, _, torso_z = _mujoco_run(motion, solver="dq")
    assert metrics["fell"] is False, metrics.get("fall_reason")
    assert torso_z > 0.28


@pytest.mark.parametrize("servo", [{"leg_kp": 1.5 * 150.0}, {"leg_kv": 0.5 * 3.0}])
def test_fast_jumps_end_standing_with_other_leg_servos(servo: dict[str, float]) -> None:
    """CMU 01_01 at twice its speed (the corpus' mixamo_01_01_fast) on a MuJoCo NAO whose leg
    servos are 1.5x stiffer or half as damped as the model's: a real NAO's servos are not the
    simulated ones. With the soles giving way to the rocking on both feet only as much as on one
    (``double_tilt_p_gain`` = ``tilt_p_gain`` = -0.5), the rocking grew over four swings and tipped
    it over (at 5.2 s and 4.3 s); with the default -0.7 it ends standing."""
    from naoteleop.robots import mujoco_model

    assert (mujoco_model.LEG_KP, mujoco_model.LEG_KV) == (150.0, 3.0)  # the factors above
    motion = load(str(ROOT / "data" / "corpus" / "mixamo_01_01_fast.bvh"))
    metrics, _, torso_z = _mujoco_run(motion, servo, solver="dq")
    assert metrics["fell"] is False, metrics.get("fall_reason")
    assert torso_z > 0.28


def test_the_arms_momentum_compensation_keeps_fast_jumps_standing(monkeypatch: pytest.MonkeyPatch) -> None:
    """CMU 01_01 at twice its speed (mixamo_01_01_fast: jumps with both arms swinging) on the
    MuJoCo NAO as modelled, dq. With the balance's compensation of the arms' fast motion switched
    off (the feet no longer move with the arms' CoM share), the arms' reaction rocks the robot
    (measured: 17 degrees of tilt; it fell at about 10 s before the arms' plan counted gravity,
    the other joints' pull and friction in its torque limits), and the tilt safety, which slows
    the arms past 4.9 degrees, leaves them far behind (191 mm); with it, the tilt stays under half
    of that (3.4 degrees), the run ends standing and both arms stay within 80 mm of their targets
    (MuJoCo's measured joints, the run's own metrics)."""
    from naoteleop.balance.balancer import Balancer

    motion = load(str(ROOT / "data" / "corpus" / "mixamo_01_01_fast.bvh"))
    metrics, _, torso_z = _mujoco_run(motion, solver="dq")
    assert metrics["fell"] is False, metrics.get("fall_reason")
    assert torso_z > 0.28
    worst = max(metrics["chains"][c]["max_error_m"] for c in ("LArm", "RArm"))
    assert worst < 0.08, worst
    monkeypatch.setattr(Balancer, "_compensate_arms", lambda self, angles, rows: None)
    uncompensated, _, _ = _mujoco_run(motion, solver="dq")
    assert uncompensated["max_torso_tilt_deg"] > 2.0 * metrics["max_torso_tilt_deg"], (
        uncompensated["max_torso_tilt_deg"], metrics["max_torso_tilt_deg"],
    )  # fmt: skip
    assert max(uncompensated["chains"][c]["max_error_m"] for c in ("LArm", "RArm")) > 0.08
