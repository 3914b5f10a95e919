"""The sub-commands of ``naoteleop``: each ``run_*`` takes the parsed arguments and returns the
exit status; each imports what it needs only when it runs."""

from __future__ import annotations

import argparse
import time
from pathlib import Path
from typing import TYPE_CHECKING, Any

from naoteleop.cli.parser import DEMO_MOTIONS, DEMO_PRESETS, DEMO_SOLVERS
from naoteleop.cli.runs import check_solver_backend, fall_status, print_run, teleoperate
from naoteleop.errors import InvalidInputError

if TYPE_CHECKING:
    from naoteleop.runlog import RunLog
    from naoteleop.skeleton import Motion
    from naoteleop.sources.camera import CameraFeed


def _camera_source(args: argparse.Namespace) -> Motion | CameraFeed:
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


def run_run(args: argparse.Namespace) -> int:
    check_solver_backend(args)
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
    print_run(label, metrics, out)
    if args.record is not None:
        print(f"bag: {args.record}")
    return fall_status(metrics)


def run_replay(args: argparse.Namespace) -> int:
    check_solver_backend(args)
    from naoteleop import sources

    # one reader for every bag (naoteleop's own, cut short by a killed run or not, and any other
    # openni_tracker bag, ROS 1 or 2): sources.load -> sources.bag -> sources.openni_tf
    motion = sources.open_source(args.bag)
    label = f"replay-{args.bag.stem}"
    out = args.out if args.out is not None else Path("out") / label
    metrics = teleoperate(motion, args, out, label).metrics
    print_run(label, metrics, out)
    return fall_status(metrics)


def previous_demo_bag(bag: Path) -> None:
    """Remove ``bag`` if it is a bag folder an earlier ``naoteleop demo`` wrote there (only
    ``bag.mcap`` and ``metadata.yaml``), so that the demo runs again into the same folder; leave
    anything else for the recorder to refuse."""
    if bag.is_dir() and {p.name for p in bag.iterdir()} <= {"bag.mcap", "metadata.yaml"}:
        for p in bag.iterdir():
            p.unlink()
        bag.rmdir()


def run_demo(args: argparse.Namespace) -> int:
    from naoteleop import report, sources

    runs: list[tuple[str, dict[str, Any]]] = []
    motion_runs: dict[str, list[tuple[str, RunLog]]] = {}
    combos = [(m, s, p) for m in DEMO_MOTIONS for s in DEMO_SOLVERS for p in DEMO_PRESETS]
    started = time.perf_counter()
    for i, (motion_name, solver, preset_name) in enumerate(combos, start=1):
        name = f"{motion_name}/{solver}-{preset_name}"
        print(f"[{i}/{len(combos)}] {name} on {args.backend}", flush=True)
        run_args = argparse.Namespace(
            solver=solver, gain=None, damping=None, preset=preset_name, rate=100.0, realtime=False,
            mirror=False, no_balance=False, no_feed_forward=False, url=None, user=None, token=None,
            no_look_ahead=True,  # the seed's laws and gains compared (a plan moves every arm alike)
            max_speed=0.3, quiet=True, backend=args.backend, view=args.view,
            live_view=getattr(args, "live_view", None), view_wait=args.view_wait and i == 1,
        )  # fmt: skip
        previous_demo_bag(args.out / name / "bag")  # `make demo` twice: the second replaces the first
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


def run_experiment(args: argparse.Namespace) -> int:
    check_solver_backend(args)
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
        print_run(args.name, metrics, out)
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


def run_view(args: argparse.Namespace) -> int:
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


def run_export_tf(args: argparse.Namespace) -> int:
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


def run_virtual_nao(args: argparse.Namespace) -> int:
    from naoteleop.robots import virtual_nao

    virtual_nao.serve(
        listen=args.listen, physics=args.physics, allow_remote=args.allow_remote, call_log=args.call_log
    )
    return 0


COMMANDS = {
    "run": run_run,
    "replay": run_replay,
    "demo": run_demo,
    "experiment": run_experiment,
    "virtual-nao": run_virtual_nao,
    "view": run_view,
    "export-tf": run_export_tf,
}
