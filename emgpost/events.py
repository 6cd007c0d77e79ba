"""How far a long step is, as data: what a reader, an exporter or the host reports while it works.

A plugin calls ``report(done, total, unit)`` as it goes: a reader the bytes it has read of the file's size, an
exporter the rows it has written of all of them. Whoever shows progress listens around the work
(``listening(callback)``); the CLI draws a live display on a terminal and ignores them elsewhere, so what a pipe
or a log file gets does not depend on them. With nobody listening (the Python API, a worker process, a test) a
report costs one context-variable lookup. A plugin that reports says so in its capabilities
(``ReaderCapabilities.reports``, ``ExporterCapabilities.reports``: the units), so a host knows what to expect.
"""

from __future__ import annotations

import contextlib
import contextvars
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from typing import Literal, get_args

__all__ = ["UNITS", "Progress", "Unit", "listening", "report"]

Unit = Literal["bytes", "rows", "messages", "files"]
UNITS: tuple[str, ...] = get_args(Unit)


@dataclass(frozen=True, slots=True)
class Progress:
    """``done`` of ``total`` ``unit`` of the step in hand (``total`` None: not known in advance)."""

    done: int
    total: int | None
    unit: Unit

    @property
    def fraction(self) -> float | None:
        """``done / total`` in [0, 1], or None without a total."""
        if self.total is None or self.total <= 0:
            return None
        return min(1.0, max(0.0, self.done / self.total))


_LISTENER: contextvars.ContextVar[Callable[[Progress], None] | None] = contextvars.ContextVar(
    "emgpost_progress_listener", default=None
)


def report(done: int, total: int | None, unit: Unit) -> None:
    """Tell whoever listens how far the step in hand is (nothing happens when nobody does)."""
    listener = _LISTENER.get()
    if listener is not None:
        listener(Progress(int(done), None if total is None else int(total), unit))


@contextlib.contextmanager
def listening(callback: Callable[[Progress], None] | None) -> Iterator[None]:
    """``callback`` receives every ``report`` made meanwhile in this context (None: nobody does)."""
    token = _LISTENER.set(callback)
    try:
        yield
    finally:
        _LISTENER.reset(token)
