"""The plots of a report, like the seed's figures 4.2-4.9: trajectories, errors, balance, joints,
tick times, several runs compared, a balance experiment.

matplotlib is imported lazily inside the plotting functions; figures are drawn with the Agg canvas
without pyplot (no global backend switch, safe beside a GUI)."""

from __future__ import annotations

import gc
import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from naoteleop.errors import DependencyMissingError
from naoteleop.nao import FloatArray
from naoteleop.report.metrics import chain_errors, chains_of
from naoteleop.runlog import RunLog

SUPPORT_COLOURS = {"double": "tab:green", "left": "tab:blue", "right": "tab:orange"}
#: The views of the seed's trajectory figures: (title, horizontal axis, vertical axis), torso frame.
VIEWS = (("front (y-z)", 1, 2), ("side (x-z)", 0, 2), ("top (x-y)", 0, 1))
_AXIS = "xyz"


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
    for chain in chains_of(run):
        if _has_data(run.reached[chain]) or _has_data(run.targets[chain]):
            out.append(
                (
                    f"{chain}: effector trajectory vs reference (front, side, top views)",
                    plot_trajectory(run, chain, out_dir / f"trajectory_{chain}.png"),
                )
            )
    if chains_of(run):
        out.append(("Effector error norm over time", plot_errors(run, out_dir / "error_norm.png")))
    if _has_data(run.com_xy) or _has_data(run.com_margin_m):
        out.append(("CoM projection, support polygon and margin", plot_balance(run, out_dir / "balance.png")))
    if len(run.joint_names):
        out.append(("Joint commands vs measured", plot_joints(run, out_dir / "joints.png")))
    if _has_data(run.tick_us):
        out.append(("Controller tick time", plot_tick_histogram(run, out_dir / "tick_time.png")))
    return out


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
