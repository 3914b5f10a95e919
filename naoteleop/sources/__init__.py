"""Skeleton sources: each converts its input to a :class:`~naoteleop.skeleton.Motion` at its edge.

* :func:`load` picks the reader by file type: ``.bvh`` (:mod:`naoteleop.sources.bvh`), ROS 1
  ``.bag``, ROS 2 ``.mcap`` or a ROS 2 bag folder (:mod:`naoteleop.sources.bag`, needs rosbags);
* :func:`synthetic` makes one of :data:`SYNTHETIC_MOTIONS` (:mod:`naoteleop.sources.synthetic`);
* :func:`open_source` takes ``"synthetic:NAME"`` or a path (what the CLI passes);
* a video file or an image folder goes through the MediaPipe camera source
  (:mod:`naoteleop.sources.camera`, the ``camera`` extra); ``camera:N`` is live only
  (:class:`naoteleop.sources.camera.CameraFeed`).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from naoteleop.errors import FileFormatError, InvalidInputError
from naoteleop.skeleton import Motion
from naoteleop.sources.synthetic import SYNTHETIC_MOTIONS, synthetic

__all__ = ["FILE_TYPES", "SYNTHETIC_MOTIONS", "load", "open_source", "synthetic"]

FILE_TYPES: tuple[str, ...] = (".bvh", ".bag", ".mcap", "ROS 2 bag folder", "a video", "an image folder")


def load(path: str | Path, **options: Any) -> Motion:
    """Load a recorded motion; ``options`` go to the reader (:func:`naoteleop.sources.bvh.load_bvh`
    or :func:`naoteleop.sources.bag.load_bag`). Raises :class:`FileFormatError` for unknown types."""
    p = Path(path)
    if not p.exists():
        raise FileFormatError(f"{p}: no such file or folder")
    suffix = p.suffix.lower()
    if suffix == ".bvh":
        from naoteleop.sources.bvh import load_bvh

        return load_bvh(p, **options)
    bag_folder = p.is_dir() and ((p / "metadata.yaml").exists() or any(p.glob("*.mcap")))
    if suffix in (".bag", ".mcap") or bag_folder:
        from naoteleop.sources.bag import load_bag

        return load_bag(p, **options)
    from naoteleop.sources.camera.capture import is_camera_spec

    if is_camera_spec(p):
        from naoteleop.sources.camera import load_camera

        return load_camera(p, **options)
    raise FileFormatError(
        f"{p}: unknown motion file type {suffix or '(folder)'!r}; known: {', '.join(FILE_TYPES)}"
    )


def open_source(spec: str | Path, **options: Any) -> Motion:
    """``"synthetic:NAME"`` -> :func:`synthetic`; anything else is a path for :func:`load`."""
    text = str(spec)
    if text.startswith("synthetic:"):
        return synthetic(text.split(":", 1)[1], **options)
    if not text:
        raise InvalidInputError("empty source; give 'synthetic:NAME' or a file path")
    if text.startswith("camera:"):
        raise InvalidInputError(
            f"{text} is a live camera: naoteleop run --source {text} drives a robot with it"
        )
    return load(text, **options)
