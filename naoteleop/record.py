"""Recording a run as a ROS 2 bag (MCAP storage) and reading it back, with standard message types.

Written with ``rosbags`` (no ROS install needed); Foxglove and ``ros2 bag`` open the result.

Topics (all timestamps are log time = header stamp, see *Time* below):

- ``/tf`` (``tf2_msgs/msg/TFMessage``): the human skeleton as openni_tracker publishes it; one
  message per frame, one transform per valid joint, parent ``openni_depth_frame``, child = joint
  name (``head``, ``neck``, ..., ``right_foot``), translation = joint position [m], rotation
  identity.
- ``/nao_left_arm``, ``/nao_right_arm``, ``/nao_left_leg``, ``/nao_right_leg``
  (``geometry_msgs/msg/PointStamped``, the seed's topics): effector targets of LArm, RArm, LLeg,
  RLeg, frame_id ``torso`` [m].
- ``/nao_support_state`` (``std_msgs/msg/String``): ``"double"`` | ``"left"`` | ``"right"``.
- ``/nao_support_polygon`` (``geometry_msgs/msg/PolygonStamped``): support polygon (z = 0) in the
  sole frame of the supporting foot (``l_sole`` / ``r_sole``; ``l_sole`` in double support) [m];
  Point32 stores float32, so vertices come back rounded to float32.
- ``/joint_commands``, ``/joint_states`` (``sensor_msgs/msg/JointState``): joint angles commanded
  and measured [rad], NAOqi names; velocity and effort left empty.
- ``/naoteleop/recording`` (``std_msgs/msg/String``): JSON written once at open, with the format
  version and ``start_time_ns``.

The state and the polygon are two topics because Foxglove draws a ``PolygonStamped`` in its 3D
panel and shows a ``String`` in its raw-message / state-transition panels; one message cannot do both.

Bag: rosbag2 metadata version 8 (the format of Iron and later; untested with Humble's reader),
message definitions from rosbags' ROS 2 Humble type store (these types are unchanged since).
Not tried against a real ``ros2 bag`` or Foxglove here (no ROS install); the tests use rosbags'
own reader as the stand-in.

Time: every message is stamped ``start_ns + round(t_s * 1e9)`` where ``t_s`` is the run time [s]
given to the ``write_*`` call and ``start_ns`` is the wall-clock time (ns since the Unix epoch)
when the recorder opened, unless given. The reader returns ``t_s`` back (quantised to 1 ns).

Crash safety: ``rosbags``' MCAP writer keeps the current chunk in memory until it exceeds 1 MiB
and writes the summary, the footer and ``metadata.yaml`` only on ``close()``; a killed process
therefore loses the last megabyte and leaves a file that ``rosbags``' reader refuses (it requires
the footer). :class:`BagRecorder` closes the pending chunk (uncompressed) and flushes the file about
every ``chunk_seconds`` (wall clock or run time, whichever comes first), always between ticks, and
refreshes a provisional ``metadata.yaml`` at each flush. :func:`read_bag` scans the MCAP records
itself and stops cleanly at a truncated tail, so a killed run reads back up to its last flush;
:func:`repair_bag` rewrites such a bag as a complete one (summary, footer, metadata) for tools that
need it.
"""

from __future__ import annotations

import json
import struct
import time
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from types import TracebackType
from typing import TYPE_CHECKING, Any, Literal

import numpy as np

from naoteleop.errors import (
    DependencyMissingError,
    FileFormatError,
    InvalidInputError,
    NaoTeleopError,
    UnknownNameError,
)
from naoteleop.nao import SUPPORTS, FloatArray
from naoteleop.skeleton import OPENNI_JOINTS

if TYPE_CHECKING:
    from naoteleop.skeleton import Motion

SKELETON_TOPIC = "/tf"
SKELETON_PARENT_FRAME = "openni_depth_frame"
TARGET_TOPICS: dict[str, str] = {
    "LArm": "/nao_left_arm",
    "RArm": "/nao_right_arm",
    "LLeg": "/nao_left_leg",
    "RLeg": "/nao_right_leg",
}
TARGET_FRAME = "torso"
SUPPORT_STATE_TOPIC = "/nao_support_state"
SUPPORT_POLYGON_TOPIC = "/nao_support_polygon"
SUPPORT_STATES = SUPPORTS
SUPPORT_FRAMES = {"double": "l_sole", "left": "l_sole", "right": "r_sole"}
JOINT_TOPICS: dict[str, str] = {"commands": "/joint_commands", "states": "/joint_states"}
META_TOPIC = "/naoteleop/recording"
FORMAT_VERSION = 1

