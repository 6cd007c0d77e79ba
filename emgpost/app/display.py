"""What a command shows on stderr while it works: rich's live display on a terminal (emgpost.app.live), one plain
line per stage elsewhere and nothing with ``-q`` (emgpost.jobs.progress). rich is imported for the first only, so a
pipe, ``--help`` and ``-q`` never pay for it.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, TextIO

from emgpost.jobs import progress as plain

if TYPE_CHECKING:
    from emgpost.app.live import Display


def progress(stream: TextIO, *, quiet: bool = False) -> plain.Line | Display:
    """The progress of one job on ``stream`` (see the module docstring)."""
    if quiet or not plain.is_terminal(stream):
        return plain.Line(stream, quiet=quiet)
    from emgpost.app import live

    return live.Display(stream)
