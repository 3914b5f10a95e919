"""Headless Chromium driven over the DevTools protocol: load the view, take screenshots, press
keys, read the page, and log every request the page makes (for the tests and the README figure).

Debian's ``chromium`` renders WebGL in software (SwiftShader). The DevTools socket listens on
127.0.0.1 only (Chromium's default); the protocol is spoken with ``websockets`` (a dependency
of viser, so part of the ``view`` extra).
"""

from __future__ import annotations

import base64
import contextlib
import json
import os
import shutil
import subprocess
import tempfile
import time
import urllib.request
from pathlib import Path
from types import TracebackType
from typing import Any

from naoteleop.errors import BackendError, DependencyMissingError

CHROMIUM_FLAGS: tuple[str, ...] = (
    "--headless=new",
    "--no-sandbox",
    "--use-angle=swiftshader",
    "--enable-unsafe-swiftshader",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--disable-default-apps",
    "--disable-extensions",
    "--no-first-run",
    "--no-default-browser-check",
    "--metrics-recording-only",
    "--mute-audio",
)


def find_chromium() -> str:
    for name in ("chromium", "chromium-browser", "google-chrome"):
        path = shutil.which(name)
        if path:
            return path
    raise DependencyMissingError("no chromium found: apt-get install chromium (make install does)")


