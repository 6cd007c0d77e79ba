"""The live progress display on a terminal, drawn by rich: the stage, how far it is, its elapsed time and ETA.

``Display`` takes the calls of emgpost.jobs.progress.Line (a stage message, ``update(fraction, text)``, a
plugin's ``event``) and listens to what plugins report (emgpost.events: bytes read, rows written, files of a
batch). Notes and warnings are printed above it and stay; so is whatever else reaches stderr meanwhile (click's
warnings, the log), line by line. When it ends, the live lines are erased and one line says how long the job took
(or in which stage it stopped). rich handles the terminal's width (``COLUMNS``), ``NO_COLOR`` and the cursor.

Every text shown comes from the input (file names, topics) and goes through terminal.printable first: rich
draws it with markup and emoji codes off, so neither a control character nor ``[bold]`` reaches the terminal
as anything but text. rich writes its own escape sequences to the stream underneath the sanitising wrapper.

Imported only when stderr is a terminal and progress is shown (rich costs tens of milliseconds to import).
"""

from __future__ import annotations

import contextlib
import io
import logging
import sys
import time
from collections.abc import Iterator
from typing import Any, TextIO

from rich.console import Console, RenderableType
from rich.filesize import decimal
from rich.progress import BarColumn, Progress, ProgressColumn, Task, TimeElapsedColumn, TimeRemainingColumn
from rich.table import Column
from rich.text import Text

from emgpost import events
from emgpost.app.terminal import Sanitised, printable
from emgpost.jobs.progress import LASTING, PREFIX, duration

REFRESH_HZ = 4.0  # enough for stages of a second and more; each redraw costs about 1 ms of the job's time
SHARE = 1000  # a stage's fraction (the N search) as a count of this many


class _Stage(ProgressColumn):
    """The stage's text, one line, cut with an ellipsis to what the terminal leaves it."""

    def render(self, task: Task) -> Text:
        return Text(task.description, no_wrap=True, overflow="ellipsis")


class _Bar(ProgressColumn):
    """rich's bar where the stage knows its total; blank where it does not (a pulsing bar costs a redraw of every
    cell at each refresh, and says nothing the elapsed time does not)."""

    def __init__(self, width: int) -> None:
        super().__init__()
        self.width, self.bar = width, BarColumn(bar_width=width)

    def render(self, task: Task) -> RenderableType:
        return Text(" " * self.width) if task.total is None else self.bar.render(task)


class _Amount(ProgressColumn):
    """How much of the stage is done, in its unit: ``1.2/4.5 MB``, ``65,536 of 600,000 rows``, ``42 %`` (the
    share only, on a narrow terminal)."""

    def __init__(self, *, compact: bool, table_column: Column | None = None) -> None:
        super().__init__(table_column=table_column)
        self.compact = compact

    def render(self, task: Task) -> Text:
        unit, done, total = task.fields.get("unit", ""), int(task.completed), task.total
        if not unit or total is None or total <= 0:
            return Text("")
        if unit == "share" or self.compact:
            return Text(f"{100 * done / total:3.0f} %")
        if unit == "bytes":
            return Text(f"{decimal(done)}/{decimal(int(total))}")
        return Text(f"{done:,} of {int(total):,} {unit}")


def _columns(width: int) -> list[ProgressColumn]:
    """What fits ``width`` columns beside the stage's text: the bar, the amount, the elapsed time and the ETA on a
    wide terminal, fewer on a narrower one (the share alone below 60 columns)."""
    stage = _Stage(table_column=Column(ratio=1, no_wrap=True, overflow="ellipsis", min_width=12))
    if width < 60:
        return [stage, _Amount(compact=True, table_column=Column(no_wrap=True, min_width=5))]
    wide = width >= 120  # room for a steady layout: the amount's column as wide as its longest text
    shown: list[ProgressColumn] = [
        stage,
        _Bar(20 if wide else 10),
        _Amount(compact=False, table_column=Column(no_wrap=True, min_width=24 if wide else 0)),
        TimeElapsedColumn(table_column=Column(no_wrap=True)),
    ]
    return [*shown, TimeRemainingColumn(table_column=Column(no_wrap=True))] if width >= 100 else shown


class _Above(io.TextIOBase):
    """A stream whose complete lines are printed above the live display (sanitised before they arrive here)."""

    def __init__(self, console: Console) -> None:
        super().__init__()
        self.console, self._part = console, ""

    def write(self, text: str) -> int:
        *lines, self._part = (self._part + text).split("\n")
        for line in lines:
            self.console.print(Text(line.replace("\r", "")), soft_wrap=True)
        return len(text)

    def flush(self) -> None:
        """A line is printed once it is whole (click flushes after every write)."""

    def finish(self) -> None:
        """Print what is left of a last line without its newline."""
        if self._part:
            self.write("\n")

    def isatty(self) -> bool:
        return False

    def writable(self) -> bool:
        return True


