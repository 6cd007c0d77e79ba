"""``--executor ray`` end to end on a local Ray cluster, and every executor's client output against the local batch's:
the same per-job lines on stderr, the same table, the same ``--json``; ``--timeout`` on Ray; a Ray worker SIGKILLed
mid-job. Every process is started in a session of its own and checked gone at the end (``tests/clusterprocs.py``).
"""

from __future__ import annotations

import contextlib
import fcntl
import json
import os
import re
import signal
import sys
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

from emgpost.testing.synth import experiment1_demo, write_csv

from ..clusterprocs import CLI, OutWatch, Procs, cmdline, complete, live, parent_of, staging
from ..conftest import short_csv, wait_for
from .inboxes import good_and_bad

pytestmark = pytest.mark.skipif(not sys.platform.startswith("linux"), reason="/proc and PR_SET_PDEATHSIG: Linux")
RAY_PARTS = ("raylet", "gcs_server", "ray::", "default_worker.py", "ray/_private", "ray/dashboard")


def ray_processes() -> list[str]:
    """Live processes of a Ray cluster on this machine (Ray starts some in sessions of their own)."""
    found = []
    for d in os.listdir("/proc"):
        if d.isdigit() and live(int(d)):
            line = cmdline(int(d))
            if any(part in line for part in RAY_PARTS):
                found.append(f"{d} {line}")
    return found


@pytest.fixture
def procs(tmp_path: Path, tmp_path_factory: pytest.TempPathFactory) -> Iterator[Procs]:
    with one_ray_at_a_time(tmp_path_factory):
        yield from _procs(tmp_path)


@contextlib.contextmanager
def one_ray_at_a_time(factory: pytest.TempPathFactory) -> Iterator[None]:
    """Under pytest-xdist, hold a lock shared by this run's workers: a Ray test counts every Ray process on the
    machine as its own, so two never overlap (the lock file is in the run's base temporary folder, above each
    worker's own)."""
    if "PYTEST_XDIST_WORKER" not in os.environ:
        yield
        return
    with (factory.getbasetemp().parent / "ray.lock").open("a") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(lock, fcntl.LOCK_UN)


def _procs(tmp_path: Path) -> Iterator[Procs]:
    p = Procs(tmp_path)
    yield p
    left = p.stop()
    deadline = time.monotonic() + 30
    while ray_processes() and time.monotonic() < deadline:
        time.sleep(0.2)
    left += ray_processes()
    assert not left, f"processes left running: {left}"


def needs_ray() -> None:
    pytest.importorskip("ray")


def batch(procs: Procs, src: Path, out: Path, *how: str, name: str = "batch") -> tuple[int, str, str]:
    p = procs.start([*CLI, "batch", str(src), "--out", str(out), "--no-report", *how], name, stdout=-1)
    stdout, stderr = p.communicate(timeout=300)
    return p.returncode, stdout, stderr


def same_json(doc: dict[str, Any]) -> dict[str, Any]:
    """A ``--json`` summary without what differs from run to run (the OUT folder, the times)."""
    keep = {k: v for k, v in doc.items() if k != "out"}
    keep["inputs"] = [{k: v for k, v in r.items() if k not in ("out", "seconds")} for r in doc["inputs"]]
    return keep


# Ray (2.61 on) starts a throwaway cluster with token authentication and, the first time on a machine, writes
# ~/.ray/auth_token and says so from its C++ core, straight to fd 2: a notice of Ray's own, once per home folder.
RAY_FIRST_USE = re.compile(r"^\[[^]]*\] authentication_token_loader\.cc:\d+: Generated new authentication token")


def same_text(text: str, out: Path) -> list[str]:
    """The table and the lines on stderr without the times, with OUT named alike and without Ray's first-use notice."""
    return [
        re.sub(r"\d+\.\d\d s$", "T s", line.rstrip()).replace(str(out), "OUT")
        for line in text.splitlines()
        if not RAY_FIRST_USE.match(line)
    ]


