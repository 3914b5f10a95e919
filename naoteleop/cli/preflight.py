"""What a command needs before it does any work: the extras it imports and writable output
paths (checked first, so a run never fails half-way for a missing package or folder)."""

from __future__ import annotations

import argparse
from pathlib import Path

from naoteleop.cli.runs import check_out_dir
from naoteleop.errors import InvalidInputError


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
