"""Retargeting: robot segments against the URDF/Aldebaran lengths, reach, invariance to the
person's pose in the room and size, mirror mode, support detection, tracking loss, and the
streaming form against the batch form."""

from __future__ import annotations

from itertools import pairwise
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from naoteleop.filters import Flag
from naoteleop.retarget import (
    CHAINS,
    Retargeter,
    SupportDetector,
    Targets,
    retarget,
    robot_segments,
)
from naoteleop.skeleton import OPENNI_JOINTS, Motion, mirror_name
from naoteleop.sources import SYNTHETIC_MOTIONS, load, synthetic

MOCAP = Path(__file__).resolve().parents[1] / "data" / "mocap"
CORPUS = Path(__file__).resolve().parent.parent / "data" / "corpus"
CLIPS = ("01_01.bvh", "131_01.bvh", "131_03.bvh")

# Independent reference: Aldebaran's published NAO H25 V5 lengths (DESIGN.md, URDF)
UPPER_ARM = np.hypot(0.105, 0.015)
FOREARM_L = np.hypot(0.05595 + 0.05775, 0.01231)
FOREARM_R = np.hypot(0.05595 + 0.05775, 0.01213)  # the URDF's r_gripper offset
BASES = {
    "LArm": (0.0, 0.098, 0.100),
    "RArm": (0.0, -0.098, 0.100),
    "LLeg": (0.0, 0.050, -0.085),
    "RLeg": (0.0, -0.050, -0.085),
}


def test_robot_segments_match_published_lengths() -> None:
    for chain in CHAINS:
        seg = robot_segments(chain)
        np.testing.assert_allclose(seg.base, BASES[chain], atol=1e-12)
    np.testing.assert_allclose(robot_segments("LArm").lengths, [UPPER_ARM, FOREARM_L], atol=1e-9)
    np.testing.assert_allclose(robot_segments("RArm").lengths, [UPPER_ARM, FOREARM_R], atol=1e-9)
    for leg in ("LLeg", "RLeg"):
        seg = robot_segments(leg)
        np.testing.assert_allclose(seg.lengths, [0.100, 0.1029], atol=1e-12)
        np.testing.assert_allclose(seg.tip, [0, 0, -0.04511], atol=1e-12)
        assert seg.reach == pytest.approx(0.100 + 0.1029 + 0.04511)


def _assert_reachable(T: Targets) -> None:
    for chain in CHAINS:
        seg = robot_segments(chain)
        p = T.points[chain]
        assert p.shape == (len(T), 3) and np.all(np.isfinite(p))
        assert np.all(np.linalg.norm(p - seg.base, axis=1) <= seg.reach + 1e-12), chain


def _assert_support_rules(T: Targets) -> None:
    s = T.support
    assert set(np.unique(s)) <= {"double", "left", "right"}
    changes = [(a, b) for a, b in pairwise(s) if a != b]
    assert ("left", "right") not in changes and ("right", "left") not in changes


@pytest.mark.parametrize("name", SYNTHETIC_MOTIONS)
def test_synthetic_targets_reachable_and_support(name: str) -> None:
    T = retarget(synthetic(name))
    _assert_reachable(T)
    _assert_support_rules(T)
    assert T.valid.all()
    right = [b - a for a, b in T.support_periods("right")]
    left = [b - a for a, b in T.support_periods("left")]
    if name == "left-leg-raise":
        assert max(right) >= 1.5 and not left
    elif name == "right-leg-raise":
        assert max(left) >= 1.5 and not right
    else:
        assert not right and not left


@pytest.mark.parametrize("clip", CLIPS)
def test_real_clips_targets_reachable(clip: str) -> None:
    if not MOCAP.is_dir():
        pytest.skip(f"shared mocap folder {MOCAP} is absent")
    T = retarget(load(MOCAP / clip))
    _assert_reachable(T)
    _assert_support_rules(T)
    assert T.valid.mean() > 0.99


