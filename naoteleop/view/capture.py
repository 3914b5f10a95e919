"""Snapshots of ticks (taken on the control thread), a run's view recording, and reading one back.

* :func:`take` copies what the view needs out of a :class:`naoteleop.controller.TickEvent`.
* :class:`Recorder` keeps a snapshot every ``1 / rate_hz`` of run time and writes ``view.npz``
  into the run's folder, which ``naoteleop view RUN_DIR`` plays back.
* :func:`load` reads a run folder's ``view.npz`` or a bag written by ``naoteleop run --record``
  (the bag's skeleton is retargeted again for the person's torso rotation; the CoM and margin
  come from :func:`naoteleop.balance.stability` of the measured angles).

No viser here.
"""

from __future__ import annotations

import json
import math
import shutil
import tempfile
import zipfile
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from naoteleop import nao
from naoteleop.errors import FileFormatError
from naoteleop.nao import FloatArray
from naoteleop.runlog import ColumnFile
from naoteleop.skeleton import OPENNI_JOINTS
from naoteleop.view.scene import JOINT_NAMES, Snapshot

RECORD_FILE = "view.npz"
RECORD_RATE_HZ = 30.0
ARM_CHAINS: tuple[str, ...] = ("LArm", "RArm")
MAX_POLYGON = 8  # a hull of two soles' four contact points


@dataclass(frozen=True)
class GeomShapes:
    """A simulator's drawn geoms (G of them): (G,) MuJoCo geom types, (G, 3) sizes [m], (G, 4) rgba."""

    types: np.ndarray
    sizes: FloatArray
    rgba: FloatArray


class SimGeoms:
    """Reads a MuJoCo robot's geoms (``robot.model``/``robot.data``; mujoco is not imported).

    Attributes:
        types, sizes, rgba: (G,) MuJoCo geom types, (G, 3) sizes, (G, 4) colours of the drawn
            geoms (the floor plane left out).
    """

    def __init__(self, robot: Any) -> None:
        self.model, self.data = robot.model, robot.data
        plane = 0  # mjGEOM_PLANE
        self.ids = np.flatnonzero(np.asarray(self.model.geom_type) != plane)
        self.types = np.asarray(self.model.geom_type)[self.ids].copy()
        self.sizes = np.asarray(self.model.geom_size)[self.ids].copy()
        self.rgba = np.asarray(self.model.geom_rgba)[self.ids].copy()
        self.torso_id = int(robot.model.body("torso").id)

    def shapes(self) -> GeomShapes:
        return GeomShapes(self.types.copy(), self.sizes.copy(), self.rgba.copy())

    def poses(self) -> FloatArray:
        """(G, 3, 4) the geoms' world poses [R | p] now."""
        out = np.empty((len(self.ids), 3, 4))
        out[:, :, :3] = np.asarray(self.data.geom_xmat)[self.ids].reshape(-1, 3, 3)
        out[:, :, 3] = np.asarray(self.data.geom_xpos)[self.ids]
        return out

    def torso_pose(self) -> FloatArray:
        T = np.eye(4)
        T[:3, :3] = np.asarray(self.data.xmat[self.torso_id]).reshape(3, 3)
        T[:3, 3] = self.data.xpos[self.torso_id]
        return T


def sim_geoms(robot: Any) -> SimGeoms | None:
    """:class:`SimGeoms` for a MuJoCo robot, else None."""
    if getattr(robot, "name", "") == "mujoco" and hasattr(robot, "model") and hasattr(robot, "data"):
        return SimGeoms(robot)
    return None


_SKELETON_INDEX: dict[tuple[str, ...], np.ndarray] = {}


def _openni_columns(joint_names: tuple[str, ...]) -> np.ndarray:
    cols = _SKELETON_INDEX.get(joint_names)
    if cols is None:
        cols = np.array([joint_names.index(n) for n in OPENNI_JOINTS])
        _SKELETON_INDEX[joint_names] = cols
    return cols


def take(event: Any, geoms: SimGeoms | None = None, *, with_geoms: bool = True) -> Snapshot:
    """A :class:`Snapshot` of ``event`` (a :class:`naoteleop.controller.TickEvent`): copies only."""
    c, info, motion = event.controller, event.info, event.motion
    if motion is None:  # a live feed (camera): its freshest frame
        frame = event.skeleton
        skeleton = np.array(
            [
                frame.joints[n] if frame is not None and frame.is_valid(n) else (np.nan,) * 3
                for n in OPENNI_JOINTS
            ],
            dtype=float,
        )
    else:
        cols = _openni_columns(tuple(motion.joint_names))
        skeleton = np.array(motion.positions[event.frame_index][cols], dtype=float)
        skeleton[~np.asarray(motion.valid[event.frame_index][cols], dtype=bool)] = np.nan
    return Snapshot(
        t=float(event.t),
        angles=np.array(event.measured, dtype=float),
        mode=info.mode,
        support=info.support,
        targets={k: np.array(v, dtype=float) for k, v in info.targets.items()},
        raw_targets={k: np.array(c.raw_points[k], dtype=float) for k in ARM_CHAINS if k in c.raw_points},
        com_xy=np.array(info.com_xy, dtype=float),
        polygon=np.array(info.polygon, dtype=float),
        margin_m=float(info.com_margin_m),
        tick_us=float(event.tick_us),
        interventions=int(c.interventions),
        skeleton=skeleton,
        person_rotation=np.array(c.retargeter.last_R, dtype=float),
        mirror=bool(c.config.mirror),
        torso_pose=None if geoms is None else geoms.torso_pose(),
        geom_poses=None if geoms is None or not with_geoms else geoms.poses(),
    )


