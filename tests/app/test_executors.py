"""Batch worker processes forked from the batch: they start without re-importing emgpost, yet keep what spawned
workers guarantee (a job's result comes back, the job pipe's EOF ends an idle worker, a thread or a loaded solver in
the parent means a new interpreter instead of a fork)."""

from __future__ import annotations

import os
import sys
import threading
import time

import pytest

from emgpost.app import executors

pytestmark = pytest.mark.skipif(not sys.platform.startswith("linux"), reason="workers are forked on Linux only")


def _pid() -> int:
    return os.getpid()


def test_forked_workers_run_jobs_and_end_on_eof() -> None:
    if executors.start_method(True) != "fork":
        pytest.skip("this test process is not safe to fork (a thread or a solver is loaded)")
    first, second = executors.Worker(fork=True), executors.Worker(fork=True)
    try:
        first.start()
        second.start()  # forked while the first one's pipes are open in this process
        pids = {first.run(_pid, (), 60.0), second.run(_pid, (), 60.0)}
        assert len(pids) == 2 and os.getpid() not in pids
        # closing the job pipe ends the idle worker only if no other process (its sibling included) kept a copy
        # of the pipe's write end
        first.tx.close()
        deadline = time.monotonic() + 30
        while first.proc.is_alive() and time.monotonic() < deadline:
            time.sleep(0.05)
        assert not first.proc.is_alive() and first.proc.exitcode == 0
        assert second.alive() and second.run(_pid, (), 60.0) in pids
    finally:
        first.kill()
        second.kill()
    assert not executors._PARENT_ENDS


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
