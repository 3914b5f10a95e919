"""Build the real-motion corpus ``data/corpus/*.bvh`` from the CMU clips in ``data/mocap``.

Every clip is real motion capture or an edit of it: played faster, mirrored, cut, with
Kinect-like noise or 1-3 frame foot glitches, with a T-pose start, with body parts re-posed
(a forward bend with hanging arms, punches, kicks, a held one-leg stand, a spin), and written
out with another rig's joint names, units and up axis:

* ``cmu``: the CMU files' own names (01_01: Hips/LeftUpLeg/LeftArm; 131: LeftHip/LeftCollar),
  CMU units (5.644 cm), Y up;
* ``mixamo``: ``mixamorig:`` names, centimetres, Y up, a HeadTop_End end site;
* ``biped``: 3ds Max Biped names (``Bip01 L Thigh``), inches, Z up;
* ``lr``: ``Hip_L``/``Knee_R`` names, metres, Y up, a zero-length head end site.

Run ``.venv/bin/python bench/make_corpus.py`` from the repository root; the output is
deterministic (seeded noise) and small (frames resampled to 60 Hz). ``data/corpus/corpus.json``
lists the clips with what each one tests and whether it is **held out** (never used to tune
anything; the bench reports it apart).

Edits work on the BVH channels: a joint's local rotation is ``R = R_1(a_1) R_2(a_2) R_3(a_3)`` in
its CHANNELS order (intrinsic), read and written with scipy's ``Rotation`` (upper-case axis
sequences are intrinsic).
"""

from __future__ import annotations

import argparse
import json
import re
from collections.abc import Callable
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation, Slerp

from naoteleop.sources.bvh import BvhData, BvhJoint, parse_bvh

ROOT = Path(__file__).resolve().parent.parent
MOCAP = ROOT / "data" / "mocap"
OUT = ROOT / "data" / "corpus"
CMU_M = 0.0254 / 0.45  # metres per CMU unit
FPS = 60.0


# --- Channels <-> rotations ------------------------------------------------------------------


def _rot_channels(j: BvhJoint) -> list[int]:
    return [c for c, name in enumerate(j.channels) if name.endswith("rotation")]


def _order(j: BvhJoint) -> str:
    return "".join(j.channels[c][0].upper() for c in _rot_channels(j))


def local_rotations(bvh: BvhData, k: int) -> Rotation:
    """(N,) local rotations of node ``k`` (identity for nodes without rotation channels)."""
    j = bvh.joints[k]
    cols = [j.channel_start + c for c in _rot_channels(j)]
    if not cols:
        return Rotation.identity(bvh.n_frames)
    return Rotation.from_euler(_order(j), bvh.data[:, cols], degrees=True)


def set_local_rotations(bvh: BvhData, k: int, rot: Rotation, frames: np.ndarray | None = None) -> None:
    j = bvh.joints[k]
    cols = [j.channel_start + c for c in _rot_channels(j)]
    if len(cols) != 3:
        raise ValueError(f"{j.name}: needs 3 rotation channels to be re-posed")
    rows = np.arange(bvh.n_frames) if frames is None else frames
    bvh.data[np.ix_(rows, cols)] = rot.as_euler(_order(j), degrees=True)


def world_rotations(bvh: BvhData) -> list[Rotation]:
    out: list[Rotation] = []
    for k, j in enumerate(bvh.joints):
        local = local_rotations(bvh, k)
        out.append(local if j.parent < 0 else out[j.parent] * local)
    return out


def world_positions(bvh: BvhData) -> np.ndarray:
    """(N, K, 3) node positions (file units and axes)."""
    rots = world_rotations(bvh)
    pos = np.zeros((bvh.n_frames, len(bvh.joints), 3))
    for k, j in enumerate(bvh.joints):
        t = np.broadcast_to(j.offset, (bvh.n_frames, 3)).copy()
        for c, name in enumerate(j.channels):
            if name.endswith("position"):
                t[:, "XYZ".index(name[0].upper())] = bvh.data[:, j.channel_start + c]
        pos[:, k] = t if j.parent < 0 else pos[:, j.parent] + rots[j.parent].apply(t)
    return pos


