"""The ease to the safe posture (end of a run, tracking loss) is smooth, and the robot stands after it."""

from __future__ import annotations

from typing import Any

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


def _shoved_run(phase: str) -> tuple[dict[str, Any], float]:
    """both-arms on MuJoCo with a 30 N sideways push on the torso during ``phase`` (``"ready"``:
    before the first tick; ``"stop"``: after the last): (metrics, the torso's tilt [deg] at the
    end, from MuJoCo's own body pose)."""
    import math

    from naoteleop.robots.mujoco_sim import MujocoRobot

    motion = sources.synthetic("both-arms")
    times = np.asarray(motion.times) - float(motion.times[0])
    options = controller.RunOptions()
    n_ticks = math.floor((times[-1] + options.tail_s) / ControllerConfig().dt) + 1

    class Shoved(MujocoRobot):
        ticks = 0

        def advance(self, dt: float) -> None:
            now = "ready" if self.ticks == 0 else "stop" if self.ticks >= n_ticks else "track"
            torso = self.model.body("torso").id
            self.data.xfrc_applied[torso, :3] = (0.0, 30.0, 0.0) if now == phase else (0.0, 0.0, 0.0)
            super().advance(dt)

    robot = Shoved()

    def count(_: controller.TickEvent) -> None:
        robot.ticks += 1

    options.on_tick = count
    log = controller.run(motion, robot, ControllerConfig(solver="dq"), options)
    R = robot.data.xmat[robot.model.body("torso").id].reshape(3, 3)
    return controller.run_metrics(log), float(np.degrees(np.arccos(np.clip(R[2, 2], -1.0, 1.0))))


def test_a_fall_while_getting_ready_or_stopping_counts() -> None:
    """A shove during the ready phase or during the stop's ease makes the MuJoCo NAO fall (its
    own torso height says so); the run says fell: true, names the phase, and the CLI's exit
    status is 3 (before, the stop phase was never looked at: fell false, exit 0)."""
    from naoteleop import cli

    for phase in ("ready", "stop"):
        metrics, tilt_deg = _shoved_run(phase)
        assert tilt_deg > 40.0, f"{phase}: the shove did not tip the robot over (tilt {tilt_deg:.0f} deg)"
        assert metrics["fell"] is True, phase
        assert metrics["fall_phase"] == phase
        assert cli.runs.fall_status(metrics) == cli.FELL_STATUS


def test_every_solver_gets_ready_at_the_first_frame() -> None:
    """The ready phase takes the first frame's arm posture with every solver, so tracking starts
    without a jump: at the first tick the hands (FK of the commanded angles) are within 15 mm of
    their targets. (The smooth ease restarted from rest on every tick of the wb solver, whose QP
    never returns the eased posture exactly: its arms crept 0.1 rad in the 4 s ready phase and the
    first tick was 108 mm off.)"""
    from naoteleop import kinematics
    from naoteleop.robots import make_robot

    motion = sources.synthetic("right-arm-raise")
    for solver in ("dq", "matrix", "wb"):
        log = controller.run(motion, make_robot("kinematic"), ControllerConfig(solver=solver))  # type: ignore[arg-type]
        index = {n: i for i, n in enumerate(log.joint_names)}
        for chain in ("LArm", "RArm"):
            q = log.commanded[0, [index[n] for n in nao.joint_names(chain)]]
            hand = kinematics.fk_matrix(chain, q)[:3, 3]
            error_mm = 1000 * float(np.linalg.norm(hand - log.targets[chain][0]))
            assert error_mm < 15.0, f"{solver} {chain}: {error_mm:.0f} mm at the first tick"
