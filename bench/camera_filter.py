"""Tune the camera's One-Euro filter on video, and plot what it does to the arm targets.

    .venv/bin/python bench/camera_filter.py [--video PATH] [--write]

The noise is MediaPipe's own, measured on a video of real images: the cameraman photo with a
shaky camera (``naoteleop.sources.camera.demo_video``, ``shaky=True``: every frame shifted up to
3 px, scaled up to 1 %, rotated up to 0.5 degrees, independently; 8 s at 25 fps) unless ``--video``
names another video of a person standing still. A still person's joints should not move, so what
moves is noise; the video's per-joint median is taken as the truth. To measure lag as well, a known
arm motion is added to the measured joints (elbows and hands, half as much on the elbows; two
sines of 0.5 and 1.3 Hz in depth and across, peak hand speed about 1.2 m/s): the filter sees
real noise on a moving arm whose truth is known.

The filter has two independent parts (depth x, image plane y/z), each tuned by a grid search of
(min_cutoff, beta) that minimises the RMS error of the shoulders, elbows and hands against the
truth. ``--write`` leaves bench/results/camera_filter.{json,md} and camera_filter.png (the right
arm's target at robot scale, raw and filtered, against the truth).
"""

from __future__ import annotations

import argparse
import itertools
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

import figures  # noqa: E402  (bench/figures.py: --write)

from naoteleop.retarget import Retargeter  # noqa: E402  (after the path set-up)
from naoteleop.skeleton import FloatArray, Motion  # noqa: E402
from naoteleop.sources.camera import stream  # noqa: E402
from naoteleop.sources.camera.demo_video import make_video  # noqa: E402

RESULTS = figures.RESULTS
ARM_JOINTS = ("left_shoulder", "left_elbow", "left_hand", "right_shoulder", "right_elbow", "right_hand")
MIN_CUTOFFS = (0.35, 0.6, 1.0, 1.5, 2.5, 4.0, 6.0, 10.0)
BETAS = (0.0, 1.0, 2.0, 4.0, 8.0, 16.0, 32.0)


def added_motion(times: FloatArray) -> FloatArray:
    """(N, 3) the known hand motion added to the video [m]: depth and across, two sines."""
    s = np.sin(2 * np.pi * 0.5 * times) * 0.12 + np.sin(2 * np.pi * 1.3 * times + 1.0) * 0.06
    c = np.cos(2 * np.pi * 0.5 * times + 0.4) * 0.10 + np.sin(2 * np.pi * 1.3 * times) * 0.05
    return np.stack([s, c, 0.5 * c], axis=1)


def arm_series(motion: Motion) -> tuple[FloatArray, FloatArray, FloatArray, np.ndarray]:
    """(times (N,), measured (N, 6, 3) with the known motion added, truth (N, 6, 3), validity
    (N, 6)) of :data:`ARM_JOINTS`."""
    cols = [motion.index(j) for j in ARM_JOINTS]
    t = np.asarray(motion.times) - motion.times[0]
    measured = np.array(motion.positions[:, cols])
    valid = np.array(motion.valid[:, cols])
    still = np.array([np.median(measured[valid[:, k], k], axis=0) for k in range(len(cols))])
    add = added_motion(t)
    weight = np.array([0.0, 0.5, 1.0, 0.0, 0.5, 1.0])[None, :, None]
    truth = still[None] + weight * add[:, None, :]
    return t, measured - still[None] + truth, truth, valid


def filtered(
    t: FloatArray, x: FloatArray, valid: np.ndarray, cols: list[int], mc: float, beta: float
) -> FloatArray:
    """The (N, K, len(cols)) output of one One-Euro part on columns ``cols`` of ``x``."""
    flt = stream.CameraFilter(mc, beta, mc, beta)
    part = flt.depth if cols == [0] else flt.plane
    out = np.empty((*x.shape[:2], len(cols)))
    for i in range(len(t)):
        p = np.where(valid[i][:, None], x[i][:, cols], np.nan)
        out[i] = part(float(t[i]), p)
    return out


def rms(a: FloatArray) -> float:
    return float(np.sqrt(np.nanmean(np.square(a))))


def tune(t: FloatArray, x: FloatArray, truth: FloatArray, valid: np.ndarray, cols: list[int]) -> dict:
    grid = []
    for mc, beta in itertools.product(MIN_CUTOFFS, BETAS):
        err = filtered(t, x, valid, cols, mc, beta) - truth[..., cols]
        grid.append({"min_cutoff": mc, "beta": beta, "rms_m": rms(err[valid])})
    best = min(grid, key=lambda g: g["rms_m"])
    raw = rms((x - truth)[..., cols][valid])
    return {"best": best, "raw_rms_m": raw, "grid": grid}