def copy_bvh(bvh: BvhData) -> BvhData:
    joints = [replace(j, offset=j.offset.copy(), children=list(j.children)) for j in bvh.joints]
    return BvhData(bvh.path, joints, bvh.frame_time, bvh.data.copy())


def find(bvh: BvhData, *names: str) -> int:
    for name in names:
        for k, j in enumerate(bvh.joints):
            if j.name == name:
                return k
    raise KeyError(f"none of {names} in {bvh.path}")


# --- Time edits ------------------------------------------------------------------------------


def cut(bvh: BvhData, t0: float, t1: float) -> BvhData:
    out = copy_bvh(bvh)
    a, b = round(t0 / bvh.frame_time), round(t1 / bvh.frame_time)
    out.data = out.data[a:b].copy()
    return out


def resample(bvh: BvhData, fps: float, speed: float = 1.0) -> BvhData:
    """Play ``speed`` times faster, sampled at ``fps`` (rotations slerped, positions linear)."""
    n = bvh.n_frames
    t_src = np.arange(n) * bvh.frame_time
    t_new = np.arange(0.0, t_src[-1] / speed + 1e-9, 1.0 / fps) * speed
    out = copy_bvh(bvh)
    out.frame_time = 1.0 / fps
    out.data = np.zeros((len(t_new), bvh.data.shape[1]))
    for k, j in enumerate(bvh.joints):
        for c, name in enumerate(j.channels):
            if name.endswith("position"):
                col = j.channel_start + c
                out.data[:, col] = np.interp(t_new, t_src, bvh.data[:, col])
        if _rot_channels(j):
            rot = Slerp(t_src, local_rotations(bvh, k))(t_new)
            set_local_rotations(out, k, rot)
    return out


def stance(bvh: BvhData, t0: float, t1: float, duration: float) -> BvhData:
    """``duration`` seconds of a person standing: the clip's still segment [t0, t1] played
    forward and backward (real micro-motion, no seam)."""
    a, b = round(t0 / bvh.frame_time), round(t1 / bvh.frame_time)
    n = round(duration / bvh.frame_time)
    period = 2 * (b - a - 1)
    k = np.arange(n) % period
    idx = a + np.where(k < b - a, k, period - k)
    out = copy_bvh(bvh)
    out.data = bvh.data[idx].copy()
    return out


def concat(first: BvhData, second: BvhData) -> BvhData:
    out = copy_bvh(first)
    out.data = np.vstack([first.data, second.data])
    return out


# --- Spatial edits ---------------------------------------------------------------------------


def mirror(bvh: BvhData, lateral_axis: int = 0) -> BvhData:
    """Mirror image through the plane normal to ``lateral_axis`` (left and right names swapped).

    ``M R M`` with ``M`` the reflection keeps rotations about the lateral axis and negates the
    two others; offsets and positions negate their lateral component.
    """
    out = copy_bvh(bvh)
    axis = "XYZ"[lateral_axis]
    for j in out.joints:
        j.offset[lateral_axis] *= -1.0
        for c, name in enumerate(j.channels):
            col = j.channel_start + c
            if name.endswith("position") and name[0].upper() == axis:
                out.data[:, col] *= -1.0
            if name.endswith("rotation") and name[0].upper() != axis:
                out.data[:, col] *= -1.0
        j.name = swap_sides(j.name)
    return out


def swap_sides(name: str) -> str:
    table = {"Left": "Right", "Right": "Left", "left": "right", "right": "left"}
    name = re.sub(r"Left|Right|left|right", lambda m: table[m.group(0)], name)
    # CMU's L/R prefixes: LHipJoint, LThumb, lhand, RFingers...
    return re.sub(
        r"^([LRlr])(?=[A-Z]|hand)", lambda m: {"L": "R", "R": "L", "l": "r", "r": "l"}[m.group(1)], name
    )