def test_every_executor_reports_as_the_local_batch(tmp_path: Path, procs: Procs) -> None:
    """process -j 2, a local Dask cluster and a local Ray cluster on 3 good inputs and a bad one: the same exit
    status, the same --json (statuses, N, margins, errors), the same table and per-job lines, a re-run the same."""
    needs_ray()
    pytest.importorskip("dask.distributed")
    src = good_and_bad(tmp_path / "in")
    seen: dict[str, Any] = {}
    for ex in ("process", "dask", "ray"):
        out = tmp_path / f"out-{ex}"
        rc, stdout, stderr = batch(procs, src, out, "--executor", ex, "-j", "2", "--json", name=ex)
        rc2, table, stderr2 = batch(procs, src, out, "--executor", ex, "-j", "2", name=f"{ex}-again")
        seen[ex] = (
            rc,
            same_json(json.loads(stdout)),
            same_text(stderr, out),
            rc2,
            same_text(table, out),
            same_text(stderr2, out),
        )
        assert all(complete(out / f"k{k}") for k in range(3)) and not staging(out)
    local = seen["process"]
    assert local[0] == 1 and local[1]["counts"] == {"done": 3, "skipped": 0, "failed": 1}
    assert local[4][-1] == "4 input(s): 0 converted, 3 current (skipped), 1 failed -> OUT", local[4]
    assert any(line.startswith("failed: ") and "bad.csv: InputError" in line for line in local[2]), local[2]
    assert seen["dask"] == local and seen["ray"] == local


@pytest.fixture(scope="module")
def long_demo(tmp_path_factory: pytest.TempPathFactory) -> Path:
    p = tmp_path_factory.mktemp("long") / "long.csv"
    write_csv(experiment1_demo(duration=600.0, rate=200.0, seed=9), p)  # seconds of fit, well past a 2 s limit
    return p


def test_ray_timeout_kills_the_job_not_the_worker(tmp_path: Path, procs: Procs, long_demo: Path) -> None:
    needs_ray()
    src, out = tmp_path / "in", tmp_path / "out"
    src.mkdir()
    (src / "a-long.csv").write_bytes(long_demo.read_bytes())
    short_csv(src / "b.csv", 1)
    short_csv(src / "c.csv", 2)
    rc, stdout, stderr = batch(
        procs, src, out, "--executor", "ray", "-j", "1", "--timeout", "2", "--lambda", "1e-5", "--json"
    )
    assert rc == 1, stderr
    by = {Path(r["input"]).name: r for r in json.loads(stdout)["inputs"]}
    err = by["a-long.csv"]["error"]
    assert by["a-long.csv"]["status"] == "failed" and err["type"] == "JobTimeout" and err["transient"] is True
    assert by["b.csv"]["status"] == by["c.csv"]["status"] == "done"  # the one CPU's worker went on
    assert not (out / "a-long").exists() and not staging(out) and "Traceback" not in stderr


def test_ray_worker_killed_mid_job_loses_and_repeats_nothing(tmp_path: Path, procs: Procs) -> None:
    """12 inputs on 2 CPUs; the Ray worker running a job is SIGKILLed twice; Ray runs its task again."""
    needs_ray()
    src, out = tmp_path / "in", tmp_path / "out"
    src.mkdir()
    # jobs of about 0.1 s, which the 50 ms poll below finds running (3 s at 50 Hz took 40 ms: one run in six
    # ended before its second kill)
    for k in range(12):
        write_csv(experiment1_demo(duration=60.0, rate=500.0, seed=100 + k), src / f"d{k:02d}.csv")
    names = {f"d{k:02d}" for k in range(12)}
    watch = OutWatch(out)
    client = procs.start(
        [*CLI, "batch", str(src), "--out", str(out), "--no-report", "--json", "--executor", "ray", "-j", "2"],
        "batch",
        stdout=-1,
    )
    kills = 0
    for at in (2, 6):
        victim: list[int] = []

        def running(at: int = at, victim: list[int] = victim) -> bool:
            assert client.poll() is None, "the batch ended before the kills"
            for p in staging(out) if watch.done() >= at else []:
                parts = p.name.split(".")
                parent = parent_of(int(parts[-3])) if parts[-3].isdigit() else None
                if parent is not None and "ray::" in cmdline(parent):
                    victim.append(parent)
                    return True
            return False

        wait_for(running, 120, f"a Ray job running after {at} outputs")
        os.kill(victim[0], signal.SIGKILL)
        kills += 1
    stdout, stderr = client.communicate(timeout=300)
    watch.stop()
    doc = json.loads(stdout)
    lost = [n for n in names if not complete(out / n)]
    print(
        f"\nray faults: inputs 12, worker kills {kills}, job attempts {len(watch.attempts)}, lost {len(lost)}, "
        f"duplicated {len(watch.duplicated())}, partial {len(watch.partial)}"
    )
    assert client.returncode == 0, stderr
    assert doc["counts"] == {"done": 12, "skipped": 0, "failed": 0}, doc["counts"]
    assert not lost and not watch.duplicated() and not watch.partial and not staging(out)
