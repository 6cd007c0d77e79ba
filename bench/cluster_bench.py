"""The cluster executors' cost per job against the local one, in the same run.

100 hidden-style demonstrations (``experiment1_demo``: 20 s at 1 kHz, one seed each) are converted by
``emgpost batch`` as a user runs it, each row into a fresh OUT, wall time from the command's start to its exit:

- ``process -j 2``: the local executor (two worker processes), the baseline;
- ``dask --address``: a 2-worker Dask cluster started beforehand (``dask scheduler`` + ``dask worker --nworkers 2
  --nthreads 1`` on 127.0.0.1), so only what the client and the job subprocesses cost is counted;
- ``dask -j 2``: the throwaway local Dask cluster the command starts itself (its start-up counted);
- ``ray -j 2``: the throwaway local Ray cluster, when Ray is installed.

Each row's overhead per job is (its wall time - the baseline's) / inputs; the target for a 2-worker cluster is
<= 0.2 s per job beyond the local executor. Rows run one after the other, ``--rounds`` times, interleaved, and
the best time of each counts (the machine is shared). Not a test; run by hand::

    python bench/cluster_bench.py [--inputs 100] [--rounds 1] [--out bench/results/DATE-cluster.txt]
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import platform
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator
from pathlib import Path

from startup_bench import emgpost_command  # this folder's: the console script beside this interpreter

from emgpost.testing.synth import experiment1_demo, write_csv

QUIET = {"DASK_DISTRIBUTED__LOGGING__DISTRIBUTED": "error"}
TARGET = 0.2  # s per job beyond the local executor


def write_inputs(folder: Path, n: int, duration: float) -> None:
    folder.mkdir(parents=True)
    for k in range(n):
        write_csv(experiment1_demo(duration=duration, rate=1000.0, seed=k), folder / f"h{k:03d}.csv")


def _session(pid: int) -> list[int]:
    found = []
    for d in os.listdir("/proc"):
        if d.isdigit():
            try:
                fields = Path(f"/proc/{d}/stat").read_bytes().rpartition(b")")[2].split()
            except OSError:
                continue
            if int(fields[3]) == pid and fields[0] != b"Z":
                found.append(int(d))
    return found


def _end(p: subprocess.Popen[bytes]) -> None:
    """SIGTERM, then SIGKILL, to every process of ``p``'s session."""
    for sig in (signal.SIGTERM, signal.SIGKILL):
        for pid in _session(p.pid):
            with contextlib.suppress(ProcessLookupError):
                os.kill(pid, sig)
        deadline = time.monotonic() + 15
        while _session(p.pid) and time.monotonic() < deadline:
            p.poll()
            time.sleep(0.1)
    with contextlib.suppress(subprocess.TimeoutExpired):
        p.wait(5)


@contextlib.contextmanager
def dask_cluster(folder: Path, workers: int) -> Iterator[str]:
    """A scheduler and ``workers`` single-thread workers on 127.0.0.1; yields the scheduler's address."""
    sched_file = folder / "scheduler.json"
    env = {**os.environ, **QUIET}
    started = []
    try:
        started.append(
            subprocess.Popen(
                [sys.executable, "-m", "dask", "scheduler", "--host", "127.0.0.1", "--port", "0", "--no-dashboard"]
                + ["--scheduler-file", str(sched_file)],
                stdout=subprocess.DEVNULL,
                stderr=subprocess.DEVNULL,
                start_new_session=True,
                env=env,
            )
        )
        deadline = time.monotonic() + 120
        while not sched_file.exists() and time.monotonic() < deadline:
            time.sleep(0.1)
        time.sleep(0.2)
        address = json.loads(sched_file.read_text())["address"]
        started.append(
            subprocess.Popen(
                [sys.executable, "-m", "dask", "worker", address, "--nworkers", str(workers), "--nthreads", "1"]
                + ["--no-dashboard", "--host", "127.0.0.1"],
                stdout=subprocess.DEVNULL,
                stderr=subprocess.DEVNULL,
                start_new_session=True,
                env=env,
            )
        )
        from distributed import Client

        with Client(address, timeout=60) as c:
            c.wait_for_workers(workers, timeout=120)
        yield address
    finally:
        for p in reversed(started):
            _end(p)


