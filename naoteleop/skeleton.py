"""Human motion as 3-D joint positions: the :class:`Motion` clip and the streaming :class:`SkeletonFrame`.

Canonical world frame (every source converts to it at its edge): z up, metres, right-handed; a
person who faces +x has their left at +y, so the axes match NAO's torso frame (x forward, y left,
z up) when the person faces +x. Sources rotate the data about z so that the person faces +x in
the first frame (retargeting removes the torso orientation per frame anyway).

Joints: a motion always carries OpenNI's 15 joints (:data:`OPENNI_JOINTS`) and may carry more.
Their meaning follows openni_tracker: ``left_hand``/``right_hand`` are the wrist/palm, and
``left_foot``/``right_foot`` are the *ankles* (OpenNI's foot frame sits at the ankle);
``head`` is the head centre, ``neck`` the base of the neck between the shoulders, ``torso`` the
middle of the trunk. "left" is the person's own left.

Invariant: ``positions`` is always finite. Where ``valid`` is False the stored value is a
placeholder (the joint's last valid value, else its next valid value, else 0) and must not be
trusted.
"""

from __future__ import annotations

from collections.abc import Iterator, Mapping
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

from naoteleop.errors import InvalidInputError, UnknownNameError

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]

OPENNI_JOINTS: tuple[str, ...] = (
    "head",
    "neck",
    "torso",
    "left_shoulder",
    "left_elbow",
    "left_hand",
    "right_shoulder",
    "right_elbow",
    "right_hand",
    "left_hip",
    "left_knee",
    "left_foot",
    "right_hip",
    "right_knee",
    "right_foot",
)
"""The 15 joints of OpenNI / openni_tracker, in its order."""


# Drillis & Contini (1966) segment proportions of stature H used by :meth:`Motion.standing_height`:
# the ankle joint stands at 0.039 H, the hip joint at 0.52 H and the shoulder joint at 0.818 H, so
# the ankle -> knee -> hip -> shoulder-line distance of a person standing straight is 0.779 H.
# (The head is not used: rigs put its joint and End Site anywhere from the neck to the skull top.)
SHOULDER_TO_ANKLE_FRACTION = 0.818 - 0.039


def mirror_name(name: str) -> str:
    """The left/right partner of a joint name (``"left_x"`` <-> ``"right_x"``), else the name itself."""
    if name.startswith("left_"):
        return "right_" + name[5:]
    if name.startswith("right_"):
        return "left_" + name[6:]
    return name


MIRROR_JOINT: dict[str, str] = {name: mirror_name(name) for name in OPENNI_JOINTS}
"""Each OpenNI joint's mirror partner (``left_hand`` <-> ``right_hand``; centre joints map to themselves)."""


def fill_invalid(positions: FloatArray, valid: BoolArray) -> FloatArray:
    """(N, J, 3) copy of ``positions`` where invalid or non-finite entries hold the joint's last
    valid value (else its first later valid value, else 0). ``valid`` is (N, J)."""
    pos = np.array(positions, dtype=float, copy=True)
    ok = np.asarray(valid, dtype=bool) & np.all(np.isfinite(pos), axis=-1)
    n = pos.shape[0]
    if n == 0 or ok.all():
        return pos
    idx = np.where(ok, np.arange(n)[:, None], -1)
    np.maximum.accumulate(idx, axis=0, out=idx)  # last valid frame index so far (-1 = none yet)
    first_valid = np.where(ok.any(axis=0), ok.argmax(axis=0), -1)  # (J,)
    idx = np.where(idx < 0, first_valid[None, :], idx)
    joints = np.broadcast_to(np.arange(pos.shape[1])[None, :], idx.shape)
    filled = pos[np.clip(idx, 0, None), joints]
    filled[idx < 0] = 0.0
    return np.where(ok[..., None], pos, filled)


