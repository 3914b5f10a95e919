"""The ``naoteleop`` command line.

Each sub-command imports what it needs only when it runs, so ``naoteleop --help`` is fast and
needs no optional dependency. Errors of the project (:class:`NaoTeleopError`) print one line
and exit with status 2; a run in which the robot fell exits with status 3 (one line on stderr
says when and why); Ctrl-C exits with 130.
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import time
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

from naoteleop.errors import InvalidInputError, NaoTeleopError

EXPERIMENTS_HELP = (
    "stand, left-leg-raise, right-leg-raise (scripted balance experiments) or a synthetic motion "
    "run through the whole pipeline: right-arm-raise, left-arm-raise, both-arms, ..."
)
DEMO_MOTIONS: tuple[str, ...] = ("right-arm-raise", "both-arms", "left-leg-raise")
SOLVERS: tuple[str, ...] = ("dq", "matrix", "wb", "naoqi")  # naoteleop.controller.SOLVERS (not imported)
DEMO_SOLVERS: tuple[str, ...] = ("matrix", "dq", "wb")
DEMO_PRESETS: tuple[str, ...] = ("seed", "low")


def _positive_float(text: str) -> float:
    """argparse type: a finite number > 0 (argparse's error then names the flag)."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
    if not (math.isfinite(value) and value > 0):
        raise argparse.ArgumentTypeError(f"must be a number > 0, got {text}")
    return value


def _non_negative_float(text: str) -> float:
    """argparse type: a finite number >= 0."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
    if not (math.isfinite(value) and value >= 0):
        raise argparse.ArgumentTypeError(f"must be a number >= 0, got {text}")
    return value


def _fraction(text: str) -> float:
    """argparse type: a number in (0, 1]."""
    value = _positive_float(text)
    if value > 1.0:
        raise argparse.ArgumentTypeError(f"must be in (0, 1], got {text}")
    return value


def _add_common_run_options(
    p: argparse.ArgumentParser, backends: tuple[str, ...] = ("kinematic", "mujoco", "naoqi")
) -> None:
    p.add_argument(
        "--backend",
        default="kinematic",
        choices=backends,
        help="robot to drive (default: kinematic)",
    )
    p.add_argument(
        "--solver",
        default="dq",
        choices=SOLVERS,
        help="the seed's per-limb IK dq or matrix (with the static balance), the whole-body QP wb, or "
        "naoqi: the robot's own Cartesian control, ALMotion.setPositions, with --backend naoqi only "
        "(default: dq)",
    )
    p.add_argument(
        "--gain",
        type=_non_negative_float,
        default=None,
        metavar="K",
        help="arm IK gain K [1/s] (default: the preset's; the balance keeps its own)",
    )
    p.add_argument(
        "--damping",
        type=_non_negative_float,
        default=None,
        metavar="k",
        help="damping k of the dq solver [m]",
    )
    p.add_argument("--out", type=Path, default=None, metavar="DIR", help="folder for metrics.json and plots")
    _add_view_option(p)


def _add_view_option(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--view",
        default=None,
        metavar="[HOST:]PORT",
        help="serve a live 3-D view of the run at http://127.0.0.1:PORT (another host only when "
        "named; needs naoteleop[view])",
    )
    p.add_argument(
        "--view-wait",
        action="store_true",
        help="with --view: start the run once a browser shows the page",
    )


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="naoteleop",
        description="Teleoperate a NAO humanoid with a human skeleton: retargeting, inverse kinematics "
        "(matrix or dual quaternion), static balance, kinematic/MuJoCo/NAOqi robots.",
    )
    from naoteleop import __version__

    parser.add_argument("--version", action="version", version=f"naoteleop {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    p_exp = sub.add_parser(
        "experiment",
        help="run one of the reference experiments and write DIR/metrics.json",
        description="Run a reference experiment on a backend and write its metrics.",
    )
    p_exp.add_argument("name", metavar="NAME", help=EXPERIMENTS_HELP)
    _add_common_run_options(p_exp, backends=("kinematic", "mujoco"))

    p_run = sub.add_parser(
        "run",
        help="teleoperate a robot with a recorded or synthetic motion",
        description="Feed a motion through retargeting, balance and IK to a robot at a fixed rate, "
        "then write metrics.json, plots and index.html in --out. Simulated backends run as fast as "
        "they can in simulated time; a real robot (or --realtime) keeps to the wall clock.",
    )
    p_run.add_argument(
        "--source",
        required=True,
        metavar="PATH|synthetic:NAME|camera:N",
        help="a BVH file, a ROS 1 .bag, a ROS 2 bag (.mcap or folder), synthetic:NAME "
        "(right-arm-raise, left-arm-raise, both-arms, left-leg-raise, right-leg-raise, stand), "
        "camera:N (a webcam, live) or a video file / image folder (MediaPipe Pose)",
    )
    _add_common_run_options(p_run)
    _add_controller_options(p_run)
    p_run.add_argument(
        "--record",
        type=Path,
        default=None,
        metavar="BAG_DIR",
        help="record a ROS 2 bag: a new folder holding BAG_DIR.mcap and metadata.yaml",
    )
    _add_camera_options(p_run)

    p_replay = sub.add_parser(
        "replay",
        help="re-run a recorded bag through the controller",
        description="Read the skeleton of a bag written by `naoteleop run --record` (or any bag with "
        "openni_tracker tf frames) and run it through the controller again.",
    )
    p_replay.add_argument("bag", type=Path, metavar="BAG", help="bag folder or .mcap file")
    _add_common_run_options(p_replay)
    _add_controller_options(p_replay)

    p_demo = sub.add_parser(
        "demo",
        help="the embedded default: the seed's three experiments with the three solvers and two gain sets",
        description="Run right-arm-raise, both-arms and left-leg-raise with the matrix, dq and wb solvers "
        "at the seed and low gain sets on the MuJoCo NAO; write one report per run and a summary.",
    )
    p_demo.add_argument("--out", type=Path, default=Path("out/demo"), metavar="DIR", help="default: out/demo")
    p_demo.add_argument(
        "--backend", default="mujoco", choices=("kinematic", "mujoco"), help="robot (default: mujoco)"
    )
    _add_view_option(p_demo)

    p_view = sub.add_parser(
        "view",
        help="play a finished run back in the browser (time slider, play/pause)",
        description="Serve a 3-D view of a finished run: a run folder (its view.npz, written by run, "
        "replay, demo and experiment) or a bag written by `naoteleop run --record`.",
    )
    p_view.add_argument("path", type=Path, metavar="RUN_DIR_OR_BAG")
    p_view.add_argument(
        "--serve",
        default="8080",
        metavar="[HOST:]PORT",
        help="where to serve (default: 8080 on 127.0.0.1; another host only when named)",
    )
    p_view.add_argument("--start", type=float, default=0.0, metavar="S", help="first slider position [s]")
    p_view.add_argument(
        "--for", dest="serve_for", type=float, default=None, metavar="S",
        help="stop serving after S seconds (default: until Ctrl-C)",
    )  # fmt: skip

    p_export = sub.add_parser(
        "export-tf",
        help="write a motion as an openni_tracker tf bag (for rosbag play into the ROS graph)",
        description="Write the skeleton of a BVH file, a bag or synthetic:NAME as openni_tracker "
        "publishes it (children head_1 ... right_foot_1 in openni_depth_frame, one tf message per "
        "joint, at the clip's frame times): a ROS 1 bag if OUT ends in .bag, else a ROS 2 MCAP bag.",
    )
    p_export.add_argument("source", metavar="SOURCE", help="a BVH file, a bag or synthetic:NAME")
    p_export.add_argument(
        "bag_out", type=Path, metavar="OUT", help="OUT.bag (ROS 1) or a new folder (ROS 2 MCAP)"
    )
    p_export.add_argument("--user", type=int, default=1, help="openni user number (default: 1)")
    p_export.add_argument(
        "--lead-in",
        type=_non_negative_float,
        default=0.0,
        metavar="S",
        help="hold the first frame S seconds first (the robot takes the first posture; default 0)",
    )
    p_export.add_argument(
        "--camera-distance", type=float, default=2.5, metavar="M", help="person to camera [m] (default 2.5)"
    )
    p_export.add_argument(
        "--camera-height", type=float, default=1.0, metavar="M", help="camera above the floor [m] (default 1)"
    )

    p_virtual = sub.add_parser(
        "virtual-nao",
        help="serve a simulated NAO over the NAOqi protocol (ALMotion, ALMemory, ...)",
        description="Serve ALMotion, ALMemory, ALRobotPosture and ALAutonomousLife with NAOqi's "
        "method names, backed by the kinematic NAO (or MuJoCo with --physics). Ctrl-C stops it.",
    )
    p_virtual.add_argument(
        "--listen",
        default="tcp://127.0.0.1:9559",
        metavar="URL",
        help="where to listen (default: tcp://127.0.0.1:9559; loopback unless told otherwise)",
    )
    p_virtual.add_argument(
        "--physics", action="store_true", help="simulate with MuJoCo instead of kinematics"
    )
    p_virtual.add_argument(
        "--allow-remote",
        action="store_true",
        help="accept a --listen address other than loopback (the virtual NAO is then reachable "
        "from other machines)",
    )
    p_virtual.add_argument(
        "--call-log",
        type=Path,
        default=None,
        metavar="FILE",
        help="when stopping, write every call received to FILE (JSON lines: method, arguments, time)",
    )
    return parser


def _add_controller_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--preset", default="seed", choices=("seed", "low"), help="gain set (default: seed)")
    p.add_argument(
        "--rate", type=_positive_float, default=100.0, metavar="HZ", help="control rate (default: 100)"
    )
    p.add_argument("--realtime", action="store_true", help="keep to the wall clock on a simulator too")
    p.add_argument("--mirror", action="store_true", help="mirror mode: move like the person's mirror image")
    p.add_argument("--no-balance", action="store_true", help="legs follow their targets without balance")
    p.add_argument(
        "--no-feed-forward", action="store_true", help="drop the target-velocity term (the seed's choice)"
    )
    p.add_argument(
        "--url",
        default=None,
        metavar="URL",
        help="NAOqi address for --backend naoqi: tcp://HOST:9559 or tcps://",
    )
    p.add_argument("--user", default=None, help="NAOqi 2.9 user (tcps:// only)")
    p.add_argument("--token", default=None, help="NAOqi 2.9 token or password (tcps:// only)")
    p.add_argument(
        "--trust-fingerprint",
        default=None,
        metavar="SHA256:..",
        help="trust a tcps:// robot met for the first time if its certificate has this fingerprint "
        "(then pinned in ~/.config/naoteleop/known_robots, like SSH's known_hosts)",
    )
    p.add_argument(
        "--max-speed",
        type=_fraction,
        default=0.3,
        metavar="F",
        help="cap on NAOqi's fractionMaxSpeed, in (0, 1] (default: 0.3)",
    )
    p.add_argument("--quiet", action="store_true", help="no progress bar")


def _add_camera_options(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group("camera sources (camera:N, a video file, an image folder)")
    g.add_argument(
        "--preview", action="store_true", help="show the images with the landmarks (needs a display)"
    )
    g.add_argument(
        "--min-visibility",
        type=_fraction,
        default=None,
        metavar="V",
        help="a landmark counts when MediaPipe's visibility is at least V (default: 0.5)",
    )
    g.add_argument("--mirror-image", action="store_true", help="the images are mirrored (a selfie view)")


def _progress_printer(label: str, enabled: bool) -> Callable[[int, int], None] | None:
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


def _controller_config(args: argparse.Namespace) -> Any:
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
    )


def _check_solver_backend(args: argparse.Namespace) -> None:
    """``--solver naoqi`` is the robot's own IK: only a NAOqi robot has it."""
    if getattr(args, "solver", None) == "naoqi" and getattr(args, "backend", None) != "naoqi":
        raise InvalidInputError(
            f"--solver naoqi needs --backend naoqi (the robot's own ALMotion.setPositions), "
            f"not --backend {args.backend}; use --solver matrix or dq there"
        )


def _confirm_fingerprint(presented: str) -> bool:
    """Ask on an interactive terminal whether to trust a robot's certificate (SSH-style)."""
    if not (sys.stdin.isatty() and sys.stderr.isatty()):
        return False
    sys.stderr.write(
        f"The robot presents a certificate with fingerprint\n  {presented}\nCompare it with the one "
        "the robot shows. Trust it and remember it? [y/N] "
    )
    sys.stderr.flush()
    return sys.stdin.readline().strip().lower() in ("y", "yes")


def _robot(args: argparse.Namespace) -> Any:
    from naoteleop.robots.base import make_robot

    _check_solver_backend(args)
    if args.backend == "naoqi":
        if not args.url:
            raise InvalidInputError(
                "--backend naoqi needs --url tcp://HOST:PORT (NAO's default port is 9559)"
            )
        return make_robot(
            "naoqi", url=args.url, user=args.user, token=args.token, fraction_max_speed=args.max_speed,
            trust_fingerprint=getattr(args, "trust_fingerprint", None), confirm=_confirm_fingerprint,
        )  # fmt: skip
    return make_robot(args.backend)


def _live_view(args: argparse.Namespace, label: str) -> Any:
    """The :class:`naoteleop.view.server.LiveView` that ``--view`` asks for (kept in ``args`` so
    that the runs of one command share it), or None."""
    spec = getattr(args, "view", None)
    if spec is None:
        return None
    live = getattr(args, "live_view", None)
    if live is None:
        from naoteleop import view
        from naoteleop.view.server import LiveView

        host, port = view.parse_address(spec)
        live = LiveView(host, port, label=label)
        args.live_view = live
        where = "" if view.is_loopback(host) else " (reachable from other machines)"
        if not getattr(args, "realtime", False) and getattr(args, "backend", "") != "naoqi":
            where += " (not --realtime: the simulation runs as fast as it can)"
        print(f"view: {live.url}{where}", file=sys.stderr, flush=True)
    return live


def teleoperate(
    motion: Any, args: argparse.Namespace, out: Path, label: str, record: Path | None = None
) -> Any:
    """Run ``motion`` with the options of ``args`` and write the report in ``out`` (and the
    view's recording, ``out/view.npz``); returns the :class:`~naoteleop.runlog.RunLog` with its
    metrics set."""
    from naoteleop import controller, report
    from naoteleop.view.capture import Recorder, chained

    check_out_dir(out)
    config = _controller_config(args)
    live = _live_view(args, label)
    robot = _robot(args)  # first: a refused connection must not leave an empty bag behind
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
            progress=_progress_printer(label, not args.quiet),
            recorder=recorder,
            on_tick=chained(viewed, live),
            log_dir=out / "timeseries",  # every tick, one .npy per column (numpy.load)
        )
        log = controller.run(motion, robot, config, options)
    finally:
        if recorder is not None:
            recorder.close()
    log.metrics = controller.run_metrics(log)
    log.meta["title"] = label
    report.write_report(log, out)
    viewed.save(out, {"title": label, "backend": log.meta.get("backend"), "source": motion.source})
    return log


