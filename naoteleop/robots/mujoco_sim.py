"""A physics-simulated NAO in MuJoCo, built at run time from :mod:`naoteleop.nao`.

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

:class:`MujocoRobot` is the :class:`~naoteleop.robots.base.Robot` adapter. ``RobotState.extra``
holds world-frame readings for reports: ``torso_height_m``, ``torso_x_m``, ``torso_y_m``,
``com_world_x_m``, ``com_world_y_m``, ``com_world_z_m``, ``left_sole_height_m``,
``right_sole_height_m`` (lowest corner of each sole box above the floor) and ``tilt_deg``.

Rendering: offscreen PNG frames need EGL or OSMesa; ``MUJOCO_GL`` is set to ``egl`` when it is
unset and there is no display, just before the first use of ``mujoco`` imports it (importing this
module neither imports ``mujoco`` nor changes the environment). When no GL context can be made,
:meth:`MujocoRobot.render_png` raises :class:`~naoteleop.errors.BackendError` saying so, and the
``frames_dir`` option warns once and goes on without frames.
"""

from __future__ import annotations

import importlib
import os
import sys
import warnings
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from naoteleop import kinematics, nao
from naoteleop.errors import BackendError, InvalidInputError, UnknownNameError
from naoteleop.nao import FloatArray
from naoteleop.robots.base import Robot, RobotState


class _LazyMujoco:
    """Stands in for the ``mujoco`` module until an attribute is first read; then imports it,
    having chosen the offscreen GL (``MUJOCO_GL``, read once by ``import mujoco``)."""

    def __getattr__(self, name: str) -> Any:
        if "mujoco" not in sys.modules and "MUJOCO_GL" not in os.environ and not os.environ.get("DISPLAY"):
            os.environ["MUJOCO_GL"] = "egl"
        return getattr(importlib.import_module("mujoco"), name)


mujoco: Any = _LazyMujoco()

FALL_TILT_RAD = np.deg2rad(45.0)
"""Torso inclination beyond which the robot counts as fallen."""

SOLE_BOX_HALF_THICKNESS = 0.005  # [m]
TIMESTEP_S = 0.002
LEG_KP = 150.0  # [N m/rad]
ARM_KP = 15.0
LEG_KV = 3.0  # [N m s/rad]
ARM_KV = 0.3
LEG_ARMATURE = 0.003  # [kg m^2] reflected rotor inertia (gearbox), an estimate
ARM_ARMATURE = 0.001
JOINT_DAMPING = 0.05  # [N m s/rad]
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


def tilt_angles(R_world_torso: FloatArray) -> tuple[float, float]:
    """(AngleX roll, AngleY pitch) [rad] of a torso orientation, ALMemory's convention:
    ``R = Rz(yaw) Ry(AngleY) Rx(AngleX)``; AngleY > 0 leans forward."""
    from naoteleop.rotations import tilt_from_rotation

    return tilt_from_rotation(R_world_torso)