#: openni_tracker's joint set (the skeleton's canonical one) is the default order read back.

_TYPES = {
    SKELETON_TOPIC: "tf2_msgs/msg/TFMessage",
    **{topic: "geometry_msgs/msg/PointStamped" for topic in TARGET_TOPICS.values()},
    SUPPORT_STATE_TOPIC: "std_msgs/msg/String",
    SUPPORT_POLYGON_TOPIC: "geometry_msgs/msg/PolygonStamped",
    JOINT_TOPICS["commands"]: "sensor_msgs/msg/JointState",
    JOINT_TOPICS["states"]: "sensor_msgs/msg/JointState",
    META_TOPIC: "std_msgs/msg/String",
}

_MCAP_MAGIC = b"\x89MCAP0\r\n"
_BAG_VERSION: Literal[8] = 8  # rosbag2 metadata version 8 (Iron+); QoS profiles stored as a YAML string


def _rosbags() -> Any:
    """The ``rosbags`` package (imported on first use), or DependencyMissingError."""
    try:
        import rosbags.rosbag2
        import rosbags.typesys
    except ImportError as err:
        raise DependencyMissingError(
            f"ROS bag recording needs the 'rosbags' package ({err}); install naoteleop[bag]"
        ) from err
    return rosbags


def _typestore() -> Any:
    typesys = _rosbags().typesys
    return typesys.get_typestore(typesys.Stores.ROS2_HUMBLE)


def _finite_time(t_s: float) -> float:
    t = float(t_s)
    if not np.isfinite(t):
        raise InvalidInputError(f"time {t_s!r} is not finite")
    return t


# ----------------------------------------------------------------------------------------------
# Writing


class BagRecorder:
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
        rosbag2 = _rosbags().rosbag2
        self.path = Path(path)
        if self.path.exists():
            raise InvalidInputError(f"{self.path} exists already; a recorder writes a new bag folder")
        self.chunk_seconds = float(chunk_seconds)
        self.start_ns = time.time_ns() if start_ns is None else int(start_ns)
        if self.start_ns < 0:
            raise InvalidInputError(f"start_ns must be >= 0, got {start_ns}")
        self._ts = _typestore()
        self._writer = rosbag2.Writer(
            self.path, version=_BAG_VERSION, storage_plugin=rosbag2.StoragePlugin.MCAP
        )
        self._writer.open()
        self._connections = {
            topic: self._writer.add_connection(topic, msgtype, typestore=self._ts)
            for topic, msgtype in _TYPES.items()
        }
        self._counts = dict.fromkeys(_TYPES, 0)
        self._flushed_counts = dict(self._counts)
        self._last_ns = self.start_ns
        self._closed = False
        meta = {"format": "naoteleop", "version": FORMAT_VERSION, "start_time_ns": self.start_ns}
        self._write(META_TOPIC, self.start_ns, self._string(json.dumps(meta)))
        self._last_flush_wall = time.monotonic()
        self._last_flush_ns = self.start_ns
        self.flush()

    # -- context manager -----------------------------------------------------------------------
    def __enter__(self) -> BagRecorder:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        # Close even after an error: what was recorded so far stays a complete, indexed bag.
        self.close()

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
        data = self._ts.serialize_cdr(msg, _TYPES[topic])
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
        """Close the pending chunk, push it to the OS and refresh the provisional metadata.yaml.

        Reaches into ``rosbags``' MCAP storage writer (``Writer.storage``: ``chunk``,
        ``close_chunk()``, ``bio``), checked against rosbags 0.11.9.
        """
        if self._closed:
            return
        storage = self._writer.storage
        chunk = getattr(storage, "chunk", None)
        if chunk is not None and chunk.msgs:
            storage.close_chunk()
        bio = getattr(storage, "bio", None)
        if bio is not None:
            bio.flush()
        self._last_flush_wall = time.monotonic()
        self._last_flush_ns = self._last_ns
        if self._counts != self._flushed_counts:
            self._flushed_counts = dict(self._counts)
            self._write_provisional_metadata()

    def _write_provisional_metadata(self) -> None:
        """metadata.yaml as rosbags writes it on close, with the counts flushed so far.

        Emitted by :func:`_yaml_lines` (about 0.1 ms) rather than ruamel.yaml (about 10 ms, a
        missed 100 Hz tick at every flush).
        """
        from rosbags.rosbag2.metadata import dump_qos_v8

        storage = self._writer.storage
        mcap_name = Path(getattr(storage, "path", self.path / f"{self.path.name}.mcap")).name
        start = self.start_ns
        duration = max(0, self._last_ns - start)
        count = sum(self._flushed_counts.values())
        info = {
            "version": _BAG_VERSION,
            "storage_identifier": "mcap",
            "relative_file_paths": [mcap_name],
            "duration": {"nanoseconds": duration},
            "starting_time": {"nanoseconds_since_epoch": start},
            "message_count": count,
            "topics_with_message_count": [
                {
                    "topic_metadata": {
                        "name": c.topic,
                        "type": c.msgtype,
                        "serialization_format": "cdr",
                        "offered_qos_profiles": dump_qos_v8([]),
                        "type_description_hash": c.digest,
                    },
                    "message_count": self._flushed_counts[c.topic],
                }
                for c in self._connections.values()
            ],
            "compression_format": "",
            "compression_mode": "",
            "files": [
                {
                    "path": mcap_name,
                    "starting_time": {"nanoseconds_since_epoch": start},
                    "duration": {"nanoseconds": duration},
                    "message_count": count,
                }
            ],
            "custom_data": None,
            "ros_distro": "rosbags",
        }
        text = "\n".join(_yaml_lines({"rosbag2_bagfile_information": info}, 0)) + "\n"
        tmp = self.path / "metadata.yaml.tmp"
        tmp.write_text(text, "utf8")
        tmp.replace(self.path / "metadata.yaml")

    def close(self) -> None:
        """Write the MCAP summary and footer and the final metadata.yaml. Idempotent."""
        if self._closed:
            return
        self._closed = True
        self._writer.close()


