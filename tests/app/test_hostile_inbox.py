"""A hostile inbox: FIFOs, /dev/zero, symlinks out, slow writers, name
collisions, symlink loops, a second watcher, a killed batch parent, transient failures, a disk that is really full.

Every subprocess runs under a timeout, so a hang is a failure, never a stuck test run.
"""

from __future__ import annotations

import contextlib
import errno
import json
import os
import re
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from emgpost.app import batch, service
from emgpost.app.inbox import LOCK_FILE
from emgpost.job import JobOptions
from emgpost.jobs import config, inputs, pipeline
from emgpost.jobs.plugins import Host
from emgpost.testing.bagfixtures import write_demo
from emgpost.testing.synth import experiment1_demo, write_csv

from .. import bombs
from ..conftest import EXAMPLE, short_csv
from ..hostile_figures import FIGURES, NOTES

CLI = [sys.executable, "-c", "from emgpost.app.cli import console; console()"]
SECRET = "TOP-SECRET-FIRST-LINE"
INJECTION = 'd\n  textmsg("INJECTED")\n  # x.csv'  # a file name that once wrote live URScript and CSV rows

pytestmark = pytest.mark.skipif(not sys.platform.startswith("linux"), reason="FIFOs, /dev/zero and prctl: Linux")


_LONG: dict[str, bytes] = {}


def long_csv(tmp_path: Path) -> Path:
    """A demonstration whose job takes several seconds (generated once per session)."""
    p = tmp_path / "long-source.csv"
    if "data" not in _LONG:
        write_csv(experiment1_demo(duration=600.0, rate=200.0, seed=9), p)  # seconds of fit, well past a 1 s limit
        _LONG["data"] = p.read_bytes()
    elif not p.exists():
        p.write_bytes(_LONG["data"])
    return p


def complete(out: Path) -> bool:
    rec = batch.read_record(out)
    return bool(rec) and batch.is_current(out, rec["input_sha256"], rec["config_sha256"])


def secret(tmp_path: Path) -> Path:
    p = tmp_path / "outside" / "secret.csv"
    p.parent.mkdir(exist_ok=True)
    p.write_text(f"{SECRET},x,y\n1,2,3\n")
    return p


def leaks(*roots: Path) -> list[Path]:
    """Files under ``roots`` (error JSON, logs, status, outputs) that hold the outside file's content.

    A refused hard link filed in failed/ is the outside file itself (same inode, same permissions), not a copy."""
    found = []
    for root in roots:
        for top, _dirs, files in os.walk(root):
            for n in files:
                p = Path(top) / n
                if os.path.islink(p) or not p.is_file() or os.stat(p).st_nlink > 1:
                    continue
                if SECRET.encode() in p.read_bytes():
                    found.append(p)
    FIGURES["leaks"] += len(found)
    return found


def run(args: list[str], timeout: float, env: dict[str, str] | None = None) -> subprocess.CompletedProcess[str]:
    try:
        return subprocess.run(
            [*CLI, *args],
            capture_output=True,
            text=True,
            timeout=timeout,
            check=False,
            env=None if env is None else {**os.environ, **env},
        )
    except subprocess.TimeoutExpired:
        FIGURES["hangs"] += 1
        raise


def wait_for(cond, timeout: float, what: str) -> None:
    deadline = time.monotonic() + timeout
    while not cond():
        if time.monotonic() > deadline:
            FIGURES["hangs"] += 1
            raise AssertionError(f"timed out waiting for {what}")
        time.sleep(0.05)


def children(pid: int) -> list[int]:
    out = []
    for d in Path("/proc").iterdir():
        if d.name.isdigit():
            try:
                fields = (d / "stat").read_text().rsplit(")", 1)[1].split()
            except OSError:
                continue
            if int(fields[1]) == pid and fields[0] != "Z":
                out.append(int(d.name))
    return out


def alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"


# ------------------------------------------------------------------ the helpers


