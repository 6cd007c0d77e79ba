"""The job's imports, in a thread started before the read, and the time the job waited for them.

A job's stages import what they need on first use (scipy.linalg for the banded solves, scipy.sparse
for the constraint rows, the fit and verification modules), so that ``emgpost --help`` and a job-file
check stay at the import floor. Left to the stages, those imports would be timed as the stages' own
work (the verification once read 0.4 s, all of it ``import scipy.interpolate``). :class:`Imports`
starts them in a daemon thread before the input is read, so they overlap the read; the pipeline
waits for them before the first stage that needs them and reports the wait as the manifest's
``timing_s.imports``, so every other figure is the stage's own.

A module that fails to import here is left to the stage that needs it, which raises the error where
it belongs.
"""

from __future__ import annotations

import importlib
import threading
import time

# What every fitted problem imports on first use, costliest first (scipy.linalg is most of it).
JOB_IMPORTS = (
    "scipy.linalg",
    "scipy.sparse",
    "emgpost.fit.lsq",
    "emgpost.fit.search",
    "emgpost.fit.solve",
    "emgpost.fit.verify",
    "emgpost.fit.metrics",
    "emgpost.run.fitting",
)


class Imports:
    """``JOB_IMPORTS`` imported in a background thread; :meth:`wait` joins it and says how long it waited."""

    def __init__(self, names: tuple[str, ...] = JOB_IMPORTS) -> None:
        self.names = names
        self.seconds = 0.0  # the thread's own time, start to end
        self._thread = threading.Thread(target=self._run, name="emgpost-imports", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        t0 = time.perf_counter()
        for name in self.names:
            try:
                importlib.import_module(name)
            except Exception:  # the stage that needs it imports it again and reports the error in its place
                continue
        self.seconds = time.perf_counter() - t0

    def wait(self) -> float:
        """Block until every import is done; the seconds this call waited (0 when they finished during the read)."""
        t0 = time.perf_counter()
        self._thread.join()
        return time.perf_counter() - t0
