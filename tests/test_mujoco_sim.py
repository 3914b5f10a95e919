"""The MuJoCo NAO against the kinematics and physics."""

from __future__ import annotations

import os
import warnings

import numpy as np
import pytest

if not os.environ.get("DISPLAY"):
    os.environ.setdefault("MUJOCO_GL", "egl")  # before mujoco is imported

mujoco = pytest.importorskip("mujoco")

from naoteleop import kinematics, nao  # noqa: E402
from naoteleop.errors import BackendError  # noqa: E402
from naoteleop.robots.base import make_robot  # noqa: E402
from naoteleop.robots.mujoco_sim import MujocoRobot, build_model  # noqa: E402


def _posed(q: dict[str, float]):
    m = build_model()
    d = mujoco.MjData(m)
    d.qpos[3:7] = [1.0, 0.0, 0.0, 0.0]
    for name, value in q.items():
        d.qpos[m.jnt_qposadr[m.joint(name).id]] = value
    mujoco.mj_forward(m, d)
    return m, d


def _random_q(rng: np.random.Generator) -> dict[str, float]:
    return {n: float(rng.uniform(nao.JOINTS[n].lower, nao.JOINTS[n].upper)) for n in nao.BODY_JOINTS}


def test_sites_match_forward_kinematics_at_random_q() -> None:
    rng = np.random.default_rng(4)
    for _ in range(5):
        q = _random_q(rng)
        m, d = _posed(q)
        torso = m.body("torso").id
        R, p = d.xmat[torso].reshape(3, 3), d.xpos[torso]
        for chain in nao.CHAINS:
            model = nao.chain(chain)
            T = kinematics.fk(chain, [q[j] for j in model.joints], method="dq")
            site = m.site(model.effector).id
            np.testing.assert_allclose(R.T @ (d.site_xpos[site] - p), T[:3, 3], atol=1e-9)
            np.testing.assert_allclose(R.T @ d.site_xmat[site].reshape(3, 3), T[:3, :3], atol=1e-9)


def test_subtree_com_and_mass_match_kinematics() -> None:
    rng = np.random.default_rng(5)
    for _ in range(5):
        q = _random_q(rng)
        m, d = _posed(q)
        torso = m.body("torso").id
        R, p = d.xmat[torso].reshape(3, 3), d.xpos[torso]
        np.testing.assert_allclose(R.T @ (d.subtree_com[torso] - p), kinematics.com(q), atol=1e-12)
    assert m.body_subtreemass[torso] == pytest.approx(nao.TOTAL_MASS)


def test_link_inertias_are_the_tables() -> None:
    m = build_model()
    for link in nao.LINKS:
        ixx, iyy, izz, ixy, ixz, iyz = link.inertia
        tensor = np.array([[ixx, ixy, ixz], [ixy, iyy, iyz], [ixz, iyz, izz]])
        body = m.body(link.name).id
        assert m.body_mass[body] == pytest.approx(link.mass)
        np.testing.assert_allclose(m.body_ipos[body], link.com, atol=1e-12)
        np.testing.assert_allclose(np.sort(m.body_inertia[body]), np.linalg.eigvalsh(tensor), rtol=1e-6)


def test_joint_inertia_is_the_diagonal_of_mujocos_mass_matrix() -> None:
    """``kinematics.joint_inertia`` and ``joint_space_inertia`` (the plan's torque limits) against
    MuJoCo's own joint-space inertia (``mj_fullM``, its rotors' armature included) at random
    postures of every chain, the base held: the diagonal, and the chain's whole block, within
    1e-9 kg m^2."""
    import mujoco

    from naoteleop import kinematics

    m = build_model()
    d = mujoco.MjData(m)
    rng = np.random.default_rng(3)
    for chain in nao.ALL_CHAINS:
        names = nao.joint_names(chain)
        lower, upper = nao.limits(chain)
        for _ in range(5):
            q = rng.uniform(lower, upper)
            d.qpos[:] = m.qpos0
            for name, value in zip(names, q, strict=True):
                d.qpos[m.jnt_qposadr[m.joint(name).id]] = value
            mujoco.mj_forward(m, d)
            M = np.zeros((m.nv, m.nv))
            mujoco.mj_fullM(m, d, M)  # this MuJoCo: (model, data, destination)
            dofs = [m.jnt_dofadr[m.joint(name).id] for name in names]
            np.testing.assert_allclose(kinematics.joint_inertia(chain, q), M[dofs, dofs], atol=1e-9)
            block = M[np.ix_(dofs, dofs)]
            np.testing.assert_allclose(kinematics.joint_space_inertia(chain, q), block, atol=1e-9)


