"""Metrics as a person reads them: the summary table of several runs (text, markdown, HTML
cells), units out of the keys, nested metrics flattened."""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from typing import Any

import numpy as np

from naoteleop.report.metrics import chain_order, chains_of
from naoteleop.runlog import RunLog


def flatten(d: Mapping[str, Any], prefix: str = "") -> list[tuple[str, Any]]:
    rows: list[tuple[str, Any]] = []
    for k, v in d.items():
        key = f"{prefix}{k}"
        if isinstance(v, Mapping):
            rows.extend(flatten(v, key + "."))
        else:
            rows.append((key, v))
    return rows


def _general(number: float) -> str:
    return f"{number:.6g}"


def _fixed(number: float) -> str:
    if not math.isfinite(number):
        return "-"
    return f"{number:.1f}" if abs(number) >= 100 else f"{number:.2f}"


def format_value(value: Any, number: Callable[[float], str] = _general) -> str:
    """A metric as text: ``-`` for None, yes/no, floats by ``number`` (6 significant digits),
    lists joined by commas."""
    if value is None:
        return "-"
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, float):
        return number(value)
    if isinstance(value, (list, tuple)):
        return ", ".join(format_value(v, number) for v in value)
    return str(value)


def format_cell(value: Any) -> str:
    """A summary-table cell: as :func:`format_value`, floats to 0.01 (0.1 from 100 up), ``-`` when
    not finite."""
    return format_value(value, _fixed)


UNIT_SUFFIXES: tuple[tuple[str, str, float], ...] = (
    # key suffix, unit shown in the table, scale from the key's unit
    ("_m", "mm", 1000.0),
    ("_mps", "mm/s", 1000.0),
    ("_s", "s", 1.0),
    ("_deg", "deg", 1.0),
    ("_rad", "rad", 1.0),
    ("_us", "us", 1.0),
    ("_hz", "Hz", 1.0),
)


def display_rows(rows: Sequence[tuple[str, Any]]) -> list[tuple[str, Any]]:
    """Metrics rows as a person reads them: the unit out of the key into brackets, lengths in mm
    (as in the plots), e.g. ``("min_com_margin_m", 0.0172)`` -> ``("min_com_margin [mm]", 17.2)``."""
    shown: list[tuple[str, Any]] = []
    for key, value in rows:
        leaf = key.rsplit(".", 1)[-1]
        for suffix, unit, scale in UNIT_SUFFIXES:
            if leaf.endswith(suffix) and len(leaf) > len(suffix):
                number = isinstance(value, (int, float)) and not isinstance(value, bool)
                shown.append((f"{key[: -len(suffix)]} [{unit}]", float(value) * scale if number else value))
                break
        else:
            shown.append((key, value))
    return shown


SUMMARY_BALANCE_COLUMNS: tuple[tuple[str, str, float], ...] = (
    # metrics key, column title, scale to the title's unit
    ("min_com_margin_m", "min CoM margin [mm]", 1000.0),
    ("max_torso_tilt_deg", "max tilt [deg]", 1.0),
    ("single_support_s", "one foot [s]", 1.0),
)


def summary_columns(runs: Sequence[tuple[str, Mapping[str, Any]]]) -> tuple[list[str], list[list[Any]]]:
    chains: list[str] = []
    for _, m in runs:
        for c in m.get("chains") or {}:
            if c not in chains:
                chains.append(c)
    chains.sort(key=chain_order)
    balance_columns = [  # shown when some run has them (the balance experiments have no chains)
        (key, title, scale)
        for key, title, scale in SUMMARY_BALANCE_COLUMNS
        if any(m.get(key) is not None for _, m in runs)
    ]
    header = ["run", "solver", "gain [1/s]"]
    for c in chains:
        header += [f"{c} rms [mm]", f"{c} max [mm]"]
    header += [title for _, title, _ in balance_columns]
    header += ["fell", "violations", "tick median [us]", "tick p99 [us]"]
    rows: list[list[Any]] = []
    for name, m in runs:
        row: list[Any] = [name, m.get("solver"), m.get("gain")]
        for c in chains:
            ce = (m.get("chains") or {}).get(c) or {}
            for key in ("rms_error_m", "max_error_m"):
                v = ce.get(key)
                row.append(None if v is None else float(v) * 1000.0)
        for key, _, scale in balance_columns:
            v = m.get(key)
            row.append(None if v is None else float(v) * scale)
        row.append(m.get("fell"))
        counts = [m.get(k) for k in ("limit_violations", "velocity_violations", "rate_violations")]
        row.append(None if all(v is None for v in counts) else sum(int(v or 0) for v in counts))
        tick = m.get("tick_us") or {}
        row += [tick.get("median"), tick.get("p99")]
        rows.append(row)
    return header, rows


def format_table(runs: Sequence[tuple[str, Mapping[str, Any]]]) -> str:
    """A fixed-width text table of several runs' metrics (columns as in ``summary.md``):
    run, solver, gain, rms/max error per chain [mm], fell, limit + velocity violations,
    tick median/p99 [us]."""
    header, rows = summary_columns(runs)
    cells = [header, *[[format_cell(v) for v in row] for row in rows]]
    widths = [max(len(r[i]) for r in cells) for i in range(len(header))]
    lines = []
    for k, r in enumerate(cells):
        lines.append(
            "  ".join(
                c.ljust(w) if i == 0 else c.rjust(w) for i, (c, w) in enumerate(zip(r, widths, strict=True))
            )
        )
        if k == 0:
            lines.append("  ".join("-" * w for w in widths))
    return "\n".join(lines)


def moving_chain(log: RunLog) -> str | None:
    """The chain whose target travels farthest in a run (the one a motion is about), or None."""
    best, best_length = None, 0.0
    for chain in chains_of(log):
        points = np.asarray(log.targets[chain], dtype=np.float64).reshape(-1, 3)
        points = points[np.isfinite(points).all(axis=1)]
        length = float(np.linalg.norm(np.diff(points, axis=0), axis=1).sum()) if len(points) > 1 else 0.0
        if length > best_length:
            best, best_length = chain, length
    return best