def _print_run(label: str, metrics: Mapping[str, Any], out: Path) -> None:
    from naoteleop import report

    print(report.format_table([(label, metrics)]))
    print(f"report: {out / 'index.html'}")


def _camera_source(args: argparse.Namespace) -> Any:
    """A camera spec's source: a live :class:`CameraFeed` for ``camera:N`` (and for a video or
    folder with --realtime), else the recorded clip as a Motion."""
    from naoteleop.sources import camera

    defaults = camera.CameraOptions()
    options = camera.CameraOptions(
        min_visibility=defaults.min_visibility if args.min_visibility is None else args.min_visibility,
        mirror_image=args.mirror_image,
    )
    live = str(args.source).startswith("camera:") or args.realtime
    if not live:
        if args.preview:
            raise InvalidInputError("--preview shows a live run: add --realtime for a video or folder")
        return camera.load_camera(args.source, options)
    on_frame = None
    if args.preview:
        from naoteleop.sources.camera.preview import Preview

        on_frame = Preview(str(args.source)).show
    return camera.CameraFeed(args.source, options, on_frame=on_frame)


def _run_run(args: argparse.Namespace) -> int:
    _check_solver_backend(args)
    from naoteleop import sources
    from naoteleop.sources.camera.capture import is_camera_spec

    spec = str(args.source)
    camera_spec = is_camera_spec(spec)
    if not camera_spec and (args.preview or args.min_visibility is not None or args.mirror_image):
        raise InvalidInputError("--preview, --min-visibility and --mirror-image are for camera sources")
    motion = _camera_source(args) if camera_spec else sources.open_source(args.source)
    if spec.startswith("camera:"):
        label = spec.replace(":", "")
    else:
        label = spec.split(":", 1)[1] if spec.startswith("synthetic:") else Path(spec).stem
    out = args.out if args.out is not None else Path("out") / f"{label}-{args.solver}"
    metrics = teleoperate(motion, args, out, label, record=args.record).metrics
    _print_run(label, metrics, out)
    if args.record is not None:
        print(f"bag: {args.record}")
    return _fall_status(metrics)


