"""The view's geometry, recording and set-up, without a browser (tests/test_view_browser.py has
the page in a real Chromium)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from naoteleop import balance, kinematics, nao
from naoteleop.errors import FileFormatError, InvalidInputError
from naoteleop.view import capture, parse_address, scene


def stand_snapshot(**changes: object) -> scene.Snapshot:
    angles = np.array([nao.STAND_INIT[n] for n in scene.JOINT_NAMES])
    stab = balance.stability(nao.STAND_INIT, "double")
    base = {
        "t": 1.0, "angles": angles, "mode": "track", "support": "double",
        "com_xy": stab.com_xy, "polygon": stab.polygon, "margin_m": stab.margin_m,
    }  # fmt: skip
    base.update(changes)
    return scene.Snapshot(**base)  # type: ignore[arg-type]


def test_address_defaults_to_loopback_and_names_the_form() -> None:
    assert parse_address("8080") == ("127.0.0.1", 8080)
    assert parse_address("0.0.0.0:9000") == ("0.0.0.0", 9000)
    assert parse_address("[::1]:81") == ("::1", 81)
    for bad in ("http", "host:", "70000"):
        with pytest.raises(InvalidInputError, match="PORT"):
            parse_address(bad)


def test_capsules_join_the_joint_origins_of_the_kinematic_model() -> None:
    """Each capsule runs from its frame's origin to the next joint origin (or effector) at any
    posture: compare with joint_frames/fk_matrix directly."""
    rng = np.random.default_rng(3)
    assert not [s for s in scene.link_shapes() if s.chain == "Head"]  # the head is a sphere
    for chain in nao.CHAINS:
        lower, upper = nao.limits(chain)
        q = rng.uniform(lower, upper)
        frames = kinematics.joint_frames(chain, q)
        ends = [s for s in scene.link_shapes() if s.chain == chain]
        assert ends, chain
        for s in ends:
            tip = frames[s.frame][:3, :3] @ s.end + frames[s.frame][:3, 3]
            later = [frames[k][:3, 3] for k in range(s.frame + 1, len(frames))]
            assert min(np.linalg.norm(tip - p) for p in later) < 1e-9
        # the last capsule ends at the effector (gripper, sole, head)
        last = max(ends, key=lambda s: s.frame)
        tip = frames[last.frame][:3, :3] @ last.end + frames[last.frame][:3, 3]
        np.testing.assert_allclose(tip, kinematics.fk_matrix(chain, q)[:3, 3], atol=1e-9)
    arm = [s for s in scene.link_shapes() if s.chain == "LArm"]
    lengths = sorted(round(s.length, 5) for s in arm)
    upper_arm = np.hypot(nao.UPPER_ARM_LENGTH, nao.ELBOW_OFFSET_Y)
    assert lengths == sorted(
        round(v, 5)
        for v in (upper_arm, nao.LOWER_ARM_LENGTH, np.hypot(nao.HAND_OFFSET_X, nao.HAND_OFFSET_Z_LEFT))
    )


def test_kinematic_robot_stands_with_the_support_sole_flat_on_the_floor() -> None:
    for support in ("double", "left", "right"):
        angles = dict(nao.STAND_INIT, LHipRoll=0.1, RHipRoll=0.1, LAnkleRoll=-0.1, RAnkleRoll=-0.1)
        snap = stand_snapshot(support=support, angles=np.array([angles[n] for n in scene.JOINT_NAMES]))
        s = scene.build_scene(snap)
        sole = s.feet["right" if support == "right" else "left"]
        assert abs(sole[2, 3]) < 1e-9  # on the floor
        np.testing.assert_allclose(sole[:3, 2], [0, 0, 1], atol=1e-9)  # flat


def test_scene_targets_errors_and_balance_in_the_world() -> None:
    angles = {n: nao.STAND_INIT[n] for n in scene.JOINT_NAMES}
    q = np.array([angles[n] for n in nao.joint_names("LArm")])
    hand = kinematics.fk_matrix("LArm", q)[:3, 3]
    snap = stand_snapshot(
        targets={
            "LArm": hand + np.array([0.0, 0.0, 0.03]),
            "RArm": kinematics.fk_matrix("RArm", [angles[n] for n in nao.joint_names("RArm")])[:3, 3],
        },
        raw_targets={"LArm": hand + np.array([0.0, 0.05, 0.03])},
    )
    s = scene.build_scene(snap)
    assert s.errors_m["LArm"] == pytest.approx(0.03, abs=1e-9)
    assert s.errors_m["RArm"] == pytest.approx(0.0, abs=1e-9)
    assert np.isnan(s.errors_m["LLeg"])
    np.testing.assert_allclose(s.targets["LArm"] - s.reached["LArm"], [0, 0, 0.03], atol=1e-9)
    np.testing.assert_allclose(s.raw_targets["LArm"] - s.targets["LArm"], [0, 0.05, 0], atol=1e-9)
    # the polygon lies on the floor around both feet, the CoM projection inside it
    assert np.all(s.polygon[:, 2] == 0)
    assert s.polygon[:, 1].max() > s.feet["left"][1, 3] and s.polygon[:, 1].min() < s.feet["right"][1, 3]
    com_torso = kinematics.com(angles)
    np.testing.assert_allclose(s.com, s.torso[:3, :3] @ com_torso + s.torso[:3, 3], atol=1e-12)
    np.testing.assert_allclose(s.com_ground[:2], s.com[:2], atol=2e-3)  # upright: straight below
    inside = balance.signed_margin(s.com_ground[:2], s.polygon[:, :2])
    assert inside == pytest.approx(snap.margin_m, abs=1e-6)


def test_person_stands_beside_at_robot_scale() -> None:
    from naoteleop import sources
    from naoteleop.retarget import Retargeter
    from naoteleop.skeleton import OPENNI_JOINTS

    motion = sources.synthetic("stand")
    r = Retargeter()
    r.update(motion.frame(0))
    cols = [motion.joint_names.index(n) for n in OPENNI_JOINTS]
    snap = stand_snapshot(skeleton=motion.positions[0][cols], person_rotation=r.last_R)
    s = scene.build_scene(snap)
    assert s.person.shape == (len(scene.BONES), 2, 3)
    height = s.person[..., 2].max() - s.person[..., 2].min()
    assert 0.35 < height < 0.65  # NAO is 0.57 m tall; the person is drawn at its size
    assert abs(s.person[..., 1].mean() - (s.torso[1, 3] + scene.PERSON_OFFSET_Y_M)) < 0.05
    no_person = scene.build_scene(stand_snapshot())
    assert no_person.person.shape == (0, 2, 3)


def test_recording_round_trip_and_bad_files(tmp_path: Path) -> None:
    snaps = [stand_snapshot(t=0.1 * i, targets={"LArm": np.array([0.1, 0.1, 0.1 * i])}) for i in range(5)]
    rec = capture.Recorder()
    rec.snapshots = snaps
    path = rec.save(tmp_path, {"title": "x"})
    back, meta = capture.load(tmp_path)
    assert meta == {"title": "x"} and len(back) == 5
    for a, b in zip(snaps, back, strict=True):
        assert a.t == b.t and a.support == b.support
        np.testing.assert_allclose(a.angles, b.angles, atol=1e-6)
        np.testing.assert_allclose(a.targets["LArm"], b.targets["LArm"], atol=1e-6)
        np.testing.assert_allclose(a.polygon, b.polygon[: len(a.polygon)], atol=1e-6)
    assert set(back[0].targets) == {"LArm"}
    (tmp_path / "empty").mkdir()
    with pytest.raises(FileFormatError, match=r"view\.npz"):
        capture.load(tmp_path / "empty")
    path.write_bytes(b"not a zip")
    with pytest.raises(FileFormatError, match=r"view\.npz"):
        capture.load(path)


def test_core_and_cli_import_no_viser_and_a_missing_extra_says_what_to_install() -> None:
    code = (
        "import sys\n"
        "import naoteleop.cli, naoteleop.controller, naoteleop.view, naoteleop.view.capture\n"
        "print('viser' in sys.modules)\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.stdout.strip() == "False", out.stderr
    blocked = (
        "import sys\n"
        "sys.modules['viser'] = None  # as if not installed: import fails, find_spec says None\n"
        "from naoteleop.cli import main\n"
        "sys.exit(main(['run', '--source', 'synthetic:stand', '--view', '0', '--quiet']))\n"
    )
    out = subprocess.run([sys.executable, "-c", blocked], capture_output=True, text=True, timeout=120)
    assert out.returncode == 2
    assert out.stderr.strip().count("\n") == 0
    assert "pip install 'naoteleop[view]'" in out.stderr


def test_live_view_process_draws_a_mujoco_run_with_its_geoms(tmp_path: Path) -> None:
    """The live view's own process builds the scene (MuJoCo geoms included) from the run's
    snapshots; nothing of it fails, the run's log is the same as without the view, and the
    recording keeps the geoms' poses for the player."""
    from naoteleop import controller, sources
    from naoteleop.robots.mujoco_sim import MujocoRobot
    from naoteleop.view.server import LiveView

    motion = sources.synthetic("right-arm-raise")[:45]
    config = controller.ControllerConfig()
    plain = controller.run(motion, MujocoRobot(), config)
    live = LiveView("127.0.0.1", 0, label="test")
    try:
        robot = MujocoRobot()
        live.attach(robot)
        assert (
            live._geoms is not None and len(live._geoms.types) == robot.model.ngeom - 1
        )  # all but the floor
        recorder = capture.Recorder(robot)
        options = controller.RunOptions(on_tick=capture.chained(recorder, live))
        viewed = controller.run(motion, robot, config, options)
    finally:
        live.close()
    assert live.snapshots_taken > 0 and live.frames_drawn > 0
    assert live.errors == []
    np.testing.assert_array_equal(plain.commanded, viewed.commanded)  # the view changes nothing
    recorder.save(tmp_path)
    snaps, meta = capture.load(tmp_path)
    shapes = meta["geoms"]
    assert len(shapes.types) == robot.model.ngeom - 1
    last = snaps[-1].geom_poses
    assert last is not None and last.shape == (len(shapes.types), 3, 4)
    torso_geom = int(np.flatnonzero(robot.model.geom_bodyid == robot.model.body("torso").id)[0])
    index = int(np.flatnonzero(np.flatnonzero(robot.model.geom_type != 0) == torso_geom)[0])
    T = snaps[-1].torso_pose  # the torso geom sits where the torso body's pose puts it
    assert T is not None
    expected = T[:3, :3] @ robot.model.geom_pos[torso_geom] + T[:3, 3]
    np.testing.assert_allclose(last[index, :, 3], expected, atol=1e-5)


