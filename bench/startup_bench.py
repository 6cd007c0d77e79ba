"""Start-up and a job's floor: each command against the import floor, beside it in the same run.

The floor is a new interpreter running ``import numpy, scipy, click, pluggy``. Each command
(``emgpost --help``, ``--version``, ``plugins`` and every subcommand's ``--help``) is timed as a new
process, wall time, interleaved with the floor round by round so both see the same machine load; the
median of ``--repeat`` rounds counts (the best is printed too) and is given as a ratio to the floor's
median (target: ≤ 1.3).

Then three jobs, each interleaved with the floor:

- ``emgpost run`` on the 60 s demo of ``bench/bench.py`` (a rosbag2 MCAP folder: pose at 1 kHz,
  8-channel raw sEMG at 1 kHz plus an MVC recording, no σ topic, so σ comes from the sEMG chain;
  spline-json and samples-csv out): the time beyond the floor (target: ≤ 0.5 s), the stages the manifest
  records (``timing_s``, ``imports`` included; with ``--against``, each stage's median over the runs of both
  checkouts beside each other) and the part of the wall time outside them;
- ``emgpost run`` on a 60 s CSV at 1 kHz with ``-e spline-json``: wall against the floor (target:
  ≤ floor + 0.4 s);
- the sEMG chain's first call in a new interpreter (``summed_envelope`` of 1 s x 8 channels: its imports
  and the filtering) beside ``import scipy.signal`` alone, the import the chain used to need.

Finally the modules each command imports beyond the floor, by cost, with ``-X importtime``: ``--help``
imports every plugin's entry module (for their commands), ``plugins`` also what they register, while
``--version`` and a built-in command's ``--help`` import no plugin.

Byte-code caching is on for every child (``PYTHONDONTWRITEBYTECODE`` is removed from its environment,
as an installed wheel has its ``.pyc`` files), and one warm-up run of each command comes first. Not a
test; run by hand::

    python bench/startup_bench.py [--repeat 15] [--run-repeat 7] [--out bench/results/DATE-startup.txt]
"""

from __future__ import annotations

import argparse
import io
import json
import os
import platform
import re
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
FLOOR = "import numpy, scipy, click, pluggy"
COMMANDS = {
    "--help": ["--help"],
    "--version": ["--version"],
    "plugins": ["plugins"],
    "backends": ["backends"],
    **{f"{c} --help": [c, "--help"] for c in ("run", "batch", "watch", "config", "example", "plugins", "backends")},
}
TARGET_RATIO = 1.3
AGAINST = ("plugins", "backends")  # with --against: the other checkout's listings, in the same rounds
TARGET_RUN_BEYOND_S = 0.5  # the 60 s MCAP job with raw sEMG
TARGET_CSV_BEYOND_S = 0.4  # the 60 s CSV job, -e spline-json
# The sEMG chain's first call in a new interpreter: its imports (scipy.signal's before emgpost.semg.iir) and 1 s of work.
CHAIN_RUN = (
    "import numpy as np; from emgpost.semg.envelope import summed_envelope; "
    "summed_envelope(np.random.default_rng(0).normal(size=(1000, 8)), 1000.0)"
)


def _env() -> dict[str, str]:
    env = dict(os.environ)
    env.pop("PYTHONDONTWRITEBYTECODE", None)
    return env


def emgpost_command(python: str | None = None) -> list[str]:
    """The console script beside ``python`` (this interpreter by default), as users run it, else its entry point by -c."""
    python = python or sys.executable
    script = Path(python).with_name("emgpost")
    return [str(script)] if script.exists() else [python, "-c", "from emgpost.app.cli import console; console()"]


CPU: dict[str, list[float]] = {}  # CPU time (user + sys) of each run of each command, beside the wall time


