"""The whole-body solver ``wb``: one small quadratic program per tick over all the NAO's joints.

Where the seed solves each limb on its own and balances afterwards by moving the support leg,
``wb`` puts the hands, the swing foot, the torso, the CoM and the limits into one problem, so a
moving arm and the legs that keep the CoM over the feet are solved together and the closest
feasible motion comes out by construction (as placo, mink or pink do; NAOqi's own whole-body
balancer too).

Variables
    ``x`` (23,): this tick's joint step [rad] of :data:`naoteleop.nao.BODY_JOINTS` with L and
    RHipYawPitch merged into one column (one motor on the NAO): the pair is equal by construction.

The world
    The floor frame of the start posture: origin and axes of the left sole at :meth:`WholeBody.reset`
    (both soles flat on the floor, z up). The support sole(s) stay where they are in it; the
    torso's pose in it follows from the *primary* support sole (the left one in double support):
    ``T_world_torso = T_world_sole T_torso_sole(q)^-1``. Velocities of a frame ``f`` in the world,
    with sole ``s`` fixed, are ``R_world_torso (J_f - J_s + [p_f - p_s]x J_s,ang) x``; so the
    floating base needs no variables of its own.

Cost (weighted least squares, each row's weight in :class:`WholeBodyConfig`)
    * each hand to its target, position, torso frame (``gain * dt * error + v_target * dt``);
    * the swing sole to its target (position and a flat orientation), world frame;
    * the torso to its start orientation in the world (upright);
    * the CoM's ground projection toward the support state's goal (the centre of the polygon of
      the phase), capped at ``com_speed_mps``;
    * a posture regulariser toward StandInit, and a small damping of the step.

Constraints
    * the second support sole in double support: fixed (six equality rows, with a correction of
      its small drift);
    * the CoM's ground projection after the step, and its capture point ``c + c_dot / omega0``
      (``c_dot = J_com x / dt``, ``omega0 = sqrt(g / z_com)``), inside the support polygon shrunk
      by ``shrink_m``; when the CoM is already outside an edge (a disturbance, a support switch),
      that edge's row only forbids getting worse (``x = 0`` stays feasible);
    * joint limits and joint speed limits times ``dt`` (``velocity_fraction`` of NAO's), as
      simple bounds on ``x``.

Support switches through the seed's three states (``double``, ``left``, ``right``) with the same
phases as :mod:`naoteleop.balance`: ``stand``, ``shift`` (the CoM travels over the future support
foot, still on two feet), ``single`` (the swing sole follows its requested offset), ``land`` (the
swing sole returns to its place, up before sideways, sideways before down) and ``recenter``.

Kinematics: frames, Jacobians and the CoM of the whole body come in one batched pass, either from
MuJoCo's C functions on a kinematics-only copy of the project's own model
(:func:`naoteleop.robots.mujoco_sim.build_model`: ``mj_kinematics``, ``mj_comPos``, four
``mj_jacSite``, ``mj_jacSubtreeCom``; imported lazily, only when the solver is built), or from
:func:`naoteleop.kinematics.joint_frames` with numpy (no MuJoCo needed). ``bench/wb_bench.py``
measures both; MuJoCo's is the default when it is installed. The QP is solved by DAQP (a dual
active-set solver; a persistent workspace, warm-started from the last tick's working set).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from functools import cache
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from naoteleop import kinematics, nao
from naoteleop.errors import InvalidInputError, NaoTeleopError, UnknownNameError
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
_MAX_EDGES = 8  # a hull of the two soles' 8 contact points has at most 8 edges
_N_EQ = 6
_N_ROWS = _N_EQ + 2 * _MAX_EDGES
_FREE = 1e30  # daqp's "no bound"
MAX_DRIFT_M = 0.002  # per tick, the second support sole's drift correction [m]
MAX_DRIFT_RAD = 0.01  # and [rad]
_WORLD_ROWS = ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0))  # the ground axes are the world's

# rows of the Jacobian buffer (Kinematics.J): (position | rotation) of each effector, then the CoM
ROW_HAND = {"LArm": 0, "RArm": 3}
ROW_SOLE_POS = {"left": 6, "right": 12}
ROW_SOLE_ROT = {"left": 9, "right": 15}
ROW_COM = 18
N_JAC_ROWS = 21


class WholeBodyError(NaoTeleopError):
    """The whole-body solver could not be built (a missing dependency) or was misused."""


@dataclass(frozen=True)
class WholeBodyConfig:
    """Weights, gains and margins of the whole-body QP.

    Attributes:
        dt: tick period [s].
        velocity_fraction: joint speed bound as a fraction of NAO's limits (as the safety layer).
        hand_gain: K of the hand tasks [1/s] (the seed's K = 10 /s).
        hand_weight, swing_weight, torso_weight, com_weight: task weights (rows in metres or
            radians).
        posture_weight: weight of the pull toward StandInit (per joint) [1/rad^2 scale].
        posture_gain: its gain [1/s].
        damping: weight on the step itself (Levenberg-Marquardt style).
        shrink_m: the support polygon is shrunk by this [m] for the CoM and capture point.
        com_gain: CoM task gain [1/s]; com_speed_mps caps its speed [m/s].
        swing_speed_mps: cap on the swing sole's speed [m/s].
        swing_clearance_m: height the swing sole reaches before it moves sideways [m].
        shift_tolerance_m: distance of the CoM to the future support foot's centre before the
            support switches [m].
        capture_point: constrain the capture point as well as the CoM.
        max_offset_m: (3,) bounds on |swing sole offset| per axis [m].
        torso_gain: gain of the torso orientation task [1/s].
        max_hand_error_m: a hand's error is clipped to this length before the gain [m] (a target
            out of reach pulls steadily instead of overshooting the stretched arm).
        kinematics: ``"auto"`` (MuJoCo if installed, else numpy), ``"mujoco"`` or ``"numpy"``.
    """

    dt: float = 0.01
    velocity_fraction: float = 0.9
    hand_gain: float = 10.0
    hand_weight: float = 1.0
    swing_weight: float = 10.0
    torso_weight: float = 0.1
    com_weight: float = 3.0
    posture_weight: float = 2e-5
    posture_gain: float = 1.0
    damping: float = 1e-4
    shrink_m: float = 0.012
    com_gain: float = 3.0
    com_speed_mps: float = 0.04
    swing_speed_mps: float = 0.08
    swing_clearance_m: float = 0.015
    shift_tolerance_m: float = 0.006
    capture_point: bool = True
    max_offset_m: tuple[float, float, float] = (0.08, 0.06, 0.12)
    torso_gain: float = 5.0
    max_hand_error_m: float = 0.05
    kinematics: str = "auto"

    def __post_init__(self) -> None:
        if self.kinematics not in KINEMATICS:
            raise UnknownNameError("whole-body kinematics", self.kinematics, KINEMATICS)
        for name in ("dt", "velocity_fraction", "hand_weight", "swing_weight", "com_weight"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise InvalidInputError(f"WholeBodyConfig.{name} must be > 0, got {value}")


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
            J[row : row + 3, cols] = np.cross(axes, p - origins).T
            if e >= 2:
                J[row + 3 : row + 6, cols] = axes.T
        for cols, axes, lever, _ in com_cols:
            J[ROW_COM : ROW_COM + 3, cols] = np.cross(axes, lever).T / nao.TOTAL_MASS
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


def _skew(v: FloatArray) -> FloatArray:
    x, y, z = v.tolist()
    return np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])


def _rotation_error(R_goal: FloatArray, R: FloatArray) -> FloatArray:
    """(3,) rotation vector turning ``R`` into ``R_goal`` (both in the same frame), exact log."""
    (e00, e01, e02), (e10, e11, e12), (e20, e21, e22) = (R_goal @ R.T).tolist()
    angle = math.acos(min(max((e00 + e11 + e22 - 1.0) / 2.0, -1.0), 1.0))
    s = math.sin(angle)
    k = 0.5 if s < 1e-9 else angle / (2.0 * s)
    return np.array([k * (e21 - e12), k * (e02 - e20), k * (e10 - e01)])


def _flatten(T: FloatArray) -> FloatArray:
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


def _centroid(polygon: FloatArray) -> FloatArray:
    from naoteleop.geometry import polygon_centroid

    return np.asarray(polygon_centroid(polygon))


def _hull(points: FloatArray) -> FloatArray:
    from naoteleop.geometry import convex_hull

    return np.asarray(convex_hull(points))


# --- The solver ---------------------------------------------------------------------------------


@dataclass
class WholeBodyResult:
    """One tick's output of :meth:`WholeBody.step`.

    Attributes:
        q: (24,) the command [rad] in :data:`JOINT_NAMES` order (limits, speeds, HipYawPitch pair
            respected).
        support: ``"double"``, ``"left"`` or ``"right"``.
        phase: ``"stand"``, ``"shift"``, ``"single"``, ``"land"`` or ``"recenter"``.
        com_xy: (2,) the model CoM's ground projection, world frame [m] (after the step).
        polygon: (k, 2) the support polygon (not shrunk), world frame [m].
        com_margin_m: signed margin of ``com_xy`` to ``polygon`` [m].
        sole_targets: {"left", "right": (3,) sole target in the torso frame [m]}.
        status: the QP's exit flag (1 = optimal; see DAQP), or 0 if the step was held.
        iterations: the QP's active-set iterations.
    """

    q: FloatArray
    support: str
    phase: str
    com_xy: FloatArray
    polygon: FloatArray
    com_margin_m: float
    sole_targets: dict[str, FloatArray] = field(default_factory=dict)
    status: int = 1
    iterations: int = 0


class WholeBody:
    """The ``wb`` solver with its explicit state (support, phase, swing offset, world soles).

    Args:
        q0: (24,) start posture [rad] (:data:`JOINT_NAMES` order), both soles on the floor.
        config: weights and gains.
    """

    def __init__(self, q0: ArrayLike, config: WholeBodyConfig | None = None) -> None:
        self.config = config or WholeBodyConfig()
        self.kinematics = make_kinematics(self.config.kinematics)
        try:
            import daqp
        except ImportError as err:
            raise WholeBodyError("the wb solver needs DAQP: pip install 'daqp>=0.11'") from err
        self._daqp = daqp
        cfg = self.config
        self.lower = np.array([nao.JOINTS[n].lower for n in JOINT_NAMES])
        self.upper = np.array([nao.JOINTS[n].upper for n in JOINT_NAMES])
        speed = np.array([nao.JOINTS[n].velocity for n in JOINT_NAMES]) * cfg.velocity_fraction * cfg.dt
        self.max_step = speed * (1.0 - 1e-6)
        keep = [i for i in range(N_JOINTS) if i != HIP_R]
        self._keep = np.array(keep)
        pair = np.arange(N_JOINTS)
        pair[HIP_L] = HIP_R  # the merged column takes the tighter bound of the two
        self._lo_r = np.maximum(self.lower, self.lower[pair])[keep]
        self._hi_r = np.minimum(self.upper, self.upper[pair])[keep]
        self._step_r = np.minimum(self.max_step, self.max_step[pair])[keep]
        self.posture = np.array([nao.STAND_INIT[n] for n in JOINT_NAMES])
        self._posture_r = self.posture[self._keep]
        self._merge = np.zeros((N_JOINTS, N_VARS))  # q step (24,) = merge @ x (23,)
        self._merge[self._keep, np.arange(N_VARS)] = 1.0
        self._merge[HIP_R, HIP_L] = 1.0
        self._sqrt_w = {
            "hand": math.sqrt(cfg.hand_weight),
            "swing": math.sqrt(cfg.swing_weight),
        }
        self._local_polygons = {side: nao.sole_polygon(side) for side in SIDES}
        self._sole_local = {
            side: [(float(x), float(y)) for x, y in p.tolist()] for side, p in self._local_polygons.items()
        }
        self.reset(q0)

    # --- state -----------------------------------------------------------------------------

    def reset(self, q0: ArrayLike) -> None:
        """Start in double support at ``q0`` (24,): the soles' poses there, laid flat, become
        their places on the floor; the torso's orientation there is the one kept."""
        q: FloatArray = np.array(q0, dtype=float).reshape(-1)
        if q.shape != (N_JOINTS,) or not np.all(np.isfinite(q)):
            raise InvalidInputError(f"WholeBody.reset: expected {N_JOINTS} finite angles {JOINT_NAMES}")
        q = np.clip(q, self.lower, self.upper)
        q[HIP_R] = q[HIP_L]
        self.q = q
        body = self.kinematics(q)
        T = {side: np.eye(4) for side in SIDES}
        for i, side in enumerate(SIDES):
            T[side][:3, :3] = body.rotations[2 + i]
            T[side][:3, 3] = body.positions[2 + i]
        # the world is the left sole's frame at q0, assumed flat on the floor: R_world_sole = I
        R_world_torso = T["left"][:3, :3].T
        p_world_torso = -R_world_torso @ T["left"][:3, 3]
        self.R_world_torso0 = R_world_torso
        self.world_soles: dict[str, FloatArray] = {}
        for side in SIDES:
            W = np.eye(4)
            W[:3, :3] = R_world_torso @ T[side][:3, :3]
            W[:3, 3] = R_world_torso @ T[side][:3, 3] + p_world_torso
            self.world_soles[side] = _flatten(W)
        self.support = "double"
        self.phase = "stand"
        self.target_side: str | None = None
        self.swing_offset = np.zeros(3)
        self._polygons = self._make_polygons()
        self._sole_rows = {side: self.world_soles[side].tolist() for side in SIDES}
        cfg = self.config
        # task rows: hands (6), torso (3), CoM (2), other sole (6); weights are square roots
        self._A = np.zeros((17, N_VARS))
        self._b = np.zeros(17)
        self._w = np.zeros(17)
        self._w[6:9] = math.sqrt(cfg.torso_weight)
        self._w[9:11] = math.sqrt(cfg.com_weight)
        self._C = np.zeros((_N_ROWS, N_VARS))
        self._lower_all = np.full(N_VARS + _N_ROWS, -_FREE)
        self._upper_all = np.full(N_VARS + _N_ROWS, _FREE)
        self._sense = np.zeros(N_VARS + _N_ROWS, dtype=np.int32)
        self._sense[N_VARS : N_VARS + _N_EQ] = 5
        self._swinging_rows = False
        self._polygon_support = ""
        self._model = self._daqp.Model()
        self._model_ready = False
        self.last_qp: tuple[Any, ...] | None = None
        """(H, f, C, lower, upper, sense, x, multipliers) of the last QP (views of buffers that
        the next step overwrites); its bounds come first in lower/upper/sense."""

    def _make_polygons(self) -> dict[str, tuple[FloatArray, FloatArray, FloatArray, FloatArray]]:
        """{support: (polygon (k, 2), normals (k, 2), offsets (k,), centre (2,))}, world frame."""
        points = {}
        for side in SIDES:
            W = self.world_soles[side]
            local = self._local_polygons[side]
            points[side] = local @ W[:2, :2].T + W[:2, 3]
        out = {}
        for support in SUPPORTS:
            pts = np.vstack([points[s] for s in (SIDES if support == "double" else (support,))])
            polygon = _hull(pts)
            normals, offsets = polygon_halfplanes(polygon)
            out[support] = (polygon, normals, offsets, _centroid(polygon))
        return out

    # --- the tick ----------------------------------------------------------------------------

    def step(
        self,
        q: ArrayLike,
        hand_targets: Mapping[str, ArrayLike] | None = None,
        hand_velocities: Mapping[str, ArrayLike] | None = None,
        requested_support: str = "double",
        swing_offset: ArrayLike | None = None,
        posture_weight: float | None = None,
        posture: ArrayLike | None = None,
    ) -> WholeBodyResult:
        """One QP step from the posture ``q`` (24,) [rad] (the last command).

        Args:
            hand_targets: {"LArm", "RArm": (3,) gripper target, torso frame [m]}; a chain left
                out has no hand task (the posture regulariser holds it).
            hand_velocities: the targets' velocities [m/s], fed forward (optional).
            requested_support: ``"double"``, ``"left"`` (stand on the left foot) or ``"right"``.
            swing_offset: (3,) desired swing-sole offset from its place, world axes [m]
                (x forward, y left, z up); ``None`` = (0, 0, 0).
            posture_weight: override of the posture regulariser's weight this tick.
            posture: (24,) this tick's joint goal for the regulariser (the step toward it is
                asked in full); default: a pull toward StandInit at ``posture_gain``.
        """
        cfg = self.config
        if requested_support not in SUPPORTS:
            raise UnknownNameError("support", requested_support, SUPPORTS)
        q_in: FloatArray = np.array(q, dtype=float)
        if q_in.shape != (N_JOINTS,) or not math.isfinite(float(q_in @ q_in)):
            raise InvalidInputError(f"WholeBody.step: q must be {N_JOINTS} finite angles {JOINT_NAMES}")
        q_now: FloatArray = np.minimum(np.maximum(q_in, self.lower), self.upper)
        q_now[HIP_R] = q_now[HIP_L]
        body = self.kinematics(q_now)
        Jr = body.J @ self._merge  # (21, 23): HipYawPitch pair merged
        positions = body.positions

        primary = "left" if self.support == "double" else self.support
        other = "right" if primary == "left" else "left"
        ip, io = (2, 3) if primary == "left" else (3, 2)
        p_s = positions[ip]
        W_s = self.world_soles[primary]
        R_wt = W_s[:3, :3] @ body.rotations[ip].T
        p_wt = W_s[:3, 3] - R_wt @ p_s
        Jw = np.matmul(R_wt, Jr.reshape(7, 3, N_VARS))  # each 3-row block in world axes
        bs, bo = (2, 4) if primary == "left" else (4, 2)  # blocks: sole position, rotation + 1
        Jw_s, Jw_sa = Jw[bs], Jw[bs + 1]
        com_w = R_wt @ body.com + p_wt
        p_wo = R_wt @ positions[io] + p_wt
        A = self._A
        # CoM (2 rows) and the other sole (6 rows), relative to the fixed primary sole
        A[9:11] = (Jw[6] - Jw_s + _skew(com_w - W_s[:3, 3]) @ Jw_sa)[:2]
        A[11:14] = Jw[bo] - Jw_s + _skew(p_wo - W_s[:3, 3]) @ Jw_sa
        A[14:17] = Jw[bo + 1] - Jw_sa
        A[6:9] = -Jw_sa  # the torso's angular velocity in the world
        A[0:6] = Jr[0:6]  # hands, torso frame

        # support state machine (on the model CoM)
        offset = self._checked_offset(swing_offset)
        com_xy = com_w[:2]
        self._state_machine(requested_support, com_w)
        if self.support != "double":
            self._move_swing(offset if self.phase == "single" else np.zeros(3))
        else:
            self.swing_offset = np.zeros(3)
        swinging = self.support != "double"

        dt = cfg.dt
        b = self._b
        w = self._w
        targets = hand_targets or {}
        hand_k = cfg.hand_gain * dt
        for chain, r in (("LArm", 0), ("RArm", 3)):
            goal = targets.get(chain)
            if goal is None:
                w[r : r + 3] = 0.0
                b[r : r + 3] = 0.0
                continue
            gx, gy, gz = np.asarray(goal, dtype=float).tolist()
            px, py, pz = positions[r // 3].tolist()
            ex, ey, ez = gx - px, gy - py, gz - pz
            norm = math.sqrt(ex * ex + ey * ey + ez * ez)
            k = hand_k if norm <= cfg.max_hand_error_m else hand_k * cfg.max_hand_error_m / norm
            ex, ey, ez = k * ex, k * ey, k * ez  # far (out of reach): a steady pull, no overshoot
            if hand_velocities is not None and chain in hand_velocities:
                vx, vy, vz = np.asarray(hand_velocities[chain], dtype=float).tolist()
                ex, ey, ez = ex + dt * vx, ey + dt * vy, ez + dt * vz
            b[r : r + 3] = (ex, ey, ez)
            w[r : r + 3] = self._sqrt_w["hand"]
        b[6:9] = min(cfg.torso_gain * dt, 1.0) * _rotation_error(self.R_world_torso0, R_wt)
        step = cfg.com_gain * dt * (self._com_goal() - com_xy)
        norm = math.hypot(step[0], step[1])
        cap = cfg.com_speed_mps * dt
        if norm > cap:
            step *= cap / norm
        b[9:11] = step
        # the other sole: its drift (double support) or its swing target (single)
        W_o = self.world_soles[other]
        b[11:14] = W_o[:3, 3] + self.swing_offset - p_wo
        b[14:17] = _rotation_error(W_o[:3, :3], R_wt @ body.rotations[io])
        w[11:17] = self._sqrt_w["swing"] if swinging else 0.0

        As = A * w[:, None]
        H = As.T @ As
        f = -(As.T @ (w * b))
        q_r = q_now[self._keep]
        pw = cfg.posture_weight if posture_weight is None else float(posture_weight)
        H.flat[:: N_VARS + 1] += pw + cfg.damping
        if posture is None:  # a slow pull toward StandInit
            f -= (pw * min(cfg.posture_gain * dt, 1.0)) * (self._posture_r - q_r)
        else:  # this tick's joint goal
            f -= pw * (np.asarray(posture, dtype=float)[self._keep] - q_r)

        # bounds (joint limits, speeds); rows: [other sole fixed (6), CoM, capture point]
        lower = self._lower_all
        upper = self._upper_all
        lo = np.minimum(np.maximum(self._lo_r - q_r, -self._step_r), 0.0)
        hi = np.maximum(np.minimum(self._hi_r - q_r, self._step_r), 0.0)
        lower[:N_VARS] = lo
        upper[:N_VARS] = hi
        C = self._C
        sense_changed = swinging != self._swinging_rows
        if swinging:
            if sense_changed:
                C[:_N_EQ] = 0.0
                lower[N_VARS : N_VARS + _N_EQ] = -_FREE
                upper[N_VARS : N_VARS + _N_EQ] = _FREE
                self._sense[N_VARS : N_VARS + _N_EQ] = 0
        else:
            C[:_N_EQ] = A[11:17]
            px, py, pz, rx, ry, rz = (0.5 * b[11:17]).tolist()  # the second sole's drift, corrected
            kp = min(1.0, MAX_DRIFT_M / max(math.sqrt(px * px + py * py + pz * pz), 1e-300))
            kr = min(1.0, MAX_DRIFT_RAD / max(math.sqrt(rx * rx + ry * ry + rz * rz), 1e-300))
            drift = (kp * px, kp * py, kp * pz, kr * rx, kr * ry, kr * rz)
            lower[N_VARS : N_VARS + _N_EQ] = drift
            upper[N_VARS : N_VARS + _N_EQ] = drift
            if sense_changed:
                self._sense[N_VARS : N_VARS + _N_EQ] = 5
        self._swinging_rows = swinging
        polygon, normals, offsets, _ = self._polygons[self.support]
        k = len(offsets)
        if self._polygon_support != self.support:
            C[_N_EQ:] = 0.0
            lower[N_VARS + _N_EQ :] = -_FREE
            self._polygon_support = self.support
        room = np.minimum(offsets + cfg.shrink_m - normals @ com_xy, 0.0)  # <= 0: the room left
        NJ = normals @ A[9:11]
        r0 = _N_EQ
        C[r0 : r0 + k] = NJ
        lower[N_VARS + r0 : N_VARS + r0 + k] = room
        if cfg.capture_point:
            omega = math.sqrt(GRAVITY / max(float(com_w[2]), 0.05))
            r1 = _N_EQ + _MAX_EDGES
            C[r1 : r1 + k] = NJ * (1.0 + 1.0 / (omega * dt))
            lower[N_VARS + r1 : N_VARS + r1 + k] = room
        x, status, iterations = self._solve(H, f, C, upper, lower, sense_changed)
        if status < 1 and not swinging:  # no drift correction: x = 0 is then feasible
            lower[N_VARS : N_VARS + _N_EQ] = 0.0
            upper[N_VARS : N_VARS + _N_EQ] = 0.0
            x, status, more = self._solve(H, f, C, upper, lower, True)
            iterations += more
        if status < 1:
            x = np.zeros(N_VARS)
        x = np.minimum(np.maximum(x, lo), hi)
        q_new = q_now + self._merge @ x
        self.q = q_new

        com_next = com_xy + A[9:11] @ x
        margin = float((normals @ com_next - offsets).min())
        if margin < 0:
            from naoteleop.geometry import signed_margin

            margin = signed_margin(com_next, polygon)
        R_tw = R_wt.T
        sole_targets = {
            primary: positions[ip].copy(),
            other: R_tw @ (W_o[:3, 3] + self.swing_offset - p_wt),
        }
        return WholeBodyResult(
            q=q_new.copy(),
            support=self.support,
            phase=self.phase,
            com_xy=com_next,
            polygon=polygon,
            com_margin_m=margin,
            sole_targets=sole_targets,
            status=status,
            iterations=iterations,
        )

    def _solve(
        self,
        H: FloatArray,
        f: FloatArray,
        C: FloatArray,
        upper: FloatArray,
        lower: FloatArray,
        new_sense: bool,
    ) -> tuple[FloatArray, int, int]:
        """DAQP on a persistent workspace; its working set carries over from the last tick (a
        warm start) unless the constraints' kinds changed (a support switch)."""
        model = self._model
        if not self._model_ready:
            model.setup(H, f, C, upper, lower, self._sense)
            self._model_ready = True
        elif new_sense:
            model.update(H=H, f=f, A=C, bupper=upper, blower=lower, sense=self._sense)
        else:
            model.update(H=H, f=f, A=C, bupper=upper, blower=lower)
        x, _, status, info = model.solve()
        self.last_qp = (H, f, C, lower, upper, self._sense, x, info.get("lam"))
        return np.asarray(x, dtype=float), int(status), int(info["iterations"])

    # --- pieces ------------------------------------------------------------------------------

    def _com_goal(self) -> FloatArray:
        if self.phase == "shift":
            assert self.target_side is not None
            return self._polygons[self.target_side][3]
        return self._polygons[self.support][3]

    def _state_machine(self, request: str, com_w: FloatArray) -> None:
        """One tick of :func:`naoteleop.balance.support.next_phase` (the balancer's own state
        machine) on the model: the world soles and the model CoM ``com_w`` (3,), world frame."""
        from naoteleop.balance.stability import FootGeometry
        from naoteleop.balance.support import SupportState, next_phase

        cfg = self.config
        geo = FootGeometry(_WORLD_ROWS, self._sole_rows, com_w.tolist(), self._sole_local)
        state = SupportState(self.support, self.phase, self.target_side)  # type: ignore[arg-type]
        offset = math.sqrt(float(self.swing_offset @ self.swing_offset))
        new = next_phase(
            state, request, geo, offset,  # type: ignore[arg-type]
            min_margin_m=cfg.shrink_m, shift_tolerance_m=cfg.shift_tolerance_m,
        )  # fmt: skip
        if new.support != self.support:
            self.swing_offset = np.zeros(3)
        self.support, self.phase, self.target_side = new.support, new.phase, new.target_side

    def _checked_offset(self, swing_offset: ArrayLike | None) -> FloatArray:
        if swing_offset is None:
            return np.zeros(3)
        offset = np.array(swing_offset, dtype=float).reshape(-1)
        if offset.shape != (3,) or not np.all(np.isfinite(offset)):
            raise InvalidInputError(f"swing_offset must be a finite (3,) [m], got {swing_offset!r}")
        bound = np.asarray(self.config.max_offset_m)
        offset = np.clip(offset, -bound, bound)
        offset[2] = max(offset[2], 0.0)
        # the swing foot must not step into the support foot
        if self.support == "left":
            offset[1] = min(offset[1], 0.01)
        elif self.support == "right":
            offset[1] = max(offset[1], -0.01)
        return offset

    def _move_swing(self, goal: FloatArray) -> None:
        """Rate-limited move of the swing offset toward ``goal``: up before sideways, sideways
        before down, so the sole never drags along the floor."""
        cfg = self.config
        current = self.swing_offset
        goal = goal.copy()
        clear = cfg.swing_clearance_m
        if float(np.hypot(*(goal[:2] - current[:2]))) > 1e-4:
            if current[2] < clear - 1e-9:
                goal = np.array([current[0], current[1], clear])
            else:
                goal[2] = max(goal[2], clear)
        delta = goal - current
        norm = float(np.linalg.norm(delta))
        cap = cfg.swing_speed_mps * cfg.dt
        if norm > cap:
            delta *= cap / norm
        self.swing_offset = current + delta
        if float(np.linalg.norm(self.swing_offset)) < 1e-9:
            self.swing_offset = np.zeros(3)


class WholeBodyBalancer:
    """:class:`WholeBody` behind :class:`naoteleop.balance.Balancer`'s tick API (``reset``,
    ``update`` -> :class:`~naoteleop.balance.BalanceOutput`), for the scripted balance experiments:
    no hand targets, the arms held by the posture regulariser, the legs' 12 angles returned.

    The QP runs on its own last command (the soles assumed flat), not on the measured angles; the
    measured torso inclination is not used.
    """

    def __init__(self, dt: float = 0.01, *, gain: float | None = None, swing_speed_mps: float = 0.08) -> None:
        self.config = WholeBodyConfig(dt=dt, swing_speed_mps=swing_speed_mps)
        self.gain = self.config.hand_gain if gain is None else float(gain)
        self.damping = self.config.damping
        self._solver: WholeBody | None = None
        self._leg_names = nao.joint_names("LLeg") + nao.joint_names("RLeg")
        self._leg_index = np.array([JOINT_NAMES.index(n) for n in self._leg_names])

    def reset(self, angles: Mapping[str, float]) -> None:
        q = np.array([float(angles.get(n, nao.STAND_INIT[n])) for n in JOINT_NAMES])
        self._solver = WholeBody(q, self.config)
        self.q = self._solver.q.copy()

    @property
    def support(self) -> str:
        return "double" if self._solver is None else self._solver.support

    @property
    def phase(self) -> str:
        return "stand" if self._solver is None else self._solver.phase

    def update(
        self,
        angles: Mapping[str, float],
        requested_support: str,
        swing_foot_offset: ArrayLike | None = None,
        torso_angle_x: float | None = None,
        torso_angle_y: float | None = None,
    ) -> Any:
        from naoteleop.balance import BalanceOutput

        if self._solver is None:
            self.reset(angles)
        assert self._solver is not None
        out = self._solver.step(self.q, None, None, requested_support, swing_foot_offset)
        self.q = out.q
        return BalanceOutput(
            leg_angles=dict(zip(self._leg_names, out.q[self._leg_index].tolist(), strict=True)),
            support=out.support,
            phase=out.phase,
            com_xy=out.com_xy,
            polygon=out.polygon,
            com_margin_m=out.com_margin_m,
            com_target_xy=self._solver._com_goal(),
            swing_offset=self._solver.swing_offset.copy(),
            sole_targets=out.sole_targets,
        )
