"""The watch service in this process, on a clock the test advances: what it takes, when, and once; crashes recovered,
the job in hand requeued, a stop on request."""

from __future__ import annotations

import contextlib
import json
import os
import shutil
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

from emgpost.app import batch, service
from emgpost.errors import UsageError
from emgpost.job import JobOptions
from emgpost.jobs import config, pipeline
from emgpost.jobs.plugins import Host
from emgpost.testing.bagfixtures import write_demo
from emgpost.testing.synth import experiment1_demo, write_csv
from emgpost.testing.synth_emg import write_demo_with_emg

from ..conftest import short_csv, wait_for
from .inboxes import BAD_CSV, Clock, complete, serving

# ------------------------------------------------------------------ watch, in process


@pytest.fixture
def svc(tmp_path: Path, host: Host) -> Iterator[service.Service]:
    with serving(tmp_path, host) as s:
        yield s


def events(tmp_path: Path) -> list[dict]:
    return [json.loads(line) for line in (tmp_path / "log.jsonl").read_text().splitlines()]


def tick(s: service.Service, dt: float = 1.1) -> list[batch.Record]:
    s.clock.now += dt  # type: ignore[attr-defined]
    return s.poll_once()


def test_service_takes_complete_inputs_once(svc: service.Service, tmp_path: Path) -> None:
    inbox, outbox = svc.inbox, svc.outbox
    svc.start()
    short_csv(inbox / "a.csv", 1)
    (inbox / ".b.csv.part").write_bytes((inbox / "a.csv").read_bytes()[:100])  # being written
    (inbox / "bad.csv").write_text(BAD_CSV)
    assert svc.poll_once() == []  # seen, not yet stable
    status = json.loads((outbox / "status.json").read_text())
    assert status["waiting"] == ["a.csv", "bad.csv"] and status["queued"] == [] and status["state"] == "running"
    with (inbox / "a.csv").open("a") as fh:  # still growing: the settle interval starts again
        fh.write("")
    os.utime(inbox / "a.csv", ns=(time.time_ns(), time.time_ns() + 10**9))
    recs = tick(svc)
    assert [r.status for r in recs] == ["failed"]  # bad.csv was stable; a.csv changed
    recs = tick(svc)
    assert [(r.input.name, r.status) for r in recs] == [("a.csv", "done")]
    assert complete(outbox / "a") and (inbox / "done" / "a.csv").is_file()
    err = json.loads((inbox / "failed" / "bad.csv.error.json").read_text())
    assert err["type"] == "InputError" and "missing column(s) y" in err["message"] and err["plugin"] == "csv"
    # the partial file is finished and renamed: same content as a.csv → not processed twice
    shutil.copy(inbox / "done" / "a.csv", inbox / ".b.csv.part")
    os.rename(inbox / ".b.csv.part", inbox / "b.csv")
    assert tick(svc) == [] and tick(svc)[0].status == "skipped"
    assert (inbox / "done" / "b.csv").is_file() and not (outbox / "b").exists()
    dup = [e for e in events(tmp_path) if e["event"] == "duplicate"]
    assert dup and dup[0]["same_as"] == "a.csv" and dup[0]["out"] == "a"
    # the bad content again under another name: straight to failed/, with the first reason
    (inbox / "bad2.csv").write_text(BAD_CSV)
    tick(svc)
    tick(svc)
    err2 = json.loads((inbox / "failed" / "bad2.csv.error.json").read_text())
    assert err2["duplicate_of"] == "bad.csv" and err2["message"] == err["message"]
    # same name, other content: both kept, neither overwritten
    short_csv(inbox / "a.csv", 2)
    tick(svc)
    tick(svc)
    assert (inbox / "done" / "a-1.csv").is_file() and complete(outbox / "a")
    other = [p for p in outbox.iterdir() if p.name.startswith("a-")]
    assert len(other) == 1 and complete(other[0])
    status = json.loads((outbox / "status.json").read_text())
    assert status["done"] == ["a-1.csv", "a.csv", "b.csv"] and status["failed"] == ["bad.csv", "bad2.csv"]
    assert status["counts"]["done"] == 2 and status["counts"]["duplicates"] == 2 and status["counts"]["failed"] == 2
    assert not list((inbox / "processing").iterdir())
    assert all(e["ts"].endswith("Z") and e["event"] for e in events(tmp_path))


