"""One batched FK pass over every chain of the NAO: effector poses and the whole-body CoM."""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from functools import cache

import numpy as np

from naoteleop import kinematics, nao
from naoteleop.errors import UnknownNameError
from naoteleop.nao import FloatArray

_LEG_OF_SIDE = {"left": "LLeg", "right": "RLeg"}


_PAD_NAME = ""  # never a joint name (unknown names are refused before the lookup)


@dataclass(frozen=True)
class _BodyTables:
    """Constant tables of :func:`body_fk`: every chain of :data:`naoteleop.nao.ALL_CHAINS`
    padded to ``width`` joints (a padding joint is the identity: theta = d = a = alpha = 0).

    Attributes:
        names: (C * width,) joint name of each slot (``_PAD_NAME`` for padding).
        chains: the chain names, in slot order.
        leg_slots: {"left", "right": slice of that leg's slots}.
        fixed: (C * width, 4, 4) constant ``Rx(alpha) Tx(a)`` of each slot.
        theta0: (C * width,) theta offsets. moving: (C * width, 4, 4) ``Rz(0) Tz(d)`` template.
        base: (C, 4, 4) T_torso_from_base. effector: (C, 4, 4) T_last_from_effector.
        link_slot: (k,) slot of each link's MDH frame (chain index * width + joint index).
        masses: (k,) link masses [kg]. coms_h: (k, 4, 1) link CoMs in their MDH frames [m],
            homogeneous (a trailing 1).
        torso_moment: (3,) torso mass times its CoM [kg m]. total_mass: [kg], summed in
            :func:`naoteleop.kinematics.com`'s order.
    """

    names: tuple[str, ...]
    chains: tuple[str, ...]
    width: int
    leg_slots: dict[str, slice]
    fixed: FloatArray
    theta0: FloatArray
    moving: FloatArray
    base: FloatArray
    effector: FloatArray
    link_slot: np.ndarray
    masses: FloatArray
    coms_h: FloatArray
    torso_moment: FloatArray
    total_mass: float


@cache
def body_tables() -> _BodyTables:
    chains = tuple(nao.ALL_CHAINS)
    width = max(nao.chain(c).dof for c in chains)
    names: list[str] = []
    fixed, theta0, d = [], [], []
    link_slot, masses, coms = [], [], []
    total = nao.LINKS[0].mass
    leg_slots = {}
    for ci, chain_name in enumerate(chains):
        model = nao.chain(chain_name)
        zero = kinematics.joint_frames(chain_name, np.zeros(model.dof))
        for i in range(width):
            if i < model.dof:
                th, di, a, alpha = (float(v) for v in model.mdh[i])
                names.append(model.joints[i])
            else:
                th, di, a, alpha = 0.0, 0.0, 0.0, 0.0
                names.append(_PAD_NAME)
            fixed.append(kinematics.mdh_transform(0.0, 0.0, a, alpha))
            theta0.append(th)
            d.append(di)
        chain_masses = []
        for link in nao.LINKS:
            if link.joint in model.joints:
                j = model.joints.index(link.joint)
                link_slot.append(ci * width + j)
                chain_masses.append(link.mass)
                coms.append(zero[j, :3, :3].T @ np.asarray(link.com, dtype=float))
        masses.extend(chain_masses)
        total += float(np.array(chain_masses).sum())
        for side, leg in _LEG_OF_SIDE.items():
            if leg == chain_name:
                leg_slots[side] = slice(ci * width, ci * width + model.dof)
    moving = np.zeros((len(names), 4, 4))
    moving[:, 2, 2] = 1.0
    moving[:, 2, 3] = d
    moving[:, 3, 3] = 1.0
    torso = nao.LINKS[0]
    return _BodyTables(
        names=tuple(names),
        chains=chains,
        width=width,
        leg_slots=leg_slots,
        fixed=np.array(fixed),
        theta0=np.array(theta0),
        moving=moving,
        base=np.array([nao.chain(c).T_torso_from_base for c in chains]),
        effector=np.array([nao.chain(c).T_last_from_effector for c in chains]),
        link_slot=np.array(link_slot),
        masses=np.array(masses),
        coms_h=np.concatenate([np.array(coms), np.ones((len(coms), 1))], axis=1)[:, :, None],
        torso_moment=torso.mass * np.asarray(torso.com, dtype=float),
        total_mass=total,
    )


def body_fk(
    angles: Mapping[str, float], legs: Mapping[str, FloatArray] | None = None
) -> tuple[FloatArray, FloatArray]:
    """One batched FK pass over every chain: ((C, 4, 4) effector poses in the torso frame, in
    :data:`naoteleop.nao.ALL_CHAINS` order, (3,) whole-body CoM in the torso frame [m]).

    The same values as :func:`naoteleop.kinematics.fk_matrix` per chain and
    :func:`naoteleop.kinematics.com` (to rounding). ``legs`` = {"left", "right": (6,) angles}
    replaces the legs' angles of ``angles``. Raises like :func:`naoteleop.kinematics.com`
    (unknown joint names, non-finite angles)."""
    tables = body_tables()
    if not _KNOWN_JOINTS.issuperset(angles):
        unknown = [name for name in angles if name not in nao.JOINTS]
        raise UnknownNameError("joint", unknown[0], nao.JOINTS)
    get = angles.get
    q = np.array([get(name, 0.0) for name in tables.names], dtype=float)
    if legs is not None:
        for side, slots in tables.leg_slots.items():
            q[slots] = legs[side]
    if not math.isfinite(q @ q):
        _raise_not_finite(tables, q)
    theta = tables.theta0 + q
    c, s = np.cos(theta), np.sin(theta)
    moving = tables.moving.copy()
    moving[:, 0, 0] = c
    moving[:, 0, 1] = -s
    moving[:, 1, 0] = s
    moving[:, 1, 1] = c
    n_chains, width = len(tables.chains), tables.width
    links = (tables.fixed @ moving).reshape(n_chains, width, 4, 4)
    frames = np.empty((n_chains, width, 4, 4))
    T = tables.base
    for i in range(width):
        T = T @ links[:, i]
        frames[:, i] = T
    effectors = T @ tables.effector
    # link CoMs in the torso frame: R_i c_i + p_i, as (3, 4) frames times homogeneous (c_i, 1)
    link_frames = frames.reshape(n_chains * width, 4, 4)[tables.link_slot, :3]
    positions = (link_frames @ tables.coms_h)[..., 0]
    moment = tables.torso_moment + tables.masses @ positions
    return effectors, moment / tables.total_mass


_KNOWN_JOINTS = frozenset(nao.JOINTS)


def _raise_not_finite(tables: _BodyTables, q: FloatArray) -> None:
    """Raise :func:`naoteleop.kinematics.check_q`'s error for the first chain that has one."""
    for ci, chain_name in enumerate(tables.chains):
        dof = nao.chain(chain_name).dof
        kinematics.check_q(chain_name, q[ci * tables.width : ci * tables.width + dof])


@cache
def body_leg_index() -> tuple[int, int]:
    """Indices of LLeg and RLeg in :func:`body_fk`'s chain order."""
    chains = body_tables().chains
    return chains.index("LLeg"), chains.index("RLeg")