def test_a_bag_plays_back_with_its_angles_targets_and_support(tmp_path: Path) -> None:
    from naoteleop import sources
    from naoteleop.record import BagRecorder

    motion = sources.synthetic("left-arm-raise")
    base = np.array([nao.STAND_INIT[n] for n in scene.JOINT_NAMES])
    with BagRecorder(tmp_path / "bag") as bag:
        for k in range(30):  # 0.3 s at 100 Hz, a skeleton frame every third tick
            t = 0.01 * k
            if k % 3 == 0:
                i = k // 3
                bag.write_skeleton(t, motion.joint_names, motion.positions[i], motion.valid[i])
            angles = base.copy()
            angles[scene.JOINT_NAMES.index("LShoulderPitch")] = 1.0 - 0.01 * k
            bag.write_targets(t, {"LArm": np.array([0.1, 0.1, 0.01 * k])})
            bag.write_support(t, "left" if k >= 20 else "double")
            bag.write_joints(t, "states", scene.JOINT_NAMES, angles)
    snaps, meta = capture.load(tmp_path / "bag")
    assert meta["source"].startswith("bag:")
    times = np.array([s.t for s in snaps])
    assert np.all(np.diff(times) >= 1 / capture.RECORD_RATE_HZ - 1e-6)  # at most 30 a second
    for s in snaps:
        k = round(s.t / 0.01)
        assert s.angles[scene.JOINT_NAMES.index("LShoulderPitch")] == pytest.approx(1.0 - 0.01 * k)
        np.testing.assert_allclose(s.targets["LArm"], [0.1, 0.1, 0.01 * k], atol=1e-12)
        assert s.support == ("left" if k >= 20 else "double")
        assert s.skeleton is not None and s.person_rotation is not None
        assert s.margin_m == pytest.approx(
            balance.stability(dict(zip(scene.JOINT_NAMES, s.angles, strict=True)), s.support).margin_m
        )


