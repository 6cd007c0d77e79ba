"""The hostile-inbox suite's figures, gathered over every test that feeds them and printed once, at the end of the
session (tests/conftest.py's terminal summary), so CI's log always shows them.

Under pytest-xdist each worker gathers its own share: it hands them to the controller at its end (``snapshot``, sent
through xdist's ``workeroutput``), and the controller adds them up (``merge``) before it prints the line."""

from __future__ import annotations

import resource
from typing import Any

FIGURES = {"hangs": 0, "crashes": 0, "leaks": 0, "lost": 0, "stale": 0, "code": 0, "rss_mb": 0.0}
NOTES: dict[str, str] = {}  # what each scenario showed, by name: "two services", "neighbour", "bomb", "disk full"


def _peak_rss_mb() -> float:
    """The larger of the recorded peak and this process's children's (the services and watchers the tests ran)."""
    return max(FIGURES["rss_mb"], resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024)


def snapshot() -> dict[str, Any]:
    """This process's figures and notes, as plain JSON-able values (what a worker sends the controller)."""
    return {"figures": {**FIGURES, "rss_mb": _peak_rss_mb()}, "notes": dict(NOTES)} if NOTES else {}


def merge(shot: dict[str, Any]) -> None:
    """Add a worker's ``snapshot`` to this process's figures: counts add up, the peak RSS is the larger one."""
    for key, value in shot.get("figures", {}).items():
        FIGURES[key] = max(FIGURES[key], value) if key == "rss_mb" else FIGURES[key] + value
    NOTES.update(shot.get("notes", {}))


def line() -> str | None:
    """The figures line, or None when no hostile test ran."""
    if not NOTES:
        return None
    rss = _peak_rss_mb()
    return (
        f"hostile inbox: hangs {FIGURES['hangs']}, crashes {FIGURES['crashes']}, leaks {FIGURES['leaks']}, "
        f"lost {FIGURES['lost']}, stale {FIGURES['stale']}, code executions {FIGURES['code']}, peak RSS {rss:.0f} MB; "
        + "; ".join(f"{k}: {v}" for k, v in sorted(NOTES.items()))
    )