class Recorder:
    """Keeps a snapshot every ``1 / rate_hz`` of run time (a simulator's geom poses included, as
    float32); :meth:`save` writes them. Use as :attr:`RunOptions.on_tick`.

    Memory does not grow with the run: every ``chunk`` snapshots are packed (:func:`pack`) and
    appended to one ``.npy`` per array in a temporary folder; :meth:`save` streams them into
    ``view.npz``. ``snapshots`` holds the ones not yet packed.
    """

    def __init__(self, robot: Any = None, rate_hz: float = RECORD_RATE_HZ, *, chunk: int = 256) -> None:
        self.period = 1.0 / rate_hz
        self.geoms = sim_geoms(robot)
        self.snapshots: list[Snapshot] = []
        self.chunk = chunk
        self._next_t = -math.inf
        self._spill_dir: tempfile.TemporaryDirectory[str] | None = None
        self._files: dict[str, ColumnFile] = {}

    def __call__(self, event: Any) -> None:
        if event.t + 1e-9 < self._next_t:
            return
        self._next_t = event.t + self.period
        self.snapshots.append(take(event, self.geoms))
        if len(self.snapshots) >= self.chunk:
            self._spill()

    def _spill(self) -> None:
        """Append the snapshots held to the folder's columns and let them go."""
        if not self.snapshots:
            return
        arrays = pack(self.snapshots, {}, None if self.geoms is None else self.geoms.shapes())
        if self._spill_dir is None:
            self._spill_dir = tempfile.TemporaryDirectory(prefix="naoteleop-view-")
        for name, rows in arrays.items():
            if name in _CONSTANT_ARRAYS:
                continue
            file = self._files.get(name)
            if file is None:
                path = Path(self._spill_dir.name) / f"{name}.npy"
                file = self._files[name] = ColumnFile(path, rows.shape[1:], rows.dtype.str)
            file.append(rows)
        self.snapshots = []

    def save(self, out_dir: Path | str, meta: dict[str, Any] | None = None) -> Path:
        """Write ``out_dir/view.npz`` (compressed; float32 positions) and return its path."""
        path = Path(out_dir) / RECORD_FILE
        path.parent.mkdir(parents=True, exist_ok=True)
        shapes = None if self.geoms is None else self.geoms.shapes()
        if self._spill_dir is None:  # a short run: all in memory
            arrays: dict[str, Any] = pack(self.snapshots, meta or {}, shapes)
            np.savez_compressed(path, **arrays)
            return path
        self._spill()
        for file in self._files.values():
            file.close()
        constants = {k: v for k, v in pack([], meta or {}, shapes).items() if k in _CONSTANT_ARRAYS}
        if "geom_poses" not in self._files:
            constants = {k: v for k, v in constants.items() if not k.startswith("geom_")}
        # what np.savez_compressed writes: each column's file is a .npy already, copied into its zip
        # member 1 MiB at a time (never a whole column in memory)
        with zipfile.ZipFile(path, "w", compression=zipfile.ZIP_DEFLATED, allowZip64=True) as zf:
            for name, file in self._files.items():
                with file.path.open("rb") as column, zf.open(f"{name}.npy", "w", force_zip64=True) as member:
                    shutil.copyfileobj(column, member, 1 << 20)
            for name, value in constants.items():
                with zf.open(f"{name}.npy", "w", force_zip64=True) as member:
                    np.lib.format.write_array(member, np.asarray(value), allow_pickle=False)
        self._spill_dir.cleanup()
        self._spill_dir, self._files = None, {}
        return path


_CONSTANT_ARRAYS = ("meta", "geom_types", "geom_sizes", "geom_rgba")
"""The arrays of :func:`pack` that are not one row per snapshot."""


def chained(*callbacks: Callable[[Any], None] | None) -> Callable[[Any], None] | None:
    """One ``on_tick`` calling each given callback in turn (None if none given)."""
    calls = [c for c in callbacks if c is not None]
    if not calls:
        return None
    if len(calls) == 1:
        return calls[0]

    def call_all(event: Any) -> None:
        for call in calls:
            call(event)

    return call_all


