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

``convert`` and ``process`` are the one-job building blocks that the worker
processes (``emgpost.app.executors``), the Dask / Ray clusters
(``emgpost.app.cluster``) and the watch service run; ``emgpost.app.dispatch.run_all`` hands a batch's jobs to them.
"""

from __future__ import annotations

import dataclasses
import errno
import hashlib
import json
import os
import shutil
import stat
import tempfile
import time
import traceback
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from emgpost import atomic
from emgpost.companions import could_exist
from emgpost.errors import EmgpostError, UsageError
from emgpost.export import escape
from emgpost.job import Job
from emgpost.jobs import config, inputs, manifest, pipeline, plugins

BATCH_FILE = "emgpost-batch.json"
COMPANIONS = (".emg", ".mvc")  # <stem>.emg.csv, <stem>.mvc.csv travel with <stem>.csv
TEMP_SUFFIXES = (".part", ".tmp", ".partial", ".crdownload", ".swp", "~")
EXECUTORS = ("process", "dask", "ray")
DEFAULT_TIMEOUT = 600.0  # s a job may run before it is killed and recorded as a timeout
STARTUP_TIMEOUT = 120.0  # s a worker process may take to import emgpost and load the plugins (not part of a job's time)
TRANSIENT_ERRNOS = {
    errno.ENOSPC,
    errno.EDQUOT,
    errno.EFBIG,
    errno.ENOMEM,
    errno.EAGAIN,
    errno.EINTR,
    errno.EMFILE,
    errno.ENFILE,
    errno.EIO,
}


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
        return {
            "input": str(self.input),
            "out": str(self.out),
            "status": self.status,
            "N": self.N,
            "worst_margin": self.worst_margin,
            "kind": self.kind,
            "seconds": round(self.seconds, 3),
            "input_sha256": self.input_sha256,
            "error": self.error,
        }


# ------------------------------------------------------------------ discovery


def ignored_name(name: str) -> bool:
    """Hidden, partial or temporary names are never inputs."""
    return name.startswith((".", "~", "#")) or name.lower().endswith(TEMP_SUFFIXES)


def is_companion(path: Path) -> bool:
    """``demo.emg.csv`` beside ``demo.csv``: a companion, not an input of its own."""
    stem = Path(path.stem)
    main = path.parent / (stem.stem + path.suffix)
    return stem.suffix in COMPANIONS and could_exist(main) and main.exists()


def companions_of(path: Path) -> list[Path]:
    """The companion files of ``path`` that exist."""
    if path.is_dir():
        return []
    return [c for c in companion_paths(path) if could_exist(c) and _lexists(c) and inputs.refusal(c) is None]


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
        raise UsageError(
            f"{root}: not a directory; `emgpost batch` takes a folder of recordings (use `emgpost run` for one file)"
        )
    suffixes, dirs = input_kinds(host)
    skip = {os.path.realpath(p) for p in exclude}
    skip.discard(os.path.realpath(root))  # --out DIR itself: its output folders are recognised by their record
    walk = _Walk(root, suffixes, dirs, skip)
    walk.folder(root)
    return walk.found


class _Walk:
    """One walk of ``discover``: what it found, in order, and the real paths it has taken or entered."""

    def __init__(self, root: Path, suffixes: set[str], dirs: bool, skip: set[str]) -> None:
        self.root, self.suffixes, self.dirs, self.skip = root, suffixes, dirs, skip
        self.found: list[Path] = []
        self.seen_real: set[str] = set()
        self.visited: set[str] = {os.path.realpath(root)}

    def wanted(self, p: Path) -> bool:
        return p.suffix.lower() in self.suffixes and not is_companion(p)

    def skipped(self, real: str) -> bool:
        return real in self.skip or any(real.startswith(s.rstrip(os.sep) + os.sep) for s in self.skip)

    def take(self, p: Path, real: str) -> None:
        if real not in self.seen_real:
            self.seen_real.add(real)
            self.found.append(p)

    def folder(self, d: Path) -> None:
        try:
            entries = sorted(d.iterdir())
        except OSError:
            return
        for p in entries:
            if not ignored_name(p.name):
                self.entry(p)

    def entry(self, p: Path) -> None:
        real = os.path.realpath(p)
        if self.skipped(real):
            return
        try:
            st = os.lstat(p)
        except OSError:
            return
        link = stat_islnk(st.st_mode)
        if link and not inputs.within(p, self.root):
            if self.wanted(p) or os.path.isdir(p):
                self.found.append(p)  # refused by process(), never followed
            return
        try:
            target = os.stat(p) if link else st
        except OSError:  # dangling or looping link
            if self.wanted(p):
                self.found.append(p)
            return
        if stat_isdir(target.st_mode):
            self.subfolder(p, real)
        elif stat_isreg(target.st_mode):
            if self.wanted(p):
                self.take(p, real)
        elif self.wanted(p):
            self.found.append(p)  # FIFO, device, socket: refused by process()

    def subfolder(self, p: Path, real: str) -> None:
        if real in self.visited or (p / BATCH_FILE).exists() or manifest.written_by_emgpost(p):
            return  # a loop, a folder already walked, or an output set (of batch, watch or run)
        if self.dirs and (p / "metadata.yaml").is_file():
            self.take(p, real)  # a rosbag2 folder: one input, not descended into
            return
        self.visited.add(real)
        self.folder(p)


stat_islnk, stat_isdir, stat_isreg = stat.S_ISLNK, stat.S_ISDIR, stat.S_ISREG


# ------------------------------------------------------------------ one job


def read_record(out_dir: Path) -> dict[str, Any] | None:
    """``emgpost-batch.json`` of an output set, or None."""
    try:
        doc: dict[str, Any] = json.loads((out_dir / BATCH_FILE).read_text(encoding="utf-8"))
        return doc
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
    return {
        "type": type(exc).__name__,
        "message": escape.cut(escape.cut_runs(str(exc) or repr(exc))),
        "plugin": blame(exc, host),
        "exit_code": getattr(exc, "exit_code", 1),
        "expected": isinstance(exc, EmgpostError),
        "transient": transient(exc),
    }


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


def pid_alive(pid: int) -> bool:
    """Whether process ``pid`` runs on this machine (a zombie does not)."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    try:  # a zombie answers kill(0) but will never finish its job: a killed worker whose new parent does not reap
        with open(f"/proc/{pid}/stat", "rb") as fh:
            return fh.read().rpartition(b")")[2].split()[0] != b"Z"
    except (OSError, IndexError):
        return True


