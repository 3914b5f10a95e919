"""Drawing a :class:`~naoteleop.view.scene.Scene` with viser: the scene's handles (the NAO's
links, targets, the person, the support polygon and CoM, the simulator's shapes), the panel's text
and viser's lazy import. Used by the live view and the player
(:mod:`~naoteleop.view.server`)."""

from __future__ import annotations

import math
import time
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from naoteleop import kinematics, nao
from naoteleop.errors import DependencyMissingError
from naoteleop.nao import FloatArray
from naoteleop.view.capture import ARM_CHAINS, GeomShapes
from naoteleop.view.scene import (
    BONES,
    FOOT_THICKNESS_M,
    HEAD_RADIUS_M,
    TORSO_BOX,
    Scene,
    link_shapes,
)

if TYPE_CHECKING:
    from viser import SceneNodeHandle, ViserServer

PANEL_RATE_HZ = 10.0
RAW_SHOWN_FROM_M = 0.005  # the unprojected target is drawn where it is this far from the goal

NAO_RGB = (70, 110, 200)
FOOT_RGB = (60, 60, 70)
TARGET_RGB = {"LArm": (230, 40, 40), "RArm": (230, 40, 40), "LLeg": (200, 0, 160), "RLeg": (200, 0, 160)}
RAW_RGB = (255, 150, 0)
PERSON_RGB = (20, 150, 60)
SUPPORT_RGB = {"double": (40, 160, 40), "left": (30, 120, 220), "right": (220, 120, 30)}
COM_OK_RGB = (20, 180, 20)
COM_BAD_RGB = (220, 20, 20)
SIM_RGB = (150, 150, 150)
GEOM_OPACITY = 0.25


def viser_module() -> Any:
    """viser, imported on first use, or :class:`DependencyMissingError` with the install line."""
    try:
        import viser
    except ImportError as err:
        raise DependencyMissingError(
            f"the browser view needs viser ({err}): pip install 'naoteleop[view]'"
        ) from err
    return viser


def _wxyz(R: FloatArray) -> FloatArray:
    return kinematics.quaternion_from_matrix(R)


