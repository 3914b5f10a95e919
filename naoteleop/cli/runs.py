"""One teleoperation run from the command line's options: the controller's configuration, the
robot, the live view, the bag recorder, the report and the exit status of a fall."""

from __future__ import annotations

import argparse
import os
import sys
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any

from naoteleop.errors import InvalidInputError

if TYPE_CHECKING:
    from naoteleop.controller import ControllerConfig, FrameFeed
    from naoteleop.robots.base import Robot
    from naoteleop.runlog import RunLog
    from naoteleop.skeleton import Motion
    from naoteleop.view.server import LiveView


def progress_printer(label: str, enabled: bool) -> Callable[[int, int], None] | None:
    if not enabled or not sys.stderr.isatty():
        return None

    def show(done: int, total: int) -> None:
        width = 30
        filled = int(width * done / max(total, 1))
        end = "\n" if done >= total else ""
        sys.stderr.write(
            f"\r{label} [{'#' * filled}{'.' * (width - filled)}] {100 * done // max(total, 1):3d}%{end}"
        )
        sys.stderr.flush()

    return show


def controller_config(args: argparse.Namespace) -> ControllerConfig:
    from naoteleop.controller import ControllerConfig

    fraction = 0.9
    if getattr(args, "backend", None) == "naoqi":  # NAOqi moves at most max_speed of each limit
        fraction = min(fraction, float(args.max_speed))
    return ControllerConfig(
        velocity_fraction=fraction,
        solver=args.solver,
        gain=args.gain,
        damping=args.damping,
        preset=args.preset,
        rate_hz=args.rate,
        feed_forward=not args.no_feed_forward,
        balance=not args.no_balance,
        mirror=args.mirror,
        look_ahead=not getattr(args, "no_look_ahead", False),
    )


def check_solver_backend(args: argparse.Namespace) -> None:
    """``--solver naoqi`` is the robot's own IK: only a NAOqi robot has it."""
    if getattr(args, "solver", None) == "naoqi" and getattr(args, "backend", None) != "naoqi":
        raise InvalidInputError(
            f"--solver naoqi needs --backend naoqi (the robot's own ALMotion.setPositions), "
            f"not --backend {args.backend}; use --solver matrix or dq there"
        )


def confirm_fingerprint(presented: str) -> bool:
    """Ask on an interactive terminal whether to trust a robot's certificate (SSH-style)."""
    if not (sys.stdin.isatty() and sys.stderr.isatty()):
        return False
    sys.stderr.write(
        f"The robot presents a certificate with fingerprint\n  {presented}\nCompare it with the one "
        "the robot shows. Trust it and remember it? [y/N] "
    )
    sys.stderr.flush()
    return sys.stdin.readline().strip().lower() in ("y", "yes")


def make_run_robot(args: argparse.Namespace) -> Robot:
    from naoteleop.robots.base import make_robot

    check_solver_backend(args)
    if args.backend == "naoqi":
        if not args.url:
            raise InvalidInputError(
                "--backend naoqi needs --url tcp://HOST:PORT (NAO's default port is 9559)"
            )
        return make_robot(
            "naoqi", url=args.url, user=args.user, token=args.token, fraction_max_speed=args.max_speed,
            trust_fingerprint=getattr(args, "trust_fingerprint", None), confirm=confirm_fingerprint,
        )  # fmt: skip
    return make_robot(args.backend)


def live_view(args: argparse.Namespace, label: str) -> LiveView | None:
    """The :class:`naoteleop.view.server.LiveView` that ``--view`` asks for (kept in ``args`` so
    that the runs of one command share it), or None."""
    spec = getattr(args, "view", None)
    if spec is None:
        return None
    live = getattr(args, "live_view", None)
    if live is None:
        from naoteleop.view.server import serve_live

        note = ""
        if not getattr(args, "realtime", False) and getattr(args, "backend", "") != "naoqi":
            note = " (not --realtime: the simulation runs as fast as it can)"
        live = serve_live(spec, label, note)
        args.live_view = live
    return live


def teleoperate(
    motion: Motion | FrameFeed, args: argparse.Namespace, out: Path, label: str, record: Path | None = None
) -> RunLog:
    """Run ``motion`` with the options of ``args`` and write the report in ``out`` (and the
    view's recording, ``out/view.npz``); returns the :class:`~naoteleop.runlog.RunLog` with its
    metrics set."""
    from naoteleop import controller, report
    from naoteleop.view.capture import Recorder, chained

    check_out_dir(out)
    config = controller_config(args)
    live = live_view(args, label)
    robot = make_run_robot(args)  # first: a refused connection must not leave an empty bag behind
    recorder = None
    if record is not None:
        from naoteleop.record import BagRecorder

        try:
            recorder = BagRecorder(record)
        except BaseException:
            robot.close()
            raise
    viewed = Recorder(robot)
    if live is not None:
        live.attach(robot, label)
        if getattr(args, "view_wait", False) and not getattr(args, "view_waited", False):
            print(f"view: waiting for a browser at {live.url}", file=sys.stderr, flush=True)
            live.wait_for_browser()
            args.view_waited = True
    try:
        options = controller.RunOptions(
            realtime=args.realtime,
            progress=progress_printer(label, not args.quiet),
            recorder=recorder,
            on_tick=chained(viewed, live),
            log_dir=out / "timeseries",  # every tick, one .npy per column (numpy.load)
        )
        if controller.plans_arms(motion, config) and not args.quiet and sys.stderr.isatty():  # as progress
            print(f"{label}: planning the arms with the whole clip in view ...", file=sys.stderr, flush=True)
        log = controller.run(motion, robot, config, options)
    finally:
        if recorder is not None:
            recorder.close()
    log.metrics = controller.run_metrics(log)
    log.meta["title"] = label
    report.write_report(log, out)
    viewed.save(out, {"title": label, "backend": log.meta.get("backend"), "source": motion.source})
    return log


def print_run(label: str, metrics: Mapping[str, Any], out: Path) -> None:
    from naoteleop import report

    print(report.format_table([(label, metrics)]))
    print(f"report: {out / 'index.html'}")


FELL_STATUS = 3
"""Exit status of a run in which the robot fell."""


def fall_status(metrics: Mapping[str, Any]) -> int:
    """0, or :data:`FELL_STATUS` after one line on stderr if the robot fell."""
    if not metrics.get("fell"):
        return 0
    at = metrics.get("fell_at_s")
    when = f" at t = {at:.2f} s" if isinstance(at, (int, float)) else ""
    print(f"naoteleop: the robot fell{when}: {metrics.get('fall_reason', 'fall detected')}", file=sys.stderr)
    return FELL_STATUS


def check_out_dir(path: Path, flag: str = "--out") -> Path:
    """Make sure ``path`` is (or can become) a writable folder, before the run starts."""
    if path.exists() and not path.is_dir():
        raise InvalidInputError(f"{flag} {path} is a file, not a folder; give a folder for the report")
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise InvalidInputError(f"{flag} {path}: cannot create the folder ({exc.strerror})") from exc
    if not os.access(path, os.W_OK):
        raise InvalidInputError(f"{flag} {path}: the folder is not writable")
    return path
