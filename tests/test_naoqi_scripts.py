"""NAOqi client scripts written as for a real NAO (tests/naoqi_scripts, in the style of NAOqi's
documentation examples) run unchanged, each in its own process, against the virtual NAO: kinematic
and with physics; the effects they observe are checked here against NAO's documented behaviour."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

qi = pytest.importorskip("qi")

from naoteleop import nao  # noqa: E402
from naoteleop.robots.virtual_nao import VirtualNao  # noqa: E402
from tests.test_virtual_nao import DOCUMENTED_BODY  # noqa: E402

SCRIPTS = Path(__file__).resolve().parent / "naoqi_scripts"
MASS_KG = 5.3054  # the NaoH25V50 URDF's total mass (typed here: an independent reference)
SPEEDUP = 3.0  # simulated seconds per wall-clock second


def one_line(text: str) -> bool:
    return "\n" not in text.strip() and "Traceback" not in text and "At:" not in text


@pytest.fixture(scope="module")
def kinematic() -> Iterator[VirtualNao]:
    with VirtualNao(speedup=SPEEDUP) as server:
        yield server


def run_script(name: str, server: VirtualNao, timeout_s: float = 120.0) -> dict[str, Any]:
    result = subprocess.run(
        [sys.executable, str(SCRIPTS / name), "--url", server.url],
        capture_output=True, text=True, timeout=timeout_s,
    )  # fmt: skip
    assert result.returncode == 0, result.stdout + result.stderr
    lines = [line for line in result.stdout.splitlines() if line.startswith("{")]
    assert lines, result.stdout + result.stderr
    return dict(json.loads(lines[-1]))


def distance(a: list[float], b: list[float]) -> float:
    return math.dist(a[:3], b[:3])


def test_cartesian_script_kinematic(kinematic: VirtualNao) -> None:
    out = run_script("cartesian.py", kinematic)
    assert distance(out["back"], out["start"]) < 0.002  # positionInterpolations ended at its last pose
    assert out["reached"] and distance(out["final"], out["target"]) < 0.002
    T = out["transform"]
    assert [T[3], T[7], T[11]] == pytest.approx(out["final"][:3], abs=1e-9) and T[12:] == [0, 0, 0, 1]
    assert 0.2 < out["torso_in_robot"][2] < 0.4  # the torso above the floor between the feet
    assert out["in_robot"][2] == pytest.approx(out["torso_in_robot"][2] + out["final"][2], abs=0.01)
    setpositions = kinematic.calls_to("setPositions")[-1]
    assert setpositions.args[0] == "RArm" and setpositions.args[1] == 0 and setpositions.args[4] == 7
    assert not kinematic.limit_violations


def test_walk_script_kinematic(kinematic: VirtualNao) -> None:
    out = run_script("walk.py", kinematic)
    assert out["refused"] is None
    dx = [a - b for a, b in zip(out["after_move_to"], out["start"], strict=True)]
    assert dx == pytest.approx([0.5, 0.0, 0.0], abs=1e-3)  # moveTo(0.5, 0, 0) walked half a metre
    assert out["after_turn"][2] - out["after_move_to"][2] == pytest.approx(math.pi / 2, abs=1e-3)
    assert 0.05 < out["velocity"][0] <= 0.1 + 1e-9  # NAO's default top speed: 0.04 m x 2.5 steps/s
    assert out["active"] is True and out["stopped"] is False


def test_sensor_script_kinematic(kinematic: VirtualNao) -> None:
    out = run_script("sensors.py", kinematic)
    imu = out["inertial"]
    assert [imu[k] for k in ("AngleX", "AngleY", "GyrX", "GyrY", "GyrZ", "AccX", "AccY")] == [0.0] * 7
    assert imu["AccZ"] == pytest.approx(-9.81, abs=0.01)  # NAO's convention, upright and still
    assert sum(out["fsr"]) == pytest.approx(MASS_KG, rel=0.02) and min(out["fsr"]) > 0.0
    assert sum(out["total"]) == pytest.approx(MASS_KG, rel=0.02)
    assert out["total"][0] == pytest.approx(out["total"][1], rel=0.05)  # StandInit: the CoM between the feet
    assert out["elbow_sensor"] == out["elbow_angle"] and out["stiffness"] == 1.0
    assert len(out["listed"]) == 9 and all("InertialSensor" in k for k in out["listed"])
    assert one_line(out["missing"]) and out["missing"].startswith("ALMemory.getData: no data for key")


def test_posture_script_kinematic(kinematic: VirtualNao) -> None:
    out = run_script("postures.py", kinematic)
    assert out["before"] == {"posture": "Crouch", "awake": False}  # a NAO starts resting
    assert out["woken"] == "StandInit"  # wakeUp stood it up
    results = out["results"]
    assert set(results) == {
        "Stand",
        "StandInit",
        "StandZero",
        "Crouch",
        "Sit",
        "SitRelax",
        "LyingBelly",
        "LyingBack",
    }
    for name, r in results.items():
        assert r["ok"] is True and r["posture"] == name, name
    families = {n: r["family"] for n, r in results.items()}
    assert families["Crouch"] == "Crouching" and families["SitRelax"] == "Sitting"
    assert families["LyingBack"] == "LyingBack" and families["StandZero"] == "Standing"
    zero = dict(zip(out["names"], results["StandZero"]["angles"], strict=True))
    for joint, angle in zero.items():  # documented: every joint at zero (the elbows at their nearest limit)
        expected = {
            "LElbowRoll": nao.JOINTS["LElbowRoll"].upper,
            "RElbowRoll": nao.JOINTS["RElbowRoll"].lower,
        }
        assert angle == pytest.approx(expected.get(joint, 0.0), abs=1e-6), joint
    init = dict(zip(out["names"], results["StandInit"]["angles"], strict=True))
    assert init["LKneePitch"] == pytest.approx(nao.STAND_INIT["LKneePitch"], abs=1e-6)
    assert out["names"] == DOCUMENTED_BODY and out["unknown"] is False and out["rested"] == "Crouch"
    assert "Crouching" in out["families"] and "LyingBelly" in out["families"]


def test_wholebody_script_kinematic(kinematic: VirtualNao) -> None:
    out = run_script("wholebody.py", kinematic)
    left, right = out["on_left"]
    assert left > 0.9 * (left + right)  # the balance put the CoM over the left sole
    assert out["lifted"][0] > 0.9 * sum(out["lifted"])
    left, right = out["both"]
    assert 0.3 < left / (left + right) < 0.7  # back on both feet
    assert out["family"] == "Standing" and abs(out["tilt"]) < 1e-9


def test_argument_forms_and_errors(kinematic: VirtualNao) -> None:
    out = run_script("teleop_forms.py", kinematic)
    assert out["shoulder"] == pytest.approx(0.5, abs=1e-6)  # a list per joint was accepted
    assert out["head"] == [0.8, 0.8]
    errors = out["errors"]
    assert all(one_line(e) for e in errors.values())
    assert errors["bad_joint"].startswith("ALMotion.setAngles:") and "RShoulderPinch" in errors["bad_joint"]
    assert "fractionMaxSpeed" in errors["bad_speed"]
    assert errors["not_served"] == (
        "ALMotion.setFootSteps is not available in the virtual NAO (see the README's method table)"
    )
    assert "Stiffness" in out["summary"] and "RShoulderPitch" in out["summary"]


# --- with physics (the MuJoCo NAO): a fresh robot per script ---------------------------------


@pytest.fixture
def physics() -> Iterator[VirtualNao]:
    with VirtualNao(physics=True, speedup=SPEEDUP) as server:
        yield server


def angle_y(session: Any) -> float:
    return float(
        session.service("ALMemory").getData("Device/SubDeviceList/InertialSensor/AngleY/Sensor/Value")
    )


def test_physics_nao_rests_crouched_alone_then_wakes_up_and_rests(physics: VirtualNao) -> None:
    """A NAO starts crouched with its motors off and stays there (30 s of simulated time with no
    client); wakeUp stands it up, rest crouches it again, and it stays there."""
    session = qi.Session()
    session.connect(physics.url)
    try:
        motion, posture = session.service("ALMotion"), session.service("ALRobotPosture")
        samples = []
        while physics.clock_s < 30.0:
            samples.append(angle_y(session))
            physics._require_core().stopping.wait(0.25)
        assert posture.getPosture() == "Crouch" and motion.robotIsWakeUp() is False
        assert max(motion.getStiffnesses("Body")) == 0.0
        assert max(abs(a) for a in samples) < 0.15  # still crouched, not lying (|AngleY| ~ 1.5 rad)
        motion.wakeUp()
        assert posture.getPosture() == "StandInit" and abs(angle_y(session)) < 0.1
        assert posture.goToPosture("Stand", 1.0) is True  # maxSpeedFraction is a maximum
        motion.rest()
        assert posture.getPosture() == "Crouch" and max(motion.getStiffnesses("Body")) == 0.0
        t = physics.clock_s
        while physics.clock_s < t + 5.0:
            physics._require_core().stopping.wait(0.25)
        assert posture.getPosture() == "Crouch" and abs(angle_y(session)) < 0.15
    finally:
        session.close()
    assert physics.error is None


def test_cartesian_script_physics(physics: VirtualNao) -> None:
    out = run_script("cartesian.py", physics)
    assert distance(out["back"], out["start"]) < 0.01
    assert distance(out["final"], out["target"]) < 0.01  # the servos' sag is a few millimetres


def test_walk_script_physics_is_refused_in_one_line(physics: VirtualNao) -> None:
    out = run_script("walk.py", physics)
    assert one_line(out["refused"]) and "not available with --physics" in out["refused"]
    assert out["family"] == "Standing"


def test_sensor_script_physics(physics: VirtualNao) -> None:
    out = run_script("sensors.py", physics)
    imu = out["inertial"]
    assert max(abs(imu[k]) for k in ("GyrX", "GyrY", "GyrZ")) < 0.05  # still: no rotation rate
    assert imu["AccZ"] == pytest.approx(-9.81, abs=0.3) and abs(imu["AngleY"]) < 0.1
    assert sum(out["total"]) == pytest.approx(MASS_KG, rel=0.1)  # the contact forces carry the robot


def test_posture_script_physics_tells_the_truth(physics: VirtualNao) -> None:
    out = run_script("postures.py", physics)
    assert out["before"] == {"posture": "Crouch", "awake": False} and out["woken"] == "StandInit"
    results = out["results"]
    for name in ("Stand", "StandInit", "StandZero", "Crouch"):
        assert results[name]["ok"] is True and results[name]["posture"] == name, name
    for name, r in results.items():  # every answer is honest: True only where the robot is
        assert r["ok"] == (r["posture"] == name), (name, r["ok"], r["posture"])


def test_wholebody_script_physics(physics: VirtualNao) -> None:
    out = run_script("wholebody.py", physics)
    left, right = out["on_left"]
    assert left > 0.7 * (left + right)  # the balance moved the weight onto the left foot
    assert out["lifted"][1] < 0.05 * sum(out["lifted"])  # the right foot in the air
    assert min(out["both"]) > 0.1 * sum(out["both"])  # and back on both feet
    assert out["family"] == "Standing" and abs(out["tilt"]) < 0.1  # upright at the end
