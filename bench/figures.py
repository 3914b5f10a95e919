"""What every bench script's ``--write`` does: ``bench/results/NAME.json`` (the raw figures, with the
machine, the date and the command) and ``bench/results/NAME.md`` (the table a reader sees, with a
line naming the machine and the date). ``bench/render.py`` copies the .md files into the READMEs'
``<!-- bench:NAME -->`` regions; ``make figures`` runs every script with ``--write``, then it.
"""

from __future__ import annotations

import datetime
import json
import math
import os
import platform
import subprocess
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parent.parent
RESULTS = ROOT / "bench" / "results"


def machine() -> dict[str, Any]:
    """The machine a figure was measured on: CPU, cores, load average, OS, Python, numpy, commit."""
    cpu = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    try:
        import numpy

        numpy_version = numpy.__version__
    except ImportError:  # pragma: no cover - numpy is a core dependency
        numpy_version = ""
    try:
        commit = subprocess.run(
            ["git", "-C", str(ROOT), "rev-parse", "--short", "HEAD"],
            capture_output=True,
            text=True,
            check=False,
        ).stdout.strip()
        changed = subprocess.run(  # the project's sources differ from that commit: say so
            ["git", "-C", str(ROOT), "status", "--porcelain", "--untracked-files=no", "--",
             "naoteleop", "tests", "bench/*.py"],
            capture_output=True, text=True, check=False,
        ).stdout.strip()  # fmt: skip
        if commit and changed:
            commit += " + uncommitted changes"
    except OSError:
        commit = ""
    load = os.getloadavg() if hasattr(os, "getloadavg") else (math.nan,) * 3
    return {
        "cpu": cpu,
        "cores": os.cpu_count(),
        "load_average_1_5_15": [round(x, 2) for x in load],
        "os": f"{platform.system()} {platform.release()} {platform.machine()}",
        "python": platform.python_version(),
        "numpy": numpy_version,
        "commit": commit,
    }


def _jsonable(value: Any) -> Any:
    if isinstance(value, dict):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_jsonable(v) for v in value]
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if hasattr(value, "item"):  # numpy scalars
        return _jsonable(value.item())
    return value


def table(header: Sequence[str], rows: Sequence[Sequence[object]]) -> str:
    """A markdown table."""
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(str(c) for c in row) + " |" for row in rows]
    return "\n".join(lines)


def write(name: str, figures: dict[str, Any], markdown: str, *, started: datetime.datetime) -> Path:
    """Write ``bench/results/NAME.json`` and ``NAME.md``; returns the .md path.

    Args:
        name: the region name (``<!-- bench:NAME -->``).
        figures: the raw figures (JSON-able; NaN and inf become null).
        markdown: the table (and any notes) to show; a line with the machine, the date and the
            command is added under it.
        started: when the measurement started (UTC).
    """
    RESULTS.mkdir(parents=True, exist_ok=True)
    info = machine()
    command = " ".join([f"python bench/{Path(sys.argv[0]).name}", *sys.argv[1:]])
    record = {
        "name": name,
        "date_utc": started.strftime("%Y-%m-%dT%H:%M:%SZ"),
        "command": command,
        "machine": info,
        "figures": _jsonable(figures),
    }
    (RESULTS / f"{name}.json").write_text(json.dumps(record, indent=2) + "\n")
    load = "/".join(f"{x:g}" for x in info["load_average_1_5_15"])
    footer = (
        f"\n\n*`{command}`, {started.strftime('%Y-%m-%d %H:%M')} UTC, commit {info['commit'] or '?'};"
        f" {info['cpu']}, {info['cores']} cores (load average {load}), Python {info['python']}.*"
    )
    path = RESULTS / f"{name}.md"
    path.write_text(markdown.rstrip("\n") + footer + "\n")
    print(f"wrote {path.relative_to(ROOT)} and {name}.json", file=sys.stderr)
    return path


def now() -> datetime.datetime:
    """The current UTC time (pass it to :func:`write` as ``started``)."""
    return datetime.datetime.now(datetime.UTC)
