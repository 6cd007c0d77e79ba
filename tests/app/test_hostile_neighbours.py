"""The watched folder beside others: one service per OUTBOX, inputs taken away from
processing/ mid-job, and what each signal does."""

from __future__ import annotations

import hashlib
import json
import os
import random
import shutil
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from emgpost.app import batch, service
from emgpost.errors import UsageError
from emgpost.job import JobOptions
from emgpost.jobs import config
from emgpost.jobs.plugins import Host

from ..conftest import short_csv, wait_for
from ..hostile_figures import FIGURES, NOTES

CLI = [sys.executable, "-m", "emgpost"]


def events(log: Path) -> list[dict]:
    return [json.loads(line) for line in log.read_text().splitlines() if line.strip()]


def watch(inbox: Path, outbox: Path, log: Path) -> subprocess.Popen[bytes]:
    cmd = [*CLI, "watch", str(inbox), "--out", str(outbox), "--poll", "0.05", "--settle", "0.2", "--no-report"]
    return subprocess.Popen([*cmd, "--log", str(log)], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)


def test_a_second_watcher_of_one_outbox_is_refused(tmp_path: Path, host: Host) -> None:
    (tmp_path / "inA").mkdir()
    (tmp_path / "inB").mkdir()
    shared = tmp_path / "shared"
    first = watch(tmp_path / "inA", shared, tmp_path / "a.log")
    try:
        wait_for(lambda: (tmp_path / "a.log").exists() and '"started"' in (tmp_path / "a.log").read_text(), 60, "start")
        second = subprocess.run(
            [*CLI, "watch", str(tmp_path / "inB"), "--out", str(shared), "--no-report"],
            capture_output=True,
            text=True,
            timeout=60,
        )
        FIGURES["lost"] += second.returncode != 2  # a second writer of one OUTBOX loses updates
        assert second.returncode == 2, second.stderr
        lines = [ln for ln in second.stderr.splitlines() if ln.strip()]
        assert len(lines) == 1 and "Traceback" not in second.stderr, second.stderr
        assert str(shared) in lines[0] and "OUTBOX" in lines[0] and f"pid {first.pid}" in lines[0], lines[0]
        assert "another --out" in lines[0]
        # in-process, the same lock holds (and a refused service leaves the INBOX free for a later one)
        with pytest.raises(UsageError, match="already written by another emgpost watch"):
            service.Service(tmp_path / "inB", shared, config.JobConfig(options=JobOptions(report=False)), host).start()
        short_csv(tmp_path / "inA" / "same.csv", 1)
        wait_for(lambda: (shared / "same" / "manifest.json").exists(), 90, "same.csv converted")
    finally:
        first.send_signal(signal.SIGTERM)
        assert first.wait(timeout=60) == 0
    assert (tmp_path / "inA" / "done" / "same.csv").exists()
    done = [e for e in events(tmp_path / "a.log") if e["event"] == "done"]
    assert [e["out"] for e in done] == ["same"]
    NOTES["two services on one OUTBOX"] = "the second refused, exit 2"
    # the OUTBOX is free again once its service stopped
    s = service.Service(tmp_path / "inB", shared, config.JobConfig(options=JobOptions(report=False)), host)
    s.start()
    s.close()


def test_signals_each_do_what_the_docs_say(tmp_path: Path) -> None:
    inbox, log = tmp_path / "in", tmp_path / "w.log"
    inbox.mkdir()
    proc = watch(inbox, tmp_path / "out", log)
    try:
        wait_for(lambda: log.exists() and '"started"' in log.read_text(), 60, "start")
        proc.send_signal(signal.SIGHUP)
        wait_for(lambda: any(e["event"] == "signal" for e in events(log)), 30, "the SIGHUP event")
        assert proc.poll() is None  # still serving
        short_csv(inbox / "after-hup.csv", 2)
        wait_for(lambda: (tmp_path / "out" / "after-hup" / "manifest.json").exists(), 90, "a job after SIGHUP")
        proc.send_signal(signal.SIGQUIT)
        assert proc.wait(timeout=60) == 0
    finally:
        if proc.poll() is None:
            proc.kill()
    sig = [e for e in events(log) if e["event"] == "signal"]
    assert [e["signal"] for e in sig] == ["SIGHUP", "SIGQUIT"]
    assert "ignored" in sig[0]["action"] and "restart" in sig[0]["action"]
    assert "requeue" in sig[1]["action"]
    assert events(log)[-1]["event"] == "stopped"


