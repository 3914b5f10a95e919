"""The teleoperation controller: safety (limits, speeds, NaN, tracking loss, stops), the freshest
frame, the feed-forward term, and tracking quality against the retargeted targets."""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np
import pytest

from naoteleop import controller, ik, kinematics, nao, sources
from naoteleop.errors import BackendError, InvalidInputError, UnknownNameError
from naoteleop.robots.base import RobotState
from naoteleop.robots.kinematic import KinematicRobot
from naoteleop.skeleton import Motion

LOWER = np.array([nao.JOINTS[n].lower for n in controller.JOINT_NAMES])
UPPER = np.array([nao.JOINTS[n].upper for n in controller.JOINT_NAMES])
SPEED = np.array([nao.JOINTS[n].velocity for n in controller.JOINT_NAMES])


class RecordingRobot(KinematicRobot):
    """A kinematic NAO that keeps every command it was sent and can fail on cue."""

    def __init__(self, fail_at: int | None = None) -> None:
        super().__init__()
        self.sent: list[dict[str, float]] = []
        self.fail_at = fail_at
        self.closed = False

    def command(self, angles: Mapping[str, float], fraction_max_speed: float = 1.0) -> None:
        if self.fail_at is not None and len(self.sent) >= self.fail_at:
            raise BackendError("lost connection to the test robot")
        self.sent.append(dict(angles))
        super().command(angles, fraction_max_speed)

    def close(self) -> None:
        self.closed = True


def assert_commands_safe(sent: list[dict[str, float]], dt: float) -> None:
    q = np.array([[c[n] for n in controller.JOINT_NAMES] for c in sent])
    assert np.all(np.isfinite(q))
    assert np.all(q >= LOWER) and np.all(q <= UPPER)
    assert np.all(np.abs(np.diff(q, axis=0)) <= SPEED * dt * (1 + 1e-9))
    np.testing.assert_array_equal(
        q[:, controller.JOINT_NAMES.index("LHipYawPitch")], q[:, controller.JOINT_NAMES.index("RHipYawPitch")]
    )


