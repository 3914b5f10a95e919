"""End to end over the NAOqi protocol: `naoteleop run ... --backend naoqi` against a virtual NAO
served on a free loopback port moves its right arm, after waking it, with no command outside the
limits."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np

from naoteleop import nao
from naoteleop.robots.virtual_nao import VirtualNao


def test_cli_run_teleoperates_a_naoqi_endpoint(virtual: VirtualNao, tmp_path: Path) -> None:
    result = subprocess.run(
        [
            sys.executable, "-m", "naoteleop.cli", "run", "--source", "synthetic:right-arm-raise",
            "--backend", "naoqi", "--url", virtual.url, "--out", str(tmp_path), "--quiet",
        ],
        capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    assert result.returncode == 0, result.stderr
    calls = list(virtual.calls)
    methods = [c.method for c in calls]
    assert "wakeUp" in methods and "setAngles" in methods
    assert methods.index("wakeUp") < methods.index("setAngles")
    assert not virtual.limit_violations

    # every angle on the wire is inside the URDF limits, and the right arm was raised sideways
    roll = []
    for call in calls:
        if call.method != "setAngles":
            continue
        names, angles = call.args[0], call.args[1]
        names = [names] if isinstance(names, str) else list(names)
        angles = [angles] if isinstance(angles, float) else list(angles)
        for name, angle in zip(names, angles, strict=True):
            joint = nao.JOINTS[name]
            assert joint.lower <= angle <= joint.upper, (name, angle)
            if name == "RShoulderRoll":
                roll.append(angle)
        assert 0.0 < float(call.args[2]) <= 1.0  # fractionMaxSpeed
    assert min(roll) < -1.0  # arm out to the side (RShoulderRoll down to its -1.33 rad limit)
    # the first command starts from the woken robot (StandInit), not from its crouch before
    first = next(c for c in calls if c.method == "setAngles")
    sent = dict(zip(first.args[0], first.args[1], strict=True))
    for name in ("LKneePitch", "RKneePitch", "LHipPitch", "LAnklePitch"):
        assert abs(sent[name] - nao.STAND_INIT[name]) < 0.05, name
    assert np.mean(np.abs(roll[:5])) < 0.6  # it started by the body
    metrics = json.loads((tmp_path / "metrics.json").read_text())
    assert metrics["backend"] == "naoqi" and metrics["limit_violations"] == 0
    assert metrics["velocity_violations"] == 0
    # the run ended by resting the robot
    assert "rest" in methods[methods.index("setAngles") :]


def test_solver_naoqi_sends_the_arms_to_setpositions(tmp_path: Path) -> None:
    """The seed's first method: `--solver naoqi` sends each arm target to ALMotion.setPositions
    (FRAME_TORSO, position only) against `naoteleop virtual-nao` in its own process."""
    from tests.virtual_nao_process import read_calls, virtual_nao_process

    with virtual_nao_process(tmp_path) as (url, log):
        result = subprocess.run(
            [
                sys.executable, "-m", "naoteleop.cli", "run", "--source", "synthetic:right-arm-raise",
                "--backend", "naoqi", "--solver", "naoqi", "--url", url, "--out", str(tmp_path / "out"),
                "--quiet",
            ],
            capture_output=True, text=True, timeout=180,
        )  # fmt: skip
        assert result.returncode == 0, result.stderr
    calls = read_calls(log)
    methods = [c["method"] for c in calls]
    motion = [m for m in methods if m in ("wakeUp", "setAngles", "setPositions", "rest")]
    assert motion[0] == "wakeUp" and motion[-1] == "rest"
    positions = [c["args"] for c in calls if c["method"] == "setPositions"]
    assert len(positions) > 100
    for chain, frame, target, fraction, mask in positions:
        assert chain in ("LArm", "RArm") and frame == 0 and mask == 7  # FRAME_TORSO, AXIS_MASK_VEL
        assert len(target) == 6 and target[3:] == [0.0, 0.0, 0.0] and 0.0 < fraction <= 0.3
    # while tracking, the arms' joints are not also sent by setAngles (that would fight the IK); the
    # server handles calls on several threads, so the last setPositions may be logged just after the
    # first setAngles of the final ease: only that boundary may mix
    first, last = methods.index("setPositions"), len(methods) - 1 - methods[::-1].index("setPositions")
    arm = {"RShoulderRoll", "RShoulderPitch", "RElbowRoll"}
    arm_angles = [
        i for i in range(first, last) if methods[i] == "setAngles" and arm & set(calls[i]["args"][0])
    ]
    assert len(arm_angles) <= 2 and all(
        calls[last]["time_ns"] - calls[i]["time_ns"] < 0.1e9 for i in arm_angles
    )
    # the right hand's target rose (the synthetic raise: sideways, up to shoulder height) ...
    right_z = [t[2] for chain, _, t, _, _ in positions if chain == "RArm"]
    right_y = [t[1] for chain, _, t, _, _ in positions if chain == "RArm"]
    assert max(right_z) - right_z[0] > 0.1 and min(right_y) < -0.2
    # ... and the robot's measured arm (getAngles from the server) followed it within centimetres
    metrics = json.loads((tmp_path / "out" / "metrics.json").read_text())
    assert metrics["solver"] == "naoqi" and metrics["backend"] == "naoqi"
    assert metrics["chains"]["RArm"]["rms_error_m"] < 0.03, metrics["chains"]["RArm"]
    assert metrics["limit_violations"] == 0 and metrics["velocity_violations"] == 0


def test_solver_naoqi_needs_the_naoqi_backend() -> None:
    result = subprocess.run(
        [sys.executable, "-m", "naoteleop.cli", "run", "--source", "synthetic:stand", "--solver", "naoqi"],
        capture_output=True, text=True, timeout=60,
    )  # fmt: skip
    assert result.returncode == 2
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and "--solver naoqi needs --backend naoqi" in lines[0] and "kinematic" in lines[0]
