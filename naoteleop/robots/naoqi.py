"""The real NAO over NAOqi (libqi's ``qi`` package): a :class:`~naoteleop.robots.base.Robot` that
sends joint targets with ``ALMotion.setAngles`` and reads joints, the inertial unit and the foot
FSRs, without ever blocking a control tick on the network.

Only NAOqi's documented API is used:

* ``ALMotion``: ``wakeUp``, ``rest``, ``setAngles(names, angles,
  fractionMaxSpeed)``, ``getAngles(names, useSensors)``, ``getBodyNames("Body")``,
  ``getLimits("Body")``; with ``--solver naoqi`` also ``setPositions(chain, FRAME_TORSO,
  [x, y, z, 0, 0, 0], fractionMaxSpeed, 7)`` (:meth:`NaoqiRobot.set_positions`: the robot's own
  Cartesian control, position only);
* ``ALMemory``: ``getListData(keys)`` for ``Device/SubDeviceList/InertialSensor/Angle{X,Y}/Sensor/Value``
  [rad] and the eight ``Device/SubDeviceList/{L,R}Foot/FSR/<name>/Sensor/Value`` [kg];
* ``ALAutonomousLife``: ``getState``, ``setState("disabled")`` (where the service exists), so
  that autonomous abilities do not fight the teleoperation;
* ``ALRobotPosture``: ``goToPosture("StandInit", speed)`` after waking up (optional).

Timing: ``command`` hands ``setAngles`` to libqi with ``_async=True`` and returns at once; while
a call is still in flight, later commands are merged (coalesced, the latest value of each joint
wins) and sent by the first ``command``/``read``/``advance`` after it completes. ``read``
returns the latest values of a background fetch (``getAngles`` + ``getListData``) that each
``read``/``command``/``advance`` relaunches once the previous one has completed, so the data
are about one tick old (``RobotState.extra["age_s"]``). ``advance(dt)`` waits for the next
tick on the monotonic clock.

Safety: commands are refused when not finite and clipped (with a warning, counted in
``clipped_count``) to the intersection of naoteleop's joint limits (:data:`naoteleop.nao.JOINTS`)
and the limits the robot reports; ``fractionMaxSpeed`` is capped by the constructor's
``fraction_max_speed``. The robot is prepared by :meth:`NaoqiRobot.wake_up` (autonomous life
off, stiffness on, StandInit) before the first command. On :meth:`NaoqiRobot.close` (normal
end, Ctrl-C through the context manager, errors) commanding stops and ``ALMotion.rest()`` is
called: NAOqi documents it as going to a relaxed, safe posture (Crouch on NAO, centre of mass
low over both feet) and then turning the motors off, which is the state in which a NAO can be
left unattended; ``goToPosture("StandInit")`` would leave it standing stiff, which is not.
A lost connection is reported as one :class:`~naoteleop.errors.BackendError` line
``lost connection to NAOqi at URL (...)``; the robot then keeps its last target (NAOqi's own
behaviour) and cannot be rested from here.
"""

from __future__ import annotations

import gc
import logging
import math
import threading
import time
from collections import deque
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any
from urllib.parse import urlsplit

from naoteleop import nao
from naoteleop.errors import BackendError, DependencyMissingError, InvalidInputError, UnknownNameError
from naoteleop.robots.base import Robot, RobotState
from naoteleop.robots.naoqi_tls import KnownRobots, PinnedRelay, check_credentials_url, trusted_pin

log = logging.getLogger(__name__)

GRAVITY = 9.80665  # [m/s^2], to turn the FSRs' kilograms into newtons

NAOQI_BODY_NAMES: tuple[str, ...] = (
    "HeadYaw", "HeadPitch",
    "LShoulderPitch", "LShoulderRoll", "LElbowYaw", "LElbowRoll", "LWristYaw", "LHand",
    "LHipYawPitch", "LHipRoll", "LHipPitch", "LKneePitch", "LAnklePitch", "LAnkleRoll",
    "RHipYawPitch", "RHipRoll", "RHipPitch", "RKneePitch", "RAnklePitch", "RAnkleRoll",
    "RShoulderPitch", "RShoulderRoll", "RElbowYaw", "RElbowRoll", "RWristYaw", "RHand",
)  # fmt: skip
"""``ALMotion.getBodyNames("Body")`` of a NAO H25, in NAOqi's order (Head, LArm, LLeg, RLeg, RArm)."""

