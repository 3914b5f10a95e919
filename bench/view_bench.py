"""What the browser view costs the control loop: the median tick with and without ``--view``.

Each configuration runs :func:`naoteleop.controller.run` on the kinematic NAO with
``synthetic:both-arms`` in real time (as ``naoteleop run --realtime``: the tick thread sleeps
between ticks, and the view's thread draws meanwhile), and reads ``RunLog.tick_us`` (the tick's
compute: retarget + observe + tick, the on_tick hook not included) and the period between ticks
on the wall clock (the hook included):

* ``plain``: no hook at all;
* ``recorder``: the view.npz recorder every CLI run has (a snapshot every 1/30 s of run time);
* ``view``: recorder + the live view (a snapshot every 1/30 s of wall time offered to the view's
  own process, which draws it and serves it with viser), no browser;
* ``view+browser``: the same with headless Chromium showing the page, at nice + 10 like the view
  (it competes for the same CPUs here; a browser on the operator's own machine costs the robot's
  machine nothing).

Blocks alternate (plain, recorder, view, view+browser, plain, ...) over ``--rounds`` rounds: these
shared cores have slow phases. The ratio is the configuration's median tick over plain's; goal:
within 10 %.

    .venv/bin/python bench/view_bench.py [--rounds 3] [--write]
"""

from __future__ import annotations

import argparse
import os
import time
from collections.abc import Mapping
from typing import Any

import figures  # bench/figures.py: --write
import numpy as np

from naoteleop import controller, sources
from naoteleop.robots.kinematic import KinematicRobot
from naoteleop.view.capture import Recorder, chained

CONFIGS: tuple[str, ...] = ("plain", "recorder", "view", "view+browser")
GOAL_RATIO = 1.10


def one_run(config: str, motion: Any) -> dict[str, Any]:
    """One real-time run in ``config``; the tick compute and the wall periods between ticks [us]."""
    from naoteleop.view.browser import Browser
    from naoteleop.view.server import LiveView

    robot = KinematicRobot()
    live = LiveView("127.0.0.1", 0, label=f"view_bench {config}") if config.startswith("view") else None
    browser = None
    stamps: list[int] = []

    def stamp(_event: Any) -> None:
        stamps.append(time.perf_counter_ns())

    try:
        if live is not None:
            live.attach(robot)
        if config == "view+browser" and live is not None:
            browser = Browser(800, 600, timeout_s=120, niceness=10)
            browser.open(live.url + "/", settle_s=0.5)
        recorder = Recorder(robot) if config != "plain" else None
        hook = chained(stamp, recorder, live)
        options = controller.RunOptions(realtime=True, on_tick=hook)
        log = controller.run(motion, robot, controller.ControllerConfig(), options)
    finally:
        if browser is not None:
            browser.close()
        if live is not None:
            live.close()
    periods = np.diff(np.array(stamps)) / 1e3
    out = {
        "tick_us": [float(v) for v in log.tick_us],
        "period_us": [float(v) for v in periods],
    }
    if live is not None:
        out["frames_drawn"] = live.frames_drawn
        out["snapshots"] = live.snapshots_taken
        out["snapshots_dropped"] = live.snapshots_dropped
        out["view_errors"] = live.errors
    return out


def measure(rounds: int) -> dict[str, Any]:
    motion = sources.synthetic("both-arms")
    runs: dict[str, list[dict[str, Any]]] = {c: [] for c in CONFIGS}
    load = [round(v, 2) for v in os.getloadavg()]
    result: dict[str, Any] = {"motion": "synthetic:both-arms", "rounds": rounds, "load_start": load}
    for r in range(rounds):
        for config in CONFIGS:
            print(f"round {r + 1}/{rounds}: {config}", flush=True)
            runs[config].append(one_run(config, motion))
    result["load_end"] = [round(v, 2) for v in os.getloadavg()]
    summary = {}
    for config, blocks in runs.items():
        ticks = np.concatenate([b["tick_us"] for b in blocks])
        periods = np.concatenate([b["period_us"] for b in blocks])
        entry = {
            "ticks": len(ticks),
            "median_tick_us": float(np.median(ticks)),
            "p95_tick_us": float(np.percentile(ticks, 95)),
            "block_median_tick_us": [float(np.median(b["tick_us"])) for b in blocks],
            "median_period_us": float(np.median(periods)),
            "p99_period_us": float(np.percentile(periods, 99)),
        }
        if config.startswith("view"):
            seconds = sum(len(b["tick_us"]) for b in blocks) / 100.0
            entry["frames_drawn_per_s"] = sum(b["frames_drawn"] for b in blocks) / seconds
            entry["view_errors"] = sorted({e for b in blocks for e in b["view_errors"]})
        summary[config] = entry
    plain = summary["plain"]["median_tick_us"]
    for entry in summary.values():
        entry["ratio_to_plain"] = entry["median_tick_us"] / plain
    result["configs"] = summary
    return result


def markdown(result: Mapping[str, Any]) -> str:
    lines = [
        f"Tick cost of the browser view ({result['motion']}, kinematic NAO, real time, "
        f"{result['rounds']} alternating rounds; load {result['load_start'][0]:.1f} -> "
        f"{result['load_end'][0]:.1f}):",
        "",
        "| configuration | ticks | median tick [us] | p95 tick [us] | ratio to plain | median period [ms] "
        "| p99 period [ms] | frames drawn [1/s] |",
        "|---|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for name, e in result["configs"].items():
        frames = f"{e['frames_drawn_per_s']:.0f}" if "frames_drawn_per_s" in e else "-"
        lines.append(
            f"| {name} | {e['ticks']} | {e['median_tick_us']:.0f} | {e['p95_tick_us']:.0f} | "
            f"{e['ratio_to_plain']:.2f} | {e['median_period_us'] / 1e3:.2f} | {e['p99_period_us'] / 1e3:.2f} "
            f"| {frames} |"
        )
    configs = result["configs"]
    view = configs["view"]["ratio_to_plain"]
    verdict = "within" if view <= GOAL_RATIO else "NOT within"
    lines += [
        "",
        f"`--view` (the view's process serving, no browser): median tick {view:.2f} x plain, {verdict} the "
        f"goal of {100 * (GOAL_RATIO - 1):.0f} %; with headless Chromium on the same cores "
        f"{configs['view+browser']['ratio_to_plain']:.2f} x. The tick's compute excludes the hook, so "
        f"recorder/plain ({configs['recorder']['ratio_to_plain']:.2f}) shows this machine's run-to-run "
        "noise. The period is the wall time between two ticks (10 ms at 100 Hz); frames drawn counts "
        "the scene updates the view sent to viser.",
    ]
    return "\n".join(lines) + "\n"


def main() -> None:
    parser = argparse.ArgumentParser(description=(__doc__ or "").splitlines()[0])
    parser.add_argument("--rounds", type=int, default=3, help="alternating rounds (default 3)")
    parser.add_argument("--write", action="store_true", help="also write bench/results/view.{json,md}")
    args = parser.parse_args()
    if args.rounds < 1:
        parser.error("--rounds must be >= 1")
    started = figures.now()
    result = measure(args.rounds)
    text = markdown(result)
    print(text)
    if args.write:
        figures.write("view", result, text, started=started)


if __name__ == "__main__":
    main()
