"""The whole-body solver's view of the body: the joint columns and Jacobian rows it uses, the
frames, Jacobians and CoM of the whole NAO in one batched pass (MuJoCo's C functions or numpy),
and the small geometry the QP needs (rotation errors, a sole laid flat, polygon half-planes)."""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cache

import numpy as np

from naoteleop import kinematics, nao
from naoteleop.errors import NaoTeleopError, UnknownNameError
from naoteleop.nao import FloatArray

SUPPORTS: tuple[str, ...] = ("double", "left", "right")
KINEMATICS: tuple[str, ...] = ("auto", "mujoco", "numpy")
GRAVITY = 9.81  # [m/s^2]
JOINT_NAMES: tuple[str, ...] = nao.BODY_JOINTS
N_JOINTS = len(JOINT_NAMES)
HIP_L = JOINT_NAMES.index("LHipYawPitch")
HIP_R = JOINT_NAMES.index("RHipYawPitch")
N_VARS = N_JOINTS - 1
EFFECTORS: tuple[str, ...] = ("l_gripper", "r_gripper", "l_sole", "r_sole")
HAND_CHAINS: tuple[str, ...] = ("LArm", "RArm")
SIDES: tuple[str, ...] = ("left", "right")
MAX_EDGES = 8  # a hull of the two soles' 8 contact points has at most 8 edges
N_EQ = 6
N_ROWS = N_EQ + 2 * MAX_EDGES
FREE = 1e30  # daqp's "no bound"
MAX_DRIFT_M = 0.002  # per tick, the second support sole's drift correction [m]
MAX_DRIFT_RAD = 0.01  # and [rad]
WORLD_ROWS = ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0))  # the ground axes are the world's

# rows of the Jacobian buffer (Kinematics.J): (position | rotation) of each effector, then the CoM
ROW_HAND = {"LArm": 0, "RArm": 3}
ROW_SOLE_POS = {"left": 6, "right": 12}
ROW_SOLE_ROT = {"left": 9, "right": 15}
ROW_COM = 18
N_JAC_ROWS = 21


class WholeBodyError(NaoTeleopError):
    """The whole-body solver could not be built (a missing dependency) or was misused."""


# --- Kinematics: all frames, Jacobians and the CoM in one pass ---------------------------------


@dataclass
class BodyState:
    """The kinematics of one posture, torso frame.

    Attributes:
        positions: (4, 3) l_gripper, r_gripper, l_sole, r_sole [m].
        rotations: (4, 3, 3) their orientations.
        com: (3,) whole-body CoM [m].
        J: (21, 24) Jacobian rows (see ``ROW_*``): hands' positions, soles' positions and
            rotations, CoM, columns in :data:`JOINT_NAMES` order [m/rad, rad/rad].
    """

    positions: FloatArray
    rotations: FloatArray
    com: FloatArray
    J: FloatArray


class MujocoKinematics:
    """Frames, Jacobians and CoM from MuJoCo's C functions on a kinematics-only copy of the
    project's model (the torso pinned at the origin: world = torso frame)."""

    name = "mujoco"

    def __init__(self) -> None:
        try:
            import mujoco

            from naoteleop.robots import mujoco_sim
        except ImportError as err:
            raise WholeBodyError(
                "the whole-body solver's MuJoCo kinematics need the 'sim' extra (pip install "
                "naoteleop[sim]); kinematics='numpy' works without it"
            ) from err
        self._mj = mujoco
        self.model = mujoco_sim.build_model()
        self.data = mujoco.MjData(self.model)
        self.data.qpos[:7] = (0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0)
        m = self.model
        self._qadr = np.array([m.joint(n).qposadr[0] for n in JOINT_NAMES])
        dofs = np.array([m.joint(n).dofadr[0] for n in JOINT_NAMES])
        self._sites = [m.site(n).id for n in EFFECTORS]
        self._torso = m.body("torso").id
        self._jac = np.zeros((N_JAC_ROWS, m.nv))
        qadr = self._qadr
        if not (np.all(np.diff(dofs) == 1) and np.all(np.diff(qadr) == 1)):
            raise WholeBodyError("the MuJoCo NAO's joints are not in BODY_JOINTS order")
        self._qslice = slice(int(qadr[0]), int(qadr[0]) + N_JOINTS)
        self._dofslice = slice(int(dofs[0]), int(dofs[0]) + N_JOINTS)
        self._views = [self._jac[r : r + 3] for r in range(0, N_JAC_ROWS, 3)]

    def __call__(self, q: FloatArray) -> BodyState:
        """The kinematics at ``q`` (24,); the arrays are views into this object's buffers, valid
        until the next call."""
        mj, m, d = self._mj, self.model, self.data
        d.qpos[self._qslice] = q
        mj.mj_kinematics(m, d)
        mj.mj_comPos(m, d)
        v = self._views
        lg, rg, ls, rs = self._sites
        mj.mj_jacSite(m, d, v[0], None, lg)
        mj.mj_jacSite(m, d, v[1], None, rg)
        mj.mj_jacSite(m, d, v[2], v[3], ls)
        mj.mj_jacSite(m, d, v[4], v[5], rs)
        mj.mj_jacSubtreeCom(m, d, v[6], self._torso)
        return BodyState(
            positions=d.site_xpos[self._sites],
            rotations=d.site_xmat[self._sites].reshape(4, 3, 3),
            com=d.subtree_com[self._torso],
            J=self._jac[:, self._dofslice],
        )


