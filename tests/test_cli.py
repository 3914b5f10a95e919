"""The `naoteleop` command line end to end: run (with a bag), replay, errors, an unseen rig,
and the demo's own Done-when figures."""

from __future__ import annotations

import json
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from naoteleop import cli, nao

MOCAP = Path(__file__).resolve().parents[1] / "data" / "mocap"
REQUIRED_METRICS = (
    "source", "backend", "solver", "gain", "damping", "frames", "duration_s", "chains", "tick_us",
    "limit_violations", "velocity_violations", "fell", "max_torso_tilt_deg", "min_com_margin_m",
    "single_support_s", "max_foot_clearance_m",
)  # fmt: skip


def naoteleop(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "naoteleop.cli", *args], capture_output=True, text=True, timeout=600
    )


def test_help_explains_every_command() -> None:
    for command in ("run", "replay", "demo", "experiment", "virtual-nao"):
        result = naoteleop(command, "--help")
        assert result.returncode == 0
        assert "usage: naoteleop " + command in result.stdout


def test_run_records_a_bag_that_replays_the_run(tmp_path: Path) -> None:
    from rosbags.highlevel import AnyReader

    from naoteleop import record

    bag = tmp_path / "bag"
    result = naoteleop(
        "run", "--source", "synthetic:left-leg-raise", "--backend", "kinematic",
        "--out", str(tmp_path / "run"), "--record", str(bag), "--quiet",
    )  # fmt: skip
    assert result.returncode == 0, result.stderr
    metrics = json.loads((tmp_path / "run" / "metrics.json").read_text())
    for key in REQUIRED_METRICS:
        assert key in metrics, key
    assert set(metrics["chains"]) == set(nao.CHAINS)
    assert metrics["limit_violations"] == 0 and metrics["velocity_violations"] == 0
    assert metrics["single_support_s"] > 1.0  # the person stands on the right foot for a while
    html = (tmp_path / "run" / "index.html").read_text()
    for png in re.findall(r'src="([^"]+\.png)"', html):
        assert (tmp_path / "run" / png).stat().st_size > 1000

    with AnyReader([bag]) as reader:  # rosbags' own reader: a standard ROS 2 bag
        topics = {c.topic: c.msgtype for c in reader.connections}
    assert topics["/tf"] == "tf2_msgs/msg/TFMessage"
    for topic in ("/nao_left_arm", "/nao_right_arm", "/nao_left_leg", "/nao_right_leg"):
        assert topics[topic] == "geometry_msgs/msg/PointStamped"
    assert topics["/joint_commands"] == topics["/joint_states"] == "sensor_msgs/msg/JointState"
    assert "/nao_support_polygon" in topics

    replay_bag = tmp_path / "replay_bag"
    result = naoteleop(
        "replay", str(bag), "--backend", "kinematic", "--out", str(tmp_path / "replay"), "--quiet"
    )
    assert result.returncode == 0, result.stderr
    result = naoteleop(
        "run", "--source", str(bag), "--backend", "kinematic", "--out", str(tmp_path / "replay2"),
        "--record", str(replay_bag), "--quiet",
    )  # fmt: skip
    assert result.returncode == 0, result.stderr
    original, replayed = record.read_bag(bag), record.read_bag(replay_bag)
    assert original.commands.names == replayed.commands.names
    np.testing.assert_allclose(replayed.commands.times, original.commands.times, atol=1e-9)
    np.testing.assert_allclose(replayed.commands.positions, original.commands.positions, atol=1e-9)
    replay_metrics = json.loads((tmp_path / "replay" / "metrics.json").read_text())
    for chain in nao.CHAINS:
        assert replay_metrics["chains"][chain]["rms_error_m"] == pytest.approx(
            metrics["chains"][chain]["rms_error_m"], abs=1e-9
        )


def test_errors_are_one_clear_line(tmp_path: Path) -> None:
    result = naoteleop("run", "--source", str(tmp_path / "missing.bvh"), "--out", str(tmp_path / "o"))
    assert result.returncode == 2
    assert result.stderr.strip().count("\n") == 0 and "missing.bvh" in result.stderr
    result = naoteleop("run", "--source", "synthetic:cartwheel", "--out", str(tmp_path / "o"))
    assert result.returncode == 2 and "right-arm-raise" in result.stderr
    result = naoteleop("run", "--source", "synthetic:right-arm-raise", "--backend", "naoqi")
    assert result.returncode == 2 and "--url" in result.stderr
    assert "Traceback" not in result.stderr


