"""The virtual NAO's server: the qi session, the simulation thread, ``serve`` for the CLI."""

from __future__ import annotations

import gc
import json
import logging
import math
import signal
import threading
import time
from collections import deque
from collections.abc import Callable
from pathlib import Path
from types import FrameType
from typing import Any
from urllib.parse import urlsplit

from naoteleop.errors import BackendError, InvalidInputError, UnknownNameError
from naoteleop.loopback import is_loopback
from naoteleop.robots.base import Robot
from naoteleop.robots.naoqi import NAOQI_BODY_NAMES, QI_SETTLE_S
from naoteleop.robots.virtual_nao.core import RATE_HZ, Call, Core, LimitViolation, NaoqiError, qi, served
from naoteleop.robots.virtual_nao.memory import ALMemory
from naoteleop.robots.virtual_nao.motion import ALMotion
from naoteleop.robots.virtual_nao.postures import POSTURES, ALRobotPosture

log = logging.getLogger(__name__)

LIFE_STATES = ("solitary", "interactive", "safeguard", "disabled")
SERVICES = ("ALMotion", "ALMemory", "ALRobotPosture", "ALAutonomousLife")


def _check_listen(listen: str, allow_remote: bool) -> None:
    parts = urlsplit(listen)
    if parts.scheme != "tcp" or not parts.hostname:
        raise InvalidInputError(f"listen URL {listen!r} is not tcp://HOST:PORT (e.g. tcp://127.0.0.1:9559)")
    try:
        parts.port  # noqa: B018 - validates the port
    except ValueError as exc:
        raise InvalidInputError(f"listen URL {listen!r} has a bad port: {exc}") from None
    if not allow_remote and not is_loopback(parts.hostname):
        raise InvalidInputError(
            f"refusing to listen on {listen!r}: the virtual NAO binds to loopback (127.0.0.1) unless "
            "--allow-remote (allow_remote=True) is given"
        )


@qi.multiThreaded()
class ALAutonomousLife:
    """The virtual ALAutonomousLife: only the state (no abilities run)."""

    def __init__(self, core: Core) -> None:
        self.core = core

    @served("ALAutonomousLife")
    def setState(self, state: Any) -> None:
        self.core.log("ALAutonomousLife", "setState", state)
        if state not in LIFE_STATES:
            raise NaoqiError(f"unknown state {state!r}; valid: {', '.join(LIFE_STATES)}")
        with self.core.lock:
            self.core.life_state = str(state)

    @served("ALAutonomousLife")
    def getState(self) -> str:
        self.core.log("ALAutonomousLife", "getState")
        with self.core.lock:
            return self.core.life_state


def _make_backend(physics: bool) -> Robot:
    if not physics:
        from naoteleop.robots.kinematic import KinematicRobot

        return KinematicRobot(initial=POSTURES["Crouch"])
    try:
        from naoteleop.robots import make_robot

        return make_robot("mujoco", initial=POSTURES["Crouch"])
    except ModuleNotFoundError as exc:
        raise BackendError(
            f"--physics needs the MuJoCo NAO (naoteleop.robots.mujoco_sim), which is not available: {exc}"
        ) from None