def test_arm_raise_reaches_sideways_and_rests_down() -> None:
    m = synthetic("right-arm-raise")
    T = retarget(m, filter=None)
    seg_r, seg_l = robot_segments("RArm"), robot_segments("LArm")
    i = int(np.argmax(m.joint("right_hand")[:, 2]))
    np.testing.assert_allclose(
        T.points["RArm"][i], seg_r.base + np.array([0.0, -seg_r.reach, 0.0]), atol=1e-6
    )
    np.testing.assert_allclose(
        T.points["LArm"], np.tile(seg_l.base + np.array([0.0, 0.0, -seg_l.reach]), (len(T), 1)), atol=1e-9
    )
    # legs straight under the hips (slightly bent: the body model's knees are at 99 % extension)
    d = T.points["LLeg"] - robot_segments("LLeg").base
    assert np.all(d[:, 2] < -0.24) and np.all(np.abs(d[:, 1]) < 1e-9)


def _transform_motion(m: Motion, R: np.ndarray, shift: np.ndarray, scale: float = 1.0) -> Motion:
    return m.replace(positions=scale * (m.positions @ R.T) + shift)


@pytest.mark.parametrize("arm_frame", ["heading", "torso"])
def test_invariant_to_pose_in_room_and_body_size(arm_frame: str) -> None:
    """Turned, moved and scaled: the same targets. In the torso frame also leaning (the whole
    scene tilted); the heading frame keeps gravity, so there only turned about the vertical."""
    m = synthetic("both-arms")
    base = retarget(m, arm_frame=arm_frame)
    angles = [1.1, 0.4, -0.3] if arm_frame == "torso" else [1.1, 0.0, 0.0]  # turned (and leaning)
    R = Rotation.from_euler("zyx", angles).as_matrix()
    moved = retarget(
        _transform_motion(m, R, np.array([2.0, -1.0, 0.5]), 1.3),
        human_leg_length=1.3 * m.leg_length(),
        arm_frame=arm_frame,
    )
    for chain in CHAINS:
        np.testing.assert_allclose(moved.points[chain], base.points[chain], atol=1e-9)


def test_a_forward_bend_keeps_hanging_arms_hanging() -> None:
    """The corpus' forward bend (~60 deg trunk pitch, the left arm hanging; the right hand is
    raised in the clip's standing base): in the heading frame (the default) the left hand stays
    within 20 deg of straight below the shoulder through the bend; in the human torso frame it
    rises with the bend (past 45 deg)."""
    motion = load(CORPUS / "biped_forward_bend.bvh")
    for arm_frame, hanging in (("heading", True), ("torso", False)):
        d = retarget(motion, arm_frame=arm_frame).points["LArm"] - robot_segments("LArm").base
        from_down = np.degrees(np.arccos(-d[:, 2] / np.linalg.norm(d, axis=1)))
        assert (from_down.max() < 20.0) == hanging and (from_down.max() > 45.0) != hanging, arm_frame


def _mirror_motion(m: Motion) -> Motion:
    cols = [m.index(mirror_name(n)) for n in m.joint_names]
    return m.replace(positions=m.positions[:, cols] * np.array([1.0, -1.0, 1.0]), valid=m.valid[:, cols])


@pytest.mark.parametrize("name", ["right-arm-raise", "left-leg-raise"])
def test_mirror_mode_is_imitation_of_mirror_image(name: str) -> None:
    m = synthetic(name)
    a = retarget(m, mirror=True)
    b = retarget(_mirror_motion(m))
    for chain in CHAINS:
        np.testing.assert_allclose(a.points[chain], b.points[chain], atol=1e-12)
    np.testing.assert_array_equal(a.support, b.support)
    # the person raises their right arm: in mirror mode the robot raises its LEFT arm
    if name == "right-arm-raise":
        assert a.points["LArm"][:, 2].max() > 0.09 and a.points["RArm"][:, 2].max() < -0.1


def test_foot_offset_is_swing_minus_support() -> None:
    T = retarget(synthetic("left-leg-raise"))
    on_right = T.support == "right"
    np.testing.assert_allclose(T.foot_offset[on_right], (T.points["LLeg"] - T.points["RLeg"])[on_right])
    # the lifted foot is above the standing one (human 12 cm on a 0.84 m leg: ~3 cm on NAO's 0.2 m leg)
    assert np.all(T.foot_offset[on_right, 2] > 0.0) and T.foot_offset[on_right, 2].max() > 0.02
    T2 = retarget(synthetic("right-leg-raise"))
    on_left = T2.support == "left"
    np.testing.assert_allclose(T2.foot_offset[on_left], (T2.points["RLeg"] - T2.points["LLeg"])[on_left])


