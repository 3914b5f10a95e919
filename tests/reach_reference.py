"""An independent reference for the arms' closest reachable point.

Neither IK solver of naoteleop is used: the gripper position comes from the NaoH25V50 URDF
(:mod:`urdf_reference`, vectorised here), the search is a dense offline grid over the five arm
joints (the 16 x 16 x 12 x 12 x 5 = 184 320 postures inside the URDF's limits) and the best
grid postures are refined by ``scipy.optimize.least_squares`` (trust-region reflective, bounds
= the URDF limits) from several starts: the grid's 6 closest distinct postures (0.4 rad apart) to the point.
The closest reachable point of a target ``p`` is then the refined position nearest to ``p``.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cache

import numpy as np
import urdf_reference as urdf

GRIPPER = {"LArm": "l_gripper", "RArm": "r_gripper"}
GRID = (16, 16, 12, 12, 5)
STARTS = 6


@dataclass(frozen=True)
class ArmPath:
    names: tuple[str, ...]  # the five revolute joints, base first
    origins: tuple[np.ndarray, ...]  # (4, 4) fixed transform before each joint
    axes: tuple[np.ndarray, ...]
    tip: np.ndarray  # (3,) gripper point in the last joint's frame (the hand joint at 0)
    lower: np.ndarray
    upper: np.ndarray


@cache
def arm_path(chain: str) -> ArmPath:
    joints, _ = urdf.load()
    by_child = {j.child: j for j in joints.values()}
    link, path = GRIPPER[chain], []
    while link != "torso":
        j = by_child[link]
        path.append(j)
        link = j.parent
    path.reverse()
    revolute = [j for j in path if j.kind == "revolute" and not j.name.endswith("Hand")]
    hand = next(j for j in path if j.name.endswith("Hand"))
    origins = []
    for j in revolute:
        T = np.eye(4)
        T[:3, :3] = urdf._rpy(j.rpy)
        T[:3, 3] = j.xyz
        origins.append(T)
    return ArmPath(
        tuple(j.name for j in revolute), tuple(origins), tuple(j.axis for j in revolute),
        urdf._rpy(hand.rpy) @ np.zeros(3) + hand.xyz,
        np.array([j.lower for j in revolute]), np.array([j.upper for j in revolute]),
    )  # fmt: skip


def _rodrigues(axis: np.ndarray, angles: np.ndarray) -> np.ndarray:
    k = axis / np.linalg.norm(axis)
    K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    s, c = np.sin(angles)[:, None, None], np.cos(angles)[:, None, None]
    return np.eye(3) + s * K + (1 - c) * (K @ K)


def gripper_positions(chain: str, q: np.ndarray) -> np.ndarray:
    """(M, 3) gripper positions in the torso frame for (M, 5) arm angles (URDF kinematics)."""
    p = arm_path(chain)
    q = np.atleast_2d(q)
    R = np.broadcast_to(np.eye(3), (len(q), 3, 3)).copy()
    t = np.zeros((len(q), 3))
    for i in range(5):
        t = t + R @ p.origins[i][:3, 3]
        R = R @ p.origins[i][:3, :3] @ _rodrigues(p.axes[i], q[:, i])
    return t + R @ p.tip


def gripper_jacobian(chain: str, q: np.ndarray) -> np.ndarray:
    """(3, 5) the gripper position's Jacobian at (5,) arm angles: central differences (h = 1e-6
    rad) in one batched FK call."""
    h = 1e-6
    x = gripper_positions(chain, np.vstack([q + h * np.eye(5), q - h * np.eye(5)]))
    return np.asarray((x[:5] - x[5:]).T / (2 * h))


@cache
def grid(chain: str) -> tuple[np.ndarray, np.ndarray]:
    """(M, 5) grid postures and their (M, 3) gripper positions."""
    p = arm_path(chain)
    axes = [np.linspace(lo, hi, n) for lo, hi, n in zip(p.lower, p.upper, GRID, strict=True)]
    q = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 5)
    return q, gripper_positions(chain, q)


def closest_reachable(chain: str, target: np.ndarray) -> np.ndarray:
    """(3,) the reachable gripper position closest to ``target`` (3,) [m, torso frame]."""
    from scipy.optimize import least_squares

    p = arm_path(chain)
    q_grid, x_grid = grid(chain)
    d = np.sum((x_grid - target) ** 2, axis=1)
    near = np.argpartition(d, 400)[:400]
    order = near[np.argsort(d[near])]
    starts: list[np.ndarray] = []
    for i in order:
        if all(np.max(np.abs(q_grid[i] - s)) > 0.4 for s in starts):
            starts.append(q_grid[i])
        if len(starts) == STARTS:
            break
    best, best_d = x_grid[order[0]], float(np.sqrt(d[order[0]]))

    for q0 in starts:
        if best_d < 1e-5:  # reached (within 0.01 mm): nothing is closer
            break
        res = least_squares(
            lambda q: gripper_positions(chain, q)[0] - target, q0, jac=lambda q: gripper_jacobian(chain, q),
            bounds=(p.lower, p.upper),
            xtol=1e-10, ftol=1e-10, gtol=1e-10, max_nfev=40,
        )  # fmt: skip
        x = gripper_positions(chain, res.x)[0]
        dist = float(np.linalg.norm(x - target))
        if dist < best_d:
            best, best_d = x, dist
    return np.asarray(best)


def closest_reachable_series(chain: str, targets: np.ndarray) -> np.ndarray:
    """(N, 3) :func:`closest_reachable` of each row of ``targets`` (N, 3); rows with NaN stay NaN."""
    out = np.full_like(targets, np.nan, dtype=float)
    for i, x in enumerate(targets):
        if np.all(np.isfinite(x)):
            out[i] = closest_reachable(chain, x)
    return out
