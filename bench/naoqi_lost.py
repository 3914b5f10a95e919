"""How fast a teleoperation run ends when its NAOqi robot goes away or hangs, and what a slow link
costs: `naoteleop run --backend naoqi` (its own process) against a virtual NAO (this process).

* closed: the server stops (the robot's connection closes) in the middle of the run;
* hung: every reply is then delayed by a minute (the robot hangs);
  the figure is the time from the failure to the run's exit (status 2, one error line);
* slow: replies delayed by 50 and 100 ms from the start, the run with and without the controller's
  lead (the measured latency): the right arm's tracking error.

Usage: .venv/bin/python bench/naoqi_lost.py [--repeat 3] [--write]
Goal: exit within 3 s of a closed or hung connection.
"""

from __future__ import annotations

import argparse
import json
import platform
import statistics
import subprocess
import sys
import tempfile
import time
from datetime import UTC, datetime
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
RESULTS = ROOT / "bench" / "results"
sys.path.insert(0, str(ROOT))

from naoteleop import controller, sources  # noqa: E402
from naoteleop.robots.naoqi import NaoqiRobot  # noqa: E402
from naoteleop.robots.virtual_nao import VirtualNao  # noqa: E402


def exit_time(failure: str) -> tuple[float, int, int]:
    """(seconds from the failure to the exit, exit status, error lines on stderr)."""
    with tempfile.TemporaryDirectory() as out:
        virtual = VirtualNao().start()
        try:
            proc = subprocess.Popen(
                [sys.executable, "-m", "naoteleop.cli", "run", "--source", "synthetic:right-arm-raise",
                 "--backend", "naoqi", "--url", virtual.url, "--out", out, "--quiet"],
                stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=ROOT,
            )  # fmt: skip
            while len(virtual.calls_to("setAngles")) < 100:
                if proc.poll() is not None:
                    raise RuntimeError(f"the run ended early: {proc.stderr.read() if proc.stderr else ''}")
                time.sleep(0.05)
            t0 = time.monotonic()
            if failure == "closed":
                virtual.stop()
            else:
                virtual.reply_delay_s = 60.0
            _, stderr = proc.communicate(timeout=60)
            elapsed = time.monotonic() - t0
        finally:
            virtual.stop()
    lines = [x for x in stderr.splitlines() if x.strip() and not x.startswith(("[", "slow link"))]
    return elapsed, proc.returncode, len(lines)


def slow_error(delay_s: float, lead: bool) -> float:
    """RArm tracking RMS error [m] of right-arm-raise with every reply ``delay_s`` late."""
    saved = controller.MAX_LEAD_S
    controller.MAX_LEAD_S = saved if lead else 0.0
    try:
        with VirtualNao() as virtual:
            robot = NaoqiRobot(url=virtual.url)
            virtual.reply_delay_s = delay_s
            log = controller.run(
                sources.synthetic("right-arm-raise"),
                robot,
                controller.ControllerConfig(velocity_fraction=0.3),
            )
        return float(controller.run_metrics(log)["chains"]["RArm"]["rms_error_m"])
    finally:
        controller.MAX_LEAD_S = saved


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--write", action="store_true", help="write bench/results/naoqi_lost.{json,md}")
    args = parser.parse_args()
    exits = {f: [exit_time(f) for _ in range(args.repeat)] for f in ("closed", "hung")}
    slow = {
        f"{d:g}": {"lead": slow_error(d, True), "no_lead": slow_error(d, False)} for d in (0.0, 0.05, 0.1)
    }
    rows = [
        "| lost robot | exit after the failure [s], median (max) | status | error lines |",
        "|---|---|---|---|",
    ]
    for failure, runs in exits.items():
        times = [r[0] for r in runs]
        rows.append(
            f"| {failure} | {statistics.median(times):.2f} ({max(times):.2f}) | "
            f"{sorted({r[1] for r in runs})} | {sorted({r[2] for r in runs})} |"
        )
    rows += [
        "",
        "| reply delay [ms] | RArm RMS error, planned with the latency [mm] | without [mm] |",
        "|---|---|---|",
    ]
    for delay, e in slow.items():
        rows.append(f"| {1e3 * float(delay):.0f} | {1e3 * e['lead']:.1f} | {1e3 * e['no_lead']:.1f} |")
    md = "\n".join(rows) + "\n"
    print(md)
    if args.write:
        RESULTS.mkdir(parents=True, exist_ok=True)
        meta = {
            "date": datetime.now(UTC).isoformat(timespec="seconds"),
            "machine": f"{platform.machine()}, {platform.python_version()}, 2 shared cores",
            "repeat": args.repeat,
        }
        data = {"meta": meta, "exits": exits, "slow_rms_error_m": slow}
        (RESULTS / "naoqi_lost.json").write_text(json.dumps(data, indent=1) + "\n")
        (RESULTS / "naoqi_lost.md").write_text(md)


if __name__ == "__main__":
    main()
