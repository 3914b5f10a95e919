"""Robot backends and their registry.

:func:`make_robot` builds a backend by name, importing its module only then (the MuJoCo and
NAOqi backends need optional extras). The interface is :class:`naoteleop.robots.base.Robot`.
"""

from __future__ import annotations

import importlib

from naoteleop.errors import UnknownNameError
from naoteleop.robots.base import Robot, RobotState

_REGISTRY: dict[str, tuple[str, str]] = {
    # name: (module, class)
    "kinematic": ("naoteleop.robots.kinematic", "KinematicRobot"),
    "mujoco": ("naoteleop.robots.mujoco_sim", "MujocoRobot"),
    "naoqi": ("naoteleop.robots.naoqi", "NaoqiRobot"),
}

BACKENDS: tuple[str, ...] = tuple(_REGISTRY)
"""The backend names :func:`make_robot` knows."""


def make_robot(backend: str, **options: object) -> Robot:
    """Build a backend by name (imports it lazily): one of :data:`BACKENDS`; ``options`` go to
    its constructor."""
    if backend not in _REGISTRY:
        raise UnknownNameError("backend", backend, BACKENDS)
    module_name, class_name = _REGISTRY[backend]
    cls = getattr(importlib.import_module(module_name), class_name)
    robot: Robot = cls(**options)
    return robot


__all__ = ["BACKENDS", "Robot", "RobotState", "make_robot"]
