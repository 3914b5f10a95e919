"""Reading a BVH file (:func:`parse_bvh`) into :class:`BvhData`: the HIERARCHY (ROOT / JOINT / End
Site, OFFSET, CHANNELS in any rotation order, position channels on the root or any joint) and the
MOTION section. Errors raise :class:`FileFormatError` naming the file, the line and what was
expected.

Cost (issue 14, hostile files): one pass over the file, line by line, in time linear in its size.
The hierarchy is tokenised as it is read; duplicate joint names are told apart in constant time
each (``Name``, ``Name~2``, ``Name~3``...; the naming rules of :mod:`.naming` read through the
``~N`` mark). The MOTION section is parsed line by line into one array allocated up front, whose
size is checked against the bytes left in the file (each channel value takes at least 2 bytes of
text), so the memory is the (N, C) float64 array plus one line: at most about 4 times the size of
the motion text, and about half of it for real files (8-10 characters per value).
"""

from __future__ import annotations

import io
import os
from collections import deque
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import TextIO

import numpy as np

from naoteleop.errors import FileFormatError, UnknownNameError
from naoteleop.skeleton import FloatArray

MAX_JOINTS = 10000
"""Most nodes (joints and End Sites) a hierarchy may have."""
MAX_VALUE = 1e9
"""Largest magnitude of an offset or channel value: larger ones are no skeleton in any unit."""
DUPLICATE_MARK = "~"
"""Separates a duplicate joint name from its number (``Hand``, ``Hand~2``...)."""


@dataclass
class BvhJoint:
    """One node of the hierarchy (End Sites are nodes named ``"<parent>_end"`` with no channels)."""

    name: str
    parent: int  # index of the parent node, -1 for a root
    offset: FloatArray
    channels: tuple[str, ...] = ()
    channel_start: int = 0
    children: list[int] = field(default_factory=list)
    end_site: bool = False
    line: int = 0


@dataclass
class BvhData:
    """A parsed BVH file: nodes in file order (parents before children), motion channels (N, C)."""

    path: str
    joints: list[BvhJoint]
    frame_time: float
    data: FloatArray

    @property
    def n_frames(self) -> int:
        return int(self.data.shape[0])

    def index(self, name: str) -> int:
        """The node called ``name``; :class:`UnknownNameError` listing the names otherwise."""
        for i, j in enumerate(self.joints):
            if j.name == name:
                return i
        raise UnknownNameError("BVH joint", name, [j.name for j in self.joints])


class _Lines:
    """Numbered lines of a text stream, read one at a time (line numbers start at 1)."""

    def __init__(self, stream: TextIO) -> None:
        self._stream = stream
        self.number = 0
        self.bytes_read = 0

    def next(self) -> str | None:
        line = self._stream.readline()
        if not line:
            return None
        self.number += 1
        self.bytes_read += len(line)
        return line


class _Tokens:
    """Whitespace tokens of the hierarchy with their line numbers, read lazily; the token stream
    ends at the line that starts with ``MOTION`` (``motion_line`` then holds its number)."""

    def __init__(self, path: str, lines: _Lines) -> None:
        self.path = path
        self._lines = lines
        self._pending: deque[tuple[str, int]] = deque()
        self.motion_line: int | None = None
        self.last_line = 0
        self.seen_any = False

    def _fill(self) -> bool:
        while not self._pending:
            if self.motion_line is not None:
                return False
            line = self._lines.next()
            if line is None:
                return False
            number = self._lines.number
            if line.strip().upper().startswith("MOTION"):
                self.motion_line = number
                return False
            self.last_line = number
            for tok in line.replace("{", " { ").replace("}", " } ").split():
                self._pending.append((tok, number))
                self.seen_any = True
        return True

    def error(self, expected: str, found: tuple[str, int] | None = None) -> FileFormatError:
        if found is None:
            return FileFormatError(
                f"{self.path}: line {self.last_line}: expected {expected}, found the end of the hierarchy"
            )
        return FileFormatError(f"{self.path}: line {found[1]}: expected {expected}, found {found[0]!r}")

    def next(self, expected: str) -> tuple[str, int]:
        if not self._fill():
            raise self.error(expected)
        return self._pending.popleft()

    def peek(self) -> tuple[str, int] | None:
        return self._pending[0] if self._fill() else None

    def expect(self, word: str) -> int:
        tok = self.next(repr(word))
        if tok[0].upper() != word.upper():
            raise self.error(repr(word), tok)
        return tok[1]

    def number(self, what: str) -> float:
        tok = self.next(what)
        try:
            value = float(tok[0])
        except ValueError:
            raise self.error(what, tok) from None
        if not (np.isfinite(value) and abs(value) <= MAX_VALUE):
            raise self.error(f"a finite {what} of magnitude at most {MAX_VALUE:g}", tok)
        return value

    def integer(self, what: str) -> int:
        tok = self.next(what)
        try:
            return int(tok[0])
        except ValueError:
            raise self.error(what, tok) from None