def test_service_rosbag2_directory_waits_for_metadata(svc: service.Service, tmp_path: Path) -> None:
    staging = tmp_path / "bag"
    write_demo(experiment1_demo(duration=2.0, rate=50.0, seed=1), staging, "ros2-sqlite3")
    d = svc.inbox / "bag"
    svc.start()
    d.mkdir()
    for f in staging.iterdir():
        if f.name != "metadata.yaml":
            shutil.copy(f, d / f.name)
    assert tick(svc, 5) == [] and tick(svc, 5) == []  # no metadata.yaml yet
    assert json.loads((svc.outbox / "status.json").read_text())["waiting"] == ["bag"]
    shutil.copy(staging / "metadata.yaml", d / "metadata.yaml")
    assert tick(svc) == []  # just appeared: settle first
    assert [r.status for r in tick(svc)] == ["done"]
    assert complete(svc.outbox / "bag") and (svc.inbox / "done" / "bag" / "metadata.yaml").is_file()


def test_service_companions_travel_with_their_pose_file(svc: service.Service, tmp_path: Path) -> None:

    svc.start()
    src = tmp_path / "emgset"
    src.mkdir()
    paths = write_demo_with_emg(src)  # the README's set: 20 s, 100 Hz, sEMG at 1 kHz
    for kind in ("emg", "mvc"):
        shutil.copy(paths[kind], svc.inbox / paths[kind].name)
    assert tick(svc) == [] and tick(svc) == []  # companions alone wait for their pose file
    assert sorted(json.loads((svc.outbox / "status.json").read_text())["waiting"]) == [
        "demo_emg.emg.csv",
        "demo_emg.mvc.csv",
    ]
    shutil.copy(paths["pose"], svc.inbox / "demo_emg.csv")
    tick(svc)
    recs = tick(svc)
    assert [r.status for r in recs] == ["done"], recs[0].error if recs else None
    assert sorted(p.name for p in (svc.inbox / "done").iterdir()) == [
        "demo_emg.csv",
        "demo_emg.emg.csv",
        "demo_emg.mvc.csv",
    ]
    m = json.loads((svc.outbox / "demo_emg" / "manifest.json").read_text())
    assert m["stiffness"]["source"] == "sEMG chain"


