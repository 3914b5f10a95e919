"""The balance experiments on the MuJoCo NAO (``naoteleop experiment``), every experiment with every
solver: falls, the smallest CoM margin, the largest torso tilt, time on one foot.

    .venv/bin/python bench/experiments_table.py [--solvers dq matrix wb] [--json] [--write]

``--write`` writes ``bench/results/experiments.{json,md}`` (``make figures``). About 3 s a run.
"""

from __future__ import annotations

import argparse
import json
import sys
from typing import Any

import figures  # bench/figures.py: --write

from naoteleop.experiments import EXPERIMENTS, run_experiment


def _f(value: Any, scale: float = 1.0, digits: int = 1) -> str:
    return "-" if value is None else f"{scale * float(value):.{digits}f}"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--solvers", nargs="+", default=["dq", "matrix", "wb"], help="default: dq matrix wb")
    parser.add_argument("--json", action="store_true", help="print JSON")
    parser.add_argument("--write", action="store_true", help="write bench/results/experiments.{json,md}")
    args = parser.parse_args(argv)
    started = figures.now()
    runs = []
    for name in EXPERIMENTS:
        for solver in args.solvers:
            print(f"{name} / {solver} ...", file=sys.stderr, flush=True)
            runs.append(run_experiment(name, backend="mujoco", solver=solver))
    rows = [
        (
            m["name"], m["solver"], "yes" if m["fell"] else "no", _f(m.get("min_com_margin_m"), 1000),
            _f(m.get("max_torso_tilt_deg"), 1, 2), _f(m.get("single_support_s"), 1, 2),
            _f(m.get("swing_above_3cm_s"), 1, 2), _f(m.get("max_foot_clearance_m"), 1000),
            str(int(m.get("limit_violations", 0)) + int(m.get("rate_violations", 0))),
        )
        for m in runs
    ]  # fmt: skip
    header = (
        "experiment", "solver", "fell", "min CoM margin [mm]", "max torso tilt [deg]", "one foot [s]",
        "swing sole > 3 cm [s]", "max sole clearance [mm]", "violations",
    )  # fmt: skip
    md = (
        "`naoteleop experiment NAME --backend mujoco --solver SOLVER`: the support state machine and"
        " the balancer alone (no human input); margin and tilt as the simulator measures them.\n\n"
        + figures.table(header, rows)
    )
    print(json.dumps(runs, indent=2, default=str) if args.json else md)
    if args.write:
        figures.write("experiments", {"runs": runs}, md, started=started)
    return 0


if __name__ == "__main__":
    sys.exit(main())
