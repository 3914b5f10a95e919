"""Replay of openni_tracker skeletons recorded in ROS bags (ROS 1 ``.bag``, ROS 2 MCAP / bag folder).

Read with the ``rosbags`` package (no ROS install; ``pip install naoteleop[bag]``), imported only
when a bag is loaded or written. ROS 2 MCAP bags (a ``.mcap`` file or a bag folder holding one)
are read by naoteleop's tolerant scanner (:mod:`naoteleop.record.mcap`: a bag cut short by a
killed run reads up to its last whole chunk; hostile files are refused within fixed limits);
ROS 1 bags and ROS 2 sqlite3 bags by rosbags' ``AnyReader``.

What is read: ``tf/tfMessage`` or ``tf2_msgs/msg/TFMessage`` messages (on ``/tf`` or any
topic of that type, or ``topic=``), handed to the one OpenNI tf reader,
:func:`naoteleop.sources.openni_tf.read_openni_tf` (parent, children, users and how samples are
grouped into frames are described there).

Axes: openni_tracker publishes OpenNI's real-world millimetres (X, Y, Z) as
``(Z, -X, Y) / 1000`` in ``openni_depth_frame`` (it negates X, then rotates by
``setEulerZYX(pi/2, 0, pi/2)``): x is the depth away from the camera, y to the camera's left,
z up, right-handed, metres. The person facing the camera faces -x; the motion is turned about z
so that the person faces +x in the first frame where the hips and shoulders are tracked, and
shifted so that mid-hip is above the origin there; z stays the camera's unless
``camera_height=`` (the camera's height above the floor) is given. A bag naoteleop recorded
(it holds ``/naoteleop/recording``) is in the canonical frame already and is taken as it is.

``mirror=True``: OpenNI's left/right are mirrored in some setups (the joint called
``left_hand`` is the person's right). The option swaps the labels and reflects y, so the
skeleton becomes the person's own (a proper, non-mirrored body again).

Joints missing from a frame are marked invalid. Malformed or truncated bags raise
:class:`FileFormatError` naming the file.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from naoteleop.errors import DependencyMissingError, FileFormatError
from naoteleop.skeleton import OPENNI_JOINTS, Motion
from naoteleop.sources.openni_tf import OPENNI_PARENT, TF_TYPES, read_openni_tf, tf_motion

__all__ = ["TF_TYPES", "load_bag", "write_tf_bag"]

_TF_DEF = "geometry_msgs/TransformStamped[] transforms\n"


def _rosbags() -> Any:
    try:
        import rosbags.highlevel
        import rosbags.typesys
    except ImportError as exc:  # pragma: no cover - rosbags is in the dev environment
        raise DependencyMissingError("reading ROS bags needs rosbags: pip install 'naoteleop[bag]'") from exc
    return rosbags


def _typestore(ros1: bool) -> Any:
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    store = get_typestore(Stores.ROS1_NOETIC if ros1 else Stores.ROS2_HUMBLE)
    extra = {}
    for name in TF_TYPES:
        if name not in store.types:
            extra.update(get_types_from_msg(_TF_DEF, name))
    if extra:
        store.register(extra)
    return store


def load_bag(
    path: str | Path,
    *,
    user: int | str | None = None,
    parent: str = OPENNI_PARENT,
    mirror: bool = False,
    topic: str | None = None,
    camera_height: float = 0.0,
) -> Motion:
    """Load the openni_tracker skeleton of one user from a bag (see the module docstring).

    Args:
        path: a ROS 1 ``.bag`` file, a ROS 2 ``.mcap`` file or a ROS 2 bag folder.
        user: the user number to read (``""`` for frames without a suffix); default the first seen.
        parent: the tf parent frame of the joints.
        mirror: swap OpenNI's left/right labels and reflect y (see the module docstring).
        topic: read only this topic (default: every tf topic).
        camera_height: height of the depth frame's origin above the floor [m], added to z.
    """
    p = Path(path)
    _rosbags()
    if p.suffix.lower() == ".mcap" or (p.is_dir() and any(p.glob("*.mcap"))):
        from naoteleop.record.reader import read_tf_messages

        found = read_tf_messages(p, topic=topic)
        messages, canonical, extra = found.messages, found.naoteleop, {"complete": found.complete}
    else:
        messages, canonical, extra = _anyreader_tf(p, topic), False, {}
    skeleton = read_openni_tf(messages, source=str(p), parent=parent, user=user)
    return tf_motion(
        skeleton, source=str(p), canonical=canonical, mirror=mirror, camera_height=camera_height, meta=extra
    )


def _anyreader_tf(p: Path, topic: str | None) -> list[tuple[int, Any]]:
    """(record time [ns], decoded tf message) of a ROS 1 bag or ROS 2 sqlite3 bag, in bag order."""
    rb = _rosbags()
    try:
        with rb.highlevel.AnyReader([p], default_typestore=_typestore(p.suffix == ".bag")) as reader:
            conns = [
                c for c in reader.connections if c.msgtype in TF_TYPES and (topic is None or c.topic == topic)
            ]
            if not conns:
                raise FileFormatError(
                    f"{p}: no tf messages (expected {' or '.join(TF_TYPES)}"
                    + (f" on {topic}" if topic else "")
                    + ")"
                )
            return [
                (int(bag_time), reader.deserialize(raw, conn.msgtype))
                for conn, bag_time, raw in reader.messages(connections=conns)
            ]
    except FileFormatError:
        raise
    except Exception as exc:  # rosbags raises its own errors, struct errors, EOFError... on bad files
        raise FileFormatError(f"{p}: not a readable ROS bag ({type(exc).__name__}: {exc})") from exc


def depth_from_canonical(positions: np.ndarray, camera_distance: float, camera_height: float) -> np.ndarray:
    """(..., 3) canonical positions (person facing +x, z up, floor at 0) [m] as openni_tracker puts
    them in ``openni_depth_frame``: the person ``camera_distance`` m in front of the camera and
    facing it, the camera's origin ``camera_height`` m above the floor."""
    return np.asarray(positions) * np.array([-1.0, -1.0, 1.0]) + np.array(
        [camera_distance, 0.0, -camera_height]
    )


