"""Real human motion, followed safely (issue 9): falls end the run with exit status 3, the corpus
is what bench/make_corpus.py builds, support and arm targets on fast real motion."""

from __future__ import annotations

import functools
import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from naoteleop import cli, controller, ik, kinematics, nao
from naoteleop.reach import ArmReach
from naoteleop.retarget import Retargeter
from naoteleop.robots.base import make_robot
from naoteleop.skeleton import Motion
from naoteleop.sources import load

ROOT = Path(__file__).resolve().parents[1]
CORPUS = ROOT / "data" / "corpus"
ARMS = ("LArm", "RArm")


def test_forced_fall_exits_3_with_fell_true(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """The balance switched off on a leg raise that needs it: the MuJoCo NAO falls over; the run
    stops with exit status 3, one line on stderr, and metrics.json says fell: true."""
    status = cli.main(
        [
            "run",
            "--source",
            "synthetic:left-leg-raise",
            "--backend",
            "mujoco",
            "--no-balance",
            "--out",
            str(tmp_path),
        ]
    )
    err = capsys.readouterr().err.strip().splitlines()
    assert status == 3
    assert len(err) == 1 and err[0].startswith("naoteleop: the robot fell at t = "), err
    metrics = json.loads((tmp_path / "metrics.json").read_text())
    assert metrics["fell"] is True and metrics["fell_at_s"] < 7.5


def test_corpus_index_matches_the_files() -> None:
    index = json.loads((CORPUS / "corpus.json").read_text())["clips"]
    assert len(index) >= 11 and len({c["rig"] for c in index}) >= 4
    assert any(c["held_out"] for c in index)
    for clip in index:
        assert (CORPUS / clip["file"]).is_file(), clip["file"]


FAST_EXCERPTS = (("mixamo_tpose_131_03", 0.0, 4.0), ("mixamo_arm_swings", 1.0, 2.5))
_REFERENCE: dict[tuple[str, bytes], np.ndarray] = {}


def _reference(chain: str, targets: np.ndarray) -> np.ndarray:
    """(N, 3) the independent reference's closest reachable points of (N, 3) raw targets (each
    point computed once per test session: both reference tests see the same raw targets)."""
    import reach_reference as reference

    out = np.empty_like(targets)
    for i, x in enumerate(targets):
        key = (chain, np.round(x, 12).tobytes())
        if key not in _REFERENCE:
            _REFERENCE[key] = reference.closest_reachable(chain, x)
        out[i] = _REFERENCE[key]
    return out


def _excerpt(clip: str, start_s: float, end_s: float) -> Motion:
    motion = load(CORPUS / f"{clip}.bvh")
    keep = (motion.times >= start_s) & (motion.times < end_s)
    first = int(np.argmax(keep))
    return motion[first : first + int(keep.sum())]


def test_arm_targets_match_the_independent_reference() -> None:
    """Fast real motion (a T-pose start, then arms raised; straight arms swung at 1.5 Hz), fed
    frame by frame through the retargeting and :class:`naoteleop.reach.ArmReach`: every frame's
    arm target against the closest reachable point of the independent reference (URDF kinematics,
    a dense joint grid refined by scipy's least_squares from several starts): within 5 mm on at
    least 99 % of the arm-frames (and within 30 mm on all), and no step of more than 30 mm where
    the raw target moved less. A target the reference did not find counts as correct only if it
    is at least as close to the raw target and the controller's posture reaches it by the URDF's
    kinematics."""
    import reach_reference as reference

    good_frames, all_frames, unreachable = 0, 0, 0
    for clip, start_s, end_s in FAST_EXCERPTS:
        motion = _excerpt(clip, start_s, end_s)
        retargeter = Retargeter()
        reach = ArmReach(q={c: ik.default_start(c) for c in ARMS})
        first_targets = retargeter.update(motion.frame(0))
        for c in ARMS:  # the ready phase: the first frame's closest point
            reach.point[c], _ = reach.closest(c, first_targets.points[c])
            reach.raw[c] = first_targets.points[c].copy()
        retargeter.reset()
        ours: dict[str, list[np.ndarray]] = {c: [] for c in ARMS}
        postures: dict[str, list[np.ndarray]] = {c: [] for c in ARMS}
        raw: dict[str, list[np.ndarray]] = {c: [] for c in ARMS}
        for frame in motion.frames():
            targets = retargeter.update(frame)
            points, _ = reach.update(frame.time, targets.points)
            for c in ARMS:
                ours[c].append(points[c].copy())
                postures[c].append(reach.q[c].copy())
                raw[c].append(targets.points[c].copy())
        for c in ARMS:
            P, R = np.array(ours[c]), np.array(raw[c])
            ref = _reference(c, R)
            unreachable += int(np.sum(np.linalg.norm(R - ref, axis=1) > 0.005))
            error = np.linalg.norm(P - ref, axis=1)
            reached = np.linalg.norm(reference.gripper_positions(c, np.array(postures[c])) - P, axis=1) < 1e-6
            closer = np.linalg.norm(P - R, axis=1) <= np.linalg.norm(ref - R, axis=1)
            good = (error < 0.005) | (reached & closer)
            assert np.all(error[~good] < 0.03), (clip, c, np.nonzero(~good)[0], error[~good])
            good_frames += int(np.sum(good))
            all_frames += len(good)
            step = np.linalg.norm(np.diff(P, axis=0), axis=1)
            raw_step = np.linalg.norm(np.diff(R, axis=0), axis=1)
            assert not np.any((step > 0.03) & (raw_step < 0.03)), (clip, c)
    assert good_frames >= 0.99 * all_frames, (good_frames, all_frames)
    assert unreachable > 20  # the clips do leave the workspace: the search is exercised


def test_a_straight_arm_just_short_of_its_target_searches_no_table(monkeypatch: pytest.MonkeyPatch) -> None:
    """An arm hanging straight, its target 0.9 mm beyond its reach (every frame of a person
    standing with straight arms): ArmReach solves from the warm start and the arm's posture only
    (the table's searches cost 20 ms an arm), and its point is the independent reference's. A
    target 80 mm beyond reach, where the local solutions miss by more than 2 mm, still searches
    the table, and again once it moved more than 20 mm since."""
    from naoteleop import reach

    calls: list[int] = []
    local_search = reach.closest_from

    def counted(*args: object, **kwargs: object) -> tuple[np.ndarray, np.ndarray, float]:
        calls.append(1)
        return local_search(*args, **kwargs)  # type: ignore[arg-type]

    _, upper = nao.limits("LArm")
    hanging = np.array([1.45, 0.1, -1.0, float(upper[3]), 0.0])  # ElbowRoll at its straight limit
    frames = kinematics.joint_frames("LArm", hanging)
    shoulder, hand = frames[0, :3, 3], frames[-1, :3, 3]
    outward = (hand - shoulder) / np.linalg.norm(hand - shoulder)
    beyond = hand + 0.0025 * outward  # the shoulder point is not the reach sphere's centre
    miss = reach.closest_from("LArm", beyond, hanging)[2]
    assert 2e-4 < miss < 2e-3  # out of reach, by less than ArmReach.table_gap_m
    arm = ArmReach(q={c: ik.default_start(c) for c in ARMS})
    arm.closest("LArm", beyond, prefer=hanging)  # the first frame may search the table
    monkeypatch.setattr(reach, "closest_from", counted)
    for k in range(5):  # the person stands still: the target moves by a tenth of a millimetre
        target = beyond + np.array([0.0, 1e-4 * k, 0.0])
        point, _ = arm.closest("LArm", target, prefer=hanging)
        assert np.linalg.norm(point - _reference("LArm", target[None])[0]) < 1e-3
    assert len(calls) <= 2 * 5, len(calls)
    far = hand + 0.08 * outward
    for k, moved in enumerate((0.0, 1e-4, 2e-4, 0.025)):
        calls.clear()
        target = far + np.array([0.0, 0.0, moved])
        point, _ = arm.closest("LArm", target, prefer=hanging)
        assert np.linalg.norm(point - _reference("LArm", target[None])[0]) < 5e-3
        # searched again only once the target moved more than table_move_m (20 mm) since
        assert (len(calls) > 2) == (k in (0, 3)), (k, len(calls))


def _record_targets(
    points: dict[str, dict[float, np.ndarray]],
    raw: dict[str, dict[float, np.ndarray]],
    event: controller.TickEvent,
) -> None:
    """Each tracked frame's arm targets ({chain: {frame time: (3,)}}) and raw targets, from a tick."""
    frame = event.controller.frame
    if frame is not None and event.info.mode == "track":
        for c in ARMS:
            points[c][frame.time] = frame.points[c].copy()
            raw[c][frame.time] = event.controller.raw_points[c].copy()


def test_controller_arm_targets_match_the_independent_reference() -> None:
    """The same excerpts run by the controller (kinematic backend, dq): every frame's arm target
    (:meth:`Controller.reachable`: ArmReach from the arm's own posture, its basin kept unless
    another is 15 mm closer) against the independent reference: within 5 mm on at least 99 % of
    the arm-frames, and no step of more than 30 mm in a frame where the raw target moved less."""
    good_frames, all_frames = 0, 0
    for clip, start_s, end_s in FAST_EXCERPTS:
        points: dict[str, dict[float, np.ndarray]] = {c: {} for c in ARMS}
        raw: dict[str, dict[float, np.ndarray]] = {c: {} for c in ARMS}
        record = functools.partial(_record_targets, points, raw)
        options = controller.RunOptions(on_tick=record)
        controller.run(
            _excerpt(clip, start_s, end_s), make_robot("kinematic"), controller.ControllerConfig(), options
        )
        for c in ARMS:
            times = sorted(points[c])
            P = np.array([points[c][t] for t in times])
            R = np.array([raw[c][t] for t in times])
            error = np.linalg.norm(P - _reference(c, R), axis=1)
            good_frames += int(np.sum(error < 0.005))
            all_frames += len(error)
            step = np.linalg.norm(np.diff(P, axis=0), axis=1)
            raw_step = np.linalg.norm(np.diff(R, axis=0), axis=1)
            assert not np.any((step > 0.03) & (raw_step < 0.03)), (clip, c, step[raw_step < 0.03].max())
    assert all_frames > 600
    assert good_frames >= 0.99 * all_frames, (good_frames, all_frames)


def _arm_errors_against_reference(
    motion: Motion, config: controller.ControllerConfig
) -> tuple[float, np.ndarray]:
    """(the right arm's largest error [m] against the independent reference over the tracking
    ticks, the (N, 5) right-arm commands [rad]) of ``motion`` run on the kinematic backend."""
    from naoteleop import retarget

    log = controller.run(motion, make_robot("kinematic"), config)
    assert log.stride == 1
    raw = retarget.retarget(motion).points["RArm"]
    frame_times = np.asarray(motion.times) - float(motion.times[0])
    frame = np.clip(np.searchsorted(frame_times, log.times + 1e-9, side="right") - 1, 0, len(raw) - 1)
    tracking = np.all(np.isfinite(log.targets["RArm"]), axis=1)
    reference = _reference("RArm", raw)[frame]
    error = np.linalg.norm(log.reached["RArm"] - reference, axis=1)[tracking]
    arm = [log.joint_names.index(n) for n in nao.joint_names("RArm")]
    return float(error.max()), log.commanded[:, arm]


def _assert_within_urdf_speeds(commands: np.ndarray) -> None:
    """Every step of the (N, 5) right-arm commands [rad], 0.01 s apart, within the URDF's
    velocity limits."""
    import urdf_reference as urdf

    joints, _ = urdf.load()
    speed = np.array([joints[n].velocity for n in nao.joint_names("RArm")])  # [rad/s], URDF's
    assert np.all(np.abs(np.diff(commands, axis=0)) <= speed * 0.01 + 1e-9)


def test_an_arm_far_behind_takes_the_best_step_its_speed_limits_allow() -> None:
    """CMU 131_03 at 1.2-2.6 s: the right arm, fully bent in the corner of its ShoulderPitch,
    ShoulderRoll and ElbowRoll limits, is asked to reach up and out within 0.15 s. Against the
    independent reference, the seed's law alone (``catch_up_m=0``) falls more than 150 mm behind;
    with the catch-up step (the default) the arm stays within 75 mm (the capture-point safety
    slows the arms' motion toward the sole's edge in this hop: without the balance, 59 mm), and
    every command step is within the URDF's velocity limits."""
    motion = _excerpt("cmu_131_03", 1.2, 2.6)
    on_line = controller.ControllerConfig(look_ahead=False)  # the tick's own step, no plan
    law_alone, _ = _arm_errors_against_reference(motion, replace(on_line, catch_up_m=0.0))
    caught_up, commands = _arm_errors_against_reference(motion, on_line)
    assert law_alone > 0.15, law_alone
    assert caught_up < 0.075, caught_up
    _assert_within_urdf_speeds(commands)


def test_look_ahead_starts_a_punch_too_fast_for_the_arm_early() -> None:
    """lr_punches at 4-6 s (another rig, punches at 2-4 m/s): on line, the right arm ends a punch
    more than 75 mm behind the independent reference; planned with the clip in view
    (:mod:`naoteleop.controller.lookahead`, the default for a clip), within 60 mm, and every
    command step still within the URDF's velocity limits."""
    motion = _excerpt("lr_punches", 4.0, 6.0)
    on_line, _ = _arm_errors_against_reference(motion, controller.ControllerConfig(look_ahead=False))
    planned, commands = _arm_errors_against_reference(motion, controller.ControllerConfig())
    assert on_line > 0.075, on_line
    assert planned < 0.06, planned
    _assert_within_urdf_speeds(commands)


def test_the_look_ahead_plan_splits_a_step_too_fast_for_the_arm_and_keeps_the_limits() -> None:
    """:func:`lookahead.optimise` on a step of the right hand's target between two postures'
    hands (URDF kinematics) too far apart for one tick. Every planned step is within the
    speed limit, every joint's torque (what the motion needs, ``kinematics.chain_torques``, which
    matches MuJoCo's inverse dynamics, plus the joint friction's) within its limit, and every
    posture within the joint limits; far from the step the planned hand
    is on the target; before the step it has already left the first point (it starts early);
    its largest error is at most 0.7 of an on-line follower's (each tick the posture within the
    speed limits closest to the target: scipy's least squares on the URDF's kinematics, the
    best an arm that does not know the future can do). A tick without a target is held, never
    a NaN."""
    import reach_reference as ref
    from scipy.optimize import least_squares

    from naoteleop.controller import lookahead

    q_a = np.array([1.2, -0.3, 0.5, 0.6, 0.0])
    q_b = np.array([-0.6, -0.9, 1.2, 1.0, 0.4])
    a, b = (ref.gripper_positions("RArm", q)[0] for q in (q_a, q_b))
    goals = np.vstack([np.tile(a, (100, 1)), np.tile(b, (100, 1))])
    max_step = np.full(5, 0.05)  # [rad] a tick
    friction = 0.05  # [N m s/rad]
    planned = lookahead.optimise("RArm", goals, q_a, max_step, 0.01, joint_damping=friction)
    assert planned.shape == (200, 5)
    lower, upper = nao.limits("RArm")
    assert np.all((planned >= lower - 1e-12) & (planned <= upper + 1e-12))
    assert np.all(np.abs(np.diff(np.vstack([q_a, planned]), axis=0)) <= max_step + 1e-12)
    # every joint's torque within its limit (5 %: the QP takes the inertias, gravity and the other
    # joints' pull at the first guess of its window)
    series = np.vstack([q_a, q_a, planned])
    torque = kinematics.chain_torques("RArm", series, 0.01) + friction * np.diff(series, axis=0)[1:] / 0.01
    effort = np.array([nao.JOINTS[j].effort for j in nao.joint_names("RArm")])
    worst = np.max(np.abs(torque) / effort, axis=0)
    assert np.all(worst <= 1.05 * lookahead.PLAN_TORQUE_FRACTION), worst
    hands = ref.gripper_positions("RArm", planned)
    error = np.linalg.norm(hands - goals, axis=1)
    assert error[:40].max() < 1e-3 and error[150:].max() < 1e-3, (error[:40].max(), error[150:].max())
    assert np.linalg.norm(hands[99] - a) > 0.05
    path = ref.arm_path("RArm")
    q, on_line = q_a.copy(), []
    for goal in goals:
        lo = np.maximum(path.lower, q - max_step)
        hi = np.maximum(np.minimum(path.upper, q + max_step), lo + 1e-12)
        q = least_squares(
            lambda x, g=goal: ref.gripper_positions("RArm", x)[0] - g, np.clip(q, lo, hi),
            jac=lambda x: ref.gripper_jacobian("RArm", x), bounds=(lo, hi), xtol=1e-10, ftol=1e-10,
        ).x  # fmt: skip
        on_line.append(np.linalg.norm(ref.gripper_positions("RArm", q)[0] - goal))
    assert error.max() < 0.7 * max(on_line), (error.max(), max(on_line))
    gap = goals.copy()
    gap[120:130] = np.nan  # no target for 0.1 s: the plan holds the last one
    held = lookahead.optimise("RArm", gap, q_a, max_step, 0.01)
    assert np.all(np.isfinite(held))
    assert np.all(np.abs(np.diff(np.vstack([q_a, held]), axis=0)) <= max_step + 1e-12)


def test_the_capture_safety_slows_only_the_arm_motion_that_moves_the_com_toward_the_edge() -> None:
    """``Controller.slow_arms_toward`` against the whole-body CoM itself (``kinematics.com`` at
    the two postures, not the CoM Jacobian the method uses): an arm step that moves the CoM along
    the direction keeps 20 % of that motion and changes less than slowing the whole step to 20 %
    would; a step that moves the CoM away, and the legs' and head's entries, are left as they
    are."""
    rng = np.random.default_rng(7)
    start = dict(nao.STAND_INIT)
    for chain in ("LArm", "RArm"):
        lower, upper = nao.limits(chain)
        start.update(zip(nao.joint_names(chain), rng.uniform(lower + 0.2, upper - 0.2), strict=True))
    ctl = controller.Controller(controller.ControllerConfig(), start, has_imu=False)
    arms = np.concatenate([ctl.slices[c] for c in ("LArm", "RArm")])
    others = np.setdiff1d(np.arange(len(ctl.q)), arms)

    def com(q: np.ndarray) -> np.ndarray:
        return kinematics.com(dict(zip(controller.JOINT_NAMES, q.tolist(), strict=True)))

    direction = np.array([0.6, -0.8, 0.0])  # torso frame, unit
    toward = away = 0
    for _ in range(40):
        step = np.zeros(len(ctl.q))
        step[arms] = rng.uniform(-0.005, 0.005, len(arms))  # [rad], half a tick at full speed
        desired = ctl.q + step
        slowed = desired.copy()
        ctl.slow_arms_toward(slowed, direction, 0.2)
        moved = com(desired) - com(ctl.q)  # [m]
        before, after = float(direction @ moved), float(direction @ (com(slowed) - com(ctl.q)))
        assert np.array_equal(slowed[others], desired[others])
        if before > 1e-7:
            # to first order in the step: within 2 % of the CoM's whole motion
            assert abs(after - 0.2 * before) < 0.02 * np.linalg.norm(moved), (before, after)
            assert np.linalg.norm(slowed - desired) < 0.8 * np.linalg.norm(step)
            toward += 1
        elif before < -1e-7:
            assert np.array_equal(slowed, desired)
            away += 1
    assert toward >= 10 and away >= 10, (toward, away)
