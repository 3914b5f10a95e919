"""The README's results table from ``naoteleop demo``: every run's effector errors, falls and
limit violations, read from the demo's ``summary.json``.

    .venv/bin/python bench/demo_table.py [--run] [--out out/demo] [--write]

``--run`` first runs ``naoteleop demo --out OUT`` (the MuJoCo NAO; a few minutes) and records
how long it took; without it the table is made from the demo already in OUT. ``--write`` writes
``bench/results/demo.{json,md}`` (the README's ``<!-- bench:demo -->`` region; ``make figures``).
"""

from __future__ import annotations

import argparse
import datetime
import json
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import figures  # bench/figures.py: --write

CHAINS = ("LArm", "RArm", "LLeg", "RLeg")


def run_demo(out: Path) -> float:
    """Run ``naoteleop demo --out OUT`` with this interpreter; returns the wall time [s]."""
    started = time.perf_counter()
    subprocess.run(
        [sys.executable, "-m", "naoteleop.cli", "demo", "--out", str(out)],
        check=True,
        stdout=subprocess.DEVNULL,
    )
    return time.perf_counter() - started


def _mm(value: float | None) -> str:
    return "-" if value is None else f"{1000 * value:.1f}"


def rows(summary: dict[str, Any]) -> list[tuple[str, ...]]:
    """One row per run: motion, solver and gains, RMS / max error per chain [mm], fell, violations."""
    out = []
    for run in summary["runs"]:
        m = run["metrics"]
        motion = run["name"].split("/")[0]
        gains = f"{m.get('solver', '?')}, K = {m.get('gain', float('nan')):g} /s"
        if m.get("damping"):  # the dq solver's damping k; the others have none
            gains += f", k = {m['damping']:g} m"
        errors = [
            f"{_mm(m['chains'][c].get('rms_error_m'))} / {_mm(m['chains'][c].get('max_error_m'))}"
            if c in m.get("chains", {})
            else "-"
            for c in CHAINS
        ]
        violations = int(m.get("limit_violations", 0)) + int(m.get("velocity_violations", 0))
        out.append((motion, gains, *errors, "yes" if m.get("fell") else "no", str(violations)))
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--run", action="store_true", help="run naoteleop demo first (a few minutes)")
    parser.add_argument(
        "--out", type=Path, default=Path("out/demo"), help="the demo's folder (default out/demo)"
    )
    parser.add_argument("--write", action="store_true", help="write bench/results/demo.{json,md}")
    args = parser.parse_args(argv)
    started = figures.now()
    wall = run_demo(args.out) if args.run else None
    path = args.out / "summary.json"
    if not path.is_file():
        parser.error(f"{path} does not exist: run `naoteleop demo --out {args.out}` or pass --run")
    summary = json.loads(path.read_text())
    if wall is None:  # the table describes the demo that was run, not this script's start
        started = datetime.datetime.fromtimestamp(path.stat().st_mtime, datetime.UTC)
    header = (
        "motion",
        "solver, gains",
        "left arm",
        "right arm",
        "left leg",
        "right leg",
        "fell",
        "violations",
    )
    table = figures.table(header, rows(summary))
    n = len(summary["runs"])
    fell = sum(1 for r in summary["runs"] if r["metrics"].get("fell"))
    note = (
        f"`naoteleop demo` ({n} runs on the MuJoCo NAO{f', {wall:.0f} s' if wall is not None else ''}):"
        " effector error at the measured joints against its target, RMS / max [mm], while tracking;"
        f" {fell} of {n} runs fell; violations = commands outside the joint or velocity limits."
    )
    print(note + "\n\n" + table)
    if args.write:
        figures.write("demo", {"wall_s": wall, "summary": summary}, note + "\n\n" + table, started=started)
    return 0


if __name__ == "__main__":
    sys.exit(main())
