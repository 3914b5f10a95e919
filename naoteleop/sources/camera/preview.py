"""``--preview``: the camera images with the landmarks drawn, in a window (Tk, where a display exists).

The window lives in its own thread (Tk wants every call from the thread that made it); the pose
thread hands it the newest image through :meth:`Preview.show` and never waits for it. Closing the
window stops the preview only, not the run.
"""

from __future__ import annotations

import os
import threading
from typing import Any

import numpy as np

from naoteleop.errors import CameraError
from naoteleop.sources.camera.capture import cv2_module
from naoteleop.sources.camera.pose import PoseResult

BONES: tuple[tuple[int, int], ...] = (
    (11, 12), (11, 13), (13, 15), (12, 14), (14, 16), (11, 23), (12, 24), (23, 24),
    (23, 25), (25, 27), (24, 26), (26, 28), (7, 0), (8, 0),
)  # fmt: skip
"""Landmark pairs drawn as lines (shoulders, arms, trunk, legs, ears to nose)."""


def draw_landmarks(rgb: Any, result: PoseResult | None, min_visibility: float = 0.5) -> Any:
    """A copy of ``rgb`` (H, W, 3) with the visible landmarks and bones drawn (left side green,
    right side red, as the person sees it)."""
    cv2 = cv2_module()
    out = np.array(rgb, dtype=np.uint8, copy=True)
    if result is None:
        cv2.putText(out, "no person", (10, 30), cv2.FONT_HERSHEY_SIMPLEX, 0.8, (255, 64, 64), 2)
        return out
    h, w = out.shape[:2]
    px = np.column_stack([result.image[:, 0] * w, result.image[:, 1] * h]).round().astype(int)
    seen = result.visibility >= min_visibility
    for a, b in BONES:
        if seen[a] and seen[b]:
            cv2.line(out, tuple(px[a].tolist()), tuple(px[b].tolist()), (255, 255, 255), 2)
    for i in np.flatnonzero(seen):
        color = (0, 200, 0) if i % 2 == 1 and i > 0 else (220, 0, 0) if i > 0 else (255, 255, 0)
        cv2.circle(out, tuple(px[i].tolist()), 4, color, -1)
    return out


class Preview:
    """A window that shows the newest annotated image; raises :class:`CameraError` at once if
    there is no display."""

    def __init__(self, title: str) -> None:
        if not os.environ.get("DISPLAY") and not os.environ.get("WAYLAND_DISPLAY"):
            raise CameraError("--preview needs a display (DISPLAY is not set); run without --preview")
        self.title = title
        self._image: Any = None
        self._lock = threading.Lock()
        self._ready = threading.Event()
        self._error: str | None = None
        self._thread = threading.Thread(target=self._loop, name="camera-preview", daemon=True)
        self._thread.start()
        self._ready.wait(5.0)
        if self._error is not None:
            raise CameraError(f"--preview: cannot open a window ({self._error}); run without --preview")

    def show(self, rgb: Any, result: PoseResult | None) -> None:
        """Hand over an image (called from the pose thread; never blocks on the window)."""
        with self._lock:
            self._image = draw_landmarks(rgb, result)

    def _loop(self) -> None:
        try:
            import tkinter

            from PIL import Image, ImageTk

            root = tkinter.Tk()
            root.title(f"naoteleop: {self.title}")
            label = tkinter.Label(root)
            label.pack()
        except Exception as exc:  # no Tk, no display: reported by __init__
            self._error = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
            self._ready.set()
            return
        self._ready.set()
        keep: list[Any] = []

        def refresh() -> None:
            with self._lock:
                image, self._image = self._image, None
            if image is not None:
                photo = ImageTk.PhotoImage(Image.fromarray(image))
                label.configure(image=photo)
                keep[:] = [photo]  # Tk shows it only while Python holds a reference
            root.after(15, refresh)

        root.after(15, refresh)
        root.mainloop()
