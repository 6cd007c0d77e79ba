"""What the watch service looks at in its INBOX: companion names, free names to file things under, the
signature that must hold still over the settle interval, and whether a remembered failure was transient.
"""

from __future__ import annotations

import contextlib
import datetime as dt
import json
import os
import stat
import time
from pathlib import Path
from typing import Any

from emgpost import atomic
from emgpost.app import batch
from emgpost.errors import UsageError

LOCK_FILE = ".emgpost-watch.lock"
STATUS_LIST_MAX = 1000


def _now_iso() -> str:
    return dt.datetime.now(dt.UTC).isoformat(timespec="milliseconds").replace("+00:00", "Z")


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


def add_recorded_outputs(outbox: Path, index: dict[str, dict[str, Any]]) -> None:
    """Outputs renamed into place just before a crash are not lost: their record says what they hold."""
    for rec_path in outbox.glob(f"*/{batch.BATCH_FILE}"):
        rec = batch.read_record(rec_path.parent)
        if not rec or "input_sha256" not in rec or "config_sha256" not in rec:
            continue
        key = f"{rec['input_sha256']}:{rec['config_sha256']}"
        if index.get(key, {}).get("status") != "done":
            index[key] = {
                "status": "done",
                "out": rec_path.parent.name,
                "input": rec.get("input_name"),
                "unix": rec.get("created_unix"),
            }


def status(svc: Any, state: str) -> dict[str, Any]:
    """What OUTBOX/status.json says of the service ``svc`` (an ``emgpost.app.service.Service``)."""
    totals: dict[str, int] = {}

    def names(area: str) -> list[str]:
        d = svc.area(area)
        found = sorted(p.name for p in d.iterdir() if not p.name.endswith(".error.json")) if d.is_dir() else []
        totals[area] = len(found)
        return found[:STATUS_LIST_MAX]  # the totals say how many there are

    return {
        "service": "emgpost watch",
        "pid": os.getpid(),
        "state": state,
        "started_unix": svc._started_unix,
        "updated_unix": time.time(),
        "updated": _now_iso(),
        "inbox": str(svc.inbox),
        "outbox": str(svc.outbox),
        "settle_s": svc.settle,
        "config": svc.cfg.source,
        "config_sha256": svc.cfg_hash,
        "queued": list(svc._queued),
        "waiting": list(svc._waiting),
        "running": svc._running,
        "processing": names("processing"),
        "done": names("done"),
        "failed": names("failed"),
        "recent": svc._recent,
        "counts": dict(svc.counts),
        "totals": totals,
    }


def lock(inbox: Path) -> int:
    """One service per INBOX: ``flock`` on a descriptor of the INBOX folder itself (released by the OS even on
    SIGKILL; deleting a file cannot release it). INBOX/.emgpost-watch.lock only tells who holds it."""
    import fcntl

    fd = os.open(inbox, os.O_RDONLY | os.O_DIRECTORY | getattr(os, "O_CLOEXEC", 0))
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        os.close(fd)
        try:
            other = (inbox / LOCK_FILE).read_text(encoding="utf-8").strip() or "?"
        except OSError:
            other = "?"
        raise UsageError(f"{inbox} is already served by another emgpost watch (pid {other}); stop it first") from None
    with contextlib.suppress(OSError):
        atomic.write_text(inbox / LOCK_FILE, f"{os.getpid()}\n")
    return fd


def mark_superseded(out: Path, new: str, index: dict[str, dict[str, Any]]) -> bool:
    """Note in ``out``'s record and in the index that ``new`` replaced it; False when ``out`` holds no record."""
    rec = batch.read_record(out)
    if rec is None:
        return False
    rec.update({"superseded_by": new, "superseded": _now_iso()})
    with contextlib.suppress(OSError):
        atomic.write_text(out / batch.BATCH_FILE, json.dumps(rec, indent=1) + "\n")
    for entry in index.values():
        if entry.get("out") == out.name:
            entry["superseded_by"] = new
    return True
