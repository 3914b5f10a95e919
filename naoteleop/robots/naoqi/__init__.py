"""The real NAO over NAOqi (libqi's ``qi`` package): :class:`NaoqiRobot`, a
:class:`~naoteleop.robots.base.Robot` that never blocks a control tick on the network.

The package: :mod:`~naoteleop.robots.naoqi.api` (NAOqi's joint, chain, effector and ALMemory
names), :mod:`~naoteleop.robots.naoqi.session` (importing qi, URLs, login, connecting),
:mod:`~naoteleop.robots.naoqi.commands` (setAngles/setPositions in flight and coalesced),
:mod:`~naoteleop.robots.naoqi.state` (the state fetched in the background, the link's latency),
:mod:`~naoteleop.robots.naoqi.robot` (the robot: state fetch, limits, posture, closing; its
docstring says which NAOqi calls are used and how the timing works). Every name below stays
importable from ``naoteleop.robots.naoqi``.
"""

from __future__ import annotations

from naoteleop.robots.naoqi.api import (
    AXIS_MASK_VEL,
    EFFECTORS,
    FRAME_TORSO,
    FSR_KEYS,
    GRAVITY,
    INERTIAL_KEYS,
    NAOQI_BODY_NAMES,
    NAOQI_CHAINS,
    SENSOR_KEYS,
    fsr_key,
    joint_names,
)
from naoteleop.robots.naoqi.commands import CommandQueue
from naoteleop.robots.naoqi.robot import NaoqiRobot
from naoteleop.robots.naoqi.session import (
    CHECKLIST,
    DEFAULT_PORT,
    QI_SETTLE_S,
    QiFuture,
    connect,
    import_qi,
    normalize_url,
)
from naoteleop.robots.naoqi.state import LATENCY_WINDOW, MAX_PLANNED_LATENCY_S, StateFetch

_import_qi = import_qi  # the name before the split (tests use it)

__all__ = [
    "AXIS_MASK_VEL",
    "CHECKLIST",
    "DEFAULT_PORT",
    "EFFECTORS",
    "FRAME_TORSO",
    "FSR_KEYS",
    "GRAVITY",
    "INERTIAL_KEYS",
    "LATENCY_WINDOW",
    "MAX_PLANNED_LATENCY_S",
    "NAOQI_BODY_NAMES",
    "NAOQI_CHAINS",
    "QI_SETTLE_S",
    "SENSOR_KEYS",
    "CommandQueue",
    "NaoqiRobot",
    "QiFuture",
    "StateFetch",
    "connect",
    "fsr_key",
    "import_qi",
    "joint_names",
    "normalize_url",
]
