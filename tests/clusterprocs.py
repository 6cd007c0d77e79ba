"""Real processes for the cluster tests (tests/app/test_cluster*.py): a Dask scheduler and workers on loopback, the
batch client, each started in a session of its own and stopped with everything in that session at the end; /proc
then shows whether anything is left (a zombie counts as gone: PID 1 here may not reap the orphans it inherits).

``OutWatch`` polls an OUT folder while a batch runs and counts what the batch must never do: a visible output
folder that is not whole (partial), or one replaced by a second conversion (duplicated).
"""

from __future__ import annotations

import contextlib
import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import IO, Any

from emgpost.app import batch

from .conftest import wait_for

CLI = [sys.executable, "-c", "from emgpost.app.cli import console; console()"]
QUIET = {"DASK_DISTRIBUTED__LOGGING__DISTRIBUTED": "error", "PYTHONUNBUFFERED": "1"}


def _stat(pid: str) -> tuple[str, int, int] | None:
    """state, ppid and session of a process, or None when it is gone."""
    try:
        with open(f"/proc/{pid}/stat", "rb") as fh:
            fields = fh.read().rpartition(b")")[2].split()
    except OSError:
        return None
    return fields[0].decode(), int(fields[1]), int(fields[3])


def members(sessions: set[int]) -> list[int]:
    """Live (not zombie) processes of these sessions."""
    found = []
    for d in os.listdir("/proc"):
        if d.isdigit():
            st = _stat(d)
            if st is not None and st[0] != "Z" and st[2] in sessions:
                found.append(int(d))
    return found


def live(pid: int) -> bool:
    st = _stat(str(pid))
    return st is not None and st[0] != "Z"


def parent_of(pid: int) -> int | None:
    st = _stat(str(pid))
    return None if st is None else st[1]


def cmdline(pid: int) -> str:
    try:
        return Path(f"/proc/{pid}/cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace").strip()
    except OSError:
        return "?"


class Procs:
    """Every process a test starts, each the leader of a new session; ``stop`` ends the sessions, whole."""

    def __init__(self, logs: Path) -> None:
        self.logs = logs
        self.started: list[subprocess.Popen[str]] = []
        self.handles: list[IO[str]] = []

    def start(
        self, args: list[str], name: str, *, stdout: Any = None, cwd: Path | None = None
    ) -> subprocess.Popen[str]:
        log = (self.logs / f"{name}.log").open("a", encoding="utf-8")
        self.handles.append(log)
        p = subprocess.Popen(
            args,
            stdout=log if stdout is None else stdout,
            stderr=log if stdout is None else subprocess.PIPE,
            stdin=subprocess.DEVNULL,
            text=True,
            start_new_session=True,
            cwd=cwd,
            env={**os.environ, **QUIET},
        )
        self.started.append(p)
        return p

    def end(self, p: subprocess.Popen[str], grace: float = 15.0) -> None:
        """SIGTERM to every process of ``p``'s session, SIGKILL to what is left after ``grace`` seconds."""
        for sig, wait in ((signal.SIGTERM, grace), (signal.SIGKILL, 10.0)):
            for pid in members({p.pid}):
                with contextlib.suppress(ProcessLookupError):
                    os.kill(pid, sig)
            deadline = time.monotonic() + wait
            while members({p.pid}) and time.monotonic() < deadline:
                p.poll()
                time.sleep(0.05)
            if not members({p.pid}):
                break
        with contextlib.suppress(subprocess.TimeoutExpired):
            p.wait(5)

    def stop(self) -> list[str]:
        """End every session; what is still alive afterwards (pid and command line: should be nothing)."""
        for p in reversed(self.started):
            self.end(p)
        for h in self.handles:
            h.close()
        return [f"{pid} {cmdline(pid)}" for pid in members({p.pid for p in self.started})]


class DaskCluster:
    """``dask scheduler`` and ``dask worker --nworkers N`` subprocesses on 127.0.0.1."""

    def __init__(self, procs: Procs, folder: Path, workers: int = 2) -> None:
        self.procs, self.n = procs, workers
        sched_file = folder / "scheduler.json"
        self.scheduler = procs.start(
            [sys.executable, "-m", "dask", "scheduler", "--host", "127.0.0.1", "--port", "0", "--no-dashboard"]
            + ["--scheduler-file", str(sched_file)],
            "scheduler",
        )
        wait_for(lambda: _address(sched_file) is not None, 90, "the Dask scheduler to start")
        self.address = str(_address(sched_file))
        self.workers = procs.start(
            [sys.executable, "-m", "dask", "worker", self.address, "--nworkers", str(workers), "--nthreads", "1"]
            + ["--no-dashboard", "--host", "127.0.0.1"],
            "workers",
        )
        wait_for(lambda: len(self.worker_pids()) == workers, 120, f"{workers} Dask workers")

    def worker_pids(self) -> list[int]:
        """The worker processes (children of the nannies in ``dask worker``), by /proc."""
        return [
            pid
            for pid in members({self.workers.pid})
            if parent_of(pid) == self.workers.pid and "resource_tracker" not in cmdline(pid)
        ]


def _address(sched_file: Path) -> str | None:
    try:
        address: str = json.loads(sched_file.read_text())["address"]
        return address
    except (OSError, ValueError, KeyError):
        return None


def staging(out: Path) -> list[Path]:
    """Staging and swap folders of jobs in ``out``, while jobs rename them into place: os.walk skips a folder that
    is gone by the time it is listed (``Path.rglob`` raised FileNotFoundError then, about one run in twenty)."""
    return [
        Path(root) / d
        for root, dirs, _files in os.walk(out)
        for d in dirs
        if d.startswith(".") and d.endswith((".job", ".old"))
    ]


def complete(out: Path) -> bool:
    rec = batch.read_record(out)
    return bool(rec) and batch.is_current(out, rec["input_sha256"], rec["config_sha256"])


class OutWatch:
    """Polls ``out`` every 20 ms from a thread: the inode of every visible output folder seen (a second inode is a
    second conversion), and any visible folder found not whole while it stays in place (a partial output)."""

    def __init__(self, out: Path) -> None:
        self.out = out
        self.inodes: dict[str, set[int]] = {}
        self.partial: set[str] = set()
        self.attempts: set[str] = set()  # staging folder names: one per job started
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while not self._stop.is_set():
            self.look()
            time.sleep(0.02)

    def look(self) -> None:
        try:
            entries = list(self.out.iterdir())
        except OSError:
            return
        for p in entries:
            if p.name.startswith("."):
                if p.name.endswith(".job"):
                    self.attempts.add(p.name)
                continue
            try:
                ino = p.stat().st_ino
            except OSError:
                continue
            seen = self.inodes.setdefault(p.name, set())
            if ino in seen:
                continue  # looked at already: a folder is renamed into place whole, never changed there
            seen.add(ino)
            if not complete(p):
                try:
                    if p.stat().st_ino == ino:  # not swapped meanwhile: it really is incomplete
                        self.partial.add(p.name)
                except OSError:
                    pass

    def done(self) -> int:
        return len(self.inodes)

    def duplicated(self) -> list[str]:
        return sorted(k for k, v in self.inodes.items() if len(v) > 1)

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(10)
        self.look()
