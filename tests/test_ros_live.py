"""The ROS nodes' logic without ROS (naoteleop.ros.live): frame assembly from openni tf samples,
user choice, target grouping, the tick clock, and the live driver on the kinematic NAO."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

from naoteleop import nao, retarget, sources
from naoteleop.controller import ControllerConfig
from naoteleop.errors import InvalidInputError
from naoteleop.robots.base import make_robot
from naoteleop.ros.live import (
    LiveDriver,
    OpenniRetargeting,
    SkeletonAssembler,
    TargetGrouper,
    TickClock,
    parse_openni_child,
    robot_frames,
    support_polygon_in_torso,
    target_frame,
)
from naoteleop.ros.tools import load_with_lead_in
from naoteleop.skeleton import OPENNI_JOINTS
from naoteleop.sources.bag import depth_from_canonical


def test_openni_child_names() -> None:
    assert parse_openni_child("head_1") == ("head", "1")
    assert parse_openni_child("/left_hand_12") == ("left_hand", "12")
    assert parse_openni_child("torso") == ("torso", "")
    assert parse_openni_child("camera_link") is None
    assert parse_openni_child("head_x") is None


def _feed(
    assembler: SkeletonAssembler, stamp: int, user: str, joints: tuple[str, ...] = OPENNI_JOINTS
) -> list:
    out = []
    for k, name in enumerate(joints):
        out += assembler.add(stamp + k, name, user, (1.0, float(k), 0.0))
    return out


def test_frames_close_when_complete_or_when_a_joint_repeats() -> None:
    a = SkeletonAssembler(user="1")
    frames = _feed(a, 1_000, "1")
    assert len(frames) == 1 and frames[0].stamp_ns == 1_000 and frames[0].frame.time == 0.0
    assert set(frames[0].frame.joints) == set(OPENNI_JOINTS)
    # a partial frame (no legs) closes when its first joint comes again
    upper = OPENNI_JOINTS[:9]
    assert _feed(a, 2_000_000_000, "1", upper) == []
    closed = _feed(a, 3_000_000_000, "1", upper[:1])
    assert len(closed) == 1 and set(closed[0].frame.joints) == set(upper)
    assert closed[0].frame.time == pytest.approx(2.0 - 1e-6)


def test_first_fully_tracked_user_is_followed_and_keeps_control() -> None:
    a = SkeletonAssembler()
    assert _feed(a, 0, "2", OPENNI_JOINTS[:10]) == []  # user 2 partly seen
    assert _feed(a, 10_000_000, "2", OPENNI_JOINTS[:1]) == []  # closes partial: not chosen
    got = _feed(a, 20_000_000, "1")
    assert [f.user for f in got] == ["1"] and got[0].new_person
    for k in range(1, 10):  # both fully tracked now: user 1 keeps control
        t = 20_000_000 + k * 33_000_000
        assert _feed(a, t + 1000, "2") == []
        assert [(f.user, f.new_person) for f in _feed(a, t, "1")] == [("1", False)]
    # user 1 leaves: after lost_after_s of user 2's frames, user 2 is followed (a new person)
    switched = []
    for k in range(40):
        switched += _feed(a, 400_000_000 + k * 33_000_000, "2")
    assert switched and switched[0].user == "2" and switched[0].new_person
    assert all(f.user == "2" for f in switched)


def test_replay_restart_starts_a_new_person() -> None:
    a = SkeletonAssembler()
    _feed(a, 50_000_000_000, "1")
    again = _feed(a, 10_000_000_000, "1")  # stamps went back 40 s: rosbag play started again
    assert len(again) == 1 and again[0].new_person and again[0].frame.time == 0.0


def test_bad_options_are_refused() -> None:
    with pytest.raises(InvalidInputError, match="lost_after_s"):
        SkeletonAssembler(lost_after_s=0.0)
    with pytest.raises(InvalidInputError, match="unknown target chain 'Head'"):
        TargetGrouper().add(0, "Head", (0.0, 0.0, 0.0))


def test_openni_retargeting_matches_the_batch_retargeting_in_the_depth_frame() -> None:
    """The streaming node logic on depth-frame samples (person facing the camera) gives the batch
    retarget.retarget of the canonical motion: the retargeting is body-relative."""
    motion = sources.synthetic("both-arms")
    reference = retarget.retarget(motion)
    cols = [motion.index(n) for n in OPENNI_JOINTS]
    depth = depth_from_canonical(motion.positions[:, cols], 2.5, 1.0)
    logic = OpenniRetargeting()
    start = 1_700_000_000_000_000_000
    got = []
    for i, t in enumerate(motion.times - motion.times[0]):
        stamp = start + round(float(t) * 1e9)
        for k, name in enumerate(OPENNI_JOINTS):
            got += logic.add(stamp + k, f"{name}_1", depth[i, k])
    assert len(got) == len(motion)
    for i, out in enumerate(got):
        for chain in nao.CHAINS:
            np.testing.assert_allclose(out.targets.points[chain], reference.points[chain][i], atol=1e-9)
        assert out.targets.support == reference.support[i]
        assert out.polygon_in_torso.shape[1] == 3 and len(out.polygon_in_torso) >= 4


def test_support_polygon_is_the_supporting_soles_hull() -> None:
    soles = {"LLeg": np.array([0.0, 0.05, -0.3]), "RLeg": np.array([0.0, -0.05, -0.3])}
    double = support_polygon_in_torso("double", soles)
    left = support_polygon_in_torso("left", soles)
    assert np.all(double[:, 2] == -0.3)
    assert double[:, 1].max() == pytest.approx(0.05 + nao.sole_polygon("left")[:, 1].max())
    assert double[:, 1].min() == pytest.approx(-0.05 + nao.sole_polygon("right")[:, 1].min())
    assert left[:, 1].min() > 0.0 and len(left) == 4
    with pytest.raises(Exception, match="support"):
        support_polygon_in_torso("both", soles)


def test_target_grouper_closes_complete_groups_and_partial_ones_on_a_newer_stamp() -> None:
    g = TargetGrouper()
    p = (0.1, 0.2, 0.3)
    assert g.add(100, "LArm", p) == [] and g.add(100, "RArm", p) == [] and g.add(100, "LLeg", p) == []
    closed = g.add(100, "RLeg", p)
    assert [(s, sorted(c)) for s, c in closed] == [(100, sorted(nao.CHAINS))]
    assert g.add(200, "RArm", p) == []  # the legs were not tracked in frame 200
    closed = g.add(300, "RArm", p)
    assert [(s, list(c)) for s, c in closed] == [(200, ["RArm"])]
    assert g.add(250, "LArm", p) == []  # older than the last group closed: dropped
    assert g.add(400, "LArm", (np.nan, 0.0, 0.0)) == []  # never a non-finite target
    assert g.add(100 - 5_000_000_000, "LArm", p) == []  # a replay restarted: grouping anew
    assert g.last_closed is None


def test_target_frame_marks_missing_chains_invalid_and_holds_them() -> None:
    previous = {"LLeg": np.array([0.0, 0.05, -0.3])}
    frame = target_frame(1.5, {"RArm": np.array([0.1, -0.1, 0.0])}, "double", previous)
    assert frame.is_chain_valid("RArm") and not frame.is_chain_valid("LLeg") and not frame.valid
    np.testing.assert_array_equal(frame.points["LLeg"], previous["LLeg"])
    np.testing.assert_array_equal(frame.points["LArm"], retarget.rest_target("LArm"))


def test_tick_clock_keeps_ticks_a_period_apart_and_waits_for_an_expected_frame() -> None:
    dt, period = 0.01, 1.0 / 30.0
    clock = TickClock(dt)
    t, ticks, latencies = 0.0, [], []
    arrivals = [0.003 + k * period for k in range(60)]
    pending = None
    k = 0
    while t < 2.0:
        while k < len(arrivals) and arrivals[k] <= t:  # the frame arrives during the wait
            clock.arrived(arrivals[k])
            pending = arrivals[k]
            k += 1
        due = clock.due(pending is not None)
        nxt = arrivals[k] if k < len(arrivals) else 9.0
        if due > t:
            t = min(due, nxt) if nxt > t else due
            continue
        clock.ticked(t)
        ticks.append(t)
        if pending is not None:
            latencies.append(t - pending)
            pending = None
        t += 1e-6
    gaps = np.diff(ticks)
    assert gaps.min() >= dt - 1e-9 and gaps.max() < 2.5 * dt
    assert len(ticks) > 1.5 / dt * 0.8  # close to 100 Hz
    assert np.percentile(latencies[5:], 99) < 1e-5  # once locked, a frame is ticked on at once


def test_live_driver_waits_gets_ready_tracks_holds_and_eases() -> None:
    robot = make_robot("kinematic")
    config = ControllerConfig(loss_timeout_s=0.5)
    driver = LiveDriver(robot, config, ready_s=4.0)
    with pytest.raises(InvalidInputError, match="before start"):
        driver.step(0.0)
    driver.start()
    modes = [driver.step(k * 0.01).mode for k in range(5)]
    assert modes == ["wait"] * 5
    # the person stands still 2 s (the robot takes the first posture), then raises the right arm
    motion = load_with_lead_in("synthetic:right-arm-raise", 2.0)
    retargeter = retarget.Retargeter()
    frames = [retargeter.update(f) for f in motion.frames()]
    arrive = np.asarray(motion.times) - float(motion.times[0]) + 0.05
    index = {n: i for i, n in enumerate(nao.BODY_JOINTS)}
    seen: list[str] = []
    roll = []
    t, i = 0.05, 0
    while i < len(frames):
        fresh = None
        while i < len(frames) and arrive[i] <= t + 1e-9:  # the freshest frame wins
            fresh = (t, frames[i], i)
            i += 1
        step = driver.step(t, fresh)
        seen.append(step.mode)
        roll.append(step.command[index["RShoulderRoll"]])
        assert np.all(np.isfinite(step.command))
        t += 0.01
    assert "ready" in seen and "track" in seen
    assert seen.index("ready") < seen.index("track")
    assert min(roll) < nao.STAND_INIT["RShoulderRoll"] - 0.8  # the arm rose
    for _ in range(40):  # 0.4 s without frames: hold
        seen.append(driver.step(t).mode)
        t += 0.01
    assert "hold" in seen[-40:]
    for _ in range(300):  # then ease
        seen.append(driver.step(t).mode)
        t += 0.01
    assert seen[-1] == "ease"
    arms = [index[n] for n in (*nao.joint_names("LArm"), *nao.joint_names("RArm"))]
    stand_init = np.array([nao.STAND_INIT[n] for n in nao.BODY_JOINTS])
    np.testing.assert_allclose(driver.controller.q[arms], stand_init[arms], atol=1e-6)
    driver.stop(stop_ease_s=3.0)
    assert driver.controller.at_safe_posture()  # legs too, once stopped


def test_robot_frames_match_the_urdf_at_zero() -> None:
    frames = robot_frames(dict.fromkeys(nao.BODY_JOINTS, 0.0))
    np.testing.assert_allclose(frames["l_sole"][:3, 3], [0.0, 0.05, -0.33301], atol=1e-4)
    np.testing.assert_allclose(frames["l_gripper"][:3, 3], [0.2187, 0.113, 0.08769], atol=1e-4)
    assert set(frames) == {"l_gripper", "r_gripper", "l_sole", "r_sole"}


def test_nodes_import_without_ros_and_say_where_rospy_is() -> None:
    code = (
        "import sys\n"
        "import naoteleop.ros.live, naoteleop.ros.nodes, naoteleop.ros.tools\n"
        "print(','.join(m for m in ('rospy', 'tf2_ros', 'roslib') if m in sys.modules))\n"
        "from naoteleop.ros.nodes import controller_main\n"
        "sys.exit(controller_main(['nao_controller']))\n"
    )
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert result.stdout.strip() == ""  # nothing of ROS loaded at import
    if result.returncode == 2:  # this Python has no rospy (the main .venv): a clear error
        assert "rospy" in result.stderr and ".venv-ros" in result.stderr
    else:  # pragma: no cover - a Python that sees Debian's rospy would try to reach a master
        pytest.fail(f"unexpected exit {result.returncode}: {result.stderr}")
