"""Where batch and watch jobs run: worker processes (one per job slot, reused, killed past a job's time limit,
dying with their parent).

``emgpost.app.dispatch.run_all`` hands a batch's work here; the watch service runs one job at a time through a
``Worker``, and a Dask or Ray worker runs each of its jobs through one too (``emgpost.app.cluster``).
"""

from __future__ import annotations

import contextlib
import os
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

from emgpost.app import batch
from emgpost.errors import UsageError
from emgpost.jobs import config, plugins

_WORKER_HOST: plugins.Host | None = None


def _worker_host() -> plugins.Host:
    global _WORKER_HOST
    if _WORKER_HOST is None:
        _WORKER_HOST = plugins.load()
    return _WORKER_HOST


def work(
    args: tuple[Path, Path, config.JobConfig, bool] | tuple[Path, Path, config.JobConfig, bool, Path | None],
) -> batch.Record:
    """``process`` one (input, out, job, force[, root]) item in a worker process."""
    input_path, out, cfg, force, *rest = args
    return batch.process(input_path, out, cfg, _worker_host(), force=force, root=rest[0] if rest else None)


def convert_job(
    input_path: Path, out: Path, cfg: config.JobConfig, input_sha: str | None, extra: dict[str, Any] | None
) -> batch.Record:
    """``convert`` in a worker process (the watch service's jobs when they have a time limit); its progress
    messages go to the parent as ``("stage", text)`` replies before the job's own (``Worker.run``'s ``on_stage``)."""
    return batch.convert(input_path, out, cfg, _worker_host(), input_sha=input_sha, extra=extra, progress=_send_stage)


_REPLIES: Any = None  # in a worker process: its reply pipe (for the stage messages of the job in hand)
_REPLIES_LOCK = threading.Lock()


def _send_stage(text: str) -> None:
    with _REPLIES_LOCK, contextlib.suppress(OSError, ValueError, AttributeError):
        _REPLIES.send(("stage", str(text)))


def die_with_parent() -> None:
    """Worker initializer: the kernel kills this process when its parent dies (Linux ``PR_SET_PDEATHSIG``)."""
    if sys.platform.startswith("linux"):
        try:
            import ctypes

            libc = ctypes.CDLL(None, use_errno=True)
            libc.prctl(1, signal.SIGKILL, 0, 0, 0)  # PR_SET_PDEATHSIG = 1
        except (OSError, AttributeError):
            pass


# What a job imports on first use (the CLI and the plugins defer them for start-up): a worker imports them
# before it says it is ready, so a job's time limit measures the job, not the interpreter's imports.
WARM_UP = (
    "scipy.sparse",  # the fit's (emgpost.jobs.warm.JOB_IMPORTS): its modules import it on first use
    "emgpost.engine.search",
    "emgpost.engine.solve",
    "emgpost.engine.verify",
    "emgpost.engine.timelaw",
    "emgpost.engine.metrics",
    "emgpost.semg.envelope",
    "emgpost.export.program",
    "scipy.interpolate",
    "scipy.spatial",
    "clarabel",
    # the report exporter's matplotlib (batch and watch write report.html by default)
    "matplotlib.figure",
    "matplotlib.backends.backend_agg",
    "matplotlib.backends.backend_svg",
    "emgpost_report.page",
)


def _warm_up() -> None:
    import importlib

    for name in WARM_UP:
        with contextlib.suppress(ImportError):
            importlib.import_module(name)


# The parent's ends of every worker's pipes. A forked worker closes its copies first thing: while it held the job
# pipe's write end, the pipe would never reach EOF when the parent dies.
_PARENT_ENDS: set[Any] = set()

# Native modules whose threads or state a forked child must not inherit (the parent batch never loads them itself;
# if something did, the workers are spawned as before).
_NOT_FORKED_AFTER = ("clarabel", "piqp", "proxsuite")


def start_method(fork: bool) -> Literal["fork", "spawn"]:
    """``fork`` when asked for and safe (Linux, this process runs no other thread and has loaded no solver), else
    ``spawn``. A forked worker starts with emgpost and the plugins imported: a new interpreter takes a second or
    more to import them, which a batch of one file otherwise waits for."""
    safe = sys.platform.startswith("linux") and threading.active_count() == 1
    return "fork" if fork and safe and not any(m in sys.modules for m in _NOT_FORKED_AFTER) else "spawn"


