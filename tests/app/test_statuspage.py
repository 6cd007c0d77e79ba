"""The watched folder's status page, OUTBOX/index.html: well formed, static, rewritten as jobs finish, every link
opening a file, every hostile name shown as text only; and in headless Chromium while a real ``emgpost watch`` runs."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import unicodedata
from pathlib import Path

import pytest

from emgpost.app import executors, service, statuspage
from emgpost.job import JobOptions
from emgpost.jobs import config
from emgpost.jobs.plugins import Host

from ..conftest import short_csv, wait_for
from . import pages
from .hostile import INJECTION
from .inboxes import BAD_CSV, serving, start_watch
from .test_terminal import HOSTILE as TERMINAL

CHROMIUM = shutil.which("chromium") or ("/usr/bin/chromium" if Path("/usr/bin/chromium").exists() else None)

# names that try to become markup, an attribute, an entity or a terminal escape on the page (no "/": a file name)
HTML_NAMES = ["<img src=x onerror=alert(1)>.csv", '"><script>alert(2).csv', "a&amp;b&lt;.csv", "it's.csv"]
HOSTILE = [*HTML_NAMES, INJECTION, TERMINAL + ".csv"]
NOT_UTF8 = os.fsdecode(b"bad\xff name.csv")


def tick(s: service.Service, dt: float = 1.1) -> None:
    s.clock.now += dt  # type: ignore[attr-defined]
    s.poll_once()


def as_shown(name: str) -> str:
    """A name as the page's text says it: control, format and undecodable characters as U+FFFD."""
    return "".join("\ufffd" if unicodedata.category(ch)[0] == "C" else ch for ch in name)


def test_the_page_follows_the_jobs(tmp_path: Path, host: Host) -> None:
    with serving(tmp_path, host) as s:
        s.start()
        first = pages.read(s.outbox)
        assert first.ids["state"] == "running" and "no job" in first.ids["running"]
        assert first.ids["queue"] == "empty" and first.ids["done"] == "none yet" and first.ids["failed"] == "none"
        assert "emgpost " + json.loads((s.outbox / "status.json").read_text())["version"] in first.text
        short_csv(s.inbox / "a.csv", 1)
        (s.inbox / "bad.csv").write_text(BAD_CSV)
        s.poll_once()
        seen = pages.read(s.outbox)
        assert "a.csv" in seen.ids["queue"] and "bad.csv" in seen.ids["queue"] and "arriving" in seen.ids["queue"]
        tick(s)
        after = pages.read(s.outbox)
        assert "a.csv" in after.ids["done"] and "bad.csv" in after.ids["failed"] and after.ids["queue"] == "empty"
        assert "missing column(s) y" in after.ids["failed"]
        status = json.loads((s.outbox / "status.json").read_text())
        done = status["recent"]["done"][0]
        assert str(done["N"]) in after.ids["done"] and f"{1000 * done['worst_margin']:.3f} mm" in after.ids["done"]
        assert pages.dead_links(s.outbox, after) == [] and len(after.links) == 2
        targets = sorted(os.path.basename(pages.target(s.outbox, link)) for link in after.links)
        assert targets == [b"bad.csv.error.json", b"manifest.json"]  # no report in this job: its manifest
        short_csv(s.inbox / "b.csv", 2)
        tick(s)
        tick(s)
        later = pages.read(s.outbox)
        assert later.ids["done"].index("b.csv") < later.ids["done"].index("a.csv")  # newest first
        assert len(later.links) == 3 and pages.dead_links(s.outbox, later) == []
        s.close()
        s.write_status("stopped")
        assert pages.read(s.outbox).ids["state"] == "stopped"


def test_hostile_names_are_text_only(tmp_path: Path, host: Host) -> None:
    with serving(tmp_path, host, settle=0.0) as s:
        s.start()
        for k, name in enumerate([*HOSTILE, NOT_UTF8]):
            good = short_csv(tmp_path / f"good{k}.csv", 10 + k).read_bytes()
            (s.inbox / name).write_bytes(good if k % 2 else BAD_CSV.encode())
            (s.inbox / f"x{name}").write_bytes(BAD_CSV.encode() if k % 2 else good)  # each name in both tables
        s.poll_once()
        s.poll_once()
        page = pages.read(s.outbox)
    raw = (s.outbox / "index.html").read_text(encoding="utf-8")
    for name in HOSTILE:
        assert as_shown(name) in page.ids["done"] and as_shown(name) in page.ids["failed"], name
    assert "bad\ufffd name.csv" in page.ids["done"] + page.ids["failed"]
    for bad in ("<img", "<script", "onerror=alert(1)>", '"><script', "\x1b", "\u202e", "a&amp;b&lt;.csv"):
        assert bad not in raw, bad
    assert "a&amp;amp;b&amp;lt;.csv" in raw  # the name's own entities are escaped, not read
    assert len(page.links) == 2 * len([*HOSTILE, NOT_UTF8]) and pages.dead_links(s.outbox, page) == []


