"""What ``emgpost run`` shows while it works: rich's live display on a terminal (a real pty, read back through a
VT100 emulator), one plain line per stage elsewhere, nothing with -q; and the typed reports behind the display."""

from __future__ import annotations

import io
import json
import os
import pty
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pyte
import pytest

from emgpost import events
from emgpost.jobs import progress
from emgpost.testing.bagfixtures import write_demo
from emgpost.testing.synth import experiment1_demo

from ..conftest import EXAMPLE, ROOT, live_host, read_terminal

PREFIX = progress.PREFIX
CSI = re.compile(rb"\x1b\[[0-9;?]*[A-Za-z]")
COLOUR = re.compile(rb"\x1b\[[0-9;]*(3[0-9]|9[0-7]|38;)[0-9;]*m")


def emgpost_cmd() -> list[str]:
    return [sys.executable, "-c", "from emgpost.app.cli import console; console()"]


def through_pty(cmd: list[str], *, timeout: float = 300.0, **env: str) -> tuple[int, bytes, bytes]:
    """Run ``cmd`` with stderr on a pseudo-terminal (stdout a pipe); (exit status, stdout, what the terminal got)."""
    master, slave = pty.openpty()
    environ = {k: v for k, v in os.environ.items() if k not in ("NO_COLOR", "FORCE_COLOR")}
    environ.update({"TERM": "xterm", "COLUMNS": "120", **env})
    proc = subprocess.Popen(cmd, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, stderr=slave, cwd=ROOT, env=environ)
    os.close(slave)
    term = read_terminal(master, proc, timeout)
    os.close(master)
    out, _ = proc.communicate(timeout=60)
    return proc.returncode, out, term


def screen_of(term: bytes, columns: int) -> list[str]:
    """The lines a terminal of ``columns`` shows once it has been sent ``term`` (a tty turns \\n into \\r\\n)."""
    screen = pyte.Screen(columns, 40)
    pyte.ByteStream(screen).feed(term)
    return [line.rstrip() for line in screen.display if line.strip()]


def frames(term: bytes) -> list[str]:
    """Every state of the live line that was drawn, its escape sequences removed."""
    text = CSI.sub(b"", term).decode()
    return [f for line in text.split("\n") for f in line.split("\r") if f.strip()]


def big_csv(tmp_path: Path, n: int = 150_000) -> Path:
    """A 5 MB demonstration: long enough that reading it takes more than one chunk and samples.csv several blocks."""
    t = np.arange(n) / 5000.0
    x = 0.1 * np.sin(t)
    table = np.column_stack([t, x, 0.5 * x, np.full(n, 0.1), np.full(n, 0.5)])
    path = tmp_path / "big.csv"
    np.savetxt(path, table, fmt="%.6f", delimiter=",", header="t,x,y,z,sigma", comments="")
    return path


DRIVER = """
import sys, time
from emgpost import events
from emgpost.app import display, terminal
with terminal.sanitised_std(), display.progress(sys.stderr) as say:
    say("reading big.csv")
    for k in range(1, 5):
        events.report(k * 1_500_000, 6_000_000, "bytes")
        time.sleep(0.3)  # more than a refresh period: each report is drawn
    say("note: this one stays")
    print("a plugin's own line, \x1b[2J with a sequence", file=sys.stderr)  # above the display, escaped
    say("position: searching N")
    for k in range(1, 4):
        say.update(k / 4, f"position: searching N: {k} solves")
        time.sleep(0.3)  # more than a refresh period: each report is drawn
    say("exporting samples-csv")
    for k in (65_536, 131_072, 150_000):
        events.report(k, 150_000, "rows")
        time.sleep(0.3)  # more than a refresh period: each report is drawn
print("done")
"""


