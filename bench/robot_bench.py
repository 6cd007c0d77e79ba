"""Robot certificate benchmark: its time on a 60 s and a 10 min demo at 1 kHz, with three programs.

    python bench/robot_bench.py                    # 60 s and 600 s, on the Panda
    python bench/robot_bench.py --durations 60 --robot ur5 --robot-base 0.1,0,-0.1

Each demo (emgpost.testing.synth.experiment1_demo, the paper's experiment 1 at 1 kHz) runs as a job with
``--robot`` and the krl, rapid and urscript exporters; the row is the robot stage's time from the
manifest (``timing_s.robot``: IK at every demonstrated sample and on the 1 kHz grid of the time law, and
the figures) plus each program's own check (IK at every sample's image on its path, ``time_s`` in its
certificate), next to the job's total and the points checked. The issue's bar: ≤ 1.5 s at 60 s, and
growing linearly (10 min ≤ 12x the 60 s figure). ``--repeat N`` runs the durations N times in turn and keeps
each one's fastest certificate: on a machine shared with other jobs the slowest runs measure the others.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
from pathlib import Path

from emgpost.app import cli
from emgpost.testing.synth import experiment1_demo, write_csv


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--durations", default="60,600", help="demo lengths [s], comma-separated")
    ap.add_argument("--robot", default="panda")
    ap.add_argument("--robot-base", default=None, help="x,y,z[,r,p,y] as for emgpost run")
    ap.add_argument("--repeat", type=int, default=1, help="runs of each duration; the fastest certificate is kept")
    args = ap.parse_args(argv)
    rows: list[tuple[float, float, float, float, int, bool]] = []
    durations = [float(x) for x in args.durations.split(",")]
    with tempfile.TemporaryDirectory() as tmp:
        for d in durations * max(1, args.repeat):
            src = Path(tmp) / f"demo{d:g}.csv"
            if not src.exists():
                write_csv(experiment1_demo(duration=d, rate=1000.0, seed=1), src)
            out = Path(tmp) / f"out{d:g}"
            argv_run = ["run", str(src), "--out", str(out), "-q", "--robot", args.robot, "-e", "krl,rapid,urscript"]
            if args.robot_base:
                argv_run += ["--robot-base", args.robot_base]
            rc = cli.main(argv_run)
            if rc != 0:
                print(f"{d:g} s: the job failed (exit {rc})", file=sys.stderr)
                return rc
            doc = json.loads((out / "manifest.json").read_text())
            cert = doc["robot"]
            progs = [c["robot"] for c in doc["programs"]["certificates"].values()]
            program_s = sum(p["time_s"] for p in progs)
            passed = cert["passed"] and all(p["passed"] for p in progs)
            rows.append(
                (d, doc["timing_s"]["robot"], program_s, doc["timing_s"]["total"], cert["points_checked"], passed)
            )
    print(f"robot certificate on {args.robot}, 1 kHz, three programs (krl, rapid, urscript)")
    print(
        f"{'demo':>8} {'spline':>8} {'programs':>9} {'certificate':>12} {'job total':>10} {'points':>8} {'passed':>7} {'x 60 s':>7}"
    )
    best = {d: min((r for r in rows if r[0] == d), key=lambda r: r[1] + r[2]) for d in durations}
    rows = [best[d] for d in durations]
    base = next((r[1] + r[2] for r in rows if r[0] == 60.0), rows[0][1] + rows[0][2])
    for d, robot_s, program_s, total_s, points, passed in rows:
        both = robot_s + program_s
        print(
            f"{d:>7g}s {robot_s:>7.3f}s {program_s:>8.3f}s {both:>11.3f}s {total_s:>9.2f}s {points:>8d} {passed!s:>7} "
            f"{both / base:>7.2f}"
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
