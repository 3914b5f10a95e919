"""Experiment report: metrics of a run, plots like the seed's figures 4.2-4.9, and HTML pages.

* :func:`compute_metrics` - the numbers of one :class:`~naoteleop.runlog.RunLog`.
* :func:`write_report` - ``metrics.json``, PNG plots and a self-contained ``index.html`` for a run.
* :func:`write_summary` - ``summary.json``, ``summary.md`` and ``index.html`` over several runs.
* :func:`format_table` - the same table as plain text for a terminal.

JSON output holds only plain ``float``/``int``/``str``/``bool``/``None``: an undefined value (no
data, NaN or infinite input) is written as ``null``, never as ``NaN``.

matplotlib is imported lazily inside the plotting functions; figures are drawn with the Agg canvas
without pyplot (no global backend switch, safe beside a GUI).
"""

from __future__ import annotations

import gc
import html
import json
import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from naoteleop import runlog
from naoteleop.errors import DependencyMissingError
from naoteleop.nao import FloatArray
from naoteleop.runlog import RunLog

CHAIN_ORDER = ("LArm", "RArm", "LLeg", "RLeg", "Head")
SUPPORT_COLOURS = {"double": "tab:green", "left": "tab:blue", "right": "tab:orange"}
#: The views of the seed's trajectory figures: (title, horizontal axis, vertical axis), torso frame.
VIEWS = (("front (y-z)", 1, 2), ("side (x-z)", 0, 2), ("top (x-y)", 0, 1))
_AXIS = "xyz"


# ----------------------------------------------------------------------------------------------
# Metrics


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


def _tick_durations(times: FloatArray) -> FloatArray:
    """(N,) duration of each tick [s] for the plots' support shading: tick i lasts until tick
    i+1; the last lasts the median."""
    t = np.asarray(times, dtype=np.float64)
    if len(t) == 0:
        return np.zeros(0)
    dt = np.diff(t)
    good = dt[np.isfinite(dt) & (dt > 0)]
    last = float(np.median(good)) if len(good) else 0.0
    out = np.append(dt, last)
    return np.where(np.isfinite(out) & (out > 0), out, 0.0)


def chain_errors(run: RunLog) -> dict[str, FloatArray]:
    """{chain: (N,) |reached - target| [m]} (:func:`naoteleop.runlog.chain_errors`), in
    :data:`CHAIN_ORDER`."""
    errors = runlog.chain_errors(run)
    return {chain: errors[chain] for chain in _chains(run)}


def _chains(run: RunLog) -> list[str]:
    common = [c for c in run.targets if c in run.reached]
    return sorted(common, key=lambda c: (CHAIN_ORDER.index(c) if c in CHAIN_ORDER else 99, c))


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
        chain: metrics["chains"][chain] for chain in _chains(run) if chain in metrics["chains"]
    }
    metrics.update(extra)
    return jsonable(metrics)


def write_json(value: Any, path: Path) -> Path:
    """Write ``value`` as JSON with NaN/inf as null (``allow_nan=False`` guards the result)."""
    path.write_text(json.dumps(jsonable(value), indent=2, allow_nan=False) + "\n", "utf8")
    return path


# ----------------------------------------------------------------------------------------------
# Plots


def _new_figure(**kwargs: Any) -> Any:
    """A matplotlib Figure drawn with the Agg canvas, without pyplot: no global backend switch,
    no figure registry to leak. Raises DependencyMissingError without matplotlib."""
    try:
        from matplotlib.figure import Figure
    except ImportError as err:
        raise DependencyMissingError(f"plots need matplotlib ({err}); install naoteleop[report]") from err
    return Figure(layout="constrained", **kwargs)


AGG_PATH_CHUNK = 200
"""Agg draws a line in pieces of this many vertices: its rasteriser holds the cells of one piece,
not of a whole 8192-point curve (a long run's plots took memory growing with the curve length)."""


def _save(fig: Any, path: Path) -> Path:
    from matplotlib import rc_context

    with rc_context({"agg.path.chunksize": AGG_PATH_CHUNK}):  # rcParams read while drawing
        fig.savefig(path, dpi=100)  # Figure without a pyplot manager: PNG through the Agg canvas
    # the figure's artists hold the curves' data in reference cycles that would wait for the
    # collector, each figure's memory on top of the last: free them before the next plot
    fig.clear()
    gc.collect()
    return path


def _has_data(a: FloatArray) -> bool:
    return bool(np.isfinite(np.asarray(a, dtype=np.float64)).any())


