"""`emgpost watch` as a process: end to end, a soak under SIGKILL and restarts, and what one or two stop signals do."""

from __future__ import annotations

import contextlib
import json
import os
import random
import shutil
import signal
import subprocess
import threading
import time
from pathlib import Path

import pytest

from emgpost.app import batch, service
from emgpost.app.inbox import LOCK_FILE
from emgpost.jobs import manifest
from emgpost.testing.synth import experiment1_demo, write_csv

from ..conftest import EXAMPLE, short_csv, wait_for
from .inboxes import BAD_CSV, complete, start_watch

# ------------------------------------------------------------------ watch, as a process


def test_watch_command_end_to_end(tmp_path: Path) -> None:
    inbox, outbox = tmp_path / "inbox", tmp_path / "outbox"
    inbox.mkdir()
    proc = start_watch(inbox, outbox, "--no-report", "--log", str(tmp_path / "watch.log"))
    try:
        short_csv(tmp_path / "a.csv", 1)
        data = (tmp_path / "a.csv").read_bytes()
        (inbox / "a.csv.part").write_bytes(data[: len(data) // 2])  # arrives slowly under a temporary name
        (inbox / "bad.csv").write_text(BAD_CSV)
        wait_for(lambda: (inbox / "failed" / "bad.csv.error.json").exists(), 30, "bad.csv to fail")
        assert not (inbox / "done").exists() or not list((inbox / "done").iterdir())
        with (inbox / "a.csv.part").open("ab") as fh:
            fh.write(data[len(data) // 2 :])
        os.rename(inbox / "a.csv.part", inbox / "a.csv")
        wait_for(lambda: (inbox / "done" / "a.csv").exists(), 30, "a.csv to be done")
        shutil.copy(tmp_path / "a.csv", inbox / "again.csv")  # the same content twice
        wait_for(lambda: (inbox / "done" / "again.csv").exists(), 30, "the duplicate")
        short_csv(inbox / "c.csv", 3)
        wait_for(lambda: (inbox / "done" / "c.csv").exists(), 30, "c.csv")
        fds = Path(f"/proc/{proc.pid}/fd")
        if fds.is_dir():  # the service binds and opens no socket at all (status is a file)
            links = []
            for f in fds.iterdir():
                with contextlib.suppress(OSError):  # an fd closed meanwhile
                    links.append(os.readlink(f))
            assert not [link for link in links if link.startswith("socket:")], links
    finally:
        proc.send_signal(signal.SIGTERM)
        proc.wait(timeout=30)
    assert proc.returncode == 0, (tmp_path / "watch.stderr").read_text()
    assert sorted(p.name for p in outbox.iterdir()) == [".emgpost-watch", "a", "c", "index.html", "status.json"]
    assert complete(outbox / "a") and complete(outbox / "c")
    status = json.loads((outbox / "status.json").read_text())
    assert status["state"] == "stopped" and status["running"] is None and status["queued"] == []
    assert status["done"] == ["a.csv", "again.csv", "c.csv"] and status["failed"] == ["bad.csv"]
    err_doc = json.loads((inbox / "failed" / "bad.csv.error.json").read_text())
    assert {"type", "message", "plugin"} <= set(err_doc) and err_doc["plugin"] == "csv"
    evs = [json.loads(line) for line in (tmp_path / "watch.log").read_text().splitlines()]
    kinds = [e["event"] for e in evs]
    assert kinds[0] == "started" and kinds[-1] == "stopped" and "signal" in kinds and kinds.count("duplicate") == 1


# ------------------------------------------------------------------ soak


SOAK_CORRUPT = [
    BAD_CSV,
    "\x00\x01garbage\xff",
    "t,x,y,z,sigma\n0,0,0,0,0.5\n0,1,1,1,0.5\n0,2,2,2,0.5\n0,3,3,3,0.5\n0,3,3,3,nan\n",
]


def soak_payloads(src: Path, rng: random.Random, n_valid: int) -> list[tuple[str, bytes, str]]:
    """``n_valid`` valid demos, the corrupt inputs and 3 copies of valid ones, shuffled: (name, bytes, kind)."""
    payloads: list[tuple[str, bytes, str]] = []
    for k in range(n_valid):
        short_csv(src / f"v{k}.csv", seed=100 + k, duration=1.5)
        payloads.append((f"v{k}.csv", (src / f"v{k}.csv").read_bytes(), "valid"))
    for k, text in enumerate(SOAK_CORRUPT):
        payloads.append((f"bad{k}.csv", text.encode("utf-8", "surrogateescape"), "bad"))
    for k in rng.sample(range(n_valid), 3):
        payloads.append((f"dup{k}.csv", payloads[k][1], "duplicate"))
    rng.shuffle(payloads)
    return payloads


def drop(inbox: Path, name: str, data: bytes, mode: int) -> None:
    """One input into the inbox: written as .part and renamed (mode 0), slowly in place in chunks closer together
    than the settle interval (1), or in one write (2)."""
    if mode == 0:
        (inbox / f"{name}.part").write_bytes(data)
        os.rename(inbox / f"{name}.part", inbox / name)
    elif mode == 1:
        step = max(1, len(data) // 4)
        with (inbox / name).open("wb") as fh:
            for j in range(0, len(data), step):
                fh.write(data[j : j + step])
                fh.flush()
                time.sleep(0.03)
    else:
        (inbox / name).write_bytes(data)


class Soak:
    """A watch process on ``tmp_path/inbox`` that the test SIGKILLs and restarts, and what it left behind."""

    def __init__(self, tmp_path: Path, rng: random.Random) -> None:
        self.inbox, self.outbox, self.src = tmp_path / "inbox", tmp_path / "outbox", tmp_path / "src"
        self.inbox.mkdir()
        self.src.mkdir()
        self.log = tmp_path / "watch.log"
        self.rng = rng
        self.kills = self.restarts = 0
        self.dropped: list[str] = []
        self.proc: subprocess.Popen[bytes] | None = None

    def produce(self, payloads: list[tuple[str, bytes, str]]) -> None:
        for i, (name, data, _kind) in enumerate(payloads):
            drop(self.inbox, name, data, i % 3)
            self.dropped.append(name)
            time.sleep(self.rng.uniform(0.02, 0.25))

    def start(self) -> subprocess.Popen[bytes]:
        self.proc = start_watch(self.inbox, self.outbox, "--no-report", "--log", str(self.log))
        return self.proc

    def count(self, event: str) -> int:
        try:
            lines = self.log.read_text().splitlines()
            return sum(json.loads(line)["event"] == event for line in lines if line.strip())
        except (OSError, ValueError):
            return 0

    def kill_and_restart(self, producer: threading.Thread, t0: float) -> None:
        """SIGKILL the service at work (not while it imports) and start it again: while the producer drops inputs,
        at least 4 times, for at most 90 s."""
        while producer.is_alive() or self.kills < 4:
            wait_for(lambda n=self.restarts: self.count("started") > n, 30, "the service to start")
            time.sleep(self.rng.uniform(0.05, 0.9))
            assert self.proc is not None
            self.proc.kill()
            self.proc.wait()
            self.kills += 1
            self.start()
            self.restarts += 1
            if time.monotonic() - t0 > 90:
                break

    def drained(self) -> bool:
        left = [p for p in self.inbox.iterdir() if p.name not in ("processing", "done", "failed", LOCK_FILE)]
        return (
            not left
            and not list((self.inbox / "processing").iterdir())
            and json.loads((self.outbox / "status.json").read_text() or "{}").get("running") is None
        )

    def outputs(self) -> tuple[dict[str, int], int]:
        """The complete output sets per input content, and the number of partial ones (each printed)."""
        per_content: dict[str, int] = {}
        partial = 0
        for d in self.outbox.iterdir():
            if d.name in (service.STATE_DIR, "status.json", "index.html"):
                continue
            if d.name.startswith(".") or not complete(d):
                print(f"partial output: {d.name}: {sorted(p.name for p in d.rglob('*'))}")
                partial += 1
                continue
            sha = batch.read_record(d)["input_sha256"]
            per_content[sha] = per_content.get(sha, 0) + 1
        return per_content, partial


def test_soak_sigkill_restarts(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """Producer drops valid, corrupt, slow and duplicated demos while the service is SIGKILLed and restarted."""
    rng = random.Random(int(os.environ.get("EMGPOST_SOAK_SEED", "8")))
    n_valid = int(os.environ.get("EMGPOST_SOAK_INPUTS", "20"))
    soak = Soak(tmp_path, rng)
    payloads = soak_payloads(soak.src, rng, n_valid)
    producer = threading.Thread(target=soak.produce, args=(payloads,))
    t0 = time.monotonic()
    producer.start()
    proc = soak.start()
    try:
        soak.kill_and_restart(producer, t0)
        producer.join()
        wait_for(soak.drained, 120, "the service to drain the inbox")
        # before that SIGTERM just kills
        wait_for(lambda: soak.count("started") > soak.restarts, 30, "the last service to start")
    finally:
        proc = soak.proc or proc
        proc.send_signal(signal.SIGTERM)
        proc.wait(timeout=30)
    assert proc.returncode == 0, (tmp_path / "watch.stderr").read_text()[-3000:]
    inbox = soak.inbox
    done = {p.name for p in (inbox / "done").iterdir()}
    failed = {p.name for p in (inbox / "failed").iterdir() if not p.name.endswith(".error.json")}
    errors = {p.name[: -len(".error.json")] for p in (inbox / "failed").glob("*.error.json")}
    kinds = {name: kind for name, _data, kind in payloads}
    lost = [n for n in soak.dropped if n not in done and n not in failed]
    valid_content = {manifest.sha256_of(soak.src / n) for n, _d, kind in payloads if kind == "valid"}
    per_content, partial = soak.outputs()
    duplicated = sum(c - 1 for c in per_content.values())
    with capsys.disabled():  # the figures appear in every run's output, CI's included
        print(
            f"\nsoak: inputs {len(payloads)} ({n_valid} valid, {len(SOAK_CORRUPT)} corrupt, 3 duplicated), "
            f"kills {soak.kills}, restarts {soak.restarts}, jobs cut short and requeued {soak.count('recovered')}, "
            f"lost {len(lost)}, duplicated {duplicated}, partial {partial}, {time.monotonic() - t0:.1f} s"
        )
    assert not lost and duplicated == 0 and partial == 0
    assert set(per_content) == valid_content  # every valid input has exactly one complete output set
    assert {n for n in failed} == {n for n, k in kinds.items() if k == "bad"} == errors
    assert done == {n for n, k in kinds.items() if k != "bad"}


def test_watch_sigterm_finishes_and_second_signal_requeues(tmp_path: Path) -> None:
    inbox, outbox, log = tmp_path / "inbox", tmp_path / "outbox", tmp_path / "watch.log"
    inbox.mkdir()

    def claimed(n: int) -> bool:
        return log.exists() and log.read_text().count('"event": "claimed"') >= n

    def started(n: int) -> bool:
        return log.exists() and log.read_text().count('"event": "started"') >= n

    # one signal: the job in hand is finished, then the service exits
    proc = start_watch(inbox, outbox, "--log", str(log))
    wait_for(lambda: started(1), 30, "start")
    shutil.copy(EXAMPLE, inbox / "one.csv")
    wait_for(lambda: claimed(1), 30, "the claim")
    proc.send_signal(signal.SIGTERM)
    assert proc.wait(timeout=60) == 0
    assert (inbox / "done" / "one.csv").is_file() and complete(outbox / "one")
    # two signals: the job in hand is abandoned and put back; nothing partial is left
    proc = start_watch(inbox, outbox, "--log", str(log))
    wait_for(lambda: started(2), 30, "restart")
    write_csv(experiment1_demo(duration=60.0, rate=100.0, seed=9), tmp_path / "two.csv")  # a longer job
    shutil.copy(tmp_path / "two.csv", inbox / "two.csv")
    wait_for(lambda: claimed(2), 30, "the second claim")
    proc.send_signal(signal.SIGINT)
    wait_for(lambda: log.read_text().count('"event": "signal"') >= 2, 30, "the first signal to be handled")
    proc.send_signal(signal.SIGINT)
    assert proc.wait(timeout=60) == 0
    evs = [json.loads(line) for line in log.read_text().splitlines()]
    if evs[-2]["event"] == "requeued":
        assert (inbox / "two.csv").is_file() and not (outbox / "two").exists()
        assert set(evs[-2]) == {"ts", "event", "input", "reason"} and "second stop signal" in evs[-2]["reason"]
    else:  # the job was already past its last step when the second signal came
        assert (inbox / "done" / "two.csv").is_file() and complete(outbox / "two")
    assert not list((inbox / "failed").iterdir())  # an interrupted job is never blamed on its input
    assert not list((inbox / "processing").iterdir()) and not [
        p for p in outbox.iterdir() if p.name.startswith(".") and p.name != service.STATE_DIR
    ]
    assert json.loads((outbox / "status.json").read_text())["state"] == "stopped"
