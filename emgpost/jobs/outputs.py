"""A job's outputs: every exporter into a staging folder next to ``--out``, then the manifest, then the
folder moved in whole.

Nothing reaches ``--out`` until verification passed and every exporter finished, the manifest last;
a failed job leaves nothing behind, and an earlier job's output there is replaced in one step where
the system allows it (``renameat2`` with ``RENAME_EXCHANGE``).
"""

from __future__ import annotations

import dataclasses
import functools
import json
import os
import shutil
import time
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

from emgpost import atomic
from emgpost.errors import UsageError
from emgpost.export.progress import PROGRESS
from emgpost.job import CERTIFICATE_SUFFIX, Job
from emgpost.jobs import manifest
from emgpost.jobs.plugins import Host
from emgpost.trajectory import JobRecord, Trajectory


def update(say: Callable[[str], None], fraction: float | None, text: str | None = None) -> None:
    """Tell the progress (emgpost.jobs.progress.Line, emgpost.app.live.Display) how far the current stage is; plain
    callbacks take no fractions."""
    line_update = getattr(say, "update", None)
    if line_update is not None:
        line_update(fraction, text)


def check_out(job: Job) -> None:
    """--out is new, empty, or emgpost's own earlier output (replaced whole); anything else needs ``force``."""
    out = job.out
    if out.is_symlink() or (out.exists() and not out.is_dir()):
        raise UsageError(f"output {out} exists and is not a directory; choose another --out")
    if not out.exists():
        return
    src, dst = job.input.resolve(), out.resolve()
    if src == dst or dst in src.parents:
        raise UsageError(
            f"the input {job.input} is inside the output folder {out}, which a job replaces whole; choose another --out"
        )
    try:
        entries = next(iter(out.iterdir()), None)
    except OSError as exc:
        raise UsageError(f"cannot read the output folder {out}: {exc.strerror or exc}; choose another --out") from None
    if entries is not None and not job.force and not manifest.written_by_emgpost(out):
        raise UsageError(
            f"output folder {out} is not empty and holds no emgpost manifest.json, so emgpost did not write it; a job "
            "replaces its --out folder whole: choose another --out, or pass --force to replace it"
        )


def _exchange(a: Path, b: Path) -> bool:
    """Swap two directories in one step (Linux renameat2 RENAME_EXCHANGE); False where that is not available."""
    try:
        import ctypes

        libc = ctypes.CDLL(None, use_errno=True)
        fn = libc.renameat2
    except (OSError, AttributeError):
        return False
    AT_FDCWD, RENAME_EXCHANGE = -100, 2
    fn.argtypes = [ctypes.c_int, ctypes.c_char_p, ctypes.c_int, ctypes.c_char_p, ctypes.c_uint]
    return bool(fn(AT_FDCWD, os.fsencode(a), AT_FDCWD, os.fsencode(b), RENAME_EXCHANGE) == 0)


def _install(staging: Path, out: Path) -> None:
    """Put the finished staging folder at ``out``: nothing of an earlier job there remains."""
    if not out.exists():
        os.rename(staging, out)
        return
    if _exchange(staging, out):  # staging now holds the earlier output; the caller removes it
        return
    tail = f"{time.monotonic_ns()}.old"
    old = out.with_name(atomic.temp_prefix(out.name, tail, str(os.getpid())) + tail)
    os.rename(out, old)
    try:
        os.rename(staging, out)
    except OSError:
        os.rename(old, out)
        raise
    shutil.rmtree(old, ignore_errors=True)


Certificates = dict[str, Mapping[str, Any]]


def write(
    job: Job,
    host: Host,
    traj: Trajectory,
    doc: dict[str, Any],
    say: Callable[[str], None],
    record: Callable[[Certificates], JobRecord] | None = None,
) -> tuple[Path, ...]:
    """Run every exporter of ``job`` into staging, write the finished ``doc`` as manifest.json, move it all to --out.

    ``record(certificates)`` makes the job record for exporters that read the job (they run last, so they see
    every program certificate). Returns the final paths, manifest.json last.
    """
    out = job.out
    check_out(job)
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
        staging = Path(
            atomic.mkdtemp(prefix=atomic.temp_prefix(out.name, ".staging"), suffix=".staging", dir=out.parent)
        )
    except OSError as exc:
        raise UsageError(
            f"cannot write the output directory {out}: {exc.strerror or exc}; choose another --out"
        ) from None
    t_export = time.perf_counter()
    certificates: Certificates = {}
    try:
        with atomic.synced_together():  # the files flushed to disk side by side, all there before the folder moves
            written: list[Path] = []
            reads_job = {
                n: bool(getattr(host.registry.get("exporter", n).capabilities, "reads_job", False))
                for n in job.options.exporters
            }
            for name in sorted(job.options.exporters, key=lambda n: reads_job[n]):
                exporter = host.registry.get("exporter", name)
                opts = {**job.options.export_options.get("*", {}), **job.options.export_options.get(name, {})}
                update(say, None, f"exporting {name}")
                token = PROGRESS.set(functools.partial(_export_said, say, f"{name}: "))
                try:
                    seen = (
                        dataclasses.replace(traj, job=record(dict(certificates)))
                        if reads_job[name] and record is not None
                        else traj
                    )
                    paths = exporter.export(seen, staging, opts)
                finally:
                    PROGRESS.reset(token)
                written.extend(Path(p) for p in paths)
                for p in paths:
                    if Path(p).name.endswith(CERTIFICATE_SUFFIX):
                        certificates[name] = json.loads(Path(p).read_text())
                say(f"exported {name}: {', '.join(Path(p).name for p in paths)}")
            finals = [out / p.relative_to(staging) for p in written] + [out / "manifest.json"]
            src = job.input.resolve()
            for f in finals:
                if f.resolve() == src:
                    raise UsageError(f"output {f} would overwrite the input; choose another --out")
            files = [
                {"path": str(p.relative_to(staging)), "sha256": manifest.sha256_of(p), "bytes": p.stat().st_size}
                for p in written
            ]
            manifest.finish(doc, certificates, files, time.perf_counter() - t_export)
            atomic.write_text(staging / "manifest.json", manifest.dumps(doc))
        check_out(job)  # again: the folder may have changed during the job
        _install(staging, out)
        return (*finals,)
    finally:
        shutil.rmtree(staging, ignore_errors=True)


def _export_said(say: Callable[[str], None], prefix: str, message: str) -> None:
    """An exporter's stage message (how far it is comes as emgpost.events reports, drawn on a terminal only)."""
    say(prefix + message)
