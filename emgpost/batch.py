"""Convert many demonstrations: ``emgpost batch DIR --out OUT``.

Every input under DIR (files with a registered reader's suffix, rosbag2
directories; ``<stem>.emg.csv`` / ``<stem>.mvc.csv`` companions go with their
pose file) becomes ``OUT/<relative dir>/<stem>/`` holding the job's outputs,
``manifest.json``, ``report.html`` and ``emgpost-batch.json`` (the input's
sha256, the config hash and the sha256 of every output). A job is staged in
a hidden sibling directory and renamed into place only when whole, so OUT
never holds a partial output set; re-running skips inputs whose output set
is complete and current (same input hash, same config).

``convert`` is the one-job building block the watch service uses too.
"""

from __future__ import annotations

import concurrent.futures as cf
import hashlib
import json
import os
import shutil
import tempfile
import time
import traceback
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from emgpost import atomic, config, manifest, pipeline, plugins
from emgpost.errors import EmgpostError, UsageError

BATCH_FILE = "emgpost-batch.json"
COMPANIONS = (".emg", ".mvc")  # <stem>.emg.csv, <stem>.mvc.csv travel with <stem>.csv
TEMP_SUFFIXES = (".part", ".tmp", ".partial", ".crdownload", ".swp", "~")
EXECUTORS = ("process", "dask", "ray")


@dataclass(slots=True, kw_only=True)
class Record:
    """One input's outcome."""

    input: Path
    out: Path
    status: str = "pending"  # done | skipped | failed
    N: int | None = None
    worst_margin: float | None = None  # m
    seconds: float = 0.0
    input_sha256: str | None = None
    error: dict[str, Any] | None = None  # type, message, plugin, exit_code
    extra: dict[str, Any] = field(default_factory=dict)

    def as_dict(self) -> dict[str, Any]:
        """JSON-ready form (status files, logs)."""
        return {"input": str(self.input), "out": str(self.out), "status": self.status, "N": self.N,
                "worst_margin": self.worst_margin, "seconds": round(self.seconds, 3), "input_sha256": self.input_sha256,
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
    return [c for c in (path.with_name(f"{path.stem}{k}{path.suffix}") for k in COMPANIONS) if c.is_file()]


def content_sha(path: Path) -> str:
    """sha256 of an input with its companions (what decides whether outputs are current)."""
    own = manifest.sha256_of(path)
    extra = companions_of(path)
    if not extra:
        return own
    return hashlib.sha256((own + "".join(f"|{c.name}:{manifest.sha256_of(c)}" for c in extra)).encode()).hexdigest()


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
    """Every input under ``root``, sorted; rosbag2 directories are not descended into."""
    root = Path(root)
    if not root.is_dir():
        raise UsageError(f"{root}: not a directory; `emgpost batch` takes a folder of recordings (use `emgpost run` for one file)")
    suffixes, dirs = input_kinds(host)
    skip = {Path(p).resolve() for p in exclude}
    found: list[Path] = []

    def walk(d: Path) -> None:
        for p in sorted(d.iterdir()):
            if ignored_name(p.name) or p.resolve() in skip:
                continue
            if is_input(p, suffixes, dirs):
                found.append(p)
            elif p.is_dir():
                walk(p)

    walk(root)
    return found


def plan_outputs(inputs: list[Path], root: Path, out: Path) -> dict[Path, Path]:
    """OUT/<relative dir>/<stem>; stems that collide in one folder keep their suffix (``demo_csv``)."""
    targets: dict[Path, Path] = {}
    seen: dict[Path, int] = {}
    for p in inputs:
        rel = p.relative_to(root)
        key = out / rel.parent / (p.stem if p.is_file() else p.name)
        seen[key] = seen.get(key, 0) + 1
    for p in inputs:
        rel = p.relative_to(root)
        key = out / rel.parent / (p.stem if p.is_file() else p.name)
        targets[p] = key if seen[key] == 1 else out / rel.parent / p.name.replace(".", "_")
    return targets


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
            "exit_code": getattr(exc, "exit_code", 1), "expected": isinstance(exc, EmgpostError)}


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
        result = pipeline.run(pipeline.Job(input=input_path, out=staged, options=cfg.options), host,
                              progress=progress or (lambda _m: None))
        if cfg.report:
            from emgpost import report  # the plotting code is only needed when reports are on

            report.write_report(result, staged / "report.html", host=host)
        files = []
        for p in sorted(staged.rglob("*")):
            if p.is_file():
                files.append({"path": str(p.relative_to(staged)), "sha256": manifest.sha256_of(p), "bytes": p.stat().st_size})
        m = result.manifest
        doc = {"input": str(input_path), "input_name": input_path.name, "input_sha256": sha, "config_sha256": cfg.digest(),
               "config_source": cfg.source, "emgpost_version": m.get("emgpost_version"), "created_unix": time.time(),
               "N": m["search"]["N"], "worst_margin": m["verification"]["worst_margin"], "files": files, **(extra or {})}
        atomic.write_text(staged / BATCH_FILE, json.dumps(doc, indent=1) + "\n")
        _swap_in(staged, out)
    finally:
        shutil.rmtree(job_dir, ignore_errors=True)
    return Record(input=input_path, out=out, status="done", N=doc["N"], worst_margin=doc["worst_margin"],
                  seconds=time.perf_counter() - start, input_sha256=sha)


