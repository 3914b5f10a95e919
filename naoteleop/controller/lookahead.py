"""Look-ahead for a recorded clip: :func:`plan_arms`, the arms' goals of every tick planned before
the run from the whole clip, so that an arm that cannot keep up with the person starts its move
early instead of only arriving late.

A person's hand can move faster than NAO's joints allow (a punch, a swing: 2-4 m/s). An on-line
follower starts to move when its target does, and at the end of a move too fast for it it is
the whole lag behind (the best step the speed limits allow, each tick, ends 90-94 mm behind on
mixamo_arm_swings and lr_punches: ``bench/arm_speed_bound.py``). Knowing the motion ahead, the
arm can split that lag: some of it ahead before the move, the rest behind after it.

The plan: a follower of the clip's reachable targets (the controller's own,
:meth:`Controller.reachable`, held from frame to frame over the ticks as the run holds them), run
*backward* in time from the last one, each tick the posture within one tick's joint travel of
the last closest to the target (:func:`follow`). It keeps up where it can and, where it cannot,
it is ahead of the target: it arrives early. Each tick's goal is the target moved
:data:`LOOK_AHEAD_LEAD` of the way toward that follower's hand, and the controller tracks it with
its own law (the target velocity fed forward from the plan). Where the arm keeps up the backward
follower is on the target and the goal is the target; before a fast move the goal starts moving
toward it. For a step of height ``h`` (1-D, the arm at its full speed) the goal ramps up at
``LOOK_AHEAD_LEAD`` of the arm's speed, the arm is ``LOOK_AHEAD_LEAD * h`` ahead when the step
comes and ``(1 - LOOK_AHEAD_LEAD) * h`` behind after it: 0.5 would halve an isolated step's error,
which no speed-limited motion beats. Measured on real motion (tuning clips, kinematic backend,
dq, arm error max / RMS against the independent reference, mm): without the plan lr_punches
74 / 20.9 and mixamo_arm_swings 87 / 26.2; with 0.2: 57 / 18.9 and 71 / 23.8; 0.3: 53 / 19.0
and 72 / 24.0; 0.4: 53 / 20.2 and 71 / 26.1; 0.5: 65 / 21.8 and 73 / 30.0; 0.7: 91 / 26.5 and
86 / 37.6. A person's fast moves come in trains, not isolated steps, and leading more put the
arm off the target in between.

(Tried and dropped: the midpoint of the backward follower and a forward one, each tick, as the
goal: the greedy forward follower was worse than the controller itself, 111-144 mm behind on
mixamo_arm_swings against the controller's 87, and the midpoint of two arm postures in
different branches was no posture near either.)

Only a clip can be planned (a live source has no future); :func:`naoteleop.controller.run` plans
a :class:`~naoteleop.skeleton.Motion` when ``ControllerConfig.look_ahead`` is on and the solver is
``dq`` or ``matrix`` (``wb`` has its own QP; ``naoqi`` moves the arms by the robot's IK).
The logs' targets and the errors stay the reachable targets: the plan is how the arm gets there.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from naoteleop import nao, reach, safety
from naoteleop.controller.config import ARM_CHAINS, JOINT_NAMES, ControllerConfig
from naoteleop.nao import FloatArray
from naoteleop.skeleton import Motion

LOOK_AHEAD_LEAD = 0.3


"""Each tick's planned goal is the reachable target moved this fraction of the way toward the
backward follower's hand (:func:`plan_arm`)."""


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
    """(K, 3) the planned goals [m, torso frame] of one arm for its reachable targets of the
    ticks ``goals`` (K, 3): each moved :data:`LOOK_AHEAD_LEAD` of the way toward the hand of a
    backward follower (:func:`follow` over the reversed ticks, from ``q_last`` (n,) [rad], a
    posture reaching the last goal, at most ``max_step`` (n,) [rad] a tick)."""
    goals = np.asarray(goals, dtype=float)
    backward = follow(chain, goals[::-1], q_last, max_step)[::-1]
    return np.asarray(goals + LOOK_AHEAD_LEAD * (backward - goals))


def tick_goals(
    motion: Motion, config: ControllerConfig, initial_angles: Mapping[str, float], n_ticks: int
) -> tuple[dict[str, FloatArray], dict[str, FloatArray]] | None:
    """The arms' reachable targets of every tick, as a run's controller computes them: a planning
    :class:`Controller` (no robot) takes, at tick ``k`` (``k * config.dt`` from the first frame),
    the freshest frame of ``motion`` not later than it, as :func:`naoteleop.controller.run` does,
    its arms kept at their closest points' postures (where the next frame's search starts from in
    a run that keeps up). Returns ({arm: (n_ticks, 3) [m, torso frame]}, {arm: (n,) the posture
    [rad] of the last target}), or None when no frame tracks both arms. Ticks before the first
    tracked frame take its targets."""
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
    return goals, {c: planner.reach_q[c].copy() for c in ARM_CHAINS}


def plan_arms(
    motion: Motion, config: ControllerConfig, initial_angles: Mapping[str, float], n_ticks: int
) -> dict[str, FloatArray] | None:
    """{arm chain: (n_ticks, 3) planned goals [m, torso frame]} of a run of ``motion`` with
    ``config`` from ``initial_angles`` {joint: rad}, tick ``k`` at ``k * config.dt`` from the
    first frame (:func:`plan_arm` on :func:`tick_goals`, each joint moving at most the
    controller's speed limit a tick), or None when no frame tracks both arms."""
    found = tick_goals(motion, config, initial_angles, n_ticks)
    if found is None:
        return None
    goals, last = found
    layer = safety.SafetyLayer(JOINT_NAMES, config.dt, config.velocity_fraction)
    index = {n: i for i, n in enumerate(JOINT_NAMES)}
    plan = {}
    for chain in ARM_CHAINS:
        max_step = layer.max_step[[index[n] for n in nao.joint_names(chain)]]
        plan[chain] = plan_arm(chain, goals[chain], last[chain], max_step)
    return plan