class NumpyKinematics:
    """The same as :class:`MujocoKinematics` from :func:`naoteleop.kinematics.joint_frames`
    (one call per chain) and numpy cross products (no MuJoCo needed)."""

    name = "numpy"

    def __init__(self) -> None:
        self._chains = [(c, _chain_columns(c), *kinematics._link_tables()[c]) for c in nao.ALL_CHAINS]
        torso = nao.LINKS[0]
        self._torso_moment = torso.mass * np.asarray(torso.com, dtype=float)

    def __call__(self, q: FloatArray) -> BodyState:
        J = np.zeros((N_JAC_ROWS, N_JOINTS))
        positions = np.empty((4, 3))
        rotations = np.empty((4, 3, 3))
        moment = self._torso_moment.copy()
        com_cols: list[tuple[FloatArray, FloatArray, FloatArray, FloatArray]] = []
        for k, (chain, cols, index, masses, coms) in enumerate(self._chains):
            frames = kinematics.joint_frames(chain, q[cols])
            axes, origins = frames[:-1, :3, 2], frames[:-1, :3, 3]
            link = frames[index]
            link_pos = np.einsum("kij,kj->ki", link[:, :3, :3], coms) + link[:, :3, 3]
            weighted = masses[:, None] * link_pos
            moment += weighted.sum(axis=0)
            # mass and first moment of the links each joint moves (the links at and after it)
            per_joint_m = np.zeros(len(cols))
            per_joint_mp = np.zeros((len(cols), 3))
            np.add.at(per_joint_m, index.astype(int), masses)
            np.add.at(per_joint_mp, index.astype(int), weighted)
            sub_m = np.cumsum(per_joint_m[::-1])[::-1]
            sub_mp = np.cumsum(per_joint_mp[::-1], axis=0)[::-1]
            com_cols.append((cols, axes, sub_mp - sub_m[:, None] * origins, sub_m))
            if k == 0:
                continue  # the head has no effector here
            e = k - 1
            p = frames[-1, :3, 3]
            positions[e] = p
            rotations[e] = frames[-1, :3, :3]
            row = 3 * e if e < 2 else 6 + 6 * (e - 2)
            J[row : row + 3, cols] = kinematics.cross_rows(axes, p - origins).T
            if e >= 2:
                J[row + 3 : row + 6, cols] = axes.T
        for cols, axes, lever, _ in com_cols:
            J[ROW_COM : ROW_COM + 3, cols] = kinematics.cross_rows(axes, lever).T / nao.TOTAL_MASS
        return BodyState(positions, rotations, moment / nao.TOTAL_MASS, J)


@cache
def _chain_columns(chain: str) -> FloatArray:
    return np.array([JOINT_NAMES.index(n) for n in nao.joint_names(chain)])


def make_kinematics(kind: str = "auto") -> MujocoKinematics | NumpyKinematics:
    """The kinematics pass ``kind`` (see :data:`KINEMATICS`)."""
    if kind not in KINEMATICS:
        raise UnknownNameError("whole-body kinematics", kind, KINEMATICS)
    if kind == "numpy":
        return NumpyKinematics()
    if kind == "mujoco":
        return MujocoKinematics()
    try:
        return MujocoKinematics()
    except WholeBodyError:
        return NumpyKinematics()


# --- Small geometry helpers ---------------------------------------------------------------------


def skew(v: FloatArray) -> FloatArray:
    x, y, z = v.tolist()
    return np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])


def rotation_error(R_goal: FloatArray, R: FloatArray) -> FloatArray:
    """(3,) rotation vector turning ``R`` into ``R_goal`` (both in the same frame), exact log."""
    (e00, e01, e02), (e10, e11, e12), (e20, e21, e22) = (R_goal @ R.T).tolist()
    angle = math.acos(min(max((e00 + e11 + e22 - 1.0) / 2.0, -1.0), 1.0))
    s = math.sin(angle)
    k = 0.5 if s < 1e-9 else angle / (2.0 * s)
    return np.array([k * (e21 - e12), k * (e02 - e20), k * (e10 - e01)])


def flat_sole(T: FloatArray) -> FloatArray:
    """(4, 4) the pose with its z axis turned to the world's z (heading kept): a sole laid flat."""
    out = np.eye(4)
    x = T[:3, 0].copy()
    x[2] = 0.0
    x /= np.linalg.norm(x)
    out[:3, 0] = x
    out[:3, 1] = np.cross([0.0, 0.0, 1.0], x)
    out[:3, 3] = T[:3, 3]
    return out


def polygon_halfplanes(polygon: FloatArray) -> tuple[FloatArray, FloatArray]:
    """((k, 2) inward unit normals, (k,) offsets) of a convex counter-clockwise (k, 2) polygon:
    ``p`` is inside iff ``normals @ p >= offsets``; the signed margin is ``min(normals @ p -
    offsets)`` while inside."""
    a = polygon
    edge = np.roll(polygon, -1, axis=0) - a
    normals = np.column_stack([-edge[:, 1], edge[:, 0]])
    normals /= np.linalg.norm(normals, axis=1)[:, None]
    return normals, np.einsum("ij,ij->i", normals, a)


def centroid(polygon: FloatArray) -> FloatArray:
    from naoteleop.geometry import polygon_centroid

    return np.asarray(polygon_centroid(polygon))


def hull(points: FloatArray) -> FloatArray:
    from naoteleop.geometry import convex_hull

    return np.asarray(convex_hull(points))
