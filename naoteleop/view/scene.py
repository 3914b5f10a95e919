"""What the view draws, as plain numpy: one :class:`Snapshot` of a tick in, one :class:`Scene` out.

No viser here (the extra is imported only by :mod:`naoteleop.view.drawing`), so the geometry is
tested without a browser.

World frame (x forward, y left, z up, the floor at z = 0):

* with a simulator the torso pose comes from it (``Snapshot.torso_pose``);
* otherwise the supporting sole (the left one in double support) lies flat on the floor where it
  stands in StandInit, and the torso is placed over it by FK: the kinematic robot cannot walk, so
  that is where it stands.

The NAO is drawn from :mod:`naoteleop.kinematics` frames: one capsule per link between successive
joint origins (rigid in the frame of the joint that moves it, so each capsule's pose is that
frame's pose), a box for the torso, a sphere for the head and a foot-sized box on each sole.
The person is drawn beside the robot: the skeleton rotated into the robot's torso frame by the
retargeter's torso rotation (and mirrored in mirror mode), at NAO's size.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from functools import cache

import numpy as np

from naoteleop import balance, kinematics, nao
from naoteleop.nao import FloatArray
from naoteleop.skeleton import OPENNI_JOINTS

JOINT_NAMES: tuple[str, ...] = nao.BODY_JOINTS
LINK_RADIUS_M: dict[str, float] = {"Head": 0.02, "LArm": 0.022, "RArm": 0.022, "LLeg": 0.03, "RLeg": 0.03}
TORSO_BOX: tuple[tuple[float, float, float], tuple[float, float, float]] = (
    (-0.01, 0.0, 0.02),  # centre in the torso frame [m]
    (0.045, 0.07, 0.085),  # half sizes [m]
)
HEAD_RADIUS_M = 0.055
FOOT_THICKNESS_M = 0.015
PERSON_OFFSET_Y_M = -0.5
"""The person's figure stands this far along the robot's y axis (on its right) [m]."""

BONES: tuple[tuple[str, str], ...] = (
    ("head", "neck"), ("neck", "torso"),
    ("neck", "left_shoulder"), ("left_shoulder", "left_elbow"), ("left_elbow", "left_hand"),
    ("neck", "right_shoulder"), ("right_shoulder", "right_elbow"), ("right_elbow", "right_hand"),
    ("torso", "left_hip"), ("left_hip", "left_knee"), ("left_knee", "left_foot"),
    ("torso", "right_hip"), ("right_hip", "right_knee"), ("right_knee", "right_foot"),
    ("left_hip", "right_hip"),
)  # fmt: skip
"""The person's bones, OpenNI joint pairs."""

_LIMBS: tuple[tuple[str, str], ...] = (
    ("left_shoulder", "left_elbow"), ("left_elbow", "left_hand"),
    ("right_shoulder", "right_elbow"), ("right_elbow", "right_hand"),
    ("left_hip", "left_knee"), ("left_knee", "left_foot"),
    ("right_hip", "right_knee"), ("right_knee", "right_foot"),
)  # fmt: skip


@dataclass(frozen=True)
class Snapshot:
    """What the view needs of one tick, copied on the control thread (nothing here is shared).

    Attributes:
        t: run time [s].
        angles: (J,) measured joint angles in :data:`JOINT_NAMES` order [rad].
        mode: the controller's mode, "track" | "hold" | "ease" | "ready".
        support: "double" | "left" | "right".
        targets: {chain: (3,)} this tick's goals (the reachable ones for the arms), torso frame [m].
        raw_targets: {chain: (3,)} the arms' retargeted targets before the reach projection [m].
        com_xy: (2,) CoM ground projection in the support's ground frame [m] (see RunLog.com_xy).
        polygon: (k, 2) support polygon in that frame [m].
        margin_m: signed margin of ``com_xy`` to ``polygon`` [m] (positive inside).
        tick_us: the tick's compute time [us].
        interventions: joint samples the safety layer changed so far in the run.
        skeleton: (15, 3) the person's joints in :data:`OPENNI_JOINTS` order, world [m]; NaN where
            not tracked; None without a person.
        person_rotation: (3, 3) the retargeter's torso rotation (world from person torso).
        mirror: mirror mode (the figure is the person's mirror image).
        torso_pose: (4, 4) world from torso from a simulator, or None (placed on the soles).
        geom_poses: (G, 3, 4) world poses [R | p] of a simulator's geoms, or None.
    """

    t: float
    angles: FloatArray
    mode: str
    support: str
    targets: dict[str, FloatArray] = field(default_factory=dict)
    raw_targets: dict[str, FloatArray] = field(default_factory=dict)
    com_xy: FloatArray = field(default_factory=lambda: np.full(2, np.nan))
    polygon: FloatArray = field(default_factory=lambda: np.zeros((0, 2)))
    margin_m: float = math.nan
    tick_us: float = math.nan
    interventions: int = 0
    skeleton: FloatArray | None = None
    person_rotation: FloatArray | None = None
    mirror: bool = False
    torso_pose: FloatArray | None = None
    geom_poses: FloatArray | None = None