def corrupted(motion: Motion, seed: int) -> Motion:
    """The motion with NaN joints, lost stretches and teleports (jumps no body can make)."""
    rng = np.random.default_rng(seed)
    positions = motion.positions.copy()
    valid = motion.valid.copy()
    n, j, _ = positions.shape
    positions[rng.random((n, j)) < 0.05] = np.nan
    lost = slice(n // 3, n // 3 + int(1.2 * motion.fps))  # 1.2 s with no tracking at all
    valid[lost] = False
    jumps = rng.integers(0, n, size=5)
    positions[jumps, rng.integers(0, j, size=5)] += 3.0  # 3 m in one frame
    positions[np.isnan(positions)] = np.nan
    return Motion(
        motion.joint_names, positions, motion.times, valid & np.isfinite(positions).all(-1), motion.fps
    )


@pytest.mark.parametrize("solver", ["dq", "matrix"])
def test_commands_stay_safe_on_corrupted_input(solver: str) -> None:
    motion = corrupted(sources.synthetic("both-arms"), seed=3)
    robot = RecordingRobot()
    config = controller.ControllerConfig(solver=solver)
    log = controller.run(motion, robot, config)
    assert_commands_safe(robot.sent, config.dt)
    assert log.meta["limit_violations"] == 0 and log.meta["velocity_violations"] == 0
    assert log.meta["eased_ticks"] > 0  # the 1.2 s loss exceeded the 0.5 s timeout
    assert robot.closed
    for chain in nao.CHAINS:
        assert np.all(np.isfinite(log.reached[chain]))
        # a target is logged while tracking, and only then (NaN rows elsewhere)
        finite = np.isfinite(log.targets[chain]).all(axis=1)
        assert np.all(finite | np.isnan(log.targets[chain]).all(axis=1))
        assert 0 < finite.sum() < len(finite)


def test_tracking_loss_holds_then_eases_to_the_safe_posture() -> None:
    motion = sources.synthetic("right-arm-raise")
    valid = motion.valid.copy()
    start = int(np.searchsorted(motion.times, 1.8))  # arm up, then lost for the rest of the clip
    valid[start:] = False
    robot = RecordingRobot()
    log = controller.run(
        motion.replace(valid=valid), robot, controller.ControllerConfig(), controller.RunOptions(tail_s=3.0)
    )
    t_lost = motion.times[start] - motion.times[0]
    i_lost = int(np.searchsorted(log.times, t_lost))
    # tracking goes on for 1.5 frame periods (30 Hz) after the last frame, then within the 0.5 s
    # timeout: hold (the arm's posture, not a step)
    i_hold = int(np.searchsorted(log.times, t_lost + 1.5 / 30.0 + 0.01))
    held = log.commanded[i_hold : i_lost + 40]
    arm = [controller.JOINT_NAMES.index(n) for n in nao.joint_names("RArm")]
    assert np.ptp(held[:, arm], axis=0).max() < 1e-9
    safe = np.array([controller.SAFE_POSTURE[n] for n in controller.JOINT_NAMES])
    distance = np.abs(log.commanded[:, arm] - safe[arm]).max(axis=1)
    assert distance[-1] < 0.5 * distance[i_lost]  # easing toward the safe posture
    final = np.array([robot.sent[-1][n] for n in controller.JOINT_NAMES])
    np.testing.assert_allclose(final, safe, atol=1e-3)  # the run's stop reached it


def test_backend_error_stops_safely_and_is_reported() -> None:
    robot = RecordingRobot(fail_at=120)
    with pytest.raises(BackendError, match="lost connection"):
        controller.run(sources.synthetic("right-arm-raise"), robot, controller.ControllerConfig())
    assert robot.closed


def test_interrupt_eases_to_safety_and_closes() -> None:
    def interrupt(done: int, total: int) -> None:
        if done > 150:
            raise KeyboardInterrupt

    robot = RecordingRobot()
    with pytest.raises(KeyboardInterrupt):
        controller.run(
            sources.synthetic("both-arms"),
            robot,
            controller.ControllerConfig(),
            controller.RunOptions(progress=interrupt),
        )
    assert robot.closed
    safe = np.array([controller.SAFE_POSTURE[n] for n in controller.JOINT_NAMES])
    final = np.array([robot.sent[-1][n] for n in controller.JOINT_NAMES])
    np.testing.assert_allclose(final, safe, atol=1e-3)
    assert_commands_safe(robot.sent, 0.01)


def test_freshest_frame_wins_and_older_ones_are_dropped() -> None:
    fast = sources.synthetic("right-arm-raise", fps=250.0)  # 2.5 frames per 10 ms tick
    log = controller.run(fast, KinematicRobot(), controller.ControllerConfig())
    ticks = len(log.times)
    frames = len(fast)
    used = min(frames, ticks)
    assert log.meta["dropped_frames"] >= frames - used - 2
    assert log.meta["dropped_frames"] > 0.5 * frames


class FrameSpy:
    """A recorder stand-in: the events of each tick, in order (a skeleton write comes first in
    the tick that used a new frame, the joints last)."""

    def __init__(self) -> None:
        self.events: list[tuple[str, float]] = []

    def write_skeleton(self, t_s: float, *args: object) -> None:
        self.events.append(("frame", t_s))

    def write_joints(self, t_s: float, topic: str, *args: object) -> None:
        if topic == "/joint_commands":
            self.events.append(("tick", t_s))

    def write_targets(self, *args: object) -> None: ...

    def write_support(self, *args: object) -> None: ...


def test_each_tick_takes_the_freshest_frame_not_later_than_its_time() -> None:
    rng = np.random.default_rng(5)
    base = sources.synthetic("both-arms", fps=60.0)
    times = 3.0 + np.cumsum(rng.uniform(0.002, 0.03, size=len(base)))  # irregular, not from 0
    spy = FrameSpy()
    options = controller.RunOptions(recorder=spy)
    controller.run(base.replace(times=times), KinematicRobot(), controller.ControllerConfig(), options)
    frame_times = times - times[0]
    pairs = [(a[1], b[1]) for a, b in zip(spy.events, spy.events[1:], strict=False) if a[0] == "frame"]
    assert len(pairs) > 100
    for used, tick in pairs:
        assert used == pytest.approx(frame_times[frame_times <= tick + 1e-9].max(), abs=1e-9)
    ticks_with_frames = {tick for _, tick in pairs}
    all_ticks = [t for kind, t in spy.events if kind == "tick"]
    for tick in all_ticks:  # a tick without a new frame had none newer than the previous one
        if tick not in ticks_with_frames:
            assert not np.any((frame_times > tick - 0.01 + 1e-9) & (frame_times <= tick + 1e-9))


def test_feed_forward_reduces_the_lag() -> None:
    errors = {}
    for ff in (False, True):
        for solver in ("dq", "matrix"):
            config = controller.ControllerConfig(  # the law on line: a clip's plan has no lag
                solver=solver, feed_forward=ff, preset="low", look_ahead=False
            )
            log = controller.run(sources.synthetic("both-arms"), KinematicRobot(), config)
            e = np.linalg.norm(log.reached["RArm"] - log.targets["RArm"], axis=1)
            errors[ff, solver] = float(np.sqrt(np.nanmean(e**2)))
    for solver in ("dq", "matrix"):
        assert errors[True, solver] < 0.7 * errors[False, solver]


@pytest.mark.parametrize("name", ["right-arm-raise", "both-arms"])
def test_dq_tracks_the_seed_arm_motions(name: str) -> None:
    log = controller.run(sources.synthetic(name), KinematicRobot(), controller.ControllerConfig(solver="dq"))
    for chain in nao.CHAINS:
        # the logged reached points are the FK of the measured joints (checked with the DQ FK)
        idx = [controller.JOINT_NAMES.index(n) for n in nao.joint_names(chain)]
        k = len(log.times) // 2
        np.testing.assert_allclose(
            kinematics.fk(chain, log.measured[k, idx], method="dq")[:3, 3], log.reached[chain][k], atol=1e-9
        )
        error = np.linalg.norm(log.reached[chain] - log.targets[chain], axis=1)
        assert np.isfinite(error).mean() > 0.9  # tracked but for the tail after the last frame
        assert np.nanmax(error) < 0.03 and np.sqrt(np.nanmean(error**2)) < 0.01, chain
    if name == "right-arm-raise":
        # against the raw eq. 3.5 target the right hand misses by the 76-degree ShoulderRoll stop
        assert log.meta["imitation_error"]["RArm"]["max_error_m"] > 0.015
        assert log.meta["imitation_error"]["LArm"]["max_error_m"] < 0.005  # the idle arm reaches it


def test_arm_targets_are_the_closest_reachable_points() -> None:
    """The targets the arms are measured against lie where the arm can reach, and no farther
    from the raw retargeted target than an exhaustive sample of the arm's workspace allows."""
    from naoteleop import retarget

    motion = sources.synthetic("right-arm-raise")
    top = int(np.argmax(motion.joint("right_hand")[:, 2]))
    targets = retarget.retarget(motion)
    ctl = controller.Controller(controller.ControllerConfig(), nao.STAND_INIT, has_imu=False)
    ctl.ready_posture(targets.frame(0))
    for i in range(top):  # frame by frame, as the controller sees them (warm starts)
        ctl.reachable(targets.frame(i))
    frame = targets.frame(top)
    reachable = ctl.reachable(frame)
    rng = np.random.default_rng(0)
    lower, upper = nao.limits("RArm")
    samples = np.array([kinematics.fk_matrix("RArm", rng.uniform(lower, upper))[:3, 3] for _ in range(20000)])
    raw = frame.points["RArm"]
    sampled_best = np.min(np.linalg.norm(samples - raw, axis=1))
    assert np.linalg.norm(reachable.points["RArm"] - raw) <= sampled_best + 0.002
    assert sampled_best > 0.005  # this target really is out of the arm's reach (ShoulderRoll limit)


def test_options_are_checked() -> None:
    with pytest.raises(UnknownNameError, match="seed, low"):
        controller.ControllerConfig(preset="fast")
    with pytest.raises(UnknownNameError, match="dq, matrix"):
        controller.ControllerConfig(solver="jacobian")
    with pytest.raises(InvalidInputError, match="rate_hz"):
        controller.ControllerConfig(rate_hz=0.0)
    with pytest.raises(InvalidInputError, match="not finite"):
        controller.Controller(controller.ControllerConfig(), {"LShoulderPitch": float("nan")}, has_imu=False)


def test_tick_never_commands_nan_for_a_nan_measurement() -> None:
    ctl = controller.Controller(controller.ControllerConfig(), nao.STAND_INIT, has_imu=False)
    state = RobotState(time_s=0.0, angles={n: float("nan") for n in nao.BODY_JOINTS})
    command, _ = ctl.tick(0.0, state)
    assert np.all(np.isfinite(command))


def test_a_nan_imu_reading_does_not_stop_the_run() -> None:
    class GlitchyImu(RecordingRobot):
        has_imu = True  # the controller feeds its readings to the balance

        def read(self) -> RobotState:
            state = super().read()
            angle_x = float("nan") if len(self.sent) % 50 == 7 else 0.0
            return RobotState(state.time_s, state.angles, torso_angle_x=angle_x, torso_angle_y=0.0)

    robot = GlitchyImu()
    controller.run(sources.synthetic("left-leg-raise"), robot, controller.ControllerConfig())
    assert_commands_safe(robot.sent, 0.01)


def test_an_empty_motion_is_refused() -> None:
    stand = sources.synthetic("stand")
    empty = Motion(
        stand.joint_names, stand.positions[:0], stand.times[:0], stand.valid[:0], 30.0, "empty.bag"
    )
    assert len(empty) == 0  # the Motion type takes it: the controller must refuse it
    with pytest.raises(InvalidInputError, match=r"empty\.bag: no frames"):
        controller.run(empty, KinematicRobot(), controller.ControllerConfig())


def test_a_failed_wake_up_still_closes_the_robot() -> None:
    class NoWake(RecordingRobot):
        def wake_up(self) -> None:
            raise BackendError("ALMotion.wakeUp failed")

    robot = NoWake()
    with pytest.raises(BackendError, match="wakeUp"):
        controller.run(sources.synthetic("stand"), robot, controller.ControllerConfig())
    assert robot.closed and not robot.sent


def test_stopping_on_one_foot_lands_first_and_does_not_fall() -> None:
    pytest.importorskip("mujoco")
    from naoteleop.robots.mujoco_sim import MujocoRobot

    class Watched(MujocoRobot):
        fell_ever = False
        max_tilt_deg = 0.0
        supports: tuple[str, ...] = ()

        def read(self) -> RobotState:
            state = super().read()
            self.fell_ever = self.fell_ever or state.fell
            self.max_tilt_deg = max(self.max_tilt_deg, float(state.extra["tilt_deg"]))
            return state

    motion = sources.synthetic("left-leg-raise")
    cut = motion[: int(np.searchsorted(motion.times, motion.times[0] + 4.2))]  # in single support
    robot = Watched()
    log = controller.run(cut, robot, controller.ControllerConfig(), controller.RunOptions(tail_s=0.0))
    assert log.support[-1] == "right"  # the input stopped while the robot stood on its right foot
    assert not robot.fell_ever
    assert robot.max_tilt_deg < 10.0


@pytest.mark.parametrize("untracked", [("head",), ("left_knee", "left_foot", "right_knee", "right_foot")])
def test_untracked_head_or_legs_do_not_freeze_the_arms(untracked: tuple[str, ...]) -> None:
    motion = sources.synthetic("right-arm-raise")
    valid = motion.valid.copy()
    for joint in untracked:
        valid[:, motion.index(joint)] = False
    log = controller.run(motion.replace(valid=valid), KinematicRobot(), controller.ControllerConfig())
    roll = log.commanded[:, controller.JOINT_NAMES.index("RShoulderRoll")]
    assert roll.min() < -1.0  # the right arm went up
    error = np.linalg.norm(log.reached["RArm"] - log.targets["RArm"], axis=1)
    assert np.isfinite(error).mean() > 0.8 and np.nanmax(error) < 0.03


def test_metrics_report_the_legs_own_gains() -> None:
    """--gain/--damping set the arms' law; the legs keep the balance's own IK gains, and the metrics
    say both (they reported the arms' gains as the run's)."""
    config = controller.ControllerConfig(solver="dq", gain=4.0, damping=0.02)
    metrics = controller.run_metrics(controller.run(sources.synthetic("stand"), RecordingRobot(), config))
    assert (metrics["gain"], metrics["damping"]) == (4.0, 0.02)
    assert (metrics["leg_gain"], metrics["leg_damping"]) == (ik.DEFAULT_GAIN, ik.DEFAULT_DAMPING)
    wb = controller.ControllerConfig(solver="wb")
    metrics = controller.run_metrics(controller.run(sources.synthetic("stand"), RecordingRobot(), wb))
    assert metrics["leg_gain"] is None and metrics["leg_damping"] is None  # one QP: no leg IK gains
