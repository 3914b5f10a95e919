"""The MuJoCo model of the NAO, built at run time from :mod:`naoteleop.nao` (:func:`build_spec`,
:func:`build_model`); :class:`~naoteleop.robots.mujoco_sim.MujocoRobot` drives it.

The model (:func:`build_spec`) is made with ``mujoco.MjSpec`` from the project's own data, no URDF
or mesh is read:

* a free-floating torso (free joint) and one body per joint of :data:`naoteleop.nao.BODY_JOINTS`
  (hands left out), placed at the joint origins of :func:`naoteleop.kinematics.joint_frames` at
  q = 0; bodies are torso-aligned at q = 0 (the URDF's link convention), so the masses, CoMs and
  inertias of :data:`naoteleop.nao.LINKS` go in unchanged (``fullinertia`` has the same order
  ``(ixx, iyy, izz, ixy, ixz, iyz)``);
* hinge joints about the zero-pose MDH z axes, with the URDF limits;
* collision shapes: a box torso, a sphere head, capsules for the limbs, and one box per sole
  spanning the contact polygon (:data:`naoteleop.nao.SOLE_POLYGON_LEFT` / ``_RIGHT``) with its
  bottom face on the sole plane 0.04511 m below the ankle; the robot's geoms collide with the floor
  only (no self-collision);
* sites ``l_sole``, ``r_sole``, ``l_gripper``, ``r_gripper`` at the kinematic effectors, and an
  ``imu`` site in the torso;
* position actuators (``kp``, ``kv``) with the torque limits ``nao.JOINTS[...].effort`` and the
  joint limits as control range; the adapter moves the actuators' set-points toward the commanded
  targets at most at ``nao.JOINTS[...].velocity * fraction_max_speed`` (like NAO's servos);
* sensors: joint angles, torso orientation (framequat), gyro, accelerometer, and one touch sensor
  per sole (sum of the normal contact forces on the sole, like the sum of NAO's four FSRs).

``mujoco`` is imported on first use (:data:`mujoco`, a stand-in until then), choosing the offscreen
GL first: importing this module neither imports ``mujoco`` nor changes the environment.
"""

from __future__ import annotations

import importlib
import os
import sys
from typing import Any

import numpy as np

from naoteleop import kinematics, nao
from naoteleop.nao import FloatArray


class _LazyMujoco:
    """Stands in for the ``mujoco`` module until an attribute is first read; then imports it,
    having chosen the offscreen GL (``MUJOCO_GL``, read once by ``import mujoco``)."""

    def __getattr__(self, name: str) -> Any:
        if "mujoco" not in sys.modules and "MUJOCO_GL" not in os.environ and not os.environ.get("DISPLAY"):
            os.environ["MUJOCO_GL"] = "egl"
        return getattr(importlib.import_module("mujoco"), name)


mujoco: Any = _LazyMujoco()

SOLE_BOX_HALF_THICKNESS = 0.005  # [m]
TIMESTEP_S = 0.002
LEG_KP = 150.0  # [N m/rad]
ARM_KP = 15.0
LEG_KV = 3.0  # [N m s/rad]
ARM_KV = 0.3
LEG_ARMATURE = nao.LEG_ROTOR_INERTIA  # [kg m^2] reflected rotor inertia (gearbox), an estimate
ARM_ARMATURE = nao.ARM_ROTOR_INERTIA
JOINT_DAMPING = 0.05  # [N m s/rad]


def servo_lag_s(kp: float, kv: float) -> float:
    """[s] how far a hinge of this model with a position servo of stiffness ``kp`` [N m/rad] and
    velocity gain ``kv`` [N m s/rad] trails a ramp: the torque balance kp e = (kv + damping) v at
    a constant speed v (0 for a servo without stiffness)."""
    return (kv + JOINT_DAMPING) / kp if kp > 0.0 else 0.0


FRICTION = (1.0, 0.005, 0.0001)

_FLOOR_CONTYPE, _FLOOR_CONAFFINITY = 1, 2
_ROBOT_CONTYPE, _ROBOT_CONAFFINITY = 2, 1  # robot-floor only: (2 & 2) != 0, robot-robot: 0

_SIDE_OF_LEG = {"LLeg": "left", "RLeg": "right"}


def _link_of_joint() -> dict[str, nao.Link]:
    return {link.joint: link for link in nao.LINKS if link.joint is not None}


def _capsule(body: Any, start: tuple[float, float, float], end: tuple[float, float, float], r: float) -> None:
    geom = body.add_geom()
    geom.type = mujoco.mjtGeom.mjGEOM_CAPSULE
    geom.fromto = [*start, *end]
    geom.size = [r, 0.0, 0.0]
    _robot_geom(geom)


def _box(
    body: Any, center: tuple[float, float, float], half: tuple[float, float, float], name: str = ""
) -> Any:
    geom = body.add_geom()
    if name:
        geom.name = name
    geom.type = mujoco.mjtGeom.mjGEOM_BOX
    geom.pos = list(center)
    geom.size = list(half)
    _robot_geom(geom)
    return geom


