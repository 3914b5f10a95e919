"""The recorder: a run written as a ROS 2 bag folder (MCAP storage) through rosbags' writer.

Crash safety: rosbags' MCAP writer keeps the current chunk in memory until it exceeds 1 MiB and
writes the summary, the footer and ``metadata.yaml`` only on ``close()``; a killed process would
lose the last megabyte and leave a folder that rosbags' reader refuses. :class:`BagRecorder`
therefore writes the pending chunk (uncompressed) to the file and flushes it about every
``chunk_seconds`` (wall clock or run time, whichever comes first), always between ticks, and
refreshes a provisional ``metadata.yaml`` (:mod:`naoteleop.record.metadata`) at each flush.
rosbags has no public call for that flush: :func:`_flush_pending_chunk` is the one place that
reaches into its storage writer. :func:`naoteleop.record.read_bag` reads such a bag back up to
its last flush; :func:`naoteleop.record.repair_bag` rewrites it as a complete one.
"""

from __future__ import annotations

import json
import time
import warnings
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from naoteleop.closing import Closeable
from naoteleop.errors import InvalidInputError, NaoTeleopError, UnknownNameError
from naoteleop.record.metadata import write_provisional_metadata
from naoteleop.record.topics import (
    BAG_VERSION,
    FORMAT_VERSION,
    JOINT_TOPICS,
    MESSAGE_TYPES,
    META_TOPIC,
    SKELETON_PARENT_FRAME,
    SKELETON_TOPIC,
    SUPPORT_FRAMES,
    SUPPORT_POLYGON_TOPIC,
    SUPPORT_STATE_TOPIC,
    SUPPORT_STATES,
    TARGET_FRAME,
    TARGET_TOPICS,
    rosbags,
    typestore,
)
from naoteleop.skeleton import FloatArray


def _finite_time(t_s: float) -> float:
    t = float(t_s)
    if not np.isfinite(t):
        raise InvalidInputError(f"time {t_s!r} is not finite")
    return t


def _can_flush_pending_chunk(writer: Any) -> bool:
    """Whether :func:`_flush_pending_chunk` works with this rosbags version."""
    storage = getattr(writer, "storage", None)
    return all(hasattr(storage, name) for name in ("chunk", "close_chunk", "bio"))


def _flush_pending_chunk(writer: Any) -> None:
    """Write the chunk that rosbags' MCAP writer holds in memory to the file and push the file to
    the OS.

    The one use of rosbags internals in naoteleop (there is no public flush; checked against
    rosbags 0.11.9): the open ``Writer.storage`` is rosbags' ``McapWriter``, whose ``chunk``
    (pending messages in ``chunk.msgs``) is written by ``close_chunk()`` to its file ``bio``.
    The chunk written is an ordinary MCAP chunk (with its message indexes, listed in the summary
    on close), so the finished file is the one rosbags would write, only with smaller chunks.
    Callers check :func:`_can_flush_pending_chunk` first.
    """
    storage = writer.storage
    if storage.chunk.msgs:
        storage.close_chunk()
    storage.bio.flush()


