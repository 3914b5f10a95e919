"""The ease to the safe posture (end of a run, tracking loss) is smooth, and the robot stands after it."""

from __future__ import annotations

import numpy as np

from naoteleop import controller, nao, sources
from naoteleop.controller import Controller, ControllerConfig


def test_ease_profile_bounds_speed_and_acceleration_and_arrives_at_rest() -> None:
    config = ControllerConfig()
    start = dict(nao.STAND_INIT)
    start.update(LHipPitch=-0.25, LAnklePitch=-0.45, RShoulderPitch=0.0)  # 0.2 and 1.4 rad away
    ctl = Controller(config, start, has_imu=False)
    dt = config.dt
    commands = [ctl.q.copy()]
    for _ in range(600):
        commands.append(ctl.ease_step())
        if ctl.at_safe_posture():
            break
    q = np.array(commands)
    velocity = np.diff(q, axis=0) / dt
    accel = np.diff(velocity, axis=0) / dt
    assert ctl.at_safe_posture()
    assert np.max(np.abs(velocity)) <= config.ease_speed_rad_s + 1e-9
    # within the limit; a joint's arrival tick snaps its last sub-tick of travel (10 % over at most)
    assert np.max(np.abs(accel)) <= 1.1 * config.ease_accel_rad_s2
    assert abs(velocity[0]).max() <= config.ease_accel_rad_s2 * dt + 1e-9  # starts from rest
    safe = np.array([nao.STAND_INIT[n] for n in controller.JOINT_NAMES])
    travelled = q - safe
    assert np.all(travelled * travelled[0] >= -1e-12)  # no joint overshoots its goal


def test_mujoco_nao_stands_after_the_run_ends() -> None:
    from naoteleop.robots.mujoco_sim import MujocoRobot

    robot = MujocoRobot()
    controller.run(sources.synthetic("both-arms"), robot, ControllerConfig(solver="dq"))
    torso = robot.data.xpos[robot.model.body("torso").id]
    state = robot.read()
    assert not state.fell
    assert torso[2] > 0.28, f"torso at {torso[2]:.3f} m after the stop: the robot fell while easing"
