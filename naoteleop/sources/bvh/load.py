"""Loading a BVH file as a :class:`~naoteleop.skeleton.Motion` (:func:`load_bvh`): parse, map the
joints, forward kinematics of the mapped nodes only, units, axes.

Units: inferred from the size of the skeleton (stature by
:meth:`~naoteleop.skeleton.Motion.standing_height` in 1.2-2.1 m; of metres, centimetres,
millimetres, inches and CMU units of 5.644 cm, the one giving a stature nearest 1.7 m) unless
``units=`` or ``scale=`` (metres per file unit) is given.

Axes: the up axis is the world axis nearest the median direction mid-hip -> neck over the clip
(Y-up files become z-up by a proper rotation, so left stays left); the result is then turned
about z so that the person faces +x in the first frame, and shifted so that the first frame's
mid-hip is above the origin (the floor height is kept). ``face_forward_x=False`` keeps the file's
heading after the up-axis change.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

import numpy as np

from naoteleop.errors import FileFormatError, InvalidInputError, UnknownNameError
from naoteleop.skeleton import OPENNI_JOINTS, FloatArray, Motion, face_forward
from naoteleop.sources.bvh.fk import node_positions
from naoteleop.sources.bvh.naming import JointMapping, map_joints
from naoteleop.sources.bvh.parser import parse_bvh

UNITS: dict[str, float] = {
    "m": 1.0,
    "cm": 0.01,
    "mm": 0.001,
    "in": 0.0254,
    "inch": 0.0254,
    "inches": 0.0254,
    "cmu": 0.0254 / 0.45,
}
"""Metres per file unit of the ``units=`` choices (CMU's ASF unit is 1/0.45 inch = 5.644 cm)."""

_INFER_UNITS = ("m", "cm", "mm", "in", "cmu")


def _joint_positions(
    world: FloatArray, column: Mapping[int, int], mapping: JointMapping
) -> dict[str, FloatArray]:
    """OpenNI joint -> (N, 3) positions from ``world`` (N, M, 3), whose column of node k is ``column[k]``."""
    out = {}
    for name in OPENNI_JOINTS:
        nodes = mapping.nodes.get(name, ())
        if nodes:
            out[name] = world[:, [column[k] for k in nodes]].mean(axis=1)
    mid_hip = 0.5 * (out["left_hip"] + out["right_hip"])
    if "torso" not in out:
        out["torso"] = 0.5 * (out["neck"] + mid_hip)
    return out


def _up_rotation(joints: Mapping[str, FloatArray]) -> FloatArray:
    """(3, 3) proper rotation taking the file's up axis (nearest signed axis to mid-hip -> neck) to +z."""
    v = joints["neck"] - 0.5 * (joints["left_hip"] + joints["right_hip"])
    v = v / (np.linalg.norm(v, axis=-1, keepdims=True) + 1e-12)
    m = np.median(v, axis=0)
    axis = int(np.argmax(np.abs(m)))
    sign = 1.0 if m[axis] >= 0 else -1.0
    if axis == 2:
        return np.diag([sign, 1.0, sign])  # +z: identity; -z: turn 180 deg about y
    if axis == 1:
        # y up -> z: rotate +90 deg about x (y -> z, z -> -y); y down -> -90 deg
        return np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -sign], [0.0, sign, 0.0]])
    # x up -> z: rotate -90 deg about y (x -> z, z -> -x)
    return np.array([[0.0, 0.0, -sign], [0.0, 1.0, 0.0], [sign, 0.0, 0.0]])


def infer_scale(raw_height: float, path: str = "<bvh>") -> tuple[str, float]:
    """(unit name, metres per unit) giving a stature nearest 1.7 m among those in 1.2-2.1 m."""
    if not (np.isfinite(raw_height) and raw_height > 0):
        raise FileFormatError(f"{path}: skeleton has no size; cannot infer units (pass units= or scale=)")
    best = min(_INFER_UNITS, key=lambda u: abs(np.log(raw_height * UNITS[u] / 1.7)))
    return best, UNITS[best]


def load_bvh(
    path: str | Path,
    *,
    units: str | None = None,
    scale: float | None = None,
    joint_map: Mapping[str, str] | None = None,
    face_forward_x: bool = True,
) -> Motion:
    """Load a BVH file as a :class:`Motion` (see the module docstring for the conventions).

    Args:
        path: the .bvh file.
        units: one of :data:`UNITS` (``"m"``, ``"cm"``, ``"mm"``, ``"in"``, ``"cmu"``); default inferred.
        scale: metres per file unit (overrides ``units``).
        joint_map: OpenNI joint name -> BVH joint name, for joints the automatic mapping gets wrong.
        face_forward_x: turn the person to face +x in the first frame (else keep the heading).
    """
    bvh = parse_bvh(path)
    mapping = map_joints(bvh, joint_map)
    n_frames, frame_time = bvh.n_frames, float(bvh.frame_time)
    used = sorted({k for nodes in mapping.nodes.values() for k in nodes})
    with np.errstate(all="ignore"):
        world = node_positions(bvh, used)
    del bvh  # memory: the (N, C) channel array is needed no more
    finite = np.all(np.isfinite(world), axis=(1, 2))
    if not finite.all():
        bad = int(np.argmin(finite))
        raise FileFormatError(f"{path}: frame {bad}: joint positions overflow (values too large)")
    joints = _joint_positions(world, {k: i for i, k in enumerate(used)}, mapping)
    del world
    R = _up_rotation(joints)
    for name in joints:  # one joint at a time: no second copy of all of them
        joints[name] = np.einsum("ij,nj->ni", R, joints[name])  # (N, 3) @ R.T without BLAS overhead
    times = np.arange(n_frames, dtype=float) * frame_time
    raw = Motion.from_joints(times, joints, fps=1.0 / frame_time, source=str(path))
    del joints
    raw_height = raw.standing_height()
    if scale is not None:
        if not (np.isfinite(scale) and scale > 0):
            raise InvalidInputError(
                f"{path}: scale must be a positive number of metres per unit, got {scale}"
            )
        unit_name, metres = "scale", float(scale)
    elif units is not None:
        if units not in UNITS:
            raise UnknownNameError("BVH unit", units, UNITS)
        unit_name, metres = units, UNITS[units]
    else:
        unit_name, metres = infer_scale(raw_height, str(path))
    names, valid = raw.joint_names, raw.valid
    pos = raw.positions * metres
    del raw
    notes = list(mapping.notes)
    stature = raw_height * metres
    if not 1.2 <= stature <= 2.1:
        notes.append(f"estimated stature {stature:.2f} m is outside 1.2-2.1 m: check units= or scale=")
    if not np.all(np.isfinite(pos)):
        raise FileFormatError(f"{path}: joint positions overflow (values too large)")
    if face_forward_x:
        pos = face_forward(pos, names, 0)
    meta = {
        "units": unit_name,
        "metres_per_unit": metres,
        "frames": n_frames,
        "mapping": {k: list(v) for k, v in mapping.names.items()},
        "stature_m": stature,
        "notes": notes,
    }
    return Motion(names, pos, times, valid, fps=1.0 / frame_time, source=str(path), meta=meta)