def y_up_to_z_up(bvh: BvhData) -> BvhData:
    """The same motion in Z-up axes (x stays, y -> z, z -> -y): ``R' = C R C^T`` per joint, so a
    Yrotation becomes a Zrotation of the same angle and a Zrotation a Yrotation of the opposite
    angle; offsets and positions become ``C p``."""
    out = copy_bvh(bvh)
    C = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])
    rename = {"X": ("X", 1.0), "Y": ("Z", 1.0), "Z": ("Y", -1.0)}
    for j in out.joints:
        j.offset = C @ j.offset
        names = []
        for c, name in enumerate(j.channels):
            new_axis, sign = rename[name[0].upper()]
            names.append(new_axis + name[1:])
            out.data[:, j.channel_start + c] *= sign
        j.channels = tuple(names)
    return out


def scale(bvh: BvhData, factor: float) -> BvhData:
    out = copy_bvh(bvh)
    for j in out.joints:
        j.offset = j.offset * factor
        for c, name in enumerate(j.channels):
            if name.endswith("position"):
                out.data[:, j.channel_start + c] *= factor
    return out


def noise(bvh: BvhData, sigma_deg: float, seed: int, root_sigma: float = 0.0) -> BvhData:
    """Kinect-like jitter: white Gaussian noise on every rotation channel (and the root position)."""
    rng = np.random.default_rng(seed)
    out = copy_bvh(bvh)
    for j in out.joints:
        for c, name in enumerate(j.channels):
            col = j.channel_start + c
            if name.endswith("rotation"):
                out.data[:, col] += rng.normal(0.0, sigma_deg, bvh.n_frames)
            elif root_sigma > 0:
                out.data[:, col] += rng.normal(0.0, root_sigma, bvh.n_frames)
    return out


def leg_nodes(bvh: BvhData, side: str) -> list[int]:
    """The hip, knee and ankle nodes of one leg (CMU names of either convention)."""
    s = "Left" if side == "left" else "Right"
    return [
        find(bvh, f"{s}UpLeg", f"{s}Hip"),
        find(bvh, f"{s}Leg", f"{s}Knee"),
        find(bvh, f"{s}Foot", f"{s}Ankle"),
    ]


def foot_glitches(bvh: BvhData, events: list[tuple[float, int, str]]) -> BvhData:
    """At each (time [s], frames, side) the leg takes, for 1-3 frames, the pose of the clip's
    frame where that ankle is highest above the other (a tracker's foot glitch)."""
    out = copy_bvh(bvh)
    pos = world_positions(bvh)
    for t, count, side in events:
        nodes = leg_nodes(bvh, side)
        other = leg_nodes(bvh, "right" if side == "left" else "left")
        lift = pos[:, nodes[2], 1] - pos[:, other[2], 1]
        src = int(np.argmax(lift))
        f0 = round(t / bvh.frame_time)
        for k in nodes[:2]:
            rot = local_rotations(bvh, k)
            set_local_rotations(out, k, Rotation.concatenate([rot[src]] * count), np.arange(f0, f0 + count))
    return out


def tpose_start(bvh: BvhData, hold_s: float, blend_s: float) -> BvhData:
    """Prepend ``hold_s`` of the rest pose (a T-pose for CMU skeletons; root kept as in frame 0)
    and a ``blend_s`` slerp into the clip's first frame."""
    n_hold, n_blend = round(hold_s / bvh.frame_time), round(blend_s / bvh.frame_time)
    pre = copy_bvh(bvh)
    pre.data = np.repeat(bvh.data[:1], n_hold + n_blend, axis=0)
    w = np.concatenate([np.zeros(n_hold), np.linspace(0.0, 1.0, n_blend + 1)[:-1]])
    for k, j in enumerate(bvh.joints):
        if j.parent < 0 or len(_rot_channels(j)) != 3:
            continue
        first = local_rotations(bvh, k)[0]
        key = Rotation.concatenate([Rotation.identity(), first])
        set_local_rotations(pre, k, Slerp([0.0, 1.0], key)(w))
    return concat(pre, bvh)


