"""Commands beyond ``run``, ``plugins`` and ``backends`` (service, batch, config).

``add_commands(cli)`` is called once by ``emgpost.cli``; keep each command's
logic in its own module and only the click wiring here.
"""

from __future__ import annotations

import click


def add_commands(cli: click.Group) -> None:
    """Attach the extra commands to the ``emgpost`` group."""
