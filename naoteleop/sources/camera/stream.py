"""From images to skeleton frames: the per-image pipeline, a recorded clip, and the live feed.

* :class:`CameraPipeline`: pose model -> canonical joints (:mod:`.landmarks`) -> the camera's
  One-Euro filter (:class:`CameraFilter`) -> :class:`~naoteleop.skeleton.SkeletonFrame`.
* :func:`load_camera`: every image of a video or folder through the pipeline: a
  :class:`~naoteleop.skeleton.Motion` (what ``naoteleop run --source clip.mp4`` runs in simulated
  time).
* :class:`CameraFeed`: the live source (``camera:N``, or a video played at its own rate): a capture
  thread keeps only the newest image, a pose thread always takes the newest one (images replaced
  before the model took them are dropped and counted), and the controller
  (:func:`naoteleop.controller.run`, a :class:`~naoteleop.controller.FrameFeed`) takes the newest
  skeleton at its own rate.
"""

from __future__ import annotations

import itertools
import threading
import time
from collections.abc import Callable, Iterable, Iterator, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from naoteleop.errors import CameraError, InvalidInputError
from naoteleop.filters import OneEuroFilter
from naoteleop.skeleton import OPENNI_JOINTS, FloatArray, Motion, SkeletonFrame
from naoteleop.sources.camera import capture
from naoteleop.sources.camera.landmarks import (
    DEFAULT_MIN_VISIBILITY,
    JOINT_NAMES,
    landmarks_to_joints,
)
from naoteleop.sources.camera.pose import PoseEstimator, PoseResult

FILTERED_JOINTS: tuple[str, ...] = (*OPENNI_JOINTS, "pelvis")
"""The joints the camera filter smooths (the raw ``mp_*`` landmarks are kept as measured)."""

DEFAULT_CAMERA_FILTER: dict[str, float] = {
    "depth_min_cutoff": 4.0,
    "depth_beta": 32.0,
    "plane_min_cutoff": 10.0,
    "plane_beta": 4.0,
    "d_cutoff": 1.0,
}
"""One-Euro parameters of the camera filter (cutoffs [Hz], beta [Hz per m/s]); the depth axis (x,
toward the camera) is the noisier one. Tuned by ``bench/camera_filter.py`` on video with a known arm
motion added: light filtering wins, because MediaPipe's own smoothing (tracking mode) already
removes most frame-to-frame jitter and more filtering costs lag (see the README's figures)."""


class CameraFilter:
    """One-Euro filters on the canonical joints of a camera: one on the depth axis (x), one on the
    image plane (y, z), each with its own cutoff and beta.

    A joint that is not valid holds its filtered value; a joint seen for the first time (or again
    after ``reset_after_s`` without being valid) starts from its measured value.
    """

    def __init__(
        self,
        depth_min_cutoff: float,
        depth_beta: float,
        plane_min_cutoff: float,
        plane_beta: float,
        d_cutoff: float = 1.0,
        reset_after_s: float = 0.5,
    ) -> None:
        self.depth = OneEuroFilter(depth_min_cutoff, depth_beta, d_cutoff)
        self.plane = OneEuroFilter(plane_min_cutoff, plane_beta, d_cutoff)
        self.reset_after_s = float(reset_after_s)
        self.last_valid_t: FloatArray | None = None

    def reset(self) -> None:
        self.depth.reset()
        self.plane.reset()
        self.last_valid_t = None

    def __call__(self, t: float, positions: FloatArray, valid: np.ndarray) -> FloatArray:
        """(K, 3) filtered copy of ``positions`` (K joints) at time ``t`` [s]; ``valid`` (K,)."""
        p = np.where(valid[:, None], np.asarray(positions, dtype=float), np.nan)
        if self.last_valid_t is None:
            self.last_valid_t = np.full(p.shape[0], -np.inf)
        fresh = valid & (t - self.last_valid_t > self.reset_after_s)
        self.last_valid_t = np.where(valid, t, self.last_valid_t)
        out = np.empty_like(p)
        for flt, cols in ((self.depth, [0]), (self.plane, [1, 2])):
            if flt.state is not None and fresh.any():  # (re)acquired joints start where they are
                flt.state.x[fresh] = p[fresh][:, cols]
                flt.state.dx[fresh] = 0.0
            out[:, cols] = flt(t, p[:, cols])
        return np.where(valid[:, None], out, np.nan_to_num(out))