NAOQI_CHAINS: dict[str, tuple[str, ...]] = {
    "Head": NAOQI_BODY_NAMES[0:2],
    "LArm": NAOQI_BODY_NAMES[2:8],
    "LLeg": NAOQI_BODY_NAMES[8:14],
    "RLeg": NAOQI_BODY_NAMES[14:20],
    "RArm": NAOQI_BODY_NAMES[20:26],
}
"""NAOqi's chain names and their joints (the arms include WristYaw and Hand)."""

INERTIAL_KEYS: tuple[str, str] = (
    "Device/SubDeviceList/InertialSensor/AngleX/Sensor/Value",
    "Device/SubDeviceList/InertialSensor/AngleY/Sensor/Value",
)
"""ALMemory keys of the torso angles relative to gravity [rad]: roll (X) and pitch (Y)."""


def fsr_key(side: str, sensor: str) -> str:
    """ALMemory key of one foot pressure sensor [kg]; ``side`` is ``"L"`` or ``"R"``, ``sensor``
    one of :data:`naoteleop.nao.FSR_NAMES`."""
    return f"Device/SubDeviceList/{side}Foot/FSR/{sensor}/Sensor/Value"


FSR_KEYS: tuple[str, ...] = tuple(fsr_key(side, s) for side in ("L", "R") for s in nao.FSR_NAMES)
"""The eight FSR keys: the left foot's four (in :data:`naoteleop.nao.FSR_NAMES` order), then the right's."""

SENSOR_KEYS: tuple[str, ...] = (*INERTIAL_KEYS, *FSR_KEYS)

FRAME_TORSO = 0  # ALMotion's frame constants
AXIS_MASK_VEL = 7  # x, y and z: position only
EFFECTORS: tuple[str, ...] = ("Head", "LArm", "RArm", "LLeg", "RLeg", "Torso")

DEFAULT_PORT = {"tcp": 9559, "tcps": 9503}
LATENCY_WINDOW = 20  # sensor fetches whose round trips give the link's latency
MAX_PLANNED_LATENCY_S = 0.5  # the controller plans at most this far ahead for a slow link
QI_SETTLE_S = 0.1  # [s] libqi's asynchronous teardown after Session.close

CHECKLIST = (
    "check that the robot is switched on and NAOqi has finished booting (press the chest button: "
    "NAO says its IP address), that this computer is on the robot's network, that the IP and port "
    "are right (tcp://IP:9559; tcps://IP:9503 with user and token on NAOqi 2.9), and pass them with "
    "--url; to try without a robot, run `naoteleop virtual-nao` and use --url tcp://127.0.0.1:9559"
)


def _import_qi() -> Any:
    try:
        import qi
        import qi.logging
    except ImportError as exc:  # pragma: no cover - qi is in the dev environment
        raise DependencyMissingError(
            "the NAOqi backend needs libqi's Python package: pip install 'naoteleop[naoqi]'"
        ) from exc
    # libqi warns on every Session that no qi.Application exists; that is expected here
    qi.logging.setFilters("-qi.path.sdklayout")
    return qi


def normalize_url(url: str) -> str:
    """``tcp://HOST[:PORT]`` or ``tcps://HOST[:PORT]`` with NAOqi's default port filled in.

    Raises :class:`InvalidInputError` for anything else (e.g. a bare IP or ``http://``)."""
    parts = urlsplit(url)
    if parts.scheme not in DEFAULT_PORT or not parts.hostname:
        raise InvalidInputError(
            f"NAOqi URL {url!r} is not tcp://HOST:PORT or tcps://HOST:PORT (e.g. tcp://192.168.1.10:9559)"
        )
    try:
        port = parts.port
    except ValueError as exc:
        raise InvalidInputError(f"NAOqi URL {url!r} has a bad port: {exc}") from None
    host = parts.hostname if ":" not in parts.hostname else f"[{parts.hostname}]"
    return f"{parts.scheme}://{host}:{port if port is not None else DEFAULT_PORT[parts.scheme]}"


class _Authenticator:
    """libqi's client authenticator protocol: ``initialAuthData()`` returns user and token."""

    def __init__(self, user: str, token: str) -> None:
        self._data = {"user": user, "token": token}

    def initialAuthData(self) -> dict[str, str]:
        return dict(self._data)

    def _processAuth(self, data: object) -> dict[str, str]:  # a single round is enough for NAOqi 2.9
        return {}


class _AuthenticatorFactory:
    def __init__(self, user: str, token: str) -> None:
        self._user = user
        self._token = token

    def newAuthenticator(self) -> _Authenticator:
        return _Authenticator(self._user, self._token)

    def authVersionMajor(self) -> int:
        return 1

    def authVersionMinor(self) -> int:
        return 0


