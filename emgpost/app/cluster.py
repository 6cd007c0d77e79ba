"""A batch's jobs on a Dask or Ray cluster, held to the local executor's rules.

Each job runs in a subprocess of the cluster's worker (``executors.Worker(popen=True)``, one per worker thread,
reused job after job), so a job past ``timeout`` is killed there and recorded as a ``JobTimeout`` while the
worker goes on: a job stuck in a C solver holds neither the worker nor the batch. A worker that dies takes its
job subprocess with it (``PR_SET_PDEATHSIG``); the cluster runs the task again elsewhere, and that attempt
first removes the staging the dead one left. Outputs are renamed into place whole and a current output set is
skipped, so a task run again never leaves a partial or a second output; the client counts an output set that
appeared during this batch as converted, whichever attempt wrote it. A scheduler that goes away mid-batch is
one ``ClusterLost`` line (exit 1); a re-run converts only what is missing.
"""

from __future__ import annotations

import contextlib
import os
import shutil
import sys
import threading
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from emgpost import atomic
from emgpost.app import batch, executors
from emgpost.errors import EmgpostError, UsageError

_SLOT = threading.local()  # this worker thread's job subprocess


class ClusterLost(EmgpostError):
    """The scheduler (or the Ray head) went away mid-batch; what was renamed into place is whole and kept."""

    exit_code = 1


def _missing(executor: str, package: str, extra: str) -> UsageError:
    return UsageError(
        f"--executor {executor} needs the {package!r} package, which is not installed; "
        f"install it (pip install {extra}) or use --executor process"
    )


# ------------------------------------------------------------------ on the cluster's workers


def _slot() -> executors.Worker:
    w: executors.Worker | None = getattr(_SLOT, "worker", None)
    if w is None:
        w = _SLOT.worker = executors.Worker(popen=True)
    return w


def clear_attempts(out: Path) -> list[Path]:
    """Remove the staging (``.job``) and swap (``.old``) folders of ``out`` left by processes no longer alive here."""
    removed: list[Path] = []
    try:
        entries = list(out.parent.iterdir())
    except OSError:
        return removed
    for p in entries:
        parts = p.name.split(".")
        if len(parts) < 4 or parts[-1] not in ("job", "old") or not parts[-3].isdigit():
            continue
        mine = p.name.startswith(atomic.temp_prefix(out.name, f".{parts[-1]}", parts[-3]))
        if mine and p.is_dir() and not batch.pid_alive(int(parts[-3])):
            shutil.rmtree(p, ignore_errors=True)
            removed.append(p)
    return removed


def cluster_job(task: tuple[tuple[Any, ...], float | None]) -> batch.Record:
    """One batch item on a cluster worker, in this thread's job subprocess, killed past its time limit."""
    item, timeout = task
    out = Path(item[1])
    clear_attempts(out)  # an earlier attempt's, whose worker died with it
    try:
        rec: batch.Record = _slot().run(executors.work, (item,), timeout)
        return rec
    except (batch.JobTimeout, batch.WorkerLost) as exc:
        clear_attempts(out)
        return batch.Record(input=item[0], out=out, status="failed", error=batch.error_info(exc, None))
    except executors.JobFailed as exc:
        return batch.Record(input=item[0], out=out, status="failed", error=exc.info)


# ------------------------------------------------------------------ on the client


def _stamp(out: Path) -> tuple[int, int, int] | None:
    try:
        st = os.stat(Path(out) / batch.BATCH_FILE)
    except OSError:
        return None
    return st.st_ino, st.st_mtime_ns, st.st_size


class Tally:
    """The client's view of one cluster batch: what each output record was before it, and every item's outcome once."""

    def __init__(self, work: list[tuple[Any, ...]]) -> None:
        self.work = work
        self.before = [_stamp(w[1]) for w in work]
        self.seen: set[int] = set()

    def record(self, k: int, rec: batch.Record) -> batch.Record | None:
        """``rec`` as the batch reports it (None: item ``k`` was reported already)."""
        if k in self.seen:
            return None
        self.seen.add(k)
        if rec.status == "skipped" and _stamp(self.work[k][1]) != self.before[k]:
            rec.status = "done"  # written during this batch, by an attempt whose worker died before it answered
        return rec

    def lost(self, k: int, why: str) -> batch.Record | None:
        item = self.work[k]
        return self.record(
            k,
            batch.Record(
                input=item[0], out=item[1], status="failed", error=batch.error_info(batch.WorkerLost(why), None)
            ),
        )

    def gone(self, what: str, exc: BaseException) -> ClusterLost:
        return ClusterLost(
            f"{what} went away mid-batch ({type(exc).__name__}); {len(self.seen)} of {len(self.work)} input(s) "
            "finished and are kept whole, no partial output is left; run the same command again to convert the rest"
        )


def _quiet_dask() -> None:
    """Dask's own log lines off this client's stderr and a local cluster's: its INFO lines (and, when a scheduler goes
    away, its tracebacks) would bury the per-job lines and the summary, which report every outcome."""
    import logging

    os.environ.setdefault("DASK_DISTRIBUTED__LOGGING__DISTRIBUTED", "critical")  # the local cluster's worker processes
    for name in ("distributed", "distributed.client"):  # the client's has a level of its own in Dask's config
        logging.getLogger(name).setLevel(logging.CRITICAL)


