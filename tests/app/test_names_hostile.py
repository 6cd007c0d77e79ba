"""Long and non-UTF-8 names are legal and never become an internal error."""

from __future__ import annotations

import os
import shutil
from pathlib import Path

import pytest

from emgpost import atomic
from emgpost.app import cli, service
from emgpost.job import JobOptions
from emgpost.jobs import config
from emgpost.jobs.plugins import Host

from ..conftest import EXAMPLE, short_csv


def test_fit_name_keeps_short_names_and_cuts_long_ones_apart() -> None:
    assert atomic.fit_name("demo.csv") == "demo.csv"
    a, b = atomic.fit_name("é" * 200 + "a"), atomic.fit_name("é" * 200 + "b")
    assert a != b and max(len(os.fsencode(a)), len(os.fsencode(b))) <= atomic.NAME_MAX
    assert a.startswith("é" * 10) and a.encode("utf-8")  # cut on a character boundary: still UTF-8
    assert len(os.fsencode(atomic.fit_name("x" * 250, 20))) <= atomic.NAME_MAX - 20
    prefix = atomic.temp_prefix("x" * 255, ".job", "12345")
    assert len(os.fsencode(prefix)) + 8 + 4 <= atomic.NAME_MAX and prefix.endswith(".12345.")


@pytest.mark.parametrize("length", [248, 251])
def test_run_and_batch_take_an_input_stem_near_name_max(tmp_path: Path, length: int) -> None:
    src = tmp_path / "in"
    src.mkdir()
    p = short_csv(src / ("x" * length + ".csv"), 1)
    assert cli.main(["run", str(p), "--out", str(tmp_path / "r"), "-q", "-e", "spline-json", "-e", "urscript"]) == 0
    assert (tmp_path / "r" / "manifest.json").is_file()
    out = tmp_path / "b"
    assert cli.main(["batch", str(src), "--out", str(out), "-q", "-j", "1", "-e", "spline-json"]) == 0
    assert (out / ("x" * length) / "manifest.json").is_file()
    # an --out whose own name is at the limit: the staging and swap names beside it are cut, not refused
    deep = tmp_path / ("o" * 255)
    assert cli.main(["run", str(p), "--out", str(deep), "-q", "-e", "spline-json"]) == 0
    assert cli.main(["run", str(p), "--out", str(deep), "-q", "-e", "spline-json"]) == 0  # replaced: the swap
    assert sorted(q.name for q in tmp_path.iterdir() if q.name.startswith(".")) == []


@pytest.mark.parametrize("command", ["run", "batch", "watch"])
def test_an_out_name_past_name_max_is_one_line(
    tmp_path: Path, command: str, capsys: pytest.CaptureFixture[str]
) -> None:
    src = tmp_path / "in"
    src.mkdir()
    short_csv(src / "d.csv", 1)
    what = str(src / "d.csv") if command == "run" else str(src)
    assert cli.main([command, what, "--out", str(tmp_path / ("y" * 300)), "-q"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "300 bytes" in err[0] and "shorter --out" in err[0], err


def test_watch_names_near_name_max(tmp_path: Path, host: Host) -> None:
    inbox, outbox = tmp_path / "in", tmp_path / "out"
    inbox.mkdir()
    name = "z" * 251 + ".csv"
    cfg = config.JobConfig(options=JobOptions(exporters=("spline-json",), report=False))
    with (tmp_path / "log").open("w") as log:
        s = service.Service(inbox, outbox, cfg, host, settle=0.0, log=log)
        try:
            short_csv(inbox / name, 1)
            s.poll_once()
            s.poll_once()
            short_csv(inbox / name, 2)  # another content under the same name: a second output, a second done/ entry
            s.poll_once()
            s.poll_once()
        finally:
            s.close()
    outs = sorted(p for p in outbox.iterdir() if (p / "manifest.json").is_file())
    assert len(outs) == 2 and all(len(os.fsencode(p.name)) <= atomic.NAME_MAX for p in outs)
    done = sorted((inbox / "done").iterdir())
    assert len(done) == 2 and all(p.suffix == ".csv" for p in done)


def test_a_file_name_that_is_not_utf8_converts_with_the_report(tmp_path: Path) -> None:
    raw = os.path.join(os.fsencode(tmp_path), b"bad\xff name.csv")
    shutil.copy(EXAMPLE, raw)
    path = Path(os.fsdecode(raw))
    out = tmp_path / "o"
    assert cli.main(["run", str(path), "--out", str(out), "-q", "-e", "report", "-e", "spline-json"]) == 0
    for f in out.iterdir():
        if f.suffix in (".html", ".json"):
            f.read_bytes().decode("utf-8")  # every text output is valid UTF-8
    assert "bad? name.csv" in (out / "report.html").read_text(encoding="utf-8")
    assert cli.main(["batch", str(tmp_path), "--out", str(tmp_path / "b"), "-q", "-j", "1"]) == 0


@pytest.mark.parametrize("kind", ["fifo", "folder", "missing"])
def test_a_companion_that_is_not_a_file_says_what_it_is(
    tmp_path: Path, kind: str, capsys: pytest.CaptureFixture[str]
) -> None:
    shutil.copy(EXAMPLE, tmp_path / "demo.csv")
    comp = tmp_path / "c.csv"
    if kind == "fifo":
        os.mkfifo(comp)
    elif kind == "folder":
        comp.mkdir()
    argv = ["run", str(tmp_path / "demo.csv"), "--out", str(tmp_path / "o"), "--reader-option", "emg=c.csv"]
    assert cli.main(argv) == 2  # a FIFO is never opened (that would block)
    err = capsys.readouterr().err.strip().splitlines()
    expected = {
        "fifo": "is a FIFO, not a regular file",
        "folder": "is a folder, not a file",
        "missing": "does not exist",
    }
    assert len(err) == 1 and "demo.csv" in err[0] and expected[kind] in err[0], err


def test_a_zombie_holds_no_staging_folder(tmp_path: Path) -> None:
    """A killed worker whose new parent does not reap it stays a zombie; its staging folder is stale all the same."""
    import subprocess
    import sys
    import time

    from emgpost.app import batch

    def state(pid: int) -> bytes:
        return Path(f"/proc/{pid}/stat").read_bytes().rpartition(b")")[2].split()[0]

    child = subprocess.Popen([sys.executable, "-c", "pass"])
    deadline = time.monotonic() + 30
    while state(child.pid) != b"Z":
        assert time.monotonic() < deadline
        time.sleep(0.01)
    stale = tmp_path / f".demo.{child.pid}.abcd1234.job"
    stale.mkdir()
    live = tmp_path / f".demo.{os.getpid()}.abcd1234.job"
    live.mkdir()
    assert batch.clean_stale(tmp_path) == [stale] and not stale.exists() and live.exists()
    child.wait()