def _first_line(error: object) -> str:
    """The first non-empty line of a libqi error (remote errors carry a Python traceback)."""
    lines = [line.strip() for line in str(error).splitlines() if line.strip()]
    return lines[0] if lines else "unknown error"


def _wait(future: Any, timeout_s: float) -> bool:
    """Wait for a qi.Future at most ``timeout_s`` in slices (so that Ctrl-C gets through);
    True when it finished."""
    deadline = time.monotonic() + timeout_s
    while not future.isFinished():
        left = deadline - time.monotonic()
        if left <= 0.0:
            return False
        future.wait(max(1, int(min(left, 0.1) * 1000)))
    return True


class NaoqiRobot(Robot):
    """A NAO (NAOqi 2.x) reached through libqi.

    Args:
        url: ``tcp://HOST:9559`` (NAOqi 2.8 and earlier; default port filled in) or
            ``tcps://HOST:9503`` (NAOqi 2.9, with ``user`` and ``token``).
        user, token: credentials for NAOqi 2.9's authenticated ``tcps`` endpoint.
        fraction_max_speed: cap in (0, 1] on ``fractionMaxSpeed`` of every ``setAngles``.
        start_posture: posture for ``ALRobotPosture.goToPosture`` after waking up (``None``: stay
            where ``wakeUp`` leaves the robot).
        disable_autonomous_life: set ``ALAutonomousLife`` to ``"disabled"`` before waking up.
        connect_timeout_s: how long to try to connect [s].
        reply_timeout_s: a call or fetch with no reply for this long means the link is lost [s].
        trust_fingerprint: ``SHA256:..`` of the certificate a ``tcps`` robot must present on first
            contact (then pinned; see :mod:`naoteleop.robots.naoqi_tls`).
        known_robots: the pin file (default ``$NAOTELEOP_KNOWN_ROBOTS`` or
            ``~/.config/naoteleop/known_robots``).
        confirm: asked (with the fingerprint) whether to trust a robot met for the first time;
            ``None``: only ``trust_fingerprint`` can.
        posture_timeout_s: how long ``wakeUp``, ``goToPosture`` and ``rest`` may take [s].

    Raises:
        BackendError: the robot cannot be reached, or a needed service is missing; the message
            says what to check.
    """

    name = "naoqi"
    simulated = False
    has_imu = True
    has_contacts = True

    def __init__(
        self,
        url: str = "tcp://127.0.0.1:9559",
        user: str | None = None,
        token: str | None = None,
        fraction_max_speed: float = 0.3,
        start_posture: str | None = "StandInit",
        disable_autonomous_life: bool = True,
        connect_timeout_s: float = 5.0,
        reply_timeout_s: float = 2.0,
        posture_timeout_s: float = 30.0,
        trust_fingerprint: str | None = None,
        known_robots: str | Path | None = None,
        confirm: Callable[[str], bool] | None = None,
    ) -> None:
        if not (0.0 < fraction_max_speed <= 1.0):
            raise InvalidInputError(f"fraction_max_speed must be in (0, 1], got {fraction_max_speed}")
        self.url = normalize_url(url)
        self.fraction_max_speed = float(fraction_max_speed)
        self.start_posture = start_posture
        self.disable_autonomous_life = disable_autonomous_life
        self.reply_timeout_s = float(reply_timeout_s)
        self.posture_timeout_s = float(posture_timeout_s)
        self.clipped_count = 0
        """How many joint values were clipped to the limits (a warning is logged per joint once)."""
        self.coalesced_count = 0
        """How many commands were merged into a later ``setAngles`` because one was in flight."""
        self.sent_count = 0
        """How many ``setAngles`` calls were sent."""
        self.positions_sent_count = 0
        """How many ``setPositions`` calls were sent."""

        self._qi = _import_qi()
        self._lock = threading.Lock()
        self._lost_reason: str | None = None
        self._lost_reported = False  # the lost link was already said in an error
        self._latencies: deque[float] = deque(maxlen=LATENCY_WINDOW)
        self._tick_s: float | None = None
        self._last_round_trip: float | None = None
        self._slow_reported = False
        self._closed = False
        self._awake = False  # True once wake_up() prepared the robot (even if it was awake before)
        self._warned_clip: set[str] = set()
        self._pending: dict[str, float] = {}
        self._pending_fraction = self.fraction_max_speed
        self._command_future: Any = None
        self._command_sent_at = 0.0
        self._pending_positions: dict[str, list[float]] = {}
        self._positions_fraction = self.fraction_max_speed
        self._position_futures: list[Any] = []
        self._positions_sent_at = 0.0
        self._state_futures: tuple[Any, Any] | None = None
        self._state_sent_at = 0.0
        self._next_tick: float | None = None
        self._limits = {n: (nao.JOINTS[n].lower, nao.JOINTS[n].upper) for n in NAOQI_BODY_NAMES}

        check_credentials_url(self.url, user, token)
        self._relay: PinnedRelay | None = None
        connect_url = self.url
        if self.url.startswith("tcps://"):  # libqi speaks to a local relay through a pinned TLS link
            parts = urlsplit(self.url)
            host, port = str(parts.hostname), int(parts.port or DEFAULT_PORT["tcps"])
            known = KnownRobots(Path(known_robots) if known_robots is not None else None)
            pin = trusted_pin(host, port, trust_fingerprint, known, confirm)
            self._relay = PinnedRelay(host, port, pin)
            connect_url = self._relay.url
        try:
            self._session = self._connect(connect_url, user, token, connect_timeout_s)
        except BaseException:
            if self._relay is not None:
                self._relay.close()
            raise
        try:
            self._motion = self._service("ALMotion", required=True)
            self._memory = self._service("ALMemory", required=True)
            self._posture = self._service("ALRobotPosture", required=False)
            self._life = self._service("ALAutonomousLife", required=False)
            self._check_body()
            self._session.disconnected.connect(self._on_disconnected)
            self._angles, self._sensors = self._fetch_state_blocking()
            self._state_time = time.monotonic()
            self._start_time = self._state_time
        except BaseException:
            self._session.close()
            raise

    # --- connection ---------------------------------------------------------------------------

    def _connect(self, url: str, user: str | None, token: str | None, timeout_s: float) -> Any:
        """A qi session connected to ``url`` (the robot, or the local TLS relay to it)."""
        session = self._qi.Session()
        if user is not None or token is not None:
            if not hasattr(session, "setClientAuthenticatorFactory"):
                raise BackendError(
                    f"cannot log in to NAOqi at {self.url}: this qi package has no "
                    "Session.setClientAuthenticatorFactory (needed for user/token on NAOqi 2.9); "
                    "install a newer qi (pip install -U qi)"
                )
            session.setClientAuthenticatorFactory(_AuthenticatorFactory(user or "nao", token or ""))
        future = session.connect(url, _async=True)
        if not _wait(future, timeout_s):
            if future.isCancelable():
                future.cancel()
            session.close()
            raise BackendError(f"no answer from NAOqi at {self.url} within {timeout_s:g} s: {CHECKLIST}")
        if future.hasError():
            error = _first_line(future.error())
            session.close()
            hint = ""
            if self.url.startswith("tcps://") and user is None:
                hint = " (tcps needs user and token)"
            raise BackendError(f"cannot connect to NAOqi at {self.url}: {error}{hint}; {CHECKLIST}")
        return session

    def _service(self, name: str, required: bool) -> Any:
        try:
            return self._session.service(name)
        except RuntimeError as exc:
            if required:
                raise BackendError(
                    f"NAOqi at {self.url} has no {name} service ({exc}): is it a NAO with NAOqi fully "
                    "started (wait for the boot to finish), and is --url the robot's NAOqi, not another "
                    "qi service?"
                ) from None
            log.info("NAOqi at %s has no %s service; going on without it", self.url, name)
            return None

    def _check_body(self) -> None:
        names = list(self._call(self._motion.getBodyNames, "ALMotion.getBodyNames", "Body"))
        missing = [n for n in NAOQI_BODY_NAMES if n not in names]
        if missing:
            raise BackendError(
                f"the robot at {self.url} is not a NAO H25: ALMotion.getBodyNames('Body') lacks {missing}"
            )
        try:
            limits = self._call(self._motion.getLimits, "ALMotion.getLimits", "Body")
        except BackendError as exc:
            log.warning("ALMotion.getLimits failed (%s); using naoteleop's joint limits only", exc)
            return
        for joint_name, row in zip(names, limits, strict=False):
            if joint_name in self._limits and len(row) >= 2:
                lower, upper = self._limits[joint_name]
                lower, upper = max(lower, float(row[0])), min(upper, float(row[1]))
                if lower <= upper:
                    self._limits[joint_name] = (lower, upper)

    def _on_disconnected(self, reason: object = "") -> None:  # runs in a libqi thread
        with self._lock:
            if self._lost_reason is None:
                self._lost_reason = str(reason) or "disconnected"

    def _lost_error(self, detail: str | None = None) -> BackendError:
        """The one-line error of a lost link; from now on the link counts as lost (close() then
        does not wait for a robot that does not answer)."""
        reason = detail or self._lost_reason or "disconnected"
        with self._lock:
            if self._lost_reason is None:
                self._lost_reason = reason
        self._lost_reported = True
        return BackendError(
            f"lost connection to NAOqi at {self.url} ({reason}); the robot keeps its last posture "
            "(it could not be rested from here)"
        )

    def _check_link(self) -> None:
        if self._closed:
            raise BackendError(f"the NAOqi connection to {self.url} is closed")
        if self._lost_reason is not None:
            raise self._lost_error()

    def _call(self, method: Any, what: str, *args: Any, timeout_s: float | None = None) -> Any:
        """A blocking call with a bounded wait (used outside the control loop only)."""
        try:
            future = method(*args, _async=True)
        except RuntimeError as exc:
            raise self._failure(what, exc) from None
        if not _wait(future, self.reply_timeout_s if timeout_s is None else timeout_s):
            raise self._lost_error(f"{what} did not answer")
        if future.hasError():
            raise self._failure(what, future.error())
        return future.value()

    def _failure(self, what: str, error: object) -> BackendError:
        text = _first_line(error)
        if self._lost_reason is not None or not self._session.isConnected():
            return self._lost_error(text)
        return BackendError(f"{what} failed on NAOqi at {self.url}: {text}")

    # --- state --------------------------------------------------------------------------------

    def _launch_state_fetch(self) -> tuple[Any, Any]:
        futures = (
            self._motion.getAngles(list(NAOQI_BODY_NAMES), True, _async=True),
            self._memory.getListData(list(SENSOR_KEYS), _async=True),
        )
        sent = time.monotonic()
        done: list[float] = []

        def on_reply(_future: Any) -> None:  # in a libqi thread: the reply's arrival time
            done.append(time.monotonic())
            if len(done) == len(futures):
                self._last_round_trip = max(done) - sent

        for future in futures:
            future.addCallback(on_reply)
        return futures

    def _harvest(self, futures: tuple[Any, Any]) -> tuple[list[float], list[float]]:
        angles_f, sensors_f = futures
        for f, what in ((angles_f, "ALMotion.getAngles"), (sensors_f, "ALMemory.getListData")):
            if f.hasError():
                raise self._failure(what, f.error())
        angles = [float(v) for v in angles_f.value()]
        sensors = [float(v) for v in sensors_f.value()]
        if len(angles) != len(NAOQI_BODY_NAMES) or len(sensors) != len(SENSOR_KEYS):
            raise BackendError(
                f"unexpected reply sizes from NAOqi at {self.url}: {len(angles)}, {len(sensors)}"
            )
        return angles, sensors

    def _drain_state_fetch(self) -> None:
        """Wait for (and drop) a background state fetch still in flight."""
        if self._state_futures is not None:
            for f in self._state_futures:
                _wait(f, self.reply_timeout_s)
            self._state_futures = None

    def _fetch_state_blocking(self) -> tuple[list[float], list[float]]:
        futures = self._launch_state_fetch()
        for f in futures:
            if not _wait(f, self.reply_timeout_s):
                raise self._lost_error("no reply to getAngles/getListData")
        return self._harvest(futures)

    def _poll(self) -> None:
        """Harvest finished calls, send coalesced commands, keep one state fetch in flight."""
        self._check_link()
        now = time.monotonic()
        if self._state_futures is not None:
            if all(f.isFinished() for f in self._state_futures):
                values = self._harvest(self._state_futures)
                self._angles, self._sensors = values
                self._state_time = now
                if self._last_round_trip is not None:
                    self._measure_latency(self._last_round_trip)
                    self._last_round_trip = None
                self._state_futures = None
            elif now - self._state_sent_at > self.reply_timeout_s:
                raise self._lost_error(f"no sensor reply for {self.reply_timeout_s:g} s")
        if self._state_futures is None:
            try:
                self._state_futures = self._launch_state_fetch()
            except RuntimeError as exc:
                raise self._failure("reading the sensors", exc) from None
            self._state_sent_at = now
        self._flush()
        self._flush_positions()

    def _measure_latency(self, round_trip_s: float) -> None:
        """Keep the last replies' round trips; a link slower than a tick is reported once."""
        self._latencies.append(round_trip_s)
        tick = self._tick_s
        if self._slow_reported or tick is None or len(self._latencies) < LATENCY_WINDOW // 2:
            return
        latency = self.latency_s
        if latency > tick:
            self._slow_reported = True
            log.warning(
                "slow link to NAOqi at %s: replies take %.0f ms, more than a tick (%.0f ms); the "
                "controller now plans %.0f ms ahead",
                self.url, 1e3 * latency, 1e3 * tick, 1e3 * min(latency, MAX_PLANNED_LATENCY_S),
            )  # fmt: skip

    @property
    def latency_s(self) -> float:
        """The median round trip of the last :data:`LATENCY_WINDOW` sensor fetches [s] (0 before any)."""
        if not self._latencies:
            return 0.0
        return float(sorted(self._latencies)[len(self._latencies) // 2])

    @property
    def slow_link(self) -> bool:
        """True once the link was found slower than a tick (and reported)."""
        return self._slow_reported

    def read(self) -> RobotState:
        """The latest state fetched in the background (never waits for the network).

        ``angles`` holds the 26 joints of :data:`NAOQI_BODY_NAMES` [rad], ``foot_force_n`` the
        sum of each foot's four FSRs in newtons; ``extra["age_s"]`` is the age of the data [s].
        """
        self._poll()
        angles = dict(zip(NAOQI_BODY_NAMES, self._angles, strict=True))
        angle_x, angle_y = self._sensors[0], self._sensors[1]
        fsr = self._sensors[2:]
        left = GRAVITY * sum(fsr[:4])
        right = GRAVITY * sum(fsr[4:])
        now = time.monotonic()
        return RobotState(
            time_s=self._state_time - self._start_time,
            angles=angles,
            torso_angle_x=angle_x,
            torso_angle_y=angle_y,
            foot_force_n={"left": left, "right": right},
            fell=max(abs(angle_x), abs(angle_y)) > math.radians(45.0),
            extra={
                "age_s": now - self._state_time,
                "clipped_count": float(self.clipped_count),
                "coalesced_count": float(self.coalesced_count),
                "latency_s": self.latency_s if self._slow_reported else 0.0,
            },
        )

    # --- commands -----------------------------------------------------------------------------

    def _clip(self, name: str, value: float) -> float:
        lower, upper = self._limits[name]
        if lower <= value <= upper:
            return value
        self.clipped_count += 1
        if name not in self._warned_clip:
            self._warned_clip.add(name)
            log.warning(
                "%s target %.4f rad is outside [%.4f, %.4f]: clipped (further clips counted silently)",
                name,
                value,
                lower,
                upper,
            )
        return min(max(value, lower), upper)

    def command(self, angles: Mapping[str, float], fraction_max_speed: float = 1.0) -> None:
        """Send joint targets {NAOqi name: rad} without waiting for the reply.

        The first command calls :meth:`wake_up` unless it was called already (that call
        blocks for the wake-up and the start posture). Non-finite values are
        refused (:class:`InvalidInputError`, nothing is sent); out-of-limit values are clipped.
        The speed fraction sent is ``min(fraction_max_speed, self.fraction_max_speed)``. An unsent
        :meth:`set_positions` target of a chain named here is dropped (the latest command wins).
        """
        self._check_link()
        if not (0.0 < fraction_max_speed <= 1.0):
            raise InvalidInputError(f"fraction_max_speed must be in (0, 1], got {fraction_max_speed}")
        checked: dict[str, float] = {}
        for raw_name, raw_value in angles.items():
            name = str(raw_name)
            if name not in self._limits:
                raise UnknownNameError("joint", name, NAOQI_BODY_NAMES)
            value = float(raw_value)
            if not math.isfinite(value):
                raise InvalidInputError(f"command for {name} is not finite ({value}): nothing sent")
            checked[name] = self._clip(name, value)
        if not checked:
            return
        if not self._awake:
            self.wake_up()
        for effector in list(self._pending_positions):  # joint targets supersede a chain's unsent position
            if any(name in checked for name in NAOQI_CHAINS.get(effector, ())):
                del self._pending_positions[effector]
        self._pending.update(checked)
        self._pending_fraction = min(float(fraction_max_speed), self.fraction_max_speed)
        self._flush()

    def _flush(self) -> None:
        future = self._command_future
        if future is not None:
            if not future.isFinished():
                if self._pending:
                    self.coalesced_count += 1
                if time.monotonic() - self._command_sent_at > self.reply_timeout_s:
                    raise self._lost_error(f"setAngles unanswered for {self.reply_timeout_s:g} s")
                return
            self._command_future = None
            if future.hasError():
                raise self._failure("ALMotion.setAngles", future.error())
        if not self._pending:
            return
        names = list(self._pending)
        values = [self._pending[n] for n in names]
        self._pending = {}
        try:
            self._command_future = self._motion.setAngles(names, values, self._pending_fraction, _async=True)
        except RuntimeError as exc:
            raise self._failure("ALMotion.setAngles", exc) from None
        self._command_sent_at = time.monotonic()
        self.sent_count += 1

    def set_positions(self, targets: Mapping[str, Sequence[float]], fraction_max_speed: float = 1.0) -> None:
        """Send effector position targets {effector: (x, y, z) in FRAME_TORSO [m]} to the robot's
        own Cartesian control without waiting: one ``ALMotion.setPositions(effector, FRAME_TORSO,
        [x, y, z, 0, 0, 0], fractionMaxSpeed, 7)`` each (position only; a new target interrupts
        the previous one, as NAOqi does). While calls are in flight, later targets are merged
        (the latest of each effector wins), and unsent joint targets of the effector's chain are
        dropped. ``fractionMaxSpeed`` is capped as for :meth:`command`.
        """
        self._check_link()
        if not (0.0 < fraction_max_speed <= 1.0):
            raise InvalidInputError(f"fraction_max_speed must be in (0, 1], got {fraction_max_speed}")
        checked: dict[str, list[float]] = {}
        for effector, xyz in targets.items():
            if effector not in EFFECTORS:
                raise UnknownNameError("effector", str(effector), EFFECTORS)
            values = [float(v) for v in xyz]
            if len(values) != 3 or not all(math.isfinite(v) for v in values):
                raise InvalidInputError(f"position target of {effector} is not 3 finite numbers: {values}")
            checked[effector] = values
        if not checked:
            return
        if not self._awake:
            self.wake_up()
        for effector in checked:  # a Cartesian target supersedes unsent joint targets of its chain
            for name in NAOQI_CHAINS.get(effector, ()):
                self._pending.pop(name, None)
        self._pending_positions.update(checked)
        self._positions_fraction = min(float(fraction_max_speed), self.fraction_max_speed)
        self._flush_positions()

    def _flush_positions(self) -> None:
        if self._position_futures:
            if not all(f.isFinished() for f in self._position_futures):
                if self._pending_positions:
                    self.coalesced_count += 1
                if time.monotonic() - self._positions_sent_at > self.reply_timeout_s:
                    raise self._lost_error(f"setPositions unanswered for {self.reply_timeout_s:g} s")
                return
            futures, self._position_futures = self._position_futures, []
            for future in futures:
                if future.hasError():
                    raise self._failure("ALMotion.setPositions", future.error())
        if not self._pending_positions:
            return
        pending, self._pending_positions = self._pending_positions, {}
        try:
            for effector, (x, y, z) in pending.items():
                self._position_futures.append(
                    self._motion.setPositions(
                        effector,
                        FRAME_TORSO,
                        [x, y, z, 0.0, 0.0, 0.0],
                        self._positions_fraction,
                        AXIS_MASK_VEL,
                        _async=True,
                    )
                )
        except RuntimeError as exc:
            raise self._failure("ALMotion.setPositions", exc) from None
        self._positions_sent_at = time.monotonic()
        self.positions_sent_count += len(pending)

    def _drain_commands(self) -> None:
        """Drop unsent targets and wait (bounded) for the calls in flight."""
        self._pending = {}
        self._pending_positions = {}
        future, self._command_future = self._command_future, None
        futures, self._position_futures = self._position_futures, []
        for f in [future, *futures]:
            if f is not None:
                _wait(f, self.reply_timeout_s)

    def advance(self, dt: float) -> None:
        """Wait until the next tick, ``dt`` [s] after the previous one, on the monotonic clock
        (restarting the schedule when more than a tick behind)."""
        if not (dt >= 0.0 and math.isfinite(dt)):
            raise InvalidInputError(f"dt must be a finite number of seconds >= 0, got {dt}")
        if dt > 0.0:
            self._tick_s = dt
        self._poll()
        now = time.monotonic()
        target = now + dt if self._next_tick is None else self._next_tick + dt
        if target < now - dt:
            target = now
        self._next_tick = target
        if self._pending and self._command_future is not None and target > now:
            # a coalesced command waits for the call in flight: send it as soon as that returns
            self._command_future.wait(max(1, int((target - now) * 1000)))
            self._flush()
            now = time.monotonic()
        if target > now:
            time.sleep(target - now)
        self._poll()

    # --- posture ------------------------------------------------------------------------------

    def wake_up(self) -> None:
        """Disable autonomous life (if asked and present), ``ALMotion.wakeUp()`` (stiffness on),
        then ``ALRobotPosture.goToPosture(start_posture, 0.5)`` if set. Blocks until done."""
        self._check_link()
        if self.disable_autonomous_life and self._life is not None:
            state = self._call(self._life.getState, "ALAutonomousLife.getState")
            if state != "disabled":
                log.info("ALAutonomousLife was %r: setting it to 'disabled'", state)
                self._call(
                    self._life.setState,
                    "ALAutonomousLife.setState",
                    "disabled",
                    timeout_s=self.posture_timeout_s,
                )
        self._call(self._motion.wakeUp, "ALMotion.wakeUp", timeout_s=self.posture_timeout_s)
        if self.start_posture is not None:
            if self._posture is None:
                log.warning("no ALRobotPosture service: not going to %s", self.start_posture)
            else:
                ok = self._call(
                    self._posture.goToPosture,
                    "ALRobotPosture.goToPosture",
                    self.start_posture,
                    0.5,
                    timeout_s=self.posture_timeout_s,
                )
                if not ok:
                    raise BackendError(
                        f"ALRobotPosture.goToPosture({self.start_posture!r}) failed at {self.url}"
                    )
        # the posture changed: the next read() must show the woken robot, not the one before
        self._drain_state_fetch()
        self._angles, self._sensors = self._fetch_state_blocking()
        self._state_time = time.monotonic()
        self._awake = True

    def flush(self) -> None:
        """Send what is still pending (coalesced joint and Cartesian targets) and wait until NAOqi
        acknowledges it; raises :class:`BackendError` if it does not within ``reply_timeout_s``."""
        deadline = time.monotonic() + self.reply_timeout_s
        while True:
            self._check_link()
            in_flight = [f for f in (self._command_future, *self._position_futures) if f is not None]
            if not in_flight and not self._pending and not self._pending_positions:
                return
            if time.monotonic() > deadline:
                raise self._lost_error(
                    f"the last command was not acknowledged within {self.reply_timeout_s:g} s"
                )
            for f in in_flight:
                _wait(f, max(deadline - time.monotonic(), 0.0))
            self._flush()
            self._flush_positions()

    def rest(self) -> None:
        """Send the last command and wait for its acknowledgement (the safe posture the controller
        eased to), then ``ALMotion.rest()`` (Crouch, then motors off). Blocks until done."""
        self._check_link()
        try:
            self.flush()
        except BackendError:
            self._drain_commands()
            raise
        self._call(self._motion.rest, "ALMotion.rest", timeout_s=self.posture_timeout_s)
        self._awake = False

    def close(self) -> None:
        """Stop commanding, rest the robot (if the link is up), close the session; idempotent.

        Never raises: a failure to rest is logged as a warning (the robot then holds its last
        target, as NAOqi does when a client goes away)."""
        if self._closed:
            return
        said = self._lost_reported  # a lost link already said in an error is not said again
        try:
            if self._lost_reason is None and self._session.isConnected():
                self.rest()
            elif not said:
                log.warning("connection to NAOqi at %s is lost: the robot could not be rested", self.url)
        except BackendError as exc:
            if not said:
                log.warning("could not rest the robot at %s: %s", self.url, exc)
        finally:
            self._closed = True
            self._pending = {}
            self._command_future = None
            self._state_futures = None
            try:
                self._session.close()
            except RuntimeError as exc:  # pragma: no cover - closing a broken session
                log.debug("closing the qi session: %s", exc)
            # drop the libqi objects now and let libqi finish its asynchronous teardown: objects
            # left until interpreter exit can abort it ("terminate called without an active exception")
            self._motion = self._memory = self._posture = self._life = self._session = None
            if self._relay is not None:
                self._relay.close()
            gc.collect()
            time.sleep(QI_SETTLE_S)

    @property
    def limits(self) -> dict[str, tuple[float, float]]:
        """{joint: (lower, upper)} [rad] that commands are clipped to."""
        return dict(self._limits)

    @property
    def connected(self) -> bool:
        return not self._closed and self._lost_reason is None


def joint_names(names: str | Sequence[str]) -> list[str]:
    """Expand NAOqi ``names`` (a joint, a chain, ``"Body"``, or a list of those) into joint names.

    Raises :class:`UnknownNameError` listing the valid joints and chains."""
    items = [names] if isinstance(names, str) else list(names)
    out: list[str] = []
    for item in items:
        item = str(item)
        if item in ("Body", "Joints", "JointActuators", "Actuators"):
            out.extend(NAOQI_BODY_NAMES)
        elif item in NAOQI_CHAINS:
            out.extend(NAOQI_CHAINS[item])
        elif item in NAOQI_BODY_NAMES:
            out.append(item)
        else:
            raise UnknownNameError("joint or chain", item, (*NAOQI_CHAINS, "Body", *NAOQI_BODY_NAMES))
    return out
