"""What ``emgpost run`` says while it works, on stderr.

On a terminal: one line, redrawn in place with ``\\r``, holding the current
stage; once a stage has run for about a second (``delay``) the line also
shows its elapsed time and, where the stage knows how far it is (the N
search, an exporter's rows), a bar and an ETA. Notes and warnings are printed
above the line and stay. The line is cleared at the end, so the summary
starts on a clean line.

Anywhere else (a pipe, a log file, the tests): today's plain output, one
``emgpost: …`` line per stage message and no fractions. ``quiet`` prints
nothing at all.

``Line`` is the ``progress`` callback of ``emgpost.jobs.pipeline.run``: calling it
with a message starts a stage; ``update(fraction)`` says how far the stage is.
"""

from __future__ import annotations

import os
import re
import shutil
import sys
import threading
import time
from collections.abc import Callable
from typing import TextIO

PREFIX = "emgpost: "
DELAY_S = 1.0  # a stage this old gets its elapsed time and ETA on the line
INTERVAL_S = 0.25  # redraw period of the line on a terminal
_LASTING = ("note:", "warning:", "approximation:")  # messages that stay above the line
_OF = re.compile(r"\b(\d+) of (\d+)\b")


def fraction_of(text: str) -> float | None:
    """The fraction a message such as ``wrote 65536 of 600000 rows`` states (``K of M``), or None."""
    m = _OF.search(text)
    if not m or int(m.group(2)) <= 0:
        return None
    return min(1.0, int(m.group(1)) / int(m.group(2)))


def duration(seconds: float) -> str:
    """``7 s``, ``2 min 05 s``, ``1 h 02 min``."""
    s = max(0, int(round(seconds)))
    if s < 60:
        return f"{s} s"
    if s < 3600:
        return f"{s // 60} min {s % 60:02d} s"
    return f"{s // 3600} h {s % 3600 // 60:02d} min"


class Line:
    """The progress line of one job (see the module docstring)."""

    def __init__(
        self,
        stream: TextIO | None = None,
        *,
        quiet: bool = False,
        tty: bool | None = None,
        delay: float = DELAY_S,
        interval: float = INTERVAL_S,
        clock: Callable[[], float] = time.monotonic,
        width: int | None = None,
    ) -> None:
        self.stream = stream if stream is not None else sys.stderr
        self.quiet = quiet
        if tty is None:
            try:
                tty = self.stream.isatty() and os.environ.get("TERM") != "dumb"
            except (AttributeError, ValueError):
                tty = False
        self.tty = bool(tty)
        self.delay, self.interval, self.clock = delay, interval, clock
        self._width = width
        self._lock = threading.Lock()
        self._stage = ""
        self._start = clock()
        self._fraction: float | None = None
        self._drawn = 0  # characters of the line on screen now
        self._stop = threading.Event()
        self._ticker: threading.Thread | None = None

    # -- the pipeline's interface

    def __call__(self, text: str) -> None:
        """A stage message: starts a new stage (on a terminal) or prints one line (elsewhere)."""
        if self.quiet:
            return
        if not self.tty:
            self.stream.write(PREFIX + text + "\n")
            self.stream.flush()
            return
        with self._lock:
            if text.startswith(_LASTING):
                self._clear()
                self.stream.write(PREFIX + text + "\n")
                self._draw()
                return
            self._stage, self._start, self._fraction = text, self.clock(), None
            self._draw()
        self._tick()

    def update(self, fraction: float | None, text: str | None = None) -> None:
        """On a terminal only: how far the current stage is (0..1, never going back), with a new text for it;
        no fraction but a text starts a new stage (its clock from now) without a line of its own elsewhere."""
        if self.quiet or not self.tty:
            return
        with self._lock:
            if fraction is None and text is not None:
                self._start, self._fraction = self.clock(), None
            elif fraction is not None:
                self._fraction = max(self._fraction or 0.0, min(1.0, max(0.0, float(fraction))))
            if text is not None:
                self._stage = text
            self._draw()
        self._tick()

    def close(self) -> None:
        """Stop redrawing and clear the line (a terminal); nothing elsewhere."""
        self._stop.set()
        if self._ticker is not None:
            self._ticker.join(timeout=1.0)
        with self._lock:
            self._clear()

    def __enter__(self) -> Line:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # -- drawing

    def text(self) -> str:
        """The line as it would be drawn now (without ``\\r``), cut to the terminal width."""
        elapsed = self.clock() - self._start
        line = PREFIX + self._stage
        if elapsed >= self.delay:
            f = self._fraction
            if f is not None and f > 0:
                bar = "#" * int(round(20 * f))
                eta = elapsed * (1.0 - f) / f
                line += f"  [{bar:<20}] {100 * f:3.0f} %  {duration(elapsed)}, ETA {duration(eta)}"
            else:
                line += f"  {duration(elapsed)}, ETA unknown"
        width = self._width or shutil.get_terminal_size((100, 24)).columns
        return line if len(line) < width else line[: max(1, width - 2)] + "…"

    def _draw(self) -> None:
        new = self.text()
        pad = max(0, self._drawn - len(new))
        self.stream.write("\r" + new + " " * pad)
        self.stream.flush()
        self._drawn = len(new) + pad

    def _clear(self) -> None:
        if self._drawn:
            self.stream.write("\r" + " " * self._drawn + "\r")
            self.stream.flush()
            self._drawn = 0

    def _tick(self) -> None:
        if self._ticker is not None or self.interval <= 0:
            return

        def run() -> None:
            while not self._stop.wait(self.interval):
                with self._lock:
                    if self._drawn and self.clock() - self._start >= self.delay:
                        self._draw()

        self._ticker = threading.Thread(target=run, name="emgpost-progress", daemon=True)
        self._ticker.start()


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