class Browser:
    """One headless Chromium with one page; use as a context manager.

    Attributes:
        requests: every URL the page and its workers asked for (HTTP requests and WebSockets).
    """

    def __init__(
        self, width: int = 1000, height: int = 700, timeout_s: float = 30.0, niceness: int = 0
    ) -> None:
        try:
            from websockets.sync.client import connect
        except ImportError as err:
            raise DependencyMissingError(f"driving the browser needs websockets ({err})") from err
        self.timeout_s = timeout_s
        self.requests: list[str] = []
        self.console: list[str] = []
        self._profile = tempfile.mkdtemp(prefix="naoteleop-chromium-")
        self._proc = subprocess.Popen(
            [find_chromium(), *CHROMIUM_FLAGS, "--remote-debugging-port=0",
             f"--user-data-dir={self._profile}", f"--window-size={width},{height}", "about:blank"],
            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
            preexec_fn=(lambda: os.nice(niceness)) if niceness else None,
        )  # fmt: skip
        self._id = 0
        self._loaded = False
        try:
            port = self._devtools_port()
            page = self._page_socket(port)
            # No keepalive pings: a renderer busy with software WebGL on a loaded machine can leave
            # a ping unanswered for 20 s, and websockets would then close a working connection.
            self._ws = connect(page, max_size=None, open_timeout=timeout_s, ping_interval=None)
            self.call("Network.enable")
            self.call("Page.enable")
            self.call("Runtime.enable")
            self.call(
                "Target.setAutoAttach", {"autoAttach": True, "waitForDebuggerOnStart": True, "flatten": True}
            )
            self.call(
                "Emulation.setDeviceMetricsOverride",
                {"width": width, "height": height, "deviceScaleFactor": 1, "mobile": False},
            )
        except BaseException:
            self.close()
            raise

    def _devtools_port(self) -> int:
        marker = Path(self._profile) / "DevToolsActivePort"
        deadline = time.monotonic() + self.timeout_s
        while time.monotonic() < deadline:
            if self._proc.poll() is not None:
                raise BackendError(f"chromium exited with status {self._proc.returncode}")
            with contextlib.suppress(OSError, ValueError, IndexError):
                return int(marker.read_text().split()[0])
            time.sleep(0.05)
        raise BackendError("chromium did not open its DevTools port")

    def _page_socket(self, port: int) -> str:
        deadline = time.monotonic() + self.timeout_s
        while time.monotonic() < deadline:
            url = f"http://127.0.0.1:{port}/json/list"
            with contextlib.suppress(OSError, ValueError), urllib.request.urlopen(url, timeout=5) as reply:
                for target in json.loads(reply.read()):
                    if target.get("type") == "page":
                        return str(target["webSocketDebuggerUrl"])
            time.sleep(0.05)
        raise BackendError("chromium has no page to drive")

    def _send(self, method: str, params: dict[str, Any] | None = None, session: str | None = None) -> int:
        self._id += 1
        message: dict[str, Any] = {"id": self._id, "method": method, "params": params or {}}
        if session is not None:
            message["sessionId"] = session
        self._ws.send(json.dumps(message))
        return self._id

    def _event(self, message: dict[str, Any]) -> None:
        method = message.get("method")
        params = message.get("params", {})
        if method == "Page.loadEventFired":
            self._loaded = True
        elif method == "Target.attachedToTarget":  # a worker (viser's websocket lives in one)
            session = str(params["sessionId"])
            self._send("Network.enable", session=session)
            self._send("Runtime.runIfWaitingForDebugger", session=session)
        if method == "Network.requestWillBeSent":
            self.requests.append(str(params["request"]["url"]))
        elif method == "Network.webSocketCreated":
            self.requests.append(str(params["url"]))
        elif method == "Runtime.consoleAPICalled":
            self.console.append(" ".join(str(a.get("value", "")) for a in params.get("args", [])))

    def call(self, method: str, params: dict[str, Any] | None = None) -> dict[str, Any]:
        """Send one DevTools command and return its result (events seen meanwhile are logged)."""
        mine = self._send(method, params)
        deadline = time.monotonic() + self.timeout_s
        while True:
            left = deadline - time.monotonic()
            if left <= 0:
                raise BackendError(f"chromium: no answer to {method}")
            message = json.loads(self._ws.recv(timeout=left))
            if message.get("id") == mine and "sessionId" not in message:
                if "error" in message:
                    raise BackendError(f"chromium: {method}: {message['error']}")
                return dict(message.get("result", {}))
            self._event(message)

    def pump(self, seconds: float) -> None:
        """Let ``seconds`` pass while logging the page's events."""
        deadline = time.monotonic() + seconds
        while (left := deadline - time.monotonic()) > 0:
            try:
                self._event(json.loads(self._ws.recv(timeout=left)))
            except TimeoutError:
                break

    def open(self, url: str, settle_s: float = 1.0) -> None:
        """Navigate to ``url`` and wait for its load event, then ``settle_s`` more."""
        self._loaded = False
        self.call("Page.navigate", {"url": url})
        deadline = time.monotonic() + self.timeout_s
        while not self._loaded:
            if time.monotonic() > deadline:
                raise BackendError(f"chromium: {url} did not load")
            self.pump(0.1)
        self.pump(settle_s)

    def evaluate(self, expression: str) -> Any:
        result = self.call("Runtime.evaluate", {"expression": expression, "returnByValue": True})
        return result.get("result", {}).get("value")

    def screenshot(self, path: Path | str | None = None) -> bytes:
        """A PNG of the page (written to ``path`` if given).

        A page that draws only on change (viser when nothing moves) makes no new frame, and
        Chromium would wait long for one: a one-pixel change of the page's outline asks for it."""
        self.call(
            "Runtime.evaluate",
            {
                "expression": "(() => { const s = document.documentElement.style;"
                " s.outline = s.outline ? '' : '1px solid transparent';"
                " return new Promise(r => requestAnimationFrame(() => r(true))); })()",
                "awaitPromise": True,
            },
        )
        png = base64.b64decode(self.call("Page.captureScreenshot", {"format": "png"})["data"])
        if path is not None:
            Path(path).write_bytes(png)
        return png

    def press(self, key: str) -> None:
        """Press and release a key ("Home", "End", "ArrowRight", ...) in the focused element."""
        codes = {"Home": 36, "End": 35, "ArrowLeft": 37, "ArrowRight": 39, "PageUp": 33, "PageDown": 34}
        base = {"key": key, "code": key, "windowsVirtualKeyCode": codes.get(key, 0)}
        self.call("Input.dispatchKeyEvent", {"type": "keyDown", **base})
        self.call("Input.dispatchKeyEvent", {"type": "keyUp", **base})

    def dismiss_notifications(self) -> None:
        """Close the page's notifications (viser tells of software WebGL)."""
        self.evaluate("document.querySelectorAll('[class*=\"Notification\"] button').forEach(b => b.click())")

    def close(self) -> None:
        ws = getattr(self, "_ws", None)
        if ws is not None:
            with contextlib.suppress(Exception):
                ws.close()
        if self._proc.poll() is None:
            self._proc.terminate()
            try:
                self._proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                self._proc.kill()
                self._proc.wait(timeout=10)
        shutil.rmtree(self._profile, ignore_errors=True)

    def __enter__(self) -> Browser:
        return self

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        self.close()