def _smooth_weight(t: np.ndarray, t0: float, rise: float, hold: float, fall: float) -> np.ndarray:
    """0 -> 1 (smoothstep over ``rise``) -> hold -> 0 (over ``fall``)."""

    def ss(x: np.ndarray) -> np.ndarray:
        x = np.clip(x, 0.0, 1.0)
        return x * x * (3 - 2 * x)

    return ss((t - t0) / rise) * (1.0 - ss((t - t0 - rise - hold) / fall))


def pose_bones(
    bvh: BvhData, directions: dict[int, Callable[[np.ndarray], np.ndarray]], weight: np.ndarray
) -> BvhData:
    """Re-pose bones: node k's bone (to its first child) points along ``directions[k](frames)``
    ((N, 3) world directions) by ``weight`` (N,) (slerp from the clip's own rotation). Nodes
    are processed parents first; children keep their local rotations unless re-posed too."""
    out = copy_bvh(bvh)
    for k in sorted(directions):
        j = out.joints[k]
        child = out.joints[j.children[0]]
        world = world_rotations(out)
        parent = world[j.parent]
        cur = world[k]
        bone_now = cur.apply(child.offset / np.linalg.norm(child.offset))
        want = directions[k](np.arange(out.n_frames))
        want = want / np.linalg.norm(want, axis=1, keepdims=True)
        axis = np.cross(bone_now, want)
        s = np.linalg.norm(axis, axis=1)
        ang = np.arctan2(s, np.sum(bone_now * want, axis=1))
        rv = np.where(s[:, None] > 1e-9, axis / np.maximum(s, 1e-12)[:, None], 0.0) * (ang * weight)[:, None]
        new_world = Rotation.from_rotvec(rv) * cur
        set_local_rotations(out, k, parent.inv() * new_world)
    return out


def body_axes(bvh: BvhData, up_axis: int = 1) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(N, 3) forward, left, up world directions of the person (from the hips)."""
    pos = world_positions(bvh)
    lh = find(bvh, "LeftUpLeg", "LeftHip")
    rh = find(bvh, "RightUpLeg", "RightHip")
    up = np.zeros((bvh.n_frames, 3))
    up[:, up_axis] = 1.0
    left = pos[:, lh] - pos[:, rh]
    left -= np.sum(left * up, axis=1, keepdims=True) * up
    left /= np.linalg.norm(left, axis=1, keepdims=True)
    return np.cross(left, up), left, up


def forward_bend(bvh: BvhData, t0: float, angle_deg: float) -> BvhData:
    """Bend the spine forward by ``angle_deg`` (shared by the first two spine joints) over 1.5 s,
    hold 2 s, come back over 1.5 s; the upper arms and forearms keep their world directions, so
    hanging arms stay hanging."""
    names = [j.name for j in bvh.joints]
    spine = [k for k in range(len(names)) if names[k] in ("LowerBack", "Spine", "lowerback", "Chest")][:2]
    arms = [find(bvh, f"{s}Arm", f"{s}Shoulder") for s in ("Left", "Right")] + [
        find(bvh, f"{s}ForeArm", f"{s}Elbow") for s in ("Left", "Right")
    ]
    before = world_rotations(bvh)
    arm_dirs = {k: before[k].apply(bvh.joints[bvh.joints[k].children[0]].offset) for k in arms}
    t = np.arange(bvh.n_frames) * bvh.frame_time
    w = _smooth_weight(t, t0, 1.5, 2.0, 1.5)
    _, left, _ = body_axes(bvh)
    out = copy_bvh(bvh)
    for k in spine:
        world = world_rotations(out)
        parent_w = world[bvh.joints[k].parent]
        # rotate about the person's left axis: forward (+x) goes down
        bend = Rotation.from_rotvec(left * np.deg2rad(angle_deg / len(spine)) * w[:, None])
        set_local_rotations(out, k, parent_w.inv() * bend * world[k])
    return pose_bones(out, {k: (lambda f, d=arm_dirs[k]: d[f]) for k in arms}, np.ones(bvh.n_frames))


def punches(bvh: BvhData, t0: float, count: int, period: float) -> BvhData:
    """Alternating straight punches forward at shoulder height (0.15 s out, 0.05 s held, 0.2 s
    back) from the clip's own arm posture."""
    fwd, left, _ = body_axes(bvh)
    t = np.arange(bvh.n_frames) * bvh.frame_time
    out = bvh
    for side, phase in (("Left", 0.0), ("Right", 0.5)):
        w = sum(_smooth_weight(t, t0 + (i + phase) * period, 0.15, 0.05, 0.2) for i in range(count))
        inward = -left if side == "Left" else left
        d = fwd + 0.15 * inward
        sh, el = find(out, f"{side}Arm", f"{side}Shoulder"), find(out, f"{side}ForeArm", f"{side}Elbow")
        out = pose_bones(out, {sh: lambda f, d=d: d[f], el: lambda f, d=d: d[f]}, np.asarray(w))
    return out


