"""A base for objects that own resources (sessions, publishers, threads): `with X(...) as x:` closes them."""

from __future__ import annotations

from types import TracebackType
from typing import Self


class Closeable:
    """Subclasses implement `close()` (idempotent); the context-manager protocol calls it on exit."""

    def close(self) -> None:
        raise NotImplementedError

    def __enter__(self) -> Self:
        return self

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        self.close()