def test_service_recovers_after_a_crash(tmp_path: Path, host: Host) -> None:
    inbox, outbox = tmp_path / "inbox", tmp_path / "outbox"
    for a in ("processing", "done", "failed"):
        (inbox / a).mkdir(parents=True)
    short_csv(inbox / "processing" / "x.csv", 1)  # claimed when the service died
    short_csv(inbox / "processing" / "y.csv", 2)
    # y's output was already renamed into place, but the index and done/ were not updated
    cfg = config.JobConfig(options=JobOptions(report=False))
    batch.convert(inbox / "processing" / "y.csv", outbox / "y", cfg, host)
    stamp = (outbox / "y" / "manifest.json").stat().st_mtime_ns
    dead = subprocess.run(
        [sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True, text=True, check=True
    )
    stale = outbox / f".x.{dead.stdout.strip()}.abc.job"
    (stale / "result").mkdir(parents=True)
    (stale / "result" / "trajectory.json").write_text("{partial")
    log = (tmp_path / "log.jsonl").open("w", encoding="utf-8")
    s = service.Service(inbox, outbox, cfg, host, settle=1.0, log=log, clock=Clock())
    s.start()
    assert (
        sorted(p.name for p in inbox.iterdir() if p.is_file()) == [".emgpost-watch.lock", "x.csv", "y.csv"]
        and not stale.exists()
    )
    with pytest.raises(UsageError, match=r"already served by another emgpost watch \(pid \d+\)"):
        service.Service(inbox, outbox, cfg, host, log=log).start()
    tick(s)
    recs = tick(s)
    s.close()
    log.close()
    assert sorted((r.input.name, r.status) for r in recs) == [("x.csv", "done"), ("y.csv", "done")]
    assert (outbox / "y" / "manifest.json").stat().st_mtime_ns == stamp  # not converted twice
    evs = events(tmp_path)
    assert [e["input"] for e in evs if e["event"] == "recovered"] == ["x.csv", "y.csv"]
    assert [e["input"] for e in evs if e["event"] == "already-converted"] == ["y.csv"]
    assert sorted(p.name for p in outbox.iterdir()) == [".emgpost-watch", "index.html", "status.json", "x", "y"]


def test_service_requeues_the_job_in_hand(svc: service.Service, monkeypatch: pytest.MonkeyPatch) -> None:
    svc.start()
    short_csv(svc.inbox / "a.csv", 1)
    tick(svc)

    def interrupted(*_a: object, **_k: object) -> None:
        raise service.Requeue()

    monkeypatch.setattr(pipeline, "run", interrupted)
    with pytest.raises(service.Requeue):
        tick(svc)
    assert (svc.inbox / "a.csv").is_file() and not list((svc.inbox / "processing").iterdir())
    assert sorted(p.name for p in svc.outbox.iterdir()) == [".emgpost-watch", "index.html", "status.json"]
    monkeypatch.undo()
    tick(svc)
    assert [r.status for r in tick(svc)] == ["done"]


def test_service_run_stops_on_event(tmp_path: Path, host: Host) -> None:
    stop = threading.Event()
    (tmp_path / "in").mkdir()
    with serving(tmp_path, host, "in", "out", settle=0.05, poll_interval=0.02, clock=time.monotonic) as s:
        th = threading.Thread(target=s.run, args=(stop,), daemon=True)
        th.start()
        try:
            short_csv(tmp_path / "in" / "a.csv", 1)
            wait_for(lambda: (tmp_path / "in" / "done" / "a.csv").exists(), 20, "a.csv to be done")
        finally:
            stop.set()
            th.join(10)
    assert not th.is_alive() and complete(tmp_path / "out" / "a")
    assert json.loads((tmp_path / "out" / "status.json").read_text())["state"] == "stopped"


@contextlib.contextmanager
def three_inputs(tmp_path: Path) -> Iterator[service.Service]:
    """A started service (settling at once, on the real clock) with three inputs of different content in its inbox."""
    from emgpost.jobs.plugins import load

    with serving(tmp_path, load(), settle=0.0, clock=time.monotonic, timeout=None) as s:
        s.start()
        for i in range(3):  # three contents: the same one twice would be a duplicate, not a job
            write_csv(experiment1_demo(duration=2.0, rate=50.0, seed=20 + i), s.inbox / f"d{i}.csv")
        yield s


def test_status_never_lists_a_job_as_running_and_queued(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    from emgpost.app import batch

    seen: list[dict] = []
    real = batch.convert
    with three_inputs(tmp_path) as s:

        def spy(*a: object, **k: object) -> object:  # the real conversion; status.json read while it runs
            seen.append(json.loads((s.outbox / "status.json").read_text()))
            return real(*a, **k)

        monkeypatch.setattr(batch, "convert", spy)
        s.poll_once()  # the first look only notes each file's signature; the next one takes the settled files
        s.poll_once()
    for st in seen:
        assert st["running"]["input"] not in st["queued"], st
    assert [st["running"]["input"] for st in seen] == ["d0.csv", "d1.csv", "d2.csv"]
    assert seen[0]["queued"] == ["d1.csv", "d2.csv"] and seen[2]["queued"] == []


def test_requeue_log_says_what_happened_not_the_internals(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    from emgpost.app import batch, service
    from emgpost.errors import SolverError

    with three_inputs(tmp_path) as s:

        def interrupted(*_a: object, **_k: object) -> object:
            s.abandon = True  # what interrupt() sets from the signal handler; a solver then wraps the interruption
            raise SolverError("clarabel failed: Requeue()")

        monkeypatch.setattr(batch, "convert", interrupted)
        s.poll_once()
        with pytest.raises(service.Requeue):
            s.poll_once()
    evs = [json.loads(line) for line in (tmp_path / "log.jsonl").read_text().splitlines()]
    (req,) = [e for e in evs if e["event"] == "requeued"]
    assert (
        "second stop signal" in req["reason"]
        and "Requeue" not in json.dumps(req)
        and "SolverError" not in json.dumps(req)
    )
    assert (s.inbox / "d0.csv").is_file() and not list((s.inbox / "failed").iterdir())