FELL_STATUS = 3
"""Exit status of a run in which the robot fell."""


def _fall_status(metrics: Mapping[str, Any]) -> int:
    """0, or :data:`FELL_STATUS` after one line on stderr if the robot fell."""
    if not metrics.get("fell"):
        return 0
    at = metrics.get("fell_at_s")
    when = f" at t = {at:.2f} s" if isinstance(at, (int, float)) else ""
    print(f"naoteleop: the robot fell{when}: {metrics.get('fall_reason', 'fall detected')}", file=sys.stderr)
    return FELL_STATUS


def _run_replay(args: argparse.Namespace) -> int:
    _check_solver_backend(args)
    from naoteleop import sources

    # one reader for every bag (naoteleop's own, cut short by a killed run or not, and any other
    # openni_tracker bag, ROS 1 or 2): sources.load -> sources.bag -> sources.openni_tf
    motion = sources.open_source(args.bag)
    label = f"replay-{args.bag.stem}"
    out = args.out if args.out is not None else Path("out") / label
    metrics = teleoperate(motion, args, out, label).metrics
    _print_run(label, metrics, out)
    return _fall_status(metrics)


def _run_demo(args: argparse.Namespace) -> int:
    from naoteleop import report, sources

    runs: list[tuple[str, dict[str, Any]]] = []
    motion_runs: dict[str, list[tuple[str, Any]]] = {}
    combos = [(m, s, p) for m in DEMO_MOTIONS for s in DEMO_SOLVERS for p in DEMO_PRESETS]
    started = time.perf_counter()
    for i, (motion_name, solver, preset_name) in enumerate(combos, start=1):
        name = f"{motion_name}/{solver}-{preset_name}"
        print(f"[{i}/{len(combos)}] {name} on {args.backend}", flush=True)
        run_args = argparse.Namespace(
            solver=solver, gain=None, damping=None, preset=preset_name, rate=100.0, realtime=False,
            mirror=False, no_balance=False, no_feed_forward=False, url=None, user=None, token=None,
            max_speed=0.3, quiet=True, backend=args.backend, view=args.view,
            live_view=getattr(args, "live_view", None), view_wait=args.view_wait and i == 1,
        )  # fmt: skip
        log = teleoperate(
            sources.synthetic(motion_name), run_args, args.out / name, name, record=args.out / name / "bag"
        )  # each run's bag beside its report: open it in Foxglove, or `naoteleop replay` it
        args.live_view = getattr(run_args, "live_view", None)
        runs.append((name, log.metrics))
        motion_runs.setdefault(motion_name, []).append((f"{solver}-{preset_name}", log))
    figures = []
    for motion_name, logs in motion_runs.items():  # the seed's comparison figures, per motion
        report.write_summary(
            [(n, lg.metrics) for n, lg in logs],
            args.out / motion_name,
            logs=logs,
            title=f"{motion_name}: {len(logs)} runs compared",
        )
        chain = report.moving_chain(logs[0][1])
        if chain is not None:
            figures.append(
                (
                    f"{motion_name}/compare_{chain}.png",
                    f"{motion_name}: {chain} of every run against the reference",
                )
            )
    links = [
        (f"{m}: its {len(lg)} runs compared (seed-style figures)", f"{m}/index.html")
        for m, lg in motion_runs.items()
    ]
    index = report.write_summary(
        runs, args.out, links=links, title="naoteleop demo: the seed's three experiments", figures=figures
    )
    print()
    print(report.format_table(runs))
    print(f"\n{len(runs)} runs in {time.perf_counter() - started:.0f} s; report: {index}")
    pages = ", ".join(str(args.out / m / "index.html") for m in motion_runs)
    print(f"the runs of each motion compared: {pages}")
    return 0


