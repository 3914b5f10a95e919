"""Frames per second of batch retargeting (naoteleop.retarget.retarget) on whole clips.

Clips: the CMU BVH clips in ../shared/data/mocap (if present) and the synthetic motions. Each
clip is loaded once and retargeted ``--runs`` times; the median wall time gives frames/s.
Also times the streaming Retargeter (one update per frame) on one clip.

    .venv/bin/python bench/retarget_bench.py [--runs 7] [--json] [--no-filter]
"""

from __future__ import annotations

import argparse
import json
import statistics
import time
from pathlib import Path

import figures  # bench/figures.py: --write

from naoteleop.retarget import Retargeter, retarget
from naoteleop.sources import SYNTHETIC_MOTIONS, load, synthetic

MOCAP = Path(__file__).resolve().parents[1] / "data" / "mocap"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=7)
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.add_argument("--no-filter", action="store_true", help="retarget without the One-Euro filter")
    parser.add_argument(
        "--write",
        action="store_true",
        help="write bench/results/retarget.{json,md} (for the READMEs: make figures)",
    )
    args = parser.parse_args()
    started = figures.now()
    clips = {}
    if MOCAP.is_dir():
        for path in sorted(MOCAP.glob("*.bvh")):
            clips[path.name] = load(path)
    for name in SYNTHETIC_MOTIONS:
        clips[f"synthetic:{name}"] = synthetic(name)
    options = {"filter": None} if args.no_filter else {}
    results = {}
    for name, motion in clips.items():
        times = []
        for _ in range(args.runs):
            t0 = time.perf_counter()
            retarget(motion, **options)  # type: ignore[arg-type]
            times.append(time.perf_counter() - t0)
        median = statistics.median(times)
        results[name] = {"frames": len(motion), "median_s": median, "frames_per_s": len(motion) / median}
    # streaming, one frame at a time (the controller's path)
    motion = next(iter(clips.values()))
    frames = list(motion.frames())
    stream_times = []
    for _ in range(max(1, args.runs // 2)):
        r = Retargeter(human_leg_length=motion.leg_length(), **options)  # type: ignore[arg-type]
        t0 = time.perf_counter()
        for f in frames:
            r.update(f)
        stream_times.append(time.perf_counter() - t0)
    stream = len(frames) / statistics.median(stream_times)
    summary = {
        "clips": results,
        "min_frames_per_s": min(v["frames_per_s"] for v in results.values()),
        "streaming_frames_per_s": stream,
        "streaming_clip": next(iter(clips)),
        "filter": not args.no_filter,
        "runs": args.runs,
    }
    if args.write:
        rows = [(name, r["frames"], f"{r['frames_per_s']:,.0f}") for name, r in results.items()]
        rows.append((f"streaming `Retargeter.update`, {summary['streaming_clip']}", "", f"{stream:,.0f}"))
        note = (
            f"Retargeting, median of {args.runs} runs{'' if summary['filter'] else ' (no filter)'}:"
            " batch `retarget()` per clip (target >= 10,000 frames/s), then the streaming path."
        )
        figures.write(
            "retarget", summary, note + "\n\n" + figures.table(("motion", "frames", "frames/s"), rows),
            started=started,
        )  # fmt: skip
    if args.json:
        print(json.dumps(summary, indent=2))
        return
    for name, r in results.items():
        print(
            f"{name:32s} {r['frames']:6d} frames  {r['frames_per_s']:10.0f} frames/s  (median of {args.runs})"
        )
    print(f"{'minimum':32s} {'':13s} {summary['min_frames_per_s']:10.0f} frames/s (target >= 10000)")
    print(f"streaming Retargeter.update on {summary['streaming_clip']}: {stream:.0f} frames/s")


if __name__ == "__main__":
    main()
