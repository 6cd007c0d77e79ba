"""Convert many demonstrations: ``emgpost batch DIR --out OUT``.

Every input under DIR (files with a registered reader's suffix, rosbag2
directories; ``<stem>.emg.csv`` / ``<stem>.mvc.csv`` companions go with their
pose file) becomes ``OUT/<relative dir>/<stem>/`` holding the job's outputs,
``manifest.json``, ``report.html`` and ``emgpost-batch.json`` (the input's
sha256, the config hash and the sha256 of every output). A job is staged in
a hidden sibling directory and renamed into place only when whole, so OUT
never holds a partial output set; re-running skips inputs whose output set
is complete and current (same input hash, same config).

Only regular files are read (``inputs.refusal``: FIFOs, devices, sockets and
symlinks leading out of DIR are refused unopened); each real path is taken
once; every input gets its own output folder; each job runs in a worker
process that dies with its parent and is killed past ``timeout`` seconds.

``convert`` is the one-job building block the watch service uses too.
"""

from __future__ import annotations

import contextlib
import dataclasses
import errno
import hashlib
import json
import os
import shutil
import signal
import stat
import sys
import tempfile
import time
import traceback
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from emgpost import atomic
from emgpost.run import config
from emgpost.run import inputs
from emgpost.run import manifest
from emgpost.run import pipeline
from emgpost.run import plugins
from emgpost.errors import EmgpostError, UsageError

BATCH_FILE = "emgpost-batch.json"
COMPANIONS = (".emg", ".mvc")  # <stem>.emg.csv, <stem>.mvc.csv travel with <stem>.csv
TEMP_SUFFIXES = (".part", ".tmp", ".partial", ".crdownload", ".swp", "~")
EXECUTORS = ("process", "dask", "ray")
DEFAULT_TIMEOUT = 600.0  # s a job may run before it is killed and recorded as a timeout
STARTUP_TIMEOUT = 120.0  # s a worker process may take to import emgpost and load the plugins (not part of a job's time)
TRANSIENT_ERRNOS = {errno.ENOSPC, errno.EDQUOT, errno.EFBIG, errno.ENOMEM, errno.EAGAIN, errno.EINTR, errno.EMFILE, errno.ENFILE, errno.EIO}


class Refused(EmgpostError):
    """An entry that is not a regular file (a FIFO, a device, a socket, a symlink leading out): never opened."""

    exit_code = 2


class JobTimeout(Exception):
    """A job ran past its time limit and was killed."""


class WorkerLost(Exception):
    """The worker process running a job died (killed, out of memory)."""


@dataclass(slots=True, kw_only=True)
class Record:
    """One input's outcome."""

    input: Path
    out: Path
    status: str = "pending"  # done | skipped | failed
    N: int | None = None
    worst_margin: float | None = None  # m (rad for a joint demonstration: see ``kind``)
    kind: str | None = None  # the demonstration's kind: cartesian | joint
    seconds: float = 0.0
    input_sha256: str | None = None
    error: dict[str, Any] | None = None  # type, message, plugin, exit_code
    extra: dict[str, Any] = field(default_factory=dict)

    def as_dict(self) -> dict[str, Any]:
        """JSON-ready form (status files, logs)."""
        return {"input": str(self.input), "out": str(self.out), "status": self.status, "N": self.N,
                "worst_margin": self.worst_margin, "kind": self.kind, "seconds": round(self.seconds, 3),
                "input_sha256": self.input_sha256,
                "error": self.error}


# ------------------------------------------------------------------ discovery


def ignored_name(name: str) -> bool:
    """Hidden, partial or temporary names are never inputs."""
    return name.startswith((".", "~", "#")) or name.lower().endswith(TEMP_SUFFIXES)


def is_companion(path: Path) -> bool:
    """``demo.emg.csv`` beside ``demo.csv``: a companion, not an input of its own."""
    stem = Path(path.stem)
    return stem.suffix in COMPANIONS and (path.parent / (stem.stem + path.suffix)).exists()