def test_chain_torques_are_mujocos_inverse_dynamics() -> None:
    """``kinematics.chain_torques`` (the arms' torque feed-forward) against MuJoCo's recursive
    Newton-Euler (``mj_rne``: mass matrix times acceleration plus gravity and velocity terms, the
    base held still) plus its rotors' armature, at random postures, speeds (up to 3 rad/s) and
    accelerations (up to 40 rad/s^2) of every chain: within 1e-4 N m."""
    import mujoco

    from naoteleop import kinematics

    m = build_model()
    d = mujoco.MjData(m)
    rng = np.random.default_rng(5)
    h = 1e-3  # [s] the postures' spacing
    for chain in nao.ALL_CHAINS:
        names = nao.joint_names(chain)
        lower, upper = nao.limits(chain)
        dofs = [m.jnt_dofadr[m.joint(name).id] for name in names]
        for _ in range(4):
            q = rng.uniform(lower + 0.05, upper - 0.05)
            v, a = rng.uniform(-3.0, 3.0, len(q)), rng.uniform(-40.0, 40.0, len(q))
            d.qpos[:], d.qvel[:] = m.qpos0, 0.0
            for name, value in zip(names, q, strict=True):
                d.qpos[m.jnt_qposadr[m.joint(name).id]] = value
            d.qvel[dofs] = v
            mujoco.mj_forward(m, d)
            d.qacc[:] = 0.0  # after mj_forward, which computes its own
            d.qacc[dofs] = a
            rne = np.zeros(m.nv)
            mujoco.mj_rne(m, d, 1, rne)
            expected = rne[dofs] + m.dof_armature[dofs] * a
            postures = [q - v * h + a * h * h / 2, q, q + v * h + a * h * h / 2]
            np.testing.assert_allclose(kinematics.chain_torques(chain, postures, h)[0], expected, atol=1e-4)


def test_joint_limits_and_torque_limits() -> None:
    m = build_model()
    for name in nao.BODY_JOINTS:
        j = nao.JOINTS[name]
        np.testing.assert_allclose(m.jnt_range[m.joint(name).id], [j.lower, j.upper])
        np.testing.assert_allclose(m.actuator_forcerange[m.actuator(name).id], [-j.effort, j.effort])


def test_starts_standing_on_both_soles() -> None:
    with make_robot("mujoco") as robot:
        assert isinstance(robot, MujocoRobot)
        state = robot.read()
        assert not state.fell
        assert set(robot.floor_contacts()) == {"l_ankle", "r_ankle"}
        weight = nao.TOTAL_MASS * 9.81
        assert sum(state.foot_force_n.values()) == pytest.approx(weight, rel=0.03)
        assert state.foot_force_n["left"] == pytest.approx(weight / 2, rel=0.1)
        assert abs(state.extra["left_sole_height_m"]) < 2e-3
        # with flat soles the torso leans forward by minus the sum of the leg's pitch angles
        lean = -sum(nao.STAND_INIT[f"L{j}Pitch"] for j in ("Hip", "Knee", "Ankle"))
        assert state.torso_angle_y == pytest.approx(lean, abs=0.03)
        np.testing.assert_allclose(
            [state.angles[n] for n in nao.BODY_JOINTS],
            [nao.STAND_INIT[n] for n in nao.BODY_JOINTS],
            atol=0.03,
        )


def test_servos_respect_velocity_limits() -> None:
    """The servo's set-point moves toward the command at the joint's speed limit times
    ``fraction_max_speed`` (NAO's servos), one 10 ms step at a time; the joint follows it."""
    with MujocoRobot() as robot:
        actuator = robot.model.actuator("LShoulderPitch").id
        speed = nao.JOINTS["LShoulderPitch"].velocity
        start = robot.read().angles["LShoulderPitch"]
        for fraction, goal in ((1.0, -1.0), (0.25, 1.4)):
            robot.command({"LShoulderPitch": goal}, fraction_max_speed=fraction)
            previous = float(robot.data.ctrl[actuator])
            for _ in range(5):
                robot.advance(0.01)
                setpoint = float(robot.data.ctrl[actuator])
                assert abs(setpoint - previous) == pytest.approx(speed * fraction * 0.01, rel=1e-9)
                assert (setpoint - previous) * (goal - previous) > 0  # toward the command
                previous = setpoint
            if fraction == 1.0:
                assert start - robot.read().angles["LShoulderPitch"] > 0.1  # the joint followed


