"""The arms' closest reachable point, found correctly on every frame, and moved without jumps.

A retargeted hand target can lie outside what NAO's arm reaches within its joint limits (a person
raises an arm sideways to 90 degrees, NAO's ShoulderRoll stops at 76). The controller's arm target
is then the closest reachable point; two things go wrong with a warm-started local search alone:
it gets *stuck* in a local minimum against the limits (the target then lies far from a point the
arm does reach), and when it escapes, the point *jumps*.

:class:`ArmReach` keeps, per arm, the last solution and a coarse table of the arm's workspace (a
joint grid, built once): each frame it solves from the warm start (and from the arm's own
posture) and, unless that comes within ``table_gap_m`` (2 mm) of the target, also from the
table's nearest postures to the target, and keeps the closest result (a result's distance
counts ``posture_cost_m_rad`` more per radian that its posture differs from the arm's, up to
``max_posture_cost_m``, so that the arm keeps its basin where another is hardly closer and equal
branches do not alternate). A change of the closest point that the person's target did not make
(a branch flip: the point moves more than the raw target plus ``jump_tolerance_m``) becomes a
motion at ``max_speed_m_s`` toward the new point (and never more than ``max_step_m`` in a frame
where the raw target moved less than ``still_m``), never a jump, and the arm's frame is marked
``limited`` (the controller then feeds no velocity forward from it).

Solutions come from :func:`closest_from`, a projected Levenberg-Marquardt search of the closest
point within the joint limits (the IK control laws converge slowly along the workspace boundary,
where a target beyond it puts them); the table from :func:`naoteleop.kinematics.effector_positions`
(batched modified-DH forward kinematics).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import cache

import numpy as np

from naoteleop import kinematics, nao
from naoteleop.nao import FloatArray

ARM_CHAINS: tuple[str, ...] = ("LArm", "RArm")
GRID_STEPS = (13, 9, 13, 9)
"""Grid points over ShoulderPitch, ShoulderRoll, ElbowYaw, ElbowRoll (WristYaw at 0): 13 689."""
NEAR_TABLE_M = 0.03
"""Of the table postures within this [m] of the nearest one to a target, the one nearest the warm
start in joint space is a start too (the arm's own basin, when the warm start is stuck)."""


def batched_positions(chain: str, q: FloatArray) -> FloatArray:
    """(M, 3) effector positions in the torso frame for (M, n) joint angles
    (:func:`naoteleop.kinematics.effector_positions`)."""
    return kinematics.effector_positions(chain, q)


@cache
def workspace_table(chain: str) -> tuple[FloatArray, FloatArray]:
    """((M, 5) postures, (M, 3) gripper positions) of the arm's joint grid (limits inclusive)."""
    lower, upper = nao.limits(chain)
    axes = [np.linspace(lower[i], upper[i], n) for i, n in enumerate(GRID_STEPS)]
    grid = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 4)
    q = np.zeros((len(grid), nao.chain(chain).dof))
    q[:, :4] = grid
    q[:, 4:] = np.clip(0.0, lower[4:], upper[4:])
    return q, batched_positions(chain, q)


def position_jacobian(chain: str, q: FloatArray) -> tuple[FloatArray, FloatArray]:
    """(effector position (3,), its (3, n) Jacobian) in the torso frame from one FK pass."""
    frames = kinematics.joint_frames(chain, q)
    p = frames[-1, :3, 3]
    J = kinematics.cross_rows(frames[:-1, :3, 2], p - frames[:-1, :3, 3]).T
    return p, J