@dataclass(frozen=True)
class SkeletonFrame:
    """One skeleton sample for streaming.

    Attributes:
        time: [s].
        joints: joint name -> (3,) position in the canonical world frame [m]; a missing name or a
            non-finite value means the joint was not tracked in this frame.
        valid: joint name -> tracked flag; names absent here count as valid if present in ``joints``
            with finite values.
    """

    time: float
    joints: Mapping[str, FloatArray]
    valid: Mapping[str, bool] = field(default_factory=dict)

    def is_valid(self, name: str) -> bool:
        """True if ``name`` is present, finite and not flagged invalid."""
        p = self.joints.get(name)
        if p is None or not self.valid.get(name, True):
            return False
        return bool(np.all(np.isfinite(np.asarray(p, dtype=float))))


@dataclass(frozen=True, eq=False)
class Motion:
    """A clip of skeleton frames in the canonical world frame (z up, metres; see module docstring).

    Attributes:
        joint_names: (J,) names; always includes :data:`OPENNI_JOINTS`.
        positions: (N, J, 3) joint positions [m], always finite.
        times: (N,) strictly increasing sample times [s].
        valid: (N, J) True where the joint was tracked in that frame.
        fps: nominal frame rate [Hz] (from the source; else 1 / median time step).
        source: where the motion came from (file path, ``"synthetic:NAME"``, ...).
        meta: free-form notes of the source (units assumed, joint mapping, ...).

    Construction copies the arrays, replaces untrusted entries by placeholders (see
    :func:`fill_invalid`) and raises :class:`InvalidInputError` on wrong shapes or times.
    """

    joint_names: tuple[str, ...]
    positions: FloatArray
    times: FloatArray
    valid: BoolArray
    fps: float = 0.0
    source: str = ""
    meta: Mapping[str, object] = field(default_factory=dict)

    def __post_init__(self) -> None:
        names = tuple(str(n) for n in self.joint_names)
        if len(set(names)) != len(names):
            raise InvalidInputError(f"Motion({self.source}): duplicate joint names in {names}")
        missing = [n for n in OPENNI_JOINTS if n not in names]
        if missing:
            raise InvalidInputError(f"Motion({self.source}): missing OpenNI joints {missing}")
        pos = np.array(self.positions, dtype=float, copy=True)
        times = np.array(self.times, dtype=float, copy=True).reshape(-1)
        n = times.shape[0]
        if pos.shape != (n, len(names), 3):
            raise InvalidInputError(
                f"Motion({self.source}): positions shape {pos.shape}, expected ({n}, {len(names)}, 3)"
            )
        valid = np.array(self.valid, dtype=bool, copy=True)
        if valid.shape != (n, len(names)):
            raise InvalidInputError(
                f"Motion({self.source}): valid shape {valid.shape}, expected ({n}, {len(names)})"
            )
        if not np.all(np.isfinite(times)):
            raise InvalidInputError(f"Motion({self.source}): times not finite")
        if n > 1 and np.any(np.diff(times) <= 0):
            bad = int(np.argmax(np.diff(times) <= 0)) + 1
            raise InvalidInputError(f"Motion({self.source}): times not strictly increasing at frame {bad}")
        valid &= np.all(np.isfinite(pos), axis=-1)
        pos = fill_invalid(pos, valid)
        fps = float(self.fps)
        if not (np.isfinite(fps) and fps > 0):
            fps = float(1.0 / np.median(np.diff(times))) if n > 1 else 30.0
        pos.setflags(write=False)
        times.setflags(write=False)
        valid.setflags(write=False)
        object.__setattr__(self, "joint_names", names)
        object.__setattr__(self, "positions", pos)
        object.__setattr__(self, "times", times)
        object.__setattr__(self, "valid", valid)
        object.__setattr__(self, "fps", fps)
        object.__setattr__(self, "meta", dict(self.meta))

    # --- construction ---------------------------------------------------------------------------

    @classmethod
    def from_joints(
        cls,
        times: ArrayLike,
        joints: Mapping[str, ArrayLike],
        valid: Mapping[str, ArrayLike] | None = None,
        *,
        fps: float = 0.0,
        source: str = "",
        meta: Mapping[str, object] | None = None,
    ) -> Motion:
        """Build from a mapping joint name -> (N, 3) positions (OpenNI joints first, then the rest)."""
        names = [n for n in OPENNI_JOINTS if n in joints] + [n for n in joints if n not in OPENNI_JOINTS]
        t = np.asarray(times, dtype=float).reshape(-1)
        pos = np.stack([np.asarray(joints[n], dtype=float).reshape(-1, 3) for n in names], axis=1)
        if valid is None:
            ok = np.ones(pos.shape[:2], dtype=bool)
        else:
            ok = np.stack(
                [np.broadcast_to(np.asarray(valid.get(n, True), dtype=bool), t.shape) for n in names], axis=1
            )
        return cls(tuple(names), pos, t, ok, fps=fps, source=source, meta=dict(meta or {}))

    # --- access ---------------------------------------------------------------------------------

    def __len__(self) -> int:
        return int(self.times.shape[0])

    @property
    def n_frames(self) -> int:
        return len(self)

    @property
    def duration(self) -> float:
        """[s] last time minus first time."""
        return float(self.times[-1] - self.times[0]) if len(self) else 0.0

    def index(self, name: str) -> int:
        """Column of joint ``name``; raises :class:`UnknownNameError` listing the joints."""
        try:
            return self.joint_names.index(name)
        except ValueError:
            raise UnknownNameError("joint", name, self.joint_names) from None

    def joint(self, name: str) -> FloatArray:
        """(N, 3) copy of one joint's positions [m]."""
        return np.array(self.positions[:, self.index(name)])

    def joint_valid(self, name: str) -> BoolArray:
        """(N,) copy of one joint's validity."""
        return np.array(self.valid[:, self.index(name)])

    def frame(self, i: int) -> SkeletonFrame:
        """Frame ``i`` as a :class:`SkeletonFrame` (invalid joints are left out of ``joints``)."""
        n = len(self)
        if not -n <= i < n:
            raise InvalidInputError(f"Motion({self.source}): frame {i} out of range 0..{n - 1}")
        joints = {
            name: np.array(self.positions[i, j])
            for j, name in enumerate(self.joint_names)
            if self.valid[i, j]
        }
        valid = {name: bool(self.valid[i, j]) for j, name in enumerate(self.joint_names)}
        return SkeletonFrame(float(self.times[i]), joints, valid)

    def frames(self) -> Iterator[SkeletonFrame]:
        """Iterate over the frames as :class:`SkeletonFrame`."""
        for i in range(len(self)):
            yield self.frame(i)

    def __getitem__(self, key: slice) -> Motion:
        """A sub-clip (``motion[10:100]``, ``motion[::4]``)."""
        if not isinstance(key, slice):
            raise InvalidInputError("Motion[...] takes a slice; use Motion.frame(i) for one frame")
        times = self.times[key]
        if times.shape[0] == 0:
            raise InvalidInputError(f"Motion({self.source}): empty slice {key}")
        step = key.step or 1
        return Motion(
            self.joint_names,
            self.positions[key],
            times,
            self.valid[key],
            fps=self.fps / abs(step),
            source=self.source,
            meta=self.meta,
        )

    def replace(self, **changes: object) -> Motion:
        """A copy with some fields changed (arrays are copied and checked again)."""
        fields = {
            "joint_names": self.joint_names,
            "positions": self.positions,
            "times": self.times,
            "valid": self.valid,
            "fps": self.fps,
            "source": self.source,
            "meta": self.meta,
        }
        fields.update(changes)
        return Motion(**fields)  # type: ignore[arg-type]

    # --- body measures --------------------------------------------------------------------------

    def segment_length(self, a: str, b: str) -> float:
        """Median over frames where both are valid (and the distance finite) of the distance between
        joints ``a`` and ``b`` [m] (NaN-free: 0 if never both valid)."""
        ia, ib = self.index(a), self.index(b)
        with np.errstate(all="ignore"):  # an overflowing coordinate gives inf: left out below
            d = np.linalg.norm(self.positions[:, ia] - self.positions[:, ib], axis=-1)
        ok = self.valid[:, ia] & self.valid[:, ib] & np.isfinite(d)
        if not ok.any():
            return 0.0
        return float(np.median(d[ok]))

    def leg_length(self) -> float:
        """Mean over both legs of thigh + shank (hip -> knee -> ankle) [m]."""
        left = self.segment_length("left_hip", "left_knee") + self.segment_length("left_knee", "left_foot")
        right = self.segment_length("right_hip", "right_knee") + self.segment_length(
            "right_knee", "right_foot"
        )
        return 0.5 * (left + right)

    def standing_height(self) -> float:
        """Estimated stature [m] of the person, whatever their posture.

        From landmarks that every rig has (hips, knees, ankles, shoulders; not the head, whose
        joint and End Site rigs place anywhere from the neck to the skull top): the straight-
        standing ankle-to-shoulder-line distance is the sum of the median segment lengths
        ankle -> knee -> hip (mean of both legs) and mid-hip -> mid-shoulder; by Drillis &
        Contini's proportions it is 0.779 of the stature (ankle at 0.039 H, shoulder joints at
        0.818 H), so the result is that sum / 0.779. Non-finite or overflowing positions are
        left out; 0 if nothing is measurable.
        """

        def mid(a: str, b: str) -> tuple[FloatArray, BoolArray]:
            ia, ib = self.index(a), self.index(b)
            with np.errstate(all="ignore"):
                m = 0.5 * (self.positions[:, ia] + self.positions[:, ib])
            return m, self.valid[:, ia] & self.valid[:, ib]

        mid_hip, ok_hip = mid("left_hip", "right_hip")
        mid_shoulder, ok_shoulder = mid("left_shoulder", "right_shoulder")
        with np.errstate(all="ignore"):
            d = np.linalg.norm(mid_shoulder - mid_hip, axis=-1)
        ok = ok_hip & ok_shoulder & np.isfinite(d)
        trunk = float(np.median(d[ok])) if ok.any() else 0.0
        return (self.leg_length() + trunk) / SHOULDER_TO_ANKLE_FRACTION