def _run_experiment(args: argparse.Namespace) -> int:
    _check_solver_backend(args)
    import numpy as np

    from naoteleop import experiments, report, sources

    if args.view is not None and args.name in experiments.EXPERIMENTS:
        raise InvalidInputError(
            f"--view: the scripted balance experiments ({', '.join(experiments.EXPERIMENTS)}) have no "
            "live view; it shows the motions run through the controller (right-arm-raise, both-arms, ...)"
        )
    if args.name not in experiments.EXPERIMENTS and args.name in sources.SYNTHETIC_MOTIONS:
        out = args.out if args.out is not None else Path("out") / args.name
        run_args = argparse.Namespace(
            **vars(args), preset="seed", rate=100.0, realtime=False, mirror=False, no_balance=False,
            no_feed_forward=False, url=None, user=None, token=None, max_speed=0.3, quiet=False,
        )  # fmt: skip
        metrics = teleoperate(sources.synthetic(args.name), run_args, out, args.name).metrics
        _print_run(args.name, metrics, out)
        return 0

    out = args.out if args.out is not None else Path("out") / args.name
    metrics = experiments.run_experiment(
        args.name,
        backend=args.backend,
        solver=args.solver,
        out_dir=out,
        gain=args.gain,
        damping=args.damping,
    )
    with np.load(out / "timeseries.npz") as series:
        index = report.write_experiment_report(args.name, metrics, dict(series), out)
    print(report.format_table([(args.name, metrics)]))
    print(f"report: {index}")
    return 0


