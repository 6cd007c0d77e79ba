"""What reaches the operator's terminal: one sanitiser for everything the CLI prints.

File names, topics, frame ids and option values come from whoever made the input, and a name can hold
terminal control sequences (ESC ] 0; sets the window title, ESC [ 2 J clears the screen, bidirectional
overrides reorder what is shown). While a command runs, ``sys.stdout`` and ``sys.stderr`` are wrapped so
that every such character is printed as its escape (``\\x1b``), whoever writes: click, the progress lines,
the log handler, a plugin. Newlines and tabs pass; a carriage return passes only at the start or end of a
write, which is how a line redraws itself, so a name cannot overwrite what was printed before it. The live
progress display on a terminal (emgpost.app.live) writes its own cursor sequences to the stream underneath,
and gives rich only text that went through ``printable``. The watch service's JSON lines are escaped by
``json.dumps`` already.
"""

from __future__ import annotations

import contextlib
import io
import logging
import re
import sys
from collections.abc import Iterator
from typing import IO, Any

__all__ = ["Sanitised", "printable", "sanitised_std"]

# C0 but tab and newline, DEL, C1, the bidirectional marks, embeddings, overrides and isolates
_CONTROL = re.compile("[\x00-\x08\x0b-\x1f\x7f-\x9f\u061c\u200e\u200f\u202a-\u202e\u2066-\u2069]")
_LINE = re.compile("\n")


def _escape(m: re.Match[str]) -> str:
    c = ord(m.group())
    return f"\\x{c:02x}" if c < 0x100 else f"\\u{c:04x}"


def printable(text: str, *, one_line: bool = False) -> str:
    """``text`` with every control character escaped (and, ``one_line``, newlines and carriage returns too)."""
    text = _CONTROL.sub(_escape, text)
    return _LINE.sub(_escape, text) if one_line else text


def _write_form(text: str) -> str:
    """What a ``write`` may send: a run of carriage returns at either end is the progress line's own."""
    head = len(text) - len(text.lstrip("\r"))
    if head == len(text):
        return text
    tail = len(text) - len(text.rstrip("\r"))
    body = text[head : len(text) - tail]
    return text[:head] + _CONTROL.sub(_escape, body) + text[len(text) - tail :]


class Sanitised(io.TextIOBase):
    """A text stream that escapes control characters on their way to ``raw`` (see the module's docstring)."""

    def __init__(self, raw: IO[str]) -> None:
        super().__init__()
        self.raw = raw

    def write(self, text: str) -> int:
        self.raw.write(_write_form(text))
        return len(text)

    def flush(self) -> None:
        self.raw.flush()

    def isatty(self) -> bool:
        return self.raw.isatty()

    def fileno(self) -> int:
        return self.raw.fileno()

    def writable(self) -> bool:
        return True

    @property
    def encoding(self) -> str:  # type: ignore[override]
        return str(getattr(self.raw, "encoding", "utf-8") or "utf-8")

    @property
    def errors(self) -> str | None:  # type: ignore[override]
        return getattr(self.raw, "errors", None)

    def __getattr__(self, name: str) -> Any:  # buffer, mode, name … of the stream underneath
        return getattr(self.raw, name)


class _LogFilter(logging.Filter):
    """Log records are one line each, whatever their arguments hold."""

    def filter(self, record: logging.LogRecord) -> bool:
        record.msg, record.args = printable(record.getMessage()), ()
        return True


@contextlib.contextmanager
def sanitised_std() -> Iterator[None]:
    """``sys.stdout`` and ``sys.stderr`` wrapped in ``Sanitised`` (and the log handlers filtered) meanwhile."""
    old = sys.stdout, sys.stderr
    if not isinstance(sys.stdout, Sanitised):
        sys.stdout = Sanitised(sys.stdout)
    if not isinstance(sys.stderr, Sanitised):
        sys.stderr = Sanitised(sys.stderr)
    for h in logging.getLogger().handlers:
        if not any(isinstance(f, _LogFilter) for f in h.filters):
            h.addFilter(_LogFilter())
    try:
        yield
    finally:
        sys.stdout, sys.stderr = old