MIN_VIEW_SPAN_M = 0.05
"""Trajectory views show at least this much [m]: an effector that keeps still appears as a dot,
not as micrometre noise blown up to the whole axis."""


def _at_least_span(ax: Any, points: FloatArray, span: float) -> None:
    finite = points[np.isfinite(points).all(axis=1)]
    if not len(finite):
        return
    low, high = finite.min(axis=0), finite.max(axis=0)
    centre = 0.5 * (low + high)
    half = 0.5 * np.maximum(high - low, span)
    ax.update_datalim(np.array([centre - half, centre + half]))  # data limits: keeps equal aspect
    ax.autoscale_view()


LINE_STYLES = ("-", "--", "-.", ":")
"""Runs drawn in one axis cycle through these styles (and widths), so identical curves stay visible."""

MIN_JOINT_SPAN_DEG = 2.0
"""Joint plots show at least this range [deg]: a joint held still is a flat line, not noise."""


def _few_ticks(ax: Any, count: int = 5) -> None:
    """At most ``count`` labelled ticks per axis, plain numbers (no offset notation): readable."""
    from matplotlib.ticker import MaxNLocator, ScalarFormatter

    for axis in (ax.xaxis, ax.yaxis):
        axis.set_major_locator(MaxNLocator(nbins=count))
        formatter = ScalarFormatter(useOffset=False)
        formatter.set_scientific(False)
        axis.set_major_formatter(formatter)


def _legend_outside(ax: Any, **kwargs: Any) -> None:
    """The legend to the right of the axes, off the data."""
    ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0, fontsize=8, **kwargs)


def _run_style(k: int) -> dict[str, Any]:
    """Line style of the k-th of several runs drawn in one axis."""
    return {"ls": LINE_STYLES[k % len(LINE_STYLES)], "lw": 2.2 - 0.4 * (k % len(LINE_STYLES))}


def plot_trajectory(run: RunLog, chain: str, path: Path) -> Path:
    """Effector path (reached) against the reference (targets) of one chain in the front (y-z),
    side (x-z) and top (x-y) views of the torso frame, like the seed's figures 4.2/4.5/4.8."""
    ref = np.asarray(run.targets[chain], dtype=np.float64).reshape(-1, 3)
    got = np.asarray(run.reached[chain], dtype=np.float64).reshape(-1, 3)
    fig = _new_figure(figsize=(13, 4.4))
    axes = fig.subplots(1, 3)
    for ax, (title, h, v) in zip(axes, VIEWS, strict=True):
        ax.plot(got[:, h], got[:, v], "-", color="tab:red", lw=1.6, label="effector (reached)")
        ax.plot(ref[:, h], ref[:, v], "--", color="black", lw=1.1, label="reference (target)", zorder=3)
        start = np.flatnonzero(np.isfinite(got[:, [h, v]]).all(axis=1))
        if len(start):
            ax.plot(*got[start[0], [h, v]], "o", color="tab:red", ms=5, label="start")
        ax.set_xlabel(f"{_AXIS[h]} [m]")
        ax.set_ylabel(f"{_AXIS[v]} [m]")
        ax.set_title(title)
        _at_least_span(ax, np.vstack([got[:, [h, v]], ref[:, [h, v]]]), MIN_VIEW_SPAN_M)
        ax.set_aspect("equal", adjustable="datalim")
        _few_ticks(ax)
        ax.grid(True, alpha=0.3)
    _legend_outside(axes[2])
    fig.suptitle(f"{chain} effector trajectory, torso frame{_subtitle(run)}")
    return _save(fig, path)


def plot_errors(run: RunLog, path: Path) -> Path:
    """Error norm |reached - target| over time, one line per chain (the seed's figs 4.3/4.6/4.9)."""
    fig = _new_figure(figsize=(10, 4))
    ax = fig.subplots()
    for t0, t1, state in _support_spans(np.asarray(run.times, dtype=np.float64), list(run.support)):
        if state != "double":
            ax.axvspan(t0, t1, color=SUPPORT_COLOURS.get(state, "grey"), alpha=0.12, lw=0)
    for chain, err in chain_errors(run).items():
        ax.plot(run.times, err * 1000.0, lw=1.2, label=chain)
    ax.set_xlabel("time [s]")
    ax.set_ylabel("|effector - target| [mm]")
    ax.set_ylim(bottom=0.0)
    shaded = " (shaded: single support)" if any(st != "double" for st in run.support) else ""
    ax.set_title(f"Effector error norm per chain{shaded}{_subtitle(run)}")
    ax.grid(True, alpha=0.3)
    _legend_outside(ax)
    return _save(fig, path)


