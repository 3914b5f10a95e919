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
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any
from urllib.parse import urlsplit

from naoteleop import nao
from naoteleop.errors import BackendError, InvalidInputError, UnknownNameError
from naoteleop.robots.base import Robot, RobotState, check_fraction
from naoteleop.robots.naoqi.api import EFFECTORS, GRAVITY, NAOQI_BODY_NAMES
from naoteleop.robots.naoqi.commands import CommandQueue
from naoteleop.robots.naoqi.session import (
    DEFAULT_PORT,
    QI_SETTLE_S,
    connect,
    first_line,
    import_qi,
    normalize_url,
    wait,
)
from naoteleop.robots.naoqi.state import StateFetch
from naoteleop.robots.naoqi_tls import KnownRobots, PinnedRelay, check_credentials_url, trusted_pin

log = logging.getLogger(__name__)

CONTROL_SERVICES = ("ALMotion", "ALMemory")
"""The services the control loop calls. A call that fails while the session still counts as
connected is a lost robot when one of them is no longer registered: NAOqi stopping (or
restarting) unregisters its services before it closes the connection, and libqi fails the calls
in flight meanwhile ("Service removed", "Socket is not connected", "The call request could not
be handled", depending on the moment)."""
PROBE_TIMEOUT_S = 1.0
"""How long a failed call's check of the service list may wait [s] (no answer: the robot is lost)."""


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
        check_fraction(fraction_max_speed)
        self.url = normalize_url(url)
        self.fraction_max_speed = float(fraction_max_speed)
        self.start_posture = start_posture
        self.disable_autonomous_life = disable_autonomous_life
        self.reply_timeout_s = float(reply_timeout_s)
        self.posture_timeout_s = float(posture_timeout_s)
        self.clipped_count = 0
        """How many joint values were clipped to the limits (a warning is logged per joint once)."""

        self._qi = import_qi()
        self._lock = threading.Lock()
        self._lost_reason: str | None = None
        self._lost_reported = False  # the lost link was already said in an error
        self._closed = False
        self._awake = False  # True once wake_up() prepared the robot (even if it was awake before)
        self._warned_clip: set[str] = set()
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
            self._session = connect(self._qi, connect_url, self.url, user, token, connect_timeout_s)
        except BaseException:
            if self._relay is not None:
                self._relay.close()
            raise
        try:
            self._motion = self._service("ALMotion", required=True)
            self._memory = self._service("ALMemory", required=True)
            self._commands = CommandQueue(self._motion, self.reply_timeout_s, self._lost_error, self._failure)
            self._posture = self._service("ALRobotPosture", required=False)
            self._life = self._service("ALAutonomousLife", required=False)
            self._check_body()
            self._session.disconnected.connect(self._on_disconnected)
            self._state = StateFetch(
                self._motion, self._memory, self.url, self.reply_timeout_s, self._lost_error, self._failure
            )
            self._start_time = self._state.time_s
        except BaseException:
            self._session.close()
            raise

    # --- connection ---------------------------------------------------------------------------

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
        if not wait(future, self.reply_timeout_s if timeout_s is None else timeout_s):
            raise self._lost_error(f"{what} did not answer")
        if future.hasError():
            raise self._failure(what, future.error())
        return future.value()

    def _failure(self, what: str, error: object) -> BackendError:
        text = first_line(error)
        if self._lost_reason is not None or not self._session.isConnected():
            return self._lost_error(text)
        gone = self._services_gone()
        if gone:
            return self._lost_error(f"{gone}; {what}: {text}")
        return BackendError(f"{what} failed on NAOqi at {self.url}: {text}")

    def _services_gone(self) -> str:
        """Why the robot's end is gone ("ALMotion unregistered"; the service list not answering
        within :data:`PROBE_TIMEOUT_S`), or "" if :data:`CONTROL_SERVICES` are all registered."""
        try:
            future = self._session.services(_async=True)
            if not wait(future, PROBE_TIMEOUT_S):
                return "the service directory did not answer"
            if future.hasError():
                return f"the service directory failed: {first_line(future.error())}"
            names = {str(info["name"]) if isinstance(info, Mapping) else str(info) for info in future.value()}
        except RuntimeError as exc:
            return f"the service directory failed: {first_line(exc)}"
        missing = [name for name in CONTROL_SERVICES if name not in names]
        return f"{' and '.join(missing)} unregistered" if missing else ""

    # --- state --------------------------------------------------------------------------------

    def _poll(self) -> None:
        """Harvest finished calls, send coalesced commands, keep one state fetch in flight."""
        self._check_link()
        self._state.poll()
        self._commands.pump()

    @property
    def latency_s(self) -> float:
        """The median round trip of the last :data:`LATENCY_WINDOW` sensor fetches [s] (0 before any)."""
        return self._state.latency_s

    @property
    def slow_link(self) -> bool:
        """True once the link was found slower than a tick (and reported)."""
        return self._state.slow_reported

    def read(self) -> RobotState:
        """The latest state fetched in the background (never waits for the network).

        ``angles`` holds the 26 joints of :data:`NAOQI_BODY_NAMES` [rad], ``foot_force_n`` the
        sum of each foot's four FSRs in newtons; ``extra["age_s"]`` is the age of the data [s].
        """
        self._poll()
        state = self._state
        angles = dict(zip(NAOQI_BODY_NAMES, state.angles, strict=True))
        angle_x, angle_y = state.sensors[0], state.sensors[1]
        fsr = state.sensors[2:]
        left = GRAVITY * sum(fsr[:4])
        right = GRAVITY * sum(fsr[4:])
        now = time.monotonic()
        return RobotState(
            time_s=state.time_s - self._start_time,
            angles=angles,
            torso_angle_x=angle_x,
            torso_angle_y=angle_y,
            foot_force_n={"left": left, "right": right},
            fell=max(abs(angle_x), abs(angle_y)) > math.radians(45.0),
            extra={
                "age_s": now - state.time_s,
                "clipped_count": float(self.clipped_count),
                "coalesced_count": float(self.coalesced_count),
                "latency_s": state.latency_s if state.slow_reported else 0.0,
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
        check_fraction(fraction_max_speed)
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
        self._commands.add_angles(checked, min(float(fraction_max_speed), self.fraction_max_speed))

    def set_positions(self, targets: Mapping[str, Sequence[float]], fraction_max_speed: float = 1.0) -> None:
        """Send effector position targets {effector: (x, y, z) in FRAME_TORSO [m]} to the robot's
        own Cartesian control without waiting: one ``ALMotion.setPositions(effector, FRAME_TORSO,
        [x, y, z, 0, 0, 0], fractionMaxSpeed, 7)`` each (position only; a new target interrupts
        the previous one, as NAOqi does). While calls are in flight, later targets are merged
        (the latest of each effector wins), and unsent joint targets of the effector's chain are
        dropped. ``fractionMaxSpeed`` is capped as for :meth:`command`.
        """
        self._check_link()
        check_fraction(fraction_max_speed)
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
        self._commands.add_positions(checked, min(float(fraction_max_speed), self.fraction_max_speed))

    def advance(self, dt: float) -> None:
        """Wait until the next tick, ``dt`` [s] after the previous one, on the monotonic clock
        (restarting the schedule when more than a tick behind)."""
        if not (dt >= 0.0 and math.isfinite(dt)):
            raise InvalidInputError(f"dt must be a finite number of seconds >= 0, got {dt}")
        if dt > 0.0:
            self._state.tick_s = dt
        self._poll()
        now = time.monotonic()
        target = now + dt if self._next_tick is None else self._next_tick + dt
        if target < now - dt:
            target = now
        self._next_tick = target
        # a coalesced command waits for the call in flight: send it as soon as that returns
        self._commands.send_coalesced_by(target)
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
        self._state.fetch_blocking()
        self._awake = True

    def flush(self) -> None:
        """Send what is still pending (coalesced joint and Cartesian targets) and wait until NAOqi
        acknowledges it; raises :class:`BackendError` if it does not within ``reply_timeout_s``."""
        deadline = time.monotonic() + self.reply_timeout_s
        while True:
            self._check_link()
            if self._commands.idle:
                return
            if time.monotonic() > deadline:
                raise self._lost_error(
                    f"the last command was not acknowledged within {self.reply_timeout_s:g} s"
                )
            for f in self._commands.in_flight():
                wait(f, max(deadline - time.monotonic(), 0.0))
            self._commands.pump()

    def rest(self) -> None:
        """Send the last command and wait for its acknowledgement (the safe posture the controller
        eased to), then ``ALMotion.rest()`` (Crouch, then motors off). Blocks until done."""
        self._check_link()
        try:
            self.flush()
        except BackendError:
            self._commands.drain()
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
            self._commands.close()
            self._state.forget()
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
    def coalesced_count(self) -> int:
        """How many commands were merged into a later call because one was in flight."""
        return self._commands.coalesced_count

    @property
    def sent_count(self) -> int:
        """How many ``setAngles`` calls were sent."""
        return self._commands.sent_count

    @property
    def positions_sent_count(self) -> int:
        """How many ``setPositions`` calls were sent."""
        return self._commands.positions_sent_count

    @property
    def limits(self) -> dict[str, tuple[float, float]]:
        """{joint: (lower, upper)} [rad] that commands are clipped to."""
        return dict(self._limits)

    @property
    def connected(self) -> bool:
        return not self._closed and self._lost_reason is None
