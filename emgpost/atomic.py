"""Atomic file output: write under a temporary name in the same directory, then rename.

A reader of the output directory never sees a partial file, and a crash
leaves at most a ``.*.part`` file that the next run ignores.

Files are created ``0666 & ~umask`` (directories from :func:`mkdtemp`
``0777 & ~umask``), like ``open()`` and ``mkdir`` would make them: ``mkstemp``
alone makes every output 0600, which a web server or a colleague's account
cannot read.

Each file is flushed to disk (fsync) before it is renamed into place. Inside
:func:`synced_together` (a job's staging folder, moved into place only after
it), the flushes run in background threads instead and the block waits for
them all at its end: the disk waits of the files overlap each other and the
work that follows, and every file is on disk before the folder moves.
"""

from __future__ import annotations

import contextlib
import contextvars
import os
import threading
from collections.abc import Iterator
from pathlib import Path
from typing import IO, TYPE_CHECKING, Any

from emgpost import lazy

if TYPE_CHECKING:
    import tempfile
else:  # on first write: importing the exporters and readers that write (`emgpost plugins`) costs none of it
    tempfile = lazy.module("tempfile")

_UMASK: int | None = None
_UMASK_LOCK = threading.Lock()


def read_umask() -> int:
    """The process umask now, read without changing it where the system allows (:func:`umask` caches it)."""
    try:  # Linux: read it without changing it (no window where another thread sees umask 0)
        with open("/proc/self/status", encoding="ascii") as fh:
            for line in fh:
                if line.startswith("Umask:"):
                    return int(line.split()[1], 8)
    except (OSError, ValueError, IndexError):
        pass
    old = os.umask(0o077)  # the brief window is at its safest value, not 0
    os.umask(old)
    return old


def umask() -> int:
    """The process umask, read once per process (under a lock)."""
    global _UMASK
    if _UMASK is None:
        with _UMASK_LOCK:
            if _UMASK is None:
                _UMASK = read_umask()
    return _UMASK


def file_mode() -> int:
    """The mode a new output file gets: ``0o666 & ~umask``."""
    return 0o666 & ~umask()


NAME_MAX = 255  # bytes of one path component on the file systems emgpost runs on (ext4, xfs, tmpfs, APFS)
_RANDOM = 8  # the random part tempfile adds


def fit_name(name: str, room: int = 0) -> str:
    """``name`` if it and ``room`` more bytes fit in one path component, else its head with ``~`` and a hash.

    Every name emgpost derives from an input (staging folders, temporary files, swaps) goes through this, so a
    legal input name of up to NAME_MAX bytes never becomes an illegal derived one; the hash keeps two long names
    with one head apart."""
    raw = os.fsencode(name)
    if len(raw) + room <= NAME_MAX:
        return name
    import hashlib  # here: loading OpenSSL costs start-up more than click does, and long names are rare

    tail = "~" + hashlib.sha256(raw).hexdigest()[:10]
    head = raw[: max(0, NAME_MAX - room - len(tail))]
    return os.fsdecode(head).encode("utf-8", "surrogateescape").decode("utf-8", "ignore") + tail


def temp_prefix(name: str, suffix: str, tag: str = "") -> str:
    """``.<name>.[<tag>.]``, ``name`` cut to fit, for a temporary sibling ``.<name>.[<tag>.]<random><suffix>``."""
    tag = f"{tag}." if tag else ""
    return f".{fit_name(name, 2 + len(tag) + _RANDOM + len(os.fsencode(suffix)))}.{tag}"


def mkdtemp(prefix: str, suffix: str, dir: str | os.PathLike[str]) -> str:
    """``tempfile.mkdtemp`` whose directory is ``0o777 & ~umask`` (mkdtemp's own is 0700)."""
    path = tempfile.mkdtemp(prefix=prefix, suffix=suffix, dir=dir)
    os.chmod(path, 0o777 & ~umask())
    return path


class _Syncs:
    """fsyncs running in threads (each on its own duplicate of the file's descriptor), waited for together."""

    def __init__(self) -> None:
        self.threads: list[threading.Thread] = []
        self.errors: list[OSError] = []

    def start(self, fd: int) -> None:
        dup = os.dup(fd)  # the file is closed and renamed meanwhile; the duplicate keeps it open for the fsync
        t = threading.Thread(target=self._sync, args=(dup,), name="emgpost-fsync", daemon=True)
        t.start()
        self.threads.append(t)

    def _sync(self, fd: int) -> None:
        try:
            os.fsync(fd)
        except OSError as exc:
            self.errors.append(exc)
        finally:
            os.close(fd)

    def wait(self) -> None:
        for t in self.threads:
            t.join()
        if self.errors:
            raise self.errors[0]


_SYNCS: contextvars.ContextVar[_Syncs | None] = contextvars.ContextVar("emgpost_atomic_syncs", default=None)


@contextlib.contextmanager
def synced_together() -> Iterator[None]:
    """Within the block, :func:`atomic_open` flushes files to disk in background threads; the block ends when they
    are all on disk (the first failure raised then, unless the block itself raised)."""
    syncs = _Syncs()
    token = _SYNCS.set(syncs)
    try:
        yield
    except BaseException:
        with contextlib.suppress(OSError):  # the block's own error is the one to report
            syncs.wait()
        raise
    finally:
        _SYNCS.reset(token)
    syncs.wait()


def _fsync(fd: int) -> None:
    syncs = _SYNCS.get()
    if syncs is None:
        os.fsync(fd)
    else:
        syncs.start(fd)


@contextlib.contextmanager
def atomic_open(path: str | os.PathLike[str], mode: str = "w", **kwargs: object) -> Iterator[IO[Any]]:
    """Open a temporary sibling of ``path`` for writing; rename it over ``path`` on success."""
    target = Path(path)
    fd, tmp = tempfile.mkstemp(prefix=temp_prefix(target.name, ".part"), suffix=".part", dir=target.parent)
    try:
        with os.fdopen(fd, mode, **kwargs) as fh:  # type: ignore[call-overload]
            os.fchmod(fh.fileno(), file_mode())
            yield fh
            fh.flush()
            _fsync(fh.fileno())
        os.replace(tmp, target)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise


def write_text(path: str | os.PathLike[str], text: str) -> Path:
    """Atomically write ``text`` (UTF-8, newline as given).

    A file name that is not UTF-8 reaches text as surrogate escapes, which UTF-8 cannot hold: each is written
    as ``?``, as ``ls`` shows it, instead of failing the job whose only fault is its name."""
    with atomic_open(path, "w", encoding="utf-8", errors="replace", newline="") as fh:
        fh.write(text)
    return Path(path)


def write_bytes(path: str | os.PathLike[str], data: bytes) -> Path:
    """Atomically write ``data``."""
    with atomic_open(path, "wb") as fh:
        fh.write(data)
    return Path(path)
