"""Keep numpy's large temporaries in the heap between operations (glibc only).

glibc hands every allocation above 128 KiB to mmap and returns it to the
system on free, and trims the heap top above 128 KiB, so each 0.5 MB temporary
of a per-sample operation costs fresh page faults: on a 60 000-sample slack
evaluation that doubles the time (measured in bench/bench.py). Raising the
mmap and trim thresholds lets freed buffers be reused. Only the command-line
entry points and the benchmarks call ``tune``; importing emgpost as a library
leaves the process's allocator alone. ``EMGPOST_MALLOC=system`` opts out.

``tune`` also stops numpy asking for transparent huge pages (``NUMPY_MADVISE_HUGEPAGE=0``, numpy's own switch,
unless it is set already). numpy madvises every array of 4 MiB and more; where the kernel's THP ``defrag`` is
``madvise`` or ``defer+madvise`` (Ubuntu's default, and this machine's) and no huge page is free, the first touch
of each such page waits for a synchronous compaction (numpy/numpy#31590; Go dropped the advice for the same
stalls, golang/go#61718), and with the heap kept (above) the advice outlives the array. On the 10 min demo at
1 kHz the job's N search took 0.70 s with it and 0.38 s without, its constraints 0.25-0.35 s and 0.09 s, the
whole run 3.4-3.6 s and 3.0 s (bench/results/README.md).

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
    _no_huge_page_advice()
    try:
        mallopt = ctypes.CDLL("libc.so.6").mallopt
    except (OSError, AttributeError):  # musl or another libc: nothing to tune
        return False
    mallopt.argtypes, mallopt.restype = [ctypes.c_int, ctypes.c_int], ctypes.c_int
    _tuned = bool(mallopt(M_MMAP_THRESHOLD, MMAP_THRESHOLD)) and bool(mallopt(M_TRIM_THRESHOLD, TRIM_THRESHOLD))
    return _tuned


def _no_huge_page_advice() -> None:
    """NUMPY_MADVISE_HUGEPAGE=0 for this process and its workers, unless the user chose; numpy reads it at import."""
    if "NUMPY_MADVISE_HUGEPAGE" in os.environ:
        return
    os.environ["NUMPY_MADVISE_HUGEPAGE"] = "0"
    numpy = sys.modules.get("numpy")
    if numpy is not None:  # imported already (a benchmark): numpy's switch for it at run time
        switch = getattr(getattr(getattr(numpy, "_core", None), "multiarray", None), "_set_madvise_hugepage", None)
        if switch is not None:
            switch(False)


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