def test_the_live_display_shows_the_stage_the_bytes_and_the_rows_and_ends_cleanly() -> None:
    rc, out, term = through_pty([sys.executable, "-c", DRIVER], COLUMNS="100")
    assert rc == 0 and out == b"done\n", term[-500:]
    drawn = frames(term)
    assert any("reading big.csv" in f and "3.0 MB/6.0 MB" in f for f in drawn), drawn
    assert any("searching N: 2" in f and "50 %" in f for f in drawn), drawn
    assert any("exporting samples-csv" in f and "65,536 of 150,000 rows" in f for f in drawn), drawn
    assert any("150,000 of 150,000 rows" in f for f in drawn), drawn
    assert max(len(f) for f in drawn if f.startswith(PREFIX)) <= 100  # the live lines fit COLUMNS
    # what stays on the screen: the note and the final line, no leftover live line
    shown = screen_of(term, 100)
    assert shown[:2] == ["emgpost: note: this one stays", "a plugin's own line, \\x1b[2J with a sequence"], shown
    assert len(shown) == 3 and re.fullmatch(r"emgpost: done in \d+ s", shown[2]), shown
    assert COLOUR.search(term) is not None  # colours, where NO_COLOR is not set


def test_no_color_dumb_terminal_and_a_narrow_one() -> None:
    rc, _, term = through_pty([sys.executable, "-c", DRIVER], COLUMNS="100", NO_COLOR="1")
    assert rc == 0 and COLOUR.search(term) is None, term[:300]
    assert any("65,536 of 150,000 rows" in f for f in frames(term))  # still the live display, without colour
    rc, _, term = through_pty([sys.executable, "-c", DRIVER], COLUMNS="40")
    drawn = frames(term)
    assert rc == 0 and max(len(f) for f in drawn if f.startswith(PREFIX)) <= 40, drawn
    assert any(f.startswith("emgpost: exporting samples-csv") and f.endswith("44 %") for f in drawn), drawn
    rc, _, term = through_pty([sys.executable, "-c", DRIVER], TERM="dumb")
    assert rc == 0 and b"\x1b" not in term and b"\r" not in term.replace(b"\r\n", b"\n"), term[:300]
    assert term.replace(b"\r\n", b"\n").decode().splitlines() == [  # TERM=dumb: the plain lines, no fractions
        "emgpost: reading big.csv",
        "emgpost: note: this one stays",
        "a plugin's own line, \\x1b[2J with a sequence",
        "emgpost: position: searching N",
        "emgpost: exporting samples-csv",
    ]


def test_plain_lines_off_a_terminal_and_nothing_quiet() -> None:
    buf = io.StringIO()
    with progress.Line(buf) as say:
        say("read 3 samples")
        say.update(0.5, "position: searching N: 1 solves")
        say.update(None, "exporting samples-csv")
        say.event(events.Progress(3, 6, "rows"))
        events.report(10, 20, "bytes")  # nobody listens off a terminal
        say("note: kept")
    assert buf.getvalue() == "emgpost: read 3 samples\nemgpost: note: kept\n"
    quiet = io.StringIO()
    with progress.Line(quiet, quiet=True) as say:
        say("read 3 samples")
    assert quiet.getvalue() == "" and not progress.is_terminal(buf)
    assert (
        progress.search_fraction([(3, -1.0)]) is None and 0 < (progress.search_fraction([(3, -1.0), (6, 0.1)]) or 0) < 1
    )
    assert progress.duration(125) == "2 min 05 s" and progress.duration(7) == "7 s"
    assert events.Progress(5, 10, "rows").fraction == 0.5 and events.Progress(5, None, "files").fraction is None


def test_the_csv_reader_reports_the_bytes_it_has_read(tmp_path: Path) -> None:
    host = live_host()
    reader, exporter = host.registry.get("reader", "csv"), host.registry.get("exporter", "samples-csv")
    assert reader.capabilities.reports == ("bytes",) and exporter.capabilities.reports == ("rows",)
    src = big_csv(tmp_path)
    got: list[events.Progress] = []
    with events.listening(got.append):
        reader.read(src, {})
    size = src.stat().st_size
    assert len(got) >= 2 and all(p.unit == "bytes" and p.total == size for p in got), got
    assert [p.done for p in got] == sorted(p.done for p in got) and got[-1].done == size


