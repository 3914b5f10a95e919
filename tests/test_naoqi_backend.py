"""NaoqiRobot against the virtual NAO over real libqi on loopback: connection, wake-up order,
a right-arm trajectory, limits, non-blocking commands, rest on close, and the failure modes
(refused connection, missing service, lost connection). Limits come from the NaoH25V50 URDF."""

from __future__ import annotations

import itertools
import socket
import sys
from collections.abc import Iterator
from pathlib import Path

import pytest

qi = pytest.importorskip("qi")

from naoteleop.errors import BackendError, InvalidInputError, UnknownNameError  # noqa: E402
from naoteleop.robots.base import make_robot  # noqa: E402
from naoteleop.robots.naoqi import NAOQI_BODY_NAMES, NaoqiRobot, normalize_url  # noqa: E402
from naoteleop.robots.virtual_nao import VirtualNao  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
TICK = 0.01


def urdf_joints() -> dict:
    try:
        from tests import urdf_reference
    except ImportError:  # pragma: no cover - run from another directory
        sys.path.insert(0, str(ROOT))
        from tests import urdf_reference
    try:
        return urdf_reference.load()[0]
    except FileNotFoundError as exc:
        pytest.skip(str(exc))


@pytest.fixture
def robot(virtual: VirtualNao) -> Iterator[NaoqiRobot]:
    r = make_robot("naoqi", url=virtual.url)
    assert isinstance(r, NaoqiRobot)
    try:
        yield r
    finally:
        r.close()


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def test_right_arm_trajectory_then_rest_on_close(virtual: VirtualNao) -> None:
    joints = urdf_joints()
    with make_robot("naoqi", url=virtual.url) as robot:
        assert robot.simulated is False
        state = robot.read()
        assert set(state.angles) == set(NAOQI_BODY_NAMES)
        assert sum(state.foot_force_n.values()) > 0.0 and state.fell is False
        robot.wake_up()
        for _ in range(30):  # go to the start of the trajectory
            robot.command({"RShoulderRoll": -0.2})
            robot.advance(TICK)
        measured = [robot.read().angles["RShoulderRoll"]]
        assert measured[0] == pytest.approx(-0.2, abs=1e-9)
        n = 200  # 2 s at 100 Hz
        for k in range(n):
            robot.command({"RShoulderRoll": -0.2 - 1.0 * k / (n - 1)})
            robot.advance(TICK)
            measured.append(robot.read().angles["RShoulderRoll"])
        for _ in range(50):  # hold the last target
            robot.advance(TICK)
            measured.append(robot.read().angles["RShoulderRoll"])
        assert measured[-1] == pytest.approx(-1.2, abs=1e-9)
        assert all(b <= a + 1e-12 for a, b in itertools.pairwise(measured))  # never turns back
        methods = [c.method for c in virtual.calls]
        first_set = methods.index("setAngles")
        assert "wakeUp" in methods[:first_set] and "goToPosture" in methods[:first_set]
        assert methods.index("setState") < methods.index("wakeUp")  # autonomous life off first
    methods = [c.method for c in virtual.calls]
    last_set = max(i for i, m in enumerate(methods) if m == "setAngles")
    assert "rest" in methods[last_set:]
    assert all(virtual.stiffness(n) == 0.0 for n in NAOQI_BODY_NAMES)
    assert virtual.angles()["RKneePitch"] > 2.0  # crouching
    assert virtual.limit_violations == []
    for call in virtual.calls_to("setAngles"):
        names, values, fraction = call.args
        assert 0.0 < fraction <= 0.3
        for name, value in zip(names, values, strict=True):
            assert joints[name].lower <= value <= joints[name].upper


