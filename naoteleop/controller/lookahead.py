"""Look-ahead for a recorded clip: :func:`plan_arms`, the arms' goals of every tick planned before
the run from the whole clip, so that an arm that cannot keep up with the person starts its move
early instead of only arriving late.

A person's hand can move faster than NAO's joints allow (a punch, a swing: 2-4 m/s). An on-line
follower starts to move when its target does, and at the end of a move too fast for it it is
the whole lag behind (the best step the speed limits allow, each tick, ends 90-94 mm behind on
mixamo_arm_swings and lr_punches: ``bench/arm_speed_bound.py``). Knowing the motion ahead, the
arm can split that lag: some of it ahead before the move, the rest behind after it.

The plan (:func:`plan_arms`): a follower of the clip's reachable targets (the controller's own,
:meth:`Controller.reachable`, held from frame to frame over the ticks as the run holds them), run
*backward* in time from the last one, each tick the posture within one tick's joint travel of
the last closest to the target (:func:`follow`). It keeps up where it can and, where it cannot,
it is ahead of the target: it arrives early. Each tick (:func:`aim`) then moves its goal, the
frame's target carried forward as without a plan, :data:`LOOK_AHEAD_LEAD` of the way toward
that early hand (less its first :data:`LOOK_AHEAD_DEADBAND_M`), and the target velocity it feeds
forward toward the early hand's; the tick's law tracks that. Where the arm keeps up the early
hand is on the target and so is the goal; before a move too fast for the arm the goal starts
moving toward it. For a step of height ``h`` (1-D, the arm at its full speed) the goal ramps up
at ``LOOK_AHEAD_LEAD`` of the arm's speed: the arm is ``LOOK_AHEAD_LEAD * h`` ahead when the
step comes and ``(1 - LOOK_AHEAD_LEAD) * h`` behind after it (0.5 halves an isolated step's
error, which no speed-limited motion beats). A person's fast moves come in trains, not isolated
steps, and leading more put the arm off the target in between. Measured (tuning clips,
kinematic backend, dq, arm error max / RMS against the independent reference, mm; lr_punches,
mixamo_arm_swings): on line 74 / 20.9, 87 / 26.2; lead 0.3 62 / 18.1, 77 / 22.6; 0.45 51 / 18.2,
84 / 23.1; 0.6 65 / 19.4, 86 / 27.8 (deadband 10 mm); 0.3 without the deadband 59 / 18.4,
81 / 22.1.

Tried and dropped:

* aiming at the planned point of the frame-held target (not carried forward), with its velocity
  a difference across the frames' steps: kinematic maxima lower (53 and 72 mm above), but the
  MuJoCo NAO's servos trailed the stepped goal, ``make demo``'s both-arms (dq) 7.0 / 16.8 ->
  8.8 / 21.9 mm;
* the midpoint of the backward follower and a forward one as the goal: the greedy forward
  follower was worse than the controller itself (111-144 mm behind on mixamo_arm_swings against
  the controller's 87), and the midpoint of two arm postures in different branches was no
  posture near either.

Only a clip can be planned (a live source has no future); :func:`naoteleop.controller.run` plans
a :class:`~naoteleop.skeleton.Motion` when ``ControllerConfig.look_ahead`` is on and the solver is
``dq`` or ``matrix`` (``wb`` has its own QP; ``naoqi`` moves the arms by the robot's IK).
The logs' targets and the errors stay the reachable targets: the plan is how the arm gets there.
"""

from __future__ import annotations

import math
from collections.abc import Mapping

import numpy as np

from naoteleop import nao, reach
from naoteleop.controller.config import ARM_CHAINS, ControllerConfig
from naoteleop.nao import FloatArray
from naoteleop.skeleton import Motion

LOOK_AHEAD_LEAD = 0.3


"""Each tick's goal moves this fraction of the way toward the early hand (:func:`aim`) ..."""


LOOK_AHEAD_DEADBAND_M = 0.01


"""... of the part of its distance from the target past this [m]: where the arm keeps up the
early hand is within a frame's step of the target, and a goal moved by that made the servos of
the MuJoCo NAO trail the seed's slow arm raises more (``make demo``'s both-arms, dq, max
16.8 -> 18.9 mm; with this 16.7)."""


LOOK_AHEAD_ITERATIONS = 8


"""Iterations of each planned tick's search for the best step (:func:`naoteleop.reach.closest_from`
in the box of one tick's joint travel, as :meth:`Controller.catch_up`)."""


def follow(chain: str, goals: FloatArray, q_start: FloatArray, max_step: FloatArray) -> FloatArray:
    """(K, 3) the hand positions [m, torso frame] of a follower of ``goals`` (K, 3) [m, torso
    frame] from the posture ``q_start`` (n,) [rad]: each tick the posture within ``max_step``
    (n,) [rad] of the last (and within the joint limits) closest to the tick's goal."""
    lower, upper = nao.limits(chain)
    q = np.clip(np.asarray(q_start, dtype=float), lower, upper)
    hands = np.empty((len(goals), 3))
    for k, goal in enumerate(goals):
        low = np.maximum(lower, q - max_step)
        high = np.maximum(np.minimum(upper, q + max_step), low)
        q, hands[k], _ = reach.closest_from(chain, goal, q, LOOK_AHEAD_ITERATIONS, bounds=(low, high))
    return hands


