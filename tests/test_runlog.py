"""The run log in bounded memory: the stream on disk holds every tick, the decimated copy every
stride-th one, and the running statistics equal those of the whole arrays."""

from __future__ import annotations

import gc
import tracemalloc
from pathlib import Path

import numpy as np
import pytest

from naoteleop import controller, report, safety, sources
from naoteleop.robots.kinematic import KinematicRobot
from naoteleop.runlog import LogHistogram, RunLog, RunLogWriter, summarise
from naoteleop.skeleton import Motion

NAMES = ("LKneePitch", "RKneePitch", "LShoulderPitch")
CHAINS = ("LArm", "RArm")


def _rows(n: int, rng: np.random.Generator) -> list[dict]:
    rows = []
    for k in range(n):
        rows.append(
            {
                "t": k * 0.01,
                "commanded": rng.normal(size=3),
                "measured": rng.normal(size=3),
                "support": ("double", "left", "right")[int(rng.integers(3))],
                "com_xy": rng.normal(size=2),
                "polygon": rng.normal(size=(int(rng.integers(0, 9)), 2)),
                "com_margin_m": float(rng.normal()),
                "torso_tilt_deg": float(rng.normal()) if k % 5 else float("nan"),
                "tick_us": float(rng.uniform(100, 200)),
                "targets": {c: rng.normal(size=3) if k % 3 else np.full(3, np.nan) for c in CHAINS},
                "reached": {c: rng.normal(size=3) for c in CHAINS},
            }
        )
    return rows


def _whole(rows: list[dict]) -> RunLog:
    return RunLog(
        times=np.array([r["t"] for r in rows]),
        joint_names=NAMES,
        commanded=np.array([r["commanded"] for r in rows]),
        measured=np.array([r["measured"] for r in rows]),
        targets={c: np.array([r["targets"][c] for r in rows]) for c in CHAINS},
        reached={c: np.array([r["reached"][c] for r in rows]) for c in CHAINS},
        support=tuple(r["support"] for r in rows),
        com_xy=np.array([r["com_xy"] for r in rows]),
        polygons=[r["polygon"] for r in rows],
        com_margin_m=np.array([r["com_margin_m"] for r in rows]),
        torso_tilt_deg=np.array([r["torso_tilt_deg"] for r in rows]),
        tick_us=np.array([r["tick_us"] for r in rows]),
    )


@pytest.mark.parametrize(("n", "max_rows", "chunk"), [(200, 16, 7), (50, 64, 1024), (1000, 8, 1)])
def test_stream_decimation_and_statistics(tmp_path: Path, n: int, max_rows: int, chunk: int) -> None:
    rows = _rows(n, np.random.default_rng(n))
    writer = RunLogWriter(NAMES, CHAINS, tmp_path / "stream", max_rows=max_rows, chunk_rows=chunk)
    for row in rows:
        writer.add(**row)
    log = writer.finish()
    whole = _whole(rows)
    # the stream holds every tick, exactly
    for name, expected in (("commanded", whole.commanded), ("t", whole.times), ("tick", whole.tick_us)):
        np.testing.assert_array_equal(np.load(tmp_path / "stream" / f"{name}.npy"), expected)
    targets = np.load(tmp_path / "stream" / "targets.npy", mmap_mode="r")
    np.testing.assert_array_equal(targets[:, 1], whole.targets["RArm"])
    # the copy in memory: every stride-th tick, at most max_rows of them
    assert len(log.times) <= max_rows and log.stride >= 1
    assert log.stride == 1 or len(log.times) > max_rows // 2
    index = np.arange(0, n, log.stride)
    np.testing.assert_array_equal(log.times, whole.times[index])
    np.testing.assert_array_equal(log.measured, whole.measured[index])
    np.testing.assert_array_equal(log.reached["LArm"], whole.reached["LArm"][index])
    assert log.support == tuple(whole.support[i] for i in index)
    for kept, i in zip(log.polygons, index, strict=True):
        np.testing.assert_array_equal(kept, whole.polygons[i][:16])
    # the statistics of every tick, whatever was kept
    exact, streamed = summarise(whole), log.summary
    assert streamed is not None and streamed["frames"] == n
    for key in (
        "duration_s",
        "single_support_s",
        "min_com_margin_m",
        "min_com_margin_all_m",
        "max_torso_tilt_deg",
    ):
        assert streamed[key] == pytest.approx(exact[key], rel=1e-12), key
    assert streamed["tick_us"] == exact["tick_us"]
    for key, q in (("median", 50), ("p99", 99)):  # the histogram's resolution (LogHistogram)
        assert streamed["tick_us"][key] == pytest.approx(np.percentile(whole.tick_us, q), rel=0.005)
    for chain in CHAINS:
        for key in ("rms_error_m", "max_error_m"):
            assert streamed["chains"][chain][key] == pytest.approx(exact["chains"][chain][key], rel=1e-12)


