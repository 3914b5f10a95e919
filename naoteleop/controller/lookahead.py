"""Look-ahead for a recorded clip: :func:`plan_arms`, the arms' joint motion of every tick planned
before the run from the whole clip, so that an arm that cannot keep up with the person starts its
move early instead of only arriving late.

A person's hand can move faster than NAO's joints allow (a punch, a swing: 2-4 m/s). An on-line
follower starts to move when its target does, and at the end of a move too fast for it it is
the whole lag behind (the best step the speed limits allow, each tick, ends 90-94 mm behind on
mixamo_arm_swings and lr_punches: ``bench/arm_speed_bound.py``). Knowing the motion ahead, the
arm can split that lag: some of it ahead before the move, the rest behind after it.

The plan (:func:`optimise`) is a trajectory optimisation in joint space: the postures of every
tick that minimise the sum over the ticks of the hand's squared distance from the tick's
reachable target (the controller's own, :meth:`Controller.reachable`, held from frame to frame
over the ticks as the run holds them, :func:`tick_goals`), plus small costs on the joints' steps
and their changes, with every step within the joints' speed limits (the safety layer's, a tick)
and every posture within the joint limits. It is solved in overlapping windows of 0.3 s
(receding horizon), each by a few Gauss-Newton iterations whose QP (DAQP, the ``wb`` solver's)
keeps the limits exactly. On a robot with a body, each joint's torque is limited too: what the
motion needs (the arm's inverse dynamics, :func:`naoteleop.kinematics.chain_torques`: gravity,
the joint-space inertia times the accelerations, the velocity terms) plus the joint's friction,
within its torque limit (:data:`PLAN_TORQUE_FRACTION`). Where the arm keeps up, the planned hand
is on the target; before a move too fast for it, the arm starts early.

The run's arms then follow the planned postures (:meth:`ArmPlan.command`; the safety layer, the
capture-point slowing and the servo lead apply as to any command), except while the torso rocks
(:meth:`Controller.rocking`): then the solver's law moves them toward the tick's target, slowed
by the tilt safety as without a plan, and the arm rejoins the plan after. Following the planned
*hands* with the seed's law instead measured worse: the law resolves the arm's redundancy by its
own pseudo-inverse, which leaves the plan's joint path, so that the speed limits bind elsewhere
(kinematic, dq, arm error max vs the independent reference, mm, in diagnostic runs while this
plan was built: mixamo_arm_swings 77 on the plan's hands, 55 with the law's null space pulled
onto the plan's postures, 36 on the postures). So on a
clip the solver's law (``dq``/``matrix``) moves the legs and a live source's arms, not a clip's
arms (``--no-look-ahead`` gives the law on line).

Tried and dropped:

* (before this plan) a greedy follower run backward in time from the last target, the goal moved
  0.3 of the way toward its early hand: kinematic maxima 62 (lr_punches) and 77 mm
  (mixamo_arm_swings), against 41 and 27 with this plan (``bench/real_motion.py``); aiming
  fully at it, 128 on lr_punches (the early hand is itself far from the target);
* a minimax cost (the largest error of a window, as an epigraph variable, or iteratively
  reweighted squares): the receding windows then traded ticks already kept for the window's
  peak, lr_punches 57-103 mm against 65 for squares (the plan's own hands); the whole clip at
  once (OSQP, squares) did no better than the windows (66 / 51 mm on lr_punches' arms, against
  65 / 51);
* a fourth-power term beside the squares (``|e|^4 / (20 mm)^2``, Gauss-Newton on ``e |e|``):
  the corpus' kinematic maxima fell (``bench/real_motion.py``: lr_punches 35 mm, the held-out
  clips 42 and 53), but mixamo_arm_swings rose from 36 to 109 mm: without a test that a step
  lowers the cost, an iteration went to a worse minimum;
* (diagnostic runs, MuJoCo, dq) a soft bound in the QP on each arm's shift of the ZMP by its
  acceleration: 5 to 30 mm cut the rocking but cost tracking (kinematic mixamo_01_01_fast 82 mm
  at 5 mm), and whether the robot fell was not monotonic in the bound; the balance now moves the
  torso against the arms instead (``Balancer(momentum_gain)``);
* windows of 40 ticks: closer plans (mixamo_arm_swings 64 -> 33 mm of the plan's own error with
  torque limits), but MuJoCo lr_punches 85 -> 90 mm, for 1.5 times the planning time.

Only a clip can be planned (a live source has no future); :func:`naoteleop.controller.run` plans
a :class:`~naoteleop.skeleton.Motion` when ``ControllerConfig.look_ahead`` is on and the solver is
``dq`` or ``matrix`` (``wb`` has its own QP; ``naoqi`` moves the arms by the robot's IK).
The logs' targets and the errors stay the reachable targets: the plan is how the arm gets there.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from functools import cache

import numpy as np

from naoteleop import kinematics, nao, reach
from naoteleop.controller.config import ARM_CHAINS, ControllerConfig
from naoteleop.nao import FloatArray
from naoteleop.skeleton import Motion

LOOK_AHEAD_ITERATIONS = 8
"""Iterations of the greedy follower's search for each tick's best step (:func:`follow`:
:func:`naoteleop.reach.closest_from` in the box of one tick's joint travel), the plan's first
guess of the ticks each window adds."""
PLAN_REJOIN_PER_S = 10.0
"""Rate [1/s] at which an arm off its plan returns to it (:meth:`ArmPlan.command`)."""
PLAN_WINDOW = 30
"""Ticks of each window of the plan's optimisation (:func:`optimise`): 0.3 s at 100 Hz."""
PLAN_COMMIT = 10
"""Ticks of each window kept before the next window starts from the last of them."""
PLAN_ITERATIONS = 3
"""Gauss-Newton iterations (one QP each) per window without torque limits (the kinematic NAO).
With 6, its mixamo_arm_swings arm max rose from 36 to 109 mm (``bench/real_motion.py``): no
test that a step lowers the cost, and an iteration went to a worse minimum."""
PLAN_TORQUE_ITERATIONS = 6
"""Gauss-Newton iterations per window with torque limits. Those are linear about each iterate;
with 3 iterations a plan's torque still passed a limit by up to 23 % (the last step moved the
motion away from where its rows were taken), with 6 by at most 2 %
(``test_the_look_ahead_plan_splits_a_step_too_fast_for_the_arm_and_keeps_the_limits``)."""
PLAN_TRUST_RAD = 0.3
"""Largest change [rad] of any joint of any tick in one iteration (the linearisation's trust)."""
PLAN_SPEED_WEIGHT = 1e-4
"""Weight [m^2/rad^2] of each tick's squared joint step in the plan's cost (beside its squared
hand error [m^2]): among equally close motions, the one with the least joint travel."""
PLAN_ACCEL_WEIGHT = 1e-3
"""Weight [m^2/rad^2] of each tick's squared change of joint step: a smooth motion."""
PLAN_TORQUE_FRACTION = 1.0
"""Each planned joint's torque stays within this fraction of its torque limit (the URDF's
effort): what the motion needs, gravity and the other joints' pull included, plus the joint's
friction (:func:`_torque_rows`). The MuJoCo NAO's servos saturate at that torque: a plan that asked
more (only the speed limits bound) left the arm behind its command (lr_punches' first punch:
133 mm measured against 43 at the command). Diagnostic runs, MuJoCo, dq, with the balance's arm
momentum compensation and without the tilt safety's slowing, arm max [mm] on
mixamo_arm_swings (when the limit was each joint's inertia times its acceleration only): none
75, 1.0 60, 0.7 54, 0.5 130 (a worse local minimum: 109 in the kinematic run too)."""


def follow(chain: str, goals: FloatArray, q_start: FloatArray, max_step: FloatArray) -> FloatArray:
    """(K, n) the postures [rad] of a follower of ``goals`` (K, 3) [m, torso frame] from the
    posture ``q_start`` (n,) [rad]: each tick the posture within ``max_step`` (n,) [rad] of the
    last (and within the joint limits) closest to the tick's goal."""
    lower, upper = nao.limits(chain)
    q = np.clip(np.asarray(q_start, dtype=float), lower, upper)
    postures = np.empty((len(goals), len(q)))
    for k, goal in enumerate(goals):
        low = np.maximum(lower, q - max_step)
        high = np.maximum(np.minimum(upper, q + max_step), low)
        q, _, _ = reach.closest_from(chain, goal, q, LOOK_AHEAD_ITERATIONS, bounds=(low, high))
        postures[k] = q
    return postures


@cache
def _window_matrices(K: int, n: int) -> tuple[FloatArray, FloatArray, FloatArray]:
    """(D, A2, H) of a window of ``K`` ticks of ``n`` joints, each (K n, K n): ``D x`` the ticks'
    steps of the stacked postures ``x`` (the first from the posture before the window), ``A2 x``
    the steps' changes, ``H`` the Hessian of the motion's costs (plus 1e-9, positive definite)."""
    m = K * n
    D = np.eye(m) - np.eye(m, k=-n)
    A2 = D - np.vstack([np.zeros((n, m)), D[:-n]])
    H = PLAN_SPEED_WEIGHT * D.T @ D + PLAN_ACCEL_WEIGHT * A2.T @ A2 + 1e-9 * np.eye(m)
    for a in (D, A2, H):
        a.flags.writeable = False
    return D, A2, H


def _window(
    chain: str,
    q_before: FloatArray,
    step_before: FloatArray,
    guess: FloatArray,
    goals: FloatArray,
    max_step: FloatArray,
    dt: float,
    torque_limited: bool,
    joint_damping: float = 0.0,
) -> FloatArray:
    """(K, n) postures [rad] of the ticks of ``goals`` (K, 3) [m, torso frame] after
    ``q_before`` (n,) [rad], reached by the step ``step_before`` (n,) [rad]: from ``guess``
    (K, n), :data:`PLAN_ITERATIONS` (:data:`PLAN_TORQUE_ITERATIONS` with torque limits)
    Gauss-Newton steps of the cost of :func:`optimise`, each a
    QP (DAQP) within the joint limits, within ``max_step`` (n,) [rad] a tick, with
    ``torque_limited`` each joint's torque within :data:`PLAN_TORQUE_FRACTION` of its limit
    (ticks of ``dt`` [s]: its inertia times its acceleration, plus ``joint_damping`` [N m s/rad]
    times its speed (the joint's friction: a position servo's own damping is made up by the
    command's lead, :meth:`Controller.sendable`), plus the rest of what the motion needs, gravity
    and the other joints' pull: :func:`_torque_rows`, linear about each iterate), and within
    :data:`PLAN_TRUST_RAD` of the last iterate. An iteration whose QP fails keeps the last."""
    import daqp

    lower, upper = nao.limits(chain)
    K, n = guess.shape
    m = K * n
    D, A2, H_motion = _window_matrices(K, n)
    Q = np.clip(np.asarray(guess, dtype=float), lower, upper)
    sense = np.zeros(m + (2 * m if torque_limited else m), dtype=np.int32)
    for _ in range(PLAN_TORQUE_ITERATIONS if torque_limited else PLAN_ITERATIONS):
        H = H_motion.copy()
        steps = np.diff(np.vstack([q_before, Q]), axis=0).reshape(-1)  # (m,)
        changes = steps - np.r_[step_before, steps[:-n]]
        f = PLAN_SPEED_WEIGHT * D.T @ steps + PLAN_ACCEL_WEIGHT * A2.T @ changes
        for k in range(K):
            p, J = reach.position_jacobian(chain, Q[k])
            s = slice(k * n, (k + 1) * n)
            H[s, s] += J.T @ J
            f[s] += J.T @ (p - goals[k])
        flat = Q.reshape(-1)
        upper_all = np.r_[np.minimum(np.tile(upper, K) - flat, PLAN_TRUST_RAD), np.tile(max_step, K) - steps]
        lower_all = np.r_[
            np.maximum(np.tile(lower, K) - flat, -PLAN_TRUST_RAD), -np.tile(max_step, K) - steps
        ]
        A = D
        if torque_limited:  # linear about this iterate's motion
            rows, low, high = _torque_rows(chain, q_before, step_before, Q, dt, joint_damping)
            A = np.vstack([D, rows])
            upper_all = np.r_[upper_all, high]
            lower_all = np.r_[lower_all, low]
        x, _, status, _ = daqp.solve(H, f, A.copy(), upper_all, lower_all, sense)  # DAQP wants writable
        if status < 1 or not np.all(np.isfinite(x)):
            break
        Q = Q + np.asarray(x).reshape(K, n)
    return _feasible(Q, q_before, max_step, lower, upper)


def _torque_rows(
    chain: str, q_before: FloatArray, step_before: FloatArray, Q: FloatArray, dt: float, joint_damping: float
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """The torque limits of the ticks ``Q`` (K, n) [rad] after ``q_before`` (n,), reached by the
    step ``step_before`` (n,) [rad], linear in a change ``x`` (K n,) [rad] of ``Q``: (rows (K n,
    K n), low, high (K n,)) with ``low <= rows @ x <= high``. A joint's torque is what the motion
    needs (:func:`kinematics.chain_torques`), plus ``joint_damping`` [N m s/rad] times its speed;
    its change, the joint-space inertia (:func:`kinematics.joint_space_inertia`) times the
    acceleration's plus the damping's; each within :data:`PLAN_TORQUE_FRACTION` of the URDF's
    effort; each row over the joint's own inertia times ``dt`` [s] squared (in radians)."""
    K, n = Q.shape
    effort = np.tile(PLAN_TORQUE_FRACTION * nao.effort_limits(chain), K)  # (K n,) [N m]
    M = np.array([kinematics.joint_space_inertia(chain, q) for q in Q])  # (K, n, n) [kg m^2]
    series = np.vstack([q_before - step_before, q_before, Q])
    now = kinematics.chain_torques(chain, series, dt).reshape(-1)  # (K n,) [N m]
    now = now + joint_damping * np.diff(series, axis=0)[1:].reshape(-1) / dt
    D, A2, _ = _window_matrices(K, n)
    blocks = np.zeros((K * n, K * n))
    for k in range(K):
        blocks[k * n : (k + 1) * n, k * n : (k + 1) * n] = M[k]
    rows = blocks @ A2 / (dt * dt) + joint_damping / dt * D  # [N m per rad]
    scale = dt * dt / np.einsum("kii->ki", M).reshape(-1)  # (K n,) [rad per N m]
    return rows * scale[:, None], (-effort - now) * scale, (effort - now) * scale


def _feasible(
    Q: FloatArray, q_before: FloatArray, max_step: FloatArray, lower: FloatArray, upper: FloatArray
) -> FloatArray:
    """``Q`` (K, n) [rad] made a motion within the joint limits and ``max_step`` (n,) [rad] a
    tick from ``q_before`` (n,), tick by tick (a QP's answer is so within its tolerance)."""
    out = np.empty_like(Q)
    q = q_before
    for k in range(len(Q)):
        q = np.clip(np.clip(Q[k], q - max_step, q + max_step), lower, upper)
        out[k] = q
    return out


def optimise(
    chain: str,
    goals: FloatArray,
    q_start: FloatArray,
    max_step: FloatArray,
    dt: float,
    *,
    torque_limited: bool = True,
    joint_damping: float = 0.0,
) -> FloatArray:
    """(K, n) the planned postures [rad] of one arm for its reachable targets of the ticks
    ``goals`` (K, 3) [m, torso frame], from ``q_start`` (n,) [rad] (the posture before the
    first tick), each tick (of ``dt`` [s]) within ``max_step`` (n,) [rad] of the last and within
    the joint limits, and with ``torque_limited`` each joint's acceleration within its torque
    limit (:data:`PLAN_TORQUE_FRACTION`; the joints' friction ``joint_damping`` [N m s/rad] and
    gravity included, :func:`_window`): the motion minimising, over every
    tick, the squared distance of the hand from the tick's target plus
    :data:`PLAN_SPEED_WEIGHT` times the squared joint step and :data:`PLAN_ACCEL_WEIGHT` times
    the squared change of the step. Solved in windows of :data:`PLAN_WINDOW` ticks that overlap
    (receding horizon: each keeps its first :data:`PLAN_COMMIT` ticks; the next starts from the
    last of them, from its rest and the greedy follower's continuation, :func:`follow`)."""
    goals = np.asarray(goals, dtype=float).copy()
    for k in range(len(goals)):  # a tick without a target holds the last one
        if not np.all(np.isfinite(goals[k])):
            goals[k] = goals[k - 1] if k else np.nan
    lower, upper = nao.limits(chain)
    q_before = np.clip(np.asarray(q_start, dtype=float), lower, upper)
    if torque_limited and joint_damping > 0.0:  # no faster than the friction leaves torque for
        max_step = np.minimum(max_step, PLAN_TORQUE_FRACTION * nao.effort_limits(chain) / joint_damping * dt)
    if not np.all(np.isfinite(goals)):
        return np.tile(q_before, (len(goals), 1))
    T, n = len(goals), len(q_before)
    out = np.empty((T, n))
    step_before = np.zeros(n)
    guess = follow(chain, goals[:PLAN_WINDOW], q_before, max_step)
    s = 0
    while s < T:
        K = min(PLAN_WINDOW, T - s)
        solved = _window(
            chain, q_before, step_before, guess[:K], goals[s : s + K], max_step, dt, torque_limited,
            joint_damping,
        )  # fmt: skip
        c = min(PLAN_COMMIT, K)
        out[s : s + c] = solved[:c]
        step_before = solved[c - 1] - (solved[c - 2] if c > 1 else q_before)
        q_before = solved[c - 1]
        s += c
        guess = solved[c:]
        need = min(PLAN_WINDOW, T - s) - len(guess)
        if need > 0:
            start = guess[-1] if len(guess) else q_before
            more = follow(chain, goals[s + len(guess) : s + len(guess) + need], start, max_step)
            guess = np.vstack([guess, more])
    return out


@dataclass(frozen=True)
class ArmPlan:
    """The arms' plan of a clip: ``postures`` {arm chain: (K, n) joint angles [rad]} of the
    ticks ``k`` = 0.. at ``k * dt`` from the clip's first frame (:func:`optimise`)."""

    postures: dict[str, FloatArray]

    def posture(self, chain: str, k: int) -> FloatArray | None:
        """(n,) the planned posture [rad] of tick ``k`` (the last one past the end), or None
        where it is not finite."""
        postures = self.postures[chain]
        q = postures[min(max(k, 0), len(postures) - 1)]
        return q if np.all(np.isfinite(q)) else None

    def command(
        self, chain: str, k: int, q: FloatArray, dt: float, max_step: FloatArray
    ) -> FloatArray | None:
        """(n,) the arm's next joint angles [rad] at tick ``k`` from its posture ``q`` (n,)
        [rad]: the plan's step of the tick, plus :data:`PLAN_REJOIN_PER_S` times ``dt`` [s] of
        the way back to the plan's posture of the tick before (an arm the safety slowed, or the
        law moved while the torso rocked, rejoins the plan smoothly), at most ``max_step`` (n,)
        [rad] on any joint. On the plan, the plan's posture. None where the plan has no finite
        posture."""
        now, before = self.posture(chain, k), self.posture(chain, k - 1)
        if now is None or before is None:
            return None
        rejoin = min(PLAN_REJOIN_PER_S * dt, 1.0)
        step = (now - before) + rejoin * (before - q)
        return np.asarray(q + np.clip(step, -max_step, max_step))


def tick_goals(
    motion: Motion, config: ControllerConfig, initial_angles: Mapping[str, float], n_ticks: int
) -> tuple[dict[str, FloatArray], dict[str, FloatArray], dict[str, FloatArray]] | None:
    """The arms' reachable targets of every tick, as a run's controller computes them: a planning
    :class:`Controller` (no robot) takes, at tick ``k`` (``k * config.dt`` from the first frame),
    the freshest frame of ``motion`` not later than it, as :func:`naoteleop.controller.run` does,
    its arms kept at their closest points' postures (where the next frame's search starts from in
    a run that keeps up). Returns ({arm: (n_ticks, 3) [m, torso frame]}, {arm: (n,) the posture
    [rad] of the first target, where the ready phase leaves the arm}, {arm: (n,) the
    controller's joint travel [rad] a tick}), or None
    when no frame tracks both arms. Ticks before the first tracked frame take its targets."""
    from naoteleop.controller.tick import Controller

    planner = Controller(config, initial_angles, has_imu=False)
    planner.plan_basins()
    times = np.asarray(motion.times, dtype=float) - float(motion.times[0])
    goals = {c: np.full((n_ticks, 3), np.nan) for c in ARM_CHAINS}
    next_frame = 0
    first_postures: dict[str, FloatArray] = {}
    for k in range(n_ticks):
        t = k * config.dt
        last = int(np.searchsorted(times, t + 1e-9, side="right")) - 1
        if last >= next_frame:
            planner.observe(t, planner.retargeter.update(motion.frame(last)))
            next_frame = last + 1
            if planner.frame is not None and planner.frame_t == t:
                for chain in ARM_CHAINS:  # the arm at its point: the next search starts there
                    planner.q[planner.slices[chain]] = planner.reach_q[chain]
                    first_postures.setdefault(chain, planner.reach_q[chain].copy())
        if planner.frame is not None:
            for chain in ARM_CHAINS:
                goals[chain][k] = planner.frame.points[chain]
    if planner.frame is None:
        return None
    for chain in ARM_CHAINS:
        tracked = np.all(np.isfinite(goals[chain]), axis=1)
        goals[chain][: int(np.argmax(tracked))] = goals[chain][int(np.argmax(tracked))]
    return goals, first_postures, {c: planner.safety.max_step[planner.slices[c]] for c in ARM_CHAINS}


def plan_arms(
    motion: Motion,
    config: ControllerConfig,
    initial_angles: Mapping[str, float],
    n_ticks: int,
    *,
    torque_limited: bool = True,
    joint_damping: float = 0.0,
) -> ArmPlan | None:
    """The :class:`ArmPlan` of a run of ``motion`` with ``config`` from ``initial_angles``
    {joint: rad}, tick ``k`` at ``k * config.dt`` from the first frame (:func:`optimise` on
    :func:`tick_goals`, each joint moving at most the controller's speed limit a tick and, with
    ``torque_limited`` (a robot with a body: :attr:`Robot.can_fall`), its torque within its
    limit, the joints' friction ``joint_damping`` [N m s/rad] included,
    :attr:`Robot.arm_joint_damping`), or None when no frame tracks both arms. The kinematic NAO's joints
    follow any command: planned with torque limits, its arm max on lr_punches rose from 41 to
    61 mm, on mixamo_arm_swings from 36 to 64 (diagnostic runs)."""
    found = tick_goals(motion, config, initial_angles, n_ticks)
    if found is None:
        return None
    goals, first, max_step = found
    return ArmPlan(
        {
            c: optimise(
                c,
                goals[c],
                first[c],
                max_step[c],
                config.dt,
                torque_limited=torque_limited,
                joint_damping=joint_damping,
            )
            for c in ARM_CHAINS
        }
    )
