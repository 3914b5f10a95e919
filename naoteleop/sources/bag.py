"""Replay of openni_tracker skeletons recorded in ROS bags (ROS 1 ``.bag``, ROS 2 MCAP / bag folder).

Read with the ``rosbags`` package (no ROS install; ``pip install naoteleop[bag]``), imported only
when a bag is loaded or written.

What is read: ``tf/tfMessage`` or ``tf2_msgs/msg/TFMessage`` messages (on ``/tf`` or any
topic of that type) whose transforms have the parent ``openni_depth_frame`` (option
``parent=``; a leading ``/`` is ignored) and a child named after an OpenNI joint, with or
without a user suffix (``head``, ``head_1``, ``/left_hand_2``...). The user is option ``user=``
(an int, or ``""`` for no suffix), else the first one seen. openni_tracker sends one message per
joint with slightly different stamps, so samples are grouped into frames: a frame ends when a
joint repeats; its time is its first stamp (the header stamp, or the bag's record time where
the stamp is 0).

Axes: openni_tracker publishes OpenNI's real-world millimetres (X, Y, Z) as
``(Z, -X, Y) / 1000`` in ``openni_depth_frame`` (it negates X, then rotates by
``setEulerZYX(pi/2, 0, pi/2)``): x is the depth away from the camera, y to the camera's left,
z up, right-handed, metres. The person facing the camera faces -x; the motion is turned about z
so that the person faces +x in the first frame where the hips and shoulders are tracked, and
shifted so that mid-hip is above the origin there; z stays the camera's unless
``camera_height=`` (the camera's height above the floor) is given.

``mirror=True``: OpenNI's left/right are mirrored in some setups (the joint called
``left_hand`` is the person's right). The option swaps the labels and reflects y, so the
skeleton becomes the person's own (a proper, non-mirrored body again).

Joints missing from a frame are marked invalid. Malformed or truncated bags raise
:class:`FileFormatError` naming the file.
"""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any

import numpy as np

from naoteleop.errors import DependencyMissingError, FileFormatError
from naoteleop.skeleton import OPENNI_JOINTS, Motion, face_forward, mirror_name

TF_TYPES: tuple[str, ...] = ("tf2_msgs/msg/TFMessage", "tf/msg/tfMessage")
_TF_DEF = "geometry_msgs/TransformStamped[] transforms\n"
_CHILD = re.compile(r"^/?(?P<joint>" + "|".join(OPENNI_JOINTS) + r")(?:_(?P<user>\d+))?$")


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
    parent: str = "openni_depth_frame",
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
    rb = _rosbags()
    ros1 = p.suffix == ".bag"
    want_user = None if user is None else str(user)
    samples: list[tuple[int, str, str, tuple[float, float, float]]] = []  # (time ns, user, joint, xyz)
    try:
        with rb.highlevel.AnyReader([p], default_typestore=_typestore(ros1)) as reader:
            conns = [
                c for c in reader.connections if c.msgtype in TF_TYPES and (topic is None or c.topic == topic)
            ]
            if not conns:
                raise FileFormatError(
                    f"{p}: no tf messages (expected {' or '.join(TF_TYPES)}"
                    + (f" on {topic}" if topic else "")
                    + ")"
                )
            parent_name = parent.lstrip("/")
            for conn, bag_time, raw in reader.messages(connections=conns):
                msg = reader.deserialize(raw, conn.msgtype)
                for tr in msg.transforms:
                    if tr.header.frame_id.lstrip("/") != parent_name:
                        continue
                    m = _CHILD.match(tr.child_frame_id)
                    if m is None:
                        continue
                    uid = m.group("user") or ""
                    stamp = int(tr.header.stamp.sec) * 1_000_000_000 + int(tr.header.stamp.nanosec)
                    v = tr.transform.translation
                    samples.append(
                        (stamp if stamp > 0 else int(bag_time), uid, m.group("joint"), (v.x, v.y, v.z))
                    )
    except FileFormatError:
        raise
    except Exception as exc:  # rosbags raises its own errors, struct errors, EOFError... on bad files
        raise FileFormatError(f"{p}: not a readable ROS bag ({type(exc).__name__}: {exc})") from exc
    if not samples:
        raise FileFormatError(
            f"{p}: no skeleton tf frames (parent {parent!r}, children {', '.join(OPENNI_JOINTS)} with an"
            " optional _USER suffix)"
        )
    users = list(dict.fromkeys(s[1] for s in samples))
    if want_user is None:
        want_user = users[0]
    elif want_user not in users:
        raise FileFormatError(f"{p}: no user {want_user!r} in the bag; users: {', '.join(users) or '(none)'}")
    motion = _frames_to_motion(p, [s for s in samples if s[1] == want_user], mirror, want_user)
    if camera_height:
        return motion.replace(positions=motion.positions + np.array([0.0, 0.0, float(camera_height)]))
    return motion


def _frames_to_motion(
    p: Path, samples: list[tuple[int, str, str, tuple[float, float, float]]], mirror: bool, user: str
) -> Motion:
    index = {n: i for i, n in enumerate(OPENNI_JOINTS)}
    frames_t: list[int] = []
    frames_pos: list[np.ndarray] = []
    frames_ok: list[np.ndarray] = []
    current: dict[str, tuple[float, float, float]] = {}
    current_t = 0

    def close() -> None:
        pos = np.zeros((len(OPENNI_JOINTS), 3))
        ok = np.zeros(len(OPENNI_JOINTS), dtype=bool)
        for name, xyz in current.items():
            pos[index[name]] = xyz
            ok[index[name]] = True
        frames_t.append(current_t)
        frames_pos.append(pos)
        frames_ok.append(ok)

    for stamp, _, joint, xyz in samples:
        if joint in current:
            close()
            current = {}
        if not current:
            current_t = stamp
        current[joint] = xyz
    if current:
        close()
    t_ns = np.array(frames_t, dtype=np.int64)
    pos = np.array(frames_pos)
    ok = np.array(frames_ok) & np.all(np.isfinite(pos), axis=-1)
    order = np.argsort(t_ns, kind="stable")
    t_ns, pos, ok = t_ns[order], pos[order], ok[order]
    keep = np.concatenate([[True], np.diff(t_ns) > 0])
    dropped = int((~keep).sum())
    t_ns, pos, ok = t_ns[keep], pos[keep], ok[keep]
    if mirror:
        swap = [index[mirror_name(n)] for n in OPENNI_JOINTS]
        pos = pos[:, swap] * np.array([1.0, -1.0, 1.0])
        ok = ok[:, swap]
    times = (t_ns - t_ns[0]) * 1e-9
    motion = Motion(OPENNI_JOINTS, pos, times, ok, source=str(p))  # fills invalid entries
    body = [index[n] for n in ("left_hip", "right_hip", "left_shoulder", "right_shoulder")]
    tracked = np.flatnonzero(motion.valid[:, body].all(axis=1))
    positions = motion.positions
    if tracked.size:
        positions = face_forward(positions, OPENNI_JOINTS, int(tracked[0]))
    meta = {
        "user": user,
        "mirror": mirror,
        "frames": len(times),
        "dropped_duplicate_times": dropped,
        "start_time_ns": int(t_ns[0]),
    }
    return Motion(OPENNI_JOINTS, positions, times, motion.valid, source=str(p), meta=meta)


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
    parent: str = "openni_depth_frame",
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