def _chain_rows(items: Sequence[dict[str, FloatArray]], chains: Sequence[str]) -> np.ndarray:
    out = np.full((len(items), len(chains), 3), np.nan, dtype=np.float32)
    for i, d in enumerate(items):
        for k, c in enumerate(chains):
            if c in d:
                out[i, k] = d[c]
    return out


def pack(
    snapshots: Sequence[Snapshot], meta: dict[str, Any], shapes: GeomShapes | None = None
) -> dict[str, np.ndarray]:
    """The arrays of ``view.npz`` (N snapshots; the simulator's geoms if ``shapes``)."""
    n = len(snapshots)
    polygons = np.full((n, MAX_POLYGON, 2), np.nan, dtype=np.float32)
    for i, s in enumerate(snapshots):
        poly = np.asarray(s.polygon).reshape(-1, 2)[:MAX_POLYGON]
        polygons[i, : len(poly)] = poly
    nan3 = np.full((len(OPENNI_JOINTS), 3), np.nan)
    nan44 = np.full((4, 4), np.nan)
    out = {
        "t": np.array([s.t for s in snapshots], dtype=float),
        "angles": np.array([s.angles for s in snapshots], dtype=np.float32).reshape(n, len(JOINT_NAMES)),
        "mode": np.array([s.mode for s in snapshots], dtype="U8"),
        "support": np.array([s.support for s in snapshots], dtype="U8"),
        "targets": _chain_rows([s.targets for s in snapshots], nao.CHAINS),
        "raw_targets": _chain_rows([s.raw_targets for s in snapshots], nao.CHAINS),
        "com_xy": np.array([s.com_xy for s in snapshots], dtype=np.float32).reshape(n, 2),
        "polygon": polygons,
        "margin_m": np.array([s.margin_m for s in snapshots], dtype=float),
        "tick_us": np.array([s.tick_us for s in snapshots], dtype=float),
        "interventions": np.array([s.interventions for s in snapshots], dtype=np.int64),
        "skeleton": np.array(
            [nan3 if s.skeleton is None else s.skeleton for s in snapshots], dtype=np.float32
        ).reshape(n, len(OPENNI_JOINTS), 3),
        "person_rotation": np.array(
            [np.full((3, 3), np.nan) if s.person_rotation is None else s.person_rotation for s in snapshots],
            dtype=float,
        ).reshape(n, 3, 3),
        "torso_pose": np.array(
            [nan44 if s.torso_pose is None else s.torso_pose for s in snapshots], dtype=float
        ).reshape(n, 4, 4),
        "mirror": np.array([s.mirror for s in snapshots], dtype=bool),
        "meta": np.array(json.dumps(meta, default=str)),
    }
    if shapes is not None and all(s.geom_poses is not None for s in snapshots):
        out["geom_types"] = np.asarray(shapes.types)
        out["geom_sizes"] = np.asarray(shapes.sizes)
        out["geom_rgba"] = np.asarray(shapes.rgba)
        out["geom_poses"] = np.array([s.geom_poses for s in snapshots], dtype=np.float32).reshape(
            n, len(shapes.types), 3, 4
        )
    return out


def unpack(arrays: Any) -> tuple[list[Snapshot], dict[str, Any]]:
    """Snapshots and meta from the arrays of :func:`pack` (an ``np.load`` result); the meta's
    ``"geoms"`` holds the :class:`GeomShapes` where the run had a simulator."""
    try:
        t = np.asarray(arrays["t"], dtype=float)
        geoms = np.asarray(arrays["geom_poses"], dtype=float) if "geom_poses" in arrays else None
        out = []
        for i in range(len(t)):
            rot = np.asarray(arrays["person_rotation"][i], dtype=float)
            pose = np.asarray(arrays["torso_pose"][i], dtype=float)
            out.append(
                Snapshot(
                    t=float(t[i]),
                    angles=np.asarray(arrays["angles"][i], dtype=float),
                    mode=str(arrays["mode"][i]),
                    support=str(arrays["support"][i]),
                    targets=_chains_of(arrays["targets"][i]),
                    raw_targets=_chains_of(arrays["raw_targets"][i]),
                    com_xy=np.asarray(arrays["com_xy"][i], dtype=float),
                    polygon=np.asarray(arrays["polygon"][i], dtype=float),
                    margin_m=float(arrays["margin_m"][i]),
                    tick_us=float(arrays["tick_us"][i]),
                    interventions=int(arrays["interventions"][i]),
                    skeleton=np.asarray(arrays["skeleton"][i], dtype=float),
                    person_rotation=rot if np.isfinite(rot).all() else None,
                    mirror=bool(arrays["mirror"][i]),
                    torso_pose=pose if np.isfinite(pose).all() else None,
                    geom_poses=None if geoms is None else geoms[i],
                )
            )
        meta = json.loads(str(arrays["meta"]))
        if geoms is not None:
            meta["geoms"] = GeomShapes(
                np.asarray(arrays["geom_types"]),
                np.asarray(arrays["geom_sizes"]),
                np.asarray(arrays["geom_rgba"]),
            )
    except (KeyError, ValueError, IndexError) as exc:
        raise FileFormatError(f"not a naoteleop view recording ({exc})") from exc
    return out, meta


