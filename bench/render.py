"""Copy the benchmark tables into the READMEs.

Each bench script, run with ``--write``, leaves ``bench/results/NAME.json`` (raw figures, with the
machine and the date) and ``bench/results/NAME.md`` (the table a reader sees). This script replaces
every region of ``README.md`` and ``bench/README.md`` that reads

    <!-- bench:NAME -->
    ...
    <!-- /bench:NAME -->

with the current ``bench/results/NAME.md``, so no figure in a README is typed by hand.
``--check`` only reports regions that are out of date or name a missing result (exit 1).
"""

from __future__ import annotations

import argparse
import re
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
RESULTS = ROOT / "bench" / "results"
DOCUMENTS = (ROOT / "README.md", ROOT / "bench" / "README.md")
REGION = re.compile(r"(<!-- bench:(?P<name>[\w.-]+) -->\n)(?P<body>.*?)(<!-- /bench:(?P=name) -->)", re.S)


def render(text: str, results: Path = RESULTS) -> tuple[str, list[str]]:
    """The text with every bench region filled in, and the names whose result file is missing."""
    missing: list[str] = []

    def fill(match: re.Match[str]) -> str:
        name = match.group("name")
        table = results / f"{name}.md"
        if not table.is_file():
            missing.append(name)
            return match.group(0)
        body = table.read_text().rstrip("\n") + "\n"
        return match.group(1) + body + match.group(4)

    return REGION.sub(fill, text), missing


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument(
        "--check", action="store_true", help="report stale or missing regions, change nothing"
    )
    args = parser.parse_args(argv)
    status = 0
    for document in DOCUMENTS:
        if not document.is_file():
            continue
        old = document.read_text()
        new, missing = render(old)
        for name in missing:
            print(
                f"{document.relative_to(ROOT)}: no bench/results/{name}.md"
                " (run its bench script with --write)"
            )
            status = 1
        if new != old:
            if args.check:
                print(f"{document.relative_to(ROOT)}: figures out of date (run bench/render.py)")
                status = 1
            else:
                document.write_text(new)
                print(f"{document.relative_to(ROOT)}: figures updated")
    return status


if __name__ == "__main__":
    sys.exit(main())
