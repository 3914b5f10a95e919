"""What one teleoperation run leaves behind, in bounded memory for any session length.

* :class:`RunLogWriter`: the controller's run loop adds one typed row per tick. Every row goes to
  a columnar stream on disk (one ``.npy`` file per column in ``stream_dir``, appended in chunks;
  ``numpy.load`` reads them, ``mmap_mode="r"`` for long sessions) when a directory is given, and
  into :class:`RunStats`, the running statistics the metrics come from. In memory it keeps a
  decimated copy of at most ``max_rows`` rows (every ``stride``-th tick; the stride doubles when
  the copy is full), which is what the plots show.
* :class:`RunLog`: the per-tick arrays the report plots (the decimated copy, or a whole short
  run) plus the exact summary of every tick.
* :class:`RunStats`: the statistics of :func:`naoteleop.report.compute_metrics` (errors, tick
  times, time on one foot, CoM margin, tilt), fed chunk by chunk; one implementation for a
  streamed run and an in-memory log.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, BinaryIO

import numpy as np

from naoteleop.nao import SUPPORTS, FloatArray

MAX_POLYGON_VERTICES = 16
"""A support polygon is stored padded with NaN to this many vertices."""


@dataclass
class RunLog:
    """Per-tick record of a run (N ticks, J joints).

    Attributes:
        times: (N,) controller time of each tick [s] from the start of the run.
        joint_names: (J,) NAOqi names, the column order of ``commanded`` and ``measured``.
        commanded: (N, J) joint commands sent [rad].
        measured: (N, J) joint angles read back [rad].
        targets: {chain: (N, 3)} retargeted effector targets, torso frame [m].
        reached: {chain: (N, 3)} effector at the measured joints (FK), torso frame [m].
        support: (N,) support state per tick: "double" | "left" | "right".
        com_xy: (N, 2) whole-body CoM projected on the ground, in the support-foot frame
            (sole frame of the supporting foot; the left sole in double support) [m].
        polygons: per tick, (k, 2) support polygon in the same frame as ``com_xy`` [m].
        com_margin_m: (N,) signed distance of the CoM projection to the polygon edge [m]
            (positive inside).
        torso_tilt_deg: (N,) measured torso inclination from vertical [deg] (NaN where the
            backend does not measure it).
        tick_us: (N,) controller compute per tick [us] (retarget + balance + IK + checks).
        metrics: the run's metrics.json content.
        meta: free-form description (source, backend, solver, gains, ...).
        stride: the rows are every ``stride``-th tick of the run (1: every tick).
        summary: :meth:`RunStats.summary` of every tick of the run (``None``: compute it from
            these arrays, which then hold every tick).
        stream_dir: where the full-resolution columns were written, or ``None``.
    """

    times: FloatArray
    joint_names: tuple[str, ...]
    commanded: FloatArray
    measured: FloatArray
    targets: dict[str, FloatArray]
    reached: dict[str, FloatArray]
    support: tuple[str, ...]
    com_xy: FloatArray
    polygons: list[FloatArray]
    com_margin_m: FloatArray
    torso_tilt_deg: FloatArray
    tick_us: FloatArray
    metrics: dict[str, Any] = field(default_factory=dict)
    meta: dict[str, Any] = field(default_factory=dict)
    stride: int = 1
    summary: dict[str, Any] | None = None
    stream_dir: Path | None = None

    def __post_init__(self) -> None:
        n = len(self.times)
        for name in ("commanded", "measured", "com_xy", "com_margin_m", "torso_tilt_deg", "tick_us"):
            value = np.asarray(getattr(self, name))
            if len(value) != n:
                raise ValueError(f"RunLog.{name} has {len(value)} rows, times has {n}")


# --- Running statistics ------------------------------------------------------------------------


class LogHistogram:
    """Counts of positive values in log-spaced bins: constant memory for quantiles of any number
    of values, to a documented resolution.

    Bin k holds the values in ``[lo * ratio**k, lo * ratio**(k + 1))``; values below ``lo`` go to
    the first bin, values at or above ``hi`` to the last. A quantile is numpy's default (linear
    interpolation between the order statistics at ranks ``floor`` and ``ceil`` of
    ``q * (n - 1)``), each order statistic taken as its bin's geometric centre, clamped to the
    exact minimum and maximum seen: within ``sqrt(ratio) - 1`` (0.5 % for the default 1.01) of
    numpy's value for values in ``[lo, hi)``. Non-finite values are ignored.

    Args:
        lo, hi: the range resolved, ``0 < lo < hi`` (in the values' unit).
        ratio: the width of a bin, upper over lower edge (> 1).
    """

    def __init__(self, lo: float, hi: float, ratio: float = 1.01) -> None:
        if not (0.0 < lo < hi and ratio > 1.0):
            raise ValueError(f"LogHistogram: need 0 < lo < hi and ratio > 1, got {lo}, {hi}, {ratio}")
        self.lo, self.ratio = float(lo), float(ratio)
        self._log_ratio = math.log(ratio)
        self.counts = np.zeros(math.ceil(math.log(hi / lo) / self._log_ratio), dtype=np.int64)
        self.n = 0
        self.min = math.inf
        self.max = -math.inf

    def add(self, values: FloatArray) -> None:
        """Count (k,) values (the non-finite ones are left out)."""
        v = np.asarray(values, dtype=np.float64).reshape(-1)
        v = v[np.isfinite(v)]
        if len(v) == 0:
            return
        with np.errstate(divide="ignore", invalid="ignore"):  # zero and negative values: bin 0
            k = np.floor(np.log(np.maximum(v, self.lo) / self.lo) / self._log_ratio)
        index = np.clip(k, 0, len(self.counts) - 1).astype(np.intp)
        self.counts += np.bincount(index, minlength=len(self.counts))
        self.n += len(v)
        self.min = min(self.min, float(v.min()))
        self.max = max(self.max, float(v.max()))

    def _order_statistic(self, cumulative: np.ndarray, rank: int) -> float:
        b = int(np.searchsorted(cumulative, rank, side="right"))
        centre = self.lo * math.exp((b + 0.5) * self._log_ratio)
        return min(max(centre, self.min), self.max)

    def quantile(self, q: float) -> float | None:
        """The ``q``-quantile (0 <= q <= 1) of the values counted, or None if there are none."""
        if self.n == 0:
            return None
        cumulative = np.cumsum(self.counts)
        rank = q * (self.n - 1)
        below = math.floor(rank)
        low = self._order_statistic(cumulative, below)
        if rank == below:
            return low
        high = self._order_statistic(cumulative, below + 1)
        return low + (rank - below) * (high - low)


TICK_US_RANGE = (0.1, 1e9)
"""The tick times [us] :class:`RunStats` resolves to 1 % (0.1 us to 1000 s)."""
PERIOD_S_RANGE = (1e-6, 1e4)
"""The tick periods [s] :class:`RunStats` resolves to 1 %."""


class RunStats:
    """Running statistics of a run's ticks, fed in chunks of rows in time order.

    What :meth:`summary` returns (the keys of :func:`naoteleop.report.compute_metrics`):
    ``frames``, ``duration_s``, ``chains`` {chain: rms and max |reached - target| over the ticks
    where both are finite [m]}, ``tick_us`` {median, p99} [us], ``single_support_s`` (tick i lasts
    until tick i+1, the last one the median tick period), ``min_com_margin_m`` over the ticks on
    one foot, ``min_com_margin_all_m`` over all ticks, ``max_torso_tilt_deg`` (None where
    nothing finite was seen). Memory does not grow with the ticks: the tick times' median and p99
    and the median tick period come from :class:`LogHistogram` counts (within 0.5 % of the exact
    values over :data:`TICK_US_RANGE` and :data:`PERIOD_S_RANGE`); everything else is exact, a
    few numbers.
    """

    def __init__(self) -> None:
        self.frames = 0
        self._t_first = math.nan
        self._t_last = math.nan
        self._sq: dict[str, float] = {}
        self._count: dict[str, int] = {}
        self._max: dict[str, float] = {}
        self._ticks = LogHistogram(*TICK_US_RANGE)
        self._periods = LogHistogram(*PERIOD_S_RANGE)
        self._single_s = 0.0
        self._last_single = False
        self._min_margin = math.inf
        self._min_margin_all = math.inf
        self._max_tilt = -math.inf

    def add(
        self,
        times: FloatArray,
        single: np.ndarray,
        com_margin_m: FloatArray,
        torso_tilt_deg: FloatArray,
        tick_us: FloatArray,
        errors: Mapping[str, FloatArray],
    ) -> None:
        """Add k ticks: (k,) times [s], (k,) bool on one foot, margins [m], tilts [deg], tick
        times [us], and {chain: (k,) |reached - target| [m]} (NaN where undefined)."""
        t = np.asarray(times, dtype=np.float64)
        if len(t) == 0:
            return
        finite_t = t[np.isfinite(t)]
        if len(finite_t):
            if not math.isfinite(self._t_first):
                self._t_first = float(finite_t[0])
            chained = np.concatenate([[self._t_last], t]) if self.frames else t
            periods = np.diff(chained)
            if self.frames and math.isfinite(self._t_last):  # the previous chunk's last tick ends now
                first = periods[0]
                if self._last_single and math.isfinite(first) and first > 0:
                    self._single_s += float(first)
                own = periods[1:]
            else:
                own = periods
            self._t_last = float(finite_t[-1]) if math.isfinite(t[-1]) else self._t_last
            durations = np.where(np.isfinite(own) & (own > 0), own, 0.0)
            on_one_foot = np.asarray(single[:-1], dtype=bool)
            self._single_s += float(np.sum(durations[on_one_foot]))
            self._periods.add(periods[np.isfinite(periods) & (periods > 0)])
        self._last_single = bool(single[-1])
        self.frames += len(t)
        all_margins = np.asarray(com_margin_m, dtype=np.float64)
        margins = all_margins[np.asarray(single, dtype=bool)]
        margins = margins[np.isfinite(margins)]
        if len(margins):
            self._min_margin = min(self._min_margin, float(margins.min()))
        all_margins = all_margins[np.isfinite(all_margins)]
        if len(all_margins):
            self._min_margin_all = min(self._min_margin_all, float(all_margins.min()))
        tilt = np.abs(np.asarray(torso_tilt_deg, dtype=np.float64))
        tilt = tilt[np.isfinite(tilt)]
        if len(tilt):
            self._max_tilt = max(self._max_tilt, float(tilt.max()))
        self._ticks.add(tick_us)
        for chain, err in errors.items():
            e = np.asarray(err, dtype=np.float64)
            e = e[np.isfinite(e)]
            self._sq[chain] = self._sq.get(chain, 0.0) + float(np.sum(e * e))
            self._count[chain] = self._count.get(chain, 0) + len(e)
            if len(e):
                self._max[chain] = max(self._max.get(chain, -math.inf), float(e.max()))

    def summary(self) -> dict[str, Any]:
        """The statistics so far (see the class docstring); plain Python values."""
        chains: dict[str, dict[str, float | None]] = {}
        for chain, count in self._count.items():
            chains[chain] = {
                "rms_error_m": math.sqrt(self._sq[chain] / count) if count else None,
                "max_error_m": self._max[chain] if count else None,
            }
        single_s = self._single_s
        if self._last_single and self.frames:  # the last tick lasts the median tick period
            single_s += self._periods.quantile(0.5) or 0.0
        both = math.isfinite(self._t_first) and math.isfinite(self._t_last)
        return {
            "frames": self.frames,
            "duration_s": self._t_last - self._t_first if both and self.frames >= 2 else 0.0,
            "chains": chains,
            "tick_us": {"median": self._ticks.quantile(0.5), "p99": self._ticks.quantile(0.99)},
            "single_support_s": single_s,
            "min_com_margin_m": self._min_margin if math.isfinite(self._min_margin) else None,
            "min_com_margin_all_m": self._min_margin_all if math.isfinite(self._min_margin_all) else None,
            "max_torso_tilt_deg": self._max_tilt if math.isfinite(self._max_tilt) else None,
        }


def chain_errors(run: RunLog) -> dict[str, FloatArray]:
    """{chain: (N,) |reached - target| [m]} for the chains in both ``targets`` and ``reached``
    (NaN where either is missing)."""
    out: dict[str, FloatArray] = {}
    for chain in run.targets:
        if chain in run.reached:
            d = np.asarray(run.reached[chain], dtype=np.float64) - np.asarray(
                run.targets[chain], dtype=np.float64
            )
            out[chain] = np.linalg.norm(d.reshape(-1, 3), axis=1)
    return out


def summarise(run: RunLog) -> dict[str, Any]:
    """:meth:`RunStats.summary` of a run: its own ``summary`` if it has one (a streamed run),
    else the statistics of its arrays."""
    if run.summary is not None:
        return dict(run.summary)
    n = len(run.times)
    single = np.zeros(n, dtype=bool)  # ticks without a support state count as double support
    states = list(run.support)[:n]
    single[: len(states)] = [s != "double" for s in states]
    stats = RunStats()
    stats.add(run.times, single, run.com_margin_m, run.torso_tilt_deg, run.tick_us, chain_errors(run))
    return stats.summary()


# --- The columnar stream -----------------------------------------------------------------------

_HEADER_BYTES = 128  # magic (6) + version (2) + length (2) + a padded dict: room for any shape


class ColumnFile:
    """A ``.npy`` file that rows are appended to; the header (with the row count) is rewritten
    by :meth:`close`, and after every :meth:`append` so that a killed run leaves a readable file."""

    def __init__(self, path: Path, row_shape: tuple[int, ...], dtype: str = "<f8") -> None:
        self.path = path
        self.row_shape = row_shape
        self.dtype = np.dtype(dtype)
        self.rows = 0
        self._file: BinaryIO = open(path, "wb")  # noqa: SIM115 - kept open for appends; close()
        self._write_header()

    def _write_header(self) -> None:
        shape = (self.rows, *self.row_shape)
        text = f"{{'descr': '{self.dtype.str}', 'fortran_order': False, 'shape': {shape}, }}"
        text = text.ljust(_HEADER_BYTES - 10 - 1) + "\n"
        header = b"\x93NUMPY\x01\x00" + len(text).to_bytes(2, "little") + text.encode("latin1")
        self._file.seek(0)
        self._file.write(header)
        self._file.seek(0, 2)

    def append(self, block: np.ndarray) -> None:
        """Append (k, *row_shape) rows."""
        data = np.ascontiguousarray(block, dtype=self.dtype)
        self._file.write(data.tobytes())
        self.rows += len(data)
        self._write_header()
        self._file.flush()

    def close(self) -> None:
        if not self._file.closed:
            self._write_header()
            self._file.close()


# --- The writer --------------------------------------------------------------------------------


@dataclass
class _Buffer:
    """``capacity`` preallocated rows of every column."""

    capacity: int
    joints: int
    chains: int
    t: FloatArray = field(init=False)
    commanded: FloatArray = field(init=False)
    measured: FloatArray = field(init=False)
    support: np.ndarray = field(init=False)
    com_xy: FloatArray = field(init=False)
    polygon: FloatArray = field(init=False)
    margin: FloatArray = field(init=False)
    tilt: FloatArray = field(init=False)
    tick: FloatArray = field(init=False)
    targets: FloatArray = field(init=False)
    reached: FloatArray = field(init=False)
    size: int = 0

    def __post_init__(self) -> None:
        n, j, c = self.capacity, self.joints, self.chains
        # filled, not np.empty: the pages are resident from the start, so that the memory a run
        # takes is its bound from the first tick, not a figure creeping up to it
        self.t = np.full(n, np.nan)
        self.commanded = np.full((n, j), np.nan)
        self.measured = np.full((n, j), np.nan)
        self.support = np.zeros(n, dtype=np.int8)
        self.com_xy = np.full((n, 2), np.nan)
        self.polygon = np.full((n, MAX_POLYGON_VERTICES, 2), np.nan)
        self.margin = np.full(n, np.nan)
        self.tilt = np.full(n, np.nan)
        self.tick = np.full(n, np.nan)
        self.targets = np.full((n, c, 3), np.nan)
        self.reached = np.full((n, c, 3), np.nan)

    COLUMNS = ("t", "commanded", "measured", "support", "com_xy", "polygon", "margin", "tilt", "tick",
               "targets", "reached")  # fmt: skip

    def column(self, name: str) -> np.ndarray:
        return np.asarray(getattr(self, name))[: self.size]


class RunLogWriter:
    """Builds a :class:`RunLog` tick by tick in bounded memory (see the module docstring).

    Args:
        joint_names: (J,) the columns of the commands.
        chains: the effector chains of ``targets`` and ``reached``.
        stream_dir: write every tick's columns there (created), or ``None`` (memory only).
        max_rows: the decimated in-memory copy holds at most this many rows (even, >= 2).
        chunk_rows: rows buffered before a chunk goes to the stream and the statistics.
    """

    def __init__(
        self,
        joint_names: Sequence[str],
        chains: Sequence[str],
        stream_dir: Path | str | None = None,
        *,
        max_rows: int = 8192,
        chunk_rows: int = 1024,
    ) -> None:
        if max_rows < 2 or max_rows % 2:
            raise ValueError(f"RunLogWriter: max_rows must be even and >= 2, got {max_rows}")
        self.joint_names = tuple(joint_names)
        self.chains = tuple(chains)
        self.stats = RunStats()
        self.stride = 1
        self.stream_dir = None if stream_dir is None else Path(stream_dir)
        self._chunk = _Buffer(chunk_rows, len(self.joint_names), len(self.chains))
        self._kept = _Buffer(max_rows, len(self.joint_names), len(self.chains))
        self._ticks = 0
        self._files: dict[str, ColumnFile] = {}
        if self.stream_dir is not None:
            self.stream_dir.mkdir(parents=True, exist_ok=True)
            for name in _Buffer.COLUMNS:
                row_shape = np.asarray(getattr(self._chunk, name)).shape[1:]
                dtype = "|i1" if name == "support" else "<f8"
                self._files[name] = ColumnFile(self.stream_dir / f"{name}.npy", row_shape, dtype)

    def add(
        self,
        t: float,
        commanded: FloatArray,
        measured: FloatArray,
        support: str,
        com_xy: FloatArray,
        polygon: FloatArray,
        com_margin_m: float,
        torso_tilt_deg: float,
        tick_us: float,
        targets: Mapping[str, FloatArray],
        reached: Mapping[str, FloatArray],
    ) -> None:
        """One tick: time [s], (J,) commanded and measured [rad], support, (2,) CoM projection
        [m], (k, 2) polygon [m], margin [m], tilt [deg], compute [us], {chain: (3,)} targets
        (NaN where none) and reached effectors [m]."""
        b = self._chunk
        i = b.size
        b.t[i] = t
        b.commanded[i] = commanded
        b.measured[i] = measured
        b.support[i] = SUPPORTS.index(support)
        b.com_xy[i] = com_xy
        poly = np.asarray(polygon, dtype=float).reshape(-1, 2)[:MAX_POLYGON_VERTICES]
        b.polygon[i] = np.nan
        b.polygon[i, : len(poly)] = poly
        b.margin[i] = com_margin_m
        b.tilt[i] = torso_tilt_deg
        b.tick[i] = tick_us
        for ci, chain in enumerate(self.chains):
            b.targets[i, ci] = targets[chain]
            b.reached[i, ci] = reached[chain]
        b.size += 1
        if b.size == b.capacity:
            self._flush()

    def _flush(self) -> None:
        b = self._chunk
        if b.size == 0:
            return
        for name, file in self._files.items():
            file.append(b.column(name))
        errors = np.linalg.norm(b.column("reached") - b.column("targets"), axis=2)
        self.stats.add(
            b.column("t"),
            b.column("support") != 0,
            b.column("margin"),
            b.column("tilt"),
            b.column("tick"),
            {chain: errors[:, ci] for ci, chain in enumerate(self.chains)},
        )
        self._keep(b)
        self._ticks += b.size
        b.size = 0

    def _keep(self, b: _Buffer) -> None:
        """Copy the chunk's rows that fall on the stride into the decimated copy; when it is full,
        keep every other row and double the stride."""
        kept, cap = self._kept, self._kept.capacity
        ticks = np.arange(self._ticks, self._ticks + b.size)
        pos = 0
        while pos < b.size:
            rows = np.nonzero(ticks[pos:] % self.stride == 0)[0] + pos
            take = rows[: cap - kept.size]
            for name in _Buffer.COLUMNS:
                getattr(kept, name)[kept.size : kept.size + len(take)] = getattr(b, name)[take]
            kept.size += len(take)
            if len(take) == len(rows):
                return
            for name in _Buffer.COLUMNS:
                column = getattr(kept, name)
                column[: cap // 2] = column[0:cap:2].copy()
            kept.size = cap // 2
            self.stride *= 2
            pos = int(rows[len(take)])

    def close(self) -> None:
        """Flush and close the stream (idempotent; :meth:`finish` calls it)."""
        self._flush()
        for file in self._files.values():
            file.close()

    def finish(self) -> RunLog:
        """The :class:`RunLog`: the decimated rows (views of the writer's buffer, not copies: the
        writer is done with them), the summary of every tick."""
        self.close()
        k = self._kept
        polygons = [poly[np.all(np.isfinite(poly), axis=1)].copy() for poly in k.column("polygon")]
        targets, reached = k.column("targets"), k.column("reached")
        return RunLog(
            times=k.column("t"),
            joint_names=self.joint_names,
            commanded=k.column("commanded"),
            measured=k.column("measured"),
            targets={c: targets[:, ci] for ci, c in enumerate(self.chains)},
            reached={c: reached[:, ci] for ci, c in enumerate(self.chains)},
            support=tuple(SUPPORTS[int(s)] for s in k.column("support")),
            com_xy=k.column("com_xy"),
            polygons=polygons,
            com_margin_m=k.column("margin"),
            torso_tilt_deg=k.column("tilt"),
            tick_us=k.column("tick"),
            stride=self.stride,
            summary=self.stats.summary(),
            stream_dir=self.stream_dir,
        )
