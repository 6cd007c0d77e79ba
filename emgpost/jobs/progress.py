"""What ``emgpost run`` says while it works, on stderr, where stderr is not a terminal (and with ``-q``).

Here (a pipe, a log file, the tests): one ``emgpost: …`` line per stage message, and nothing of how far a
stage is: that is drawn on a terminal only, by the live display (emgpost.app.live), which takes the same calls.
``quiet`` prints nothing at all.

``Line`` is the ``progress`` callback of ``emgpost.jobs.pipeline.run``: calling it with a message starts a stage;
``update(fraction, text)`` says how far the stage is; ``event`` takes what a plugin reports (emgpost.events),
which only the live display listens to.
"""

from __future__ import annotations

import os
import sys
from typing import TextIO

from emgpost import events

PREFIX = "emgpost: "
LASTING = ("note:", "warning:", "approximation:")  # messages that stay above a live display


def is_terminal(stream: TextIO) -> bool:
    """``stream`` is a terminal that can redraw a line (not a pipe, a file or ``TERM=dumb``)."""
    try:
        return bool(stream.isatty()) and os.environ.get("TERM") != "dumb"
    except (AttributeError, ValueError):
        return False


def duration(seconds: float) -> str:
    """``7 s``, ``2 min 05 s``, ``1 h 02 min``."""
    s = max(0, int(round(seconds)))
    if s < 60:
        return f"{s} s"
    if s < 3600:
        return f"{s // 60} min {s % 60:02d} s"
    return f"{s // 3600} h {s % 3600 // 60:02d} min"


class Line:
    """The plain progress of one job: a line per stage message (see the module docstring)."""

    def __init__(self, stream: TextIO | None = None, *, quiet: bool = False) -> None:
        self.stream = stream if stream is not None else sys.stderr
        self.quiet = quiet

    def __call__(self, text: str) -> None:
        """A stage message: one line."""
        if self.quiet:
            return
        self.stream.write(PREFIX + text + "\n")
        self.stream.flush()

    def update(self, fraction: float | None, text: str | None = None) -> None:
        """How far the current stage is: drawn on a terminal only, so nothing here."""

    def event(self, report: events.Progress) -> None:
        """What a plugin reports (bytes read, rows written): drawn on a terminal only, so nothing here."""

    def close(self) -> None:
        """Nothing to clear here."""

    def __enter__(self) -> Line:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def search_fraction(tried: list[tuple[int, float]], local: int = 4) -> float | None:
    """A guess at how far an N search is from the N tried so far (``(N, margin)``), or None before it brackets N.

    Doubling until feasible has no known end; once a feasible N lies above an
    infeasible one, bisection needs about log2(gap) more solves and then the
    ``local`` checks below the N found (emgpost.engine.search.search_n).
    """
    feasible = [n for n, m in tried if m >= 0]
    if not feasible:
        return None
    hi = min(feasible)
    below = [n for n, m in tried if m < 0 and n < hi]
    gap = hi - max(below) if below else 1
    left = max(0, gap - 1).bit_length() + local
    return len(tried) / (len(tried) + left)