def _support_spans(times: FloatArray, support: Sequence[str]) -> list[tuple[float, float, str]]:
    """[(t_start, t_end, state)] of constant-support runs of ticks."""
    spans: list[tuple[float, float, str]] = []
    dur = _tick_durations(times)
    for i, s in enumerate(support[: len(times)]):
        end = float(times[i] + dur[i])
        if spans and spans[-1][2] == s:
            spans[-1] = (spans[-1][0], end, s)
        else:
            spans.append((float(times[i]), end, s))
    return spans


def _polygon_ticks(support: Sequence[str], n: int, count: int = 6) -> list[int]:
    """A few ticks to draw the polygon at: every support change plus evenly spaced ones."""
    changes = [i for i in range(n) if i == 0 or support[i] != support[i - 1]]
    even = np.linspace(0, n - 1, min(count, n)).round().astype(int).tolist() if n else []
    return sorted(set(changes[: 3 * count]) | set(even))


def plot_balance(run: RunLog, path: Path) -> Path:
    """CoM ground projection over a few support polygons (coloured by support state) and the
    stability margin over time, with single-support spans shaded."""
    from matplotlib.patches import Patch, Polygon

    n = len(run.times)
    com = np.asarray(run.com_xy, dtype=np.float64).reshape(-1, 2)
    support = list(run.support)[:n]
    fig = _new_figure(figsize=(13, 4.8))
    ax, bx = fig.subplots(1, 2, width_ratios=(1, 1.4))
    drawn: list[tuple[str, bytes]] = []
    for i in _polygon_ticks(support, min(n, len(run.polygons))):
        poly = np.asarray(run.polygons[i], dtype=np.float64).reshape(-1, 2)
        key = (support[i], poly.tobytes())
        if len(poly) >= 3 and np.isfinite(poly).all() and key not in drawn:
            drawn.append(key)
            colour = SUPPORT_COLOURS.get(support[i], "grey")
            ax.add_patch(Polygon(poly, closed=True, alpha=0.12, ec=colour, fc=colour, lw=1.5))
    ax.plot(com[:, 0], com[:, 1], "-", color="0.6", lw=0.8, zorder=2)
    present = [s for s in SUPPORT_COLOURS if s in support]
    for state in present:
        sel = np.array([s == state for s in support], dtype=bool)
        ax.plot(com[sel, 0], com[sel, 1], ".", color=SUPPORT_COLOURS[state], ms=3, zorder=3)
    ok = np.flatnonzero(np.isfinite(com).all(axis=1))
    if len(ok):
        ax.plot(*com[ok[0]], "k^", ms=6, zorder=4, label="CoM start")
        ax.plot(*com[ok[-1]], "ks", ms=5, zorder=4, label="CoM end")
    handles = [Patch(color=SUPPORT_COLOURS[s], alpha=0.6, label=f"{s} support") for s in present]
    ax.legend(
        handles=[*ax.get_legend_handles_labels()[0], *handles],
        loc="upper center",
        bbox_to_anchor=(0.5, -0.16),
        ncols=3,
        fontsize=8,
        title="CoM path (dots), polygons",
        title_fontsize=8,
    )
    ax.set_xlabel("x [m] (support-foot sole frame)")
    ax.set_ylabel("y [m]")
    ax.set_title("CoM ground projection and support polygon")
    ax.set_aspect("equal", adjustable="datalim")
    ax.autoscale_view()
    _few_ticks(ax)
    ax.grid(True, alpha=0.3)

    for t0, t1, state in _support_spans(np.asarray(run.times, dtype=np.float64), support):
        if state != "double":
            bx.axvspan(t0, t1, color=SUPPORT_COLOURS.get(state, "grey"), alpha=0.15, lw=0)
    bx.plot(
        run.times,
        np.asarray(run.com_margin_m, dtype=np.float64) * 1000.0,
        color="black",
        lw=1.2,
        label="CoM margin",
    )
    bx.axhline(0.0, color="tab:red", lw=1.0, ls="--", label="polygon edge")
    span_handles = [
        Patch(color=SUPPORT_COLOURS[s], alpha=0.3, label=f"{s} support")
        for s in ("left", "right")
        if s in support
    ]
    _legend_outside(bx, handles=[*bx.get_legend_handles_labels()[0], *span_handles])
    bx.set_xlabel("time [s]")
    bx.set_ylabel("margin [mm] (> 0 inside)")
    bx.set_title("Stability margin of the CoM projection")
    bx.grid(True, alpha=0.3)
    fig.suptitle(f"Balance{_subtitle(run)}")
    return _save(fig, path)


