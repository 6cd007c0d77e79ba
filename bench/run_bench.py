"""bench/bench.py's last part: ``emgpost run`` end to end as a user runs it, and each exporter's ``export``.

``bench_run`` times ``emgpost run`` in a new process on the 60 s demo (a ROS 2 MCAP bag with 8-channel raw EMG at
1 kHz), next to the start-up and import time of the same interpreter, with the manifest's stage times and the
process's peak memory, and then on the ``--long-run`` demo; ``bench_exporters`` times each registered exporter on
the 60 s demo's trajectory. Imported by bench/bench.py (run that).
"""

from __future__ import annotations

import json
import math
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

from startup_bench import emgpost_command  # this folder's: the console script beside this interpreter

from emgpost.jobs import pipeline, plugins
from emgpost.testing.synth import experiment1_demo

_MODULES_OF_A_RUN = """
import json, sys
from emgpost.app.cli import main
try:
    main(sys.argv[2:])
except SystemExit:
    pass
open(sys.argv[1], "w").write(json.dumps(sorted(sys.modules)))
"""

_IMPORT_ALL = """
import importlib, json, sys
for name in json.load(open(sys.argv[1])):
    try:
        importlib.import_module(name)
    except Exception:
        pass
from emgpost.jobs import plugins
plugins.load()
"""


_PEAK = """
import resource, subprocess, sys
rc = subprocess.run(sys.argv[1:], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE).returncode
sys.stdout.write(str(resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss))
sys.exit(rc)
"""


def demo_bag(duration: float, folder: Path) -> Path:
    """The benchmark's demo as a ROS 2 MCAP bag with 8-channel raw EMG and an MVC recording, no σ topic."""
    from emgpost.testing import bagfixtures

    demo = experiment1_demo(duration=duration, rate=1000.0, seed=11)
    emg = bagfixtures.synthetic_emg(demo, rate=1000.0, channels=8, seed=11)
    mvc = bagfixtures.synthetic_emg(demo, rate=1000.0, channels=8, seed=12)
    # no σ topic: the run must compute σ from the raw EMG (calibrated on the MVC recording)
    return bagfixtures.write_demo(demo, folder / f"demo{duration:g}", "ros2-mcap", emg=emg, mvc=mvc, sigma_type="none")


def _timed_run(bag: Path, out: Path, extra: list[str]) -> tuple[float, float, dict[str, float], dict[str, Any]]:
    """One `emgpost run` in a new process: (wall s, peak resident MB of that process, manifest stage times, manifest)."""
    t0 = time.perf_counter()
    proc = subprocess.run(
        [sys.executable, "-c", _PEAK, *emgpost_command(), "run", "--quiet", str(bag), "--out", str(out), *extra],
        capture_output=True,
        text=True,
    )
    wall = time.perf_counter() - t0
    if proc.returncode:
        raise RuntimeError(f"emgpost run {bag.name} failed: {proc.stderr[-2000:]}")
    doc = json.loads((out / "manifest.json").read_text())
    return wall, int(proc.stdout) / 1024, doc["timing_s"], doc


