"""Experiment report: metrics of a run, plots like the seed's figures 4.2-4.9, and HTML pages.

* :func:`compute_metrics` - the numbers of one :class:`~naoteleop.runlog.RunLog`.
* :func:`write_report` - ``metrics.json``, PNG plots and a self-contained ``index.html`` for a run.
* :func:`write_summary` - ``summary.json``, ``summary.md`` and ``index.html`` over several runs.
* :func:`format_table` - the same table as plain text for a terminal.

JSON output holds only plain ``float``/``int``/``str``/``bool``/``None``: an undefined value (no
data, NaN or infinite input) is written as ``null``, never as ``NaN``.

The package: :mod:`~naoteleop.report.metrics` (numbers, JSON), :mod:`~naoteleop.report.plots`
(matplotlib, imported lazily inside the plotting functions; Agg canvas without pyplot),
:mod:`~naoteleop.report.tables` (the summary table, units), :mod:`~naoteleop.report.pages` (HTML).
Every name below stays importable from ``naoteleop.report``.
"""

from __future__ import annotations

from naoteleop.report.metrics import (
    CHAIN_ORDER,
    chain_errors,
    chain_order,
    chains_of,
    compute_metrics,
    jsonable,
    write_json,
)
from naoteleop.report.pages import write_experiment_report, write_report, write_summary
from naoteleop.report.plots import (
    LINE_STYLES,
    MIN_JOINT_SPAN_DEG,
    MIN_VIEW_SPAN_M,
    SUPPORT_COLOURS,
    VIEWS,
    _short,
    plot_balance,
    plot_comparison,
    plot_errors,
    plot_experiment,
    plot_joints,
    plot_tick_histogram,
    plot_trajectory,
    write_plots,
)
from naoteleop.report.tables import (
    SUMMARY_BALANCE_COLUMNS,
    UNIT_SUFFIXES,
    display_rows,
    format_table,
    moving_chain,
    summary_columns,
)

__all__ = [
    "CHAIN_ORDER",
    "LINE_STYLES",
    "MIN_JOINT_SPAN_DEG",
    "MIN_VIEW_SPAN_M",
    "SUMMARY_BALANCE_COLUMNS",
    "SUPPORT_COLOURS",
    "UNIT_SUFFIXES",
    "VIEWS",
    "_short",
    "chain_errors",
    "chain_order",
    "chains_of",
    "compute_metrics",
    "display_rows",
    "format_table",
    "jsonable",
    "moving_chain",
    "plot_balance",
    "plot_comparison",
    "plot_errors",
    "plot_experiment",
    "plot_joints",
    "plot_tick_histogram",
    "plot_trajectory",
    "summary_columns",
    "write_experiment_report",
    "write_json",
    "write_plots",
    "write_report",
    "write_summary",
]
