"""The camera source: MediaPipe landmarks -> Motion (synthetic geometry), real photos that
scikit-image ships (the pose is found, right is right), a video made from a photo through
`naoteleop run`, record and replay, the live feed, and the one-line errors. Nothing is downloaded;
no camera is needed."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from naoteleop import controller
from naoteleop.retarget import Retargeter
from naoteleop.robots.base import make_robot
from naoteleop.skeleton import OPENNI_JOINTS
from naoteleop.sources.camera import landmarks as lm
from naoteleop.sources.camera.stream import CameraFeed, CameraFilter, CameraOptions, CameraPipeline

NAOTELEOP = [sys.executable, "-m", "naoteleop.cli"]


# --- synthetic landmarks (no MediaPipe) ---------------------------------------------------------


def person_mp() -> dict[str, np.ndarray]:
    """A person facing the camera in MediaPipe's world frame (x image-right = their left, y down,
    z away from the camera): left arm hanging, right arm pointing at the camera."""
    p = {
        "left_shoulder": (0.18, -0.45, 0.0),
        "right_shoulder": (-0.18, -0.45, 0.0),
        "left_elbow": (0.20, -0.18, 0.0),
        "left_wrist": (0.21, 0.06, 0.0),
        "right_elbow": (-0.18, -0.45, -0.28),
        "right_wrist": (-0.18, -0.45, -0.53),
        "left_hip": (0.10, 0.0, 0.0),
        "right_hip": (-0.10, 0.0, 0.0),
        "left_knee": (0.10, 0.45, 0.0),
        "right_knee": (-0.10, 0.45, 0.0),
        "left_ankle": (0.10, 0.90, 0.0),
        "right_ankle": (-0.10, 0.90, 0.0),
        "left_ear": (0.07, -0.65, 0.02),
        "right_ear": (-0.07, -0.65, 0.02),
        "nose": (0.0, -0.62, -0.10),
    }
    return {name: np.array(p.get(name, (0.0, -0.3, 0.0)), dtype=float) for name in lm.LANDMARKS}


def as_array(person: dict[str, np.ndarray]) -> np.ndarray:
    return np.array([person[name] for name in lm.LANDMARKS])


def joint(positions: np.ndarray, name: str) -> np.ndarray:
    return positions[lm.JOINT_NAMES.index(name)]


def test_frame_change_is_a_proper_rotation_that_keeps_lengths() -> None:
    R = lm.CANONICAL_FROM_MEDIAPIPE
    assert np.allclose(R @ R.T, np.eye(3)) and np.isclose(np.linalg.det(R), 1.0)
    rng = np.random.default_rng(3)
    world = rng.normal(size=(lm.N_LANDMARKS, 3))
    pos, _ = lm.landmarks_to_joints(world, np.ones(lm.N_LANDMARKS))
    raw = pos[16:]  # the mp_* columns
    d_in = np.linalg.norm(world[:, None] - world[None], axis=-1)
    d_out = np.linalg.norm(raw[:, None] - raw[None], axis=-1)
    assert np.allclose(d_in, d_out, atol=1e-12)


def test_landmarks_map_to_the_openni_joints_with_known_geometry() -> None:
    pos, valid = lm.landmarks_to_joints(as_array(person_mp()), np.ones(lm.N_LANDMARKS))
    assert valid.all()
    expected = {  # canonical: x toward the camera (the person's front), y their left, z up
        "neck": (0.0, 0.0, 0.45),
        "torso": (0.0, 0.0, 0.225),
        "pelvis": (0.0, 0.0, 0.0),
        "head": (-0.02, 0.0, 0.65),
        "left_shoulder": (0.0, 0.18, 0.45),
        "right_hand": (0.53, -0.18, 0.45),
        "left_hand": (0.0, 0.21, -0.06),
        "right_foot": (0.0, -0.10, -0.90),
        "left_knee": (0.0, 0.10, -0.45),
    }
    for name, xyz in expected.items():
        assert np.allclose(joint(pos, name), xyz, atol=1e-12), name
    # and the retargeting puts the robot's right hand forward at shoulder height, the left one down
    motion = lm.landmarks_to_motion([0.0, 0.04], np.stack([as_array(person_mp())] * 2), np.ones((2, 33)))
    frame = Retargeter(filter=None).update(motion.frame(1))
    assert frame.is_chain_valid("RArm") and frame.is_chain_valid("LArm")
    assert frame.points["RArm"][0] > 0.2 and abs(frame.points["RArm"][2] - 0.1) < 0.02
    assert frame.points["RArm"][1] < 0 < frame.points["LArm"][1]
    assert frame.points["LArm"][2] < -0.05 and abs(frame.points["LArm"][0]) < 0.03


def test_validity_from_visibility_presence_and_the_hip_rule() -> None:
    world = as_array(person_mp())
    vis = np.ones(lm.N_LANDMARKS)
    vis[lm.LANDMARK_INDEX["right_wrist"]] = 0.2
    vis[lm.LANDMARK_INDEX["left_ear"]] = 0.1
    vis[[lm.LANDMARK_INDEX["left_hip"], lm.LANDMARK_INDEX["right_hip"]]] = 0.05  # a person at a desk
    pos, valid = lm.landmarks_to_joints(world, vis)
    ok = dict(zip(lm.JOINT_NAMES, valid, strict=True))
    assert not ok["right_hand"] and not ok["mp_right_wrist"] and ok["right_elbow"]
    assert ok["left_hip"] and ok["pelvis"] and ok["torso"]  # shoulders seen: the hips are trusted
    assert ok["head"] and np.allclose(joint(pos, "head"), (0.10, 0.0, 0.62))  # the nose stands in
    assert np.all(pos[~valid] == 0.0)
    vis[lm.LANDMARK_INDEX["left_shoulder"]] = 0.1  # without both shoulders the hips are not trusted
    _, valid = lm.landmarks_to_joints(world, vis)
    ok = dict(zip(lm.JOINT_NAMES, valid, strict=True))
    assert not ok["left_hip"] and not ok["torso"] and not ok["neck"] and ok["right_shoulder"]
    # presence: ignored while all zero (not filled in), used once the model fills it in
    presence = np.zeros(lm.N_LANDMARKS)
    assert lm.landmarks_to_joints(world, np.ones(33), presence)[1].all()
    presence[:] = 1.0
    presence[lm.LANDMARK_INDEX["left_wrist"]] = 0.1
    _, valid = lm.landmarks_to_joints(world, np.ones(33), presence)
    assert not valid[lm.JOINT_NAMES.index("left_hand")] and valid[lm.JOINT_NAMES.index("right_hand")]


def test_no_person_is_a_frame_without_valid_joints_and_a_tracking_loss() -> None:
    frame = lm.skeleton_frame(0.5, None, None)
    assert not frame.joints and not any(frame.is_valid(n) for n in OPENNI_JOINTS)
    n = 100  # 2 s at 50 Hz: a person for 1 s, then nobody (NaN landmarks, as load_camera stores them)
    world = np.stack([as_array(person_mp())] * n)
    world[50:] = np.nan
    vis = np.ones((n, 33))
    motion = lm.landmarks_to_motion(np.arange(n) / 50.0, world, vis, fps=50.0)
    assert motion.valid[:50].all() and not motion.valid[50:].any()
    log = controller.run(motion, make_robot("kinematic"), controller.ControllerConfig())
    modes_lost = log.meta["lost_ticks"]
    assert modes_lost > 80 and log.meta["eased_ticks"] > 30  # held, then eased to StandInit
    assert log.meta["limit_violations"] == 0 and log.meta["velocity_violations"] == 0


def test_mirrored_images_give_the_same_person() -> None:
    person = person_mp()
    # what MediaPipe reports for the mirror image: each label at its partner's place, x flipped
    mirrored = {name: person[lm.mirror_landmark(name)] * (-1.0, 1.0, 1.0) for name in lm.LANDMARKS}
    pos, valid = lm.landmarks_to_joints(as_array(person), np.ones(33))
    pos_m, valid_m = lm.landmarks_to_joints(as_array(mirrored), np.ones(33), mirror_image=True)
    assert np.allclose(pos, pos_m, atol=1e-12) and (valid == valid_m).all()
    pos_wrong, _ = lm.landmarks_to_joints(as_array(mirrored), np.ones(33))
    # read as unmirrored, the "right hand" would be the hanging left one, not the pointing one
    assert joint(pos_wrong, "right_hand")[0] < 0.1 < joint(pos, "right_hand")[0]


def test_camera_filter_starts_at_the_measurement_holds_invalid_and_smooths() -> None:
    flt = CameraFilter(0.6, 2.0, 1.5, 4.0)
    rng = np.random.default_rng(0)
    truth = np.array([[0.3, -0.2, 0.4], [0.1, 0.1, 0.1]])
    valid = np.array([True, False])
    first = flt(0.0, truth, valid)
    assert np.allclose(first[0], truth[0])  # not pulled from 0
    out, raw = [], []
    for i in range(1, 120):
        valid = np.array([True, i > 60])
        noisy = truth + rng.normal(scale=[0.03, 0.005, 0.005], size=truth.shape)
        raw.append(noisy)
        out.append(flt(i / 30.0, noisy, valid))
    out_a, raw_a = np.array(out), np.array(raw)
    assert np.std(out_a[:, 0, 0]) < 0.5 * np.std(raw_a[:, 0, 0])  # depth jitter halved at least
    assert np.allclose(out_a[60, 1], raw_a[60, 1])  # joint 1, first valid at i = 61, starts where it is
    assert np.all(np.isfinite(out_a))


# --- real photos (MediaPipe) --------------------------------------------------------------------


@pytest.fixture(scope="module")
def photo_pose() -> Any:
    from naoteleop.sources.camera.pose import PoseEstimator

    pose = PoseEstimator(static_image_mode=True)
    yield pose
    pose.close()


def test_astronaut_photo_right_arm_drives_the_robots_right_arm(photo_pose: Any) -> None:
    from skimage import data

    image = data.astronaut()
    # Her hands are at the photo's lower edge: MediaPipe gives her right wrist visibility 0.32 (0.66
    # in the flipped image) and her left one 0.13; below the default 0.5, so this test takes 0.3.
    pipeline = CameraPipeline(CameraOptions(min_visibility=0.3, filter=None), photo_pose)
    frame = pipeline.frame(0.0, image)
    assert pipeline.last_result is not None  # the pose is found
    assert all(frame.is_valid(n) for n in ("neck", "head", "left_shoulder", "right_shoulder", "right_hand"))
    neck = frame.joints["neck"]
    assert frame.joints["right_shoulder"][1] < neck[1] < frame.joints["left_shoulder"][1]
    assert frame.joints["head"][2] > neck[2] > frame.joints["pelvis"][2]
    straight = Retargeter(filter=None).update(frame)
    assert straight.is_chain_valid("RArm") and straight.points["RArm"][1] < 0
    flipped = pipeline.frame(0.0, np.ascontiguousarray(image[:, ::-1]))
    assert flipped.is_valid("left_hand")  # her right hand, now on the image's other side
    mirrored = Retargeter(filter=None, mirror=True).update(flipped)
    assert mirrored.is_chain_valid("RArm") and mirrored.points["RArm"][1] < 0
    # the same arm drives the robot's right arm: the targets agree to a few cm (the model is not
    # exactly flip-equivariant), and without --mirror it drives the robot's left arm instead
    assert np.linalg.norm(mirrored.points["RArm"] - straight.points["RArm"]) < 0.05
    unmirrored = Retargeter(filter=None).update(flipped)
    assert unmirrored.points["LArm"][1] > 0
    # (the robot's two arm models are mirror images to about 1e-5 m)
    assert np.allclose(unmirrored.points["LArm"] * (1, -1, 1), mirrored.points["RArm"], atol=1e-4)


# --- a video made from a real photo -------------------------------------------------------------


@pytest.fixture(scope="module")
def video(tmp_path_factory: pytest.TempPathFactory) -> Path:
    from naoteleop.sources.camera.demo_video import make_video

    return make_video(tmp_path_factory.mktemp("video") / "cameraman.mp4", "camera", seconds=2.0, fps=25.0)


def run_cli(*args: str | Path) -> subprocess.CompletedProcess[str]:
    return subprocess.run([*NAOTELEOP, *map(str, args)], capture_output=True, text=True, timeout=300)


def test_video_runs_through_naoteleop_run_and_replays_exactly(video: Path, tmp_path: Path) -> None:
    out, bag = tmp_path / "run", tmp_path / "bag"
    result = run_cli(
        "run", "--source", video, "--backend", "kinematic", "--out", out, "--record", bag, "--quiet"
    )
    assert result.returncode == 0, result.stderr
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["limit_violations"] == 0 and metrics["velocity_violations"] == 0
    assert metrics["tracked_fraction"] > 0.8 and not metrics["fell"]
    replay_out = tmp_path / "replay"
    result = run_cli("replay", bag, "--backend", "kinematic", "--out", replay_out, "--quiet")
    assert result.returncode == 0, result.stderr
    replayed = json.loads((replay_out / "metrics.json").read_text())
    for key in ("tracked_fraction", "lost_ticks", "safety_interventions", "limit_violations"):
        assert replayed[key] == metrics[key], key
    for chain in ("LArm", "RArm"):
        for stat in ("rms_error_m", "max_error_m"):
            assert (
                abs(replayed["imitation_error"][chain][stat] - metrics["imitation_error"][chain][stat]) < 1e-6
            )

    from naoteleop.record.reader import read_tf_messages

    names = {tf.child_frame_id for _, msg in read_tf_messages(bag).messages for tf in msg.transforms}
    assert {"mp_left_wrist", "mp_nose", "mp_right_elbow", "pelvis"} <= names  # the raw landmarks too


def test_live_feed_drops_stale_images_and_runs_safely(video: Path) -> None:
    from naoteleop.sources.camera.pose import PoseEstimator

    feed = CameraFeed(video, CameraOptions(), pose_factory=lambda: PoseEstimator(static_image_mode=False))
    log = controller.run(
        feed, make_robot("kinematic"), controller.ControllerConfig(), controller.RunOptions()
    )
    meta = log.meta
    # how many images the model takes depends on the machine's load: only the bookkeeping is fixed
    assert meta["images_captured"] == 50  # the video played at its own rate, every image captured
    assert meta["images_posed"] >= 1 and meta["images_with_person"] >= 1
    assert meta["images_posed"] + meta["images_dropped"] == meta["images_captured"]
    assert meta["realtime"] and len(log.times) > 0
    assert meta["limit_violations"] == 0 and meta["velocity_violations"] == 0
    assert np.all(np.isfinite(log.commanded))


# --- one-line errors ----------------------------------------------------------------------------


def test_a_camera_that_does_not_exist_is_one_line_exit_2() -> None:
    result = run_cli("run", "--source", "camera:9", "--backend", "kinematic")
    assert result.returncode == 2
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and "camera:9" in lines[0], result.stderr


def test_an_unreadable_video_is_one_line_exit_2(tmp_path: Path) -> None:
    bad = tmp_path / "broken.mp4"
    bad.write_bytes(b"\x00\x01 not a video" * 100)
    result = run_cli("run", "--source", bad, "--backend", "kinematic")
    assert result.returncode == 2
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and "broken.mp4" in lines[0], result.stderr
