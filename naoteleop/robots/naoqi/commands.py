"""The commands on their way to NAOqi: joint targets (``ALMotion.setAngles``) and effector positions
(``ALMotion.setPositions``) sent without waiting for the reply. While a call is still in flight,
later targets are merged (coalesced: the latest value of each joint or effector wins) and sent by
the first :meth:`CommandQueue.pump` after the call completes. A joint target drops an unsent
position target of its chain, and the other way round. The targets reaching this module are
already checked (finite, in the limits, known names)."""

from __future__ import annotations

import time
from collections.abc import Callable, Mapping
from typing import Any

from naoteleop.errors import BackendError
from naoteleop.robots.naoqi.api import AXIS_MASK_VEL, FRAME_TORSO, NAOQI_CHAINS
from naoteleop.robots.naoqi.session import QiFuture, wait


class CommandQueue:
    """The in-flight calls and the coalesced targets of one NAOqi connection.

    Args:
        motion: the ``ALMotion`` service proxy.
        reply_timeout_s: a call unanswered this long means the link is lost [s].
        lost_error: ``lost_error(detail)``, the error of a lost link.
        failure: ``failure(what, error)``, the error of a failed call.
    """

    def __init__(
        self,
        motion: Any,
        reply_timeout_s: float,
        lost_error: Callable[[str], BackendError],
        failure: Callable[[str, object], BackendError],
    ) -> None:
        self.coalesced_count = 0
        """How many commands were merged into a later call because one was in flight."""
        self.sent_count = 0
        """How many ``setAngles`` calls were sent."""
        self.positions_sent_count = 0
        """How many ``setPositions`` calls were sent."""
        self._motion = motion
        self._reply_timeout_s = reply_timeout_s
        self._lost_error = lost_error
        self._failure = failure
        self._angles: dict[str, float] = {}
        self._angles_fraction = 1.0
        self._angles_future: QiFuture | None = None
        self._angles_sent_at = 0.0
        self._positions: dict[str, list[float]] = {}
        self._positions_fraction = 1.0
        self._position_futures: list[QiFuture] = []
        self._positions_sent_at = 0.0

    @property
    def idle(self) -> bool:
        """Nothing unsent and no call in flight."""
        return not (self._angles or self._positions or self.in_flight())

    def in_flight(self) -> list[QiFuture]:
        """The calls sent and not yet harvested."""
        return [f for f in (self._angles_future, *self._position_futures) if f is not None]

    def add_angles(self, angles: Mapping[str, float], fraction: float) -> None:
        """Queue joint targets {NAOqi name: rad} at speed ``fraction`` and send them if possible."""
        for effector in list(self._positions):  # joint targets supersede a chain's unsent position
            if any(name in angles for name in NAOQI_CHAINS.get(effector, ())):
                del self._positions[effector]
        self._angles.update(angles)
        self._angles_fraction = fraction
        self.flush_angles()

    def add_positions(self, positions: Mapping[str, list[float]], fraction: float) -> None:
        """Queue effector targets {effector: [x, y, z] in FRAME_TORSO [m]} and send them if possible."""
        for effector in positions:  # a Cartesian target supersedes unsent joint targets of its chain
            for name in NAOQI_CHAINS.get(effector, ()):
                self._angles.pop(name, None)
        self._positions.update(positions)
        self._positions_fraction = fraction
        self.flush_positions()

    def pump(self) -> None:
        """Harvest finished calls and send what is pending."""
        self.flush_angles()
        self.flush_positions()

    def flush_angles(self) -> None:
        future = self._angles_future
        if future is not None:
            if not future.isFinished():
                if self._angles:
                    self.coalesced_count += 1
                if time.monotonic() - self._angles_sent_at > self._reply_timeout_s:
                    raise self._lost_error(f"setAngles unanswered for {self._reply_timeout_s:g} s")
                return
            self._angles_future = None
            if future.hasError():
                raise self._failure("ALMotion.setAngles", future.error())
        if not self._angles:
            return
        names = list(self._angles)
        values = [self._angles[n] for n in names]
        self._angles = {}
        try:
            self._angles_future = self._motion.setAngles(names, values, self._angles_fraction, _async=True)
        except RuntimeError as exc:
            raise self._failure("ALMotion.setAngles", exc) from None
        self._angles_sent_at = time.monotonic()
        self.sent_count += 1

    def flush_positions(self) -> None:
        if self._position_futures:
            if not all(f.isFinished() for f in self._position_futures):
                if self._positions:
                    self.coalesced_count += 1
                if time.monotonic() - self._positions_sent_at > self._reply_timeout_s:
                    raise self._lost_error(f"setPositions unanswered for {self._reply_timeout_s:g} s")
                return
            futures, self._position_futures = self._position_futures, []
            for future in futures:
                if future.hasError():
                    raise self._failure("ALMotion.setPositions", future.error())
        if not self._positions:
            return
        pending, self._positions = self._positions, {}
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

    def send_coalesced_by(self, deadline: float) -> None:
        """With joint targets waiting for the ``setAngles`` in flight: wait for that call until
        ``deadline`` (monotonic [s]) and send them as soon as it returns."""
        now = time.monotonic()
        if self._angles and self._angles_future is not None and deadline > now:
            self._angles_future.wait(max(1, int((deadline - now) * 1000)))
            self.flush_angles()

    def drain(self) -> None:
        """Drop unsent targets and wait (bounded) for the calls in flight."""
        in_flight = self.in_flight()
        self.clear()
        for f in in_flight:
            wait(f, self._reply_timeout_s)

    def close(self) -> None:
        """Forget everything and drop the ``ALMotion`` proxy (the session is closed)."""
        self.clear()
        self._motion = None

    def clear(self) -> None:
        """Drop unsent targets and forget the calls in flight (the session is going away)."""
        self._angles = {}
        self._positions = {}
        self._angles_future = None
        self._position_futures = []