BIPED_NAMES = {  # 3ds Max Biped naming, which no rule of the loader was written for
    "Hips": "Bip01 Pelvis", "LHipJoint": "Bip01 L HipJoint", "LeftUpLeg": "Bip01 L Thigh",
    "LeftLeg": "Bip01 L Calf", "LeftFoot": "Bip01 L Foot", "LeftToeBase": "Bip01 L Toe0",
    "RHipJoint": "Bip01 R HipJoint", "RightUpLeg": "Bip01 R Thigh", "RightLeg": "Bip01 R Calf",
    "RightFoot": "Bip01 R Foot", "RightToeBase": "Bip01 R Toe0", "LowerBack": "Bip01 Spine",
    "Spine": "Bip01 Spine1", "Spine1": "Bip01 Spine2", "Neck": "Bip01 Neck", "Neck1": "Bip01 Neck1",
    "Head": "Bip01 Head", "LeftShoulder": "Bip01 L Clavicle", "LeftArm": "Bip01 L UpperArm",
    "LeftForeArm": "Bip01 L Forearm", "LeftHand": "Bip01 L Hand", "LeftFingerBase": "Bip01 L Finger0",
    "LFingers": "Bip01 L Finger01", "LThumb": "Bip01 L Finger1", "RightShoulder": "Bip01 R Clavicle",
    "RightArm": "Bip01 R UpperArm", "RightForeArm": "Bip01 R Forearm", "RightHand": "Bip01 R Hand",
    "RightFingerBase": "Bip01 R Finger0", "RFingers": "Bip01 R Finger01", "RThumb": "Bip01 R Finger1",
}  # fmt: skip


def test_long_real_clip_of_an_unseen_rig_runs_without_violation(tmp_path: Path) -> None:
    source = MOCAP / "01_01.bvh"
    if not source.exists():
        pytest.skip(f"{source} is absent (the shared mocap data)")
    text = source.read_text()
    for old, new in BIPED_NAMES.items():
        text = re.sub(
            rf"((?:ROOT|JOINT) ){re.escape(old)}\n", lambda m, new=new: m.group(1) + new + "\n", text
        )
    clip = tmp_path / "biped_01_01.bvh"
    clip.write_text(text)
    assert "LeftForeArm" not in text and "Bip01 L Forearm" in text
    result = naoteleop(
        "run", "--source", str(clip), "--backend", "kinematic", "--out", str(tmp_path / "o"), "--quiet"
    )
    assert result.returncode == 0, result.stderr
    metrics = json.loads((tmp_path / "o" / "metrics.json").read_text())
    assert metrics["duration_s"] > 20.0  # 2752 frames at 120 fps
    assert metrics["limit_violations"] == 0 and metrics["velocity_violations"] == 0
    assert metrics["fell"] is False


def test_a_second_demo_replaces_the_bags_of_the_first_and_nothing_else(tmp_path: Path) -> None:
    """`make demo` twice into out/demo: each run's bag folder from the first demo (written by the
    recorder) is removed before the second records there; a folder holding anything else is not."""
    from naoteleop.cli.commands import previous_demo_bag

    bag = tmp_path / "run" / "bag"
    assert cli.main(["run", "--source", "synthetic:right-arm-raise", "--backend", "kinematic", "--quiet",
                     "--out", str(tmp_path / "run"), "--record", str(bag)]) == 0  # fmt: skip
    assert (bag / "metadata.yaml").exists()
    previous_demo_bag(bag)
    assert not bag.exists() and (tmp_path / "run" / "metrics.json").exists()
    other = tmp_path / "mine"
    other.mkdir()
    (other / "metadata.yaml").write_text("a user's own file\n")
    (other / "notes.txt").write_text("keep\n")
    previous_demo_bag(other)
    assert sorted(p.name for p in other.iterdir()) == ["metadata.yaml", "notes.txt"]


@pytest.mark.slow
def test_demo_meets_its_figures(tmp_path: Path) -> None:
    """`naoteleop demo` (what `make demo` runs): the seed's three motions, matrix, dq and wb, two gain
    sets, on the MuJoCo NAO; dq arm runs within the seed's 3 cm (max) and 1 cm (RMS) on every chain."""
    assert cli.main(["demo", "--out", str(tmp_path)]) == 0
    summary = json.loads((tmp_path / "summary.json").read_text())
    runs = {run["name"]: run["metrics"] for run in summary["runs"]}
    assert len(runs) == 3 * len(cli.DEMO_SOLVERS) * 2
    for name, metrics in runs.items():
        assert (tmp_path / name / "index.html").exists()
        assert metrics["fell"] is False, name
        assert metrics["limit_violations"] == 0 and metrics["velocity_violations"] == 0, name
        if metrics["solver"] == "dq" and not name.startswith("left-leg"):
            for chain, error in metrics["chains"].items():
                assert error["max_error_m"] < 0.03 and error["rms_error_m"] < 0.01, (name, chain)
    assert (tmp_path / "index.html").exists()