class VirtualNao:
    """A virtual NAO served over qi; start it with :meth:`start` (or as a context manager).

    Args:
        listen: ``tcp://HOST:PORT``; port 0 picks a free port (see :attr:`url`).
        physics: simulate with MuJoCo instead of the kinematic NAO.
        allow_remote: allow a non-loopback listen address.
        max_calls: how many calls :attr:`calls` keeps (the oldest are dropped).
        speedup: simulated seconds per wall-clock second (1: real time; tests run faster). Every
            step is 10 ms of simulated time; a machine too slow for the speedup runs slower.

    Attributes:
        calls: the received calls, oldest first (:class:`Call`).
        limit_violations: angles received outside the limits or not finite (:class:`LimitViolation`).
    """

    def __init__(
        self,
        listen: str = "tcp://127.0.0.1:0",
        physics: bool = False,
        allow_remote: bool = False,
        max_calls: int = 200_000,
        speedup: float = 1.0,
    ) -> None:
        _check_listen(listen, allow_remote)
        if not (math.isfinite(speedup) and 0.1 <= speedup <= 100.0):
            raise InvalidInputError(f"speedup must be in [0.1, 100], got {speedup}")
        self.speedup = float(speedup)
        self.listen = listen
        self.physics = physics
        self.calls: deque[Call] = deque(maxlen=max_calls)
        self.limit_violations: list[LimitViolation] = []
        self._core: Core | None = None
        self._session: Any = None
        self._thread: threading.Thread | None = None
        self._url: str | None = None
        self._error: BaseException | None = None
        self._service_ids: dict[str, int] = {}

    @property
    def url(self) -> str:
        """The URL clients connect to (with the actual port)."""
        if self._url is None:
            raise BackendError("the virtual NAO is not started")
        return self._url

    @property
    def running(self) -> bool:
        return self._thread is not None and self._thread.is_alive()

    def start(self) -> VirtualNao:
        if self._session is not None:
            return self
        robot = _make_backend(self.physics)
        core = Core(robot, self.calls, self.limit_violations, POSTURES["Crouch"], self.speedup)
        session = qi.Session()
        try:
            session.listenStandalone(self.listen)
        except RuntimeError as exc:
            session.close()
            robot.close()
            raise BackendError(
                f"the virtual NAO cannot listen on {self.listen}: {str(exc).splitlines()[-1]} "
                "(is a virtual NAO or naoqi already running there? pick another port)"
            ) from None
        for service in (ALMotion(core), ALMemory(core), ALRobotPosture(core), ALAutonomousLife(core)):
            name = type(service).__name__
            self._service_ids[name] = int(session.registerService(name, service))
        self._core, self._session = core, session
        self._url = session.endpoints()[0]
        self._thread = threading.Thread(target=self._run, name="virtual-nao-100Hz", daemon=True)
        self._thread.start()
        return self

    def _run(self) -> None:
        core = self._core
        assert core is not None
        dt = 1.0 / RATE_HZ  # [s] simulated, per step
        period = dt / self.speedup  # [s] wall clock, per step
        deadline = time.monotonic() + period
        try:
            while not core.stopping.is_set():
                now = time.monotonic()
                if now < deadline:
                    core.stopping.wait(deadline - now)
                    continue
                deadline = max(deadline + period, now - 5 * period)  # at most 5 steps of catching up
                with core.lock:
                    core.step(dt)
        except BaseException as exc:  # keep the fault for stop() and the log; stop serving
            self._error = exc
            log.error("virtual NAO simulation failed: %s", exc)

    def remove_service(self, name: str) -> None:
        """Unregister one service (a NAOqi module that stops) while the connection stays open:
        clients' calls to it then fail (libqi's "Service removed", "Socket is not connected",
        ... depending on the moment)."""
        if self._session is None:
            raise BackendError("the virtual NAO is not started")
        if name not in self._service_ids:
            raise UnknownNameError("virtual NAO service", name, tuple(self._service_ids))
        self._session.unregisterService(self._service_ids.pop(name))

    def stop(self) -> None:
        """Stop the simulation thread and close the session (clients see a disconnection); idempotent."""
        core, self._core = self._core, None
        if core is not None:
            core.stopping.set()
        if self._thread is not None:
            self._thread.join(timeout=5.0)
            self._thread = None
        if self._session is not None:
            try:
                self._session.close()
            finally:
                self._session = None
        if core is not None:
            core.robot.close()
        # libqi objects left in reference cycles until interpreter exit, or a session still tearing
        # down its sockets then, can abort the process ("terminate called without an active
        # exception"): collect them now and give libqi a moment to finish
        gc.collect()
        time.sleep(QI_SETTLE_S)

    def __enter__(self) -> VirtualNao:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    # --- for tests ----------------------------------------------------------------------------

    def calls_to(self, method: str) -> list[Call]:
        """The logged calls whose method is ``method`` (e.g. ``"setAngles"``)."""
        return [c for c in list(self.calls) if c.method == method]

    def stiffness(self, name: str) -> float:
        core = self._require_core()
        with core.lock:
            return float(core.stiffness[core.index[name]])

    def angles(self) -> dict[str, float]:
        """The sensed angles {joint: rad} now."""
        core = self._require_core()
        with core.lock:
            return dict(zip(NAOQI_BODY_NAMES, core.sensed.tolist(), strict=True))

    @property
    def reply_delay_s(self) -> float:
        """Extra time every call waits before it is handled [s] (a slow link or a busy robot)."""
        return self._require_core().reply_delay_s

    @reply_delay_s.setter
    def reply_delay_s(self, value: float) -> None:
        if not (value >= 0.0 and math.isfinite(value)):
            raise InvalidInputError(f"reply_delay_s must be a finite number of seconds >= 0, got {value}")
        self._require_core().reply_delay_s = float(value)

    @property
    def clock_s(self) -> float:
        """Simulated time since the start [s]."""
        core = self._require_core()
        with core.lock:
            return core.clock_s

    @property
    def error(self) -> BaseException | None:
        """The exception that stopped the simulation thread, if any."""
        return self._error

    def _require_core(self) -> Core:
        if self._core is None:
            raise BackendError("the virtual NAO is not started")
        return self._core