class _Names:
    """Distinct node names in constant time per name: a repeated ``Name`` becomes ``Name~2``,
    ``Name~3``... (skipping any that the file uses itself)."""

    def __init__(self) -> None:
        self._used: set[str] = set()
        self._next: dict[str, int] = {}

    def add(self, name: str) -> str:
        if name in self._used:
            k = self._next.get(name, 2)
            while f"{name}{DUPLICATE_MARK}{k}" in self._used:
                k += 1
            self._next[name] = k + 1
            name = f"{name}{DUPLICATE_MARK}{k}"
        self._used.add(name)
        return name


def _parse_hierarchy(tokens: _Tokens) -> list[BvhJoint]:
    joints: list[BvhJoint] = []
    names = _Names()
    n_channels = 0
    tokens.expect("HIERARCHY")
    # stack of open nodes; iterative so that no input nests us into a RecursionError
    stack: list[int] = []
    while True:
        tok = tokens.peek()
        if tok is None:
            if stack:
                raise tokens.error("'}' closing joint " + repr(joints[stack[-1]].name))
            break
        word = tok[0].upper()
        if word in ("ROOT", "JOINT", "END"):
            tokens.next("a joint")
            if word == "ROOT" and stack:
                raise tokens.error("JOINT, End Site or '}'", tok)
            if word != "ROOT" and not stack:
                raise tokens.error("ROOT or MOTION", tok)
            if word == "END":
                site = tokens.next("'Site'")
                if site[0].upper() != "SITE":
                    raise tokens.error("'Site'", site)
                if joints[stack[-1]].end_site:
                    raise tokens.error("'}' (an End Site has no children)", tok)
                name = joints[stack[-1]].name + "_end"
            else:
                name_tok = tokens.next("a joint name")
                if name_tok[0] in ("{", "}") or name_tok[1] != tok[1]:
                    raise tokens.error("a joint name", name_tok)
                parts = [name_tok[0]]
                # names with spaces (3ds Max: "JOINT Bip01 L Thigh"): the rest of the line
                while (nxt_tok := tokens.peek()) is not None and nxt_tok[1] == tok[1] and nxt_tok[0] != "{":
                    parts.append(tokens.next("a joint name")[0])
                name = " ".join(parts)
            if len(joints) >= MAX_JOINTS:
                raise tokens.error(f"at most {MAX_JOINTS} joints", tok)
            name = names.add(name)  # duplicate names happen in the wild; keep them distinct
            tokens.expect("{")
            tokens.expect("OFFSET")
            offset = np.array([tokens.number("an OFFSET value") for _ in range(3)])
            channels: tuple[str, ...] = ()
            nxt = tokens.peek()
            if word != "END" and nxt is not None and nxt[0].upper() == "CHANNELS":
                tokens.next("CHANNELS")
                count_tok = tokens.peek()
                count = tokens.integer("a channel count")
                if not 0 <= count <= 6:
                    raise tokens.error("a channel count 0-6", count_tok)
                chans = []
                for _ in range(count):
                    ch = tokens.next("a channel name")
                    key = ch[0].lower()
                    if len(key) != 9 or key[0] not in "xyz" or key[1:] not in ("rotation", "position"):
                        raise tokens.error("a channel such as Xposition or Zrotation", ch)
                    chans.append(key[0].upper() + key[1:])
                if len(set(chans)) != len(chans):
                    raise tokens.error("distinct channels", count_tok)
                channels = tuple(chans)
            elif word != "END":
                raise tokens.error("CHANNELS", nxt)
            parent = stack[-1] if stack else -1
            joints.append(
                BvhJoint(name, parent, offset, channels, n_channels, end_site=word == "END", line=tok[1])
            )
            n_channels += len(channels)
            if parent >= 0:
                joints[parent].children.append(len(joints) - 1)
            stack.append(len(joints) - 1)
        elif word == "}":
            tokens.next("'}'")
            if not stack:
                raise tokens.error("ROOT or MOTION", tok)
            stack.pop()
        else:
            raise tokens.error("JOINT, End Site or '}'" if stack else "ROOT or MOTION", tok)
    if not joints:
        raise tokens.error("ROOT")
    return joints


def parse_bvh(path: str | Path) -> BvhData:
    """Read a BVH file; raises :class:`FileFormatError` naming the file and line on any fault."""
    p = Path(path)
    try:
        with p.open(encoding="utf-8", errors="replace", newline=None) as stream:
            return _parse_stream(stream, str(p), os.fstat(stream.fileno()).st_size)
    except OSError as exc:
        raise FileFormatError(f"{p}: cannot read: {exc}") from exc