def _capsule_mesh(
    end: FloatArray, radius: float, segments: int = 12, rings: int = 4
) -> tuple[NDArray[np.float32], NDArray[np.uint32]]:
    """(V, 3) vertices and (F, 3) faces of a capsule from the origin to ``end`` [m]."""
    length = float(np.linalg.norm(end))
    axis = end / length
    helper = np.array([1.0, 0.0, 0.0]) if abs(axis[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    u = np.cross(axis, helper)
    u /= np.linalg.norm(u)
    v = np.cross(axis, u)
    # profile: (height along the axis, radius) from the bottom pole to the top pole
    lower = [(-radius * math.cos(a), radius * math.sin(a)) for a in np.linspace(0, math.pi / 2, rings + 1)]
    upper = [
        (length + radius * math.sin(a), radius * math.cos(a)) for a in np.linspace(0, math.pi / 2, rings + 1)
    ]
    profile = lower + upper
    angles = np.linspace(0, 2 * math.pi, segments, endpoint=False)
    verts = [h * axis + r * (math.cos(a) * u + math.sin(a) * v) for h, r in profile for a in angles]
    faces = []
    for i in range(len(profile) - 1):
        for j in range(segments):
            a, b = i * segments + j, i * segments + (j + 1) % segments
            c, d = a + segments, b + segments
            faces += [(a, b, d), (a, d, c)]
    return np.array(verts, dtype=np.float32), np.array(faces, dtype=np.uint32)


def _segments_padded(points: FloatArray, count: int) -> NDArray[np.float32]:
    """(count, 2, 3) ``points`` (k, 2, 3) padded with zero-length segments at the first point."""
    out = np.zeros((count, 2, 3), dtype=np.float32)
    k = min(len(points), count)
    if k:
        out[:k] = points[:k]
        out[k:] = points[0, 0]
    return out


def _loop(polygon: FloatArray) -> FloatArray:
    """(k, 2, 3) the closed outline of a (k, 3) polygon."""
    if len(polygon) < 2:
        return np.zeros((0, 2, 3))
    return np.stack([polygon, np.roll(polygon, -1, axis=0)], axis=1)


class SceneDrawer:
    """The viser handles of the view and :meth:`draw` to move them to a :class:`Scene`.

    Args:
        server: a ``viser.ViserServer``.
        label: shown at the top of the panel (the run's name).
        geoms: the simulator's geoms to draw as well, or None.
    """

    def __init__(self, server: ViserServer, label: str, geoms: GeomShapes | None = None) -> None:
        self.server = server
        self.label = label
        scene = server.scene
        server.gui.configure_theme(show_logo=False, show_share_button=False, control_width="medium")
        scene.set_up_direction("+z")
        scene.configure_default_lights(enabled=True, cast_shadow=False)  # shadows cost much in software GL
        server.initial_camera.position = (0.95, -1.05, 0.6)
        server.initial_camera.look_at = (0.0, -0.17, 0.2)
        scene.add_grid("/floor", width=2.0, height=2.0, cell_size=0.1, section_size=0.5, plane="xy")
        self.links = {}
        for shape in link_shapes():
            verts, faces = _capsule_mesh(shape.end, shape.radius)
            self.links[shape.name] = scene.add_mesh_simple(
                f"/nao/{shape.name}", verts, faces, color=NAO_RGB
            )  # fmt: skip
        centre, half = TORSO_BOX
        self.torso_offset = np.array(centre)
        self.torso = scene.add_box("/nao/torso", dimensions=tuple(2 * np.array(half)), color=NAO_RGB)
        self.head = scene.add_icosphere("/nao/head", radius=HEAD_RADIUS_M, color=NAO_RGB)
        length = nao.FOOT_LENGTH_FRONT + nao.FOOT_LENGTH_REAR
        self.foot_offset = np.array(
            [(nao.FOOT_LENGTH_FRONT - nao.FOOT_LENGTH_REAR) / 2, 0, FOOT_THICKNESS_M / 2]
        )
        foot = (length, 2 * nao.FOOT_HALF_WIDTH, FOOT_THICKNESS_M)
        self.feet = {
            side: scene.add_box(f"/nao/{side}_foot", dimensions=foot, color=FOOT_RGB)
            for side in ("left", "right")
        }
        self.targets = {
            c: scene.add_icosphere(f"/targets/{c}", radius=0.018, color=TARGET_RGB[c]) for c in nao.CHAINS
        }
        self.raw = {
            c: scene.add_icosphere(
                f"/targets/{c}_raw", radius=0.014, color=RAW_RGB, opacity=0.6, visible=False
            )
            for c in ARM_CHAINS
        }
        self.person = scene.add_line_segments(
            "/person", _segments_padded(np.zeros((0, 2, 3)), len(BONES)), PERSON_RGB, thickness=0.012
        )
        self.polygon = scene.add_line_segments(
            "/support", _segments_padded(np.zeros((0, 2, 3)), 8), SUPPORT_RGB["double"], thickness=0.006
        )
        self.com = scene.add_icosphere("/com/point", radius=0.015, color=COM_OK_RGB)
        self.com_ground = scene.add_icosphere("/com/ground", radius=0.012, color=COM_OK_RGB)
        self.com_line = scene.add_line_segments("/com/drop", np.zeros((1, 2, 3)), COM_OK_RGB, thickness=0.003)
        self.geoms = geoms
        self.geom_handles: list[SceneNodeHandle] = []
        if geoms is not None:
            self._add_geoms(geoms)
        self.panel = server.gui.add_markdown(f"**{label}**")
        self.toggle_nao = server.gui.add_checkbox("NAO model (kinematics)", True)
        self.toggle_person = server.gui.add_checkbox("person (retargeted frame)", True)
        self.toggle_nao.on_update(lambda _: self._set_visible("/nao", self.toggle_nao.value))
        self.toggle_person.on_update(lambda _: self._show_person(self.toggle_person.value))
        if geoms is not None:
            self.toggle_sim = server.gui.add_checkbox("MuJoCo geoms", True)
            self.toggle_sim.on_update(lambda _: self._show_geoms(self.toggle_sim.value))
        self._panel_at = -math.inf
        self._com_ok: bool | None = None
        self._support: str | None = None
        self.frames_drawn = 0

    def _set_visible(self, prefix: str, visible: bool) -> None:
        for h in (*self.links.values(), self.torso, self.head, *self.feet.values()):
            h.visible = visible

    def _show_person(self, visible: bool) -> None:
        self.person.visible = visible

    def _show_geoms(self, visible: bool) -> None:
        for h in self.geom_handles:
            h.visible = visible

    def _add_geoms(self, geoms: GeomShapes) -> None:
        scene = self.server.scene
        h: SceneNodeHandle
        for k, (kind, size) in enumerate(zip(geoms.types.tolist(), geoms.sizes, strict=True)):
            name = f"/mujoco/{k}"
            if kind == 6:  # box
                h = scene.add_box(name, dimensions=tuple(2 * size), color=SIM_RGB, opacity=GEOM_OPACITY)
            elif kind == 2:  # sphere
                h = scene.add_icosphere(name, radius=float(size[0]), color=SIM_RGB, opacity=GEOM_OPACITY)
            elif kind in (3, 5):  # capsule, cylinder: half-length size[1] along z
                end = np.array([0.0, 0.0, 2 * size[1]])
                verts, faces = _capsule_mesh(end, float(size[0]))
                verts = verts - np.array([0.0, 0.0, size[1]], dtype=np.float32)
                h = scene.add_mesh_simple(name, verts, faces, color=SIM_RGB, opacity=GEOM_OPACITY)
            else:
                h = scene.add_icosphere(name, radius=float(np.max(size)), color=SIM_RGB, opacity=GEOM_OPACITY)
            self.geom_handles.append(h)

    def draw(self, s: Scene, *, force_panel: bool = False) -> None:
        """Move every handle to ``s`` (one atomic update for the browsers)."""
        handle: SceneNodeHandle
        with self.server.atomic():
            for name, handle in self.links.items():
                T = s.links[name]
                handle.position = T[:3, 3]
                handle.wxyz = _wxyz(T[:3, :3])
            self.torso.position = s.torso[:3, :3] @ self.torso_offset + s.torso[:3, 3]
            self.torso.wxyz = _wxyz(s.torso[:3, :3])
            self.head.position = s.head
            for side, handle in self.feet.items():
                T = s.feet[side]
                handle.position = T[:3, :3] @ self.foot_offset + T[:3, 3]
                handle.wxyz = _wxyz(T[:3, :3])
            for chain, handle in self.targets.items():
                if chain in s.targets:
                    handle.position = s.targets[chain]
                handle.visible = chain in s.targets
            for chain, handle in self.raw.items():
                shown = chain in s.raw_targets and chain in s.targets
                shown = (
                    shown
                    and float(np.linalg.norm(s.raw_targets[chain] - s.targets[chain])) > RAW_SHOWN_FROM_M
                )
                if shown:
                    handle.position = s.raw_targets[chain]
                handle.visible = shown
            self.person.points = _segments_padded(s.person, len(BONES))
            self.polygon.points = _segments_padded(_loop(s.polygon), 8)
            if s.support != self._support:
                self._support = s.support
                self.polygon.colors = np.tile(
                    np.array(SUPPORT_RGB.get(s.support, (0, 0, 0)), np.uint8), (8, 2, 1)
                )
            ok = not (s.margin_m < 0)
            if ok != self._com_ok:
                self._com_ok = ok
                rgb = COM_OK_RGB if ok else COM_BAD_RGB
                self.com.color = rgb
                self.com_ground.color = rgb
            self.com.position = s.com
            self.com_ground.position = s.com_ground
            self.com_line.points = np.array([[s.com, s.com_ground]], dtype=np.float32)
            if s.geom_poses is not None and len(s.geom_poses) == len(self.geom_handles):
                for handle, pose in zip(self.geom_handles, s.geom_poses, strict=True):
                    handle.position = pose[:, 3]
                    handle.wxyz = _wxyz(pose[:, :3])
            now = time.monotonic()
            if force_panel or now - self._panel_at >= 1.0 / PANEL_RATE_HZ:
                self._panel_at = now
                self.panel.content = panel_text(self.label, s)
        self.frames_drawn += 1


def panel_text(label: str, s: Scene) -> str:
    """The panel's markdown: run time, tick time, per-chain error, safety, tracking and support."""

    def mm(value: float) -> str:
        return "-" if not math.isfinite(value) else f"{1000 * value:.1f}"

    errors = " | ".join(f"{c} {mm(s.errors_m[c])}" for c in nao.CHAINS)
    tick = "-" if not math.isfinite(s.tick_us) else f"{s.tick_us:.0f} us"
    return (
        f"**{label}**\n\n"
        f"| | |\n|---|---|\n"
        f"| run time | {s.t:.2f} s |\n"
        f"| tick | {tick} |\n"
        f"| tracking | {s.mode} |\n"
        f"| support | {s.support} |\n"
        f"| CoM margin | {mm(s.margin_m)} mm |\n"
        f"| safety interventions | {s.interventions} |\n\n"
        f"error [mm]: {errors}"
    )
