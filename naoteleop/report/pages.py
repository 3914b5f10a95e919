"""The HTML pages of a report: a run's (:func:`write_report`), a balance experiment's
(:func:`write_experiment_report`) and several runs' (:func:`write_summary`, with ``summary.json``
and ``summary.md``). Each page is self-contained (inline CSS, PNGs beside it)."""

from __future__ import annotations

import html
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from naoteleop.report.metrics import chain_order, chains_of, compute_metrics, jsonable, write_json
from naoteleop.report.plots import plot_comparison, plot_experiment, write_plots
from naoteleop.report.tables import display_rows, flatten, format_cell, format_value, summary_columns
from naoteleop.runlog import RunLog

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


def _kv_table(rows: Sequence[tuple[str, Any]]) -> str:
    cells = "".join(
        f"<tr><th>{html.escape(k)}</th>"
        f"<td{' class=num' if isinstance(v, (int, float)) and not isinstance(v, bool) else ''}>"
        f"{html.escape(format_cell(v) if isinstance(v, float) else format_value(v))}</td></tr>\n"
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
                f"<td class=num>{html.escape(format_cell(None if v.get(k) is None else 1000.0 * v[k]))}</td>"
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
    parts.append("<h2>Metrics</h2>\n" + _kv_table(flatten(metrics)))
    run_only = {k: v for k, v in jsonable(run.meta).items() if k not in metrics}
    if run_only:
        parts.append("<h2>Run</h2>\n" + _kv_table(flatten(run_only)))
    index = out / "index.html"
    index.write_text(_page(title, "\n".join(parts)), "utf8")
    return index


def write_experiment_report(
    name: str, metrics: Mapping[str, Any], series: Mapping[str, Any], out_dir: Path | str
) -> Path:
    """The page of a scripted balance experiment, like a run's: its table (:func:`format_table`),
    the time plot (:func:`plot_experiment`) and every metric. Returns the ``index.html`` path."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    png = plot_experiment(series, out / "experiment.png", title=name)
    header, rows = summary_columns([(name, metrics)])
    head = "".join(f"<th>{html.escape(h)}</th>" for h in header)
    cells = "".join(f"<td>{html.escape(format_cell(v))}</td>" for v in rows[0])
    body = "\n".join(
        [
            '<p class="muted">Raw numbers (SI units): <a href="metrics.json">metrics.json</a>, '
            "time series: timeseries.npz. Below, distances in millimetres, angles in degrees.</p>",
            f'<div class="wide"><table>\n<tr>{head}</tr>\n<tr>{cells}</tr>\n</table></div>',
            "<h2>Plots</h2>",
            _figure(png.name, "Torso tilt, CoM margin and swing-sole height over time"),
            "<h2>Metrics</h2>\n" + _kv_table(flatten(jsonable(metrics))),
        ]
    )
    index = out / "index.html"
    index.write_text(_page(f"{name} (balance experiment)", body), "utf8")
    return index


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
    header, rows = summary_columns(runs)
    md = [
        "| " + " | ".join(header) + " |",
        "|" + "|".join("---" if i == 0 else "---:" for i in range(len(header))) + "|",
    ]
    md += ["| " + " | ".join(format_cell(v).replace("|", "\\|") for v in row) + " |" for row in rows]
    (out / "summary.md").write_text(f"# {title}\n\n" + "\n".join(md) + "\n", "utf8")

    head = "".join(f"<th>{html.escape(h)}</th>" for h in header)
    body_rows = []
    for (name, _), row in zip(runs, rows, strict=True):
        link = f'<a href="{html.escape(name, quote=True)}/index.html">{html.escape(name)}</a>'
        tds = [f'<td class="name">{link}</td>'] + [
            f"<td{' class=num' if isinstance(v, (int, float)) and not isinstance(v, bool) else ''}>"
            f"{html.escape(format_cell(v))}</td>"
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
            chains += [c for c in chains_of(log) if c not in chains]
    comparison = []
    for chain in sorted(chains, key=chain_order):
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