class BagRecorder(Closeable):  # closed after an error too: what was recorded stays a complete, indexed bag
    """Write a run as a ROS 2 MCAP bag folder ``path`` (created; must not exist).

    Use as a context manager, or call :meth:`close`. The bag folder holds ``<name>.mcap`` and
    ``metadata.yaml``.

    Args:
        path: bag folder to create.
        chunk_seconds: close the pending MCAP chunk and flush the file when this much wall-clock
            time or run time has passed since the last flush [s]; a killed run loses at most this.
        start_ns: the time stamp of ``t_s = 0`` [ns since the Unix epoch]; default: now.
    """

    def __init__(self, path: Path | str, *, chunk_seconds: float = 1.0, start_ns: int | None = None) -> None:
        if not chunk_seconds > 0:
            raise InvalidInputError(f"chunk_seconds must be positive, got {chunk_seconds!r}")
        rosbag2 = rosbags().rosbag2
        self.path = Path(path)
        if self.path.exists():
            raise InvalidInputError(f"{self.path} exists already; a recorder writes a new bag folder")
        self.chunk_seconds = float(chunk_seconds)
        self.start_ns = time.time_ns() if start_ns is None else int(start_ns)
        if self.start_ns < 0:
            raise InvalidInputError(f"start_ns must be >= 0, got {start_ns}")
        self._ts = typestore()
        self._writer = rosbag2.Writer(
            self.path, version=BAG_VERSION, storage_plugin=rosbag2.StoragePlugin.MCAP
        )
        self._writer.open()
        self._mcap_name = f"{self.path.name}.mcap"  # the name rosbags gives the storage file
        self._can_flush = _can_flush_pending_chunk(self._writer)
        if not self._can_flush:
            warnings.warn(
                "this rosbags version's MCAP writer has no pending chunk to flush: a run killed"
                " before the recorder closes may lose up to 1 MiB of its end",
                RuntimeWarning,
                stacklevel=2,
            )
        self._connections = {
            topic: self._writer.add_connection(topic, msgtype, typestore=self._ts)
            for topic, msgtype in MESSAGE_TYPES.items()
        }
        self._counts = dict.fromkeys(MESSAGE_TYPES, 0)
        self._flushed_counts = dict(self._counts)
        self._last_ns = self.start_ns
        self._closed = False
        meta = {"format": "naoteleop", "version": FORMAT_VERSION, "start_time_ns": self.start_ns}
        self._write(META_TOPIC, self.start_ns, self._string(json.dumps(meta)))
        self._last_flush_wall = time.monotonic()
        self._last_flush_ns = self.start_ns
        self.flush()

    # -- message builders ----------------------------------------------------------------------
    def _stamp(self, t_ns: int) -> Any:
        Time = self._ts.types["builtin_interfaces/msg/Time"]
        return Time(sec=t_ns // 1_000_000_000, nanosec=t_ns % 1_000_000_000)

    def _header(self, t_ns: int, frame_id: str) -> Any:
        Header = self._ts.types["std_msgs/msg/Header"]
        return Header(stamp=self._stamp(t_ns), frame_id=frame_id)

    def _string(self, text: str) -> Any:
        return self._ts.types["std_msgs/msg/String"](data=text)

    def _time_ns(self, t_s: float) -> int:
        t_ns = self.start_ns + round(_finite_time(t_s) * 1e9)
        if t_ns < 0:
            raise InvalidInputError(f"time {t_s} s lies before the Unix epoch for start_ns={self.start_ns}")
        return t_ns

    def _write(self, topic: str, t_ns: int, msg: Any) -> None:
        data = self._ts.serialize_cdr(msg, MESSAGE_TYPES[topic])
        self._writer.write(self._connections[topic], t_ns, data)
        self._counts[topic] += 1

    def _begin(self, t_s: float) -> int:
        """Check the recorder is open, flush if a new tick starts after the chunk period."""
        if self._closed:
            raise NaoTeleopError(f"bag {self.path} is closed")
        t_ns = self._time_ns(t_s)
        if t_ns > self._last_ns:  # first message of a new tick: a chunk boundary is allowed here
            due_wall = time.monotonic() - self._last_flush_wall >= self.chunk_seconds
            due_run = (t_ns - self._last_flush_ns) * 1e-9 >= self.chunk_seconds
            if due_wall or due_run:
                self.flush()
            self._last_ns = t_ns
        return t_ns

    # -- public writers ------------------------------------------------------------------------
    def write_skeleton(
        self,
        t_s: float,
        joint_names: Sequence[str],
        positions: FloatArray,
        valid: np.ndarray | None = None,
    ) -> None:
        """Write one skeleton frame on ``/tf``.

        Args:
            t_s: run time [s].
            joint_names: (J,) joint names, used as child frame ids.
            positions: (J, 3) joint positions (x, y, z) in ``openni_depth_frame`` [m].
            valid: (J,) bool, joints to publish; default all. Invalid joints are left out.
        """
        names = tuple(str(n) for n in joint_names)
        p = np.array(positions, dtype=np.float64)
        if p.shape != (len(names), 3):
            raise InvalidInputError(f"skeleton positions have shape {p.shape}, expected ({len(names)}, 3)")
        ok = np.ones(len(names), dtype=bool) if valid is None else np.array(valid, dtype=bool)
        if ok.shape != (len(names),):
            raise InvalidInputError(f"skeleton valid has shape {ok.shape}, expected ({len(names)},)")
        bad = ok & ~np.isfinite(p).all(axis=1)
        if bad.any():
            raise InvalidInputError(
                f"skeleton at t={t_s} s: joints marked valid have non-finite positions: "
                f"{', '.join(n for n, b in zip(names, bad, strict=True) if b)}"
            )
        t_ns = self._begin(t_s)
        ts = self._ts.types
        transforms = [
            ts["geometry_msgs/msg/TransformStamped"](
                header=self._header(t_ns, SKELETON_PARENT_FRAME),
                child_frame_id=name,
                transform=ts["geometry_msgs/msg/Transform"](
                    translation=ts["geometry_msgs/msg/Vector3"](x=p[j, 0], y=p[j, 1], z=p[j, 2]),
                    rotation=ts["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.0, w=1.0),
                ),
            )
            for j, name in enumerate(names)
            if ok[j]
        ]
        self._write(SKELETON_TOPIC, t_ns, ts["tf2_msgs/msg/TFMessage"](transforms=transforms))

    def write_targets(self, t_s: float, targets: Mapping[str, FloatArray]) -> None:
        """Write effector targets: {chain: (3,) position in the torso frame [m]}, chains LArm, RArm,
        LLeg, RLeg (any subset)."""
        checked: dict[str, FloatArray] = {}
        for chain, value in targets.items():
            if chain not in TARGET_TOPICS:
                raise UnknownNameError("chain", chain, TARGET_TOPICS)
            v = np.array(value, dtype=np.float64)
            if v.shape != (3,) or not np.isfinite(v).all():
                raise InvalidInputError(f"target of {chain} at t={t_s} s must be 3 finite values, got {v}")
            checked[chain] = v
        t_ns = self._begin(t_s)
        ts = self._ts.types
        for chain, v in checked.items():
            point = ts["geometry_msgs/msg/Point"](x=v[0], y=v[1], z=v[2])
            msg = ts["geometry_msgs/msg/PointStamped"](header=self._header(t_ns, TARGET_FRAME), point=point)
            self._write(TARGET_TOPICS[chain], t_ns, msg)

    def write_support(
        self, t_s: float, state: str, polygon: FloatArray | None = None, frame_id: str | None = None
    ) -> None:
        """Write the support state (``/nao_support_state``) and, if given, the support polygon
        (``/nao_support_polygon``): (k, 2) vertices (x, y) [m] in ``frame_id`` (default: the
        supporting sole, ``l_sole`` in double support)."""
        if state not in SUPPORT_STATES:
            raise UnknownNameError("support state", state, SUPPORT_STATES)
        poly: FloatArray | None = None
        if polygon is not None:
            poly = np.array(polygon, dtype=np.float64)
            if poly.ndim != 2 or poly.shape[1] != 2 or not np.isfinite(poly).all():
                raise InvalidInputError(
                    f"support polygon at t={t_s} s must be (k, 2) finite, got {poly.shape}"
                )
        t_ns = self._begin(t_s)
        self._write(SUPPORT_STATE_TOPIC, t_ns, self._string(state))
        if poly is not None:
            ts = self._ts.types
            points = [ts["geometry_msgs/msg/Point32"](x=float(x), y=float(y), z=0.0) for x, y in poly]
            msg = ts["geometry_msgs/msg/PolygonStamped"](
                header=self._header(t_ns, frame_id or SUPPORT_FRAMES[state]),
                polygon=ts["geometry_msgs/msg/Polygon"](points=points),
            )
            self._write(SUPPORT_POLYGON_TOPIC, t_ns, msg)

    def write_joints(self, t_s: float, topic: str, names: Sequence[str], positions: FloatArray) -> None:
        """Write joint angles [rad] as a JointState; ``topic`` is ``"commands"`` / ``"states"``
        or the full topic ``/joint_commands`` / ``/joint_states``."""
        full = JOINT_TOPICS.get(topic, topic)
        if full not in JOINT_TOPICS.values():
            raise UnknownNameError("joint topic", topic, [*JOINT_TOPICS, *JOINT_TOPICS.values()])
        names_t = [str(n) for n in names]
        q = np.array(positions, dtype=np.float64)
        if q.shape != (len(names_t),) or not np.isfinite(q).all():
            raise InvalidInputError(
                f"{full} at t={t_s} s: positions must be {len(names_t)} finite values, got shape {q.shape}"
            )
        t_ns = self._begin(t_s)
        empty = np.zeros(0, dtype=np.float64)
        msg = self._ts.types["sensor_msgs/msg/JointState"](
            header=self._header(t_ns, ""), name=names_t, position=q, velocity=empty, effort=empty
        )
        self._write(full, t_ns, msg)

    # -- flushing and closing ------------------------------------------------------------------
    def flush(self) -> None:
        """Write the pending chunk, push it to the OS and refresh the provisional metadata.yaml
        (see the module docstring). A no-op after :meth:`close`."""
        if self._closed:
            return
        if self._can_flush:
            _flush_pending_chunk(self._writer)
        self._last_flush_wall = time.monotonic()
        self._last_flush_ns = self._last_ns
        if self._counts != self._flushed_counts:
            self._flushed_counts = dict(self._counts)
            write_provisional_metadata(
                self.path,
                self._mcap_name,
                self._connections.values(),
                self._flushed_counts,
                self.start_ns,
                self._last_ns,
            )

    def close(self) -> None:
        """Write the MCAP summary and footer and the final metadata.yaml. Idempotent."""
        if self._closed:
            return
        self._closed = True
        self._writer.close()