def _worker_main(rx: Any, tx: Any, parent: int) -> None:
    for end in list(_PARENT_ENDS):
        end.close()
    _PARENT_ENDS.clear()
    die_with_parent()
    if os.getppid() != parent:  # the parent died before the death signal was armed
        os._exit(0)
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the parent decides what a Ctrl-C means
    global _REPLIES
    _REPLIES = tx
    _worker_host()  # plugins loaded before the first job's clock starts
    _warm_up()
    try:
        tx.send(("ready", os.getpid()))
    except (OSError, ValueError):
        os._exit(0)
    while True:
        try:
            fn, args = rx.recv()
        except (EOFError, OSError):  # the parent is gone: the pipe is the watchdog while idle
            os._exit(0)
        try:
            reply: tuple[str, Any] = ("ok", fn(*args))
        except BaseException as exc:  # reported to the parent, which decides
            reply = ("error", batch.error_info(exc, _WORKER_HOST))
        try:
            with _REPLIES_LOCK:
                tx.send(reply)
        except (OSError, ValueError):
            os._exit(0)


def serve(job_fd: int, reply_fd: int, parent: int) -> None:
    """The worker loop of a process started by ``Worker(popen=True)``, on the two pipe ends it was handed."""
    from multiprocessing.connection import Connection

    _worker_main(Connection(job_fd, writable=False), Connection(reply_fd, readable=False), parent)


class _Child:
    """A ``subprocess.Popen`` seen as a ``multiprocessing.Process`` (what ``Worker`` calls of it)."""

    def __init__(self, popen: subprocess.Popen[bytes]) -> None:
        self.popen = popen
        self.pid = popen.pid

    def is_alive(self) -> bool:
        return self.popen.poll() is None

    def kill(self) -> None:
        self.popen.kill()

    def join(self, timeout: float) -> None:
        with contextlib.suppress(subprocess.TimeoutExpired):
            self.popen.wait(timeout)