def wall(cmd: list[str], cwd: Path, key: str | None = None) -> float:
    """Wall time of one run of ``cmd`` in a new process (its output discarded; a failure stops the bench).

    With ``key``, the child's CPU time (user + sys) is kept too: less sensitive to a loaded machine
    than the wall time, which is what the targets are stated in.
    """
    r0 = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    proc = subprocess.run(cmd, cwd=cwd, env=_env(), stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, check=False)
    dt = time.perf_counter() - t0
    r1 = resource.getrusage(resource.RUSAGE_CHILDREN)
    if proc.returncode != 0:
        raise SystemExit(f"{' '.join(cmd)} failed ({proc.returncode}): {proc.stderr.decode(errors='replace')[-2000:]}")
    if key is not None:
        CPU.setdefault(key, []).append((r1.ru_utime - r0.ru_utime) + (r1.ru_stime - r0.ru_stime))
    return dt


def write_demo(folder: Path) -> tuple[Path, int]:
    """bench/bench.py's 60 s demo: rosbag2 MCAP, 1 kHz pose, 8-channel sEMG + MVC, no σ topic."""
    from emgpost.testing import bagfixtures
    from emgpost.testing.synth import experiment1_demo

    demo = experiment1_demo(duration=60.0, rate=1000.0, seed=11)
    emg = bagfixtures.synthetic_emg(demo, rate=1000.0, channels=8, seed=11)
    mvc = bagfixtures.synthetic_emg(demo, rate=1000.0, channels=8, seed=12)
    path = bagfixtures.write_demo(demo, folder / "demo60", "ros2-mcap", emg=emg, mvc=mvc, sigma_type="none")
    return path, int(demo.t.size)


def write_csv_demo(folder: Path) -> Path:
    """A 60 s CSV at 1 kHz with σ (the paper's experiment 1)."""
    from emgpost.testing.synth import experiment1_demo, write_csv

    path = folder / "demo60.csv"
    write_csv(experiment1_demo(duration=60.0, rate=1000.0, seed=3), path)
    return path


def imports_beyond_floor(cmd_args: list[str], cwd: Path, top: int) -> list[tuple[float, str]]:
    """(self ms, module) of what ``emgpost ARGS`` imports beyond the floor, the costliest ``top``."""
    floor_mods = subprocess.run(
        [sys.executable, "-c", f"import sys; {FLOOR}; print('\\n'.join(sys.modules))"],
        cwd=cwd,
        env=_env(),
        capture_output=True,
        text=True,
        check=True,
    ).stdout.split()
    code = "import sys\nfrom emgpost.app.cli import main\nsys.exit(main(sys.argv[1:]))"
    proc = subprocess.run(
        [sys.executable, "-X", "importtime", "-c", code, *cmd_args],
        cwd=cwd,
        env=_env(),
        capture_output=True,
        text=True,
        check=False,
    )
    rows = []
    for line in proc.stderr.splitlines():
        m = re.match(r"import time:\s+(\d+) \|\s+(\d+) \|\s*(\S+)", line)
        if m and m.group(3) not in floor_mods:
            rows.append((int(m.group(1)) / 1000, m.group(3)))
    rows.sort(reverse=True)
    return rows if top <= 0 else rows[:top]


def startup_runs(repeat: int, cwd: Path, against: str | None = None) -> dict[str, list[float]]:
    """Wall times [s] of the floor and of each command in COMMANDS, interleaved round by round, warm-up first.

    ``against``: another checkout's interpreter, whose AGAINST commands run in the same rounds (``against <name>``).
    """
    emg = emgpost_command()
    floor_cmd = [sys.executable, "-c", FLOOR]
    others = {f"against {n}": [*emgpost_command(against), *COMMANDS[n]] for n in AGAINST} if against else {}
    for cmd in [floor_cmd, *([*emg, *a] for a in COMMANDS.values()), *others.values()]:
        wall(cmd, cwd)  # warm-up: byte code written, files in the page cache
    runs: dict[str, list[float]] = {k: [] for k in ("floor", *COMMANDS, *others)}
    for _ in range(repeat):
        runs["floor"].append(wall(floor_cmd, cwd, "floor"))
        for name, a in COMMANDS.items():
            runs[name].append(wall([*emg, *a], cwd, name))
        for name, cmd in others.items():
            runs[name].append(wall(cmd, cwd, name))
    return runs