def test_inputs_refuse_without_opening(tmp_path: Path) -> None:
    d = tmp_path / "in"
    d.mkdir()
    os.mkfifo(d / "f.csv")
    os.symlink("/dev/zero", d / "zero.csv")
    os.symlink(secret(tmp_path), d / "out.csv")
    short_csv(d / "a.csv", 1)
    os.symlink("a.csv", d / "alias.csv")
    assert "FIFO" in inputs.refusal(d / "f.csv")
    assert "symlink" in inputs.refusal(d / "zero.csv", d, follow_inside=True)
    assert "leading out" in inputs.refusal(d / "out.csv", d, follow_inside=True)
    assert (
        inputs.refusal(d / "alias.csv", d, follow_inside=True) is None and inputs.refusal(d / "alias.csv") is not None
    )
    with pytest.raises(OSError):
        inputs.open_regular(d / "f.csv")  # O_NONBLOCK: returns at once instead of waiting for a writer
    assert inputs.sha256_of(d / "a.csv") == batch.manifest.sha256_of(d / "a.csv")
    # structurally complete inputs only
    (d / "half.csv").write_text("t,x\n0,1\n0.1,")
    assert "newline" in inputs.incomplete(d / "half.csv") and inputs.incomplete(d / "a.csv") is None
    demo = experiment1_demo(duration=2.0, rate=50.0, seed=2)
    write_demo(demo, d / "m.mcap", "mcap-json")
    write_demo(demo, d / "r.bag", "ros1")
    write_demo(demo, d / "bag2", "ros2-sqlite3")
    assert (
        inputs.incomplete(d / "m.mcap") is None
        and inputs.incomplete(d / "r.bag") is None
        and inputs.incomplete(d / "bag2") is None
    )
    (d / "m2.mcap").write_bytes((d / "m.mcap").read_bytes()[:-20])
    assert "footer" in inputs.incomplete(d / "m2.mcap")
    raw = bytearray((d / "r.bag").read_bytes())
    i = raw.index(b"index_pos=") + len(b"index_pos=")
    raw[i : i + 8] = bytes(8)
    (d / "r2.bag").write_bytes(raw)
    assert "index" in inputs.incomplete(d / "r2.bag")


# ------------------------------------------------------------------ batch


def test_batch_hostile_tree(tmp_path: Path) -> None:
    src, out = tmp_path / "in", tmp_path / "out"
    (src / "sub").mkdir(parents=True)
    short_csv(src / "a.csv", 1)
    short_csv(src / "a_csv.csv", 2)
    write_demo(experiment1_demo(duration=2.0, rate=50.0, seed=3), src / "a.mcap", "mcap-json")
    short_csv(src / "sub" / "b.csv", 4)
    os.symlink("..", src / "sub" / "loop")  # a symlink loop
    os.symlink(".", src / "self")
    os.symlink("a.csv", src / "alias.csv")  # the same real file twice
    os.mkfifo(src / "fifo.csv")
    os.symlink("/dev/zero", src / "zero.csv")
    os.symlink(secret(tmp_path), src / "outside.csv")
    valid = {"a.csv", "a_csv.csv", "a.mcap", "sub/b.csv"}
    # relative paths on purpose (the dask executor once failed every job of a relative folder)
    r = subprocess.run(
        [*CLI, "batch", "in", "--out", "out", "-j", "2", "--no-report"],
        cwd=tmp_path,
        capture_output=True,
        check=False,
        text=True,
        timeout=120,
    )
    assert r.returncode == 1, r.stderr
    assert "4 converted, 0 current (skipped), 3 failed" in r.stdout, r.stdout
    for name in ("fifo.csv", "zero.csv", "outside.csv"):
        assert re.search(rf"^{re.escape(name)}\s+failed", r.stdout, re.MULTILINE)
        assert f"failed: in/{name}: Refused" in r.stderr
    outs = sorted(p.name for p in out.iterdir() if p.is_dir() and not p.name.startswith("."))
    assert outs == ["a_csv", "a_csv-2", "a_mcap", "sub"] and complete(out / "sub" / "b")
    written = {batch.read_record(out / n)["input_name"] for n in outs if n != "sub"} | {"sub/b.csv"}
    assert written == valid  # one output folder per input, none lost
    FIGURES["lost"] += len(valid - written)
    assert not leaks(out) and SECRET not in r.stdout + r.stderr
    # a re-run converts nothing
    r = subprocess.run(
        [*CLI, "batch", "in", "--out", "out", "-j", "2", "--no-report"],
        cwd=tmp_path,
        capture_output=True,
        check=False,
        text=True,
        timeout=120,
    )
    assert "0 converted, 4 current (skipped), 3 failed" in r.stdout, r.stdout


