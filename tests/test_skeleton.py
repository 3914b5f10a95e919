"""Motion / SkeletonFrame: validation, placeholders for invalid joints (never NaN), slicing,
body measures against a hand-built straight-standing body, heading normalisation."""

from __future__ import annotations

import numpy as np
import pytest

from naoteleop.errors import InvalidInputError, UnknownNameError
from naoteleop.skeleton import (
    MIRROR_JOINT,
    OPENNI_JOINTS,
    Motion,
    SkeletonFrame,
    face_forward,
    fill_invalid,
    mirror_name,
)


def _standing(n: int = 5) -> dict[str, np.ndarray]:
    """A person standing straight facing +x: hand-placed joints [m]."""
    p = {
        "head": (0.0, 0.0, 1.62),
        "neck": (0.0, 0.0, 1.45),
        "torso": (0.0, 0.0, 1.2),
        "left_shoulder": (0.0, 0.2, 1.42),
        "left_elbow": (0.0, 0.2, 1.1),
        "left_hand": (0.0, 0.2, 0.82),
        "right_shoulder": (0.0, -0.2, 1.42),
        "right_elbow": (0.0, -0.2, 1.1),
        "right_hand": (0.0, -0.2, 0.82),
        "left_hip": (0.0, 0.09, 0.9),
        "left_knee": (0.0, 0.09, 0.49),
        "left_foot": (0.0, 0.09, 0.07),
        "right_hip": (0.0, -0.09, 0.9),
        "right_knee": (0.0, -0.09, 0.49),
        "right_foot": (0.0, -0.09, 0.07),
    }
    return {k: np.tile(np.asarray(v, dtype=float), (n, 1)) for k, v in p.items()}


def test_openni_joint_set() -> None:
    assert len(OPENNI_JOINTS) == 15 and len(set(OPENNI_JOINTS)) == 15
    assert OPENNI_JOINTS[0] == "head" and OPENNI_JOINTS[-1] == "right_foot"
    assert all(MIRROR_JOINT[MIRROR_JOINT[n]] == n for n in OPENNI_JOINTS)
    assert mirror_name("left_hand") == "right_hand" and mirror_name("torso") == "torso"


def test_from_joints_and_access() -> None:
    m = Motion.from_joints(np.arange(5) / 30, _standing(), source="test")
    assert m.positions.shape == (5, 15, 3) and m.valid.all()
    assert m.fps == pytest.approx(30.0)
    np.testing.assert_allclose(m.joint("left_knee")[2], [0.0, 0.09, 0.49])
    f = m.frame(2)
    assert isinstance(f, SkeletonFrame) and f.time == pytest.approx(2 / 30) and f.is_valid("head")
    with pytest.raises(UnknownNameError, match="left_hip"):
        m.joint("left_ankle")
    sub = m[1:4]
    assert len(sub) == 3 and sub.times[0] == pytest.approx(1 / 30)
    assert len(m[::2]) == 3 and m[::2].fps == pytest.approx(15.0)
    with pytest.raises(ValueError, match="read-only"):
        m.positions[0, 0, 0] = 1.0
    # duration
    assert m.duration == pytest.approx(4 / 30)


def test_validation_errors() -> None:
    joints = _standing()
    with pytest.raises(InvalidInputError, match="missing OpenNI joints"):
        Motion.from_joints(np.arange(5), {k: v for k, v in joints.items() if k != "neck"})
    with pytest.raises(InvalidInputError, match="strictly increasing"):
        Motion.from_joints([0, 1, 1, 2, 3], joints)
    with pytest.raises(InvalidInputError, match="shape"):
        Motion(OPENNI_JOINTS, np.zeros((4, 15, 3)), np.arange(5), np.ones((5, 15), bool))


def test_invalid_and_nan_become_placeholders() -> None:
    joints = _standing(6)
    joints["left_hand"][2] = np.nan
    joints["left_hand"][3] = [5.0, 5.0, 5.0]
    valid = {"left_hand": np.array([True, True, True, False, True, True])}
    m = Motion.from_joints(np.arange(6) * 0.1, joints, valid)
    assert np.all(np.isfinite(m.positions))
    ok = m.joint_valid("left_hand")
    assert ok.tolist() == [True, True, False, False, True, True]
    np.testing.assert_allclose(m.joint("left_hand")[2:4], joints["left_hand"][[1, 1]])


