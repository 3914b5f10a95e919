"""A tolerant MCAP scanner: every message of a file, read record by record, without its summary or
footer, so a bag cut short by a killed run reads back up to its last whole chunk.

It is also the bag reader's defence against hostile files (issue 14): every length is checked
against the bytes that are there; a chunk is decompressed only after its declared uncompressed
size has passed the limits (:class:`ScanLimits`: a cap per chunk and a budget for the whole file,
proportional to its size), never into more than that declared size (so a chunk that lies about
its size costs no more memory than an honest one), and every codec error (garbage lz4 or zstd)
becomes a :class:`~naoteleop.errors.FileFormatError` naming the file and the byte offset of the
chunk. Memory: the file once, plus the decompressed chunks (at most the budget).

Record layout (the MCAP specification, https://mcap.dev/spec): after the 8-byte magic, records of
``opcode: u8, length: u64, body``, little-endian; chunks (opcode 0x06) hold schema, channel and
message records, optionally lz4- or zstd-compressed.
"""

from __future__ import annotations

import struct
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from naoteleop.errors import FileFormatError, InputLimitError

MCAP_MAGIC = b"\x89MCAP0\r\n"
_OP_SCHEMA, _OP_CHANNEL, _OP_MESSAGE, _OP_CHUNK = 0x03, 0x04, 0x05, 0x06
_OP_FOOTER, _OP_DATA_END = 0x02, 0x0F
_CODECS = ("", "lz4", "zstd")


@dataclass(frozen=True)
class ScanLimits:
    """How much decompressed data a scan may produce.

    Attributes:
        max_chunk_bytes: largest declared uncompressed size of one chunk [bytes] (rosbags and
            ``ros2 bag`` write chunks of about 1 MiB; the MCAP library's default is 1 MiB too).
        budget_per_file_byte: decompressed bytes allowed in total per byte of the file (compressed
            ROS data rarely shrinks by more than 10x).
        budget_base_bytes: decompressed bytes allowed in total on top of that [bytes].
    """

    max_chunk_bytes: int = 256 * 2**20
    budget_per_file_byte: float = 32.0
    budget_base_bytes: int = 64 * 2**20

    def budget(self, file_size: int) -> int:
        """Decompressed bytes allowed in total for a file of ``file_size`` bytes."""
        return int(self.budget_base_bytes + self.budget_per_file_byte * file_size)


DEFAULT_LIMITS = ScanLimits()


@dataclass(frozen=True)
class RawMessage:
    """One message as stored: topic, ROS type name, log time [ns], CDR bytes."""

    topic: str
    msgtype: str
    log_time_ns: int
    data: bytes


@dataclass
class ScanResult:
    """What a scan found.

    Attributes:
        messages: every message, in file order.
        complete: the data section ended properly (a DataEnd or Footer record was reached).
        schemas: schema id -> (name, encoding, text).
        channels: channel id -> (topic, schema id).
    """

    messages: list[RawMessage] = field(default_factory=list)
    complete: bool = False
    schemas: dict[int, tuple[str, str, str]] = field(default_factory=dict)
    channels: dict[int, tuple[str, int]] = field(default_factory=dict)


def mcap_file(path: Path) -> Path:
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
    """Little-endian reader over a buffer; raises struct.error past ``end``."""

    def __init__(self, buf: memoryview, pos: int, end: int) -> None:
        self.buf = buf
        self.pos = pos
        self.end = end

    def take(self, n: int) -> memoryview:
        if n < 0 or self.pos + n > self.end:
            raise struct.error(f"a field of {n} bytes at {self.pos} runs past its record's end")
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
    """Yield (opcode, body start, body end, whole) for the records in buf[start:end]; the last is
    ``whole=False`` when it runs past ``end`` (a truncated tail), then iteration stops."""
    pos = start
    while pos < end:
        if pos + 9 > end:
            yield 0, pos, end, False
            return
        op = buf[pos]
        (length,) = struct.unpack_from("<Q", buf, pos + 1)
        body = pos + 9
        if length > end - body:
            yield op, body, end, False
            return
        yield op, body, body + length, True
        pos = body + length


def _zstd() -> Any:
    try:
        from compression import zstd  # type: ignore[import-not-found,unused-ignore]  # Python 3.14+
    except ImportError:
        from backports import zstd  # the bag extra's backports.zstd before 3.14
    return zstd


def _decompressor(compression: str) -> Any:
    if compression == "zstd":
        return _zstd().ZstdDecompressor()
    import lz4.frame

    return lz4.frame.LZ4FrameDecompressor()


