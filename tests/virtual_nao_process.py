"""`naoteleop virtual-nao` as a subprocess on a free loopback port, for the tests that drive it as a
user would (a NAOqi client in another process)."""

from __future__ import annotations

import json
import os
import queue
import signal
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@contextmanager
def virtual_nao_process(tmp_path: Path, *options: str) -> Iterator[tuple[str, Path]]:
    """Yields (url, call log path); the call log is written when the context ends (SIGTERM)."""
    url = f"tcp://127.0.0.1:{free_port()}"
    log = tmp_path / "calls.jsonl"
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    proc = subprocess.Popen(
        [sys.executable, "-m", "naoteleop.cli", "virtual-nao", "--listen", url, "--call-log", str(log),
         *options],
        stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True, cwd=ROOT, env=env,
    )  # fmt: skip
    lines: queue.Queue[str | None] = queue.Queue()

    def pump() -> None:  # a thread: select() on a buffered pipe misses lines already read ahead
        assert proc.stdout is not None
        for text in proc.stdout:
            lines.put(text)
        lines.put(None)

    reader = threading.Thread(target=pump, daemon=True)
    reader.start()
    try:
        deadline = time.monotonic() + 60.0
        while True:  # libqi may log to stdout too
            try:
                line = lines.get(timeout=max(0.0, deadline - time.monotonic()))
            except queue.Empty:
                raise AssertionError("the virtual NAO did not announce itself") from None
            assert line is not None, "the virtual NAO exited"
            if url in line:
                break
        yield url, log
        proc.send_signal(signal.SIGTERM)
        proc.wait(timeout=30)
        reader.join(timeout=10)
        rest = "".join(text for text in iter(lines.get_nowait, None))
        assert proc.returncode == 0 and "stopped" in rest, rest
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()


def read_calls(log: Path) -> list[dict[str, Any]]:
    return [json.loads(line) for line in log.read_text().splitlines() if line.strip()]
