"""Human skeleton -> NAO end-effector targets (seed section 3.4.2, eq. 3.4-3.5) and support state.

Per chain the human segment directions are rescaled to the robot's segment lengths and summed
from the robot chain's base (eq. 3.4: ``a_{i+1} = (h_{i+1} - h_i) |r_{i+1} - r_i| / |h_{i+1} - h_i|``;
eq. 3.5: ``r_n = sum a_j``), in the robot torso frame (x forward, y left, z up) after removing
the human torso's orientation: per frame a torso frame is built with z along mid-hip -> neck,
y along (left_hip - right_hip) + (left_shoulder - right_shoulder) made orthogonal to z, x = y x z.

Robot segments come from :func:`naoteleop.kinematics.joint_frames` at q = 0 (never restated):

* arms: base = the shoulder (0, +-0.098, 0.100); upper arm = shoulder -> ElbowYaw frame origin
  (0.105 forward, 0.015 lateral: 0.10607 m); forearm = elbow -> gripper (0.1144 m; hand
  included). Human: shoulder -> elbow -> hand. The target is the gripper.
* legs: base = the hip (0, +-0.050, -0.085); thigh 0.100 and tibia 0.1029 (hip -> knee -> ankle);
  the target is the *sole*: the rescaled ankle plus the foot height 0.04511 m straight down in the
  torso frame. Human: hip -> knee -> ankle (OpenNI's "foot").

So every target lies within ``reach = sum of the chain's segment lengths`` of its base.

Support (seed 3.4.6, figure 3.10): ``"double"``, ``"left"`` (the person stands on the LEFT
foot, the right one is lifted) or ``"right"``, from the height difference of the ankles in
the world frame relative to the person's leg length, with hysteresis (lift above ``raise_ratio``
= 5 % of the leg length, put down below ``release_ratio`` = 2.5 %), a condition that must hold for
``confirm_samples`` = 4 consecutive samples and at least ``confirm_time`` = 0.05 s (so a 1-3 frame
glitch of one foot, as Kinect trackers give, switches nothing, while a lifted foot is caught
within max(0.05 s, 3 frame periods): 0.1 s at 30 Hz), and a minimum dwell time ``min_dwell`` =
0.1 s in each state; a switch from one foot to the other always passes through ``"double"``.

``foot_offset`` (N, 3): the swing foot's sole target minus the support foot's, in the torso frame at
robot scale; in double support the left minus the right. It is what the balance layer needs to
place the lifted foot relative to the standing one.

Tracking loss (:class:`naoteleop.filters.JointGuard`): missing/NaN joints and impossible jumps
hold the last good value and flag the frame; nothing NaN is ever emitted. Jitter: a One-Euro
filter on the four targets (``filter=`` parameters, ``None`` to switch it off).

``mirror=True`` (mirror mode instead of imitation): the robot's left chains follow the person's
right limbs, reflected in y, so the robot moves like the person's mirror image.

The batch :func:`retarget` and the streaming :class:`Retargeter` give the same results; the batch
path vectorises everything but the sequential filter, guard (only when needed) and support
state machine.

This module is over 500 lines (issue 13's rule) because both paths share the geometry, support and
reach helpers beside them, and keeping them in one place keeps the two paths' results equal (a test
checks it); the next split is the support detection (:class:`SupportDetector`,
:func:`foot_offsets`) into a module of its own.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from functools import cache
from typing import Any

import numpy as np

from naoteleop import kinematics, nao
from naoteleop.errors import InvalidInputError, UnknownNameError
from naoteleop.filters import Flag, JointGuard, OneEuroFilter
from naoteleop.skeleton import OPENNI_JOINTS, FloatArray, Motion, SkeletonFrame, mirror_name

Support = nao.Support
SUPPORTS = nao.SUPPORTS

CHAINS: tuple[str, ...] = nao.CHAINS
HUMAN_CHAINS: dict[str, tuple[str, str, str]] = {
    "LArm": ("left_shoulder", "left_elbow", "left_hand"),
    "RArm": ("right_shoulder", "right_elbow", "right_hand"),
    "LLeg": ("left_hip", "left_knee", "left_foot"),
    "RLeg": ("right_hip", "right_knee", "right_foot"),
}
"""Human joints (base, middle, end) that drive each robot chain in imitation mode."""

TORSO_JOINTS: tuple[str, ...] = ("neck", "left_hip", "right_hip", "left_shoulder", "right_shoulder")

DEFAULT_FILTER: dict[str, float] = {"min_cutoff": 1.5, "beta": 10.0, "d_cutoff": 1.0}
"""One-Euro parameters for targets in metres at robot scale (hands move up to ~1 m/s there)."""


@dataclass(frozen=True)
class RobotSegments:
    """A robot chain's retargeting geometry in the torso frame at q = 0.

    Attributes:
        base: (3,) chain base (shoulder or hip joint) [m].
        lengths: (2,) first and second segment lengths [m].
        tip: (3,) fixed offset added after the second segment (sole below the ankle; 0 for arms).
        reach: lengths.sum() + |tip| [m].
    """

    base: FloatArray
    lengths: FloatArray
    tip: FloatArray
    reach: float


@cache
def robot_segments(chain: str) -> RobotSegments:
    """The :class:`RobotSegments` of ``"LArm"``, ``"RArm"``, ``"LLeg"`` or ``"RLeg"``."""
    model = nao.chain(chain)
    frames = kinematics.joint_frames(chain, np.zeros(model.dof))
    origins = frames[:, :3, 3]
    if chain.endswith("Arm"):
        base, middle, end = origins[0], origins[2], origins[-1]
        tip = np.zeros(3)
    elif chain.endswith("Leg"):
        base, middle, end = origins[0], origins[3], origins[4]
        tip = origins[-1] - origins[4]
    else:
        raise InvalidInputError(f"retargeting has no chain {chain!r}; chains: {', '.join(CHAINS)}")
    lengths = np.array([np.linalg.norm(middle - base), np.linalg.norm(end - middle)])
    return RobotSegments(base.copy(), lengths, tip, float(lengths.sum() + np.linalg.norm(tip)))


def rest_target(chain: str) -> FloatArray:
    """(3,) target of a chain hanging straight down (used when a chain never had data)."""
    seg = robot_segments(chain)
    return np.asarray(seg.base + np.array([0.0, 0.0, -seg.lengths.sum()]) + seg.tip, dtype=float)


# --- Geometry (vectorised over frames) ---------------------------------------------------------


def _normalize(v: FloatArray) -> tuple[FloatArray, np.ndarray]:
    n = np.linalg.norm(v, axis=-1, keepdims=True)
    ok = n[..., 0] > 1e-9
    return np.where(ok[..., None], v / np.where(n > 1e-9, n, 1.0), 0.0), ok


def torso_rotation(
    neck: FloatArray, lhip: FloatArray, rhip: FloatArray, lsh: FloatArray, rsh: FloatArray
) -> tuple[FloatArray, np.ndarray]:
    """(N, 3, 3) ``R_world_from_torso`` (columns: the human torso's x, y, z in the world) and (N,)
    flags of frames where it is defined. Inputs are (N, 3) world positions."""
    z, ok_z = _normalize(neck - 0.5 * (lhip + rhip))
    y0 = (lhip - rhip) + (lsh - rsh)
    y, ok_y = _normalize(y0 - np.sum(y0 * z, axis=-1, keepdims=True) * z)
    x = np.cross(y, z)
    return np.stack([x, y, z], axis=-1), ok_z & ok_y


ARM_FRAMES: tuple[str, ...] = ("heading", "torso")
"""The frames the arm targets can live in: ``"heading"`` (default): gravity-aligned, z up, x the
human torso's forward direction made horizontal (its heading); ``"torso"``: the human torso
frame itself (the seed's). A person bending forward with hanging arms keeps them hanging in the
heading frame; in the torso frame the arms rise with the bend (60 degrees forward: the robot,
standing upright, lifted its arms 60 degrees). The legs stay in the torso frame."""

HEADING_MIN_HORIZONTAL = 0.2
"""A torso whose forward axis is within asin(0.2) = 11.5 degrees of vertical (lying down) has no
heading: the arms then use the torso frame."""


def heading_rotation(R: FloatArray) -> FloatArray:
    """(..., 3, 3) ``R_world_from_heading`` of (..., 3, 3) ``R_world_from_torso`` (see
    :data:`ARM_FRAMES`; the torso frame itself where its forward axis is near vertical)."""
    x = np.array(R[..., :, 0], dtype=float)
    x[..., 2] = 0.0
    n = np.linalg.norm(x, axis=-1, keepdims=True)
    ok = n[..., 0] > HEADING_MIN_HORIZONTAL
    x = x / np.where(n > 0.0, n, 1.0)
    z = np.broadcast_to(np.array([0.0, 0.0, 1.0]), x.shape)
    y = np.cross(z, x)
    heading = np.stack([x, y, z], axis=-1)
    return np.where(ok[..., None, None], heading, R)


def _fill_forward(values: FloatArray, ok: np.ndarray, default: FloatArray) -> FloatArray:
    """(N, ...) values where not ok replaced by the last ok value (``default`` before any)."""
    if ok.all():
        return values
    n = values.shape[0]
    idx = np.where(ok, np.arange(n), -1)
    np.maximum.accumulate(idx, out=idx)
    out = values[np.clip(idx, 0, None)].copy()
    out[idx < 0] = default
    return out


# --- Support -----------------------------------------------------------------------------------


@dataclass
class SupportDetector:
    """Support state machine (see the module docstring); explicit state, one sample at a time.

    Args:
        leg_length: the person's hip -> knee -> ankle length [m].
        raise_ratio / release_ratio: lift / put-down thresholds as fractions of ``leg_length``.
        confirm_time: how long a switch condition must hold [s].
        confirm_samples: in how many consecutive samples it must hold (a glitch of fewer frames
            is ignored whatever the frame rate).
        min_dwell: minimum time in a state before leaving it [s].
    """

    leg_length: float
    raise_ratio: float = 0.05
    release_ratio: float = 0.025
    confirm_time: float = 0.05
    min_dwell: float = 0.1
    confirm_samples: int = 4
    state: str = "double"
    since: float = -np.inf
    pending_since: float | None = None
    pending_count: int = 0
    pending_target: str | None = None

    def __post_init__(self) -> None:
        if not (np.isfinite(self.leg_length) and self.leg_length > 0):
            raise InvalidInputError(f"SupportDetector: leg_length must be > 0, got {self.leg_length}")
        if not 0 < self.release_ratio < self.raise_ratio:
            raise InvalidInputError("SupportDetector: need 0 < release_ratio < raise_ratio")
        if self.confirm_samples < 1:
            raise InvalidInputError(
                f"SupportDetector: confirm_samples must be >= 1, got {self.confirm_samples}"
            )

    def update(self, t: float, dz: float, ok: bool = True) -> str:
        """New state after a sample at ``t`` of ``dz`` = left ankle height - right ankle height [m]."""
        if self.since == -np.inf:
            self.since = t
        if not ok or not np.isfinite(dz):
            self.pending_since, self.pending_count = None, 0
            return self.state
        up = self.raise_ratio * self.leg_length
        down = self.release_ratio * self.leg_length
        if self.state == "double":
            target = "right" if dz > up else "left" if dz < -up else None
        elif self.state == "right":  # standing on the right foot, left foot lifted (dz > 0)
            target = "double" if dz < down else None
        else:
            target = "double" if -dz < down else None
        if target is None:
            self.pending_since, self.pending_count = None, 0
            return self.state
        if self.pending_since is None or target != self.pending_target:
            self.pending_since, self.pending_count, self.pending_target = t, 0, target
        self.pending_count += 1
        held = (
            t - self.pending_since + 1e-9 >= self.confirm_time and self.pending_count >= self.confirm_samples
        )
        if held and t - self.since + 1e-9 >= self.min_dwell:
            self.state = target
            self.since = t
            self.pending_since, self.pending_count = None, 0
        return self.state


SUPPORT_OPTIONS: tuple[str, ...] = (
    "raise_ratio",
    "release_ratio",
    "confirm_time",
    "min_dwell",
    "confirm_samples",
)
LEG_LENGTH_RANGE_M = (0.3, 1.5)
"""Hip -> knee -> ankle lengths a person can have [m]; a frame measuring outside (a tracker's
outlier, an overflowing coordinate) does not set the support thresholds."""


def _detector(leg_length: float, options: Mapping[str, float] | None) -> SupportDetector:
    opts = dict(options or {})
    unknown = [k for k in opts if k not in SUPPORT_OPTIONS]
    if unknown:
        raise UnknownNameError("support option", unknown[0], SUPPORT_OPTIONS)
    return SupportDetector(
        leg_length,
        raise_ratio=float(opts.get("raise_ratio", 0.05)),
        release_ratio=float(opts.get("release_ratio", 0.025)),
        confirm_time=float(opts.get("confirm_time", 0.05)),
        min_dwell=float(opts.get("min_dwell", 0.1)),
        confirm_samples=int(opts.get("confirm_samples", 4)),
    )


def _support_series(
    times: FloatArray, dz: FloatArray, ok: np.ndarray, detector: SupportDetector
) -> np.ndarray:
    t_list, dz_list, ok_list = times.tolist(), dz.tolist(), ok.tolist()
    return np.array(
        [detector.update(t, d, o) for t, d, o in zip(t_list, dz_list, ok_list, strict=True)], dtype="<U6"
    )


def foot_offsets(points: Mapping[str, FloatArray], support: np.ndarray) -> FloatArray:
    """(N, 3) swing-foot sole target minus support-foot target (left minus right in double support)."""
    left_minus_right = points["LLeg"] - points["RLeg"]
    return np.where((support == "left")[:, None], -left_minus_right, left_minus_right)


# --- Results -----------------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class Targets:
    """Retargeted end-effector targets of a clip.

    Attributes:
        times: (N,) [s].
        points: chain -> (N, 3) target in the robot torso frame [m] (grippers for arms, soles
            for legs), always finite and within the chain's reach of its base.
        support: (N,) ``"double"``, ``"left"`` (standing on the left foot) or ``"right"``.
        valid: (N,) True where the frame was fully good (flags == 0).
        flags: (N,) :class:`naoteleop.filters.Flag` bits of each frame.
        foot_offset: (N, 3) swing sole minus support sole (left minus right in double support) [m].
        human_leg_length: the person's leg length used for support detection [m].
        options: the options used.
    """

    times: FloatArray
    points: dict[str, FloatArray]
    support: np.ndarray
    valid: np.ndarray
    flags: np.ndarray
    foot_offset: FloatArray
    human_leg_length: float
    options: dict[str, object] = field(default_factory=dict)

    def __len__(self) -> int:
        return int(self.times.shape[0])

    def frame(self, i: int) -> TargetFrame:
        return TargetFrame(
            float(self.times[i]),
            {c: self.points[c][i].copy() for c in CHAINS},
            str(self.support[i]),
            bool(self.valid[i]),
            int(self.flags[i]),
            self.foot_offset[i].copy(),
        )

    def support_periods(self, state: str) -> list[tuple[float, float]]:
        """[(start, end)] times of the maximal runs of ``state``."""
        on = self.support == state
        out = []
        i = 0
        n = len(self)
        while i < n:
            if on[i]:
                j = i
                while j + 1 < n and on[j + 1]:
                    j += 1
                out.append((float(self.times[i]), float(self.times[j])))
                i = j + 1
            else:
                i += 1
        return out


@dataclass(frozen=True)
class TargetFrame:
    """One frame of targets (the streaming output): time, chain -> (3,) point, support, valid,
    :class:`Flag` bits and the (3,) foot offset (see :class:`Targets`).

    ``chain_valid`` says per chain whether its target comes from joints tracked in this frame
    (with a good torso frame): a person whose head or legs are not seen can still move the
    robot's arms. A joint that the jump guard held back (too fast) counts as tracked, at its held
    value; a missing one does not. Empty means "as ``valid``" for every chain.
    """

    time: float
    points: dict[str, FloatArray]
    support: str
    valid: bool
    flags: int
    foot_offset: FloatArray
    chain_valid: dict[str, bool] = field(default_factory=dict)

    def is_chain_valid(self, chain: str) -> bool:
        return self.chain_valid.get(chain, self.valid)


# --- Shared configuration -----------------------------------------------------------------------


def _source_joints(mirror: bool) -> dict[str, tuple[str, str, str]]:
    if not mirror:
        return dict(HUMAN_CHAINS)
    return {c: tuple(mirror_name(n) for n in HUMAN_CHAINS[c]) for c in CHAINS}  # type: ignore[misc]


def _chain_targets(
    R: FloatArray, pos: Mapping[str, FloatArray], chain: str, joints: Sequence[str], mirror: bool
) -> tuple[FloatArray, FloatArray, FloatArray, np.ndarray]:
    """Rescaled target (N, 3), segment directions (N, 3) x 2 in the torso frame, ok flags (N,)."""
    seg = robot_segments(chain)
    a, b, c = (pos[j] for j in joints)
    u1, ok1 = _normalize(np.einsum("nji,nj->ni", R, b - a))
    u2, ok2 = _normalize(np.einsum("nji,nj->ni", R, c - b))
    if mirror:
        u1 = u1 * np.array([1.0, -1.0, 1.0])
        u2 = u2 * np.array([1.0, -1.0, 1.0])
    return u1, u2, seg.base + seg.tip, ok1 & ok2


# --- Streaming ---------------------------------------------------------------------------------


class Retargeter:
    """Streaming retargeting, one skeleton frame at a time, with explicit state.

    Args:
        mirror: mirror mode (see the module docstring).
        filter: One-Euro parameters (``min_cutoff``, ``beta``, ``d_cutoff``) for the targets, or
            None for no filtering.
        human_leg_length: the person's leg length [m]; default: measured on the first frame
            whose legs are tracked.
        max_speed, confirm_frames, reacquire_after: :class:`naoteleop.filters.JointGuard` options.
        support_options: :class:`SupportDetector` options (raise_ratio, release_ratio,
            confirm_time, min_dwell).
        arm_frame: the frame the arm targets live in (:data:`ARM_FRAMES`; default ``"heading"``).
    """

    def __init__(
        self,
        *,
        mirror: bool = False,
        filter: Mapping[str, float] | None = DEFAULT_FILTER,
        human_leg_length: float | None = None,
        max_speed: float | Mapping[str, float] | None = None,
        confirm_frames: int = 3,
        reacquire_after: float = 0.5,
        support_options: Mapping[str, float] | None = None,
        arm_frame: str = "heading",
    ) -> None:
        if arm_frame not in ARM_FRAMES:
            raise UnknownNameError("arm target frame", arm_frame, ARM_FRAMES)
        self.arm_frame = arm_frame
        self._options: dict[str, Any] = {
            "arm_frame": arm_frame,
            "mirror": mirror,
            "filter": filter,
            "human_leg_length": human_leg_length,
            "max_speed": max_speed,
            "confirm_frames": confirm_frames,
            "reacquire_after": reacquire_after,
            "support_options": support_options,
        }
        self.mirror = bool(mirror)
        self.filter_options = dict(filter) if filter is not None else None
        self.guard = JointGuard(OPENNI_JOINTS, max_speed, confirm_frames, reacquire_after)
        self.filter = OneEuroFilter(**self.filter_options) if self.filter_options is not None else None
        self.support_options = dict(support_options or {})
        self.detector: SupportDetector | None = None
        if human_leg_length is not None:
            self.detector = _detector(float(human_leg_length), self.support_options)
        self.sources = _source_joints(self.mirror)
        self.seen = np.zeros(len(OPENNI_JOINTS), dtype=bool)
        self.last_R = np.eye(3)
        self._index = {n: i for i, n in enumerate(OPENNI_JOINTS)}
        self._chain_idx = np.array([[self._index[j] for j in self.sources[c]] for c in CHAINS])
        self._torso_idx = np.array([self._index[j] for j in TORSO_JOINTS])
        self._leg_idx = np.array([self._index[j] for leg in ("LLeg", "RLeg") for j in HUMAN_CHAINS[leg]])
        self._lengths = np.array([robot_segments(c).lengths for c in CHAINS])
        self._offsets = np.array([robot_segments(c).base + robot_segments(c).tip for c in CHAINS])
        self._rest = np.array([rest_target(c) for c in CHAINS])
        self._last_dirs = np.tile([0.0, 0.0, -1.0], (4, 2, 1))  # (chain, segment, xyz) last good directions
        self._lf, self._rf = self._index["left_foot"], self._index["right_foot"]

    def reset(self) -> None:
        """Forget everything (a new person / a new clip); keeps the options given to the constructor."""
        self.__init__(**self._options)  # type: ignore[misc]

    def update(self, frame: SkeletonFrame) -> TargetFrame:
        """Targets and support for one skeleton frame (world frame, metres)."""
        t = float(frame.time)
        joints, valid = frame.joints, frame.valid
        rows: list[Any] = []
        ok_list: list[bool] = []
        for name in OPENNI_JOINTS:
            p = joints.get(name)
            if p is not None and valid.get(name, True):
                rows.append(p)
                ok_list.append(True)
            else:
                rows.append(_ZERO3)
                ok_list.append(False)
        try:
            raw = np.array(rows, dtype=float)
        except ValueError:  # ragged: fall back to row-by-row assignment (numpy broadcasting rules)
            raw = np.zeros((len(OPENNI_JOINTS), 3))
            for i, p in enumerate(rows):
                raw[i] = p
        if raw.shape != (len(OPENNI_JOINTS), 3):
            fixed = np.zeros((len(OPENNI_JOINTS), 3))
            for i, p in enumerate(rows):
                fixed[i] = p
            raw = fixed
        ok_in = np.array(ok_list)
        finite = np.isfinite(raw).all(axis=1)
        ok_in &= finite
        raw[~finite] = 0.0
        return self._step(t, raw, ok_in)

    def _step(self, t: float, raw: FloatArray, ok_in: np.ndarray) -> TargetFrame:
        pos_arr, accepted, flags = self.guard(t, raw, ok_in)
        self.seen |= accepted
        R = _torso_rotation_one(pos_arr[self._torso_idx].tolist())
        torso_ok = R is not None and bool(self.seen[self._torso_idx].all())
        if R is not None and torso_ok:
            self.last_R = R
        else:
            flags |= Flag.DEGENERATE
        # all four chains at once: (4, 2, 3) segment vectors in the torso frame (row vectors: v R)
        ends = pos_arr[self._chain_idx]
        local = (ends[:, 1:] - ends[:, :-1]) @ self.last_R
        if self.arm_frame == "heading":  # the arms (chains 0, 1) in the gravity-aligned heading frame
            local[:2] = (ends[:2, 1:] - ends[:2, :-1]) @ heading_rotation(self.last_R)
        if self.mirror:
            local = local * _MIRROR_Y
        with np.errstate(over="ignore", invalid="ignore"):  # an overflowing joint: inf, not ok below
            norms = np.sqrt(np.add.reduce(local * local, axis=-1))  # np.linalg.norm(local, axis=-1)
        chain_seen = self.seen[self._chain_idx].all(axis=1)
        ok = ((norms > 1e-9) & np.isfinite(norms)).all(axis=1)
        update = ok & chain_seen
        self._last_dirs[update] = local[update] / norms[update][..., None]
        all_seen = bool(chain_seen.all())
        if not (all_seen and ok.all()) and (~ok & chain_seen).any():
            flags |= Flag.DEGENERATE
        if not all_seen:
            flags |= Flag.NO_DATA
        points = self._offsets + np.einsum("kj,kjd->kd", self._lengths, self._last_dirs)
        if not all_seen:
            points[~chain_seen] = self._rest[~chain_seen]
        if self.filter is not None:
            points = self.filter(t, points)
        points = _clip_reach(points)
        lf, rf = self._lf, self._rf
        if self.detector is None and self.seen[self._leg_idx].all():
            legs = pos_arr[self._leg_idx].reshape(2, 3, 3)
            with np.errstate(all="ignore"):  # a coordinate near 1e200 overflows: not a person
                leg_length = 0.5 * float(np.linalg.norm(np.diff(legs, axis=1), axis=-1).sum())
            if LEG_LENGTH_RANGE_M[0] <= leg_length <= LEG_LENGTH_RANGE_M[1]:
                self.detector = _detector(leg_length, self.support_options)
        if self.detector is not None:
            dz = float(pos_arr[lf, 2] - pos_arr[rf, 2])
            support = self.detector.update(t, dz, bool(self.seen[lf] and self.seen[rf]))
            if self.mirror:
                support = {"left": "right", "right": "left"}.get(support, support)
        else:
            support = "double"
        pts = {c: points[k].copy() for k, c in enumerate(CHAINS)}
        left_minus_right = points[2] - points[3]
        offset = -left_minus_right if support == "left" else left_minus_right
        # a chain is tracked when all its joints are in this frame's input: a joint that the
        # guard held back for its speed is still tracked, at its held value (as in
        # :func:`retarget`); holding the whole chain's previous target instead froze the target
        # for that frame and then jumped it by two frames' motion
        fresh = ok_in[self._chain_idx].all(axis=1) & ok & chain_seen
        chain_valid = {c: bool(torso_ok and fresh[k]) for k, c in enumerate(CHAINS)}
        return TargetFrame(t, pts, support, flags == 0, int(flags), offset, chain_valid)


_ZERO3 = (0.0, 0.0, 0.0)
_MIRROR_Y = np.array([1.0, -1.0, 1.0])


def _torso_rotation_one(torso: Sequence[Sequence[float]]) -> FloatArray | None:
    """:func:`torso_rotation` of one frame on Python floats: (3, 3) ``R_world_from_torso`` from
    the (neck, left hip, right hip, left shoulder, right shoulder) positions, or None where it is
    not defined (the same formulas and thresholds, without numpy's per-call cost)."""
    (nx, ny, nz), (lhx, lhy, lhz), (rhx, rhy, rhz), (lsx, lsy, lsz), (rsx, rsy, rsz) = torso
    zx, zy, zz = nx - 0.5 * (lhx + rhx), ny - 0.5 * (lhy + rhy), nz - 0.5 * (lhz + rhz)
    n = math.sqrt(zx * zx + zy * zy + zz * zz)
    if not n > 1e-9:
        return None
    zx, zy, zz = zx / n, zy / n, zz / n
    ax, ay, az = (lhx - rhx) + (lsx - rsx), (lhy - rhy) + (lsy - rsy), (lhz - rhz) + (lsz - rsz)
    dot = ax * zx + ay * zy + az * zz
    yx, yy, yz = ax - dot * zx, ay - dot * zy, az - dot * zz
    n = math.sqrt(yx * yx + yy * yy + yz * yz)
    if not n > 1e-9:
        return None
    yx, yy, yz = yx / n, yy / n, yz / n
    xx, xy, xz = yy * zz - yz * zy, yz * zx - yx * zz, yx * zy - yy * zx
    return np.array([[xx, yx, zx], [xy, yy, zy], [xz, yz, zz]])


@cache
def _reach_tables() -> tuple[FloatArray, FloatArray]:
    """((4, 3) chain bases, (4, 1) reaches) in :data:`CHAINS` order, read-only."""
    bases = np.array([robot_segments(c).base for c in CHAINS])
    reach = np.array([robot_segments(c).reach for c in CHAINS])[:, None]
    bases.flags.writeable = False
    reach.flags.writeable = False
    return bases, reach


def _clip_reach(points: FloatArray) -> FloatArray:
    """(4, 3) or (N, 4, 3) points pulled back inside each chain's reach ball (a no-op up to rounding)."""
    bases, reach = _reach_tables()
    d = np.asarray(points, dtype=float) - bases
    n = np.sqrt(np.add.reduce(d * d, axis=-1, keepdims=True))  # np.linalg.norm(d, axis=-1, keepdims=True)
    if d.ndim == 2 and not (n > reach).any():  # one frame, all inside: the scale is 1 everywhere
        return np.asarray(bases + d, dtype=float)
    scale = np.where(n > reach, reach / np.where(n > 0, n, 1.0), 1.0)
    return np.asarray(bases + d * scale, dtype=float)


# --- Batch -------------------------------------------------------------------------------------


def retarget(
    motion: Motion,
    *,
    mirror: bool = False,
    filter: Mapping[str, float] | None = DEFAULT_FILTER,
    human_leg_length: float | None = None,
    max_speed: float | Mapping[str, float] | None = None,
    confirm_frames: int = 3,
    reacquire_after: float = 0.5,
    support_options: Mapping[str, float] | None = None,
    arm_frame: str = "heading",
) -> Targets:
    """Retarget a whole clip (same options and results as :class:`Retargeter`, except that the
    leg length defaults to the clip's :meth:`~naoteleop.skeleton.Motion.leg_length`)."""
    n = len(motion)
    times = np.asarray(motion.times, dtype=float)
    cols = [motion.index(j) for j in OPENNI_JOINTS]
    raw = np.asarray(motion.positions[:, cols], dtype=float)
    ok_in = np.asarray(motion.valid[:, cols], dtype=bool)
    leg = float(human_leg_length) if human_leg_length is not None else motion.leg_length()
    if not (np.isfinite(leg) and leg > 0):
        raise InvalidInputError(
            f"retarget({motion.source}): cannot measure the leg length; pass human_leg_length="
        )
    guard = JointGuard(OPENNI_JOINTS, max_speed, confirm_frames, reacquire_after)
    flags = np.zeros(n, dtype=np.int64)
    # Tracking-loss guard; clean runs are copied in one go (same result as frame by frame).
    pos_arr, accepted, guard_flags = guard.run(times, raw, ok_in)
    flags |= guard_flags
    seen = np.logical_or.accumulate(accepted, axis=0)
    idx = {name: i for i, name in enumerate(OPENNI_JOINTS)}
    pos = {name: pos_arr[:, i] for name, i in idx.items()}
    R, ok_R = torso_rotation(*(pos[j] for j in TORSO_JOINTS))
    ok_R &= np.all(seen[:, [idx[j] for j in TORSO_JOINTS]], axis=1)
    flags |= np.where(ok_R, 0, int(Flag.DEGENERATE))
    R = _fill_forward(R, ok_R, np.eye(3))
    if arm_frame not in ARM_FRAMES:
        raise UnknownNameError("arm target frame", arm_frame, ARM_FRAMES)
    R_arms = heading_rotation(R) if arm_frame == "heading" else R
    sources = _source_joints(mirror)
    points = np.empty((n, 4, 3))
    down = np.array([0.0, 0.0, -1.0])
    for k, chain in enumerate(CHAINS):
        joints = sources[chain]
        seg = robot_segments(chain)
        chain_seen = np.all(seen[:, [idx[j] for j in joints]], axis=1)
        u1, u2, offset, ok = _chain_targets(
            R_arms if chain in ("LArm", "RArm") else R, pos, chain, joints, mirror
        )
        ok &= chain_seen
        flags |= np.where(ok | ~chain_seen, 0, int(Flag.DEGENERATE))
        flags |= np.where(chain_seen, 0, int(Flag.NO_DATA))
        u1 = _fill_forward(u1, ok, down)
        u2 = _fill_forward(u2, ok, down)
        p = offset + seg.lengths[0] * u1 + seg.lengths[1] * u2
        points[:, k] = np.where(chain_seen[:, None], p, rest_target(chain))
    if filter is not None:
        points = OneEuroFilter(**filter).filter_series(times, points)
    points = _clip_reach(points)
    detector = _detector(leg, support_options)
    lf, rf = idx["left_foot"], idx["right_foot"]
    dz = pos_arr[:, lf, 2] - pos_arr[:, rf, 2]
    support = _support_series(times, dz, seen[:, lf] & seen[:, rf], detector)
    if mirror:
        support = np.where(support == "left", "right", np.where(support == "right", "left", support))
    pts = {c: np.ascontiguousarray(points[:, k]) for k, c in enumerate(CHAINS)}
    if not all(np.all(np.isfinite(v)) for v in pts.values()):  # cannot happen; never emit NaN
        raise InvalidInputError(f"retarget({motion.source}): non-finite targets")
    options: dict[str, object] = {
        "arm_frame": arm_frame,
        "mirror": mirror,
        "filter": None if filter is None else dict(filter),
        "max_speed": max_speed,
        "support_options": dict(support_options or {}),
    }
    return Targets(times.copy(), pts, support, flags == 0, flags, foot_offsets(pts, support), leg, options)