class MujocoRobot(Robot):
    """The simulated NAO. Starts standing on both soles in ``initial`` (default
    :data:`naoteleop.nao.STAND_INIT`) and lets the contact settle for ``settle_s``.

    Args:
        initial: {joint: angle [rad]} start posture (missing joints: StandInit's value).
        timestep: physics step [s].
        settle_s: simulated time to settle before time 0 [s].
        viewer: open mujoco's passive viewer (only if a display exists; otherwise warns).
        frames_dir: write a PNG frame every ``frame_period_s`` of simulated time there
            (needs EGL or OSMesa; warns once and writes none if there is no GL).
        frame_period_s: period of those frames [s].
        width, height: frame size [px].
        leg_kp, arm_kp, leg_kv, arm_kv: servo gains [N m/rad], [N m s/rad].
    """

    name = "mujoco"
    simulated = True
    has_imu = True
    has_contacts = True
    has_ground_truth = True

    def __init__(
        self,
        initial: Mapping[str, float] | None = None,
        *,
        timestep: float = TIMESTEP_S,
        settle_s: float = 0.5,
        viewer: bool = False,
        frames_dir: str | Path | None = None,
        frame_period_s: float = 0.05,
        width: int = 320,
        height: int = 240,
        leg_kp: float = LEG_KP,
        arm_kp: float = ARM_KP,
        leg_kv: float = LEG_KV,
        arm_kv: float = ARM_KV,
    ) -> None:
        self.model = build_model(
            timestep=timestep, leg_kp=leg_kp, arm_kp=arm_kp, leg_kv=leg_kv, arm_kv=arm_kv
        )
        self.data = mujoco.MjData(self.model)
        m = self.model
        self.joint_names: tuple[str, ...] = nao.BODY_JOINTS
        self._qpos_adr = np.array([m.jnt_qposadr[m.joint(n).id] for n in self.joint_names])
        self._act_ids = np.array([m.actuator(n).id for n in self.joint_names])
        self._lower = np.array([nao.JOINTS[n].lower for n in self.joint_names])
        self._upper = np.array([nao.JOINTS[n].upper for n in self.joint_names])
        self._speed = np.array([nao.JOINTS[n].velocity for n in self.joint_names])
        self._index = {n: i for i, n in enumerate(self.joint_names)}
        self._torso_id = m.body("torso").id
        self._floor_id = m.geom("floor").id
        self._sole_geoms = {m.geom("l_sole_box").id, m.geom("r_sole_box").id}
        self._sole_site = {"left": m.site("l_sole").id, "right": m.site("r_sole").id}
        self._q_sensor_adr = np.array([m.sensor_adr[m.sensor(f"q_{n}").id] for n in self.joint_names])
        self._quat_adr = m.sensor_adr[m.sensor("torso_quat").id]
        self._fsr_adr = {
            "left": m.sensor_adr[m.sensor("fsr_left").id],
            "right": m.sensor_adr[m.sensor("fsr_right").id],
        }
        self._nonsole = np.ones(m.ngeom, dtype=bool)
        self._nonsole[list(self._sole_geoms)] = False
        self._nonsole[self._floor_id] = False
        self._fraction = 1.0
        self._fell = False
        self._time0 = 0.0
        self._frames_dir = Path(frames_dir) if frames_dir is not None else None
        self._frame_period_s = frame_period_s
        self._next_frame_s = 0.0
        self._frame_index = 0
        self._renderer: Any = None
        self._render_failed: str | None = None
        self._size = (width, height)
        self._viewer: Any = None

        start = dict(nao.STAND_INIT)
        if initial is not None:
            for name, value in initial.items():
                if name not in nao.JOINTS:
                    raise UnknownNameError("joint", name, nao.JOINTS)
                start[name] = float(value)
        q0 = np.clip(np.array([start[n] for n in self.joint_names]), self._lower, self._upper)
        self._place_standing(q0)
        self._target = q0.copy()
        self._steps_settle(settle_s)
        self._fell = self._check_fell()
        self._time0 = float(self.data.time)
        if self._frames_dir is not None:
            self._frames_dir.mkdir(parents=True, exist_ok=True)
        if viewer:
            self._open_viewer()

    # --- set-up ------------------------------------------------------------------------------

    def _place_standing(self, q0: FloatArray) -> None:
        """Torso pose such that both soles lie flat on the floor (the left sole's orientation)."""
        angles = dict(zip(self.joint_names, q0.tolist(), strict=True))
        T_left = kinematics.fk("LLeg", [angles[n] for n in nao.joint_names("LLeg")])
        T_right = kinematics.fk("RLeg", [angles[n] for n in nao.joint_names("RLeg")])
        R_world_torso = T_left[:3, :3].T
        lowest = min(
            float((R_world_torso @ T[:3, :3] @ np.array([*c, 0.0]) + R_world_torso @ T[:3, 3])[2])
            for T, side in ((T_left, "left"), (T_right, "right"))
            for c in nao.sole_polygon(side)
        )
        mid = (T_left[:3, 3] + T_right[:3, 3]) / 2
        position = -R_world_torso @ mid
        position[2] = -lowest + 1e-4
        d = self.data
        mujoco.mj_resetData(self.model, d)
        d.qpos[:3] = position
        d.qpos[3:7] = kinematics.quaternion_from_matrix(R_world_torso)
        d.qpos[self._qpos_adr] = q0
        d.ctrl[self._act_ids] = q0
        mujoco.mj_forward(self.model, d)

    def _steps_settle(self, seconds: float) -> None:
        n = round(seconds / self.model.opt.timestep)
        if n > 0:
            mujoco.mj_step(self.model, self.data, nstep=n)

    def _open_viewer(self) -> None:
        if not os.environ.get("DISPLAY") and not os.environ.get("WAYLAND_DISPLAY"):
            warnings.warn("MujocoRobot(viewer=True): no display; running headless", stacklevel=3)
            return
        try:
            import mujoco.viewer

            self._viewer = mujoco.viewer.launch_passive(self.model, self.data)
        except Exception as exc:  # the viewer is a convenience: never stop a run for it
            warnings.warn(f"MujocoRobot: cannot open the viewer ({exc}); running headless", stacklevel=3)

    # --- Robot interface ---------------------------------------------------------------------

    def read(self) -> RobotState:
        d = self.data
        q = d.sensordata[self._q_sensor_adr]  # the joint encoders
        angles = dict(zip(self.joint_names, q.tolist(), strict=True))
        R = self.torso_rotation()
        angle_x, angle_y = tilt_angles(R)
        forces = {side: float(d.sensordata[adr]) for side, adr in self._fsr_adr.items()}
        com = d.subtree_com[self._torso_id]
        extra = {
            "torso_height_m": float(d.xpos[self._torso_id][2]),
            "torso_x_m": float(d.xpos[self._torso_id][0]),
            "torso_y_m": float(d.xpos[self._torso_id][1]),
            "com_world_x_m": float(com[0]),
            "com_world_y_m": float(com[1]),
            "com_world_z_m": float(com[2]),
            "left_sole_height_m": self.sole_height("left"),
            "right_sole_height_m": self.sole_height("right"),
            "tilt_deg": float(np.rad2deg(self.tilt())),
        }
        return RobotState(
            time_s=float(d.time) - self._time0,
            angles=angles,
            torso_angle_x=angle_x,
            torso_angle_y=angle_y,
            foot_force_n=forces,
            fell=self._fell,
            extra=extra,
        )

    def command(self, angles: Mapping[str, float], fraction_max_speed: float = 1.0) -> None:
        if not 0.0 < fraction_max_speed <= 1.0:
            raise InvalidInputError(f"fraction_max_speed must be in (0, 1], got {fraction_max_speed}")
        target = self._target.copy()
        for name, value in angles.items():
            if name not in self._index:
                if name in nao.JOINTS:  # hands: accepted, not modelled
                    continue
                raise UnknownNameError("joint", name, self.joint_names)
            if not np.isfinite(value):
                raise InvalidInputError(f"command for {name} is not finite: {value}")
            target[self._index[name]] = float(value)
        self._target = np.clip(target, self._lower, self._upper)
        self._fraction = fraction_max_speed

    def advance(self, dt: float) -> None:
        if not np.isfinite(dt) or dt < 0:
            raise InvalidInputError(f"advance: dt must be a finite time >= 0 [s], got {dt}")
        m, d = self.model, self.data
        h = m.opt.timestep
        n = round(dt / h)
        # NAO's DCM takes a new set-point every 10 ms; the servo's speed limit caps its change
        ctrl = d.ctrl[self._act_ids]
        max_step = self._speed * self._fraction * (n * h)
        d.ctrl[self._act_ids] = ctrl + np.clip(self._target - ctrl, -max_step, max_step)
        if self._frames_dir is None:
            if n > 0:
                mujoco.mj_step(m, d, nstep=n)
        else:
            for _ in range(n):
                mujoco.mj_step(m, d)
                if d.time - self._time0 >= self._next_frame_s:
                    self._write_frame()
        if not np.all(np.isfinite(d.qpos)):
            raise BackendError("MuJoCo: the simulation diverged (non-finite state)")
        if not self._fell:
            self._fell = self._check_fell()
        if self._viewer is not None:
            self._viewer.sync()

    def close(self) -> None:
        if self._viewer is not None:
            self._viewer.close()
            self._viewer = None
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None

    # --- readings ----------------------------------------------------------------------------

    def torso_rotation(self) -> FloatArray:
        """(3, 3) R_world_torso from the torso orientation sensor."""
        quat = self.data.sensordata[self._quat_adr : self._quat_adr + 4]
        R = np.empty(9)
        mujoco.mju_quat2Mat(R, quat)
        return R.reshape(3, 3)

    def tilt(self) -> float:
        """Angle between the torso's z axis and the vertical [rad]."""
        return float(np.arccos(np.clip(self.torso_rotation()[2, 2], -1.0, 1.0)))

    def sole_height(self, side: str) -> float:
        """Height of the lowest corner of a sole's contact polygon above the floor [m]."""
        site = self._sole_site[side]
        R = self.data.site_xmat[site].reshape(3, 3)
        corners = nao.sole_polygon(side)
        z = self.data.site_xpos[site][2] + corners @ R[2, :2]
        return float(z.min())

    def sole_pose(self, side: str) -> FloatArray:
        """(4, 4) the sole site's pose in the world."""
        site = self._sole_site[side]
        T = np.eye(4)
        T[:3, :3] = self.data.site_xmat[site].reshape(3, 3)
        T[:3, 3] = self.data.site_xpos[site]
        return T

    def ground_truth_contacts(self, support: str) -> FloatArray:
        """(4 or 8, 2) the supporting soles' contact points (:func:`naoteleop.nao.sole_polygon`)
        projected on the floor, world frame [m]."""
        sides = ("left", "right") if support == "double" else (support,)
        points = []
        for side in sides:
            T = self.sole_pose(side)
            points.append(nao.sole_polygon(side) @ T[:2, :2].T + T[:2, 3])
        return np.vstack(points)

    def ground_truth_com(self) -> FloatArray:
        """(3,) MuJoCo's whole-body centre of mass (the torso's subtree) in the world frame [m]."""
        return np.array(self.data.subtree_com[self.model.body("torso").id])

    def floor_contacts(self) -> list[str]:
        """Names of the bodies whose geoms touch the floor now."""
        d, m = self.data, self.model
        geoms = d.contact.geom[: d.ncon]
        out = []
        for g1, g2 in geoms:
            if self._floor_id in (g1, g2):
                other = g2 if g1 == self._floor_id else g1
                out.append(m.body(m.geom_bodyid[other]).name)
        return out

    def _check_fell(self) -> bool:
        if self.tilt() > FALL_TILT_RAD:
            return True
        d = self.data
        if d.ncon == 0:
            return False
        geoms = d.contact.geom[: d.ncon]
        with_floor = (geoms == self._floor_id).any(axis=1)
        other = np.where(geoms[:, 0] == self._floor_id, geoms[:, 1], geoms[:, 0])
        return bool(np.any(with_floor & self._nonsole[other]))

    # --- rendering ---------------------------------------------------------------------------

    def render_png(self, path: str | Path, camera: str = "side") -> Path:
        """Render the current state offscreen to a PNG file; raises :class:`BackendError` if no
        offscreen GL (EGL or OSMesa) is available."""
        if self._render_failed is not None:
            raise BackendError(self._render_failed)
        try:
            if self._renderer is None:
                self._renderer = mujoco.Renderer(self.model, height=self._size[1], width=self._size[0])
            self._renderer.update_scene(self.data, camera=camera)
            pixels = self._renderer.render()
        except Exception as exc:
            self._render_failed = (
                f"MuJoCo offscreen rendering is unavailable (MUJOCO_GL={os.environ.get('MUJOCO_GL')}): "
                f"{exc}; install EGL or OSMesa (apt-get install libosmesa6, MUJOCO_GL=osmesa)"
            )
            raise BackendError(self._render_failed) from exc
        out = Path(path)
        import matplotlib.image

        matplotlib.image.imsave(out, pixels)
        return out

    def _write_frame(self) -> None:
        assert self._frames_dir is not None
        self._next_frame_s += self._frame_period_s
        if self._render_failed is not None:
            return
        try:
            self.render_png(self._frames_dir / f"frame_{self._frame_index:05d}.png")
            self._frame_index += 1
        except BackendError as exc:
            warnings.warn(f"{exc}; no frames written", stacklevel=2)
