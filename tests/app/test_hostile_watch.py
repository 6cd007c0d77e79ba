"""A hostile inbox for watch: FIFOs, /dev/zero, symlinks and hard links out, slow writers, a second watcher,
bombs, transient failures, a content that changes after it was taken, a killed worker, a disk that is really full.

Every subprocess runs under a timeout, so a hang is a failure, never a stuck test run.
"""

from __future__ import annotations

import errno
import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from emgpost.app import batch, service
from emgpost.app.inbox import LOCK_FILE
from emgpost.jobs import pipeline
from emgpost.jobs.plugins import Host

from .. import bombs
from ..conftest import EXAMPLE, short_csv
from ..hostile_figures import FIGURES, NOTES
from .hostile import INJECTION, SECRET, FullDisk, children, leaks, long_csv, rss_mb, run, secret, wait_for, watching
from .inboxes import CLI, complete, serving

pytestmark = pytest.mark.skipif(not sys.platform.startswith("linux"), reason="FIFOs, /dev/zero and prctl: Linux")

# ------------------------------------------------------------------ a disk that is really full


def test_watch_retries_a_full_disk(tmp_path: Path) -> None:
    """The outbox's storage refuses writes: the job goes back to the inbox (never failed/, never remembered), and
    once space is freed the same file is converted, once, by the same watcher."""
    inbox, log = tmp_path / "inbox", tmp_path / "watch.log"
    inbox.mkdir()
    with FullDisk(tmp_path / "disk") as disk:
        outbox = tmp_path / "disk" / "outbox"
        with (tmp_path / "watch.err").open("wb") as err:
            proc = subprocess.Popen(
                [
                    *CLI,
                    "watch",
                    str(inbox),
                    "--out",
                    str(outbox),
                    "--poll",
                    "0.05",
                    "--no-report",
                    "--log",
                    str(log),
                    "--settle",
                    "0.2",
                ],
                stdout=subprocess.DEVNULL,
                stderr=err,
                preexec_fn=disk.limit,
            )
        disk.pid = proc.pid
        try:
            wait_for(lambda: log.exists() and '"started"' in log.read_text(), 30, "start")
            disk.fill()
            short_csv(inbox / "a.csv", 11)
            wait_for(lambda: '"retry"' in log.read_text(), 60, "a retry after the disk-full failure")
            assert not (inbox / "failed" / "a.csv").exists() and not (inbox / "done" / "a.csv").exists()
            disk.free()
            wait_for(lambda: (inbox / "done" / "a.csv").exists(), 90, "the conversion once space is free")
            proc.send_signal(signal.SIGTERM)
            assert proc.wait(timeout=30) == 0, (tmp_path / "watch.err").read_text()
        finally:
            if proc.poll() is None:
                FIGURES["hangs"] += 1
                proc.kill()
                proc.wait(10)
        evs = [json.loads(line) for line in log.read_text().splitlines()]
        retries = [e for e in evs if e["event"] == "retry"]
        assert retries and all(e.get("transient", True) for e in retries)
        assert any(m in json.dumps(retries) for m in ("No space left", "File too large", "ENOSPC", "EFBIG")), retries
        assert [e["event"] for e in evs].count("done") == 1 and not list((inbox / "failed").iterdir())
        recs = [batch.read_record(d) for d in outbox.iterdir() if batch.read_record(d)]
        assert len(recs) == 1 and recs[0]["input_sha256"] == batch.content_sha(inbox / "done" / "a.csv")
        FIGURES["lost"] += 1 - len(recs)
        NOTES["disk full retried until freed"] = "ENOSPC (tmpfs)" if disk.mounted else "EFBIG (rlimit)"


# ------------------------------------------------------------------ watch


def test_watch_refuses_a_bomb_and_goes_on(tmp_path: Path) -> None:
    """A 180 KB MCAP whose unindexed chunk declares 3.1 GB is refused; the service goes on."""
    inbox, outbox, log = tmp_path / "inbox", tmp_path / "outbox", tmp_path / "watch.log"
    inbox.mkdir()
    peak = [0.0]
    with watching(inbox, outbox, log, "--settle", "0.1") as proc:
        wait_for(lambda: log.exists() and '"started"' in log.read_text(), 30, "start")
        bombs.mcap_bomb(tmp_path / "bomb.mcap", indexed=False).rename(inbox / "bomb.mcap")
        bombs.mcap_bomb(tmp_path / "quiet.mcap").rename(inbox / "quiet.mcap")  # the same bomb on an unread topic
        short_csv(inbox / "after.csv", 8)

        def settled() -> bool:
            peak[0] = max(peak[0], rss_mb(proc.pid))
            return (inbox / "failed" / "bomb.mcap.error.json").exists() and all(
                (inbox / "done" / n).exists() for n in ("quiet.mcap", "after.csv")
            )

        wait_for(settled, 60, "the bomb refused, the others converted")
        assert proc.poll() is None  # still serving
    err = json.loads((inbox / "failed" / "bomb.mcap.error.json").read_text())
    assert err["exit_code"] == 2 and "declares 3.1 GB uncompressed" in err["message"], err
    assert "2 GB limit" in err["message"] and "the chunk at byte" in err["message"]
    assert peak[0] < 500, peak  # a bomb that was decompressed would have taken 6 GB
    assert complete(outbox / "quiet") and complete(outbox / "after")
    FIGURES["rss_mb"] = max(FIGURES["rss_mb"], peak[0])
    NOTES["bomb (3.1 GB zstd chunk)"] = f"refused, the service went on at {peak[0]:.0f} MB"


