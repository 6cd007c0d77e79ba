"""What the hostile-inbox tests share: an outside secret and the search for leaks of it, subprocesses under a
timeout (a hang is counted, tests/hostile_figures.py), the watcher's child processes, and a disk that is really full."""

from __future__ import annotations

import contextlib
import os
import shutil
import signal
import subprocess
from collections.abc import Callable, Iterator
from pathlib import Path

from emgpost.testing.synth import experiment1_demo, write_csv

from .. import conftest
from ..hostile_figures import FIGURES
from .inboxes import CLI

SECRET = "TOP-SECRET-FIRST-LINE"
INJECTION = 'd\n  textmsg("INJECTED")\n  # x.csv'  # a file name that once wrote live URScript and CSV rows


_LONG: dict[str, bytes] = {}


def long_csv(tmp_path: Path) -> Path:
    """A demonstration whose job takes several seconds (generated once per session)."""
    p = tmp_path / "long-source.csv"
    if "data" not in _LONG:
        write_csv(experiment1_demo(duration=600.0, rate=200.0, seed=9), p)  # seconds of fit, well past a 1 s limit
        _LONG["data"] = p.read_bytes()
    elif not p.exists():
        p.write_bytes(_LONG["data"])
    return p


def secret(tmp_path: Path) -> Path:
    p = tmp_path / "outside" / "secret.csv"
    p.parent.mkdir(exist_ok=True)
    p.write_text(f"{SECRET},x,y\n1,2,3\n")
    return p


def leaks(*roots: Path) -> list[Path]:
    """Files under ``roots`` (error JSON, logs, status, outputs) that hold the outside file's content.

    A refused hard link filed in failed/ is the outside file itself (same inode, same permissions), not a copy."""
    found = []
    for root in roots:
        for top, _dirs, files in os.walk(root):
            for n in files:
                p = Path(top) / n
                if os.path.islink(p) or not p.is_file() or os.stat(p).st_nlink > 1:
                    continue
                if SECRET.encode() in p.read_bytes():
                    found.append(p)
    FIGURES["leaks"] += len(found)
    return found


def run(args: list[str], timeout: float, env: dict[str, str] | None = None) -> subprocess.CompletedProcess[str]:
    try:
        return subprocess.run(
            [*CLI, *args],
            capture_output=True,
            text=True,
            timeout=timeout,
            check=False,
            env=None if env is None else {**os.environ, **env},
        )
    except subprocess.TimeoutExpired:
        FIGURES["hangs"] += 1
        raise


def wait_for(cond: Callable[[], object], timeout: float, what: str) -> None:
    """tests/conftest.py's wait_for, counting a timeout as a hang."""
    try:
        conftest.wait_for(cond, timeout, what)
    except AssertionError:
        FIGURES["hangs"] += 1
        raise


def children(pid: int) -> list[int]:
    out = []
    for d in Path("/proc").iterdir():
        if d.name.isdigit():
            try:
                fields = (d / "stat").read_text().rsplit(")", 1)[1].split()
            except OSError:
                continue
            if int(fields[1]) == pid and fields[0] != "Z":
                out.append(int(d.name))
    return out


def alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"


@contextlib.contextmanager
def watching(inbox: Path, outbox: Path, log: Path, *args: str) -> Iterator[subprocess.Popen[bytes]]:
    """A ``watch`` subprocess; leaving the block sends SIGTERM, which must end it with 0; one still running is a hang."""
    proc = subprocess.Popen(
        [*CLI, "watch", str(inbox), "--out", str(outbox), "--poll", "0.05", "--no-report", "--log", str(log), *args],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    try:
        yield proc
        crashed = proc.poll() is not None  # it ended before it was asked to
        proc.send_signal(signal.SIGTERM)  # the first SIGTERM is obeyed
        code = proc.wait(timeout=30)
        FIGURES["crashes"] += crashed or code != 0
        assert code == 0 and not crashed
    finally:
        if proc.poll() is None:
            FIGURES["hangs"] += 1
            proc.kill()
            proc.wait(10)


def rss_mb(pid: int) -> float:
    """The high-water RSS of ``pid`` and of its children now alive, in MB (0 for a process gone)."""
    peak = 0.0
    for p in (pid, *children(pid)):
        with contextlib.suppress(OSError):
            for line in Path(f"/proc/{p}/status").read_text().splitlines():
                if line.startswith("VmHWM:"):
                    peak = max(peak, int(line.split()[1]) / 1024)
    FIGURES["rss_mb"] = max(FIGURES["rss_mb"], peak)
    return peak


class FullDisk:
    """``where`` on storage that refuses writes until ``free()`` is called.

    A small tmpfs filled to the last block gives the real ENOSPC where mounting is allowed (root in a container);
    elsewhere (or with EMGPOST_TEST_NO_TMPFS=1) a file-size rlimit on the watcher (``limit``, its preexec_fn, raised
    again with ``prlimit``) gives EFBIG from the same write calls. Either way nothing is faked in emgpost's process."""

    FILLERS = (("filler", 65536), ("filler-tail", 512))

    def __init__(self, where: Path) -> None:
        where.mkdir()
        self.where = where
        self.pid: int | None = None  # the watcher's, once started
        self.mounted = self._mount()

    def _mount(self) -> bool:
        if os.geteuid() != 0 or not shutil.which("mount") or os.environ.get("EMGPOST_TEST_NO_TMPFS"):
            return False
        cmd = ["mount", "-t", "tmpfs", "-o", "size=8m,mode=0755", "tmpfs", str(self.where)]
        return subprocess.run(cmd, capture_output=True, check=False).returncode == 0

    def fill(self) -> None:
        if self.mounted:  # unbuffered, so the last partial block is written too
            for name, block in self.FILLERS:
                with contextlib.suppress(OSError), (self.where / name).open("wb", buffering=0) as fh:
                    while True:
                        fh.write(b"\0" * block)

    def free(self) -> None:
        if self.mounted:
            for name, _block in self.FILLERS:
                (self.where / name).unlink(missing_ok=True)
            return
        import resource

        assert self.pid is not None
        todo, unlimited = [self.pid], (resource.RLIM_INFINITY, resource.RLIM_INFINITY)
        while todo:  # the watcher and its worker processes
            pid = todo.pop()
            with contextlib.suppress(ProcessLookupError):
                resource.prlimit(pid, resource.RLIMIT_FSIZE, unlimited)
            todo += children(pid)

    def limit(self) -> None:
        """The watcher's preexec_fn where no tmpfs could be mounted."""
        if not self.mounted:
            import resource

            resource.setrlimit(resource.RLIMIT_FSIZE, (2048, resource.RLIM_INFINITY))

    def __enter__(self) -> FullDisk:
        return self

    def __exit__(self, *_exc: object) -> None:
        if self.mounted:
            subprocess.run(["umount", "-l", str(self.where)], capture_output=True, check=False)
