"""Batch worker processes forked from the batch: they start without re-importing emgpost, yet keep what spawned
workers guarantee (a job's result comes back, the job pipe's EOF ends an idle worker, a thread or a loaded solver in
the parent means a new interpreter instead of a fork)."""

from __future__ import annotations

import subprocess
import sys
import threading

import pytest

from emgpost.app import executors

pytestmark = pytest.mark.skipif(not sys.platform.startswith("linux"), reason="workers are forked on Linux only")


# In a new interpreter: the test process has loaded solvers and started threads, so it may not fork.
FORKED = """
import os, sys, time
from emgpost.app import executors

assert executors.start_method(True) == "fork", executors.start_method(True)
first, second = executors.Worker(fork=True), executors.Worker(fork=True)
try:
    first.start()
    second.start()  # forked while the first one's pipes are open in this process
    pids = {first.run(os.getpid, (), 60.0), second.run(os.getpid, (), 60.0)}
    assert len(pids) == 2 and os.getpid() not in pids, pids
    # closing the job pipe ends the idle worker only if no other process (its sibling included) kept a copy
    # of the pipe's write end
    first.tx.close()
    deadline = time.monotonic() + 30
    while first.proc.is_alive() and time.monotonic() < deadline:
        time.sleep(0.05)
    assert not first.proc.is_alive() and first.proc.exitcode == 0, first.proc.exitcode
    assert second.alive() and second.run(os.getpid, (), 60.0) in pids
finally:
    first.kill()
    second.kill()
assert not executors._PARENT_ENDS
print("forked ok")
"""


def test_forked_workers_run_jobs_and_end_on_eof() -> None:
    res = subprocess.run([sys.executable, "-c", FORKED], capture_output=True, text=True, timeout=120)
    assert res.returncode == 0 and res.stdout.strip() == "forked ok", res.stderr[-2000:]


def test_a_thread_or_a_solver_means_spawn(monkeypatch: pytest.MonkeyPatch) -> None:
    assert executors.start_method(False) == "spawn"
    stop = threading.Event()
    t = threading.Thread(target=stop.wait)
    t.start()
    try:
        assert executors.start_method(True) == "spawn"
    finally:
        stop.set()
        t.join()
    monkeypatch.setitem(sys.modules, "clarabel", sys.modules.get("clarabel") or object())
    assert executors.start_method(True) == "spawn"
