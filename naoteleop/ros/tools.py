"""Stand-ins for the graph's ends, used by the tests and the latency bench, and handy without a
Kinect: ``publish`` sends a motion on /tf as openni_tracker does, ``record`` writes the messages of
some topics as JSON lines. Run with Debian's Python (``.venv-ros/bin/python -m naoteleop.ros.tools``).

``publish SOURCE [SOURCE2]``: one ``tf2_msgs/TFMessage`` per joint (openni_tracker's
``sendTransform`` per joint), children ``head_1`` ... ``right_foot_1`` in ``openni_depth_frame``, at
the clip's frame times (real time). ``--stamps clip`` stamps each frame ``start + its clip time``
(+ k ns for the k-th joint) so that a receiver can retarget the same motion with the same times;
``--stamps now`` (default) stamps with the wall clock as a tracker does. A second source is a
second person (user 2, 1 m to the side), starting ``--second-delay`` s later.
``--lead-in S`` holds each clip's first frame S seconds first (the person stands still while the
controller takes the first posture). ``--log FILE`` writes, per frame, the stamp of its first and
last joint and the monotonic time (``time.perf_counter_ns``) of its last joint's publish.
"""

from __future__ import annotations

import argparse
import json
import signal
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from naoteleop.skeleton import OPENNI_JOINTS, Motion


def _message_dict(msg: Any) -> dict[str, Any]:
    """The fields the tests read from the messages the graph publishes."""
    out: dict[str, Any] = {}
    header = getattr(msg, "header", None)
    if header is not None:
        out["stamp_ns"] = header.stamp.to_nsec()
        out["frame_id"] = header.frame_id
    if hasattr(msg, "point"):
        out["xyz"] = [msg.point.x, msg.point.y, msg.point.z]
    if hasattr(msg, "position") and hasattr(msg, "name"):
        out["name"] = list(msg.name)
        out["position"] = list(msg.position)
    if hasattr(msg, "polygon"):
        out["points"] = [[p.x, p.y, p.z] for p in msg.polygon.points]
    if hasattr(msg, "data"):
        out["data"] = msg.data
    if hasattr(msg, "markers"):
        out["markers"] = [[m.header.frame_id, m.type, len(m.points)] for m in msg.markers]
    if hasattr(msg, "transforms"):
        out["transforms"] = [[t.header.frame_id, t.child_frame_id] for t in msg.transforms]
    return out


def record(topics: Sequence[str], out: Path, duration_s: float) -> None:
    """Subscribe to ``topics`` (any type) and append one JSON line per message to ``out``:
    topic, receive times (``wall_ns``, ``mono_ns``) and the fields of :func:`_message_dict`."""
    import rospy
    from rospy import AnyMsg

    rospy.init_node("naoteleop_recorder", anonymous=True, disable_signals=True)
    fh = out.open("w", buffering=1)
    types: dict[str, Any] = {}

    def on_message(raw: Any, topic: str) -> None:
        mono, wall = time.perf_counter_ns(), time.time_ns()
        name = raw._connection_header["type"]
        cls = types.get(name)
        if cls is None:
            import roslib.message

            cls = types[name] = roslib.message.get_message_class(name)
        msg = cls().deserialize(raw._buff)
        fh.write(json.dumps({"topic": topic, "wall_ns": wall, "mono_ns": mono, **_message_dict(msg)}) + "\n")

    for topic in topics:
        rospy.Subscriber(topic, AnyMsg, on_message, callback_args=topic, queue_size=1000, tcp_nodelay=True)
    stop = {"now": False}

    def on_signal(*_: Any) -> None:
        stop["now"] = True

    signal.signal(signal.SIGINT, on_signal)
    signal.signal(signal.SIGTERM, on_signal)
    print("recording", flush=True)
    end = time.monotonic() + duration_s
    while not stop["now"] and time.monotonic() < end:
        time.sleep(0.02)
    rospy.signal_shutdown("done")
    fh.close()


def with_lead_in(motion: Motion, lead_in_s: float) -> Motion:
    """``motion`` with its first frame held ``lead_in_s`` [s] before it (a person standing still
    in front of the camera first), at the clip's frame rate."""
    if lead_in_s <= 0:
        return motion
    times = np.asarray(motion.times) - float(motion.times[0])
    period = float(np.median(np.diff(times))) if len(times) > 1 else 1.0 / 30.0
    n = round(lead_in_s / period)
    return motion.replace(
        times=np.concatenate([np.arange(n) * period, times + n * period]),
        positions=np.concatenate([np.repeat(motion.positions[:1], n, axis=0), motion.positions]),
        valid=np.concatenate([np.repeat(motion.valid[:1], n, axis=0), motion.valid]),
    )