def _yaml_scalar(value: object) -> str:
    if value is None:
        return "null"
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    return json.dumps(str(value))  # a JSON string is a valid YAML double-quoted scalar


def _yaml_lines(value: object, indent: int) -> list[str]:
    """Block-style YAML for nested dicts/lists of str/int/bool/None (the metadata.yaml subset)."""
    pad = " " * indent
    lines: list[str] = []
    if isinstance(value, dict):
        for key, item in value.items():
            if isinstance(item, dict) and item:
                lines.append(f"{pad}{key}:")
                lines.extend(_yaml_lines(item, indent + 2))
            elif isinstance(item, list) and item:
                lines.append(f"{pad}{key}:")
                lines.extend(_yaml_lines(item, indent))
            elif isinstance(item, (dict, list)):
                lines.append(f"{pad}{key}: {'{}' if isinstance(item, dict) else '[]'}")
            else:
                lines.append(f"{pad}{key}: {_yaml_scalar(item)}")
    elif isinstance(value, list):
        for item in value:
            if isinstance(item, (dict, list)) and item:
                sub = _yaml_lines(item, indent + 2)
                lines.append(f"{pad}- {sub[0][indent + 2 :]}")
                lines.extend(sub[1:])
            else:
                lines.append(f"{pad}- {_yaml_scalar(item)}")
    return lines


# ----------------------------------------------------------------------------------------------
# Tolerant MCAP scanning


@dataclass(frozen=True)
class RawMessage:
    """One message as stored: topic, ROS type name, log time [ns], CDR bytes."""

    topic: str
    msgtype: str
    log_time_ns: int
    data: bytes


@dataclass
class _ScanResult:
    messages: list[RawMessage]
    complete: bool  # a DataEnd/Footer record was reached
    schemas: dict[int, tuple[str, str, str]]  # id -> (name, encoding, text)
    channels: dict[int, tuple[str, int]]  # id -> (topic, schema id)