def targets(motion: Motion, positions: FloatArray) -> FloatArray:
    """(N, 3) the right arm's target (robot torso frame) of ``motion`` with its arm joints set to
    ``positions`` (no filter in the retargeting: only the camera filter's effect shows)."""
    cols = [motion.index(j) for j in ARM_JOINTS]
    pos = np.array(motion.positions)
    pos[:, cols] = positions
    moved = motion.replace(positions=pos)
    r = Retargeter(filter=None)
    return np.array([r.update(moved.frame(i)).points["RArm"] for i in range(len(moved))])


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--video", type=Path, default=None, help="a video of a person standing still")
    parser.add_argument("--write", action="store_true", help="write bench/results/camera_filter.*")
    args = parser.parse_args()
    t0 = time.perf_counter()
    started = figures.now()
    with tempfile.TemporaryDirectory() as tmp:
        video = args.video or make_video(
            Path(tmp) / "shaky.mp4", "camera", seconds=8.0, fps=25.0, shaky=True,
            shift_px=3.0, scale=0.01, angle_deg=0.5,
        )  # fmt: skip
        motion = stream.load_camera(video, stream.CameraOptions(filter=None))
    t, x, truth, valid = arm_series(motion)
    depth = tune(t, x, truth, valid, [0])
    plane = tune(t, x, truth, valid, [1, 2])
    tuned = {
        "depth_min_cutoff": depth["best"]["min_cutoff"], "depth_beta": depth["best"]["beta"],
        "plane_min_cutoff": plane["best"]["min_cutoff"], "plane_beta": plane["best"]["beta"], "d_cutoff": 1.0,
    }  # fmt: skip
    flt = stream.make_filter(tuned)
    assert flt is not None
    out = np.array([flt(float(t[i]), x[i], valid[i]) for i in range(len(t))])
    shipped = stream.make_filter(stream.DEFAULT_CAMERA_FILTER)
    assert shipped is not None
    out_shipped = np.array([shipped(float(t[i]), x[i], valid[i]) for i in range(len(t))])
    raw_target, filt_target, true_target = targets(motion, x), targets(motion, out), targets(motion, truth)
    ok = valid[:, 3:].all(axis=1)  # the right arm's joints
    rows = {
        "raw": (rms((x - truth)[valid]), rms((raw_target - true_target)[ok])),
        "tuned": (rms((out - truth)[valid]), rms((filt_target - true_target)[ok])),
        "shipped (DEFAULT_CAMERA_FILTER)": (
            rms((out_shipped - truth)[valid]),
            rms((targets(motion, out_shipped) - true_target)[ok]),
        ),
    }
    md = (
        f"One-Euro filter of the camera source, tuned on {len(t)} frames of "
        f"{'the shaky-camera video' if args.video is None else args.video.name} (MediaPipe's noise) "
        "with a known "
        "arm motion added; RMS error against the truth.\n\n"
        "| filter | depth x: min_cutoff [Hz], beta | plane y/z: min_cutoff [Hz], beta "
        "| arm joints RMS [mm] | right-arm target RMS [mm] |\n|---|---|---|---:|---:|\n"
    )
    shipped_options = stream.DEFAULT_CAMERA_FILTER
    params = {
        "raw": ("-", "-"),
        "tuned": (
            f"{tuned['depth_min_cutoff']}, {tuned['depth_beta']}",
            f"{tuned['plane_min_cutoff']}, {tuned['plane_beta']}",
        ),
        "shipped (DEFAULT_CAMERA_FILTER)": (
            f"{shipped_options['depth_min_cutoff']}, {shipped_options['depth_beta']}",
            f"{shipped_options['plane_min_cutoff']}, {shipped_options['plane_beta']}",
        ),
    }
    for name, (joints_rms, target_rms) in rows.items():
        depth_p, plane_p = params[name]
        md += f"| {name} | {depth_p} | {plane_p} | {joints_rms * 1e3:.1f} | {target_rms * 1e3:.1f} |\n"
    md += (
        f"\nRaw noise per axis (RMS, mm): depth x {depth['raw_rms_m'] * 1e3:.1f}, "
        f"image plane y/z {plane['raw_rms_m'] * 1e3:.1f}.\n"
    )
    print(md)
    if args.write:
        rms_m = {k: {"joints": v[0], "right_arm_target": v[1]} for k, v in rows.items()}
        video_name = str(args.video or "demo_video camera 8 s 25 fps, shaky")
        raw = {"tuned": tuned, "depth": depth, "plane": plane, "rms_m": rms_m, "frames": len(t),
               "video": video_name, "wall_s": time.perf_counter() - t0}  # fmt: skip
        figures.write("camera_filter", raw, md, started=started)
        plot(t, raw_target, filt_target, true_target, RESULTS / "camera_filter.png")


def plot(t: FloatArray, raw: FloatArray, filt: FloatArray, truth: FloatArray, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(3, 1, figsize=(8, 6.5), sharex=True)
    for k, (ax, axis) in enumerate(zip(axes, ("x (forward)", "y (left)", "z (up)"), strict=True)):
        ax.plot(t, raw[:, k] * 1e3, color="0.6", lw=0.8, label="raw (MediaPipe)")
        ax.plot(t, filt[:, k] * 1e3, color="C0", lw=1.4, label="One-Euro (tuned)")
        ax.plot(t, truth[:, k] * 1e3, "k--", lw=0.9, label="truth")
        ax.set_ylabel(f"{axis} [mm]")
        ax.grid(alpha=0.3)
    axes[0].legend(loc="upper right", fontsize=8, ncol=3)
    axes[0].set_title("Right-arm target (robot torso frame): what the camera filter does")
    axes[-1].set_xlabel("time [s]")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


if __name__ == "__main__":
    main()