def test_batch_into_its_own_folder_and_time_limit(tmp_path: Path) -> None:
    src = tmp_path / "in"
    src.mkdir()
    short_csv(src / "a.csv", 1)
    shutil.copy(long_csv(tmp_path), src / "long.csv")  # a job of several seconds
    # the paper's fixed λ makes the long demo's solve take seconds whatever the machine (the default μ is far quicker)
    r = run(
        [
            "batch",
            str(src),
            "--out",
            str(src),
            "--no-report",
            "--timeout",
            "1",
            "--lambda",
            "1e-5",
            "-e",
            "spline-json,samples-csv",
        ],
        120,
    )
    assert "1 converted, 0 current (skipped), 1 failed" in r.stdout, r.stdout + r.stderr
    assert "long.csv: JobTimeout" in r.stderr and complete(src / "a")
    assert not [
        p for p in src.iterdir() if p.name.startswith(".") and p.name.endswith(".job")
    ]  # the killed job's staging is gone
    r = run(
        [
            "batch",
            str(src),
            "--out",
            str(src),
            "--no-report",
            "--timeout",
            "1",
            "--lambda",
            "1e-5",
            "-e",
            "spline-json,samples-csv",
        ],
        120,
    )
    assert "0 converted, 1 current (skipped), 1 failed" in r.stdout, r.stdout  # its own outputs are not read back


