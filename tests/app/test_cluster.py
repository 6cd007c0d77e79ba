"""The Dask executor held to the local batch's bar, on real processes on loopback: workers SIGKILLed mid-job, the
scheduler killed mid-batch, ``--timeout`` on a job that runs past it.

Each test starts ``dask scheduler`` / ``dask worker`` and the batch client as subprocesses in sessions of their own
(``tests/clusterprocs.py``), bounds every wait, ends every session at the end and fails if /proc still shows one of
their processes.
"""

from __future__ import annotations

import json
import os
import random
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

from emgpost.testing.synth import experiment1_demo, write_csv

from ..clusterprocs import CLI, DaskCluster, OutWatch, Procs, complete, parent_of, staging
from ..conftest import short_csv, wait_for

pytest.importorskip("dask.distributed")
pytestmark = pytest.mark.skipif(not sys.platform.startswith("linux"), reason="/proc and PR_SET_PDEATHSIG: Linux")

SEED = int(os.environ.get("EMGPOST_CLUSTER_SEED", "28"))


@pytest.fixture
def procs(tmp_path: Path) -> Iterator[Procs]:
    p = Procs(tmp_path)
    yield p
    left = p.stop()
    assert not left, f"processes left running: {left}"


def inputs(folder: Path, n: int, duration: float = 3.0, rate: float = 50.0) -> list[Path]:
    folder.mkdir()
    for k in range(n):
        write_csv(experiment1_demo(duration=duration, rate=rate, seed=100 + k), folder / f"d{k:02d}.csv")
    return sorted(folder.iterdir())


def batch_args(src: Path, out: Path, *extra: str) -> list[str]:
    return [*CLI, "batch", str(src), "--out", str(out), "--no-report", "--json", *extra]


def job_worker(out: Path, workers: list[int]) -> int | None:
    """The worker running a job now: the parent of a job subprocess whose pid names a staging folder in ``out``."""
    for p in staging(out):
        parts = p.name.split(".")
        if parts[-1] == "job" and parts[-3].isdigit():
            parent = parent_of(int(parts[-3]))
            if parent in workers:
                return parent
    return None


def test_three_workers_killed_mid_job_lose_and_repeat_nothing(tmp_path: Path, procs: Procs) -> None:
    """40 inputs on 2 workers; three times, at a random point, the worker running a job is SIGKILLed (its nanny
    starts another). Every input is converted once, none is lost, no partial output appears, the summary counts
    each input once and the batch exits 0."""
    rng = random.Random(SEED)
    src, out = tmp_path / "in", tmp_path / "out"
    names = {p.stem for p in inputs(src, 40, duration=20.0, rate=250.0)}  # jobs the 20 ms watch sees
    cluster = DaskCluster(procs, tmp_path, workers=2)
    watch = OutWatch(out)
    client = procs.start(batch_args(src, out, "--executor", "dask", "--address", cluster.address), "batch", stdout=-1)
    kills = 0
    for at in sorted(rng.sample(range(2, 30), 3)):
        victim: list[int] = []

        def running(at: int = at, victim: list[int] = victim) -> bool:
            w = job_worker(out, cluster.worker_pids()) if watch.done() >= at else None
            if w is not None:
                victim.append(w)
            assert client.poll() is None, "the batch ended before the kills"
            return w is not None

        wait_for(running, 120, f"a job running after {at} outputs")
        os.kill(victim[0], signal.SIGKILL)
        kills += 1
        wait_for(lambda v=victim[0]: v not in cluster.worker_pids(), 30, "the killed worker to go")
    stdout, stderr = client.communicate(timeout=300)
    watch.stop()
    doc = json.loads(stdout)
    lost = sorted(n for n in names if not complete(out / n))
    seen = [Path(r["input"]).stem for r in doc["inputs"]]
    print(
        f"\ncluster faults (seed {SEED}): inputs 40, worker kills {kills}, job attempts {len(watch.attempts)}, "
        f"lost {len(lost)}, duplicated {len(watch.duplicated())}, partial {len(watch.partial)}; "
        f"{sum(r['seconds'] for r in doc['inputs']) / 40:.2f} s per job"
    )
    assert client.returncode == 0, stderr
    assert kills == 3
    assert doc["counts"] == {"done": 40, "skipped": 0, "failed": 0}, doc["counts"]
    assert sorted(seen) == sorted(names)  # each input once
    assert not lost and not watch.duplicated() and not watch.partial
    assert not staging(out), staging(out)  # the killed jobs' staging went with them
    assert "Traceback" not in stderr


