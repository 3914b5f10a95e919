"""The numbers of a run: :func:`compute_metrics` (JSON-ready, None where undefined), the
chains in page order, and :func:`write_json` (NaN/inf written as null)."""

from __future__ import annotations

import json
import math
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from naoteleop import runlog
from naoteleop.nao import FloatArray
from naoteleop.runlog import RunLog

CHAIN_ORDER = ("LArm", "RArm", "LLeg", "RLeg", "Head")


def chain_order(chain: str) -> tuple[int, str]:
    """Sort key of a chain name: :data:`CHAIN_ORDER` first, then any other by name."""
    return (CHAIN_ORDER.index(chain) if chain in CHAIN_ORDER else len(CHAIN_ORDER), chain)


def _finite_or_none(value: Any) -> float | None:
    v = float(value)
    return v if math.isfinite(v) else None


def jsonable(value: Any) -> Any:
    """``value`` with numpy scalars/arrays made plain Python and NaN/inf replaced by None."""
    if isinstance(value, Mapping):
        return {str(k): jsonable(v) for k, v in value.items()}
    if isinstance(value, np.ndarray):
        return [jsonable(v) for v in value.tolist()]
    if isinstance(value, (list, tuple)):
        return [jsonable(v) for v in value]
    if isinstance(value, (bool, np.bool_)):
        return bool(value)
    if isinstance(value, (int, np.integer)):
        return int(value)
    if isinstance(value, (float, np.floating)):
        return _finite_or_none(value)
    if value is None or isinstance(value, str):
        return value
    if isinstance(value, Path):
        return str(value)
    return str(value)


def chain_errors(run: RunLog) -> dict[str, FloatArray]:
    """{chain: (N,) |reached - target| [m]} (:func:`naoteleop.runlog.chain_errors`), in
    :data:`CHAIN_ORDER`."""
    errors = runlog.chain_errors(run)
    return {chain: errors[chain] for chain in chains_of(run)}


def chains_of(run: RunLog) -> list[str]:
    common = [c for c in run.targets if c in run.reached]
    return sorted(common, key=chain_order)


def compute_metrics(run: RunLog, **extra: Any) -> dict[str, Any]:
    """The metrics of a run, JSON-ready (None where undefined): the statistics of every tick,
    :func:`naoteleop.runlog.summarise` (keys ``frames``, ``duration_s``, ``chains``, ``tick_us``,
    ``single_support_s``, ``min_com_margin_m`` over the ticks on one foot,
    ``min_com_margin_all_m`` over all ticks, ``max_torso_tilt_deg``; see
    :class:`naoteleop.runlog.RunStats`).

    ``extra`` keyword values (``source``, ``solver``, ``gain``, ``fell``, ...) are merged in last
    (they win over computed keys of the same name).
    """
    metrics = runlog.summarise(run)
    metrics["chains"] = {
        chain: metrics["chains"][chain] for chain in chains_of(run) if chain in metrics["chains"]
    }
    metrics.update(extra)
    return jsonable(metrics)


def write_json(value: Any, path: Path) -> Path:
    """Write ``value`` as JSON with NaN/inf as null (``allow_nan=False`` guards the result)."""
    path.write_text(json.dumps(jsonable(value), indent=2, allow_nan=False) + "\n", "utf8")
    return path