class Observed(service.Service):
    """The service, reading its own page each time the job in hand reports a stage."""

    seen: list[tuple[str, pages.Page]]

    def stage(self, text: str) -> None:
        super().stage(text)
        self.seen.append((text, pages.read(self.outbox)))


@pytest.mark.parametrize("timeout", [None, 120.0], ids=["in-process", "worker"])
def test_the_job_in_hand_shows_its_stage(tmp_path: Path, host: Host, timeout: float | None) -> None:
    """A job in this process and one in a worker process both put their stage on the page as they go."""
    cfg = config.JobConfig(options=JobOptions(report=False))
    with (tmp_path / "log").open("w") as log:
        s = Observed(tmp_path / "in", tmp_path / "out", cfg, host, settle=0.0, log=log, timeout=timeout)
        s.seen = []
        try:
            s.start()
            short_csv(s.inbox / "job.csv", 5)
            s.poll_once()
            s.poll_once()
        finally:
            s.close()
    assert len(s.seen) >= 3, s.seen
    text, first = s.seen[0]
    assert text.startswith("read ") and "job.csv" in first.ids["running"] and first.ids["stage"] == as_shown(text)
    assert all("job.csv" in page.ids["running"] for _, page in s.seen)  # the page shows some stage of it throughout
    final = pages.read(s.outbox)
    assert "job.csv" in final.ids["done"] and "no job" in final.ids["running"]


def test_a_worker_sends_its_stages_before_its_result(tmp_path: Path, host: Host) -> None:
    src = short_csv(tmp_path / "w.csv", 4)
    cfg = config.JobConfig(options=JobOptions(report=False))
    seen: list[str] = []
    w = executors.Worker()
    try:
        rec = w.run(executors.convert_job, (src, tmp_path / "o", cfg, None, None), 120.0, seen.append)
    finally:
        w.kill()
    assert rec.status == "done" and rec.N and len(seen) >= 3 and all(isinstance(m, str) and m for m in seen)


def test_a_page_that_cannot_be_written_leaves_the_service_serving(tmp_path: Path) -> None:
    (tmp_path / "index.html").mkdir()  # a folder in the page's place: it cannot be renamed over
    assert statuspage.write(tmp_path, {"state": "running"}) is None


def _chromium(tmp: Path, url: str) -> subprocess.CompletedProcess[str]:
    profile = tmp / "profile"
    profile.mkdir(exist_ok=True)
    assert CHROMIUM is not None
    cmd = [CHROMIUM, "--headless", "--no-sandbox", "--disable-gpu", "--no-first-run", "--disable-sync"]
    cmd += ["--disable-background-networking", "--disable-component-update", f"--user-data-dir={profile}"]
    return subprocess.run([*cmd, "--dump-dom", url], capture_output=True, text=True, timeout=180, check=False)


@pytest.mark.skipif(CHROMIUM is None, reason="chromium is not installed (.ci/run installs it with apt-get)")
def test_the_page_in_headless_chromium_while_watch_runs(tmp_path: Path) -> None:
    inbox, outbox = tmp_path / "inbox", tmp_path / "outbox"
    inbox.mkdir()
    proc = start_watch(inbox, outbox)
    try:
        wait_for(lambda: (outbox / "index.html").is_file(), 60, "the status page")
        before = _chromium(tmp_path, (outbox / "index.html").as_uri())
        assert before.returncode == 0 and 'id="done"' in before.stdout, before.stderr[-2000:]
        assert "none yet" in before.stdout
        short_csv(tmp_path / "demo.csv", 6)
        os.rename(tmp_path / "demo.csv", inbox / HTML_NAMES[0])
        wait_for(lambda: (inbox / "done" / HTML_NAMES[0]).exists(), 120, "the job")
        wait_for(lambda: "report" in pages.read(outbox).ids["done"], 30, "the page after the job")
        after = _chromium(tmp_path, (outbox / "index.html").as_uri())
        assert after.returncode == 0, after.stderr[-2000:]
        dom = after.stdout
        assert "none yet" not in dom and "&lt;img src=x onerror=alert(1)&gt;.csv" in dom and "<img" not in dom
        page = pages.read(outbox)
        assert [os.path.basename(pages.target(outbox, link)) for link in page.links] == [b"report.html"]
        assert pages.dead_links(outbox, page) == []
        report = _chromium(tmp_path, f"{outbox.as_uri()}/{page.links[0]}")
        assert report.returncode == 0 and 'id="fig-' in report.stdout  # the link opens the report
    finally:
        proc.terminate()
        proc.wait(30)
    assert pages.read(outbox).ids["state"] == "stopped"