def _robot_geom(geom: Any) -> None:
    geom.contype = _ROBOT_CONTYPE
    geom.conaffinity = _ROBOT_CONAFFINITY
    geom.friction = list(FRICTION)
    geom.rgba = [0.85, 0.85, 0.9, 1.0]
    geom.mass = 0.0
    geom.density = 0.0


def sole_box(side: str) -> tuple[FloatArray, FloatArray]:
    """((3,) centre, (3,) half sizes) of a sole's collision box in its ankle-roll body [m].

    The box spans the bounding rectangle of the sole's contact polygon; its bottom face lies on
    the sole plane, ``FOOT_HEIGHT`` below the ankle.
    """
    polygon = nao.sole_polygon(side)
    lo, hi = polygon.min(axis=0), polygon.max(axis=0)
    center = np.array([(lo[0] + hi[0]) / 2, (lo[1] + hi[1]) / 2, -nao.FOOT_HEIGHT + SOLE_BOX_HALF_THICKNESS])
    half = np.array([(hi[0] - lo[0]) / 2, (hi[1] - lo[1]) / 2, SOLE_BOX_HALF_THICKNESS])
    return center, half


def _add_shapes(body: Any, link_name: str) -> None:
    """Simple collision shapes of a link, in its torso-aligned body frame (origin on the joint)."""
    if link_name == "torso":
        _box(body, (-0.01, 0.0, 0.02), (0.045, 0.06, 0.075))
    elif link_name == "Head":
        geom = body.add_geom()
        geom.type = mujoco.mjtGeom.mjGEOM_SPHERE
        geom.pos = [0.0, 0.0, 0.055]
        geom.size = [0.06, 0.0, 0.0]
        _robot_geom(geom)
    elif link_name in ("LBicep", "RBicep"):
        s = 1.0 if link_name[0] == "L" else -1.0
        _capsule(body, (0.015, 0.0, 0.0), (0.09, s * 0.012, 0.0), 0.025)
    elif link_name in ("LForeArm", "RForeArm"):
        _capsule(body, (0.01, 0.0, 0.0), (0.05, 0.0, 0.0), 0.022)
    elif link_name in ("l_wrist", "r_wrist"):
        _capsule(body, (0.01, 0.0, 0.0), (0.06, 0.0, -0.008), 0.02)
    elif link_name in ("LThigh", "RThigh"):
        _capsule(body, (0.0, 0.0, -0.015), (0.0, 0.0, -0.085), 0.032)
    elif link_name in ("LTibia", "RTibia"):
        _capsule(body, (0.0, 0.0, -0.015), (0.0, 0.0, -0.08), 0.03)
    elif link_name in ("l_ankle", "r_ankle"):
        side = "left" if link_name[0] == "l" else "right"
        center, half = sole_box(side)
        sole = _box(body, tuple(center), tuple(half), name=f"{link_name[0]}_sole_box")
        sole.rgba = [0.3, 0.3, 0.35, 1.0]
        # the ankle block above the sole (touches the floor only if the foot rolls far over)
        _box(body, (0.02, 0.0, -0.02), (0.04, 0.025, 0.012))


def effector_offsets() -> dict[str, tuple[str, FloatArray]]:
    """{site name: (joint whose body carries it, (3,) position in that body [m])} for the four
    kinematic effectors, read off :func:`kinematics.joint_frames` at q = 0."""
    out: dict[str, tuple[str, FloatArray]] = {}
    for chain_name in nao.CHAINS:
        model = nao.chain(chain_name)
        frames = kinematics.joint_frames(chain_name, np.zeros(model.dof))
        out[model.effector] = (model.joints[-1], frames[-1, :3, 3] - frames[-2, :3, 3])
    return out