def kicks(bvh: BvhData, t0: float, side: str, count: int, period: float) -> BvhData:
    """Front kicks of one leg: thigh to 70 deg forward, then the shank extended, back down
    (0.25 s up, 0.1 s held, 0.3 s down); the other leg stands."""
    fwd, _, up = body_axes(bvh)
    t = np.arange(bvh.n_frames) * bvh.frame_time
    w = sum(_smooth_weight(t, t0 + i * period, 0.25, 0.1, 0.3) for i in range(count))
    hip, knee, _ = leg_nodes(bvh, side)
    a = np.deg2rad(70.0)
    thigh = np.cos(a) * -up + np.sin(a) * fwd
    shank = np.cos(np.deg2rad(80.0)) * -up + np.sin(np.deg2rad(80.0)) * fwd
    return pose_bones(bvh, {hip: lambda f: thigh[f], knee: lambda f: shank[f]}, np.asarray(w))


def one_leg_stand(bvh: BvhData, t0: float, side: str, hold: float, pose_from: BvhData) -> BvhData:
    """Stand on the ``side`` leg for ``hold`` seconds: the other leg takes, over 0.2 s, the pose of
    ``pose_from``'s frame (same skeleton) where that ankle is highest above the standing one,
    holds it, and comes back over 0.25 s."""
    lifted = "right" if side == "left" else "left"
    pos = world_positions(pose_from)
    nodes = leg_nodes(bvh, lifted)
    other = leg_nodes(bvh, side)
    src_frame = int(np.argmax(pos[:, nodes[2], 1] - pos[:, other[2], 1]))
    t = np.arange(bvh.n_frames) * bvh.frame_time
    w = _smooth_weight(t, t0, 0.2, hold, 0.25)
    out = copy_bvh(bvh)
    for k in nodes[:2]:
        rot = local_rotations(bvh, k)
        q0 = rot.as_quat()
        q1 = np.repeat(local_rotations(pose_from, k)[src_frame].as_quat()[None], bvh.n_frames, axis=0)
        q1 = np.where(np.sum(q0 * q1, axis=1, keepdims=True) < 0, -q1, q1)
        q = (1 - w)[:, None] * q0 + w[:, None] * q1
        set_local_rotations(out, k, Rotation.from_quat(q / np.linalg.norm(q, axis=1, keepdims=True)))
    return out


def spin(bvh: BvhData, t0: float, turns: float, duration: float) -> BvhData:
    """Turn the whole person about the vertical through the root by ``turns`` x 360 deg."""
    out = copy_bvh(bvh)
    t = np.arange(bvh.n_frames) * bvh.frame_time
    x = np.clip((t - t0) / duration, 0.0, 1.0)
    yaw = 2 * np.pi * turns * x * x * (3 - 2 * x)
    turn = Rotation.from_rotvec(np.outer(yaw, [0.0, 1.0, 0.0]))
    set_local_rotations(out, 0, turn * local_rotations(bvh, 0))
    return out