def test_support_detector_hysteresis_dwell_and_double_between() -> None:
    d = SupportDetector(
        leg_length=1.0, raise_ratio=0.05, release_ratio=0.025, confirm_time=0.1, min_dwell=0.2
    )
    t = np.arange(0, 3, 0.01)
    # hovering between the thresholds never lifts; a brief spike (< confirm_time) is ignored
    dz = np.full_like(t, 0.04)
    dz[50:55] = 0.2
    states = [d.update(float(a), float(b)) for a, b in zip(t, dz, strict=True)]
    assert set(states) == {"double"}
    # left foot up, then straight to right foot up: passes through double
    d = SupportDetector(leg_length=1.0)
    dz = np.where(t < 1.0, 0.1, -0.1)
    states = [d.update(float(a), float(b)) for a, b in zip(t, dz, strict=True)]
    seq = [s for i, s in enumerate(states) if i == 0 or s != states[i - 1]]
    assert seq == ["double", "right", "double", "left"]
    i_double = states.index("double", states.index("right"))
    i_left = states.index("left")
    assert t[i_left] - t[i_double] >= d.min_dwell - 1e-9  # dwell in double
    # between the thresholds after lifting: stays lifted (hysteresis)
    d = SupportDetector(leg_length=1.0)
    dz = np.where(t < 1.0, 0.1, 0.03)
    assert [d.update(float(a), float(b)) for a, b in zip(t, dz, strict=True)][-1] == "right"


@pytest.mark.parametrize("fps", [15.0, 30.0, 60.0, 120.0])
def test_support_detector_ignores_short_glitches_and_catches_lifts_fast(fps: float) -> None:
    """A 1-3 frame jump of one foot (a tracker's glitch) switches nothing at any frame rate; a
    real lift (the ankle rising at 0.5 m/s to 20 cm) is caught within max(0.05 s, 3 frame
    periods) of crossing the raise threshold (0.1 s at 30 Hz)."""
    t = np.arange(0, 4, 1 / fps)
    for frames in (1, 2, 3):
        d = SupportDetector(leg_length=0.8)
        dz = np.zeros_like(t)
        i = int(1.0 * fps)
        dz[i : i + frames] = -0.25  # the right ankle 25 cm above the left one for `frames` frames
        assert {d.update(float(a), float(b)) for a, b in zip(t, dz, strict=True)} == {"double"}, frames
    d = SupportDetector(leg_length=0.8)
    dz = -np.clip((t - 1.0) * 0.5, 0.0, 0.2)  # right foot rises from t = 1 s
    states = [d.update(float(a), float(b)) for a, b in zip(t, dz, strict=True)]
    crossing = t[np.argmax(-dz > 0.05 * 0.8)]
    caught = t[states.index("left")]
    assert 0.0 <= caught - crossing <= max(0.05, 3 / fps) + 1e-9


def _glitchy(name: str = "both-arms") -> Motion:
    m = synthetic(name, noise=0.003, seed=2)
    pos = np.array(m.positions)
    valid = np.array(m.valid)
    rh = m.index("right_hand")
    pos[40:50, rh] = np.nan  # tracking lost
    pos[80, m.index("left_hand")] += [0.8, 0.0, 0.3]  # a one-frame jump (~26 m/s)
    valid[100:104, m.index("left_foot")] = False
    return Motion(m.joint_names, pos, m.times, valid, fps=m.fps)


def test_tracking_loss_holds_and_flags() -> None:
    m = _glitchy()
    T = retarget(m, filter=None)
    _assert_reachable(T)
    assert np.all(T.flags[40:50] & Flag.MISSING) and not T.valid[40:50].any()
    # the same as retargeting a clip in which the lost hand / jumped hand / lost foot simply stay
    # at their last good positions
    pos = np.array(m.positions)
    pos[40:50, m.index("right_hand")] = pos[39, m.index("right_hand")]
    pos[80, m.index("left_hand")] = pos[79, m.index("left_hand")]
    pos[100:104, m.index("left_foot")] = pos[99, m.index("left_foot")]
    held = retarget(Motion(m.joint_names, pos, m.times, np.ones_like(m.valid), fps=m.fps), filter=None)
    for chain in CHAINS:
        np.testing.assert_allclose(T.points[chain], held.points[chain], atol=1e-12)
    assert T.flags[80] & Flag.JUMP and not T.valid[80]
    assert np.all(T.flags[100:104] & Flag.MISSING)
    good = np.ones(len(T), bool)
    good[[*range(40, 50), 80, *range(100, 104)]] = False
    assert T.valid[good].all()


