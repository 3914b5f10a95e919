"""A physics-simulated NAO in MuJoCo, built at run time from :mod:`naoteleop.nao`.

The model is :mod:`naoteleop.robots.mujoco_model` (built with ``mujoco.MjSpec`` from the project's
own data; no URDF or mesh is read; its docstring lists the bodies, joints, shapes, sites, actuators
and sensors). Its names stay importable from here.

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

import os
import warnings
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from naoteleop import kinematics, nao
from naoteleop.errors import BackendError, InvalidInputError, UnknownNameError
from naoteleop.nao import FloatArray
from naoteleop.robots.base import Robot, RobotState, check_fraction, indexed_targets
from naoteleop.robots.mujoco_model import (
    ARM_ARMATURE,
    ARM_KP,
    ARM_KV,
    FRICTION,
    JOINT_DAMPING,
    LEG_ARMATURE,
    LEG_KP,
    LEG_KV,
    SOLE_BOX_HALF_THICKNESS,
    TIMESTEP_S,
    build_model,
    build_spec,
    effector_offsets,
    mujoco,
    servo_lag_s,
    sole_box,
)

__all__ = [
    "ARM_ARMATURE",
    "ARM_KP",
    "ARM_KV",
    "FALL_TILT_RAD",
    "FRICTION",
    "JOINT_DAMPING",
    "LEG_ARMATURE",
    "LEG_KP",
    "LEG_KV",
    "SOLE_BOX_HALF_THICKNESS",
    "TIMESTEP_S",
    "MujocoRobot",
    "build_model",
    "build_spec",
    "effector_offsets",
    "sole_box",
    "tilt_angles",
]

FALL_TILT_RAD = np.deg2rad(45.0)
"""Torso inclination beyond which the robot counts as fallen."""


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
        self.arm_servo_lag_s = servo_lag_s(arm_kp, arm_kv)
        self.arm_servo_stiffness = float(arm_kp)  # [N m/rad] what the torque feed-forward divides by
        self.arm_joint_damping = JOINT_DAMPING  # [N m s/rad] the hinges' passive damping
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
        fraction = check_fraction(fraction_max_speed)
        target = self._target.copy()
        for i, value in indexed_targets(angles, self._index):
            target[i] = value
        self._target = np.clip(target, self._lower, self._upper)
        self._fraction = fraction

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
