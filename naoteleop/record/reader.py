"""Reading a bag back: :func:`read_bag` (complete or cut short by a killed run) and
:func:`repair_bag` (rewrite a cut-short bag as a complete one).

Both read the file with the tolerant scanner of :mod:`naoteleop.record.mcap` (which also bounds
what a hostile file can cost); the skeleton goes through the one OpenNI tf reader,
:func:`naoteleop.sources.openni_tf.read_openni_tf`.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from naoteleop.errors import FileFormatError, InvalidInputError
from naoteleop.record.mcap import DEFAULT_LIMITS, RawMessage, ScanLimits, scan_file
from naoteleop.record.topics import (
    BAG_VERSION,
    JOINT_TOPICS,
    MESSAGE_TYPES,
    META_TOPIC,
    SKELETON_PARENT_FRAME,
    SKELETON_TOPIC,
    SUPPORT_POLYGON_TOPIC,
    SUPPORT_STATE_TOPIC,
    TARGET_TOPICS,
    rosbags,
    typestore,
)
from naoteleop.skeleton import OPENNI_JOINTS, BoolArray, FloatArray
from naoteleop.sources.openni_tf import TF_TYPES, TfSkeleton, read_openni_tf, tf_motion

if TYPE_CHECKING:
    from naoteleop.skeleton import Motion


@dataclass
class SkeletonTrack:
    """The skeleton read back (N frames, J joints).

    Attributes:
        times: (N,) [s] run time of each frame.
        joint_names: (J,) the OpenNI joints that appear, in :data:`OPENNI_JOINTS` order.
        positions: (N, J, 3) joint positions in ``openni_depth_frame`` [m]; 0 where not valid.
        valid: (N, J) bool, the joint was published in that frame.
    """

    times: FloatArray
    joint_names: tuple[str, ...]
    positions: FloatArray
    valid: BoolArray


@dataclass
class JointTrack:
    """JointState messages of one topic: times (N,) [s], names (J,), positions (N, J) [rad]."""

    times: FloatArray
    names: tuple[str, ...]
    positions: FloatArray


@dataclass
class Recording:
    """A bag read back. Times are run times [s] (``(stamp - start_time_ns) / 1e9``).

    Attributes:
        path: the .mcap file read.
        start_time_ns: stamp of t = 0 [ns since the Unix epoch] (from ``/naoteleop/recording``, or
            the earliest message for bags from other recorders).
        complete: the file ended properly (False for a run killed mid-write).
        skeleton: the ``/tf`` skeleton frames (of the first user seen).
        targets: {chain: (times (N,), positions (N, 3) torso frame [m])}.
        support: (times (N,), states (N,) "double" | "left" | "right").
        polygons: (times (M,), [(k, 2) support polygons [m]]).
        commands, states: ``/joint_commands`` and ``/joint_states``.
        extra_topics: topic -> message count of the topics naoteleop does not write.
        naoteleop: the bag holds naoteleop's ``/naoteleop/recording`` message (its skeleton is
            in the canonical world frame).
        tf_skeleton: the skeleton as :func:`~naoteleop.sources.openni_tf.read_openni_tf` gave it.
    """

    path: Path
    start_time_ns: int
    complete: bool
    skeleton: SkeletonTrack
    targets: dict[str, tuple[FloatArray, FloatArray]]
    support: tuple[FloatArray, tuple[str, ...]]
    polygons: tuple[FloatArray, list[FloatArray]]
    commands: JointTrack
    states: JointTrack
    extra_topics: dict[str, int] = field(default_factory=dict)
    naoteleop: bool = True
    tf_skeleton: TfSkeleton | None = field(default=None, repr=False)

    def motion(self, *, mirror: bool = False, camera_height: float = 0.0) -> Motion:
        """The skeleton as a :class:`~naoteleop.skeleton.Motion`, the one ``sources.load`` gives
        for this bag (see :func:`naoteleop.sources.openni_tf.tf_motion` for the options)."""
        if self.tf_skeleton is None or len(self.tf_skeleton.times_ns) == 0:
            raise FileFormatError(f"{self.path}: no skeleton frames on {SKELETON_TOPIC}")
        return tf_motion(
            self.tf_skeleton,
            source=str(self.path),
            canonical=self.naoteleop,
            mirror=mirror,
            camera_height=camera_height,
            meta={"complete": self.complete},
        )


class _Decoder:
    """CDR decoding of the topics naoteleop writes, with errors naming the file and stamp."""

    def __init__(self, file: Path) -> None:
        self.file = file
        self.ts = typestore()

    def __call__(self, raw: RawMessage, msgtype: str | None = None) -> Any:
        """Decode ``raw`` as ``msgtype`` (default: the type naoteleop writes on its topic)."""
        expected = MESSAGE_TYPES[raw.topic] if msgtype is None else msgtype
        if raw.msgtype and raw.msgtype != expected:
            raise FileFormatError(
                f"{self.file}: topic {raw.topic} has type {raw.msgtype}, expected {expected}"
            )
        try:
            return self.ts.deserialize_cdr(raw.data, expected)
        except Exception as err:  # rosbags raises assorted errors on bad CDR
            raise FileFormatError(
                f"{self.file}: message on {raw.topic} at stamp {raw.log_time_ns} ns does not decode:"
                f" {type(err).__name__}: {err}".replace("\n", " ")
            ) from err


def _recording_start(messages: list[RawMessage], decode: _Decoder) -> int | None:
    """The ``start_time_ns`` of naoteleop's ``/naoteleop/recording`` message, or None."""
    for raw in messages:
        if raw.topic == META_TOPIC:
            try:
                return int(json.loads(decode(raw).data)["start_time_ns"])
            except (ValueError, KeyError, TypeError) as err:
                raise FileFormatError(
                    f"{decode.file}: {META_TOPIC} message is not naoteleop's: {err}"
                ) from err
    return None


