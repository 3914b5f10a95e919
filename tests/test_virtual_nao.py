"""The virtual NAO, driven by a plain NAOqi client (qi.Session + service proxies), as a user's script
would drive a real robot. References: NAOqi's documented body names and the NaoH25V50 URDF limits."""

from __future__ import annotations

import math
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

qi = pytest.importorskip("qi")

from naoteleop import nao  # noqa: E402
from naoteleop.errors import BackendError, InvalidInputError  # noqa: E402
from naoteleop.robots.naoqi import FSR_KEYS, INERTIAL_KEYS  # noqa: E402
from naoteleop.robots.virtual_nao import VirtualNao  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]

# ALMotion.getBodyNames("Body") of a NAO H25, as NAOqi's documentation lists it (typed here, not imported)
DOCUMENTED_BODY = [
    "HeadYaw", "HeadPitch", "LShoulderPitch", "LShoulderRoll", "LElbowYaw", "LElbowRoll", "LWristYaw",
    "LHand", "LHipYawPitch", "LHipRoll", "LHipPitch", "LKneePitch", "LAnklePitch", "LAnkleRoll",
    "RHipYawPitch", "RHipRoll", "RHipPitch", "RKneePitch", "RAnklePitch", "RAnkleRoll", "RShoulderPitch",
    "RShoulderRoll", "RElbowYaw", "RElbowRoll", "RWristYaw", "RHand",
]  # fmt: skip


def urdf_limits(name: str) -> tuple[float, float]:
    try:
        from tests import urdf_reference
    except ImportError:  # pragma: no cover - run from another directory
        sys.path.insert(0, str(ROOT))
        from tests import urdf_reference
    try:
        joints, _ = urdf_reference.load()
    except FileNotFoundError as exc:
        pytest.skip(str(exc))
    return joints[name].lower, joints[name].upper


@pytest.fixture
def client(virtual: VirtualNao) -> Iterator[object]:
    session = qi.Session()
    session.connect(virtual.url)
    try:
        yield session
    finally:
        session.close()


def wait_until(predicate, timeout_s: float = 5.0) -> bool:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(0.01)
    return predicate()


def test_joints_move_only_after_wake_up_and_within_the_velocity_limit(virtual, client) -> None:
    motion = client.service("ALMotion")
    assert motion.robotIsWakeUp() is False
    before = motion.getAngles("RShoulderRoll", True)[0]
    motion.setAngles("RShoulderRoll", -1.0, 0.5)  # stiffness 0: ignored, as on the robot
    time.sleep(0.2)
    assert motion.getAngles("RShoulderRoll", True)[0] == before

    motion.wakeUp()
    assert motion.robotIsWakeUp() is True
    speed = nao.JOINTS["RShoulderRoll"].velocity * 0.25
    t0 = time.monotonic()
    q0 = motion.getAngles("RShoulderRoll", True)[0]
    motion.setAngles(["RShoulderRoll"], [-1.0], 0.25)
    samples = []
    while time.monotonic() - t0 < 3.0:
        q = motion.getAngles("RShoulderRoll", True)[0]
        samples.append((time.monotonic() - t0, q))
        if abs(q - -1.0) < 1e-12:
            break
        time.sleep(0.02)
    assert abs(samples[-1][1] - -1.0) < 1e-12, samples[-1]
    for t, q in samples:  # never faster than fractionMaxSpeed * the URDF velocity (+2 ticks of slack)
        assert abs(q - q0) <= speed * (t + 0.02) + 1e-9
    order = [c.method for c in virtual.calls if c.method in ("wakeUp", "setAngles")]
    assert order == ["setAngles", "wakeUp", "setAngles"]
    assert virtual.limit_violations == []


def test_names_chains_and_limits_follow_naoqi(client) -> None:
    motion = client.service("ALMotion")
    assert motion.getBodyNames("Body") == DOCUMENTED_BODY
    assert motion.getJointNames("Body") == DOCUMENTED_BODY
    rarm = motion.getBodyNames("RArm")
    assert rarm == ["RShoulderPitch", "RShoulderRoll", "RElbowYaw", "RElbowRoll", "RWristYaw", "RHand"]
    assert motion.getAngles("RArm", False) == motion.getAngles(rarm, False)
    assert len(motion.getAngles("Body", True)) == 26
    assert len(motion.getAngles(["Head", "LElbowRoll"], True)) == 3
    lower, upper = urdf_limits("RShoulderRoll")
    row = motion.getLimits("RShoulderRoll")[0]
    assert row[0] == pytest.approx(lower, abs=1e-6) and row[1] == pytest.approx(upper, abs=1e-6)
    with pytest.raises(RuntimeError, match="NoSuchJoint"):
        motion.getAngles("NoSuchJoint", True)


