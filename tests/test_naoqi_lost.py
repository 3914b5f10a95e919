"""Lost and slow robots over the NAOqi protocol: a run whose robot goes away (the link closed) or
hangs (no replies) ends with one error line and exit status 2, without waiting for a robot that
does not answer; on a slow link the last command (the safe posture) is acknowledged before rest(),
the slowness is reported once and the controller plans with the latency it measured."""

from __future__ import annotations

import dataclasses
import logging
import subprocess
import sys
import time
from pathlib import Path

import pytest

qi = pytest.importorskip("qi")

from naoteleop import controller, nao, sources  # noqa: E402
from naoteleop.robots.naoqi import NaoqiRobot  # noqa: E402
from naoteleop.robots.virtual_nao import VirtualNao  # noqa: E402


def start_run(url: str, out: Path) -> subprocess.Popen[str]:
    return subprocess.Popen(
        [sys.executable, "-m", "naoteleop.cli", "run", "--source", "synthetic:right-arm-raise",
         "--backend", "naoqi", "--url", url, "--out", str(out), "--quiet"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip


def wait_for_tracking(virtual: VirtualNao, proc: subprocess.Popen[str]) -> None:
    deadline = time.monotonic() + 90.0
    while len(virtual.calls_to("setAngles")) < 100:  # well into the run
        assert proc.poll() is None and time.monotonic() < deadline, "the run did not start"
        time.sleep(0.05)


def error_lines(stderr: str) -> list[str]:
    """stderr without libqi's own log lines (``[W] <time> <pid> <category>: ...``) and without the
    slow-link report (a loaded test machine's loopback can be slower than a tick: a separate,
    legitimate line)."""
    return [
        line
        for line in stderr.splitlines()
        if line.strip() and not line.startswith("[") and not line.startswith("slow link to NAOqi")
    ]


@pytest.mark.parametrize("failure", ["closed", "hung"])
def test_lost_robot_ends_the_run_with_one_line(failure: str, tmp_path: Path) -> None:
    virtual = VirtualNao().start()
    try:
        proc = start_run(virtual.url, tmp_path)
        wait_for_tracking(virtual, proc)
        t0 = time.monotonic()
        if failure == "closed":
            virtual.stop()  # the robot goes away: its connection closes
        else:
            virtual.reply_delay_s = 60.0  # the robot hangs: every call waits a minute
        _, stderr = proc.communicate(timeout=20)  # before the fix: 34 s for a hung robot
        elapsed = time.monotonic() - t0
    finally:
        virtual.stop()
    lines = error_lines(stderr)
    assert proc.returncode == 2, stderr
    assert len(lines) == 1, stderr
    assert lines[0].startswith("naoteleop run: error: lost connection to NAOqi at ")
    print(f"{failure}: exit {elapsed:.2f} s after the failure")  # the figure of the notes (not asserted)


def test_a_service_removed_mid_run_is_a_lost_connection(tmp_path: Path) -> None:
    """NAOqi stopping unregisters its services before the connection closes: the calls in flight
    fail first ("Service removed", "Socket is not connected", ...). That is the robot lost too,
    not some other error."""
    virtual = VirtualNao().start()
    try:
        proc = start_run(virtual.url, tmp_path)
        wait_for_tracking(virtual, proc)
        virtual.remove_service("ALMotion")  # the connection stays open
        _, stderr = proc.communicate(timeout=20)
    finally:
        virtual.stop()
    lines = error_lines(stderr)
    assert proc.returncode == 2, stderr
    assert len(lines) == 1, stderr
    assert lines[0].startswith("naoteleop run: error: lost connection to NAOqi at "), lines[0]
    assert "(ALMotion unregistered; " in lines[0], lines[0]


def test_slow_link_final_posture_acknowledged_reported_once(caplog: pytest.LogCaptureFixture) -> None:
    full = sources.synthetic("right-arm-raise")
    n = int(3.0 * full.fps)
    motion = dataclasses.replace(
        full, positions=full.positions[:n], times=full.times[:n], valid=full.valid[:n]
    )
    delay = 0.05  # every reply 50 ms late: five ticks
    with VirtualNao() as virtual:
        robot = NaoqiRobot(url=virtual.url)
        virtual.reply_delay_s = delay
        with caplog.at_level(logging.WARNING, logger="naoteleop.robots.naoqi"):
            controller.run(motion, robot, controller.ControllerConfig(velocity_fraction=0.3))
        calls = list(virtual.calls)
    slow = [r for r in caplog.records if "slow link" in r.getMessage()]
    assert len(slow) == 1 and robot.slow_link  # reported once
    assert robot.latency_s >= delay
    methods = [c.method for c in calls]
    rest = methods.index("rest")
    last = max(i for i in range(rest) if methods[i] == "setAngles")
    sent = dict(zip(calls[last].args[0], calls[last].args[1], strict=True))
    for name, value in sent.items():  # the last command is the safe posture, not a step before it
        if name in nao.STAND_INIT:
            assert value == pytest.approx(nao.STAND_INIT[name], abs=1e-3), name
    # rest() was sent only once that command was acknowledged (its reply takes `delay`)
    assert calls[rest].time_ns - calls[last].time_ns >= delay * 1e9
