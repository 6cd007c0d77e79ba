"""The progress line of ``emgpost run``: redrawn with \\r and an ETA on a terminal, plain lines elsewhere, nothing with -q."""

from __future__ import annotations

import io
import json
import os
import pty
import subprocess
import sys
from pathlib import Path

from emgpost.jobs import progress

from ..conftest import EXAMPLE, ROOT, read_terminal


def emgpost_cmd() -> list[str]:
    return [sys.executable, "-c", "from emgpost.app.cli import console; console()"]


def through_pty(cmd: list[str], *, timeout: float = 300.0) -> tuple[int, bytes, bytes]:
    """Run ``cmd`` with stderr on a pseudo-terminal (stdout a pipe); (exit status, stdout, what the terminal got)."""
    master, slave = pty.openpty()
    env = {**os.environ, "TERM": "xterm", "COLUMNS": "200"}
    proc = subprocess.Popen(cmd, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, stderr=slave, cwd=ROOT, env=env)
    os.close(slave)
    term = read_terminal(master, proc, timeout)
    os.close(master)
    out, _ = proc.communicate(timeout=60)
    return proc.returncode, out, term


DRIVER = """
import sys, time
from emgpost.jobs import progress
with progress.Line(sys.stderr, delay=0.2, interval=0.05) as say:
    assert say.tty
    say("position: searching N")
    for k in range(1, 6):
        time.sleep(0.1)
        say.update(k / 10)
    say("note: this one stays")
    say("exporting samples-csv")
    time.sleep(0.4)
print("done")
"""


def test_line_is_redrawn_with_an_eta_on_a_terminal_and_cleared() -> None:
    rc, out, term = through_pty([sys.executable, "-c", DRIVER])
    assert rc == 0 and out == b"done\n", term
    text = term.decode()
    assert "\n" not in text.replace("\r\n", "\n").replace("emgpost: note: this one stays\n", ""), (
        text
    )  # one line, redrawn
    frames = [f for f in text.replace("\r\n", "\n").split("\r") if f.strip()]
    with_eta = [f for f in frames if "position: searching N" in f and "ETA" in f]
    assert len(with_eta) >= 2 and any(" %" in f and "ETA 0 s" not in f for f in with_eta), frames
    assert any("exporting samples-csv" in f and "ETA unknown" in f for f in frames), frames  # no fraction: elapsed only
    assert "emgpost: note: this one stays" in text  # notes stay above the line
    last = text.rsplit("\r", 2)
    assert last[-1] == "" and last[-2].strip() == "", repr(text[-200:])  # cleared at the end: blanks between two \r


def test_line_text_and_eta_with_a_clock() -> None:
    now = [0.0]
    buf = io.StringIO()
    line = progress.Line(buf, tty=True, delay=1.0, interval=0, clock=lambda: now[0], width=200)
    line("solving")
    assert line.text() == "emgpost: solving"  # younger than the delay: the message only
    now[0] = 4.0
    line.update(0.25)
    assert "[#####" in line.text() and "25 %" in line.text() and "4 s, ETA 12 s" in line.text()
    line.close()
    assert buf.getvalue().startswith("\remgpost: solving") and buf.getvalue().endswith("\r")
    plain = io.StringIO()
    p = progress.Line(plain, tty=False)
    p("read 3 samples")
    p.update(0.5)
    p.close()
    assert plain.getvalue() == "emgpost: read 3 samples\n"  # not a terminal: today's lines, no fractions
    assert progress.fraction_of("samples-csv: wrote 65536 of 600000 rows") == 65536 / 600000
    assert progress.search_fraction([(3, -1.0)]) is None and 0 < progress.search_fraction([(3, -1.0), (6, 0.1)]) < 1
    assert progress.duration(125) == "2 min 05 s"


def test_run_on_a_terminal_quiet_and_json(tmp_path: Path) -> None:
    rc, out, term = through_pty([*emgpost_cmd(), "run", str(EXAMPLE), "--out", str(tmp_path / "a"), "-q", "--json"])
    assert rc == 0 and term == b"", term  # -q: nothing on the terminal
    doc = json.loads(out)
    assert doc["verified"] is True and doc["N"] >= 3 and doc["out"] == str(tmp_path / "a")
    assert {"J", "J1", "J2", "worst_margin_m", "outputs", "timing_s", "input", "lambda", "mu_s4"} <= set(doc)
    assert "manifest.json" in doc["outputs"] and doc["smoothing_source"] == "default"
    rc, out, term = through_pty([*emgpost_cmd(), "run", str(EXAMPLE), "--out", str(tmp_path / "b")])
    assert rc == 0 and b"(verified)" in out
    text = term.decode()
    assert "\remgpost: " in text and "emgpost: exporting samples-csv" in text  # stages redrawn in place
    assert text.rsplit("\r", 2)[-1] == "" and "\n" not in text  # no note on the example: one line, cleared at the end