def test_out_of_limit_angles_are_clipped_and_counted_and_nan_refused(virtual, client) -> None:
    motion = client.service("ALMotion")
    motion.wakeUp()
    lower, _ = urdf_limits("RShoulderRoll")
    motion.setAngles("RShoulderRoll", -2.0, 1.0)
    assert wait_until(lambda: abs(motion.getAngles("RShoulderRoll", True)[0] - lower) < 1e-5)
    assert len(virtual.limit_violations) == 1
    v = virtual.limit_violations[0]
    assert (v.joint, v.value) == ("RShoulderRoll", -2.0) and v.applied == pytest.approx(lower, abs=1e-5)
    with pytest.raises(RuntimeError, match="not finite"):
        motion.setAngles("RElbowRoll", float("nan"), 0.5)
    assert len(virtual.limit_violations) == 2 and virtual.limit_violations[1].applied is None
    with pytest.raises(RuntimeError, match="fractionMaxSpeed"):
        motion.setAngles("RElbowRoll", 0.5, 0.0)


def test_joints_without_stiffness_do_not_follow(client) -> None:
    motion = client.service("ALMotion")
    motion.wakeUp()
    motion.setStiffnesses("RArm", 0.0)
    assert motion.getStiffnesses("RArm") == [0.0] * 6
    assert motion.getStiffnesses("LArm") == [1.0] * 6
    r_before = motion.getAngles("RShoulderRoll", True)[0]
    l_before = motion.getAngles("LShoulderRoll", True)[0]
    motion.setAngles(["RShoulderRoll", "LShoulderRoll"], [-1.0, 1.0], 1.0)
    assert wait_until(lambda: abs(motion.getAngles("LShoulderRoll", True)[0] - 1.0) < 1e-9)
    assert motion.getAngles("RShoulderRoll", True)[0] == r_before
    assert l_before != 1.0
    motion.stiffnessInterpolation("LArm", 0.0, 0.1)  # blocking
    assert motion.getStiffnesses("LArm") == [0.0] * 6
    with pytest.raises(RuntimeError, match="finite"):
        motion.setStiffnesses("Head", float("nan"))


def test_change_angles_and_angle_interpolation(client) -> None:
    motion = client.service("ALMotion")
    motion.wakeUp()
    start = motion.getAngles("HeadYaw", False)[0]
    motion.changeAngles("HeadYaw", 0.2, 1.0)
    assert wait_until(lambda: abs(motion.getAngles("HeadYaw", True)[0] - (start + 0.2)) < 1e-9)
    motion.angleInterpolation("HeadYaw", [0.4, -0.3], [0.2, 0.4], True)  # blocking
    assert motion.getAngles("HeadYaw", True)[0] == pytest.approx(-0.3, abs=1e-9)
    motion.angleInterpolation(["HeadYaw", "HeadPitch"], [[0.1], [0.2]], [[0.2], [0.3]], False)
    assert motion.getAngles("Head", True) == pytest.approx([-0.2, 0.2], abs=1e-9)


def test_memory_reports_sensors_and_joints(client) -> None:
    memory = client.service("ALMemory")
    motion = client.service("ALMotion")
    fsr_kg = memory.getListData(list(FSR_KEYS))
    total_kg = 5.3054  # the NaoH25V50 URDF's mass: both feet carry it when standing still
    assert sum(fsr_kg) == pytest.approx(total_kg, rel=0.02)
    assert memory.getListData(list(INERTIAL_KEYS)) == [0.0, 0.0]
    key = "Device/SubDeviceList/RElbowRoll/Position/Sensor/Value"
    assert memory.getData(key) == motion.getAngles("RElbowRoll", True)[0]
    memory.insertData("naoteleop/test", 42)
    assert memory.getData("naoteleop/test") == 42
    with pytest.raises(RuntimeError, match="no data for key"):
        memory.getData("no/such/key")


def test_postures_and_rest(virtual, client) -> None:
    posture = client.service("ALRobotPosture")
    motion = client.service("ALMotion")
    assert posture.getPosture() == "Crouch"  # it starts resting
    assert set(posture.getPostureList()) >= {"StandInit", "Crouch"}
    assert posture.goToPosture("StandInit", 1.0) is True
    assert posture.getPosture() == "StandInit"
    assert posture.getPostureFamily() == "Standing"
    angles = dict(zip(DOCUMENTED_BODY, motion.getAngles("Body", True), strict=True))
    assert angles["LKneePitch"] == pytest.approx(nao.STAND_INIT["LKneePitch"], abs=1e-9)
    assert posture.goToPosture("NoSuchPosture", 1.0) is False
    motion.rest()
    assert posture.getPosture() == "Crouch"
    assert motion.robotIsWakeUp() is False
    assert max(motion.getStiffnesses("Body")) == 0.0