def test_fill_invalid_leading_and_never_valid() -> None:
    pos = np.arange(4 * 2 * 3, dtype=float).reshape(4, 2, 3)
    valid = np.array([[False, False], [False, False], [True, False], [True, False]])
    out = fill_invalid(pos, valid)
    np.testing.assert_allclose(out[0, 0], pos[2, 0])  # first later valid value
    np.testing.assert_allclose(out[:, 1], 0.0)  # never valid


def test_standing_height_of_straight_body() -> None:
    m = Motion.from_joints(np.arange(5), _standing())
    assert m.leg_length() == pytest.approx(0.83)  # 0.41 + 0.42, placed by hand


# Drillis & Contini (1966): heights above the floor as fractions of stature H
_DC_HEIGHTS = {"ankle": 0.039, "knee": 0.285, "hip": 0.530, "shoulder": 0.818, "chin": 0.870, "top": 1.0}


def _anthropometric_body(stature: float, knee_bend: float) -> dict[str, np.ndarray]:
    """A person of known ``stature`` [m] built from Drillis & Contini's segment heights (head
    centre halfway between chin and the top of the head, OpenNI's neck between the shoulders),
    with both knees bent by ``knee_bend`` [rad] (thigh and shank keep their lengths)."""
    h = {k: f * stature for k, f in _DC_HEIGHTS.items()}
    shank, thigh = h["knee"] - h["ankle"], h["hip"] - h["knee"]
    a = knee_bend / 2  # the shank tilts forward by a, the thigh back by a
    knee = np.array([shank * np.sin(a), 0.0, h["ankle"] + shank * np.cos(a)])
    hip = knee + np.array([-thigh * np.sin(a), 0.0, thigh * np.cos(a)])
    up = hip - np.array([0.0, 0.0, h["hip"]])  # the upper body, straight, moves with the hips

    def at(y: float, z: float) -> tuple[float, float, float]:
        return (float(up[0]), y, float(up[2] + z))

    p = {}
    for side, y in (("left", 0.09), ("right", -0.09)):
        p[f"{side}_foot"] = (0.0, y, h["ankle"])
        p[f"{side}_knee"] = (float(knee[0]), y, float(knee[2]))
        p[f"{side}_hip"] = at(y, h["hip"])
        p[f"{side}_shoulder"] = at(2 * y, h["shoulder"])
        p[f"{side}_elbow"] = at(2 * y, h["shoulder"] - 0.3)
        p[f"{side}_hand"] = at(2 * y, h["shoulder"] - 0.55)
    p["neck"] = at(0.0, h["shoulder"])
    p["head"] = at(0.0, 0.5 * (h["chin"] + h["top"]))
    p["torso"] = at(0.0, 0.5 * (h["shoulder"] + h["hip"]))
    return {k: np.tile(np.asarray(v, dtype=float), (3, 1)) for k, v in p.items()}


@pytest.mark.parametrize("knee_bend", [0.0, 0.8])
@pytest.mark.parametrize("stature", [1.55, 1.80])
def test_standing_height_recovers_a_known_stature(stature: float, knee_bend: float) -> None:
    """The estimate is the stature the body was built for, standing or crouching."""
    m = Motion.from_joints(np.arange(3), _anthropometric_body(stature, knee_bend))
    assert m.standing_height() == pytest.approx(stature, rel=1e-12)


def test_face_forward_turns_person_to_x() -> None:
    joints = _standing(3)
    yaw = 2.0
    c, s = np.cos(yaw), np.sin(yaw)
    R = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])
    turned = {k: v @ R.T + np.array([3.0, -1.0, 0.0]) for k, v in joints.items()}
    m = Motion.from_joints(np.arange(3), turned)
    out = face_forward(m.positions, m.joint_names, 0)
    idx = m.joint_names.index
    np.testing.assert_allclose(out[:, idx("left_hand")], joints["left_hand"], atol=1e-12)
    np.testing.assert_allclose(out[:, idx("right_knee")], joints["right_knee"], atol=1e-12)
