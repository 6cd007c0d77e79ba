"""Names from the input never reach the operator's terminal raw."""

from __future__ import annotations

import os
import pty
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pyte
import pytest

from emgpost.app.terminal import Sanitised, printable

from ..conftest import EXAMPLE, read_terminal

CLI = [sys.executable, "-m", "emgpost"]
# window title, clear screen, CSI in its C1 form, a right-to-left override, a carriage return that would
# overwrite what came before, and a bell
HOSTILE = "evil\x1b]0;PWNED\x07\x1b[2J\x9b31m\u202egsc.\rok"
RAW = [b"\x1b", b"\x07", "\x9b".encode(), "\u202e".encode()]


def test_printable_escapes_every_control_character() -> None:
    assert printable("a\x1b[2Jb") == "a\\x1b[2Jb"
    assert printable("\u202eabc") == "\\u202eabc"
    assert printable("x\ty\nz") == "x\ty\nz"
    assert printable("x\ny", one_line=True) == "x\\x0ay"
    assert printable("a\rb") == "a\\x0db"


def test_the_stream_keeps_the_progress_lines_own_carriage_returns() -> None:
    class Sink:
        def __init__(self) -> None:
            self.parts: list[str] = []

        def write(self, s: str) -> None:
            self.parts.append(s)

    sink = Sink()
    out = Sanitised(sink)  # type: ignore[arg-type]
    out.write("\rreading evil\x1b]0;x\x07.csv   ")
    out.write("\r   \r")
    out.write("name\rspoof\n")
    assert sink.parts == ["\rreading evil\\x1b]0;x\\x07.csv   ", "\r   \r", "name\\x0dspoof\n"]


def _hostile_input(tmp_path: Path) -> Path:
    p = tmp_path / f"{HOSTILE}.csv"
    shutil.copy(EXAMPLE, p)
    return p


def _clean(data: bytes) -> None:
    for raw in RAW:
        assert raw not in data, (raw, data[:400])


@pytest.mark.parametrize(
    "args",
    [
        ["run", "{in}", "--out", "{tmp}/o", "-e", "spline-json"],
        ["-v", "run", "{in}", "--out", "{tmp}/o", "-e", "spline-json"],
        ["run", "{in}", "--out", "{tmp}/o", "-e", "krl\x1b[2J"],  # an error quoting a value given
        ["run", "{tmp}/nope\x1b]0;t\x07.csv", "--out", "{tmp}/o"],  # a missing file
        ["batch", "{tmp}", "--out", "{tmp}/b", "-j", "1", "-e", "spline-json"],
    ],
)
def test_no_control_character_reaches_stdout_or_stderr(tmp_path: Path, args: list[str]) -> None:
    src = _hostile_input(tmp_path)
    argv = [a.replace("{in}", str(src)).replace("{tmp}", str(tmp_path)) for a in args]
    if args[0] == "-v":
        argv = [argv[1], "-v", *argv[2:]]
    proc = subprocess.run([*CLI, *argv], capture_output=True, timeout=120)
    _clean(proc.stdout)
    _clean(proc.stderr)
    assert b"Traceback" not in proc.stderr
    assert b"\\x1b" in proc.stdout + proc.stderr  # the name is shown, escaped


# what rich itself sends to draw the live display: colours, erase line, cursor up, cursor hidden and shown
RICH_OWN = re.compile(rb"\x1b\[[0-9;]*m|\x1b\[2K|\x1b\[1A|\x1b\[\?25[lh]")
BRACKETS = "[bold red]b[blink] :smile:"  # rich markup and an emoji code: shown as typed


def _on_a_terminal(argv: list[str]) -> tuple[int, bytes]:
    master, slave = pty.openpty()
    env = {**os.environ, "TERM": "xterm", "COLUMNS": "200"}
    proc = subprocess.Popen([*CLI, *argv], stdout=slave, stderr=slave, stdin=subprocess.DEVNULL, env=env)
    os.close(slave)
    seen = read_terminal(master, proc, 120)
    proc.wait(30)
    os.close(master)
    return proc.returncode, seen


def _shown_safely(seen: bytes) -> pyte.Screen:
    """Only rich's own sequences reach the terminal; it shows no title and what it was sent stays on it."""
    _clean(RICH_OWN.sub(b"", seen))
    screen = pyte.Screen(400, 40)
    pyte.ByteStream(screen).feed(seen)
    assert screen.title == "" and any(line.strip() for line in screen.display)
    return screen


def test_the_live_display_on_a_terminal(tmp_path: Path) -> None:
    src = _hostile_input(tmp_path)
    rc, seen = _on_a_terminal(["run", str(src), "--out", str(tmp_path / "o")])
    assert rc == 0, seen[-500:]
    assert RICH_OWN.search(seen) is not None  # the live display, not the plain lines
    screen = _shown_safely(seen)
    assert b"\\x1b]0;PWNED\\x07" in seen and "PWNED" in "".join(screen.display)  # the name, escaped
    marked = tmp_path / "m" / f"{BRACKETS}.csv"
    marked.parent.mkdir()
    shutil.copy(EXAMPLE, marked)
    rc, seen = _on_a_terminal(["run", str(marked), "--out", str(tmp_path / "o2"), "-e", "spline-json"])
    assert rc == 0 and f"reading {BRACKETS}.csv".encode() in RICH_OWN.sub(b"", seen), seen[-800:]


def test_the_batch_display_on_a_terminal(tmp_path: Path) -> None:
    _hostile_input(tmp_path)
    shutil.copy(EXAMPLE, tmp_path / "plain.csv")
    rc, seen = _on_a_terminal(["batch", str(tmp_path), "--out", str(tmp_path / "b"), "-j", "1", "-e", "spline-json"])
    assert rc == 0, seen[-500:]
    drawn = RICH_OWN.sub(b"", seen).decode()
    assert "batch: 2 input(s), -j 1" in drawn and "2 of 2 files" in drawn, drawn[-800:]
    _shown_safely(seen)
