"""What one teleoperation run leaves behind, in bounded memory for any session length.

Modules: :mod:`~naoteleop.runlog.log` (:class:`RunLog`), :mod:`~naoteleop.runlog.stats` (the running
statistics), :mod:`~naoteleop.runlog.stream` (the columns on disk and :class:`RunLogWriter`).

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

from naoteleop.runlog.log import MAX_POLYGON_VERTICES, RunLog
from naoteleop.runlog.stats import (
    PERIOD_S_RANGE,
    TICK_US_RANGE,
    LogHistogram,
    RunStats,
    chain_errors,
    summarise,
)
from naoteleop.runlog.stream import ColumnFile, RunLogWriter

__all__ = [
    "MAX_POLYGON_VERTICES",
    "PERIOD_S_RANGE",
    "TICK_US_RANGE",
    "ColumnFile",
    "LogHistogram",
    "RunLog",
    "RunLogWriter",
    "RunStats",
    "chain_errors",
    "summarise",
]
