"""What the watch service looks at in its INBOX: companion names, free names to file things under, the
signature that must hold still over the settle interval, and whether a remembered failure was transient.
"""

from __future__ import annotations

import contextlib
import dataclasses
import datetime as dt
import functools
import json
import os
import stat
import time
from pathlib import Path
from typing import Any

from emgpost import atomic
from emgpost.app import batch
from emgpost.errors import UsageError
from emgpost.jobs import manifest

LOCK_FILE = ".emgpost-watch.lock"
STATUS_LIST_MAX = 1000


def now_iso() -> str:
    return dt.datetime.now(dt.UTC).isoformat(timespec="milliseconds").replace("+00:00", "Z")


def companion_name(name: str) -> bool:
    """``x.emg.csv`` / ``x.mvc.csv``: never an input on its own in the watched folder."""
    p = Path(name)
    return Path(p.stem).suffix in batch.COMPANIONS


def unique_path(directory: Path, name: str) -> Path:
    """``directory/name``, or ``name-1``, ``name-2`` … (before the suffixes) when taken."""
    target = directory / name
    if not os.path.lexists(target):
        return target
    stem, dot, rest = name.partition(".")
    suffix = dot + rest

    def numbered(k: int) -> str:  # cut to fit a path component, the suffix kept (the reader is chosen by it)
        tail = f"-{k}{suffix}"
        if len(os.fsencode(tail)) > 64:
            return atomic.fit_name(stem + tail)
        return atomic.fit_name(stem, len(os.fsencode(tail))) + tail

    k = 1
    while os.path.lexists(directory / numbered(k)):
        k += 1
    return directory / numbered(k)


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


def was_transient(err: dict[str, Any]) -> bool:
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


@functools.cache
def version() -> str:
    """The installed emgpost's version (read once: status.json is rewritten every poll)."""
    return manifest.version_of("emgpost") or "unknown"


def recent_entry(name: str, rec: batch.Record) -> dict[str, Any]:
    """What status.json's ``recent`` (and the status page) says of one finished input."""
    entry = {
        "input": name,
        "filed": rec.input.name,
        "out": rec.out.name if rec.status != "failed" else None,
        "status": rec.status,
        "N": rec.N,
        "worst_margin": rec.worst_margin,
        "kind": rec.kind,
        "seconds": round(rec.seconds, 3),
        "finished": now_iso(),
    }
    if rec.error:
        entry["error"] = rec.error.get("message")
    return entry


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
        "version": version(),
        "pid": os.getpid(),
        "state": state,
        "started_unix": svc._started_unix,
        "updated_unix": time.time(),
        "updated": now_iso(),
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


class Vanished(Exception):
    """The claimed input was deleted or renamed in INBOX/processing/ by someone else during its job."""


@dataclasses.dataclass(frozen=True)
class Claim:
    """One input claimed into processing/: its INBOX name, the claimed paths (input first), when, and its
    signature at the claim (to see a writer that was not finished)."""

    name: str
    claimed: list[Path]
    start: float
    signature: Any


def move_back(paths: list[Path], inbox: Path) -> list[Path]:
    """Rename what is left of ``paths`` back into INBOX (under a free name); the new paths, in order."""
    back = []
    for p in paths:
        if os.path.lexists(p):
            target = unique_path(inbox, p.name)
            os.rename(p, target)
            back.append(target)
    return back


def move_group(paths: list[Path], dest: Path, *, strict: bool = True) -> list[Path]:
    """Rename ``paths`` (an input, then its companions) into ``dest``, each under a free name.

    A companion gone meanwhile is skipped; the input gone raises ``Vanished`` (unless not ``strict``), so whoever
    can drop a file into INBOX cannot stop the service by taking it away again."""
    moved = []
    dest.mkdir(parents=True, exist_ok=True)  # an area deleted under a running service is made again
    for k, p in enumerate(paths):
        target = unique_path(dest, p.name)
        try:
            os.rename(p, target)
        except FileNotFoundError:
            if k == 0 and strict:
                raise Vanished(p.name) from None
            continue
        moved.append(target)
    return moved


