"""MediaPipe Pose landmarks -> the canonical skeleton (pure numpy; MediaPipe is not imported here).

MediaPipe's *world* landmarks (33 per image, :data:`LANDMARKS` order) are metric 3-D points with
the origin between the hips, x toward the image's right, y down and z away from the camera. The
canonical world frame (:mod:`naoteleop.skeleton`) has z up and the person facing +x with their
left at +y. A person who faces the camera faces -z_mp, their left is on the image's right
(+x_mp; a camera image is not mirrored) and up is -y_mp, so::

    x = -z_mp,  y = x_mp,  z = -y_mp        (CANONICAL_FROM_MEDIAPIPE, a proper rotation)

A person standing sideways keeps their heading; retargeting removes the torso's orientation per
frame anyway. A mirrored image (a selfie preview, ``mirror_image=True``) has the person's left on
the image's left: then y = -x_mp, and MediaPipe's LEFT/RIGHT labels are swapped back.

OpenNI joints from landmarks (see :data:`OPENNI_FROM_LANDMARKS`): pelvis = mid-hips, neck =
mid-shoulders, torso = midway between them, head = mid-ears (the nose where an ear is not
visible), hands = wrists, feet = ankles (OpenNI's foot frame sits at the ankle), elbows, knees
and hips as they are. Every landmark also goes into the motion as ``mp_<name>`` (``mp_left_index``
...), so a recording keeps all 33.

Validity: a landmark counts when its ``visibility`` (and its ``presence``, where the model fills it
in; MediaPipe 0.10.21's ``solutions.pose`` leaves presence at 0) is at least ``min_visibility``.
A derived joint is valid when all the landmarks it is made of are. The hips are the exception:
MediaPipe's world frame is built on them, so while both shoulders are visible the hips (and with
them pelvis, torso and the torso frame) count as valid even when they are out of view (a person at
a desk); the legs still need their own knees and ankles. A frame without a person has no valid
joint: a tracking loss for the controller.
"""

from __future__ import annotations

import re
from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike

from naoteleop.errors import InvalidInputError
from naoteleop.skeleton import OPENNI_JOINTS, BoolArray, FloatArray, Motion, SkeletonFrame

LANDMARKS: tuple[str, ...] = (
    "nose",
    "left_eye_inner",
    "left_eye",
    "left_eye_outer",
    "right_eye_inner",
    "right_eye",
    "right_eye_outer",
    "left_ear",
    "right_ear",
    "mouth_left",
    "mouth_right",
    "left_shoulder",
    "right_shoulder",
    "left_elbow",
    "right_elbow",
    "left_wrist",
    "right_wrist",
    "left_pinky",
    "right_pinky",
    "left_index",
    "right_index",
    "left_thumb",
    "right_thumb",
    "left_hip",
    "right_hip",
    "left_knee",
    "right_knee",
    "left_ankle",
    "right_ankle",
    "left_heel",
    "right_heel",
    "left_foot_index",
    "right_foot_index",
)
"""MediaPipe Pose's 33 landmarks in its index order (``PoseLandmark`` names, lower case)."""

N_LANDMARKS = len(LANDMARKS)


def mirror_landmark(name: str) -> str:
    """The left/right partner of a landmark name (``mouth_left`` <-> ``mouth_right``, ...)."""
    return re.sub(r"left|right", lambda m: "right" if m.group(0) == "left" else "left", name)


LANDMARK_INDEX: dict[str, int] = {name: i for i, name in enumerate(LANDMARKS)}