def test_autonomous_life_state(client) -> None:
    life = client.service("ALAutonomousLife")
    assert life.getState() == "solitary"
    life.setState("disabled")
    assert life.getState() == "disabled"
    with pytest.raises(RuntimeError, match="unknown state"):
        life.setState("sleepy")


def test_refuses_non_loopback_unless_allowed() -> None:
    with pytest.raises(InvalidInputError, match="loopback"):
        VirtualNao(listen="tcp://0.0.0.0:9559")
    with pytest.raises(InvalidInputError):
        VirtualNao(listen="http://127.0.0.1:9559")
    VirtualNao(listen="tcp://0.0.0.0:9559", allow_remote=True)  # constructed, never started


def test_port_in_use_is_a_clear_error(virtual) -> None:
    with pytest.raises(BackendError, match="cannot listen"):
        VirtualNao(listen=virtual.url).start()


def test_physics_backend_follows_set_angles() -> None:
    with VirtualNao(physics=True) as v:
        session = qi.Session()
        session.connect(v.url)
        try:
            motion = session.service("ALMotion")
            motion.wakeUp()
            motion.setAngles("RShoulderRoll", -0.8, 0.5)
            assert wait_until(lambda: abs(motion.getAngles("RShoulderRoll", True)[0] - -0.8) < 0.05, 5.0)
            assert v.error is None
        finally:
            session.close()


def test_physics_without_mujoco_is_a_clear_error() -> None:
    """Where MuJoCo is not installed (here: made unimportable in a child process), --physics fails
    with one error naming MuJoCo, not a traceback from inside the server."""
    code = (
        "import sys\n"
        "sys.modules['mujoco'] = None\n"
        "from naoteleop.errors import NaoTeleopError\n"
        "from naoteleop.robots.virtual_nao import VirtualNao\n"
        "try:\n"
        "    VirtualNao(listen='tcp://127.0.0.1:0', physics=True).start()\n"
        "except NaoTeleopError as exc:\n"
        "    print(type(exc).__name__, exc)\n"
        "    sys.exit(3)\n"
    )
    result = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, timeout=60, cwd=ROOT
    )
    assert result.returncode == 3, result.stdout + result.stderr
    assert "MuJoCo" in result.stdout or "mujoco" in result.stdout, result.stdout


def test_cli_serves_until_sigterm_then_stops_cleanly(tmp_path: Path) -> None:
    from tests.virtual_nao_process import read_calls, virtual_nao_process

    with virtual_nao_process(tmp_path) as (url, log):  # it checks the clean exit on SIGTERM
        session = qi.Session()
        session.connect(url)
        assert len(session.service("ALMotion").getAngles("Body", True)) == 26
        session.close()
    assert [c["method"] for c in read_calls(log)] == ["getAngles"]  # the call log, written on the way out


def test_float_values_survive_the_wire_exactly(client) -> None:
    memory = client.service("ALMemory")
    value = math.pi / 7
    memory.insertData("naoteleop/float", value)
    assert memory.getData("naoteleop/float") == value


def test_deprecated_single_effector_cartesian_calls(client) -> None:
    """NAOqi 1.x's setPosition / positionInterpolation / changePosition still drive an arm."""
    motion = client.service("ALMotion")
    motion.wakeUp()
    start = motion.getPosition("LArm", 0, True)  # FRAME_TORSO
    up = list(start)
    up[2] += 0.03
    motion.setPosition("LArm", 0, up, 0.5, 7)
    assert wait_until(lambda: math.dist(motion.getPosition("LArm", 0, True)[:3], up[:3]) < 0.002)
    motion.positionInterpolation("LArm", 0, [[0.0, 0.0, -0.03, 0.0, 0.0, 0.0]], 7, [1.0], False)  # relative
    assert math.dist(motion.getPosition("LArm", 0, True)[:3], start[:3]) < 0.002
    motion.changePosition("LArm", 0, [0.02, 0.0, 0.0, 0.0, 0.0, 0.0], 0.5, 7)
    ahead = [start[0] + 0.02, start[1], start[2]]
    assert wait_until(lambda: math.dist(motion.getPosition("LArm", 0, True)[:3], ahead) < 0.002)
    with pytest.raises(RuntimeError, match="effector 'Nose'"):
        motion.setPosition("Nose", 0, up, 0.5, 7)