class Worker:
    """One worker process, reused job after job; a job past its time limit kills it (the next job starts a fresh one).

    ``popen``: started with ``subprocess`` rather than ``multiprocessing``, for a caller that is itself a daemonic
    multiprocessing child (a Dask worker), which ``multiprocessing`` does not let have children.
    """

    def __init__(self, *, fork: bool = False, popen: bool = False) -> None:
        self.fork = fork  # fork this process if that is safe (``start_method``), else spawn a new interpreter
        self.popen = popen
        self.proc: Any = None
        self.conn: Any = None  # replies (what to wait on)
        self.tx: Any = None  # jobs
        self.deadline = float("inf")
        self.item: Any = None
        self.ready = False

    def alive(self) -> bool:
        return self.proc is not None and self.proc.is_alive()

    def start(self) -> None:
        """Start the process without waiting for it (its imports overlap whatever the caller does next)."""
        if self.alive():
            return
        self.kill()
        if self.popen:
            self._start_popen()
            return
        import multiprocessing

        how = start_method(self.fork)
        ctx = multiprocessing.get_context("fork") if how == "fork" else multiprocessing.get_context("spawn")
        # two one-way OS pipes, not a socketpair: the service opens no socket of any kind
        job_rx, job_tx = ctx.Pipe(duplex=False)
        reply_rx, reply_tx = ctx.Pipe(duplex=False)
        self.proc = ctx.Process(
            target=_worker_main, args=(job_rx, reply_tx, os.getpid()), daemon=True, name="emgpost-worker"
        )
        _PARENT_ENDS.update((reply_rx, job_tx))
        self.proc.start()
        job_rx.close()
        reply_tx.close()
        self.conn, self.tx = reply_rx, job_tx
        self.ready = False

    def _start_popen(self) -> None:
        from multiprocessing.connection import Connection

        job_rx, job_tx = os.pipe()
        reply_rx, reply_tx = os.pipe()
        try:
            code = f"from emgpost.app import executors; executors.serve({job_rx}, {reply_tx}, {os.getpid()})"
            # A Dask nanny sets MALLOC_TRIM_THRESHOLD_ for its workers; any such variable turns off glibc's dynamic mmap
            # threshold, so every large numpy temporary is a fresh mmap (jobs measured 2-2.7x slower): not for the job.
            env = {k: v for k, v in os.environ.items() if k != "MALLOC_TRIM_THRESHOLD_"}
            popen = subprocess.Popen(
                [sys.executable, "-c", code],
                pass_fds=(job_rx, reply_tx),
                stdin=subprocess.DEVNULL,
                close_fds=True,
                env=env,
            )
        except BaseException:
            for fd in (job_rx, job_tx, reply_rx, reply_tx):
                os.close(fd)
            raise
        os.close(job_rx)
        os.close(reply_tx)
        self.proc = _Child(popen)
        self.conn, self.tx = Connection(reply_rx, writable=False), Connection(job_tx, readable=False)
        self.ready = False

    def _ready(self) -> None:
        if self.ready:
            return
        if not self.conn.poll(batch.STARTUP_TIMEOUT):
            self.kill()
            raise batch.WorkerLost(f"the worker process did not start within {batch.STARTUP_TIMEOUT:g} s")
        try:
            self.conn.recv()
        except (EOFError, OSError):
            self.kill()
            raise batch.WorkerLost("the worker process died while starting") from None
        self.ready = True

    def submit(self, fn: Callable[..., Any], args: tuple[Any, ...], timeout: float | None, item: Any = None) -> None:
        self.start()
        self._ready()
        self.item = item
        self.tx.send((fn, args))
        self.deadline = time.monotonic() + timeout if timeout else float("inf")

    def collect(self) -> tuple[str, Any]:
        """The reply of the job in hand (call when ``conn`` is readable); ``WorkerLost`` when the worker died."""
        try:
            reply: tuple[str, Any] = self.conn.recv()
        except (EOFError, OSError):
            self.kill()
            raise batch.WorkerLost("the worker process died (killed or out of memory)") from None
        if reply[0] != "stage":  # a progress message of the job in hand, which goes on
            self.deadline, self.item = float("inf"), None
        return reply

    def run(
        self,
        fn: Callable[..., Any],
        args: tuple[Any, ...],
        timeout: float | None,
        on_stage: Callable[[str], None] | None = None,
    ) -> Any:
        """Run one job and return its result; raises ``JobTimeout``, ``WorkerLost`` or ``JobFailed``.

        ``on_stage`` is called with each progress message the job sends (``convert_job`` does). Anything raised
        while waiting (a signal handler's exception) kills the worker first.
        """
        try:
            self.submit(fn, args, timeout)
            while True:
                left = self.deadline - time.monotonic()
                if left <= 0:
                    self.kill()
                    raise batch.JobTimeout(f"the job ran past its time limit of {timeout:g} s and was killed")
                if self.conn.poll(min(left, 1.0)):
                    kind, value = self.collect()
                    if kind == "stage":
                        if on_stage is not None:
                            on_stage(value)
                        continue
                    if kind == "ok":
                        return value
                    raise JobFailed(value)
                if not self.alive():
                    self.kill()
                    raise batch.WorkerLost("the worker process died (killed or out of memory)")
        except (batch.JobTimeout, batch.WorkerLost, JobFailed):
            raise
        except BaseException:
            self.kill()
            raise

    def kill(self) -> None:
        if self.proc is not None:
            if self.proc.is_alive():
                self.proc.kill()
            self.proc.join(5)
            self.proc = None
        for c in (self.conn, self.tx):
            if c is not None:
                _PARENT_ENDS.discard(c)
                c.close()
        self.conn = self.tx = None
        self.deadline, self.item, self.ready = float("inf"), None, False


class JobFailed(Exception):
    """A job raised in a worker process; ``info`` is its ``error_info``."""

    def __init__(self, info: dict[str, Any]) -> None:
        super().__init__(info.get("message"))
        self.info = info