CANONICAL_FROM_MEDIAPIPE: FloatArray = np.array([[0.0, 0.0, -1.0], [1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])
"""(3, 3) rotation, canonical = R @ mediapipe_world (see the module docstring)."""

OPENNI_FROM_LANDMARKS: dict[str, tuple[str, ...]] = {
    "head": ("left_ear", "right_ear"),
    "neck": ("left_shoulder", "right_shoulder"),
    "torso": ("left_shoulder", "right_shoulder", "left_hip", "right_hip"),
    "left_shoulder": ("left_shoulder",),
    "left_elbow": ("left_elbow",),
    "left_hand": ("left_wrist",),
    "right_shoulder": ("right_shoulder",),
    "right_elbow": ("right_elbow",),
    "right_hand": ("right_wrist",),
    "left_hip": ("left_hip",),
    "left_knee": ("left_knee",),
    "left_foot": ("left_ankle",),
    "right_hip": ("right_hip",),
    "right_knee": ("right_knee",),
    "right_foot": ("right_ankle",),
    "pelvis": ("left_hip", "right_hip"),
}
"""Each joint as the mean of these landmarks (the torso: the mean of mid-shoulders and mid-hips).
The head falls back to the nose where an ear is not visible."""

JOINT_NAMES: tuple[str, ...] = (*OPENNI_JOINTS, "pelvis", *(f"mp_{name}" for name in LANDMARKS))
"""The joints of a camera motion: OpenNI's 15, the pelvis, then the 33 raw landmarks."""

DEFAULT_MIN_VISIBILITY = 0.5
"""MediaPipe's own drawing threshold for a landmark that is in view."""

_SWAP = np.array([LANDMARK_INDEX[mirror_landmark(name)] for name in LANDMARKS])
_HIPS = np.array([LANDMARK_INDEX["left_hip"], LANDMARK_INDEX["right_hip"]])
_SHOULDERS = np.array([LANDMARK_INDEX["left_shoulder"], LANDMARK_INDEX["right_shoulder"]])
_NOSE = LANDMARK_INDEX["nose"]
_HEAD = JOINT_NAMES.index("head")


def _derived_table() -> tuple[FloatArray, FloatArray]:
    """((K, 33) averaging weights, (K, 33) membership) of the K = 16 derived joints."""
    weights = np.zeros((len(OPENNI_FROM_LANDMARKS), N_LANDMARKS))
    for k, (joint, parts) in enumerate(OPENNI_FROM_LANDMARKS.items()):
        if joint == "torso":  # midway between mid-shoulders and mid-hips
            weights[k, list(_SHOULDERS)] = 0.25
            weights[k, list(_HIPS)] = 0.25
        else:
            weights[k, [LANDMARK_INDEX[p] for p in parts]] = 1.0 / len(parts)
    return weights, (weights > 0).astype(float)


_WEIGHTS, _MEMBERS = _derived_table()


def landmarks_to_joints(
    world: ArrayLike,
    visibility: ArrayLike,
    presence: ArrayLike | None = None,
    *,
    min_visibility: float = DEFAULT_MIN_VISIBILITY,
    mirror_image: bool = False,
) -> tuple[FloatArray, BoolArray]:
    """Canonical joint positions and validity of N images.

    Args:
        world: (N, 33, 3) or (33, 3) MediaPipe world landmarks [m]; NaN rows for an image
            without a person.
        visibility: (N, 33) or (33,) in [0, 1].
        presence: same shape as ``visibility``, or None; ignored where it is all zero (not filled
            in by the model).
        min_visibility: a landmark counts when visibility (and presence) >= this.
        mirror_image: the images were mirrored horizontally (see the module docstring).

    Returns:
        ((N, J, 3) positions [m], (N, J) valid) in :data:`JOINT_NAMES` order ((J, 3), (J,) for
        one image). Positions are finite where valid.
    """
    w = np.array(world, dtype=float)
    single = w.ndim == 2
    if single:
        w = w[None]
    if w.ndim != 3 or w.shape[1:] != (N_LANDMARKS, 3):
        raise InvalidInputError(f"landmarks: world shape {np.shape(world)}, expected (N, 33, 3)")
    vis = np.array(visibility, dtype=float).reshape(w.shape[0], -1)
    if vis.shape != w.shape[:2]:
        raise InvalidInputError(f"landmarks: visibility shape {np.shape(visibility)}, expected {w.shape[:2]}")
    ok = np.nan_to_num(vis, nan=0.0) >= min_visibility
    if presence is not None:
        pres = np.nan_to_num(np.array(presence, dtype=float).reshape(vis.shape), nan=0.0)
        filled = np.any(pres > 0, axis=1, keepdims=True)
        ok &= ~filled | (pres >= min_visibility)
    ok &= np.all(np.isfinite(w), axis=-1)
    p = w @ CANONICAL_FROM_MEDIAPIPE.T
    if mirror_image:
        p[..., 1] *= -1.0
        p, ok = p[:, _SWAP], ok[:, _SWAP]
    # MediaPipe's world frame hangs on the hips: with both shoulders seen, they are trusted
    shoulders = ok[:, _SHOULDERS].all(axis=1) & np.all(np.isfinite(p[:, _HIPS]), axis=(1, 2))
    ok[:, _HIPS] |= shoulders[:, None]
    p_safe = np.where(ok[..., None], p, 0.0)
    derived = np.einsum("kl,nld->nkd", _WEIGHTS, p_safe)
    derived_ok = (~ok).astype(float) @ _MEMBERS.T == 0
    # head: the nose where an ear is missing
    nose_ok = ok[:, _NOSE] & ~derived_ok[:, _HEAD]
    derived[nose_ok, _HEAD] = p_safe[nose_ok, _NOSE]
    derived_ok[:, _HEAD] |= nose_ok
    positions = np.concatenate([derived, p_safe], axis=1)
    valid = np.concatenate([derived_ok, ok], axis=1)
    if single:
        return positions[0], valid[0]
    return positions, valid


def skeleton_frame(
    t: float,
    world: ArrayLike | None,
    visibility: ArrayLike | None,
    presence: ArrayLike | None = None,
    *,
    min_visibility: float = DEFAULT_MIN_VISIBILITY,
    mirror_image: bool = False,
) -> SkeletonFrame:
    """One image's :class:`SkeletonFrame` at time ``t`` [s]; ``world=None`` (no person) gives a
    frame without any valid joint."""
    if world is None or visibility is None:
        return SkeletonFrame(float(t), {}, dict.fromkeys(JOINT_NAMES, False))
    positions, valid = landmarks_to_joints(
        world, visibility, presence, min_visibility=min_visibility, mirror_image=mirror_image
    )
    joints = {name: positions[j] for j, name in enumerate(JOINT_NAMES) if valid[j]}
    return SkeletonFrame(float(t), joints, dict(zip(JOINT_NAMES, valid.tolist(), strict=True)))


def landmarks_to_motion(
    times: ArrayLike,
    world: ArrayLike,
    visibility: ArrayLike,
    presence: ArrayLike | None = None,
    *,
    min_visibility: float = DEFAULT_MIN_VISIBILITY,
    mirror_image: bool = False,
    fps: float = 0.0,
    source: str = "",
    meta: dict[str, object] | None = None,
) -> Motion:
    """A :class:`Motion` from N images' landmarks (arguments as :func:`landmarks_to_joints`;
    ``times`` (N,) [s] strictly increasing)."""
    positions, valid = landmarks_to_joints(
        world, visibility, presence, min_visibility=min_visibility, mirror_image=mirror_image
    )
    if positions.ndim == 2:
        positions, valid = positions[None], valid[None]
    notes: dict[str, object] = {
        "units": "m (MediaPipe world landmarks)",
        "frame": "x = -z_mp, y = x_mp, z = -y_mp" + (" (mirrored images)" if mirror_image else ""),
        "min_visibility": float(min_visibility),
        **(meta or {}),
    }
    return Motion(JOINT_NAMES, positions, np.asarray(times, dtype=float), valid, fps=fps, source=source,
                  meta=notes)  # fmt: skip


def detected_fraction(motion: Motion, joints: Sequence[str] = ("neck",)) -> float:
    """Fraction of the motion's frames in which all ``joints`` are valid."""
    cols = [motion.index(j) for j in joints]
    return float(np.mean(np.all(motion.valid[:, cols], axis=1))) if len(motion) else 0.0