class Display:
    """The live display of one job or batch (see the module docstring)."""

    def __init__(self, stream: TextIO, *, refresh_hz: float = REFRESH_HZ) -> None:
        raw = stream.raw if isinstance(stream, Sanitised) else stream
        self.console = Console(file=raw, markup=False, emoji=False, highlight=False)
        self.bar = Progress(
            *_columns(self.console.width),
            console=self.console,
            transient=True,
            expand=True,
            redirect_stdout=False,
            redirect_stderr=False,
            refresh_per_second=refresh_hz,
        )
        self.task = self.bar.add_task(PREFIX, total=None, unit="")
        self.stage = ""
        self._start = time.monotonic()
        self._drawn = 0.0  # when a call last redrew the display
        self._period = 1.0 / refresh_hz
        self._first = True  # no report of the stage in hand drawn yet
        self._stack = contextlib.ExitStack()
        self._closed = False

    # -- the calls of emgpost.jobs.progress.Line

    def __call__(self, text: str) -> None:
        """A stage message: a note or a warning stays above the display; anything else starts a stage."""
        if text.startswith(LASTING):
            self.bar.console.print(Text(PREFIX + printable(text, one_line=True)), soft_wrap=True)
        else:
            self._begin(text)

    def update(self, fraction: float | None, text: str | None = None) -> None:
        """How far the current stage is (0..1, never going back), with a new text for it; no fraction but a
        text starts a new stage (its clock from now)."""
        if fraction is None:
            if text is not None:
                self._begin(text)
            return
        done = int(SHARE * min(1.0, max(0.0, float(fraction))))
        current = self.bar.tasks[-1]
        if current.fields.get("unit") == "share":
            done = max(done, int(current.completed))
        self.bar.update(
            self.task, total=SHARE, completed=done, unit="share", refresh=self._due(done >= SHARE), **self._text(text)
        )

    def event(self, report: events.Progress, text: str | None = None) -> None:
        """What a plugin reports: ``done`` of ``total`` bytes, rows, messages or files of the stage in hand."""
        last = report.total is not None and report.done >= report.total
        self.bar.update(
            self.task,
            total=report.total,
            completed=report.done,
            unit=report.unit,
            refresh=self._due(last),
            **self._text(text),
        )

    def _due(self, last: bool) -> bool:
        """Whether to redraw now rather than at the next refresh: a stage's first report and its last, and any
        once a refresh period has passed since the last redraw, so a fast stage is seen but not redrawn per row."""
        now = time.monotonic()
        if last or self._first or now - self._drawn >= self._period:
            self._drawn, self._first = now, False
            return True
        return False

    def _begin(self, text: str) -> None:
        self.stage = text
        self.bar.remove_task(self.task)  # a new task: its own clock, and no total (reset keeps the old one)
        self.task = self.bar.add_task(self._shown(text), total=None, unit="")  # drawn at once
        self._drawn, self._first = time.monotonic(), True

    def _text(self, text: str | None) -> dict[str, Any]:
        return {} if text is None else {"description": self._shown(text)}

    @staticmethod
    def _shown(text: str) -> str:
        return PREFIX + printable(text, one_line=True)

    # -- its lifetime

    def __enter__(self) -> Display:
        self.bar.start()
        self._stack.enter_context(events.listening(self.event))
        self._stack.enter_context(_stderr_above(self.bar.console))
        return self

    def __exit__(self, kind: type[BaseException] | None, *exc: object) -> None:
        self.close(failed=kind is not None)

    def close(self, *, failed: bool = False) -> None:
        """Erase the live lines and say how long it took (or where it stopped)."""
        if self._closed:
            return
        self._closed = True
        self._stack.close()
        self.bar.stop()
        took = duration(time.monotonic() - self._start)
        last = f"stopped after {took}, while {self.stage}" if failed and self.stage else f"done in {took}"
        self.console.print(Text(PREFIX + printable(last, one_line=True)), soft_wrap=True)


@contextlib.contextmanager
def _stderr_above(console: Console) -> Iterator[None]:
    """Meanwhile, what is written to stderr (``sys.stderr``, the log's stream handlers on it) goes above the display,
    sanitised first."""
    lines = _Above(console)
    above = Sanitised(lines)  # type: ignore[arg-type]
    old = sys.stderr
    raw = old.raw if isinstance(old, Sanitised) else old
    handlers = [
        (h, h.stream)
        for h in logging.getLogger().handlers
        if isinstance(h, logging.StreamHandler) and h.stream in (old, raw, sys.__stderr__)
    ]
    sys.stderr = above
    for h, _ in handlers:
        h.setStream(above)
    try:
        yield
    finally:
        lines.finish()
        sys.stderr = old
        for h, stream in handlers:
            h.setStream(stream)
