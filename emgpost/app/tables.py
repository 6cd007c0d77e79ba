"""Plain-text tables for the listing commands (``emgpost plugins``, ``backends``): columns that fit the terminal."""

from __future__ import annotations

from collections.abc import Sequence

import click


def table(rows: Sequence[tuple[str, ...]], width: int | None = None) -> None:
    """Rows in columns that fit the terminal (``$COLUMNS`` or 100 off a terminal; ``width=0``: as wide as the
    cells, nothing wrapped): each column as wide as its widest cell, capped to a share of the width when the
    first ones would crowd out the last; longer cells wrap within their column."""
    n = len(rows[0])
    natural = [max(len(r[i]) for r in rows) for i in range(n)]
    total = sum(natural) + 2 * (n - 1) if width == 0 else width or _terminal_columns()
    widths = natural[:-1]
    if total - sum(widths) - 2 * (n - 1) < min(natural[-1], 30):  # the first columns crowd out the last: cap them
        cap = max(10, (total - 2 * (n - 1)) // (n + 1))
        widths = [min(w, cap) for w in widths]
    widths.append(max(20, total - sum(widths) - 2 * (n - 1)))
    lines = []
    for r in rows:
        cells = [_wrap(c, w) for c, w in zip(r, widths, strict=True)]
        for k in range(max(map(len, cells))):
            line = "  ".join((c[k] if k < len(c) else "").ljust(w) for c, w in zip(cells, widths, strict=True))
            lines.append(line.rstrip())
    click.echo("\n".join(lines))  # one write: click.echo checks the stream (colour, encoding) at every call


def _terminal_columns() -> int:
    import shutil

    return shutil.get_terminal_size((100, 24)).columns


_PLAIN = frozenset("\t\n\r\x0b\x0c")  # what textwrap would turn into spaces


def _wrap(cell: str, width: int) -> list[str]:
    """textwrap's lines of ``cell`` (at least one); a cell that fits and that textwrap would leave as it is (no
    outer whitespace, no tab or line break) is its own line, without importing textwrap (``emgpost plugins``)."""
    if cell and len(cell) <= width and cell.strip() == cell and _PLAIN.isdisjoint(cell):
        return [cell]
    import textwrap

    return textwrap.wrap(cell, width, break_long_words=True, break_on_hyphens=False) or [""]