@pytest.mark.parametrize(
    ("reader_name", "fmt", "name", "unit"),
    [
        ("rosbag", "ros1", "demo.bag", "messages"),  # rosbags' iterator: messages of the index's count
        ("rosbag", "ros2-mcap", "demo", "bytes"),  # the bulk read: the wanted chunks' bytes
        ("mcap", "mcap-ros1", "demo.mcap", "bytes"),  # the indexed read: how far into the file
    ],
)
def test_the_ros_readers_report_how_far_they_are(
    tmp_path: Path, reader_name: str, fmt: str, name: str, unit: str
) -> None:
    path = write_demo(experiment1_demo(duration=4.0, rate=100.0, seed=2), tmp_path / name, fmt)
    got: list[events.Progress] = []
    with events.listening(got.append):
        live_host().registry.get("reader", reader_name).read(path, {})
    mine = [p for p in got if p.unit == unit]
    assert mine and mine[-1].done == mine[-1].total and [p.done for p in mine] == sorted(p.done for p in mine), got
    if fmt == "mcap-ros1":
        assert mine[-1].total == path.stat().st_size


def test_run_on_a_pipe_is_one_line_per_stage(tmp_path: Path) -> None:
    src = big_csv(tmp_path)
    proc = subprocess.run(
        [*emgpost_cmd(), "run", str(src), "--out", str(tmp_path / "o"), "-e", "samples-csv"],
        capture_output=True,
        timeout=300,
        cwd=ROOT,
    )
    assert proc.returncode == 0, proc.stderr[-500:]
    lines = proc.stderr.decode().splitlines()
    assert b"\r" not in proc.stderr and b"\x1b" not in proc.stderr and all(ln.startswith("emgpost: ") for ln in lines)
    assert lines[0] == "emgpost: read 150000 samples over 30.00 s from big.csv (csv)", lines
    assert lines[-1] == "emgpost: exported samples-csv: samples.csv, samples.meta.json", lines
    assert not any("rows" in ln or "bytes" in ln or "%" in ln for ln in lines), lines  # no fractions off a terminal


def test_run_on_a_terminal_shows_the_bytes_the_rows_and_a_final_line(tmp_path: Path) -> None:
    src = big_csv(tmp_path)
    rc, out, term = through_pty([*emgpost_cmd(), "run", str(src), "--out", str(tmp_path / "o"), "-e", "samples-csv"])
    assert rc == 0 and b"(verified)" in out, term[-500:]
    drawn = frames(term)
    size = f"{src.stat().st_size / 1e6:.1f} MB"
    read = [m.group(1) for f in drawn if "reading big.csv" in f and (m := re.search(rf"(\d\.\d MB)/{size}", f))]
    assert size in read and len(set(read)) >= 2, drawn  # the bytes read before all of them
    assert any("exporting samples-csv" in f and "150,000 of 150,000 rows" in f for f in drawn), drawn
    assert any("position: searching N" in f for f in drawn), drawn
    shown = screen_of(term, 120)
    assert len(shown) == 1 and re.fullmatch(r"emgpost: done in \d+ s", shown[0]), shown


def test_run_on_a_terminal_quiet_and_json(tmp_path: Path) -> None:
    rc, out, term = through_pty([*emgpost_cmd(), "run", str(EXAMPLE), "--out", str(tmp_path / "a"), "-q", "--json"])
    assert rc == 0 and term == b"", term  # -q: nothing on the terminal
    doc = json.loads(out)
    assert doc["verified"] is True and doc["N"] >= 3 and doc["out"] == str(tmp_path / "a")
    assert {"J", "J1", "J2", "worst_margin_m", "outputs", "timing_s", "input", "lambda", "mu_s4"} <= set(doc)
    assert "manifest.json" in doc["outputs"] and doc["smoothing_source"] == "default"


def test_a_failed_run_says_where_it_stopped(tmp_path: Path) -> None:
    bad = tmp_path / "bad.csv"
    bad.write_text("t,x,y,z,sigma\n0,0,0,0,0.5\n1,0,0,0,0.5\n0.5,0,0,0,0.5\n" + "2,0,0,0,0.5\n" * 3)
    rc, _, term = through_pty([*emgpost_cmd(), "run", str(bad), "--out", str(tmp_path / "o")])
    shown = screen_of(term, 400)
    assert rc == 2 and shown[0].startswith("emgpost: stopped after ") and "while reading bad.csv" in shown[0], shown
    assert len(shown) == 2 and "bad.csv" in shown[1] and "line" in shown[1], shown  # then the one-line error