def _mcap_file(path: Path) -> Path:
    """The .mcap file of a bag given as its folder or as the file itself."""
    if not path.exists():
        raise FileFormatError(f"{path}: no such bag (folder or .mcap file)")
    if path.is_dir():
        files = sorted(path.glob("*.mcap"))
        if not files:
            raise FileFormatError(f"{path}: not a ROS 2 MCAP bag (no .mcap file in the folder)")
        if len(files) > 1:
            raise FileFormatError(
                f"{path}: split bags are not supported ({len(files)} .mcap files: "
                f"{', '.join(f.name for f in files)})"
            )
        return files[0]
    return path


class _Cursor:
    """Little-endian reader over a bytes buffer; raises struct.error/IndexError past the end."""

    def __init__(self, buf: bytes | memoryview, pos: int = 0, end: int | None = None) -> None:
        self.buf = memoryview(buf)
        self.pos = pos
        self.end = len(self.buf) if end is None else end

    def take(self, n: int) -> memoryview:
        if n < 0 or self.pos + n > self.end:
            raise struct.error(f"record field runs past its end ({n} bytes at {self.pos})")
        out = self.buf[self.pos : self.pos + n]
        self.pos += n
        return out

    def u16(self) -> int:
        return int(struct.unpack_from("<H", self.take(2))[0])

    def u32(self) -> int:
        return int(struct.unpack_from("<I", self.take(4))[0])

    def u64(self) -> int:
        return int(struct.unpack_from("<Q", self.take(8))[0])

    def string(self) -> str:
        return bytes(self.take(self.u32())).decode("utf-8")


def _records(buf: memoryview, start: int, end: int) -> Iterator[tuple[int, int, int, bool]]:
    """Yield (opcode, body start, body end, whole) for records in buf[start:end]; the last is
    ``whole=False`` when its body runs past ``end`` (a truncated tail), then iteration stops."""
    pos = start
    while pos < end:
        if pos + 9 > end:
            yield 0, pos, end, False
            return
        op = buf[pos]
        (length,) = struct.unpack_from("<Q", buf, pos + 1)
        body = pos + 9
        if body + length > end:
            yield op, body, end, False
            return
        yield op, body, body + length, True
        pos = body + length


def _decompress(data: bytes, compression: str, size: int) -> bytes:
    if compression == "":
        return data
    if compression == "zstd":
        try:
            from compression import zstd
        except ImportError:
            from backports import zstd
        return bytes(zstd.decompress(data))
    if compression == "lz4":
        import lz4.frame

        return bytes(lz4.frame.decompress(data))
    raise ValueError(f"unsupported chunk compression {compression!r}")


def scan_mcap(path: Path | str) -> tuple[list[RawMessage], bool]:
    """Read every message of an MCAP file by scanning its records, without its summary or footer.

    A truncated tail (a run killed mid-write) ends the scan at the last whole record; a chunk cut
    short is dropped whole. Returns (messages in file order, complete) where ``complete`` tells
    whether the data section ended properly (DataEnd or Footer record).

    Raises:
        FileFormatError: missing file, not MCAP, or a malformed record (names file and offset).
    """
    file = _mcap_file(Path(path))
    result = _scan_buffer(_read(file), file)
    return result.messages, result.complete


def _read(file: Path) -> bytes:
    try:
        return file.read_bytes()
    except OSError as err:
        raise FileFormatError(f"{file}: cannot read: {err.strerror}") from err