def load_with_lead_in(spec: str, lead_in_s: float = 0.0) -> Motion:
    """:func:`with_lead_in` of the motion of ``spec`` (a file or ``synthetic:NAME``)."""
    from naoteleop import sources

    return with_lead_in(sources.open_source(spec), lead_in_s)


def publish(
    specs: Sequence[str],
    *,
    stamps: str = "now",
    camera_distance: float = 2.5,
    camera_height: float = 1.0,
    second_delay_s: float = 0.5,
    lead_in_s: float = 0.0,
    wait_for: int = 1,
    log: Path | None = None,
    start_ns: int = 1_700_000_000_000_000_000,
) -> None:
    """Publish the motions ``specs`` (user 1, 2, ...) on /tf in real time (see the module docstring);
    first wait (at most 20 s) until /tf has ``wait_for`` subscribers."""
    import rospy
    from geometry_msgs.msg import TransformStamped
    from tf2_msgs.msg import TFMessage

    from naoteleop.sources.bag import depth_from_canonical

    rospy.init_node("openni_tracker_standin", anonymous=True, disable_signals=True)
    pub = rospy.Publisher("/tf", TFMessage, queue_size=100, tcp_nodelay=True)
    deadline = time.monotonic() + 20.0
    while pub.get_num_connections() < wait_for and time.monotonic() < deadline:
        time.sleep(0.05)
    time.sleep(0.3)  # the subscribers' own connections onward settle
    motions = [load_with_lead_in(s, lead_in_s) for s in specs]
    people = []
    for k, motion in enumerate(motions):
        cols = [motion.index(n) for n in OPENNI_JOINTS]
        depth = depth_from_canonical(motion.positions[:, cols], camera_distance, camera_height)
        depth = depth + np.array([0.0, 1.0 * k, 0.0])
        times = np.asarray(motion.times) - float(motion.times[0]) + k * second_delay_s
        people.append((str(k + 1), depth, np.asarray(motion.valid)[:, cols], times))
    events = sorted(
        (float(t), k, i) for k, (_, _, _, times) in enumerate(people) for i, t in enumerate(times)
    )
    fh = log.open("w") if log is not None else None
    wall0 = time.perf_counter()
    for t, k, i in events:
        delay = wall0 + t - time.perf_counter()
        if delay > 0:
            time.sleep(delay)
        user, depth, valid, _ = people[k]
        first = last = 0
        for j, name in enumerate(OPENNI_JOINTS):
            if not valid[i, j]:
                continue
            stamp = start_ns + round(t * 1e9) + j if stamps == "clip" else time.time_ns()
            tr = TransformStamped()
            tr.header.stamp = rospy.Time(nsecs=stamp)
            tr.header.frame_id = "openni_depth_frame"
            tr.child_frame_id = f"{name}_{user}"
            tr.transform.translation.x, tr.transform.translation.y, tr.transform.translation.z = (
                float(v) for v in depth[i, j]
            )
            tr.transform.rotation.w = 1.0
            pub.publish(TFMessage(transforms=[tr]))
            first = first or stamp
            last = stamp
        if fh is not None:
            fh.write(json.dumps({"user": user, "frame": i, "first_ns": first, "last_ns": last,
                                 "mono_ns": time.perf_counter_ns()}) + "\n")  # fmt: skip
    if fh is not None:
        fh.close()
    time.sleep(0.2)
    rospy.signal_shutdown("done")


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m naoteleop.ros.tools")
    sub = parser.add_subparsers(dest="command", required=True)
    p_pub = sub.add_parser("publish", help="publish motions on /tf as openni_tracker does")
    p_pub.add_argument(
        "sources", nargs="+", metavar="SOURCE", help="BVH, bag or synthetic:NAME; one per user"
    )
    p_pub.add_argument("--stamps", choices=("now", "clip"), default="now")
    p_pub.add_argument("--second-delay", type=float, default=0.5, help="user 2 starts this much later [s]")
    p_pub.add_argument("--lead-in", type=float, default=0.0, help="hold the first frame this long first [s]")
    p_pub.add_argument("--wait-for", type=int, default=1, help="wait for this many /tf subscribers")
    p_pub.add_argument(
        "--log", type=Path, default=None, help="per-frame stamps and publish times (JSON lines)"
    )
    p_rec = sub.add_parser("record", help="write messages of topics as JSON lines")
    p_rec.add_argument("out", type=Path)
    p_rec.add_argument("topics", nargs="+")
    p_rec.add_argument("--duration", type=float, default=120.0, help="stop after this long [s]")
    args = parser.parse_args(argv)
    if args.command == "publish":
        publish(
            args.sources, stamps=args.stamps, second_delay_s=args.second_delay, lead_in_s=args.lead_in,
            wait_for=args.wait_for, log=args.log,
        )  # fmt: skip
    else:
        record(args.topics, args.out, args.duration)
    return 0


if __name__ == "__main__":
    sys.exit(main())
