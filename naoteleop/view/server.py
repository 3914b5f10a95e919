"""The browser view on viser: the live view of a run and the player of a recording (the scene's
handles and the panel are :mod:`~naoteleop.view.drawing`).

viser serves its own three.js client from the wheel; the page asks for nothing outside the
server it came from (no environment map is configured: the default lights only; viser's fonts
are in its bundle). The server binds 127.0.0.1 unless another host is asked for.

Cost to the control loop (:class:`LiveView`): the tick only copies a snapshot, at most
``rate_hz`` times a second of wall time, and offers it to a small mailbox without waiting; the
view's own process (spawned: it shares no GIL with the control loop) builds the scene from the
newest snapshot and hands it to viser, whose thread writes to the browsers. A slow or absent
browser never blocks a tick: at worst fewer frames are drawn.
"""

from __future__ import annotations

import contextlib
import math
import multiprocessing
import os
import queue
import signal
import sys
import threading
import time
from collections.abc import Iterator, Sequence
from typing import TYPE_CHECKING, Any

import numpy as np

from naoteleop.view.capture import GeomShapes, SimGeoms, sim_geoms, take
from naoteleop.view.drawing import PANEL_RATE_HZ, SceneDrawer, panel_text, viser_module
from naoteleop.view.scene import Snapshot, build_scene

if TYPE_CHECKING:
    from viser import ViserServer

    from naoteleop.controller import TickEvent
    from naoteleop.robots.base import Robot

__all__ = [
    "LIVE_RATE_HZ",
    "MAILBOX_SIZE",
    "PANEL_RATE_HZ",
    "VIEW_NICENESS",
    "LiveView",
    "Player",
    "SceneDrawer",
    "panel_text",
    "start_server",
    "viser_module",
]

LIVE_RATE_HZ = 30.0
VIEW_NICENESS = 10  # the view's process yields the CPU to the control loop
MAILBOX_SIZE = 4  # snapshots waiting for the view's process; more are dropped, never waited for


@contextlib.contextmanager
def _ctrl_c_deferred() -> Iterator[None]:
    """Ctrl-C (SIGINT) held back on this thread for the block and delivered as it ends.

    For a put into a :class:`multiprocessing.Queue`: a KeyboardInterrupt raised inside the put,
    after it has taken the queue's lock and before the ``with`` that releases it, leaves that
    lock held, and the stop's own put then waits for it forever. Seen once in a fresh-clone CI
    run (``test_live_view_moves_and_stays_on_loopback``: the interrupted run never exited), then
    caught by ``py-spy``: the main thread in ``LiveView.close``, ``Queue.put``, waiting for the
    queue's condition lock, and the queue's feeder thread idle."""
    if not hasattr(signal, "pthread_sigmask"):  # not on POSIX: nothing to hold it back with
        yield
        return
    previous = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})
    try:
        yield
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, previous)


def start_server(host: str, port: int) -> ViserServer:
    """A viser server on ``host:port`` (raises :class:`BackendError` if the port is taken)."""
    from naoteleop.errors import BackendError

    viser = viser_module()
    try:
        return viser.ViserServer(host=host, port=port, verbose=False)
    except OSError as exc:
        raise BackendError(f"--view {host}:{port}: cannot serve there ({exc})") from exc