def closest_from(
    chain: str,
    target: FloatArray,
    q0: FloatArray,
    iterations: int = 15,
    tolerance_m: float = 1e-5,
    max_step_rad: float = 0.5,
    bounds: tuple[FloatArray, FloatArray] | None = None,
) -> tuple[FloatArray, FloatArray, float]:
    """(q (n,), position (3,), distance [m]) of a local minimum of |p(q) - target| within the
    joint limits (or within ``bounds`` = (lower (n,), upper (n,)) [rad], a box inside them), from
    ``q0``: projected Levenberg-Marquardt (joints at a bound that the gradient pushes past it are
    held; steps are capped at ``max_step_rad`` on any joint, clipped into the bounds and kept
    only if they bring the effector closer; the damping grows on a rejected step and shrinks on
    an accepted one)."""
    lower, upper = nao.limits(chain) if bounds is None else bounds
    q = np.clip(np.asarray(q0, dtype=float), lower, upper)
    p, J = position_jacobian(chain, q)
    r = p - target
    cost = float(r @ r)
    lam = 1e-4
    for _ in range(iterations):
        if cost <= tolerance_m * tolerance_m:
            break
        g = J.T @ r
        free = ~(((q <= lower + 1e-9) & (g > 0)) | ((q >= upper - 1e-9) & (g < 0)))
        if not free.any():
            break
        Jf = J[:, free]
        step = np.zeros_like(q)
        improved = False
        for _ in range(6):
            A = Jf.T @ Jf + lam * np.eye(int(free.sum()))
            step[free] = -np.linalg.solve(A, Jf.T @ r)
            largest = float(np.max(np.abs(step)))
            if largest > max_step_rad:  # a local search: no leaps into another basin
                step *= max_step_rad / largest
            q_new = np.clip(q + step, lower, upper)
            p_new, J_new = position_jacobian(chain, q_new)
            r_new = p_new - target
            cost_new = float(r_new @ r_new)
            if cost_new < cost:
                improved = True
                break
            lam *= 8.0
        if not improved:
            break
        converged = cost - cost_new < 1e-14
        q, p, J, r, cost = q_new, p_new, J_new, r_new, cost_new
        lam = max(lam / 4.0, 1e-7)
        if converged:
            break
    return q, p, math.sqrt(cost)


