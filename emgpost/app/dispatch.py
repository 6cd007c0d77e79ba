"""Hand a batch's jobs to where they run: this process, worker processes, or a Dask / Ray cluster.

The one-job functions are ``emgpost.app.batch``'s, the machinery that runs them elsewhere is
``emgpost.app.executors``'s; this module uses both, and neither uses it (nor the other one back).
"""

from __future__ import annotations

import os
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from emgpost.app import batch, cluster, executors
from emgpost.app.outplan import overlapping
from emgpost.errors import UsageError
from emgpost.jobs import config, plugins


def run_all(
    targets: dict[Path, Path],
    cfg: config.JobConfig,
    host: plugins.Host,
    *,
    jobs: int = 1,
    executor: str = "process",
    address: str | None = None,
    force: bool = False,
    timeout: float | None = batch.DEFAULT_TIMEOUT,
    root: Path | None = None,
    tls: executors.DaskTLS | None = None,
) -> Iterator[batch.Record]:
    """Process every (input, out) pair; yields records as jobs finish.

    Paths are made absolute before they are handed to a worker (a Dask or Ray worker does not
    share this process's working directory); records come back with the paths as given.
    Each job runs in a worker process that dies with this one and is killed past ``timeout``
    seconds (None: no limit, and ``jobs=1`` runs in this process), or on a Dask / Ray cluster
    in a subprocess of the cluster's worker, killed there past ``timeout``.
    Two inputs are never given the same output folder. ``tls`` secures the connection to a
    ``tls://`` Dask scheduler; a cluster runs whatever it is sent, so it must be trusted either way.
    """
    if executor not in batch.EXECUTORS:
        raise UsageError(f"unknown executor {executor!r}; valid choices: {', '.join(batch.EXECUTORS)}")
    clash = overlapping([os.path.abspath(o) for o in targets.values()])
    if clash is not None:
        raise UsageError(
            f"two inputs were planned into one output folder, or one inside another: {clash[0]} and {clash[1]} "
            "(plan them with emgpost.app.outplan.plan_outputs)"
        )
    work = _work(targets, cfg, host, force, root)
    back = {Path(os.path.abspath(i)): (i, o) for i, o in targets.items()}

    def restore(rec: batch.Record) -> batch.Record:
        return _restore(rec, back)

    if tls is not None:
        tls.check(executor, address)
    if jobs < 1:
        raise UsageError(f"-j/--jobs must be at least 1, got {jobs}")
    if timeout is not None and not timeout > 0:
        raise UsageError(f"--timeout must be > 0 seconds, got {timeout}")
    if executor == "dask":
        yield from map(restore, cluster.run_dask(work, jobs, address, tls, timeout))
        return
    if executor == "ray":
        yield from map(restore, cluster.run_ray(work, jobs, address, timeout))
        return
    if timeout is None and (jobs == 1 or len(work) <= 1):
        for i, o, c, f, r in work:
            yield restore(batch.process(i, o, c, host, force=f, root=r))
        return
    yield from map(restore, executors.run_workers(work, jobs, timeout))


def _work(
    targets: dict[Path, Path], cfg: config.JobConfig, host: plugins.Host, force: bool, root: Path | None
) -> list[tuple[Any, ...]]:
    """(input, out, its job, force, root) per target, paths absolute; the job is the input's [[inputs]] section of
    the job file, if one matches its path under ``root``."""
    top = Path(os.path.abspath(root)) if root is not None else None

    def own(i: Path) -> config.JobConfig:
        rel = os.path.relpath(os.path.abspath(i), top) if top is not None else Path(i).name
        return cfg.for_input(rel, host=host)

    return [(Path(os.path.abspath(i)), Path(os.path.abspath(o)), own(i), force, top) for i, o in targets.items()]


def _restore(rec: batch.Record, back: dict[Path, tuple[Path, Path]]) -> batch.Record:
    """The record with the paths as given; "done" only when the output set was really written."""
    orig = back.get(Path(rec.input))
    if orig is not None:
        rec.input, rec.out = orig
    if rec.status == "done":
        doc = batch.read_record(Path(os.path.abspath(rec.out)))
        if not doc or doc.get("input_sha256") != rec.input_sha256:
            rec.status, rec.error = (
                "failed",
                {
                    "type": "OutputMissing",
                    "message": f"{rec.out}: the output set was not written",
                    "plugin": None,
                    "exit_code": 1,
                    "expected": False,
                    "transient": True,
                },
            )
    return rec