def write_tf_bag(
    path: str | Path,
    motion: Motion,
    *,
    user: int | None = 1,
    parent: str = OPENNI_PARENT,
    camera_distance: float = 2.5,
    camera_height: float = 1.0,
    one_message_per_joint: bool = True,
    start_ns: int = 1_700_000_000_000_000_000,
    msgtype: str = "tf2_msgs/msg/TFMessage",
) -> Path:
    """Write ``motion`` as openni_tracker would publish it: a ROS 1 bag if ``path`` ends in
    ``.bag``, else a ROS 2 MCAP bag folder. The person stands ``camera_distance`` m in front
    of the camera (facing it) whose origin is ``camera_height`` m above the floor. Invalid joints
    are left out of their frame. ``msgtype`` is one of :data:`TF_TYPES` (``"tf/msg/tfMessage"``
    is what pre-Hydro ROS 1 tf published). Returns the path written."""
    if msgtype not in TF_TYPES:
        raise FileFormatError(f"{path}: cannot write tf as {msgtype!r}; choose {', '.join(TF_TYPES)}")
    p = Path(path)
    _rosbags()
    ros1 = p.suffix == ".bag"
    store = _typestore(ros1)
    T = store.types
    # canonical (person faces +x) -> depth frame (person faces the camera, i.e. -x)
    pos = np.asarray(motion.positions)[:, [motion.index(n) for n in OPENNI_JOINTS]]
    valid = np.asarray(motion.valid)[:, [motion.index(n) for n in OPENNI_JOINTS]]
    depth = depth_from_canonical(pos, camera_distance, camera_height)

    def transform(stamp: int, name: str, xyz: np.ndarray) -> Any:
        sec, nsec = divmod(stamp, 1_000_000_000)
        time = T["builtin_interfaces/msg/Time"](sec=sec, nanosec=nsec)
        header = (
            T["std_msgs/msg/Header"](seq=0, stamp=time, frame_id=parent)
            if ros1
            else T["std_msgs/msg/Header"](stamp=time, frame_id=parent)
        )
        child = name if user is None else f"{name}_{user}"
        return T["geometry_msgs/msg/TransformStamped"](
            header=header,
            child_frame_id=child,
            transform=T["geometry_msgs/msg/Transform"](
                translation=T["geometry_msgs/msg/Vector3"](x=float(xyz[0]), y=float(xyz[1]), z=float(xyz[2])),
                rotation=T["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.0, w=1.0),
            ),
        )

    serialize = store.serialize_ros1 if ros1 else store.serialize_cdr
    if ros1:
        from rosbags.rosbag1 import Writer as Writer1

        writer: Any = Writer1(p)
        writer.open()
        conn = writer.add_connection("/tf", msgtype, typestore=store)
    else:
        from rosbags.rosbag2 import StoragePlugin
        from rosbags.rosbag2 import Writer as Writer2

        writer = Writer2(p, version=9, storage_plugin=StoragePlugin.MCAP)
        writer.open()
        conn = writer.add_connection("/tf", msgtype, typestore=store)
    try:
        for i, t in enumerate(np.asarray(motion.times)):
            stamp = start_ns + round(float(t) * 1e9)
            items = [transform(stamp + k, n, depth[i, k]) for k, n in enumerate(OPENNI_JOINTS) if valid[i, k]]
            if one_message_per_joint:
                for k, tr in enumerate(items):
                    writer.write(conn, stamp + k, serialize(T[msgtype](transforms=[tr]), msgtype))
            elif items:
                writer.write(conn, stamp, serialize(T[msgtype](transforms=items), msgtype))
    finally:
        writer.close()
    return p