def inflate(data: memoryview, compression: str, size: int, where: str) -> bytes:
    """Decompress one chunk into exactly its declared ``size`` bytes, never more.

    Args:
        data: the compressed bytes.
        compression: ``""``, ``"lz4"`` or ``"zstd"``.
        size: the declared uncompressed size [bytes], checked against the limits already.
        where: names the file and offset in error messages.

    Raises:
        FileFormatError: unknown codec, data that does not decompress, or a size other than declared.
    """
    if compression not in _CODECS:
        raise FileFormatError(f"{where}: unsupported chunk compression {compression!r}; known: lz4, zstd")
    if compression == "":
        if len(data) != size:
            raise FileFormatError(f"{where}: uncompressed chunk of {len(data)} bytes declares {size}")
        return bytes(data)
    parts: list[bytes] = []
    got = 0
    rest: bytes | memoryview = data
    try:
        while rest and got <= size:  # zstd may hold several frames; each gets a fresh decompressor
            d = _decompressor(compression)
            out = d.decompress(rest, max_length=size + 1 - got)
            parts.append(out)
            got += len(out)
            if not d.eof:
                if got <= size:
                    raise FileFormatError(f"{where}: {compression} data ends in the middle of a frame")
                break
            rest = d.unused_data or b""
    except FileFormatError:
        raise
    except Exception as err:  # ZstdError, lz4's RuntimeError: the codecs' own errors on bad data
        detail = f"{type(err).__name__}: {err}".replace("\n", " ")
        raise FileFormatError(f"{where}: {compression} data does not decompress ({detail})") from err
    if got != size:
        more = "more than" if got > size else f"{got} bytes, not"
        raise FileFormatError(f"{where}: chunk decompresses to {more} the {size} bytes it declares")
    return b"".join(parts)


def scan_bytes(buf: bytes, file: Path, limits: ScanLimits = DEFAULT_LIMITS) -> ScanResult:
    """Scan MCAP bytes (``file`` names them in errors). See the module docstring."""
    if len(buf) < len(MCAP_MAGIC) or buf[: len(MCAP_MAGIC)] != MCAP_MAGIC:
        raise FileFormatError(f"{file}: not an MCAP file (bad magic at offset 0)")
    view = memoryview(buf)
    result = ScanResult()
    budget = limits.budget(len(buf))

    def handle(rec: memoryview, op: int, body: int, end: int, at: int) -> None:
        cur = _Cursor(rec, body, end)
        if op == _OP_SCHEMA:
            sid = cur.u16()
            name = cur.string()
            encoding = cur.string()
            text = bytes(cur.take(cur.u32())).decode("utf-8", errors="replace")
            result.schemas[sid] = (name, encoding, text)
        elif op == _OP_CHANNEL:
            cid = cur.u16()
            sid = cur.u16()
            topic = cur.string()
            result.channels[cid] = (topic, sid)
        elif op == _OP_MESSAGE:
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

    for op, body, end, whole in _records(view, len(MCAP_MAGIC), len(view)):
        if not whole:
            break  # truncated tail: keep everything before it
        at = body - 9
        try:
            if op == _OP_CHUNK:
                cur = _Cursor(view, body, end)
                cur.u64()  # message start time
                cur.u64()  # message end time
                size = cur.u64()
                cur.u32()  # crc (rosbags writes 0)
                compression = cur.string()
                data = cur.take(cur.u64())
                where = f"{file}: chunk at offset {at}"
                if size > limits.max_chunk_bytes:
                    raise InputLimitError(
                        f"{where} declares {size} uncompressed bytes, over the limit of"
                        f" {limits.max_chunk_bytes} for one chunk"
                    )
                if size > budget:
                    raise InputLimitError(
                        f"{where} declares {size} uncompressed bytes, over what is left of the budget"
                        f" for this {len(buf)}-byte file ({budget} bytes; ScanLimits)"
                    )
                budget -= size
                inner = memoryview(inflate(data, compression, size, where))
                for iop, ibody, iend, iwhole in _records(inner, 0, len(inner)):
                    if not iwhole:
                        raise FileFormatError(f"{where}: a record inside the chunk runs past its end")
                    handle(inner, iop, ibody, iend, at)
            elif op in (_OP_DATA_END, _OP_FOOTER):
                result.complete = True
                break
            else:
                handle(view, op, body, end, at)
        except FileFormatError:
            raise
        except (struct.error, UnicodeDecodeError, ValueError, IndexError) as err:
            raise FileFormatError(
                f"{file}: malformed MCAP record (opcode {op:#04x}) at offset {at}: {err}"
            ) from err
    return result


def read_file(file: Path) -> bytes:
    """The bytes of ``file``, or FileFormatError naming it."""
    try:
        return file.read_bytes()
    except OSError as err:
        raise FileFormatError(f"{file}: cannot read: {err.strerror}") from err


def scan_file(path: Path | str, limits: ScanLimits = DEFAULT_LIMITS) -> tuple[Path, ScanResult]:
    """(the .mcap file, its scan) of a bag folder or .mcap file."""
    file = mcap_file(Path(path))
    return file, scan_bytes(read_file(file), file, limits)


def scan_mcap(path: Path | str, limits: ScanLimits = DEFAULT_LIMITS) -> tuple[list[RawMessage], bool]:
    """Read every message of an MCAP file by scanning its records, without its summary or footer.

    A truncated tail (a run killed mid-write) ends the scan at the last whole record; a chunk cut
    short is dropped whole. Returns (messages in file order, complete) where ``complete`` tells
    whether the data section ended properly (DataEnd or Footer record).

    Raises:
        FileFormatError: missing file, not MCAP, or a malformed record (names file and offset).
        InputLimitError: a chunk over ``limits`` (a decompression bomb).
    """
    _, result = scan_file(path, limits)
    return result.messages, result.complete
