"""Each exporter at 60 s and 10 min, with the ratio, and ``batch -j 1`` of one file against ``run``.

    python bench/export_bench.py                                    # every exporter, 60 s and 600 s, then batch
    python bench/export_bench.py --exporters ros2-bag report --long 0 --repeat 3
    python bench/export_bench.py --json out.json

The demos are bench/bench.py's (a ROS 2 MCAP bag at 1 kHz with 8-channel raw sEMG, σ from the sEMG chain), fitted
once each with a program share (``-e krl``, through ``pipeline.compute``: the fit without writing the krl program),
so every exporter writes the same trajectory a job hands it. Each
exporter's ``export`` is timed cold (no via points of an earlier program exporter), best of ``--repeat`` wall and
CPU (this process's and its children's: gcc for the FMUs) after a first call, whose wall time (``first``, with the
imports the exporter makes on first use, matplotlib's for the report) is printed too. The ratio is the 10 min time over the 60 s one (target ≤ 11 for 10× the
samples). Baselines measured in the same run, each the exporter with its previous code path put back:

- ``ros2-bag (executemany)``: the sqlite3 bag with the previous writer (multi-row ``INSERT`` statements through
  ``executemany``) in place of the ``INSERT … SELECT`` of one buffer per chunk;
- ``ros2-mcap (typestore per bag)``: a new rosbags typestore per bag, as before one per process;
- ``poses-csv (np.savetxt)``: the table formatted by ``np.savetxt`` instead of ``emgpost.export.gformat``;
- ``poses-json (json.dumps)``: the arrays written by ``json.dumps`` of their lists instead of
  ``emgpost.export.reprformat``;
- ``ros2-bag (sqlite defaults)``: the sqlite3 bag as rosbags sets it up (4 KiB pages, syncs, the journal on disk),
  not tuned for one large transaction;
- ``batch -j 1``: ``emgpost batch DIR --out OUT -j 1`` of a folder holding the bundled example, a new process,
  against ``emgpost run`` of the same file with the batch's exporters (spline-json, samples-csv, report), and against
  the same batch with its worker spawned as a new interpreter (the previous start-up). Target: ≤ 0.3 s beyond run.

The machine is shared and noisy: compare rows of one run, not runs of different days.
"""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import resource
import shutil
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from run_bench import demo_bag  # this folder's: the 60 s demo as bench/bench.py writes it
from startup_bench import emgpost_command  # this folder's: the console script beside this interpreter

from emgpost import atomic
from emgpost.export import program
from emgpost.job import Job, JobOptions
from emgpost.jobs import pipeline, plugins

ROOT = Path(__file__).resolve().parents[1]
SPAWNED_BATCH = (
    "import sys\nfrom emgpost.app import cli, executors\n"
    "executors.start_method = lambda fork: 'spawn'  # the worker as a new interpreter, as before forking\n"
    "sys.exit(cli.main(sys.argv[1:]))\n"
)


def fitted(duration: float, folder: Path, host: plugins.Host) -> Any:
    bag = demo_bag(duration, folder)
    job = Job(input=bag, out=folder / f"fit{duration:g}", options=JobOptions(exporters=("krl",)))
    # the job's fit and trajectory without its outputs: the krl program is not written (nor certified) here, each
    # exporter below writes its own
    return pipeline.compute(job, host, lambda _m: None, input_sha=lambda: "", env=dict).trajectory


def _cpu() -> float:
    """CPU seconds of this process and its finished children (gcc for the FMUs, the batch and its workers)."""
    me, kids = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return me.ru_utime + me.ru_stime + kids.ru_utime + kids.ru_stime


def _timed_export(exporter: Any, traj: Any, folder: Path, options: dict[str, Any]) -> tuple[float, float]:
    """(wall s, CPU s) of one cold export."""
    program._PLANS.clear()  # cold: no via points of an earlier program exporter
    program._CONSTRAINTS.clear()  # nor its constraint rows (and their packed sample-major record)
    out = Path(tempfile.mkdtemp(dir=folder))
    c0, t0 = _cpu(), time.perf_counter()
    exporter.export(traj, out, options)
    took = time.perf_counter() - t0, _cpu() - c0
    shutil.rmtree(out, ignore_errors=True)
    return took