def measure_startup(repeat: int, cwd: Path) -> dict[str, float]:
    """Best wall time [s] of the floor and of each command (bench/bench.py's start-up row: ``got[cmd] / got["floor"]``)."""
    return {k: min(v) for k, v in startup_runs(repeat, cwd).items()}


def _startup_rows(say: Callable[[str], None], repeat: int, cwd: Path, against: str | None = None) -> bool:
    runs = startup_runs(repeat, cwd, against)
    med = {k: statistics.median(v) for k, v in runs.items()}
    floor, cpu_floor = med["floor"], statistics.median(CPU["floor"])
    say(
        f"{'median of ' + str(repeat):<26}{'wall s':>8}{'ratio':>8}  {'target':<14}{'best s':>8}{'CPU s':>8}{'ratio':>7}"
    )
    say(
        f"{'floor (' + FLOOR[:14] + '…)':<26}{floor:>8.3f}{1.0:>8.2f}  {'':<14}{min(runs['floor']):>8.3f}"
        f"{cpu_floor:>8.3f}{1.0:>7.2f}"
    )
    ok = True
    for name in COMMANDS:
        r = med[name] / floor
        ok &= r <= TARGET_RATIO
        verdict = f"≤ {TARGET_RATIO} {'met' if r <= TARGET_RATIO else 'MISSED'}"
        cpu = statistics.median(CPU[name])
        say(
            f"{'emgpost ' + name:<26}{med[name]:>8.3f}{r:>8.2f}  {verdict:<14}{min(runs[name]):>8.3f}{cpu:>8.3f}"
            f"{cpu / cpu_floor:>7.2f}"
        )
    for name in (f"against {n}" for n in AGAINST if against):
        cpu = statistics.median(CPU[name])
        say(
            f"{name:<26}{med[name]:>8.3f}{med[name] / floor:>8.2f}  {'(--against)':<14}{min(runs[name]):>8.3f}"
            f"{cpu:>8.3f}{cpu / cpu_floor:>7.2f}"
        )
    return ok


def _against_row(
    say: Callable[[str], None], python: str, other: float, mine: float, floor: float, k: str, m: str
) -> None:
    """The same job by another checkout (``--against``), timed in the same rounds: its wall and this one's beside it."""
    cpu_o, cpu_m = statistics.median(CPU[k]), statistics.median(CPU[m])
    say(
        f"  against {python}: wall {other:.3f} s, beyond the floor {other - floor:.3f} s (CPU {cpu_o:.3f} s); "
        f"this checkout / that one: wall {mine / other:.2f}, beyond the floor "
        f"{(mine - floor) / max(other - floor, 1e-9):.2f}, CPU {cpu_m / cpu_o:.2f}"
    )


