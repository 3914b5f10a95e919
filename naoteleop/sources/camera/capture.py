"""Images in: an OpenCV camera (``camera:N``), a video file or a folder of images.

Every reader yields ``(t, rgb)``: the image's time [s] from the first one and an (H, W, 3) uint8
RGB array. A camera that cannot be opened or gives no image, a video that cannot be decoded and a
folder without readable images raise :class:`~naoteleop.errors.CameraError` with one line naming
the device or file and what to try. OpenCV is imported on first use (the ``camera`` extra).
"""

from __future__ import annotations

import os
import sys
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from naoteleop.errors import CameraError, DependencyMissingError, InvalidInputError

VIDEO_SUFFIXES: tuple[str, ...] = (".mp4", ".avi", ".webm", ".mov", ".mkv")
IMAGE_SUFFIXES: tuple[str, ...] = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff", ".webp")
DEFAULT_FOLDER_FPS = 30.0
"""Frame rate assumed for a folder of images [Hz] (``fps=`` to change)."""
FIRST_IMAGE_TIMEOUT_S = 5.0
"""How long a camera may take to give its first image [s]."""

Image = NDArray[np.uint8]


def cv2_module() -> Any:
    """OpenCV, quiet (its warnings would break the one-line errors)."""
    os.environ.setdefault("OPENCV_LOG_LEVEL", "ERROR")
    os.environ.setdefault("OPENCV_FFMPEG_LOGLEVEL", "-8")  # FFmpeg's own lines ("moov atom not found")
    try:
        import cv2
    except ImportError as exc:
        raise DependencyMissingError(
            f"the camera source needs OpenCV ({exc}); run `make install` (the camera extra)"
        ) from exc
    return cv2


@dataclass(frozen=True)
class ImageSource:
    """What a source spec names: ``kind`` is ``"camera"`` (``device`` = N), ``"video"`` or
    ``"images"`` (``path``)."""

    kind: str
    spec: str
    device: int = -1
    path: Path | None = None


def is_camera_spec(spec: str | Path) -> bool:
    """True for ``camera:N``, a video file name or a folder that holds images (not a bag folder)."""
    text = str(spec)
    if text.startswith("camera:"):
        return True
    p = Path(text)
    if p.suffix.lower() in VIDEO_SUFFIXES:
        return True
    return p.is_dir() and not (p / "metadata.yaml").exists() and any(_image_files(p))


def parse_source(spec: str | Path) -> ImageSource:
    """``camera:N`` -> a camera; a path with a video suffix -> a video; a folder -> images."""
    text = str(spec)
    if text.startswith("camera:"):
        number = text.split(":", 1)[1]
        if not number.isdigit():
            raise InvalidInputError(f"{text}: expected camera:N with N a device number (camera:0)")
        return ImageSource("camera", text, device=int(number))
    p = Path(text)
    if p.suffix.lower() in VIDEO_SUFFIXES:
        if not p.is_file():
            raise CameraError(f"{p}: no such video file")
        return ImageSource("video", text, path=p)
    if p.is_dir():
        return ImageSource("images", text, path=p)
    raise InvalidInputError(
        f"{text}: not a camera source; give camera:N, a video ({', '.join(VIDEO_SUFFIXES)}) or a "
        "folder of images"
    )


def _image_files(folder: Path) -> list[Path]:
    return sorted(f for f in folder.iterdir() if f.suffix.lower() in IMAGE_SUFFIXES and f.is_file())


def open_camera(device: int) -> Any:
    """An opened ``cv2.VideoCapture`` of device N that has given one image (kept for the reader)."""
    cv2 = cv2_module()
    name = f"camera:{device}"
    if sys.platform.startswith("linux") and not Path(f"/dev/video{device}").exists():
        present = sorted(p.name for p in Path("/dev").glob("video*"))
        choices = ", ".join(f"camera:{p[5:]}" for p in present) if present else "none on this machine"
        raise CameraError(
            f"{name}: no video device /dev/video{device} (cameras found: {choices}); plug a webcam in, "
            "or give a video file or an image folder as --source"
        )
    cap = cv2.VideoCapture(device)
    if not cap.isOpened():
        raise CameraError(
            f"{name}: OpenCV cannot open the device; check that no other program uses it and that "
            "you may read it (group 'video'), or try another number"
        )
    return cap


def camera_images(device: int, timeout_s: float = FIRST_IMAGE_TIMEOUT_S) -> Iterator[tuple[float, Image]]:
    """Images from camera N as they come, timed by the clock at capture [s from the first]."""
    cv2 = cv2_module()
    cap = open_camera(device)
    try:
        deadline = time.monotonic() + timeout_s
        t0: float | None = None
        while True:
            ok, bgr = cap.read()
            now = time.monotonic()
            if not ok or bgr is None:
                if t0 is None and now < deadline:
                    time.sleep(0.01)
                    continue
                if t0 is None:
                    raise CameraError(
                        f"camera:{device}: opened but gave no image in {timeout_s:.0f} s; check the "
                        "cable and the lens cover, or try another device number"
                    )
                return  # the device went away: the feed ends (a tracking loss for the controller)
            if t0 is None:
                t0 = now
            yield now - t0, cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)
    finally:
        cap.release()


def video_fps(path: Path) -> float:
    """The video's frame rate [Hz] (30 if the file does not say)."""
    cv2 = cv2_module()
    cap = cv2.VideoCapture(str(path))
    try:
        fps = float(cap.get(cv2.CAP_PROP_FPS)) if cap.isOpened() else 0.0
    finally:
        cap.release()
    return fps if np.isfinite(fps) and 0 < fps < 1000 else 30.0


def video_images(path: Path) -> Iterator[tuple[float, Image]]:
    """The frames of a video file, timed by its frame rate."""
    cv2 = cv2_module()
    fps = video_fps(path)
    cap = cv2.VideoCapture(str(path))
    hint = f"check that it plays, or re-encode it (ffmpeg -i {path.name} -c:v libx264 out.mp4)"
    try:
        if not cap.isOpened():
            raise CameraError(f"{path}: OpenCV cannot open this video; {hint}")
        i = 0
        while True:
            ok, bgr = cap.read()
            if not ok or bgr is None:
                if i == 0:
                    raise CameraError(f"{path}: no frame could be decoded; {hint}")
                return
            yield i / fps, cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)
            i += 1
    finally:
        cap.release()


def folder_images(folder: Path, fps: float = DEFAULT_FOLDER_FPS) -> Iterator[tuple[float, Image]]:
    """The images of a folder in name order, at ``fps`` [Hz]."""
    cv2 = cv2_module()
    if not (np.isfinite(fps) and fps > 0):
        raise InvalidInputError(f"{folder}: fps must be > 0, got {fps}")
    files = _image_files(folder)
    if not files:
        raise CameraError(f"{folder}: no image files ({', '.join(IMAGE_SUFFIXES)}) in this folder")
    for i, file in enumerate(files):
        bgr = cv2.imread(str(file), cv2.IMREAD_COLOR)
        if bgr is None:
            raise CameraError(f"{file}: OpenCV cannot read this image; check the file or remove it")
        yield i / fps, cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)


def images(source: ImageSource, fps: float = DEFAULT_FOLDER_FPS) -> Iterator[tuple[float, Image]]:
    """The images of any :class:`ImageSource` (``fps`` only for a folder)."""
    if source.kind == "camera":
        return camera_images(source.device)
    if source.path is None:
        raise InvalidInputError(f"{source.spec}: no path")
    if source.kind == "video":
        return video_images(source.path)
    return folder_images(source.path, fps)
