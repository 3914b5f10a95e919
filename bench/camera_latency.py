"""Camera to robot: image in to joint command out, on a real video, on this machine.

    .venv/bin/python bench/camera_latency.py [--video PATH] [--seconds 8] [--write]

The video is the demo video (the cameraman photo that scikit-image ships, moved along a
hand-held-like path, ``naoteleop.sources.camera.demo_video``) unless ``--video`` names another.
Its frames are decoded first (decoding is the camera's job, timed apart). Two measurements:

* **sequential**: per image, MediaPipe Pose (tracking mode), the landmarks to the canonical
  skeleton and the camera filter, the retargeting, and one controller tick (balance and IK) to
  the joint command sent to the kinematic NAO: p50/p99 of that latency, and the frames per second
  this chain sustains (1 / mean). The pose model alone is timed in the same run (its share).
* **live**: the threaded :class:`~naoteleop.sources.camera.CameraFeed` playing the video at its own
  25 fps into ``controller.run`` (100 Hz ticks on the kinematic NAO): images posed and dropped,
  capture-to-skeleton p50/p99.

Goals (issue 11): at least 25 frames/s and p99 image-to-command under 60 ms on 2 cores. The
machine is shared: the load average at the start is recorded with the figures.
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

import figures  # noqa: E402  (bench/figures.py: --write)

from naoteleop import controller  # noqa: E402  (after the path set-up)
from naoteleop.robots.base import make_robot  # noqa: E402
from naoteleop.sources.camera import capture, stream  # noqa: E402
from naoteleop.sources.camera.demo_video import make_video  # noqa: E402
from naoteleop.sources.camera.pose import PoseEstimator  # noqa: E402

WARMUP = 5  # images not counted: the model's first images are slow (graph start-up)


def sequential(video: Path) -> dict[str, float]:
    decode_t = time.perf_counter()
    images = list(capture.video_images(video))
    decode_ms = (time.perf_counter() - decode_t) * 1e3 / max(len(images), 1)
    robot = make_robot("kinematic")
    robot.wake_up()
    state = robot.read()
    ctl = controller.Controller(controller.ControllerConfig(), state.angles, has_imu=robot.has_imu)
    pose = PoseEstimator(static_image_mode=False)
    pipeline = stream.CameraPipeline(stream.CameraOptions(), pose)
    total, model = [], []
    for i, (t, rgb) in enumerate(images):
        t0 = time.perf_counter()
        result = pose.process(rgb)
        t1 = time.perf_counter()
        frame = pipeline.frame_of(t, result)
        ctl.observe(t, ctl.retargeter.update(frame))
        command, _ = ctl.tick(t, state)
        robot.command(dict(zip(controller.JOINT_NAMES, command.tolist(), strict=True)))
        t2 = time.perf_counter()
        robot.advance(ctl.config.dt)
        state = robot.read()
        if i >= WARMUP:
            total.append((t2 - t0) * 1e3)
            model.append((t1 - t0) * 1e3)
    pose.close()
    robot.close()
    lat = np.array(total)
    return {
        "images": len(lat),
        "p50_ms": float(np.percentile(lat, 50)),
        "p99_ms": float(np.percentile(lat, 99)),
        "fps": float(1e3 / np.mean(lat)),
        "pose_p50_ms": float(np.percentile(model, 50)),
        "rest_p50_ms": float(np.percentile(lat - np.array(model), 50)),
        "decode_ms": decode_ms,
        "width": images[0][1].shape[1],
        "height": images[0][1].shape[0],
    }


def live(video: Path) -> dict[str, float]:
    feed = stream.CameraFeed(video, stream.CameraOptions())
    log = controller.run(feed, make_robot("kinematic"), controller.ControllerConfig())
    m = log.meta
    return {
        "images_captured": m["images_captured"],
        "images_posed": m["images_posed"],
        "images_dropped": m["images_dropped"],
        "posed_fps": m["images_posed"] / max(float(m["wall_s"]), 1e-9),
        "p50_ms": m["image_to_skeleton_p50_ms"],
        "p99_ms": m["image_to_skeleton_p99_ms"],
        "tick_p50_us": float(np.median(log.tick_us)),
        "violations": m["limit_violations"] + m["velocity_violations"],
    }


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--video", type=Path, default=None)
    parser.add_argument("--seconds", type=float, default=8.0, help="length of the demo video [s]")
    parser.add_argument("--write", action="store_true", help="write bench/results/camera_latency.{json,md}")
    args = parser.parse_args()
    load = os.getloadavg()[0]
    started = figures.now()
    t_start = time.perf_counter()
    with tempfile.TemporaryDirectory() as tmp:
        video = args.video or make_video(
            Path(tmp) / "cameraman.mp4", "camera", seconds=args.seconds, fps=25.0
        )
        seq = sequential(video)
        liv = live(video)
    goal_fps, goal_p99 = seq["fps"] >= 25.0, seq["p99_ms"] < 60.0
    md = (
        f"Image in to joint command out, {seq['images']} images of "
        f"{'the demo video' if args.video is None else args.video.name} "
        f"({seq['width']} x {seq['height']}, 25 fps), "
        f"kinematic NAO; load average {load:.1f} on 2 cores at the start.\n\n"
        "| measure | p50 [ms] | p99 [ms] | frames/s | goal |\n|---|---:|---:|---:|---|\n"
        "| sequential: pose + skeleton + filter + retarget + tick "
        f"| {seq['p50_ms']:.1f} | {seq['p99_ms']:.1f} "
        f"| {seq['fps']:.1f} | >= 25 fps: {'met' if goal_fps else 'not met'}; "
        f"p99 < 60 ms: {'met' if goal_p99 else 'not met'} |\n"
        f"| of which the pose model | {seq['pose_p50_ms']:.1f} | | | |\n"
        f"| of which the rest (skeleton, filter, retarget, tick) | {seq['rest_p50_ms']:.2f} | | | |\n"
        "| live: capture to skeleton (threads, 100 Hz control beside) "
        f"| {liv['p50_ms']:.1f} | {liv['p99_ms']:.1f} "
        f"| {liv['posed_fps']:.1f} | {liv['images_posed']} of {liv['images_captured']} images posed, "
        f"{liv['images_dropped']} stale dropped, {liv['violations']} violations |\n"
        f"\nDecoding (the camera's part, not counted): {seq['decode_ms']:.1f} ms a frame.\n"
    )
    print(md)
    if args.write:
        video_name = str(args.video or f"demo_video camera {args.seconds} s 25 fps")
        raw = {"sequential": seq, "live": liv, "video": video_name, "wall_s": time.perf_counter() - t_start}
        figures.write("camera_latency", raw, md, started=started)


if __name__ == "__main__":
    main()