def build_spec(
    *,
    timestep: float = TIMESTEP_S,
    leg_kp: float = LEG_KP,
    arm_kp: float = ARM_KP,
    leg_kv: float = LEG_KV,
    arm_kv: float = ARM_KV,
) -> Any:
    """The NAO on a floor as a ``mujoco.MjSpec`` (not yet compiled). See the module docstring."""
    spec = mujoco.MjSpec()
    spec.modelname = "nao_h25"
    spec.compiler.inertiafromgeom = mujoco.mjtInertiaFromGeom.mjINERTIAFROMGEOM_FALSE
    spec.compiler.degree = False
    spec.option.timestep = timestep
    spec.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    spec.option.cone = mujoco.mjtCone.mjCONE_PYRAMIDAL

    floor = spec.worldbody.add_geom()
    floor.name = "floor"
    floor.type = mujoco.mjtGeom.mjGEOM_PLANE
    floor.size = [2.0, 2.0, 0.05]
    floor.contype = _FLOOR_CONTYPE
    floor.conaffinity = _FLOOR_CONAFFINITY
    floor.friction = list(FRICTION)
    floor.rgba = [0.55, 0.6, 0.55, 1.0]
    light = spec.worldbody.add_light()
    light.pos = [0.0, -1.0, 2.0]
    light.dir = [0.0, 0.5, -1.0]

    torso_link = nao.LINKS[0]
    torso = spec.worldbody.add_body()
    torso.name = "torso"
    torso.pos = [0.0, 0.0, 0.35]
    torso.add_freejoint().name = "root"
    _set_inertial(torso, torso_link)
    _add_shapes(torso, "torso")
    imu = torso.add_site()
    imu.name = "imu"
    imu.pos = [-0.008, 0.006, 0.029]

    links = _link_of_joint()
    sites = effector_offsets()
    site_of_joint = {joint: (name, pos) for name, (joint, pos) in sites.items()}
    for chain_name in nao.ALL_CHAINS:
        model = nao.chain(chain_name)
        frames = kinematics.joint_frames(chain_name, np.zeros(model.dof))
        parent, parent_origin = torso, np.zeros(3)
        kp, kv = (leg_kp, leg_kv) if chain_name.endswith("Leg") else (arm_kp, arm_kv)
        armature = LEG_ARMATURE if chain_name.endswith("Leg") else ARM_ARMATURE
        for i, joint_name in enumerate(model.joints):
            link = links[joint_name]
            origin = frames[i, :3, 3]
            body = parent.add_body()
            body.name = link.name
            body.pos = (origin - parent_origin).tolist()
            _set_inertial(body, link)
            info = nao.JOINTS[joint_name]
            hinge = body.add_joint()
            hinge.name = joint_name
            hinge.type = mujoco.mjtJoint.mjJNT_HINGE
            hinge.axis = frames[i, :3, 2].tolist()
            hinge.range = [info.lower, info.upper]
            hinge.limited = mujoco.mjtLimited.mjLIMITED_TRUE
            hinge.armature = armature
            hinge.damping = [JOINT_DAMPING, 0.0, 0.0]
            hinge.solref_limit = [0.004, 1.0]
            _add_shapes(body, link.name)
            if joint_name in site_of_joint:
                site_name, site_pos = site_of_joint[joint_name]
                site = body.add_site()
                site.name = site_name
                site.pos = site_pos.tolist()
                if site_name.endswith("sole"):
                    side = "left" if site_name[0] == "l" else "right"
                    center, half = sole_box(side)
                    touch = body.add_site()
                    touch.name = f"{site_name}_touch"
                    touch.type = mujoco.mjtGeom.mjGEOM_BOX
                    touch.pos = center.tolist()
                    touch.size = (half + np.array([0.003, 0.003, 0.004])).tolist()
                    touch.rgba = [0.0, 0.0, 0.0, 0.0]
            act = spec.add_actuator()
            act.name = joint_name
            act.target = joint_name
            act.trntype = mujoco.mjtTrn.mjTRN_JOINT
            act.set_to_position(kp=kp, kv=kv)
            act.ctrllimited = mujoco.mjtLimited.mjLIMITED_TRUE
            act.ctrlrange = [info.lower, info.upper]
            act.forcelimited = mujoco.mjtLimited.mjLIMITED_TRUE
            act.forcerange = [-info.effort, info.effort]
            sensor = spec.add_sensor()
            sensor.name = f"q_{joint_name}"
            sensor.type = mujoco.mjtSensor.mjSENS_JOINTPOS
            sensor.objtype = mujoco.mjtObj.mjOBJ_JOINT
            sensor.objname = joint_name
            parent, parent_origin = body, origin

    for name, kind, objtype, objname in (
        ("torso_quat", mujoco.mjtSensor.mjSENS_FRAMEQUAT, mujoco.mjtObj.mjOBJ_SITE, "imu"),
        ("gyro", mujoco.mjtSensor.mjSENS_GYRO, mujoco.mjtObj.mjOBJ_SITE, "imu"),
        ("accelerometer", mujoco.mjtSensor.mjSENS_ACCELEROMETER, mujoco.mjtObj.mjOBJ_SITE, "imu"),
        ("fsr_left", mujoco.mjtSensor.mjSENS_TOUCH, mujoco.mjtObj.mjOBJ_SITE, "l_sole_touch"),
        ("fsr_right", mujoco.mjtSensor.mjSENS_TOUCH, mujoco.mjtObj.mjOBJ_SITE, "r_sole_touch"),
    ):
        sensor = spec.add_sensor()
        sensor.name = name
        sensor.type = kind
        sensor.objtype = objtype
        sensor.objname = objname

    camera = spec.worldbody.add_camera()
    camera.name = "side"
    camera.mode = mujoco.mjtCamLight.mjCAMLIGHT_TARGETBODYCOM
    camera.targetbody = "torso"
    camera.pos = [0.9, -0.9, 0.45]
    return spec


def _set_inertial(body: Any, link: nao.Link) -> None:
    body.explicitinertial = True
    body.mass = link.mass
    body.ipos = list(link.com)
    body.fullinertia = list(link.inertia)


def build_model(**options: float) -> Any:
    """The compiled ``mujoco.MjModel`` of :func:`build_spec`."""
    return build_spec(**options).compile()