def arm_swings(bvh: BvhData, t0: float, duration: float, freq_hz: float) -> BvhData:
    """Fast arm swings: both arms straight, swinging in opposition from 60 deg back to 90 deg
    forward at ``freq_hz``."""
    fwd, left, up = body_axes(bvh)
    t = np.arange(bvh.n_frames) * bvh.frame_time
    w = _smooth_weight(t, t0, 0.3, duration, 0.3)
    out = bvh
    for side, sign in (("Left", 1.0), ("Right", -1.0)):
        ang = np.deg2rad(15.0 + 75.0 * np.sin(2 * np.pi * freq_hz * (t - t0)) * sign)
        outward = left if side == "Left" else -left
        d = np.cos(ang)[:, None] * -up + np.sin(ang)[:, None] * fwd + 0.2 * outward
        sh, el = find(out, f"{side}Arm", f"{side}Shoulder"), find(out, f"{side}ForeArm", f"{side}Elbow")
        out = pose_bones(out, {sh: lambda f, d=d: d[f], el: lambda f, d=d: d[f]}, w)
    return out


# --- Rigs ------------------------------------------------------------------------------------

RIG_NAMES: dict[str, tuple[str | None, str | None, str | None]] = {
    # a CMU left-side joint name (both CMU spellings): (mixamo, 3ds Max Biped, "lr" rig); None: ExtraN
    "Hips":          ("Hips", "Pelvis", "Pelvis"),
    "LHipJoint":     (None, None, None),
    "RHipJoint":     (None, None, None),
    "LeftUpLeg":     ("LeftUpLeg", "L Thigh", "Hip_L"),
    "LeftLeg":       ("LeftLeg", "L Calf", "Knee_L"),
    "LeftFoot":      ("LeftFoot", "L Foot", "Ankle_L"),
    "LeftToeBase":   ("LeftToeBase", "L Toe0", "Toe_L"),
    "LeftHip":       ("LeftUpLeg", "L Thigh", "Hip_L"),
    "LeftKnee":      ("LeftLeg", "L Calf", "Knee_L"),
    "LeftAnkle":     ("LeftFoot", "L Foot", "Ankle_L"),
    "LeftToe":       ("LeftToeBase", "L Toe0", "Toe_L"),
    "LowerBack":     ("Spine", "Spine", "Waist"),
    "Spine":         ("Spine1", "Spine1", "Spine"),
    "Spine1":        ("Spine2", "Spine2", "Chest"),
    "lowerback":     ("Spine", "Spine", "Waist"),
    "Chest":         ("Spine1", "Spine1", "Spine"),
    "Chest2":        ("Spine2", "Spine2", "Chest"),
    "Neck":          ("Neck", "Neck", "Neck"),
    "Neck1":         ("Neck1", None, None),
    "lowerneck":     ("Neck", "Neck", "Neck"),
    "Head":          ("Head", "Head", "Head"),
    "LeftShoulder":  ("LeftShoulder", "L Clavicle", "Clavicle_L"),
    "LeftArm":       ("LeftArm", "L UpperArm", "Shoulder_L"),
    "LeftForeArm":   ("LeftForeArm", "L Forearm", "Elbow_L"),
    "LeftHand":      ("LeftHand", "L Hand", "Wrist_L"),
    "LeftCollar":    ("LeftShoulder", "L Clavicle", "Clavicle_L"),
    "LeftElbow":     ("LeftForeArm", "L Forearm", "Elbow_L"),
    "LeftWrist":     ("LeftHand", "L Hand", "Wrist_L"),
}  # fmt: skip
"""One row per source joint name (right-side names are derived from the left ones)."""
MIXAMO, BIPED, LR = ({k: names[i] for k, names in RIG_NAMES.items()} for i in range(3))


def _rename(bvh: BvhData, table: dict[str, str | None], style: str) -> BvhData:
    out = copy_bvh(bvh)
    used: set[str] = set()
    for k, j in enumerate(out.joints):
        if j.end_site:
            continue
        right = j.name.startswith("Right")
        new = table.get("Left" + j.name[5:] if right else j.name)
        if new is None:
            new = f"Extra{k}"
        elif right:
            new = new.replace("Left", "Right").replace("L ", "R ").replace("_L", "_R")
        if style == "mixamo":
            new = "mixamorig:" + new
        elif style == "biped":
            new = "Bip01 " + new
        while new in used:
            new += "_"
        used.add(new)
        j.name = new
    return out


