"""Hostile and large input files (issue 14): what a BVH or a bag can cost naoteleop to read.

    .venv/bin/python bench/hostile_files.py [--bvh-mb 62] [--repeats 3] [--no-peer] [--json] [--write]

Each case runs in a child process of its own (its peak RSS is the figure), ``--repeats`` times
(medians):

* a genuine BVH of about ``--bvh-mb`` MB (01_01.bvh's frames repeated): load time and peak RSS
  against the file size, for today's loader and, as the peer in the same run, the loader of
  commit 9286cdf (before the streaming parser; read from git);
* 10,000 joints of one name: today's loader (it fails: no humanoid); both loaders on 2,500;
* bags: a zstd chunk of 82 KB that expands to 2.5 GiB (a decompression bomb, declared honestly
  and declared as 1 MiB), and garbage lz4 / zstd chunks: time to the error and peak RSS.
"""

from __future__ import annotations

import argparse
import json
import statistics
import struct
import subprocess
import sys
import tempfile
from pathlib import Path
from typing import Any

import figures  # bench/figures.py: --write

ROOT = Path(__file__).resolve().parent.parent
PEER_COMMIT = "9286cdf"  # the last commit with the old sources/bvh.py
LZ4_MAGIC, ZSTD_MAGIC = b"\x04\x22\x4d\x18", b"\x28\xb5\x2f\xfd"  # frame magics, then garbage

_CHILD = r"""
import json, resource, sys, time, importlib.util
kind, path = sys.argv[1], sys.argv[2]
if kind == "peer-bvh":
    spec = importlib.util.spec_from_file_location("old_bvh", sys.argv[3])
    mod = importlib.util.module_from_spec(spec); sys.modules["old_bvh"] = mod; spec.loader.exec_module(mod)
    load = mod.load_bvh
elif kind == "bvh":
    from naoteleop.sources.bvh import load_bvh as load
else:
    from naoteleop.record import read_bag as load
base = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
t = time.perf_counter()
try:
    result = load(path)
    outcome = f"loaded: {len(result)} frames" if hasattr(result, "__len__") else "read"
except Exception as exc:
    outcome = f"{type(exc).__name__}: {exc}"[:160]
wall = time.perf_counter() - t
print(json.dumps({"wall_s": wall, "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
                  "start_rss_mb": base / 1024, "outcome": outcome}))
"""


def child(kind: str, path: Path, *extra: str) -> dict[str, Any]:
    out = subprocess.run(
        [sys.executable, "-c", _CHILD, kind, str(path), *extra], capture_output=True, text=True, check=True
    )
    return dict(json.loads(out.stdout.strip().splitlines()[-1]))


def repeated(repeats: int, kind: str, path: Path, *extra: str) -> dict[str, Any]:
    runs = [child(kind, path, *extra) for _ in range(repeats)]
    return {
        "wall_s": statistics.median(r["wall_s"] for r in runs),
        "peak_rss_mb": statistics.median(r["peak_rss_mb"] for r in runs),
        "start_rss_mb": statistics.median(r["start_rss_mb"] for r in runs),
        "outcome": runs[0]["outcome"],
    }


def big_bvh(folder: Path, megabytes: float) -> Path:
    text = (ROOT / "data" / "mocap" / "01_01.bvh").read_text()
    head, motion = text.split("MOTION", 1)
    frames = motion.strip().splitlines()[2:]
    per_copy = sum(len(f) + 1 for f in frames)
    copies = max(1, round(megabytes * 1e6 / per_copy))
    path = folder / "long.bvh"
    with path.open("w") as f:
        f.write(f"{head}MOTION\nFrames: {len(frames) * copies}\nFrame Time: 0.008333\n")
        for _ in range(copies):
            f.write("\n".join(frames) + "\n")
    return path


def same_name_bvh(folder: Path, n: int) -> Path:
    joint = "JOINT a\n{\nOFFSET 0 1 0\nCHANNELS 3 Zrotation Xrotation Yrotation\n"
    text = (
        "HIERARCHY\nROOT a\n{\nOFFSET 0 0 0\nCHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation"
        " Yrotation\n" + joint * (n - 1) + "End Site\n{\nOFFSET 0 1 0\n}\n" + "}\n" * n
        + "MOTION\nFrames: 1\nFrame Time: 0.01\n" + " ".join(["0"] * (3 * n + 3)) + "\n"
    )  # fmt: skip
    path = folder / f"same_name_{n}.bvh"
    path.write_text(text)
    return path


def _record(op: int, body: bytes) -> bytes:
    return bytes([op]) + struct.pack("<Q", len(body)) + body


def _string(text: str) -> bytes:
    return struct.pack("<I", len(text)) + text.encode()


def mcap_with_chunk(path: Path, compression: str, declared: int, payload: bytes) -> Path:
    chunk = struct.pack("<QQQI", 0, 0, declared, 0) + _string(compression) + struct.pack("<Q", len(payload))
    header = _record(0x01, _string("ros2") + _string("bench"))
    path.write_bytes(b"\x89MCAP0\r\n" + header + _record(0x06, chunk + payload) + _record(0x0F, b"\0" * 4))
    return path