def test_watch_hostile_inbox(tmp_path: Path) -> None:
    inbox, outbox, log = tmp_path / "inbox", tmp_path / "outbox", tmp_path / "watch.log"
    inbox.mkdir()
    settle = 0.3
    with watching(inbox, outbox, log, "--settle", str(settle)):
        wait_for(lambda: log.exists() and '"started"' in log.read_text(), 30, "start")
        os.mkfifo(inbox / "fifo.csv")
        os.symlink("/dev/zero", inbox / "zero.csv")
        os.symlink(secret(tmp_path), inbox / "outside.csv")
        os.link(secret(tmp_path), inbox / "hardlink.csv")  # the outside file's content under an inbox name
        shutil.copy(EXAMPLE, inbox / "a.csv")  # after the hostile ones: must not starve
        # a slow writer: half a file (cut inside a line), a pause far longer than --settle, then the rest
        data = short_csv(tmp_path / "slow.csv", 5).read_bytes()
        cut = data.index(b"\n", len(data) // 2) + 5
        with (inbox / "slow.csv").open("wb") as fh:
            fh.write(data[:cut])
            fh.flush()
            time.sleep(6 * settle)
            fh.write(data[cut:])
        short_csv(inbox / "b.csv", 6)
        short_csv(inbox / INJECTION, 7)  # a name that tries to become code in what is written from it
        # a second watcher, even with the lock file deleted, is refused
        (inbox / LOCK_FILE).unlink()
        second = run(["watch", str(inbox), "--out", str(tmp_path / "outbox2"), "--settle", "0.1"], 30)
        assert second.returncode == 2 and "already served by another emgpost watch" in second.stderr
        done = inbox / "done"
        wait_for(
            lambda: all((done / n).exists() for n in ("a.csv", "slow.csv", "b.csv", INJECTION)), 60, "the valid inputs"
        )
        refused = ("fifo.csv", "zero.csv", "outside.csv", "hardlink.csv")
        wait_for(lambda: all((inbox / "failed" / f"{n}.error.json").exists() for n in refused), 10, "the refusals")
    for n in refused:
        err = json.loads((inbox / "failed" / f"{n}.error.json").read_text())
        assert err["type"] == "Refused", err
    assert not leaks(inbox / "failed", inbox / "done", outbox, log) and (
        Path(secret(tmp_path)).read_text().startswith(SECRET)
    )
    recs = {}
    for d in outbox.iterdir():
        rec = batch.read_record(d)
        if rec:
            recs.setdefault(rec["input_name"], []).append(rec)
    assert sorted(recs) == sorted(["a.csv", "b.csv", "slow.csv", INJECTION]) and all(len(v) == 1 for v in recs.values())
    FIGURES["lost"] += 4 - len(recs)
    for d in outbox.iterdir():  # stale: a file in an output folder that its own manifest does not list
        if (d / "manifest.json").exists():
            listed = {o["path"] for o in json.loads((d / "manifest.json").read_text())["outputs"]}
            extra = {p.name for p in d.iterdir()} - listed - {"manifest.json", "emgpost-batch.json", "report.html"}
            FIGURES["stale"] += len(extra)
            for f in d.iterdir():  # code: the hostile name anywhere outside a comment line of what was written
                if f.suffix in (".csv", ".json", ".script", ".src", ".dat", ".mod"):
                    FIGURES["code"] += sum(
                        'textmsg("INJECTED")' in ln and not ln.lstrip().startswith(("#", ";", "!"))
                        for ln in f.read_text(errors="replace").splitlines()
                        if f.suffix != ".json"
                    )
    assert FIGURES["stale"] == 0 and FIGURES["code"] == 0
    assert recs["slow.csv"][0]["input_sha256"] == batch.content_sha(inbox / "done" / "slow.csv")  # the whole file, once
    assert complete(outbox / "slow") and not list((inbox / "processing").iterdir())
    evs = [json.loads(line) for line in log.read_text().splitlines()]
    # (whether the watcher looked during the writer's pause depends on what else it was doing; the hash above is what counts)
    assert sum(e["event"] == "done" for e in evs) == 4
    NOTES["valid inputs converted once (watch)"] = f"{len(recs)}/4"


def test_watch_retries_transient_failures(tmp_path: Path, host: Host, monkeypatch: pytest.MonkeyPatch) -> None:
    with serving(tmp_path, host, backoff=5.0) as s:
        s.start()
        short_csv(s.inbox / "a.csv", 1)
        real = pipeline.run

        def disk_full(*_a: object, **_k: object) -> None:
            raise OSError(errno.ENOSPC, "No space left on device")

        monkeypatch.setattr(pipeline, "run", disk_full)
        s.clock.now += 1.1
        s.poll_once()
        s.clock.now += 1.1
        assert s.poll_once() == []  # transient: back in INBOX, not failed
        assert (s.inbox / "a.csv").is_file() and not list((s.inbox / "failed").iterdir())
        s.clock.now += 1.1
        assert s.poll_once() == []  # backing off
        monkeypatch.setattr(pipeline, "run", real)
        s.clock.now += 5.0
        assert [r.status for r in s.poll_once()] == ["done"]
        # the same content dropped again is a duplicate of the success, never of the disk-full failure
        shutil.copy(s.inbox / "done" / "a.csv", s.inbox / "again.csv")
        s.clock.now += 1.1
        s.poll_once()
        s.clock.now += 1.1
        assert [r.status for r in s.poll_once()] == ["skipped"]
        assert not [
            v
            for v in json.loads((s.outbox / service.STATE_DIR / "index.json").read_text()).values()
            if v["status"] == "failed"
        ]
    evs = [json.loads(line) for line in (tmp_path / "log.jsonl").read_text().splitlines()]
    assert [e["attempt"] for e in evs if e["event"] == "retry"] == [1]


def test_watch_content_changed_after_it_was_taken(tmp_path: Path, host: Host) -> None:
    with serving(tmp_path, host) as s:
        s.start()
        data = short_csv(tmp_path / "full.csv", 3, duration=3.0).read_bytes()
        cut = data.index(b"\n", len(data) // 2) + 1  # the writer paused right after a line: looks complete
        (s.inbox / "w.csv").write_bytes(data[:cut])
        s.clock.now += 1.1
        s.poll_once()
        s.clock.now += 1.1
        assert [r.status for r in s.poll_once()] == ["done"]
        with (s.inbox / "done" / "w.csv").open("ab") as fh:  # the writer still held the file: the rest arrives
            fh.write(data[cut:])
        os.utime(s.inbox / "done" / "w.csv", ns=(time.time_ns(), time.time_ns() + 10**9))
        for _ in range(4):
            s.clock.now += 1.1
            recs = s.poll_once()
            if recs:
                break
        assert [r.status for r in recs] == ["done"]
        new = recs[0].out
        assert new.name.startswith("w-") and batch.read_record(new)["input_sha256"] == batch.content_sha(
            tmp_path / "full.csv"
        )
        assert batch.read_record(s.outbox / "w")["superseded_by"] == new.name and complete(new)


def test_watch_time_limit_is_transient(tmp_path: Path) -> None:
    inbox, outbox, log = tmp_path / "inbox", tmp_path / "outbox", tmp_path / "watch.log"
    inbox.mkdir()
    with watching(inbox, outbox, log, "--settle", "0.1", "--timeout", "1", "--retries", "0", "--lambda", "1e-5"):
        shutil.copy(long_csv(tmp_path), inbox / "long.part")
        os.rename(inbox / "long.part", inbox / "long.csv")
        short_csv(inbox / "a.csv", 1)
        wait_for(
            lambda: (inbox / "failed" / "long.csv.error.json").exists() and (inbox / "done" / "a.csv").exists(),
            60,
            "the timeout and the next job",
        )
    err = json.loads((inbox / "failed" / "long.csv.error.json").read_text())
    assert err["type"] == "JobTimeout" and err["transient"] is True
    index = json.loads((outbox / service.STATE_DIR / "index.json").read_text())
    assert not [v for v in index.values() if v["status"] == "failed"]  # a timeout is not remembered against the content
    assert not [p for p in outbox.iterdir() if p.name.endswith(".job")]  # the killed job's staging folder is gone


def test_watch_refuses_symlinked_areas(tmp_path: Path, host: Host) -> None:
    inbox = tmp_path / "inbox"
    inbox.mkdir()
    (tmp_path / "elsewhere").mkdir()
    os.symlink(tmp_path / "elsewhere", inbox / "failed")
    with serving(tmp_path, host) as s, pytest.raises(service.UsageError, match="not a symlink"):
        s.start()


def test_watch_killed_worker_is_retried(tmp_path: Path) -> None:
    inbox, outbox, log = tmp_path / "inbox", tmp_path / "outbox", tmp_path / "watch.log"
    inbox.mkdir()
    with watching(inbox, outbox, log, "--settle", "0.1") as proc:
        shutil.copy(long_csv(tmp_path), inbox / "long.part")
        os.rename(inbox / "long.part", inbox / "long.csv")
        wait_for(lambda: list(outbox.glob(".long.*.job")), 60, "the job to run")
        workers = children(proc.pid)
        assert workers
        for w in workers:
            os.kill(w, signal.SIGKILL)  # as the OOM killer would
        wait_for(
            lambda: (inbox / "done" / "long.csv").exists() or (inbox / "failed" / "long.csv").exists(), 60, "the retry"
        )
    evs = [json.loads(line) for line in log.read_text().splitlines()]
    assert [e["error"]["type"] for e in evs if e["event"] == "retry"] == ["WorkerLost"]
    assert (inbox / "done" / "long.csv").is_file() and complete(outbox / "long")
