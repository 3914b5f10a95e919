"""The README's picture of the browser view, taken from the real thing.

Runs ``naoteleop run --source synthetic:both-arms --backend mujoco --view PORT --realtime`` (the
README's command, on a free port), opens the page in headless Chromium (software WebGL), closes
viser's "software WebGL" notice, waits until the arms are up sideways (run time ``--at``) and
writes ``docs/view.png``.

    .venv/bin/python bench/view_screenshot.py [--at 2.2] [--out docs/view.png]
"""

from __future__ import annotations

import argparse
import re
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

from naoteleop.view.browser import Browser

REPO = Path(__file__).resolve().parents[1]
URL = re.compile(r"view: (http://127\.0\.0\.1:\d+)")


def main() -> None:
    parser = argparse.ArgumentParser(description=(__doc__ or "").splitlines()[0])
    parser.add_argument("--at", type=float, default=2.2, help="run time of the picture [s] (default 2.2)")
    parser.add_argument("--out", type=Path, default=REPO / "docs" / "view.png")
    parser.add_argument("--size", default="1100x650", help="window size WxH (default 1100x650)")
    args = parser.parse_args()
    width, height = (int(v) for v in args.size.split("x"))
    out_dir = REPO / "out" / "view-screenshot"
    command = [
        sys.executable, "-m", "naoteleop.cli", "run", "--source", "synthetic:both-arms",
        "--backend", "mujoco", "--view", "127.0.0.1:0", "--realtime", "--quiet", "--out", str(out_dir),
    ]  # fmt: skip
    with Browser(width, height, timeout_s=120) as browser:
        run = subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
        found = threading.Event()
        urls: list[str] = []

        def read() -> None:
            assert run.stdout is not None
            for line in run.stdout:
                match = URL.search(line)
                if match and not urls:
                    urls.append(match.group(1))
                    found.set()

        threading.Thread(target=read, daemon=True).start()
        try:
            if not found.wait(120):
                raise SystemExit("naoteleop run did not serve its view")
            browser.open(urls[0] + "/", settle_s=0.5)
            deadline = time.monotonic() + 120
            while time.monotonic() < deadline:
                text = str(browser.evaluate("document.body.innerText") or "")
                match = re.search(r"run time\s+([0-9.]+) s", text)
                if match and float(match.group(1)) >= args.at:
                    break
                browser.dismiss_notifications()
                browser.pump(0.05)
            browser.dismiss_notifications()
            args.out.parent.mkdir(parents=True, exist_ok=True)
            browser.screenshot(args.out)
            outside = [
                u for u in browser.requests if not u.startswith((urls[0], "ws://127.0.0.1", "data:", "blob:"))
            ]
            print(f"wrote {args.out}; requests outside the view's server: {outside or 'none'}")
        finally:
            if run.poll() is None:
                run.send_signal(signal.SIGINT)
            run.wait(timeout=120)


if __name__ == "__main__":
    main()