def run_workers(work: list[tuple[Any, ...]], jobs: int, timeout: float | None) -> Iterator[batch.Record]:
    """``process`` every item in up to ``jobs`` worker processes, each job killed past ``timeout`` seconds."""
    from multiprocessing.connection import wait

    workers = [Worker(fork=True) for _ in range(max(1, min(jobs, len(work))))]
    pending = list(work)
    try:
        for w in workers:  # all import at once
            w.start()
        while pending or any(w.item is not None for w in workers):
            yield from _hand_out(workers, pending, timeout)
            busy = [w for w in workers if w.item is not None]
            if not busy:
                continue
            left = min(w.deadline for w in busy) - time.monotonic()
            ready = wait([w.conn for w in busy], timeout=max(0.0, min(left, 1.0)))
            now = time.monotonic()
            for w in busy:
                rec = _outcome(w, w.conn in ready, now, timeout)
                if rec is not None:
                    yield rec
    finally:
        for w in workers:
            w.kill()


def _failed(item: tuple[Any, ...], exc: BaseException) -> batch.Record:
    return batch.Record(input=item[0], out=item[1], status="failed", error=batch.error_info(exc, None))


def _hand_out(workers: list[Worker], pending: list[tuple[Any, ...]], timeout: float | None) -> Iterator[batch.Record]:
    """The next pending items to the idle workers; a worker that died meanwhile fails its item."""
    for w in workers:
        if w.item is None and pending:
            item = pending.pop(0)
            try:
                w.submit(work, (item,), timeout, item=item)
            except batch.WorkerLost as exc:
                yield _failed(item, exc)


def _outcome(w: Worker, ready: bool, now: float, timeout: float | None) -> batch.Record | None:
    """The record of a busy worker's job if it is over (done, failed, past its time, or its worker died)."""
    item = w.item
    if ready:
        try:
            kind, value = w.collect()
        except batch.WorkerLost as exc:
            batch.clean_stale(Path(item[1]).parent)  # its staging folder
            return _failed(item, exc)
        return value if kind == "ok" else batch.Record(input=item[0], out=item[1], status="failed", error=value)
    if now >= w.deadline:
        w.kill()
        batch.clean_stale(Path(item[1]).parent)  # the killed job's staging folder
        return _failed(item, batch.JobTimeout(f"the job ran past its time limit of {timeout:g} s and was killed"))
    if not w.alive():
        w.kill()
        batch.clean_stale(Path(item[1]).parent)
        return _failed(item, batch.WorkerLost("the worker process died (killed or out of memory)"))
    return None


@dataclass(frozen=True)
class DaskTLS:
    """TLS for a Dask scheduler given by ``--address tls://…``: the CA that signed the scheduler's
    certificate, and this client's certificate and key (PEM files) when the cluster wants them."""

    ca_file: Path
    cert: Path | None = None
    key: Path | None = None

    def check(self, executor: str, address: str | None) -> None:
        """Refuse combinations that would silently fall back to plain TCP or fail only after the fit."""
        if executor != "dask" or not address:
            raise UsageError(
                "--tls-ca-file, --tls-cert and --tls-key are for --executor dask with --address tls://HOST:PORT"
            )
        if not address.startswith("tls://"):
            raise UsageError(
                f"--address {address!r}: TLS options need a tls:// address (e.g. tls://{address.split('://')[-1]})"
            )
        if (self.cert is None) != (self.key is None):
            raise UsageError(
                "give --tls-cert and --tls-key together (this client's certificate and its private key, PEM)"
            )
        for flag, path in (("--tls-ca-file", self.ca_file), ("--tls-cert", self.cert), ("--tls-key", self.key)):
            if path is not None and not Path(path).is_file():
                raise UsageError(f"{flag} {path}: not a readable file (a PEM file is expected)")

    def security(self) -> Any:
        from distributed import security  # type: ignore[import-not-found, unused-ignore]

        untyped: Any = security  # distributed's calls carry no annotations
        return untyped.Security(
            tls_ca_file=str(self.ca_file),
            tls_client_cert=None if self.cert is None else str(self.cert),
            tls_client_key=None if self.key is None else str(self.key),
            require_encryption=True,
        )
