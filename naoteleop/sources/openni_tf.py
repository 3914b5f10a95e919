"""The one reader of openni_tracker skeletons on tf, used by every bag path.

:func:`naoteleop.sources.bag.load_bag` (``sources.load`` and ``naoteleop replay``) and
:func:`naoteleop.record.read_bag` (a naoteleop recording read back) both hand their decoded tf
messages to :func:`read_openni_tf`, and both turn its result into a
:class:`~naoteleop.skeleton.Motion` with :func:`tf_motion`.

What counts as a skeleton joint: a transform whose parent is ``openni_depth_frame`` (``parent=``;
a leading ``/`` is ignored) and whose child is an OpenNI joint, with or without a user suffix
(``head``, ``head_1``, ``/left_hand_2``). The user is ``user=`` (an int, or ``""`` for no
suffix), else the first one seen.

Frames: openni_tracker sends one tf message per joint, with slightly different stamps; a recorder
that batches (naoteleop's, tf2 in ROS 2) sends a frame per message. So a frame ends where one of
its joints repeats, and at the end of a message that carried two or more of the user's joints. A
frame's time is its first stamp (the header stamp, or the bag's record time where the stamp is
0); frames are sorted by time and a frame repeating an earlier time is dropped (counted).
"""

from __future__ import annotations

import re
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from naoteleop.errors import FileFormatError
from naoteleop.skeleton import OPENNI_JOINTS, BoolArray, FloatArray, Motion, face_forward, mirror_name

OPENNI_PARENT = "openni_depth_frame"
"""openni_tracker's parent frame of the skeleton joints."""

TF_TYPES: tuple[str, ...] = ("tf2_msgs/msg/TFMessage", "tf/msg/tfMessage")
"""Message types that carry tf transforms (ROS 2 / ROS 1 tf2, and pre-Hydro ROS 1 tf)."""

_CHILD = re.compile(r"^/?(?P<joint>" + "|".join(OPENNI_JOINTS) + r")(?:_(?P<user>\d+))?$")


@dataclass(frozen=True)
class TfSkeleton:
    """One user's skeleton frames as published (N frames, the 15 OpenNI joints).

    Attributes:
        times_ns: (N,) int64 frame stamps [ns since the Unix epoch], strictly increasing.
        positions: (N, 15, 3) joint positions in the parent frame [m], in :data:`OPENNI_JOINTS`
            order; 0 where not valid.
        valid: (N, 15) bool, the joint was published in that frame.
        user: the user read (``""`` for children without a suffix).
        users: every user seen, in order of appearance.
        dropped_duplicate_times: frames dropped because they repeated an earlier stamp.
    """

    times_ns: np.ndarray
    positions: FloatArray
    valid: BoolArray
    user: str
    users: tuple[str, ...]
    dropped_duplicate_times: int

    @property
    def joints_seen(self) -> tuple[str, ...]:
        """The OpenNI joints valid in at least one frame, in :data:`OPENNI_JOINTS` order."""
        seen = np.asarray(self.valid.any(axis=0)).tolist()
        return tuple(n for n, s in zip(OPENNI_JOINTS, seen, strict=True) if s)


