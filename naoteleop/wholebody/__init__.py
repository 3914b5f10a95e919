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

from naoteleop.wholebody.adapter import WholeBodyBalancer
from naoteleop.wholebody.body import (
    EFFECTORS,
    HAND_CHAINS,
    HIP_L,
    HIP_R,
    JOINT_NAMES,
    KINEMATICS,
    N_JAC_ROWS,
    N_JOINTS,
    N_VARS,
    ROW_COM,
    ROW_HAND,
    ROW_SOLE_POS,
    ROW_SOLE_ROT,
    SUPPORTS,
    BodyState,
    MujocoKinematics,
    NumpyKinematics,
    WholeBodyError,
    make_kinematics,
    polygon_halfplanes,
    rotation_error,
)
from naoteleop.wholebody.config import WholeBodyConfig
from naoteleop.wholebody.solver import WholeBody, WholeBodyResult

__all__ = [
    "EFFECTORS",
    "HAND_CHAINS",
    "HIP_L",
    "HIP_R",
    "JOINT_NAMES",
    "KINEMATICS",
    "N_JAC_ROWS",
    "N_JOINTS",
    "N_VARS",
    "ROW_COM",
    "ROW_HAND",
    "ROW_SOLE_POS",
    "ROW_SOLE_ROT",
    "SUPPORTS",
    "BodyState",
    "MujocoKinematics",
    "NumpyKinematics",
    "WholeBody",
    "WholeBodyBalancer",
    "WholeBodyConfig",
    "WholeBodyError",
    "WholeBodyResult",
    "make_kinematics",
    "polygon_halfplanes",
    "rotation_error",
]
