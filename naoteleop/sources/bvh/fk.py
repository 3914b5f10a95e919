"""Forward kinematics of a parsed BVH, numpy, vectorised over frames.

``T_world_from_joint = T_world_from_parent @ Trans(t) @ R_1(a_1) R_2(a_2) R_3(a_3)`` with the
rotations in the order the CHANNELS line lists them (degrees, right-handed, column vectors), and
``t`` the OFFSET, whose components are *replaced* by the joint's position channels where it has
them (the convention of exporters that write positions for every joint; for a root with a zero
OFFSET both readings agree).

Memory: :func:`node_positions` keeps a node's world rotation and position only until its last
child is done, so a clip costs its (N, C) channel array, the positions asked for, and a few
(N, 3, 3) arrays per level of the hierarchy, not (N, K, 3, 3) for all K nodes.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from naoteleop.skeleton import FloatArray
from naoteleop.sources.bvh.parser import BvhData

_AXES = {"X": 0, "Y": 1, "Z": 2}


def _axis_rotations(axis: int, angle_deg: FloatArray) -> FloatArray:
    """(N, 3, 3) rotations about one coordinate axis."""
    a = np.deg2rad(angle_deg)
    c, s = np.cos(a), np.sin(a)
    R = np.zeros((a.shape[0], 3, 3))
    i, j = [(1, 2), (2, 0), (0, 1)][axis]
    R[:, axis, axis] = 1.0
    R[:, i, i] = c
    R[:, j, j] = c
    R[:, i, j] = -s
    R[:, j, i] = s
    return R


def node_positions(bvh: BvhData, nodes: Sequence[int]) -> FloatArray:
    """(N, len(nodes), 3) world positions of the given nodes, in file units and axes."""
    n = bvh.n_frames
    K = len(bvh.joints)
    wanted = {k: i for i, k in enumerate(nodes)}
    out = np.empty((n, len(nodes), 3))
    last_child = [-1] * K
    for k, joint in enumerate(bvh.joints):
        if joint.parent >= 0:
            last_child[joint.parent] = k
    rotations: dict[int, FloatArray] = {}
    positions: dict[int, FloatArray] = {}
    for k, joint in enumerate(bvh.joints):
        t = np.broadcast_to(joint.offset, (n, 3)).copy()
        R: FloatArray | None = None
        for c, name in enumerate(joint.channels):
            col = bvh.data[:, joint.channel_start + c]
            axis = _AXES[name[0]]
            if name.endswith("position"):
                t[:, axis] = col
            else:
                Ra = _axis_rotations(axis, col)
                R = Ra if R is None else R @ Ra
        if joint.parent < 0:
            p = t
            Rw = np.broadcast_to(np.eye(3), (n, 3, 3)) if R is None else R
        else:
            Rp = rotations[joint.parent]
            p = positions[joint.parent] + np.einsum("nij,nj->ni", Rp, t)
            Rw = Rp if R is None else Rp @ R
            if last_child[joint.parent] == k:  # the parent is needed no more
                del rotations[joint.parent], positions[joint.parent]
        if k in wanted:
            out[:, wanted[k]] = p
        if last_child[k] >= 0:
            rotations[k], positions[k] = Rw, p
    return out


def forward_kinematics(bvh: BvhData) -> FloatArray:
    """(N, K, 3) world positions of every node (End Sites included) in file units and axes."""
    return node_positions(bvh, range(len(bvh.joints)))


def rest_positions(bvh: BvhData) -> FloatArray:
    """(K, 3) node positions of the rest pose (offsets only, root at its OFFSET)."""
    out = np.zeros((len(bvh.joints), 3))
    for k, j in enumerate(bvh.joints):
        out[k] = j.offset + (out[j.parent] if j.parent >= 0 else 0.0)
    return out