@dataclass(frozen=True)
class LinkShape:
    """A capsule of the NAO, rigid in one kinematic frame.

    Attributes:
        name: ``"<chain>/<i>"``; ``i`` indexes :func:`naoteleop.kinematics.joint_frames`.
        chain, frame: the chain and the index of the frame that carries the capsule.
        end: (3,) the capsule runs from that frame's origin to ``end``, in that frame [m].
        radius: [m].
    """

    name: str
    chain: str
    frame: int
    end: FloatArray
    radius: float

    @property
    def length(self) -> float:
        return float(np.linalg.norm(self.end))


@cache
def link_shapes() -> tuple[LinkShape, ...]:
    """The NAO's capsules: for each chain, one between each pair of successive distinct origins of
    its joint frames and effector (the next origin is fixed in the frame before it: MDH)."""
    shapes = []
    for chain in nao.ALL_CHAINS:
        frames = kinematics.joint_frames(chain, np.zeros(nao.chain(chain).dof))
        for i in range(len(frames) - 1):
            end_in_frame = np.linalg.solve(frames[i], np.append(frames[i + 1][:3, 3], 1.0))[:3]
            if np.linalg.norm(end_in_frame) > 1e-6:
                shapes.append(LinkShape(f"{chain}/{i}", chain, i, end_in_frame, LINK_RADIUS_M[chain]))
    return tuple(shapes)


@cache
def _nominal_soles() -> dict[str, FloatArray]:
    """{"left", "right": (3,) world position of each sole in StandInit, torso upright over the
    soles' midpoint} [m]: where the kinematic robot stands."""
    angles = nao.STAND_INIT
    out = {}
    poses = {side: _sole_in_torso(side, angles) for side in ("left", "right")}
    mid = (poses["left"][:3, 3] + poses["right"][:3, 3]) / 2
    for side, T in poses.items():
        p = T[:3, 3] - mid
        out[side] = np.array([p[0], p[1], 0.0])
    return out


def _sole_in_torso(side: str, angles: Mapping[str, float]) -> FloatArray:
    chain = "LLeg" if side == "left" else "RLeg"
    return kinematics.fk_matrix(chain, [float(angles[n]) for n in nao.joint_names(chain)])


def _yaw_only(R: FloatArray) -> FloatArray:
    yaw = math.atan2(R[1, 0], R[0, 0])
    c, s = math.cos(yaw), math.sin(yaw)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def torso_in_world(angles: Mapping[str, float], support: str) -> FloatArray:
    """(4, 4) world from torso with the supporting sole (the left one in double support) flat on
    the floor at its StandInit place (see the module docstring)."""
    side = "right" if support == "right" else "left"
    T_sole = _sole_in_torso(side, angles)
    # the sole flat: world from torso = (torso from sole)^T without its heading
    R = balance.rotation_from_tilt(*balance.tilt_from_rotation(T_sole[:3, :3].T))
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = _nominal_soles()[side] - R @ T_sole[:3, 3]
    return T


@dataclass
class Scene:
    """Everything drawn for one snapshot, in the world frame [m].

    Attributes:
        t, mode, support, margin_m, tick_us, interventions: copied from the snapshot.
        torso: (4, 4) world from torso.
        links: {LinkShape.name: (4, 4)} pose of the frame that carries each capsule.
        head: (3,) centre of the head sphere.
        feet: {"left", "right": (4, 4)} sole poses.
        targets, raw_targets: {chain: (3,)} the goals and the arms' unprojected targets.
        reached: {chain: (3,)} the effectors at the measured angles.
        errors_m: {chain: |reached - target|} [m] (NaN without a target).
        person: (B, 2, 3) the person's bones beside the robot (B = 0 without a person).
        polygon: (k, 3) support polygon on the floor.
        com: (3,) CoM; com_ground: (3,) its ground projection (the balance's, on the floor).
        geom_poses: (G, 3, 4) simulator geoms, or None.
    """

    t: float
    mode: str
    support: str
    margin_m: float
    tick_us: float
    interventions: int
    torso: FloatArray
    links: dict[str, FloatArray]
    head: FloatArray
    feet: dict[str, FloatArray]
    targets: dict[str, FloatArray]
    raw_targets: dict[str, FloatArray]
    reached: dict[str, FloatArray]
    errors_m: dict[str, float]
    person: FloatArray
    polygon: FloatArray
    com: FloatArray
    com_ground: FloatArray
    geom_poses: FloatArray | None


def _apply(T: FloatArray, p: FloatArray) -> FloatArray:
    return np.asarray(T[:3, :3] @ p + T[:3, 3])


