"""ALMotion's Cartesian calls on the virtual NAO's :class:`~naoteleop.robots.virtual_nao.core.Core`:
the effector pose (``getPosition``/``getTransform``), the non-blocking targets (``setPositions``,
``setTransforms`` and their one-effector forms) and the blocking interpolations, with every
argument form NAOqi accepts (one value for all effectors or one per effector, a pose, a path or a
list of paths). The kinematics and IK are :mod:`~naoteleop.robots.virtual_nao.cartesian`'s."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

from naoteleop import nao
from naoteleop.nao import FloatArray
from naoteleop.robots.naoqi import NAOQI_BODY_NAMES
from naoteleop.robots.virtual_nao import cartesian
from naoteleop.robots.virtual_nao.core import Core, NaoqiError, Schedule, check_times, fraction

Parse = Callable[[Sequence[float]], FloatArray]
"""A NAOqi pose (6D position or 12/16-float transform) -> (4, 4) pose."""


def angles_now(core: Core, use_sensors: bool) -> dict[str, float]:
    """{joint: rad}: the sensed angles, or the commanded ones (call with ``core.lock`` held)."""
    source = core.sensed if use_sensors else core.command
    return dict(zip(NAOQI_BODY_NAMES, source.tolist(), strict=True))


def _effector_list(names: Any) -> list[str]:
    return [names] if isinstance(names, str) else [str(n) for n in names]


def _nesting(value: Any) -> int:
    """How deep lists nest in ``value`` along their first elements (a float: 0)."""
    depth = 0
    while isinstance(value, (list, tuple)) and value:
        depth, value = depth + 1, value[0]
    return depth


def _per_effector(values: Any, count: int, depth: int) -> list[Any]:
    """One entry per effector: ``values`` is one entry (lists nested ``depth`` deep; a scalar
    entry is shared by every effector) or a list of ``count`` entries."""
    if _nesting(values) == depth:
        if depth == 0:
            return [values] * count
        if count == 1:
            return [values]
        raise NaoqiError(f"one value for {count} effectors: give one per effector")
    items = list(values)
    if len(items) != count:
        raise NaoqiError(f"{len(items)} entries for {count} effectors")
    return items


def paths_per_effector(paths: Any, count: int) -> list[list[Any]]:
    """One path (a list of poses) per effector, from NAOqi's accepted forms: a pose, a path, or a
    list of paths (or of poses, one per effector)."""
    depth = _nesting(paths)
    if count == 1:
        while depth > 2 and len(paths) == 1:
            paths, depth = paths[0], depth - 1
        if depth in (1, 2):
            return [[paths] if depth == 1 else list(paths)]
    elif depth in (2, 3) and len(paths) == count:
        return [[p] if depth == 2 else list(p) for p in paths]
    raise NaoqiError(f"paths: expected a path (a list of poses) for each of the {count} effectors")


def _times(times: Any, count: int) -> list[list[float]]:
    """One list of times per effector (a scalar or a list for one effector)."""
    depth = _nesting(times)
    if count == 1:
        while depth > 1 and len(times) == 1:
            times, depth = times[0], depth - 1
        if depth in (0, 1):
            return [[float(times)] if depth == 0 else [float(t) for t in times]]
    elif depth in (1, 2) and len(times) == count:
        return [[float(t)] if depth == 1 else [float(v) for v in t] for t in times]
    raise NaoqiError(f"times: expected a list of times for each of the {count} effectors")


def _start(core: Core, names: Any, frame: Any) -> tuple[list[str], int, dict[str, float], FloatArray]:
    """The controlled effectors named, the frame, and the commanded angles and base pose now."""
    effectors = [cartesian.check_effector(n, controlled=True) for n in _effector_list(names)]
    space = cartesian.check_frame(frame)
    with core.lock:
        angles = angles_now(core, False)
        base = core.base_pose.copy()
    return effectors, space, angles, base


def pose(core: Core, name: Any, frame: Any, use_sensors: Any) -> FloatArray:
    """(4, 4) pose of effector ``name`` in ``frame``, from the sensed or commanded angles."""
    effector = cartesian.check_effector(name)
    space = cartesian.check_frame(frame)
    with core.lock:
        angles = angles_now(core, bool(use_sensors))
        base = core.base_pose.copy()
    return cartesian.pose_in_frame(effector, space, angles, base)


def set_targets(core: Core, names: Any, frame: Any, values: Any, speed: Any, mask: Any, parse: Parse) -> None:
    """Non-blocking: each effector heads for its pose (IK now, then the joints move at
    ``speed`` times their velocity limits); a new call interrupts the previous one."""
    effectors, space, angles, base = _start(core, names, frame)
    f = fraction(speed)
    targets = [parse(v) for v in _per_effector(values, len(effectors), 1)]
    masks = [int(m) for m in _per_effector(mask, len(effectors), 0)]
    solved = {
        chain: cartesian.solve_position(chain, target, space, m, angles, base)
        for chain, target, m in zip(effectors, targets, masks, strict=True)
    }
    with core.lock:
        for chain, q in solved.items():
            core.set_targets(nao.joint_names(chain), q.tolist(), f)


def interpolate(core: Core, names: Any, frame: Any, paths: Any, masks: Any, times: Any, parse: Parse) -> None:
    """Blocking: each effector passes its poses at the given times (each pose solved from the
    previous one's joints)."""
    effectors, space, angles, base = _start(core, names, frame)
    count = len(effectors)
    path_list = paths_per_effector(paths, count)
    mask_list = [int(m) for m in _per_effector(masks, count, 0)]
    time_list = _times(times, count)
    schedule: Schedule = {}
    for chain, poses, mask, key_times in zip(effectors, path_list, mask_list, time_list, strict=True):
        if len(poses) != len(key_times):
            raise NaoqiError(f"{chain}: {len(poses)} poses for {len(key_times)} times")
        check_times(chain, key_times)
        keys: list[list[float]] = []
        start = dict(angles)
        for p in poses:
            q = cartesian.solve_position(chain, parse(p), space, mask, start, base)
            start.update(zip(nao.joint_names(chain), q.tolist(), strict=True))
            keys.append(q.tolist())
        for j, joint in enumerate(nao.joint_names(chain)):
            schedule[joint] = [(key_times[k], keys[k][j]) for k in range(len(keys))]
    with core.lock:
        for joint in schedule:
            if core.stiffness[core.index[joint]] <= 0.0:
                raise NaoqiError(f"{joint} has stiffness 0: call wakeUp first")
    core.run_schedule(schedule)