def plan_arm(chain: str, goals: FloatArray, q_last: FloatArray, max_step: FloatArray) -> FloatArray:
    """(K, 3) the early hands [m, torso frame] of one arm for its reachable targets of the ticks
    ``goals`` (K, 3): a backward follower's (:func:`follow` over the reversed ticks, from
    ``q_last`` (n,) [rad], a posture reaching the last goal, at most ``max_step`` (n,) [rad] a
    tick); :func:`aim` takes each tick's goal toward them."""
    goals = np.asarray(goals, dtype=float)
    return np.asarray(follow(chain, goals[::-1], q_last, max_step)[::-1])


def aim(
    goal: FloatArray, velocity: FloatArray, early: FloatArray, k: int, dt: float
) -> tuple[FloatArray, FloatArray]:
    """The goal (3,) [m] and its velocity (3,) [m/s] a tick aims for: the tick's own ``goal`` and
    ``velocity`` (the frame's target carried forward, as without a plan) moved toward the early
    hand of tick ``k`` (``early`` (K, 3), :func:`plan_arm`; the last one past its end) and its
    velocity (a central difference over ``dt`` [s] ticks), by :data:`LOOK_AHEAD_LEAD` of the
    part of their distance past :data:`LOOK_AHEAD_DEADBAND_M`."""
    k = min(max(k, 0), len(early) - 1)
    before, after = max(k - 1, 0), min(k + 1, len(early) - 1)
    early_velocity = (early[after] - early[before]) / (max(after - before, 1) * dt)
    ahead = early[k] - goal
    apart = float(np.linalg.norm(ahead))  # [m]
    if not (math.isfinite(apart) and np.all(np.isfinite(early_velocity))):
        return goal, velocity  # no plan for this tick: the on-line goal
    weight = LOOK_AHEAD_LEAD * max(apart - LOOK_AHEAD_DEADBAND_M, 0.0) / max(apart, 1e-12)
    return goal + weight * ahead, velocity + weight * (early_velocity - velocity)


def tick_goals(
    motion: Motion, config: ControllerConfig, initial_angles: Mapping[str, float], n_ticks: int
) -> tuple[dict[str, FloatArray], dict[str, FloatArray], dict[str, FloatArray]] | None:
    """The arms' reachable targets of every tick, as a run's controller computes them: a planning
    :class:`Controller` (no robot) takes, at tick ``k`` (``k * config.dt`` from the first frame),
    the freshest frame of ``motion`` not later than it, as :func:`naoteleop.controller.run` does,
    its arms kept at their closest points' postures (where the next frame's search starts from in
    a run that keeps up). Returns ({arm: (n_ticks, 3) [m, torso frame]}, {arm: (n,) the posture
    [rad] of the last target}, {arm: (n,) the controller's joint travel [rad] a tick}), or None
    when no frame tracks both arms. Ticks before the first tracked frame take its targets."""
    from naoteleop.controller.tick import Controller

    planner = Controller(config, initial_angles, has_imu=False)
    times = np.asarray(motion.times, dtype=float) - float(motion.times[0])
    goals = {c: np.full((n_ticks, 3), np.nan) for c in ARM_CHAINS}
    next_frame = 0
    for k in range(n_ticks):
        t = k * config.dt
        last = int(np.searchsorted(times, t + 1e-9, side="right")) - 1
        if last >= next_frame:
            planner.observe(t, planner.retargeter.update(motion.frame(last)))
            next_frame = last + 1
            if planner.frame is not None and planner.frame_t == t:
                for chain in ARM_CHAINS:  # the arm at its point: the next search starts there
                    planner.q[planner.slices[chain]] = planner.reach_q[chain]
        if planner.frame is not None:
            for chain in ARM_CHAINS:
                goals[chain][k] = planner.frame.points[chain]
    if planner.frame is None:
        return None
    for chain in ARM_CHAINS:
        tracked = np.all(np.isfinite(goals[chain]), axis=1)
        goals[chain][: int(np.argmax(tracked))] = goals[chain][int(np.argmax(tracked))]
    last_postures = {c: planner.reach_q[c].copy() for c in ARM_CHAINS}
    return goals, last_postures, {c: planner.safety.max_step[planner.slices[c]] for c in ARM_CHAINS}


def plan_arms(
    motion: Motion, config: ControllerConfig, initial_angles: Mapping[str, float], n_ticks: int
) -> dict[str, FloatArray] | None:
    """{arm chain: (n_ticks, 3) early hands [m, torso frame]} of a run of ``motion`` with
    ``config`` from ``initial_angles`` {joint: rad}, tick ``k`` at ``k * config.dt`` from the
    first frame (:func:`plan_arm` on :func:`tick_goals`, each joint moving at most the
    controller's speed limit a tick), or None when no frame tracks both arms."""
    found = tick_goals(motion, config, initial_angles, n_ticks)
    if found is None:
        return None
    goals, last, max_step = found
    return {chain: plan_arm(chain, goals[chain], last[chain], max_step[chain]) for chain in ARM_CHAINS}