def _scan_buffer(buf: bytes, file: Path) -> _ScanResult:
    if len(buf) < len(_MCAP_MAGIC) or buf[: len(_MCAP_MAGIC)] != _MCAP_MAGIC:
        raise FileFormatError(f"{file}: not an MCAP file (bad magic at offset 0)")
    view = memoryview(buf)
    result = _ScanResult([], False, {}, {})

    def handle(rec: memoryview, op: int, body: int, end: int, at: int) -> None:
        cur = _Cursor(rec, body, end)
        if op == 0x03:  # Schema
            sid = cur.u16()
            name = cur.string()
            encoding = cur.string()
            text = bytes(cur.take(cur.u32())).decode("utf-8", errors="replace")
            result.schemas[sid] = (name, encoding, text)
        elif op == 0x04:  # Channel
            cid = cur.u16()
            sid = cur.u16()
            topic = cur.string()
            result.channels[cid] = (topic, sid)
        elif op == 0x05:  # Message
            cid = cur.u16()
            cur.u32()  # sequence
            log_time = cur.u64()
            cur.u64()  # publish time
            data = bytes(cur.take(end - cur.pos))
            if cid not in result.channels:
                raise FileFormatError(f"{file}: message at offset {at} on unknown channel {cid}")
            topic, sid = result.channels[cid]
            msgtype = result.schemas.get(sid, ("", "", ""))[0]
            result.messages.append(RawMessage(topic, msgtype, log_time, data))

    data_start = len(_MCAP_MAGIC)
    for op, body, end, whole in _records(view, data_start, len(view)):
        if not whole:
            break  # truncated tail: keep everything before it
        try:
            if op == 0x06:  # Chunk
                cur = _Cursor(view, body, end)
                cur.u64()  # message start time
                cur.u64()  # message end time
                size = cur.u64()
                cur.u32()  # crc (rosbags writes 0)
                compression = cur.string()
                n = cur.u64()
                raw = _decompress(bytes(cur.take(n)), compression, size)
                if len(raw) != size:
                    raise ValueError(f"chunk holds {len(raw)} bytes, its header says {size}")
                inner = memoryview(raw)
                for iop, ibody, iend, iwhole in _records(inner, 0, len(inner)):
                    if not iwhole:
                        raise ValueError("a record inside the chunk runs past its end")
                    handle(inner, iop, ibody, iend, body - 9)
            elif op in (0x0F, 0x02):  # DataEnd, Footer
                result.complete = True
                break
            else:
                handle(view, op, body, end, body - 9)
        except FileFormatError:
            raise
        except (struct.error, UnicodeDecodeError, ValueError, IndexError) as err:
            raise FileFormatError(
                f"{file}: malformed MCAP record (opcode {op:#04x}) at offset {body - 9}: {err}"
            ) from err
    return result


# ----------------------------------------------------------------------------------------------
# Reading


@dataclass
class SkeletonTrack:
    """The skeleton read back (N frames, J joints).

    Attributes:
        times: (N,) [s] run time of each frame.
        joint_names: (J,) child frame names.
        positions: (N, J, 3) joint positions in ``openni_depth_frame`` [m]; 0 where not valid.
        valid: (N, J) bool, the joint was published in that frame.
    """

    times: FloatArray
    joint_names: tuple[str, ...]
    positions: FloatArray
    valid: np.ndarray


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
        skeleton: the ``/tf`` skeleton frames.
        targets: {chain: (times (N,), positions (N, 3) torso frame [m])}.
        support: (times (N,), states (N,) "double" | "left" | "right").
        polygons: (times (M,), [(k, 2) support polygons [m]]).
        commands, states: ``/joint_commands`` and ``/joint_states``.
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

    def motion(self) -> Motion:
        """The skeleton as a :class:`naoteleop.skeleton.Motion` (needs ``naoteleop.skeleton``).

        OpenNI joints that never appear in the bag are added as columns that are never valid
        (``Motion`` requires all 15). Positions are taken as they are in ``openni_depth_frame``,
        which the writer is expected to have filled in the canonical world frame. A bag with
        repeated skeleton stamps raises ``InvalidInputError`` (``Motion`` needs increasing times).
        """
        from naoteleop.skeleton import Motion

        sk = self.skeleton
        missing = [n for n in OPENNI_JOINTS if n not in sk.joint_names]
        names = (*sk.joint_names, *missing)
        n = len(sk.times)
        positions = np.concatenate([sk.positions, np.zeros((n, len(missing), 3))], axis=1)
        valid = np.concatenate([sk.valid, np.zeros((n, len(missing)), dtype=bool)], axis=1)
        dt = np.diff(sk.times)
        fps = float(1.0 / np.median(dt)) if len(dt) and np.median(dt) > 0 else 0.0
        return Motion(
            joint_names=names,
            positions=positions,
            times=sk.times.copy(),
            valid=valid,
            fps=fps,
            source=f"bag:{self.path}",
            meta={"start_time_ns": self.start_time_ns, "complete": self.complete},
        )


def _order_joints(seen: list[str]) -> tuple[str, ...]:
    known = [n for n in OPENNI_JOINTS if n in seen]
    return (*known, *(n for n in seen if n not in OPENNI_JOINTS))