def plot_joints(run: RunLog, path: Path, *, min_range_rad: float = 1e-4) -> Path:
    """Commanded vs measured angle of every joint that moves (range > ``min_range_rad``)."""
    cmd = np.asarray(run.commanded, dtype=np.float64).reshape(len(run.times), -1)
    meas = np.asarray(run.measured, dtype=np.float64).reshape(len(run.times), -1)

    def spread(a: FloatArray) -> FloatArray:
        if len(a) == 0:
            return np.zeros(a.shape[1])
        with np.errstate(all="ignore"):
            return np.nan_to_num(np.nanmax(a, axis=0) - np.nanmin(a, axis=0), nan=0.0)

    moving = [j for j in range(len(run.joint_names)) if max(spread(cmd)[j], spread(meas)[j]) > min_range_rad]
    shown = moving or list(range(min(len(run.joint_names), 1)))
    cols = 4
    rows = max(1, math.ceil(len(shown) / cols))
    fig = _new_figure(figsize=(14, 2.2 * rows + 0.8))
    axes = fig.subplots(rows, cols, squeeze=False)
    for k, ax in enumerate(axes.flat):
        if k >= len(shown):
            ax.set_visible(False)
            continue
        j = shown[k]
        ax.plot(run.times, np.degrees(cmd[:, j]), "--", color="tab:blue", lw=1.1, label="commanded")
        ax.plot(run.times, np.degrees(meas[:, j]), "-", color="tab:red", lw=1.0, label="measured")
        low, high = ax.get_ylim()
        if high - low < MIN_JOINT_SPAN_DEG:
            mid = 0.5 * (low + high)
            ax.set_ylim(mid - 0.5 * MIN_JOINT_SPAN_DEG, mid + 0.5 * MIN_JOINT_SPAN_DEG)
        ax.set_title(run.joint_names[j], fontsize=9)
        ax.set_xlabel("time [s]", fontsize=8)
        ax.set_ylabel("angle [deg]", fontsize=8)
        ax.tick_params(labelsize=7)
        ax.grid(True, alpha=0.3)
        if k == 0:
            fig.legend(*ax.get_legend_handles_labels(), loc="outside upper right", ncols=2, fontsize=8)
    hidden = len(run.joint_names) - len(moving)
    note = f" ({hidden} still joint{'s' if hidden > 1 else ''} not shown)" if moving and hidden else ""
    fig.suptitle(f"Joint commands vs measured{note}{_subtitle(run)}")
    return _save(fig, path)