def build_scene(snap: Snapshot) -> Scene:
    """The world-frame drawing of ``snap`` (pure; ``snap`` is not changed)."""
    angles = dict(zip(JOINT_NAMES, np.asarray(snap.angles, dtype=float).tolist(), strict=True))
    torso = (
        np.asarray(snap.torso_pose, dtype=float)
        if snap.torso_pose is not None
        else torso_in_world(angles, snap.support)
    )
    frames = {
        chain: torso @ kinematics.joint_frames(chain, [angles[n] for n in nao.joint_names(chain)])
        for chain in nao.ALL_CHAINS
    }
    links = {s.name: frames[s.chain][s.frame] for s in link_shapes()}
    head = _apply(frames["Head"][-1], np.array([0.0, 0.0, HEAD_RADIUS_M]))
    feet = {"left": frames["LLeg"][-1], "right": frames["RLeg"][-1]}
    reached = {chain: frames[chain][-1][:3, 3].copy() for chain in nao.CHAINS}
    targets = {c: _apply(torso, np.asarray(p, dtype=float)) for c, p in snap.targets.items()}
    raw = {c: _apply(torso, np.asarray(p, dtype=float)) for c, p in snap.raw_targets.items()}
    errors = {
        c: float(np.linalg.norm(reached[c] - targets[c])) if c in targets else math.nan for c in nao.CHAINS
    }
    # the balance's ground frame: origin at the supporting sole, axes the torso's heading
    side = "right" if snap.support == "right" else "left"
    origin = feet[side][:3, 3]
    R_ground = _yaw_only(torso[:3, :3])
    poly = np.asarray(snap.polygon, dtype=float).reshape(-1, 2)
    poly = poly[np.isfinite(poly).all(axis=1)]
    polygon = np.column_stack([poly, np.zeros(len(poly))]) @ R_ground.T + origin
    polygon[:, 2] = 0.0
    com = _apply(torso, kinematics.com(angles))
    com_xy = np.asarray(snap.com_xy, dtype=float)
    if com_xy.shape == (2,) and np.isfinite(com_xy).all():
        com_ground = R_ground @ np.array([com_xy[0], com_xy[1], 0.0]) + origin
    else:
        com_ground = com.copy()
    com_ground[2] = 0.0
    return Scene(
        t=float(snap.t),
        mode=snap.mode,
        support=snap.support,
        margin_m=float(snap.margin_m),
        tick_us=float(snap.tick_us),
        interventions=int(snap.interventions),
        torso=torso,
        links=links,
        head=head,
        feet=feet,
        targets=targets,
        raw_targets=raw,
        reached=reached,
        errors_m=errors,
        person=person_bones(snap, torso),
        polygon=polygon,
        com=com,
        com_ground=com_ground,
        geom_poses=None if snap.geom_poses is None else np.asarray(snap.geom_poses),
    )


def person_bones(snap: Snapshot, torso: FloatArray) -> FloatArray:
    """(B, 2, 3) the person's tracked bones in the world: rotated into the robot's torso frame by
    the retargeter's torso rotation, scaled by the ratio of NAO's limb lengths to the person's,
    hips at NAO's hip height, :data:`PERSON_OFFSET_Y_M` beside the robot."""
    if snap.skeleton is None or snap.person_rotation is None:
        return np.zeros((0, 2, 3))
    joints = np.asarray(snap.skeleton, dtype=float)
    index = {n: i for i, n in enumerate(OPENNI_JOINTS)}
    ok = np.isfinite(joints).all(axis=1)
    hips = [index["left_hip"], index["right_hip"]]
    if not ok[hips].all():
        return np.zeros((0, 2, 3))
    local = (joints - joints[hips].mean(axis=0)) @ np.asarray(snap.person_rotation, dtype=float)
    if snap.mirror:
        local = local * np.array([1.0, -1.0, 1.0])
    local = local * _person_scale(joints, ok, index)
    hip_height = np.array([0.0, PERSON_OFFSET_Y_M, -nao.HIP_OFFSET_Z])
    bones = [
        (local[index[a]] + hip_height, local[index[b]] + hip_height)
        for a, b in BONES
        if ok[index[a]] and ok[index[b]]
    ]
    if not bones:
        return np.zeros((0, 2, 3))
    arr = np.array(bones)
    return np.asarray(arr @ torso[:3, :3].T + torso[:3, 3])


def _person_scale(joints: FloatArray, ok: np.ndarray, index: Mapping[str, int]) -> float:
    """NAO's limb length over the person's (upper arm + forearm + thigh + shank, both sides)."""
    nao_limbs = 2 * (
        nao.UPPER_ARM_LENGTH + nao.LOWER_ARM_LENGTH + nao.HAND_OFFSET_X + nao.THIGH_LENGTH + nao.TIBIA_LENGTH
    )
    person = sum(
        float(np.linalg.norm(joints[index[a]] - joints[index[b]]))
        for a, b in _LIMBS
        if ok[index[a]] and ok[index[b]]
    )
    pairs = sum(1 for a, b in _LIMBS if ok[index[a]] and ok[index[b]])
    if person <= 1e-6 or pairs == 0:
        return 1.0
    return float(nao_limbs / len(_LIMBS) * pairs / person)