def run_batch(src: Path, out: Path, how: list[str]) -> tuple[float, float]:
    """Wall time of one ``emgpost batch`` and the sum of its jobs' own times (from ``--json``)."""
    shutil.rmtree(out, ignore_errors=True)
    cmd = [*emgpost_command(), "batch", str(src), "--out", str(out), "--no-report", "-q", "--json", *how]
    t0 = time.perf_counter()
    r = subprocess.run(cmd, capture_output=True, text=True, env={**os.environ, **QUIET}, check=False, timeout=3600)
    wall = time.perf_counter() - t0
    if r.returncode != 0:
        raise SystemExit(f"{' '.join(how)}: exit {r.returncode}\n{r.stderr[-2000:]}")
    doc = json.loads(r.stdout)
    if doc["counts"]["done"] != len(doc["inputs"]):
        raise SystemExit(f"{' '.join(how)}: not every input converted: {doc['counts']}")
    return wall, sum(float(i["seconds"]) for i in doc["inputs"])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--inputs", type=int, default=100)
    ap.add_argument("--duration", type=float, default=20.0, help="s of each demonstration (1 kHz)")
    ap.add_argument("--rounds", type=int, default=1)
    ap.add_argument("--out", type=Path, help="also write the table to this file")
    args = ap.parse_args()
    try:
        import ray  # type: ignore[import-not-found, unused-ignore]  # noqa: F401

        has_ray = True
    except ImportError:
        has_ray = False
    lines = [
        f"cluster_bench: {args.inputs} demos of {args.duration:g} s at 1 kHz, 2 workers, --no-report; "
        f"{platform.node()} {os.cpu_count()} cores, load {os.getloadavg()[0]:.1f}, best of {args.rounds}"
    ]
    print(lines[0], file=sys.stderr, flush=True)
    with tempfile.TemporaryDirectory(prefix="emgpost-cluster-bench-") as tmp:
        work = Path(tmp)
        write_inputs(work / "in", args.inputs, args.duration)
        with dask_cluster(work, 2) as address:
            rows = {
                "process -j 2": ["-j", "2"],
                "dask --address (2 workers)": ["--executor", "dask", "--address", address],
                "dask -j 2 (local cluster)": ["--executor", "dask", "-j", "2"],
            }
            if has_ray:
                rows["ray -j 2 (local cluster)"] = ["--executor", "ray", "-j", "2"]
            best: dict[str, tuple[float, float]] = {}
            for _ in range(args.rounds):
                for name, how in rows.items():
                    wall, jobs = run_batch(work / "in", work / "out", how)
                    if name not in best or wall < best[name][0]:
                        best[name] = (wall, jobs)
    base, base_jobs = best["process -j 2"]
    lines.append(
        f"{'executor':28s} {'wall':>8s} {'jobs':>8s} {'ratio':>6s} {'overhead/job':>13s} {'outside jobs/job':>17s}"
    )
    for name, (wall, jobs) in best.items():
        over = (wall - base) / args.inputs
        outside = ((wall - jobs / 2) - (base - base_jobs / 2)) / args.inputs
        mark = "" if name.startswith("process") else ("  ok" if outside <= TARGET else f"  over {TARGET:g} s")
        lines.append(f"{name:28s} {wall:7.1f}s {jobs:7.1f}s {wall / base:6.2f} {over:+12.3f}s {outside:+16.3f}s{mark}")
    lines += [
        "wall: the command from start to exit; jobs: the sum of the jobs' own times (--json seconds);",
        "overhead/job: (wall - the local wall) / inputs; outside jobs/job: the same for the wall time not spent in a",
        f"job (wall - jobs / 2 workers), which a shared machine's load moves less; target <= {TARGET:g} s",
    ]
    text = "\n".join(lines)
    print(text)
    if args.out:
        args.out.write_text(text + "\n")


if __name__ == "__main__":
    main()