def zstd_bomb(total: int) -> bytes:
    """A zstd frame of ``total`` zeros in 128 KiB RLE blocks of 4 bytes each."""
    block = 128 * 1024
    n = total // block
    rle = (1 << 1) | (block << 3)
    frame = struct.pack("<IBB", 0xFD2FB528, 0xC0, 0x38) + struct.pack("<Q", total)
    return frame + (struct.pack("<I", rle)[:3] + b"\0") * (n - 1) + struct.pack("<I", rle | 1)[:3] + b"\0"


def measure(args: argparse.Namespace) -> dict[str, Any]:
    result: dict[str, Any] = {"repeats": args.repeats}
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        peer = None
        if not args.no_peer:
            old = subprocess.run(
                ["git", "-C", str(ROOT), "show", f"{PEER_COMMIT}:naoteleop/sources/bvh.py"],
                capture_output=True, text=True, check=True,
            ).stdout  # fmt: skip
            peer = folder / "old_bvh.py"
            peer.write_text(old)
        big = big_bvh(folder, args.bvh_mb)
        size_mb = big.stat().st_size / 2**20
        result["bvh_large"] = {"file_mb": size_mb, "ours": repeated(args.repeats, "bvh", big)}
        if peer is not None:
            result["bvh_large"]["peer"] = repeated(1, "peer-bvh", big, str(peer))
        result["bvh_same_name_10000"] = repeated(args.repeats, "bvh", same_name_bvh(folder, 9999))
        small = same_name_bvh(folder, 2500)
        result["bvh_same_name_2500"] = {"ours": repeated(args.repeats, "bvh", small)}
        if peer is not None:
            result["bvh_same_name_2500"]["peer"] = repeated(1, "peer-bvh", small, str(peer))
        total = 5 * 2**29
        bomb = zstd_bomb(total)
        cases = {
            "bag_zstd_bomb_declared": mcap_with_chunk(folder / "bomb.mcap", "zstd", total, bomb),
            "bag_zstd_bomb_lying": mcap_with_chunk(folder / "lying.mcap", "zstd", 2**20, bomb),
            "bag_garbage_lz4": mcap_with_chunk(folder / "g4.mcap", "lz4", 4096, LZ4_MAGIC + b"x" * 4000),
            "bag_garbage_zstd": mcap_with_chunk(folder / "gz.mcap", "zstd", 4096, ZSTD_MAGIC + b"x" * 4000),
        }  # fmt: skip
        result["bomb_file_kb"] = (folder / "bomb.mcap").stat().st_size / 1000
        for name, path in cases.items():
            result[name] = repeated(args.repeats, "bag", path)
    return result


def markdown(r: dict[str, Any]) -> str:
    def row(what: str, m: dict[str, Any]) -> tuple[str, ...]:
        return (what, f"{m['wall_s']:.2f}", f"{m['peak_rss_mb']:.0f}", m["outcome"].split(":")[0])

    big = r["bvh_large"]
    rows = [row(f"BVH, {big['file_mb']:.0f} MiB (01_01 repeated)", big["ours"])]
    if "peer" in big:
        rows.append(row(f"... the loader of {PEER_COMMIT} (peer)", big["peer"]))
    rows.append(row("BVH, 10,000 joints of one name", r["bvh_same_name_10000"]))
    rows.append(row("BVH, 2,500 joints of one name", r["bvh_same_name_2500"]["ours"]))
    if "peer" in r["bvh_same_name_2500"]:
        rows.append(row(f"... the loader of {PEER_COMMIT} (peer)", r["bvh_same_name_2500"]["peer"]))
    kb = r["bomb_file_kb"]
    rows.append(row(f"bag, zstd bomb {kb:.0f} KB -> 2.5 GiB, declared", r["bag_zstd_bomb_declared"]))
    rows.append(row(f"bag, zstd bomb {kb:.0f} KB -> 2.5 GiB, declared 1 MiB", r["bag_zstd_bomb_lying"]))
    rows.append(row("bag, garbage lz4 chunk", r["bag_garbage_lz4"]))
    rows.append(row("bag, garbage zstd chunk", r["bag_garbage_zstd"]))
    base = r["bvh_large"]["ours"]["start_rss_mb"]
    note = (
        f"Reading hostile and large files, each case in a fresh process (median of {r['repeats']};"
        f" peers once); peak RSS includes the interpreter and numpy, about {base:.0f} MB."
    )
    header = ("file", "time [s]", "peak RSS [MB]", "outcome")
    return note + "\n\n" + figures.table(header, rows)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--bvh-mb", type=float, default=62.0, help="size of the large BVH [MB] (default 62)")
    parser.add_argument("--repeats", type=int, default=3, help="runs per case (default 3)")
    parser.add_argument("--no-peer", action="store_true", help="skip the old loader (it takes ~1 GB, ~30 s)")
    parser.add_argument("--json", action="store_true", help="print JSON")
    parser.add_argument("--write", action="store_true", help="write bench/results/hostile_files.{json,md}")
    args = parser.parse_args(argv)
    started = figures.now()
    result = measure(args)
    md = markdown(result)
    print(json.dumps(result, indent=2) if args.json else md)
    if args.write:
        figures.write("hostile_files", result, md, started=started)
    return 0


if __name__ == "__main__":
    sys.exit(main())