def test_falls_when_pushed_over() -> None:
    with MujocoRobot() as robot:
        assert not robot.read().fell
        robot.data.qvel[3] = 8.0  # a hard spin about x: the robot topples sideways
        for _ in range(150):
            robot.advance(0.01)
        state = robot.read()
        assert state.fell
        assert state.extra["tilt_deg"] > 45 or any(
            b not in ("l_ankle", "r_ankle") for b in robot.floor_contacts()
        )


def test_render_png_or_clear_error(tmp_path) -> None:
    with MujocoRobot() as robot:
        try:
            path = robot.render_png(tmp_path / "frame.png")
        except BackendError as exc:
            assert "rendering" in str(exc)
            pytest.skip(f"no offscreen GL here: {exc}")
        assert path.stat().st_size > 1000


def test_encoders_read_the_joint_positions() -> None:
    with MujocoRobot() as robot:
        robot.command({"LKneePitch": 0.9})
        robot.advance(0.2)
        state = robot.read()
        m, d = robot.model, robot.data
        for name in nao.BODY_JOINTS:  # the sensors are read at the start of the last 2 ms step
            qpos = d.qpos[m.jnt_qposadr[m.joint(name).id]]
            assert state.angles[name] == pytest.approx(qpos, abs=nao.JOINTS[name].velocity * 0.002)
        assert state.angles["LKneePitch"] == pytest.approx(0.9, abs=0.05)


def test_frames_dir_writes_pngs_and_viewer_without_display_warns(tmp_path, monkeypatch) -> None:
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    with pytest.warns(UserWarning):
        robot = MujocoRobot(viewer=True, frames_dir=tmp_path, frame_period_s=0.05, settle_s=0.1)
    with robot, warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        robot.advance(0.2)
    frames = sorted(tmp_path.glob("frame_*.png"))
    if not frames:
        assert any("rendering is unavailable" in str(w.message) for w in caught)
        pytest.skip("no offscreen GL here")
    assert len(frames) in (4, 5)  # every 0.05 s over 0.2 s


def test_arm_servo_lag_is_how_far_a_joint_trails_a_ramp() -> None:
    """``arm_servo_lag_s`` (what the controller leads the arms by) is the time an arm joint of
    the simulation trails a command ramping at a constant speed: measured from the physics, as
    the growth of the joint's lag with the ramp's speed at the same angle (gravity's sag is an
    offset that the difference removes)."""
    lags = []
    for speed in (1.0, 3.0):  # [rad/s], within LElbowRoll's limit
        with MujocoRobot() as robot:
            assert 0.005 < robot.arm_servo_lag_s < 0.1
            actuator = robot.model.actuator("LElbowRoll").id
            start, crossing = -1.4, -0.6  # [rad]
            robot.command({"LElbowRoll": start})
            for _ in range(100):
                robot.advance(0.01)
            t = 0.0
            while float(robot.data.ctrl[actuator]) < crossing:
                t += 0.01
                robot.command({"LElbowRoll": start + speed * t})
                robot.advance(0.01)
            lags.append(float(robot.data.ctrl[actuator]) - robot.read().angles["LElbowRoll"])
            expected = robot.arm_servo_lag_s
    measured = (lags[1] - lags[0]) / (3.0 - 1.0)  # [s]
    assert measured == pytest.approx(expected, rel=0.25)