def plot_tick_histogram(run: RunLog, path: Path) -> Path:
    """Histogram of the controller compute per tick, with median and 99th percentile marked."""
    tick = np.asarray(run.tick_us, dtype=np.float64)
    tick = tick[np.isfinite(tick)]
    fig = _new_figure(figsize=(8, 4))
    ax = fig.subplots()
    ax.hist(tick, bins=min(60, max(5, len(tick) // 5)), color="tab:gray", alpha=0.8, label="ticks")
    med, p99 = float(np.median(tick)), float(np.percentile(tick, 99))
    ax.axvline(med, color="tab:blue", lw=1.5, label=f"median {med:.0f} us")
    ax.axvline(p99, color="tab:red", lw=1.5, ls="--", label=f"99th percentile {p99:.0f} us")
    ax.set_xlabel("compute per tick: retarget + balance + IK + checks [us]")
    ax.set_ylabel("ticks")
    ax.set_title(f"Controller tick time{_subtitle(run)}")
    _legend_outside(ax)
    ax.grid(True, alpha=0.3)
    return _save(fig, path)


def _subtitle(run: RunLog) -> str:
    bits = [f"{k} {_short(run.meta[k])}" for k in ("source", "solver", "gain") if k in run.meta]
    return f" - {', '.join(bits)}" if bits else ""


def _short(value: Any) -> str:
    """A value for a plot title: a source path becomes its file name, so the title fits."""
    text = str(value)
    if "/" in text and not text.startswith("synthetic:"):
        return Path(text).name
    return text


def plot_comparison(logs: Sequence[tuple[str, RunLog]], chain: str, path: Path, title: str = "") -> Path:
    """Several runs of one chain in one figure, like the seed's figures 4.2 and 4.5: the front,
    side and top views of each run's effector path over the reference (of the first run with the
    chain), and each run's error norm over time below."""
    import matplotlib

    fig = _new_figure(figsize=(13, 8))
    axd = fig.subplot_mosaic([["front", "side", "top"], ["err", "err", "err"]], height_ratios=(1.3, 1))
    with_chain = [(name, log) for name, log in logs if chain in log.targets and chain in log.reached]
    ref_name, ref_log = with_chain[0]
    ref = np.asarray(ref_log.targets[chain], dtype=np.float64).reshape(-1, 3)
    colours = matplotlib.rcParams["axes.prop_cycle"].by_key()["color"]
    for key, (view_title, h, v) in zip(("front", "side", "top"), VIEWS, strict=True):
        ax = axd[key]
        shown = [ref[:, [h, v]]]
        for k, (name, log) in enumerate(with_chain):
            got = np.asarray(log.reached[chain], dtype=np.float64).reshape(-1, 3)
            shown.append(got[:, [h, v]])
            ax.plot(got[:, h], got[:, v], color=colours[k % len(colours)], label=name, **_run_style(k))
        ax.plot(
            ref[:, h],
            ref[:, v],
            color="black",
            lw=1.0,
            ls=(0, (1, 1)),
            label=f"reference ({ref_name})",
            zorder=3,
        )
        ax.set_xlabel(f"{_AXIS[h]} [m]")
        ax.set_ylabel(f"{_AXIS[v]} [m]")
        ax.set_title(view_title)
        _at_least_span(ax, np.vstack(shown), MIN_VIEW_SPAN_M)
        ax.set_aspect("equal", adjustable="datalim")
        _few_ticks(ax)
        ax.grid(True, alpha=0.3)
    _legend_outside(axd["top"])
    bx = axd["err"]
    for k, (name, log) in enumerate(with_chain):
        bx.plot(
            log.times,
            chain_errors(log)[chain] * 1000.0,
            color=colours[k % len(colours)],
            label=name,
            **_run_style(k),
        )
    bx.set_xlabel("time [s]")
    bx.set_ylabel("|effector - target| [mm]")
    bx.set_title("Error norm")
    bx.set_ylim(bottom=0.0)
    bx.grid(True, alpha=0.3)
    _legend_outside(bx)
    what = f"{title}, {chain}" if title else chain
    fig.suptitle(f"{what}: effector trajectory and error, {len(with_chain)} runs (torso frame)")
    return _save(fig, path)


def write_plots(run: RunLog, out_dir: Path) -> list[tuple[str, Path]]:
    """All plots of a run that have data: [(caption, PNG path)] in page order."""
    out: list[tuple[str, Path]] = []
    n = len(run.times)
    if n == 0:
        return out
    for chain in _chains(run):
        if _has_data(run.reached[chain]) or _has_data(run.targets[chain]):
            out.append(
                (
                    f"{chain}: effector trajectory vs reference (front, side, top views)",
                    plot_trajectory(run, chain, out_dir / f"trajectory_{chain}.png"),
                )
            )
    if _chains(run):
        out.append(("Effector error norm over time", plot_errors(run, out_dir / "error_norm.png")))
    if _has_data(run.com_xy) or _has_data(run.com_margin_m):
        out.append(("CoM projection, support polygon and margin", plot_balance(run, out_dir / "balance.png")))
    if len(run.joint_names):
        out.append(("Joint commands vs measured", plot_joints(run, out_dir / "joints.png")))
    if _has_data(run.tick_us):
        out.append(("Controller tick time", plot_tick_histogram(run, out_dir / "tick_time.png")))
    return out


# ----------------------------------------------------------------------------------------------
# Pages

_CSS = """
body { font-family: system-ui, -apple-system, "Segoe UI", Helvetica, Arial, sans-serif; margin: 2em auto;
       max-width: 1400px; padding: 0 1em; color: #222; line-height: 1.4; }
h1 { font-size: 1.6em; margin-bottom: 0.2em; } h2 { font-size: 1.25em; margin-top: 1.6em; }
table { border-collapse: collapse; margin: 0.5em 0; font-size: 0.92em; }
th, td { border: 1px solid #ccc; padding: 0.25em 0.6em; text-align: left; }
th { background: #f0f0f0; } td.num { text-align: right; font-variant-numeric: tabular-nums; }
figure { margin: 1.2em 0; } figure img { max-width: 100%; height: auto; border: 1px solid #ddd; }
figcaption { color: #555; font-size: 0.9em; } .muted { color: #777; }
td.name, th { white-space: nowrap; } th { vertical-align: bottom; }
.wide { overflow-x: auto; }
"""


def _flatten(d: Mapping[str, Any], prefix: str = "") -> list[tuple[str, Any]]:
    rows: list[tuple[str, Any]] = []
    for k, v in d.items():
        key = f"{prefix}{k}"
        if isinstance(v, Mapping):
            rows.extend(_flatten(v, key + "."))
        else:
            rows.append((key, v))
    return rows


def _fmt(value: Any) -> str:
    if value is None:
        return "-"
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, float):
        return f"{value:.6g}"
    if isinstance(value, (list, tuple)):
        return ", ".join(_fmt(v) for v in value)
    return str(value)


def _page(title: str, body: str) -> str:
    return (
        '<!DOCTYPE html>\n<html lang="en">\n<head>\n<meta charset="utf-8">\n'
        '<meta name="viewport" content="width=device-width, initial-scale=1">\n'
        f"<title>{html.escape(title)}</title>\n<style>{_CSS}</style>\n</head>\n<body>\n"
        f"<h1>{html.escape(title)}</h1>\n{body}\n</body>\n</html>\n"
    )


def _figure(src: str, caption: str) -> str:
    return (
        f'<figure><img src="{html.escape(src, quote=True)}" alt="{html.escape(caption, quote=True)}">'
        f"<figcaption>{html.escape(caption)}</figcaption></figure>"
    )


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


def _kv_table(rows: Sequence[tuple[str, Any]]) -> str:
    cells = "".join(
        f"<tr><th>{html.escape(k)}</th>"
        f"<td{' class=num' if isinstance(v, (int, float)) and not isinstance(v, bool) else ''}>"
        f"{html.escape(_cell(v) if isinstance(v, float) else _fmt(v))}</td></tr>\n"
        for k, v in display_rows(rows)
    )
    return f"<table>\n{cells}</table>\n"


def write_report(run: RunLog, out_dir: Path | str) -> Path:
    """Write a run's report into ``out_dir`` (created): ``metrics.json``, PNG plots and
    ``index.html`` showing them with the metrics table. Returns the ``index.html`` path.

    ``metrics.json`` holds ``run.metrics`` if set, else :func:`compute_metrics` of the run.
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    metrics = jsonable(run.metrics) if run.metrics else compute_metrics(run)
    write_json(metrics, out / "metrics.json")
    plots = write_plots(run, out)
    title = str(run.meta.get("title") or run.meta.get("name") or "naoteleop run")
    parts = [
        '<p class="muted">Raw numbers (SI units): <a href="metrics.json">metrics.json</a>. '
        "Below, distances in millimetres, angles in degrees, tick times in microseconds.</p>"
    ]
    chains = metrics.get("chains") or {}
    if chains:
        rows = "".join(
            f"<tr><th>{html.escape(str(c))}</th>"
            + "".join(
                f"<td class=num>{html.escape(_cell(None if v.get(k) is None else 1000.0 * v[k]))}</td>"
                for k in ("rms_error_m", "max_error_m")
            )
            + "</tr>\n"
            for c, v in chains.items()
        )
        parts.append(
            "<h2>Tracking error</h2>\n<table>\n<tr><th>chain</th><th>rms [mm]</th><th>max [mm]</th></tr>\n"
            f"{rows}</table>"
        )
    # the pictures first (what a person looks at), then every number
    parts.append("<h2>Plots</h2>")
    if not plots:
        parts.append('<p class="muted">No ticks recorded: nothing to plot.</p>')
    parts += [_figure(png.name, caption) for caption, png in plots]
    parts.append("<h2>Metrics</h2>\n" + _kv_table(_flatten(metrics)))
    run_only = {k: v for k, v in jsonable(run.meta).items() if k not in metrics}
    if run_only:
        parts.append("<h2>Run</h2>\n" + _kv_table(_flatten(run_only)))
    index = out / "index.html"
    index.write_text(_page(title, "\n".join(parts)), "utf8")
    return index


def plot_experiment(series: Mapping[str, Any], path: Path, title: str = "") -> Path:
    """A balance experiment over time: torso tilt, CoM margin and swing-sole height, one-foot
    spans shaded (``series``: arrays ``t`` [s], ``tilt_deg``, ``margin_m``, ``swing_height_m``,
    ``single`` as :func:`naoteleop.experiments.run_experiment` writes them)."""
    from matplotlib.patches import Patch

    t = np.asarray(series["t"], dtype=np.float64)
    single = np.asarray(series.get("single", np.zeros(len(t))), dtype=bool)
    fig = _new_figure(figsize=(11, 7.5))
    axes = fig.subplots(3, 1, sharex=True)
    rows = (
        ("tilt_deg", 1.0, "torso tilt [deg]", "tab:purple"),
        ("margin_m", 1000.0, "CoM margin [mm] (> 0 inside)", "black"),
        ("swing_height_m", 1000.0, "swing sole height [mm]", "tab:blue"),
    )
    for ax, (key, scale, label, colour) in zip(axes, rows, strict=True):
        values = np.asarray(series.get(key, np.full(len(t), np.nan)), dtype=np.float64)
        if len(t):
            edges = np.flatnonzero(np.diff(np.r_[0, single.astype(int), 0]))
            for start, stop in zip(edges[::2], edges[1::2], strict=True):
                ax.axvspan(t[start], t[min(stop, len(t)) - 1], color="tab:orange", alpha=0.15, lw=0)
        ax.plot(t, values * scale, color=colour, lw=1.3)
        if not np.isfinite(values).any():
            ax.text(
                0.5, 0.5, "not measured on this backend", transform=ax.transAxes, ha="center", color="0.4"
            )
        if key == "margin_m":
            ax.axhline(0.0, color="tab:red", lw=1.0, ls="--")
        ax.set_ylabel(label)
        ax.grid(True, alpha=0.3)
    axes[-1].set_xlabel("time [s]")
    fig.legend(
        handles=[Patch(color="tab:orange", alpha=0.3, label="one-foot support")],
        loc="outside upper right",
        fontsize=8,
    )
    fig.suptitle(f"Balance experiment{': ' + title if title else ''}")
    return _save(fig, path)


def write_experiment_report(
    name: str, metrics: Mapping[str, Any], series: Mapping[str, Any], out_dir: Path | str
) -> Path:
    """The page of a scripted balance experiment, like a run's: its table (:func:`format_table`),
    the time plot (:func:`plot_experiment`) and every metric. Returns the ``index.html`` path."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    png = plot_experiment(series, out / "experiment.png", title=name)
    header, rows = _summary_columns([(name, metrics)])
    head = "".join(f"<th>{html.escape(h)}</th>" for h in header)
    cells = "".join(f"<td>{html.escape(_cell(v))}</td>" for v in rows[0])
    body = "\n".join(
        [
            '<p class="muted">Raw numbers (SI units): <a href="metrics.json">metrics.json</a>, '
            "time series: timeseries.npz. Below, distances in millimetres, angles in degrees.</p>",
            f'<div class="wide"><table>\n<tr>{head}</tr>\n<tr>{cells}</tr>\n</table></div>',
            "<h2>Plots</h2>",
            _figure(png.name, "Torso tilt, CoM margin and swing-sole height over time"),
            "<h2>Metrics</h2>\n" + _kv_table(_flatten(jsonable(metrics))),
        ]
    )
    index = out / "index.html"
    index.write_text(_page(f"{name} (balance experiment)", body), "utf8")
    return index


# ----------------------------------------------------------------------------------------------
# Several runs


SUMMARY_BALANCE_COLUMNS: tuple[tuple[str, str, float], ...] = (
    # metrics key, column title, scale to the title's unit
    ("min_com_margin_m", "min CoM margin [mm]", 1000.0),
    ("max_torso_tilt_deg", "max tilt [deg]", 1.0),
    ("single_support_s", "one foot [s]", 1.0),
)


def _summary_columns(runs: Sequence[tuple[str, Mapping[str, Any]]]) -> tuple[list[str], list[list[Any]]]:
    chains: list[str] = []
    for _, m in runs:
        for c in m.get("chains") or {}:
            if c not in chains:
                chains.append(c)
    chains.sort(key=lambda c: (CHAIN_ORDER.index(c) if c in CHAIN_ORDER else 99, c))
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


def _cell(value: Any) -> str:
    if value is None:
        return "-"
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, float):
        if not math.isfinite(value):
            return "-"
        return f"{value:.1f}" if abs(value) >= 100 else f"{value:.2f}"
    return str(value)


def format_table(runs: Sequence[tuple[str, Mapping[str, Any]]]) -> str:
    """A fixed-width text table of several runs' metrics (columns as in ``summary.md``):
    run, solver, gain, rms/max error per chain [mm], fell, limit + velocity violations,
    tick median/p99 [us]."""
    header, rows = _summary_columns(runs)
    cells = [header, *[[_cell(v) for v in row] for row in rows]]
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
    for chain in _chains(log):
        points = np.asarray(log.targets[chain], dtype=np.float64).reshape(-1, 3)
        points = points[np.isfinite(points).all(axis=1)]
        length = float(np.linalg.norm(np.diff(points, axis=0), axis=1).sum()) if len(points) > 1 else 0.0
        if length > best_length:
            best, best_length = chain, length
    return best


def write_summary(
    runs: Sequence[tuple[str, Mapping[str, Any]]],
    out_dir: Path | str,
    *,
    logs: Sequence[tuple[str, RunLog]] | None = None,
    links: Sequence[tuple[str, str]] = (),
    title: str = "naoteleop runs",
    figures: Sequence[tuple[str, str]] = (),
) -> Path:
    """Write ``summary.json``, ``summary.md`` and ``index.html`` for several runs.

    ``links``: [(text, relative href)] listed on the page under the table (e.g. other summaries).

    Args:
        runs: [(run name, its metrics)]; each run's report is expected in ``out_dir/<name>/``
            (``index.html`` links ``<name>/index.html``).
        out_dir: folder to write into (created).
        title: the page's heading (e.g. the motion the runs share).
        figures: [(relative PNG path, caption)] shown on the page above the table.
        logs: optional [(run name, RunLog)] of runs of the same motion: adds one comparison
            figure per chain (:func:`plot_comparison`, ``compare_<chain>.png``) to the page.

    Returns:
        the ``index.html`` path.
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    write_json({"runs": [{"name": name, "metrics": m} for name, m in runs]}, out / "summary.json")
    header, rows = _summary_columns(runs)
    md = [
        "| " + " | ".join(header) + " |",
        "|" + "|".join("---" if i == 0 else "---:" for i in range(len(header))) + "|",
    ]
    md += ["| " + " | ".join(_cell(v).replace("|", "\\|") for v in row) + " |" for row in rows]
    (out / "summary.md").write_text(f"# {title}\n\n" + "\n".join(md) + "\n", "utf8")

    head = "".join(f"<th>{html.escape(h)}</th>" for h in header)
    body_rows = []
    for (name, _), row in zip(runs, rows, strict=True):
        link = f'<a href="{html.escape(name, quote=True)}/index.html">{html.escape(name)}</a>'
        tds = [f'<td class="name">{link}</td>'] + [
            f"<td{' class=num' if isinstance(v, (int, float)) and not isinstance(v, bool) else ''}>"
            f"{html.escape(_cell(v))}</td>"
            for v in row[1:]
        ]
        body_rows.append("<tr>" + "".join(tds) + "</tr>")
    body = "".join(_figure(src, caption) for src, caption in figures)
    body += (
        '<p class="muted">One row per run; click a run for its plots. Errors in millimetres, tick '
        'times in microseconds. Machine-readable: <a href="summary.json">summary.json</a>, '
        '<a href="summary.md">summary.md</a>.</p>\n'
        f'<div class="wide"><table>\n<tr>{head}</tr>\n' + "\n".join(body_rows) + "\n</table></div>"
    )
    if links:
        items = "".join(
            f'<li><a href="{html.escape(href, quote=True)}">{html.escape(text)}</a></li>'
            for text, href in links
        )
        body += f"\n<h2>See also</h2>\n<ul>{items}</ul>"
    chains: list[str] = []
    for _, log in logs or ():
        if len(log.times):
            chains += [c for c in _chains(log) if c not in chains]
    comparison = []
    for chain in sorted(chains, key=lambda c: (CHAIN_ORDER.index(c) if c in CHAIN_ORDER else 99, c)):
        png = plot_comparison(
            [(n, lg) for n, lg in logs or () if len(lg.times)],
            chain,
            out / f"compare_{chain}.png",
            title="" if title == "naoteleop runs" else title,
        )
        caption = f"{chain}: all runs against the reference"
        comparison.append(_figure(png.name, caption))
    if comparison:
        body += "\n<h2>Comparison</h2>\n" + "\n".join(comparison)
    index = out / "index.html"
    index.write_text(_page(title, body), "utf8")
    return index