@dataclass(frozen=True)
class TfMessages:
    """The tf messages of an MCAP bag (see :func:`read_tf_messages`).

    Attributes:
        file: the .mcap file read.
        messages: (log time [ns], decoded tf message), in time order (file order within a stamp).
        topics: the topics read.
        naoteleop: the bag is a naoteleop recording (its skeleton is in the canonical frame).
        complete: the file ended properly.
    """

    file: Path
    messages: list[tuple[int, Any]]
    topics: tuple[str, ...]
    naoteleop: bool
    complete: bool


def read_tf_messages(
    path: Path | str, *, topic: str | None = None, limits: ScanLimits = DEFAULT_LIMITS
) -> TfMessages:
    """Every tf message (types :data:`~naoteleop.sources.openni_tf.TF_TYPES`) of an MCAP bag,
    complete or truncated, on ``topic`` or on any topic of a tf type.

    Raises:
        FileFormatError: as :func:`read_bag`, and when the bag holds no tf messages.
    """
    file, scan = scan_file(path, limits)
    decode = _Decoder(file)
    naoteleop = _recording_start(scan.messages, decode) is not None
    chosen = [m for m in scan.messages if m.msgtype in TF_TYPES and (topic is None or m.topic == topic)]
    if not chosen:
        where = f" on {topic}" if topic else ""
        raise FileFormatError(f"{file}: no tf messages (expected {' or '.join(TF_TYPES)}{where})")
    messages = [(m.log_time_ns, decode(m, m.msgtype)) for m in sorted(chosen, key=lambda m: m.log_time_ns)]
    topics = tuple(dict.fromkeys(m.topic for m in chosen))
    return TfMessages(file, messages, topics, naoteleop, scan.complete)