def file_failed(group: list[Path], failed: Path, doc: dict[str, Any], config_source: str | None) -> Path | None:
    """Rename an input (and its companions) into ``failed/`` with ``<name>.error.json`` beside it; None if the
    input is gone."""
    try:
        target = move_group(group[:1], failed)[0]
    except (Vanished, FileNotFoundError):
        return None
    # the job's message names the claimed paths in processing/ (a duplicate's, the first one's): a failed input and
    # its companions now lie in failed/, and the file says so
    moved = {os.path.join(group[0].parent, ""): os.path.join(failed, "")}
    doc = {"sha256": None, **_relocated(doc, moved), "failed": now_iso(), "config": config_source}
    doc["file"] = str(target)
    _write_beside(failed / f"{target.name}.error.json", json.dumps(doc, indent=1) + "\n")
    move_group(group[1:], failed, strict=False)
    return target


def _write_beside(path: Path, text: str, tries: int = 5) -> bool:
    """``text`` written whole to ``path``; False if a neighbour took each temporary away before it was renamed.

    On a shared folder anyone may delete or rename a file they see, our temporary included: each try starts a new
    one, and a neighbour who wins every time costs the input its error.json, not the service its life (the
    service's log keeps the error either way).
    """
    for _ in range(tries):
        try:
            atomic.write_text(path, text)
            return True
        except FileNotFoundError:
            path.parent.mkdir(parents=True, exist_ok=True)  # the folder itself may have gone
    return False


def _relocated(value: Any, moved: dict[str, str]) -> Any:
    """``value`` with the folders in its strings replaced by where their files now are."""
    if isinstance(value, str):
        for old, new in moved.items():
            value = value.replace(old, new)
        return value
    if isinstance(value, dict):
        return {k: _relocated(v, moved) for k, v in value.items()}
    if isinstance(value, list):
        return [_relocated(v, moved) for v in value]
    return value


def lock(folder: Path, role: str = "INBOX", pidfile: Path | None = None) -> int:
    """One service per INBOX and per OUTBOX: ``flock`` on a descriptor of the folder itself (released by the OS
    even on SIGKILL; deleting a file cannot release it). ``pidfile`` (default FOLDER/.emgpost-watch.lock) only tells who holds
    it.

    Two services sharing an OUTBOX would both write ``same/`` for two different ``same.csv`` and lose updates of
    index.json and status.json, so the OUTBOX is held the same way as the INBOX."""
    import fcntl

    pidfile = folder / LOCK_FILE if pidfile is None else pidfile
    fd = os.open(folder, os.O_RDONLY | os.O_DIRECTORY | getattr(os, "O_CLOEXEC", 0))
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        os.close(fd)
        try:
            other = pidfile.read_text(encoding="utf-8").strip() or "?"
        except OSError:
            other = "?"
        what = "served" if role == "INBOX" else "written"
        fix = "stop it first" if role == "INBOX" else "stop it first, or give this one another --out"
        raise UsageError(f"{folder} ({role}) is already {what} by another emgpost watch (pid {other}); {fix}") from None
    with contextlib.suppress(OSError):
        atomic.write_text(pidfile, f"{os.getpid()}\n")
    return fd


def mark_superseded(out: Path, new: str, index: dict[str, dict[str, Any]]) -> bool:
    """Note in ``out``'s record and in the index that ``new`` replaced it; False when ``out`` holds no record."""
    rec = batch.read_record(out)
    if rec is None:
        return False
    rec.update({"superseded_by": new, "superseded": now_iso()})
    with contextlib.suppress(OSError):
        atomic.write_text(out / batch.BATCH_FILE, json.dumps(rec, indent=1) + "\n")
    for entry in index.values():
        if entry.get("out") == out.name:
            entry["superseded_by"] = new
    return True