def serve(
    listen: str,
    physics: bool,
    allow_remote: bool = False,
    announce: Callable[[str], None] = print,
    speedup: float = 1.0,
    call_log: Path | None = None,
) -> None:
    """Serve a virtual NAO until Ctrl-C or SIGTERM, then stop it cleanly; with ``call_log``, write
    every call received there at the end (JSON lines: ``time_ns``, ``service``, ``method``,
    ``args``).

    Raises :class:`~naoteleop.errors.BackendError` if it cannot listen or (``physics``) the MuJoCo
    NAO is missing; :class:`~naoteleop.errors.InvalidInputError` for a non-loopback address
    without ``allow_remote``."""
    stop_event = threading.Event()
    previous: Any = None
    in_main = threading.current_thread() is threading.main_thread()

    def on_sigterm(signum: int, frame: FrameType | None) -> None:
        stop_event.set()

    if in_main:
        previous = signal.signal(signal.SIGTERM, on_sigterm)
    virtual = VirtualNao(listen=listen, physics=physics, allow_remote=allow_remote, speedup=speedup)
    try:
        virtual.start()
        backend = "MuJoCo" if physics else "kinematic"
        announce(
            f"virtual NAO ({backend}) serving ALMotion, ALMemory, ALRobotPosture, ALAutonomousLife at "
            f"{virtual.url}; Ctrl-C to stop"
        )
        try:
            while not stop_event.wait(0.2):
                if not virtual.running:
                    raise BackendError(f"the virtual NAO's simulation stopped: {virtual.error}")
        except KeyboardInterrupt:
            pass
    finally:
        calls = list(virtual.calls)
        virtual.stop()
        if call_log is not None:
            write_call_log(calls, call_log)
        if in_main and previous is not None:
            signal.signal(signal.SIGTERM, previous)
    announce("virtual NAO stopped")


def write_call_log(calls: list[Call], path: Path) -> None:
    """The calls as JSON lines (arguments as libqi delivered them: lists, numbers, strings)."""
    with Path(path).open("w", encoding="utf-8") as f:
        for c in calls:
            f.write(
                json.dumps(
                    {"time_ns": c.time_ns, "service": c.service, "method": c.method, "args": list(c.args)},
                    default=str,
                )
            )
            f.write("\n")


__all__ = ["SERVICES", "Call", "LimitViolation", "VirtualNao", "serve"]