def read_bag(path: Path | str, *, limits: ScanLimits = DEFAULT_LIMITS) -> Recording:
    """Read a bag written by :class:`~naoteleop.record.BagRecorder` (folder or .mcap file),
    complete or truncated.

    Bags from other recorders are read too if they use the same topics and types; other topics
    are counted in ``extra_topics``. The skeleton is read by the one OpenNI tf reader
    (:mod:`naoteleop.sources.openni_tf`).

    Raises:
        FileFormatError: missing, not an MCAP bag, malformed, or messages that do not decode.
        InputLimitError: a chunk over ``limits`` (a decompression bomb).
    """
    file, scan = scan_file(path, limits)
    decode = _Decoder(file)
    meta_start = _recording_start(scan.messages, decode)
    start_ns = meta_start
    if start_ns is None:
        start_ns = min((m.log_time_ns for m in scan.messages), default=0)

    def t_of(raw: RawMessage) -> float:
        return (raw.log_time_ns - start_ns) * 1e-9

    tf: list[tuple[int, Any]] = []
    targets: dict[str, tuple[list[float], list[tuple[float, float, float]]]] = {}
    chain_of_topic = {topic: chain for chain, topic in TARGET_TOPICS.items()}
    sup_t: list[float] = []
    sup_s: list[str] = []
    poly_t: list[float] = []
    polys: list[FloatArray] = []
    joints: dict[str, tuple[list[float], list[tuple[str, ...]], list[FloatArray]]] = {
        t: ([], [], []) for t in JOINT_TOPICS.values()
    }
    extra: dict[str, int] = {}

    for raw in sorted(scan.messages, key=lambda m: m.log_time_ns):  # stable: file order within a stamp
        topic = raw.topic
        if topic not in MESSAGE_TYPES:
            extra[topic] = extra.get(topic, 0) + 1
            continue
        if topic == META_TOPIC:
            continue
        msg = decode(raw)
        if topic == SKELETON_TOPIC:
            tf.append((raw.log_time_ns, msg))
        elif topic in chain_of_topic:
            tl, pl = targets.setdefault(chain_of_topic[topic], ([], []))
            tl.append(t_of(raw))
            pl.append((msg.point.x, msg.point.y, msg.point.z))
        elif topic == SUPPORT_STATE_TOPIC:
            sup_t.append(t_of(raw))
            sup_s.append(msg.data)
        elif topic == SUPPORT_POLYGON_TOPIC:
            poly_t.append(t_of(raw))
            polys.append(np.array([(p.x, p.y) for p in msg.polygon.points], dtype=np.float64).reshape(-1, 2))
        else:
            tl2, nl, ql = joints[topic]
            tl2.append(t_of(raw))
            nl.append(tuple(msg.name))
            ql.append(np.asarray(msg.position, dtype=np.float64))

    sk = read_openni_tf(tf, source=str(file), parent=SKELETON_PARENT_FRAME, allow_empty=True)
    names = sk.joints_seen
    cols = [OPENNI_JOINTS.index(n) for n in names]
    skeleton = SkeletonTrack(
        times=(sk.times_ns - start_ns) * 1e-9,
        joint_names=names,
        positions=sk.positions[:, cols],
        valid=sk.valid[:, cols],
    )

    def joint_track(topic: str) -> JointTrack:
        tl, nl, ql = joints[topic]
        if not tl:
            return JointTrack(np.zeros(0), (), np.zeros((0, 0)))
        first = nl[0]
        for t, n, q in zip(tl, nl, ql, strict=True):
            if n != first or len(q) != len(first):
                raise FileFormatError(
                    f"{file}: {topic} at t={t:.9f} s has joints {list(n)} ({len(q)} positions), "
                    f"the first message had {list(first)}"
                )
        return JointTrack(np.array(tl), first, np.array(ql).reshape(len(tl), len(first)))

    return Recording(
        path=file,
        start_time_ns=start_ns,
        complete=scan.complete,
        skeleton=skeleton,
        targets={c: (np.array(tl), np.array(pl).reshape(-1, 3)) for c, (tl, pl) in targets.items()},
        support=(np.array(sup_t, dtype=np.float64), tuple(sup_s)),
        polygons=(np.array(poly_t, dtype=np.float64), polys),
        commands=joint_track(JOINT_TOPICS["commands"]),
        states=joint_track(JOINT_TOPICS["states"]),
        extra_topics=extra,
        naoteleop=meta_start is not None,
        tf_skeleton=sk,
    )


def repair_bag(src: Path | str, dst: Path | str, *, limits: ScanLimits = DEFAULT_LIMITS) -> Path:
    """Rewrite a (possibly truncated) MCAP bag as a complete one in the new folder ``dst``.

    Every message the scanner recovers is copied unchanged (same topics, types, stamps, bytes)
    through rosbags' writer, which adds the summary, footer and metadata.yaml that ``ros2 bag``
    and indexed readers need. Returns ``dst``.
    """
    rosbag2 = rosbags().rosbag2
    _, scan = scan_file(src, limits)
    ts = typestore()
    dst_path = Path(dst)
    if dst_path.exists():
        raise InvalidInputError(f"{dst_path} exists already; repair_bag writes a new bag folder")
    with rosbag2.Writer(dst_path, version=BAG_VERSION, storage_plugin=rosbag2.StoragePlugin.MCAP) as writer:
        conns: dict[tuple[str, str], Any] = {}
        schema_text = {name: (enc, text) for name, enc, text in scan.schemas.values()}
        for m in sorted(scan.messages, key=lambda m: m.log_time_ns):
            key = (m.topic, m.msgtype)
            if key not in conns:
                if m.msgtype in ts.types:
                    conns[key] = writer.add_connection(m.topic, m.msgtype, typestore=ts)
                else:
                    text = schema_text.get(m.msgtype, ("", ""))[1]
                    conns[key] = writer.add_connection(
                        m.topic, m.msgtype, msgdef=text, rihs01="RIHS01_" + "0" * 64
                    )
            writer.write(conns[key], m.log_time_ns, m.data)
    return dst_path