def _chains_of(rows: np.ndarray) -> dict[str, FloatArray]:
    return {
        c: np.asarray(rows[k], dtype=float) for k, c in enumerate(nao.CHAINS) if np.isfinite(rows[k]).all()
    }


def load(path: Path | str) -> tuple[list[Snapshot], dict[str, Any]]:
    """The snapshots of a finished run: a run folder holding ``view.npz``, the ``view.npz`` itself,
    or a bag (folder or ``.mcap``) written by ``naoteleop run --record``."""
    p = Path(path)
    npz = p / RECORD_FILE if p.is_dir() else p
    if npz.suffix == ".npz" and npz.is_file():
        try:
            with np.load(npz, allow_pickle=False) as arrays:
                snapshots, meta = unpack(arrays)
        except (OSError, ValueError) as exc:
            raise FileFormatError(f"{npz}: cannot read the view recording ({exc})") from exc
        if not snapshots:
            raise FileFormatError(f"{npz}: the recording holds no tick")
        return snapshots, meta
    if p.suffix == ".mcap" or (p.is_dir() and any(p.glob("*.mcap"))):
        return load_bag(p)
    raise FileFormatError(
        f"{p}: neither a run folder with {RECORD_FILE} (written by naoteleop run/replay/demo/experiment) "
        "nor a bag written by naoteleop run --record"
    )


def _at(times: FloatArray, t: float) -> int:
    """Index of the last of ``times`` not later than ``t`` (0 if none)."""
    return max(int(np.searchsorted(times, t + 1e-9, side="right")) - 1, 0)


def load_bag(path: Path | str, rate_hz: float = RECORD_RATE_HZ) -> tuple[list[Snapshot], dict[str, Any]]:
    """Snapshots of a bag written by ``naoteleop run --record``, ``rate_hz`` of run time."""
    from naoteleop import balance, record
    from naoteleop.retarget import Retargeter

    rec = record.read_bag(path)
    states = rec.states
    if len(states.times) == 0:
        raise FileFormatError(f"{path}: the bag has no /joint_states to draw the robot from")
    motion = rec.motion() if len(rec.skeleton.times) else None
    rotations: list[FloatArray] = []
    skeletons: list[FloatArray] = []
    if motion is not None:
        retargeter = Retargeter()
        cols = _openni_columns(tuple(motion.joint_names))
        for i in range(len(motion)):
            retargeter.update(motion.frame(i))
            rotations.append(retargeter.last_R.copy())
            sk = np.array(motion.positions[i][cols], dtype=float)
            sk[~np.asarray(motion.valid[i][cols], dtype=bool)] = np.nan
            skeletons.append(sk)
    column = {n: k for k, n in enumerate(states.names)}
    missing = [n for n in JOINT_NAMES if n not in column]
    if missing:
        raise FileFormatError(f"{path}: /joint_states lacks {', '.join(missing)}")
    order = np.array([column[n] for n in JOINT_NAMES])
    support_t, support_v = rec.support
    out = []
    next_t = -math.inf
    for i, t in enumerate(np.asarray(states.times, dtype=float)):
        if t + 1e-9 < next_t:
            continue
        next_t = t + 1.0 / rate_hz
        angles = np.asarray(states.positions[i], dtype=float)[order]
        support = str(support_v[_at(support_t, t)]) if len(support_t) else "double"
        named = dict(zip(JOINT_NAMES, angles.tolist(), strict=True))
        stab = balance.stability(named, support if support in balance.SUPPORTS else "double")
        targets = {}
        for chain, (tt, pos) in rec.targets.items():
            if len(tt) and tt[0] <= t + 1e-9:
                targets[chain] = np.asarray(pos[_at(tt, t)], dtype=float)
        k = _at(motion.times, t) if motion is not None else -1
        out.append(
            Snapshot(
                t=float(t),
                angles=angles,
                mode="track" if targets else "ready",
                support=support,
                targets=targets,
                com_xy=stab.com_xy,
                polygon=stab.polygon,
                margin_m=stab.margin_m,
                skeleton=skeletons[k] if k >= 0 else None,
                person_rotation=rotations[k] if k >= 0 else None,
            )
        )
    return out, {"source": f"bag:{rec.path}", "complete": rec.complete}
