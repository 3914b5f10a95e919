"""Running statistics of a run (:class:`RunStats`, :class:`LogHistogram`), fed chunk by chunk in
constant memory."""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import numpy as np

from naoteleop.nao import FloatArray
from naoteleop.runlog.log import RunLog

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