def read_bag(path: Path | str) -> Recording:
    """Read a bag written by :class:`BagRecorder` (folder or .mcap file), complete or truncated.

    Bags from other recorders are read too if they use the same topics and types; other topics
    are counted in ``extra_topics``. Only ``/tf`` transforms whose parent is
    ``openni_depth_frame`` count as skeleton joints.

    Raises:
        FileFormatError: missing, not an MCAP bag, malformed, or messages that do not decode.
    """
    file = _mcap_file(Path(path))
    scan = _scan_buffer(_read(file), file)
    ts = _typestore()

    def decode(raw: RawMessage) -> Any:
        expected = _TYPES[raw.topic]
        if raw.msgtype and raw.msgtype != expected:
            raise FileFormatError(f"{file}: topic {raw.topic} has type {raw.msgtype}, expected {expected}")
        try:
            return ts.deserialize_cdr(raw.data, expected)
        except Exception as err:  # rosbags raises assorted errors on bad CDR
            raise FileFormatError(
                f"{file}: message on {raw.topic} at stamp {raw.log_time_ns} ns does not decode: {err}"
            ) from err

    start_ns: int | None = None
    for raw in scan.messages:
        if raw.topic == META_TOPIC:
            try:
                start_ns = int(json.loads(decode(raw).data)["start_time_ns"])
            except (ValueError, KeyError, TypeError) as err:
                raise FileFormatError(f"{file}: {META_TOPIC} message is not naoteleop's: {err}") from err
            break
    if start_ns is None:
        start_ns = min((m.log_time_ns for m in scan.messages), default=0)

    def t_of(raw: RawMessage) -> float:
        return (raw.log_time_ns - start_ns) * 1e-9

    sk_times: list[float] = []
    sk_frames: list[dict[str, tuple[float, float, float]]] = []
    seen_joints: list[str] = []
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
        if topic not in _TYPES:
            extra[topic] = extra.get(topic, 0) + 1
            continue
        if topic == META_TOPIC:
            continue
        msg = decode(raw)
        if topic == SKELETON_TOPIC:
            frame = {}
            for tr in msg.transforms:
                if tr.header.frame_id.lstrip("/") != SKELETON_PARENT_FRAME:
                    continue
                name = tr.child_frame_id.lstrip("/")
                v = tr.transform.translation
                frame[name] = (v.x, v.y, v.z)
                if name not in seen_joints:
                    seen_joints.append(name)
            if frame:
                sk_times.append(t_of(raw))
                sk_frames.append(frame)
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

    names = _order_joints(seen_joints)
    col = {n: j for j, n in enumerate(names)}
    positions = np.zeros((len(sk_frames), len(names), 3))
    valid = np.zeros((len(sk_frames), len(names)), dtype=bool)
    for i, frame in enumerate(sk_frames):
        for name, xyz in frame.items():
            positions[i, col[name]] = xyz
            valid[i, col[name]] = True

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
        skeleton=SkeletonTrack(np.array(sk_times, dtype=np.float64), names, positions, valid),
        targets={c: (np.array(tl), np.array(pl).reshape(-1, 3)) for c, (tl, pl) in targets.items()},
        support=(np.array(sup_t, dtype=np.float64), tuple(sup_s)),
        polygons=(np.array(poly_t, dtype=np.float64), polys),
        commands=joint_track(JOINT_TOPICS["commands"]),
        states=joint_track(JOINT_TOPICS["states"]),
        extra_topics=extra,
    )


def repair_bag(src: Path | str, dst: Path | str) -> Path:
    """Rewrite a (possibly truncated) MCAP bag as a complete one in the new folder ``dst``.

    Every message recovered by :func:`scan_mcap` is copied unchanged (same topics, types, stamps,
    bytes) through ``rosbags``' writer, which adds the summary, footer and metadata.yaml that
    ``ros2 bag`` and indexed readers need. Returns ``dst``.
    """
    rosbag2 = _rosbags().rosbag2
    src_file = _mcap_file(Path(src))
    scan = _scan_buffer(_read(src_file), src_file)
    ts = _typestore()
    dst_path = Path(dst)
    if dst_path.exists():
        raise InvalidInputError(f"{dst_path} exists already; repair_bag writes a new bag folder")
    with rosbag2.Writer(dst_path, version=_BAG_VERSION, storage_plugin=rosbag2.StoragePlugin.MCAP) as writer:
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