def _serve_live(host: str, port: int, label: str, inbox: Any, outbox: Any) -> None:
    """The view's own process: serve, then draw the newest snapshot in ``inbox`` (older ones are
    dropped). Messages: ("attach", label, GeomShapes | None), ("snap", Snapshot), ("stop",).

    It runs at a lower CPU priority (nice + 10) than the control loop: on a busy machine the
    scheduler serves the ticks first and the view draws fewer frames."""
    with contextlib.suppress(OSError, AttributeError):
        os.nice(VIEW_NICENESS)
    try:
        server = start_server(host, port)
    except Exception as exc:
        outbox.put(("error", str(exc)))
        return
    server.on_client_connect(lambda _client: outbox.put(("client",)))
    outbox.put(("ready", int(server.get_port())))
    drawer: SceneDrawer | None = None
    shapes: GeomShapes | None = None
    drawn = 0
    errors: list[str] = []
    while True:
        message = inbox.get()
        while message[0] == "snap" and not inbox.empty():  # only the newest snapshot is drawn
            try:
                message = inbox.get_nowait()
            except queue.Empty:
                break
        kind = message[0]
        if kind == "stop":
            break
        try:
            if kind == "attach":
                label, shapes = message[1], message[2]
                drawer = None
            elif kind == "snap":
                if drawer is None:
                    server.scene.reset()
                    server.gui.reset()
                    drawer = SceneDrawer(server, label, shapes)
                drawer.draw(build_scene(message[1]))
                drawn += 1
        except Exception as exc:  # the view must never stop a run: note it, go on
            if len(errors) < 10:
                errors.append(repr(exc))
    outbox.put(("stopped", drawn, errors))
    server.stop()


class LiveView:
    """The live view of runs: ``on_tick`` for :attr:`naoteleop.controller.RunOptions.on_tick`.

    The scene is built and served by a process of its own (no share of the control process's
    GIL); the tick only copies a snapshot, at most ``rate_hz`` times a second of wall time, and
    offers it without waiting (a full mailbox drops it).

    Args:
        host, port: where to serve (port 0: any free port, see :attr:`port`).
        label: the panel's title.
        rate_hz: at most this many snapshots a second of wall time.
        start_timeout_s: how long the view's process may take to start serving.
    """

    def __init__(
        self,
        host: str,
        port: int,
        label: str = "naoteleop",
        rate_hz: float = LIVE_RATE_HZ,
        start_timeout_s: float = 120.0,
    ) -> None:
        from naoteleop.errors import BackendError

        viser_module()  # the extra is here, or the one-line message now
        context = multiprocessing.get_context("spawn")
        self._inbox: Any = context.Queue(maxsize=MAILBOX_SIZE)
        self._outbox: Any = context.Queue()
        self._process = context.Process(
            target=_serve_live, args=(host, port, label, self._inbox, self._outbox), daemon=True
        )
        self._process.start()
        try:
            reply = self._outbox.get(timeout=start_timeout_s)
            while reply[0] == "client":  # a page connected before the "ready" was read
                reply = self._outbox.get(timeout=start_timeout_s)
        except queue.Empty:
            self._process.terminate()
            raise BackendError(f"--view {host}:{port}: the view did not start") from None
        if reply[0] != "ready":
            self._process.join(timeout=5)
            raise BackendError(str(reply[1]))
        self.host, self.port = host, int(reply[1])
        self.label = label
        self.period = 1.0 / rate_hz
        self._geoms: SimGeoms | None = None
        self._last = -math.inf
        self.snapshots_taken = 0
        self.snapshots_dropped = 0
        self.frames_drawn = 0
        self.errors: list[str] = []
        self._closed = False

    @property
    def url(self) -> str:
        return f"http://{self.host}:{self.port}"

    def attach(self, robot: Robot, label: str | None = None) -> None:
        """Show ``robot``'s run next (its simulator geoms too); call before the run starts."""
        self._geoms = sim_geoms(robot)
        if label is not None:
            self.label = label
        self._last = -math.inf
        shapes = None if self._geoms is None else self._geoms.shapes()
        with _ctrl_c_deferred():
            self._inbox.put(("attach", self.label, shapes), timeout=10)

    def wait_for_browser(self, timeout_s: float | None = None) -> bool:
        """Block until a browser shows the page (True), or ``timeout_s`` passes (False)."""
        try:
            while self._outbox.get(timeout=timeout_s)[0] != "client":
                pass
        except queue.Empty:
            return False
        return True

    def on_tick(self, event: TickEvent) -> None:
        """On the control thread: a snapshot at most every ``1 / rate_hz`` s of wall time, offered
        to the view's process without waiting."""
        now = time.perf_counter()
        if now - self._last < self.period:
            return
        self._last = now
        try:
            snapshot = take(event, self._geoms)
            with _ctrl_c_deferred():  # a Ctrl-C inside the put would leave the queue locked
                self._inbox.put_nowait(("snap", snapshot))
            self.snapshots_taken += 1
        except queue.Full:
            self.snapshots_dropped += 1

    def __call__(self, event: TickEvent) -> None:
        self.on_tick(event)

    def close(self) -> None:
        """Stop serving (the page then shows itself disconnected); idempotent."""
        if self._closed:
            return
        self._closed = True
        try:
            with _ctrl_c_deferred():
                self._inbox.put(("stop",), timeout=5)
            reply = self._outbox.get(timeout=20)
            while reply[0] == "client":
                reply = self._outbox.get(timeout=20)
            if reply[0] == "stopped":
                self.frames_drawn, self.errors = int(reply[1]), list(reply[2])
        except (queue.Empty, queue.Full):
            pass
        self._process.join(timeout=10)
        if self._process.is_alive():
            self._process.terminate()
            self._process.join(timeout=5)
        for mailbox in (self._inbox, self._outbox):
            mailbox.close()
            mailbox.join_thread()