def as_rig(bvh: BvhData, rig: str) -> BvhData:
    """The clip (CMU units, Y up) with another rig's names, units and axes."""
    if rig == "cmu":
        return bvh
    if rig == "mixamo":
        out = scale(_rename(bvh, MIXAMO, "mixamo"), CMU_M * 100.0)
        _head_end(out, 18.0)  # HeadTop_End: 18 cm above the head joint (mixamo's skull top)
        return out
    if rig == "biped":
        return y_up_to_z_up(scale(_rename(bvh, BIPED, "biped"), CMU_M / 0.0254))
    if rig == "lr":
        out = scale(_rename(bvh, LR, "lr"), CMU_M)
        _head_end(out, 0.0)  # a zero-length head end site
        return out
    raise ValueError(rig)


def _head_end(bvh: BvhData, length: float) -> None:
    head = next(k for k, j in enumerate(bvh.joints) if j.name.endswith("Head"))
    for c in bvh.joints[head].children:
        if bvh.joints[c].end_site:
            off = bvh.joints[c].offset
            n = np.linalg.norm(off)
            bvh.joints[c].offset = off / n * length if n > 0 else np.array([0.0, length, 0.0])


# --- Writing ---------------------------------------------------------------------------------


def write_bvh(bvh: BvhData, path: Path) -> None:
    lines = ["HIERARCHY"]

    def emit(k: int, depth: int) -> None:
        j = bvh.joints[k]
        pad = "\t" * depth
        if j.end_site:
            lines.append(f"{pad}End Site")
        else:
            lines.append(f"{pad}{'ROOT' if j.parent < 0 else 'JOINT'} {j.name}")
        lines.append(pad + "{")
        lines.append(f"{pad}\tOFFSET {j.offset[0]:.5f} {j.offset[1]:.5f} {j.offset[2]:.5f}")
        if not j.end_site:
            lines.append(f"{pad}\tCHANNELS {len(j.channels)} {' '.join(j.channels)}")
        for c in j.children:
            emit(c, depth + 1)
        lines.append(pad + "}")

    emit(0, 0)
    lines += ["MOTION", f"Frames: {bvh.n_frames}", f"Frame Time: {bvh.frame_time:.7f}"]
    is_rot = np.zeros(bvh.data.shape[1], dtype=bool)
    for j in bvh.joints:
        for c, name in enumerate(j.channels):
            is_rot[j.channel_start + c] = name.endswith("rotation")
    # 0.01 deg and 0.1 mm (in metres, the finest unit here) are far below any tracker's noise
    rounded = np.where(is_rot, np.round(bvh.data, 2), np.round(bvh.data, 4)) + 0.0
    lines += [" ".join(f"{v:g}" for v in row) for row in rounded]
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")


# --- The corpus ------------------------------------------------------------------------------


@dataclass
class Clip:
    name: str
    rig: str
    what: str
    held_out: bool
    build: Callable[[], BvhData]


def _src(name: str) -> BvhData:
    return parse_bvh(MOCAP / name)