def test_streaming_equals_batch() -> None:
    m = _glitchy("left-leg-raise")
    leg = m.leg_length()
    for mirror in (False, True):
        batch = retarget(m, mirror=mirror, human_leg_length=leg)
        r = Retargeter(mirror=mirror, human_leg_length=leg)
        frames = [r.update(f) for f in m.frames()]
        for chain in CHAINS:
            np.testing.assert_allclose(
                np.stack([f.points[chain] for f in frames]), batch.points[chain], atol=1e-12
            )
        assert [f.support for f in frames] == batch.support.tolist()
        assert [f.flags for f in frames] == batch.flags.tolist()
        np.testing.assert_allclose(np.stack([f.foot_offset for f in frames]), batch.foot_offset, atol=1e-12)


def test_a_joint_held_for_its_speed_leaves_its_chain_tracked_a_missing_one_does_not() -> None:
    m = _glitchy()
    r = Retargeter(filter=None)
    frames = [r.update(f) for f in m.frames()]
    batch = retarget(m, filter=None)
    # frame 80: the left hand jumped and was held; the arm goes on from the held hand (the batch's
    # point), not from the previous frame's target (frozen, then a jump of two frames' motion)
    assert frames[80].flags & Flag.JUMP and frames[80].is_chain_valid("LArm")
    np.testing.assert_allclose(frames[80].points["LArm"], batch.points["LArm"][80], atol=1e-12)
    # frames 40-49: the right hand is missing: that arm is not tracked (it holds its target)
    assert not any(f.is_chain_valid("RArm") for f in frames[40:50])
    assert all(f.is_chain_valid("LArm") for f in frames[40:50])
    assert not any(f.is_chain_valid("LLeg") for f in frames[100:104])


def test_streaming_handles_missing_everything_first() -> None:
    r = Retargeter()
    from naoteleop.skeleton import SkeletonFrame

    out = r.update(SkeletonFrame(0.0, {}))
    assert out.flags & Flag.NO_DATA and not out.valid
    assert all(np.all(np.isfinite(p)) for p in out.points.values())
    frame = synthetic("stand").frame(0)
    bad = SkeletonFrame(0.1, {k: (np.full(3, np.nan) if k == "head" else v) for k, v in frame.joints.items()})
    out = r.update(bad)
    assert all(np.all(np.isfinite(p)) for p in out.points.values())
    assert set(OPENNI_JOINTS) >= set(frame.joints)


def test_reset_starts_over_with_the_same_options() -> None:
    m = synthetic("left-leg-raise")
    r = Retargeter(mirror=True, max_speed=7.0, filter=None)
    first = [r.update(f) for f in m.frames()]
    r.reset()
    again = [r.update(f) for f in m.frames()]
    assert r.guard.max_speed[0] == 7.0 and r.mirror
    for a, b in zip(first, again, strict=True):
        assert a.support == b.support
        for chain in CHAINS:
            np.testing.assert_array_equal(a.points[chain], b.points[chain])


def test_stature_from_landmarks_every_rig_has() -> None:
    """The same CMU skeleton written by four rigs (a HeadTop_End 18 cm above the head joint, a
    zero-length head End Site, inches Z-up, metres) measures the same stature: it comes from
    ankles, knees, hips and shoulders, not from where a rig puts the head."""
    names = ("cmu_131_03", "mixamo_tpose_131_03", "biped_131_03_mirror", "lr_punches", "cmu_kicks")
    statures = [load(CORPUS / f"{n}.bvh").meta["stature_m"] for n in names]
    assert max(statures) - min(statures) < 0.01, statures
    assert 1.4 < statures[0] < 1.7


def test_streaming_leg_length_ignores_an_overflowing_first_frame() -> None:
    m = synthetic("left-leg-raise")
    pos = np.array(m.positions)
    pos[0, m.index("left_knee")] = (1e200, -1e200, 1e200)
    r = Retargeter()
    frames = [r.update(f) for f in m.replace(positions=pos).frames()]
    assert r.detector is not None and 0.3 < r.detector.leg_length < 1.5
    assert {f.support for f in frames} == {"double", "right"}  # the left foot is lifted
    assert all(np.all(np.isfinite(p)) for f in frames for p in f.points.values())
