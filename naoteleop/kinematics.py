"""Forward kinematics of the NAO chains, two ways, their Jacobians, and the whole-body CoM.

``method="matrix"`` composes 4x4 homogeneous matrices with numpy (what NAOqi's ALMath does);
``method="dq"`` evaluates the same modified DH tables as unit dual quaternions with
DQRobotics' ``DQ_SerialManipulatorMDH`` (the seed's library). Both start from
:mod:`naoteleop.nao` and give poses in the torso frame (x forward, y left, z up) [m].

All functions are pure: inputs are not mutated, arrays returned are new.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from functools import cache
from typing import Any, Literal

import numpy as np
from numpy.typing import ArrayLike

from naoteleop import nao
from naoteleop.errors import InvalidInputError, UnknownNameError
from naoteleop.nao import FloatArray

Method = Literal["matrix", "dq"]
METHODS: tuple[str, ...] = ("matrix", "dq")


def check_q(chain_name: str, q: ArrayLike) -> FloatArray:
    """``q`` as a new float array of the chain's size; raises :class:`InvalidInputError` if not
    finite or of the wrong shape (the message names the chain and the joints)."""
    dof = _DOF.get(chain_name) or nao.chain(chain_name).dof
    q_arr = np.array(q, dtype=float)
    if q_arr.shape == (dof,) and math.isfinite(q_arr @ q_arr):  # fast path: NaN/inf if any is
        return q_arr
    q_arr = q_arr.reshape(-1)
    model = nao.chain(chain_name)
    if q_arr.shape != (model.dof,):
        raise InvalidInputError(
            f"{chain_name}: expected {model.dof} joint angles {model.joints}, got shape {np.shape(q)}"
        )
    bad = [name for name, v in zip(model.joints, q_arr, strict=True) if not np.isfinite(v)]
    raise InvalidInputError(
        f"{chain_name}: joint angles not finite (or too large): {', '.join(bad) or 'sum'}"
    )


_DOF: dict[str, int] = {name: model.dof for name, model in nao.CHAIN_MODELS.items()}


def _check_method(method: str) -> None:
    if method not in METHODS:
        raise UnknownNameError("kinematics method", method, METHODS)


# --- Homogeneous matrices ----------------------------------------------------------------------


def mdh_transform(theta: float, d: float, a: float, alpha: float) -> FloatArray:
    """(4, 4) ``Rx(alpha) Tx(a) Rz(theta) Tz(d)``: one modified DH link (Craig's convention)."""
    ct, st = np.cos(theta), np.sin(theta)
    ca, sa = np.cos(alpha), np.sin(alpha)
    return np.array(
        [
            [ct, -st, 0.0, a],
            [st * ca, ct * ca, -sa, -sa * d],
            [st * sa, ct * sa, ca, ca * d],
            [0.0, 0.0, 0.0, 1.0],
        ]
    )


@cache
def _fixed_link_parts(chain_name: str) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Per chain: ((n, 4, 4) constant ``Rx(alpha) Tx(a)`` of each link, (n,) theta offsets, (n,) d)."""
    model = nao.chain(chain_name)
    fixed = np.array([mdh_transform(0.0, 0.0, a, alpha) for _, _, a, alpha in model.mdh])
    return fixed, model.mdh[:, 0].copy(), model.mdh[:, 1].copy()


def _moving_parts(theta: FloatArray, d: FloatArray) -> FloatArray:
    """(..., n, 4, 4) the joint-dependent ``Rz(theta) Tz(d)`` of each link for (..., n) angles
    ``theta`` (offsets included) and (n,) offsets ``d`` [m]."""
    c, s = np.cos(theta), np.sin(theta)
    moving = np.zeros((*theta.shape, 4, 4))
    moving[..., 0, 0] = c
    moving[..., 0, 1] = -s
    moving[..., 1, 0] = s
    moving[..., 1, 1] = c
    moving[..., 2, 2] = 1.0
    moving[..., 2, 3] = d
    moving[..., 3, 3] = 1.0
    return moving


def joint_frames(chain_name: str, q: ArrayLike) -> FloatArray:
    """(n + 1, 4, 4) poses in the torso frame of MDH frames 1..n (joint i turns about the z axis
    of frame i) followed by the effector frame."""
    model = nao.chain(chain_name)
    q_arr = check_q(chain_name, q)
    fixed, theta0, d = _fixed_link_parts(chain_name)
    n = model.dof
    links = fixed @ _moving_parts(theta0 + q_arr, d)
    out = np.empty((n + 1, 4, 4))
    T = model.T_torso_from_base
    for i in range(n):
        T = T @ links[i]
        out[i] = T
    out[n] = T @ model.T_last_from_effector
    return out


def effector_positions(chain_name: str, q: FloatArray) -> FloatArray:
    """(M, 3) effector positions in the torso frame for (M, n) joint angles: :func:`joint_frames`'
    product for M postures at once (no checks: finite angles of the chain's length)."""
    model = nao.chain(chain_name)
    fixed, theta0, d = _fixed_link_parts(chain_name)
    links = fixed[None] @ _moving_parts(theta0[None, :] + np.asarray(q, dtype=float), d)
    T = np.broadcast_to(model.T_torso_from_base, (len(links), 4, 4))
    for i in range(model.dof):
        T = T @ links[:, i]
    return np.asarray((T @ model.T_last_from_effector)[:, :3, 3])


def fk_matrix(chain_name: str, q: ArrayLike) -> FloatArray:
    """(4, 4) effector pose in the torso frame, by homogeneous matrices."""
    return joint_frames(chain_name, q)[-1]


def geometric_jacobian(chain_name: str, q: ArrayLike) -> FloatArray:
    """(6, n) geometric Jacobian of the effector in the torso frame: rows (vx, vy, vz, wx, wy, wz)
    [m/rad, rad/rad]."""
    frames = joint_frames(chain_name, q)
    p_effector = frames[-1, :3, 3]
    axes = frames[:-1, :3, 2]  # (n, 3) joint axes z_i
    origins = frames[:-1, :3, 3]
    linear = cross_rows(axes, p_effector - origins)
    return np.vstack([linear.T, axes.T])


def cross_rows(a: FloatArray, b: FloatArray) -> FloatArray:
    """(..., 3) cross products over the last axis of broadcastable arrays (``(n, 3)`` rows for
    the Jacobians): ``np.cross``'s result without its axis handling, which costs about 15 us a
    call, half of an arm Jacobian."""
    out = np.empty(np.broadcast_shapes(a.shape, b.shape))
    out[..., 0] = a[..., 1] * b[..., 2] - a[..., 2] * b[..., 1]
    out[..., 1] = a[..., 2] * b[..., 0] - a[..., 0] * b[..., 2]
    out[..., 2] = a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]
    return out


# --- Dual quaternions (DQRobotics) -------------------------------------------------------------


def _dqrobotics() -> Any:
    import dqrobotics

    return dqrobotics


def quaternion_from_matrix(R: ArrayLike) -> FloatArray:
    """(4,) unit quaternion (w, x, y, z) of a (3, 3) rotation matrix, with w >= 0.

    Shepperd's method: take the square root of the largest of the four diagonal combinations,
    which keeps the division well conditioned for every rotation.
    """
    m = np.asarray(R, dtype=float)
    trace = m[0, 0] + m[1, 1] + m[2, 2]
    candidates = (trace, m[0, 0], m[1, 1], m[2, 2])
    k = int(np.argmax(candidates))
    if k == 0:
        s = 2.0 * math.sqrt(max(1.0 + trace, 0.0))
        quat = (0.25 * s, (m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s)
    elif k == 1:
        s = 2.0 * math.sqrt(max(1.0 + m[0, 0] - m[1, 1] - m[2, 2], 0.0))
        quat = ((m[2, 1] - m[1, 2]) / s, 0.25 * s, (m[0, 1] + m[1, 0]) / s, (m[0, 2] + m[2, 0]) / s)
    elif k == 2:
        s = 2.0 * math.sqrt(max(1.0 - m[0, 0] + m[1, 1] - m[2, 2], 0.0))
        quat = ((m[0, 2] - m[2, 0]) / s, (m[0, 1] + m[1, 0]) / s, 0.25 * s, (m[1, 2] + m[2, 1]) / s)
    else:
        s = 2.0 * math.sqrt(max(1.0 - m[0, 0] - m[1, 1] + m[2, 2], 0.0))
        quat = ((m[1, 0] - m[0, 1]) / s, (m[0, 2] + m[2, 0]) / s, (m[1, 2] + m[2, 1]) / s, 0.25 * s)
    q = np.array(quat)
    q /= np.linalg.norm(q)
    return q if q[0] >= 0 else -q


def matrix_from_quaternion(quat: ArrayLike) -> FloatArray:
    """(3, 3) rotation matrix of a quaternion (w, x, y, z) (normalised first)."""
    w, x, y, z = np.asarray(quat, dtype=float) / np.linalg.norm(quat)
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )


def dq_from_matrix(T: ArrayLike) -> Any:
    """The unit dual quaternion ``r + E_ (1/2) t r`` of a (4, 4) homogeneous transform."""
    dql = _dqrobotics()
    T_arr = np.asarray(T, dtype=float)
    r = dql.DQ(quaternion_from_matrix(T_arr[:3, :3]))
    t = dql.DQ([0.0, *T_arr[:3, 3]])
    return r + dql.E_ * 0.5 * t * r


def matrix_from_dq(x: Any) -> FloatArray:
    """(4, 4) homogeneous transform of a unit dual quaternion."""
    T = np.eye(4)
    T[:3, :3] = matrix_from_quaternion(x.P().vec4())
    T[:3, 3] = x.translation().vec3()
    return T


@cache
def dq_robot(chain_name: str) -> Any:
    """The chain as a DQRobotics ``DQ_SerialManipulatorMDH`` with base and effector set.

    Its ``fkm(q)`` is the effector pose in the torso frame (DQRobotics applies the *reference*
    frame in ``fkm``, not the base frame, so the torso-to-base transform is set as reference).
    Built once per chain and cached; do not mutate it (build your own from
    :func:`dq_mdh_matrix` if you need to).
    """
    from dqrobotics.robot_modeling import DQ_SerialManipulatorMDH

    model = nao.chain(chain_name)
    robot = DQ_SerialManipulatorMDH(dq_mdh_matrix(chain_name))
    robot.set_reference_frame(dq_from_matrix(model.T_torso_from_base))
    robot.set_effector(dq_from_matrix(model.T_last_from_effector))
    lower, upper = nao.limits(chain_name)
    robot.set_lower_q_limit(lower)
    robot.set_upper_q_limit(upper)
    return robot


def dq_mdh_matrix(chain_name: str) -> FloatArray:
    """(5, n) the chain's table in DQRobotics' layout: rows theta, d, a, alpha, type (0 = revolute)."""
    model = nao.chain(chain_name)
    return np.vstack([model.mdh.T, np.zeros(model.dof)])


def fk_dq(chain_name: str, q: ArrayLike) -> Any:
    """The effector pose in the torso frame as a DQRobotics ``DQ`` (unit dual quaternion)."""
    return dq_robot(chain_name).fkm(check_q(chain_name, q))


def dq_translation_jacobian_of(J_pose: FloatArray, x: Any) -> FloatArray:
    """(4, n) DQRobotics' translation Jacobian from a (8, n) pose Jacobian at pose ``x``
    (``DQ_Kinematics.translation_jacobian``, looked up once)."""
    return np.asarray(_translation_jacobian_function()(J_pose, x))


@cache
def _translation_jacobian_function() -> Any:
    from dqrobotics.robot_modeling import DQ_Kinematics

    return DQ_Kinematics.translation_jacobian


def translation_jacobian_dq(chain_name: str, q: ArrayLike) -> FloatArray:
    """(3, n) translation Jacobian from DQRobotics (the imaginary rows of its 4 x n matrix)."""
    q_arr = check_q(chain_name, q)
    robot = dq_robot(chain_name)
    return dq_translation_jacobian_of(robot.pose_jacobian(q_arr), robot.fkm(q_arr))[1:4]


# --- One entry point ---------------------------------------------------------------------------


def fk(chain_name: str, q: ArrayLike, method: Method = "matrix") -> FloatArray:
    """(4, 4) pose of the chain's effector in the torso frame [m].

    Args:
        chain_name: one of :data:`naoteleop.nao.CHAINS` (or ``"Head"``).
        q: (n,) joint angles [rad], base to tip.
        method: ``"matrix"`` (numpy homogeneous matrices) or ``"dq"`` (DQRobotics).
    """
    _check_method(method)
    if method == "dq":
        return matrix_from_dq(fk_dq(chain_name, q))
    return fk_matrix(chain_name, q)


def translation_jacobian(chain_name: str, q: ArrayLike, method: Method = "matrix") -> FloatArray:
    """(3, n) d(effector position in torso) / dq [m/rad]."""
    _check_method(method)
    if method == "dq":
        return translation_jacobian_dq(chain_name, q)
    return geometric_jacobian(chain_name, q)[:3]


# --- Centre of mass ----------------------------------------------------------------------------


@cache
def _link_tables() -> dict[str, tuple[FloatArray, FloatArray, FloatArray]]:
    """Per chain: (link indices into each joint frame (k,), masses (k,), CoMs in MDH frames (k, 3)).

    URDF link frames are torso-aligned at q = 0 with their origin on the joint; MDH frame i has
    the same origin and moves with the same link, so a CoM given in the link frame is expressed in
    MDH frame i by the constant zero-pose rotation of frame i.
    """
    tables: dict[str, tuple[FloatArray, FloatArray, FloatArray]] = {}
    for chain_name in nao.ALL_CHAINS:
        model = nao.chain(chain_name)
        zero_frames = joint_frames(chain_name, np.zeros(model.dof))
        index, masses, coms = [], [], []
        for link in nao.LINKS:
            if link.joint in model.joints:
                i = model.joints.index(link.joint)
                index.append(i)
                masses.append(link.mass)
                coms.append(zero_frames[i, :3, :3].T @ np.asarray(link.com))
        tables[chain_name] = (np.array(index), np.array(masses), np.array(coms))
    return tables


def _chain_q(chain_name: str, angles: Mapping[str, float]) -> FloatArray:
    model = nao.chain(chain_name)
    return check_q(chain_name, [float(angles.get(name, 0.0)) for name in model.joints])


def _check_angle_names(angles: Mapping[str, float]) -> None:
    unknown = [name for name in angles if name not in nao.JOINTS]
    if unknown:
        raise UnknownNameError("joint", unknown[0], nao.JOINTS)


# --- The whole body in one pass ----------------------------------------------------------------

BODY_CHAINS: tuple[str, ...] = nao.ALL_CHAINS
"""Chain order of :class:`BodyFK`'s arrays."""

_KNOWN_JOINTS = frozenset(nao.JOINTS)


@dataclass(frozen=True)
class _BodyTables:
    """Constant tables of :func:`body_fk`: every chain of :data:`BODY_CHAINS` padded to ``width``
    joints (a padding joint is the identity: theta = d = a = alpha = 0).

    Attributes:
        names: (C * width,) joint name of each slot (``""`` for padding, never a joint name).
        slots: {chain: slice of its slots}. dof: (C,) joints per chain.
        fixed: (C * width, 4, 4) constant ``Rx(alpha) Tx(a)`` of each slot.
        theta0: (C * width,) theta offsets. moving: (C * width, 4, 4) ``Rz(0) Tz(d)`` template.
        base: (C, 4, 4) T_torso_from_base. effector: (C, 4, 4) T_last_from_effector.
        link_slot: (k,) slot of each link's MDH frame. masses: (k,) [kg].
        coms_h: (k, 4, 1) link CoMs in their MDH frames, homogeneous (a trailing 1) [m].
        torso_moment: (3,) torso mass times its CoM [kg m]. total_mass: [kg].
    """

    names: tuple[str, ...]
    slots: dict[str, slice]
    dof: tuple[int, ...]
    width: int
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
def _body_tables() -> _BodyTables:
    models = [nao.chain(c) for c in BODY_CHAINS]
    width = max(m.dof for m in models)
    names: list[str] = []
    fixed, theta0, d = [], [], []
    link_slot, masses, coms = [], [], []
    for ci, model in enumerate(models):
        fixed_c, theta0_c, d_c = _fixed_link_parts(model.name)
        pad = width - model.dof
        names += [*model.joints, *([""] * pad)]
        fixed += [*fixed_c, *([np.eye(4)] * pad)]
        theta0 += [*theta0_c, *([0.0] * pad)]
        d += [*d_c, *([0.0] * pad)]
        index, link_masses, link_coms = _link_tables()[model.name]
        link_slot += (ci * width + index).tolist()
        masses += link_masses.tolist()
        coms += link_coms.tolist()
    moving = np.zeros((len(names), 4, 4))
    moving[:, 2, 2] = 1.0
    moving[:, 2, 3] = d
    moving[:, 3, 3] = 1.0
    torso = nao.LINKS[0]
    return _BodyTables(
        names=tuple(names),
        slots={m.name: slice(ci * width, ci * width + m.dof) for ci, m in enumerate(models)},
        dof=tuple(m.dof for m in models),
        width=width,
        fixed=np.array(fixed),
        theta0=np.array(theta0),
        moving=moving,
        base=np.array([m.T_torso_from_base for m in models]),
        effector=np.array([m.T_last_from_effector for m in models]),
        link_slot=np.array(link_slot),
        masses=np.array(masses),
        coms_h=np.concatenate([np.array(coms), np.ones((len(coms), 1))], axis=1)[:, :, None],
        torso_moment=torso.mass * np.asarray(torso.com, dtype=float),
        total_mass=torso.mass + float(np.sum(masses)),
    )


@dataclass(frozen=True)
class BodyFK:
    """Every frame of the body at one posture, in the torso frame [m] (:func:`body_fk`).

    Attributes:
        frames: (C, W, 4, 4) MDH frames 1..W of each chain of :data:`BODY_CHAINS`, padded to the
            longest chain (a padding slot repeats the chain's last frame).
        effectors: (C, 4, 4) effector poses (``l_gripper``, ``r_gripper``, ``l_sole``, ...).
        com: (3,) whole-body centre of mass [m].
    """

    frames: FloatArray
    effectors: FloatArray
    com: FloatArray

    def effector(self, chain_name: str) -> FloatArray:
        """(4, 4) the effector pose of a chain (a view)."""
        return self.effectors[_chain_index(chain_name)]

    def chain_frames(self, chain_name: str) -> FloatArray:
        """(n + 1, 4, 4) like :func:`joint_frames`: MDH frames 1..n, then the effector (new array)."""
        ci = _chain_index(chain_name)
        dof = _body_tables().dof[ci]
        return np.concatenate([self.frames[ci, :dof], self.effectors[ci][None]])


@cache
def _chain_index(chain_name: str) -> int:
    if chain_name not in BODY_CHAINS:
        raise UnknownNameError("chain", chain_name, BODY_CHAINS)
    return BODY_CHAINS.index(chain_name)


def body_fk(angles: Mapping[str, float], chain_q: Mapping[str, ArrayLike] | None = None) -> BodyFK:
    """Every chain's frames and the whole-body CoM in one batched pass (seed eq. 2.35 for the CoM).

    Args:
        angles: {NAOqi joint name: angle [rad]}; a missing joint counts as 0, hands are ignored.
        chain_q: {chain: (n,) angles [rad]} that replace those of ``angles`` for whole chains.

    Raises :class:`UnknownNameError` for a name that is not a joint and
    :class:`InvalidInputError` (naming the chain) for a non-finite angle.
    """
    tables = _body_tables()
    if not _KNOWN_JOINTS.issuperset(angles):
        _check_angle_names(angles)
    get = angles.get
    q = np.array([get(name, 0.0) for name in tables.names], dtype=float)
    if chain_q is not None:
        for chain_name, values in chain_q.items():
            q[tables.slots[chain_name]] = values
    if not math.isfinite(q @ q):
        for chain_name, slots in tables.slots.items():
            check_q(chain_name, q[slots])
    theta = tables.theta0 + q
    c, s = np.cos(theta), np.sin(theta)
    moving = tables.moving.copy()
    moving[:, 0, 0] = c
    moving[:, 0, 1] = -s
    moving[:, 1, 0] = s
    moving[:, 1, 1] = c
    n_chains, width = len(BODY_CHAINS), tables.width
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
    return BodyFK(frames=frames, effectors=effectors, com=moment / tables.total_mass)


def com(angles: Mapping[str, float]) -> FloatArray:
    """(3,) whole-body centre of mass in the torso frame [m] (seed eq. 2.35; :func:`body_fk`).

    Args:
        angles: {NAOqi joint name: angle [rad]}; a missing joint counts as 0. Hands ignored.
    """
    return body_fk(angles).com


def com_jacobian(chain_name: str, angles: Mapping[str, float]) -> FloatArray:
    """(3, n) d(whole-body CoM in the torso frame) / d(q of ``chain_name``) [m/rad]."""
    _check_angle_names(angles)
    return chain_com(chain_name, _chain_q(chain_name, angles))[1]


def joint_inertia(chain_name: str, q: ArrayLike) -> FloatArray:
    """(n,) the diagonal of the chain's joint-space inertia at ``q`` (n,) [rad], the torso held
    still [kg m^2]: per joint, the inertia about its axis of the links it moves (URDF masses and
    inertias), plus its rotor's (:data:`naoteleop.nao.ARM_ROTOR_INERTIA`, ``LEG_ROTOR_INERTIA``)."""
    return np.asarray(np.diag(joint_space_inertia(chain_name, q)).copy())


def joint_space_inertia(chain_name: str, q: ArrayLike) -> FloatArray:
    """(n, n) the chain's joint-space inertia matrix at ``q`` (n,) [rad], the torso held still
    [kg m^2]: sum over its links of ``m Jv^T Jv + Jw^T I Jw`` (URDF masses and inertias, each
    link's CoM and angular Jacobians), plus the rotors' inertia on the diagonal."""
    q = check_q(chain_name, q)
    index, masses, _ = _link_tables()[chain_name]
    inertias, R_zero_links, rotor = _link_inertias()[chain_name]
    frames, positions = _link_positions(chain_name, q)
    R_links = frames[index][:, :3, :3] @ R_zero_links  # (k, 3, 3)
    levers, moved = _levers(frames, positions, index, len(q))
    Jv = levers * moved[:, :, None]  # (n, k, 3): joint j's column of link i's CoM Jacobian
    Jw = frames[: len(q), :3, 2][:, None, :] * moved[:, :, None]  # (n, k, 3) its angular one
    I_torso = R_links @ inertias @ np.transpose(R_links, (0, 2, 1))  # (k, 3, 3)
    M = np.einsum("k,nki,mki->nm", masses, Jv, Jv) + np.einsum("nki,kij,mkj->nm", Jw, I_torso, Jw)
    return np.asarray(M + rotor * np.eye(len(q)))


def _link_positions(chain_name: str, q: FloatArray) -> tuple[FloatArray, FloatArray]:
    """The chain's joint frames at the checked ``q`` (:func:`joint_frames`) and (k, 3) its links'
    CoMs in the torso frame [m], in the order of :func:`_link_tables`."""
    index, _, coms = _link_tables()[chain_name]
    frames = joint_frames(chain_name, q)
    link_frames = frames[index]
    return frames, np.einsum("kij,kj->ki", link_frames[:, :3, :3], coms) + link_frames[:, :3, 3]


def _levers(
    frames: FloatArray, positions: FloatArray, index: FloatArray, n: int
) -> tuple[FloatArray, FloatArray]:
    """((n, k, 3) each joint's axis crossed with each link CoM's offset from the joint's origin;
    (n, k) 1 where joint j moves link i, else 0), from the joint ``frames`` and link ``positions`` (k, 3)
    [m] of :func:`_link_positions`."""
    axes, origins = frames[:n, :3, 2], frames[:n, :3, 3]  # (n, 3)
    levers = np.cross(axes[:, None, :], positions[None, :, :] - origins[:, None, :])
    return levers, _moved_by(index, n)


def _moved_by(index: FloatArray, n: int) -> FloatArray:
    """(n, k) 1 where joint j moves link i (its joint ``index`` (k,) is j or later), else 0."""
    return (index[None, :] >= np.arange(n)[:, None]).astype(float)


@cache
def _link_inertias() -> dict[str, tuple[FloatArray, FloatArray, float]]:
    """Per chain: ((k, 3, 3) its links' inertia tensors about their CoMs, link axes, in the order
    of :func:`_link_tables`; (k, 3, 3) the transposed zero-pose rotations of their MDH frames;
    the rotor inertia of a joint [kg m^2])."""
    out = {}
    for chain_name in nao.ALL_CHAINS:
        model = nao.chain(chain_name)
        index = _link_tables()[chain_name][0]
        tensors = []
        for link in nao.LINKS:
            if link.joint in model.joints:
                ixx, iyy, izz, ixy, ixz, iyz = link.inertia
                tensors.append([[ixx, ixy, ixz], [ixy, iyy, iyz], [ixz, iyz, izz]])
        zero = joint_frames(chain_name, np.zeros(model.dof))[index][:, :3, :3]
        rotor = nao.LEG_ROTOR_INERTIA if chain_name.endswith("Leg") else nao.ARM_ROTOR_INERTIA
        out[chain_name] = (np.array(tensors, dtype=float), np.transpose(zero, (0, 2, 1)), rotor)
    return out


def chain_com_share(chain_name: str, q: ArrayLike) -> FloatArray:
    """(3,) the links of ``chain_name`` at ``q`` (n,) [rad]: their share of the whole-body CoM in
    the torso frame [m] (:func:`chain_com` without its Jacobian)."""
    q = check_q(chain_name, q)
    return np.asarray(_link_tables()[chain_name][1] @ _link_positions(chain_name, q)[1] / nao.TOTAL_MASS)


def chain_com(chain_name: str, q: ArrayLike) -> tuple[FloatArray, FloatArray]:
    """The links of ``chain_name`` at its joint angles ``q`` (n,) [rad]: ((3,) their share of the
    whole-body CoM in the torso frame, their mass-weighted CoM over the robot's whole mass [m];
    (3, n) its Jacobian [m/rad], equal to d(whole-body CoM) / dq)."""
    q = check_q(chain_name, q)
    index, masses, _ = _link_tables()[chain_name]
    frames, positions = _link_positions(chain_name, q)
    levers, moved = _levers(frames, positions, index, len(q))
    J = np.einsum("nk,nki->in", masses * moved, levers)
    return masses @ positions / nao.TOTAL_MASS, J / nao.TOTAL_MASS


GRAVITY_IN_TORSO = (0.0, 0.0, -9.81)  # [m/s^2] the torso upright
"""Gravity in the torso frame of an upright torso, the default of :func:`chain_torques`."""


def chain_torques(
    chain_name: str, postures: ArrayLike, dt: float, gravity: ArrayLike = GRAVITY_IN_TORSO
) -> FloatArray:
    """(N - 2, n) the joint torques [N m] that move the chain through ``postures`` (N, n) [rad],
    one every ``dt`` [s], the torso held still: at each interior posture, the torque about each
    joint's axis of the wrenches its links need (mass times CoM acceleration against
    ``gravity`` (3,) [m/s^2, torso frame], and each link's rate of angular momentum), plus the
    rotor's inertia times the joint's acceleration (:data:`naoteleop.nao.ARM_ROTOR_INERTIA`,
    ``LEG_ROTOR_INERTIA``). Velocities and accelerations are the postures' central differences,
    so the torques are those of the sampled motion (second order in ``dt``). URDF masses and
    inertias."""
    series = np.asarray(postures, dtype=float)
    if series.ndim != 2 or len(series) < 3:
        raise InvalidInputError(f"chain_torques needs (N >= 3, n) postures, got shape {series.shape}")
    if not (math.isfinite(dt) and dt > 0.0):
        raise InvalidInputError(f"chain_torques: dt must be a positive number of seconds, got {dt}")
    g = np.asarray(gravity, dtype=float).reshape(3)
    index, masses, _ = _link_tables()[chain_name]
    inertias, R_zero_links, rotor = _link_inertias()[chain_name]
    n = series.shape[1]
    frames = np.empty((len(series), len(index), 4, 4))
    joint_frames_k, positions = [], np.empty((len(series), len(index), 3))
    for k, q in enumerate(series):
        f, positions[k] = _link_positions(chain_name, check_q(chain_name, q))
        joint_frames_k.append(f[:n])
        frames[k] = f[index]
    R_links = frames[:, :, :3, :3] @ R_zero_links  # (N, k, 3, 3) link axes -> torso
    # angular velocity over each interval (torso frame): R(t + dt) = exp([w] dt) R(t)
    turn = R_links[1:] @ np.swapaxes(R_links[:-1], -1, -2)
    w_half = _rotation_vectors(turn) / dt
    w = 0.5 * (w_half[1:] + w_half[:-1])  # (N - 2, k, 3)
    alpha = (w_half[1:] - w_half[:-1]) / dt
    acc = (positions[2:] - 2.0 * positions[1:-1] + positions[:-2]) / dt**2  # (N - 2, k, 3)
    R = R_links[1:-1]
    I_torso = R @ inertias @ np.swapaxes(R, -1, -2)  # (N - 2, k, 3, 3) about each CoM
    Iw = np.einsum("tkij,tkj->tki", I_torso, w)
    moment = np.einsum("tkij,tkj->tki", I_torso, alpha) + cross_rows(w, Iw)  # (N - 2, k, 3)
    force = masses[None, :, None] * (acc - g)  # (N - 2, k, 3)
    joints = np.asarray(joint_frames_k[1:-1])  # (N - 2, n, 4, 4)
    axes, origins = joints[:, :, :3, 2], joints[:, :, :3, 3]  # (N - 2, n, 3)
    arm = positions[1:-1][:, None, :, :] - origins[:, :, None, :]  # (N - 2, n, k, 3)
    about = cross_rows(arm, force[:, None, :, :]) + moment[:, None, :, :]  # (N - 2, n, k, 3)
    tau = np.einsum("tni,tnki,nk->tn", axes, about, _moved_by(index, n))
    qdd = (series[2:] - 2.0 * series[1:-1] + series[:-2]) / dt**2
    return np.asarray(tau + rotor * qdd)


def _rotation_vectors(R: FloatArray) -> FloatArray:
    """(..., 3) the rotation vectors (axis times angle [rad], angles below pi) of rotation
    matrices ``R`` (..., 3, 3). scipy's ``Rotation.from_matrix(...).as_rotvec()`` gives the same,
    but took about a quarter of a :func:`chain_torques` call of 3 postures (profile)."""
    skew = np.stack(
        [R[..., 2, 1] - R[..., 1, 2], R[..., 0, 2] - R[..., 2, 0], R[..., 1, 0] - R[..., 0, 1]], -1
    )
    cos = np.clip((np.einsum("...ii->...", R) - 1.0) / 2.0, -1.0, 1.0)
    angle = np.arccos(cos)
    sin = np.sqrt(np.maximum(1.0 - cos * cos, 0.0))
    ratio = np.where(sin > 1e-9, angle / np.where(sin > 1e-9, 2.0 * sin, 1.0), 0.5)  # -> 1/2 at 0
    return np.asarray(skew * ratio[..., None])
