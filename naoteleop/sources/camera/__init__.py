"""A camera skeleton source: MediaPipe Pose on a webcam (``camera:N``), a video file or an image folder.

* :mod:`.landmarks` (pure numpy): MediaPipe's 33 world landmarks -> the canonical OpenNI joints.
* :mod:`.pose`: the MediaPipe model; :mod:`.capture`: images from OpenCV.
* :mod:`.stream`: the per-image pipeline and the camera's One-Euro filter, :func:`load_camera`
  (a recorded video as a :class:`~naoteleop.skeleton.Motion`) and :class:`CameraFeed` (live).

Importing this package loads neither MediaPipe nor OpenCV; they come with the ``camera`` extra.
"""

from __future__ import annotations

from naoteleop.sources.camera.capture import IMAGE_SUFFIXES, VIDEO_SUFFIXES, is_camera_spec, parse_source
from naoteleop.sources.camera.landmarks import (
    JOINT_NAMES,
    LANDMARKS,
    landmarks_to_joints,
    landmarks_to_motion,
    skeleton_frame,
)
from naoteleop.sources.camera.stream import (
    DEFAULT_CAMERA_FILTER,
    CameraFeed,
    CameraFilter,
    CameraOptions,
    CameraPipeline,
    load_camera,
)

__all__ = [
    "DEFAULT_CAMERA_FILTER",
    "IMAGE_SUFFIXES",
    "JOINT_NAMES",
    "LANDMARKS",
    "VIDEO_SUFFIXES",
    "CameraFeed",
    "CameraFilter",
    "CameraOptions",
    "CameraPipeline",
    "is_camera_spec",
    "landmarks_to_joints",
    "landmarks_to_motion",
    "load_camera",
    "parse_source",
    "skeleton_frame",
]
