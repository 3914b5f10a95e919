"""Hostile bag files (issue 14): garbage lz4 / zstd chunks, decompression bombs, declared sizes out
of proportion to the file, and a hypothesis fuzz of the bag reader. Every fault is a
FileFormatError naming the file (and, for a chunk, its byte offset); a bomb is refused without
the memory it asks for; ``naoteleop replay`` says it in one line with exit status 2."""

from __future__ import annotations

import os
import struct
import subprocess
import sys
import tracemalloc
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from naoteleop.errors import FileFormatError, InputLimitError
from naoteleop.record import OPENNI_JOINTS, BagRecorder, ScanLimits, read_bag, scan_mcap
from naoteleop.sources import load

MAGIC = b"\x89MCAP0\r\n"
START_NS = 1_700_000_000_000_000_000


def _record(op: int, body: bytes) -> bytes:
    return bytes([op]) + struct.pack("<Q", len(body)) + body


def _string(text: str) -> bytes:
    raw = text.encode()
    return struct.pack("<I", len(raw)) + raw


def _chunk(compression: str, declared: int, payload: bytes) -> bytes:
    """An MCAP Chunk record (opcode 0x06) as the specification lays it out."""
    body = struct.pack("<QQQI", 0, 0, declared, 0) + _string(compression)
    return _record(0x06, body + struct.pack("<Q", len(payload)) + payload)


def _mcap(*records: bytes) -> bytes:
    header = _record(0x01, _string("ros2") + _string("hand-made"))
    return MAGIC + header + b"".join(records) + _record(0x0F, struct.pack("<I", 0))


def _zstd() -> object:
    try:
        from compression import zstd  # type: ignore[import-not-found,unused-ignore]
    except ImportError:
        from backports import zstd
    return zstd


def _zstd_rle_bomb(total: int) -> bytes:
    """A valid zstd frame of ``total`` zero bytes made of 128 KiB RLE blocks (4 bytes each):
    2.5 GiB in about 82 KB, built without compressing anything."""
    block = 128 * 1024
    assert total % block == 0
    n = total // block
    # magic, frame header descriptor (8-byte content size, no single segment), window 2^17, size
    frame = struct.pack("<IBB", 0xFD2FB528, 0xC0, 0x38) + struct.pack("<Q", total)
    rle = (1 << 1) | (block << 3)  # Block_Type 1 (RLE), Block_Size = bytes regenerated
    blocks = struct.pack("<I", rle)[:3] + b"\x00"
    last = struct.pack("<I", rle | 1)[:3] + b"\x00"
    return frame + blocks * (n - 1) + last