@contextlib.contextmanager
def _patched(owner: Any, name: str, value: Any) -> Iterator[None]:
    """``owner.name`` is ``value`` while the block runs: a previous code path, for a baseline row."""
    kept = getattr(owner, name)
    setattr(owner, name, value)
    try:
        yield
    finally:
        setattr(owner, name, kept)


def _executemany() -> contextlib.AbstractContextManager[None]:
    """The sqlite3 bag's previous writer: multi-row INSERT statements through executemany."""
    from emgpost_ros2export import bulk

    return _patched(bulk, "_sqlite_select", lambda *_a: False)


def _savetxt() -> contextlib.AbstractContextManager[None]:
    """poses-csv's previous formatting of its %.17g table: np.savetxt."""
    from emgpost.export import gformat

    fast = gformat.format_table

    def old(table: np.ndarray, precision: int = 9) -> bytes:
        if precision != 17:
            return fast(table, precision)
        buf = io.StringIO()
        np.savetxt(buf, table, delimiter=",", fmt="%.17g")
        return buf.getvalue().encode()

    return _patched(gformat, "format_table", old)


def _json_dumps() -> contextlib.AbstractContextManager[None]:
    """poses-json's previous formatting of its arrays: json.dumps of their lists."""
    from emgpost.export import reprformat

    return _patched(reprformat, "chunks", lambda a: iter([json.dumps(np.asarray(a).tolist()).encode()]))


def _sqlite_defaults() -> contextlib.AbstractContextManager[None]:
    """The sqlite3 bag as rosbags sets it up (4 KiB pages, syncs, the journal on disk)."""
    from emgpost_ros2export import bulk

    return _patched(bulk, "tune", lambda _w: None)


def _fresh_typestore() -> contextlib.AbstractContextManager[None]:
    """The ROS 2 exporters' previous rosbags typestore: a new one per bag."""
    from rosbags.typesys import Stores, get_typestore

    import emgpost_ros2export as ros2

    return _patched(ros2, "typestore", lambda: get_typestore(Stores.ROS2_HUMBLE))


# baselines: (row label, exporter, the previous code path while it runs)
BASELINES = (
    ("ros2-bag (executemany)", "ros2-bag", _executemany),
    ("ros2-mcap (typestore per bag)", "ros2-mcap", _fresh_typestore),
    ("poses-csv (np.savetxt)", "poses-csv", _savetxt),
    ("poses-json (json.dumps)", "poses-json", _json_dumps),
    ("ros2-bag (sqlite defaults)", "ros2-bag", _sqlite_defaults),
)


def bench_exporters(names: list[str], trajs: dict[float, Any], repeat: int, folder: Path) -> dict[str, Any]:
    host = plugins.load()
    rows: dict[str, dict[str, float]] = {}
    cases: list[tuple[str, str, Any]] = [(n, n, contextlib.nullcontext) for n in names]
    cases += [b for b in BASELINES if b[1] in names]
    for label, name, path in cases:
        exporter = host.registry.get("exporter", name)
        row: dict[str, float] = {}
        for duration, traj in trajs.items():
            with path():
                first = _timed_export(exporter, traj, folder, {})  # imports and the exporter's own caches included
                runs = [_timed_export(exporter, traj, folder, {}) for _ in range(repeat)]
            key = f"{duration:g}s"
            row.update(
                {f"{key} first": first[0], key: min(w for w, _c in runs), f"{key} cpu": min(c for _w, c in runs)}
            )
        if len(trajs) == 2:
            short, long = (f"{d:g}s" for d in trajs)
            row["ratio"] = row[long] / row[short]
            row["ratio cpu"] = row[f"{long} cpu"] / row[f"{short} cpu"]
        rows[label] = row
        cells = [f"{k} {v * 1e3:7.0f} ms" for k, v in row.items() if not k.startswith("ratio")]
        if "ratio" in row:
            cells.append(f"10 min / 60 s {row['ratio']:5.1f}x (cpu {row['ratio cpu']:5.1f}x)")
        print(f"  {label:<30}" + "  ".join(cells), flush=True)
    return rows