def serve_live(spec: str, label: str, note: str = "") -> LiveView:
    """The :class:`LiveView` that ``--view [HOST:]PORT`` (``spec``) asks for; its address goes to
    stderr, with where it can be reached from and ``note``."""
    from naoteleop.view import is_loopback, parse_address

    host, port = parse_address(spec)
    live = LiveView(host, port, label=label)
    where = "" if is_loopback(host) else " (reachable from other machines)"
    print(f"view: {live.url}{where}{note}", file=sys.stderr, flush=True)
    return live


class Player:
    """A finished run in the browser: a time slider and play/pause over its snapshots.

    Args:
        snapshots: the run's snapshots, in time order.
        label: the panel's title.
        host, port: where to serve.
        start_s: the slider's first position [s].
        geoms: the simulator's geoms the snapshots carry poses of, or None.
    """

    def __init__(
        self,
        snapshots: Sequence[Snapshot],
        label: str,
        host: str,
        port: int,
        start_s: float = 0.0,
        geoms: GeomShapes | None = None,
    ) -> None:
        self.snapshots = list(snapshots)
        self.times = np.array([s.t for s in self.snapshots])
        self.server = start_server(host, port)
        self.host, self.port = host, int(self.server.get_port())
        self.drawer = SceneDrawer(self.server, label, geoms)
        gui = self.server.gui
        t0, t1 = float(self.times[0]), float(self.times[-1])
        step = float(np.median(np.diff(self.times))) if len(self.times) > 1 else 0.1
        start = min(max(start_s, t0), t1)
        # Any: viser's types make GuiSliderHandle.value read-only (its props mixin), it is not
        self.slider: Any = gui.add_slider(
            "time [s]", min=t0, max=max(t1, t0 + step), step=step, initial_value=start
        )
        self.playing = gui.add_checkbox("play", False)
        self._lock = threading.Lock()
        self.index = -1
        self.slider.on_update(lambda _: self.show_time(float(self.slider.value)))
        self.show_time(start)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._play, name="naoteleop-player", daemon=True)
        self._thread.start()

    @property
    def url(self) -> str:
        return f"http://{self.host}:{self.port}"

    def show_time(self, t: float) -> None:
        """Draw the last snapshot not later than ``t`` [s]."""
        i = max(int(np.searchsorted(self.times, t + 1e-9, side="right")) - 1, 0)
        with self._lock:
            if i != self.index:
                self.index = i
                self.drawer.draw(build_scene(self.snapshots[i]), force_panel=True)

    def _play(self) -> None:
        period = 1.0 / LIVE_RATE_HZ
        while not self._stop.wait(period):
            if not self.playing.value:
                continue
            t = float(self.slider.value) + period
            if t > self.times[-1]:
                t = float(self.times[0])
            self.slider.value = t
            self.show_time(t)

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=2.0)
        self.server.stop()