def test_out_of_limit_is_clipped_here_and_nan_refused(virtual: VirtualNao, robot: NaoqiRobot) -> None:
    lower = urdf_joints()["RShoulderRoll"].lower
    robot.command({"RShoulderRoll": -2.0})
    assert robot.clipped_count == 1
    for _ in range(60):
        robot.advance(TICK)
    assert robot.read().angles["RShoulderRoll"] == pytest.approx(lower, abs=1e-5)
    assert virtual.limit_violations == []  # nothing out of limits reached the robot
    sent = len(virtual.calls_to("setAngles"))
    with pytest.raises(InvalidInputError, match="not finite"):
        robot.command({"RShoulderRoll": float("nan"), "RElbowRoll": 0.5})
    with pytest.raises(UnknownNameError):
        robot.command({"RShoulderYaw": 0.1})
    with pytest.raises(InvalidInputError):
        robot.command({"RElbowRoll": 0.5}, fraction_max_speed=1.5)
    robot.advance(TICK)
    assert len(virtual.calls_to("setAngles")) == sent


def test_command_does_not_wait_and_coalesces_while_a_call_is_in_flight(
    virtual: VirtualNao, robot: NaoqiRobot
) -> None:
    robot.command({"RElbowRoll": 0.5})  # wakes up
    robot.advance(TICK)
    robot.advance(TICK)
    virtual.reply_delay_s = 0.5  # every call now takes half a second to be handled
    sent = robot.sent_count
    robot.command({"RElbowRoll": 0.6})
    for value in (0.7, 0.8, 0.9):
        robot.command({"RElbowRoll": value})
        robot.read()  # returns the last fetched state without waiting
    assert robot.sent_count == sent + 1
    assert robot.coalesced_count >= 3
    virtual.reply_delay_s = 0.0
    for _ in range(200):
        robot.advance(TICK)
        if robot.sent_count == sent + 2:
            break
    assert robot.sent_count == sent + 2  # the coalesced targets went out as one call
    for _ in range(100):  # let it arrive
        if len(virtual.calls_to("setAngles")) == sent + 2:
            break
        robot.advance(TICK)
    assert len(virtual.calls_to("setAngles")) == sent + 2
    names, values, _ = virtual.calls_to("setAngles")[-1].args
    assert dict(zip(names, values, strict=True)) == {"RElbowRoll": 0.9}


def test_connection_refused_gives_the_check_list() -> None:
    url = f"tcp://127.0.0.1:{free_port()}"
    with pytest.raises(BackendError) as info:
        NaoqiRobot(url=url, connect_timeout_s=3.0)
    message = str(info.value)
    assert url in message and "--url" in message and "virtual-nao" in message and "\n" not in message


def test_bad_urls_are_refused_before_connecting() -> None:
    with pytest.raises(InvalidInputError, match="tcp://"):
        NaoqiRobot(url="127.0.0.1")
    assert normalize_url("tcp://127.0.0.1") == "tcp://127.0.0.1:9559"
    assert normalize_url("tcps://10.0.0.2") == "tcps://10.0.0.2:9503"


def test_missing_almotion_service_is_explained() -> None:
    class Memory:
        def getData(self, key: str) -> float:
            return 0.0

    server = qi.Session()
    server.listenStandalone("tcp://127.0.0.1:0")
    try:
        server.registerService("ALMemory", Memory())
        with pytest.raises(BackendError, match="no ALMotion service"):
            NaoqiRobot(url=server.endpoints()[0])
    finally:
        server.close()


def test_lost_connection_is_one_line_and_does_not_hang(virtual: VirtualNao) -> None:
    robot = NaoqiRobot(url=virtual.url, reply_timeout_s=1.0)
    try:
        error = None
        for k in range(500):  # 5 s at most
            if k == 30:
                virtual.stop()
            try:
                robot.command({"RShoulderRoll": -0.2 - 0.001 * k})
                robot.advance(TICK)
                robot.read()
            except BackendError as exc:
                error = exc
                break
        assert error is not None and k >= 30
        message = str(error)
        assert message.startswith(f"lost connection to NAOqi at {virtual.url}") and "\n" not in message
        assert not robot.connected
        with pytest.raises(BackendError, match="lost connection"):
            robot.read()
    finally:
        robot.close()  # cannot rest the robot; must return, not hang or raise
    robot.close()  # idempotent
