"""Keep numpy's large temporaries in the heap between operations (glibc only).

glibc hands every allocation above 128 KiB to mmap and returns it to the
system on free, and trims the heap top above 128 KiB, so each 0.5 MB temporary
of a per-sample operation costs fresh page faults: on a 60 000-sample slack
evaluation that doubles the time (measured in bench/bench.py). Raising the
mmap and trim thresholds lets freed buffers be reused. Only the command-line
entry points and the benchmarks call ``tune``; importing emgpost as a library
leaves the process's allocator alone. ``EMGPOST_MALLOC=system`` opts out.

``collect_garbage`` pauses and resumes Python's cyclic collector around the CLI's start-up.
"""

from __future__ import annotations

import ctypes
import gc
import os
import sys

M_TRIM_THRESHOLD = -1
M_MMAP_THRESHOLD = -3
MMAP_THRESHOLD = 64 << 20  # arrays above this still go straight to mmap
TRIM_THRESHOLD = 32 << 20  # free heap kept for reuse before it is returned (counts as resident)

_tuned: bool | None = None


def tune() -> bool:
    """Raise glibc's mmap and trim thresholds once; True if they are in effect."""
    global _tuned
    if _tuned is not None:
        return _tuned
    _tuned = False
    if os.environ.get("EMGPOST_MALLOC", "").lower() == "system" or not sys.platform.startswith("linux"):
        return False
    try:
        mallopt = ctypes.CDLL("libc.so.6").mallopt
    except (OSError, AttributeError):  # musl or another libc: nothing to tune
        return False
    mallopt.argtypes, mallopt.restype = [ctypes.c_int, ctypes.c_int], ctypes.c_int
    _tuned = bool(mallopt(M_MMAP_THRESHOLD, MMAP_THRESHOLD)) and bool(mallopt(M_TRIM_THRESHOLD, TRIM_THRESHOLD))
    return _tuned


_gc_paused = False
_gc_frozen = False


def collect_garbage(on: bool) -> None:
    """Pause the cyclic garbage collector (``on=False``), or resume it if this module paused it.

    The CLI pauses it while the plugins are imported and the command line is parsed: start-up allocates many
    objects and frees few, and the collections that triggers over numpy's and the plugins' objects cost 10-20 ms
    of ``--help``. A collector the caller had switched off stays off. The first resume freezes what start-up
    made (``gc.freeze``): modules, classes and the plugins live as long as the process, and each collection of
    the job would otherwise scan them again (the first one after start-up alone 5-15 ms).
    """
    global _gc_paused, _gc_frozen
    if not on and gc.isenabled():
        gc.disable()
        _gc_paused = True
    elif on and _gc_paused:
        if not _gc_frozen:  # once: a process calling main again (tests) keeps its later garbage collectable
            gc.freeze()
            _gc_frozen = True
        gc.enable()
        _gc_paused = False
