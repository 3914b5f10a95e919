"""Latency of the ROS graph: from a skeleton frame's tf stamp to the controller's /joint_commands
and to the virtual NAO's setAngles.

A real graph on this machine: rosmaster, ``kinect_to_nao_publisher`` and ``nao_controller`` (naoqi
backend) as .venv-ros processes, the openni_tracker stand-in publishing ``synthetic:both-arms``
(2 s still first) on /tf at 30 Hz with wall-clock stamps, one message per joint, and a
:class:`~naoteleop.robots.virtual_nao.VirtualNao` in this process that logs each call's arrival
(``time.perf_counter_ns``, the system's monotonic clock, converted to wall time here).

Per frame (tracking ticks only):

* ``/joint_commands``: the first command stamped with the frame's stamp (the controller stamps a
  command with the skeleton frame it follows), at the time a subscriber (the recorder process)
  received it: an upper bound of the publish time, one more TCP hop included;
* ``setAngles``: the virtual NAO's arrival time of the call carrying that command's angles.

Both from the frame's *last* joint stamp (the frame is complete at the tracker; the stand-in
spends its own time sending 15 messages from Python) and from its first (the frame's stamp).

    .venv/bin/python bench/ros_latency.py [--write]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "tests"))

from rosgraph import RosGraph, read_records, wait_until  # noqa: E402 - the tests' graph helper

RESULTS = ROOT / "bench" / "results"
GOAL_P99_MS = 5.0


def _percentiles(values_ms: list[float]) -> dict[str, float]:
    arr = np.asarray(values_ms, dtype=float)
    return {
        "n": int(arr.size),
        "p50_ms": float(np.percentile(arr, 50)),
        "p99_ms": float(np.percentile(arr, 99)),
        "max_ms": float(arr.max()),
    }


def measure(workdir: Path, clip: str = "synthetic:both-arms") -> dict[str, Any]:
    from naoteleop.robots.virtual_nao import VirtualNao

    server = VirtualNao(listen="tcp://127.0.0.1:0")
    server.start()
    graph = RosGraph(workdir)
    try:
        rec = workdir / "rec.jsonl"
        graph.tool("recorder", "record", str(rec), "/joint_commands", "--duration", "90")
        graph.node("kinect_to_nao_publisher")
        graph.node("nao_controller", "_backend:=naoqi", f"_url:={server.url}")
        wait_until(
            "the nodes",
            lambda: (
                graph.subscribed("/tf", "/kinect_to_nao_publisher")
                and graph.subscribed("/nao_right_arm", "/nao_controller")
                and graph.subscribed("/joint_commands", graph_recorder(graph))
            ),
            timeout_s=60,
        )
        wait_until("the controller ticking", lambda: read_records(rec), timeout_s=60)
        log = workdir / "frames.jsonl"
        load0 = os.getloadavg()
        pub = graph.tool("publisher", "publish", clip, "--stamps", "now", "--lead-in", "2", "--log", str(log))
        pub.wait(timeout=120)
        time.sleep(1.0)
        load1 = os.getloadavg()
        wall_minus_mono = time.time_ns() - time.perf_counter_ns()
        calls = [c for c in list(server.calls) if c.method == "setAngles"]
    finally:
        graph.close()
        server.stop()
    frames = {d["first_ns"]: d for d in read_records(log)}
    commands = [r for r in read_records(rec) if r["topic"] == "/joint_commands"]
    first_command: dict[int, dict[str, Any]] = {}
    for r in commands:
        if r["stamp_ns"] in frames and r["stamp_ns"] not in first_command:
            first_command[r["stamp_ns"]] = r
    cmd_last, cmd_first, set_last, set_first = [], [], [], []
    for stamp, r in first_command.items():
        f = frames[stamp]
        cmd_last.append((r["wall_ns"] - f["last_ns"]) / 1e6)
        cmd_first.append((r["wall_ns"] - f["first_ns"]) / 1e6)
        wanted = dict(zip(r["name"], r["position"], strict=True))
        for c in calls:  # the call carrying this command (clipped values are equal to 1e-9 here)
            if abs(c.time_ns + wall_minus_mono - r["wall_ns"]) > 200e6:
                continue
            sent = dict(zip(c.args[0], c.args[1], strict=True))
            if all(abs(sent[n] - wanted[n]) < 1e-9 for n in sent):
                arrival = c.time_ns + wall_minus_mono
                set_last.append((arrival - f["last_ns"]) / 1e6)
                set_first.append((arrival - f["first_ns"]) / 1e6)
                break
    return {
        "clip": clip,
        "frames_published": len(frames),
        "frames_commanded": len(first_command),
        "joint_commands_from_last_joint": _percentiles(cmd_last),
        "joint_commands_from_first_joint": _percentiles(cmd_first),
        "setangles_from_last_joint": _percentiles(set_last),
        "setangles_from_first_joint": _percentiles(set_first),
        "setangles_matched": len(set_last),
        "load_before_after": [list(load0), list(load1)],
    }


def graph_recorder(graph: RosGraph) -> str:
    """The recorder's node name (anonymous: naoteleop_recorder_...)."""
    _, subs = graph.state()
    return next((n for n in subs.get("/joint_commands", []) if n.startswith("/naoteleop_recorder")), "?")


def table(result: dict[str, Any]) -> str:
    def row(label: str, key: str) -> str:
        r = result[key]
        mark = "**" if r["p99_ms"] < GOAL_P99_MS else ""
        return (
            f"| {label} | {r['p50_ms']:.2f} | {mark}{r['p99_ms']:.2f}{mark} | {r['max_ms']:.2f} | {r['n']} |"
        )

    load = result["load_before_after"]
    return "\n".join(
        [
            f"Measured {result['date']}, {result['machine']}, load {load[0][0]:.1f} -> {load[1][0]:.1f}; "
            f"{result['clip']} at 30 Hz, {result['frames_commanded']} of {result['frames_published']} "
            f"frames commanded; goal p99 < {GOAL_P99_MS:g} ms.",
            "",
            "| tf stamp to ... [ms] | p50 | p99 | max | frames |",
            "| --- | --- | --- | --- | --- |",
            row("/joint_commands received, from the frame's last joint", "joint_commands_from_last_joint"),
            row(
                "/joint_commands received, from its first joint (its stamp)",
                "joint_commands_from_first_joint",
            ),
            row("virtual NAO's setAngles, from the last joint", "setangles_from_last_joint"),
            row("virtual NAO's setAngles, from the first joint", "setangles_from_first_joint"),
            "",
        ]
    )


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--write", action="store_true", help="write bench/results/ros_latency.{json,md}")
    parser.add_argument("--workdir", type=Path, default=Path("/tmp/naoteleop-ros-latency"))
    args = parser.parse_args(argv)
    result = measure(args.workdir)
    result["date"] = time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime())
    result["machine"] = f"{os.cpu_count()} shared cores, {platform.machine()}"
    text = table(result)
    print(text)
    if args.write:
        RESULTS.mkdir(parents=True, exist_ok=True)
        (RESULTS / "ros_latency.json").write_text(json.dumps(result, indent=2) + "\n")
        (RESULTS / "ros_latency.md").write_text(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
