"""The columnar stream on disk (:class:`ColumnFile`) and the writer (:class:`RunLogWriter`)."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import BinaryIO

import numpy as np

from naoteleop.nao import SUPPORTS, FloatArray
from naoteleop.runlog.log import MAX_POLYGON_VERTICES, RunLog
from naoteleop.runlog.stats import RunStats

# --- The columnar stream -----------------------------------------------------------------------

_HEADER_BYTES = 128  # magic (6) + version (2) + length (2) + a padded dict: room for any shape


class ColumnFile:
    """A ``.npy`` file that rows are appended to; the header (with the row count) is rewritten
    by :meth:`close`, and after every :meth:`append` so that a killed run leaves a readable file."""

    def __init__(self, path: Path, row_shape: tuple[int, ...], dtype: str = "<f8") -> None:
        self.path = path
        self.row_shape = row_shape
        self.dtype = np.dtype(dtype)
        self.rows = 0
        self._file: BinaryIO = open(path, "wb")  # noqa: SIM115 - kept open for appends; close()
        self._write_header()

    def _write_header(self) -> None:
        shape = (self.rows, *self.row_shape)
        text = f"{{'descr': '{self.dtype.str}', 'fortran_order': False, 'shape': {shape}, }}"
        text = text.ljust(_HEADER_BYTES - 10 - 1) + "\n"
        header = b"\x93NUMPY\x01\x00" + len(text).to_bytes(2, "little") + text.encode("latin1")
        self._file.seek(0)
        self._file.write(header)
        self._file.seek(0, 2)

    def append(self, block: np.ndarray) -> None:
        """Append (k, *row_shape) rows."""
        data = np.ascontiguousarray(block, dtype=self.dtype)
        self._file.write(data.tobytes())
        self.rows += len(data)
        self._write_header()
        self._file.flush()

    def close(self) -> None:
        if not self._file.closed:
            self._write_header()
            self._file.close()


# --- The writer --------------------------------------------------------------------------------


@dataclass
class _Buffer:
    """``capacity`` preallocated rows of every column."""

    capacity: int
    joints: int
    chains: int
    t: FloatArray = field(init=False)
    commanded: FloatArray = field(init=False)
    measured: FloatArray = field(init=False)
    support: np.ndarray = field(init=False)
    com_xy: FloatArray = field(init=False)
    polygon: FloatArray = field(init=False)
    margin: FloatArray = field(init=False)
    tilt: FloatArray = field(init=False)
    tick: FloatArray = field(init=False)
    targets: FloatArray = field(init=False)
    reached: FloatArray = field(init=False)
    size: int = 0

    def __post_init__(self) -> None:
        n, j, c = self.capacity, self.joints, self.chains
        # filled, not np.empty: the pages are resident from the start, so that the memory a run
        # takes is its bound from the first tick, not a figure creeping up to it
        self.t = np.full(n, np.nan)
        self.commanded = np.full((n, j), np.nan)
        self.measured = np.full((n, j), np.nan)
        self.support = np.zeros(n, dtype=np.int8)
        self.com_xy = np.full((n, 2), np.nan)
        self.polygon = np.full((n, MAX_POLYGON_VERTICES, 2), np.nan)
        self.margin = np.full(n, np.nan)
        self.tilt = np.full(n, np.nan)
        self.tick = np.full(n, np.nan)
        self.targets = np.full((n, c, 3), np.nan)
        self.reached = np.full((n, c, 3), np.nan)

    COLUMNS = ("t", "commanded", "measured", "support", "com_xy", "polygon", "margin", "tilt", "tick",
               "targets", "reached")  # fmt: skip

    def column(self, name: str) -> np.ndarray:
        return np.asarray(getattr(self, name))[: self.size]


class RunLogWriter:
    """Builds a :class:`RunLog` tick by tick in bounded memory (see the module docstring).

    Args:
        joint_names: (J,) the columns of the commands.
        chains: the effector chains of ``targets`` and ``reached``.
        stream_dir: write every tick's columns there (created), or ``None`` (memory only).
        max_rows: the decimated in-memory copy holds at most this many rows (even, >= 2).
        chunk_rows: rows buffered before a chunk goes to the stream and the statistics.
    """

    def __init__(
        self,
        joint_names: Sequence[str],
        chains: Sequence[str],
        stream_dir: Path | str | None = None,
        *,
        max_rows: int = 8192,
        chunk_rows: int = 1024,
    ) -> None:
        if max_rows < 2 or max_rows % 2:
            raise ValueError(f"RunLogWriter: max_rows must be even and >= 2, got {max_rows}")
        self.joint_names = tuple(joint_names)
        self.chains = tuple(chains)
        self.stats = RunStats()
        self.stride = 1
        self.stream_dir = None if stream_dir is None else Path(stream_dir)
        self._chunk = _Buffer(chunk_rows, len(self.joint_names), len(self.chains))
        self._kept = _Buffer(max_rows, len(self.joint_names), len(self.chains))
        self._ticks = 0
        self._files: dict[str, ColumnFile] = {}
        if self.stream_dir is not None:
            self.stream_dir.mkdir(parents=True, exist_ok=True)
            for name in _Buffer.COLUMNS:
                row_shape = np.asarray(getattr(self._chunk, name)).shape[1:]
                dtype = "|i1" if name == "support" else "<f8"
                self._files[name] = ColumnFile(self.stream_dir / f"{name}.npy", row_shape, dtype)

    def add(
        self,
        t: float,
        commanded: FloatArray,
        measured: FloatArray,
        support: str,
        com_xy: FloatArray,
        polygon: FloatArray,
        com_margin_m: float,
        torso_tilt_deg: float,
        tick_us: float,
        targets: Mapping[str, FloatArray],
        reached: Mapping[str, FloatArray],
    ) -> None:
        """One tick: time [s], (J,) commanded and measured [rad], support, (2,) CoM projection
        [m], (k, 2) polygon [m], margin [m], tilt [deg], compute [us], {chain: (3,)} targets
        (NaN where none) and reached effectors [m]."""
        b = self._chunk
        i = b.size
        b.t[i] = t
        b.commanded[i] = commanded
        b.measured[i] = measured
        b.support[i] = SUPPORTS.index(support)
        b.com_xy[i] = com_xy
        poly = np.asarray(polygon, dtype=float).reshape(-1, 2)[:MAX_POLYGON_VERTICES]
        b.polygon[i] = np.nan
        b.polygon[i, : len(poly)] = poly
        b.margin[i] = com_margin_m
        b.tilt[i] = torso_tilt_deg
        b.tick[i] = tick_us
        for ci, chain in enumerate(self.chains):
            b.targets[i, ci] = targets[chain]
            b.reached[i, ci] = reached[chain]
        b.size += 1
        if b.size == b.capacity:
            self._flush()

    def _flush(self) -> None:
        b = self._chunk
        if b.size == 0:
            return
        for name, file in self._files.items():
            file.append(b.column(name))
        errors = np.linalg.norm(b.column("reached") - b.column("targets"), axis=2)
        self.stats.add(
            b.column("t"),
            b.column("support") != 0,
            b.column("margin"),
            b.column("tilt"),
            b.column("tick"),
            {chain: errors[:, ci] for ci, chain in enumerate(self.chains)},
        )
        self._keep(b)
        self._ticks += b.size
        b.size = 0

    def _keep(self, b: _Buffer) -> None:
        """Copy the chunk's rows that fall on the stride into the decimated copy; when it is full,
        keep every other row and double the stride."""
        kept, cap = self._kept, self._kept.capacity
        ticks = np.arange(self._ticks, self._ticks + b.size)
        pos = 0
        while pos < b.size:
            rows = np.nonzero(ticks[pos:] % self.stride == 0)[0] + pos
            take = rows[: cap - kept.size]
            for name in _Buffer.COLUMNS:
                getattr(kept, name)[kept.size : kept.size + len(take)] = getattr(b, name)[take]
            kept.size += len(take)
            if len(take) == len(rows):
                return
            for name in _Buffer.COLUMNS:
                column = getattr(kept, name)
                column[: cap // 2] = column[0:cap:2].copy()
            kept.size = cap // 2
            self.stride *= 2
            pos = int(rows[len(take)])

    def close(self) -> None:
        """Flush and close the stream (idempotent; :meth:`finish` calls it)."""
        self._flush()
        for file in self._files.values():
            file.close()

    def finish(self) -> RunLog:
        """The :class:`RunLog`: the decimated rows (views of the writer's buffer, not copies: the
        writer is done with them), the summary of every tick."""
        self.close()
        k = self._kept
        polygons = [poly[np.all(np.isfinite(poly), axis=1)].copy() for poly in k.column("polygon")]
        targets, reached = k.column("targets"), k.column("reached")
        return RunLog(
            times=k.column("t"),
            joint_names=self.joint_names,
            commanded=k.column("commanded"),
            measured=k.column("measured"),
            targets={c: targets[:, ci] for ci, c in enumerate(self.chains)},
            reached={c: reached[:, ci] for ci, c in enumerate(self.chains)},
            support=tuple(SUPPORTS[int(s)] for s in k.column("support")),
            com_xy=k.column("com_xy"),
            polygons=polygons,
            com_margin_m=k.column("margin"),
            torso_tilt_deg=k.column("tilt"),
            tick_us=k.column("tick"),
            stride=self.stride,
            summary=self.stats.summary(),
            stream_dir=self.stream_dir,
        )
