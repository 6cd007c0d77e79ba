"""Batch conversion, the watched folder and the reports."""

from __future__ import annotations

import contextlib
import json
import os
import random
import re
import shutil
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path
from xml.etree import ElementTree

import numpy as np
import pytest

from emgpost.app import batch, cli, outplan, service
from emgpost.app.inbox import LOCK_FILE
from emgpost.errors import UsageError
from emgpost.job import JobOptions
from emgpost.jobs import config, manifest, pipeline
from emgpost.jobs.plugins import Host
from emgpost.testing.bagfixtures import write_demo
from emgpost.testing.synth import SyntheticDemo, experiment1_demo, write_csv

from ..conftest import EXAMPLE, short_csv, wait_for

BAD_CSV = "t,x,z\n0,1,2\n0.1,1,2\n"


def bundled_demo() -> SyntheticDemo:
    """The bundled example as a SyntheticDemo, so it can be written in every bag format."""
    lines = [line for line in EXAMPLE.read_text().splitlines() if line and not line.startswith("#")]
    cols = lines[0].split(",")
    data = np.loadtxt(lines[1:], delimiter=",", ndmin=2)
    t, sigma = data[:, cols.index("t")], data[:, cols.index("sigma")]
    q = data[:, [cols.index(a) for a in "xyz"]]
    return SyntheticDemo(t=t - t[0], q=q, q_ref=q, sigma=sigma, welding_times=np.array([]))


def complete(out: Path) -> bool:
    rec = batch.read_record(out)
    return bool(rec) and batch.is_current(out, rec["input_sha256"], rec["config_sha256"])


# ------------------------------------------------------------------ reports


def check_report_html(path: Path) -> str:
    text = path.read_text(encoding="utf-8")
    assert text.startswith("<!DOCTYPE html>") and text.rstrip().endswith("</html>")
    for fig in ("path", "kinematics", "stiffness", "margins"):
        assert f'id="fig-{fig}"' in text
    # static: nothing is fetched from anywhere
    assert not re.search(r"<(script|link|img|iframe)\b", text)
    assert not re.search(r"\s(src|href)\s*=", text)  # matplotlib's markers are xlink:href="#…" inside the same figure
    assert not re.search(r'href="(?!#)', text)
    assert set(re.findall(r"https?://[^\"' ]+", text)) <= {"http://www.w3.org/2000/svg", "http://www.w3.org/1999/xlink"}
    assert '<table id="table-ii">' in text and '<table id="table-iii">' in text and "worst margin" in text
    for svg in re.findall(r"<svg .*?</svg>", text, re.DOTALL):  # every figure is well-formed SVG
        root = ElementTree.fromstring(svg)
        assert root.tag == "{http://www.w3.org/2000/svg}svg" and len(list(root.iter())) > 50
    return text


FORMATS = {
    "csv": "demo.csv",
    "ros1": "demo_ros1.bag",
    "ros2-sqlite3": "demo_ros2",
    "ros2-mcap": "demo_ros2mcap",
    "mcap-json": "demo_json.mcap",
}


