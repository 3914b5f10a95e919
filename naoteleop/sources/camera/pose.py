"""The pose model: MediaPipe Pose (BlazePose GHUM, ``solutions.pose``) behind a small class.

MediaPipe is imported when a :class:`PoseEstimator` is made, never at import time (the ``camera``
extra). Only ``model_complexity=1`` ships inside the 0.10.21 wheel; the others would be fetched
at run time, which cannot work offline.
"""

from __future__ import annotations

import contextlib
import os
import sys
from collections.abc import Iterator
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from naoteleop.closing import Closeable
from naoteleop.errors import DependencyMissingError, InvalidInputError
from naoteleop.skeleton import FloatArray

MODEL_COMPLEXITY = 1
"""The one BlazePose model bundled in the mediapipe 0.10.21 wheel ("full")."""


@dataclass(frozen=True)
class PoseResult:
    """The landmarks of one image (33 in MediaPipe's order, see ``landmarks.LANDMARKS``).

    Attributes:
        world: (33, 3) world landmarks [m]: origin between the hips, x image-right, y down, z away
            from the camera.
        image: (33, 3) normalised image landmarks (x, y in [0, 1] of the width / height; z depth
            on the scale of x).
        visibility: (33,) in [0, 1].
        presence: (33,) in [0, 1] (0 where the model does not fill it in).
    """

    world: FloatArray
    image: FloatArray
    visibility: FloatArray
    presence: FloatArray


def _mediapipe() -> Any:
    os.environ.setdefault("GLOG_minloglevel", "2")  # MediaPipe's C++ start-up chatter
    os.environ.setdefault("TF_CPP_MIN_LOG_LEVEL", "2")
    try:
        from mediapipe.python.solutions import pose as mp_pose
    except ImportError as exc:
        raise DependencyMissingError(
            f"the camera source needs MediaPipe ({exc}); run `make install` (the camera extra)"
        ) from exc
    return mp_pose


@contextlib.contextmanager
def quiet_stderr() -> Iterator[None]:
    """Send file descriptor 2 to /dev/null for a moment: MediaPipe's C++ side writes its start-up
    notes (TFLite's delegate, absl's warnings) there on the first image, past Python's sys.stderr.
    Other threads' error output during that moment is lost too."""
    try:
        sys.stderr.flush()
        saved = os.dup(2)
    except (OSError, ValueError):  # no real stderr (embedded): nothing to hide
        yield
        return
    devnull = os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(devnull, 2)
        yield
    finally:
        os.dup2(saved, 2)
        os.close(saved)
        os.close(devnull)


class PoseEstimator(Closeable):
    """One MediaPipe Pose graph (not thread-safe: one thread calls :meth:`process`).

    Args:
        static_image_mode: detect the person in every image (unrelated photos); False tracks
            from image to image (a video), which is faster.
        min_detection_confidence, min_tracking_confidence: MediaPipe's thresholds.
        smooth_landmarks: MediaPipe's own temporal smoothing in tracking mode.
    """

    def __init__(
        self,
        *,
        static_image_mode: bool = False,
        min_detection_confidence: float = 0.5,
        min_tracking_confidence: float = 0.5,
        smooth_landmarks: bool = True,
    ) -> None:
        for name, value in (
            ("min_detection_confidence", min_detection_confidence),
            ("min_tracking_confidence", min_tracking_confidence),
        ):
            if not 0.0 <= value <= 1.0:
                raise InvalidInputError(f"PoseEstimator: {name} must be in [0, 1], got {value}")
        self.static_image_mode = bool(static_image_mode)
        self._warm = False  # the first image prints MediaPipe's start-up notes (hidden)
        self._pose = _mediapipe().Pose(
            static_image_mode=self.static_image_mode,
            model_complexity=MODEL_COMPLEXITY,
            smooth_landmarks=smooth_landmarks,
            min_detection_confidence=min_detection_confidence,
            min_tracking_confidence=min_tracking_confidence,
        )

    def process(self, rgb: NDArray[np.uint8]) -> PoseResult | None:
        """The landmarks in an (H, W, 3) uint8 RGB image, or None if no person is found."""
        image = np.asarray(rgb)
        if image.ndim != 3 or image.shape[2] != 3 or image.dtype != np.uint8:
            raise InvalidInputError(f"PoseEstimator: expected an (H, W, 3) uint8 RGB image, got "
                                    f"{image.shape} {image.dtype}")  # fmt: skip
        if self._warm:
            result = self._pose.process(np.ascontiguousarray(image))
        else:
            with quiet_stderr():
                result = self._pose.process(np.ascontiguousarray(image))
            self._warm = True
        if result.pose_world_landmarks is None or result.pose_landmarks is None:
            return None
        world = np.array([(p.x, p.y, p.z) for p in result.pose_world_landmarks.landmark], dtype=float)
        marks = result.pose_landmarks.landmark
        image_xyz = np.array([(p.x, p.y, p.z) for p in marks], dtype=float)
        visibility = np.array([p.visibility for p in marks], dtype=float)
        presence = np.array([p.presence for p in marks], dtype=float)
        return PoseResult(world, image_xyz, visibility, presence)

    def close(self) -> None:
        self._pose.close()