def companions_of(path: Path) -> list[Path]:
    """The companion files of ``path`` that exist."""
    if path.is_dir():
        return []
    return [c for c in companion_paths(path) if _lexists(c) and inputs.refusal(c) is None]


def companion_paths(path: Path) -> list[Path]:
    """Where the companions of ``path`` would be (whether or not they exist)."""
    return [path.with_name(f"{path.stem}{k}{path.suffix}") for k in COMPANIONS]


def _lexists(p: Path) -> bool:
    return os.path.lexists(p)


def group_refusal(path: Path, root: Path | None = None, *, follow_inside: bool = False) -> str | None:
    """Why ``path`` or one of its companions must not be opened (see ``inputs.refusal``), or None."""
    why = inputs.refusal(path, root, follow_inside=follow_inside)
    if why:
        return why
    if not os.path.isdir(path):
        for c in companion_paths(path):
            if _lexists(c):
                why = inputs.refusal(c, root, follow_inside=follow_inside)
                if why:
                    return f"companion {c.name} is {why}"
    return None


def content_sha(path: Path) -> str:
    """sha256 of an input with its companions (what decides whether outputs are current)."""
    own = inputs.sha256_of(path)
    extra = companions_of(path)
    if not extra:
        return own
    return hashlib.sha256((own + "".join(f"|{c.name}:{inputs.sha256_of(c)}" for c in extra)).encode()).hexdigest()


def input_kinds(host: plugins.Host) -> tuple[set[str], bool]:
    """Suffixes any registered reader takes, and whether one reads directories."""
    suffixes = {s.lower() for r in host.registry.readers.values() for s in r.capabilities.suffixes}
    dirs = any(r.capabilities.directories for r in host.registry.readers.values())
    return suffixes, dirs


def is_input(path: Path, suffixes: set[str], dirs: bool) -> bool:
    """A file with a reader's suffix (not a companion), or a rosbag2 directory."""
    if ignored_name(path.name):
        return False
    if path.is_dir():
        return dirs and (path / "metadata.yaml").is_file()
    return path.is_file() and path.suffix.lower() in suffixes and not is_companion(path)


def discover(root: Path, host: plugins.Host, *, exclude: Iterable[Path] = ()) -> list[Path]:
    """Every input under ``root``, sorted; rosbag2 directories are not descended into.

    Entries are looked at with ``lstat``: a symlink is followed only when it stays inside
    ``root`` (each real file and folder is taken once, so links and loops add nothing);
    a FIFO, device or socket with an input's suffix, or a symlink leading out of ``root``,
    is listed so that ``process`` refuses it (without opening it). Output folders (an
    ``emgpost-batch.json`` or an emgpost ``manifest.json`` in them, so ``run --out`` folders
    too) and everything under ``exclude`` are skipped, so ``batch DIR --out DIR`` does not
    read its own outputs back and an earlier ``samples.csv`` is never an input.
    """
    root = Path(root)
    if not root.is_dir():
        raise UsageError(f"{root}: not a directory; `emgpost batch` takes a folder of recordings (use `emgpost run` for one file)")
    suffixes, dirs = input_kinds(host)
    skip = {os.path.realpath(p) for p in exclude}
    skip.discard(os.path.realpath(root))  # --out DIR itself: its output folders are recognised by their record
    found: list[Path] = []
    seen_real: set[str] = set()
    visited: set[str] = {os.path.realpath(root)}

    def wanted(p: Path) -> bool:
        return p.suffix.lower() in suffixes and not is_companion(p)

    def walk(d: Path) -> None:
        try:
            entries = sorted(d.iterdir())
        except OSError:
            return
        for p in entries:
            if ignored_name(p.name):
                continue
            real = os.path.realpath(p)
            if real in skip or any(real.startswith(s.rstrip(os.sep) + os.sep) for s in skip):
                continue
            try:
                st = os.lstat(p)
            except OSError:
                continue
            link = stat_islnk(st.st_mode)
            if link and not inputs.within(p, root):
                if wanted(p) or os.path.isdir(p):
                    found.append(p)  # refused by process(), never followed
                continue
            try:
                target = os.stat(p) if link else st
            except OSError:  # dangling or looping link
                if wanted(p):
                    found.append(p)
                continue
            if stat_isdir(target.st_mode):
                if real in visited or (p / BATCH_FILE).exists() or manifest.written_by_emgpost(p):
                    continue  # a loop, a folder already walked, or an output set (of batch, watch or run)
                if dirs and (p / "metadata.yaml").is_file():
                    if real not in seen_real:
                        seen_real.add(real)
                        found.append(p)
                    continue
                visited.add(real)
                walk(p)
            elif stat_isreg(target.st_mode):
                if wanted(p) and real not in seen_real:
                    seen_real.add(real)
                    found.append(p)
            elif wanted(p):
                found.append(p)  # FIFO, device, socket: refused by process()

    walk(root)
    return found


