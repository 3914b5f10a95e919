"""A short test video made from a real photo that scikit-image ships (nothing is downloaded).

``python -m naoteleop.sources.camera.demo_video OUT.mp4`` writes a 4 s, 25 fps video of the
cameraman photo (``skimage.data.camera()``: a man standing, both arms in view) on a larger
canvas, shifted, scaled and rotated a little from frame to frame along a smooth path, as a
hand-held camera would; ``--photo astronaut`` uses Eileen Collins' portrait
(``skimage.data.astronaut()``), whose hands are out of view or hidden (MediaPipe's visibility of
her wrists is 0.13 and 0.32).
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path
from typing import Any

import numpy as np

from naoteleop.errors import CameraError, DependencyMissingError, InvalidInputError, NaoTeleopError
from naoteleop.sources.camera.capture import cv2_module

PHOTOS: tuple[str, ...] = ("camera", "astronaut")


def photo(name: str) -> Any:
    """(H, W, 3) uint8 RGB of a scikit-image sample photo of a person."""
    if name not in PHOTOS:
        raise InvalidInputError(f"unknown photo {name!r}; valid: {', '.join(PHOTOS)}")
    try:
        from skimage import data
    except ImportError as exc:
        raise DependencyMissingError(
            f"the demo video needs scikit-image ({exc}); run `make install`"
        ) from exc
    image = np.asarray(getattr(data, name)())
    if image.ndim == 2:
        image = np.repeat(image[..., None], 3, axis=2)
    return np.ascontiguousarray(image[..., :3], dtype=np.uint8)


def jittered_frames(
    rgb: Any,
    n: int,
    *,
    shift_px: float = 12.0,
    scale: float = 0.04,
    angle_deg: float = 3.0,
    pad: int = 96,
    shaky: bool = False,
) -> list[Any]:
    """``n`` frames of ``rgb`` on a grey canvas ``pad`` pixels larger on each side, each shifted
    (up to ``shift_px``), scaled (up to ``1 +- scale``) and rotated (up to ``angle_deg``) about
    the image centre along smooth, incommensurate sine paths; ``shaky``: independently from frame
    to frame instead (uniform, seeded), a stand-in for a webcam's frame-to-frame noise."""
    rng = np.random.default_rng(11)
    cv2 = cv2_module()
    h, w = rgb.shape[:2]
    canvas = np.full((h + 2 * pad, w + 2 * pad, 3), 128, dtype=np.uint8)
    canvas[pad : pad + h, pad : pad + w] = rgb
    centre = (canvas.shape[1] / 2.0, canvas.shape[0] / 2.0)
    frames = []
    for i in range(n):
        s = i / max(n - 1, 1) * 2.0 * math.pi
        u = rng.uniform(-1.0, 1.0, 4) if shaky else (
            math.sin(1.3 * s), math.sin(0.7 * s + 1.0), math.sin(s), math.sin(2.1 * s + 0.5)
        )  # fmt: skip
        M = cv2.getRotationMatrix2D(centre, angle_deg * u[0], 1.0 + scale * u[1])
        M[0, 2] += shift_px * u[2]
        M[1, 2] += shift_px * u[3]
        frames.append(
            cv2.warpAffine(canvas, M, (canvas.shape[1], canvas.shape[0]), borderValue=(128, 128, 128))
        )
    return frames


def write_video(path: Path | str, frames: list[Any], fps: float = 25.0) -> Path:
    """Write RGB frames as an MPEG-4 (mp4v) video; returns the path."""
    cv2 = cv2_module()
    out = Path(path)
    if not frames:
        raise InvalidInputError("write_video: no frames")
    h, w = frames[0].shape[:2]
    out.parent.mkdir(parents=True, exist_ok=True)
    writer = cv2.VideoWriter(str(out), cv2.VideoWriter_fourcc(*"mp4v"), float(fps), (w, h))
    if not writer.isOpened():
        raise CameraError(f"{out}: OpenCV cannot write an mp4v video here; try a .avi name")
    try:
        for frame in frames:
            writer.write(cv2.cvtColor(frame, cv2.COLOR_RGB2BGR))
    finally:
        writer.release()
    return out


def make_video(
    path: Path | str, photo_name: str = "camera", seconds: float = 4.0, fps: float = 25.0, **jitter: Any
) -> Path:
    """The test video: :func:`jittered_frames` of :func:`photo` (``jitter`` its options) written
    to ``path``."""
    n = max(2, round(seconds * fps))
    return write_video(path, jittered_frames(photo(photo_name), n, **jitter), fps)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m naoteleop.sources.camera.demo_video", description=__doc__
    )
    parser.add_argument("out", type=Path, help="the video to write (.mp4)")
    parser.add_argument("--photo", default="camera", choices=PHOTOS, help="default: camera (the cameraman)")
    parser.add_argument("--seconds", type=float, default=4.0)
    parser.add_argument("--fps", type=float, default=25.0)
    args = parser.parse_args(argv)
    try:
        print(make_video(args.out, args.photo, args.seconds, args.fps))
    except NaoTeleopError as exc:
        print(f"demo_video: error: {exc}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