def clips() -> list[Clip]:
    a, b, c = "01_01.bvh", "131_01.bvh", "131_03.bvh"

    def r(bvh: BvhData, speed: float = 1.0) -> BvhData:
        return resample(bvh, FPS, speed)

    def still(seconds: float) -> BvhData:  # 131_01's standing end (7.0-8.2 s) at 60 Hz
        return stance(r(_src(b)), 7.0, 8.2, seconds)

    glitches = [(2.0, 1, "left"), (3.5, 2, "right"), (5.0, 3, "left"), (6.2, 3, "right")]
    return [
        Clip("cmu_01_01", "cmu", "jumps forward, turns (CMU 01_01 as is)", False, lambda: r(_src(a))),
        Clip(
            "cmu_131_01", "cmu", "start, walk, stop, hand above head (CMU 131_01)", False, lambda: r(_src(b))
        ),
        Clip("cmu_131_03", "cmu", "start, hop, stop (CMU 131_03)", False, lambda: r(_src(c))),
        Clip("mixamo_01_01_fast", "mixamo", "01_01 jumps at 2x speed", False, lambda: r(_src(a), 2.0)),
        Clip("biped_131_03_mirror", "biped", "131_03 hop mirrored", False, lambda: r(mirror(_src(c)))),
        Clip(
            "lr_131_01_kinect",
            "lr",
            "131_01 with 1.5 deg Kinect-like jitter and 1-3 frame foot glitches",
            False,
            lambda: noise(foot_glitches(r(_src(b)), glitches), 1.5, seed=1),
        ),
        Clip(
            "mixamo_tpose_131_03",
            "mixamo",
            "T-pose start, then 131_03",
            False,
            lambda: tpose_start(r(_src(c)), 1.0, 0.8),
        ),
        Clip(
            "biped_forward_bend",
            "biped",
            "forward bend (~60 deg trunk pitch), arms hanging (standing)",
            False,
            lambda: forward_bend(still(7.0), 1.0, 85.0),
        ),
        Clip(
            "lr_punches",
            "lr",
            "alternating punches, 2.5 per s (standing)",
            False,
            lambda: punches(still(6.0), 1.0, 8, 0.8),
        ),
        Clip(
            "cmu_kicks",
            "cmu",
            "three right front kicks (standing)",
            False,
            lambda: kicks(still(7.0), 1.0, "right", 3, 1.8),
        ),
        Clip(
            "mixamo_arm_swings",
            "mixamo",
            "straight arms swung at 1.5 Hz (01_01 start)",
            False,
            lambda: arm_swings(r(cut(_src(a), 0.0, 6.0)), 0.8, 4.0, 1.5),
        ),
        Clip(
            "biped_one_leg",
            "biped",
            "0.8 s stands on the left leg, twice (standing, the leg pose of a real step)",
            False,
            lambda: one_leg_stand(
                one_leg_stand(still(7.0), 1.5, "left", 0.8, r(_src(b))), 4.0, "left", 0.8, r(_src(b))
            ),
        ),
        Clip(
            "cmu_spin",
            "cmu",
            "a full turn in 1.2 s (standing)",
            False,
            lambda: spin(still(6.0), 1.5, 1.0, 1.2),
        ),
        # held out: never used to tune
        Clip(
            "heldout_lr_01_01_mirror_fast",
            "lr",
            "01_01 mirrored at 1.5x",
            True,
            lambda: r(mirror(_src(a)), 1.5),
        ),
        Clip(
            "heldout_biped_131_01_fast_kinect",
            "biped",
            "131_01 at 2x with jitter",
            True,
            lambda: noise(r(_src(b), 2.0), 1.0, seed=7),
        ),
        Clip(
            "heldout_mixamo_kicks_left",
            "mixamo",
            "left kicks and punches (mirrored standing)",
            True,
            lambda: punches(kicks(mirror(still(7.0), 0), 1.0, "left", 2, 2.0), 1.5, 5, 1.0),
        ),
    ]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=OUT)
    parser.add_argument("--only", nargs="*", help="build only these clips")
    args = parser.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    index = []
    for clip in clips():
        if args.only and clip.name not in args.only:
            continue
        bvh = as_rig(clip.build(), clip.rig)
        path = args.out / f"{clip.name}.bvh"
        write_bvh(bvh, path)
        index.append({"name": clip.name, "file": path.name, "rig": clip.rig, "what": clip.what,
                      "held_out": clip.held_out, "frames": bvh.n_frames,
                      "duration_s": round(bvh.n_frames * bvh.frame_time, 3)})  # fmt: skip
        print(f"{path.name}: {bvh.n_frames} frames, {clip.rig}")
    if not args.only:
        (args.out / "corpus.json").write_text(json.dumps({"clips": index}, indent=1) + "\n", encoding="utf-8")


if __name__ == "__main__":
    main()