def make_filter(options: Mapping[str, float] | None) -> CameraFilter | None:
    """A :class:`CameraFilter` from ``DEFAULT_CAMERA_FILTER``-style options (None: no filter)."""
    if options is None:
        return None
    unknown = set(options) - set(DEFAULT_CAMERA_FILTER)
    if unknown:
        raise InvalidInputError(
            f"camera filter: unknown options {sorted(unknown)}; valid: {', '.join(DEFAULT_CAMERA_FILTER)}"
        )
    return CameraFilter(**{**DEFAULT_CAMERA_FILTER, **options})


@dataclass
class CameraOptions:
    """How images become skeleton frames.

    Attributes:
        min_visibility: a landmark counts when its visibility is at least this.
        mirror_image: the images are mirrored (a selfie view); see :mod:`.landmarks`.
        filter: :data:`DEFAULT_CAMERA_FILTER`-style options, or None for no filter.
        static_image_mode: detect the person in every image (default: for image folders only).
        folder_fps: the frame rate of an image folder [Hz].
    """

    min_visibility: float = DEFAULT_MIN_VISIBILITY
    mirror_image: bool = False
    filter: Mapping[str, float] | None = field(default_factory=lambda: dict(DEFAULT_CAMERA_FILTER))
    static_image_mode: bool | None = None
    folder_fps: float = capture.DEFAULT_FOLDER_FPS


class CameraPipeline:
    """One image -> one :class:`SkeletonFrame` (pose model, frame change, filter).

    Args:
        options: the :class:`CameraOptions`.
        pose: a :class:`PoseEstimator` to use (not closed here), or None to make one.
        static_image_mode: for the estimator made here.
    """

    def __init__(
        self, options: CameraOptions, pose: PoseEstimator | None = None, static_image_mode: bool = False
    ) -> None:
        self.options = options
        self._own_pose = pose is None
        self.pose = pose if pose is not None else PoseEstimator(static_image_mode=static_image_mode)
        self.filter = make_filter(options.filter)
        self._n = len(FILTERED_JOINTS)
        self.last_result: PoseResult | None = None

    def frame(self, t: float, rgb: Any) -> SkeletonFrame:
        """The skeleton in one RGB image taken at ``t`` [s] (no person: no valid joint)."""
        result = self.pose.process(rgb)
        self.last_result = result
        return self.frame_of(t, result)

    def frame_of(self, t: float, result: PoseResult | None) -> SkeletonFrame:
        """The skeleton of a pose result (None: no person) at ``t`` [s], through the filter."""
        if result is None:
            return SkeletonFrame(float(t), {}, dict.fromkeys(JOINT_NAMES, False))
        positions, valid = landmarks_to_joints(
            result.world, result.visibility, result.presence,
            min_visibility=self.options.min_visibility, mirror_image=self.options.mirror_image,
        )  # fmt: skip
        if self.filter is not None:
            positions = positions.copy()
            positions[: self._n] = self.filter(t, positions[: self._n], valid[: self._n])
        joints = {name: positions[j] for j, name in enumerate(JOINT_NAMES) if valid[j]}
        return SkeletonFrame(float(t), joints, dict(zip(JOINT_NAMES, valid.tolist(), strict=True)))

    def close(self) -> None:
        if self._own_pose:
            self.pose.close()