@dataclass
class ArmReach:
    """Per-arm state of the closest-reachable-point search (see the module docstring).

    Args:
        q: {chain: (5,) warm start [rad]}.
        tolerance_m: a target is reached within this [m].
        table_gap_m: the table is searched only when the search from the preferred posture
            misses the target by more than this [m]: no other basin can be closer by more than
            the miss. An arm stretched straight at its target misses it by a fraction of a
            millimetre on every frame, and the table's searches cost 20 ms an arm (the
            controller's tick budget is 10 ms).
        table_move_m: nor is the table searched again while the target stays within this [m]
            of where it was at the last table search and the local solutions miss it by at
            most ``table_gap_m`` more than the solution chosen then: the basins of the closest
            point change with the target, and the warm start is the last choice.
        candidates: the table's nearest postures solved from besides the warm start.
        posture_cost_m_rad: a solution's distance counts this much more per radian of its
            largest joint difference from the preferred posture [m/rad], ...
        max_posture_cost_m: ... but at most this much [m] (within the 5 mm of the reference test).
        jump_tolerance_m: the point may move this much more than the raw target per frame [m].
        max_speed_m_s: the speed at which a branch flip is followed [m/s].
        max_step_m: nor does the point move more than this in a frame where the raw target
            moved less than ``still_m`` [m].
        still_m: a frame's raw target moving less than this [m] makes no jump.
    """

    q: dict[str, FloatArray]
    tolerance_m: float = 1e-4
    table_gap_m: float = 2e-3
    table_move_m: float = 0.02
    candidates: int = 3
    posture_cost_m_rad: float = 2.5e-3
    max_posture_cost_m: float = 4e-3
    jump_tolerance_m: float = 0.01
    max_speed_m_s: float = 2.5
    max_step_m: float = 0.029
    still_m: float = 0.03
    iterations: int = 20
    searched: dict[str, tuple[FloatArray, float]] = field(default_factory=dict)  # per arm, the
    # target [m] and the chosen solution's distance to it [m] at the last table search
    point: dict[str, FloatArray] = field(default_factory=dict)  # the last output point
    raw: dict[str, FloatArray] = field(default_factory=dict)  # the last raw target
    gap: dict[str, float] = field(default_factory=dict)  # the last raw target's distance [m]
    # from its closest point (0: reached; before any rate limit)
    limited: dict[str, bool] = field(default_factory=dict)  # the last frame's point rate-limited
    time: float = -math.inf

    def closest(
        self, chain: str, target: FloatArray, prefer: FloatArray | None = None
    ) -> tuple[FloatArray, FloatArray]:
        """(position (3,), posture (5,)) closest to ``target`` found from the warm start, from
        ``prefer`` (5,) (the arm's own posture, say; default: the warm start) and, unless that
        comes within ``table_gap_m`` of it, from the table's nearest postures in other basins
        (first, of the table postures about as near the target, the one nearest ``prefer``). Of the solutions
        found, the one of least distance plus ``posture_cost_m_rad`` times its largest joint
        difference from ``prefer`` (at most ``max_posture_cost_m``): the arm keeps its basin
        where another is hardly closer and equal branches do not alternate. Updates the warm
        start."""
        warm = np.asarray(self.q[chain], dtype=float)
        home = warm if prefer is None else np.asarray(prefer, dtype=float)
        found = [closest_from(chain, target, warm, self.iterations)]
        if prefer is not None and float(np.max(np.abs(home - warm))) > 1e-6:
            found.append(closest_from(chain, target, home, self.iterations))
        # no table where the search from the arm's own posture (the last one) comes within the
        # gap (it may have wandered along a joint that hardly moves the hand, ElbowYaw of a
        # straight arm: no reason to search further), nor near the last table search's target
        last = self.searched.get(chain)
        table_searched = False
        if found[-1][2] > self.table_gap_m and (
            last is None
            or float(np.linalg.norm(target - last[0])) > self.table_move_m
            or min(f[2] for f in found) > last[1] + self.table_gap_m
        ):
            table_searched = True
            q_table, x_table = workspace_table(chain)
            d = np.sqrt(np.einsum("ij,ij->i", x_table - target, x_table - target))
            order = np.argsort(d)[: 8 * self.candidates]  # the nearest table postures first
            # and first of all, of the table postures about as near, the one nearest ``prefer``
            near_target = np.nonzero(d <= d[order[0]] + NEAR_TABLE_M)[0]
            nearest = near_target[np.argmin(np.linalg.norm(q_table[near_target] - home, axis=1))]
            tried: list[FloatArray] = []
            for i in np.concatenate(([nearest], order)):
                if len(tried) == self.candidates + 1:
                    break
                q0 = q_table[i]
                if any(float(np.max(np.abs(q0 - q))) < 0.3 for q in (*(f[0] for f in found), *tried)):
                    continue  # the same basin as one already solved
                tried.append(q0)
                found.append(closest_from(chain, target, q0, 2 * self.iterations))
        q_best, x_best, miss = min(
            found,
            key=lambda f: (
                f[2]
                + min(self.posture_cost_m_rad * float(np.max(np.abs(f[0] - home))), self.max_posture_cost_m)
            ),
        )
        self.q[chain] = q_best
        if table_searched:
            self.searched[chain] = (np.array(target, dtype=float), miss)
        return x_best, q_best

    def update(
        self, t: float, targets: dict[str, FloatArray], prefer: dict[str, FloatArray] | None = None
    ) -> tuple[dict[str, FloatArray], bool]:
        """The arms' points for a frame at ``t`` [s] of raw ``targets`` {chain: (3,)} (``prefer``:
        {chain: (5,)} postures to stay near, see :meth:`closest`), and whether a branch flip was
        rate-limited in this frame."""
        dt = t - self.time
        out: dict[str, FloatArray] = {}
        limited = False
        for chain in ARM_CHAINS:
            self.limited[chain] = False
            raw = np.asarray(targets[chain], dtype=float)
            point, _ = self.closest(chain, raw, None if prefer is None else prefer.get(chain))
            self.gap[chain] = float(np.linalg.norm(raw - point))
            previous = self.point.get(chain)
            if previous is not None and 0.0 < dt < 0.5:
                moved = float(np.linalg.norm(point - previous))
                raw_moved = float(np.linalg.norm(raw - self.raw[chain]))
                allowed = raw_moved + max(self.jump_tolerance_m, self.max_speed_m_s * dt)
                if raw_moved < self.still_m:  # a step the person did not make stays small
                    allowed = min(allowed, self.max_step_m)
                if moved > allowed:
                    point = previous + (point - previous) * (allowed / moved)
                    limited = True
                    self.limited[chain] = True
            self.point[chain] = point
            self.raw[chain] = raw
            out[chain] = point
        self.time = t
        return out, limited