def process(input_path: Path, out: Path, cfg: config.JobConfig, host: plugins.Host, *, force: bool = False) -> Record:
    """``convert`` unless the output set is already current; failures become a ``failed`` record, never an exception."""
    start = time.perf_counter()
    sha = None
    try:
        sha = content_sha(input_path)
        if not force and is_current(out, sha, cfg.digest()):
            rec = read_record(out) or {}
            return Record(input=input_path, out=out, status="skipped", N=rec.get("N"), worst_margin=rec.get("worst_margin"),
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


def _work(args: tuple[Path, Path, config.JobConfig, bool]) -> Record:
    input_path, out, cfg, force = args
    return process(input_path, out, cfg, _worker_host(), force=force)


def run_all(
    targets: dict[Path, Path],
    cfg: config.JobConfig,
    host: plugins.Host,
    *,
    jobs: int = 1,
    executor: str = "process",
    address: str | None = None,
    force: bool = False,
) -> Iterator[Record]:
    """Process every (input, out) pair; yields records as jobs finish."""
    work = [(i, o, cfg, force) for i, o in targets.items()]
    if executor not in EXECUTORS:
        raise UsageError(f"unknown executor {executor!r}; valid choices: {', '.join(EXECUTORS)}")
    if executor == "dask":
        yield from _run_dask(work, jobs, address)
        return
    if executor == "ray":
        yield from _run_ray(work, jobs, address)
        return
    if jobs < 1:
        raise UsageError(f"-j/--jobs must be at least 1, got {jobs}")
    if jobs == 1 or len(work) <= 1:
        for i, o, c, f in work:
            yield process(i, o, c, host, force=f)
        return
    import multiprocessing

    ctx = multiprocessing.get_context("spawn")  # no fork of a process that has loaded solvers and threads
    with cf.ProcessPoolExecutor(max_workers=min(jobs, len(work)), mp_context=ctx) as pool:
        futures = {pool.submit(_work, w): w for w in work}
        for fut in cf.as_completed(futures):
            i, o, _, _ = futures[fut]
            try:
                yield fut.result()
            except Exception as exc:  # noqa: BLE001 - a worker died (killed, out of memory)
                yield Record(input=i, out=o, status="failed", error=error_info(exc, None))


def _missing(executor: str, package: str, extra: str) -> UsageError:
    return UsageError(f"--executor {executor} needs the {package!r} package, which is not installed; "
                      f"install it (pip install {extra}) or use --executor process")


def _run_dask(work: list[tuple[Path, Path, config.JobConfig, bool]], jobs: int, address: str | None) -> Iterator[Record]:
    try:
        import dask  # type: ignore[import-not-found]
        from dask.distributed import Client, LocalCluster, as_completed  # type: ignore[import-not-found]
    except ImportError:
        raise _missing("dask", "distributed", "'dask[distributed]'") from None
    dask.config.set({"distributed.logging.distributed": "warning"})  # its INFO lines would bury the summary
    cluster = None
    if address:
        client = Client(address)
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


def _run_ray(work: list[tuple[Path, Path, config.JobConfig, bool]], jobs: int, address: str | None) -> Iterator[Record]:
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
    """The summary table: input, status, N, worst margin [mm], time [s]."""
    rows = [("input", "status", "N", "worst margin", "time")]
    for r in sorted(records, key=lambda r: str(r.input)):
        try:
            name = str(r.input.relative_to(root))
        except ValueError:
            name = str(r.input)
        rows.append((name, r.status, "-" if r.N is None else str(r.N),
                     "-" if r.worst_margin is None else f"{r.worst_margin * 1e3:.4f} mm", f"{r.seconds:.2f} s"))
    return rows


def format_table(rows: list[tuple[str, ...]]) -> str:
    """Columns padded to their widest cell."""
    widths = [max(len(r[i]) for r in rows) for i in range(len(rows[0]))]
    return "\n".join("  ".join(c.ljust(w) for c, w in zip(r, widths, strict=True)).rstrip() for r in rows)
