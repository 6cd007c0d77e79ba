"""What the watch service looks at in its INBOX: companion names, free names to file things under, the
signature that must hold still over the settle interval, and whether a remembered failure was transient.
"""

from __future__ import annotations

import os
import stat
from pathlib import Path
from typing import Any

from emgpost.app import batch


def companion_name(name: str) -> bool:
    """``x.emg.csv`` / ``x.mvc.csv``: never an input on its own in the watched folder."""
    p = Path(name)
    return Path(p.stem).suffix in batch.COMPANIONS


def _unique(directory: Path, name: str) -> Path:
    """``directory/name``, or ``name-1``, ``name-2`` … (before the suffixes) when taken."""
    target = directory / name
    if not os.path.lexists(target):
        return target
    stem, dot, rest = name.partition(".")
    suffix = dot + rest
    k = 1
    while os.path.lexists(directory / f"{stem}-{k}{suffix}"):
        k += 1
    return directory / f"{stem}-{k}{suffix}"


def signature(path: Path) -> tuple[Any, ...] | None:
    """What must stay the same over the settle interval; None when not ready at all (looked at with ``lstat``)."""
    try:
        st = os.lstat(path)
        if stat.S_ISDIR(st.st_mode):
            if not stat.S_ISREG(os.lstat(path / "metadata.yaml").st_mode):
                return None
            items = []
            for top, _dirs, files in os.walk(path, followlinks=False):
                for n in files:
                    f = Path(top) / n
                    fs = os.lstat(f)
                    items.append((str(f.relative_to(path)), stat.S_IFMT(fs.st_mode), fs.st_size, fs.st_mtime_ns))
            return ("dir", *sorted(items))
        return ("file", st.st_size, st.st_mtime_ns)
    except OSError:  # vanished or being replaced
        return None


def _was_transient(err: dict[str, Any]) -> bool:
    """A remembered failure that said nothing about the content (also for index entries written before ``transient``)."""
    if "transient" in err:
        return bool(err["transient"])
    msg = str(err.get("message", ""))
    return (
        err.get("type") in ("MemoryError", "JobTimeout", "WorkerLost") or "No space left" in msg or "[Errno 28]" in msg
    )
