"""The ``naoteleop`` command line.

Each sub-command imports what it needs only when it runs, so ``naoteleop --help`` is fast and
needs no optional dependency. Errors of the project (:class:`NaoTeleopError`) print one line
and exit with status 2; a run in which the robot fell exits with status 3 (one line on stderr
says when and why); Ctrl-C exits with 130.

The package: :mod:`~naoteleop.cli.parser` (sub-commands and options),
:mod:`~naoteleop.cli.runs` (one run from the options: config, robot, view, report),
:mod:`~naoteleop.cli.commands` (the sub-commands), :mod:`~naoteleop.cli.preflight` (extras and
output paths checked first). The names below stay importable from ``naoteleop.cli``.
"""

from __future__ import annotations

import sys
from collections.abc import Sequence

from naoteleop.cli.commands import COMMANDS
from naoteleop.cli.parser import (
    DEMO_MOTIONS,
    DEMO_PRESETS,
    DEMO_SOLVERS,
    EXPERIMENTS_HELP,
    SOLVERS,
    build_parser,
)
from naoteleop.cli.preflight import preflight, required_extras
from naoteleop.cli.runs import FELL_STATUS, check_out_dir, teleoperate
from naoteleop.errors import NaoTeleopError

__all__ = [
    "COMMANDS",
    "DEMO_MOTIONS",
    "DEMO_PRESETS",
    "DEMO_SOLVERS",
    "EXPERIMENTS_HELP",
    "FELL_STATUS",
    "SOLVERS",
    "build_parser",
    "check_out_dir",
    "main",
    "preflight",
    "required_extras",
    "teleoperate",
]


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        preflight(args)
        return COMMANDS[args.command](args)
    except NaoTeleopError as exc:
        print(f"naoteleop {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"naoteleop {args.command}: interrupted", file=sys.stderr)
        return 130
    finally:
        live = getattr(args, "live_view", None)
        if live is not None:
            live.close()