@pytest.fixture(scope="module")
def bag(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A small naoteleop bag: 40 ticks, all topics."""
    path = tmp_path_factory.mktemp("hostile") / "run"
    rng = np.random.default_rng(7)
    with BagRecorder(path, start_ns=START_NS) as rec:
        for i in range(40):
            t = i * 0.01
            rec.write_skeleton(t, OPENNI_JOINTS, rng.normal(size=(15, 3)))
            rec.write_targets(t, {"RArm": rng.normal(size=3)})
            rec.write_support(t, "double", rng.normal(size=(4, 2)))
            rec.write_joints(t, "commands", ["a", "b"], rng.normal(size=2))
    return path / "run.mcap"


def _recompressed(src: Path, dst: Path, codec: str) -> Path:
    """``src`` with every uncompressed chunk rewritten as an lz4 or zstd chunk (the other records
    are copied; the message indexes' offsets go stale, which a scanner does not read)."""
    import lz4.frame

    compress = lz4.frame.compress if codec == "lz4" else _zstd().compress  # type: ignore[attr-defined]
    data = src.read_bytes()
    out = bytearray(data[:8])
    pos = 8
    while pos < len(data) - 8:
        op = data[pos]
        (length,) = struct.unpack_from("<Q", data, pos + 1)
        body = data[pos + 9 : pos + 9 + length]
        if op == 0x06:
            start, end, size, crc = struct.unpack_from("<QQQI", body, 0)
            (clen,) = struct.unpack_from("<I", body, 28)
            assert clen == 0  # uncompressed, as naoteleop writes
            (n,) = struct.unpack_from("<Q", body, 32)
            raw = body[40 : 40 + n]
            packed = compress(raw)
            new = (
                struct.pack("<QQQI", start, end, size, crc) + _string(codec) + struct.pack("<Q", len(packed))
            )
            out += _record(0x06, new + packed)
        else:
            out += data[pos : pos + 9 + length]
        pos += 9 + length
    out += data[pos:]
    dst.write_bytes(bytes(out))
    return dst


@pytest.mark.parametrize("codec", ["lz4", "zstd"])
def test_compressed_chunks_read_back_the_same(tmp_path: Path, bag: Path, codec: str) -> None:
    plain = read_bag(bag)
    packed = _recompressed(bag, tmp_path / f"{codec}.mcap", codec)
    assert packed.stat().st_size < bag.stat().st_size  # compressed for real
    got = read_bag(packed)
    np.testing.assert_array_equal(got.skeleton.positions, plain.skeleton.positions)
    np.testing.assert_array_equal(got.commands.positions, plain.commands.positions)
    assert got.complete and len(got.skeleton.times) == 40


@pytest.mark.parametrize("codec", ["lz4", "zstd"])
def test_garbage_chunk_names_file_and_offset(tmp_path: Path, codec: str) -> None:
    path = tmp_path / f"garbage-{codec}.mcap"
    data = _mcap(_chunk(codec, 1000, b"\x04\x22\x4d\x18 this is not compressed data " * 20))
    path.write_bytes(data)
    offset = 8 + 9 + struct.unpack_from("<Q", data, 9)[0]  # after the magic and the header record
    with pytest.raises(FileFormatError, match=rf"garbage-{codec}\.mcap: chunk at offset {offset}: {codec}"):
        read_bag(path)


def test_chunk_that_ends_early_or_runs_long(tmp_path: Path) -> None:
    zstd = _zstd()
    payload = zstd.compress(b"\x00" * 5000)  # type: ignore[attr-defined]
    short = tmp_path / "short.mcap"
    short.write_bytes(_mcap(_chunk("zstd", 5000, payload[: len(payload) // 2])))
    with pytest.raises(FileFormatError, match=r"short\.mcap: chunk at offset \d+"):
        read_bag(short)
    lying = tmp_path / "lying.mcap"
    lying.write_bytes(_mcap(_chunk("zstd", 4000, payload)))  # 5000 bytes inside, 4000 declared
    with pytest.raises(FileFormatError, match=r"lying\.mcap: chunk at offset \d+: .*more than the 4000"):
        read_bag(lying)
    odd = tmp_path / "odd.mcap"
    odd.write_bytes(_mcap(_chunk("brotli", 10, b"0123456789")))
    with pytest.raises(FileFormatError, match=r"odd\.mcap: .*'brotli'"):
        read_bag(odd)


def test_zip_bomb_is_refused_with_bounded_memory(tmp_path: Path) -> None:
    """82 KB of zstd that expands to 2.5 GiB: declared honestly it is refused before any
    decompression; declared as 1 MiB it is decompressed no further than 1 MiB + 1 byte."""
    total = 5 * 2**29  # 2.5 GiB
    frame = _zstd_rle_bomb(total)
    assert 80_000 < len(frame) < 84_000
    honest = tmp_path / "bomb.mcap"
    honest.write_bytes(_mcap(_chunk("zstd", total, frame)))
    lying = tmp_path / "bomb-lying.mcap"
    lying.write_bytes(_mcap(_chunk("zstd", 2**20, frame)))
    tracemalloc.start()
    try:
        with pytest.raises(InputLimitError, match=r"bomb\.mcap: chunk at offset \d+ declares 2684354560"):
            read_bag(honest)
        with pytest.raises(FileFormatError, match=r"bomb-lying\.mcap: chunk at offset \d+: .*more than"):
            read_bag(lying)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert peak < 16 * 2**20, f"peak {peak / 2**20:.1f} MiB"


def test_total_budget_is_proportional_to_the_file(tmp_path: Path) -> None:
    zstd = _zstd()
    raw = _record(0x80, b"\x00" * (2**20 - 9))  # one record of a private opcode, skipped
    chunk = _chunk("zstd", len(raw), zstd.compress(raw))  # type: ignore[attr-defined]
    path = tmp_path / "many.mcap"
    path.write_bytes(_mcap(*[chunk] * 12))  # 12 MiB from a few hundred bytes
    small = ScanLimits(budget_per_file_byte=32.0, budget_base_bytes=4 * 2**20)
    with pytest.raises(InputLimitError, match=r"many\.mcap: chunk at offset \d+ declares 1048576.*budget"):
        scan_mcap(path, small)
    assert scan_mcap(path)[1]  # the default budget (64 MiB + 32 x size) takes it


def test_replay_of_a_hostile_bag_is_one_line_and_status_2(tmp_path: Path) -> None:
    path = tmp_path / "bomb.mcap"
    path.write_bytes(_mcap(_chunk("zstd", 5 * 2**29, _zstd_rle_bomb(5 * 2**29))))
    env = {**os.environ, "PYTHONPATH": str(Path(__file__).resolve().parents[1])}
    for bad in (path, tmp_path / "garbage.mcap"):
        if bad.name == "garbage.mcap":
            bad.write_bytes(_mcap(_chunk("lz4", 100, b"garbage" * 10)))
        result = subprocess.run(
            [sys.executable, "-m", "naoteleop.cli", "replay", str(bad), "--out", str(tmp_path / "o")],
            capture_output=True,
            text=True,
            env=env,
            timeout=120,
        )
        assert result.returncode == 2, result.stderr
        assert result.stderr.strip().count("\n") == 0, result.stderr
        assert bad.name in result.stderr and "offset" in result.stderr and "Traceback" not in result.stderr


_EDITS = st.lists(
    st.tuples(
        st.sampled_from(["flip", "u64", "u32", "truncate", "insert", "delete"]),
        st.floats(0, 1),
        st.one_of(
            st.sampled_from([0, 1, 2**31 - 1, 2**32 - 1, 2**62, 2**64 - 1]),
            st.integers(0, 2**64 - 1),
        ),
        st.binary(min_size=1, max_size=16),
    ),
    min_size=1,
    max_size=4,
)


def _mutate(data: bytes, edits: list[tuple[str, float, int, bytes]]) -> bytes:
    out = bytearray(data)
    for kind, where, value, blob in edits:
        i = min(int(where * len(out)), max(len(out) - 1, 0))
        if kind == "flip" and out:
            out[i] ^= 1 << (value % 8)
        elif kind == "u64" and len(out) >= 8:
            struct.pack_into("<Q", out, min(i, len(out) - 8), value)
        elif kind == "u32" and len(out) >= 4:
            struct.pack_into("<I", out, min(i, len(out) - 4), value % 2**32)
        elif kind == "truncate":
            del out[i:]
        elif kind == "insert":
            out[i:i] = blob
        else:
            del out[i : i + 1 + value % 64]
    return bytes(out)


def _reads_or_names_the_file(path: Path) -> None:
    """Both bag paths (read_bag and sources.load) return a finite result or raise a
    FileFormatError naming the file: never another exception."""
    try:
        rec = read_bag(path)
        assert np.isfinite(rec.skeleton.positions).all() and np.isfinite(rec.skeleton.times).all()
    except FileFormatError as exc:
        assert path.name in str(exc)
    try:
        m = load(path)
        assert np.isfinite(m.positions).all()
    except FileFormatError as exc:
        assert path.name in str(exc)


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(edits=_EDITS, codec=st.sampled_from(["", "lz4", "zstd"]))
def test_fuzz_bag_reads_or_raises_file_format_error(
    tmp_path: Path, bag: Path, edits: list[tuple[str, float, int, bytes]], codec: str
) -> None:
    base = bag if not codec else _recompressed(bag, tmp_path / f"base-{codec}.mcap", codec)
    path = tmp_path / "fuzz.mcap"
    path.write_bytes(_mutate(base.read_bytes(), edits))
    _reads_or_names_the_file(path)
