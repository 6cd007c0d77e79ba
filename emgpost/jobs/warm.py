"""The job's imports as a stage of their own, so every other stage's time is its own work.

A job's stages import what they need on first use (scipy.sparse for the constraint rows and the normal
equations, the fit and verification modules), so that ``emgpost --help`` and a job-file
check stay at the import floor. Left to the stages, those imports would be timed as the stages' work
(the verification once read 0.4 s, all of it ``import scipy.interpolate``). :func:`import_all` does
them in one go after the read, and the pipeline times it as the manifest's ``timing_s.imports``.

After the read, not before: a bad input fails without paying for them. And not in a thread beside the
read: the imports and the readers are both bound by the interpreter lock, so a thread saved no wall
time and slowed the read it overlapped (60 s MCAP demo, median of 6: 3.02 s against 2.86 s in line;
60 s CSV: 1.21 s against 1.16 s; ``bench/startup_bench.py`` prints the stages).

A module that fails to import here is left to the stage that needs it, which raises the error where
it belongs.
"""

from __future__ import annotations

import gc
import importlib
import sys

# What every fitted problem imports on first use, costliest first (scipy.sparse is most of it; the banded
# solves call LAPACK through scipy.linalg's compiled wrapper loaded alone, emgpost.spline.solveh_banded).
JOB_IMPORTS = (
    "scipy.sparse",
    "emgpost.engine.lsq",
    "emgpost.engine.search",
    "emgpost.engine.solve",
    "emgpost.engine.verify",
    "emgpost.engine.metrics",
    "emgpost.jobs.fitting",
)


def import_all(names: tuple[str, ...] = JOB_IMPORTS) -> None:
    """Import ``names`` (those already imported cost nothing); one that fails is left to its stage.

    The cyclic collector is paused meanwhile, and what the imports made is frozen (``gc.freeze``): modules,
    classes and functions live as long as the process, and every later collection would scan them again for
    nothing (10-15 ms of a 60 s job, the first collection after the imports and each older-generation one).
    Only the first job of a process imports anything, so a long-running service freezes once.
    """
    before = len(sys.modules)
    was_on = gc.isenabled()
    gc.disable()
    try:
        for name in names:
            try:
                importlib.import_module(name)
            except Exception:  # the stage that needs it imports it again and reports the error in its place
                continue
    finally:
        if len(sys.modules) > before:
            gc.freeze()
        if was_on:
            gc.enable()
