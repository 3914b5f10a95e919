"""The project's exceptions: one root, :class:`NaoTeleopError`, and a subclass per kind of fault.

Messages name the file, frame, chain or joint at fault and, where there is a fixed set of valid
choices, list them.
"""

from __future__ import annotations

from collections.abc import Iterable


class NaoTeleopError(Exception):
    """Root of every error raised on purpose by naoteleop."""


class UnknownNameError(NaoTeleopError, KeyError):
    """A chain, joint, solver, source or backend name that is not one of the valid choices."""

    def __init__(self, kind: str, name: object, choices: Iterable[str]) -> None:
        self.kind = kind
        self.name = name
        self.choices = tuple(choices)
        super().__init__(f"unknown {kind} {name!r}; valid choices: {', '.join(self.choices)}")

    def __str__(self) -> str:  # KeyError would quote the whole message
        return str(self.args[0])


class InvalidInputError(NaoTeleopError, ValueError):
    """Input of the wrong shape, NaN or infinite values, or values outside what is allowed."""


class FileFormatError(NaoTeleopError, ValueError):
    """A malformed, truncated or unsupported input file; the message names the file and place."""


class BackendError(NaoTeleopError, RuntimeError):
    """A robot backend failed: connection refused or lost, service missing, simulator fault."""


class DependencyMissingError(NaoTeleopError, ImportError):
    """An optional dependency is not installed; the message says which extra to install."""


class InputLimitError(FileFormatError):
    """An input file that would take more memory or time than its limit (a decompression bomb, a
    declared size out of proportion to the file); the message names the file, place and limit."""


class CameraError(NaoTeleopError, OSError):
    """A camera that cannot be opened or gives no frames, or a video or image folder that cannot be
    read; the message names the device or file and what to try."""