def _dask_client(distributed: Any, dask: Any, address: str, tls: executors.DaskTLS | None) -> Any:
    if address.startswith("tls://") and tls is None:
        raise UsageError(
            f"--address {address}: a tls:// scheduler needs --tls-ca-file (and --tls-cert/--tls-key if it "
            "asks for a client certificate)"
        )
    try:
        # Dask's own connect timeout (distributed.comm.timeouts.connect, 30 s unless configured)
        return distributed.Client(
            address,
            security=tls.security() if tls else None,
            timeout=dask.config.get("distributed.comm.timeouts.connect"),
        )
    except (OSError, TimeoutError) as exc:
        hint = "check --tls-ca-file/--tls-cert/--tls-key" if tls else "check that the scheduler runs and is reachable"
        raise UsageError(f"--address {address}: could not connect to the Dask scheduler ({exc}); {hint}") from None


def run_dask(
    work: list[tuple[Any, ...]],
    jobs: int,
    address: str | None,
    tls: executors.DaskTLS | None = None,
    timeout: float | None = None,
) -> Iterator[batch.Record]:
    """Every item on a Dask cluster (``address``, or a throwaway local one of ``jobs`` worker processes)."""
    try:
        import dask  # type: ignore[import-not-found, unused-ignore]
    except ImportError:
        raise _missing("dask", "distributed", "'dask[distributed]'") from None
    dask.config.set({"distributed.logging.distributed": "critical"})  # read when distributed is first imported
    # a local cluster's workers only wait on their job subprocess: sampling that thread's stack every 10 ms is waste
    dask.config.set({"distributed.worker.profile.enabled": False})
    try:
        from dask import distributed as typed  # type: ignore[import-not-found, unused-ignore]
    except ImportError:
        raise _missing("dask", "distributed", "'dask[distributed]'") from None
    _quiet_dask()
    distributed: Any = typed  # its calls carry no annotations
    cluster: Any = None
    if address:
        client = _dask_client(distributed, dask, address, tls)
    else:  # a throwaway local cluster on loopback only
        # ":0": its scheduler's HTTP server on a free port; None means dask's 8787, and a second batch running at
        # the same time then gets a port-in-use warning (a failure where warnings are errors)
        cluster = distributed.LocalCluster(
            n_workers=max(1, jobs), threads_per_worker=1, processes=True, host="127.0.0.1", dashboard_address=":0"
        )
        client = distributed.Client(cluster)
    tally = Tally(work)
    try:
        futures = client.map(cluster_job, [(w, timeout) for w in work], pure=False)
        index = {f.key: k for k, f in enumerate(futures)}
        for fut in distributed.as_completed(futures):
            rec = _dask_outcome(distributed, fut, index[fut.key], tally, address)
            if rec is not None:
                yield rec
    finally:
        client.close()
        if cluster is not None:
            cluster.close()


def _dask_outcome(distributed: Any, fut: Any, k: int, tally: Tally, address: str | None) -> batch.Record | None:
    try:
        return tally.record(k, fut.result())
    except distributed.KilledWorker as exc:  # the scheduler gave up on it after its worker died, again and again
        return tally.lost(k, f"every worker that ran it died ({exc})")
    except (distributed.CancelledError, OSError, TimeoutError) as exc:
        raise tally.gone(f"the Dask scheduler at {address or 'the local cluster'}", exc) from None


def run_ray(
    work: list[tuple[Any, ...]], jobs: int, address: str | None, timeout: float | None = None
) -> Iterator[batch.Record]:
    """Every item on a Ray cluster (``address``, or a throwaway local one of ``jobs`` CPUs).

    While it runs, ``sys.stdout`` is ``sys.stderr``: Ray's driver prints what its raylets report (a worker that
    died) on stdout from a thread of its own, and the table or the ``--json`` object must stay alone there.
    """
    try:
        import ray  # type: ignore[import-not-found, unused-ignore]
    except ImportError:
        raise _missing("ray", "ray", "ray") from None
    import logging

    with contextlib.redirect_stdout(sys.stderr):
        started = not ray.is_initialized()
        if started and address:
            ray.init(address=address, logging_level=logging.ERROR, log_to_driver=False)
        elif started:  # a throwaway local cluster, no dashboard
            ray.init(num_cpus=max(1, jobs), include_dashboard=False, logging_level=logging.ERROR, log_to_driver=False)
        try:
            yield from _ray_records(ray, work, timeout, address)
        finally:
            if started:
                ray.shutdown()


def _ray_records(
    ray: Any, work: list[tuple[Any, ...]], timeout: float | None, address: str | None
) -> Iterator[batch.Record]:
    from ray import exceptions as ray_errors  # type: ignore[import-not-found, unused-ignore]

    tally = Tally(work)
    remote = ray.remote(max_retries=3)(cluster_job)  # a task whose worker died runs again, up to 3 times
    refs = [remote.remote((w, timeout)) for w in work]
    index = {r: k for k, r in enumerate(refs)}
    pending = list(refs)
    while pending:
        ready, pending = ray.wait(pending, num_returns=1)
        k = index[ready[0]]
        try:
            rec = tally.record(k, ray.get(ready[0]))
        except ray_errors.WorkerCrashedError as exc:
            rec = tally.lost(k, f"every worker that ran it died ({exc})")
        except (ray_errors.RaySystemError, ConnectionError) as exc:
            raise tally.gone(f"the Ray cluster at {address or 'this machine'}", exc) from None
        if rec is not None:
            yield rec
