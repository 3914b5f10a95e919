"""Peak memory of a teleoperation session against its length (issue 14: bounded memory).

Each session runs in its own process, as ``naoteleop run --backend kinematic`` runs it
(:func:`naoteleop.cli.runs.teleoperate`: the kinematic NAO in simulated time, faster than real
time; the run log streamed to OUT/timeseries, the view's recording to view.npz, the metrics and
the report page with its plots), driven by the synthetic ``left-leg-raise`` motion looped (the
balance shifts, lifts and lands a foot every 8 s; frames made on demand, so the input takes 8
bytes a frame). The figures are the process's peak resident set size
(``getrusage`` ``ru_maxrss``) before the run, after the run and after the report; the goal is the
60-minute session within 10 % of the 1-minute one. ``--write`` leaves
bench/results/memory.{json,md} and memory.png (peak RSS against session length).

    .venv/bin/python bench/memory_bench.py [--minutes 1 10 60] [--write]
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

import figures

from naoteleop.nao import FloatArray
from naoteleop.skeleton import Motion, SkeletonFrame

REPO = figures.ROOT
RESULTS = figures.RESULTS
GOAL_RATIO = 1.10


class _Cycled:
    """Rows of a (n, ...) array repeated: ``cycled[i]`` is ``rows[i % n]`` (what the view's
    snapshot reads of a motion's ``positions`` and ``valid``), no copy."""

    def __init__(self, rows: np.ndarray, count: int) -> None:
        self.rows, self.shape = rows, (count, *rows.shape[1:])

    def __len__(self) -> int:
        return self.shape[0]

    def __getitem__(self, i: int) -> np.ndarray:
        return np.asarray(self.rows[int(i) % len(self.rows)])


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
            ("joint_names", base.joint_names), ("positions", _Cycled(base.positions, len(times))),
            ("times", times), ("valid", _Cycled(base.valid, len(times))), ("fps", base.fps),
            ("source", f"{base.source} looped {minutes:g} min"), ("meta", dict(base.meta)),
            ("base", base), ("period", period), ("minutes", minutes),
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
    """One session in this process, as ``naoteleop run synthetic:left-leg-raise --backend
    kinematic`` runs it (:func:`naoteleop.cli.runs.teleoperate`: the run with the view's
    recording, the run log streamed to OUT/timeseries, the report page, view.npz)."""
    from naoteleop import controller, sources
    from naoteleop.cli.parser import build_parser
    from naoteleop.cli.runs import teleoperate

    motion = LoopedMotion(sources.synthetic("left-leg-raise"), minutes)
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "run"
        argv = [
            "run",
            "--source",
            "synthetic:left-leg-raise",
            "--backend",
            "kinematic",
            "--out",
            str(out),
            "--quiet",
        ]
        args = build_parser().parse_args(argv)
        run_mb: list[float] = []
        metrics = controller.run_metrics

        def metrics_after_the_run(log: Any) -> dict[str, Any]:  # teleoperate calls it right after the run
            run_mb.append(_peak_rss_mb())
            return metrics(log)

        controller.run_metrics = metrics_after_the_run
        start_mb = _peak_rss_mb()
        log = teleoperate(motion, args, out, "left-leg-raise")
        stream_mb = sum(f.stat().st_size for f in (out / "timeseries").iterdir()) / 1e6
        view_mb = (out / "view.npz").stat().st_size / 1e6
    wall = time.perf_counter() - t0
    return {
        "minutes": minutes,
        "ticks": log.metrics["frames"],
        "rows_in_memory": len(log.times),
        "stride": log.stride,
        "stream_mb": round(stream_mb, 1),
        "view_npz_mb": round(view_mb, 1),
        "peak_rss_at_start_mb": start_mb,
        "peak_rss_after_run_mb": run_mb[0],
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
        "runs": runs,
        "ratio_last_over_first": round(last["peak_rss_mb"] / first["peak_rss_mb"], 3),
        "ratio_max_over_first": round(max(r["peak_rss_mb"] for r in runs) / first["peak_rss_mb"], 3),
        "bytes_per_tick_last_over_first": round(
            (last["peak_rss_mb"] - first["peak_rss_mb"]) * 1024**2 / max(last["ticks"] - first["ticks"], 1), 1
        ),
        "goal": f"peak RSS of the {last['minutes']:g}-minute session within {GOAL_RATIO - 1:.0%} "
        f"of the {first['minutes']:g}-minute one",
    }


def markdown(result: dict[str, Any]) -> str:
    header = [
        "simulated session [min]", "ticks", "rows kept in memory", "stream on disk [MB]", "view.npz [MB]",
        "peak RSS before the run [MB]", "after the run [MB]", "after the report (peak) [MB]", "wall [s]",
    ]  # fmt: skip
    rows = [
        [f"{r['minutes']:g}", r["ticks"], r["rows_in_memory"], r["stream_mb"], r["view_npz_mb"],
         r["peak_rss_at_start_mb"], r["peak_rss_after_run_mb"], r["peak_rss_mb"], r["wall_s"]]
        for r in result["runs"]
    ]  # fmt: skip
    first, last = result["runs"][0], result["runs"][-1]
    met = "met" if result["ratio_last_over_first"] <= GOAL_RATIO else "NOT met"
    return (
        figures.table(header, rows) + f"\n\nPeak RSS, {last['minutes']:g} min / {first['minutes']:g} min: "
        f"{result['ratio_last_over_first']} (goal <= {GOAL_RATIO}: {met}; largest of all / "
        f"{first['minutes']:g} min: {result['ratio_max_over_first']}), "
        f"{result['bytes_per_tick_last_over_first']} bytes a tick. Kinematic NAO at 100 Hz, synthetic "
        "left-leg-raise looped, run as `naoteleop run` does (run log streamed to OUT/timeseries, the "
        "view's recording to view.npz, metrics and report page included)."
    )


def plot(result: dict[str, Any], path: Path) -> None:
    """Peak RSS before the run, after it and after the report against the session length."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    runs = result["runs"]
    minutes = [r["minutes"] for r in runs]
    fig, ax = plt.subplots(figsize=(7, 4))
    for key, label, style in (
        ("peak_rss_mb", "peak (report included)", "o-"),
        ("peak_rss_after_run_mb", "after the run", "s--"),
        ("peak_rss_at_start_mb", "before the run (imports)", "^:"),
    ):
        ax.plot(minutes, [r[key] for r in runs], style, label=label)
    first = runs[0]["peak_rss_mb"]
    ax.axhspan(
        first, first * GOAL_RATIO, color="tab:green", alpha=0.12, lw=0, label="goal: within 10 % of 1 min"
    )
    ax.set_xscale("log")
    ax.set_xticks(minutes, [f"{m:g}" for m in minutes])
    ax.set_xlabel("simulated session [min] (100 ticks a second)")
    ax.set_ylabel("peak resident memory [MB]")
    ax.set_ylim(bottom=0.0)
    ax.set_title("Memory against session length (bench/memory_bench.py)")
    ax.grid(True, alpha=0.3)
    ax.legend(loc="lower right", fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=(__doc__ or "").splitlines()[0])
    parser.add_argument("--minutes", type=float, nargs="+", default=[1.0, 10.0, 60.0])
    parser.add_argument("--write", action="store_true", help="write bench/results/memory.{json,md,png}")
    parser.add_argument("--child", type=float, help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.child is not None:
        print(json.dumps(child(args.child)))
        return 0
    started = figures.now()
    result = measure(args.minutes)
    md = markdown(result)
    print(md)
    if args.write:
        figures.write("memory", result, md, started=started)
        plot(result, RESULTS / "memory.png")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