def test_scheduler_killed_mid_batch_is_one_line_and_a_rerun_finishes(tmp_path: Path, procs: Procs) -> None:
    src, out = tmp_path / "in", tmp_path / "out"
    names = {p.stem for p in inputs(src, 24)}
    cluster = DaskCluster(procs, tmp_path, workers=2)
    watch = OutWatch(out)
    client = procs.start(batch_args(src, out, "--executor", "dask", "--address", cluster.address), "batch", stdout=-1)
    wait_for(lambda: watch.done() >= 3 and bool(staging(out)), 120, "three outputs and a job running")
    os.kill(cluster.scheduler.pid, signal.SIGKILL)
    t0 = time.monotonic()
    stdout, stderr = client.communicate(timeout=120)
    said = [line for line in stderr.splitlines() if "went away mid-batch" in line]
    assert client.returncode == 1, stderr
    assert len(said) == 1 and "Traceback" not in stderr, stderr
    assert json.loads(stdout)["exit_code"] == 1 and json.loads(stdout)["type"] == "ClusterLost"  # --json: the error
    assert "run the same command again" in said[0]
    print(f"\nscheduler killed: the client said so and exited 1 after {time.monotonic() - t0:.1f} s")
    procs.end(cluster.workers)  # the workers' jobs in hand stop with them
    watch.stop()
    assert not watch.partial and not watch.duplicated()
    kept = {p.name for p in out.iterdir() if not p.name.startswith(".")}
    assert kept < names and all(complete(out / n) for n in kept)
    rerun = procs.start(batch_args(src, out, "--executor", "dask", "-j", "2"), "rerun", stdout=-1)
    stdout, stderr = rerun.communicate(timeout=300)
    doc = json.loads(stdout)
    assert rerun.returncode == 0, stderr
    assert doc["counts"] == {"done": len(names) - len(kept), "skipped": len(kept), "failed": 0}
    assert all(complete(out / n) for n in names) and not staging(out)


@pytest.fixture(scope="module")
def long_demo(tmp_path_factory: pytest.TempPathFactory) -> Path:
    p = tmp_path_factory.mktemp("long") / "long.csv"
    write_csv(experiment1_demo(duration=600.0, rate=200.0, seed=9), p)  # seconds of fit, well past a 1 s limit
    return p


def timeout_batch(tmp_path: Path, procs: Procs, long_demo: Path, *how: str) -> tuple[dict[str, object], float]:
    """``a-long.csv`` (first in line, past its limit) and two short inputs on one worker slot with ``--timeout 2``."""
    src, out = tmp_path / "in", tmp_path / "out"
    src.mkdir()
    (src / "a-long.csv").write_bytes(long_demo.read_bytes())
    short_csv(src / "b.csv", 1)
    short_csv(src / "c.csv", 2)
    t0 = time.monotonic()
    client = procs.start(batch_args(src, out, *how, "--timeout", "2", "--lambda", "1e-5"), "batch", stdout=-1)
    stdout, stderr = client.communicate(timeout=240)
    took = time.monotonic() - t0
    assert client.returncode == 1, stderr
    doc = json.loads(stdout)
    by = {Path(r["input"]).name: r for r in doc["inputs"]}
    assert by["a-long.csv"]["status"] == "failed", by["a-long.csv"]
    err = by["a-long.csv"]["error"]
    assert err["type"] == "JobTimeout" and err["transient"] is True and "time limit of 2 s" in err["message"]
    assert by["b.csv"]["status"] == by["c.csv"]["status"] == "done"  # the slot went on after the kill
    assert not (out / "a-long").exists() and not staging(out), staging(out)
    assert "failed: " in stderr and "JobTimeout" in stderr and "Traceback" not in stderr
    return doc, took


def test_dask_timeout_kills_the_job_not_the_worker(tmp_path: Path, procs: Procs, long_demo: Path) -> None:
    cluster = DaskCluster(procs, tmp_path, workers=1)
    _, took = timeout_batch(tmp_path, procs, long_demo, "--executor", "dask", "--address", cluster.address)
    print(f"\ndask --timeout 2: the batch of 3 took {took:.1f} s")
    assert len(cluster.worker_pids()) == 1  # the same worker process, still there


def test_a_retry_removes_only_its_own_dead_attempts(tmp_path: Path) -> None:
    """The staging and swap folders of one output, left by a process that is gone, and nothing else: not a live
    process's, not a neighbour's whose name starts alike, not one of a long name's that was cut to fit."""
    from emgpost import atomic
    from emgpost.app import cluster

    dead = _dead_pid()
    live = os.getpid()
    long_name = "x" * 250
    made = {}
    for name in ("d1", "d10", long_name):
        for pid, suffix in ((dead, ".job"), (live, ".job"), (dead, ".old")):
            p = tmp_path / (atomic.temp_prefix(name, suffix, str(pid)) + "abcdefgh" + suffix)
            p.mkdir()
            made[name, pid, suffix] = p
    removed = set(cluster.clear_attempts(tmp_path / "d1")) | set(cluster.clear_attempts(tmp_path / long_name))
    assert removed == {made[n, dead, s] for n in ("d1", long_name) for s in (".job", ".old")}
    assert all(p.exists() for k, p in made.items() if p not in removed)


def _dead_pid() -> int:
    p = subprocess.Popen(["true"])
    p.wait()
    return p.pid


def test_an_output_written_during_the_batch_counts_as_converted(tmp_path: Path) -> None:
    """A worker that died after its job renamed the output into place, before it answered: the task's next attempt
    finds the output current ("skipped"), and the client counts it as converted, once."""
    from emgpost.app import batch, cluster

    src = short_csv(tmp_path / "a.csv", 3)
    out, kept = tmp_path / "out" / "a", tmp_path / "out" / "kept"
    kept.mkdir(parents=True)
    (kept / batch.BATCH_FILE).write_text("{}")
    tally = cluster.Tally([(src, out), (src, kept)])
    out.mkdir()
    (out / batch.BATCH_FILE).write_text("{}")
    first = tally.record(0, batch.Record(input=src, out=out, status="skipped"))
    assert first is not None and first.status == "done"
    assert tally.record(0, batch.Record(input=src, out=out, status="done")) is None  # reported once
    again = tally.record(1, batch.Record(input=src, out=kept, status="skipped"))
    assert again is not None and again.status == "skipped"  # current before the batch: skipped
