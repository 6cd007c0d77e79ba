"""The live progress display's cost: one job on a pseudo-terminal with rich's display against the plain lines.

    python bench/progress_bench.py [--repeat 6] [--seconds 30]

A child process with stderr on a pty runs the same job (a generated demo at 5 kHz, samples-csv) alternately
with the plain line-per-stage output and with rich's live display, in one interpreter (so rich's import is
counted once, and printed apart); medians of ``--repeat`` rounds, their ratio and the median of the rounds' ratios
(target ≤ 1.05).
"""

from __future__ import annotations

import argparse
import os
import pty
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

CHILD = r"""
import shutil, statistics, sys, time
from pathlib import Path
import numpy as np
from emgpost.app import display, terminal
from emgpost.job import Job, JobOptions
from emgpost.jobs import pipeline, plugins, progress

tmp, repeat, seconds = Path(sys.argv[1]), int(sys.argv[2]), float(sys.argv[3])
t = np.arange(int(seconds * 5000)) / 5000.0
x = 0.1 * np.sin(t)
src = tmp / "demo.csv"
np.savetxt(src, np.column_stack([t, x, 0.5 * x, np.full(t.size, 0.1), np.full(t.size, 0.5)]), fmt="%.6f",
           delimiter=",", header="t,x,y,z,sigma", comments="")
start = time.perf_counter()
import emgpost.app.live  # noqa: F401
imported = time.perf_counter() - start
host = plugins.load(environ={})
times = {"plain": [], "rich": []}
for _ in range(repeat):
    for mode in times:
        shutil.rmtree(tmp / "out", ignore_errors=True)
        start = time.perf_counter()
        with terminal.sanitised_std():
            with display.progress(sys.stderr) if mode == "rich" else progress.Line(sys.stderr) as say:
                job = Job(input=src, out=tmp / "out", options=JobOptions(exporters=("samples-csv",)))
                pipeline.run(job, host, progress=say)
        times[mode].append(time.perf_counter() - start)
plain, rich = (statistics.median(times[m]) for m in ("plain", "rich"))
paired = statistics.median(r / p for p, r in zip(times["plain"], times["rich"]))
print(f"rich's import (emgpost.app.live, emgpost loaded): {imported * 1e3:.0f} ms")
print(f"job of {t.size} samples on a terminal, median of {repeat}: plain lines {plain:.3f} s, "
      f"rich display {rich:.3f} s; ratio of the medians {rich / plain:.3f}, median of the rounds' ratios {paired:.3f} "
      "(target <= 1.05)")
"""


def main() -> int:
    from tests.conftest import read_terminal

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=6)
    ap.add_argument("--seconds", type=float, default=30.0)
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        master, slave = pty.openpty()
        env = {**os.environ, "TERM": "xterm", "COLUMNS": "120"}
        cmd = [sys.executable, "-c", CHILD, tmp, str(args.repeat), str(args.seconds)]
        proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=slave, env=env, cwd=ROOT)
        os.close(slave)
        read_terminal(master, proc, 1800)
        os.close(master)
        out, _ = proc.communicate()
    print(out.decode().rstrip())
    return proc.returncode


if __name__ == "__main__":
    raise SystemExit(main())