def test_independent_single_support_time() -> None:
    """Time on one foot: tick i lasts until tick i+1, the last one the median period."""
    log = _whole(_rows(6, np.random.default_rng(1)))
    log.support = ("double", "left", "left", "double", "right", "right")
    log.times = np.array([0.0, 0.01, 0.03, 0.04, 0.05, 0.06])
    # left: 0.02 + 0.01; right: 0.01 + median(0.01, 0.02, 0.01, 0.01, 0.01) = 0.01
    assert summarise(log)["single_support_s"] == pytest.approx(0.05, abs=1e-12)


def test_a_run_streams_its_ticks_and_its_metrics_are_exact(tmp_path: Path) -> None:
    motion = sources.synthetic("left-leg-raise")
    options = controller.RunOptions(log_dir=tmp_path / "ts")
    log = controller.run(motion, KinematicRobot(), controller.ControllerConfig(), options)
    commanded = np.load(tmp_path / "ts" / "commanded.npy")
    assert log.summary is not None and len(commanded) == log.summary["frames"]
    np.testing.assert_array_equal(commanded[:: log.stride], log.commanded)
    metrics = controller.run_metrics(log)
    counts = safety.count_violations(
        log.joint_names, commanded, np.load(tmp_path / "ts" / "measured.npy"), 0.01
    )
    assert (
        (metrics["limit_violations"], metrics["velocity_violations"])
        == (counts.limit, counts.velocity)
        == (0, 0)
    )
    assert metrics["frames"] == len(commanded)
    assert report.compute_metrics(log)["single_support_s"] > 1.0


@pytest.mark.parametrize("kind", ["lognormal", "sparse", "constant"])
def test_histogram_quantiles_are_numpy_percentiles_to_its_resolution(kind: str) -> None:
    """LogHistogram: numpy's linear percentiles to 0.5 % (1 % bins), fed in uneven chunks, with
    non-finite values left out."""
    rng = np.random.default_rng(7)
    values = {
        "lognormal": rng.lognormal(np.log(300.0), 0.8, 50_000),  # tick times [us]
        "sparse": np.array([120.0, 130.0, 5000.0, 90_000.0, 91_000.0]),  # interpolating across gaps
        "constant": np.full(1000, 0.01),  # every tick period the same: the exact value
    }[kind]
    hist = LogHistogram(1e-6, 1e9)
    assert hist.quantile(0.5) is None
    for chunk in np.array_split(values, 7):
        hist.add(np.concatenate([chunk, [np.nan, np.inf]]))
    assert hist.n == len(values)
    for q in (0.0, 0.01, 0.25, 0.5, 0.9, 0.99, 1.0):
        assert hist.quantile(q) == pytest.approx(np.percentile(values, 100 * q), rel=0.005), q
    assert hist.quantile(0.0) == values.min() and hist.quantile(1.0) == values.max()
    assert len(hist.counts) < 4000  # fixed size: 1 % bins over 15 decades
    with pytest.raises(ValueError, match="lo < hi"):
        LogHistogram(1.0, 0.5)


def _looped(base: Motion, laps: int) -> Motion:
    """``base`` played ``laps`` times in a row (one Motion, made before any measurement)."""
    period = float(base.times[-1] - base.times[0]) + 1.0 / base.fps
    times = np.concatenate([base.times - base.times[0] + lap * period for lap in range(laps)])
    return Motion(
        base.joint_names,
        np.tile(base.positions, (laps, 1, 1)),
        times,
        np.tile(base.valid, (laps, 1)),
        fps=base.fps,
        source=f"{base.source} x{laps}",
    )


def test_memory_held_during_a_run_does_not_grow_with_its_ticks(tmp_path: Path) -> None:
    """Bounded memory (issue 14): the Python allocations a run still holds after N ticks and after
    4N ticks (tracemalloc, after a collection) differ by less than a bound that a few bytes kept
    per tick would exceed (16 B a tick, the tick times once kept for the exact median, give 29 kB
    here; the run log's chunks and decimated copy are allocated at the start). Tracing stops at
    4N (every traced tick is some 30 times slower); the rest of the clip runs untraced."""
    n = 600
    held: dict[int, int] = {}

    def on_tick(event: controller.TickEvent) -> None:
        k = round(event.t / 0.01)
        if k in (n, 4 * n) and tracemalloc.is_tracing():
            gc.collect()
            held[k] = tracemalloc.get_traced_memory()[0]
        if k == 4 * n:
            tracemalloc.stop()

    motion = _looped(sources.synthetic("left-leg-raise"), 4)  # 32 s: more than 4N ticks of 10 ms
    options = controller.RunOptions(log_dir=tmp_path / "ts", tail_s=0.0, on_tick=on_tick)
    tracemalloc.start()
    try:
        log = controller.run(motion, KinematicRobot(), controller.ControllerConfig(), options)
    finally:
        tracemalloc.stop()
    assert log.summary is not None and log.summary["frames"] > 4 * n
    assert set(held) == {n, 4 * n}, held
    growth = held[4 * n] - held[n]
    per_tick = growth / (3 * n)
    assert growth < 16_000, (
        f"{growth} B more held after {4 * n} ticks than after {n} ({per_tick:.1f} B a tick)"
    )