@pytest.fixture(scope="module")
def formats_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The bundled example in several formats, plus one bad file."""
    d = tmp_path_factory.mktemp("formats") / "in"
    d.mkdir()
    shutil.copy(EXAMPLE, d / FORMATS["csv"])
    demo = bundled_demo()
    for fmt, name in FORMATS.items():
        if fmt != "csv":
            write_demo(demo, d / name, fmt)
    (d / "broken.csv").write_text(BAD_CSV)
    return d


def test_batch_bundled_example_in_several_formats(
    formats_dir: Path, host: Host, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "out"
    rc = cli.main(["batch", str(formats_dir), "--out", str(out)])
    cap = capsys.readouterr()
    assert rc == 1  # one input failed
    assert re.search(r"^input\s+status\s+N\s+worst margin\s+time$", cap.out, re.MULTILINE)
    assert re.search(r"^broken\.csv\s+failed\s+-\s+-", cap.out, re.MULTILINE)
    assert "5 converted, 0 current (skipped), 1 failed" in cap.out
    assert re.search(r"failed: .*broken\.csv: InputError: .*missing column\(s\) y.* \[plugin csv\]", cap.err)
    assert "batch: 6 input(s)" in cap.err  # the progress bar's line
    ns = set()
    for name in FORMATS.values():
        stem = Path(name).stem if Path(name).suffix else name
        o = out / stem
        assert re.search(rf"^{re.escape(name)}\s+done\s+\d+\s+\d\.\d{{4}} mm\s+\d+\.\d\d s$", cap.out, re.MULTILINE), (
            cap.out
        )
        assert complete(o)
        assert {p.name for p in o.iterdir()} == {
            "manifest.json",
            "trajectory.json",
            "samples.csv",
            "samples.meta.json",
            "report.html",
            batch.BATCH_FILE,
        }
        ns.add(json.loads((o / "manifest.json").read_text())["search"]["N"])
        check_report_html(o / "report.html")
    assert len(ns) == 1  # the same demonstration in every format gives the same fit
    assert not (out / "broken").exists() and not [p for p in out.iterdir() if p.name.startswith(".")]
    # batch's report.html is the report exporter's: listed in the manifest like any output
    m = json.loads((out / "demo" / "manifest.json").read_text())
    assert "report" in m["options"]["exporters"] and "report.html" in [o["path"] for o in m["outputs"]]


def test_report_orientation_and_the_constraint_blocks(host: Host, tmp_path: Path) -> None:
    src = tmp_path / "quat.bag"  # the bag fixtures carry an orientation
    write_demo(experiment1_demo(duration=4.0, rate=50.0, seed=5), src, "ros1")
    res = pipeline.run(
        pipeline.Job(input=src, out=tmp_path / "o", options=pipeline.JobOptions(exporters=("report",))),
        host,
        progress=lambda _m: None,
    )
    assert res.manifest["orientation"]["fitted"]
    text = check_report_html(tmp_path / "o" / "report.html")
    assert 'id="fig-orientation"' in text and "orientation margins" in text
    assert "cylinder-radial" in text and "stop-ball" in text  # every block of the job's rows, by its label


# ------------------------------------------------------------------ batch


def test_batch_rerun_skips_current_outputs_and_redoes_changed(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    src = tmp_path / "in"
    src.mkdir()
    for k in range(3):
        short_csv(src / f"d{k}.csv", seed=k)
    out = tmp_path / "out"
    assert cli.main(["batch", str(src), "--out", str(out)]) == 0
    assert "3 converted" in capsys.readouterr().out
    stamps = {k: (out / f"d{k}" / "manifest.json").stat().st_mtime_ns for k in range(3)}
    assert cli.main(["batch", str(src), "--out", str(out)]) == 0
    cap = capsys.readouterr().out
    assert "0 converted, 3 current (skipped)" in cap and re.search(r"^d0\.csv\s+skipped\s+\d+", cap, re.MULTILINE)
    assert stamps == {k: (out / f"d{k}" / "manifest.json").stat().st_mtime_ns for k in range(3)}
    short_csv(src / "d1.csv", seed=11)  # new content
    (out / "d2" / "samples.csv").write_text("damaged\n")  # an output set that is no longer complete
    assert cli.main(["batch", str(src), "--out", str(out)]) == 0
    cap = capsys.readouterr().out
    assert "2 converted, 1 current" in cap and re.search(r"^d0\.csv\s+skipped", cap, re.MULTILINE)
    assert all(complete(out / f"d{k}") for k in range(3))
    # another config: everything again, and the old files of a different exporter set are gone
    job = tmp_path / "job.toml"
    job.write_text('exporters = ["spline-json"]\nreport = false\n')
    assert cli.main(["batch", str(src), "--out", str(out), "--config", str(job), "--rho-min", "0.004"]) == 0
    assert "3 converted" in capsys.readouterr().out
    assert {p.name for p in (out / "d0").iterdir()} == {"manifest.json", "trajectory.json", batch.BATCH_FILE}
    assert json.loads((out / "d0" / "manifest.json").read_text())["options"]["rho_min"] == 0.004
    assert cli.main(["batch", str(src), "--out", str(out), "--config", str(job), "--rho-min", "0.004"]) == 0
    assert "3 current" in capsys.readouterr().out
    assert cli.main(["batch", str(src), "--out", str(out), "--config", str(job), "--rho-min", "0.004", "--force"]) == 0
    assert "3 converted" in capsys.readouterr().out


def test_batch_parallel_workers(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    src = tmp_path / "in"
    src.mkdir()
    for k in range(3):
        short_csv(src / f"p{k}.csv", seed=20 + k)
    (src / "bad.csv").write_text(BAD_CSV)
    assert cli.main(["batch", str(src), "--out", str(tmp_path / "a"), "-j", "3"]) == 1
    cap = capsys.readouterr()
    assert "3 converted, 0 current (skipped), 1 failed" in cap.out and "bad.csv: InputError" in cap.err
    assert cli.main(["batch", str(src), "--out", str(tmp_path / "b"), "-j", "1", "--no-report"]) == 1
    capsys.readouterr()
    for k in range(3):
        a = json.loads((tmp_path / "a" / f"p{k}" / "manifest.json").read_text())
        b = json.loads((tmp_path / "b" / f"p{k}" / "manifest.json").read_text())
        assert a["search"]["N"] == b["search"]["N"] and a["cost"]["J"] == pytest.approx(b["cost"]["J"], rel=1e-9)


def test_batch_discovery(tmp_path: Path, host: Host) -> None:
    src = tmp_path / "in"
    (src / "sub").mkdir(parents=True)
    short_csv(src / "a.csv", 1)
    write_demo(experiment1_demo(duration=2.0, rate=50.0, seed=2), src / "a.bag", "ros1")  # same stem, other format
    short_csv(src / "sub" / "b.csv", 3)
    (src / "b.emg.csv").write_text("t,emg0\n")  # a companion of b.csv …
    short_csv(src / "b.csv", 4)
    (src / ".hidden.csv").write_text("x")
    (src / "c.csv.part").write_text("x")
    (src / "notes.txt").write_text("x")
    write_demo(experiment1_demo(duration=2.0, rate=50.0, seed=5), src / "bag2", "ros2-sqlite3")
    (src / "out").mkdir()
    short_csv(src / "out" / "old.csv", 6)  # the output folder inside DIR is not an input
    found = batch.discover(src, host, exclude=[src / "out"])
    assert [str(p.relative_to(src)) for p in found] == ["a.bag", "a.csv", "b.csv", "bag2", "sub/b.csv"]
    plan = outplan.plan_outputs(found, src, src / "out")
    assert {str(k.relative_to(src)): str(v.relative_to(src)) for k, v in plan.items()} == {
        "a.bag": "out/a_bag",
        "a.csv": "out/a_csv",
        "b.csv": "out/b",
        "bag2": "out/bag2",
        "sub/b.csv": "out/sub/b",
    }
    assert batch.companions_of(src / "b.csv") == [src / "b.emg.csv"]
    before = batch.content_sha(src / "b.csv")
    (src / "b.emg.csv").write_text("t,emg0\n0,1\n")
    assert batch.content_sha(src / "b.csv") != before  # a companion's change makes the outputs stale


def test_batch_usage_errors(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    (tmp_path / "empty").mkdir()
    assert cli.main(["batch", str(tmp_path / "empty"), "--out", str(tmp_path / "o")]) == 2
    assert "no inputs found (files ending in" in capsys.readouterr().err
    assert cli.main(["batch", str(tmp_path / "nope"), "--out", str(tmp_path / "o")]) == 2
    assert "not a directory" in capsys.readouterr().err
    short_csv(tmp_path / "empty" / "x.csv", 1)
    bad = tmp_path / "bad.toml"
    bad.write_text("search = 'slow'\n")
    assert cli.main(["batch", str(tmp_path / "empty"), "--out", str(tmp_path / "o"), "--config", str(bad)]) == 2
    assert "key 'search'" in capsys.readouterr().err
    for name, package in (("dask", "distributed"), ("ray", "ray")):
        try:
            __import__("dask.distributed" if name == "dask" else "ray")
            continue  # installed: nothing to check here
        except ImportError:
            pass
        assert cli.main(["batch", str(tmp_path / "empty"), "--out", str(tmp_path / "o"), "--executor", name]) == 2
        assert f"--executor {name} needs the '{package}' package" in capsys.readouterr().err


# ------------------------------------------------------------------ watch, in process


class Clock:
    def __init__(self) -> None:
        self.now = 1000.0

    def __call__(self) -> float:
        return self.now


@pytest.fixture
def svc(tmp_path: Path, host: Host) -> service.Service:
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
    yield s
    s.close()
    log.close()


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
    from emgpost.testing.synth_emg import write_demo_with_emg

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
    assert sorted(p.name for p in outbox.iterdir()) == [".emgpost-watch", "status.json", "x", "y"]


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
    assert sorted(p.name for p in svc.outbox.iterdir()) == [".emgpost-watch", "status.json"]
    monkeypatch.undo()
    tick(svc)
    assert [r.status for r in tick(svc)] == ["done"]


def test_service_run_stops_on_event(tmp_path: Path, host: Host) -> None:
    log = (tmp_path / "log.jsonl").open("w", encoding="utf-8")
    s = service.Service(
        tmp_path / "in",
        tmp_path / "out",
        config.JobConfig(options=JobOptions(report=False)),
        host,
        settle=0.05,
        poll_interval=0.02,
        log=log,
    )
    stop = threading.Event()
    (tmp_path / "in").mkdir()
    th = threading.Thread(target=s.run, args=(stop,), daemon=True)
    th.start()
    try:
        short_csv(tmp_path / "in" / "a.csv", 1)
        wait_for(lambda: (tmp_path / "in" / "done" / "a.csv").exists(), 20, "a.csv to be done")
    finally:
        stop.set()
        th.join(10)
        log.close()
    assert not th.is_alive() and complete(tmp_path / "out" / "a")
    assert json.loads((tmp_path / "out" / "status.json").read_text())["state"] == "stopped"


# ------------------------------------------------------------------ watch, as a process

WATCH = [sys.executable, "-c", "from emgpost.app.cli import console; console()", "watch"]


def start_watch(inbox: Path, outbox: Path, *extra: str) -> subprocess.Popen[bytes]:
    with (inbox.parent / "watch.stderr").open("ab") as err:
        return subprocess.Popen(
            [*WATCH, str(inbox), "--out", str(outbox), "--settle", "0.2", "--poll", "0.05", *extra],
            stdout=subprocess.DEVNULL,
            stderr=err,
        )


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
    assert sorted(p.name for p in outbox.iterdir()) == [".emgpost-watch", "a", "c", "status.json"]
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


def test_soak_sigkill_restarts(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """Producer drops valid, corrupt, slow and duplicated demos while the service is SIGKILLed and restarted."""
    rng = random.Random(int(os.environ.get("EMGPOST_SOAK_SEED", "8")))
    n_valid = int(os.environ.get("EMGPOST_SOAK_INPUTS", "20"))
    inbox, outbox, src = tmp_path / "inbox", tmp_path / "outbox", tmp_path / "src"
    inbox.mkdir()
    src.mkdir()
    payloads: list[tuple[str, bytes, str]] = []  # name, bytes, kind
    for k in range(n_valid):
        short_csv(src / f"v{k}.csv", seed=100 + k, duration=1.5)
        payloads.append((f"v{k}.csv", (src / f"v{k}.csv").read_bytes(), "valid"))
    corrupt = [
        BAD_CSV,
        "\x00\x01garbage\xff",
        "t,x,y,z,sigma\n0,0,0,0,0.5\n0,1,1,1,0.5\n0,2,2,2,0.5\n0,3,3,3,0.5\n0,3,3,3,nan\n",
    ]
    for k, text in enumerate(corrupt):
        payloads.append((f"bad{k}.csv", text.encode("utf-8", "surrogateescape"), "bad"))
    for k in rng.sample(range(n_valid), 3):
        payloads.append((f"dup{k}.csv", payloads[k][1], "duplicate"))
    rng.shuffle(payloads)
    dropped: list[str] = []

    def produce() -> None:
        for i, (name, data, _kind) in enumerate(payloads):
            mode = i % 3
            if mode == 0:  # atomic: write as .part, rename
                (inbox / f"{name}.part").write_bytes(data)
                os.rename(inbox / f"{name}.part", inbox / name)
            elif mode == 1:  # slowly, in place, in chunks closer together than the settle interval
                with (inbox / name).open("wb") as fh:
                    for j in range(0, len(data), max(1, len(data) // 4)):
                        fh.write(data[j : j + max(1, len(data) // 4)])
                        fh.flush()
                        time.sleep(0.03)
            else:
                (inbox / name).write_bytes(data)
            dropped.append(name)
            time.sleep(rng.uniform(0.02, 0.25))

    producer = threading.Thread(target=produce)
    t0 = time.monotonic()
    log = tmp_path / "watch.log"

    def count(event: str) -> int:
        try:
            return sum(json.loads(line)["event"] == event for line in log.read_text().splitlines() if line.strip())
        except (OSError, ValueError):
            return 0

    producer.start()
    kills = restarts = 0
    proc = start_watch(inbox, outbox, "--no-report", "--log", str(log))
    try:
        while producer.is_alive() or kills < 4:
            wait_for(
                lambda n=restarts: count("started") > n, 30, "the service to start"
            )  # kill it at work, not while importing
            time.sleep(rng.uniform(0.05, 0.9))
            proc.kill()
            proc.wait()
            kills += 1
            proc = start_watch(inbox, outbox, "--no-report", "--log", str(log))
            restarts += 1
            if time.monotonic() - t0 > 90:
                break
        producer.join()

        def settled() -> bool:
            left = [p for p in inbox.iterdir() if p.name not in ("processing", "done", "failed", LOCK_FILE)]
            return (
                not left
                and not list((inbox / "processing").iterdir())
                and json.loads((outbox / "status.json").read_text() or "{}").get("running") is None
            )

        wait_for(settled, 120, "the service to drain the inbox")
        wait_for(lambda: count("started") > restarts, 30, "the last service to start")  # before that SIGTERM just kills
    finally:
        proc.send_signal(signal.SIGTERM)
        proc.wait(timeout=30)
    assert proc.returncode == 0, (tmp_path / "watch.stderr").read_text()[-3000:]
    done = {p.name for p in (inbox / "done").iterdir()}
    failed = {p.name for p in (inbox / "failed").iterdir() if not p.name.endswith(".error.json")}
    errors = {p.name[: -len(".error.json")] for p in (inbox / "failed").glob("*.error.json")}
    kinds = {name: kind for name, _data, kind in payloads}
    lost = [n for n in dropped if n not in done and n not in failed]
    valid_content = {manifest.sha256_of(src / n) for n, _d, kind in payloads if kind == "valid"}
    per_content: dict[str, int] = {}
    partial = 0
    for d in outbox.iterdir():
        if d.name in (service.STATE_DIR, "status.json"):
            continue
        if d.name.startswith(".") or not complete(d):
            print(f"partial output: {d.name}: {sorted(p.name for p in d.rglob('*'))}")
            partial += 1
            continue
        sha = batch.read_record(d)["input_sha256"]
        per_content[sha] = per_content.get(sha, 0) + 1
    duplicated = sum(c - 1 for c in per_content.values())
    with capsys.disabled():  # the figures appear in every run's output, CI's included
        print(
            f"\nsoak: inputs {len(payloads)} ({n_valid} valid, {len(corrupt)} corrupt, 3 duplicated), kills {kills}, "
            f"restarts {restarts}, jobs cut short and requeued {count('recovered')}, lost {len(lost)}, duplicated {duplicated}, "
            f"partial {partial}, {time.monotonic() - t0:.1f} s"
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


def test_batch_on_a_local_dask_cluster(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """--executor dask (optional extra: dask[distributed]) on a local cluster; skipped when it is not installed."""
    pytest.importorskip("dask.distributed")
    src = tmp_path / "in"
    src.mkdir()
    for k in range(3):
        short_csv(src / f"k{k}.csv", seed=40 + k)
    (src / "bad.csv").write_text(BAD_CSV)
    assert (
        cli.main(["batch", str(src), "--out", str(tmp_path / "out"), "--executor", "dask", "-j", "2", "--no-report"])
        == 1
    )
    cap = capsys.readouterr()
    assert "3 converted, 0 current (skipped), 1 failed" in cap.out and "bad.csv: InputError" in cap.err
    assert all(complete(tmp_path / "out" / f"k{k}") for k in range(3))
    assert cli.main(["batch", str(src), "--out", str(tmp_path / "out"), "--executor", "dask", "--no-report"]) == 1
    assert "0 converted, 3 current (skipped), 1 failed" in capsys.readouterr().out