def clean_stale(out: Path) -> list[Path]:
    """Remove staging (``.*.job``) and swap (``.*.old``) directories left in ``out`` by dead processes."""
    removed: list[Path] = []
    if not out.is_dir():
        return removed
    for p in out.rglob(".*"):
        parts = p.name.split(".")
        ours = p.is_dir() and len(parts) >= 4 and parts[-1] in ("job", "old") and parts[-3].isdigit()
        if ours and not pid_alive(int(parts[-3])):
            shutil.rmtree(p, ignore_errors=True)
            removed.append(p)
    return removed


def _swap_in(staged: Path, final: Path) -> None:
    """Rename ``staged`` to ``final``; an existing ``final`` is moved aside first, then removed."""
    old = None
    if final.exists():
        old = Path(
            tempfile.mkdtemp(
                prefix=atomic.temp_prefix(final.name, ".old", str(os.getpid())), suffix=".old", dir=final.parent
            )
        )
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
    # A staging folder of batch's own over the pipeline's: emgpost-batch.json (what marks an output set current) goes
    # into the same rename as the outputs, and the folder exists for the whole job with the worker's pid in its name,
    # so the staging of a killed worker is found and removed (the pipeline's is made after the fit and names no owner).
    job_dir = Path(
        tempfile.mkdtemp(prefix=atomic.temp_prefix(out.name, ".job", str(os.getpid())), suffix=".job", dir=out.parent)
    )
    try:
        staged = job_dir / "result"
        opts = cfg.options
        if opts.report is not False and "report" not in opts.exporters:  # unset: yes in batch and watch
            opts = dataclasses.replace(opts, exporters=(*opts.exporters, "report"))
        result = pipeline.run(
            Job(input=input_path, out=staged, options=opts), host, progress=progress or (lambda _m: None)
        )
        files = []
        for p in sorted(staged.rglob("*")):
            if p.is_file():
                files.append(
                    {"path": str(p.relative_to(staged)), "sha256": manifest.sha256_of(p), "bytes": p.stat().st_size}
                )
        doc = {
            "input": str(input_path),
            "input_name": input_path.name,
            "input_sha256": sha,
            "config_sha256": cfg.digest(),
            "config_source": cfg.source,
            "emgpost_version": result.trajectory.info.get("emgpost_version"),
            "created_unix": time.time(),
            "N": result.search.N,
            "worst_margin": result.verification.worst_margin,
            "kind": result.input.kind,
            "files": files,
            **(extra or {}),
        }
        atomic.write_text(staged / BATCH_FILE, json.dumps(doc, indent=1) + "\n")
        _swap_in(staged, out)
    finally:
        shutil.rmtree(job_dir, ignore_errors=True)
    return Record(
        input=input_path,
        out=out,
        status="done",
        N=doc["N"],
        worst_margin=doc["worst_margin"],
        seconds=time.perf_counter() - start,
        input_sha256=sha,
        kind=doc["kind"],
    )


def process(
    input_path: Path,
    out: Path,
    cfg: config.JobConfig,
    host: plugins.Host,
    *,
    force: bool = False,
    root: Path | None = None,
) -> Record:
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
            return Record(
                input=input_path,
                out=out,
                status="skipped",
                N=rec.get("N"),
                worst_margin=rec.get("worst_margin"),
                kind=rec.get("kind"),
                seconds=time.perf_counter() - start,
                input_sha256=sha,
            )
        return convert(input_path, out, cfg, host, input_sha=sha)
    except Exception as exc:  # every failure is reported per input; the batch goes on
        return Record(
            input=input_path,
            out=out,
            status="failed",
            seconds=time.perf_counter() - start,
            input_sha256=sha,
            error=error_info(exc, host),
        )


# ------------------------------------------------------------------ summary


def summary_rows(records: list[Record], root: Path) -> list[tuple[str, ...]]:
    """The summary table: input, status, N, worst margin (mm, or mrad for joint demonstrations), time [s]."""
    rows: list[tuple[str, ...]] = [("input", "status", "N", "worst margin", "time")]
    for r in sorted(records, key=lambda r: str(r.input)):
        try:
            name = str(r.input.relative_to(root))
        except ValueError:
            name = str(r.input)
        rows.append(
            (
                name,
                r.status,
                "-" if r.N is None else str(r.N),
                manifest.margin_text(r.worst_margin, r.kind),
                f"{r.seconds:.2f} s",
            )
        )
    return rows


def format_table(rows: list[tuple[str, ...]]) -> str:
    """Columns padded to their widest cell."""
    widths = [max(len(r[i]) for r in rows) for i in range(len(rows[0]))]
    return "\n".join("  ".join(c.ljust(w) for c, w in zip(r, widths, strict=True)).rstrip() for r in rows)