def parse_bvh_text(text: str, path: str = "<bvh>") -> BvhData:
    """Parse BVH text (``path`` only names it in error messages)."""
    return _parse_stream(io.StringIO(text, newline=None), path, len(text))


def _parse_stream(stream: TextIO, path: str, size: int) -> BvhData:
    """Parse a BVH text stream of about ``size`` characters (bounds the MOTION array)."""
    lines = _Lines(stream)
    tokens = _Tokens(path, lines)
    if tokens.peek() is None and tokens.motion_line is None:
        raise FileFormatError(f"{path}: line 1: expected 'HIERARCHY', found an empty file")
    joints = _parse_hierarchy(tokens)
    if joints[0].parent != -1:
        raise FileFormatError(f"{path}: the hierarchy has no ROOT")
    roots = [j for j in joints if j.parent == -1]
    if len(roots) > 1:
        raise FileFormatError(f"{path}: line {roots[1].line}: expected one ROOT, found a second one")
    if tokens.motion_line is None:
        raise FileFormatError(f"{path}: line {lines.number}: expected 'MOTION', found the end of the file")
    n_channels = sum(len(j.channels) for j in joints)

    def header(label: str, what: str, convert: type[int] | type[float]) -> tuple[float, int]:
        """The value after ``label`` on the next non-blank line, and that line's number."""
        while (line := lines.next()) is not None and not line.strip():
            pass
        if line is None:
            raise FileFormatError(
                f"{path}: line {lines.number}: expected '{label}', found the end of the file"
            )
        text = line.strip()
        if not text.lower().replace(" ", "").startswith(label.lower().replace(" ", "")):
            raise FileFormatError(f"{path}: line {lines.number}: expected '{label} ...', found {text[:40]!r}")
        value = text.split(":", 1)[1].strip() if ":" in text else ""
        try:
            return convert(value), lines.number
        except ValueError:
            raise FileFormatError(f"{path}: line {lines.number}: expected {what}, found {value!r}") from None

    count, frames_line = header("Frames:", "a frame count", int)
    n_frames = int(count)
    if n_frames < 1:
        raise FileFormatError(f"{path}: line {frames_line}: expected at least 1 frame, found {n_frames}")
    frame_time, time_line = header("Frame Time:", "a frame time", float)
    if not (np.isfinite(frame_time) and 1e-6 < frame_time < 10.0):
        raise FileFormatError(
            f"{path}: line {time_line}: expected a frame time in (1e-6, 10) s, found {frame_time}"
        )
    data = _parse_frames(path, lines, n_frames, n_channels, max(0, size - lines.bytes_read))
    return BvhData(path, joints, frame_time, data)


def _frame_lines(lines: _Lines) -> Iterator[tuple[int, str]]:
    """(line number, text) of the non-blank lines left."""
    while (line := lines.next()) is not None:
        if line.strip():
            yield lines.number, line


def _parse_frames(path: str, lines: _Lines, n_frames: int, n_channels: int, left: int) -> FloatArray:
    """The (n_frames, n_channels) motion array, one line per frame, ``left`` characters to go."""
    # every frame line holds n_channels values of at least one character and a separator each
    room = left // (2 * n_channels) + 1 if n_channels else n_frames
    data = np.empty((min(n_frames, room), n_channels))
    line_of = np.empty(data.shape[0], dtype=np.int64)  # file line of each frame, for messages
    found = 0
    for number, line in _frame_lines(lines):
        if found == n_frames:
            raise FileFormatError(f"{path}: line {number}: expected {n_frames} frames (Frames:), found more")
        toks = line.split()
        if len(toks) != n_channels:
            raise FileFormatError(
                f"{path}: line {number}: expected {n_channels} channel values, found {len(toks)}"
            )
        if found == data.shape[0]:  # only if characters were miscounted: grow by half
            data = np.resize(data, (min(n_frames, found + found // 2 + 1), n_channels))
            line_of = np.resize(line_of, data.shape[0])
        try:
            data[found] = toks
        except ValueError:
            for tok in toks:
                try:
                    float(tok)
                except ValueError:
                    raise FileFormatError(
                        f"{path}: line {number}: expected a number, found {tok!r}"
                    ) from None
            raise FileFormatError(f"{path}: line {number}: unreadable frame data") from None
        line_of[found] = number
        found += 1
    if found < n_frames:
        raise FileFormatError(
            f"{path}: line {lines.number}: expected {n_frames} frames (Frames:), found {found}"
            " (file truncated?)"
        )
    for start in range(0, n_frames, 256):  # in blocks of rows: no full-size temporary
        bad = ~(np.abs(data[start : start + 256]) <= MAX_VALUE)  # also NaN
        if bad.any():
            row = start + int(np.argmax(bad.any(axis=1)))
            raise FileFormatError(
                f"{path}: line {line_of[row]}: expected finite numbers of magnitude at most"
                f" {MAX_VALUE:g} (frame {row})"
            )
    return data