def test_arms_led_by_the_servo_lag_follow_a_fast_motion_closer() -> None:
    """The controller sends the arms' commands ``arm_servo_lag_s`` ahead (``Controller.sendable``):
    on the seed's both-arms motion played 3x faster the MuJoCo arms trail their targets much less
    than with the lead switched off (measured: RMS 21.6 -> 11.6 mm, max 49.8 -> 24.4 mm), and
    every command sent stays within the joint and speed limits."""
    from naoteleop import controller, sources
    from naoteleop.skeleton import Motion

    seed = sources.synthetic("both-arms")
    fast = Motion(seed.joint_names, seed.positions, np.asarray(seed.times) / 3.0, seed.valid, seed.fps * 3.0)
    errors = {}
    for lead in (True, False):
        robot = MujocoRobot()
        if not lead:
            robot.arm_servo_lag_s = 0.0
        log = controller.run(fast, robot, controller.ControllerConfig(solver="dq"))
        metrics = controller.run_metrics(log)
        assert not metrics["fell"]
        assert metrics["limit_violations"] == 0 and metrics["velocity_violations"] == 0
        arms = ("LArm", "RArm")
        e = np.concatenate([np.linalg.norm(log.reached[c] - log.targets[c], axis=1) for c in arms])
        errors[lead] = (float(np.sqrt(np.nanmean(e**2))), float(np.nanmax(e)))
    assert errors[True][0] < 0.7 * errors[False][0]
    assert errors[True][1] < 0.7 * errors[False][1]


def _arm_servo_gaps(feed_forward: bool) -> tuple[np.ndarray, np.ndarray, bool]:
    """The left arm held stretched forward for 2 s, then swung (shoulder pitch and elbow yaw,
    1.5 Hz) for 3 s, through ``Controller.sendable`` with the next posture known: (the joints'
    largest gap [deg] between measured and commanded posture while held, then while swung; the
    robot fell)."""
    from naoteleop.controller import JOINT_NAMES, Controller, ControllerConfig

    config = ControllerConfig(solver="dq")
    robot = MujocoRobot()
    robot.wake_up()
    stiffness = robot.arm_servo_stiffness if feed_forward else 0.0
    ctl = Controller(config, robot.read().angles, True, robot.arm_servo_lag_s, stiffness)
    arm = [JOINT_NAMES.index(n) for n in nao.joint_names("LArm")]
    base = ctl.q.copy()
    base[arm] = [0.0, 0.3, -1.0, -0.3, 0.0]  # [rad] forward, nearly straight

    def posture(k: int) -> np.ndarray:
        q = base.copy()
        if k > 200:
            q[arm[0]] += 0.6 * np.sin(2 * np.pi * 1.5 * k * config.dt)
            q[arm[2]] += 0.5 * np.sin(2 * np.pi * 1.5 * k * config.dt)
        return q

    gaps, sent = [], []
    for k in range(500):
        previous, ctl.q = ctl.q, ctl.safe_command(posture(k))
        upcoming = {"LArm": ctl.q[arm] + posture(k + 1)[arm] - posture(k)[arm]}
        command = ctl.sendable(previous, upcoming)
        sent.append(command)
        robot.command(dict(zip(JOINT_NAMES, command.tolist(), strict=True)))
        robot.advance(config.dt)
        measured = robot.read().angles
        gaps.append([measured[JOINT_NAMES[i]] - ctl.q[i] for i in arm])
    lower = np.array([nao.JOINTS[n].lower for n in JOINT_NAMES])
    upper = np.array([nao.JOINTS[n].upper for n in JOINT_NAMES])
    speed = np.array([nao.JOINTS[n].velocity for n in JOINT_NAMES])
    commands = np.array(sent)
    assert np.all((commands >= lower - 1e-9) & (commands <= upper + 1e-9))
    assert np.all(np.abs(np.diff(commands, axis=0)) <= speed * config.dt + 1e-9)
    gap = np.degrees(np.abs(np.array(gaps)))
    return gap[150:200].max(axis=0), gap[300:].max(axis=0), robot.read().fell


def test_arm_torque_feed_forward_holds_gravity_and_follows_a_swing_closer() -> None:
    """With the servos' stiffness known (``arm_servo_stiffness``), the arm commands carry the
    torque their motion needs over it (``kinematics.chain_torques``): a stretched arm no longer
    sags (measured: shoulder pitch 1.9 -> 0.0 deg) and a 1.5 Hz swing trails its posture by
    less (4.4 -> 1.4 deg); every command within the joint and speed limits."""
    held_ff, swung_ff, fell_ff = _arm_servo_gaps(True)
    held, swung, fell = _arm_servo_gaps(False)
    assert not fell and not fell_ff
    assert held[0] > 1.0, held  # gravity's sag without it
    assert held_ff[0] < 0.1 * held[0], (held_ff, held)
    assert swung_ff[0] < 0.5 * swung[0], (swung_ff, swung)
    assert swung_ff.max() < swung.max(), (swung_ff, swung)