def test_batch_workers_die_with_their_parent(tmp_path: Path) -> None:
    src = tmp_path / "in"
    src.mkdir()
    for k in range(2):
        shutil.copy(long_csv(tmp_path), src / f"long{k}.csv")
    proc = subprocess.Popen(
        [*CLI, "batch", str(src), "--out", str(tmp_path / "out"), "-j", "2", "--no-report"],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    try:
        wait_for(lambda: len(list((tmp_path / "out").glob(".long*.job"))) >= 2, 60, "two jobs to be running")
        workers = children(proc.pid)
        assert len(workers) >= 2
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(10)
        wait_for(lambda: not any(alive(w) for w in workers), 10, "the workers to die with their parent")
    finally:
        if proc.poll() is None:
            proc.kill()


@contextlib.contextmanager
def watching(inbox: Path, outbox: Path, log: Path, *args: str):
    """A ``watch`` subprocess; leaving the block sends SIGTERM, which must end it with 0; one still running is a hang."""
    proc = subprocess.Popen(
        [*CLI, "watch", str(inbox), "--out", str(outbox), "--poll", "0.05", "--no-report", "--log", str(log), *args],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    try:
        yield proc
        crashed = proc.poll() is not None  # it ended before it was asked to
        proc.send_signal(signal.SIGTERM)  # the first SIGTERM is obeyed
        code = proc.wait(timeout=30)
        FIGURES["crashes"] += crashed or code != 0
        assert code == 0 and not crashed
    finally:
        if proc.poll() is None:
            FIGURES["hangs"] += 1
            proc.kill()
            proc.wait(10)


# ------------------------------------------------------------------ a disk that is really full


@contextlib.contextmanager
def full_disk(where: Path):
    """``where`` on storage that refuses writes until the yielded ``free()`` is called.

    A small tmpfs filled to the last block gives the real ENOSPC where mounting is allowed (root in a
    container); elsewhere (or with EMGPOST_TEST_NO_TMPFS=1) a file-size rlimit on the watcher (raised again with ``prlimit``) gives EFBIG
    from the same write calls. Either way nothing is faked in emgpost's process."""
    where.mkdir()
    mounted = False
    if os.geteuid() == 0 and shutil.which("mount") and not os.environ.get("EMGPOST_TEST_NO_TMPFS"):
        mounted = (
            subprocess.run(
                ["mount", "-t", "tmpfs", "-o", "size=8m,mode=0755", "tmpfs", str(where)],
                capture_output=True,
                check=False,
            ).returncode
            == 0
        )
    state: dict[str, object] = {"mounted": mounted, "pid": None}

    def fill() -> None:
        if mounted:  # unbuffered, so the last partial block is written too
            for name, block in (("filler", 65536), ("filler-tail", 512)):
                with contextlib.suppress(OSError), (where / name).open("wb", buffering=0) as fh:
                    while True:
                        fh.write(b"\0" * block)

    def free() -> None:
        if mounted:
            for n in ("filler", "filler-tail"):
                (where / n).unlink(missing_ok=True)
        else:
            import resource

            todo, unlimited = [int(state["pid"])], (resource.RLIM_INFINITY, resource.RLIM_INFINITY)
            while todo:  # the watcher and its worker processes
                pid = todo.pop()
                with contextlib.suppress(ProcessLookupError):
                    resource.prlimit(pid, resource.RLIMIT_FSIZE, unlimited)
                todo += children(pid)

    def limit() -> None:  # preexec_fn of the watcher where no tmpfs could be mounted
        if not mounted:
            import resource

            resource.setrlimit(resource.RLIMIT_FSIZE, (2048, resource.RLIM_INFINITY))

    state.update(fill=fill, free=free, limit=limit)
    try:
        yield state
    finally:
        if mounted:
            subprocess.run(["umount", "-l", str(where)], capture_output=True, check=False)


def test_watch_retries_a_full_disk(tmp_path: Path) -> None:
    """The outbox's storage refuses writes: the job goes back to the inbox (never failed/, never remembered), and
    once space is freed the same file is converted, once, by the same watcher."""
    inbox, log = tmp_path / "inbox", tmp_path / "watch.log"
    inbox.mkdir()
    with full_disk(tmp_path / "disk") as disk:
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
                preexec_fn=disk["limit"],
            )
        disk["pid"] = proc.pid
        try:
            wait_for(lambda: log.exists() and '"started"' in log.read_text(), 30, "start")
            disk["fill"]()
            short_csv(inbox / "a.csv", 11)
            wait_for(lambda: '"retry"' in log.read_text(), 60, "a retry after the disk-full failure")
            assert not (inbox / "failed" / "a.csv").exists() and not (inbox / "done" / "a.csv").exists()
            disk["free"]()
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
        NOTES["disk full retried until freed"] = "ENOSPC (tmpfs)" if disk["mounted"] else "EFBIG (rlimit)"


# ------------------------------------------------------------------ watch


def rss_mb(pid: int) -> float:
    """The high-water RSS of ``pid`` and of its children now alive, in MB (0 for a process gone)."""
    peak = 0.0
    for p in (pid, *children(pid)):
        with contextlib.suppress(OSError):
            for line in Path(f"/proc/{p}/status").read_text().splitlines():
                if line.startswith("VmHWM:"):
                    peak = max(peak, int(line.split()[1]) / 1024)
    FIGURES["rss_mb"] = max(FIGURES["rss_mb"], peak)
    return peak


def test_watch_refuses_a_bomb_and_goes_on(tmp_path: Path) -> None:
    """Issue 23, item 5: a 180 KB MCAP whose unindexed chunk declares 3.1 GB is refused; the service goes on."""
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


class Clock:
    def __init__(self) -> None:
        self.now = 1000.0

    def __call__(self) -> float:
        return self.now


def test_watch_retries_transient_failures(tmp_path: Path, host: Host, monkeypatch: pytest.MonkeyPatch) -> None:
    log = (tmp_path / "log.jsonl").open("w", encoding="utf-8")
    s = service.Service(
        tmp_path / "inbox",
        tmp_path / "outbox",
        config.JobConfig(options=JobOptions(report=False)),
        host,
        settle=1.0,
        log=log,
        clock=Clock(),
        backoff=5.0,
    )
    try:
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
    finally:
        s.close()
        log.close()
    evs = [json.loads(line) for line in (tmp_path / "log.jsonl").read_text().splitlines()]
    assert [e["attempt"] for e in evs if e["event"] == "retry"] == [1]


def test_watch_content_changed_after_it_was_taken(tmp_path: Path, host: Host) -> None:
    log = (tmp_path / "log.jsonl").open("w", encoding="utf-8")
    s = service.Service(
        tmp_path / "inbox",
        tmp_path / "outbox",
        config.JobConfig(options=JobOptions(report=False)),
        host,
        settle=1.0,
        log=log,
        clock=Clock(),
    )
    try:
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
    finally:
        s.close()
        log.close()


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


def test_batch_dask_relative_folder(tmp_path: Path) -> None:
    pytest.importorskip("dask.distributed")
    (tmp_path / "in").mkdir()
    short_csv(tmp_path / "in" / "k.csv", 40)
    r = subprocess.run(
        [*CLI, "batch", "in", "--out", "out", "--executor", "dask", "--no-report"],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
    )
    assert r.returncode == 0 and "1 converted" in r.stdout, r.stdout + r.stderr
    assert complete(tmp_path / "out" / "k")


def test_watch_refuses_symlinked_areas(tmp_path: Path, host: Host) -> None:
    inbox = tmp_path / "inbox"
    inbox.mkdir()
    (tmp_path / "elsewhere").mkdir()
    os.symlink(tmp_path / "elsewhere", inbox / "failed")
    with (tmp_path / "log.jsonl").open("w", encoding="utf-8") as log:
        s = service.Service(
            inbox, tmp_path / "outbox", config.JobConfig(options=JobOptions(report=False)), host, settle=1.0, log=log
        )
        with pytest.raises(service.UsageError, match="not a symlink"):
            s.start()
        s.close()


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


# ------------------------------------------------------------------ a Dask cluster over TLS

SCHEDULER = """
import sys
from distributed import LocalCluster
from distributed.security import Security
d = sys.argv[1]
pem, key = f"{d}/node.pem", f"{d}/node.key"
sec = Security(tls_ca_file=f"{d}/ca.pem", tls_scheduler_cert=pem, tls_scheduler_key=key, tls_worker_cert=pem, tls_worker_key=key,
               tls_client_cert=pem, tls_client_key=key, require_encryption=True)
cluster = LocalCluster(n_workers=1, threads_per_worker=1, processes=True, protocol="tls", host="127.0.0.1", security=sec,
                       dashboard_address=None)
print(cluster.scheduler_address, flush=True)
sys.stdin.read()
cluster.close()
"""


def _pki(d: Path) -> None:
    """A throwaway CA and one node certificate it signed (openssl), plus a CA that signed nothing here."""

    def ssl(*args: str) -> None:
        subprocess.run(["openssl", *args], cwd=d, capture_output=True, check=True, timeout=60)

    ssl(
        "req",
        "-x509",
        "-newkey",
        "rsa:2048",
        "-nodes",
        "-keyout",
        "ca.key",
        "-out",
        "ca.pem",
        "-days",
        "1",
        "-subj",
        "/CN=emgpost-test-ca",
    )
    ssl(
        "req",
        "-x509",
        "-newkey",
        "rsa:2048",
        "-nodes",
        "-keyout",
        "other.key",
        "-out",
        "other.pem",
        "-days",
        "1",
        "-subj",
        "/CN=other",
    )
    ssl("req", "-newkey", "rsa:2048", "-nodes", "-keyout", "node.key", "-out", "node.csr", "-subj", "/CN=localhost")
    (d / "san.ext").write_text("subjectAltName=DNS:localhost,IP:127.0.0.1\n")
    ssl(
        "x509",
        "-req",
        "-in",
        "node.csr",
        "-CA",
        "ca.pem",
        "-CAkey",
        "ca.key",
        "-CAcreateserial",
        "-out",
        "node.pem",
        "-days",
        "1",
        "-extfile",
        "san.ext",
    )


def test_batch_dask_over_tls(tmp_path: Path) -> None:
    """batch --executor dask --address tls://… with --tls-* reaches a real TLS-only scheduler; a tls:// address without
    them, a CA that did not sign the scheduler, and TLS options without a dask address are clean exit-2 errors."""
    pytest.importorskip("dask.distributed")
    if not shutil.which("openssl"):
        pytest.skip("openssl is needed to make the test certificates")
    pki = tmp_path / "pki"
    pki.mkdir()
    _pki(pki)
    (tmp_path / "in").mkdir()
    short_csv(tmp_path / "in" / "t.csv", 41)
    base = ["batch", str(tmp_path / "in"), "--no-report"]
    r = run([*base, "--out", str(tmp_path / "o0"), "--tls-ca-file", str(pki / "ca.pem")], 60)
    assert r.returncode == 2 and "--executor dask with --address tls://" in r.stderr and "Traceback" not in r.stderr, (
        r.stderr
    )
    with subprocess.Popen(
        [sys.executable, "-c", SCHEDULER, str(pki)],
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        stderr=subprocess.DEVNULL,
        text=True,
    ) as sched:
        try:
            assert sched.stdout is not None
            address = sched.stdout.readline().strip()
            assert address.startswith("tls://"), address
            dask = ["--executor", "dask", "--address", address]
            r = run([*base, "--out", str(tmp_path / "o1"), *dask], 90)
            assert r.returncode == 2 and "needs --tls-ca-file" in r.stderr and "Traceback" not in r.stderr, r.stderr
            r = run(
                [
                    *base,
                    "--out",
                    str(tmp_path / "o2"),
                    *dask,
                    "--tls-ca-file",
                    str(pki / "other.pem"),
                    "--tls-cert",
                    str(pki / "other.pem"),
                    "--tls-key",
                    str(pki / "other.key"),
                ],
                120,
                env={"DASK_DISTRIBUTED__COMM__TIMEOUTS__CONNECT": "3s"},
            )  # the handshake fails; do not wait 30 s
            assert r.returncode == 2 and "could not connect" in r.stderr and "Traceback" not in r.stderr, r.stderr
            assert not (tmp_path / "o2" / "t").exists()
            r = run(
                [
                    *base,
                    "--out",
                    str(tmp_path / "o3"),
                    *dask,
                    "--tls-ca-file",
                    str(pki / "ca.pem"),
                    "--tls-cert",
                    str(pki / "node.pem"),
                    "--tls-key",
                    str(pki / "node.key"),
                ],
                120,
            )
            assert r.returncode == 0 and "1 converted" in r.stdout, r.stdout + r.stderr
            assert complete(tmp_path / "o3" / "t")
        finally:
            if sched.stdin:
                sched.stdin.close()
            try:
                sched.wait(30)
            except subprocess.TimeoutExpired:
                sched.kill()