stat_islnk, stat_isdir, stat_isreg = stat.S_ISLNK, stat.S_ISDIR, stat.S_ISREG


def plan_outputs(inputs_: list[Path], root: Path, out: Path) -> dict[Path, Path]:
    """One output folder per input, never shared: OUT/<relative dir>/<stem>.

    Stems that collide in one folder keep their suffix (``demo_csv``); a name still taken
    after that (``a.csv`` → ``a_csv`` beside ``a_csv.csv``) gets ``-2``, ``-3`` … in input order.
    """
    targets: dict[Path, Path] = {}
    first: dict[Path, Path] = {}
    seen: dict[Path, int] = {}
    for p in inputs_:
        rel = p.relative_to(root)
        key = out / rel.parent / (p.stem if not os.path.isdir(p) else p.name)
        first[p] = key
        seen[key] = seen.get(key, 0) + 1
    taken = {k for k, n in seen.items() if n == 1}
    for p in inputs_:
        if seen[first[p]] == 1:
            targets[p] = first[p]
    for p in inputs_:
        if p in targets:
            continue
        base = first[p].parent / p.name.replace(".", "_")
        cand, k = base, 1
        while cand in taken:
            k += 1
            cand = base.with_name(f"{base.name}-{k}")
        taken.add(cand)
        targets[p] = cand
    return {p: targets[p] for p in inputs_}


# ------------------------------------------------------------------ one job


