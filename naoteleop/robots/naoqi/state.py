"""The robot's state fetched in the background: one ``ALMotion.getAngles`` + ``ALMemory.getListData``
pair in flight at a time, relaunched once the previous one has completed (so the data are about
one tick old), and the link's latency from the replies' round trips (a link slower than a tick is
reported once)."""

from __future__ import annotations

import logging
import time
from collections import deque
from collections.abc import Callable
from typing import Any

from naoteleop.errors import BackendError
from naoteleop.robots.naoqi.api import NAOQI_BODY_NAMES, SENSOR_KEYS
from naoteleop.robots.naoqi.session import QiFuture, wait

log = logging.getLogger(__name__)

LATENCY_WINDOW = 20  # sensor fetches whose round trips give the link's latency
MAX_PLANNED_LATENCY_S = 0.5  # the controller plans at most this far ahead for a slow link


class StateFetch:
    """The latest joint angles and sensor values of one NAOqi connection.

    Args:
        motion, memory: the ``ALMotion`` and ``ALMemory`` service proxies.
        url: the robot's address, for the messages.
        reply_timeout_s: a fetch unanswered this long means the link is lost [s].
        lost_error: ``lost_error(detail)``, the error of a lost link.
        failure: ``failure(what, error)``, the error of a failed call.

    After :meth:`fetch_blocking` (the constructor calls it): ``angles`` (26 values of
    :data:`NAOQI_BODY_NAMES` [rad]), ``sensors`` (the values of :data:`SENSOR_KEYS`: torso angles
    X, Y [rad], then the eight FSRs [kg]) and ``time_s`` (monotonic time they arrived [s]).
    """

    def __init__(
        self,
        motion: Any,
        memory: Any,
        url: str,
        reply_timeout_s: float,
        lost_error: Callable[[str], BackendError],
        failure: Callable[[str, object], BackendError],
    ) -> None:
        self.tick_s: float | None = None
        """The control tick [s] a slow link is measured against (set by the robot's ``advance``)."""
        self.slow_reported = False
        """True once the link was found slower than a tick (and reported)."""
        self._motion = motion
        self._memory = memory
        self._url = url
        self._reply_timeout_s = reply_timeout_s
        self._lost_error = lost_error
        self._failure = failure
        self._latencies: deque[float] = deque(maxlen=LATENCY_WINDOW)
        self._last_round_trip: float | None = None
        self._futures: tuple[QiFuture, QiFuture] | None = None
        self._sent_at = 0.0
        self.angles: list[float] = []
        self.sensors: list[float] = []
        self.time_s = 0.0
        self.fetch_blocking()

    def _launch(self) -> tuple[QiFuture, QiFuture]:
        futures = (
            self._motion.getAngles(list(NAOQI_BODY_NAMES), True, _async=True),
            self._memory.getListData(list(SENSOR_KEYS), _async=True),
        )
        sent = time.monotonic()
        done: list[float] = []

        def on_reply(_future: QiFuture) -> None:  # in a libqi thread: the reply's arrival time
            done.append(time.monotonic())
            if len(done) == len(futures):
                self._last_round_trip = max(done) - sent

        for future in futures:
            future.addCallback(on_reply)
        return futures

    def _harvest(self, futures: tuple[QiFuture, QiFuture]) -> tuple[list[float], list[float]]:
        angles_f, sensors_f = futures
        for f, what in ((angles_f, "ALMotion.getAngles"), (sensors_f, "ALMemory.getListData")):
            if f.hasError():
                raise self._failure(what, f.error())
        angles = [float(v) for v in angles_f.value()]
        sensors = [float(v) for v in sensors_f.value()]
        if len(angles) != len(NAOQI_BODY_NAMES) or len(sensors) != len(SENSOR_KEYS):
            raise BackendError(
                f"unexpected reply sizes from NAOqi at {self._url}: {len(angles)}, {len(sensors)}"
            )
        return angles, sensors

    def fetch_blocking(self) -> None:
        """Wait for a fetch in flight (dropping it), then fetch anew and wait for the reply."""
        self.drop()
        futures = self._launch()
        for f in futures:
            if not wait(f, self._reply_timeout_s):
                raise self._lost_error("no reply to getAngles/getListData")
        self.angles, self.sensors = self._harvest(futures)
        self.time_s = time.monotonic()

    def drop(self) -> None:
        """Wait (bounded) for a fetch still in flight and drop it."""
        if self._futures is not None:
            for f in self._futures:
                wait(f, self._reply_timeout_s)
            self._futures = None

    def forget(self) -> None:
        """Forget the fetch in flight and the proxies (the session is closed)."""
        self._futures = None
        self._motion = self._memory = None

    def poll(self) -> None:
        """Harvest a finished fetch and keep one in flight."""
        now = time.monotonic()
        if self._futures is not None:
            if all(f.isFinished() for f in self._futures):
                self.angles, self.sensors = self._harvest(self._futures)
                self.time_s = now
                if self._last_round_trip is not None:
                    self._measure_latency(self._last_round_trip)
                    self._last_round_trip = None
                self._futures = None
            elif now - self._sent_at > self._reply_timeout_s:
                raise self._lost_error(f"no sensor reply for {self._reply_timeout_s:g} s")
        if self._futures is None:
            try:
                self._futures = self._launch()
            except RuntimeError as exc:
                raise self._failure("reading the sensors", exc) from None
            self._sent_at = now

    def _measure_latency(self, round_trip_s: float) -> None:
        """Keep the last replies' round trips; a link slower than a tick is reported once."""
        self._latencies.append(round_trip_s)
        tick = self.tick_s
        if self.slow_reported or tick is None or len(self._latencies) < LATENCY_WINDOW // 2:
            return
        latency = self.latency_s
        if latency > tick:
            self.slow_reported = True
            log.warning(
                "slow link to NAOqi at %s: replies take %.0f ms, more than a tick (%.0f ms); the "
                "controller now plans %.0f ms ahead",
                self._url, 1e3 * latency, 1e3 * tick, 1e3 * min(latency, MAX_PLANNED_LATENCY_S),
            )  # fmt: skip

    @property
    def latency_s(self) -> float:
        """The median round trip of the last :data:`LATENCY_WINDOW` sensor fetches [s] (0 before any)."""
        if not self._latencies:
            return 0.0
        return float(sorted(self._latencies)[len(self._latencies) // 2])
