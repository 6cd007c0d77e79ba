"""Wrong units, caught right after the read: a rate, a path, a ρ or a σ no real demonstration has.

A kinesthetic demonstration on a cobot is sampled at 5 Hz or more, spans less than 20 m, is wider than its
tightest tolerance ρ_min, and has a stiffness index σ in [0, 1]. A file in ms, mm or percent breaks one of
these by a factor of 100 or 1000 and then runs to a wrong result (or a misleading solver failure). Each
check here names the file, the measured figure, the likely unit mistake and its fix; ``--allow-implausible``
(job file ``allow_implausible = true``) lets a real outlier through, with a note. docs/limits.md lists the
thresholds.

Joint demonstrations (radians) get the rate and σ checks only: their extent is not a length, and their
tolerances are ``--joint-tol``, not ρ_min.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from emgpost.errors import InputError, UsageError
from emgpost.job import JobOptions
from emgpost.types import Demonstration

MIN_RATE_HZ = 5.0  # slower than any pose stream of a guided arm; a file in ms reads as 0.1 Hz
MAX_EXTENT_M = 20.0  # larger than any cobot's reach; a path in mm reads as hundreds of metres
PASS = "pass --allow-implausible (job file: allow_implausible = true)"

# (factor, unit) a time column is likely in when its rate times the factor is plausible
_TIME_UNITS = ((1e3, "milliseconds"), (1e6, "microseconds"), (1e9, "nanoseconds"))


def _duration(seconds: float) -> str:
    if seconds >= 7200:
        return f"{seconds / 3600:.3g} h"
    if seconds >= 120:
        return f"{seconds / 60:.3g} min"
    return f"{seconds:.3g} s"


def extent(demo: Demonstration) -> float:
    """The diagonal of the demonstration's bounding box, in the units of ``demo.q``."""
    q = np.asarray(demo.q, dtype=np.float64)
    with np.errstate(over="ignore", invalid="ignore"):  # ±1e308 positions: inf, which the check then names
        return float(np.linalg.norm(np.ptp(q, axis=0))) if q.size else 0.0


def rate(demo: Demonstration) -> float:
    """The sampling rate [Hz] from the median spacing, so one long pause in a recording does not lower it."""
    dt = np.diff(np.asarray(demo.t, dtype=np.float64))
    if dt.size == 0:
        return float("inf")
    med = float(np.median(dt))
    return 1.0 / med if med > 0 else float("inf")


def _sigma_values(demo: Demonstration) -> tuple[int, int, float, float, str] | None:
    """(finite values, values outside [0, 1], min, max, what) of the σ the reader was given, before it NaN'd any out."""
    info = demo.meta.get("sigma") if isinstance(demo.meta, dict) else None
    what = str(info.get("source") or "σ signal") if isinstance(info, dict) else "σ signal"
    values: Any = info.get("values") if isinstance(info, dict) else None
    if isinstance(values, dict) and values.get("finite"):
        return int(values["finite"]), int(values["outside"]), float(values["min"]), float(values["max"]), what
    if demo.sigma is None:
        return None
    s = np.asarray(demo.sigma, dtype=np.float64)
    s = s[np.isfinite(s)]
    if s.size == 0:
        return None
    return int(s.size), int(np.count_nonzero((s < 0) | (s > 1))), float(s.min()), float(s.max()), what


def check(path: Path | str, opts: JobOptions, demo: Demonstration) -> list[str]:
    """Refuse (exit 2) a demonstration whose figures point to a unit mistake; the notes of those let through."""
    allow = bool(opts.allow_implausible)
    notes: list[str] = []

    def refuse(error: type[Exception], msg: str, fix: str) -> None:
        if not allow:
            raise error(f"{path}: {msg}: {fix}, or {PASS}")
        notes.append(f"warning: {msg} (accepted: --allow-implausible)")

    hz = rate(demo)
    if hz < MIN_RATE_HZ:
        dt = 1.0 / hz
        # a time column in ms reads as hours; a short recording that is merely slow is not one
        guess = next(((f, u) for f, u in _TIME_UNITS if hz * f >= MIN_RATE_HZ), None) if demo.duration > 600 else None
        fix = (
            f"is t in {guess[1]}? give it in seconds (divide by {guess[0]:g})"
            if guess
            else f"record the pose at {MIN_RATE_HZ:g} Hz or more (a guided arm's pose streams run at 25-1000 Hz)"
        )
        refuse(
            InputError,
            f"samples {dt:.4g} s apart (median), {hz:.3g} Hz, below {MIN_RATE_HZ:g} Hz "
            f"({demo.n} samples over {_duration(demo.duration)})",
            fix,
        )
    metres = demo.kind == "cartesian"  # a joint's radians are no length, and its tolerances are --joint-tol
    span = extent(demo)
    if metres and span > MAX_EXTENT_M:
        fix = (
            "are they in mm? divide by 1000"
            if span > 10 * MAX_EXTENT_M
            else "are they in mm or cm? divide by 1000 or by 100"
        )
        refuse(InputError, f"positions span {span:.4g} m, more than {MAX_EXTENT_M:g} m", fix)
    elif metres and opts.rho_min > span:
        refuse(
            UsageError,
            f"ρ_min (--rho-min, rho_min) = {opts.rho_min:g} m is larger than the whole path, which spans {span:.3g} m",
            f"are ρ_min/ρ_max in mm? give them in metres (--rho-min {opts.rho_min / 1000:g} "
            f"--rho-max {opts.rho_max / 1000:g})",
        )
    values = _sigma_values(demo)
    if values is not None:
        finite, outside, lo, hi, what = values
        if outside >= finite:
            fix = (
                "is it in percent? divide by 100"
                if lo >= 0 and hi <= 100
                else "σ is a stiffness index in [0, 1] (1: stiff, tightest tolerance); rescale it"
            )
            refuse(
                InputError,
                f"every value of the {what} lies outside [0, 1] (σ runs {lo:.4g}–{hi:.4g})",
                fix,
            )
    return notes
