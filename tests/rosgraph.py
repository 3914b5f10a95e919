"""A real ROS 1 graph for tests and the latency bench: a ``rosmaster --core`` on a free loopback
port, the nodes and helpers started as subprocesses of ``.venv-ros`` (Debian's Python, where rospy
imports), the master's state read over its XML-RPC API (no rospy needed in the caller)."""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import time
import xmlrpc.client
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
ROS_VENV = ROOT / ".venv-ros"
ROS_PYTHON = ROS_VENV / "bin" / "python"


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def wait_until(what: str, check: Callable[[], Any], timeout_s: float = 30.0, period_s: float = 0.05) -> Any:
    """Poll ``check`` until it returns something true; raise AssertionError naming ``what`` after
    ``timeout_s``."""
    deadline = time.monotonic() + timeout_s
    while True:
        value = check()
        if value:
            return value
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out after {timeout_s} s waiting for {what}")
        time.sleep(period_s)


class RosGraph:
    """A master and the processes started against it; :meth:`close` stops them all."""

    def __init__(self, workdir: Path) -> None:
        if not ROS_PYTHON.exists():
            raise AssertionError(f"{ROS_PYTHON} is missing: run `make install` (it creates .venv-ros)")
        self.workdir = workdir
        workdir.mkdir(parents=True, exist_ok=True)
        self.port = free_port()
        self.uri = f"http://127.0.0.1:{self.port}"
        self.env = {
            **os.environ,
            "ROS_MASTER_URI": self.uri,
            "ROS_IP": "127.0.0.1",
            "ROS_HOME": str(workdir / "ros_home"),
            "PYTHONUNBUFFERED": "1",
        }
        self.env.pop("ROS_HOSTNAME", None)
        self.procs: dict[str, subprocess.Popen[bytes]] = {}
        self.master = self.start("master", ["rosmaster", "--core", "-p", str(self.port)])
        self.api = xmlrpc.client.ServerProxy(self.uri)
        wait_until("rosmaster", self._master_up, timeout_s=20)

    def _master_up(self) -> bool:
        try:
            code, _, _ = self.api.getSystemState("/test")
        except OSError:
            return False
        return bool(code == 1)

    def start(self, name: str, argv: Sequence[str]) -> subprocess.Popen[bytes]:
        log = (self.workdir / f"{name}.log").open("wb")
        proc = subprocess.Popen(
            list(argv), env=self.env, stdout=log, stderr=subprocess.STDOUT, cwd=self.workdir
        )
        self.procs[name] = proc
        return proc

    def node(self, name: str, *args: str) -> subprocess.Popen[bytes]:
        """Start a console command of .venv-ros (``kinect_to_nao_publisher``, ``nao_controller``)."""
        return self.start(name, [str(ROS_VENV / "bin" / name), *args])

    def tool(self, name: str, *args: str) -> subprocess.Popen[bytes]:
        """``python -m naoteleop.ros.tools ARGS`` from .venv-ros."""
        return self.start(name, [str(ROS_PYTHON), "-m", "naoteleop.ros.tools", *args])

    def log(self, name: str) -> str:
        return (self.workdir / f"{name}.log").read_text(errors="replace")

    def state(self) -> tuple[dict[str, list[str]], dict[str, list[str]]]:
        """({topic: publisher nodes}, {topic: subscriber nodes})."""
        _, _, (pubs, subs, _) = self.api.getSystemState("/test")
        return {t: list(n) for t, n in pubs}, {t: list(n) for t, n in subs}

    def subscribed(self, topic: str, node: str) -> bool:
        return node in self.state()[1].get(topic, [])

    def published(self, topic: str, node: str) -> bool:
        return node in self.state()[0].get(topic, [])

    def interrupt(self, name: str, timeout_s: float = 20.0) -> int:
        """SIGINT a process and wait for it; its exit status."""
        proc = self.procs[name]
        if proc.poll() is None:
            proc.send_signal(signal.SIGINT)
        return proc.wait(timeout=timeout_s)

    def close(self) -> None:
        for name, proc in reversed(list(self.procs.items())):
            if proc.poll() is None and name != "master":
                proc.send_signal(signal.SIGINT)
        for name, proc in reversed(list(self.procs.items())):
            if name == "master":
                continue
            try:
                proc.wait(timeout=15)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()
        self.master.terminate()
        try:
            self.master.wait(timeout=10)
        except subprocess.TimeoutExpired:
            self.master.kill()
            self.master.wait()


def read_records(path: Path) -> list[dict[str, Any]]:
    """The JSON lines a ``record`` tool wrote so far (a line cut short at the end is skipped)."""
    out = []
    if not path.exists():
        return out
    for line in path.read_text().splitlines():
        try:
            out.append(json.loads(line))
        except json.JSONDecodeError:
            continue
    return out
