"""Peak memory of a teleoperation session against its length (issue 14: bounded memory).

Each session runs in its own process: :func:`naoteleop.controller.run` on the kinematic NAO
(simulated time, faster than real time) driven by the synthetic ``left-leg-raise`` motion looped
for 1, 10 and 60 simulated minutes (the balance shifts, lifts and lands a foot every 8 s), the
run log streamed to a temporary folder, then the metrics and the report page with its plots,
as ``naoteleop run`` does. The figure is the process's peak resident set size (``getrusage``
``ru_maxrss``); the goal is the 60-minute session within 10 % of the 1-minute one.

    .venv/bin/python bench/memory_bench.py [--minutes 1 10 60] [--write]
"""

from __future__ import annotations

import argparse
import dataclasses
import datetime
import json
import platform
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from naoteleop.nao import FloatArray
from naoteleop.skeleton import Motion, SkeletonFrame

REPO = Path(__file__).resolve().parents[1]
RESULTS = REPO / "bench" / "results"
GOAL_RATIO = 1.10


class LoopedMotion(Motion):
    """A motion played over and over for ``minutes``: a :class:`Motion` whose frames are made on
    demand from the base clip, so that the input takes no memory that grows with the session
    beyond its (N,) times (8 bytes a frame)."""

    def __init__(self, base: Motion, minutes: float, times: FloatArray | None = None) -> None:
        period = float(base.times[-1] - base.times[0]) + 1.0 / base.fps
        if times is None:
            count = int(minutes * 60.0 / period * len(base))
            laps, index = np.divmod(np.arange(count), len(base))
            times = base.times[index] - base.times[0] + laps * period
        for name, value in (
            ("joint_names", base.joint_names), ("positions", base.positions), ("times", times),
            ("valid", base.valid), ("fps", base.fps), ("source", f"{base.source} looped {minutes:g} min"),
            ("meta", dict(base.meta)), ("base", base), ("period", period), ("minutes", minutes),
        ):  # fmt: skip
            object.__setattr__(self, name, value)

    def frame(self, i: int) -> SkeletonFrame:
        n = len(self.times)
        if not -n <= i < n:
            raise IndexError(f"frame {i} out of range 0..{n - 1}")
        base: Motion = self.base  # type: ignore[attr-defined]
        i %= n
        return dataclasses.replace(base.frame(i % len(base)), time=float(self.times[i]))

    def __getitem__(self, key: slice) -> Motion:
        start, stop, step = key.indices(len(self.times))
        base: Motion = self.base  # type: ignore[attr-defined]
        if step == 1 and start % len(base) == 0 and stop == len(self.times):  # the run's motion[skipped:]
            return LoopedMotion(base, self.minutes, self.times[start:])  # type: ignore[attr-defined]
        if step == 1 and stop <= len(base):  # continuous_start's first second
            return base[start:stop]
        raise ValueError(f"LoopedMotion[{key}]: not supported by the bench")


def _peak_rss_mb() -> float:
    """The process's peak resident set size so far [MB] (``ru_maxrss`` is in KiB on Linux)."""
    return round(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024, 1)


def child(minutes: float) -> dict[str, Any]:
    from naoteleop import controller, report, sources
    from naoteleop.robots.kinematic import KinematicRobot

    motion = LoopedMotion(sources.synthetic("left-leg-raise"), minutes)
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory() as tmp:
        options = controller.RunOptions(log_dir=Path(tmp) / "timeseries", tail_s=0.0)
        start_mb = _peak_rss_mb()
        log = controller.run(motion, KinematicRobot(), controller.ControllerConfig(), options)
        run_mb = _peak_rss_mb()
        log.metrics = controller.run_metrics(log)
        report.write_report(log, Path(tmp) / "report")
        stream_mb = sum(f.stat().st_size for f in (Path(tmp) / "timeseries").iterdir()) / 1e6
    wall = time.perf_counter() - t0
    return {
        "minutes": minutes,
        "ticks": log.metrics["frames"],
        "rows_in_memory": len(log.times),
        "stride": log.stride,
        "stream_mb": round(stream_mb, 1),
        "peak_rss_at_start_mb": start_mb,
        "peak_rss_after_run_mb": run_mb,
        "peak_rss_mb": _peak_rss_mb(),
        "wall_s": round(wall, 1),
        "fell": log.metrics.get("fell"),
        "limit_violations": log.metrics.get("limit_violations"),
    }


def measure(minutes: list[float]) -> dict[str, Any]:
    runs = []
    for m in minutes:
        print(f"[memory_bench] session of {m:g} simulated minutes", file=sys.stderr, flush=True)
        out = subprocess.run(
            [sys.executable, __file__, "--child", str(m)],
            capture_output=True,
            text=True,
            check=True,
            cwd=REPO,
        )
        runs.append(json.loads(out.stdout.strip().splitlines()[-1]))
        print(f"[memory_bench] {json.dumps(runs[-1])}", file=sys.stderr, flush=True)
    first, last = runs[0], runs[-1]
    return {
        "machine": {
            "python": platform.python_version(),
            "platform": platform.platform(),
            "processor": platform.processor() or platform.machine(),
        },
        "date": datetime.datetime.now(datetime.UTC).strftime("%Y-%m-%d %H:%M UTC"),
        "runs": runs,
        "ratio_last_over_first": round(last["peak_rss_mb"] / first["peak_rss_mb"], 3),
        "goal": f"peak RSS of the {last['minutes']:g}-minute session within {GOAL_RATIO - 1:.0%} "
        f"of the {first['minutes']:g}-minute one",
    }


def markdown(result: dict[str, Any]) -> str:
    lines = [
        "| simulated session [min] | ticks | rows kept in memory | stream on disk [MB] | peak RSS [MB] "
        "| wall [s] |",
        "|---:|---:|---:|---:|---:|---:|",
    ]
    for r in result["runs"]:
        lines.append(
            f"| {r['minutes']:g} | {r['ticks']} | {r['rows_in_memory']} | {r['stream_mb']} | "
            f"{r['peak_rss_mb']} | {r['wall_s']} |"
        )
    lines.append("")
    lines.append(
        f"Peak RSS ratio, longest / shortest session: {result['ratio_last_over_first']} "
        f"(goal <= {GOAL_RATIO}). Kinematic NAO, synthetic left-leg-raise looped, report included; "
        f"{result['machine']['processor']}, Python {result['machine']['python']}, {result['date']}."
    )
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=(__doc__ or "").splitlines()[0])
    parser.add_argument("--minutes", type=float, nargs="+", default=[1.0, 10.0, 60.0])
    parser.add_argument("--write", action="store_true", help="write bench/results/memory.{json,md}")
    parser.add_argument("--child", type=float, help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.child is not None:
        print(json.dumps(child(args.child)))
        return 0
    result = measure(args.minutes)
    print(markdown(result))
    if args.write:
        RESULTS.mkdir(parents=True, exist_ok=True)
        (RESULTS / "memory.json").write_text(json.dumps(result, indent=2) + "\n")
        (RESULTS / "memory.md").write_text(markdown(result))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
