"""The optional extras and a check that one is installed, made before any work starts.

A command that needs MuJoCo, matplotlib, qi or rosbags checks for them first (without importing
them: :func:`importlib.util.find_spec` only looks), so a missing extra costs one line and no
half-finished run, not a traceback after minutes of simulation.
"""

from __future__ import annotations

import importlib.util

from naoteleop.errors import DependencyMissingError

EXTRAS: dict[str, tuple[str, ...]] = {
    # extra: the top-level modules it provides
    "sim": ("mujoco",),
    "naoqi": ("qi",),
    "bag": ("rosbags",),
    "report": ("matplotlib",),
    "camera": ("mediapipe", "cv2"),
    "view": ("viser",),
}
"""Each extra of ``pyproject.toml`` with the modules whose presence stands for it."""


def missing(extra: str) -> tuple[str, ...]:
    """The modules of ``extra`` that are not installed (empty when it is complete)."""
    if extra not in EXTRAS:
        from naoteleop.errors import UnknownNameError

        raise UnknownNameError("extra", extra, EXTRAS)
    return tuple(m for m in EXTRAS[extra] if importlib.util.find_spec(m) is None)


def require(extra: str, needed_for: str) -> None:
    """Raise :class:`DependencyMissingError` naming ``needed_for`` and the pip line to run when
    ``extra`` is not installed."""
    absent = missing(extra)
    if absent:
        raise DependencyMissingError(
            f"{needed_for} needs {', '.join(absent)}, which is not installed: "
            f"pip install 'naoteleop[{extra}]' (or `make install` in a clone)"
        )
