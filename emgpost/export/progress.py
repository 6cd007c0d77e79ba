"""Where a long export says how far it is, apart from :mod:`emgpost.export.program`.

The pipeline sets :data:`PROGRESS` around every exporter; on its own here, a job whose exporters write no
robot program does not import the program machinery (via points, path models: 7-8 ms) to set it.
"""

from __future__ import annotations

import contextvars
from collections.abc import Callable

#: Where a long export says how far it is: the pipeline sets it around each exporter (a line on stderr in the CLI).
PROGRESS: contextvars.ContextVar[Callable[[str], None] | None] = contextvars.ContextVar(
    "emgpost_export_progress", default=None
)