def test_a_long_recording_is_spilled_to_disk_and_saved_the_same(tmp_path: Path) -> None:
    """The view recording in bounded memory (issue 14): packed every ``chunk`` snapshots into a
    temporary folder, then streamed into view.npz; the file equals the one kept in memory."""
    from naoteleop import controller, sources
    from naoteleop.robots.kinematic import KinematicRobot

    motion = sources.synthetic("left-arm-raise")
    saved = {}
    for chunk in (10**9, 7):
        robot = KinematicRobot()
        rec = capture.Recorder(robot, chunk=chunk)
        controller.run(motion, robot, controller.ControllerConfig(), controller.RunOptions(on_tick=rec))
        assert len(rec.snapshots) < min(chunk, 10**4)
        saved[chunk] = np.load(rec.save(tmp_path / str(chunk), {"title": "x"}))
    whole, spilled = saved[10**9], saved[7]
    assert set(whole.files) == set(spilled.files) and len(whole["t"]) > 100
    for name in whole.files:
        if name != "tick_us":  # the compute time of a tick differs from run to run
            np.testing.assert_array_equal(whole[name], spilled[name], err_msg=name)
    back, meta = capture.load(tmp_path / "7")
    assert meta == {"title": "x"} and len(back) == len(whole["t"])


def test_a_ctrl_c_cannot_land_inside_the_live_views_mailbox_put() -> None:
    """Every put into the live view's mailbox (attach, each snapshot, stop) runs with Ctrl-C held
    back, and the signal mask is as before afterwards: a KeyboardInterrupt inside
    ``multiprocessing.Queue.put`` could leave the queue's lock held, and the stop's put then
    waited for it forever (an interrupted run that never exited)."""
    import signal

    from naoteleop import controller, sources
    from naoteleop.robots.kinematic import KinematicRobot
    from naoteleop.view.server import LiveView

    def sigint_blocked() -> bool:
        return signal.SIGINT in signal.pthread_sigmask(signal.SIG_BLOCK, [])

    assert not sigint_blocked()
    live = LiveView("127.0.0.1", 0, label="test", rate_hz=100.0)
    seen: list[tuple[str, bool]] = []
    inbox = live._inbox
    put, put_nowait = inbox.put, inbox.put_nowait

    def recorded(name, real):
        def call(item, *args, **kwargs):
            seen.append((f"{name}:{item[0]}", sigint_blocked()))
            return real(item, *args, **kwargs)

        return call

    inbox.put, inbox.put_nowait = recorded("put", put), recorded("put_nowait", put_nowait)
    try:
        robot = KinematicRobot()
        live.attach(robot)
        controller.run(
            sources.synthetic("right-arm-raise")[:10],
            robot,
            controller.ControllerConfig(),
            controller.RunOptions(on_tick=live),
        )
    finally:
        live.close()
    kinds = {name for name, _ in seen}
    assert {"put:attach", "put_nowait:snap", "put:stop"} <= kinds, kinds
    assert all(blocked for _, blocked in seen), seen
    assert not sigint_blocked()  # the mask is restored