def read_openni_tf(
    messages: Iterable[tuple[int, Any]],
    *,
    source: str,
    parent: str = OPENNI_PARENT,
    user: int | str | None = None,
    allow_empty: bool = False,
) -> TfSkeleton:
    """The skeleton of one user from tf messages (see the module docstring).

    Args:
        messages: (record time [ns], decoded tf message with ``.transforms``) in bag order.
        source: names the bag in error messages.
        parent: the tf parent frame of the joints.
        user: the user to read (``""`` for children without a suffix); default the first seen.
        allow_empty: return a skeleton of 0 frames (and no users) when there are no skeleton
            transforms, instead of raising.

    Raises:
        FileFormatError: no skeleton transforms, or no such user (naming the users there are).
    """
    parent_name = parent.lstrip("/")
    # (message number, stamp [ns], user, joint index, xyz)
    samples: list[tuple[int, int, str, int, tuple[float, float, float]]] = []
    index = {n: i for i, n in enumerate(OPENNI_JOINTS)}
    for number, (record_ns, msg) in enumerate(messages):
        for tr in msg.transforms:
            if tr.header.frame_id.lstrip("/") != parent_name:
                continue
            m = _CHILD.match(tr.child_frame_id)
            if m is None:
                continue
            stamp = int(tr.header.stamp.sec) * 1_000_000_000 + int(tr.header.stamp.nanosec)
            v = tr.transform.translation
            samples.append(
                (
                    number,
                    stamp if stamp > 0 else int(record_ns),
                    m.group("user") or "",
                    index[m.group("joint")],
                    (float(v.x), float(v.y), float(v.z)),
                )
            )
    if not samples and allow_empty and user is None:
        return TfSkeleton(
            times_ns=np.zeros(0, dtype=np.int64),
            positions=np.zeros((0, len(OPENNI_JOINTS), 3)),
            valid=np.zeros((0, len(OPENNI_JOINTS)), dtype=bool),
            user="",
            users=(),
            dropped_duplicate_times=0,
        )
    if not samples:
        raise FileFormatError(
            f"{source}: no skeleton tf frames (parent {parent!r}, children {', '.join(OPENNI_JOINTS)} with"
            " an optional _USER suffix)"
        )
    users = tuple(dict.fromkeys(s[2] for s in samples))
    want = users[0] if user is None else str(user)
    if want not in users:
        raise FileFormatError(f"{source}: no user {want!r} in the bag; users: {', '.join(users) or '(none)'}")
    mine = [s for s in samples if s[2] == want]
    per_message: dict[int, int] = {}
    for s in mine:
        per_message[s[0]] = per_message.get(s[0], 0) + 1
    # frame number of each sample, in one pass
    frame_of = np.empty(len(mine), dtype=np.int64)
    frame = -1
    current: set[int] = set()
    current_msg = -1
    for i, (number, _, _, joint, _) in enumerate(mine):
        batch_ended = number != current_msg and per_message.get(current_msg, 0) > 1
        if frame < 0 or joint in current or batch_ended:
            frame += 1
            current = set()
        current.add(joint)
        current_msg = number
        frame_of[i] = frame
    n = frame + 1
    stamps = np.array([s[1] for s in mine], dtype=np.int64)
    joints = np.array([s[3] for s in mine], dtype=np.int64)
    xyz = np.array([s[4] for s in mine], dtype=np.float64).reshape(-1, 3)
    first = np.ones(len(mine), dtype=bool)
    first[1:] = frame_of[1:] != frame_of[:-1]
    t_ns = stamps[first]
    positions = np.zeros((n, len(OPENNI_JOINTS), 3))
    valid = np.zeros((n, len(OPENNI_JOINTS)), dtype=bool)
    positions[frame_of, joints] = xyz
    valid[frame_of, joints] = True
    valid &= np.all(np.isfinite(positions), axis=-1)
    positions[~valid] = 0.0
    order = np.argsort(t_ns, kind="stable")
    t_ns, positions, valid = t_ns[order], positions[order], valid[order]
    keep = np.concatenate([[True], np.diff(t_ns) > 0])
    return TfSkeleton(
        times_ns=t_ns[keep],
        positions=positions[keep],
        valid=valid[keep],
        user=want,
        users=users,
        dropped_duplicate_times=int((~keep).sum()),
    )


def tf_motion(
    skeleton: TfSkeleton,
    *,
    source: str,
    canonical: bool,
    mirror: bool = False,
    camera_height: float = 0.0,
    meta: Mapping[str, object] | None = None,
) -> Motion:
    """A :class:`Motion` from a tf skeleton; times start at 0 at its first frame.

    Args:
        skeleton: from :func:`read_openni_tf`.
        source: the Motion's ``source``.
        canonical: the positions are in naoteleop's canonical world frame already (a naoteleop
            recording), so they are kept as they are. Otherwise they are openni_tracker's (the
            person faces -x, toward the camera): the motion is turned about z to face +x in the
            first frame where the hips and shoulders are tracked, and shifted so that mid-hip is
            above the origin there.
        mirror: swap OpenNI's left/right labels and reflect y (for setups where the joint called
            ``left_hand`` is the person's right).
        camera_height: height of the parent frame's origin above the floor [m], added to z.
        meta: extra entries for the Motion's ``meta``.
    """
    index = {n: i for i, n in enumerate(OPENNI_JOINTS)}
    pos, ok = skeleton.positions, skeleton.valid
    if mirror:
        swap = [index[mirror_name(n)] for n in OPENNI_JOINTS]
        pos = pos[:, swap] * np.array([1.0, -1.0, 1.0])
        ok = ok[:, swap]
    t_ns = skeleton.times_ns
    times = (t_ns - t_ns[0]) * 1e-9
    motion = Motion(OPENNI_JOINTS, pos, times, ok, source=source)  # fills invalid entries
    positions = motion.positions
    if not canonical:
        body = [index[n] for n in ("left_hip", "right_hip", "left_shoulder", "right_shoulder")]
        tracked = np.flatnonzero(motion.valid[:, body].all(axis=1))
        if tracked.size:
            positions = face_forward(positions, OPENNI_JOINTS, int(tracked[0]))
    if camera_height:
        positions = positions + np.array([0.0, 0.0, float(camera_height)])
    info: dict[str, object] = {
        "user": skeleton.user,
        "mirror": mirror,
        "frames": len(times),
        "dropped_duplicate_times": skeleton.dropped_duplicate_times,
        "start_time_ns": int(t_ns[0]),
        **(meta or {}),
    }
    return Motion(OPENNI_JOINTS, positions, times, motion.valid, source=source, meta=info)
