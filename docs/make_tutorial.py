"""Regenerate docs/tutorial.md's command outputs and its pictures from a real run of the commands it shows.

python docs/make_tutorial.py           # run the tutorial's commands, rewrite their outputs, redraw the pictures
python docs/make_tutorial.py --check   # exit 1 if an output in the page is not what the commands print now

Each ``<!-- run: COMMAND -->`` line in the page is followed by a fenced block holding what COMMAND printed (the
times and the temporary folder taken out), run in a fresh folder in page order. The pictures are headless-Chromium
screenshots of the report the page's run wrote (skipped, with a note, where Chromium is not installed).
"""

from __future__ import annotations

import argparse
import os
import re
import shlex
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PAGE = ROOT / "docs" / "tutorial.md"
PICTURES = ROOT / "docs" / "tutorial"
RUN = re.compile(r"^<!-- run: (?P<cmd>.+?) -->\n```text\n(?P<out>.*?)```\n", re.M | re.S)
VOLATILE = (
    (re.compile(r"\d+\.\d+ s\b"), "… s"),  # stage times
    (re.compile(r"\b\d+ ms\b"), "… ms"),
)
CHROMIUM = ("chromium", "chromium-browser", "google-chrome")


def _emgpost() -> list[str]:
    exe = Path(sys.executable).with_name("emgpost")
    return [str(exe)] if exe.exists() else [sys.executable, "-m", "emgpost"]


def _run(cmd: str, cwd: Path) -> str:
    args = shlex.split(cmd)
    assert args[0] == "emgpost", cmd
    env = {**os.environ, "COLUMNS": "100", "SOURCE_DATE_EPOCH": "1767225600"}
    res = subprocess.run([*_emgpost(), *args[1:]], cwd=cwd, env=env, capture_output=True, text=True, timeout=600)
    text = (res.stdout + res.stderr).replace(str(cwd), ".")
    for rx, rep in VOLATILE:
        text = rx.sub(rep, text)
    if res.returncode != 0:
        raise SystemExit(f"make_tutorial: `{cmd}` exited {res.returncode}:\n{text}")
    return text if text.endswith("\n") else text + "\n"


def render(page: str, cwd: Path) -> str:
    """The page with every run block's output replaced by what its command prints now."""

    def fill(m: re.Match[str]) -> str:
        return f"<!-- run: {m['cmd']} -->\n```text\n{_run(m['cmd'], cwd)}```\n"

    return RUN.sub(fill, page)


def screenshots(cwd: Path) -> list[Path]:
    """The report's top and its figures, as a reader of the page sees them (1280 px wide)."""
    chromium = next((shutil.which(c) for c in CHROMIUM if shutil.which(c)), None)
    report = cwd / "out" / "demo" / "report.html"
    if chromium is None or not report.exists():
        print("make_tutorial: no Chromium (or no report): pictures left as they are", file=sys.stderr)
        return []
    PICTURES.mkdir(exist_ok=True)
    made = []
    for name, height in (("report-top.png", 900), ("report-full.png", 3200)):
        target = PICTURES / name
        subprocess.run(
            [
                chromium,
                "--headless",
                "--no-sandbox",
                "--disable-gpu",
                "--hide-scrollbars",
                f"--window-size=1280,{height}",
                f"--screenshot={target}",
                report.as_uri(),
            ],
            check=True,
            capture_output=True,
            timeout=120,
        )
        made.append(target)
    return made


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--check", action="store_true", help="compare, do not write")
    args = ap.parse_args(argv)
    page = PAGE.read_text(encoding="utf-8")
    with tempfile.TemporaryDirectory(prefix="emgpost-tutorial-") as tmp:
        new = render(page, Path(tmp))
        if args.check:
            if new != page:
                print("make_tutorial: docs/tutorial.md is stale: run python docs/make_tutorial.py", file=sys.stderr)
                return 1
            return 0
        PAGE.write_text(new, encoding="utf-8")
        for p in screenshots(Path(tmp)):
            print(f"make_tutorial: wrote {p.relative_to(ROOT)}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
