"""The README's picture of the browser view, taken from the real thing in headless Chromium.

Runs the README's motion (``naoteleop run --source synthetic:both-arms --backend mujoco``), then
``naoteleop view`` of that run at ``--at`` seconds (both arms up sideways): the same page the live
``--view`` serves (the same drawing, MuJoCo's geoms included) with the player's slider, so the
picture shows the moment asked for however slow the machine's software WebGL is. Closes viser's
"software WebGL" notice and writes ``docs/view.png``; prints any request that left the view's own
server (none expected).

    .venv/bin/python bench/view_screenshot.py [--at 2.4] [--out docs/view.png]
"""

from __future__ import annotations

import argparse
import re
import subprocess
import sys
import threading
import time
from pathlib import Path

from naoteleop.view.browser import Browser

REPO = Path(__file__).resolve().parents[1]
URL = re.compile(r"view: (http://127\.0\.0\.1:\d+)")
NAOTELEOP = [sys.executable, "-m", "naoteleop.cli"]


def main() -> None:
    parser = argparse.ArgumentParser(description=(__doc__ or "").splitlines()[0])
    parser.add_argument("--at", type=float, default=2.4, help="run time of the picture [s] (default 2.4)")
    parser.add_argument("--out", type=Path, default=REPO / "docs" / "view.png")
    parser.add_argument("--size", default="1100x650", help="window size WxH (default 1100x650)")
    args = parser.parse_args()
    width, height = (int(v) for v in args.size.split("x"))
    run_dir = REPO / "out" / "view-screenshot"
    subprocess.run(
        [*NAOTELEOP, "run", "--source", "synthetic:both-arms", "--backend", "mujoco", "--quiet",
         "--out", str(run_dir)],
        check=True, stdout=subprocess.DEVNULL,
    )  # fmt: skip
    player = subprocess.Popen(
        [*NAOTELEOP, "view", str(run_dir), "--serve", "127.0.0.1:0", "--start", str(args.at)],
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
    )  # fmt: skip
    urls: list[str] = []
    found = threading.Event()

    def read() -> None:
        assert player.stdout is not None
        for line in player.stdout:
            match = URL.search(line)
            if match and not urls:
                urls.append(match.group(1))
                found.set()

    threading.Thread(target=read, daemon=True).start()
    try:
        if not found.wait(120):
            raise SystemExit("naoteleop view did not serve")
        with Browser(width, height, timeout_s=120) as browser:
            browser.open(urls[0] + "/", settle_s=0.5)
            deadline = time.monotonic() + 120
            while "run time" not in str(browser.evaluate("document.body.innerText") or ""):
                if time.monotonic() > deadline:
                    raise SystemExit("the page never showed the run")
                browser.pump(0.2)
            browser.pump(1.0)
            browser.dismiss_notifications()
            browser.pump(1.0)
            args.out.parent.mkdir(parents=True, exist_ok=True)
            browser.screenshot(args.out)
            ws = urls[0].replace("http://", "ws://")
            outside = [u for u in browser.requests if not u.startswith((urls[0], ws, "data:", "blob:"))]
        print(f"wrote {args.out}; requests outside the view's server: {outside or 'none'}")
    finally:
        player.terminate()
        player.wait(timeout=30)


if __name__ == "__main__":
    main()
