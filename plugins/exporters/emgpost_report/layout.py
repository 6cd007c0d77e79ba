"""Fixed margins for the report's figures, worked out from the text each figure holds, without drawing it.

matplotlib's constrained layout measures every tick label, title and legend by laying the figure out in full
before it is drawn: on the report's figures that was half the export's time. The text is known before the draw
(the labels, the titles, the tick labels from each axis' locator and formatter), and at the report's sizes an
estimate of its extent from its font size and length is close enough: each margin is that estimate plus a few
points, and the panels share what is left of the figure evenly.
"""

from __future__ import annotations

from typing import Any

import numpy as np

PT = 1 / 72  # inch
LINE = 1.2  # line height, in font sizes (matplotlib's linespacing)
CHAR = 0.64  # average width of a tick label's character (digits, '.'), in font sizes
MINUS = 0.84  # the width of matplotlib's minus sign, in font sizes
TICK = 7.0  # tick length and its label's pad [pt]
LABEL_PAD = 4.0  # axis label from its tick labels [pt]
TITLE_PAD = 6.0  # title above its axes [pt]
SPARE = 4.0  # beside every margin [pt]
RIGHT = 0.22  # right of the last column: half the last x tick label [in]
LEGEND_ROW = 0.3  # one row of a figure legend above the panels [in]
# at most this many intervals between major ticks: matplotlib makes each tick (two lines, two texts and their
# transforms) at the draw, and at its default (a tick every ~3 label heights) they were a third of the export
TICKS = 5


def _lines(text: str) -> int:
    return text.count("\n") + 1 if text else 0


def _size(text: Any) -> float:
    return float(text.get_fontsize())


def _tick_size(axis: str) -> float:
    """The tick labels' font size [pt] (the report keeps matplotlib's)."""
    import matplotlib
    from matplotlib.font_manager import FontProperties

    size = matplotlib.rcParams["xtick.labelsize" if axis == "x" else "ytick.labelsize"]
    return float(FontProperties(size=size).get_size_in_points())


def _tick_labels(axis: Any) -> list[str]:
    """The major tick labels the draw will show: the locator's ticks inside the view, as its formatter writes them."""
    lo, hi = sorted(axis.get_view_interval())
    locs = [v for v in axis.get_major_locator()() if lo - 1e-9 * (hi - lo) <= v <= hi + 1e-9 * (hi - lo)]
    return [str(s) for s in axis.get_major_formatter().format_ticks(locs)] if locs else []


def _label_width(labels: list[str], size: float) -> float:
    """The widest tick label [pt]."""
    return max((size * (CHAR * (len(s) - s.count("−")) + MINUS * s.count("−")) for s in labels), default=0.0)


def _shows_labels(axis: Any) -> bool:
    params = axis.get_tick_params(which="major")
    return bool(params.get("labelleft", params.get("labelbottom", True)))


def left_of(ax: Any) -> float:
    """Room [in] left of ``ax`` for its y tick labels and y label."""
    room = TICK + (_label_width(_tick_labels(ax.yaxis), _tick_size("y")) if _shows_labels(ax.yaxis) else 0.0)
    text = ax.yaxis.label.get_text()
    room += LABEL_PAD + LINE * _size(ax.yaxis.label) * _lines(text) if text else 0.0
    return (room + SPARE) * PT


def below(ax: Any) -> float:
    """Room [in] below ``ax`` for its x tick labels and x label."""
    room = TICK
    if _shows_labels(ax.xaxis):
        room += LINE * _tick_size("x")
    text = ax.xaxis.label.get_text()
    room += LABEL_PAD + LINE * _size(ax.xaxis.label) * _lines(text) if text else 0.0
    return (room + SPARE) * PT


def above(ax: Any) -> float:
    """Room [in] above ``ax`` for its title (and the y axis' offset text, ×10ⁿ, when there is one)."""
    title = ax.title.get_text()
    room = TITLE_PAD + LINE * _size(ax.title) * _lines(title) if title else 0.0
    _tick_labels(ax.yaxis)  # sets the formatter's offset
    if ax.yaxis.get_major_formatter().get_offset():
        room = max(room, LINE * 10.0 + TITLE_PAD)
    return (room + SPARE) * PT


def arrange(fig: Any, grid: np.ndarray, *, right: float = 0.0, side: Any = None) -> None:
    """Place the panels of ``grid`` (rows × columns of axes) with fixed margins: each column as far right of the
    previous as its y labels need, each row as far below the previous as its title and the row above's x labels
    need; a figure legend gets a row above the panels, ``right`` inches are kept free on the right, where
    ``side`` (a colorbar's axes) goes beside the panels."""
    from matplotlib.ticker import MaxNLocator

    for ax in grid.flat:  # before the margins, which read the tick labels
        for axis in (ax.xaxis, ax.yaxis):
            locator = axis.get_major_locator()
            if isinstance(locator, MaxNLocator):  # AutoLocator's; a fixed or log locator keeps its ticks
                locator.set_params(nbins=TICKS)
    width, height = fig.get_size_inches()
    rows, cols = grid.shape
    lefts = [max(left_of(grid[r, c]) for r in range(rows)) for c in range(cols)]
    tops = [max(above(grid[r, c]) for c in range(cols)) for r in range(rows)]
    bottoms = [max(below(grid[r, c]) for c in range(cols)) for r in range(rows)]
    legend = LEGEND_ROW * len(fig.legends)  # the report's figure legends are one row each
    w = (width - sum(lefts) - RIGHT - right) / cols
    h = (height - legend - sum(tops) - sum(bottoms)) / rows
    y = height - legend
    for r in range(rows):
        y -= tops[r] + h
        x = 0.0
        for c in range(cols):
            x += lefts[c]
            grid[r, c].set_position([x / width, y / height, w / width, h / height])
            x += w
        y -= bottoms[r]
    if side is not None:  # beside the last panel as drawn (an equal-aspect panel is narrower than its slot)
        last = grid[-1, -1]
        last.apply_aspect()
        box = last.get_position()
        side.set_position([box.x1 + 0.25 / width, box.y0, 0.18 / width, box.height])
    for g in fig.legends:
        g.set_bbox_to_anchor((0.5, 1.0 - 2 * PT / height), transform=fig.transFigure)