def _run_view(args: argparse.Namespace) -> int:
    from naoteleop import view
    from naoteleop.view import capture
    from naoteleop.view.server import Player

    host, port = view.parse_address(args.serve)
    snapshots, meta = capture.load(args.path)
    label = str(meta.get("title") or args.path.name)
    player = Player(snapshots, label, host, port, start_s=args.start, geoms=meta.get("geoms"))
    where = "" if view.is_loopback(host) else " (reachable from other machines)"
    print(
        f"view: {player.url}{where} ({len(snapshots)} frames, {snapshots[-1].t:.1f} s); Ctrl-C stops",
        flush=True,
    )
    try:
        deadline = None if args.serve_for is None else time.monotonic() + args.serve_for
        while deadline is None or time.monotonic() < deadline:
            time.sleep(0.2)
    finally:
        player.close()
    return 0


def _run_export_tf(args: argparse.Namespace) -> int:
    from naoteleop import sources
    from naoteleop.sources.bag import write_tf_bag

    out = Path(args.bag_out)
    if out.exists():
        raise InvalidInputError(f"{out} exists: choose a new name (nothing written)")
    from naoteleop.ros.tools import with_lead_in

    motion = with_lead_in(sources.open_source(args.source), args.lead_in)
    out.parent.mkdir(parents=True, exist_ok=True)
    distance, height = args.camera_distance, args.camera_height
    write_tf_bag(out, motion, user=args.user, camera_distance=distance, camera_height=height)
    print(f"{out}: {len(motion)} frames, {motion.duration:.2f} s, user {args.user}, openni_depth_frame")
    return 0


