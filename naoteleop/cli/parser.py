"""The ``naoteleop`` command line's parser: every sub-command and option, and the argparse types
that check a number before any work starts (argparse's error then names the flag)."""

from __future__ import annotations

import argparse
import math
from pathlib import Path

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
        "--no-look-ahead",
        action="store_true",
        help="from a file, move the arms by the solver's law on line (dq/matrix: otherwise they follow a "
        "motion planned with the clip's next moves in view, which starts a move too fast for the arm early)",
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