def read_record(out_dir: Path) -> dict[str, Any] | None:
    """``emgpost-batch.json`` of an output set, or None."""
    try:
        return json.loads((out_dir / BATCH_FILE).read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None


def is_current(out_dir: Path, input_sha: str, cfg_hash: str) -> bool:
    """True when ``out_dir`` holds a complete output set of this input content under this config."""
    rec = read_record(out_dir)
    if not rec or rec.get("input_sha256") != input_sha or rec.get("config_sha256") != cfg_hash:
        return False
    for f in rec.get("files", []):
        p = out_dir / f["path"]
        try:
            if p.stat().st_size != f["bytes"] or manifest.sha256_of(p) != f["sha256"]:
                return False
        except OSError:
            return False
    return bool(rec.get("files"))


def blame(exc: BaseException, host: plugins.Host | None) -> str | None:
    """The plugin whose code raised ``exc`` (the deepest frame in a plugin module), if any."""
    if host is None:
        return None
    modules = {info.module.split(":")[0].split(".")[0]: name for name, info in host.registry.plugins.items()}
    found = None
    for frame, _ in traceback.walk_tb(exc.__traceback__):
        top = str(frame.f_globals.get("__name__", "")).split(".")[0]
        if top in modules:
            found = modules[top]
    return found


def error_info(exc: BaseException, host: plugins.Host | None) -> dict[str, Any]:
    """type, message, plugin and exit code of a failure, for summaries and ``*.error.json``."""
    return {"type": type(exc).__name__, "message": str(exc) or repr(exc), "plugin": blame(exc, host),
            "exit_code": getattr(exc, "exit_code", 1), "expected": isinstance(exc, EmgpostError), "transient": transient(exc)}


def transient(exc: BaseException) -> bool:
    """Failures that say nothing about the input (disk full, out of memory, a kill, a timeout): worth retrying."""
    seen: set[int] = set()
    e: BaseException | None = exc
    while e is not None and id(e) not in seen:  # a plugin may have wrapped the OSError
        seen.add(id(e))
        if isinstance(e, (MemoryError, JobTimeout, WorkerLost)):
            return True
        if isinstance(e, OSError) and e.errno in TRANSIENT_ERRNOS:
            return True
        e = e.__cause__ or e.__context__
    return False


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def clean_stale(out: Path) -> list[Path]:
    """Remove staging (``.*.job``) and swap (``.*.old``) directories left in ``out`` by dead processes."""
    removed = []
    if not out.is_dir():
        return removed
    for p in out.rglob(".*"):
        parts = p.name.split(".")
        ours = p.is_dir() and len(parts) >= 4 and parts[-1] in ("job", "old") and parts[-3].isdigit()
        if ours and not _pid_alive(int(parts[-3])):
            shutil.rmtree(p, ignore_errors=True)
            removed.append(p)
    return removed


def _swap_in(staged: Path, final: Path) -> None:
    """Rename ``staged`` to ``final``; an existing ``final`` is moved aside first, then removed."""
    old = None
    if final.exists():
        old = Path(tempfile.mkdtemp(prefix=f".{final.name}.{os.getpid()}.", suffix=".old", dir=final.parent))
        os.rmdir(old)
        os.rename(final, old)
    os.rename(staged, final)
    if old is not None:
        shutil.rmtree(old, ignore_errors=True)


def convert(
    input_path: Path,
    out: Path,
    cfg: config.JobConfig,
    host: plugins.Host,
    *,
    input_sha: str | None = None,
    progress: Callable[[str], None] | None = None,
    extra: dict[str, Any] | None = None,
) -> Record:
    """Run one job into a hidden staging sibling of ``out`` (+ report.html, emgpost-batch.json), then rename it to ``out``.

    Raises whatever the job raised; ``out`` is then untouched.
    """
    start = time.perf_counter()
    sha = input_sha or content_sha(input_path)
    out.parent.mkdir(parents=True, exist_ok=True)
    job_dir = Path(tempfile.mkdtemp(prefix=f".{out.name}.{os.getpid()}.", suffix=".job", dir=out.parent))
    try:
        staged = job_dir / "result"
        opts = cfg.options
        if cfg.report and "report" not in opts.exporters:  # report.html is the report exporter's, as in `run --report`
            opts = dataclasses.replace(opts, exporters=(*opts.exporters, "report"))
        result = pipeline.run(pipeline.Job(input=input_path, out=staged, options=opts), host,
                              progress=progress or (lambda _m: None))
        files = []
        for p in sorted(staged.rglob("*")):
            if p.is_file():
                files.append({"path": str(p.relative_to(staged)), "sha256": manifest.sha256_of(p), "bytes": p.stat().st_size})
        doc = {"input": str(input_path), "input_name": input_path.name, "input_sha256": sha, "config_sha256": cfg.digest(),
               "config_source": cfg.source, "emgpost_version": result.trajectory.info.get("emgpost_version"), "created_unix": time.time(),
               "N": result.search.N, "worst_margin": result.verification.worst_margin, "kind": result.input.kind,
               "files": files, **(extra or {})}
        atomic.write_text(staged / BATCH_FILE, json.dumps(doc, indent=1) + "\n")
        _swap_in(staged, out)
    finally:
        shutil.rmtree(job_dir, ignore_errors=True)
    return Record(input=input_path, out=out, status="done", N=doc["N"], worst_margin=doc["worst_margin"],
                  seconds=time.perf_counter() - start, input_sha256=sha, kind=doc["kind"])


def process(input_path: Path, out: Path, cfg: config.JobConfig, host: plugins.Host, *, force: bool = False,
            root: Path | None = None) -> Record:
    """``convert`` unless the output set is already current; failures become a ``failed`` record, never an exception.

    An input that is not a regular file (``group_refusal``; symlinks staying inside ``root`` are
    allowed) is refused without being opened.
    """
    start = time.perf_counter()
    sha = None
    try:
        why = group_refusal(input_path, root, follow_inside=True) if root is not None else group_refusal(input_path)
        if why:
            raise Refused(f"{input_path.name}: refused, {why}")
        sha = content_sha(input_path)
        if not force and is_current(out, sha, cfg.digest()):
            rec = read_record(out) or {}
            return Record(input=input_path, out=out, status="skipped", N=rec.get("N"), worst_margin=rec.get("worst_margin"),
                          kind=rec.get("kind"),
                          seconds=time.perf_counter() - start, input_sha256=sha)
        return convert(input_path, out, cfg, host, input_sha=sha)
    except Exception as exc:  # noqa: BLE001 - every failure is reported per input; the batch goes on
        return Record(input=input_path, out=out, status="failed", seconds=time.perf_counter() - start, input_sha256=sha,
                      error=error_info(exc, host))


# ------------------------------------------------------------------ executors

_WORKER_HOST: plugins.Host | None = None


def _worker_host() -> plugins.Host:
    global _WORKER_HOST
    if _WORKER_HOST is None:
        _WORKER_HOST = plugins.load()
    return _WORKER_HOST


def _work(args: tuple[Path, Path, config.JobConfig, bool] | tuple[Path, Path, config.JobConfig, bool, Path | None]) -> Record:
    input_path, out, cfg, force, *rest = args
    return process(input_path, out, cfg, _worker_host(), force=force, root=rest[0] if rest else None)


def convert_job(input_path: Path, out: Path, cfg: config.JobConfig, input_sha: str | None,
                extra: dict[str, Any] | None) -> Record:
    """``convert`` in a worker process (the watch service's jobs when they have a time limit)."""
    return convert(input_path, out, cfg, _worker_host(), input_sha=input_sha, extra=extra)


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
WARM_UP = ("emgpost.fit.search", "emgpost.fit.solve", "emgpost.fit.verify", "emgpost.fit.timelaw", "emgpost.fit.metrics", "emgpost.semg.chain", "emgpost.export.program",
           "scipy.signal", "scipy.interpolate", "scipy.spatial", "clarabel",
           # the report exporter's matplotlib (batch and watch write report.html by default)
           "matplotlib.figure", "matplotlib.backends.backend_agg", "matplotlib.backends.backend_svg", "emgpost_report.page")


def _warm_up() -> None:
    import importlib

    for name in WARM_UP:
        with contextlib.suppress(ImportError):
            importlib.import_module(name)


def _worker_main(rx: Any, tx: Any, parent: int) -> None:
    die_with_parent()
    if os.getppid() != parent:  # the parent died before the death signal was armed
        os._exit(0)
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the parent decides what a Ctrl-C means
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
        except BaseException as exc:  # noqa: BLE001 - reported to the parent, which decides
            reply = ("error", error_info(exc, _WORKER_HOST))
        try:
            tx.send(reply)
        except (OSError, ValueError):
            os._exit(0)


class Worker:
    """One worker process, reused job after job; a job past its time limit kills it (the next job starts a fresh one)."""

    def __init__(self) -> None:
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
        import multiprocessing

        ctx = multiprocessing.get_context("spawn")  # no fork of a process that has loaded solvers and threads
        # two one-way OS pipes, not a socketpair: the service opens no socket of any kind
        job_rx, job_tx = ctx.Pipe(duplex=False)
        reply_rx, reply_tx = ctx.Pipe(duplex=False)
        self.proc = ctx.Process(target=_worker_main, args=(job_rx, reply_tx, os.getpid()), daemon=True, name="emgpost-worker")
        self.proc.start()
        job_rx.close()
        reply_tx.close()
        self.conn, self.tx = reply_rx, job_tx
        self.ready = False

    def _ready(self) -> None:
        if self.ready:
            return
        if not self.conn.poll(STARTUP_TIMEOUT):
            self.kill()
            raise WorkerLost(f"the worker process did not start within {STARTUP_TIMEOUT:g} s")
        try:
            self.conn.recv()
        except (EOFError, OSError):
            self.kill()
            raise WorkerLost("the worker process died while starting") from None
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
            reply = self.conn.recv()
        except (EOFError, OSError):
            self.kill()
            raise WorkerLost("the worker process died (killed or out of memory)") from None
        self.deadline, self.item = float("inf"), None
        return reply

    def run(self, fn: Callable[..., Any], args: tuple[Any, ...], timeout: float | None) -> Any:
        """Run one job and return its result; raises ``JobTimeout``, ``WorkerLost`` or ``JobFailed``.

        Anything raised while waiting (a signal handler's exception) kills the worker first.
        """
        try:
            self.submit(fn, args, timeout)
            while True:
                left = self.deadline - time.monotonic()
                if left <= 0:
                    self.kill()
                    raise JobTimeout(f"the job ran past its time limit of {timeout:g} s and was killed")
                if self.conn.poll(min(left, 1.0)):
                    kind, value = self.collect()
                    if kind == "ok":
                        return value
                    raise JobFailed(value)
                if not self.alive():
                    self.kill()
                    raise WorkerLost("the worker process died (killed or out of memory)")
        except (JobTimeout, WorkerLost, JobFailed):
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
                c.close()
        self.conn = self.tx = None
        self.deadline, self.item, self.ready = float("inf"), None, False


class JobFailed(Exception):
    """A job raised in a worker process; ``info`` is its ``error_info``."""

    def __init__(self, info: dict[str, Any]) -> None:
        super().__init__(info.get("message"))
        self.info = info


def _run_workers(work: list[tuple[Any, ...]], jobs: int, timeout: float | None) -> Iterator[Record]:
    """``process`` every item in up to ``jobs`` worker processes, each job killed past ``timeout`` seconds."""
    from multiprocessing.connection import wait

    workers = [Worker() for _ in range(max(1, min(jobs, len(work))))]
    pending = list(work)
    try:
        for w in workers:  # all import at once
            w.start()
        while pending or any(w.item is not None for w in workers):
            for w in workers:
                if w.item is None and pending:
                    item = pending.pop(0)
                    try:
                        w.submit(_work, (item,), timeout, item=item)
                    except WorkerLost as exc:
                        yield Record(input=item[0], out=item[1], status="failed", error=error_info(exc, None))
            busy = [w for w in workers if w.item is not None]
            if not busy:
                continue
            left = min(w.deadline for w in busy) - time.monotonic()
            ready = wait([w.conn for w in busy], timeout=max(0.0, min(left, 1.0)))
            now = time.monotonic()
            for w in busy:
                item = w.item
                if w.conn in ready:
                    try:
                        kind, value = w.collect()
                    except WorkerLost as exc:
                        clean_stale(Path(item[1]).parent)  # its staging folder
                        yield Record(input=item[0], out=item[1], status="failed", error=error_info(exc, None))
                        continue
                    yield value if kind == "ok" else Record(input=item[0], out=item[1], status="failed", error=value)
                elif now >= w.deadline:
                    w.kill()
                    clean_stale(Path(item[1]).parent)  # the killed job's staging folder
                    late = JobTimeout(f"the job ran past its time limit of {timeout:g} s and was killed")
                    yield Record(input=item[0], out=item[1], status="failed", error=error_info(late, None))
                elif not w.alive():
                    w.kill()
                    clean_stale(Path(item[1]).parent)
                    yield Record(input=item[0], out=item[1], status="failed",
                                 error=error_info(WorkerLost("the worker process died (killed or out of memory)"), None))
    finally:
        for w in workers:
            w.kill()


def run_all(
    targets: dict[Path, Path],
    cfg: config.JobConfig,
    host: plugins.Host,
    *,
    jobs: int = 1,
    executor: str = "process",
    address: str | None = None,
    force: bool = False,
    timeout: float | None = DEFAULT_TIMEOUT,
    root: Path | None = None,
    tls: DaskTLS | None = None,
) -> Iterator[Record]:
    """Process every (input, out) pair; yields records as jobs finish.

    Paths are made absolute before they are handed to a worker (a Dask or Ray worker does not
    share this process's working directory); records come back with the paths as given.
    With the process executor each job runs in a worker process that dies with this one and
    is killed past ``timeout`` seconds (None: no limit, and ``jobs=1`` runs in this process).
    Two inputs are never given the same output folder. ``tls`` secures the connection to a
    ``tls://`` Dask scheduler; a cluster runs whatever it is sent, so it must be trusted either way.
    """
    if executor not in EXECUTORS:
        raise UsageError(f"unknown executor {executor!r}; valid choices: {', '.join(EXECUTORS)}")
    outs = [os.path.abspath(o) for o in targets.values()]
    if len(set(outs)) != len(outs):
        raise UsageError("two inputs were planned into the same output folder (use batch.plan_outputs)")
    back = {Path(os.path.abspath(i)): (i, o) for i, o in targets.items()}
    top = Path(os.path.abspath(root)) if root is not None else None

    def own(i: Path) -> config.JobConfig:  # the input's [[inputs]] section of the job file, if one matches
        rel = os.path.relpath(os.path.abspath(i), top) if top is not None else Path(i).name
        return cfg.for_input(rel, host=host)

    work = [(Path(os.path.abspath(i)), Path(os.path.abspath(o)), own(i), force, top) for i, o in targets.items()]

    def restore(rec: Record) -> Record:
        orig = back.get(Path(rec.input))
        if orig is not None:
            rec.input, rec.out = orig
        if rec.status == "done":  # count only what was really written
            doc = read_record(Path(os.path.abspath(rec.out)))
            if not doc or doc.get("input_sha256") != rec.input_sha256:
                rec.status, rec.error = "failed", {"type": "OutputMissing", "message": f"{rec.out}: the output set was not written",
                                                   "plugin": None, "exit_code": 1, "expected": False, "transient": True}
        return rec

    if tls is not None:
        tls.check(executor, address)
    if executor == "dask":
        yield from map(restore, _run_dask(work, jobs, address, tls))
        return
    if executor == "ray":
        yield from map(restore, _run_ray(work, jobs, address))
        return
    if jobs < 1:
        raise UsageError(f"-j/--jobs must be at least 1, got {jobs}")
    if timeout is not None and not timeout > 0:
        raise UsageError(f"--timeout must be > 0 seconds, got {timeout}")
    if timeout is None and (jobs == 1 or len(work) <= 1):
        for i, o, c, f, r in work:
            yield restore(process(i, o, c, host, force=f, root=r))
        return
    yield from map(restore, _run_workers(work, jobs, timeout))


def _missing(executor: str, package: str, extra: str) -> UsageError:
    return UsageError(f"--executor {executor} needs the {package!r} package, which is not installed; "
                      f"install it (pip install {extra}) or use --executor process")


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
            raise UsageError("--tls-ca-file, --tls-cert and --tls-key are for --executor dask with --address tls://HOST:PORT")
        if not address.startswith("tls://"):
            raise UsageError(f"--address {address!r}: TLS options need a tls:// address (e.g. tls://{address.split('://')[-1]})")
        if (self.cert is None) != (self.key is None):
            raise UsageError("give --tls-cert and --tls-key together (this client's certificate and its private key, PEM)")
        for flag, path in (("--tls-ca-file", self.ca_file), ("--tls-cert", self.cert), ("--tls-key", self.key)):
            if path is not None and not Path(path).is_file():
                raise UsageError(f"{flag} {path}: not a readable file (a PEM file is expected)")

    def security(self) -> Any:
        from distributed.security import Security  # type: ignore[import-not-found]

        return Security(tls_ca_file=str(self.ca_file), tls_client_cert=None if self.cert is None else str(self.cert),
                        tls_client_key=None if self.key is None else str(self.key), require_encryption=True)


def _run_dask(work: list[tuple[Any, ...]], jobs: int, address: str | None, tls: DaskTLS | None = None) -> Iterator[Record]:
    try:
        import dask  # type: ignore[import-not-found]
        from dask.distributed import Client, LocalCluster, as_completed  # type: ignore[import-not-found]
    except ImportError:
        raise _missing("dask", "distributed", "'dask[distributed]'") from None
    dask.config.set({"distributed.logging.distributed": "warning"})  # its INFO lines would bury the summary
    cluster = None
    if address:
        if address.startswith("tls://") and tls is None:
            raise UsageError(f"--address {address}: a tls:// scheduler needs --tls-ca-file (and --tls-cert/--tls-key if it "
                             "asks for a client certificate)")
        try:
            # Dask's own connect timeout (distributed.comm.timeouts.connect, 30 s unless configured)
            client = Client(address, security=tls.security() if tls else None,
                            timeout=dask.config.get("distributed.comm.timeouts.connect"))
        except (OSError, TimeoutError) as exc:
            hint = "check --tls-ca-file/--tls-cert/--tls-key" if tls else "check that the scheduler runs and is reachable"
            raise UsageError(f"--address {address}: could not connect to the Dask scheduler ({exc}); {hint}") from None
    else:  # a throwaway local cluster on loopback only
        cluster = LocalCluster(n_workers=max(1, jobs), threads_per_worker=1, processes=True, host="127.0.0.1", dashboard_address=None)
        client = Client(cluster)
    try:
        for fut in as_completed(client.map(_work, work, pure=False)):
            yield fut.result()
    finally:
        client.close()
        if cluster is not None:
            cluster.close()


def _run_ray(work: list[tuple[Any, ...]], jobs: int, address: str | None) -> Iterator[Record]:
    try:
        import ray  # type: ignore[import-not-found]
    except ImportError:
        raise _missing("ray", "ray", "ray") from None
    started = not ray.is_initialized()
    if started:
        ray.init(address=address, num_cpus=None if address else max(1, jobs), include_dashboard=False)
    try:
        remote = ray.remote(_work)
        pending = [remote.remote(w) for w in work]
        while pending:
            ready, pending = ray.wait(pending, num_returns=1)
            yield ray.get(ready[0])
    finally:
        if started:
            ray.shutdown()


# ------------------------------------------------------------------ summary


def summary_rows(records: list[Record], root: Path) -> list[tuple[str, ...]]:
    """The summary table: input, status, N, worst margin (mm, or mrad for joint demonstrations), time [s]."""
    rows = [("input", "status", "N", "worst margin", "time")]
    for r in sorted(records, key=lambda r: str(r.input)):
        try:
            name = str(r.input.relative_to(root))
        except ValueError:
            name = str(r.input)
        rows.append((name, r.status, "-" if r.N is None else str(r.N),
                     manifest.margin_text(r.worst_margin, r.kind), f"{r.seconds:.2f} s"))
    return rows


def format_table(rows: list[tuple[str, ...]]) -> str:
    """Columns padded to their widest cell."""
    widths = [max(len(r[i]) for r in rows) for i in range(len(rows[0]))]
    return "\n".join("  ".join(c.ljust(w) for c, w in zip(r, widths, strict=True)).rstrip() for r in rows)
