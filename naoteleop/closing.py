"""One context-manager rule for what holds a resource (a robot's connection or simulator, a bag
being written, a pose model): ``with X(...) as x:`` returns ``x`` and calls ``x.close()`` on the
way out, after an error too (so a robot is rested and a bag stays complete and indexed)."""

from __future__ import annotations

from types import TracebackType
from typing import Self


class Closeable:
    """Mixin: ``__enter__`` returns the object, ``__exit__`` calls :meth:`close` (a subclass
    implements it; it should be idempotent)."""

    def close(self) -> None:
        """Release what the object holds; idempotent."""

    def __enter__(self) -> Self:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()
