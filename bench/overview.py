"""The README's headline figures, gathered from the other bench scripts' results
(``bench/results/*.json``) into ``bench/results/overview.md``; ``make figures`` runs it after them.

    .venv/bin/python bench/overview.py

A figure whose result file is missing shows as "-" with the script to run.
"""

from __future__ import annotations

import json
import sys
from typing import Any

import figures


def _load(name: str) -> dict[str, Any] | None:
    path = figures.RESULTS / f"{name}.json"
    return json.loads(path.read_text()) if path.is_file() else None


def _date(record: dict[str, Any] | None) -> str:
    if record is None:
        return "-"
    if "date_utc" in record:
        return str(record["date_utc"])[:10]
    return str(record.get("machine", {}).get("date", "-"))[:10]


def rows() -> list[tuple[str, str, str]]:
    out: list[tuple[str, str, str]] = []
    ik = _load("ik_step")
    if ik is not None:
        chains = ik["figures"]["chains"].values()
        dq = sorted(c["dq_us"] for c in chains)
        mat = sorted(c["matrix_us"] for c in chains)
        ratio = sorted(c["dq_over_peer"] for c in chains)
        out.append(("one IK step, dq / matrix [us]", f"{dq[0]:.1f}-{dq[-1]:.1f} / {mat[0]:.0f}-{mat[-1]:.0f}",
                    f"ik_step ({_date(ik)})"))  # fmt: skip
        out.append(
            ("dq step / DQRobotics' own controller step", f"{ratio[0]:.2f}-{ratio[-1]:.2f}x", "ik_step")
        )
    else:
        out.append(("one IK step", "-", "run bench/run.py --write"))
    tb = _load("teleop_bench")
    if tb is not None:
        tick = tb.get("tick", {})
        ratio = tb.get("ratio_ours_over_peer", {})
        for solver in ("dq", "matrix", "wb"):
            if solver in tick:
                vs = f", {ratio[solver]['vs_solve']:.1f}x placo's whole-body step" if solver in ratio else ""
                out.append((f"controller tick, {solver}: median [us]", f"{tick[solver]['median_us']:.0f}{vs}",
                            f"teleop_bench ({_date(tb)})"))  # fmt: skip
        demo = tb.get("demo", {})
        if "peak_rss_mb" in demo:
            out.append(("`naoteleop demo` peak RSS [MB]", f"{demo['peak_rss_mb']:.0f}", "teleop_bench"))
    else:
        out.append(("controller tick", "-", "run bench/teleop_bench.py --write"))
    ex = _load("experiments")
    if ex is not None:
        runs = ex["figures"]["runs"]
        raises = [r for r in runs if r["name"] != "stand"]
        margins = [r["min_com_margin_m"] for r in raises if r.get("min_com_margin_m") is not None]
        tilts = [r["max_torso_tilt_deg"] for r in raises if r.get("max_torso_tilt_deg") is not None]
        fell = sum(1 for r in runs if r["fell"])
        if margins and tilts:
            out.append(("leg-raise experiments: smallest CoM margin [mm] / largest tilt [deg]",
                        f"{1000 * min(margins):.1f} / {max(tilts):.2f} ({fell} of {len(runs)} runs fell)",
                        f"experiments ({_date(ex)})"))  # fmt: skip
    else:
        out.append(("balance experiments", "-", "run bench/experiments_table.py --write"))
    hf = _load("hostile_files")
    if hf is not None:
        big = hf["figures"]["bvh_large"]
        out.append((f"loading a {big['file_mb']:.0f} MiB BVH: peak RSS [MB] / time [s]",
                    f"{big['ours']['peak_rss_mb']:.0f} / {big['ours']['wall_s']:.1f}",
                    f"hostile_files ({_date(hf)})"))  # fmt: skip
        bomb = hf["figures"]["bag_zstd_bomb_lying"]
        out.append(("an 82 KB zstd bomb (2.5 GiB) in a bag: refused in [s], peak RSS [MB]",
                    f"{bomb['wall_s']:.2f}, {bomb['peak_rss_mb']:.0f}", "hostile_files"))  # fmt: skip
    else:
        out.append(("hostile files", "-", "run bench/hostile_files.py --write"))
    return out


def main() -> int:
    table = figures.table(("figure", "value", "from bench/results/"), rows())
    text = (
        "Headline figures, each from the named result file (the tables below and bench/README.md"
        " give them in full).\n\n" + table + "\n"
    )
    (figures.RESULTS / "overview.md").parent.mkdir(parents=True, exist_ok=True)
    (figures.RESULTS / "overview.md").write_text(text)
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