def frames_to_motion(
    frames: Iterable[SkeletonFrame], *, fps: float, source: str, meta: Mapping[str, Any]
) -> Motion:
    """A :class:`Motion` (:data:`JOINT_NAMES`) from camera skeleton frames."""
    rows = list(frames)
    if not rows:
        raise CameraError(f"{source}: no images")
    positions = np.zeros((len(rows), len(JOINT_NAMES), 3))
    valid = np.zeros((len(rows), len(JOINT_NAMES)), dtype=bool)
    for i, fr in enumerate(rows):
        for j, name in enumerate(JOINT_NAMES):
            if fr.is_valid(name):
                positions[i, j] = fr.joints[name]
                valid[i, j] = True
    times = np.array([fr.time for fr in rows])
    return Motion(JOINT_NAMES, positions, times, valid, fps=fps, source=source, meta=dict(meta))


def load_camera(
    spec: str | Path, options: CameraOptions | None = None, pose: PoseEstimator | None = None
) -> Motion:
    """Every image of a video file or an image folder through the pipeline, as a Motion.

    ``meta`` records the images read and those with a person. Raises
    :class:`~naoteleop.errors.CameraError` for an unreadable file; ``camera:N`` is live only
    (:class:`CameraFeed`).
    """
    opts = options or CameraOptions()
    source = capture.parse_source(spec)
    if source.kind == "camera":
        raise InvalidInputError(f"{source.spec} is live: run it with naoteleop run (it uses CameraFeed)")
    static = opts.static_image_mode if opts.static_image_mode is not None else source.kind == "images"
    images = capture.images(source, opts.folder_fps)
    first = next(images)  # an unreadable file fails here, before the model loads
    pipeline = CameraPipeline(opts, pose, static_image_mode=static)
    frames: list[SkeletonFrame] = []
    detected = 0
    try:
        for t, rgb in itertools.chain([first], images):
            frames.append(pipeline.frame(t, rgb))
            detected += pipeline.last_result is not None
    finally:
        pipeline.close()
    fps = capture.video_fps(source.path) if source.kind == "video" and source.path else opts.folder_fps
    meta = {
        "images": len(frames),
        "images_with_person": detected,
        "min_visibility": opts.min_visibility,
        "mirror_image": opts.mirror_image,
        "camera_filter": None if opts.filter is None else dict(opts.filter),
        "units": "m (MediaPipe world landmarks)",
    }
    return frames_to_motion(frames, fps=fps, source=str(spec), meta=meta)


# --- Live ---------------------------------------------------------------------------------------