def bench_run(repeat: int, long: float = 0.0, bag: Path | None = None) -> dict[str, Any]:
    """`emgpost run` in a new process on the 60 s MCAP demo with raw EMG, default options (spline JSON + CSV out).

    "Start-up and imports" is a new interpreter importing every module such a
    run ends up with (lazy imports included) and loading the plugins; the
    run's wall time beyond that is what the work costs. With ``long`` (s), the
    same end to end on a ``long`` s demo, default options, in the same run:
    its job time (the manifest's total) against the 60 s one's, and the peak
    memory of each process; then once with the paper's fixed λ = 1e-5 (the
    default before the duration-invariant μ).
    """
    with tempfile.TemporaryDirectory(prefix="emgpost-bench-") as tmp:
        bag = bag or demo_bag(60.0, Path(tmp))
        args = ["run", "--quiet", str(bag)]
        mods = Path(tmp) / "modules.json"
        subprocess.run(
            [sys.executable, "-c", _MODULES_OF_A_RUN, str(mods), *args, "--out", str(Path(tmp) / "warm")],
            check=True,
            capture_output=True,
        )
        startup, walls, stages, peaks = [], [], [], []
        for i in range(repeat):
            t0 = time.perf_counter()
            subprocess.run([sys.executable, "-c", _IMPORT_ALL, str(mods)], check=True)
            startup.append(time.perf_counter() - t0)
            wall, peak, stage, _doc = _timed_run(bag, Path(tmp) / f"out{i}", [])
            walls.append(wall)
            peaks.append(peak)
            stages.append(stage)
        stage = {k: statistics.median(s[k] for s in stages) for k in stages[0]}
        res: dict[str, Any] = {
            "wall_s": statistics.median(walls),
            "startup_imports_s": statistics.median(startup),
            "beyond_startup_s": statistics.median(walls) - statistics.median(startup),
            "stages_s": stage,
            "job_s_min": min(s["total"] for s in stages),
            "peak_rss_mb": max(peaks),
            "wall_s_min": min(walls),
            "modules_imported": len(json.loads(mods.read_text())),
            "samples": 60_001,
            "emg_channels": 8,
            "exports": ["spline-json", "samples-csv"],
        }
        if long > 0:
            lbag = demo_bag(long, Path(tmp))
            runs = [_timed_run(lbag, Path(tmp) / f"long{i}", []) for i in range(2)]
            best = min(runs, key=lambda r: r[2]["total"])
            paper = _timed_run(lbag, Path(tmp) / "long-paper", ["--lambda", "1e-5"])
            res["long"] = {
                "duration_s": long,
                "wall_s": min(r[0] for r in runs),
                "job_s_min": best[2]["total"],
                "stages_s": best[2],
                "peak_rss_mb": max(r[1] for r in runs),
                "N": best[3]["search"]["N"],
                "lambda": best[3]["smoothing"]["lambda"],
                "mu_s4": best[3]["smoothing"]["mu_s4"],
                "ratio_to_60s": best[2]["total"] / res["job_s_min"],
                # the same work without the imports a stage makes on first use (scipy.signal, a solver, …): both runs'
                # wall time beyond the start-up-and-imports floor
                "beyond_startup_s": min(r[0] for r in runs) - res["startup_imports_s"],
                "ratio_beyond_startup": (min(r[0] for r in runs) - res["startup_imports_s"])
                / (min(walls) - res["startup_imports_s"]),
                "paper_lambda": {
                    "wall_s": paper[0],
                    "job_s": paper[2]["total"],
                    "stages_s": paper[2],
                    "peak_rss_mb": paper[1],
                },
            }
        return res


def bench_exporters(repeat: int, bag: Path | None = None) -> dict[str, Any]:
    """Each registered exporter's ``export`` on the 60 s demo's trajectory (fitted once, with a program share), cold.

    The baselines from the same run: the job's fit (search + solve + verify) and its whole time without exporters.
    """
    from emgpost.export import program as export_program

    with tempfile.TemporaryDirectory(prefix="emgpost-bench-") as tmp:
        bag = bag or demo_bag(60.0, Path(tmp))
        host = plugins.load()
        job = pipeline.Job(input=bag, out=Path(tmp) / "fit", options=pipeline.JobOptions(exporters=("krl",)))
        res = pipeline.run(job, host, progress=lambda _m: None)
        clock = res.manifest["timing_s"]
        traj = res.trajectory
        fit_s = sum(clock.get(k, 0.0) for k in ("search", "solve", "verify"))
        times: dict[str, Any] = {}
        for name in sorted(host.registry.exporters):
            exporter = host.registry.get("exporter", name)
            best = math.inf
            try:
                for i in range(repeat):
                    export_program._PLANS.clear()  # cold: no via points of an earlier program exporter
                    export_program._CONSTRAINTS.clear()
                    out = Path(tmp) / f"{name}-{i}"
                    out.mkdir()
                    t0 = time.perf_counter()
                    exporter.export(traj, out, {})
                    best = min(best, time.perf_counter() - t0)
                times[name] = {"seconds": best}
            except Exception as exc:
                times[name] = {"seconds": None, "error": f"{type(exc).__name__}: {exc}"[:200]}
            print(
                f"        exporter {name}: "
                + (f"{best * 1e3:.0f} ms" if times[name]["seconds"] else times[name]["error"]),
                file=sys.stderr,
                flush=True,
            )
        return {
            "exporters": times,
            "fit_s": fit_s,
            "job_without_export_s": clock["total"] - clock.get("export", 0.0),
            "samples": traj.demo.n,
        }