def bench_batch(repeat: int, folder: Path) -> dict[str, Any]:
    src = folder / "batch-in"
    src.mkdir()
    shutil.copy(ROOT / "fixtures" / "demo_small.csv", src / "demo_small.csv")
    cli = emgpost_command()
    commands = {
        "run": [*cli, "run", str(src / "demo_small.csv"), "-q", "-e", "spline-json,samples-csv,report", "--out"],
        "batch -j 1": [*cli, "batch", str(src), "-q", "-j", "1", "--out"],
        "batch -j 1 (spawned worker)": [
            sys.executable,
            "-c",
            SPAWNED_BATCH,
            "batch",
            str(src),
            "-q",
            "-j",
            "1",
            "--out",
        ],
    }
    walls: dict[str, list[float]] = {k: [] for k in commands}
    cpus: dict[str, list[float]] = {k: [] for k in commands}
    for i in range(repeat + 1):  # the first round warms the byte-code and page caches
        for name, cmd in commands.items():
            out = folder / f"b{i}-{name.split()[0]}-{len(walls[name])}"
            c0, t0 = _cpu(), time.perf_counter()
            subprocess.run([*cmd, str(out)], check=True, stdout=subprocess.DEVNULL)
            if i:
                walls[name].append(time.perf_counter() - t0)
                cpus[name].append(_cpu() - c0)
            shutil.rmtree(out, ignore_errors=True)
    best = {k: min(v) for k, v in walls.items()}
    cpu = {k: min(v) for k, v in cpus.items()}
    for name in commands:
        beyond = "" if name == "run" else f"  {best[name] - best['run']:+.2f} s beyond run"
        print(f"  {name:<28}{best[name]:6.2f} s wall{beyond}   cpu {cpu[name]:6.2f} s ({cpu[name] - cpu['run']:+.2f})")
    return {"best_wall_s": best, "best_cpu_s": cpu, "walls_s": walls, "cpus_s": cpus}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--exporters", nargs="*", help="exporters to time (default: every registered one)")
    ap.add_argument("--long", type=float, default=600.0, help="the long demo [s] (0: 60 s only)")
    ap.add_argument("--repeat", type=int, default=2)
    ap.add_argument("--batch-repeat", type=int, default=5)
    ap.add_argument("--no-batch", action="store_true")
    ap.add_argument("--json", type=Path)
    args = ap.parse_args()
    host = plugins.load()
    names = args.exporters or sorted(host.registry.exporters)
    report: dict[str, Any] = {}
    with tempfile.TemporaryDirectory(prefix="emgpost-export-bench-") as tmp:
        folder = Path(tmp)
        durations = [60.0] + ([args.long] if args.long > 0 else [])
        trajs = {d: fitted(d, folder, host) for d in durations}
        print(
            f"each exporter's export: its first call, then the best wall and CPU of {args.repeat} more, "
            f"{trajs[60.0].demo.n} samples at 60 s"
            + (f", {trajs[args.long].demo.n} at {args.long:g} s:" if args.long else ":")
        )
        report["exporters"] = bench_exporters(names, trajs, args.repeat, folder)
        if not args.no_batch:
            print(
                f"one file (the bundled example) through `batch -j 1` and `run`, new processes, best of {args.batch_repeat}:"
            )
            report["batch"] = bench_batch(args.batch_repeat, folder)
    if args.json:
        atomic.write_text(args.json, json.dumps(report, indent=1) + "\n")


if __name__ == "__main__":
    main()