def heading_rotation(motion_positions: FloatArray, names: tuple[str, ...], frame: int = 0) -> FloatArray:
    """(3, 3) rotation about z that turns the person of ``frame`` to face +x.

    The person's left is the horizontal part of (left_hip - right_hip) + (left_shoulder -
    right_shoulder); forward = left x up. Returns the identity if that is degenerate.
    """
    p = motion_positions[frame]
    idx = {n: i for i, n in enumerate(names)}
    left = p[idx["left_hip"]] - p[idx["right_hip"]] + p[idx["left_shoulder"]] - p[idx["right_shoulder"]]
    left = np.array([left[0], left[1], 0.0])
    norm = float(np.linalg.norm(left))
    if not np.isfinite(norm) or norm < 1e-9:
        return np.eye(3)
    left /= norm
    forward = np.cross(left, [0.0, 0.0, 1.0])
    # rows: the new x (forward), y (left), z axes expressed in the old frame
    return np.array([forward, left, [0.0, 0.0, 1.0]])


def face_forward(positions: FloatArray, names: tuple[str, ...], frame: int = 0) -> FloatArray:
    """(N, J, 3) positions turned about z (through the frame's mid-hip) so that the person faces
    +x in ``frame``, and shifted horizontally so that the frame's mid-hip is at x = y = 0."""
    R = heading_rotation(positions, names, frame)
    idx = {n: i for i, n in enumerate(names)}
    mid = 0.5 * (positions[frame, idx["left_hip"]] + positions[frame, idx["right_hip"]])
    origin = np.array([mid[0], mid[1], 0.0])
    return np.asarray((positions - origin) @ R.T, dtype=float)