class CameraFeed:
    """Live skeleton frames from a camera (or a video played at its frame rate): a
    :class:`naoteleop.controller.FrameFeed`.

    Two threads: capture keeps only the newest image; pose takes the newest image whenever it is
    free, so it never works on a stale one (images replaced before it took them are counted in
    ``images_dropped``). :meth:`latest` hands out the newest skeleton.

    Args:
        spec: ``camera:N``, a video file or an image folder.
        options: the :class:`CameraOptions`.
        pose_factory: makes the pose model in the pose thread (default: :class:`PoseEstimator`).
        on_frame: called in the pose thread with (image, pose result or None) after each image
            (the preview).
    """

    def __init__(
        self,
        spec: str | Path,
        options: CameraOptions | None = None,
        pose_factory: Callable[[], PoseEstimator] | None = None,
        on_frame: Callable[[Any, PoseResult | None], None] | None = None,
    ) -> None:
        self.image_source = capture.parse_source(spec)
        self.source = self.image_source.spec
        self.options = options or CameraOptions()
        self.pose_factory = pose_factory
        self.on_frame = on_frame
        self._lock = threading.Condition()
        self._image: tuple[int, float, Any] | None = None  # (capture number, t, rgb) not yet taken
        self._latest: tuple[int, SkeletonFrame] | None = None
        self._stop = threading.Event()
        self._capture_done = threading.Event()
        self._pose_done = threading.Event()
        self._error: BaseException | None = None
        self._threads: list[threading.Thread] = []
        self._t0 = time.monotonic()  # frame times count from start()
        self.counts = {"images_captured": 0, "images_dropped": 0, "images_posed": 0, "images_with_person": 0}
        self.latency_ms: list[float] = []  # capture -> skeleton frame, per posed image

    # FrameFeed ---------------------------------------------------------------------------------

    def start(self) -> None:
        self._t0 = time.monotonic()
        images = self._open()
        first = next(images)  # raises CameraError here, in the caller's thread
        self._threads = [
            threading.Thread(
                target=self._capture_loop, args=(images, first), name="camera-capture", daemon=True
            ),
            threading.Thread(target=self._pose_loop, name="camera-pose", daemon=True),
        ]
        for th in self._threads:
            th.start()

    def latest(self) -> tuple[int, SkeletonFrame] | None:
        if self._error is not None:
            error, self._error = self._error, None
            raise error
        return self._latest

    def finished(self) -> bool:
        return self._pose_done.is_set()

    def stop(self) -> None:
        self._stop.set()
        with self._lock:
            self._lock.notify_all()
        for th in self._threads:
            th.join(timeout=5.0)

    def stats(self) -> dict[str, Any]:
        lat = np.array(self.latency_ms)
        return {
            **self.counts,
            "image_to_skeleton_p50_ms": float(np.percentile(lat, 50)) if len(lat) else float("nan"),
            "image_to_skeleton_p99_ms": float(np.percentile(lat, 99)) if len(lat) else float("nan"),
        }

    # threads -----------------------------------------------------------------------------------

    def _open(self) -> Iterator[tuple[float, Any]]:
        src = self.image_source
        if src.kind == "camera":
            return capture.camera_images(src.device)
        return _paced(capture.images(src, self.options.folder_fps))

    def _capture_loop(self, images: Iterator[tuple[float, Any]], first: tuple[float, Any]) -> None:
        t_start = time.monotonic() - first[0]
        try:
            item: tuple[float, Any] | None = first
            while item is not None and not self._stop.is_set():
                t, rgb = item
                with self._lock:
                    self.counts["images_captured"] += 1
                    if self._image is not None:
                        self.counts["images_dropped"] += 1
                    self._image = (self.counts["images_captured"], t_start + t, rgb)
                    self._lock.notify_all()
                item = next(images, None)
        except BaseException as exc:  # handed to the controller's thread by latest()
            self._error = exc
        finally:
            self._capture_done.set()
            with self._lock:
                self._lock.notify_all()

    def _pose_loop(self) -> None:
        pipeline: CameraPipeline | None = None
        try:
            pose = self.pose_factory() if self.pose_factory is not None else None
            pipeline = CameraPipeline(
                self.options, pose, static_image_mode=self.image_source.kind == "images"
            )
            t0 = self._t0
            seq = 0
            while not self._stop.is_set():
                with self._lock:
                    while self._image is None and not self._stop.is_set() and not self._capture_done.is_set():
                        self._lock.wait(0.1)
                    taken, self._image = self._image, None
                if taken is None:
                    break  # stopped, or the capture ended and every image was taken
                _, t_capture, rgb = taken
                frame = pipeline.frame(t_capture - t0, rgb)
                self.counts["images_posed"] += 1
                self.counts["images_with_person"] += pipeline.last_result is not None
                self.latency_ms.append((time.monotonic() - t_capture) * 1e3)
                self._latest = (seq, frame)
                seq += 1
                if self.on_frame is not None:
                    self.on_frame(rgb, pipeline.last_result)
        except BaseException as exc:
            self._error = exc
        finally:
            if pipeline is not None:
                pipeline.close()
            self._pose_done.set()


def _paced(images: Iterator[tuple[float, Any]]) -> Iterator[tuple[float, Any]]:
    """A recorded source played at its own frame rate (a stand-in for a camera)."""
    start: float | None = None
    for t, rgb in images:
        if start is None:
            start = time.monotonic() - t
        delay = start + t - time.monotonic()
        if delay > 0:
            time.sleep(delay)
        yield t, rgb