class Meddler(threading.Thread):
    """Deletes, renames and truncates entries of processing/, done/ and failed/ while the service runs."""

    def __init__(self, inbox: Path, seed: int) -> None:
        super().__init__(daemon=True)
        self.inbox, self.rng, self.stop = inbox, random.Random(seed), threading.Event()
        self.touched: set[str] = set()  # inputs meddled with while in processing/
        self.acts = 0

    def run(self) -> None:
        while not self.stop.is_set():
            area = self.rng.choice(["processing", "processing", "done", "failed"])
            try:
                entries = [p for p in (self.inbox / area).iterdir() if not p.name.endswith(".error.json")]
            except OSError:
                entries = []
            if entries:
                p = self.rng.choice(entries)
                act = self.rng.choice(["delete", "rename", "truncate"])
                try:
                    if act == "delete":
                        p.unlink()
                    elif act == "rename":
                        p.rename(p.with_name(f"moved-{self.rng.randrange(10**6)}-{p.name}"))
                    else:
                        p.write_bytes(p.read_bytes()[: self.rng.randrange(1, 200)])
                    self.acts += 1
                    if area == "processing":
                        self.touched.add(p.name)
                except OSError:
                    pass
            time.sleep(self.rng.uniform(0.0, 0.03))


def test_soak_a_neighbour_deletes_renames_and_truncates(tmp_path: Path, host: Host) -> None:
    inbox, outbox, logp = tmp_path / "in", tmp_path / "out", tmp_path / "log.jsonl"
    inbox.mkdir()
    n = 100
    (tmp_path / "src").mkdir()
    shas = {}
    for k in range(n):
        p = short_csv(tmp_path / "src" / f"d{k:03d}.csv", k)
        shas[p.name] = hashlib.sha256(p.read_bytes()).hexdigest()
    with logp.open("w", encoding="utf-8") as log:
        cfg = config.JobConfig(options=JobOptions(exporters=("spline-json",), report=False))
        s = service.Service(inbox, outbox, cfg, host, settle=0.0, poll_interval=0.01, log=log)
        s.start()
        meddler = Meddler(inbox, seed=int(os.environ.get("SOAK_SEED", "3")))
        meddler.start()
        crashed = True
        try:
            for k, name in enumerate(sorted(shas)):
                shutil.copy(tmp_path / "src" / name, inbox / f".{name}")  # hidden while written, then whole at once
                os.rename(inbox / f".{name}", inbox / name)
                if k % 10 == 9:
                    for _ in range(3):
                        s.poll_once()  # raises if the service would have died
            for _ in range(50):
                s.poll_once()
                if not any(p.is_file() and p.suffix == ".csv" for p in inbox.iterdir()):
                    break
            crashed = False
        finally:
            FIGURES["crashes"] += crashed
            meddler.stop.set()
            meddler.join(5)
            s.close()
    assert meddler.acts >= 20, meddler.acts
    outputs: dict[str, list[str]] = {}
    for rec in outbox.glob(f"*/{batch.BATCH_FILE}"):
        outputs.setdefault(json.loads(rec.read_text())["input_sha256"], []).append(rec.parent.name)
    stayed = [name for name in shas if name not in meddler.touched]
    assert len(stayed) >= n // 4, len(stayed)
    once = sum(len(outputs.get(shas[name], [])) == 1 for name in stayed)
    FIGURES["lost"] += len(stayed) - once
    vanished = sum(e["event"] == "vanished" for e in events(logp))
    NOTES["a deleting neighbour"] = (
        f"{meddler.acts} deletes/renames/truncations, {vanished} vanished, untouched converted once {once}/{len(stayed)}"
    )
    for name in stayed:
        assert len(outputs.get(shas[name], [])) == 1, (name, outputs.get(shas[name]))
    evs = events(logp)
    assert not [e for e in evs if e["event"] == "failed" and "Internal" in json.dumps(e)]