def _run_rows(say: Callable[[str], None], args: argparse.Namespace, tmp: Path) -> bool:
    """The 60 s MCAP job with raw sEMG, beside the floor: wall, beyond the floor, its stages."""
    emg, floor_cmd = emgpost_command(), [sys.executable, "-c", FLOOR]
    t0 = time.perf_counter()
    demo, n = write_demo(tmp)
    say(
        f"emgpost run on the 60 s MCAP demo ({n} poses at 1 kHz, 8-channel sEMG + MVC at 1 kHz, no σ topic; "
        f"written in {time.perf_counter() - t0:.1f} s), spline-json + samples-csv, median of {args.run_repeat}"
    )
    run_args = ["run", "--quiet", str(demo), "--export", "spline-json,samples-csv"]
    other = emgpost_command(args.against) if args.against else None
    wall([*emg, *run_args, "--out", str(tmp / "warm")], tmp)
    if other:
        wall([*other, *run_args, "--out", str(tmp / "warm-against")], tmp)
    runs, against, against_stages = [], [], []
    for i in range(args.run_repeat):
        f = wall(floor_cmd, tmp)
        out = tmp / f"out{i}"
        w = wall([*emg, *run_args, "--out", str(out)], tmp, "run")
        doc = json.loads((out / "manifest.json").read_text())
        runs.append((w, f, doc["timing_s"], doc["search"]["N"]))
        if other:
            against.append(wall([*other, *run_args, "--out", str(tmp / f"against{i}")], tmp, "run-against"))
            against_stages.append(json.loads((tmp / f"against{i}" / "manifest.json").read_text())["timing_s"])
    runs.sort(key=lambda r: r[0])
    w, _, stages, big_n = runs[len(runs) // 2]
    floor_run = statistics.median(r[1] for r in runs)
    beyond = w - floor_run
    say(
        f"  wall {w:.3f} s (CPU {statistics.median(CPU['run']):.3f} s), floor {floor_run:.3f} s, beyond the floor "
        f"{beyond:.3f} s (target ≤ {TARGET_RUN_BEYOND_S} s: {'met' if beyond <= TARGET_RUN_BEYOND_S else 'MISSED'}); "
        f"N = {big_n}; fastest run {runs[0][0]:.3f} s against the fastest floor {min(r[1] for r in runs):.3f} s"
    )
    if against:
        _against_row(say, args.against, statistics.median(against), w, floor_run, "run-against", "run")
    staged = stages.get("total", sum(v for k, v in stages.items() if k != "total"))
    _stage_rows(say, stages, [r[2] for r in runs], against_stages)
    say(f"    {'total of the stages':<24}{staged * 1e3:>8.1f} ms")
    say(
        f"    {'outside the stages':<24}{(w - staged) * 1e3:>8.1f} ms  (interpreter, imports, plugins, option checks, "
        f"staging swap); beyond the floor {(w - staged - floor_run) * 1e3:.1f} ms"
    )
    return beyond <= TARGET_RUN_BEYOND_S


def _stage_rows(
    say: Callable[[str], None],
    median_run: dict[str, float],
    mine: list[dict[str, float]],
    other: list[dict[str, float]],
) -> None:
    """The median run's stages; with ``--against``, each stage's median over the runs of both checkouts beside them."""
    say(
        "  stages (manifest timing_s, the median run"
        + (
            "; then each stage's median over the runs, this checkout and the other one, and their ratio):"
            if other
            else "):"
        )
    )
    for k, v in median_run.items():
        if k == "total":
            continue
        row = f"    {k:<24}{v * 1e3:>8.1f} ms"
        if other:
            a = statistics.median(d.get(k, 0.0) for d in mine)
            b = statistics.median(d.get(k, 0.0) for d in other)
            row += f"   {a * 1e3:>7.1f} ms against {b * 1e3:>7.1f} ms ({a / b if b else float('nan'):.2f})"
        say(row)


def _csv_rows(say: Callable[[str], None], args: argparse.Namespace, tmp: Path) -> bool:
    """The 60 s CSV job (-e spline-json) beside the floor, and the sEMG chain's import beside scipy.signal's."""
    emg, floor_cmd = emgpost_command(), [sys.executable, "-c", FLOOR]
    csv = write_csv_demo(tmp)
    run = [*emg, "run", "--quiet", str(csv), "-e", "spline-json"]
    other = [*emgpost_command(args.against), *run[len(emg) :]] if args.against else None
    chain = [sys.executable, "-c", f"{FLOOR}; {CHAIN_RUN}"]
    sig = [sys.executable, "-c", f"{FLOOR}; import scipy.signal"]
    wall([*run, "--out", str(tmp / "csv-warm")], tmp)
    if other:
        wall([*other, "--out", str(tmp / "csv-warm-against")], tmp)
    got: dict[str, list[float]] = {"floor": [], "run": [], "chain": [], "signal": [], "against": []}
    for i in range(args.run_repeat):  # interleaved with the floor, as above
        got["floor"].append(wall(floor_cmd, tmp))
        got["run"].append(wall([*run, "--out", str(tmp / f"csv{i}")], tmp, "csv"))
        if other:
            got["against"].append(wall([*other, "--out", str(tmp / f"csv-against{i}")], tmp, "csv-against"))
        got["chain"].append(wall(chain, tmp))
        got["signal"].append(wall(sig, tmp))
    med = {k: statistics.median(v) for k, v in got.items() if v}
    beyond = med["run"] - med["floor"]
    doc = json.loads((tmp / "csv0" / "manifest.json").read_text())["timing_s"]
    say(
        f"emgpost run on a 60 s CSV at 1 kHz, -e spline-json, median of {args.run_repeat}: wall {med['run']:.3f} s, "
        f"floor {med['floor']:.3f} s, beyond {beyond:.3f} s (target ≤ {TARGET_CSV_BEYOND_S} s: "
        f"{'met' if beyond <= TARGET_CSV_BEYOND_S else 'MISSED'})"
    )
    if other:
        _against_row(say, args.against, med["against"], med["run"], med["floor"], "csv-against", "csv")
    say("  stages: " + ", ".join(f"{k} {v * 1e3:.0f} ms" for k, v in doc.items()))
    say(
        f"the sEMG chain's first call beyond the floor (its imports and 1 s x 8 channels): "
        f"{med['chain'] - med['floor']:.3f} s, against {med['signal'] - med['floor']:.3f} s for import scipy.signal alone"
    )
    return beyond <= TARGET_CSV_BEYOND_S


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=15, help="start-up rounds; the median counts (default 15)")
    ap.add_argument("--run-repeat", type=int, default=7, help="timed runs of each job (default 7)")
    ap.add_argument("--out", type=Path, help="also write the printout here")
    ap.add_argument(
        "--against",
        metavar="PYTHON",
        help="the interpreter of another checkout (its venv's python, e.g. main's): its emgpost runs the two jobs, "
        "plugins and backends in the same rounds, printed beside this one's",
    )
    ap.add_argument("--jobs-only", action="store_true", help="the two jobs only (no start-up rows, no import lists)")
    args = ap.parse_args(argv)
    buf = io.StringIO()

    def say(line: str = "") -> None:
        print(line, flush=True)
        buf.write(line + "\n")

    with tempfile.TemporaryDirectory(prefix="emgpost-startup-") as tmp_s:
        tmp = Path(tmp_s)  # every child runs here, outside the repository
        say(
            f"emgpost start-up bench ({time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}); python {platform.python_version()}, "
            f"{os.cpu_count()} CPUs, load average {', '.join(f'{v:.2f}' for v in os.getloadavg())}"
        )
        say(f"command: {' '.join(emgpost_command())}; wall time of a new process each, interleaved with the floor")
        say()
        ok = True
        if not args.jobs_only:
            ok &= _startup_rows(say, args.repeat, tmp, args.against)
            say()
        ok &= _run_rows(say, args, tmp)
        say()
        ok &= _csv_rows(say, args, tmp)
        say()
        if not args.jobs_only:
            say("modules imported beyond the floor (self ms, -X importtime, one run; noisy):")
            for name, a in (
                ("--help", ["--help"]),
                ("--version", ["--version"]),
                ("plugins", ["plugins"]),
                ("run --help", ["run", "--help"]),
            ):
                rows = imports_beyond_floor(a, tmp, top=0)
                head = ", ".join(f"{m} {ms:.1f}" for ms, m in rows[:8])
                say(f"  {name}: {len(rows)} modules, {sum(ms for ms, _ in rows):.0f} ms; costliest: {head}")
        say(f"load average at the end {', '.join(f'{v:.2f}' for v in os.getloadavg())}")
        say(f"all targets {'met' if ok else 'NOT met'}")
    if args.out:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(buf.getvalue(), encoding="utf-8")
    return 0


if __name__ == "__main__":
    sys.exit(main())