def _run_virtual_nao(args: argparse.Namespace) -> int:
    from naoteleop.robots import virtual_nao

    virtual_nao.serve(
        listen=args.listen, physics=args.physics, allow_remote=args.allow_remote, call_log=args.call_log
    )
    return 0


COMMANDS = {
    "run": _run_run,
    "replay": _run_replay,
    "demo": _run_demo,
    "experiment": _run_experiment,
    "virtual-nao": _run_virtual_nao,
    "view": _run_view,
    "export-tf": _run_export_tf,
}


def _is_bag(source: object) -> bool:
    from naoteleop.sources.camera.capture import is_camera_spec

    text = str(source)
    if text.startswith("synthetic:") or is_camera_spec(text):
        return False
    return text.endswith((".bag", ".mcap")) or Path(text).is_dir()


def _is_camera(source: object) -> bool:
    from naoteleop.sources.camera.capture import is_camera_spec

    return is_camera_spec(str(source))


def required_extras(args: argparse.Namespace) -> list[tuple[str, str]]:
    """(extra, what needs it) for the command in ``args``, checked before any work starts."""
    needs: list[tuple[str, str]] = []
    backend = getattr(args, "backend", None)
    if args.command == "virtual-nao":
        needs.append(("naoqi", "the virtual NAO"))
        if args.physics:
            needs.append(("sim", "virtual-nao --physics"))
        return needs
    if backend == "mujoco":
        needs.append(("sim", "--backend mujoco"))
    elif backend == "naoqi":
        needs.append(("naoqi", "--backend naoqi"))
    if args.command in ("run", "replay", "demo", "experiment"):
        needs.append(("report", f"naoteleop {args.command}'s report (plots)"))
    if args.command == "replay" or (args.command == "run" and _is_bag(args.source)):
        needs.append(("bag", "reading a ROS bag"))
    if args.command == "run" and _is_camera(args.source):
        needs.append(("camera", "a camera source (MediaPipe Pose)"))
    if getattr(args, "record", None) is not None:
        needs.append(("bag", "--record"))
    if getattr(args, "view", None) is not None or args.command == "view":
        needs.append(("view", "the browser view"))
    if args.command == "view" and _is_bag(args.path):
        needs.append(("bag", "reading a ROS bag"))
    if args.command == "export-tf":
        needs.append(("bag", "writing a ROS bag"))
    return needs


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


def preflight(args: argparse.Namespace) -> None:
    """Check the extras and the output paths a command needs before it does any work."""
    from naoteleop import extras

    for extra, needed_for in required_extras(args):
        extras.require(extra, needed_for)
    if getattr(args, "out", None) is not None:
        check_out_dir(args.out)
    record = getattr(args, "record", None)
    if record is not None and Path(record).exists():
        raise InvalidInputError(f"--record {record} exists already; give a new folder for the bag")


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


if __name__ == "__main__":
    sys.exit(main())
